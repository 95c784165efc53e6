//! Panoramas: two or more overlapping images, in order, registered pairwise and blended into
//! one frame.
//!
//! 1. Each neighbour pair `(i, i + 1)` is registered by [`match_images`] (homography, RANSAC):
//!    `H_i` maps image `i` to image `i + 1`.
//! 2. The reference is image `r = (n - 1) / 2` (the first of two); every image is mapped into
//!    its frame by chaining: `H_{i->r} = H_{r-1} ... H_i` for `i < r`, the inverses for `i > r`.
//! 3. The panorama covers the union of the mapped images' corners, from
//!    `floor(min)` to `ceil(max)`; its pixel `(u, v)` is reference position `(u + ox, v + oy)`.
//! 4. Feather blending: every image, premultiplied by its weight, is warped bilinearly (zero
//!    outside) together with its weight map `w(x, y) = min(x + 1, y + 1, W - x, H - y)` (the distance to its border, so the
//!    weights fall to 0 at each image's edge and seams fade out); the panorama is
//!    `sum w_i I_i / sum w_i` where some weight is positive, 0 elsewhere.

use nalgebra::Matrix3;

use super::image_match::{ImageMatchParams, match_images};
use crate::kernels::warp::perspective::mapped_bounds;
use crate::kernels::warp::{WarpParams, WarpSampling, warp_perspective};
use crate::kernels::{Image, KernelError, Padding, Stop};

/// Most images a panorama takes.
pub const MAX_IMAGES: usize = 16;

/// Settings of [`stitch`].
#[derive(Clone, Debug, PartialEq)]
pub struct StitchParams {
    /// Pairwise registration (homography by RANSAC).
    pub matching: ImageMatchParams,
    /// Largest panorama (`width * height`).
    pub max_pixels: u64,
}

impl Default for StitchParams {
    fn default() -> Self {
        Self {
            matching: ImageMatchParams::default(),
            max_pixels: 1 << 26,
        }
    }
}

/// What [`stitch`] made.
#[derive(Clone, Debug, PartialEq)]
pub struct Panorama {
    /// The blended panorama (the channels of the inputs).
    pub image: Image,
    /// Per input, the homography from its pixels to panorama pixels.
    pub homographies: Vec<Matrix3<f64>>,
    /// Inliers of each neighbour registration.
    pub inliers: Vec<usize>,
}

fn translation(dx: f64, dy: f64) -> Matrix3<f64> {
    Matrix3::new(1.0, 0.0, dx, 0.0, 1.0, dy, 0.0, 0.0, 1.0)
}

