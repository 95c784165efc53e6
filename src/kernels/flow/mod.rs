//! Optical flow: sparse pyramidal Lucas-Kanade and Shi-Tomasi features, dense flow
//! (Lucas-Kanade, Horn-Schunck and a robust Classic+NL-style `accurate` method), warping,
//! evaluation against ground truth, Middlebury `.flo` files and colour coding.
//!
//! Convention everywhere: a flow is a 2-channel [`Image`](crate::kernels::Image) `(u, v)` in
//! pixels, `x` to the right and `y` down, such that `frame1(x, y)` matches
//! `frame2(x + u, y + v)`.

mod classic;
pub mod dense;
pub mod dis;
mod evaluate;
mod io;
pub mod lk;
pub(crate) mod pyramid;
pub mod warp;

pub use classic::AccurateParams;
pub use dense::{DenseFlowParams, DenseLkParams, DenseMethod, HornSchunckParams, dense_flow};
pub use dis::DisParams;
pub use evaluate::{FlowErrors, evaluate};
pub use io::{FLO_TAG, UNKNOWN_FLOW_THRESH, flow_to_color, read_flo, write_flo};
pub use lk::{FeatureParams, SparseLkParams, Track, good_features, sparse_lk};
pub use warp::{interpolate_frame, warp_back};
