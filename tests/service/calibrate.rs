//! `/v1/calibrate/*` through the wire: each route's answer against its kernel called directly
//! (or an analytic case), OpenCV's calibration images end to end (camera, stereo, rectify, then
//! `/v1/stereo/disparity` on the rectified pair: the board's disparities lie on a plane), the
//! job deadline on a heavy request, and the 422s of issue 17's degenerate inputs, each naming
//! its field.

use fovea::kernels::Stop;
use fovea::kernels::calibrate::camera::{project_point, rodrigues, undistort_pixel};
use fovea::kernels::calibrate::chessboard::{ChessboardParams, find_chessboard};
use fovea::kernels::calibrate::rectify::rectify_map;
use fovea::kernels::warp::perspective::remap8;
use fovea::kernels::warp::{WarpSampling, remap};
use fovea::kernels::{Image, Padding};
use nalgebra::{Matrix3, Vector3};
use serde_json::{Value, json};

use crate::common::*;

const NUMS: [&str; 13] = [
    "01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14",
];

fn jpg(name: &str) -> Value {
    data(
        &std::fs::read(crate::testdata::data(format!(
            "opencv-calibration/{name}.jpg"
        )))
        .unwrap(),
    )
}

fn m3(v: &Value) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| v[i][j].as_f64().unwrap())
}

fn v3(v: &Value) -> Vector3<f64> {
    Vector3::new(
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    )
}

fn dist(v: &Value) -> [f64; 5] {
    std::array::from_fn(|i| v[i].as_f64().unwrap())
}

fn pts(v: &Value) -> Vec<[f64; 2]> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
        .collect()
}

fn k_true() -> Matrix3<f64> {
    Matrix3::new(620.0, 0.0, 318.0, 0.0, 615.0, 242.0, 0.0, 0.0, 1.0)
}

async fn expect_422(s: &Server, path: &str, body: &Value, field: &str) -> Value {
    let p = problem(s.post(path, body).await, 422).await;
    assert!(
        fields(&p).iter().any(|f| f == field),
        "{path}: expected a 422 naming {field}, got {p}"
    );
    p
}

