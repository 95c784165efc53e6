//! The pinhole camera with OpenCV's distortion model, rotations as Rodrigues vectors, and the
//! inverse of the distortion.
//!
//! A world point `X` goes to the camera frame by `x_c = R X + t`, then to normalised coordinates
//! `x = X_c / Z_c`, `y = Y_c / Z_c`. With `r^2 = x^2 + y^2` the distortion
//! `dist = [k1, k2, p1, p2, k3]` (OpenCV's order) gives
//!
//! ```text
//! radial = 1 + k1 r^2 + k2 r^4 + k3 r^6
//! x_d = x radial + 2 p1 x y + p2 (r^2 + 2 x^2)
//! y_d = y radial + p1 (r^2 + 2 y^2) + 2 p2 x y
//! ```
//!
//! and the pixel is `K [x_d, y_d, 1]^T` with `K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]` (pixel
//! centres, `(0, 0)` the centre of the top-left pixel, as OpenCV). [`project_with_jacobian`] also
//! returns the derivatives of the pixel with respect to the camera-frame point, the intrinsics
//! `[fx, fy, cx, cy]` and the distortion, which the calibrations chain into their
//! Jacobians. [`undistort_normalized`] inverts the distortion by fixed-point iteration (OpenCV's
//! `undistortPoints` scheme, run to convergence rather than 5 steps).

use nalgebra::{Matrix3, Vector3};

use crate::kernels::cpu::Isa;

/// `[k1, k2, p1, p2, k3]`.
pub type Distortion = [f64; 5];

/// No distortion.
pub const NO_DISTORTION: Distortion = [0.0; 5];

/// Derivatives of one projected pixel `(u, v)`.
#[derive(Clone, Copy, Debug, Default)]
pub struct ProjectionJacobian {
    /// `d(u, v) / d(X_c, Y_c, Z_c)`.
    pub point: [[f64; 3]; 2],
    /// `d(u, v) / d(fx, fy, cx, cy)` (`du/dfy = 0`, ...).
    pub intrinsics: [[f64; 4]; 2],
    /// `d(u, v) / d(k1, k2, p1, p2, k3)`.
    pub distortion: [[f64; 5]; 2],
}

/// Distorted normalised coordinates of `(x, y)`.
#[inline(always)]
pub fn distort(x: f64, y: f64, d: &Distortion) -> (f64, f64) {
    let [k1, k2, p1, p2, k3] = *d;
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    (
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    )
}

/// The pixel of the camera-frame point `pc`; `None` behind or on the camera plane (`Z_c <= 0`)
/// or when not finite.
#[inline]
pub fn project_camera_point(
    pc: &Vector3<f64>,
    k: &Matrix3<f64>,
    d: &Distortion,
) -> Option<[f64; 2]> {
    if !(pc[2] > 0.0) {
        return None;
    }
    let (xd, yd) = distort(pc[0] / pc[2], pc[1] / pc[2], d);
    let u = k[(0, 0)] * xd + k[(0, 1)] * yd + k[(0, 2)];
    let v = k[(1, 1)] * yd + k[(1, 2)];
    (u.is_finite() && v.is_finite()).then_some([u, v])
}

/// Row `j` of an undistort / rectify table: `row[i]` is the pixel (as `f32`) of the camera
/// point `inv (i, j, 1)^T` ([`project_camera_point`], the same arithmetic in the same order),
/// `NaN` where that has none. `inv` is `(K_new R)^-1`. Branch-free over `i`, so [`Isa::run`]
/// vectorises it for the tier `isa` (the same values on every tier: no fused multiply-adds).
pub fn camera_map_row(
    inv: &Matrix3<f64>,
    k: &Matrix3<f64>,
    d: &Distortion,
    j: usize,
    row: &mut [[f32; 2]],
    isa: Isa,
) {
    let y = j as f64;
    let (a, k) = (*inv, *k);
    isa.run(
        #[inline(always)]
        || {
            for (i, m) in row.iter_mut().enumerate() {
                let x = i as f64;
                // `Matrix3 * Vector3`'s order: the columns times `x`, `y`, `1` summed in turn.
                let pc = [
                    a[(0, 0)] * x + a[(0, 1)] * y + a[(0, 2)],
                    a[(1, 0)] * x + a[(1, 1)] * y + a[(1, 2)],
                    a[(2, 0)] * x + a[(2, 1)] * y + a[(2, 2)],
                ];
                let (xd, yd) = distort(pc[0] / pc[2], pc[1] / pc[2], d);
                let u = k[(0, 0)] * xd + k[(0, 1)] * yd + k[(0, 2)];
                let v = k[(1, 1)] * yd + k[(1, 2)];
                let ok = pc[2] > 0.0 && u.is_finite() && v.is_finite();
                *m = if ok {
                    [u as f32, v as f32]
                } else {
                    [f32::NAN; 2]
                };
            }
        },
    );
}

