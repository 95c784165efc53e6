//! The engine against onnxruntime (bench/onnx_check.py's model and expected outputs,
//! tests/data/onnx), its checks of inputs, and the binary tensor layout. Then: the committed
//! built-in models load and meet their recorded metrics (models/*.metrics.json,
//! made by `python3 training/train.py <name>`):
//! - `digits` on the 360 held-out digits of scikit-learn's `load_digits` (index % 5 == 0,
//!   tests/data/digits): accuracy >= 98.6% (issue 11; SVC's figure on the split), and >= 97%
//!   on the same digits upscaled to 32x32 (bilinear) and brought back by the model's
//!   preprocessing (area resize).
//! - `denoise` at sigma 0.1 on 128x128 crops of two held-out photos (tests/data/denoise): tract
//!   gives onnxruntime's recorded PSNR for the model alone and for the self-ensemble its
//!   metadata declares (the 4 rotations, what `/v1` serves), the latter at least 1 dB above
//!   scikit-image's wavelet BayesShrink on each crop (the committed peer figure). On the five
//!   whole held-out photos the recorded margins (models/denoise.metrics.json) are +1.11 to
//!   +2.96 dB served (issue 11's "+1 dB on each" holds), +0.94 to +2.75 dB for the model alone.

use std::path::Path;

