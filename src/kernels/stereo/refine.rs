//! Disparity selection and refinement: winner-takes-all with uniqueness, the right-view map from
//! the same aggregated volume, left-right check with occlusion/mismatch labelling, speckle
//! removal, iterative region voting, hole filling, sub-pixel parabola fit and median filter.
//!
//! Disparities here are labels `k = d - min_disparity` in `0..ndisp`.

use rayon::iter::IndexedParallelIterator;

use super::aggregate::Arms;
use crate::kernels::cpu::Isa;

/// Pixel states after the checks.
pub(crate) const VALID: u8 = 0;
/// Fails the left-right check and no right pixel claims it: occluded in the right view.
pub(crate) const OCCLUDED: u8 = 1;
/// Fails a check (left-right, uniqueness, speckle) but is not occluded.
pub(crate) const MISMATCH: u8 = 2;

/// Winner-takes-all over an aggregated volume `s` (`[y][x][k]`).
///
/// Returns `(left labels, right labels, unique)`: `unique[p]` is false when some label `k'` with
/// `|k' - k| > 1` has `s(k') (1 - ratio) < s(k)` (OpenCV's uniqueness test; `ratio = 0` disables
/// it). The right-view label of right pixel `xr` is `argmin_k s(xr + min_d + k, k)` over the
/// labels whose left pixel is inside the image (`-1` if none). Ties go to the smallest label in
/// both views.
pub(crate) fn wta(
    s: &[u16],
    w: usize,
    h: usize,
    nd: usize,
    min_d: i32,
    ratio: f32,
) -> (Vec<i32>, Vec<i32>, Vec<bool>) {
    use rayon::prelude::*;
    wta_by_rows(w, h, s.par_chunks(w * nd), |srow, l, r, u| {
        wta_row(srow, nd, min_d, ratio, l, r, u)
    })
}

/// [`wta`] of the volume `s + add` (the two SGM sweeps' sums), which it leaves in `s`: each row
/// is summed just before its winners are taken, while it is in cache.
pub(crate) fn wta_sum(
    s: &mut [u16],
    add: &[u16],
    w: usize,
    h: usize,
    nd: usize,
    min_d: i32,
    ratio: f32,
) -> (Vec<i32>, Vec<i32>, Vec<bool>) {
    use rayon::prelude::*;
    let rows = s.par_chunks_mut(w * nd).zip(add.par_chunks(w * nd));
    wta_by_rows(w, h, rows, |(srow, arow), l, r, u| {
        for (a, &b) in srow.iter_mut().zip(arow) {
            *a += b;
        }
        wta_row(srow, nd, min_d, ratio, l, r, u)
    })
}

/// The three maps of [`wta`] (`w x h`), filled row by row in parallel: `row(item, left, right,
/// unique)` gets the `y`-th item of `rows` with row `y` of each map.
fn wta_by_rows<I: IndexedParallelIterator>(
    w: usize,
    h: usize,
    rows: I,
    row: impl Fn(I::Item, &mut [i32], &mut [i32], &mut [bool]) + Sync + Send,
) -> (Vec<i32>, Vec<i32>, Vec<bool>) {
    use rayon::prelude::*;
    let (mut left, mut right, mut unique) = (vec![0; w * h], vec![-1; w * h], vec![true; w * h]);
    left.par_chunks_mut(w)
        .zip(right.par_chunks_mut(w))
        .zip(unique.par_chunks_mut(w))
        .zip(rows)
        .for_each(|(((l, r), u), item)| row(item, l, r, u));
    (left, right, unique)
}

