//! Private helpers of the flow family: separable Gaussian blur, bilinear/bicubic resampling,
//! image pyramids, warping of a plane by a flow, and image derivatives.
//!
//! All planes are single-channel [`Image`]s. Borders replicate the edge pixel.
//! Pixel centres sit at integer coordinates (`(0, 0)` is the centre of the top-left pixel).
//!
//! The whole-plane passes (separable correlation, resizing, warping, derivatives) run their rows
//! compiled for the widest ISA tier ([`Isa::run`]) with the same per-sample arithmetic, in the
//! same order, on every tier: their results are bit-identical to the plain loops they replace
//! (the tests check every tier against those loops).

use std::mem::MaybeUninit;

use rayon::prelude::*;

use crate::kernels::Image;
use crate::kernels::cpu::{Isa, isa};
use crate::kernels::fresh::Fresh;

/// Sampled normalised Gaussian of standard deviation `sigma`, radius `ceil(3 sigma)`.
pub(crate) fn gaussian_kernel(sigma: f32) -> Vec<f32> {
    let r = (3.0 * sigma).ceil().max(1.0) as isize;
    let mut k: Vec<f32> = (-r..=r)
        .map(|i| (-((i * i) as f32) / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    k
}

/// Correlates each row, then each column, of `img` with the odd kernel `k` (replicated border).
/// Each output sample is `sum_j k[j] in[x + j - r]`, summed in ascending `j`.
pub(crate) fn separable(img: &Image, k: &[f32]) -> Image {
    separable_on(isa(), img, k)
}

/// [`separable`] on ISA tier `t`.
fn separable_on(t: Isa, img: &Image, k: &[f32]) -> Image {
    let (w, h) = img.dims();
    let r = k.len() / 2;
    // Horizontal pass on an edge-extended row.
    let mut tmp = Fresh::<f32>::new(w * h);
    tmp.par_chunks_mut(w.max(1)).enumerate().for_each_init(
        || Vec::with_capacity(w + 2 * r),
        |ext, (y, out)| {
            let row = &img.data()[y * w..(y + 1) * w];
            ext.clear();
            ext.extend(std::iter::repeat_n(row[0], r));
            ext.extend_from_slice(row);
            ext.extend(std::iter::repeat_n(row[w - 1], r));
            t.run(
                #[inline(always)]
                || correlate_row(ext, k, out),
            );
        },
    );
    // SAFETY: `correlate_row` wrote every sample of every row.
    let tmp = unsafe { tmp.assume_init() };
    // Vertical pass: accumulate whole rows (cache friendly), from `0 + k[0] in` (the sum a
    // zeroed row would start from).
    let mut out = Fresh::<f32>::new(w * h);
    out.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, o)| {
        t.run(
            #[inline(always)]
            || {
                let row = |j: usize| {
                    let sy =
                        (y as isize + j as isize - r as isize).clamp(0, h as isize - 1) as usize;
                    &tmp[sy * w..(sy + 1) * w]
                };
                for (a, b) in o.iter_mut().zip(row(0)) {
                    a.write(0.0 + k[0] * b);
                }
                // SAFETY: every sample of the row was just written.
                let o = unsafe { written(o) };
                for (j, &kj) in k.iter().enumerate().skip(1) {
                    o.iter_mut().zip(row(j)).for_each(|(a, b)| *a += kj * b);
                }
            },
        )
    });
    // SAFETY: every row was written whole.
    let out = unsafe { out.assume_init() };
    Image::from_vec(w, h, 1, out).expect("sizes match")
}

/// `s` as initialised samples.
///
/// # Safety
/// Every element of `s` must have been written.
#[inline(always)]
unsafe fn written(s: &mut [MaybeUninit<f32>]) -> &mut [f32] {
    // SAFETY: `MaybeUninit<f32>` has the layout of `f32`; the caller guarantees initialisation.
    unsafe { &mut *(s as *mut [MaybeUninit<f32>] as *mut [f32]) }
}

