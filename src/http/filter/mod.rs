//! `/v1/filter/*`: one file per operation, each with its request/response types and handler.

pub mod convolve;
pub mod gaussian;

use crate::http::op::{OpEntry, entry};

/// The filter family's operations.
pub fn ops() -> Vec<OpEntry> {
    vec![entry::<gaussian::Gaussian>(), entry::<convolve::Convolve>()]
}
