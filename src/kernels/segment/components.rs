//! Connected components and flood fill.
//!
//! [`connected_components`] labels the non-zero pixels of a mask: two foreground pixels are
//! connected when they are 4-neighbours (`Four`) or 8-neighbours (`Eight`). The background is
//! label 0 and components are `1..=count`, numbered as OpenCV's `cv2.connectedComponents`
//! (its default algorithms) numbers them, which the committed fixture checks pixel for pixel:
//! - 4 neighbours (OpenCV's SAUF, pixel by pixel): in raster order of each component's first
//!   pixel;
//! - 8 neighbours (OpenCV's block-based Spaghetti / BBDT, which scans 2 x 2 blocks): in raster
//!   order of each component's first 2 x 2 block, blocks `(x / 2, y / 2)` taken row of blocks
//!   by row of blocks (all pixels of a 2 x 2 block are 8-neighbours, so a block holds at most
//!   one component).
//!
//! The method is run-based: the foreground runs of every row (found in parallel), a union-find
//! of the runs that touch across consecutive rows, then the labels painted run by run.
//! [`ComponentStats`] are `cv2.connectedComponentsWithStats`' area and bounding box plus the
//! centroid (the mean `(x, y)` of the pixels).
//!
//! [`flood_fill`] is `cv2.floodFill` without writing into the image: the region is every pixel
//! reachable from the seed through neighbours `p -> q` with, in every channel,
//! `ref - lower <= I(q) <= ref + upper`, where `ref` is `I(seed)` for a fixed range and `I(p)`
//! (the neighbour already in the region) for a floating range.

use std::mem::MaybeUninit;

use rayon::prelude::*;

use crate::kernels::cpu;
use crate::kernels::fresh::Fresh;

use crate::kernels::image8::Image8;
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};

/// Pixel neighbourhoods.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Connectivity {
    /// Left, right, up, down.
    Four,
    /// Also the diagonals.
    Eight,
}

/// Area, bounding box and centroid of one component.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComponentStats {
    /// Pixels.
    pub area: u64,
    /// Leftmost column.
    pub left: usize,
    /// Top row.
    pub top: usize,
    /// Columns spanned (`right - left + 1`).
    pub width: usize,
    /// Rows spanned.
    pub height: usize,
    /// Mean `(x, y)` of the pixels.
    pub centroid: [f64; 2],
}

/// The result of [`connected_components`].
#[derive(Debug, Clone, PartialEq)]
pub struct Components {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// 0 for background, `1..=count` for the components, row-major: 16-bit when `count`
    /// fits (65535 or fewer), else 32-bit.
    pub labels: Labels,
    /// Number of components (the background not counted).
    pub count: usize,
    /// Statistics of components `1..=count` (`stats[k - 1]` is label `k`).
    pub stats: Vec<ComponentStats>,
}

/// A label image, 16-bit when its largest label fits, else 32-bit.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Labels {
    /// Labels up to 65535.
    U16(Vec<u16>),
    /// Any labels.
    U32(Vec<u32>),
}

impl Labels {
    /// The labels as 32-bit values.
    pub fn to_u32(&self) -> Vec<u32> {
        match self {
            Labels::U16(l) => l.iter().map(|&v| u32::from(v)).collect(),
            Labels::U32(l) => l.clone(),
        }
    }
}

/// A horizontal run of foreground pixels `[x0, x1)` on row `y`.
#[derive(Debug, Clone, Copy)]
struct Run {
    y: u32,
    x0: u32,
    x1: u32,
}

/// The root of run `i`, with path halving. `parent` holds runs `offset..` (entries are run
/// indices, not slice positions), so the two halves of the image can be unioned apart.
fn find(parent: &mut [u32], offset: u32, mut i: u32) -> u32 {
    let at = |i: u32| (i - offset) as usize;
    while parent[at(i)] != i {
        let p = parent[at(i)];
        parent[at(i)] = parent[at(p)];
        i = p;
    }
    i
}

fn union(parent: &mut [u32], offset: u32, a: u32, b: u32) {
    let (ra, rb) = (find(parent, offset, a), find(parent, offset, b));
    // The smaller index is the root: runs are in raster order, so a root is its set's first run.
    match ra.cmp(&rb) {
        std::cmp::Ordering::Less => parent[(rb - offset) as usize] = ra,
        std::cmp::Ordering::Greater => parent[(ra - offset) as usize] = rb,
        std::cmp::Ordering::Equal => {}
    }
}

/// Labels the connected components of the non-zero pixels of `mask` (`width * height` bytes,
/// row-major); see the module documentation for the numbering.
pub fn connected_components(
    mask: &[u8],
    width: usize,
    height: usize,
    connectivity: Connectivity,
    stop: Stop<'_>,
) -> Result<Components, KernelError> {
    connected_components_above(mask, width, height, 1, connectivity, stop)
}

/// [`connected_components`] of the pixels of `bytes` at or above level `first` (1 or more):
/// the components of the mask `bytes[i] >= first`, without making the mask (`first` 1 is
/// [`connected_components`] itself; [`threshold_level8`] gives the level of a threshold).
pub fn connected_components_above(
    mask: &[u8],
    width: usize,
    height: usize,
    first: u8,
    connectivity: Connectivity,
    stop: Stop<'_>,
) -> Result<Components, KernelError> {
    components_on(mask, width, height, first, connectivity, stop, cpu::isa())
}

