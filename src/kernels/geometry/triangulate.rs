//! Two-view triangulation: 3-D points from two projection matrices and matched image points.
//!
//! - Linear (DLT, Hartley-Zisserman 12.2): with `P^k` the rows of `P`, each view gives
//!   `x P^3 - P^1` and `y P^3 - P^2`; `X` is the smallest right singular vector of the 4 x 4
//!   system (rows scaled to unit norm), `X = [X, Y, Z, W]`.
//! - Midpoint: the point halfway along the shortest segment between the two back-projected
//!   rays `C + t M^-1 x` (`P = [M | p4]`, centre `C = -M^-1 p4`); needs finite cameras.
//!
//! `reprojection_error` is the mean over both views of the distance between the point's
//! projection and the measured point (px).

use nalgebra::{Matrix3, Matrix3x4, Matrix4, Vector3, Vector4};

use super::{FitError, Point};

/// Triangulation methods.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum TriangulationMethod {
    /// Linear DLT.
    #[default]
    Linear,
    /// Midpoint of the closest approach of the two rays.
    Midpoint,
}

/// A triangulated point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Triangulated {
    /// `[X, Y, Z]`, or `None` at infinity (`W` negligible).
    pub point: Option<[f64; 3]>,
    /// Mean reprojection error over the two views (px), `None` at infinity.
    pub reprojection_error: Option<f64>,
}

/// Checks a projection matrix: finite, rank 3.
pub fn check_camera(p: &Matrix3x4<f64>, field: &'static str) -> Result<(), FitError> {
    let bad = |reason: &str| FitError::Degenerate {
        field,
        reason: reason.into(),
    };
    if !p.iter().all(|v| v.is_finite()) {
        return Err(bad("entries must be finite"));
    }
    let sv = p.svd(false, false).singular_values;
    if !(sv.min() > 1e-12 * sv.max()) {
        return Err(bad("must have rank 3"));
    }
    Ok(())
}

fn project(p: &Matrix3x4<f64>, x: &Vector4<f64>) -> Option<Point> {
    let v = p * x;
    (v[2].abs() > 1e-300).then(|| [v[0] / v[2], v[1] / v[2]])
}

fn finish(
    p1: &Matrix3x4<f64>,
    p2: &Matrix3x4<f64>,
    x: Vector4<f64>,
    a: Point,
    b: Point,
) -> Triangulated {
    let n = x.norm();
    if !(x[3].abs() > 1e-12 * n) {
        return Triangulated {
            point: None,
            reprojection_error: None,
        };
    }
    let x = x / x[3];
    let err = match (project(p1, &x), project(p2, &x)) {
        (Some(u), Some(v)) => {
            Some(0.5 * ((u[0] - a[0]).hypot(u[1] - a[1]) + (v[0] - b[0]).hypot(v[1] - b[1])))
        }
        _ => None,
    };
    Triangulated {
        point: Some([x[0], x[1], x[2]]),
        reprojection_error: err,
    }
}

fn linear(p1: &Matrix3x4<f64>, p2: &Matrix3x4<f64>, a: Point, b: Point) -> Vector4<f64> {
    let mut m = Matrix4::zeros();
    let rows = [
        p1.row(2) * a[0] - p1.row(0),
        p1.row(2) * a[1] - p1.row(1),
        p2.row(2) * b[0] - p2.row(0),
        p2.row(2) * b[1] - p2.row(1),
    ];
    for (i, r) in rows.iter().enumerate() {
        let n = r.norm();
        let r = if n > 0.0 { r / n } else { *r };
        m.set_row(i, &r);
    }
    let svd = m.svd(false, true);
    let vt = svd.v_t.expect("asked for V^T");
    let (k, _) = svd.singular_values.argmin();
    vt.row(k).transpose()
}

fn ray(p: &Matrix3x4<f64>, x: Point) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let m: Matrix3<f64> = p.fixed_view::<3, 3>(0, 0).into_owned();
    let inv = m.try_inverse()?;
    let c = -inv * p.column(3);
    let d = inv * Vector3::new(x[0], x[1], 1.0);
    Some((c, d))
}

