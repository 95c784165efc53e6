//! The `fast` dense method: Dense Inverse Search (DIS; Kroeger, Timofte, Dai & Van Gool,
//! "Fast optical flow using dense inverse search", ECCV 2016).
//!
//! Frames are gray planes in 8-bit units (value x 255). A Gaussian pyramid (ratio 0.5, from
//! [`super::pyramid::pyramid`]) is processed from the coarsest level `L` down to the finest
//! level `finest_level` (0 = full resolution); the flow of the finest processed level is
//! resized to the full size at the end (bilinear, vectors scaled by the size ratio). At each
//! level, with `I0, I1` the level's frames and `U` the flow resized from the coarser level
//! (zero at the coarsest):
//!
//! 1. **Patch inverse search.** Square patches `P` of side `patch_size` with their top-left
//!    corners on a grid of step `patch_stride` (the last row/column of the grid is the last one
//!    that fits). Each patch finds a translation `d` minimising the mean-normalised SSD
//!    `E(d) = sum_{x in P} (r(x) - mean_P r)^2`, `r(x) = I1(x + d) - I0(x)` (bilinear `I1`,
//!    replicated border, the patch kept overlapping the image), by inverse-compositional
//!    Gauss-Newton: the template gradient `g = grad I0` (5-point stencil) gives the constant
//!    centred Hessian `H = sum (g - g_bar)(g - g_bar)^T + ridge I` and the step
//!    `d <- d - H^-1 sum (g - g_bar) r(x)`; it stops when `E` stops decreasing (the last
//!    non-improving step is undone) or after a step shorter than 0.02 pixel. A patch starts
//!    from `U` at its centre; two sweeps over the grid (raster order, then reversed) each
//!    first try the neighbours' current vectors (left/up, then right/down) and keep the one of
//!    lowest `E` (spatial propagation), then descend. A result more than `patch_size` pixels
//!    away from its start is discarded. Patch rows are split into 4 fixed stripes searched
//!    in parallel (propagation does not cross stripes; the result does not depend on the
//!    number of threads).
//! 2. **Densification.** Each pixel's flow is the weighted mean of the vectors `d_P` of the
//!    patches covering it, with weights `1 / max(1, |I1(x + d_P) - I0(x)|)`.
//! 3. **Variational refinement** of the dense flow `W` (Brox-style, as in the paper): with
//!    `I1` warped by `W` (bilinear), `I_z = I1w - I0`, derivatives of the frame mean
//!    `(I0 + I1w) / 2` and of `I_z` (5-point stencil), minimise over the increment `dW`
//!    `delta Psi(|I_z + grad I . dW|^2 / (|grad I|^2 + zeta^2))
//!     + gamma Psi(sum_{c=x,y} |I_zc + grad I_c . dW|^2 / (|grad I_c|^2 + zeta^2))
//!     + alpha Psi(|grad (W + dW)|^2)`, `Psi(s) = sqrt(s + eps^2)`,
//!    by `refine_iterations` lagged-diffusivity fixed-point iterations (forward differences for
//!    the flow gradient, no smoothness pair across the image border), each solved by
//!    `sor_iterations` red-black SOR sweeps (`omega` 1.6). `zeta = 0.1`, `eps = 0.001`.
//!
//! The defaults are DIS's published "medium" operating point: patch 8, stride 3, finest level
//! 1, `alpha, gamma, delta = 20, 10, 5`, 5 refinement iterations of 5 SOR sweeps.

use rayon::prelude::*;

use super::pyramid::{bilinear, gradient, pyramid, resize_flow, warp_plane};
use crate::kernels::cpu::{Isa, isa};
use crate::kernels::disjoint::DisjointPtr;
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};

/// Accepted `patch_size` of [`DisParams`].
pub const PATCH_SIZE: Range = Range::int(4, 32);
/// Accepted `patch_stride` of [`DisParams`].
pub const PATCH_STRIDE: Range = Range::int(1, 32);
/// Accepted `finest_level` of [`DisParams`].
pub const FINEST_LEVEL: Range = Range::int(0, 6);
/// Accepted `iterations` of [`DisParams`].
pub const ITERATIONS: Range = Range::int(1, 200);
/// Accepted `refine_iterations` of [`DisParams`].
pub const REFINE_ITERATIONS: Range = Range::int(0, 50);
/// Accepted `sor_iterations` of [`DisParams`].
pub const SOR_ITERATIONS: Range = Range::int(1, 50);
/// Accepted `alpha`, `gamma` and `delta` of [`DisParams`].
pub const WEIGHT: Range = Range::closed(0.0, 1e4);

/// A patch's Gauss-Newton descent stops after a step shorter than this (pixels of the level).
const STEP_EPS: f32 = 0.02;
/// Fixed stripes of patch rows searched in parallel.
const STRIPES: usize = 4;
/// Ridge added to the patch Hessian, per patch pixel (8-bit units squared per pixel squared).
const RIDGE_PER_PIXEL: f32 = 0.01;
/// Regularisation `zeta` of the gradient normalisation of the refinement's data terms.
const ZETA: f32 = 0.1;
/// `eps` of the refinement's penaliser `sqrt(s + eps^2)`.
const EPS: f32 = 0.001;
/// SOR relaxation factor of the refinement.
const OMEGA: f32 = 1.6;
/// Fewest pixels of a parallel task of the per-pixel passes (smaller levels run as one task).
const MIN_TASK_PIXELS: usize = 4096;

/// Levels of fewer pixels run the refinement's per-iteration passes on the calling thread:
/// each parallel pass hands work to the pool and waits for it, which costs more than such a
/// level's work (the result does not depend on it).
const SERIAL_PIXELS: usize = 2 * MIN_TASK_PIXELS;

/// Fewest rows of `w` pixels per parallel task.
fn min_rows(w: usize) -> usize {
    MIN_TASK_PIXELS.div_ceil(w.max(1))
}

/// Settings of the DIS (`fast`) method. The defaults are DIS's "medium" preset.
#[derive(Clone, Debug, PartialEq)]
pub struct DisParams {
    /// Side of the square patches, pixels of the level.
    pub patch_size: usize,
    /// Step of the patch grid (patch_size - stride = overlap), pixels of the level.
    pub patch_stride: usize,
    /// Finest pyramid level processed (0 = full resolution; 1 = half, then upsampled).
    pub finest_level: usize,
    /// Gauss-Newton iterations per patch, split over the two sweeps.
    pub iterations: usize,
    /// Fixed-point iterations of the variational refinement (0 disables it).
    pub refine_iterations: usize,
    /// Red-black SOR sweeps per fixed-point iteration.
    pub sor_iterations: usize,
    /// Smoothness weight of the refinement.
    pub alpha: f32,
    /// Gradient-constancy weight of the refinement.
    pub gamma: f32,
    /// Brightness-constancy weight of the refinement.
    pub delta: f32,
}

impl Default for DisParams {
    fn default() -> Self {
        Self {
            patch_size: 8,
            patch_stride: 3,
            finest_level: 1,
            iterations: 25,
            refine_iterations: 5,
            sor_iterations: 5,
            alpha: 20.0,
            gamma: 10.0,
            delta: 5.0,
        }
    }
}

impl DisParams {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), KernelError> {
        PATCH_SIZE.check("patch_size", self.patch_size)?;
        PATCH_STRIDE.check("patch_stride", self.patch_stride)?;
        if self.patch_stride > self.patch_size {
            return Err(KernelError::invalid(
                "patch_stride",
                format!("must be at most patch_size ({})", self.patch_size),
            ));
        }
        FINEST_LEVEL.check("finest_level", self.finest_level)?;
        ITERATIONS.check("iterations", self.iterations)?;
        REFINE_ITERATIONS.check("refine_iterations", self.refine_iterations)?;
        SOR_ITERATIONS.check("sor_iterations", self.sor_iterations)?;
        WEIGHT.check("alpha", self.alpha)?;
        WEIGHT.check("gamma", self.gamma)?;
        WEIGHT.check("delta", self.delta)?;
        Ok(())
    }
}

/// Coarsest level for a `w x h` frame: DIS's rule, about `4 patch_size` pixels on the long
/// side and at least one patch on the short one, never finer than `finest`.
fn coarsest_level(w: usize, h: usize, patch: usize, finest: usize) -> usize {
    let long = (w.max(h) as f32 / (4.0 * patch as f32)).log2() + 0.5;
    let short = (w.min(h) as f32 / patch as f32).log2();
    let c = long.floor().min(short.floor()).max(0.0) as usize;
    c.max(finest)
}

/// DIS flow from `g1` to `g2` (gray, 8-bit units): `(u, v)` at full size.
pub(crate) fn dis_flow(
    g1: &Image,
    g2: &Image,
    p: &DisParams,
    stop: Stop<'_>,
) -> Result<(Image, Image), KernelError> {
    p.validate()?;
    dis_levels(g1, g2, p, stop)
}

/// [`dis_flow`] once the parameters are checked.
fn dis_levels(
    g1: &Image,
    g2: &Image,
    p: &DisParams,
    stop: Stop<'_>,
) -> Result<(Image, Image), KernelError> {
    let (w0, h0) = g1.dims();
    // Frames smaller than a patch: patches as large as the frame.
    let small = p.patch_size.min(w0).min(h0);
    let clamped;
    let p = if small < p.patch_size {
        clamped = DisParams {
            patch_size: small,
            patch_stride: p.patch_stride.min(small),
            ..p.clone()
        };
        &clamped
    } else {
        p
    };
    let coarsest = coarsest_level(w0, h0, p.patch_size, p.finest_level);
    // Levels whose short side still holds a patch.
    let (pyr1, pyr2) = rayon::join(
        || pyramid(g1, 0.5, coarsest + 1, p.patch_size),
        || pyramid(g2, 0.5, coarsest + 1, p.patch_size),
    );
    let levels = pyr1.len().min(pyr2.len());
    let finest = p.finest_level.min(levels - 1);
    let top = levels - 1;
    let mut u = Image::zeros(pyr1[top].width(), pyr1[top].height(), 1);
    let mut v = u.clone();
    for l in (finest..=top).rev() {
        stop.check()?;
        let (i0, i1) = (&pyr1[l], &pyr2[l]);
        let (w, h) = i0.dims();
        if u.dims() != (w, h) {
            (u, v) = resize_flow(&u, &v, w, h);
        }
        let sparse = inverse_search(i0, i1, &u, &v, p);
        (u, v) = densify(i0, i1, &sparse, p);
        if p.refine_iterations > 0 {
            stop.check()?;
            refine(i0, i1, &mut u, &mut v, p);
        }
    }
    if u.dims() != (w0, h0) {
        (u, v) = resize_flow(&u, &v, w0, h0);
    }
    Ok((u, v))
}

/// The patch grid of one level: `n` patch corners per axis at `k * stride` (the last one moved
/// to `len - patch`).
#[derive(Clone, Copy, Debug)]
struct Grid {
    nx: usize,
    ny: usize,
    stride: usize,
    patch: usize,
    w: usize,
    h: usize,
}

impl Grid {
    fn new(w: usize, h: usize, patch: usize, stride: usize) -> Self {
        let n = |len: usize| {
            if len <= patch {
                1
            } else {
                (len - patch).div_ceil(stride) + 1
            }
        };
        Self {
            nx: n(w),
            ny: n(h),
            stride,
            patch,
            w,
            h,
        }
    }

    /// Top-left corner coordinate of patch `k` along an axis of length `len`.
    #[inline]
    fn corner(&self, k: usize, len: usize) -> usize {
        (k * self.stride).min(len.saturating_sub(self.patch))
    }

