//! Colour maps: pictures a person can read of float fields (disparity, depth, gradients,
//! spectra, normals). Every map sends a scalar `t` in [0, 1] to gamma-encoded sRGB in [0, 1].
//!
//! - [`Colormap::Viridis`] (sequential; van der Walt and Smith's matplotlib default): dark
//!   blue-violet at 0, green at 0.5, yellow at 1, with lightness rising monotonically. Evaluated
//!   as the degree-6 polynomial fit of Matt Zucker (max error about 0.013 against the 256-entry
//!   table).
//! - [`Colormap::Turbo`] (sequential rainbow; Anton Mikhailov's map for depth and disparity):
//!   dark blue at 0, green-yellow at 0.5, dark red at 1. Evaluated as its author's degree-5
//!   polynomial fit.
//! - [`Colormap::CoolWarm`] (diverging, for signed fields centred on 0): Moreland's endpoints,
//!   blue (0.230, 0.299, 0.754) at 0 and red (0.706, 0.016, 0.150) at 1, through neutral grey
//!   (0.865, 0.865, 0.865) at 0.5, piecewise linear in sRGB.
//!
//! Non-finite samples (NaN: invalid disparity, no flow) are drawn black in every picture.

use crate::kernels::Image;

/// A colour map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Colormap {
    /// Sequential, perceptually uniform lightness ramp (dark violet -> green -> yellow).
    Viridis,
    /// Sequential rainbow (dark blue -> cyan -> green-yellow -> orange -> dark red).
    Turbo,
    /// Diverging: blue below the middle, grey at it, red above.
    CoolWarm,
}

/// Horner evaluation of `c[0] + c[1] t + c[2] t^2 + ...`.
fn poly(c: &[f32], t: f32) -> f32 {
    c.iter().rev().fold(0.0, |acc, &k| acc * t + k)
}

const VIRIDIS: [[f32; 7]; 3] = [
    [
        0.277_727_33,
        0.105_093_04,
        -0.330_861_83,
        -4.634_230_5,
        6.228_27,
        4.776_385,
        -5.435_456,
    ],
    [
        0.005_407_344_5,
        1.404_613_5,
        0.214_847_56,
        -5.799_101,
        14.179_933,
        -13.745_145,
        4.645_852_6,
    ],
    [
        0.334_099_8,
        1.384_590_1,
        0.095_095_16,
        -19.332_441,
        56.690_55,
        -65.353_03,
        26.312_435,
    ],
];

const TURBO: [[f32; 6]; 3] = [
    [
        0.135_721_38,
        4.615_392_6,
        -42.660_32,
        132.131_08,
        -152.942_4,
        59.286_38,
    ],
    [
        0.091_402_61,
        2.194_188_4,
        4.842_966_6,
        -14.185_033,
        4.277_298_5,
        2.829_566,
    ],
    [
        0.106_673_3,
        12.641_946,
        -60.582_05,
        110.362_77,
        -89.903_11,
        27.348_25,
    ],
];

const COOL: [f32; 3] = [0.230, 0.299, 0.754];
const NEUTRAL: [f32; 3] = [0.865, 0.865, 0.865];
const WARM: [f32; 3] = [0.706, 0.016, 0.150];

impl Colormap {
    /// The colour of `t`, clamped to [0, 1] first (NaN maps as 0); RGB in [0, 1].
    pub fn map(self, t: f32) -> [f32; 3] {
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        let c = match self {
            Colormap::Viridis => VIRIDIS.map(|k| poly(&k, t)),
            Colormap::Turbo => TURBO.map(|k| poly(&k, t)),
            Colormap::CoolWarm => {
                let (a, b, s) = if t < 0.5 {
                    (COOL, NEUTRAL, 2.0 * t)
                } else {
                    (NEUTRAL, WARM, 2.0 * t - 1.0)
                };
                [0, 1, 2].map(|i| a[i] * (1.0 - s) + b[i] * s)
            }
        };
        c.map(|v| v.clamp(0.0, 1.0))
    }
}

/// The smallest and largest finite sample of `img` (all channels), or `None` when there is none.
pub fn finite_range(img: &Image) -> Option<(f32, f32)> {
    let (lo, hi) = img
        .data()
        .iter()
        .filter(|v| v.is_finite())
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    (lo <= hi).then_some((lo, hi))
}

