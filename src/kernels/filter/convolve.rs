//! 2-D convolution with an arbitrary kernel.
//!
//! True convolution (the kernel is flipped): for a `kw x kh` kernel `K` (row `j`, column `i`),
//!
//! ```text
//! out(x, y) = sum_{j < kh} sum_{i < kw} K[j][i] * P(x + ox - i, y + oy - j)
//! ```
//!
//! with `P` the image extended by the [`Padding`] and the offsets of the [`Mode`]:
//!
//! | mode | output size | `ox` | peer |
//! |---|---|---|---|
//! | `same` | `w x h` | `(kw - 1) / 2` | SciPy `convolve2d(mode='same')` |
//! | `valid` | `(w - kw + 1) x (h - kh + 1)` | `kw - 1` | SciPy `mode='valid'` |
//! | `full` | `(w + kw - 1) x (h + kh - 1)` | `0` | SciPy `mode='full'` |
//!
//! (`oy` likewise with `kh`). In `same` mode the kernel sample `K[(kh-1)/2][(kw-1)/2]` multiplies
//! `P(x, y)`; for odd sizes that is the centre, for even sizes the element just before the centre
//! (so the *flipped* kernel has its anchor at index `k / 2`), exactly as SciPy. Paddings map to
//! SciPy's `boundary`: `Zero`/`Constant(v)` = `fill` (`fillvalue = v`), `Circular` = `wrap`,
//! `Symmetric` = `symm`; `Replicate` and `Reflect` equal `numpy.pad(mode='edge' / 'reflect')`
//! followed by a `valid` convolution. Multi-channel images: each channel with the same kernel.
//!
//! Methods (all compute the same result up to float rounding, except `Svd` with a rank below
//! the kernel's):
//! - `Direct`: the double sum, register-blocked over output rows.
//! - `Separable`: when the kernel has rank 1 (`sigma_2 <= 1e-4 sigma_1` in its SVD),
//!   `K = ky kx^T`: a row pass with `kx` then a column pass with `ky`.
//! - `Svd { rank }`: `K ~ sum_{t < rank} sigma_t u_t v_t^T`, one separable pass per term; the
//!   relative Frobenius error of the approximated kernel is reported in [`Convolved`].
//! - `Fft`: the padded image is built explicitly, then multiplied in the Fourier domain on a
//!   grid of fast sizes (`good_size`, 2-3-5 smooth) at least as large as the padded image, so
//!   the circular wrap-around never reaches the kept outputs. Two channels share one complex
//!   transform (one as real, one as imaginary part, the kernel being real).
//! - `Auto`: the cheapest by the cost model of [`estimate_costs`].

use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::kernels::Padding;
use crate::kernels::border::source_index;
use crate::kernels::fft::{self, Complex32, Direction};
use crate::kernels::filter::gaussian::check_padding;
use crate::kernels::filter::separable::{Window, correlate_dense, correlate_separable};
use crate::kernels::{Image, KernelError, Stop};

/// Largest accepted kernel side.
pub const MAX_KERNEL_SIDE: usize = 1025;

/// Relative tolerance `sigma_2 / sigma_1` under which `Method::Separable` accepts a kernel as
/// rank 1.
pub const SEPARABLE_TOL: f64 = 1e-4;

/// Relative tolerance under which `Method::Auto` drops singular values when it counts the
/// kernel's rank (so that `Auto` never changes results beyond float rounding).
pub const AUTO_RANK_TOL: f64 = 1e-6;

/// A 2-D convolution kernel: `h` rows of `w` taps, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Kernel2 {
    w: usize,
    h: usize,
    data: Vec<f32>,
}

