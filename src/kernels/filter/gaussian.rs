//! Gaussian blur.
//!
//! `G_sigma * I` with the sampled, normalised kernel
//! `g[k] = exp(-k^2 / (2 sigma^2)) / sum_m exp(-m^2 / (2 sigma^2))`, `k = -r..=r`, applied as two
//! 1-D passes (rows, then columns; the order does not change the result, the passes commute).
//!
//! Radius rule: OpenCV's for floating-point images (`createGaussianKernels`): the kernel size is
//! `ksize = round(8 sigma + 1) | 1` (rounding half to even, as `cvRound`), so
//! `r = (ksize - 1) / 2`, about `4 sigma` (`sigma = 1 -> r = 4`, `sigma = 3 -> r = 12`). With the
//! same taps (computed in `f64`, like `getGaussianKernel`) the result matches
//! `cv2.GaussianBlur(img_f32, (0, 0), sigma, borderType=BORDER_REFLECT_101)` under
//! [`Padding::Reflect`] to float rounding. Any [`Padding`] is accepted; the output has the
//! input's size and channels (each channel blurred independently).

use crate::kernels::Padding;
use crate::kernels::filter::separable::{Window, correlate_separable};
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};

/// The accepted `sigma` (pixels), `(0, 100]`: at 100 the kernel has 801 taps (the filter
/// buffers about `(8 sigma)^2` samples per thread). Every Gaussian-based kernel (blur, unsharp,
/// derivative of Gaussian, Canny's smoothing) uses it.
pub const SIGMA: Range = Range::positive(100.0);

/// The normalised sampled Gaussian `g[k + r] ∝ exp(-k^2 / (2 sigma^2))`, `k = -r..=r`
/// (length `2r + 1`, sums to 1). `sigma` must be positive (a non-positive or NaN `sigma` gives
/// the unit impulse).
pub fn gaussian_kernel_1d(sigma: f32, radius: usize) -> Vec<f32> {
    let n = 2 * radius + 1;
    if sigma.is_nan() || sigma <= 0.0 {
        let mut k = vec![0.0; n];
        k[radius] = 1.0;
        return k;
    }
    let s = f64::from(sigma);
    let scale = -0.5 / (s * s);
    let raw: Vec<f64> = (0..n)
        .map(|i| {
            let x = i as f64 - radius as f64;
            (scale * x * x).exp()
        })
        .collect();
    let sum: f64 = raw.iter().sum();
    raw.iter().map(|v| (v / sum) as f32).collect()
}

/// Radius of the Gaussian used by [`gaussian_blur`]: OpenCV's float rule,
/// `(round_half_even(8 sigma + 1) | 1 - 1) / 2` (about `4 sigma`, at least 0).
pub fn gaussian_radius(sigma: f32) -> usize {
    if sigma.is_nan() || sigma <= 0.0 {
        return 0;
    }
    let ksize = (f64::from(sigma) * 8.0 + 1.0).round_ties_even().min(1.0e9) as usize | 1;
    (ksize - 1) / 2
}

/// Checks `sigma` in [`SIGMA`] under the request field `field`.
pub fn check_sigma(field: &'static str, sigma: f32) -> Result<(), KernelError> {
    SIGMA.check(field, sigma).map(|_| ())
}

/// Checks a padding's constant is finite (field `padding`).
pub fn check_padding(padding: Padding) -> Result<(), KernelError> {
    if let Padding::Constant(v) = padding
        && !v.is_finite()
    {
        return Err(KernelError::invalid(
            "padding",
            format!("constant must be finite, got {v}"),
        ));
    }
    Ok(())
}

/// Gaussian blur of every channel with standard deviation `sigma` pixels (both axes), radius
/// [`gaussian_radius`], borders by `padding`. Errors: `sigma` outside `(0, 100]`, a non-finite
/// constant padding, an empty image.
pub fn gaussian_blur(
    img: &Image,
    sigma: f32,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    gaussian_blur_xy(img, sigma, sigma, padding, stop)
}

