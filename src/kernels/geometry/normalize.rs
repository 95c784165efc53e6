//! Hartley normalisation: a similarity that moves a point set's centroid to the origin and
//! scales it so the mean distance from the origin is `sqrt(2)`.
//!
//! R. Hartley, "In defense of the eight-point algorithm", PAMI 1997. Linear estimators (DLT,
//! eight-point) run on normalised coordinates and are denormalised afterwards; their
//! conditioning then no longer depends on where the points lie in the image.

use nalgebra::Matrix3;

use super::{FitError, Point};

/// `T = [[s, 0, -s cx], [0, s, -s cy], [0, 0, 1]]` with `(cx, cy)` the centroid of `pts` and `s`
/// chosen so the mean distance of `T p` to the origin is `sqrt(2)`. Fails with
/// [`FitError::Degenerate`] when every point is the same (no spread to normalise).
pub fn hartley(pts: &[Point], field: &'static str) -> Result<Matrix3<f64>, FitError> {
    let n = pts.len().max(1) as f64;
    let (cx, cy) = pts
        .iter()
        .fold((0.0, 0.0), |(x, y), p| (x + p[0], y + p[1]));
    let (cx, cy) = (cx / n, cy / n);
    let mean_dist = pts
        .iter()
        .map(|p| ((p[0] - cx).powi(2) + (p[1] - cy).powi(2)).sqrt())
        .sum::<f64>()
        / n;
    let scale_ref = cx.abs().max(cy.abs()).max(1.0);
    if !(mean_dist > 1e-12 * scale_ref) {
        return Err(FitError::Degenerate {
            field,
            reason: "all points coincide".into(),
        });
    }
    let s = std::f64::consts::SQRT_2 / mean_dist;
    Ok(Matrix3::new(
        s,
        0.0,
        -s * cx,
        0.0,
        s,
        -s * cy,
        0.0,
        0.0,
        1.0,
    ))
}

/// `p` mapped by the affine (last row `0 0 1`) matrix `t`.
#[inline]
pub fn apply_affine(t: &Matrix3<f64>, p: Point) -> Point {
    [
        t[(0, 0)] * p[0] + t[(0, 1)] * p[1] + t[(0, 2)],
        t[(1, 0)] * p[0] + t[(1, 1)] * p[1] + t[(1, 2)],
    ]
}

/// `p` mapped by the homography `h` (`[x', y', w] = h [x, y, 1]`, then `(x'/w, y'/w)`); `None`
/// when `w` is zero or the result is not finite.
#[inline]
pub fn apply_homography(h: &Matrix3<f64>, p: Point) -> Option<Point> {
    let w = h[(2, 0)] * p[0] + h[(2, 1)] * p[1] + h[(2, 2)];
    let x = (h[(0, 0)] * p[0] + h[(0, 1)] * p[1] + h[(0, 2)]) / w;
    let y = (h[(1, 0)] * p[0] + h[(1, 1)] * p[1] + h[(1, 2)]) / w;
    (x.is_finite() && y.is_finite()).then_some([x, y])
}

/// Every point of `pts` through the affine `t`.
pub fn transform_all(t: &Matrix3<f64>, pts: &[Point]) -> Vec<Point> {
    pts.iter().map(|&p| apply_affine(t, p)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centroid_zero_mean_distance_sqrt2() {
        let pts = [
            [100.0, 200.0],
            [140.0, 210.0],
            [90.0, 260.0],
            [300.0, 100.0],
        ];
        let t = hartley(&pts, "src").unwrap();
        let q = transform_all(&t, &pts);
        let (mx, my) = q.iter().fold((0.0, 0.0), |a, p| (a.0 + p[0], a.1 + p[1]));
        assert!(mx.abs() < 1e-12 && my.abs() < 1e-12);
        let d: f64 = q.iter().map(|p| p[0].hypot(p[1])).sum::<f64>() / 4.0;
        assert!((d - std::f64::consts::SQRT_2).abs() < 1e-12);
        assert!(hartley(&[[3.0, 4.0]; 5], "src").is_err());
    }
}
