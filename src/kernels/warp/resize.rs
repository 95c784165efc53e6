//! Image resizing with OpenCV's (`cv2.resize`) sampling conventions.
//!
//! Per axis, with source length `n`, destination length `m` and `scale = n / m`:
//!
//! * [`Interpolation::Nearest`]: `src = min(floor(x_dst * scale), n - 1)` (OpenCV's
//!   `INTER_NEAREST`, which is *not* centre-aligned).
//! * [`Interpolation::Bilinear`]: pixel-centre alignment `x_src = (x_dst + 0.5) * scale - 0.5`,
//!   taps `floor(x_src)` and `+1` with weights `1 - f`, `f`; coordinates left of 0 or right of
//!   `n - 1` clamp to the edge sample (`INTER_LINEAR`).
//! * [`Interpolation::Bicubic`]: same alignment, Keys cubic with `a = -0.75`, 4 taps
//!   `floor(x_src) - 1 ..= + 2`, edge samples replicated (`INTER_CUBIC`).
//! * [`Interpolation::Area`]: when both axes shrink (`scale >= 1`), each output pixel is the mean
//!   of the source over its footprint `[x_dst * scale, (x_dst + 1) * scale)` (pixels partly
//!   covered weigh by the covered fraction; `INTER_AREA`). When an axis grows, OpenCV's
//!   area-upscale rule is used on both axes: `s = floor(x_dst * scale)`, `f = frac(max(0,
//!   (x_dst + 1) - (s + 1) / scale))`, then linear taps `s`, `s + 1`.
//!
//! The 2-D result is separable: a horizontal pass over every source row with precomputed
//! per-column taps, then a vertical pass with per-row taps (rayon over rows in both). Channels
//! are resampled independently. Output matches `cv2.resize` on float input within 1e-5.

use rayon::prelude::*;

use crate::kernels::cpu;
use crate::kernels::fresh::Fresh;
use crate::kernels::image8::level_to_byte;
use crate::kernels::range::Range;
use crate::kernels::{Image, Image8, KernelError, Stop};

/// Accepted output `width` and `height` (pixels).
pub const SIDE: Range = Range::int(1, 1 << 16);
/// Largest output sample count (`width * height * channels`) accepted by [`resize`].
pub const MAX_SAMPLES: usize = 1 << 28;

/// How [`resize`] samples the source (see the module docs for the exact rules).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Interpolation {
    /// Nearest neighbour, `cv2.INTER_NEAREST`.
    Nearest,
    /// Bilinear, `cv2.INTER_LINEAR`.
    #[default]
    Bilinear,
    /// Bicubic (`a = -0.75`), `cv2.INTER_CUBIC`.
    Bicubic,
    /// Pixel-area averaging, `cv2.INTER_AREA`.
    Area,
}

/// Per-output-index taps along one axis: output `i` is `sum_k w[i*taps + k] * src[idx[i*taps + k]]`.
#[derive(Clone, Debug)]
struct Axis {
    taps: usize,
    idx: Vec<usize>,
    w: Vec<f32>,
    /// `1 + max(idx)`: every index is below this.
    bound: usize,
}

impl Axis {
    fn new(taps: usize, idx: Vec<usize>, w: Vec<f32>) -> Self {
        let bound = idx.iter().max().map_or(0, |m| m + 1);
        Self {
            taps,
            idx,
            w,
            bound,
        }
    }

    fn from_lists(lists: Vec<Vec<(usize, f32)>>) -> Self {
        let taps = lists.iter().map(Vec::len).max().unwrap_or(1).max(1);
        let mut idx = Vec::with_capacity(lists.len() * taps);
        let mut w = Vec::with_capacity(lists.len() * taps);
        for l in &lists {
            let pad = l.first().map_or(0, |t| t.0);
            for k in 0..taps {
                let (i, v) = l.get(k).copied().unwrap_or((pad, 0.0));
                idx.push(i);
                w.push(v);
            }
        }
        Self::new(taps, idx, w)
    }

    fn nearest(n: usize, m: usize) -> Self {
        let ifx = 1.0 / (m as f64 / n as f64);
        let idx = (0..m)
            .map(|x| ((x as f64 * ifx).floor() as usize).min(n - 1))
            .collect();
        Self::new(1, idx, vec![1.0; m])
    }

