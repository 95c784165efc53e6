//! Images to tensors and back, as a model's [`Preprocessing`] declares.
//!
//! Forward ([`to_tensor`]): colour (gray = mean of R, G, B; RGB repeats a gray image), resize to
//! the declared `width x height` with the service's resize kernel (area or bilinear, OpenCV's
//! rules), then per channel `x' = (x * scale - mean[c]) / std[c]`, laid out NCHW as
//! `[1, C, H, W]`. Backward ([`from_tensor`]): the inverse affine map per channel,
//! `x = (x' * std[c] + mean[c]) / scale`, from `[1, C, H, W]` to an interleaved image.

use crate::infer::{ColorRule, HostTensor, InferError, Preprocessing, ResizeRule, TensorData};
use crate::kernels::warp::{Interpolation, resize};
use crate::kernels::{Image, KernelError, Stop};

fn per_channel(v: &[f32], c: usize, default: f32) -> f32 {
    match v.len() {
        0 => default,
        1 => v[0],
        _ => v[c],
    }
}

/// The image as the model's input tensor `[1, C, H, W]`.
pub fn to_tensor(
    img: &Image,
    p: &Preprocessing,
    stop: Stop<'_>,
) -> Result<HostTensor, KernelError> {
    let img = match (p.color, img.channels()) {
        (ColorRule::Gray, 1) => img.clone(),
        (ColorRule::Gray, _) => img.to_gray_mean(),
        (ColorRule::Rgb, 3) => img.clone(),
        (ColorRule::Rgb, 1) => Image::merge(&[img.clone(), img.clone(), img.clone()])?,
        (ColorRule::Rgb, n) => {
            return Err(KernelError::invalid(
                "image",
                format!("the model takes RGB; the image has {n} channels"),
            ));
        }
    };
    let img = match (p.width, p.height) {
        (Some(w), Some(h)) => {
            let interp = match p.resize {
                ResizeRule::Area => Interpolation::Area,
                ResizeRule::Bilinear => Interpolation::Bilinear,
            };
            resize(&img, w, h, interp, stop)?
        }
        _ => img,
    };
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let mut out = vec![0f32; w * h * c];
    let data = img.data();
    for ch in 0..c {
        let mean = per_channel(&p.mean, ch, 0.0);
        let std = per_channel(&p.std, ch, 1.0);
        let plane = &mut out[ch * w * h..(ch + 1) * w * h];
        for (i, o) in plane.iter_mut().enumerate() {
            *o = (data[i * c + ch] * p.scale - mean) / std;
        }
    }
    Ok(HostTensor {
        shape: vec![1, c, h, w],
        data: TensorData::Fp32(out),
    })
}

/// An image-model output `[1, C, H, W]` (FP32) as an image, the preprocessing undone.
pub fn from_tensor(t: &HostTensor, p: &Preprocessing) -> Result<Image, InferError> {
    let TensorData::Fp32(v) = &t.data else {
        return Err(InferError::Engine(format!(
            "an image output must be FP32, the model gave {}",
            t.data.datatype()
        )));
    };
    let [1, c, h, w] = t.shape[..] else {
        return Err(InferError::Engine(format!(
            "an image output must have shape [1, C, H, W], the model gave {:?}",
            t.shape
        )));
    };
    let mut data = vec![0f32; w * h * c];
    for ch in 0..c {
        let mean = per_channel(&p.mean, ch, 0.0);
        let std = per_channel(&p.std, ch, 1.0);
        let plane = &v[ch * w * h..(ch + 1) * w * h];
        for (i, x) in plane.iter().enumerate() {
            data[i * c + ch] = (x * std + mean) / p.scale;
        }
    }
    Image::from_vec(w, h, c, data).map_err(|e| InferError::Engine(e.to_string()))
}
