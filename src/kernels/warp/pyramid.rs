//! Gaussian and Laplacian pyramids (OpenCV's `pyrDown` / `pyrUp` conventions).
//!
//! * [`pyr_down`]: blur with the separable 5-tap binomial kernel `[1 4 6 4 1] / 16` (per axis),
//!   then keep the even samples: `dst(x) = sum_k w_k src(2x + k - 2)`, `k = 0..4`, with
//!   `BORDER_REFLECT_101` (`dcb|abcd|cba`). Output size `(ceil(w / 2), ceil(h / 2))`, i.e.
//!   `(w + 1) / 2`, as `cv2.pyrDown`'s default; any size `>= 1` works (1 stays 1).
//! * [`pyr_up`]: insert zeros between samples (`u(2x) = src(x)`, `u(2x + 1) = 0`, length `2w`),
//!   blur with `2 * [1 4 6 4 1] / 16` per axis with `BORDER_REFLECT_101` on the upsampled grid.
//!   Per axis that is `dst(2x) = (src(x-1) + 6 src(x) + src(x+1)) / 8`,
//!   `dst(2x+1) = (src(x) + src(x+1)) / 2`, and at the right end `dst(2w-2) = (src(w-2) +
//!   7 src(w-1)) / 8`, `dst(2w-1) = src(w-1)` — exactly `cv2.pyrUp`.
//! * Laplacian pyramid: `L_i = G_i - pyr_up(G_{i+1}, size(G_i))`, top level `L_{n-1} = G_{n-1}`;
//!   [`reconstruct_laplacian`] inverts it exactly (up to f32 rounding).
//!
//! Channels are filtered independently. Coordinates follow [`Image`]: sample `x` of level `i + 1`
//! sits at `2x` of level `i` (pixel centres, origin at the top-left pixel centre).

use rayon::prelude::*;

use crate::kernels::cpu;
use crate::kernels::range::Range;
use crate::kernels::{Image, Image8, KernelError};

/// Largest `levels` accepted by the pyramid builders.
pub const MAX_LEVELS: usize = 32;
/// Accepted number of pyramid `levels` (and of levels given back to a reconstruction).
pub const LEVELS: Range = Range::int(1, MAX_LEVELS as i64);

/// `BORDER_REFLECT_101` index for `i` on an axis of length `n >= 1`.
#[inline]
fn reflect101(i: isize, n: usize) -> usize {
    let ni = n as isize;
    if (0..ni).contains(&i) {
        return i as usize;
    }
    if n == 1 {
        return 0;
    }
    let period = 2 * (ni - 1);
    let m = i.rem_euclid(period);
    (if m < ni { m } else { period - m }) as usize
}

/// Output `x` of a halved row read through reflect-101 (borders and tiny rows).
#[inline]
fn down_sample(row: &[f32], cn: usize, x: usize, o: &mut [f32]) {
    let w = row.len() / cn;
    let c = 2 * x as isize;
    let idx: [usize; 5] = std::array::from_fn(|k| reflect101(c + k as isize - 2, w) * cn);
    for (ch, v) in o.iter_mut().enumerate() {
        *v = row[idx[0] + ch]
            + row[idx[4] + ch]
            + 4.0 * (row[idx[1] + ch] + row[idx[3] + ch])
            + 6.0 * row[idx[2] + ch];
    }
}

/// Interior outputs `x = 1 .. end` (those reading `2x - 2 ..= 2x + 2` without folding).
fn down_interior<const CN: usize>(row: &[f32], out: &mut [f32], end: usize) {
    let windows = row.windows(5 * CN).step_by(2 * CN);
    for (o, s) in out[CN..end * CN].chunks_exact_mut(CN).zip(windows) {
        for ch in 0..CN {
            o[ch] =
                s[ch] + s[4 * CN + ch] + 4.0 * (s[CN + ch] + s[3 * CN + ch]) + 6.0 * s[2 * CN + ch];
        }
    }
}

