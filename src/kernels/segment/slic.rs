//! SLIC superpixels (Achanta, Shaji, Smith, Lucchi, Fua, Süsstrunk, TPAMI 2012).
//!
//! Every pixel `p` has a feature vector `f_p`: its CIE L*a*b* colour (scikit-image's `rgb2lab`
//! of sRGB in [0, 1]; a gray image is taken as R = G = B, so only `L` varies) followed by any
//! extra channels (disparity, flow, a mask) multiplied by `feature_weight`. A cluster centre
//! `k` holds a mean feature `f_k` and a position `(x_k, y_k)`; the distance is
//!
//! `D(p, k) = |f_p - f_k|^2 + (m / S)^2 ((x_p - x_k)^2 + (y_p - y_k)^2)`
//!
//! with `m` the `compactness` (Lab units per grid step: larger is more regular; scikit-image's
//! `compactness` has the same meaning) and `S = sqrt(N / K)` the grid step for `K` centres on
//! `N` pixels.
//!
//! 1. Seeds: a `gx x gy` grid with `gx gy ~ segments` and `gx / gy ~ width / height`, centre of
//!    cell `(i, j)` at `((i + 1/2) W / gx, (j + 1/2) H / gy)`, each moved to the pixel of lowest
//!    gradient `|f(x+1,y) - f(x-1,y)|^2 + |f(x,y+1) - f(x,y-1)|^2` in its 3 x 3 neighbourhood.
//! 2. Assignment: each centre claims the pixels of its window `|x - x_k| <= W / gx`,
//!    `|y - y_k| <= H / gy` (2S x 2S) whose distance to it is the smallest so far (ties go to
//!    the lower centre index); a pixel no window covers keeps its previous label (the grid cell
//!    it started in).
//! 3. Update: each centre becomes the mean feature and position of its pixels (an empty centre
//!    stays). 2-3 repeat until no centre moved more than `tolerance` pixels, at most
//!    `max_iterations` times.
//! 4. Connectivity (4-neighbour): the label map is split into connected pieces. A cluster
//!    keeps its largest piece if it has at least `min_size_factor * N / K` pixels; every other
//!    piece is an orphan and, smallest first, joins the touching group (pieces merged so far)
//!    whose mean feature is closest to its own group's. Groups only ever join touching groups,
//!    so every superpixel is one 4-connected region, and there are at most as many as
//!    clusters. Labels are `0..count` in raster order of their first pixel.
//!
//! The assignment runs over horizontal bands of rows in parallel: each band visits the centres
//! in index order, so the result is the sequential one.

use rayon::prelude::*;

use crate::kernels::color::lab_planes;
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};

/// Accepted `segments` (labels are 16-bit in `png16`).
pub const SEGMENTS: Range = Range::int(1, 65535);
/// Accepted `compactness` (Lab units per grid step).
pub const COMPACTNESS: Range = Range::positive(1e4);
/// Accepted `max_iterations`.
pub const MAX_ITERATIONS: Range = Range::int(1, 100);
/// Accepted `tolerance` (pixels).
pub const TOLERANCE: Range = Range::closed(0.0, 100.0);
/// Accepted `min_size_factor`.
pub const MIN_SIZE_FACTOR: Range = Range::closed(0.0, 1.0);
/// Accepted `feature_weight`.
pub const FEATURE_WEIGHT: Range = Range::closed(0.0, 1e4);
/// Most extra feature channels.
pub const MAX_FEATURE_CHANNELS: usize = 16;

