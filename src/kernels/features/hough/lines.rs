//! Straight lines by a rho/theta accumulator, as `cv2.HoughLines`.
//!
//! A line is `x cos(theta) + y sin(theta) = rho`, with `theta` in `[0, pi)` (the normal's angle
//! from the x axis, towards y) and `rho` signed (px). Every edge pixel votes once per angle
//! `theta_n = n * theta_res` in the cell
//! `r = round((x cos theta_n + y sin theta_n) / rho_res) + (numrho - 1) / 2`, with
//! `numrho = round((2 (w + h) + 1) / rho_res)` (ties to even); cell `r` means
//! `rho = (r - (numrho - 1) / 2) * rho_res`. Peaks are OpenCV's 4-neighbour local maxima with
//! `votes > threshold`, then a greedy non-maximum suppression in `(rho, theta)` (strongest
//! first; a peak within `nms_rho` px and `nms_theta` rad of a kept line is dropped, also across
//! the `theta = 0 / pi` seam where `(rho, theta)` and `(-rho, theta - pi)` are the same line).

use std::f32::consts::PI;

use rayon::prelude::*;

use super::round_even;
use crate::kernels::cpu;
use crate::kernels::range::Range;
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

/// Accepted accumulator resolution `rho` (pixels).
pub const RHO: Range = Range::closed(0.1, 100.0);
/// Accepted accumulator resolution `theta` (radians).
pub const THETA: Range = Range::closed(1e-4, std::f64::consts::FRAC_PI_2);
/// Accepted `max_lines`.
pub const MAX_LINES: Range = Range::int(1, 10_000);
/// Accepted vote `threshold`: up to 2^25, more votes than a line through the largest image the
/// service accepts can collect (one per pixel along it).
pub const THRESHOLD: Range = Range::int(0, 1 << 25);
/// Accepted `edge_threshold` (any finite level).
pub const EDGE_THRESHOLD: Range = Range::closed(f32::MIN as f64, f32::MAX as f64);
/// Accepted suppression radius `nms_rho` (pixels).
pub const NMS_RHO: Range = Range::closed(0.0, 1e6);
/// Accepted suppression radius `nms_theta` (radians).
pub const NMS_THETA: Range = Range::closed(0.0, std::f64::consts::PI);

impl HoughLinesParams {
    /// Checks every bounded field against its range.
    pub fn validate(&self) -> Result<(), KernelError> {
        RHO.check("rho", self.rho)?;
        THETA.check("theta", self.theta)?;
        MAX_LINES.check("max_lines", self.max_lines)?;
        EDGE_THRESHOLD.check("edge_threshold", self.edge_threshold)?;
        THRESHOLD.check("threshold", self.threshold)?;
        NMS_RHO.check("nms_rho", self.nms_rho)?;
        NMS_THETA.check("nms_theta", self.nms_theta)?;
        Ok(())
    }
}

/// Largest accumulator, `theta cells x rho cells` (2^27 cells, 512 MiB of `u32` votes): more is
/// refused before it is allocated (the `rho` or `theta` field named, whichever is finer than its
/// default by the larger factor).
pub const MAX_CELLS: u64 = 1 << 27;

/// Largest voting work, `edge pixels x theta cells` (2^33 votes, a few seconds on two cores):
/// more is refused once the edge pixels are counted, before any vote (the `theta` field named).
pub const MAX_VOTES: u64 = 1 << 33;

/// The accumulator's `(theta cells, rho cells)` for a `w x h` image, as [`hough_lines`] sizes it.
pub fn accumulator_size(w: usize, h: usize, rho: f32, theta: f32) -> (usize, usize) {
    let g = LineGrid::new(w, h, rho, theta);
    (g.numangle, g.numrho)
}