/// Halves one row (`cn` interleaved channels): `out[x] = sum_k w_k row[2x + k - 2]`, unnormalised
/// weights `[1 4 6 4 1]`.
fn down_row(row: &[f32], cn: usize, out: &mut [f32]) {
    let w = row.len() / cn;
    let dw = out.len() / cn;
    // Outputs 1 .. end need no folding: 2x + 2 <= w - 1.
    let end = if w >= 5 { (w - 3) / 2 + 1 } else { 1 };
    match cn {
        1 => down_interior::<1>(row, out, end),
        2 => down_interior::<2>(row, out, end),
        3 => down_interior::<3>(row, out, end),
        4 => down_interior::<4>(row, out, end),
        _ => {
            for x in 1..end {
                down_sample(row, cn, x, &mut out[x * cn..(x + 1) * cn]);
            }
        }
    }
    for x in std::iter::once(0).chain(end.max(1)..dw) {
        down_sample(row, cn, x, &mut out[x * cn..(x + 1) * cn]);
    }
}

/// One level down: blur with `[1 4 6 4 1] / 16` per axis (reflect-101 borders) and keep the even
/// rows and columns. Output `(w + 1) / 2` by `(h + 1) / 2`; matches `cv2.pyrDown` (float input,
/// default size). An empty image gives an empty image.
pub fn pyr_down(img: &Image) -> Image {
    let (w, h, cn) = (img.width(), img.height(), img.channels());
    let (dw, dh) = (w.div_ceil(2), h.div_ceil(2));
    let mut out = Image::zeros(dw, dh, cn);
    if w == 0 || h == 0 {
        return out;
    }
    let src = img.data();
    // Dst row y reads the horizontally halved source rows 2y-2 ..= 2y+2 (reflect-101).
    banded::<5, f32, f32>(
        out.data_mut(),
        dw * cn,
        |y| std::array::from_fn::<usize, 5, _>(|k| reflect101(2 * y as isize + k as isize - 2, h)),
        |r, o| down_row(&src[r * w * cn..(r + 1) * w * cn], cn, o),
        |_, [r0, r1, r2, r3, r4], o| {
            let it = o.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3).zip(r4);
            for (((((v, a), b), c), d), e) in it {
                *v = (a + e + 4.0 * (b + d) + 6.0 * c) * (1.0 / 256.0);
            }
        },
    );
    out
}

/// Two-pass separable driver: output rows go in bands; for each band the horizontal pass
/// `hrow(src_row, out)` runs over the source-row range its rows read (`taps(y)`), into a
/// per-worker scratch of cache size, then `vert(y, rows, out_row)` combines them.
fn banded<const K: usize, O: Send, B: Copy + Default + Send>(
    out: &mut [O],
    rs: usize,
    taps: impl Fn(usize) -> [usize; K] + Sync,
    hrow: impl Fn(usize, &mut [B]) + Sync,
    vert: impl Fn(usize, [&[B]; K], &mut [O]) + Sync,
) {
    const BAND: usize = 16;
    if rs == 0 {
        return;
    }
    out.par_chunks_mut(rs * BAND)
        .enumerate()
        .for_each_init(Vec::<B>::new, |buf, (band, chunk)| {
            let y0 = band * BAND;
            let rows = chunk.len() / rs;
            let all: Vec<[usize; K]> = (y0..y0 + rows).map(&taps).collect();
            let lo = all.iter().flatten().copied().min().expect("band has rows");
            let hi = all.iter().flatten().copied().max().expect("band has rows");
            let n = hi - lo + 1;
            if buf.len() < n * rs {
                buf.resize(n * rs, B::default());
            }
            for (k, b) in buf[..n * rs].chunks_exact_mut(rs).enumerate() {
                hrow(lo + k, b);
            }
            for ((y, t), o) in (y0..).zip(&all).zip(chunk.chunks_exact_mut(rs)) {
                let r = t.map(|i| &buf[(i - lo) * rs..(i - lo + 1) * rs]);
                vert(y, r, o);
            }
        });
}

/// Output `x` of an expanded row (times 8), any position.
#[inline]
fn up_sample(row: &[f32], cn: usize, x: usize, o: &mut [f32]) {
    let w = row.len() / cn;
    let x = x.min(2 * w - 1);
    let s = x / 2;
    // On the upsampled grid u(2s +- 2) are src(s +- 1); reflect-101 there gives u(-2) = u(2)
    // (= src(1), or src(0) when w = 1) and u(2w) = u(2w - 2) = src(w - 1).
    let l = reflect101(s as isize - 1, w) * cn;
    let c = s * cn;
    let r = if s + 1 < w { c + cn } else { c };
    if x.is_multiple_of(2) {
        for (ch, v) in o.iter_mut().enumerate() {
            *v = row[l + ch] + 6.0 * row[c + ch] + row[r + ch];
        }
    } else {
        for (ch, v) in o.iter_mut().enumerate() {
            *v = 4.0 * (row[c + ch] + row[r + ch]);
        }
    }
}