/// [`connected_components_above`] with the runs found by code compiled for `tier` (tests run
/// every tier).
pub(crate) fn components_on(
    mask: &[u8],
    width: usize,
    height: usize,
    first: u8,
    connectivity: Connectivity,
    stop: Stop<'_>,
    tier: cpu::Isa,
) -> Result<Components, KernelError> {
    let first = first.max(1);
    if mask.len() != width * height {
        return Err(KernelError::invalid(
            "image",
            format!(
                "holds {} pixels, {width} x {height} needs {}",
                mask.len(),
                width * height
            ),
        ));
    }
    if width == 0 || height == 0 {
        return Ok(Components {
            width,
            height,
            labels: Labels::U16(Vec::new()),
            count: 0,
            stats: Vec::new(),
        });
    }
    if width >= u32::MAX as usize || height >= u32::MAX as usize {
        return Err(KernelError::invalid("image", "is too large"));
    }
    // 1. Runs of each row and the unions of the runs touching across the rows of each band,
    //    bands of rows in parallel (band-local run indices; `union` makes every set's root its
    //    smallest run, so the local sets and roots do not depend on the split).
    let slack = u32::from(connectivity == Connectivity::Eight);
    let band = height
        .div_ceil(rayon::current_num_threads().max(1) * 4)
        .max(1);
    let bands: Vec<BandRuns> = mask
        .par_chunks(width * band)
        .enumerate()
        .map(|(b, rows)| {
            let (mut starts, runs) = tier.run(
                #[inline(always)]
                || {
                    let mut starts = Vec::with_capacity(rows.len() / width + 1);
                    let mut runs = Vec::new();
                    for (k, row) in rows.chunks_exact(width).enumerate() {
                        starts.push(runs.len());
                        row_runs(row, (b * band + k) as u32, first, &mut runs);
                    }
                    (starts, runs)
                },
            );
            if runs.len() >= u32::MAX as usize {
                return Err(KernelError::invalid("image", "has too many runs"));
            }
            let n = starts.len();
            starts.push(runs.len());
            let mut parent: Vec<u32> = (0..runs.len() as u32).collect();
            union_rows(&mut parent, 0, &runs, &starts, 1..n, slack, stop)?;
            // Each run to its local root: parents only point to smaller runs.
            for i in 0..parent.len() {
                let p = parent[i] as usize;
                parent[i] = parent[p];
            }
            starts.pop();
            Ok(BandRuns {
                starts,
                runs,
                parent,
            })
        })
        .collect::<Result<_, _>>()?;
    stop.check()?;
    let mut row_start = Vec::with_capacity(height + 1);
    let mut offsets = Vec::with_capacity(bands.len());
    let mut total = 0;
    for b in &bands {
        offsets.push(total);
        row_start.extend(b.starts.iter().map(|s| s + total));
        total += b.runs.len();
    }
    row_start.push(total);
    if total >= u32::MAX as usize {
        return Err(KernelError::invalid("image", "has too many runs"));
    }
    // The bands' runs and parents (made global) copied into one vector each, band by band in
    // parallel.
    let mut all = Fresh::<Run>::new(total);
    let mut all_parent = Fresh::<u32>::new(total);
    {
        let mut parts = Vec::with_capacity(bands.len());
        let (mut rest, mut rest_p) = (all.slots(), all_parent.slots());
        for b in &bands {
            let (part, tail) = rest.split_at_mut(b.runs.len());
            let (part_p, tail_p) = rest_p.split_at_mut(b.runs.len());
            parts.push((part, part_p));
            (rest, rest_p) = (tail, tail_p);
        }
        parts
            .into_par_iter()
            .zip(&bands)
            .zip(&offsets)
            .for_each(|(((part, part_p), b), &off)| {
                for (o, &run) in part.iter_mut().zip(&b.runs) {
                    o.write(run);
                }
                let off = off as u32;
                for (o, &p) in part_p.iter_mut().zip(&b.parent) {
                    o.write(p + off);
                }
            });
    }
    drop(bands);
    // SAFETY: the parts cover `all` and `all_parent` (their lengths sum to `total`) and each
    // was written whole.
    let (runs, mut parent) = unsafe { (all.assume_init(), all_parent.assume_init()) };
    // 2. The unions across the seams between bands (the first row of each band with the last
    //    of the one before). Every set's root is still its smallest run.
    for y in (band..height).step_by(band) {
        union_rows(&mut parent, 0, &runs, &row_start, y..y + 1, slack, stop)?;
    }
    // 3. Each run's root: parents only point to smaller runs, so one forward pass resolves all.
    let mut root_of = parent;
    for i in 0..root_of.len() {
        let p = root_of[i] as usize;
        root_of[i] = root_of[p];
    }
    // 4. Number the sets in the order of their first run (4) or first 2 x 2 block (8), chunks
    //    of block rows in parallel: a set is first met in the block row of its top row, which
    //    holds its root, so each chunk numbers the sets whose roots it holds (its own range of
    //    runs), from 1, and then adds the count of the chunks before it.
    let block_rows = height.div_ceil(2);
    let per = block_rows
        .div_ceil(rayon::current_num_threads().max(1) * 4)
        .max(1);
    let mut label_of_root = vec![0u32; runs.len()];
    let counts: Vec<u32> = {
        let mut parts = Vec::new();
        let mut rest = label_of_root.as_mut_slice();
        for k0 in (0..block_rows).step_by(per) {
            let (y0, y1) = (2 * k0, (2 * (k0 + per)).min(height));
            let (part, tail) = rest.split_at_mut(row_start[y1] - row_start[y0]);
            parts.push((y0, y1, part));
            rest = tail;
        }
        let (runs, row_start, root_of) = (&runs, &row_start, &root_of);
        parts
            .into_par_iter()
            .map(|(y0, y1, part)| {
                let lo = row_start[y0];
                let mut count = 0u32;
                let mut visit = |i: usize| {
                    let r = root_of[i] as usize;
                    if r >= lo && part[r - lo] == 0 {
                        count += 1;
                        part[r - lo] = count;
                    }
                };
                match connectivity {
                    Connectivity::Four => (lo..row_start[y1]).for_each(&mut visit),
                    Connectivity::Eight => {
                        // Block row k holds pixel rows 2k and 2k + 1; their runs, merged by
                        // x0 / 2, come in block order (runs starting in one block are
                        // 8-connected: one set).
                        for y in (y0..y1).step_by(2) {
                            let (mut i, ie) = (row_start[y], row_start[y + 1]);
                            let (mut j, je) = if y + 1 < height {
                                (row_start[y + 1], row_start[y + 2])
                            } else {
                                (ie, ie)
                            };
                            while i < ie || j < je {
                                if j == je || (i < ie && runs[i].x0 >> 1 <= runs[j].x0 >> 1) {
                                    visit(i);
                                    i += 1;
                                } else {
                                    visit(j);
                                    j += 1;
                                }
                            }
                        }
                    }
                }
                count
            })
            .collect()
    };
    let mut count = 0u32;
    let mut firsts = Vec::with_capacity(counts.len());
    for c in &counts {
        firsts.push(count);
        count += c;
    }
    {
        let mut parts = Vec::new();
        let mut rest = label_of_root.as_mut_slice();
        for (c, k0) in (0..block_rows).step_by(per).enumerate() {
            let (y0, y1) = (2 * k0, (2 * (k0 + per)).min(height));
            let (part, tail) = rest.split_at_mut(row_start[y1] - row_start[y0]);
            if firsts[c] > 0 {
                parts.push((firsts[c], part));
            }
            rest = tail;
        }
        parts.into_par_iter().for_each(|(first, part)| {
            for l in part {
                *l += first * u32::from(*l != 0);
            }
        });
    }
    stop.check()?;
    // 5. Paint and statistics, chunks of rows in parallel, every pixel written once; the
    //    labels are 16-bit when the count fits.
    let count = count as usize;
    let label = |i: usize| label_of_root[root_of[i] as usize];
    let paint = Paint {
        width,
        height,
        runs: &runs,
        row_start: &row_start,
        count,
        tier,
    };
    let (labels, acc) = if count <= usize::from(u16::MAX) {
        let (l, a) = paint.run(|i| label(i) as u16);
        (Labels::U16(l), a)
    } else {
        let (l, a) = paint.run(label);
        (Labels::U32(l), a)
    };
    let stats = acc
        .into_iter()
        .map(|a| ComponentStats {
            area: a.area,
            left: a.left as usize,
            top: a.top as usize,
            width: (a.right - a.left + 1) as usize,
            height: (a.bottom - a.top + 1) as usize,
            centroid: [a.sx / a.area as f64, a.sy / a.area as f64],
        })
        .collect();
    Ok(Components {
        width,
        height,
        labels,
        count,
        stats,
    })
}

/// One band's runs (band-local indices), the index of each row's first run, and each run's
/// root among the band's runs.
struct BandRuns {
    starts: Vec<usize>,
    runs: Vec<Run>,
    parent: Vec<u32>,
}

/// Area, bounding box and centroid sums of one component (see [`ComponentStats`]).
#[derive(Debug, Clone, Copy)]
struct Acc {
    area: u64,
    left: u32,
    top: u32,
    right: u32,
    bottom: u32,
    sx: f64,
    sy: f64,
}

impl Acc {
    const EMPTY: Acc = Acc {
        area: 0,
        left: u32::MAX,
        top: u32::MAX,
        right: 0,
        bottom: 0,
        sx: 0.0,
        sy: 0.0,
    };

