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

/// The light directions of [`shaded_sphere`]'s example images (unit, x right, y up, z towards
/// the camera).
pub const SPHERE_LIGHTS: [[f32; 3]; 4] = [
    [0.0, 0.0, 1.0],
    [0.6, 0.0, 0.8],
    [0.0, 0.6, 0.8],
    [-0.48, -0.36, 0.8],
];

/// The unit normal `(x, y up, z)` of a sphere of radius 7 centred in a 16 x 16 image at pixel
/// `(x, y)`, or `None` outside it.
pub fn sphere_normal(x: usize, y: usize) -> Option<[f32; 3]> {
    let (dx, dy) = (x as f32 - 7.5, y as f32 - 7.5);
    let d2 = (dx * dx + dy * dy) / 49.0;
    (d2 < 1.0).then(|| [dx / 7.0, -dy / 7.0, (1.0 - d2).sqrt()])
}

/// A 16 x 16 raw image of a Lambertian sphere (radius 7, albedo 0.8) lit by `light`: rendered
/// from its analytic normals, `0.8 max(0, n . l)`, 0 outside.
pub fn shaded_sphere(light: [f32; 3]) -> Value {
    raw(16, 16, 1, |x, y, _| {
        sphere_normal(x, y).map_or(0.0, |n| {
            0.8 * (n[0] * light[0] + n[1] * light[1] + n[2] * light[2]).max(0.0)
        })
    })
}

/// The sphere's normals as a 16 x 16 x 3 raw image (NaN outside).
pub fn sphere_normals() -> Value {
    raw(16, 16, 3, |x, y, c| {
        sphere_normal(x, y).map_or(f32::NAN, |n| n[c])
    })
}

/// The sphere's mask (1 inside, 0 outside) as a raw image.
pub fn sphere_mask() -> Value {
    raw(16, 16, 1, |x, y, _| {
        if sphere_normal(x, y).is_some() {
            1.0
        } else {
            0.0
        }
    })
}

/// Inner corners `[cols, rows]` of the [`chessboard`] examples.
pub const CHESSBOARD_PATTERN: [usize; 2] = [5, 4];

/// A 96 x 80 gray PNG of a board of 6 x 5 squares of 10 px (5 x 4 inner corners) seen under
/// one of a few homographies (`view` modulo 3), rendered by
/// [`crate::kernels::calibrate::chessboard::render_chessboard`] (black squares 0.1, white 0.9).
pub fn chessboard(view: usize) -> Value {
    use nalgebra::Matrix3;
    let h = match view % 3 {
        0 => Matrix3::new(1.0, 0.05, 17.0, -0.04, 1.0, 14.0, 0.0, 0.0, 1.0),
        1 => Matrix3::new(0.95, 0.0, 20.0, 0.0, 0.9, 16.0, 0.0015, 0.0, 1.0),
        _ => Matrix3::new(0.9, 0.0, 18.0, 0.0, 1.0, 12.0, 0.0, 0.0012, 1.0),
    };
    let img = crate::kernels::calibrate::chessboard::render_chessboard(
        96,
        80,
        [6, 5],
        10.0,
        &h,
        0.1,
        0.9,
    );
    let bytes = crate::http::codec::encode_bytes(
        "image",
        &img,
        crate::http::codec::Encoding::Png,
        crate::http::codec::ImageKind::Unit,
    )
    .unwrap_or_default();
    file(&bytes)
}