/// Interior output pairs `2s, 2s + 1` for `s = 1 ..= w - 2`.
fn up_interior<const CN: usize>(row: &[f32], out: &mut [f32]) {
    let w = row.len() / CN;
    let it = out[2 * CN..2 * (w - 1) * CN]
        .chunks_exact_mut(2 * CN)
        .zip(row.windows(3 * CN).step_by(CN));
    for (o, s) in it {
        for ch in 0..CN {
            o[ch] = s[ch] + 6.0 * s[CN + ch] + s[2 * CN + ch];
            o[CN + ch] = 4.0 * (s[CN + ch] + s[2 * CN + ch]);
        }
    }
}

/// Expands one row of `w` pixels to `out.len() / cn` pixels, weights times 8 (see the module
/// docs). Samples past `2w` repeat sample `2w - 1`.
fn up_row(row: &[f32], cn: usize, out: &mut [f32]) {
    let w = row.len() / cn;
    let dw = out.len() / cn;
    // The interior pairs end at 2(w - 1) - 1; the rest goes through `up_sample`.
    let fast = w >= 3 && dw >= 2 * (w - 1);
    let done = if fast {
        match cn {
            1 => up_interior::<1>(row, out),
            2 => up_interior::<2>(row, out),
            3 => up_interior::<3>(row, out),
            4 => up_interior::<4>(row, out),
            _ => {
                for x in 2..2 * (w - 1) {
                    up_sample(row, cn, x, &mut out[x * cn..(x + 1) * cn]);
                }
            }
        }
        2..2 * (w - 1)
    } else {
        0..0
    };
    for x in (0..dw).filter(|x| !done.contains(x)) {
        up_sample(row, cn, x, &mut out[x * cn..(x + 1) * cn]);
    }
}

/// One level up to a `width x height` image: zero insertion then `2 * [1 4 6 4 1] / 16` per axis
/// with reflect-101 borders on the upsampled `2w x 2h` grid (see the module docs).
///
/// Matches `cv2.pyrUp(img, dstsize=(width, height))` for `width` in `{2w - 1, 2w, 2w + 1}` and
/// `height` in `{2h - 1, 2h, 2h + 1}`: smaller sizes crop the `2w x 2h` result; as in OpenCV,
/// columns past `2w` repeat column `2w - 1` while rows past `2h` repeat row `2h - 2`. Any size
/// is accepted; an empty input or output gives zeros.
pub fn pyr_up(img: &Image, width: usize, height: usize) -> Image {
    let (w, h, cn) = (img.width(), img.height(), img.channels());
    let mut out = Image::zeros(width, height, cn);
    if w == 0 || h == 0 || width == 0 || height == 0 {
        return out;
    }
    let src = img.data();
    // Rows past 2h mirror to 2h - 2 (cv2's rule for an odd `2h + 1` height).
    let fold = |y: usize| if y >= 2 * h { 2 * h - 2 } else { y };
    banded::<3, f32, f32>(
        out.data_mut(),
        width * cn,
        |y| {
            let s = fold(y) / 2;
            let r = if s + 1 < h { s + 1 } else { s };
            [reflect101(s as isize - 1, h), s, r]
        },
        |r, o| up_row(&src[r * w * cn..(r + 1) * w * cn], cn, o),
        |y, [r0, r1, r2], o| {
            if fold(y).is_multiple_of(2) {
                for (((v, a), b), c) in o.iter_mut().zip(r0).zip(r1).zip(r2) {
                    *v = (a + 6.0 * b + c) * (1.0 / 64.0);
                }
            } else {
                for ((v, b), c) in o.iter_mut().zip(r1).zip(r2) {
                    *v = (b + c) * (4.0 / 64.0);
                }
            }
        },
    );
    out
}

fn check_levels(levels: usize) -> Result<(), KernelError> {
    LEVELS.check("levels", levels).map(|_| ())
}