/// `out[x] = sum_j ext[x + j] k[j]`, summed in ascending `j` (tap by tap over the whole row, so
/// that the loop over `x` vectorises).
#[inline(always)]
fn correlate_row(ext: &[f32], k: &[f32], out: &mut [MaybeUninit<f32>]) {
    let n = out.len();
    for (o, &a) in out.iter_mut().zip(&ext[..n]) {
        o.write(a * k[0]);
    }
    // SAFETY: every sample was just written.
    let out = unsafe { written(out) };
    for (j, &kj) in k.iter().enumerate().skip(1) {
        for (o, &a) in out.iter_mut().zip(&ext[j..j + n]) {
            *o += a * kj;
        }
    }
}

/// Gaussian blur with standard deviation `sigma` (identity for `sigma <= 0`).
pub(crate) fn gaussian_blur(img: &Image, sigma: f32) -> Image {
    if sigma <= 0.0 {
        return img.clone();
    }
    separable(img, &gaussian_kernel(sigma))
}

/// Bilinear sample of a `w x h` plane at `(x, y)`, coordinates clamped to the image.
#[inline(always)]
pub(crate) fn bilinear(d: &[f32], w: usize, h: usize, x: f32, y: f32) -> f32 {
    let x = x.clamp(0.0, (w - 1) as f32);
    let y = y.clamp(0.0, (h - 1) as f32);
    let x0 = (x.floor() as usize).min(w.saturating_sub(2));
    let y0 = (y.floor() as usize).min(h.saturating_sub(2));
    let x1 = (x0 + 1).min(w - 1);
    let y1 = (y0 + 1).min(h - 1);
    let fx = x - x0 as f32;
    let fy = y - y0 as f32;
    let a = d[y0 * w + x0] + fx * (d[y0 * w + x1] - d[y0 * w + x0]);
    let b = d[y1 * w + x0] + fx * (d[y1 * w + x1] - d[y1 * w + x0]);
    a + fy * (b - a)
}

/// The indices `(c0, c1)` and weight `f` of [`bilinear`] along an axis of `n` samples at `c`.
#[inline(always)]
fn axis(c: f32, n: usize) -> (usize, usize, f32) {
    let c = c.clamp(0.0, (n - 1) as f32);
    let c0 = (c.floor() as usize).min(n.saturating_sub(2));
    (c0, (c0 + 1).min(n - 1), c - c0 as f32)
}

/// Keys cubic convolution weights (a = -0.5) for fractional offset `t` in [0, 1).
#[inline]
fn cubic_weights(t: f32) -> [f32; 4] {
    let a = -0.5f32;
    let w0 = ((a * (t + 1.0) - 5.0 * a) * (t + 1.0) + 8.0 * a) * (t + 1.0) - 4.0 * a;
    let w1 = ((a + 2.0) * t - (a + 3.0)) * t * t + 1.0;
    let u = 1.0 - t;
    let w2 = ((a + 2.0) * u - (a + 3.0)) * u * u + 1.0;
    [w0, w1, w2, 1.0 - w0 - w1 - w2]
}

/// Bicubic (Keys, a = -0.5) sample of a `w x h` plane at `(x, y)`, replicated border.
#[inline]
pub(crate) fn bicubic(d: &[f32], w: usize, h: usize, x: f32, y: f32) -> f32 {
    let x = x.clamp(0.0, (w - 1) as f32);
    let y = y.clamp(0.0, (h - 1) as f32);
    let xi = x.floor() as isize;
    let yi = y.floor() as isize;
    let wx = cubic_weights(x - xi as f32);
    let wy = cubic_weights(y - yi as f32);
    let mut cols = [0usize; 4];
    for (i, c) in cols.iter_mut().enumerate() {
        *c = (xi + i as isize - 1).clamp(0, w as isize - 1) as usize;
    }
    let mut acc = 0.0;
    for (j, &wyj) in wy.iter().enumerate() {
        let r = (yi + j as isize - 1).clamp(0, h as isize - 1) as usize * w;
        let row = &d[r..r + w];
        acc += wyj
            * (wx[0] * row[cols[0]]
                + wx[1] * row[cols[1]]
                + wx[2] * row[cols[2]]
                + wx[3] * row[cols[3]]);
    }
    acc
}

