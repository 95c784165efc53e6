//! The 3x4 projection matrix from 3-D/2-D correspondences, and its factorisation.
//!
//! 1. Normalised DLT (Hartley-Zisserman 7.1): world points are centred and scaled to mean
//!    distance `sqrt 3`, image points by [`hartley`] (`sqrt 2`); each correspondence gives the
//!    two rows `[0^T, -w X^T, y X^T]`, `[w X^T, 0^T, -x X^T]` of `A p = 0`; `p` is the smallest
//!    eigenvector of `A^T A` (12 x 12), denormalised as `P = T_img^-1 P_n T_world`.
//! 2. Levenberg-Marquardt on the reprojection error `sum |proj(P X_i) - x_i|^2` over the 12
//!    entries (the scale gauge is left to the damping), analytic Jacobian.
//! 3. `P = [M | p4]` is scaled so `det M > 0` and factored by RQ: `M = K R` with `K` upper
//!    triangular with a positive diagonal, `R` a rotation; `K` is scaled to `K[2][2] = 1`, and
//!    `t = K^-1 p4` (so `x ~ K (R X + t)`, the wire's convention).
//!
//! Needs 6 or more correspondences whose world points are not coplanar (a plane leaves `P`
//! undetermined: use `calibrate/camera`).

use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x4, SMatrix, SymmetricEigen, Vector3};

use crate::kernels::KernelError;
use crate::kernels::geometry::lm::{LmParams, Problem, levenberg_marquardt};
use crate::kernels::geometry::normalize::{apply_affine, hartley};

/// Fewest correspondences.
pub const MIN_POINTS: usize = 6;

/// What [`calibrate_dlt`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct DltResult {
    /// `P`, scaled so `P = K [R | t]` with `K[2][2] = 1`.
    pub p: Matrix3x4<f64>,
    /// Intrinsics (upper triangular, positive diagonal, `K[2][2] = 1`).
    pub k: Matrix3<f64>,
    /// World-to-camera rotation (`det = +1`).
    pub r: Matrix3<f64>,
    /// World-to-camera translation.
    pub t: Vector3<f64>,
    /// Root mean square reprojection error (px).
    pub rms: f64,
}

/// RQ decomposition of `m`: `m = K R`, `K` upper triangular with positive diagonal, `R`
/// orthogonal (`det R = sign(det m)`).
pub fn rq3(m: &Matrix3<f64>) -> (Matrix3<f64>, Matrix3<f64>) {
    // With the row-reversal permutation J: J m^T = Q' R' (QR), so m = (J R'^T J) (J Q'^T).
    let j = Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
    let qr = (j * m).transpose().qr();
    let (q, r) = (qr.q(), qr.r());
    let mut k = j * r.transpose() * j;
    let mut rot = j * q.transpose();
    // Positive diagonal: K D, D R with D = diag(sign).
    for i in 0..3 {
        if k[(i, i)] < 0.0 {
            k.column_mut(i).neg_mut();
            rot.row_mut(i).neg_mut();
        }
    }
    (k, rot)
}

struct Reprojection<'a> {
    world: &'a [[f64; 3]],
    image: &'a [[f64; 2]],
}

impl Problem for Reprojection<'_> {
    fn residual_count(&self) -> usize {
        2 * self.world.len()
    }
    fn residuals(&self, p: &DVector<f64>, r: &mut DVector<f64>) {
        for (i, (x, u)) in self.world.iter().zip(self.image).enumerate() {
            let a = p[0] * x[0] + p[1] * x[1] + p[2] * x[2] + p[3];
            let b = p[4] * x[0] + p[5] * x[1] + p[6] * x[2] + p[7];
            let w = p[8] * x[0] + p[9] * x[1] + p[10] * x[2] + p[11];
            r[2 * i] = a / w - u[0];
            r[2 * i + 1] = b / w - u[1];
        }
    }
    fn jacobian(&self, p: &DVector<f64>, j: &mut DMatrix<f64>, _: f64) {
        j.fill(0.0);
        for (i, x) in self.world.iter().enumerate() {
            let xh = [x[0], x[1], x[2], 1.0];
            let a = p[0] * x[0] + p[1] * x[1] + p[2] * x[2] + p[3];
            let b = p[4] * x[0] + p[5] * x[1] + p[6] * x[2] + p[7];
            let w = p[8] * x[0] + p[9] * x[1] + p[10] * x[2] + p[11];
            for c in 0..4 {
                j[(2 * i, c)] = xh[c] / w;
                j[(2 * i, 8 + c)] = -a * xh[c] / (w * w);
                j[(2 * i + 1, 4 + c)] = xh[c] / w;
                j[(2 * i + 1, 8 + c)] = -b * xh[c] / (w * w);
            }
        }
    }
}