    #[inline(always)]
    fn add(&mut self, r: Run) {
        let n = r.x1 - r.x0;
        self.area += u64::from(n);
        self.left = self.left.min(r.x0);
        self.top = self.top.min(r.y);
        self.right = self.right.max(r.x1 - 1);
        self.bottom = self.bottom.max(r.y);
        self.sx += (f64::from(r.x0) + f64::from(r.x1 - 1)) * f64::from(n) / 2.0;
        self.sy += f64::from(r.y) * f64::from(n);
    }

    /// The sums are exact (integers and halves far below 2^53), so their order does not matter.
    fn merge(&mut self, b: &Acc) {
        self.area += b.area;
        self.left = self.left.min(b.left);
        self.top = self.top.min(b.top);
        self.right = self.right.max(b.right);
        self.bottom = self.bottom.max(b.bottom);
        self.sx += b.sx;
        self.sy += b.sy;
    }
}

/// The paint and statistics pass of [`components_on`].
struct Paint<'a> {
    width: usize,
    height: usize,
    runs: &'a [Run],
    row_start: &'a [usize],
    count: usize,
    tier: cpu::Isa,
}

impl Paint<'_> {
    /// The label image (`label(i)` on the pixels of run `i`, 0 elsewhere) and the sums of each
    /// label `1..=count`, chunks of rows of about equal work (pixels / 16 + runs) in parallel,
    /// one chunk a thread.
    fn run<T: Copy + Default + Into<u32> + Send + Sync>(
        &self,
        label: impl Fn(usize) -> T + Sync,
    ) -> (Vec<T>, Vec<Acc>) {
        let (w, h, rs) = (self.width, self.height, self.row_start);
        let cost = |y: usize| y * w / 16 + rs[y];
        let parts = rayon::current_num_threads().clamp(1, h);
        let mut bounds = vec![0];
        let mut y = 0;
        for k in 1..parts {
            let goal = cost(h) * k / parts;
            while y < h && cost(y) < goal {
                y += 1;
            }
            if y > *bounds.last().unwrap() && y < h {
                bounds.push(y);
            }
        }
        bounds.push(h);
        let mut labels = Fresh::<T>::new(w * h);
        let mut chunks = Vec::with_capacity(bounds.len());
        let mut rest = labels.slots();
        for b in bounds.windows(2) {
            let (part, tail) = rest.split_at_mut((b[1] - b[0]) * w);
            chunks.push((b[0], part));
            rest = tail;
        }
        let tier = self.tier;
        let accs: Vec<Vec<Acc>> = chunks
            .into_par_iter()
            .map(|(y0, part)| {
                let mut acc = vec![Acc::EMPTY; self.count];
                tier.run(
                    #[inline(always)]
                    || {
                        for (k, row) in part.chunks_exact_mut(w).enumerate() {
                            let y = y0 + k;
                            let (first, end) = (rs[y], rs[y + 1]);
                            paint_row(row, &self.runs[first..end], |k| {
                                let l = label(first + k);
                                acc[l.into() as usize - 1].add(self.runs[first + k]);
                                l
                            });
                        }
                    },
                );
                acc
            })
            .collect();
        // SAFETY: the chunks cover the image and `paint_row` writes every pixel of its row.
        let labels = unsafe { labels.assume_init() };
        let mut accs = accs.into_iter();
        let mut acc = accs.next().unwrap_or_default();
        for other in accs {
            for (a, b) in acc.iter_mut().zip(&other) {
                a.merge(b);
            }
        }
        (labels, acc)
    }
}

/// Writes `row` whole: `label(k)` on the pixels of `runs[k]` (in order, disjoint), 0
/// elsewhere. Spans are written 16 pixels a store, which may run past a span's end into the
/// next span (then written over by it, in order), never past the row.
#[inline(always)]
fn paint_row<T: Copy + Default>(
    row: &mut [MaybeUninit<T>],
    runs: &[Run],
    mut label: impl FnMut(usize) -> T,
) {
    const L: usize = 16;
    let n = row.len();
    let mut fill = |a: usize, b: usize, v: T| {
        let mut x = a;
        while x < b {
            if x + L <= n {
                row[x..x + L].copy_from_slice(&[MaybeUninit::new(v); L]);
                x += L;
            } else {
                row[x] = MaybeUninit::new(v);
                x += 1;
            }
        }
    };
    let mut x = 0;
    for (k, r) in runs.iter().enumerate() {
        let (x0, x1) = (r.x0 as usize, r.x1 as usize);
        fill(x, x0, T::default());
        fill(x0, x1, label(k));
        x = x1;
    }
    fill(x, n, T::default());
}

/// Appends the foreground runs of `row` (row `y`; foreground: bytes `>= first`) to `out`. The bytes are read 64 at a time
/// into a bit mask of the non-zero ones, and the runs are read off its bit transitions, so the
/// cost is per run, not per pixel.
#[inline(always)]
fn row_runs(row: &[u8], y: u32, first: u8, out: &mut Vec<Run>) {
    let mut open: Option<u32> = None;
    for (c, chunk) in row.chunks(64).enumerate() {
        let base = (c * 64) as u32;
        let n = chunk.len() as u32;
        let mut bits = 0u64;
        if let Ok(full) = <&[u8; 64]>::try_from(chunk) {
            // A fixed length, so the compares become one vector compare to a bit mask.
            for (i, &b) in full.iter().enumerate() {
                bits |= u64::from(b >= first) << i;
            }
        } else {
            for (i, &b) in chunk.iter().enumerate() {
                bits |= u64::from(b >= first) << i;
            }
        }
        // Bits at and above `n` are 0 in `bits`, so a run open at the chunk's end of a short
        // (last) chunk ends at `n`.
        let mut x = 0u32;
        loop {
            match open {
                Some(start) => {
                    let rest = (!bits).checked_shr(x).unwrap_or(0);
                    if rest == 0 {
                        break;
                    }
                    let e = x + rest.trailing_zeros();
                    out.push(Run {
                        y,
                        x0: start,
                        x1: base + e,
                    });
                    open = None;
                    x = e;
                }
                None => {
                    let rest = bits.checked_shr(x).unwrap_or(0);
                    if rest == 0 {
                        break;
                    }
                    let s = x + rest.trailing_zeros();
                    open = Some(base + s);
                    x = s;
                }
            }
            if x >= n {
                break;
            }
        }
    }
    if let Some(start) = open {
        out.push(Run {
            y,
            x0: start,
            x1: row.len() as u32,
        });
    }
}

/// Unions the runs touching across rows `y - 1` and `y` for `y` in `rows`: `[a0, a1)` and
/// `[b0, b1)` touch when they overlap (4 neighbours) or overlap after widening by one column
/// (`slack` 1: 8 neighbours). `parent` holds the runs from index `offset` on.
fn union_rows(
    parent: &mut [u32],
    offset: usize,
    runs: &[Run],
    row_start: &[usize],
    rows: std::ops::Range<usize>,
    slack: u32,
    stop: Stop<'_>,
) -> Result<(), KernelError> {
    let o = offset as u32;
    for y in rows {
        let (mut i, ie) = (row_start[y - 1], row_start[y]);
        let (mut j, je) = (row_start[y], row_start[y + 1]);
        while i < ie && j < je {
            let (a, b) = (runs[i], runs[j]);
            if a.x0 < b.x1 + slack && b.x0 < a.x1 + slack {
                union(parent, o, i as u32, j as u32);
            }
            // Advance the run that ends first.
            if a.x1 < b.x1 {
                i += 1;
            } else {
                j += 1;
            }
        }
        if y % 256 == 0 {
            stop.check()?;
        }
    }
    Ok(())
}