/// Anisotropic Gaussian blur: `sigma_x` along rows, `sigma_y` along columns (each with its own
/// [`gaussian_radius`]).
pub fn gaussian_blur_xy(
    img: &Image,
    sigma_x: f32,
    sigma_y: f32,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    check_sigma("sigma", sigma_x)?;
    check_sigma("sigma_y", sigma_y)?;
    check_padding(padding)?;
    let (rx, ry) = (gaussian_radius(sigma_x), gaussian_radius(sigma_y));
    let gx = gaussian_kernel_1d(sigma_x, rx);
    let gy = gaussian_kernel_1d(sigma_y, ry);
    let win = Window::centred(img.width(), img.height(), gx.len(), gy.len());
    correlate_separable(img, &gx, &gy, &win, padding, stop)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::filter::separable::correlate_reference;
    use crate::kernels::testutil::noise;
    use proptest::prelude::*;

    #[test]
    fn radius_follows_opencv_float_rule() {
        // ksize = round(8 sigma + 1) | 1 (OpenCV, CV_32F).
        assert_eq!(gaussian_radius(0.5), 2);
        assert_eq!(gaussian_radius(1.0), 4);
        assert_eq!(gaussian_radius(1.5), 6);
        assert_eq!(gaussian_radius(3.0), 12);
        assert_eq!(gaussian_radius(0.1), 1);
        assert_eq!(gaussian_radius(0.0), 0);
    }

    #[test]
    fn kernel_is_normalised_symmetric_and_gaussian() {
        let k = gaussian_kernel_1d(2.0, 8);
        assert_eq!(k.len(), 17);
        assert!((k.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        for i in 0..8 {
            assert_eq!(k[i], k[16 - i]);
        }
        // Ratio of neighbours is exp(-(2k+1)/(2 sigma^2)).
        let r = k[9] / k[8];
        assert!((r - (-1.0f32 / 8.0).exp()).abs() < 1e-6);
    }

    #[test]
    fn blur_matches_the_2d_reference_for_every_padding() {
        let img = noise(17, 11, 3, 5);
        for pad in [
            Padding::Zero,
            Padding::Constant(0.3),
            Padding::Replicate,
            Padding::Circular,
            Padding::Reflect,
            Padding::Symmetric,
        ] {
            let sigma = 1.3;
            let g = gaussian_kernel_1d(sigma, gaussian_radius(sigma));
            let taps: Vec<f32> = g
                .iter()
                .flat_map(|a| g.iter().map(move |b| a * b))
                .collect();
            let win = Window::centred(17, 11, g.len(), g.len());
            let r = correlate_reference(&img, &taps, &win, pad);
            let b = gaussian_blur(&img, sigma, pad, Stop::never()).unwrap();
            let d = r
                .data()
                .iter()
                .zip(b.data())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            assert!(d < 1e-5, "{pad:?}: {d}");
        }
    }

    #[test]
    fn bad_sigma_names_the_field() {
        let img = Image::zeros(4, 4, 1);
        for s in [0.0, -1.0, f32::NAN, 200.0] {
            match gaussian_blur(&img, s, Padding::Reflect, Stop::never()) {
                Err(KernelError::Invalid { field, .. }) => assert_eq!(field, "sigma"),
                other => panic!("{s}: {other:?}"),
            }
        }
        assert!(gaussian_blur(&Image::zeros(0, 3, 1), 1.0, Padding::Zero, Stop::never()).is_err());
    }

    #[test]
    fn impulse_response_is_the_outer_product() {
        let mut img = Image::zeros(31, 31, 1);
        img.set(15, 15, 0, 1.0);
        let sigma = 2.0;
        let out = gaussian_blur(&img, sigma, Padding::Zero, Stop::never()).unwrap();
        let g = gaussian_kernel_1d(sigma, gaussian_radius(sigma));
        for y in 7..24 {
            for x in 7..24 {
                let e = g[y - 7] * g[x - 7];
                assert!((out.get(x, y, 0) - e).abs() < 1e-7);
            }
        }
        assert_eq!(out.get(6, 15, 0), 0.0);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        #[test]
        fn constant_stays_constant(v in -5.0f32..5.0, sigma in 0.3f32..6.0, w in 1usize..20, h in 1usize..20,
                                   pad in 0usize..5) {
            let pads = [Padding::Replicate, Padding::Circular, Padding::Reflect, Padding::Symmetric,
                        Padding::Constant(v)];
            let img = Image::filled(w, h, 2, v);
            let out = gaussian_blur(&img, sigma, pads[pad], Stop::never()).unwrap();
            for &o in out.data() {
                prop_assert!((o - v).abs() <= 1e-5 * (1.0 + v.abs()));
            }
        }

        #[test]
        fn blur_stays_within_min_max(seed in 0u64..1000, sigma in 0.3f32..5.0, w in 1usize..24, h in 1usize..24) {
            let img = noise(w, h, 1, seed);
            let (lo, hi) = img.min_max();
            let out = gaussian_blur(&img, sigma, Padding::Reflect, Stop::never()).unwrap();
            let (olo, ohi) = out.min_max();
            prop_assert!(olo >= lo - 1e-5 && ohi <= hi + 1e-5);
        }
    }
}
