//! Brute-force matching of binary descriptors by Hamming distance, with Lowe's ratio test and
//! a cross-check.
//!
//! For each descriptor of `a` the nearest and second-nearest of `b` are found exhaustively; the
//! pair is kept when `d1 < ratio d2` (ratio 1 disables the test; a unique nearest passes) and
//! `d1 <= max_distance`, and with `cross_check` only when the descriptor of `a` is also the
//! nearest of that of `b` (ties: the lowest index). Rows run in parallel; the cross-check
//! searches `a` only for the descriptors of `b` named by a match that passes the other tests
//! (the same answer as searching for every one, at a fraction of the cost).

use rayon::prelude::*;

use super::orb::{Descriptor, hamming};
use crate::kernels::range::Range;

/// Accepted ratios.
pub const RATIO: Range = Range::above(0.0, 1.0);

/// Settings of [`match_descriptors`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MatchParams {
    /// Lowe's ratio: keep when `d1 < ratio d2`.
    pub ratio: f32,
    /// Keep only mutual nearest neighbours.
    pub cross_check: bool,
    /// Largest Hamming distance kept (bits, of 256).
    pub max_distance: u32,
}

impl Default for MatchParams {
    fn default() -> Self {
        Self {
            ratio: 0.8,
            cross_check: true,
            max_distance: 256,
        }
    }
}

/// A match: indices into `a` and `b`, and the Hamming distance.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DescriptorMatch {
    /// Index in `a`.
    pub a: usize,
    /// Index in `b`.
    pub b: usize,
    /// Hamming distance.
    pub distance: u32,
}

/// The nearest and second-nearest of `q` in `set`: `(index, d1, d2)` (`d2 = u32::MAX` with one
/// candidate).
#[inline]
fn two_nearest(q: &Descriptor, set: &[Descriptor]) -> (usize, u32, u32) {
    let (mut bi, mut d1, mut d2) = (usize::MAX, u32::MAX, u32::MAX);
    for (i, s) in set.iter().enumerate() {
        let d = hamming(q, s);
        if d < d1 {
            d2 = d1;
            d1 = d;
            bi = i;
        } else if d < d2 {
            d2 = d;
        }
    }
    (bi, d1, d2)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "popcnt")]
fn two_nearest_popcnt(q: &Descriptor, set: &[Descriptor]) -> (usize, u32, u32) {
    two_nearest(q, set)
}

/// Eight descriptors word-major (`words[w][lane]` is word `w` of descriptor `8 k + lane` of
/// block `k`), the layout of [`two_nearest_avx512`].
type Block = [[u64; 8]; 4];

/// The whole blocks of eight of `set` (the tail of `len % 8` stays in `set`).
fn blocks_of(set: &[Descriptor]) -> Vec<Block> {
    set.chunks_exact(8)
        .map(|c| std::array::from_fn(|w| std::array::from_fn(|l| c[l][w])))
        .collect()
}