/// Settings of [`slic`].
#[derive(Debug, Clone, PartialEq)]
pub struct SlicParams {
    /// Requested number of superpixels `K` (in [`SEGMENTS`], at most the number of pixels).
    pub segments: usize,
    /// `m`, the weight of position against colour (in [`COMPACTNESS`]).
    pub compactness: f32,
    /// Most assignment/update rounds (in [`MAX_ITERATIONS`]).
    pub max_iterations: usize,
    /// Centres have settled when none moved more than this many pixels (in [`TOLERANCE`]).
    pub tolerance: f32,
    /// Regions smaller than this fraction of `N / K` are merged (in [`MIN_SIZE_FACTOR`]).
    pub min_size_factor: f32,
    /// Move seeds to the lowest gradient of their 3 x 3 neighbourhood.
    pub perturb_seeds: bool,
    /// Multiplier of the extra feature channels (in [`FEATURE_WEIGHT`]).
    pub feature_weight: f32,
}

impl Default for SlicParams {
    fn default() -> Self {
        Self {
            segments: 100,
            compactness: 10.0,
            max_iterations: 10,
            tolerance: 0.25,
            min_size_factor: 0.05,
            perturb_seeds: true,
            feature_weight: 1.0,
        }
    }
}

impl SlicParams {
    /// Checks every range (and `segments <= pixels`).
    pub fn validate(&self, pixels: usize) -> Result<(), KernelError> {
        SEGMENTS.check("segments", self.segments)?;
        if self.segments > pixels {
            return Err(KernelError::invalid(
                "segments",
                format!(
                    "must be at most the number of pixels ({pixels}), got {}",
                    self.segments
                ),
            ));
        }
        COMPACTNESS.check("compactness", self.compactness)?;
        MAX_ITERATIONS.check("max_iterations", self.max_iterations)?;
        TOLERANCE.check("tolerance", self.tolerance)?;
        MIN_SIZE_FACTOR.check("min_size_factor", self.min_size_factor)?;
        FEATURE_WEIGHT.check("feature_weight", self.feature_weight)?;
        Ok(())
    }
}

/// The result of [`slic`].
#[derive(Debug, Clone, PartialEq)]
pub struct Superpixels {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Label of each pixel, `0..count`, row-major.
    pub labels: Vec<u32>,
    /// Number of superpixels.
    pub count: usize,
    /// Mean of the input image's channels over each superpixel (`count` rows).
    pub means: Vec<Vec<f32>>,
    /// Mean `(x, y)` of each superpixel's pixels.
    pub centroids: Vec<[f32; 2]>,
    /// Pixels of each superpixel.
    pub areas: Vec<u32>,
    /// Assignment/update rounds run.
    pub iterations: usize,
}

/// Per-pixel features as planes (Lab, then the weighted extra channels).
struct Features {
    w: usize,
    h: usize,
    planes: Vec<Vec<f32>>,
}

impl Features {
    fn new(
        img: &Image,
        extra: Option<&Image>,
        weight: f32,
        stop: Stop<'_>,
    ) -> Result<Self, KernelError> {
        let (w, h) = img.dims();
        let [l, a, b] = lab_planes(img)?;
        let mut planes = vec![l, a, b];
        if let Some(f) = extra {
            if f.dims() != (w, h) {
                return Err(KernelError::invalid(
                    "features",
                    format!(
                        "must be the size of image ({w} x {h}), got {} x {}",
                        f.width(),
                        f.height()
                    ),
                ));
            }
            if f.channels() > MAX_FEATURE_CHANNELS {
                return Err(KernelError::invalid(
                    "features",
                    format!(
                        "holds at most {MAX_FEATURE_CHANNELS} channels, got {}",
                        f.channels()
                    ),
                ));
            }
            if f.data().iter().any(|v| !v.is_finite()) {
                return Err(KernelError::invalid(
                    "features",
                    "must be finite (no NaN or infinity)",
                ));
            }
            stop.check()?;
            for c in 0..f.channels() {
                let p = f.data()[c..]
                    .iter()
                    .step_by(f.channels())
                    .map(|v| v * weight)
                    .collect();
                planes.push(p);
            }
        }
        Ok(Self { w, h, planes })
    }

    fn dims(&self) -> usize {
        self.planes.len()
    }

