//! FAST-9 corners of 8-bit images (the byte form of [`super::fast`], as OpenCV's `fast.cpp`).
//!
//! With `d_k = I_k - I_p` the differences (in levels) of the 16 circle pixels to the centre,
//! `p` is a corner at threshold `t` (levels) when 9 contiguous `d_k` are all `> t` or all
//! `< -t`. Its score is OpenCV's `cornerScore` on these integers: the best over the 16 arcs of
//! 9 of the smallest `d_k` (bright) or of the smallest `-d_k` (dark); `p` is a corner at `t`
//! exactly when its score is `> t`, so the score of a corner lies in `t + 1..=255` and 0 marks
//! "no corner". Suppression to 3 x 3 maxima is [`super::fast::non_maximum_suppression`]'s.
//!
//! Each row is first passed through the compass pre-test (two of the circle's points 0, 4, 8,
//! 12 beyond the threshold on one side, which any arc of 9 implies) [`LANES8`] pixels at a
//! time without branches (saturating byte arithmetic the compiler vectorises under
//! [`Isa::run`]); the pixels that pass get the score, its 16 arcs side by side in 16 lanes.
//! Integer arithmetic: every tier gives the same scores.

use rayon::prelude::*;

use super::fast::{CIRCLE, Corner, non_maximum_suppression_by};
use crate::kernels::cpu::Isa;
use crate::kernels::{Image8, KernelError, Stop};

/// Pixels per step of the pre-test.
pub const LANES8: usize = 64;

/// The byte threshold of a unit threshold `t` (`v / 255` units): the largest whole number of
/// levels `n <= 255 t` (up to `f32` rounding of `t`: `20 / 255` is 20 levels), at most 255.
/// A byte difference `d` exceeds `255 t` exactly when it exceeds `n`.
pub fn fast_threshold8(t: f32) -> u8 {
    (f64::from(t) * 255.0 + 1e-4).floor().clamp(0.0, 255.0) as u8
}

/// OpenCV's score of the circle differences `d` (levels):
/// `max(max_s min_k d[s + k], max_s min_k -d[s + k])` over the 16 starts `s` and `k < 9`
/// (indices mod 16); the centre is a corner at `t` exactly when this is `> t`.
#[inline(always)]
fn score8(d: &[i16; 16]) -> i16 {
    let mut ext = [0i16; 32];
    ext[..16].copy_from_slice(d);
    ext[16..].copy_from_slice(d);
    let (mut lo, mut hi) = ([i16::MAX; 16], [i16::MIN; 16]);
    for k in 0..9 {
        for s in 0..16 {
            lo[s] = lo[s].min(ext[s + k]);
            hi[s] = hi[s].max(ext[s + k]);
        }
    }
    let mut best = i16::MIN;
    for s in 0..16 {
        best = best.max(lo[s]).max(-hi[s]);
    }
    best
}

