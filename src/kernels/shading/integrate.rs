//! Integration of a normal map into depth.
//!
//! # Gradients
//! [`gradients_from_normals`] turns unit normals (frame of [`super`]: x right, y up, z towards
//! the camera) into the depth gradients in image coordinates (columns `x` right, rows `r` down):
//! `g_x = dZ/dx = -n_x / n_z`, `g_r = dZ/dr = +n_y / n_z` (the sign flips because `y` is up
//! while rows go down). A pixel is valid when its normal is finite, `n_z > 0` and it lies in
//! the mask; the denominator is floored at [`NZ_FLOOR`] so that grazing normals give bounded
//! slopes (at most about 20 px of depth per pixel). The weight of a pixel is `w = n_z^2`.
//!
//! # Frankot-Chellappa
//! [`frankot_chellappa`] projects the gradient field onto the integrable ones in the Fourier
//! domain: `Z^(u, v) = -j (w_x G_x + w_y G_y) / (w_x^2 + w_y^2)` with `w_x = 2 pi u / N_x`
//! (frequencies wrapped to `[-N/2, N/2)`). The field is first extended to `2W x 2H` by mirror
//! symmetry (`g_x` odd across vertical mirrors and even across horizontal ones, `g_r` the
//! reverse), which makes it periodic without jumps at the image border: the solution has the
//! Neumann boundary of a cosine transform. Gradients of invalid pixels are 0. The zero
//! frequency is left free (set to 0), then the depth is shifted to mean 0 over valid pixels.
//!
//! # Least squares by conjugate gradients
//! [`integrate_cg`] minimises, over the valid pixels,
//!
//! `E(Z) = sum_pairs w (Z_q - Z_p - g)^2 + lambda sum_p (Delta Z)_p^2`
//!
//! where the pairs are horizontally (`q = p + e_x`, gradient `g_x`) and vertically (`q = p +
//! e_r`, gradient `g_r`) adjacent valid pixels, `Z_q - Z_p` the forward difference `f * Z`
//! (the derivative between the two centres), `g` and `w` the means of the two pixels'
//! gradients and weights `n_z^2`, and `Delta` the 5-point Laplacian on pixels whose four
//! neighbours are valid (the regulariser `f_r`; `lambda = 0` by default). The normal equations
//! `(D^T W D + lambda L^T L) Z = D^T W g` are solved matrix-free by Jacobi-preconditioned
//! conjugate gradients in `f64`, started from the Frankot-Chellappa solution, until the
//! relative residual `||b - A Z|| / ||b||` falls below `tolerance` or after `max_iterations`.
//! Each connected component of valid pixels is determined up to its own constant; the result is
//! shifted to mean 0 over valid pixels. Invalid pixels are NaN in both methods.

use rayon::prelude::*;

use crate::kernels::fft::{self, Complex32, Direction};
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};

/// Smallest `n_z` used as the denominator of the gradients (slopes at most about 20).
pub const NZ_FLOOR: f32 = 0.05;
/// Accepted regularisation weight `lambda`.
pub const LAMBDA: Range = Range::closed(0.0, 1e6);
/// Accepted CG iteration cap `max_iterations`.
pub const MAX_ITERATIONS: Range = Range::int(1, 100_000);
/// Accepted relative residual `tolerance` at which CG stops: `(0, 1)`.
pub const TOLERANCE: Range = Range {
    min: 0.0,
    max: 1.0,
    min_open: true,
    max_open: true,
    integer: false,
};

/// Depth gradients in image coordinates with their weights.
#[derive(Clone, Debug, PartialEq)]
pub struct Gradients {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `dZ/dx` per pixel (0 where invalid).
    pub gx: Vec<f32>,
    /// `dZ/dr` (rows down) per pixel (0 where invalid).
    pub gy: Vec<f32>,
    /// `n_z^2` per pixel (0 where invalid).
    pub weight: Vec<f32>,
    /// Whether the pixel's normal is usable.
    pub valid: Vec<bool>,
}

