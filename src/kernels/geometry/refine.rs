//! Sub-pixel refinement of homography matches by patch alignment.
//!
//! A keypoint found on a coarse pyramid level is only known to about half of that level's
//! pixel, `0.5 * 1.2^level` px in the input: the matched positions carry that noise into the
//! fit. Given a homography `H` (`b ~ H a`) good to a few pixels, every inlier `(p, q)` is
//! re-measured in `b` instead: the template is `a` resampled through `H^-1` on the
//! `(2r + 1)^2` grid around the prediction `q0 = H p`,
//!
//! `T(u) = A(H^-1 (q0 + u))`, `u in [-r, r]^2`,
//!
//! and the shift `t` of `b` that best explains it, with a gain and a bias for lighting,
//!
//! `min_{t, alpha, beta} sum_u (B(q0 + t + u) - alpha T(u) - beta)^2`,
//!
//! is found by Gauss-Newton (inverse compositional on zero-mean, unit-norm patches, which
//! takes the gain and the bias out exactly: see [`refine_point`]). The refined correspondence is `(p, q0 + t)`: the position `p` is
//! kept exactly, only its image in `b` is measured. A match is dropped when the template is
//! flat (the smaller eigenvalue of the gradients' structure tensor), the patch leaves either
//! image, the shift runs past `max_shift` or the zero-mean normalised correlation of the
//! aligned patches stays under `min_zncc`. Coordinates are pixel centres, both images gray.

use nalgebra::Matrix3;
use rayon::prelude::*;

use super::Point;
use super::normalize::apply_homography as apply;
use crate::kernels::Image;
use crate::kernels::cpu::Isa;
use crate::kernels::flow::pyramid::bilinear;

/// Settings of [`refine_matches`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineParams {
    /// Patch radius `r`, px of `b` (the patch is `(2r + 1)^2`).
    pub radius: usize,
    /// Gauss-Newton iterations per match at most.
    pub iterations: usize,
    /// Largest shift from the prediction, px.
    pub max_shift: f64,
    /// Smallest zero-mean normalised correlation of the aligned patches.
    pub min_zncc: f64,
}

impl Default for RefineParams {
    fn default() -> Self {
        Self {
            radius: 6,
            iterations: 8,
            max_shift: 4.0,
            min_zncc: 0.8,
        }
    }
}

fn inside(img: &Image, p: [f64; 2], margin: f64) -> bool {
    p[0] >= margin
        && p[1] >= margin
        && p[0] <= (img.width() - 1) as f64 - margin
        && p[1] <= (img.height() - 1) as f64 - margin
}

