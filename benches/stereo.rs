//! Criterion benches of `stereo::disparity` (default parameters, and `bp-<pair>` with BP as the
//! optimiser) on the four Middlebury pairs of
//! `tests/data/middlebury-stereo` (`bench/compare_stereo.py` times OpenCV StereoSGBM on the same
//! pairs and prints the ratios).
//!
//! Run: `cargo bench --bench stereo [-- <name filter>]`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use fovea::kernels::stereo::{Aggregation, StereoParams, disparity};
use fovea::kernels::{Image, Stop};

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/middlebury-stereo");

fn load_rgb(path: &str) -> Image {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{path}: {e}"))
        .to_rgb8();
    let (w, h) = img.dimensions();
    let data = img
        .into_raw()
        .into_iter()
        .map(|v| f32::from(v) / 255.0)
        .collect();
    Image::from_vec(w as usize, h as usize, 3, data).unwrap()
}

fn benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("stereo");
    g.sample_size(10).measurement_time(Duration::from_secs(4));
    for (scene, maxd) in [("tsukuba", 16), ("venus", 20), ("teddy", 60), ("cones", 60)] {
        let l = load_rgb(&format!("{DATA}/{scene}/imL.png"));
        let r = load_rgb(&format!("{DATA}/{scene}/imR.png"));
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