    /// Linear or cubic taps from the fractional source positions `(s, f)` of every output.
    fn interpolating(n: usize, m: usize, interp: Interpolation, area_mode: bool) -> Self {
        let inv_scale = m as f64 / n as f64;
        let scale = 1.0 / inv_scale;
        let cubic = interp == Interpolation::Bicubic;
        let taps = if cubic { 4 } else { 2 };
        let mut idx = Vec::with_capacity(m * taps);
        let mut w = Vec::with_capacity(m * taps);
        let last = n as isize - 1;
        for x in 0..m {
            let (mut s, mut f) = if area_mode {
                let s = (x as f64 * scale).floor() as isize;
                let f = ((x + 1) as f64 - (s + 1) as f64 * inv_scale) as f32;
                (s, if f <= 0.0 { 0.0 } else { f - f.floor() })
            } else {
                let fx = ((x as f64 + 0.5) * scale - 0.5) as f32;
                let s = fx.floor();
                (s as isize, fx - s)
            };
            if cubic {
                let c = cubic_weights(f);
                for (k, ck) in c.iter().enumerate() {
                    idx.push((s + k as isize - 1).clamp(0, last) as usize);
                    w.push(*ck);
                }
            } else {
                if s < 0 {
                    (s, f) = (0, 0.0);
                }
                if s >= last {
                    (s, f) = (last, 0.0);
                }
                idx.push(s as usize);
                idx.push((s + 1).min(last) as usize);
                w.push(1.0 - f);
                w.push(f);
            }
        }
        Self::new(taps, idx, w)
    }

    /// Box-overlap weights for shrinking (`n >= m`), as OpenCV's `computeResizeAreaTab`.
    fn area(n: usize, m: usize) -> Self {
        let scale = n as f64 / m as f64;
        let lists = (0..m)
            .map(|x| {
                let fs1 = x as f64 * scale;
                let fs2 = fs1 + scale;
                let cell = scale.min(n as f64 - fs1);
                let s2 = (fs2.floor() as usize).min(n - 1);
                let s1 = (fs1.ceil() as usize).min(s2);
                let mut l = Vec::new();
                if s1 as f64 - fs1 > 1e-3 {
                    l.push((s1 - 1, ((s1 as f64 - fs1) / cell) as f32));
                }
                for s in s1..s2 {
                    l.push((s, (1.0 / cell) as f32));
                }
                if fs2 - s2 as f64 > 1e-3 {
                    l.push((s2, ((fs2 - s2 as f64).min(1.0).min(cell) / cell) as f32));
                }
                l
            })
            .collect();
        Self::from_lists(lists)
    }
}

/// Keys cubic weights (`a = -0.75`) for taps at offsets `-1, 0, 1, 2` of fraction `x` in `[0, 1)`.
fn cubic_weights(x: f32) -> [f32; 4] {
    const A: f32 = -0.75;
    let c0 = ((A * (x + 1.0) - 5.0 * A) * (x + 1.0) + 8.0 * A) * (x + 1.0) - 4.0 * A;
    let c1 = ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0;
    let c2 = ((A + 2.0) * (1.0 - x) - (A + 3.0)) * (1.0 - x) * (1.0 - x) + 1.0;
    [c0, c1, c2, 1.0 - c0 - c1 - c2]
}

fn axes(sw: usize, sh: usize, dw: usize, dh: usize, interp: Interpolation) -> (Axis, Axis) {
    match interp {
        Interpolation::Nearest => (Axis::nearest(sw, dw), Axis::nearest(sh, dh)),
        Interpolation::Area if sw >= dw && sh >= dh => (Axis::area(sw, dw), Axis::area(sh, dh)),
        Interpolation::Area => (
            Axis::interpolating(sw, dw, interp, true),
            Axis::interpolating(sh, dh, interp, true),
        ),
        _ => (
            Axis::interpolating(sw, dw, interp, false),
            Axis::interpolating(sh, dh, interp, false),
        ),
    }
}

/// A source sample as the float path sees it: `f32` itself, a byte `k` as `k / 255` (exactly
/// what the decoder gives an 8-bit file).
trait Unit: Copy + Send + Sync {
    fn unit(self) -> f32;
}

impl Unit for f32 {
    #[inline(always)]
    fn unit(self) -> f32 {
        self
    }
}

impl Unit for u8 {
    #[inline(always)]
    fn unit(self) -> f32 {
        f32::from(self) / 255.0
    }
}

