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
        "steps": [{"grayscale": {}}, {"gaussian": {"sigma": 1.0}}, {"edges": {"low": 0.1, "high": 0.3}}],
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
            json!([{"gaussian": {"sigma": 1}}, {"rank": {"op": "median", "size": 4}}]),
            "steps[1].rank.size",
        ),
        (
            json!([{"gaussian": {"sigma": -1}}]),
            "steps[0].gaussian.sigma",
        ),
        (
            json!([{"resize": {"width": 0, "height": 5}}]),
            "steps[0].resize.width",
        ),
        (
            json!([{"morphology": {"op": "erode", "size": 3, "iterations": 0}}]),
            "steps[0].morphology.iterations",
        ),
        (
            json!([{"derivative": {"operator": "sobel", "sigma": 2}}]),
            "steps[0].derivative.sigma",
        ),
        (
            json!([{"convolve": {"kernel": [[1, 2], [3]]}}]),
            "steps[0].convolve.kernel[1]",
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
            &json!({"image": bad_image, "steps": [{"sharpen-ish": {}}]}),
        )
        .await,
        422,
    )
    .await;
    assert!(fields(&p)[0].starts_with("steps[0]"), "{p}");
    let p = problem(
        s.post(
            "/v1/pipeline",
            &json!({"image": bad_image, "steps": [{"gaussian": {"sigma": 1, "radius": 3}}]}),
        )
        .await,
        422,
    )
    .await;
    assert!(fields(&p)[0].starts_with("steps[0]"), "{p}");
    s.stop().await;
}

/// Each step's parameters sent to its route and to the pipeline give the same image: a step
/// accepts exactly what its route accepts and computes the same thing.
#[tokio::test]
async fn each_step_equals_its_route() {
    let s = start(config()).await;
    let img = Image::from_fn(33, 25, 3, |x, y, c| {
        let v = ((x * 7 + y * 13 + c * 5) % 17) as f32 / 17.0;
        if (x / 6 + y / 5) % 2 == 0 {
            v
        } else {
            0.8 - 0.5 * v
        }
    });
    let cases = [
        ("grayscale", json!({"weights": "rec709"}), "image"),
        (
            "gaussian",
            json!({"sigma": 1.5, "sigma_y": 0.7, "padding": "symmetric"}),
            "image",
        ),
        (
            "unsharp",
            json!({"sigma": 2.0, "amount": 0.8, "threshold": 0.01}),
            "image",
        ),
        (
            "convolve",
            json!({"kernel": [[1, 2, 0], [0, -1, 3]], "mode": "full", "padding": "circular"}),
            "image",
        ),
        (
            "derivative",
            json!({"operator": "scharr", "output": "y"}),
            "y",
        ),
        (
            "derivative",
            json!({"operator": "gaussian", "sigma": 1.2, "theta": 0.5, "output": "directional"}),
            "directional",
        ),
        (
            "edges",
            json!({"low": 0.05, "high": 0.2, "sigma": 1.0}),
            "image",
        ),
        (
            "rank",
            json!({"op": "min", "footprint": {"shape": "cross", "size": 5}}),
            "image",
        ),
        (
            "rank",
            json!({"op": "median", "size": 3, "padding": "reflect"}),
            "image",
        ),
        (
            "morphology",
            json!({"op": "close", "footprint": {"shape": "disk", "size": 5}, "iterations": 2}),
            "image",
        ),
        (
            "bilateral",
            json!({"sigma_space": 2.0, "sigma_range": 0.2}),
            "image",
        ),
        (
            "equalize",
            json!({"clahe": true, "clip_limit": 3.0, "tiles_x": 2, "tiles_y": 3}),
            "image",
        ),
        (
            "resize",
            json!({"width": 20, "height": 31, "interpolation": "bicubic"}),
            "image",
        ),
    ];
    for (name, params, field) in cases {
        let mut body = params.clone();
        body["image"] = raw(33, 25, 3, img.data());
        body["encoding"] = json!("raw");
        let route: Value = s
            .post(&format!("/v1/filter/{name}"), &body)
            .await
            .json()
            .await
            .unwrap();
        let pipe: Value = s
            .post(
                "/v1/pipeline",
                &json!({"image": raw(33, 25, 3, img.data()), "steps": [{name: params}], "encoding": "raw"}),
            )
            .await
            .json()
            .await
            .unwrap();
        assert!(route.get(field).is_some(), "{name}: {route}");
        assert!(pipe.get("image").is_some(), "{name}: {pipe}");
        let a = decode_output(&route[field]);
        let b = decode_output(&pipe["image"]);
        assert_eq!((a.0, a.1, a.2), (b.0, b.1, b.2), "{name} {params}");
        assert_eq!(a.3, b.3, "{name} {params}");
    }
    s.stop().await;
}
