//! Median of large squares on bytes in constant time per pixel (Perreault & Hebert 2007).
//!
//! Each column keeps a histogram of the `n` samples of the window's rows (256 fine bins and 16
//! coarse bins of 16 levels); moving down a row removes the top sample and adds the new bottom
//! one in every column. Along a row the kernel's coarse histogram is updated by adding the
//! entering column and subtracting the leaving one; the median's coarse bin is found by
//! accumulating coarse counts up to rank `n^2 / 2`, then only that bin's 16 fine counts are
//! summed, lazily (a fine kernel histogram is brought up to date from the columns it missed,
//! or rebuilt when more than half of them changed).

use super::planes::Plane;

/// Perreault & Hebert constant-time median of an `n x n` square over output rows `y0..y0 +
/// rows` of a padded `u8` plane.
pub(super) fn median_ctmf_band(p: &Plane<u8>, n: usize, y0: usize, out: &mut [u8], ow: usize) {
    let pw = p.w;
    let mut fine = vec![0u16; pw * 256];
    let mut coarse = vec![0u16; pw * 16];
    for j in 0..n {
        for (x, &v) in p.row(y0 + j).iter().enumerate() {
            fine[x * 256 + v as usize] += 1;
            coarse[x * 16 + (v >> 4) as usize] += 1;
        }
    }
    let t = ((n * n) / 2) as u16;
    for (yy, o) in out.chunks_exact_mut(ow).enumerate() {
        let y = y0 + yy;
        if yy > 0 {
            let (old, new) = (p.row(y - 1), p.row(y + n - 1));
            for (x, (&a, &b)) in old.iter().zip(new).enumerate() {
                fine[x * 256 + a as usize] -= 1;
                coarse[x * 16 + (a >> 4) as usize] -= 1;
                fine[x * 256 + b as usize] += 1;
                coarse[x * 16 + (b >> 4) as usize] += 1;
            }
        }
        let mut hc = [0u16; 16];
        for c in coarse[..n * 16].chunks_exact(16) {
            for (a, &b) in hc.iter_mut().zip(c) {
                *a += b;
            }
        }
        let mut hf = [[0u16; 16]; 16];
        let mut last = [usize::MAX; 16];
        for (x, d) in o.iter_mut().enumerate() {
            if x > 0 {
                let add = &coarse[(x + n - 1) * 16..(x + n) * 16];
                let sub = &coarse[(x - 1) * 16..x * 16];
                for ((a, &p1), &m1) in hc.iter_mut().zip(add).zip(sub) {
                    *a = *a + p1 - m1;
                }
            }
            let mut acc = 0u16;
            let mut b = 0;
            while acc + hc[b] <= t {
                acc += hc[b];
                b += 1;
            }
            let hb = &mut hf[b];
            if last[b] == usize::MAX || 2 * (x - last[b]) >= n {
                *hb = [0; 16];
                for c in x..x + n {
                    let f = &fine[c * 256 + b * 16..c * 256 + b * 16 + 16];
                    for (a, &v) in hb.iter_mut().zip(f) {
                        *a += v;
                    }
                }
            } else {
                for c in last[b]..x {
                    let f = &fine[c * 256 + b * 16..c * 256 + b * 16 + 16];
                    let g = &fine[(c + n) * 256 + b * 16..(c + n) * 256 + b * 16 + 16];
                    for ((a, &m1), &p1) in hb.iter_mut().zip(f).zip(g) {
                        *a = *a + p1 - m1;
                    }
                }
            }
            last[b] = x;
            let mut i = 0;
            while acc + hb[i] <= t {
                acc += hb[i];
                i += 1;
            }
            *d = (b * 16 + i) as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::filter::footprint::Footprint;
    use crate::kernels::filter::rank::tests::random_u8_image;
    use crate::kernels::filter::rank::{
        RankOp, median_select_row, rank_filter, rank_filter_naive, square_offsets,
    };
    use crate::kernels::testutil::rng;
    use crate::kernels::{Padding, Stop};

    /// The band kernel alone, from several first rows, against per-pixel selection.
    #[test]
    fn bands_match_selection() {
        let mut r = rng(8);
        for n in [7, 9, 15] {
            let (ow, rows) = (23, 11);
            let (pw, ph) = (ow + n - 1, 3 + rows + n - 1);
            let p = Plane {
                w: pw,
                h: ph,
                data: (0..pw * ph).map(|_| (r() % 40 + 100) as u8).collect(),
            };
            for y0 in [0, 1, 3] {
                let mut got = vec![0u8; rows * ow];
                median_ctmf_band(&p, n, y0, &mut got, ow);
                let mut want = vec![0u8; rows * ow];
                for (y, o) in want.chunks_exact_mut(ow).enumerate() {
                    median_select_row(&p, &square_offsets(n), y0 + y, o);
                }
                assert_eq!(got, want, "n {n} y0 {y0}");
            }
        }
    }

    #[test]
    fn constant_time_median_matches_naive() {
        let img = random_u8_image(150, 90, 1, 256, 9);
        for n in [15, 31] {
            let fp = Footprint::square(n).unwrap();
            let op = RankOp::Median;
            let got = rank_filter(&img, op, &fp, Padding::Replicate, Stop::never()).unwrap();
            let want = rank_filter_naive(&img, op, &fp, Padding::Replicate);
            assert_eq!(got, want, "{op:?} {n}");
        }
    }
}
