//! Criterion benches of normal integration on 512x512: conjugate gradients (`cg`, the route's
//! default) beside Frankot-Chellappa on the same gradients (a sphere of radius 240 in its mask,
//! normals with noise of sigma 0.01). Ratio in `bench/README.md`.
//! Needs in Cargo.toml: `[[bench]] name = "shading" harness = false`.

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use fovea::kernels::shading::{
    IntegrateParams, frankot_chellappa, gradients_from_normals, integrate_cg,
};
use fovea::kernels::{Image, Stop};

fn input() -> (Image, Vec<bool>) {
    let (w, r) = (512usize, 240.0f64);
    let c = (w as f64 - 1.0) / 2.0;
    let mut rng = common::Lcg::new(7);
    let mut mask = vec![false; w * w];
    let normals = Image::from_fn(w, w, 3, |x, y, k| {
        let (dx, dy) = (x as f64 - c, y as f64 - c);
        let d2 = (dx * dx + dy * dy) / (r * r);
        if d2 >= 1.0 {
            return f32::NAN;
        }
        mask[y * w + x] = true;
        let n = [dx / r, -dy / r, (1.0 - d2).sqrt()][k];
        (n + 0.01 * (f64::from(rng.next_f32()) - 0.5) * 3.46) as f32
    });
    (normals, mask)
}

fn benches(c: &mut Criterion) {
    let (normals, mask) = input();
    let g = gradients_from_normals(&normals, Some(&mask)).unwrap();
    let params = IntegrateParams::default();
    let run = integrate_cg(&g, &params, Stop::never()).unwrap();
    println!(
        "cg on 512x512: {} iterations, relative residual {:.1e}",
        run.iterations, run.residual
    );
    let mut group = c.benchmark_group("shading_integrate_512");
    group.sample_size(10);
    group.bench_function("frankot_chellappa", |b| {
        b.iter(|| frankot_chellappa(&g, Stop::never()).unwrap())
    });
    group.bench_function("cg", |b| {
        b.iter(|| integrate_cg(&g, &params, Stop::never()).unwrap())
    });
    group.finish();
}

criterion_group!(shading, benches);
criterion_main!(shading);
