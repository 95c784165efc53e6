//! The bilateral grid (see the parent module doc).

use rayon::prelude::*;

use super::BilateralParams;
use crate::kernels::{Image, KernelError, Stop};

/// Bilateral grid (see the module doc).
pub(super) fn grid(img: &Image, p: &BilateralParams, stop: Stop<'_>) -> Result<Image, KernelError> {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let nd = if c >= 3 { 3 } else { c };
    let ss = p.sigma_space;
    let sr = 255.0 * p.sigma_range;
    let guide: Vec<f32> = img
        .data()
        .chunks_exact(c)
        .map(|px| px[..nd].iter().sum::<f32>() * 255.0 / nd as f32)
        .collect();
    let (gmin, gmax) = guide
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    const PAD: usize = 2;
    // A tiny sigma makes the quotient infinite: the cast saturates at usize::MAX, so the
    // additions must too (the size check below then refuses the grid).
    let gx = ((w - 1) as f32 / ss).ceil() as usize;
    let gy = ((h - 1) as f32 / ss).ceil() as usize;
    let gz = ((gmax - gmin) / sr).ceil() as usize;
    let [gx, gy, gz] = [gx, gy, gz].map(|n| n.saturating_add(1 + 2 * PAD));
    let cells = gx
        .checked_mul(gy)
        .and_then(|n| n.checked_mul(gz))
        .filter(|&n| n <= 64 << 20)
        .ok_or_else(|| {
            KernelError::invalid(
                "sigma_range",
                "grid too large: raise sigma_space or sigma_range",
            )
        })?;
    let nv = c + 1;
    let mut g = vec![0f32; cells * nv];
    let idx = |x: usize, y: usize, z: usize| ((y * gx + x) * gz + z) * nv;
    // Splat.
    for y in 0..h {
        let fy = y as f32 / ss + PAD as f32;
        let (y0, ty) = (fy.floor() as usize, fy - fy.floor());
        for x in 0..w {
            let fx = x as f32 / ss + PAD as f32;
            let (x0, tx) = (fx.floor() as usize, fx - fx.floor());
            let fz = (guide[y * w + x] - gmin) / sr + PAD as f32;
            let (z0, tz) = (fz.floor() as usize, fz - fz.floor());
            let px = &img.data()[(y * w + x) * c..(y * w + x + 1) * c];
            for (dy, wy) in [(0, 1.0 - ty), (1, ty)] {
                for (dx, wx) in [(0, 1.0 - tx), (1, tx)] {
                    for (dz, wz) in [(0, 1.0 - tz), (1, tz)] {
                        let wt = wx * wy * wz;
                        let i = idx(x0 + dx, y0 + dy, z0 + dz);
                        for (k, &v) in px.iter().enumerate() {
                            g[i + k] += wt * v;
                        }
                        g[i + c] += wt;
                    }
                }
            }
        }
    }
    stop.check()?;
    // Blur: Gaussian of one cell, 5 taps, along z, x, y.
    let k: Vec<f32> = (-2..=2)
        .map(|i: i32| (-0.5 * (i * i) as f32).exp())
        .collect();
    let ks: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|v| v / ks).collect();
    let strides = [nv, gz * nv, gx * gz * nv];
    let lens = [gz, gx, gy];
    for (&stride, &len) in strides.iter().zip(&lens) {
        let src = g.clone();
        for (i, d) in g.iter_mut().enumerate() {
            let pos = (i / stride) % len;
            let mut s = 0.0;
            for (t, &kt) in k.iter().enumerate() {
                let q = pos as isize + t as isize - 2;
                if q >= 0 && (q as usize) < len {
                    s += kt * src[(i as isize + (t as isize - 2) * stride as isize) as usize];
                }
            }
            *d = s;
        }
        stop.check()?;
    }
    // Slice.
    let mut out = vec![0f32; w * h * c];
    out.par_chunks_mut(w * c).enumerate().for_each(|(y, row)| {
        let fy = y as f32 / ss + PAD as f32;
        let (y0, ty) = (fy.floor() as usize, fy - fy.floor());
        let mut acc = [0f32; 5];
        for x in 0..w {
            let fx = x as f32 / ss + PAD as f32;
            let (x0, tx) = (fx.floor() as usize, fx - fx.floor());
            let fz = (guide[y * w + x] - gmin) / sr + PAD as f32;
            let (z0, tz) = (fz.floor() as usize, fz - fz.floor());
            acc[..nv].fill(0.0);
            for (dy, wy) in [(0, 1.0 - ty), (1, ty)] {
                for (dx, wx) in [(0, 1.0 - tx), (1, tx)] {
                    for (dz, wz) in [(0, 1.0 - tz), (1, tz)] {
                        let wt = wx * wy * wz;
                        let i = idx(x0 + dx, y0 + dy, z0 + dz);
                        for (a, &v) in acc[..nv].iter_mut().zip(&g[i..i + nv]) {
                            *a += wt * v;
                        }
                    }
                }
            }
            let inv = if acc[c] > 0.0 { 1.0 / acc[c] } else { 0.0 };
            for k in 0..c {
                row[x * c + k] = acc[k] * inv;
            }
        }
    });
    Image::from_vec(w, h, c, out)
}