impl Kernel2 {
    /// A `w x h` kernel from row-major taps. Errors (field `kernel`): empty, too large
    /// (more than [`MAX_KERNEL_SIDE`] a side), wrong length, non-finite taps.
    pub fn new(w: usize, h: usize, data: Vec<f32>) -> Result<Self, KernelError> {
        if w == 0 || h == 0 {
            return Err(KernelError::invalid("kernel", "must have at least one tap"));
        }
        if w > MAX_KERNEL_SIDE || h > MAX_KERNEL_SIDE {
            return Err(KernelError::invalid(
                "kernel",
                format!("sides must be at most {MAX_KERNEL_SIDE}, got {w} x {h}"),
            ));
        }
        if data.len() != w * h {
            return Err(KernelError::invalid(
                "kernel",
                format!("{w} x {h} needs {} taps, got {}", w * h, data.len()),
            ));
        }
        if let Some(v) = data.iter().find(|v| !v.is_finite()) {
            return Err(KernelError::invalid(
                "kernel",
                format!("taps must be finite, got {v}"),
            ));
        }
        Ok(Kernel2 { w, h, data })
    }

    /// A kernel from its rows (all of one length).
    pub fn from_rows(rows: &[Vec<f32>]) -> Result<Self, KernelError> {
        let w = rows.first().map_or(0, Vec::len);
        if rows.iter().any(|r| r.len() != w) {
            return Err(KernelError::invalid(
                "kernel",
                "rows must all have the same length",
            ));
        }
        Kernel2::new(w, rows.len(), rows.concat())
    }

    /// Taps per row.
    pub fn width(&self) -> usize {
        self.w
    }
    /// Number of rows.
    pub fn height(&self) -> usize {
        self.h
    }
    /// Row-major taps.
    pub fn data(&self) -> &[f32] {
        &self.data
    }
    /// `K[j][i]`.
    pub fn get(&self, i: usize, j: usize) -> f32 {
        self.data[j * self.w + i]
    }

    /// The kernel rotated by 180 degrees: the correlation taps of this convolution.
    pub fn flipped(&self) -> Vec<f32> {
        self.data.iter().rev().copied().collect()
    }

    /// The singular value decomposition `K = sum_t sigma_t u_t v_t^T`, terms by decreasing
    /// `sigma_t`, each as `(sigma_t, ky = sqrt(sigma_t) u_t, kx = sqrt(sigma_t) v_t)`.
    pub fn svd_terms(&self) -> Vec<(f64, Vec<f32>, Vec<f32>)> {
        let m = DMatrix::<f64>::from_fn(self.h, self.w, |j, i| f64::from(self.get(i, j)));
        let svd = m.svd(true, true);
        let (u, vt) = (svd.u.expect("u requested"), svd.v_t.expect("v_t requested"));
        let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
        order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
        order
            .into_iter()
            .map(|t| {
                let s = svd.singular_values[t];
                let r = s.sqrt();
                let ky = (0..self.h).map(|j| (u[(j, t)] * r) as f32).collect();
                let kx = (0..self.w).map(|i| (vt[(t, i)] * r) as f32).collect();
                (s, ky, kx)
            })
            .collect()
    }
}

/// Output geometry.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Mode {
    /// Output of the input's size, aligned as SciPy's `same`.
    #[default]
    Same,
    /// Only outputs whose kernel support lies inside the image.
    Valid,
    /// Every output the kernel touches: `(w + kw - 1) x (h + kh - 1)`.
    Full,
}

/// How to compute the convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Method {
    /// The cheapest exact method by [`estimate_costs`].
    #[default]
    Auto,
    /// The double sum.
    Direct,
    /// Two 1-D passes; the kernel must have rank 1.
    Separable,
    /// A sum of `rank` separable passes from the kernel's SVD (approximate below full rank).
    Svd {
        /// Number of SVD terms, `1..=min(kw, kh)`.
        rank: usize,
    },
    /// Fourier-domain product.
    Fft,
}

/// Settings of [`convolve`].
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ConvolveParams {
    /// Output geometry (default `Same`).
    pub mode: Mode,
    /// Border extension (default `Zero`, as SciPy's default `fill`).
    pub padding: Padding,
    /// Algorithm (default `Auto`).
    pub method: Method,
}

/// A convolution's result and how it was computed.
#[derive(Clone, Debug, PartialEq)]
pub struct Convolved {
    /// The filtered image.
    pub image: Image,
    /// The method used (never `Auto`).
    pub method: Method,
    /// Relative Frobenius error `||K - K_r|| / ||K||` of the kernel actually applied (0 for
    /// exact methods; the dropped singular values for `Svd` and `Separable`).
    pub kernel_error: f64,
}