/// The foreground mask [`connected_components`] labels: 1 where a pixel's value (the mean of
/// its first three channels, in `f32` as summed left to right) is above `threshold`, else 0.
pub fn threshold_mask(img: &Image, threshold: f32) -> Vec<u8> {
    let c = img.channels();
    let k = c.min(3);
    let mut out = vec![0u8; img.pixels()];
    out.par_chunks_mut(1 << 14)
        .zip(img.data().par_chunks(c << 14))
        .for_each(|(o, px)| {
            for (m, p) in o.iter_mut().zip(px.chunks_exact(c)) {
                *m = u8::from(p[..k].iter().sum::<f32>() / k as f32 > threshold);
            }
        });
    out
}

/// The first level `k` of a one-channel 8-bit image with `k / 255 > threshold` (in `f32`), 256
/// when none: [`threshold_mask8`] of such an image is `byte >= threshold_level8(threshold)`.
pub fn threshold_level8(threshold: f32) -> u16 {
    (0..256u16)
        .find(|&v| f32::from(v) / 255.0 > threshold)
        .unwrap_or(256)
}

/// [`threshold_mask`] of an 8-bit image, equal to that of its `f32` image (bytes `k / 255`).
pub fn threshold_mask8(img: &Image8, threshold: f32) -> Vec<u8> {
    let c = img.channels();
    let k = c.min(3);
    let unit: [f32; 256] = std::array::from_fn(|v| v as f32 / 255.0);
    // One channel: `k / 255 > threshold` grows with `k`, so it is `k >= first`, the first
    // level that passes (256: none), a comparison that vectorises.
    let first = threshold_level8(threshold);
    let mut out = vec![0u8; img.width() * img.height()];
    out.par_chunks_mut(1 << 14)
        .zip(img.data().par_chunks(c << 14))
        .for_each(|(o, px)| {
            if c == 1 {
                for (m, &b) in o.iter_mut().zip(px) {
                    *m = u8::from(u16::from(b) >= first);
                }
            } else {
                for (m, p) in o.iter_mut().zip(px.chunks_exact(c)) {
                    let sum = p[..k].iter().map(|&b| unit[usize::from(b)]).sum::<f32>();
                    *m = u8::from(sum / k as f32 > threshold);
                }
            }
        });
    out
}

/// [`connected_components`] by breadth-first search from every unlabelled pixel in raster
/// order, numbered by the same rule: slow and obviously right, for tests.
pub fn connected_components_reference(
    mask: &[u8],
    width: usize,
    height: usize,
    connectivity: Connectivity,
) -> Vec<u32> {
    let mut comp = vec![0u32; width * height];
    let mut n = 0u32;
    let mut first_block: Vec<(usize, usize)> = Vec::new();
    for start in 0..width * height {
        if mask[start] == 0 || comp[start] != 0 {
            continue;
        }
        n += 1;
        comp[start] = n;
        let mut queue = std::collections::VecDeque::from([start]);
        let mut block = (usize::MAX, usize::MAX);
        while let Some(i) = queue.pop_front() {
            let (x, y) = ((i % width) as i64, (i / width) as i64);
            block = block.min(((y / 2) as usize, (x / 2) as usize));
            for dy in -1..=1i64 {
                for dx in -1..=1i64 {
                    if (dx, dy) == (0, 0)
                        || (connectivity == Connectivity::Four && dx != 0 && dy != 0)
                    {
                        continue;
                    }
                    let (qx, qy) = (x + dx, y + dy);
                    if qx < 0 || qy < 0 || qx >= width as i64 || qy >= height as i64 {
                        continue;
                    }
                    let q = qy as usize * width + qx as usize;
                    if mask[q] != 0 && comp[q] == 0 {
                        comp[q] = n;
                        queue.push_back(q);
                    }
                }
            }
        }
        first_block.push(block);
    }
    if connectivity == Connectivity::Eight {
        let mut order: Vec<usize> = (0..n as usize).collect();
        order.sort_by_key(|&k| first_block[k]);
        let mut rename = vec![0u32; n as usize + 1];
        for (new, &old) in order.iter().enumerate() {
            rename[old + 1] = new as u32 + 1;
        }
        comp.iter_mut().for_each(|c| *c = rename[*c as usize]);
    }
    comp
}

/// Accepted flood-fill tolerances (`lower`, `upper`), in image units.
pub const TOLERANCE: Range = Range::closed(0.0, 1e6);

/// Fixed or floating flood-fill range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FloodRange {
    /// Compared with the seed's value (`cv2.FLOODFILL_FIXED_RANGE`).
    Fixed,
    /// Compared with the neighbour already in the region (OpenCV's default).
    Floating,
}

/// Settings of [`flood_fill`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloodParams {
    /// Seed pixel `(x, y)`.
    pub seed: (usize, usize),
    /// Largest step below the reference (OpenCV's `loDiff`), every channel.
    pub lower: f32,
    /// Largest step above the reference (`upDiff`).
    pub upper: f32,
    /// Neighbourhood.
    pub connectivity: Connectivity,
    /// Reference of the comparison.
    pub range: FloodRange,
}

/// The result of [`flood_fill`].
#[derive(Debug, Clone, PartialEq)]
pub struct FloodFill {
    /// `true` inside the filled region, row-major.
    pub mask: Vec<bool>,
    /// Area, bounding box and centroid of the region.
    pub stats: ComponentStats,
}

fn flood_check(w: usize, h: usize, p: &FloodParams) -> Result<(), KernelError> {
    if p.seed.0 >= w || p.seed.1 >= h {
        return Err(KernelError::invalid(
            "seed",
            format!(
                "must lie inside the {w} x {h} image (0 <= x < {w}, 0 <= y < {h}), got [{}, {}]",
                p.seed.0, p.seed.1
            ),
        ));
    }
    TOLERANCE.check("lower", p.lower)?;
    TOLERANCE.check("upper", p.upper)?;
    Ok(())
}

#[inline]
fn within(reference: &[f32], q: &[f32], lower: f32, upper: f32) -> bool {
    reference
        .iter()
        .zip(q)
        .all(|(&r, &v)| v >= r - lower && v <= r + upper)
}

fn offsets(connectivity: Connectivity) -> &'static [(i64, i64)] {
    match connectivity {
        Connectivity::Four => &[(-1, 0), (1, 0), (0, -1), (0, 1)],
        Connectivity::Eight => &[
            (-1, -1),
            (0, -1),
            (1, -1),
            (-1, 0),
            (1, 0),
            (-1, 1),
            (0, 1),
            (1, 1),
        ],
    }
}

/// Area, bounding box and centroid sums of a region, accumulated span by span.
#[derive(Debug, Clone, Copy)]
struct SpanStats {
    area: u64,
    left: usize,
    top: usize,
    right: usize,
    bottom: usize,
    sx: f64,
    sy: f64,
}

impl SpanStats {
    fn new() -> Self {
        Self {
            area: 0,
            left: usize::MAX,
            top: usize::MAX,
            right: 0,
            bottom: 0,
            sx: 0.0,
            sy: 0.0,
        }
    }

