//! Middlebury `.flo` files and the Middlebury colour-wheel visualisation of a flow.
//!
//! `.flo` layout (little endian): `f32` tag 202021.25 (`"PIEH"`), `i32` width, `i32` height,
//! then `width * height` pairs `(u, v)` as `f32`, row-major. A flow [`Image`] has 2 channels
//! `(u, v)` in pixels: pixel `(x, y)` of frame 1 matches `(x + u, y + v)` in frame 2.

use crate::kernels::{Image, KernelError};

/// The `.flo` tag, bytes `PIEH`.
pub const FLO_TAG: f32 = 202021.25;
/// Flow components with an absolute value above this mean "unknown" (Middlebury convention).
pub const UNKNOWN_FLOW_THRESH: f32 = 1e9;

/// Decodes a Middlebury `.flo` file into a 2-channel flow image.
pub fn read_flo(bytes: &[u8]) -> Result<Image, KernelError> {
    if bytes.len() < 12 {
        return Err(KernelError::invalid(
            "flo",
            "shorter than the 12-byte header",
        ));
    }
    let word = |i: usize| [bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]];
    let tag = f32::from_le_bytes(word(0));
    if tag != FLO_TAG {
        return Err(KernelError::invalid(
            "flo",
            format!("bad tag {tag}, expected {FLO_TAG} (PIEH)"),
        ));
    }
    let w = i32::from_le_bytes(word(4));
    let h = i32::from_le_bytes(word(8));
    if w <= 0 || h <= 0 || w > 1 << 15 || h > 1 << 15 {
        return Err(KernelError::invalid("flo", format!("bad size {w} x {h}")));
    }
    let (w, h) = (w as usize, h as usize);
    let need = 12 + 8 * w * h;
    if bytes.len() != need {
        return Err(KernelError::invalid(
            "flo",
            format!("{} bytes but {w} x {h} needs {need}", bytes.len()),
        ));
    }
    let data = bytes[12..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Image::from_vec(w, h, 2, data)
}

