//! The geometry routes through the wire: exact and robust fits, and every degenerate input a
//! 422 naming its field.

use fovea::kernels::features::orb::detect_and_describe8;
use fovea::kernels::features::{Features, OrbParams, detect_and_describe};
use fovea::kernels::{Image8, Stop};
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

#[tokio::test]
async fn warp_matches_the_kernel_and_round_trips() {
    use fovea::kernels::warp::{WarpParams, warp_perspective};
    use fovea::kernels::{Image, Stop};
    let s = start(config()).await;
    let img = Image::from_fn(64, 48, 3, |x, y, c| {
        0.5 + 0.4 * ((x as f32) * 0.2 + c as f32).sin() * ((y as f32) * 0.15).cos()
    });
    let h = [[0.95, 0.05, 3.0], [-0.04, 1.02, -2.0], [2e-4, 1e-4, 1.0]];
    let body = json!({"image": raw(64, 48, 3, img.data()), "matrix": h, "encoding": "raw", "offset": [-2.0, 1.0], "width": 70, "height": 50});
    let resp: Value = s
        .post("/v1/geometry/warp", &body)
        .await
        .json()
        .await
        .unwrap();
    let (w, hh, c, got) = decode_output(&resp["image"]);
    assert_eq!((w, hh, c), (70, 50, 3));
    let m = nalgebra::Matrix3::from_fn(|r, k| h[r][k]);
    let p = WarpParams {
        offset: [-2.0, 1.0],
        ..WarpParams::new(70, 50)
    };
    let want = warp_perspective(&img, &m, &p, Stop::never()).unwrap();
    assert_eq!(got, want.data());
    // There and back with the inverse matrix: the interior is the image again.
    let there = json!({"image": raw(64, 48, 3, img.data()), "matrix": h, "encoding": "raw", "interpolation": "bicubic"});
    let v: Value = s
        .post("/v1/geometry/warp", &there)
        .await
        .json()
        .await
        .unwrap();
    let (_, _, _, t) = decode_output(&v["image"]);
    let back = json!({"image": raw(64, 48, 3, &t), "matrix": h, "inverse": true, "encoding": "raw", "interpolation": "bicubic"});
    let v: Value = s
        .post("/v1/geometry/warp", &back)
        .await
        .json()
        .await
        .unwrap();
    let (_, _, _, b) = decode_output(&v["image"]);
    let mut worst = 0.0f32;
    for y in 8..40 {
        for x in 8..56 {
            for k in 0..3 {
                let i = (y * 64 + x) * 3 + k;
                worst = worst.max((b[i] - img.data()[i]).abs());
            }
        }
    }
    assert!(worst < 0.01, "{worst}");
    // An 8-bit PNG in, 8-bit PNG out.
    let v: Value = s
        .post(
            "/v1/geometry/warp",
            &json!({"image": data(&home_jpg()), "matrix": h}),
        )
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(v["image"]["encoding"], "png");
    s.stop().await;
}

