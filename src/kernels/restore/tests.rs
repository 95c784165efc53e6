use super::deconvolve::{Canvas, convolve_direct, gradient_energy, otf};
use super::denoise::mad_sigma;
use super::*;
use crate::kernels::Padding;
use crate::kernels::{Image, KernelError, Stop, fft, image::psnr, testutil};

/// A one-channel image of uniform noise in `[0, 1)`.
fn uniform(w: usize, h: usize, seed: u64) -> Image {
    testutil::noise(w, h, 1, seed)
}

/// `n` standard normal samples.
fn gaussian_noise(n: usize, seed: u64) -> Vec<f32> {
    let mut g = testutil::normal(seed);
    (0..n).map(|_| g()).collect()
}

/// A smooth test scene with edges.
fn scene(w: usize, h: usize) -> Image {
    Image::from_fn(w, h, 1, |x, y, _| {
        let (fx, fy) = (x as f32 / w as f32, y as f32 / h as f32);
        let disc = if (fx - 0.4).powi(2) + (fy - 0.5).powi(2) < 0.06 {
            0.4
        } else {
            0.0
        };
        let bar = if (0.7..0.8).contains(&fx) { 0.3 } else { 0.0 };
        0.2 + disc + bar + 0.1 * (9.0 * fx).sin() * (5.0 * fy).cos()
    })
}

#[test]
fn psf_kernels_are_normalised_and_centred() {
    let g = Psf::Gaussian { sigma: 1.5 }.kernel().unwrap();
    assert_eq!(g.dims(), (11, 11));
    assert!((g.data().iter().sum::<f32>() - 1.0).abs() < 1e-5);
    assert!(g.get(5, 5, 0) > g.get(4, 5, 0) && (g.get(4, 5, 0) - g.get(6, 5, 0)).abs() < 1e-7);
    let m = Psf::Motion {
        length: 5.0,
        angle: 0.0,
    }
    .kernel()
    .unwrap();
    let c = m.height() / 2;
    assert!((m.data().iter().sum::<f32>() - 1.0).abs() < 1e-5);
    for y in 0..m.height() {
        for x in 0..m.width() {
            if y != c {
                assert!(m.get(x, y, 0).abs() < 1e-6);
            }
        }
    }
    // Centroid at the centre, extent 5 pixels along x.
    let cx: f32 = (0..m.width()).map(|x| x as f32 * m.get(x, c, 0)).sum();
    assert!((cx - (m.width() / 2) as f32).abs() < 1e-3);
    let v = Psf::Motion {
        length: 7.0,
        angle: 90.0,
    }
    .kernel()
    .unwrap();
    let mid = v.width() / 2;
    let col: f32 = (0..v.height()).map(|y| v.get(mid, y, 0)).sum();
    assert!((col - 1.0).abs() < 1e-4);
    assert!(matches!(
        Psf::Gaussian { sigma: 0.0 }.kernel(),
        Err(KernelError::Invalid { field, .. }) if field == "sigma"
    ));
    assert!(Psf::Kernel(Image::zeros(3, 3, 1)).kernel().is_err());
}

#[test]
fn otf_product_is_circular_convolution_by_the_definition() {
    let img = uniform(13, 10, 3);
    let k = Image::from_vec(3, 2, 1, vec![0.1, 0.5, 0.2, 0.05, 0.1, 0.05]).unwrap();
    let h = otf(&k, 13, 10);
    let mut f = fft::fft2_real(img.data(), 13, 10);
    f.iter_mut().zip(&h).for_each(|(z, t)| *z *= t);
    let fast = fft::ifft2_real(f, 13, 10);
    let slow = convolve_direct(&img, &k, Padding::Circular);
    for (a, b) in fast.iter().zip(slow.data()) {
        assert!((a - b).abs() < 1e-5);
    }
    // |D|^2 is 4 sin^2(pi u / W): 0 at DC, 8 at the (even) Nyquist corner.
    let g = gradient_energy(4, 6);
    assert_eq!(g[0], 0.0);
    assert!((g[3 * 4 + 2] - 8.0).abs() < 1e-5);
}

fn blur_circular(img: &Image, k: &Image) -> Image {
    convolve_direct(img, k, Padding::Circular)
}

