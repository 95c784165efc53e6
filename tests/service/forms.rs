//! API.md's request forms through the wire: the `footprint` object of rank and morphology, `psf`
//! as kernel rows, the spectrum's defaults, and the other forms the operations table writes.

use fovea::kernels::Padding;
use fovea::kernels::filter::footprint::Footprint;
use fovea::kernels::filter::morphology::{MorphOp, morphology};
use fovea::kernels::filter::rank::{RankOp, rank_filter};
use fovea::kernels::restore::{DeconvolveMethod, DeconvolveParams, Psf, deconvolve};
use fovea::kernels::{Image, Stop};
use serde_json::{Value, json};

use crate::common::*;

/// An exactly-8-bit test image.
fn levels(w: usize, h: usize, c: usize) -> Image {
    Image::from_fn(w, h, c, |x, y, k| {
        ((x * 37 + y * 11 + k * 50 + (x * y) % 13) % 256) as f32 / 255.0
    })
}

/// POSTs `body` with `encoding: raw` and returns the samples of `field`.
async fn post_raw(s: &Server, path: &str, field: &str, mut body: Value) -> Vec<f32> {
    body["encoding"] = json!("raw");
    let resp = s.post(path, &body).await;
    let status = resp.status().as_u16();
    let v: Value = resp.json().await.unwrap();
    assert_eq!(status, 200, "{path}: {v}");
    decode_output(&v[field]).3
}

#[tokio::test]
async fn footprint_object_on_rank_and_morphology() {
    let s = start(config()).await;
    let img = levels(31, 19, 1);
    let input = raw(31, 19, 1, img.data());
    let disk5 = Footprint::disk(5).unwrap();

    let got = post_raw(
        &s,
        "/v1/filter/morphology",
        "image",
        json!({"image": input, "op": "open", "footprint": {"shape": "disk", "size": 5}, "iterations": 1}),
    )
    .await;
    let want = morphology(&img, MorphOp::Open, &disk5, 1, Stop::never()).unwrap();
    assert_eq!(got, want.data());
    // The flat form stays an alternative and means the same.
    let flat = post_raw(
        &s,
        "/v1/filter/morphology",
        "image",
        json!({"image": input, "op": "open", "shape": "disk", "size": 5}),
    )
    .await;
    assert_eq!(flat, got);

    let cross = Footprint::cross(7).unwrap();
    let got = post_raw(
        &s,
        "/v1/filter/rank",
        "image",
        json!({"image": input, "op": "min", "footprint": {"shape": "cross", "size": 7}}),
    )
    .await;
    let want = rank_filter(&img, RankOp::Min, &cross, Padding::Replicate, Stop::never()).unwrap();
    assert_eq!(got, want.data());
    // `size` alone is the square.
    let got = post_raw(
        &s,
        "/v1/filter/rank",
        "image",
        json!({"image": input, "op": "median", "size": 5, "padding": "replicate"}),
    )
    .await;
    let sq = Footprint::square(5).unwrap();
    let want = rank_filter(&img, RankOp::Median, &sq, Padding::Replicate, Stop::never()).unwrap();
    assert_eq!(got, want.data());

    // Both forms at once, a bad size inside the object, an unknown shape, an unknown key.
    for (path, body, field) in [
        (
            "/v1/filter/morphology",
            json!({"image": input, "op": "erode", "footprint": {"shape": "disk", "size": 5}, "size": 5}),
            "footprint",
        ),
        (
            "/v1/filter/rank",
            json!({"image": input, "op": "max", "footprint": {"shape": "square", "size": 3}, "shape": "disk"}),
            "footprint",
        ),
        (
            "/v1/filter/rank",
            json!({"image": input, "op": "max", "footprint": {"shape": "square", "size": 3}, "mask": [[1]]}),
            "footprint",
        ),
        (
            "/v1/filter/morphology",
            json!({"image": input, "op": "dilate", "footprint": {"shape": "square", "size": 4}}),
            "footprint.size",
        ),
        (
            "/v1/filter/morphology",
            json!({"image": input, "op": "dilate", "footprint": {"shape": "star", "size": 3}}),
            "footprint.shape",
        ),
        (
            "/v1/filter/rank",
            json!({"image": input, "op": "max", "footprint": {"shape": "square"}}),
            "footprint.size",
        ),
    ] {
        let p = problem(s.post(path, &body).await, 422).await;
        assert_eq!(fields(&p), [field], "{path} {body}: {p}");
    }
    s.stop().await;
}

#[tokio::test]
async fn psf_as_kernel_rows_means_the_kernel() {
    let s = start(config()).await;
    let img = levels(24, 20, 1);
    let input = raw(24, 20, 1, img.data());
    let rows = json!([[0.0, 1.0, 0.0], [1.0, 4.0, 1.0], [0.0, 1.0, 0.0]]);
    let kernel =
        Image::from_vec(3, 3, 1, vec![0.0, 1.0, 0.0, 1.0, 4.0, 1.0, 0.0, 1.0, 0.0]).unwrap();
    let want = deconvolve(
        &img,
        &Psf::Kernel(kernel),
        &DeconvolveParams {
            method: DeconvolveMethod::Tikhonov,
            balance: 0.05,
            ..DeconvolveParams::default()
        },
        Stop::never(),
    )
    .unwrap();
    let from_rows = post_raw(
        &s,
        "/v1/restore/deconvolve",
        "image",
        json!({"image": input, "psf": rows, "method": "tikhonov", "balance": 0.05}),
    )
    .await;
    assert_eq!(from_rows, want.data());
    // The object form stays and means the same kernel.
    let from_object = post_raw(
        &s,
        "/v1/restore/deconvolve",
        "image",
        json!({"image": input, "psf": {"kind": "kernel", "kernel": rows}, "method": "tikhonov", "balance": 0.05}),
    )
    .await;
    assert_eq!(from_object, from_rows);
    // The regularised route shares the type.
    let r = s
        .post(
            "/v1/restore/regularized",
            &json!({"image": input, "psf": [[0.25, 0.25], [0.25, 0.25]], "lambda": 0.01}),
        )
        .await;
    assert_eq!(r.status().as_u16(), 200);

    for (psf, field, says) in [
        (json!("gaussian"), "psf", "kernel rows"),
        (json!(3), "psf", "kernel rows"),
        (json!([[1.0, "a"]]), "psf[0][1]", "expected f32"),
        (json!([[1.0, 2.0], [3.0]]), "psf[1]", "row 0 has 2"),
        (json!([[1.0, -1.0]]), "psf", "sums to zero"),
        (json!([]), "psf", "non-empty"),
        (json!({"kind": "disk"}), "psf.kind", "unknown variant"),
        (
            json!({"kind": "gaussian", "radius": 2}),
            "psf.radius",
            "radius",
        ),
        (json!({"kind": "gaussian"}), "psf.sigma", "required"),
    ] {
        let p = problem(
            s.post(
                "/v1/restore/deconvolve",
                &json!({"image": input, "psf": psf}),
            )
            .await,
            422,
        )
        .await;
        assert_eq!(fields(&p), [field], "{psf}: {p}");
        assert!(p["detail"].as_str().unwrap().contains(says), "{psf}: {p}");
    }
    s.stop().await;
}
