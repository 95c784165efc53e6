//! The algorithms: pure, synchronous maths.
//!
//! Nothing in here knows about HTTP, tokio or JSON: a kernel takes [`Image`]s and `*Params`
//! structs and returns a result or a [`KernelError`]. Long kernels take a [`Stop`] and poll it
//! between rows or iterations so the job layer can cancel them at a deadline.
//!
//! # Layout
//! Shared by every family:
//! - [`image`], [`image8`]: the float and 8-bit images (interleaved channels, `x` right, `y`
//!   down, origin at the top-left pixel centre);
//! - [`border`]: [`Padding`], the values outside the image, and where an index reads from;
//! - [`cpu`]: the instruction-set tiers (scalar, AVX2, AVX-512) the hot loops are dispatched to,
//!   detected once;
//! - [`error`], [`stop`]: [`KernelError`] and the cooperative cancellation flag;
//! - [`fft`]: cached FFT plans and the 2-D transforms built on them;
//! - [`fresh`]: output buffers whose bands are zeroed as they are written (no `memset` pass).
//!
//! One module per family:
//! - [`filter`]: pixelwise, convolution, Gaussian, derivatives, rank filters (min/max, medians),
//!   morphology, bilateral, equalisation;
//! - [`warp`]: resampling and warping (resize, translate, pyramids);
//! - [`features`]: Canny edges, Hough lines and circles;
//! - [`segment`]: superpixels (SLIC), connected components, flood fill, max-flow and graph cuts;
//! - [`geometry`]: transforms, homographies and epipolar geometry fitted to matches (least
//!   squares, Levenberg-Marquardt, RANSAC / MSAC / LMedS), stitching, vanishing points,
//!   triangulation;
//! - [`calibrate`]: camera models, DLT, Zhang calibration with distortion, stereo rigs,
//!   rectification, chessboard corners;
//! - [`fourier`], [`restore`], [`color`], [`stereo`], [`flow`], [`shading`]: spectra, restoration,
//!   colour, stereo matching, optical flow, photometric stereo and depth from normals.

pub mod border;
pub mod cpu;
pub(crate) mod disjoint;
pub mod error;
pub mod fft;
pub mod fresh;
pub mod image;
pub mod image8;
pub mod range;
pub mod stop;
#[cfg(test)]
pub(crate) mod testutil;

pub mod calibrate;
pub mod color;
pub mod features;
pub mod filter;
pub mod flow;
pub mod fourier;
pub mod geometry;
pub mod restore;
pub mod segment;
pub mod shading;
pub mod stereo;
pub mod warp;

pub use border::Padding;
pub use error::KernelError;
pub use image::Image;
pub use image8::{AnyImage, Image8};
pub use stop::Stop;
