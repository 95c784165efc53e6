//! `/v1/geometry/*`: transforms and epipolar geometry fitted to matches.

pub mod fit;

use crate::http::op::{OpEntry, entry};

/// The geometry family's operations.
pub fn ops() -> Vec<OpEntry> {
    vec![entry::<fit::Fit>()]
}
