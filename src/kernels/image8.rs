//! 8-bit images, for the kernels whose answer on 8-bit data is exact (or rounded) in 8 bits.
//!
//! An [`Image8`] has the layout of [`Image`] (row-major, channels interleaved) with one byte a
//! sample; byte `k` stands for the intensity `k / 255`, so [`Image8::to_f32`] and
//! [`Image8::from_f32_exact`] convert without loss. Working on bytes moves a quarter of the memory
//! of `f32` and lets SIMD process 32 samples an instruction (see `shared/PERFORMANCE.md`).
//!
//! [`AnyImage`] is what a decoder hands over: 8-bit files stay 8-bit, everything else is `f32`.

use rayon::prelude::*;

use crate::kernels::{Image, KernelError};

/// A row-major, channel-interleaved image of bytes; byte `k` is the intensity `k / 255`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Image8 {
    width: usize,
    height: usize,
    channels: usize,
    data: Vec<u8>,
}

impl Image8 {
    /// Wraps a byte buffer; fails when its length is not `width * height * channels` or
    /// `channels` is zero.
    pub fn from_vec(
        width: usize,
        height: usize,
        channels: usize,
        data: Vec<u8>,
    ) -> Result<Self, KernelError> {
        if channels == 0 {
            return Err(KernelError::invalid("channels", "must be at least 1"));
        }
        let expected = width
            .checked_mul(height)
            .and_then(|n| n.checked_mul(channels));
        if expected != Some(data.len()) {
            return Err(KernelError::invalid(
                "data",
                format!(
                    "holds {} bytes but {width} x {height} x {channels} needs more or fewer",
                    data.len()
                ),
            ));
        }
        Ok(Self {
            width,
            height,
            channels,
            data,
        })
    }

    /// An image filled with `value`.
    ///
    /// # Panics
    /// When `width * height * channels` overflows `usize` (callers validate sizes first).
    pub fn filled(width: usize, height: usize, channels: usize, value: u8) -> Self {
        let n = width
            .checked_mul(height)
            .and_then(|n| n.checked_mul(channels))
            .expect("image size overflows usize");
        Self {
            width,
            height,
            channels,
            data: vec![value; n],
        }
    }

    /// Number of columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Number of rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Samples per pixel.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// `(width, height)`.
    pub fn dims(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// All samples, row-major, channels interleaved.
    pub fn data(&self) -> &[u8] {
        &self.data
    }

    /// All samples, mutable.
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }

    /// The sample buffer.
    pub fn into_vec(self) -> Vec<u8> {
        self.data
    }

    /// Row `y` (all channels interleaved).
    pub fn row(&self, y: usize) -> &[u8] {
        let n = self.width * self.channels;
        &self.data[y * n..(y + 1) * n]
    }

    /// The `f32` image with samples `k / 255` (exactly the division).
    pub fn to_f32(&self) -> Image {
        Image::from_vec(
            self.width,
            self.height,
            self.channels,
            bytes_to_unit(&self.data),
        )
        .expect("same dimensions")
    }

    /// The 8-bit image of `img` when every sample is `k / 255` for an integer `k` in `[0, 255]`
    /// (within the rounding of `f32`), else `None`.
    pub fn from_f32_exact(img: &Image) -> Option<Self> {
        let data = unit_to_bytes_exact(img.data())?;
        Some(Self {
            width: img.width(),
            height: img.height(),
            channels: img.channels(),
            data,
        })
    }

    /// The 8-bit image of `img` rounded: `round(255 clamp(v, 0, 1))`, NaN as 0 (what an 8-bit
    /// PNG stores).
    pub fn from_f32_rounded(img: &Image) -> Self {
        let data = img
            .data()
            .par_chunks(CHUNK)
            .flat_map_iter(|c| c.iter().map(|&v| unit_to_byte(v)))
            .collect();
        Self {
            width: img.width(),
            height: img.height(),
            channels: img.channels(),
            data,
        }
    }
}