    /// Range of patch indices along an axis whose patches cover coordinate `c`.
    #[inline]
    fn covering(&self, c: usize, n: usize, len: usize) -> (usize, usize) {
        let lo = (c + 1).saturating_sub(self.patch).div_ceil(self.stride);
        let mut hi = (c / self.stride).min(n - 1);
        // The moved last patch covers the tail.
        if self.corner(n - 1, len) <= c {
            hi = n - 1;
        }
        (lo.min(hi), hi)
    }
}

/// Frame 2 of a level padded by `pad` replicated pixels on every side, so that a patch kept
/// overlapping the image can be sampled without bounds logic.
struct Padded {
    data: Vec<f32>,
    stride: usize,
    pad: usize,
}

impl Padded {
    fn new(img: &Image, pad: usize) -> Self {
        let (w, h) = img.dims();
        let stride = w + 2 * pad;
        let mut data = vec![0.0f32; stride * (h + 2 * pad)];
        data.par_chunks_mut(stride)
            .enumerate()
            .for_each(|(y, row)| {
                let sy = (y as isize - pad as isize).clamp(0, h as isize - 1) as usize;
                let src = img.row(sy);
                row[..pad].fill(src[0]);
                row[pad..pad + w].copy_from_slice(src);
                row[pad + w..].fill(src[w - 1]);
            });
        Self { data, stride, pad }
    }
}

/// Per-patch constants: the inverse centred Hessian `(h11, h12, h22)`, the gradient sums.
#[derive(Clone, Copy, Default)]
struct PatchConst {
    inv: [f32; 3],
    gsum: [f32; 2],
}

/// Everything the patch search of one level reads.
struct SearchLevel<'a> {
    i0: &'a [f32],
    gx: &'a [f32],
    gy: &'a [f32],
    i1: Padded,
    grid: Grid,
    /// 8-pixel patches are evaluated by [`SearchLevel::eval8_avx2`] (the CPU has AVX2 and the
    /// search runs on that tier or a wider one).
    wide: bool,
}

/// Whether tier `t` runs the explicit AVX2 paths of the patch search and densification.
#[inline(always)]
fn wide(t: Isa) -> bool {
    cfg!(target_arch = "x86_64") && t.capped() >= Isa::Avx2
}

impl SearchLevel<'_> {
    /// Mean-normalised SSD of the patch with corner `(px, py)` displaced by `d`, and (when
    /// `grad`) the centred descent vector `sum (g - g_bar) r`. `N` is the patch side when it is
    /// known at compile time (8, DIS's patch: one 8-lane vector per patch row, sums kept per
    /// column and added at the end), 0 for a runtime side (sums in raster order).
    #[inline(always)]
    fn eval<const N: usize>(
        &self,
        px: usize,
        py: usize,
        d: [f32; 2],
        gsum: [f32; 2],
        grad: bool,
    ) -> (f32, f32, f32) {
        #[cfg(target_arch = "x86_64")]
        if N == 8 && self.wide {
            // SAFETY: `wide` is set only when the CPU has AVX2 and FMA.
            return unsafe { self.eval8_avx2(px, py, d, gsum, grad) };
        }
        let ps = if N == 0 { self.grid.patch } else { N };
        let w = self.grid.w;
        let ([w00, w01, w10, w11], ix, iy) = self.sample_at(ps, px, py, d);
        let s1 = self.i1.stride;
        let d1 = &self.i1.data;
        let (sd, sdd, sx, sy) = if N == 0 {
            let (mut sd, mut sdd, mut sx, mut sy) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
            for r in 0..ps {
                let a = &d1[(iy + r) * s1 + ix..][..ps + 1];
                let b = &d1[(iy + r + 1) * s1 + ix..][..ps + 1];
                let o = (py + r) * w + px;
                let t = &self.i0[o..o + ps];
                if grad {
                    let gxr = &self.gx[o..o + ps];
                    let gyr = &self.gy[o..o + ps];
                    for c in 0..ps {
                        let diff = w00 * a[c] + w01 * a[c + 1] + w10 * b[c] + w11 * b[c + 1] - t[c];
                        sd += diff;
                        sdd += diff * diff;
                        sx += diff * gxr[c];
                        sy += diff * gyr[c];
                    }
                } else {
                    for c in 0..ps {
                        let diff = w00 * a[c] + w01 * a[c + 1] + w10 * b[c] + w11 * b[c + 1] - t[c];
                        sd += diff;
                        sdd += diff * diff;
                    }
                }
            }
            (sd, sdd, sx, sy)
        } else {
            let (mut sd, mut sdd, mut sx, mut sy) =
                ([0.0f32; N], [0.0f32; N], [0.0f32; N], [0.0f32; N]);
            for r in 0..N {
                let a = &d1[(iy + r) * s1 + ix..][..N + 1];
                let b = &d1[(iy + r + 1) * s1 + ix..][..N + 1];
                let o = (py + r) * w + px;
                let t = &self.i0[o..o + N];
                let mut diff = [0.0f32; N];
                for c in 0..N {
                    diff[c] = w00 * a[c] + w01 * a[c + 1] + w10 * b[c] + w11 * b[c + 1] - t[c];
                    sd[c] += diff[c];
                    sdd[c] += diff[c] * diff[c];
                }
                if grad {
                    let gxr = &self.gx[o..o + N];
                    let gyr = &self.gy[o..o + N];
                    for c in 0..N {
                        sx[c] += diff[c] * gxr[c];
                        sy[c] += diff[c] * gyr[c];
                    }
                }
            }
            let total = |v: [f32; N]| v.iter().sum::<f32>();
            (total(sd), total(sdd), total(sx), total(sy))
        };
        centred(ps, sd, sdd, sx, sy, gsum)
    }

    /// Where the patch with corner `(px, py)` of side `ps` displaced by `d` samples the padded
    /// frame 2: the bilinear weights `w00, w01, w10, w11` and the top-left sample `(ix, iy)`.
    #[inline(always)]
    fn sample_at(&self, ps: usize, px: usize, py: usize, d: [f32; 2]) -> ([f32; 4], usize, usize) {
        let (w, h) = (self.grid.w, self.grid.h);
        // Keep the displaced patch overlapping the image by at least one pixel.
        let x = (px as f32 + d[0]).clamp(1.0 - ps as f32, (w - 1) as f32);
        let y = (py as f32 + d[1]).clamp(1.0 - ps as f32, (h - 1) as f32);
        let (xf, yf) = (x.floor(), y.floor());
        let (fx, fy) = (x - xf, y - yf);
        let w00 = (1.0 - fx) * (1.0 - fy);
        let w01 = fx * (1.0 - fy);
        let w10 = (1.0 - fx) * fy;
        let w11 = fx * fy;
        let pad = self.i1.pad as isize;
        let ix = (xf as isize + pad) as usize;
        let iy = (yf as isize + pad) as usize;
        ([w00, w01, w10, w11], ix, iy)
    }

    /// [`SearchLevel::eval`] of an 8-pixel patch with AVX2: one 8-lane vector per patch row,
    /// the same per-lane operations (products and sums in the same order, no fused
    /// multiply-add) and the column sums added in column order, so the result is bit-identical
    /// to the portable path's.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,popcnt")]
    unsafe fn eval8_avx2(
        &self,
        px: usize,
        py: usize,
        d: [f32; 2],
        gsum: [f32; 2],
        grad: bool,
    ) -> (f32, f32, f32) {
        use std::arch::x86_64::*;
        let w = self.grid.w;
        let ([w00, w01, w10, w11], ix, iy) = self.sample_at(8, px, py, d);
        let s1 = self.i1.stride;
        let d1 = &self.i1.data;
        let (k00, k01) = (_mm256_set1_ps(w00), _mm256_set1_ps(w01));
        let (k10, k11) = (_mm256_set1_ps(w10), _mm256_set1_ps(w11));
        let z = _mm256_setzero_ps();
        let (mut sd, mut sdd, mut sx, mut sy) = (z, z, z, z);
        for r in 0..8 {
            let a = &d1[(iy + r) * s1 + ix..][..9];
            let b = &d1[(iy + r + 1) * s1 + ix..][..9];
            let o = (py + r) * w + px;
            let t = &self.i0[o..o + 8];
            // SAFETY: each load reads 8 floats of a slice holding at least `offset + 8`.
            unsafe {
                let s = _mm256_add_ps(
                    _mm256_add_ps(
                        _mm256_add_ps(
                            _mm256_mul_ps(k00, _mm256_loadu_ps(a.as_ptr())),
                            _mm256_mul_ps(k01, _mm256_loadu_ps(a.as_ptr().add(1))),
                        ),
                        _mm256_mul_ps(k10, _mm256_loadu_ps(b.as_ptr())),
                    ),
                    _mm256_mul_ps(k11, _mm256_loadu_ps(b.as_ptr().add(1))),
                );
                let diff = _mm256_sub_ps(s, _mm256_loadu_ps(t.as_ptr()));
                sd = _mm256_add_ps(sd, diff);
                sdd = _mm256_add_ps(sdd, _mm256_mul_ps(diff, diff));
                if grad {
                    let gx = &self.gx[o..o + 8];
                    let gy = &self.gy[o..o + 8];
                    sx = _mm256_add_ps(sx, _mm256_mul_ps(diff, _mm256_loadu_ps(gx.as_ptr())));
                    sy = _mm256_add_ps(sy, _mm256_mul_ps(diff, _mm256_loadu_ps(gy.as_ptr())));
                }
            }
        }
        // Transpose so that vector `c` holds column c's (sd, sdd, sx, sy), then add the
        // columns in order 0..8 (the portable path's sum of each column array).
        let ab_lo = _mm256_unpacklo_ps(sd, sdd);
        let ab_hi = _mm256_unpackhi_ps(sd, sdd);
        let cd_lo = _mm256_unpacklo_ps(sx, sy);
        let cd_hi = _mm256_unpackhi_ps(sx, sy);
        let c04 = _mm256_shuffle_ps::<0x44>(ab_lo, cd_lo);
        let c15 = _mm256_shuffle_ps::<0xEE>(ab_lo, cd_lo);
        let c26 = _mm256_shuffle_ps::<0x44>(ab_hi, cd_hi);
        let c37 = _mm256_shuffle_ps::<0xEE>(ab_hi, cd_hi);
        let mut acc = _mm256_castps256_ps128(c04);
        acc = _mm_add_ps(acc, _mm256_castps256_ps128(c15));
        acc = _mm_add_ps(acc, _mm256_castps256_ps128(c26));
        acc = _mm_add_ps(acc, _mm256_castps256_ps128(c37));
        acc = _mm_add_ps(acc, _mm256_extractf128_ps::<1>(c04));
        acc = _mm_add_ps(acc, _mm256_extractf128_ps::<1>(c15));
        acc = _mm_add_ps(acc, _mm256_extractf128_ps::<1>(c26));
        acc = _mm_add_ps(acc, _mm256_extractf128_ps::<1>(c37));
        let mut out = [0.0f32; 4];
        // SAFETY: `out` holds 4 floats.
        unsafe { _mm_storeu_ps(out.as_mut_ptr(), acc) };
        let [sd, sdd, sx, sy] = out;
        centred(8, sd, sdd, sx, sy, gsum)
    }

    /// The patch's Hessian inverse and gradient sums (module doc, 1).
    fn constants(&self, px: usize, py: usize) -> PatchConst {
        let ps = self.grid.patch;
        let w = self.grid.w;
        let (mut xx, mut xy, mut yy, mut sx, mut sy) = (0.0f32, 0.0f32, 0.0f32, 0.0f32, 0.0f32);
        for r in 0..ps {
            let o = (py + r) * w + px;
            for (&a, &b) in self.gx[o..o + ps].iter().zip(&self.gy[o..o + ps]) {
                xx += a * a;
                xy += a * b;
                yy += b * b;
                sx += a;
                sy += b;
            }
        }
        let n = (ps * ps) as f32;
        let ridge = RIDGE_PER_PIXEL * n;
        let a = xx - sx * sx / n + ridge;
        let b = xy - sx * sy / n;
        let c = yy - sy * sy / n + ridge;
        let det = (a * c - b * b).max(1e-12);
        PatchConst {
            inv: [c / det, -b / det, a / det],
            gsum: [sx, sy],
        }
    }
}

