//! `POST /v1/shading/render`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited, exactly_one};
use crate::http::op::{OpCtx, Operation};
use crate::kernels::shading::photometric::{LIGHT_NORM, MAX_IMAGES};
use crate::kernels::shading::{normals_from_depth, render_lambertian};

/// Lambertian rendering request: a surface (normals or depth) and lights.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RenderRequest {
    /// Unit normals, 3 channels (x right, y up, z towards the camera), e.g.
    /// `photometric-stereo`'s raw `normals`; NaN = no surface. Give this or `depth`.
    #[serde(default)]
    pub normals: Option<ImageInput>,
    /// Height along +z in pixels, one channel (NaN = no surface); its normals come from central
    /// differences (one-sided at borders and holes). Give this or `normals`.
    #[serde(default)]
    pub depth: Option<ImageInput>,
    /// 1 to 64 light directions `[x, y, z]`, from the surface towards the light, unit length
    /// within 1 % (normalised).
    pub lights: Vec<[f32; 3]>,
    /// Albedo, one channel (the mean of the channels otherwise), the surface's size (default 1).
    #[serde(default)]
    pub albedo: Option<ImageInput>,
}

/// Lambertian rendering answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct RenderResponse {
    /// One image per light, `albedo x max(0, n . l)`, 0 where there is no surface (default
    /// `png`).
    pub images: Vec<ImageOutput>,
}

/// The operation.
pub struct Render;

impl Operation for Render {
    type Request = RenderRequest;
    type Response = RenderResponse;
    const PATH: &'static str = "/v1/shading/render";
    const SUMMARY: &'static str = "Lambertian rendering (albedo x max(0, n . l)) of a normal or depth map under distant lights";
    const MAIN_IMAGE: bool = false;

    fn example() -> serde_json::Value {
        json!({"normals": examples::sphere_normals(), "lights": [[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]]})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<RenderRequest>()]
    }

    fn run(req: RenderRequest, ctx: &mut OpCtx<'_>) -> Result<RenderResponse, ApiError> {
        RenderRequest::LIGHTS.check_len(req.lights.len())?;
        exactly_one(&[
            ("normals", req.normals.is_some()),
            ("depth", req.depth.is_some()),
        ])?;
        let mut lights = Vec::with_capacity(req.lights.len());
        for (i, l) in req.lights.iter().enumerate() {
            let v = l.map(f64::from);
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if !LIGHT_NORM.contains(n) {
                return Err(ApiError::invalid(
                    &format!("lights[{i}]"),
                    format!("must be a unit vector (length in {LIGHT_NORM}), got length {n:.6}"),
                ));
            }
            lights.push(v.map(|c| c / n));
        }
        let normals = match (&req.normals, &req.depth) {
            (Some(n), _) => {
                let n = ctx.decode("normals", n)?;
                if n.channels() != 3 {
                    return Err(ApiError::invalid(
                        "normals",
                        format!("must have 3 channels, got {}", n.channels()),
                    ));
                }
                n
            }
            (None, Some(d)) => {
                let d = ctx.decode("depth", d)?;
                if d.channels() != 1 {
                    return Err(ApiError::invalid(
                        "depth",
                        format!("must have 1 channel, got {}", d.channels()),
                    ));
                }
                ctx.kernel(|_| normals_from_depth(&d))?
            }
            (None, None) => return Err(ApiError::invalid("normals", "give normals or depth")),
        };
        let albedo = match &req.albedo {
            Some(a) => {
                let a = ctx.decode("albedo", a)?;
                if a.dims() != normals.dims() {
                    return Err(ApiError::invalid(
                        "albedo",
                        format!(
                            "must be the surface's size ({} x {}), got {} x {}",
                            normals.width(),
                            normals.height(),
                            a.width(),
                            a.height()
                        ),
                    ));
                }
                Some(a.to_gray_mean())
            }
            None => None,
        };
        let rendered = ctx.kernel(|_| {
            lights
                .iter()
                .map(|&l| render_lambertian(&normals, albedo.as_ref(), l))
                .collect::<Result<Vec<_>, _>>()
        })?;
        let images = rendered
            .iter()
            .enumerate()
            .map(|(i, img)| ctx.image(&format!("images[{i}]"), img, ImageKind::Unit))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(RenderResponse { images })
    }
}

impl RenderRequest {
    const LIGHTS: FieldLimit = FieldLimit::items("lights", 1, MAX_IMAGES);
}

impl Limited for RenderRequest {
    const LIMITS: &'static [FieldLimit] = &[Self::LIGHTS];
    const ONE_OF: &'static [&'static [&'static str]] = &[&["normals", "depth"]];
}
