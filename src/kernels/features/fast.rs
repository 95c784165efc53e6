//! FAST-9 corners (Rosten and Drummond, "Machine learning for high-speed corner detection",
//! ECCV 2006) with 3 x 3 non-maximum suppression.
//!
//! A pixel `p` of intensity `I_p` is a corner when 9 contiguous pixels of the 16 on the
//! Bresenham circle of radius 3 around it are all brighter than `I_p + t` or all darker than
//! `I_p - t`. Its score is the largest `t` for which that still holds (OpenCV's `cornerScore`):
//! the best over the 16 arcs of 9 of the smallest difference along the arc. Corners are kept
//! where the score is a strict maximum of its 3 x 3 neighbourhood (ties broken towards the
//! top-left, so one of a plateau survives), at least `border` pixels from the image's edges.

use rayon::prelude::*;

use crate::kernels::cpu::Isa;
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};

/// Accepted thresholds (intensity units, the image's scale: 8-bit files hold `v / 255`).
pub const FAST_THRESHOLD: Range = Range::above(0.0, 1.0);

/// The 16 circle offsets `(dx, dy)`, clockwise from the top.
pub const CIRCLE: [(isize, isize); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

/// A corner at integer pixel `(x, y)` with its score.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Corner {
    /// Column.
    pub x: usize,
    /// Row.
    pub y: usize,
    /// Detector score (FAST: the largest threshold that keeps it; Harris: the response).
    pub score: f32,
}

/// Whether the 16-bit circular `mask` has 9 contiguous set bits.
#[inline]
fn has_arc9(mask: u32) -> bool {
    let m = mask | (mask << 16);
    let mut r = m & (m >> 1);
    r &= r >> 2;
    r &= r >> 4;
    r &= m >> 8;
    r != 0
}

/// OpenCV's FAST score: the largest `t` keeping `p` a corner (0 when it is none at `t`).
#[inline]
fn score(v: &[f32; 16], c: f32) -> f32 {
    let mut best = 0.0f32;
    for s in 0..16 {
        let (mut lo_b, mut lo_d) = (f32::INFINITY, f32::INFINITY);
        for k in 0..9 {
            let d = v[(s + k) & 15] - c;
            lo_b = lo_b.min(d);
            lo_d = lo_d.min(-d);
        }
        best = best.max(lo_b).max(lo_d);
    }
    best
}

#[allow(clippy::needless_range_loop)] // positions index the source and the score row alike
/// The FAST score map of the one-channel `img` (0 where no corner), rows in parallel.
pub fn fast_scores(
    img: &Image,
    t: f32,
    border: usize,
    stop: Stop<'_>,
) -> Result<Vec<f32>, KernelError> {
    if img.channels() != 1 {
        return Err(KernelError::invalid("image", "FAST needs one channel"));
    }
    FAST_THRESHOLD.check("fast_threshold", t)?;
    let (w, h) = img.dims();
    let b = border.max(3);
    let mut scores = vec![0.0f32; w * h];
    if w <= 2 * b || h <= 2 * b {
        return Ok(scores);
    }
    let d = img.data();
    let offs: [isize; 16] = CIRCLE.map(|(dx, dy)| dy * w as isize + dx);
    scores
        .par_chunks_mut(w)
        .enumerate()
        .skip(b)
        .take(h - 2 * b)
        .try_for_each(|(y, row)| {
            stop.check()?;
            Isa::Avx512.run(
                #[inline(always)]
                || fast_row(d, w, y, b, t, &offs, row),
            );
            Ok(())
        })?;
    Ok(scores)
}

/// Pixels per step of [`fast_row`]'s compass pre-test.
const LANES: usize = 16;

