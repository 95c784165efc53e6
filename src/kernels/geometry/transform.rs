//! Point-transfer models fitted by least squares: `dst ~ M src`.
//!
//! - translation: the mean of `dst - src`;
//! - euclidean and similarity: the 2-D closed form of Umeyama / Horn. With centred points
//!   `a = sum(s . d)`, `b = sum(s x d)`: `theta = atan2(b, a)`, similarity scale
//!   `sqrt(a^2 + b^2) / sum |s|^2`, translation from the centroids;
//! - affine: the 6 parameters by least squares on Hartley-normalised points;
//! - homography: the normalised DLT (smallest eigenvector of `A^T A` for the `2n x 9` system,
//!   exact on 4 points) then, on more than 4, Levenberg-Marquardt on the transfer error
//!   `sum |proj(H src) - dst|^2` with the analytic Jacobian, in normalised coordinates (the
//!   pixel residuals are the normalised ones over the `dst` scale: the same minimiser).
//!
//! Every fit is exact on noise-free input and fails with [`FitError::Degenerate`] on point sets
//! that do not determine it (coincident points, collinear points for affine and homography).

use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, SMatrix, SymmetricEigen};

use super::lm::{FnProblemJ, LmParams, levenberg_marquardt};
use super::normalize::{apply_affine, apply_homography, hartley, transform_all};
use super::{FitError, Point};

/// Collinearity tolerance: smallest over largest eigenvalue of the normalised points' scatter.
const COLLINEAR: f64 = 1e-10;
/// Rank tolerance of `A^T A` (second smallest over largest eigenvalue).
const RANK: f64 = 1e-13;

/// A matrix fitted in normalised coordinates and the `src` and `dst` normalisations.
type Normalized = (Matrix3<f64>, Matrix3<f64>, Matrix3<f64>);

fn centroid(pts: &[Point]) -> Point {
    let n = pts.len() as f64;
    let (x, y) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + p[0], a.1 + p[1]));
    [x / n, y / n]
}

/// Fails when the points (after Hartley normalisation) lie on one line or one point.
pub fn check_not_collinear(pts: &[Point], field: &'static str) -> Result<(), FitError> {
    let t = hartley(pts, field)?;
    let q = transform_all(&t, pts);
    let mut s = Matrix2::<f64>::zeros();
    for p in &q {
        s[(0, 0)] += p[0] * p[0];
        s[(0, 1)] += p[0] * p[1];
        s[(1, 1)] += p[1] * p[1];
    }
    s[(1, 0)] = s[(0, 1)];
    let e = s.symmetric_eigenvalues();
    let (lo, hi) = (e[0].min(e[1]), e[0].max(e[1]));
    if !(lo > COLLINEAR * hi) {
        return Err(FitError::Degenerate {
            field,
            reason: "the points are collinear".into(),
        });
    }
    Ok(())
}

/// `dst = src + t`: `t` the mean difference.
pub fn fit_translation(src: &[Point], dst: &[Point]) -> Result<Matrix3<f64>, FitError> {
    let (cs, cd) = (centroid(src), centroid(dst));
    Ok(Matrix3::new(
        1.0,
        0.0,
        cd[0] - cs[0],
        0.0,
        1.0,
        cd[1] - cs[1],
        0.0,
        0.0,
        1.0,
    ))
}

