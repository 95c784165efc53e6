//! Harris corners (Harris and Stephens, 1988): the response
//! `R = det(M) - k trace(M)^2` of the structure tensor `M = sum_w [Ix^2, Ix Iy; Ix Iy, Iy^2]`
//! summed over a `block x block` window, with 3 x 3 Sobel derivatives (`cv2.cornerHarris`
//! up to OpenCV's constant scale).
//!
//! [`harris_at`] evaluates `R` at one pixel (ORB ranks FAST corners by it and refines their
//! position with it); [`harris_corners`] maps `R` over the image, keeps 3 x 3 maxima above
//! `quality` times the largest response, strongest first.

use rayon::prelude::*;

use super::fast::{Corner, non_maximum_suppression};
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};

/// Accepted Harris `k`.
pub const HARRIS_K: Range = Range::closed(0.0, 0.25);
/// Accepted window sides (odd).
pub const BLOCK: Range = Range::int(3, 31);

#[inline]
fn sobel(d: &[f32], w: usize, x: usize, y: usize) -> (f32, f32) {
    let i = y * w + x;
    let (a, b, c) = (d[i - w - 1], d[i - w], d[i - w + 1]);
    let (l, r) = (d[i - 1], d[i + 1]);
    let (e, f, g) = (d[i + w - 1], d[i + w], d[i + w + 1]);
    (
        (c + 2.0 * r + g) - (a + 2.0 * l + e),
        (e + 2.0 * f + g) - (a + 2.0 * b + c),
    )
}

/// Harris response at `(x, y)` of the one-channel `img` (row-major `d`, width `w`) with a
/// `block x block` window; the window and its Sobel taps must lie inside the image
/// (`block / 2 + 1` pixels from every edge).
#[inline]
pub fn harris_at(d: &[f32], w: usize, x: usize, y: usize, block: usize, k: f32) -> f32 {
    let r = block / 2;
    let (mut sxx, mut syy, mut sxy) = (0.0f32, 0.0f32, 0.0f32);
    for yy in y - r..=y + r {
        for xx in x - r..=x + r {
            let (gx, gy) = sobel(d, w, xx, yy);
            sxx += gx * gx;
            syy += gy * gy;
            sxy += gx * gy;
        }
    }
    sxx * syy - sxy * sxy - k * (sxx + syy) * (sxx + syy)
}

/// [`harris_at`] with a 7 x 7 window on 8-bit samples (row-major `d`, width `w`), in unit
/// intensity: the Sobel derivatives and the window's sums are exact integers (levels), `R` is
/// formed from them in `f64` and scaled by `255^-4`, so it equals [`harris_at`] of the image
/// `v / 255` up to that one's `f32` rounding. Reads rows `y - 4..=y + 4` and columns
/// `x - 4..=x + 5` (one beyond the window's taps, unused): they must lie inside the image.
/// Written as fixed-size lane arrays for [`crate::kernels::cpu::Isa::run`].
#[inline(always)]
#[allow(clippy::needless_range_loop)] // rows and lanes index several arrays alike
pub fn harris_at8(d: &[u8], w: usize, x: usize, y: usize, k: f32) -> f32 {
    // Per patch row (y - 4 ..= y + 4), per column x - 3 + j (j < 8): the horizontal smoothing
    // `p[-1] + 2 p[0] + p[1]` and difference `p[1] - p[-1]`.
    let (mut hs, mut hd) = ([[0i32; 8]; 9], [[0i32; 8]; 9]);
    for r in 0..9 {
        let s = &d[(y + r - 4) * w + x - 4..][..10];
        for j in 0..8 {
            let (a, b, c) = (i32::from(s[j]), i32::from(s[j + 1]), i32::from(s[j + 2]));
            hs[r][j] = a + 2 * b + c;
            hd[r][j] = c - a;
        }
    }
    let (mut sxx, mut syy, mut sxy) = ([0i32; 8], [0i32; 8], [0i32; 8]);
    for i in 1..8 {
        for j in 0..8 {
            let gx = hd[i - 1][j] + 2 * hd[i][j] + hd[i + 1][j];
            let gy = hs[i + 1][j] - hs[i - 1][j];
            sxx[j] += gx * gx;
            syy[j] += gy * gy;
            sxy[j] += gx * gy;
        }
    }
    let sum = |a: &[i32; 8]| f64::from(a[..7].iter().sum::<i32>());
    let (a, b, c) = (sum(&sxx), sum(&syy), sum(&sxy));
    let r = a * b - c * c - f64::from(k) * (a + b) * (a + b);
    (r * (1.0 / 255f64.powi(4))) as f32
}

