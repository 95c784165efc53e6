//! Plane plumbing shared by the order filters (rank, morphology, equalisation): single-channel
//! planes and their padding, (de)interleaving, and the per-plane dispatch to the 8-bit kernel
//! when every sample is an exact 8-bit level `k / 255`, to the float kernel otherwise.
//!
//! Padding follows [`crate::kernels::border`]: sample `i` of a padded row of left reach `l` is
//! `src[source_index(i - l)]`, or `fill` where the padding supplies a constant.

use rayon::prelude::*;

use super::Sample;
use crate::kernels::border::{Padding, source_index};
use crate::kernels::{Image, Image8, KernelError};

/// A single-channel row-major plane.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Plane<T> {
    pub w: usize,
    pub h: usize,
    pub data: Vec<T>,
}

impl<T: Sample> Plane<T> {
    #[inline]
    pub(crate) fn row(&self, y: usize) -> &[T] {
        &self.data[y * self.w..(y + 1) * self.w]
    }
}

/// Pads a `w x h` plane by `l, r, t, b` samples; where `padding` gives no source sample
/// (zero / constant) `fill` is used.
#[allow(clippy::too_many_arguments)]
pub(crate) fn pad_plane<T: Sample>(
    src: &[T],
    w: usize,
    h: usize,
    (l, r, t, b): (usize, usize, usize, usize),
    padding: Padding,
    fill: T,
) -> Plane<T> {
    let pw = w + l + r;
    let ph = h + t + b;
    let xs: Vec<Option<usize>> = (0..pw)
        .map(|i| source_index(i as isize - l as isize, w, padding))
        .collect();
    let mut data = vec![fill; pw * ph];
    data.par_chunks_mut(pw).enumerate().for_each(|(j, row)| {
        if let Some(sy) = source_index(j as isize - t as isize, h, padding) {
            let s = &src[sy * w..(sy + 1) * w];
            row[l..l + w].copy_from_slice(s);
            for i in (0..l).chain(l + w..pw) {
                row[i] = xs[i].map_or(fill, |sx| s[sx]);
            }
        }
    });
    Plane { w: pw, h: ph, data }
}

/// A plane and how to extend it: padded rows are built on the fly, band by band, so the
/// separable min/max never copies the whole image.
#[derive(Clone, Copy)]
pub(crate) struct Source<'a, T> {
    pub(super) src: &'a [T],
    pub(super) w: usize,
    pub(super) h: usize,
    /// `(left, right, top, bottom)` padding.
    pub(super) reach: (usize, usize, usize, usize),
    pub(super) padding: Padding,
    pub(super) fill: T,
}

impl<T: Sample> Source<'_, T> {
    /// Padded row `j` (`0..h + top + bottom`) into `dst` (`w + left + right` long).
    #[inline]
    pub(super) fn padded_row(&self, j: usize, dst: &mut [T]) {
        let (l, _, t, _) = self.reach;
        let w = self.w;
        match source_index(j as isize - t as isize, self.h, self.padding) {
            None => dst.fill(self.fill),
            Some(sy) => {
                let s = &self.src[sy * w..(sy + 1) * w];
                dst[l..l + w].copy_from_slice(s);
                for i in (0..l).chain(l + w..dst.len()) {
                    dst[i] = source_index(i as isize - l as isize, w, self.padding)
                        .map_or(self.fill, |sx| s[sx]);
                }
            }
        }
    }
}

/// Splits interleaved samples into planes.
pub(crate) fn deinterleave<T: Copy + Default>(data: &[T], c: usize) -> Vec<Vec<T>> {
    if c == 1 {
        return vec![data.to_vec()];
    }
    let n = data.len() / c;
    let mut planes = vec![vec![T::default(); n]; c];
    for (i, px) in data.chunks_exact(c).enumerate() {
        for (k, &v) in px.iter().enumerate() {
            planes[k][i] = v;
        }
    }
    planes
}

/// Interleaves planes.
pub(crate) fn interleave<T: Copy + Default>(planes: Vec<Vec<T>>) -> Vec<T> {
    let c = planes.len();
    if c == 1 {
        return planes.into_iter().next().unwrap_or_default();
    }
    let n = planes[0].len();
    let mut out = vec![T::default(); n * c];
    for (i, px) in out.chunks_exact_mut(c).enumerate() {
        for (k, v) in px.iter_mut().enumerate() {
            *v = planes[k][i];
        }
    }
    out
}

/// One plane in, one plane out (row-major, `width x height`).
pub(crate) type PlaneOp<'a, T> = dyn Fn(&[T]) -> Result<Vec<T>, KernelError> + 'a;