/// Gaussian pyramid `[G_0 = img, G_1 = pyr_down(G_0), ..]` with `levels` images in total
/// (`1 ..= 32`). Sizes follow `(w + 1) / 2`; once a level is 1 x 1 further levels stay 1 x 1.
pub fn gaussian_pyramid(img: &Image, levels: usize) -> Result<Vec<Image>, KernelError> {
    check_levels(levels)?;
    if img.width() == 0 || img.height() == 0 {
        return Err(KernelError::invalid("image", "must not be empty"));
    }
    let mut out = Vec::with_capacity(levels);
    out.push(img.clone());
    for i in 1..levels {
        let next = pyr_down(&out[i - 1]);
        out.push(next);
    }
    Ok(out)
}

/// [`pyr_down`] of an 8-bit image in integers, as `cv2.pyrDown` on `u8`: the 5 x 5 sum with
/// weights `[1 4 6 4 1]` per axis (reflect-101 borders), then `(sum + 128) >> 8`. The float path
/// rounded to 8 bits gives the same bytes except where the sum is exactly halfway
/// (`sum % 256 == 128`), where the float rounding may go down by one.
pub fn pyr_down8(img: &Image8) -> Image8 {
    let ((w, h), cn) = (img.dims(), img.channels());
    let (dw, dh) = (w.div_ceil(2), h.div_ceil(2));
    let mut out = vec![0u8; dw * dh * cn];
    if w == 0 || h == 0 {
        return Image8::from_vec(dw, dh, cn, out).expect("dimensions");
    }
    let src = img.data();
    let isa = cpu::isa();
    banded::<5, u8, u16>(
        &mut out,
        dw * cn,
        |y| std::array::from_fn::<usize, 5, _>(|k| reflect101(2 * y as isize + k as isize - 2, h)),
        |r, o: &mut [u16]| {
            isa.run(
                #[inline(always)]
                || down_row8(&src[r * w * cn..(r + 1) * w * cn], cn, o),
            )
        },
        |_, [r0, r1, r2, r3, r4], o: &mut [u8]| {
            isa.run(
                #[inline(always)]
                || {
                    let it = o.iter_mut().zip(r0).zip(r1).zip(r2).zip(r3).zip(r4);
                    for (((((v, &a), &b), &c), &d), &e) in it {
                        let (a, b, c, d, e) = (
                            u32::from(a),
                            u32::from(b),
                            u32::from(c),
                            u32::from(d),
                            u32::from(e),
                        );
                        *v = ((a + e + 4 * (b + d) + 6 * c + 128) >> 8) as u8;
                    }
                },
            )
        },
    );
    Image8::from_vec(dw, dh, cn, out).expect("dimensions")
}

/// [`down_row`] of bytes into `u16` sums (at most `16 * 255`).
#[inline(always)]
fn down_row8(row: &[u8], cn: usize, out: &mut [u16]) {
    let w = row.len() / cn;
    let dw = out.len() / cn;
    let end = if w >= 5 { (w - 3) / 2 + 1 } else { 1 };
    #[inline(always)]
    fn interior<const CN: usize>(row: &[u8], out: &mut [u16], end: usize) {
        // Output x reads 2x - 2 ..= 2x + 2; x = 1 .. end needs no folding.
        for (x, o) in out[CN..end * CN].chunks_exact_mut(CN).enumerate() {
            let s = &row[2 * x * CN..2 * x * CN + 5 * CN];
            for ch in 0..CN {
                let t = |k: usize| u16::from(s[k * CN + ch]);
                o[ch] = t(0) + t(4) + 4 * (t(1) + t(3)) + 6 * t(2);
            }
        }
    }
    match cn {
        1 => interior::<1>(row, out, end),
        3 => interior::<3>(row, out, end),
        4 => interior::<4>(row, out, end),
        _ => {
            for x in 1..end {
                down_sample8(row, cn, x, &mut out[x * cn..(x + 1) * cn]);
            }
        }
    }
    for x in std::iter::once(0).chain(end.max(1)..dw) {
        down_sample8(row, cn, x, &mut out[x * cn..(x + 1) * cn]);
    }
}