/// Rotation (and with `scale`, uniform scale) plus translation by least squares.
pub fn fit_rigid(src: &[Point], dst: &[Point], scale: bool) -> Result<Matrix3<f64>, FitError> {
    let (cs, cd) = (centroid(src), centroid(dst));
    let (mut a, mut b, mut ss, mut dd) = (0.0, 0.0, 0.0, 0.0);
    for (s, d) in src.iter().zip(dst) {
        let (sx, sy) = (s[0] - cs[0], s[1] - cs[1]);
        let (dx, dy) = (d[0] - cd[0], d[1] - cd[1]);
        a += sx * dx + sy * dy;
        b += sx * dy - sy * dx;
        ss += sx * sx + sy * sy;
        dd += dx * dx + dy * dy;
    }
    let ref_s = cs[0].abs().max(cs[1].abs()).max(1.0);
    let ref_d = cd[0].abs().max(cd[1].abs()).max(1.0);
    if !(ss > 1e-20 * ref_s * ref_s * src.len() as f64) {
        return Err(FitError::Degenerate {
            field: "src",
            reason: "all points coincide, the rotation is undetermined".into(),
        });
    }
    if !(dd > 1e-20 * ref_d * ref_d * dst.len() as f64) || a.hypot(b) <= 1e-12 * (ss * dd).sqrt() {
        return Err(FitError::Degenerate {
            field: "dst",
            reason: "all points coincide, the rotation is undetermined".into(),
        });
    }
    let theta = b.atan2(a);
    let k = if scale { a.hypot(b) / ss } else { 1.0 };
    let (c, s) = (k * theta.cos(), k * theta.sin());
    let tx = cd[0] - (c * cs[0] - s * cs[1]);
    let ty = cd[1] - (s * cs[0] + c * cs[1]);
    Ok(Matrix3::new(c, -s, tx, s, c, ty, 0.0, 0.0, 1.0))
}

/// Affine map by least squares on normalised points.
pub fn fit_affine(src: &[Point], dst: &[Point]) -> Result<Matrix3<f64>, FitError> {
    check_not_collinear(src, "src")?;
    check_not_collinear(dst, "dst")?;
    let ts = hartley(src, "src")?;
    let td = hartley(dst, "dst")?;
    let mut m = Matrix3::zeros();
    let mut bx = nalgebra::Vector3::zeros();
    let mut by = nalgebra::Vector3::zeros();
    for (s, d) in src.iter().zip(dst) {
        let s = apply_affine(&ts, *s);
        let d = apply_affine(&td, *d);
        let v = nalgebra::Vector3::new(s[0], s[1], 1.0);
        m += v * v.transpose();
        bx += v * d[0];
        by += v * d[1];
    }
    let chol = m.cholesky().ok_or_else(|| FitError::Degenerate {
        field: "src",
        reason: "the points are collinear".into(),
    })?;
    let (ax, ay) = (chol.solve(&bx), chol.solve(&by));
    let an = Matrix3::new(ax[0], ax[1], ax[2], ay[0], ay[1], ay[2], 0.0, 0.0, 1.0);
    let td_inv = td.try_inverse().expect("a similarity is invertible");
    Ok(td_inv * an * ts)
}

/// The normal equations `AᵀA` of a homogeneous linear system `A x = 0` with `N` unknowns,
/// accumulated one row of `A` at a time (the DLT systems of homographies, fundamental matrices
/// and camera matrices), and solved for the unit `x` minimising `|A x|`.
pub(crate) struct NormalEquations<const N: usize> {
    ata: SMatrix<f64, N, N>,
}

impl<const N: usize> NormalEquations<N> {
    pub(crate) fn new() -> Self {
        Self {
            ata: SMatrix::zeros(),
        }
    }

    /// Adds the row `r` of `A` (the upper triangle only; `null_vector` mirrors it).
    pub(crate) fn add_row(&mut self, r: &[f64; N]) {
        for i in 0..N {
            for j in i..N {
                self.ata[(i, j)] += r[i] * r[j];
            }
        }
    }

    /// The smallest eigenvector of `AᵀA` if the null space is one-dimensional (second smallest
    /// eigenvalue above `RANK` times the largest), else `None`.
    pub(crate) fn null_vector(mut self) -> Option<nalgebra::SVector<f64, N>> {
        for i in 0..N {
            for j in 0..i {
                self.ata[(i, j)] = self.ata[(j, i)];
            }
        }
        // Dynamic storage: nalgebra's static eigen solver wants dimension bounds a const
        // generic cannot state; N is 9 or 12, so the copy is nothing.
        let eig = SymmetricEigen::new(DMatrix::from_fn(N, N, |i, j| self.ata[(i, j)]));
        let mut order: Vec<usize> = (0..N).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let hi = eig.eigenvalues[order[N - 1]];
        let second = eig.eigenvalues[order[1]];
        if !(hi > 0.0) || !(second > RANK * hi) {
            return None;
        }
        Some(nalgebra::SVector::from_iterator(
            eig.eigenvectors.column(order[0]).iter().copied(),
        ))
    }
}

