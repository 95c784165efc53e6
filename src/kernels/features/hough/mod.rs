//! Hough transforms: straight lines (rho/theta accumulator) and circles (gradient-directed voting,
//! OpenCV's `HOUGH_GRADIENT` scheme), plus overlay drawing.
//!
//! Coordinates follow [`Image`] and OpenCV: `x` to the right, `y` down, origin at the centre of the
//! top-left pixel, so pixel `(col, row)` sits at `(x, y) = (col, row)`.
//!
//! **Lines** (`cv2.HoughLines` conventions): a line is `x cos(theta) + y sin(theta) = rho`, with
//! `theta` in `[0, pi)` (the normal's angle from the x axis, towards y) and `rho` signed (px).
//! Every edge pixel votes once per angle `theta_n = n * theta_res` in the cell
//! `r = round((x cos theta_n + y sin theta_n) / rho_res) + (numrho - 1) / 2`, with
//! `numrho = round((2 (w + h) + 1) / rho_res)` (ties to even); cell `r` means `rho = (r - (numrho - 1) / 2) *
//! rho_res`. Peaks are OpenCV's 4-neighbour local maxima with `votes > threshold`, then a greedy
//! non-maximum suppression in `(rho, theta)` (strongest first; a peak within `nms_rho` px and
//! `nms_theta` rad of a kept line is dropped, also across the `theta = 0 / pi` seam where `(rho,
//! theta)` and `(-rho, theta - pi)` are the same line).
//!
//! **Circles**: 3x3 Sobel gradients (scaled by 1/8, so a unit step gives magnitude 0.5), edges =
//! gradient-magnitude maxima along the gradient direction with magnitude `>= edge_threshold`.
//! Each edge pixel votes for centres along its gradient line, both ways, at distances
//! `min_radius ..= max_radius` (1 px steps). Centre candidates are 4-neighbour local maxima of
//! the 3x3-summed accumulator with at least `threshold` votes, strongest first; for each, a
//! histogram of the distances to edge pixels whose gradient is radial (within 30 degrees) picks
//! the radius with the largest circumference coverage; the circle is refined by an algebraic
//! least-squares fit to its supporting edge pixels (within 1.5 px) and kept if it has at least
//! `threshold` supporting pixels, they cover at least `min_coverage` of the circumference
//! (`votes >= min_coverage * 2 pi r`), and it lies `min_dist` or more from every kept centre.

use std::f32::consts::PI;

use rayon::prelude::*;

use crate::kernels::{Image, KernelError, Stop};

/// A detected line `x cos(theta) + y sin(theta) = rho` (px, rad; `theta` in `[0, pi)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HoughLine {
    /// Signed distance from the origin (top-left pixel centre), px.
    pub rho: f32,
    /// Angle of the line's normal, rad, in `[0, pi)`.
    pub theta: f32,
    /// Accumulator votes (edge pixels on the line).
    pub votes: u32,
}

/// Result of [`hough_lines`].
#[derive(Clone, Debug, PartialEq)]
pub struct HoughLines {
    /// Lines, strongest first.
    pub lines: Vec<HoughLine>,
    /// The vote accumulator when requested: width `numrho` (rho cells), height `numangle`
    /// (theta cells), one channel, votes as floats.
    pub accumulator: Option<Image>,
}

/// Settings of [`hough_lines`].
#[derive(Clone, Debug, PartialEq)]
pub struct HoughLinesParams {
    /// Rho resolution, px (`0.1 ..= 100`).
    pub rho: f32,
    /// Theta resolution, rad (`0.0001 ..= pi / 2`).
    pub theta: f32,
    /// A line needs more than this many votes (as `cv2.HoughLines`'s `threshold`).
    pub threshold: u32,
    /// At most this many lines are returned (`1 ..= 10000`).
    pub max_lines: usize,
    /// A pixel is an edge when its value (channel mean) is above this.
    pub edge_threshold: f32,
    /// Non-maximum suppression radius in rho, px (`>= 0`; 0 keeps every local maximum).
    pub nms_rho: f32,
    /// Non-maximum suppression radius in theta, rad (`>= 0`).
    pub nms_theta: f32,
    /// Also return the accumulator.
    pub return_accumulator: bool,
}