/// `(E, b_x, b_y)` of a patch of side `ps` from its sums `sum r`, `sum r^2`, `sum r g_x`,
/// `sum r g_y` and the gradient sums: `E = sum r^2 - (sum r)^2 / n`, `b = sum r g - mean_r sum g`.
#[inline(always)]
fn centred(ps: usize, sd: f32, sdd: f32, sx: f32, sy: f32, gsum: [f32; 2]) -> (f32, f32, f32) {
    let n = (ps * ps) as f32;
    let mean = sd / n;
    (sdd - sd * mean, sx - mean * gsum[0], sy - mean * gsum[1])
}

/// What the patch search of one stripe reads.
struct Stripe<'a> {
    lvl: &'a SearchLevel<'a>,
    consts: &'a [PatchConst],
    ud: &'a [f32],
    vd: &'a [f32],
    p: &'a DisParams,
}

impl Stripe<'_> {
    /// Searches the patch rows `ky0..` of the stripe `sf` (module doc, 1): two sweeps, each with
    /// spatial propagation inside the stripe, then Gauss-Newton descent. `N` as in
    /// [`SearchLevel::eval`].
    #[inline(always)]
    fn search<const N: usize>(&self, ky0: usize, sf: &mut [[f32; 2]]) {
        let (lvl, consts, ud, vd, p) = (self.lvl, self.consts, self.ud, self.vd, self.p);
        let grid = lvl.grid;
        let (w, h, nx) = (grid.w, grid.h, grid.nx);
        let per_sweep = [p.iterations.div_ceil(2), (p.iterations / 2).max(1)];
        let half = p.patch_size / 2;
        let rows = sf.len() / nx;
        let eps2 = STEP_EPS * STEP_EPS;
        for (sweep, &iters) in per_sweep.iter().enumerate() {
            let forward = sweep == 0;
            for rr in 0..rows {
                let r = if forward { rr } else { rows - 1 - rr };
                let py = grid.corner(ky0 + r, h);
                for cc in 0..nx {
                    let kx = if forward { cc } else { nx - 1 - cc };
                    let px = grid.corner(kx, w);
                    let k = r * nx + kx;
                    let pc = consts[(ky0 + r) * nx + kx];
                    if forward {
                        let cx = (px + half).min(w - 1);
                        let cy = (py + half).min(h - 1);
                        sf[k] = [ud[cy * w + cx], vd[cy * w + cx]];
                    }
                    // Candidates are evaluated with the descent vector, so the winner's
                    // evaluation is the first Gauss-Newton step's (the same numbers).
                    let mut best = sf[k];
                    let mut best_r = lvl.eval::<N>(px, py, best, pc.gsum, true);
                    // Spatial propagation from the neighbours already visited in this sweep.
                    let mut cands = [None, None];
                    if forward {
                        if cc > 0 {
                            cands[0] = Some(sf[k - 1]);
                        }
                        if rr > 0 {
                            cands[1] = Some(sf[k - nx]);
                        }
                    } else {
                        if cc > 0 {
                            cands[0] = Some(sf[k + 1]);
                        }
                        if rr > 0 {
                            cands[1] = Some(sf[k + nx]);
                        }
                    }
                    for c in cands.into_iter().flatten() {
                        if c != best {
                            let r = lvl.eval::<N>(px, py, c, pc.gsum, true);
                            if r.0 < best_r.0 {
                                best_r = r;
                                best = c;
                            }
                        }
                    }
                    let start = best;
                    let mut cur = start;
                    let mut prev_e = f32::INFINITY;
                    let mut prev = cur;
                    for it in 0..iters {
                        let (e, bx, by) = if it == 0 {
                            best_r
                        } else {
                            lvl.eval::<N>(px, py, cur, pc.gsum, true)
                        };
                        if e >= prev_e {
                            cur = prev;
                            break;
                        }
                        prev_e = e;
                        prev = cur;
                        let [h11, h12, h22] = pc.inv;
                        let (sx, sy) = (h11 * bx + h12 * by, h12 * bx + h22 * by);
                        cur[0] -= sx;
                        cur[1] -= sy;
                        if sx * sx + sy * sy < eps2 {
                            break;
                        }
                    }
                    sf[k] = if near(cur, start, p.patch_size as f32) {
                        cur
                    } else {
                        start
                    };
                }
            }
        }
    }
}

/// Whether `cur` is finite and at most `limit` from `start` (`hypot`, whose library call is
/// made only when the squared distance is within a relative 1e-5 of `limit^2`).
#[inline(always)]
fn near(cur: [f32; 2], start: [f32; 2], limit: f32) -> bool {
    if !(cur[0].is_finite() && cur[1].is_finite()) {
        return false;
    }
    let (dx, dy) = (cur[0] - start[0], cur[1] - start[1]);
    let d2 = dx * dx + dy * dy;
    let l2 = limit * limit;
    if d2 < l2 * (1.0 - 1e-5) {
        true
    } else if d2 > l2 * (1.0 + 1e-5) {
        false
    } else {
        dx.hypot(dy) <= limit
    }
}

/// Sparse flow on the patch grid (row-major `ny x nx`), see the module doc.
fn inverse_search(i0: &Image, i1: &Image, u: &Image, v: &Image, p: &DisParams) -> SparseFlow {
    inverse_search_on(isa(), true, i0, i1, u, v, p)
}

/// [`inverse_search`] on ISA tier `t`; `fixed` lets an 8-pixel patch use the 8-lane evaluation.
fn inverse_search_on(
    t: Isa,
    fixed: bool,
    i0: &Image,
    i1: &Image,
    u: &Image,
    v: &Image,
    p: &DisParams,
) -> SparseFlow {
    let (w, h) = i0.dims();
    let grid = Grid::new(w, h, p.patch_size, p.patch_stride);
    let (gx, gy) = gradient(i0);
    let lvl = SearchLevel {
        i0: i0.data(),
        gx: gx.data(),
        gy: gy.data(),
        i1: Padded::new(i1, p.patch_size + 1),
        grid,
        wide: fixed && wide(t),
    };
    let (nx, ny) = (grid.nx, grid.ny);
    let mut consts = vec![PatchConst::default(); nx * ny];
    consts.par_chunks_mut(nx).enumerate().for_each(|(ky, row)| {
        let py = grid.corner(ky, h);
        for (kx, c) in row.iter_mut().enumerate() {
            *c = lvl.constants(grid.corner(kx, w), py);
        }
    });
    let mut flow = vec![[0.0f32; 2]; nx * ny];
    let stripe_rows = ny.div_ceil(STRIPES).max(1);
    let st = Stripe {
        lvl: &lvl,
        consts: &consts,
        ud: u.data(),
        vd: v.data(),
        p,
    };
    flow.par_chunks_mut(stripe_rows * nx)
        .enumerate()
        .for_each(|(s, sf)| {
            let ky0 = s * stripe_rows;
            t.run(
                #[inline(always)]
                || {
                    if fixed && p.patch_size == 8 {
                        st.search::<8>(ky0, sf)
                    } else {
                        st.search::<0>(ky0, sf)
                    }
                },
            )
        });
    SparseFlow { flow, grid }
}

/// Patch vectors on the grid of one level.
struct SparseFlow {
    flow: Vec<[f32; 2]>,
    grid: Grid,
}

/// Dense flow from the patch vectors by photometrically weighted averaging (module doc, 2).
///
/// Row by row, patch by patch (patch rows, then columns, ascending: each pixel sums its
/// patches in the per-pixel order). A patch row whose displaced samples lie inside the frame
/// shares one set of bilinear weights (the fractional part of the patch's vector) over its
/// contiguous samples; one touching the border samples per pixel, clamped.
fn densify(i0: &Image, i1: &Image, s: &SparseFlow, _p: &DisParams) -> (Image, Image) {
    densify_on(isa(), i0, i1, s)
}

/// [`densify`] on ISA tier `t`.
fn densify_on(t: Isa, i0: &Image, i1: &Image, s: &SparseFlow) -> (Image, Image) {
    let (w, h) = i0.dims();
    let g = s.grid;
    let ps = g.patch;
    let (d0, d1) = (i0.data(), i1.data());
    let wide8 = ps == 8 && wide(t);
    let mut u = vec![0.0f32; w * h];
    let mut v = vec![0.0f32; w * h];
    u.par_chunks_mut(w)
        .zip(v.par_chunks_mut(w))
        .enumerate()
        .with_min_len(min_rows(w) / 4 + 1)
        .for_each_init(
            || vec![0.0f32; w],
            |sw, (y, (ru, rv))| {
                t.run(
                    #[inline(always)]
                    || {
                        sw.fill(0.0);
                        let t0 = &d0[y * w..(y + 1) * w];
                        let (ky0, ky1) = g.covering(y, g.ny, h);
                        for ky in ky0..=ky1 {
                            for kx in 0..g.nx {
                                let [du, dv] = s.flow[ky * g.nx + kx];
                                let cx = g.corner(kx, w);
                                let ys = y as f32 + dv;
                                let xs = cx as f32 + du;
                                let inside = xs >= 0.0
                                    && xs + ((ps - 1) as f32) < (w - 1) as f32
                                    && ys >= 0.0
                                    && ys < (h - 1) as f32;
                                let (ru, rv, sw) = (
                                    &mut ru[cx..cx + ps],
                                    &mut rv[cx..cx + ps],
                                    &mut sw[cx..cx + ps],
                                );
                                if inside {
                                    let (bx, by) = (du.floor(), ys.floor());
                                    let (fx, fy) = (du - bx, ys - by);
                                    let x0 = (cx as isize + bx as isize) as usize;
                                    let y0 = by as usize;
                                    let r0 = &d1[y0 * w + x0..][..ps + 1];
                                    let r1 = &d1[(y0 + 1) * w + x0..][..ps + 1];
                                    let t0 = &t0[cx..cx + ps];
                                    #[cfg(target_arch = "x86_64")]
                                    if wide8 {
                                        let k = [fx, fy, du, dv];
                                        // SAFETY: `wide8` only when the CPU has AVX2 and FMA.
                                        unsafe { densify8_avx2(r0, r1, t0, k, ru, rv, sw) };
                                        continue;
                                    }
                                    for c in 0..ps {
                                        let a = r0[c] + fx * (r0[c + 1] - r0[c]);
                                        let b = r1[c] + fx * (r1[c + 1] - r1[c]);
                                        let diff = a + fy * (b - a) - t0[c];
                                        let k = 1.0 / diff.abs().max(1.0);
                                        ru[c] += k * du;
                                        rv[c] += k * dv;
                                        sw[c] += k;
                                    }
                                } else {
                                    for c in 0..ps {
                                        let x = cx + c;
                                        let diff = bilinear(d1, w, h, x as f32 + du, ys) - t0[x];
                                        let k = 1.0 / diff.abs().max(1.0);
                                        ru[c] += k * du;
                                        rv[c] += k * dv;
                                        sw[c] += k;
                                    }
                                }
                            }
                        }
                        for ((a, b), &k) in ru.iter_mut().zip(rv.iter_mut()).zip(sw.iter()) {
                            *a /= k;
                            *b /= k;
                        }
                    },
                )
            },
        );
    (
        Image::from_vec(w, h, 1, u).expect("sizes match"),
        Image::from_vec(w, h, 1, v).expect("sizes match"),
    )
}

