//! Rectified binocular stereo: matching costs, cost filtering, semi-global matching,
//! refinement, depth and point clouds.
//!
//! # Conventions
//! - Inputs are rectified left/right images of the same size, values in `[0, 1]` (gray or
//!   colour; they are quantised to 8 bits, colour is used by the AD term, the cross support and
//!   the hole filling, census and SGM work on the gray mean).
//! - Disparity `d` means left `(x, y)` matches right `(x - d, y)`; the search range is
//!   `[min_disparity, max_disparity)` (integer labels), refined to sub-pixel.
//! - Output disparity is in pixels, `f32`, NaN where invalid (unless holes are filled).
//!
//! # Pipeline of [`disparity`]
//! 1. matching cost ([`MatchingCost`]) into a `u16` volume `[y][x][d]`, normalised so one unit
//!    of the API's cost scale (`p1`, `p2`) is the maximum cost (1024 quantisation levels);
//! 2. optional cost filtering ([`CostFilter`]: box, separable bilateral-weighted, cross-based);
//! 3. optimisation ([`Aggregation`]): winner-takes-all on the filtered cost or SGM (4/8 paths,
//!    adaptive P2);
//! 4. uniqueness test, left-right check (right map from the same volume), speckle removal,
//!    iterative region voting, depth-discontinuity adjustment, hole filling from the background
//!    side, sub-pixel parabola fit, median filter.
//!
//! Memory: the cost volume and the SGM sums are `u16`, 2 bytes each per (pixel, disparity);
//! [`estimate_cost_volume_bytes`] gives the peak, checked against
//! [`StereoParams::max_cost_volume_bytes`] before anything is allocated.

mod aggregate;
mod bp;
mod cost;
mod output;
mod refine;
mod sgm;

pub use cost::MatchingCost;
pub use output::{
    BASELINE, DOFFS, FOCAL, Intrinsics, MAX_DEPTH, colorize_disparity, depth_from_disparity,
    point_cloud_ply,
};

use crate::kernels::cpu;
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};
use aggregate::CrossSettings;
use cost::{COST_ONE, CostSettings};
use refine::{MISMATCH, VALID};
use sgm::SgmSettings;

/// Filtering of the cost volume before the optimiser.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CostFilter {
    /// No filtering (pixelwise costs, or the census window alone).
    None,
    /// Mean over a `(2 filter_radius + 1)^2` square window (clipped at the borders).
    Box,
    /// Separable adaptive-support-weight filter on the left gray image, radius `filter_radius`,
    /// weights `exp(-|dI| / bilateral_gamma_color - dist / bilateral_gamma_space)`.
    Bilateral,
    /// Cross-based support regions on the left image (Mei et al. 2011, `cross_*` settings),
    /// `cross_iterations` alternating passes.
    Cross,
}

/// The optimiser over the (filtered) cost volume.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Aggregation {
    /// Winner-takes-all on the filtered cost.
    Wta,
    /// Semi-global matching with `sgm_paths` paths.
    Sgm,
    /// Loopy belief propagation (min-sum, red-black, multi-scale; Felzenszwalb and Huttenlocher
    /// 2006) on the 4-connected grid with the truncated linear smoothness
    /// `V(a) = min(bp_smoothness |a|, bp_truncation)`; `bp_levels` levels, `bp_iterations`
    /// iterations each. The beliefs replace the SGM sums in the rest of the pipeline.
    Bp,
}

