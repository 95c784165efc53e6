//! Full-size Aloe (1282 x 1110, OpenCV sample data of the Middlebury 2006 scene) must run within
//! the default cost-volume budget. Ignored by default (1.6 GB and several seconds even in
//! release); run with `cargo test --release --test stereo_aloe -- --ignored --nocapture`.
//! Reads `/work/shared/data/opencv-aloe-stereo` when present (GT: gray = disparity, 0 unknown).

use fovea::kernels::stereo::{StereoParams, disparity};
use fovea::kernels::{Image, Stop};

const DIR: &str = "/work/shared/data/opencv-aloe-stereo";

fn load_rgb(path: &str) -> Image {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{path}: {e}"))
        .to_rgb8();
    let (w, h) = img.dimensions();
    let data = img
        .into_raw()
        .into_iter()
        .map(|v| f32::from(v) / 255.0)
        .collect();
    Image::from_vec(w as usize, h as usize, 3, data).unwrap()
}

#[test]
#[ignore]
fn aloe_full_size_runs_within_budget() {
    if !std::path::Path::new(DIR).exists() {
        eprintln!("{DIR} absent, skipped");
        return;
    }
    let l = load_rgb(&format!("{DIR}/aloeL.jpg"));
    let r = load_rgb(&format!("{DIR}/aloeR.jpg"));
    let p = StereoParams {
        min_disparity: 32,
        max_disparity: 224,
        ..StereoParams::default()
    };
    let t = std::time::Instant::now();
    let m = disparity(&l, &r, &p, Stop::never()).unwrap();
    let secs = t.elapsed().as_secs_f64();
    let gt = image::open(format!("{DIR}/aloeGT.png"))
        .unwrap()
        .to_luma8()
        .into_raw();
    let (mut bad, mut n) = (0usize, 0usize);
    for (i, &g) in gt.iter().enumerate() {
        if g == 0 {
            continue;
        }
        n += 1;
        let e = m.disparity.data()[i] - f32::from(g);
        if e.is_nan() || e.abs() > 1.0 {
            bad += 1;
        }
    }
    let pct = 100.0 * bad as f64 / n as f64;
    println!(
        "aloe 1282x1110, 192 disparities: {secs:.2} s, bad>1 (all GT pixels, incl. occluded) {pct:.2} %"
    );
    assert_eq!(m.disparity.dims(), (1282, 1110));
    assert!(pct < 25.0, "{pct}");
}
