//! The Fourier, restoration and colour routes agree with the kernels they front, and name the
//! field of every bad parameter.

use fovea::kernels::color::{ColorSpace, ConstancyParams, convert_fast};
use fovea::kernels::fourier::{SpectrumParams, spectrum};
use fovea::kernels::restore::{
    DeconvolveParams, DenoiseParams, Psf, RegularizedParams, deconvolve, denoise,
    restore_regularized,
};
use fovea::kernels::{Image, Stop};
use serde_json::{Value, json};

use crate::common::*;

fn scene(w: usize, h: usize, c: usize) -> Image {
    Image::from_fn(w, h, c, |x, y, k| {
        0.5 + 0.3 * ((x as f32 * 0.3 + k as f32).sin() * (y as f32 * 0.2).cos())
    })
}

async fn post(s: &Server, path: &str, body: &Value) -> Value {
    let resp = s.post(path, body).await;
    assert_eq!(resp.status().as_u16(), 200, "{path}");
    resp.json().await.unwrap()
}

/// A `raw` output object sent back as an input.
fn as_input(out: &Value) -> Value {
    assert_eq!(out["encoding"], "raw");
    json!({"raw": out["data"], "width": out["width"], "height": out["height"], "channels": out["channels"]})
}

fn close(got: &[f32], want: &[f32], tol: f32, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (a, b) in got.iter().zip(want) {
        assert!((a - b).abs() <= tol, "{what}: {a} vs {b}");
    }
}

#[tokio::test]
async fn spectrum_and_inverse_round_trip() {
    let s = start(config()).await;
    let img = scene(20, 14, 1);
    let r = post(
        &s,
        "/v1/fourier/spectrum",
        &json!({"image": raw(20, 14, 1, img.data())}),
    )
    .await;
    let want = spectrum(&img, &SpectrumParams::default()).unwrap();
    let (_, _, _, mag) = decode_output(&r["magnitude"]);
    close(&mag, want.magnitude.data(), 0.0, "magnitude");
    assert_eq!(r["magnitude"]["encoding"], "raw");
    assert_eq!(r["log_image"]["encoding"], "png");
    let back = post(
        &s,
        "/v1/fourier/inverse",
        &json!({"magnitude": as_input(&r["magnitude"]), "phase": as_input(&r["phase"]), "encoding": "raw"}),
    )
    .await;
    let (_, _, _, x) = decode_output(&back["image"]);
    close(&x, img.data(), 1e-5, "round trip");
    s.stop().await;
}

#[tokio::test]
async fn spectrum_outputs_select_the_planes() {
    let s = start(config()).await;
    let img = scene(17, 12, 1);
    let want = spectrum(&img, &SpectrumParams::default()).unwrap();
    let r = post(
        &s,
        "/v1/fourier/spectrum",
        &json!({"image": raw(17, 12, 1, img.data()), "outputs": ["phase"]}),
    )
    .await;
    assert!(
        r.get("magnitude").is_none() && r.get("log_image").is_none(),
        "{r}"
    );
    let (_, _, _, ph) = decode_output(&r["phase"]);
    close(&ph, want.phase.as_ref().unwrap().data(), 0.0, "phase");
    let r = post(
        &s,
        "/v1/fourier/spectrum",
        &json!({"image": raw(17, 12, 1, img.data()), "outputs": ["magnitude", "log_image"]}),
    )
    .await;
    assert!(r.get("phase").is_none(), "{r}");
    let (_, _, _, mag) = decode_output(&r["magnitude"]);
    close(&mag, want.magnitude.data(), 0.0, "magnitude");
    assert_eq!(r["log_image"]["encoding"], "png");
    for bad in [json!([]), json!(["modulus"])] {
        let resp = s
            .post(
                "/v1/fourier/spectrum",
                &json!({"image": raw(17, 12, 1, img.data()), "outputs": bad}),
            )
            .await;
        assert_eq!(resp.status().as_u16(), 422, "{bad}");
        let body: Value = resp.json().await.unwrap();
        assert!(body.to_string().contains("outputs"), "{body}");
    }
    s.stop().await;
}

