//! The image type every kernel shares.
//!
//! An [`Image`] is a dense, row-major grid of `f32` samples with interleaved channels:
//! sample `(x, y, c)` lives at `data[(y * width + x) * channels + c]`. Pixel coordinates follow
//! OpenCV: `x` grows to the right, `y` grows downwards, and `(0, 0)` is the centre of the top-left
//! pixel. Values are unconstrained floats; images decoded from 8-bit files hold `v / 255`,
//! 16-bit files `v / 65535`.

use crate::kernels::KernelError;

/// A row-major, channel-interleaved `f32` image.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Number of columns.
    width: usize,
    /// Number of rows.
    height: usize,
    /// Samples per pixel (1 gray, 2 e.g. flow, 3 RGB, 4 RGBA).
    channels: usize,
    /// `width * height * channels` samples, row-major, channels interleaved.
    data: Vec<f32>,
}

impl Image {
    /// An image filled with `value`.
    ///
    /// # Panics
    /// When `width * height * channels` overflows `usize` (callers validate sizes first).
    pub fn filled(width: usize, height: usize, channels: usize, value: f32) -> Self {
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

    /// An image of zeros.
    pub fn zeros(width: usize, height: usize, channels: usize) -> Self {
        Self::filled(width, height, channels, 0.0)
    }

    /// Wraps a sample buffer; fails when its length is not `width * height * channels` or
    /// `channels` is zero.
    pub fn from_vec(
        width: usize,
        height: usize,
        channels: usize,
        data: Vec<f32>,
    ) -> Result<Self, KernelError> {
        let expected = width
            .checked_mul(height)
            .and_then(|n| n.checked_mul(channels));
        if channels == 0 {
            return Err(KernelError::invalid("channels", "must be at least 1"));
        }
        if expected != Some(data.len()) {
            return Err(KernelError::invalid(
                "data",
                format!(
                    "holds {} samples but {width} x {height} x {channels} needs {}",
                    data.len(),
                    expected.map_or_else(|| "more than usize".to_string(), |n| n.to_string())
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

    /// Builds an image by evaluating `f(x, y, c)` at every sample.
    pub fn from_fn(
        width: usize,
        height: usize,
        channels: usize,
        mut f: impl FnMut(usize, usize, usize) -> f32,
    ) -> Self {
        let mut img = Self::zeros(width, height, channels);
        for y in 0..height {
            for x in 0..width {
                for c in 0..channels {
                    img.data[(y * width + x) * channels + c] = f(x, y, c);
                }
            }
        }
        img
    }

    /// Number of columns.
    #[inline]
    pub fn width(&self) -> usize {
        self.width
    }
    /// Number of rows.
    #[inline]
    pub fn height(&self) -> usize {
        self.height
    }
    /// Samples per pixel.
    #[inline]
    pub fn channels(&self) -> usize {
        self.channels
    }
    /// `width * height`.
    #[inline]
    pub fn pixels(&self) -> usize {
        self.width * self.height
    }
    /// `(width, height)`.
    #[inline]
    pub fn dims(&self) -> (usize, usize) {
        (self.width, self.height)
    }
    /// All samples, row-major, channels interleaved.
    #[inline]
    pub fn data(&self) -> &[f32] {
        &self.data
    }
    /// All samples, mutable.
    #[inline]
    pub fn data_mut(&mut self) -> &mut [f32] {
        &mut self.data
    }
    /// Consumes the image, returning its sample buffer.
    pub fn into_vec(self) -> Vec<f32> {
        self.data
    }
    /// Sample at `(x, y, c)`; panics when out of range.
    #[inline]
    pub fn get(&self, x: usize, y: usize, c: usize) -> f32 {
        self.data[(y * self.width + x) * self.channels + c]
    }
    /// Sets the sample at `(x, y, c)`; panics when out of range.
    #[inline]
    pub fn set(&mut self, x: usize, y: usize, c: usize, v: f32) {
        self.data[(y * self.width + x) * self.channels + c] = v;
    }
    /// Row `y` (all channels interleaved).
    #[inline]
    pub fn row(&self, y: usize) -> &[f32] {
        let n = self.width * self.channels;
        &self.data[y * n..(y + 1) * n]
    }
    /// Row `y`, mutable.
    #[inline]
    pub fn row_mut(&mut self, y: usize) -> &mut [f32] {
        let n = self.width * self.channels;
        &mut self.data[y * n..(y + 1) * n]
    }

    /// Channel `c` as a one-channel image.
    pub fn channel(&self, c: usize) -> Image {
        assert!(
            c < self.channels,
            "channel {c} of a {}-channel image",
            self.channels
        );
        let data = self
            .data
            .iter()
            .skip(c)
            .step_by(self.channels)
            .copied()
            .collect();
        Image {
            width: self.width,
            height: self.height,
            channels: 1,
            data,
        }
    }

    /// Splits into one single-channel image per channel.
    pub fn split(&self) -> Vec<Image> {
        (0..self.channels).map(|c| self.channel(c)).collect()
    }

    /// Interleaves single-channel planes of equal size into one image.
    pub fn merge(planes: &[Image]) -> Result<Image, KernelError> {
        let first = planes
            .first()
            .ok_or_else(|| KernelError::invalid("planes", "none given"))?;
        let (w, h) = first.dims();
        if planes.iter().any(|p| p.dims() != (w, h) || p.channels != 1) {
            return Err(KernelError::invalid(
                "planes",
                "must be single-channel and of one size",
            ));
        }
        let c = planes.len();
        let mut out = Image::zeros(w, h, c);
        for (k, p) in planes.iter().enumerate() {
            for (i, v) in p.data.iter().enumerate() {
                out.data[i * c + k] = *v;
            }
        }
        Ok(out)
    }

    /// Applies `f` to every plane independently and merges the results.
    pub fn map_planes(
        &self,
        mut f: impl FnMut(&Image) -> Result<Image, KernelError>,
    ) -> Result<Image, KernelError> {
        if self.channels == 1 {
            return f(self);
        }
        let planes = self
            .split()
            .iter()
            .map(&mut f)
            .collect::<Result<Vec<_>, _>>()?;
        Image::merge(&planes)
    }

    /// One-channel intensity: the mean of the first three channels for colour images (the
    /// course's gray), the first channel otherwise... for two channels, their mean.
    pub fn to_gray_mean(&self) -> Image {
        match self.channels {
            1 => self.clone(),
            c => {
                let k = c.min(3);
                let data = self
                    .data
                    .chunks_exact(c)
                    .map(|px| px[..k].iter().sum::<f32>() / k as f32)
                    .collect();
                Image {
                    width: self.width,
                    height: self.height,
                    channels: 1,
                    data,
                }
            }
        }
    }

    /// Minimum and maximum sample (NaN ignored); `(+inf, -inf)` for an all-NaN image.
    pub fn min_max(&self) -> (f32, f32) {
        // Sixteen lanes of plain comparisons, so the loop vectorises; NaN fails both
        // comparisons and is skipped.
        const L: usize = 16;
        let (mut lo, mut hi) = ([f32::INFINITY; L], [f32::NEG_INFINITY; L]);
        let chunks = self.data.chunks_exact(L);
        let rest = chunks.remainder();
        for c in chunks {
            for i in 0..L {
                lo[i] = if c[i] < lo[i] { c[i] } else { lo[i] };
                hi[i] = if c[i] > hi[i] { c[i] } else { hi[i] };
            }
        }
        for (i, &v) in rest.iter().enumerate() {
            lo[i] = if v < lo[i] { v } else { lo[i] };
            hi[i] = if v > hi[i] { v } else { hi[i] };
        }
        (
            lo.into_iter()
                .fold(f32::INFINITY, |a, v| if v < a { v } else { a }),
            hi.into_iter()
                .fold(f32::NEG_INFINITY, |a, v| if v > a { v } else { a }),
        )
    }
}

/// Peak signal-to-noise ratio in dB of `a` against `b` for signals of peak `peak`
/// (1.0 for images in [0, 1]): `10 log10(peak^2 / MSE)`. Infinite for identical images.
pub fn psnr(a: &Image, b: &Image, peak: f32) -> Result<f64, KernelError> {
    if a.dims() != b.dims() || a.channels() != b.channels() {
        return Err(KernelError::invalid("image", "sizes differ"));
    }
    let mse = a
        .data()
        .iter()
        .zip(b.data())
        .map(|(x, y)| {
            let d = f64::from(*x) - f64::from(*y);
            d * d
        })
        .sum::<f64>()
        / a.data().len().max(1) as f64;
    Ok(10.0 * (f64::from(peak) * f64::from(peak) / mse).log10())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_max_skips_nan_and_matches_a_fold() {
        for n in [0usize, 1, 15, 16, 17, 100] {
            let data: Vec<f32> = (0..n)
                .map(|i| match i % 7 {
                    3 => f32::NAN,
                    k => (i as f32 * 0.37).sin() * k as f32,
                })
                .collect();
            let img = Image::from_vec(n.max(1), usize::from(n > 0), 1, data.clone());
            let Ok(img) = img else { continue };
            let want = data
                .iter()
                .filter(|v| !v.is_nan())
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
                    (lo.min(v), hi.max(v))
                });
            assert_eq!(img.min_max(), want, "{n}");
        }
        let nan = Image::from_vec(2, 1, 1, vec![f32::NAN; 2]).unwrap();
        assert_eq!(nan.min_max(), (f32::INFINITY, f32::NEG_INFINITY));
    }

    #[test]
    fn from_vec_checks_length() {
        assert!(Image::from_vec(2, 2, 1, vec![0.0; 4]).is_ok());
        assert!(Image::from_vec(2, 2, 1, vec![0.0; 5]).is_err());
        assert!(Image::from_vec(2, 2, 0, vec![]).is_err());
    }

    #[test]
    fn split_merge_round_trip() {
        let img = Image::from_fn(3, 2, 3, |x, y, c| (x + 10 * y + 100 * c) as f32);
        let back = Image::merge(&img.split()).unwrap();
        assert_eq!(img, back);
        assert_eq!(img.get(2, 1, 2), 212.0);
    }

    #[test]
    fn gray_is_mean_of_rgb() {
        let img = Image::from_vec(1, 1, 4, vec![0.3, 0.6, 0.9, 1.0]).unwrap();
        assert!((img.to_gray_mean().get(0, 0, 0) - 0.6).abs() < 1e-6);
    }

    #[test]
    fn psnr_of_known_error() {
        let a = Image::filled(4, 4, 1, 0.5);
        let b = Image::filled(4, 4, 1, 0.6);
        assert!((psnr(&a, &b, 1.0).unwrap() - 20.0).abs() < 1e-4);
    }
}
