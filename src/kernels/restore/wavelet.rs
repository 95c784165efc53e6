//! Separable 2-D discrete wavelet transform (orthogonal Daubechies wavelets), exactly as
//! PyWavelets `wavedec2`/`waverec2` with `mode='symmetric'`.
//!
//! One level in 1-D, for a signal `x` of `N` samples and a filter of `F` taps: the signal is
//! extended by half-sample symmetry (`... x1 x0 | x0 x1 ... x_{N-1} | x_{N-1} x_{N-2} ...`,
//! PyWavelets 'symmetric'), and
//!
//! `a[o] = sum_j lo[j] x(2o + 1 - j)`, `d[o] = sum_j hi[j] x(2o + 1 - j)`,
//! for `o = 0 .. floor((N + F - 1) / 2)`,
//!
//! with `lo` PyWavelets' `dec_lo` and `hi[j] = (-1)^(j+1) lo[F-1-j]` (`dec_hi`). The bank is
//! orthonormal on the integers, so the synthesis is its transpose,
//! `x[m] = sum_o a[o] lo[2o + 1 - m] + d[o] hi[2o + 1 - m]`, and the coefficients kept are
//! exactly those whose atoms meet `[0, N)`: reconstruction is exact for any size (the pyramid
//! stores every level's input size). The transform is slightly redundant at the borders
//! (`ceil` of `(N + F - 1) / 2` coefficients instead of `N / 2`), as in PyWavelets.
//!
//! In 2-D the rows (x) are filtered first, then the columns (y). Subbands follow PyWavelets'
//! `dwt2` naming: `horizontal` = `cH` (low-pass along x, high-pass along y: horizontal edges),
//! `vertical` = `cV`, `diagonal` = `cD`.

use rayon::prelude::*;

use crate::kernels::{Image, KernelError};

/// An orthogonal wavelet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Wavelet {
    /// Haar = Daubechies 1 (2 taps).
    Haar,
    /// Daubechies 2 (4 taps).
    Db2,
    /// Daubechies 3 (6 taps).
    Db3,
    /// Daubechies 4 (8 taps).
    Db4,
}

const HAAR: [f64; 2] = [
    std::f64::consts::FRAC_1_SQRT_2,
    std::f64::consts::FRAC_1_SQRT_2,
];
const DB2: [f64; 4] = [
    -0.129_409_522_550_921_45,
    0.224_143_868_041_857_35,
    0.836_516_303_737_469,
    0.482_962_913_144_690_25,
];
const DB3: [f64; 6] = [
    0.035_226_291_882_100_656,
    -0.085_441_273_882_241_49,
    -0.135_011_020_010_390_84,
    0.459_877_502_119_331_3,
    0.806_891_509_313_338_8,
    0.332_670_552_950_956_9,
];
const DB4: [f64; 8] = [
    -0.010_597_401_784_997_278,
    0.032_883_011_666_982_945,
    0.030_841_381_835_986_965,
    -0.187_034_811_718_881_14,
    -0.027_983_769_416_983_85,
    0.630_880_767_929_590_4,
    0.714_846_570_552_541_5,
    0.230_377_813_308_855_23,
];

impl Wavelet {
    /// PyWavelets `dec_lo` (analysis low-pass).
    pub fn dec_lo(self) -> &'static [f64] {
        match self {
            Wavelet::Haar => &HAAR,
            Wavelet::Db2 => &DB2,
            Wavelet::Db3 => &DB3,
            Wavelet::Db4 => &DB4,
        }
    }

    /// PyWavelets `dec_hi`: `hi[j] = (-1)^(j+1) lo[F-1-j]`.
    pub fn dec_hi(self) -> Vec<f64> {
        let lo = self.dec_lo();
        let f = lo.len();
        (0..f)
            .map(|j| {
                if j % 2 == 0 {
                    -lo[f - 1 - j]
                } else {
                    lo[f - 1 - j]
                }
            })
            .collect()
    }

    /// Number of taps `F`.
    pub fn len(self) -> usize {
        self.dec_lo().len()
    }

    /// Always false (a wavelet has taps); for clippy's `len` convention.
    pub fn is_empty(self) -> bool {
        false
    }

    /// PyWavelets `dwt_max_level(n, F)`: `floor(log2(n / (F - 1)))`, 0 when `n < F - 1`.
    pub fn max_level(self, n: usize) -> usize {
        let f1 = self.len() - 1;
        if n < f1 {
            return 0;
        }
        let mut level = 0;
        while (f1 << (level + 1)) <= n {
            level += 1;
        }
        level
    }
}

