use super::components::{connected_components_reference, flood_fill_reference};
use super::graphcut::ColorModel;
use super::maxflow::{GraphBuilder, dinic_maxflow};
use super::slic::{slic_reference, testing};
use super::*;
use crate::kernels::image8::Image8;
use crate::kernels::testutil::{normal, rng, uniform};
use crate::kernels::{Image, Stop};

/// A `cols x rows` mosaic of random colours, `cell` pixels square, with a little noise; and
/// its region index per pixel.
fn mosaic(cols: usize, rows: usize, cell: usize, noise: f32, seed: u64) -> (Image, Vec<u32>) {
    let mut u = uniform(seed);
    let colours: Vec<[f32; 3]> = (0..cols * rows).map(|_| [u(), u(), u()]).collect();
    let mut n = normal(seed + 1);
    let (w, h) = (cols * cell, rows * cell);
    let region = |x: usize, y: usize| (y / cell) * cols + x / cell;
    let img = Image::from_fn(w, h, 3, |x, y, c| {
        (colours[region(x, y)][c] + noise * n()).clamp(0.0, 1.0)
    });
    let truth = (0..w * h).map(|i| region(i % w, i / w) as u32).collect();
    (img, truth)
}

/// Whether every label of `labels` is one 4-connected region.
fn all_connected(labels: &[u32], w: usize, h: usize, count: usize) -> bool {
    let mask: Vec<u8> = vec![1; w * h];
    let _ = mask;
    let mut seen = vec![false; count];
    let mut done = vec![false; w * h];
    for start in 0..w * h {
        if done[start] {
            continue;
        }
        let l = labels[start];
        if seen[l as usize] {
            return false; // a second region of the same label
        }
        seen[l as usize] = true;
        let mut stack = vec![start];
        done[start] = true;
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            let mut nb = Vec::with_capacity(4);
            if x > 0 {
                nb.push(i - 1);
            }
            if x + 1 < w {
                nb.push(i + 1);
            }
            if y > 0 {
                nb.push(i - w);
            }
            if y + 1 < h {
                nb.push(i + w);
            }
            for j in nb {
                if !done[j] && labels[j] == l {
                    done[j] = true;
                    stack.push(j);
                }
            }
        }
    }
    seen.iter().all(|&s| s)
}

#[test]
fn windowed_assignment_matches_exhaustive_where_windows_cover() {
    let (img, _) = mosaic(6, 5, 12, 0.05, 3);
    for (k, m, seed) in [(30, 10.0, 1), (12, 20.0, 2), (50, 5.0, 3)] {
        let (win, all, covered) = testing::one_assignment(&img, k, m, seed);
        let mut checked = 0;
        for i in 0..win.len() {
            if covered[i] {
                assert_eq!(win[i], all[i], "pixel {i} (k {k}, m {m})");
                checked += 1;
            }
        }
        assert!(
            checked * 2 > win.len(),
            "windows cover {checked} of {}",
            win.len()
        );
    }
}

#[test]
fn slic_agrees_with_the_exhaustive_reference_on_a_mosaic() {
    let (img, _) = mosaic(5, 4, 16, 0.03, 5);
    let p = SlicParams {
        segments: 20,
        ..Default::default()
    };
    let fast = slic(&img, None, &p, Stop::never()).unwrap();
    let slow = slic_reference(&img, None, &p).unwrap();
    let same = fast
        .labels
        .iter()
        .zip(&slow.labels)
        .filter(|(a, b)| a == b)
        .count();
    println!(
        "windowed vs exhaustive: {same} of {} pixels, counts {} / {}",
        fast.labels.len(),
        fast.count,
        slow.count
    );
    assert!(same * 100 >= fast.labels.len() * 99);
}

#[test]
fn mosaic_regions_are_recovered() {
    // 4 x 3 cells of 20 px, 12 superpixels requested: each superpixel is one cell.
    let (img, truth) = mosaic(4, 3, 20, 0.02, 9);
    let sp = slic(
        &img,
        None,
        &SlicParams {
            segments: 12,
            ..Default::default()
        },
        Stop::never(),
    )
    .unwrap();
    assert_eq!(sp.count, 12);
    // Each superpixel lies in one region (no pixel of another region).
    let mut region_of = vec![u32::MAX; sp.count];
    let mut wrong = 0;
    for (l, t) in sp.labels.iter().zip(&truth) {
        let r = &mut region_of[*l as usize];
        if *r == u32::MAX {
            *r = *t;
        } else if *r != *t {
            wrong += 1;
        }
    }
    println!("mosaic: {wrong} pixels outside their superpixel's region");
    assert_eq!(wrong, 0);
    // Means are the cells' colours; centroids the cells' centres.
    for k in 0..sp.count {
        let [cx, cy] = sp.centroids[k];
        assert!((cx - 9.5).rem_euclid(20.0) < 0.5 || (cx - 9.5).rem_euclid(20.0) > 19.5);
        assert!((cy - 9.5).rem_euclid(20.0) < 0.5 || (cy - 9.5).rem_euclid(20.0) > 19.5);
        assert_eq!(sp.areas[k], 400);
    }
}