/// Resizes a plane to `nw x nh` by bilinear interpolation; pixel centres map as
/// `x_src = (x + 0.5) * w / nw - 0.5` (no pre-filtering: blur first when shrinking).
pub(crate) fn resize_bilinear(img: &Image, nw: usize, nh: usize) -> Image {
    resize_bilinear_on(isa(), img, nw, nh)
}

/// [`resize_bilinear`] on ISA tier `t`. An exact halving (`w = 2 nw`, `h = 2 nh`) samples at
/// `(2x + 0.5, 2y + 0.5)`: the same bilinear formula with both weights 0.5 and no clamping.
fn resize_bilinear_on(t: Isa, img: &Image, nw: usize, nh: usize) -> Image {
    let (w, h) = img.dims();
    let sx = w as f32 / nw as f32;
    let sy = h as f32 / nh as f32;
    let d = img.data();
    let mut out = Fresh::<f32>::new(nw * nh);
    let halving = w == 2 * nw && h == 2 * nh;
    // Other ratios: per-column indices and weights of `bilinear`, computed once.
    let cols: Vec<(usize, usize, f32)> = if halving {
        Vec::new()
    } else {
        (0..nw)
            .map(|x| axis((x as f32 + 0.5) * sx - 0.5, w))
            .collect()
    };
    out.par_chunks_mut(nw).enumerate().for_each(|(y, row)| {
        t.run(
            #[inline(always)]
            || {
                if halving {
                    let r0 = &d[2 * y * w..][..w];
                    let r1 = &d[(2 * y + 1) * w..][..w];
                    for (x, o) in row.iter_mut().enumerate() {
                        let (x0, x1) = (2 * x, 2 * x + 1);
                        let a = r0[x0] + 0.5 * (r0[x1] - r0[x0]);
                        let b = r1[x0] + 0.5 * (r1[x1] - r1[x0]);
                        o.write(a + 0.5 * (b - a));
                    }
                } else {
                    let (y0, y1, fy) = axis((y as f32 + 0.5) * sy - 0.5, h);
                    let (r0, r1) = (&d[y0 * w..][..w], &d[y1 * w..][..w]);
                    for (o, &(x0, x1, fx)) in row.iter_mut().zip(&cols) {
                        let a = r0[x0] + fx * (r0[x1] - r0[x0]);
                        let b = r1[x0] + fx * (r1[x1] - r1[x0]);
                        o.write(a + fy * (b - a));
                    }
                }
            },
        )
    });
    // SAFETY: every sample of every row was written.
    let out = unsafe { out.assume_init() };
    Image::from_vec(nw, nh, 1, out).expect("sizes match")
}

/// Size of the next coarser level for `ratio` in (0, 1).
pub(crate) fn level_size(w: usize, h: usize, ratio: f32) -> (usize, usize) {
    (
        ((w as f32 * ratio).round() as usize).max(1),
        ((h as f32 * ratio).round() as usize).max(1),
    )
}

/// Gaussian pyramid: level 0 is `img`; each next level is blurred with
/// `sigma = 1 / sqrt(2 ratio)` (anti-aliasing) and resized by `ratio`.
/// Stops after `levels` levels or when the short side would drop below `min_side`.
pub(crate) fn pyramid(img: &Image, ratio: f32, levels: usize, min_side: usize) -> Vec<Image> {
    pyramid_owned(img.clone(), ratio, levels, min_side)
}

/// [`pyramid`] whose level 0 is `img` itself (not a copy).
pub(crate) fn pyramid_owned(img: Image, ratio: f32, levels: usize, min_side: usize) -> Vec<Image> {
    let mut out = vec![img];
    let sigma = 1.0 / (2.0 * ratio).sqrt();
    while out.len() < levels {
        let last = out.last().expect("non-empty");
        let (nw, nh) = level_size(last.width(), last.height(), ratio);
        if nw.min(nh) < min_side {
            break;
        }
        let next = resize_bilinear(&gaussian_blur(last, sigma), nw, nh);
        out.push(next);
    }
    out
}