/// [`wta`] of one row `srow` (`w` pixels of `nd` labels) into the rows of the three maps.
fn wta_row(
    srow: &[u16],
    nd: usize,
    min_d: i32,
    ratio: f32,
    lrow: &mut [i32],
    rrow: &mut [i32],
    urow: &mut [bool],
) {
    let w = lrow.len();
    // Right view: the smallest key `(cost << 16) | label` of every right pixel.
    let mut rkey = vec![u32::MAX; w];
    Isa::Avx512.run(
        #[inline(always)]
        || {
            for (x, (sp, (l, u))) in srow
                .chunks_exact(nd)
                .zip(lrow.iter_mut().zip(urow.iter_mut()))
                .enumerate()
            {
                let key = sp
                    .iter()
                    .zip(0u32..)
                    .map(|(&v, k)| (u32::from(v) << 16) | k)
                    .fold(u32::MAX, u32::min);
                let (best, bv) = ((key & 0xffff) as usize, (key >> 16) as u16);
                *l = best as i32;
                // Labels whose right pixel `xr = x - min_d - k` is inside `0..w`: slot `j` of
                // `rkey[xr0..]` takes label `hi - j`.
                let top = x as i64 - i64::from(min_d);
                let (lo, hi) = ((top - w as i64 + 1).max(0), top.min(nd as i64 - 1));
                if lo <= hi {
                    let (lo, hi) = (lo as usize, hi as usize);
                    let xr0 = (top - hi as i64) as usize;
                    let labels = &sp[lo..=hi];
                    let slots = &mut rkey[xr0..xr0 + labels.len()];
                    for (j, (r, &v)) in slots.iter_mut().zip(labels.iter().rev()).enumerate() {
                        *r = (*r).min((u32::from(v) << 16) | (hi - j) as u32);
                    }
                }
                if ratio > 0.0 {
                    // `v (1 - ratio) < best` for some far label iff it holds for the smallest
                    // far cost (the product is monotone in `v`).
                    let below = sp[..best.saturating_sub(1)]
                        .iter()
                        .fold(u16::MAX, |m, &v| m.min(v));
                    let above = sp
                        .get(best + 2..)
                        .unwrap_or(&[])
                        .iter()
                        .fold(u16::MAX, |m, &v| m.min(v));
                    let has_far = best >= 2 || best + 2 < nd;
                    *u = !(has_far && f32::from(below.min(above)) * (1.0 - ratio) < f32::from(bv));
                }
            }
        },
    );
    for (r, &k) in rrow.iter_mut().zip(&rkey) {
        *r = if k == u32::MAX {
            -1
        } else {
            (k & 0xffff) as i32
        };
    }
}

/// Left-right check: a left label `k` at `x` is consistent when the right pixel
/// `xr = x - min_d - k` exists and `|right[xr] - k| <= tol`. Inconsistent pixels are
/// [`MISMATCH`] when some label `k'` has `right[x - min_d - k'] == k'` (another match claims the
/// pixel), [`OCCLUDED`] otherwise (Mei et al. 2011).
pub(crate) fn lr_check(
    left: &[i32],
    right: &[i32],
    w: usize,
    nd: usize,
    min_d: i32,
    tol: i32,
    state: &mut [u8],
) {
    use rayon::prelude::*;
    state
        .par_chunks_mut(w)
        .zip(left.par_chunks(w))
        .zip(right.par_chunks(w))
        .for_each(|((st, lrow), rrow)| {
            for (x, (s, &k)) in st.iter_mut().zip(lrow).enumerate() {
                let xr = x as i64 - i64::from(min_d) - i64::from(k);
                let ok = xr >= 0 && (xr as usize) < w && (rrow[xr as usize] - k).abs() <= tol;
                if ok {
                    continue;
                }
                let claimed = (0..nd as i64).any(|kk| {
                    let xr = x as i64 - i64::from(min_d) - kk;
                    xr >= 0 && (xr as usize) < w && i64::from(rrow[xr as usize]) == kk
                });
                *s = if claimed { MISMATCH } else { OCCLUDED };
            }
        });
}

/// Marks as [`MISMATCH`] the 4-connected components of valid pixels (neighbours joined when
/// their labels differ by at most `range`) with fewer than `max_size` pixels.
pub(crate) fn remove_speckles(
    lab: &[i32],
    w: usize,
    h: usize,
    max_size: usize,
    range: i32,
    state: &mut [u8],
) {
    if max_size == 0 {
        return;
    }
    let n = w * h;
    let mut comp = vec![u32::MAX; n];
    let mut stack = Vec::new();
    let mut members = Vec::new();
    for seed in 0..n {
        if state[seed] != VALID || comp[seed] != u32::MAX {
            continue;
        }
        comp[seed] = seed as u32;
        stack.push(seed);
        members.clear();
        while let Some(p) = stack.pop() {
            members.push(p);
            let (x, y) = (p % w, p / w);
            let mut visit = |q: usize| {
                if state[q] == VALID && comp[q] == u32::MAX && (lab[q] - lab[p]).abs() <= range {
                    comp[q] = seed as u32;
                    stack.push(q);
                }
            };
            if x > 0 {
                visit(p - 1);
            }
            if x + 1 < w {
                visit(p + 1);
            }
            if y > 0 {
                visit(p - w);
            }
            if y + 1 < h {
                visit(p + w);
            }
        }
        if members.len() < max_size {
            for &p in &members {
                state[p] = MISMATCH;
            }
        }
    }
}