/// [`two_nearest`] with eight candidates per step: per lane the nearest (lowest index on a
/// tie) and second-nearest distances of the lane's candidates, then the lanes combined (the
/// nearest overall is the smallest lane minimum, ties to the lowest index; the second is the
/// smaller of that lane's second and every other lane's minimum) and the tail `set[8 *
/// blocks.len()..]` scanned as [`two_nearest`] does. The answer is a function of the distances
/// and their indices only, so it equals [`two_nearest`]'s exactly.
///
/// # Safety
/// The CPU must have AVX-512 F and VPOPCNTDQ.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vpopcntdq")]
unsafe fn two_nearest_avx512(
    q: &Descriptor,
    blocks: &[Block],
    set: &[Descriptor],
) -> (usize, u32, u32) {
    use std::arch::x86_64::*;
    let qs = q.map(|w| _mm512_set1_epi64(w as i64));
    let mut b1 = _mm512_set1_epi64(i64::from(u32::MAX));
    let mut b2 = b1;
    let mut i1 = _mm512_set1_epi64(-1);
    let mut j = _mm512_setr_epi64(0, 1, 2, 3, 4, 5, 6, 7);
    let eight = _mm512_set1_epi64(8);
    for blk in blocks {
        // SAFETY: each `blk[w]` is 64 readable bytes.
        let x = blk.map(|w| unsafe { _mm512_loadu_si512(w.as_ptr().cast()) });
        let p = |k: usize| _mm512_popcnt_epi64(_mm512_xor_si512(qs[k], x[k]));
        let d = _mm512_add_epi64(_mm512_add_epi64(p(0), p(1)), _mm512_add_epi64(p(2), p(3)));
        let lt = _mm512_cmplt_epu64_mask(d, b1);
        b2 = _mm512_min_epu64(b2, _mm512_max_epu64(d, b1));
        b1 = _mm512_min_epu64(b1, d);
        i1 = _mm512_mask_mov_epi64(i1, lt, j);
        j = _mm512_add_epi64(j, eight);
    }
    let (mut l1, mut l2, mut li) = ([0u64; 8], [0u64; 8], [0u64; 8]);
    // SAFETY: each array is 64 writable bytes.
    unsafe {
        _mm512_storeu_si512(l1.as_mut_ptr().cast(), b1);
        _mm512_storeu_si512(l2.as_mut_ptr().cast(), b2);
        _mm512_storeu_si512(li.as_mut_ptr().cast(), i1);
    }
    let best = (0..8).min_by_key(|&l| (l1[l], li[l])).expect("eight lanes");
    let mut d2 = l2[best];
    for l in (0..8).filter(|&l| l != best) {
        d2 = d2.min(l1[l]);
    }
    let (mut bi, mut d1, mut d2) = (li[best] as usize, l1[best] as u32, d2 as u32);
    let start = 8 * blocks.len();
    for (i, s) in set[start..].iter().enumerate() {
        let d = hamming(q, s);
        if d < d1 {
            d2 = d1;
            d1 = d;
            bi = start + i;
        } else if d < d2 {
            d2 = d;
        }
    }
    (bi, d1, d2)
}

/// How [`nearest_all`] scans (the tests run every one this CPU has).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scan {
    /// Portable code.
    Scalar,
    /// Hardware popcount, one candidate at a time.
    Popcnt,
    /// AVX-512 VPOPCNTDQ, eight candidates at a time.
    Avx512,
}

fn best_scan() -> Scan {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        if has!("avx512f") && has!("avx512vpopcntdq") {
            return Scan::Avx512;
        }
        if has!("popcnt") {
            return Scan::Popcnt;
        }
    }
    Scan::Scalar
}

/// [`two_nearest`] of every query in `set`, queries in parallel, by `scan` (which the CPU must
/// have: [`best_scan`] or narrower).
fn nearest_all(queries: &[Descriptor], set: &[Descriptor], scan: Scan) -> Vec<(usize, u32, u32)> {
    match scan {
        #[cfg(target_arch = "x86_64")]
        Scan::Avx512 => {
            let blocks = blocks_of(set);
            queries
                .par_iter()
                // SAFETY: `Avx512` is only chosen when the CPU has both features.
                .map(|q| unsafe { two_nearest_avx512(q, &blocks, set) })
                .collect()
        }
        #[cfg(target_arch = "x86_64")]
        Scan::Popcnt => queries
            .par_iter()
            // SAFETY: `Popcnt` is only chosen when the CPU has it.
            .map(|q| unsafe { two_nearest_popcnt(q, set) })
            .collect(),
        _ => queries.par_iter().map(|q| two_nearest(q, set)).collect(),
    }
}

/// Matches `a` against `b` (module docs), in the order of `a`.
pub fn match_descriptors(
    a: &[Descriptor],
    b: &[Descriptor],
    params: &MatchParams,
) -> Vec<DescriptorMatch> {
    if a.is_empty() || b.is_empty() {
        return Vec::new();
    }
    match_descriptors_by(a, b, params, best_scan())
}

