#![allow(clippy::needless_range_loop)] // pixel-indexed comparisons read clearer with indices
use super::integrate::{IntegrateMethod, integrate_dense_reference};
use super::photometric::photometric_stereo_reference;
use super::*;
use crate::kernels::testutil::{normal, uniform};
use crate::kernels::{Image, KernelError, Stop};

fn unit(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.map(|c| c / n)
}

fn six_lights() -> Vec<[f32; 3]> {
    [
        [0.3, 0.2, 1.0],
        [-0.4, 0.3, 1.0],
        [0.1, -0.5, 1.0],
        [0.5, -0.2, 0.9],
        [-0.3, -0.4, 1.0],
        [0.0, 0.6, 0.8],
    ]
    .iter()
    .map(|&l| unit(l).map(|c| c as f32))
    .collect()
}

/// A sphere of radius `r` centred in a `w x h` image: normals (NaN outside) and depth.
fn sphere(w: usize, h: usize, r: f64) -> (Image, Image) {
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let mut normals = Image::filled(w, h, 3, f32::NAN);
    let mut depth = Image::filled(w, h, 1, f32::NAN);
    for y in 0..h {
        for x in 0..w {
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            let d2 = dx * dx + dy * dy;
            if d2 < r * r {
                let z = (r * r - d2).sqrt();
                normals.set(x, y, 0, (dx / r) as f32);
                normals.set(x, y, 1, (-dy / r) as f32);
                normals.set(x, y, 2, (z / r) as f32);
                depth.set(x, y, 0, z as f32);
            }
        }
    }
    (normals, depth)
}

fn render_all(normals: &Image, albedo: &Image, lights: &[[f32; 3]]) -> Vec<Image> {
    lights
        .iter()
        .map(|l| render_lambertian(normals, Some(albedo), l.map(f64::from)).unwrap())
        .collect()
}

/// The angle between two vectors, `atan2(|a x b|, a . b)` in f64: exact near 0 and unaffected by
/// f32 unit vectors being 1 +- 6e-8 long (`acos` of their dot product has a floor near 0.02 deg).
fn angle_deg(a: &[f32], b: &[f32]) -> f64 {
    let [a0, a1, a2] = [0, 1, 2].map(|i| f64::from(a[i]));
    let [b0, b1, b2] = [0, 1, 2].map(|i| f64::from(b[i]));
    let cross = [a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0];
    let sin = (cross[0] * cross[0] + cross[1] * cross[1] + cross[2] * cross[2]).sqrt();
    sin.atan2(a0 * b0 + a1 * b1 + a2 * b2).to_degrees()
}

#[test]
fn recovers_random_normals_and_albedo_exactly_and_matches_the_reference() {
    let (w, h) = (23, 17);
    let mut u = uniform(3);
    // Normals within 40 degrees of the view axis: lit by all six lights.
    let normals = {
        let mut img = Image::zeros(w, h, 3);
        for p in 0..w * h {
            let n = unit([u() as f64 - 0.5, u() as f64 - 0.5, 1.6]);
            for c in 0..3 {
                img.data_mut()[3 * p + c] = n[c] as f32;
            }
        }
        img
    };
    let albedo = Image::from_fn(w, h, 1, |_, _, _| 0.2 + 0.7 * u());
    let lights = six_lights();
    let images = render_all(&normals, &albedo, &lights);
    let params = PhotometricParams {
        shadow: 0.0,
        saturation: 10.0,
        outlier: 0.0,
        robust_scale: 0.0,
    };
    let ps = photometric_stereo(&images, &lights, None, &params, Stop::never()).unwrap();
    let (rn, ra) = photometric_stereo_reference(&images, &lights, &params);
    for p in 0..w * h {
        let got = &ps.normals.data()[3 * p..3 * p + 3];
        assert!(angle_deg(got, &normals.data()[3 * p..3 * p + 3]) < 0.05);
        assert!((ps.albedo.data()[p] - albedo.data()[p]).abs() < 1e-5);
        let r = rn[p].map(|c| c as f32);
        assert!(angle_deg(got, &r) < 0.05);
        assert!((f64::from(ps.albedo.data()[p]) - ra[p]).abs() < 1e-5);
    }
    assert!(ps.valid.iter().all(|&v| v));
}