    /// Adds the pixels `x0..=x1` of row `y`.
    fn add(&mut self, y: usize, x0: usize, x1: usize) {
        let n = (x1 - x0 + 1) as u64;
        self.area += n;
        self.left = self.left.min(x0);
        self.right = self.right.max(x1);
        self.top = self.top.min(y);
        self.bottom = self.bottom.max(y);
        self.sx += (x0 + x1) as f64 * n as f64 / 2.0;
        self.sy += y as f64 * n as f64;
    }

    fn finish(self) -> ComponentStats {
        ComponentStats {
            area: self.area,
            left: self.left,
            top: self.top,
            width: self.right - self.left + 1,
            height: self.bottom - self.top + 1,
            centroid: [self.sx / self.area as f64, self.sy / self.area as f64],
        }
    }
}

/// Scan-line flood fill of the pixels reachable from `seed` (a pixel index) through
/// neighbours `p -> q` with `joins(p, q)` (pixel indices of a `w x h` image, `p` already in the
/// region).
///
/// The region grows by horizontal spans: a pixel that joins is extended left and right along
/// its row while the next pixel joins from its horizontal neighbour, and the span is pushed; a
/// popped span `[x0, x1]` on row `y` tries the pixels of rows `y - 1` and `y + 1` under it
/// (`[x0 - 1, x1 + 1]` with 8 neighbours, from any span pixel touching them). Every region
/// pixel lies in exactly one span, so each is tested a bounded number of times, along rows.
fn scanline_fill<J: Fn(usize, usize) -> bool + Copy>(
    w: usize,
    h: usize,
    seed: usize,
    connectivity: Connectivity,
    joins: J,
    stop: Stop<'_>,
) -> Result<FloodFill, KernelError> {
    let mut mask = vec![false; w * h];
    let mut stats = SpanStats::new();
    let (sx, sy) = (seed % w, seed / w);
    let (x0, x1) = grow(&mut mask[sy * w..(sy + 1) * w], sy * w, sx, joins);
    stats.add(sy, x0, x1);
    let mut stack = vec![(sy, x0, x1)];
    let diagonal = usize::from(connectivity == Connectivity::Eight);
    let mut popped = 0usize;
    while let Some((y, x0, x1)) = stack.pop() {
        popped += 1;
        if popped.is_multiple_of(4096) {
            stop.check()?;
        }
        let (prow, lo, hi) = (
            y * w,
            x0.saturating_sub(diagonal),
            (x1 + diagonal).min(w - 1),
        );
        for ny in [y.wrapping_sub(1), y + 1] {
            if ny >= h {
                continue;
            }
            let row = ny * w;
            let m = &mut mask[row..row + w];
            let mut x = lo;
            while x <= hi {
                let reached = !m[x]
                    && if diagonal == 0 {
                        joins(prow + x, row + x)
                    } else {
                        (x.max(x0 + 1) - 1..=(x + 1).min(x1)).any(|px| joins(prow + px, row + x))
                    };
                if reached {
                    let (s0, s1) = grow(m, row, x, joins);
                    stats.add(ny, s0, s1);
                    stack.push((ny, s0, s1));
                    x = s1 + 1;
                } else {
                    x += 1;
                }
            }
        }
    }
    Ok(FloodFill {
        mask,
        stats: stats.finish(),
    })
}

/// Marks pixel `x` of a row (`m`, the row's mask; `row`, the index of its first pixel), which
/// joins, and extends it left and right while the next pixel joins from the previous one;
/// returns the span `[x0, x1]`.
#[inline(always)]
fn grow<J: Fn(usize, usize) -> bool>(
    m: &mut [bool],
    row: usize,
    x: usize,
    joins: J,
) -> (usize, usize) {
    m[x] = true;
    let (mut x0, mut x1) = (x, x);
    while x0 > 0 && !m[x0 - 1] && joins(row + x0, row + x0 - 1) {
        x0 -= 1;
        m[x0] = true;
    }
    while x1 + 1 < m.len() && !m[x1 + 1] && joins(row + x1, row + x1 + 1) {
        x1 += 1;
        m[x1] = true;
    }
    (x0, x1)
}

/// Flood fill from `params.seed` (see the module documentation); the seed is always inside.
pub fn flood_fill(
    img: &Image,
    params: &FloodParams,
    stop: Stop<'_>,
) -> Result<FloodFill, KernelError> {
    let (w, h) = img.dims();
    flood_check(w, h, params)?;
    let ch = img.channels();
    let d = img.data();
    let px = |i: usize| &d[i * ch..(i + 1) * ch];
    let seed = params.seed.1 * w + params.seed.0;
    let (lower, upper) = (params.lower, params.upper);
    match params.range {
        FloodRange::Fixed => {
            let reference = px(seed);
            scanline_fill(
                w,
                h,
                seed,
                params.connectivity,
                |_, q| within(reference, px(q), lower, upper),
                stop,
            )
        }
        FloodRange::Floating => scanline_fill(
            w,
            h,
            seed,
            params.connectivity,
            |p, q| within(px(p), px(q), lower, upper),
            stop,
        ),
    }
}

/// [`flood_fill`] on an 8-bit image, with the same answer as on its `f32` image (bytes
/// `k / 255`): the test `ref - lower <= v <= ref + upper` is evaluated once in `f32` for every
/// pair of levels, which gives for each reference level `r` the interval of levels `v` that
/// pass (the test is monotone in `v`), so each pixel test is two byte comparisons a channel.
pub fn flood_fill8(
    img: &Image8,
    params: &FloodParams,
    stop: Stop<'_>,
) -> Result<FloodFill, KernelError> {
    let (w, h, ch) = (img.width(), img.height(), img.channels());
    flood_check(w, h, params)?;
    let passes = pass_table(params);
    let d = img.data();
    let seed = params.seed.1 * w + params.seed.0;
    if ch == 1 && params.connectivity == Connectivity::Four {
        let fixed = (params.range == FloodRange::Fixed).then_some(d[seed]);
        return fill_gray4(w, h, d, seed, fixed, &passes, stop, cpu::isa());
    }
    let test = |r: u8, v: u8| {
        let [lo, hi] = passes[usize::from(r)];
        v >= lo && v <= hi
    };
    let conn = params.connectivity;
    match (params.range, ch) {
        (FloodRange::Fixed, _) => {
            let reference = &d[seed * ch..(seed + 1) * ch];
            scanline_fill(
                w,
                h,
                seed,
                conn,
                |_, q| {
                    reference
                        .iter()
                        .zip(&d[q * ch..(q + 1) * ch])
                        .all(|(&r, &v)| test(r, v))
                },
                stop,
            )
        }
        (FloodRange::Floating, 1) => scanline_fill(w, h, seed, conn, |p, q| test(d[p], d[q]), stop),
        (FloodRange::Floating, _) => scanline_fill(
            w,
            h,
            seed,
            conn,
            |p, q| {
                d[p * ch..(p + 1) * ch]
                    .iter()
                    .zip(&d[q * ch..(q + 1) * ch])
                    .all(|(&r, &v)| test(r, v))
            },
            stop,
        ),
    }
}

/// For each reference level `r`, `[lo, hi]`: the levels `v` with `within(r / 255, v / 255)` in
/// `f32` (an interval: the test is monotone in `v`); `lo > hi` when there are none.
pub(crate) fn pass_table(params: &FloodParams) -> [[u8; 2]; 256] {
    let unit = |k: usize| k as f32 / 255.0;
    std::array::from_fn(|r| {
        let ok = |v: usize| within(&[unit(r)], &[unit(v)], params.lower, params.upper);
        match (0..256).find(|&v| ok(v)) {
            Some(lo) => {
                let hi = (lo..256).take_while(|&v| ok(v)).last().unwrap_or(lo);
                [lo as u8, hi as u8]
            }
            None => [1, 0],
        }
    })
}