impl Default for HoughLinesParams {
    fn default() -> Self {
        Self {
            rho: 1.0,
            theta: PI / 180.0,
            threshold: 50,
            max_lines: 100,
            edge_threshold: 0.5,
            nms_rho: 5.0,
            nms_theta: 3.0 * PI / 180.0,
            return_accumulator: false,
        }
    }
}

/// Accumulator geometry, as OpenCV computes it.
#[derive(Clone, Copy, Debug)]
struct LineGrid {
    numangle: usize,
    numrho: usize,
}

impl LineGrid {
    fn new(w: usize, h: usize, rho: f32, theta: f32) -> Self {
        let (rho, theta) = (rho as f64, theta as f64);
        let mut numangle = (std::f64::consts::PI / theta).floor() as usize + 1;
        if numangle > 1
            && (std::f64::consts::PI - (numangle - 1) as f64 * theta).abs() < theta / 2.0
        {
            numangle -= 1;
        }
        let numrho = (((2 * (w + h) + 1) as f64 / rho).round_ties_even() as usize).max(1);
        Self { numangle, numrho }
    }

    /// `(cos theta_n / rho, sin theta_n / rho)` per angle, rounded as OpenCV does (the angle
    /// accumulated in f32, the trigonometry in f64), so votes match `cv2.HoughLines` exactly.
    fn table(&self, rho: f32, theta: f32) -> Vec<(f32, f32)> {
        let irho = 1.0 / rho;
        let mut ang = 0.0f32;
        (0..self.numangle)
            .map(|_| {
                let a = ang as f64;
                ang += theta;
                (
                    (a.cos() * irho as f64) as f32,
                    (a.sin() * irho as f64) as f32,
                )
            })
            .collect()
    }

    fn offset(&self) -> i64 {
        (self.numrho as i64 - 1) / 2
    }
}

/// Rounds to the nearest integer, ties to even (as `cvRound`), for `|v| < 2^22`: adding and
/// subtracting `1.5 * 2^23` leaves no fraction bits. Much faster than `f32::round_ties_even`
/// on baseline x86-64 (no SSE4.1 `roundss`).
#[inline(always)]
fn round_even(v: f32) -> f32 {
    const MAGIC: f32 = 12_582_912.0;
    (v + MAGIC) - MAGIC
}

/// Pixels whose channel mean is above `t`, as `(x, y)`.
fn edge_points(img: &Image, t: f32) -> Vec<(f32, f32)> {
    let cn = img.channels();
    let mut pts = Vec::new();
    for y in 0..img.height() {
        for (x, px) in img.row(y).chunks_exact(cn).enumerate() {
            let v = if cn == 1 {
                px[0]
            } else {
                px.iter().sum::<f32>() / cn as f32
            };
            if v > t {
                pts.push((x as f32, y as f32));
            }
        }
    }
    pts
}

fn validate_lines(img: &Image, p: &HoughLinesParams) -> Result<(), KernelError> {
    if img.width() == 0 || img.height() == 0 {
        return Err(KernelError::invalid("image", "must not be empty"));
    }
    KernelError::check_range("rho", p.rho, 0.1, 100.0)?;
    KernelError::check_range("theta", p.theta, 1e-4, PI / 2.0)?;
    KernelError::check_range("max_lines", p.max_lines, 1, 10_000)?;
    KernelError::check_range("edge_threshold", p.edge_threshold, f32::MIN, f32::MAX)?;
    KernelError::check_range("nms_rho", p.nms_rho, 0.0, 1e6)?;
    KernelError::check_range("nms_theta", p.nms_theta, 0.0, PI)?;
    Ok(())
}

