//! Sparse pyramidal Lucas-Kanade tracking (Bouguet's formulation, as `cv2.calcOpticalFlowPyrLK`)
//! and Shi-Tomasi "good features to track" (as `cv2.goodFeaturesToTrack`).
//!
//! Intensities are taken in 8-bit units (image value x 255) so that thresholds read like
//! the literature's. Coordinates are pixels, `(0, 0)` the centre of the top-left pixel.

use rayon::prelude::*;

use super::pyramid::{gradient, pyramid_owned};
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};

/// Accepted integration `window` side of [`sparse_lk`] (odd as well).
pub const WINDOW: Range = Range::int(3, 101);
/// Accepted pyramid `levels` of [`sparse_lk`].
pub const LEVELS: Range = Range::int(1, 10);
/// Accepted Gauss-Newton `iterations` per level of [`sparse_lk`].
pub const ITERATIONS: Range = Range::int(1, 200);
/// Accepted stopping step `epsilon` of [`sparse_lk`] (pixels).
pub const EPSILON: Range = Range::closed(0.0, 10.0);
/// Accepted `ridge` of [`sparse_lk`] (8-bit units squared).
pub const RIDGE: Range = Range::closed(0.0, 1e6);
/// Accepted `min_eigen` of [`sparse_lk`] (8-bit units squared).
pub const MIN_EIGEN: Range = Range::closed(0.0, 1e6);
/// Most `points` one [`sparse_lk`] call tracks.
pub const MAX_POINTS: usize = 100_000;
/// Accepted `max_corners` of [`good_features`].
pub const MAX_CORNERS: Range = Range::int(1, 100_000);
/// Accepted `quality_level` of [`good_features`] (a fraction of the best score).
pub const QUALITY_LEVEL: Range = Range::above(0.0, 1.0);
/// Accepted `min_distance` of [`good_features`] (pixels).
pub const MIN_DISTANCE: Range = Range::closed(0.0, 1000.0);
/// Accepted `block_size` of [`good_features`] (odd as well).
pub const BLOCK_SIZE: Range = Range::int(3, 31);

/// Settings of [`sparse_lk`].
#[derive(Clone, Debug, PartialEq)]
pub struct SparseLkParams {
    /// Side of the square integration window, odd, in [`WINDOW`].
    pub window: usize,
    /// Pyramid levels (1 = no pyramid), in [`LEVELS`]; each level halves the size.
    pub levels: usize,
    /// Gauss-Newton iterations per level, in [`ITERATIONS`].
    pub iterations: usize,
    /// Stop iterating when the update is shorter than this (pixels).
    pub epsilon: f32,
    /// Added to the diagonal of the per-pixel-mean normal matrix (8-bit units squared).
    pub ridge: f32,
    /// Reject a point (status false) when the smallest eigenvalue of the per-pixel-mean normal
    /// matrix (8-bit units squared) is below this.
    pub min_eigen: f32,
}

impl Default for SparseLkParams {
    fn default() -> Self {
        Self {
            window: 21,
            levels: 3,
            iterations: 30,
            epsilon: 0.01,
            ridge: 0.0,
            min_eigen: 0.5,
        }
    }
}

impl SparseLkParams {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), KernelError> {
        WINDOW.check("window", self.window)?;
        if self.window.is_multiple_of(2) {
            return Err(KernelError::invalid(
                "window",
                format!("must be odd, got {}", self.window),
            ));
        }
        LEVELS.check("levels", self.levels)?;
        ITERATIONS.check("iterations", self.iterations)?;
        EPSILON.check("epsilon", self.epsilon)?;
        RIDGE.check("ridge", self.ridge)?;
        MIN_EIGEN.check("min_eigen", self.min_eigen)?;
        Ok(())
    }
}

/// Result of tracking one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Track {
    /// Position in frame 2 (pixels); equals the input point when `found` is false.
    pub position: [f32; 2],
    /// Whether the point was tracked (well-conditioned window, stayed inside the image).
    pub found: bool,
    /// Mean absolute residual `|I1 - I2|` over the window at the end (8-bit units).
    pub error: f32,
}