#[allow(clippy::needless_range_loop)] // rows indexed beside the source image
/// The Harris response map (0 within `block / 2 + 1` pixels of the edges), rows in parallel.
pub fn harris_response(
    img: &Image,
    block: usize,
    k: f32,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    if img.channels() != 1 {
        return Err(KernelError::invalid("image", "Harris needs one channel"));
    }
    BLOCK.check("block_size", block)?;
    if block.is_multiple_of(2) {
        return Err(KernelError::invalid(
            "block_size",
            format!("must be odd, got {block}"),
        ));
    }
    HARRIS_K.check("harris_k", k)?;
    let (w, h) = img.dims();
    let m = block / 2 + 1;
    let mut out = Image::zeros(w, h, 1);
    if w <= 2 * m || h <= 2 * m {
        return Ok(out);
    }
    // Gradient products, then box sums along rows and columns.
    let d = img.data();
    let mut prod = vec![[0.0f32; 3]; w * h];
    prod.par_chunks_mut(w)
        .enumerate()
        .skip(1)
        .take(h - 2)
        .for_each(|(y, row)| {
            for x in 1..w - 1 {
                let (gx, gy) = sobel(d, w, x, y);
                row[x] = [gx * gx, gy * gy, gx * gy];
            }
        });
    let r = block / 2;
    let mut rows = vec![[0.0f32; 3]; w * h];
    rows.par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        for x in r..w - r {
            let mut s = [0.0f32; 3];
            for p in &prod[y * w + x - r..=y * w + x + r] {
                s[0] += p[0];
                s[1] += p[1];
                s[2] += p[2];
            }
            out[x] = s;
        }
    });
    out.data_mut()
        .par_chunks_mut(w)
        .enumerate()
        .skip(m)
        .take(h - 2 * m)
        .try_for_each(|(y, o)| {
            stop.check()?;
            for x in m..w - m {
                let mut s = [0.0f32; 3];
                for yy in y - r..=y + r {
                    let p = rows[yy * w + x];
                    s[0] += p[0];
                    s[1] += p[1];
                    s[2] += p[2];
                }
                o[x] = s[0] * s[1] - s[2] * s[2] - k * (s[0] + s[1]) * (s[0] + s[1]);
            }
            Ok(())
        })?;
    Ok(out)
}

