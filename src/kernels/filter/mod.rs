//! Filtering: pixelwise operations, convolution, Gaussian, derivatives, rank filters,
//! morphology, bilateral, equalisation.
//!
//! Borders follow [`crate::kernels::border`]; resampling and pyramids are in
//! [`crate::kernels::warp`], edges and Hough transforms in [`crate::kernels::features`].

pub mod bilateral;
pub mod convolve;
pub mod derivative;
pub mod equalize;
pub mod footprint;
pub mod gaussian;
pub mod gaussian8;
pub mod morphology;
pub mod pixelwise;
pub mod rank;
pub mod separable;
pub mod unsharp;

pub use bilateral::{BilateralMethod, BilateralParams, bilateral};
pub use equalize::{ClaheParams, EqualizeParams, equalize};
pub use footprint::{Footprint, FootprintShape};
pub use morphology::{MorphOp, morphology};
pub use pixelwise::{GrayWeights, grayscale};
pub use rank::{RankOp, rank_filter};
