//! Chessboard corners on OpenCV's `left01..14.jpg` / `right01..14.jpg` (9 x 6 inner corners,
//! `tests/data/opencv-calibration/`) against OpenCV's `findChessboardCorners` + `cornerSubPix`
//! (winSize 11, OpenCV's calibration sample, the figures) from
//! `opencv_reference.json` (made by `bench/calib_opencv.py`). Our order is OpenCV's on these
//! boards (one odd side: the black first square fixes it), so corners are compared index by
//! index. Also: no board is found in images without one.

mod common;

use fovea::kernels::Stop;
use fovea::kernels::calibrate::chessboard::{ChessboardParams, find_chessboard};

pub const NUMS: [&str; 13] = [
    "01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14",
];

fn reference() -> serde_json::Value {
    let path = common::data("opencv-calibration/opencv_reference.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn corners_of(v: &serde_json::Value) -> Vec<[f64; 2]> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
        .collect()
}

#[test]
fn corners_match_opencv_on_every_image() {
    let r = reference();
    let params = ChessboardParams::new(9, 6);
    for side in ["left", "right"] {
        let mut total = 0.0;
        let mut worst: f64 = 0.0;
        for n in NUMS {
            let img = common::load_gray(format!("opencv-calibration/{side}{n}.jpg"));
            let ours = find_chessboard(&img, &params, Stop::never()).unwrap();
            let ours = ours.unwrap_or_else(|| panic!("{side}{n}: board not found"));
            let cv = corners_of(&r[format!("{side}_corners")][n]);
            let mean = ours
                .iter()
                .zip(&cv)
                .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
                .sum::<f64>()
                / cv.len() as f64;
            println!("{side}{n}: mean distance to OpenCV {mean:.4} px");
            total += mean;
            worst = worst.max(mean);
        }
        let mean = total / NUMS.len() as f64;
        println!("{side}: mean over images {mean:.4} px, worst image {worst:.4} px");
        assert!(mean <= 0.1, "{side}: {mean}");
        assert!(worst <= 0.2, "{side}: {worst}");
    }
}

#[test]
fn no_board_in_images_without_one() {
    let params = ChessboardParams::new(9, 6);
    for f in [
        "opencv-aloe-stereo/aloeL.jpg",
        "oxford-graf-homography/graf1.png",
        "images/home.jpg",
    ] {
        let img = common::load_gray(f);
        let found = find_chessboard(&img, &params, Stop::never()).unwrap();
        println!("{f}: found {}", found.is_some());
        assert!(found.is_none(), "{f}");
    }
}