#[test]
fn closed_forms_invert_an_invertible_blur() {
    let img = scene(24, 20);
    // Separable [0.2, 0.6, 0.2] has |H| >= 0.04 everywhere.
    let k1 = [0.2f32, 0.6, 0.2];
    let k = Image::from_fn(3, 3, 1, |x, y, _| k1[x] * k1[y]);
    let y = blur_circular(&img, &k);
    for method in [
        DeconvolveMethod::Wiener,
        DeconvolveMethod::Tikhonov,
        DeconvolveMethod::Gradient,
    ] {
        let p = DeconvolveParams {
            method,
            balance: 1e-7,
            taper: EdgeTaper::None,
            ..DeconvolveParams::default()
        };
        let x = deconvolve(&y, &Psf::Kernel(k.clone()), &p, Stop::never()).unwrap();
        for (a, b) in x.data().iter().zip(img.data()) {
            assert!((a - b).abs() < 2e-3, "{method:?}: {a} vs {b}");
        }
    }
}

#[test]
fn balance_trades_sharpness_for_smoothness_as_its_formula() {
    // A single frequency through Wiener: gain H / (H^2 + b) exactly.
    let (w, h) = (32, 8);
    let f0 = 4.0 / 32.0;
    let img = Image::from_fn(w, h, 1, |x, _, _| {
        (2.0 * std::f32::consts::PI * f0 * x as f32).cos()
    });
    let k = Image::from_vec(3, 1, 1, vec![0.25, 0.5, 0.25]).unwrap();
    let hval = 0.5 + 0.5 * (2.0 * std::f32::consts::PI * f0).cos();
    let y = blur_circular(&img, &k);
    let b = 0.1;
    let x = deconvolve(
        &y,
        &Psf::Kernel(k),
        &DeconvolveParams {
            balance: b,
            taper: EdgeTaper::None,
            ..DeconvolveParams::default()
        },
        Stop::never(),
    )
    .unwrap();
    let gain = hval * hval / (hval * hval + b);
    for (a, c) in x.data().iter().zip(img.data()) {
        assert!((a - gain * c).abs() < 1e-4);
    }
}

#[test]
fn edge_taper_canvas_is_the_image_plus_a_continuous_margin() {
    let img = scene(30, 20);
    let k = Psf::Gaussian { sigma: 1.0 }.kernel().unwrap();
    let c = Canvas::new(30, 20, &k, EdgeTaper::Reflect);
    assert!(c.cw >= 30 + 16 && c.ch >= 20 + 16);
    assert_eq!(c.cw, fft::good_size(c.cw));
    let canvas = c.embed(img.data());
    assert_eq!(c.crop(&canvas), img.data());
    // Right after the right border the mirror repeats the border sample.
    for y in 0..20 {
        let edge = img.get(29, y, 0);
        assert!((canvas[y * c.cw + 30] - edge).abs() < 0.05);
        // Wrapping from the last canvas column to column 0 is smooth as well.
        assert!((canvas[y * c.cw + c.cw - 1] - img.get(0, y, 0)).abs() < 0.05);
    }
}

#[test]
fn edge_taper_prevents_wrap_around_ringing() {
    // A non-periodic ramp blurred with replicated borders: deconvolving it as periodic rings at
    // the borders, the tapered canvas does not.
    let img = Image::from_fn(64, 48, 1, |x, y, _| {
        0.1 + 0.8 * x as f32 / 63.0 + 0.001 * y as f32
    });
    let psf = Psf::Gaussian { sigma: 2.0 };
    let y = convolve_direct(&img, &psf.kernel().unwrap(), Padding::Replicate);
    let run = |taper| {
        let p = DeconvolveParams {
            method: DeconvolveMethod::Gradient,
            balance: 0.001,
            taper,
            ..DeconvolveParams::default()
        };
        psnr(&deconvolve(&y, &psf, &p, Stop::never()).unwrap(), &img, 1.0).unwrap()
    };
    let (none, taper) = (run(EdgeTaper::None), run(EdgeTaper::Reflect));
    assert!(
        taper > none + 10.0,
        "taper {taper} dB vs periodic {none} dB"
    );
}

