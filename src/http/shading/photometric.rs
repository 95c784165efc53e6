//! `POST /v1/shading/photometric-stereo`.

use base64::Engine as _;
use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use super::{decode_gray_stack, decode_mask};
use crate::http::codec::{B64, ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::Image;
use crate::kernels::color::colormap::normals_to_rgb;
use crate::kernels::shading::integrate::{LAMBDA, MAX_ITERATIONS, TOLERANCE};
use crate::kernels::shading::photometric::{
    MAX_IMAGES, MIN_IMAGES, OUTLIER, ROBUST_SCALE, SATURATION, SHADOW,
};
use crate::kernels::shading::{
    IntegrateMethod, IntegrateParams, PhotometricParams, PlyFormat, check_lights, depth_mesh_ply,
    integrate, photometric_stereo, shade,
};

/// Integration of the normals into depth.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum PhotometricIntegrateName {
    /// Masked weighted least squares `sum n_z^2 ((g_x - f_x * Z)^2 + (g_y - f_y * Z)^2) +
    /// lambda ||Laplacian Z||^2` by Jacobi-preconditioned conjugate gradients started from
    /// Frankot-Chellappa (default).
    Cg,
    /// Fourier projection onto integrable surfaces on the mirror-extended image (Neumann
    /// border), zero frequency free.
    FrankotChellappa,
    /// No depth (`depth` is left out of the answer).
    None,
}

/// PLY encodings.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum PhotometricPlyName {
    /// `ply` holds the ASCII PLY text.
    Ascii,
    /// `ply` holds base64 of a `binary_little_endian` PLY file.
    Binary,
}

/// Photometric stereo request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PhotometricStereoRequest {
    /// 3 to 64 images of one static scene from one camera, one per light, all of one size
    /// (colour images are reduced to the mean of R, G, B). Linear intensities are assumed.
    pub images: Vec<ImageInput>,
    /// One direction `[x, y, z]` per image, from the surface towards the light, x right, y up,
    /// z towards the camera; unit length within 1 % (normalised, refused beyond), not all in
    /// one plane (422 `lights` for a rank-deficient set).
    pub lights: Vec<[f32; 3]>,
    /// Pixels to solve (mean of channels > 0.5), the images' size; default every pixel.
    #[serde(default)]
    pub mask: Option<ImageInput>,
    /// Samples below this are shadow and excluded per pixel (default 0.02).
    #[serde(default)]
    pub shadow: Option<f32>,
    /// Samples above this are saturated and excluded per pixel (default 0.99).
    #[serde(default)]
    pub saturation: Option<f32>,
    /// Specular rejection: while the sample furthest above the Lambertian fit exceeds it by more
    /// than `outlier x albedo`, drop it and refit, keeping at least half of the usable lights
    /// and at least 3 (default 0.05; 0 = off).
    #[serde(default)]
    pub outlier: Option<f32>,
    /// Robust refinement after light selection: iteratively reweighted least squares with
    /// Cauchy weights `1 / (1 + (r_i / (robust_scale x albedo))^2)` on the residuals `r_i` of
    /// the used lights, at most 10 rounds; samples the Lambertian model does not explain (dark or
    /// bright) count less and less (default 0.02; 0 = plain least squares).
    #[serde(default)]
    pub robust_scale: Option<f32>,
    /// Depth integration: `cg` (default), `frankot-chellappa` or `none`.
    #[serde(default)]
    pub integrate: Option<PhotometricIntegrateName>,
    /// `cg`: weight of the Laplacian regulariser (default 0).
    #[serde(default)]
    pub lambda: Option<f64>,
    /// `cg`: iteration cap (default 2000).
    #[serde(default)]
    pub max_iterations: Option<usize>,
    /// `cg`: relative residual at which it stops (default 1e-6).
    #[serde(default)]
    pub tolerance: Option<f64>,
    /// Also return `normals_picture` ((n + 1) / 2 as RGB) and, with depth, `depth_picture`
    /// (the depth's normals rendered with albedo 1 under the light (-1, 1, 2) / sqrt(6)).
    #[serde(default)]
    pub pictures: Option<bool>,
    /// Also return `ply`, a triangle mesh of the depth: vertex (x, -row, depth) per pixel with a
    /// depth, two triangles per 2 x 2 block, counter-clockwise seen from +z.
    #[serde(default)]
    pub ply: Option<PhotometricPlyName>,
}

