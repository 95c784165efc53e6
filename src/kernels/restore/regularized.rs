//! Regularised restoration by conjugate gradients (deblurring and inpainting).
//!
//! Per plane, minimises
//!
//! `E(x) = sum_n w[n] (y[n] - (A x)[n])^2 + lambda R(x)`
//!
//! with `A` the convolution by a PSF (identity without one; centre convention as
//! [`deconvolve`](super::deconvolve)), `w >= 0` per-pixel weights (0 = missing sample:
//! inpainting) and `R(x) = sum (x[p + e_x] - x[p])^2 + (x[p + e_y] - x[p])^2` (gradient energy,
//! forward differences inside the canvas only, i.e. no wrap-around) or `R(x) = ||x||^2`.
//! The minimiser solves the normal equations `(A^T W A + lambda R^T R) x = A^T W y`, solved by
//! conjugate gradients without forming the matrix: `A` and `A^T` are FFT products, `R^T R` is
//! the 4-neighbour graph Laplacian (or the identity).
//!
//! With a PSF the unknown lives on a canvas larger than the image by at least twice the PSF
//! size (rounded up to a fast FFT size) whose margin has weight 0, so the periodic FFT
//! convolution never mixes opposite borders: the margin is estimated like missing pixels.
//! CG starts from `y` (missing pixels and the margin at the weighted mean of `y`) and stops
//! when the relative residual `||b - M x|| / ||b||` falls below `tolerance` or after
//! `max_iterations`.

use crate::kernels::fft::{self, Complex32};
use crate::kernels::range::Range;
use crate::kernels::restore::deconvolve::{Psf, otf_half};
use crate::kernels::{Image, KernelError, Stop};

/// Accepted regularisation weight `lambda` (> 0 needed where weights vanish, checked on the
/// data).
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

/// The regulariser `R`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Regularizer {
    /// Gradient energy (forward differences).
    Gradient,
    /// `||x||^2`.
    Identity,
}

/// Settings of [`restore_regularized`].
#[derive(Clone, Debug, PartialEq)]
pub struct RegularizedParams {
    /// Regularisation weight `lambda`, in [`LAMBDA`] (> 0 needed where weights vanish).
    pub lambda: f32,
    /// The regulariser.
    pub regularizer: Regularizer,
    /// Iteration cap, in [`MAX_ITERATIONS`].
    pub max_iterations: usize,
    /// Relative residual at which CG stops, in [`TOLERANCE`].
    pub tolerance: f32,
}

impl Default for RegularizedParams {
    fn default() -> Self {
        Self {
            lambda: 0.01,
            regularizer: Regularizer::Gradient,
            max_iterations: 500,
            tolerance: 1e-4,
        }
    }
}

/// The result of [`restore_regularized`].
#[derive(Clone, Debug, PartialEq)]
pub struct Regularized {
    /// The restored image.
    pub image: Image,
    /// CG iterations run (the maximum over planes).
    pub iterations: usize,
    /// Final relative residual `||b - M x|| / ||b||` (the maximum over planes).
    pub residual: f32,
    /// Whether every plane reached `tolerance`.
    pub converged: bool,
}

struct Operator {
    cw: usize,
    ch: usize,
    otf: Option<Vec<Complex32>>,
    weights: Vec<f32>,
    lambda: f32,
    regularizer: Regularizer,
}

impl Operator {
    fn blur(&self, x: &[f32], adjoint: bool) -> Vec<f32> {
        match &self.otf {
            None => x.to_vec(),
            Some(h) => {
                // `h` is the half of a real kernel's (Hermitian) transfer function.
                let mut f = fft::rfft2(x, self.cw, self.ch);
                if adjoint {
                    f.iter_mut().zip(h).for_each(|(z, t)| *z *= t.conj());
                } else {
                    f.iter_mut().zip(h).for_each(|(z, t)| *z *= t);
                }
                fft::irfft2(f, self.cw, self.ch)
            }
        }
    }