/// The per-output-pixel costs (multiply-adds) the `Auto` method compares.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostEstimate {
    /// `kw * kh`.
    pub direct: f64,
    /// `SEPARABLE_TAP_COST * r (kw + kh + 1)`, where `r` is the numeric rank
    /// (`sigma_t > 1e-6 sigma_1`): each separable term costs a column and a row pass plus a
    /// summation; `None` when `r` exceeds `ceil(min(kw, kh) / 2)` (it never wins then).
    pub separable: Option<(usize, f64)>,
    /// `FFT_COST * log2(Nw Nh) * Nw Nh / (out_w out_h) * ceil(channels / 2) / channels`: forward
    /// and inverse complex transforms of the padded fast-size grid, shared by channel pairs.
    pub fft: f64,
}

/// Cost of one tap of a separable pass relative to one tap of the direct loop (the two passes
/// write and re-read a row buffer): measured about 2 (Gaussian on 2048 x 2048 gray, 2 x 25
/// taps, against the 9 x 9 direct loop, `benches/filter_conv.rs`).
pub const SEPARABLE_TAP_COST: f64 = 2.0;

/// Constant of the FFT cost model: multiply-add equivalents per complex point and `log2` of a
/// forward plus inverse 2-D transform, including the padding and the spectrum product.
/// Calibrated with `benches/filter_conv.rs` on this machine: on 2048 x 2048 gray with a 9 x 9
/// kernel (grid 2160 x 2160) the FFT path took 21x the direct one (407 ms vs 19-23 ms), i.e.
/// about `60 log2(N)` per output pixel; so `Auto` picks the FFT only for kernels above roughly
/// 37 x 37 at that size.
pub const FFT_COST: f64 = 60.0;

/// Window (correlation offsets) of a mode.
fn window(w: usize, h: usize, kw: usize, kh: usize, mode: Mode) -> Result<Window, KernelError> {
    let (ox, oy, out_w, out_h) = match mode {
        Mode::Same => ((kw - 1) / 2, (kh - 1) / 2, w, h),
        Mode::Full => (0, 0, w + kw - 1, h + kh - 1),
        Mode::Valid => {
            if kw > w || kh > h {
                return Err(KernelError::invalid(
                    "mode",
                    format!(
                        "valid needs a kernel no larger than the image ({kw} x {kh} > {w} x {h})"
                    ),
                ));
            }
            (kw - 1, kh - 1, w - kw + 1, h - kh + 1)
        }
    };
    Ok(Window {
        sx: ox as isize - (kw as isize - 1),
        sy: oy as isize - (kh as isize - 1),
        kw,
        kh,
        out_w,
        out_h,
    })
}

/// The costs [`Method::Auto`] compares for this kernel on a `w x h x channels` image.
pub fn estimate_costs(
    kernel: &Kernel2,
    w: usize,
    h: usize,
    channels: usize,
    mode: Mode,
) -> Result<CostEstimate, KernelError> {
    let win = window(w, h, kernel.w, kernel.h, mode)?;
    Ok(costs(kernel, &win, channels, &kernel.svd_terms()))
}

fn costs(
    kernel: &Kernel2,
    win: &Window,
    channels: usize,
    terms: &[(f64, Vec<f32>, Vec<f32>)],
) -> CostEstimate {
    let (kw, kh) = (kernel.w as f64, kernel.h as f64);
    let s0 = terms.first().map_or(0.0, |t| t.0);
    let rank = terms
        .iter()
        .filter(|t| t.0 > AUTO_RANK_TOL * s0)
        .count()
        .max(1);
    let separable = (rank <= kernel.w.min(kernel.h).div_ceil(2))
        .then_some((rank, SEPARABLE_TAP_COST * rank as f64 * (kw + kh + 1.0)));
    let (pw, ph) = (win.out_w + kernel.w - 1, win.out_h + kernel.h - 1);
    let (nw, nh) = (fft::good_size(pw) as f64, fft::good_size(ph) as f64);
    let out = (win.out_w * win.out_h).max(1) as f64;
    let pairs = channels.div_ceil(2) as f64 / channels as f64;
    let fft = FFT_COST * (nw * nh).log2() * nw * nh / out * pairs;
    CostEstimate {
        direct: kw * kh,
        separable,
        fft,
    }
}

