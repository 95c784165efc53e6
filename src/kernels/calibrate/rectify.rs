//! Rectification and undistortion maps.
//!
//! **Calibrated (Bouguet, OpenCV's `stereoRectify` with `CALIB_ZERO_DISPARITY`, `alpha = -1`).**
//! With the rig `x_r = R x_l + t`: `r_r = rodrigues(-w / 2)` for `w` the Rodrigues vector of `R`
//! (each camera turns half-way), `t' = r_r t`; the axis of the larger of `|t'_x|`, `|t'_y|` is the
//! baseline's (`x`: side by side); `ww = t' x u` with `u` that unit axis signed like `t'`, scaled
//! to the angle `acos(|t'_axis| / |t'|)`, `W = rodrigues(ww)` turns `t'` onto the axis. Then
//! `R_left = W r_r^T`, `R_right = W r_r`. A common focal length `f` is the smaller of the cameras'
//! `f_y` (`f_x` for vertical rigs), each shrunk by `1 + k1 (w^2 + h^2) / (4 f^2)` when `k1 < 0`;
//! the principal point of each camera centres its undistorted, rotated image corners, and both
//! take their mean (zero disparity at infinity). `P_left = K' [I | 0]`,
//! `P_right = K' [I | T']` with `T' = R_right t` (`P_right[0][3] = f T'_x`), and
//! `Q = [[1, 0, 0, -cx], [0, 1, 0, -cy], [0, 0, 0, f], [0, 0, -1 / T'_x, (cx_l - cx_r) / T'_x]]`,
//! so `[X, Y, Z, W] = Q [x, y, d, 1]` with `d = x_l - x_r` (API.md: left(x, y) matches
//! right(x - d, y)).
//!
//! **Uncalibrated (Hartley, "Theory and practice of projective rectification", IJCV 1999;
//! Hartley-Zisserman 11.12).** From `F` (`x_r^T F x_l = 0`) and matches: the right epipole `e'`
//! (`F^T e' = 0`) is sent to infinity on the x axis by `H_r = G R T` (`T` centres the image, `R`
//! rotates `e'` onto the x axis, `G = [[1, 0, 0], [0, 1, 0], [-1 / f, 0, 1]]`); the matched
//! left homography is `H_l = H_A H_r M` with `M = [e']_x F + e' [1, 1, 1]` and
//! `H_A = [[a, b, c], [0, 1, 0], [0, 0, 1]]` minimising the horizontal disparity spread
//! `sum (a x_i + b y_i + c - x'_i)^2` (least squares). Both are followed by `T^-1` so the images
//! stay near their original frame; horizontal flips are undone so `x` still runs left to right.
//!
//! **Maps.** [`rectify_map`] gives, for every pixel of the new (undistorted, rotated) image, the
//! source pixel: `ray = R^-1 K'^-1 [u, v, 1]`, then the camera's projection with distortion
//! (OpenCV's `initUndistortRectifyMap`; forward distortion only, no inversion needed).

use nalgebra::{Matrix3, Matrix3x4, Matrix4, Vector3};
use rayon::prelude::*;

use super::camera::{
    Distortion, camera_map_row, rodrigues, rotation_vector, skew, undistort_pixel,
};
use crate::kernels::cpu;
use crate::kernels::geometry::Point;
use crate::kernels::{KernelError, Stop};

/// Calibrated rectification.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rectification {
    /// Rotation from the left camera's frame to the rectified one.
    pub r_left: Matrix3<f64>,
    /// Rotation from the right camera's frame to the rectified one.
    pub r_right: Matrix3<f64>,
    /// `K' [I | 0]`.
    pub p_left: Matrix3x4<f64>,
    /// `K' [I | T']`.
    pub p_right: Matrix3x4<f64>,
    /// Disparity-to-depth matrix.
    pub q: Matrix4<f64>,
}

