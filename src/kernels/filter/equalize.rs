//! Histogram equalisation, global and contrast-limited adaptive (CLAHE).
//!
//! # Global
//! The monotone map that makes the histogram as uniform as possible. On 8-bit levels it is
//! OpenCV's `equalizeHist`: with `h` the histogram of the `N` samples and `m` the smallest
//! level present, `lut[m] = 0` and `lut[k] = round_half_even(255 / (N - h[m]) * sum_{m < j <=
//! k} h[j])` (the product in `f32`, as OpenCV); a constant image maps to its own level. Float
//! (not exactly 8-bit) input uses one bin per distinct value: `out(v) = (#{s <= v} - h[min]) /
//! (N - h[min])`, the same formula without quantisation, output in `[0, 1]`.
//!
//! # CLAHE
//! OpenCV's `createCLAHE(clipLimit, tileGridSize)` on 8-bit levels (float input is first
//! rounded to 8-bit levels `round(255 clamp(v, 0, 1))`): the image (extended at the bottom and
//! right by reflection, `BORDER_REFLECT_101`, to a multiple of the grid) is cut into `tiles_x x
//! tiles_y` tiles; each tile's histogram is clipped at `max(1, floor(clip_limit * tile_area /
//! 256))` (clip limit `<= 0`: no clipping), the excess spread evenly (remainder one by one at
//! a stride of `256 / residual`), and its cumulative sum scaled by `255 / tile_area` rounded
//! gives the tile's map; each pixel bilinearly interpolates the maps of the four nearest tile
//! centres and rounds.
//!
//! Colour images are equalised channel by channel.

use super::pixelwise::{from_u8, lut_bytes, to_u8_exact};
use super::rank::{deinterleave, interleave};
use rayon::prelude::*;

use crate::kernels::Image8;
use crate::kernels::border::{Padding, source_index};
use crate::kernels::cpu;
use crate::kernels::fresh::Fresh;
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError};

/// CLAHE settings (OpenCV's defaults: clip limit 40, 8 x 8 tiles).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClaheParams {
    /// Histogram clip limit relative to a uniform histogram (`<= 0`: no clipping).
    pub clip_limit: f32,
    /// Tiles across.
    pub tiles_x: usize,
    /// Tiles down.
    pub tiles_y: usize,
}

impl Default for ClaheParams {
    fn default() -> Self {
        Self {
            clip_limit: 40.0,
            tiles_x: 8,
            tiles_y: 8,
        }
    }
}

/// Equalisation settings.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct EqualizeParams {
    /// `None`: global equalisation; `Some`: CLAHE.
    pub clahe: Option<ClaheParams>,
}

/// OpenCV's `cvRound` for the non-negative values here (round half to even).
#[inline]
fn round_u8(v: f32) -> u8 {
    v.round_ties_even().clamp(0.0, 255.0) as u8
}

/// Global equalisation map of 8-bit levels (OpenCV `equalizeHist`).
pub fn equalize_lut_u8(levels: &[u8]) -> [u8; 256] {
    let mut hist = [0usize; 256];
    for &v in levels {
        hist[v as usize] += 1;
    }
    lut_from_hist(&hist, levels.len())
}

/// The equalisation map of a histogram of `total` samples.
fn lut_from_hist(hist: &[usize; 256], total: usize) -> [u8; 256] {
    let mut lut = [0u8; 256];
    let Some(first) = hist.iter().position(|&c| c > 0) else {
        return lut;
    };
    if hist[first] == total {
        lut[first] = first as u8;
        return lut;
    }
    let scale = 255.0f32 / (total - hist[first]) as f32;
    let mut sum = 0usize;
    for k in first + 1..256 {
        sum += hist[k];
        lut[k] = round_u8(sum as f32 * scale);
    }
    lut
}