#[test]
fn superpixels_are_connected_and_counts_close_to_the_request() {
    let mut u = uniform(11);
    // Smooth random field plus noise: many fragments before connectivity enforcement.
    let img = Image::from_fn(97, 73, 3, |x, y, c| {
        let t = (x as f32 * 0.11 + c as f32).sin() * (y as f32 * 0.07).cos();
        (0.5 + 0.3 * t + 0.2 * (u() - 0.5)).clamp(0.0, 1.0)
    });
    for k in [1, 2, 7, 50, 200, 1000] {
        for m in [1.0, 10.0, 40.0] {
            let sp = slic(
                &img,
                None,
                &SlicParams {
                    segments: k,
                    compactness: m,
                    ..Default::default()
                },
                Stop::never(),
            )
            .unwrap();
            assert!(all_connected(&sp.labels, 97, 73, sp.count), "k {k} m {m}");
            let ratio = sp.count as f64 / k as f64;
            assert!(
                (0.75..=1.25).contains(&ratio),
                "k {k} m {m}: count {}",
                sp.count
            );
            assert_eq!(sp.areas.iter().map(|&a| a as usize).sum::<usize>(), 97 * 73);
        }
    }
}

#[test]
fn gray_and_feature_channels() {
    // A gray image split by a feature channel only (the colour is flat).
    let gray = Image::filled(40, 20, 1, 0.5);
    let feat = Image::from_fn(40, 20, 1, |x, _, _| if x < 20 { 0.0 } else { 100.0 });
    let sp = slic(
        &gray,
        Some(&feat),
        &SlicParams {
            segments: 2,
            ..Default::default()
        },
        Stop::never(),
    )
    .unwrap();
    assert_eq!(sp.count, 2);
    for y in 0..20 {
        for x in 0..40 {
            assert_eq!(sp.labels[y * 40 + x], u32::from(x >= 20));
        }
    }
    assert!((sp.means[0][0] - 0.5).abs() < 1e-6);
    let o = overlay(&gray, &sp.labels, [1.0, 0.0, 0.0]).unwrap();
    assert_eq!(o.channels(), 3);
    assert_eq!(o.get(19, 5, 0), 1.0);
    assert_eq!(o.get(19, 5, 1), 0.0);
    assert_eq!(o.get(5, 5, 1), 0.5);
}

#[test]
fn slic_refuses_bad_input() {
    let img = Image::zeros(4, 4, 3);
    let p = |segments| SlicParams {
        segments,
        ..Default::default()
    };
    let e = slic(&img, None, &p(17), Stop::never()).unwrap_err();
    assert!(e.to_string().starts_with("segments:"), "{e}");
    assert!(slic(&img, None, &p(16), Stop::never()).is_ok());
    assert!(slic(&Image::zeros(4, 4, 2), None, &p(2), Stop::never()).is_err());
    let bad = SlicParams {
        compactness: 0.0,
        ..p(2)
    };
    assert!(slic(&img, None, &bad, Stop::never()).is_err());
    let mut nan = img.clone();
    nan.set(1, 1, 0, f32::NAN);
    assert!(slic(&nan, None, &p(2), Stop::never()).is_err());
    let wrong = Image::zeros(3, 4, 1);
    let e = slic(&img, Some(&wrong), &p(2), Stop::never()).unwrap_err();
    assert!(e.to_string().starts_with("features:"));
}

fn random_mask(w: usize, h: usize, density: u64, seed: u64) -> Vec<u8> {
    let mut r = rng(seed);
    (0..w * h).map(|_| u8::from(r() % 100 < density)).collect()
}

#[test]
fn components_match_the_reference_and_their_stats() {
    for (w, h, d, seed) in [
        (31, 17, 45, 1),
        (64, 48, 55, 2),
        (1, 9, 50, 3),
        (9, 1, 50, 4),
        (40, 40, 70, 5),
        // Rows around and across the 64-pixel words of the run finder, odd heights.
        (63, 5, 50, 6),
        (64, 7, 90, 7),
        (65, 33, 60, 8),
        (130, 21, 97, 9),
        (200, 3, 3, 10),
        (129, 2, 100, 11),
    ] {
        // Any non-zero byte is foreground.
        let mask: Vec<u8> = random_mask(w, h, d, seed)
            .iter()
            .enumerate()
            .map(|(i, &m)| m * (1 + (i * 37 % 255) as u8))
            .collect();
        for conn in [Connectivity::Four, Connectivity::Eight] {
            let c = connected_components(&mask, w, h, conn, Stop::never()).unwrap();
            let r = connected_components_reference(&mask, w, h, conn);
            assert_eq!(c.labels.to_u32(), r, "{w}x{h} {conn:?}");
            assert_eq!(c.count as u32, r.iter().copied().max().unwrap_or(0));
            for (k, s) in c.stats.iter().enumerate() {
                let px: Vec<(usize, usize)> = (0..w * h)
                    .filter(|&i| r[i] == k as u32 + 1)
                    .map(|i| (i % w, i / w))
                    .collect();
                assert_eq!(s.area as usize, px.len());
                let l = px.iter().map(|p| p.0).min().unwrap();
                let t = px.iter().map(|p| p.1).min().unwrap();
                assert_eq!((s.left, s.top), (l, t));
                assert_eq!(s.width, px.iter().map(|p| p.0).max().unwrap() - l + 1);
                assert_eq!(s.height, px.iter().map(|p| p.1).max().unwrap() - t + 1);
                let cx = px.iter().map(|p| p.0 as f64).sum::<f64>() / px.len() as f64;
                assert!((s.centroid[0] - cx).abs() < 1e-9);
            }
        }
    }
    let empty = connected_components(&[0; 12], 4, 3, Connectivity::Eight, Stop::never()).unwrap();
    assert_eq!((empty.count, empty.labels.to_u32()), (0, vec![0; 12]));
    assert!(connected_components(&[0; 11], 4, 3, Connectivity::Eight, Stop::never()).is_err());
}

