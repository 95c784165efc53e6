//! Cached FFT plans and 2-D transforms on `f32` planes.
//!
//! Plans are built once per (kind, length, direction) by process-wide planners
//! ([`rustfft::FftPlanner`] for complex transforms, [`realfft::RealFftPlanner`] for real-input
//! ones) and shared as `Arc`s across threads, as RustFFT recommends. The cache is bounded: past
//! [`MAX_PLANS`] distinct plans (sizes come from requests) the planners and their plans are
//! dropped and rebuilt on demand, so memory cannot grow with the number of sizes served.
//!
//! A 2-D transform is rows then columns, both across the cores (rayon). Rows are contiguous;
//! columns are done in blocks of [`COLUMN_BLOCK`]: a block is gathered into contiguous
//! scratch, transformed, and scattered back, so every 1-D FFT runs on contiguous memory and the
//! plane is read row-segment by row-segment.
//!
//! Convention (unnormalised, as NumPy): forward `X(u, v) = sum_{x,y} x(x, y) e^{-2 pi j (ux/W +
//! vy/H)}`, inverse without the `1/(WH)` factor; [`fft2`] with `Direction::Inverse` followed by
//! a division by `W * H` undoes [`fft2`] forward.
//!
//! Real input ([`rfft2`], [`irfft2`]): the spectrum of a real plane is Hermitian,
//! `X(W - u, H - v) = conj X(u, v)`, so only the half `u = 0 ..= W/2` is kept (NumPy's `rfft2`
//! layout: `H` rows of [`half_width`]`(W) = W/2 + 1` values, row `v` holding frequency `v`).
//! A real-input transform costs about half a complex one.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use rayon::prelude::*;
use realfft::{ComplexToReal, FftError, RealFftPlanner, RealToComplex};
pub use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftDirection, FftPlanner};

use crate::kernels::disjoint::DisjointPtr;
use crate::kernels::fresh::Fresh;

/// Forward or inverse transform.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Direction {
    /// `e^{-2 pi j ...}`.
    Forward,
    /// `e^{+2 pi j ...}`, unnormalised.
    Inverse,
}

/// Most plans the cache holds before it starts afresh (each 2-D size needs up to four).
pub const MAX_PLANS: usize = 64;

/// Columns transformed together by the column pass of the 2-D transforms.
pub const COLUMN_BLOCK: usize = 16;

#[derive(Default)]
struct Plans {
    complex: HashMap<(usize, Direction), Arc<dyn Fft<f32>>>,
    forward_real: HashMap<usize, Arc<dyn RealToComplex<f32>>>,
    inverse_real: HashMap<usize, Arc<dyn ComplexToReal<f32>>>,
}

struct PlanCache {
    planner: FftPlanner<f32>,
    real_planner: RealFftPlanner<f32>,
    plans: Plans,
}

impl PlanCache {
    fn new() -> Self {
        Self {
            planner: FftPlanner::new(),
            real_planner: RealFftPlanner::new(),
            plans: Plans::default(),
        }
    }

    fn len(&self) -> usize {
        self.plans.complex.len() + self.plans.forward_real.len() + self.plans.inverse_real.len()
    }

    /// Drops everything (planners cache their own sub-plans) once the cache is full.
    fn make_room(&mut self) {
        if self.len() >= MAX_PLANS {
            *self = Self::new();
        }
    }
}

fn cache() -> std::sync::MutexGuard<'static, PlanCache> {
    static CACHE: OnceLock<Mutex<PlanCache>> = OnceLock::new();
    CACHE
        .get_or_init(|| Mutex::new(PlanCache::new()))
        .lock()
        .unwrap_or_else(|e| e.into_inner())
}

