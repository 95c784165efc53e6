//! Filtering: pixelwise operations, convolution, Gaussian, derivatives and edges, rank filters,
//! morphology, bilateral, Hough transforms, pyramids.

pub mod bilateral;
pub mod border;
pub mod convolve;
pub mod derivative;
pub mod edges;
pub mod equalize;
pub mod footprint;
pub mod gaussian;
pub mod gaussian8;
pub mod hough;
pub mod morphology;
pub mod pixelwise;
pub mod pyramid;
pub mod rank;
pub mod resize;
pub mod separable;
pub mod translate;
pub mod unsharp;

pub use bilateral::{BilateralMethod, BilateralParams, bilateral};
pub use border::Padding;
pub use equalize::{ClaheParams, EqualizeParams, equalize};
pub use footprint::{Footprint, FootprintShape};
pub use hough::{
    HoughCircle, HoughCirclesParams, HoughLine, HoughLines, HoughLinesParams, draw_circles_overlay,
    draw_lines_overlay, hough_circles, hough_lines,
};
pub use morphology::{MorphOp, morphology};
pub use pixelwise::{GrayWeights, grayscale};
pub use pyramid::{gaussian_pyramid, laplacian_pyramid, pyr_down, pyr_up, reconstruct_laplacian};
pub use rank::{RankOp, rank_filter};
pub use resize::{Interpolation, resize};
