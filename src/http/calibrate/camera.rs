//! `POST /v1/calibrate/camera`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::{
    IMAGE_SIZE_LIMIT, ITERATIONS_LIMIT, MAX_IMAGES, PATTERN_LIMIT, SQUARE_LIMIT,
    SUBPIX_WINDOW_LIMIT, board_points, chessboard_params, find_boards, image_size, list_failed,
    pattern, rows3,
};
use crate::http::codec::ImageInput;
use crate::http::error::ApiError;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited, exactly_one};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::calibrate::camera::project_point;
use crate::kernels::calibrate::zhang::{
    CalibrationFlags, CalibrationParams, MAX_VIEWS, View, calibrate_camera,
};
use crate::kernels::range::Range;

/// Accepted `aspect_ratio` (`fx / fy`).
pub const ASPECT_RATIO: Range = Range::positive(100.0);

/// One view of a planar target.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrateView {
    /// The target's points `[X, Y, Z]` (any unit; coplanar, e.g. `Z = 0`), 4 to 10000.
    pub world: Vec<[f64; 3]>,
    /// Their pixels `[x, y]`, as many as `world`.
    pub image: Vec<[f64; 2]>,
}

/// Camera calibration request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrateCameraRequest {
    /// Images of a chessboard (one size), with `pattern` and `square`; or give `views`. Images
    /// whose board is not found are left out (`found` says which); at least 2 must have it.
    #[serde(default)]
    pub images: Option<Vec<ImageInput>>,
    /// Inner corners `[cols, rows]` of the board in `images`.
    #[serde(default)]
    pub pattern: Option<[usize; 2]>,
    /// Side of a board square (any unit; `t` comes out in it; default 1).
    #[serde(default)]
    pub square: Option<f64>,
    /// Correspondences of each view (instead of `images`), 2 to 200 views.
    #[serde(default)]
    pub views: Option<Vec<CalibrateView>>,
    /// `[width, height]` of the images, px: required with `views`; with `images` their size
    /// (a different one given is a 422).
    #[serde(default)]
    pub image_size: Option<[usize; 2]>,
    /// Hold the principal point at the image centre `((w - 1) / 2, (h - 1) / 2)` (OpenCV's
    /// `CALIB_FIX_PRINCIPAL_POINT`; default false).
    #[serde(default)]
    pub fix_principal_point: Option<bool>,
    /// Hold `fx / fy` at `aspect_ratio` (OpenCV's `CALIB_FIX_ASPECT_RATIO`; default false).
    #[serde(default)]
    pub fix_aspect_ratio: Option<bool>,
    /// The ratio `fx / fy` held by `fix_aspect_ratio` (default 1).
    #[serde(default)]
    pub aspect_ratio: Option<f64>,
    /// `p1 = p2 = 0` (OpenCV's `CALIB_ZERO_TANGENT_DIST`; default false).
    #[serde(default)]
    pub zero_tangent: Option<bool>,
    /// `k3 = 0` (OpenCV's `CALIB_FIX_K3`; default false).
    #[serde(default)]
    pub fix_k3: Option<bool>,
    /// Cap of the joint Levenberg-Marquardt iterations (default 100).
    #[serde(default)]
    pub max_iterations: Option<usize>,
    /// Sub-pixel window half-size for `images`, px (default 11, as `calibrate/corners`).
    #[serde(default)]
    pub subpix_window: Option<usize>,
}

/// A view's pose and error.
#[derive(Debug, Serialize, ToSchema)]
pub struct CalibrateViewPose {
    /// Which image (or `views` entry) this is.
    pub index: usize,
    /// World-to-camera rotation (`x_cam = R X + t`).
    #[serde(rename = "R")]
    pub r: [[f64; 3]; 3],
    /// World-to-camera translation (world units).
    pub t: [f64; 3],
    /// The view's rms reprojection error, px.
    pub rms: f64,
}

/// Camera calibration answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct CalibrateCameraResponse {
    /// Intrinsics `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]` (zero skew).
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    /// Distortion `[k1, k2, p1, p2, k3]` (OpenCV's model).
    pub dist: [f64; 5],
    /// Overall rms reprojection error, px: `sqrt(sum |e_i|^2 / N)` over every point (OpenCV's).
    pub rms: f64,
    /// Each used view's pose and rms, in input order.
    pub views: Vec<CalibrateViewPose>,
    /// With `images`: whether each image's board was found (those without are left out).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub found: Option<Vec<bool>>,
    /// Levenberg-Marquardt iterations run.
    pub iterations: usize,
}

/// Views of a board found in `images` (`field`), or `views`; the image size; which were found.
pub(crate) struct GatheredViews {
    pub views: Vec<View>,
    pub indices: Vec<usize>,
    pub size: [usize; 2],
    pub found: Option<Vec<bool>>,
}

