//! `/v1/segment/*`: superpixels, graph cut, flood fill, connected components, superpixel
//! filtering.

pub mod components;
pub mod flood_fill;
pub mod graph_cut;
pub mod slic;
pub mod superpixel_filter;

use crate::http::codec::{Encoding, ImageKind};
use crate::http::error::ApiError;
use crate::http::op::{OpCtx, OpEntry, entry};
use crate::kernels::Image;
use crate::kernels::segment::Connectivity;

/// The segmentation family's operations.
pub fn ops() -> Vec<OpEntry> {
    vec![
        entry::<slic::Slic>(),
        entry::<graph_cut::GraphCutOp>(),
        entry::<flood_fill::FloodFillOp>(),
        entry::<components::ComponentsOp>(),
        entry::<superpixel_filter::SuperpixelFilterOp>(),
    ]
}

/// `4` or `8` (`default` when absent), else a 422 naming `field`.
pub(crate) fn connectivity(
    field: &str,
    v: Option<u32>,
    default: Connectivity,
) -> Result<Connectivity, ApiError> {
    match v {
        None => Ok(default),
        Some(4) => Ok(Connectivity::Four),
        Some(8) => Ok(Connectivity::Eight),
        Some(n) => Err(ApiError::invalid(field, format!("must be 4 or 8, got {n}"))),
    }
}

/// A label map as a one-channel image of the labels themselves; a 422 naming `encoding` when
/// the answer is `png16` and a label exceeds 65535 (`raw` or `pfm` hold any label).
pub(crate) fn label_image<L: Copy + Into<u32>>(
    ctx: &OpCtx<'_>,
    labels: &[L],
    width: usize,
    height: usize,
) -> Result<Image, ApiError> {
    let max = labels.iter().map(|&l| l.into()).max().unwrap_or(0);
    if max > 65535
        && ctx.encoding_for(ImageKind::Labels) != Encoding::Raw
        && ctx.encoding_for(ImageKind::Labels) != Encoding::Pfm
    {
        return Err(ApiError::invalid(
            "encoding",
            format!("png16 holds labels up to 65535, the largest is {max}: ask for raw"),
        ));
    }
    Ok(Image::from_vec(
        width,
        height,
        1,
        labels.iter().map(|&l| l.into() as f32).collect(),
    )?)
}

/// A boolean mask as a 0/1 image.
pub(crate) fn mask_image(mask: &[bool], width: usize, height: usize) -> Result<Image, ApiError> {
    Ok(Image::from_vec(
        width,
        height,
        1,
        mask.iter().map(|&m| if m { 1.0 } else { 0.0 }).collect(),
    )?)
}
