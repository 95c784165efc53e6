//! `POST /v1/calibrate/rectify`.

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::{
    DIST_LIMITS, IMAGE_SIZE_LIMIT, SQUARE_K_LIMITS, camera_matrix, distortion, image_size, m3,
    rotation, rows3, rows4, rows34, vector3,
};
use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::calibrate::rectify::{bouguet, hartley_rectify, rectify_map};
use crate::kernels::geometry::Point;
use crate::kernels::geometry::robust::MAX_MATCHES;
use crate::kernels::warp::{WarpParams, WarpSampling, remap, warp_perspective};
use crate::kernels::{Image, Padding};

/// Rectification methods.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum RectifyMethod {
    /// Bouguet's, from the calibrated rig (`K_*`, `dist_*`, `R`, `t`): OpenCV's `stereoRectify`
    /// with `CALIB_ZERO_DISPARITY` and `alpha = -1`.
    Calibrated,
    /// Hartley's homographies from `F` and matches (`left_points`, `right_points`).
    Uncalibrated,
}

/// Rectification request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrateRectifyRequest {
    /// `calibrated` (default) or `uncalibrated`.
    #[serde(default)]
    pub method: Option<RectifyMethod>,
    /// The left camera's intrinsics (calibrated).
    #[serde(default, rename = "K_left")]
    pub k_left: Option<[[f64; 3]; 3]>,
    /// The left camera's distortion `[k1, k2, p1, p2, k3]` (default zeros).
    #[serde(default)]
    pub dist_left: Option<Vec<f64>>,
    /// The right camera's intrinsics (calibrated).
    #[serde(default, rename = "K_right")]
    pub k_right: Option<[[f64; 3]; 3]>,
    /// The right camera's distortion (default zeros).
    #[serde(default)]
    pub dist_right: Option<Vec<f64>>,
    /// The rig's rotation, right from left: `x_r = R x_l + t` (calibrated).
    #[serde(default, rename = "R")]
    pub r: Option<[[f64; 3]; 3]>,
    /// The rig's translation (calibrated; non-zero).
    #[serde(default)]
    pub t: Option<[f64; 3]>,
    /// `[width, height]` of the images, px (the rectified images have this size).
    pub image_size: [usize; 2],
    /// Fundamental matrix, `x_r^T F x_l = 0` (uncalibrated).
    #[serde(default, rename = "F")]
    pub f: Option<[[f64; 3]; 3]>,
    /// Matched points `[x, y]` in the left image (uncalibrated; 8 or more).
    #[serde(default)]
    pub left_points: Option<Vec<[f64; 2]>>,
    /// The same points in the right image, as many (uncalibrated).
    #[serde(default)]
    pub right_points: Option<Vec<[f64; 2]>>,
    /// Left image to rectify (of `image_size`).
    #[serde(default)]
    pub left: Option<ImageInput>,
    /// Right image to rectify (of `image_size`).
    #[serde(default)]
    pub right: Option<ImageInput>,
}

/// Rectification answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct CalibrateRectifyResponse {
    /// Rotation from the left camera's frame to the rectified one (calibrated).
    #[serde(rename = "R_left", skip_serializing_if = "Option::is_none")]
    pub r_left: Option<[[f64; 3]; 3]>,
    /// Rotation from the right camera's frame to the rectified one (calibrated).
    #[serde(rename = "R_right", skip_serializing_if = "Option::is_none")]
    pub r_right: Option<[[f64; 3]; 3]>,
    /// The rectified left projection `K' [I | 0]` (calibrated).
    #[serde(rename = "P_left", skip_serializing_if = "Option::is_none")]
    pub p_left: Option<[[f64; 4]; 3]>,
    /// The rectified right projection `K' [I | T']` with `P_right[0][3] = f T'_x` (calibrated).
    #[serde(rename = "P_right", skip_serializing_if = "Option::is_none")]
    pub p_right: Option<[[f64; 4]; 3]>,
    /// Disparity-to-depth matrix (OpenCV's): `[X, Y, Z, W] = Q [x, y, d, 1]` with `d = x_l - x_r`
    /// (API.md's disparity) (calibrated).
    #[serde(rename = "Q", skip_serializing_if = "Option::is_none")]
    pub q: Option<[[f64; 4]; 4]>,
    /// Homography from left pixels to rectified left pixels (for `calibrated`,
    /// `K' R_left K_left^-1`, exact without distortion).
    #[serde(rename = "H_left")]
    pub h_left: [[f64; 3]; 3],
    /// Homography from right pixels to rectified right pixels.
    #[serde(rename = "H_right")]
    pub h_right: [[f64; 3]; 3],
    /// The rectified left image (undistorted too when calibrated; bilinear, 0 outside; default
    /// `png`), when `left` was given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub left: Option<ImageOutput>,
    /// The rectified right image, when `right` was given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub right: Option<ImageOutput>,
}

