//! Acceptance tests of the restoration kernels on a real image against committed scikit-image
//! figures (see tests/data/fourier_restore/SOURCE.md and bench/fourier_restore_fixture.py).

mod common;

use fovea::kernels::image::psnr;
use fovea::kernels::restore::{
    DeconvolveMethod, DeconvolveParams, DenoiseMethod, DenoiseParams, EdgeTaper, Psf,
    RegularizedParams, Regularizer, Shrink, Thresholding, Wavelet, deconvolve, denoise,
    restore_regularized,
};
use fovea::kernels::{Image, Stop};

const BALANCES: [f32; 5] = [0.001, 0.003, 0.01, 0.03, 0.1];

fn load8(name: &str) -> Image {
    common::load_gray(format!("fourier_restore/{name}"))
}

/// 16-bit encoding of the fixture: `v = p / 65535 * 1.5 - 0.25`.
fn load16(name: &str) -> Image {
    let g = common::open(format!("fourier_restore/{name}")).to_luma16();
    let (w, h) = g.dimensions();
    let data = g
        .into_raw()
        .iter()
        .map(|&v| (f64::from(v) / 65535.0 * 1.5 - 0.25) as f32)
        .collect();
    Image::from_vec(w as usize, h as usize, 1, data).unwrap()
}

fn skimage_figure(key: &str) -> f64 {
    let text =
        std::fs::read_to_string(common::data("fourier_restore/skimage_restore.txt")).unwrap();
    text.lines()
        .find_map(|l| {
            let mut it = l.split_whitespace();
            (it.next() == Some(key)).then(|| it.next().unwrap().parse().unwrap())
        })
        .unwrap_or_else(|| panic!("{key} missing from skimage_restore.txt"))
}

fn psf() -> Psf {
    Psf::Gaussian { sigma: 2.0 }
}

fn best_deconvolution(method: DeconvolveMethod, blurred: &Image, clean: &Image) -> (f64, f32) {
    BALANCES
        .iter()
        .map(|&balance| {
            let p = DeconvolveParams {
                method,
                balance,
                taper: EdgeTaper::Reflect,
                clip: true,
                ..DeconvolveParams::default()
            };
            let out = deconvolve(blurred, &psf(), &p, Stop::never()).unwrap();
            (psnr(&out, clean, 1.0).unwrap(), balance)
        })
        .fold(
            (f64::NEG_INFINITY, 0.0),
            |a, b| if b.0 > a.0 { b } else { a },
        )
}

#[test]
fn wiener_is_within_a_tenth_of_a_db_of_scikit_image() {
    let (clean, blurred) = (load8("clean.png"), load16("blurred.png"));
    let theirs = skimage_figure("wiener_best");
    let (ours, balance) = best_deconvolution(DeconvolveMethod::Wiener, &blurred, &clean);
    println!("wiener: ours {ours:.3} dB (balance {balance}), scikit-image {theirs:.3} dB");
    assert!(ours >= theirs - 0.1, "ours {ours} vs scikit-image {theirs}");
}

#[test]
fn gradient_deconvolution_gains_over_the_blurred_input() {
    let (clean, blurred) = (load8("clean.png"), load16("blurred.png"));
    let before = psnr(&blurred, &clean, 1.0).unwrap();
    assert!((before - skimage_figure("blurred_input")).abs() < 0.01);
    let (after, balance) = best_deconvolution(DeconvolveMethod::Gradient, &blurred, &clean);
    println!("gradient: {before:.3} -> {after:.3} dB (balance {balance})");
    assert!(after > before + 1.0);
}

/// Seeded 30% missing-pixel mask (1 = known).
fn mask(w: usize, h: usize) -> Image {
    let mut rng = common::Lcg::new(12345);
    Image::from_fn(w, h, 1, |_, _, _| {
        if (rng.next_u64() >> 33) % 100 < 30 {
            0.0
        } else {
            1.0
        }
    })
}

