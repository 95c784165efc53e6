//! `POST /v1/stereo/disparity`.

use serde::{Deserialize, Serialize};
use serde_json::json;
use utoipa::ToSchema;

use crate::http::codec::{ImageInput, ImageKind, ImageOutput};
use crate::http::cost::{io_bytes, usize3};
use crate::http::error::ApiError;
use crate::http::examples;
use crate::http::limits::{self, ComponentLimits, FieldLimit, Limited};
use crate::http::op::{Inputs, OpCtx, Operation};
use crate::kernels::Image;
use crate::kernels::stereo::{
    Aggregation, BP_ITERATIONS, BP_LEVELS, BP_SMOOTHNESS, BP_TRUNCATION, CostFilter, MAX_DISPARITY,
    MIN_DISPARITY, MatchingCost, StereoParams, check_disparity_range, disparity,
    estimate_cost_volume_bytes, peak_bytes as stereo_peak_bytes,
};

/// Matching costs.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum StereoCostName {
    /// Census transform, Hamming distance.
    Census,
    /// Census + absolute colour difference (ADCensus; the default).
    AdCensus,
    /// Clipped gradient difference.
    Gradient,
    /// Truncated absolute difference.
    Sad,
    /// Birchfield-Tomasi sampling-insensitive difference.
    Bt,
}

/// Optimisers.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum StereoMethodName {
    /// Semi-global matching (default).
    Sgm,
    /// Winner takes all after cost filtering.
    Wta,
    /// Loopy belief propagation (min-sum, red-black, coarse-to-fine; Felzenszwalb-Huttenlocher)
    /// with the truncated linear smoothness `min(bp_smoothness |dd|, bp_truncation)`.
    Bp,
}

/// Cost filters before the optimiser.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum StereoFilterName {
    /// None.
    None,
    /// Box filter.
    Box,
    /// Bilateral-weighted (separable approximation).
    Bilateral,
    /// Cross-based support regions (ADCensus; the default).
    Cross,
}

/// Disparity request.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DisparityRequest {
    /// Left image of a rectified pair (gray or RGB).
    pub left: ImageInput,
    /// Right image, the size of `left`.
    pub right: ImageInput,
    /// One past the largest disparity searched (pixels), above `min_disparity` by 1 to 1024
    /// (the number of disparities searched).
    pub max_disparity: i32,
    /// Smallest disparity searched (pixels, default 0, may be negative).
    #[serde(default)]
    pub min_disparity: Option<i32>,
    /// `sgm` (default), `wta` or `bp`.
    #[serde(default)]
    pub method: Option<StereoMethodName>,
    /// Matching cost (default `ad-census`).
    #[serde(default)]
    pub cost: Option<StereoCostName>,
    /// Cost filter (default `cross`).
    #[serde(default)]
    pub cost_filter: Option<StereoFilterName>,
    /// SGM paths, 4 or 8 (default 8).
    #[serde(default)]
    pub paths: Option<usize>,
    /// BP: smoothness slope per label of disparity difference, in matching-cost units (1 = the
    /// largest cost; default 0.02).
    #[serde(default)]
    pub bp_smoothness: Option<f32>,
    /// BP: truncation of the smoothness, cost units, at least `bp_smoothness` (default 1).
    #[serde(default)]
    pub bp_truncation: Option<f32>,
    /// BP: iterations per pyramid level (default 5).
    #[serde(default)]
    pub bp_iterations: Option<usize>,
    /// BP: pyramid levels (1 = single scale; default 5).
    #[serde(default)]
    pub bp_levels: Option<usize>,
    /// Left-right consistency check (default true).
    #[serde(default)]
    pub lr_check: Option<bool>,
    /// Parabola sub-pixel refinement (default true).
    #[serde(default)]
    pub subpixel: Option<bool>,
    /// Fill rejected pixels (occlusions from the background side; default true). With
    /// `false`, rejected pixels are NaN in `disparity`. `valid` tells which were measured either way.
    #[serde(default)]
    pub fill: Option<bool>,
    /// Also return `picture`: the colour-mapped disparity that `Accept: image/png` answers with.
    #[serde(default)]
    pub visualize: Option<bool>,
}

