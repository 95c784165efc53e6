//! Gray-level (and binary) morphology: erosion, dilation, opening, closing.
//!
//! With footprint `B` (offsets `b` relative to its anchor) and pixels outside the image
//! *absent* (ignored, OpenCV's default border for `erode` / `dilate`):
//! - erosion `(f ⊖ B)(p) = min_{b in B} f(p + b)`,
//! - dilation `(f ⊕ B)(p) = max_{b in B} f(p - b)` (the reflected footprint, the mathematical
//!   convention; for symmetric footprints, all the named shapes, this is `cv2.dilate` with the
//!   same kernel, for asymmetric ones `cv2.dilate` with the kernel and anchor flipped),
//! - opening `(f ⊖ B) ⊕ B`, closing `(f ⊕ B) ⊖ B`; both idempotent.
//!
//! `iterations` repeats the elementary operation: erosion / dilation `k` times, and for
//! opening (closing) `k` erosions then `k` dilations (the reverse), as OpenCV's
//! `morphologyEx`. Binary images are gray images holding 0 and 1. Channels are independent.
//! The min/max kernels are those of [`super::rank`] (8-bit data on `u8`, van Herk / Gil-Werman
//! for rectangles, run decomposition otherwise).

use super::footprint::Footprint;
use super::rank::{Sample, map_planes_u8, map_planes_u8_or_f32, minmax_absent};
use crate::kernels::range::Range;
use crate::kernels::{Image, Image8, KernelError, Stop};

/// The morphological operations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MorphOp {
    /// Minimum over the footprint.
    Erode,
    /// Maximum over the reflected footprint.
    Dilate,
    /// Erode then dilate: removes bright details smaller than the footprint.
    Open,
    /// Dilate then erode: removes dark details smaller than the footprint.
    Close,
}

/// Accepted `iterations` (repetitions of the operation).
pub const ITERATIONS: Range = Range::int(1, 100);

#[allow(clippy::too_many_arguments)]
fn plane_op<T: Sample, const L: usize>(
    plane: &[T],
    w: usize,
    h: usize,
    op: MorphOp,
    fp: &Footprint,
    refl: &Footprint,
    iterations: usize,
    stop: Stop<'_>,
) -> Result<Vec<T>, KernelError> {
    let steps: &[bool] = match op {
        MorphOp::Erode => &[true],
        MorphOp::Dilate => &[false],
        MorphOp::Open => &[true, false],
        MorphOp::Close => &[false, true],
    };
    let mut cur: Option<Vec<T>> = None;
    for &min in steps {
        for _ in 0..iterations {
            stop.check()?;
            let f = if min { fp } else { refl };
            let src = cur.as_deref().unwrap_or(plane);
            cur =
                Some(minmax_absent::<T, L>(src, w, h, min, f, stop).ok_or(KernelError::Cancelled)?);
        }
    }
    Ok(cur.unwrap_or_else(|| plane.to_vec()))
}

/// Morphology on one 8-bit plane (`w x h`, row-major): the kernel behind [`morphology`].
pub fn morphology_u8(
    src: &[u8],
    w: usize,
    h: usize,
    op: MorphOp,
    footprint: &Footprint,
    iterations: usize,
    stop: Stop<'_>,
) -> Result<Vec<u8>, KernelError> {
    ITERATIONS.check("iterations", iterations)?;
    if src.len() != w * h {
        return Err(KernelError::invalid("image", "plane size mismatch"));
    }
    if w == 0 || h == 0 {
        return Ok(Vec::new());
    }
    let refl = footprint.reflected();
    plane_op::<u8, 32>(src, w, h, op, footprint, &refl, iterations, stop)
}

/// `op` with `footprint`, `iterations` times (in `[1, 100]`), on every channel (see the module
/// doc).
pub fn morphology(
    img: &Image,
    op: MorphOp,
    footprint: &Footprint,
    iterations: usize,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    ITERATIONS.check("iterations", iterations)?;
    let (w, h) = img.dims();
    if w == 0 || h == 0 {
        return Ok(img.clone());
    }
    let refl = footprint.reflected();
    map_planes_u8_or_f32(
        img,
        Some(&|p: &[u8]| plane_op::<u8, 32>(p, w, h, op, footprint, &refl, iterations, stop)),
        &|p: &[f32]| plane_op::<f32, 8>(p, w, h, op, footprint, &refl, iterations, stop),
    )
}