    fn gradient(&self, x: usize, y: usize) -> f32 {
        let (w, h) = (self.w, self.h);
        let (xl, xr) = (x.saturating_sub(1), (x + 1).min(w - 1));
        let (yu, yd) = (y.saturating_sub(1), (y + 1).min(h - 1));
        self.planes
            .iter()
            .map(|p| {
                let dx = p[y * w + xr] - p[y * w + xl];
                let dy = p[yd * w + x] - p[yu * w + x];
                dx * dx + dy * dy
            })
            .sum()
    }
}

/// Cluster centres: `[x, y, f_0, f_1, ...]` per centre, `stride = 2 + features`.
#[derive(Clone, Debug)]
struct Centres {
    stride: usize,
    v: Vec<f32>,
}

impl Centres {
    fn len(&self) -> usize {
        self.v.len() / self.stride
    }
    fn get(&self, k: usize) -> &[f32] {
        &self.v[k * self.stride..(k + 1) * self.stride]
    }
}

/// The seed grid: `(gx, gy)` with `gx gy ~ k`, `gx / gy ~ w / h`.
fn grid(w: usize, h: usize, k: usize) -> (usize, usize) {
    let gx = ((k as f64 * w as f64 / h as f64).sqrt().round() as usize).clamp(1, k.min(w));
    let gy = ((k as f64 / gx as f64).round() as usize).clamp(1, h);
    (gx, gy)
}

/// Geometry shared by assignment and update.
#[derive(Clone, Copy, Debug)]
struct Geometry {
    /// Window half-widths (pixels).
    win_x: f32,
    win_y: f32,
    /// `(m / S)^2`.
    spatial: f32,
}

fn seeds(feat: &Features, gx: usize, gy: usize, perturb: bool) -> (Centres, Vec<u32>) {
    let (w, h) = (feat.w, feat.h);
    let stride = 2 + feat.dims();
    let mut v = Vec::with_capacity(gx * gy * stride);
    for j in 0..gy {
        for i in 0..gx {
            let cx = (((i as f64 + 0.5) * w as f64 / gx as f64) as usize).min(w - 1);
            let cy = (((j as f64 + 0.5) * h as f64 / gy as f64) as usize).min(h - 1);
            let (mut bx, mut by) = (cx, cy);
            if perturb {
                let mut best = feat.gradient(cx, cy);
                for yy in cy.saturating_sub(1)..=(cy + 1).min(h - 1) {
                    for xx in cx.saturating_sub(1)..=(cx + 1).min(w - 1) {
                        let g = feat.gradient(xx, yy);
                        if g < best {
                            (best, bx, by) = (g, xx, yy);
                        }
                    }
                }
            }
            v.push(bx as f32);
            v.push(by as f32);
            v.extend(feat.planes.iter().map(|p| p[by * w + bx]));
        }
    }
    // Initial labels: the grid cell of each pixel.
    let labels = (0..h)
        .flat_map(|y| {
            let j = (y * gy / h).min(gy - 1);
            (0..w).map(move |x| (j * gx + (x * gx / w).min(gx - 1)) as u32)
        })
        .collect();
    (Centres { stride, v }, labels)
}

/// The pixel range `[lo, hi]` within `|t - c| <= half` on `0..n` (empty when `lo > hi`).
#[inline]
fn span(c: f32, half: f32, n: usize) -> (usize, usize) {
    let lo = (c - half).ceil().max(0.0) as usize;
    let hi = (c + half).floor().min(n as f32 - 1.0);
    if hi < 0.0 {
        return (1, 0);
    }
    (lo, hi as usize)
}

