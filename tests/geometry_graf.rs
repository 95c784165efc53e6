//! Feature matching on real images: Oxford graf 1 -> 3 against its ground-truth homography
//! (peer: OpenCV ORB(4000) + ratio 0.8 + findHomography RANSAC 3 px on the same pair,
//! 1.178 px, measured by `bench/compare_geometry.py --accuracy-only` with OpenCV 5.1), and a
//! photo warped by a known homography with noise.

mod common;

use fovea::kernels::features::Keypoint;
use fovea::kernels::features::orb::{detect_and_describe, detect_and_describe8};
use fovea::kernels::geometry::image_match::{ImageMatchParams, match_images, match_images8};
use fovea::kernels::geometry::rng::Rng;
use fovea::kernels::warp::{WarpParams, WarpSampling, warp_perspective};
use fovea::kernels::{Image, Image8, Padding, Stop};
use nalgebra::{Matrix3, Vector3};

/// OpenCV's figure on this pair (mean error of the 4 corners and the centre, px).
const OPENCV_GRAF_1_3: f64 = 1.178;

fn h13() -> Matrix3<f64> {
    let text = std::fs::read_to_string(common::data("oxford-graf-homography/H1to3p.xml")).unwrap();
    let data = text
        .split("<data>")
        .nth(1)
        .unwrap()
        .split("</data>")
        .next()
        .unwrap();
    let v: Vec<f64> = data
        .split_whitespace()
        .map(|t| t.parse().unwrap())
        .collect();
    Matrix3::from_row_slice(&v)
}

fn map(h: &Matrix3<f64>, p: [f64; 2]) -> [f64; 2] {
    let v = h * Vector3::new(p[0], p[1], 1.0);
    [v[0] / v[2], v[1] / v[2]]
}

/// Transfer errors of the 4 corners and the centre of a `w x h` image.
fn corner_errors(a: &Matrix3<f64>, b: &Matrix3<f64>, w: usize, h: usize) -> Vec<f64> {
    let (x, y) = ((w - 1) as f64, (h - 1) as f64);
    [[0.0, 0.0], [x, 0.0], [x, y], [0.0, y], [x / 2.0, y / 2.0]]
        .iter()
        .map(|&p| {
            let (q, r) = (map(a, p), map(b, p));
            (q[0] - r[0]).hypot(q[1] - r[1])
        })
        .collect()
}

/// How many of `matches` the homography `truth` calls correct (within 3 px).
fn correct_matches(matches: &[([f64; 2], [f64; 2])], truth: &Matrix3<f64>) -> usize {
    matches
        .iter()
        .filter(|(p, q)| {
            let r = map(truth, *p);
            (r[0] - q[0]).hypot(r[1] - q[1]) < 3.0
        })
        .count()
}

#[test]
fn graf_1_to_3_is_at_least_as_accurate_as_opencv_orb() {
    let a = common::load_rgb("oxford-graf-homography/graf1.png");
    let b = common::load_rgb("oxford-graf-homography/graf3.png");
    let m = match_images(&a, &b, &ImageMatchParams::default(), Stop::never()).unwrap();
    let e = corner_errors(&m.fit.matrix, &h13(), a.width(), a.height());
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    // How many matches the ground truth calls correct (within 3 px).
    let truth = h13();
    let correct = correct_matches(&m.matches, &truth);
    println!(
        "graf 1 -> 3: {} + {} keypoints, {} matches ({correct} within 3 px of the truth), {} inliers, rms {:.3} px; corner and centre errors {e:.3?}, mean {mean:.3} px (OpenCV ORB: {OPENCV_GRAF_1_3} px)",
        m.keypoints_a,
        m.keypoints_b,
        m.matches.len(),
        m.fit.inliers.len(),
        m.fit.rms
    );
    assert!(mean <= OPENCV_GRAF_1_3, "mean corner error {mean} px");
}

/// Of `a`'s keypoints whose true position lies inside `b` (16 px from its edges), the share
/// with a keypoint of `b` within 2.5 px of it (the detector's repeatability).
fn repeatability(a: &[Keypoint], b: &[Keypoint], h: &Matrix3<f64>, w: f64, hh: f64) -> f64 {
    let (mut seen, mut found) = (0usize, 0usize);
    for k in a {
        let q = map(h, [k.x, k.y]);
        if q[0] < 16.0 || q[1] < 16.0 || q[0] > w - 17.0 || q[1] > hh - 17.0 {
            continue;
        }
        seen += 1;
        found += usize::from(b.iter().any(|p| (p.x - q[0]).hypot(p.y - q[1]) < 2.5));
    }
    found as f64 / seen.max(1) as f64
}