/// The refined position in `b` of `p` of `a` under `h` (module docs), `None` when the match is
/// dropped. `a` and `b` are single-channel; `h_inv` is `h^-1`.
///
/// Solved in the inverse-compositional form on normalised patches: the template is made
/// zero-mean and unit-norm once, with its gradient (central differences on a grid one pixel
/// wider) and the 2x2 Gauss-Newton matrix of the shift; each iteration samples `b` once per
/// patch pixel, normalises that patch the same way (which removes gain and bias exactly) and
/// steps `t <- t - H^-1 sum grad T (B_hat - T_hat)`.
#[inline(always)]
pub fn refine_point(
    a: &Image,
    b: &Image,
    h: &Matrix3<f64>,
    h_inv: &Matrix3<f64>,
    p: Point,
    params: &RefineParams,
) -> Option<Point> {
    let r = params.radius as f64;
    let q0 = apply(h, p)?;
    if !inside(b, q0, r + params.max_shift + 2.0) {
        return None;
    }
    let n = 2 * params.radius + 1;
    let (ad, aw, ah) = (a.data(), a.width(), a.height());
    // The template on a grid one pixel wider on every side, for its gradient.
    let m = n + 2;
    let mut wide = Vec::with_capacity(m * m);
    for j in 0..m {
        for i in 0..m {
            let u = [q0[0] + i as f64 - r - 1.0, q0[1] + j as f64 - r - 1.0];
            let s = apply(h_inv, u)?;
            if !inside(a, s, 0.0) {
                return None;
            }
            wide.push(f64::from(bilinear(ad, aw, ah, s[0] as f32, s[1] as f32)));
        }
    }
    let mut template: Vec<f64> = (0..n * n)
        .map(|k| wide[(k / n + 1) * m + k % n + 1])
        .collect();
    let norm = normalise(&mut template)?;
    let mut grads = Vec::with_capacity(n * n);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for j in 1..=n {
        for i in 1..=n {
            let gx = 0.5 * (wide[j * m + i + 1] - wide[j * m + i - 1]) / norm;
            let gy = 0.5 * (wide[(j + 1) * m + i] - wide[(j - 1) * m + i]) / norm;
            grads.push([gx, gy]);
            sxx += gx * gx;
            sxy += gx * gy;
            syy += gy * gy;
        }
    }
    // A flat or one-dimensional patch cannot fix a 2-D shift (the template has unit norm, so
    // the bound is scale-free: about a 1/100 of a unit gradient's energy per pixel).
    let min_eig = 0.5 * ((sxx + syy) - ((sxx - syy).powi(2) + 4.0 * sxy * sxy).sqrt());
    if !(min_eig > 1e-2 / (n * n) as f64) {
        return None;
    }
    let det = sxx * syy - sxy * sxy;
    // A function, not a closure, so that it is inlined and compiled for the caller's tier
    // rather than the baseline: the patch of `b` at `q0 + t`, normalised.
    #[inline(always)]
    fn sample_at(
        b: &Image,
        q0: Point,
        r: f64,
        n: usize,
        t: [f64; 2],
        out: &mut Vec<f64>,
    ) -> Option<f64> {
        out.clear();
        for j in 0..n {
            for i in 0..n {
                let (x, y) = (q0[0] + t[0] + i as f64 - r, q0[1] + t[1] + j as f64 - r);
                out.push(f64::from(bilinear(
                    b.data(),
                    b.width(),
                    b.height(),
                    x as f32,
                    y as f32,
                )));
            }
        }
        normalise(out)
    }
    let sample = |t: [f64; 2], out: &mut Vec<f64>| sample_at(b, q0, r, n, t, out);
    let mut t = [0.0f64; 2];
    let mut patch = Vec::with_capacity(n * n);
    for _ in 0..params.iterations {
        sample(t, &mut patch)?;
        let (mut bx, mut by) = (0.0, 0.0);
        for ((g, tv), bv) in grads.iter().zip(&template).zip(&patch) {
            let e = bv - tv;
            bx += g[0] * e;
            by += g[1] * e;
        }
        let step = [(syy * bx - sxy * by) / det, (sxx * by - sxy * bx) / det];
        t = [t[0] - step[0], t[1] - step[1]];
        if !(t[0].hypot(t[1]) <= params.max_shift) {
            return None;
        }
        if step[0].hypot(step[1]) < 0.01 {
            break;
        }
    }
    sample(t, &mut patch)?;
    let zncc: f64 = template.iter().zip(&patch).map(|(a, b)| a * b).sum();
    (zncc >= params.min_zncc).then_some([q0[0] + t[0], q0[1] + t[1]])
}

/// Makes `v` zero-mean and of unit norm in place; its norm before (after the mean is
/// removed), `None` when it is flat.
#[inline(always)]
fn normalise(v: &mut [f64]) -> Option<f64> {
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let norm = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>().sqrt();
    if !(norm > 1e-9) {
        return None;
    }
    for x in v.iter_mut() {
        *x = (*x - mean) / norm;
    }
    Some(norm)
}

/// [`refine_point`] for every `points[i]` of `a`, in parallel: the refined position in `b` of
/// each, `None` where dropped. `a` and `b` single-channel; `h` must be invertible. Compiled for
/// the widest [`Isa`] tier (the same answers bit for bit: no fused or reordered arithmetic, only
/// `floor` as one instruction instead of a call).
pub fn refine_matches(
    a: &Image,
    b: &Image,
    h: &Matrix3<f64>,
    points: &[Point],
    params: &RefineParams,
) -> Vec<Option<Point>> {
    refine_matches_on(crate::kernels::cpu::isa(), a, b, h, points, params)
}