/// Assignment by windows: `labels` keep their value where no window covers the pixel.
fn assign_windowed(
    feat: &Features,
    c: &Centres,
    g: Geometry,
    labels: &mut [u32],
    dist: &mut [f32],
    stop: Stop<'_>,
) -> Result<(), KernelError> {
    let (w, h) = (feat.w, feat.h);
    let bands = (rayon::current_num_threads() * 4).clamp(1, h);
    let band_rows = h.div_ceil(bands);
    let nd = feat.dims();
    labels
        .par_chunks_mut(band_rows * w)
        .zip(dist.par_chunks_mut(band_rows * w))
        .enumerate()
        .try_for_each(|(b, (lab, dis))| {
            dis.fill(f32::INFINITY);
            let y_begin = b * band_rows;
            let y_end = (y_begin + band_rows).min(h);
            for k in 0..c.len() {
                if k % 256 == 0 {
                    stop.check()?;
                }
                let ck = c.get(k);
                let (cx, cy) = (ck[0], ck[1]);
                let (y0, y1) = span(cy, g.win_y, h);
                let (y0, y1) = (y0.max(y_begin), y1.min(y_end.saturating_sub(1)));
                if y0 > y1 || y_end == 0 {
                    continue;
                }
                let (x0, x1) = span(cx, g.win_x, w);
                if x0 > x1 {
                    continue;
                }
                let kk = k as u32;
                for y in y0..=y1 {
                    let dy = y as f32 - cy;
                    let dy2 = g.spatial * dy * dy;
                    let row = y * w;
                    let local = (y - y_begin) * w;
                    let dr = &mut dis[local + x0..=local + x1];
                    let lr = &mut lab[local + x0..=local + x1];
                    if nd == 3 {
                        let (pl, pa, pb) = (
                            &feat.planes[0][row + x0..=row + x1],
                            &feat.planes[1][row + x0..=row + x1],
                            &feat.planes[2][row + x0..=row + x1],
                        );
                        let (fl, fa, fb) = (ck[2], ck[3], ck[4]);
                        let x0i = x0 as i32;
                        // Zipped slices of one length and branch-free selects: vectorised.
                        for (i, ((((dv, lv), &l), &a), &b)) in dr
                            .iter_mut()
                            .zip(lr.iter_mut())
                            .zip(pl)
                            .zip(pa)
                            .zip(pb)
                            .enumerate()
                        {
                            let dx = (x0i + i as i32) as f32 - cx;
                            let (el, ea, eb) = (l - fl, a - fa, b - fb);
                            let d = el * el + ea * ea + eb * eb + g.spatial * dx * dx + dy2;
                            let better = d < *dv;
                            *dv = if better { d } else { *dv };
                            *lv = if better { kk } else { *lv };
                        }
                    } else {
                        for (i, x) in (x0..=x1).enumerate() {
                            let dx = x as f32 - cx;
                            let mut e2 = 0.0f32;
                            for (p, f) in feat.planes.iter().zip(&ck[2..]) {
                                let e = p[row + x] - f;
                                e2 += e * e;
                            }
                            let d = e2 + g.spatial * dx * dx + dy2;
                            if d < dr[i] {
                                dr[i] = d;
                                lr[i] = kk;
                            }
                        }
                    }
                }
            }
            Ok(())
        })
}

/// The distance of [`assign_windowed`], one pixel and one centre (the references use it).
fn distance(feat: &Features, ck: &[f32], g: Geometry, x: usize, y: usize) -> f32 {
    let i = y * feat.w + x;
    let (dx, dy) = (x as f32 - ck[0], y as f32 - ck[1]);
    let mut e2 = 0.0f32;
    for (p, f) in feat.planes.iter().zip(&ck[2..]) {
        let e = p[i] - f;
        e2 += e * e;
    }
    // The summation order of the windowed paths, so both round alike.
    e2 + g.spatial * dx * dx + g.spatial * dy * dy
}

/// Assignment over every centre (no windows): the obviously-right reference.
fn assign_exhaustive(feat: &Features, c: &Centres, g: Geometry, labels: &mut [u32]) {
    for y in 0..feat.h {
        for x in 0..feat.w {
            let mut best = (f32::INFINITY, 0u32);
            for k in 0..c.len() {
                let d = distance(feat, c.get(k), g, x, y);
                if d < best.0 {
                    best = (d, k as u32);
                }
            }
            labels[y * feat.w + x] = best.1;
        }
    }
}

