//! Every error code of the contract, as problem+json naming the field.

use std::time::{Duration, Instant};

use serde_json::json;

use crate::common::*;

/// A PNG that is only a signature and an IHDR claiming `w x h`.
fn png_header_only(w: u32, h: u32) -> Vec<u8> {
    let full = png(&image::DynamicImage::ImageLuma8(image::GrayImage::new(
        1, 1,
    )));
    // Signature (8) + IHDR length/type/data/crc (4 + 4 + 13 + 4): patch width/height, fix CRC.
    let mut out = full[..33].to_vec();
    out[16..20].copy_from_slice(&w.to_be_bytes());
    out[20..24].copy_from_slice(&h.to_be_bytes());
    let crc = crc32(&out[12..29]);
    out[29..33].copy_from_slice(&crc.to_be_bytes());
    out
}

fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in data {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

#[tokio::test]
async fn malformed_inputs_are_400() {
    let s = start(config()).await;
    let url = format!("{}/v1/filter/gaussian", s.base);
    let resp = s
        .client
        .post(&url)
        .header("content-type", "application/json")
        .body("{\"sigma\": 1,")
        .send()
        .await
        .unwrap();
    problem(resp, 400).await;
    let p = problem(
        s.post(
            "/v1/filter/gaussian",
            &json!({"image": {"data": "!!!not base64"}, "sigma": 1}),
        )
        .await,
        400,
    )
    .await;
    assert_eq!(fields(&p), ["image.data"]);
    let p = problem(
        s.post(
            "/v1/filter/gaussian",
            &json!({"image": data(b"GIF89a not an accepted format"), "sigma": 1}),
        )
        .await,
        400,
    )
    .await;
    assert_eq!(fields(&p), ["image.data"]);
    // A truncated PNG and a truncated JPEG.
    let good = png(&image::DynamicImage::ImageRgb8(image::RgbImage::new(
        64, 64,
    )));
    problem(
        s.post(
            "/v1/filter/gaussian",
            &json!({"image": data(&good[..good.len() / 2]), "sigma": 1}),
        )
        .await,
        400,
    )
    .await;
    let jpg = home_jpg();
    problem(
        s.post(
            "/v1/filter/gaussian",
            &json!({"image": data(&jpg[..jpg.len() / 3]), "sigma": 1}),
        )
        .await,
        400,
    )
    .await;
    s.stop().await;
}

#[tokio::test]
async fn too_large_is_413_and_bombs_are_refused_fast() {
    let mut cfg = config();
    cfg.max_body_bytes = 64 * 1024;
    let s = start(cfg).await;
    let big = vec![0u8; 100 * 1024];
    let p = problem(
        s.post(
            "/v1/filter/gaussian",
            &json!({"image": data(&big), "sigma": 1}),
        )
        .await,
        413,
    )
    .await;
    assert_eq!(fields(&p), ["body"]);
    let t = Instant::now();
    let bomb = png_header_only(100_000, 100_000);
    let resp = s
        .post(
            "/v1/filter/gaussian",
            &json!({"image": data(&bomb), "sigma": 1}),
        )
        .await;
    let p = problem(resp, 413).await;
    let took = t.elapsed();
    assert!(took < Duration::from_millis(500), "bomb took {took:?}");
    assert_eq!(fields(&p), ["image.data"]);
    assert!(p["detail"].as_str().unwrap().contains("100000 x 100000"));
    // A raw image declaring too many pixels is refused before its samples are decoded.
    let p = problem(
        s.post("/v1/filter/gaussian", &json!({"image": {"raw": "AAAA", "width": 100000, "height": 100000, "channels": 1}, "sigma": 1}))
            .await,
        413,
    )
    .await;
    assert_eq!(fields(&p), ["image"]);
    s.stop().await;
}

#[tokio::test]
async fn invalid_requests_are_422_naming_the_field() {
    let s = start(config()).await;
    let img = raw(2, 2, 1, &[0.0, 1.0, 0.5, 0.25]);
    let cases = [
        (json!({"image": img, "sigma": 0}), "sigma", Some("(0, 100]")),
        (
            json!({"image": img, "sigma": 1, "sigma_y": 101}),
            "sigma_y",
            Some("(0, 100]"),
        ),
        (json!({"image": img, "sigma": 5000}), "sigma", Some("5000")),
        (
            json!({"image": img, "sigma": 1, "colour": 1}),
            "colour",
            None,
        ),
        (json!({"image": img, "sigma": "wide"}), "sigma", None),
        (json!({"image": img}), "sigma", Some("missing")),
        (
            json!({"image": img, "sigma": 1, "padding": "mirror"}),
            "padding",
            None,
        ),
        (
            json!({"image": img, "sigma": 1, "padding": "reflect", "value": 2}),
            "value",
            None,
        ),
        (
            json!({"image": img, "sigma": 1, "encoding": "gif"}),
            "encoding",
            None,
        ),
        (
            json!({"image": {"raw": "AAAA", "width": 3, "height": 1, "channels": 1}, "sigma": 1}),
            "image.raw",
            None,
        ),
        (
            json!({"image": {"raw": "AAAA", "width": 1, "height": 1}, "sigma": 1}),
            "image.channels",
            None,
        ),
        (json!({"image": {}, "sigma": 1}), "image", None),
        (
            json!({"image": {"data": "AAAA", "width": 1}, "sigma": 1}),
            "image",
            None,
        ),
        (
            json!({"image": img, "sigma": 1, "encoding": "png"}),
            "",
            None,
        ),
    ];
    for (body, field, needle) in cases {
        let resp = s.post("/v1/filter/gaussian", &body).await;
        if field.is_empty() {
            assert_eq!(resp.status(), 200);
            continue;
        }
        let p = problem(resp, 422).await;
        assert_eq!(fields(&p), [field], "{body}");
        if let Some(n) = needle {
            assert!(
                p["errors"][0]["message"].as_str().unwrap().contains(n),
                "{p}"
            );
        }
    }
    let p = problem(
        s.post(
            "/v1/filter/convolve",
            &json!({"image": img, "kernel": [[1, 2], [3]]}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["kernel[1]"]);
    let p = problem(
        s.post(
            "/v1/filter/convolve",
            &json!({"image": img, "kernel": [[1, 2, 3]], "mode": "valid"}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["mode"]);
    let p = problem(
        s.post(
            "/v1/filter/convolve",
            &json!({"image": img, "kernel": [[1, 2], [3, 4]], "method": "separable"}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["method"]);
    let p = problem(
        s.post(
            "/v1/filter/convolve",
            &json!({"image": img, "kernel": [[1, 2], [3, 4]], "method": "svd", "rank": 3}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["rank"]);
    // A JSON body that is not an object.
    problem(s.post("/v1/filter/gaussian", &json!([1, 2])).await, 422).await;
    s.stop().await;
}

#[tokio::test]
async fn unknown_routes_and_methods() {
    let s = start(config()).await;
    problem(s.get("/v1/filter/nope").await, 404).await;
    problem(s.post("/v2/whatever", &json!({})).await, 404).await;
    let resp = s.get("/v1/filter/gaussian").await;
    problem(resp, 405).await;
    s.stop().await;
}

/// Found by the contract fuzzing (tests/contract): JSON Schema counts `8.0` as an `integer`, and
/// the document says `integer`, but integer fields answered 422 "invalid type: floating point".
#[tokio::test]
async fn integer_fields_take_integral_floats() {
    let s = start(config()).await;
    let img = raw(4, 2, 1, &[0.0, 1.0, 0.5, 0.25, 0.0, 1.0, 0.5, 0.25]);
    let resp = s
        .post(
            "/v1/filter/resize",
            &json!({"image": img, "width": 8.0, "height": 4.0, "encoding": "raw"}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let v: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(
        (v["image"]["width"].as_u64(), v["image"]["height"].as_u64()),
        (Some(8), Some(4)),
        "{v}"
    );
    // Nested too: the image object's sizes, and a mask's rows.
    let samples: Vec<f32> = (0..4 * 2).map(|i| i as f32 / 8.0).collect();
    let mut img = raw(4, 2, 1, &samples);
    img["width"] = json!(4.0);
    img["channels"] = json!(1.0);
    let resp = s
        .post(
            "/v1/filter/morphology",
            &json!({"image": img, "op": "dilate", "mask": [[1.0, 1.0, 0.0]]}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    // A fraction is still refused, and a float field still takes an integral float.
    let p = problem(
        s.post(
            "/v1/filter/resize",
            &json!({"image": raw(1, 1, 1, &[0.5]), "width": 2.5, "height": 1}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["width"]);
    assert_eq!(
        s.post(
            "/v1/filter/gaussian",
            &json!({"image": raw(1, 1, 1, &[0.5]), "sigma": 2.0, "padding": "constant", "value": -0.0}),
        )
        .await
        .status(),
        200
    );
    s.stop().await;
}

/// Found by the contract fuzzing (tests/contract): the bilateral grid with the smallest positive
/// sigmas (1.4e-45, inside the documented `exclusiveMinimum: 0`) overflowed its grid size and
/// the kernel panicked (500); it is a grid too large to build, a 422.
#[tokio::test]
async fn bilateral_grid_with_tiny_sigmas_is_422_not_500() {
    let s = start(config()).await;
    let samples: Vec<f32> = (0..8 * 8).map(|i| (i % 7) as f32 / 7.0).collect();
    for (space, range) in [(1.4e-45, 1.4e-45), (1.4e-45, 0.1), (3.0, 1.4e-45)] {
        let body = json!({"image": raw(8, 8, 1, &samples), "method": "grid",
            "sigma_space": space, "sigma_range": range});
        let p = problem(s.post("/v1/filter/bilateral", &body).await, 422).await;
        assert_eq!(fields(&p), ["sigma_range"], "{body}");
    }
    s.stop().await;
}

#[tokio::test]
async fn bodies_declared_as_not_json_are_415() {
    let s = start(config()).await;
    let url = format!("{}/v1/filter/grayscale", s.base);
    let body = json!({"image": data(&home_jpg())}).to_string();
    for (ct, status) in [
        (Some("text/plain"), 415),
        (Some("multipart/form-data"), 415),
        (Some("application/x-www-form-urlencoded"), 415),
        (Some("application/json; charset=utf-8"), 200),
        (Some("application/problem+json"), 200),
        (None, 200),
    ] {
        let mut req = s.client.post(&url).body(body.clone());
        if let Some(ct) = ct {
            req = req.header("content-type", ct);
        }
        let resp = req.send().await.unwrap();
        assert_eq!(resp.status().as_u16(), status, "content-type {ct:?}");
        if status == 415 {
            let p = problem(resp, 415).await;
            assert_eq!(fields(&p), ["content-type"]);
        }
    }
}

#[tokio::test]
async fn fourier_filter_refuses_fields_its_kind_does_not_use() {
    let s = start(config()).await;
    let gray = data(&home_jpg());
    for (body, field) in [
        (
            json!({"kind": "lowpass", "cutoff": 0.1, "mask": {"data": "x"}}),
            "mask",
        ),
        (
            json!({"kind": "lowpass", "cutoff": 0.1, "radius": 0.1}),
            "radius",
        ),
        (
            json!({"kind": "notch", "points": [[0.1, 0.1]], "radius": 0.02, "cutoff": 0.1}),
            "cutoff",
        ),
        (
            json!({"kind": "mask", "mask": {"data": "x"}, "low": 0.1}),
            "low",
        ),
    ] {
        let mut body = body;
        body["image"] = gray.clone();
        let p = problem(s.post("/v1/fourier/filter", &body).await, 422).await;
        assert_eq!(fields(&p), [field], "{body}");
    }
}