/// Encodes a 2-channel flow image as a Middlebury `.flo` file.
///
/// # Panics
/// When `flow` does not have 2 channels.
pub fn write_flo(flow: &Image) -> Vec<u8> {
    assert_eq!(flow.channels(), 2, "a flow has 2 channels");
    let mut out = Vec::with_capacity(12 + 4 * flow.data().len());
    out.extend_from_slice(&FLO_TAG.to_le_bytes());
    out.extend_from_slice(&(flow.width() as i32).to_le_bytes());
    out.extend_from_slice(&(flow.height() as i32).to_le_bytes());
    for v in flow.data() {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// The Middlebury colour wheel: 55 hues (RY 15, YG 6, GC 4, CB 11, BM 13, MR 6), RGB in [0, 1].
fn color_wheel() -> Vec<[f32; 3]> {
    let (ry, yg, gc, cb, bm, mr) = (15, 6, 4, 11, 13, 6);
    let mut wheel = Vec::with_capacity(55);
    for i in 0..ry {
        wheel.push([1.0, i as f32 / ry as f32, 0.0]);
    }
    for i in 0..yg {
        wheel.push([1.0 - i as f32 / yg as f32, 1.0, 0.0]);
    }
    for i in 0..gc {
        wheel.push([0.0, 1.0, i as f32 / gc as f32]);
    }
    for i in 0..cb {
        wheel.push([0.0, 1.0 - i as f32 / cb as f32, 1.0]);
    }
    for i in 0..bm {
        wheel.push([i as f32 / bm as f32, 0.0, 1.0]);
    }
    for i in 0..mr {
        wheel.push([1.0, 0.0, 1.0 - i as f32 / mr as f32]);
    }
    wheel
}

/// Middlebury colour coding of a 2-channel flow (Baker et al.'s `flowToColor`): hue from the
/// direction `atan2(-v, -u)` on the colour wheel, saturation from the magnitude divided by
/// `max_magnitude` (default: the largest known magnitude); magnitudes above 1 are darkened.
/// Unknown vectors (`|u|` or `|v|` > 1e9, or NaN) are black. Returns RGB in [0, 1].
///
/// # Panics
/// When `flow` does not have 2 channels.
pub fn flow_to_color(flow: &Image, max_magnitude: Option<f32>) -> Image {
    assert_eq!(flow.channels(), 2, "a flow has 2 channels");
    let known = |u: f32, v: f32| {
        u.abs() <= UNKNOWN_FLOW_THRESH
            && v.abs() <= UNKNOWN_FLOW_THRESH
            && u.is_finite()
            && v.is_finite()
    };
    let maxrad = max_magnitude.unwrap_or_else(|| {
        flow.data()
            .chunks_exact(2)
            .filter(|p| known(p[0], p[1]))
            .map(|p| p[0].hypot(p[1]))
            .fold(0.0f32, f32::max)
    });
    let maxrad = if maxrad > 0.0 { maxrad } else { 1.0 };
    let wheel = color_wheel();
    let n = wheel.len();
    let mut out = Image::zeros(flow.width(), flow.height(), 3);
    for (p, o) in flow
        .data()
        .chunks_exact(2)
        .zip(out.data_mut().chunks_exact_mut(3))
    {
        if !known(p[0], p[1]) {
            continue;
        }
        let (u, v) = (p[0] / maxrad, p[1] / maxrad);
        let rad = u.hypot(v);
        let a = (-v).atan2(-u) / std::f32::consts::PI;
        let fk = (a + 1.0) / 2.0 * (n - 1) as f32;
        let k0 = (fk.floor() as usize).min(n - 1);
        let k1 = if k0 + 1 == n { 0 } else { k0 + 1 };
        let f = fk - k0 as f32;
        for c in 0..3 {
            let col = (1.0 - f) * wheel[k0][c] + f * wheel[k1][c];
            o[c] = if rad <= 1.0 {
                1.0 - rad * (1.0 - col)
            } else {
                col * 0.75
            };
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flo_round_trip_and_rejections() {
        let f = Image::from_fn(5, 3, 2, |x, y, c| {
            x as f32 - 2.0 * y as f32 + c as f32 * 0.25
        });
        let bytes = write_flo(&f);
        assert_eq!(bytes.len(), 12 + 8 * 15);
        assert_eq!(&bytes[..4], b"PIEH");
        assert_eq!(read_flo(&bytes).unwrap(), f);
        assert!(read_flo(&bytes[..bytes.len() - 1]).is_err());
        let mut bad = bytes.clone();
        bad[0] ^= 1;
        assert!(read_flo(&bad).is_err());
        assert!(read_flo(&bytes[..8]).is_err());
    }

    #[test]
    fn colour_wheel_directions() {
        // Zero flow is white; flow to the right is red (start of the wheel), flow up
        // (v < 0) lands in the blue-magenta segment, unknown is black.
        let f = Image::from_vec(4, 1, 2, vec![0.0, 0.0, 1.0, 0.0, 0.0, -1.0, 2e9, 0.0]).unwrap();
        let c = flow_to_color(&f, Some(1.0));
        assert_eq!(&c.data()[0..3], &[1.0, 1.0, 1.0]);
        let right = &c.data()[3..6];
        assert!(
            right[0] > 0.99 && right[1] < 0.05 && right[2] < 0.05,
            "{right:?}"
        );
        let up = &c.data()[6..9];
        assert!(up[2] > 0.9 && up[1] < 0.1, "{up:?}");
        assert_eq!(&c.data()[9..12], &[0.0, 0.0, 0.0]);
    }

    /// Baker et al.'s wheel: the hue index is `(atan2(-v, -u) / pi + 1) / 2 * 54`, so left
    /// (index 27) is in the cyan-blue segment, down (v > 0, index 13.5) orange-yellow, and half
    /// the largest magnitude is the hue halfway to white.
    #[test]
    fn colour_wheel_left_down_and_saturation() {
        let f = Image::from_vec(3, 1, 2, vec![-2.0, 0.0, 0.0, 2.0, 1.0, 0.0]).unwrap();
        let c = flow_to_color(&f, None);
        let left = &c.data()[0..3];
        assert!(
            left[0] < 0.01 && (left[1] - 9.0 / 11.0).abs() < 1e-5 && left[2] > 0.99,
            "{left:?}"
        );
        let down = &c.data()[3..6];
        let g = 13.5 / 15.0;
        assert!(
            down[0] > 0.99 && (down[1] - g).abs() < 1e-5 && down[2] < 0.01,
            "{down:?}"
        );
        // Magnitude 1 of the largest 2, to the right (`atan2(-0, -u) = -pi`: wheel entry 0, pure
        // red): every channel halfway between the hue and white.
        let half = &c.data()[6..9];
        let hue = [1.0, 0.0, 0.0];
        for k in 0..3 {
            assert!(
                (half[k] - (1.0 - 0.5 * (1.0 - hue[k]))).abs() < 1e-5,
                "{half:?}"
            );
        }
    }
}