/// One level of detail subbands, and the size of the approximation it was computed from.
#[derive(Clone, Debug, PartialEq)]
pub struct WaveletLevel {
    /// Width of this level's input.
    pub width: usize,
    /// Height of this level's input.
    pub height: usize,
    /// `cH`: low-pass along x, high-pass along y.
    pub horizontal: Image,
    /// `cV`: high-pass along x, low-pass along y.
    pub vertical: Image,
    /// `cD`: high-pass along both.
    pub diagonal: Image,
}

/// A multi-level 2-D decomposition of one plane.
#[derive(Clone, Debug, PartialEq)]
pub struct WaveletPyramid {
    /// The wavelet used.
    pub wavelet: Wavelet,
    /// Coarsest approximation `cA_n`.
    pub approx: Image,
    /// Detail subbands, finest (level 1) first.
    pub levels: Vec<WaveletLevel>,
}

#[inline]
fn sym_index(i: isize, n: usize) -> usize {
    let p = 2 * n as isize;
    let m = i.rem_euclid(p) as usize;
    if m < n { m } else { 2 * n - 1 - m }
}

/// Analysis of every `n`-sample row of `src` (`rows` rows): returns `(low, high)`, each
/// `rows x out` with `out = (n + F - 1) / 2`.
fn analyze_rows(
    src: &[f32],
    n: usize,
    rows: usize,
    lo: &[f64],
    hi: &[f64],
) -> (Vec<f32>, Vec<f32>) {
    let f = lo.len();
    let out = (n + f - 1) / 2;
    let mut a = vec![0.0f32; out * rows];
    let mut d = vec![0.0f32; out * rows];
    let lo32: Vec<f32> = lo.iter().map(|&v| v as f32).collect();
    let hi32: Vec<f32> = hi.iter().map(|&v| v as f32).collect();
    a.par_chunks_mut(out)
        .zip(d.par_chunks_mut(out))
        .zip(src.par_chunks(n))
        .for_each_init(
            || vec![0.0f32; n + 2 * f],
            |ext, ((ar, dr), x)| {
                // ext[k] = x(k - (f - 1)) for k in 0 .. n + 2f - 2 (symmetric extension).
                let pad = f - 1;
                for (k, e) in ext.iter_mut().enumerate().take(n + 2 * pad) {
                    *e = x[sym_index(k as isize - pad as isize, n)];
                }
                for (o, (av, dv)) in ar.iter_mut().zip(dr.iter_mut()).enumerate() {
                    // Samples x(2o + 1 - j), j = 0..f: ext[2o + 1 - j + pad], i.e. the window
                    // ext[2o + 1 .. 2o + 1 + f] read backwards.
                    let win = &ext[2 * o + 1..2 * o + 1 + f];
                    let (mut sa, mut sd) = (0.0f32, 0.0f32);
                    for ((&v, &l), &h) in win.iter().rev().zip(&lo32).zip(&hi32) {
                        sa += v * l;
                        sd += v * h;
                    }
                    *av = sa;
                    *dv = sd;
                }
            },
        );
    (a, d)
}

/// Synthesis of rows of `out` coefficients back to `n` samples (transpose of
/// [`analyze_rows`]).
fn synthesize_rows(a: &[f32], d: &[f32], out: usize, n: usize, lo: &[f64], hi: &[f64]) -> Vec<f32> {
    let f = lo.len();
    let rows = a.len() / out.max(1);
    let mut x = vec![0.0f32; n * rows];
    let lo32: Vec<f32> = lo.iter().map(|&v| v as f32).collect();
    let hi32: Vec<f32> = hi.iter().map(|&v| v as f32).collect();
    x.par_chunks_mut(n)
        .zip(a.par_chunks(out).zip(d.par_chunks(out)))
        .for_each_init(
            || vec![0.0f32; 2 * out + f],
            |acc, (xr, (ar, dr))| {
                // acc[k] holds x(k - (f - 1)).
                acc.iter_mut().for_each(|v| *v = 0.0);
                let pad = f - 1;
                for (o, (&av, &dv)) in ar.iter().zip(dr).enumerate() {
                    // m = 2o + 1 - j  =>  acc index 2o + 1 - j + pad, j = 0..f.
                    let win = &mut acc[2 * o + 1..2 * o + 1 + f];
                    for ((slot, &l), &h) in win.iter_mut().rev().zip(&lo32).zip(&hi32) {
                        *slot += av * l + dv * h;
                    }
                }
                xr.copy_from_slice(&acc[pad..pad + n]);
            },
        );
    x
}