/// [`morphology`] on an 8-bit image: the same answer, in bytes.
pub fn morphology8(
    img: &Image8,
    op: MorphOp,
    footprint: &Footprint,
    iterations: usize,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    ITERATIONS.check("iterations", iterations)?;
    let (w, h) = img.dims();
    if w == 0 || h == 0 {
        return Ok(img.clone());
    }
    let refl = footprint.reflected();
    map_planes_u8(img, &|p: &[u8]| {
        plane_op::<u8, 32>(p, w, h, op, footprint, &refl, iterations, stop)
    })
}

/// Reference: the definitions evaluated directly (absent pixels skipped).
pub fn morphology_naive(
    img: &Image,
    op: MorphOp,
    footprint: &Footprint,
    iterations: usize,
) -> Image {
    fn elementary(img: &Image, offs: &[(isize, isize)], min: bool) -> Image {
        let (w, h) = img.dims();
        Image::from_fn(w, h, img.channels(), |x, y, c| {
            let mut acc = if min {
                f32::INFINITY
            } else {
                f32::NEG_INFINITY
            };
            for &(dx, dy) in offs {
                let (sx, sy) = (x as isize + dx, y as isize + dy);
                if sx >= 0 && sy >= 0 && (sx as usize) < w && (sy as usize) < h {
                    let v = img.get(sx as usize, sy as usize, c);
                    acc = if min { acc.min(v) } else { acc.max(v) };
                }
            }
            acc
        })
    }
    let offs = footprint.offsets();
    let neg: Vec<(isize, isize)> = offs.iter().map(|&(x, y)| (-x, -y)).collect();
    let steps: &[bool] = match op {
        MorphOp::Erode => &[true],
        MorphOp::Dilate => &[false],
        MorphOp::Open => &[true, false],
        MorphOp::Close => &[false, true],
    };
    let mut cur = img.clone();
    for &min in steps {
        for _ in 0..iterations {
            cur = elementary(&cur, if min { &offs } else { &neg }, min);
        }
    }
    cur
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::rng;

    fn footprints() -> Vec<Footprint> {
        vec![
            Footprint::square(1).unwrap(),
            Footprint::square(3).unwrap(),
            Footprint::square(9).unwrap(),
            Footprint::rect(2, 5).unwrap(),
            Footprint::disk(7).unwrap(),
            Footprint::cross(5).unwrap(),
            Footprint::from_mask(
                3,
                3,
                vec![true, true, false, false, true, false, false, false, true],
                Some((0, 0)),
            )
            .unwrap(),
        ]
    }

    #[test]
    fn matches_naive_gray_binary_float() {
        let mut r = rng(5);
        let gray = Image::from_fn(33, 29, 1, |_, _, _| (r() % 256) as f32 / 255.0);
        let binary = Image::from_fn(31, 30, 2, |_, _, _| r().is_multiple_of(5) as u8 as f32);
        let float = Image::from_fn(27, 25, 1, |_, _, _| (r() % 100_000) as f32 * 1.37e-5);
        for img in [&gray, &binary, &float] {
            for fp in &footprints() {
                for op in [
                    MorphOp::Erode,
                    MorphOp::Dilate,
                    MorphOp::Open,
                    MorphOp::Close,
                ] {
                    for it in [1, 2] {
                        let got = morphology(img, op, fp, it, Stop::never()).unwrap();
                        let want = morphology_naive(img, op, fp, it);
                        assert_eq!(got, want, "{op:?} x{it} {}x{}", fp.width(), fp.height());
                    }
                }
            }
        }
    }

    #[test]
    fn rejects_bad_iterations() {
        let img = Image::zeros(4, 4, 1);
        let fp = Footprint::square(3).unwrap();
        assert!(morphology(&img, MorphOp::Erode, &fp, 0, Stop::never()).is_err());
    }

    proptest::proptest! {
        #[test]
        fn opening_and_closing_are_idempotent(seed in 0u64..500, w in 1usize..24, h in 1usize..24, k in 0usize..7) {
            let mut r = rng(seed);
            let img = Image::from_fn(w, h, 1, |_, _, _| (r() % 256) as f32 / 255.0);
            let fp = footprints().swap_remove(k);
            for op in [MorphOp::Open, MorphOp::Close] {
                let once = morphology(&img, op, &fp, 1, Stop::never()).unwrap();
                let twice = morphology(&once, op, &fp, 1, Stop::never()).unwrap();
                proptest::prop_assert_eq!(&once, &twice);
            }
            // Anti-extensive opening, extensive closing.
            let o = morphology(&img, MorphOp::Open, &fp, 1, Stop::never()).unwrap();
            let c = morphology(&img, MorphOp::Close, &fp, 1, Stop::never()).unwrap();
            for ((a, b), d) in o.data().iter().zip(img.data()).zip(c.data()) {
                proptest::prop_assert!(a <= b && b <= d);
            }
        }
    }
}
