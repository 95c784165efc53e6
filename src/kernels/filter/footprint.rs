//! Footprints (structuring elements) for rank filters and morphology.
//!
//! A [`Footprint`] is a `w x h` boolean mask with an anchor (`cx`, `cy`): the output at pixel
//! `(x, y)` looks at every input pixel `(x + i - cx, y + j - cy)` with `mask[j * w + i]` set.
//! The usual shapes are centred (`cx = (w - 1) / 2`, `cy = (h - 1) / 2`), as OpenCV's default
//! anchor `(-1, -1)`.

use crate::kernels::KernelError;
use crate::kernels::range::Range;

/// The named footprint shapes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FootprintShape {
    /// Every offset of an `n x n` square.
    Square,
    /// The centre row and the centre column of an `n x n` square (OpenCV `MORPH_CROSS`).
    Cross,
    /// Every offset within radius `(n - 1) / 2` of the centre: `dx^2 + dy^2 <= r^2`
    /// (scikit-image `disk(r)`).
    Disk,
}

/// One horizontal run of set mask cells: row offset `dy`, first column offset `dx` (both
/// relative to the anchor) and length `len`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Run {
    /// Row offset from the anchor.
    pub dy: isize,
    /// Column offset of the run's first cell from the anchor.
    pub dx: isize,
    /// Number of consecutive set cells.
    pub len: usize,
}

/// A boolean structuring element with an anchor.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Footprint {
    w: usize,
    h: usize,
    mask: Vec<bool>,
    cx: usize,
    cy: usize,
}

/// Largest footprint side accepted.
pub const MAX_FOOTPRINT: usize = 255;
/// Accepted side of a named footprint (odd as well: a footprint is centred on its pixel).
pub const SIZE: Range = Range::int(1, MAX_FOOTPRINT as i64);

fn check_size(n: usize) -> Result<(), KernelError> {
    if n == 0 || n.is_multiple_of(2) || n > MAX_FOOTPRINT {
        return Err(KernelError::invalid(
            "size",
            format!("must be an odd integer in [1, {MAX_FOOTPRINT}], got {n}"),
        ));
    }
    Ok(())
}

impl Footprint {
    /// The footprint of `shape` with odd side `n` (in `[1, 255]`).
    pub fn new(shape: FootprintShape, n: usize) -> Result<Self, KernelError> {
        check_size(n)?;
        let r = (n / 2) as isize;
        let mask = (0..n * n)
            .map(|k| {
                let dx = (k % n) as isize - r;
                let dy = (k / n) as isize - r;
                match shape {
                    FootprintShape::Square => true,
                    FootprintShape::Cross => dx == 0 || dy == 0,
                    FootprintShape::Disk => dx * dx + dy * dy <= r * r,
                }
            })
            .collect();
        Ok(Self {
            w: n,
            h: n,
            mask,
            cx: n / 2,
            cy: n / 2,
        })
    }

    /// `n x n` square.
    pub fn square(n: usize) -> Result<Self, KernelError> {
        Self::new(FootprintShape::Square, n)
    }

    /// Cross of side `n`.
    pub fn cross(n: usize) -> Result<Self, KernelError> {
        Self::new(FootprintShape::Cross, n)
    }

    /// Disk of diameter `n` (radius `(n - 1) / 2`).
    pub fn disk(n: usize) -> Result<Self, KernelError> {
        Self::new(FootprintShape::Disk, n)
    }

    /// A `w x h` rectangle (any sides in `[1, 255]`), centred at `((w - 1) / 2, (h - 1) / 2)`.
    pub fn rect(w: usize, h: usize) -> Result<Self, KernelError> {
        Self::from_mask(w, h, vec![true; w * h], None)
    }

    /// A custom mask, row-major `w x h`; `anchor` `(cx, cy)` defaults to
    /// `((w - 1) / 2, (h - 1) / 2)`. At least one cell must be set.
    pub fn from_mask(
        w: usize,
        h: usize,
        mask: Vec<bool>,
        anchor: Option<(usize, usize)>,
    ) -> Result<Self, KernelError> {
        KernelError::check_range("footprint", w, 1, MAX_FOOTPRINT)?;
        KernelError::check_range("footprint", h, 1, MAX_FOOTPRINT)?;
        if mask.len() != w * h {
            return Err(KernelError::invalid(
                "footprint",
                format!(
                    "mask holds {} cells but {w} x {h} needs {}",
                    mask.len(),
                    w * h
                ),
            ));
        }
        if !mask.iter().any(|&b| b) {
            return Err(KernelError::invalid("footprint", "mask has no set cell"));
        }
        let (cx, cy) = anchor.unwrap_or(((w - 1) / 2, (h - 1) / 2));
        if cx >= w || cy >= h {
            return Err(KernelError::invalid(
                "anchor",
                format!("({cx}, {cy}) lies outside the {w} x {h} mask"),
            ));
        }
        Ok(Self { w, h, mask, cx, cy })
    }

