//! Circles by gradient-directed voting (OpenCV's `HOUGH_GRADIENT` scheme).
//!
//! 3x3 Sobel gradients (scaled by 1/8, so a unit step gives magnitude 0.5), edges =
//! gradient-magnitude maxima along the gradient direction with magnitude `>= edge_threshold`.
//! Each edge pixel votes for centres along its gradient line, both ways, at distances
//! `min_radius ..= max_radius` (1 px steps). Centre candidates are 4-neighbour local maxima of
//! the 3x3-summed accumulator with at least `threshold` votes, strongest first; for each, a
//! histogram of the distances to edge pixels whose gradient is radial (within 30 degrees) picks
//! the radius with the largest circumference coverage; the circle is refined by an algebraic
//! least-squares fit to its supporting edge pixels (within 1.5 px) and kept if it has at least
//! `threshold` supporting pixels, they cover at least `min_coverage` of the circumference
//! (`votes >= min_coverage * 2 pi r`), and it lies `min_dist` or more from every kept centre.
//!
//! The gradient is [`crate::kernels::filter::derivative`]'s Sobel (replicated borders) divided
//! by 8, and the direction sectors are Canny's ([`crate::kernels::features::edges::across_edge`])
//! on every gradient of 8-bit data; the tests check both. The direct 3x3 sums here add in
//! another order than the separable filter (results differ in the last bit) and the tie rule
//! differs from Canny's on the diagonals (`>` before and `>=` after, where Canny is strict on
//! both); both are kept because sharing them moves the detected circles (sub-pixel centres, at
//! times a circle more or less).

use std::f32::consts::PI;

use rayon::prelude::*;

use super::round_even;
use crate::kernels::cpu::{self, Isa};
use crate::kernels::range::Range;
use crate::kernels::{Image, KernelError, Stop};

/// A detected circle: centre `(x, y)` and radius in px.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HoughCircle {
    /// Centre column, px.
    pub x: f32,
    /// Centre row, px.
    pub y: f32,
    /// Radius, px.
    pub radius: f32,
    /// Edge pixels supporting the circle (within 1.5 px of it, gradient radial).
    pub votes: u32,
}

/// Settings of [`hough_circles`].
#[derive(Clone, Debug, PartialEq)]
pub struct HoughCirclesParams {
    /// Smallest radius searched, px (`1 ..= 4096`).
    pub min_radius: f32,
    /// Largest radius searched, px (`min_radius ..= 4096`).
    pub max_radius: f32,
    /// Smallest distance between two detected centres, px (`>= 0`).
    pub min_dist: f32,
    /// Votes a centre needs in the 3x3-summed accumulator, and edge pixels a circle needs on
    /// its rim (`>= 1`).
    pub threshold: u32,
    /// Sobel magnitude (1/8-scaled, image units per px) an edge pixel needs (`> 0`).
    pub edge_threshold: f32,
    /// Fraction of the circumference `2 pi r` a circle's supporting edge pixels must cover
    /// (`0 ..= 2`; a fully visible digital circle scores about 1).
    pub min_coverage: f32,
    /// At most this many circles (`1 ..= 10000`).
    pub max_circles: usize,
}

impl Default for HoughCirclesParams {
    fn default() -> Self {
        Self {
            min_radius: 5.0,
            max_radius: 100.0,
            min_dist: 10.0,
            threshold: 30,
            edge_threshold: 0.1,
            min_coverage: 0.4,
            max_circles: 100,
        }
    }
}

/// Accepted `min_radius` and `max_radius` (pixels); `max_radius` must also be at least
/// `min_radius`.
pub const RADIUS: Range = Range::closed(1.0, 4096.0);
/// Accepted `min_dist` between centres (pixels).
pub const MIN_DIST: Range = Range::closed(0.0, 1e6);
/// Accepted accumulator `threshold` (votes).
pub const VOTES: Range = Range::int(1, u32::MAX as i64);
/// Accepted gradient `edge_threshold` (strictly positive).
pub const CIRCLE_EDGE_THRESHOLD: Range = Range::above(0.0, 1e6);
/// Accepted `min_coverage` of a circle's perimeter.
pub const MIN_COVERAGE: Range = Range::closed(0.0, 2.0);
/// Accepted `max_circles`.
pub const MAX_CIRCLES: Range = Range::int(1, 10_000);

impl HoughCirclesParams {
    /// Checks every bounded field against its range (and `max_radius >= min_radius`).
    pub fn validate(&self) -> Result<(), KernelError> {
        RADIUS.check("min_radius", self.min_radius)?;
        RADIUS.check("max_radius", self.max_radius)?;
        if self.max_radius < self.min_radius {
            return Err(KernelError::invalid(
                "max_radius",
                format!(
                    "must be at least min_radius ({}), got {}",
                    self.min_radius, self.max_radius
                ),
            ));
        }
        MIN_DIST.check("min_dist", self.min_dist)?;
        VOTES.check("threshold", self.threshold)?;
        CIRCLE_EDGE_THRESHOLD.check("edge_threshold", self.edge_threshold)?;
        MIN_COVERAGE.check("min_coverage", self.min_coverage)?;
        MAX_CIRCLES.check("max_circles", self.max_circles)?;
        Ok(())
    }
}

/// An edge pixel with its unit gradient direction.
#[derive(Clone, Copy, Debug, PartialEq)]
struct EdgeDir {
    x: f32,
    y: f32,
    dx: f32,
    dy: f32,
}

/// Edge pixels in raster order, with the index of each row's first one: row `y`'s edges are
/// `list[rows[y]..rows[y + 1]]`, sorted by `x`.
struct Edges {
    list: Vec<EdgeDir>,
    rows: Vec<usize>,
}

