//! `POST /v1/calibrate/stereo`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::camera::{rename_views, resolve_size};
use super::{
    DIST_LIMITS, IMAGE_SIZE_LIMIT, ITERATIONS_LIMIT, MAX_IMAGES, PATTERN_LIMIT, SQUARE_LIMIT,
    SUBPIX_WINDOW_LIMIT, board_points, camera_matrix, chessboard_params, distortion, find_boards,
    image_size, pattern, rows3,
};
use crate::http::codec::ImageInput;
use crate::http::error::ApiError;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited, exactly_one};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::calibrate::camera::{project_point, rodrigues};
use crate::kernels::calibrate::stereo::{Intrinsics, StereoView, stereo_calibrate};
use crate::kernels::calibrate::zhang::{CalibrationParams, MAX_VIEWS, View, calibrate_camera};

/// One pair of views of a planar target.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrateStereoView {
    /// The target's points `[X, Y, Z]` (coplanar), 4 to 10000.
    pub world: Vec<[f64; 3]>,
    /// Their pixels in the left image, as many.
    pub left: Vec<[f64; 2]>,
    /// Their pixels in the right image, as many.
    pub right: Vec<[f64; 2]>,
}

/// Stereo calibration request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrateStereoRequest {
    /// Left images of a chessboard (one size), with `right_images`, `pattern`, `square`; or
    /// give `views`.
    #[serde(default)]
    pub left_images: Option<Vec<ImageInput>>,
    /// Right images, as many as `left_images` (`right_images[i]` pairs with `left_images[i]`).
    #[serde(default)]
    pub right_images: Option<Vec<ImageInput>>,
    /// Inner corners `[cols, rows]` of the board.
    #[serde(default)]
    pub pattern: Option<[usize; 2]>,
    /// Side of a board square (any unit; `t` comes out in it; default 1).
    #[serde(default)]
    pub square: Option<f64>,
    /// Correspondences of each pair (instead of images).
    #[serde(default)]
    pub views: Option<Vec<CalibrateStereoView>>,
    /// `[width, height]` of the images, px: required with `views`; with images their size.
    #[serde(default)]
    pub image_size: Option<[usize; 2]>,
    /// The left camera's intrinsics, held fixed when given (else calibrated from the left views
    /// first, as `calibrate/camera` does).
    #[serde(default, rename = "K_left")]
    pub k_left: Option<[[f64; 3]; 3]>,
    /// The left camera's distortion `[k1, k2, p1, p2, k3]` (with `K_left`; default zeros).
    #[serde(default)]
    pub dist_left: Option<Vec<f64>>,
    /// The right camera's intrinsics, held fixed when given.
    #[serde(default, rename = "K_right")]
    pub k_right: Option<[[f64; 3]; 3]>,
    /// The right camera's distortion (with `K_right`; default zeros).
    #[serde(default)]
    pub dist_right: Option<Vec<f64>>,
    /// Cap of each Levenberg-Marquardt refinement's iterations (default 100).
    #[serde(default)]
    pub max_iterations: Option<usize>,
    /// Sub-pixel window half-size for images, px (default 11).
    #[serde(default)]
    pub subpix_window: Option<usize>,
}

/// Stereo calibration answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct CalibrateStereoResponse {
    /// Rotation of the right camera from the left: `x_r = R x_l + t`.
    #[serde(rename = "R")]
    pub r: [[f64; 3]; 3],
    /// Translation of the rig (the target's units): the left camera's centre is at `t` in the
    /// right camera's frame; `|t|` is the baseline.
    pub t: [f64; 3],
    /// Essential matrix `[t]_x R` (`x_r^T E x_l = 0` on normalised points).
    #[serde(rename = "E")]
    pub e: [[f64; 3]; 3],
    /// Fundamental matrix `K_right^-T E K_left^-1` (pixels, `x_r^T F x_l = 0`, `F[2][2] = 1`).
    #[serde(rename = "F")]
    pub f: [[f64; 3]; 3],
    /// rms reprojection error over both images of every pair, px (OpenCV's:
    /// `sqrt(sum |e|^2 / 2N)`).
    pub rms: f64,
    /// The left camera's intrinsics (given or calibrated).
    #[serde(rename = "K_left")]
    pub k_left: [[f64; 3]; 3],
    /// Its distortion.
    pub dist_left: [f64; 5],
    /// The right camera's intrinsics.
    #[serde(rename = "K_right")]
    pub k_right: [[f64; 3]; 3],
    /// Its distortion.
    pub dist_right: [f64; 5],
    /// The left camera's own calibration rms, px (when it was calibrated here).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rms_left: Option<f64>,
    /// The right camera's own calibration rms, px (when it was calibrated here).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rms_right: Option<f64>,
    /// The pairs used (indices of the images or views): with images, those whose board was
    /// found in both.
    pub pairs: Vec<usize>,
    /// Levenberg-Marquardt iterations of the rig refinement.
    pub iterations: usize,
}

