//! Cached FFT plans and 2-D transforms on `f32` planes.
//!
//! Plans are built once per (length, direction) by a process-wide [`rustfft::FftPlanner`] and
//! shared as `Arc<dyn Fft<f32>>` across threads, as RustFFT recommends. A 2-D transform is rows
//! then columns; columns are done by transposing in cache-sized tiles so every 1-D FFT runs on
//! contiguous memory.
//!
//! Convention (unnormalised, as NumPy): forward `X(u, v) = sum_{x,y} x(x, y) e^{-2 pi j (ux/W +
//! vy/H)}`, inverse without the `1/(WH)` factor; [`fft2`] with `Direction::Inverse` followed by
//! a division by `W * H` undoes [`fft2`] forward.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use rayon::prelude::*;
pub use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftDirection, FftPlanner};

/// Forward or inverse transform.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Direction {
    /// `e^{-2 pi j ...}`.
    Forward,
    /// `e^{+2 pi j ...}`, unnormalised.
    Inverse,
}

type PlanCache = Mutex<(
    FftPlanner<f32>,
    HashMap<(usize, Direction), Arc<dyn Fft<f32>>>,
)>;

fn cache() -> &'static PlanCache {
    static CACHE: OnceLock<PlanCache> = OnceLock::new();
    CACHE.get_or_init(|| Mutex::new((FftPlanner::new(), HashMap::new())))
}

/// The cached plan for a 1-D transform of `len` points.
pub fn plan(len: usize, direction: Direction) -> Arc<dyn Fft<f32>> {
    let mut guard = cache().lock().unwrap_or_else(|e| e.into_inner());
    let (planner, plans) = &mut *guard;
    plans
        .entry((len, direction))
        .or_insert_with(|| match direction {
            Direction::Forward => planner.plan_fft(len, FftDirection::Forward),
            Direction::Inverse => planner.plan_fft(len, FftDirection::Inverse),
        })
        .clone()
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

/// Transforms every length-`len` row of `data` in place, rows in parallel.
fn rows(data: &mut [Complex32], len: usize, direction: Direction) {
    let fft = plan(len, direction);
    let scratch_len = fft.get_inplace_scratch_len();
    // Batches of rows per task amortise the scratch allocation.
    let batch = (len * 64).max(len);
    data.par_chunks_mut(batch).for_each_init(
        || vec![Complex32::default(); scratch_len],
        |scratch, chunk| fft.process_with_scratch(chunk, scratch),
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
    let mut t = vec![Complex32::default(); w * h];
    transpose(data, w, h, &mut t);
    rows(&mut t, h, direction);
    transpose(&t, h, w, data);
}

/// Forward 2-D FFT of a real plane.
pub fn fft2_real(plane: &[f32], w: usize, h: usize) -> Vec<Complex32> {
    let mut data: Vec<Complex32> = plane.iter().map(|&v| Complex32::new(v, 0.0)).collect();
    fft2(&mut data, w, h, Direction::Forward);
    data
}

/// Inverse 2-D FFT normalised by `1/(WH)`, keeping the real part.
pub fn ifft2_real(mut spectrum: Vec<Complex32>, w: usize, h: usize) -> Vec<f32> {
    fft2(&mut spectrum, w, h, Direction::Inverse);
    let s = 1.0 / (w * h) as f32;
    spectrum.iter().map(|c| c.re * s).collect()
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