/// `round(255 clamp(v, 0, 1))`, NaN as 0.
pub fn unit_to_byte(v: f32) -> u8 {
    // `as u8` saturates and maps NaN to 0.
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// `round(clamp(v, 0, 255))` of a value in levels (NaN as 0): [`unit_to_byte`] without the
/// scale, written so that a loop over it vectorises (the saturating `f32 as u8` conversion
/// does not: it is scalarised lane by lane).
#[inline(always)]
pub fn level_to_byte(v: f32) -> u8 {
    // `max` / `min` return the non-NaN operand, so NaN becomes 0 (`clamp` would keep it).
    #[allow(clippy::manual_clamp)]
    let r = v.max(0.0).min(255.0).round();
    // SAFETY: `r` is finite and in [0, 255], so it fits an i32.
    (unsafe { r.to_int_unchecked::<i32>() }) as u8
}

/// Parallel chunk length for the conversions (large enough to amortise scheduling).
const CHUNK: usize = 1 << 16;

/// How far `255 v` may lie from an integer and still count as that 8-bit level: `k / 255`
/// computed in `f32` is within `1.6e-5` of it, while generic float data (noise, filtered
/// results) fails on its first few samples.
pub const U8_TOLERANCE: f32 = 1e-4;

/// `k / 255` for every byte, computed as the division.
pub fn bytes_to_unit(data: &[u8]) -> Vec<f32> {
    static T: std::sync::OnceLock<[f32; 256]> = std::sync::OnceLock::new();
    let t = T.get_or_init(|| std::array::from_fn(|v| v as f32 / 255.0));
    let mut out = vec![0f32; data.len()];
    out.par_chunks_mut(CHUNK)
        .zip(data.par_chunks(CHUNK))
        .for_each(|(o, s)| {
            for (d, &k) in o.iter_mut().zip(s) {
                *d = t[usize::from(k)];
            }
        });
    out
}

/// The bytes `k` with `v = k / 255` for every sample, or `None` when a sample is not such a
/// level (NaN, out of `[0, 1]`, or more than [`U8_TOLERANCE`] / 255 from a level).
pub fn unit_to_bytes_exact(data: &[f32]) -> Option<Vec<u8>> {
    let mut out = vec![0u8; data.len()];
    let ok = out
        .par_chunks_mut(CHUNK)
        .zip(data.par_chunks(CHUNK))
        .all(|(o, s)| {
            // Branch-free and vectorisable (SSE2 has no rounding instruction): adding and
            // subtracting 1.5 * 2^23 rounds to the nearest integer for |t| < 2^22; NaN and
            // out-of-range samples fail the test.
            const MAGIC: f32 = 12_582_912.0;
            let mut bad = 0u32;
            for (d, &v) in o.iter_mut().zip(s) {
                let t = (v * 255.0).clamp(-1.0, 256.0);
                let m = t + MAGIC;
                let r = m - MAGIC;
                // `&`, not `&&`: no branch in the loop.
                #[allow(clippy::manual_range_contains)]
                let ok = ((t - r).abs() <= U8_TOLERANCE) & (r >= 0.0) & (r <= 255.0);
                bad |= u32::from(!ok);
                // The low mantissa bits of `m` hold `r`.
                *d = m.to_bits() as u8;
            }
            bad == 0
        });
    ok.then_some(out)
}

/// An image as decoded: 8-bit files stay bytes, other sources (16-bit, float, raw) are `f32`.
#[derive(Clone, Debug, PartialEq)]
pub enum AnyImage {
    /// Bytes, `k / 255`.
    U8(Image8),
    /// Floats.
    F32(Image),
}

impl AnyImage {
    /// Number of columns.
    pub fn width(&self) -> usize {
        match self {
            AnyImage::U8(i) => i.width(),
            AnyImage::F32(i) => i.width(),
        }
    }

    /// Number of rows.
    pub fn height(&self) -> usize {
        match self {
            AnyImage::U8(i) => i.height(),
            AnyImage::F32(i) => i.height(),
        }
    }

    /// Samples per pixel.
    pub fn channels(&self) -> usize {
        match self {
            AnyImage::U8(i) => i.channels(),
            AnyImage::F32(i) => i.channels(),
        }
    }

    /// The `f32` image (bytes become `k / 255`).
    pub fn into_f32(self) -> Image {
        match self {
            AnyImage::U8(i) => i.to_f32(),
            AnyImage::F32(i) => i,
        }
    }

    /// The `f32` image, borrowed when it already is one.
    pub fn to_f32(&self) -> std::borrow::Cow<'_, Image> {
        match self {
            AnyImage::U8(i) => std::borrow::Cow::Owned(i.to_f32()),
            AnyImage::F32(i) => std::borrow::Cow::Borrowed(i),
        }
    }

    /// The 8-bit image, when this is one.
    pub fn as_u8(&self) -> Option<&Image8> {
        match self {
            AnyImage::U8(i) => Some(i),
            AnyImage::F32(_) => None,
        }
    }
}

impl From<Image> for AnyImage {
    fn from(i: Image) -> Self {
        AnyImage::F32(i)
    }
}

impl From<Image8> for AnyImage {
    fn from(i: Image8) -> Self {
        AnyImage::U8(i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversions_round_trip_every_level() {
        let bytes: Vec<u8> = (0..=255).collect();
        let img = Image8::from_vec(16, 16, 1, bytes.clone()).unwrap();
        let f = img.to_f32();
        for (k, &v) in f.data().iter().enumerate() {
            assert_eq!(v, k as f32 / 255.0);
        }
        assert_eq!(Image8::from_f32_exact(&f).unwrap(), img);
        assert_eq!(Image8::from_f32_rounded(&f), img);
    }

    #[test]
    fn inexact_samples_are_refused_and_rounding_clamps() {
        for bad in [0.5 / 255.0, -0.1, 1.2, f32::NAN] {
            let img = Image::from_vec(1, 1, 1, vec![bad]).unwrap();
            assert!(Image8::from_f32_exact(&img).is_none(), "{bad}");
        }
        let img = Image::from_vec(4, 1, 1, vec![-1.0, 2.0, f32::NAN, 0.6 / 255.0]).unwrap();
        assert_eq!(Image8::from_f32_rounded(&img).data(), &[0, 255, 0, 1]);
        for (v, b) in [
            (-3.0, 0),
            (0.49, 0),
            (0.5, 1),
            (127.5, 128),
            (254.6, 255),
            (300.0, 255),
        ] {
            assert_eq!(level_to_byte(v), b, "{v}");
        }
        assert_eq!(level_to_byte(f32::NAN), 0);
        assert!(Image8::from_vec(2, 2, 1, vec![0; 3]).is_err());
        assert!(Image8::from_vec(2, 2, 0, vec![]).is_err());
    }
}