/// Settings of [`disparity`]. Costs and penalties are in normalised cost units (1 = the largest
/// matching cost).
#[derive(Clone, Debug, PartialEq)]
pub struct StereoParams {
    /// Smallest disparity searched (pixels, may be negative).
    pub min_disparity: i32,
    /// One past the largest disparity searched (`> min_disparity`).
    pub max_disparity: i32,
    /// Pixelwise matching cost.
    pub cost: MatchingCost,
    /// Census window width (odd, in [`CENSUS_SIDE`]; `width * height` in [`CENSUS_BITS`]).
    pub census_width: usize,
    /// Census window height (odd).
    pub census_height: usize,
    /// AD-Census census scale `lambda_census` (bits).
    pub lambda_census: f32,
    /// AD-Census colour scale `lambda_ad` (gray levels).
    pub lambda_ad: f32,
    /// Truncation of the SAD/BT/gradient costs (gray levels, > 0).
    pub truncation: f32,
    /// Cost filtering before the optimiser.
    pub cost_filter: CostFilter,
    /// Radius of the box/bilateral filters (pixels).
    pub filter_radius: usize,
    /// Bilateral colour scale (gray levels).
    pub bilateral_gamma_color: f32,
    /// Bilateral distance scale (pixels).
    pub bilateral_gamma_space: f32,
    /// Cross support: maximum arm length `L1` (pixels).
    pub cross_l1: usize,
    /// Cross support: length `L2` beyond which the stricter `tau2` applies.
    pub cross_l2: usize,
    /// Cross support: colour threshold `tau1` (gray levels).
    pub cross_tau1: u8,
    /// Cross support: colour threshold `tau2` for long arms.
    pub cross_tau2: u8,
    /// Number of cross aggregation passes (each horizontal + vertical).
    pub cross_iterations: usize,
    /// Optimiser.
    pub aggregation: Aggregation,
    /// SGM paths: 4 or 8.
    pub sgm_paths: usize,
    /// SGM small-jump penalty `P1` (cost units).
    pub p1: f32,
    /// SGM large-jump penalty `P2'` (cost units, `p1 <= p2 <= 4`).
    pub p2: f32,
    /// Gradient adaptation of P2: `P2 = max(P1, P2' tau / (tau + |dI|))`, `|dI|` the left gray
    /// step along the path in gray levels; 0 = constant P2.
    pub p2_gradient_tau: f32,
    /// BP smoothness slope `s` per label of disparity difference (cost units, `0..=1`).
    pub bp_smoothness: f32,
    /// BP smoothness truncation `t` (cost units, `bp_smoothness <= t <= 4`).
    pub bp_truncation: f32,
    /// BP iterations per level (1..=64).
    pub bp_iterations: usize,
    /// BP levels of the coarse-to-fine pyramid (1 = single scale, at most 8).
    pub bp_levels: usize,
    /// Uniqueness ratio in `[0, 1)` (0 = off): reject when a label 2+ away costs less than
    /// `best / (1 - ratio)`.
    pub uniqueness: f32,
    /// Left-right consistency check.
    pub lr_check: bool,
    /// Left-right tolerance (labels).
    pub lr_tolerance: i32,
    /// Speckle filter: components smaller than this (pixels) are invalid; 0 = off.
    pub speckle_size: usize,
    /// Speckle filter: neighbours differing by at most this many labels are connected.
    pub speckle_range: i32,
    /// Rounds of iterative region voting on the invalid pixels (0 = off).
    pub voting_iterations: usize,
    /// Region voting: minimum valid votes in the region.
    pub voting_min_votes: usize,
    /// Region voting: minimum share of the winning label.
    pub voting_min_ratio: f32,
    /// Depth-discontinuity adjustment of label jumps larger than this (0 = off).
    pub discontinuity_jump: i32,
    /// Fill every invalid pixel (occlusions from the background side, mismatches from the most
    /// similar colour); the validity mask still records which pixels were measured.
    pub fill_holes: bool,
    /// Fill mismatches (pixels not classed occluded) from the valid neighbour of closest colour
    /// instead of the background side.
    pub fill_mismatch_by_colour: bool,
    /// Parabola sub-pixel refinement.
    pub subpixel: bool,
    /// Final median filter size (0, 1 = off; 3 or 5).
    pub median: usize,
    /// Budget for the cost volume and its companions (bytes).
    pub max_cost_volume_bytes: usize,
}