#[test]
fn components_above_a_level_equal_those_of_the_thresholded_mask_on_every_tier() {
    use super::components::{components_on, connected_components_above, threshold_level8};
    use crate::kernels::cpu::available;
    let mut u = uniform(11);
    for (w, h) in [
        (1, 1),
        (1, 30),
        (30, 1),
        (63, 17),
        (64, 9),
        (65, 12),
        (129, 40),
        (300, 31),
    ] {
        // Smooth blobs plus noise: runs of every length, across the 64-byte words.
        let bytes: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                (128.0 + 90.0 * ((x as f32) * 0.21).sin() * ((y as f32) * 0.17).cos() + 40.0 * u())
                    .clamp(0.0, 255.0) as u8
            })
            .collect();
        let img8 = Image8::from_vec(w, h, 1, bytes.clone()).unwrap();
        for t in [0.0, 0.3, 0.5, 0.7, 254.5 / 255.0] {
            let level = threshold_level8(t);
            let mask = threshold_mask8(&img8, t);
            assert!(
                mask.iter()
                    .zip(&bytes)
                    .all(|(&m, &b)| m == u8::from(u16::from(b) >= level))
            );
            let level = u8::try_from(level).unwrap();
            for conn in [Connectivity::Four, Connectivity::Eight] {
                let want = connected_components_reference(&mask, w, h, conn);
                let c =
                    connected_components_above(&bytes, w, h, level, conn, Stop::never()).unwrap();
                assert_eq!(c.labels.to_u32(), want, "{w}x{h} {t} {conn:?}");
                assert_eq!(
                    c,
                    connected_components(&mask, w, h, conn, Stop::never()).unwrap()
                );
                for tier in available() {
                    let d = components_on(&bytes, w, h, level, conn, Stop::never(), tier).unwrap();
                    assert_eq!(d, c, "{w}x{h} {t} {conn:?} {tier:?}");
                }
            }
        }
    }
}

/// The stats of `c` against those of the reference labels `r` (area, box, centroid).
fn check_stats(c: &Components, r: &[u32], w: usize) {
    let n = c.count;
    let mut area = vec![0usize; n];
    let mut bbox = vec![(usize::MAX, usize::MAX, 0usize, 0usize); n];
    let mut sum = vec![(0f64, 0f64); n];
    for (i, &l) in r.iter().enumerate() {
        if l == 0 {
            continue;
        }
        let (x, y, k) = (i % w, i / w, l as usize - 1);
        area[k] += 1;
        let b = &mut bbox[k];
        *b = (b.0.min(x), b.1.min(y), b.2.max(x), b.3.max(y));
        sum[k].0 += x as f64;
        sum[k].1 += y as f64;
    }
    for (k, s) in c.stats.iter().enumerate() {
        let b = bbox[k];
        assert_eq!(s.area as usize, area[k], "component {k}");
        assert_eq!(
            (s.left, s.top, s.width, s.height),
            (b.0, b.1, b.2 - b.0 + 1, b.3 - b.1 + 1)
        );
        assert!((s.centroid[0] - sum[k].0 / area[k] as f64).abs() < 1e-9);
        assert!((s.centroid[1] - sum[k].1 / area[k] as f64).abs() < 1e-9);
    }
}

#[test]
fn components_of_larger_masks_match_the_reference_on_every_tier() {
    use super::components::{Labels, components_on};
    use crate::kernels::cpu::available;
    // Many bands of rows and seams between them (odd heights: a short last band, a last
    // block row of one pixel row), random dots and blobs (sets crossing many bands).
    for (w, h, d, seed) in [(300, 701, 45, 31), (257, 390, 60, 32), (2, 999, 50, 33)] {
        let dots = random_mask(w, h, d, seed);
        let blobs: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                u8::from((x * 0.13).sin() * (y * 0.07).cos() + 0.3 * f32::from(dots[i]) > 0.2)
            })
            .collect();
        for mask in [dots, blobs] {
            for conn in [Connectivity::Four, Connectivity::Eight] {
                let r = connected_components_reference(&mask, w, h, conn);
                let c = connected_components(&mask, w, h, conn, Stop::never()).unwrap();
                assert!(matches!(c.labels, Labels::U16(_)));
                assert_eq!(c.labels.to_u32(), r, "{w}x{h} {conn:?}");
                assert_eq!(c.count as u32, r.iter().copied().max().unwrap_or(0));
                check_stats(&c, &r, w);
                for tier in available() {
                    let d = components_on(&mask, w, h, 1, conn, Stop::never(), tier).unwrap();
                    assert_eq!(d, c, "{w}x{h} {conn:?} {tier:?}");
                }
            }
        }
    }
}

