//! API.md's request forms through the wire: the `footprint` object of rank and morphology, `psf`
//! as kernel rows, the spectrum's defaults, and the other forms the operations table writes.

use fovea::kernels::Padding;
use fovea::kernels::color::{ColorSpace, convert};
use fovea::kernels::features::edges::{CannyParams, canny};
use fovea::kernels::features::{HoughLinesParams, hough_lines};
use fovea::kernels::filter::footprint::Footprint;
use fovea::kernels::filter::morphology::{MorphOp, morphology};
use fovea::kernels::filter::rank::{RankOp, rank_filter};
use fovea::kernels::restore::{DeconvolveMethod, DeconvolveParams, Psf, deconvolve};
use fovea::kernels::{Image, Stop};
use serde_json::{Value, json};

use crate::common::*;

/// An exactly-8-bit test image.
fn levels(w: usize, h: usize, c: usize) -> Image {
    Image::from_fn(w, h, c, |x, y, k| {
        ((x * 37 + y * 11 + k * 50 + (x * y) % 13) % 256) as f32 / 255.0
    })
}

/// POSTs `body` with `encoding: raw` and returns the samples of `field`.
async fn post_raw(s: &Server, path: &str, field: &str, mut body: Value) -> Vec<f32> {
    body["encoding"] = json!("raw");
    let resp = s.post(path, &body).await;
    let status = resp.status().as_u16();
    let v: Value = resp.json().await.unwrap();
    assert_eq!(status, 200, "{path}: {v}");
    decode_output(&v[field]).3
}

#[tokio::test]
async fn footprint_object_on_rank_and_morphology() {
    let s = start(config()).await;
    let img = levels(31, 19, 1);
    let input = raw(31, 19, 1, img.data());
    let disk5 = Footprint::disk(5).unwrap();

    let got = post_raw(
        &s,
        "/v1/filter/morphology",
        "image",
        json!({"image": input, "op": "open", "footprint": {"shape": "disk", "size": 5}, "iterations": 1}),
    )
    .await;
    let want = morphology(&img, MorphOp::Open, &disk5, 1, Stop::never()).unwrap();
    assert_eq!(got, want.data());
    // The flat form stays an alternative and means the same.
    let flat = post_raw(
        &s,
        "/v1/filter/morphology",
        "image",
        json!({"image": input, "op": "open", "shape": "disk", "size": 5}),
    )
    .await;
    assert_eq!(flat, got);

    let cross = Footprint::cross(7).unwrap();
    let got = post_raw(
        &s,
        "/v1/filter/rank",
        "image",
        json!({"image": input, "op": "min", "footprint": {"shape": "cross", "size": 7}}),
    )
    .await;
    let want = rank_filter(&img, RankOp::Min, &cross, Padding::Replicate, Stop::never()).unwrap();
    assert_eq!(got, want.data());
    // `size` alone is the square.
    let got = post_raw(
        &s,
        "/v1/filter/rank",
        "image",
        json!({"image": input, "op": "median", "size": 5, "padding": "replicate"}),
    )
    .await;
    let sq = Footprint::square(5).unwrap();
    let want = rank_filter(&img, RankOp::Median, &sq, Padding::Replicate, Stop::never()).unwrap();
    assert_eq!(got, want.data());

    // Both forms at once, a bad size inside the object, an unknown shape, an unknown key.
    for (path, body, field) in [
        (
            "/v1/filter/morphology",
            json!({"image": input, "op": "erode", "footprint": {"shape": "disk", "size": 5}, "size": 5}),
            "footprint",
        ),
        (
            "/v1/filter/rank",
            json!({"image": input, "op": "max", "footprint": {"shape": "square", "size": 3}, "shape": "disk"}),
            "footprint",
        ),
        (
            "/v1/filter/rank",
            json!({"image": input, "op": "max", "footprint": {"shape": "square", "size": 3}, "mask": [[1]]}),
            "footprint",
        ),
        (
            "/v1/filter/morphology",
            json!({"image": input, "op": "dilate", "footprint": {"shape": "square", "size": 4}}),
            "footprint.size",
        ),
        (
            "/v1/filter/morphology",
            json!({"image": input, "op": "dilate", "footprint": {"shape": "star", "size": 3}}),
            "footprint.shape",
        ),
        (
            "/v1/filter/rank",
            json!({"image": input, "op": "max", "footprint": {"shape": "square"}}),
            "footprint.size",
        ),
    ] {
        let p = problem(s.post(path, &body).await, 422).await;
        assert_eq!(fields(&p), [field], "{path} {body}: {p}");
    }
    s.stop().await;
}

