//! `POST /v1/segment/graph-cut`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::cost::{io_bytes, usize3};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{Inputs, OpCtx, Operation};
use crate::http::segment::{connectivity, mask_image};
use crate::kernels::segment::graphcut::peak_bytes as graphcut_peak_bytes;
use crate::kernels::segment::graphcut::{
    BINS, ColorModel, ITERATIONS, LAMBDA, SEED_RADIUS, SIGMA, SMOOTHING,
};
use crate::kernels::segment::{Connectivity, GraphCutParams, Seeds, graph_cut};

/// Most seed points per list.
pub const MAX_SEEDS: usize = 1 << 20;

/// Colour models of the unary term.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum GraphCutModelName {
    /// Smoothed colour histograms of the seeds (default).
    Histogram,
    /// One Gaussian (diagonal covariance) per label.
    Gaussian,
}

/// Graph-cut request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct GraphCutRequest {
    /// Gray or RGB image in [0, 1].
    pub image: ImageInput,
    /// Foreground seed points `[x, y]` (pixel coordinates, rounded to the nearest pixel; may
    /// be empty when `foreground_mask` or `box` gives the foreground).
    pub foreground: Vec<[f64; 2]>,
    /// Background seed points `[x, y]` (may be empty when `background_mask` or `box` gives the
    /// background).
    pub background: Vec<[f64; 2]>,
    /// Weight of the contrast-sensitive pairwise term, nats (default 3).
    #[serde(default)]
    pub lambda: Option<f32>,
    /// Contrast scale of `exp(-|I_p - I_q|^2 / (2 sigma^2))` (default: the root mean square
    /// of neighbour differences).
    #[serde(default)]
    pub sigma: Option<f32>,
    /// Gaussian blur (pixels) of the image the contrast term reads (default 1.5; 0 = none).
    #[serde(default)]
    pub smoothing: Option<f32>,
    /// Pairwise neighbourhood, 4 or 8 (default 8).
    #[serde(default)]
    pub connectivity: Option<u32>,
    /// Colour model (default `histogram`).
    #[serde(default)]
    pub model: Option<GraphCutModelName>,
    /// Histogram bins per channel (default 16).
    #[serde(default)]
    pub bins: Option<usize>,
    /// Radius (pixels) of the disk around each seed point the models are fitted to (default
    /// 6; the hard constraint is the point itself).
    #[serde(default)]
    pub seed_radius: Option<usize>,
    /// Cut and refit rounds (GrabCut's loop; default 1, or 5 with a `box`).
    #[serde(default)]
    pub iterations: Option<usize>,
    /// Scribbles: non-zero pixels (any channel > 0.5) are foreground seeds; the image's size.
    #[serde(default)]
    pub foreground_mask: Option<ImageInput>,
    /// Scribbles: non-zero pixels are background seeds.
    #[serde(default)]
    pub background_mask: Option<ImageInput>,
    /// `[x0, y0, x1, y1]` (inclusive pixel bounds): everything outside is background; without
    /// foreground seeds the foreground model is fitted inside.
    #[serde(default, rename = "box")]
    pub bbox: Option<[usize; 4]>,
}

impl GraphCutRequest {
    const FOREGROUND: FieldLimit = FieldLimit::items("foreground", 0, MAX_SEEDS);
    const BACKGROUND: FieldLimit = FieldLimit::items("background", 0, MAX_SEEDS);
    const LAMBDA: FieldLimit = FieldLimit::number("lambda", LAMBDA);
    const SIGMA: FieldLimit = FieldLimit::number("sigma", SIGMA);
    const SMOOTHING: FieldLimit = FieldLimit::number("smoothing", SMOOTHING);
    const BINS: FieldLimit = FieldLimit::number("bins", BINS);
    const SEED_RADIUS: FieldLimit = FieldLimit::number("seed_radius", SEED_RADIUS);
    const ITERATIONS: FieldLimit = FieldLimit::number("iterations", ITERATIONS);
}

impl Limited for GraphCutRequest {
    const LIMITS: &'static [FieldLimit] = &[
        Self::FOREGROUND,
        Self::BACKGROUND,
        Self::LAMBDA,
        Self::SIGMA,
        Self::SMOOTHING,
        Self::BINS,
        Self::SEED_RADIUS,
        Self::ITERATIONS,
    ];
}

/// Graph-cut answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct GraphCutResponse {
    /// 1 on the foreground, 0 on the background (default `png`).
    pub mask: ImageOutput,
    /// The minimum energy (nats; every term rounded to 1/1000 nat before the exact cut): the
    /// energy of `mask`.
    pub energy: f64,
    /// Foreground pixels.
    pub area: usize,
    /// Cut rounds run.
    pub iterations: usize,
}

