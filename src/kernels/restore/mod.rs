//! Restoration: deconvolution, regularised restoration by conjugate gradients, denoising.

pub mod wavelet;