/// Detects straight lines in an edge map (any channel count; a pixel is an edge when its channel
/// mean exceeds `edge_threshold`). See the module docs for the conventions. Lines come strongest
/// first (ties: smaller theta cell, then smaller rho cell). Checks `stop` per angle.
pub fn hough_lines(
    img: &Image,
    params: &HoughLinesParams,
    stop: Stop<'_>,
) -> Result<HoughLines, KernelError> {
    validate_lines(img, params)?;
    let grid = LineGrid::new(img.width(), img.height(), params.rho, params.theta);
    let tab = grid.table(params.rho, params.theta);
    let pts = edge_points(img, params.edge_threshold);
    let off = grid.offset();
    let nr = grid.numrho;
    // `round_even` needs |rho / rho_res| < 2^22.
    let exact = nr >= 1 << 22;
    // One accumulator row per angle: each rayon task owns whole rows.
    let mut acc = vec![0u32; grid.numangle * nr];
    acc.par_chunks_mut(nr)
        .zip(tab.par_iter())
        .try_for_each(|(row, &(c, s))| {
            stop.check()?;
            for &(x, y) in &pts {
                let v = x * c + y * s;
                let v = if exact {
                    v.round_ties_even()
                } else {
                    round_even(v)
                };
                let r = v as i64 + off;
                // |rho| <= w + h - 2 < numrho / 2 keeps r inside; the clamp only guards.
                row[r.clamp(0, nr as i64 - 1) as usize] += 1;
            }
            Ok::<(), KernelError>(())
        })?;
    let lines = pick_lines(&acc, grid, params);
    let accumulator = params.return_accumulator.then(|| {
        Image::from_vec(
            nr,
            grid.numangle,
            1,
            acc.iter().map(|&v| v as f32).collect(),
        )
        .expect("accumulator size")
    });
    Ok(HoughLines { lines, accumulator })
}

/// OpenCV's peak rule, then greedy NMS in (rho, theta).
fn pick_lines(acc: &[u32], grid: LineGrid, p: &HoughLinesParams) -> Vec<HoughLine> {
    let (na, nr) = (grid.numangle, grid.numrho);
    let at = |n: isize, r: isize| {
        if n < 0 || r < 0 || n >= na as isize || r >= nr as isize {
            0
        } else {
            acc[n as usize * nr + r as usize]
        }
    };
    let mut peaks = Vec::new();
    for n in 0..na as isize {
        for r in 0..nr as isize {
            let v = at(n, r);
            if v > p.threshold
                && v > at(n, r - 1)
                && v >= at(n, r + 1)
                && v > at(n - 1, r)
                && v >= at(n + 1, r)
            {
                peaks.push((v, n as usize, r as usize));
            }
        }
    }
    peaks.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let half = (nr as f32 - 1.0) * 0.5;
    let mut out: Vec<HoughLine> = Vec::new();
    for (v, n, r) in peaks {
        let line = HoughLine {
            rho: (r as f32 - half) * p.rho,
            theta: n as f32 * p.theta,
            votes: v,
        };
        let near = |k: &HoughLine| {
            let dt = (line.theta - k.theta).abs();
            (dt <= p.nms_theta && (line.rho - k.rho).abs() <= p.nms_rho)
                || (PI - dt <= p.nms_theta && (line.rho + k.rho).abs() <= p.nms_rho)
        };
        if !out.iter().any(near) {
            out.push(line);
            if out.len() == p.max_lines {
                break;
            }
        }
    }
    out
}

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

/// An edge pixel with its unit gradient direction.
#[derive(Clone, Copy, Debug)]
struct EdgeDir {
    x: f32,
    y: f32,
    dx: f32,
    dy: f32,
}

/// 3x3 Sobel derivatives scaled by 1/8 (`gx` = d/dx), replicate borders, of a one-channel image.
fn sobel(g: &Image) -> (Vec<f32>, Vec<f32>) {
    let (w, h) = g.dims();
    let d = g.data();
    let mut gx = vec![0.0f32; w * h];
    let mut gy = vec![0.0f32; w * h];
    gx.par_chunks_mut(w)
        .zip(gy.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (rx, ry))| {
            let r = |yy: isize| {
                let yy = yy.clamp(0, h as isize - 1) as usize;
                &d[yy * w..(yy + 1) * w]
            };
            let (a, b, c) = (r(y as isize - 1), r(y as isize), r(y as isize + 1));
            for x in 0..w {
                let l = x.saturating_sub(1);
                let rr = (x + 1).min(w - 1);
                rx[x] = ((a[rr] - a[l]) + 2.0 * (b[rr] - b[l]) + (c[rr] - c[l])) * 0.125;
                ry[x] = ((c[l] - a[l]) + 2.0 * (c[x] - a[x]) + (c[rr] - a[rr])) * 0.125;
            }
        });
    (gx, gy)
}

