//! Filtering within superpixels: edge-aware smoothing that never mixes two regions.
//!
//! Given a label map, every channel of an image is replaced within each superpixel by
//! - `Mean`: the mean of its finite samples there;
//! - `Plane`: the least-squares plane `v ~ a (x - x_c) + b (y - y_c) + c` through its finite
//!   samples there (`(x_c, y_c)` their centroid), evaluated at each pixel: the model of a
//!   slanted surface's disparity or of a smooth flow field. A superpixel whose finite samples
//!   are fewer than 3 or collinear (the normal matrix is singular) gets the mean.
//!
//! NaN or infinite samples (invalid disparity or flow) are ignored and filled from the model;
//! a superpixel with no finite sample of a channel is NaN there.

use crate::kernels::{Image, KernelError, Stop};

/// The model fitted within each superpixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SuperpixelFit {
    /// Constant: the mean.
    Mean,
    /// A plane in `(x, y)`.
    Plane,
}

/// Filters every channel of `img` within the superpixels of `labels` (`0..count`, the image's
/// size); see the module documentation.
pub fn superpixel_filter(
    img: &Image,
    labels: &[u32],
    fit: SuperpixelFit,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    let (w, h) = img.dims();
    super::check_labels(labels, w, h)?;
    let count = labels.iter().copied().max().map_or(0, |m| m as usize + 1);
    let c = img.channels();
    // Per label and channel: n, sx, sy, sv, sxx, sxy, syy, sxv, syv (coordinates relative to
    // the image centre for conditioning; the plane is then re-centred).
    const M: usize = 9;
    let mut acc = vec![0.0f64; count * c * M];
    let (ox, oy) = (w as f64 / 2.0, h as f64 / 2.0);
    for (i, (&l, px)) in labels.iter().zip(img.data().chunks_exact(c)).enumerate() {
        if i % (1 << 16) == 0 {
            stop.check()?;
        }
        let (x, y) = ((i % w) as f64 - ox, (i / w) as f64 - oy);
        for (k, &v) in px.iter().enumerate() {
            if !v.is_finite() {
                continue;
            }
            let v = f64::from(v);
            let a = &mut acc[(l as usize * c + k) * M..][..M];
            a[0] += 1.0;
            a[1] += x;
            a[2] += y;
            a[3] += v;
            if fit == SuperpixelFit::Plane {
                a[4] += x * x;
                a[5] += x * y;
                a[6] += y * y;
                a[7] += x * v;
                a[8] += y * v;
            }
        }
    }
    // Model per label and channel: value = p0 + p1 (x - xc) + p2 (y - yc).
    let models: Vec<[f64; 5]> = acc
        .chunks_exact(M)
        .map(|a| {
            let n = a[0];
            if n == 0.0 {
                return [f64::NAN, 0.0, 0.0, 0.0, 0.0];
            }
            let (xc, yc, mean) = (a[1] / n, a[2] / n, a[3] / n);
            if fit == SuperpixelFit::Mean || n < 3.0 {
                return [mean, 0.0, 0.0, xc, yc];
            }
            // Centred second moments.
            let sxx = a[4] - n * xc * xc;
            let sxy = a[5] - n * xc * yc;
            let syy = a[6] - n * yc * yc;
            let sxv = a[7] - n * xc * mean;
            let syv = a[8] - n * yc * mean;
            let det = sxx * syy - sxy * sxy;
            if det <= 1e-9 * (sxx * syy).max(1e-12) || det <= 1e-9 {
                return [mean, 0.0, 0.0, xc, yc];
            }
            let gx = (syy * sxv - sxy * syv) / det;
            let gy = (sxx * syv - sxy * sxv) / det;
            [mean, gx, gy, xc, yc]
        })
        .collect();
    let mut out = Image::zeros(w, h, c);
    for (i, (&l, o)) in labels
        .iter()
        .zip(out.data_mut().chunks_exact_mut(c))
        .enumerate()
    {
        let (x, y) = ((i % w) as f64 - ox, (i / w) as f64 - oy);
        for (k, ok) in o.iter_mut().enumerate() {
            let m = &models[l as usize * c + k];
            *ok = (m[0] + m[1] * (x - m[3]) + m[2] * (y - m[4])) as f32;
        }
    }
    Ok(out)
}
