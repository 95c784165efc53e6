//! A stereo rig from paired views of a planar target, each camera's intrinsics known.
//!
//! The unknowns are the right camera's pose relative to the left, `x_r = R x_l + t`, and the
//! left camera's pose of every view `(R_i, t_i)`; the right camera then sees view `i` from
//! `(R R_i, R t_i + t)`. Initialisation: each camera's pose of each view from the plane-to-image
//! homography on undistorted normalised points ([`pose_from_homography`]), refined alone by LM;
//! `(R, t)` the component-wise median over the views of `R_r,i R_l,i^T` (as a Rodrigues vector)
//! and `t_r,i - R t_l,i`, as OpenCV. Then Levenberg-Marquardt over `(R, t)` and every `(R_i, t_i)`
//! on the reprojection error in both images (intrinsics fixed, OpenCV's `CALIB_FIX_INTRINSIC`),
//! analytic Jacobian accumulated block by block.
//!
//! `E = [t]_x R` and `F = K_r^-T E K_l^-1` (scaled to `F[2][2] = 1` when that entry is not tiny,
//! as OpenCV), so `x_r^T F x_l = 0`. `rms` is OpenCV's: `sqrt(sum |e|^2 / (2 N))` over the `N`
//! points of each image of every pair.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use super::camera::{
    Distortion, project_camera_point, project_with_jacobian, rodrigues, rodrigues_derivatives,
    rotation_vector, skew, undistort_pixel,
};
use super::zhang::{
    Accumulator, ITERATIONS, MAX_VIEWS, Pose, check_view_points, check_world, plane_frame,
    pose_from_homography,
};
use crate::kernels::geometry::lm::{LmParams, Problem, levenberg_marquardt_stop};
use crate::kernels::geometry::transform::fit_homography;
use crate::kernels::{KernelError, Stop};

/// A pair's target points in the plane frame and their left and right pixels.
type PlanePair = (Vec<[f64; 3]>, Vec<[f64; 2]>, Vec<[f64; 2]>);

/// One pair of views of the target.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoView {
    /// Target points (coplanar).
    pub world: Vec<[f64; 3]>,
    /// Their pixels in the left image.
    pub left: Vec<[f64; 2]>,
    /// Their pixels in the right image.
    pub right: Vec<[f64; 2]>,
}

/// A camera's intrinsics and distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// `K`.
    pub k: Matrix3<f64>,
    /// `[k1, k2, p1, p2, k3]`.
    pub dist: Distortion,
}

/// A calibrated rig.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoCalibration {
    /// Right from left: `x_r = R x_l + t`.
    pub r: Matrix3<f64>,
    /// Right from left translation (the target's units).
    pub t: Vector3<f64>,
    /// Essential matrix `[t]_x R`.
    pub e: Matrix3<f64>,
    /// Fundamental matrix (pixels, `x_r^T F x_l = 0`).
    pub f: Matrix3<f64>,
    /// rms reprojection error over both images (px).
    pub rms: f64,
    /// The left camera's pose of each view.
    pub left_poses: Vec<Pose>,
    /// LM iterations run.
    pub iterations: usize,
}

/// Checks the pairs' shapes (errors name `views`, `views[i].world`, `.left`, `.right`).
pub fn check_stereo_views(views: &[StereoView]) -> Result<(), KernelError> {
    if views.is_empty() || views.len() > MAX_VIEWS {
        return Err(KernelError::invalid(
            "views",
            format!("must hold 1 to {MAX_VIEWS} view pairs, got {}", views.len()),
        ));
    }
    for (i, v) in views.iter().enumerate() {
        check_world(i, &v.world)?;
        check_view_points(i, "left", &v.left, v.world.len())?;
        check_view_points(i, "right", &v.right, v.world.len())?;
    }
    Ok(())
}