/// Disparity answer.
#[derive(Debug, Serialize, ToSchema)]
pub struct DisparityResponse {
    /// Left-view disparity in pixels: left(x, y) matches right(x - d, y). Default `raw`
    /// (invalid NaN); `png16` is KITTI's d x 256 with 0 invalid.
    pub disparity: ImageOutput,
    /// 1 where the disparity was measured (passed uniqueness, left-right and speckle checks),
    /// 0 where it was rejected (default `png`).
    pub valid: ImageOutput,
    /// Fraction of pixels measured.
    pub valid_fraction: f64,
    /// Colour-mapped disparity (with `visualize`; default `png`): the turbo map from dark blue at
    /// the smallest valid disparity to dark red at the largest, invalid (NaN) black.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub picture: Option<ImageOutput>,
}

/// The operation.
pub struct Disparity;

impl Operation for Disparity {
    type Request = DisparityRequest;
    type Response = DisparityResponse;
    const PATH: &'static str = "/v1/stereo/disparity";
    const SUMMARY: &'static str = "Disparity of a rectified pair: AD-Census, cross aggregation, 8-path SGM (or BP), LR check, sub-pixel, hole filling";
    const DESCRIPTION: &'static str = "The cost volume's memory is checked against its budget before any work (422 naming max_disparity beyond it). The main image is `disparity`: `Accept: image/png` draws it with the turbo colour map over its valid range (invalid black); add `encoding: png16` for KITTI's d x 256 instead.";
    const MAIN_IMAGE: bool = true;

    fn example() -> serde_json::Value {
        json!({"left": examples::left(), "right": examples::right(), "max_disparity": 16})
    }

    fn limits() -> Vec<ComponentLimits> {
        vec![limits::of::<DisparityRequest>()]
    }

    /// The kernel's own estimate ([`crate::kernels::stereo::peak_bytes`]: cost volume, SGM sums or
    /// BP messages, per-pixel planes) plus both inputs and the answer's images.
    fn peak_bytes(req: &DisparityRequest, inputs: &Inputs) -> u64 {
        let Some(l) = inputs.get("left") else {
            return inputs.default_peak_bytes();
        };
        let d = StereoParams::default();
        let p = StereoParams {
            min_disparity: req.min_disparity.unwrap_or(0),
            max_disparity: req.max_disparity,
            aggregation: match req.method {
                None => d.aggregation,
                Some(StereoMethodName::Sgm) => Aggregation::Sgm,
                Some(StereoMethodName::Wta) => Aggregation::Wta,
                Some(StereoMethodName::Bp) => Aggregation::Bp,
            },
            cost_filter: match req.cost_filter {
                None => d.cost_filter,
                Some(StereoFilterName::None) => CostFilter::None,
                Some(StereoFilterName::Box) => CostFilter::Box,
                Some(StereoFilterName::Bilateral) => CostFilter::Bilateral,
                Some(StereoFilterName::Cross) => CostFilter::Cross,
            },
            ..d
        };
        let (w, h, c) = usize3(l);
        stereo_peak_bytes(w, h, c, &p).saturating_add(io_bytes(inputs, l.pixels() * 3))
    }

