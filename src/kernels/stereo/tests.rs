//! Unit tests of the stereo kernels against slow references and analytic cases.

use super::aggregate::{Arms, box_arms, cross_aggregate, horizontal_mean, vertical_mean};
use super::cost::{CostVolume, census_reference, census_transform};
use super::sgm::{SgmSettings, sgm, sgm_portable, sgm_reference, sgm_with};
use super::*;
use crate::kernels::testutil::rng;

fn random_volume(w: usize, h: usize, nd: usize, seed: u64) -> CostVolume {
    let mut rnd = rng(seed);
    CostVolume {
        width: w,
        height: h,
        ndisp: nd,
        data: (0..w * h * nd).map(|_| (rnd() % 1025) as u16).collect(),
    }
}

#[test]
fn census_matches_reference() {
    let (w, h) = (23, 17);
    let mut rnd = rng(7);
    let g: Vec<u8> = (0..w * h).map(|_| rnd() as u8).collect();
    for (cw, ch) in [(9, 7), (5, 5), (3, 1)] {
        let c = census_transform(&g, w, h, cw, ch);
        for y in 0..h {
            for x in 0..w {
                assert_eq!(c[y * w + x], census_reference(&g, w, h, cw, ch, x, y));
            }
        }
    }
}

#[test]
fn sgm_matches_reference() {
    let (w, h) = (13, 11);
    let mut rnd = rng(11);
    let g: Vec<u8> = (0..w * h).map(|_| rnd() as u8).collect();
    // Label counts below, at and above the 16- and 32-lane SIMD widths.
    for nd in [7, 16, 20, 32, 33, 64, 65] {
        let vol = random_volume(w, h, nd, 3 + nd as u64);
        for paths in [4, 8] {
            for tau in [0.0, 8.0] {
                let st = SgmSettings {
                    p1: 50,
                    p2: 600,
                    tau,
                    paths,
                };
                let want = sgm_reference(&vol, &g, &st);
                assert_eq!(sgm(&vol, &g, &st, Stop::never()).unwrap(), want);
                for isa in crate::kernels::cpu::available() {
                    let got = sgm_with(&vol, &g, &st, isa, Stop::never()).unwrap();
                    assert_eq!(got, want, "{isa:?}, {nd} labels, {paths} paths");
                }
                assert_eq!(sgm_portable(&vol, &g, &st).unwrap(), want);
            }
        }
    }
    // One disparity only.
    let vol = random_volume(w, h, 1, 5);
    let st = SgmSettings {
        p1: 50,
        p2: 600,
        tau: 0.0,
        paths: 8,
    };
    assert_eq!(
        sgm(&vol, &g, &st, Stop::never()).unwrap(),
        sgm_reference(&vol, &g, &st)
    );
    assert_eq!(
        sgm_portable(&vol, &g, &st).unwrap(),
        sgm_reference(&vol, &g, &st)
    );
}

#[test]
fn box_filter_matches_reference() {
    let (w, h, nd, r) = (12, 9, 3, 2);
    let mut vol = random_volume(w, h, nd, 9);
    let src = vol.data.clone();
    let a = box_arms(w, h, r);
    horizontal_mean(&mut vol, &a, Stop::never()).unwrap();
    vertical_mean(&mut vol, &a, Stop::never()).unwrap();
    for y in 0..h {
        for x in 0..w {
            for k in 0..nd {
                let mut sum = 0f64;
                let mut n = 0;
                for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                    for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                        sum += f64::from(src[(yy * w + xx) * nd + k]);
                        n += 1;
                    }
                }
                let got = f64::from(vol.data[(y * w + x) * nd + k]);
                // Two roundings of a mean of means (equal row counts: the exact mean).
                assert!(
                    (got - sum / n as f64).abs() <= 1.0,
                    "{got} vs {}",
                    sum / n as f64
                );
            }
        }
    }
}

/// Random cross arms inside a `w x h` image.
fn random_arms(w: usize, h: usize, seed: u64) -> Arms {
    let mut rnd = rng(seed);
    let mut arm = |room: usize| (rnd() as usize % (room + 1)).min(17) as u16;
    let (mut left, mut right, mut up, mut down) = (vec![], vec![], vec![], vec![]);
    for y in 0..h {
        for x in 0..w {
            left.push(arm(x));
            right.push(arm(w - 1 - x));
            up.push(arm(y));
            down.push(arm(h - 1 - y));
        }
    }
    Arms {
        left,
        right,
        up,
        down,
    }
}

