//! Issue 17's accuracy figures on OpenCV's calibration images (`left/right01..14.jpg`, 9 x 6
//! inner corners, `tests/data/opencv-calibration/`) against OpenCV's own results on the same
//! images, from `opencv_reference.json` (made by `bench/calib_opencv.py`: findChessboardCorners
//! and cornerSubPix 11 x 11, calibrateCamera with flags 0, stereoCalibrate with
//! CALIB_FIX_INTRINSIC, stereoRectify with CALIB_ZERO_DISPARITY and alpha -1):
//!
//! - mono: rms at most 1.05 x OpenCV's (on OpenCV's corners and on ours), fx, fy within 0.5 %
//!   and cx, cy within 1.5 px of OpenCV's;
//! - stereo with each camera's own intrinsics fixed: rms at most 1.05 x OpenCV's, baseline |t|
//!   within 1 % of OpenCV's;
//! - calibrated rectification: the matched corners' mean vertical offset at most OpenCV's
//!   stereoRectify's + 0.05 px; uncalibrated (Hartley, from our F, on undistorted corners)
//!   under 1 px.

mod common;

use fovea::kernels::Stop;
use fovea::kernels::calibrate::camera::undistort_pixel;
use fovea::kernels::calibrate::chessboard::{ChessboardParams, find_chessboard};
use fovea::kernels::calibrate::rectify::{bouguet, hartley_rectify};
use fovea::kernels::calibrate::stereo::{Intrinsics, StereoView, stereo_calibrate};
use fovea::kernels::calibrate::zhang::{
    CalibrationParams, CameraCalibration, View, calibrate_camera,
};
use nalgebra::{Matrix3, Vector3};
use serde_json::Value;

const NUMS: [&str; 13] = [
    "01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14",
];

fn reference() -> Value {
    let path = common::data("opencv-calibration/opencv_reference.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn points(v: &Value) -> Vec<[f64; 2]> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
        .collect()
}

fn mat3(v: &Value) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| v[i][j].as_f64().unwrap())
}

fn board() -> Vec<[f64; 3]> {
    (0..6)
        .flat_map(|r| (0..9).map(move |c| [c as f64, r as f64, 0.0]))
        .collect()
}

/// Our corners of every image of one side.
fn our_corners(side: &str) -> Vec<Vec<[f64; 2]>> {
    let params = ChessboardParams::new(9, 6);
    NUMS.iter()
        .map(|n| {
            let img = common::load_gray(format!("opencv-calibration/{side}{n}.jpg"));
            find_chessboard(&img, &params, Stop::never())
                .unwrap()
                .unwrap_or_else(|| panic!("{side}{n}: no board"))
        })
        .collect()
}

fn calibrate(corners: &[Vec<[f64; 2]>]) -> CameraCalibration {
    let views: Vec<View> = corners
        .iter()
        .map(|c| View {
            world: board(),
            image: c.clone(),
        })
        .collect();
    calibrate_camera(&views, &CalibrationParams::new(640, 480), Stop::never()).unwrap()
}

fn check_mono(name: &str, c: &CameraCalibration, cv: &Value) {
    let k = mat3(&cv["K"]);
    let rms = cv["rms"].as_f64().unwrap();
    println!(
        "{name}: rms {:.4} (OpenCV {rms:.4}, ratio {:.4}); fx {:.3} ({:.3}) fy {:.3} ({:.3}) cx {:.3} ({:.3}) cy {:.3} ({:.3}); dist {:?}",
        c.rms,
        c.rms / rms,
        c.k[(0, 0)],
        k[(0, 0)],
        c.k[(1, 1)],
        k[(1, 1)],
        c.k[(0, 2)],
        k[(0, 2)],
        c.k[(1, 2)],
        k[(1, 2)],
        c.dist
    );
    assert!(c.rms <= 1.05 * rms, "{name}: rms {} vs {rms}", c.rms);
    for i in 0..2 {
        let rel = (c.k[(i, i)] - k[(i, i)]).abs() / k[(i, i)];
        assert!(rel <= 0.005, "{name}: f[{i}] off by {rel}");
        let d = (c.k[(i, 2)] - k[(i, 2)]).abs();
        assert!(d <= 1.5, "{name}: c[{i}] off by {d} px");
    }
}

#[test]
fn mono_calibration_matches_opencv() {
    let r = reference();
    for side in ["left", "right"] {
        // OpenCV's corners: the calibration alone.
        let cv_corners: Vec<Vec<[f64; 2]>> = NUMS
            .iter()
            .map(|n| points(&r[format!("{side}_corners")][*n]))
            .collect();
        let c = calibrate(&cv_corners);
        check_mono(&format!("{side} on OpenCV's corners"), &c, &r[side]);
        // Ours end to end.
        let c = calibrate(&our_corners(side));
        check_mono(&format!("{side} on our corners"), &c, &r[side]);
    }
}

