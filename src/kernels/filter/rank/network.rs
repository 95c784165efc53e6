//! Medians of 3x3 and 5x5 squares by sorting networks: Paeth's 19-exchange network for 9
//! samples and Devillard's 99-exchange one for 25, evaluated on vectors of `L` lanes (`L`
//! consecutive output pixels at once), so each compare-exchange is a vector min and max.
//! The comparator lists are checked exhaustively by the 0-1 principle; stereo's 3x3 median
//! reuses [`MED9`].

use super::planes::Plane;
use super::{Sample, median_select_row, square_offsets};

/// Compare-exchange of two lane vectors: `a <- min, b <- max`.
#[inline(always)]
fn cx<T: Sample, const L: usize, const N: usize>(p: &mut [[T; L]; N], i: usize, j: usize) {
    let (a, b) = (p[i], p[j]);
    let mut lo = a;
    let mut hi = b;
    for k in 0..L {
        lo[k] = a[k].mn(b[k]);
        hi[k] = a[k].mx(b[k]);
    }
    p[i] = lo;
    p[j] = hi;
}

macro_rules! network {
    ($pairs:ident, $func:ident, $n:expr, $mid:expr, [$(($a:expr, $b:expr)),* $(,)?]) => {
        /// The comparator list (checked by the 0-1 principle test; stereo's median reuses it).
        #[allow(dead_code)]
        pub(crate) const $pairs: &[(usize, usize)] = &[$(($a, $b)),*];
        /// Leaves the median of the lanes' `$n` values in vector `$mid`.
        #[inline(always)]
        fn $func<T: Sample, const L: usize>(p: &mut [[T; L]; 25]) {
            $( cx(p, $a, $b); )*
        }
    };
}

// Paeth's 3x3 median (19 exchanges), median in p[4].
network!(
    MED9,
    med9,
    9,
    4,
    [
        (1, 2),
        (4, 5),
        (7, 8),
        (0, 1),
        (3, 4),
        (6, 7),
        (1, 2),
        (4, 5),
        (7, 8),
        (0, 3),
        (5, 8),
        (4, 7),
        (3, 6),
        (1, 4),
        (2, 5),
        (4, 7),
        (4, 2),
        (6, 4),
        (4, 2),
    ]
);

// Devillard's 5x5 median (99 exchanges), median in p[12].
network!(
    MED25,
    med25,
    25,
    12,
    [
        (0, 1),
        (3, 4),
        (2, 4),
        (2, 3),
        (6, 7),
        (5, 7),
        (5, 6),
        (9, 10),
        (8, 10),
        (8, 9),
        (12, 13),
        (11, 13),
        (11, 12),
        (15, 16),
        (14, 16),
        (14, 15),
        (18, 19),
        (17, 19),
        (17, 18),
        (21, 22),
        (20, 22),
        (20, 21),
        (23, 24),
        (2, 5),
        (3, 6),
        (0, 6),
        (0, 3),
        (4, 7),
        (1, 7),
        (1, 4),
        (11, 14),
        (8, 14),
        (8, 11),
        (12, 15),
        (9, 15),
        (9, 12),
        (13, 16),
        (10, 16),
        (10, 13),
        (20, 23),
        (17, 23),
        (17, 20),
        (21, 24),
        (18, 24),
        (18, 21),
        (19, 22),
        (8, 17),
        (9, 18),
        (0, 18),
        (0, 9),
        (10, 19),
        (1, 19),
        (1, 10),
        (11, 20),
        (2, 20),
        (2, 11),
        (12, 21),
        (3, 21),
        (3, 12),
        (13, 22),
        (4, 22),
        (4, 13),
        (14, 23),
        (5, 23),
        (5, 14),
        (15, 24),
        (6, 24),
        (6, 15),
        (7, 16),
        (7, 19),
        (13, 21),
        (15, 23),
        (7, 13),
        (7, 15),
        (1, 9),
        (3, 11),
        (5, 17),
        (11, 17),
        (9, 17),
        (4, 10),
        (6, 12),
        (7, 14),
        (4, 6),
        (4, 7),
        (12, 14),
        (10, 14),
        (6, 7),
        (10, 12),
        (6, 10),
        (6, 17),
        (12, 17),
        (7, 17),
        (7, 10),
        (12, 18),
        (7, 12),
        (10, 18),
        (12, 20),
        (10, 20),
        (10, 12),
    ]
);