/// RGB picture of the first channel of `img` through `map`, with `t = (v - lo) / (hi - lo)`
/// (clamped to [0, 1]; `t = 0.5` for every sample when `hi <= lo`). Non-finite samples are black.
pub fn colorize(img: &Image, map: Colormap, lo: f32, hi: f32) -> Image {
    let span = hi - lo;
    let c = img.channels().max(1);
    let data = img
        .data()
        .iter()
        .step_by(c)
        .flat_map(|&v| {
            if !v.is_finite() {
                [0.0; 3]
            } else if span > 0.0 && span.is_finite() {
                map.map((v - lo) / span)
            } else {
                map.map(0.5)
            }
        })
        .collect();
    Image::from_vec(img.width(), img.height(), 3, data).expect("3 samples per pixel")
}

/// RGB picture of a one-channel field: a diverging [`Colormap::CoolWarm`] over `[-m, m]`,
/// `m = max |v|`, when the finite samples have both signs (0 is grey), else `sequential` over
/// their `[min, max]`. Non-finite samples are black.
pub fn colorize_field(img: &Image, sequential: Colormap) -> Image {
    match finite_range(img) {
        None => Image::zeros(img.width(), img.height(), 3),
        Some((lo, hi)) if lo < 0.0 && hi > 0.0 => {
            let m = lo.abs().max(hi);
            colorize(img, Colormap::CoolWarm, -m, m)
        }
        Some((lo, hi)) => colorize(img, sequential, lo, hi),
    }
}

/// Every channel of `img` mapped linearly from its own finite `[min, max]` onto [0, 1] (a
/// constant channel becomes 0.5); non-finite samples become 0.
pub fn normalize_channels(img: &Image) -> Image {
    let planes: Vec<Image> = img
        .split()
        .into_iter()
        .map(|mut p| {
            let range = finite_range(&p);
            for v in p.data_mut() {
                *v = match range {
                    _ if !v.is_finite() => 0.0,
                    Some((lo, hi)) if hi > lo => (*v - lo) / (hi - lo),
                    _ => 0.5,
                };
            }
            p
        })
        .collect();
    Image::merge(&planes).expect("planes of one size")
}