#[test]
fn graf_1_to_3_on_bytes_is_as_good_as_on_floats() {
    // The 8-bit files as bytes (the service's path for PNG and JPEG) and as floats `k / 255`.
    let bytes = |rel: &str| {
        let img = common::open(rel).to_rgb8();
        let (w, h) = img.dimensions();
        Image8::from_vec(w as usize, h as usize, 3, img.into_raw()).unwrap()
    };
    let (a8, b8) = (
        bytes("oxford-graf-homography/graf1.png"),
        bytes("oxford-graf-homography/graf3.png"),
    );
    let (a, b) = (a8.to_f32(), b8.to_f32());
    let truth = h13();
    let p = ImageMatchParams::default();
    let mut figures = Vec::new();
    for on_bytes in [false, true] {
        let (fa, fb) = if on_bytes {
            (
                detect_and_describe8(&a8, &p.features, Stop::never()).unwrap(),
                detect_and_describe8(&b8, &p.features, Stop::never()).unwrap(),
            )
        } else {
            (
                detect_and_describe(&a, &p.features, Stop::never()).unwrap(),
                detect_and_describe(&b, &p.features, Stop::never()).unwrap(),
            )
        };
        let rep = repeatability(
            &fa.keypoints,
            &fb.keypoints,
            &truth,
            b.width() as f64,
            b.height() as f64,
        );
        let m = if on_bytes {
            match_images8(&a8, &b8, &p, Stop::never()).unwrap()
        } else {
            match_images(&a, &b, &p, Stop::never()).unwrap()
        };
        let e = corner_errors(&m.fit.matrix, &truth, a.width(), a.height());
        let mean = e.iter().sum::<f64>() / e.len() as f64;
        let correct = correct_matches(&m.matches, &truth);
        println!(
            "graf 1 -> 3 on {}: {} + {} keypoints, repeatability {rep:.3}, {} matches ({correct} within 3 px of the truth), {} inliers, rms {:.3} px, mean corner error {mean:.3} px",
            if on_bytes { "bytes" } else { "floats" },
            m.keypoints_a,
            m.keypoints_b,
            m.matches.len(),
            m.fit.inliers.len(),
            m.fit.rms
        );
        assert!(mean <= OPENCV_GRAF_1_3, "mean corner error {mean} px");
        figures.push((rep, correct, m.fit.inliers.len()));
    }
    let (f, b) = (figures[0], figures[1]);
    assert!(
        b.0 >= 0.95 * f.0,
        "repeatability {} on bytes, {} on floats",
        b.0,
        f.0
    );
    assert!(
        b.1 * 10 >= f.1 * 9,
        "correct matches {} on bytes, {} on floats",
        b.1,
        f.1
    );
    assert!(
        b.2 * 10 >= f.2 * 9,
        "inliers {} on bytes, {} on floats",
        b.2,
        f.2
    );
}

/// `home.jpg`, the same photo warped bicubically by a known homography (zero outside) with
/// Gaussian noise of sigma 0.02 added and clamped to [0, 1], and that homography.
fn home_and_a_noisy_warp() -> (Image, Image, Matrix3<f64>) {
    let photo = common::load_rgb("images/home.jpg");
    let (w, h) = photo.dims();
    let truth = Matrix3::new(0.92, 0.12, 18.0, -0.07, 0.95, 25.0, 1.2e-4, -6e-5, 1.0);
    let p = WarpParams {
        sampling: WarpSampling::Bicubic,
        padding: Padding::Zero,
        ..WarpParams::new(w, h)
    };
    let mut warped = warp_perspective(&photo, &truth, &p, Stop::never()).unwrap();
    let mut r = Rng::new(12);
    for v in warped.data_mut() {
        *v = (*v + 0.02 * r.normal() as f32).clamp(0.0, 1.0);
    }
    (photo, warped, truth)
}

#[test]
fn a_photo_warped_by_a_known_homography_with_noise_is_matched_back() {
    let (photo, warped, truth) = home_and_a_noisy_warp();
    let (w, h) = photo.dims();
    let m = match_images(&photo, &warped, &ImageMatchParams::default(), Stop::never()).unwrap();
    let e = corner_errors(&m.fit.matrix, &truth, w, h);
    let worst = e[..4].iter().copied().fold(0.0, f64::max);
    println!(
        "home.jpg {w} x {h} warped, noise 0.02: {} matches, {} inliers; corner errors {e:.3?}, worst {worst:.3} px",
        m.matches.len(),
        m.fit.inliers.len()
    );
    assert!(worst < 1.0, "worst corner error {worst} px");
}

#[test]
fn a_photo_warped_by_a_known_homography_with_noise_is_matched_back_on_bytes() {
    // The previous test's pair rounded to bytes, matched on bytes.
    let (photo, warped, truth) = home_and_a_noisy_warp();
    let (w, h) = photo.dims();
    let (a, b) = (
        Image8::from_f32_rounded(&photo),
        Image8::from_f32_rounded(&warped),
    );
    let m = match_images8(&a, &b, &ImageMatchParams::default(), Stop::never()).unwrap();
    let e = corner_errors(&m.fit.matrix, &truth, w, h);
    let worst = e[..4].iter().copied().fold(0.0, f64::max);
    println!(
        "home.jpg {w} x {h} warped, noise 0.02, on bytes: {} matches, {} inliers; corner errors {e:.3?}, worst {worst:.3} px",
        m.matches.len(),
        m.fit.inliers.len()
    );
    assert!(worst < 1.0, "worst corner error {worst} px");
}

