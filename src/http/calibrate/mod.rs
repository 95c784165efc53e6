//! `/v1/calibrate/*`: camera projection and calibration (DLT, chessboard corners, Zhang's
//! calibration with distortion, stereo rigs, rectification, undistortion, projection, focal
//! length from vanishing points). Conventions: API.md's (`K`, `dist = [k1, k2, p1, p2, k3]`,
//! `x_cam = R X + t`, a rig's `x_r = R x_l + t`), matrices as rows.

pub mod camera;
pub mod corners;
pub mod dlt;
pub mod project;
pub mod rectify;
pub mod stereo;
pub mod undistort;
pub mod vanishing;

use crate::http::codec::ImageInput;
use crate::http::error::ApiError;
use crate::http::limits::FieldLimit;
use crate::http::op::{OpCtx, OpEntry, entry};
use crate::kernels::Image;
use crate::kernels::calibrate::camera::{Distortion, check_k};
use crate::kernels::calibrate::chessboard::{
    ChessboardParams, PATTERN_SIDE, SUBPIX_WINDOW, check_pattern, find_chessboard,
};
use crate::kernels::calibrate::zhang::ITERATIONS;
use crate::kernels::range::Range;
use nalgebra::{Matrix3, Matrix3x4, Matrix4, Vector3};

/// The calibration family's operations.
pub fn ops() -> Vec<OpEntry> {
    vec![
        entry::<dlt::Dlt>(),
        entry::<corners::Corners>(),
        entry::<camera::Camera>(),
        entry::<stereo::Stereo>(),
        entry::<rectify::Rectify>(),
        entry::<undistort::Undistort>(),
        entry::<project::Project>(),
        entry::<vanishing::FocalFromVanishing>(),
    ]
}

/// Most images of one calibration request (per side for a rig).
pub const MAX_IMAGES: usize = 64;
/// Most pixels over all the images of one calibration request (each image is also bounded by
/// `--max-pixels`); images are decoded, searched and dropped one at a time.
pub const MAX_TOTAL_PIXELS: u64 = 64 << 20;
/// A board square's side (any unit; the poses and `t` come out in it).
pub const SQUARE: Range = Range::positive(1.0e6);
/// Image sides for `image_size` (px).
pub const IMAGE_SIDE: Range = Range::int(1, 1 << 16);

/// A matrix of wire rows.
pub fn m3(r: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| r[i][j])
}

/// Wire rows of a 3x3 matrix.
pub fn rows3(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|r| [0, 1, 2].map(|c| m[(r, c)]))
}

/// Wire rows of a 3x4 matrix.
pub fn rows34(m: &Matrix3x4<f64>) -> [[f64; 4]; 3] {
    [0, 1, 2].map(|r| [0, 1, 2, 3].map(|c| m[(r, c)]))
}

/// Wire rows of a 4x4 matrix.
pub fn rows4(m: &Matrix4<f64>) -> [[f64; 4]; 4] {
    [0, 1, 2, 3].map(|r| [0, 1, 2, 3].map(|c| m[(r, c)]))
}

/// A checked camera matrix from field `field`.
pub fn camera_matrix(field: &str, k: &[[f64; 3]; 3]) -> Result<Matrix3<f64>, ApiError> {
    let m = m3(k);
    check_k(&m).map_err(|e| ApiError::invalid(field, e))?;
    Ok(m)
}

/// A checked distortion vector (up to 5 finite numbers `[k1, k2, p1, p2, k3]`, missing ones 0).
pub fn distortion(field: &str, d: Option<&Vec<f64>>) -> Result<Distortion, ApiError> {
    let mut out = [0.0; 5];
    if let Some(d) = d {
        if d.len() > 5 {
            return Err(ApiError::invalid(
                field,
                format!(
                    "must hold at most 5 numbers [k1, k2, p1, p2, k3], got {}",
                    d.len()
                ),
            ));
        }
        for (i, &v) in d.iter().enumerate() {
            out[i] = DIST.check(format!("{field}[{i}]"), v)?;
        }
    }
    Ok(out)
}

/// A checked rotation matrix (orthonormal to 1e-6, det +1).
pub fn rotation(field: &str, r: &[[f64; 3]; 3]) -> Result<Matrix3<f64>, ApiError> {
    let m = m3(r);
    if !m.iter().all(|v| v.is_finite())
        || (m.transpose() * m - Matrix3::identity()).norm() > 1e-6
        || (m.determinant() - 1.0).abs() > 1e-6
    {
        return Err(ApiError::invalid(
            field,
            "must be a rotation matrix (orthonormal rows, det +1)",
        ));
    }
    Ok(m)
}

/// A checked finite vector.
pub fn vector3(field: &str, t: &[f64; 3]) -> Result<Vector3<f64>, ApiError> {
    if !t.iter().all(|v| v.is_finite()) {
        return Err(ApiError::invalid(field, "entries must be finite"));
    }
    Ok(Vector3::from(*t))
}