/// The operation.
pub struct GraphCutOp;

impl Operation for GraphCutOp {
    type Request = GraphCutRequest;
    type Response = GraphCutResponse;
    const PATH: &'static str = "/v1/segment/graph-cut";
    const SUMMARY: &'static str = "Foreground/background graph cut from seeds, scribbles or a box (exact Boykov-Kolmogorov min-cut)";
    const DESCRIPTION: &'static str = "Minimises E = sum_p -ln P(I_p | model of its label) + sum_{p~q} lambda exp(-|I_p - I_q|^2 / (2 sigma^2)) / |p - q| [labels differ] exactly (max-flow / min-cut), with seed pixels as hard constraints. Models: smoothed colour histograms (or Gaussians) fitted to disks of `seed_radius` around the seed points, scribble masks and, with a box, inside / outside it. A seed outside the image is a 422 naming it (`foreground[i]`); no foreground (no point, mask or box) or no background seed is a 422 naming `foreground` / `background`.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"image": examples::photo(), "foreground": [[8, 8], [7, 9]], "background": [[0, 0], [15, 15]], "lambda": 3.0})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<GraphCutRequest>()]
    }

    /// The graph's memory ([`crate::kernels::segment::graphcut::peak_bytes`]) plus the inputs
    /// and the mask.
    fn peak_bytes(req: &GraphCutRequest, inputs: &Inputs) -> u64 {
        let Some(i) = inputs.get("image") else {
            return inputs.default_peak_bytes();
        };
        let (w, h, c) = usize3(i);
        let n = if req.connectivity == Some(4) { 4 } else { 8 };
        graphcut_peak_bytes(w, h, c, n).saturating_add(io_bytes(inputs, i.pixels()))
    }

    fn run(req: GraphCutRequest, ctx: &mut OpCtx<'_>) -> Result<GraphCutResponse, ApiError> {
        GraphCutRequest::FOREGROUND.check_len(req.foreground.len())?;
        GraphCutRequest::BACKGROUND.check_len(req.background.len())?;
        let d = GraphCutParams::default();
        let params = GraphCutParams {
            lambda: GraphCutRequest::LAMBDA.check(req.lambda.unwrap_or(d.lambda))?,
            sigma: GraphCutRequest::SIGMA.check_opt(req.sigma)?,
            smoothing: GraphCutRequest::SMOOTHING.check(req.smoothing.unwrap_or(d.smoothing))?,
            connectivity: connectivity("connectivity", req.connectivity, Connectivity::Eight)?,
            model: match req.model {
                None | Some(GraphCutModelName::Histogram) => ColorModel::Histogram,
                Some(GraphCutModelName::Gaussian) => ColorModel::Gaussian,
            },
            bins: GraphCutRequest::BINS.check(req.bins.unwrap_or(d.bins))?,
            seed_radius: GraphCutRequest::SEED_RADIUS
                .check(req.seed_radius.unwrap_or(d.seed_radius))?,
            iterations: GraphCutRequest::ITERATIONS.check(
                req.iterations
                    .unwrap_or(if req.bbox.is_some() { 5 } else { d.iterations }),
            )?,
        };
        let img = ctx.decode("image", &req.image)?;
        let (w, h) = img.dims();
        let mut seeds = Seeds::from_points(w, h, &req.foreground, &req.background)?;
        for (field, input, target) in [
            (
                "foreground_mask",
                &req.foreground_mask,
                &mut seeds.foreground,
            ),
            (
                "background_mask",
                &req.background_mask,
                &mut seeds.background,
            ),
        ] {
            let Some(input) = input else { continue };
            let m = ctx.decode(field, input)?;
            if m.dims() != (w, h) {
                return Err(ApiError::invalid(
                    field,
                    format!(
                        "must be the size of image ({w} x {h}), got {} x {}",
                        m.width(),
                        m.height()
                    ),
                ));
            }
            let c = m.channels();
            for (t, px) in target.iter_mut().zip(m.data().chunks_exact(c)) {
                if px.iter().any(|&v| v > 0.5) {
                    *t = true;
                }
            }
        }
        seeds.bbox = req.bbox;
        let cut = ctx.kernel(|stop| graph_cut(&img, &seeds, &params, stop))?;
        let area = cut.mask.iter().filter(|&&m| m).count();
        let mask = mask_image(&cut.mask, w, h)?;
        Ok(GraphCutResponse {
            mask: ctx.main_image("mask", &mask, ImageKind::Unit)?,
            energy: cut.energy,
            area,
            iterations: cut.iterations,
        })
    }
}