impl Edges {
    /// In raster order, the edges `e` for which neither `|e.x - cx| > reach` nor
    /// `|e.y - cy| > reach` holds (in f32, as the callers test), and possibly a few more from
    /// the rows next to the window: the callers keep their own tests, so visiting these instead
    /// of every edge changes nothing but the time.
    fn near(&self, cx: f32, cy: f32, reach: f32) -> impl Iterator<Item = &EdgeDir> {
        let h = self.rows.len() - 1;
        // `as usize` saturates (negative and NaN to 0); one row of margin against rounding.
        let y0 = ((cy - reach).floor() - 1.0) as usize;
        let y1 = (((cy + reach).ceil() + 2.0) as usize).min(h);
        (y0.min(y1)..y1).flat_map(move |y| {
            let row = &self.list[self.rows[y]..self.rows[y + 1]];
            let a = row.partition_point(|e| e.x - cx < -reach);
            // `<=` is `!(>)` here: `cx` is finite (a vote centroid or a finite fit).
            let b = row.partition_point(|e| e.x - cx <= reach).max(a);
            &row[a..b]
        })
    }
}

/// `hypot(gx, gy)` as glibc computes it (the sum of squares and the root in f64, one rounding
/// to f32), vectorisable; `+inf` when either is infinite (also beside a NaN, as `hypot`).
#[inline(always)]
fn magnitude(gx: f32, gy: f32) -> f32 {
    let (x, y) = (gx as f64, gy as f64);
    let m = (x * x + y * y).sqrt() as f32;
    if gx.is_infinite() || gy.is_infinite() {
        f32::INFINITY
    } else {
        m
    }
}

/// One row of [`sobel`] and its [`magnitude`]: rows `a`, `b`, `c` are the source rows above,
/// at and below (already clamped), replicate borders in `x`.
#[inline(always)]
fn sobel_row(a: &[f32], b: &[f32], c: &[f32], rx: &mut [f32], ry: &mut [f32], rm: &mut [f32]) {
    let w = b.len();
    assert!(a.len() == w && c.len() == w && rx.len() == w && ry.len() == w && rm.len() == w);
    let mut at = |x: usize| {
        let l = x.saturating_sub(1);
        let r = (x + 1).min(w - 1);
        let gx = ((a[r] - a[l]) + 2.0 * (b[r] - b[l]) + (c[r] - c[l])) * 0.125;
        let gy = ((c[l] - a[l]) + 2.0 * (c[x] - a[x]) + (c[r] - a[r])) * 0.125;
        (rx[x], ry[x], rm[x]) = (gx, gy, magnitude(gx, gy));
    };
    at(0);
    if w == 1 {
        return;
    }
    at(w - 1);
    if w == 2 {
        return;
    }
    let n = w - 2;
    let (a0, a1, a2) = (&a[..n], &a[1..n + 1], &a[2..]);
    let (b0, b2) = (&b[..n], &b[2..]);
    let (c0, c1, c2) = (&c[..n], &c[1..n + 1], &c[2..]);
    let (ox, oy, om) = (&mut rx[1..n + 1], &mut ry[1..n + 1], &mut rm[1..n + 1]);
    for i in 0..n {
        let gx = ((a2[i] - a0[i]) + 2.0 * (b2[i] - b0[i]) + (c2[i] - c0[i])) * 0.125;
        let gy = ((c0[i] - a0[i]) + 2.0 * (c1[i] - a1[i]) + (c2[i] - a2[i])) * 0.125;
        ox[i] = gx;
        oy[i] = gy;
        om[i] = magnitude(gx, gy);
    }
}

/// The neighbour offset across the edge of gradient `(ax, ay)`, from its direction quantised
/// to four sectors of 45 degrees centred on the axes and diagonals: `(1, 0)` horizontal,
/// `(1, 1)` diagonal `\`, `(0, 1)` vertical, `(-1, 1)` diagonal `/`.
#[inline]
fn sector(ax: f32, ay: f32) -> (isize, isize) {
    let ang = ay.atan2(ax).rem_euclid(PI);
    match ((ang + PI / 8.0) / (PI / 4.0)) as usize % 4 {
        0 => (1, 0),
        1 => (1, 1),
        2 => (0, 1),
        _ => (-1, 1),
    }
}

/// [`sector`] without the arctangent: the folded direction `(u, v)`, `v >= 0`, against
/// `tan(pi / 8)` and `tan(3 pi / 8)`; within a relative `1e-4` of a sector boundary (far
/// wider than the rounding of either rule) it asks [`sector`] itself, so the answer is the
/// same on every gradient.
#[inline]
fn sector_fast(ax: f32, ay: f32) -> (isize, isize) {
    const TAN_PI_8: f32 = 0.414_213_57;
    const TAN_3PI_8: f32 = 2.414_213_6;
    let (u, v) = if ay < 0.0 { (-ax, -ay) } else { (ax, ay) };
    let au = u.abs();
    let d1 = v - TAN_PI_8 * au;
    let d3 = v - TAN_3PI_8 * au;
    let tol = 1e-4 * (au + v);
    // Tiny, huge or NaN gradients and those near a boundary take the exact rule.
    let clear = tol > 1e-30 && tol.is_finite() && d1.abs() > tol && d3.abs() > tol;
    if !clear {
        return sector(ax, ay);
    }
    if d1 < 0.0 {
        (1, 0)
    } else if d3 > 0.0 {
        (0, 1)
    } else if u > 0.0 {
        (1, 1)
    } else {
        (-1, 1)
    }
}

/// Rows per parallel task of the whole-image passes.
const BAND: usize = 32;