/// The inside case of [`densify_on`] for an 8-pixel patch row with AVX2: the same per-lane
/// operations as the portable loop (no fused multiply-add; `max_ps(|diff|, 1)` is `1` for a
/// NaN like `f32::max`), so the same sums. `k` is `[fx, fy, du, dv]`; `r0`, `r1` hold 9
/// samples, the other rows 8.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,popcnt")]
unsafe fn densify8_avx2(
    r0: &[f32],
    r1: &[f32],
    t0: &[f32],
    k: [f32; 4],
    ru: &mut [f32],
    rv: &mut [f32],
    sw: &mut [f32],
) {
    use std::arch::x86_64::*;
    let (r0, r1, t0) = (&r0[..9], &r1[..9], &t0[..8]);
    let (ru, rv, sw) = (&mut ru[..8], &mut rv[..8], &mut sw[..8]);
    let (fx, fy) = (_mm256_set1_ps(k[0]), _mm256_set1_ps(k[1]));
    let (du, dv) = (_mm256_set1_ps(k[2]), _mm256_set1_ps(k[3]));
    let one = _mm256_set1_ps(1.0);
    // SAFETY: every load and store covers 8 floats of a slice checked above to hold them.
    unsafe {
        let lerp = |p: *const f32| {
            let (x0, x1) = (_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(1)));
            _mm256_add_ps(x0, _mm256_mul_ps(fx, _mm256_sub_ps(x1, x0)))
        };
        let (a, b) = (lerp(r0.as_ptr()), lerp(r1.as_ptr()));
        let s = _mm256_add_ps(a, _mm256_mul_ps(fy, _mm256_sub_ps(b, a)));
        let diff = _mm256_sub_ps(s, _mm256_loadu_ps(t0.as_ptr()));
        let mag = _mm256_andnot_ps(_mm256_set1_ps(-0.0), diff);
        let wt = _mm256_div_ps(one, _mm256_max_ps(mag, one));
        let acc = |o: *mut f32, x: __m256| {
            _mm256_storeu_ps(o, _mm256_add_ps(_mm256_loadu_ps(o), x));
        };
        acc(ru.as_mut_ptr(), _mm256_mul_ps(wt, du));
        acc(rv.as_mut_ptr(), _mm256_mul_ps(wt, dv));
        acc(sw.as_mut_ptr(), wt);
    }
}

/// Variational refinement of `(u, v)` in place (module doc, 3).
///
/// Planes are kept apart (structure of arrays) so that the per-pixel passes vectorise: the
/// increment `(du, dv)`, the smoothness weights, and the linear system `a11, a12, a22, b1, b2`
/// of each pixel, of which the SOR sweeps read `1 / a11` and `1 / a22`.
fn refine(i0: &Image, i1: &Image, u: &mut Image, v: &mut Image, p: &DisParams) {
    refine_on(isa(), i0, i1, u, v, p)
}

/// [`refine`] on ISA tier `t`. Each SOR sweep runs both colours in one pass over bands of
/// rows ([`sor_pass`]: the same arithmetic as two whole-frame half sweeps; the result does not
/// depend on the number of threads).
fn refine_on(t: Isa, i0: &Image, i1: &Image, u: &mut Image, v: &mut Image, p: &DisParams) {
    let (w, h) = i0.dims();
    let n = w * h;
    let (warped, _) = warp_plane(i1, u, v, false);
    let mut avg = vec![0.0f32; n];
    let mut iz = vec![0.0f32; n];
    avg.par_chunks_mut(w)
        .zip(iz.par_chunks_mut(w))
        .zip(i0.data().par_chunks(w).zip(warped.data().par_chunks(w)))
        .with_min_len(min_rows(w))
        .for_each(|((a, z), (r0, r1))| {
            t.run(
                #[inline(always)]
                || {
                    for (((a, z), &x0), &x1) in a.iter_mut().zip(z.iter_mut()).zip(r0).zip(r1) {
                        *a = 0.5 * (x0 + x1);
                        *z = x1 - x0;
                    }
                },
            )
        });
    let avg = Image::from_vec(w, h, 1, avg).expect("sizes match");
    let iz = Image::from_vec(w, h, 1, iz).expect("sizes match");
    let ((ix, iy), (ixz, iyz)) = rayon::join(|| gradient(&avg), || gradient(&iz));
    let ((ixx, ixy), (_, iyy)) = rayon::join(|| gradient(&ix), || gradient(&iy));
    let d = Derivs {
        ix: ix.data(),
        iy: iy.data(),
        iz: iz.data(),
        ixx: ixx.data(),
        ixy: ixy.data(),
        iyy: iyy.data(),
        ixz: ixz.data(),
        iyz: iyz.data(),
    };
    let (wu, wv) = (u.data(), v.data());
    // Increments, double-buffered for the red-black sweeps.
    let mut du = vec![0.0f32; n];
    let mut dv = vec![0.0f32; n];
    let (mut du_next, mut dv_next) = (du.clone(), dv.clone());
    // Smoothness weights (pair (p, right) and (p, down) share the weight stored at p).
    let mut sw = vec![0.0f32; n];
    let mut sys = System::new(n);
    let (zeta2, eps2) = (ZETA * ZETA, EPS * EPS);
    let (alpha2, gamma2, delta2) = (p.alpha / 2.0, p.gamma / 2.0, p.delta / 2.0);
    let band = min_rows(w);
    let zeros = vec![0.0f32; w];
    let c = DataConsts {
        zeta2,
        eps2,
        alpha2,
        gamma2,
        delta2,
    };
    for _ in 0..p.refine_iterations {
        // Smoothness weights from forward differences of W + dW and the linear systems (data
        // terms at the current increment plus smoothness), by bands of rows; each band also
        // computes the weights of the row above it, which its first row's up pair reads.
        let inc = Incr { du: &du, dv: &dv };
        let body = |above: &mut Vec<f32>,
                    (bi, (swb, mut o)): (usize, (&mut [f32], SystemBand<'_>))| {
            t.run(
                #[inline(always)]
                || {
                    let y0 = bi * band;
                    if y0 > 0 {
                        weights_row(wu, wv, inc, w, h, y0 - 1, &c, above);
                    }
                    for r in 0..swb.len() / w {
                        let y = y0 + r;
                        let (done, rest) = swb.split_at_mut(r * w);
                        let cur = &mut rest[..w];
                        weights_row(wu, wv, inc, w, h, y, &c, cur);
                        let up: &[f32] = if r > 0 {
                            &done[(r - 1) * w..]
                        } else if y0 > 0 {
                            above
                        } else {
                            &zeros
                        };
                        let o = o.row(r, w);
                        system_row(
                            &d, inc, wu, wv, w, h, y, cur, up, &zeros, &c, o.a11, o.a12, o.a22,
                            o.b1, o.b2,
                        );
                    }
                },
            )
        };
        if n < SERIAL_PIXELS {
            let mut above = vec![0.0f32; w];
            sw.chunks_mut(band * w)
                .zip(sys.bands(w, band))
                .enumerate()
                .for_each(|item| body(&mut above, item));
        } else {
            sw.par_chunks_mut(band * w)
                .zip(sys.par_bands(w, band))
                .enumerate()
                .for_each_init(|| vec![0.0f32; w], body);
        }
        for _ in 0..p.sor_iterations {
            sor_pass(
                t,
                &mut du,
                &mut dv,
                &mut du_next,
                &mut dv_next,
                &sys,
                &sw,
                w,
                h,
                band,
                n < SERIAL_PIXELS,
            );
        }
    }
    let (uo, vo) = (u.data_mut(), v.data_mut());
    uo.par_iter_mut()
        .zip(vo.par_iter_mut())
        .zip(du.par_iter().zip(dv.par_iter()))
        .for_each(|((a, b), (x, y))| {
            *a += x;
            *b += y;
        });
}

/// The per-pixel linear systems of one fixed-point iteration: `1 / a11`, `a12`, `1 / a22`,
/// `b1`, `b2` planes (the diagonal stored inverted once the smoothness pairs are added).
struct System {
    a11: Vec<f32>,
    a12: Vec<f32>,
    a22: Vec<f32>,
    b1: Vec<f32>,
    b2: Vec<f32>,
}

/// One row of each plane of a [`System`].
struct SystemRow<'a> {
    a11: &'a mut [f32],
    a12: &'a mut [f32],
    a22: &'a mut [f32],
    b1: &'a mut [f32],
    b2: &'a mut [f32],
}

impl System {
    fn new(n: usize) -> Self {
        let z = vec![0.0f32; n];
        Self {
            a11: z.clone(),
            a12: z.clone(),
            a22: z.clone(),
            b1: z.clone(),
            b2: z,
        }
    }

    /// Bands of `band` rows of `w` pixels of every plane, in order.
    fn bands(&mut self, w: usize, band: usize) -> impl Iterator<Item = SystemBand<'_>> {
        let n = band * w;
        self.a11
            .chunks_mut(n)
            .zip(self.a12.chunks_mut(n))
            .zip(self.a22.chunks_mut(n))
            .zip(self.b1.chunks_mut(n))
            .zip(self.b2.chunks_mut(n))
            .map(|((((a11, a12), a22), b1), b2)| SystemBand {
                a11,
                a12,
                a22,
                b1,
                b2,
            })
    }

    /// Bands of `band` rows of `w` pixels of every plane, in parallel.
    fn par_bands(
        &mut self,
        w: usize,
        band: usize,
    ) -> impl IndexedParallelIterator<Item = SystemBand<'_>> {
        let n = band * w;
        self.a11
            .par_chunks_mut(n)
            .zip(self.a12.par_chunks_mut(n))
            .zip(self.a22.par_chunks_mut(n))
            .zip(self.b1.par_chunks_mut(n))
            .zip(self.b2.par_chunks_mut(n))
            .map(|((((a11, a12), a22), b1), b2)| SystemBand {
                a11,
                a12,
                a22,
                b1,
                b2,
            })
    }
}

/// The increment planes a half sweep reads.
#[derive(Clone, Copy)]
struct Incr<'a> {
    du: &'a [f32],
    dv: &'a [f32],
}

/// The constants of the refinement's energy: `zeta^2`, `eps^2` and the halved weights.
struct DataConsts {
    zeta2: f32,
    eps2: f32,
    alpha2: f32,
    gamma2: f32,
    delta2: f32,
}

/// Rows `y0..` of `rows` rows of each plane of a [`System`].
struct SystemBand<'a> {
    a11: &'a mut [f32],
    a12: &'a mut [f32],
    a22: &'a mut [f32],
    b1: &'a mut [f32],
    b2: &'a mut [f32],
}

impl SystemBand<'_> {
    /// Row `r` of the band (rows of `w` pixels).
    fn row(&mut self, r: usize, w: usize) -> SystemRow<'_> {
        let o = r * w;
        SystemRow {
            a11: &mut self.a11[o..o + w],
            a12: &mut self.a12[o..o + w],
            a22: &mut self.a22[o..o + w],
            b1: &mut self.b1[o..o + w],
            b2: &mut self.b2[o..o + w],
        }
    }
}

