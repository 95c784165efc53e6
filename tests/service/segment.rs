//! `/v1/segment/*` through a real socket: answers equal the kernels called directly, and the
//! degenerate inputs of issue 14 are 422s naming their field.

use fovea::kernels::segment::graphcut::GraphCutParams;
use fovea::kernels::segment::{
    Connectivity, FloodParams, FloodRange, Seeds, SlicParams, SuperpixelFit, connected_components,
    flood_fill, graph_cut, slic, superpixel_filter,
};
use fovea::kernels::{Image, Stop};
use serde_json::{Value, json};

use crate::common::{config, decode_output, fields, problem, raw, start};

/// A 4 x 3 mosaic of 16-pixel cells in random colours, RGB.
fn mosaic() -> Image {
    let colours = [
        [0.9, 0.1, 0.1],
        [0.1, 0.8, 0.2],
        [0.2, 0.2, 0.9],
        [0.9, 0.9, 0.1],
        [0.5, 0.1, 0.6],
        [0.1, 0.6, 0.6],
        [0.95, 0.5, 0.2],
        [0.3, 0.3, 0.3],
        [0.8, 0.8, 0.8],
        [0.05, 0.05, 0.05],
        [0.6, 0.4, 0.2],
        [0.2, 0.5, 0.9],
    ];
    Image::from_fn(64, 48, 3, |x, y, c| colours[(y / 16) * 4 + x / 16][c])
}

fn image_value(img: &Image) -> Value {
    raw(img.width(), img.height(), img.channels(), img.data())
}

/// Label map of a `png16` (or raw) output.
fn labels_of(v: &Value) -> Vec<u32> {
    let scale = if v["encoding"] == "png16" {
        65535.0
    } else {
        1.0
    };
    decode_output(v)
        .3
        .iter()
        .map(|&s| (s * scale).round() as u32)
        .collect()
}