/// Edge pixels: gradient-magnitude maxima along the (4-sector quantised) gradient direction.
fn gradient_edges(g: &Image, t: f32) -> Vec<EdgeDir> {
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
    let rows: Vec<Vec<EdgeDir>> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut out = Vec::new();
            for x in 0..w {
                let i = y * w + x;
                let v = mag[i];
                if v < t || v == 0.0 {
                    continue;
                }
                let (ax, ay) = (gx[i], gy[i]);
                // Sector of the gradient direction: 0 horizontal, 1 diagonal \, 2 vertical, 3 /.
                let ang = ay.atan2(ax).rem_euclid(PI);
                let (ox, oy) = match ((ang + PI / 8.0) / (PI / 4.0)) as usize % 4 {
                    0 => (1, 0),
                    1 => (1, 1),
                    2 => (0, 1),
                    _ => (-1, 1),
                };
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
            out
        })
        .collect();
    rows.concat()
}

fn validate_circles(img: &Image, p: &HoughCirclesParams) -> Result<(), KernelError> {
    if img.width() == 0 || img.height() == 0 {
        return Err(KernelError::invalid("image", "must not be empty"));
    }
    KernelError::check_range("min_radius", p.min_radius, 1.0, 4096.0)?;
    KernelError::check_range("max_radius", p.max_radius, p.min_radius, 4096.0)?;
    KernelError::check_range("min_dist", p.min_dist, 0.0, 1e6)?;
    KernelError::check_range("threshold", p.threshold, 1, u32::MAX)?;
    KernelError::check_range("edge_threshold", p.edge_threshold, f32::MIN_POSITIVE, 1e6)?;
    KernelError::check_range("min_coverage", p.min_coverage, 0.0, 2.0)?;
    KernelError::check_range("max_circles", p.max_circles, 1, 10_000)?;
    Ok(())
}