/// Smoothness weights of row `y`: `alpha / 2 / sqrt(|grad (W + dW)|^2 + eps^2)` with forward
/// differences (zero across the right and bottom borders), shared by the pair to the right
/// and the pair below.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn weights_row(
    wu: &[f32],
    wv: &[f32],
    inc: Incr<'_>,
    w: usize,
    h: usize,
    y: usize,
    c: &DataConsts,
    row: &mut [f32],
) {
    let (alpha2, eps2) = (c.alpha2, c.eps2);
    let o = y * w;
    let (cu, cv) = (&wu[o..o + w], &wv[o..o + w]);
    let (cdu, cdv) = (&inc.du[o..o + w], &inc.dv[o..o + w]);
    // The row below (this row on the last one: zero vertical differences).
    let b = if y + 1 < h { o + w } else { o };
    let (nu, nv) = (&wu[b..b + w], &wv[b..b + w]);
    let (ndu, ndv) = (&inc.du[b..b + w], &inc.dv[b..b + w]);
    let row = &mut row[..w];
    let weight = |x: usize, ux: f32, vx: f32| {
        let bu = cu[x] + cdu[x];
        let bv = cv[x] + cdv[x];
        let (uy, vy) = (nu[x] + ndu[x] - bu, nv[x] + ndv[x] - bv);
        alpha2 / (ux * ux + vx * vx + uy * uy + vy * vy + eps2).sqrt()
    };
    for x in 0..w - 1 {
        let bu = cu[x] + cdu[x];
        let bv = cv[x] + cdv[x];
        let (ux, vx) = (cu[x + 1] + cdu[x + 1] - bu, cv[x + 1] + cdv[x + 1] - bv);
        row[x] = weight(x, ux, vx);
    }
    row[w - 1] = weight(w - 1, 0.0, 0.0);
}

/// The linear systems of row `y` (module doc, 3): the data terms linearised at the current
/// increment, then the smoothness pairs `sum_q w_pq` on the diagonal and
/// `sum_q w_pq (W_q - W_p)` in `b` (right, left, down, up; `cur` holds the weights of row `y`,
/// `up` those of row `y - 1`), the diagonal stored inverted. The five output rows are separate
/// arguments (not a [`SystemRow`]) so that the compiler knows they alias nothing and
/// vectorises the loops.
///
/// Inner columns add all four pairs uniformly (a missing row above or below enters with weight
/// 0 and a zero difference, which leaves the sums unchanged), so the loop vectorises; the two
/// border columns take the per-pixel path.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn system_row(
    d: &Derivs<'_>,
    inc: Incr<'_>,
    wu: &[f32],
    wv: &[f32],
    w: usize,
    h: usize,
    y: usize,
    cur: &[f32],
    up: &[f32],
    zeros: &[f32],
    c: &DataConsts,
    oa11: &mut [f32],
    oa12: &mut [f32],
    oa22: &mut [f32],
    ob1: &mut [f32],
    ob2: &mut [f32],
) {
    let (zeta2, eps2, gamma2, delta2) = (c.zeta2, c.eps2, c.gamma2, c.delta2);
    let r0 = y * w;
    let (rdu, rdv) = (&inc.du[r0..r0 + w], &inc.dv[r0..r0 + w]);
    let (rix, riy, riz) = (&d.ix[r0..r0 + w], &d.iy[r0..r0 + w], &d.iz[r0..r0 + w]);
    let (rxx, rxy, ryy) = (&d.ixx[r0..r0 + w], &d.ixy[r0..r0 + w], &d.iyy[r0..r0 + w]);
    let (rxz, ryz) = (&d.ixz[r0..r0 + w], &d.iyz[r0..r0 + w]);
    let (oa11, oa12, oa22) = (&mut oa11[..w], &mut oa12[..w], &mut oa22[..w]);
    let (ob1, ob2) = (&mut ob1[..w], &mut ob2[..w]);
    for x in 0..w {
        let (du, dv) = (rdu[x], rdv[x]);
        let (gx, gy) = (rix[x], riy[x]);
        let inorm = 1.0 / (gx * gx + gy * gy + zeta2);
        let r = riz[x] + gx * du + gy * dv;
        let k = delta2 * inorm / (r * r * inorm + eps2).sqrt();
        let mut a11 = k * gx * gx + zeta2;
        let mut a12 = k * gx * gy;
        let mut a22 = k * gy * gy + zeta2;
        let mut b1 = -k * riz[x] * gx;
        let mut b2 = -k * riz[x] * gy;
        let (xx, xy, yy) = (rxx[x], rxy[x], ryy[x]);
        let i1 = 1.0 / (xx * xx + xy * xy + zeta2);
        let i2 = 1.0 / (yy * yy + xy * xy + zeta2);
        let rx = rxz[x] + xx * du + xy * dv;
        let ry = ryz[x] + xy * du + yy * dv;
        let k = gamma2 / (rx * rx * i1 + ry * ry * i2 + eps2).sqrt();
        let (k1, k2) = (k * i1, k * i2);
        a11 += k1 * (xx * xx) + k2 * (xy * xy);
        a12 += k1 * (xx * xy) + k2 * (xy * yy);
        a22 += k1 * (xy * xy) + k2 * (yy * yy);
        b1 -= k1 * (xx * rxz[x]) + k2 * (xy * ryz[x]);
        b2 -= k1 * (xy * rxz[x]) + k2 * (yy * ryz[x]);
        oa11[x] = a11;
        oa12[x] = a12;
        oa22[x] = a22;
        ob1[x] = b1;
        ob2[x] = b2;
    }
    let (cu, cv) = (&wu[r0..r0 + w], &wv[r0..r0 + w]);
    // The rows below and above (this row where missing, with weight 0).
    let (dn, wdn) = if y + 1 < h {
        (r0 + w, cur)
    } else {
        (r0, zeros)
    };
    let (upo, wup) = if y > 0 { (r0 - w, up) } else { (r0, zeros) };
    let (nu, nv) = (&wu[dn..dn + w], &wv[dn..dn + w]);
    let (uu, uv) = (&wu[upo..upo + w], &wv[upo..upo + w]);
    let (cur, wdn, wup) = (&cur[..w], &wdn[..w], &wup[..w]);
    // The per-pixel path with explicit neighbour tests.
    let mut one = |x: usize| {
        let (mut a11, mut a22, mut b1, mut b2) = (oa11[x], oa22[x], ob1[x], ob2[x]);
        let mut pair = |wt: f32, qu: f32, qv: f32| {
            a11 += wt;
            a22 += wt;
            b1 += wt * (qu - cu[x]);
            b2 += wt * (qv - cv[x]);
        };
        if x + 1 < w {
            pair(cur[x], cu[x + 1], cv[x + 1]);
        }
        if x > 0 {
            pair(cur[x - 1], cu[x - 1], cv[x - 1]);
        }
        if y + 1 < h {
            pair(cur[x], nu[x], nv[x]);
        }
        if y > 0 {
            pair(up[x], uu[x], uv[x]);
        }
        oa11[x] = 1.0 / a11;
        oa22[x] = 1.0 / a22;
        ob1[x] = b1;
        ob2[x] = b2;
    };
    one(0);
    if w > 1 {
        one(w - 1);
    }
    for x in 1..w.saturating_sub(1) {
        let (pu, pv) = (cu[x], cv[x]);
        let (wr, wl, wd, wt) = (cur[x], cur[x - 1], wdn[x], wup[x]);
        let a11 = oa11[x] + wr + wl + wd + wt;
        let a22 = oa22[x] + wr + wl + wd + wt;
        let b1 = ob1[x]
            + wr * (cu[x + 1] - pu)
            + wl * (cu[x - 1] - pu)
            + wd * (nu[x] - pu)
            + wt * (uu[x] - pu);
        let b2 = ob2[x]
            + wr * (cv[x + 1] - pv)
            + wl * (cv[x - 1] - pv)
            + wd * (nv[x] - pv)
            + wt * (uv[x] - pv);
        oa11[x] = 1.0 / a11;
        oa22[x] = 1.0 / a22;
        ob1[x] = b1;
        ob2[x] = b2;
    }
}

/// Rows `y - 1, y, y + 1` of the increment planes (row `y` standing in for a missing one).
#[derive(Clone, Copy)]
struct SrcRows<'a> {
    u: [&'a [f32]; 3],
    v: [&'a [f32]; 3],
}

impl<'a> SrcRows<'a> {
    /// The rows around `y` of full planes.
    fn of(inc: Incr<'a>, w: usize, h: usize, y: usize) -> Self {
        let r = |k: usize, p: &'a [f32]| &p[k * w..(k + 1) * w];
        let (a, b) = (y.saturating_sub(1), (y + 1).min(h - 1));
        Self {
            u: [r(a, inc.du), r(y, inc.du), r(b, inc.du)],
            v: [r(a, inc.dv), r(y, inc.dv), r(b, inc.dv)],
        }
    }

    /// The rows around `y` of planes shared by parallel workers.
    ///
    /// # Safety
    /// No worker writes rows `y - 1 ..= y + 1` of `u`, `v` (planes of `h` rows of `w`) while the
    /// returned rows live.
    unsafe fn shared(
        u: DisjointPtr<f32>,
        v: DisjointPtr<f32>,
        w: usize,
        h: usize,
        y: usize,
    ) -> Self {
        let (a, b) = (y.saturating_sub(1), (y + 1).min(h - 1));
        // SAFETY: rows in bounds of the planes; nobody writes them meanwhile (the caller's promise).
        let r = |p: DisjointPtr<f32>, k: usize| unsafe {
            std::slice::from_raw_parts(p.get().add(k * w).cast_const(), w)
        };
        Self {
            u: [r(u, a), r(u, y), r(u, b)],
            v: [r(v, a), r(v, y), r(v, b)],
        }
    }
}

/// One SOR iteration, both half sweeps (colour 0, then colour 1), in one parallel pass over
/// bands of `band` rows, with the same arithmetic as two half sweeps (`sor_half`, kept as the tests' reference): `(du, dv)` holds
/// the increment before and after, `(tu, tv)` the state between the half sweeps.
///
/// Phase 1, per band `[a, b)`: row by row, colour 0 of row `y` into `t` (reading rows
/// `y - 1 ..= y + 1` of `d`), then colour 1 of row `y - 1` back into `d` when rows `y - 2 ..= y`
/// of `t` lie in the band; the band's first and last rows are left for phase 2, so every row
/// of `d` a band reads from a neighbour (its edge rows) is untouched meanwhile, and every row
/// of `d` is read before it is rewritten. Phase 2: colour 1 of each band's edge rows.
/// `serial`: both phases on the calling thread, bands in order (phase 1's bands are
/// independent, so the order does not change the result).
#[allow(clippy::too_many_arguments)]
fn sor_pass(
    t: Isa,
    du: &mut [f32],
    dv: &mut [f32],
    tu: &mut [f32],
    tv: &mut [f32],
    sys: &System,
    sw: &[f32],
    w: usize,
    h: usize,
    band: usize,
    serial: bool,
) {
    let zeros = vec![0.0f32; w];
    {
        let (pu, pv) = (DisjointPtr::new(du), DisjointPtr::new(dv));
        let phase1 = |(bi, (bu, bv)): (usize, (&mut [f32], &mut [f32]))| {
            t.run(
                #[inline(always)]
                || {
                    let a = bi * band;
                    let b = a + bu.len() / w;
                    for y in a..b {
                        {
                            // SAFETY: rows y - 1 ..= y + 1 of `d` are this band's rows not yet
                            // rewritten (a row q is rewritten after row q + 1's colour 0) or a
                            // neighbour's edge rows, which phase 1 never writes.
                            let src = unsafe { SrcRows::shared(pu, pv, w, h, y) };
                            let o = (y - a) * w;
                            let (ru, rv) = (&mut bu[o..o + w], &mut bv[o..o + w]);
                            sor_row(src, ru, rv, sys, sw, &zeros, w, h, y, 0);
                        }
                        if y >= a + 2 {
                            let q = y - 1;
                            let (bu, bv) = (&*bu, &*bv);
                            let (o0, o1, o2) = ((q - 1 - a) * w, (q - a) * w, (q + 1 - a) * w);
                            let src = SrcRows {
                                u: [&bu[o0..o0 + w], &bu[o1..o1 + w], &bu[o2..o2 + w]],
                                v: [&bv[o0..o0 + w], &bv[o1..o1 + w], &bv[o2..o2 + w]],
                            };
                            // SAFETY: row q is an inner row of this band: no other worker
                            // reads or writes it in phase 1, and no row of `d` this worker
                            // borrowed is alive.
                            let (ru, rv) = unsafe {
                                (
                                    std::slice::from_raw_parts_mut(pu.get().add(q * w), w),
                                    std::slice::from_raw_parts_mut(pv.get().add(q * w), w),
                                )
                            };
                            sor_row(src, ru, rv, sys, sw, &zeros, w, h, q, 1);
                        }
                    }
                },
            )
        };
        if serial {
            tu.chunks_mut(band * w)
                .zip(tv.chunks_mut(band * w))
                .enumerate()
                .for_each(phase1);
        } else {
            tu.par_chunks_mut(band * w)
                .zip(tv.par_chunks_mut(band * w))
                .enumerate()
                .for_each(phase1);
        }
    }
    let inc = Incr { du: tu, dv: tv };
    let phase2 = |(bi, (bu, bv)): (usize, (&mut [f32], &mut [f32]))| {
        t.run(
            #[inline(always)]
            || {
                let a = bi * band;
                let rows = bu.len() / w;
                for q in [a, a + rows - 1].into_iter().take(rows.min(2)) {
                    let o = (q - a) * w;
                    let src = SrcRows::of(inc, w, h, q);
                    sor_row(
                        src,
                        &mut bu[o..o + w],
                        &mut bv[o..o + w],
                        sys,
                        sw,
                        &zeros,
                        w,
                        h,
                        q,
                        1,
                    );
                }
            },
        )
    };
    if serial {
        du.chunks_mut(band * w)
            .zip(dv.chunks_mut(band * w))
            .enumerate()
            .for_each(phase2);
    } else {
        du.par_chunks_mut(band * w)
            .zip(dv.par_chunks_mut(band * w))
            .enumerate()
            .for_each(phase2);
    }
}

/// Image derivatives of one refinement (module doc, 3).
struct Derivs<'a> {
    ix: &'a [f32],
    iy: &'a [f32],
    iz: &'a [f32],
    ixx: &'a [f32],
    ixy: &'a [f32],
    iyy: &'a [f32],
    ixz: &'a [f32],
    iyz: &'a [f32],
}

