//! Colour spaces and colour constancy.
//!
//! Inputs are 3-channel images. `Rgb` means **gamma-encoded sRGB in [0, 1]** (what an 8-bit
//! file decodes to). The formulas follow scikit-image (`rgb2xyz`, `rgb2lab`, `rgb2hsv`,
//! `rgb2yuv`), so results match it:
//!
//! - `Xyz`: linearise sRGB (`c <= 0.04045 ? c / 12.92 : ((c + 0.055) / 1.055)^2.4`), then the
//!   ITU-R BT.709 / D65 matrix of scikit-image (`xyz_from_rgb`). The inverse re-encodes with
//!   `c <= 0.0031308 ? 12.92 c : 1.055 c^(1/2.4) - 0.055`; unlike scikit-image nothing is
//!   clipped, so out-of-gamut values survive a round trip.
//! - `Lab`: CIE 1976 L*a*b* from `Xyz` with the D65 2-degree white `(0.95047, 1, 1.08883)`,
//!   `f(t) = t > 0.008856 ? t^(1/3) : 7.787 t + 16/116`, `L = 116 f(Y) - 16` (0..100),
//!   `a = 500 (f(X) - f(Y))`, `b = 200 (f(Y) - f(Z))`.
//! - `Yuv`: the linear map of scikit-image `yuv_from_rgb` on the gamma-encoded values (Y in
//!   [0, 1], U in about [-0.436, 0.436], V in about [-0.615, 0.615]).
//! - `Hsv`: hue in [0, 1) (fraction of a turn, 0 = red), saturation `(max - min) / max` (0 for
//!   black), value `max`; hue is 0 for grays.
//! - `Rgl`: chromaticity `(r, g, L) = (R / L, G / L, R + G + B)`, with `r = g = 1/3` where
//!   `L = 0` (black is taken as neutral); the inverse is `R = r L, G = g L, B = L - R - G`.

pub mod colormap;

use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError};

/// A colour space [`convert`] knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ColorSpace {
    /// Gamma-encoded sRGB in [0, 1].
    Rgb,
    /// CIE XYZ (D65).
    Xyz,
    /// Y'UV (BT.601 luma).
    Yuv,
    /// rg chromaticity plus intensity `L = R + G + B`.
    Rgl,
    /// Hue (turns), saturation, value.
    Hsv,
    /// CIE L*a*b* (D65).
    Lab,
}

/// scikit-image `xyz_from_rgb`.
pub const XYZ_FROM_RGB: [[f64; 3]; 3] = [
    [0.412453, 0.357580, 0.180423],
    [0.212671, 0.715160, 0.072169],
    [0.019334, 0.119193, 0.950227],
];

/// scikit-image `yuv_from_rgb`.
pub const YUV_FROM_RGB: [[f64; 3]; 3] = [
    [0.299, 0.587, 0.114],
    [-0.14714119, -0.28886916, 0.43601035],
    [0.61497538, -0.51496512, -0.10001026],
];

/// CIE D65 reference white (2-degree observer), as scikit-image.
pub const D65: [f64; 3] = [0.95047, 1.0, 1.08883];

fn inv3(m: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    let mut r = [[0.0; 3]; 3];
    for (i, ri) in r.iter_mut().enumerate() {
        for (j, rij) in ri.iter_mut().enumerate() {
            // Cofactor of (j, i).
            let (a, b) = ((j + 1) % 3, (j + 2) % 3);
            let (c, d) = ((i + 1) % 3, (i + 2) % 3);
            *rij = (m[a][c] * m[b][d] - m[a][d] * m[b][c]) / det;
        }
    }
    r
}

