//! `/v1/color/*`: colour-space conversion and colour constancy.

pub mod constancy;
pub mod convert;

use crate::http::op::{OpEntry, entry};

/// The colour family's operations.
pub fn ops() -> Vec<OpEntry> {
    vec![entry::<convert::Convert>(), entry::<constancy::Constancy>()]
}