/// One half sweep of red-black SOR (the reference of `sor_pass`): pixels with `(x + y) % 2 == colour` are updated from
/// `src` into `(du, dv)` (Gauss-Seidel in `du` then `dv`); the others are copied.
///
/// The neighbour sum of a pixel is `((right + left) + down) + up`, each term `w_pq W_q`, a
/// missing neighbour adding nothing. Inner columns compute the update at every pixel of the row
/// (a missing row above or below enters with weight 0) and keep it where the colour matches,
/// so the loop vectorises; the two border columns take the per-pixel path.
#[cfg(test)]
#[allow(clippy::too_many_arguments)]
fn sor_half(
    t: Isa,
    src: Incr<'_>,
    du: &mut [f32],
    dv: &mut [f32],
    sys: &System,
    sw: &[f32],
    w: usize,
    h: usize,
    colour: usize,
) {
    let zeros = vec![0.0f32; w];
    du.par_chunks_mut(w)
        .zip(dv.par_chunks_mut(w))
        .enumerate()
        .with_min_len(min_rows(w))
        .for_each(|(y, (ru, rv))| {
            t.run(
                #[inline(always)]
                || {
                    sor_row(
                        SrcRows::of(src, w, h, y),
                        ru,
                        rv,
                        sys,
                        sw,
                        &zeros,
                        w,
                        h,
                        y,
                        colour,
                    )
                },
            )
        });
}