/// Gradients of a 3-channel normal map (see the module documentation); `mask` (row-major,
/// `true` = keep) limits the valid pixels.
pub fn gradients_from_normals(
    normals: &Image,
    mask: Option<&[bool]>,
) -> Result<Gradients, KernelError> {
    let (w, h) = normals.dims();
    if normals.channels() != 3 {
        return Err(KernelError::invalid(
            "normals",
            format!("must have 3 channels, got {}", normals.channels()),
        ));
    }
    if let Some(m) = mask
        && m.len() != w * h
    {
        return Err(KernelError::invalid(
            "mask",
            format!("must be {w} x {h}, holds {} pixels", m.len()),
        ));
    }
    let n = w * h;
    let mut g = Gradients {
        width: w,
        height: h,
        gx: vec![0.0; n],
        gy: vec![0.0; n],
        weight: vec![0.0; n],
        valid: vec![false; n],
    };
    for (p, v) in normals.data().chunks_exact(3).enumerate() {
        let [nx, ny, nz] = [v[0], v[1], v[2]];
        if !(nx.is_finite() && ny.is_finite() && nz > 0.0 && nz.is_finite()) {
            continue;
        }
        if mask.is_some_and(|m| !m[p]) {
            continue;
        }
        let len = (nx * nx + ny * ny + nz * nz).sqrt();
        let (nx, ny, nz) = (nx / len, ny / len, nz / len);
        let d = nz.max(NZ_FLOOR);
        g.gx[p] = -nx / d;
        g.gy[p] = ny / d;
        g.weight[p] = nz * nz;
        g.valid[p] = true;
    }
    Ok(g)
}

/// Integration methods.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IntegrateMethod {
    /// Fourier projection ([`frankot_chellappa`]).
    FrankotChellappa,
    /// Weighted least squares by conjugate gradients ([`integrate_cg`]).
    Cg,
}

/// Settings of [`integrate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IntegrateParams {
    /// The method.
    pub method: IntegrateMethod,
    /// CG: regularisation weight of the Laplacian, in [`LAMBDA`] (default 0).
    pub lambda: f64,
    /// CG: iteration cap, in [`MAX_ITERATIONS`] (default 2000).
    pub max_iterations: usize,
    /// CG: relative residual at which it stops, in [`TOLERANCE`] (default 1e-6).
    pub tolerance: f64,
}

impl Default for IntegrateParams {
    fn default() -> Self {
        Self {
            method: IntegrateMethod::Cg,
            lambda: 0.0,
            max_iterations: 2000,
            tolerance: 1e-6,
        }
    }
}

/// A depth map and how it was reached.
#[derive(Clone, Debug, PartialEq)]
pub struct Integrated {
    /// Height along `+z` in pixels, mean 0 over valid pixels, NaN where invalid.
    pub depth: Image,
    /// CG iterations run (0 for Frankot-Chellappa).
    pub iterations: usize,
    /// Final relative residual of the normal equations (0 for Frankot-Chellappa).
    pub residual: f64,
    /// Whether CG reached its tolerance (true for Frankot-Chellappa).
    pub converged: bool,
}

/// Integrates a normal map with `params.method`.
pub fn integrate(
    normals: &Image,
    mask: Option<&[bool]>,
    params: &IntegrateParams,
    stop: Stop<'_>,
) -> Result<Integrated, KernelError> {
    LAMBDA.check("lambda", params.lambda)?;
    MAX_ITERATIONS.check("max_iterations", params.max_iterations)?;
    TOLERANCE.check("tolerance", params.tolerance)?;
    let g = gradients_from_normals(normals, mask)?;
    match params.method {
        IntegrateMethod::FrankotChellappa => {
            let z = frankot_chellappa(&g, stop)?;
            Ok(Integrated {
                depth: finish(&g, z.into_iter().map(f64::from).collect())?,
                iterations: 0,
                residual: 0.0,
                converged: true,
            })
        }
        IntegrateMethod::Cg => integrate_cg(&g, params, stop),
    }
}

/// Mean 0 over valid pixels, NaN elsewhere.
fn finish(g: &Gradients, mut z: Vec<f64>) -> Result<Image, KernelError> {
    let (mut s, mut n) = (0.0f64, 0usize);
    for (v, &ok) in z.iter().zip(&g.valid) {
        if ok {
            s += v;
            n += 1;
        }
    }
    let mean = if n > 0 { s / n as f64 } else { 0.0 };
    for (v, &ok) in z.iter_mut().zip(&g.valid) {
        *v = if ok { *v - mean } else { f64::NAN };
    }
    Image::from_vec(
        g.width,
        g.height,
        1,
        z.into_iter().map(|v| v as f32).collect(),
    )
}

