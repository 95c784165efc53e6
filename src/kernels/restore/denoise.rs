//! Denoising of additive white Gaussian noise: a Gaussian pixel prior (closed-form MAP) and
//! wavelet shrinkage (as scikit-image `denoise_wavelet`).
//!
//! Multi-channel images are denoised plane by plane, each plane with its own noise estimate.
//! When `sigma` is not given it is estimated per plane as `median(|d|) / 0.6745` over the
//! non-zero coefficients `d` of the finest diagonal wavelet subband (the MAD estimator of
//! Donoho and Johnstone): of the chosen wavelet's decomposition for the wavelet method (as
//! scikit-image's `_wavelet_threshold`), of a one-level db2 decomposition for the prior
//! method (as scikit-image's `estimate_sigma`).

use crate::kernels::range::Range;
use crate::kernels::restore::wavelet::{Wavelet, WaveletPyramid, dwt2, idwt2};
use crate::kernels::{Image, KernelError, Stop};

/// Accepted noise standard deviation `sigma` (sample units: 1 is full scale, so 10 already
/// buries any image).
pub const SIGMA: Range = Range::closed(0.0, 10.0);
/// Accepted window `radius` of [`DenoiseMethod::Prior`] (pixels; 0 = global statistics).
pub const RADIUS: Range = Range::int(0, 100);
/// Accepted wavelet `levels`; the image also caps them at its wavelet's
/// `max_level(min(W, H))` (at most 16 for images up to 65536 pixels a side).
pub const LEVELS: Range = Range::int(1, 16);

/// `Phi^{-1}(3/4)`: the MAD of a standard normal.
const MAD_TO_SIGMA: f64 = 0.674_489_750_196_081_7;

/// Threshold rule of the wavelet method.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shrink {
    /// BayesShrink (Chang, Yu, Vetterli 2000): one threshold per subband,
    /// `T = sigma^2 / sqrt(max(mean(d^2) - sigma^2, eps))`.
    Bayes,
    /// VisuShrink: the universal threshold `T = sigma sqrt(2 ln N)`, `N` the pixel count, on
    /// every subband.
    Visu,
}

/// Soft or hard thresholding of the detail coefficients.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Thresholding {
    /// `sign(d) max(|d| - T, 0)`.
    Soft,
    /// `d` where `|d| > T`, else 0.
    Hard,
}

/// The denoising method.
#[derive(Clone, Debug, PartialEq)]
pub enum DenoiseMethod {
    /// Independent Gaussian prior per pixel, `x ~ N(mu, sigma_p^2)`, with the observation
    /// `y = x + n`, `n ~ N(0, sigma^2)`: the MAP (= posterior mean) is
    /// `x = (sigma_p^2 y + sigma^2 mu) / (sigma_p^2 + sigma^2)`.
    /// `mu` and `sigma_p^2` are estimated from the data in a `(2 radius + 1)^2` window around
    /// each pixel (replicated borders): `mu` = local mean of `y`,
    /// `sigma_p^2 = max(local var(y) - sigma^2, 0)` (the local Wiener / Lee filter). `radius = 0` uses the whole image
    /// (one global mean and variance).
    Prior {
        /// Window radius in pixels, in [`RADIUS`]; 0 = global statistics.
        radius: usize,
    },
    /// Wavelet shrinkage of the detail subbands, the approximation kept.
    Wavelet {
        /// Wavelet family.
        wavelet: Wavelet,
        /// Decomposition levels; `None` = scikit-image's default
        /// `max(max_level(min(W, H)) - 3, 1)`.
        levels: Option<usize>,
        /// Threshold rule.
        shrink: Shrink,
        /// Soft or hard.
        thresholding: Thresholding,
    },
}