#[inline]
fn mul3(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

#[inline]
fn srgb_to_linear(c: f64) -> f64 {
    if c > 0.04045 {
        ((c + 0.055) / 1.055).powf(2.4)
    } else {
        c / 12.92
    }
}

#[inline]
fn linear_to_srgb(c: f64) -> f64 {
    if c > 0.0031308 {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    } else {
        12.92 * c
    }
}

#[inline]
fn lab_f(t: f64) -> f64 {
    if t > 0.008856 {
        t.cbrt()
    } else {
        7.787 * t + 16.0 / 116.0
    }
}

#[inline]
fn lab_f_inv(f: f64) -> f64 {
    // Threshold f(0.008856) = 0.2068966, as scikit-image.
    if f > 0.2068966 {
        f * f * f
    } else {
        (f - 16.0 / 116.0) / 7.787
    }
}

/// Per-pixel converters between `Rgb` and the other spaces.
struct Converter {
    rgb_from_xyz: [[f64; 3]; 3],
    rgb_from_yuv: [[f64; 3]; 3],
}

impl Converter {
    fn new() -> Self {
        Self {
            rgb_from_xyz: inv3(&XYZ_FROM_RGB),
            rgb_from_yuv: inv3(&YUV_FROM_RGB),
        }
    }

    fn decode(&self, space: ColorSpace, p: [f64; 3]) -> [f64; 3] {
        match space {
            ColorSpace::Rgb => p,
            ColorSpace::Xyz => mul3(&self.rgb_from_xyz, p).map(linear_to_srgb),
            ColorSpace::Yuv => mul3(&self.rgb_from_yuv, p),
            ColorSpace::Rgl => {
                let (r, g, l) = (p[0] * p[2], p[1] * p[2], p[2]);
                [r, g, l - r - g]
            }
            ColorSpace::Hsv => hsv_to_rgb(p),
            ColorSpace::Lab => {
                let fy = (p[0] + 16.0) / 116.0;
                let fx = fy + p[1] / 500.0;
                let fz = fy - p[2] / 200.0;
                let xyz = [
                    lab_f_inv(fx) * D65[0],
                    lab_f_inv(fy) * D65[1],
                    lab_f_inv(fz) * D65[2],
                ];
                self.decode(ColorSpace::Xyz, xyz)
            }
        }
    }

    fn encode(&self, space: ColorSpace, p: [f64; 3]) -> [f64; 3] {
        match space {
            ColorSpace::Rgb => p,
            ColorSpace::Xyz => mul3(&XYZ_FROM_RGB, p.map(srgb_to_linear)),
            ColorSpace::Yuv => mul3(&YUV_FROM_RGB, p),
            ColorSpace::Rgl => {
                let l = p[0] + p[1] + p[2];
                if l == 0.0 {
                    [1.0 / 3.0, 1.0 / 3.0, 0.0]
                } else {
                    [p[0] / l, p[1] / l, l]
                }
            }
            ColorSpace::Hsv => rgb_to_hsv(p),
            ColorSpace::Lab => {
                let xyz = self.encode(ColorSpace::Xyz, p);
                let f = [
                    lab_f(xyz[0] / D65[0]),
                    lab_f(xyz[1] / D65[1]),
                    lab_f(xyz[2] / D65[2]),
                ];
                [
                    116.0 * f[1] - 16.0,
                    500.0 * (f[0] - f[1]),
                    200.0 * (f[1] - f[2]),
                ]
            }
        }
    }
}

fn rgb_to_hsv([r, g, b]: [f64; 3]) -> [f64; 3] {
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let delta = max - min;
    let s = if max == 0.0 { 0.0 } else { delta / max };
    let h = if delta == 0.0 {
        0.0
    } else {
        let h6 = if b == max {
            4.0 + (r - g) / delta
        } else if g == max {
            2.0 + (b - r) / delta
        } else {
            (g - b) / delta
        };
        (h6 / 6.0).rem_euclid(1.0)
    };
    // rem_euclid can round up to exactly 1.0 for tiny negative inputs.
    [if h >= 1.0 { 0.0 } else { h }, s, max]
}

fn hsv_to_rgb([h, s, v]: [f64; 3]) -> [f64; 3] {
    let h6 = h.rem_euclid(1.0) * 6.0;
    let i = h6.floor();
    let f = h6 - i;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    match i as i32 % 6 {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    }
}

/// Converts a 3-channel image from one colour space to another (through gamma-encoded sRGB;
/// see the module documentation for every formula).
pub fn convert(img: &Image, from: ColorSpace, to: ColorSpace) -> Result<Image, KernelError> {
    if img.channels() != 3 {
        return Err(KernelError::invalid(
            "image",
            format!("needs 3 channels, got {}", img.channels()),
        ));
    }
    let mut out = img.clone();
    if from == to {
        return Ok(out);
    }
    let conv = Converter::new();
    // Pixels are independent: chunks of them across both cores (the same values).
    use rayon::prelude::*;
    out.data_mut().par_chunks_mut(3 << 12).for_each(|chunk| {
        chunk.chunks_exact_mut(3).for_each(|px| {
            let p = [f64::from(px[0]), f64::from(px[1]), f64::from(px[2])];
            let q = conv.encode(to, conv.decode(from, p));
            px[0] = q[0] as f32;
            px[1] = q[1] as f32;
            px[2] = q[2] as f32;
        })
    });
    Ok(out)
}

/// [`convert`], with sRGB to L*a*b* evaluated in `f32` ([`lab_planes`]: the exact sRGB table
/// within 1e-4 levels of the 8-bit grid, the formula elsewhere, a division-free cube root;
/// within 1e-3 of [`convert`], tested) across both cores, written interleaved row by row (the same values as
/// [`lab_planes`]); every other pair of spaces as [`convert`].
pub fn convert_fast(img: &Image, from: ColorSpace, to: ColorSpace) -> Result<Image, KernelError> {
    use rayon::prelude::*;
    if (from, to) != (ColorSpace::Rgb, ColorSpace::Lab) || img.channels() != 3 {
        return convert(img, from, to);
    }
    let (w, h) = img.dims();
    let mut out = crate::kernels::fresh::Fresh::new(w * h * 3);
    if w > 0 && h > 0 {
        let lab = LabRows::new();
        let isa = crate::kernels::cpu::isa();
        out.par_chunks_mut(3 * w)
            .zip(img.data().par_chunks(3 * w))
            .for_each_init(
                || LabScratch::new(w),
                |sc, (o, src)| {
                    isa.run(
                        #[inline(always)]
                        || {
                            lab.row(src, 3, sc);
                            for (((px, &l), &a), &b) in
                                o.chunks_exact_mut(3).zip(&sc.l).zip(&sc.a).zip(&sc.b)
                            {
                                px[0].write(l);
                                px[1].write(a);
                                px[2].write(b);
                            }
                        },
                    )
                },
            );
    }
    // SAFETY: every row of `3 w` samples was written whole (the scratch rows hold `w` pixels);
    // an empty image has no samples.
    Image::from_vec(w, h, 3, unsafe { out.assume_init() })
}

/// Whether the sample `v` counts as the 8-bit level `k = round(255 v)` for the linearisation
/// table: `k` in `[0, 255]` and `|255 v - k| <= 1e-4` (every `k / 255` passes; a sample that
/// passes off the grid is within `4e-7` of the level, so the table's value is the formula's
/// within `1e-6`). No division and no branch, so the loops over it vectorise.
#[inline(always)]
fn on_grid(v: f32, k: f32) -> bool {
    // `&`, not `&&`: no branch in the loop.
    #[allow(clippy::manual_range_contains)]
    let ok = (k >= 0.0) & (k <= 255.0) & ((v * 255.0 - k).abs() <= 1e-4);
    ok
}

/// The tables and constants of the `f32` sRGB to L*a*b* conversion ([`lab_planes`]).
struct LabRows {
    lut: [f32; 256],
    /// `XYZ_FROM_RGB` with row `i` divided by `D65[i]`.
    m: [[f32; 3]; 3],
}

/// Per-worker rows of [`LabRows::row`]: the 8-bit levels, linear R, G, B, then L, a, b.
struct LabScratch {
    idx: Vec<u8>,
    r: Vec<f32>,
    g: Vec<f32>,
    b: Vec<f32>,
    l: Vec<f32>,
    a: Vec<f32>,
}

impl LabScratch {
    fn new(w: usize) -> Self {
        let z = || vec![0f32; w];
        Self {
            idx: vec![0; 3 * w],
            r: z(),
            g: z(),
            b: z(),
            l: z(),
            a: z(),
        }
    }
}

impl LabRows {
    fn new() -> Self {
        Self {
            lut: std::array::from_fn(|k| srgb_to_linear(k as f64 / 255.0) as f32),
            // Row i divided by white i (in f64, then rounded): X / Xn without a division.
            m: std::array::from_fn(|i| XYZ_FROM_RGB[i].map(|v| (v / D65[i]) as f32)),
        }
    }

    /// The linear value of an sRGB sample: the table on the 8-bit grid ([`on_grid`]), the
    /// formula elsewhere.
    #[inline(always)]
    fn lin(&self, v: f32) -> f32 {
        let k = (v * 255.0).round();
        if on_grid(v, k) {
            self.lut[k as usize]
        } else {
            srgb_to_linear(f64::from(v)) as f32
        }
    }

    /// L, a, b of one row of `w` pixels (`c` = 1 gray or 3 RGB samples each) into `sc.l`,
    /// `sc.a` and `sc.b` (the last reuses the linear blue row). The grid test runs vectorised,
    /// the table reads are plain loads, off-grid samples take [`LabRows::lin`].
    #[inline(always)]
    fn row(&self, src: &[f32], c: usize, sc: &mut LabScratch) {
        let w = sc.r.len();
        let src = &src[..w * c];
        let mut off = false;
        for (i, &v) in sc.idx.iter_mut().zip(src) {
            let k = (v * 255.0).round();
            let ok = on_grid(v, k);
            off |= !ok;
            // Clamped, so the unchecked conversion is sound (`k as u8` saturates lane by lane,
            // which does not vectorise); off-grid samples get 0.
            #[allow(clippy::manual_clamp)]
            let kc = k.max(0.0).min(255.0);
            // SAFETY: `kc` is in [0, 255] (NaN became 0 through `max`).
            let kb = unsafe { kc.to_int_unchecked::<i32>() } as u8;
            *i = if ok { kb } else { 0 };
        }
        let idx = &sc.idx[..w * c];
        if c == 3 {
            for (((p, r), g), b) in idx
                .chunks_exact(3)
                .zip(sc.r.iter_mut())
                .zip(sc.g.iter_mut())
                .zip(sc.b.iter_mut())
            {
                *r = self.lut[usize::from(p[0])];
                *g = self.lut[usize::from(p[1])];
                *b = self.lut[usize::from(p[2])];
            }
            if off {
                for (x, p) in src.chunks_exact(3).enumerate() {
                    sc.r[x] = self.lin(p[0]);
                    sc.g[x] = self.lin(p[1]);
                    sc.b[x] = self.lin(p[2]);
                }
            }
        } else {
            for (r, &p) in sc.r.iter_mut().zip(idx) {
                *r = self.lut[usize::from(p)];
            }
            if off {
                for (r, &v) in sc.r.iter_mut().zip(src) {
                    *r = self.lin(v);
                }
            }
            sc.g.copy_from_slice(&sc.r);
            sc.b.copy_from_slice(&sc.r);
        }
        let m = &self.m;
        let f = |t: f32| -> f32 {
            // Both sides computed, one selected (vectorises); cbrt_pos is exact for t > 0.
            let lin = 7.787 * t + 16.0 / 116.0;
            let cube = cbrt_pos(t);
            if t > 0.008856 { cube } else { lin }
        };
        for ((((&r, &g), b), l), a) in
            sc.r.iter()
                .zip(&sc.g)
                .zip(sc.b.iter_mut())
                .zip(sc.l.iter_mut())
                .zip(sc.a.iter_mut())
        {
            let fx = f(m[0][0] * r + m[0][1] * g + m[0][2] * *b);
            let fy = f(m[1][0] * r + m[1][1] * g + m[1][2] * *b);
            let fz = f(m[2][0] * r + m[2][1] * g + m[2][2] * *b);
            *l = 116.0 * fy - 16.0;
            *a = 500.0 * (fx - fy);
            *b = 200.0 * (fy - fz);
        }
    }
}

/// CIE L*a*b* of a gray (1 channel, replicated to R = G = B) or RGB image as three planes
/// `[L, a, b]`, each `width * height` long: the formulas of [`convert`] to `Lab` (scikit-image's
/// `rgb2lab`) evaluated in `f32`, for kernels that need Lab of every pixel fast (superpixels,
/// colour models). The sRGB linearisation is a 256-entry table for samples on the 8-bit grid
/// (`v = k / 255`, what an 8-bit file decodes to, within 1e-4 levels) and the exact formula
/// otherwise; the cube root
/// is Newton steps from a bit-level guess ([`cbrt_pos`]). Agrees with [`convert`] within 1e-3 (tested).
/// Rows are converted in parallel, each vectorised for the CPU's widest tier.
pub fn lab_planes(img: &Image) -> Result<[Vec<f32>; 3], KernelError> {
    use rayon::prelude::*;
    let c = img.channels();
    if c != 1 && c != 3 {
        return Err(KernelError::invalid(
            "image",
            format!("needs 1 (gray) or 3 (RGB) channels, got {c}"),
        ));
    }
    let (w, h) = img.dims();
    let n = w * h;
    let mut planes = [vec![0.0f32; n], vec![0.0f32; n], vec![0.0f32; n]];
    if w == 0 {
        return Ok(planes);
    }
    let lab = LabRows::new();
    let isa = crate::kernels::cpu::isa();
    let [pl, pa, pb] = &mut planes;
    pl.par_chunks_mut(w)
        .zip(pa.par_chunks_mut(w))
        .zip(pb.par_chunks_mut(w))
        .zip(img.data().par_chunks(w * c))
        .for_each_init(
            || LabScratch::new(w),
            |sc, (((lr, ar), br), src)| {
                isa.run(
                    #[inline(always)]
                    || lab.row(src, c, sc),
                );
                lr.copy_from_slice(&sc.l);
                ar.copy_from_slice(&sc.a);
                br.copy_from_slice(&sc.b);
            },
        );
    Ok(planes)
}

/// Cube root of a positive `t` (finite or `+inf`), without a division: a bit-level first guess
/// of `r = t^(-1/3)` (exponent divided by 3), two Newton steps `r <- r (4 - t r^3) / 3`
/// (`t r^3` as `(t r) r^2`, so nothing under- or overflows), then `y = t r^2` and one Newton
/// step on `y` itself, `y <- y - (y^3 - t) r^2 / 3` (relative error below 2e-7, tested). Branch
/// free, so loops over it vectorise; other inputs give an unspecified value.
#[inline(always)]
fn cbrt_pos(t: f32) -> f32 {
    const THIRD: f32 = 1.0 / 3.0;
    let mut r = f32::from_bits(0x54a2_1d2a_u32.wrapping_sub(t.to_bits() / 3));
    for _ in 0..2 {
        r *= 4.0 * THIRD - THIRD * ((t * r) * (r * r));
    }
    let r2 = r * r;
    let y = t * r2;
    let y = y - (y * y * y - t) * (r2 * THIRD);
    if t == f32::INFINITY { t } else { y }
}

/// Accepted white-patch `percentile` (100 = the maximum).
pub const PERCENTILE: Range = Range::above(0.0, 100.0);
/// Accepted components of the constancy `target` (any positive scale: it is normalised to unit
/// sum, so the bound only keeps the sum finite).
pub const TARGET: Range = Range::positive(1e6);

/// How [`constancy`] estimates the illuminant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum IlluminantEstimate {
    /// Gray world: the illuminant is the mean colour.
    GrayWorld,
    /// White patch / max-RGB: the illuminant is the per-channel `percentile` (0..100; 100 =
    /// the maximum, lower values are robust to a few clipped or specular pixels).
    WhitePatch {
        /// Percentile of each channel, in [`PERCENTILE`].
        percentile: f32,
    },
}

