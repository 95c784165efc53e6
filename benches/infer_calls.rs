//! Per-call time of the inference engine (`Model::check_inputs` + `Model::run`: input check,
//! run, output copy) on the built-in models.
//!
//! Two modes. `cargo bench --bench infer_calls`: criterion groups for `digits` at batch 1, 8
//! and 32 (`[BATCH, 1, 8, 8]`, the first held-out digits of `tests/data/digits`) and `denoise`
//! on one 64x64 ramp. With `FOVEA_INFER_CALLS=serve` it is instead the tract side of
//! `bench/infer_percall.py` (which interleaves it with onnxruntime on the same model and
//! inputs): it reads lines `MODEL BATCH CALLS` on stdin and answers each with `median_us
//! min_us` over `CALLS` calls after one warm-up call (`denoise` takes `BATCH` 64x64 ramps).
//! Needs in Cargo.toml: `[[bench]] name = "infer_calls" harness = false`.
use std::io::BufRead;
use std::time::Instant;

use criterion::{BenchmarkId, Criterion};
use fovea::infer::{HostTensor, Model, Registry, TensorData};

fn digits() -> Vec<f32> {
    let bytes = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/digits/heldout_8x8_f32le.bin"
    ))
    .expect("tests/data/digits/heldout_8x8_f32le.bin");
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

/// The input for `model` at `batch`: held-out digits, or 64x64 ramps (value x / 64 at column x).
fn input(model: &str, batch: usize, digits: &[f32]) -> HostTensor {
    if model == "digits" {
        HostTensor {
            shape: vec![batch, 1, 8, 8],
            data: TensorData::Fp32(digits[..batch * 64].to_vec()),
        }
    } else {
        let one: Vec<f32> = (0..64 * 64).map(|i| (i % 64) as f32 / 64.0).collect();
        HostTensor {
            shape: vec![batch, 1, 64, 64],
            data: TensorData::Fp32(one.repeat(batch)),
        }
    }
}

/// One call as a server request makes it: check the inputs, run, keep the outputs.
fn call(model: &Model, input: &HostTensor) {
    let spec = model.inputs()[0].name.clone();
    let checked = model
        .check_inputs(vec![(spec, input.clone())])
        .expect("inputs");
    std::hint::black_box(model.run(&checked).expect("run"));
}

fn serve(registry: &Registry, digits: &[f32]) {
    for line in std::io::stdin().lock().lines() {
        let line = line.expect("stdin");
        let f: Vec<&str> = line.split_whitespace().collect();
        let parsed = match f.as_slice() {
            [m, b, c] => b
                .parse::<usize>()
                .ok()
                .zip(c.parse::<usize>().ok())
                .map(|bc| (*m, bc)),
            _ => None,
        };
        let Some((name, (batch, calls))) = parsed.filter(|(_, (b, c))| *b >= 1 && *c >= 1) else {
            println!("error: want MODEL BATCH CALLS");
            continue;
        };
        let Some(model) = registry.get(name) else {
            println!("error: no model {name}");
            continue;
        };
        let x = input(name, batch, digits);
        let mut times = Vec::with_capacity(calls);
        for i in 0..=calls {
            let t = Instant::now();
            call(model, &x);
            if i > 0 {
                times.push(t.elapsed().as_secs_f64() * 1e6);
            }
        }
        times.sort_by(f64::total_cmp);
        println!("{:.3} {:.3}", times[times.len() / 2], times[0]);
        let spec = model.inputs()[0].name.clone();
        let checked = model.check_inputs(vec![(spec, x.clone())]).expect("inputs");
        let (_, kind) = model.run_with_plan(&checked).expect("run");
        eprintln!(
            "{name} batch {batch}: last call's plan {kind:?}, {} concrete plans cached, {} built",
            model.plans_cached(),
            model.plans_built()
        );
    }
}

fn main() {
    let registry = Registry::builtin();
    let digits = digits();
    if std::env::var("FOVEA_INFER_CALLS").as_deref() == Ok("serve") {
        return serve(&registry, &digits);
    }
    let mut c = Criterion::default().configure_from_args();
    let mut g = c.benchmark_group("infer_call");
    let model = registry.get("digits").expect("built-in digits");
    for batch in [1usize, 8, 32] {
        let x = input("digits", batch, &digits);
        g.bench_with_input(BenchmarkId::new("digits", batch), &x, |b, x| {
            b.iter(|| call(model, x))
        });
    }
    let model = registry.get("denoise").expect("built-in denoise");
    let x = input("denoise", 1, &digits);
    g.bench_with_input(BenchmarkId::new("denoise_64x64", 1), &x, |b, x| {
        b.iter(|| call(model, x))
    });
    g.finish();
    c.final_summary();
}