/// Refuses an accumulator over [`MAX_CELLS`] for a `w x h` image (parameters already in range).
pub fn check_accumulator(w: usize, h: usize, rho: f32, theta: f32) -> Result<(), KernelError> {
    let (na, nr) = accumulator_size(w, h, rho, theta);
    let cells = na as u64 * nr as u64;
    if cells > MAX_CELLS {
        // Name the field that is finer than its default by the larger factor.
        let field = if 1.0 / rho >= (PI / 180.0) / theta {
            "rho"
        } else {
            "theta"
        };
        return Err(KernelError::invalid(
            field,
            format!(
                "the accumulator would have {na} theta cells x {nr} rho cells = {cells} cells for a {w} x {h} image, over the limit of {MAX_CELLS}; use a coarser rho or theta"
            ),
        ));
    }
    Ok(())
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
    p.validate()?;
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
    check_accumulator(img.width(), img.height(), params.rho, params.theta)?;
    let grid = LineGrid::new(img.width(), img.height(), params.rho, params.theta);
    let pts = edge_points(img, params.edge_threshold);
    let votes = pts.len() as u64 * grid.numangle as u64;
    if votes > MAX_VOTES {
        return Err(KernelError::invalid(
            "theta",
            format!(
                "{} edge pixels x {} theta cells = {votes} votes, over the limit of {MAX_VOTES}; use a coarser theta, a smaller image or fewer edges",
                pts.len(),
                grid.numangle
            ),
        ));
    }
    let tab = grid.table(params.rho, params.theta);
    let off = grid.offset();
    let nr = grid.numrho;
    // `round_even` needs |rho / rho_res| < 2^22.
    let exact = nr >= 1 << 22;
    // One accumulator row per angle: each rayon task owns whole rows. The points as two
    // coordinate arrays, so the cells of a block of points are computed as vectors (on the
    // widest tier: the same mul, add and rounding as one at a time) and then counted.
    let (xs, ys): (Vec<f32>, Vec<f32>) = pts.iter().copied().unzip();
    let isa = cpu::isa();
    let mut acc = vec![0u32; grid.numangle * nr];
    acc.par_chunks_mut(nr)
        .zip(tab.par_iter())
        .try_for_each_init(
            || vec![0u32; VOTE_BLOCK],
            |cells, (row, &(c, s))| {
                stop.check()?;
                if exact {
                    vote_row_exact(&xs, &ys, c, s, off, row);
                } else {
                    isa.run(
                        #[inline(always)]
                        || vote_row(&xs, &ys, c, s, off, row, cells),
                    );
                }
                Ok::<(), KernelError>(())
            },
        )?;
    let lines = pick_lines(&acc, grid, params, stop)?;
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

/// Points whose cells [`vote_row`] computes at a time.
const VOTE_BLOCK: usize = 256;

/// Votes of every point `(xs[i], ys[i])` in the accumulator row of the angle with
/// `(c, s) = (cos, sin) / rho_res`: cell `round_even(x c + y s) + off`, clamped to the row.
/// `round_even` needs `|x c + y s| < 2^22`.
#[inline(always)]
fn vote_row(xs: &[f32], ys: &[f32], c: f32, s: f32, off: i64, row: &mut [u32], cells: &mut [u32]) {
    let hi = row.len() as i32 - 1;
    let off = off as i32;
    for (bx, by) in xs.chunks(VOTE_BLOCK).zip(ys.chunks(VOTE_BLOCK)) {
        let cells = &mut cells[..bx.len()];
        for ((o, &x), &y) in cells.iter_mut().zip(bx).zip(by) {
            let v = round_even(x * c + y * s);
            // SAFETY: `v` is an integer of magnitude below 2^22 (the caller's bound).
            let r = unsafe { v.to_int_unchecked::<i32>() } + off;
            *o = r.clamp(0, hi) as u32;
        }
        for &r in cells.iter() {
            row[r as usize] += 1;
        }
    }
}

/// [`vote_row`] for rows too long for `round_even` (`f32::round_ties_even`, one at a time).
fn vote_row_exact(xs: &[f32], ys: &[f32], c: f32, s: f32, off: i64, row: &mut [u32]) {
    let nr = row.len() as i64;
    for (&x, &y) in xs.iter().zip(ys) {
        let r = (x * c + y * s).round_ties_even() as i64 + off;
        row[r.clamp(0, nr - 1) as usize] += 1;
    }
}

/// OpenCV's peak rule, then greedy NMS in (rho, theta). Kept lines are bucketed in cells of
/// `nms_theta x nms_rho` (at least the grid's resolution), so a peak is compared only
/// with the kept lines in the neighbouring cells (and their images across the seam), not with
/// every kept line: the result is the same as the all-pairs greedy pass. Checks `stop` every
/// 4096 peaks.
fn pick_lines(
    acc: &[u32],
    grid: LineGrid,
    p: &HoughLinesParams,
    stop: Stop<'_>,
) -> Result<Vec<HoughLine>, KernelError> {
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
        stop.check()?;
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
    stop.check()?;
    peaks.sort_unstable_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let half = (nr as f32 - 1.0) * 0.5;
    // Cells at least as wide as the radii (and the grid's resolution, below which no two
    // peaks differ).
    let wt = p.nms_theta.max(p.theta);
    let wr = p.nms_rho.max(p.rho);
    let cell = |theta: f32, rho: f32| ((theta / wt).floor() as i64, (rho / wr).floor() as i64);
    let mut buckets: std::collections::HashMap<(i64, i64), Vec<usize>> =
        std::collections::HashMap::new();
    let mut out: Vec<HoughLine> = Vec::new();
    for (i, (v, n, r)) in peaks.into_iter().enumerate() {
        if i % 4096 == 0 {
            stop.check()?;
        }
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
        // A kept line within the radii is within one cell of the line, or of its seam images
        // (theta -+ pi, -rho); two cells of margin absorb rounding in the divisions.
        let centres = [
            cell(line.theta, line.rho),
            cell(line.theta - PI, -line.rho),
            cell(line.theta + PI, -line.rho),
        ];
        let suppressed = centres.iter().any(|&(ct, cr)| {
            (ct - 2..=ct + 2).any(|bt| {
                (cr - 2..=cr + 2).any(|br| {
                    buckets
                        .get(&(bt, br))
                        .is_some_and(|ks| ks.iter().any(|&k| near(&out[k])))
                })
            })
        });
        if !suppressed {
            buckets
                .entry(cell(line.theta, line.rho))
                .or_default()
                .push(out.len());
            out.push(line);
            if out.len() == p.max_lines {
                break;
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::uniform;
    use proptest::prelude::*;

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

    /// The all-pairs greedy suppression the bucketed [`pick_lines`] must reproduce.
    fn reference_pick(acc: &[u32], grid: LineGrid, p: &HoughLinesParams) -> Vec<HoughLine> {
        let (na, nr) = (grid.numangle as isize, grid.numrho as isize);
        let at = |n: isize, r: isize| {
            if n < 0 || r < 0 || n >= na || r >= nr {
                0
            } else {
                acc[(n * nr + r) as usize]
            }
        };
        let mut peaks = Vec::new();
        for n in 0..na {
            for r in 0..nr {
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

    #[test]
    fn bucketed_suppression_matches_all_pairs() {
        let mut rng = uniform(11);
        let img = Image::from_fn(41, 29, 1, |_, _, _| (rng() < 0.3) as u8 as f32);
        for (rho, theta, nms_rho, nms_theta, threshold) in [
            (1.0, PI / 180.0, 5.0, 3.0 * PI / 180.0, 3),
            (0.5, 0.01, 0.0, 0.0, 2),
            (1.0, 0.02, 2.5, 0.2, 1),
            (2.0, 0.05, 40.0, 1.5, 0),
            (0.3, 0.003, 0.1, 0.001, 4),
        ] {
            let p = HoughLinesParams {
                rho,
                theta,
                threshold,
                max_lines: 10_000,
                nms_rho,
                nms_theta,
                return_accumulator: true,
                ..Default::default()
            };
            let got = hough_lines(&img, &p, Stop::never()).unwrap();
            let acc: Vec<u32> = got
                .accumulator
                .unwrap()
                .data()
                .iter()
                .map(|&v| v as u32)
                .collect();
            let grid = LineGrid::new(img.width(), img.height(), rho, theta);
            let want = reference_pick(&acc, grid, &p);
            assert!(!want.is_empty());
            assert_eq!(
                got.lines, want,
                "rho {rho} theta {theta} nms {nms_rho} {nms_theta}"
            );
        }
    }

    #[test]
    fn fine_grid_on_a_small_image_finishes() {
        // rho 0.1, theta 1e-4 on 64 x 48 (31416 x 2250 cells, 3072 x 31416 votes) used to
        // spend its deadline comparing every peak with every kept line.
        let mut rng = uniform(3);
        let img = Image::from_fn(64, 48, 1, |_, _, _| (rng() < 0.5) as u8 as f32);
        let p = HoughLinesParams {
            rho: 0.1,
            theta: 1e-4,
            threshold: 0,
            max_lines: 10_000,
            ..Default::default()
        };
        assert_eq!(accumulator_size(64, 48, 0.1, 1e-4), (31416, 2250));
        let got = hough_lines(&img, &p, Stop::never()).unwrap();
        assert!(!got.lines.is_empty() && got.lines.len() <= 10_000);
    }

    #[test]
    fn oversized_work_is_refused_naming_the_field() {
        // Over 2^27 cells: 1200 x 1200 at rho 0.1 (48010 rho cells, 10x finer than the default)
        // and theta 1e-3 (3142 cells, 17x finer): theta is named.
        let img = Image::zeros(1200, 1200, 1);
        let p = HoughLinesParams {
            rho: 0.1,
            theta: 1e-3,
            ..Default::default()
        };
        match hough_lines(&img, &p, Stop::never()) {
            Err(KernelError::Invalid { field, message }) => {
                assert_eq!(field, "theta");
                assert!(message.contains("cells"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        // 2400 x 2400 at rho 0.1 (96010 cells, 10x) and theta 0.002 (1571 cells, 8.7x): rho.
        let img = Image::zeros(2400, 2400, 1);
        let p = HoughLinesParams {
            rho: 0.1,
            theta: 0.002,
            ..Default::default()
        };
        assert!(matches!(
            hough_lines(&img, &p, Stop::never()),
            Err(KernelError::Invalid { field, .. }) if field == "rho"
        ));
        // Votes: 2000 x 2000 edge pixels x 31416 theta cells at theta 1e-4 with rho 100.
        let img = Image::from_fn(2000, 2000, 1, |_, _, _| 1.0);
        let p = HoughLinesParams {
            rho: 100.0,
            theta: 1e-4,
            ..Default::default()
        };
        match hough_lines(&img, &p, Stop::never()) {
            Err(KernelError::Invalid { field, message }) => {
                assert_eq!(field, "theta");
                assert!(message.contains("votes"), "{message}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn grid_matches_opencv_sizes() {
        let g = LineGrid::new(100, 50, 1.0, PI / 180.0);
        assert_eq!((g.numangle, g.numrho), (180, 301));
        let g = LineGrid::new(10, 10, 2.0, 0.1);
        // cvRound(20.5) = 20 (ties to even); |pi - 31 * 0.1| < 0.05 drops the 32nd angle.
        assert_eq!((g.numangle, g.numrho), (31, 20));
    }

    /// The blocked vector votes equal the one-at-a-time rounding on every tier (blocks full
    /// and partial, negative rho, halves where ties go to even).
    #[test]
    fn vote_rows_equal_on_every_tier() {
        let mut rng = uniform(11);
        for n in [0usize, 1, 7, VOTE_BLOCK, VOTE_BLOCK + 3, 3 * VOTE_BLOCK - 1] {
            let xs: Vec<f32> = (0..n).map(|_| (rng() * 600.0).floor()).collect();
            let ys: Vec<f32> = (0..n).map(|_| (rng() * 500.0).floor()).collect();
            let nr = 2 * (600 + 500) + 1;
            let off = (nr as i64 - 1) / 2;
            for (c, s) in [
                (1.0f32, 0.0f32),
                (0.5, 0.5),
                (-0.7, 0.7),
                (0.3, -0.95),
                (2.0, 1.5),
            ] {
                let mut want = vec![0u32; nr];
                vote_row_exact(&xs, &ys, c, s, off, &mut want);
                for isa in cpu::available() {
                    let mut got = vec![0u32; nr];
                    let mut cells = vec![0u32; VOTE_BLOCK];
                    isa.run(|| vote_row(&xs, &ys, c, s, off, &mut got, &mut cells));
                    assert_eq!(got, want, "{n} points, ({c}, {s}), {isa:?}");
                }
            }
        }
    }

    #[test]
    fn accumulator_matches_reference() {
        let mut rng = uniform(5);
        let img = Image::from_fn(37, 23, 1, |_, _, _| (rng() < 0.1) as u8 as f32);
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
        let mut rng = uniform(11);
        let mut img = Image::from_fn(w, h, 1, |_, _, _| (rng() < 0.02) as u8 as f32);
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
        let flag = std::sync::atomic::AtomicBool::new(true);
        assert_eq!(
            hough_lines(&img, &HoughLinesParams::default(), Stop::new(&flag)),
            Err(KernelError::Cancelled)
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        /// Every edge pixel casts exactly one vote per angle, all inside the accumulator.
        #[test]
        fn votes_are_conserved(w in 1usize..40, h in 1usize..40, seed in any::<u64>(),
                               rho in 0.5f32..4.0, theta in 0.01f32..0.5) {
            let mut rng = uniform(seed);
            let img = Image::from_fn(w, h, 1, |_, _, _| (rng() < 0.3) as u8 as f32);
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
