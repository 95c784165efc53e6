//! The rank / morphology / bilateral / equalize routes agree with the kernels they front, and
//! reject bad parameters naming the field.

use fovea::kernels::Padding;
use fovea::kernels::filter::bilateral::{BilateralMethod, BilateralParams, bilateral, bilateral8};
use fovea::kernels::filter::equalize::{ClaheParams, EqualizeParams, equalize};
use fovea::kernels::filter::footprint::Footprint;
use fovea::kernels::filter::morphology::{MorphOp, morphology};
use fovea::kernels::filter::rank::{RankOp, rank_filter};
use fovea::kernels::{Image, Image8, Stop};
use serde_json::{Value, json};

use crate::common::*;

/// An exactly-8-bit test image.
fn levels(w: usize, h: usize, c: usize) -> Image {
    Image::from_fn(w, h, c, |x, y, k| {
        ((x * 37 + y * 11 + k * 50 + (x * y) % 13) % 256) as f32 / 255.0
    })
}

async fn post_raw(s: &Server, path: &str, mut body: Value) -> Vec<f32> {
    body["encoding"] = json!("raw");
    let resp = s.post(path, &body).await;
    assert_eq!(resp.status().as_u16(), 200, "{path}");
    let v: Value = resp.json().await.unwrap();
    decode_output(&v["image"]).3
}

#[tokio::test]
async fn order_routes_equal_the_kernels() {
    let s = start(config()).await;
    let img = levels(29, 17, 1);
    let input = raw(29, 17, 1, img.data());

    let got = post_raw(
        &s,
        "/v1/filter/rank",
        json!({"image": input, "op": "median", "size": 5}),
    )
    .await;
    let fp5 = Footprint::square(5).unwrap();
    let want = rank_filter(
        &img,
        RankOp::Median,
        &fp5,
        Padding::Replicate,
        Stop::never(),
    )
    .unwrap();
    assert_eq!(got, want.data());

    let got = post_raw(&s, "/v1/filter/rank", json!({"image": input, "op": "max", "mask": [[0, 1, 0], [1, 1, 1], [0, 1, 1]], "padding": "reflect"})).await;
    let m = Footprint::from_mask(
        3,
        3,
        [0, 1, 0, 1, 1, 1, 0, 1, 1]
            .iter()
            .map(|&v| v == 1)
            .collect(),
        None,
    )
    .unwrap();
    let want = rank_filter(&img, RankOp::Max, &m, Padding::Reflect, Stop::never()).unwrap();
    assert_eq!(got, want.data());

    let got = post_raw(
        &s,
        "/v1/filter/morphology",
        json!({"image": input, "op": "close", "shape": "disk", "size": 7, "iterations": 2}),
    )
    .await;
    let want = morphology(
        &img,
        MorphOp::Close,
        &Footprint::disk(7).unwrap(),
        2,
        Stop::never(),
    )
    .unwrap();
    assert_eq!(got, want.data());

    let rgb = levels(23, 19, 3);
    let got = post_raw(&s, "/v1/filter/bilateral", json!({"image": raw(23, 19, 3, rgb.data()), "sigma_space": 2.0, "sigma_range": 0.1, "diameter": 7})).await;
    let p = BilateralParams {
        sigma_space: 2.0,
        sigma_range: 0.1,
        diameter: Some(7),
        method: BilateralMethod::Exact,
    };
    assert_eq!(got, bilateral(&rgb, &p, Stop::never()).unwrap().data());

    let got = post_raw(
        &s,
        "/v1/filter/equalize",
        json!({"image": input, "clahe": true, "clip_limit": 2.0, "tiles_x": 3, "tiles_y": 2}),
    )
    .await;
    let e = EqualizeParams {
        clahe: Some(ClaheParams {
            clip_limit: 2.0,
            tiles_x: 3,
            tiles_y: 2,
        }),
    };
    assert_eq!(got, equalize(&img, &e).unwrap().data());
    s.stop().await;
}

/// An 8-bit PNG answered as PNG runs `bilateral8` on the bytes; answered as raw f32 it runs the
/// f32 kernel; both agree within one level. (The codec drops alpha, so no RGBA here.)
#[tokio::test]
async fn bilateral_on_8bit_png_runs_on_bytes() {
    let s = start(config()).await;
    for c in [1, 3] {
        let img = levels(41, 19, c);
        let img8 = Image8::from_f32_exact(&img).unwrap();
        let dynimg = if c == 1 {
            image::DynamicImage::ImageLuma8(
                image::GrayImage::from_raw(41, 19, img8.data().to_vec()).unwrap(),
            )
        } else {
            image::DynamicImage::ImageRgb8(
                image::RgbImage::from_raw(41, 19, img8.data().to_vec()).unwrap(),
            )
        };
        let body = json!({"image": data(&png(&dynimg)), "sigma_space": 3.0, "sigma_range": 0.1});
        let p = BilateralParams {
            sigma_space: 3.0,
            sigma_range: 0.1,
            diameter: None,
            method: BilateralMethod::Exact,
        };
        let resp = s.post("/v1/filter/bilateral", &body).await;
        assert_eq!(resp.status().as_u16(), 200);
        let v: Value = resp.json().await.unwrap();
        assert_eq!(v["image"]["encoding"], "png");
        let got = decode_output(&v["image"]).3;
        let want = bilateral8(&img8, &p, Stop::never()).unwrap().to_f32();
        let bad = got.iter().zip(want.data()).filter(|(a, b)| a != b).count();
        assert_eq!((got.len(), bad), (want.data().len(), 0), "{c} channels");

        let got_f32 = post_raw(&s, "/v1/filter/bilateral", body).await;
        assert_eq!(got_f32, bilateral(&img, &p, Stop::never()).unwrap().data());
        let worst = got_f32
            .iter()
            .zip(&got)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(worst <= 0.5 / 255.0 + 1e-6, "{c} channels: {worst}");
    }
    s.stop().await;
}

#[tokio::test]
async fn order_routes_name_bad_fields() {
    let s = start(config()).await;
    let input = raw(8, 8, 1, levels(8, 8, 1).data());
    for (path, body, field) in [
        (
            "/v1/filter/rank",
            json!({"image": input, "size": 4}),
            "size",
        ),
        (
            "/v1/filter/rank",
            json!({"image": input, "mask": [[1, 2]]}),
            "mask",
        ),
        (
            "/v1/filter/rank",
            json!({"image": input, "value": 0.5}),
            "value",
        ),
        (
            "/v1/filter/morphology",
            json!({"image": input, "op": "erode", "iterations": 0}),
            "iterations",
        ),
        (
            "/v1/filter/bilateral",
            json!({"image": input, "sigma_space": 0.0, "sigma_range": 0.1}),
            "sigma_space",
        ),
        (
            "/v1/filter/bilateral",
            json!({"image": input, "sigma_space": 1.0, "sigma_range": 0.1, "diameter": 500}),
            "diameter",
        ),
        (
            "/v1/filter/equalize",
            json!({"image": input, "tiles_x": 4}),
            "tiles_x",
        ),
        (
            "/v1/filter/equalize",
            json!({"image": input, "clahe": true, "tiles_y": 0}),
            "tiles_y",
        ),
    ] {
        let p = problem(s.post(path, &body).await, 422).await;
        assert_eq!(fields(&p), [field], "{path} {body}");
    }
    s.stop().await;
}
