//! `/v1/filter/*`: one file per operation, each with its request/response types and handler.

pub mod convolve;
pub mod gaussian;
pub mod hough_circles;
pub mod hough_lines;
pub mod resize;

use crate::http::op::{OpEntry, entry};

/// The filter family's operations.
pub fn ops() -> Vec<OpEntry> {
    vec![
        entry::<gaussian::Gaussian>(),
        entry::<convolve::Convolve>(),
        entry::<resize::Resize>(),
        entry::<hough_lines::HoughLinesOp>(),
        entry::<hough_circles::HoughCirclesOp>(),
    ]
}