    fn run(req: DisparityRequest, ctx: &mut OpCtx<'_>) -> Result<DisparityResponse, ApiError> {
        let d = StereoParams::default();
        let min_disparity =
            DisparityRequest::MIN_DISPARITY.check(req.min_disparity.unwrap_or(0))?;
        DisparityRequest::MAX_DISPARITY.check(req.max_disparity)?;
        // Cross-field: max_disparity above min_disparity by 1 to MAX_DISPARITIES.
        let ndisp = check_disparity_range(min_disparity, req.max_disparity)?;
        let paths = DisparityRequest::PATHS.check_value(req.paths.unwrap_or(d.sgm_paths))?;
        let params = StereoParams {
            min_disparity,
            max_disparity: req.max_disparity,
            cost: match req.cost {
                None => d.cost,
                Some(StereoCostName::Census) => MatchingCost::Census,
                Some(StereoCostName::AdCensus) => MatchingCost::AdCensus,
                Some(StereoCostName::Gradient) => MatchingCost::Gradient,
                Some(StereoCostName::Sad) => MatchingCost::Sad,
                Some(StereoCostName::Bt) => MatchingCost::Bt,
            },
            cost_filter: match req.cost_filter {
                None => d.cost_filter,
                Some(StereoFilterName::None) => CostFilter::None,
                Some(StereoFilterName::Box) => CostFilter::Box,
                Some(StereoFilterName::Bilateral) => CostFilter::Bilateral,
                Some(StereoFilterName::Cross) => CostFilter::Cross,
            },
            aggregation: match req.method {
                None => d.aggregation,
                Some(StereoMethodName::Sgm) => Aggregation::Sgm,
                Some(StereoMethodName::Wta) => Aggregation::Wta,
                Some(StereoMethodName::Bp) => Aggregation::Bp,
            },
            bp_smoothness: DisparityRequest::BP_SMOOTHNESS
                .check(req.bp_smoothness.unwrap_or(d.bp_smoothness))?,
            bp_truncation: DisparityRequest::BP_TRUNCATION
                .check(req.bp_truncation.unwrap_or(d.bp_truncation))?,
            bp_iterations: DisparityRequest::BP_ITERATIONS
                .check(req.bp_iterations.unwrap_or(d.bp_iterations))?,
            bp_levels: DisparityRequest::BP_LEVELS.check(req.bp_levels.unwrap_or(d.bp_levels))?,
            sgm_paths: paths,
            lr_check: req.lr_check.unwrap_or(d.lr_check),
            subpixel: req.subpixel.unwrap_or(d.subpixel),
            fill_holes: req.fill.unwrap_or(d.fill_holes),
            ..d
        };
        let left = ctx.decode("left", &req.left)?;
        // The memory budget is known from the left image's size alone: refuse before decoding more.
        let need = estimate_cost_volume_bytes(
            left.width(),
            left.height(),
            ndisp,
            params.aggregation,
            params.cost_filter,
        );
        if need > params.max_cost_volume_bytes {
            return Err(ApiError::invalid(
                "max_disparity",
                format!(
                    "{} x {} x {ndisp} disparities needs {} MiB of cost volume, over the budget of {} MiB",
                    left.width(),
                    left.height(),
                    need >> 20,
                    params.max_cost_volume_bytes >> 20
                ),
            ));
        }
        let right = ctx.decode("right", &req.right)?;
        if right.dims() != left.dims() {
            return Err(ApiError::invalid(
                "right",
                format!(
                    "must be the size of left ({} x {}), got {} x {}",
                    left.width(),
                    left.height(),
                    right.width(),
                    right.height()
                ),
            ));
        }
        let map = ctx.kernel(|stop| disparity(&left, &right, &params, stop))?;
        let valid_img = Image::from_vec(
            map.disparity.width(),
            map.disparity.height(),
            1,
            map.valid
                .iter()
                .map(|&v| if v { 1.0 } else { 0.0 })
                .collect(),
        )?;
        let valid_fraction =
            map.valid.iter().filter(|&&v| v).count() as f64 / map.valid.len().max(1) as f64;
        let picture = if req.visualize.unwrap_or(false) {
            let pic = ctx.kernel(|_| Ok(ImageKind::Disparity.picture(&map.disparity)))?;
            Some(ctx.image("picture", &pic, ImageKind::Unit)?)
        } else {
            None
        };
        Ok(DisparityResponse {
            disparity: ctx.main_image("disparity", &map.disparity, ImageKind::Disparity)?,
            valid: ctx.image("valid", &valid_img, ImageKind::Unit)?,
            valid_fraction,
            picture,
        })
    }
}

impl DisparityRequest {
    const PATHS: FieldLimit = FieldLimit::values("paths", &[4, 8]);
    const MIN_DISPARITY: FieldLimit = FieldLimit::number("min_disparity", MIN_DISPARITY);
    const MAX_DISPARITY: FieldLimit = FieldLimit::number("max_disparity", MAX_DISPARITY);
    const BP_SMOOTHNESS: FieldLimit = FieldLimit::number("bp_smoothness", BP_SMOOTHNESS);
    const BP_TRUNCATION: FieldLimit = FieldLimit::number("bp_truncation", BP_TRUNCATION);
    const BP_ITERATIONS: FieldLimit = FieldLimit::number("bp_iterations", BP_ITERATIONS);
    const BP_LEVELS: FieldLimit = FieldLimit::number("bp_levels", BP_LEVELS);
}

impl Limited for DisparityRequest {
    const LIMITS: &'static [FieldLimit] = &[
        Self::PATHS,
        Self::MIN_DISPARITY,
        Self::MAX_DISPARITY,
        Self::BP_SMOOTHNESS,
        Self::BP_TRUNCATION,
        Self::BP_ITERATIONS,
        Self::BP_LEVELS,
    ];
}