/// Settings of [`constancy`].
#[derive(Clone, Debug, PartialEq)]
pub struct ConstancyParams {
    /// Illuminant estimator.
    pub method: IlluminantEstimate,
    /// Illuminant the image is corrected toward (components in [`TARGET`]; normalised to unit
    /// sum).
    /// Default neutral `(1, 1, 1) / 3`.
    pub target: [f32; 3],
    /// Clip the corrected image to [0, 1].
    pub clip: bool,
}

impl Default for ConstancyParams {
    fn default() -> Self {
        Self {
            method: IlluminantEstimate::GrayWorld,
            target: [1.0 / 3.0; 3],
            clip: true,
        }
    }
}

/// The `q`-th percentile (0..100) with linear interpolation between order statistics (NumPy's
/// default), of a copy of `v`.
fn percentile(mut v: Vec<f32>, q: f32) -> f32 {
    let n = v.len();
    let pos = f64::from(q) / 100.0 * (n - 1) as f64;
    let lo = pos.floor() as usize;
    let frac = (pos - lo as f64) as f32;
    let (_, &mut a, rest) = v.select_nth_unstable_by(lo, f32::total_cmp);
    if frac == 0.0 || rest.is_empty() {
        return a;
    }
    let b = rest.iter().copied().fold(f32::INFINITY, f32::min);
    a + frac * (b - a)
}