impl Default for StereoParams {
    fn default() -> Self {
        Self {
            min_disparity: 0,
            max_disparity: 64,
            cost: MatchingCost::AdCensus,
            census_width: 9,
            census_height: 7,
            lambda_census: 30.0,
            lambda_ad: 10.0,
            truncation: 32.0,
            cost_filter: CostFilter::Cross,
            filter_radius: 2,
            bilateral_gamma_color: 10.0,
            bilateral_gamma_space: 10.0,
            cross_l1: 34,
            cross_l2: 17,
            cross_tau1: 20,
            cross_tau2: 6,
            cross_iterations: 2,
            aggregation: Aggregation::Sgm,
            sgm_paths: 8,
            p1: 0.03,
            p2: 1.0,
            p2_gradient_tau: 24.0,
            bp_smoothness: 0.02,
            bp_truncation: 1.0,
            bp_iterations: 5,
            bp_levels: 5,
            uniqueness: 0.1,
            lr_check: true,
            lr_tolerance: 1,
            speckle_size: 100,
            speckle_range: 1,
            voting_iterations: 0,
            voting_min_votes: 20,
            voting_min_ratio: 0.4,
            discontinuity_jump: 1,
            fill_holes: true,
            fill_mismatch_by_colour: false,
            subpixel: true,
            median: 3,
            max_cost_volume_bytes: 2 << 30,
        }
    }
}

/// Result of [`disparity`].
#[derive(Clone, Debug, PartialEq)]
pub struct DisparityMap {
    /// Left-view disparity in pixels (1 channel). With `fill_holes` every pixel is finite;
    /// otherwise invalid pixels are NaN.
    pub disparity: Image,
    /// Per pixel (row-major): true when the disparity was measured (passed the uniqueness,
    /// left-right and speckle checks), false when it was rejected (and then voted/filled or NaN).
    pub valid: Vec<bool>,
}

impl DisparityMap {
    /// The validity mask as a 1-channel image (1 valid, 0 not).
    pub fn valid_mask(&self) -> Image {
        let data = self.valid.iter().map(|&v| f32::from(u8::from(v))).collect();
        Image::from_vec(self.disparity.width(), self.disparity.height(), 1, data)
            .expect("mask has the disparity's size")
    }
}

/// Peak bytes [`disparity`] allocates for the cost volume and its companions for a `width x
/// height` pair with `ndisp` disparities: the `u16` cost volume, plus the `u16` SGM sums of the
/// two parallel sweeps (SGM) or the BP pyramid's data, messages, totals and beliefs (20 bytes
/// per element), plus a copy for the bilateral column pass (other buffers are `O(width * height)`).
pub fn estimate_cost_volume_bytes(
    width: usize,
    height: usize,
    ndisp: usize,
    aggregation: Aggregation,
    cost_filter: CostFilter,
) -> usize {
    let vol = width
        .saturating_mul(height)
        .saturating_mul(ndisp)
        .saturating_mul(2);
    let mut n = 2;
    match aggregation {
        Aggregation::Wta => {}
        // Sums of the two parallel sweeps.
        Aggregation::Sgm => n += 4,
        Aggregation::Bp => n += bp::BP_BYTES_PER_ELEMENT,
    }
    if cost_filter == CostFilter::Bilateral {
        n += 2;
    }
    vol.saturating_mul(n) / 2
}

