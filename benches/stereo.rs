//! Criterion benches of `stereo::disparity` (default parameters, and `bp-<pair>` with BP as the
//! optimiser) on the four Middlebury pairs of
//! `tests/data/middlebury-stereo` (`bench/compare_stereo.py` times OpenCV StereoSGBM on the same
//! pairs and prints the ratios).
//!
//! Run: `cargo bench --bench stereo [-- <name filter>]`.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use fovea::kernels::Stop;
use fovea::kernels::stereo::{Aggregation, StereoParams, disparity};

fn benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("stereo");
    g.sample_size(10).measurement_time(Duration::from_secs(4));
    for (scene, maxd) in [("tsukuba", 16), ("venus", 20), ("teddy", 60), ("cones", 60)] {
        let (l, r) = common::stereo_pair(scene);
        let p = StereoParams {
            max_disparity: maxd,
            ..StereoParams::default()
        };
        g.bench_function(scene, |b| {
            b.iter(|| disparity(black_box(&l), black_box(&r), &p, Stop::never()).unwrap())
        });
        let bp = StereoParams {
            aggregation: Aggregation::Bp,
            ..p.clone()
        };
        g.bench_function(format!("bp-{scene}"), |b| {
            b.iter(|| disparity(black_box(&l), black_box(&r), &bp, Stop::never()).unwrap())
        });
    }
    g.finish();
}

criterion_group!(stereo, benches);
criterion_main!(stereo);
