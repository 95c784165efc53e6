//! Order filters, morphology and bilateral on the inputs `bench/compare_filter.py` times
//! OpenCV on (same synthetic images, generated identically on both sides).
//!
//! `*_f32` benches run the public kernels on `Image` (f32, values k / 255): they include the
//! 8-bit detection and the conversions. `*_u8` benches run the 8-bit plane kernels alone, the
//! same work OpenCV does. `bilateral_*_u8` run `bilateral8` on an `Image8` (what the route runs
//! on 8-bit PNG input), `bilateral_*_f32` the f32 kernel.

use criterion::{Criterion, criterion_group, criterion_main};
use fovea::kernels::Padding;
use fovea::kernels::filter::bilateral::{BilateralMethod, BilateralParams, bilateral, bilateral8};
use fovea::kernels::filter::footprint::Footprint;
use fovea::kernels::filter::morphology::{MorphOp, morphology, morphology_u8};
use fovea::kernels::filter::rank::{RankOp, rank_filter, rank_filter_u8};
use fovea::kernels::{Image, Image8, Stop};

/// The benchmark pattern (keep in sync with `bench/compare_filter.py`).
pub fn pattern(x: usize, y: usize, c: usize) -> u8 {
    let h = ((x * 2_654_435_761) ^ (y * 40_503) ^ (c * 9_176)) % 64;
    ((x / 3 + y / 5 + c * 40 + h) % 256) as u8
}

fn plane(w: usize, h: usize) -> Vec<u8> {
    (0..w * h).map(|i| pattern(i % w, i / w, 0)).collect()
}

fn image(w: usize, h: usize, c: usize) -> Image {
    Image::from_fn(w, h, c, |x, y, k| f32::from(pattern(x, y, k)) / 255.0)
}

fn benches(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("filter_order");
    g.sample_size(10);
    g.measurement_time(std::time::Duration::from_secs(3));
    let (w, h) = (2048, 2048);
    let p8 = plane(w, h);
    let img = image(w, h, 1);
    let sq5 = Footprint::square(5).unwrap();
    let sq7 = Footprint::square(7).unwrap();
    g.bench_function("median5_gray2048_u8", |b| {
        b.iter(|| {
            rank_filter_u8(
                &p8,
                w,
                h,
                RankOp::Median,
                &sq5,
                Padding::Replicate,
                0,
                Stop::never(),
            )
        })
    });
    g.bench_function("median5_gray2048_f32", |b| {
        b.iter(|| {
            rank_filter(
                &img,
                RankOp::Median,
                &sq5,
                Padding::Replicate,
                Stop::never(),
            )
        })
    });
    g.bench_function("erode7_gray2048_u8", |b| {
        b.iter(|| morphology_u8(&p8, w, h, MorphOp::Erode, &sq7, 1, Stop::never()))
    });
    g.bench_function("erode7_gray2048_f32", |b| {
        b.iter(|| morphology(&img, MorphOp::Erode, &sq7, 1, Stop::never()))
    });
    let rgb = image(1024, 1024, 3);
    let rgb8 = Image8::from_f32_exact(&rgb).unwrap();
    // d = 19 as PERFORMANCE.md; d = 11 = 2 round(1.5 sigma_space) + 1 rounding half up; d = 9 is
    // OpenCV's d = 0 window for sigma_space 3 (radius cvRound(4.5) = 4, half to even).
    for d in [19, 11, 9] {
        let p = BilateralParams {
            sigma_space: 3.0,
            sigma_range: 25.0 / 255.0,
            diameter: Some(d),
            method: BilateralMethod::Exact,
        };
        g.bench_function(format!("bilateral_d{d}_rgb1024_u8"), |b| {
            b.iter(|| bilateral8(&rgb8, &p, Stop::never()))
        });
        g.bench_function(format!("bilateral_d{d}_rgb1024_f32"), |b| {
            b.iter(|| bilateral(&rgb, &p, Stop::never()))
        });
    }
    let pg = BilateralParams {
        sigma_space: 3.0,
        sigma_range: 25.0 / 255.0,
        diameter: None,
        method: BilateralMethod::Grid,
    };
    g.bench_function("bilateral_grid_rgb1024", |b| {
        b.iter(|| bilateral(&rgb, &pg, Stop::never()))
    });
    g.finish();
}

criterion_group!(order, benches);
criterion_main!(order);