/// Edge pixels of the gray image of `img` (one channel, or the mean of the first three):
/// gradient-magnitude maxima along the (4-sector quantised) gradient direction, with
/// magnitude `>= t` (outside the image the magnitude is 0). One parallel pass over bands of
/// rows: each band makes its own gray rows, 3x3 [`sobel_row`]s and magnitudes (one or two
/// rows of margin recomputed beside the next band's), then keeps its maxima.
fn gradient_edges(img: &Image, t: f32, isa: Isa) -> Edges {
    let (w, h) = img.dims();
    let c = img.channels();
    let bands: Vec<(Vec<EdgeDir>, Vec<usize>)> = (0..h.div_ceil(BAND))
        .into_par_iter()
        .map(|band| {
            let (y0, y1) = (band * BAND, ((band + 1) * BAND).min(h));
            // Gray rows ga .. gb, Sobel rows sa .. sb.
            let (ga, gb) = (y0.saturating_sub(2), (y1 + 2).min(h));
            let (sa, sb) = (y0.saturating_sub(1), (y1 + 1).min(h));
            let gray = if c == 1 {
                Vec::new()
            } else {
                gray_rows(img, ga, gb, isa)
            };
            let (src, base) = if c == 1 {
                (img.data(), 0)
            } else {
                (gray.as_slice(), ga)
            };
            let row = |yy: usize| &src[(yy - base) * w..(yy - base + 1) * w];
            let n = (sb - sa) * w;
            let (mut gx, mut gy, mut mag) = (vec![0.0f32; n], vec![0.0f32; n], vec![0.0f32; n]);
            isa.run(
                #[inline(always)]
                || {
                    for (k, ((rx, ry), rm)) in gx
                        .chunks_exact_mut(w)
                        .zip(gy.chunks_exact_mut(w))
                        .zip(mag.chunks_exact_mut(w))
                        .enumerate()
                    {
                        let y = sa + k;
                        let (a, cc) = (row(y.saturating_sub(1)), row((y + 1).min(h - 1)));
                        sobel_row(a, row(y), cc, rx, ry, rm);
                    }
                },
            );
            let m = |x: isize, y: isize| {
                if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
                    0.0
                } else {
                    mag[(y as usize - sa) * w + x as usize]
                }
            };
            let mut out = Vec::new();
            let mut starts = Vec::with_capacity(y1 - y0);
            for y in y0..y1 {
                starts.push(out.len());
                let off = (y - sa) * w;
                for (x, &v) in mag[off..off + w].iter().enumerate() {
                    if v < t || v == 0.0 {
                        continue;
                    }
                    let (ax, ay) = (gx[off + x], gy[off + x]);
                    let (ox, oy) = sector_fast(ax, ay);
                    let (xi, yi) = (x as isize, y as isize);
                    if v > m(xi - ox, yi - oy) && v >= m(xi + ox, yi + oy) {
                        out.push(EdgeDir {
                            x: x as f32,
                            y: y as f32,
                            dx: ax / v,
                            dy: ay / v,
                        });
                    }
                }
            }
            (out, starts)
        })
        .collect();
    let mut list = Vec::with_capacity(bands.iter().map(|b| b.0.len()).sum());
    let mut rows = Vec::with_capacity(h + 1);
    for (edges, starts) in bands {
        rows.extend(starts.iter().map(|s| s + list.len()));
        list.extend_from_slice(&edges);
    }
    rows.push(list.len());
    Edges { list, rows }
}

/// Rows `a .. b` of the channel mean (of the first three channels) of a multi-channel
/// image: [`Image::to_gray_mean`]'s sums, `((p0 + p1) + p2) / 3` (`(p0 + p1) / 2` for two
/// channels), on the `isa` tier with the channel count fixed where it can be.
fn gray_rows(img: &Image, a: usize, b: usize, isa: Isa) -> Vec<f32> {
    let (w, c) = (img.width(), img.channels());
    let src = &img.data()[a * w * c..b * w * c];
    let mut out = Vec::with_capacity((b - a) * w);
    isa.run(
        #[inline(always)]
        || match c {
            1 => out.extend_from_slice(src),
            2 => out.extend(src.chunks_exact(2).map(|px| (px[0] + px[1]) / 2.0)),
            3 => out.extend(src.chunks_exact(3).map(|px| (px[0] + px[1] + px[2]) / 3.0)),
            _ => out.extend(src.chunks_exact(c).map(|px| (px[0] + px[1] + px[2]) / 3.0)),
        },
    );
    out
}

fn validate_circles(img: &Image, p: &HoughCirclesParams) -> Result<(), KernelError> {
    if img.width() == 0 || img.height() == 0 {
        return Err(KernelError::invalid("image", "must not be empty"));
    }
    p.validate()?;
    Ok(())
}

/// The signed distances an edge votes at: `+rmin, +rmin + 1, ..` up to `rmax`, then the same
/// negated (each `sign * (rmin + k)` in f32).
fn ray_steps(rmin: f32, rmax: f32) -> Vec<f32> {
    let steps = (rmax - rmin).floor() as usize + 1;
    [1.0f32, -1.0]
        .into_iter()
        .flat_map(|sign| (0..steps).map(move |k| sign * (rmin + k as f32)))
        .collect()
}

/// The accumulator cell each step of `rs` from edge `e` lands in, `round_even` of
/// `e + r * (dx, dy)` (separate multiply and add: the same bits on every tier), or `outside`
/// when that lies off the `w x h` grid.
#[inline(always)]
fn ray_cells(e: &EdgeDir, rs: &[f32], w: usize, h: usize, outside: u32, cells: &mut [u32]) {
    let (wf, hf) = (w as f32, h as f32);
    for (o, &r) in cells.iter_mut().zip(rs) {
        let cx = round_even(e.x + r * e.dx);
        let cy = round_even(e.y + r * e.dy);
        let inside = cx >= 0.0 && cy >= 0.0 && cx < wf && cy < hf;
        let (cx, cy) = if inside { (cx, cy) } else { (0.0, 0.0) };
        // SAFETY: `cx`, `cy` are integers in `0 .. w` / `0 .. h` (or 0), which fit an i32.
        let (xi, yi) = unsafe { (cx.to_int_unchecked::<i32>(), cy.to_int_unchecked::<i32>()) };
        let cell = (yi as u32).wrapping_mul(w as u32).wrapping_add(xi as u32);
        *o = if inside { cell } else { outside };
    }
}

/// Gradient-directed centre votes: the sum over the returned accumulators of `acc[y * w + x]`
/// counts the edge rays through cell `(x, y)`. Edges split over the pool, one accumulator
/// each (with a spare last cell the rays leaving the grid count into, dropped at the end);
/// the cells of a ray computed on the `isa` tier. At least one accumulator (all zero without
/// edges).
fn vote_centres(
    edges: &[EdgeDir],
    w: usize,
    h: usize,
    rmin: f32,
    rmax: f32,
    isa: Isa,
) -> Vec<Vec<u32>> {
    let n = w * h;
    if n >= u32::MAX as usize || w >= 1 << 24 || h >= 1 << 24 {
        return vec![vote_centres_scalar(edges, w, h, rmin, rmax)];
    }
    let rs = ray_steps(rmin, rmax);
    let chunk = edges
        .len()
        .div_ceil(rayon::current_num_threads().max(1))
        .max(1);
    let mut parts: Vec<Vec<u32>> = edges
        .par_chunks(chunk)
        .map(|part| {
            let mut acc = vec![0u32; n + 1];
            let mut cells = vec![0u32; rs.len()];
            isa.run(
                #[inline(always)]
                || {
                    for e in part {
                        ray_cells(e, &rs, w, h, n as u32, &mut cells);
                        for &c in &cells {
                            acc[c as usize] += 1;
                        }
                    }
                },
            );
            acc.truncate(n);
            acc
        })
        .collect();
    if parts.is_empty() {
        parts.push(vec![0; n]);
    }
    parts
}

