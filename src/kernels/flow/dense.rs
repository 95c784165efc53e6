//! Dense flow: the entry point [`dense_flow`] and the two classical methods (pyramidal dense
//! Lucas-Kanade and Horn-Schunck with warping). The default `accurate` method lives in
//! [`super::classic`].
//!
//! Convention: the result is a 2-channel image `(u, v)` in pixels such that
//! `frame1(x, y)` matches `frame2(x + u, y + v)`. Colour frames are converted to gray (channel
//! mean); intensities are used in 8-bit units (image value x 255), the units of the defaults.

use rayon::prelude::*;

use super::classic::{AccurateParams, accurate_flow, linearise};
use super::dis::{DisParams, dis_flow};
use super::lk::prepare_pair;
use super::pyramid::{gaussian_blur, gradient, median_filter, pyramid, resize_flow, separable};

use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};

/// Largest flow update of one dense Lucas-Kanade iteration (pixels at the current level).
const MAX_STEP: f32 = 1.0;

/// Accepted pyramid `levels` of both dense methods (ratio 0.5).
pub const LEVELS: Range = Range::int(1, 10);
/// Accepted dense Lucas-Kanade `window` side (odd as well).
pub const LK_WINDOW: Range = Range::int(3, 63);
/// Accepted dense Lucas-Kanade `iterations` per level.
pub const LK_ITERATIONS: Range = Range::int(1, 50);
/// Accepted dense Lucas-Kanade `ridge` (8-bit units squared).
pub const LK_RIDGE: Range = Range::closed(0.0, 1e6);
/// Accepted dense Lucas-Kanade `min_eigen` (8-bit units squared).
pub const LK_MIN_EIGEN: Range = Range::closed(0.0, 1e6);
/// Accepted Horn-Schunck smoothness weight `alpha` (intensities in 8-bit units).
pub const HS_ALPHA: Range = Range::closed(1e-3, 1e6);
/// Accepted Horn-Schunck `warps` per level.
pub const HS_WARPS: Range = Range::int(1, 20);
/// Accepted Horn-Schunck Jacobi `iterations` per warp.
pub const HS_ITERATIONS: Range = Range::int(1, 10_000);

/// Settings of the pyramidal dense Lucas-Kanade method.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseLkParams {
    /// Side of the square (box) integration window, odd, in [`LK_WINDOW`].
    pub window: usize,
    /// Maximum pyramid levels (ratio 0.5), in [`LEVELS`].
    pub levels: usize,
    /// Warped Gauss-Newton iterations per level, in [`LK_ITERATIONS`].
    pub iterations: usize,
    /// Ridge added to the diagonal of the per-pixel-mean normal matrix (8-bit units squared).
    pub ridge: f32,
    /// Pixels whose smallest mean eigenvalue is below this keep the coarser estimate.
    pub min_eigen: f32,
}

impl Default for DenseLkParams {
    fn default() -> Self {
        Self {
            window: 15,
            levels: 4,
            iterations: 3,
            ridge: 0.01,
            min_eigen: 1e-3,
        }
    }
}

/// Settings of Horn-Schunck with coarse-to-fine warping.
#[derive(Clone, Debug, PartialEq)]
pub struct HornSchunckParams {
    /// Smoothness weight `alpha` of `(I_x u + I_y v + I_t)^2 + alpha (|grad u|^2 + |grad v|^2)`
    /// (intensities in 8-bit units), in [`HS_ALPHA`].
    pub alpha: f32,
    /// Maximum pyramid levels (ratio 0.5), in [`LEVELS`].
    pub levels: usize,
    /// Warps per level, in [`HS_WARPS`].
    pub warps: usize,
    /// Jacobi iterations of the Horn-Schunck update per warp, in [`HS_ITERATIONS`].
    pub iterations: usize,
}

impl Default for HornSchunckParams {
    fn default() -> Self {
        Self {
            alpha: 100.0,
            levels: 5,
            warps: 3,
            iterations: 150,
        }
    }
}

/// The dense method and its settings.
#[derive(Clone, Debug, PartialEq)]
pub enum DenseMethod {
    /// Robust Classic+NL-style variational flow (the default; most accurate).
    Accurate(AccurateParams),
    /// Horn-Schunck, coarse-to-fine with warping.
    HornSchunck(HornSchunckParams),
    /// Windowed Lucas-Kanade at every pixel, coarse-to-fine with warping.
    LucasKanade(DenseLkParams),
    /// Dense inverse search (the `fast` method): patch search, densification, variational
    /// refinement, coarse-to-fine.
    Dis(DisParams),
}

