//! Filtering: pixelwise operations, convolution, Gaussian, derivatives and edges, rank filters,
//! morphology, bilateral, Hough transforms, pyramids.

pub mod border;
pub mod convolve;
pub mod derivative;
pub mod edges;
pub mod gaussian;
pub mod separable;
pub mod translate;
pub mod unsharp;

pub use border::Padding;
pub mod pyramid;
pub mod resize;

pub use pyramid::{gaussian_pyramid, laplacian_pyramid, pyr_down, pyr_up, reconstruct_laplacian};
pub use resize::{Interpolation, resize};
pub mod hough;
pub use hough::{
    HoughCircle, HoughCirclesParams, HoughLine, HoughLines, HoughLinesParams, draw_circles_overlay,
    draw_lines_overlay, hough_circles, hough_lines,
};