/// Row `y` of one red-black half sweep (colour `colour`) from the rows `src` around it.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn sor_row(
    src: SrcRows<'_>,
    ru: &mut [f32],
    rv: &mut [f32],
    sys: &System,
    sw: &[f32],
    zeros: &[f32],
    w: usize,
    h: usize,
    y: usize,
    colour: usize,
) {
    let o = y * w;
    let [uu, cu, nu] = src.u;
    let [uv, cv, nv] = src.v;
    let (uu, cu, nu) = (&uu[..w], &cu[..w], &nu[..w]);
    let (uv, cv, nv) = (&uv[..w], &cv[..w], &nv[..w]);
    // The per-pixel update with explicit neighbour tests.
    let one = |x: usize| {
        let i = o + x;
        let (mut su, mut sv) = (0.0f32, 0.0f32);
        if x + 1 < w {
            su += sw[i] * cu[x + 1];
            sv += sw[i] * cv[x + 1];
        }
        if x > 0 {
            su += sw[i - 1] * cu[x - 1];
            sv += sw[i - 1] * cv[x - 1];
        }
        if y + 1 < h {
            su += sw[i] * nu[x];
            sv += sw[i] * nv[x];
        }
        if y > 0 {
            su += sw[i - w] * uu[x];
            sv += sw[i - w] * uv[x];
        }
        let (mut a, mut b) = (cu[x], cv[x]);
        a += OMEGA * ((su + sys.b1[i] - sys.a12[i] * b) * sys.a11[i] - a);
        b += OMEGA * ((sv + sys.b2[i] - sys.a12[i] * a) * sys.a22[i] - b);
        (a, b)
    };
    let keep = |x: usize| (x + y) % 2 == colour;
    if w < 3 {
        for x in 0..w {
            (ru[x], rv[x]) = if keep(x) { one(x) } else { (cu[x], cv[x]) };
        }
        return;
    }
    for x in [0, w - 1] {
        (ru[x], rv[x]) = if keep(x) { one(x) } else { (cu[x], cv[x]) };
    }
    // Weights of the rows above and below (a missing row: weight 0; `src` stands this row in).
    let wdn = if y + 1 < h { &sw[o..o + w] } else { zeros };
    let wup = if y > 0 { &sw[o - w..o] } else { zeros };
    let (wdn, wup, wr) = (&wdn[..w], &wup[..w], &sw[o..o + w]);
    let (ru, rv) = (&mut ru[..w], &mut rv[..w]);
    let (du_dn, dv_dn) = (nu, nv);
    let (du_up, dv_up) = (uu, uv);
    let (ia11, a12, ia22) = (&sys.a11[o..o + w], &sys.a12[o..o + w], &sys.a22[o..o + w]);
    let (b1, b2) = (&sys.b1[o..o + w], &sys.b2[o..o + w]);
    let parity = (y + colour) % 2;
    for x in 1..w - 1 {
        let su = wr[x] * cu[x + 1] + wr[x - 1] * cu[x - 1] + wdn[x] * du_dn[x] + wup[x] * du_up[x];
        let sv = wr[x] * cv[x + 1] + wr[x - 1] * cv[x - 1] + wdn[x] * dv_dn[x] + wup[x] * dv_up[x];
        let (a0, b0) = (cu[x], cv[x]);
        let a = a0 + OMEGA * ((su + b1[x] - a12[x] * b0) * ia11[x] - a0);
        let b = b0 + OMEGA * ((sv + b2[x] - a12[x] * a) * ia22[x] - b0);
        let upd = x % 2 == parity;
        ru[x] = if upd { a } else { a0 };
        rv[x] = if upd { b } else { b0 };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pattern(x: f32, y: f32) -> f32 {
        127.0
            + 50.0 * (0.31 * x).sin() * (0.23 * y).cos()
            + 30.0 * (0.13 * x + 0.17 * y).sin()
            + 20.0 * (0.07 * x - 0.29 * y).cos()
    }

    /// Inverse-compositional patch search on an analytic translation: every interior patch
    /// converges to the true sub-pixel shift from a zero start.
    #[test]
    fn patch_search_recovers_analytic_translation() {
        let (w, h) = (64, 48);
        let (tu, tv) = (1.3f32, -0.7f32);
        let i0 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32, y as f32));
        // frame1(x) = frame2(x + t): frame2(q) = pattern(q - t).
        let i1 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32 - tu, y as f32 - tv));
        let zero = Image::zeros(w, h, 1);
        let p = DisParams::default();
        let s = inverse_search(&i0, &i1, &zero, &zero, &p);
        let g = s.grid;
        let (mut worst, mut sum, mut n) = (0.0f32, 0.0f32, 0);
        for ky in 1..g.ny - 1 {
            for kx in 1..g.nx - 1 {
                let [u, v] = s.flow[ky * g.nx + kx];
                let e = (u - tu).hypot(v - tv);
                worst = worst.max(e);
                sum += e;
                n += 1;
            }
        }
        // Bilinear sampling of a smooth pattern: small sub-pixel errors only.
        assert!(
            sum / (n as f32) < 0.05,
            "mean patch error {}",
            sum / n as f32
        );
        assert!(worst < 0.2, "worst patch error {worst}");
        // Densification of a constant field is the identity.
        let (u, v) = densify(&i0, &i1, &s, &p);
        let (x, y) = (32, 24);
        assert!((u.get(x, y, 0) - tu).abs() < 0.1 && (v.get(x, y, 0) - tv).abs() < 0.1);
    }

    #[test]
    fn grid_covers_every_pixel() {
        for (len, patch, stride) in [(37usize, 8usize, 3usize), (40, 8, 4), (8, 8, 3), (20, 6, 6)] {
            let g = Grid::new(len, len, patch, stride);
            assert_eq!(g.corner(g.nx - 1, len), len - patch);
            for c in 0..len {
                let (lo, hi) = g.covering(c, g.nx, len);
                assert!(lo <= hi);
                for k in lo..=hi {
                    let c0 = g.corner(k, len);
                    assert!(c0 <= c && c < c0 + patch, "len {len} c {c} k {k}");
                }
                // Every covering patch is listed.
                let all = (0..g.nx)
                    .filter(|&k| {
                        let c0 = g.corner(k, len);
                        c0 <= c && c < c0 + patch
                    })
                    .count();
                assert_eq!(all, hi - lo + 1, "len {len} c {c}");
            }
        }
    }

    #[test]
    fn full_method_recovers_translation_and_rejects_bad_params() {
        let (w, h) = (96, 80);
        let (tu, tv) = (2.6f32, 1.4f32);
        let i0 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32, y as f32));
        let i1 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32 - tu, y as f32 - tv));
        let (u, v) = dis_flow(&i0, &i1, &DisParams::default(), Stop::never()).unwrap();
        let mut sum = 0.0f32;
        let mut n = 0;
        for y in 12..h - 12 {
            for x in 12..w - 12 {
                sum += (u.get(x, y, 0) - tu).hypot(v.get(x, y, 0) - tv);
                n += 1;
            }
        }
        let epe = sum / n as f32;
        assert!(epe < 0.1, "interior EPE {epe}");
        let bad = DisParams {
            patch_stride: 9,
            ..DisParams::default()
        };
        assert!(dis_flow(&i0, &i1, &bad, Stop::never()).is_err());
    }

    /// Frames down to one pixel (patches clamped to the frame; refinement and the fused SOR
    /// pass on 1-row and 1-column levels) give a finite flow of the frame's size.
    #[test]
    fn tiny_frames_give_finite_flow() {
        for (w, h) in [(1usize, 1usize), (1, 5), (6, 1), (2, 3), (7, 7)] {
            let i0 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32, y as f32));
            let i1 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32 - 0.4, y as f32 + 0.3));
            let (u, v) = dis_flow(&i0, &i1, &DisParams::default(), Stop::never()).unwrap();
            assert_eq!((u.dims(), v.dims()), ((w, h), (w, h)));
            let finite = u.data().iter().chain(v.data()).all(|f| f.is_finite());
            assert!(finite, "{w}x{h}: {:?} {:?}", u.data(), v.data());
        }
    }

    /// The old refinement (interleaved planes, divisions in the SOR update): the reference of
    /// the structure-of-arrays one.
    mod reference {
        use super::super::{Derivs, DisParams, EPS, OMEGA, SparseFlow, ZETA};
        use crate::kernels::Image;
        use crate::kernels::flow::pyramid::{bilinear, gradient, warp_plane};
        use rayon::prelude::*;

        /// Variational refinement of `(u, v)` in place (module doc, 3).
        pub fn refine(i0: &Image, i1: &Image, u: &mut Image, v: &mut Image, p: &DisParams) {
            let (w, h) = i0.dims();
            let n = w * h;
            let (warped, _) = warp_plane(i1, u, v, false);
            let mut avg = vec![0.0f32; n];
            let mut iz = vec![0.0f32; n];
            avg.par_iter_mut()
                .zip(iz.par_iter_mut())
                .zip(i0.data().par_iter().zip(warped.data()))
                .for_each(|((a, z), (&x0, &x1))| {
                    *a = 0.5 * (x0 + x1);
                    *z = x1 - x0;
                });
            let avg = Image::from_vec(w, h, 1, avg).expect("sizes match");
            let iz = Image::from_vec(w, h, 1, iz).expect("sizes match");
            let ((ix, iy), (ixz, iyz)) = rayon::join(|| gradient(&avg), || gradient(&iz));
            let ((ixx, ixy), (_, iyy)) = rayon::join(|| gradient(&ix), || gradient(&iy));
            let d = Derivs {
                ix: ix.data(),
                iy: iy.data(),
                iz: iz.data(),
                ixx: ixx.data(),
                ixy: ixy.data(),
                iyy: iyy.data(),
                ixz: ixz.data(),
                iyz: iyz.data(),
            };
            let (wu, wv) = (u.data(), v.data());
            // Increments (du, dv) interleaved, double-buffered for the red-black sweeps.
            let mut dw = vec![[0.0f32; 2]; n];
            let mut dw_next = dw.clone();
            // Smoothness weights (pair (p, right) and (p, down) share the weight stored at p).
            let mut sw = vec![0.0f32; n];
            // Per pixel: a11, a12, a22, b1, b2.
            let mut sys = vec![[0.0f32; 5]; n];
            let (zeta2, eps2) = (ZETA * ZETA, EPS * EPS);
            let (alpha2, gamma2, delta2) = (p.alpha / 2.0, p.gamma / 2.0, p.delta / 2.0);
            for _ in 0..p.refine_iterations {
                // Smoothness weights from forward differences of W + dW.
                sw.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
                    for (x, o) in row.iter_mut().enumerate() {
                        let i = y * w + x;
                        let cu = wu[i] + dw[i][0];
                        let cv = wv[i] + dw[i][1];
                        let (ux, vx) = if x + 1 < w {
                            (wu[i + 1] + dw[i + 1][0] - cu, wv[i + 1] + dw[i + 1][1] - cv)
                        } else {
                            (0.0, 0.0)
                        };
                        let (uy, vy) = if y + 1 < h {
                            (wu[i + w] + dw[i + w][0] - cu, wv[i + w] + dw[i + w][1] - cv)
                        } else {
                            (0.0, 0.0)
                        };
                        *o = alpha2 / (ux * ux + vx * vx + uy * uy + vy * vy + eps2).sqrt();
                    }
                });
                // Linear system coefficients: data terms at the current increment plus smoothness.
                sys.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
                    for (x, o) in row.iter_mut().enumerate() {
                        let i = y * w + x;
                        let [du, dv] = dw[i];
                        let (gx, gy) = (d.ix[i], d.iy[i]);
                        let norm = gx * gx + gy * gy + zeta2;
                        let r = d.iz[i] + gx * du + gy * dv;
                        let k = delta2 / (r * r / norm + eps2).sqrt() / norm;
                        let mut a11 = k * gx * gx + zeta2;
                        let mut a12 = k * gx * gy;
                        let mut a22 = k * gy * gy + zeta2;
                        let mut b1 = -k * d.iz[i] * gx;
                        let mut b2 = -k * d.iz[i] * gy;
                        let (xx, xy, yy) = (d.ixx[i], d.ixy[i], d.iyy[i]);
                        let n1 = xx * xx + xy * xy + zeta2;
                        let n2 = yy * yy + xy * xy + zeta2;
                        let rx = d.ixz[i] + xx * du + xy * dv;
                        let ry = d.iyz[i] + xy * du + yy * dv;
                        let k = gamma2 / (rx * rx / n1 + ry * ry / n2 + eps2).sqrt();
                        a11 += k * (xx * xx / n1 + xy * xy / n2);
                        a12 += k * (xx * xy / n1 + xy * yy / n2);
                        a22 += k * (xy * xy / n1 + yy * yy / n2);
                        b1 -= k * (xx * d.ixz[i] / n1 + xy * d.iyz[i] / n2);
                        b2 -= k * (xy * d.ixz[i] / n1 + yy * d.iyz[i] / n2);
                        // Smoothness pairs: sum_q w_pq on the diagonal, sum_q w_pq (W_q - W_p) in b.
                        let mut pair = |j: usize, wt: f32| {
                            a11 += wt;
                            a22 += wt;
                            b1 += wt * (wu[j] - wu[i]);
                            b2 += wt * (wv[j] - wv[i]);
                        };
                        if x + 1 < w {
                            pair(i + 1, sw[i]);
                        }
                        if x > 0 {
                            pair(i - 1, sw[i - 1]);
                        }
                        if y + 1 < h {
                            pair(i + w, sw[i]);
                        }
                        if y > 0 {
                            pair(i - w, sw[i - w]);
                        }
                        *o = [a11, a12, a22, b1, b2];
                    }
                });
                for _ in 0..p.sor_iterations {
                    for colour in 0..2 {
                        sor_half(&dw, &mut dw_next, &sys, &sw, w, h, colour);
                        std::mem::swap(&mut dw, &mut dw_next);
                    }
                }
            }
            u.data_mut()
                .par_iter_mut()
                .zip(v.data_mut().par_iter_mut())
                .zip(dw.par_iter())
                .for_each(|((a, b), d)| {
                    *a += d[0];
                    *b += d[1];
                });
        }

        /// One half sweep of red-black SOR: pixels with `(x + y) % 2 == colour` are updated from
        /// `src` into `dst` (Gauss-Seidel in `du` then `dv`); the others are copied.
        fn sor_half(
            src: &[[f32; 2]],
            dst: &mut [[f32; 2]],
            sys: &[[f32; 5]],
            sw: &[f32],
            w: usize,
            h: usize,
            colour: usize,
        ) {
            dst.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
                let o = y * w;
                row.copy_from_slice(&src[o..o + w]);
                let x0 = (colour + y) % 2;
                for x in (x0..w).step_by(2) {
                    let i = o + x;
                    let (mut su, mut sv) = (0.0f32, 0.0f32);
                    if x + 1 < w {
                        su += sw[i] * src[i + 1][0];
                        sv += sw[i] * src[i + 1][1];
                    }
                    if x > 0 {
                        su += sw[i - 1] * src[i - 1][0];
                        sv += sw[i - 1] * src[i - 1][1];
                    }
                    if y + 1 < h {
                        su += sw[i] * src[i + w][0];
                        sv += sw[i] * src[i + w][1];
                    }
                    if y > 0 {
                        su += sw[i - w] * src[i - w][0];
                        sv += sw[i - w] * src[i - w][1];
                    }
                    let [a11, a12, a22, b1, b2] = sys[i];
                    let [mut du, mut dv] = src[i];
                    du += OMEGA * ((su + b1 - a12 * dv) / a11 - du);
                    dv += OMEGA * ((sv + b2 - a12 * du) / a22 - dv);
                    row[x] = [du, dv];
                }
            });
        }

        /// Dense flow from the patch vectors by photometrically weighted averaging (module doc, 2).
        pub fn densify(i0: &Image, i1: &Image, s: &SparseFlow) -> (Image, Image) {
            let (w, h) = i0.dims();
            let g = s.grid;
            let (d0, d1) = (i0.data(), i1.data());
            let mut u = vec![0.0f32; w * h];
            let mut v = vec![0.0f32; w * h];
            let t = crate::kernels::cpu::Isa::Scalar;
            u.par_chunks_mut(w)
                .zip(v.par_chunks_mut(w))
                .enumerate()
                .for_each(|(y, (ru, rv))| {
                    t.run(
                        #[inline(always)]
                        || {
                            let (ky0, ky1) = g.covering(y, g.ny, h);
                            for x in 0..w {
                                let (kx0, kx1) = g.covering(x, g.nx, w);
                                let (mut su, mut sv, mut sw) = (0.0f32, 0.0f32, 0.0f32);
                                let i0v = d0[y * w + x];
                                for ky in ky0..=ky1 {
                                    for kx in kx0..=kx1 {
                                        let [du, dv] = s.flow[ky * g.nx + kx];
                                        let diff =
                                            bilinear(d1, w, h, x as f32 + du, y as f32 + dv) - i0v;
                                        let c = 1.0 / diff.abs().max(1.0);
                                        su += c * du;
                                        sv += c * dv;
                                        sw += c;
                                    }
                                }
                                ru[x] = su / sw;
                                rv[x] = sv / sw;
                            }
                        },
                    )
                });
            (
                Image::from_vec(w, h, 1, u).expect("sizes match"),
                Image::from_vec(w, h, 1, v).expect("sizes match"),
            )
        }
    }

    /// The row-wise densification gives the per-pixel one's flow on every tier (to rounding:
    /// shared weights), with patches displaced inside, across and beyond the border, on odd
    /// sizes and patch sides.
    #[test]
    fn densification_matches_the_per_pixel_reference() {
        for (w, h, ps, stride) in [
            (41usize, 29usize, 8usize, 3usize),
            (13, 9, 5, 2),
            (8, 8, 8, 3),
        ] {
            let i0 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32, y as f32));
            let i1 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32 - 0.9, y as f32 + 1.3));
            let grid = Grid::new(w, h, ps, stride);
            let mut seed = 7u32;
            let mut next = || {
                seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
                (seed >> 8) as f32 / (1u32 << 24) as f32
            };
            let flow = (0..grid.nx * grid.ny)
                .map(|_| [12.0 * next() - 6.0, 12.0 * next() - 6.0])
                .collect();
            let s = SparseFlow { flow, grid };
            let (ru, rv) = reference::densify(&i0, &i1, &s);
            for t in crate::kernels::cpu::available() {
                let (u, v) = densify_on(t, &i0, &i1, &s);
                for i in 0..w * h {
                    let e = (u.data()[i] - ru.data()[i]).hypot(v.data()[i] - rv.data()[i]);
                    assert!(e < 1e-3, "{t:?} {w}x{h} pixel {i}: {e}");
                }
            }
        }
    }

    /// `eval` in f64 on the padded frame: `(E, b_x, b_y)` and the scale of their sums
    /// (`sum r^2`, `sum |r g|`) for the tolerance.
    fn eval_f64(
        lvl: &SearchLevel<'_>,
        px: usize,
        py: usize,
        d: [f32; 2],
        gsum: [f32; 2],
    ) -> [f64; 5] {
        let ps = lvl.grid.patch;
        let (w, h) = (lvl.grid.w, lvl.grid.h);
        let x = (px as f32 + d[0]).clamp(1.0 - ps as f32, (w - 1) as f32);
        let y = (py as f32 + d[1]).clamp(1.0 - ps as f32, (h - 1) as f32);
        let (xf, yf) = (x.floor(), y.floor());
        let (fx, fy) = (f64::from(x - xf), f64::from(y - yf));
        let ix = (xf as isize + lvl.i1.pad as isize) as usize;
        let iy = (yf as isize + lvl.i1.pad as isize) as usize;
        let at = |r: usize, c: usize| f64::from(lvl.i1.data[r * lvl.i1.stride + c]);
        let (mut sd, mut sdd, mut sx, mut sy, mut sg) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for r in 0..ps {
            for c in 0..ps {
                let s1 = (1.0 - fx) * (1.0 - fy) * at(iy + r, ix + c)
                    + fx * (1.0 - fy) * at(iy + r, ix + c + 1)
                    + (1.0 - fx) * fy * at(iy + r + 1, ix + c)
                    + fx * fy * at(iy + r + 1, ix + c + 1);
                let o = (py + r) * w + px + c;
                let diff = s1 - f64::from(lvl.i0[o]);
                let (gx, gy) = (f64::from(lvl.gx[o]), f64::from(lvl.gy[o]));
                sd += diff;
                sdd += diff * diff;
                sx += diff * gx;
                sy += diff * gy;
                sg += (diff * gx).abs() + (diff * gy).abs();
            }
        }
        let mean = sd / (ps * ps) as f64;
        [
            sdd - sd * mean,
            sx - mean * f64::from(gsum[0]),
            sy - mean * f64::from(gsum[1]),
            sdd,
            sg + mean.abs() * f64::from(gsum[0].abs() + gsum[1].abs()),
        ]
    }

    /// The 8-lane patch evaluation and the runtime-size one agree with an f64 evaluation on
    /// every ISA tier: interior, border and far-outside displacements, with and without the
    /// descent vector.
    #[test]
    fn patch_evaluation_matches_f64_on_every_tier() {
        let (w, h) = (45, 37);
        let i0 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32, y as f32));
        let i1 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32 - 1.7, y as f32 + 0.4));
        let (gx, gy) = gradient(&i0);
        for t in crate::kernels::cpu::available() {
            let lvl = SearchLevel {
                i0: i0.data(),
                gx: gx.data(),
                gy: gy.data(),
                i1: Padded::new(&i1, 9),
                grid: Grid::new(w, h, 8, 3),
                wide: wide(t),
            };
            for (px, py) in [(0, 0), (37, 29), (12, 5), (3, 29), (36, 0)] {
                let gs = lvl.constants(px, py).gsum;
                for d in [
                    [0.0, 0.0],
                    [1.7, -0.4],
                    [-9.5, 3.25],
                    [40.0, -50.0],
                    [0.3, 7.9],
                ] {
                    let r = eval_f64(&lvl, px, py, d, gs);
                    for grad in [false, true] {
                        let fixed = t.run(|| lvl.eval::<8>(px, py, d, gs, grad));
                        let runtime = t.run(|| lvl.eval::<0>(px, py, d, gs, grad));
                        for (name, e) in [("fixed", fixed), ("runtime", runtime)] {
                            let ctx = format!("{t:?} {name} ({px}, {py}) {d:?} {grad}");
                            assert!(
                                (f64::from(e.0) - r[0]).abs() <= 1e-5 * (r[3] + 1.0),
                                "{ctx}: {e:?} vs {r:?}"
                            );
                            if grad {
                                assert!(
                                    (f64::from(e.1) - r[1]).abs() <= 1e-5 * (r[4] + 1.0),
                                    "{ctx}: {e:?} vs {r:?}"
                                );
                                assert!(
                                    (f64::from(e.2) - r[2]).abs() <= 1e-5 * (r[4] + 1.0),
                                    "{ctx}: {e:?} vs {r:?}"
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    /// The AVX2 evaluation of 8-pixel patches and the portable one give the same bits, with
    /// and without the descent vector, at random displacements inside, across and beyond the
    /// border; the AVX2 densification of a patch row gives the portable one's sums bit for bit.
    #[test]
    fn avx2_patch_paths_match_the_portable_ones_bit_for_bit() {
        if !wide(Isa::Avx2) {
            return;
        }
        let (w, h) = (53, 41);
        let i0 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32, y as f32));
        let i1 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32 - 0.7, y as f32 + 2.1));
        let (gx, gy) = gradient(&i0);
        let lvl = |wide| SearchLevel {
            i0: i0.data(),
            gx: gx.data(),
            gy: gy.data(),
            i1: Padded::new(&i1, 9),
            grid: Grid::new(w, h, 8, 3),
            wide,
        };
        let (fast, slow) = (lvl(true), lvl(false));
        let mut seed = 5u32;
        let mut next = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / (1u32 << 24) as f32
        };
        let bits = |e: (f32, f32, f32)| [e.0.to_bits(), e.1.to_bits(), e.2.to_bits()];
        for _ in 0..400 {
            let px = ((w - 8) as f32 * next()) as usize;
            let py = ((h - 8) as f32 * next()) as usize;
            let d = [40.0 * next() - 20.0, 40.0 * next() - 20.0];
            let gs = slow.constants(px, py).gsum;
            for grad in [false, true] {
                let a = Isa::Avx2.run(|| fast.eval::<8>(px, py, d, gs, grad));
                let b = Isa::Scalar.run(|| slow.eval::<8>(px, py, d, gs, grad));
                assert_eq!(bits(a), bits(b), "({px}, {py}) {d:?} {grad}");
            }
            // One patch row of the densification.
            let row = |o: usize| (0..9).map(|c| i1.data()[o + c]).collect::<Vec<f32>>();
            let (r0, r1) = (row(py * w + px), row((py + 1) * w + px));
            let t0: Vec<f32> = (0..8)
                .map(|c| i0.data()[py * w + px + c] + 30.0 * next())
                .collect();
            let k = [next(), next(), 8.0 * next() - 4.0, 8.0 * next() - 4.0];
            let init: Vec<f32> = (0..24).map(|_| next()).collect();
            let (mut ru, mut rv, mut sw) = (
                init[..8].to_vec(),
                init[8..16].to_vec(),
                init[16..].to_vec(),
            );
            // SAFETY: the CPU has AVX2 (checked above).
            unsafe { densify8_avx2(&r0, &r1, &t0, k, &mut ru, &mut rv, &mut sw) };
            for c in 0..8 {
                let a = r0[c] + k[0] * (r0[c + 1] - r0[c]);
                let b = r1[c] + k[0] * (r1[c + 1] - r1[c]);
                let diff = a + k[1] * (b - a) - t0[c];
                let wt = 1.0 / diff.abs().max(1.0);
                let want = [
                    init[c] + wt * k[2],
                    init[8 + c] + wt * k[3],
                    init[16 + c] + wt,
                ];
                assert_eq!(
                    [ru[c].to_bits(), rv[c].to_bits(), sw[c].to_bits()],
                    want.map(f32::to_bits),
                    "densify lane {c}"
                );
            }
        }
    }

    /// The patch search with the 8-lane evaluation on every tier lands on the runtime-size
    /// search's vectors (scalar tier) on a smooth translation, on odd sizes.
    #[test]
    fn fixed_patch_search_matches_the_runtime_one_on_every_tier() {
        for (w, h, tu, tv) in [
            (61usize, 43usize, 1.3f32, -0.7f32),
            (8, 8, 0.4, 0.2),
            (19, 11, -2.2, 0.9),
        ] {
            let i0 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32, y as f32));
            let i1 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32 - tu, y as f32 - tv));
            let zero = Image::zeros(w, h, 1);
            let p = DisParams::default();
            let slow = inverse_search_on(Isa::Scalar, false, &i0, &i1, &zero, &zero, &p);
            for t in crate::kernels::cpu::available() {
                let fast = inverse_search_on(t, true, &i0, &i1, &zero, &zero, &p);
                assert_eq!(fast.flow.len(), slow.flow.len());
                for (k, (a, b)) in fast.flow.iter().zip(&slow.flow).enumerate() {
                    let e = (a[0] - b[0]).hypot(a[1] - b[1]);
                    assert!(e < 1e-2, "{t:?} {w}x{h} patch {k}: {a:?} vs {b:?}");
                }
            }
        }
    }

    /// One fused SOR pass gives two half sweeps' increments bit for bit, on every tier, for
    /// bands of 1, 2, 3, 5 and all rows, on odd sizes and 1- and 2-row or -column frames.
    #[test]
    fn fused_sor_pass_matches_two_half_sweeps() {
        let mut seed = 11u32;
        let mut next = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / (1u32 << 24) as f32
        };
        for (w, h) in [
            (37usize, 29usize),
            (16, 3),
            (5, 5),
            (7, 1),
            (1, 6),
            (9, 2),
            (2, 7),
        ] {
            let n = w * h;
            let mut plane = |lo: f32, hi: f32| (0..n).map(|_| lo + (hi - lo) * next()).collect();
            let sys = System {
                a11: plane(0.05, 0.5),
                a12: plane(-0.5, 0.5),
                a22: plane(0.05, 0.5),
                b1: plane(-2.0, 2.0),
                b2: plane(-2.0, 2.0),
            };
            let sw: Vec<f32> = plane(0.0, 3.0);
            let du0: Vec<f32> = plane(-1.0, 1.0);
            let dv0: Vec<f32> = plane(-1.0, 1.0);
            for t in crate::kernels::cpu::available() {
                let (mut ru, mut rv) = (du0.clone(), dv0.clone());
                let (mut su, mut sv) = (vec![0.0f32; n], vec![0.0f32; n]);
                for colour in 0..2 {
                    let src = Incr { du: &ru, dv: &rv };
                    sor_half(t, src, &mut su, &mut sv, &sys, &sw, w, h, colour);
                    std::mem::swap(&mut ru, &mut su);
                    std::mem::swap(&mut rv, &mut sv);
                }
                for band in [1, 2, 3, 5, h] {
                    for serial in [false, true] {
                        let (mut du, mut dv) = (du0.clone(), dv0.clone());
                        let (mut tu, mut tv) = (vec![0.0f32; n], vec![0.0f32; n]);
                        sor_pass(
                            t, &mut du, &mut dv, &mut tu, &mut tv, &sys, &sw, w, h, band, serial,
                        );
                        for i in 0..n {
                            assert_eq!(
                                (du[i].to_bits(), dv[i].to_bits()),
                                (ru[i].to_bits(), rv[i].to_bits()),
                                "{t:?} {w}x{h} band {band} serial {serial} pixel {i}"
                            );
                        }
                    }
                }
            }
        }
    }

    /// The structure-of-arrays refinement gives the old interleaved one's flow on every tier (to
    /// rounding: reciprocals multiplied where the reference divides), on odd sizes, a
    /// 3-row-thin frame and one large enough for the parallel passes.
    #[test]
    fn refinement_matches_the_interleaved_reference() {
        for (w, h) in [(37usize, 29usize), (16, 3), (5, 5), (131, 71)] {
            assert_eq!(w * h >= SERIAL_PIXELS, (w, h) == (131, 71));
            let i0 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32, y as f32));
            let i1 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32 - 1.1, y as f32 - 0.6));
            let u0 = Image::from_fn(w, h, 1, |x, y, _| 0.8 + 0.01 * x as f32 - 0.02 * y as f32);
            let v0 = Image::from_fn(w, h, 1, |x, _, _| 0.3 + 0.015 * x as f32);
            let p = DisParams::default();
            let (mut ub, mut vb) = (u0.clone(), v0.clone());
            reference::refine(&i0, &i1, &mut ub, &mut vb, &p);
            for t in crate::kernels::cpu::available() {
                let (mut ua, mut va) = (u0.clone(), v0.clone());
                refine_on(t, &i0, &i1, &mut ua, &mut va, &p);
                let mut moved = 0.0f32;
                for i in 0..w * h {
                    let e = (ua.data()[i] - ub.data()[i]).hypot(va.data()[i] - vb.data()[i]);
                    assert!(e < 1e-3, "{t:?} {w}x{h} pixel {i}: {e}");
                    moved = moved.max((ua.data()[i] - u0.data()[i]).abs());
                }
                assert!(moved > 1e-3, "{t:?} {w}x{h}: the refinement did nothing");
            }
        }
    }
}