/// The pixel of world point `x` seen by the camera `(k, d, r, t)` (module docs).
pub fn project_point(
    x: &[f64; 3],
    k: &Matrix3<f64>,
    d: &Distortion,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
) -> Option<[f64; 2]> {
    project_camera_point(&(r * Vector3::from(*x) + t), k, d)
}

/// The pixel of camera-frame point `pc` and its derivatives (module docs). The point must lie
/// in front of the camera (`Z_c > 0`; the callers check).
pub fn project_with_jacobian(
    pc: &Vector3<f64>,
    k: &Matrix3<f64>,
    d: &Distortion,
) -> ([f64; 2], ProjectionJacobian) {
    let [k1, k2, p1, p2, k3] = *d;
    let (fx, s, cx, fy, cy) = (k[(0, 0)], k[(0, 1)], k[(0, 2)], k[(1, 1)], k[(1, 2)]);
    let iz = 1.0 / pc[2];
    let (x, y) = (pc[0] * iz, pc[1] * iz);
    let (r2, xy) = (x * x + y * y, x * y);
    let (r4, r6) = (r2 * r2, r2 * r2 * r2);
    let radial = 1.0 + k1 * r2 + k2 * r4 + k3 * r6;
    let drad = k1 + 2.0 * k2 * r2 + 3.0 * k3 * r4;
    let xd = x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x);
    let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy;
    // d(xd, yd) / d(x, y).
    let dxx = radial + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x;
    let dxy = 2.0 * xy * drad + 2.0 * p1 * x + 2.0 * p2 * y;
    let dyx = 2.0 * xy * drad + 2.0 * p1 * x + 2.0 * p2 * y;
    let dyy = radial + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x;
    // d(u, v) / d(x, y).
    let ux = fx * dxx + s * dyx;
    let uy = fx * dxy + s * dyy;
    let vx = fy * dyx;
    let vy = fy * dyy;
    // d(x, y) / d(pc): x = X / Z, y = Y / Z.
    let point = [
        [ux * iz, uy * iz, -(ux * x + uy * y) * iz],
        [vx * iz, vy * iz, -(vx * x + vy * y) * iz],
    ];
    // d(xd, yd) / d(k1, k2, p1, p2, k3).
    let ddx = [x * r2, x * r4, 2.0 * xy, r2 + 2.0 * x * x, x * r6];
    let ddy = [y * r2, y * r4, r2 + 2.0 * y * y, 2.0 * xy, y * r6];
    let mut distortion = [[0.0; 5]; 2];
    for i in 0..5 {
        distortion[0][i] = fx * ddx[i] + s * ddy[i];
        distortion[1][i] = fy * ddy[i];
    }
    let uv = [fx * xd + s * yd + cx, fy * yd + cy];
    (
        uv,
        ProjectionJacobian {
            point,
            intrinsics: [[xd, 0.0, 1.0, 0.0], [0.0, yd, 0.0, 1.0]],
            distortion,
        },
    )
}

/// The normalised undistorted coordinates `(x, y)` whose distortion is `(xd, yd)`: the
/// fixed point of `x = (x_d - dx(x, y)) / radial(x, y)` (OpenCV's `undistortPoints` iteration),
/// run until the step is below `1e-14` or 100 iterations. `None` when it diverges (far outside
/// the model's domain).
pub fn undistort_normalized(xd: f64, yd: f64, d: &Distortion) -> Option<(f64, f64)> {
    if d.iter().all(|&v| v == 0.0) {
        return Some((xd, yd));
    }
    let [k1, k2, p1, p2, k3] = *d;
    let (mut x, mut y) = (xd, yd);
    for _ in 0..100 {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let (nx, ny) = ((xd - dx) / radial, (yd - dy) / radial);
        if !(nx.is_finite() && ny.is_finite()) {
            return None;
        }
        let step = (nx - x).abs() + (ny - y).abs();
        (x, y) = (nx, ny);
        if step < 1e-14 {
            break;
        }
    }
    // Accept only a true inverse (the iteration can settle on a cycle far out).
    let (ex, ey) = distort(x, y, d);
    ((ex - xd).abs() + (ey - yd).abs() < 1e-6 * (1.0 + xd.abs() + yd.abs())).then_some((x, y))
}