/// Photometric stereo answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct PhotometricStereoResponse {
    /// Unit normals, 3 channels (x right, y up, z towards the camera); default `raw`, NaN where
    /// invalid (outside the mask, fewer than 3 usable lights, or a degenerate light subset).
    pub normals: ImageOutput,
    /// Albedo |b| (the least-squares `b = albedo x normal`), one channel, in the images' units
    /// for unit-intensity lights; default `raw`, NaN where invalid.
    pub albedo: ImageOutput,
    /// Height along +z in pixels, mean 0 over pixels with a depth, NaN elsewhere; default
    /// `raw`; left out with `integrate: none`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth: Option<ImageOutput>,
    /// Fraction of the mask's pixels (of all pixels without a mask) with a normal.
    pub valid_fraction: f64,
    /// `cg`: iterations run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iterations: Option<usize>,
    /// `cg`: final relative residual of the normal equations.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub residual: Option<f64>,
    /// With `pictures`: (n + 1) / 2 as RGB, invalid black (default `png`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub normals_picture: Option<ImageOutput>,
    /// With `pictures` and a depth: the shaded depth (default `png`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth_picture: Option<ImageOutput>,
    /// With `ply`: the mesh, ASCII text or base64 of the binary file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ply: Option<String>,
}

/// The light of `depth_picture`.
const PICTURE_LIGHT: [f64; 3] = [
    -0.408_248_290_463_863,
    0.408_248_290_463_863,
    0.816_496_580_927_726,
];

/// The operation.
pub struct PhotometricStereoOp;

impl Operation for PhotometricStereoOp {
    type Request = PhotometricStereoRequest;
    type Response = PhotometricStereoResponse;
    const PATH: &'static str = "/v1/shading/photometric-stereo";
    const SUMMARY: &'static str = "Lambertian photometric stereo (per-pixel shadow, saturation and highlight rejection), normals to depth (CG or Frankot-Chellappa)";
    const DESCRIPTION: &'static str = "Per pixel, b = argmin sum_i (l_i . b - I_i)^2 over the usable lights (shadow <= I_i <= saturation, specular outliers dropped), refined by Cauchy-weighted IRLS (robust_scale); albedo |b|, normal b/|b|. Pseudo-inverses are cached per light subset. Gradients g_x = -n_x/n_z, g_row = +n_y/n_z (rows go down while y is up; n_z floored at 0.05), integrated to depth (height along +z, pixels, mean 0). `Accept: image/png` returns the normals as (n + 1) / 2.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        let images: Vec<serde_json::Value> = examples::SPHERE_LIGHTS
            .iter()
            .map(|&l| examples::shaded_sphere(l))
            .collect();
        json!({"images": images, "lights": examples::SPHERE_LIGHTS, "mask": examples::sphere_mask(), "integrate": "cg"})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<PhotometricStereoRequest>()]
    }

    fn run(
        req: PhotometricStereoRequest,
        ctx: &mut OpCtx<'_>,
    ) -> Result<PhotometricStereoResponse, ApiError> {
        type R = PhotometricStereoRequest;
        R::IMAGES.check_len(req.images.len())?;
        R::LIGHTS.check_len(req.lights.len())?;
        if req.lights.len() != req.images.len() {
            return Err(ApiError::invalid(
                "lights",
                format!(
                    "must hold one direction per image ({}), got {}",
                    req.images.len(),
                    req.lights.len()
                ),
            ));
        }
        check_lights(&req.lights)?;
        let d = PhotometricParams::default();
        let params = PhotometricParams {
            shadow: R::SHADOW.check(req.shadow.unwrap_or(d.shadow))?,
            saturation: R::SATURATION.check(req.saturation.unwrap_or(d.saturation))?,
            outlier: R::OUTLIER.check(req.outlier.unwrap_or(d.outlier))?,
            robust_scale: R::ROBUST_SCALE.check(req.robust_scale.unwrap_or(d.robust_scale))?,
        };
        if params.shadow >= params.saturation {
            return Err(ApiError::invalid(
                "shadow",
                format!(
                    "must be below saturation ({}), got {}",
                    params.saturation, params.shadow
                ),
            ));
        }
        let di = IntegrateParams::default();
        let lambda = R::LAMBDA.check(req.lambda.unwrap_or(di.lambda))?;
        let max_iterations =
            R::MAX_ITERATIONS.check(req.max_iterations.unwrap_or(di.max_iterations))?;
        let tolerance = R::TOLERANCE.check(req.tolerance.unwrap_or(di.tolerance))?;
        let method = match req.integrate.unwrap_or(PhotometricIntegrateName::Cg) {
            PhotometricIntegrateName::Cg => Some(IntegrateMethod::Cg),
            PhotometricIntegrateName::FrankotChellappa => Some(IntegrateMethod::FrankotChellappa),
            PhotometricIntegrateName::None => None,
        };
        if req.ply.is_some() && method.is_none() {
            return Err(ApiError::invalid(
                "ply",
                "meshes the depth: choose an integration other than none",
            ));
        }
        let images = decode_gray_stack(ctx, &req.images)?;
        let dims = images[0].dims();
        let mask = req
            .mask
            .as_ref()
            .map(|m| decode_mask(ctx, m, dims))
            .transpose()?;
        let ps = ctx.kernel(|stop| {
            photometric_stereo(&images, &req.lights, mask.as_deref(), &params, stop)
        })?;
        drop(images);
        let solved = ps.valid.iter().filter(|&&v| v).count();
        let considered = mask
            .as_ref()
            .map_or(ps.valid.len(), |m| m.iter().filter(|&&v| v).count());
        let valid_fraction = solved as f64 / considered.max(1) as f64;
        let depth = match method {
            None => None,
            Some(method) => {
                let p = IntegrateParams {
                    method,
                    lambda,
                    max_iterations,
                    tolerance,
                };
                Some(ctx.kernel(|stop| integrate(&ps.normals, mask.as_deref(), &p, stop))?)
            }
        };
        let pictures = req.pictures.unwrap_or(false);
        let normals_picture = if pictures {
            let pic = ctx.kernel(|_| Ok(normals_to_rgb(&ps.normals)))?;
            Some(ctx.image("normals_picture", &pic, ImageKind::Unit)?)
        } else {
            None
        };
        let depth_picture = match (&depth, pictures) {
            (Some(z), true) => {
                let pic: Image = ctx.kernel(|_| shade(&z.depth, PICTURE_LIGHT))?;
                Some(ctx.image("depth_picture", &pic, ImageKind::Unit)?)
            }
            _ => None,
        };
        let ply = match (&depth, req.ply) {
            (Some(z), Some(PhotometricPlyName::Ascii)) => {
                let bytes = ctx.kernel(|_| depth_mesh_ply(&z.depth, PlyFormat::Ascii))?;
                Some(String::from_utf8_lossy(&bytes).into_owned())
            }
            (Some(z), Some(PhotometricPlyName::Binary)) => {
                let bytes = ctx.kernel(|_| depth_mesh_ply(&z.depth, PlyFormat::Binary))?;
                Some(B64.encode(bytes))
            }
            _ => None,
        };
        let cg = method == Some(IntegrateMethod::Cg);
        Ok(PhotometricStereoResponse {
            normals: ctx.main_image("normals", &ps.normals, ImageKind::Normals)?,
            albedo: ctx.image("albedo", &ps.albedo, ImageKind::Field)?,
            depth: depth
                .as_ref()
                .map(|z| ctx.image("depth", &z.depth, ImageKind::Field))
                .transpose()?,
            valid_fraction,
            iterations: depth.as_ref().filter(|_| cg).map(|z| z.iterations),
            residual: depth.as_ref().filter(|_| cg).map(|z| z.residual),
            normals_picture,
            depth_picture,
            ply,
        })
    }
}