#[tokio::test]
async fn psf_as_kernel_rows_means_the_kernel() {
    let s = start(config()).await;
    let img = levels(24, 20, 1);
    let input = raw(24, 20, 1, img.data());
    let rows = json!([[0.0, 1.0, 0.0], [1.0, 4.0, 1.0], [0.0, 1.0, 0.0]]);
    let kernel =
        Image::from_vec(3, 3, 1, vec![0.0, 1.0, 0.0, 1.0, 4.0, 1.0, 0.0, 1.0, 0.0]).unwrap();
    let want = deconvolve(
        &img,
        &Psf::Kernel(kernel),
        &DeconvolveParams {
            method: DeconvolveMethod::Tikhonov,
            balance: 0.05,
            ..DeconvolveParams::default()
        },
        Stop::never(),
    )
    .unwrap();
    let from_rows = post_raw(
        &s,
        "/v1/restore/deconvolve",
        "image",
        json!({"image": input, "psf": rows, "method": "tikhonov", "balance": 0.05}),
    )
    .await;
    assert_eq!(from_rows, want.data());
    // The object form stays and means the same kernel.
    let from_object = post_raw(
        &s,
        "/v1/restore/deconvolve",
        "image",
        json!({"image": input, "psf": {"kind": "kernel", "kernel": rows}, "method": "tikhonov", "balance": 0.05}),
    )
    .await;
    assert_eq!(from_object, from_rows);
    // The regularised route shares the type.
    let r = s
        .post(
            "/v1/restore/regularized",
            &json!({"image": input, "psf": [[0.25, 0.25], [0.25, 0.25]], "lambda": 0.01}),
        )
        .await;
    assert_eq!(r.status().as_u16(), 200);

    for (psf, field, says) in [
        (json!("gaussian"), "psf", "kernel rows"),
        (json!(3), "psf", "kernel rows"),
        (json!([[1.0, "a"]]), "psf[0][1]", "expected f32"),
        (json!([[1.0, 2.0], [3.0]]), "psf[1]", "row 0 has 2"),
        (json!([[1.0, -1.0]]), "psf", "sums to zero"),
        (json!([]), "psf", "non-empty"),
        (json!({"kind": "disk"}), "psf.kind", "unknown variant"),
        (
            json!({"kind": "gaussian", "radius": 2}),
            "psf.radius",
            "radius",
        ),
        (json!({"kind": "gaussian"}), "psf.sigma", "required"),
    ] {
        let p = problem(
            s.post(
                "/v1/restore/deconvolve",
                &json!({"image": input, "psf": psf}),
            )
            .await,
            422,
        )
        .await;
        assert_eq!(fields(&p), [field], "{psf}: {p}");
        assert!(p["detail"].as_str().unwrap().contains(says), "{psf}: {p}");
    }
    s.stop().await;
}

/// POSTs `body` with `Accept: image/png` and decodes the PNG answer (RGB 8-bit samples, or the
/// 16-bit samples of a png16), returning (width, height, channels, bit depth, samples).
async fn post_png(s: &Server, path: &str, body: &Value) -> (u32, u32, usize, u8, Vec<u16>) {
    let resp = s
        .client
        .post(format!("{}{path}", s.base))
        .header("accept", "image/png")
        .json(body)
        .send()
        .await
        .unwrap();
    let status = resp.status().as_u16();
    let ct = resp.headers()["content-type"].to_str().unwrap().to_string();
    let bytes = resp.bytes().await.unwrap();
    assert_eq!(status, 200, "{path}: {}", String::from_utf8_lossy(&bytes));
    assert_eq!(ct, "image/png");
    let img = image::load_from_memory(&bytes).unwrap();
    let (w, h) = (img.width(), img.height());
    let c = usize::from(img.color().channel_count());
    let depth = img.color().bits_per_pixel() / img.color().channel_count() as u16;
    let samples = if depth == 16 {
        img.into_luma16().into_raw()
    } else if c == 3 {
        img.into_rgb8()
            .into_raw()
            .into_iter()
            .map(u16::from)
            .collect()
    } else {
        img.into_luma8()
            .into_raw()
            .into_iter()
            .map(u16::from)
            .collect()
    };
    (w, h, c, depth as u8, samples)
}

