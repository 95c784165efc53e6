//! A tiny seeded generator for the robust estimators: reproducible samples from a `seed`.
//!
//! xorshift64* (Vigna, "An experimental exploration of Marsaglia's xorshift generators", 2016)
//! with its state seeded through SplitMix64, so nearby seeds give unrelated streams and seed 0
//! is allowed.

/// xorshift64* seeded by SplitMix64.
#[derive(Clone, Debug)]
pub struct Rng {
    state: u64,
}

impl Rng {
    /// A generator whose stream is fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        Self { state: z.max(1) }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.state;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.state = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in `0..n` (`n >= 1`), by Lemire's multiply-shift (bias below 2^-32 for the sizes
    /// used here).
    pub fn below(&mut self, n: usize) -> usize {
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }

    /// Uniform in `[0, 1)` with 53 bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u = 1.0 - self.uniform();
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }

    /// `k` distinct indices of `0..n` (`k <= n`) into `out`, by a partial Fisher-Yates shuffle
    /// of the scratch permutation `perm` (which must hold a permutation of `0..n`; it stays one).
    pub fn sample_into(&mut self, perm: &mut [usize], k: usize, out: &mut Vec<usize>) {
        out.clear();
        let n = perm.len();
        for i in 0..k.min(n) {
            let j = i + self.below(n - i);
            perm.swap(i, j);
            out.push(perm[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_distinct_and_uniform() {
        let (mut a, mut b) = (Rng::new(7), Rng::new(7));
        assert!((0..100).all(|_| a.next_u64() == b.next_u64()));
        assert_ne!(Rng::new(0).next_u64(), Rng::new(1).next_u64());
        let mut r = Rng::new(3);
        let mut counts = [0usize; 10];
        for _ in 0..100_000 {
            counts[r.below(10)] += 1;
        }
        assert!(
            counts.iter().all(|&c| (9_500..10_500).contains(&c)),
            "{counts:?}"
        );
        let mut perm: Vec<usize> = (0..20).collect();
        let mut s = Vec::new();
        for _ in 0..100 {
            r.sample_into(&mut perm, 5, &mut s);
            let mut t = s.clone();
            t.sort_unstable();
            t.dedup();
            assert_eq!(t.len(), 5);
            assert!(s.iter().all(|&i| i < 20));
        }
        let mut p = perm.clone();
        p.sort_unstable();
        assert_eq!(p, (0..20).collect::<Vec<_>>());
    }
}
