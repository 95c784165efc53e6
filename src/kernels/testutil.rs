//! Helpers the kernels' unit tests share.

use crate::kernels::Image8;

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

/// A random 8-bit image.
pub fn random_image8(w: usize, h: usize, c: usize, seed: u64) -> Image8 {
    let mut r = rng(seed);
    Image8::from_vec(w, h, c, (0..w * h * c).map(|_| r() as u8).collect()).unwrap()
}