/// Distinct RGB colours, the share of the most common one, and the standard deviation of all
/// samples of an 8-bit RGB picture.
fn colour_stats(rgb: &[u16]) -> (usize, f64, f64) {
    let mut counts = std::collections::HashMap::new();
    for p in rgb.chunks_exact(3) {
        *counts.entry([p[0], p[1], p[2]]).or_insert(0usize) += 1;
    }
    let n = rgb.len() / 3;
    let top = counts.values().copied().max().unwrap_or(0) as f64 / n as f64;
    let mean = rgb.iter().map(|&v| f64::from(v)).sum::<f64>() / rgb.len() as f64;
    let var = rgb
        .iter()
        .map(|&v| (f64::from(v) - mean).powi(2))
        .sum::<f64>()
        / rgb.len() as f64;
    (counts.len(), top, var.sqrt())
}

/// A textured pair whose disparity grows down the image: rows `4k .. 4k + 3` are shifted by
/// `2 + k` pixels, so left(x, y) matches right(x - d(y), y) with d from 2 to 13.
fn staircase_pair(w: usize, h: usize) -> (Image, Image) {
    let tex = |x: isize, y: usize| {
        let v = ((x * 7 + (y as isize) * 13).rem_euclid(29)) as f32 / 28.0;
        0.25 + 0.25 * ((x as f32 * 0.9).sin() * (y as f32 * 0.7).cos() * 0.5 + 0.5) + 0.25 * v
    };
    let d = |y: usize| 2 + (y / 4) as isize;
    let left = Image::from_fn(w, h, 1, |x, y, _| tex(x as isize, y));
    let right = Image::from_fn(w, h, 1, |x, y, _| tex(x as isize + d(y), y));
    (left, right)
}

#[tokio::test]
async fn float_fields_as_png_are_pictures_not_clamps() {
    let s = start(config()).await;
    let (l, r) = staircase_pair(96, 48);
    let body = json!({"left": raw(96, 48, 1, l.data()), "right": raw(96, 48, 1, r.data()), "max_disparity": 16});
    let (w, h, c, depth, px) = post_png(&s, "/v1/stereo/disparity", &body).await;
    assert_eq!((w, h, c, depth), (96, 48, 3, 8));
    let (distinct, top, sd) = colour_stats(&px);
    println!("disparity picture: {distinct} colours, top colour {top:.3}, sd {sd:.1}");
    assert!(distinct >= 10 && top < 0.5 && sd > 30.0);
    let white = px
        .chunks_exact(3)
        .filter(|p| p.iter().all(|&v| v == 255))
        .count();
    assert!(
        white < 96 * 48 / 20,
        "{white} white pixels: a clamp, not a picture"
    );
    // The JSON `visualize` picture is the same picture.
    let mut vis = body.clone();
    vis["visualize"] = json!(true);
    let v: Value = s
        .post("/v1/stereo/disparity", &vis)
        .await
        .json()
        .await
        .unwrap();
    let (_, _, pc, pic) = decode_output(&v["picture"]);
    assert_eq!(pc, 3);
    let pic8: Vec<u16> = pic.iter().map(|v| (v * 255.0).round() as u16).collect();
    assert_eq!(pic8, px);
    // `encoding: png16` keeps KITTI's d x 256.
    let mut kitti = body.clone();
    kitti["encoding"] = json!("png16");
    let (_, _, c, depth, d16) = post_png(&s, "/v1/stereo/disparity", &kitti).await;
    assert_eq!((c, depth), (1, 16));
    let (_, _, _, d) = decode_output(&v["disparity"]);
    for (a, b) in d16.iter().zip(&d) {
        assert_eq!(*a, (b * 256.0).round() as u16);
    }

    // Depth (positive): viridis over its range, not one saturated value.
    let disp = Image::from_fn(32, 8, 1, |x, _, _| 1.0 + x as f32);
    let depth_body =
        json!({"disparity": raw(32, 8, 1, disp.data()), "focal": 100.0, "baseline": 0.5});
    let (_, _, c, _, px) = post_png(&s, "/v1/stereo/depth", &depth_body).await;
    assert_eq!(c, 3);
    let (distinct, _, _) = colour_stats(&px);
    assert!(distinct >= 20, "{distinct}");

    // Lab (L in [0, 100], a and b signed): each channel min-max normalised.
    let rgb = levels(16, 16, 3);
    let (_, _, c, _, px) = post_png(
        &s,
        "/v1/color/convert",
        &json!({"image": raw(16, 16, 3, rgb.data()), "to": "lab"}),
    )
    .await;
    assert_eq!(c, 3);
    let white = px
        .chunks_exact(3)
        .filter(|p| p.iter().all(|&v| v == 255))
        .count();
    assert!(white < 8 && colour_stats(&px).0 > 100);

    // Flow: the Middlebury wheel. A frame moved right by 2 px is red-ish everywhere inside.
    let f1 = Image::from_fn(64, 48, 1, |x, y, _| {
        0.5 + 0.25 * (x as f32 * 0.4).sin() * (y as f32 * 0.3).cos()
    });
    let f2 = Image::from_fn(64, 48, 1, |x, y, _| {
        0.5 + 0.25 * ((x as f32 - 2.0) * 0.4).sin() * (y as f32 * 0.3).cos()
    });
    let flow_body = json!({"frame1": raw(64, 48, 1, f1.data()), "frame2": raw(64, 48, 1, f2.data()), "method": "horn-schunck"});
    let (w, h, c, _, px) = post_png(&s, "/v1/flow/dense", &flow_body).await;
    assert_eq!((w, h, c), (64, 48, 3));
    let (x, y) = (32, 24);
    let p = &px[(y * 64 + x) * 3..(y * 64 + x) * 3 + 3];
    assert!(p[0] > 200 && p[1] < 120 && p[2] < 120, "{p:?}");
    s.stop().await;
}