/// Angular frequency of index `k` of an `n`-point transform, wrapped to `[-pi, pi)`.
fn omega(k: usize, n: usize) -> f32 {
    let k = if 2 * k >= n {
        k as f64 - n as f64
    } else {
        k as f64
    };
    (2.0 * std::f64::consts::PI * k / n as f64) as f32
}

/// Frankot-Chellappa integration of `g` (see the module documentation): the raw depth on every
/// pixel (invalid ones included), zero frequency 0 on the mirrored domain.
pub fn frankot_chellappa(g: &Gradients, stop: Stop<'_>) -> Result<Vec<f32>, KernelError> {
    let (w, h) = (g.width, g.height);
    if w == 0 || h == 0 {
        return Err(KernelError::invalid("normals", "is empty"));
    }
    let (ew, eh) = (2 * w, 2 * h);
    // Both gradients in one complex transform: c = g_x + j g_r.
    let mut c = vec![Complex32::default(); ew * eh];
    c.par_chunks_mut(ew).enumerate().for_each(|(ey, row)| {
        let (y, sy) = if ey < h {
            (ey, 1.0)
        } else {
            (eh - 1 - ey, -1.0)
        };
        for (ex, out) in row.iter_mut().enumerate() {
            let (x, sx) = if ex < w {
                (ex, 1.0)
            } else {
                (ew - 1 - ex, -1.0)
            };
            let p = y * w + x;
            *out = Complex32::new(sx * g.gx[p], sy * g.gy[p]);
        }
    });
    stop.check()?;
    fft::fft2(&mut c, ew, eh, Direction::Forward);
    stop.check()?;
    // G_x(k) = (C(k) + conj C(-k)) / 2, G_y(k) = (C(k) - conj C(-k)) / 2j;
    // Z(k) = -j (w_x G_x + w_y G_y) / (w_x^2 + w_y^2).
    let spectrum = &c;
    let mut z = vec![Complex32::default(); ew * eh];
    z.par_chunks_mut(ew).enumerate().for_each(|(v, row)| {
        let wy = omega(v, eh);
        let nv = (eh - v) % eh;
        for (u, out) in row.iter_mut().enumerate() {
            let wx = omega(u, ew);
            let d = wx * wx + wy * wy;
            if d == 0.0 {
                continue;
            }
            let nu = (ew - u) % ew;
            let a = spectrum[v * ew + u];
            let b = spectrum[nv * ew + nu].conj();
            let gx = (a + b) * 0.5;
            let gy = (a - b) * Complex32::new(0.0, -0.5);
            let num = gx * wx + gy * wy;
            *out = num * Complex32::new(0.0, -1.0 / d);
        }
    });
    fft::fft2(&mut z, ew, eh, Direction::Inverse);
    let s = 1.0 / (ew * eh) as f32;
    let mut out = vec![0.0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            out[y * w + x] = z[y * ew + x].re * s;
        }
    }
    Ok(out)
}

/// The pair structure of the least-squares problem: weights and mean gradients of the
/// horizontal pair `(p, p + 1)` and vertical pair `(p, p + w)` starting at each pixel (weight 0
/// where the pair is not two valid pixels), and which pixels carry a full Laplacian stencil.
struct Pairs {
    w: usize,
    h: usize,
    wh: Vec<f64>,
    gh: Vec<f64>,
    wv: Vec<f64>,
    gv: Vec<f64>,
    stencil: Vec<bool>,
    lambda: f64,
}

