//! Stereo and flow routes: synthetic shifts recovered through the wire, answers equal the
//! kernels, sizes and budgets refused by field.

use fovea::kernels::flow::{DenseFlowParams, dense_flow, write_flo};
use fovea::kernels::{Image, Stop};
use serde_json::{Value, json};

use crate::common::*;

/// A textured image, and the same shifted right by `d` pixels.
fn pair(w: usize, h: usize, d: usize) -> (Image, Image) {
    let tex = |x: isize, y: usize| {
        let v = ((x * 7 + (y as isize) * 13) % 29) as f32 / 28.0;
        0.25 + 0.5 * ((x as f32 * 0.9).sin() * (y as f32 * 0.7).cos() * 0.5 + 0.5) * 0.5 + 0.25 * v
    };
    let left = Image::from_fn(w, h, 1, |x, y, _| tex(x as isize, y));
    let right = Image::from_fn(w, h, 1, |x, y, _| tex(x as isize + d as isize, y));
    (left, right)
}

#[tokio::test]
async fn disparity_recovers_a_constant_shift() {
    let s = start(config()).await;
    let (l, r) = pair(96, 48, 5);
    let body = json!({"left": raw(96, 48, 1, l.data()), "right": raw(96, 48, 1, r.data()), "max_disparity": 16, "visualize": true});
    let resp: Value = s
        .post("/v1/stereo/disparity", &body)
        .await
        .json()
        .await
        .unwrap();
    let (_, _, _, d) = decode_output(&resp["disparity"]);
    // Interior pixels (away from the occluded left border) all find d = 5.
    let good = (0..48)
        .flat_map(|y| (20..90).map(move |x| (x, y)))
        .filter(|&(x, y)| (d[y * 96 + x] - 5.0).abs() < 0.5)
        .count();
    assert!(good as f64 > 0.95 * 70.0 * 48.0, "{good}");
    assert!(resp["valid_fraction"].as_f64().unwrap() > 0.8);
    assert_eq!(resp["picture"]["channels"], 3);
    // KITTI png16: d x 256.
    let body = json!({"left": raw(96, 48, 1, l.data()), "right": raw(96, 48, 1, r.data()), "max_disparity": 16, "encoding": "png16"});
    let resp: Value = s
        .post("/v1/stereo/disparity", &body)
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(resp["disparity"]["encoding"], "png16");
    // Errors.
    let p = problem(s.post("/v1/stereo/disparity", &json!({"left": raw(96, 48, 1, l.data()), "right": raw(4, 4, 1, &[0.0; 16]), "max_disparity": 16})).await, 422).await;
    assert_eq!(fields(&p), ["right"]);
    let p = problem(s.post("/v1/stereo/disparity", &json!({"left": raw(96, 48, 1, l.data()), "right": raw(96, 48, 1, r.data()), "max_disparity": 0})).await, 422).await;
    assert_eq!(fields(&p), ["max_disparity"]);
    let p = problem(s.post("/v1/stereo/disparity", &json!({"left": raw(96, 48, 1, l.data()), "right": raw(96, 48, 1, r.data()), "max_disparity": 16, "paths": 5})).await, 422).await;
    assert_eq!(fields(&p), ["paths"]);
    // Belief propagation through the route: the same shift, and its settings validated by field.
    let body = json!({"left": raw(96, 48, 1, l.data()), "right": raw(96, 48, 1, r.data()), "max_disparity": 16, "method": "bp", "bp_levels": 3, "bp_iterations": 4});
    let resp: Value = s
        .post("/v1/stereo/disparity", &body)
        .await
        .json()
        .await
        .unwrap();
    let (_, _, _, d) = decode_output(&resp["disparity"]);
    let good = (0..48)
        .flat_map(|y| (20..90).map(move |x| (x, y)))
        .filter(|&(x, y)| (d[y * 96 + x] - 5.0).abs() < 0.5)
        .count();
    assert!(good as f64 > 0.95 * 70.0 * 48.0, "bp: {good}");
    let p = problem(s.post("/v1/stereo/disparity", &json!({"left": raw(96, 48, 1, l.data()), "right": raw(96, 48, 1, r.data()), "max_disparity": 16, "method": "bp", "bp_levels": 9})).await, 422).await;
    assert_eq!(fields(&p), ["bp_levels"]);
    // Depth: f B / d.
    let disp = Image::filled(4, 2, 1, 8.0);
    let body = json!({"disparity": raw(4, 2, 1, disp.data()), "focal": 100.0, "baseline": 0.5, "K": [[100, 0, 2], [0, 100, 1], [0, 0, 1]]});
    let resp: Value = s
        .post("/v1/stereo/depth", &body)
        .await
        .json()
        .await
        .unwrap();
    assert!(
        decode_output(&resp["depth"])
            .3
            .iter()
            .all(|&z| (z - 6.25).abs() < 1e-5)
    );
    assert!(resp["ply"].as_str().unwrap().starts_with("ply"));
    let p = problem(
        s.post(
            "/v1/stereo/depth",
            &json!({"disparity": raw(4, 2, 1, disp.data()), "focal": -1, "baseline": 1}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["focal"]);
    s.stop().await;
}

#[tokio::test]
async fn flow_routes_match_the_kernels_and_speak_flo() {
    let s = start(config()).await;
    let (f1, _) = pair(64, 48, 0);
    // frame2 is frame1 moved right by 2 px: the flow is (2, 0).
    let f2 = Image::from_fn(64, 48, 1, |x, y, _| f1.get(x.saturating_sub(2), y, 0));
    let body = json!({"frame1": raw(64, 48, 1, f1.data()), "frame2": raw(64, 48, 1, f2.data()), "method": "horn-schunck", "flo": true, "visualize": true});
    let resp: Value = s.post("/v1/flow/dense", &body).await.json().await.unwrap();
    let (w, h, c, flow) = decode_output(&resp["flow"]);
    assert_eq!((w, h, c), (64, 48, 2));
    let want = dense_flow(
        &f1,
        &f2,
        &DenseFlowParams {
            method: fovea::kernels::flow::DenseMethod::HornSchunck(Default::default()),
        },
        Stop::never(),
    )
    .unwrap();
    assert_eq!(flow, want.data());
    assert_eq!(resp["picture"]["channels"], 3);
    // Evaluate our flow (as .flo) against the true (2, 0).
    let truth = Image::from_fn(64, 48, 2, |_, _, c| if c == 0 { 2.0 } else { 0.0 });
    let body = json!({"flow": {"data": resp["flo"]}, "gt": data(&write_flo(&truth))});
    let e: Value = s
        .post("/v1/flow/evaluate", &body)
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(e["known"], 64 * 48);
    assert!(e["epe"].as_f64().unwrap() < 0.5, "{e}");
    // Sparse LK tracks interior points by (2, 0).
    let pts = json!([[20.0, 20.0], [30.0, 25.0], [40.0, 30.0]]);
    let body = json!({"frame1": raw(64, 48, 1, f1.data()), "frame2": raw(64, 48, 1, f2.data()), "points": pts, "window": 11, "levels": 2});
    let r: Value = s.post("/v1/flow/sparse", &body).await.json().await.unwrap();
    for (i, p) in r["points"].as_array().unwrap().iter().enumerate() {
        assert_eq!(r["status"][i], true);
        assert!(
            (p[0].as_f64().unwrap() - pts[i][0].as_f64().unwrap() - 2.0).abs() < 0.1,
            "{r}"
        );
    }
    let feats: Value = s
        .post(
            "/v1/flow/features",
            &json!({"image": raw(64, 48, 1, f1.data()), "max_corners": 10}),
        )
        .await
        .json()
        .await
        .unwrap();
    assert!(!feats["points"].as_array().unwrap().is_empty());
    // Warp frame2 back by the true flow: frame1 again away from the left border.
    let body = json!({"frame2": raw(64, 48, 1, f2.data()), "flow": raw(64, 48, 2, truth.data()), "encoding": "raw"});
    let wr: Value = s.post("/v1/flow/warp", &body).await.json().await.unwrap();
    let back = decode_output(&wr["image"]).3;
    for y in 0..48 {
        for x in 4..60 {
            assert!((back[y * 64 + x] - f1.get(x, y, 0)).abs() < 1e-5);
        }
    }
    // Errors name fields.
    for (path, body, field) in [
        (
            "/v1/flow/dense",
            json!({"frame1": raw(4, 4, 1, &[0.0; 16]), "frame2": raw(4, 4, 1, &[0.0; 16]), "alpha": 3}),
            "alpha",
        ),
        (
            "/v1/flow/dense",
            json!({"frame1": raw(4, 4, 1, &[0.0; 16]), "frame2": raw(2, 2, 1, &[0.0; 4])}),
            "frame2",
        ),
        (
            "/v1/flow/sparse",
            json!({"frame1": raw(4, 4, 1, &[0.0; 16]), "frame2": raw(4, 4, 1, &[0.0; 16]), "points": []}),
            "points",
        ),
        (
            "/v1/flow/warp",
            json!({"frame2": raw(4, 4, 1, &[0.0; 16]), "flow": raw(4, 4, 1, &[0.0; 16])}),
            "flow",
        ),
        (
            "/v1/flow/features",
            json!({"image": raw(4, 4, 1, &[0.0; 16]), "quality_level": 0}),
            "quality_level",
        ),
    ] {
        let p = problem(s.post(path, &body).await, 422).await;
        assert_eq!(fields(&p), [field], "{path}");
    }
    s.stop().await;
}

/// `method: "fast"` (dense inverse search) on RubberWhale through the socket: the answer is
/// the kernel's, and `/v1/flow/evaluate` scores it against Middlebury's ground truth at about
/// DIS medium's accuracy (0.223 px on this pair).
#[tokio::test]
async fn fast_flow_is_dense_inverse_search_on_rubberwhale() {
    let s = start(config()).await;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/middlebury-flow/RubberWhale");
    let read = |name: &str| std::fs::read(dir.join(name)).unwrap();
    let (p1, p2) = (read("frame10_gray.png"), read("frame11_gray.png"));
    let body = json!({"frame1": data(&p1), "frame2": data(&p2), "method": "fast", "flo": true});
    let resp = s.post("/v1/flow/dense", &body).await;
    assert_eq!(resp.status(), 200);
    let resp: Value = resp.json().await.unwrap();
    let (w, h, c, flow) = decode_output(&resp["flow"]);
    assert_eq!((w, h, c), (584, 388, 2));
    let gray = |b: &[u8]| {
        let g = image::load_from_memory(b).unwrap().to_luma8();
        Image::from_vec(
            584,
            388,
            1,
            g.pixels().map(|p| p.0[0] as f32 / 255.0).collect(),
        )
        .unwrap()
    };
    let want = dense_flow(
        &gray(&p1),
        &gray(&p2),
        &DenseFlowParams {
            method: fovea::kernels::flow::DenseMethod::Dis(Default::default()),
        },
        Stop::never(),
    )
    .unwrap();
    assert_eq!(flow, want.data());
    let body = json!({"flow": {"data": resp["flo"]}, "gt": data(&read("flow10.flo"))});
    let e: Value = s
        .post("/v1/flow/evaluate", &body)
        .await
        .json()
        .await
        .unwrap();
    let epe = e["epe"].as_f64().unwrap();
    println!("fast flow on RubberWhale through the service: EPE {epe:.3}");
    assert!(epe < 0.3, "{e}");
    s.stop().await;
}
