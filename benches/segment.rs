//! Criterion benches of the segmentation kernels, on the inputs `bench/compare_segment.py`
//! writes to `bench/out/segment/` (it times scikit-image, OpenCV and PyMaxflow on the same
//! files and prints the ratios); without those files, on synthetic stand-ins of the same sizes.
//!
//! - `slic-<k>`: SLIC with `k` segments, compactness 10, of `photo640.png` (640 x 480 RGB);
//! - `components`: 8-connected components of `mask640.png` (non-zero is foreground);
//! - `maxflow-1mp`: Boykov-Kolmogorov max-flow of the 1000 x 1000 4-connected grid graph of
//!   `grid1000.bin` (little-endian `u32` width, height, then `i32` planes: source, sink, right,
//!   down capacities), graph building excluded; the flow is written to `maxflow_ours.txt`.
//!
//! Run: `cargo bench --bench segment [-- <name filter>]`.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use fovea::kernels::segment::maxflow::GraphBuilder;
use fovea::kernels::segment::{Connectivity, SlicParams, connected_components, slic};
use fovea::kernels::{Image, Stop};

fn dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("bench/out/segment")
}

fn photo() -> Image {
    match image::open(dir().join("photo640.png")) {
        Ok(i) => {
            let rgb = i.to_rgb8();
            let (w, h) = rgb.dimensions();
            let data = rgb
                .into_raw()
                .into_iter()
                .map(|v| f32::from(v) / 255.0)
                .collect();
            Image::from_vec(w as usize, h as usize, 3, data).unwrap()
        }
        Err(_) => Image::from_fn(640, 480, 3, |x, y, c| {
            (0.5 + 0.4 * ((x as f32 * 0.05 + c as f32).sin() * (y as f32 * 0.03).cos())).fract()
        }),
    }
}

fn mask() -> (usize, usize, Vec<u8>) {
    match image::open(dir().join("mask640.png")) {
        Ok(i) => {
            let g = i.to_luma8();
            let (w, h) = g.dimensions();
            (w as usize, h as usize, g.into_raw())
        }
        Err(_) => {
            let p = photo();
            let m = p
                .data()
                .chunks_exact(3)
                .map(|px| u8::from(px[0] > 0.5))
                .collect();
            (640, 480, m)
        }
    }
}

/// The 1-megapixel grid graph and its size.
fn grid() -> (GraphBuilder, usize) {
    let (w, h, planes) = match std::fs::read(dir().join("grid1000.bin")) {
        Ok(b) => {
            let u = |k: usize| u32::from_le_bytes(b[4 * k..4 * k + 4].try_into().unwrap()) as usize;
            let (w, h) = (u(0), u(1));
            let n = w * h;
            let plane = |p: usize| -> Vec<i32> {
                (0..n)
                    .map(|i| {
                        let k = 8 + 4 * (p * n + i);
                        i32::from_le_bytes(b[k..k + 4].try_into().unwrap())
                    })
                    .collect()
            };
            (w, h, [plane(0), plane(1), plane(2), plane(3)])
        }
        Err(_) => {
            let (w, h) = (1000, 1000);
            let mut s = 1u64;
            let mut r = move || {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s % 1000) as i32
            };
            let planes = [(); 4].map(|_| (0..w * h).map(|_| r()).collect::<Vec<i32>>());
            (w, h, planes)
        }
    };
    let n = w * h;
    let mut g = GraphBuilder::new(n, 2 * n);
    for (i, (&s, &t)) in planes[0].iter().zip(&planes[1]).enumerate() {
        g.add_tweights(i, s, t).unwrap();
    }
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            if x + 1 < w {
                g.add_edge(p, p + 1, planes[2][p], planes[2][p]).unwrap();
            }
            if y + 1 < h {
                g.add_edge(p, p + w, planes[3][p], planes[3][p]).unwrap();
            }
        }
    }
    (g, n)
}

fn benches(c: &mut Criterion) {
    let mut g = c.benchmark_group("segment");
    g.sample_size(10).measurement_time(Duration::from_secs(4));
    let img = photo();
    for k in [100, 400] {
        let p = SlicParams {
            segments: k,
            compactness: 10.0,
            ..Default::default()
        };
        g.bench_function(format!("slic-{k}"), |b| {
            b.iter(|| slic(black_box(&img), None, &p, Stop::never()).unwrap())
        });
    }
    let (w, h, m) = mask();
    g.bench_function("components", |b| {
        b.iter(|| {
            connected_components(black_box(&m), w, h, Connectivity::Eight, Stop::never()).unwrap()
        })
    });
    let (builder, _) = grid();
    let mut once = builder.clone().build();
    let flow = once.maxflow(Stop::never()).unwrap();
    let _ = std::fs::write(dir().join("maxflow_ours.txt"), format!("{flow}\n"));
    g.bench_function("maxflow-1mp", |b| {
        b.iter_batched(
            || builder.clone().build(),
            |mut graph| graph.maxflow(Stop::never()).unwrap(),
            BatchSize::LargeInput,
        )
    });
    g.finish();
}

criterion_group!(segment, benches);
criterion_main!(segment);
