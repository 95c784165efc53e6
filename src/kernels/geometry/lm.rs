//! Levenberg-Marquardt: minimises `0.5 |r(p)|^2` over parameters `p` for a residual vector
//! `r: R^n -> R^m` (`m >= 1`).
//!
//! Each iteration solves the damped normal equations
//! `(J^T J + lambda diag(J^T J)) dp = -J^T r` (Marquardt's scaling, so parameters of very
//! different magnitudes are damped alike), accepts `p + dp` when the cost falls (then
//! `lambda /= 10`), else rejects it and raises `lambda *= 10`. It stops when the gradient
//! `|J^T r|_inf`, the relative step `|dp| / (|p| + eps)` or the relative cost decrease fall under
//! their tolerances, or after `max_iterations`. The Jacobian is the problem's own
//! ([`Problem::jacobian`]) or central differences.
//!
//! General on purpose: homography refinement here, camera calibration (bundle of intrinsics,
//! distortion and poses) elsewhere.

use nalgebra::{DMatrix, DVector};

use crate::kernels::{KernelError, Stop};

/// A least-squares problem: the residuals, and optionally their Jacobian.
pub trait Problem {
    /// Number of residuals `m`.
    fn residual_count(&self) -> usize;
    /// `r(p)` into `r` (length `m`).
    fn residuals(&self, p: &DVector<f64>, r: &mut DVector<f64>);
    /// `J(p)` into `j` (`m x n`, row `i` the gradient of `r_i`). The default is central
    /// differences with step `step * max(|p_k|, 1)`.
    fn jacobian(&self, p: &DVector<f64>, j: &mut DMatrix<f64>, step: f64) {
        numeric_jacobian(self, p, j, step);
    }
    /// The Gauss-Newton normal equations at `p`: `jtj = J^T J` (`n x n`) and `g = J^T r` for the
    /// residuals `r = r(p)` already computed. The default forms the dense Jacobian
    /// ([`Problem::jacobian`]); a problem with a sparse Jacobian (bundle adjustment, camera
    /// calibration: each residual depends on a few parameters) accumulates both directly.
    fn normal_equations(
        &self,
        p: &DVector<f64>,
        r: &DVector<f64>,
        jtj: &mut DMatrix<f64>,
        g: &mut DVector<f64>,
        step: f64,
    ) {
        let mut j = DMatrix::zeros(r.len(), p.len());
        self.jacobian(p, &mut j, step);
        *jtj = j.tr_mul(&j);
        *g = j.tr_mul(r);
    }
}

/// Central-difference Jacobian of `problem` at `p`, step `step * max(|p_k|, 1)` per parameter.
pub fn numeric_jacobian<P: Problem + ?Sized>(
    problem: &P,
    p: &DVector<f64>,
    j: &mut DMatrix<f64>,
    step: f64,
) {
    let m = problem.residual_count();
    let mut q = p.clone();
    let mut rp = DVector::zeros(m);
    let mut rm = DVector::zeros(m);
    for k in 0..p.len() {
        let h = step * p[k].abs().max(1.0);
        q[k] = p[k] + h;
        problem.residuals(&q, &mut rp);
        q[k] = p[k] - h;
        problem.residuals(&q, &mut rm);
        q[k] = p[k];
        for i in 0..m {
            j[(i, k)] = (rp[i] - rm[i]) / (2.0 * h);
        }
    }
}

/// A [`Problem`] from a residual closure `f(p, r)` (numeric Jacobian).
pub struct FnProblem<F> {
    /// Number of residuals.
    pub m: usize,
    /// The residual function.
    pub f: F,
}

impl<F: Fn(&DVector<f64>, &mut DVector<f64>)> Problem for FnProblem<F> {
    fn residual_count(&self) -> usize {
        self.m
    }
    fn residuals(&self, p: &DVector<f64>, r: &mut DVector<f64>) {
        (self.f)(p, r)
    }
}

/// A [`Problem`] from a residual closure `f(p, r)` and an analytic Jacobian closure `g(p, j)`.
pub struct FnProblemJ<F, G> {
    /// Number of residuals.
    pub m: usize,
    /// The residual function.
    pub f: F,
    /// The Jacobian (`m x n`).
    pub g: G,
}