/// Resizes a flow `(u, v)` to `nw x nh`, scaling the vectors by the size ratio.
pub(crate) fn resize_flow(u: &Image, v: &Image, nw: usize, nh: usize) -> (Image, Image) {
    let sx = nw as f32 / u.width() as f32;
    let sy = nh as f32 / u.height() as f32;
    let mut nu = resize_bilinear(u, nw, nh);
    let mut nv = resize_bilinear(v, nw, nh);
    nu.data_mut().par_iter_mut().for_each(|a| *a *= sx);
    nv.data_mut().par_iter_mut().for_each(|a| *a *= sy);
    (nu, nv)
}

/// `img` sampled at `(x + u, y + v)` (bicubic when `cubic`, else bilinear) and a mask that is
/// `false` where the sample point falls outside the image.
pub(crate) fn warp_plane(img: &Image, u: &Image, v: &Image, cubic: bool) -> (Image, Vec<bool>) {
    let (w, h) = img.dims();
    let d = img.data();
    let t = isa();
    let mut out = vec![0.0f32; w * h];
    let mut inside = vec![true; w * h];
    out.par_chunks_mut(w)
        .zip(inside.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (orow, mrow))| {
            let ur = &u.data()[y * w..(y + 1) * w];
            let vr = &v.data()[y * w..(y + 1) * w];
            t.run(
                #[inline(always)]
                || {
                    for x in 0..w {
                        let xs = x as f32 + ur[x];
                        let ys = y as f32 + vr[x];
                        mrow[x] =
                            xs >= 0.0 && xs <= (w - 1) as f32 && ys >= 0.0 && ys <= (h - 1) as f32;
                        orow[x] = if cubic {
                            bicubic(d, w, h, xs, ys)
                        } else {
                            bilinear(d, w, h, xs, ys)
                        };
                    }
                },
            )
        });
    (Image::from_vec(w, h, 1, out).expect("sizes match"), inside)
}

/// Derivatives `(d/dx, d/dy)` with the 5-point central stencil `[1, -8, 0, 8, -1] / 12`
/// (replicated border).
pub(crate) fn gradient(img: &Image) -> (Image, Image) {
    gradient_on(isa(), img)
}

/// [`gradient`] on ISA tier `t`: columns `2..w-2` without index clamping, the border columns
/// clamped; the same expression everywhere.
fn gradient_on(t: Isa, img: &Image) -> (Image, Image) {
    let (w, h) = img.dims();
    let d = img.data();
    let mut gx = Fresh::<f32>::new(w * h);
    let mut gy = Fresh::<f32>::new(w * h);
    gx.par_chunks_mut(w)
        .zip(gy.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (rx, ry))| {
            t.run(
                #[inline(always)]
                || gradient_row(d, w, h, y, rx, ry),
            )
        });
    // SAFETY: `gradient_row` wrote every sample of both rows.
    let (gx, gy) = unsafe { (gx.assume_init(), gy.assume_init()) };
    (
        Image::from_vec(w, h, 1, gx).expect("sizes match"),
        Image::from_vec(w, h, 1, gy).expect("sizes match"),
    )
}

/// Row `y` of [`gradient`].
#[inline(always)]
fn gradient_row(
    d: &[f32],
    w: usize,
    h: usize,
    y: usize,
    rx: &mut [MaybeUninit<f32>],
    ry: &mut [MaybeUninit<f32>],
) {
    let c = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
    let yi = y as isize;
    let rm2 = &d[c(yi - 2, h) * w..][..w];
    let rm1 = &d[c(yi - 1, h) * w..][..w];
    let rp1 = &d[c(yi + 1, h) * w..][..w];
    let rp2 = &d[c(yi + 2, h) * w..][..w];
    let row = &d[y * w..(y + 1) * w];
    for x in 0..w {
        ry[x].write((rm2[x] - 8.0 * rm1[x] + 8.0 * rp1[x] - rp2[x]) / 12.0);
    }
    let clamped = |x: usize| {
        let xi = x as isize;
        (row[c(xi - 2, w)] - 8.0 * row[c(xi - 1, w)] + 8.0 * row[c(xi + 1, w)] - row[c(xi + 2, w)])
            / 12.0
    };
    if w < 5 {
        for (x, o) in rx.iter_mut().enumerate() {
            o.write(clamped(x));
        }
        return;
    }
    for x in [0, 1, w - 2, w - 1] {
        rx[x].write(clamped(x));
    }
    let n = w - 4;
    let (a, b, e, f) = (&row[..n], &row[1..n + 1], &row[3..n + 3], &row[4..n + 4]);
    for (k, o) in rx[2..w - 2].iter_mut().enumerate() {
        o.write((a[k] - 8.0 * b[k] + 8.0 * e[k] - f[k]) / 12.0);
    }
}

