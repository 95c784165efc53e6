//! Per-call time of the inference engine, for `bench/infer_percall.py` (which interleaves it
//! with onnxruntime on the same model and inputs).
//!
//! Reads lines `MODEL BATCH CALLS` on stdin; for each, runs `Model::run` on the first `BATCH`
//! held-out digits (`tests/data/digits/heldout_8x8_f32le.bin`, shape `[BATCH, 1, 8, 8]`) or, for
//! `denoise`, on `BATCH` copies of a 64x64 ramp, `CALLS` times after one warm-up call, and
//! answers `median_us min_us` (wall time of each call: input check, run, output copy).
//!
//! `cargo run --release --example infer_calls < commands`
use std::io::BufRead;
use std::time::Instant;

use fovea::infer::{HostTensor, Registry, TensorData};

fn main() {
    let registry = Registry::builtin();
    let digits = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/digits/heldout_8x8_f32le.bin"
    ))
    .expect("tests/data/digits/heldout_8x8_f32le.bin");
    let digits: Vec<f32> = digits
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    for line in std::io::stdin().lock().lines() {
        let line = line.expect("stdin");
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() != 3 {
            println!("error: want MODEL BATCH CALLS");
            continue;
        }
        let (name, batch, calls): (&str, usize, usize) =
            (f[0], f[1].parse().unwrap(), f[2].parse().unwrap());
        let model = registry.get(name).expect("a built-in model");
        let input = if name == "digits" {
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
        };
        let spec = model.inputs()[0].name.clone();
        let mut times = Vec::with_capacity(calls);
        for i in 0..=calls {
            let t = Instant::now();
            let checked = model
                .check_inputs(vec![(spec.clone(), input.clone())])
                .expect("inputs");
            let out = model.run(&checked).expect("run");
            std::hint::black_box(out);
            if i > 0 {
                times.push(t.elapsed().as_secs_f64() * 1e6);
            }
        }
        times.sort_by(f64::total_cmp);
        println!("{:.3} {:.3}", times[times.len() / 2], times[0]);
    }
}
