//! `/v1/flow/*`: optical flow. Flow fields are 2-channel (u, v) images: frame1(x, y) matches
//! frame2(x + u, y + v) (the Middlebury convention). Flow inputs may be raw 2-channel images, PFM
//! is not (3 channels max), or Middlebury `.flo` files as `{"data": base64}`.

pub mod dense;
pub mod sparse;

use crate::http::op::{OpEntry, entry};

/// The flow family's operations.
pub fn ops() -> Vec<OpEntry> {
    vec![
        entry::<dense::Dense>(),
        entry::<sparse::Sparse>(),
        entry::<sparse::Features>(),
        entry::<dense::Warp>(),
        entry::<dense::Evaluate>(),
    ]
}