#[tokio::test]
async fn filter_and_phase_swap_answer() {
    let s = start(config()).await;
    let img = scene(16, 16, 3);
    let r = post(
        &s,
        "/v1/fourier/filter",
        &json!({"image": raw(16, 16, 3, img.data()), "kind": "lowpass", "profile": "butterworth", "order": 3, "cutoff": 0.5, "unit": "nyquist", "encoding": "raw"}),
    )
    .await;
    let want = fovea::kernels::fourier::filter(
        &img,
        &fovea::kernels::fourier::FilterParams {
            kind: fovea::kernels::fourier::FilterKind::LowPass { cutoff: 0.5 },
            profile: fovea::kernels::fourier::Profile::Butterworth(3),
            unit: fovea::kernels::fourier::FrequencyUnit::Nyquist,
        },
    )
    .unwrap();
    close(&decode_output(&r["image"]).3, want.data(), 0.0, "filter");
    let other = scene(16, 16, 3);
    let r = post(
        &s,
        "/v1/fourier/phase-swap",
        &json!({"image": raw(16, 16, 3, img.data()), "other": raw(16, 16, 3, other.data()), "encoding": "raw"}),
    )
    .await;
    // Same image twice: swapping phases changes nothing.
    close(
        &decode_output(&r["image"]).3,
        img.data(),
        1e-4,
        "phase swap",
    );
    s.stop().await;
}

#[tokio::test]
async fn restoration_routes_equal_the_kernels() {
    let s = start(config()).await;
    let img = scene(24, 20, 1);
    let body = json!({"image": raw(24, 20, 1, img.data()), "psf": {"kind": "gaussian", "sigma": 1.5}, "method": "gradient", "balance": 0.02, "encoding": "raw"});
    let r = post(&s, "/v1/restore/deconvolve", &body).await;
    let want = deconvolve(
        &img,
        &Psf::Gaussian { sigma: 1.5 },
        &DeconvolveParams {
            method: fovea::kernels::restore::DeconvolveMethod::Gradient,
            balance: 0.02,
            ..DeconvolveParams::default()
        },
        Stop::never(),
    )
    .unwrap();
    close(
        &decode_output(&r["image"]).3,
        want.data(),
        0.0,
        "deconvolve",
    );

    let mask = Image::from_fn(
        24,
        20,
        1,
        |x, y, _| if (x + 2 * y) % 3 == 0 { 0.0 } else { 1.0 },
    );
    let body = json!({"image": raw(24, 20, 1, img.data()), "weights": raw(24, 20, 1, mask.data()), "lambda": 0.05, "encoding": "raw"});
    let r = post(&s, "/v1/restore/regularized", &body).await;
    let want = restore_regularized(
        &img,
        Some(&mask),
        None,
        &RegularizedParams {
            lambda: 0.05,
            ..RegularizedParams::default()
        },
        Stop::never(),
    )
    .unwrap();
    close(
        &decode_output(&r["image"]).3,
        want.image.data(),
        0.0,
        "regularized",
    );
    assert_eq!(r["iterations"], want.iterations);
    assert_eq!(r["converged"], true);

    let body = json!({"image": raw(24, 20, 1, img.data()), "method": "wavelet", "wavelet": "db2", "sigma": 0.05, "encoding": "raw"});
    let r = post(&s, "/v1/restore/denoise", &body).await;
    let want = denoise(
        &img,
        &DenoiseParams {
            method: fovea::kernels::restore::DenoiseMethod::Wavelet {
                wavelet: fovea::kernels::restore::Wavelet::Db2,
                levels: None,
                shrink: fovea::kernels::restore::Shrink::Bayes,
                thresholding: fovea::kernels::restore::Thresholding::Soft,
            },
            sigma: Some(0.05),
            clip: true,
        },
        Stop::never(),
    )
    .unwrap();
    close(&decode_output(&r["image"]).3, want.data(), 0.0, "denoise");
    s.stop().await;
}