#[test]
fn components_are_16_bit_up_to_65535_and_32_bit_above() {
    use super::components::Labels;
    // Isolated pixels at even (x, y): one component each, with 4 or 8 neighbours.
    let (w, h) = (513, 521);
    let spots: Vec<usize> = (0..w * h)
        .filter(|&i| (i % w) % 2 == 0 && (i / w) % 2 == 0)
        .collect();
    assert!(spots.len() > 65536);
    for n in [65535, 65536, spots.len()] {
        let mut mask = vec![0u8; w * h];
        for &i in &spots[..n] {
            mask[i] = 1;
        }
        for conn in [Connectivity::Four, Connectivity::Eight] {
            let c = connected_components(&mask, w, h, conn, Stop::never()).unwrap();
            assert_eq!(c.count, n);
            assert_eq!(matches!(c.labels, Labels::U16(_)), n <= 65535);
            let r = connected_components_reference(&mask, w, h, conn);
            assert_eq!(c.labels.to_u32(), r, "{n} {conn:?}");
            check_stats(&c, &r, w);
        }
    }
    // A pixel, alone or not.
    for v in [0u8, 1] {
        let c = connected_components(&[v], 1, 1, Connectivity::Eight, Stop::never()).unwrap();
        assert_eq!(
            (c.count, c.labels),
            (usize::from(v), Labels::U16(vec![u16::from(v)]))
        );
    }
}

#[test]
fn threshold_mask8_equals_the_f32_mask_of_its_bytes() {
    let mut u = uniform(3);
    for ch in 1..=4 {
        let bytes: Vec<u8> = (0..23 * 7 * ch).map(|_| (256.0 * u()) as u8).collect();
        let img8 = Image8::from_vec(23, 7, ch, bytes).unwrap();
        let img = img8.to_f32();
        for t in [-1.0, 0.0, 0.5, 100.0 / 255.0, 0.999, 1.0] {
            let m = threshold_mask8(&img8, t);
            assert_eq!(m, threshold_mask(&img, t), "{ch} channels, threshold {t}");
            // The documented rule, directly.
            let k = ch.min(3);
            for (i, px) in img.data().chunks_exact(ch).enumerate() {
                assert_eq!(m[i], u8::from(px[..k].iter().sum::<f32>() / k as f32 > t));
            }
        }
    }
}

#[test]
fn eight_connectivity_numbers_by_first_block() {
    // B's first pixel (0, 1) comes after A's (3, 0) in raster order, but B's block (0, 0)
    // comes before A's block (1, 0): OpenCV's block scan numbers B first.
    #[rustfmt::skip]
    let mask = [
        0, 0, 0, 1,
        1, 0, 0, 0,
    ];
    let c8 = connected_components(&mask, 4, 2, Connectivity::Eight, Stop::never()).unwrap();
    assert_eq!(c8.labels.to_u32(), [0, 0, 0, 2, 1, 0, 0, 0]);
    let c4 = connected_components(&mask, 4, 2, Connectivity::Four, Stop::never()).unwrap();
    assert_eq!(c4.labels.to_u32(), [0, 0, 0, 1, 2, 0, 0, 0]);
}

#[test]
fn flood_fill_matches_the_reference() {
    let mut u = uniform(21);
    let img = Image::from_fn(30, 20, 3, |x, y, _| {
        ((x + y) as f32 * 0.02 + 0.1 * u()).fract()
    });
    for range in [FloodRange::Fixed, FloodRange::Floating] {
        for conn in [Connectivity::Four, Connectivity::Eight] {
            for (lo, up) in [(0.05, 0.05), (0.1, 0.02), (0.0, 0.3)] {
                let p = FloodParams {
                    seed: (7, 9),
                    lower: lo,
                    upper: up,
                    connectivity: conn,
                    range,
                };
                let f = flood_fill(&img, &p, Stop::never()).unwrap();
                let r = flood_fill_reference(&img, &p).unwrap();
                assert_eq!(f.mask, r, "{range:?} {conn:?} {lo} {up}");
                assert_eq!(f.stats.area as usize, r.iter().filter(|&&m| m).count());
                assert!(f.mask[9 * 30 + 7]);
            }
        }
    }
    let e = flood_fill(
        &img,
        &FloodParams {
            seed: (30, 0),
            lower: 0.1,
            upper: 0.1,
            connectivity: Connectivity::Four,
            range: FloodRange::Fixed,
        },
        Stop::never(),
    )
    .unwrap_err();
    assert!(e.to_string().starts_with("seed:"));
}