/// Accepted `min_disparity` (pixels; the search starts there).
pub const MIN_DISPARITY: Range = Range::int(-4096, 4096);
/// Most disparities searched, `max_disparity - min_disparity` (the cost volume's depth).
pub const MAX_DISPARITIES: i32 = 1024;
/// Accepted `max_disparity` (one past the largest disparity searched): above some
/// [`MIN_DISPARITY`] by 1 to [`MAX_DISPARITIES`]; [`check_disparity_range`] checks the pair.
pub const MAX_DISPARITY: Range = Range::int(
    MIN_DISPARITY.min as i64 + 1,
    MIN_DISPARITY.max as i64 + MAX_DISPARITIES as i64,
);
/// Accepted census window sides `census_width`, `census_height` (odd as well).
pub const CENSUS_SIDE: Range = Range::int(1, 15);
/// Accepted census window area `census_width * census_height` (bits of the descriptor).
pub const CENSUS_BITS: Range = Range::int(3, 65);
/// Accepted AD-Census scales `lambda_census` (bits) and `lambda_ad` (gray levels).
pub const LAMBDA: Range = Range::closed(0.01, 1000.0);
/// Accepted `truncation` of the SAD/BT/gradient costs (gray levels).
pub const TRUNCATION: Range = Range::closed(0.5, 255.0);
/// Accepted `filter_radius` of the box and bilateral cost filters (pixels).
pub const FILTER_RADIUS: Range = Range::int(0, 64);
/// Accepted bilateral cost-filter scales `bilateral_gamma_color`, `bilateral_gamma_space`.
pub const BILATERAL_GAMMA: Range = Range::closed(0.01, 1000.0);
/// Accepted cross-support arm length `cross_l1` (pixels).
pub const CROSS_L1: Range = Range::int(1, 256);
/// Accepted `cross_l2` (pixels; at most `cross_l1` as well).
pub const CROSS_L2: Range = Range::int(0, 256);
/// Accepted `cross_iterations`.
pub const CROSS_ITERATIONS: Range = Range::int(0, 16);
/// Accepted SGM penalties `p1` and `p2` (cost units; `p2 >= p1` as well).
pub const PENALTY: Range = Range::closed(0.0, 4.0);
/// Accepted `p2_gradient_tau` (gray levels; 0 = constant P2).
pub const P2_GRADIENT_TAU: Range = Range::closed(0.0, 255.0);
/// Accepted BP smoothness slope `bp_smoothness` (cost units per label).
pub const BP_SMOOTHNESS: Range = Range::closed(0.0, 1.0);
/// Accepted BP truncation `bp_truncation` (cost units; at least `bp_smoothness` as well).
pub const BP_TRUNCATION: Range = Range::closed(0.0, 4.0);
/// Accepted BP iterations per level `bp_iterations`.
pub const BP_ITERATIONS: Range = Range::int(1, 64);
/// Accepted BP pyramid levels `bp_levels`.
pub const BP_LEVELS: Range = Range::int(1, 8);
/// Accepted `uniqueness` ratio.
pub const UNIQUENESS: Range = Range::closed(0.0, 0.99);
/// Accepted `lr_tolerance` (labels).
pub const LR_TOLERANCE: Range = Range::int(0, 64);
/// Accepted `speckle_range` (labels).
pub const SPECKLE_RANGE: Range = Range::int(0, 1024);
/// Accepted `voting_iterations`.
pub const VOTING_ITERATIONS: Range = Range::int(0, 32);
/// Accepted `voting_min_ratio`.
pub const VOTING_MIN_RATIO: Range = Range::closed(0.0, 1.0);
/// Accepted `discontinuity_jump` (labels; 0 = off).
pub const DISCONTINUITY_JUMP: Range = Range::int(0, 1024);

/// Checks a search range `[min_disparity, max_disparity)`: `min_disparity` in
/// [`MIN_DISPARITY`], `max_disparity` above it by 1 to [`MAX_DISPARITIES`]. Returns the number
/// of disparities.
pub fn check_disparity_range(min_disparity: i32, max_disparity: i32) -> Result<usize, KernelError> {
    MIN_DISPARITY.check("min_disparity", min_disparity)?;
    let top = min_disparity + MAX_DISPARITIES;
    if max_disparity <= min_disparity || max_disparity > top {
        return Err(KernelError::invalid(
            "max_disparity",
            format!(
                "must exceed min_disparity ({min_disparity}) by 1 to {MAX_DISPARITIES}, so lie in ({min_disparity}, {top}], got {max_disparity}"
            ),
        ));
    }
    Ok((max_disparity - min_disparity) as usize)
}

