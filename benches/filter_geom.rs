//! Timings of resize, pyramids and Hough (compare with `bench/filter_geom_cv2.py`, same inputs).
//! Needs `[[bench]] name = "filter_geom" harness = false` in Cargo.toml.

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use fovea::kernels::Image8;
use fovea::kernels::Stop;
use fovea::kernels::features::{HoughCirclesParams, HoughLinesParams, hough_circles, hough_lines};
use fovea::kernels::warp::{
    Interpolation, WarpParams, WarpSampling, pyr_down, pyr_up, resize, warp_perspective8,
};

fn bench(c: &mut Criterion) {
    let big = common::noise(2048, 2048, 3, 12345);
    let mid = common::noise(1024, 1024, 3, 12345);
    let mut g = c.benchmark_group("geom");
    g.sample_size(10);
    for (name, interp, w, h, src) in [
        (
            "resize_nearest_2048_to_1536_rgb",
            Interpolation::Nearest,
            1536,
            1536,
            &big,
        ),
        (
            "resize_bilinear_2048_to_1536_rgb",
            Interpolation::Bilinear,
            1536,
            1536,
            &big,
        ),
        (
            "resize_bicubic_1024_to_2048_rgb",
            Interpolation::Bicubic,
            2048,
            2048,
            &mid,
        ),
        (
            "resize_area_2048_to_683_rgb",
            Interpolation::Area,
            683,
            683,
            &big,
        ),
        (
            "resize_area_2048_to_1024_rgb",
            Interpolation::Area,
            1024,
            1024,
            &big,
        ),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| resize(src, w, h, interp, Stop::never()).unwrap())
        });
    }
    // bench/compare_geometry.py's homography, on bytes.
    let big8 = Image8::from_f32_rounded(&big);
    let hw = nalgebra::Matrix3::new(0.9, 0.05, 40.0, -0.04, 0.95, 30.0, 3e-5, 2e-5, 1.0);
    let wp = WarpParams {
        sampling: WarpSampling::Bilinear,
        ..WarpParams::new(2048, 2048)
    };
    g.bench_function("warp_perspective8_bilinear_2048_rgb", |b| {
        b.iter(|| warp_perspective8(&big8, &hw, &wp, Stop::never()).unwrap())
    });
    g.bench_function("pyr_down_2048_rgb", |b| b.iter(|| pyr_down(&big)));
    g.bench_function("pyr_up_1024_to_2048_rgb", |b| {
        b.iter(|| pyr_up(&mid, 2048, 2048))
    });
    let edges = common::load_gray("hough/sudoku_edges.png");
    let lp = HoughLinesParams {
        threshold: 150,
        ..Default::default()
    };
    g.bench_function("hough_lines_sudoku_edges", |b| {
        b.iter(|| hough_lines(&edges, &lp, Stop::never()).unwrap())
    });
    let smarties = common::load_gray("hough/smarties.png");
    let cp = HoughCirclesParams {
        min_radius: 15.0,
        max_radius: 40.0,
        min_dist: 20.0,
        ..Default::default()
    };
    g.bench_function("hough_circles_smarties", |b| {
        b.iter(|| hough_circles(&smarties, &cp, Stop::never()).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
