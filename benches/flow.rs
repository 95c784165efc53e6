//! Criterion benches of the flow family on the six Middlebury pairs of
//! `tests/data/middlebury-flow/` (`bench/compare_flow.py` times OpenCV DIS medium on the same
//! frames and prints the ratios).
//!
//! Run: `cargo bench --bench flow [-- <name filter>]`. Results land in
//! `$CARGO_TARGET_DIR/criterion/flow_accurate/<Sequence>/new/estimates.json`.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use fovea::kernels::flow::{
    DenseFlowParams, DenseLkParams, DenseMethod, FeatureParams, HornSchunckParams, SparseLkParams,
    dense_flow, good_features, sparse_lk,
};
use fovea::kernels::{Image, Stop};

const SEQUENCES: [&str; 6] = [
    "Dimetrodon",
    "Grove2",
    "Hydrangea",
    "RubberWhale",
    "Urban2",
    "Venus",
];

fn benches(c: &mut Criterion) {
    let pairs: Vec<(&str, Image, Image)> = SEQUENCES
        .iter()
        .map(|&s| {
            let (f1, f2) = common::flow_frames(s);
            (s, f1, f2)
        })
        .collect();
    let mut g = c.benchmark_group("flow_accurate");
    g.sample_size(10).measurement_time(Duration::from_secs(8));
    let params = DenseFlowParams::default();
    for (seq, f1, f2) in &pairs {
        g.bench_function(*seq, |b| {
            b.iter(|| dense_flow(black_box(f1), black_box(f2), &params, Stop::never()).unwrap())
        });
    }
    g.finish();

    let (_, f1, f2) = &pairs[3];
    let mut g = c.benchmark_group("flow_other");
    g.sample_size(10).measurement_time(Duration::from_secs(5));
    for (name, method) in [
        (
            "horn_schunck",
            DenseMethod::HornSchunck(HornSchunckParams::default()),
        ),
        (
            "lucas_kanade",
            DenseMethod::LucasKanade(DenseLkParams::default()),
        ),
    ] {
        let p = DenseFlowParams { method };
        g.bench_function(name, |b| {
            b.iter(|| dense_flow(black_box(f1), black_box(f2), &p, Stop::never()).unwrap())
        });
    }
    let pts = good_features(f1, &FeatureParams::default()).unwrap();
    g.bench_function("good_features", |b| {
        b.iter(|| good_features(black_box(f1), &FeatureParams::default()).unwrap())
    });
    g.bench_function("sparse_lk_500", |b| {
        b.iter(|| {
            sparse_lk(
                black_box(f1),
                f2,
                &pts,
                &SparseLkParams::default(),
                Stop::never(),
            )
            .unwrap()
        })
    });
    g.finish();
}

criterion_group!(flow, benches);
criterion_main!(flow);