/// The image size of a request: `image_size` (required without images), or the images' own
/// (`given`, which must agree).
pub(crate) fn resolve_size(
    given: Option<[usize; 2]>,
    from_images: Option<[usize; 2]>,
) -> Result<[usize; 2], ApiError> {
    match (
        given.map(|s| image_size("image_size", s)).transpose()?,
        from_images,
    ) {
        (Some(g), Some(i)) if g != i => Err(ApiError::invalid(
            "image_size",
            format!(
                "must be the images' size [{}, {}] when given, got [{}, {}]",
                i[0], i[1], g[0], g[1]
            ),
        )),
        (_, Some(i)) => Ok(i),
        (Some(g), None) => Ok(g),
        (None, None) => Err(ApiError::invalid(
            "image_size",
            "is required with views: [width, height] of the images, px",
        )),
    }
}

/// The operation.
pub struct Camera;

impl Operation for Camera {
    type Request = CalibrateCameraRequest;
    type Response = CalibrateCameraResponse;
    const PATH: &'static str = "/v1/calibrate/camera";
    const SUMMARY: &'static str = "Camera calibration from views of a planar target (Zhang + joint LM over K, distortion and poses)";
    const DESCRIPTION: &'static str = "Zhang's method with OpenCV's distortion model: per view, the homography from the target plane to the image (normalised DLT, then LM); the intrinsics in closed form from the constraints h1^T B h2 = 0, h1^T B h1 = h2^T B h2 on B = K^-T K^-1 (zero skew; the centre and aspect 1 when noise makes the closed form fail, as OpenCV's initialisation); each view's pose from K^-1 H; then Levenberg-Marquardt over fx, fy, cx, cy, k1, k2, p1, p2, k3 and every pose (Rodrigues vector + translation) on the reprojection error, with an analytic Jacobian. `fix_principal_point`, `fix_aspect_ratio`, `zero_tangent`, `fix_k3` hold those parameters as OpenCV's flags do. With `images`, the corners come from `calibrate/corners` (board points at (c square, r square, 0) for row r, column c), images without a board are left out and named by `found`; fewer than 2 boards found is a 422 naming `images` and the images that failed. The images are decoded and searched one at a time (each within `--max-pixels`, at most 64 images and 64 Mpx in all); every step polls the job's deadline. Degenerate views are a 422 naming the field (`views[i].world` not planar or collinear, `views[i].image` of another length, `views` that do not determine the intrinsics).";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"views": example_views(), "image_size": [640, 480]})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![
            limits::of::<CalibrateCameraRequest>(),
            limits::of::<CalibrateView>(),
        ]
    }

    fn run(
        req: CalibrateCameraRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<CalibrateCameraResponse, ApiError> {
        let flags = CalibrationFlags {
            fix_principal_point: req.fix_principal_point.unwrap_or(false),
            fix_aspect_ratio: {
                let a = CalibrateCameraRequest::ASPECT_RATIO.check_opt(req.aspect_ratio)?;
                req.fix_aspect_ratio
                    .unwrap_or(false)
                    .then_some(a.unwrap_or(1.0))
            },
            zero_tangent: req.zero_tangent.unwrap_or(false),
            fix_k3: req.fix_k3.unwrap_or(false),
        };
        let max_iterations = ITERATIONS_LIMIT.check(req.max_iterations.unwrap_or(100))?;
        let g = gather(
            ctx,
            req.images.as_deref(),
            req.views,
            req.pattern,
            req.square,
            req.image_size,
            req.subpix_window,
        )?;
        let params = CalibrationParams {
            image_size: g.size,
            flags,
            max_iterations,
        };
        let c = ctx
            .kernel(|stop| calibrate_camera(&g.views, &params, stop))
            .map_err(|e| rename_views(e, &g.indices, "images", g.found.is_some()))?;
        Ok(CalibrateCameraResponse {
            k: rows3(&c.k),
            dist: c.dist,
            rms: c.rms,
            views: c
                .poses
                .iter()
                .zip(&c.view_rms)
                .zip(&g.indices)
                .map(|((p, &rms), &index)| CalibrateViewPose {
                    index,
                    r: rows3(&p.r),
                    t: [p.t[0], p.t[1], p.t[2]],
                    rms,
                })
                .collect(),
            found: g.found,
            iterations: c.iterations,
        })
    }
}

/// A kernel error naming `views[i]...` refers to the used views; with images, it names the
/// image (`images[j]`) instead.
pub(crate) fn rename_views(
    e: ApiError,
    indices: &[usize],
    field: &str,
    with_images: bool,
) -> ApiError {
    if !with_images || e.errors.len() != 1 {
        return e;
    }
    let f = &e.errors[0];
    let renamed = if let Some(rest) = f.field.strip_prefix("views[")
        && let Some((i, _)) = rest.split_once(']')
        && let Ok(i) = i.parse::<usize>()
        && let Some(&idx) = indices.get(i)
    {
        format!("{field}[{idx}]")
    } else if f.field == "views" {
        field.to_string()
    } else {
        return e;
    };
    ApiError::field(e.status, &renamed, f.message.clone())
}

