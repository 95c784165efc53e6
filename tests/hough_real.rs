//! Hough kernels on real images against cv2 peers (fixtures from `bench/gen_hough_fixtures.sh`).

mod common;

use fovea::kernels::features::{HoughCirclesParams, HoughLinesParams, hough_circles, hough_lines};
use fovea::kernels::{Image, Stop};

fn gray(name: &str) -> Image {
    common::load_gray(format!("hough/{name}"))
}

fn table(name: &str) -> Vec<Vec<f32>> {
    std::fs::read_to_string(common::data(format!("hough/{name}")))
        .unwrap()
        .lines()
        .map(|l| l.split_whitespace().map(|t| t.parse().unwrap()).collect())
        .collect()
}

/// Without the extra suppression the detector is OpenCV's: same lines, votes and order.
#[test]
fn sudoku_lines_equal_cv2() {
    let edges = gray("sudoku_edges.png");
    let p = HoughLinesParams {
        threshold: 150,
        max_lines: 10_000,
        nms_rho: 0.0,
        nms_theta: 0.0,
        ..Default::default()
    };
    let got = hough_lines(&edges, &p, Stop::never()).unwrap().lines;
    let want = table("sudoku_lines_cv2.txt");
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(&want) {
        assert!(
            (g.rho - w[0]).abs() < 1e-3 && (g.theta - w[1]).abs() < 1e-5 && g.votes == w[2] as u32,
            "{g:?} vs cv2 {w:?}"
        );
    }
}

/// Smarties photo: our gradient Hough (no pre-blur) against cv2.HoughCircles on a 5x5
/// median-blurred copy. Not ground truth; checks agreement with the peer.
#[test]
fn smarties_circles_agree_with_cv2() {
    let img = gray("smarties.png");
    let p = HoughCirclesParams {
        min_radius: 15.0,
        max_radius: 40.0,
        min_dist: 20.0,
        threshold: 30,
        edge_threshold: 0.1,
        ..Default::default()
    };
    let got = hough_circles(&img, &p, Stop::never()).unwrap();
    let want = table("smarties_circles_cv2.txt");
    let mut matched = 0;
    for w in &want {
        let hit = got
            .iter()
            .any(|c| (c.x - w[0]).hypot(c.y - w[1]) <= 3.0 && (c.radius - w[2]).abs() <= 3.0);
        matched += hit as usize;
    }
    eprintln!(
        "smarties: {} circles found, {matched} of cv2's {} matched within 3 px",
        got.len(),
        want.len()
    );
    for c in &got {
        eprintln!(
            "  {:.1} {:.1} r {:.1} votes {}",
            c.x, c.y, c.radius, c.votes
        );
    }
    assert!(matched >= want.len() - 1, "{got:?}");
    assert!(got.len() <= want.len() + 2, "{got:?}");
}