impl Default for DenseMethod {
    fn default() -> Self {
        DenseMethod::Accurate(AccurateParams::default())
    }
}

/// Settings of [`dense_flow`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DenseFlowParams {
    /// Which method, with its settings.
    pub method: DenseMethod,
}

/// Dense optical flow from `f1` to `f2` (same size; 1, 3 or 4 channels, values in [0, 1] for
/// 8-bit data). Returns a 2-channel `(u, v)` image: `f1(x, y) ~ f2(x + u, y + v)`.
pub fn dense_flow(
    f1: &Image,
    f2: &Image,
    params: &DenseFlowParams,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    let (g1, g2) = prepare_pair(f1, f2)?;
    let (u, v) = match &params.method {
        DenseMethod::Accurate(p) => accurate_flow(&g1, &g2, p, stop)?,
        DenseMethod::HornSchunck(p) => horn_schunck(&g1, &g2, p, stop)?,
        DenseMethod::LucasKanade(p) => dense_lk(&g1, &g2, p, stop)?,
        DenseMethod::Dis(p) => dis_flow(&g1, &g2, p, stop)?,
    };
    Image::merge(&[u, v])
}

/// Horn-Schunck on 8-bit-unit gray frames. Per warp, with `(u0, v0)` the current flow and the
/// linearisation `I_t + I_x du + I_y dv`, Jacobi iterations of the Euler-Lagrange equations
/// `u = u_bar - I_x (I_x (u_bar - u0) + I_y (v_bar - v0) + I_t) / (4 alpha + I_x^2 + I_y^2)`
/// (`u_bar` the 4-neighbour mean; at borders the mean of the existing neighbours).
pub(crate) fn horn_schunck(
    g1: &Image,
    g2: &Image,
    p: &HornSchunckParams,
    stop: Stop<'_>,
) -> Result<(Image, Image), KernelError> {
    HS_ALPHA.check("alpha", p.alpha)?;
    LEVELS.check("levels", p.levels)?;
    HS_WARPS.check("warps", p.warps)?;
    HS_ITERATIONS.check("iterations", p.iterations)?;
    let s1 = gaussian_blur(g1, 1.0);
    let s2 = gaussian_blur(g2, 1.0);
    let pyr1 = pyramid(&s1, 0.5, p.levels, 8);
    let pyr2 = pyramid(&s2, 0.5, pyr1.len(), 8);
    let levels = pyr1.len().min(pyr2.len());
    let mut u = Image::zeros(pyr1[levels - 1].width(), pyr1[levels - 1].height(), 1);
    let mut v = u.clone();
    for l in (0..levels).rev() {
        let (i1, i2) = (&pyr1[l], &pyr2[l]);
        let (w, h) = i1.dims();
        if u.dims() != (w, h) {
            (u, v) = resize_flow(&u, &v, w, h);
        }
        let g = gradient(i1);
        for _ in 0..p.warps {
            stop.check()?;
            let lin = linearise(i1, &g, i2, &u, &v, false);
            let (u0, v0) = (u.data().to_vec(), v.data().to_vec());
            let mut cu = u0.clone();
            let mut cv = v0.clone();
            let mut nu = vec![0.0f32; w * h];
            let mut nv = vec![0.0f32; w * h];
            for it in 0..p.iterations {
                if it % 16 == 0 {
                    stop.check()?;
                }
                nu.par_chunks_mut(w)
                    .zip(nv.par_chunks_mut(w))
                    .enumerate()
                    .for_each(|(y, (ru, rv))| {
                        for x in 0..w {
                            let i = y * w + x;
                            let (mut su, mut sv, mut k) = (0.0f32, 0.0f32, 0.0f32);
                            let mut add = |j: usize| {
                                su += cu[j];
                                sv += cv[j];
                                k += 1.0;
                            };
                            if x > 0 {
                                add(i - 1);
                            }
                            if x + 1 < w {
                                add(i + 1);
                            }
                            if y > 0 {
                                add(i - w);
                            }
                            if y + 1 < h {
                                add(i + w);
                            }
                            let (ub, vb) = (su / k, sv / k);
                            let (ix, iy) = (lin.ix[i], lin.iy[i]);
                            let r = ix * (ub - u0[i]) + iy * (vb - v0[i]) + lin.it[i];
                            let den = 4.0 * p.alpha + ix * ix + iy * iy;
                            ru[x] = ub - ix * r / den;
                            rv[x] = vb - iy * r / den;
                        }
                    });
                std::mem::swap(&mut cu, &mut nu);
                std::mem::swap(&mut cv, &mut nv);
            }
            u = Image::from_vec(w, h, 1, cu)?;
            v = Image::from_vec(w, h, 1, cv)?;
        }
    }
    Ok((u, v))
}