/// Scales a homography to `h22 = 1` when that entry is not tiny, else to unit norm with
/// `h22 >= 0`.
pub fn normalize_homography(h: Matrix3<f64>) -> Matrix3<f64> {
    let n = h.norm();
    if h[(2, 2)].abs() > 1e-10 * n {
        h / h[(2, 2)]
    } else if h[(2, 2)] < 0.0 {
        -h / n
    } else {
        h / n
    }
}

/// Normalised DLT in normalised coordinates: `(H_n, T_src, T_dst)` with
/// `H = T_dst^-1 H_n T_src`.
fn dlt_normalized(src: &[Point], dst: &[Point]) -> Result<Normalized, FitError> {
    check_not_collinear(src, "src")?;
    check_not_collinear(dst, "dst")?;
    let ts = hartley(src, "src")?;
    let td = hartley(dst, "dst")?;
    let mut eq = NormalEquations::<9>::new();
    for (s, d) in src.iter().zip(dst) {
        let [x, y] = apply_affine(&ts, *s);
        let [u, v] = apply_affine(&td, *d);
        eq.add_row(&[0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]);
        eq.add_row(&[x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y, -u]);
    }
    let h = eq.null_vector().ok_or_else(|| FitError::Degenerate {
        field: "src",
        reason: "the points do not determine a homography (three or more collinear)".into(),
    })?;
    let hn = Matrix3::from_row_slice(h.as_slice());
    let det = hn.determinant();
    if !(det.abs() > 1e-10 * hn.norm().powi(3)) {
        return Err(FitError::Degenerate {
            field: "dst",
            reason: "the fitted homography is singular".into(),
        });
    }
    Ok((hn, ts, td))
}

/// Homography by the normalised DLT alone (exact on 4 points in general position).
pub fn fit_homography_dlt(src: &[Point], dst: &[Point]) -> Result<Matrix3<f64>, FitError> {
    let (hn, ts, td) = dlt_normalized(src, dst)?;
    let td_inv = td.try_inverse().expect("a similarity is invertible");
    Ok(normalize_homography(td_inv * hn * ts))
}

/// Homography by the normalised DLT, then (with more than 4 points and `refine`)
/// Levenberg-Marquardt on the transfer error.
pub fn fit_homography(
    src: &[Point],
    dst: &[Point],
    refine: bool,
) -> Result<Matrix3<f64>, FitError> {
    let (hn, ts, td) = dlt_normalized(src, dst)?;
    let td_inv = td.try_inverse().expect("a similarity is invertible");
    if !refine || src.len() <= 4 {
        return Ok(normalize_homography(td_inv * hn * ts));
    }
    let s: Vec<Point> = transform_all(&ts, src);
    let d: Vec<Point> = transform_all(&td, dst);
    let hn = refine_homography_normalized(hn / hn.norm(), &s, &d);
    let h = normalize_homography(td_inv * hn * ts);
    if h.iter().all(|v| v.is_finite()) {
        Ok(h)
    } else {
        Err(FitError::Degenerate {
            field: "src",
            reason: "the homography refinement diverged".into(),
        })
    }
}

/// Levenberg-Marquardt on `sum |proj(H s_i) - d_i|^2` over the 9 entries of `H` (the scale
/// gauge is left to the damping), analytic Jacobian.
pub fn refine_homography_normalized(h0: Matrix3<f64>, s: &[Point], d: &[Point]) -> Matrix3<f64> {
    refine_homography_weighted(h0, s, d, &vec![1.0; s.len()])
}