#[test]
fn shadows_are_excluded_per_pixel_and_too_few_lights_mark_invalid() {
    let (w, h) = (41, 41);
    let (normals, _) = sphere(w, h, 19.5);
    let albedo = Image::filled(w, h, 1, 0.8);
    let lights = six_lights();
    let images = render_all(&normals, &albedo, &lights);
    let params = PhotometricParams::default();
    let ps = photometric_stereo(&images, &lights, None, &params, Stop::never()).unwrap();
    let (rn, _) = photometric_stereo_reference(&images, &lights, &params);
    let mut solved = 0;
    for p in 0..w * h {
        let lit = images
            .iter()
            .filter(|i| i.data()[p] >= params.shadow)
            .count();
        let truth = &normals.data()[3 * p..3 * p + 3];
        if truth[0].is_nan() || lit < 3 {
            assert!(!ps.valid[p], "pixel {p}: {lit} lights");
            continue;
        }
        // Reference and fast path agree on every pixel, and where the reference solved it the
        // normal is exact (the excluded samples were the clipped ones).
        if rn[p][0].is_finite() {
            solved += 1;
            let got = &ps.normals.data()[3 * p..3 * p + 3];
            assert!(angle_deg(got, truth) < 0.05, "pixel {p}");
            assert!((ps.albedo.data()[p] - 0.8).abs() < 1e-4);
        } else {
            assert!(!ps.valid[p]);
        }
    }
    assert!(solved > 1000, "{solved}");
    // Without shadow handling the clipped samples bias the rim.
    let naive = PhotometricParams {
        shadow: 0.0,
        saturation: 10.0,
        outlier: 0.0,
        robust_scale: 0.0,
    };
    let ps0 = photometric_stereo(&images, &lights, None, &naive, Stop::never()).unwrap();
    let worst = (0..w * h)
        .filter(|&p| ps0.valid[p] && !normals.data()[3 * p].is_nan())
        .map(|p| {
            angle_deg(
                &ps0.normals.data()[3 * p..3 * p + 3],
                &normals.data()[3 * p..3 * p + 3],
            )
        })
        .fold(0.0, f64::max);
    assert!(worst > 5.0, "{worst}");
}

#[test]
fn mask_and_saturation_exclude_pixels() {
    let (w, h) = (9, 7);
    let normals = Image::from_fn(w, h, 3, |_, _, c| [0.0, 0.0, 1.0][c]);
    let lights = six_lights();
    let mut images = render_all(&normals, &Image::filled(w, h, 1, 1.0), &lights);
    // Saturate four lights at pixel 0: only two left, invalid.
    for img in images.iter_mut().take(4) {
        img.data_mut()[0] = 1.0;
    }
    let mask: Vec<bool> = (0..w * h).map(|p| p != 5).collect();
    let ps = photometric_stereo(
        &images,
        &lights,
        Some(&mask),
        &PhotometricParams::default(),
        Stop::never(),
    )
    .unwrap();
    assert!(!ps.valid[0] && !ps.valid[5] && ps.valid[1]);
    assert!(ps.normals.data()[15].is_nan() && ps.albedo.data()[5].is_nan());
}

#[test]
fn degenerate_lights_and_images_are_refused_by_field() {
    let img = Image::filled(4, 3, 1, 0.5);
    let field = |e: KernelError| match e {
        KernelError::Invalid { field, .. } => field.into_owned(),
        e => panic!("{e}"),
    };
    let p = PhotometricParams::default();
    let run = |imgs: &[Image], lights: &[[f32; 3]]| {
        photometric_stereo(imgs, lights, None, &p, Stop::never())
    };
    let three = vec![img.clone(), img.clone(), img.clone()];
    let l3 = &six_lights()[..3];
    assert_eq!(field(run(&three[..2], &l3[..2]).unwrap_err()), "images");
    assert_eq!(field(run(&three, &l3[..2]).unwrap_err()), "lights");
    let odd = vec![img.clone(), img.clone(), Image::filled(5, 3, 1, 0.5)];
    assert_eq!(field(run(&odd, l3).unwrap_err()), "images[2]");
    let coplanar = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.6, 0.0, 0.8]];
    assert_eq!(field(run(&three, &coplanar).unwrap_err()), "lights");
    let long = [[0.0, 0.0, 1.1], [0.0, 0.6, 0.8], [0.6, 0.0, 0.8]];
    assert_eq!(field(run(&three, &long).unwrap_err()), "lights[0]");
    // Within 1 % of unit length: normalised.
    let near = [[0.0, 0.0, 1.005], [0.0, 0.6, 0.8], [0.6, 0.0, 0.8]];
    let l = check_lights(&near).unwrap();
    assert!((l[0][2] - 1.0).abs() < 1e-12);
    let mask = vec![true; 5];
    let e = photometric_stereo(&three, l3, Some(&mask), &p, Stop::never()).unwrap_err();
    assert_eq!(field(e), "mask");
}