fn frob_error(terms: &[(f64, Vec<f32>, Vec<f32>)], rank: usize) -> f64 {
    let total: f64 = terms.iter().map(|t| t.0 * t.0).sum();
    let dropped: f64 = terms.iter().skip(rank).map(|t| t.0 * t.0).sum();
    if total > 0.0 {
        (dropped / total).sqrt()
    } else {
        0.0
    }
}

/// Convolves every channel of `img` with `kernel` (see the module docs for modes, paddings and
/// methods). Errors: `mode` (valid with a kernel larger than the image), `method` (separable on
/// a kernel of rank above 1), `rank` (outside `1..=min(kw, kh)`), `padding` (non-finite
/// constant), `image` (empty).
pub fn convolve(
    img: &Image,
    kernel: &Kernel2,
    params: &ConvolveParams,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    convolve_detailed(img, kernel, params, stop).map(|c| c.image)
}

/// [`convolve`], also saying which method ran and the kernel approximation error.
pub fn convolve_detailed(
    img: &Image,
    kernel: &Kernel2,
    params: &ConvolveParams,
    stop: Stop<'_>,
) -> Result<Convolved, KernelError> {
    check_padding(params.padding)?;
    if img.width() == 0 || img.height() == 0 {
        return Err(KernelError::invalid(
            "image",
            "must have at least one pixel",
        ));
    }
    let win = window(img.width(), img.height(), kernel.w, kernel.h, params.mode)?;
    let padding = params.padding;
    let needs_svd = !matches!(params.method, Method::Direct | Method::Fft);
    let terms = if needs_svd {
        kernel.svd_terms()
    } else {
        Vec::new()
    };
    let method = match params.method {
        Method::Auto => {
            let c = costs(kernel, &win, img.channels(), &terms);
            let mut best = (c.direct, Method::Direct);
            if let Some((r, cost)) = c.separable
                && cost < best.0
            {
                let m = if r == 1 {
                    Method::Separable
                } else {
                    Method::Svd { rank: r }
                };
                best = (cost, m);
            }
            if c.fft < best.0 {
                best = (c.fft, Method::Fft);
            }
            best.1
        }
        Method::Separable => {
            let s0 = terms[0].0;
            let s1 = terms.get(1).map_or(0.0, |t| t.0);
            if s1 > SEPARABLE_TOL * s0 {
                return Err(KernelError::invalid(
                    "method",
                    format!(
                        "separable needs a rank-1 kernel (sigma2/sigma1 <= {SEPARABLE_TOL}), got {:.3e}",
                        s1 / s0
                    ),
                ));
            }
            Method::Separable
        }
        Method::Svd { rank } => {
            let max = kernel.w.min(kernel.h);
            if rank == 0 || rank > max {
                return Err(KernelError::invalid(
                    "rank",
                    format!("must be in [1, {max}], got {rank}"),
                ));
            }
            Method::Svd { rank }
        }
        m => m,
    };
    let (image, kernel_error) = match method {
        Method::Direct => (
            correlate_dense(img, &kernel.flipped(), &win, padding, stop)?,
            0.0,
        ),
        Method::Fft => (convolve_fft(img, kernel, &win, padding, stop)?, 0.0),
        Method::Separable => (
            svd_passes(img, &terms[..1], &win, padding, stop)?,
            frob_error(&terms, 1),
        ),
        Method::Svd { rank } => (
            svd_passes(img, &terms[..rank], &win, padding, stop)?,
            frob_error(&terms, rank),
        ),
        Method::Auto => unreachable!("resolved above"),
    };
    Ok(Convolved {
        image,
        method,
        kernel_error,
    })
}