/// Dense Lucas-Kanade on 8-bit-unit gray frames: per level and iteration, warp frame 2,
/// linearise, sum `I_x^2, I_x I_y, I_y^2, I_x I_t, I_y I_t` over a box window and solve
/// `(M + ridge I) d = -b` per pixel (means over the window); pixels whose smallest eigenvalue
/// of `M` is below `min_eigen` keep their flow; each step is limited to 1 pixel and the flow
/// is 3x3 median filtered after each iteration.
pub(crate) fn dense_lk(
    g1: &Image,
    g2: &Image,
    p: &DenseLkParams,
    stop: Stop<'_>,
) -> Result<(Image, Image), KernelError> {
    LK_WINDOW.check("window", p.window)?;
    if p.window.is_multiple_of(2) {
        return Err(KernelError::invalid(
            "window",
            format!("must be odd, got {}", p.window),
        ));
    }
    LEVELS.check("levels", p.levels)?;
    LK_ITERATIONS.check("iterations", p.iterations)?;
    LK_RIDGE.check("ridge", p.ridge)?;
    LK_MIN_EIGEN.check("min_eigen", p.min_eigen)?;
    let pyr1 = pyramid(g1, 0.5, p.levels, 8);
    let pyr2 = pyramid(g2, 0.5, pyr1.len(), 8);
    let levels = pyr1.len().min(pyr2.len());
    let mut u = Image::zeros(pyr1[levels - 1].width(), pyr1[levels - 1].height(), 1);
    let mut v = u.clone();
    let boxk = vec![1.0 / p.window as f32; p.window];
    for l in (0..levels).rev() {
        let (i1, i2) = (&pyr1[l], &pyr2[l]);
        let (w, h) = i1.dims();
        if u.dims() != (w, h) {
            (u, v) = resize_flow(&u, &v, w, h);
        }
        let g = gradient(i1);
        for _ in 0..p.iterations {
            stop.check()?;
            let lin = linearise(i1, &g, i2, &u, &v, false);
            let prod = |f: &dyn Fn(usize) -> f32| {
                let img = Image::from_vec(w, h, 1, (0..w * h).map(f).collect()).expect("size");
                separable(&img, &boxk)
            };
            let m11 = prod(&|i| lin.ix[i] * lin.ix[i]);
            let m12 = prod(&|i| lin.ix[i] * lin.iy[i]);
            let m22 = prod(&|i| lin.iy[i] * lin.iy[i]);
            let b1 = prod(&|i| lin.ix[i] * lin.it[i]);
            let b2 = prod(&|i| lin.iy[i] * lin.it[i]);
            for i in 0..w * h {
                let (a, b, c) = (m11.data()[i], m12.data()[i], m22.data()[i]);
                let min_eig = 0.5 * (a + c - ((a - c).powi(2) + 4.0 * b * b).sqrt());
                if min_eig < p.min_eigen {
                    continue;
                }
                let (a, c) = (a + p.ridge, c + p.ridge);
                let det = a * c - b * b;
                let (r1, r2) = (-b1.data()[i], -b2.data()[i]);
                let (mut du, mut dv) = ((c * r1 - b * r2) / det, (a * r2 - b * r1) / det);
                // Trust region: one Gauss-Newton step moves at most `max_step` pixels.
                let n = du.hypot(dv);
                if n > MAX_STEP {
                    du *= MAX_STEP / n;
                    dv *= MAX_STEP / n;
                }
                u.data_mut()[i] += du;
                v.data_mut()[i] += dv;
            }
            // A 3x3 median between iterations removes isolated divergent estimates.
            (u, v) = (median_filter(&u, 1), median_filter(&v, 1));
        }
    }
    Ok((u, v))
}

