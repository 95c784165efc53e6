//! Tiny real images for the documented examples, so every example in the OpenAPI document and
//! in `/v1/ops` runs as written (provenance in `src/http/examples/SOURCE.md`).

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use serde_json::{Value, json};

fn file(bytes: &[u8]) -> Value {
    json!({"data": STANDARD.encode(bytes)})
}

/// A 16 x 16 RGB photo crop.
pub fn photo() -> Value {
    file(include_bytes!("examples/photo.png"))
}

/// The same crop in gray.
pub fn gray() -> Value {
    file(include_bytes!("examples/gray.png"))
}

/// Another 16 x 16 gray image (a RubberWhale crop), the size of [`gray`].
pub fn texture() -> Value {
    file(include_bytes!("examples/texture.png"))
}

/// Left view of a 48 x 24 Tsukuba crop (disparities up to about 8).
pub fn left() -> Value {
    file(include_bytes!("examples/left.png"))
}

/// Right view of the same crop.
pub fn right() -> Value {
    file(include_bytes!("examples/right.png"))
}

/// First frame of a 32 x 24 RubberWhale crop.
pub fn frame1() -> Value {
    file(include_bytes!("examples/frame1.png"))
}

/// Second frame of the same crop.
pub fn frame2() -> Value {
    file(include_bytes!("examples/frame2.png"))
}

/// A 40 x 40 edge map: two lines and a circle of radius 9 centred at (21, 21).
pub fn shapes() -> Value {
    file(include_bytes!("examples/shapes.png"))
}

/// A raw `f32` image object of `width` x `height` x `channels` whose sample `(x, y, c)` is
/// `f(x, y, c)`.
pub fn raw(
    width: usize,
    height: usize,
    channels: usize,
    f: impl Fn(usize, usize, usize) -> f32,
) -> Value {
    let mut bytes = Vec::with_capacity(width * height * channels * 4);
    for y in 0..height {
        for x in 0..width {
            for c in 0..channels {
                bytes.extend_from_slice(&f(x, y, c).to_le_bytes());
            }
        }
    }
    json!({"raw": STANDARD.encode(bytes), "width": width, "height": height, "channels": channels})
}

/// A 120 x 90 RGB crop of a textured part of the photo (features to match).
pub fn pair_a() -> Value {
    file(include_bytes!("examples/pair_a.png"))
}

/// The crop of the same photo 10 px to the right and 4 px lower: overlaps [`pair_a`], which
/// maps to it by the translation (-10, -4).
pub fn pair_b() -> Value {
    file(include_bytes!("examples/pair_b.png"))
}
