//! The exact bilateral: padded planes, the spatial taps, the range weight, and the row kernels
//! (portable, AVX2 through `target_feature` on the same generic code, AVX-512 in
//! [`super::avx512`]).
//!
//! Every path computes, for a run of `L` consecutive pixels of a row, the sums over the taps of
//! the disk of `w` and `w v` in `f32`, with the channel values `v` in 8-bit units read from
//! planes padded by the radius (`BORDER_REFLECT_101`), `D` the range distance and
//! `w = 2^(lw(tap) - k D^2)`, `lw(tap) = -log2(e) |tap|^2 / (2 sigma_space^2)`,
//! `k = log2(e) / (2 (255 sigma_range)^2)`: the spatial weight folded into the exponent of the
//! range weight, one [`exp2_neg`] (or its AVX-512 twin) a tap, relative error below `3e-7`.
//!
//! OpenCV instead multiplies the spatial weight by a table of the range weight over the integer
//! distances of 8-bit data; gathering from such a table (`vgatherdps`) measured twice as slow
//! as the polynomial on Zen 4 (AVX-512 and AVX2 alike), so bytes and floats share this code.

use rayon::prelude::*;

use super::BilateralParams;
use crate::kernels::filter::border::{Padding, source_index};
use crate::kernels::{KernelError, Stop};

/// `2^f` on `[-0.5, 0.5]`: degree-5 minimax polynomial (relative error `1.6e-7`), coefficients
/// of `f^0 .. f^5`.
pub(super) const EXP2_POLY: [f32; 6] = [
    1.000_000_1,
    0.693_146_94,
    0.240_221_2,
    0.055_507_13,
    0.009_675_541,
    0.001_327_647_1,
];

/// `2^-t` for `t >= 0` (NaN and negative `t` give 1, `t > 125` gives `2^-125`), relative
/// error below `3e-7`, written to vectorise without float-to-int casts: `2^-t = 2^-n 2^(n - t)`
/// with `n = round(t)` obtained by adding `1.5 * 2^23` (its low mantissa bits are `n`) and
/// `2^(n - t)`, `|n - t| <= 0.5`, by [`EXP2_POLY`].
#[inline(always)]
pub(super) fn exp2_neg(t: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0;
    // Not `clamp`: `max` maps NaN to 0, `clamp` would keep it.
    #[allow(clippy::manual_clamp)]
    let t = t.max(0.0).min(125.0);
    let m = t + MAGIC;
    let n = m - MAGIC;
    let bits = m.to_bits() & 0x3f_ffff;
    let f = n - t;
    let c = EXP2_POLY;
    let p = c[0] + f * (c[1] + f * (c[2] + f * (c[3] + f * (c[4] + f * c[5]))));
    p * f32::from_bits((127 - bits) << 23)
}

/// One tap of the disk: offset from a window's top-left corner in the padded planes and the
/// base-2 logarithm `lw <= 0` of its spatial weight.
#[derive(Clone, Copy, Debug)]
pub(super) struct Tap {
    pub ofs: usize,
    pub lw: f32,
}

/// `k = log2(e) / (2 (255 sigma_range)^2)`: the range weight is `2^(-k D^2)`, `D` in 8-bit
/// units.
pub(super) fn range_coeff(p: &BilateralParams) -> f32 {
    let sc = 255.0 * f64::from(p.sigma_range);
    (0.5 / (sc * sc) * std::f64::consts::LOG2_E) as f32
}

/// The taps of the disk of radius `r` in planes of row stride `pw`.
pub(super) fn taps(p: &BilateralParams, r: usize, pw: usize) -> Vec<Tap> {
    let gs = 0.5 / (f64::from(p.sigma_space) * f64::from(p.sigma_space));
    let ri = r as isize;
    let mut taps = Vec::new();
    for dy in -ri..=ri {
        for dx in -ri..=ri {
            let rr = ((dy * dy + dx * dx) as f64).sqrt();
            if rr > r as f64 {
                continue;
            }
            taps.push(Tap {
                ofs: ((dy + ri) as usize) * pw + (dx + ri) as usize,
                lw: (-rr * rr * gs * std::f64::consts::LOG2_E) as f32,
            });
        }
    }
    taps
}

/// Planes `chans` of the interleaved `nc`-channel `src` (`w x h`), converted by `conv` and
/// padded by `r` on every side with `BORDER_REFLECT_101`; row stride `w + 2 r`.
pub(super) fn pad_planes<T: Copy + Sync>(
    src: &[T],
    (w, h, nc): (usize, usize, usize),
    chans: &[usize],
    r: usize,
    conv: impl Fn(T) -> f32 + Sync,
) -> Vec<Vec<f32>> {
    let (pw, ph) = (w + 2 * r, h + 2 * r);
    let xs: Vec<usize> = (0..pw)
        .map(|i| source_index(i as isize - r as isize, w, Padding::Reflect).unwrap_or(0))
        .collect();
    chans
        .iter()
        .map(|&c| {
            let mut d = vec![0f32; pw * ph];
            d.par_chunks_mut(pw).enumerate().for_each(|(j, row)| {
                let sy = source_index(j as isize - r as isize, h, Padding::Reflect).unwrap_or(0);
                let srow = &src[sy * w * nc..(sy + 1) * w * nc];
                for (v, &sx) in row.iter_mut().zip(&xs) {
                    *v = conv(srow[sx * nc + c]);
                }
            });
            d
        })
        .collect()
}