/// Sum of separable passes, one per SVD term (taps flipped into correlation order).
fn svd_passes(
    img: &Image,
    terms: &[(f64, Vec<f32>, Vec<f32>)],
    win: &Window,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    let mut acc: Option<Image> = None;
    for (_, ky, kx) in terms {
        let tx: Vec<f32> = kx.iter().rev().copied().collect();
        let ty: Vec<f32> = ky.iter().rev().copied().collect();
        let part = correlate_separable(img, &tx, &ty, win, padding, stop)?;
        acc = Some(match acc {
            None => part,
            Some(mut a) => {
                a.data_mut()
                    .par_iter_mut()
                    .zip(part.data().par_iter())
                    .for_each(|(a, b)| *a += b);
                a
            }
        });
    }
    Ok(acc.expect("at least one term"))
}

/// True separable convolution in `same` mode: columns with `ky`, rows with `kx` (both flipped,
/// anchored at `(len - 1) / 2` as SciPy), output of the input's size, each channel
/// independently. Equals [`convolve`] with the kernel `ky kx^T`. Errors: empty or over-long
/// taps, non-finite taps (`kernel`), bad padding, empty image.
pub fn convolve_separable(
    img: &Image,
    kx: &[f32],
    ky: &[f32],
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    check_padding(padding)?;
    for k in [kx, ky] {
        if k.is_empty() || k.len() > MAX_KERNEL_SIDE {
            return Err(KernelError::invalid(
                "kernel",
                format!(
                    "1-D taps must number 1 to {MAX_KERNEL_SIDE}, got {}",
                    k.len()
                ),
            ));
        }
        if k.iter().any(|v| !v.is_finite()) {
            return Err(KernelError::invalid("kernel", "taps must be finite"));
        }
    }
    if img.width() == 0 || img.height() == 0 {
        return Err(KernelError::invalid(
            "image",
            "must have at least one pixel",
        ));
    }
    let win = window(img.width(), img.height(), kx.len(), ky.len(), Mode::Same)?;
    let tx: Vec<f32> = kx.iter().rev().copied().collect();
    let ty: Vec<f32> = ky.iter().rev().copied().collect();
    correlate_separable(img, &tx, &ty, &win, padding, stop)
}

/// FFT convolution: explicit padded image `Q(x, y) = P(x + sx, y + sy)` of size
/// `(out_w + kw - 1) x (out_h + kh - 1)`, zero-extended to a fast grid `Nw x Nh`; the circular
/// convolution `Q (*) K` holds `out(x, y)` at `(x + kw - 1, y + kh - 1)`.
fn convolve_fft(
    img: &Image,
    kernel: &Kernel2,
    win: &Window,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let (kw, kh) = (kernel.w, kernel.h);
    let (pw, ph) = (win.out_w + kw - 1, win.out_h + kh - 1);
    let (nw, nh) = (fft::good_size(pw), fft::good_size(ph));
    let mut kspec = vec![Complex32::default(); nw * nh];
    for j in 0..kh {
        for i in 0..kw {
            kspec[j * nw + i] = Complex32::new(kernel.get(i, j), 0.0);
        }
    }
    fft::fft2(&mut kspec, nw, nh, Direction::Forward);
    let scale = 1.0 / (nw * nh) as f32;
    for z in &mut kspec {
        *z *= scale;
    }
    let cols: Vec<Option<usize>> = (0..pw)
        .map(|x| source_index(x as isize + win.sx, w, padding))
        .collect();
    let rows: Vec<Option<usize>> = (0..ph)
        .map(|y| source_index(y as isize + win.sy, h, padding))
        .collect();
    let cv = padding.constant();
    let mut out = Image::zeros(win.out_w, win.out_h, c);
    let mut buf = vec![Complex32::default(); nw * nh];
    for c0 in (0..c).step_by(2) {
        stop.check()?;
        let c1 = (c0 + 1 < c).then_some(c0 + 1);
        buf.par_chunks_mut(nw).enumerate().for_each(|(y, brow)| {
            brow.fill(Complex32::default());
            if y >= ph {
                return;
            }
            match rows[y] {
                None => brow[..pw].fill(Complex32::new(cv, c1.map_or(0.0, |_| cv))),
                Some(sy) => {
                    let src = img.row(sy);
                    for (b, col) in brow.iter_mut().zip(&cols) {
                        *b = match col {
                            None => Complex32::new(cv, c1.map_or(0.0, |_| cv)),
                            Some(sx) => Complex32::new(
                                src[sx * c + c0],
                                c1.map_or(0.0, |c1| src[sx * c + c1]),
                            ),
                        };
                    }
                }
            }
        });
        fft::fft2(&mut buf, nw, nh, Direction::Forward);
        stop.check()?;
        buf.par_iter_mut()
            .zip(kspec.par_iter())
            .for_each(|(a, k)| *a *= k);
        fft::fft2(&mut buf, nw, nh, Direction::Inverse);
        let out_w = win.out_w;
        out.data_mut()
            .par_chunks_mut(out_w * c)
            .enumerate()
            .for_each(|(y, orow)| {
                let brow = &buf[(y + kh - 1) * nw + kw - 1..][..out_w];
                for (px, z) in orow.chunks_exact_mut(c).zip(brow) {
                    px[c0] = z.re;
                    if let Some(c1) = c1 {
                        px[c1] = z.im;
                    }
                }
            });
    }
    Ok(out)
}