fn gray255(img: &Image, field: &'static str) -> Result<Image, KernelError> {
    let mut g = match img.channels() {
        // One pass from the input (no copy first).
        1 => {
            let data = img.data().iter().map(|v| v * 255.0).collect();
            return Ok(Image::from_vec(img.width(), img.height(), 1, data).expect("sizes match"));
        }
        3 | 4 => img.to_gray_mean(),
        c => {
            return Err(KernelError::invalid(
                field,
                format!("must have 1, 3 or 4 channels, got {c}"),
            ));
        }
    };
    g.data_mut().iter_mut().for_each(|v| *v *= 255.0);
    Ok(g)
}

/// Gray frame in 8-bit units, with checks on size and channels shared by the flow kernels.
pub(crate) fn prepare_pair(f1: &Image, f2: &Image) -> Result<(Image, Image), KernelError> {
    if f1.dims() != f2.dims() {
        return Err(KernelError::invalid(
            "frame2",
            format!(
                "is {}x{} but frame1 is {}x{}",
                f2.width(),
                f2.height(),
                f1.width(),
                f1.height()
            ),
        ));
    }
    if f1.width() < 4 || f1.height() < 4 {
        return Err(KernelError::invalid("frame1", "must be at least 4x4"));
    }
    let (g1, g2) = rayon::join(|| gray255(f1, "frame1"), || gray255(f2, "frame2"));
    Ok((g1?, g2?))
}

/// Tracks `points` of `f1` into `f2` with pyramidal Lucas-Kanade.
///
/// At each level (coarsest first), for window `W` around the point `p`: `G = sum_W grad I1 grad I1^T`
/// (gradients of frame 1, 5-point stencil), then Gauss-Newton steps
/// `d += (G / |W| + ridge I)^-1 sum_W grad I1 (I1(q) - I2(q + g + d)) / |W|` (bilinear sampling)
/// until `|step| < epsilon`; the displacement is doubled to the next finer level.
/// A point is lost when the smallest eigenvalue of `G / |W|` is below `min_eigen` at any level
/// or it ends outside frame 2.
pub fn sparse_lk(
    f1: &Image,
    f2: &Image,
    points: &[[f32; 2]],
    params: &SparseLkParams,
    stop: Stop<'_>,
) -> Result<Vec<Track>, KernelError> {
    params.validate()?;
    if points.len() > MAX_POINTS {
        return Err(KernelError::invalid(
            "points",
            format!(
                "must hold at most {MAX_POINTS} points, got {}",
                points.len()
            ),
        ));
    }
    let (g1, g2) = prepare_pair(f1, f2)?;
    for (k, p) in points.iter().enumerate() {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return Err(KernelError::invalid(
                "points",
                format!("point {k} is not finite: {p:?}"),
            ));
        }
    }
    // The frames' pyramids side by side (each level's passes split rows over the cores too);
    // level 0 is the gray frame itself, not a copy.
    let (p1, p2) = rayon::join(
        || pyramid_owned(g1, 0.5, params.levels, 8),
        || pyramid_owned(g2, 0.5, params.levels, 8),
    );
    let levels = p1.len().min(p2.len());
    let grads: Vec<(Image, Image)> = p1[..levels].iter().map(gradient).collect();
    stop.check()?;
    let isa = crate::kernels::cpu::isa();
    let levels: Vec<Level<'_>> = (0..levels)
        .map(|l| Level {
            w: p1[l].width(),
            h: p1[l].height(),
            i1: p1[l].data(),
            i2: p2[l].data(),
            gx: grads[l].0.data(),
            gy: grads[l].1.data(),
        })
        .collect();
    let (fw, fh) = (f1.width() as f32, f1.height() as f32);
    let tracks = points
        .par_iter()
        .map_init(
            || Scratch::new(params.window),
            |scratch, pt| {
                let t = isa.run(
                    #[inline(always)]
                    || track(&levels, *pt, params, scratch),
                );
                match t {
                    Some((pos, err))
                        if pos[0] >= 0.0
                            && pos[1] >= 0.0
                            && pos[0] <= fw - 1.0
                            && pos[1] <= fh - 1.0 =>
                    {
                        Track {
                            position: pos,
                            found: true,
                            error: err,
                        }
                    }
                    _ => Track {
                        position: *pt,
                        found: false,
                        error: 0.0,
                    },
                }
            },
        )
        .collect();
    Ok(tracks)
}

/// One pyramid level of both frames and frame 1's gradients.
struct Level<'a> {
    w: usize,
    h: usize,
    i1: &'a [f32],
    i2: &'a [f32],
    gx: &'a [f32],
    gy: &'a [f32],
}