/// Pose of a view of planar points `plane` (`Z = 0`) seen at `image` by camera `cam`: the
/// homography on undistorted normalised points, then LM on the pixel reprojection error.
pub fn planar_pose(
    plane: &[[f64; 3]],
    image: &[[f64; 2]],
    cam: &Intrinsics,
    field: &str,
) -> Result<Pose, KernelError> {
    let id = Matrix3::identity();
    let norm: Option<Vec<[f64; 2]>> = image
        .iter()
        .map(|p| undistort_pixel(*p, &cam.k, &cam.dist, &id, &id))
        .collect();
    let norm = norm.ok_or_else(|| {
        KernelError::invalid(
            field.to_string(),
            "points outside the distortion model's domain",
        )
    })?;
    let src: Vec<[f64; 2]> = plane.iter().map(|p| [p[0], p[1]]).collect();
    let h = fit_homography(&src, &norm, true).map_err(|e| {
        KernelError::invalid(
            field.to_string(),
            format!("no homography from the target: {e}"),
        )
    })?;
    let pose = pose_from_homography(&h)
        .ok_or_else(|| KernelError::invalid(field.to_string(), "no pose for this view"))?;
    let prob = PoseProblem {
        world: plane,
        image,
        cam,
    };
    let w = rotation_vector(&pose.r);
    let p0 = DVector::from_vec(vec![w[0], w[1], w[2], pose.t[0], pose.t[1], pose.t[2]]);
    let rep = levenberg_marquardt_stop(
        &prob,
        p0,
        &LmParams {
            max_iterations: 30,
            ..LmParams::default()
        },
        Stop::never(),
    )?;
    let p = rep.params;
    Ok(Pose {
        r: rodrigues(&Vector3::new(p[0], p[1], p[2])),
        t: Vector3::new(p[3], p[4], p[5]),
    })
}

struct PoseProblem<'a> {
    world: &'a [[f64; 3]],
    image: &'a [[f64; 2]],
    cam: &'a Intrinsics,
}

impl Problem for PoseProblem<'_> {
    fn residual_count(&self) -> usize {
        2 * self.world.len()
    }
    fn residuals(&self, p: &DVector<f64>, r: &mut DVector<f64>) {
        let rot = rodrigues(&Vector3::new(p[0], p[1], p[2]));
        let t = Vector3::new(p[3], p[4], p[5]);
        for (i, (x, u)) in self.world.iter().zip(self.image).enumerate() {
            let q =
                project_camera_point(&(rot * Vector3::from(*x) + t), &self.cam.k, &self.cam.dist)
                    .unwrap_or([1e6, 1e6]);
            r[2 * i] = q[0] - u[0];
            r[2 * i + 1] = q[1] - u[1];
        }
    }
}

/// The joint stereo problem: `[w, t]` of the rig, then `[w_i, t_i]` per view.
struct Rig<'a> {
    views: &'a [PlanePair],
    left: &'a Intrinsics,
    right: &'a Intrinsics,
}

fn vec3(p: &DVector<f64>, o: usize) -> Vector3<f64> {
    Vector3::new(p[o], p[o + 1], p[o + 2])
}

