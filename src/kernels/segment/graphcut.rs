//! Binary graph-cut segmentation (Boykov and Jolly, ICCV 2001; the contrast term of GrabCut).
//!
//! A labelling `L` (1 foreground, 0 background) of the pixels has the energy
//!
//! `E(L) = sum_p U_p(L_p) + sum_{p~q} w_pq [L_p != L_q]`
//!
//! - Unary: `U_p(l) = -ln P(I_p | model_l)`, nats. The models are fitted to the seed pixels:
//!   `histogram` (default): `bins` per channel over [0, 1] (gray or RGB), counts smoothed by a
//!   Gaussian of one bin and mixed with 1% of the uniform density; `gaussian`: one Gaussian per
//!   model with a diagonal covariance (variances floored at 1e-4). Point seeds sample their
//!   model from a disk of `seed_radius` pixels around the point (the hard constraint is the
//!   point itself). A seed is a hard constraint: `U = 0` for its label, `K` for the other,
//!   with `K` one more than the sum of the pairwise weights at the pixel, so no minimum
//!   violates it. A `box` makes every pixel outside it a background seed and, without
//!   foreground seeds, fits the foreground model to the pixels inside.
//! - Pairwise, between 4- or 8-neighbours: `w_pq = lambda exp(-|I_p - I_q|^2 / (2 sigma^2))
//!   / |p - q|`, with `sigma^2` the mean of `|I_p - I_q|^2` over 4-neighbour pairs unless given
//!   (GrabCut's beta). `I` here is the image blurred by a Gaussian of `smoothing` pixels
//!   (replicated border; 0 keeps the image), so pixel noise does not open cheap cuts.
//!
//! Every term is rounded to an integer number of `1 / SCALE` nats before the cut, so the minimum
//! is exact: the max-flow of the graph (`s -> p` of `U_p(0)`, `p -> t` of `U_p(1)`, `p <-> q` of
//! `w_pq`) plus `sum_p min(U_p(0), U_p(1))` taken out first is the minimum of the rounded
//! energy, and [`GraphCut::energy`] is that minimum in nats, the energy of the returned mask
//! (recomputed by [`CutProblem::energy`]). With `iterations > 1` the models are refitted to the
//! mask (foreground = mask, background = the rest, seeds kept) and cut again (GrabCut's loop).

use crate::kernels::Padding;
use crate::kernels::filter::gaussian::gaussian_blur_xy;
use crate::kernels::range::Range;
use crate::kernels::segment::components::Connectivity;
use crate::kernels::segment::maxflow::{GraphBuilder, MAX_CAPACITY};
use crate::kernels::{Image, KernelError, Stop};

/// Integer units per nat of the rounded energy.
pub const SCALE: f64 = 1000.0;
/// Accepted `lambda` (nats per unit contrast weight).
pub const LAMBDA: Range = Range::closed(0.0, 1e4);
/// Accepted `sigma` (image units).
pub const SIGMA: Range = Range::positive(1e3);
/// Accepted histogram `bins` per channel.
pub const BINS: Range = Range::int(2, 64);
/// Accepted `seed_radius` (pixels).
pub const SEED_RADIUS: Range = Range::int(0, 50);
/// Accepted `iterations`.
pub const ITERATIONS: Range = Range::int(1, 20);
/// Accepted contrast `smoothing` (pixels).
pub const SMOOTHING: Range = Range::closed(0.0, 20.0);

/// Colour models of the unary term.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColorModel {
    /// Smoothed histograms.
    Histogram,
    /// One diagonal Gaussian per label.
    Gaussian,
}

