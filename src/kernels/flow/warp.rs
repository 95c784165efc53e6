//! Warping by a flow: backward warping of frame 2 onto frame 1, and halfway interpolation.

use super::pyramid::bilinear;
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError};

/// Accepted interpolation time `t` of [`interpolate_frame`] (0 = frame1, 1 = frame2).
pub const TIME: Range = Range::closed(0.0, 1.0);

fn check_flow(img: &Image, flow: &Image) -> Result<(), KernelError> {
    if flow.channels() != 2 {
        return Err(KernelError::invalid(
            "flow",
            format!("must have 2 channels (u, v), got {}", flow.channels()),
        ));
    }
    if flow.dims() != img.dims() {
        return Err(KernelError::invalid(
            "flow",
            format!(
                "is {}x{} but the image is {}x{}",
                flow.width(),
                flow.height(),
                img.width(),
                img.height()
            ),
        ));
    }
    Ok(())
}

/// `out(x, y) = frame2(x + u(x, y), y + v(x, y))`, bilinear, sample points clamped to the
/// image (replicated border). With the true flow, `out` looks like frame 1. Any channel count.
pub fn warp_back(frame2: &Image, flow: &Image) -> Result<Image, KernelError> {
    check_flow(frame2, flow)?;
    let (w, h) = frame2.dims();
    let planes = frame2.split();
    let mut out = Image::zeros(w, h, frame2.channels());
    let ch = frame2.channels();
    for y in 0..h {
        for x in 0..w {
            let (u, v) = (flow.get(x, y, 0), flow.get(x, y, 1));
            for (c, p) in planes.iter().enumerate() {
                out.data_mut()[(y * w + x) * ch + c] =
                    bilinear(p.data(), w, h, x as f32 + u, y as f32 + v);
            }
        }
    }
    Ok(out)
}

/// Frame at time `t` in [0, 1] between frame 1 (t = 0) and frame 2 (t = 1) for morphing.
///
/// Uses the flow at the output pixel (the usual "flow at the same position" approximation,
/// accurate where the flow is smooth): `out(p) = (1 - t) frame1(p - t f(p)) + t frame2(p + (1 - t) f(p))`.
pub fn interpolate_frame(
    frame1: &Image,
    frame2: &Image,
    flow: &Image,
    t: f32,
) -> Result<Image, KernelError> {
    TIME.check("t", t)?;
    check_flow(frame1, flow)?;
    if frame1.dims() != frame2.dims() || frame1.channels() != frame2.channels() {
        return Err(KernelError::invalid(
            "frame2",
            "must match frame1 in size and channels",
        ));
    }
    let (w, h) = frame1.dims();
    let ch = frame1.channels();
    let (p1, p2) = (frame1.split(), frame2.split());
    let mut out = Image::zeros(w, h, ch);
    for y in 0..h {
        for x in 0..w {
            let (u, v) = (flow.get(x, y, 0), flow.get(x, y, 1));
            let (xf, yf) = (x as f32, y as f32);
            for c in 0..ch {
                let a = bilinear(p1[c].data(), w, h, xf - t * u, yf - t * v);
                let b = bilinear(p2[c].data(), w, h, xf + (1.0 - t) * u, yf + (1.0 - t) * v);
                out.data_mut()[(y * w + x) * ch + c] = (1.0 - t) * a + t * b;
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warp_back_undoes_a_translation() {
        let f = |x: f32, y: f32| (0.3 * x).sin() + (0.2 * y).cos();
        let f1 = Image::from_fn(20, 16, 1, |x, y, _| f(x as f32, y as f32));
        // frame2(x, y) = frame1(x - 1.5, y - 0.5): flow (1.5, 0.5).
        let f2 = Image::from_fn(20, 16, 1, |x, y, _| f(x as f32 - 1.5, y as f32 - 0.5));
        let flow = Image::from_fn(20, 16, 2, |_, _, c| if c == 0 { 1.5 } else { 0.5 });
        let w = warp_back(&f2, &flow).unwrap();
        for y in 2..14 {
            for x in 2..17 {
                assert!((w.get(x, y, 0) - f1.get(x, y, 0)).abs() < 0.03);
            }
        }
        let mid = interpolate_frame(&f1, &f2, &flow, 0.5).unwrap();
        assert!((mid.get(8, 8, 0) - f(8.0 - 0.75, 8.0 - 0.25)).abs() < 0.03);
        assert!(warp_back(&f2, &Image::zeros(3, 3, 2)).is_err());
        assert!(interpolate_frame(&f1, &f2, &flow, 1.5).is_err());
    }
}
