//! Images to tensors and back, as a model's [`Preprocessing`] declares.
//!
//! Forward ([`to_tensor`]): colour (gray = mean of R, G, B; RGB repeats a gray image), resize to
//! the declared `width x height` with the service's resize kernel (area or bilinear, OpenCV's
//! rules), then per channel `x' = (x * scale - mean[c]) / std[c]`, laid out NCHW as
//! `[1, C, H, W]`. Backward ([`from_tensor`]): the inverse affine map per channel,
//! `x = (x' * std[c] + mean[c]) / scale`, from `[1, C, H, W]` to an interleaved image.
//!
//! Self-ensemble ([`dihedral`], [`add_undone`]): the eight symmetries of the pixel grid applied
//! to every plane of a `[1, C, H, W]` tensor, and the inverse of each accumulated into a sum, so
//! that the mean of `T_k^-1(f(T_k(x)))` over k can be formed for an image model f.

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

/// The number of symmetries of the pixel grid (the dihedral group of the square). Transform
/// `k` (0..8) is `k % 4` quarter turns counter-clockwise (numpy's `np.rot90(x, k % 4)` with rows
/// pointing down), followed for `k >= 4` by a left-right mirror (`[:, ::-1]`); so the first 4
/// are the rotations. Odd `k` swap height and width.
pub const DIHEDRAL: usize = 8;

/// The size `(height, width)` of an `h x w` plane after transform `k`.
pub fn dihedral_size(k: usize, h: usize, w: usize) -> (usize, usize) {
    if k % 2 == 1 { (w, h) } else { (h, w) }
}

/// The pixel `(row, col)` of an `h x w` plane that transform `k` moves to `(i, j)`.
fn dihedral_source(k: usize, h: usize, w: usize, i: usize, j: usize) -> (usize, usize) {
    let (_, w2) = dihedral_size(k, h, w);
    let j = if k >= 4 { w2 - 1 - j } else { j };
    match k % 4 {
        0 => (i, j),
        1 => (j, w - 1 - i),
        2 => (h - 1 - i, w - 1 - j),
        _ => (h - 1 - j, i),
    }
}

fn planes(t: &HostTensor) -> Result<(&[f32], usize, usize, usize), InferError> {
    let TensorData::Fp32(v) = &t.data else {
        return Err(InferError::Engine(format!(
            "an image tensor must be FP32, this one is {}",
            t.data.datatype()
        )));
    };
    let [1, c, h, w] = t.shape[..] else {
        return Err(InferError::Engine(format!(
            "an image tensor must have shape [1, C, H, W], this one has {:?}",
            t.shape
        )));
    };
    Ok((v, c, h, w))
}

/// Transform `k` (see [`DIHEDRAL`]) of every plane of a `[1, C, H, W]` FP32 tensor: `[1, C, H',
/// W']` with `(H', W') = dihedral_size(k, H, W)`.
pub fn dihedral(t: &HostTensor, k: usize) -> Result<HostTensor, InferError> {
    let (v, c, h, w) = planes(t)?;
    let (h2, w2) = dihedral_size(k, h, w);
    let mut out = Vec::with_capacity(v.len());
    for plane in v.chunks_exact(h * w) {
        for i in 0..h2 {
            for j in 0..w2 {
                let (y, x) = dihedral_source(k, h, w, i, j);
                out.push(plane[y * w + x]);
            }
        }
    }
    Ok(HostTensor {
        shape: vec![1, c, h2, w2],
        data: TensorData::Fp32(out),
    })
}

/// Adds the inverse of transform `k` of `out` into `acc`: `out` is `[1, C, H', W']` with `(H',
/// W') = dihedral_size(k, h, w)` (a model's answer to [`dihedral`]`(x, k)` of an `h x w` input),
/// `acc` holds `C` planes of `h x w`. Errors when the sizes disagree (the model is not
/// size-preserving).
pub fn add_undone(
    acc: &mut [f32],
    out: &HostTensor,
    k: usize,
    h: usize,
    w: usize,
) -> Result<(), InferError> {
    let (v, c, h2, w2) = planes(out)?;
    if (h2, w2) != dihedral_size(k, h, w) || acc.len() != c * h * w {
        return Err(InferError::Engine(format!(
            "self-ensemble needs an output of the input's size; the input was {h}x{w} (transformed \
             {:?}), the model answered {:?} and the sum holds {} samples",
            dihedral_size(k, h, w),
            out.shape,
            acc.len()
        )));
    }
    for (plane, sum) in v.chunks_exact(h2 * w2).zip(acc.chunks_exact_mut(h * w)) {
        for i in 0..h2 {
            for j in 0..w2 {
                let (y, x) = dihedral_source(k, h, w, i, j);
                sum[y * w + x] += plane[i * w2 + j];
            }
        }
    }
    Ok(())
}