/// Per-thread window buffers: `side` rows of `stride` samples (`stride` = `side` rounded up to
/// [`LANES`]); the gradient planes are zero in the padding columns, so padded lanes add
/// nothing to the window sums.
struct Scratch {
    side: usize,
    stride: usize,
    i1: Vec<f32>,
    ix: Vec<f32>,
    iy: Vec<f32>,
    i2: Vec<f32>,
    /// Clamped sampling tables of the border path: per column `(x0, x1, fx)`, per row
    /// `(y0, y1, fy)`.
    cols: Vec<(usize, usize, f32)>,
    rows: Vec<(usize, usize, f32)>,
}

impl Scratch {
    fn new(side: usize) -> Self {
        let stride = side.div_ceil(LANES) * LANES;
        let n = side * stride;
        Self {
            side,
            stride,
            i1: vec![0.0; n],
            ix: vec![0.0; n],
            iy: vec![0.0; n],
            i2: vec![0.0; n],
            cols: vec![(0, 0, 0.0); stride],
            rows: vec![(0, 0, 0.0); side],
        }
    }
}

/// Lanes of the window loops (one AVX2 register of f32); rows are padded to a multiple.
const LANES: usize = 8;

/// The sampling grid `side x stride` of unit spacing whose first sample is `(x0, y0)` in a
/// `w x h` plane: `Some((ix, iy, fx, fy))` when every sample and its right/lower neighbours lie
/// inside (all samples share the fractional offset), else `None` after filling the clamped
/// per-column and per-row tables (the coordinates, indices and weights of
/// [`super::pyramid::bilinear`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn grid(
    w: usize,
    h: usize,
    x0: f32,
    y0: f32,
    side: usize,
    stride: usize,
    cols: &mut [(usize, usize, f32)],
    rows: &mut [(usize, usize, f32)],
) -> Option<(usize, usize, f32, f32)> {
    let (bx, by) = (x0.floor(), y0.floor());
    if bx >= 0.0 && by >= 0.0 && bx + (stride as f32) < w as f32 && by + (side as f32) < h as f32 {
        return Some((bx as usize, by as usize, x0 - bx, y0 - by));
    }
    let axis = |v: f32, n: usize| {
        let v = v.clamp(0.0, (n - 1) as f32);
        let a = (v.floor() as usize).min(n.saturating_sub(2));
        (a, (a + 1).min(n - 1), v - a as f32)
    };
    for (i, c) in cols.iter_mut().enumerate() {
        *c = axis(x0 + i as f32, w);
    }
    for (j, r) in rows.iter_mut().enumerate() {
        *r = axis(y0 + j as f32, h);
    }
    None
}

/// Bilinear samples of `d` (`w x h`, clamped at the border) on the grid of [`grid`], row-major
/// with `stride` samples per row into `out`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn sample_grid(
    d: &[f32],
    w: usize,
    h: usize,
    x0: f32,
    y0: f32,
    sc_cols: &mut [(usize, usize, f32)],
    sc_rows: &mut [(usize, usize, f32)],
    side: usize,
    stride: usize,
    out: &mut [f32],
) {
    match grid(w, h, x0, y0, side, stride, sc_cols, sc_rows) {
        Some((ix, iy, fx, fy)) => {
            for (j, o) in out.chunks_exact_mut(stride).enumerate() {
                let r0 = &d[(iy + j) * w + ix..][..stride + 1];
                let r1 = &d[(iy + j + 1) * w + ix..][..stride + 1];
                for (c, o) in o.chunks_exact_mut(LANES).enumerate() {
                    let p: &[f32; LANES + 1] = r0[c * LANES..][..LANES + 1].try_into().unwrap();
                    let q: &[f32; LANES + 1] = r1[c * LANES..][..LANES + 1].try_into().unwrap();
                    for l in 0..LANES {
                        let a = p[l] + fx * (p[l + 1] - p[l]);
                        let b = q[l] + fx * (q[l + 1] - q[l]);
                        o[l] = a + fy * (b - a);
                    }
                }
            }
        }
        None => {
            for (o, &(y0, y1, fy)) in out.chunks_exact_mut(stride).zip(sc_rows.iter()) {
                let (r0, r1) = (&d[y0 * w..][..w], &d[y1 * w..][..w]);
                for (o, &(x0, x1, fx)) in o.iter_mut().zip(sc_cols.iter()) {
                    let a = r0[x0] + fx * (r0[x1] - r0[x0]);
                    let b = r1[x0] + fx * (r1[x1] - r1[x0]);
                    *o = a + fy * (b - a);
                }
            }
        }
    }
}

