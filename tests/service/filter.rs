//! The filter routes agree with the kernels they front.

use fovea::kernels::Padding;
use fovea::kernels::filter::convolve::{Kernel2, Mode, convolve_reference};
use fovea::kernels::filter::gaussian::gaussian_blur;
use fovea::kernels::{Image, Stop};
use serde_json::{Value, json};

use crate::common::*;
use crate::testdata;

fn ramp(w: usize, h: usize) -> Image {
    Image::from_fn(w, h, 1, |x, y, _| ((x * 13 + y * 7) % 17) as f32 / 16.0)
}

#[tokio::test]
async fn gaussian_route_equals_the_kernel() {
    let s = start(config()).await;
    let img = ramp(31, 23);
    for (padding, kp) in [
        ("reflect", Padding::Reflect),
        ("replicate", Padding::Replicate),
        ("zero", Padding::Zero),
    ] {
        let body = json!({"image": raw(31, 23, 1, img.data()), "sigma": 1.7, "padding": padding, "encoding": "raw"});
        let resp: Value = s
            .post("/v1/filter/gaussian", &body)
            .await
            .json()
            .await
            .unwrap();
        let (_, _, _, got) = decode_output(&resp["image"]);
        let want = gaussian_blur(&img, 1.7, kp, Stop::never()).unwrap();
        assert_eq!(got, want.data(), "{padding}");
    }
    s.stop().await;
}

/// An 8-bit PNG answered as an 8-bit PNG takes the fixed-point path: within one level of
/// OpenCV's own 8-bit GaussianBlur (OpenCV's 8-bit result carries its coarser 8-bit taps; the
/// float path answering `raw` is within 1.5 levels of it).
#[tokio::test]
async fn gaussian_on_8bit_png_matches_opencv_u8() {
    let s = start(config()).await;
    let input = std::fs::read(testdata::data("conv/gauss8_input.png")).unwrap();
    for (sx, sy, padding, file) in [
        (3.0, 3.0, "reflect", "gauss8_s3_reflect.png"),
        (1.0, 2.0, "replicate", "gauss8_s1x2_replicate.png"),
    ] {
        let want = testdata::open(format!("conv/{file}")).to_rgb8();
        for (encoding, tolerance) in [("png", 1.0), ("raw", 1.5)] {
            let body = json!({"image": data(&input), "sigma": sx, "sigma_y": sy,
                "padding": padding, "encoding": encoding});
            let resp: Value = s
                .post("/v1/filter/gaussian", &body)
                .await
                .json()
                .await
                .unwrap();
            let (w, h, c, got) = decode_output(&resp["image"]);
            assert_eq!((w, h, c), (160, 120, 3));
            let worst = got
                .iter()
                .zip(want.as_raw())
                .map(|(&g, &e)| (g * 255.0 - f32::from(e)).abs())
                .fold(0f32, f32::max);
            assert!(
                worst <= tolerance,
                "{file} {encoding}: off by {worst} levels"
            );
        }
    }
    s.stop().await;
}

#[tokio::test]
async fn convolve_route_matches_the_direct_reference() {
    let s = start(config()).await;
    let img = ramp(19, 11);
    let rows = vec![vec![1.0f32, -2.0, 0.5], vec![0.0, 3.0, 1.0]];
    let k = Kernel2::from_rows(&rows).unwrap();
    for (mode, km) in [
        ("same", Mode::Same),
        ("valid", Mode::Valid),
        ("full", Mode::Full),
    ] {
        for method in ["direct", "fft", "auto"] {
            let body = json!({"image": raw(19, 11, 1, img.data()), "kernel": rows, "mode": mode, "padding": "symmetric", "method": method, "encoding": "raw"});
            let resp: Value = s
                .post("/v1/filter/convolve", &body)
                .await
                .json()
                .await
                .unwrap();
            let (w, h, _, got) = decode_output(&resp["image"]);
            let want = convolve_reference(&img, &k, km, Padding::Symmetric);
            assert_eq!((w, h), want.dims(), "{mode}");
            for (a, b) in got.iter().zip(want.data()) {
                assert!((a - b).abs() < 1e-4, "{mode}/{method}: {a} vs {b}");
            }
            assert!(resp["method"].is_string() && resp["method"] != "auto");
        }
    }
    s.stop().await;
}

fn rgb(w: usize, h: usize) -> Image {
    Image::from_fn(w, h, 3, |x, y, c| {
        ((x * 5 + y * 11 + c * 7) % 23) as f32 / 22.0
    })
}