/// The operation.
pub struct Rectify;

impl Operation for Rectify {
    type Request = CalibrateRectifyRequest;
    type Response = CalibrateRectifyResponse;
    const PATH: &'static str = "/v1/calibrate/rectify";
    const SUMMARY: &'static str = "Stereo rectification: Bouguet's from a calibrated rig (R_left, R_right, P_left, P_right, Q) or Hartley's homographies from F and matches; the rectified images";
    const DESCRIPTION: &'static str = "`calibrated` (default; needs K_left, K_right, R, t, image_size; dist default zeros) follows OpenCV's stereoRectify with CALIB_ZERO_DISPARITY and alpha = -1: each camera turns half of the rig's rotation, then both turn so the baseline is the x axis (y for a vertical rig); the common focal length is the smaller f_y, shrunk for barrel distortion; the principal point centres the undistorted image corners (the same in both, so disparity is 0 at infinity). `uncalibrated` (needs F, left_points, right_points, image_size) sends the right epipole to infinity on the x axis and matches the left homography to it by least squares on the horizontal disparities (Hartley 1999). With `left` / `right` images, each is resampled (bilinear, 0 outside): for `calibrated` through the undistort-rectify map (OpenCV's initUndistortRectifyMap + remap), for `uncalibrated` by its homography alone (homographies cannot straighten lens distortion: with a distorted camera, give undistorted points and images, e.g. from `calibrate/undistort`). The rectified pair has horizontal epipolar lines and goes to `/v1/stereo/disparity` as is (left(x, y) matches right(x - d, y)). Missing inputs of the method are a 422 naming the field; a zero baseline names `t`; an epipole inside the image names `F`.";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({
            "K_left": [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]],
            "dist_left": [-0.1, 0.01, 0.0, 0.0, 0.0],
            "K_right": [[505.0, 0.0, 316.0], [0.0, 505.0, 244.0], [0.0, 0.0, 1.0]],
            "dist_right": [-0.12, 0.02, 0.0, 0.0, 0.0],
            "R": [[0.99875, 0.0, 0.04998], [0.0, 1.0, 0.0], [-0.04998, 0.0, 0.99875]],
            "t": [-2.0, 0.05, 0.02],
            "image_size": [640, 480]
        })
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<CalibrateRectifyRequest>()]
    }

    fn run(
        req: CalibrateRectifyRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<CalibrateRectifyResponse, ApiError> {
        let size = image_size("image_size", req.image_size)?;
        let need = |name: &str| ApiError::invalid(name, "is required by this method");
        let method = req.method.unwrap_or(RectifyMethod::Calibrated);
        let mut resp = CalibrateRectifyResponse {
            r_left: None,
            r_right: None,
            p_left: None,
            p_right: None,
            q: None,
            h_left: [[0.0; 3]; 3],
            h_right: [[0.0; 3]; 3],
            left: None,
            right: None,
        };
        if (size[0] * size[1]) as u64 > ctx.max_pixels()
            && (req.left.is_some() || req.right.is_some())
        {
            return Err(ApiError::invalid(
                "image_size",
                format!(
                    "the rectified images would exceed the pixel limit of {}",
                    ctx.max_pixels()
                ),
            ));
        }
        match method {
            RectifyMethod::Calibrated => {
                let kl =
                    camera_matrix("K_left", req.k_left.as_ref().ok_or_else(|| need("K_left"))?)?;
                let kr = camera_matrix(
                    "K_right",
                    req.k_right.as_ref().ok_or_else(|| need("K_right"))?,
                )?;
                let dl = distortion("dist_left", req.dist_left.as_ref())?;
                let dr = distortion("dist_right", req.dist_right.as_ref())?;
                let r = rotation("R", req.r.as_ref().ok_or_else(|| need("R"))?)?;
                let t = vector3("t", req.t.as_ref().ok_or_else(|| need("t"))?)?;
                let rect = ctx.kernel(|_| bouguet(&kl, &dl, &kr, &dr, &r, &t, size))?;
                let k_new: Matrix3<f64> = rect.p_left.fixed_view::<3, 3>(0, 0).into_owned();
                let hl = k_new * rect.r_left * kl.try_inverse().unwrap_or_else(Matrix3::identity);
                let hr = k_new * rect.r_right * kr.try_inverse().unwrap_or_else(Matrix3::identity);
                resp.r_left = Some(rows3(&rect.r_left));
                resp.r_right = Some(rows3(&rect.r_right));
                resp.p_left = Some(rows34(&rect.p_left));
                resp.p_right = Some(rows34(&rect.p_right));
                resp.q = Some(rows4(&rect.q));
                resp.h_left = rows3(&(hl / hl[(2, 2)]));
                resp.h_right = rows3(&(hr / hr[(2, 2)]));
                for (field, input, k, d, rr) in [
                    ("left", &req.left, &kl, &dl, &rect.r_left),
                    ("right", &req.right, &kr, &dr, &rect.r_right),
                ] {
                    let Some(input) = input else { continue };
                    let img = decode_sized(ctx, field, input, size)?;
                    let out = ctx.kernel(|stop| {
                        let map = rectify_map(k, d, rr, &k_new, size[0], size[1], stop)?;
                        remap(
                            &img,
                            &map,
                            size[0],
                            size[1],
                            WarpSampling::Bilinear,
                            Padding::Zero,
                            stop,
                        )
                    })?;
                    let enc = ctx.image(field, &out, ImageKind::Unit)?;
                    if field == "left" {
                        resp.left = Some(enc);
                    } else {
                        resp.right = Some(enc);
                    }
                }
            }
            RectifyMethod::Uncalibrated => {
                let f = m3(req.f.as_ref().ok_or_else(|| need("F"))?);
                let lp = req
                    .left_points
                    .as_ref()
                    .ok_or_else(|| need("left_points"))?;
                let rp = req
                    .right_points
                    .as_ref()
                    .ok_or_else(|| need("right_points"))?;
                CalibrateRectifyRequest::LEFT_POINTS.check_len(lp.len())?;
                CalibrateRectifyRequest::RIGHT_POINTS.check_len(rp.len())?;
                let lp: &[Point] = lp;
                let rp: &[Point] = rp;
                let (hl, hr) = ctx
                    .kernel(|_| hartley_rectify(&f, lp, rp, size))
                    .map_err(|e| {
                        // The kernel names its inputs `left` / `right`: here they are the points.
                        if e.errors.len() == 1
                            && (e.errors[0].field == "left" || e.errors[0].field == "right")
                        {
                            ApiError::field(
                                e.status,
                                &format!("{}_points", e.errors[0].field),
                                e.errors[0].message.clone(),
                            )
                        } else {
                            e
                        }
                    })?;
                resp.h_left = rows3(&hl);
                resp.h_right = rows3(&hr);
                for (field, input, h) in [("left", &req.left, &hl), ("right", &req.right, &hr)] {
                    let Some(input) = input else { continue };
                    let img = decode_sized(ctx, field, input, size)?;
                    let params = WarpParams::new(size[0], size[1]);
                    let out = ctx.kernel(|stop| warp_perspective(&img, h, &params, stop))?;
                    let enc = ctx.image(field, &out, ImageKind::Unit)?;
                    if field == "left" {
                        resp.left = Some(enc);
                    } else {
                        resp.right = Some(enc);
                    }
                }
            }
        }
        Ok(resp)
    }
}

