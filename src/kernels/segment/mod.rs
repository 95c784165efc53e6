//! Grouping pixels: superpixels, connected components, flood fill, graph cuts.
//!
//! - [`slic`]: Simple Linear Iterative Clustering (Achanta et al. 2012) in CIE-Lab + scaled
//!   `(x, y)`, with optional extra feature channels, connectivity enforcement, per-superpixel
//!   means and centroids, and a boundary overlay; [`slic::slic_reference`] assigns every pixel
//!   to every centre (the obviously-right slow path).
//! - [`components`]: connected components of a binary image (4 or 8 neighbours) numbered as
//!   OpenCV's `connectedComponents`, with area, bounding box and centroid per label; flood fill
//!   from a seed with a fixed or floating tolerance (as `cv2.floodFill`).
//! - [`maxflow`]: exact max-flow / min-cut by Boykov-Kolmogorov on any graph with integer
//!   capacities, and a Dinic reference.
//! - [`graphcut`]: binary foreground / background labelling from seeds (points, scribbles or a
//!   box): colour-histogram unary costs and contrast-sensitive pairwise costs, minimised exactly
//!   by [`maxflow`].
//! - [`superpixel_filter`]: the mean, or a least-squares plane in `(x, y)`, of any image's
//!   channels within each superpixel.
//!
//! Label maps are `Vec<u32>` of `width * height` entries, row-major; `(x, y)` pixel coordinates
//! have `x` right, `y` down, `(0, 0)` the centre of the top-left pixel.

pub mod components;
pub mod graphcut;
pub mod maxflow;
pub mod slic;
pub mod superpixel_filter;

#[cfg(test)]
mod tests;

pub use components::{
    ComponentStats, Components, Connectivity, FloodFill, FloodParams, FloodRange,
    connected_components, flood_fill, flood_fill8, threshold_mask, threshold_mask8,
};
pub use graphcut::{GraphCut, GraphCutParams, Seeds, graph_cut};
pub use slic::{SlicParams, Superpixels, boundary_mask, overlay, slic};
pub use superpixel_filter::{SuperpixelFit, superpixel_filter};

use crate::kernels::KernelError;

/// Checks that a label map has `width * height` entries.
pub(crate) fn check_labels(labels: &[u32], width: usize, height: usize) -> Result<(), KernelError> {
    if labels.len() != width * height {
        return Err(KernelError::invalid(
            "labels",
            format!(
                "holds {} labels, {width} x {height} needs {}",
                labels.len(),
                width * height
            ),
        ));
    }
    Ok(())
}