/// Row `y` of [`fast_scores8`] into `row`: pixels `b..w - b` (see the module docs).
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lanes index the centre row and the compass rows alike
fn fast_row8(d: &[u8], w: usize, y: usize, b: usize, t: u8, offs: &[isize; 16], row: &mut [u8]) {
    // A function, not a closure, so that it is inlined and compiled for the caller's tier
    // (`Isa::run`) rather than the baseline.
    #[inline(always)]
    fn score_at(d: &[u8], i: isize, offs: &[isize; 16]) -> i16 {
        let c = i16::from(d[i as usize]);
        let v: [i16; 16] = std::array::from_fn(|k| i16::from(d[(i + offs[k]) as usize]) - c);
        score8(&v)
    }
    let full = |x: usize, row: &mut [u8]| {
        let s = score_at(d, (y * w + x) as isize, offs);
        if s > i16::from(t) {
            row[x] = s as u8;
        }
    };
    let compass = |k: usize, x: usize| -> &[u8] {
        let s = (y * w + x) as isize + offs[k];
        &d[s as usize..s as usize + LANES8]
    };
    let mut x = b;
    while x + LANES8 <= w - b {
        let c = &d[y * w + x..y * w + x + LANES8];
        let (p0, p4, p8, p12) = (compass(0, x), compass(4, x), compass(8, x), compass(12, x));
        let mut pass = [0u8; LANES8];
        for l in 0..LANES8 {
            let (hi, lo) = (c[l].saturating_add(t), c[l].saturating_sub(t));
            let bright =
                (p0[l] > hi) as u8 + (p4[l] > hi) as u8 + (p8[l] > hi) as u8 + (p12[l] > hi) as u8;
            let dark =
                (p0[l] < lo) as u8 + (p4[l] < lo) as u8 + (p8[l] < lo) as u8 + (p12[l] < lo) as u8;
            pass[l] = (bright >= 2) as u8 | (dark >= 2) as u8;
        }
        let words: [u64; LANES8 / 8] =
            std::array::from_fn(|k| u64::from_le_bytes(pass[8 * k..8 * k + 8].try_into().unwrap()));
        for (k, &wd) in words.iter().enumerate() {
            let mut m = wd;
            while m != 0 {
                let l = 8 * k + (m.trailing_zeros() / 8) as usize;
                full(x + l, row);
                m &= m - 1;
            }
        }
        x += LANES8;
    }
    for x in x..w - b {
        let i = y * w + x;
        let (hi, lo) = (d[i].saturating_add(t), d[i].saturating_sub(t));
        let at = |k: usize| d[(i as isize + offs[k]) as usize];
        let (p0, p4, p8, p12) = (at(0), at(4), at(8), at(12));
        let bright = (p0 > hi) as u8 + (p4 > hi) as u8 + (p8 > hi) as u8 + (p12 > hi) as u8;
        let dark = (p0 < lo) as u8 + (p4 < lo) as u8 + (p8 < lo) as u8 + (p12 < lo) as u8;
        if bright >= 2 || dark >= 2 {
            full(x, row);
        }
    }
}

/// The FAST score map (levels, 0 where no corner) of the one-channel 8-bit `img` at threshold
/// `t` levels, at least `border` (and 3) pixels from the edges, rows in parallel.
pub fn fast_scores8(
    img: &Image8,
    t: u8,
    border: usize,
    stop: Stop<'_>,
) -> Result<Vec<u8>, KernelError> {
    if img.channels() != 1 {
        return Err(KernelError::invalid("image", "FAST needs one channel"));
    }
    let (w, h) = img.dims();
    let b = border.max(3);
    let mut scores = vec![0u8; w * h];
    if w <= 2 * b || h <= 2 * b {
        return Ok(scores);
    }
    let d = img.data();
    let offs: [isize; 16] = CIRCLE.map(|(dx, dy)| dy * w as isize + dx);
    // Bands of rows: a row alone is too small a task for rayon on the coarse levels.
    let band = 8usize;
    scores[b * w..(h - b) * w]
        .par_chunks_mut(band * w)
        .enumerate()
        .try_for_each(|(i, rows)| {
            stop.check()?;
            for (j, row) in rows.chunks_mut(w).enumerate() {
                Isa::Avx512.run(
                    #[inline(always)]
                    || fast_row8(d, w, b + i * band + j, b, t, &offs, row),
                );
            }
            Ok(())
        })?;
    Ok(scores)
}