#[test]
fn fused_cross_passes_equal_single_passes() {
    // Widths of one, several and ragged column strips; rounds fusing up to two passes.
    for (w, h, nd, iterations, seed) in [
        (1, 5, 3, 2, 1),
        (37, 9, 4, 2, 2),
        (40, 23, 64, 3, 3),
        (5, 1, 7, 4, 4),
        (70, 400, 48, 2, 5),
    ] {
        let arms = random_arms(w, h, seed);
        let mut fused = random_volume(w, h, nd, seed);
        let mut single = CostVolume {
            width: w,
            height: h,
            ndisp: nd,
            data: fused.data.clone(),
        };
        cross_aggregate(&mut fused, &arms, iterations, Stop::never()).unwrap();
        for i in 0..iterations {
            if i % 2 == 0 {
                horizontal_mean(&mut single, &arms, Stop::never()).unwrap();
                vertical_mean(&mut single, &arms, Stop::never()).unwrap();
            } else {
                vertical_mean(&mut single, &arms, Stop::never()).unwrap();
                horizontal_mean(&mut single, &arms, Stop::never()).unwrap();
            }
        }
        assert!(
            fused.data == single.data,
            "{w}x{h}x{nd}, {iterations} rounds"
        );
    }
}

#[test]
fn fill_holes_matches_walking_reference() {
    use super::refine::{OCCLUDED, fill_holes, fill_one};
    for (w, h, c, invalid_pct, seed) in [
        (1, 1, 1, 100, 1),
        (7, 1, 3, 50, 2),
        (1, 9, 1, 70, 3),
        (23, 17, 3, 30, 4),
        (31, 12, 1, 90, 5),
        (16, 16, 3, 100, 6),
        (40, 30, 3, 5, 7),
    ] {
        let mut rnd = rng(seed);
        let n = w * h;
        let lab: Vec<i32> = (0..n).map(|_| (rnd() % 20) as i32).collect();
        let state: Vec<u8> = (0..n)
            .map(|_| match rnd() % 100 {
                v if v >= invalid_pct => VALID,
                v if v % 2 == 0 => OCCLUDED,
                _ => MISMATCH,
            })
            .collect();
        let img: Vec<u8> = (0..n * c).map(|_| (rnd() % 7) as u8).collect();
        for by_colour in [false, true] {
            let mut got = lab.clone();
            fill_holes(&mut got, &state, &img, c, w, h, by_colour);
            let colour = |p: usize| &img[p * c..p * c + c];
            for p in 0..n {
                let want = if state[p] == VALID {
                    lab[p]
                } else {
                    fill_one(p, &lab, &state, &colour, w, h, by_colour)
                };
                assert_eq!(got[p], want, "{w}x{h}x{c} pixel {p}, by colour {by_colour}");
            }
        }
    }
}

#[test]
fn wta_of_two_sweeps_equals_wta_of_their_sum() {
    for (w, h, nd, min_d, ratio, seed) in [(9, 3, 6, 0, 0.0, 1), (40, 4, 64, -2, 0.1, 2)] {
        let a = random_volume(w, h, nd, seed).data;
        let b = random_volume(w, h, nd, seed + 10).data;
        let sum: Vec<u16> = a.iter().zip(&b).map(|(&x, &y)| x + y).collect();
        let want = super::refine::wta(&sum, w, h, nd, min_d, ratio);
        let mut s = a.clone();
        let got = super::refine::wta_sum(&mut s, &b, w, h, nd, min_d, ratio);
        assert_eq!(s, sum);
        assert_eq!(got, want);
    }
}

/// A textured random image and its right view shifted by a constant disparity.
fn shifted_pair(w: usize, h: usize, d: usize) -> (Image, Image) {
    let mut rnd = rng(1);
    let tex: Vec<f32> = (0..(w + d) * h)
        .map(|_| (rnd() % 256) as f32 / 255.0)
        .collect();
    let left = Image::from_fn(w, h, 1, |x, y, _| tex[y * (w + d) + x]);
    let right = Image::from_fn(w, h, 1, |x, y, _| tex[y * (w + d) + x + d]);
    (left, right)
}

