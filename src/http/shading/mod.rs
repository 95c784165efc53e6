//! `/v1/shading/*`: photometric stereo, light calibration from a chrome ball, Lambertian
//! rendering. Frame (API.md): x right, y up, z towards the camera; depth is height along +z in
//! pixels.

pub mod calibrate;
pub mod photometric;
pub mod render;

use crate::http::codec::ImageInput;
use crate::http::error::ApiError;
use crate::http::op::{OpCtx, OpEntry, entry};
use crate::kernels::Image;

/// The shading family's operations.
pub fn ops() -> Vec<OpEntry> {
    vec![
        entry::<photometric::PhotometricStereoOp>(),
        entry::<calibrate::CalibrateLights>(),
        entry::<render::Render>(),
    ]
}

/// The largest image stack (`images x width x height`) a request may decode, in units of the
/// pixel limit.
pub const STACK_PIXEL_FACTOR: u64 = 4;

/// Decodes `images[i]` to one channel each (the mean of the channels), all of one size, the
/// stack at most [`STACK_PIXEL_FACTOR`] times the pixel limit (413 beyond it).
pub fn decode_gray_stack(
    ctx: &mut OpCtx<'_>,
    inputs: &[ImageInput],
) -> Result<Vec<Image>, ApiError> {
    let mut out: Vec<Image> = Vec::with_capacity(inputs.len());
    for (i, input) in inputs.iter().enumerate() {
        let field = format!("images[{i}]");
        let img = ctx.decode(&field, input)?;
        if i == 0 {
            let stack = inputs.len() as u64 * img.pixels() as u64;
            let limit = STACK_PIXEL_FACTOR * ctx.max_pixels();
            if stack > limit {
                return Err(ApiError::too_large(
                    "images",
                    format!(
                        "{} images of {} x {} are {stack} pixels, over the limit of {limit} ({STACK_PIXEL_FACTOR} x the pixel limit)",
                        inputs.len(),
                        img.width(),
                        img.height()
                    ),
                ));
            }
        } else if img.dims() != out[0].dims() {
            return Err(ApiError::invalid(
                &field,
                format!(
                    "must be the size of images[0] ({} x {}), got {} x {}",
                    out[0].width(),
                    out[0].height(),
                    img.width(),
                    img.height()
                ),
            ));
        }
        out.push(if img.channels() == 1 {
            img
        } else {
            img.to_gray_mean()
        });
    }
    Ok(out)
}

/// Decodes a mask of `(w, h)`: a pixel is in when the mean of its channels is above 0.5 (a PNG
/// mask of 0 / 255 is 0 / 1).
pub fn decode_mask(
    ctx: &mut OpCtx<'_>,
    input: &ImageInput,
    (w, h): (usize, usize),
) -> Result<Vec<bool>, ApiError> {
    let m = ctx.decode("mask", input)?;
    if m.dims() != (w, h) {
        return Err(ApiError::invalid(
            "mask",
            format!(
                "must be the size of the images ({w} x {h}), got {} x {}",
                m.width(),
                m.height()
            ),
        ));
    }
    let c = m.channels();
    Ok(m.data()
        .chunks_exact(c)
        .map(|px| px.iter().sum::<f32>() / c as f32 > 0.5)
        .collect())
}