#[test]
fn richardson_lucy_sharpens_a_positive_image() {
    let img = scene(40, 32);
    let psf = Psf::Gaussian { sigma: 1.5 };
    let y = blur_circular(&img, &psf.kernel().unwrap());
    let p = DeconvolveParams {
        method: DeconvolveMethod::RichardsonLucy,
        iterations: 60,
        taper: EdgeTaper::None,
        ..DeconvolveParams::default()
    };
    let x = deconvolve(&y, &psf, &p, Stop::never()).unwrap();
    let (before, after) = (psnr(&y, &img, 1.0).unwrap(), psnr(&x, &img, 1.0).unwrap());
    assert!(after > before + 2.0, "{before} -> {after}");
    assert!(x.data().iter().all(|v| *v >= 0.0));
    let bad = DeconvolveParams { iterations: 0, ..p };
    assert!(deconvolve(&y, &psf, &bad, Stop::never()).is_err());
    let flag = std::sync::atomic::AtomicBool::new(true);
    assert_eq!(
        deconvolve(&y, &psf, &DeconvolveParams::default(), Stop::new(&flag)),
        Err(KernelError::Cancelled)
    );
}

#[test]
fn regularized_identity_prior_is_shrinkage() {
    let y = uniform(9, 7, 2);
    let lambda = 0.5;
    let r = restore_regularized(
        &y,
        None,
        None,
        &RegularizedParams {
            lambda,
            regularizer: Regularizer::Identity,
            tolerance: 1e-6,
            ..RegularizedParams::default()
        },
        Stop::never(),
    )
    .unwrap();
    assert!(r.converged && r.iterations <= 2);
    for (a, b) in r.image.data().iter().zip(y.data()) {
        assert!((a - b / (1.0 + lambda)).abs() < 1e-5);
    }
}

#[test]
fn regularized_cg_matches_a_dense_solve() {
    // Tiny problem: form M = W + lambda L densely and solve with nalgebra.
    let (w, h) = (6, 5);
    let y = uniform(w, h, 9);
    let wts = Image::from_fn(w, h, 1, |x, yy, _| {
        if (x * 3 + yy * 5) % 4 == 0 {
            0.0
        } else {
            1.0 + 0.1 * x as f32
        }
    });
    let lambda = 0.3f64;
    let n = w * h;
    let mut m = nalgebra::DMatrix::<f64>::zeros(n, n);
    let mut b = nalgebra::DVector::<f64>::zeros(n);
    for yy in 0..h {
        for x in 0..w {
            let i = yy * w + x;
            m[(i, i)] += f64::from(wts.get(x, yy, 0));
            b[i] = f64::from(wts.get(x, yy, 0) * y.get(x, yy, 0));
            for (dx, dy) in [(1usize, 0usize), (0, 1)] {
                let (nx, ny) = (x + dx, yy + dy);
                if nx < w && ny < h {
                    let j = ny * w + nx;
                    m[(i, i)] += lambda;
                    m[(j, j)] += lambda;
                    m[(i, j)] -= lambda;
                    m[(j, i)] -= lambda;
                }
            }
        }
    }
    let want = m.lu().solve(&b).unwrap();
    let r = restore_regularized(
        &y,
        Some(&wts),
        None,
        &RegularizedParams {
            lambda: lambda as f32,
            tolerance: 1e-6,
            ..RegularizedParams::default()
        },
        Stop::never(),
    )
    .unwrap();
    assert!(r.converged, "residual {}", r.residual);
    for (a, b) in r.image.data().iter().zip(want.iter()) {
        assert!((f64::from(*a) - b).abs() < 1e-4);
    }
}

#[test]
fn regularized_deblurs_with_a_psf() {
    let img = scene(48, 40);
    let psf = Psf::Gaussian { sigma: 1.5 };
    let mut y = convolve_direct(&img, &psf.kernel().unwrap(), Padding::Symmetric);
    y.data_mut()
        .iter_mut()
        .zip(gaussian_noise(48 * 40, 4))
        .for_each(|(v, n)| *v += 0.005 * n);
    let r = restore_regularized(
        &y,
        None,
        Some(&psf),
        &RegularizedParams {
            lambda: 0.002,
            tolerance: 1e-3,
            ..RegularizedParams::default()
        },
        Stop::never(),
    )
    .unwrap();
    let (before, after) = (
        psnr(&y, &img, 1.0).unwrap(),
        psnr(&r.image, &img, 1.0).unwrap(),
    );
    assert!(r.converged);
    assert!(
        after > before + 1.0,
        "{before} -> {after} after {} its",
        r.iterations
    );
}

