//! `/v1/filter/*`: one file per operation, each with its request/response types and handler.

pub mod bilateral;
pub mod convolve;
pub mod equalize;
pub mod gaussian;
pub mod pipeline;
pub mod morphology;
pub mod rank;

use crate::http::op::{OpEntry, entry};

/// The filter family's operations.
pub fn ops() -> Vec<OpEntry> {
    vec![
        entry::<gaussian::Gaussian>(),
        entry::<convolve::Convolve>(),
        entry::<pipeline::Pipeline>(),
        entry::<rank::Rank>(),
        entry::<morphology::Morphology>(),
        entry::<bilateral::Bilateral>(),
        entry::<equalize::Equalize>(),
    ]
}