/// Iterative region voting (Mei et al. 2011): an invalid pixel takes the most frequent valid label
/// of its cross support region when that region holds more than `min_votes` valid pixels and the
/// winner has more than `min_ratio` of the votes. Updated pixels count as valid in later rounds.
/// Returns how many pixels were updated.
#[allow(clippy::too_many_arguments)]
pub(crate) fn region_voting(
    lab: &mut [i32],
    state: &mut [u8],
    arms: &Arms,
    w: usize,
    nd: usize,
    iterations: usize,
    min_votes: usize,
    min_ratio: f32,
) -> usize {
    let mut updated = 0;
    let mut hist = vec![0u32; nd];
    for _ in 0..iterations {
        let mut changes = Vec::new();
        for p in 0..lab.len() {
            if state[p] == VALID {
                continue;
            }
            let (x, y) = (p % w, p / w);
            hist.iter_mut().for_each(|v| *v = 0);
            let mut total = 0usize;
            for yy in y - arms.up[p] as usize..=y + arms.down[p] as usize {
                let q = yy * w + x;
                for xx in x - arms.left[q] as usize..=x + arms.right[q] as usize {
                    let r = yy * w + xx;
                    if state[r] == VALID {
                        hist[lab[r] as usize] += 1;
                        total += 1;
                    }
                }
            }
            if total <= min_votes {
                continue;
            }
            let (best, &bv) = hist.iter().enumerate().max_by_key(|&(_, v)| *v).unwrap();
            if bv as f32 > min_ratio * total as f32 {
                changes.push((p, best as i32));
            }
        }
        if changes.is_empty() {
            break;
        }
        updated += changes.len();
        for (p, k) in changes {
            lab[p] = k;
            state[p] = VALID;
        }
    }
    updated
}

/// The 16 search directions of [`fill_holes`].
const DIRS: [(i32, i32); 16] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (-1, 1),
    (1, -1),
    (-1, -1),
    (2, 1),
    (-2, 1),
    (2, -1),
    (-2, -1),
    (1, 2),
    (-1, 2),
    (1, -2),
    (-1, -2),
];

/// Hole filling: every invalid pixel looks along 16 directions for the nearest valid pixel and
/// takes the smallest found label (the background side). With `by_colour`, mismatches (not
/// occlusions) take instead the label of the found pixel whose colour is closest. Ties go to the
/// earlier direction of [`DIRS`]. Pixels with no valid pixel in any direction take label 0.
/// Works from the labels before filling (no cascade).
///
/// The nearest valid pixel along direction `d` is found for every pixel at once by the recurrence
/// `near(p) = p + d` if `p + d` is valid, else `near(p + d)` (none outside the image), run in the
/// order that computes `p + d` before `p`; the two halves of [`DIRS`] run on two workers and
/// their winners are merged in direction order.
pub(crate) fn fill_holes(
    lab: &mut [i32],
    state: &[u8],
    img: &[u8],
    c: usize,
    w: usize,
    h: usize,
    by_colour: bool,
) {
    if state.iter().all(|&s| s == VALID) {
        return;
    }
    let src = lab.to_vec();
    let (first, second) = DIRS.split_at(DIRS.len() / 2);
    let run = |dirs: &[(i32, i32)]| nearest_keys(&src, state, img, c, w, h, by_colour, dirs);
    let (a, b) = rayon::join(|| run(first), || run(second));
    for (p, o) in lab.iter_mut().enumerate() {
        if state[p] != VALID {
            // `u32::MAX` keys (nothing found) never win; with nothing found anywhere, label 0.
            *o = if b[p].0 < a[p].0 { b[p].1 } else { a[p].1 };
        }
    }
}