/// [`vote_centres`] one vote at a time (grids too large for 32-bit cell indices; the tests'
/// reference).
fn vote_centres_scalar(edges: &[EdgeDir], w: usize, h: usize, rmin: f32, rmax: f32) -> Vec<u32> {
    let steps = (rmax - rmin).floor() as usize + 1;
    let mut acc = vec![0u32; w * h];
    for e in edges {
        for sign in [1.0f32, -1.0] {
            for k in 0..steps {
                let r = sign * (rmin + k as f32);
                let cx = round_even(e.x + r * e.dx);
                let cy = round_even(e.y + r * e.dy);
                if cx >= 0.0 && cy >= 0.0 && (cx as usize) < w && (cy as usize) < h {
                    acc[cy as usize * w + cx as usize] += 1;
                }
            }
        }
    }
    acc
}

/// Centre candidates `(votes, x, y)`: cells of the 3x3 box sum (zero outside; votes scatter
/// over neighbouring cells by rounding) of the summed accumulators `parts` with at least
/// `threshold` votes, more than their left and upper and at least their right and lower
/// neighbours, strongest first, then by row, then by column. One parallel pass over bands of
/// rows, each summing the parts, the row and the column sums of its rows and a margin of two.
fn candidates(
    parts: &[Vec<u32>],
    w: usize,
    h: usize,
    threshold: u32,
    isa: Isa,
) -> Vec<(u32, usize, usize)> {
    let bands: Vec<Vec<(u32, usize, usize)>> = (0..h.div_ceil(BAND))
        .into_par_iter()
        .map(|band| {
            let (y0, y1) = (band * BAND, ((band + 1) * BAND).min(h));
            // Row sums of rows ha .. hb, box sums of rows ba .. bb.
            let (ha, hb) = (y0.saturating_sub(2), (y1 + 2).min(h));
            let (ba, bb) = (y0.saturating_sub(1), (y1 + 1).min(h));
            let mut hs = vec![0u32; (hb - ha) * w];
            let mut boxed = vec![0u32; (bb - ba) * w];
            let mut cell = vec![0u32; w];
            isa.run(
                #[inline(always)]
                || {
                    for (k, o) in hs.chunks_exact_mut(w).enumerate() {
                        let y = ha + k;
                        cell.copy_from_slice(&parts[0][y * w..(y + 1) * w]);
                        for p in &parts[1..] {
                            cell.iter_mut()
                                .zip(&p[y * w..(y + 1) * w])
                                .for_each(|(a, b)| *a += b);
                        }
                        for (x, o) in o.iter_mut().enumerate() {
                            let l = if x > 0 { cell[x - 1] } else { 0 };
                            let r = if x + 1 < w { cell[x + 1] } else { 0 };
                            *o = l + cell[x] + r;
                        }
                    }
                    for (k, o) in boxed.chunks_exact_mut(w).enumerate() {
                        let y = ba + k;
                        let at = |yy: usize| &hs[(yy - ha) * w..(yy - ha + 1) * w];
                        o.copy_from_slice(at(y));
                        if y > 0 {
                            o.iter_mut().zip(at(y - 1)).for_each(|(o, a)| *o += a);
                        }
                        if y + 1 < h {
                            o.iter_mut().zip(at(y + 1)).for_each(|(o, c)| *o += c);
                        }
                    }
                },
            );
            let b = |x: isize, y: isize| {
                if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
                    0
                } else {
                    boxed[(y as usize - ba) * w + x as usize]
                }
            };
            let mut out = Vec::new();
            for y in y0..y1 {
                let off = (y - ba) * w;
                let yi = y as isize;
                for (x, &v) in boxed[off..off + w].iter().enumerate() {
                    if v < threshold {
                        continue;
                    }
                    let x = x as isize;
                    if v > b(x - 1, yi)
                        && v >= b(x + 1, yi)
                        && v > b(x, yi - 1)
                        && v >= b(x, yi + 1)
                    {
                        out.push((v, x as usize, y));
                    }
                }
            }
            out
        })
        .collect();
    let mut cands = bands.concat();
    cands.sort_unstable_by(|p, q| q.0.cmp(&p.0).then(p.2.cmp(&q.2)).then(p.1.cmp(&q.1)));
    cands
}

/// Algebraic (Kasa) circle fit: minimises `sum (x^2 + y^2 + D x + E y + F)^2`; coordinates
/// relative to `(ox, oy)` for conditioning. `None` when degenerate.
fn fit_circle(pts: &[(f32, f32)], ox: f32, oy: f32) -> Option<(f32, f32, f32)> {
    if pts.len() < 3 {
        return None;
    }
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    let mut v = nalgebra::Vector3::<f64>::zeros();
    for &(x, y) in pts {
        let (x, y) = ((x - ox) as f64, (y - oy) as f64);
        let row = nalgebra::Vector3::new(x, y, 1.0);
        m += row * row.transpose();
        v -= row * (x * x + y * y);
    }
    let s = m.lu().solve(&v)?;
    let (cx, cy) = (-s[0] / 2.0, -s[1] / 2.0);
    let r2 = cx * cx + cy * cy - s[2];
    (r2 > 0.0 && r2.is_finite()).then(|| ((cx as f32) + ox, (cy as f32) + oy, r2.sqrt() as f32))
}

