//! Two-view epipolar geometry: `dst^T F src = 0`.
//!
//! - [`fit_fundamental`]: Hartley's normalised eight-point algorithm: each match gives the row
//!   `[u x, u y, u, v x, v y, v, x, y, 1]` (src `(x, y)`, dst `(u, v)`, normalised); `F_n` is
//!   the smallest eigenvector of `A^T A`, made rank 2 by zeroing its smallest singular value,
//!   and `F = T_dst^T F_n T_src`, scaled to unit Frobenius norm.
//! - [`fit_essential`]: the same on `K^-1`-normalised points, then the singular values set to
//!   `(1, 1, 0) / sqrt 2` (the closest essential matrix in Frobenius norm).
//! - [`sampson_distance`]: the first-order geometric error of a match (pixels),
//!   `|x'^T F x| / sqrt((Fx)_1^2 + (Fx)_2^2 + (F^T x')_1^2 + (F^T x')_2^2)`;
//!   [`epipolar_distance`]: the mean distance of each point to the other's epipolar line.

use nalgebra::{Matrix3, Vector3};

use super::normalize::{apply_affine, hartley};
use super::transform::{NormalEquations, check_not_collinear};
use super::{FitError, Point};

/// A matrix fitted in normalised coordinates and the `src` and `dst` normalisations.
type Normalized = (Matrix3<f64>, Matrix3<f64>, Matrix3<f64>);

fn eight_point_normalized(src: &[Point], dst: &[Point]) -> Result<Normalized, FitError> {
    check_not_collinear(src, "src")?;
    check_not_collinear(dst, "dst")?;
    let ts = hartley(src, "src")?;
    let td = hartley(dst, "dst")?;
    let mut eq = NormalEquations::<9>::new();
    for (s, d) in src.iter().zip(dst) {
        let [x, y] = apply_affine(&ts, *s);
        let [u, v] = apply_affine(&td, *d);
        eq.add_row(&[u * x, u * y, u, v * x, v * y, v, x, y, 1.0]);
    }
    let f = eq.null_vector().ok_or_else(|| FitError::Degenerate {
        field: "src",
        reason: "the matches do not determine a fundamental matrix (a planar scene or too few distinct points; fit a homography)".into(),
    })?;
    Ok((Matrix3::from_row_slice(f.as_slice()), ts, td))
}

/// `m` with its singular values replaced by `f(sigma)`.
fn with_singular_values(m: Matrix3<f64>, f: impl Fn(Vector3<f64>) -> Vector3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u.expect("asked for U"), svd.v_t.expect("asked for V^T"));
    // nalgebra sorts singular values in descending order.
    u * Matrix3::from_diagonal(&f(svd.singular_values)) * vt
}

fn unit(m: Matrix3<f64>) -> Matrix3<f64> {
    let n = m.norm();
    let m = m / n;
    if m[(2, 2)] < 0.0 { -m } else { m }
}

fn check_finite(m: Matrix3<f64>, field: &'static str) -> Result<Matrix3<f64>, FitError> {
    if m.iter().all(|v| v.is_finite()) && m.norm() > 0.0 {
        Ok(m)
    } else {
        Err(FitError::Degenerate {
            field,
            reason: "the fitted matrix is not finite".into(),
        })
    }
}

/// Fundamental matrix by the normalised eight-point algorithm with rank-2 enforcement (module
/// docs). Needs 8 or more matches not all on one plane of the scene.
pub fn fit_fundamental(src: &[Point], dst: &[Point]) -> Result<Matrix3<f64>, FitError> {
    let (fnorm, ts, td) = eight_point_normalized(src, dst)?;
    let f2 = with_singular_values(fnorm, |s| Vector3::new(s[0], s[1], 0.0));
    check_finite(unit(td.transpose() * f2 * ts), "src")
}

/// `K^-1` applied to every point.
fn normalize_by_k(k_inv: &Matrix3<f64>, pts: &[Point]) -> Vec<Point> {
    pts.iter()
        .map(|p| {
            let v = k_inv * Vector3::new(p[0], p[1], 1.0);
            [v[0] / v[2], v[1] / v[2]]
        })
        .collect()
}

/// Checks and inverts a camera matrix `K`.
pub fn invert_k(k: &Matrix3<f64>) -> Result<Matrix3<f64>, FitError> {
    let bad = |reason: &str| FitError::Degenerate {
        field: "K",
        reason: reason.into(),
    };
    if !k.iter().all(|v| v.is_finite()) {
        return Err(bad("must be finite"));
    }
    if k[(2, 0)] != 0.0 || k[(2, 1)] != 0.0 || k[(1, 0)] != 0.0 || k[(2, 2)] == 0.0 {
        return Err(bad(
            "must be upper triangular [[fx, s, cx], [0, fy, cy], [0, 0, 1]]",
        ));
    }
    if !(k[(0, 0)] > 0.0 && k[(1, 1)] > 0.0) {
        return Err(bad("fx and fy must be positive"));
    }
    k.try_inverse().ok_or_else(|| bad("must be invertible"))
}

/// Essential matrix for cameras of intrinsics `k` (both views): the eight-point algorithm on
/// `K^-1`-normalised points, singular values set to `(1, 1, 0) / sqrt 2`.
pub fn fit_essential(
    src: &[Point],
    dst: &[Point],
    k: &Matrix3<f64>,
) -> Result<Matrix3<f64>, FitError> {
    let k_inv = invert_k(k)?;
    let s = normalize_by_k(&k_inv, src);
    let d = normalize_by_k(&k_inv, dst);
    let (en, ts, td) = eight_point_normalized(&s, &d)?;
    let e = td.transpose() * en * ts;
    let e = with_singular_values(e, |_| {
        Vector3::new(1.0, 1.0, 0.0) / std::f64::consts::SQRT_2
    });
    check_finite(unit(e), "src")
}