/// The cached plan for a 1-D complex transform of `len` points.
pub fn plan(len: usize, direction: Direction) -> Arc<dyn Fft<f32>> {
    let mut c = cache();
    if let Some(p) = c.plans.complex.get(&(len, direction)) {
        return p.clone();
    }
    c.make_room();
    let p = match direction {
        Direction::Forward => c.planner.plan_fft(len, FftDirection::Forward),
        Direction::Inverse => c.planner.plan_fft(len, FftDirection::Inverse),
    };
    c.plans.complex.insert((len, direction), p.clone());
    p
}

/// The cached plan for a 1-D real-to-complex transform of `len` real points.
pub fn plan_real_forward(len: usize) -> Arc<dyn RealToComplex<f32>> {
    let mut c = cache();
    if let Some(p) = c.plans.forward_real.get(&len) {
        return p.clone();
    }
    c.make_room();
    let p = c.real_planner.plan_fft_forward(len);
    c.plans.forward_real.insert(len, p.clone());
    p
}

/// The cached plan for a 1-D complex-to-real (inverse, unnormalised) transform of `len` points.
pub fn plan_real_inverse(len: usize) -> Arc<dyn ComplexToReal<f32>> {
    let mut c = cache();
    if let Some(p) = c.plans.inverse_real.get(&len) {
        return p.clone();
    }
    c.make_room();
    let p = c.real_planner.plan_fft_inverse(len);
    c.plans.inverse_real.insert(len, p.clone());
    p
}

/// How many plans the cache holds now (at most [`MAX_PLANS`]).
pub fn cached_plans() -> usize {
    cache().len()
}

/// The smallest `n >= len` whose only prime factors are 2, 3 and 5 (fast FFT sizes).
pub fn good_size(len: usize) -> usize {
    let mut n = len.max(1);
    loop {
        let mut m = n;
        for p in [2, 3, 5] {
            while m.is_multiple_of(p) {
                m /= p;
            }
        }
        if m == 1 {
            return n;
        }
        n += 1;
    }
}

/// Width `W / 2 + 1` of the half spectrum of a real plane `W` wide.
#[inline]
pub fn half_width(w: usize) -> usize {
    w / 2 + 1
}

/// Rows of a `len`-wide plane per rayon task: about 64 KiB of complex data.
fn row_batch(len: usize) -> usize {
    (8192 / len.max(1)).max(1)
}

/// Transforms every length-`len` row of `data` in place, rows in parallel.
fn rows(data: &mut [Complex32], len: usize, direction: Direction) {
    let fft = plan(len, direction);
    let scratch_len = fft.get_inplace_scratch_len();
    data.par_chunks_mut(len * row_batch(len)).for_each_init(
        || vec![Complex32::default(); scratch_len],
        |scratch, chunk| fft.process_with_scratch(chunk, scratch),
    );
}

/// Distance between the columns of a block in the column pass's scratch: the column length
/// plus 8 complex values (64 bytes), so that the columns of a block do not all fall on one cache
/// set, as a power-of-two stride (8 KiB for 1024 rows) would make them.
#[inline]
pub fn column_stride(h: usize) -> usize {
    h + 8
}

/// Gathers columns `x0 .. x0 + nb` of the `w`-wide row-major plane at `plane` (`h` rows) into
/// `buf`, column `i` at `buf[i * column_stride(h) ..][..h]`.
///
/// # Safety
/// Those columns of every row must be inside the plane and not written by anyone meanwhile.
#[inline(always)]
unsafe fn gather_block(
    plane: *const Complex32,
    w: usize,
    h: usize,
    x0: usize,
    nb: usize,
    buf: &mut [Complex32],
) {
    let stride = column_stride(h);
    for y in 0..h {
        // SAFETY: the caller's guarantee.
        let seg = unsafe { std::slice::from_raw_parts(plane.add(y * w + x0), nb) };
        for (i, &z) in seg.iter().enumerate() {
            buf[i * stride + y] = z;
        }
    }
}

/// Transforms columns `0 .. nb` of a block gathered by [`gather_block`].
#[inline(always)]
fn transform_block(
    fft: &dyn Fft<f32>,
    h: usize,
    nb: usize,
    buf: &mut [Complex32],
    scratch: &mut [Complex32],
) {
    let stride = column_stride(h);
    for i in 0..nb {
        fft.process_with_scratch(&mut buf[i * stride..i * stride + h], scratch);
    }
}