fn equalize_float(plane: &[f32]) -> Vec<f32> {
    let mut sorted: Vec<f32> = plane.iter().copied().filter(|v| !v.is_nan()).collect();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let n = sorted.len();
    if n == 0 {
        return plane.to_vec();
    }
    let lo = sorted[0];
    let n_lo = sorted.partition_point(|&v| v <= lo);
    if n_lo == n {
        return plane.to_vec();
    }
    let denom = (n - n_lo) as f64;
    plane
        .iter()
        .map(|&v| {
            if v.is_nan() {
                return v;
            }
            let le = sorted.partition_point(|&s| s <= v);
            ((le - n_lo) as f64 / denom) as f32
        })
        .collect()
}

/// CLAHE of one 8-bit plane (OpenCV's algorithm, see the module doc).
pub fn clahe_u8(src: &[u8], w: usize, h: usize, p: &ClaheParams) -> Vec<u8> {
    clahe_u8_with(src, w, h, p, cpu::isa())
}

/// [`clahe_u8`] with its interpolation pass compiled for `isa` (the same bytes on every tier).
fn clahe_u8_with(src: &[u8], w: usize, h: usize, p: &ClaheParams, isa: cpu::Isa) -> Vec<u8> {
    let (tx, ty) = (p.tiles_x, p.tiles_y);
    // Extended size: a multiple of the grid (OpenCV pads by `tiles - size % tiles` when the
    // size is not a multiple).
    let ew = if w.is_multiple_of(tx) {
        w
    } else {
        w + tx - w % tx
    };
    let eh = if h.is_multiple_of(ty) {
        h
    } else {
        h + ty - h % ty
    };
    let (tw, th) = (ew / tx, eh / ty);
    let area = tw * th;
    let clip = if p.clip_limit > 0.0 {
        ((p.clip_limit * area as f32 / 256.0) as usize).max(1)
    } else {
        0
    };
    let lut_scale = 255.0f32 / area as f32;
    let xs: Vec<usize> = (0..ew)
        .map(|i| source_index(i as isize, w, Padding::Reflect).unwrap_or(0))
        .collect();
    // One map per tile, the tiles across both cores.
    let luts: Vec<[u8; 256]> = (0..tx * ty)
        .into_par_iter()
        .map(|t| {
            let (i, j) = (t % tx, t / tx);
            // Four sub-histograms, so runs of equal bytes do not wait on one counter.
            let mut sub = [[0u32; 256]; 4];
            for y in j * th..(j + 1) * th {
                let sy = source_index(y as isize, h, Padding::Reflect).unwrap_or(0);
                let row = &src[sy * w..(sy + 1) * w];
                let (x0, x1) = (i * tw, (i + 1) * tw);
                if x1 <= w {
                    // Inside the image: the row's bytes themselves.
                    count4(&mut sub, &row[x0..x1]);
                } else {
                    for &sx in &xs[x0..x1] {
                        sub[0][row[sx] as usize] += 1;
                    }
                }
            }
            let mut hist = [0usize; 256];
            for (k, hk) in hist.iter_mut().enumerate() {
                *hk = sub.iter().map(|s| s[k] as usize).sum();
            }
            if clip > 0 {
                let mut clipped = 0;
                for c in hist.iter_mut() {
                    if *c > clip {
                        clipped += *c - clip;
                        *c = clip;
                    }
                }
                let batch = clipped / 256;
                let mut residual = clipped - batch * 256;
                for c in hist.iter_mut() {
                    *c += batch;
                }
                if let Some(q) = 256usize.checked_div(residual) {
                    let step = q.max(1);
                    let mut k = 0;
                    while k < 256 && residual > 0 {
                        hist[k] += 1;
                        k += step;
                        residual -= 1;
                    }
                }
            }
            let mut lut = [0u8; 256];
            let mut sum = 0;
            for (l, &c) in lut.iter_mut().zip(&hist) {
                sum += c;
                *l = round_u8(sum as f32 * lut_scale);
            }
            lut
        })
        .collect();
    let (inv_tw, inv_th) = (1.0f32 / tw as f32, 1.0f32 / th as f32);
    // Per column: the two tile columns and the weights `(1 - xa, xa)`; columns come in spans
    // (runs of equal tile pairs), each span's four maps fixed for a row.
    let mut spans: Vec<(usize, usize, usize)> = Vec::new();
    let (mut wa1, mut wa) = (Vec::with_capacity(w), Vec::with_capacity(w));
    for x in 0..w {
        let txf = x as f32 * inv_tw - 0.5;
        let t1 = txf.floor();
        let xa = txf - t1;
        let t1 = t1 as isize;
        let (c1, c2) = ((t1.max(0)) as usize, ((t1 + 1) as usize).min(tx - 1));
        match spans.last_mut() {
            Some((a, b, end)) if (*a, *b) == (c1, c2) => *end = x + 1,
            _ => spans.push((c1, c2, x + 1)),
        }
        wa1.push(1.0 - xa);
        wa.push(xa);
    }
    let mut out = Fresh::new(w * h);
    // Rows across both cores; each pixel the same f32 expression as before, in the same order:
    // the four map bytes of a span gathered into rows, then the interpolation over them
    // vectorised (round half to even by adding and subtracting 2^23, exact below 2^22).
    out.par_chunks_mut(w).enumerate().for_each_init(
        || vec![[0u8; 4]; w],
        |q, (y, orow)| {
            let tyf = y as f32 * inv_th - 0.5;
            let t1 = tyf.floor();
            let ya = tyf - t1;
            let ya1 = 1.0 - ya;
            let t1 = t1 as isize;
            let (r1, r2) = ((t1.max(0)) as usize, ((t1 + 1) as usize).min(ty - 1));
            let srow = &src[y * w..(y + 1) * w];
            let (l1, l2) = (&luts[r1 * tx..(r1 + 1) * tx], &luts[r2 * tx..(r2 + 1) * tx]);
            let mut x0 = 0;
            for &(c1, c2, x1) in &spans {
                let (a, b, c, d) = (&l1[c1], &l1[c2], &l2[c1], &l2[c2]);
                for (qx, &v) in q[x0..x1].iter_mut().zip(&srow[x0..x1]) {
                    let v = usize::from(v);
                    *qx = [a[v], b[v], c[v], d[v]];
                }
                x0 = x1;
            }
            isa.run(
                #[inline(always)]
                || {
                    for (((o, qx), &xa1), &xa) in orow.iter_mut().zip(q.iter()).zip(&wa1).zip(&wa) {
                        let [a, b, c, d] = qx.map(f32::from);
                        let res = (a * xa1 + b * xa) * ya1 + (c * xa1 + d * xa) * ya;
                        // `res` is in [0, 255 + rounding]: round half to even, then clamp.
                        let r = ((res + 8_388_608.0) - 8_388_608.0).min(255.0);
                        // SAFETY: `r` is finite and in [0, 255].
                        o.write(unsafe { r.to_int_unchecked::<i32>() } as u8);
                    }
                },
            );
        },
    );
    // SAFETY: every row of `w` bytes was written whole (`q`, `wa1`, `wa` hold `w` each).
    unsafe { out.assume_init() }
}