/// Each missing pixel takes the value of the nearest known pixel (Euclidean, first found on
/// ties in raster order of the search window).
fn nearest_fill(y: &Image, m: &Image) -> Image {
    let (w, h) = y.dims();
    Image::from_fn(w, h, 1, |x, yy, _| {
        if m.get(x, yy, 0) > 0.0 {
            return y.get(x, yy, 0);
        }
        let mut r = 1usize;
        loop {
            let mut best: Option<(usize, f32)> = None;
            for j in yy.saturating_sub(r)..(yy + r + 1).min(h) {
                for i in x.saturating_sub(r)..(x + r + 1).min(w) {
                    if m.get(i, j, 0) > 0.0 {
                        let d = (i as isize - x as isize).pow(2) as usize
                            + (j as isize - yy as isize).pow(2) as usize;
                        if best.is_none_or(|(bd, _)| d < bd) {
                            best = Some((d, y.get(i, j, 0)));
                        }
                    }
                }
            }
            // A hit within the ring radius r is the nearest once d <= r^2.
            if let Some((d, v)) = best
                && d <= r * r
            {
                return v;
            }
            r += 1;
        }
    })
}

fn masked(y: &Image, m: &Image) -> Image {
    let mut out = y.clone();
    out.data_mut()
        .iter_mut()
        .zip(m.data())
        .for_each(|(v, k)| *v *= k);
    out
}

#[test]
fn cg_inpainting_beats_nearest_neighbour_filling() {
    let clean = load8("clean.png");
    let m = mask(clean.width(), clean.height());
    let y = masked(&clean, &m);
    let nn = psnr(&nearest_fill(&y, &m), &clean, 1.0).unwrap();
    let r = restore_regularized(
        &y,
        Some(&m),
        None,
        &RegularizedParams {
            lambda: 0.05,
            regularizer: Regularizer::Gradient,
            max_iterations: 1000,
            tolerance: 1e-4,
        },
        Stop::never(),
    )
    .unwrap();
    let ours = psnr(&r.image, &clean, 1.0).unwrap();
    println!(
        "inpainting: nearest {nn:.3} dB, CG {ours:.3} dB ({} iterations, residual {:.2e})",
        r.iterations, r.residual
    );
    assert!(r.converged && r.residual <= 1e-4);
    assert!(ours > nn + 0.5);
}

#[test]
fn cg_deblurring_with_missing_pixels_beats_nearest_neighbour_filling() {
    let (clean, blurred) = (load8("clean.png"), load16("blurred.png"));
    let m = mask(clean.width(), clean.height());
    let y = masked(&blurred, &m);
    let nn = psnr(&nearest_fill(&y, &m), &clean, 1.0).unwrap();
    let r = restore_regularized(
        &y,
        Some(&m),
        Some(&psf()),
        &RegularizedParams {
            lambda: 0.003,
            regularizer: Regularizer::Gradient,
            max_iterations: 1000,
            tolerance: 1e-3,
        },
        Stop::never(),
    )
    .unwrap();
    let ours = psnr(&r.image, &clean, 1.0).unwrap();
    println!(
        "deblur + inpaint: nearest {nn:.3} dB, CG {ours:.3} dB ({} iterations, residual {:.2e})",
        r.iterations, r.residual
    );
    assert!(r.converged);
    assert!(ours > nn + 1.0);
}

#[test]
fn wavelet_denoising_is_within_0_2_db_of_scikit_image() {
    let (clean, noisy) = (load8("clean.png"), load16("noisy08.png"));
    for (wavelet, key) in [
        (Wavelet::Haar, "wavelet_bayes_db1"),
        (Wavelet::Db2, "wavelet_bayes_db2"),
        (Wavelet::Db3, "wavelet_bayes_db3"),
        (Wavelet::Db4, "wavelet_bayes_db4"),
    ] {
        let p = DenoiseParams {
            method: DenoiseMethod::Wavelet {
                wavelet,
                levels: None,
                shrink: Shrink::Bayes,
                thresholding: Thresholding::Soft,
            },
            sigma: None,
            clip: true,
        };
        let out = denoise(&noisy, &p, Stop::never()).unwrap();
        let ours = psnr(&out, &clean, 1.0).unwrap();
        let theirs = skimage_figure(key);
        // Without clipping the output is scikit-image's own (same transform, same thresholds).
        let unclipped = DenoiseParams { clip: false, ..p };
        let same = psnr(
            &denoise(&noisy, &unclipped, Stop::never()).unwrap(),
            &clean,
            1.0,
        )
        .unwrap();
        println!("{key}: ours {ours:.3} dB (unclipped {same:.3}), scikit-image {theirs:.3} dB");
        assert!(ours >= theirs - 0.2, "{key}: {ours} vs {theirs}");
        assert!(
            (same - theirs).abs() < 0.01,
            "{key}: unclipped {same} vs {theirs}"
        );
    }
}