/// Geometric self-ensemble of an image model f on `x` (`[1, C, H, W]` FP32): the mean over
/// `k < n` (n in 1..=8) of `T_k^-1(f(T_k(x)))`, `T_k` the transforms of [`DIHEDRAL`] applied by
/// [`dihedral`]; `run` is f, whose answers must have the size of their input (`[1, C', H', W']`).
/// The n runs go over the cores (rayon; an engine run is single-threaded), the sum is in f32 in
/// the order of k, then scaled by 1 / n, so the answer does not depend on the scheduling.
pub fn self_ensemble<E: Send>(
    x: &HostTensor,
    n: usize,
    run: impl Fn(HostTensor) -> Result<HostTensor, E> + Sync,
    err: impl Fn(InferError) -> E + Sync,
) -> Result<HostTensor, E> {
    use rayon::prelude::*;
    let (_, _, h, w) = planes(x).map_err(&err)?;
    if !(1..=DIHEDRAL).contains(&n) {
        return Err(err(InferError::Engine(format!(
            "self-ensemble of {n}: 1 to {DIHEDRAL} transforms"
        ))));
    }
    let outs: Vec<HostTensor> = (0..n)
        .into_par_iter()
        .map(|k| run(dihedral(x, k).map_err(&err)?))
        .collect::<Result<_, E>>()?;
    let c = outs[0].shape.get(1).copied().unwrap_or(0);
    let mut acc = vec![0.0; outs[0].data.len()];
    for (k, out) in outs.iter().enumerate() {
        add_undone(&mut acc, out, k, h, w).map_err(&err)?;
    }
    let scale = 1.0 / n as f32;
    acc.iter_mut().for_each(|v| *v *= scale);
    Ok(HostTensor {
        shape: vec![1, c, h, w],
        data: TensorData::Fp32(acc),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tensor(c: usize, h: usize, w: usize) -> HostTensor {
        HostTensor {
            shape: vec![1, c, h, w],
            data: TensorData::Fp32((0..c * h * w).map(|i| i as f32).collect()),
        }
    }

    fn values(t: &HostTensor) -> &[f32] {
        let TensorData::Fp32(v) = &t.data else {
            panic!()
        };
        v
    }

    /// One quarter turn counter-clockwise, written out: out[i][j] = in[j][w - 1 - i].
    fn rot90(t: &HostTensor) -> HostTensor {
        let (v, c, h, w) = planes(t).unwrap();
        let mut out = vec![0.0; v.len()];
        for ch in 0..c {
            for i in 0..w {
                for j in 0..h {
                    out[ch * h * w + i * h + j] = v[ch * h * w + j * w + (w - 1 - i)];
                }
            }
        }
        HostTensor {
            shape: vec![1, c, w, h],
            data: TensorData::Fp32(out),
        }
    }

    fn mirror(t: &HostTensor) -> HostTensor {
        let (v, c, h, w) = planes(t).unwrap();
        let out = (0..c * h * w)
            .map(|n| {
                let (p, j) = (n / w, n % w);
                v[p * w + w - 1 - j]
            })
            .collect();
        HostTensor {
            shape: vec![1, c, h, w],
            data: TensorData::Fp32(out),
        }
    }

    #[test]
    fn the_transforms_are_rotations_then_a_mirror() {
        // numpy: np.rot90([[0, 1, 2], [3, 4, 5]]) == [[2, 5], [1, 4], [0, 3]].
        let t = tensor(1, 2, 3);
        assert_eq!(
            values(&dihedral(&t, 1).unwrap()),
            &[2.0, 5.0, 1.0, 4.0, 0.0, 3.0]
        );
        let t = tensor(2, 3, 5);
        let mut want = t.clone();
        for k in 0..4 {
            let got = dihedral(&t, k).unwrap();
            assert_eq!(got.shape, want.shape, "k {k}");
            assert_eq!(values(&got), values(&want), "k {k}");
            let m = dihedral(&t, k + 4).unwrap();
            assert_eq!(values(&m), values(&mirror(&want)), "k {}", k + 4);
            want = rot90(&want);
        }
        // Eight different images of an asymmetric plane.
        let all: Vec<Vec<f32>> = (0..DIHEDRAL)
            .map(|k| values(&dihedral(&tensor(1, 3, 3), k).unwrap()).to_vec())
            .collect();
        for a in 0..DIHEDRAL {
            for b in 0..a {
                assert_ne!(all[a], all[b], "{a} {b}");
            }
        }
    }

    #[test]
    fn add_undone_inverts_each_transform() {
        let t = tensor(2, 4, 7);
        for k in 0..DIHEDRAL {
            let mut acc = vec![1.0; 2 * 4 * 7];
            add_undone(&mut acc, &dihedral(&t, k).unwrap(), k, 4, 7).unwrap();
            let want: Vec<f32> = values(&t).iter().map(|v| v + 1.0).collect();
            assert_eq!(acc, want, "k {k}");
        }
        // The ensemble of an identity-like f (x + 1) is x + 1 for every n; a size-changing f
        // is refused.
        for n in [1, 2, 4, 8] {
            let plus = |x: HostTensor| -> Result<HostTensor, InferError> {
                let v = values(&x).iter().map(|v| v + 1.0).collect();
                Ok(HostTensor {
                    shape: x.shape,
                    data: TensorData::Fp32(v),
                })
            };
            let got = self_ensemble(&t, n, plus, |e| e).unwrap();
            assert_eq!(got.shape, t.shape);
            let want: Vec<f32> = values(&t).iter().map(|v| v + 1.0).collect();
            assert_eq!(values(&got), &want[..], "n {n}");
        }
        assert!(self_ensemble(&t, 2, |_| Ok(tensor(2, 4, 7)), |e| e).is_err());
        assert!(self_ensemble(&t, 9, Ok, |e| e).is_err());
        // An output of another size is refused.
        let mut acc = vec![0.0; 2 * 4 * 7];
        assert!(add_undone(&mut acc, &t, 1, 4, 7).is_err());
    }
}