#[tokio::test]
async fn spectrum_defaults_unshifted_and_a_visible_log_image() {
    let s = start(config()).await;
    let img = levels(20, 14, 1);
    let mean = img.data().iter().sum::<f32>() / img.data().len() as f32;
    let v: Value = s
        .post(
            "/v1/fourier/spectrum",
            &json!({"image": raw(20, 14, 1, img.data())}),
        )
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(v["shifted"], false);
    let (_, _, _, mag) = decode_output(&v["magnitude"]);
    assert!(
        (mag[0] - mean).abs() < 1e-5,
        "DC at [0, 0]: {} vs {mean}",
        mag[0]
    );
    let v: Value = s
        .post(
            "/v1/fourier/spectrum",
            &json!({"image": raw(20, 14, 1, img.data()), "shift": true}),
        )
        .await
        .json()
        .await
        .unwrap();
    let (_, _, _, mag) = decode_output(&v["magnitude"]);
    assert!((mag[7 * 20 + 10] - mean).abs() < 1e-5, "DC at (W/2, H/2)");
    // The inverse route reads the same default.
    let back: Value = s
        .post(
            "/v1/fourier/inverse",
            &json!({"magnitude": {"raw": v["magnitude"]["data"], "width": 20, "height": 14, "channels": 1},
                    "phase": {"raw": v["phase"]["data"], "width": 20, "height": 14, "channels": 1},
                    "shifted": true, "encoding": "raw"}),
        )
        .await
        .json()
        .await
        .unwrap();
    let (_, _, _, x) = decode_output(&back["image"]);
    assert!(x.iter().zip(img.data()).all(|(a, b)| (a - b).abs() < 1e-5));

    // On a photo the log image is a picture, not black.
    let photo = data(&home_jpg());
    let v: Value = s
        .post("/v1/fourier/spectrum", &json!({"image": photo}))
        .await
        .json()
        .await
        .unwrap();
    let (_, _, c, log) = decode_output(&v["log_image"]);
    assert_eq!((c, v["log_image"]["encoding"].as_str()), (3, Some("png")));
    let log_mean = log.iter().sum::<f32>() / log.len() as f32;
    println!("log image mean on home.jpg: {log_mean:.3}");
    assert!(log_mean > 0.15, "{log_mean}");
    // `log: false` leaves it out; the main image is then the magnitude, drawn as a picture.
    let body = json!({"image": photo, "log": false});
    let v: Value = s
        .post("/v1/fourier/spectrum", &body)
        .await
        .json()
        .await
        .unwrap();
    assert!(v.get("log_image").is_none() && v["magnitude"]["encoding"] == "raw");
    let (w, h, c, _, px) = post_png(&s, "/v1/fourier/spectrum", &body).await;
    assert_eq!((w, h, c), (512, 384, 3));
    assert!(colour_stats(&px).0 > 10);
    let p = problem(
        s.post(
            "/v1/fourier/spectrum",
            &json!({"image": photo, "log": "yes"}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["log"]);
    s.stop().await;
}

#[tokio::test]
async fn rg_fast_and_gray_hough_forms() {
    let s = start(config()).await;
    // `to: rg` is the (r, g, L) chromaticity; `rgl` stays a name for it.
    let rgb = levels(9, 7, 3);
    let want = convert(&rgb, ColorSpace::Rgb, ColorSpace::Rgl).unwrap();
    for name in ["rg", "rgl"] {
        let got = post_raw(
            &s,
            "/v1/color/convert",
            "image",
            json!({"image": raw(9, 7, 3, rgb.data()), "to": name, "from": "rgb"}),
        )
        .await;
        assert_eq!(got, want.data(), "{name}");
    }
    let back = post_raw(
        &s,
        "/v1/color/convert",
        "image",
        json!({"image": raw(9, 7, 3, want.data()), "from": "rg", "to": "rgb"}),
    )
    .await;
    assert!(
        back.iter()
            .zip(rgb.data())
            .all(|(a, b)| (a - b).abs() < 1e-5)
    );

    // `method: fast` recovers a constant shift like the default.
    let tex = |x: f32, y: f32| {
        0.5 + 0.2 * (x * 0.35).sin() * (y * 0.27).cos() + 0.1 * (x * 0.11 + y * 0.19).sin()
    };
    let f1 = Image::from_fn(72, 56, 1, |x, y, _| tex(x as f32, y as f32));
    let f2 = Image::from_fn(72, 56, 1, |x, y, _| tex(x as f32 - 1.5, y as f32 + 1.0));
    let body = json!({"frame1": raw(72, 56, 1, f1.data()), "frame2": raw(72, 56, 1, f2.data()), "method": "fast"});
    let v: Value = s.post("/v1/flow/dense", &body).await.json().await.unwrap();
    let (_, _, c, flow) = decode_output(&v["flow"]);
    assert_eq!(c, 2);
    let inner: Vec<(f32, f32)> = (12..44)
        .flat_map(|y| (12..60).map(move |x| (x, y)))
        .map(|(x, y)| (flow[(y * 72 + x) * 2], flow[(y * 72 + x) * 2 + 1]))
        .collect();
    let epe = inner
        .iter()
        .map(|(u, v)| ((u - 1.5).powi(2) + (v + 1.0).powi(2)).sqrt())
        .sum::<f32>()
        / inner.len() as f32;
    assert!(epe < 0.1, "fast flow EPE {epe}");
    let mut bad = body.clone();
    bad["levels"] = json!(3);
    let p = problem(s.post("/v1/flow/dense", &bad).await, 422).await;
    assert_eq!(fields(&p), ["levels"]);

    // Hough lines on a gray image vote with its Canny edges, not with its bright pixels: a
    // 0.6 rectangle on 0.3 gives its four sides.
    let gray = Image::from_fn(80, 60, 1, |x, y, _| {
        if (20..60).contains(&x) && (15..45).contains(&y) {
            0.6
        } else {
            0.3
        }
    });
    let edges = canny(&gray, &CannyParams::default(), Stop::never()).unwrap();
    let p = HoughLinesParams {
        threshold: 25,
        ..Default::default()
    };
    let want = hough_lines(&edges, &p, Stop::never()).unwrap();
    let v: Value = s
        .post(
            "/v1/filter/hough-lines",
            &json!({"image": raw(80, 60, 1, gray.data()), "threshold": 25, "max_lines": 10}),
        )
        .await
        .json()
        .await
        .unwrap();
    let lines = v["lines"].as_array().unwrap();
    assert_eq!(lines.len(), want.lines.len());
    for (g, w) in lines.iter().zip(&want.lines) {
        assert_eq!(g["rho"].as_f64().unwrap() as f32, w.rho);
        assert_eq!(g["theta"].as_f64().unwrap() as f32, w.theta);
    }
    // Four sides: two vertical (theta 0) and two horizontal (theta pi/2).
    let (mut vertical, mut horizontal) = (0, 0);
    for l in lines {
        let t = l["theta"].as_f64().unwrap();
        if t.abs() < 0.05 {
            vertical += 1;
        } else if (t - std::f64::consts::FRAC_PI_2).abs() < 0.05 {
            horizontal += 1;
        }
    }
    assert_eq!((vertical, horizontal, lines.len()), (2, 2, 4), "{lines:?}");
    // The old reading stays available: the bright pixels of the rectangle vote.
    let v: Value = s
        .post(
            "/v1/filter/hough-lines",
            &json!({"image": raw(80, 60, 1, gray.data()), "threshold": 25, "edges": "threshold", "edge_threshold": 0.5}),
        )
        .await
        .json()
        .await
        .unwrap();
    let thresh = HoughLinesParams {
        threshold: 25,
        edge_threshold: 0.5,
        ..Default::default()
    };
    let want = hough_lines(&gray, &thresh, Stop::never()).unwrap();
    assert_eq!(v["lines"].as_array().unwrap().len(), want.lines.len());
    let p = problem(
        s.post(
            "/v1/filter/hough-lines",
            &json!({"image": raw(80, 60, 1, gray.data()), "edges": "canny", "edge_threshold": 0.5}),
        )
        .await,
        422,
    )
    .await;
    assert_eq!(fields(&p), ["edge_threshold"]);
    s.stop().await;
}
