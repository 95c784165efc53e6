//! Accuracy on the Middlebury 2001/2003 pairs (Tsukuba, Venus, Teddy, Cones): percentage of
//! non-occluded pixels with `|d - gt| > 1` (invalid counts as wrong), against Hirschmuller's
//! published SGM figures. Same parameters for every pair; only the disparity range differs.

mod common;

use fovea::kernels::stereo::{Aggregation, StereoParams, disparity};
use fovea::kernels::{Image, Stop};

/// `(bad %, evaluated pixels)` of the nonocc region.
fn evaluate(scene: &str, d: &Image) -> (f64, usize) {
    let dir = format!("middlebury-stereo/{scene}");
    let info = std::fs::read_to_string(common::data(format!("{dir}/info.txt"))).unwrap();
    let scale: f32 = info.lines().next().unwrap().trim().parse().unwrap();
    let (w, h, gt) = common::load_levels(format!("{dir}/groundtruth.png"));
    let (_, _, mask) = common::load_levels(format!("{dir}/nonocc.png"));
    assert_eq!((w, h), d.dims());
    let mut bad = 0usize;
    let mut n = 0usize;
    for i in 0..w * h {
        if mask[i] != 255 || gt[i] == 0 {
            continue;
        }
        n += 1;
        let e = d.data()[i] - f32::from(gt[i]) / scale;
        if e.is_nan() || e.abs() > 1.0 {
            bad += 1;
        }
    }
    (100.0 * bad as f64 / n as f64, n)
}

/// The disparity range of each pair (from its data) and the published SGM bad-1.0 nonocc figure.
const PAIRS: [(&str, i32, f64); 4] = [
    ("tsukuba", 16, 3.26),
    ("venus", 20, 1.00),
    ("teddy", 60, 6.02),
    ("cones", 60, 3.06),
];

pub fn params_for(max_disparity: i32) -> StereoParams {
    StereoParams {
        min_disparity: 0,
        max_disparity,
        ..StereoParams::default()
    }
}

#[test]
fn middlebury_bad1_nonocc_below_published_sgm() {
    let mut failures = Vec::new();
    println!("| pair | bad>1 nonocc % | published SGM | measured / valid % |");
    println!("|---|---:|---:|---:|");
    for (scene, maxd, sgm) in PAIRS {
        let (left, right) = common::stereo_pair(scene);
        let m = disparity(&left, &right, &params_for(maxd), Stop::never()).unwrap();
        assert!(
            m.disparity.data().iter().all(|v| v.is_finite()),
            "filled output must be finite"
        );
        let (bad, _) = evaluate(scene, &m.disparity);
        let valid = 100.0 * m.valid.iter().filter(|&&v| v).count() as f64 / m.valid.len() as f64;
        println!("| {scene} | {bad:.2} | {sgm:.2} | {valid:.1} |");
        if bad >= sgm {
            failures.push(format!("{scene}: {bad:.2} >= {sgm:.2}"));
        }
    }
    assert!(failures.is_empty(), "{failures:?}");
}

/// The same table with belief propagation as the optimiser (default BP settings, same for every
/// pair). BP is an option, not the default: the bar is a regression bar, 1.25 x the published SGM
/// figure of each pair (what it scores is printed beside it).
#[test]
fn middlebury_bp_table() {
    let mut failures = Vec::new();
    println!("| pair | BP bad>1 nonocc % | published SGM | regression bar |");
    println!("|---|---:|---:|---:|");
    for (scene, maxd, sgm) in PAIRS {
        let (left, right) = common::stereo_pair(scene);
        let p = StereoParams {
            aggregation: Aggregation::Bp,
            ..params_for(maxd)
        };
        let m = disparity(&left, &right, &p, Stop::never()).unwrap();
        let (bad, _) = evaluate(scene, &m.disparity);
        let bar = 1.25 * sgm;
        println!("| {scene} | {bad:.2} | {sgm:.2} | {bar:.2} |");
        if bad >= bar {
            failures.push(format!("{scene}: {bad:.2} >= {bar:.2}"));
        }
    }
    assert!(failures.is_empty(), "{failures:?}");
}