#[tokio::test]
async fn dlt_recovers_the_camera_and_refuses_degenerate_points() {
    let s = start(config()).await;
    let k = k_true();
    let r = rodrigues(&Vector3::new(0.1, -0.2, 0.05));
    let t = Vector3::new(0.3, -0.1, 8.0);
    let mut rng = crate::testdata::Lcg::new(5);
    let world: Vec<[f64; 3]> = (0..20)
        .map(|_| [0, 1, 2].map(|_| f64::from(rng.next_f32()) * 4.0 - 2.0))
        .collect();
    let image: Vec<[f64; 2]> = world
        .iter()
        .map(|x| project_point(x, &k, &[0.0; 5], &r, &t).unwrap())
        .collect();
    let resp = s
        .post(
            "/v1/calibrate/dlt",
            &json!({"world": world, "image": image}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let a: Value = resp.json().await.unwrap();
    let (ka, ra, ta) = (m3(&a["K"]), m3(&a["R"]), v3(&a["t"]));
    assert!((ka - k).norm() / k.norm() < 1e-4, "K {ka}");
    assert!((ra - r).norm() < 1e-4, "R {ra}");
    assert!((ta - t).norm() / t.norm() < 1e-4, "t {ta}");
    assert!(a["rms"].as_f64().unwrap() < 1e-6);
    assert_eq!(a["P"].as_array().unwrap().len(), 3);

    let flat: Vec<[f64; 3]> = world.iter().map(|p| [p[0], p[1], 0.0]).collect();
    expect_422(
        &s,
        "/v1/calibrate/dlt",
        &json!({"world": flat, "image": image}),
        "world",
    )
    .await;
    expect_422(
        &s,
        "/v1/calibrate/dlt",
        &json!({"world": &world[..5], "image": &image[..5]}),
        "world",
    )
    .await;
    expect_422(
        &s,
        "/v1/calibrate/dlt",
        &json!({"world": world, "image": &image[..19]}),
        "image",
    )
    .await;
    s.stop().await;
}

#[tokio::test]
async fn corners_are_the_kernels_and_absent_boards_are_not_errors() {
    let s = start(config()).await;
    let resp = s
        .post(
            "/v1/calibrate/corners",
            &json!({"image": jpg("left01"), "pattern": [9, 6]}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let a: Value = resp.json().await.unwrap();
    assert_eq!(a["found"], true);
    let img = crate::testdata::load_gray("opencv-calibration/left01.jpg");
    let direct = find_chessboard(&img, &ChessboardParams::new(9, 6), Stop::never())
        .unwrap()
        .unwrap();
    let got = pts(&a["corners"]);
    assert_eq!(got.len(), direct.len());
    for (a, b) in got.iter().zip(&direct) {
        // JSON carries f64 to the last digit but one.
        assert!((a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9);
    }

    // A photo without a board: found false, no error.
    let resp = s
        .post(
            "/v1/calibrate/corners",
            &json!({"image": data(&home_jpg()), "pattern": [9, 6]}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let a: Value = resp.json().await.unwrap();
    assert_eq!(a["found"], false);
    assert_eq!(a["corners"], json!([]));

    for pattern in [json!([1, 6]), json!([2, 2]), json!([9, 65])] {
        expect_422(
            &s,
            "/v1/calibrate/corners",
            &json!({"image": jpg("left01"), "pattern": pattern}),
            "pattern",
        )
        .await;
    }
    expect_422(
        &s,
        "/v1/calibrate/corners",
        &json!({"image": jpg("left01"), "pattern": [9, 6], "subpix_window": 0}),
        "subpix_window",
    )
    .await;
    s.stop().await;
}

/// Views of a 9 x 6 unit board by `k_true` with `d`, exact.
fn synthetic_views(d: &[f64; 5]) -> Vec<Value> {
    let board: Vec<[f64; 3]> = (0..6)
        .flat_map(|r| (0..9).map(move |c| [c as f64, r as f64, 0.0]))
        .collect();
    let poses = [
        ([0.3, 0.1, 0.0], [-4.0, -2.5, 14.0]),
        ([-0.25, 0.3, 0.1], [-4.5, -3.0, 13.0]),
        ([0.1, -0.35, -0.1], [-3.5, -2.0, 15.0]),
        ([-0.3, -0.2, 0.2], [-4.0, -3.0, 12.0]),
        ([0.2, 0.35, -0.15], [-5.0, -2.5, 14.5]),
    ];
    poses
        .iter()
        .map(|(w, t)| {
            let r = rodrigues(&Vector3::from(*w));
            let t = Vector3::from(*t);
            let image: Vec<[f64; 2]> = board
                .iter()
                .map(|x| project_point(x, &k_true(), d, &r, &t).unwrap())
                .collect();
            json!({"world": board, "image": image})
        })
        .collect()
}

#[tokio::test]
async fn camera_from_views_and_from_images() {
    let s = start(config()).await;
    let d = [-0.2, 0.05, 0.001, -0.0005, 0.0];
    let views = synthetic_views(&d);
    let resp = s
        .post(
            "/v1/calibrate/camera",
            &json!({"views": views, "image_size": [640, 480]}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let a: Value = resp.json().await.unwrap();
    let k = m3(&a["K"]);
    assert!((k - k_true()).norm() < 1e-3, "K {k}");
    let got = dist(&a["dist"]);
    for i in 0..4 {
        assert!((got[i] - d[i]).abs() < 1e-4, "dist {got:?}");
    }
    assert!(a["rms"].as_f64().unwrap() < 1e-4);
    assert_eq!(a["views"].as_array().unwrap().len(), 5);
    assert_eq!(a["views"][2]["index"], 2);

    // Flags hold their parameters.
    let resp = s
        .post(
            "/v1/calibrate/camera",
            &json!({"views": views, "image_size": [640, 480], "fix_principal_point": true,
                "fix_aspect_ratio": true, "zero_tangent": true, "fix_k3": true}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let a: Value = resp.json().await.unwrap();
    let k = m3(&a["K"]);
    assert_eq!((k[(0, 2)], k[(1, 2)]), (319.5, 239.5));
    assert_eq!(k[(0, 0)], k[(1, 1)]);
    assert_eq!(&dist(&a["dist"])[2..], &[0.0; 3]);

    // Images: four of OpenCV's left views and noise without a board (left out, named by found).
    let noise = crate::testdata::noise(640, 480, 1, 3);
    let mut images: Vec<Value> = ["01", "02", "03", "04"]
        .iter()
        .map(|n| jpg(&format!("left{n}")))
        .collect();
    images.insert(2, raw(640, 480, 1, noise.data()));
    let resp = s
        .post(
            "/v1/calibrate/camera",
            &json!({"images": images, "pattern": [9, 6], "square": 2.0}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let a: Value = resp.json().await.unwrap();
    assert_eq!(a["found"], json!([true, true, false, true, true]));
    let idx: Vec<u64> = a["views"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["index"].as_u64().unwrap())
        .collect();
    assert_eq!(idx, [0, 1, 3, 4]);
    let k = m3(&a["K"]);
    assert!((k[(0, 0)] - 536.0).abs() < 15.0, "fx {}", k[(0, 0)]);
    // The kernel on the same corners gives the same answer.
    let params = ChessboardParams::new(9, 6);
    let views: Vec<fovea::kernels::calibrate::zhang::View> = ["01", "02", "03", "04"]
        .iter()
        .map(|n| {
            let img = crate::testdata::load_gray(format!("opencv-calibration/left{n}.jpg"));
            let c = find_chessboard(&img, &params, Stop::never())
                .unwrap()
                .unwrap();
            fovea::kernels::calibrate::zhang::View {
                world: (0..6)
                    .flat_map(|r| (0..9).map(move |c| [c as f64 * 2.0, r as f64 * 2.0, 0.0]))
                    .collect(),
                image: c,
            }
        })
        .collect();
    let direct = fovea::kernels::calibrate::zhang::calibrate_camera(
        &views,
        &fovea::kernels::calibrate::zhang::CalibrationParams::new(640, 480),
        Stop::never(),
    )
    .unwrap();
    assert!((k - direct.k).norm() < 1e-9);
    assert!((a["rms"].as_f64().unwrap() - direct.rms).abs() < 1e-12);
    s.stop().await;
}

#[tokio::test]
async fn camera_refuses_degenerate_input_naming_the_field() {
    let s = start(config()).await;
    let p = "/v1/calibrate/camera";
    let views = synthetic_views(&[0.0; 5]);
    // One view only.
    expect_422(
        &s,
        p,
        &json!({"views": &views[..1], "image_size": [640, 480]}),
        "views",
    )
    .await;
    // Mismatched lengths.
    let mut bad = views.clone();
    bad[1]["image"].as_array_mut().unwrap().pop();
    expect_422(
        &s,
        p,
        &json!({"views": bad, "image_size": [640, 480]}),
        "views[1].image",
    )
    .await;
    // Views need image_size.
    expect_422(&s, p, &json!({"views": views}), "image_size").await;
    // Neither / both forms.
    expect_422(&s, p, &json!({"image_size": [640, 480]}), "images").await;
    // Boards found in only one image: say which failed.
    let home = raw(640, 480, 1, crate::testdata::noise(640, 480, 1, 9).data());
    let e = expect_422(
        &s,
        p,
        &json!({"images": [jpg("left01"), home.clone(), home], "pattern": [9, 6]}),
        "images",
    )
    .await;
    let msg = e["errors"][0]["message"].as_str().unwrap();
    assert!(
        msg.contains("images[1]") && msg.contains("images[2]"),
        "{msg}"
    );
    // A pattern that cannot be a chessboard; images of two sizes.
    expect_422(
        &s,
        p,
        &json!({"images": [jpg("left01")], "pattern": [1, 1]}),
        "pattern",
    )
    .await;
    expect_422(
        &s,
        p,
        &json!({"images": [jpg("left01"), data(&home_jpg())], "pattern": [9, 6]}),
        "images[1]",
    )
    .await;
    s.stop().await;
}

#[tokio::test]
async fn a_heavy_calibration_is_cancelled_at_its_deadline() {
    let mut cfg = config();
    cfg.deadline = std::time::Duration::from_millis(150);
    let s = start(cfg).await;
    let images: Vec<Value> = NUMS.iter().map(|n| jpg(&format!("left{n}"))).collect();
    let t = std::time::Instant::now();
    let resp = s
        .post(
            "/v1/calibrate/camera",
            &json!({"images": images, "pattern": [9, 6]}),
        )
        .await;
    problem(resp, 504).await;
    assert!(t.elapsed() < std::time::Duration::from_secs(5));
    // Too many images is refused before any work.
    let many: Vec<Value> = (0..65).map(|_| json!({"data": ""})).collect();
    expect_422(
        &s,
        "/v1/calibrate/camera",
        &json!({"images": many, "pattern": [9, 6]}),
        "images",
    )
    .await;
    s.stop().await;
}

#[tokio::test]
async fn undistort_and_project_are_the_kernels() {
    let s = start(config()).await;
    let img = crate::testdata::load_gray("opencv-calibration/left01.jpg");
    let k = Matrix3::new(536.0, 0.0, 342.0, 0.0, 536.0, 235.0, 0.0, 0.0, 1.0);
    let d = [-0.265, -0.047, 0.0018, -0.0003, 0.25];
    let new_k = Matrix3::new(480.0, 0.0, 320.0, 0.0, 480.0, 240.0, 0.0, 0.0, 1.0);
    let rows = |m: &Matrix3<f64>| -> Vec<Vec<f64>> {
        (0..3)
            .map(|i| (0..3).map(|j| m[(i, j)]).collect())
            .collect()
    };
    let resp = s
        .post(
            "/v1/calibrate/undistort",
            &json!({"image": jpg("left01"), "K": rows(&k), "dist": d, "new_K": rows(&new_k), "encoding": "raw"}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let a: Value = resp.json().await.unwrap();
    assert_eq!(m3(&a["K"]), new_k);
    let (w, h, _, got) = decode_output(&a["image"]);
    let map = rectify_map(&k, &d, &Matrix3::identity(), &new_k, w, h, Stop::never()).unwrap();
    let want: Image = remap(
        &img,
        &map,
        w,
        h,
        WarpSampling::Bilinear,
        Padding::Zero,
        Stop::never(),
    )
    .unwrap();
    assert_eq!(got, want.data());
    // The default PNG answer is the byte remap, within one level of the float one.
    let resp = s
        .post(
            "/v1/calibrate/undistort",
            &json!({"image": jpg("left01"), "K": rows(&k), "dist": d, "new_K": rows(&new_k)}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let a: Value = resp.json().await.unwrap();
    let (_, _, _, png) = decode_output(&a["image"]);
    let img8 = fovea::kernels::Image8::from_f32_rounded(&img);
    let want8 = remap8(&img8, &map, w, h, Padding::Zero, Stop::never()).unwrap();
    let png: Vec<u8> = png.iter().map(|v| (v * 255.0).round() as u8).collect();
    assert_eq!(png, want8.data());
    for (p, f) in png.iter().zip(want.data()) {
        assert!((f32::from(*p) - f * 255.0).abs() <= 0.5 + 255.0 / 2048.0 + 1e-3);
    }
    // A straight board edge stays straight: the found corners of a row lie on a line.
    let und = Image::from_vec(w, h, 1, got).unwrap();
    let c = find_chessboard(&und, &ChessboardParams::new(9, 6), Stop::never())
        .unwrap()
        .unwrap();
    let row = &c[..9];
    let (a0, b0) = (row[0], row[8]);
    let worst = row
        .iter()
        .map(|p| {
            ((b0[0] - a0[0]) * (p[1] - a0[1]) - (b0[1] - a0[1]) * (p[0] - a0[0])).abs()
                / (b0[0] - a0[0]).hypot(b0[1] - a0[1])
        })
        .fold(0.0, f64::max);
    assert!(
        worst < 0.5,
        "a row of undistorted corners is {worst} px off its line"
    );
    expect_422(
        &s,
        "/v1/calibrate/undistort",
        &json!({"image": jpg("left01"), "K": [[0, 0, 1], [0, 1, 1], [0, 0, 1]], "dist": d}),
        "K",
    )
    .await;
    expect_422(
        &s,
        "/v1/calibrate/undistort",
        &json!({"image": jpg("left01"), "K": rows(&k), "dist": [0, 0, 0, 0, 0, 0]}),
        "dist",
    )
    .await;

    let r = rodrigues(&Vector3::new(0.1, 0.2, -0.1));
    let t = Vector3::new(0.5, -0.2, 3.0);
    let world = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.5, 0.2],
        [-1.0, 0.3, 1.0],
        [0.0, 0.0, -10.0],
    ];
    let resp = s
        .post(
            "/v1/calibrate/project",
            &json!({"world": world, "K": rows(&k), "dist": d, "R": rows(&r), "t": [t[0], t[1], t[2]]}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let a: Value = resp.json().await.unwrap();
    for (i, x) in world.iter().enumerate() {
        match project_point(x, &k, &d, &r, &t) {
            Some(p) => {
                let q = pts(&json!([a["image"][i]]))[0];
                assert!((q[0] - p[0]).abs() < 1e-9 && (q[1] - p[1]).abs() < 1e-9);
            }
            None => assert!(a["image"][i].is_null()),
        }
    }
    assert!(a["image"][3].is_null());
    let bad_r = [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    expect_422(
        &s,
        "/v1/calibrate/project",
        &json!({"world": world, "K": rows(&k), "R": bad_r}),
        "R",
    )
    .await;
    s.stop().await;
}

#[tokio::test]
async fn focal_from_orthogonal_vanishing_points() {
    let s = start(config()).await;
    let k = Matrix3::new(700.0, 0.0, 319.5, 0.0, 700.0, 239.5, 0.0, 0.0, 1.0);
    let r = rodrigues(&Vector3::new(0.2, 0.5, 0.1));
    let vp = |c: usize| {
        let v = k * r.column(c);
        [v[0] / v[2], v[1] / v[2]]
    };
    let resp = s
        .post(
            "/v1/calibrate/focal-from-vanishing",
            &json!({"vanishing_points": [vp(0), vp(2)], "image_size": [640, 480]}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let a: Value = resp.json().await.unwrap();
    assert!((a["focal"].as_f64().unwrap() - 700.0).abs() < 1e-6, "{a}");
    assert_eq!(a["K"][0][2], 319.5);
    expect_422(
        &s,
        "/v1/calibrate/focal-from-vanishing",
        &json!({"vanishing_points": [[400.0, 240.0], [500.0, 240.0]], "image_size": [640, 480]}),
        "vanishing_points",
    )
    .await;
    expect_422(
        &s,
        "/v1/calibrate/focal-from-vanishing",
        &json!({"vanishing_points": [vp(0), vp(2)]}),
        "principal_point",
    )
    .await;
    s.stop().await;
}

/// Rectified pixels of the left and right corners of a pair under the rectify answer `rect`.
fn rectified(
    corners: &[[f64; 2]],
    k: &Matrix3<f64>,
    d: &[f64; 5],
    r: &Matrix3<f64>,
    p: &Value,
) -> Vec<[f64; 2]> {
    let knew = Matrix3::from_fn(|i, j| p[i][j].as_f64().unwrap());
    corners
        .iter()
        .map(|c| undistort_pixel(*c, k, d, r, &knew).unwrap())
        .collect()
}

#[tokio::test]
async fn stereo_then_rectify_then_disparity_on_opencvs_pairs() {
    let s = start(config()).await;
    // The rig from six pairs of images (each camera calibrated first).
    let pick = ["01", "02", "03", "04", "05", "06"];
    let left: Vec<Value> = pick.iter().map(|n| jpg(&format!("left{n}"))).collect();
    let right: Vec<Value> = pick.iter().map(|n| jpg(&format!("right{n}"))).collect();
    let resp = s
        .post(
            "/v1/calibrate/stereo",
            &json!({"left_images": left, "right_images": right, "pattern": [9, 6], "square": 1.0}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let rig: Value = resp.json().await.unwrap();
    let t = v3(&rig["t"]);
    println!("rig: rms {} t {t:?}", rig["rms"]);
    assert!((t.norm() - 3.345).abs() < 0.1, "|t| {}", t.norm());
    assert!(rig["rms"].as_f64().unwrap() < 1.0);
    assert_eq!(rig["pairs"], json!([0, 1, 2, 3, 4, 5]));
    assert!(rig["rms_left"].is_number() && rig["rms_right"].is_number());
    // E and F are consistent with R, t: the corners of a pair satisfy x_r^T F x_l ~ 0.
    let f = m3(&rig["F"]);

    // Rectify pair 01 with its images.
    let body = json!({
        "K_left": rig["K_left"], "dist_left": rig["dist_left"],
        "K_right": rig["K_right"], "dist_right": rig["dist_right"],
        "R": rig["R"], "t": rig["t"], "image_size": [640, 480],
        "left": jpg("left01"), "right": jpg("right01"), "encoding": "raw"
    });
    let resp = s.post("/v1/calibrate/rectify", &body).await;
    assert_eq!(resp.status(), 200);
    let rect: Value = resp.json().await.unwrap();
    let params = ChessboardParams::new(9, 6);
    let cl = find_chessboard(
        &crate::testdata::load_gray("opencv-calibration/left01.jpg"),
        &params,
        Stop::never(),
    )
    .unwrap()
    .unwrap();
    let cr = find_chessboard(
        &crate::testdata::load_gray("opencv-calibration/right01.jpg"),
        &params,
        Stop::never(),
    )
    .unwrap()
    .unwrap();
    // F relates undistorted pixels.
    let und = |p: &[f64; 2], k: &Value, d: &Value| {
        let k = m3(k);
        undistort_pixel(*p, &k, &dist(d), &Matrix3::identity(), &k).unwrap()
    };
    let ul: Vec<[f64; 2]> = cl
        .iter()
        .map(|p| und(p, &rig["K_left"], &rig["dist_left"]))
        .collect();
    let ur: Vec<[f64; 2]> = cr
        .iter()
        .map(|p| und(p, &rig["K_right"], &rig["dist_right"]))
        .collect();
    let epi = ul
        .iter()
        .zip(&ur)
        .map(|(a, b)| {
            let l = f * Vector3::new(a[0], a[1], 1.0);
            (Vector3::new(b[0], b[1], 1.0).dot(&l) / l[0].hypot(l[1])).abs()
        })
        .sum::<f64>()
        / ul.len() as f64;
    assert!(epi < 1.0, "mean distance to the epipolar lines {epi} px");
    let rl = rectified(
        &cl,
        &m3(&rig["K_left"]),
        &dist(&rig["dist_left"]),
        &m3(&rect["R_left"]),
        &rect["P_left"],
    );
    let rr = rectified(
        &cr,
        &m3(&rig["K_right"]),
        &dist(&rig["dist_right"]),
        &m3(&rect["R_right"]),
        &rect["P_right"],
    );
    let dy = rl
        .iter()
        .zip(&rr)
        .map(|(a, b)| (a[1] - b[1]).abs())
        .sum::<f64>()
        / rl.len() as f64;
    println!("rectified pair 01: mean vertical offset {dy:.4} px");
    assert!(dy < 0.5);
    // The rectified images show the board where the rectified corners say.
    let (w, h, _, lpix) = decode_output(&rect["left"]);
    let limg = Image::from_vec(w, h, 1, lpix).unwrap();
    let found = find_chessboard(&limg, &params, Stop::never())
        .unwrap()
        .unwrap();
    let moved = found
        .iter()
        .zip(&rl)
        .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
        .sum::<f64>()
        / found.len() as f64;
    assert!(
        moved < 0.3,
        "corners of the rectified image are {moved} px from the mapped ones"
    );

    // Disparity on the rectified pair: at the board's corners it lies on a plane.
    let dmax = rl
        .iter()
        .zip(&rr)
        .map(|(a, b)| a[0] - b[0])
        .fold(0.0, f64::max);
    let dmin = rl
        .iter()
        .zip(&rr)
        .map(|(a, b)| a[0] - b[0])
        .fold(f64::INFINITY, f64::min);
    let resp = s
        .post(
            "/v1/stereo/disparity",
            &json!({"left": rect["left"].clone().as_object().map(|o| json!({"raw": o["data"], "width": w, "height": h, "channels": 1})).unwrap(),
                "right": rect["right"].clone().as_object().map(|o| json!({"raw": o["data"], "width": w, "height": h, "channels": 1})).unwrap(),
                "min_disparity": (dmin - 16.0).floor() as i32, "max_disparity": (dmax + 16.0).ceil() as i32}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let disp: Value = resp.json().await.unwrap();
    let (dw, _, _, dv) = decode_output(&disp["disparity"]);
    let samples: Vec<(f64, f64, f64)> = rl
        .iter()
        .filter_map(|p| {
            // The median disparity of the 5 x 5 pixels around the corner.
            let (x, y) = (p[0].round() as usize, p[1].round() as usize);
            let mut v: Vec<f32> = (y - 2..=y + 2)
                .flat_map(|j| (x - 2..=x + 2).map(move |i| (i, j)))
                .map(|(i, j)| dv[j * dw + i])
                .filter(|d| d.is_finite())
                .collect();
            v.sort_by(f32::total_cmp);
            (v.len() >= 13).then(|| (p[0], p[1], f64::from(v[v.len() / 2])))
        })
        .collect();
    assert!(
        samples.len() >= 45,
        "only {} corners have a disparity",
        samples.len()
    );
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for &(x, y, d) in &samples {
        let row = Vector3::new(x, y, 1.0);
        ata += row * row.transpose();
        atb += row * d;
    }
    let plane = ata.cholesky().unwrap().solve(&atb);
    let res: Vec<f64> = samples
        .iter()
        .map(|&(x, y, d)| (plane[0] * x + plane[1] * y + plane[2] - d).abs())
        .collect();
    let worst = res.iter().copied().fold(0.0, f64::max);
    let rms = (res.iter().map(|r| r * r).sum::<f64>() / res.len() as f64).sqrt();
    println!("residuals: rms {rms:.3} px, worst {worst:.3} px");
    let mean_truth = rl.iter().zip(&rr).map(|(a, b)| a[0] - b[0]).sum::<f64>() / rl.len() as f64;
    println!(
        "disparity at {} corners: plane within {worst:.3} px (mean corner disparity {mean_truth:.2})",
        samples.len()
    );
    assert!(worst <= 0.5);

    // Uncalibrated: Hartley's homographies from F and the corners.
    let resp = s
        .post(
            "/v1/calibrate/rectify",
            &json!({"method": "uncalibrated", "F": rig["F"], "left_points": ul, "right_points": ur,
                "image_size": [640, 480], "left": jpg("left01")}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let un: Value = resp.json().await.unwrap();
    let (hl, hr) = (m3(&un["H_left"]), m3(&un["H_right"]));
    let map = |h: &Matrix3<f64>, p: &[f64; 2]| {
        let v = h * Vector3::new(p[0], p[1], 1.0);
        v[1] / v[2]
    };
    let dy = ul
        .iter()
        .zip(&ur)
        .map(|(a, b)| (map(&hl, a) - map(&hr, b)).abs())
        .sum::<f64>()
        / ul.len() as f64;
    println!("uncalibrated, pair 01: mean vertical offset {dy:.4} px");
    assert!(dy < 1.0, "uncalibrated mean vertical offset {dy}");
    assert!(un["left"].is_object() && un["right"].is_null() && un["Q"].is_null());
    s.stop().await;
}

#[tokio::test]
async fn stereo_from_views_and_its_422s() {
    let s = start(config()).await;
    let k = k_true();
    let rr = rodrigues(&Vector3::new(0.01, -0.04, 0.005));
    let tr = Vector3::new(-3.0, 0.05, 0.1);
    let board: Vec<[f64; 3]> = (0..6)
        .flat_map(|r| (0..9).map(move |c| [c as f64, r as f64, 0.0]))
        .collect();
    let views: Vec<Value> = [
        ([0.3, 0.1, 0.0], [-3.0, -2.5, 14.0]),
        ([-0.25, 0.3, 0.1], [-4.5, -3.0, 13.0]),
        ([0.1, -0.35, -0.1], [-2.5, -2.0, 15.0]),
    ]
    .iter()
    .map(|(w, t)| {
        let r = rodrigues(&Vector3::from(*w));
        let t = Vector3::from(*t);
        let (r2, t2) = (rr * r, rr * t + tr);
        let l: Vec<[f64; 2]> = board
            .iter()
            .map(|x| project_point(x, &k, &[0.0; 5], &r, &t).unwrap())
            .collect();
        let rt: Vec<[f64; 2]> = board
            .iter()
            .map(|x| project_point(x, &k, &[0.0; 5], &r2, &t2).unwrap())
            .collect();
        json!({"world": board, "left": l, "right": rt})
    })
    .collect();
    let kk: Vec<Vec<f64>> = (0..3)
        .map(|i| (0..3).map(|j| k[(i, j)]).collect())
        .collect();
    let body = json!({"views": views, "image_size": [640, 480], "K_left": kk, "K_right": kk});
    let resp = s.post("/v1/calibrate/stereo", &body).await;
    assert_eq!(resp.status(), 200);
    let a: Value = resp.json().await.unwrap();
    assert!((m3(&a["R"]) - rr).norm() < 1e-6);
    assert!((v3(&a["t"]) - tr).norm() < 1e-6);
    assert!(a["rms"].as_f64().unwrap() < 1e-6);
    assert!(a.get("rms_left").is_none());

    let p = "/v1/calibrate/stereo";
    let mut bad = body.clone();
    bad["views"][0]["right"].as_array_mut().unwrap().pop();
    expect_422(&s, p, &bad, "views[0].right").await;
    let mut bad = body.clone();
    bad.as_object_mut().unwrap().remove("K_left");
    bad["views"] = json!([views[0]]);
    expect_422(&s, p, &bad, "views").await;
    let mut bad = body.clone();
    bad["dist_right"] = json!([0.1]);
    bad.as_object_mut().unwrap().remove("K_right");
    expect_422(&s, p, &bad, "dist_right").await;
    let home = raw(640, 480, 1, crate::testdata::noise(640, 480, 1, 9).data());
    expect_422(
        &s,
        p,
        &json!({"left_images": [jpg("left01"), jpg("left02")], "right_images": [jpg("right01")], "pattern": [9, 6]}),
        "right_images",
    )
    .await;
    let e = expect_422(
        &s,
        p,
        &json!({"left_images": [jpg("left01"), home.clone()], "right_images": [jpg("right01"), jpg("right02")], "pattern": [9, 6]}),
        "left_images",
    )
    .await;
    assert!(
        e["errors"][0]["message"]
            .as_str()
            .unwrap()
            .contains("left_images[1]")
    );
    // Rectify's own: a zero baseline, missing inputs of the method.
    let rect = json!({"K_left": kk, "K_right": kk, "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [0, 0, 0], "image_size": [640, 480]});
    expect_422(&s, "/v1/calibrate/rectify", &rect, "t").await;
    let mut no_r = rect.clone();
    no_r.as_object_mut().unwrap().remove("R");
    expect_422(&s, "/v1/calibrate/rectify", &no_r, "R").await;
    expect_422(
        &s,
        "/v1/calibrate/rectify",
        &json!({"method": "uncalibrated", "F": [[0, 0, 0], [0, 0, -1], [0, 1, 0]], "image_size": [640, 480]}),
        "left_points",
    )
    .await;
    s.stop().await;
}
