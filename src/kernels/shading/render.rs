//! Lambertian rendering, normals from depth, and a triangle mesh of a depth map.
//!
//! Frame of [`super`]: x right, y up, z towards the camera; depth is height along `+z` in
//! pixels; image rows grow downwards.

use std::io::Write;

use rayon::prelude::*;

use crate::kernels::{Image, KernelError};

/// Unit normals of a depth map (one channel, NaN = no surface): `n = (-g_x, g_r, 1) / |.|` with
/// `g_x = dZ/dx`, `g_r = dZ/dr` (rows down) by central differences, one-sided where one
/// neighbour is missing (border or NaN); NaN where the depth or both neighbours along an axis
/// are missing.
pub fn normals_from_depth(depth: &Image) -> Result<Image, KernelError> {
    if depth.channels() != 1 {
        return Err(KernelError::invalid(
            "depth",
            format!("must have 1 channel, got {}", depth.channels()),
        ));
    }
    let (w, h) = depth.dims();
    let z = depth.data();
    let at = |x: isize, y: isize| -> Option<f32> {
        if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
            return None;
        }
        let v = z[y as usize * w + x as usize];
        v.is_finite().then_some(v)
    };
    let derivative = |prev: Option<f32>, here: f32, next: Option<f32>| match (prev, next) {
        (Some(a), Some(b)) => Some(0.5 * (b - a)),
        (None, Some(b)) => Some(b - here),
        (Some(a), None) => Some(here - a),
        (None, None) => None,
    };
    let mut out = Image::filled(w, h, 3, f32::NAN);
    out.data_mut()
        .par_chunks_mut(3 * w)
        .enumerate()
        .for_each(|(y, row)| {
            let y = y as isize;
            for x in 0..w {
                let xi = x as isize;
                let Some(here) = at(xi, y) else { continue };
                let gx = derivative(at(xi - 1, y), here, at(xi + 1, y));
                let gr = derivative(at(xi, y - 1), here, at(xi, y + 1));
                if let (Some(gx), Some(gr)) = (gx, gr) {
                    let n = [-gx, gr, 1.0];
                    let len = (n[0] * n[0] + n[1] * n[1] + 1.0).sqrt();
                    row[3 * x..3 * x + 3].copy_from_slice(&n.map(|c| c / len));
                }
            }
        });
    Ok(out)
}

/// `albedo * max(0, n . l)` per pixel of a 3-channel normal map under the distant light `l`
/// (unit intensity); `albedo` is one channel of the normals' size (default 1). Pixels with a
/// non-finite normal or albedo are 0.
pub fn render_lambertian(
    normals: &Image,
    albedo: Option<&Image>,
    light: [f64; 3],
) -> Result<Image, KernelError> {
    if normals.channels() != 3 {
        return Err(KernelError::invalid(
            "normals",
            format!("must have 3 channels, got {}", normals.channels()),
        ));
    }
    let (w, h) = normals.dims();
    if let Some(a) = albedo
        && (a.dims() != (w, h) || a.channels() != 1)
    {
        return Err(KernelError::invalid(
            "albedo",
            format!("must be one channel of {w} x {h}"),
        ));
    }
    let l = light.map(|c| c as f32);
    let mut out = Image::zeros(w, h, 1);
    out.data_mut()
        .par_chunks_mut(w)
        .enumerate()
        .for_each(|(y, row)| {
            for (x, o) in row.iter_mut().enumerate() {
                let p = y * w + x;
                let n = &normals.data()[3 * p..3 * p + 3];
                let rho = albedo.map_or(1.0, |a| a.data()[p]);
                let v = rho * (n[0] * l[0] + n[1] * l[1] + n[2] * l[2]).max(0.0);
                *o = if v.is_finite() { v } else { 0.0 };
            }
        });
    Ok(out)
}

/// A shaded picture of a depth map: its normals ([`normals_from_depth`]) rendered with albedo 1
/// under `light` ([`render_lambertian`]); no surface is 0.
pub fn shade(depth: &Image, light: [f64; 3]) -> Result<Image, KernelError> {
    render_lambertian(&normals_from_depth(depth)?, None, light)
}

/// PLY flavours.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlyFormat {
    /// `format ascii 1.0`.
    Ascii,
    /// `format binary_little_endian 1.0`.
    Binary,
}

/// A triangle mesh of a depth map as a PLY file: one vertex `(x, -r, Z)` per finite pixel
/// (column `x`, row `r`: the frame of [`super`], y up), `float x, y, z`; two triangles per
/// 2 x 2 block of finite pixels, counter-clockwise seen from `+z` (`face` list of `uchar` count
/// and `int` indices).
pub fn depth_mesh_ply(depth: &Image, format: PlyFormat) -> Result<Vec<u8>, KernelError> {
    if depth.channels() != 1 {
        return Err(KernelError::invalid(
            "depth",
            format!("must have 1 channel, got {}", depth.channels()),
        ));
    }
    let (w, h) = depth.dims();
    let z = depth.data();
    let mut index = vec![u32::MAX; w * h];
    let mut vertices = Vec::new();
    for (p, &v) in z.iter().enumerate() {
        if v.is_finite() {
            index[p] = vertices.len() as u32;
            vertices.push([(p % w) as f32, -((p / w) as f32), v]);
        }
    }
    let mut faces = Vec::new();
    for y in 0..h.saturating_sub(1) {
        for x in 0..w.saturating_sub(1) {
            let p = y * w + x;
            let (a, b, c, d) = (index[p], index[p + 1], index[p + w], index[p + w + 1]);
            if [a, b, c, d].contains(&u32::MAX) {
                continue;
            }
            faces.push([a, c, b]);
            faces.push([b, c, d]);
        }
    }
    let name = match format {
        PlyFormat::Ascii => "ascii",
        PlyFormat::Binary => "binary_little_endian",
    };
    let mut out = format!(
        "ply\nformat {name} 1.0\ncomment fovea depth mesh: x right, y up, z towards the camera, pixels\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        vertices.len(),
        faces.len()
    )
    .into_bytes();
    let io = |e: std::io::Error| KernelError::Failed(format!("writing the PLY: {e}"));
    match format {
        PlyFormat::Ascii => {
            for v in &vertices {
                writeln!(out, "{} {} {}", v[0], v[1], v[2]).map_err(io)?;
            }
            for f in &faces {
                writeln!(out, "3 {} {} {}", f[0], f[1], f[2]).map_err(io)?;
            }
        }
        PlyFormat::Binary => {
            out.reserve(vertices.len() * 12 + faces.len() * 13);
            for v in &vertices {
                for c in v {
                    out.extend_from_slice(&c.to_le_bytes());
                }
            }
            for f in &faces {
                out.push(3);
                for i in f {
                    out.extend_from_slice(&(*i as i32).to_le_bytes());
                }
            }
        }
    }
    Ok(out)
}