/// [`down_sample`] of bytes.
#[inline(always)]
fn down_sample8(row: &[u8], cn: usize, x: usize, o: &mut [u16]) {
    let w = row.len() / cn;
    let c = 2 * x as isize;
    let idx: [usize; 5] = std::array::from_fn(|k| reflect101(c + k as isize - 2, w) * cn);
    for (ch, v) in o.iter_mut().enumerate() {
        let t = |k: usize| u16::from(row[idx[k] + ch]);
        *v = t(0) + t(4) + 4 * (t(1) + t(3)) + 6 * t(2);
    }
}

/// [`gaussian_pyramid`] of an 8-bit image with [`pyr_down8`] levels (level 0 is `img` itself).
pub fn gaussian_pyramid8(img: Image8, levels: usize) -> Result<Vec<Image8>, KernelError> {
    check_levels(levels)?;
    if img.width() == 0 || img.height() == 0 {
        return Err(KernelError::invalid("image", "must not be empty"));
    }
    let mut out = Vec::with_capacity(levels);
    out.push(img);
    for i in 1..levels {
        let next = pyr_down8(&out[i - 1]);
        out.push(next);
    }
    Ok(out)
}

/// Laplacian pyramid with `levels` images (`1 ..= 32`): `L_i = G_i - pyr_up(G_{i+1}, size(G_i))`
/// for `i < levels - 1`, and the coarsest Gaussian level `L_{levels-1} = G_{levels-1}` on top.
pub fn laplacian_pyramid(img: &Image, levels: usize) -> Result<Vec<Image>, KernelError> {
    let mut g = gaussian_pyramid(img, levels)?;
    for i in 0..levels - 1 {
        let (w, h) = (g[i].width(), g[i].height());
        let up = pyr_up(&g[i + 1], w, h);
        for (a, b) in g[i].data_mut().iter_mut().zip(up.data()) {
            *a -= b;
        }
    }
    Ok(g)
}

/// Inverts [`laplacian_pyramid`]: from the top `G = L_{n-1}`, then `G = L_i + pyr_up(G,
/// size(L_i))` down to level 0. Levels must have equal channels and sizes
/// `size(L_{i+1}) = ((w_i + 1) / 2, (h_i + 1) / 2)`.
pub fn reconstruct_laplacian(levels: &[Image]) -> Result<Image, KernelError> {
    let Some(top) = levels.last() else {
        return Err(KernelError::invalid("levels", "needs at least one level"));
    };
    for (i, pair) in levels.windows(2).enumerate() {
        let (a, b) = (&pair[0], &pair[1]);
        if a.channels() != b.channels()
            || b.width() != a.width().div_ceil(2)
            || b.height() != a.height().div_ceil(2)
        {
            return Err(KernelError::invalid(
                "levels",
                format!(
                    "level {} is {}x{}x{} but level {i} ({}x{}x{}) needs {}x{}x{}",
                    i + 1,
                    b.width(),
                    b.height(),
                    b.channels(),
                    a.width(),
                    a.height(),
                    a.channels(),
                    a.width().div_ceil(2),
                    a.height().div_ceil(2),
                    a.channels()
                ),
            ));
        }
    }
    let mut g = top.clone();
    for l in levels.iter().rev().skip(1) {
        let mut up = pyr_up(&g, l.width(), l.height());
        for (a, b) in up.data_mut().iter_mut().zip(l.data()) {
            *a += b;
        }
        g = up;
    }
    Ok(g)
}

/// Slow, obviously-right references (direct sums with explicit border folding).
/// Estimated peak memory (bytes) of [`gaussian_pyramid`] / [`laplacian_pyramid`] /
/// [`reconstruct_laplacian`] with `levels` levels on a `width x height` image of `channels`
/// channels: the levels (at most 4/3 of the base image, f32), twice (the Gaussian levels beside
/// the Laplacian ones), and one upsampled level of scratch.
pub fn peak_bytes(width: usize, height: usize, channels: usize, levels: usize) -> u64 {
    let base = (width as u64)
        .saturating_mul(height as u64)
        .saturating_mul(channels.max(1) as u64)
        .saturating_mul(4);
    // Sum over levels of 4^-l, at most 4/3.
    let levels = levels.clamp(1, MAX_LEVELS) as u32;
    let sum = (0..levels).fold(0.0f64, |a, l| a + 0.25f64.powi(l as i32));
    ((base as f64) * (2.0 * sum + 1.0)).ceil() as u64
}

#[cfg(test)]
pub(crate) mod reference {
    use super::reflect101;
    use crate::kernels::Image;