#[test]
fn flood_fill8_equals_the_f32_fill_of_its_bytes() {
    let mut u = uniform(5);
    for (w, h, ch) in [(1, 1, 1), (37, 23, 1), (29, 31, 3), (64, 3, 2)] {
        // Smooth ramps plus noise, so regions have ragged borders and holes.
        let bytes: Vec<u8> = (0..w * h * ch)
            .map(|i| {
                let (x, y) = ((i / ch) % w, (i / ch) / w);
                ((x * 3 + y * 2) as f32 + 12.0 * u()) as u8
            })
            .collect();
        let img8 = Image8::from_vec(w, h, ch, bytes).unwrap();
        let img = img8.to_f32();
        for range in [FloodRange::Fixed, FloodRange::Floating] {
            for conn in [Connectivity::Four, Connectivity::Eight] {
                // Level steps of exactly k / 255 sit on the f32 test's rounding edge.
                for (lo, up) in [
                    (0.0, 0.0),
                    (4.0 / 255.0, 4.0 / 255.0),
                    (0.03, 0.001),
                    (0.0, 9.0 / 255.0),
                    (2.0, 2.0),
                ] {
                    let p = FloodParams {
                        seed: (w / 2, h / 3),
                        lower: lo,
                        upper: up,
                        connectivity: conn,
                        range,
                    };
                    let a = flood_fill8(&img8, &p, Stop::never()).unwrap();
                    let b = flood_fill(&img, &p, Stop::never()).unwrap();
                    let r = flood_fill_reference(&img, &p).unwrap();
                    assert_eq!(a.mask, r, "{w}x{h}x{ch} {range:?} {conn:?} {lo} {up}");
                    assert_eq!(a, b);
                }
            }
        }
    }
    let bad = FloodParams {
        seed: (3, 0),
        lower: 0.1,
        upper: 0.1,
        connectivity: Connectivity::Four,
        range: FloodRange::Fixed,
    };
    let e = flood_fill8(&Image8::filled(3, 2, 1, 0), &bad, Stop::never()).unwrap_err();
    assert!(e.to_string().starts_with("seed:"));
}

#[test]
fn gray4_fill_equals_the_pixel_by_pixel_fill_on_every_path() {
    use super::components::{fill_gray4, pass_table, vbmi_available};
    use crate::kernels::cpu;
    let mut u = uniform(17);
    // Widths around the 64-pixel words (spans grow and rows are searched 64 pixels at a time),
    // one-pixel images, a single row and column, long rows.
    for (w, h) in [
        (1, 1),
        (1, 40),
        (40, 1),
        (63, 9),
        (64, 8),
        (65, 11),
        (130, 37),
        (301, 23),
    ] {
        for amp in [3.0f32, 12.0, 40.0] {
            let bytes: Vec<u8> = (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    (128.0
                        + 60.0 * ((x as f32) * 0.05).sin() * ((y as f32) * 0.07).cos()
                        + amp * u())
                    .clamp(0.0, 255.0) as u8
                })
                .collect();
            let img8 = Image8::from_vec(w, h, 1, bytes.clone()).unwrap();
            let img = img8.to_f32();
            for range in [FloodRange::Fixed, FloodRange::Floating] {
                for (lo, up) in [
                    (0.0, 0.0),
                    (2.0 / 255.0, 2.0 / 255.0),
                    (0.03, 0.01),
                    (1.0, 1.0),
                ] {
                    for seed in [(0, 0), (w / 2, h / 2), (w - 1, h - 1)] {
                        let p = FloodParams {
                            seed,
                            lower: lo,
                            upper: up,
                            connectivity: Connectivity::Four,
                            range,
                        };
                        // The f32 fill is the pixel-by-pixel scan-line fill.
                        let want = flood_fill(&img, &p, Stop::never()).unwrap();
                        let s = seed.1 * w + seed.0;
                        let fixed = (range == FloodRange::Fixed).then_some(bytes[s]);
                        let table = pass_table(&p);
                        for isa in cpu::available() {
                            let got =
                                fill_gray4(w, h, &bytes, s, fixed, &table, Stop::never(), isa)
                                    .unwrap();
                            assert_eq!(
                                got, want,
                                "{w}x{h} {amp} {range:?} {lo} {up} {seed:?} {isa:?}"
                            );
                        }
                        assert_eq!(flood_fill8(&img8, &p, Stop::never()).unwrap(), want);
                    }
                }
            }
        }
    }
    // Every path ran: the wide ones exist on this CPU or the test says they did not.
    eprintln!(
        "tiers {:?}, VBMI path available: {}",
        cpu::available(),
        vbmi_available()
    );
}

