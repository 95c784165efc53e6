//! The filter kernels against OpenCV outputs committed under `tests/data/filter/` (generated
//! by `bench/gen_filter_fixtures.py`; see its SOURCE.md).

mod common;

use fovea::kernels::Padding;
use fovea::kernels::filter::bilateral::{BilateralMethod, BilateralParams, bilateral, bilateral8};
use fovea::kernels::filter::equalize::{ClaheParams, EqualizeParams, equalize};
use fovea::kernels::filter::footprint::Footprint;
use fovea::kernels::filter::morphology::{MorphOp, morphology};
use fovea::kernels::filter::rank::{RankOp, rank_filter};
use fovea::kernels::image::psnr;
use fovea::kernels::{Image, Image8, Stop};

fn load(name: &str) -> Image {
    common::load(format!("filter/{name}.png"))
}

fn levels(img: &Image) -> Vec<i32> {
    img.data()
        .iter()
        .map(|v| (v * 255.0).round() as i32)
        .collect()
}

/// Number of samples that differ, and the largest difference, in 8-bit levels.
fn diff(a: &Image, b: &Image) -> (usize, i32) {
    assert_eq!((a.dims(), a.channels()), (b.dims(), b.channels()));
    let (la, lb) = (levels(a), levels(b));
    let n = la.iter().zip(&lb).filter(|(x, y)| x != y).count();
    let m = la
        .iter()
        .zip(&lb)
        .map(|(x, y)| (x - y).abs())
        .max()
        .unwrap_or(0);
    (n, m)
}

#[test]
fn median_is_bit_exact() {
    for src in ["gray", "rgb"] {
        let img = load(&format!("in_{src}"));
        for k in [3, 5, 7] {
            let fp = Footprint::square(k).unwrap();
            let got =
                rank_filter(&img, RankOp::Median, &fp, Padding::Replicate, Stop::never()).unwrap();
            let want = load(&format!("median{k}_{src}"));
            assert_eq!(got, want, "median {k} {src}: {:?}", diff(&got, &want));
        }
    }
}

#[test]
fn erode_dilate_square_are_bit_exact() {
    let img = load("in_gray");
    for k in [3, 7] {
        let fp = Footprint::square(k).unwrap();
        for (op, name) in [(MorphOp::Erode, "erode"), (MorphOp::Dilate, "dilate")] {
            let got = morphology(&img, op, &fp, 1, Stop::never()).unwrap();
            assert_eq!(got, load(&format!("{name}{k}_gray")), "{name} {k}");
        }
        // Rank min/max with replicate padding is the same for a square.
        let got = rank_filter(&img, RankOp::Min, &fp, Padding::Replicate, Stop::never()).unwrap();
        assert_eq!(got, load(&format!("erode{k}_gray")));
    }
    let fp = Footprint::square(5).unwrap();
    let got = morphology(&img, MorphOp::Erode, &fp, 2, Stop::never()).unwrap();
    assert_eq!(got, load("erode5x2_gray"));
}

#[test]
fn disk_and_cross_morphology_are_bit_exact() {
    let fp = Footprint::disk(7).unwrap();
    for src in ["binary", "gray"] {
        let img = load(&format!("in_{src}"));
        for (op, name) in [
            (MorphOp::Erode, "erode"),
            (MorphOp::Dilate, "dilate"),
            (MorphOp::Open, "open"),
            (MorphOp::Close, "close"),
        ] {
            let got = morphology(&img, op, &fp, 1, Stop::never()).unwrap();
            let want = load(&format!("{name}_disk7_{src}"));
            assert_eq!(got, want, "{name} disk7 {src}: {:?}", diff(&got, &want));
        }
    }
    let img = load("in_binary");
    let got = morphology(
        &img,
        MorphOp::Open,
        &Footprint::cross(5).unwrap(),
        1,
        Stop::never(),
    )
    .unwrap();
    assert_eq!(got, load("open_cross5_binary"));
}

#[test]
fn equalize_matches_opencv() {
    let img = load("in_gray");
    let got = equalize(&img, &EqualizeParams::default()).unwrap();
    let want = load("equalize_gray");
    assert_eq!(diff(&got, &want), (0, 0), "equalizeHist");
    for (p, name) in [
        (ClaheParams::default(), "clahe_default_gray"),
        (
            ClaheParams {
                clip_limit: 2.0,
                tiles_x: 4,
                tiles_y: 3,
            },
            "clahe_2_4x3_gray",
        ),
    ] {
        let got = equalize(&img, &EqualizeParams { clahe: Some(p) }).unwrap();
        let want = load(name);
        assert_eq!(diff(&got, &want), (0, 0), "{name}");
    }
}

#[test]
fn bilateral_exact_matches_opencv_and_grid_is_reported() {
    for (src, d, sc, ss, name) in [
        ("gray", Some(9), 25.0, 3.0, "bilateral_d9_c25_s3_gray"),
        ("rgb", Some(9), 25.0, 3.0, "bilateral_d9_c25_s3_rgb"),
        ("rgb", None, 40.0, 2.0, "bilateral_auto_c40_s2_rgb"),
    ] {
        let img = load(&format!("in_{src}"));
        let p = BilateralParams {
            sigma_space: ss,
            sigma_range: sc / 255.0,
            diameter: d,
            method: BilateralMethod::Exact,
        };
        let want = load(name);
        let got = bilateral(&img, &p, Stop::never()).unwrap();
        let db = psnr(&got, &want, 1.0).unwrap();
        // OpenCV rounds to 8 bits; ours is the unrounded mean: the difference is that rounding.
        let (_, m) = diff(&got, &want);
        eprintln!("{name}: exact PSNR {db:.1} dB, max diff {m} levels");
        // Rounded to 8 bits, ours equals OpenCV's output.
        assert!(db > 45.0 && m == 0, "{name}: {db} dB, max {m}");
        // On the bytes (the route's path for 8-bit PNGs) the rounded result is OpenCV's but for
        // the rare means within float rounding of a half (sums in another order than OpenCV's).
        let got8 = bilateral8(&Image8::from_f32_exact(&img).unwrap(), &p, Stop::never())
            .unwrap()
            .to_f32();
        let (n8, m8) = diff(&got8, &want);
        let len = want.data().len();
        eprintln!("{name}: bilateral8 differs from OpenCV in {n8} of {len} samples (max {m8})");
        assert!(
            m8 <= 1 && n8 * 10_000 <= len,
            "{name}: bilateral8 {n8} samples differ, max {m8}"
        );
        let grid = bilateral(
            &img,
            &BilateralParams {
                method: BilateralMethod::Grid,
                ..p
            },
            Stop::never(),
        )
        .unwrap();
        let gdb = psnr(&grid, &got, 1.0).unwrap();
        eprintln!("{name}: grid vs exact PSNR {gdb:.1} dB");
        assert!(gdb > 25.0, "{name}: grid {gdb} dB");
    }
}