#[test]
fn constant_shift_is_recovered_by_every_method() {
    let (w, h, d) = (48, 32, 5);
    let (left, right) = shifted_pair(w, h, d);
    for cost in [
        MatchingCost::Census,
        MatchingCost::AdCensus,
        MatchingCost::Sad,
        MatchingCost::Bt,
        MatchingCost::Gradient,
    ] {
        for (agg, filter) in [
            (Aggregation::Sgm, CostFilter::Cross),
            (Aggregation::Wta, CostFilter::Box),
            (Aggregation::Wta, CostFilter::Bilateral),
            (Aggregation::Sgm, CostFilter::None),
            (Aggregation::Bp, CostFilter::Cross),
        ] {
            let p = StereoParams {
                min_disparity: 0,
                max_disparity: 12,
                cost,
                aggregation: agg,
                cost_filter: filter,
                ..StereoParams::default()
            };
            let m = disparity(&left, &right, &p, Stop::never()).unwrap();
            // Interior pixels whose match is inside the right image.
            let mut bad = 0;
            let mut n = 0;
            for y in 4..h - 4 {
                for x in d + 6..w - 6 {
                    n += 1;
                    let v = m.disparity.get(x, y, 0);
                    if (v - d as f32).abs() > 0.5 {
                        bad += 1;
                    }
                }
            }
            assert!(bad * 50 <= n, "{cost:?} {agg:?} {filter:?}: {bad}/{n} bad");
            assert!(m.disparity.data().iter().all(|v| v.is_finite()));
        }
    }
}

#[test]
fn occluded_left_border_is_flagged_and_filled() {
    let (w, h, d) = (40, 24, 6);
    let (left, right) = shifted_pair(w, h, d);
    let p = StereoParams {
        max_disparity: 10,
        ..StereoParams::default()
    };
    let m = disparity(&left, &right, &p, Stop::never()).unwrap();
    // Columns x < d have no match in the right image.
    for y in 0..h {
        for x in 0..d.min(3) {
            assert!(!m.valid[y * w + x], "({x},{y}) should be invalid");
        }
    }
    let p = StereoParams {
        fill_holes: false,
        median: 0,
        ..p
    };
    let m = disparity(&left, &right, &p, Stop::never()).unwrap();
    assert!(m.disparity.get(0, h / 2, 0).is_nan());
}