/// Row `y` of [`fast_scores`] into `row`: pixels `b..w - b`, first the compass pre-test (any
/// arc of 9 covers two of the circle's points 0, 4, 8, 12, so a corner has two of them beyond
/// the threshold on one side) [`LANES`] pixels at a time without branches (a loop the compiler
/// vectorises under [`Isa::run`]), then the full test and the score for the pixels that pass.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lanes index the centre row and the compass rows alike
fn fast_row(d: &[f32], w: usize, y: usize, b: usize, t: f32, offs: &[isize; 16], row: &mut [f32]) {
    let full = |x: usize, row: &mut [f32]| {
        let i = (y * w + x) as isize;
        let c = d[i as usize];
        let (hi, lo) = (c + t, c - t);
        let at = |k: usize| d[(i + offs[k]) as usize];
        let mut v = [0.0f32; 16];
        let (mut mb, mut md) = (0u32, 0u32);
        for k in 0..16 {
            v[k] = at(k);
            mb |= ((v[k] > hi) as u32) << k;
            md |= ((v[k] < lo) as u32) << k;
        }
        if has_arc9(mb) || has_arc9(md) {
            row[x] = score(&v, c);
        }
    };
    let compass = |k: usize, x: usize| -> &[f32] {
        let s = (y * w + x) as isize + offs[k];
        &d[s as usize..s as usize + LANES]
    };
    let mut x = b;
    while x + LANES <= w - b {
        let c = &d[y * w + x..y * w + x + LANES];
        let (p0, p4, p8, p12) = (compass(0, x), compass(4, x), compass(8, x), compass(12, x));
        let mut pass = [0u8; LANES];
        for l in 0..LANES {
            let (hi, lo) = (c[l] + t, c[l] - t);
            let bright =
                (p0[l] > hi) as u8 + (p4[l] > hi) as u8 + (p8[l] > hi) as u8 + (p12[l] > hi) as u8;
            let dark =
                (p0[l] < lo) as u8 + (p4[l] < lo) as u8 + (p8[l] < lo) as u8 + (p12[l] < lo) as u8;
            pass[l] = (bright >= 2) as u8 | (dark >= 2) as u8;
        }
        if pass != [0; LANES] {
            for l in 0..LANES {
                if pass[l] != 0 {
                    full(x + l, row);
                }
            }
        }
        x += LANES;
    }
    for x in x..w - b {
        let i = y * w + x;
        let (hi, lo) = (d[i] + t, d[i] - t);
        let at = |k: usize| d[(i as isize + offs[k]) as usize];
        let (p0, p4, p8, p12) = (at(0), at(4), at(8), at(12));
        let bright = (p0 > hi) as u8 + (p4 > hi) as u8 + (p8 > hi) as u8 + (p12 > hi) as u8;
        let dark = (p0 < lo) as u8 + (p4 < lo) as u8 + (p8 < lo) as u8 + (p12 < lo) as u8;
        if bright >= 2 || dark >= 2 {
            full(x, row);
        }
    }
}

/// Strict 3 x 3 maxima of a score map (ties: the first in raster order wins), as corners.
pub fn non_maximum_suppression(scores: &[f32], w: usize, h: usize) -> Vec<Corner> {
    non_maximum_suppression_by(scores, w, h, |s| s)
}

/// [`non_maximum_suppression`] of a map of any ordered scores (positive: a candidate), each
/// corner's score given by `score`.
pub fn non_maximum_suppression_by<T: Copy + PartialOrd + Default + Sync>(
    scores: &[T],
    w: usize,
    h: usize,
    score: impl Fn(T) -> f32 + Sync,
) -> Vec<Corner> {
    if w < 3 || h < 3 {
        return Vec::new();
    }
    let zero = T::default();
    (1..h - 1)
        .into_par_iter()
        .flat_map_iter(|y| {
            let mut out = Vec::new();
            for x in 1..w - 1 {
                let s = scores[y * w + x];
                if s <= zero {
                    continue;
                }
                let mut keep = true;
                'n: for dy in 0..3 {
                    for dx in 0..3 {
                        if dx == 1 && dy == 1 {
                            continue;
                        }
                        let o = scores[(y + dy - 1) * w + x + dx - 1];
                        // Earlier neighbours win ties.
                        let earlier = dy == 0 || (dy == 1 && dx == 0);
                        if o > s || (earlier && o == s) {
                            keep = false;
                            break 'n;
                        }
                    }
                }
                if keep {
                    out.push(Corner {
                        x,
                        y,
                        score: score(s),
                    });
                }
            }
            out
        })
        .collect()
}

