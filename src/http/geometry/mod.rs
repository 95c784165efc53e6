//! `/v1/geometry/*`: transforms and epipolar geometry fitted to matches, warping, features and
//! matching, stitching, vanishing points, triangulation.

pub mod features;
pub mod fit;
pub mod matching;
pub mod stitch;
pub mod triangulate;
pub mod vanishing;
pub mod warp;

use crate::http::op::{OpEntry, entry};

/// The geometry family's operations.
pub fn ops() -> Vec<OpEntry> {
    vec![
        entry::<fit::Fit>(),
        entry::<warp::Warp>(),
        entry::<features::Features>(),
        entry::<matching::Match>(),
        entry::<stitch::Stitch>(),
        entry::<vanishing::Vanishing>(),
        entry::<triangulate::Triangulate>(),
    ]
}