/// Transforms every column (length `h`) of a `w x h` row-major plane in place, blocks of
/// [`COLUMN_BLOCK`] columns in parallel.
fn columns(data: &mut [Complex32], w: usize, h: usize, direction: Direction) {
    if h <= 1 {
        return;
    }
    columns_visit(data, w, h, direction, || (), |_, _, _, _| {});
}

/// [`columns`], each block of transformed columns handed to `visit(state, x0, nb, buf)` before
/// it is written back: its column `i` (plane column `x0 + i`) is at `buf[i * column_stride(h)
/// ..][..h]`, and what `visit` leaves there is what the plane gets. `state` is made by `init`
/// once per rayon task, as `for_each_init` does. Columns of one row (`h == 1`) are visited
/// untransformed (the transform of one point is the identity).
pub fn columns_visit<S, I, V>(
    data: &mut [Complex32],
    w: usize,
    h: usize,
    direction: Direction,
    init: I,
    visit: V,
) where
    I: Fn() -> S + Sync + Send,
    V: Fn(&mut S, usize, usize, &mut [Complex32]) + Sync + Send,
{
    assert_eq!(data.len(), w * h);
    if w == 0 || h == 0 {
        return;
    }
    let fft = plan(h, direction);
    let scratch_len = fft.get_inplace_scratch_len();
    let stride = column_stride(h);
    // Each block touches only its own columns.
    let plane = DisjointPtr::new(data);
    let blocks = w.div_ceil(COLUMN_BLOCK);
    (0..blocks).into_par_iter().for_each_init(
        || {
            (
                vec![Complex32::default(); COLUMN_BLOCK * stride],
                vec![Complex32::default(); scratch_len],
                init(),
            )
        },
        |(buf, scratch, state), b| {
            let x0 = b * COLUMN_BLOCK;
            let nb = COLUMN_BLOCK.min(w - x0);
            // SAFETY: columns x0 .. x0 + nb of every row lie inside `data` and belong to this
            // block alone.
            unsafe { gather_block(plane.get(), w, h, x0, nb, buf) };
            if h > 1 {
                transform_block(&*fft, h, nb, buf, scratch);
            }
            visit(state, x0, nb, buf);
            for y in 0..h {
                // SAFETY: as above.
                let seg =
                    unsafe { std::slice::from_raw_parts_mut(plane.get().add(y * w + x0), nb) };
                for (i, z) in seg.iter_mut().enumerate() {
                    *z = buf[i * stride + y];
                }
            }
        },
    );
}

/// `dst[x * h + y] = src[y * w + x]`, in 32 x 32 tiles.
pub fn transpose(src: &[Complex32], w: usize, h: usize, dst: &mut [Complex32]) {
    const T: usize = 32;
    debug_assert_eq!(src.len(), w * h);
    debug_assert_eq!(dst.len(), w * h);
    for y0 in (0..h).step_by(T) {
        for x0 in (0..w).step_by(T) {
            for y in y0..(y0 + T).min(h) {
                for x in x0..(x0 + T).min(w) {
                    dst[x * h + y] = src[y * w + x];
                }
            }
        }
    }
}

/// In-place 2-D FFT of a `w x h` row-major complex plane.
pub fn fft2(data: &mut [Complex32], w: usize, h: usize, direction: Direction) {
    assert_eq!(data.len(), w * h, "fft2: buffer is not w x h");
    if w == 0 || h == 0 {
        return;
    }
    rows(data, w, direction);
    columns(data, w, h, direction);
}