/// FAST-9 corners of the one-channel `img` at threshold `t`, suppressed to 3 x 3 maxima, at
/// least `border` (and 3) pixels from the edges, in raster order.
pub fn fast_corners(
    img: &Image,
    t: f32,
    border: usize,
    stop: Stop<'_>,
) -> Result<Vec<Corner>, KernelError> {
    let s = fast_scores(img, t, border, stop)?;
    Ok(non_maximum_suppression(&s, img.width(), img.height()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition, literally: some start of 9 contiguous circle pixels all above / below.
    fn is_corner_reference(img: &Image, x: usize, y: usize, t: f32) -> bool {
        let c = img.get(x, y, 0);
        let v: Vec<f32> = CIRCLE
            .iter()
            .map(|&(dx, dy)| img.get((x as isize + dx) as usize, (y as isize + dy) as usize, 0))
            .collect();
        (0..16).any(|s| (0..9).all(|k| v[(s + k) % 16] > c + t))
            || (0..16).any(|s| (0..9).all(|k| v[(s + k) % 16] < c - t))
    }

    #[test]
    fn segment_test_matches_the_definition() {
        let img = crate::kernels::testutil::noise(40, 30, 1, 3);
        let t = 0.15;
        let s = fast_scores(&img, t, 3, Stop::never()).unwrap();
        let mut n = 0;
        for y in 3..27 {
            for x in 3..37 {
                let want = is_corner_reference(&img, x, y, t);
                assert_eq!(s[y * 40 + x] > 0.0, want, "({x}, {y})");
                n += want as usize;
                if want {
                    // The score is the largest threshold keeping the corner.
                    let sc = s[y * 40 + x];
                    assert!(sc >= t);
                    assert!(!is_corner_reference(&img, x, y, sc + 1e-4));
                    assert!(is_corner_reference(&img, x, y, sc - 1e-4));
                }
            }
        }
        assert!(n > 10, "{n}");
    }

    #[test]
    #[allow(clippy::needless_range_loop)] // x indexes the image and the row alike
    fn rows_equal_the_definition_on_every_tier_and_width() {
        // Widths around the pre-test's lane count (a tail only, one step, steps and a tail),
        // thresholds that pass many pixels and few.
        for (w, h, seed) in [
            (7, 9, 1),
            (22, 10, 2),
            (23, 11, 3),
            (38, 12, 4),
            (57, 13, 5),
        ] {
            let img = crate::kernels::testutil::noise(w, h, 1, seed);
            let d = img.data();
            let offs: [isize; 16] = CIRCLE.map(|(dx, dy)| dy * w as isize + dx);
            for t in [0.02, 0.2] {
                for isa in crate::kernels::cpu::available() {
                    for y in 3..h - 3 {
                        let mut row = vec![0.0f32; w];
                        isa.run(|| fast_row(d, w, y, 3, t, &offs, &mut row));
                        for x in 0..w {
                            let want =
                                if (3..w - 3).contains(&x) && is_corner_reference(&img, x, y, t) {
                                    let v = CIRCLE.map(|(dx, dy)| {
                                        img.get(
                                            (x as isize + dx) as usize,
                                            (y as isize + dy) as usize,
                                            0,
                                        )
                                    });
                                    score(&v, img.get(x, y, 0))
                                } else {
                                    0.0
                                };
                            assert_eq!(row[x], want, "{isa:?} {w}x{h} ({x}, {y}) t {t}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn a_bright_square_has_corners_at_its_corners() {
        let img = Image::from_fn(40, 40, 1, |x, y, _| {
            if (10..30).contains(&x) && (10..30).contains(&y) {
                1.0
            } else {
                0.0
            }
        });
        let c = fast_corners(&img, 0.2, 3, Stop::never()).unwrap();
        assert_eq!(c.len(), 4, "{c:?}");
        for k in &c {
            // Equal scores along the corner's edges: the first in raster order is kept.
            assert!(
                (k.x as i32 - 10).abs().min((k.x as i32 - 29).abs()) <= 2,
                "{k:?}"
            );
            assert!(
                (k.y as i32 - 10).abs().min((k.y as i32 - 29).abs()) <= 2,
                "{k:?}"
            );
        }
        assert!(
            fast_corners(&Image::filled(20, 20, 1, 0.5), 0.1, 3, Stop::never())
                .unwrap()
                .is_empty()
        );
    }
}