/// Counts the bytes of `row` into four sub-histograms, byte `i` into `sub[i % 4]` (the tail
/// into `sub[0]`), so runs of equal bytes do not wait on one counter.
#[inline]
fn count4(sub: &mut [[u32; 256]; 4], row: &[u8]) {
    let mut quads = row.chunks_exact(4);
    for q in &mut quads {
        sub[0][q[0] as usize] += 1;
        sub[1][q[1] as usize] += 1;
        sub[2][q[2] as usize] += 1;
        sub[3][q[3] as usize] += 1;
    }
    for &v in quads.remainder() {
        sub[0][v as usize] += 1;
    }
}

/// Accepted CLAHE `clip_limit` (relative to a uniform histogram; 0: no clipping).
pub const CLIP_LIMIT: Range = Range::closed(0.0, 65536.0);
/// Accepted CLAHE tile counts across and down (`tiles_x`, `tiles_y`); the image must also have
/// at least that many columns and rows.
pub const TILES: Range = Range::int(1, 256);

/// Histogram equalisation of every channel (see the module doc).
pub fn equalize(img: &Image, params: &EqualizeParams) -> Result<Image, KernelError> {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    check(params, w, h)?;
    if w == 0 || h == 0 {
        return Ok(img.clone());
    }
    let exact = to_u8_exact(img.data());
    let out = match (params.clahe, exact) {
        (None, Some(levels)) => from_u8(&equalize_bytes(&levels, c)),
        (None, None) => interleave(
            deinterleave(img.data(), c)
                .iter()
                .map(|p| equalize_float(p))
                .collect(),
        ),
        (Some(p), exact) => {
            let levels = exact.unwrap_or_else(|| {
                img.data()
                    .iter()
                    .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
                    .collect()
            });
            from_u8(&clahe_bytes(&levels, w, h, c, &p))
        }
    };
    Image::from_vec(w, h, c, out)
}