/// `Z = a (x - cx)^2 + b (r - cy)^2 + c x r`: the normals' gradients, then CG recovers it to
/// rounding (a quadratic's mean gradient over a pair is its forward difference exactly).
#[test]
fn cg_recovers_a_quadratic_exactly_and_matches_the_dense_reference() {
    let (w, h) = (30, 22);
    let z = |x: f64, y: f64| 0.01 * (x - 14.0).powi(2) - 0.02 * (y - 9.0).powi(2) + 0.005 * x * y;
    let depth = Image::from_fn(w, h, 1, |x, y, _| z(x as f64, y as f64) as f32);
    // Exact gradients as normals.
    let normals = Image::from_fn(w, h, 3, |x, y, c| {
        let (x, y) = (x as f64, y as f64);
        let gx = 0.02 * (x - 14.0) + 0.005 * y;
        let gr = -0.04 * (y - 9.0) + 0.005 * x;
        unit([-gx, gr, 1.0])[c] as f32
    });
    let mask: Vec<bool> = (0..w * h)
        .map(|p| {
            let (x, y) = (p % w, p / w);
            !((10..14).contains(&x) && (8..12).contains(&y))
        })
        .collect();
    let params = IntegrateParams {
        tolerance: 1e-10,
        max_iterations: 5000,
        ..IntegrateParams::default()
    };
    let got = integrate(&normals, Some(&mask), &params, Stop::never()).unwrap();
    assert!(got.converged, "{}", got.residual);
    let truth_mean = (0..w * h)
        .filter(|&p| mask[p])
        .map(|p| f64::from(depth.data()[p]))
        .sum::<f64>()
        / mask.iter().filter(|&&m| m).count() as f64;
    for p in 0..w * h {
        if mask[p] {
            let want = f64::from(depth.data()[p]) - truth_mean;
            assert!((f64::from(got.depth.data()[p]) - want).abs() < 1e-4, "{p}");
        } else {
            assert!(got.depth.data()[p].is_nan());
        }
    }
    // With the Laplacian regulariser the CG answer is the dense solve's.
    let small = 12;
    let n2 = Image::from_fn(small, small, 3, |x, y, c| normals.get(x, y, c));
    let mut noise = normal(5);
    let mut n2 = n2;
    for v in n2.data_mut() {
        *v += 0.05 * noise();
    }
    let m2: Vec<bool> = (0..small * small).map(|p| p != 40 && p != 77).collect();
    let g = gradients_from_normals(&n2, Some(&m2)).unwrap();
    for lambda in [0.0, 0.3] {
        let params = IntegrateParams {
            lambda,
            tolerance: 1e-12,
            max_iterations: 10_000,
            ..IntegrateParams::default()
        };
        let cg = integrate_cg(&g, &params, Stop::never()).unwrap();
        let dense = integrate_dense_reference(&g, lambda);
        for p in 0..small * small {
            if m2[p] {
                let d = (f64::from(cg.depth.data()[p]) - dense[p]).abs();
                assert!(d < 1e-4, "lambda {lambda}, pixel {p}: {d}");
            }
        }
    }
}