    /// `M x = A^T W A x + lambda R^T R x`.
    fn apply(&self, x: &[f32]) -> Vec<f32> {
        let mut ax = self.blur(x, false);
        ax.iter_mut().zip(&self.weights).for_each(|(v, w)| *v *= w);
        let mut out = self.blur(&ax, true);
        let l = self.lambda;
        match self.regularizer {
            Regularizer::Identity => out.iter_mut().zip(x).for_each(|(o, v)| *o += l * v),
            Regularizer::Gradient => laplacian_add(x, self.cw, self.ch, l, &mut out),
        }
        out
    }
}

/// `out += lambda * L x`, `L = D_x^T D_x + D_y^T D_y` (4-neighbour graph Laplacian,
/// `(L x)[p] = sum_{q ~ p} (x[p] - x[q])` over in-canvas neighbours).
fn laplacian_add(x: &[f32], w: usize, h: usize, lambda: f32, out: &mut [f32]) {
    for y in 0..h {
        let row = &x[y * w..(y + 1) * w];
        let o = &mut out[y * w..(y + 1) * w];
        // Horizontal pairs.
        for (i, pair) in row.windows(2).enumerate() {
            let d = lambda * (pair[0] - pair[1]);
            o[i] += d;
            o[i + 1] -= d;
        }
        // Vertical pairs with the next row.
        if y + 1 < h {
            let next = &x[(y + 1) * w..(y + 2) * w];
            let (top, bottom) = out.split_at_mut((y + 1) * w);
            let top = &mut top[y * w..];
            let bottom = &mut bottom[..w];
            for (((t, b), &a), &c) in top.iter_mut().zip(bottom.iter_mut()).zip(row).zip(next) {
                let d = lambda * (a - c);
                *t += d;
                *b -= d;
            }
        }
    }
}

fn dot(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| f64::from(x) * f64::from(y))
        .sum()
}