impl<F, G> Problem for FnProblemJ<F, G>
where
    F: Fn(&DVector<f64>, &mut DVector<f64>),
    G: Fn(&DVector<f64>, &mut DMatrix<f64>),
{
    fn residual_count(&self) -> usize {
        self.m
    }
    fn residuals(&self, p: &DVector<f64>, r: &mut DVector<f64>) {
        (self.f)(p, r)
    }
    fn jacobian(&self, p: &DVector<f64>, j: &mut DMatrix<f64>, _: f64) {
        (self.g)(p, j)
    }
}

/// Settings of [`levenberg_marquardt`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LmParams {
    /// Most iterations (accepted or rejected steps).
    pub max_iterations: usize,
    /// Stop when `|J^T r|_inf` falls below this.
    pub gradient_tol: f64,
    /// Stop when `|dp| <= step_tol (|p| + step_tol)`.
    pub step_tol: f64,
    /// Stop when an accepted step lowers the cost by less than this fraction.
    pub cost_tol: f64,
    /// Initial damping `lambda`.
    pub initial_lambda: f64,
    /// Relative step of the numeric Jacobian.
    pub jacobian_step: f64,
}

impl Default for LmParams {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            gradient_tol: 1e-12,
            step_tol: 1e-12,
            cost_tol: 1e-14,
            initial_lambda: 1e-3,
            jacobian_step: 1e-6,
        }
    }
}

/// What [`levenberg_marquardt`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct LmReport {
    /// The parameters at the end (never worse than the start).
    pub params: DVector<f64>,
    /// `0.5 |r|^2` at the start.
    pub initial_cost: f64,
    /// `0.5 |r|^2` at the end.
    pub cost: f64,
    /// Iterations run.
    pub iterations: usize,
    /// Whether a tolerance (not the iteration cap) ended the run.
    pub converged: bool,
}

fn half_norm2(r: &DVector<f64>) -> f64 {
    0.5 * r.norm_squared()
}

/// Minimises `0.5 |r(p)|^2` from `p0` (see the module docs). Non-finite residuals count as an
/// infinite cost, so a step into them is rejected; the answer is never worse than `p0`.
pub fn levenberg_marquardt<P: Problem + ?Sized>(
    problem: &P,
    p0: DVector<f64>,
    params: &LmParams,
) -> LmReport {
    levenberg_marquardt_stop(problem, p0, params, Stop::never())
        .expect("a stop that is never raised")
}