/// Horizontal pass of one row with `T` taps and `CN` channels known at compile time.
///
/// Every `idx` entry is `< ax.bound <= n` and `row.len() == n * CN` ([`h_row`] checks both
/// before dispatching here), so `row[i * CN + c]` is in bounds.
#[inline(always)]
fn h_row_fixed<S: Unit, const CN: usize, const T: usize>(row: &[S], ax: &Axis, out: &mut [f32]) {
    let it = out
        .chunks_exact_mut(CN)
        .zip(ax.idx.chunks_exact(T).zip(ax.w.chunks_exact(T)));
    for (o, (idx, w)) in it {
        let mut acc = [0.0f32; CN];
        for t in 0..T {
            let (i, wt) = (idx[t] * CN, w[t]);
            for (c, a) in acc.iter_mut().enumerate() {
                // SAFETY: idx[t] < n and row.len() == n * CN (see above), so i + c < row.len().
                *a += wt * unsafe { row.get_unchecked(i + c) }.unit();
            }
        }
        o.copy_from_slice(&acc);
    }
}

/// Any tap or channel count (bounds-checked).
#[inline(always)]
fn h_row_generic<S: Unit>(row: &[S], cn: usize, ax: &Axis, out: &mut [f32]) {
    let t = ax.taps;
    let it = out
        .chunks_exact_mut(cn)
        .zip(ax.idx.chunks_exact(t).zip(ax.w.chunks_exact(t)));
    for (o, (idx, w)) in it {
        o.fill(0.0);
        for (&i, &w) in idx.iter().zip(w) {
            for (a, b) in o.iter_mut().zip(&row[i * cn..(i + 1) * cn]) {
                *a += w * b.unit();
            }
        }
    }
}

/// Horizontal pass of one row: `out[x, c] = sum_k w_k row[idx_k, c]`.
#[inline(always)]
fn h_row<S: Unit>(row: &[S], cn: usize, n: usize, ax: &Axis, out: &mut [f32]) {
    // These two checks make the unchecked reads in `h_row_fixed` sound.
    assert_eq!(row.len(), n * cn, "row length");
    assert!(ax.bound <= n, "tap index");
    macro_rules! taps {
        ($c:literal; $($t:literal),*) => {
            match ax.taps {
                $( $t => return h_row_fixed::<S, $c, $t>(row, ax, out), )*
                _ => {}
            }
        };
    }
    match cn {
        1 => taps!(1; 1, 2, 3, 4, 5, 6),
        2 => taps!(2; 1, 2, 3, 4, 5, 6),
        3 => taps!(3; 1, 2, 3, 4, 5, 6),
        4 => taps!(4; 1, 2, 3, 4, 5, 6),
        _ => {}
    }
    h_row_generic(row, cn, ax, out);
}

/// Resizes `img` to `width x height` (each in `1 ..= 65536`, at most 2^28 samples) with the
/// given interpolation; see the module docs for the exact sampling rules (those of `cv2.resize`).
/// Checks `stop` between rows.
pub fn resize(
    img: &Image,
    width: usize,
    height: usize,
    interp: Interpolation,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    let (sw, sh, cn) = (img.width(), img.height(), img.channels());
    check_size(sw, sh, cn, width, height)?;
    if (sw, sh) == (width, height) {
        return Ok(img.clone());
    }
    let mut out = Image::zeros(width, height, cn);
    resize_into(
        img.data(),
        (sw, sh, cn),
        out.data_mut(),
        width,
        height,
        interp,
        stop,
        |o, a| o.copy_from_slice(a),
    )?;
    Ok(out)
}

/// [`resize`] of an 8-bit image, rounded to 8 bits, on the byte levels `k` in `f32` with the
/// same taps, in the other order: each output row is first the column taps over whole source
/// rows (contiguous, vectorised), then the per-column taps on that one row (RGB and RGBA pixels
/// as 4-lane vectors), then `round(clamp(v, 0, 255))`. Rows over both cores; it reads the
/// source once and writes each output byte once. The sum is the float path's up to `f32`
/// rounding, so the bytes equal the float path rounded to 8 bits except where the exact value
/// lies within that rounding of a half level, where either may round the other way: within
/// one level everywhere (tested).
pub fn resize8(
    img: &Image8,
    width: usize,
    height: usize,
    interp: Interpolation,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    resize8_with(img, width, height, interp, stop, cpu::isa())
}