/// Decodes an image that must be `size`.
fn decode_sized(
    ctx: &mut OpCtx<'_>,
    field: &str,
    input: &ImageInput,
    size: [usize; 2],
) -> Result<Image, ApiError> {
    let img = ctx.decode(field, input)?;
    if [img.width(), img.height()] != size {
        return Err(ApiError::invalid(
            field,
            format!(
                "must be of image_size ({} x {}), got {} x {}",
                size[0],
                size[1],
                img.width(),
                img.height()
            ),
        ));
    }
    Ok(img)
}

impl CalibrateRectifyRequest {
    const LEFT_POINTS: FieldLimit = FieldLimit::items("left_points", 8, MAX_MATCHES);
    const RIGHT_POINTS: FieldLimit = FieldLimit::items("right_points", 8, MAX_MATCHES);
}

impl Limited for CalibrateRectifyRequest {
    const LIMITS: &'static [FieldLimit] = &[
        SQUARE_K_LIMITS[0],
        DIST_LIMITS[0],
        SQUARE_K_LIMITS[1],
        DIST_LIMITS[1],
        FieldLimit::square("R", 3),
        FieldLimit::square("F", 3),
        IMAGE_SIZE_LIMIT,
        Self::LEFT_POINTS,
        Self::RIGHT_POINTS,
    ];
}
