//! `/v1/filter/*`: one file per operation, each with its request/response types and handler.

pub mod bilateral;
pub mod convolve;
pub mod equalize;
pub mod gaussian;
pub mod pipeline;
pub mod morphology;
pub mod rank;
pub mod hough_circles;
pub mod hough_lines;
pub mod resize;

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
        entry::<resize::Resize>(),
        entry::<hough_lines::HoughLinesOp>(),
        entry::<hough_circles::HoughCirclesOp>(),
    ]
}