/// Stitches `images` (in order, each overlapping the next) into one panorama (module docs).
/// Errors: fewer than 2 or more than [`MAX_IMAGES`] images, different channel counts, a pair
/// that cannot be registered (naming `images[i]`), a panorama over `max_pixels` or one that
/// reaches the line at infinity.
pub fn stitch(
    images: &[Image],
    params: &StitchParams,
    stop: Stop<'_>,
) -> Result<Panorama, KernelError> {
    let n = images.len();
    if !(2..=MAX_IMAGES).contains(&n) {
        return Err(KernelError::invalid(
            "images",
            format!("must hold 2 to {MAX_IMAGES} images, got {n}"),
        ));
    }
    let c = images[0].channels();
    if let Some(i) = images.iter().position(|im| im.channels() != c) {
        return Err(KernelError::invalid(
            format!("images[{i}]"),
            format!("must have the {c} channels of images[0]"),
        ));
    }
    let mut pair = Vec::with_capacity(n - 1);
    let mut inliers = Vec::with_capacity(n - 1);
    for i in 0..n - 1 {
        let m =
            match_images(&images[i], &images[i + 1], &params.matching, stop).map_err(
                |e| match e {
                    KernelError::Invalid { message, .. } => KernelError::invalid(
                        format!("images[{}]", i + 1),
                        format!("cannot be registered to images[{i}]: {message}"),
                    ),
                    e => e,
                },
            )?;
        inliers.push(m.fit.inliers.len());
        pair.push(m.fit.matrix);
    }
    let r = (n - 1) / 2;
    let mut to_ref = vec![Matrix3::identity(); n];
    for i in (0..r).rev() {
        to_ref[i] = to_ref[i + 1] * pair[i];
    }
    for i in r + 1..n {
        let inv = pair[i - 1].try_inverse().ok_or_else(|| {
            KernelError::invalid(format!("images[{i}]"), "its homography is singular")
        })?;
        to_ref[i] = to_ref[i - 1] * inv;
    }
    let mut b = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for (i, (h, im)) in to_ref.iter().zip(images).enumerate() {
        let m = mapped_bounds(h, im.width(), im.height()).ok_or_else(|| {
            KernelError::invalid(
                format!("images[{i}]"),
                "maps beyond the horizon of the reference view (too wide a panorama for one plane)",
            )
        })?;
        b = [
            b[0].min(m[0]),
            b[1].min(m[1]),
            b[2].max(m[2]),
            b[3].max(m[3]),
        ];
    }
    // Bounds within 0.01 px of a whole pixel snap to it (registration noise would otherwise add
    // a row or column of slivers).
    let (ox, oy) = ((b[0] + 0.01).floor(), (b[1] + 0.01).floor());
    let (w, h) = (
        ((b[2] - 0.01).ceil() - ox) as u64 + 1,
        ((b[3] - 0.01).ceil() - oy) as u64 + 1,
    );
    if w.saturating_mul(h) > params.max_pixels || w > 1 << 16 || h > 1 << 16 {
        return Err(KernelError::invalid(
            "images",
            format!(
                "the panorama would be {w} x {h}, over the limit of {} pixels",
                params.max_pixels
            ),
        ));
    }
    let (w, h) = (w as usize, h as usize);
    let wp = WarpParams {
        offset: [ox, oy],
        sampling: WarpSampling::Bilinear,
        padding: Padding::Zero,
        ..WarpParams::new(w, h)
    };
    let mut acc = vec![0.0f32; w * h * c];
    let mut wsum = vec![0.0f32; w * h];
    for (hm, im) in to_ref.iter().zip(images) {
        stop.check()?;
        let (iw, ih) = im.dims();
        // The image premultiplied by its weight, warped beside the weight: where bilinear taps
        // straddle the image's edge both fall off together and their ratio stays the image's.
        let weight = |x: usize, y: usize| (x + 1).min(y + 1).min(iw - x).min(ih - y) as f32;
        let weighted = Image::from_fn(iw, ih, c + 1, |x, y, k| {
            if k < c {
                weight(x, y) * im.get(x, y, k)
            } else {
                weight(x, y)
            }
        });
        let warped = warp_perspective(&weighted, hm, &wp, stop)?;
        for (p, px) in warped.data().chunks_exact(c + 1).enumerate() {
            if px[c] > 0.0 {
                wsum[p] += px[c];
                for k in 0..c {
                    acc[p * c + k] += px[k];
                }
            }
        }
    }
    for (p, &s) in wsum.iter().enumerate() {
        for k in 0..c {
            acc[p * c + k] = if s > 0.0 { acc[p * c + k] / s } else { 0.0 };
        }
    }
    let to_pano = translation(-ox, -oy);
    Ok(Panorama {
        image: Image::from_vec(w, h, c, acc)?,
        homographies: to_ref.iter().map(|m| to_pano * m).collect(),
        inliers,
    })
}

/// Estimated peak memory (bytes) of [`stitch`] on images of the given `(width, height)` and
/// `channels` channels. The panorama's size is only known after registration; overlapping
/// neighbours make it at most about the sum of the inputs, so it is taken as that sum (capped
/// at `max_pixels`): the panorama (f32 `channels`) and its weight and accumulator planes (4 + 4
/// x channels), plus per input its gray copy, pyramid and features (about 4 f32 planes).
pub fn peak_bytes(sizes: &[(usize, usize)], channels: usize, max_pixels: u64) -> u64 {
    let c = channels.max(1) as u64;
    let inputs = sizes.iter().fold(0u64, |a, &(w, h)| {
        a.saturating_add((w as u64).saturating_mul(h as u64))
    });
    let pano = inputs.min(max_pixels);
    pano.saturating_mul(4 + 8 * c)
        .saturating_add(inputs.saturating_mul(16))
}