fn match_descriptors_by(
    a: &[Descriptor],
    b: &[Descriptor],
    params: &MatchParams,
    scan: Scan,
) -> Vec<DescriptorMatch> {
    if a.is_empty() || b.is_empty() {
        return Vec::new();
    }
    let forward = nearest_all(a, b, scan);
    let passes = |&(_, d1, d2): &(usize, u32, u32)| {
        let ratio_ok = d2 == u32::MAX || (d1 as f32) < params.ratio * d2 as f32;
        ratio_ok && d1 <= params.max_distance
    };
    // The cross-check needs the nearest of `a` only for the descriptors of `b` that some
    // passing forward match names (`backward[j]`, `usize::MAX` for the others).
    let backward: Option<Vec<usize>> = params.cross_check.then(|| {
        let mut named = vec![false; b.len()];
        for f in forward.iter().filter(|f| passes(f)) {
            named[f.0] = true;
        }
        let js: Vec<usize> = (0..b.len()).filter(|&j| named[j]).collect();
        let queries: Vec<Descriptor> = js.iter().map(|&j| b[j]).collect();
        let mut backward = vec![usize::MAX; b.len()];
        for (&j, (i, _, _)) in js.iter().zip(nearest_all(&queries, a, scan)) {
            backward[j] = i;
        }
        backward
    });
    forward
        .iter()
        .enumerate()
        .filter_map(|(i, f)| {
            let mutual = backward.as_ref().is_none_or(|bw| bw[f.0] == i);
            (passes(f) && mutual).then_some(DescriptorMatch {
                a: i,
                b: f.0,
                distance: f.1,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::geometry::rng::Rng;

    #[test]
    fn brute_force_agrees_with_a_distance_matrix() {
        let mut r = Rng::new(8);
        let mut d = || [r.next_u64(), r.next_u64(), r.next_u64(), r.next_u64()];
        let a: Vec<Descriptor> = (0..60).map(|_| d()).collect();
        // b: noisy copies of a's first 40 (a few bits flipped) and 30 random.
        let mut b: Vec<Descriptor> = a[..40]
            .iter()
            .enumerate()
            .map(|(i, x)| [x[0] ^ (1 << (i % 64)), x[1] ^ 3, x[2], x[3]])
            .collect();
        b.extend((0..30).map(|_| d()));
        for cross_check in [false, true] {
            let p = MatchParams {
                ratio: 0.8,
                cross_check,
                max_distance: 256,
            };
            let m = match_descriptors(&a, &b, &p);
            // The reference: full matrix.
            let mut want = Vec::new();
            for (i, x) in a.iter().enumerate() {
                let mut ds: Vec<(u32, usize)> = b
                    .iter()
                    .enumerate()
                    .map(|(j, y)| (hamming(x, y), j))
                    .collect();
                ds.sort();
                let (d1, j) = ds[0];
                let ok = (d1 as f32) < 0.8 * ds[1].0 as f32;
                let back = a
                    .iter()
                    .enumerate()
                    .map(|(k, z)| (hamming(z, &b[j]), k))
                    .min()
                    .unwrap()
                    .1;
                if ok && (!cross_check || back == i) {
                    want.push(DescriptorMatch {
                        a: i,
                        b: j,
                        distance: d1,
                    });
                }
            }
            assert_eq!(m, want);
            assert!(m.iter().filter(|x| x.a < 40 && x.b == x.a).count() == 40);
        }
    }

    fn scans() -> Vec<Scan> {
        let best = best_scan();
        [Scan::Scalar, Scan::Popcnt, Scan::Avx512]
            .into_iter()
            .filter(|&s| match best {
                Scan::Avx512 => true,
                Scan::Popcnt => s != Scan::Avx512,
                Scan::Scalar => s == Scan::Scalar,
            })
            .collect()
    }

    #[test]
    fn every_scan_finds_the_same_two_nearest_with_ties() {
        // Few distinct descriptors (many equal distances) and every tail length of the
        // eight-wide scan, including sets shorter than one block.
        let mut r = Rng::new(21);
        let pool: Vec<Descriptor> = (0..6)
            .map(|_| [r.next_u64(), r.next_u64(), r.next_u64(), r.next_u64()])
            .collect();
        for n in [1, 2, 7, 8, 9, 15, 16, 17, 31, 64, 70] {
            let set: Vec<Descriptor> = (0..n).map(|_| pool[r.below(6)]).collect();
            let queries: Vec<Descriptor> = (0..12)
                .map(|k| {
                    let mut q = pool[k % 6];
                    q[k % 4] ^= r.next_u64() & r.next_u64() & r.next_u64();
                    q
                })
                .collect();
            let want: Vec<_> = queries.iter().map(|q| two_nearest(q, &set)).collect();
            for scan in scans() {
                assert_eq!(nearest_all(&queries, &set, scan), want, "{scan:?} n {n}");
            }
            let p = MatchParams::default();
            for scan in scans() {
                assert_eq!(
                    match_descriptors_by(&queries, &set, &p, scan),
                    match_descriptors_by(&queries, &set, &p, Scan::Scalar),
                    "{scan:?} n {n}"
                );
            }
        }
    }
}
