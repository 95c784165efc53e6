//! Resampling and warping: resize, sub-pixel translation, Gaussian and Laplacian pyramids,
//! warping by a 3x3 matrix (homographies), remapping by a table of source positions.
//!
//! Coordinates follow [`crate::kernels::Image`]: `x` to the right, `y` down, origin at the centre
//! of the top-left pixel. Samples outside the image come from a [`crate::kernels::Padding`]
//! where a kernel takes one, else from the fixed border rule its module documents (OpenCV's).

mod bytes;
pub mod perspective;
pub mod pyramid;
pub mod resize;
pub mod translate;

pub use perspective::{WarpParams, WarpSampling, remap, warp_perspective, warp_perspective8};
pub use pyramid::{
    gaussian_pyramid, gaussian_pyramid8, laplacian_pyramid, pyr_down, pyr_down8, pyr_up,
    reconstruct_laplacian,
};
pub use resize::{Interpolation, resize, resize8};
pub use translate::{TranslateParams, translate};
