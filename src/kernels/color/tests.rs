use super::*;
use proptest::prelude::*;

fn fixture() -> Vec<[f32; 15]> {
    let text = include_str!("../../../tests/data/fourier_restore/skimage_color.txt");
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let v: Vec<f32> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
            v.try_into().unwrap()
        })
        .collect()
}

fn image_of(rows: &[[f32; 15]], offset: usize) -> Image {
    let data = rows
        .iter()
        .flat_map(|r| r[offset..offset + 3].iter().copied())
        .collect();
    Image::from_vec(rows.len(), 1, 3, data).unwrap()
}

#[test]
fn matches_scikit_image() {
    let rows = fixture();
    assert!(rows.len() > 200);
    let rgb = image_of(&rows, 0);
    for (space, off, tol) in [
        (ColorSpace::Xyz, 3, 1e-3),
        (ColorSpace::Lab, 6, 0.02),
        (ColorSpace::Hsv, 9, 1e-3),
        (ColorSpace::Yuv, 12, 1e-3),
    ] {
        let ours = convert(&rgb, ColorSpace::Rgb, space).unwrap();
        let theirs = image_of(&rows, off);
        for (i, (a, b)) in ours.data().iter().zip(theirs.data()).enumerate() {
            assert!((a - b).abs() < tol, "{space:?} sample {i}: {a} vs {b}");
        }
        // And back from scikit-image's values.
        let back = convert(&theirs, space, ColorSpace::Rgb).unwrap();
        for (a, b) in back.data().iter().zip(rgb.data()) {
            assert!((a - b).abs() < 2e-3, "{space:?} inverse: {a} vs {b}");
        }
    }
}

#[test]
fn rg_chromaticity_is_its_definition() {
    let img = Image::from_vec(2, 1, 3, vec![0.2, 0.3, 0.5, 0.0, 0.0, 0.0]).unwrap();
    let c = convert(&img, ColorSpace::Rgb, ColorSpace::Rgl).unwrap();
    let want = [0.2, 0.3, 1.0, 1.0 / 3.0, 1.0 / 3.0, 0.0];
    for (a, b) in c.data().iter().zip(want) {
        assert!((a - b).abs() < 1e-6);
    }
    let back = convert(&c, ColorSpace::Rgl, ColorSpace::Rgb).unwrap();
    for (a, b) in back.data().iter().zip(img.data()) {
        assert!((a - b).abs() < 1e-6);
    }
    assert!(convert(&Image::zeros(2, 2, 1), ColorSpace::Rgb, ColorSpace::Hsv).is_err());
}

const SPACES: [ColorSpace; 6] = [
    ColorSpace::Rgb,
    ColorSpace::Xyz,
    ColorSpace::Yuv,
    ColorSpace::Rgl,
    ColorSpace::Hsv,
    ColorSpace::Lab,
];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn prop_round_trips(r in 0.0f32..1.0, g in 0.0f32..1.0, b in 0.0f32..1.0, k in 0usize..6) {
        let img = Image::from_vec(1, 1, 3, vec![r, g, b]).unwrap();
        let space = SPACES[k];
        let there = convert(&img, ColorSpace::Rgb, space).unwrap();
        let back = convert(&there, space, ColorSpace::Rgb).unwrap();
        for (a, b) in back.data().iter().zip(img.data()) {
            prop_assert!((a - b).abs() < 1e-4, "{:?}: {} vs {}", space, a, b);
        }
        let hsv = convert(&img, ColorSpace::Rgb, ColorSpace::Hsv).unwrap();
        prop_assert!((0.0..1.0).contains(&hsv.data()[0]));
    }
}

fn angle_deg(a: [f32; 3], b: [f32; 3]) -> f32 {
    let dot: f32 = (0..3).map(|i| a[i] * b[i]).sum();
    let na: f32 = a.iter().map(|v| v * v).sum::<f32>().sqrt();
    let nb: f32 = b.iter().map(|v| v * v).sum::<f32>().sqrt();
    (dot / (na * nb)).clamp(-1.0, 1.0).acos().to_degrees()
}