/// RGB picture of a 3-channel normal map: `(n + 1) / 2` per component, clamped to [0, 1], so
/// (0, 0, 1) (facing the camera) is (0.5, 0.5, 1), light blue. A pixel with a non-finite
/// component is black.
pub fn normals_to_rgb(normals: &Image) -> Image {
    let c = normals.channels().max(1);
    let data = normals
        .data()
        .chunks_exact(c)
        .flat_map(|n| {
            let get = |i: usize| n.get(i).copied().unwrap_or(0.0);
            let p = [get(0), get(1), get(2)];
            if p.iter().all(|v| v.is_finite()) {
                p.map(|v| ((v + 1.0) / 2.0).clamp(0.0, 1.0))
            } else {
                [0.0; 3]
            }
        })
        .collect();
    Image::from_vec(normals.width(), normals.height(), 3, data).expect("3 samples per pixel")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f32; 3], b: [f32; 3], tol: f32) -> bool {
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= tol)
    }

    /// Rec. 709 relative luminance of linearised sRGB.
    fn luminance(c: [f32; 3]) -> f32 {
        let lin = |v: f32| {
            if v <= 0.04045 {
                v / 12.92
            } else {
                ((v + 0.055) / 1.055).powf(2.4)
            }
        };
        0.2126 * lin(c[0]) + 0.7152 * lin(c[1]) + 0.0722 * lin(c[2])
    }

    #[test]
    fn viridis_matches_its_published_anchors_and_brightens_monotonically() {
        // matplotlib's viridis: #440154 at 0, #21918c at 0.5, #fde725 at 1.
        let hex = |h: u32| [(h >> 16) & 255, (h >> 8) & 255, h & 255].map(|v| v as f32 / 255.0);
        assert!(close(Colormap::Viridis.map(0.0), hex(0x440154), 0.015));
        assert!(close(Colormap::Viridis.map(0.5), hex(0x21918c), 0.015));
        assert!(close(Colormap::Viridis.map(1.0), hex(0xfde725), 0.015));
        let mut last = -1.0;
        for i in 0..=100 {
            let y = luminance(Colormap::Viridis.map(i as f32 / 100.0));
            assert!(y > last, "luminance falls at t = {}", i as f32 / 100.0);
            last = y;
        }
    }

    #[test]
    fn turbo_runs_blue_green_red() {
        let dominant = |c: [f32; 3]| (0..3).max_by(|&a, &b| c[a].total_cmp(&c[b])).unwrap();
        assert_eq!(dominant(Colormap::Turbo.map(0.1)), 2, "blue at the low end");
        assert_eq!(dominant(Colormap::Turbo.map(0.5)), 1, "green in the middle");
        assert_eq!(dominant(Colormap::Turbo.map(0.9)), 0, "red at the high end");
        // The author's fit at its ends: dark violet-blue and dark red.
        assert!(close(Colormap::Turbo.map(0.0), [0.136, 0.091, 0.107], 1e-3));
        assert!(close(Colormap::Turbo.map(1.0), [0.566, 0.051, 0.0], 2e-3));
        // Clamped outside [0, 1], NaN as 0.
        assert_eq!(Colormap::Turbo.map(-3.0), Colormap::Turbo.map(0.0));
        assert_eq!(Colormap::Turbo.map(7.0), Colormap::Turbo.map(1.0));
        assert_eq!(Colormap::Turbo.map(f32::NAN), Colormap::Turbo.map(0.0));
    }

    #[test]
    fn cool_warm_is_blue_grey_red_and_symmetric_in_lightness() {
        assert_eq!(Colormap::CoolWarm.map(0.0), COOL);
        assert_eq!(Colormap::CoolWarm.map(0.5), NEUTRAL);
        assert_eq!(Colormap::CoolWarm.map(1.0), WARM);
        assert!(close(
            Colormap::CoolWarm.map(0.25),
            [0.5475, 0.582, 0.8095],
            1e-6
        ));
        for i in 0..50 {
            let t = i as f32 / 100.0;
            let (a, b) = (
                luminance(Colormap::CoolWarm.map(t)),
                luminance(Colormap::CoolWarm.map(t + 0.01)),
            );
            assert!(b > a, "lightness rises toward the middle at {t}");
        }
    }

    #[test]
    fn colorize_maps_the_range_and_blacks_out_invalid() {
        let img = Image::from_vec(4, 1, 1, vec![2.0, 4.0, f32::NAN, 3.0]).unwrap();
        let c = colorize(&img, Colormap::Turbo, 2.0, 4.0);
        assert_eq!(c.channels(), 3);
        let px = |i: usize| [c.data()[3 * i], c.data()[3 * i + 1], c.data()[3 * i + 2]];
        assert_eq!(px(0), Colormap::Turbo.map(0.0));
        assert_eq!(px(1), Colormap::Turbo.map(1.0));
        assert_eq!(px(2), [0.0; 3]);
        assert_eq!(px(3), Colormap::Turbo.map(0.5));
        // A constant field is the middle colour, not a division by zero.
        let flat = colorize(
            &Image::from_fn(2, 2, 1, |_, _, _| 7.0),
            Colormap::Viridis,
            7.0,
            7.0,
        );
        assert_eq!(&flat.data()[..3], &Colormap::Viridis.map(0.5));
        assert_eq!(finite_range(&img), Some((2.0, 4.0)));
        assert_eq!(
            finite_range(&Image::from_vec(1, 1, 1, vec![f32::NAN]).unwrap()),
            None
        );
    }

    #[test]
    fn signed_fields_centre_zero_on_grey() {
        let img = Image::from_vec(3, 1, 1, vec![-1.0, 0.0, 4.0]).unwrap();
        let c = colorize_field(&img, Colormap::Viridis);
        let px = |i: usize| [c.data()[3 * i], c.data()[3 * i + 1], c.data()[3 * i + 2]];
        assert_eq!(px(1), NEUTRAL);
        assert_eq!(px(2), WARM);
        assert_eq!(px(0), Colormap::CoolWarm.map(0.375));
        // One sign only: the sequential map over [min, max].
        let pos = Image::from_vec(2, 1, 1, vec![1.0, 3.0]).unwrap();
        let c = colorize_field(&pos, Colormap::Viridis);
        assert_eq!(&c.data()[..3], &Colormap::Viridis.map(0.0));
        assert_eq!(&c.data()[3..], &Colormap::Viridis.map(1.0));
    }

    #[test]
    fn normals_and_channel_normalisation() {
        let n = Image::from_vec(
            3,
            1,
            3,
            vec![0.0, 0.0, 1.0, -1.0, 0.0, 0.0, f32::NAN, 0.0, 1.0],
        )
        .unwrap();
        let rgb = normals_to_rgb(&n);
        assert_eq!(rgb.data(), &[0.5, 0.5, 1.0, 0.0, 0.5, 0.5, 0.0, 0.0, 0.0]);
        let f = Image::from_vec(3, 1, 2, vec![10.0, -1.0, 20.0, -1.0, 30.0, f32::NAN]).unwrap();
        let g = normalize_channels(&f);
        assert_eq!(g.data(), &[0.0, 0.5, 0.5, 0.5, 1.0, 0.0]);
    }
}
