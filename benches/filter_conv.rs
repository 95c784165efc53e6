//! Criterion benches of the convolution family on the inputs of `/work/shared/PERFORMANCE.md`
//! (`bench/compare_conv.py` times OpenCV on the same inputs and prints the ratios).
//!
//! Run: `cargo bench --bench filter_conv [-- <name filter>]`. Inputs: the files
//! `bench/compare_conv.py` writes to `bench/out/`, else deterministic pseudo-random images in
//! [0, 1) of the same shapes.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use fovea::kernels::Padding;
use fovea::kernels::filter::convolve::{ConvolveParams, Kernel2, Method, convolve};
use fovea::kernels::filter::gaussian::gaussian_blur;
use fovea::kernels::filter::gaussian8::gaussian_blur8;
use fovea::kernels::{Image, Image8, Stop};

/// The input `bench/out/<name>` written by `bench/compare_conv.py` (raw little-endian f32), or
/// deterministic noise of the same shape when absent.
fn input(name: &str, w: usize, h: usize, c: usize, seed: u64) -> Image {
    let path = format!("{}/bench/out/{name}", env!("CARGO_MANIFEST_DIR"));
    match std::fs::read(&path) {
        Ok(bytes) if bytes.len() == w * h * c * 4 => {
            let data = bytes
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            Image::from_vec(w, h, c, data).unwrap()
        }
        _ => common::noise(w, h, c, seed),
    }
}

/// A full-rank 9x9 normalised kernel, as the filter2D bench of PERFORMANCE.md.
fn kernel9() -> Kernel2 {
    let k = input("kernel9.f32", 9, 9, 1, 99).into_vec();
    let s: f32 = k.iter().sum();
    Kernel2::new(9, 9, k.iter().map(|v| v / s).collect()).unwrap()
}

fn benches(c: &mut Criterion) {
    let rgb = input("rgb2048.f32", 2048, 2048, 3, 1);
    let gray = input("gray2048.f32", 2048, 2048, 1, 2);
    let k9 = kernel9();
    let mut g = c.benchmark_group("conv");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    g.bench_function("gaussian_rgb2048_s3", |b| {
        b.iter(|| gaussian_blur(black_box(&rgb), 3.0, Padding::Reflect, Stop::never()).unwrap())
    });
    // The 8-bit path the route takes for an 8-bit file answered as an 8-bit PNG (the input's
    // samples are k / 255, so this is the u8 image OpenCV is timed on).
    let rgb8 = Image8::from_f32_rounded(&rgb);
    g.bench_function("gaussian8_rgb2048_s3", |b| {
        b.iter(|| {
            gaussian_blur8(black_box(&rgb8), 3.0, 3.0, Padding::Reflect, Stop::never()).unwrap()
        })
    });
    for (name, method) in [
        ("filter2d9_gray2048_direct", Method::Direct),
        ("filter2d9_gray2048_auto", Method::Auto),
        ("filter2d9_gray2048_fft", Method::Fft),
    ] {
        let p = ConvolveParams {
            padding: Padding::Reflect,
            method,
            ..Default::default()
        };
        g.bench_function(name, |b| {
            b.iter(|| convolve(black_box(&gray), &k9, &p, Stop::never()).unwrap())
        });
    }
    g.finish();
}

criterion_group!(conv, benches);
criterion_main!(conv);