/// New centres: the mean position and feature of each label's pixels; returns the largest move.
fn update(feat: &Features, labels: &[u32], c: &mut Centres) -> f32 {
    let (w, h) = (feat.w, feat.h);
    let k = c.len();
    let stride = c.stride;
    // Sums of [x, y, f..., count] per centre, per band, in f64.
    let acc_len = stride + 1;
    let bands = (rayon::current_num_threads() * 2).clamp(1, h);
    let band_rows = h.div_ceil(bands);
    let sums = (0..h.div_ceil(band_rows))
        .into_par_iter()
        .map(|b| {
            let mut acc = vec![0.0f64; k * acc_len];
            // Runs of one label along a row are summed in f32 registers (at most a row of
            // values below a few hundred: well within f32), then added to the f64 sums.
            let mut run = vec![0.0f32; stride - 2];
            for y in b * band_rows..((b + 1) * band_rows).min(h) {
                let row = y * w;
                let mut x = 0;
                while x < w {
                    let l = labels[row + x];
                    let start = x;
                    run.iter_mut().for_each(|r| *r = 0.0);
                    while x < w && labels[row + x] == l {
                        for (r, p) in run.iter_mut().zip(&feat.planes) {
                            *r += p[row + x];
                        }
                        x += 1;
                    }
                    let n = (x - start) as f64;
                    let a = &mut acc[l as usize * acc_len..][..acc_len];
                    a[0] += n * (start + x - 1) as f64 / 2.0;
                    a[1] += n * y as f64;
                    for (s, r) in a[2..stride].iter_mut().zip(&run) {
                        *s += f64::from(*r);
                    }
                    a[stride] += n;
                }
            }
            acc
        })
        .reduce_with(|mut a, b| {
            a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
            a
        })
        .unwrap_or_default();
    let mut moved = 0.0f32;
    for j in 0..k {
        let a = &sums[j * acc_len..(j + 1) * acc_len];
        let n = a[stride];
        if n == 0.0 {
            continue;
        }
        let cj = &mut c.v[j * stride..(j + 1) * stride];
        let (nx, ny) = ((a[0] / n) as f32, (a[1] / n) as f32);
        moved = moved.max((nx - cj[0]).abs().max((ny - cj[1]).abs()));
        cj[0] = nx;
        cj[1] = ny;
        for (v, s) in cj[2..].iter_mut().zip(&a[2..stride]) {
            *v = (s / n) as f32;
        }
    }
    moved
}

