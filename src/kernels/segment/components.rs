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

use rayon::prelude::*;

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
    /// 0 for background, `1..=count` for the components, row-major.
    pub labels: Vec<u32>,
    /// Number of components (the background not counted).
    pub count: usize,
    /// Statistics of components `1..=count` (`stats[k - 1]` is label `k`).
    pub stats: Vec<ComponentStats>,
}

/// A horizontal run of foreground pixels `[x0, x1)` on row `y`.
#[derive(Debug, Clone, Copy)]
struct Run {
    y: u32,
    x0: u32,
    x1: u32,
}

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let p = parent[i as usize];
        parent[i as usize] = parent[p as usize];
        i = p;
    }
    i
}

fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    // The smaller index is the root: runs are in raster order, so a root is its set's first run.
    match ra.cmp(&rb) {
        std::cmp::Ordering::Less => parent[rb as usize] = ra,
        std::cmp::Ordering::Greater => parent[ra as usize] = rb,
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
            labels: Vec::new(),
            count: 0,
            stats: Vec::new(),
        });
    }
    if width >= u32::MAX as usize || height >= u32::MAX as usize {
        return Err(KernelError::invalid("image", "is too large"));
    }
    // 1. Runs of each row.
    let rows: Vec<Vec<Run>> = mask
        .par_chunks(width)
        .enumerate()
        .map(|(y, row)| {
            let mut runs = Vec::new();
            let mut x = 0;
            while x < width {
                if row[x] == 0 {
                    x += 1;
                    continue;
                }
                let x0 = x;
                while x < width && row[x] != 0 {
                    x += 1;
                }
                runs.push(Run {
                    y: y as u32,
                    x0: x0 as u32,
                    x1: x as u32,
                });
            }
            runs
        })
        .collect();
    stop.check()?;
    let mut row_start = Vec::with_capacity(height + 1);
    let mut runs = Vec::new();
    for r in rows {
        row_start.push(runs.len());
        runs.extend(r);
    }
    row_start.push(runs.len());
    if runs.len() >= u32::MAX as usize {
        return Err(KernelError::invalid("image", "has too many runs"));
    }
    // 2. Union of runs touching across rows: [a0, a1) and [b0, b1) touch when they overlap
    //    (4 neighbours) or overlap after widening by one column (8 neighbours).
    let slack = u32::from(connectivity == Connectivity::Eight);
    let mut parent: Vec<u32> = (0..runs.len() as u32).collect();
    for y in 1..height {
        let (mut i, ie) = (row_start[y - 1], row_start[y]);
        let (mut j, je) = (row_start[y], row_start[y + 1]);
        while i < ie && j < je {
            let (a, b) = (runs[i], runs[j]);
            if a.x0 < b.x1 + slack && b.x0 < a.x1 + slack {
                union(&mut parent, i as u32, j as u32);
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
    // 3. Number the sets: by first run (4) or by first 2 x 2 block (8).
    let mut root_of = vec![0u32; runs.len()];
    let mut roots: Vec<u32> = Vec::new();
    for i in 0..runs.len() as u32 {
        let r = find(&mut parent, i);
        root_of[i as usize] = r;
        if r == i {
            roots.push(i);
        }
    }
    let mut label_of_root = vec![0u32; runs.len()];
    match connectivity {
        Connectivity::Four => {
            for (k, &r) in roots.iter().enumerate() {
                label_of_root[r as usize] = k as u32 + 1;
            }
        }
        Connectivity::Eight => {
            // Key of a set: its smallest (y / 2, x / 2) block, as one u64.
            let mut key = vec![u64::MAX; runs.len()];
            for (i, run) in runs.iter().enumerate() {
                let k = (u64::from(run.y >> 1) << 32) | u64::from(run.x0 >> 1);
                let r = root_of[i] as usize;
                key[r] = key[r].min(k);
            }
            let mut order = roots.clone();
            order.sort_unstable_by_key(|&r| key[r as usize]);
            for (k, &r) in order.iter().enumerate() {
                label_of_root[r as usize] = k as u32 + 1;
            }
        }
    }
    stop.check()?;
    // 4. Paint, row by row in parallel.
    let mut labels = vec![0u32; width * height];
    labels
        .par_chunks_mut(width)
        .enumerate()
        .for_each(|(y, row)| {
            for i in row_start[y]..row_start[y + 1] {
                let r = runs[i];
                let l = label_of_root[root_of[i] as usize];
                row[r.x0 as usize..r.x1 as usize].fill(l);
            }
        });
    // 5. Statistics from the runs.
    let count = roots.len();
    let mut acc = vec![(0u64, usize::MAX, usize::MAX, 0usize, 0usize, 0f64, 0f64); count];
    for (i, r) in runs.iter().enumerate() {
        let a = &mut acc[label_of_root[root_of[i] as usize] as usize - 1];
        let n = u64::from(r.x1 - r.x0);
        a.0 += n;
        a.1 = a.1.min(r.x0 as usize);
        a.2 = a.2.min(r.y as usize);
        a.3 = a.3.max(r.x1 as usize - 1);
        a.4 = a.4.max(r.y as usize);
        a.5 += (f64::from(r.x0) + f64::from(r.x1 - 1)) * n as f64 / 2.0;
        a.6 += f64::from(r.y) * n as f64;
    }
    let stats = acc
        .into_iter()
        .map(|(area, l, t, r, b, sx, sy)| ComponentStats {
            area,
            left: l,
            top: t,
            width: r - l + 1,
            height: b - t + 1,
            centroid: [sx / area as f64, sy / area as f64],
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

fn flood_check(img: &Image, p: &FloodParams) -> Result<(), KernelError> {
    let (w, h) = img.dims();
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

fn region_stats(mask: &[bool], w: usize) -> ComponentStats {
    let (mut n, mut l, mut t, mut r, mut b, mut sx, mut sy) =
        (0u64, usize::MAX, usize::MAX, 0, 0, 0.0, 0.0);
    for (i, _) in mask.iter().enumerate().filter(|(_, m)| **m) {
        let (x, y) = (i % w, i / w);
        n += 1;
        (l, t, r, b) = (l.min(x), t.min(y), r.max(x), b.max(y));
        sx += x as f64;
        sy += y as f64;
    }
    ComponentStats {
        area: n,
        left: l,
        top: t,
        width: r - l + 1,
        height: b - t + 1,
        centroid: [sx / n as f64, sy / n as f64],
    }
}

/// Flood fill from `params.seed` (see the module documentation); the seed is always inside.
pub fn flood_fill(
    img: &Image,
    params: &FloodParams,
    stop: Stop<'_>,
) -> Result<FloodFill, KernelError> {
    flood_check(img, params)?;
    let (w, h) = img.dims();
    let ch = img.channels();
    let px = |i: usize| &img.data()[i * ch..(i + 1) * ch];
    let seed = params.seed.1 * w + params.seed.0;
    let mut mask = vec![false; w * h];
    mask[seed] = true;
    let mut stack = vec![seed];
    let offs = offsets(params.connectivity);
    let mut popped = 0usize;
    while let Some(p) = stack.pop() {
        popped += 1;
        if popped.is_multiple_of(65536) {
            stop.check()?;
        }
        let reference = match params.range {
            FloodRange::Fixed => px(seed),
            FloodRange::Floating => px(p),
        };
        let (x, y) = ((p % w) as i64, (p / w) as i64);
        for &(dx, dy) in offs {
            let (qx, qy) = (x + dx, y + dy);
            if qx < 0 || qy < 0 || qx >= w as i64 || qy >= h as i64 {
                continue;
            }
            let q = qy as usize * w + qx as usize;
            if !mask[q] && within(reference, px(q), params.lower, params.upper) {
                mask[q] = true;
                stack.push(q);
            }
        }
    }
    let stats = region_stats(&mask, w);
    Ok(FloodFill { mask, stats })
}

/// [`flood_fill`] by sweeping the image until no pixel joins: slow, obviously right, for tests.
pub fn flood_fill_reference(img: &Image, params: &FloodParams) -> Result<Vec<bool>, KernelError> {
    flood_check(img, params)?;
    let (w, h) = img.dims();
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