/// Whether [`fill_gray4`] may take its AVX-512 VBMI path on this CPU.
pub(crate) fn vbmi_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512vbmi") && cpu::isa() >= cpu::Isa::Avx512
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The one-channel, 4-neighbour byte fill of [`flood_fill8`] (the same region, statistics and
/// span order as [`scanline_fill`] with its pixel test), with the pixel tests done 64 at a
/// time: for a row segment, a bit mask of the pixels `q` not yet filled whose level lies in
/// `passes[I(p)]` (`p` the reference: the neighbour already in the region, or the seed for a
/// fixed range, `fixed` its level). Spans then grow by the count of trailing (leading) ones and
/// the rows above and below a span are searched by trailing zeros. The pixel test runs on the
/// widest of these that `isa` (capped to this CPU) allows:
/// - [`cpu::Isa::Avx512`] with AVX-512 VBMI: the two 256-entry interval tables looked up 64
///   levels at a time (`vpermi2b` on each 128-level half, chosen by the level's top bit);
/// - [`cpu::Isa::Avx2`] (and AVX-512 without VBMI): 32 levels at a time, a fixed range by two
///   comparisons with the seed's interval, a floating range by the tables' affine form
///   ([`Affine`]) when they have one (they do for every tolerance tried), else pixel by pixel;
/// - else pixel by pixel, without branches.
#[allow(clippy::too_many_arguments)]
pub(crate) fn fill_gray4(
    w: usize,
    h: usize,
    d: &[u8],
    seed: usize,
    fixed: Option<u8>,
    passes: &[[u8; 2]; 256],
    stop: Stop<'_>,
    isa: cpu::Isa,
) -> Result<FloodFill, KernelError> {
    let lo: [u8; 256] = std::array::from_fn(|r| passes[r][0]);
    let hi: [u8; 256] = std::array::from_fn(|r| passes[r][1]);
    #[cfg(target_arch = "x86_64")]
    {
        let isa = isa.capped();
        if isa >= cpu::Isa::Avx512 && vbmi_available() {
            // SAFETY: the features were detected just above.
            return unsafe { fill_gray4_vbmi(w, h, d, seed, fixed, &lo, &hi, stop) };
        }
        if isa >= cpu::Isa::Avx2 {
            let test = match fixed {
                Some(f) => Some(avx2::Test::fixed(lo[usize::from(f)], hi[usize::from(f)])),
                None => Affine::of(&lo, &hi).map(|a| avx2::Test::affine(&a)),
            };
            if let Some(test) = test {
                // SAFETY: `capped` never exceeds what the CPU has, so AVX2 was detected.
                return unsafe { avx2::fill_gray4(w, h, d, seed, fixed, &test, stop) };
            }
        }
    }
    let _ = isa;
    fill_gray4_with(w, h, d, seed, fixed, stop, |r, c, s, n| {
        pass_bits_scalar(&lo, &hi, r, c, s, n)
    })
}

/// Interval tables `lo`, `hi` in affine form with clamping and one-level corrections:
/// `lo[r] = max(r - a, 0) + e[r]` and `hi[r] = min(r + b, 255) - g[r]` for every level `r`,
/// with `e[r]`, `g[r]` in `{0, 1}` (bit `r % 8` of byte `r / 8` of `e`, `g`). The tables of
/// [`pass_table`] have this form (the `f32` test puts some boundaries a level off the exact
/// `r -+ 255 * tolerance`), which turns the table look-up into saturating adds and a
/// 256-bit look-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Affine {
    a: u8,
    b: u8,
    e: [u8; 32],
    g: [u8; 32],
}

impl Affine {
    /// The form of `lo`, `hi`, checked exactly on all 256 levels; `None` when they have none.
    pub(crate) fn of(lo: &[u8; 256], hi: &[u8; 256]) -> Option<Affine> {
        let levels = 0..256i32;
        let at = |t: &[u8; 256], r: i32| i32::from(t[r as usize]);
        let a = levels.clone().map(|r| r - at(lo, r)).max()?.clamp(0, 255);
        let b = levels.clone().map(|r| at(hi, r) - r).max()?.clamp(0, 255);
        let (mut e, mut g) = ([0u8; 32], [0u8; 32]);
        for r in levels {
            let de = at(lo, r) - (r - a).max(0);
            let dg = (r + b).min(255) - at(hi, r);
            if !(0..=1).contains(&de) || !(0..=1).contains(&dg) {
                return None;
            }
            let (byte, bit) = ((r / 8) as usize, r % 8);
            e[byte] |= (de as u8) << bit;
            g[byte] |= (dg as u8) << bit;
        }
        Some(Affine {
            a: a as u8,
            b: b as u8,
            e,
            g,
        })
    }

    /// `(lo[r], hi[r])` from the form (what the AVX2 test computes, for the tests).
    #[cfg(test)]
    pub(crate) fn interval(&self, r: u8) -> (u8, u8) {
        let bit = |t: &[u8; 32]| (t[usize::from(r / 8)] >> (r % 8)) & 1;
        (
            r.saturating_sub(self.a) + bit(&self.e),
            r.saturating_add(self.b) - bit(&self.g),
        )
    }
}

/// # Safety
/// The CPU must have AVX-512 F, BW and VBMI.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vbmi")]
#[allow(clippy::too_many_arguments)]
unsafe fn fill_gray4_vbmi(
    w: usize,
    h: usize,
    d: &[u8],
    seed: usize,
    fixed: Option<u8>,
    lo: &[u8; 256],
    hi: &[u8; 256],
    stop: Stop<'_>,
) -> Result<FloodFill, KernelError> {
    fill_gray4_with(
        w,
        h,
        d,
        seed,
        fixed,
        stop,
        #[inline(always)]
        |r, c, s, n| {
            // SAFETY: this function runs only where the features were detected.
            unsafe { pass_bits_vbmi(lo, hi, r, c, s, n) }
        },
    )
}

/// Bit `i` (`i < n <= 64`; `refs`, `cand` and `seen` at least `n` long) set when `seen[i]` is
/// false and `lo[refs[i]] <= cand[i] <= hi[refs[i]]`.
#[inline(always)]
fn pass_bits_scalar(
    lo: &[u8; 256],
    hi: &[u8; 256],
    refs: &[u8],
    cand: &[u8],
    seen: &[bool],
    n: usize,
) -> u64 {
    let mut bits = 0u64;
    for (i, ((&r, &v), &s)) in refs.iter().zip(cand).zip(seen).take(n).enumerate() {
        let r = usize::from(r);
        bits |= u64::from(!s & (v >= lo[r]) & (v <= hi[r])) << i;
    }
    bits
}