/// Bouguet's rectification (module docs). `size = [width, height]`. Errors: a zero baseline
/// (`t`), a camera matrix that cannot be inverted.
pub fn bouguet(
    kl: &Matrix3<f64>,
    dl: &Distortion,
    kr: &Matrix3<f64>,
    dr: &Distortion,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    size: [usize; 2],
) -> Result<Rectification, KernelError> {
    if !(t.norm() > 0.0) || !t.iter().all(|v| v.is_finite()) {
        return Err(KernelError::invalid(
            "t",
            "the baseline must be a non-zero finite vector",
        ));
    }
    let w = rotation_vector(r) * -0.5;
    let r_r = rodrigues(&w);
    let tp = r_r * t;
    let idx = if tp[0].abs() > tp[1].abs() { 0 } else { 1 };
    let c = tp[idx];
    let nt = tp.norm();
    let mut uu = Vector3::zeros();
    uu[idx] = if c > 0.0 { 1.0 } else { -1.0 };
    let mut ww = tp.cross(&uu);
    let nw = ww.norm();
    if nw > 0.0 {
        ww *= (c.abs() / nt).clamp(-1.0, 1.0).acos() / nw;
    }
    let wr = rodrigues(&ww);
    let r_left = wr * r_r.transpose();
    let r_right = wr * r_r;
    let t_new = r_right * t;
    let (nx, ny) = (size[0] as f64, size[1] as f64);
    let mut f = f64::INFINITY;
    for (k, d) in [(kl, dl), (kr, dr)] {
        let mut fc = k[(idx ^ 1, idx ^ 1)];
        if d[0] < 0.0 {
            fc *= 1.0 + d[0] * (nx * nx + ny * ny) / (4.0 * fc * fc);
        }
        f = f.min(fc);
    }
    if !(f > 0.0) {
        return Err(KernelError::invalid(
            "K_left",
            "the rectified focal length is not positive (distortion too strong for the image size?)",
        ));
    }
    let kf = Matrix3::new(f, 0.0, 0.0, 0.0, f, 0.0, 0.0, 0.0, 1.0);
    let mut cc = [[0.0; 2]; 2];
    for (s, (k, d, rr)) in [(kl, dl, &r_left), (kr, dr, &r_right)]
        .into_iter()
        .enumerate()
    {
        let mut sum = [0.0; 2];
        let mut n = 0.0;
        for (x, y) in [
            (0.0, 0.0),
            (nx - 1.0, 0.0),
            (0.0, ny - 1.0),
            (nx - 1.0, ny - 1.0),
        ] {
            if let Some(q) = undistort_pixel([x, y], k, d, rr, &kf) {
                sum[0] += q[0];
                sum[1] += q[1];
                n += 1.0;
            }
        }
        if n == 0.0 {
            return Err(KernelError::invalid(
                if s == 0 { "dist_left" } else { "dist_right" },
                "the image corners cannot be undistorted",
            ));
        }
        cc[s] = [(nx - 1.0) / 2.0 - sum[0] / n, (ny - 1.0) / 2.0 - sum[1] / n];
    }
    let c = [(cc[0][0] + cc[1][0]) * 0.5, (cc[0][1] + cc[1][1]) * 0.5];
    let k_new = Matrix3::new(f, 0.0, c[0], 0.0, f, c[1], 0.0, 0.0, 1.0);
    let mut p_left = Matrix3x4::zeros();
    p_left.fixed_view_mut::<3, 3>(0, 0).copy_from(&k_new);
    let mut p_right = p_left;
    p_right[(idx, 3)] = t_new[idx] * f;
    let tx = t_new[idx];
    let q = Matrix4::new(
        1.0,
        0.0,
        0.0,
        -c[0], //
        0.0,
        1.0,
        0.0,
        -c[1], //
        0.0,
        0.0,
        0.0,
        f, //
        0.0,
        0.0,
        -1.0 / tx,
        0.0,
    );
    Ok(Rectification {
        r_left,
        r_right,
        p_left,
        p_right,
        q,
    })
}