/// Settings of [`graph_cut`].
#[derive(Debug, Clone, PartialEq)]
pub struct GraphCutParams {
    /// Weight of the pairwise term (in [`LAMBDA`]).
    pub lambda: f32,
    /// Contrast scale; `None` estimates it (in [`SIGMA`]).
    pub sigma: Option<f32>,
    /// Neighbourhood of the pairwise term.
    pub connectivity: Connectivity,
    /// Unary model.
    pub model: ColorModel,
    /// Histogram bins per channel (in [`BINS`]).
    pub bins: usize,
    /// Radius of the disk each point seed samples its model from (in [`SEED_RADIUS`]).
    pub seed_radius: usize,
    /// Cut / refit rounds (in [`ITERATIONS`]).
    pub iterations: usize,
    /// Standard deviation (pixels) of the Gaussian blur of the image the contrast term reads
    /// (0: the image itself; in [`SMOOTHING`]).
    pub smoothing: f32,
}

impl Default for GraphCutParams {
    fn default() -> Self {
        Self {
            lambda: 3.0,
            sigma: None,
            connectivity: Connectivity::Eight,
            model: ColorModel::Histogram,
            bins: 16,
            seed_radius: 6,
            iterations: 1,
            smoothing: 1.5,
        }
    }
}

/// The seeds: pixel masks (`width * height`, row-major) and an optional box.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Seeds {
    /// Foreground seed pixels.
    pub foreground: Vec<bool>,
    /// Background seed pixels.
    pub background: Vec<bool>,
    /// Foreground seed points `(x, y)` (also set in `foreground`), whose disks sample the model.
    pub foreground_points: Vec<(usize, usize)>,
    /// Background seed points.
    pub background_points: Vec<(usize, usize)>,
    /// `[x0, y0, x1, y1]`, inclusive: everything outside is background.
    pub bbox: Option<[usize; 4]>,
}

impl Seeds {
    /// Seeds of a `width x height` image from points (errors name `foreground` / `background`
    /// and the index of a point outside the image).
    pub fn from_points(
        width: usize,
        height: usize,
        foreground: &[[f64; 2]],
        background: &[[f64; 2]],
    ) -> Result<Self, KernelError> {
        let mut s = Seeds {
            foreground: vec![false; width * height],
            background: vec![false; width * height],
            ..Default::default()
        };
        for (name, pts) in [("foreground", foreground), ("background", background)] {
            for (k, p) in pts.iter().enumerate() {
                let (x, y) = (p[0].round(), p[1].round());
                if !(x >= 0.0 && y >= 0.0 && x < width as f64 && y < height as f64) {
                    return Err(KernelError::invalid(
                        format!("{name}[{k}]"),
                        format!(
                            "seed [{}, {}] lies outside the {width} x {height} image",
                            p[0], p[1]
                        ),
                    ));
                }
                let (x, y) = (x as usize, y as usize);
                if name == "foreground" {
                    s.foreground[y * width + x] = true;
                    s.foreground_points.push((x, y));
                } else {
                    s.background[y * width + x] = true;
                    s.background_points.push((x, y));
                }
            }
        }
        Ok(s)
    }
}

/// The result of [`graph_cut`].
#[derive(Debug, Clone, PartialEq)]
pub struct GraphCut {
    /// `true` on the foreground, row-major.
    pub mask: Vec<bool>,
    /// The minimum energy (nats, of the rounded terms), the energy of `mask`.
    pub energy: f64,
    /// The max-flow of the last cut (integer units of `1 / SCALE` nats).
    pub flow: i64,
    /// Rounds run.
    pub iterations: usize,
    /// The problem of the last cut (its terms recompute the energy of any mask).
    pub problem: CutProblem,
}

/// The rounded terms of one cut.
#[derive(Debug, Clone, PartialEq)]
pub struct CutProblem {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `U_p(1)` (cost of foreground), integer units.
    pub cost_fg: Vec<i32>,
    /// `U_p(0)`.
    pub cost_bg: Vec<i32>,
    /// `(p, q, w_pq)`.
    pub edges: Vec<(u32, u32, i32)>,
}

