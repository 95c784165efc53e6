//! Resize and Hough routes against the kernels they front, and their 422s.

use fovea::kernels::features::{HoughCirclesParams, HoughLinesParams, hough_circles, hough_lines};
use fovea::kernels::warp::{Interpolation, resize};
use fovea::kernels::{Image, Stop};
use serde_json::{Value, json};

use crate::common::*;

fn ramp(w: usize, h: usize, c: usize) -> Image {
    Image::from_fn(w, h, c, |x, y, k| {
        ((x * 13 + y * 7 + k * 5) % 17) as f32 / 16.0
    })
}

#[tokio::test]
async fn resize_route_equals_the_kernel() {
    let s = start(config()).await;
    let img = ramp(23, 17, 3);
    for (name, interp) in [
        ("nearest", Interpolation::Nearest),
        ("bilinear", Interpolation::Bilinear),
        ("bicubic", Interpolation::Bicubic),
        ("area", Interpolation::Area),
    ] {
        let body = json!({"image": raw(23, 17, 3, img.data()), "width": 10, "height": 29,
                          "interpolation": name, "encoding": "raw"});
        let resp: Value = s
            .post("/v1/filter/resize", &body)
            .await
            .json()
            .await
            .unwrap();
        let (w, h, c, got) = decode_output(&resp["image"]);
        let want = resize(&img, 10, 29, interp, Stop::never()).unwrap();
        assert_eq!((w, h, c), (10, 29, 3), "{name}");
        assert_eq!(got, want.data(), "{name}");
    }
    for (field, body) in [
        (
            "width",
            json!({"image": raw(23, 17, 3, img.data()), "width": 0, "height": 5}),
        ),
        (
            "height",
            json!({"image": raw(23, 17, 3, img.data()), "width": 5, "height": 70000}),
        ),
    ] {
        let p = problem(s.post("/v1/filter/resize", &body).await, 422).await;
        assert_eq!(fields(&p), vec![field.to_string()]);
    }
    s.stop().await;
}

#[tokio::test]
async fn hough_lines_route_equals_the_kernel() {
    let s = start(config()).await;
    let mut img = Image::zeros(60, 40, 1);
    for y in 0..40 {
        img.set(17, y, 0, 1.0);
    }
    for x in 0..60 {
        img.set(x, 25, 0, 1.0);
    }
    let body = json!({"image": raw(60, 40, 1, img.data()), "threshold": 30, "overlay": true,
                      "accumulator": true, "encoding": "raw"});
    let resp: Value = s
        .post("/v1/filter/hough-lines", &body)
        .await
        .json()
        .await
        .unwrap();
    let p = HoughLinesParams {
        threshold: 30,
        return_accumulator: true,
        ..Default::default()
    };
    let want = hough_lines(&img, &p, Stop::never()).unwrap();
    let lines = resp["lines"].as_array().unwrap();
    assert_eq!(lines.len(), want.lines.len());
    assert_eq!(lines.len(), 2);
    for (g, w) in lines.iter().zip(&want.lines) {
        assert_eq!(g["rho"].as_f64().unwrap() as f32, w.rho);
        assert_eq!(g["theta"].as_f64().unwrap() as f32, w.theta);
        assert_eq!(g["votes"].as_u64().unwrap() as u32, w.votes);
    }
    let (aw, ah, _, acc) = decode_output(&resp["accumulator"]);
    let wa = want.accumulator.unwrap();
    assert_eq!((aw, ah), wa.dims());
    assert_eq!(acc, wa.data());
    let (ow, oh, oc, _) = decode_output(&resp["overlay"]);
    assert_eq!((ow, oh, oc), (60, 40, 3));
    let bad = json!({"image": raw(60, 40, 1, img.data()), "rho": 0.0});
    let p = problem(s.post("/v1/filter/hough-lines", &bad).await, 422).await;
    assert_eq!(fields(&p), vec!["rho".to_string()]);
    s.stop().await;
}

#[tokio::test]
async fn hough_lines_fine_grid_answers_within_the_deadline_or_is_refused() {
    // rho 0.1, theta 1e-4 on 64 x 48: 31416 x 2250 cells. It used to run into the deadline (the
    // suppression compared every peak with every kept line); now it answers. A grid over
    // 2^27 cells is refused with a 422 naming the field before Canny runs.
    let mut c = config();
    c.deadline = std::time::Duration::from_secs(20);
    let s = start(c).await;
    let img = Image::from_fn(64, 48, 1, |x, y, _| ((x * 7 + y * 13) % 5 < 2) as u8 as f32);
    let body = json!({"image": raw(64, 48, 1, img.data()), "rho": 0.1, "theta": 1e-4,
                      "threshold": 0, "max_lines": 10000});
    let resp = s.post("/v1/filter/hough-lines", &body).await;
    assert_eq!(resp.status(), 200);
    let v: Value = resp.json().await.unwrap();
    let n = v["lines"].as_array().unwrap().len();
    assert!((1..=10_000).contains(&n), "{n} lines");
    let big = Image::zeros(1200, 1200, 1);
    let body = json!({"image": raw(1200, 1200, 1, big.data()), "rho": 0.1, "theta": 1e-3});
    let p = problem(s.post("/v1/filter/hough-lines", &body).await, 422).await;
    assert_eq!(fields(&p), vec!["theta".to_string()]);
    assert!(p.to_string().contains("cells"), "{p}");
    s.stop().await;
}

#[tokio::test]
async fn hough_circles_route_equals_the_kernel() {
    let s = start(config()).await;
    let img = Image::from_fn(80, 60, 1, |x, y, _| {
        let d = (x as f32 - 38.0).hypot(y as f32 - 29.0);
        if d <= 15.0 { 0.9 } else { 0.2 }
    });
    let body = json!({"image": raw(80, 60, 1, img.data()), "min_radius": 8, "max_radius": 25,
                      "threshold": 20});
    let resp: Value = s
        .post("/v1/filter/hough-circles", &body)
        .await
        .json()
        .await
        .unwrap();
    let p = HoughCirclesParams {
        min_radius: 8.0,
        max_radius: 25.0,
        threshold: 20,
        ..Default::default()
    };
    let want = hough_circles(&img, &p, Stop::never()).unwrap();
    let got = resp["circles"].as_array().unwrap();
    assert_eq!(got.len(), want.len());
    assert!(!want.is_empty());
    for (g, w) in got.iter().zip(&want) {
        assert_eq!(g["x"].as_f64().unwrap() as f32, w.x);
        assert_eq!(g["radius"].as_f64().unwrap() as f32, w.radius);
    }
    let bad = json!({"image": raw(80, 60, 1, img.data()), "min_radius": 30, "max_radius": 10});
    let p = problem(s.post("/v1/filter/hough-circles", &bad).await, 422).await;
    assert_eq!(fields(&p), vec!["max_radius".to_string()]);
    s.stop().await;
}