/// Which instruction set the row kernel uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Isa {
    /// Plain Rust (auto-vectorised for the baseline target).
    Portable,
    /// The portable code compiled with AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// Hand-written AVX-512F.
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    /// The best instruction set of this CPU.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx512f") {
                return Isa::Avx512;
            }
            if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                return Isa::Avx2;
            }
        }
        Isa::Portable
    }

    /// Whether this CPU can run `self`.
    #[cfg(test)]
    pub fn available(self) -> bool {
        match self {
            Isa::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => is_x86_feature_detected!("avx512f"),
        }
    }
}

/// What a row kernel reads: the padded planes (the first `nd` define the distance), the width,
/// the planes' stride, the radius, the taps and the range coefficient [`range_coeff`].
pub(super) struct Job<'a> {
    pub planes: &'a [Vec<f32>],
    pub nd: usize,
    pub w: usize,
    pub pw: usize,
    pub r: usize,
    pub taps: &'a [Tap],
    pub kc: f32,
}

/// Sums of `L` consecutive pixels whose windows' top-left corners are at index `tl`: writes
/// `sum w v / sum w` of every plane into `out`.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lanes and planes indexed alike, as in the SIMD code
fn chunk<const L: usize, const NC: usize, const ND: usize>(
    job: &Job<'_>,
    tl: usize,
    out: &mut [[f32; L]; NC],
) {
    let centre = job.r * job.pw + job.r;
    let mut v0 = [[0f32; L]; NC];
    for c in 0..NC {
        v0[c].copy_from_slice(&job.planes[c][tl + centre..tl + centre + L]);
    }
    let mut acc = [[0f32; L]; NC];
    let mut wsum = [0f32; L];
    for t in job.taps {
        let o = tl + t.ofs;
        let mut vals = [[0f32; L]; NC];
        for c in 0..NC {
            vals[c].copy_from_slice(&job.planes[c][o..o + L]);
        }
        let mut d = [0f32; L];
        for c in 0..ND {
            for k in 0..L {
                d[k] += (vals[c][k] - v0[c][k]).abs();
            }
        }
        let mut w = [0f32; L];
        for k in 0..L {
            w[k] = exp2_neg(d[k] * d[k] * job.kc - t.lw);
        }
        for k in 0..L {
            wsum[k] += w[k];
        }
        for c in 0..NC {
            for k in 0..L {
                acc[c][k] += w[k] * vals[c][k];
            }
        }
    }
    for c in 0..NC {
        for k in 0..L {
            out[c][k] = acc[c][k] / wsum[k];
        }
    }
}

/// Row `y` into `out` (interleaved, `NC` channels, 8-bit units, unrounded).
#[inline(always)]
fn row_n<const NC: usize, const ND: usize>(job: &Job<'_>, y: usize, out: &mut [f32]) {
    const L: usize = 8;
    let base = y * job.pw;
    let mut x = 0;
    let mut tmp = [[0f32; L]; NC];
    while x + L <= job.w {
        chunk::<L, NC, ND>(job, base + x, &mut tmp);
        for k in 0..L {
            for c in 0..NC {
                out[(x + k) * NC + c] = tmp[c][k];
            }
        }
        x += L;
    }
    let mut one = [[0f32; 1]; NC];
    while x < job.w {
        chunk::<1, NC, ND>(job, base + x, &mut one);
        for c in 0..NC {
            out[x * NC + c] = one[c][0];
        }
        x += 1;
    }
}

/// The portable row kernel: dispatches on the channel layout (one plane, RGB, RGB + alpha).
#[inline(always)]
pub(super) fn row_portable(job: &Job<'_>, y: usize, out: &mut [f32]) {
    match (job.planes.len(), job.nd) {
        (3, 3) => row_n::<3, 3>(job, y, out),
        (4, 3) => row_n::<4, 3>(job, y, out),
        _ => row_n::<1, 1>(job, y, out),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn row_avx2(job: &Job<'_>, y: usize, out: &mut [f32]) {
    row_portable(job, y, out)
}

/// Row `y` with the chosen instruction set (which the CPU must support).
fn row(isa: Isa, job: &Job<'_>, y: usize, out: &mut [f32]) {
    match isa {
        Isa::Portable => row_portable(job, y, out),
        // SAFETY: `run` only receives an `Isa` the CPU supports (`Isa::detect`, or checked by
        // the tests with `Isa::available`).
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { row_avx2(job, y, out) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { super::avx512::row(job, y, out) },
    }
}

/// The exact bilateral of the `planes.len()`-channel image `src` into `out` (same layout),
/// rows in parallel: `emit` turns a result in 8-bit units into an output sample.
#[allow(clippy::too_many_arguments)]
pub(super) fn run<T: Copy + Send + Sync, O: Send>(
    src: &[T],
    (w, h): (usize, usize),
    nd: usize,
    p: &BilateralParams,
    isa: Isa,
    conv: impl Fn(T) -> f32 + Sync,
    emit: impl Fn(f32) -> O + Sync,
    out: &mut [O],
    stop: Stop<'_>,
) -> Result<(), KernelError> {
    let nc = out.len() / (w * h);
    let r = p.radius();
    let pw = w + 2 * r;
    let chans: Vec<usize> = (0..nc).collect();
    let planes = pad_planes(src, (w, h, nc), &chans, r, conv);
    let taps = taps(p, r, pw);
    let job = Job {
        planes: &planes,
        nd,
        w,
        pw,
        r,
        taps: &taps,
        kc: range_coeff(p),
    };
    out.par_chunks_mut(w * nc).enumerate().for_each_init(
        || vec![0f32; w * nc],
        |scratch, (y, orow)| {
            if stop.raised() {
                return;
            }
            row(isa, &job, y, scratch);
            for (o, &v) in orow.iter_mut().zip(scratch.iter()) {
                *o = emit(v);
            }
        },
    );
    stop.check()
}
