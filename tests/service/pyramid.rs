//! `/v1/filter/pyramid` and `/pyramid/reconstruct`: sizes, and exact round trips through the wire.

use serde_json::{Value, json};

use crate::common::*;

fn image(w: usize, h: usize, c: usize) -> Vec<f32> {
    (0..w * h * c)
        .map(|i| ((i * 37) % 101) as f32 / 100.0)
        .collect()
}

/// An output object (raw) turned back into an input object.
fn as_input(v: &Value) -> Value {
    assert_eq!(v["encoding"], "raw");
    json!({"raw": v["data"], "width": v["width"], "height": v["height"], "channels": v["channels"]})
}

#[tokio::test]
async fn laplacian_and_haar_round_trip_exactly_over_the_wire() {
    let s = start(config()).await;
    let (w, h) = (37, 22);
    let samples = image(w, h, 3);
    let img = raw(w, h, 3, &samples);
    let close = |got: &[f32]| {
        assert_eq!(got.len(), samples.len());
        let worst = got
            .iter()
            .zip(&samples)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-5, "worst {worst}");
    };
    // Gaussian: sizes halve rounding up, as cv2.pyrDown.
    let g: Value = s
        .post(
            "/v1/filter/pyramid",
            &json!({"image": img, "kind": "gaussian", "levels": 3}),
        )
        .await
        .json()
        .await
        .unwrap();
    let sizes: Vec<(u64, u64)> = g["levels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| (l["width"].as_u64().unwrap(), l["height"].as_u64().unwrap()))
        .collect();
    assert_eq!(sizes, [(37, 22), (19, 11), (10, 6)]);
    // Laplacian there and back.
    let l: Value = s
        .post(
            "/v1/filter/pyramid",
            &json!({"image": img, "kind": "laplacian", "levels": 4}),
        )
        .await
        .json()
        .await
        .unwrap();
    let levels: Vec<Value> = l["levels"]
        .as_array()
        .unwrap()
        .iter()
        .map(as_input)
        .collect();
    let r: Value = s
        .post(
            "/v1/filter/pyramid/reconstruct",
            &json!({"kind": "laplacian", "levels": levels, "encoding": "raw"}),
        )
        .await
        .json()
        .await
        .unwrap();
    close(&decode_output(&r["image"]).3);
    // Haar there and back.
    let hp: Value = s
        .post(
            "/v1/filter/pyramid",
            &json!({"image": img, "kind": "haar", "levels": 3}),
        )
        .await
        .json()
        .await
        .unwrap();
    let details: Vec<Value> = hp["details"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| json!({"width": d["width"], "height": d["height"], "horizontal": as_input(&d["horizontal"]), "vertical": as_input(&d["vertical"]), "diagonal": as_input(&d["diagonal"])}))
        .collect();
    let body = json!({"kind": "haar", "approx": as_input(&hp["approx"]), "details": details, "encoding": "raw"});
    let r: Value = s
        .post("/v1/filter/pyramid/reconstruct", &body)
        .await
        .json()
        .await
        .unwrap();
    close(&decode_output(&r["image"]).3);
    // Bad requests name the field.
    let p = problem(
        s.post(
            "/v1/filter/pyramid",
            &json!({"image": img, "kind": "haar", "levels": 40}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["levels"]);
    let p = problem(
        s.post(
            "/v1/filter/pyramid/reconstruct",
            &json!({"kind": "gaussian", "levels": []}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["kind"]);
    let p = problem(
        s.post(
            "/v1/filter/pyramid/reconstruct",
            &json!({"kind": "haar", "levels": []}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["levels"]);
    s.stop().await;
}