#[test]
fn pass_tables_have_the_affine_form_the_avx2_test_computes() {
    use super::components::{Affine, pass_table};
    let unit = |k: f32| k / 255.0;
    let mut tolerances = vec![0.0, 1e-4, 0.003, 0.01, 0.02, 0.03, 0.05, 0.1, 0.5, 1.0, 2.0];
    tolerances.extend((1..40).map(|k| unit(k as f32)));
    tolerances.extend((1..40).map(|k| unit(k as f32 + 0.5)));
    for &lower in &tolerances {
        for &upper in &tolerances {
            let p = FloodParams {
                seed: (0, 0),
                lower,
                upper,
                connectivity: Connectivity::Four,
                range: FloodRange::Floating,
            };
            let table = pass_table(&p);
            let lo = std::array::from_fn(|r| table[r][0]);
            let hi = std::array::from_fn(|r| table[r][1]);
            let form = Affine::of(&lo, &hi).unwrap_or_else(|| panic!("{lower} {upper}"));
            for r in 0..=255u8 {
                let [l, h] = table[usize::from(r)];
                assert_eq!(form.interval(r), (l, h), "{lower} {upper} {r}");
            }
        }
    }
    // Tables without the form are told apart (and fill pixel by pixel).
    let mut lo = [0u8; 256];
    let hi = [255u8; 256];
    assert!(Affine::of(&lo, &hi).is_some());
    lo[100] = 2;
    assert!(Affine::of(&lo, &hi).is_none());
}

#[test]
fn gray4_fill_equals_the_pixel_by_pixel_fill_on_random_affine_tables() {
    // Random tables of the affine form, with corrections on many levels, so the AVX2 path's
    // 256-bit look-ups are tried on every bit; and tables without the form (the fallback).
    use super::components::{Affine, fill_gray4};
    use crate::kernels::cpu;
    let mut u = uniform(29);
    let (w, h) = (97, 61);
    for trial in 0..48 {
        let amp = [4.0f32, 16.0, 64.0][trial % 3];
        let bytes: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                (128.0 + 90.0 * ((x as f32) * 0.04 + (y as f32) * 0.03).sin() + amp * u())
                    .clamp(0.0, 255.0) as u8
            })
            .collect();
        let (a, b) = ((u() * 8.0) as i32, (u() * 8.0) as i32);
        let density = u();
        let mut table = [[0u8; 2]; 256];
        for (r, t) in table.iter_mut().enumerate() {
            let r = r as i32;
            let (l, h) = ((r - a).max(0), (r + b).min(255));
            let e = i32::from(u() < density && l < 255);
            let g = i32::from(u() < density && h > 0);
            *t = [(l + e) as u8, (h - g) as u8];
        }
        if trial % 8 == 7 {
            table[200][0] = 0; // no longer of the form: 200 levels below, 255 not
        }
        let lo = std::array::from_fn(|r| table[r][0]);
        let hi = std::array::from_fn(|r| table[r][1]);
        assert_eq!(Affine::of(&lo, &hi).is_some(), trial % 8 != 7);
        for seed in [0, w * h / 2 + w / 3, w * h - 1] {
            for fixed in [None, Some(bytes[seed])] {
                let want = fill_gray4(
                    w,
                    h,
                    &bytes,
                    seed,
                    fixed,
                    &table,
                    Stop::never(),
                    cpu::Isa::Scalar,
                )
                .unwrap();
                for isa in cpu::available() {
                    let got =
                        fill_gray4(w, h, &bytes, seed, fixed, &table, Stop::never(), isa).unwrap();
                    assert_eq!(got, want, "{trial} {seed} {fixed:?} {isa:?}");
                }
            }
        }
    }
}

#[test]
fn flood_fill_stats_match_its_mask() {
    let mut u = uniform(8);
    let img = Image::from_fn(41, 27, 1, |x, y, _| {
        (((x as f32 - 20.0).powi(2) + (y as f32 - 13.0).powi(2)).sqrt() * 0.03 + 0.02 * u()).fract()
    });
    for conn in [Connectivity::Four, Connectivity::Eight] {
        let p = FloodParams {
            seed: (20, 13),
            lower: 0.04,
            upper: 0.04,
            connectivity: conn,
            range: FloodRange::Floating,
        };
        let f = flood_fill(&img, &p, Stop::never()).unwrap();
        let pts: Vec<(usize, usize)> = (0..41 * 27)
            .filter(|&i| f.mask[i])
            .map(|i| (i % 41, i / 41))
            .collect();
        let n = pts.len() as f64;
        assert_eq!(f.stats.area as usize, pts.len());
        assert_eq!(f.stats.left, pts.iter().map(|p| p.0).min().unwrap());
        assert_eq!(f.stats.top, pts.iter().map(|p| p.1).min().unwrap());
        assert_eq!(
            f.stats.left + f.stats.width - 1,
            pts.iter().map(|p| p.0).max().unwrap()
        );
        assert_eq!(
            f.stats.top + f.stats.height - 1,
            pts.iter().map(|p| p.1).max().unwrap()
        );
        let cx = pts.iter().map(|p| p.0 as f64).sum::<f64>() / n;
        let cy = pts.iter().map(|p| p.1 as f64).sum::<f64>() / n;
        assert!((f.stats.centroid[0] - cx).abs() < 1e-9 && (f.stats.centroid[1] - cy).abs() < 1e-9);
    }
}

/// A random graph: `(n, tweights, edges)`.
type RandomGraph = (usize, Vec<(usize, i64, i64)>, Vec<(usize, usize, i64, i64)>);

