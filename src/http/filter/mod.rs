//! `/v1/filter/*` and `/v1/pipeline`: one file per operation (or per small group), each with its
//! request/response types and handler.

pub mod bilateral;
pub mod convolve;
pub mod derivative;
pub mod equalize;
pub mod footprint;
pub mod gaussian;
pub mod hough_circles;
pub mod hough_lines;
pub mod morphology;
pub mod pipeline;
pub mod pixelwise;
pub mod pyramid;
pub mod rank;
pub mod resize;
pub mod sharpen;
pub mod step;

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
        entry::<derivative::Derivative>(),
        entry::<derivative::Edges>(),
        entry::<sharpen::Unsharp>(),
        entry::<sharpen::Translate>(),
        entry::<pixelwise::Grayscale>(),
        entry::<pixelwise::Lut>(),
        entry::<pixelwise::ColorSharpen>(),
        entry::<pixelwise::Tone>(),
        entry::<pyramid::Pyramid>(),
        entry::<pyramid::Reconstruct>(),
    ]
}
