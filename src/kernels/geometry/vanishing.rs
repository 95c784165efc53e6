//! Vanishing points of families of parallel scene lines, and the focal length they imply.
//!
//! A segment `(p, q)` lies on the homogeneous line `l = p x q` (points `[x, y, 1]`), scaled to
//! `l_1^2 + l_2^2 = 1` so `l . [x, y, 1]` is the distance in pixels. Two lines meet at
//! `v = l1 x l2`; for more, the vanishing point minimises `sum (l_i . v)^2` over `|v| = 1`:
//! the smallest eigenvector of `sum l_i l_i^T`, computed in coordinates centred on the
//! segments' midpoints and scaled to unit spread (Hartley's conditioning), then mapped back.
//! `v` may be at infinity (parallel image lines): `w = 0`.
//!
//! With two vanishing points of orthogonal scene directions and the principal point `p`
//! (square pixels, no skew), `(v1 - p) . (v2 - p) + f^2 = 0`, so
//! `f = sqrt(-(v1 - p) . (v2 - p))`, defined when that is positive.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use super::FitError;

/// A segment `[x1, y1, x2, y2]` (px).
pub type Segment = [f64; 4];

/// Most segments per family, and most families.
pub const MAX_SEGMENTS: usize = 10_000;

/// A family's vanishing point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VanishingPoint {
    /// Homogeneous `[x, y, w]`, unit norm, `w >= 0` (`w = 0`: at infinity, the direction
    /// `[x, y]`).
    pub homogeneous: [f64; 3],
    /// `[x / w, y / w]` when `w` is not negligible (|w| above `1e-12` of the norm and the point
    /// within `1e12` px).
    pub point: Option<[f64; 2]>,
    /// Root mean square angle (radians) between each segment and the direction from its
    /// midpoint to the vanishing point.
    pub rms_angle: f64,
}

/// The vanishing point of one family of at least 2 segments (field `field` in errors).
pub fn vanishing_point(segments: &[Segment], field: &str) -> Result<VanishingPoint, FitError> {
    let bad = |reason: &str| FitError::Degenerate {
        field: "families",
        reason: format!("{field}: {reason}"),
    };
    if segments.len() < 2 {
        return Err(bad("needs at least 2 segments"));
    }
    if segments.iter().any(|s| s.iter().any(|v| !v.is_finite())) {
        return Err(bad("coordinates must be finite"));
    }
    // Conditioning: centre on the midpoints, scale to unit mean distance.
    let n = segments.len() as f64;
    let (mut cx, mut cy) = (0.0, 0.0);
    for s in segments {
        cx += 0.5 * (s[0] + s[2]);
        cy += 0.5 * (s[1] + s[3]);
    }
    let (cx, cy) = (cx / n, cy / n);
    let spread = segments
        .iter()
        .map(|s| (s[0] - cx).hypot(s[1] - cy) + (s[2] - cx).hypot(s[3] - cy))
        .sum::<f64>()
        / (2.0 * n);
    let k = 1.0 / spread.max(1e-12);
    let t = Matrix3::new(k, 0.0, -k * cx, 0.0, k, -k * cy, 0.0, 0.0, 1.0);
    let mut m = Matrix3::zeros();
    let mut lines = Vec::with_capacity(segments.len());
    for s in segments {
        let p = t * Vector3::new(s[0], s[1], 1.0);
        let q = t * Vector3::new(s[2], s[3], 1.0);
        let l = p.cross(&q);
        let norm = l[0].hypot(l[1]);
        if !(norm > 1e-12) {
            return Err(bad("a segment has coincident end points"));
        }
        let l = l / norm;
        m += l * l.transpose();
        lines.push(l);
    }
    let eig = SymmetricEigen::new(m);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    if !(eig.eigenvalues[order[1]] > 1e-12 * eig.eigenvalues[order[2]].max(1e-300)) {
        return Err(bad("the segments lie on one line"));
    }
    let vn = eig.eigenvectors.column(order[0]).into_owned();
    // Back to pixels: v = T^-1 vn (T maps pixels to normalised coordinates).
    let t_inv = t.try_inverse().expect("a similarity is invertible");
    let mut v = t_inv * vn;
    v /= v.norm();
    if v[2] < 0.0 {
        v = -v;
    }
    let point = (v[2].abs() > 1e-12 && (v[0] / v[2]).abs() < 1e12 && (v[1] / v[2]).abs() < 1e12)
        .then(|| [v[0] / v[2], v[1] / v[2]]);
    let rms_angle = (segments
        .iter()
        .map(|s| {
            let (mx, my) = (0.5 * (s[0] + s[2]), 0.5 * (s[1] + s[3]));
            let (dx, dy) = (s[2] - s[0], s[3] - s[1]);
            // Direction from the midpoint towards v (homogeneous: v_xy - w m).
            let (ux, uy) = (v[0] - v[2] * mx, v[1] - v[2] * my);
            let cross = dx * uy - dy * ux;
            let dot = dx * ux + dy * uy;
            let a = cross.atan2(dot).abs();
            let a = a.min(std::f64::consts::PI - a);
            a * a
        })
        .sum::<f64>()
        / n)
        .sqrt();
    Ok(VanishingPoint {
        homogeneous: [v[0], v[1], v[2]],
        point,
        rms_angle,
    })
}