impl CutProblem {
    /// The energy of `mask` in integer units.
    pub fn energy_units(&self, mask: &[bool]) -> i64 {
        let unary: i64 = mask
            .iter()
            .enumerate()
            .map(|(i, &m)| i64::from(if m { self.cost_fg[i] } else { self.cost_bg[i] }))
            .sum();
        let pair: i64 = self
            .edges
            .iter()
            .filter(|(p, q, _)| mask[*p as usize] != mask[*q as usize])
            .map(|e| i64::from(e.2))
            .sum();
        unary + pair
    }

    /// The energy of `mask` in nats.
    pub fn energy(&self, mask: &[bool]) -> f64 {
        self.energy_units(mask) as f64 / SCALE
    }

    /// The graph of the problem; returns it with the constant taken out of the unaries.
    pub fn graph(&self) -> Result<(GraphBuilder, i64), KernelError> {
        let n = self.width * self.height;
        let mut b = GraphBuilder::new(n, self.edges.len());
        let mut constant = 0i64;
        for i in 0..n {
            let (f, g) = (self.cost_fg[i], self.cost_bg[i]);
            let m = f.min(g);
            constant += i64::from(m);
            // Source side = foreground: s -> p is cut when p is background.
            b.add_tweights(i, g - m, f - m)?;
        }
        for &(p, q, w) in &self.edges {
            b.add_edge(p as usize, q as usize, w, w)?;
        }
        Ok((b, constant))
    }
}

/// Neighbour offsets of the pairwise term (each pair once) and their lengths.
fn pair_offsets(c: Connectivity) -> &'static [(i64, i64, f64)] {
    const S: f64 = std::f64::consts::SQRT_2;
    match c {
        Connectivity::Four => &[(1, 0, 1.0), (0, 1, 1.0)],
        Connectivity::Eight => &[(1, 0, 1.0), (0, 1, 1.0), (1, 1, S), (-1, 1, S)],
    }
}

fn sq_diff(img: &Image, p: usize, q: usize) -> f64 {
    let c = img.channels();
    let (a, b) = (
        &img.data()[p * c..(p + 1) * c],
        &img.data()[q * c..(q + 1) * c],
    );
    a.iter().zip(b).map(|(x, y)| f64::from(x - y).powi(2)).sum()
}

/// A fitted colour model: `-ln P(v)` of a pixel.
enum Model {
    Histogram {
        bins: usize,
        channels: usize,
        neg_log: Vec<f64>,
    },
    Gaussian {
        mean: Vec<f64>,
        var: Vec<f64>,
    },
}

fn bin_of(v: f32, bins: usize) -> usize {
    ((v.clamp(0.0, 1.0) * bins as f32) as usize).min(bins - 1)
}

