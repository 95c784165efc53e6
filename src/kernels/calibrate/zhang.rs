//! Camera calibration from views of a planar target (Zhang, "A flexible new technique for camera
//! calibration", PAMI 2000), with OpenCV's distortion model.
//!
//! 1. Each view's world points are mapped into the target's plane (`Z = 0` as given, else the
//!    plane fitted through them) and a homography `H_i` (plane -> pixels) is fitted
//!    ([`fit_homography`]: normalised DLT, then LM on the transfer error).
//! 2. Closed-form intrinsics: with `B = K^-T K^-1` each view gives `h1^T B h2 = 0` and
//!    `h1^T B h1 = h2^T B h2` (`h_k` the columns of `H_i`). `b` (the 6 entries of `B`) is the
//!    smallest singular vector of the stacked constraints, computed on pixels shifted to the
//!    image centre and scaled by `max(w, h)` (conditioning). Zero skew is imposed (`B12 = 0`), a
//!    fixed principal point (`B13 = B23 = 0` in the centred frame) and a fixed aspect ratio
//!    `a = fx / fy` (`B22 = a^2 B11`) likewise. Then `u0 = -B13 / B11`, `v0 = -B23 / B22`,
//!    `lambda = B33 - B13^2 / B11 - B23^2 / B22`, `fx = sqrt(lambda / B11)`,
//!    `fy = sqrt(lambda / B22)`. When noise makes that fail (a non-positive `lambda / B11`), the
//!    principal point is fixed at the centre and the aspect at 1, as OpenCV's initialisation.
//! 3. Extrinsics per view: `lambda = 1 / |K^-1 h1|`, `r1 = lambda K^-1 h1`, `r2 = lambda K^-1 h2`,
//!    `r3 = r1 x r2`, `t = lambda K^-1 h3` (sign chosen so the target is in front), `R` made a
//!    rotation by SVD.
//! 4. Joint Levenberg-Marquardt over `fx, fy, cx, cy`, `k1, k2, p1, p2, k3` and every view's
//!    Rodrigues vector and translation on the reprojection error, with an analytic Jacobian whose
//!    normal equations are accumulated block by block (each residual depends on the intrinsics and
//!    one pose). Options hold the principal point, the aspect ratio, the tangential terms
//!    (`p1 = p2 = 0`) or `k3` (`= 0`) fixed, as OpenCV's `CALIB_FIX_*` flags.
//!
//! `rms` is OpenCV's: `sqrt(sum |e_i|^2 / N)` over the `N` points of every view (`e_i` the 2-D
//! reprojection error); a view's `rms` the same over its points.

use nalgebra::{DMatrix, DVector, Matrix3, Vector3};

use super::camera::{
    Distortion, nearest_rotation, project_camera_point, project_with_jacobian, rodrigues,
    rodrigues_derivatives, rotation_vector,
};
use crate::kernels::geometry::lm::{LmParams, Problem, levenberg_marquardt_stop};
use crate::kernels::geometry::transform::fit_homography;
use crate::kernels::range::Range;
use crate::kernels::{KernelError, Stop};

/// One view's target points in its plane frame (`Z = 0`) and their pixels.
pub type PlaneView = (Vec<[f64; 3]>, Vec<[f64; 2]>);

/// Accepted LM iteration caps.
pub const ITERATIONS: Range = Range::int(1, 1000);
/// Most views of one calibration.
pub const MAX_VIEWS: usize = 200;
/// Most points per view.
pub const MAX_POINTS_PER_VIEW: usize = 10_000;
/// Fewest points per view (a homography).
pub const MIN_POINTS_PER_VIEW: usize = 4;

/// One view of the target: world points and where they are in the image.
#[derive(Clone, Debug, PartialEq)]
pub struct View {
    /// Target points (any unit; coplanar).
    pub world: Vec<[f64; 3]>,
    /// Their pixels, as many.
    pub image: Vec<[f64; 2]>,
}

/// A world-to-camera pose: `x_c = R X + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation.
    pub r: Matrix3<f64>,
    /// Translation.
    pub t: Vector3<f64>,
}