/// Marks "no pixel" in [`nearest_keys`]' recurrence.
const NONE: u32 = u32::MAX;

/// Per pixel, the `(key, label)` of [`fill_holes`]' winner over the directions `dirs` (earlier
/// ones win ties), `(u32::MAX, 0)` where none has a valid pixel; filled for invalid pixels only.
#[allow(clippy::too_many_arguments)]
fn nearest_keys(
    src: &[i32],
    state: &[u8],
    img: &[u8],
    c: usize,
    w: usize,
    h: usize,
    by_colour: bool,
    dirs: &[(i32, i32)],
) -> Vec<(u32, i32)> {
    let n = w * h;
    let mut best = vec![(u32::MAX, 0i32); n];
    let mut near = vec![NONE; n];
    let colour = |p: usize| &img[p * c..p * c + c];
    for &(dx, dy) in dirs {
        // Rows in the order that has row `y + dy` done before row `y`; along a row when `dy = 0`.
        for i in 0..h {
            let y = if dy > 0 { h - 1 - i } else { i };
            let yy = y as i64 + i64::from(dy);
            let row = y * w..(y + 1) * w;
            if !(0..h as i64).contains(&yy) {
                near[row].fill(NONE);
                continue;
            }
            let qrow = yy as usize * w;
            let at = |near: &[u32], x: usize| -> u32 {
                let xx = x as i64 + i64::from(dx);
                if !(0..w as i64).contains(&xx) {
                    return NONE;
                }
                let q = qrow + xx as usize;
                if state[q] == VALID { q as u32 } else { near[q] }
            };
            if dx > 0 && dy == 0 {
                for x in (0..w).rev() {
                    near[y * w + x] = at(&near, x);
                }
            } else {
                for x in 0..w {
                    near[y * w + x] = at(&near, x);
                }
            }
        }
        for (p, b) in best.iter_mut().enumerate() {
            let q = near[p];
            if state[p] == VALID || q == NONE {
                continue;
            }
            let q = q as usize;
            let key = if !by_colour || state[p] == OCCLUDED {
                src[q] as u32
            } else {
                colour(p)
                    .iter()
                    .zip(colour(q))
                    .map(|(&a, &b)| u32::from(a.abs_diff(b)))
                    .sum()
            };
            if key < b.0 {
                *b = (key, src[q]);
            }
        }
    }
    best
}

/// Slow reference of [`fill_holes`]: the label it gives the invalid pixel `p`, by walking each
/// direction from `p`.
#[cfg(test)]
pub(crate) fn fill_one<'a>(
    p: usize,
    src: &[i32],
    state: &[u8],
    colour: &impl Fn(usize) -> &'a [u8],
    w: usize,
    h: usize,
    by_colour: bool,
) -> i32 {
    {
        let (x, y) = ((p % w) as i32, (p / w) as i32);
        let mut best: Option<(u32, i32)> = None;
        for &(dx, dy) in &DIRS {
            let (mut qx, mut qy) = (x + dx, y + dy);
            while qx >= 0 && qy >= 0 && qx < w as i32 && qy < h as i32 {
                let q = qy as usize * w + qx as usize;
                if state[q] == VALID {
                    let key = if !by_colour || state[p] == OCCLUDED {
                        src[q] as u32
                    } else {
                        colour(p)
                            .iter()
                            .zip(colour(q))
                            .map(|(&a, &b)| u32::from(a.abs_diff(b)))
                            .sum()
                    };
                    if best.is_none_or(|(bk, _)| key < bk) {
                        best = Some((key, src[q]));
                    }
                    break;
                }
                qx += dx;
                qy += dy;
            }
        }
        best.map_or(0, |(_, k)| k)
    }
}

/// Depth-discontinuity adjustment (Mei et al. 2011): on pixels where the label jumps by more than
/// `jump` from a horizontal neighbour, take the neighbour label (left or right) with the lowest
/// aggregated cost if it is lower than the pixel's own.
pub(crate) fn adjust_discontinuities(lab: &mut [i32], s: &[u16], w: usize, nd: usize, jump: i32) {
    let src = lab.to_vec();
    for p in 0..lab.len() {
        let x = p % w;
        if x == 0 || x + 1 == w {
            continue;
        }
        let k = src[p];
        if (src[p - 1] - k).abs() <= jump && (src[p + 1] - k).abs() <= jump {
            continue;
        }
        let cost = |kk: i32| s[p * nd + kk as usize];
        let mut best = (cost(k), k);
        for kk in [src[p - 1], src[p + 1]] {
            if cost(kk) < best.0 {
                best = (cost(kk), kk);
            }
        }
        lab[p] = best.1;
    }
}