#[test]
fn frankot_chellappa_recovers_a_smooth_bump() {
    let (w, h) = (64, 48);
    let (cx, cy, s) = (30.0, 22.0, 8.0);
    let z = |x: f64, y: f64| 10.0 * (-((x - cx).powi(2) + (y - cy).powi(2)) / (2.0 * s * s)).exp();
    let normals = Image::from_fn(w, h, 3, |x, y, c| {
        let (x, y) = (x as f64, y as f64);
        let v = z(x, y);
        let gx = -v * (x - cx) / (s * s);
        let gr = -v * (y - cy) / (s * s);
        unit([-gx, gr, 1.0])[c] as f32
    });
    let params = IntegrateParams {
        method: IntegrateMethod::FrankotChellappa,
        ..IntegrateParams::default()
    };
    let got = integrate(&normals, None, &params, Stop::never()).unwrap();
    let mean = (0..w * h)
        .map(|p| z((p % w) as f64, (p / w) as f64))
        .sum::<f64>()
        / (w * h) as f64;
    let mut worst = 0.0f64;
    for p in 0..w * h {
        let want = z((p % w) as f64, (p / w) as f64) - mean;
        worst = worst.max((f64::from(got.depth.data()[p]) - want).abs());
    }
    assert!(worst < 0.05, "{worst}");
}

#[test]
fn depth_and_normals_conventions_round_trip() {
    // Z = 0.3 x + 0.2 r: rising to the right and downwards (towards larger rows).
    let depth = Image::from_fn(6, 5, 1, |x, y, _| 0.3 * x as f32 + 0.2 * y as f32);
    let n = normals_from_depth(&depth).unwrap();
    let (nx, ny, nz) = (n.get(2, 2, 0), n.get(2, 2, 1), n.get(2, 2, 2));
    // The normal leans against the slope: left (x < 0) and up the image (y up > 0).
    assert!(nx < 0.0 && ny > 0.0 && nz > 0.0);
    let g = gradients_from_normals(&n, None).unwrap();
    for p in 0..30 {
        assert!((g.gx[p] - 0.3).abs() < 1e-5 && (g.gy[p] - 0.2).abs() < 1e-5);
    }
    // A light from the upper right brightens a surface facing it.
    let facing = Image::from_fn(1, 1, 3, |_, _, c| unit([0.5, 0.5, 1.0])[c] as f32);
    let lit = render_lambertian(&facing, None, unit([1.0, 1.0, 1.0])).unwrap();
    let away = render_lambertian(&facing, None, unit([-1.0, -1.0, 0.1])).unwrap();
    assert!(lit.data()[0] > 0.9 && away.data()[0] == 0.0);
}

#[test]
fn sphere_depth_from_noisy_photometric_stereo() {
    let (w, h, r) = (96, 96, 40.0);
    let (normals, depth) = sphere(w, h, r);
    let albedo = Image::from_fn(w, h, 1, |x, y, _| {
        0.5 + 0.3 * ((x as f32) * 0.2).sin() * ((y as f32) * 0.15).cos()
    });
    let lights = six_lights();
    let mut noise = normal(11);
    let images: Vec<Image> = render_all(&normals, &albedo, &lights)
        .into_iter()
        .map(|mut i| {
            i.data_mut().iter_mut().for_each(|v| *v += 0.002 * noise());
            i
        })
        .collect();
    let mask: Vec<bool> = normals.data().chunks(3).map(|n| n[0].is_finite()).collect();
    let ps = photometric_stereo(
        &images,
        &lights,
        Some(&mask),
        &PhotometricParams::default(),
        Stop::never(),
    )
    .unwrap();
    let z = integrate(
        &ps.normals,
        Some(&mask),
        &IntegrateParams::default(),
        Stop::never(),
    )
    .unwrap();
    let (mut s, mut n) = (0.0, 0usize);
    for p in 0..w * h {
        if z.depth.data()[p].is_finite() {
            s += f64::from(depth.data()[p]);
            n += 1;
        }
    }
    let mean = s / n as f64;
    let rmse = ((0..w * h)
        .filter(|&p| z.depth.data()[p].is_finite())
        .map(|p| (f64::from(z.depth.data()[p]) - (f64::from(depth.data()[p]) - mean)).powi(2))
        .sum::<f64>()
        / n as f64)
        .sqrt();
    assert!(rmse < 0.02 * r, "rmse {rmse}");
}

