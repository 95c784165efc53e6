//! Issue 15's synthetic acceptance: a rendered Lambertian sphere with varying albedo, six lights
//! and Gaussian noise of sigma 0.002. Mean normal error under 1 degree, mean albedo error under
//! 0.01, depth RMSE under 2 % of the radius with `cg`; Frankot-Chellappa's RMSE reported.

#![allow(clippy::needless_range_loop)] // pixel-indexed comparisons read clearer with indices

mod common;

use fovea::kernels::shading::{
    IntegrateMethod, IntegrateParams, PhotometricParams, integrate, photometric_stereo,
    render_lambertian,
};
use fovea::kernels::{Image, Stop};

fn unit(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.map(|c| c / n)
}

/// Standard normal samples from the shared seeded generator (Box-Muller).
fn gaussian(seed: u64) -> impl FnMut() -> f32 {
    let mut rng = common::Lcg::new(seed);
    move || {
        let u = (f64::from(rng.next_f32()) + 1e-9).min(1.0);
        let v = f64::from(rng.next_f32());
        ((-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()) as f32
    }
}

#[test]
fn noisy_sphere_normals_albedo_and_depth() {
    let (w, h, r) = (256usize, 256usize, 100.0f64);
    let (cx, cy) = (127.5, 127.5);
    let mut normals = Image::filled(w, h, 3, f32::NAN);
    let mut depth = vec![f64::NAN; w * h];
    let mut mask = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            let d2 = dx * dx + dy * dy;
            if d2 < r * r {
                let z = (r * r - d2).sqrt();
                let n = [dx / r, -dy / r, z / r];
                for c in 0..3 {
                    normals.set(x, y, c, n[c] as f32);
                }
                depth[y * w + x] = z;
                mask[y * w + x] = true;
            }
        }
    }
    // Albedo varying smoothly between 0.3 and 0.9.
    let albedo = Image::from_fn(w, h, 1, |x, y, _| {
        0.6 + 0.3 * ((x as f32) * 0.05).sin() * ((y as f32) * 0.035).cos()
    });
    // Six lights 35 to 45 degrees off the view axis, all around it.
    let lights: Vec<[f32; 3]> = (0..6)
        .map(|i| {
            let phi = std::f64::consts::PI / 3.0 * i as f64 + 0.3;
            let theta = (35.0 + 2.0 * i as f64).to_radians();
            unit([
                theta.sin() * phi.cos(),
                theta.sin() * phi.sin(),
                theta.cos(),
            ])
            .map(|c| c as f32)
        })
        .collect();
    let mut noise = gaussian(15);
    let images: Vec<Image> = lights
        .iter()
        .map(|l| {
            let mut img = render_lambertian(&normals, Some(&albedo), l.map(f64::from)).unwrap();
            img.data_mut()
                .iter_mut()
                .for_each(|v| *v += 0.002 * noise());
            img
        })
        .collect();
    let ps = photometric_stereo(
        &images,
        &lights,
        Some(&mask),
        &PhotometricParams::default(),
        Stop::never(),
    )
    .unwrap();
    let (mut nerr, mut aerr, mut n, mut invalid) = (0.0f64, 0.0f64, 0usize, 0usize);
    for p in 0..w * h {
        if !mask[p] {
            continue;
        }
        let got = &ps.normals.data()[3 * p..3 * p + 3];
        if !got[0].is_finite() {
            invalid += 1;
            continue;
        }
        let truth = &normals.data()[3 * p..3 * p + 3];
        let d: f64 = (0..3)
            .map(|i| f64::from(got[i]) * f64::from(truth[i]))
            .sum();
        nerr += d.clamp(-1.0, 1.0).acos().to_degrees();
        aerr += f64::from((ps.albedo.data()[p] - albedo.data()[p]).abs());
        n += 1;
    }
    let (nerr, aerr) = (nerr / n as f64, aerr / n as f64);
    let rmse = |method: IntegrateMethod| {
        let params = IntegrateParams {
            method,
            ..IntegrateParams::default()
        };
        let z = integrate(&ps.normals, Some(&mask), &params, Stop::never()).unwrap();
        let valid: Vec<usize> = (0..w * h)
            .filter(|&p| z.depth.data()[p].is_finite())
            .collect();
        let mean = valid.iter().map(|&p| depth[p]).sum::<f64>() / valid.len() as f64;
        let e = (valid
            .iter()
            .map(|&p| (f64::from(z.depth.data()[p]) - (depth[p] - mean)).powi(2))
            .sum::<f64>()
            / valid.len() as f64)
            .sqrt();
        (e, z.iterations)
    };
    let (cg, iterations) = rmse(IntegrateMethod::Cg);
    let (fc, _) = rmse(IntegrateMethod::FrankotChellappa);
    println!(
        "sphere r = {r}: mean normal error {nerr:.3} deg, mean albedo error {aerr:.4}, {invalid} invalid of {}; depth RMSE cg {cg:.3} px ({:.2} % of r, {iterations} iterations), frankot-chellappa {fc:.3} px ({:.2} % of r)",
        n + invalid,
        100.0 * cg / r,
        100.0 * fc / r
    );
    assert!(nerr < 1.0, "mean normal error {nerr:.3} deg");
    assert!(aerr < 0.01, "mean albedo error {aerr:.4}");
    assert!(cg < 0.02 * r, "cg depth RMSE {cg:.3} px");
}