/// Sub-pixel offset of label `k` by a parabola through `s(k-1), s(k), s(k+1)`:
/// `(s(k-1) - s(k+1)) / (2 (s(k-1) - 2 s(k) + s(k+1)))`, clamped to `[-1/2, 1/2]`; `0` at the
/// ends of the range or without positive curvature.
#[inline]
pub(crate) fn parabola(sp: &[u16], k: usize) -> f32 {
    if k == 0 || k + 1 >= sp.len() {
        return 0.0;
    }
    let (a, b, c) = (f32::from(sp[k - 1]), f32::from(sp[k]), f32::from(sp[k + 1]));
    let den = a - 2.0 * b + c;
    if den <= 0.0 {
        return 0.0;
    }
    (0.5 * (a - c) / den).clamp(-0.5, 0.5)
}

/// `size x size` median (odd size) over the finite samples of the window (borders clipped);
/// NaN pixels stay NaN.
pub(crate) fn median_filter(d: &[f32], w: usize, h: usize, size: usize) -> Vec<f32> {
    use rayon::prelude::*;
    let r = size / 2;
    let mut out = d.to_vec();
    out.par_chunks_mut(w).enumerate().for_each(|(y, orow)| {
        let mut buf = Vec::with_capacity(size * size);
        // Interior pixels of 3x3 windows without NaN: a 19-exchange median network over the row.
        let mut done = vec![false; w];
        if size == 3 && y > 0 && y + 1 < h && w > 2 {
            median3_row(d, w, y, &mut orow[1..w - 1], &mut done[1..w - 1]);
        }
        for (x, o) in orow.iter_mut().enumerate() {
            if done[x] || d[y * w + x].is_nan() {
                continue;
            }
            buf.clear();
            for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                let row = &d[yy * w..(yy + 1) * w];
                buf.extend(
                    row[x.saturating_sub(r)..(x + r + 1).min(w)]
                        .iter()
                        .filter(|v| !v.is_nan()),
                );
            }
            let m = buf.len() / 2;
            buf.select_nth_unstable_by(m, f32::total_cmp);
            *o = buf[m];
        }
    });
    out
}

/// 3x3 median of the pixels `1..w - 1` of interior row `y` (into `out`, `done` set) wherever the
/// window has no NaN, by Paeth's 19 compare-exchange network applied across the row (every
/// operation is an element-wise min/max, so it vectorises).
fn median3_row(d: &[f32], w: usize, y: usize, out: &mut [f32], done: &mut [bool]) {
    let n = w - 2;
    let at = |dy: usize, dx: usize| &d[(y + dy - 1) * w + dx..(y + dy - 1) * w + dx + n];
    let mut v: [Vec<f32>; 9] = std::array::from_fn(|i| at(i / 3, i % 3).to_vec());
    let mut ok = vec![true; n];
    for p in &v {
        for (o, &x) in ok.iter_mut().zip(p) {
            *o &= !x.is_nan();
        }
    }
    // Paeth's 3x3 median network, the one the rank filters use (median left in v[4]).
    let net = crate::kernels::filter::rank::network::MED9;
    for &(a, b) in net {
        let (lo, hi) = if a < b {
            let (l, r) = v.split_at_mut(b);
            (&mut l[a], &mut r[0])
        } else {
            let (l, r) = v.split_at_mut(a);
            (&mut r[0], &mut l[b])
        };
        for (p, q) in lo.iter_mut().zip(hi.iter_mut()) {
            let (mn, mx) = if *p < *q { (*p, *q) } else { (*q, *p) };
            *p = mn;
            *q = mx;
        }
    }
    for (((o, dn), &m), &k) in out.iter_mut().zip(done).zip(&v[4]).zip(&ok) {
        if k {
            *o = m;
            *dn = true;
        }
    }
}