#[test]
fn ply_mesh_counts_and_winding() {
    let mut depth = Image::filled(3, 2, 1, 1.0);
    depth.set(2, 1, 0, f32::NAN);
    let ply = String::from_utf8(depth_mesh_ply(&depth, PlyFormat::Ascii).unwrap()).unwrap();
    assert!(ply.contains("element vertex 5\n") && ply.contains("element face 2\n"));
    assert!(ply.ends_with("3 0 3 1\n3 1 3 4\n"), "{ply}");
    let bin = depth_mesh_ply(&depth, PlyFormat::Binary).unwrap();
    let header = b"end_header\n";
    let at = bin.windows(header.len()).position(|w| w == header).unwrap() + header.len();
    assert_eq!(bin.len() - at, 5 * 12 + 2 * 13);
}

#[test]
fn chrome_ball_highlights_give_the_lights() {
    let (w, h) = (120, 100);
    let ball = ChromeBall {
        center: [58.3, 47.6],
        radius: 40.0,
    };
    let lights: Vec<[f64; 3]> = vec![
        unit([0.4, 0.5, 0.8]),
        unit([-0.1, 0.2, 1.0]),
        unit([-0.3, -0.4, 0.9]),
    ];
    let images: Vec<Image> = lights
        .iter()
        .map(|l| {
            // The highlight sits where the normal bisects the light and the view.
            let hv = unit([l[0], l[1], l[2] + 1.0]);
            let (u, v) = (
                ball.center[0] + hv[0] * ball.radius,
                ball.center[1] - hv[1] * ball.radius,
            );
            Image::from_fn(w, h, 1, |x, y, _| {
                let d2 = (x as f64 - u).powi(2) + (y as f64 - v).powi(2);
                (0.1 + 0.9 * (-d2 / 4.0).exp()) as f32
            })
        })
        .collect();
    let got = calibrate_lights(&images, &ball, 0.5).unwrap();
    for (g, l) in got.iter().zip(&lights) {
        let d = (g[0] * l[0] + g[1] * l[1] + g[2] * l[2])
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        assert!(d < 1.0, "{d}");
    }
    let mask: Vec<bool> = (0..w * h)
        .map(|p| {
            let (x, y) = ((p % w) as f64, (p / w) as f64);
            (x - 58.3).powi(2) + (y - 47.6).powi(2) <= 1600.0
        })
        .collect();
    let fit = ChromeBall::from_mask(&mask, w).unwrap();
    assert!(
        (fit.center[0] - 58.3).abs() < 0.2 && (fit.radius - 40.0).abs() < 0.3,
        "{fit:?}"
    );
}

#[test]
fn specular_outliers_are_dropped_and_match_the_reference() {
    let (w, h) = (19, 13);
    let mut u = uniform(8);
    let normals = Image::from_fn(w, h, 3, |_, _, _| 0.0);
    let mut normals = normals;
    for p in 0..w * h {
        let n = unit([u() as f64 - 0.5, u() as f64 - 0.5, 1.6]);
        for c in 0..3 {
            normals.data_mut()[3 * p + c] = n[c] as f32;
        }
    }
    let albedo = Image::from_fn(w, h, 1, |_, _, _| 0.3 + 0.5 * u());
    let lights = six_lights();
    let mut images = render_all(&normals, &albedo, &lights);
    // A highlight on one light per pixel.
    for p in 0..w * h {
        let i = (u() * 6.0) as usize % 6;
        images[i].data_mut()[p] += 0.3;
    }
    let params = PhotometricParams {
        saturation: 10.0,
        ..PhotometricParams::default()
    };
    let ps = photometric_stereo(&images, &lights, None, &params, Stop::never()).unwrap();
    let (rn, ra) = photometric_stereo_reference(&images, &lights, &params);
    for p in 0..w * h {
        let got = &ps.normals.data()[3 * p..3 * p + 3];
        assert!(
            angle_deg(got, &normals.data()[3 * p..3 * p + 3]) < 0.05,
            "pixel {p}"
        );
        assert!(angle_deg(got, &rn[p].map(|c| c as f32)) < 0.05);
        assert!((f64::from(ps.albedo.data()[p]) - ra[p]).abs() < 1e-4);
    }
    // Without rejection (and without the Cauchy reweighting, which discounts it too) the
    // highlight tilts the normals.
    let off = PhotometricParams {
        outlier: 0.0,
        robust_scale: 0.0,
        ..params
    };
    let ps0 = photometric_stereo(&images, &lights, None, &off, Stop::never()).unwrap();
    let p = w * h / 2;
    assert!(
        angle_deg(
            &ps0.normals.data()[3 * p..3 * p + 3],
            &normals.data()[3 * p..3 * p + 3]
        ) > 1.0
    );
}