/// Checks the correspondences: as many image as world points, at least [`MIN_POINTS`], finite,
/// world points not coplanar.
pub fn check_correspondences(world: &[[f64; 3]], image: &[[f64; 2]]) -> Result<(), KernelError> {
    if world.len() != image.len() {
        return Err(KernelError::invalid(
            "image",
            format!(
                "must hold as many points as world ({}), got {}",
                world.len(),
                image.len()
            ),
        ));
    }
    if world.len() < MIN_POINTS {
        return Err(KernelError::invalid(
            "world",
            format!(
                "needs at least {MIN_POINTS} correspondences, got {}",
                world.len()
            ),
        ));
    }
    if let Some(i) = world.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(KernelError::invalid(
            format!("world[{i}]"),
            "coordinates must be finite",
        ));
    }
    if let Some(i) = image.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(KernelError::invalid(
            format!("image[{i}]"),
            "coordinates must be finite",
        ));
    }
    let (_, spread) = world_normalization(world);
    if !(spread[0] > 1e-9 * spread[2]) {
        return Err(KernelError::invalid(
            "world",
            "the points are coplanar (or collinear): a projection matrix needs points off one plane (use calibrate/camera for a planar target)",
        ));
    }
    Ok(())
}

/// The similarity `T` (4x4 as centroid and scale) that centres the points and scales them to
/// mean distance `sqrt 3`, and the eigenvalues (ascending) of their normalised scatter.
fn world_normalization(world: &[[f64; 3]]) -> ((Vector3<f64>, f64), [f64; 3]) {
    let n = world.len().max(1) as f64;
    let mut c = Vector3::zeros();
    for p in world {
        c += Vector3::from(*p);
    }
    c /= n;
    let mean = world
        .iter()
        .map(|p| (Vector3::from(*p) - c).norm())
        .sum::<f64>()
        / n;
    let s = if mean > 0.0 { 3f64.sqrt() / mean } else { 1.0 };
    let mut scatter = Matrix3::zeros();
    for p in world {
        let q = (Vector3::from(*p) - c) * s;
        scatter += q * q.transpose();
    }
    let mut e: Vec<f64> = SymmetricEigen::new(scatter)
        .eigenvalues
        .iter()
        .copied()
        .collect();
    e.sort_by(f64::total_cmp);
    ((c, s), [e[0], e[1], e[2]])
}

/// Projection matrix, factorisation and rms of `world -> image` (module docs). Errors name
/// `world` / `image` (too few, lengths, coplanar, non-finite) or report a failed fit.
pub fn calibrate_dlt(world: &[[f64; 3]], image: &[[f64; 2]]) -> Result<DltResult, KernelError> {
    check_correspondences(world, image)?;
    let ((c, s), _) = world_normalization(world);
    let ti = hartley(image, "image").map_err(|e| e.into_kernel())?;
    let mut ata = SMatrix::<f64, 12, 12>::zeros();
    for (x, u) in world.iter().zip(image) {
        let q = (Vector3::from(*x) - c) * s;
        let xh = [q[0], q[1], q[2], 1.0];
        let [a, b] = apply_affine(&ti, *u);
        let mut r1 = [0.0; 12];
        let mut r2 = [0.0; 12];
        for k in 0..4 {
            r1[4 + k] = -xh[k];
            r1[8 + k] = b * xh[k];
            r2[k] = xh[k];
            r2[8 + k] = -a * xh[k];
        }
        for r in [r1, r2] {
            for i in 0..12 {
                for j in i..12 {
                    ata[(i, j)] += r[i] * r[j];
                }
            }
        }
    }
    for i in 0..12 {
        for j in 0..i {
            ata[(i, j)] = ata[(j, i)];
        }
    }
    let eig = SymmetricEigen::new(ata);
    let mut order: Vec<usize> = (0..12).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let pn = eig.eigenvectors.column(order[0]);
    let pn = Matrix3x4::from_fn(|i, j| pn[4 * i + j]);
    // Denormalise: P = T_img^-1 P_n T_world, T_world = [[s I, -s c], [0, 1]].
    let mut tw = nalgebra::Matrix4::<f64>::identity() * s;
    tw[(3, 3)] = 1.0;
    for i in 0..3 {
        tw[(i, 3)] = -s * c[i];
    }
    let ti_inv = ti
        .try_inverse()
        .ok_or_else(|| KernelError::Failed("image normalisation".into()))?;
    let p0 = ti_inv * pn * tw;
    let p0 = p0 / p0.norm();
    let prob = Reprojection { world, image };
    let start = DVector::from_iterator(12, (0..12).map(|k| p0[(k / 4, k % 4)]));
    let rep = levenberg_marquardt(
        &prob,
        start,
        &LmParams {
            max_iterations: 200,
            ..LmParams::default()
        },
    );
    let p = Matrix3x4::from_fn(|i, j| rep.params[4 * i + j]);
    factor(&p, world, image)
}