/// The definition, sample by sample, in `f64` (the tests' reference): `out(x, y) = sum_{j,i}
/// K[j][i] P(x + ox - i, y + oy - j)` with the offsets of the mode table.
pub fn convolve_reference(img: &Image, kernel: &Kernel2, mode: Mode, padding: Padding) -> Image {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let (kw, kh) = (kernel.w, kernel.h);
    let (ox, oy, ow, oh) = match mode {
        Mode::Same => ((kw - 1) / 2, (kh - 1) / 2, w, h),
        Mode::Valid => (
            kw - 1,
            kh - 1,
            (w + 1).saturating_sub(kw),
            (h + 1).saturating_sub(kh),
        ),
        Mode::Full => (0, 0, w + kw - 1, h + kh - 1),
    };
    Image::from_fn(ow, oh, c, |x, y, ch| {
        let mut acc = 0.0f64;
        for j in 0..kh {
            for i in 0..kw {
                let px = (x + ox) as isize - i as isize;
                let py = (y + oy) as isize - j as isize;
                let v = match (source_index(px, w, padding), source_index(py, h, padding)) {
                    (Some(a), Some(b)) => img.get(a, b, ch),
                    _ => padding.constant(),
                };
                acc += f64::from(kernel.get(i, j)) * f64::from(v);
            }
        }
        acc as f32
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::uniform;
    use proptest::prelude::*;

    /// Uniform noise in `[-0.3, 0.7)`.
    fn noise(w: usize, h: usize, c: usize, seed: u64) -> Image {
        let mut u = uniform(seed);
        Image::from_fn(w, h, c, |_, _, _| u() - 0.3)
    }

    fn random_kernel(w: usize, h: usize, seed: u64) -> Kernel2 {
        let n = noise(w, h, 1, seed);
        Kernel2::new(w, h, n.into_vec()).unwrap()
    }

    fn rank1_kernel(w: usize, h: usize, seed: u64) -> Kernel2 {
        let a = noise(w, 1, 1, seed).into_vec();
        let b = noise(h, 1, 1, seed + 1).into_vec();
        Kernel2::new(
            w,
            h,
            b.iter()
                .flat_map(|y| a.iter().map(move |x| x * y))
                .collect(),
        )
        .unwrap()
    }

    const PADS: [Padding; 6] = [
        Padding::Zero,
        Padding::Constant(-0.6),
        Padding::Replicate,
        Padding::Circular,
        Padding::Reflect,
        Padding::Symmetric,
    ];
    const MODES: [Mode; 3] = [Mode::Same, Mode::Valid, Mode::Full];

    fn max_diff(a: &Image, b: &Image) -> f32 {
        assert_eq!((a.dims(), a.channels()), (b.dims(), b.channels()));
        a.data()
            .iter()
            .zip(b.data())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn every_method_mode_and_padding_matches_the_reference() {
        let img = noise(19, 14, 3, 11);
        // Odd, even and rectangular kernels; rank 1 so every method applies.
        for (kw, kh) in [(3, 3), (4, 2), (5, 6), (1, 4)] {
            let k = rank1_kernel(kw, kh, (kw * 10 + kh) as u64);
            let full_rank = kw.min(kh);
            for mode in MODES {
                for padding in PADS {
                    let r = convolve_reference(&img, &k, mode, padding);
                    for method in [
                        Method::Direct,
                        Method::Separable,
                        Method::Svd { rank: full_rank },
                        Method::Fft,
                        Method::Auto,
                    ] {
                        let p = ConvolveParams {
                            mode,
                            padding,
                            method,
                        };
                        let o = convolve(&img, &k, &p, Stop::never()).unwrap();
                        let d = max_diff(&r, &o);
                        assert!(d < 1e-4, "{kw}x{kh} {mode:?} {padding:?} {method:?}: {d}");
                    }
                }
            }
        }
    }

    #[test]
    fn full_rank_kernels_direct_fft_svd_agree() {
        let img = noise(23, 17, 2, 4);
        let k = random_kernel(5, 4, 8);
        for mode in MODES {
            for padding in PADS {
                let r = convolve_reference(&img, &k, mode, padding);
                for method in [
                    Method::Direct,
                    Method::Fft,
                    Method::Svd { rank: 4 },
                    Method::Auto,
                ] {
                    let p = ConvolveParams {
                        mode,
                        padding,
                        method,
                    };
                    let o = convolve_detailed(&img, &k, &p, Stop::never()).unwrap();
                    let d = max_diff(&r, &o.image);
                    assert!(d < 1e-4, "{mode:?} {padding:?} {method:?}: {d}");
                    assert!(o.kernel_error < 1e-6);
                }
            }
        }
    }

    #[test]
    fn kernel_larger_than_image_folds_borders() {
        let img = noise(3, 2, 1, 1);
        let k = random_kernel(7, 5, 2);
        for mode in [Mode::Same, Mode::Full] {
            for padding in PADS {
                let r = convolve_reference(&img, &k, mode, padding);
                for method in [Method::Direct, Method::Fft] {
                    let o = convolve(
                        &img,
                        &k,
                        &ConvolveParams {
                            mode,
                            padding,
                            method,
                        },
                        Stop::never(),
                    )
                    .unwrap();
                    assert!(max_diff(&r, &o) < 1e-4, "{mode:?} {padding:?} {method:?}");
                }
            }
        }
        let e = convolve(
            &img,
            &k,
            &ConvolveParams {
                mode: Mode::Valid,
                ..Default::default()
            },
            Stop::never(),
        );
        assert!(matches!(e, Err(KernelError::Invalid { field, .. }) if field == "mode"));
    }

    #[test]
    fn reference_knows_an_impulse() {
        // Convolving a delta reproduces the kernel (not flipped) around it.
        let mut img = Image::zeros(7, 7, 1);
        img.set(3, 3, 0, 1.0);
        let k = Kernel2::from_rows(&[vec![1., 2., 3.], vec![4., 5., 6.]]).unwrap();
        let out = convolve_reference(&img, &k, Mode::Full, Padding::Zero);
        assert_eq!(out.dims(), (9, 8));
        for j in 0..2 {
            for i in 0..3 {
                assert_eq!(out.get(3 + i, 3 + j, 0), k.get(i, j));
            }
        }
        // Same mode anchors K[(kh-1)/2][(kw-1)/2] = K[0][1] on the pixel itself.
        let same = convolve_reference(&img, &k, Mode::Same, Padding::Zero);
        assert_eq!(same.get(3, 3, 0), 2.0);
        assert_eq!(same.get(4, 3, 0), 3.0);
        assert_eq!(same.get(3, 4, 0), 5.0);
    }

    #[test]
    fn separable_rejects_full_rank_and_svd_reports_error() {
        let img = noise(12, 12, 1, 3);
        let k = random_kernel(5, 5, 6);
        let p = ConvolveParams {
            method: Method::Separable,
            ..Default::default()
        };
        let e = convolve(&img, &k, &p, Stop::never());
        assert!(matches!(e, Err(KernelError::Invalid { field, .. }) if field == "method"));
        let mut last = f64::INFINITY;
        for rank in 1..=5 {
            let p = ConvolveParams {
                method: Method::Svd { rank },
                ..Default::default()
            };
            let o = convolve_detailed(&img, &k, &p, Stop::never()).unwrap();
            assert!(o.kernel_error < last);
            last = o.kernel_error;
        }
        assert!(last < 1e-6);
        for rank in [0, 6] {
            let p = ConvolveParams {
                method: Method::Svd { rank },
                ..Default::default()
            };
            let e = convolve(&img, &k, &p, Stop::never());
            assert!(matches!(e, Err(KernelError::Invalid { field, .. }) if field == "rank"));
        }
    }

    #[test]
    fn auto_picks_by_cost() {
        let img = noise(64, 64, 1, 3);
        let run = |k: &Kernel2| {
            convolve_detailed(&img, k, &ConvolveParams::default(), Stop::never())
                .unwrap()
                .method
        };
        assert_eq!(run(&random_kernel(3, 3, 1)), Method::Direct);
        assert_eq!(run(&rank1_kernel(15, 15, 1)), Method::Separable);
        // 63 x 63 on 64 x 64: grid 128 x 128, 60 * 14 * 4 = 3360 < 3969 taps.
        assert_eq!(run(&random_kernel(63, 63, 1)), Method::Fft);
        assert_eq!(run(&random_kernel(31, 31, 1)), Method::Direct);
    }

    #[test]
    fn separable_api_equals_outer_product_kernel() {
        let img = noise(16, 9, 3, 2);
        let kx = [0.1, 0.7, -0.2, 0.4];
        let ky = [1.0, -2.0, 0.5];
        let k = Kernel2::new(
            4,
            3,
            ky.iter()
                .flat_map(|a| kx.iter().map(move |b| a * b))
                .collect(),
        )
        .unwrap();
        for padding in PADS {
            let a = convolve_separable(&img, &kx, &ky, padding, Stop::never()).unwrap();
            let r = convolve_reference(&img, &k, Mode::Same, padding);
            assert!(max_diff(&a, &r) < 1e-5, "{padding:?}");
        }
        assert!(convolve_separable(&img, &[], &ky, Padding::Zero, Stop::never()).is_err());
    }

    #[test]
    fn kernel_validation() {
        assert!(Kernel2::new(0, 3, vec![]).is_err());
        assert!(Kernel2::new(2, 2, vec![1.0; 3]).is_err());
        assert!(Kernel2::new(1, 1, vec![f32::NAN]).is_err());
        assert!(Kernel2::from_rows(&[vec![1.0, 2.0], vec![3.0]]).is_err());
        assert!(Kernel2::from_rows(&[]).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn normalised_kernels_keep_constants(v in -3.0f32..3.0, kw in 1usize..7, kh in 1usize..7,
                                             seed in 0u64..100, pad in 0usize..4, m in 0usize..3) {
            let pads = [Padding::Replicate, Padding::Circular, Padding::Reflect, Padding::Symmetric];
            let methods = [Method::Direct, Method::Fft, Method::Auto];
            let raw = noise(kw, kh, 1, seed).into_vec();
            let s: f32 = raw.iter().map(|x| x + 1.0).sum();
            let k = Kernel2::new(kw, kh, raw.iter().map(|x| (x + 1.0) / s).collect()).unwrap();
            let img = Image::filled(9, 7, 1, v);
            let p = ConvolveParams { mode: Mode::Same, padding: pads[pad], method: methods[m] };
            let o = convolve(&img, &k, &p, Stop::never()).unwrap();
            for &x in o.data() {
                prop_assert!((x - v).abs() < 1e-4);
            }
        }
    }
}