/// The focal length (px) from two finite vanishing points of orthogonal directions and the
/// principal point `p`; `None` when `-(v1 - p) . (v2 - p)` is not positive.
pub fn focal_from_orthogonal(v1: [f64; 2], v2: [f64; 2], p: [f64; 2]) -> Option<f64> {
    let d = -((v1[0] - p[0]) * (v2[0] - p[0]) + (v1[1] - p[1]) * (v2[1] - p[1]));
    (d > 0.0).then(|| d.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::geometry::rng::Rng;
    use nalgebra::{Rotation3, Vector3};

    #[test]
    fn two_lines_meet_at_their_cross_product_and_more_by_least_squares() {
        // Lines through (300, 200) at several angles.
        let vp = [300.0, 200.0];
        let segs: Vec<Segment> = [0.3f64, 1.1, 2.0, 2.7]
            .iter()
            .map(|a| {
                let (c, s) = (a.cos(), a.sin());
                [
                    vp[0] + 50.0 * c,
                    vp[1] + 50.0 * s,
                    vp[0] + 400.0 * c,
                    vp[1] + 400.0 * s,
                ]
            })
            .collect();
        for n in [2, 4] {
            let v = vanishing_point(&segs[..n], "families[0]").unwrap();
            let p = v.point.unwrap();
            assert!(
                (p[0] - 300.0).abs() < 1e-8 && (p[1] - 200.0).abs() < 1e-8,
                "{p:?}"
            );
            assert!(v.rms_angle < 1e-10);
        }
        // Parallel image lines: a point at infinity in their direction.
        let par: Vec<Segment> = (0..3)
            .map(|i| [0.0, i as f64 * 10.0, 100.0, i as f64 * 10.0 + 50.0])
            .collect();
        let v = vanishing_point(&par, "families[0]").unwrap();
        assert!(v.homogeneous[2].abs() < 1e-12);
        assert!((v.homogeneous[1] / v.homogeneous[0] - 0.5).abs() < 1e-9);
        assert!(vanishing_point(&par[..1], "families[0]").is_err());
        assert!(vanishing_point(&[[0.0, 0.0, 1.0, 1.0], [2.0, 2.0, 5.0, 5.0]], "f").is_err());
    }

    #[test]
    fn focal_length_of_a_synthetic_camera() {
        // Camera K (f = 700, p = (320, 240)) rotated; segments of the scene's X and Z axes
        // directions, with 0.3 px noise on the end points.
        let (f, p) = (700.0, [320.0, 240.0]);
        let r = *Rotation3::from_euler_angles(0.2, -0.6, 0.1).matrix();
        let project = |x: Vector3<f64>| {
            let c = r * x + Vector3::new(0.0, 0.0, 10.0);
            [f * c[0] / c[2] + p[0], f * c[1] / c[2] + p[1]]
        };
        let mut rng = Rng::new(3);
        let mut family = |dir: Vector3<f64>| -> Vec<Segment> {
            (0..12)
                .map(|_| {
                    let o = Vector3::new(
                        rng.uniform() * 6.0 - 3.0,
                        rng.uniform() * 4.0 - 2.0,
                        rng.uniform() * 4.0 - 2.0,
                    );
                    let (a, b) = (project(o), project(o + 2.0 * dir));
                    [
                        a[0] + 0.3 * rng.normal(),
                        a[1] + 0.3 * rng.normal(),
                        b[0] + 0.3 * rng.normal(),
                        b[1] + 0.3 * rng.normal(),
                    ]
                })
                .collect()
        };
        let fx = family(Vector3::x());
        let fz = family(Vector3::z());
        let v1 = vanishing_point(&fx, "families[0]").unwrap().point.unwrap();
        let v2 = vanishing_point(&fz, "families[1]").unwrap().point.unwrap();
        let got = focal_from_orthogonal(v1, v2, p).unwrap();
        println!("focal {got:.2} px (true 700)");
        assert!((got - 700.0).abs() < 15.0, "{got}");
    }
}