/// Settings of [`denoise`].
#[derive(Clone, Debug, PartialEq)]
pub struct DenoiseParams {
    /// Method.
    pub method: DenoiseMethod,
    /// Noise standard deviation (same unit as the samples), in [`SIGMA`]; `None` = estimated
    /// (MAD).
    pub sigma: Option<f32>,
    /// Clip the output to [0, 1] when the input has no negative sample, to [-1, 1] otherwise
    /// (what scikit-image's `denoise_wavelet` did for every input before 0.19; current
    /// versions clip integer inputs only, so `false` reproduces it on float data exactly).
    pub clip: bool,
}

impl Default for DenoiseParams {
    fn default() -> Self {
        Self {
            method: DenoiseMethod::Wavelet {
                wavelet: Wavelet::Haar,
                levels: None,
                shrink: Shrink::Bayes,
                thresholding: Thresholding::Soft,
            },
            sigma: None,
            clip: true,
        }
    }
}

/// `median(|d|) / 0.6745` over the non-zero samples of `d` (0 when all vanish).
pub fn mad_sigma(d: &[f32]) -> f32 {
    let mut a: Vec<f32> = d.iter().filter(|v| **v != 0.0).map(|v| v.abs()).collect();
    if a.is_empty() {
        return 0.0;
    }
    let n = a.len();
    let mid = n / 2;
    let (lower, &mut m, _) = a.select_nth_unstable_by(mid, f32::total_cmp);
    let med = if n % 2 == 1 {
        m
    } else {
        // Mean of the two middle values: the largest of the lower half and the pivot.
        0.5 * (lower.iter().copied().fold(f32::NEG_INFINITY, f32::max) + m)
    };
    (f64::from(med) / MAD_TO_SIGMA) as f32
}

/// Noise sigma of a plane as scikit-image `estimate_sigma`: MAD of the one-level db2
/// diagonal subband.
pub fn estimate_sigma(plane: &Image) -> Result<f32, KernelError> {
    let p = dwt2(plane, Wavelet::Db2, 1)?;
    Ok(mad_sigma(p.levels[0].diagonal.data()))
}

fn threshold(band: &mut Image, t: f32, mode: Thresholding) {
    band.data_mut().iter_mut().for_each(|d| {
        *d = match mode {
            Thresholding::Soft => d.signum() * (d.abs() - t).max(0.0),
            Thresholding::Hard => {
                if d.abs() > t {
                    *d
                } else {
                    0.0
                }
            }
        }
    });
}

fn bayes_threshold(band: &Image, var: f64) -> f32 {
    let n = band.data().len().max(1) as f64;
    let dvar = band
        .data()
        .iter()
        .map(|&d| f64::from(d) * f64::from(d))
        .sum::<f64>()
        / n;
    (var / (dvar - var).max(f64::from(f32::EPSILON)).sqrt()) as f32
}

fn wavelet_plane(
    plane: &Image,
    sigma: Option<f32>,
    wavelet: Wavelet,
    levels: Option<usize>,
    shrink: Shrink,
    mode: Thresholding,
) -> Result<Image, KernelError> {
    let (w, h) = plane.dims();
    let levels = levels.unwrap_or_else(|| wavelet.max_level(w.min(h)).saturating_sub(3).max(1));
    let mut p: WaveletPyramid = dwt2(plane, wavelet, levels)?;
    let sigma = match sigma {
        Some(s) => s,
        None => mad_sigma(p.levels[0].diagonal.data()),
    };
    let var = f64::from(sigma) * f64::from(sigma);
    let visu = (f64::from(sigma) * (2.0 * ((w * h) as f64).ln()).sqrt()) as f32;
    for level in &mut p.levels {
        for band in [
            &mut level.horizontal,
            &mut level.vertical,
            &mut level.diagonal,
        ] {
            let t = match shrink {
                Shrink::Bayes => bayes_threshold(band, var),
                Shrink::Visu => visu,
            };
            threshold(band, t, mode);
        }
    }
    idwt2(&p)
}