/// [`pass_bits_scalar`] with AVX-512 VBMI: masked loads of the (up to 64) bytes, the tables
/// looked up by `vpermi2b`.
///
/// # Safety
/// The CPU must have AVX-512 F, BW and VBMI.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vbmi")]
#[inline]
unsafe fn pass_bits_vbmi(
    lo: &[u8; 256],
    hi: &[u8; 256],
    refs: &[u8],
    cand: &[u8],
    seen: &[bool],
    n: usize,
) -> u64 {
    use std::arch::x86_64::*;
    let n = n.min(cand.len()).min(refs.len()).min(seen.len()).min(64);
    let k: u64 = if n == 64 { !0 } else { (1u64 << n) - 1 };
    // SAFETY: the masked loads read only the first `n` bytes of each slice (masked-off bytes
    // are neither read nor faulted), and the table loads cover the 256 bytes of each table.
    unsafe {
        let r = _mm512_maskz_loadu_epi8(k, refs.as_ptr().cast());
        let v = _mm512_maskz_loadu_epi8(k, cand.as_ptr().cast());
        let s = _mm512_maskz_loadu_epi8(k, seen.as_ptr().cast());
        let look = |t: &[u8; 256]| {
            let t = t.as_ptr().cast::<__m512i>();
            let a =
                _mm512_permutex2var_epi8(_mm512_loadu_si512(t), r, _mm512_loadu_si512(t.add(1)));
            let b = _mm512_permutex2var_epi8(
                _mm512_loadu_si512(t.add(2)),
                r,
                _mm512_loadu_si512(t.add(3)),
            );
            _mm512_mask_blend_epi8(_mm512_movepi8_mask(r), a, b)
        };
        let (l, u) = (look(lo), look(hi));
        _mm512_mask_cmpge_epu8_mask(k, v, l)
            & _mm512_cmple_epu8_mask(v, u)
            & _mm512_cmpeq_epi8_mask(s, _mm512_setzero_si512())
    }
}

/// The AVX2 pixel test of [`fill_gray4`].
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{Affine, FloodFill, fill_gray4_with};
    use crate::kernels::{KernelError, Stop};

    /// The constants of the 32-level test: `lo[r] = max(r - a, 0) + e[r]`,
    /// `hi[r] = min(r + b, 255) - g[r]` ([`Affine`], each of the 16-byte halves of `e` and `g`
    /// in both lanes for `vpshufb`), or a fixed interval (`a = b = 0`, no corrections, the
    /// interval in `lo`, `hi`).
    pub(super) struct Test {
        fixed: bool,
        lo: u8,
        hi: u8,
        a: u8,
        b: u8,
        e: [[u8; 16]; 2],
        g: [[u8; 16]; 2],
    }

    impl Test {
        /// Every candidate tested against `[lo, hi]` (a fixed range's seed interval).
        pub(super) fn fixed(lo: u8, hi: u8) -> Test {
            Test {
                fixed: true,
                lo,
                hi,
                a: 0,
                b: 0,
                e: [[0; 16]; 2],
                g: [[0; 16]; 2],
            }
        }

        /// Each candidate tested against its reference's interval in affine form.
        pub(super) fn affine(t: &Affine) -> Test {
            let half = |v: &[u8; 32], k: usize| std::array::from_fn(|i| v[16 * k + i]);
            Test {
                fixed: false,
                lo: 0,
                hi: 0,
                a: t.a,
                b: t.b,
                e: [half(&t.e, 0), half(&t.e, 1)],
                g: [half(&t.g, 0), half(&t.g, 1)],
            }
        }
    }

    /// [`super::fill_gray4`] with the AVX2 pixel test `t` (`fixed` for a fixed range).
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2,fma,popcnt")]
    pub(super) unsafe fn fill_gray4(
        w: usize,
        h: usize,
        d: &[u8],
        seed: usize,
        fixed: Option<u8>,
        t: &Test,
        stop: Stop<'_>,
    ) -> Result<FloodFill, KernelError> {
        let v = Vectors::new(t);
        if t.fixed {
            fill_gray4_with(
                w,
                h,
                d,
                seed,
                fixed,
                stop,
                #[inline(always)]
                // Compiled with this function's features, as `pass_bits`.
                |r, c, s, n| pass_bits::<true>(&v, r, c, s, n),
            )
        } else {
            fill_gray4_with(
                w,
                h,
                d,
                seed,
                fixed,
                stop,
                #[inline(always)]
                |r, c, s, n| pass_bits::<false>(&v, r, c, s, n),
            )
        }
    }

    /// [`Test`] in registers.
    #[derive(Clone, Copy)]
    struct Vectors {
        lo: __m256i,
        hi: __m256i,
        a: __m256i,
        b: __m256i,
        e: [__m256i; 2],
        g: [__m256i; 2],
        /// `1 << (i % 8)` in byte `i` of each lane.
        bit: __m256i,
    }

    impl Vectors {
        #[target_feature(enable = "avx2,fma,popcnt")]
        fn new(t: &Test) -> Vectors {
            let both = |h: &[u8; 16]| {
                // SAFETY: a 16-byte load from a 16-byte array.
                let x = unsafe { _mm_loadu_si128(h.as_ptr().cast()) };
                _mm256_broadcastsi128_si256(x)
            };
            let splat = |x: u8| _mm256_set1_epi8(x as i8);
            Vectors {
                lo: splat(t.lo),
                hi: splat(t.hi),
                a: splat(t.a),
                b: splat(t.b),
                e: [both(&t.e[0]), both(&t.e[1])],
                g: [both(&t.g[0]), both(&t.g[1])],
                bit: both(&[1, 2, 4, 8, 16, 32, 64, 128, 1, 2, 4, 8, 16, 32, 64, 128]),
            }
        }
    }

    /// Bit `i` of the 32 levels `v` (references `r`, filled flags `s`, 0 or 1) set when
    /// `s[i] == 0` and `lo(r[i]) <= v[i] <= hi(r[i])`: `[lo, hi]` for a fixed range (`FIXED`),
    /// else `lo(r) = max(r - a, 0) + e[r]`, `hi(r) = min(r + b, 255) - g[r]`, the bits `e[r]`,
    /// `g[r]` (bit `r % 8` of byte `r / 8`) found by `vpshufb` of byte `(r >> 3) & 15` in each
    /// 16-byte half, the half chosen by `r`'s top bit, and of `1 << (r & 7)`. Exact (no
    /// overflow: `e[r] = 1` only where `max(r - a, 0) < 255`, `g[r] = 1` only where
    /// `min(r + b, 255) > 0`, as [`Affine::of`] checked).
    #[target_feature(enable = "avx2,fma,popcnt")]
    #[inline]
    fn pass32<const FIXED: bool>(t: &Vectors, r: __m256i, v: __m256i, s: __m256i) -> u32 {
        let (lo, hi) = if FIXED {
            (t.lo, t.hi)
        } else {
            let idx = _mm256_and_si256(_mm256_srli_epi16::<3>(r), _mm256_set1_epi8(15));
            let bit = _mm256_shuffle_epi8(t.bit, _mm256_and_si256(r, _mm256_set1_epi8(7)));
            // All ones where the bit of `r` is set in the 256-bit table `h`.
            let look = |h: &[__m256i; 2]| {
                let byte = _mm256_blendv_epi8(
                    _mm256_shuffle_epi8(h[0], idx),
                    _mm256_shuffle_epi8(h[1], idx),
                    r,
                );
                _mm256_cmpeq_epi8(_mm256_and_si256(byte, bit), bit)
            };
            (
                _mm256_sub_epi8(_mm256_subs_epu8(r, t.a), look(&t.e)),
                _mm256_add_epi8(_mm256_adds_epu8(r, t.b), look(&t.g)),
            )
        };
        let ge = _mm256_cmpeq_epi8(_mm256_max_epu8(v, lo), v);
        let le = _mm256_cmpeq_epi8(_mm256_min_epu8(v, hi), v);
        let free = _mm256_cmpeq_epi8(s, _mm256_setzero_si256());
        _mm256_movemask_epi8(_mm256_and_si256(_mm256_and_si256(ge, le), free)) as u32
    }

    /// [`super::pass_bits_scalar`] with [`pass32`]: 32-byte loads straight from the slices
    /// when they are long enough, else from zero-padded copies of their first `n` bytes (the
    /// padding counted as filled).
    #[target_feature(enable = "avx2,fma,popcnt")]
    #[inline]
    fn pass_bits<const FIXED: bool>(
        t: &Vectors,
        refs: &[u8],
        cand: &[u8],
        seen: &[bool],
        n: usize,
    ) -> u64 {
        let n = n.min(cand.len()).min(refs.len()).min(seen.len()).min(64);
        let keep = if n == 64 { !0 } else { (1u64 << n) - 1 };
        let load = |p: *const u8| {
            // SAFETY: every caller below reads 32 bytes that lie inside a slice.
            unsafe { _mm256_loadu_si256(p.cast()) }
        };
        let test = |k: usize, r: &[u8], c: &[u8], s: &[u8]| {
            debug_assert!(r.len() >= 32 * (k + 1) && c.len() >= 32 * (k + 1));
            debug_assert!(s.len() >= 32 * (k + 1));
            let o = 32 * k;
            u64::from(pass32::<FIXED>(
                t,
                load(r[o..].as_ptr()),
                load(c[o..].as_ptr()),
                load(s[o..].as_ptr()),
            ))
        };
        // SAFETY: `bool` is one byte, 0 or 1.
        let seen8 = unsafe { std::slice::from_raw_parts(seen.as_ptr().cast::<u8>(), seen.len()) };
        let long = refs.len().min(cand.len()).min(seen.len());
        if long >= 64 {
            let lo = test(0, refs, cand, seen8);
            if n <= 32 {
                return lo & keep;
            }
            return (lo | test(1, refs, cand, seen8) << 32) & keep;
        }
        if long >= 32 && n <= 32 {
            return test(0, refs, cand, seen8) & keep;
        }
        let (mut r, mut c, mut s) = ([0u8; 64], [0u8; 64], [1u8; 64]);
        r[..n].copy_from_slice(&refs[..n]);
        c[..n].copy_from_slice(&cand[..n]);
        s[..n].copy_from_slice(&seen8[..n]);
        let lo = test(0, &r, &c, &s);
        if n <= 32 {
            return lo;
        }
        lo | test(1, &r, &c, &s) << 32
    }
}