/// The views of a request: the boards found in `images` (with `pattern`, `square`) or the
/// given `views` (exactly one of the two).
pub(crate) fn gather(
    ctx: &mut OpCtx<'_>,
    images: Option<&[ImageInput]>,
    views: Option<Vec<CalibrateView>>,
    pattern_in: Option<[usize; 2]>,
    square: Option<f64>,
    size: Option<[usize; 2]>,
    subpix_window: Option<usize>,
) -> Result<GatheredViews, ApiError> {
    exactly_one(&[("images", images.is_some()), ("views", views.is_some())])?;
    let square = SQUARE_LIMIT.check(square.unwrap_or(1.0))?;
    SUBPIX_WINDOW_LIMIT.check_opt(subpix_window)?;
    if let Some(views) = views {
        CalibrateCameraRequest::VIEWS.check_len(views.len())?;
        if pattern_in.is_some() {
            return Err(ApiError::invalid("pattern", "goes with images, not views"));
        }
        let size = resolve_size(size, None)?;
        let n = views.len();
        return Ok(GatheredViews {
            views: views
                .into_iter()
                .map(|v| View {
                    world: v.world,
                    image: v.image,
                })
                .collect(),
            indices: (0..n).collect(),
            size,
            found: None,
        });
    }
    let images = images.unwrap_or_default();
    CalibrateCameraRequest::IMAGES.check_len(images.len())?;
    let (cols, rows) = pattern(
        pattern_in.ok_or_else(|| ApiError::invalid("pattern", "is required with images"))?,
    )?;
    let params = chessboard_params(cols, rows, subpix_window)?;
    if let Some(s) = size {
        image_size("image_size", s)?;
    }
    let (img_size, corners) = find_boards(ctx, "images", images, &params)?;
    let size = resolve_size(size, Some(img_size))?;
    let found: Vec<bool> = corners.iter().map(Option::is_some).collect();
    if found.iter().filter(|f| **f).count() < 2 {
        return Err(ApiError::invalid(
            "images",
            format!(
                "the board ({cols} x {rows} inner corners) was found in {} image(s); calibration needs at least 2 (not found: {})",
                found.iter().filter(|f| **f).count(),
                list_failed("images", &found)
            ),
        ));
    }
    let board = board_points(cols, rows, square);
    let mut out = Vec::new();
    let mut indices = Vec::new();
    for (i, c) in corners.into_iter().enumerate() {
        if let Some(c) = c {
            out.push(View {
                world: board.clone(),
                image: c,
            });
            indices.push(i);
        }
    }
    Ok(GatheredViews {
        views: out,
        indices,
        size,
        found: Some(found),
    })
}

/// Three views of a 6 x 4 board (unit squares) through `K = [[500, 0, 320], [0, 500, 240], [0,
/// 0, 1]]` with `k1 = -0.1`, projected and rounded to 1e-4 px.
pub fn example_views() -> Vec<serde_json::Value> {
    use nalgebra::{Matrix3, Vector3};
    let k = Matrix3::new(500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0);
    let d = [-0.1, 0.0, 0.0, 0.0, 0.0];
    let board = board_points(6, 4, 1.0);
    [
        (Vector3::new(0.2, 0.0, 0.0), Vector3::new(-2.5, -1.5, 10.0)),
        (
            Vector3::new(-0.15, 0.3, 0.05),
            Vector3::new(-2.0, -1.0, 9.0),
        ),
        (
            Vector3::new(0.1, -0.3, -0.1),
            Vector3::new(-3.0, -2.0, 11.0),
        ),
    ]
    .iter()
    .map(|(w, t)| {
        let r = crate::kernels::calibrate::camera::rodrigues(w);
        let image: Vec<[f64; 2]> = board
            .iter()
            .map(|x| {
                let p = project_point(x, &k, &d, &r, t).unwrap_or([0.0, 0.0]);
                [(p[0] * 1e4).round() / 1e4, (p[1] * 1e4).round() / 1e4]
            })
            .collect();
        json!({"world": board, "image": image})
    })
    .collect()
}

impl CalibrateCameraRequest {
    const IMAGES: FieldLimit = FieldLimit::items("images", 1, MAX_IMAGES);
    const VIEWS: FieldLimit = FieldLimit::items("views", 2, MAX_VIEWS);
    const ASPECT_RATIO: FieldLimit = FieldLimit::number("aspect_ratio", ASPECT_RATIO);
}

impl Limited for CalibrateCameraRequest {
    const LIMITS: &'static [FieldLimit] = &[
        Self::IMAGES,
        PATTERN_LIMIT,
        SQUARE_LIMIT,
        Self::VIEWS,
        IMAGE_SIZE_LIMIT,
        Self::ASPECT_RATIO,
        ITERATIONS_LIMIT,
        SUBPIX_WINDOW_LIMIT,
    ];
    const ONE_OF: &'static [&'static [&'static str]] = &[&["images", "views"]];
}

impl CalibrateView {
    const WORLD: FieldLimit = FieldLimit::items("world", 4, 10_000);
    const IMAGE: FieldLimit = FieldLimit::items("image", 4, 10_000);
}

impl Limited for CalibrateView {
    const LIMITS: &'static [FieldLimit] = &[Self::WORLD, Self::IMAGE];
}