#[tokio::test]
async fn warp_refuses_bad_matrices_and_sizes() {
    let s = start(config()).await;
    let img = raw(4, 4, 1, &[0.5; 16]);
    let cases = [
        (
            json!({"image": img, "matrix": [[1, 2, 3], [2, 4, 6], [0, 0, 1]]}),
            "matrix",
        ),
        (
            json!({"image": img, "matrix": [[0, 0, 0], [0, 0, 0], [0, 0, 0]]}),
            "matrix",
        ),
        (
            json!({"image": img, "matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "width": 0}),
            "width",
        ),
        (
            json!({"image": img, "matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "width": 60000, "height": 60000}),
            "width",
        ),
        (
            json!({"image": img, "matrix": [[1, 0, 0], [0, 1, 0]]}),
            "matrix",
        ),
        (
            json!({"image": img, "matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "value": 0.5}),
            "value",
        ),
    ];
    for (body, field) in cases {
        let p = problem(s.post("/v1/geometry/warp", &body).await, 422).await;
        assert!(fields(&p).iter().any(|f| f == field), "{field}: {p}");
    }
    s.stop().await;
}

/// `home.jpg` as an 8-bit image.
fn home() -> image::RgbImage {
    image::load_from_memory(&home_jpg()).unwrap().to_rgb8()
}

fn crop_png(img: &image::RgbImage, x: u32, y: u32, w: u32, h: u32) -> Value {
    let c = image::imageops::crop_imm(img, x, y, w, h).to_image();
    data(&png(&image::DynamicImage::ImageRgb8(c)))
}

#[tokio::test]
async fn features_and_match_through_the_wire() {
    let s = start(config()).await;
    let photo = home();
    let v: Value = s
        .post(
            "/v1/geometry/features",
            &json!({"image": data(&home_jpg()), "max_features": 300}),
        )
        .await
        .json()
        .await
        .unwrap();
    let kps = v["keypoints"].as_array().unwrap();
    assert!(kps.len() > 150 && kps.len() <= 300, "{}", kps.len());
    let d = v["descriptors"].as_array().unwrap();
    assert_eq!(d.len(), kps.len());
    assert_eq!(d[0].as_str().unwrap().len(), 64);
    // An 8-bit file is processed on bytes, a float one on floats: each answer is its kernel's.
    let params = OrbParams {
        max_features: 300,
        ..OrbParams::default()
    };
    let (w, h) = photo.dimensions();
    let img8 = Image8::from_vec(w as usize, h as usize, 3, photo.as_raw().clone()).unwrap();
    let positions = |v: &Value| -> Vec<(f64, f64)> {
        v["keypoints"]
            .as_array()
            .unwrap()
            .iter()
            .map(|k| (k["x"].as_f64().unwrap(), k["y"].as_f64().unwrap()))
            .collect()
    };
    let of = |f: Features| -> Vec<(f64, f64)> { f.keypoints.iter().map(|k| (k.x, k.y)).collect() };
    // Equal up to the JSON round trip of an f64 (serde_json's parser may be one ulp off).
    let same = |got: &[(f64, f64)], want: &[(f64, f64)]| {
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want) {
            assert!(
                (g.0 - w.0).abs() < 1e-9 && (g.1 - w.1).abs() < 1e-9,
                "{g:?} vs {w:?}"
            );
        }
    };
    let want8 = of(detect_and_describe8(&img8, &params, Stop::never()).unwrap());
    same(&positions(&v), &want8);
    let img = img8.to_f32();
    let v: Value = s
        .post(
            "/v1/geometry/features",
            &json!({"image": raw(w as usize, h as usize, 3, img.data()), "max_features": 300}),
        )
        .await
        .json()
        .await
        .unwrap();
    let want = of(detect_and_describe(&img, &params, Stop::never()).unwrap());
    same(&positions(&v), &want);
    assert_ne!(want, want8);
    // Two crops 37 px apart horizontally and 11 vertically: the homography is that translation.
    let a = crop_png(&photo, 0, 0, 400, 320);
    let b = crop_png(&photo, 37, 11, 400, 320);
    let body = json!({"image_a": a, "image_b": b, "model": "homography", "picture": true});
    let resp = s.post("/v1/geometry/match", &body).await;
    assert_eq!(resp.status(), 200);
    let v: Value = resp.json().await.unwrap();
    let m = matrix(&v["matrix"]);
    for (p, want) in [
        ([0.0, 0.0], [-37.0, -11.0]),
        ([399.0, 319.0], [362.0, 308.0]),
    ] {
        let q = apply(&m, p);
        assert!(
            (q[0] - want[0]).hypot(q[1] - want[1]) < 0.5,
            "{q:?} vs {want:?}"
        );
    }
    let matches = v["matches"].as_array().unwrap();
    let inliers = v["inliers"].as_array().unwrap();
    assert!(inliers.len() > 100 && inliers.len() <= matches.len());
    let first: Vec<f64> =
        serde_json::from_value(matches[inliers[0].as_u64().unwrap() as usize].clone()).unwrap();
    assert!((first[0] - 37.0 - first[2]).abs() < 3.0 && (first[1] - 11.0 - first[3]).abs() < 3.0);
    assert_eq!(v["picture"]["width"], 800);
    // A flat image has no features: 422 naming it.
    let flat = raw(64, 64, 1, &[0.5; 64 * 64]);
    let p = problem(
        s.post(
            "/v1/geometry/match",
            &json!({"image_a": flat, "image_b": b}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["image_a"]);
    let p = problem(
        s.post(
            "/v1/geometry/features",
            &json!({"image": flat, "max_features": 0}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["max_features"]);
    s.stop().await;
}

#[tokio::test]
async fn stitch_two_crops_through_the_wire() {
    let s = start(config()).await;
    let photo = home();
    let body = json!({"images": [crop_png(&photo, 0, 0, 320, 384), crop_png(&photo, 192, 0, 320, 384)], "encoding": "raw"});
    let resp = s.post("/v1/geometry/stitch", &body).await;
    assert_eq!(resp.status(), 200);
    let v: Value = resp.json().await.unwrap();
    let (w, h, c, raw) = decode_output(&v["image"]);
    assert_eq!(c, 3);
    assert!(
        (w as f64 / 512.0 - 1.0).abs() < 0.05 && (h as f64 / 384.0 - 1.0).abs() < 0.05,
        "{w} x {h}"
    );
    assert_eq!(v["homographies"].as_array().unwrap().len(), 2);
    // As an 8-bit PNG the panorama is stitched on the files' bytes (ORB's 8-bit pipeline): the
    // same registration within a fraction of a pixel, and nearly the same panorama.
    let body = json!({"images": body["images"]});
    let resp = s.post("/v1/geometry/stitch", &body).await;
    assert_eq!(resp.status(), 200);
    let p: Value = resp.json().await.unwrap();
    assert_eq!(p["inliers"].as_array().unwrap().len(), 1);
    for i in 0..2 {
        let (hp, hv) = (matrix(&p["homographies"][i]), matrix(&v["homographies"][i]));
        for c in [[0.0, 0.0], [319.0, 0.0], [0.0, 383.0], [319.0, 383.0]] {
            let (a, b) = (apply(&hp, c), apply(&hv, c));
            assert!(
                (a[0] - b[0]).hypot(a[1] - b[1]) < 0.5,
                "image {i}, corner {c:?}: {a:?} vs {b:?}"
            );
        }
    }
    let (pw, ph, pc, png) = decode_output(&p["image"]);
    assert_eq!(pc, c);
    assert!(
        pw.abs_diff(w) <= 1 && ph.abs_diff(h) <= 1,
        "{pw} x {ph} vs {w} x {h}"
    );
    if (pw, ph) == (w, h) {
        let mean = raw
            .iter()
            .zip(&png)
            .map(|(a, b)| (a.clamp(0.0, 1.0) * 255.0 - b * 255.0).abs())
            .sum::<f32>()
            / raw.len() as f32;
        assert!(mean < 4.0, "mean difference {mean} levels");
    }
    let p = problem(
        s.post(
            "/v1/geometry/stitch",
            &json!({"images": [crop_png(&photo, 0, 0, 64, 64)]}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["images"]);
    s.stop().await;
}

#[tokio::test]
async fn vanishing_and_triangulate_through_the_wire() {
    let s = start(config()).await;
    // Lines through (700, 260) and through (-150, 300).
    let fam = |vx: f64, vy: f64| -> Vec<[f64; 4]> {
        [0.2f64, 0.9, 1.7, 2.6]
            .iter()
            .map(|a| {
                [
                    vx + 100.0 * a.cos(),
                    vy + 100.0 * a.sin(),
                    vx + 500.0 * a.cos(),
                    vy + 500.0 * a.sin(),
                ]
            })
            .collect()
    };
    let body = json!({"families": [fam(700.0, 260.0), fam(-150.0, 300.0)], "principal_point": [320.0, 240.0]});
    let v: Value = s
        .post("/v1/geometry/vanishing", &body)
        .await
        .json()
        .await
        .unwrap();
    let p: Vec<f64> = serde_json::from_value(v["vanishing_points"][0]["point"].clone()).unwrap();
    assert!((p[0] - 700.0).abs() < 1e-6 && (p[1] - 260.0).abs() < 1e-6);
    // f^2 = -((380)(-470) + (20)(60)) = 177400.
    assert!((v["focal"].as_f64().unwrap() - 177_400f64.sqrt()).abs() < 1e-6);
    let p = problem(
        s.post(
            "/v1/geometry/vanishing",
            &json!({"families": [[[0, 0, 1, 1]]]}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["families"]);

    let op = fovea::http::operations()
        .into_iter()
        .find(|o| o.path == "/v1/geometry/triangulate")
        .unwrap();
    for method in ["linear", "midpoint"] {
        let mut body = op.example.clone();
        body["method"] = json!(method);
        let v: Value = s
            .post("/v1/geometry/triangulate", &body)
            .await
            .json()
            .await
            .unwrap();
        let pts: Vec<[f64; 3]> = serde_json::from_value(v["points"].clone()).unwrap();
        for (got, want) in pts.iter().zip([[1.0, 0.5, 10.0], [-1.0, -0.5, 10.0]]) {
            for k in 0..3 {
                assert!((got[k] - want[k]).abs() < 1e-9, "{method}: {got:?}");
            }
        }
    }
    let mut bad = op.example.clone();
    bad["P2"] = json!([[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]]);
    let p = problem(s.post("/v1/geometry/triangulate", &bad).await, 422).await;
    assert_eq!(fields(&p), ["P2"]);
    let mut bad = op.example.clone();
    bad["points2"] = json!([[1.0, 2.0]]);
    let p = problem(s.post("/v1/geometry/triangulate", &bad).await, 422).await;
    assert_eq!(fields(&p), ["points2"]);
    s.stop().await;
}
