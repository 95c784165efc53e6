//! `/v2` (Open Inference Protocol, JSON and binary tensors) and `/v1/infer/{model}` through a
//! real socket, with the built-in models and the test models of tests/data/onnx (served as
//! `--models tests/data/onnx` would).

use serde_json::{Value, json};

use crate::common::*;

fn models() -> fovea::infer::Registry {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/onnx");
    fovea::infer::Registry::with_dir(&dir).unwrap()
}

async fn server() -> Server {
    start_state(
        fovea::http::AppState::with_models(config(), models()),
        fovea::http::operations(),
    )
    .await
}

/// `n` samples of N(0, sigma^2) from a seeded LCG (Box-Muller).
fn gaussian_noise(n: usize, sigma: f32, seed: u64) -> Vec<f32> {
    let mut rng = crate::testdata::Lcg::new(seed);
    (0..n)
        .map(|_| {
            let u1 = rng.next_f32().max(1e-7);
            let u2 = rng.next_f32();
            sigma * (-2.0 * u1.ln()).sqrt() * (2.0 * std::f32::consts::PI * u2).cos()
        })
        .collect()
}

/// The 360 held-out digits (index % 5 == 0 of load_digits) as 8x8 values in [0, 1], and labels.
fn heldout() -> (Vec<[f32; 64]>, Vec<u8>) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/digits");
    let x = std::fs::read(dir.join("heldout_8x8_f32le.bin")).unwrap();
    let y = std::fs::read(dir.join("heldout_labels_u8.bin")).unwrap();
    let v: Vec<f32> = x
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    (
        v.chunks_exact(64).map(|c| c.try_into().unwrap()).collect(),
        y,
    )
}

async fn json_of(resp: reqwest::Response, status: u16) -> Value {
    let got = resp.status().as_u16();
    let text = resp.text().await.unwrap();
    assert_eq!(got, status, "{text}");
    serde_json::from_str(&text).unwrap()
}

#[tokio::test]
async fn health_metadata_and_unknown_models() {
    let s = server().await;
    let meta = json_of(s.get("/v2").await, 200).await;
    assert_eq!(meta["name"], "fovea");
    assert_eq!(meta["extensions"], json!(["binary_tensor_data"]));
    json_of(s.get("/v2/health/live").await, 200).await;
    json_of(s.get("/v2/health/ready").await, 200).await;
    let m = json_of(s.get("/v2/models/digits").await, 200).await;
    let index = json_of(s.get("/v2/models").await, 200).await;
    let listed: Vec<&Value> = index["models"].as_array().unwrap().iter().collect();
    assert!(listed.iter().any(|l| **l == m), "{index}");
    assert!(listed.iter().any(|l| l["name"] == "denoise"), "{index}");
    assert_eq!(
        m["inputs"],
        json!([{"name": "input", "datatype": "FP32", "shape": [-1, 1, 8, 8]}])
    );
    assert_eq!(
        m["outputs"],
        json!([{"name": "probabilities", "datatype": "FP32", "shape": [-1, 10]}])
    );
    let t = json_of(s.get("/v2/models/types").await, 200).await;
    assert_eq!(t["inputs"][0]["datatype"], "UINT8");
    assert_eq!(t["inputs"][1]["datatype"], "INT64");
    json_of(s.get("/v2/models/denoise/ready").await, 200).await;
    let e = json_of(s.get("/v2/models/nope").await, 404).await;
    assert_eq!(e, json!({"error": "unknown model \"nope\""}));
    json_of(s.get("/v2/models/nope/ready").await, 404).await;
    let e = json_of(
        s.post("/v2/models/nope/infer", &json!({"inputs": []}))
            .await,
        404,
    )
    .await;
    assert!(e["error"].as_str().unwrap().contains("nope"));
    s.state.start_draining();
    json_of(s.get("/v2/health/ready").await, 503).await;
    s.stop().await;
}