#[tokio::test]
async fn slic_answers_the_kernel() {
    let s = start(config()).await;
    let img = mosaic();
    let resp = s
        .post(
            "/v1/segment/slic",
            &json!({"image": image_value(&img), "segments": 12, "compactness": 10, "overlay": true}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    assert!(
        resp.headers()["server-timing"]
            .to_str()
            .unwrap()
            .contains("kernel;dur=")
    );
    let v: Value = resp.json().await.unwrap();
    assert_eq!(v["labels"]["encoding"], "png16");
    let want = slic(
        &img,
        None,
        &SlicParams {
            segments: 12,
            ..Default::default()
        },
        Stop::never(),
    )
    .unwrap();
    assert_eq!(labels_of(&v["labels"]), want.labels);
    assert_eq!(v["count"], want.count);
    assert_eq!(v["count"], 12);
    assert_eq!(v["means"].as_array().unwrap().len(), 12);
    assert_eq!(v["centroids"][0].as_array().unwrap().len(), 2);
    assert_eq!(v["overlay"]["channels"], 3);
    s.stop().await;
}

#[tokio::test]
async fn graph_cut_answers_the_kernel() {
    let s = start(config()).await;
    let (w, h) = (60, 50);
    let img = Image::from_fn(w, h, 1, |x, y, _| {
        let (dx, dy) = (x as f32 - 30.0, y as f32 - 25.0);
        let n = (((x * 7919 + y * 104729) % 1000) as f32 / 1000.0 - 0.5) * 0.3;
        if dx * dx + dy * dy < 225.0 {
            0.7 + n
        } else {
            0.3 + n
        }
    });
    let fg = [[30.0, 25.0], [28.0, 22.0]];
    let bg = [[2.0, 2.0], [57.0, 47.0]];
    let resp = s
        .post(
            "/v1/segment/graph-cut",
            &json!({"image": image_value(&img), "foreground": fg, "background": bg, "lambda": 3.0}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let v: Value = resp.json().await.unwrap();
    let seeds = Seeds::from_points(w, h, &fg, &bg).unwrap();
    let want = graph_cut(&img, &seeds, &GraphCutParams::default(), Stop::never()).unwrap();
    let got: Vec<bool> = decode_output(&v["mask"])
        .3
        .iter()
        .map(|&m| m > 0.5)
        .collect();
    assert_eq!(got, want.mask);
    assert_eq!(v["energy"].as_f64().unwrap(), want.energy);
    assert_eq!(v["area"], want.mask.iter().filter(|&&m| m).count());
    // A box instead of seeds.
    let resp = s
        .post(
            "/v1/segment/graph-cut",
            &json!({"image": image_value(&img), "foreground": [], "background": [], "box": [10, 5, 50, 45]}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    s.stop().await;
}

#[tokio::test]
async fn flood_fill_and_components_answer_the_kernels() {
    let s = start(config()).await;
    let img = mosaic();
    let resp = s
        .post(
            "/v1/segment/flood-fill",
            &json!({"image": image_value(&img), "seed": [20, 20], "tolerance": 0.01, "connectivity": 8, "range": "fixed"}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let v: Value = resp.json().await.unwrap();
    let want = flood_fill(
        &img,
        &FloodParams {
            seed: (20, 20),
            lower: 0.01,
            upper: 0.01,
            connectivity: Connectivity::Eight,
            range: FloodRange::Fixed,
        },
        Stop::never(),
    )
    .unwrap();
    let got: Vec<bool> = decode_output(&v["mask"])
        .3
        .iter()
        .map(|&m| m > 0.5)
        .collect();
    assert_eq!(got, want.mask);
    assert_eq!(v["area"], 256);
    assert_eq!(v["bbox"], json!([16, 16, 16, 16]));

    // Components of the bright cells (mean above 0.5).
    let resp = s
        .post(
            "/v1/segment/components",
            &json!({"image": image_value(&img), "threshold": 0.5}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let v: Value = resp.json().await.unwrap();
    let mask: Vec<u8> = img
        .data()
        .chunks_exact(3)
        .map(|p| u8::from((p[0] + p[1] + p[2]) / 3.0 > 0.5))
        .collect();
    let want = connected_components(&mask, 64, 48, Connectivity::Eight, Stop::never()).unwrap();
    assert_eq!(labels_of(&v["labels"]), want.labels.to_u32());
    assert_eq!(v["count"], want.count);
    assert_eq!(v["components"].as_array().unwrap().len(), want.count);
    assert_eq!(v["components"][0]["area"], want.stats[0].area);
    s.stop().await;
}

#[tokio::test]
async fn superpixel_filter_answers_the_kernels() {
    let s = start(config()).await;
    let guide = mosaic();
    let values = Image::from_fn(64, 48, 1, |x, y, _| (x * 3 + y) as f32 * 0.1);
    let resp = s
        .post(
            "/v1/segment/superpixel-filter",
            &json!({"image": image_value(&values), "guide": image_value(&guide), "segments": 12, "method": "plane"}),
        )
        .await;
    assert_eq!(resp.status(), 200);
    let v: Value = resp.json().await.unwrap();
    let sp = slic(
        &guide,
        None,
        &SlicParams {
            segments: 12,
            ..Default::default()
        },
        Stop::never(),
    )
    .unwrap();
    let want = superpixel_filter(&values, &sp.labels, SuperpixelFit::Plane, Stop::never()).unwrap();
    assert_eq!(v["image"]["encoding"], "raw");
    assert_eq!(decode_output(&v["image"]).3, want.data());
    // A plane is kept as it is.
    for (a, b) in want.data().iter().zip(values.data()) {
        assert!((a - b).abs() < 1e-3);
    }
    s.stop().await;
}

#[tokio::test]
async fn degenerate_inputs_are_422_naming_the_field() {
    let s = start(config()).await;
    let img = image_value(&mosaic());
    let cases = [
        (
            "/v1/segment/slic",
            json!({"image": img, "segments": 64 * 48 + 1}),
            "segments",
        ),
        (
            "/v1/segment/slic",
            json!({"image": img, "segments": 0}),
            "segments",
        ),
        (
            "/v1/segment/slic",
            json!({"image": img, "segments": 10, "compactness": -1}),
            "compactness",
        ),
        (
            "/v1/segment/graph-cut",
            json!({"image": img, "foreground": [[64, 3]], "background": [[0, 0]]}),
            "foreground[0]",
        ),
        (
            "/v1/segment/graph-cut",
            json!({"image": img, "foreground": [[3, 3]], "background": [[0, 0], [-1, 5]]}),
            "background[1]",
        ),
        (
            "/v1/segment/graph-cut",
            json!({"image": img, "foreground": [], "background": [[0, 0]]}),
            "foreground",
        ),
        (
            "/v1/segment/graph-cut",
            json!({"image": img, "foreground": [[3, 3]], "background": []}),
            "background",
        ),
        (
            "/v1/segment/graph-cut",
            json!({"image": img, "foreground": [[3, 3]], "background": [[0, 0]], "connectivity": 6}),
            "connectivity",
        ),
        (
            "/v1/segment/flood-fill",
            json!({"image": img, "seed": [64, 0]}),
            "seed",
        ),
        (
            "/v1/segment/flood-fill",
            json!({"image": img, "seed": [0, -3]}),
            "seed",
        ),
        (
            "/v1/segment/flood-fill",
            json!({"image": img, "seed": [1, 1], "tolerance": -0.1}),
            "tolerance",
        ),
        (
            "/v1/segment/components",
            json!({"image": img, "connectivity": 2}),
            "connectivity",
        ),
        (
            "/v1/segment/superpixel-filter",
            json!({"image": img, "segments": 100000}),
            "segments",
        ),
    ];
    for (path, body, field) in cases {
        let p = problem(s.post(path, &body).await, 422).await;
        assert_eq!(fields(&p), [field], "{path} {body}");
    }
    s.stop().await;
}