use fovea::infer::image::self_ensemble;
use fovea::infer::{
    ColorRule, DataType, HostTensor, InferError, Model, ModelKind, ModelMeta, Preprocessing,
    Registry, ResizeRule, TensorData,
};
use fovea::kernels::warp::{Interpolation, resize};
use fovea::kernels::{Image, Stop};
use serde_json::Value;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn f32s(path: &Path) -> Vec<f32> {
    std::fs::read(path)
        .unwrap()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn argmax(row: &[f32]) -> usize {
    (0..row.len())
        .max_by(|a, b| row[*a].total_cmp(&row[*b]))
        .unwrap()
}

fn accuracy(model: &fovea::infer::Model, batch: Vec<f32>, labels: &[u8]) -> f64 {
    let n = labels.len();
    let input = HostTensor {
        shape: vec![n, 1, 8, 8],
        data: TensorData::Fp32(batch),
    };
    let ins = model.check_inputs(vec![("input".into(), input)]).unwrap();
    let out = model.run(&ins).unwrap();
    let TensorData::Fp32(p) = &out[0].data else {
        panic!("not FP32")
    };
    let right = p
        .chunks_exact(10)
        .zip(labels)
        .filter(|(row, y)| argmax(row) == **y as usize)
        .count();
    right as f64 / n as f64
}

#[test]
fn digits_meets_its_recorded_accuracy_on_the_held_out_split() {
    let r = Registry::builtin();
    let model = r.get("digits").unwrap();
    let dir = root().join("tests/data/digits");
    let x = f32s(&dir.join("heldout_8x8_f32le.bin"));
    let y = std::fs::read(dir.join("heldout_labels_u8.bin")).unwrap();
    assert_eq!(y.len(), 360);
    let metrics = json(&root().join("models/digits.metrics.json"));
    let acc = accuracy(model, x.clone(), &y);
    // Upscaled: bilinear 8 -> 32, then the model's own preprocessing (area 32 -> 8).
    let pre = &model.meta().unwrap().preprocessing;
    let mut up = Vec::with_capacity(x.len());
    for d in x.chunks_exact(64) {
        let img = Image::from_vec(8, 8, 1, d.to_vec()).unwrap();
        let big = resize(&img, 32, 32, Interpolation::Bilinear, Stop::never()).unwrap();
        let t = fovea::infer::image::to_tensor(&big, pre, Stop::never()).unwrap();
        let TensorData::Fp32(v) = t.data else {
            panic!()
        };
        up.extend(v);
    }
    let acc32 = accuracy(model, up, &y);
    println!(
        "digits held-out accuracy {acc:.4} (recorded {}), upscaled 32x32 {acc32:.4} (recorded {})",
        metrics["accuracy"], metrics["accuracy_upscaled_32"]
    );
    // One digit of slack against the recording: tract and numpy may round a tie differently.
    let slack = 1.0 / 360.0 + 1e-9;
    assert!(acc >= metrics["accuracy"].as_f64().unwrap() - slack);
    assert!(acc32 >= metrics["accuracy_upscaled_32"].as_f64().unwrap() - slack);
    assert!(acc >= 0.986, "{acc}");
    assert!(acc32 >= 0.97, "{acc32}");
}

fn psnr(a: &[f32], b: &[f32]) -> f64 {
    let mse = a
        .iter()
        .zip(b)
        .map(|(x, y)| f64::from(x - y).powi(2))
        .sum::<f64>()
        / a.len() as f64;
    10.0 * (1.0 / mse).log10()
}

#[test]
fn denoise_meets_its_recorded_figures_on_held_out_crops() {
    let r = Registry::builtin();
    let model = r.get("denoise").unwrap();
    let dir = root().join("tests/data/denoise");
    let figures = json(&dir.join("figures.json"));
    let n = model.meta().unwrap().self_ensemble;
    assert_eq!(figures["self_ensemble"].as_u64(), Some(n as u64));
    let crops = figures["crops"].as_array().unwrap();
    assert!(crops.len() >= 2);
    for c in crops {
        let name = c["name"].as_str().unwrap();
        let (w, h) = (
            c["width"].as_u64().unwrap() as usize,
            c["height"].as_u64().unwrap() as usize,
        );
        let clean = f32s(&dir.join(format!("{name}_clean_f32le.bin")));
        let noisy = f32s(&dir.join(format!("{name}_noisy_f32le.bin")));
        let input = HostTensor {
            shape: vec![1, 1, h, w],
            data: TensorData::Fp32(noisy.clone()),
        };
        let run = |x: HostTensor| -> Result<HostTensor, InferError> {
            let ins = model.check_inputs(vec![("input".into(), x)])?;
            Ok(model.run(&ins)?.swap_remove(0))
        };
        // The model alone (as /v2 runs it), and the self-ensemble the metadata declares (as
        // /v1/infer/denoise and /v1/restore/denoise `method: cnn` serve it).
        let alone = run(input.clone()).unwrap();
        let served = self_ensemble(&input, n, run, |e| e).unwrap();
        let (TensorData::Fp32(a), TensorData::Fp32(v)) = (&alone.data, &served.data) else {
            panic!()
        };
        let (ours_alone, ours) = (psnr(a, &clean), psnr(v, &clean));
        let bayes = c["bayes_shrink_psnr"].as_f64().unwrap();
        let recorded_alone = c["cnn_psnr"].as_f64().unwrap();
        let recorded = c["cnn_ensemble_psnr"].as_f64().unwrap();
        println!(
            "{name}: noisy {:.2} dB, cnn x{n} {ours:.2} dB (onnxruntime {recorded:.2}), alone {ours_alone:.2} dB \
             (onnxruntime {recorded_alone:.2}), BayesShrink {bayes:.2} dB",
            psnr(&noisy, &clean)
        );
        assert!(
            (ours_alone - recorded_alone).abs() < 0.02,
            "{ours_alone} vs {recorded_alone}"
        );
        assert!((ours - recorded).abs() < 0.02, "{ours} vs {recorded}");
        assert!(ours >= bayes + 1.0, "{name}: {ours:.2} < {bayes:.2} + 1");
    }
}

/// A metadata file's `self_ensemble` must be 1, 2, 4 or 8, and only on a fully convolutional
/// image model.
#[test]
fn self_ensemble_metadata_is_checked() {
    let bytes = std::fs::read(root().join("models/denoise.onnx")).unwrap();
    let meta = |n: usize, kind: ModelKind, width: Option<usize>| ModelMeta {
        kind,
        description: String::new(),
        input: None,
        output: None,
        preprocessing: Preprocessing {
            width,
            height: width,
            resize: ResizeRule::Area,
            color: ColorRule::Gray,
            scale: 1.0,
            mean: vec![],
            std: vec![],
        },
        labels: vec![],
        self_ensemble: n,
    };
    for n in [1, 2, 4, 8] {
        Model::from_onnx("d", &bytes, Some(meta(n, ModelKind::Image, None))).unwrap();
    }
    for (n, kind, width) in [
        (3, ModelKind::Image, None),
        (0, ModelKind::Image, None),
        (16, ModelKind::Image, None),
        (4, ModelKind::Classification, None),
        (4, ModelKind::Image, Some(32)),
    ] {
        let e = Model::from_onnx("d", &bytes, Some(meta(n, kind, width))).unwrap_err();
        assert!(e.to_string().contains("self_ensemble"), "{e}");
    }
}

fn f32s_of(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

fn check_model() -> Model {
    Model::from_onnx("check", include_bytes!("data/onnx/check.onnx"), None).unwrap()
}

/// bench/onnx_check.py's model (conv with padding, batch-norm, ReLU, dilated conv, max-pool,
/// flatten, Gemm, softmax) on a batch of 2: tract within 1e-4 of onnxruntime.
#[test]
fn matches_onnxruntime_on_the_reference_model() {
    let m = check_model();
    assert_eq!(m.inputs()[0].shape, vec![-1, 3, 12, 12]);
    assert_eq!(m.outputs()[0].name, "probabilities");
    let x = f32s_of(include_bytes!("data/onnx/input_f32le.bin"));
    let want = f32s_of(include_bytes!("data/onnx/expected_f32le.bin"));
    let input = HostTensor {
        shape: vec![2, 3, 12, 12],
        data: TensorData::Fp32(x.clone()),
    };
    let ins = m.check_inputs(vec![("input".into(), input)]).unwrap();
    let out = m.run(&ins).unwrap();
    assert_eq!(out[0].shape, vec![2, 10]);
    let TensorData::Fp32(got) = &out[0].data else {
        panic!("not FP32")
    };
    let worst = got
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    println!("max |tract - onnxruntime| = {worst:e}");
    assert!(worst <= 1e-4, "{worst}");
    // The same plan runs batch 1: the second sample alone gives its row of the batch.
    let one = HostTensor {
        shape: vec![1, 3, 12, 12],
        data: TensorData::Fp32(x[432..].to_vec()),
    };
    let out1 = m.run(&[one]).unwrap();
    let TensorData::Fp32(row) = &out1[0].data else {
        panic!()
    };
    for (a, b) in row.iter().zip(&want[10..]) {
        assert!((a - b).abs() <= 1e-4);
    }
}

/// The plan cache: a shape seen once runs the symbolic plan, the second time a plan made for
/// that shape (the same answers), at most PLAN_CACHE shapes kept.
#[test]
fn concrete_plans_answer_as_the_symbolic_plan_and_stay_bounded() {
    use fovea::infer::{PLAN_CACHE, PlanKind};
    let m = check_model();
    let x = f32s_of(include_bytes!("data/onnx/input_f32le.bin"));
    let want = f32s_of(include_bytes!("data/onnx/expected_f32le.bin"));
    let batch = |n: usize| HostTensor {
        shape: vec![n, 3, 12, 12],
        data: TensorData::Fp32(x.iter().cycle().take(n * 432).copied().collect()),
    };
    let mut kinds = Vec::new();
    let mut answers = Vec::new();
    for _ in 0..3 {
        let (out, kind) = m.run_with_plan(&[batch(2)]).unwrap();
        kinds.push(kind);
        let TensorData::Fp32(v) = &out[0].data else {
            panic!()
        };
        answers.push(v.clone());
    }
    assert_eq!(
        kinds,
        [PlanKind::Symbolic, PlanKind::Concrete, PlanKind::Concrete]
    );
    assert_eq!(m.plans_built(), 1);
    for a in &answers {
        let worst = a
            .iter()
            .zip(&want)
            .map(|(p, q)| (p - q).abs())
            .fold(0f32, f32::max);
        assert!(worst <= 1e-4, "{worst}");
        let drift = a
            .iter()
            .zip(&answers[0])
            .map(|(p, q)| (p - q).abs())
            .fold(0f32, f32::max);
        assert!(drift <= 1e-6, "concrete vs symbolic plan: {drift}");
    }
    // More shapes than the cache holds: each is built on its second run, the oldest dropped.
    for n in 1..=PLAN_CACHE + 2 {
        m.run(&[batch(n)]).unwrap();
        let (out, kind) = m.run_with_plan(&[batch(n)]).unwrap();
        assert_eq!(kind, PlanKind::Concrete, "batch {n}");
        assert_eq!(out[0].shape, vec![n, 10]);
        assert_rows_match(&out[0], &want, n);
        assert!(m.plans_cached() <= PLAN_CACHE);
    }
    assert_eq!(m.plans_cached(), PLAN_CACHE);
    // Batch 2's plan, built before the loop, was still cached when the loop reached it.
    assert_eq!(m.plans_built(), PLAN_CACHE + 2);
}

/// Rows of a batch made by cycling the two reference samples: row i is sample i % 2's
/// onnxruntime answer (within 1e-4).
fn assert_rows_match(out: &HostTensor, want: &[f32], n: usize) {
    let TensorData::Fp32(v) = &out.data else {
        panic!("not FP32")
    };
    assert_eq!(v.len(), n * 10);
    for (i, row) in v.chunks_exact(10).enumerate() {
        let w = &want[(i % 2) * 10..(i % 2) * 10 + 10];
        let worst = row
            .iter()
            .zip(w)
            .map(|(p, q)| (p - q).abs())
            .fold(0f32, f32::max);
        assert!(worst <= 1e-4, "batch {n} row {i}: {worst}");
    }
}

/// Concurrent callers on one model with batch sizes 1 to 12 (more distinct shapes than the
/// cache holds, so plans are built, used and dropped while others run): every answer is the
/// reference's, and the cache stays bounded.
#[test]
fn concurrent_callers_with_mixed_batches_get_the_reference_answers() {
    use fovea::infer::PLAN_CACHE;
    let m = std::sync::Arc::new(check_model());
    let x = f32s_of(include_bytes!("data/onnx/input_f32le.bin"));
    let want = f32s_of(include_bytes!("data/onnx/expected_f32le.bin"));
    let threads: Vec<_> = (0..4)
        .map(|t| {
            let (m, x, want) = (m.clone(), x.clone(), want.clone());
            std::thread::spawn(move || {
                for k in 0..30 {
                    let n = 1 + (t * 7 + k * 5) % 12;
                    let input = HostTensor {
                        shape: vec![n, 3, 12, 12],
                        data: TensorData::Fp32(x.iter().cycle().take(n * 432).copied().collect()),
                    };
                    let ins = m.check_inputs(vec![("input".into(), input)]).unwrap();
                    let out = m.run(&ins).unwrap();
                    assert_eq!(out[0].shape, vec![n, 10]);
                    assert_rows_match(&out[0], &want, n);
                    assert!(m.plans_cached() <= PLAN_CACHE);
                }
            })
        })
        .collect();
    for t in threads {
        t.join().unwrap();
    }
    assert!(m.plans_built() >= PLAN_CACHE, "{}", m.plans_built());
    assert!(m.plans_cached() <= PLAN_CACHE);
}

/// A model whose image size is free too (the built-in denoiser, symbolic batch, height and
/// width): the plan made for one size answers as the symbolic plan, and other sizes still run.
#[test]
fn concrete_plans_of_a_fully_convolutional_model_keep_its_answers() {
    use fovea::infer::PlanKind;
    let m = Model::from_onnx(
        "denoise",
        &std::fs::read(root().join("models/denoise.onnx")).unwrap(),
        None,
    )
    .unwrap();
    let img = |w: usize, h: usize| HostTensor {
        shape: vec![1, 1, h, w],
        data: TensorData::Fp32(
            (0..w * h)
                .map(|i| ((i % w) as f32 * 0.37 + (i / w) as f32 * 0.11).sin() * 0.5 + 0.5)
                .collect(),
        ),
    };
    let (a, ka) = m.run_with_plan(&[img(23, 17)]).unwrap();
    let (b, kb) = m.run_with_plan(&[img(23, 17)]).unwrap();
    assert_eq!((ka, kb), (PlanKind::Symbolic, PlanKind::Concrete));
    assert_eq!(b[0].shape, vec![1, 1, 17, 23]);
    let (TensorData::Fp32(a), TensorData::Fp32(b)) = (&a[0].data, &b[0].data) else {
        panic!("not FP32")
    };
    let worst = a
        .iter()
        .zip(b)
        .map(|(p, q)| (p - q).abs())
        .fold(0f32, f32::max);
    assert!(worst <= 1e-5, "concrete vs symbolic plan: {worst}");
    let (c, kc) = m.run_with_plan(&[img(40, 9)]).unwrap();
    assert_eq!(
        (kc, c[0].shape.clone()),
        (PlanKind::Symbolic, vec![1, 1, 9, 40])
    );
}

#[test]
fn mismatches_name_what_was_expected_and_received() {
    let m = check_model();
    let t = |shape: Vec<usize>, data: TensorData| HostTensor { shape, data };
    let e = m
        .check_inputs(vec![(
            "input".into(),
            t(vec![2, 3, 12, 11], TensorData::Fp32(vec![0.0; 792])),
        )])
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "input \"input\": expected shape [-1, 3, 12, 12], received [2, 3, 12, 11]"
    );
    let e = m
        .check_inputs(vec![(
            "input".into(),
            t(vec![1, 3, 12, 12], TensorData::Int64(vec![0; 432])),
        )])
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "input \"input\": expected datatype FP32, received INT64"
    );
    assert!(matches!(
        m.check_inputs(vec![("x".into(), t(vec![1], TensorData::Fp32(vec![0.0])))]),
        Err(InferError::UnknownInput { .. })
    ));
    assert!(matches!(
        m.check_inputs(vec![]),
        Err(InferError::MissingInput(_))
    ));
    // Data that does not fill the shape.
    assert!(matches!(
        m.check_inputs(vec![(
            "input".into(),
            t(vec![1, 3, 12, 12], TensorData::Fp32(vec![0.0; 5]))
        )]),
        Err(InferError::Shape { .. })
    ));
    // A zero batch.
    assert!(matches!(
        m.check_inputs(vec![(
            "input".into(),
            t(vec![0, 3, 12, 12], TensorData::Fp32(vec![]))
        )]),
        Err(InferError::Shape { .. })
    ));
    assert!(matches!(
        Model::from_onnx("bad", b"not a model", None),
        Err(InferError::Load(_))
    ));
}