/// [`resize8`] on the tier `isa` (the same bytes on every tier): with AVX-512 the 2-tap column
/// pass takes [`PermutePlan`] when the taps allow it.
fn resize8_with(
    img: &Image8,
    width: usize,
    height: usize,
    interp: Interpolation,
    stop: Stop<'_>,
    isa: cpu::Isa,
) -> Result<Image8, KernelError> {
    let ((sw, sh), cn) = (img.dims(), img.channels());
    check_size(sw, sh, cn, width, height)?;
    if (sw, sh) == (width, height) {
        return Ok(img.clone());
    }
    let (ax, ay) = axes(sw, sh, width, height, interp);
    let (src, srs, rs) = (img.data(), sw * cn, width * cn);
    let mut out = Fresh::new(width * height * cn);
    let plan = match isa.capped() {
        cpu::Isa::Avx512 => PermutePlan::new(&ax, cn, width),
        _ => None,
    };
    const BAND: usize = 8;
    out.par_chunks_mut(rs * BAND)
        .enumerate()
        .try_for_each_init(
            // Spare samples: the 4-lane pixel loads and stores of the last pixel, the 32-sample
            // windows and 16-sample blocks of a `PermutePlan`.
            || (vec![0f32; srs + 32], vec![0f32; rs + 16]),
            |(col, acc), (band, ochunk)| {
                stop.check()?;
                for (k, orow) in ochunk.chunks_exact_mut(rs).enumerate() {
                    let y = band * BAND + k;
                    let (ri, rw) = (
                        &ay.idx[y * ay.taps..(y + 1) * ay.taps],
                        &ay.w[y * ay.taps..(y + 1) * ay.taps],
                    );
                    isa.run(
                        #[inline(always)]
                        || {
                            if let (&[r0, r1], &[w0, w1]) = (ri, rw)
                                && w0 != 0.0
                                && w1 != 0.0
                            {
                                // Two row taps (bilinear): one pass, the same sum `w0 a + w1 b`
                                // as the general loop's `0 + w0 a + w1 b`.
                                let (a, b) = (&src[r0 * srs..][..srs], &src[r1 * srs..][..srs]);
                                for ((c, &a), &b) in col[..srs].iter_mut().zip(a).zip(b) {
                                    *c = w0 * f32::from(a) + w1 * f32::from(b);
                                }
                            } else {
                                col[..srs].fill(0.0);
                                for (&r, &w) in ri.iter().zip(rw) {
                                    if w == 0.0 {
                                        continue;
                                    }
                                    let row = &src[r * srs..(r + 1) * srs];
                                    for (a, &b) in col[..srs].iter_mut().zip(row) {
                                        *a += w * f32::from(b);
                                    }
                                }
                            }
                            match &plan {
                                // SAFETY: a plan is only made on the AVX-512 tier; `col` holds
                                // `srs + 32` samples and `acc` `rs + 16` (see `PermutePlan`).
                                #[cfg(target_arch = "x86_64")]
                                Some(p) => unsafe { p.run(col, acc) },
                                _ => h_pass8(col, cn, sw, &ax, acc),
                            }
                            for (o, &a) in orow.iter_mut().zip(acc.iter()) {
                                o.write(level_to_byte(a));
                            }
                        },
                    );
                }
                Ok::<(), KernelError>(())
            },
        )?;
    // SAFETY: the bands are whole rows of `rs` bytes, and every row was written whole (`acc`
    // holds `rs + 1` samples); a cancelled pass returned above.
    Image8::from_vec(width, height, cn, unsafe { out.assume_init() })
}

/// The per-column taps of [`resize8`] on one column-filtered row `col` (`n * cn` samples and
/// one spare) into `acc` (`m * cn` samples and one spare): 2-tap RGB / RGBA pixels as 4-lane
/// vectors (a load of 4 samples at a pixel reads the next pixel's first sample too, and the
/// store of 4 writes the next output's first sample before that output is written), the rest
/// as [`h_row`].
#[inline(always)]
fn h_pass8(col: &[f32], cn: usize, n: usize, ax: &Axis, acc: &mut [f32]) {
    assert!(ax.bound <= n && col.len() > n * cn && acc.len() > ax.idx.len() / ax.taps * cn);
    if ax.taps == 2 && (cn == 3 || cn == 4) {
        let it = ax.idx.chunks_exact(2).zip(ax.w.chunks_exact(2));
        for (x, (i, w)) in it.enumerate() {
            // In bounds: i[t] < n, so i[t] * cn + 4 <= n * cn + 1 <= col.len() (cn >= 3), and
            // x < m, so x * cn + 4 <= m * cn + 1 <= acc.len().
            let a: [f32; 4] = col[i[0] * cn..i[0] * cn + 4].try_into().unwrap();
            let b: [f32; 4] = col[i[1] * cn..i[1] * cn + 4].try_into().unwrap();
            let o: &mut [f32; 4] = (&mut acc[x * cn..x * cn + 4]).try_into().unwrap();
            for l in 0..4 {
                o[l] = w[0] * a[l] + w[1] * b[l];
            }
        }
    } else {
        let m = ax.idx.len() / ax.taps;
        h_row(&col[..n * cn], cn, n, ax, &mut acc[..m * cn]);
    }
}

