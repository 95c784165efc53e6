//! Filtering: pixelwise operations, convolution, Gaussian, derivatives and edges, rank filters,
//! morphology, bilateral, Hough transforms, pyramids.

pub mod border;

pub use border::Padding;
pub mod footprint;
pub mod pixelwise;
pub mod rank;

pub use footprint::{Footprint, FootprintShape};
pub use pixelwise::{GrayWeights, grayscale};
pub use rank::{RankOp, rank_filter};
pub mod morphology;
pub use morphology::{MorphOp, morphology};
pub mod equalize;
pub use equalize::{ClaheParams, EqualizeParams, equalize};
pub mod bilateral;
pub use bilateral::{BilateralMethod, BilateralParams, bilateral};