/// `(sum ix e, sum iy e)` with `e = i1 - i2` and `i2` frame 2 sampled on the grid at `(x0, y0)`
/// (as [`sample_grid`], fused: the inside case never stores the samples).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn mismatch_at(d: &[f32], w: usize, h: usize, x0: f32, y0: f32, sc: &mut Scratch) -> (f32, f32) {
    let (side, stride) = (sc.side, sc.stride);
    let (mut a, mut b) = ([0.0f32; LANES], [0.0f32; LANES]);
    match grid(w, h, x0, y0, side, stride, &mut sc.cols, &mut sc.rows) {
        Some((ix, iy, fx, fy)) => {
            let rows = sc
                .ix
                .chunks_exact(stride)
                .zip(sc.iy.chunks_exact(stride))
                .zip(sc.i1.chunks_exact(stride));
            for (j, ((gx, gy), i1)) in rows.enumerate() {
                let r0 = &d[(iy + j) * w + ix..][..stride + 1];
                let r1 = &d[(iy + j + 1) * w + ix..][..stride + 1];
                let lanes = gx
                    .chunks_exact(LANES)
                    .zip(gy.chunks_exact(LANES))
                    .zip(i1.chunks_exact(LANES));
                for (c, ((gx, gy), i1)) in lanes.enumerate() {
                    let p: &[f32; LANES + 1] = r0[c * LANES..][..LANES + 1].try_into().unwrap();
                    let q: &[f32; LANES + 1] = r1[c * LANES..][..LANES + 1].try_into().unwrap();
                    for l in 0..LANES {
                        let s = p[l] + fx * (p[l + 1] - p[l]);
                        let t = q[l] + fx * (q[l + 1] - q[l]);
                        let e = i1[l] - (s + fy * (t - s));
                        a[l] += gx[l] * e;
                        b[l] += gy[l] * e;
                    }
                }
            }
        }
        None => {
            let mut i2 = std::mem::take(&mut sc.i2);
            sample_grid(
                d,
                w,
                h,
                x0,
                y0,
                &mut sc.cols,
                &mut sc.rows,
                side,
                stride,
                &mut i2,
            );
            let lanes = sc
                .ix
                .chunks_exact(LANES)
                .zip(sc.iy.chunks_exact(LANES))
                .zip(sc.i1.chunks_exact(LANES).zip(i2.chunks_exact(LANES)));
            for ((gx, gy), (i1, i2)) in lanes {
                for l in 0..LANES {
                    let e = i1[l] - i2[l];
                    a[l] += gx[l] * e;
                    b[l] += gy[l] * e;
                }
            }
            sc.i2 = i2;
        }
    }
    (a.iter().sum(), b.iter().sum())
}

/// `(sum ix^2, sum ix iy, sum iy^2)`.
#[inline(always)]
fn structure(ix: &[f32], iy: &[f32]) -> (f32, f32, f32) {
    let (mut a, mut b, mut c) = ([0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES]);
    for (x, y) in ix.chunks_exact(LANES).zip(iy.chunks_exact(LANES)) {
        for l in 0..LANES {
            a[l] += x[l] * x[l];
            b[l] += x[l] * y[l];
            c[l] += y[l] * y[l];
        }
    }
    (a.iter().sum(), b.iter().sum(), c.iter().sum())
}