/// The 2-tap column pass of [`resize8`] as permutes: output samples in blocks of 16, each
/// block's taps inside a window of 32 consecutive row samples starting at `base`, so a block
/// is two loads, two `vpermt2ps` (one per tap) and `w0 a + w1 b` (the same products and sum as
/// [`h_pass8`], so the same values). Made when every block's window fits (any upscale, and
/// downscales to about 0.6).
#[derive(Debug)]
struct PermutePlan {
    /// First row sample of each block's window.
    base: Vec<u32>,
    /// Window positions of the two taps of each block's 16 samples.
    idx: Vec<[[u8; 16]; 2]>,
    /// Weights of the two taps of each block's 16 samples (0 past the row's end).
    w: Vec<[[f32; 16]; 2]>,
}

impl PermutePlan {
    /// The plan of a 2-tap axis `ax` with `m` outputs of `cn` channels, or `None` when the taps
    /// are not 2 or a block's taps span more than 32 samples.
    fn new(ax: &Axis, cn: usize, m: usize) -> Option<Self> {
        if ax.taps != 2 {
            return None;
        }
        let n = m * cn;
        let blocks = n.div_ceil(16);
        let mut plan = Self {
            base: Vec::with_capacity(blocks),
            idx: Vec::with_capacity(blocks),
            w: Vec::with_capacity(blocks),
        };
        for b in 0..blocks {
            let samples = 16 * b..(16 * b + 16).min(n);
            let tap = |s: usize, t: usize| {
                (
                    ax.idx[2 * (s / cn) + t] * cn + s % cn,
                    ax.w[2 * (s / cn) + t],
                )
            };
            let base = samples
                .clone()
                .map(|s| tap(s, 0).0.min(tap(s, 1).0))
                .min()?;
            let (mut idx, mut w) = ([[0u8; 16]; 2], [[0f32; 16]; 2]);
            for (l, s) in samples.enumerate() {
                for t in 0..2 {
                    let (j, wt) = tap(s, t);
                    let rel = j - base;
                    if rel >= 32 {
                        return None;
                    }
                    (idx[t][l], w[t][l]) = (rel as u8, wt);
                }
            }
            plan.base.push(u32::try_from(base).ok()?);
            plan.idx.push(idx);
            plan.w.push(w);
        }
        Some(plan)
    }

    /// `acc[s] = w0 col[j0] + w1 col[j1]` for every output sample `s` (the blocks' padding
    /// samples too).
    ///
    /// # Safety
    /// The CPU must have the [`cpu::Isa::Avx512`] features; `col` must hold at least the row's
    /// samples and 32 more, `acc` every output sample and 16 more.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,popcnt,avx512f,avx512bw,avx512vl,avx512dq")]
    unsafe fn run(&self, col: &[f32], acc: &mut [f32]) {
        use std::arch::x86_64::*;
        assert!(acc.len() >= 16 * self.base.len());
        let it = self.base.iter().zip(&self.idx).zip(&self.w).enumerate();
        for (b, ((&base, idx), w)) in it {
            let base = base as usize;
            assert!(base + 32 <= col.len());
            // SAFETY: `base + 32 <= col.len()` and `16 b + 16 <= acc.len()` (asserted); the
            // index and weight arrays are 16 lanes each.
            unsafe {
                let lo = _mm512_loadu_ps(col.as_ptr().add(base));
                let hi = _mm512_loadu_ps(col.as_ptr().add(base + 16));
                let i0 = _mm512_cvtepu8_epi32(_mm_loadu_si128(idx[0].as_ptr().cast()));
                let i1 = _mm512_cvtepu8_epi32(_mm_loadu_si128(idx[1].as_ptr().cast()));
                let a = _mm512_permutex2var_ps(lo, i0, hi);
                let c = _mm512_permutex2var_ps(lo, i1, hi);
                let v = _mm512_add_ps(
                    _mm512_mul_ps(_mm512_loadu_ps(w[0].as_ptr()), a),
                    _mm512_mul_ps(_mm512_loadu_ps(w[1].as_ptr()), c),
                );
                _mm512_storeu_ps(acc.as_mut_ptr().add(16 * b), v);
            }
        }
    }
}