fn load_photo() -> Image {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/fourier_restore/bsds_2018.jpg"
    );
    let rgb = image::open(path).unwrap().to_rgb8();
    let (w, h) = rgb.dimensions();
    Image::from_vec(
        w as usize,
        h as usize,
        3,
        rgb.into_raw()
            .iter()
            .map(|&v| f32::from(v) / 255.0)
            .collect(),
    )
    .unwrap()
}

#[test]
fn a_known_diagonal_cast_moves_the_estimate_by_that_cast() {
    let img = load_photo();
    let cast = [1.2f32, 0.9, 0.7];
    let mut tinted = img.clone();
    tinted
        .data_mut()
        .chunks_exact_mut(3)
        .for_each(|px| (0..3).for_each(|c| px[c] *= cast[c]));
    for method in [
        IlluminantEstimate::GrayWorld,
        IlluminantEstimate::WhitePatch { percentile: 98.0 },
    ] {
        let p = ConstancyParams {
            method,
            clip: false,
            ..ConstancyParams::default()
        };
        let (_, e0) = constancy(&img, &p).unwrap();
        let (corrected, e1) = constancy(&tinted, &p).unwrap();
        let predicted = [e0[0] * cast[0], e0[1] * cast[1], e0[2] * cast[2]];
        assert!((e1.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        let a = angle_deg(e1, predicted);
        assert!(a < 1.0, "{method:?}: {a} degrees");
        // The corrected image's own estimate is the neutral target.
        let (_, e2) = constancy(&corrected, &p).unwrap();
        assert!(angle_deg(e2, [1.0; 3]) < 1.0, "{method:?}: {e2:?}");
    }
}

#[test]
fn gray_world_neutralises_the_cast_snow_of_a_real_photo() {
    // BSDS500 #2018: snow with a visible cyan cast in the bottom-left.
    let img = load_photo();
    let (w, h) = img.dims();
    let snow_mean = |im: &Image| {
        let mut acc = [0.0f32; 3];
        let mut n = 0.0;
        for y in h * 88 / 100..h {
            for x in 0..w / 3 {
                (0..3).for_each(|c| acc[c] += im.get(x, y, c));
                n += 1.0;
            }
        }
        acc.map(|a| a / n)
    };
    let before = snow_mean(&img);
    assert!(
        before.iter().sum::<f32>() / 3.0 > 0.6,
        "region is bright snow"
    );
    let (out, est) = constancy(&img, &ConstancyParams::default()).unwrap();
    assert!(est[0] < est[1] && est[0] < est[2], "cyan cast: {est:?}");
    let after = snow_mean(&out);
    let (a0, a1) = (angle_deg(before, [1.0; 3]), angle_deg(after, [1.0; 3]));
    assert!(a1 < 0.6 * a0, "snow off-gray {a0} -> {a1} degrees");
}

#[test]
fn constancy_rejects_bad_parameters() {
    let img = Image::filled(4, 4, 3, 0.5);
    let bad = |p: ConstancyParams| match constancy(&img, &p) {
        Err(KernelError::Invalid { field, .. }) => field.to_string(),
        other => panic!("{other:?}"),
    };
    assert_eq!(
        bad(ConstancyParams {
            method: IlluminantEstimate::WhitePatch { percentile: 0.0 },
            ..ConstancyParams::default()
        }),
        "percentile"
    );
    assert_eq!(
        bad(ConstancyParams {
            target: [1.0, -1.0, 1.0],
            ..ConstancyParams::default()
        }),
        "target[1]"
    );
    assert!(matches!(
        constancy(&Image::zeros(2, 2, 3), &ConstancyParams::default()),
        Err(KernelError::Failed(_))
    ));
    assert_eq!(percentile(vec![3.0, 1.0, 2.0, 4.0], 50.0), 2.5);
    assert_eq!(percentile(vec![3.0, 1.0, 2.0, 4.0], 100.0), 4.0);
}

#[test]
#[allow(clippy::needless_range_loop)] // planes and interleaved samples side by side
fn lab_planes_match_convert() {
    // 8-bit grid samples (the table), off-grid and out-of-range samples (the formula), gray.
    let mut u = crate::kernels::testutil::uniform(7);
    let mut data: Vec<f32> = (0..3 * 500)
        .map(|_| (u() * 255.0).round() / 255.0)
        .collect();
    data.extend((0..3 * 500).map(|_| u() * 1.2 - 0.1));
    let rgb = Image::from_vec(1000, 1, 3, data).unwrap();
    let want = convert(&rgb, ColorSpace::Rgb, ColorSpace::Lab).unwrap();
    let got = lab_planes(&rgb).unwrap();
    for i in 0..1000 {
        for c in 0..3 {
            let (a, b) = (got[c][i], want.data()[3 * i + c]);
            assert!((a - b).abs() < 1e-3, "pixel {i} channel {c}: {a} vs {b}");
        }
    }
    let gray = Image::from_fn(50, 2, 1, |x, y, _| (x + 50 * y) as f32 / 99.0);
    let g = lab_planes(&gray).unwrap();
    let rgb3 = Image::from_fn(50, 2, 3, |x, y, _| gray.get(x, y, 0));
    let want = convert(&rgb3, ColorSpace::Rgb, ColorSpace::Lab).unwrap();
    for i in 0..100 {
        assert!((g[0][i] - want.data()[3 * i]).abs() < 1e-3);
    }
    assert!(lab_planes(&Image::zeros(2, 2, 2)).is_err());
}

#[test]
fn convert_fast_is_convert_within_1e3() {
    let mut u = crate::kernels::testutil::uniform(11);
    let mut data: Vec<f32> = (0..3 * 700)
        .map(|_| (u() * 255.0).round() / 255.0)
        .collect();
    data.extend((0..3 * 700).map(|_| u() * 1.2 - 0.1));
    let rgb = Image::from_vec(35, 40, 3, data).unwrap();
    let want = convert(&rgb, ColorSpace::Rgb, ColorSpace::Lab).unwrap();
    let got = convert_fast(&rgb, ColorSpace::Rgb, ColorSpace::Lab).unwrap();
    assert_eq!((got.width(), got.height(), got.channels()), (35, 40, 3));
    for (i, (a, b)) in got.data().iter().zip(want.data()).enumerate() {
        assert!((a - b).abs() < 1e-3, "sample {i}: {a} vs {b}");
    }
    // Other pairs are convert itself.
    for to in [ColorSpace::Xyz, ColorSpace::Hsv, ColorSpace::Yuv] {
        assert_eq!(
            convert_fast(&rgb, ColorSpace::Rgb, to).unwrap(),
            convert(&rgb, ColorSpace::Rgb, to).unwrap()
        );
    }
    assert!(convert_fast(&Image::zeros(2, 2, 1), ColorSpace::Rgb, ColorSpace::Lab).is_err());
}

#[test]
fn cbrt_pos_is_the_cube_root_within_2e7_on_every_isa() {
    // A geometric sweep over the range Lab uses (t > 0.008856) and far beyond it.
    for isa in crate::kernels::cpu::available() {
        let mut t = 0.008f32;
        while t < 1e30 {
            let got = isa.run(
                #[inline(always)]
                || super::cbrt_pos(t),
            );
            let want = f64::from(t).cbrt();
            let rel = (f64::from(got) / want - 1.0).abs();
            assert!(rel < 2e-7, "{isa:?} cbrt({t}) = {got}, want {want}");
            t *= 1.0001;
        }
        assert!((super::cbrt_pos(27.0) - 3.0).abs() < 1e-6);
        assert_eq!(super::cbrt_pos(f32::INFINITY), f32::INFINITY);
    }
}