fn midpoint(
    p1: &Matrix3x4<f64>,
    p2: &Matrix3x4<f64>,
    a: Point,
    b: Point,
) -> Result<Vector4<f64>, FitError> {
    let (Some((c1, d1)), Some((c2, d2))) = (ray(p1, a), ray(p2, b)) else {
        return Err(FitError::Degenerate {
            field: "P1",
            reason: "the midpoint method needs finite cameras (invertible left 3 x 3 block)".into(),
        });
    };
    // Minimise |c1 + s d1 - c2 - t d2|^2 over s, t.
    let w = c1 - c2;
    let (aa, bb, cc) = (d1.dot(&d1), d1.dot(&d2), d2.dot(&d2));
    let (dd, ee) = (d1.dot(&w), d2.dot(&w));
    let den = aa * cc - bb * bb;
    if !(den.abs() > 1e-14 * aa * cc) {
        // Parallel rays: the point is at infinity along them.
        return Ok(Vector4::new(d1[0], d1[1], d1[2], 0.0));
    }
    let s = (bb * ee - cc * dd) / den;
    let t = (aa * ee - bb * dd) / den;
    let x = 0.5 * ((c1 + d1 * s) + (c2 + d2 * t));
    Ok(Vector4::new(x[0], x[1], x[2], 1.0))
}

/// Triangulates every match `a[i] <-> b[i]` seen by cameras `p1` and `p2` (module docs).
pub fn triangulate(
    p1: &Matrix3x4<f64>,
    p2: &Matrix3x4<f64>,
    a: &[Point],
    b: &[Point],
    method: TriangulationMethod,
) -> Result<Vec<Triangulated>, FitError> {
    check_camera(p1, "P1")?;
    check_camera(p2, "P2")?;
    if a.len() != b.len() {
        return Err(FitError::LengthMismatch {
            src: a.len(),
            dst: b.len(),
        });
    }
    for (field, pts) in [("points1", a), ("points2", b)] {
        if let Some(index) = pts
            .iter()
            .position(|p| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(FitError::NonFinite { field, index });
        }
    }
    a.iter()
        .zip(b)
        .map(|(&u, &v)| {
            let x = match method {
                TriangulationMethod::Linear => linear(p1, p2, u, v),
                TriangulationMethod::Midpoint => midpoint(p1, p2, u, v)?,
            };
            Ok(finish(p1, p2, x, u, v))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::geometry::rng::Rng;
    use nalgebra::Rotation3;

    fn cameras() -> (Matrix3x4<f64>, Matrix3x4<f64>) {
        let k = Matrix3::new(800.0, 0.0, 320.0, 0.0, 800.0, 240.0, 0.0, 0.0, 1.0);
        let mut rt1 = Matrix3x4::zeros();
        rt1.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&Matrix3::identity());
        let r = *Rotation3::from_euler_angles(0.02, -0.15, 0.01).matrix();
        let mut rt2 = Matrix3x4::zeros();
        rt2.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        rt2.set_column(3, &Vector3::new(-1.0, 0.05, 0.1));
        (k * rt1, k * rt2)
    }

    #[test]
    fn exact_on_noise_free_views_both_methods() {
        let (p1, p2) = cameras();
        let mut r = Rng::new(2);
        let xs: Vec<Vector4<f64>> = (0..20)
            .map(|_| {
                Vector4::new(
                    r.uniform() * 4.0 - 2.0,
                    r.uniform() * 3.0 - 1.5,
                    5.0 + r.uniform() * 5.0,
                    1.0,
                )
            })
            .collect();
        let a: Vec<Point> = xs.iter().map(|x| project(&p1, x).unwrap()).collect();
        let b: Vec<Point> = xs.iter().map(|x| project(&p2, x).unwrap()).collect();
        for method in [TriangulationMethod::Linear, TriangulationMethod::Midpoint] {
            let t = triangulate(&p1, &p2, &a, &b, method).unwrap();
            for (x, t) in xs.iter().zip(&t) {
                let p = t.point.unwrap();
                assert!(
                    (p[0] - x[0]).abs() < 1e-8
                        && (p[1] - x[1]).abs() < 1e-8
                        && (p[2] - x[2]).abs() < 1e-8,
                    "{method:?}"
                );
                assert!(t.reprojection_error.unwrap() < 1e-6);
            }
        }
        assert!(
            triangulate(
                &p1,
                &Matrix3x4::zeros(),
                &a,
                &b,
                TriangulationMethod::Linear
            )
            .is_err()
        );
        assert!(triangulate(&p1, &p2, &a, &b[..3], TriangulationMethod::Linear).is_err());
    }
}