    const K: [f32; 5] = [1.0, 4.0, 6.0, 4.0, 1.0];

    /// `pyr_down` by the 2-D sum over the 5 x 5 binomial window.
    pub fn pyr_down(img: &Image) -> Image {
        let (w, h, cn) = (img.width(), img.height(), img.channels());
        Image::from_fn(w.div_ceil(2), h.div_ceil(2), cn, |x, y, c| {
            let mut s = 0.0f64;
            for (j, ky) in K.iter().enumerate() {
                for (i, kx) in K.iter().enumerate() {
                    let sx = reflect101(2 * x as isize + i as isize - 2, w);
                    let sy = reflect101(2 * y as isize + j as isize - 2, h);
                    s += (ky * kx) as f64 * img.get(sx, sy, c) as f64;
                }
            }
            (s / 256.0) as f32
        })
    }

    /// `pyr_up` by explicit zero insertion on the `2w x 2h` grid and a 5 x 5 convolution with
    /// reflect-101 borders on that grid, then crop / repeat to `width x height`.
    pub fn pyr_up(img: &Image, width: usize, height: usize) -> Image {
        let (w, h, cn) = (img.width(), img.height(), img.channels());
        let (uw, uh) = (2 * w, 2 * h);
        let u = |x: usize, y: usize, c: usize| {
            if x.is_multiple_of(2) && y.is_multiple_of(2) {
                img.get(x / 2, y / 2, c) as f64
            } else {
                0.0
            }
        };
        Image::from_fn(width, height, cn, |x, y, c| {
            let (x, y) = (x.min(uw - 1), if y >= uh { uh - 2 } else { y });
            let mut s = 0.0f64;
            for (j, ky) in K.iter().enumerate() {
                for (i, kx) in K.iter().enumerate() {
                    let ux = reflect101(x as isize + i as isize - 2, uw);
                    let uy = reflect101(y as isize + j as isize - 2, uh);
                    s += (ky * kx) as f64 * u(ux, uy, c);
                }
            }
            (s * 4.0 / 256.0) as f32
        })
    }
}

#[cfg(test)]
mod tests {
    use crate::kernels::image8::unit_to_byte;

    /// cv2.pyrDown on u8, pixel by pixel: the 5 x 5 integer sum over reflect-101 indices.
    fn pyr_down8_reference(img: &Image8) -> Image8 {
        let ((w, h), cn) = (img.dims(), img.channels());
        let (dw, dh) = (w.div_ceil(2), h.div_ceil(2));
        let k = [1u32, 4, 6, 4, 1];
        let mut out = vec![0u8; dw * dh * cn];
        for y in 0..dh {
            for x in 0..dw {
                for c in 0..cn {
                    let mut s = 0;
                    for (j, kj) in k.iter().enumerate() {
                        for (i, ki) in k.iter().enumerate() {
                            let sy = reflect101(2 * y as isize + j as isize - 2, h);
                            let sx = reflect101(2 * x as isize + i as isize - 2, w);
                            s += kj * ki * u32::from(img.data()[(sy * w + sx) * cn + c]);
                        }
                    }
                    out[(y * dw + x) * cn + c] = ((s + 128) >> 8) as u8;
                }
            }
        }
        Image8::from_vec(dw, dh, cn, out).unwrap()
    }

    #[test]
    fn pyr_down8_is_opencv_u8_and_the_float_path_but_for_ties() {
        let mut x = 5u32;
        for (w, h, cn) in [
            (1, 1, 1),
            (2, 3, 3),
            (5, 5, 1),
            (6, 9, 4),
            (37, 23, 3),
            (128, 65, 1),
            (7, 4, 2),
        ] {
            let data = (0..w * h * cn)
                .map(|_| {
                    x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    (x >> 24) as u8
                })
                .collect();
            let img = Image8::from_vec(w, h, cn, data).unwrap();
            let got = pyr_down8(&img);
            assert_eq!(got, pyr_down8_reference(&img), "{w}x{h}x{cn}");
            let float = pyr_down(&img.to_f32());
            for (&g, &f) in got.data().iter().zip(float.data()) {
                let f8 = unit_to_byte(f);
                // Away from a tie the float result rounds to the same byte.
                let tie = ((f * 255.0 * 256.0).round() as u32) % 256 == 128;
                assert!(g == f8 || (tie && g == f8 + 1), "{w}x{h}x{cn}: {g} vs {f}");
            }
        }
        let p = gaussian_pyramid8(Image8::filled(9, 7, 3, 200), 3).unwrap();
        assert_eq!(p.len(), 3);
        assert_eq!((p[2].width(), p[2].height()), (3, 2));
        assert!(p.iter().all(|l| l.data().iter().all(|&v| v == 200)));
        assert!(gaussian_pyramid8(Image8::filled(0, 0, 1, 0), 2).is_err());
    }
    use super::*;
    use crate::kernels::testutil::noise;
    use proptest::prelude::*;