/// The scan-line fill of [`fill_gray4`] with the pixel test `bits(refs, cand, seen, n)` (see
/// [`pass_bits_scalar`]; the slices run to the end of their row, or of the fixed reference's
/// 64 copies).
#[inline(always)]
fn fill_gray4_with<B: Fn(&[u8], &[u8], &[bool], usize) -> u64 + Copy>(
    w: usize,
    h: usize,
    d: &[u8],
    seed: usize,
    fixed: Option<u8>,
    stop: Stop<'_>,
    bits: B,
) -> Result<FloodFill, KernelError> {
    let splat = [fixed.unwrap_or(0); 64];
    let fixed = fixed.is_some();
    let splat = &splat;
    // The references of the candidates whose neighbours in the region are `row[r..]`.
    #[inline(always)]
    fn refs<'a>(splat: &'a [u8; 64], fixed: bool, row: &'a [u8], r: usize) -> &'a [u8] {
        if fixed { &splat[..] } else { &row[r..] }
    }
    // Grows pixel `x` of row `y` (which joins) into its span `[x0, x1]` and marks it.
    let grow = |m: &mut [bool], row: &[u8], x: usize| -> (usize, usize) {
        let mut x1 = x;
        loop {
            let n = (w - 1 - x1).min(64);
            if n == 0 {
                break;
            }
            let b = bits(refs(splat, fixed, row, x1), &row[x1 + 1..], &m[x1 + 1..], n);
            let t = b.trailing_ones() as usize;
            x1 += t;
            if t < n {
                break;
            }
        }
        let mut x0 = x;
        loop {
            let n = x0.min(64);
            if n == 0 {
                break;
            }
            // Candidates `x0 - n..x0`, each joining from the pixel to its right.
            let b = bits(
                refs(splat, fixed, row, x0 - n + 1),
                &row[x0 - n..],
                &m[x0 - n..],
                n,
            );
            let t = (b << (64 - n)).leading_ones() as usize;
            x0 -= t;
            if t < n {
                break;
            }
        }
        m[x0..=x1].fill(true);
        (x0, x1)
    };
    let mut mask = vec![false; w * h];
    let mut stats = SpanStats::new();
    let (sx, sy) = (seed % w, seed / w);
    let (x0, x1) = grow(
        &mut mask[sy * w..(sy + 1) * w],
        &d[sy * w..(sy + 1) * w],
        sx,
    );
    stats.add(sy, x0, x1);
    let mut stack = vec![(sy, x0, x1)];
    let mut popped = 0usize;
    while let Some((y, x0, x1)) = stack.pop() {
        popped += 1;
        if popped.is_multiple_of(4096) {
            stop.check()?;
        }
        let prow = &d[y * w..(y + 1) * w];
        for ny in [y.wrapping_sub(1), y + 1] {
            if ny >= h {
                continue;
            }
            let row = &d[ny * w..(ny + 1) * w];
            let m = &mut mask[ny * w..(ny + 1) * w];
            let mut x = x0;
            while x <= x1 {
                let n = (x1 + 1 - x).min(64);
                let b = bits(refs(splat, fixed, prow, x), &row[x..], &m[x..], n);
                if b == 0 {
                    x += n;
                    continue;
                }
                let (s0, s1) = grow(m, row, x + b.trailing_zeros() as usize);
                stats.add(ny, s0, s1);
                stack.push((ny, s0, s1));
                x = s1 + 1;
            }
        }
    }
    Ok(FloodFill {
        mask,
        stats: stats.finish(),
    })
}

/// [`flood_fill`] by sweeping the image until no pixel joins: slow, obviously right, for tests.
pub fn flood_fill_reference(img: &Image, params: &FloodParams) -> Result<Vec<bool>, KernelError> {
    let (w, h) = img.dims();
    flood_check(w, h, params)?;
    let ch = img.channels();
    let px = |i: usize| &img.data()[i * ch..(i + 1) * ch];
    let seed = params.seed.1 * w + params.seed.0;
    let mut mask = vec![false; w * h];
    mask[seed] = true;
    loop {
        let mut changed = false;
        for q in 0..w * h {
            if mask[q] {
                continue;
            }
            let (x, y) = ((q % w) as i64, (q / w) as i64);
            for &(dx, dy) in offsets(params.connectivity) {
                let (px_, py_) = (x + dx, y + dy);
                if px_ < 0 || py_ < 0 || px_ >= w as i64 || py_ >= h as i64 {
                    continue;
                }
                let p = py_ as usize * w + px_ as usize;
                let reference = match params.range {
                    FloodRange::Fixed => px(seed),
                    FloodRange::Floating => px(p),
                };
                if mask[p] && within(reference, px(q), params.lower, params.upper) {
                    mask[q] = true;
                    changed = true;
                    break;
                }
            }
        }
        if !changed {
            return Ok(mask);
        }
    }
}