fn validate(left: &Image, right: &Image, p: &StereoParams) -> Result<usize, KernelError> {
    if left.dims() != right.dims() || left.channels() != right.channels() {
        return Err(KernelError::invalid(
            "right",
            format!(
                "must have the left image's size and channels ({}x{}x{}), got {}x{}x{}",
                left.width(),
                left.height(),
                left.channels(),
                right.width(),
                right.height(),
                right.channels()
            ),
        ));
    }
    if left.width() < 2 || left.height() < 2 {
        return Err(KernelError::invalid("left", "must be at least 2x2 pixels"));
    }
    let ndisp = check_disparity_range(p.min_disparity, p.max_disparity)?;
    // Every searched disparity must leave some column matched: fewer than the width.
    if ndisp >= left.width() {
        return Err(KernelError::invalid(
            "max_disparity",
            format!(
                "searches {ndisp} disparities on an image {} pixels wide: search fewer disparities than the width",
                left.width()
            ),
        ));
    }
    for (f, v) in [
        ("census_width", p.census_width),
        ("census_height", p.census_height),
    ] {
        CENSUS_SIDE.check(f, v)?;
        if v.is_multiple_of(2) {
            return Err(KernelError::invalid(f, format!("must be odd, got {v}")));
        }
    }
    let bits = p.census_width * p.census_height;
    if !CENSUS_BITS.contains(bits as f64) {
        return Err(KernelError::invalid(
            "census_height",
            format!("census_width * census_height must be in {CENSUS_BITS}, got {bits}"),
        ));
    }
    LAMBDA.check("lambda_census", p.lambda_census)?;
    LAMBDA.check("lambda_ad", p.lambda_ad)?;
    TRUNCATION.check("truncation", p.truncation)?;
    FILTER_RADIUS.check("filter_radius", p.filter_radius)?;
    BILATERAL_GAMMA.check("bilateral_gamma_color", p.bilateral_gamma_color)?;
    BILATERAL_GAMMA.check("bilateral_gamma_space", p.bilateral_gamma_space)?;
    CROSS_L1.check("cross_l1", p.cross_l1)?;
    CROSS_L2.check("cross_l2", p.cross_l2)?;
    at_most("cross_l2", p.cross_l2, "cross_l1", p.cross_l1)?;
    CROSS_ITERATIONS.check("cross_iterations", p.cross_iterations)?;
    if p.sgm_paths != 4 && p.sgm_paths != 8 {
        return Err(KernelError::invalid(
            "sgm_paths",
            format!("must be 4 or 8, got {}", p.sgm_paths),
        ));
    }
    PENALTY.check("p1", p.p1)?;
    PENALTY.check("p2", p.p2)?;
    at_least("p2", p.p2, "p1", p.p1)?;
    P2_GRADIENT_TAU.check("p2_gradient_tau", p.p2_gradient_tau)?;
    BP_SMOOTHNESS.check("bp_smoothness", p.bp_smoothness)?;
    BP_TRUNCATION.check("bp_truncation", p.bp_truncation)?;
    at_least(
        "bp_truncation",
        p.bp_truncation,
        "bp_smoothness",
        p.bp_smoothness,
    )?;
    BP_ITERATIONS.check("bp_iterations", p.bp_iterations)?;
    BP_LEVELS.check("bp_levels", p.bp_levels)?;
    UNIQUENESS.check("uniqueness", p.uniqueness)?;
    LR_TOLERANCE.check("lr_tolerance", p.lr_tolerance)?;
    SPECKLE_RANGE.check("speckle_range", p.speckle_range)?;
    VOTING_ITERATIONS.check("voting_iterations", p.voting_iterations)?;
    VOTING_MIN_RATIO.check("voting_min_ratio", p.voting_min_ratio)?;
    DISCONTINUITY_JUMP.check("discontinuity_jump", p.discontinuity_jump)?;
    if p.median > 1 && (p.median.is_multiple_of(2) || p.median > 7) {
        return Err(KernelError::invalid(
            "median",
            format!("must be 0, 1, 3, 5 or 7, got {}", p.median),
        ));
    }
    let need = estimate_cost_volume_bytes(
        left.width(),
        left.height(),
        ndisp,
        p.aggregation,
        p.cost_filter,
    );
    if need > p.max_cost_volume_bytes {
        return Err(KernelError::invalid(
            "max_disparity",
            format!(
                "{ndisp} disparities on {}x{} need {need} bytes of cost volume, over the budget of {} bytes",
                left.width(),
                left.height(),
                p.max_cost_volume_bytes
            ),
        ));
    }
    Ok(ndisp)
}

