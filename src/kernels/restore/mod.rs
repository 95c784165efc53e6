//! Restoration: deconvolution, regularised restoration by conjugate gradients, denoising.