/// What the calibration holds fixed (OpenCV's `CALIB_FIX_*` flags).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct CalibrationFlags {
    /// Keep `(cx, cy)` at the image centre `((w - 1) / 2, (h - 1) / 2)`.
    pub fix_principal_point: bool,
    /// Keep `fx / fy` at this ratio (OpenCV's `CALIB_FIX_ASPECT_RATIO` with ratio 1 by default).
    pub fix_aspect_ratio: Option<f64>,
    /// `p1 = p2 = 0` (`CALIB_ZERO_TANGENT_DIST`).
    pub zero_tangent: bool,
    /// `k3 = 0` (`CALIB_FIX_K3`).
    pub fix_k3: bool,
}

/// Settings of [`calibrate_camera`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationParams {
    /// Image `[width, height]` (px): the centre for the fixed principal point and conditioning.
    pub image_size: [usize; 2],
    /// What is held fixed.
    pub flags: CalibrationFlags,
    /// LM iteration cap ([`ITERATIONS`]).
    pub max_iterations: usize,
}

impl CalibrationParams {
    /// Defaults for an image of `width x height`: nothing fixed, 100 iterations.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            image_size: [width, height],
            flags: CalibrationFlags::default(),
            max_iterations: 100,
        }
    }
}

/// A calibrated camera.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraCalibration {
    /// Intrinsics (zero skew).
    pub k: Matrix3<f64>,
    /// `[k1, k2, p1, p2, k3]`.
    pub dist: Distortion,
    /// Overall rms reprojection error (px).
    pub rms: f64,
    /// Each view's pose.
    pub poses: Vec<Pose>,
    /// Each view's rms (px).
    pub view_rms: Vec<f64>,
    /// LM iterations run.
    pub iterations: usize,
}

/// Checks the views' shapes: count, equal lengths, enough and finite points. Errors name
/// `views`, `views[i].world`, `views[i].image`.
pub fn check_views(views: &[View], min_views: usize) -> Result<(), KernelError> {
    if views.len() < min_views || views.len() > MAX_VIEWS {
        return Err(KernelError::invalid(
            "views",
            format!(
                "must hold {min_views} to {MAX_VIEWS} views, got {}",
                views.len()
            ),
        ));
    }
    for (i, v) in views.iter().enumerate() {
        check_world(i, &v.world)?;
        check_view_points(i, "image", &v.image, v.world.len())?;
    }
    Ok(())
}

/// Checks `views[i].world`: [`MIN_POINTS_PER_VIEW`] to [`MAX_POINTS_PER_VIEW`] points, every
/// coordinate finite.
pub(crate) fn check_world(i: usize, world: &[[f64; 3]]) -> Result<(), KernelError> {
    let n = world.len();
    if !(MIN_POINTS_PER_VIEW..=MAX_POINTS_PER_VIEW).contains(&n) {
        return Err(KernelError::invalid(
            format!("views[{i}].world"),
            format!("must hold {MIN_POINTS_PER_VIEW} to {MAX_POINTS_PER_VIEW} points, got {n}"),
        ));
    }
    check_view_points(i, "world", world, n)
}

/// Checks `views[i].<name>`: `n` points (as many as `views[i].world`), every coordinate finite.
pub(crate) fn check_view_points<const D: usize>(
    i: usize,
    name: &str,
    pts: &[[f64; D]],
    n: usize,
) -> Result<(), KernelError> {
    if pts.len() != n {
        return Err(KernelError::invalid(
            format!("views[{i}].{name}"),
            format!(
                "must hold as many points as views[{i}].world ({n}), got {}",
                pts.len()
            ),
        ));
    }
    if pts.iter().any(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(KernelError::invalid(
            format!("views[{i}].{name}"),
            "coordinates must be finite",
        ));
    }
    Ok(())
}