/// Median of an `S x S` square (`S` = 3 or 5) by a sorting network on `L` lanes: output row
/// `y` of a padded plane (padded by `S / 2` on each side), into `o`.
#[inline(always)]
fn median_net_row<T: Sample, const L: usize, const S: usize>(p: &Plane<T>, y: usize, o: &mut [T]) {
    let ow = o.len();
    if ow < L {
        median_select_row(p, &square_offsets(S), y, o);
        return;
    }
    let rows: [&[T]; S] = std::array::from_fn(|dy| p.row(y + dy));
    let mut v = [[T::default(); L]; 25];
    let mut x0 = 0;
    loop {
        let x = x0.min(ow - L);
        for dy in 0..S {
            let r = &rows[dy][x..x + L + S - 1];
            for dx in 0..S {
                v[dy * S + dx].copy_from_slice(&r[dx..dx + L]);
            }
        }
        let m = if S == 3 {
            med9(&mut v);
            v[4]
        } else {
            med25(&mut v);
            v[12]
        };
        o[x..x + L].copy_from_slice(&m);
        if x + L >= ow {
            break;
        }
        x0 += L;
    }
}

/// Sorting-network medians of output rows `y0..` (band `chunk`, width `ow`).
#[inline(always)]
pub(super) fn median_net_band<T: Sample, const L: usize>(
    p: &Plane<T>,
    n: usize,
    y0: usize,
    chunk: &mut [T],
    ow: usize,
) {
    for (yy, o) in chunk.chunks_exact_mut(ow).enumerate() {
        if n == 3 {
            median_net_row::<T, L, 3>(p, y0 + yy, o);
        } else {
            median_net_row::<T, L, 5>(p, y0 + yy, o);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::rng;

    /// 0-1 principle: a comparator network selects the median of all inputs iff it does for
    /// every 0-1 input. 64 inputs at a time as bits of a `u64`.
    fn check_network(pairs: &[(usize, usize)], n: usize, mid: usize) {
        let total: u64 = 1 << n;
        let mut base = 0u64;
        while base < total {
            let mut v = vec![0u64; n];
            let lanes = (total - base).min(64);
            for l in 0..lanes {
                let word = base + l;
                for (i, vi) in v.iter_mut().enumerate() {
                    *vi |= ((word >> i) & 1) << l;
                }
            }
            for &(a, b) in pairs {
                assert!(a < n && b < n);
                let (x, y) = (v[a], v[b]);
                v[a] = x & y;
                v[b] = x | y;
            }
            for l in 0..lanes {
                let ones = (base + l).count_ones() as usize;
                // The median (rank mid of n, ascending) is 1 iff more than mid zeros... i.e.
                // iff ones >= n - mid.
                let expect = (ones >= n - mid) as u64;
                assert_eq!((v[mid] >> l) & 1, expect, "input {:b}", base + l);
            }
            base += 64;
        }
    }

    #[test]
    fn median_networks_are_correct() {
        check_network(MED9, 9, 4);
        check_network(MED25, 25, 12);
    }

    /// Every output width (below, at and above the lane count, with a last overlapping vector)
    /// against per-pixel selection, on bytes and floats.
    #[test]
    fn network_rows_match_selection() {
        let mut r = rng(21);
        for n in [3, 5] {
            for ow in [1, 7, 8, 9, 31, 32, 33, 70] {
                let (pw, ph) = (ow + n - 1, 4 + n - 1);
                let p8 = Plane {
                    w: pw,
                    h: ph,
                    data: (0..pw * ph).map(|_| r() as u8).collect::<Vec<u8>>(),
                };
                let pf = Plane {
                    w: pw,
                    h: ph,
                    data: p8
                        .data
                        .iter()
                        .map(|&v| f32::from(v) * 0.37 - 11.0)
                        .collect(),
                };
                let mut got8 = vec![0u8; 4 * ow];
                let mut want8 = vec![0u8; 4 * ow];
                median_net_band::<u8, 32>(&p8, n, 0, &mut got8, ow);
                let mut gotf = vec![0f32; 4 * ow];
                let mut wantf = vec![0f32; 4 * ow];
                median_net_band::<f32, 8>(&pf, n, 0, &mut gotf, ow);
                for y in 0..4 {
                    let o = y * ow..(y + 1) * ow;
                    median_select_row(&p8, &square_offsets(n), y, &mut want8[o.clone()]);
                    median_select_row(&pf, &square_offsets(n), y, &mut wantf[o]);
                }
                assert_eq!(got8, want8, "{n}x{n}, width {ow}");
                assert_eq!(gotf, wantf, "{n}x{n}, width {ow}");
            }
        }
    }
}