impl Pairs {
    fn new(g: &Gradients, lambda: f64) -> Self {
        let (w, h) = (g.width, g.height);
        let n = w * h;
        let mut p = Pairs {
            w,
            h,
            wh: vec![0.0; n],
            gh: vec![0.0; n],
            wv: vec![0.0; n],
            gv: vec![0.0; n],
            stencil: vec![false; n],
            lambda,
        };
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if !g.valid[i] {
                    continue;
                }
                if x + 1 < w && g.valid[i + 1] {
                    p.wh[i] = 0.5 * f64::from(g.weight[i] + g.weight[i + 1]);
                    p.gh[i] = 0.5 * f64::from(g.gx[i] + g.gx[i + 1]);
                }
                if y + 1 < h && g.valid[i + w] {
                    p.wv[i] = 0.5 * f64::from(g.weight[i] + g.weight[i + w]);
                    p.gv[i] = 0.5 * f64::from(g.gy[i] + g.gy[i + w]);
                }
                p.stencil[i] = x > 0
                    && x + 1 < w
                    && y > 0
                    && y + 1 < h
                    && g.valid[i - 1]
                    && g.valid[i + 1]
                    && g.valid[i - w]
                    && g.valid[i + w];
            }
        }
        p
    }

    /// `b = D^T W g`.
    fn rhs(&self) -> Vec<f64> {
        let (w, h) = (self.w, self.h);
        let mut b = vec![0.0; w * h];
        b.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            for (x, out) in row.iter_mut().enumerate() {
                let i = y * w + x;
                let mut s = -self.wh[i] * self.gh[i] - self.wv[i] * self.gv[i];
                if x > 0 {
                    s += self.wh[i - 1] * self.gh[i - 1];
                }
                if y > 0 {
                    s += self.wv[i - w] * self.gv[i - w];
                }
                *out = s;
            }
        });
        b
    }

    /// The diagonal of `A`.
    fn diagonal(&self) -> Vec<f64> {
        let (w, h) = (self.w, self.h);
        let l = self.lambda;
        let st = |i: usize| if self.stencil[i] { 1.0 } else { 0.0 };
        (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let mut d = self.wh[i] + self.wv[i];
                if x > 0 {
                    d += self.wh[i - 1];
                }
                if y > 0 {
                    d += self.wv[i - w];
                }
                if l > 0.0 {
                    d += l * 16.0 * st(i);
                    if x > 0 {
                        d += l * st(i - 1);
                    }
                    if x + 1 < w {
                        d += l * st(i + 1);
                    }
                    if y > 0 {
                        d += l * st(i - w);
                    }
                    if y + 1 < h {
                        d += l * st(i + w);
                    }
                }
                d
            })
            .collect()
    }

    /// `out = A x = D^T W D x + lambda L^T L x`, rows in parallel (gather form).
    fn apply(&self, x: &[f64], lap: &mut [f64], out: &mut [f64]) {
        let (w, h) = (self.w, self.h);
        let l = self.lambda;
        if l > 0.0 {
            lap.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
                for (xx, r) in row.iter_mut().enumerate() {
                    let i = y * w + xx;
                    *r = if self.stencil[i] {
                        x[i - 1] + x[i + 1] + x[i - w] + x[i + w] - 4.0 * x[i]
                    } else {
                        0.0
                    };
                }
            });
        }
        let lap = &*lap;
        out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            for (xx, o) in row.iter_mut().enumerate() {
                let i = y * w + xx;
                let xi = x[i];
                let mut s = 0.0;
                if xx + 1 < w {
                    s += self.wh[i] * (xi - x[i + 1]);
                }
                if xx > 0 {
                    s += self.wh[i - 1] * (xi - x[i - 1]);
                }
                if y + 1 < h {
                    s += self.wv[i] * (xi - x[i + w]);
                }
                if y > 0 {
                    s += self.wv[i - w] * (xi - x[i - w]);
                }
                if l > 0.0 {
                    let mut t = -4.0 * lap[i];
                    if xx > 0 {
                        t += lap[i - 1];
                    }
                    if xx + 1 < w {
                        t += lap[i + 1];
                    }
                    if y > 0 {
                        t += lap[i - w];
                    }
                    if y + 1 < h {
                        t += lap[i + w];
                    }
                    s += l * t;
                }
                *o = s;
            }
        });
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.par_iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Weighted least-squares integration of `g` by preconditioned conjugate gradients (see the
/// module documentation).
pub fn integrate_cg(
    g: &Gradients,
    params: &IntegrateParams,
    stop: Stop<'_>,
) -> Result<Integrated, KernelError> {
    LAMBDA.check("lambda", params.lambda)?;
    MAX_ITERATIONS.check("max_iterations", params.max_iterations)?;
    TOLERANCE.check("tolerance", params.tolerance)?;
    let n = g.width * g.height;
    let pairs = Pairs::new(g, params.lambda);
    let b = pairs.rhs();
    let bnorm = dot(&b, &b).sqrt();
    let inv_diag: Vec<f64> = pairs
        .diagonal()
        .into_iter()
        .map(|d| if d > 0.0 { 1.0 / d } else { 0.0 })
        .collect();
    // Start from Frankot-Chellappa, restricted to the pixels that take part.
    let fc = frankot_chellappa(g, stop)?;
    let mut x: Vec<f64> = fc
        .iter()
        .zip(&inv_diag)
        .map(|(&v, &d)| if d > 0.0 { f64::from(v) } else { 0.0 })
        .collect();
    let mut lap = vec![0.0; n];
    let mut ap = vec![0.0; n];
    pairs.apply(&x, &mut lap, &mut ap);
    let mut r: Vec<f64> = b.iter().zip(&ap).map(|(a, m)| a - m).collect();
    let mut z: Vec<f64> = r.iter().zip(&inv_diag).map(|(a, d)| a * d).collect();
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let mut rr = dot(&r, &r);
    let tol = params.tolerance * bnorm;
    let mut it = 0;
    while it < params.max_iterations && rr.sqrt() > tol {
        stop.check()?;
        pairs.apply(&p, &mut lap, &mut ap);
        let pap = dot(&p, &ap);
        if pap <= 0.0 || !pap.is_finite() {
            break;
        }
        let alpha = rz / pap;
        x.par_iter_mut()
            .zip(&p)
            .for_each(|(xv, pv)| *xv += alpha * pv);
        r.par_iter_mut()
            .zip(&ap)
            .for_each(|(rv, av)| *rv -= alpha * av);
        z.par_iter_mut()
            .zip(&r)
            .zip(&inv_diag)
            .for_each(|((zv, rv), d)| *zv = rv * d);
        let rz_new = dot(&r, &z);
        rr = dot(&r, &r);
        let beta = rz_new / rz;
        p.par_iter_mut()
            .zip(&z)
            .for_each(|(pv, zv)| *pv = zv + beta * *pv);
        rz = rz_new;
        it += 1;
    }
    let residual = if bnorm > 0.0 { rr.sqrt() / bnorm } else { 0.0 };
    Ok(Integrated {
        depth: finish(g, x)?,
        iterations: it,
        residual,
        converged: residual <= params.tolerance,
    })
}

/// The slow reference of [`integrate_cg`]: the energy's normal equations assembled densely,
/// term by term from the definition, and solved by Cholesky (with `1e-9 I` added for the free
/// constants), for tests on tiny grids. Returns the depth with mean 0 over valid pixels, NaN
/// elsewhere.
pub fn integrate_dense_reference(g: &Gradients, lambda: f64) -> Vec<f64> {
    let (w, h) = (g.width, g.height);
    let n = w * h;
    let mut a = nalgebra::DMatrix::<f64>::zeros(n, n);
    let mut b = nalgebra::DVector::<f64>::zeros(n);
    // w (Z_q - Z_p - g)^2 for each pair of adjacent valid pixels.
    let mut pair = |p: usize, q: usize, grad: f64, wt: f64| {
        a[(p, p)] += wt;
        a[(q, q)] += wt;
        a[(p, q)] -= wt;
        a[(q, p)] -= wt;
        b[p] -= wt * grad;
        b[q] += wt * grad;
    };
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            if !g.valid[p] {
                continue;
            }
            if x + 1 < w && g.valid[p + 1] {
                let wt = 0.5 * f64::from(g.weight[p] + g.weight[p + 1]);
                pair(p, p + 1, 0.5 * f64::from(g.gx[p] + g.gx[p + 1]), wt);
            }
            if y + 1 < h && g.valid[p + w] {
                let wt = 0.5 * f64::from(g.weight[p] + g.weight[p + w]);
                pair(p, p + w, 0.5 * f64::from(g.gy[p] + g.gy[p + w]), wt);
            }
        }
    }
    // lambda (c . Z)^2 with c the 5-point Laplacian at each full stencil.
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let p = y * w + x;
            let taps = [
                (p, -4.0),
                (p - 1, 1.0),
                (p + 1, 1.0),
                (p - w, 1.0),
                (p + w, 1.0),
            ];
            if taps.iter().all(|&(i, _)| g.valid[i]) {
                for &(i, ci) in &taps {
                    for &(j, cj) in &taps {
                        a[(i, j)] += lambda * ci * cj;
                    }
                }
            }
        }
    }
    for i in 0..n {
        a[(i, i)] += 1e-9;
    }
    let z = a.cholesky().expect("SPD").solve(&b);
    let mut z: Vec<f64> = z.iter().copied().collect();
    let (s, k) = z
        .iter()
        .zip(&g.valid)
        .filter(|(_, ok)| **ok)
        .fold((0.0, 0usize), |(s, k), (v, _)| (s + v, k + 1));
    let mean = s / k.max(1) as f64;
    for (v, &ok) in z.iter_mut().zip(&g.valid) {
        *v = if ok { *v - mean } else { f64::NAN };
    }
    z
}
