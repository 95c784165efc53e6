//! `/v1/stereo/*`: rectified two-view stereo.

pub mod depth;
pub mod disparity;

use crate::http::op::{OpEntry, entry};

/// The stereo family's operations.
pub fn ops() -> Vec<OpEntry> {
    vec![entry::<disparity::Disparity>(), entry::<depth::Depth>()]
}