/// Median of each `(2r+1)^2` window of a plane (window clipped at the border).
pub(crate) fn median_filter(img: &Image, r: usize) -> Image {
    let (w, h) = img.dims();
    let d = img.data();
    let mut out = vec![0.0f32; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        let mut buf = Vec::with_capacity((2 * r + 1) * (2 * r + 1));
        let y0 = y.saturating_sub(r);
        let y1 = (y + r).min(h - 1);
        for (x, o) in row.iter_mut().enumerate() {
            buf.clear();
            let x0 = x.saturating_sub(r);
            let x1 = (x + r).min(w - 1);
            for yy in y0..=y1 {
                buf.extend_from_slice(&d[yy * w + x0..=yy * w + x1]);
            }
            let m = buf.len() / 2;
            let (_, med, _) = buf.select_nth_unstable_by(m, |a, b| a.total_cmp(b));
            *o = *med;
        }
    });
    Image::from_vec(w, h, 1, out).expect("sizes match")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bicubic_and_bilinear_reproduce_linear_ramps() {
        let img = Image::from_fn(9, 7, 1, |x, y, _| 2.0 * x as f32 - 0.5 * y as f32);
        for &(x, y) in &[(2.3f32, 3.7f32), (4.5, 1.25), (5.9, 4.1)] {
            let e = 2.0 * x - 0.5 * y;
            assert!((bilinear(img.data(), 9, 7, x, y) - e).abs() < 1e-4);
            assert!((bicubic(img.data(), 9, 7, x, y) - e).abs() < 1e-4);
        }
    }

    #[test]
    fn gradient_of_cubic_is_exact_inside() {
        let img = Image::from_fn(12, 10, 1, |x, y, _| {
            let (x, y) = (x as f32, y as f32);
            0.01 * x * x * x + 0.5 * y * y
        });
        let (gx, gy) = gradient(&img);
        let (x, y) = (5usize, 4usize);
        assert!((gx.get(x, y, 0) - 0.03 * 25.0).abs() < 1e-3);
        assert!((gy.get(x, y, 0) - 4.0).abs() < 1e-3);
    }

    /// The plain loops the fast passes replaced (clamped indices everywhere, one sum per sample).
    mod reference {
        use super::super::bilinear;
        use crate::kernels::Image;

        pub fn separable(img: &Image, k: &[f32]) -> Vec<f32> {
            let (w, h) = img.dims();
            let r = k.len() / 2;
            let mut tmp = vec![0.0f32; w * h];
            for y in 0..h {
                let row = &img.data()[y * w..(y + 1) * w];
                let mut ext = Vec::new();
                ext.extend(std::iter::repeat_n(row[0], r));
                ext.extend_from_slice(row);
                ext.extend(std::iter::repeat_n(row[w - 1], r));
                for x in 0..w {
                    tmp[y * w + x] = ext[x..x + k.len()].iter().zip(k).map(|(a, b)| a * b).sum();
                }
            }
            let mut out = vec![0.0f32; w * h];
            for y in 0..h {
                for (j, &kj) in k.iter().enumerate() {
                    let sy =
                        (y as isize + j as isize - r as isize).clamp(0, h as isize - 1) as usize;
                    for x in 0..w {
                        out[y * w + x] += kj * tmp[sy * w + x];
                    }
                }
            }
            out
        }

        pub fn resize(img: &Image, nw: usize, nh: usize) -> Vec<f32> {
            let (w, h) = img.dims();
            let (sx, sy) = (w as f32 / nw as f32, h as f32 / nh as f32);
            let mut out = Vec::new();
            for y in 0..nh {
                for x in 0..nw {
                    let (xs, ys) = ((x as f32 + 0.5) * sx - 0.5, (y as f32 + 0.5) * sy - 0.5);
                    out.push(bilinear(img.data(), w, h, xs, ys));
                }
            }
            out
        }

        pub fn gradient(img: &Image) -> (Vec<f32>, Vec<f32>) {
            let (w, h) = img.dims();
            let d = img.data();
            let c = |i: isize, n: usize| i.clamp(0, n as isize - 1) as usize;
            let (mut gx, mut gy) = (vec![0.0f32; w * h], vec![0.0f32; w * h]);
            for y in 0..h {
                let yi = y as isize;
                for x in 0..w {
                    let xi = x as isize;
                    let at = |xx: usize, yy: usize| d[yy * w + xx];
                    gx[y * w + x] = (at(c(xi - 2, w), y) - 8.0 * at(c(xi - 1, w), y)
                        + 8.0 * at(c(xi + 1, w), y)
                        - at(c(xi + 2, w), y))
                        / 12.0;
                    gy[y * w + x] = (at(x, c(yi - 2, h)) - 8.0 * at(x, c(yi - 1, h))
                        + 8.0 * at(x, c(yi + 1, h))
                        - at(x, c(yi + 2, h)))
                        / 12.0;
                }
            }
            (gx, gy)
        }
    }

    fn noise(w: usize, h: usize, seed: u64) -> Image {
        let mut s = seed;
        Image::from_fn(w, h, 1, |_, _, _| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 255.0
        })
    }

    /// The vectorised passes give the plain loops' results bit for bit, on every ISA tier, for
    /// odd, even, tiny and 1-pixel sizes (exact halvings and not).
    #[test]
    fn fast_passes_match_the_plain_loops_bit_for_bit() {
        let sizes = [
            (1usize, 1usize),
            (2, 2),
            (3, 1),
            (4, 4),
            (5, 3),
            (7, 9),
            (16, 10),
            (33, 21),
            (64, 48),
        ];
        for (i, &(w, h)) in sizes.iter().enumerate() {
            let img = noise(w, h, i as u64 + 1);
            for t in crate::kernels::cpu::available() {
                for sigma in [0.7f32, 1.0, 1.6] {
                    let k = gaussian_kernel(sigma);
                    assert_eq!(
                        separable_on(t, &img, &k).data(),
                        &reference::separable(&img, &k)[..],
                        "{t:?} {w}x{h} sigma {sigma}"
                    );
                }
                let (nw, nh) = level_size(w, h, 0.5);
                for (a, b) in [(nw, nh), (w.div_ceil(3), h.div_ceil(2)), (2 * w + 1, h + 1)] {
                    assert_eq!(
                        resize_bilinear_on(t, &img, a, b).data(),
                        &reference::resize(&img, a, b)[..],
                        "{t:?} {w}x{h} -> {a}x{b}"
                    );
                }
                let (gx, gy) = gradient_on(t, &img);
                let (rx, ry) = reference::gradient(&img);
                assert_eq!(gx.data(), &rx[..], "{t:?} {w}x{h} d/dx");
                assert_eq!(gy.data(), &ry[..], "{t:?} {w}x{h} d/dy");
            }
        }
    }

    #[test]
    fn blur_preserves_constants_and_median_removes_outlier() {
        let img = Image::filled(8, 6, 1, 3.0);
        assert!(
            gaussian_blur(&img, 1.5)
                .data()
                .iter()
                .all(|v| (v - 3.0).abs() < 1e-5)
        );
        let mut img = Image::filled(8, 6, 1, 1.0);
        img.set(3, 3, 0, 100.0);
        assert_eq!(median_filter(&img, 2).get(3, 3, 0), 1.0);
    }
}