/// [`refine_homography_normalized`] minimising `sum w_i |proj(H s_i) - d_i|^2`.
pub fn refine_homography_weighted(
    h0: Matrix3<f64>,
    s: &[Point],
    d: &[Point],
    weights: &[f64],
) -> Matrix3<f64> {
    let n = s.len();
    let sw: Vec<f64> = weights.iter().map(|w| w.max(0.0).sqrt()).collect();
    let residuals = |p: &DVector<f64>, r: &mut DVector<f64>| {
        for i in 0..n {
            let [x, y] = s[i];
            let w = p[6] * x + p[7] * y + p[8];
            r[2 * i] = sw[i] * ((p[0] * x + p[1] * y + p[2]) / w - d[i][0]);
            r[2 * i + 1] = sw[i] * ((p[3] * x + p[4] * y + p[5]) / w - d[i][1]);
        }
    };
    let jacobian = |p: &DVector<f64>, j: &mut DMatrix<f64>| {
        for i in 0..n {
            let [x, y] = s[i];
            let w = p[6] * x + p[7] * y + p[8];
            let iw = 1.0 / w;
            let u = (p[0] * x + p[1] * y + p[2]) * iw;
            let v = (p[3] * x + p[4] * y + p[5]) * iw;
            // Rows scaled by the square root of the weight.
            let (u, v, iw) = (u, v, iw * sw[i]);
            let (a, b) = (2 * i, 2 * i + 1);
            j[(a, 0)] = x * iw;
            j[(a, 1)] = y * iw;
            j[(a, 2)] = iw;
            j[(a, 3)] = 0.0;
            j[(a, 4)] = 0.0;
            j[(a, 5)] = 0.0;
            j[(a, 6)] = -u * x * iw;
            j[(a, 7)] = -u * y * iw;
            j[(a, 8)] = -u * iw;
            j[(b, 0)] = 0.0;
            j[(b, 1)] = 0.0;
            j[(b, 2)] = 0.0;
            j[(b, 3)] = x * iw;
            j[(b, 4)] = y * iw;
            j[(b, 5)] = iw;
            j[(b, 6)] = -v * x * iw;
            j[(b, 7)] = -v * y * iw;
            j[(b, 8)] = -v * iw;
        }
    };
    let prob = FnProblemJ {
        m: 2 * n,
        f: residuals,
        g: jacobian,
    };
    let p0 = DVector::from_row_slice(h0.transpose().as_slice());
    let params = LmParams {
        max_iterations: 30,
        step_tol: 1e-10,
        cost_tol: 1e-12,
        ..LmParams::default()
    };
    let rep = levenberg_marquardt(&prob, p0, &params);
    Matrix3::from_row_slice(rep.params.as_slice())
}

/// Iteratively reweighted refinement of a homography on every match: `rounds` times, weights
/// `w_i = 1 / (1 + (e_i / c)^2)` (Cauchy) from the current transfer errors `e_i`, 0 beyond
/// `cutoff`, then the weighted Levenberg-Marquardt step. Matches near the inlier threshold
/// neither enter nor leave the fit all at once, so the answer does not hinge on where it falls.
pub fn refine_homography_irls(
    h: Matrix3<f64>,
    src: &[Point],
    dst: &[Point],
    c: f64,
    cutoff: f64,
    rounds: usize,
) -> Result<Matrix3<f64>, FitError> {
    let ts = hartley(src, "src")?;
    let td = hartley(dst, "dst")?;
    let td_inv = td.try_inverse().expect("a similarity is invertible");
    let s = transform_all(&ts, src);
    let d = transform_all(&td, dst);
    let mut h = h;
    for _ in 0..rounds {
        let w: Vec<f64> = src
            .iter()
            .zip(dst)
            .map(|(a, b)| {
                let e = transfer_error(&h, *a, *b);
                if e < cutoff {
                    1.0 / (1.0 + (e / c).powi(2))
                } else {
                    0.0
                }
            })
            .collect();
        if w.iter().filter(|&&v| v > 0.0).count() < 4 {
            break;
        }
        let hn = td * h * ts_inv(&ts);
        let hn = refine_homography_weighted(hn / hn.norm(), &s, &d, &w);
        let next = normalize_homography(td_inv * hn * ts);
        if !next.iter().all(|v| v.is_finite()) {
            break;
        }
        h = next;
    }
    Ok(h)
}

fn ts_inv(t: &Matrix3<f64>) -> Matrix3<f64> {
    t.try_inverse().expect("a similarity is invertible")
}

