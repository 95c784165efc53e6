//! `/v1/pipeline`: steps chained in one job equal the kernels chained by hand; every step is
//! validated up front and errors name the step.

use fovea::kernels::features::edges::{CannyParams, canny};
use fovea::kernels::filter::gaussian::gaussian_blur;
use fovea::kernels::filter::{GrayWeights, grayscale};
use fovea::kernels::{Image, Padding, Stop};
use serde_json::{Value, json};

use crate::common::*;

#[tokio::test]
async fn grayscale_gaussian_edges_equals_the_kernels_chained() {
    let s = start(config()).await;
    let img = Image::from_fn(40, 30, 3, |x, y, c| {
        if (x / 8 + y / 8 + c) % 2 == 0 {
            0.9
        } else {
            0.1
        }
    });
    let body = json!({
        "image": raw(40, 30, 3, img.data()),
        "steps": [{"op": "grayscale"}, {"op": "gaussian", "sigma": 1.0}, {"op": "edges", "low": 0.1, "high": 0.3}],
        "encoding": "raw"
    });
    let resp: Value = s.post("/v1/pipeline", &body).await.json().await.unwrap();
    let (w, h, c, got) = decode_output(&resp["image"]);
    let g = grayscale(&img, GrayWeights::Mean).unwrap();
    let b = gaussian_blur(&g, 1.0, Padding::Reflect, Stop::never()).unwrap();
    let e = canny(
        &b,
        &CannyParams {
            low: 0.1,
            high: 0.3,
            ..CannyParams::default()
        },
        Stop::never(),
    )
    .unwrap();
    assert_eq!((w, h, c), (40, 30, 1));
    assert_eq!(got, e.data());
    assert!(
        e.data().iter().any(|&v| v > 0.5),
        "the test image has edges"
    );
    let steps: Vec<&str> = resp["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["op"].as_str().unwrap())
        .collect();
    assert_eq!(steps, ["grayscale", "gaussian", "edges"]);
    s.stop().await;
}

#[tokio::test]
async fn every_step_is_validated_before_the_image_is_decoded() {
    let s = start(config()).await;
    // The image is garbage: a step error must win, proving validation came first.
    let bad_image = json!({"data": "AAAA"});
    let cases = [
        (
            json!([{"op": "gaussian", "sigma": 1}, {"op": "rank", "filter": "median", "size": 4}]),
            "steps[1].size",
        ),
        (json!([{"op": "gaussian", "sigma": -1}]), "steps[0].sigma"),
        (
            json!([{"op": "resize", "width": 0, "height": 5}]),
            "steps[0].width",
        ),
        (
            json!([{"op": "morphology", "operation": "erode", "size": 3, "iterations": 0}]),
            "steps[0].iterations",
        ),
        (
            json!([{"op": "derivative", "operator": "sobel", "sigma": 2}]),
            "steps[0].sigma",
        ),
        (
            json!([{"op": "convolve", "kernel": [[1, 2], [3]]}]),
            "steps[0].kernel[1]",
        ),
        (json!([]), "steps"),
    ];
    for (steps, field) in cases {
        let p = problem(
            s.post("/v1/pipeline", &json!({"image": bad_image, "steps": steps}))
                .await,
            422,
        )
        .await;
        assert_eq!(fields(&p), [field], "{steps}");
    }
    // Unknown ops and unknown step fields are refused by name too.
    let p = problem(
        s.post(
            "/v1/pipeline",
            &json!({"image": bad_image, "steps": [{"op": "sharpen-ish"}]}),
        )
        .await,
        422,
    )
    .await;
    assert!(fields(&p)[0].starts_with("steps[0]"), "{p}");
    let p = problem(
        s.post(
            "/v1/pipeline",
            &json!({"image": bad_image, "steps": [{"op": "gaussian", "sigma": 1, "radius": 3}]}),
        )
        .await,
        422,
    )
    .await;
    assert!(fields(&p)[0].starts_with("steps[0]"), "{p}");
    s.stop().await;
}