/// Applies a per-plane operation to every channel of `img` and interleaves the results: on
/// exactly 8-bit data (every sample `k / 255`, see [`Image8::from_f32_exact`]) through `u8_op` when one is
/// given, converting back exactly; otherwise through `f32_op`.
pub(crate) fn map_planes_u8_or_f32(
    img: &Image,
    u8_op: Option<&PlaneOp<'_, u8>>,
    f32_op: &PlaneOp<'_, f32>,
) -> Result<Image, KernelError> {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    if let Some(u8_op) = u8_op
        && let Some(img8) = Image8::from_f32_exact(img)
    {
        return Ok(map_planes_u8(&img8, u8_op)?.to_f32());
    }
    let split;
    let planes: Vec<&[f32]> = if c == 1 {
        vec![img.data()]
    } else {
        split = deinterleave(img.data(), c);
        split.iter().map(|p| p.as_slice()).collect()
    };
    let planes = planes
        .iter()
        .map(|p| f32_op(p))
        .collect::<Result<Vec<_>, _>>()?;
    Image::from_vec(w, h, c, interleave(planes))
}

/// Applies a per-plane operation to every channel of an 8-bit image and interleaves the results.
pub(crate) fn map_planes_u8(img: &Image8, op: &PlaneOp<'_, u8>) -> Result<Image8, KernelError> {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let planes = if c == 1 {
        vec![op(img.data())?]
    } else {
        deinterleave(img.data(), c)
            .iter()
            .map(|p| op(p))
            .collect::<Result<Vec<_>, _>>()?
    };
    Image8::from_vec(w, h, c, interleave(planes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::rng;

    const PADS: [Padding; 6] = [
        Padding::Zero,
        Padding::Constant(0.5),
        Padding::Replicate,
        Padding::Circular,
        Padding::Reflect,
        Padding::Symmetric,
    ];

    #[test]
    fn interleave_inverts_deinterleave() {
        let mut r = rng(3);
        for c in 1..5 {
            let data: Vec<u8> = (0..7 * 5 * c).map(|_| r() as u8).collect();
            let planes = deinterleave(&data, c);
            assert_eq!(planes.len(), c);
            for (k, p) in planes.iter().enumerate() {
                assert!(p.iter().enumerate().all(|(i, &v)| v == data[i * c + k]));
            }
            assert_eq!(interleave(planes), data);
        }
    }

    #[test]
    fn padded_rows_follow_the_padding() {
        let (w, h) = (5, 4);
        let src: Vec<u8> = (0..(w * h) as u8).collect();
        let reach = (3, 6, 2, 7);
        for padding in PADS {
            let p = pad_plane(&src, w, h, reach, padding, 99);
            assert_eq!((p.w, p.h), (w + 9, h + 9));
            let s = Source {
                src: &src,
                w,
                h,
                reach,
                padding,
                fill: 99,
            };
            let mut row = vec![0u8; p.w];
            for j in 0..p.h {
                s.padded_row(j, &mut row);
                assert_eq!(row, p.row(j), "{padding:?} row {j}");
                for (i, &v) in row.iter().enumerate() {
                    let sx = source_index(i as isize - 3, w, padding);
                    let sy = source_index(j as isize - 2, h, padding);
                    let want = match (sx, sy) {
                        (Some(x), Some(y)) => src[y * w + x],
                        _ => 99,
                    };
                    assert_eq!(v, want, "{padding:?} ({i}, {j})");
                }
            }
        }
    }

    #[test]
    fn exact_levels_take_the_u8_path() {
        let exact = Image::from_fn(6, 3, 2, |x, y, c| {
            ((x * 40 + y * 7 + c) % 256) as f32 / 255.0
        });
        let mut inexact = exact.clone();
        inexact.set(1, 1, 1, 0.123_456);
        let used_u8 = std::cell::Cell::new(0);
        let u8_op = |p: &[u8]| {
            used_u8.set(used_u8.get() + 1);
            Ok(p.iter().map(|&v| 255 - v).collect())
        };
        let f32_op = |p: &[f32]| Ok(p.iter().map(|&v| 1.0 - v).collect());
        let a = map_planes_u8_or_f32(&exact, Some(&u8_op), &f32_op).unwrap();
        assert_eq!(used_u8.get(), 2);
        let b = map_planes_u8_or_f32(&inexact, Some(&u8_op), &f32_op).unwrap();
        assert_eq!(used_u8.get(), 2);
        let c = map_planes_u8_or_f32(&exact, None, &f32_op).unwrap();
        for ((&x, &y), &v) in a.data().iter().zip(c.data()).zip(exact.data()) {
            assert_eq!(x, (255.0 - (v * 255.0).round()) / 255.0);
            assert!((x - y).abs() < 1e-6);
        }
        assert_eq!(b.get(1, 1, 1), 1.0 - 0.123_456);
    }
}