/// The source position of every pixel of a `width x height` output seen by a camera `(k, d)`
/// rotated by `r` (rectifying rotation, identity to only undistort) with new intrinsics `k_new`
/// (module docs); `NaN` where the ray leaves the camera's front half-space.
pub fn rectify_map(
    k: &Matrix3<f64>,
    d: &Distortion,
    r: &Matrix3<f64>,
    k_new: &Matrix3<f64>,
    width: usize,
    height: usize,
    stop: Stop<'_>,
) -> Result<Vec<[f32; 2]>, KernelError> {
    let inv = (k_new * r)
        .try_inverse()
        .ok_or_else(|| KernelError::invalid("K", "the new camera matrix must be invertible"))?;
    let mut map = vec![[0f32; 2]; width * height];
    let isa = cpu::isa();
    map.par_chunks_mut(width.max(1))
        .enumerate()
        .try_for_each(|(j, row)| {
            stop.check()?;
            camera_map_row(&inv, k, d, j, row, isa);
            Ok::<(), KernelError>(())
        })?;
    Ok(map)
}

/// Hartley's uncalibrated rectification (module docs): `(H_left, H_right)` for the fundamental
/// matrix `f` (`x_r^T F x_l = 0`) and at least 8 matches `left[i] <-> right[i]` in an image of
/// `size`. Errors: mismatched lengths (`right`), too few matches (`left`), an epipole inside
/// the image's centre (`F`: the cameras look along the baseline), a degenerate fit.
pub fn hartley_rectify(
    f: &Matrix3<f64>,
    left: &[Point],
    right: &[Point],
    size: [usize; 2],
) -> Result<(Matrix3<f64>, Matrix3<f64>), KernelError> {
    if left.len() != right.len() {
        return Err(KernelError::invalid(
            "right",
            format!(
                "must hold as many points as left ({}), got {}",
                left.len(),
                right.len()
            ),
        ));
    }
    if left.len() < 8 {
        return Err(KernelError::invalid(
            "left",
            format!("needs at least 8 matches, got {}", left.len()),
        ));
    }
    if !f.iter().all(|v| v.is_finite()) {
        return Err(KernelError::invalid("F", "entries must be finite"));
    }
    let svd = f.svd(true, true);
    let (u, _) = (svd.u.ok_or_else(|| KernelError::Failed("svd".into()))?, ());
    // Right epipole: left null vector of F (the last column of U).
    let smallest = (0..3)
        .min_by(|&a, &b| svd.singular_values[a].total_cmp(&svd.singular_values[b]))
        .unwrap_or(2);
    let e = u.column(smallest).into_owned();
    let (cx, cy) = ((size[0] as f64 - 1.0) / 2.0, (size[1] as f64 - 1.0) / 2.0);
    let t = Matrix3::new(1.0, 0.0, -cx, 0.0, 1.0, -cy, 0.0, 0.0, 1.0);
    let et = t * e;
    let bad_epipole = || {
        KernelError::invalid(
            "F",
            "the epipole lies inside the image: the rig looks along its baseline and cannot be rectified by homographies",
        )
    };
    // Rotate the epipole onto the positive x axis: (ex, ey, ew) -> (f, 0, ew).
    let (ex, ey, ew) = (et[0], et[1], et[2]);
    let nrm = ex.hypot(ey);
    if !(nrm > 0.0) {
        return Err(bad_epipole());
    }
    let (c, s) = (ex / nrm, ey / nrm);
    let rot = Matrix3::new(c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0);
    let fdist = if ew.abs() > 1e-15 * nrm {
        nrm / ew
    } else {
        f64::INFINITY
    };
    let diag = (size[0] as f64).hypot(size[1] as f64);
    if fdist.is_finite() && fdist.abs() < 0.5 * diag {
        return Err(bad_epipole());
    }
    let g = Matrix3::new(
        1.0,
        0.0,
        0.0,
        0.0,
        1.0,
        0.0,
        if fdist.is_finite() { -1.0 / fdist } else { 0.0 },
        0.0,
        1.0,
    );
    let h_r = g * rot * t;
    let e_unit = e / e.norm();
    let m = skew(&e_unit) * f + e_unit * Vector3::new(1.0, 1.0, 1.0).transpose();
    let h0 = h_r * m;
    // H_A by least squares on the matches.
    let map = |h: &Matrix3<f64>, p: &Point| -> Option<[f64; 2]> {
        let v = h * Vector3::new(p[0], p[1], 1.0);
        (v[2].abs() > 1e-300).then(|| [v[0] / v[2], v[1] / v[2]])
    };
    let mut ata = Matrix3::<f64>::zeros();
    let mut atb = Vector3::<f64>::zeros();
    for (a, b) in left.iter().zip(right) {
        let (Some(pa), Some(pb)) = (map(&h0, a), map(&h_r, b)) else {
            continue;
        };
        let row = Vector3::new(pa[0], pa[1], 1.0);
        ata += row * row.transpose();
        atb += row * pb[0];
    }
    let abc = ata.cholesky().map(|c| c.solve(&atb)).ok_or_else(|| {
        KernelError::invalid(
            "left",
            "the matches do not determine the rectification (collinear?)",
        )
    })?;
    let ha = Matrix3::new(abc[0], abc[1], abc[2], 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
    let t_inv = t.try_inverse().expect("a translation is invertible");
    let mut hl = t_inv * ha * h0;
    let mut hr = t_inv * h_r;
    // Keep x running left to right (the epipole may sit on the left: rotate by pi).
    let flip = |h: &Matrix3<f64>| {
        let a = map(h, &[cx - 10.0, cy]);
        let b = map(h, &[cx + 10.0, cy]);
        matches!((a, b), (Some(a), Some(b)) if b[0] < a[0])
    };
    if flip(&hr) {
        let pi = t_inv * Matrix3::new(-1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0) * t;
        hl = pi * hl;
        hr = pi * hr;
    }
    let hl = hl / hl[(2, 2)];
    let hr = hr / hr[(2, 2)];
    if !(hl.iter().all(|v| v.is_finite()) && hr.iter().all(|v| v.is_finite())) {
        return Err(KernelError::invalid(
            "F",
            "the rectifying homographies are not finite",
        ));
    }
    Ok((hl, hr))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::calibrate::camera::{project_camera_point, project_point};
    use crate::kernels::geometry::epipolar::fit_fundamental;
    use crate::kernels::geometry::rng::Rng;

    fn rig() -> (Matrix3<f64>, Matrix3<f64>, Matrix3<f64>, Vector3<f64>) {
        let kl = Matrix3::new(530.0, 0.0, 335.0, 0.0, 528.0, 238.0, 0.0, 0.0, 1.0);
        let kr = Matrix3::new(541.0, 0.0, 328.0, 0.0, 540.0, 243.0, 0.0, 0.0, 1.0);
        let r = rodrigues(&Vector3::new(0.01, -0.04, 0.008));
        let t = Vector3::new(-3.3, 0.05, 0.06);
        (kl, kr, r, t)
    }

    fn points(n: usize, seed: u64) -> Vec<[f64; 3]> {
        let mut rng = Rng::new(seed);
        (0..n)
            .map(|_| {
                [
                    8.0 * rng.uniform() - 4.0,
                    6.0 * rng.uniform() - 3.0,
                    10.0 + 10.0 * rng.uniform(),
                ]
            })
            .collect()
    }

    /// After Bouguet's rotations and the new projections, matches share their row, and Q
    /// recovers depth from the disparity.
    #[test]
    fn bouguet_makes_rows_equal_and_q_gives_depth() {
        let (kl, kr, r, t) = rig();
        let d: Distortion = [-0.2, 0.05, 0.0, 0.0, 0.0];
        let rec = bouguet(&kl, &d, &kr, &d, &r, &t, [640, 480]).unwrap();
        assert!((rec.r_left.determinant() - 1.0).abs() < 1e-12);
        let kn: Matrix3<f64> = rec.p_left.fixed_view::<3, 3>(0, 0).into_owned();
        for x in points(30, 2) {
            let xl = Vector3::from(x);
            let xr = r * xl + t;
            let a = project_camera_point(&xl, &kl, &d).unwrap();
            let b = project_camera_point(&xr, &kr, &d).unwrap();
            let ua = undistort_pixel(a, &kl, &d, &rec.r_left, &kn).unwrap();
            let ub = undistort_pixel(b, &kr, &d, &rec.r_right, &kn).unwrap();
            assert!((ua[1] - ub[1]).abs() < 1e-6, "{ua:?} {ub:?}");
            let disp = ua[0] - ub[0];
            assert!(disp > 0.0);
            let h = rec.q * nalgebra::Vector4::new(ua[0], ua[1], disp, 1.0);
            // Depth along the rectified left camera's axis.
            let z = (rec.r_left * xl)[2];
            assert!((h[2] / h[3] - z).abs() < 1e-6 * z, "{} {z}", h[2] / h[3]);
        }
    }

    #[test]
    fn hartley_rectification_aligns_rows() {
        let (kl, kr, r, t) = rig();
        let pts = points(40, 5);
        let nd = [0.0; 5];
        let left: Vec<Point> = pts
            .iter()
            .map(|x| project_point(x, &kl, &nd, &Matrix3::identity(), &Vector3::zeros()).unwrap())
            .collect();
        let right: Vec<Point> = pts
            .iter()
            .map(|x| project_point(x, &kr, &nd, &r, &t).unwrap())
            .collect();
        let f = fit_fundamental(&left, &right).unwrap();
        let (hl, hr) = hartley_rectify(&f, &left, &right, [640, 480]).unwrap();
        let map = |h: &Matrix3<f64>, p: &Point| {
            let v = h * Vector3::new(p[0], p[1], 1.0);
            [v[0] / v[2], v[1] / v[2]]
        };
        for (a, b) in left.iter().zip(&right) {
            let (pa, pb) = (map(&hl, a), map(&hr, b));
            assert!((pa[1] - pb[1]).abs() < 1e-5, "{pa:?} {pb:?}");
        }
        // x still runs left to right.
        assert!(map(&hr, &[400.0, 240.0])[0] > map(&hr, &[200.0, 240.0])[0]);
        assert!(map(&hl, &[400.0, 240.0])[0] > map(&hl, &[200.0, 240.0])[0]);
    }

    #[test]
    fn camera_map_rows_are_project_camera_point_on_every_tier() {
        // Strong distortion, a rotation that turns part of the image behind the camera (NaN)
        // and odd widths, against the per-pixel projection bit for bit.
        let k = Matrix3::new(536.07, 0.3, 342.37, 0.0, 536.02, 235.54, 0.0, 0.0, 1.0);
        let k_new = Matrix3::new(300.0, 0.0, 150.0, 0.0, 310.0, 120.0, 0.0, 0.0, 1.0);
        let d = [-0.265, -0.0467, 0.00183, -0.000315, 0.2523];
        for r in [
            Matrix3::identity(),
            rodrigues(&Vector3::new(0.3, 1.4, -0.2)),
        ] {
            let inv = (k_new * r).try_inverse().unwrap();
            for w in [1, 7, 33, 301] {
                for isa in cpu::available() {
                    for j in [0, 5, 240, 479] {
                        let mut row = vec![[0f32; 2]; w];
                        camera_map_row(&inv, &k, &d, j, &mut row, isa);
                        for (i, m) in row.iter().enumerate() {
                            let ray = inv * Vector3::new(i as f64, j as f64, 1.0);
                            let want = project_camera_point(&ray, &k, &d)
                                .map_or([f32::NAN; 2], |p| [p[0] as f32, p[1] as f32]);
                            assert_eq!(
                                m.map(f32::to_bits),
                                want.map(f32::to_bits),
                                "{isa:?} {w} {i} {j}"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn rectify_map_of_identity_is_the_grid() {
        let k = Matrix3::new(500.0, 0.0, 10.0, 0.0, 500.0, 8.0, 0.0, 0.0, 1.0);
        let map = rectify_map(
            &k,
            &[0.0; 5],
            &Matrix3::identity(),
            &k,
            20,
            16,
            Stop::never(),
        )
        .unwrap();
        for (i, m) in map.iter().enumerate() {
            assert!((m[0] - (i % 20) as f32).abs() < 1e-4 && (m[1] - (i / 20) as f32).abs() < 1e-4);
        }
    }
}
