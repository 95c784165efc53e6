//! The exact bilateral: padded planes, the spatial taps, the range weight, and the row kernels
//! (portable, for the scalar tier; AVX2 + FMA intrinsics in [`super::avx2`], AVX-512 in
//! [`super::avx512`]).
//!
//! Every path computes, for a run of `L` consecutive pixels of a row, the sums over the taps of
//! the disk of `w` and `w v` in `f32`, with `v` the channel values read from planes padded by
//! the radius (`BORDER_REFLECT_101`), `D` the range distance and
//! `w = 2^(lw(tap) - k D^2)`, `lw(tap) = -log2(e) |tap|^2 / (2 sigma_space^2)`,
//! `k = log2(e) / (2 (255 sigma_range)^2)` for `D` in 8-bit units: the spatial weight folded
//! into the exponent of the range weight, one [`exp2_neg`] (or the SIMD kernels' `2^f 2^n`,
//! `f` in `[0, 1)`, [`EXP2_POLY01`]) a tap, relative error below `3e-7`. The SIMD kernels fuse
//! their multiply-adds, so their means differ from the portable path's in the last bits (the
//! AVX2 and AVX-512 kernels agree with each other unless a weight falls below `2^-125`). The
//! planes hold the samples in 8-bit units times `s = sqrt(k)` ([`range_scale`]), so that the
//! exponent is `lw - D_s^2` with `D_s` the distance of the scaled samples; the means are
//! divided by `s` at the end.
//!
//! OpenCV instead multiplies the spatial weight by a table of the range weight over the integer
//! distances of 8-bit data; gathering from such a table (`vgatherdps`) measured twice as slow
//! as the polynomial on Zen 4 (AVX-512 and AVX2 alike), so bytes and floats share this code.

use rayon::prelude::*;

use super::BilateralParams;
use crate::kernels::border::{Padding, source_index};
use crate::kernels::cpu::Isa;
use crate::kernels::{KernelError, Stop};

/// `2^f` on `[0, 1)`: degree-5 minimax polynomial (relative error `1.8e-7` evaluated in `f32`),
/// coefficients of `f^0 .. f^5` (the AVX-512 kernel, which splits `x = floor(x) + f`).
pub(super) const EXP2_POLY01: [f32; 6] = [
    0.999_999_94,
    0.693_153_1,
    0.240_153_61,
    0.055_826_318,
    0.008_989_341,
    0.001_877_576_7,
];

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

/// `s = sqrt(k)`, `k = log2(e) / (2 (255 sigma_range)^2)`: the range weight of a distance `D`
/// in 8-bit units is `2^(-(s D)^2)`. Capped at `1e15` (tiny `sigma_range`) so that `(s D)^2`
/// stays finite for distances up to `3 * 255`: any non-zero distance then weighs 0, as it
/// should.
pub(super) fn range_scale(p: &BilateralParams) -> f32 {
    let sc = 255.0 * f64::from(p.sigma_range);
    (0.5 / (sc * sc) * std::f64::consts::LOG2_E)
        .sqrt()
        .min(1e15) as f32
}

/// The taps of the disk of radius `r` in planes of row stride `stride`.
pub(super) fn taps(p: &BilateralParams, r: usize, stride: usize) -> Vec<Tap> {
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
                ofs: ((dy + ri) as usize) * stride + (dx + ri) as usize,
                lw: (-rr * rr * gs * std::f64::consts::LOG2_E) as f32,
            });
        }
    }
    taps
}

/// Rows `j0..j1` of the padded planes of the interleaved `nc`-channel `src` (`w x h`), samples
/// converted by `conv`, into `buf`: the planes are padded by `r` on every side with
/// `BORDER_REFLECT_101` (padded row `j` is source row `j - r` reflected), width `pw = w + 2 r`,
/// and stored row by row: row `j` of plane `c` starts at `((j - j0) nc + c) pw` (the rows a
/// window reads lie together).
pub(super) fn pad_rows<T: Copy>(
    src: &[T],
    (w, h, nc): (usize, usize, usize),
    r: usize,
    rows: std::ops::Range<usize>,
    conv: impl Fn(T) -> f32,
    buf: &mut Vec<f32>,
) {
    match nc {
        1 => pad_rows_n::<T, 1>(src, (w, h), r, rows, conv, buf),
        3 => pad_rows_n::<T, 3>(src, (w, h), r, rows, conv, buf),
        4 => pad_rows_n::<T, 4>(src, (w, h), r, rows, conv, buf),
        _ => unreachable!("bilateral layouts have 1, 3 or 4 channels"),
    }
}

