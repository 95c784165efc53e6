//! `POST /v1/geometry/warp`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::cost::{io_bytes, usize3};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::geometry::fit::from_rows;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{Inputs, OpCtx, Operation};
use crate::http::params::{PaddingName, padding};
use crate::kernels::warp::perspective::peak_bytes as warp_peak_bytes;
use crate::kernels::warp::perspective::{OFFSET, SIDE, check_matrix3};
use crate::kernels::warp::{WarpParams, WarpSampling, warp_perspective, warp_perspective8};

/// Interpolations of `geometry/warp`.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum WarpInterpolationName {
    /// Nearest sample.
    Nearest,
    /// Bilinear (default, `cv2.INTER_LINEAR`).
    Bilinear,
    /// Keys bicubic, `a = -0.75` (`cv2.INTER_CUBIC`).
    Bicubic,
}

/// Warp request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GeometryWarpRequest {
    /// The image (every channel is warped).
    pub image: ImageInput,
    /// 3x3 matrix, rows, mapping source pixel positions to output positions
    /// (`[X, Y, W] = matrix [x, y, 1]`, position `(X/W, Y/W)`), e.g. `geometry/fit`'s answer.
    pub matrix: [[f64; 3]; 3],
    /// Output width (default the image's).
    #[serde(default)]
    pub width: Option<usize>,
    /// Output height (default the image's).
    #[serde(default)]
    pub height: Option<usize>,
    /// Output position `[ox, oy]` of output pixel (0, 0) (default `[0, 0]`): output pixel
    /// `(i, j)` shows position `(i + ox, j + oy)`.
    #[serde(default)]
    pub offset: Option<[f64; 2]>,
    /// Interpolation (default `bilinear`).
    #[serde(default)]
    pub interpolation: Option<WarpInterpolationName>,
    /// Border mode: samples outside the image (default `zero`, `cv2.BORDER_CONSTANT` with 0;
    /// `replicate`, `reflect`, ... as elsewhere).
    #[serde(default)]
    pub padding: Option<PaddingName>,
    /// The value outside with `padding: constant` (default 0).
    #[serde(default)]
    pub value: Option<f32>,
    /// The matrix maps output positions to the image instead (OpenCV's `WARP_INVERSE_MAP`;
    /// default false).
    #[serde(default)]
    pub inverse: Option<bool>,
}

/// Warp answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct GeometryWarpResponse {
    /// The warped image (default `png`).
    pub image: ImageOutput,
}

/// The operation.
pub struct Warp;

impl Operation for Warp {
    type Request = GeometryWarpRequest;
    type Response = GeometryWarpResponse;
    const PATH: &'static str = "/v1/geometry/warp";
    const SUMMARY: &'static str =
        "Warp an image by a 3x3 matrix (homography, affine), like cv2.warpPerspective";
    const DESCRIPTION: &'static str = "Each output pixel reads the image at matrix^-1 (i + ox, j + oy, 1) (pixel centres), interpolated bilinearly, bicubically or by the nearest sample; samples outside come from `padding`. An 8-bit file answered as an 8-bit PNG is interpolated on bytes and rounded (the float path otherwise). A singular or non-finite matrix is a 422 naming `matrix`; an output over the pixel limit a 422 naming `width`.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "matrix": [[0.9, 0.1, 2.0], [-0.05, 1.0, 1.0], [0.002, 0.001, 1.0]], "width": 20, "height": 18, "interpolation": "bilinear", "padding": "replicate"})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<GeometryWarpRequest>()]
    }

    /// The output's memory ([`crate::kernels::warp::perspective::peak_bytes`], the requested
    /// `width x height`, default the input's) plus the input and the encoded answer.
    fn peak_bytes(req: &GeometryWarpRequest, inputs: &Inputs) -> u64 {
        let Some(i) = inputs.get("image") else {
            return inputs.default_peak_bytes();
        };
        let (iw, ih, c) = usize3(i);
        let side = |v: Option<usize>, d: usize| v.unwrap_or(d).clamp(1, SIDE.max as usize);
        let (w, h) = (side(req.width, iw), side(req.height, ih));
        // An output over the pixel limit is refused by `run`, naming `width`.
        let (w, h) = if (w as u64) * (h as u64) > inputs.max_pixels() {
            (iw, ih)
        } else {
            (w, h)
        };
        let out = (w as u64) * (h as u64) * c as u64;
        warp_peak_bytes(w, h, c).saturating_add(io_bytes(inputs, out))
    }

    fn run(
        req: GeometryWarpRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<GeometryWarpResponse, ApiError> {
        let pad = padding(req.padding, req.value, PaddingName::Zero)?;
        let h = from_rows(&req.matrix);
        check_matrix3(&h, "matrix")?;
        let width = GeometryWarpRequest::WIDTH.check_opt(req.width)?;
        let height = GeometryWarpRequest::HEIGHT.check_opt(req.height)?;
        let offset = req.offset.unwrap_or([0.0, 0.0]);
        GeometryWarpRequest::OFFSET.check_each(&offset)?;
        if let (Some(w), Some(hh)) = (width, height)
            && (w as u64) * (hh as u64) > ctx.max_pixels()
        {
            return Err(ApiError::invalid(
                "width",
                format!(
                    "{w} x {hh} is over the limit of {} pixels",
                    ctx.max_pixels()
                ),
            ));
        }
        let img = ctx.decode_any("image", &req.image)?;
        let (w, hh) = (width.unwrap_or(img.width()), height.unwrap_or(img.height()));
        if (w as u64) * (hh as u64) > ctx.max_pixels() {
            return Err(ApiError::invalid(
                "width",
                format!(
                    "{w} x {hh} is over the limit of {} pixels",
                    ctx.max_pixels()
                ),
            ));
        }
        let params = WarpParams {
            width: w,
            height: hh,
            offset,
            sampling: match req.interpolation {
                Some(WarpInterpolationName::Nearest) => WarpSampling::Nearest,
                Some(WarpInterpolationName::Bicubic) => WarpSampling::Bicubic,
                _ => WarpSampling::Bilinear,
            },
            padding: pad,
            inverse: req.inverse.unwrap_or(false),
        };
        let eight_bit = ctx.main_output_is_8bit(ImageKind::Unit) && pad.constant_is_8bit();
        let out = ctx.kernel_u8_or_f32(
            img,
            eight_bit,
            |img, stop| warp_perspective8(img, &h, &params, stop),
            |img, stop| warp_perspective(img, &h, &params, stop),
        )?;
        Ok(GeometryWarpResponse {
            image: ctx.main_image_any("image", &out, ImageKind::Unit)?,
        })
    }
}

impl GeometryWarpRequest {
    const WIDTH: FieldLimit = FieldLimit::number("width", SIDE);
    const HEIGHT: FieldLimit = FieldLimit::number("height", SIDE);
    const OFFSET: FieldLimit = FieldLimit::each("offset", OFFSET, 2, 2);
}

impl Limited for GeometryWarpRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::WIDTH, Self::HEIGHT, Self::OFFSET];
}
