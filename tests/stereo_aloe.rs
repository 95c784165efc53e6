//! Full-size Aloe (1282 x 1110, OpenCV sample data of the Middlebury 2006 scene, committed in
//! `tests/data/opencv-aloe-stereo/`; GT: gray = disparity, 0 unknown) must run within the default
//! cost-volume budget. Ignored by default (1.6 GB and several seconds even in release); run with
//! `cargo test --release --test stereo_aloe -- --ignored --nocapture`.

mod common;

use fovea::kernels::Stop;
use fovea::kernels::stereo::{StereoParams, disparity};

#[test]
#[ignore = "1.6 GB cost volume: cargo test --release --test stereo_aloe -- --ignored"]
fn aloe_full_size_runs_within_budget() {
    let l = common::load_rgb("opencv-aloe-stereo/aloeL.jpg");
    let r = common::load_rgb("opencv-aloe-stereo/aloeR.jpg");
    let p = StereoParams {
        min_disparity: 32,
        max_disparity: 224,
        ..StereoParams::default()
    };
    let t = std::time::Instant::now();
    let m = disparity(&l, &r, &p, Stop::never()).unwrap();
    let secs = t.elapsed().as_secs_f64();
    let (_, _, gt) = common::load_levels("opencv-aloe-stereo/aloeGT.png");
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
