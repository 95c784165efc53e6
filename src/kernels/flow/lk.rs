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
    // The frames' pyramids side by side, frame 1's gradients with its pyramid (each level's
    // passes split rows over the cores too); level 0 is the gray frame itself, not a copy.
    let ((p1, grads), p2) = rayon::join(
        || {
            let p1 = pyramid_owned(g1, 0.5, params.levels, 8);
            let grads: Vec<(Image, Image)> = p1.iter().map(gradient).collect();
            (p1, grads)
        },
        || pyramid_owned(g2, 0.5, params.levels, 8),
    );
    // Both frames have the same size, so the same number of levels.
    let levels = p1.len().min(p2.len());
    stop.check()?;
    let isa = crate::kernels::cpu::isa();
    let simd = isa >= crate::kernels::cpu::Isa::Avx2;
    let levels = Level::all(&p1[..levels], &p2[..levels], &grads[..levels]);
    let (fw, fh) = (f1.width() as f32, f1.height() as f32);
    let tracks = points
        .par_iter()
        .map_init(
            || Scratch::new(params.window),
            |scratch, pt| {
                let t = isa.run(
                    #[inline(always)]
                    || track(simd, &levels, *pt, params, scratch),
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

impl<'a> Level<'a> {
    /// The levels of two pyramids (`p1`, `p2`) and frame 1's gradients, as many as `p1` has.
    fn all(p1: &'a [Image], p2: &'a [Image], grads: &'a [(Image, Image)]) -> Vec<Self> {
        (0..p1.len())
            .map(|l| Level {
                w: p1[l].width(),
                h: p1[l].height(),
                i1: p1[l].data(),
                i2: p2[l].data(),
                gx: grads[l].0.data(),
                gy: grads[l].1.data(),
            })
            .collect()
    }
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
    /// The horizontal pass of the current grid: up to `side + 1` rows of `stride` samples, each
    /// a source row interpolated along x.
    hrows: Vec<f32>,
    /// Per output row of the current grid `(a, b, fy)`: the sample is `H[a] + fy (H[b] - H[a])`
    /// with `H` the rows of `hrows`.
    vrows: Vec<(u32, u32, f32)>,
    /// Clamped sampling tables of the border path, per column: `x0`, `x1` and `fx`.
    x0s: Vec<i32>,
    x1s: Vec<i32>,
    fxs: Vec<f32>,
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
            hrows: vec![0.0; (side + 1) * stride],
            vrows: vec![(0, 0, 0.0); side],
            x0s: vec![0; stride],
            x1s: vec![0; stride],
            fxs: vec![0.0; stride],
        }
    }
}

/// Lanes of the window loops (one AVX2 register of f32); rows are padded to a multiple.
const LANES: usize = 8;

/// How the rows of the horizontal pass are read.
#[derive(Clone, Copy)]
enum Horizontal {
    /// Every sample and its right neighbour inside: columns `ix ..= ix + stride`, weight `fx`.
    Inside { ix: usize, fx: f32 },
    /// Clamped: the per-column tables of [`Scratch`].
    Border,
}

/// The sampling grid `side x stride` of unit spacing whose first sample is `(x0, y0)` in a
/// `w x h` plane, as source rows `first .. first + rows` interpolated along x, then combined
/// pairwise along y ([`Scratch::vrows`]). When every sample and its right/lower neighbours lie
/// inside, all samples share the fractional offset; otherwise the per-column and per-row
/// coordinates, indices and weights are those of [`super::pyramid::bilinear`] (clamped). Either
/// way each sample is `a + fy (b - a)` with `a`, `b` the rows' `p + fx (q - p)`: the arithmetic
/// of the per-sample definition, in its order.
#[derive(Clone, Copy)]
struct Grid {
    first: usize,
    rows: usize,
    horizontal: Horizontal,
}

/// Sets up [`Grid`] for the window at `(x0, y0)`, filling the tables of `sc`.
#[inline(always)]
fn grid(w: usize, h: usize, x0: f32, y0: f32, sc: &mut Scratch) -> Grid {
    let (side, stride) = (sc.side, sc.stride);
    let (bx, by) = (x0.floor(), y0.floor());
    if bx >= 0.0 && by >= 0.0 && bx + (stride as f32) < w as f32 && by + (side as f32) < h as f32 {
        let fy = y0 - by;
        for (j, r) in sc.vrows.iter_mut().enumerate() {
            *r = (j as u32, j as u32 + 1, fy);
        }
        return Grid {
            first: by as usize,
            rows: side + 1,
            horizontal: Horizontal::Inside {
                ix: bx as usize,
                fx: x0 - bx,
            },
        };
    }
    let axis = |v: f32, n: usize| {
        let v = v.clamp(0.0, (n - 1) as f32);
        let a = (v.floor() as usize).min(n.saturating_sub(2));
        (a, (a + 1).min(n - 1), v - a as f32)
    };
    for i in 0..stride {
        let (a, b, f) = axis(x0 + i as f32, w);
        (sc.x0s[i], sc.x1s[i], sc.fxs[i]) = (a as i32, b as i32, f);
    }
    // Clamped rows are non-decreasing in `j`: the source rows are `first ..= last`, at most
    // `side + 1` of them.
    let first = axis(y0, h).0;
    let mut last = first;
    for (j, r) in sc.vrows.iter_mut().enumerate() {
        let (a, b, f) = axis(y0 + j as f32, h);
        *r = ((a - first) as u32, (b - first) as u32, f);
        last = b;
    }
    Grid {
        first,
        rows: last - first + 1,
        horizontal: Horizontal::Border,
    }
}

/// Rows of the horizontal pass of `g` over plane `d` (width `w`) into `sc.hrows`.
#[inline(always)]
fn horizontal(simd: bool, d: &[f32], w: usize, g: Grid, sc: &mut Scratch) {
    let stride = sc.stride;
    let out = &mut sc.hrows[..g.rows * stride];
    let src = &d[g.first * w..][..g.rows * w];
    match g.horizontal {
        Horizontal::Inside { ix, fx } => {
            #[cfg(target_arch = "x86_64")]
            if simd {
                // SAFETY: `simd` is only set on the AVX2 tier or wider; the lengths are checked
                // inside.
                return unsafe { x86::horizontal_inside(src, w, ix, fx, stride, out) };
            }
            let _ = simd;
            for (r, o) in out.chunks_exact_mut(stride).enumerate() {
                let p = &src[r * w + ix..][..stride + 1];
                for (i, o) in o.iter_mut().enumerate() {
                    *o = p[i] + fx * (p[i + 1] - p[i]);
                }
            }
        }
        Horizontal::Border => {
            let (x0s, x1s, fxs) = (&sc.x0s[..stride], &sc.x1s[..stride], &sc.fxs[..stride]);
            #[cfg(target_arch = "x86_64")]
            if simd {
                // SAFETY: as above; every index of the tables is below `w`.
                return unsafe { x86::horizontal_border(src, w, x0s, x1s, fxs, out) };
            }
            let _ = simd;
            for (r, o) in out.chunks_exact_mut(stride).enumerate() {
                let p = &src[r * w..][..w];
                for (i, o) in o.iter_mut().enumerate() {
                    let (a, b) = (p[x0s[i] as usize], p[x1s[i] as usize]);
                    *o = a + fxs[i] * (b - a);
                }
            }
        }
    }
}

/// [`grid`] at `(x0, y0)` and its [`horizontal`] pass of `d` (`w x h`).
#[inline(always)]
fn horizontal_at(simd: bool, d: &[f32], w: usize, h: usize, x0: f32, y0: f32, sc: &mut Scratch) {
    let g = grid(w, h, x0, y0, sc);
    horizontal(simd, d, w, g, sc);
}

/// The vertical pass of the current grid into `out`.
#[inline(always)]
fn vertical(simd: bool, sc: &Scratch, out: &mut [f32]) {
    let stride = sc.stride;
    #[cfg(target_arch = "x86_64")]
    if simd {
        // SAFETY: as in [`horizontal`]; the row indices are below the pass's row count.
        return unsafe { x86::vertical(&sc.hrows, &sc.vrows, stride, out) };
    }
    let _ = simd;
    for (o, &(a, b, fy)) in out.chunks_exact_mut(stride).zip(&sc.vrows) {
        let s = &sc.hrows[a as usize * stride..][..stride];
        let t = &sc.hrows[b as usize * stride..][..stride];
        for ((o, &s), &t) in o.iter_mut().zip(s).zip(t) {
            *o = s + fy * (t - s);
        }
    }
}

/// `(sum ix e, sum iy e)` with `e = i1 - i2` and `i2` the vertical pass of the current grid
/// (never stored), summed per lane in row-major order of the chunks, the lanes added last.
#[inline(always)]
fn mismatch(simd: bool, sc: &Scratch) -> (f32, f32) {
    let stride = sc.stride;
    #[cfg(target_arch = "x86_64")]
    if simd {
        // SAFETY: as in [`vertical`].
        let (a, b) = unsafe { x86::mismatch(&sc.hrows, &sc.vrows, stride, &sc.ix, &sc.iy, &sc.i1) };
        return (a.iter().sum(), b.iter().sum());
    }
    let _ = simd;
    let (mut a, mut b) = ([0.0f32; LANES], [0.0f32; LANES]);
    let rows = sc
        .ix
        .chunks_exact(stride)
        .zip(sc.iy.chunks_exact(stride))
        .zip(sc.i1.chunks_exact(stride))
        .zip(&sc.vrows);
    for (((gx, gy), i1), &(ra, rb, fy)) in rows {
        let s = &sc.hrows[ra as usize * stride..][..stride];
        let t = &sc.hrows[rb as usize * stride..][..stride];
        let lanes = gx
            .chunks_exact(LANES)
            .zip(gy.chunks_exact(LANES))
            .zip(i1.chunks_exact(LANES))
            .zip(s.chunks_exact(LANES).zip(t.chunks_exact(LANES)));
        for (((gx, gy), i1), (s, t)) in lanes {
            for l in 0..LANES {
                let e = i1[l] - (s[l] + fy * (t[l] - s[l]));
                a[l] += gx[l] * e;
                b[l] += gy[l] * e;
            }
        }
    }
    (a.iter().sum(), b.iter().sum())
}

/// The explicit AVX2 forms of the window passes (the same operations, in the same order, as
/// the portable loops: no fused multiply-adds), so that their code does not depend on what
/// the auto-vectoriser makes of the surrounding code.
#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::LANES;

    /// Inside rows: `out[r][i] = p[i] + fx (p[i + 1] - p[i])`, `p` = row `r` of `src` from `ix`.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn horizontal_inside(
        src: &[f32],
        w: usize,
        ix: usize,
        fx: f32,
        stride: usize,
        out: &mut [f32],
    ) {
        let rows = out.len() / stride;
        assert!(stride.is_multiple_of(LANES) && rows * stride == out.len());
        assert!(rows == 0 || (rows - 1) * w + ix + stride < src.len());
        let f = _mm256_set1_ps(fx);
        for r in 0..rows {
            // SAFETY: samples `ix ..= ix + stride` of row `r` lie in `src` (checked above), and
            // `out` holds `rows x stride` samples.
            unsafe {
                let p = src.as_ptr().add(r * w + ix);
                let o = out.as_mut_ptr().add(r * stride);
                for c in (0..stride).step_by(LANES) {
                    let a = _mm256_loadu_ps(p.add(c));
                    let b = _mm256_loadu_ps(p.add(c + 1));
                    let v = _mm256_add_ps(a, _mm256_mul_ps(f, _mm256_sub_ps(b, a)));
                    _mm256_storeu_ps(o.add(c), v);
                }
            }
        }
    }

    /// Border rows: `out[r][i] = a + fx[i] (b - a)`, `a`, `b` = row `r` of `src` at `x0[i]`,
    /// `x1[i]` (gathered).
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn horizontal_border(
        src: &[f32],
        w: usize,
        x0s: &[i32],
        x1s: &[i32],
        fxs: &[f32],
        out: &mut [f32],
    ) {
        let stride = fxs.len();
        let rows = out.len() / stride;
        assert!(stride.is_multiple_of(LANES) && rows * stride == out.len());
        assert!(x0s.len() == stride && x1s.len() == stride && rows * w <= src.len());
        assert!(x0s.iter().chain(x1s).all(|&x| (0..w as i32).contains(&x)));
        for r in 0..rows {
            // SAFETY: every gathered index is in `0..w` of row `r` (checked above); the tables
            // and `out`'s row hold `stride` entries.
            unsafe {
                let p = src.as_ptr().add(r * w);
                let o = out.as_mut_ptr().add(r * stride);
                for c in (0..stride).step_by(LANES) {
                    let i0 = _mm256_loadu_si256(x0s.as_ptr().add(c).cast());
                    let i1 = _mm256_loadu_si256(x1s.as_ptr().add(c).cast());
                    let a = _mm256_i32gather_ps::<4>(p, i0);
                    let b = _mm256_i32gather_ps::<4>(p, i1);
                    let f = _mm256_loadu_ps(fxs.as_ptr().add(c));
                    let v = _mm256_add_ps(a, _mm256_mul_ps(f, _mm256_sub_ps(b, a)));
                    _mm256_storeu_ps(o.add(c), v);
                }
            }
        }
    }

    /// Checks the vertical passes' arguments: `vrows` index rows of `hrows`.
    fn check(hrows: &[f32], vrows: &[(u32, u32, f32)], stride: usize) {
        assert!(stride.is_multiple_of(LANES));
        let n = hrows.len() / stride;
        assert!(
            vrows
                .iter()
                .all(|&(a, b, _)| (a as usize) < n && (b as usize) < n)
        );
    }

    /// `out[j][i] = s[i] + fy (t[i] - s[i])` with `(s, t, fy)` = rows `vrows[j]`.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn vertical(
        hrows: &[f32],
        vrows: &[(u32, u32, f32)],
        stride: usize,
        out: &mut [f32],
    ) {
        check(hrows, vrows, stride);
        assert!(out.len() >= vrows.len() * stride);
        for (j, &(a, b, fy)) in vrows.iter().enumerate() {
            let f = _mm256_set1_ps(fy);
            // SAFETY: rows `a` and `b` lie in `hrows` and row `j` in `out` (checked above).
            unsafe {
                let s = hrows.as_ptr().add(a as usize * stride);
                let t = hrows.as_ptr().add(b as usize * stride);
                let o = out.as_mut_ptr().add(j * stride);
                for c in (0..stride).step_by(LANES) {
                    let s = _mm256_loadu_ps(s.add(c));
                    let t = _mm256_loadu_ps(t.add(c));
                    let v = _mm256_add_ps(s, _mm256_mul_ps(f, _mm256_sub_ps(t, s)));
                    _mm256_storeu_ps(o.add(c), v);
                }
            }
        }
    }

    /// Per-lane sums `(ix e, iy e)`, `e = i1 - v` with `v` the [`vertical`] sample.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn mismatch(
        hrows: &[f32],
        vrows: &[(u32, u32, f32)],
        stride: usize,
        gx: &[f32],
        gy: &[f32],
        i1: &[f32],
    ) -> ([f32; LANES], [f32; LANES]) {
        check(hrows, vrows, stride);
        let n = vrows.len() * stride;
        assert!(gx.len() >= n && gy.len() >= n && i1.len() >= n);
        let (mut sa, mut sb) = (_mm256_setzero_ps(), _mm256_setzero_ps());
        for (j, &(a, b, fy)) in vrows.iter().enumerate() {
            let f = _mm256_set1_ps(fy);
            // SAFETY: rows `a` and `b` lie in `hrows` and row `j` in the planes (checked above).
            unsafe {
                let s = hrows.as_ptr().add(a as usize * stride);
                let t = hrows.as_ptr().add(b as usize * stride);
                let k = j * stride;
                let (gx, gy, i1) = (gx.as_ptr().add(k), gy.as_ptr().add(k), i1.as_ptr().add(k));
                for c in (0..stride).step_by(LANES) {
                    let s = _mm256_loadu_ps(s.add(c));
                    let t = _mm256_loadu_ps(t.add(c));
                    let v = _mm256_add_ps(s, _mm256_mul_ps(f, _mm256_sub_ps(t, s)));
                    let e = _mm256_sub_ps(_mm256_loadu_ps(i1.add(c)), v);
                    sa = _mm256_add_ps(sa, _mm256_mul_ps(_mm256_loadu_ps(gx.add(c)), e));
                    sb = _mm256_add_ps(sb, _mm256_mul_ps(_mm256_loadu_ps(gy.add(c)), e));
                }
            }
        }
        let (mut a, mut b) = ([0.0f32; LANES], [0.0f32; LANES]);
        // SAFETY: each array holds `LANES` = 8 floats.
        unsafe {
            _mm256_storeu_ps(a.as_mut_ptr(), sa);
            _mm256_storeu_ps(b.as_mut_ptr(), sb);
        }
        (a, b)
    }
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
/// residual at level 0. `simd` selects the explicit AVX2 window passes (only on the AVX2 tier
/// or wider); the answers are the same either way.
#[inline(always)]
fn track(
    simd: bool,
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
        let gd = grid(w, h, px, py, sc);
        let mut planes = [
            std::mem::take(&mut sc.ix),
            std::mem::take(&mut sc.iy),
            std::mem::take(&mut sc.i1),
        ];
        for (plane, out) in [lv.gx, lv.gy, lv.i1].into_iter().zip(&mut planes) {
            horizontal(simd, plane, w, gd, sc);
            vertical(simd, sc, out);
        }
        [sc.ix, sc.iy, sc.i1] = planes;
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
            horizontal_at(simd, lv.i2, w, h, px + g[0] + d[0], py + g[1] + d[1], sc);
            let (b1, b2) = mismatch(simd, sc);
            let (b1, b2) = (b1 / area, b2 / area);
            let step = [(n22 * b1 - m12 * b2) / det, (n11 * b2 - m12 * b1) / det];
            d[0] += step[0];
            d[1] += step[1];
            if step[0].hypot(step[1]) < params.epsilon {
                break;
            }
        }
        if l == 0 {
            let (x0, y0) = (px + g[0] + d[0], py + g[1] + d[1]);
            horizontal_at(simd, lv.i2, w, h, x0, y0, sc);
            let mut i2 = std::mem::take(&mut sc.i2);
            vertical(simd, sc, &mut i2);
            sc.i2 = i2;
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
            let levels = Level::all(&p1, &p2, &grads);
            let mut fast = Scratch::new(window);
            let mut slow = reference::Scratch::new(window);
            let mut tracked = 0;
            for isa in crate::kernels::cpu::available() {
                for p in pts {
                    let simd = isa >= crate::kernels::cpu::Isa::Avx2;
                    let a = isa.run(|| track(simd, &levels, p, &params, &mut fast));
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

    /// The explicit AVX2 window passes and the portable loops give the same bits, on every
    /// tier, inside and on every border (clamped rows and columns, windows past the plane,
    /// planes narrower than the window), and leave the same window samples behind.
    #[test]
    fn window_passes_agree_bit_for_bit_on_every_tier() {
        use crate::kernels::cpu::{Isa, available};
        for (w, h, nlev) in [(101usize, 77usize, 3usize), (9, 8, 1), (40, 13, 2)] {
            let f1 = Image::from_fn(w, h, 1, |x, y, _| 255.0 * pattern(x as f32, y as f32));
            let f2 = Image::from_fn(w, h, 1, |x, y, _| {
                255.0 * pattern(x as f32 + 0.7, y as f32 - 1.1)
            });
            let p1 = pyramid(&f1, 0.5, nlev, 4);
            let p2 = pyramid(&f2, 0.5, p1.len(), 4);
            let grads: Vec<(Image, Image)> = p1.iter().map(gradient).collect();
            let levels = Level::all(&p1, &p2, &grads);
            let (fw, fh) = (w as f32, h as f32);
            let pts = [
                [fw / 2.0, fh / 2.0],
                [0.0, 0.0],
                [fw - 1.0, fh - 1.0],
                [1.25, fh - 2.5],
                [fw - 0.5, 3.75],
                [fw / 3.0 + 0.3, 0.6],
                [-30.0, 5.0],
                [fw + 40.0, fh + 40.0],
            ];
            for window in [3, 7, 9, 21, 25] {
                let params = SparseLkParams {
                    window,
                    levels: nlev,
                    min_eigen: 0.0,
                    ..SparseLkParams::default()
                };
                for p in pts {
                    let mut first: Option<(_, Vec<u32>)> = None;
                    for isa in available() {
                        for simd in [false, true] {
                            if simd && isa < Isa::Avx2 {
                                continue;
                            }
                            let mut sc = Scratch::new(window);
                            let t = isa.run(|| track(simd, &levels, p, &params, &mut sc));
                            let t = t.map(|(q, e)| [q[0].to_bits(), q[1].to_bits(), e.to_bits()]);
                            let planes = [&sc.i1, &sc.ix, &sc.iy, &sc.i2];
                            let bits = planes.iter().flat_map(|v| v.iter().map(|x| x.to_bits()));
                            let got = (t, bits.collect());
                            match &first {
                                None => first = Some(got),
                                Some(f) => assert!(
                                    *f == got,
                                    "{w}x{h} {isa:?} simd {simd} window {window} {p:?}"
                                ),
                            }
                        }
                    }
                }
            }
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
