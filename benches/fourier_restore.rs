//! Criterion benches of the Fourier / restoration kernels on 1024x1024 gray, beside the
//! scikit-image figures of `bench/compare_restore.py` (which reads these results back).
//! Needs in Cargo.toml: `[[bench]] name = "fourier_restore" harness = false`.

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use fovea::kernels::fourier::{SpectrumParams, spectrum};
use fovea::kernels::restore::{
    DeconvolveMethod, DeconvolveParams, DenoiseMethod, DenoiseParams, EdgeTaper, Psf, Shrink,
    Thresholding, Wavelet, deconvolve, denoise,
};
use fovea::kernels::{Image, Stop};

/// `tests/data/fourier_restore/clean.png` tiled 4 x 4 (the Python script does the same).
fn input() -> Image {
    let g = common::open("fourier_restore/clean.png").to_luma8();
    let (w, h) = (g.width() as usize, g.height() as usize);
    let raw = g.into_raw();
    Image::from_fn(4 * w, 4 * h, 1, |x, y, _| {
        f32::from(raw[(y % h) * w + (x % w)]) / 255.0
    })
}

fn benches(c: &mut Criterion) {
    let img = input();
    let mut g = c.benchmark_group("fourier_restore_1024");
    g.sample_size(10);
    g.bench_function("spectrum", |b| {
        let p = SpectrumParams {
            shift: true,
            log_image: false,
            phase: true,
        };
        b.iter(|| spectrum(&img, &p).unwrap())
    });
    let psf = Psf::Gaussian { sigma: 2.0 };
    for (name, taper) in [
        ("wiener_periodic", EdgeTaper::None),
        ("wiener_taper", EdgeTaper::Reflect),
    ] {
        let p = DeconvolveParams {
            method: DeconvolveMethod::Wiener,
            balance: 0.01,
            taper,
            ..DeconvolveParams::default()
        };
        g.bench_function(name, |b| {
            b.iter(|| deconvolve(&img, &psf, &p, Stop::never()).unwrap())
        });
    }
    for (name, wavelet) in [
        ("wavelet_db1", Wavelet::Haar),
        ("wavelet_db2", Wavelet::Db2),
    ] {
        let p = DenoiseParams {
            method: DenoiseMethod::Wavelet {
                wavelet,
                levels: None,
                shrink: Shrink::Bayes,
                thresholding: Thresholding::Soft,
            },
            sigma: None,
            clip: false,
        };
        g.bench_function(name, |b| {
            b.iter(|| denoise(&img, &p, Stop::never()).unwrap())
        });
    }
    g.finish();
}

criterion_group!(all, benches);
criterion_main!(all);