#[tokio::test]
async fn json_tensors_classify_held_out_digits_and_echo_the_id() {
    let s = server().await;
    let (x, y) = heldout();
    // A batch of 16 in one request (the plan takes any batch).
    let data: Vec<f32> = x[..16].iter().flatten().copied().collect();
    let body = json!({
        "id": "req-7",
        "inputs": [{"name": "input", "shape": [16, 1, 8, 8], "datatype": "FP32", "data": data}],
        "outputs": [{"name": "probabilities"}]
    });
    let a = json_of(s.post("/v2/models/digits/infer", &body).await, 200).await;
    assert_eq!(a["id"], "req-7");
    assert_eq!(a["model_name"], "digits");
    let out = &a["outputs"][0];
    assert_eq!(out["shape"], json!([16, 10]));
    assert_eq!(out["datatype"], "FP32");
    let p: Vec<f64> = out["data"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let mut right = 0;
    for (i, row) in p.chunks_exact(10).enumerate() {
        let sum: f64 = row.iter().sum();
        assert!((sum - 1.0).abs() < 1e-4);
        let best = (0..10).max_by(|a, b| row[*a].total_cmp(&row[*b])).unwrap();
        right += usize::from(best == y[i] as usize);
    }
    println!("{right}/16 held-out digits right over /v2 JSON");
    assert!(right >= 15);
    // Nested data is read row-major too.
    let nested: Vec<Vec<f32>> = x[0].chunks(8).map(|r| r.to_vec()).collect();
    let body = json!({"inputs": [{"name": "input", "shape": [1, 1, 8, 8], "datatype": "FP32", "data": [[nested]]}]});
    let b = json_of(s.post("/v2/models/digits/infer", &body).await, 200).await;
    assert!(b.get("id").is_none());
    let first: Vec<f64> = b["outputs"][0]["data"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (a, b) in first.iter().zip(&p[..10]) {
        assert!((a - b).abs() < 1e-6);
    }
    s.stop().await;
}

#[tokio::test]
async fn uint8_and_int64_tensors_and_output_selection() {
    let s = server().await;
    let body = json!({
        "inputs": [
            {"name": "a", "shape": [2, 3], "datatype": "UINT8", "data": [1, 2, 3, 250, 0, 7]},
            {"name": "b", "shape": [2, 3], "datatype": "INT64", "data": [10, -20, 30, 1099511627776i64, 0, -7]}
        ],
        "outputs": [{"name": "doubled"}]
    });
    let a = json_of(s.post("/v2/models/types/infer", &body).await, 200).await;
    assert_eq!(a["outputs"].as_array().unwrap().len(), 1);
    assert_eq!(
        a["outputs"][0],
        json!({"name": "doubled", "datatype": "INT64", "shape": [2, 3], "data": [20, -40, 60, 2199023255552i64, 0, -14]})
    );
    let mut all = body.clone();
    all.as_object_mut().unwrap().remove("outputs");
    let a = json_of(s.post("/v2/models/types/infer", &all).await, 200).await;
    assert_eq!(a["outputs"][0]["name"], "sum");
    assert_eq!(
        a["outputs"][0]["data"],
        // FP32: 2^40 + 250 rounds to 2^40 (the spacing of f32 there is 2^17).
        json!([
            11.0,
            -18.0,
            33.0,
            f64::from(1_099_511_627_776f32 + 250.0),
            0.0,
            0.0
        ])
    );
    // A UINT8 element out of range.
    let mut bad = body.clone();
    bad["inputs"][0]["data"][0] = json!(256);
    let e = json_of(s.post("/v2/models/types/infer", &bad).await, 400).await;
    assert!(
        e["error"]
            .as_str()
            .unwrap()
            .contains("element 0 is not a UINT8"),
        "{e}"
    );
    // An output the model does not have.
    let mut bad = body.clone();
    bad["outputs"][0]["name"] = json!("nope");
    let e = json_of(s.post("/v2/models/types/infer", &bad).await, 400).await;
    assert!(
        e["error"]
            .as_str()
            .unwrap()
            .contains("no output named \"nope\""),
        "{e}"
    );
    s.stop().await;
}

/// The 400 answer of `/v2/models/digits/infer` to `body` (the protocol's `{"error": ...}`).
async fn digits_error(s: &Server, body: Value) -> Value {
    json_of(s.post("/v2/models/digits/infer", &body).await, 400).await
}

#[tokio::test]
async fn mismatches_are_400_with_expected_and_received() {
    let s = server().await;
    let post = |shape: Value, dt: &str, data: Value| json!({"inputs": [{"name": "input", "shape": shape, "datatype": dt, "data": data}]});
    let e = digits_error(&s, post(json!([1, 1, 8, 7]), "FP32", json!(vec![0.0; 56]))).await;
    assert_eq!(
        e["error"],
        "input \"input\": expected shape [-1, 1, 8, 8], received [1, 1, 8, 7]"
    );
    let e = digits_error(&s, post(json!([1, 1, 8, 8]), "INT64", json!(vec![0; 64]))).await;
    assert_eq!(
        e["error"],
        "input \"input\": expected datatype FP32, received INT64"
    );
    let e = digits_error(&s, post(json!([1, 1, 8, 8]), "FP32", json!(vec![0.5; 3]))).await;
    assert!(
        e["error"]
            .as_str()
            .unwrap()
            .contains("needs 64 elements, received 3")
    );
    let e = digits_error(&s, post(json!([1, 1, 8, 8]), "BYTES", json!(["x"]))).await;
    assert!(e["error"].as_str().unwrap().contains("not supported"));
    let e = json_of(
        s.post(
            "/v2/models/digits/infer",
            &json!({"inputs": [{"name": "x", "shape": [1], "datatype": "FP32", "data": [1.0]}]}),
        )
        .await,
        400,
    )
    .await;
    assert!(
        e["error"]
            .as_str()
            .unwrap()
            .contains("no input named \"x\"")
    );
    let e = json_of(
        s.post("/v2/models/digits/infer", &json!({"inputs": []}))
            .await,
        400,
    )
    .await;
    assert_eq!(e["error"], "input \"input\" is missing");
    let resp = s
        .client
        .post(format!("{}/v2/models/digits/infer", s.base))
        .body("{not json")
        .send()
        .await
        .unwrap();
    let e = json_of(resp, 400).await;
    assert!(
        e["error"]
            .as_str()
            .unwrap()
            .starts_with("malformed inference request")
    );
    s.stop().await;
}

/// Splits a binary answer into its JSON header and the bytes after it.
async fn binary_answer(resp: reqwest::Response) -> (Value, Vec<u8>) {
    assert_eq!(resp.status(), 200);
    assert_eq!(resp.headers()["content-type"], "application/octet-stream");
    let n: usize = resp.headers()["inference-header-content-length"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    let body = resp.bytes().await.unwrap();
    (
        serde_json::from_slice(&body[..n]).unwrap(),
        body[n..].to_vec(),
    )
}

#[tokio::test]
async fn binary_tensors_in_and_out_equal_the_json_answer() {
    let s = server().await;
    let (x, _) = heldout();
    let data: Vec<f32> = x[..4].iter().flatten().copied().collect();
    let json_body = json!({"inputs": [{"name": "input", "shape": [4, 1, 8, 8], "datatype": "FP32", "data": data}]});
    let want = json_of(s.post("/v2/models/digits/infer", &json_body).await, 200).await;
    let want: Vec<f32> = want["outputs"][0]["data"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect();
    let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
    let header = json!({
        "id": "bin",
        "inputs": [{"name": "input", "shape": [4, 1, 8, 8], "datatype": "FP32", "parameters": {"binary_data_size": bytes.len()}}],
        "outputs": [{"name": "probabilities", "parameters": {"binary_data": true}}]
    });
    let head = serde_json::to_vec(&header).unwrap();
    let mut body = head.clone();
    body.extend_from_slice(&bytes);
    let send = |body: Vec<u8>, n: usize| {
        s.client
            .post(format!("{}/v2/models/digits/infer", s.base))
            .header("Inference-Header-Content-Length", n.to_string())
            .header("content-type", "application/octet-stream")
            .body(body)
            .send()
    };
    let (meta, rest) = binary_answer(send(body.clone(), head.len()).await.unwrap()).await;
    assert_eq!(meta["id"], "bin");
    let out = &meta["outputs"][0];
    assert_eq!(out["parameters"]["binary_data_size"], json!(4 * 10 * 4));
    assert!(out.get("data").is_none());
    assert_eq!(rest.len(), 160);
    let got: Vec<f32> = rest
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    // JSON prints the shortest decimal that reads back to the same f32.
    assert_eq!(got, want);
    // Binary in, JSON out (binary_data false); binary_data_output asks for every output.
    let mut h2 = header.clone();
    h2["outputs"][0]["parameters"]["binary_data"] = json!(false);
    let head2 = serde_json::to_vec(&h2).unwrap();
    let mut b2 = head2.clone();
    b2.extend_from_slice(&bytes);
    let r = send(b2, head2.len()).await.unwrap();
    assert_eq!(r.headers()["content-type"], "application/json");
    assert!(r.headers().get("inference-header-content-length").is_none());
    let mut h3 = header.clone();
    h3.as_object_mut().unwrap().remove("outputs");
    h3["parameters"] = json!({"binary_data_output": true});
    let head3 = serde_json::to_vec(&h3).unwrap();
    let mut b3 = head3.clone();
    b3.extend_from_slice(&bytes);
    let (_, rest3) = binary_answer(send(b3, head3.len()).await.unwrap()).await;
    assert_eq!(rest3, rest);
    // Truncated binary data, extra bytes, a header length past the end.
    let e = json_of(
        send(body[..body.len() - 1].to_vec(), head.len())
            .await
            .unwrap(),
        400,
    )
    .await;
    assert!(e["error"].as_str().unwrap().contains("exceeds"), "{e}");
    let mut extra = body.clone();
    extra.push(0);
    let e = json_of(send(extra, head.len()).await.unwrap(), 400).await;
    assert!(
        e["error"].as_str().unwrap().contains("after the inputs"),
        "{e}"
    );
    let e = json_of(send(body.clone(), body.len() + 1).await.unwrap(), 400).await;
    assert!(
        e["error"]
            .as_str()
            .unwrap()
            .contains("Inference-Header-Content-Length"),
        "{e}"
    );
    s.stop().await;
}

/// An 8x8 digit (values in [0, 1]) upscaled to 32x32 with the service's bilinear resize, as a
/// raw image object.
fn digit32(d: &[f32; 64]) -> Value {
    let img = fovea::kernels::Image::from_vec(8, 8, 1, d.to_vec()).unwrap();
    let big = fovea::kernels::warp::resize(
        &img,
        32,
        32,
        fovea::kernels::warp::Interpolation::Bilinear,
        fovea::kernels::Stop::never(),
    )
    .unwrap();
    raw(32, 32, 1, big.data())
}

#[tokio::test]
async fn v1_infer_classifies_and_denoises() {
    let s = server().await;
    let (x, y) = heldout();
    let mut right = 0;
    for i in 0..20 {
        let a = json_of(
            s.post(
                "/v1/infer/digits",
                &json!({"image": digit32(&x[i]), "k": 3}),
            )
            .await,
            200,
        )
        .await;
        let top = a["top"].as_array().unwrap();
        assert_eq!(top.len(), 3);
        assert!(top[0]["score"].as_f64() >= top[1]["score"].as_f64());
        right +=
            usize::from(top[0]["label"].as_str().and_then(|l| l.parse::<u8>().ok()) == Some(y[i]));
    }
    println!("{right}/20 upscaled held-out digits right over /v1/infer/digits");
    assert!(right >= 19);
    // Default k is 5.
    let a = json_of(
        s.post("/v1/infer/digits", &json!({"image": digit32(&x[0])}))
            .await,
        200,
    )
    .await;
    assert_eq!(a["top"].as_array().unwrap().len(), 5);
    assert_eq!(a["model"], "digits");
    // 404 for an unknown model, 422 for k out of range or on an image model.
    let p = problem(
        s.post("/v1/infer/nope", &json!({"image": digit32(&x[0])}))
            .await,
        404,
    )
    .await;
    assert!(p["detail"].as_str().unwrap().contains("nope"));
    let p = problem(
        s.post(
            "/v1/infer/digits",
            &json!({"image": digit32(&x[0]), "k": 0}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["k"]);
    let img = raw(16, 16, 1, &[0.5; 256]);
    let p = problem(
        s.post("/v1/infer/denoise", &json!({"image": img, "k": 2}))
            .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["k"]);
    // A model without metadata is a 404 pointing to /v2.
    let p = problem(s.post("/v1/infer/types", &json!({"image": img})).await, 404).await;
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("/v2/models/types/infer")
    );
    // Image-to-image: a flat gray image stays (nearly) flat.
    let a = json_of(
        s.post(
            "/v1/infer/denoise",
            &json!({"image": img, "encoding": "raw"}),
        )
        .await,
        200,
    )
    .await;
    let (w, h, c, v) = decode_output(&a["image"]);
    assert_eq!((w, h, c), (16, 16, 1));
    let worst = v.iter().map(|s| (s - 0.5).abs()).fold(0f32, f32::max);
    println!("denoise on a flat 0.5 image: max deviation {worst}");
    assert!(worst < 0.05);
    s.stop().await;
}

#[tokio::test]
async fn restore_denoise_cnn_removes_noise() {
    let s = server().await;
    // A smooth ramp plus noise of sigma 0.1 (fixed seed).
    let (w, h) = (64, 48);
    let clean: Vec<f32> = (0..w * h)
        .map(|i| 0.2 + 0.6 * ((i % w) as f32 / w as f32) * ((i / w) as f32 / h as f32))
        .collect();
    let noise = gaussian_noise(w * h, 0.1, 3);
    let noisy: Vec<f32> = clean.iter().zip(&noise).map(|(a, b)| a + b).collect();
    let psnr = |v: &[f32]| {
        let mse: f64 = v
            .iter()
            .zip(&clean)
            .map(|(a, b)| f64::from(a - b).powi(2))
            .sum::<f64>()
            / v.len() as f64;
        10.0 * (1.0 / mse).log10()
    };
    let a = json_of(
        s.post(
            "/v1/restore/denoise",
            &json!({"image": raw(w, h, 1, &noisy), "method": "cnn", "encoding": "raw"}),
        )
        .await,
        200,
    )
    .await;
    let (_, _, _, out) = decode_output(&a["image"]);
    let (before, after) = (psnr(&noisy), psnr(&out));
    println!("cnn denoise on a ramp, sigma 0.1: PSNR {before:.2} -> {after:.2} dB");
    assert!(after > before + 6.0);
    // What is served is the self-ensemble models/denoise.json declares (the 4 rotations),
    // the same on /v1/infer/denoise; not the model alone.
    let model = fovea::infer::Registry::builtin()
        .get("denoise")
        .unwrap()
        .clone();
    let n = model.meta().unwrap().self_ensemble;
    assert_eq!(n, 4);
    let input = fovea::infer::HostTensor {
        shape: vec![1, 1, h, w],
        data: fovea::infer::TensorData::Fp32(noisy.clone()),
    };
    let run = |x| -> Result<_, fovea::infer::InferError> {
        Ok(model
            .run(&model.check_inputs(vec![("input".into(), x)])?)?
            .swap_remove(0))
    };
    let samples = |t: fovea::infer::HostTensor| match t.data {
        fovea::infer::TensorData::Fp32(v) => v,
        _ => panic!("not FP32"),
    };
    let alone = samples(run(input.clone()).unwrap());
    let want = samples(fovea::infer::image::self_ensemble(&input, n, run, |e| e).unwrap());
    let close = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x.clamp(0.0, 1.0) - y.clamp(0.0, 1.0)).abs())
            .fold(0f32, f32::max)
    };
    assert!(close(&out, &want) < 1e-5, "{}", close(&out, &want));
    assert!(close(&out, &alone) > 1e-3, "{}", close(&out, &alone));
    println!("alone: PSNR {:.2} dB", psnr(&alone));
    let a = json_of(
        s.post(
            "/v1/infer/denoise",
            &json!({"image": raw(w, h, 1, &noisy), "encoding": "raw"}),
        )
        .await,
        200,
    )
    .await;
    let (_, _, _, inferred) = decode_output(&a["image"]);
    assert!(close(&inferred, &want) < 1e-5);
    // RGB: each channel alone.
    let rgb: Vec<f32> = noisy.iter().flat_map(|v| [*v, *v, *v]).collect();
    let a = json_of(
        s.post(
            "/v1/restore/denoise",
            &json!({"image": raw(w, h, 3, &rgb), "method": "cnn", "encoding": "raw"}),
        )
        .await,
        200,
    )
    .await;
    let (_, _, c, out3) = decode_output(&a["image"]);
    assert_eq!(c, 3);
    for (i, v) in out.iter().enumerate() {
        assert!((out3[3 * i] - v).abs() < 1e-5);
    }
    // The blind method takes no sigma.
    let p = problem(
        s.post(
            "/v1/restore/denoise",
            &json!({"image": raw(w, h, 1, &noisy), "method": "cnn", "sigma": 0.1}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["sigma"]);
    s.stop().await;
}