fn refine_matches_on(
    isa: Isa,
    a: &Image,
    b: &Image,
    h: &Matrix3<f64>,
    points: &[Point],
    params: &RefineParams,
) -> Vec<Option<Point>> {
    let Some(h_inv) = h.try_inverse() else {
        return vec![None; points.len()];
    };
    points
        .par_iter()
        .map(|&p| {
            isa.run(
                #[inline(always)]
                || refine_point(a, b, h, &h_inv, p, params),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth textured plane: a sum of sinusoids (band-limited, so bilinear sampling is
    /// close to exact).
    fn texture(x: f64, y: f64) -> f32 {
        (0.5 + 0.2 * (0.31 * x + 0.17 * y).sin()
            + 0.15 * (0.23 * x - 0.29 * y).cos()
            + 0.1 * (0.11 * x * 0.7 + 0.41 * y).sin()) as f32
    }

    fn warped(h_inv: &Matrix3<f64>, w: usize, hgt: usize, gain: f32, bias: f32) -> Image {
        Image::from_fn(w, hgt, 1, |x, y, _| {
            let s = apply(h_inv, [x as f64, y as f64]).unwrap();
            gain * texture(s[0], s[1]) + bias
        })
    }

    #[test]
    fn recovers_the_true_position_from_a_perturbed_homography() {
        let a = Image::from_fn(160, 120, 1, |x, y, _| texture(x as f64, y as f64));
        let truth = Matrix3::new(0.95, 0.08, 6.0, -0.05, 1.02, 4.0, 1e-4, -5e-5, 1.0);
        // b is a seen through the true homography, under another gain and bias.
        let b = warped(&truth.try_inverse().unwrap(), 170, 130, 0.8, 0.1);
        // The estimate is off by about 1.5 px.
        let guess = Matrix3::new(1.0, 0.0, 1.2, 0.0, 1.0, -0.9, 0.0, 0.0, 1.0) * truth;
        let points: Vec<Point> = (0..6)
            .flat_map(|i| (0..4).map(move |j| [30.0 + 18.0 * i as f64, 30.0 + 18.0 * j as f64]))
            .collect();
        let refined = refine_matches(&a, &b, &guess, &points, &RefineParams::default());
        let mut kept = 0;
        for (p, q) in points.iter().zip(&refined) {
            let Some(q) = q else { continue };
            kept += 1;
            let t = apply(&truth, *p).unwrap();
            let e = (q[0] - t[0]).hypot(q[1] - t[1]);
            assert!(e < 0.05, "{p:?}: {q:?} vs {t:?} ({e:.3} px)");
        }
        assert!(kept >= 20, "kept {kept} of {}", points.len());
    }

    #[test]
    fn drops_flat_patches_and_patches_off_the_image() {
        let flat = Image::filled(80, 80, 1, 0.5);
        let h = Matrix3::identity();
        let r = refine_matches(&flat, &flat, &h, &[[40.0, 40.0]], &RefineParams::default());
        assert_eq!(r, vec![None]);
        let a = Image::from_fn(80, 80, 1, |x, y, _| texture(x as f64, y as f64));
        let r = refine_matches(
            &a,
            &a,
            &h,
            &[[2.0, 40.0], [40.0, 40.0]],
            &RefineParams::default(),
        );
        assert!(r[0].is_none());
        let q = r[1].unwrap();
        assert!(
            (q[0] - 40.0).abs() < 1e-3 && (q[1] - 40.0).abs() < 1e-3,
            "{q:?}"
        );
    }

    #[test]
    fn every_tier_refines_to_the_same_bits() {
        let a = Image::from_fn(160, 120, 1, |x, y, _| texture(x as f64, y as f64));
        let truth = Matrix3::new(0.95, 0.08, 6.0, -0.05, 1.02, 4.0, 1e-4, -5e-5, 1.0);
        let b = warped(&truth.try_inverse().unwrap(), 170, 130, 0.8, 0.1);
        let guess = Matrix3::new(1.0, 0.0, 1.2, 0.0, 1.0, -0.9, 0.0, 0.0, 1.0) * truth;
        let points: Vec<Point> = (0..9)
            .flat_map(|i| (0..7).map(move |j| [3.0 + 17.3 * i as f64, 2.0 + 16.9 * j as f64]))
            .collect();
        let p = RefineParams::default();
        let want = refine_matches_on(Isa::Scalar, &a, &b, &guess, &points, &p);
        assert!(want.iter().filter(|q| q.is_some()).count() >= 20);
        for isa in crate::kernels::cpu::available() {
            let got = refine_matches_on(isa, &a, &b, &guess, &points, &p);
            let bits = |v: &[Option<Point>]| -> Vec<Option<[u64; 2]>> {
                v.iter()
                    .map(|q| q.map(|q| [q[0].to_bits(), q[1].to_bits()]))
                    .collect()
            };
            assert_eq!(bits(&got), bits(&want), "{isa:?}");
        }
    }

    #[test]
    fn rejects_a_patch_that_does_not_correlate() {
        let a = Image::from_fn(80, 80, 1, |x, y, _| texture(x as f64, y as f64));
        // Unrelated content in b: a different texture.
        let b = Image::from_fn(80, 80, 1, |x, y, _| {
            texture(1.7 * y as f64 + 13.0, 0.6 * x as f64 - 5.0)
        });
        let r = refine_matches(
            &a,
            &b,
            &Matrix3::identity(),
            &[[40.0, 40.0]],
            &RefineParams::default(),
        );
        assert_eq!(r, vec![None]);
    }
}
