//! Outputs derived from a disparity map: colour-mapped picture, depth, PLY point cloud.

use crate::kernels::color::colormap::{Colormap, colorize, finite_range};
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError};

/// Accepted focal lengths `focal`, `fx`, `fy` (pixels).
pub const FOCAL: Range = Range::positive(1e9);
/// Accepted `baseline` (any unit: depth comes out in it).
pub const BASELINE: Range = Range::positive(1e9);
/// Accepted principal-point offset `doffs` (pixels).
pub const DOFFS: Range = Range::closed(-1e6, 1e6);
/// Accepted `max_depth` of the point cloud when a caller gives one (units of the baseline);
/// [`point_cloud_ply`] reads 0 or infinity as no limit.
pub const MAX_DEPTH: Range = Range::positive(1e12);

/// Pinhole intrinsics of the (rectified) left camera, pixels: `fx, fy` focal lengths, `cx, cy`
/// principal point (pixel centres at integer coordinates, OpenCV convention).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Focal length along x (pixels).
    pub fx: f64,
    /// Focal length along y (pixels).
    pub fy: f64,
    /// Principal point x (pixels).
    pub cx: f64,
    /// Principal point y (pixels).
    pub cy: f64,
}

/// RGB picture of a disparity map: the turbo colour map ([`Colormap::Turbo`]) from `lo` (dark
/// blue, far) to `hi` (dark red, near), values outside clamped, NaN (invalid) black. With
/// `lo >= hi` the finite range of the map is used.
pub fn colorize_disparity(disparity: &Image, lo: f32, hi: f32) -> Image {
    let (lo, hi) = if lo < hi {
        (lo, hi)
    } else {
        finite_range(disparity).unwrap_or((0.0, 1.0))
    };
    colorize(disparity, Colormap::Turbo, lo, hi)
}

/// Depth `Z = focal * baseline / (d + doffs)` per pixel (units of `baseline`); NaN where the
/// disparity is NaN or `d + doffs <= 0`. `doffs` is the principal-point offset `cx_right -
/// cx_left` of Middlebury calibrations (0 for a common principal point).
///
/// # Errors
/// `focal` outside [`FOCAL`], `baseline` outside [`BASELINE`], `doffs` outside [`DOFFS`].
pub fn depth_from_disparity(
    disparity: &Image,
    focal: f64,
    baseline: f64,
    doffs: f64,
) -> Result<Image, KernelError> {
    FOCAL.check("focal", focal)?;
    BASELINE.check("baseline", baseline)?;
    DOFFS.check("doffs", doffs)?;
    let fb = focal * baseline;
    let data = disparity
        .data()
        .iter()
        .step_by(disparity.channels().max(1))
        .map(|&d| {
            let dd = f64::from(d) + doffs;
            if d.is_finite() && dd > 0.0 {
                (fb / dd) as f32
            } else {
                f32::NAN
            }
        })
        .collect();
    Image::from_vec(disparity.width(), disparity.height(), 1, data)
}

/// ASCII PLY point cloud of the valid pixels: `Z` from [`depth_from_disparity`] with
/// `focal = k.fx`, `X = (x - cx) Z / fx`, `Y = (y - cy) Z / fy` (camera frame: x right, y down,
/// z forward), with `red green blue` (0..255) from `colour` when given (gray or RGB, same size).
/// Points with `Z > max_depth` (when `max_depth > 0`) are skipped.
///
/// # Errors
/// Invalid intrinsics, baseline, or a colour image of another size.
pub fn point_cloud_ply(
    disparity: &Image,
    colour: Option<&Image>,
    k: &Intrinsics,
    baseline: f64,
    doffs: f64,
    max_depth: f64,
) -> Result<String, KernelError> {
    FOCAL.check("fx", k.fx)?;
    FOCAL.check("fy", k.fy)?;
    for (f, v) in [("cx", k.cx), ("cy", k.cy)] {
        if !v.is_finite() {
            return Err(KernelError::invalid(f, "must be finite"));
        }
    }
    if let Some(c) = colour
        && c.dims() != disparity.dims()
    {
        {
            return Err(KernelError::invalid(
                "colour",
                "must have the disparity's size",
            ));
        }
    }
    let z = depth_from_disparity(disparity, k.fx, baseline, doffs)?;
    let w = z.width();
    let mut body = String::new();
    let mut n = 0usize;
    use std::fmt::Write;
    for (i, &zz) in z.data().iter().enumerate() {
        let zz = f64::from(zz);
        if !zz.is_finite() || (max_depth > 0.0 && zz > max_depth) {
            continue;
        }
        let (x, y) = ((i % w) as f64, (i / w) as f64);
        let px = (x - k.cx) * zz / k.fx;
        let py = (y - k.cy) * zz / k.fy;
        let _ = write!(body, "{px:.6} {py:.6} {zz:.6}");
        if let Some(c) = colour {
            let ch = c.channels();
            let s = &c.data()[i * ch..(i + 1) * ch];
            let rgb = if ch >= 3 {
                [s[0], s[1], s[2]]
            } else {
                [s[0]; 3]
            };
            for v in rgb {
                let _ = write!(body, " {}", (v * 255.0).round().clamp(0.0, 255.0) as u8);
            }
        }
        body.push('\n');
        n += 1;
    }
    let mut head = format!(
        "ply\nformat ascii 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
    );
    if colour.is_some() {
        head.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    head.push_str("end_header\n");
    head.push_str(&body);
    Ok(head)
}
