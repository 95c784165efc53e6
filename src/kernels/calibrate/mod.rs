//! Camera calibration: projection with OpenCV's distortion model, the DLT camera and its RQ
//! factorisation, Zhang's planar calibration, stereo rigs, rectification (Bouguet's calibrated,
//! Hartley's uncalibrated), undistortion maps and chessboard corners.
//!
//! Conventions (the wire's, OpenCV's): `K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]`,
//! `dist = [k1, k2, p1, p2, k3]`, `x_c = R X + t` (world to camera), pixels `(x right, y down)`
//! with `(0, 0)` the centre of the top-left pixel. A stereo rig's `(R, t)` maps the left camera's
//! frame to the right's: `x_r = R x_l + t`. All maths in `f64`.
//!
//! - [`camera`]: projection and its Jacobian, Rodrigues vectors, inverse distortion;
//! - [`dlt`]: `P` from 6+ non-coplanar correspondences, `P = K [R | t]` by RQ;
//! - [`zhang`]: intrinsics, distortion and poses from views of a planar target;
//! - [`stereo`]: the relative pose of two calibrated cameras from paired views, `E` and `F`;
//! - [`rectify`]: rectifying rotations / homographies, new projections, `Q`, remap tables;
//! - [`chessboard`]: inner corners of a chessboard, ordered and refined to sub-pixel.

// `!(a > b)` is how these modules refuse NaN along with the small values: on purpose.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod camera;
pub mod chessboard;
pub mod dlt;
pub mod rectify;
pub mod stereo;
pub mod zhang;