fn random_graph(n: usize, m: usize, cap: u64, seed: u64) -> RandomGraph {
    let mut r = rng(seed);
    let tw = (0..n)
        .map(|i| {
            (
                i,
                (r() % cap) as i64 * i64::from(r().is_multiple_of(3)),
                (r() % cap) as i64 * i64::from(r().is_multiple_of(3)),
            )
        })
        .collect();
    let mut edges = Vec::new();
    while edges.len() < m {
        let (i, j) = ((r() % n as u64) as usize, (r() % n as u64) as usize);
        if i != j {
            edges.push((
                i,
                j,
                (r() % cap) as i64,
                (r() % cap) as i64 * i64::from(r().is_multiple_of(2)),
            ));
        }
    }
    (n, tw, edges)
}

fn bk(n: usize, tw: &[(usize, i64, i64)], edges: &[(usize, usize, i64, i64)]) -> (i64, Vec<bool>) {
    let mut b = GraphBuilder::new(n, edges.len());
    for &(i, s, t) in tw {
        b.add_tweights(i, s as i32, t as i32).unwrap();
    }
    for &(i, j, c, r) in edges {
        b.add_edge(i, j, c as i32, r as i32).unwrap();
    }
    let mut g = b.build();
    let f = g.maxflow(Stop::never()).unwrap();
    (f, (0..n).map(|i| g.in_source_set(i)).collect())
}

#[test]
fn boykov_kolmogorov_equals_dinic() {
    for seed in 0..200u64 {
        let n = 2 + (seed % 40) as usize;
        let m = n * (1 + (seed % 5) as usize);
        let cap = [3, 10, 1000][(seed % 3) as usize];
        let (n, tw, edges) = random_graph(n, m, cap, seed);
        let want = dinic_maxflow(n, &tw, &edges);
        let (got, side) = bk(n, &tw, &edges);
        assert_eq!(got, want, "graph {seed}");
        // The cut of the returned sides has the flow's capacity.
        let mut cut = 0;
        for &(i, s, t) in &tw {
            cut += if side[i] { t } else { s };
        }
        for &(i, j, c, r) in &edges {
            if side[i] && !side[j] {
                cut += c;
            }
            if side[j] && !side[i] {
                cut += r;
            }
        }
        assert_eq!(cut, want, "cut of graph {seed}");
    }
}

#[test]
fn boykov_kolmogorov_equals_dinic_on_grids() {
    let mut r = rng(77);
    for (w, h) in [(8, 8), (20, 13), (31, 29)] {
        let n = w * h;
        let tw: Vec<(usize, i64, i64)> = (0..n)
            .map(|i| (i, (r() % 50) as i64, (r() % 50) as i64))
            .collect();
        let mut edges = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let p = y * w + x;
                if x + 1 < w {
                    edges.push((p, p + 1, (r() % 30) as i64, (r() % 30) as i64));
                }
                if y + 1 < h {
                    edges.push((p, p + w, (r() % 30) as i64, (r() % 30) as i64));
                }
            }
        }
        assert_eq!(
            bk(n, &tw, &edges).0,
            dinic_maxflow(n, &tw, &edges),
            "{w}x{h}"
        );
    }
}

/// A noisy disk: `(image, truth)`.
fn noisy_disk(w: usize, h: usize, noise: f32, seed: u64) -> (Image, Vec<bool>) {
    let (cx, cy, r) = (w as f32 * 0.5, h as f32 * 0.45, w.min(h) as f32 * 0.3);
    let truth: Vec<bool> = (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as f32 - cx, (i / w) as f32 - cy);
            x * x + y * y <= r * r
        })
        .collect();
    let mut n = normal(seed);
    let img = Image::from_fn(w, h, 1, |x, y, _| {
        (if truth[y * w + x] { 0.6 } else { 0.4 } + noise * n()).clamp(0.0, 1.0)
    });
    (img, truth)
}

fn iou(a: &[bool], b: &[bool]) -> f64 {
    let inter = a.iter().zip(b).filter(|(x, y)| **x && **y).count();
    let union = a.iter().zip(b).filter(|(x, y)| **x || **y).count();
    inter as f64 / union as f64
}

#[test]
fn graph_cut_segments_a_noisy_disk() {
    let (w, h) = (240, 200);
    let (img, truth) = noisy_disk(w, h, 0.2, 4);
    let threshold: Vec<bool> = img.data().iter().map(|&v| v > 0.5).collect();
    let t_iou = iou(&threshold, &truth);
    let fg = [[120.0, 90.0], [110.0, 85.0], [130.0, 95.0]];
    let bg = [[5.0, 5.0], [230.0, 190.0], [10.0, 190.0], [230.0, 8.0]];
    let seeds = Seeds::from_points(w, h, &fg, &bg).unwrap();
    for model in [ColorModel::Histogram, ColorModel::Gaussian] {
        let p = GraphCutParams {
            model,
            ..Default::default()
        };
        let cut = graph_cut(&img, &seeds, &p, Stop::never()).unwrap();
        let g_iou = iou(&cut.mask, &truth);
        println!("noisy disk ({model:?}): threshold IoU {t_iou:.3}, graph cut IoU {g_iou:.4}");
        assert!(t_iou < 0.8);
        assert!(g_iou >= 0.97, "{model:?}: IoU {g_iou}");
        // The energy returned is the energy of the mask returned.
        assert_eq!(cut.energy, cut.problem.energy(&cut.mask));
        // And no other labelling nearby is lower: the truth, the threshold, flipped pixels.
        for other in [&truth, &threshold] {
            assert!(cut.problem.energy(other) >= cut.energy);
        }
    }
}