/// `field` (value `v`) must be at least `other` (value `w`): a cross-field rule a [`Range`]
/// cannot state.
fn at_least<T: PartialOrd + std::fmt::Display>(
    field: &'static str,
    v: T,
    other: &str,
    w: T,
) -> Result<(), KernelError> {
    if v >= w {
        return Ok(());
    }
    Err(KernelError::invalid(
        field,
        format!("must be at least {other} ({w}), got {v}"),
    ))
}

/// `field` (value `v`) must be at most `other` (value `w`).
fn at_most<T: PartialOrd + std::fmt::Display>(
    field: &'static str,
    v: T,
    other: &str,
    w: T,
) -> Result<(), KernelError> {
    if v <= w {
        return Ok(());
    }
    Err(KernelError::invalid(
        field,
        format!("must be at most {other} ({w}), got {v}"),
    ))
}

/// Dense left-view disparity of a rectified pair (see the module docs for the pipeline and the
/// conventions).
///
/// # Errors
/// [`KernelError::Invalid`] for mismatched images or out-of-range settings (`max_disparity` when
/// the cost volume would exceed `max_cost_volume_bytes`); [`KernelError::Cancelled`] when `stop`
/// is raised.
pub fn disparity(
    left: &Image,
    right: &Image,
    params: &StereoParams,
    stop: Stop<'_>,
) -> Result<DisparityMap, KernelError> {
    let nd = validate(left, right, params)?;
    let p = params;
    let (w, h, c) = (left.width(), left.height(), left.channels().min(3));
    let (lc, rc) = (cost::colour_u8(left), cost::colour_u8(right));
    let gl = cost::gray_u8(left);
    let gr = cost::gray_u8(right);
    let settings = CostSettings {
        cost: p.cost,
        census_width: p.census_width,
        census_height: p.census_height,
        lambda_census: p.lambda_census,
        lambda_ad: p.lambda_ad,
        truncation: p.truncation,
    };
    let mut vol = cost::cost_volume(
        &lc,
        &rc,
        &gl,
        &gr,
        w,
        h,
        c,
        p.min_disparity,
        nd,
        &settings,
        stop,
    )?;
    let cross = CrossSettings {
        l1: p.cross_l1,
        l2: p.cross_l2,
        tau1: p.cross_tau1,
        tau2: p.cross_tau2,
    };
    let need_arms = p.cost_filter == CostFilter::Cross || p.voting_iterations > 0;
    let arms = need_arms.then(|| aggregate::cross_arms(&lc, w, h, c, &cross));
    stop.check()?;
    match p.cost_filter {
        CostFilter::None => {}
        CostFilter::Box => {
            let a = aggregate::box_arms(w, h, p.filter_radius);
            aggregate::horizontal_mean(&mut vol, &a, stop)?;
            aggregate::vertical_mean(&mut vol, &a, stop)?;
        }
        CostFilter::Bilateral => aggregate::bilateral_aggregate(
            &mut vol,
            &gl,
            p.filter_radius,
            p.bilateral_gamma_color,
            p.bilateral_gamma_space,
            stop,
        )?,
        CostFilter::Cross => aggregate::cross_aggregate(
            &mut vol,
            arms.as_ref().expect("arms built"),
            p.cross_iterations,
            stop,
        )?,
    }
    let q = |v: f32| (v * f32::from(COST_ONE)).round() as u16;
    let (s, (mut lab, rlab, unique)) = match p.aggregation {
        Aggregation::Wta => {
            let s = std::mem::take(&mut vol.data);
            let m = refine::wta(&s, w, h, nd, p.min_disparity, p.uniqueness);
            (s, m)
        }
        Aggregation::Sgm => {
            let st = SgmSettings {
                p1: q(p.p1),
                p2: q(p.p2),
                tau: p.p2_gradient_tau,
                paths: p.sgm_paths,
            };
            let (mut a, b) = sgm::sgm_parts(&vol, &gl, &st, cpu::isa(), stop)?;
            drop(vol);
            stop.check()?;
            let m = refine::wta_sum(&mut a, &b, w, h, nd, p.min_disparity, p.uniqueness);
            (a, m)
        }
        Aggregation::Bp => {
            let qi = |v: f32| u32::from(q(v));
            let st = bp::BpSettings {
                slope: qi(p.bp_smoothness),
                truncation: qi(p.bp_truncation),
                iterations: p.bp_iterations,
                levels: p.bp_levels,
            };
            let s = bp::bp(&vol, &st, stop)?;
            drop(vol);
            stop.check()?;
            let m = refine::wta(&s, w, h, nd, p.min_disparity, p.uniqueness);
            (s, m)
        }
    };
    let mut state: Vec<u8> = unique
        .iter()
        .map(|&u| if u { VALID } else { MISMATCH })
        .collect();
    if p.lr_check {
        refine::lr_check(
            &lab,
            &rlab,
            w,
            nd,
            p.min_disparity,
            p.lr_tolerance,
            &mut state,
        );
    }
    refine::remove_speckles(&lab, w, h, p.speckle_size, p.speckle_range, &mut state);
    let valid: Vec<bool> = state.iter().map(|&s| s == VALID).collect();
    let wta_lab = lab.clone();
    stop.check()?;
    if let Some(a) = &arms
        && p.voting_iterations > 0
    {
        {
            refine::region_voting(
                &mut lab,
                &mut state,
                a,
                w,
                nd,
                p.voting_iterations,
                p.voting_min_votes,
                p.voting_min_ratio,
            );
        }
    }
    if p.fill_holes {
        refine::fill_holes(&mut lab, &state, &lc, c, w, h, p.fill_mismatch_by_colour);
        state.iter_mut().for_each(|s| *s = VALID);
    }
    if p.discontinuity_jump > 0 {
        refine::adjust_discontinuities(&mut lab, &s, w, nd, p.discontinuity_jump);
    }
    // Sub-pixel offsets of the measured labels that kept their winner.
    let mut frac = vec![0f32; w * h];
    if p.subpixel {
        use rayon::prelude::*;
        frac.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            for (x, f) in row.iter_mut().enumerate() {
                let i = y * w + x;
                if valid[i] && lab[i] == wta_lab[i] {
                    *f = refine::parabola(&s[i * nd..(i + 1) * nd], lab[i] as usize);
                }
            }
        });
    }
    let mut d: Vec<f32> = (0..w * h)
        .map(|i| {
            if state[i] == VALID {
                (p.min_disparity + lab[i]) as f32 + frac[i]
            } else {
                f32::NAN
            }
        })
        .collect();
    if p.median > 1 {
        d = refine::median_filter(&d, w, h, p.median);
    }
    Ok(DisparityMap {
        disparity: Image::from_vec(w, h, 1, d)?,
        valid,
    })
}

/// Estimated peak memory (bytes) of [`disparity`] on a `width x height` pair of `channels`
/// channels, beyond the two input images: the cost volume and its companions
/// ([`estimate_cost_volume_bytes`]) plus per-pixel planes (8-bit colour and gray copies, census
/// descriptors, cross arms, disparity maps of both views, validity) of about
/// `PER_PIXEL + 2 channels` bytes per pixel.
pub fn peak_bytes(width: usize, height: usize, channels: usize, params: &StereoParams) -> u64 {
    /// Bytes per pixel of the planes beside the cost volume.
    const PER_PIXEL: u64 = 64;
    let ndisp = (i64::from(params.max_disparity) - i64::from(params.min_disparity))
        .clamp(1, i64::from(MAX_DISPARITIES)) as usize;
    let vol =
        estimate_cost_volume_bytes(width, height, ndisp, params.aggregation, params.cost_filter);
    let px = (width as u64).saturating_mul(height as u64);
    (vol as u64).saturating_add(px.saturating_mul(PER_PIXEL + 2 * channels.min(3) as u64))
}

#[cfg(test)]
mod tests;