/// The operation.
pub struct Stereo;

impl Operation for Stereo {
    type Request = CalibrateStereoRequest;
    type Response = CalibrateStereoResponse;
    const PATH: &'static str = "/v1/calibrate/stereo";
    const SUMMARY: &'static str = "Stereo rig from paired views of a planar target: each camera's K and distortion, the right camera's pose from the left (joint LM), E, F";
    const DESCRIPTION: &'static str = "Each camera's intrinsics are held fixed when given (OpenCV's CALIB_FIX_INTRINSIC), else calibrated first from its own views as `calibrate/camera` does. Each view's pose in each camera comes from the plane-to-image homography on undistorted points; (R, t) starts at the component-wise median over the pairs of R_r R_l^T (Rodrigues) and t_r - R t_l, then Levenberg-Marquardt refines (R, t) and every view's left pose on the reprojection error in both images, with an analytic Jacobian. E = [t]_x R, F = K_right^-T E K_left^-1. With images, a pair is used when the board is found in both; fewer usable pairs than needed (1 with both cameras given, else 2) is a 422 naming `left_images` or `right_images` and the images that failed. Images are decoded and searched one at a time (at most 64 per side and 64 Mpx per side in all); every step polls the job's deadline.";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"views": example_pairs(), "image_size": [640, 480],
            "K_left": [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]],
            "K_right": [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![
            limits::of::<CalibrateStereoRequest>(),
            limits::of::<CalibrateStereoView>(),
        ]
    }