#[test]
fn binary_layout_round_trips() {
    for d in [
        TensorData::Fp32(vec![1.5, -2.0]),
        TensorData::Int64(vec![-3, 1 << 40]),
        TensorData::Uint8(vec![0, 255]),
        TensorData::Bool(vec![true, false]),
        TensorData::Int32(vec![-7]),
        TensorData::Fp64(vec![0.25]),
        TensorData::Int8(vec![-128]),
    ] {
        let b = d.to_le_bytes();
        assert_eq!(b.len(), d.len() * d.datatype().size());
        assert_eq!(TensorData::from_le_bytes(d.datatype(), &b), Some(d));
    }
    assert_eq!(TensorData::from_le_bytes(DataType::Fp32, &[0; 5]), None);
    assert_eq!(TensorData::from_le_bytes(DataType::Bool, &[2]), None);
}

#[test]
fn builtins_load_with_their_declared_tensors() {
    let r = Registry::builtin();
    let d = r.get("digits").unwrap();
    assert_eq!(d.inputs()[0].shape, vec![-1, 1, 8, 8]);
    assert_eq!(d.outputs()[0].shape, vec![-1, 10]);
    let n = r.get("denoise").unwrap();
    assert_eq!(n.inputs()[0].shape, vec![-1, 1, -1, -1]);
    assert_eq!(n.meta().unwrap().kind, ModelKind::Image);
}