/// Splits the label map into 4-connected pieces and merges the orphans (step 4 of the module
/// documentation); returns the new labels and their count.
fn enforce_connectivity(feat: &Features, labels: &[u32], min_size: usize) -> (Vec<u32>, usize) {
    let (w, h) = (feat.w, feat.h);
    let n = w * h;
    let nd = feat.dims();
    const NONE: u32 = u32::MAX;
    // 1. Pieces: 4-connected runs of one label, numbered in raster order.
    let mut piece = vec![NONE; n];
    let mut size: Vec<usize> = Vec::new();
    let mut cluster: Vec<u32> = Vec::new();
    let mut stack: Vec<usize> = Vec::new();
    for start in 0..n {
        if piece[start] != NONE {
            continue;
        }
        let id = size.len() as u32;
        let lab = labels[start];
        piece[start] = id;
        stack.push(start);
        let mut count = 0;
        while let Some(i) = stack.pop() {
            count += 1;
            let (x, y) = (i % w, i / w);
            let mut visit = |j: usize| {
                if labels[j] == lab && piece[j] == NONE {
                    piece[j] = id;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
        size.push(count);
        cluster.push(lab);
    }
    let pieces = size.len();
    // 2. The main piece of each cluster: its largest, if not too small.
    let clusters = cluster.iter().map(|&c| c as usize + 1).max().unwrap_or(0);
    let mut main = vec![NONE; clusters];
    for p in 0..pieces {
        let m = &mut main[cluster[p] as usize];
        if *m == NONE || size[p] > size[*m as usize] {
            *m = p as u32;
        }
    }
    let kept: Vec<bool> = (0..pieces)
        .map(|p| main[cluster[p] as usize] == p as u32 && size[p] >= min_size)
        .collect();
    if kept.iter().all(|&k| k) {
        return (piece, pieces);
    }
    // 3. Feature sums and adjacency of the pieces.
    let mut sums = vec![0.0f64; pieces * nd];
    for (i, &p) in piece.iter().enumerate() {
        for (s, plane) in sums[p as usize * nd..][..nd].iter_mut().zip(&feat.planes) {
            *s += f64::from(plane[i]);
        }
    }
    let mut pairs: Vec<(u32, u32)> = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let p = piece[i];
            if x + 1 < w && piece[i + 1] != p {
                pairs.push((p, piece[i + 1]));
                pairs.push((piece[i + 1], p));
            }
            if y + 1 < h && piece[i + w] != p {
                pairs.push((p, piece[i + w]));
                pairs.push((piece[i + w], p));
            }
        }
    }
    pairs.sort_unstable();
    pairs.dedup();
    let mut first = vec![0usize; pieces + 1];
    for &(p, _) in &pairs {
        first[p as usize + 1] += 1;
    }
    for p in 0..pieces {
        first[p + 1] += first[p];
    }
    // 4. Orphans, smallest first, join the touching group of the closest mean feature.
    let mut parent: Vec<u32> = (0..pieces as u32).collect();
    let mut total = size.clone();
    fn root(parent: &mut [u32], mut i: u32) -> u32 {
        while parent[i as usize] != i {
            parent[i as usize] = parent[parent[i as usize] as usize];
            i = parent[i as usize];
        }
        i
    }
    let mut orphans: Vec<u32> = (0..pieces as u32).filter(|&p| !kept[p as usize]).collect();
    orphans.sort_by_key(|&p| (size[p as usize], p));
    for o in orphans {
        let ro = root(&mut parent, o);
        let mean_o: Vec<f64> = sums[ro as usize * nd..][..nd]
            .iter()
            .map(|s| s / total[ro as usize] as f64)
            .collect();
        let mut best: Option<(f64, u32)> = None;
        for &(_, q) in &pairs[first[o as usize]..first[o as usize + 1]] {
            let rq = root(&mut parent, q);
            if rq == ro {
                continue;
            }
            let t = total[rq as usize] as f64;
            let d: f64 = sums[rq as usize * nd..][..nd]
                .iter()
                .zip(&mean_o)
                .map(|(s, m)| (s / t - m).powi(2))
                .sum();
            if best.is_none_or(|(bd, br)| d < bd || (d == bd && rq < br)) {
                best = Some((d, rq));
            }
        }
        if let Some((_, rq)) = best {
            parent[ro as usize] = rq;
            total[rq as usize] += total[ro as usize];
            for k in 0..nd {
                sums[rq as usize * nd + k] += sums[ro as usize * nd + k];
            }
        }
    }
    // 5. Number the groups in raster order of their first pixel.
    let mut label_of = vec![NONE; pieces];
    let mut count = 0u32;
    let mut out = vec![0u32; n];
    for (o, &p) in out.iter_mut().zip(&piece) {
        let r = root(&mut parent, p) as usize;
        if label_of[r] == NONE {
            label_of[r] = count;
            count += 1;
        }
        *o = label_of[r];
    }
    (out, count as usize)
}

/// Means, centroids and areas of `labels` over `img`'s channels.
fn statistics(
    img: &Image,
    labels: &[u32],
    count: usize,
) -> (Vec<Vec<f32>>, Vec<[f32; 2]>, Vec<u32>) {
    let (w, ch) = (img.width(), img.channels());
    let mut sums = vec![0.0f64; count * (ch + 2)];
    let mut areas = vec![0u32; count];
    for (i, (&l, px)) in labels.iter().zip(img.data().chunks_exact(ch)).enumerate() {
        let s = &mut sums[l as usize * (ch + 2)..][..ch + 2];
        s[0] += (i % w) as f64;
        s[1] += (i / w) as f64;
        for (a, v) in s[2..].iter_mut().zip(px) {
            *a += f64::from(*v);
        }
        areas[l as usize] += 1;
    }
    let mut means = Vec::with_capacity(count);
    let mut centroids = Vec::with_capacity(count);
    for (k, &a) in areas.iter().enumerate() {
        let s = &sums[k * (ch + 2)..][..ch + 2];
        let n = f64::from(a.max(1));
        centroids.push([(s[0] / n) as f32, (s[1] / n) as f32]);
        means.push(s[2..].iter().map(|v| (v / n) as f32).collect());
    }
    (means, centroids, areas)
}

/// How [`run`] assigns pixels.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Assign {
    Windowed,
    Exhaustive,
}

