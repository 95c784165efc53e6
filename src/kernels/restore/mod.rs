//! Restoration: deconvolution, regularised restoration by conjugate gradients, denoising.
//!
//! - [`deconvolve`]: known PSF, Wiener / Tikhonov / gradient-regularised closed forms in the
//!   Fourier domain, Richardson-Lucy; edge tapering against wrap-around ringing.
//! - [`restore_regularized`]: weighted least squares with a gradient or identity prior by
//!   conjugate gradients (deblurring and inpainting).
//! - [`denoise`]: Gaussian pixel prior (local Wiener), wavelet shrinkage (BayesShrink,
//!   VisuShrink).
//! - [`wavelet`]: the reusable 2-D DWT.

pub mod deconvolve;
pub mod denoise;
pub mod regularized;
pub mod wavelet;

pub use deconvolve::{DeconvolveMethod, DeconvolveParams, EdgeTaper, Psf, deconvolve};
pub use denoise::{DenoiseMethod, DenoiseParams, Shrink, Thresholding, denoise};
pub use regularized::{Regularized, RegularizedParams, Regularizer, restore_regularized};
pub use wavelet::{Wavelet, WaveletLevel, WaveletPyramid, dwt2, idwt2};

#[cfg(test)]
mod tests;