/// Estimated peak memory (bytes) of [`dense_flow`] on two `width x height` frames of `channels`
/// channels, beyond the inputs: f32 planes per pixel of the finest level (gray frames, their
/// pyramids, gradients, linearisation terms, flow and increments, weights), the coarser
/// levels adding a third, plus the 2-channel answer.
pub fn peak_bytes(width: usize, height: usize, channels: usize, params: &DenseFlowParams) -> u64 {
    let mut planes: u64 = match &params.method {
        DenseMethod::Accurate(_) => 32,
        DenseMethod::HornSchunck(_) | DenseMethod::LucasKanade(_) => 24,
        // Full size: the level-0 copies of both frames, the blurred frames of the first
        // pyramid step, the resized flow and the answer; the processed levels (a quarter size
        // and less) add about 20 planes of a quarter.
        DenseMethod::Dis(_) => 12,
    };
    if channels > 1 {
        // The two gray conversions.
        planes += 2;
    }
    let px = (width as u64).saturating_mul(height as u64);
    px.saturating_mul(4).saturating_mul(planes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::flow::evaluate;

    fn pattern(x: f32, y: f32) -> f32 {
        0.5 + 0.18 * (0.31 * x).sin() * (0.23 * y).cos()
            + 0.12 * (0.13 * x + 0.17 * y).sin()
            + 0.08 * (0.07 * x - 0.29 * y).cos()
    }

    /// frame2 = frame1 moved by the flow field `f`: `frame2(p + f(p)) = frame1(p)`, built as
    /// `frame2(q) = pattern(q - f(q))` (first order exact for smooth `f`).
    fn pair(w: usize, h: usize, f: &dyn Fn(f32, f32) -> (f32, f32)) -> (Image, Image, Image) {
        let f1 = Image::from_fn(w, h, 1, |x, y, _| pattern(x as f32, y as f32));
        let f2 = Image::from_fn(w, h, 1, |x, y, _| {
            // Invert q = p + f(p) by fixed-point iteration.
            let (qx, qy) = (x as f32, y as f32);
            let (mut px, mut py) = (qx, qy);
            for _ in 0..20 {
                let (u, v) = f(px, py);
                px = qx - u;
                py = qy - v;
            }
            pattern(px, py)
        });
        let gt = Image::from_fn(w, h, 2, |x, y, c| {
            let (u, v) = f(x as f32, y as f32);
            if c == 0 { u } else { v }
        });
        (f1, f2, gt)
    }

    fn interior_epe(flow: &Image, gt: &Image, m: usize) -> f64 {
        let (w, h) = gt.dims();
        let crop = |img: &Image| {
            Image::from_fn(w - 2 * m, h - 2 * m, 2, |x, y, c| img.get(x + m, y + m, c))
        };
        evaluate(&crop(flow), &crop(gt)).epe
    }

    fn methods() -> Vec<(&'static str, DenseMethod, f64)> {
        vec![
            (
                "horn-schunck",
                DenseMethod::HornSchunck(HornSchunckParams::default()),
                0.05,
            ),
            (
                "lucas-kanade",
                DenseMethod::LucasKanade(DenseLkParams::default()),
                0.05,
            ),
            (
                "accurate",
                DenseMethod::Accurate(AccurateParams::default()),
                0.05,
            ),
        ]
    }

    #[test]
    fn dense_methods_recover_a_translation() {
        let (f1, f2, gt) = pair(96, 80, &|_, _| (2.4, -1.3));
        for (name, m, tol) in methods() {
            let flow = dense_flow(&f1, &f2, &DenseFlowParams { method: m }, Stop::never()).unwrap();
            let e = interior_epe(&flow, &gt, 10);
            assert!(e < tol, "{name}: interior EPE {e}");
        }
    }

    #[test]
    fn dense_methods_recover_a_rotation() {
        // Rotation by 3 degrees about the centre: up to ~2.5 px at the corners.
        let (cx, cy, t) = (48.0f32, 40.0f32, 3.0f32.to_radians());
        let rot = move |x: f32, y: f32| {
            let (dx, dy) = (x - cx, y - cy);
            (
                t.cos() * dx - t.sin() * dy - dx,
                t.sin() * dx + t.cos() * dy - dy,
            )
        };
        let (f1, f2, gt) = pair(96, 80, &rot);
        for (name, m, tol) in methods() {
            let flow = dense_flow(&f1, &f2, &DenseFlowParams { method: m }, Stop::never()).unwrap();
            let e = interior_epe(&flow, &gt, 10);
            assert!(e < 2.0 * tol, "{name}: interior EPE {e}");
        }
    }

    #[test]
    fn rejects_bad_inputs() {
        let a = Image::zeros(16, 16, 1);
        let b = Image::zeros(15, 16, 1);
        assert!(dense_flow(&a, &b, &DenseFlowParams::default(), Stop::never()).is_err());
        let p = DenseFlowParams {
            method: DenseMethod::HornSchunck(HornSchunckParams {
                alpha: -1.0,
                ..HornSchunckParams::default()
            }),
        };
        assert!(matches!(
            dense_flow(&a, &a, &p, Stop::never()),
            Err(KernelError::Invalid { .. })
        ));
    }
}