fn run(
    img: &Image,
    features: Option<&Image>,
    params: &SlicParams,
    assign: Assign,
    stop: Stop<'_>,
) -> Result<Superpixels, KernelError> {
    let (w, h) = img.dims();
    if w == 0 || h == 0 {
        return Err(KernelError::invalid("image", "is empty"));
    }
    params.validate(w * h)?;
    if img.data().iter().any(|v| !v.is_finite()) {
        return Err(KernelError::invalid(
            "image",
            "must be finite (no NaN or infinity)",
        ));
    }
    let feat = Features::new(img, features, params.feature_weight, stop)?;
    stop.check()?;
    let (gx, gy) = grid(w, h, params.segments);
    let step = ((w * h) as f32 / (gx * gy) as f32).sqrt();
    let m = params.compactness;
    let g = Geometry {
        win_x: w as f32 / gx as f32,
        win_y: h as f32 / gy as f32,
        spatial: (m / step) * (m / step),
    };
    let (mut c, mut labels) = seeds(&feat, gx, gy, params.perturb_seeds);
    let mut dist = vec![0.0f32; w * h];
    let mut iterations = 0;
    for _ in 0..params.max_iterations {
        stop.check()?;
        match assign {
            Assign::Windowed => assign_windowed(&feat, &c, g, &mut labels, &mut dist, stop)?,
            Assign::Exhaustive => assign_exhaustive(&feat, &c, g, &mut labels),
        }
        iterations += 1;
        stop.check()?;
        if update(&feat, &labels, &mut c) <= params.tolerance {
            break;
        }
    }
    stop.check()?;
    let min_size = (f64::from(params.min_size_factor) * (w * h) as f64 / (gx * gy) as f64) as usize;
    let (labels, count) = enforce_connectivity(&feat, &labels, min_size);
    let (means, centroids, areas) = statistics(img, &labels, count);
    Ok(Superpixels {
        width: w,
        height: h,
        labels,
        count,
        means,
        centroids,
        areas,
        iterations,
    })
}

/// SLIC superpixels of a gray or RGB image (values in [0, 1], sRGB), with optional extra
/// feature channels of the image's size; see the module documentation for the maths.
pub fn slic(
    img: &Image,
    features: Option<&Image>,
    params: &SlicParams,
    stop: Stop<'_>,
) -> Result<Superpixels, KernelError> {
    run(img, features, params, Assign::Windowed, stop)
}

/// [`slic`] assigning every pixel to its nearest centre over all centres (no windows): slow,
/// obviously right, for tests.
pub fn slic_reference(
    img: &Image,
    features: Option<&Image>,
    params: &SlicParams,
) -> Result<Superpixels, KernelError> {
    run(img, features, params, Assign::Exhaustive, Stop::never())
}