/// The undistorted pixel of distorted pixel `p` in a camera `(k, d)`, re-projected by `r` (a
/// rectifying rotation, identity for plain undistortion) and the new camera `p_new` (3x3: its
/// left block; `k` again for the same camera). `None` when the distortion cannot be inverted or
/// the ray leaves the front half-space.
pub fn undistort_pixel(
    p: [f64; 2],
    k: &Matrix3<f64>,
    d: &Distortion,
    r: &Matrix3<f64>,
    k_new: &Matrix3<f64>,
) -> Option<[f64; 2]> {
    let (fx, s, cx, fy, cy) = (k[(0, 0)], k[(0, 1)], k[(0, 2)], k[(1, 1)], k[(1, 2)]);
    let yd = (p[1] - cy) / fy;
    let xd = (p[0] - cx - s * yd) / fx;
    let (x, y) = undistort_normalized(xd, yd, d)?;
    let ray = r * Vector3::new(x, y, 1.0);
    if !(ray[2] > 0.0) {
        return None;
    }
    let q = k_new * (ray / ray[2]);
    Some([q[0], q[1]])
}

/// `[v]_x`, the cross-product matrix.
#[inline]
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v[2], v[1], v[2], 0.0, -v[0], -v[1], v[0], 0.0)
}

/// The rotation of Rodrigues vector `w` (axis `w / |w|`, angle `|w|` radians).
pub fn rodrigues(w: &Vector3<f64>) -> Matrix3<f64> {
    let theta = w.norm();
    let wx = skew(w);
    if theta < 1e-8 {
        return Matrix3::identity() + wx + 0.5 * wx * wx;
    }
    let (s, c) = theta.sin_cos();
    Matrix3::identity() + (s / theta) * wx + ((1.0 - c) / (theta * theta)) * wx * wx
}

