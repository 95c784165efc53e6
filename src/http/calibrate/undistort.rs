//! `POST /v1/calibrate/undistort`.

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::{DIST_LIMIT, K_LIMIT, camera_matrix, distortion, rows3};
use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::calibrate::camera::camera_map_row;
use crate::kernels::calibrate::rectify::rectify_map;
use crate::kernels::cpu;
use crate::kernels::warp::perspective::remap8_rows;
use crate::kernels::warp::{WarpSampling, remap};
use crate::kernels::{KernelError, Padding};

/// Undistortion request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrateUndistortRequest {
    /// The distorted image.
    pub image: ImageInput,
    /// Its camera matrix `[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`.
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    /// Its distortion `[k1, k2, p1, p2, k3]` (missing trailing terms 0).
    pub dist: Vec<f64>,
    /// The camera matrix of the undistorted image (default `K`, as OpenCV's `undistort`).
    #[serde(default, rename = "new_K")]
    pub new_k: Option<[[f64; 3]; 3]>,
}

/// Undistortion answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct CalibrateUndistortResponse {
    /// The undistorted image, the input's size (bilinear, 0 where no source pixel; default
    /// `png`).
    pub image: ImageOutput,
    /// Its camera matrix (`new_K`, or `K`).
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
}

/// The operation.
pub struct Undistort;

impl Operation for Undistort {
    type Request = CalibrateUndistortRequest;
    type Response = CalibrateUndistortResponse;
    const PATH: &'static str = "/v1/calibrate/undistort";
    const SUMMARY: &'static str = "Remove lens distortion from an image (OpenCV's undistort)";
    const DESCRIPTION: &'static str = "Each output pixel (u, v) is the ray new_K^-1 [u, v, 1], distorted by `dist` (OpenCV's model: radial k1, k2, k3, tangential p1, p2) and projected by K, where the image is sampled bilinearly (0 outside): OpenCV's initUndistortRectifyMap with R = I followed by remap. Only the forward model is evaluated, so any distortion in range is exact.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::gray(), "K": [[20.0, 0.0, 7.5], [0.0, 20.0, 7.5], [0.0, 0.0, 1.0]], "dist": [-0.3, 0.05]})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<CalibrateUndistortRequest>()]
    }

    fn run(
        req: CalibrateUndistortRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<CalibrateUndistortResponse, ApiError> {
        let k = camera_matrix("K", &req.k)?;
        let d = distortion("dist", Some(&req.dist))?;
        let new_k = match &req.new_k {
            Some(n) => camera_matrix("new_K", n)?,
            None => k,
        };
        let img = ctx.decode_any("image", &req.image)?;
        let (w, h) = (img.width(), img.height());
        let map = |stop| rectify_map(&k, &d, &Matrix3::identity(), &new_k, w, h, stop);
        // An 8-bit PNG answer takes the byte remap (within 1 / 8 level of the float one before
        // its rounding to bytes), its positions computed row by row beside the taps (the same
        // table as `rectify_map`'s); every other encoding the float remap.
        let eight_bit = ctx.main_output_is_8bit(ImageKind::Unit);
        let inv = (new_k * Matrix3::identity())
            .try_inverse()
            .ok_or_else(|| KernelError::invalid("K", "the new camera matrix must be invertible"))?;
        let isa = cpu::isa();
        let out = ctx.kernel_u8_or_f32(
            img,
            eight_bit,
            |img, stop| {
                remap8_rows(img, w, h, Padding::Zero, stop, |j, row| {
                    camera_map_row(&inv, &k, &d, j, row, isa)
                })
            },
            |img, stop| {
                let m = map(stop)?;
                remap(img, &m, w, h, WarpSampling::Bilinear, Padding::Zero, stop)
            },
        )?;
        Ok(CalibrateUndistortResponse {
            image: ctx.main_image_any("image", &out, ImageKind::Unit)?,
            k: rows3(&new_k),
        })
    }
}

impl Limited for CalibrateUndistortRequest {
    const LIMITS: &'static [FieldLimit] = &[K_LIMIT, DIST_LIMIT, FieldLimit::square("new_K", 3)];
}