/// Thin superpixel boundaries: pixel `(x, y)` is on a boundary when its right or lower
/// neighbour has another label.
pub fn boundary_mask(labels: &[u32], width: usize, height: usize) -> Vec<bool> {
    let mut out = vec![false; labels.len()];
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            out[i] = (x + 1 < width && labels[i + 1] != labels[i])
                || (y + 1 < height && labels[i + width] != labels[i]);
        }
    }
    out
}

/// The image (gray replicated to RGB) with superpixel boundaries ([`boundary_mask`]) painted
/// in `color` (RGB in [0, 1]).
pub fn overlay(img: &Image, labels: &[u32], color: [f32; 3]) -> Result<Image, KernelError> {
    let (w, h) = img.dims();
    super::check_labels(labels, w, h)?;
    let ch = img.channels();
    let edge = boundary_mask(labels, w, h);
    let mut out = Image::zeros(w, h, 3);
    for (i, (o, px)) in out
        .data_mut()
        .chunks_exact_mut(3)
        .zip(img.data().chunks_exact(ch))
        .enumerate()
    {
        if edge[i] {
            o.copy_from_slice(&color);
        } else if ch >= 3 {
            o.copy_from_slice(&px[..3]);
        } else {
            o.fill(px[0]);
        }
    }
    Ok(out)
}

/// Estimated peak memory (bytes) of [`slic`] on a `width x height` image of `channels` channels
/// with `feature_channels` extra feature channels: the CIELAB (or feature) planes (f32), the
/// label and distance planes (4 bytes each), the connectivity pass's queue and new labels
/// (8), the boundary and overlay images, and the per-segment sums (small beside them).
pub fn peak_bytes(width: usize, height: usize, channels: usize, feature_channels: usize) -> u64 {
    let px = (width as u64).saturating_mul(height as u64);
    let per_px = 4 * (channels.max(3) + feature_channels.min(MAX_FEATURE_CHANNELS)) as u64
        + 4
        + 4
        + 8
        + 1
        + 4 * 3;
    px.saturating_mul(per_px)
}

#[cfg(test)]
pub(crate) mod testing {
    //! The assignment steps, exposed to the family's tests.
    use super::*;

    /// Windowed and exhaustive labels of one assignment from random centres, and whether the
    /// exhaustive winner's window covers each pixel.
    pub fn one_assignment(
        img: &Image,
        k: usize,
        m: f32,
        seed: u64,
    ) -> (Vec<u32>, Vec<u32>, Vec<bool>) {
        let feat = Features::new(img, None, 1.0, Stop::never()).unwrap();
        let (w, h) = img.dims();
        let (gx, gy) = grid(w, h, k);
        let step = ((w * h) as f32 / (gx * gy) as f32).sqrt();
        let g = Geometry {
            win_x: w as f32 / gx as f32,
            win_y: h as f32 / gy as f32,
            spatial: (m / step) * (m / step),
        };
        let (mut c, init) = seeds(&feat, gx, gy, false);
        let mut u = crate::kernels::testutil::uniform(seed);
        for j in 0..c.len() {
            let cj = &mut c.v[j * c.stride..(j + 1) * c.stride];
            cj[0] = (cj[0] + (u() - 0.5) * g.win_x).clamp(0.0, w as f32 - 1.0);
            cj[1] = (cj[1] + (u() - 0.5) * g.win_y).clamp(0.0, h as f32 - 1.0);
            for f in &mut cj[2..] {
                *f += (u() - 0.5) * 20.0;
            }
        }
        let mut win = init.clone();
        let mut dist = vec![0.0; w * h];
        assign_windowed(&feat, &c, g, &mut win, &mut dist, Stop::never()).unwrap();
        let mut all = init;
        assign_exhaustive(&feat, &c, g, &mut all);
        let covered = all
            .iter()
            .enumerate()
            .map(|(i, &k)| {
                let ck = c.get(k as usize);
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                (x - ck[0]).abs() <= g.win_x && (y - ck[1]).abs() <= g.win_y
            })
            .collect();
        (win, all, covered)
    }
}