/// Forward 2-D FFT of a real `w x h` plane: the half spectrum, `h` rows of
/// [`half_width`]`(w)` values, `out[v * (w/2 + 1) + u] = X(u, v)` for `u <= w / 2`
/// (unnormalised, as NumPy's `rfft2`).
pub fn rfft2(plane: &[f32], w: usize, h: usize) -> Vec<Complex32> {
    let mut out = rfft2_rows(plane, w, h);
    columns(&mut out, half_width(w), h, Direction::Forward);
    out
}

/// The row pass of [`rfft2`]: every row's real-input transform, `h` rows of
/// [`half_width`]`(w)` values (the columns not transformed yet; [`columns_visit`] does them).
/// The output is written once (not zeroed first): each row is transformed into a per-task row
/// and copied out.
pub fn rfft2_rows(plane: &[f32], w: usize, h: usize) -> Vec<Complex32> {
    assert_eq!(plane.len(), w * h, "rfft2: buffer is not w x h");
    let hw = half_width(w);
    if w == 0 || h == 0 {
        return vec![Complex32::default(); hw * h];
    }
    let fft = plan_real_forward(w);
    let batch = row_batch(w);
    let mut out = Fresh::<Complex32>::new(hw * h);
    out.par_chunks_mut(hw * batch)
        .zip(plane.par_chunks(w * batch))
        .for_each_init(
            || {
                (
                    vec![0.0f32; w],
                    vec![Complex32::default(); hw],
                    fft.make_scratch_vec(),
                )
            },
            |(row, spec, scratch), (dst, src)| {
                for (d, s) in dst.chunks_exact_mut(hw).zip(src.chunks_exact(w)) {
                    row.copy_from_slice(s);
                    fft.process_with_scratch(row, spec, scratch)
                        .expect("rfft2: buffer lengths match the plan");
                    for (o, &z) in d.iter_mut().zip(spec.iter()) {
                        o.write(z);
                    }
                }
            },
        );
    // SAFETY: the bands cover the buffer (`hw * batch` each, the plane `w * batch`, both with
    // `h` rows in all) and every row of `hw` values was written.
    unsafe { out.assume_init() }
}

/// Inverse of [`rfft2`], normalised by `1/(WH)`: the real `w x h` plane whose half spectrum is
/// `half` (consumed as scratch). `half` is read as the half of a Hermitian spectrum: the
/// imaginary parts the real transform cannot carry (those of columns 0 and, for even `w`,
/// `w / 2` after the column pass) are dropped, so for any spectrum `F` this returns the real
/// part of its inverse when given the half of `(F(k) + conj F(-k)) / 2`.
pub fn irfft2(mut half: Vec<Complex32>, w: usize, h: usize) -> Vec<f32> {
    let hw = half_width(w);
    assert_eq!(half.len(), hw * h, "irfft2: buffer is not (w/2 + 1) x h");
    if w == 0 || h == 0 {
        return vec![0.0f32; w * h];
    }
    columns(&mut half, hw, h, Direction::Inverse);
    irfft2_rows(half, w, h)
}

/// `irfft2(H rfft2(plane))` for the half `gain` of a Hermitian filter (`hw x h`, [`rfft2`]'s
/// layout, `hw = half_width(w)`), multiplying each sample `*z *= g` as a separate pass would:
/// the column pass transforms each block of columns forward, multiplies it and transforms it
/// back while it is in cache ([`columns_visit`]), so the half spectrum goes through memory
/// once less. The same values as `rfft2`, the product and [`irfft2`] (the same operations on
/// every column).
pub fn rfft2_filter<G>(plane: &[f32], w: usize, h: usize, gain: &[G]) -> Vec<f32>
where
    G: Copy + Sync,
    Complex32: std::ops::MulAssign<G>,
{
    let hw = half_width(w);
    assert_eq!(
        gain.len(),
        hw * h,
        "rfft2_filter: gain is not (w/2 + 1) x h"
    );
    let mut half = rfft2_rows(plane, w, h);
    if w == 0 || h == 0 {
        return vec![0.0f32; w * h];
    }
    let inverse = plan(h, Direction::Inverse);
    let scratch_len = inverse.get_inplace_scratch_len();
    let stride = column_stride(h);
    columns_visit(
        &mut half,
        hw,
        h,
        Direction::Forward,
        || vec![Complex32::default(); scratch_len],
        |scratch, x0, nb, buf| {
            for i in 0..nb {
                let col = &mut buf[i * stride..i * stride + h];
                for (y, z) in col.iter_mut().enumerate() {
                    *z *= gain[y * hw + x0 + i];
                }
                // One row: the transform of one point is the identity (as `columns`).
                if h > 1 {
                    inverse.process_with_scratch(col, scratch);
                }
            }
        },
    );
    irfft2_rows(half, w, h)
}