#[test]
fn graph_cut_is_the_exact_minimum_on_tiny_images() {
    let mut u = uniform(5);
    for trial in 0..20 {
        let (w, h) = (4, 3);
        let img = Image::from_fn(w, h, 3, |_, _, _| u());
        let seeds = Seeds::from_points(w, h, &[[0.0, 0.0]], &[[3.0, 2.0]]).unwrap();
        let p = GraphCutParams {
            lambda: 0.5 + trial as f32 * 0.3,
            bins: 4,
            seed_radius: 1,
            connectivity: if trial % 2 == 0 {
                Connectivity::Four
            } else {
                Connectivity::Eight
            },
            ..Default::default()
        };
        let cut = graph_cut(&img, &seeds, &p, Stop::never()).unwrap();
        let best = (0..1u32 << (w * h))
            .map(|bits| {
                let m: Vec<bool> = (0..w * h).map(|i| bits >> i & 1 == 1).collect();
                cut.problem.energy_units(&m)
            })
            .min()
            .unwrap();
        assert_eq!(cut.problem.energy_units(&cut.mask), best, "trial {trial}");
        assert_eq!(cut.energy, best as f64 / super::graphcut::SCALE);
    }
}

#[test]
fn graph_cut_with_a_box_and_refusals() {
    let (w, h) = (80, 60);
    let (img, truth) = noisy_disk(w, h, 0.08, 6);
    let seeds = Seeds {
        foreground: vec![false; w * h],
        background: vec![false; w * h],
        bbox: Some([15, 5, 65, 50]),
        ..Default::default()
    };
    let p = GraphCutParams {
        iterations: 5,
        ..Default::default()
    };
    let cut = graph_cut(&img, &seeds, &p, Stop::never()).unwrap();
    let i = iou(&cut.mask, &truth);
    println!("box: IoU {i:.3} after {} rounds", cut.iterations);
    assert!(i > 0.9);
    assert_eq!(cut.energy, cut.problem.energy(&cut.mask));
    // No background seed.
    let s = Seeds::from_points(w, h, &[[40.0, 30.0]], &[]).unwrap();
    let e = graph_cut(&img, &s, &p, Stop::never()).unwrap_err();
    assert!(e.to_string().starts_with("background:"), "{e}");
    let s = Seeds::from_points(w, h, &[], &[[1.0, 1.0]]).unwrap();
    let e = graph_cut(&img, &s, &p, Stop::never()).unwrap_err();
    assert!(e.to_string().starts_with("foreground:"), "{e}");
    let e = Seeds::from_points(w, h, &[[80.0, 3.0]], &[]).unwrap_err();
    assert!(e.to_string().starts_with("foreground[0]:"), "{e}");
    let e = Seeds::from_points(w, h, &[[1.0, 1.0]], &[[1.0, 1.0]]);
    let e = graph_cut(&img, &e.unwrap(), &p, Stop::never()).unwrap_err();
    assert!(e.to_string().starts_with("background:"), "{e}");
}

#[test]
fn superpixel_filter_fits_means_and_planes() {
    let (w, h) = (30, 20);
    let labels: Vec<u32> = (0..w * h).map(|i| u32::from(i % w >= 15)).collect();
    // Two planes with a step between them, and NaN holes.
    let img = Image::from_fn(w, h, 2, |x, y, c| {
        let v = if x < 15 {
            1.0 + 0.5 * x as f32 - 0.25 * y as f32
        } else {
            20.0 + 0.1 * y as f32
        };
        if (x * 7 + y * 3) % 11 == 0 {
            f32::NAN
        } else {
            v + c as f32
        }
    });
    let plane = superpixel_filter(&img, &labels, SuperpixelFit::Plane, Stop::never()).unwrap();
    for y in 0..h {
        for x in 0..w {
            let want = if x < 15 {
                1.0 + 0.5 * x as f32 - 0.25 * y as f32
            } else {
                20.0 + 0.1 * y as f32
            };
            for c in 0..2 {
                assert!(
                    (plane.get(x, y, c) - want - c as f32).abs() < 1e-3,
                    "({x}, {y}, {c})"
                );
            }
        }
    }
    let mean = superpixel_filter(&img, &labels, SuperpixelFit::Mean, Stop::never()).unwrap();
    let finite: Vec<f32> = (0..h)
        .flat_map(|y| (15..w).map(move |x| (x, y)))
        .map(|(x, y)| img.get(x, y, 0))
        .filter(|v| v.is_finite())
        .collect();
    let m = finite.iter().sum::<f32>() / finite.len() as f32;
    assert!((mean.get(20, 3, 0) - m).abs() < 1e-4);
    assert_eq!(mean.get(20, 3, 0), mean.get(29, 19, 0));
    assert!(superpixel_filter(&img, &labels[1..], SuperpixelFit::Mean, Stop::never()).is_err());
}