#[test]
fn budget_and_parameters_are_validated() {
    // Wider than the default 64 disparities, which must stay under the width.
    let (left, right) = shifted_pair(80, 16, 2);
    let p = StereoParams {
        max_disparity: 64,
        max_cost_volume_bytes: 1000,
        ..StereoParams::default()
    };
    match disparity(&left, &right, &p, Stop::never()) {
        Err(KernelError::Invalid { field, .. }) => assert_eq!(field, "max_disparity"),
        other => panic!("{other:?}"),
    }
    for (p, f) in [
        (
            StereoParams {
                max_disparity: 0,
                ..StereoParams::default()
            },
            "max_disparity",
        ),
        (
            StereoParams {
                census_width: 8,
                ..StereoParams::default()
            },
            "census_width",
        ),
        (
            StereoParams {
                census_width: 11,
                census_height: 9,
                ..StereoParams::default()
            },
            "census_height",
        ),
        (
            StereoParams {
                sgm_paths: 5,
                ..StereoParams::default()
            },
            "sgm_paths",
        ),
        (
            StereoParams {
                p2: 0.01,
                ..StereoParams::default()
            },
            "p2",
        ),
        (
            StereoParams {
                median: 4,
                ..StereoParams::default()
            },
            "median",
        ),
    ] {
        match disparity(&left, &right, &p, Stop::never()) {
            Err(KernelError::Invalid { field, .. }) => assert_eq!(field, f),
            other => panic!("{f}: {other:?}"),
        }
    }
    // As many disparities as columns leaves no column matched.
    let wide = StereoParams {
        max_disparity: 80,
        ..StereoParams::default()
    };
    match disparity(&left, &right, &wide, Stop::never()) {
        Err(KernelError::Invalid { field, .. }) => assert_eq!(field, "max_disparity"),
        other => panic!("{other:?}"),
    }
    let small = Image::zeros(8, 16, 1);
    assert!(matches!(
        disparity(&left, &small, &StereoParams::default(), Stop::never()),
        Err(KernelError::Invalid { .. })
    ));
    assert_eq!(
        estimate_cost_volume_bytes(450, 375, 64, Aggregation::Sgm, CostFilter::Cross),
        450 * 375 * 64 * 6
    );
    assert_eq!(
        estimate_cost_volume_bytes(450, 375, 64, Aggregation::Bp, CostFilter::Cross),
        450 * 375 * 64 * 22
    );
    for (field, p) in [
        (
            "bp_truncation",
            StereoParams {
                bp_smoothness: 0.5,
                bp_truncation: 0.2,
                ..StereoParams::default()
            },
        ),
        (
            "bp_levels",
            StereoParams {
                bp_levels: 0,
                ..StereoParams::default()
            },
        ),
        (
            "bp_iterations",
            StereoParams {
                bp_iterations: 65,
                ..StereoParams::default()
            },
        ),
    ] {
        match disparity(&left, &left, &p, Stop::never()) {
            Err(KernelError::Invalid { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: {other:?}"),
        }
    }
}

#[test]
fn cancellation_is_honoured() {
    let (left, right) = shifted_pair(32, 32, 2);
    let flag = std::sync::atomic::AtomicBool::new(true);
    let r = disparity(
        &left,
        &right,
        &StereoParams {
            max_disparity: 8,
            ..StereoParams::default()
        },
        Stop::new(&flag),
    );
    assert_eq!(r, Err(KernelError::Cancelled));
}

#[test]
fn depth_and_point_cloud() {
    let d = Image::from_vec(2, 2, 1, vec![10.0, 20.0, f32::NAN, 0.0]).unwrap();
    let z = depth_from_disparity(&d, 100.0, 0.5, 0.0).unwrap();
    assert_eq!(z.get(0, 0, 0), 5.0);
    assert_eq!(z.get(1, 0, 0), 2.5);
    assert!(z.get(0, 1, 0).is_nan() && z.get(1, 1, 0).is_nan());
    assert!(depth_from_disparity(&d, 0.0, 1.0, 0.0).is_err());
    let k = Intrinsics {
        fx: 100.0,
        fy: 100.0,
        cx: 0.0,
        cy: 0.0,
    };
    let ply = point_cloud_ply(&d, Some(&Image::filled(2, 2, 3, 1.0)), &k, 0.5, 0.0, 0.0).unwrap();
    assert!(ply.starts_with("ply\nformat ascii 1.0\nelement vertex 2\n"));
    let lines: Vec<&str> = ply
        .lines()
        .skip_while(|l| *l != "end_header")
        .skip(1)
        .collect();
    assert_eq!(
        lines,
        vec![
            "0.000000 0.000000 5.000000 255 255 255",
            "0.025000 0.000000 2.500000 255 255 255"
        ]
    );
    let c = colorize_disparity(&d, 0.0, 20.0);
    assert_eq!(c.channels(), 3);
    assert_eq!(&c.data()[6..9], &[0.0, 0.0, 0.0]);
    let top = crate::kernels::color::colormap::Colormap::Turbo.map(1.0);
    assert_eq!(&c.data()[3..6], &top);
}

#[test]
fn cross_arms_match_reference() {
    use super::aggregate::{CrossSettings, arm_reference, cross_arms};
    let mut rnd = rng(3);
    for (w, h, c) in [(37, 29, 3), (20, 41, 1), (1, 9, 3), (9, 1, 1)] {
        // Piecewise-constant blocks with small noise, so arms run long and stop at the edges.
        let img: Vec<u8> = (0..w * h * c)
            .map(|i| {
                let (x, y) = ((i / c) % w, (i / c) / w);
                let base = ((x / 7 + 3 * (y / 5)) % 4) as u32 * 50;
                (base + (rnd() % 9) as u32) as u8
            })
            .collect();
        let packed = super::cost::pack(&img, c);
        for s in [
            CrossSettings {
                l1: 34,
                l2: 17,
                tau1: 20,
                tau2: 6,
            },
            CrossSettings {
                l1: 5,
                l2: 0,
                tau1: 12,
                tau2: 10,
            },
        ] {
            let a = cross_arms(&img, w, h, c, &s);
            for y in 0..h {
                for x in 0..w {
                    let p = y * w + x;
                    let r = |step: isize, max: usize| arm_reference(&packed, p, step, max, &s);
                    assert_eq!(a.left[p], r(-1, x), "left {x},{y}");
                    assert_eq!(a.right[p], r(1, w - 1 - x), "right {x},{y}");
                    assert_eq!(a.up[p], r(-(w as isize), y), "up {x},{y}");
                    assert_eq!(a.down[p], r(w as isize, h - 1 - y), "down {x},{y}");
                }
            }
        }
    }
}

#[test]
fn median_filter_matches_reference() {
    let (w, h) = (17, 11);
    let mut rnd = rng(5);
    let d: Vec<f32> = (0..w * h)
        .map(|_| {
            let v = rnd() % 40;
            if v == 0 { f32::NAN } else { v as f32 * 0.25 }
        })
        .collect();
    for size in [3, 5] {
        let got = super::refine::median_filter(&d, w, h, size);
        let r = size / 2;
        for y in 0..h {
            for x in 0..w {
                let p = y * w + x;
                if d[p].is_nan() {
                    assert!(got[p].is_nan());
                    continue;
                }
                let mut win: Vec<f32> = (y.saturating_sub(r)..(y + r + 1).min(h))
                    .flat_map(|yy| {
                        (x.saturating_sub(r)..(x + r + 1).min(w)).map(move |xx| (yy, xx))
                    })
                    .map(|(yy, xx)| d[yy * w + xx])
                    .filter(|v| !v.is_nan())
                    .collect();
                win.sort_by(f32::total_cmp);
                assert_eq!(got[p], win[win.len() / 2], "{size} at {x},{y}");
            }
        }
    }
}

#[test]
fn wta_uniqueness_matches_definition() {
    let (w, h, nd) = (9, 4, 6);
    let vol = random_volume(w, h, nd, 21);
    for ratio in [0.0f32, 0.05, 0.3] {
        let (lab, _, unique) = super::refine::wta(&vol.data, w, h, nd, 0, ratio);
        for p in 0..w * h {
            let sp = &vol.data[p * nd..(p + 1) * nd];
            let best = lab[p] as usize;
            assert!(sp.iter().all(|&v| v >= sp[best]));
            assert!(sp[..best].iter().all(|&v| v > sp[best]), "first minimum");
            let want = ratio == 0.0
                || !sp.iter().enumerate().any(|(k, &v)| {
                    k.abs_diff(best) > 1 && f32::from(v) * (1.0 - ratio) < f32::from(sp[best])
                });
            assert_eq!(unique[p], want);
        }
    }
}

/// Both views' winners against the definition, with ties (values in `0..4`), negative and
/// positive `min_disparity`, and more labels than columns.
#[test]
fn wta_labels_match_definition() {
    for (w, h, nd, min_d, seed) in [
        (9, 3, 6, 0, 1),
        (13, 2, 33, -3, 2),
        (5, 2, 70, 2, 3),
        (40, 2, 64, 0, 4),
    ] {
        let mut vol = random_volume(w, h, nd, seed);
        if seed % 2 == 1 {
            vol.data.iter_mut().for_each(|v| *v %= 4);
        }
        let (lab, right, _) = super::refine::wta(&vol.data, w, h, nd, min_d, 0.0);
        for y in 0..h {
            for x in 0..w {
                let sp = &vol.data[(y * w + x) * nd..][..nd];
                let m = *sp.iter().min().unwrap();
                let first = sp.iter().position(|&v| v == m).unwrap() as i32;
                assert_eq!(lab[y * w + x], first, "left {x},{y}");
            }
            for xr in 0..w as i32 {
                let mut want = (u16::MAX as u32 + 1, -1);
                for k in 0..nd as i32 {
                    let x = xr + min_d + k;
                    if (0..w as i32).contains(&x) {
                        let v = u32::from(vol.data[(y * w + x as usize) * nd + k as usize]);
                        if v < want.0 {
                            want = (v, k);
                        }
                    }
                }
                assert_eq!(
                    right[y * w + xr as usize],
                    want.1,
                    "right {xr},{y} (nd {nd}, min_d {min_d})"
                );
            }
        }
    }
}

#[test]
fn ad_census_volume_matches_definition() {
    use super::cost::{CostSettings, cost_volume};
    let (w, h, c) = (19, 7, 3);
    let mut rnd = rng(8);
    let l: Vec<u8> = (0..w * h * c).map(|_| rnd() as u8).collect();
    let r: Vec<u8> = (0..w * h * c).map(|_| rnd() as u8).collect();
    let gray = |img: &[u8]| -> Vec<u8> {
        img.chunks_exact(c)
            .map(|p| ((p.iter().map(|&v| u32::from(v)).sum::<u32>() + 1) / 3) as u8)
            .collect()
    };
    let (gl, gr) = (gray(&l), gray(&r));
    for (cost, min_d, nd) in [
        (MatchingCost::AdCensus, -3, 9),
        (MatchingCost::AdCensus, 2, 5),
        (MatchingCost::Census, 0, 20),
    ] {
        let s = CostSettings {
            cost,
            census_width: 5,
            census_height: 3,
            lambda_census: 30.0,
            lambda_ad: 10.0,
            truncation: 32.0,
        };
        let vol = cost_volume(&l, &r, &gl, &gr, w, h, c, min_d, nd, &s, Stop::never()).unwrap();
        for y in 0..h {
            for x in 0..w {
                let cl = census_reference(&gl, w, h, 5, 3, x, y);
                for k in 0..nd {
                    let xr = (x as i32 - min_d - k as i32).clamp(0, w as i32 - 1) as usize;
                    let hd = (cl ^ census_reference(&gr, w, h, 5, 3, xr, y)).count_ones() as f32;
                    let ad = (0..c)
                        .map(|i| {
                            f32::from(l[(y * w + x) * c + i].abs_diff(r[(y * w + xr) * c + i]))
                        })
                        .sum::<f32>()
                        / c as f32;
                    let v = match cost {
                        MatchingCost::Census => hd / 14.0,
                        _ => 0.5 * ((1.0 - (-hd / 30.0).exp()) + (1.0 - (-ad / 10.0).exp())),
                    };
                    let want = (v * 1024.0).round() as u16;
                    let got = vol.data[(y * w + x) * nd + k];
                    assert!(
                        got.abs_diff(want) <= 1,
                        "{cost:?} {x},{y},{k}: {got} vs {want}"
                    );
                }
            }
        }
    }
}

#[test]
fn bp_message_is_the_brute_force_minimum() {
    let mut rnd = rng(4);
    let mut tmp = vec![0u32; 11];
    let mut out = vec![0u16; 11];
    for (s, t) in [(3u32, 20u32), (10, 10), (0, 7), (50, 1000)] {
        for _ in 0..20 {
            let h: Vec<u32> = (0..11).map(|_| 100 + (rnd() % 60) as u32).collect();
            super::bp::message(&h, s, t, &mut tmp, &mut out);
            let want: Vec<u32> = (0..11)
                .map(|k2| {
                    (0..11usize)
                        .map(|k| h[k] + (s * k.abs_diff(k2) as u32).min(t))
                        .min()
                        .unwrap()
                })
                .collect();
            let lo = *want.iter().min().unwrap();
            for k in 0..11 {
                assert_eq!(u32::from(out[k]), want[k] - lo, "s {s} t {t} label {k}");
            }
        }
    }
}

#[test]
fn bp_single_scale_matches_reference() {
    use super::bp::{BpSettings, bp, bp_reference};
    for (w, h, nd) in [(7, 5, 6), (4, 9, 3), (1, 6, 4), (8, 1, 5)] {
        let vol = random_volume(w, h, nd, (w * h * nd) as u64);
        for iterations in [1, 4] {
            let s = BpSettings {
                slope: 90,
                truncation: 400,
                iterations,
                levels: 1,
            };
            assert_eq!(bp(&vol, &s, Stop::never()).unwrap(), bp_reference(&vol, &s));
        }
    }
}

/// On a chain (a tree) min-sum BP is exact: after enough iterations the beliefs are the
/// min-marginals of the energy up to a constant per node. Checked against enumeration of all
/// labellings of a 4-node chain, single-scale and multi-scale.
#[test]
fn bp_on_a_chain_gives_the_exact_min_marginals() {
    use super::bp::{BpSettings, bp};
    let (w, nd) = (4, 3);
    let vol = random_volume(w, 1, nd, 77);
    let (slope, truncation) = (300u32, 500u32);
    let v = |a: usize, b: usize| (slope * a.abs_diff(b) as u32).min(truncation);
    let mut mm = vec![u32::MAX; w * nd];
    for code in 0..nd.pow(w as u32) {
        let f: Vec<usize> = (0..w).map(|i| code / nd.pow(i as u32) % nd).collect();
        let e: u32 = (0..w)
            .map(|i| u32::from(vol.data[i * nd + f[i]]))
            .sum::<u32>()
            + (1..w).map(|i| v(f[i - 1], f[i])).sum::<u32>();
        for i in 0..w {
            mm[i * nd + f[i]] = mm[i * nd + f[i]].min(e);
        }
    }
    for levels in [1, 3] {
        let s = BpSettings {
            slope,
            truncation,
            iterations: 8,
            levels,
        };
        let b = bp(&vol, &s, Stop::never()).unwrap();
        for i in 0..w {
            let bl = &b[i * nd..(i + 1) * nd];
            let ml = &mm[i * nd..(i + 1) * nd];
            let (b0, m0) = (*bl.iter().min().unwrap(), *ml.iter().min().unwrap());
            for k in 0..nd {
                assert_eq!(
                    u32::from(bl[k] - b0),
                    ml[k] - m0,
                    "levels {levels} node {i}"
                );
            }
        }
    }
}