/// [`equalize`] of an 8-bit image, in bytes: the same levels as the float path's (which works
/// on the 8-bit levels of an 8-bit input), without the conversions to and from `f32`.
pub fn equalize8(img: &Image8, params: &EqualizeParams) -> Result<Image8, KernelError> {
    let ((w, h), c) = (img.dims(), img.channels());
    check(params, w, h)?;
    if w == 0 || h == 0 {
        return Ok(img.clone());
    }
    let out = match &params.clahe {
        None => equalize_bytes(img.data(), c),
        Some(p) => clahe_bytes(img.data(), w, h, c, p),
    };
    Image8::from_vec(w, h, c, out)
}

/// Global equalisation of interleaved bytes with `c` channels, each channel its own map.
fn equalize_bytes(levels: &[u8], c: usize) -> Vec<u8> {
    if c == 1 {
        let lut = equalize_lut_u8_par(levels);
        let mut out = Fresh::new(levels.len());
        out.par_chunks_mut(1 << 16)
            .zip(levels.par_chunks(1 << 16))
            .for_each(|(o, s)| lut_bytes(&lut, s, o));
        // SAFETY: the bands have the input's lengths and `lut_bytes` writes all of each.
        return unsafe { out.assume_init() };
    }
    let planes = deinterleave(levels, c)
        .into_iter()
        .map(|p| {
            let lut = equalize_lut_u8_par(&p);
            p.iter().map(|&v| lut[v as usize]).collect()
        })
        .collect();
    interleave(planes)
}

/// [`equalize_lut_u8`] with the histogram counted over both cores (four sub-histograms per
/// chunk, so consecutive equal bytes do not wait on one counter).
fn equalize_lut_u8_par(levels: &[u8]) -> [u8; 256] {
    let hist = levels
        .par_chunks(1 << 18)
        .map(|ch| {
            let mut sub = [[0u32; 256]; 4];
            count4(&mut sub, ch);
            let mut hist = [0usize; 256];
            for (k, hk) in hist.iter_mut().enumerate() {
                *hk = sub.iter().map(|s| s[k] as usize).sum();
            }
            hist
        })
        .reduce(
            || [0usize; 256],
            |mut a, b| {
                a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                a
            },
        );
    lut_from_hist(&hist, levels.len())
}

/// CLAHE of interleaved bytes with `c` channels, channel by channel.
fn clahe_bytes(levels: &[u8], w: usize, h: usize, c: usize, p: &ClaheParams) -> Vec<u8> {
    if c == 1 {
        return clahe_u8(levels, w, h, p);
    }
    let planes = deinterleave(levels, c)
        .iter()
        .map(|pl| clahe_u8(pl, w, h, p))
        .collect();
    interleave(planes)
}

