//! The geometry routes through the wire: exact and robust fits, and every degenerate input a
//! 422 naming its field.

use serde_json::{Value, json};

use crate::common::*;

/// `[x, y]` mapped by the row-major homography `h`.
fn apply(h: &[[f64; 3]; 3], p: [f64; 2]) -> [f64; 2] {
    let w = h[2][0] * p[0] + h[2][1] * p[1] + h[2][2];
    [
        (h[0][0] * p[0] + h[0][1] * p[1] + h[0][2]) / w,
        (h[1][0] * p[0] + h[1][1] * p[1] + h[1][2]) / w,
    ]
}

fn matrix(v: &Value) -> [[f64; 3]; 3] {
    let m: Vec<Vec<f64>> = serde_json::from_value(v.clone()).unwrap();
    [0, 1, 2].map(|r| [0, 1, 2].map(|c| m[r][c]))
}

/// A small deterministic generator for test points.
fn points(n: usize, seed: u64) -> Vec<[f64; 2]> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut u = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n).map(|_| [u() * 640.0, u() * 480.0]).collect()
}

const H: [[f64; 3]; 3] = [
    [0.9, 0.08, 25.0],
    [-0.06, 1.05, -12.0],
    [1.2e-4, -8e-5, 1.0],
];

#[tokio::test]
async fn fit_recovers_a_homography_exactly_and_robustly() {
    let s = start(config()).await;
    let src = points(60, 1);
    let mut dst: Vec<[f64; 2]> = src.iter().map(|&p| apply(&H, p)).collect();
    for robust in ["none", "ransac", "msac", "lmeds"] {
        let body = json!({"src": src, "dst": dst, "model": "homography", "robust": robust});
        let resp = s.post("/v1/geometry/fit", &body).await;
        assert_eq!(resp.status(), 200, "{robust}");
        assert!(
            resp.headers()["server-timing"]
                .to_str()
                .unwrap()
                .contains("kernel")
        );
        let v: Value = resp.json().await.unwrap();
        let m = matrix(&v["matrix"]);
        for r in 0..3 {
            for c in 0..3 {
                assert!(
                    (m[r][c] - H[r][c]).abs() < 1e-7 * H[r][c].abs().max(1.0),
                    "{robust} {m:?}"
                );
            }
        }
        assert_eq!(v["inliers"].as_array().unwrap().len(), 60);
        assert!(v["rms"].as_f64().unwrap() < 1e-6);
    }
    // A third of the matches moved far away: RANSAC names the others as inliers.
    for (i, d) in dst.iter_mut().enumerate() {
        if i % 3 == 0 {
            d[0] += 40.0 + i as f64;
            d[1] -= 25.0;
        }
    }
    let body =
        json!({"src": src, "dst": dst, "model": "homography", "robust": "ransac", "seed": 7});
    let v: Value = s
        .post("/v1/geometry/fit", &body)
        .await
        .json()
        .await
        .unwrap();
    let inliers: Vec<usize> = serde_json::from_value(v["inliers"].clone()).unwrap();
    assert_eq!(inliers, (0..60).filter(|i| i % 3 != 0).collect::<Vec<_>>());
    assert!(v["iterations"].as_u64().unwrap() >= 1);
    s.stop().await;
}

#[tokio::test]
async fn fit_every_transform_model() {
    let s = start(config()).await;
    let src = points(12, 2);
    let (c, sn) = (0.4f64.cos(), 0.4f64.sin());
    let cases = [
        (
            "translation",
            [[1.0, 0.0, 5.5], [0.0, 1.0, -3.0], [0.0, 0.0, 1.0]],
        ),
        ("euclidean", [[c, -sn, 5.5], [sn, c, -3.0], [0.0, 0.0, 1.0]]),
        (
            "similarity",
            [
                [2.0 * c, -2.0 * sn, 5.5],
                [2.0 * sn, 2.0 * c, -3.0],
                [0.0, 0.0, 1.0],
            ],
        ),
        (
            "affine",
            [[1.1, 0.3, 5.5], [-0.2, 0.8, -3.0], [0.0, 0.0, 1.0]],
        ),
    ];
    for (model, m) in cases {
        let dst: Vec<[f64; 2]> = src.iter().map(|&p| apply(&m, p)).collect();
        let v: Value = s
            .post(
                "/v1/geometry/fit",
                &json!({"src": src, "dst": dst, "model": model}),
            )
            .await
            .json()
            .await
            .unwrap();
        let got = matrix(&v["matrix"]);
        for r in 0..3 {
            for k in 0..3 {
                assert!((got[r][k] - m[r][k]).abs() < 1e-9, "{model}: {got:?}");
            }
        }
    }
    s.stop().await;
}

#[tokio::test]
async fn fit_degenerate_inputs_are_422_naming_the_field() {
    let s = start(config()).await;
    let src = points(10, 3);
    let dst: Vec<[f64; 2]> = src.iter().map(|&p| apply(&H, p)).collect();
    let line: Vec<[f64; 2]> = (0..10)
        .map(|i| [i as f64 * 10.0, 5.0 + i as f64 * 3.0])
        .collect();
    let random = points(200, 4);
    let random2 = points(200, 5);
    let cases = [
        (
            json!({"src": &src[..3], "dst": &dst[..3], "model": "homography"}),
            "src",
            "at least 4",
        ),
        (
            json!({"src": &src[..7], "dst": &dst[..7], "model": "fundamental"}),
            "src",
            "at least 8",
        ),
        (
            json!({"src": src, "dst": &dst[..9], "model": "affine"}),
            "dst",
            "as many points",
        ),
        (
            json!({"src": line, "dst": dst, "model": "homography"}),
            "src",
            "collinear",
        ),
        (
            json!({"src": src, "dst": line, "model": "affine", "robust": "ransac"}),
            "dst",
            "collinear",
        ),
        (
            json!({"src": vec![[3.0, 3.0]; 5], "dst": &dst[..5], "model": "similarity"}),
            "src",
            "coincide",
        ),
        (
            json!({"src": random, "dst": random2, "model": "homography", "robust": "ransac"}),
            "src",
            "no consensus",
        ),
        (
            json!({"src": src, "dst": dst, "model": "essential"}),
            "K",
            "camera matrix",
        ),
        (
            json!({"src": src, "dst": dst, "model": "homography", "threshold": 0}),
            "threshold",
            "(0,",
        ),
        (
            json!({"src": src, "dst": dst, "model": "homography", "confidence": 1.0}),
            "confidence",
            "(0, 1)",
        ),
        (
            json!({"src": src, "dst": dst, "model": "spline"}),
            "model",
            "unknown variant",
        ),
        (
            json!({"src": [], "dst": [], "model": "translation"}),
            "src",
            "1 to",
        ),
    ];
    for (body, field, text) in cases {
        let p = problem(s.post("/v1/geometry/fit", &body).await, 422).await;
        assert!(fields(&p).iter().any(|f| f == field), "{field}: {p}");
        assert!(p["detail"].as_str().unwrap().contains(text), "{text}: {p}");
    }
    s.stop().await;
}
