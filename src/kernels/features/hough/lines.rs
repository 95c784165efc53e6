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