/// The parameter checks of [`equalize`] and [`equalize8`].
fn check(params: &EqualizeParams, w: usize, h: usize) -> Result<(), KernelError> {
    if let Some(p) = &params.clahe {
        TILES.check("tiles_x", p.tiles_x)?;
        TILES.check("tiles_y", p.tiles_y)?;
        CLIP_LIMIT.check("clip_limit", p.clip_limit)?;
        for (field, tiles, size, axis) in [
            ("tiles_x", p.tiles_x, w, "columns"),
            ("tiles_y", p.tiles_y, h, "rows"),
        ] {
            if tiles > size.max(1) {
                return Err(KernelError::invalid(
                    field,
                    format!("{tiles} tiles need at least {tiles} {axis}, the image has {size}"),
                ));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equalized_histogram_is_flat_for_distinct_levels() {
        // 256 distinct levels, each once, in random order: the map is the identity.
        let levels: Vec<u8> = (0..=255u8).map(|k| k.wrapping_mul(37)).collect();
        let lut = equalize_lut_u8(&levels);
        assert!(lut.iter().enumerate().all(|(k, &v)| v as usize == k));
        // Two levels: the lower goes to 0, the upper to 255.
        let lut = equalize_lut_u8(&[10, 10, 10, 200]);
        assert_eq!((lut[10], lut[200]), (0, 255));
        assert_eq!(equalize_lut_u8(&[7, 7])[7], 7);
    }

    #[test]
    fn float_path_agrees_with_8bit_formula_before_rounding() {
        let img = Image::from_fn(17, 13, 1, |x, y, _| {
            ((x * 7 + y * 3) % 40) as f32 / 255.0 + 1e-3
        });
        let out = equalize(&img, &EqualizeParams::default()).unwrap();
        let levels: Vec<u8> = img
            .data()
            .iter()
            .map(|v| (v * 255.0).round() as u8)
            .collect();
        let lut = equalize_lut_u8(&levels);
        for (o, l) in out.data().iter().zip(&levels) {
            assert!((o * 255.0 - lut[*l as usize] as f32).abs() <= 0.5 + 1e-3);
        }
        // Monotone.
        let mut pairs: Vec<(f32, f32)> = img
            .data()
            .iter()
            .copied()
            .zip(out.data().iter().copied())
            .collect();
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        assert!(pairs.windows(2).all(|w| w[0].1 <= w[1].1));
    }

    /// The serial reference: OpenCV's CLAHE as first written here (one thread, every column
    /// through the reflected index table).
    fn clahe_reference(src: &[u8], w: usize, h: usize, p: &ClaheParams) -> Vec<u8> {
        let (tx, ty) = (p.tiles_x, p.tiles_y);
        let ew = w.div_ceil(tx) * tx;
        let eh = h.div_ceil(ty) * ty;
        let (tw, th) = (ew / tx, eh / ty);
        let area = tw * th;
        let clip = if p.clip_limit > 0.0 {
            ((p.clip_limit * area as f32 / 256.0) as usize).max(1)
        } else {
            0
        };
        let refl = |i: usize, n: usize| source_index(i as isize, n, Padding::Reflect).unwrap();
        let mut luts = vec![[0u8; 256]; tx * ty];
        for j in 0..ty {
            for i in 0..tx {
                let mut hist = [0usize; 256];
                for y in j * th..(j + 1) * th {
                    for x in i * tw..(i + 1) * tw {
                        hist[src[refl(y, h) * w + refl(x, w)] as usize] += 1;
                    }
                }
                if clip > 0 {
                    let mut clipped = 0;
                    for c in hist.iter_mut() {
                        if *c > clip {
                            clipped += *c - clip;
                            *c = clip;
                        }
                    }
                    let (batch, mut residual) = (clipped / 256, clipped % 256);
                    hist.iter_mut().for_each(|c| *c += batch);
                    if let Some(q) = 256usize.checked_div(residual) {
                        let step = q.max(1);
                        let mut k = 0;
                        while k < 256 && residual > 0 {
                            hist[k] += 1;
                            k += step;
                            residual -= 1;
                        }
                    }
                }
                let mut sum = 0;
                for (l, &c) in luts[j * tx + i].iter_mut().zip(&hist) {
                    sum += c;
                    *l = round_u8(sum as f32 * (255.0f32 / area as f32));
                }
            }
        }
        let tile = |f: f32, n: usize| {
            let t1 = f.floor();
            let t1i = t1 as isize;
            (t1i.max(0) as usize, ((t1i + 1) as usize).min(n - 1), f - t1)
        };
        let mut out = vec![0u8; w * h];
        for y in 0..h {
            let (r1, r2, ya) = tile(y as f32 * (1.0 / th as f32) - 0.5, ty);
            for x in 0..w {
                let (c1, c2, xa) = tile(x as f32 * (1.0 / tw as f32) - 0.5, tx);
                let v = src[y * w + x] as usize;
                let l = |r: usize, c: usize| f32::from(luts[r * tx + c][v]);
                let res = (l(r1, c1) * (1.0 - xa) + l(r1, c2) * xa) * (1.0 - ya)
                    + (l(r2, c1) * (1.0 - xa) + l(r2, c2) * xa) * ya;
                out[y * w + x] = round_u8(res);
            }
        }
        out
    }

    fn noise(n: usize, seed: u32) -> Vec<u8> {
        let mut x = seed;
        (0..n)
            .map(|i| {
                x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                // Skewed levels, so the clip limit bites.
                ((x >> 24) as usize * (i % 7 + 1) / 8) as u8
            })
            .collect()
    }

    #[test]
    fn byte_paths_match_the_float_path_and_the_serial_clahe() {
        for (w, h, c) in [
            (1, 1, 1),
            (37, 23, 1),
            (64, 64, 3),
            (301, 127, 1),
            (19, 200, 4),
        ] {
            let img = Image8::from_vec(w, h, c, noise(w * h * c, (w + h) as u32)).unwrap();
            let mut all = vec![EqualizeParams::default()];
            for (clip_limit, tiles_x, tiles_y) in
                [(40.0, 8, 8), (2.0, 3, 5), (0.0, 1, 1), (1.0, 7, 2)]
            {
                if tiles_x <= w && tiles_y <= h {
                    all.push(EqualizeParams {
                        clahe: Some(ClaheParams {
                            clip_limit,
                            tiles_x,
                            tiles_y,
                        }),
                    });
                }
            }
            for p in &all {
                let got = equalize8(&img, p).unwrap();
                let want = equalize(&img.to_f32(), p).unwrap();
                assert_eq!(got.to_f32(), want, "{w}x{h}x{c} {p:?}");
                if let (Some(cp), 1) = (&p.clahe, c) {
                    let want = clahe_reference(img.data(), w, h, cp);
                    assert_eq!(got.data(), want, "{w}x{h} {cp:?}");
                    for isa in crate::kernels::cpu::available() {
                        let got = clahe_u8_with(img.data(), w, h, cp, isa);
                        assert_eq!(got, want, "{w}x{h} {cp:?} {isa:?}");
                    }
                }
                if p.clahe.is_none() && c == 1 {
                    let lut = equalize_lut_u8(img.data());
                    assert!(
                        got.data()
                            .iter()
                            .zip(img.data())
                            .all(|(&o, &v)| o == lut[v as usize])
                    );
                }
            }
        }
        let bad = EqualizeParams {
            clahe: Some(ClaheParams {
                tiles_x: 5,
                ..Default::default()
            }),
        };
        assert!(equalize8(&Image8::filled(4, 4, 1, 0), &bad).is_err());
    }

    #[test]
    fn clahe_without_clip_on_one_tile_is_cumulative_histogram() {
        let img: Vec<u8> = (0..64).map(|k| (k * 4) as u8).collect();
        let out = clahe_u8(
            &img,
            8,
            8,
            &ClaheParams {
                clip_limit: 0.0,
                tiles_x: 1,
                tiles_y: 1,
            },
        );
        for (k, &o) in out.iter().enumerate() {
            assert_eq!(o, round_u8((k + 1) as f32 * 255.0 / 64.0));
        }
        assert!(
            equalize(
                &Image::zeros(4, 4, 1),
                &EqualizeParams {
                    clahe: Some(ClaheParams {
                        tiles_x: 5,
                        ..Default::default()
                    })
                }
            )
            .is_err()
        );
    }
}