/// The Rodrigues vector of rotation `r` (angle in `[0, pi]`). `r` is first projected onto the
/// rotations (the nearest in Frobenius norm) so a slightly non-orthogonal input is fine.
pub fn rotation_vector(r: &Matrix3<f64>) -> Vector3<f64> {
    let r = nearest_rotation(r);
    let c = ((r.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    let theta = c.acos();
    let v = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    );
    let s = 0.5 * v.norm();
    if theta < 1e-6 {
        return 0.5 * v;
    }
    if s > 1e-5 {
        return v * (theta / (2.0 * s));
    }
    // Near pi: the axis from the symmetric part, R + I = 2 a a^T (approximately).
    let m = (r + Matrix3::identity()) * 0.5;
    let mut best = 0;
    for i in 1..3 {
        if m[(i, i)] > m[(best, best)] {
            best = i;
        }
    }
    let mut a: Vector3<f64> = m.column(best).into_owned();
    a /= a.norm().max(1e-300);
    // The sign of the axis: agree with the (tiny) antisymmetric part when there is one.
    if a.dot(&v) < 0.0 {
        a = -a;
    }
    a * theta
}

/// The rotation nearest to `m` (Frobenius): `U V^T` of its SVD with the sign fixed to
/// `det = +1`.
pub fn nearest_rotation(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v_t"));
    let mut r = u * vt;
    if r.determinant() < 0.0 {
        let mut u2 = u;
        u2.column_mut(2).neg_mut();
        r = u2 * vt;
    }
    r
}

/// `dR / dw_k` at `w` for `k = 0, 1, 2`, by central differences of [`rodrigues`] (step
/// `1e-7`; the map is smooth, so this is exact to about `1e-9`).
pub fn rodrigues_derivatives(w: &Vector3<f64>) -> [Matrix3<f64>; 3] {
    let h = 1e-7;
    let mut out = [Matrix3::zeros(); 3];
    for (k, o) in out.iter_mut().enumerate() {
        let mut a = *w;
        let mut b = *w;
        a[k] += h;
        b[k] -= h;
        *o = (rodrigues(&a) - rodrigues(&b)) / (2.0 * h);
    }
    out
}

/// Checks a camera matrix for the calibration routes: finite, `[[fx, s, cx], [0, fy, cy], [0, 0,
/// 1]]` with `fx, fy > 0`. The error message (for field `field`) says what is wrong.
pub fn check_k(k: &Matrix3<f64>) -> Result<(), String> {
    if !k.iter().all(|v| v.is_finite()) {
        return Err("entries must be finite".into());
    }
    if k[(1, 0)] != 0.0 || k[(2, 0)] != 0.0 || k[(2, 1)] != 0.0 || k[(2, 2)] != 1.0 {
        return Err("must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]".into());
    }
    if !(k[(0, 0)] > 0.0 && k[(1, 1)] > 0.0) {
        return Err("fx and fy must be positive".into());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k() -> Matrix3<f64> {
        Matrix3::new(520.0, 0.3, 330.0, 0.0, 515.0, 242.0, 0.0, 0.0, 1.0)
    }
    const D: Distortion = [-0.25, 0.08, 0.001, -0.002, 0.02];

    #[test]
    fn jacobian_matches_central_differences() {
        let pc = Vector3::new(0.3, -0.2, 1.7);
        let (uv, j) = project_with_jacobian(&pc, &k(), &D);
        let q = project_camera_point(&pc, &k(), &D).unwrap();
        assert!((uv[0] - q[0]).abs() < 1e-9 && (uv[1] - q[1]).abs() < 1e-9);
        let h = 1e-6;
        for c in 0..3 {
            let (mut a, mut b) = (pc, pc);
            a[c] += h;
            b[c] -= h;
            let (pa, pb) = (
                project_camera_point(&a, &k(), &D).unwrap(),
                project_camera_point(&b, &k(), &D).unwrap(),
            );
            for r in 0..2 {
                let num = (pa[r] - pb[r]) / (2.0 * h);
                assert!(
                    (num - j.point[r][c]).abs() < 1e-4 * (1.0 + num.abs()),
                    "{r} {c} {num} {}",
                    j.point[r][c]
                );
            }
        }
        for c in 0..5 {
            let (mut a, mut b) = (D, D);
            a[c] += h;
            b[c] -= h;
            let (pa, pb) = (
                project_camera_point(&pc, &k(), &a).unwrap(),
                project_camera_point(&pc, &k(), &b).unwrap(),
            );
            for r in 0..2 {
                let num = (pa[r] - pb[r]) / (2.0 * h);
                assert!((num - j.distortion[r][c]).abs() < 1e-4 * (1.0 + num.abs()));
            }
        }
        let idx = [(0, 0), (1, 1), (0, 2), (1, 2)];
        for (c, &(i, jj)) in idx.iter().enumerate() {
            let (mut a, mut b) = (k(), k());
            a[(i, jj)] += h;
            b[(i, jj)] -= h;
            let (pa, pb) = (
                project_camera_point(&pc, &a, &D).unwrap(),
                project_camera_point(&pc, &b, &D).unwrap(),
            );
            for r in 0..2 {
                let num = (pa[r] - pb[r]) / (2.0 * h);
                assert!((num - j.intrinsics[r][c]).abs() < 1e-5 * (1.0 + num.abs()));
            }
        }
    }

    #[test]
    fn undistortion_inverts_distortion() {
        for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.5, 0.4), (0.6, 0.35)] {
            let (xd, yd) = distort(x, y, &D);
            let (ux, uy) = undistort_normalized(xd, yd, &D).unwrap();
            assert!(
                (ux - x).abs() < 1e-10 && (uy - y).abs() < 1e-10,
                "{x} {y} -> {ux} {uy}"
            );
        }
        let p = [600.0, 50.0];
        let q = undistort_pixel(p, &k(), &D, &Matrix3::identity(), &k()).unwrap();
        let kk = k();
        let yn = (q[1] - kk[(1, 2)]) / kk[(1, 1)];
        let xn = (q[0] - kk[(0, 2)] - kk[(0, 1)] * yn) / kk[(0, 0)];
        let back = project_camera_point(&Vector3::new(xn, yn, 1.0), &kk, &D).unwrap();
        assert!((back[0] - p[0]).abs() < 1e-8 && (back[1] - p[1]).abs() < 1e-8);
    }

    #[test]
    fn rodrigues_round_trip_and_special_angles() {
        for w in [
            Vector3::new(0.1, -0.2, 0.3),
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1e-9, 0.0, 0.0),
            Vector3::new(0.0, std::f64::consts::PI - 1e-9, 0.0),
            Vector3::new(2.0, 1.0, -0.5),
        ] {
            let r = rodrigues(&w);
            assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
            assert!((r.determinant() - 1.0).abs() < 1e-12);
            let back = rodrigues(&rotation_vector(&r));
            assert!((back - r).norm() < 1e-7, "{w:?}");
        }
        // A quarter turn about z maps x to y.
        let r = rodrigues(&Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2));
        assert!((r * Vector3::x() - Vector3::y()).norm() < 1e-12);
    }
}