/// The row pass of [`irfft2`] (its columns already transformed back): every row's
/// complex-to-real transform, scaled by `1/(WH)`.
fn irfft2_rows(mut half: Vec<Complex32>, w: usize, h: usize) -> Vec<f32> {
    let hw = half_width(w);
    let fft = plan_real_inverse(w);
    let s = 1.0 / (w * h) as f32;
    let batch = row_batch(w);
    // Written once (not zeroed first): each row is transformed into a per-task row, then
    // scaled into the output.
    let mut out = Fresh::<f32>::new(w * h);
    out.par_chunks_mut(w * batch)
        .zip(half.par_chunks_mut(hw * batch))
        .for_each_init(
            || (vec![0.0f32; w], fft.make_scratch_vec()),
            |(row, scratch), (dst, src)| {
                for (d, s_row) in dst.chunks_exact_mut(w).zip(src.chunks_exact_mut(hw)) {
                    match fft.process_with_scratch(s_row, row, scratch) {
                        Ok(()) | Err(FftError::InputValues(..)) => {}
                        Err(e) => panic!("irfft2: {e}"),
                    }
                    for (o, &v) in d.iter_mut().zip(row.iter()) {
                        o.write(v * s);
                    }
                }
            },
        );
    // SAFETY: the bands cover the buffer (`w * batch` each, `h` rows in all) and every row of
    // `w` values was written.
    unsafe { out.assume_init() }
}

/// The full `w x h` spectrum from a half spectrum of [`rfft2`] (Hermitian symmetry).
pub fn expand_half(half: &[Complex32], w: usize, h: usize) -> Vec<Complex32> {
    let hw = half_width(w);
    assert_eq!(half.len(), hw * h);
    let mut out = vec![Complex32::default(); w * h];
    out.par_chunks_mut(w.max(1))
        .enumerate()
        .for_each(|(v, row)| {
            let nv = (h - v) % h;
            row[..hw.min(w)].copy_from_slice(&half[v * hw..v * hw + hw.min(w)]);
            for (u, z) in row.iter_mut().enumerate().skip(hw) {
                *z = half[nv * hw + (w - u)].conj();
            }
        });
    out
}

/// The half (columns `0 ..= w/2`) of the Hermitian part `(F(k) + conj F(-k)) / 2` of a full
/// `w x h` spectrum: what [`irfft2`] turns into `Re(IFFT(F)) / (WH)`.
pub fn hermitian_half(full: &[Complex32], w: usize, h: usize) -> Vec<Complex32> {
    assert_eq!(full.len(), w * h);
    let hw = half_width(w);
    let mut out = vec![Complex32::default(); hw * h];
    out.par_chunks_mut(hw).enumerate().for_each(|(v, row)| {
        let nv = (h - v) % h;
        for (u, z) in row.iter_mut().enumerate() {
            let nu = (w - u) % w;
            *z = (full[v * w + u] + full[nv * w + nu].conj()) * 0.5;
        }
    });
    out
}

/// Forward 2-D FFT of a real plane, full `w x h` spectrum (a real transform, then mirrored).
pub fn fft2_real(plane: &[f32], w: usize, h: usize) -> Vec<Complex32> {
    expand_half(&rfft2(plane, w, h), w, h)
}