/// FAST-9 corners of the one-channel 8-bit `img` at threshold `t` levels, suppressed to 3 x 3
/// maxima, at least `border` (and 3) pixels from the edges, in raster order; scores in unit
/// intensity (`levels / 255`).
pub fn fast_corners8(
    img: &Image8,
    t: u8,
    border: usize,
    stop: Stop<'_>,
) -> Result<Vec<Corner>, KernelError> {
    let s = fast_scores8(img, t, border, stop)?;
    Ok(non_maximum_suppression_by(
        &s,
        img.width(),
        img.height(),
        |v| f32::from(v) / 255.0,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::geometry::rng::Rng;

    fn noise8(w: usize, h: usize, seed: u64) -> Image8 {
        let mut r = Rng::new(seed);
        Image8::from_vec(w, h, 1, (0..w * h).map(|_| r.below(256) as u8).collect()).unwrap()
    }

    /// The definition, literally: some start of 9 contiguous circle pixels all above / below.
    fn is_corner_reference(img: &Image8, x: usize, y: usize, t: i32) -> bool {
        let w = img.width();
        let c = i32::from(img.data()[y * w + x]);
        let v: Vec<i32> = CIRCLE
            .iter()
            .map(|&(dx, dy)| {
                i32::from(img.data()[(y as isize + dy) as usize * w + (x as isize + dx) as usize])
            })
            .collect();
        (0..16).any(|s| (0..9).all(|k| v[(s + k) % 16] > c + t))
            || (0..16).any(|s| (0..9).all(|k| v[(s + k) % 16] < c - t))
    }

    /// The score by its definition: the largest `t` keeping the corner, plus one.
    fn score_reference(img: &Image8, x: usize, y: usize) -> u8 {
        (0..=255)
            .rev()
            .find(|&t| is_corner_reference(img, x, y, t - 1))
            .unwrap_or(0) as u8
    }

    #[test]
    fn threshold_in_levels() {
        assert_eq!(fast_threshold8(20.0 / 255.0), 20);
        assert_eq!(fast_threshold8(1.0), 255);
        assert_eq!(fast_threshold8(0.001), 0);
        assert_eq!(fast_threshold8(20.5 / 255.0), 20);
    }

    #[test]
    #[allow(clippy::needless_range_loop)] // x indexes the image and the row alike
    fn rows_equal_the_definition_on_every_tier_and_width() {
        // Widths around the pre-test's lane count (a tail only, one step, steps and a tail),
        // thresholds that pass many pixels and few, a smooth image with plateaus too.
        for (w, h, seed) in [
            (7, 7, 1),
            (8, 9, 2),
            (70, 10, 3),
            (71, 11, 4),
            (140, 8, 5),
            (201, 9, 6),
        ] {
            let mut imgs = vec![noise8(w, h, seed)];
            imgs.push(
                Image8::from_vec(
                    w,
                    h,
                    1,
                    imgs[0].data().iter().map(|v| v / 64 * 60).collect(),
                )
                .unwrap(),
            );
            for img in &imgs {
                let d = img.data();
                let offs: [isize; 16] = CIRCLE.map(|(dx, dy)| dy * w as isize + dx);
                for t in [0u8, 5, 40, 200, 255] {
                    for isa in crate::kernels::cpu::available() {
                        for y in 3..h - 3 {
                            let mut row = vec![0u8; w];
                            isa.run(|| fast_row8(d, w, y, 3, t, &offs, &mut row));
                            for x in 0..w {
                                let want = if (3..w - 3).contains(&x)
                                    && is_corner_reference(img, x, y, i32::from(t))
                                {
                                    score_reference(img, x, y)
                                } else {
                                    0
                                };
                                assert_eq!(row[x], want, "{isa:?} {w}x{h} ({x}, {y}) t {t}");
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn maps_borders_and_tiny_images() {
        let img = noise8(90, 37, 9);
        let s = fast_scores8(&img, 10, 16, Stop::never()).unwrap();
        let mut n = 0;
        for y in 0..37 {
            for x in 0..90 {
                let inside = (16..74).contains(&x) && (16..21).contains(&y);
                let want = if inside && is_corner_reference(&img, x, y, 10) {
                    score_reference(&img, x, y)
                } else {
                    0
                };
                assert_eq!(s[y * 90 + x], want, "({x}, {y})");
                n += usize::from(want > 0);
            }
        }
        assert!(n > 20, "{n}");
        for (w, h) in [(1, 1), (6, 6), (7, 7), (0, 0)] {
            let img = Image8::filled(w, h, 1, 7);
            let s = fast_scores8(&img, 10, 3, Stop::never()).unwrap();
            assert!(s.iter().all(|&v| v == 0));
            assert!(
                fast_corners8(&img, 10, 3, Stop::never())
                    .unwrap()
                    .is_empty()
            );
        }
        assert!(fast_scores8(&Image8::filled(9, 9, 3, 0), 1, 3, Stop::never()).is_err());
    }

    #[test]
    fn a_bright_square_has_corners_at_its_corners() {
        let mut img = Image8::filled(40, 40, 1, 0);
        for y in 10..30 {
            for x in 10..30 {
                img.data_mut()[y * 40 + x] = 255;
            }
        }
        let c = fast_corners8(&img, 50, 3, Stop::never()).unwrap();
        assert_eq!(c.len(), 4, "{c:?}");
        for k in &c {
            assert!(k.score > 50.0 / 255.0, "{k:?}");
            assert!(
                (k.x as i32 - 10).abs().min((k.x as i32 - 29).abs()) <= 2,
                "{k:?}"
            );
            assert!(
                (k.y as i32 - 10).abs().min((k.y as i32 - 29).abs()) <= 2,
                "{k:?}"
            );
        }
    }
}