impl Model {
    fn fit(img: &Image, weight: &[bool], params: &GraphCutParams) -> Model {
        let c = img.channels();
        let pixels = weight
            .iter()
            .enumerate()
            .filter(|(_, w)| **w)
            .map(|(i, _)| &img.data()[i * c..(i + 1) * c]);
        match params.model {
            ColorModel::Histogram => {
                let bins = params.bins;
                let size = bins.pow(c as u32);
                let mut h = vec![0.0f64; size];
                let mut n = 0.0;
                for px in pixels {
                    let mut idx = 0;
                    for &v in px {
                        idx = idx * bins + bin_of(v, bins);
                    }
                    h[idx] += 1.0;
                    n += 1.0;
                }
                // Separable Gaussian smoothing, one bin, along each channel's axis.
                let k = [0.2741, 0.4518, 0.2741];
                let mut stride = 1;
                for _ in 0..c {
                    let mut out = vec![0.0; size];
                    for (i, o) in out.iter_mut().enumerate() {
                        let b = (i / stride) % bins;
                        let mut s = k[1] * h[i];
                        if b > 0 {
                            s += k[0] * h[i - stride];
                        }
                        if b + 1 < bins {
                            s += k[2] * h[i + stride];
                        }
                        *o = s;
                    }
                    h = out;
                    stride *= bins;
                }
                let total: f64 = h.iter().sum::<f64>().max(1e-300);
                // Density per unit volume of [0, 1]^c: 99% histogram, 1% uniform.
                let vol = size as f64;
                let neg_log = h
                    .iter()
                    .map(|&v| {
                        let p = if n > 0.0 {
                            0.99 * v / total + 0.01 / vol
                        } else {
                            1.0 / vol
                        };
                        -(p * vol).ln()
                    })
                    .collect();
                Model::Histogram {
                    bins,
                    channels: c,
                    neg_log,
                }
            }
            ColorModel::Gaussian => {
                let mut sum = vec![0.0f64; c];
                let mut sq = vec![0.0f64; c];
                let mut n = 0.0;
                for px in pixels {
                    for k in 0..c {
                        sum[k] += f64::from(px[k]);
                        sq[k] += f64::from(px[k]).powi(2);
                    }
                    n += 1.0;
                }
                let n = f64::max(n, 1.0);
                let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
                let var = sq
                    .iter()
                    .zip(&mean)
                    .map(|(q, m)| (q / n - m * m).max(1e-4))
                    .collect();
                Model::Gaussian { mean, var }
            }
        }
    }

    fn cost(&self, px: &[f32]) -> f64 {
        match self {
            Model::Histogram {
                bins,
                channels,
                neg_log,
            } => {
                let mut idx = 0;
                for &v in &px[..*channels] {
                    idx = idx * bins + bin_of(v, *bins);
                }
                neg_log[idx]
            }
            Model::Gaussian { mean, var } => px
                .iter()
                .zip(mean.iter().zip(var))
                .map(|(&v, (m, s2))| {
                    0.5 * (f64::from(v) - m).powi(2) / s2
                        + 0.5 * (2.0 * std::f64::consts::PI * s2).ln()
                })
                .sum(),
        }
    }
}

fn check(img: &Image, seeds: &Seeds, params: &GraphCutParams) -> Result<(), KernelError> {
    let (w, h) = img.dims();
    if w == 0 || h == 0 {
        return Err(KernelError::invalid("image", "is empty"));
    }
    if img.data().iter().any(|v| !v.is_finite()) {
        return Err(KernelError::invalid(
            "image",
            "must be finite (no NaN or infinity)",
        ));
    }
    if img.channels() != 1 && img.channels() != 3 {
        return Err(KernelError::invalid(
            "image",
            format!("needs 1 (gray) or 3 (RGB) channels, got {}", img.channels()),
        ));
    }
    LAMBDA.check("lambda", params.lambda)?;
    if let Some(s) = params.sigma {
        SIGMA.check("sigma", s)?;
    }
    BINS.check("bins", params.bins)?;
    SEED_RADIUS.check("seed_radius", params.seed_radius)?;
    ITERATIONS.check("iterations", params.iterations)?;
    SMOOTHING.check("smoothing", params.smoothing)?;
    for (name, m) in [
        ("foreground", &seeds.foreground),
        ("background", &seeds.background),
    ] {
        if m.len() != w * h {
            return Err(KernelError::invalid(
                name,
                format!("seed mask holds {} pixels, the image {}", m.len(), w * h),
            ));
        }
    }
    if let Some([x0, y0, x1, y1]) = seeds.bbox
        && !(x0 <= x1 && y0 <= y1 && x1 < w && y1 < h)
    {
        return Err(KernelError::invalid(
            "box",
            format!("[{x0}, {y0}, {x1}, {y1}] must satisfy x0 <= x1 < {w}, y0 <= y1 < {h}"),
        ));
    }
    if let Some(i) = (0..w * h).find(|&i| seeds.foreground[i] && seeds.background[i]) {
        return Err(KernelError::invalid(
            "background",
            format!(
                "pixel [{}, {}] is both a foreground and a background seed",
                i % w,
                i / w
            ),
        ));
    }
    Ok(())
}