#[tokio::test]
async fn color_routes_equal_the_kernels() {
    let s = start(config()).await;
    let img = scene(9, 7, 3);
    let r = post(
        &s,
        "/v1/color/convert",
        &json!({"image": raw(9, 7, 3, img.data()), "to": "lab"}),
    )
    .await;
    assert_eq!(r["image"]["encoding"], "raw");
    let want = convert_fast(&img, ColorSpace::Rgb, ColorSpace::Lab).unwrap();
    close(&decode_output(&r["image"]).3, want.data(), 0.0, "lab");
    let r = post(
        &s,
        "/v1/color/constancy",
        &json!({"image": raw(9, 7, 3, img.data()), "encoding": "raw"}),
    )
    .await;
    let (_, est) = fovea::kernels::color::constancy(&img, &ConstancyParams::default()).unwrap();
    let got: Vec<f32> = r["illuminant"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect();
    close(&got, &est, 1e-6, "illuminant");
    s.stop().await;
}

#[tokio::test]
async fn bad_parameters_are_422_naming_the_field() {
    let s = start(config()).await;
    let g = raw(8, 8, 1, scene(8, 8, 1).data());
    let c = raw(8, 8, 3, scene(8, 8, 3).data());
    let cases = [
        (
            "/v1/fourier/filter",
            json!({"image": g, "kind": "lowpass"}),
            "cutoff",
        ),
        (
            "/v1/fourier/filter",
            json!({"image": g, "kind": "lowpass", "cutoff": -1.0}),
            "cutoff",
        ),
        (
            "/v1/fourier/filter",
            json!({"image": g, "kind": "bandpass", "low": 0.3, "high": 0.1}),
            "high",
        ),
        (
            "/v1/fourier/filter",
            json!({"image": g, "kind": "lowpass", "cutoff": 0.1, "profile": "butterworth", "order": 0}),
            "order",
        ),
        (
            "/v1/fourier/filter",
            json!({"image": g, "kind": "notch", "radius": 0.1}),
            "points",
        ),
        ("/v1/fourier/inverse", json!({"phase": g}), "magnitude"),
        (
            "/v1/fourier/phase-swap",
            json!({"image": g, "other": c}),
            "other",
        ),
        (
            "/v1/restore/deconvolve",
            json!({"image": g, "psf": {"kind": "gaussian"}}),
            "psf.sigma",
        ),
        (
            "/v1/restore/deconvolve",
            json!({"image": g, "psf": {"kind": "motion", "length": 0.5}}),
            "psf.length",
        ),
        (
            "/v1/restore/deconvolve",
            json!({"image": g, "psf": {"kind": "kernel", "kernel": [[0.0, 0.0]]}}),
            "psf.kernel",
        ),
        (
            "/v1/restore/deconvolve",
            json!({"image": g, "psf": {"kind": "gaussian", "sigma": 1.0}, "balance": -1.0}),
            "balance",
        ),
        (
            "/v1/restore/deconvolve",
            json!({"image": g, "psf": {"kind": "gaussian", "sigma": 1.0}, "iterations": 5}),
            "iterations",
        ),
        (
            "/v1/restore/regularized",
            json!({"image": g, "tolerance": 2.0}),
            "tolerance",
        ),
        (
            "/v1/restore/regularized",
            json!({"image": g, "weights": raw(4, 4, 1, &[1.0; 16])}),
            "weights",
        ),
        (
            "/v1/restore/denoise",
            json!({"image": g, "method": "wavelet", "levels": 9}),
            "levels",
        ),
        (
            "/v1/restore/denoise",
            json!({"image": g, "method": "prior", "radius": 1000}),
            "radius",
        ),
        (
            "/v1/restore/denoise",
            json!({"image": g, "method": "wavelet", "sigma": -0.1}),
            "sigma",
        ),
        (
            "/v1/color/convert",
            json!({"image": g, "to": "hsv"}),
            "image",
        ),
        (
            "/v1/color/constancy",
            json!({"image": c, "method": "white-patch", "percentile": 0.0}),
            "percentile",
        ),
        (
            "/v1/color/constancy",
            json!({"image": c, "target": [1.0, 0.0, 1.0]}),
            "target[1]",
        ),
    ];
    for (path, body, field) in cases {
        let p = problem(s.post(path, &body).await, 422).await;
        assert_eq!(fields(&p), [field], "{path} {body}");
    }
    s.stop().await;
}