fn transpose(src: &[f32], w: usize, h: usize) -> Vec<f32> {
    const T: usize = 32;
    let mut dst = vec![0.0f32; w * h];
    for y0 in (0..h).step_by(T) {
        for x0 in (0..w).step_by(T) {
            for y in y0..(y0 + T).min(h) {
                for x in x0..(x0 + T).min(w) {
                    dst[x * h + y] = src[y * w + x];
                }
            }
        }
    }
    dst
}

/// One 2-D analysis level of a `w x h` plane: `(cA, cH, cV, cD)` buffers of
/// `ow x oh` each.
fn dwt2_level(x: &[f32], w: usize, h: usize, wv: Wavelet) -> ([Vec<f32>; 4], usize, usize) {
    let (lo, hi) = (wv.dec_lo(), wv.dec_hi());
    let f = lo.len();
    let (ow, oh) = ((w + f - 1) / 2, (h + f - 1) / 2);
    // Rows: L and H along x, each h x ow.
    let (l, hx) = analyze_rows(x, w, h, lo, &hi);
    // Columns: transpose to ow x h (each row of the transpose is a column).
    let (ll, lh) = analyze_rows(&transpose(&l, ow, h), h, ow, lo, &hi);
    let (hl, hh) = analyze_rows(&transpose(&hx, ow, h), h, ow, lo, &hi);
    // Results are ow rows of oh: transpose back to oh x ow.
    (
        [
            transpose(&ll, oh, ow), // cA
            transpose(&lh, oh, ow), // cH: low x, high y
            transpose(&hl, oh, ow), // cV: high x, low y
            transpose(&hh, oh, ow), // cD
        ],
        ow,
        oh,
    )
}

/// Multi-level 2-D DWT of a one-channel plane (see the module documentation).
/// `levels` must be in `[1, max(1, max_level(min(W, H)))]`.
pub fn dwt2(plane: &Image, w: Wavelet, levels: usize) -> Result<WaveletPyramid, KernelError> {
    if plane.channels() != 1 {
        return Err(KernelError::invalid(
            "image",
            format!("dwt2 takes one plane, got {} channels", plane.channels()),
        ));
    }
    let (mut cw, mut ch) = plane.dims();
    if cw == 0 || ch == 0 {
        return Err(KernelError::invalid("image", "is empty"));
    }
    let max = w.max_level(cw.min(ch)).max(1);
    KernelError::check_range("levels", levels, 1, max)?;
    let mut approx = plane.data().to_vec();
    let mut out = Vec::with_capacity(levels);
    for _ in 0..levels {
        let ([a, hh, vv, dd], ow, oh) = dwt2_level(&approx, cw, ch, w);
        out.push(WaveletLevel {
            width: cw,
            height: ch,
            horizontal: Image::from_vec(ow, oh, 1, hh)?,
            vertical: Image::from_vec(ow, oh, 1, vv)?,
            diagonal: Image::from_vec(ow, oh, 1, dd)?,
        });
        approx = a;
        cw = ow;
        ch = oh;
    }
    Ok(WaveletPyramid {
        wavelet: w,
        approx: Image::from_vec(cw, ch, 1, approx)?,
        levels: out,
    })
}