/// Sums over `(2r+1)^2` windows with replicated borders, by a summed-area table.
fn box_mean(v: &[f64], w: usize, h: usize, r: usize) -> Vec<f64> {
    // Separable running sums on the replicated extension.
    let mut tmp = vec![0.0f64; w * h];
    let k = (2 * r + 1) as f64;
    for y in 0..h {
        let row = &v[y * w..(y + 1) * w];
        let at = |i: isize| row[i.clamp(0, w as isize - 1) as usize];
        let mut s: f64 = (-(r as isize)..=r as isize).map(at).sum();
        for x in 0..w {
            tmp[y * w + x] = s / k;
            s += at(x as isize + r as isize + 1) - at(x as isize - r as isize);
        }
    }
    let mut out = vec![0.0f64; w * h];
    for x in 0..w {
        let at = |i: isize| tmp[i.clamp(0, h as isize - 1) as usize * w + x];
        let mut s: f64 = (-(r as isize)..=r as isize).map(at).sum();
        for y in 0..h {
            out[y * w + x] = s / k;
            s += at(y as isize + r as isize + 1) - at(y as isize - r as isize);
        }
    }
    out
}

fn prior_plane(plane: &Image, sigma: f32, radius: usize) -> Result<Image, KernelError> {
    let (w, h) = plane.dims();
    let y: Vec<f64> = plane.data().iter().map(|&v| f64::from(v)).collect();
    let var_n = f64::from(sigma) * f64::from(sigma);
    let (mu, m2): (Vec<f64>, Vec<f64>) = if radius == 0 {
        let n = y.len() as f64;
        let m = y.iter().sum::<f64>() / n;
        let s2 = y.iter().map(|v| v * v).sum::<f64>() / n;
        (vec![m; y.len()], vec![s2; y.len()])
    } else {
        let sq: Vec<f64> = y.iter().map(|v| v * v).collect();
        (box_mean(&y, w, h, radius), box_mean(&sq, w, h, radius))
    };
    let out = y
        .iter()
        .zip(mu.iter().zip(&m2))
        .map(|(&yv, (&m, &s2))| {
            let var_p = (s2 - m * m - var_n).max(0.0);
            let denom = var_p + var_n;
            if denom <= 0.0 {
                yv as f32
            } else {
                ((var_p * yv + var_n * m) / denom) as f32
            }
        })
        .collect();
    Image::from_vec(w, h, 1, out)
}

/// Denoises every plane of `img` (see [`DenoiseMethod`]).
pub fn denoise(img: &Image, params: &DenoiseParams, stop: Stop<'_>) -> Result<Image, KernelError> {
    let (w, h) = img.dims();
    if w == 0 || h == 0 {
        return Err(KernelError::invalid("image", "is empty"));
    }
    if let Some(s) = params.sigma {
        SIGMA.check("sigma", s)?;
    }
    if let DenoiseMethod::Prior { radius } = params.method {
        RADIUS.check("radius", radius)?;
    }
    if let DenoiseMethod::Wavelet {
        wavelet,
        levels: Some(l),
        ..
    } = params.method
    {
        LEVELS.check("levels", l)?;
        let max = wavelet.max_level(w.min(h)).max(1);
        if l > max {
            return Err(KernelError::invalid(
                "levels",
                format!("must be at most {max} for a {w} x {h} image, got {l}"),
            ));
        }
    }
    let negative = img.data().iter().any(|v| *v < 0.0);
    let mut out = img.map_planes(|plane| {
        stop.check()?;
        match &params.method {
            DenoiseMethod::Prior { radius } => {
                let sigma = match params.sigma {
                    Some(s) => s,
                    None => estimate_sigma(plane)?,
                };
                prior_plane(plane, sigma, *radius)
            }
            DenoiseMethod::Wavelet {
                wavelet,
                levels,
                shrink,
                thresholding,
            } => wavelet_plane(
                plane,
                params.sigma,
                *wavelet,
                *levels,
                *shrink,
                *thresholding,
            ),
        }
    })?;
    if params.clip {
        let lo = if negative { -1.0 } else { 0.0 };
        out.data_mut()
            .iter_mut()
            .for_each(|v| *v = v.clamp(lo, 1.0));
    }
    Ok(out)
}