fn check_size(
    sw: usize,
    sh: usize,
    cn: usize,
    width: usize,
    height: usize,
) -> Result<(), KernelError> {
    if sw == 0 || sh == 0 {
        return Err(KernelError::invalid("image", "must not be empty"));
    }
    SIDE.check("width", width)?;
    SIDE.check("height", height)?;
    if width * height * cn > MAX_SAMPLES {
        return Err(KernelError::invalid(
            "width",
            format!("{width} x {height} x {cn} exceeds {MAX_SAMPLES} samples"),
        ));
    }
    Ok(())
}

/// The two passes of [`resize`] from samples `src` (`sw x sh x cn`) into `out`, each output row
/// accumulated in `f32` and stored by `store(out_row, f32_row)`.
#[allow(clippy::too_many_arguments)]
fn resize_into<S: Unit, O: Send>(
    src: &[S],
    (sw, sh, cn): (usize, usize, usize),
    out: &mut [O],
    width: usize,
    height: usize,
    interp: Interpolation,
    stop: Stop<'_>,
    store: impl Fn(&mut [O], &[f32]) + Sync,
) -> Result<(), KernelError> {
    let (ax, ay) = axes(sw, sh, width, height, interp);
    let rs = width * cn;
    let t = ay.taps;
    // Output rows go in bands of BAND rows; each band runs the horizontal pass over just the
    // source rows it reads (with a non-zero weight) into a per-worker scratch buffer, then the
    // vertical pass. The scratch stays cache-sized instead of a full intermediate image.
    const BAND: usize = 16;
    let isa = cpu::isa();
    out.par_chunks_mut(rs * BAND)
        .enumerate()
        .try_for_each_init(
            || (Vec::<f32>::new(), Vec::<bool>::new(), Vec::<f32>::new()),
            |(buf, need, acc), (band, ochunk)| {
                stop.check()?;
                let y0 = band * BAND;
                let y1 = (y0 + BAND).min(height);
                let idx = &ay.idx[y0 * t..y1 * t];
                let wts = &ay.w[y0 * t..y1 * t];
                let lo = *idx.iter().min().expect("band has rows");
                let hi = *idx.iter().max().expect("band has rows");
                let n = hi - lo + 1;
                need.clear();
                need.resize(n, false);
                for (&i, &w) in idx.iter().zip(wts) {
                    if w != 0.0 {
                        need[i - lo] = true;
                    }
                }
                if buf.len() < n * rs {
                    buf.resize(n * rs, 0.0);
                }
                for (k, &nk) in need.iter().enumerate() {
                    if nk {
                        let r = lo + k;
                        isa.run(
                            #[inline(always)]
                            || {
                                h_row(
                                    &src[r * sw * cn..(r + 1) * sw * cn],
                                    cn,
                                    sw,
                                    &ax,
                                    &mut buf[k * rs..(k + 1) * rs],
                                )
                            },
                        );
                    }
                }
                let rows = ochunk.chunks_exact_mut(rs);
                for (o, (ri, rw)) in rows.zip(idx.chunks_exact(t).zip(wts.chunks_exact(t))) {
                    acc.clear();
                    acc.resize(rs, 0.0);
                    for (&i, &w) in ri.iter().zip(rw) {
                        if w == 0.0 {
                            continue;
                        }
                        let b = &buf[(i - lo) * rs..(i - lo + 1) * rs];
                        isa.run(
                            #[inline(always)]
                            || {
                                for (a, b) in acc.iter_mut().zip(b) {
                                    *a += w * b;
                                }
                            },
                        );
                    }
                    store(o, acc);
                }
                Ok::<(), KernelError>(())
            },
        )?;
    Ok(())
}

/// Slow, obviously-right references evaluated pixel by pixel in f64.
#[cfg(test)]
pub(crate) mod reference {
    use super::Interpolation;
    use crate::kernels::Image;

    fn clamp(i: f64, n: usize) -> usize {
        i.clamp(0.0, (n - 1) as f64) as usize
    }