impl Problem for Rig<'_> {
    fn residual_count(&self) -> usize {
        4 * self.views.iter().map(|v| v.0.len()).sum::<usize>()
    }
    fn residuals(&self, p: &DVector<f64>, r: &mut DVector<f64>) {
        let rr = rodrigues(&vec3(p, 0));
        let tr = vec3(p, 3);
        let mut i = 0;
        for (v, (world, l, rt)) in self.views.iter().enumerate() {
            let rl = rodrigues(&vec3(p, 6 + 6 * v));
            let tl = vec3(p, 9 + 6 * v);
            for ((x, a), b) in world.iter().zip(l).zip(rt) {
                let pl = rl * Vector3::from(*x) + tl;
                let pr = rr * pl + tr;
                let qa =
                    project_camera_point(&pl, &self.left.k, &self.left.dist).unwrap_or([1e6, 1e6]);
                let qb = project_camera_point(&pr, &self.right.k, &self.right.dist)
                    .unwrap_or([1e6, 1e6]);
                r[i] = qa[0] - a[0];
                r[i + 1] = qa[1] - a[1];
                r[i + 2] = qb[0] - b[0];
                r[i + 3] = qb[1] - b[1];
                i += 4;
            }
        }
    }
    fn normal_equations(
        &self,
        p: &DVector<f64>,
        r: &DVector<f64>,
        jtj: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
        _: f64,
    ) {
        let n = p.len();
        let mut acc = Accumulator::new(n);
        let wr = vec3(p, 0);
        let rr = rodrigues(&wr);
        let drr = rodrigues_derivatives(&wr);
        let tr = vec3(p, 3);
        let mut i = 0;
        for (v, (world, _, _)) in self.views.iter().enumerate() {
            let o = 6 + 6 * v;
            let wl = vec3(p, o);
            let rl = rodrigues(&wl);
            let drl = rodrigues_derivatives(&wl);
            let tl = vec3(p, o + 3);
            for x in world {
                let xv = Vector3::from(*x);
                let pl = rl * xv + tl;
                let pr = rr * pl + tr;
                if !(pl[2] > 0.0 && pr[2] > 0.0) {
                    i += 4;
                    continue;
                }
                let (_, jl) = project_with_jacobian(&pl, &self.left.k, &self.left.dist);
                let (_, jr) = project_with_jacobian(&pr, &self.right.k, &self.right.dist);
                // d pl / d(w_i, t_i); d pr / d(w, t) and d(w_i, t_i).
                let dpl: [Vector3<f64>; 6] = [
                    drl[0] * xv,
                    drl[1] * xv,
                    drl[2] * xv,
                    Vector3::x(),
                    Vector3::y(),
                    Vector3::z(),
                ];
                let dpr_rig: [Vector3<f64>; 6] = [
                    drr[0] * pl,
                    drr[1] * pl,
                    drr[2] * pl,
                    Vector3::x(),
                    Vector3::y(),
                    Vector3::z(),
                ];
                let dot = |row: &[f64; 3], d: &Vector3<f64>| {
                    row[0] * d[0] + row[1] * d[1] + row[2] * d[2]
                };
                for c in 0..2 {
                    let mut idx = [0usize; 6];
                    let mut val = [0.0; 6];
                    for q in 0..6 {
                        idx[q] = o + q;
                        val[q] = dot(&jl.point[c], &dpl[q]);
                    }
                    acc.add(&idx, &val, r[i + c]);
                    let mut idx = [0usize; 12];
                    let mut val = [0.0; 12];
                    for q in 0..6 {
                        idx[q] = q;
                        val[q] = dot(&jr.point[c], &dpr_rig[q]);
                        idx[6 + q] = o + q;
                        val[6 + q] = dot(&jr.point[c], &(rr * dpl[q]));
                    }
                    acc.add(&idx, &val, r[i + 2 + c]);
                }
                i += 4;
            }
        }
        acc.finish(jtj, g);
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// `(E, F)` of a rig `(r, t)` with cameras `kl`, `kr` (module docs).
pub fn essential_fundamental(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    kl: &Matrix3<f64>,
    kr: &Matrix3<f64>,
) -> Option<(Matrix3<f64>, Matrix3<f64>)> {
    let e = skew(t) * r;
    let f = kr.try_inverse()?.transpose() * e * kl.try_inverse()?;
    let f = if f[(2, 2)].abs() > 1e-12 * f.norm() {
        f / f[(2, 2)]
    } else {
        f / f.norm()
    };
    Some((e, f))
}

/// Calibrates the rig (module docs). `max_iterations` caps the joint LM ([`ITERATIONS`]).
pub fn stereo_calibrate(
    views: &[StereoView],
    left: &Intrinsics,
    right: &Intrinsics,
    max_iterations: usize,
    stop: Stop<'_>,
) -> Result<StereoCalibration, KernelError> {
    check_stereo_views(views)?;
    ITERATIONS.check("max_iterations", max_iterations)?;
    let mut plane_views = Vec::with_capacity(views.len());
    let mut frames = Vec::with_capacity(views.len());
    let mut p0 = vec![0.0; 6];
    let (mut ws, mut ts) = (Vec::new(), Vec::new());
    for (i, v) in views.iter().enumerate() {
        stop.check()?;
        let frame = plane_frame(&v.world, &format!("views[{i}].world"))?;
        let plane: Vec<[f64; 3]> = v
            .world
            .iter()
            .map(|x| {
                let q = frame.r * Vector3::from(*x) + frame.t;
                [q[0], q[1], 0.0]
            })
            .collect();
        let pl = planar_pose(&plane, &v.left, left, &format!("views[{i}].left"))?;
        let pr = planar_pose(&plane, &v.right, right, &format!("views[{i}].right"))?;
        let r = pr.r * pl.r.transpose();
        ws.push(rotation_vector(&r));
        ts.push(pr.t - r * pl.t);
        let w = rotation_vector(&pl.r);
        p0.extend([w[0], w[1], w[2], pl.t[0], pl.t[1], pl.t[2]]);
        plane_views.push((plane, v.left.clone(), v.right.clone()));
        frames.push(frame);
    }
    for k in 0..3 {
        p0[k] = median(ws.iter().map(|w| w[k]).collect());
        p0[3 + k] = median(ts.iter().map(|t| t[k]).collect());
    }
    let rig = Rig {
        views: &plane_views,
        left,
        right,
    };
    let lm = LmParams {
        max_iterations,
        gradient_tol: 1e-10,
        step_tol: 1e-12,
        cost_tol: 1e-12,
        ..LmParams::default()
    };
    let rep = levenberg_marquardt_stop(&rig, DVector::from_vec(p0), &lm, stop)?;
    let p = &rep.params;
    let r = rodrigues(&vec3(p, 0));
    let t = vec3(p, 3);
    let npts: usize = plane_views.iter().map(|v| v.0.len()).sum();
    let rms = (2.0 * rep.cost / (2 * npts) as f64).sqrt();
    let (e, f) = essential_fundamental(&r, &t, &left.k, &right.k)
        .ok_or_else(|| KernelError::invalid("K_right", "must be invertible"))?;
    if !(rms.is_finite() && t.iter().all(|v| v.is_finite())) {
        return Err(KernelError::invalid(
            "views",
            "the stereo calibration diverged (inconsistent pairs?)",
        ));
    }
    let left_poses = (0..views.len())
        .map(|v| {
            let rl = rodrigues(&vec3(p, 6 + 6 * v));
            let tl = vec3(p, 9 + 6 * v);
            Pose {
                r: rl * frames[v].r,
                t: rl * frames[v].t + tl,
            }
        })
        .collect();
    Ok(StereoCalibration {
        r,
        t,
        e,
        f,
        rms,
        left_poses,
        iterations: rep.iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::calibrate::camera::project_point;
    use crate::kernels::calibrate::zhang::tests::{D_TRUE, k_true, synthetic_views};
    use crate::kernels::geometry::rng::Rng;

    #[test]
    fn rig_is_recovered_from_noisy_pairs() {
        let (views, poses) = synthetic_views(&k_true(), &D_TRUE, 10, 0.0, 21);
        let kr = Matrix3::new(540.0, 0.0, 330.0, 0.0, 538.0, 240.0, 0.0, 0.0, 1.0);
        let dr: Distortion = [-0.25, 0.07, 0.0, 0.001, 0.0];
        let r = rodrigues(&Vector3::new(0.01, -0.03, 0.005));
        let t = Vector3::new(-3.3, 0.04, 0.05);
        let mut rng = Rng::new(4);
        let pairs: Vec<StereoView> = views
            .iter()
            .zip(&poses)
            .map(|(v, p)| StereoView {
                world: v.world.clone(),
                left: v
                    .image
                    .iter()
                    .map(|q| [q[0] + 0.1 * rng.normal(), q[1] + 0.1 * rng.normal()])
                    .collect(),
                right: v
                    .world
                    .iter()
                    .map(|x| {
                        let q = project_point(x, &kr, &dr, &(r * p.r), &(r * p.t + t)).unwrap();
                        [q[0] + 0.1 * rng.normal(), q[1] + 0.1 * rng.normal()]
                    })
                    .collect(),
            })
            .collect();
        let left = Intrinsics {
            k: k_true(),
            dist: D_TRUE,
        };
        let right = Intrinsics { k: kr, dist: dr };
        let s = stereo_calibrate(&pairs, &left, &right, 100, Stop::never()).unwrap();
        println!("rms {} t {:?}", s.rms, s.t);
        assert!((s.t - t).norm() < 0.01 * t.norm());
        assert!((s.r - r).norm() < 1e-3);
        assert!((s.rms - 0.1 * 2f64.sqrt()).abs() < 0.03);
        // The epipolar constraint holds on the (noise-free) projections.
        let x = [2.0, 3.0, 0.0];
        let a = project_point(&x, &k_true(), &[0.0; 5], &poses[0].r, &poses[0].t).unwrap();
        let b = project_point(
            &x,
            &kr,
            &[0.0; 5],
            &(s.r * poses[0].r),
            &(s.r * poses[0].t + s.t),
        )
        .unwrap();
        let v = Vector3::new(b[0], b[1], 1.0).transpose() * s.f * Vector3::new(a[0], a[1], 1.0);
        assert!(v[0].abs() < 1e-2, "{}", v[0]);
    }
}