#[test]
fn cauchy_reweighting_discounts_dark_outliers_and_matches_the_reference() {
    // Eight lights; per pixel one sample darkened by 40 % (a cast shadow or smudge above the
    // shadow threshold): below the fit, so the highlight rejection does not see it.
    let lights: Vec<[f32; 3]> = [
        [0.3, 0.2, 1.0],
        [-0.4, 0.3, 1.0],
        [0.1, -0.5, 1.0],
        [0.5, -0.2, 0.9],
        [-0.3, -0.4, 1.0],
        [0.0, 0.6, 0.8],
        [0.6, 0.4, 0.9],
        [-0.6, 0.0, 0.9],
    ]
    .iter()
    .map(|&l| unit(l).map(|c| c as f32))
    .collect();
    let (w, h) = (21, 15);
    let mut u = uniform(11);
    let mut normals = Image::zeros(w, h, 3);
    for p in 0..w * h {
        let n = unit([u() as f64 - 0.5, u() as f64 - 0.5, 1.8]);
        for c in 0..3 {
            normals.data_mut()[3 * p + c] = n[c] as f32;
        }
    }
    let albedo = Image::from_fn(w, h, 1, |_, _, _| 0.3 + 0.6 * u());
    let mut images = render_all(&normals, &albedo, &lights);
    for p in 0..w * h {
        let i = (u() * 8.0) as usize % 8;
        images[i].data_mut()[p] *= 0.6;
    }
    assert!(
        PhotometricParams::default().robust_scale > 0.0,
        "robust by default"
    );
    // The highlight rejection off, to see the reweighting alone (it would drop good samples
    // that the darkened one pushes above the fit).
    let robust = PhotometricParams {
        saturation: 10.0,
        outlier: 0.0,
        ..PhotometricParams::default()
    };
    let plain = PhotometricParams {
        robust_scale: 0.0,
        ..robust
    };
    let errors = |params: &PhotometricParams| {
        let ps = photometric_stereo(&images, &lights, None, params, Stop::never()).unwrap();
        let (rn, ra) = photometric_stereo_reference(&images, &lights, params);
        let mut e: Vec<f64> = (0..w * h)
            .map(|p| {
                let got = &ps.normals.data()[3 * p..3 * p + 3];
                assert!(angle_deg(got, &rn[p].map(|c| c as f32)) < 0.01, "pixel {p}");
                assert!((f64::from(ps.albedo.data()[p]) - ra[p]).abs() < 1e-4);
                angle_deg(got, &normals.data()[3 * p..3 * p + 3])
            })
            .collect();
        e.sort_by(f64::total_cmp);
        (e.iter().sum::<f64>() / e.len() as f64, e[e.len() - 1])
    };
    let (plain_mean, _) = errors(&plain);
    let (mean, max) = errors(&robust);
    assert!(
        plain_mean > 2.0,
        "plain least squares: mean {plain_mean:.3} deg"
    );
    assert!(
        mean < 0.1 * plain_mean && max < 1.0,
        "Cauchy: mean {mean:.3} deg, max {max:.3} (plain {plain_mean:.3})"
    );
}

#[test]
fn robust_scale_out_of_range_is_refused() {
    let lights = six_lights();
    let images = vec![Image::filled(4, 4, 1, 0.5); 6];
    for bad in [-0.1f32, 11.0, f32::NAN] {
        let p = PhotometricParams {
            robust_scale: bad,
            ..PhotometricParams::default()
        };
        match photometric_stereo(&images, &lights, None, &p, Stop::never()) {
            Err(KernelError::Invalid { field, .. }) => assert_eq!(field, "robust_scale"),
            other => panic!("{bad}: {other:?}"),
        }
    }
}