#[tokio::test]
async fn derivative_and_edges_routes_equal_the_kernels() {
    use fovea::kernels::features::edges::{CannyParams, canny};
    use fovea::kernels::filter::derivative::{DerivativeOperator, gradient};
    let s = start(config()).await;
    let img = rgb(33, 21);
    let gray = img.to_gray_mean();
    let body = json!({"image": raw(33, 21, 3, img.data()), "operator": "gaussian", "sigma": 1.5, "theta": 0.5});
    let resp: Value = s
        .post("/v1/filter/derivative", &body)
        .await
        .json()
        .await
        .unwrap();
    let g = gradient(
        &gray,
        DerivativeOperator::Gaussian { sigma: 1.5 },
        Padding::Reflect,
        Stop::never(),
    )
    .unwrap();
    assert_eq!(resp["x"]["encoding"], "raw");
    assert_eq!(decode_output(&resp["x"]).3, g.gx.data());
    assert_eq!(decode_output(&resp["y"]).3, g.gy.data());
    assert_eq!(decode_output(&resp["magnitude"]).3, g.magnitude().data());
    assert_eq!(
        decode_output(&resp["directional"]).3,
        g.directional(0.5).data()
    );
    let body =
        json!({"image": raw(33, 21, 3, img.data()), "low": 0.1, "high": 0.4, "encoding": "raw"});
    let resp: Value = s
        .post("/v1/filter/edges", &body)
        .await
        .json()
        .await
        .unwrap();
    let want = canny(
        &gray,
        &CannyParams {
            low: 0.1,
            high: 0.4,
            ..CannyParams::default()
        },
        Stop::never(),
    )
    .unwrap();
    assert_eq!(decode_output(&resp["image"]).3, want.data());
    for (path, body, field) in [
        (
            "/v1/filter/derivative",
            json!({"image": raw(2, 2, 1, &[0.0; 4]), "operator": "sobel", "sigma": 1}),
            "sigma",
        ),
        (
            "/v1/filter/derivative",
            json!({"image": raw(2, 2, 1, &[0.0; 4]), "operator": "gaussian", "sigma": 0}),
            "sigma",
        ),
        (
            "/v1/filter/edges",
            json!({"image": raw(2, 2, 1, &[0.0; 4]), "low": 0.5, "high": 0.1}),
            "high",
        ),
    ] {
        let p = problem(s.post(path, &body).await, 422).await;
        assert_eq!(fields(&p), [field]);
    }
    s.stop().await;
}

#[tokio::test]
async fn pixelwise_unsharp_and_translate_routes() {
    let s = start(config()).await;
    let img = rgb(9, 7);
    let post_raw = |path: &'static str, mut body: Value| {
        body["image"] = raw(9, 7, 3, img.data());
        body["encoding"] = json!("raw");
        let s = &s;
        async move {
            let resp: Value = s.post(path, &body).await.json().await.unwrap();
            decode_output(&resp["image"])
        }
    };
    // Identities: amount 0, identity table, unit tone, integer shift by 0.
    let identity_table: Vec<f32> = (0..256).map(|k| k as f32 / 255.0).collect();
    let quantised: Vec<f32> = img
        .data()
        .iter()
        .map(|v| (v * 255.0).round() / 255.0)
        .collect();
    assert_eq!(
        post_raw("/v1/filter/color-sharpen", json!({"amount": 0.0}))
            .await
            .3,
        img.data()
    );
    assert_eq!(
        post_raw("/v1/filter/lut", json!({"table": identity_table}))
            .await
            .3,
        quantised
    );
    let toned = post_raw("/v1/filter/tone", json!({})).await.3;
    for (a, b) in toned.iter().zip(img.data()) {
        assert!((a - b).abs() < 1e-6);
    }
    let (_, _, c, gray) = post_raw("/v1/filter/grayscale", json!({"weights": "mean"})).await;
    assert_eq!(c, 1);
    assert_eq!(gray, img.to_gray_mean().data());
    // An integer shift moves samples exactly; zeros come in.
    let (_, _, _, shifted) = post_raw("/v1/filter/translate", json!({"dx": 2, "dy": 1})).await;
    assert_eq!(shifted[(9 + 2) * 3], img.get(0, 0, 0)); // (x 2, y 1) of 9 columns
    assert_eq!(shifted[0], 0.0);
    // Unsharp of a constant is the constant.
    let flat = Image::filled(9, 7, 1, 0.25);
    let body =
        json!({"image": raw(9, 7, 1, flat.data()), "sigma": 2, "amount": 3, "encoding": "raw"});
    let resp: Value = s
        .post("/v1/filter/unsharp", &body)
        .await
        .json()
        .await
        .unwrap();
    assert!(
        decode_output(&resp["image"])
            .3
            .iter()
            .all(|v| (v - 0.25).abs() < 1e-6)
    );
    for (path, body, field) in [
        ("/v1/filter/lut", json!({"table": [0.0, 1.0]}), "table"),
        ("/v1/filter/tone", json!({"gamma": 0}), "gamma"),
        ("/v1/filter/color-sharpen", json!({"amount": 50}), "amount"),
        (
            "/v1/filter/unsharp",
            json!({"sigma": 2, "amount": -1}),
            "amount",
        ),
        ("/v1/filter/translate", json!({"dx": 1e9, "dy": 0}), "dx"),
    ] {
        let mut body = body;
        body["image"] = raw(9, 7, 3, img.data());
        let p = problem(s.post(path, &body).await, 422).await;
        assert_eq!(fields(&p), [field], "{path}");
    }
    s.stop().await;
}