#[test]
fn preprocessing_round_trips_and_averages_areas() {
    let p = Preprocessing {
        width: Some(2),
        height: Some(1),
        resize: ResizeRule::Area,
        color: ColorRule::Gray,
        scale: 255.0,
        mean: vec![10.0],
        std: vec![2.0],
    };
    // RGB 4x2 -> gray (mean of R, G, B) -> area 2x1 -> (x * 255 - 10) / 2.
    let img = Image::from_fn(4, 2, 3, |x, _, c| if x < 2 { 0.2 * c as f32 } else { 0.6 });
    let flag = std::sync::atomic::AtomicBool::new(false);
    let t = fovea::infer::image::to_tensor(&img, &p, Stop::new(&flag)).unwrap();
    assert_eq!(t.shape, vec![1, 1, 1, 2]);
    let TensorData::Fp32(v) = &t.data else {
        panic!()
    };
    let want = [(0.2 * 255.0 - 10.0) / 2.0, (0.6 * 255.0 - 10.0) / 2.0];
    for (a, b) in v.iter().zip(want) {
        assert!((a - b).abs() < 1e-3, "{a} {b}");
    }
    let back = fovea::infer::image::from_tensor(&t, &p).unwrap();
    assert!((back.get(0, 0, 0) - 0.2).abs() < 1e-5 && (back.get(1, 0, 0) - 0.6).abs() < 1e-5);
}
