//! Border handling: how samples outside the image are defined.
//!
//! For an image row of length `n` and an out-of-range index `i`:
//!
//! | padding | `i = -1, -2` | `i = n, n + 1` | peer |
//! |---|---|---|---|
//! | `zero` | 0 | 0 | SciPy `fill`, value 0 |
//! | `constant` | value | value | OpenCV `BORDER_CONSTANT` |
//! | `replicate` | `x[0]`, `x[0]` | `x[n-1]`, `x[n-1]` | OpenCV `BORDER_REPLICATE` |
//! | `circular` | `x[n-1]`, `x[n-2]` | `x[0]`, `x[1]` | SciPy `wrap`, OpenCV `BORDER_WRAP` |
//! | `reflect` | `x[1]`, `x[2]` | `x[n-2]`, `x[n-3]` | OpenCV `BORDER_REFLECT_101` |
//! | `symmetric` | `x[0]`, `x[1]` | `x[n-1]`, `x[n-2]` | SciPy `symm`, OpenCV `BORDER_REFLECT` |
//!
//! Indices far outside the image (kernels larger than the image) keep folding, so every mode
//! is defined for any offset.

/// How to extend an image beyond its borders.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum Padding {
    /// Zeros outside.
    #[default]
    Zero,
    /// The given value outside.
    Constant(f32),
    /// The nearest edge sample.
    Replicate,
    /// Periodic wrap-around.
    Circular,
    /// Mirror about the edge sample, not repeating it (`dcb|abcd|cba`).
    Reflect,
    /// Mirror about the edge, repeating the edge sample (`cba|abcd|dcb`).
    Symmetric,
}

/// Where index `i` of a length-`n` axis reads from: `Some(j)` with `j < n`, or `None` when the
/// padding supplies a constant there (see [`Padding::constant`]). `n` must be at least 1.
#[inline]
pub fn source_index(i: isize, n: usize, padding: Padding) -> Option<usize> {
    let ni = n as isize;
    if (0..ni).contains(&i) {
        return Some(i as usize);
    }
    match padding {
        Padding::Zero | Padding::Constant(_) => None,
        Padding::Replicate => Some(i.clamp(0, ni - 1) as usize),
        Padding::Circular => Some(i.rem_euclid(ni) as usize),
        Padding::Reflect => {
            if n == 1 {
                return Some(0);
            }
            let period = 2 * (ni - 1);
            let m = i.rem_euclid(period);
            Some(if m < ni { m } else { period - m } as usize)
        }
        Padding::Symmetric => {
            let period = 2 * ni;
            let m = i.rem_euclid(period);
            Some(if m < ni { m } else { period - 1 - m } as usize)
        }
    }
}

impl Padding {
    /// The value used where [`source_index`] returns `None`.
    #[inline]
    pub fn constant(self) -> f32 {
        match self {
            Padding::Constant(v) => v,
            _ => 0.0,
        }
    }

    /// The 8-bit level `k` of the value outside the image (`k / 255`; 0 for `zero` and for the
    /// paddings that copy image samples), or `None` when a `constant` is not such a level.
    pub fn constant_u8(self) -> Option<u8> {
        match self {
            Padding::Constant(v) => {
                let k = (v * 255.0).round();
                ((0.0..=255.0).contains(&k) && (v * 255.0 - k).abs() <= 1e-4).then_some(k as u8)
            }
            _ => Some(0),
        }
    }

    /// Whether [`Padding::constant_u8`] has a level: an 8-bit kernel can apply this padding.
    pub fn constant_is_8bit(self) -> bool {
        self.constant_u8().is_some()
    }

    /// Sample `i` of `row` under this padding.
    #[inline]
    pub fn sample(self, row: &[f32], i: isize) -> f32 {
        match source_index(i, row.len(), self) {
            Some(j) => row[j],
            None => self.constant(),
        }
    }

    /// Copies `src` into `dst[pad..pad + src.len()]` and fills `pad` samples on each side
    /// (`dst.len()` must be `src.len() + 2 * pad`). The hot loops of separable filters run over
    /// such padded rows without any branch.
    pub fn extend_row(self, src: &[f32], pad: usize, dst: &mut [f32]) {
        debug_assert_eq!(dst.len(), src.len() + 2 * pad);
        dst[pad..pad + src.len()].copy_from_slice(src);
        for k in 0..pad {
            let left = k as isize - pad as isize;
            dst[k] = self.sample(src, left);
            let right = (src.len() + k) as isize;
            dst[pad + src.len() + k] = self.sample(src, right);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ext(p: Padding) -> Vec<f32> {
        let row = [1.0, 2.0, 3.0, 4.0];
        let mut out = vec![0.0; 4 + 6];
        p.extend_row(&row, 3, &mut out);
        out
    }

    #[test]
    fn modes_match_their_definitions() {
        assert_eq!(ext(Padding::Zero), [0., 0., 0., 1., 2., 3., 4., 0., 0., 0.]);
        assert_eq!(
            ext(Padding::Constant(9.)),
            [9., 9., 9., 1., 2., 3., 4., 9., 9., 9.]
        );
        assert_eq!(
            ext(Padding::Replicate),
            [1., 1., 1., 1., 2., 3., 4., 4., 4., 4.]
        );
        assert_eq!(
            ext(Padding::Circular),
            [2., 3., 4., 1., 2., 3., 4., 1., 2., 3.]
        );
        assert_eq!(
            ext(Padding::Reflect),
            [4., 3., 2., 1., 2., 3., 4., 3., 2., 1.]
        );
        assert_eq!(
            ext(Padding::Symmetric),
            [3., 2., 1., 1., 2., 3., 4., 4., 3., 2.]
        );
    }

    #[test]
    fn far_offsets_keep_folding() {
        // Length 2, reflect: period 2: ... a b a b a b ...
        let row = [5.0, 7.0];
        let got: Vec<f32> = (-4..6).map(|i| Padding::Reflect.sample(&row, i)).collect();
        assert_eq!(got, [5., 7., 5., 7., 5., 7., 5., 7., 5., 7.]);
        // Symmetric on length 1 repeats the sample.
        assert_eq!(Padding::Symmetric.sample(&[3.0], -5), 3.0);
        assert_eq!(Padding::Reflect.sample(&[3.0], 7), 3.0);
    }
}
