//! The filter routes agree with the kernels they front.

use fovea::kernels::filter::Padding;
use fovea::kernels::filter::convolve::{Kernel2, Mode, convolve_reference};
use fovea::kernels::filter::gaussian::gaussian_blur;
use fovea::kernels::{Image, Stop};
use serde_json::{Value, json};

use crate::common::*;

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