/// Transfer error `|M src - dst|` (px) of one match; infinite where `M src` is at infinity.
#[inline]
pub fn transfer_error(m: &Matrix3<f64>, s: Point, d: Point) -> f64 {
    match apply_homography(m, s) {
        Some(p) => (p[0] - d[0]).hypot(p[1] - d[1]),
        None => f64::INFINITY,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize) -> Vec<Point> {
        let mut r = super::super::rng::Rng::new(n as u64);
        (0..n)
            .map(|_| [37.0 + 500.0 * r.uniform(), 12.0 + 400.0 * r.uniform()])
            .collect()
    }

    fn close(a: &Matrix3<f64>, b: &Matrix3<f64>, tol: f64) -> bool {
        (a - b).norm() <= tol * b.norm()
    }

    fn map(m: &Matrix3<f64>, p: &[Point]) -> Vec<Point> {
        p.iter().map(|&q| apply_homography(m, q).unwrap()).collect()
    }

    #[test]
    fn exact_recovery_of_every_transfer_model() {
        let (c, s) = (0.3f64.cos(), 0.3f64.sin());
        let cases: Vec<(Matrix3<f64>, usize)> = vec![
            (Matrix3::new(1., 0., 12.5, 0., 1., -7.25, 0., 0., 1.), 1),
            (Matrix3::new(c, -s, 40., s, c, -3., 0., 0., 1.), 2),
            (
                Matrix3::new(1.7 * c, -1.7 * s, 40., 1.7 * s, 1.7 * c, -3., 0., 0., 1.),
                2,
            ),
            (Matrix3::new(1.1, 0.2, 5., -0.3, 0.9, 17., 0., 0., 1.), 3),
            (
                Matrix3::new(0.9, 0.05, 20., -0.1, 1.1, 7., 2e-4, -1e-4, 1.),
                4,
            ),
        ];
        for (k, (m, need)) in cases.iter().enumerate() {
            for n in [*need, 4.max(*need), 50] {
                let src = grid(n);
                let dst = map(m, &src);
                let got = match k {
                    0 => fit_translation(&src, &dst),
                    1 => fit_rigid(&src, &dst, false),
                    2 => fit_rigid(&src, &dst, true),
                    3 => fit_affine(&src, &dst),
                    _ => fit_homography(&src, &dst, true),
                }
                .unwrap();
                assert!(close(&got, m, 1e-9), "model {k} n {n}: {got} vs {m}");
            }
        }
    }

    #[test]
    fn homography_lm_lowers_the_transfer_error() {
        let h = Matrix3::new(0.9, 0.05, 20., -0.1, 1.1, 7., 2e-4, -1e-4, 1.);
        let src = grid(100);
        let mut r = super::super::rng::Rng::new(4);
        let dst: Vec<Point> = map(&h, &src)
            .into_iter()
            .map(|p| [p[0] + r.normal(), p[1] + r.normal()])
            .collect();
        let err = |m: &Matrix3<f64>| {
            src.iter()
                .zip(&dst)
                .map(|(s, d)| transfer_error(m, *s, *d).powi(2))
                .sum::<f64>()
        };
        let dlt = fit_homography_dlt(&src, &dst).unwrap();
        let lm = fit_homography(&src, &dst, true).unwrap();
        assert!(err(&lm) <= err(&dlt), "{} > {}", err(&lm), err(&dlt));
        // The optimum's gradient vanishes: no small perturbation lowers the error.
        for k in 0..8 {
            let mut p = lm;
            p[(k / 3, k % 3)] *= 1.0 + 1e-7;
            assert!(err(&p) >= err(&lm) - 1e-9);
        }
    }

    #[test]
    fn degenerate_sets_are_refused() {
        let line: Vec<Point> = (0..6).map(|i| [i as f64, 2.0 * i as f64 + 1.0]).collect();
        let other = grid(6);
        assert!(matches!(
            fit_affine(&line, &other),
            Err(FitError::Degenerate { field: "src", .. })
        ));
        assert!(matches!(
            fit_homography(&other, &line, true),
            Err(FitError::Degenerate { field: "dst", .. })
        ));
        let same = vec![[5.0, 5.0]; 3];
        assert!(fit_rigid(&same, &other[..3], true).is_err());
        // Three of four collinear: no unique homography.
        let src = vec![[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [0.0, 5.0]];
        let dst = vec![[0.0, 0.0], [1.0, 1.2], [2.0, 2.0], [0.3, 5.0]];
        assert!(fit_homography_dlt(&src, &dst).is_err());
    }
}