/// Binary graph cut of a gray or RGB image (values in [0, 1]) from seeds; see the module
/// documentation for the energy.
pub fn graph_cut(
    img: &Image,
    seeds: &Seeds,
    params: &GraphCutParams,
    stop: Stop<'_>,
) -> Result<GraphCut, KernelError> {
    check(img, seeds, params)?;
    let (w, h) = img.dims();
    let n = w * h;
    // Hard constraints.
    let mut hard_bg = seeds.background.clone();
    if let Some([x0, y0, x1, y1]) = seeds.bbox {
        for (i, b) in hard_bg.iter_mut().enumerate() {
            let (x, y) = (i % w, i / w);
            if x < x0 || x > x1 || y < y0 || y > y1 {
                *b = true;
            }
        }
    }
    let hard_fg = &seeds.foreground;
    if !hard_fg.iter().any(|&b| b) && seeds.bbox.is_none() {
        return Err(KernelError::invalid(
            "foreground",
            "needs at least one foreground seed (or a box)",
        ));
    }
    if !hard_bg.iter().any(|&b| b) {
        return Err(KernelError::invalid(
            "background",
            "needs at least one background seed (or a box smaller than the image)",
        ));
    }
    if let Some(i) = (0..n).find(|&i| hard_fg[i] && hard_bg[i]) {
        return Err(KernelError::invalid(
            "foreground",
            format!("seed [{}, {}] lies outside the box", i % w, i / w),
        ));
    }
    // Model samples: seed pixels plus the disks of point seeds; inside the box without
    // foreground seeds.
    let disk = |mask: &mut Vec<bool>, pts: &[(usize, usize)]| {
        let r = params.seed_radius as i64;
        for &(px, py) in pts {
            for dy in -r..=r {
                for dx in -r..=r {
                    let (x, y) = (px as i64 + dx, py as i64 + dy);
                    if dx * dx + dy * dy <= r * r
                        && x >= 0
                        && y >= 0
                        && x < w as i64
                        && y < h as i64
                    {
                        mask[y as usize * w + x as usize] = true;
                    }
                }
            }
        }
    };
    let mut sample_fg = hard_fg.clone();
    disk(&mut sample_fg, &seeds.foreground_points);
    if !hard_fg.iter().any(|&b| b) {
        sample_fg = hard_bg.iter().map(|b| !b).collect();
    }
    let mut sample_bg = hard_bg.clone();
    disk(&mut sample_bg, &seeds.background_points);
    // Pairwise weights (fixed across rounds), from the smoothed image.
    let smoothed;
    let contrast = if params.smoothing > 0.0 {
        smoothed = gaussian_blur_xy(
            img,
            params.smoothing,
            params.smoothing,
            Padding::Replicate,
            stop,
        )?;
        &smoothed
    } else {
        img
    };
    let offs = pair_offsets(params.connectivity);
    let sigma2 = match params.sigma {
        Some(s) => f64::from(s).powi(2),
        None => {
            let (mut s, mut k) = (0.0, 0usize);
            for y in 0..h {
                for x in 0..w {
                    let p = y * w + x;
                    if x + 1 < w {
                        s += sq_diff(contrast, p, p + 1);
                        k += 1;
                    }
                    if y + 1 < h {
                        s += sq_diff(contrast, p, p + w);
                        k += 1;
                    }
                }
            }
            if k == 0 || s <= 0.0 {
                1.0
            } else {
                s / k as f64
            }
        }
    };
    stop.check()?;
    let lambda = f64::from(params.lambda);
    let mut edges = Vec::with_capacity(n * offs.len());
    let mut incident = vec![0i64; n];
    for y in 0..h as i64 {
        for x in 0..w as i64 {
            let p = (y * w as i64 + x) as usize;
            for &(dx, dy, len) in offs {
                let (qx, qy) = (x + dx, y + dy);
                if qx < 0 || qy < 0 || qx >= w as i64 || qy >= h as i64 {
                    continue;
                }
                let q = (qy * w as i64 + qx) as usize;
                let wpq = lambda * (-sq_diff(contrast, p, q) / (2.0 * sigma2)).exp() / len;
                let wi = (wpq * SCALE).round() as i32;
                if wi > 0 {
                    edges.push((p as u32, q as u32, wi));
                    incident[p] += i64::from(wi);
                    incident[q] += i64::from(wi);
                }
            }
        }
    }
    let big = incident.iter().copied().max().unwrap_or(0) + 1;
    if big > i64::from(MAX_CAPACITY) / 2 {
        return Err(KernelError::invalid(
            "lambda",
            "makes the pairwise weights too large",
        ));
    }
    let big = big as i32;
    let mut mask = vec![false; n];
    let mut last: Option<(CutProblem, i64, i64)> = None;
    let mut rounds = 0;
    for round in 0..params.iterations {
        stop.check()?;
        let (fg_model, bg_model) = if round == 0 {
            (
                Model::fit(img, &sample_fg, params),
                Model::fit(img, &sample_bg, params),
            )
        } else {
            let f: Vec<bool> = mask.clone();
            let b: Vec<bool> = mask.iter().map(|m| !m).collect();
            (Model::fit(img, &f, params), Model::fit(img, &b, params))
        };
        let c = img.channels();
        let mut cost_fg = vec![0i32; n];
        let mut cost_bg = vec![0i32; n];
        for i in 0..n {
            if hard_fg[i] {
                cost_bg[i] = big;
            } else if hard_bg[i] {
                cost_fg[i] = big;
            } else {
                let px = &img.data()[i * c..(i + 1) * c];
                let (f, b) = (fg_model.cost(px), bg_model.cost(px));
                // Only the difference matters; keep both non-negative and bounded.
                let m = f.min(b);
                cost_fg[i] = (((f - m) * SCALE).round()).min(f64::from(big)) as i32;
                cost_bg[i] = (((b - m) * SCALE).round()).min(f64::from(big)) as i32;
            }
        }
        let problem = CutProblem {
            width: w,
            height: h,
            cost_fg,
            cost_bg,
            edges: edges.clone(),
        };
        let (builder, constant) = problem.graph()?;
        let mut graph = builder.build();
        let flow = graph.maxflow(stop)?;
        let new_mask: Vec<bool> = (0..n).map(|i| graph.in_source_set(i)).collect();
        rounds += 1;
        let same = new_mask == mask;
        mask = new_mask;
        last = Some((problem, flow, constant));
        if same && round > 0 {
            break;
        }
    }
    let (problem, flow, constant) = last.expect("at least one round");
    Ok(GraphCut {
        energy: (flow + constant) as f64 / SCALE,
        mask,
        flow,
        iterations: rounds,
        problem,
    })
}

/// Estimated peak memory (bytes) of [`graph_cut`] on a `width x height` image of `channels`
/// channels with `neighbours` neighbours a pixel (4 or 8): per pixel its share of the edges
/// while the graph is built (12 bytes each, `neighbours / 2` of them) and of the arcs once it is
/// built (two 16-byte arcs per edge), the node (32 bytes) and terminal capacities (8), and the
/// colour models' per-pixel likelihoods (f64, 2 of them) and the f32 image.
pub fn peak_bytes(width: usize, height: usize, channels: usize, neighbours: usize) -> u64 {
    let px = (width as u64).saturating_mul(height as u64);
    let edges = (neighbours.clamp(4, 8) / 2) as u64;
    let per_px = edges * (12 + 2 * 16) + 32 + 8 + 4 + 2 * 8 + 4 * channels.max(1) as u64;
    px.saturating_mul(per_px)
}