    fn run(
        req: CalibrateStereoRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<CalibrateStereoResponse, ApiError> {
        let max_iterations = ITERATIONS_LIMIT.check(req.max_iterations.unwrap_or(100))?;
        let given = |k: &Option<[[f64; 3]; 3]>,
                     d: &Option<Vec<f64>>,
                     kf: &str,
                     df: &str|
         -> Result<Option<Intrinsics>, ApiError> {
            let dist = distortion(df, d.as_ref())?;
            match k {
                Some(k) => Ok(Some(Intrinsics {
                    k: camera_matrix(kf, k)?,
                    dist,
                })),
                None if d.is_some() => Err(ApiError::invalid(
                    df,
                    format!("goes with {kf}: give both to hold the camera fixed"),
                )),
                None => Ok(None),
            }
        };
        let fixed_left = given(&req.k_left, &req.dist_left, "K_left", "dist_left")?;
        let fixed_right = given(&req.k_right, &req.dist_right, "K_right", "dist_right")?;
        let min_pairs = if fixed_left.is_some() && fixed_right.is_some() {
            1
        } else {
            2
        };
        let square = SQUARE_LIMIT.check(req.square.unwrap_or(1.0))?;
        SUBPIX_WINDOW_LIMIT.check_opt(req.subpix_window)?;
        let images_given = req.left_images.is_some() || req.right_images.is_some();
        exactly_one(&[
            ("left_images", images_given),
            ("views", req.views.is_some()),
        ])?;
        let (views, pairs, size) = if let Some(views) = req.views {
            CalibrateStereoRequest::VIEWS.check_len(views.len())?;
            if views.len() < min_pairs {
                return Err(ApiError::invalid(
                    "views",
                    format!(
                        "needs {min_pairs} or more pairs unless both cameras are given, got {}",
                        views.len()
                    ),
                ));
            }
            let size = resolve_size(req.image_size, None)?;
            let n = views.len();
            let v: Vec<StereoView> = views
                .into_iter()
                .map(|v| StereoView {
                    world: v.world,
                    left: v.left,
                    right: v.right,
                })
                .collect();
            (v, (0..n).collect::<Vec<_>>(), size)
        } else {
            let left = req
                .left_images
                .as_deref()
                .ok_or_else(|| ApiError::invalid("left_images", "is required with right_images"))?;
            let right = req
                .right_images
                .as_deref()
                .ok_or_else(|| ApiError::invalid("right_images", "is required with left_images"))?;
            CalibrateStereoRequest::LEFT_IMAGES.check_len(left.len())?;
            CalibrateStereoRequest::RIGHT_IMAGES.check_len(right.len())?;
            if left.len() != right.len() {
                return Err(ApiError::invalid(
                    "right_images",
                    format!(
                        "must hold as many images as left_images ({}), got {}",
                        left.len(),
                        right.len()
                    ),
                ));
            }
            let (cols, rows) = pattern(
                req.pattern
                    .ok_or_else(|| ApiError::invalid("pattern", "is required with images"))?,
            )?;
            let params = chessboard_params(cols, rows, req.subpix_window)?;
            if let Some(s) = req.image_size {
                image_size("image_size", s)?;
            }
            let (ls, lc) = find_boards(ctx, "left_images", left, &params)?;
            let (rs, rc) = find_boards(ctx, "right_images", right, &params)?;
            if ls != rs {
                return Err(ApiError::invalid(
                    "right_images",
                    format!(
                        "must be the size of left_images ({} x {}), got {} x {}",
                        ls[0], ls[1], rs[0], rs[1]
                    ),
                ));
            }
            let size = resolve_size(req.image_size, Some(ls))?;
            let board = board_points(cols, rows, square);
            let mut views = Vec::new();
            let mut pairs = Vec::new();
            let mut failed = Vec::new();
            for (i, (l, r)) in lc.into_iter().zip(rc).enumerate() {
                match (l, r) {
                    (Some(l), Some(r)) => {
                        views.push(StereoView {
                            world: board.clone(),
                            left: l,
                            right: r,
                        });
                        pairs.push(i);
                    }
                    (l, r) => {
                        if l.is_none() {
                            failed.push(format!("left_images[{i}]"));
                        }
                        if r.is_none() {
                            failed.push(format!("right_images[{i}]"));
                        }
                    }
                }
            }
            if views.len() < min_pairs {
                let field = if failed.iter().any(|f| f.starts_with("left")) {
                    "left_images"
                } else {
                    "right_images"
                };
                return Err(ApiError::invalid(
                    field,
                    format!(
                        "the board ({cols} x {rows} inner corners) was found in both images of {} pair(s); {min_pairs} or more are needed (not found: {})",
                        views.len(),
                        failed.join(", ")
                    ),
                ));
            }
            (views, pairs, size)
        };
        let with_images = images_given;
        let mut rms_side = [None, None];
        let mut cams = [fixed_left, fixed_right];
        for (side, name) in [(0usize, "left"), (1, "right")] {
            if cams[side].is_some() {
                continue;
            }
            let mono: Vec<View> = views
                .iter()
                .map(|v| View {
                    world: v.world.clone(),
                    image: if side == 0 {
                        v.left.clone()
                    } else {
                        v.right.clone()
                    },
                })
                .collect();
            let mut params = CalibrationParams::new(size[0], size[1]);
            params.max_iterations = max_iterations;
            let c = ctx
                .kernel(|stop| calibrate_camera(&mono, &params, stop))
                .map_err(|e| side_error(e, &pairs, name, with_images))?;
            rms_side[side] = Some(c.rms);
            cams[side] = Some(Intrinsics {
                k: c.k,
                dist: c.dist,
            });
        }
        let [Some(left), Some(right)] = cams else {
            return Err(ApiError::invalid("views", "no intrinsics"));
        };
        let rig = ctx
            .kernel(|stop| stereo_calibrate(&views, &left, &right, max_iterations, stop))
            .map_err(|e| {
                if with_images {
                    rename_views(e, &pairs, "left_images", true)
                } else {
                    e
                }
            })?;
        Ok(CalibrateStereoResponse {
            r: rows3(&rig.r),
            t: [rig.t[0], rig.t[1], rig.t[2]],
            e: rows3(&rig.e),
            f: rows3(&rig.f),
            rms: rig.rms,
            k_left: rows3(&left.k),
            dist_left: left.dist,
            k_right: rows3(&right.k),
            dist_right: right.dist,
            rms_left: rms_side[0],
            rms_right: rms_side[1],
            pairs,
            iterations: rig.iterations,
        })
    }
}

/// A mono calibration error of one side: `views[i].image` names that side's points.
fn side_error(e: ApiError, pairs: &[usize], side: &str, with_images: bool) -> ApiError {
    if with_images {
        return rename_views(e, pairs, &format!("{side}_images"), true);
    }
    if e.errors.len() == 1 && e.errors[0].field.ends_with(".image") {
        let f = e.errors[0].field.trim_end_matches(".image").to_string() + "." + side;
        return ApiError::field(e.status, &f, e.errors[0].message.clone());
    }
    e
}

/// Three pairs of views of a 6 x 4 board (unit squares) by a rig of two `K = [[500, 0, 320],
/// [0, 500, 240], [0, 0, 1]]` cameras without distortion, the right one 2 units to the right of
/// the left (`t = [-2, 0, 0]`) and turned 0.05 rad about y; rounded to 1e-4 px.
pub fn example_pairs() -> Vec<serde_json::Value> {
    use nalgebra::{Matrix3, Vector3};
    let k = Matrix3::new(500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0);
    let d = [0.0; 5];
    let rr = rodrigues(&Vector3::new(0.0, 0.05, 0.0));
    let tr = Vector3::new(-2.0, 0.0, 0.0);
    let board = board_points(6, 4, 1.0);
    let round = |p: [f64; 2]| [(p[0] * 1e4).round() / 1e4, (p[1] * 1e4).round() / 1e4];
    [
        (Vector3::new(0.2, 0.0, 0.0), Vector3::new(-1.5, -1.5, 12.0)),
        (
            Vector3::new(-0.15, 0.3, 0.05),
            Vector3::new(-2.0, -1.0, 11.0),
        ),
        (
            Vector3::new(0.1, -0.3, -0.1),
            Vector3::new(-1.0, -2.0, 13.0),
        ),
    ]
    .iter()
    .map(|(w, t)| {
        let r = rodrigues(w);
        let (r2, t2) = (rr * r, rr * t + tr);
        let left: Vec<[f64; 2]> = board
            .iter()
            .map(|x| round(project_point(x, &k, &d, &r, t).unwrap_or([0.0, 0.0])))
            .collect();
        let right: Vec<[f64; 2]> = board
            .iter()
            .map(|x| round(project_point(x, &k, &d, &r2, &t2).unwrap_or([0.0, 0.0])))
            .collect();
        json!({"world": board, "left": left, "right": right})
    })
    .collect()
}

impl CalibrateStereoRequest {
    const LEFT_IMAGES: FieldLimit = FieldLimit::items("left_images", 1, MAX_IMAGES);
    const RIGHT_IMAGES: FieldLimit = FieldLimit::items("right_images", 1, MAX_IMAGES);
    const VIEWS: FieldLimit = FieldLimit::items("views", 1, MAX_VIEWS);
}

impl Limited for CalibrateStereoRequest {
    const LIMITS: &'static [FieldLimit] = &[
        Self::LEFT_IMAGES,
        Self::RIGHT_IMAGES,
        PATTERN_LIMIT,
        SQUARE_LIMIT,
        Self::VIEWS,
        IMAGE_SIZE_LIMIT,
        DIST_LIMITS[0],
        DIST_LIMITS[1],
        ITERATIONS_LIMIT,
        SUBPIX_WINDOW_LIMIT,
        super::SQUARE_K_LIMITS[0],
        super::SQUARE_K_LIMITS[1],
    ];
    const ONE_OF: &'static [&'static [&'static str]] = &[&["left_images", "views"]];
}

impl CalibrateStereoView {
    const WORLD: FieldLimit = FieldLimit::items("world", 4, 10_000);
    const LEFT: FieldLimit = FieldLimit::items("left", 4, 10_000);
    const RIGHT: FieldLimit = FieldLimit::items("right", 4, 10_000);
}

impl Limited for CalibrateStereoView {
    const LIMITS: &'static [FieldLimit] = &[Self::WORLD, Self::LEFT, Self::RIGHT];
}