/// Factors `p` (module docs, step 3) and measures its rms on the correspondences.
pub fn factor(
    p: &Matrix3x4<f64>,
    world: &[[f64; 3]],
    image: &[[f64; 2]],
) -> Result<DltResult, KernelError> {
    let failed = || {
        KernelError::invalid(
            "world",
            "the correspondences do not determine a finite camera",
        )
    };
    let mut p = *p;
    let m: Matrix3<f64> = p.fixed_view::<3, 3>(0, 0).into_owned();
    let det = m.determinant();
    if !(det.abs() > 1e-14 * m.norm().powi(3)) || !p.iter().all(|v| v.is_finite()) {
        return Err(failed());
    }
    if det < 0.0 {
        p = -p;
    }
    let m: Matrix3<f64> = p.fixed_view::<3, 3>(0, 0).into_owned();
    let (k, r) = rq3(&m);
    let scale = k[(2, 2)];
    let k = k / scale;
    let p = p / scale;
    let k_inv = k.try_inverse().ok_or_else(failed)?;
    let t = k_inv * p.column(3);
    let mut sum = 0.0;
    for (x, u) in world.iter().zip(image) {
        let v = p * nalgebra::Vector4::new(x[0], x[1], x[2], 1.0);
        sum += (v[0] / v[2] - u[0]).powi(2) + (v[1] / v[2] - u[1]).powi(2);
    }
    let rms = (sum / world.len() as f64).sqrt();
    if !rms.is_finite() {
        return Err(failed());
    }
    Ok(DltResult { p, k, r, t, rms })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::calibrate::camera::rodrigues;
    use crate::kernels::geometry::rng::Rng;

    #[test]
    fn rq_factors_into_upper_triangular_times_rotation() {
        let k = Matrix3::new(800.0, 2.0, 320.0, 0.0, 780.0, 250.0, 0.0, 0.0, 1.0);
        let r = rodrigues(&Vector3::new(0.3, -0.5, 1.2));
        let (k2, r2) = rq3(&(k * r * 3.0));
        assert!((k2 / k2[(2, 2)] - k).norm() < 1e-9 * k.norm());
        assert!((r2 - r).norm() < 1e-12);
    }

    /// Exact projections of 20 random points: K, R, t to 1e-4 relative (the acceptance).
    #[test]
    fn dlt_recovers_k_r_t_exactly() {
        let mut rng = Rng::new(17);
        let k = Matrix3::new(812.0, 1.5, 331.0, 0.0, 798.0, 247.0, 0.0, 0.0, 1.0);
        let r = rodrigues(&Vector3::new(0.2, -0.4, 0.1));
        let t = Vector3::new(0.3, -0.2, 6.0);
        let world: Vec<[f64; 3]> = (0..20)
            .map(|_| {
                [
                    2.0 * rng.uniform() - 1.0,
                    2.0 * rng.uniform() - 1.0,
                    2.0 * rng.uniform() - 1.0,
                ]
            })
            .collect();
        let image: Vec<[f64; 2]> = world
            .iter()
            .map(|x| {
                let v = k * (r * Vector3::from(*x) + t);
                [v[0] / v[2], v[1] / v[2]]
            })
            .collect();
        let d = calibrate_dlt(&world, &image).unwrap();
        let rel = |a: f64, b: f64| (a - b).abs() / b.abs().max(1.0);
        for i in 0..3 {
            for j in 0..3 {
                assert!(
                    rel(d.k[(i, j)], k[(i, j)]) < 1e-4,
                    "K {i}{j}: {} vs {}",
                    d.k[(i, j)],
                    k[(i, j)]
                );
                assert!((d.r[(i, j)] - r[(i, j)]).abs() < 1e-4);
            }
            assert!((d.t[i] - t[i]).abs() < 1e-4 * t.norm(), "t {:?}", d.t);
        }
        assert!((d.r.determinant() - 1.0).abs() < 1e-9);
        assert!(d.rms < 1e-6, "{}", d.rms);
        // Coplanar points and too few points are refused, naming the field.
        let flat: Vec<[f64; 3]> = world.iter().map(|p| [p[0], p[1], 0.0]).collect();
        match calibrate_dlt(&flat, &image) {
            Err(KernelError::Invalid { field, .. }) => assert_eq!(field, "world"),
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            calibrate_dlt(&world[..5], &image[..5]),
            Err(KernelError::Invalid { .. })
        ));
        match calibrate_dlt(&world, &image[..19]) {
            Err(KernelError::Invalid { field, .. }) => assert_eq!(field, "image"),
            other => panic!("{other:?}"),
        }
    }
}