/// Tracks one point through the pyramid (coarsest level first); `None` when the window is
/// ill-conditioned at some level. Returns the position in frame 2 and the mean absolute
/// residual at level 0.
#[inline(always)]
fn track(
    levels: &[Level<'_>],
    pt: [f32; 2],
    params: &SparseLkParams,
    sc: &mut Scratch,
) -> Option<([f32; 2], f32)> {
    let (side, stride) = (sc.side, sc.stride);
    let r = (side / 2) as f32;
    let area = (side * side) as f32;
    let mut g = [0.0f32; 2];
    let mut err = 0.0;
    for (l, lv) in levels.iter().enumerate().rev() {
        let s = 0.5f32.powi(l as i32);
        let (w, h) = (lv.w, lv.h);
        // Point at this level (pixel-centre convention of the pyramid); window's first sample.
        let px = (pt[0] + 0.5) * s - 0.5 - r;
        let py = (pt[1] + 0.5) * s - 0.5 - r;
        let (cols, rows) = (&mut sc.cols, &mut sc.rows);
        sample_grid(lv.gx, w, h, px, py, cols, rows, side, stride, &mut sc.ix);
        sample_grid(lv.gy, w, h, px, py, cols, rows, side, stride, &mut sc.iy);
        sample_grid(lv.i1, w, h, px, py, cols, rows, side, stride, &mut sc.i1);
        for (x, y) in sc
            .ix
            .chunks_exact_mut(stride)
            .zip(sc.iy.chunks_exact_mut(stride))
        {
            x[side..].fill(0.0);
            y[side..].fill(0.0);
        }
        let (n11, m12, n22, det) = normal_matrix(structure(&sc.ix, &sc.iy), area, params)?;
        let mut d = [0.0f32; 2];
        for _ in 0..params.iterations {
            let (b1, b2) = mismatch_at(lv.i2, w, h, px + g[0] + d[0], py + g[1] + d[1], sc);
            let (b1, b2) = (b1 / area, b2 / area);
            let step = [(n22 * b1 - m12 * b2) / det, (n11 * b2 - m12 * b1) / det];
            d[0] += step[0];
            d[1] += step[1];
            if step[0].hypot(step[1]) < params.epsilon {
                break;
            }
        }
        if l == 0 {
            let (cols, rows) = (&mut sc.cols, &mut sc.rows);
            let (x0, y0) = (px + g[0] + d[0], py + g[1] + d[1]);
            sample_grid(lv.i2, w, h, x0, y0, cols, rows, side, stride, &mut sc.i2);
            err = sc
                .i1
                .chunks_exact(stride)
                .zip(sc.i2.chunks_exact(stride))
                .map(|(a, b)| {
                    a[..side]
                        .iter()
                        .zip(&b[..side])
                        .map(|(a, b)| (a - b).abs())
                        .sum::<f32>()
                })
                .sum::<f32>()
                / area;
            g = [g[0] + d[0], g[1] + d[1]];
        } else {
            g = [2.0 * (g[0] + d[0]), 2.0 * (g[1] + d[1])];
        }
    }
    Some(([pt[0] + g[0], pt[1] + g[1]], err))
}

/// The scalar per-sample path the fast tracker replaced: the reference of its tests.
/// The window's normal matrix from its gradient sums `(g11, g12, g22)` over `area` samples:
/// `(n11, n12, n22, det)` of `M + ridge I` with `M` the mean structure tensor, or `None` when
/// `M`'s smaller eigenvalue is under `min_eigen` (a flat or one-dimensional window) or the matrix
/// is singular.
#[inline(always)]
fn normal_matrix(
    (g11, g12, g22): (f32, f32, f32),
    area: f32,
    params: &SparseLkParams,
) -> Option<(f32, f32, f32, f32)> {
    let (m11, m12, m22) = (g11 / area, g12 / area, g22 / area);
    let min_eig = 0.5 * (m11 + m22 - ((m11 - m22).powi(2) + 4.0 * m12 * m12).sqrt());
    if min_eig < params.min_eigen {
        return None;
    }
    let (n11, n22) = (m11 + params.ridge, m22 + params.ridge);
    let det = n11 * n22 - m12 * m12;
    (det > 0.0).then_some((n11, m12, n22, det))
}

#[cfg(test)]
mod reference {
    use super::normal_matrix;
    use crate::kernels::flow::pyramid::bilinear;

    /// Per-thread window buffers (`side^2` samples each, row-major).
    pub(super) struct Scratch {
        side: usize,
        i1: Vec<f32>,
        ix: Vec<f32>,
        iy: Vec<f32>,
        i2: Vec<f32>,
    }

    impl Scratch {
        pub(super) fn new(side: usize) -> Self {
            let n = side * side;
            Self {
                side,
                i1: vec![0.0; n],
                ix: vec![0.0; n],
                iy: vec![0.0; n],
                i2: vec![0.0; n],
            }
        }
    }

    /// Bilinear samples of `d` (`w x h`) on the `side x side` grid of unit spacing whose first
    /// sample is `(x0, y0)`, row-major into `out`. Every sample shares the fractional offset, so
    /// when the grid and its right/lower neighbours lie inside the plane the weights are computed
    /// once and rows are read contiguously; otherwise each sample is [`bilinear`] (clamped).
    fn sample_grid(d: &[f32], w: usize, h: usize, x0: f32, y0: f32, side: usize, out: &mut [f32]) {
        let (bx, by) = (x0.floor(), y0.floor());
        let inside = bx >= 0.0
            && by >= 0.0
            && bx + (side as f32) < w as f32
            && by + (side as f32) < h as f32;
        if inside {
            let (ix, iy) = (bx as usize, by as usize);
            let (fx, fy) = (x0 - bx, y0 - by);
            for (j, o) in out.chunks_exact_mut(side).enumerate() {
                let r0 = &d[(iy + j) * w + ix..][..side + 1];
                let r1 = &d[(iy + j + 1) * w + ix..][..side + 1];
                for (i, o) in o.iter_mut().enumerate() {
                    let a = r0[i] + fx * (r0[i + 1] - r0[i]);
                    let b = r1[i] + fx * (r1[i + 1] - r1[i]);
                    *o = a + fy * (b - a);
                }
            }
        } else {
            for (j, o) in out.chunks_exact_mut(side).enumerate() {
                for (i, o) in o.iter_mut().enumerate() {
                    *o = bilinear(d, w, h, x0 + i as f32, y0 + j as f32);
                }
            }
        }
    }

    /// Lanes of the window sums (partial sums per lane, added at the end: vectorises).
    const LANES: usize = 16;

    /// `(sum ix e, sum iy e)` with `e = i1 - i2`.
    fn mismatch(ix: &[f32], iy: &[f32], i1: &[f32], i2: &[f32]) -> (f32, f32) {
        let (mut a, mut b) = ([0.0f32; LANES], [0.0f32; LANES]);
        let n = ix.len() / LANES * LANES;
        for k in (0..n).step_by(LANES) {
            let (x, y) = (&ix[k..k + LANES], &iy[k..k + LANES]);
            let (p, q) = (&i1[k..k + LANES], &i2[k..k + LANES]);
            for l in 0..LANES {
                let e = p[l] - q[l];
                a[l] += x[l] * e;
                b[l] += y[l] * e;
            }
        }
        let (mut s1, mut s2) = (a.iter().sum::<f32>(), b.iter().sum::<f32>());
        for k in n..ix.len() {
            let e = i1[k] - i2[k];
            s1 += ix[k] * e;
            s2 += iy[k] * e;
        }
        (s1, s2)
    }

    /// `(sum ix^2, sum ix iy, sum iy^2)`.
    fn structure(ix: &[f32], iy: &[f32]) -> (f32, f32, f32) {
        let (mut a, mut b, mut c) = ([0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES]);
        let n = ix.len() / LANES * LANES;
        for k in (0..n).step_by(LANES) {
            let (x, y) = (&ix[k..k + LANES], &iy[k..k + LANES]);
            for l in 0..LANES {
                a[l] += x[l] * x[l];
                b[l] += x[l] * y[l];
                c[l] += y[l] * y[l];
            }
        }
        let (mut s11, mut s12, mut s22) = (
            a.iter().sum::<f32>(),
            b.iter().sum::<f32>(),
            c.iter().sum::<f32>(),
        );
        for k in n..ix.len() {
            s11 += ix[k] * ix[k];
            s12 += ix[k] * iy[k];
            s22 += iy[k] * iy[k];
        }
        (s11, s12, s22)
    }

    /// Tracks one point through the pyramid (coarsest level first); `None` when the window is
    /// ill-conditioned at some level. Returns the position in frame 2 and the mean absolute
    /// residual at level 0.
    pub(super) fn track(
        levels: &[super::Level<'_>],
        pt: [f32; 2],
        params: &super::SparseLkParams,
        sc: &mut Scratch,
    ) -> Option<([f32; 2], f32)> {
        let side = sc.side;
        let r = (side / 2) as f32;
        let area = (side * side) as f32;
        let mut g = [0.0f32; 2];
        let mut err = 0.0;
        for (l, lv) in levels.iter().enumerate().rev() {
            let s = 0.5f32.powi(l as i32);
            let (w, h) = (lv.w, lv.h);
            // Point at this level (pixel-centre convention of the pyramid); window's first sample.
            let px = (pt[0] + 0.5) * s - 0.5 - r;
            let py = (pt[1] + 0.5) * s - 0.5 - r;
            sample_grid(lv.gx, w, h, px, py, side, &mut sc.ix);
            sample_grid(lv.gy, w, h, px, py, side, &mut sc.iy);
            sample_grid(lv.i1, w, h, px, py, side, &mut sc.i1);
            let (n11, m12, n22, det) = normal_matrix(structure(&sc.ix, &sc.iy), area, params)?;
            let mut d = [0.0f32; 2];
            for _ in 0..params.iterations {
                sample_grid(
                    lv.i2,
                    w,
                    h,
                    px + g[0] + d[0],
                    py + g[1] + d[1],
                    side,
                    &mut sc.i2,
                );
                let (b1, b2) = mismatch(&sc.ix, &sc.iy, &sc.i1, &sc.i2);
                let (b1, b2) = (b1 / area, b2 / area);
                let step = [(n22 * b1 - m12 * b2) / det, (n11 * b2 - m12 * b1) / det];
                d[0] += step[0];
                d[1] += step[1];
                if step[0].hypot(step[1]) < params.epsilon {
                    break;
                }
            }
            if l == 0 {
                sample_grid(
                    lv.i2,
                    w,
                    h,
                    px + g[0] + d[0],
                    py + g[1] + d[1],
                    side,
                    &mut sc.i2,
                );
                err = sc
                    .i1
                    .iter()
                    .zip(&sc.i2)
                    .map(|(a, b)| (a - b).abs())
                    .sum::<f32>()
                    / area;
                g = [g[0] + d[0], g[1] + d[1]];
            } else {
                g = [2.0 * (g[0] + d[0]), 2.0 * (g[1] + d[1])];
            }
        }
        Some(([pt[0] + g[0], pt[1] + g[1]], err))
    }
}

/// Settings of [`good_features`] (the parameters of `cv2.goodFeaturesToTrack`).
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureParams {
    /// At most this many corners, strongest first, in [`MAX_CORNERS`].
    pub max_corners: usize,
    /// Keep corners whose score is at least `quality_level x` the best score, in
    /// [`QUALITY_LEVEL`].
    pub quality_level: f32,
    /// Minimum Euclidean distance between returned corners (pixels), in [`MIN_DISTANCE`].
    pub min_distance: f32,
    /// Side of the box window summing the gradient products, odd, in [`BLOCK_SIZE`].
    pub block_size: usize,
}

impl Default for FeatureParams {
    fn default() -> Self {
        Self {
            max_corners: 500,
            quality_level: 0.01,
            min_distance: 7.0,
            block_size: 3,
        }
    }
}

/// Shi-Tomasi corners: score = smallest eigenvalue of the structure tensor (3x3 Sobel
/// derivatives, box sum over `block_size`), local maxima of the score in 3x3 above
/// `quality_level x max`, taken strongest first while at least `min_distance` from every
/// corner already kept. Returns integer pixel positions `[x, y]`.
///
/// The work is [`crate::kernels::features::gftt`]'s (rows on both cores, vectorised; the same
/// corners as the pixel-by-pixel definition, which its tests keep as the reference).
pub fn good_features(img: &Image, params: &FeatureParams) -> Result<Vec<[f32; 2]>, KernelError> {
    crate::kernels::features::gftt::good_features_to_track(img, params)
}

#[cfg(test)]
mod tests {
    use super::super::pyramid::pyramid;
    use super::*;

    fn pattern(x: f32, y: f32) -> f32 {
        0.5 + 0.2 * (0.35 * x).sin() * (0.27 * y).cos() + 0.15 * (0.11 * x + 0.19 * y).sin()
    }

    #[test]
    fn tracks_a_subpixel_translation() {
        let (w, h) = (96, 80);
        let f1 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32, y as f32));
        let f2 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32 - 3.3, y as f32 + 1.7));
        let pts = [[40.0, 40.0], [30.5, 50.25], [60.0, 30.0]];
        let t = sparse_lk(&f1, &f2, &pts, &SparseLkParams::default(), Stop::never()).unwrap();
        for (p, t) in pts.iter().zip(&t) {
            assert!(t.found);
            assert!((t.position[0] - p[0] - 3.3).abs() < 0.02, "{t:?}");
            assert!((t.position[1] - p[1] + 1.7).abs() < 0.02, "{t:?}");
        }
        // A flat image is rejected by the eigenvalue test.
        let flat = Image::filled(w, h, 1, 0.5);
        let t = sparse_lk(
            &flat,
            &flat,
            &pts,
            &SparseLkParams::default(),
            Stop::never(),
        )
        .unwrap();
        assert!(t.iter().all(|t| !t.found));
        let bad = SparseLkParams {
            window: 20,
            ..SparseLkParams::default()
        };
        assert!(sparse_lk(&f1, &f2, &pts, &bad, Stop::never()).is_err());
    }

    #[test]
    fn fast_tracker_matches_the_per_sample_reference() {
        // Odd sizes, points near every border (the clamped path) and inside, windows whose side
        // is below, at and above a multiple of the lane count, one to three levels.
        let (w, h) = (101, 77);
        let f1 = Image::from_fn(w, h, 1, |x, y, _| 255.0 * pattern(x as f32, y as f32));
        let f2 = Image::from_fn(w, h, 1, |x, y, _| {
            255.0 * pattern(x as f32 - 1.3, y as f32 + 0.6)
        });
        let pts = [
            [50.0, 38.0],
            [2.0, 3.0],
            [98.5, 40.25],
            [40.0, 75.0],
            [0.0, 0.0],
            [100.0, 76.0],
            [33.3, 12.7],
            [70.0, 60.0],
        ];
        for (window, nlev) in [(3, 1), (7, 2), (15, 3), (21, 3), (25, 2)] {
            let params = SparseLkParams {
                window,
                levels: nlev,
                ..SparseLkParams::default()
            };
            let p1 = pyramid(&f1, 0.5, nlev, 8);
            let p2 = pyramid(&f2, 0.5, p1.len(), 8);
            let grads: Vec<(Image, Image)> = p1.iter().map(gradient).collect();
            let levels: Vec<Level<'_>> = (0..p1.len())
                .map(|l| Level {
                    w: p1[l].width(),
                    h: p1[l].height(),
                    i1: p1[l].data(),
                    i2: p2[l].data(),
                    gx: grads[l].0.data(),
                    gy: grads[l].1.data(),
                })
                .collect();
            let mut fast = Scratch::new(window);
            let mut slow = reference::Scratch::new(window);
            let mut tracked = 0;
            for isa in crate::kernels::cpu::available() {
                for p in pts {
                    let a = isa.run(|| track(&levels, p, &params, &mut fast));
                    let b = reference::track(&levels, p, &params, &mut slow);
                    match (a, b) {
                        (Some((pa, ea)), Some((pb, eb))) => {
                            let d = (pa[0] - pb[0]).hypot(pa[1] - pb[1]);
                            assert!(d < 1e-3, "{isa:?} {window} {p:?}: {pa:?} vs {pb:?}");
                            assert!((ea - eb).abs() <= 1e-3 * eb.max(1.0), "{ea} vs {eb}");
                            tracked += 1;
                        }
                        (None, None) => {}
                        other => panic!("{isa:?} {window} {p:?}: {other:?}"),
                    }
                }
            }
            assert!(
                tracked >= 4 * crate::kernels::cpu::available().len(),
                "{tracked}"
            );
        }
    }

    #[test]
    fn finds_the_corners_of_squares() {
        let img = Image::from_fn(64, 64, 1, |x, y, _| {
            let inside =
                |x0: usize, y0: usize| (x0..x0 + 12).contains(&x) && (y0..y0 + 12).contains(&y);
            if inside(10, 10) || inside(40, 30) {
                1.0
            } else {
                0.0
            }
        });
        let f = good_features(&img, &FeatureParams::default()).unwrap();
        assert_eq!(f.len(), 8, "{f:?}");
        for c in [[10.0, 10.0], [21.0, 21.0], [40.0, 41.0], [51.0, 30.0]] {
            assert!(
                f.iter()
                    .any(|p| (p[0] - c[0]).abs() <= 1.0 && (p[1] - c[1]).abs() <= 1.0),
                "{c:?} not in {f:?}"
            );
        }
        for (i, a) in f.iter().enumerate() {
            for b in &f[i + 1..] {
                assert!((a[0] - b[0]).hypot(a[1] - b[1]) >= 7.0);
            }
        }
    }
}