/// The target's plane frame of a view: `X_p = Rp (X - c)` with `Z_p = 0` on the plane
/// (identity when every `Z` is already 0). Errors when the points are not coplanar (relative
/// out-of-plane spread above `1e-6`) or collinear.
pub fn plane_frame(world: &[[f64; 3]], field: &str) -> Result<Pose, KernelError> {
    if world.iter().all(|p| p[2] == 0.0) {
        return Ok(Pose {
            r: Matrix3::identity(),
            t: Vector3::zeros(),
        });
    }
    let n = world.len() as f64;
    let c = world
        .iter()
        .fold(Vector3::zeros(), |a, p| a + Vector3::from(*p))
        / n;
    let mut s = Matrix3::zeros();
    for p in world {
        let q = Vector3::from(*p) - c;
        s += q * q.transpose();
    }
    let eig = nalgebra::SymmetricEigen::new(s);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let (lo, mid, hi) = (
        eig.eigenvalues[order[0]],
        eig.eigenvalues[order[1]],
        eig.eigenvalues[order[2]],
    );
    if !(mid > 1e-12 * hi) {
        return Err(KernelError::invalid(
            field.to_string(),
            "the points are collinear",
        ));
    }
    if lo > 1e-12 * hi {
        return Err(KernelError::invalid(
            field.to_string(),
            "the points must lie on one plane (a planar target); use calibrate/dlt for a 3-D target",
        ));
    }
    let e1: Vector3<f64> = eig.eigenvectors.column(order[2]).into_owned();
    let e2: Vector3<f64> = eig.eigenvectors.column(order[1]).into_owned();
    let e3 = e1.cross(&e2);
    let r = Matrix3::from_rows(&[e1.transpose(), e2.transpose(), e3.transpose()]);
    Ok(Pose { r, t: -(r * c) })
}

/// `[a, b]` plane coordinates of each world point of a view under its [`plane_frame`].
fn plane_points(world: &[[f64; 3]], frame: &Pose) -> Vec<[f64; 2]> {
    world
        .iter()
        .map(|p| {
            let q = frame.r * Vector3::from(*p) + frame.t;
            [q[0], q[1]]
        })
        .collect()
}

/// The pose of a plane seen through the homography `h` (plane `[a, b, 1]` -> normalised image
/// coordinates `K^-1 x`), step 3 of the module docs.
pub fn pose_from_homography(h: &Matrix3<f64>) -> Option<Pose> {
    let (h1, h2, h3) = (
        h.column(0).into_owned(),
        h.column(1).into_owned(),
        h.column(2).into_owned(),
    );
    let n1 = h1.norm();
    let n2 = h2.norm();
    if !(n1 > 0.0 && n2 > 0.0) {
        return None;
    }
    let mut lambda = 2.0 / (n1 + n2);
    if h3[2] * lambda < 0.0 {
        lambda = -lambda;
    }
    let r1 = h1 * lambda;
    let r2 = h2 * lambda;
    let r3 = r1.cross(&r2);
    let r = nearest_rotation(&Matrix3::from_columns(&[r1, r2, r3]));
    let t = h3 * lambda;
    (r.iter().all(|v| v.is_finite()) && t.iter().all(|v| v.is_finite())).then_some(Pose { r, t })
}