#[tokio::test]
async fn denoise_bilateral_lowers_noise_and_keeps_edges() {
    let s = start(config()).await;
    // A step edge plus deterministic pseudo-noise of sigma ~0.05.
    let mut rng = testdata::Lcg::new(12345);
    let img = Image::from_fn(48, 32, 1, |x, _, _| {
        let n = (rng.next_f32() - 0.5) * 0.17;
        if x < 24 { 0.3 + n } else { 0.7 + n }
    });
    let body = json!({"image": raw(48, 32, 1, img.data()), "method": "bilateral", "sigma": 0.05, "encoding": "raw"});
    let resp: Value = s
        .post("/v1/restore/denoise", &body)
        .await
        .json()
        .await
        .unwrap();
    let (_, _, _, out) = decode_output(&resp["image"]);
    let err = |d: &[f32]| {
        d.iter()
            .enumerate()
            .map(|(i, v)| {
                let want = if i % 48 < 24 { 0.3 } else { 0.7 };
                (v - want) * (v - want)
            })
            .sum::<f32>()
            / d.len() as f32
    };
    assert!(
        err(&out) < 0.5 * err(img.data()),
        "{} vs {}",
        err(&out),
        err(img.data())
    );
    let p = problem(
        s.post(
            "/v1/restore/denoise",
            &json!({"image": raw(2, 2, 1, &[0.0; 4]), "method": "wavelet", "sigma_space": 2}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["sigma_space"]);
    s.stop().await;
}

/// An 8-bit image (a JPEG) takes the 8-bit translate path and answers a PNG; the same samples
/// sent as `raw` f32 take the float path. Within one level of each other (the 8-bit path
/// rounds the float result to bytes; they differ only at halves).
#[tokio::test]
async fn translate_on_an_8bit_image_is_the_float_path_within_one_level() {
    let s = start(config()).await;
    let jpg = home_jpg();
    let rgb = image::load_from_memory(&jpg).unwrap().to_rgb8();
    let (w, h) = rgb.dimensions();
    let (w, h) = (w as usize, h as usize);
    let samples: Vec<f32> = rgb.as_raw().iter().map(|&v| f32::from(v) / 255.0).collect();
    let params = json!({"dx": 2.5, "dy": -1.25});
    let mut eight = params.clone();
    eight["image"] = data(&jpg);
    let mut float = params.clone();
    float["image"] = raw(w, h, 3, &samples);
    float["encoding"] = json!("raw");
    let a: Value = s
        .post("/v1/filter/translate", &eight)
        .await
        .json()
        .await
        .unwrap();
    let b: Value = s
        .post("/v1/filter/translate", &float)
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(a["image"]["encoding"], "png", "an 8-bit answer: {a}");
    let (aw, ah, ac, got) = decode_output(&a["image"]);
    let (_, _, _, want) = decode_output(&b["image"]);
    assert_eq!((aw, ah, ac), (w, h, 3));
    let worst = got
        .iter()
        .zip(&want)
        .map(|(g, f)| (g * 255.0 - (f * 255.0).clamp(0.0, 255.0)).abs())
        .fold(0.0f32, f32::max);
    assert!(worst <= 1.0 + 1e-3, "worst difference {worst} levels");
    // The shift really moved the picture: not the input.
    let moved = got
        .iter()
        .zip(&samples)
        .filter(|(g, s)| (*g - *s).abs() > 2.0 / 255.0)
        .count();
    assert!(moved > got.len() / 10, "only {moved} samples changed");
}