/// Inverse of [`dwt2`]: exact reconstruction (to float rounding) of the original plane.
pub fn idwt2(p: &WaveletPyramid) -> Result<Image, KernelError> {
    let (lo, hi) = (p.wavelet.dec_lo(), p.wavelet.dec_hi());
    let f = lo.len();
    let mut a = p.approx.clone();
    for level in p.levels.iter().rev() {
        let (w, h) = (level.width, level.height);
        let (ow, oh) = ((w + f - 1) / 2, (h + f - 1) / 2);
        for (name, band) in [
            ("approx", &a),
            ("horizontal", &level.horizontal),
            ("vertical", &level.vertical),
            ("diagonal", &level.diagonal),
        ] {
            if band.dims() != (ow, oh) || band.channels() != 1 {
                return Err(KernelError::invalid(
                    "pyramid",
                    format!(
                        "{name} subband is {}x{}, level of {w}x{h} needs {ow}x{oh}",
                        band.width(),
                        band.height()
                    ),
                ));
            }
        }
        // Columns first (transposed: each row is a column of oh coefficients).
        let t = |img: &Image| transpose(img.data(), ow, oh);
        let l = synthesize_rows(&t(&a), &t(&level.horizontal), oh, h, lo, &hi); // ow x h
        let hx = synthesize_rows(&t(&level.vertical), &t(&level.diagonal), oh, h, lo, &hi);
        let l = transpose(&l, h, ow); // h x ow
        let hx = transpose(&hx, h, ow);
        let x = synthesize_rows(&l, &hx, ow, w, lo, &hi);
        a = Image::from_vec(w, h, 1, x)?;
    }
    Ok(a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::noise;
    use proptest::prelude::*;

    /// Straight from the definition, one sample at a time (slow reference).
    fn naive_analysis(x: &[f64], lo: &[f64], hi: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let n = x.len();
        let f = lo.len();
        let out = (n + f - 1) / 2;
        let mut a = vec![0.0; out];
        let mut d = vec![0.0; out];
        for o in 0..out {
            for j in 0..f {
                let v = x[sym_index(2 * o as isize + 1 - j as isize, n)];
                a[o] += lo[j] * v;
                d[o] += hi[j] * v;
            }
        }
        (a, d)
    }

    #[test]
    fn filters_are_orthonormal() {
        for w in [Wavelet::Haar, Wavelet::Db2, Wavelet::Db3, Wavelet::Db4] {
            let lo = w.dec_lo();
            let hi = w.dec_hi();
            let f = lo.len();
            for shift in (0..f).step_by(2) {
                let ll: f64 = (0..f - shift).map(|k| lo[k] * lo[k + shift]).sum();
                let lh: f64 = (0..f - shift).map(|k| lo[k] * hi[k + shift]).sum();
                let want = if shift == 0 { 1.0 } else { 0.0 };
                assert!((ll - want).abs() < 1e-9, "{w:?} {shift}");
                assert!(lh.abs() < 1e-9);
            }
            assert!((lo.iter().sum::<f64>() - std::f64::consts::SQRT_2).abs() < 1e-9);
        }
        assert_eq!(Wavelet::Haar.max_level(256), 8);
        assert_eq!(Wavelet::Db2.max_level(256), 6);
        assert_eq!(Wavelet::Db4.max_level(6), 0);
    }

    #[test]
    fn rows_match_the_naive_definition() {
        for w in [Wavelet::Haar, Wavelet::Db3, Wavelet::Db4] {
            for n in [1usize, 2, 3, 7, 16] {
                let x = noise(n, 1, 1, n as u64);
                let (a, d) = analyze_rows(x.data(), n, 1, w.dec_lo(), &w.dec_hi());
                let x64: Vec<f64> = x.data().iter().map(|&v| f64::from(v)).collect();
                let (na, nd) = naive_analysis(&x64, w.dec_lo(), &w.dec_hi());
                for (p, q) in a.iter().zip(&na).chain(d.iter().zip(&nd)) {
                    assert!((f64::from(*p) - q).abs() < 1e-5);
                }
            }
        }
    }

    #[test]
    fn haar_of_a_2x2_block() {
        // cA = (a+b+c+d)/2, cH = (a+b-c-d)/2 with the sign of dec_hi = [-1, 1]/sqrt2.
        let img = Image::from_vec(2, 2, 1, vec![1.0, 2.0, 3.0, 4.0]).unwrap();
        let p = dwt2(&img, Wavelet::Haar, 1).unwrap();
        assert!((p.approx.data()[0] - 5.0).abs() < 1e-6);
        // pywt.dwt2([[1,2],[3,4]], 'haar') = (5, (-2, -1, 0)).
        assert!((p.levels[0].horizontal.data()[0] + 2.0).abs() < 1e-6);
        assert!((p.levels[0].vertical.data()[0] + 1.0).abs() < 1e-6);
        assert!(p.levels[0].diagonal.data()[0].abs() < 1e-6);
    }

    #[test]
    fn linear_ramp_has_no_interior_detail_with_db2() {
        // db2 has two vanishing moments: a ramp's details vanish away from the borders.
        let img = Image::from_fn(16, 12, 1, |x, y, _| 0.1 * x as f32 + 0.05 * y as f32);
        let p = dwt2(&img, Wavelet::Db2, 1).unwrap();
        let l = &p.levels[0];
        assert_eq!(l.diagonal.dims(), (9, 7));
        for y in 1..6 {
            for x in 1..8 {
                assert!(l.diagonal.get(x, y, 0).abs() < 1e-5);
                assert!(l.vertical.get(x, y, 0).abs() < 1e-5);
                assert!(l.horizontal.get(x, y, 0).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn matches_pywavelets_db3_symmetric() {
        // x = ((arange(35).reshape(5, 7) % 11) ** 1.3) / 10 (5 rows, 7 columns);
        // c = pywt.wavedec2(x, 'db3', mode='symmetric', level=2) (PyWavelets 1.9.0).
        let img = Image::from_fn(7, 5, 1, |x, y, _| {
            (((y * 7 + x) % 11) as f32).powf(1.3) / 10.0
        });
        let p = dwt2(&img, Wavelet::Db3, 1).unwrap();
        assert!(
            dwt2(&img, Wavelet::Db3, 2).is_err(),
            "pywt warns: level 2 too high"
        );
        // Level 2 by hand: decompose the level-1 approximation again.
        let lv1 = &p.levels[0];
        let l2 = dwt2_level(
            p.approx.data(),
            p.approx.width(),
            p.approx.height(),
            Wavelet::Db3,
        );
        let ca2: [f32; 5] = [2.600869, 3.339429, 2.567326, 3.056742, 3.045056];
        let cv2_last: f32 = 1.531_022_2;
        let cd1: [f32; 6] = [
            0.038776, -0.015125, 0.478129, -0.104929, -0.005711, -0.494366,
        ];
        let ch1_last: f32 = -1.606_773_2;
        assert_eq!((l2.1, l2.2), (5, 5));
        for (a, b) in l2.0[0].iter().zip(ca2) {
            assert!((a - b).abs() < 1e-5, "cA2 {a} vs {b}");
        }
        assert!((l2.0[2][24] - cv2_last).abs() < 1e-5);
        assert_eq!(lv1.diagonal.dims(), (6, 5));
        for (a, b) in lv1.diagonal.data().iter().zip(cd1) {
            assert!((a - b).abs() < 1e-5, "cD1 {a} vs {b}");
        }
        assert!((lv1.horizontal.data()[29] - ch1_last).abs() < 1e-5);
    }

    #[test]
    fn rejects_bad_levels() {
        let img = noise(8, 8, 1, 1);
        assert!(dwt2(&img, Wavelet::Haar, 0).is_err());
        assert!(dwt2(&img, Wavelet::Haar, 3).is_ok());
        assert!(dwt2(&img, Wavelet::Haar, 4).is_err());
        assert!(dwt2(&Image::zeros(4, 4, 3), Wavelet::Haar, 1).is_err());
        let mut p = dwt2(&img, Wavelet::Db2, 1).unwrap();
        p.levels[0].diagonal = Image::zeros(2, 2, 1);
        assert!(idwt2(&p).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(40))]
        #[test]
        fn prop_exact_reconstruction(w in 1usize..40, h in 1usize..40, k in 0usize..4, seed in 0u64..100) {
            let wv = [Wavelet::Haar, Wavelet::Db2, Wavelet::Db3, Wavelet::Db4][k];
            let img = noise(w, h, 1, seed);
            let levels = wv.max_level(w.min(h)).max(1);
            for lv in 1..=levels {
                let p = dwt2(&img, wv, lv).unwrap();
                let back = idwt2(&p).unwrap();
                prop_assert_eq!(back.dims(), (w, h));
                for (a, b) in back.data().iter().zip(img.data()) {
                    prop_assert!((a - b).abs() < 1e-5, "{:?} {}x{} L{}: {} vs {}", wv, w, h, lv, a, b);
                }
            }
        }
    }
}
