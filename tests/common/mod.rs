//! Helpers shared by the integration tests (`mod common;`), the service tests and the benches
//! (`#[path = "../tests/common/mod.rs"] mod common;`): the one loader of the files under
//! `tests/data/` and the one seeded noise generator. Each crate uses a part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use fovea::kernels::Image;

/// `tests/data/<rel>` of this checkout (an absolute `rel` is kept as it is).
pub fn data(rel: impl AsRef<Path>) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

/// Decodes `tests/data/<rel>`, panicking with the path on failure.
pub fn open(rel: impl AsRef<Path>) -> image::DynamicImage {
    let path = data(rel);
    image::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// 8-bit samples as an `Image` of values `v / 255`.
fn unit(w: u32, h: u32, c: usize, bytes: Vec<u8>) -> Image {
    let data = bytes.into_iter().map(|v| f32::from(v) / 255.0).collect();
    Image::from_vec(w as usize, h as usize, c, data).unwrap()
}

/// `tests/data/<rel>` as an `Image` of values `v / 255`: one channel if the file is gray, else
/// RGB (alpha dropped).
pub fn load(rel: impl AsRef<Path>) -> Image {
    let img = open(rel);
    let (w, h) = (img.width(), img.height());
    match img.color().channel_count() {
        1 | 2 => unit(w, h, 1, img.to_luma8().into_raw()),
        _ => unit(w, h, 3, img.to_rgb8().into_raw()),
    }
}

/// `tests/data/<rel>` as 3 channels of values `v / 255`.
pub fn load_rgb(rel: impl AsRef<Path>) -> Image {
    let img = open(rel).to_rgb8();
    let (w, h) = img.dimensions();
    unit(w, h, 3, img.into_raw())
}

/// `tests/data/<rel>` as one luma channel of values `v / 255`.
pub fn load_gray(rel: impl AsRef<Path>) -> Image {
    let img = open(rel).to_luma8();
    let (w, h) = img.dimensions();
    unit(w, h, 1, img.into_raw())
}

/// `tests/data/<rel>` as `(width, height, 8-bit luma)`: ground truths and masks, whose levels
/// are codes rather than intensities. Palettes are expanded first.
pub fn load_levels(rel: impl AsRef<Path>) -> (usize, usize, Vec<u8>) {
    let img = open(rel).to_luma8();
    let (w, h) = img.dimensions();
    (w as usize, h as usize, img.into_raw())
}

/// The left and right views of a Middlebury 2001/2003 pair in `tests/data/middlebury-stereo/`.
pub fn stereo_pair(scene: &str) -> (Image, Image) {
    let dir = Path::new("middlebury-stereo").join(scene);
    (load_rgb(dir.join("imL.png")), load_rgb(dir.join("imR.png")))
}

/// Frames 10 and 11 (gray) of a Middlebury flow sequence in `tests/data/middlebury-flow/`.
pub fn flow_frames(sequence: &str) -> (Image, Image) {
    let dir = Path::new("middlebury-flow").join(sequence);
    (
        load_gray(dir.join("frame10_gray.png")),
        load_gray(dir.join("frame11_gray.png")),
    )
}

/// A seeded 64-bit linear congruential generator (Knuth's MMIX constants): the same seed gives
/// the same sequence on every machine.
pub struct Lcg(u64);

impl Lcg {
    pub fn new(seed: u64) -> Self {
        Lcg(seed)
    }

    /// The next state.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        self.0
    }

    /// Uniform in [0, 1), from the 24 high bits.
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// A `w x h x c` image of uniform noise in [0, 1), the same for the same seed.
pub fn noise(w: usize, h: usize, c: usize, seed: u64) -> Image {
    let mut rng = Lcg::new(seed);
    Image::from_fn(w, h, c, |_, _, _| rng.next_f32())
}