/// Gradient-directed centre votes: `acc[y * w + x]` counts edge rays through cell `(x, y)`.
fn vote_centres(edges: &[EdgeDir], w: usize, h: usize, rmin: f32, rmax: f32) -> Vec<u32> {
    let steps = (rmax - rmin).floor() as usize + 1;
    let chunk = edges
        .len()
        .div_ceil(rayon::current_num_threads().max(1))
        .max(1);
    edges
        .par_chunks(chunk)
        .map(|part| {
            let mut acc = vec![0u32; w * h];
            for e in part {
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
        })
        .reduce(
            || vec![0u32; w * h],
            |mut a, b| {
                a.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
                a
            },
        )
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
fn support(edges: &[EdgeDir], cx: f32, cy: f32, r: f32, tol: f32) -> Vec<(f32, f32)> {
    let cos30 = 0.866f32;
    edges
        .iter()
        .filter_map(|e| {
            let (vx, vy) = (e.x - cx, e.y - cy);
            if vx.abs() > r + tol || vy.abs() > r + tol {
                return None;
            }
            let d = vx.hypot(vy);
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
    validate_circles(img, params)?;
    let gray = if img.channels() == 1 {
        img.clone()
    } else {
        img.to_gray_mean()
    };
    let (w, h) = gray.dims();
    let edges = gradient_edges(&gray, params.edge_threshold);
    stop.check()?;
    let (rmin, rmax) = (params.min_radius, params.max_radius);
    let acc = vote_centres(&edges, w, h, rmin, rmax);
    stop.check()?;
    // 3x3 box sum of the accumulator (votes scatter over neighbouring cells by rounding).
    let a = |x: isize, y: isize| {
        if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
            0
        } else {
            acc[y as usize * w + x as usize]
        }
    };
    let boxed: Vec<u32> = (0..w * h)
        .into_par_iter()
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
        let mut hist = vec![0u32; max_r + 2];
        for e in &edges {
            let (vx, vy) = (e.x - px, e.y - py);
            if vx.abs() > rmax + 1.0 || vy.abs() > rmax + 1.0 {
                continue;
            }
            let d = vx.hypot(vy);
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
        // Refine: fit to the support, re-select, fit again.
        let mut circle = (px, py, best_r as f32);
        for _ in 0..2 {
            let pts = support(&edges, circle.0, circle.1, circle.2, 1.5);
            match fit_circle(&pts, circle.0, circle.1) {
                Some(c)
                    if (c.0 - px).hypot(c.1 - py) <= 3.0 && (c.2 - best_r as f32).abs() <= 3.0 =>
                {
                    circle = c
                }
                _ => break,
            }
        }
        let votes = support(&edges, circle.0, circle.1, circle.2, 1.5).len() as u32;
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

/// An RGB copy of `img` for drawing on: gray or two-channel images show channel 0 as gray,
/// three or more channels keep the first three.
fn rgb_base(img: &Image) -> Image {
    let cn = img.channels();
    let mut out = Image::zeros(img.width(), img.height(), 3);
    for (o, p) in out
        .data_mut()
        .chunks_exact_mut(3)
        .zip(img.data().chunks_exact(cn))
    {
        if cn >= 3 {
            o.copy_from_slice(&p[..3]);
        } else {
            o.fill(p[0]);
        }
    }
    out
}

fn put(img: &mut Image, x: f32, y: f32, color: [f32; 3]) {
    let (x, y) = (x.round(), y.round());
    if x >= 0.0 && y >= 0.0 && (x as usize) < img.width() && (y as usize) < img.height() {
        for (c, v) in color.iter().enumerate() {
            img.set(x as usize, y as usize, c, *v);
        }
    }
}

/// `img` as RGB with each line drawn 1 px wide in red (`[1, 0, 0]`), clipped to the image.
pub fn draw_lines_overlay(img: &Image, lines: &[HoughLine]) -> Image {
    let mut out = rgb_base(img);
    let (w, h) = (img.width() as f32, img.height() as f32);
    for l in lines {
        let (c, s) = (l.theta.cos(), l.theta.sin());
        if s.abs() >= c.abs() {
            // Closer to horizontal: one pixel per column.
            for x in 0..img.width() {
                let y = (l.rho - x as f32 * c) / s;
                if (-0.5..h - 0.5).contains(&y) {
                    put(&mut out, x as f32, y, [1.0, 0.0, 0.0]);
                }
            }
        } else {
            for y in 0..img.height() {
                let x = (l.rho - y as f32 * s) / c;
                if (-0.5..w - 0.5).contains(&x) {
                    put(&mut out, x, y as f32, [1.0, 0.0, 0.0]);
                }
            }
        }
    }
    out
}

/// `img` as RGB with each circle drawn 1 px wide in green (`[0, 1, 0]`) and its centre as a red
/// 3x3 cross, clipped to the image.
pub fn draw_circles_overlay(img: &Image, circles: &[HoughCircle]) -> Image {
    let mut out = rgb_base(img);
    for c in circles {
        let n = ((4.0 * PI * c.radius.max(1.0)).ceil() as usize).clamp(8, 1 << 20);
        for k in 0..n {
            let a = 2.0 * PI * k as f32 / n as f32;
            put(
                &mut out,
                c.x + c.radius * a.cos(),
                c.y + c.radius * a.sin(),
                [0.0, 1.0, 0.0],
            );
        }
        for (dx, dy) in [(0.0, 0.0), (1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)] {
            put(&mut out, c.x + dx, c.y + dy, [1.0, 0.0, 0.0]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Deterministic uniform numbers in [0, 1).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f32 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    /// Slow reference accumulator: every pixel, every angle, recomputing the trigonometry.
    fn reference_accumulator(img: &Image, p: &HoughLinesParams) -> Vec<u32> {
        let grid = LineGrid::new(img.width(), img.height(), p.rho, p.theta);
        let mut acc = vec![0u32; grid.numangle * grid.numrho];
        for y in 0..img.height() {
            for x in 0..img.width() {
                if img.get(x, y, 0) <= p.edge_threshold {
                    continue;
                }
                let mut t = 0.0f32;
                for n in 0..grid.numangle {
                    let c = ((t as f64).cos() * (1.0 / p.rho) as f64) as f32;
                    let s = ((t as f64).sin() * (1.0 / p.rho) as f64) as f32;
                    t += p.theta;
                    let r = (x as f32 * c + y as f32 * s).round_ties_even() as i64 + grid.offset();
                    acc[n * grid.numrho + r as usize] += 1;
                }
            }
        }
        acc
    }

    /// Draws the line `x cos t + y sin t = rho` (pixels within half a pixel of it) with value 1.
    fn draw_line(img: &mut Image, rho: f32, theta: f32) {
        let (c, s) = (theta.cos(), theta.sin());
        for y in 0..img.height() {
            for x in 0..img.width() {
                if (x as f32 * c + y as f32 * s - rho).abs() <= 0.5 {
                    img.set(x, y, 0, 1.0);
                }
            }
        }
    }

    /// Distance between two lines in (rho px, theta rad), using the seam equivalence.
    fn line_err(a: &HoughLine, rho: f32, theta: f32) -> (f32, f32) {
        let dt = (a.theta - theta).abs();
        let direct = ((a.rho - rho).abs(), dt);
        let seam = ((a.rho + rho).abs(), (PI - dt).abs());
        if direct.1 <= seam.1 { direct } else { seam }
    }

    #[test]
    fn grid_matches_opencv_sizes() {
        let g = LineGrid::new(100, 50, 1.0, PI / 180.0);
        assert_eq!((g.numangle, g.numrho), (180, 301));
        let g = LineGrid::new(10, 10, 2.0, 0.1);
        // cvRound(20.5) = 20 (ties to even); |pi - 31 * 0.1| < 0.05 drops the 32nd angle.
        assert_eq!((g.numangle, g.numrho), (31, 20));
    }

    #[test]
    fn accumulator_matches_reference() {
        let mut rng = Lcg(5);
        let img = Image::from_fn(37, 23, 1, |_, _, _| (rng.next() < 0.1) as u8 as f32);
        for (rho, theta) in [(1.0, PI / 180.0), (0.7, 0.05), (3.0, 0.3)] {
            let p = HoughLinesParams {
                rho,
                theta,
                return_accumulator: true,
                ..Default::default()
            };
            let got = hough_lines(&img, &p, Stop::never()).unwrap();
            let acc = got.accumulator.unwrap();
            let want = reference_accumulator(&img, &p);
            assert_eq!(
                acc.data().iter().map(|&v| v as u32).collect::<Vec<_>>(),
                want
            );
        }
    }

    #[test]
    fn opencv_conventions() {
        // Vertical line x = 10: theta 0, rho 10. Horizontal y = 7: theta pi/2, rho 7.
        let mut img = Image::zeros(40, 30, 1);
        for y in 0..30 {
            img.set(10, y, 0, 1.0);
        }
        for x in 0..40 {
            img.set(x, 7, 0, 1.0);
        }
        let p = HoughLinesParams {
            threshold: 20,
            max_lines: 2,
            ..Default::default()
        };
        let mut lines = hough_lines(&img, &p, Stop::never()).unwrap().lines;
        lines.sort_by(|a, b| a.theta.total_cmp(&b.theta));
        assert_eq!(lines.len(), 2);
        assert!((lines[0].theta).abs() < 1e-6 && (lines[0].rho - 10.0).abs() < 1e-6);
        assert_eq!(lines[0].votes, 30);
        assert!((lines[1].theta - PI / 2.0).abs() < 1e-5 && (lines[1].rho - 7.0).abs() < 1e-6);
        // A line with a negative rho: theta 135 degrees through (30, 5): rho = -30 cos 45 + 5 sin 45.
        let mut img = Image::zeros(40, 30, 1);
        let theta = 0.75 * PI;
        let rho = 30.0 * theta.cos() + 5.0 * theta.sin();
        draw_line(&mut img, rho, theta);
        let lines = hough_lines(
            &img,
            &HoughLinesParams {
                threshold: 10,
                ..Default::default()
            },
            Stop::never(),
        )
        .unwrap()
        .lines;
        let (dr, dt) = line_err(&lines[0], rho, theta);
        assert!(rho < 0.0 && lines[0].rho < 0.0 && dr <= 1.0 && dt <= 1.5f32.to_radians());
    }

    #[test]
    fn finds_drawn_lines_in_noise() {
        let (w, h) = (240, 180);
        let truth: [(f32, f32); 7] = [
            (60.0, 0.0),
            (120.0, PI / 2.0),
            (100.0, 30f32.to_radians()),
            (150.0, 45f32.to_radians()),
            (-40.0, 120f32.to_radians()),
            (25.0, 100f32.to_radians()),
            (-120.0, 170f32.to_radians()),
        ];
        let mut rng = Lcg(11);
        let mut img = Image::from_fn(w, h, 1, |_, _, _| (rng.next() < 0.02) as u8 as f32);
        for &(rho, theta) in &truth {
            draw_line(&mut img, rho, theta);
        }
        let p = HoughLinesParams {
            threshold: 60,
            max_lines: truth.len(),
            ..Default::default()
        };
        let lines = hough_lines(&img, &p, Stop::never()).unwrap().lines;
        assert_eq!(lines.len(), truth.len());
        for &(rho, theta) in &truth {
            let best = lines
                .iter()
                .map(|l| line_err(l, rho, theta))
                .min_by(|a, b| (a.0 + 100.0 * a.1).total_cmp(&(b.0 + 100.0 * b.1)))
                .unwrap();
            assert!(
                best.0 <= 2.0 && best.1 <= 1.5f32.to_radians(),
                "line ({rho}, {theta}): best error {best:?} in {lines:?}"
            );
        }
        for l in &lines {
            assert!((0.0..PI).contains(&l.theta));
        }
    }

    #[test]
    fn validates_and_cancels() {
        let img = Image::zeros(8, 8, 1);
        let bad = HoughLinesParams {
            rho: 0.0,
            ..Default::default()
        };
        assert!(matches!(hough_lines(&img, &bad, Stop::never()),
            Err(KernelError::Invalid { ref field, .. }) if field == "rho"));
        let bad = HoughCirclesParams {
            min_radius: 10.0,
            max_radius: 5.0,
            ..Default::default()
        };
        assert!(matches!(hough_circles(&img, &bad, Stop::never()),
            Err(KernelError::Invalid { ref field, .. }) if field == "max_radius"));
        let flag = std::sync::atomic::AtomicBool::new(true);
        assert_eq!(
            hough_lines(&img, &HoughLinesParams::default(), Stop::new(&flag)),
            Err(KernelError::Cancelled)
        );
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

    #[test]
    fn sobel_and_fit_basics() {
        // A unit horizontal ramp has gx = 1, gy = 0 inside.
        let g = Image::from_fn(6, 5, 1, |x, _, _| x as f32);
        let (gx, gy) = sobel(&g);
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
        let mut rng = Lcg(3);
        for v in img.data_mut() {
            *v += 0.04 * (rng.next() + rng.next() + rng.next() - 1.5);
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

    #[test]
    fn overlays_are_rgb_and_mark_pixels() {
        let img = Image::filled(20, 10, 1, 0.5);
        let o = draw_lines_overlay(
            &img,
            &[HoughLine {
                rho: 4.0,
                theta: 0.0,
                votes: 1,
            }],
        );
        assert_eq!((o.dims(), o.channels()), ((20, 10), 3));
        assert_eq!((o.get(4, 3, 0), o.get(4, 3, 1)), (1.0, 0.0));
        assert_eq!(o.get(5, 3, 0), 0.5);
        let o = draw_circles_overlay(
            &img,
            &[HoughCircle {
                x: 10.0,
                y: 5.0,
                radius: 3.0,
                votes: 1,
            }],
        );
        assert_eq!(o.get(13, 5, 1), 1.0);
        assert_eq!(o.get(10, 5, 0), 1.0);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        /// Every edge pixel casts exactly one vote per angle, all inside the accumulator.
        #[test]
        fn votes_are_conserved(w in 1usize..40, h in 1usize..40, seed in any::<u64>(),
                               rho in 0.5f32..4.0, theta in 0.01f32..0.5) {
            let mut rng = Lcg(seed);
            let img = Image::from_fn(w, h, 1, |_, _, _| (rng.next() < 0.3) as u8 as f32);
            let edges = img.data().iter().filter(|&&v| v > 0.5).count();
            let p = HoughLinesParams { rho, theta, return_accumulator: true, ..Default::default() };
            let r = hough_lines(&img, &p, Stop::never()).unwrap();
            let acc = r.accumulator.unwrap();
            let total: f64 = acc.data().iter().map(|&v| v as f64).sum();
            prop_assert_eq!(total as usize, edges * acc.height());
            for l in &r.lines {
                prop_assert!((0.0..PI).contains(&l.theta) && l.votes > p.threshold);
            }
        }
    }
}