    fn max_diff(a: &Image, b: &Image) -> f32 {
        assert_eq!(a.dims(), b.dims());
        assert_eq!(a.channels(), b.channels());
        a.data()
            .iter()
            .zip(b.data())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn reflect101_folds() {
        assert_eq!(reflect101(-1, 5), 1);
        assert_eq!(reflect101(-2, 5), 2);
        assert_eq!(reflect101(5, 5), 3);
        assert_eq!(reflect101(6, 5), 2);
        assert_eq!(reflect101(-3, 1), 0);
        assert_eq!(reflect101(2, 2), 0);
    }

    #[test]
    fn pyr_down_matches_reference_small_sizes() {
        for w in 1..8 {
            for h in 1..6 {
                let img = noise(w, h, 2, (w * 10 + h) as u64);
                let d = max_diff(&pyr_down(&img), &reference::pyr_down(&img));
                assert!(d < 1e-6, "{w}x{h}: {d}");
            }
        }
    }

    #[test]
    fn pyr_up_matches_reference_small_sizes() {
        for w in 1..6 {
            for h in 1..5 {
                let img = noise(w, h, 3, (w * 7 + h) as u64);
                for (dw, dh) in [
                    (2 * w, 2 * h),
                    (2 * w - 1, 2 * h - 1),
                    (2 * w + 1, 2 * h + 1),
                    (1, 3),
                ] {
                    let d = max_diff(&pyr_up(&img, dw, dh), &reference::pyr_up(&img, dw, dh));
                    assert!(d < 1e-6, "{w}x{h} -> {dw}x{dh}: {d}");
                }
            }
        }
    }

    #[test]
    fn constant_is_preserved() {
        let img = Image::filled(9, 4, 1, 0.25);
        assert!(
            pyr_down(&img)
                .data()
                .iter()
                .all(|v| (v - 0.25).abs() < 1e-7)
        );
        assert!(
            pyr_up(&img, 17, 8)
                .data()
                .iter()
                .all(|v| (v - 0.25).abs() < 1e-7)
        );
    }

    #[test]
    fn empty_and_bad_levels() {
        assert_eq!(pyr_down(&Image::zeros(0, 3, 1)).dims(), (0, 2));
        assert!(matches!(
            gaussian_pyramid(&Image::zeros(4, 4, 1), 0),
            Err(KernelError::Invalid { ref field, .. }) if field == "levels"
        ));
        assert!(gaussian_pyramid(&Image::zeros(4, 4, 1), 33).is_err());
        assert!(reconstruct_laplacian(&[]).is_err());
        let bad = [Image::zeros(8, 8, 1), Image::zeros(3, 4, 1)];
        assert!(reconstruct_laplacian(&bad).is_err());
    }

    #[test]
    fn pyramid_sizes_follow_ceil_half() {
        let p = gaussian_pyramid(&Image::zeros(13, 5, 1), 6).unwrap();
        let dims: Vec<_> = p.iter().map(Image::dims).collect();
        assert_eq!(dims, vec![(13, 5), (7, 3), (4, 2), (2, 1), (1, 1), (1, 1)]);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        #[test]
        fn laplacian_reconstructs_exactly(w in 1usize..40, h in 1usize..40, c in 1usize..4,
                                         levels in 1usize..7, seed in any::<u64>()) {
            let img = noise(w, h, c, seed);
            let lap = laplacian_pyramid(&img, levels).unwrap();
            prop_assert_eq!(lap.len(), levels);
            let rec = reconstruct_laplacian(&lap).unwrap();
            prop_assert!(max_diff(&rec, &img) <= 1e-5);
        }
    }
}