    /// Mask width.
    pub fn width(&self) -> usize {
        self.w
    }
    /// Mask height.
    pub fn height(&self) -> usize {
        self.h
    }
    /// Anchor `(cx, cy)`.
    pub fn anchor(&self) -> (usize, usize) {
        (self.cx, self.cy)
    }
    /// Row-major mask.
    pub fn mask(&self) -> &[bool] {
        &self.mask
    }
    /// Whether cell `(i, j)` is set.
    pub fn get(&self, i: usize, j: usize) -> bool {
        self.mask[j * self.w + i]
    }
    /// Number of set cells.
    pub fn count(&self) -> usize {
        self.mask.iter().filter(|&&b| b).count()
    }
    /// Whether every cell is set (a rectangle: separable min/max).
    pub fn is_rect(&self) -> bool {
        self.mask.iter().all(|&b| b)
    }

    /// The same footprint reflected through its anchor (offset `d` becomes `-d`). Dilation by
    /// `B` is the maximum over the reflected `B`; opening/closing use both.
    pub fn reflected(&self) -> Self {
        let mut mask = vec![false; self.w * self.h];
        for j in 0..self.h {
            for i in 0..self.w {
                mask[(self.h - 1 - j) * self.w + (self.w - 1 - i)] = self.get(i, j);
            }
        }
        Self {
            w: self.w,
            h: self.h,
            mask,
            cx: self.w - 1 - self.cx,
            cy: self.h - 1 - self.cy,
        }
    }

    /// Offsets `(dx, dy)` of every set cell relative to the anchor, row by row.
    pub fn offsets(&self) -> Vec<(isize, isize)> {
        let mut v = Vec::with_capacity(self.count());
        for j in 0..self.h {
            for i in 0..self.w {
                if self.get(i, j) {
                    v.push((i as isize - self.cx as isize, j as isize - self.cy as isize));
                }
            }
        }
        v
    }

    /// The set cells as maximal horizontal runs, row by row.
    pub fn runs(&self) -> Vec<Run> {
        let mut runs = Vec::new();
        for j in 0..self.h {
            let mut i = 0;
            while i < self.w {
                if self.get(i, j) {
                    let start = i;
                    while i < self.w && self.get(i, j) {
                        i += 1;
                    }
                    runs.push(Run {
                        dy: j as isize - self.cy as isize,
                        dx: start as isize - self.cx as isize,
                        len: i - start,
                    });
                } else {
                    i += 1;
                }
            }
        }
        runs
    }

    /// Largest distances from the anchor to the mask's edges: `(left, right, top, bottom)`.
    pub fn reach(&self) -> (usize, usize, usize, usize) {
        (self.cx, self.w - 1 - self.cx, self.cy, self.h - 1 - self.cy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn disk_matches_skimage() {
        // skimage.morphology.disk(2)
        let d = Footprint::disk(5).unwrap();
        let expect = [
            0, 0, 1, 0, 0, //
            0, 1, 1, 1, 0, //
            1, 1, 1, 1, 1, //
            0, 1, 1, 1, 0, //
            0, 0, 1, 0, 0,
        ];
        let got: Vec<u8> = d.mask().iter().map(|&b| b as u8).collect();
        assert_eq!(got, expect);
        assert_eq!(Footprint::disk(7).unwrap().count(), 29);
    }

    #[test]
    fn runs_cover_the_mask() {
        for fp in [
            Footprint::disk(9).unwrap(),
            Footprint::cross(5).unwrap(),
            Footprint::from_mask(
                3,
                2,
                vec![true, false, true, true, true, false],
                Some((0, 1)),
            )
            .unwrap(),
        ] {
            let mut from_runs: Vec<(isize, isize)> = fp
                .runs()
                .iter()
                .flat_map(|r| (0..r.len as isize).map(move |k| (r.dx + k, r.dy)))
                .collect();
            from_runs.sort();
            let mut offs = fp.offsets();
            offs.sort();
            assert_eq!(from_runs, offs);
        }
    }

    #[test]
    fn bad_sizes_are_rejected() {
        assert!(Footprint::square(4).is_err());
        assert!(Footprint::square(0).is_err());
        assert!(Footprint::from_mask(2, 2, vec![false; 4], None).is_err());
        assert!(Footprint::from_mask(2, 2, vec![true; 3], None).is_err());
        assert!(Footprint::from_mask(2, 2, vec![true; 4], Some((2, 0))).is_err());
    }

    #[test]
    fn reflection_negates_offsets() {
        let fp = Footprint::from_mask(
            3,
            2,
            vec![true, false, false, true, true, false],
            Some((0, 0)),
        )
        .unwrap();
        let mut a: Vec<_> = fp.offsets().iter().map(|&(x, y)| (-x, -y)).collect();
        let mut b = fp.reflected().offsets();
        a.sort();
        b.sort();
        assert_eq!(a, b);
    }
}