/// Edge pixels within `tol` px of the circle whose gradient is within 30 degrees of radial.
fn support<'a>(
    edges: impl Iterator<Item = &'a EdgeDir>,
    cx: f32,
    cy: f32,
    r: f32,
    tol: f32,
) -> Vec<(f32, f32)> {
    let cos30 = 0.866f32;
    edges
        .filter_map(|e| {
            let (vx, vy) = (e.x - cx, e.y - cy);
            if vx.abs() > r + tol || vy.abs() > r + tol {
                return None;
            }
            let d = magnitude(vx, vy);
            ((d - r).abs() <= tol && d > 0.0 && (vx * e.dx + vy * e.dy).abs() >= cos30 * d)
                .then_some((e.x, e.y))
        })
        .collect()
}

/// Detects circles in a gray image (several channels are averaged) by gradient-directed Hough
/// voting; see the module docs. Circles come strongest candidate first. Checks `stop` between
/// stages and per candidate.
pub fn hough_circles(
    img: &Image,
    params: &HoughCirclesParams,
    stop: Stop<'_>,
) -> Result<Vec<HoughCircle>, KernelError> {
    hough_circles_with(img, params, cpu::isa(), stop)
}

/// [`hough_circles`] with the vector loops on tier `isa` (every tier gives the same circles).
fn hough_circles_with(
    img: &Image,
    params: &HoughCirclesParams,
    isa: Isa,
    stop: Stop<'_>,
) -> Result<Vec<HoughCircle>, KernelError> {
    validate_circles(img, params)?;
    let (w, h) = img.dims();
    let edges = gradient_edges(img, params.edge_threshold, isa);
    stop.check()?;
    let (rmin, rmax) = (params.min_radius, params.max_radius);
    let parts = vote_centres(&edges.list, w, h, rmin, rmax, isa);
    stop.check()?;
    let a = |x: isize, y: isize| {
        if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
            0
        } else {
            let i = y as usize * w + x as usize;
            parts.iter().map(|p| p[i]).sum::<u32>()
        }
    };
    let cands = candidates(&parts, w, h, params.threshold, isa);
    let max_r = rmax.ceil() as usize + 2;
    let mut out: Vec<HoughCircle> = Vec::new();
    let far = |out: &[HoughCircle], x: f32, y: f32| {
        out.iter()
            .all(|c| (c.x - x).hypot(c.y - y) >= params.min_dist)
    };
    let mut hist = vec![0u32; max_r + 2];
    for &(_, cx, cy) in cands.iter().take(20 * params.max_circles) {
        stop.check()?;
        // Sub-pixel centre: vote centroid over the 3x3 cell neighbourhood.
        let (mut sx, mut sy, mut sw) = (0.0f32, 0.0f32, 0.0f32);
        for j in -1..=1isize {
            for k in -1..=1isize {
                let v = a(cx as isize + k, cy as isize + j) as f32;
                sx += v * (cx as isize + k) as f32;
                sy += v * (cy as isize + j) as f32;
                sw += v;
            }
        }
        let (px, py) = (sx / sw, sy / sw);
        if !far(&out, px, py) {
            continue;
        }
        // Radius histogram over radially oriented edge pixels, 1 px bins.
        hist.fill(0);
        for e in edges.near(px, py, rmax + 1.0) {
            let (vx, vy) = (e.x - px, e.y - py);
            if vx.abs() > rmax + 1.0 || vy.abs() > rmax + 1.0 {
                continue;
            }
            let d = magnitude(vx, vy);
            if d < rmin - 1.0 || d > rmax + 1.0 || (vx * e.dx + vy * e.dy).abs() < 0.866 * d {
                continue;
            }
            hist[(d.round() as usize).min(max_r + 1)] += 1;
        }
        // Best coverage: supporting pixels (3 bins) per unit circumference.
        let (mut best_r, mut best_score) = (0usize, 0.0f32);
        for r in (rmin.round() as usize).max(1)..=(rmax.round() as usize) {
            let n = hist[r - 1] + hist[r] + hist[r + 1];
            let score = n as f32 / r as f32;
            if n >= params.threshold && score > best_score {
                (best_r, best_score) = (r, score);
            }
        }
        if best_r == 0 {
            continue;
        }
        let support_of =
            |c: (f32, f32, f32)| support(edges.near(c.0, c.1, c.2 + 1.5), c.0, c.1, c.2, 1.5);
        // Refine: fit to the support, re-select, fit again.
        let mut circle = (px, py, best_r as f32);
        for _ in 0..2 {
            let pts = support_of(circle);
            match fit_circle(&pts, circle.0, circle.1) {
                Some(c)
                    if (c.0 - px).hypot(c.1 - py) <= 3.0 && (c.2 - best_r as f32).abs() <= 3.0 =>
                {
                    circle = c
                }
                _ => break,
            }
        }
        let votes = support_of(circle).len() as u32;
        if votes < params.threshold
            || (votes as f32) < params.min_coverage * 2.0 * PI * circle.2
            || circle.2 < rmin - 0.5
            || circle.2 > rmax + 0.5
            || !far(&out, circle.0, circle.1)
        {
            continue;
        }
        out.push(HoughCircle {
            x: circle.0,
            y: circle.1,
            radius: circle.2,
            votes,
        });
        if out.len() == params.max_circles {
            break;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::uniform;

    /// The detector as it was before the vectorised stages (one scan of every edge per
    /// candidate, libm `hypot`, `atan2` sectors, a 3x3 sum per cell): the reference the fast
    /// path must reproduce exactly.
    mod reference {
        use super::super::*;

        pub fn sobel(g: &Image) -> (Vec<f32>, Vec<f32>) {
            let (w, h) = g.dims();
            let d = g.data();
            let mut gx = vec![0.0f32; w * h];
            let mut gy = vec![0.0f32; w * h];
            for y in 0..h {
                let r = |yy: isize| {
                    let yy = yy.clamp(0, h as isize - 1) as usize;
                    &d[yy * w..(yy + 1) * w]
                };
                let (a, b, c) = (r(y as isize - 1), r(y as isize), r(y as isize + 1));
                for x in 0..w {
                    let l = x.saturating_sub(1);
                    let rr = (x + 1).min(w - 1);
                    gx[y * w + x] =
                        ((a[rr] - a[l]) + 2.0 * (b[rr] - b[l]) + (c[rr] - c[l])) * 0.125;
                    gy[y * w + x] = ((c[l] - a[l]) + 2.0 * (c[x] - a[x]) + (c[rr] - a[rr])) * 0.125;
                }
            }
            (gx, gy)
        }

        pub fn gradient_edges(g: &Image, t: f32) -> Vec<EdgeDir> {
            let (w, h) = g.dims();
            let (gx, gy) = sobel(g);
            let mag: Vec<f32> = gx.iter().zip(&gy).map(|(a, b)| a.hypot(*b)).collect();
            let m = |x: isize, y: isize| {
                if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
                    0.0
                } else {
                    mag[y as usize * w + x as usize]
                }
            };
            let mut out = Vec::new();
            for y in 0..h {
                for x in 0..w {
                    let i = y * w + x;
                    let v = mag[i];
                    if v < t || v == 0.0 {
                        continue;
                    }
                    let (ax, ay) = (gx[i], gy[i]);
                    let (ox, oy) = sector(ax, ay);
                    let (xi, yi) = (x as isize, y as isize);
                    if v > m(xi - ox, yi - oy) && v >= m(xi + ox, yi + oy) {
                        out.push(EdgeDir {
                            x: x as f32,
                            y: y as f32,
                            dx: ax / v,
                            dy: ay / v,
                        });
                    }
                }
            }
            out
        }

        pub fn hough_circles(img: &Image, params: &HoughCirclesParams) -> Vec<HoughCircle> {
            let gray = img.to_gray_mean();
            let (w, h) = gray.dims();
            let edges = gradient_edges(&gray, params.edge_threshold);
            let (rmin, rmax) = (params.min_radius, params.max_radius);
            let acc = vote_centres_scalar(&edges, w, h, rmin, rmax);
            let a = |x: isize, y: isize| {
                if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
                    0
                } else {
                    acc[y as usize * w + x as usize]
                }
            };
            let boxed: Vec<u32> = (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as isize, (i / w) as isize);
                    (-1..=1)
                        .flat_map(|j| (-1..=1).map(move |k| (k, j)))
                        .map(|(k, j)| a(x + k, y + j))
                        .sum()
                })
                .collect();
            let b = |x: isize, y: isize| {
                if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
                    0
                } else {
                    boxed[y as usize * w + x as usize]
                }
            };
            let mut cands = Vec::new();
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let v = b(x, y);
                    if v >= params.threshold
                        && v > b(x - 1, y)
                        && v >= b(x + 1, y)
                        && v > b(x, y - 1)
                        && v >= b(x, y + 1)
                    {
                        cands.push((v, x as usize, y as usize));
                    }
                }
            }
            cands.sort_by(|p, q| q.0.cmp(&p.0).then(p.2.cmp(&q.2)).then(p.1.cmp(&q.1)));
            let max_r = rmax.ceil() as usize + 2;
            let mut out: Vec<HoughCircle> = Vec::new();
            let far = |out: &[HoughCircle], x: f32, y: f32| {
                out.iter()
                    .all(|c| (c.x - x).hypot(c.y - y) >= params.min_dist)
            };
            for &(_, cx, cy) in cands.iter().take(20 * params.max_circles) {
                let (mut sx, mut sy, mut sw) = (0.0f32, 0.0f32, 0.0f32);
                for j in -1..=1isize {
                    for k in -1..=1isize {
                        let v = a(cx as isize + k, cy as isize + j) as f32;
                        sx += v * (cx as isize + k) as f32;
                        sy += v * (cy as isize + j) as f32;
                        sw += v;
                    }
                }
                let (px, py) = (sx / sw, sy / sw);
                if !far(&out, px, py) {
                    continue;
                }
                let mut hist = vec![0u32; max_r + 2];
                for e in &edges {
                    let (vx, vy) = (e.x - px, e.y - py);
                    if vx.abs() > rmax + 1.0 || vy.abs() > rmax + 1.0 {
                        continue;
                    }
                    let d = vx.hypot(vy);
                    if d < rmin - 1.0 || d > rmax + 1.0 || (vx * e.dx + vy * e.dy).abs() < 0.866 * d
                    {
                        continue;
                    }
                    hist[(d.round() as usize).min(max_r + 1)] += 1;
                }
                let (mut best_r, mut best_score) = (0usize, 0.0f32);
                for r in (rmin.round() as usize).max(1)..=(rmax.round() as usize) {
                    let n = hist[r - 1] + hist[r] + hist[r + 1];
                    let score = n as f32 / r as f32;
                    if n >= params.threshold && score > best_score {
                        (best_r, best_score) = (r, score);
                    }
                }
                if best_r == 0 {
                    continue;
                }
                let mut circle = (px, py, best_r as f32);
                for _ in 0..2 {
                    let pts = support(edges.iter(), circle.0, circle.1, circle.2, 1.5);
                    match fit_circle(&pts, circle.0, circle.1) {
                        Some(c)
                            if (c.0 - px).hypot(c.1 - py) <= 3.0
                                && (c.2 - best_r as f32).abs() <= 3.0 =>
                        {
                            circle = c
                        }
                        _ => break,
                    }
                }
                let votes = support(edges.iter(), circle.0, circle.1, circle.2, 1.5).len() as u32;
                if votes < params.threshold
                    || (votes as f32) < params.min_coverage * 2.0 * PI * circle.2
                    || circle.2 < rmin - 0.5
                    || circle.2 > rmax + 0.5
                    || !far(&out, circle.0, circle.1)
                {
                    continue;
                }
                out.push(HoughCircle {
                    x: circle.0,
                    y: circle.1,
                    radius: circle.2,
                    votes,
                });
                if out.len() == params.max_circles {
                    break;
                }
            }
            out
        }
    }

    /// Every stage and the whole detector equal the reference exactly, on every tier: odd
    /// sizes, 1-pixel and tiny images, borders, several channels, noisy discs.
    #[test]
    fn fast_stages_equal_the_reference_on_every_tier() {
        use crate::kernels::testutil::noise;
        let p = HoughCirclesParams {
            min_radius: 3.0,
            max_radius: 14.5,
            min_dist: 6.0,
            threshold: 8,
            edge_threshold: 0.02,
            max_circles: 50,
            ..Default::default()
        };
        let mut imgs = vec![
            Image::zeros(1, 1, 1),
            noise(1, 7, 1, 1),
            noise(9, 1, 1, 2),
            noise(2, 3, 1, 3),
            noise(3, 2, 3, 4),
            noise(17, 13, 1, 5),
            noise(61, 47, 3, 6),
        ];
        let mut d = discs(
            97,
            71,
            0.3,
            &[
                (30.2, 33.7, 11.0, 0.9),
                (70.0, 40.0, 8.4, 0.1),
                (95.0, 2.0, 9.0, 0.8),
            ],
        );
        let mut rng = uniform(9);
        for v in d.data_mut() {
            *v += 0.03 * (rng() - 0.5);
        }
        imgs.push(d);
        imgs.push(noise(23, 101, 3, 7));
        imgs.push(noise(40, 65, 1, 8));
        // Two and four channels: the gray rows' other channel counts.
        imgs.push(noise(19, 11, 2, 10));
        imgs.push(noise(21, 35, 4, 11));
        for img in &imgs {
            let gray = img.to_gray_mean();
            let (w, h) = gray.dims();
            let (rx, ry) = reference::sobel(&gray);
            let want = reference::gradient_edges(&gray, p.edge_threshold);
            let slow = vote_centres_scalar(&want, w, h, p.min_radius, p.max_radius);
            let ref_box: Vec<u32> = (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    let mut s = 0;
                    for yy in y.saturating_sub(1)..(y + 2).min(h) {
                        for xx in x.saturating_sub(1)..(x + 2).min(w) {
                            s += slow[yy * w + xx];
                        }
                    }
                    s
                })
                .collect();
            let b = |x: isize, y: isize| {
                if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
                    0
                } else {
                    ref_box[y as usize * w + x as usize]
                }
            };
            let mut ref_cands = Vec::new();
            for y in 0..h as isize {
                for x in 0..w as isize {
                    let v = b(x, y);
                    if v >= p.threshold
                        && v > b(x - 1, y)
                        && v >= b(x + 1, y)
                        && v > b(x, y - 1)
                        && v >= b(x, y + 1)
                    {
                        ref_cands.push((v, x as usize, y as usize));
                    }
                }
            }
            ref_cands.sort_by(|p, q| q.0.cmp(&p.0).then(p.2.cmp(&q.2)).then(p.1.cmp(&q.1)));
            for isa in cpu::available() {
                let (gx, gy, mag) = sobel_planes(&gray, isa);
                assert_eq!((&gx, &gy), (&rx, &ry), "{w}x{h} {isa:?}");
                for ((a, b), m) in gx.iter().zip(&gy).zip(&mag) {
                    assert_eq!(m.to_bits(), a.hypot(*b).to_bits(), "{a} {b}");
                }
                let edges = gradient_edges(img, p.edge_threshold, isa);
                assert_eq!(edges.list, want, "{w}x{h} {isa:?}");
                assert_eq!(edges.rows.len(), h + 1);
                for y in 0..h {
                    assert!(
                        edges.list[edges.rows[y]..edges.rows[y + 1]]
                            .iter()
                            .all(|e| e.y == y as f32)
                    );
                }
                let parts = vote_centres(&edges.list, w, h, p.min_radius, p.max_radius, isa);
                let fast: Vec<u32> = (0..w * h)
                    .map(|i| parts.iter().map(|q| q[i]).sum())
                    .collect();
                assert_eq!(fast, slow, "{w}x{h} {isa:?}");
                assert_eq!(
                    candidates(&parts, w, h, p.threshold, isa),
                    ref_cands,
                    "{w}x{h} {isa:?}"
                );
                let got = hough_circles_with(img, &p, isa, Stop::never()).unwrap();
                assert_eq!(got, reference::hough_circles(img, &p), "{w}x{h} {isa:?}");
            }
        }
    }

    /// [`sobel_row`] over every row (replicated borders): the gradient planes and magnitude.
    fn sobel_planes(g: &Image, isa: Isa) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let (w, h) = g.dims();
        let d = g.data();
        let (mut gx, mut gy, mut mag) = (vec![0.0; w * h], vec![0.0; w * h], vec![0.0; w * h]);
        let r = |yy: usize| &d[yy * w..(yy + 1) * w];
        for y in 0..h {
            let (a, c) = (r(y.saturating_sub(1)), r((y + 1).min(h - 1)));
            let span = y * w..(y + 1) * w;
            isa.run(|| {
                sobel_row(
                    a,
                    r(y),
                    c,
                    &mut gx[span.clone()],
                    &mut gy[span.clone()],
                    &mut mag[span.clone()],
                )
            });
        }
        (gx, gy, mag)
    }

    /// `magnitude` is libm's `hypot` bit for bit, non-finite inputs included.
    #[test]
    fn magnitude_is_hypot() {
        let mut rng = uniform(4);
        let special = [
            0.0f32,
            -0.0,
            1e-40,
            3.4e38,
            -3.4e38,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            1.0,
            0.125,
        ];
        for &a in &special {
            for &b in &special {
                let (m, r) = (magnitude(a, b), a.hypot(b));
                assert!(
                    m.to_bits() == r.to_bits() || (m.is_nan() && r.is_nan()),
                    "{a} {b}: {m} vs {r}"
                );
            }
        }
        for _ in 0..200_000 {
            let s = 10f32.powi((rng() * 12.0) as i32 - 6);
            let (a, b) = ((rng() - 0.5) * s, (rng() - 0.5) * s * rng());
            assert_eq!(magnitude(a, b).to_bits(), a.hypot(b).to_bits(), "{a} {b}");
        }
    }

    /// `sector_fast` is `sector` on random directions, on directions a hair from every
    /// boundary, and on the 8-bit Sobel grid (below).
    #[test]
    fn sector_fast_is_sector() {
        let mut rng = uniform(5);
        for _ in 0..200_000 {
            let s = 10f32.powi((rng() * 10.0) as i32 - 5);
            let (a, b) = ((rng() - 0.5) * s, (rng() - 0.5) * s);
            assert_eq!(sector_fast(a, b), sector(a, b), "{a} {b}");
        }
        for k in 0..16 {
            let base = PI / 8.0 * k as f32;
            for j in -50..=50 {
                let ang = base + j as f32 * 1e-6;
                let (a, b) = (ang.cos() * 3.0, ang.sin() * 3.0);
                assert_eq!(sector_fast(a, b), sector(a, b), "{a} {b}");
            }
        }
        for &(a, b) in &[
            (0.0f32, 1.0f32),
            (0.0, -1.0),
            (1.0, 0.0),
            (-1.0, 0.0),
            (-1.0, -0.0),
            (1e-38, 1e-38),
            (f32::NAN, 1.0),
            (f32::INFINITY, 1.0),
        ] {
            assert_eq!(sector_fast(a, b), sector(a, b), "{a} {b}");
        }
    }

    #[test]
    fn validates_and_cancels() {
        let img = Image::zeros(8, 8, 1);
        let bad = HoughCirclesParams {
            min_radius: 10.0,
            max_radius: 5.0,
            ..Default::default()
        };
        assert!(matches!(hough_circles(&img, &bad, Stop::never()),
            Err(KernelError::Invalid { ref field, .. }) if field == "max_radius"));
        let flag = std::sync::atomic::AtomicBool::new(true);
        assert_eq!(
            hough_circles(&img, &HoughCirclesParams::default(), Stop::new(&flag)),
            Err(KernelError::Cancelled)
        );
    }

    /// Anti-aliased discs (4x4 supersampling): `(cx, cy, r, value)` over `background`.
    fn discs(w: usize, h: usize, background: f32, d: &[(f32, f32, f32, f32)]) -> Image {
        Image::from_fn(w, h, 1, |x, y, _| {
            let mut v = background;
            for &(cx, cy, r, val) in d {
                let mut cover = 0.0;
                for j in 0..4 {
                    for i in 0..4 {
                        let px = x as f32 - 0.375 + 0.25 * i as f32;
                        let py = y as f32 - 0.375 + 0.25 * j as f32;
                        if (px - cx).hypot(py - cy) <= r {
                            cover += 1.0 / 16.0;
                        }
                    }
                }
                v = v * (1.0 - cover) + val * cover;
            }
            v
        })
    }

    /// Same operator as `filter::derivative`'s Sobel (replicated borders) over 8, up to rounding:
    /// wide rows take the separable filter's vector path, narrow ones its scalar tail.
    #[test]
    fn sobel_is_the_derivative_modules_over_8() {
        use crate::kernels::Padding;
        use crate::kernels::filter::derivative::{DerivativeOperator, gradient};
        use crate::kernels::testutil::noise;
        for (w, h, seed) in [(7, 5, 1), (64, 9, 2), (131, 40, 3)] {
            let img = noise(w, h, 1, seed);
            let (gx, gy, _) = sobel_planes(&img, cpu::isa());
            let g = gradient(
                &img,
                DerivativeOperator::Sobel,
                Padding::Replicate,
                Stop::never(),
            )
            .unwrap();
            for (ours, theirs) in [(&gx, &g.gx), (&gy, &g.gy)] {
                for (a, b) in ours.iter().zip(theirs.data()) {
                    assert!((a - b / 8.0).abs() <= 2e-7, "{w}x{h}: {a} vs {}", b / 8.0);
                }
            }
        }
    }

    /// The four sectors are Canny's on every gradient a 3x3 Sobel of 8-bit levels can take
    /// (integers up to 4 * 255 in magnitude, up to scale: both rules depend on the direction
    /// only).
    #[test]
    fn sectors_are_cannys_on_8bit_gradients() {
        use crate::kernels::features::edges::across_edge;
        for gy in -1020i32..=1020 {
            for gx in -1020i32..=1020 {
                if gx != 0 || gy != 0 {
                    let (x, y) = (gx as f32, gy as f32);
                    assert_eq!(sector(x, y), across_edge(x, y), "({gx}, {gy})");
                    assert_eq!(sector_fast(x, y), across_edge(x, y), "({gx}, {gy})");
                }
            }
        }
    }

    #[test]
    fn sobel_and_fit_basics() {
        // A unit horizontal ramp has gx = 1, gy = 0 inside.
        let g = Image::from_fn(6, 5, 1, |x, _, _| x as f32);
        let (gx, gy, _) = sobel_planes(&g, cpu::isa());
        assert!((gx[2 * 6 + 2] - 1.0).abs() < 1e-6 && gy[2 * 6 + 2].abs() < 1e-6);
        let pts: Vec<(f32, f32)> = (0..12)
            .map(|k| {
                let a = k as f32 * 0.5;
                (3.0 + 7.0 * a.cos(), -2.0 + 7.0 * a.sin())
            })
            .collect();
        let (cx, cy, r) = fit_circle(&pts, 0.0, 0.0).unwrap();
        assert!((cx - 3.0).abs() < 1e-3 && (cy + 2.0).abs() < 1e-3 && (r - 7.0).abs() < 1e-3);
    }

    #[test]
    fn finds_drawn_circles() {
        let truth = [
            (40.3, 50.7, 18.2, 0.85),
            (112.0, 58.5, 25.0, 0.8),
            (75.6, 98.2, 11.4, 0.05), // darker than the background
            (140.0, 110.0, 8.0, 0.9),
        ];
        let mut img = discs(170, 130, 0.4, &truth);
        let mut rng = uniform(3);
        for v in img.data_mut() {
            *v += 0.04 * (rng() + rng() + rng() - 1.5);
        }
        let p = HoughCirclesParams {
            min_radius: 6.0,
            max_radius: 30.0,
            min_dist: 15.0,
            threshold: 20,
            edge_threshold: 0.05,
            max_circles: 10,
            ..Default::default()
        };
        let found = hough_circles(&img, &p, Stop::never()).unwrap();
        for &(cx, cy, r, _) in &truth {
            let best = found
                .iter()
                .min_by(|a, b| {
                    (a.x - cx)
                        .hypot(a.y - cy)
                        .total_cmp(&(b.x - cx).hypot(b.y - cy))
                })
                .unwrap();
            let dc = (best.x - cx).hypot(best.y - cy);
            assert!(
                dc <= 1.5 && (best.radius - r).abs() <= 1.5,
                "circle ({cx}, {cy}, {r}): nearest {best:?} in {found:?}"
            );
        }
        assert_eq!(found.len(), truth.len(), "{found:?}");
    }
}