/// Colour constancy by a von Kries diagonal correction: estimates the illuminant `e` of a
/// linear-ish RGB image (the estimate is normalised to **unit sum**, `e_r + e_g + e_b = 1`) and
/// scales channel `c` by `t_c / e_c` where `t` is the unit-sum target, so a neutral surface lit
/// by `e` comes out with colour `t` (overall brightness is kept for a gray illuminant).
/// Returns `(corrected image, illuminant estimate)`.
pub fn constancy(img: &Image, params: &ConstancyParams) -> Result<(Image, [f32; 3]), KernelError> {
    if img.channels() != 3 {
        return Err(KernelError::invalid(
            "image",
            format!("needs 3 channels, got {}", img.channels()),
        ));
    }
    if img.pixels() == 0 {
        return Err(KernelError::invalid("image", "is empty"));
    }
    for (i, &t) in params.target.iter().enumerate() {
        TARGET.check(format!("target[{i}]"), t)?;
    }
    let tsum: f32 = params.target.iter().sum();
    let target = params.target.map(|t| t / tsum);
    let raw: [f32; 3] = match params.method {
        IlluminantEstimate::GrayWorld => {
            let mut acc = [0.0f64; 3];
            for px in img.data().chunks_exact(3) {
                for c in 0..3 {
                    acc[c] += f64::from(px[c]);
                }
            }
            acc.map(|a| (a / img.pixels() as f64) as f32)
        }
        IlluminantEstimate::WhitePatch { percentile: q } => {
            PERCENTILE.check("percentile", q)?;
            let mut e = [0.0f32; 3];
            for (c, ec) in e.iter_mut().enumerate() {
                *ec = percentile(img.data().iter().skip(c).step_by(3).copied().collect(), q);
            }
            e
        }
    };
    let sum: f32 = raw.iter().sum();
    if !raw.iter().all(|v| *v > 0.0) || !sum.is_finite() {
        return Err(KernelError::Failed(format!(
            "illuminant estimate {raw:?} has a non-positive channel"
        )));
    }
    let est = raw.map(|v| v / sum);
    let gain = [target[0] / est[0], target[1] / est[1], target[2] / est[2]];
    let mut out = img.clone();
    out.data_mut().chunks_exact_mut(3).for_each(|px| {
        for c in 0..3 {
            let v = px[c] * gain[c];
            px[c] = if params.clip { v.clamp(0.0, 1.0) } else { v };
        }
    });
    Ok((out, est))
}

#[cfg(test)]
mod tests;