/// `[width, height]` checked.
pub fn image_size(field: &str, s: [usize; 2]) -> Result<[usize; 2], ApiError> {
    IMAGE_SIDE.check(format!("{field}[0]"), s[0])?;
    IMAGE_SIDE.check(format!("{field}[1]"), s[1])?;
    Ok(s)
}

/// The board's pattern `[cols, rows]`, checked.
pub fn pattern(p: [usize; 2]) -> Result<(usize, usize), ApiError> {
    check_pattern(p[0], p[1])?;
    Ok((p[0], p[1]))
}

/// The board's inner corners in its own frame, in the corner finder's order: row `r`, column
/// `c` at `(c s, r s, 0)`.
pub fn board_points(cols: usize, rows: usize, square: f64) -> Vec<[f64; 3]> {
    (0..rows)
        .flat_map(|r| (0..cols).map(move |c| [c as f64 * square, r as f64 * square, 0.0]))
        .collect()
}

/// `subpix_window` of the routes that take images of a board.
pub const SUBPIX_WINDOW_LIMIT: FieldLimit = FieldLimit::number("subpix_window", SUBPIX_WINDOW);
/// `pattern`: two sides of inner corners.
pub const PATTERN_LIMIT: FieldLimit = FieldLimit::each("pattern", PATTERN_SIDE, 2, 2);
/// `square`.
pub const SQUARE_LIMIT: FieldLimit = FieldLimit::number("square", SQUARE);
/// `image_size`.
pub const IMAGE_SIZE_LIMIT: FieldLimit = FieldLimit::each("image_size", IMAGE_SIDE, 2, 2);
/// `max_iterations` of the LM refinements.
pub const ITERATIONS_LIMIT: FieldLimit = FieldLimit::number("max_iterations", ITERATIONS);
/// `dist` fields: up to 5 coefficients.
pub const DIST: Range = Range::closed(-1.0e6, 1.0e6);

/// The corner finder's settings for a pattern, with the request's `subpix_window`.
pub fn chessboard_params(
    cols: usize,
    rows: usize,
    subpix_window: Option<usize>,
) -> Result<ChessboardParams, ApiError> {
    let mut p = ChessboardParams::new(cols, rows);
    if let Some(w) = subpix_window {
        p.subpix_window = SUBPIX_WINDOW_LIMIT.check(w)?;
    }
    Ok(p)
}

/// A board's corners in one image.
pub type Corners = Vec<[f64; 2]>;

/// Decodes `images` one at a time (field `field[i]`), finds the board in each and drops the
/// image. All must have one size (else a 422 naming the first that differs); the pixels over
/// all are bounded by [`MAX_TOTAL_PIXELS`]. Returns the size and each image's corners.
pub fn find_boards(
    ctx: &mut OpCtx<'_>,
    field: &str,
    images: &[ImageInput],
    params: &ChessboardParams,
) -> Result<([usize; 2], Vec<Option<Corners>>), ApiError> {
    let mut size: Option<[usize; 2]> = None;
    let mut total = 0u64;
    let mut out = Vec::with_capacity(images.len());
    for (i, im) in images.iter().enumerate() {
        let name = format!("{field}[{i}]");
        let img: Image = ctx.decode(&name, im)?;
        let s = [img.width(), img.height()];
        total += (s[0] * s[1]) as u64;
        if total > MAX_TOTAL_PIXELS {
            return Err(ApiError::invalid(
                field,
                format!("the images hold more than {MAX_TOTAL_PIXELS} pixels in all"),
            ));
        }
        match size {
            None => size = Some(s),
            Some(first) if first != s => {
                return Err(ApiError::invalid(
                    &name,
                    format!(
                        "must be the size of {field}[0] ({} x {}), got {} x {}",
                        first[0], first[1], s[0], s[1]
                    ),
                ));
            }
            _ => {}
        }
        let corners = ctx.kernel(|stop| find_chessboard(&img, params, stop))?;
        out.push(corners);
    }
    Ok((size.unwrap_or([0, 0]), out))
}

/// `field[i], field[j], ...` of the images whose board was not found.
pub fn list_failed(field: &str, found: &[bool]) -> String {
    let failed: Vec<String> = found
        .iter()
        .enumerate()
        .filter(|(_, f)| !**f)
        .map(|(i, _)| format!("{field}[{i}]"))
        .collect();
    if failed.is_empty() {
        "none".into()
    } else {
        failed.join(", ")
    }
}

/// `dist_left`, `dist_right`: up to 5 coefficients.
pub const DIST_LIMITS: [FieldLimit; 2] = [
    FieldLimit::each("dist_left", DIST, 0, 5),
    FieldLimit::each("dist_right", DIST, 0, 5),
];
/// `K_left`, `K_right`.
pub const SQUARE_K_LIMITS: [FieldLimit; 2] = [
    FieldLimit::square("K_left", 3),
    FieldLimit::square("K_right", 3),
];
/// `K` of a single camera.
pub const K_LIMIT: FieldLimit = FieldLimit::square("K", 3);
/// `dist` of a single camera.
pub const DIST_LIMIT: FieldLimit = FieldLimit::each("dist", DIST, 0, 5);