/// Inverse 2-D FFT normalised by `1/(WH)`, keeping the real part (of any full spectrum).
pub fn ifft2_real(spectrum: Vec<Complex32>, w: usize, h: usize) -> Vec<f32> {
    irfft2(hermitian_half(&spectrum, w, h), w, h)
}

/// The O(N^2) DFT of a 2-D plane, straight from the definition, for tests.
pub fn naive_dft2(data: &[Complex32], w: usize, h: usize, direction: Direction) -> Vec<Complex32> {
    let sign = match direction {
        Direction::Forward => -1.0,
        Direction::Inverse => 1.0,
    };
    let mut out = vec![Complex32::default(); w * h];
    for v in 0..h {
        for u in 0..w {
            let mut acc = (0.0f64, 0.0f64);
            for y in 0..h {
                for x in 0..w {
                    let ang = sign
                        * 2.0
                        * std::f64::consts::PI
                        * ((u * x) as f64 / w as f64 + (v * y) as f64 / h as f64);
                    let z = data[y * w + x];
                    let (s, c) = ang.sin_cos();
                    acc.0 += f64::from(z.re) * c - f64::from(z.im) * s;
                    acc.1 += f64::from(z.re) * s + f64::from(z.im) * c;
                }
            }
            out[v * w + u] = Complex32::new(acc.0 as f32, acc.1 as f32);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::uniform;

    fn pseudo_random(n: usize, seed: u64) -> Vec<f32> {
        let mut u = uniform(seed);
        (0..n).map(|_| u() - 0.5).collect()
    }

    #[test]
    fn naive_dft_knows_a_delta_and_a_constant() {
        // DFT of a delta at the origin is all ones; of a constant, a spike at DC.
        let (w, h) = (3, 2);
        let mut delta = vec![Complex32::default(); w * h];
        delta[0] = Complex32::new(1.0, 0.0);
        for z in naive_dft2(&delta, w, h, Direction::Forward) {
            assert!((z.re - 1.0).abs() < 1e-6 && z.im.abs() < 1e-6);
        }
        let ones = vec![Complex32::new(1.0, 0.0); w * h];
        let f = naive_dft2(&ones, w, h, Direction::Forward);
        assert!((f[0].re - 6.0).abs() < 1e-5);
        assert!(f[1..].iter().all(|z| z.norm() < 1e-5));
    }

    #[test]
    fn fft2_matches_naive_on_odd_sizes() {
        for &(w, h) in &[(7, 5), (12, 9), (1, 4), (16, 1)] {
            let re = pseudo_random(w * h, (w * 31 + h) as u64);
            let data: Vec<Complex32> = re.iter().map(|&v| Complex32::new(v, -v * 0.5)).collect();
            let mut fast = data.clone();
            fft2(&mut fast, w, h, Direction::Forward);
            let slow = naive_dft2(&data, w, h, Direction::Forward);
            for (a, b) in fast.iter().zip(&slow) {
                assert!((a - b).norm() < 1e-4, "{w}x{h}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn rfft2_matches_naive_dft_on_odd_and_even_sizes() {
        // Wider than a column block too (40 > COLUMN_BLOCK's half width), odd and even both ways.
        for &(w, h) in &[
            (8, 6),
            (7, 5),
            (9, 4),
            (6, 11),
            (1, 3),
            (5, 1),
            (40, 3),
            (33, 18),
        ] {
            let x = pseudo_random(w * h, (w * 131 + h) as u64);
            let data: Vec<Complex32> = x.iter().map(|&v| Complex32::new(v, 0.0)).collect();
            let slow = naive_dft2(&data, w, h, Direction::Forward);
            let hw = half_width(w);
            let half = rfft2(&x, w, h);
            assert_eq!(half.len(), hw * h);
            for v in 0..h {
                for u in 0..hw {
                    let (a, b) = (half[v * hw + u], slow[v * w + u]);
                    assert!((a - b).norm() < 1e-4, "{w}x{h} ({u}, {v}): {a} vs {b}");
                }
            }
            for (a, b) in fft2_real(&x, w, h).iter().zip(&slow) {
                assert!((a - b).norm() < 1e-4, "{w}x{h} full: {a} vs {b}");
            }
            let back = irfft2(half, w, h);
            for (a, b) in x.iter().zip(&back) {
                assert!((a - b).abs() < 1e-5, "{w}x{h} round trip: {a} vs {b}");
            }
        }
    }

    #[test]
    fn the_fused_filter_equals_the_three_passes_bit_for_bit() {
        // rfft2, the product, irfft2 as separate passes, on odd and even sizes, one row, one
        // column and wider than a column block, with real and complex gains.
        for &(w, h) in &[
            (8, 6),
            (7, 5),
            (6, 11),
            (1, 3),
            (5, 1),
            (40, 3),
            (33, 18),
            (64, 64),
        ] {
            let x = pseudo_random(w * h, (w * 17 + h) as u64);
            let hw = half_width(w);
            let g = pseudo_random(hw * h, (w + 3 * h) as u64);
            let gc: Vec<Complex32> = g
                .iter()
                .zip(pseudo_random(hw * h, 9))
                .map(|(&a, b)| Complex32::new(a, b))
                .collect();
            let mut half = rfft2(&x, w, h);
            half.iter_mut().zip(&g).for_each(|(z, &k)| *z *= k);
            let want = irfft2(half, w, h);
            let got = rfft2_filter(&x, w, h, &g);
            assert!(
                want.iter()
                    .zip(&got)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{w}x{h} real gain"
            );
            let mut half = rfft2(&x, w, h);
            half.iter_mut().zip(&gc).for_each(|(z, &k)| *z *= k);
            let want = irfft2(half, w, h);
            let got = rfft2_filter(&x, w, h, &gc);
            assert!(
                want.iter()
                    .zip(&got)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{w}x{h} complex gain"
            );
        }
    }

    #[test]
    fn ifft2_real_is_the_real_part_of_the_inverse_of_any_spectrum() {
        // A non-Hermitian spectrum: the real part of the naive inverse, divided by W H.
        for &(w, h) in &[(6, 4), (5, 7)] {
            let re = pseudo_random(w * h, 3);
            let im = pseudo_random(w * h, 4);
            let f: Vec<Complex32> = re
                .iter()
                .zip(&im)
                .map(|(&a, &b)| Complex32::new(a, b))
                .collect();
            let slow = naive_dft2(&f, w, h, Direction::Inverse);
            let fast = ifft2_real(f, w, h);
            let n = (w * h) as f32;
            for (a, b) in fast.iter().zip(&slow) {
                assert!((a - b.re / n).abs() < 1e-5, "{w}x{h}: {a} vs {}", b.re / n);
            }
        }
    }

    #[test]
    fn the_plan_cache_stays_bounded() {
        for len in 2..(2 + 2 * MAX_PLANS) {
            let p = plan_real_forward(len);
            assert_eq!(p.len(), len);
            assert!(cached_plans() <= MAX_PLANS);
        }
        // Plans still work after the cache started afresh.
        let x = pseudo_random(12, 9);
        let back = irfft2(rfft2(&x, 4, 3), 4, 3);
        assert!(x.iter().zip(&back).all(|(a, b)| (a - b).abs() < 1e-5));
    }

    #[test]
    fn inverse_undoes_forward() {
        let (w, h) = (30, 17);
        let x = pseudo_random(w * h, 7);
        let back = ifft2_real(fft2_real(&x, w, h), w, h);
        for (a, b) in x.iter().zip(&back) {
            assert!((a - b).abs() < 1e-5);
        }
    }

    #[test]
    fn good_sizes_are_smooth() {
        assert_eq!(good_size(1), 1);
        assert_eq!(good_size(7), 8);
        assert_eq!(good_size(11), 12);
        assert_eq!(good_size(97), 100);
        assert_eq!(good_size(2048), 2048);
    }
}