impl PhotometricStereoRequest {
    const IMAGES: FieldLimit = FieldLimit::items("images", MIN_IMAGES, MAX_IMAGES);
    const LIGHTS: FieldLimit = FieldLimit::items("lights", MIN_IMAGES, MAX_IMAGES);
    const SHADOW: FieldLimit = FieldLimit::number("shadow", SHADOW);
    const SATURATION: FieldLimit = FieldLimit::number("saturation", SATURATION);
    const OUTLIER: FieldLimit = FieldLimit::number("outlier", OUTLIER);
    const ROBUST_SCALE: FieldLimit = FieldLimit::number("robust_scale", ROBUST_SCALE);
    const LAMBDA: FieldLimit = FieldLimit::number("lambda", LAMBDA);
    const MAX_ITERATIONS: FieldLimit = FieldLimit::number("max_iterations", MAX_ITERATIONS);
    const TOLERANCE: FieldLimit = FieldLimit::number("tolerance", TOLERANCE);
}

impl Limited for PhotometricStereoRequest {
    const LIMITS: &'static [FieldLimit] = &[
        Self::IMAGES,
        Self::LIGHTS,
        Self::SHADOW,
        Self::SATURATION,
        Self::OUTLIER,
        Self::ROBUST_SCALE,
        Self::LAMBDA,
        Self::MAX_ITERATIONS,
        Self::TOLERANCE,
    ];
}