/// Harris corners: 3 x 3 maxima of the response above `quality` times the largest, at least
/// `border` pixels from the edges, strongest first.
pub fn harris_corners(
    img: &Image,
    block: usize,
    k: f32,
    quality: f32,
    border: usize,
    stop: Stop<'_>,
) -> Result<Vec<Corner>, KernelError> {
    let resp = harris_response(img, block, k, stop)?;
    let (w, h) = resp.dims();
    let max = resp.data().iter().copied().fold(0.0f32, f32::max);
    let floor = quality * max;
    let scores: Vec<f32> = resp
        .data()
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            let (x, y) = (i % w, i / w);
            let inside = x >= border && y >= border && x + border < w && y + border < h;
            if inside && v > floor && v > 0.0 {
                v
            } else {
                0.0
            }
        })
        .collect();
    let mut c = non_maximum_suppression(&scores, w, h);
    c.sort_by(|a, b| b.score.total_cmp(&a.score));
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The 7 x 7 response of bytes by its definition, in exact integers.
    /// Also the scale of its terms, `trace^2`.
    fn harris8_reference(d: &[u8], w: usize, x: usize, y: usize, k: f64) -> (f64, f64) {
        let p = |x: usize, y: usize| i64::from(d[y * w + x]);
        let (mut a, mut b, mut c) = (0i64, 0i64, 0i64);
        for yy in y - 3..=y + 3 {
            for xx in x - 3..=x + 3 {
                let gx = (p(xx + 1, yy - 1) + 2 * p(xx + 1, yy) + p(xx + 1, yy + 1))
                    - (p(xx - 1, yy - 1) + 2 * p(xx - 1, yy) + p(xx - 1, yy + 1));
                let gy = (p(xx - 1, yy + 1) + 2 * p(xx, yy + 1) + p(xx + 1, yy + 1))
                    - (p(xx - 1, yy - 1) + 2 * p(xx, yy - 1) + p(xx + 1, yy - 1));
                a += gx * gx;
                b += gy * gy;
                c += gx * gy;
            }
        }
        let (a, b, c) = (a as f64, b as f64, c as f64);
        let s = 255f64.powi(4);
        (
            (a * b - c * c - k * (a + b) * (a + b)) / s,
            (a + b) * (a + b) / s,
        )
    }

    #[test]
    fn bytes_equal_the_definition_and_the_float_path_on_every_tier() {
        let mut r = crate::kernels::geometry::rng::Rng::new(7);
        // Noise at full range (the largest sums), a smooth ramp, at the smallest image the
        // reads allow (9 x 10) and an odd size.
        for (w, h) in [(10, 9), (37, 23)] {
            let noise: Vec<u8> = (0..w * h).map(|_| r.below(256) as u8).collect();
            let ramp: Vec<u8> = (0..w * h)
                .map(|i| ((i % w) * 7 + (i / w) * 3) as u8)
                .collect();
            let edge: Vec<u8> = (0..w * h)
                .map(|i| if i % w < w / 2 { 0 } else { 255 })
                .collect();
            for d in [noise, ramp, edge] {
                let f = Image::from_vec(w, h, 1, d.iter().map(|&v| f32::from(v) / 255.0).collect())
                    .unwrap();
                for isa in crate::kernels::cpu::available() {
                    for y in 4..h - 4 {
                        for x in 4..w - 5 {
                            let got = isa.run(|| harris_at8(&d, w, x, y, 0.04));
                            let (want, scale) = harris8_reference(&d, w, x, y, 0.04);
                            assert!(
                                (f64::from(got) - want).abs() <= 1e-6 * want.abs() + 1e-12,
                                "{isa:?} ({x}, {y}): {got} {want}"
                            );
                            let fl = harris_at(f.data(), w, x, y, 7, 0.04);
                            assert!(
                                f64::from((got - fl).abs()) <= 1e-4 * scale + 1e-9,
                                "({x}, {y}): {got} {fl}"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn map_equals_pointwise_and_finds_square_corners() {
        let img = Image::from_fn(48, 40, 1, |x, y, _| {
            let inside = (12..34).contains(&x) && (10..28).contains(&y);
            if inside { 0.9 } else { 0.1 }
        });
        let resp = harris_response(&img, 5, 0.04, Stop::never()).unwrap();
        for y in 4..36 {
            for x in 4..44 {
                let p = harris_at(img.data(), 48, x, y, 5, 0.04);
                assert!((resp.get(x, y, 0) - p).abs() <= 1e-4 * p.abs().max(1.0));
            }
        }
        let c = harris_corners(&img, 5, 0.04, 0.1, 4, Stop::never()).unwrap();
        assert_eq!(c.len(), 4, "{c:?}");
        for k in c {
            let dx = (k.x as f32 - 11.5).abs().min((k.x as f32 - 33.5).abs());
            let dy = (k.y as f32 - 9.5).abs().min((k.y as f32 - 27.5).abs());
            // The response peaks a pixel or so inside the corner (the window's extent).
            assert!(dx <= 2.0 && dy <= 2.0, "{k:?}");
        }
        // Edges are not corners: R < 0 along a straight edge.
        assert!(resp.get(22, 10, 0) < 0.0);
    }
}
