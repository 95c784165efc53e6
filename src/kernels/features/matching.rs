//! Brute-force matching of binary descriptors by Hamming distance, with Lowe's ratio test and
//! a cross-check.
//!
//! For each descriptor of `a` the nearest and second-nearest of `b` are found exhaustively; the
//! pair is kept when `d1 < ratio d2` (ratio 1 disables the test; a unique nearest passes) and
//! `d1 <= max_distance`, and with `cross_check` only when the descriptor of `a` is also the
//! nearest of that of `b` (ties: the lowest index). Rows run in parallel.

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

fn nearest(q: &Descriptor, set: &[Descriptor]) -> (usize, u32, u32) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("popcnt") {
            // SAFETY: the CPU supports popcnt (checked just above).
            return unsafe { two_nearest_popcnt(q, set) };
        }
    }
    two_nearest(q, set)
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
    let forward: Vec<(usize, u32, u32)> = a.par_iter().map(|q| nearest(q, b)).collect();
    let backward: Option<Vec<usize>> = params
        .cross_check
        .then(|| b.par_iter().map(|q| nearest(q, a).0).collect());
    forward
        .iter()
        .enumerate()
        .filter_map(|(i, &(j, d1, d2))| {
            let ratio_ok = d2 == u32::MAX || (d1 as f32) < params.ratio * d2 as f32;
            let mutual = backward.as_ref().is_none_or(|bw| bw[j] == i);
            (ratio_ok && mutual && d1 <= params.max_distance).then_some(DescriptorMatch {
                a: i,
                b: j,
                distance: d1,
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
}