/// `F = K^-T E K^-1`: the fundamental matrix of an essential matrix for intrinsics `k`.
pub fn fundamental_from_essential(
    e: &Matrix3<f64>,
    k: &Matrix3<f64>,
) -> Result<Matrix3<f64>, FitError> {
    let k_inv = invert_k(k)?;
    Ok(k_inv.transpose() * e * k_inv)
}

/// Sampson distance (px) of the match `s -> d` under `F` (module docs); infinite when both
/// epipolar lines vanish.
#[inline]
pub fn sampson_distance(f: &Matrix3<f64>, s: Point, d: Point) -> f64 {
    let x = Vector3::new(s[0], s[1], 1.0);
    let xp = Vector3::new(d[0], d[1], 1.0);
    let fx = f * x;
    let ftxp = f.transpose() * xp;
    let e = xp.dot(&fx);
    let den = fx[0] * fx[0] + fx[1] * fx[1] + ftxp[0] * ftxp[0] + ftxp[1] * ftxp[1];
    if den > 0.0 {
        e.abs() / den.sqrt()
    } else if e == 0.0 {
        0.0
    } else {
        f64::INFINITY
    }
}

/// The mean of the distance of `d` to the line `F s` and of `s` to the line `F^T d` (px).
pub fn epipolar_distance(f: &Matrix3<f64>, s: Point, d: Point) -> f64 {
    let x = Vector3::new(s[0], s[1], 1.0);
    let xp = Vector3::new(d[0], d[1], 1.0);
    let l2 = f * x;
    let l1 = f.transpose() * xp;
    let e = xp.dot(&l2).abs();
    0.5 * (e / l2[0].hypot(l2[1]) + e / l1[0].hypot(l1[1]))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::kernels::geometry::rng::Rng;
    use nalgebra::{Rotation3, Vector3};

    /// Two cameras `K [I | 0]` and `K [R | t]` looking at random points in front of both:
    /// `(K, R, t, src, dst)`.
    #[allow(clippy::type_complexity)]
    pub fn two_views(
        n: usize,
        seed: u64,
    ) -> (
        Matrix3<f64>,
        Matrix3<f64>,
        Vector3<f64>,
        Vec<Point>,
        Vec<Point>,
    ) {
        let k = Matrix3::new(800.0, 0.0, 320.0, 0.0, 780.0, 240.0, 0.0, 0.0, 1.0);
        let r = *Rotation3::from_euler_angles(0.05, -0.2, 0.03).matrix();
        let t = Vector3::new(1.0, 0.1, 0.2);
        let mut rng = Rng::new(seed);
        let (mut src, mut dst) = (Vec::new(), Vec::new());
        while src.len() < n {
            let p = Vector3::new(
                rng.uniform() * 8.0 - 4.0,
                rng.uniform() * 6.0 - 3.0,
                6.0 + rng.uniform() * 8.0,
            );
            let q = r * p + t;
            let a = k * p;
            let b = k * q;
            let (a, b) = ([a[0] / a[2], a[1] / a[2]], [b[0] / b[2], b[1] / b[2]]);
            if q[2] > 0.5
                && (0.0..640.0).contains(&a[0])
                && (0.0..480.0).contains(&a[1])
                && (0.0..640.0).contains(&b[0])
                && (0.0..480.0).contains(&b[1])
            {
                src.push(a);
                dst.push(b);
            }
        }
        (k, r, t, src, dst)
    }

    fn skew(t: &Vector3<f64>) -> Matrix3<f64> {
        Matrix3::new(0.0, -t[2], t[1], t[2], 0.0, -t[0], -t[1], t[0], 0.0)
    }

    #[test]
    fn eight_point_is_exact_on_noise_free_views() {
        for n in [8, 9, 60] {
            let (k, r, t, src, dst) = two_views(n, 11);
            let f = fit_fundamental(&src, &dst).unwrap();
            let truth = unit(
                k.try_inverse().unwrap().transpose() * skew(&t) * r * k.try_inverse().unwrap(),
            );
            assert!((f - truth).norm() < 1e-7, "n {n}: {f} vs {truth}");
            assert!(f.determinant().abs() < 1e-12);
            for (s, d) in src.iter().zip(&dst) {
                assert!(sampson_distance(&f, *s, *d) < 1e-6);
            }
            let e = fit_essential(&src, &dst, &k).unwrap();
            let e_true = unit(skew(&t) * r);
            assert!((e - e_true).norm() < 1e-7, "n {n}: {e} vs {e_true}");
            let sv = e.svd(false, false).singular_values;
            assert!((sv[0] - sv[1]).abs() < 1e-12 && sv[2].abs() < 1e-12);
        }
    }

    #[test]
    fn planar_scenes_are_degenerate_for_f() {
        // All points on one scene plane: dst = H src, and F is not determined.
        let h = Matrix3::new(0.9, 0.05, 20., -0.1, 1.1, 7., 2e-4, -1e-4, 1.);
        let src: Vec<Point> = (0..20)
            .map(|i| [(i * 37 % 300) as f64, (i * 91 % 200) as f64])
            .collect();
        let dst: Vec<Point> = src
            .iter()
            .map(|&p| super::super::normalize::apply_homography(&h, p).unwrap())
            .collect();
        assert!(matches!(
            fit_fundamental(&src, &dst),
            Err(FitError::Degenerate { .. })
        ));
        assert!(invert_k(&Matrix3::zeros()).is_err());
    }
}
