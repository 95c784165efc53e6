//! Helpers the kernels' unit tests share: one seeded generator ([`rng`]) and the random inputs
//! built on it. Every unit test draws its noise from here, so a seed means the same numbers
//! everywhere.

use crate::kernels::{Image, Image8};

/// A deterministic xorshift generator seeded by `seed`.
pub fn rng(seed: u64) -> impl FnMut() -> u64 {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    }
}

/// Uniform samples in `[0, 1)`: the top 24 bits of [`rng`], so every value is exact in `f32`.
pub fn uniform(seed: u64) -> impl FnMut() -> f32 {
    let mut r = rng(seed);
    move || (r() >> 40) as f32 / (1u32 << 24) as f32
}

/// Standard normal samples: Box-Muller in `f64` on two 53-bit uniforms in `(0, 1)`.
pub fn normal(seed: u64) -> impl FnMut() -> f32 {
    let mut r = rng(seed);
    let mut open01 = move || ((r() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    move || {
        let (u, v) = (open01(), open01());
        ((-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()) as f32
    }
}

/// A `w x h x c` image of [`uniform`] noise in `[0, 1)`.
pub fn noise(w: usize, h: usize, c: usize, seed: u64) -> Image {
    let mut u = uniform(seed);
    Image::from_fn(w, h, c, |_, _, _| u())
}

/// A random 8-bit image.
pub fn random_image8(w: usize, h: usize, c: usize, seed: u64) -> Image8 {
    let mut r = rng(seed);
    Image8::from_vec(w, h, c, (0..w * h * c).map(|_| r() as u8).collect()).unwrap()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_and_in_range() {
        let (mut a, mut b) = (rng(5), rng(5));
        assert!((0..100).all(|_| a() == b()));
        assert_ne!(rng(5)(), rng(6)());
        let mut u = uniform(1);
        let v: Vec<f32> = (0..10_000).map(|_| u()).collect();
        assert!(v.iter().all(|x| (0.0..1.0).contains(x)));
        let mean = v.iter().sum::<f32>() / v.len() as f32;
        assert!((mean - 0.5).abs() < 0.02, "{mean}");
        let mut n = normal(2);
        let g: Vec<f64> = (0..20_000).map(|_| f64::from(n())).collect();
        let m = g.iter().sum::<f64>() / g.len() as f64;
        let var = g.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / g.len() as f64;
        assert!(m.abs() < 0.03 && (var - 1.0).abs() < 0.05, "{m} {var}");
        assert_eq!(noise(3, 2, 2, 9).data().len(), 12);
    }
}