#[test]
fn two_overlapping_crops_stitch_back_into_the_photo() {
    use fovea::kernels::geometry::stitch::{StitchParams, stitch};
    let photo = common::load_rgb("images/home.jpg");
    let (w, h) = photo.dims();
    let crop = |x0: usize, cw: usize| Image::from_fn(cw, h, 3, |x, y, c| photo.get(x0 + x, y, c));
    let (a, b) = (crop(0, 320), crop(192, 320));
    let p = stitch(&[a, b], &StitchParams::default(), Stop::never()).unwrap();
    let (pw, ph) = p.image.dims();
    // Panorama pixel (u, v) is position (u, v) - t of crop 0's frame, which is the photo's.
    let t = p.homographies[0];
    let (ox, oy) = (-t[(0, 2)], -t[(1, 2)]);
    let (mut sum, mut n, mut seam_sum, mut seam_n, mut worst_col) = (0.0f64, 0, 0.0f64, 0, 0.0f64);
    let mut worst_at = 0;
    for u in 0..pw {
        let (mut col, mut cn) = (0.0f64, 0);
        for v in 0..ph {
            let (x, y) = (u as f64 + ox, v as f64 + oy);
            let (xi, yi) = (x.round() as isize, y.round() as isize);
            if (x - xi as f64).abs() > 1e-6
                || xi < 0
                || yi < 0
                || xi >= w as isize
                || yi >= h as isize
            {
                continue;
            }
            for c in 0..3 {
                let d = f64::from(
                    (p.image.get(u, v, c) - photo.get(xi as usize, yi as usize, c)).abs(),
                );
                sum += d;
                n += 1;
                col += d;
                cn += 1;
                if (176..336).contains(&xi) {
                    seam_sum += d;
                    seam_n += 1;
                }
            }
        }
        // The panorama's own outermost columns are resampling edges, not seams.
        if cn > 0 && u > 0 && u + 1 < pw && col / cn as f64 > worst_col {
            worst_col = col / cn as f64;
            worst_at = u;
        }
    }
    let mean = sum / n.max(1) as f64;
    let seam = seam_sum / seam_n.max(1) as f64;
    println!(
        "stitched {pw} x {ph} (photo {w} x {h}), offset ({ox:.3}, {oy:.3}), inliers {:?}: mean |panorama - photo| {mean:.4}, over the overlap {seam:.4}, worst column {worst_col:.4} (panorama column {worst_at})",
        p.inliers
    );
    assert!(
        (pw as f64 / w as f64 - 1.0).abs() <= 0.05 && (ph as f64 / h as f64 - 1.0).abs() <= 0.05
    );
    assert!(n > 3 * w * h * 9 / 10, "compared {n} samples");
    assert!(
        mean < 0.02 && seam < 0.02 && worst_col < 0.04,
        "{mean} {seam} {worst_col}"
    );
}

#[test]
fn stitching_graf_1_and_3_registers_them_as_accurately_as_opencv_orb() {
    use fovea::kernels::Image8;
    use fovea::kernels::geometry::stitch::{StitchParams, stitch, stitch8};
    let a = common::load_rgb("oxford-graf-homography/graf1.png");
    let b = common::load_rgb("oxford-graf-homography/graf3.png");
    let p = stitch(
        &[a.clone(), b.clone()],
        &StitchParams::default(),
        Stop::never(),
    )
    .unwrap();
    // Image 0 to panorama, then panorama to image 1.
    let h = p.homographies[1].try_inverse().unwrap() * p.homographies[0];
    let e = corner_errors(&h, &h13(), a.width(), a.height());
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    println!(
        "stitch graf 1 + 3: panorama {:?}, inliers {:?}; corner and centre errors of 1 -> 3 {e:.3?}, mean {mean:.3} px (OpenCV ORB: {OPENCV_GRAF_1_3} px)",
        p.image.dims(),
        p.inliers
    );
    assert!(mean <= OPENCV_GRAF_1_3, "mean corner error {mean} px");
    // On the files' bytes: features by ORB's 8-bit pipeline, as accurate as OpenCV too.
    let bytes = [
        Image8::from_f32_exact(&a).unwrap(),
        Image8::from_f32_exact(&b).unwrap(),
    ];
    let q = stitch8(&bytes, &StitchParams::default(), Stop::never()).unwrap();
    let h = q.homographies[1].try_inverse().unwrap() * q.homographies[0];
    let e = corner_errors(&h, &h13(), a.width(), a.height());
    let mean8 = e.iter().sum::<f64>() / e.len() as f64;
    println!(
        "stitch8 graf 1 + 3: panorama {:?}, inliers {:?}; errors {e:.3?}, mean {mean8:.3} px",
        q.image.dims(),
        q.inliers
    );
    assert!(
        mean8 <= OPENCV_GRAF_1_3,
        "mean corner error on bytes {mean8} px"
    );
}
