//! Inputs the benches share (each bench includes this file with `mod common;`).

use fovea::kernels::Image;

/// A `w x h x c` image of deterministic uniform noise in `[0, 1)` (xorshift seeded by an LCG
/// step, top 24 bits: the generator of the kernels' unit tests).
pub fn noise(w: usize, h: usize, c: usize, seed: u64) -> Image {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    Image::from_fn(w, h, c, |_, _, _| {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u32 << 24) as f32
    })
}