/// Closed-form intrinsics from plane-to-pixel homographies (module docs, step 2); `None` when
/// the constraints do not give a positive-definite `B`.
pub fn closed_form_intrinsics(
    homographies: &[Matrix3<f64>],
    size: [usize; 2],
    fix_pp: bool,
    aspect: Option<f64>,
) -> Option<Matrix3<f64>> {
    let c0 = [
        (size[0].max(1) - 1) as f64 * 0.5,
        (size[1].max(1) - 1) as f64 * 0.5,
    ];
    let s = size[0].max(size[1]).max(1) as f64;
    let t = Matrix3::new(
        1.0 / s,
        0.0,
        -c0[0] / s,
        0.0,
        1.0 / s,
        -c0[1] / s,
        0.0,
        0.0,
        1.0,
    );
    // b = N c: the free coordinates of [B11, B12, B22, B13, B23, B33].
    let a2 = aspect.map(|a| a * a);
    let basis: Vec<[f64; 6]> = {
        let mut cols = Vec::new();
        match a2 {
            Some(a2) => cols.push([1.0, 0.0, a2, 0.0, 0.0, 0.0]),
            None => {
                cols.push([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
                cols.push([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
            }
        }
        if !fix_pp {
            cols.push([0.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
            cols.push([0.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
        }
        cols.push([0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        cols
    };
    let m = basis.len();
    let mut rows: Vec<f64> = Vec::new();
    let v = |h: &Matrix3<f64>, i: usize, j: usize| -> [f64; 6] {
        let (hi, hj) = (h.column(i), h.column(j));
        [
            hi[0] * hj[0],
            hi[0] * hj[1] + hi[1] * hj[0],
            hi[1] * hj[1],
            hi[2] * hj[0] + hi[0] * hj[2],
            hi[2] * hj[1] + hi[1] * hj[2],
            hi[2] * hj[2],
        ]
    };
    let mut nrows = 0;
    for h in homographies {
        let hn = t * h;
        let hn = hn / hn.norm();
        let v12 = v(&hn, 0, 1);
        let v11 = v(&hn, 0, 0);
        let v22 = v(&hn, 1, 1);
        for row in [v12, std::array::from_fn(|k| v11[k] - v22[k])] {
            for col in &basis {
                rows.push((0..6).map(|k| row[k] * col[k]).sum());
            }
            nrows += 1;
        }
    }
    if nrows < m - 1 {
        return None;
    }
    let a = DMatrix::from_row_slice(nrows, m, &rows);
    let ata = a.tr_mul(&a);
    let eig = nalgebra::SymmetricEigen::new(ata);
    let imin = (0..m).min_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]))?;
    let c = eig.eigenvectors.column(imin);
    let mut b = [0.0; 6];
    for (k, col) in basis.iter().enumerate() {
        for i in 0..6 {
            b[i] += c[k] * col[i];
        }
    }
    if b[0] < 0.0 {
        b.iter_mut().for_each(|x| *x = -*x);
    }
    let [b11, _, b22, b13, b23, b33] = b;
    if !(b11 > 0.0 && b22 > 0.0) {
        return None;
    }
    let u0 = -b13 / b11;
    let v0 = -b23 / b22;
    let lambda = b33 - b13 * b13 / b11 - b23 * b23 / b22;
    let (fx, fy) = ((lambda / b11).sqrt(), (lambda / b22).sqrt());
    if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0) {
        return None;
    }
    let kn = Matrix3::new(fx, 0.0, u0, 0.0, fy, v0, 0.0, 0.0, 1.0);
    // K = T^-1 K_n.
    let k = t.try_inverse()? * kn;
    Some(k / k[(2, 2)])
}

/// Indices of the free intrinsic slots `[fx, fy, cx, cy, k1, k2, p1, p2, k3]` under `flags`.
fn free_slots(flags: &CalibrationFlags) -> Vec<usize> {
    let mut s = vec![0];
    if flags.fix_aspect_ratio.is_none() {
        s.push(1);
    }
    if !flags.fix_principal_point {
        s.extend([2, 3]);
    }
    s.extend([4, 5]);
    if !flags.zero_tangent {
        s.extend([6, 7]);
    }
    if !flags.fix_k3 {
        s.push(8);
    }
    s
}

/// The joint problem: the intrinsic slots that are free, then 6 per view.
pub(crate) struct Bundle<'a> {
    pub(crate) views: &'a [PlaneView],
    /// Every slot's value at the start (the fixed ones keep it).
    pub(crate) base: [f64; 9],
    pub(crate) free: Vec<usize>,
    pub(crate) aspect: Option<f64>,
}

impl Bundle<'_> {
    pub(crate) fn intrinsics(&self, p: &DVector<f64>) -> (Matrix3<f64>, Distortion) {
        let mut s = self.base;
        for (i, &slot) in self.free.iter().enumerate() {
            s[slot] = p[i];
        }
        if let Some(a) = self.aspect {
            s[1] = s[0] / a;
        }
        let k = Matrix3::new(s[0], 0.0, s[2], 0.0, s[1], s[3], 0.0, 0.0, 1.0);
        (k, [s[4], s[5], s[6], s[7], s[8]])
    }

    fn pose(&self, p: &DVector<f64>, v: usize) -> (Vector3<f64>, Vector3<f64>) {
        let o = self.free.len() + 6 * v;
        (
            Vector3::new(p[o], p[o + 1], p[o + 2]),
            Vector3::new(p[o + 3], p[o + 4], p[o + 5]),
        )
    }
}

/// A far-off residual for a point behind the camera (keeps the cost finite but large, so LM
/// rejects steps that put points there).
const BEHIND: f64 = 1e6;

impl Problem for Bundle<'_> {
    fn residual_count(&self) -> usize {
        2 * self.views.iter().map(|v| v.0.len()).sum::<usize>()
    }
    fn residuals(&self, p: &DVector<f64>, r: &mut DVector<f64>) {
        let (k, d) = self.intrinsics(p);
        let mut i = 0;
        for (v, (world, image)) in self.views.iter().enumerate() {
            let (w, t) = self.pose(p, v);
            let rot = rodrigues(&w);
            for (x, u) in world.iter().zip(image) {
                let pc = rot * Vector3::from(*x) + t;
                match project_camera_point(&pc, &k, &d) {
                    Some(q) => {
                        r[i] = q[0] - u[0];
                        r[i + 1] = q[1] - u[1];
                    }
                    None => {
                        r[i] = BEHIND;
                        r[i + 1] = BEHIND;
                    }
                }
                i += 2;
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
        *jtj = DMatrix::zeros(n, n);
        *g = DVector::zeros(n);
        let (k, d) = self.intrinsics(p);
        let nf = self.free.len();
        let mut acc = Accumulator::new(n);
        let mut i = 0;
        for (v, (world, _)) in self.views.iter().enumerate() {
            let (w, t) = self.pose(p, v);
            let rot = rodrigues(&w);
            let dr = rodrigues_derivatives(&w);
            let o = nf + 6 * v;
            for x in world.iter() {
                let xv = Vector3::from(*x);
                let pc = rot * xv + t;
                if !(pc[2] > 0.0) {
                    i += 2;
                    continue;
                }
                let (_, j) = project_with_jacobian(&pc, &k, &d);
                let dpc = [dr[0] * xv, dr[1] * xv, dr[2] * xv];
                for c in 0..2 {
                    let mut idx = [0usize; 15];
                    let mut val = [0.0; 15];
                    let mut m = 0;
                    for (fi, &slot) in self.free.iter().enumerate() {
                        let dv = match slot {
                            0 => {
                                let mut dfx = j.intrinsics[c][0];
                                if let Some(a) = self.aspect {
                                    dfx += j.intrinsics[c][1] / a;
                                }
                                dfx
                            }
                            1..=3 => j.intrinsics[c][slot],
                            _ => j.distortion[c][slot - 4],
                        };
                        idx[m] = fi;
                        val[m] = dv;
                        m += 1;
                    }
                    for (q, d) in dpc.iter().enumerate() {
                        idx[m] = o + q;
                        val[m] = j.point[c][0] * d[0] + j.point[c][1] * d[1] + j.point[c][2] * d[2];
                        m += 1;
                    }
                    for q in 0..3 {
                        idx[m] = o + 3 + q;
                        val[m] = j.point[c][q];
                        m += 1;
                    }
                    acc.add(&idx[..m], &val[..m], r[i + c]);
                }
                i += 2;
            }
        }
        acc.finish(jtj, g);
    }
}

/// Sparse rows into dense normal equations: `J^T J` and `J^T r`, one residual row at a time.
pub(crate) struct Accumulator {
    jtj: DMatrix<f64>,
    g: DVector<f64>,
}

impl Accumulator {
    pub(crate) fn new(n: usize) -> Self {
        Self {
            jtj: DMatrix::zeros(n, n),
            g: DVector::zeros(n),
        }
    }

    /// Adds the row with entries `val` at columns `idx` and residual `r` (upper triangle only;
    /// [`Accumulator::finish`] mirrors it).
    #[inline]
    pub(crate) fn add(&mut self, idx: &[usize], val: &[f64], r: f64) {
        for (a, (&ia, &va)) in idx.iter().zip(val).enumerate() {
            self.g[ia] += va * r;
            for (&ib, &vb) in idx[a..].iter().zip(&val[a..]) {
                let (lo, hi) = if ia <= ib { (ia, ib) } else { (ib, ia) };
                self.jtj[(lo, hi)] += va * vb;
            }
        }
    }

    pub(crate) fn finish(self, jtj: &mut DMatrix<f64>, g: &mut DVector<f64>) {
        let mut m = self.jtj;
        let n = m.nrows();
        for c in 0..n {
            for r in (c + 1)..n {
                m[(r, c)] = m[(c, r)];
            }
        }
        *jtj = m;
        *g = self.g;
    }
}

/// Each view's per-point squared errors summed, and point counts, under `(k, d)` and `poses`.
pub fn view_errors(
    views: &[PlaneView],
    k: &Matrix3<f64>,
    d: &Distortion,
    poses: &[Pose],
) -> Vec<(f64, usize)> {
    views
        .iter()
        .zip(poses)
        .map(|((world, image), pose)| {
            let mut s = 0.0;
            for (x, u) in world.iter().zip(image) {
                let pc = pose.r * Vector3::from(*x) + pose.t;
                s += match project_camera_point(&pc, k, d) {
                    Some(q) => (q[0] - u[0]).powi(2) + (q[1] - u[1]).powi(2),
                    None => f64::INFINITY,
                };
            }
            (s, world.len())
        })
        .collect()
}

/// Zhang's calibration with distortion (module docs). Errors name `views` (too few, shapes, no
/// determinable intrinsics), `views[i].world` (not planar, collinear) or `views[i].image`.
pub fn calibrate_camera(
    views: &[View],
    params: &CalibrationParams,
    stop: Stop<'_>,
) -> Result<CameraCalibration, KernelError> {
    check_views(views, 2)?;
    ITERATIONS.check("max_iterations", params.max_iterations)?;
    if let Some(a) = params.flags.fix_aspect_ratio
        && !(a.is_finite() && a > 0.0)
    {
        return Err(KernelError::invalid(
            "aspect_ratio",
            "must be a positive number",
        ));
    }
    // Plane frames and homographies.
    let mut frames = Vec::with_capacity(views.len());
    let mut homographies = Vec::with_capacity(views.len());
    for (i, v) in views.iter().enumerate() {
        stop.check()?;
        let frame = plane_frame(&v.world, &format!("views[{i}].world"))?;
        let plane = plane_points(&v.world, &frame);
        let h = fit_homography(&plane, &v.image, true).map_err(|e| {
            KernelError::invalid(
                format!("views[{i}]"),
                format!("no homography from the target to the image: {e}"),
            )
        })?;
        frames.push(frame);
        homographies.push(h);
    }
    let size = params.image_size;
    let flags = params.flags;
    let centre = [
        (size[0].max(1) - 1) as f64 * 0.5,
        (size[1].max(1) - 1) as f64 * 0.5,
    ];
    let mut k0 = closed_form_intrinsics(&homographies, size, flags.fix_principal_point, flags.fix_aspect_ratio)
        .or_else(|| closed_form_intrinsics(&homographies, size, true, Some(flags.fix_aspect_ratio.unwrap_or(1.0))))
        .ok_or_else(|| {
            KernelError::invalid(
                "views",
                "the views do not determine the intrinsics (the target must be seen in at least 2 different orientations)",
            )
        })?;
    if flags.fix_principal_point {
        k0[(0, 2)] = centre[0];
        k0[(1, 2)] = centre[1];
    }
    if let Some(a) = flags.fix_aspect_ratio {
        let f = 0.5 * (k0[(0, 0)] + a * k0[(1, 1)]);
        k0[(0, 0)] = f;
        k0[(1, 1)] = f / a;
    }
    let k_inv = k0
        .try_inverse()
        .ok_or_else(|| KernelError::invalid("views", "degenerate intrinsics"))?;
    let mut p0 = Vec::new();
    let base = [
        k0[(0, 0)],
        k0[(1, 1)],
        k0[(0, 2)],
        k0[(1, 2)],
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
    ];
    let free = free_slots(&flags);
    p0.extend(free.iter().map(|&s| base[s]));
    // Work in plane coordinates (Z = 0): world points mapped by each view's frame.
    let plane_views: Vec<PlaneView> = views
        .iter()
        .zip(&frames)
        .map(|(v, f)| {
            let pts = plane_points(&v.world, f)
                .into_iter()
                .map(|[a, b]| [a, b, 0.0])
                .collect();
            (pts, v.image.clone())
        })
        .collect();
    for (i, h) in homographies.iter().enumerate() {
        let pose = pose_from_homography(&(k_inv * h))
            .ok_or_else(|| KernelError::invalid(format!("views[{i}]"), "no pose for this view"))?;
        let w = rotation_vector(&pose.r);
        p0.extend([w[0], w[1], w[2], pose.t[0], pose.t[1], pose.t[2]]);
    }
    let bundle = Bundle {
        views: &plane_views,
        base,
        free,
        aspect: flags.fix_aspect_ratio,
    };
    let lm = LmParams {
        max_iterations: params.max_iterations,
        gradient_tol: 1e-10,
        step_tol: 1e-12,
        cost_tol: 1e-12,
        ..LmParams::default()
    };
    let rep = levenberg_marquardt_stop(&bundle, DVector::from_vec(p0), &lm, stop)?;
    let (k, dist) = bundle.intrinsics(&rep.params);
    let plane_poses: Vec<Pose> = (0..views.len())
        .map(|v| {
            let (w, t) = bundle.pose(&rep.params, v);
            Pose {
                r: rodrigues(&w),
                t,
            }
        })
        .collect();
    finish(&plane_views, &frames, k, dist, plane_poses, rep.iterations)
}

/// Errors, rms, and the poses back in the callers' world frames (`x_c = R_v (R_p X + t_p) + t_v`).
fn finish(
    plane_views: &[PlaneView],
    frames: &[Pose],
    k: Matrix3<f64>,
    dist: Distortion,
    plane_poses: Vec<Pose>,
    iterations: usize,
) -> Result<CameraCalibration, KernelError> {
    let errs = view_errors(plane_views, &k, &dist, &plane_poses);
    let (sum, count) = errs.iter().fold((0.0, 0), |a, e| (a.0 + e.0, a.1 + e.1));
    let rms = (sum / count.max(1) as f64).sqrt();
    if !(rms.is_finite() && k.iter().all(|v| v.is_finite()) && dist.iter().all(|v| v.is_finite())) {
        return Err(KernelError::invalid(
            "views",
            "the calibration diverged (inconsistent views?)",
        ));
    }
    let poses = plane_poses
        .iter()
        .zip(frames)
        .map(|(p, f)| Pose {
            r: p.r * f.r,
            t: p.r * f.t + p.t,
        })
        .collect();
    Ok(CameraCalibration {
        k,
        dist,
        rms,
        poses,
        view_rms: errs.iter().map(|(s, n)| (s / *n as f64).sqrt()).collect(),
        iterations,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::kernels::calibrate::camera::project_point;
    use crate::kernels::geometry::rng::Rng;

    /// A 9 x 6 board (unit squares) seen from `n` poses by `(k, d)`, with Gaussian noise `sigma`.
    pub(crate) fn synthetic_views(
        k: &Matrix3<f64>,
        d: &Distortion,
        n: usize,
        sigma: f64,
        seed: u64,
    ) -> (Vec<View>, Vec<Pose>) {
        let mut rng = Rng::new(seed);
        let world: Vec<[f64; 3]> = (0..6)
            .flat_map(|r| (0..9).map(move |c| [c as f64, r as f64, 0.0]))
            .collect();
        let mut views = Vec::new();
        let mut poses = Vec::new();
        while views.len() < n {
            let w = Vector3::new(
                0.6 * (rng.uniform() - 0.5),
                0.6 * (rng.uniform() - 0.5),
                0.4 * (rng.uniform() - 0.5),
            );
            let r = rodrigues(&w);
            // Board centre (4, 2.5) in front of the camera at depth 9..14, off-centre a little.
            let depth = 9.0 + 5.0 * rng.uniform();
            let centre = Vector3::new(
                3.0 * (rng.uniform() - 0.5),
                2.0 * (rng.uniform() - 0.5),
                depth,
            );
            let t = centre - r * Vector3::new(4.0, 2.5, 0.0);
            let image: Option<Vec<[f64; 2]>> = world
                .iter()
                .map(|x| {
                    project_point(x, k, d, &r, &t)
                        .map(|p| [p[0] + sigma * rng.normal(), p[1] + sigma * rng.normal()])
                })
                .collect();
            let Some(image) = image else { continue };
            if image
                .iter()
                .any(|p| p[0] < 0.0 || p[1] < 0.0 || p[0] > 639.0 || p[1] > 479.0)
            {
                continue;
            }
            views.push(View {
                world: world.clone(),
                image,
            });
            poses.push(Pose { r, t });
        }
        (views, poses)
    }

    pub(crate) fn k_true() -> Matrix3<f64> {
        Matrix3::new(535.0, 0.0, 338.0, 0.0, 533.0, 236.0, 0.0, 0.0, 1.0)
    }
    pub(crate) const D_TRUE: Distortion = [-0.2, 0.05, 0.001, -0.0005, 0.0];

    #[test]
    fn exact_views_are_recovered_exactly() {
        let (views, poses) = synthetic_views(&k_true(), &D_TRUE, 8, 0.0, 5);
        let c = calibrate_camera(&views, &CalibrationParams::new(640, 480), Stop::never()).unwrap();
        assert!(c.rms < 1e-6, "rms {}", c.rms);
        assert!((c.k - k_true()).norm() < 1e-4, "{}", c.k);
        for (a, b) in c.dist.iter().zip(D_TRUE) {
            assert!((a - b).abs() < 1e-6);
        }
        for (p, q) in c.poses.iter().zip(&poses) {
            assert!((p.r - q.r).norm() < 1e-7 && (p.t - q.t).norm() < 1e-6);
        }
    }

    /// The synthetic acceptance: 0.1 px noise, k1 = -0.2: K within 0.5 %, k1 within 0.02.
    #[test]
    fn noisy_views_within_tolerances() {
        let (views, _) = synthetic_views(&k_true(), &D_TRUE, 13, 0.1, 11);
        let c = calibrate_camera(&views, &CalibrationParams::new(640, 480), Stop::never()).unwrap();
        let kt = k_true();
        for (i, j) in [(0, 0), (1, 1), (0, 2), (1, 2)] {
            let rel = (c.k[(i, j)] - kt[(i, j)]).abs() / kt[(i, j)];
            println!(
                "K[{i}][{j}] {:.3} true {:.3} rel {rel:.5}",
                c.k[(i, j)],
                kt[(i, j)]
            );
            assert!(rel < 0.005);
        }
        println!("k1 {:.4} rms {:.4}", c.dist[0], c.rms);
        assert!((c.dist[0] - D_TRUE[0]).abs() < 0.02);
        // 0.1 px per coordinate is 0.1 sqrt 2 per point, less the fitted degrees of freedom.
        assert!((c.rms - 0.1 * 2f64.sqrt()).abs() < 0.02, "rms {}", c.rms);
    }

    #[test]
    fn flags_hold_their_parameters() {
        let (views, _) = synthetic_views(&k_true(), &D_TRUE, 10, 0.05, 3);
        let mut p = CalibrationParams::new(640, 480);
        p.flags = CalibrationFlags {
            fix_principal_point: true,
            fix_aspect_ratio: Some(1.0),
            zero_tangent: true,
            fix_k3: true,
        };
        let c = calibrate_camera(&views, &p, Stop::never()).unwrap();
        assert_eq!(c.k[(0, 2)], 319.5);
        assert_eq!(c.k[(1, 2)], 239.5);
        assert_eq!(c.k[(0, 0)], c.k[(1, 1)]);
        assert_eq!([c.dist[2], c.dist[3], c.dist[4]], [0.0; 3]);
        assert!(c.rms < 5.0);
    }

    #[test]
    fn tilted_plane_world_frames_give_the_same_intrinsics() {
        let (views, poses) = synthetic_views(&k_true(), &D_TRUE, 6, 0.0, 9);
        // Move the board into a general plane: X' = Q X + c; the poses change, K does not.
        let q = rodrigues(&Vector3::new(0.3, 0.2, -0.1));
        let c0 = Vector3::new(1.0, -2.0, 3.0);
        let moved: Vec<View> = views
            .iter()
            .map(|v| View {
                world: v
                    .world
                    .iter()
                    .map(|x| (q * Vector3::from(*x) + c0).into())
                    .collect(),
                image: v.image.clone(),
            })
            .collect();
        let c = calibrate_camera(&moved, &CalibrationParams::new(640, 480), Stop::never()).unwrap();
        assert!((c.k - k_true()).norm() < 1e-4);
        // x_c = R X + t = R_old Q^T (X' - c0) + t_old.
        let (r, t) = (
            poses[0].r * q.transpose(),
            poses[0].t - poses[0].r * q.transpose() * c0,
        );
        assert!((c.poses[0].r - r).norm() < 1e-7 && (c.poses[0].t - t).norm() < 1e-6);
        // Off-plane points are refused.
        let mut bent = moved.clone();
        bent[1].world[3][2] += 0.5;
        match calibrate_camera(&bent, &CalibrationParams::new(640, 480), Stop::never()) {
            Err(KernelError::Invalid { field, .. }) => assert_eq!(field, "views[1].world"),
            other => panic!("{other:?}"),
        }
    }
}