/// Mean |y_left - y_right| of the pairs' corners mapped by `(R_l, P_l)`, `(R_r, P_r)`.
fn mean_vertical_offset(
    pairs: &[StereoView],
    l: &Intrinsics,
    r: &Intrinsics,
    rl: &Matrix3<f64>,
    rr: &Matrix3<f64>,
    knew: &Matrix3<f64>,
) -> f64 {
    let mut s = 0.0;
    let mut n = 0;
    for v in pairs {
        for (a, b) in v.left.iter().zip(&v.right) {
            let ua = undistort_pixel(*a, &l.k, &l.dist, rl, knew).unwrap();
            let ub = undistort_pixel(*b, &r.k, &r.dist, rr, knew).unwrap();
            s += (ua[1] - ub[1]).abs();
            n += 1;
        }
    }
    s / n as f64
}

#[test]
fn stereo_rig_and_rectification_match_opencv() {
    let reff = reference();
    let (lc, rc) = (our_corners("left"), our_corners("right"));
    let cl = calibrate(&lc);
    let cr = calibrate(&rc);
    let left = Intrinsics {
        k: cl.k,
        dist: cl.dist,
    };
    let right = Intrinsics {
        k: cr.k,
        dist: cr.dist,
    };
    let pairs: Vec<StereoView> = lc
        .iter()
        .zip(&rc)
        .map(|(l, r)| StereoView {
            world: board(),
            left: l.clone(),
            right: r.clone(),
        })
        .collect();
    let rig = stereo_calibrate(&pairs, &left, &right, 100, Stop::never()).unwrap();
    let cv = &reff["stereo"];
    let (cv_rms, cv_base) = (
        cv["rms"].as_f64().unwrap(),
        cv["baseline"].as_f64().unwrap(),
    );
    let base = rig.t.norm();
    println!(
        "stereo: rms {:.4} (OpenCV {cv_rms:.4}, ratio {:.4}); |t| {base:.4} (OpenCV {cv_base:.4}, {:+.3} %); t {:?}",
        rig.rms,
        rig.rms / cv_rms,
        100.0 * (base - cv_base) / cv_base,
        rig.t.as_slice()
    );
    assert!(rig.rms <= 1.05 * cv_rms);
    assert!((base - cv_base).abs() <= 0.01 * cv_base);

    let rect = bouguet(
        &left.k,
        &left.dist,
        &right.k,
        &right.dist,
        &rig.r,
        &rig.t,
        [640, 480],
    )
    .unwrap();
    let knew: Matrix3<f64> = rect.p_left.fixed_view::<3, 3>(0, 0).into_owned();
    let off = mean_vertical_offset(&pairs, &left, &right, &rect.r_left, &rect.r_right, &knew);
    let cv_off = reff["rectify"]["mean_vertical_offset"].as_f64().unwrap();
    println!("calibrated rectification: mean vertical offset {off:.4} px (OpenCV {cv_off:.4})");
    assert!(off <= cv_off + 0.05);

    // Uncalibrated: Hartley's homographies from our F and every matched corner, on undistorted
    // pixels (F relates undistorted pixels; distortion is a separate map, as in OpenCV's
    // stereo_calib sample).
    let und = |p: &[f64; 2], c: &Intrinsics| {
        undistort_pixel(*p, &c.k, &c.dist, &Matrix3::identity(), &c.k).unwrap()
    };
    let (ml, mr): (Vec<[f64; 2]>, Vec<[f64; 2]>) = pairs
        .iter()
        .flat_map(|v| v.left.iter().zip(&v.right))
        .map(|(a, b)| (und(a, &left), und(b, &right)))
        .unzip();
    let (hl, hr) = hartley_rectify(&rig.f, &ml, &mr, [640, 480]).unwrap();
    let map = |h: &Matrix3<f64>, p: &[f64; 2]| {
        let v = h * Vector3::new(p[0], p[1], 1.0);
        [v[0] / v[2], v[1] / v[2]]
    };
    let off_h = ml
        .iter()
        .zip(&mr)
        .map(|(a, b)| (map(&hl, a)[1] - map(&hr, b)[1]).abs())
        .sum::<f64>()
        / ml.len() as f64;
    println!("uncalibrated rectification: mean vertical offset {off_h:.4} px");
    assert!(off_h < 1.0);
}