#[test]
fn regularized_rejects_bad_input() {
    let y = uniform(5, 5, 1);
    let p = RegularizedParams::default();
    let field = |r: Result<Regularized, KernelError>| match r {
        Err(KernelError::Invalid { field, .. }) => field.to_string(),
        other => panic!("{other:?}"),
    };
    assert_eq!(
        field(restore_regularized(
            &y,
            Some(&Image::zeros(5, 5, 1)),
            None,
            &p,
            Stop::never()
        )),
        "weights"
    );
    assert_eq!(
        field(restore_regularized(
            &y,
            Some(&Image::zeros(4, 5, 1)),
            None,
            &p,
            Stop::never()
        )),
        "weights"
    );
    let zero = RegularizedParams {
        lambda: 0.0,
        ..p.clone()
    };
    assert_eq!(
        field(restore_regularized(
            &y,
            None,
            Some(&Psf::Gaussian { sigma: 1.0 }),
            &zero,
            Stop::never()
        )),
        "lambda"
    );
    let tol = RegularizedParams {
        tolerance: 0.0,
        ..p
    };
    assert_eq!(
        field(restore_regularized(&y, None, None, &tol, Stop::never())),
        "tolerance"
    );
}

#[test]
fn mad_estimates_the_noise_sigma() {
    let n = gaussian_noise(100_001, 7);
    let s = mad_sigma(&n);
    assert!((s - 1.0).abs() < 0.02, "{s}");
    assert_eq!(mad_sigma(&[0.0, 0.0]), 0.0);
    let even = mad_sigma(&[1.0, -2.0, 3.0, 4.0]);
    assert!((even - 2.5 / 0.674_489_75).abs() < 1e-5);
}

#[test]
fn prior_denoiser_is_its_closed_form() {
    let img = uniform(16, 12, 5);
    let sigma = 0.1f32;
    let out = denoise(
        &img,
        &DenoiseParams {
            method: DenoiseMethod::Prior { radius: 0 },
            sigma: Some(sigma),
            clip: false,
        },
        Stop::never(),
    )
    .unwrap();
    let n = img.data().len() as f64;
    let mu = img.data().iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = img
        .data()
        .iter()
        .map(|&v| (f64::from(v) - mu).powi(2))
        .sum::<f64>()
        / n;
    let vp = var - f64::from(sigma).powi(2);
    let s2 = f64::from(sigma).powi(2);
    for (a, y) in out.data().iter().zip(img.data()) {
        let want = (vp * f64::from(*y) + s2 * mu) / (vp + s2);
        assert!((f64::from(*a) - want).abs() < 1e-5);
    }
}

#[test]
fn denoisers_improve_a_noisy_scene() {
    let img = scene(64, 64);
    let mut noisy = img.clone();
    noisy
        .data_mut()
        .iter_mut()
        .zip(gaussian_noise(64 * 64, 11))
        .for_each(|(v, n)| *v += 0.08 * n);
    let before = psnr(&noisy, &img, 1.0).unwrap();
    let methods = [
        DenoiseMethod::Prior { radius: 2 },
        DenoiseMethod::Wavelet {
            wavelet: Wavelet::Haar,
            levels: None,
            shrink: Shrink::Bayes,
            thresholding: Thresholding::Soft,
        },
        DenoiseMethod::Wavelet {
            wavelet: Wavelet::Db4,
            levels: Some(3),
            shrink: Shrink::Visu,
            thresholding: Thresholding::Soft,
        },
        DenoiseMethod::Wavelet {
            wavelet: Wavelet::Db2,
            levels: Some(2),
            shrink: Shrink::Bayes,
            thresholding: Thresholding::Hard,
        },
    ];
    for method in methods {
        let p = DenoiseParams {
            method: method.clone(),
            ..DenoiseParams::default()
        };
        let out = denoise(&noisy, &p, Stop::never()).unwrap();
        let after = psnr(&out, &img, 1.0).unwrap();
        assert!(after > before + 3.0, "{method:?}: {before} -> {after}");
    }
    let bad = DenoiseParams {
        sigma: Some(-1.0),
        ..DenoiseParams::default()
    };
    assert!(denoise(&noisy, &bad, Stop::never()).is_err());
}