/// Regularised restoration of every plane of `img` (see the module documentation).
/// `weights` is one channel (shared by all planes) or as many channels as `img`, of its size;
/// `None` = all ones.
pub fn restore_regularized(
    img: &Image,
    weights: Option<&Image>,
    psf: Option<&Psf>,
    params: &RegularizedParams,
    stop: Stop<'_>,
) -> Result<Regularized, KernelError> {
    let (w, h) = img.dims();
    if w == 0 || h == 0 {
        return Err(KernelError::invalid("image", "is empty"));
    }
    LAMBDA.check("lambda", params.lambda)?;
    MAX_ITERATIONS.check("max_iterations", params.max_iterations)?;
    TOLERANCE.check("tolerance", params.tolerance)?;
    let c = img.channels();
    if let Some(wt) = weights {
        if wt.dims() != (w, h) || (wt.channels() != 1 && wt.channels() != c) {
            return Err(KernelError::invalid(
                "weights",
                format!("must be {w}x{h} with 1 or {c} channels"),
            ));
        }
        if wt.data().iter().any(|v| !(*v >= 0.0 && v.is_finite())) {
            return Err(KernelError::invalid("weights", "must be finite and >= 0"));
        }
    }
    let kernel = psf.map(Psf::kernel).transpose()?;
    let (cw, ch) = match &kernel {
        None => (w, h),
        Some(k) => {
            let m = 2 * k.width().max(k.height());
            (fft::good_size(w + m), fft::good_size(h + m))
        }
    };
    let h_otf = kernel.as_ref().map(|k| otf_half(k, cw, ch));
    let mut planes = Vec::with_capacity(c);
    let (mut iterations, mut residual, mut converged) = (0, 0.0f32, true);
    for k in 0..c {
        let plane = img.channel(k);
        let wplane = match weights {
            None => Image::filled(w, h, 1, 1.0),
            Some(wt) if wt.channels() == 1 => wt.clone(),
            Some(wt) => wt.channel(k),
        };
        let mut cwts = vec![0.0f32; cw * ch];
        let mut cy = vec![0.0f32; cw * ch];
        for y in 0..h {
            cwts[y * cw..y * cw + w].copy_from_slice(wplane.row(y));
            cy[y * cw..y * cw + w].copy_from_slice(plane.row(y));
        }
        let wsum = dot(&cwts, &vec![1.0; cwts.len()]);
        if wsum <= 0.0 {
            return Err(KernelError::invalid("weights", "are all zero"));
        }
        if params.lambda == 0.0 && cwts.contains(&0.0) {
            return Err(KernelError::invalid(
                "lambda",
                "must be > 0 when some weights are 0 (or with a PSF)",
            ));
        }
        let mean = (dot(&cwts, &cy) / wsum) as f32;
        let op = Operator {
            cw,
            ch,
            otf: h_otf.clone(),
            weights: cwts,
            lambda: params.lambda,
            regularizer: params.regularizer,
        };
        let wy: Vec<f32> = cy.iter().zip(&op.weights).map(|(a, b)| a * b).collect();
        let b = op.blur(&wy, true);
        let bnorm = dot(&b, &b).sqrt();
        let mut x: Vec<f32> = cy
            .iter()
            .zip(&op.weights)
            .map(|(&v, &wv)| if wv > 0.0 { v } else { mean })
            .collect();
        let mx = op.apply(&x);
        let mut r: Vec<f32> = b.iter().zip(&mx).map(|(a, m)| a - m).collect();
        let mut p = r.clone();
        let mut rs = dot(&r, &r);
        let mut it = 0;
        let tol = f64::from(params.tolerance) * bnorm;
        while it < params.max_iterations && rs.sqrt() > tol {
            stop.check()?;
            let ap = op.apply(&p);
            let pap = dot(&p, &ap);
            if pap <= 0.0 {
                break;
            }
            let alpha = (rs / pap) as f32;
            x.iter_mut().zip(&p).for_each(|(xv, pv)| *xv += alpha * pv);
            r.iter_mut().zip(&ap).for_each(|(rv, av)| *rv -= alpha * av);
            let rs_new = dot(&r, &r);
            let beta = (rs_new / rs) as f32;
            p.iter_mut()
                .zip(&r)
                .for_each(|(pv, rv)| *pv = rv + beta * *pv);
            rs = rs_new;
            it += 1;
        }
        let rel = if bnorm > 0.0 {
            (rs.sqrt() / bnorm) as f32
        } else {
            0.0
        };
        iterations = iterations.max(it);
        residual = residual.max(rel);
        converged &= rel <= params.tolerance;
        let mut out = Vec::with_capacity(w * h);
        for row in x.chunks_exact(cw).take(h) {
            out.extend_from_slice(&row[..w]);
        }
        planes.push(Image::from_vec(w, h, 1, out)?);
    }
    Ok(Regularized {
        image: Image::merge(&planes)?,
        iterations,
        residual,
        converged,
    })
}

/// Estimated peak memory (bytes) of [`restore_regularized`] on a `width x height` image of
/// `channels` channels: per plane the conjugate-gradient vectors (solution, residual,
/// direction, operator image, weights: 5 f32 planes) and, with a PSF, its OTF and two spectra
/// on an FFT-sized canvas (the image plus margins, complex); beside them the split planes and
/// the answer.
pub fn peak_bytes(width: usize, height: usize, channels: usize, with_psf: bool) -> u64 {
    let px = (width as u64).saturating_mul(height as u64);
    let canvas = if with_psf {
        (crate::kernels::fft::good_size(width + 16) as u64)
            .saturating_mul(crate::kernels::fft::good_size(height + 16) as u64)
    } else {
        0
    };
    px.saturating_mul(4 * 5)
        .saturating_add(canvas.saturating_mul(8 * 4))
        .saturating_add(
            px.saturating_mul(channels.max(1) as u64)
                .saturating_mul(4 * 2),
        )
}