/// [`pad_rows`] for `NC` channels (one pass over each source row).
fn pad_rows_n<T: Copy, const NC: usize>(
    src: &[T],
    (w, h): (usize, usize),
    r: usize,
    rows: std::ops::Range<usize>,
    conv: impl Fn(T) -> f32,
    buf: &mut Vec<f32>,
) {
    let pw = w + 2 * r;
    buf.resize(rows.len() * NC * pw, 0.0);
    for (j, dst) in rows.zip(buf.chunks_exact_mut(NC * pw)) {
        let sy = source_index(j as isize - r as isize, h, Padding::Reflect).unwrap_or(0);
        let srow = &src[sy * w * NC..(sy + 1) * w * NC];
        let planes: [&mut [f32]; NC] = {
            let mut it = dst.chunks_exact_mut(pw);
            std::array::from_fn(|_| it.next().expect("NC planes"))
        };
        for (x, px) in srow.chunks_exact(NC).enumerate() {
            for c in 0..NC {
                planes[c][r + x] = conv(px[c]);
            }
        }
        for i in (0..r).chain(r + w..pw) {
            let sx = source_index(i as isize - r as isize, w, Padding::Reflect).unwrap_or(0);
            for c in 0..NC {
                planes[c][i] = conv(srow[sx * NC + c]);
            }
        }
    }
}

/// What a row kernel reads: the `nc` padded planes of [`pad_rows`], samples scaled by
/// [`range_scale`] (the first `nd` define the distance), the image width, the padded width
/// `pw`, the row stride `nc pw`, the radius and the taps.
pub(super) struct Job<'a> {
    pub data: &'a [f32],
    pub nc: usize,
    pub nd: usize,
    pub w: usize,
    pub pw: usize,
    pub stride: usize,
    pub r: usize,
    pub taps: &'a [Tap],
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
    let centre = job.r * job.stride + job.r;
    let plane = |c: usize, i: usize| &job.data[c * job.pw + i..c * job.pw + i + L];
    let mut v0 = [[0f32; L]; NC];
    for c in 0..NC {
        v0[c].copy_from_slice(plane(c, tl + centre));
    }
    let mut acc = [[0f32; L]; NC];
    let mut wsum = [0f32; L];
    for t in job.taps {
        let o = tl + t.ofs;
        let mut vals = [[0f32; L]; NC];
        for c in 0..NC {
            vals[c].copy_from_slice(plane(c, o));
        }
        let mut d = [0f32; L];
        for c in 0..ND {
            for k in 0..L {
                d[k] += (vals[c][k] - v0[c][k]).abs();
            }
        }
        let mut w = [0f32; L];
        for k in 0..L {
            w[k] = exp2_neg(d[k] * d[k] - t.lw);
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
    let base = y * job.stride;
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
    match (job.nc, job.nd) {
        (3, 3) => row_n::<3, 3>(job, y, out),
        (4, 3) => row_n::<4, 3>(job, y, out),
        _ => row_n::<1, 1>(job, y, out),
    }
}

/// Row `y` with the instruction-set tier `isa` (any tier: the CPU runs [`Isa::capped`]).
fn row(isa: Isa, job: &Job<'_>, y: usize, out: &mut [f32]) {
    match isa.capped() {
        Isa::Scalar => row_portable(job, y, out),
        // SAFETY: the CPU has the AVX2 tier (`capped`), which includes FMA.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { super::avx2::row(job, y, out) },
        #[cfg(not(target_arch = "x86_64"))]
        Isa::Avx2 => row_portable(job, y, out),
        // SAFETY: the CPU has the AVX-512 tier (`capped`), which includes F and DQ.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { super::avx512::row(job, y, out) },
        #[cfg(not(target_arch = "x86_64"))]
        Isa::Avx512 => row_portable(job, y, out),
    }
}

/// The exact bilateral of the interleaved image `src` into `out` (same layout, `out.len() /
/// (w h)` channels), rows in parallel: `conv` turns a sample into 8-bit units, `emit` a result
/// in 8-bit units into an output sample.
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
    let scale = range_scale(p);
    let unscale = 1.0 / scale;
    let taps = taps(p, r, nc * pw);
    // Bands of rows in parallel, each padding its rows (and the `2 r` below) into a buffer that
    // stays in cache and is reused: a padded copy of the whole image costs more (page faults,
    // cache misses) than converting the overlaps twice.
    const BAND: usize = 32;
    out.par_chunks_mut(BAND * w * nc).enumerate().for_each_init(
        || (Vec::new(), vec![0f32; w * nc]),
        |(buf, scratch), (b, oband)| {
            let y0 = b * BAND;
            let rows = oband.len() / (w * nc);
            pad_rows(
                src,
                (w, h, nc),
                r,
                y0..y0 + rows + 2 * r,
                |v| conv(v) * scale,
                buf,
            );
            let job = Job {
                data: buf,
                nc,
                nd,
                w,
                pw,
                stride: nc * pw,
                r,
                taps: &taps,
            };
            for (y, orow) in oband.chunks_exact_mut(w * nc).enumerate() {
                if stop.raised() {
                    return;
                }
                row(isa, &job, y, scratch);
                for (o, &v) in orow.iter_mut().zip(scratch.iter()) {
                    *o = emit(v * unscale);
                }
            }
        },
    );
    stop.check()
}