    fn keys(t: f64) -> f64 {
        let a = -0.75;
        let t = t.abs();
        if t <= 1.0 {
            ((a + 2.0) * t - (a + 3.0)) * t * t + 1.0
        } else if t < 2.0 {
            ((a * t - 5.0 * a) * t + 8.0 * a) * t - 4.0 * a
        } else {
            0.0
        }
    }

    /// Length of `[a0, a1) ∩ [b0, b1)`.
    fn overlap(a0: f64, a1: f64, b0: f64, b1: f64) -> f64 {
        (a1.min(b1) - a0.max(b0)).max(0.0)
    }

    /// Nearest, bilinear, bicubic and area (shrinking only) by their definitions.
    pub fn resize(img: &Image, dw: usize, dh: usize, interp: Interpolation) -> Image {
        let (sw, sh) = (img.width(), img.height());
        let (kx, ky) = (sw as f64 / dw as f64, sh as f64 / dh as f64);
        Image::from_fn(dw, dh, img.channels(), |x, y, c| {
            let px = |i: f64, j: f64| img.get(clamp(i, sw), clamp(j, sh), c) as f64;
            let (fx, fy) = ((x as f64 + 0.5) * kx - 0.5, (y as f64 + 0.5) * ky - 0.5);
            let v = match interp {
                Interpolation::Nearest => px((x as f64 * kx).floor(), (y as f64 * ky).floor()),
                Interpolation::Bilinear => {
                    let (x0, y0) = (fx.floor(), fy.floor());
                    let (ax, ay) = (fx - x0, fy - y0);
                    // Outside [0, n-1] the coordinate clamps to the edge sample.
                    let (ax, ay) = (
                        if fx < 0.0 || fx >= (sw - 1) as f64 {
                            0.0
                        } else {
                            ax
                        },
                        if fy < 0.0 || fy >= (sh - 1) as f64 {
                            0.0
                        } else {
                            ay
                        },
                    );
                    let (x0, y0) = (
                        x0.clamp(0.0, (sw - 1) as f64),
                        y0.clamp(0.0, (sh - 1) as f64),
                    );
                    (1.0 - ay) * ((1.0 - ax) * px(x0, y0) + ax * px(x0 + 1.0, y0))
                        + ay * ((1.0 - ax) * px(x0, y0 + 1.0) + ax * px(x0 + 1.0, y0 + 1.0))
                }
                Interpolation::Bicubic => {
                    let (x0, y0) = (fx.floor(), fy.floor());
                    let mut s = 0.0;
                    for j in -1..=2 {
                        for i in -1..=2 {
                            let (xi, yj) = (x0 + i as f64, y0 + j as f64);
                            s += keys(fx - xi) * keys(fy - yj) * px(xi, yj);
                        }
                    }
                    s
                }
                Interpolation::Area => {
                    // Mean over the footprint, clipped to the image.
                    let (x0, x1) = (x as f64 * kx, ((x + 1) as f64 * kx).min(sw as f64));
                    let (y0, y1) = (y as f64 * ky, ((y + 1) as f64 * ky).min(sh as f64));
                    let mut s = 0.0;
                    for j in 0..sh {
                        for i in 0..sw {
                            let a = overlap(x0, x1, i as f64, i as f64 + 1.0)
                                * overlap(y0, y1, j as f64, j as f64 + 1.0);
                            s += a * img.get(i, j, c) as f64;
                        }
                    }
                    s / ((x1 - x0) * (y1 - y0))
                }
            };
            v as f32
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::noise;
    use proptest::prelude::*;

    fn max_diff(a: &Image, b: &Image) -> f32 {
        assert_eq!((a.dims(), a.channels()), (b.dims(), b.channels()));
        a.data()
            .iter()
            .zip(b.data())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    const ALL: [Interpolation; 4] = [
        Interpolation::Nearest,
        Interpolation::Bilinear,
        Interpolation::Bicubic,
        Interpolation::Area,
    ];

    #[test]
    fn resize8_is_the_float_path_rounded_but_at_halves() {
        let mut x = 21u32;
        for (sw, sh, cn) in [(1, 1, 1), (13, 9, 3), (37, 23, 4), (64, 5, 1), (7, 40, 2)] {
            let data = (0..sw * sh * cn)
                .map(|_| {
                    x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    (x >> 24) as u8
                })
                .collect();
            let img = Image8::from_vec(sw, sh, cn, data).unwrap();
            for &(w, h) in &[
                (26, 18),
                (5, 4),
                (1, 1),
                (40, 31),
                (sw, sh),
                (3 * sw / 4 + 1, sh),
            ] {
                for interp in ALL {
                    let got = resize8(&img, w, h, interp, Stop::never()).unwrap();
                    for isa in cpu::available() {
                        let other = resize8_with(&img, w, h, interp, Stop::never(), isa).unwrap();
                        assert_eq!(other, got, "{interp:?} {sw}x{sh}x{cn} -> {w}x{h} {isa:?}");
                    }
                    let want = resize(&img.to_f32(), w, h, interp, Stop::never()).unwrap();
                    let rounded = Image8::from_f32_rounded(&want);
                    assert_eq!((got.dims(), got.channels()), ((w, h), cn));
                    for ((&g, &r), &v) in got.data().iter().zip(rounded.data()).zip(want.data()) {
                        if g != r {
                            // Only where the exact value is (within rounding) a half level.
                            let t = v.clamp(0.0, 1.0) * 255.0;
                            assert!(
                                g.abs_diff(r) == 1 && (t - t.floor() - 0.5).abs() < 1e-3,
                                "{interp:?} {sw}x{sh}x{cn} -> {w}x{h}: {g} vs {v}"
                            );
                        }
                    }
                }
            }
        }
        let img = Image8::filled(2, 2, 1, 0);
        assert!(resize8(&img, 0, 2, Interpolation::Bilinear, Stop::never()).is_err());
    }

    #[test]
    fn matches_reference() {
        let img = noise(13, 9, 2, 3);
        for &(w, h) in &[(26, 18), (5, 4), (7, 9), (13, 3), (1, 1), (40, 31), (6, 3)] {
            for interp in ALL {
                if interp == Interpolation::Area && (w > 13 || h > 9) {
                    continue;
                }
                let got = resize(&img, w, h, interp, Stop::never()).unwrap();
                let d = max_diff(&got, &reference::resize(&img, w, h, interp));
                assert!(d < 1e-5, "{interp:?} {w}x{h}: {d}");
            }
        }
    }

    #[test]
    fn area_upscale_uses_opencv_rule() {
        // Growing 2 -> 4 with INTER_AREA: cv2 gives [a, a, b, b] (not a linear ramp).
        let img = Image::from_vec(2, 1, 1, vec![0.0, 1.0]).unwrap();
        let out = resize(&img, 4, 1, Interpolation::Area, Stop::never()).unwrap();
        assert_eq!(out.data(), &[0.0, 0.0, 1.0, 1.0]);
    }

    #[test]
    fn validates() {
        let img = noise(4, 4, 1, 1);
        let field = |r: Result<Image, KernelError>| match r {
            Err(KernelError::Invalid { field, .. }) => field.to_string(),
            other => panic!("{other:?}"),
        };
        assert_eq!(
            field(resize(&img, 0, 4, Interpolation::Nearest, Stop::never())),
            "width"
        );
        assert_eq!(
            field(resize(
                &img,
                4,
                1 << 17,
                Interpolation::Nearest,
                Stop::never()
            )),
            "height"
        );
        assert_eq!(
            field(resize(
                &Image::zeros(0, 0, 1),
                4,
                4,
                Interpolation::Area,
                Stop::never()
            )),
            "image"
        );
        let flag = std::sync::atomic::AtomicBool::new(true);
        assert_eq!(
            resize(&img, 9, 9, Interpolation::Bilinear, Stop::new(&flag)),
            Err(KernelError::Cancelled)
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Constants stay constant (weights sum to one) and interpolating methods without
        /// overshoot stay within the input range.
        #[test]
        fn constant_and_range(sw in 1usize..20, sh in 1usize..20, dw in 1usize..40, dh in 1usize..40,
                              k in 0usize..4, seed in any::<u64>()) {
            let interp = ALL[k];
            let c = resize(&Image::filled(sw, sh, 1, 0.375), dw, dh, interp, Stop::never()).unwrap();
            prop_assert!(c.data().iter().all(|v| (v - 0.375).abs() < 1e-5));
            if interp != Interpolation::Bicubic {
                let img = noise(sw, sh, 3, seed);
                let (lo, hi) = img.min_max();
                let out = resize(&img, dw, dh, interp, Stop::never()).unwrap();
                prop_assert!(out.data().iter().all(|&v| v >= lo - 1e-5 && v <= hi + 1e-5));
            }
        }
    }
}