/// [`levenberg_marquardt`] polling `stop` before every iteration ([`KernelError::Cancelled`]
/// once it is raised).
pub fn levenberg_marquardt_stop<P: Problem + ?Sized>(
    problem: &P,
    p0: DVector<f64>,
    params: &LmParams,
    stop: Stop<'_>,
) -> Result<LmReport, KernelError> {
    let m = problem.residual_count();
    let n = p0.len();
    let mut p = p0;
    let mut r = DVector::zeros(m);
    problem.residuals(&p, &mut r);
    let finite = |r: &DVector<f64>| r.iter().all(|v| v.is_finite());
    let mut cost = if finite(&r) {
        half_norm2(&r)
    } else {
        f64::INFINITY
    };
    let initial_cost = cost;
    let report = |p: DVector<f64>, cost: f64, iterations: usize, converged: bool| LmReport {
        params: p,
        initial_cost,
        cost,
        iterations,
        converged,
    };
    if !cost.is_finite() || n == 0 {
        return Ok(report(p, cost, 0, false));
    }
    let mut lambda = params.initial_lambda;
    let mut trial = DVector::zeros(m);
    let mut fresh = true;
    let mut jtj = DMatrix::zeros(n, n);
    let mut g = DVector::zeros(n);
    for it in 0..params.max_iterations {
        stop.check()?;
        if fresh {
            problem.normal_equations(&p, &r, &mut jtj, &mut g, params.jacobian_step);
            if g.amax() <= params.gradient_tol {
                return Ok(report(p, cost, it, true));
            }
        }
        let mut a = jtj.clone();
        for k in 0..n {
            let d = jtj[(k, k)].max(1e-12 * (1.0 + jtj.diagonal().amax()));
            a[(k, k)] += lambda * d;
        }
        let Some(chol) = a.cholesky() else {
            lambda *= 10.0;
            fresh = false;
            if lambda > 1e16 {
                return Ok(report(p, cost, it, false));
            }
            continue;
        };
        let dp = -chol.solve(&g);
        if dp.norm() <= params.step_tol * (p.norm() + params.step_tol) {
            return Ok(report(p, cost, it, true));
        }
        let q = &p + &dp;
        problem.residuals(&q, &mut trial);
        let c = if finite(&trial) {
            half_norm2(&trial)
        } else {
            f64::INFINITY
        };
        if c < cost {
            let drop = (cost - c) / cost.max(f64::MIN_POSITIVE);
            p = q;
            std::mem::swap(&mut r, &mut trial);
            cost = c;
            lambda = (lambda / 10.0).max(1e-12);
            fresh = true;
            if drop < params.cost_tol || cost == 0.0 {
                return Ok(report(p, cost, it + 1, true));
            }
        } else {
            lambda *= 10.0;
            fresh = false;
            if lambda > 1e16 {
                return Ok(report(p, cost, it + 1, true));
            }
        }
    }
    let iterations = params.max_iterations;
    Ok(report(p, cost, iterations, false))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rosenbrock as least squares: r = (10 (y - x^2), 1 - x); minimum at (1, 1).
    #[test]
    fn rosenbrock_numeric_and_analytic() {
        let f = |p: &DVector<f64>, r: &mut DVector<f64>| {
            r[0] = 10.0 * (p[1] - p[0] * p[0]);
            r[1] = 1.0 - p[0];
        };
        let numeric = FnProblem { m: 2, f };
        let rep = levenberg_marquardt(
            &numeric,
            DVector::from_vec(vec![-1.2, 1.0]),
            &LmParams::default(),
        );
        assert!((rep.params[0] - 1.0).abs() < 1e-8 && (rep.params[1] - 1.0).abs() < 1e-8);
        assert!(rep.cost < 1e-16 && rep.converged, "{rep:?}");
        let analytic = FnProblemJ {
            m: 2,
            f,
            g: |p: &DVector<f64>, j: &mut DMatrix<f64>| {
                j[(0, 0)] = -20.0 * p[0];
                j[(0, 1)] = 10.0;
                j[(1, 0)] = -1.0;
                j[(1, 1)] = 0.0;
            },
        };
        let rep2 = levenberg_marquardt(
            &analytic,
            DVector::from_vec(vec![-1.2, 1.0]),
            &LmParams::default(),
        );
        assert!((rep2.params - DVector::from_vec(vec![1.0, 1.0])).norm() < 1e-8);
    }

    /// Exponential fit y = a exp(b t) to exact samples recovers (a, b).
    #[test]
    fn curve_fit_recovers_parameters() {
        let ts: Vec<f64> = (0..20).map(|i| i as f64 * 0.1).collect();
        let ys: Vec<f64> = ts.iter().map(|t| 2.5 * (-1.3 * t).exp()).collect();
        let prob = FnProblem {
            m: ts.len(),
            f: |p: &DVector<f64>, r: &mut DVector<f64>| {
                for (i, (t, y)) in ts.iter().zip(&ys).enumerate() {
                    r[i] = p[0] * (p[1] * t).exp() - y;
                }
            },
        };
        let rep = levenberg_marquardt(
            &prob,
            DVector::from_vec(vec![1.0, 0.0]),
            &LmParams::default(),
        );
        assert!((rep.params[0] - 2.5).abs() < 1e-7 && (rep.params[1] + 1.3).abs() < 1e-7);
        assert!(rep.cost <= rep.initial_cost);
    }

    #[test]
    fn non_finite_start_is_returned_unchanged() {
        let prob = FnProblem {
            m: 1,
            f: |p: &DVector<f64>, r: &mut DVector<f64>| r[0] = p[0].ln(),
        };
        let rep = levenberg_marquardt(&prob, DVector::from_vec(vec![-1.0]), &LmParams::default());
        assert_eq!(rep.params[0], -1.0);
        assert!(!rep.converged);
    }
}
