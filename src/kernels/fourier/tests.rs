use super::*;
use crate::kernels::fft::{Direction, naive_dft2};
use crate::kernels::testutil::noise;
use proptest::prelude::*;

#[test]
fn fftshift_matches_numpy() {
    // numpy.fft.fftshift(arange(5)) = [3, 4, 0, 1, 2]; ifftshift = [2, 3, 4, 0, 1].
    let v: Vec<i32> = (0..5).collect();
    assert_eq!(fftshift(&v, 5, 1), vec![3, 4, 0, 1, 2]);
    assert_eq!(ifftshift(&v, 5, 1), vec![2, 3, 4, 0, 1]);
    let t: Vec<i32> = (0..6).collect();
    assert_eq!(fftshift(&t, 1, 6), vec![3, 4, 5, 0, 1, 2]);
    assert_eq!(frequency(2, 5), 0.4);
    assert_eq!(frequency(3, 5), -0.4);
    assert_eq!(frequency(2, 4), -0.5);
}

#[test]
fn spectrum_matches_the_definition() {
    for &(w, h) in &[(9, 7), (16, 12), (1, 5)] {
        let img = noise(w, h, 1, (w * 7 + h) as u64);
        let s = spectrum(
            &img,
            &SpectrumParams {
                shift: false,
                log_image: false,
                phase: true,
            },
        )
        .unwrap();
        let z: Vec<Complex32> = img.data().iter().map(|&v| Complex32::new(v, 0.0)).collect();
        let slow = naive_dft2(&z, w, h, Direction::Forward);
        let n = (w * h) as f32;
        for (i, f) in slow.iter().enumerate() {
            let f = f / n;
            assert!((s.magnitude.data()[i] - f.norm()).abs() < 1e-4);
            if f.norm() > 1e-3 {
                let d = (s.phase.as_ref().unwrap().data()[i] - f.im.atan2(f.re)).abs();
                assert!(d.min(2.0 * std::f32::consts::PI - d) < 1e-3, "phase {i}");
            }
        }
        let mean = img.data().iter().sum::<f32>() / n;
        assert!((s.magnitude.data()[0] - mean).abs() < 1e-5);
    }
}

#[test]
fn shifted_spectrum_has_dc_in_the_middle_and_log_image_in_unit_range() {
    let img = noise(10, 7, 3, 3);
    let s = spectrum(
        &img,
        &SpectrumParams {
            shift: true,
            log_image: true,
            phase: true,
        },
    )
    .unwrap();
    assert_eq!(s.magnitude.channels(), 3);
    let l = s.log_image.unwrap();
    let (lo, hi) = l.min_max();
    assert!(lo >= 0.0 && (hi - 1.0).abs() < 1e-6);
    let means: Vec<f32> = img
        .split()
        .iter()
        .map(|p| p.data().iter().sum::<f32>() / 70.0)
        .collect();
    for (c, m) in means.iter().enumerate() {
        assert!((s.magnitude.get(5, 3, c) - m).abs() < 1e-5);
    }
}

#[test]
fn default_spectrum_has_dc_at_the_origin() {
    let img = noise(9, 6, 1, 5);
    let s = spectrum(&img, &SpectrumParams::default()).unwrap();
    assert!(!s.shifted);
    let mean = img.data().iter().sum::<f32>() / 54.0;
    assert!((s.magnitude.get(0, 0, 0) - mean).abs() < 1e-6);
}

/// `x = 0.5 + 0.5 cos(2 pi 2 x / W)`: the unnormalised DFT has `W H / 2` at DC and `W H / 4` at
/// `u = +-2`, zero elsewhere, so the log image is 1 at DC, `ln(1 + WH/4) / ln(1 + WH/2)` at
/// `u = +-2` and 0 elsewhere.
#[test]
fn log_image_is_log_one_plus_unnormalised_magnitude_over_its_max() {
    let (w, h) = (16, 8);
    let img = Image::from_fn(w, h, 1, |x, _, _| {
        0.5 + 0.5 * (2.0 * std::f32::consts::PI * 2.0 * x as f32 / w as f32).cos()
    });
    let s = spectrum(&img, &SpectrumParams::default()).unwrap();
    let l = s.log_image.unwrap();
    let n = (w * h) as f32;
    let side = (1.0 + n / 4.0).ln() / (1.0 + n / 2.0).ln();
    for v in 0..h {
        for u in 0..w {
            let want = match (u, v) {
                (0, 0) => 1.0,
                (2, 0) | (14, 0) => side,
                _ => 0.0,
            };
            assert!((l.get(u, v, 0) - want).abs() < 1e-3, "({u}, {v})");
        }
    }
    // A constant image: 1 at DC, 0 elsewhere; an all-zero one stays all zero.
    let c = spectrum(
        &Image::from_fn(4, 4, 1, |_, _, _| 0.3),
        &SpectrumParams::default(),
    )
    .unwrap();
    let c = c.log_image.unwrap();
    assert_eq!(c.get(0, 0, 0), 1.0);
    assert!(c.data()[1..].iter().all(|v| v.abs() < 1e-4));
    let z = spectrum(&Image::zeros(4, 4, 1), &SpectrumParams::default()).unwrap();
    assert!(z.log_image.unwrap().data().iter().all(|&v| v == 0.0));
}

#[test]
fn inverse_of_spectrum_is_identity_both_forms() {
    let img = noise(33, 20, 2, 11);
    for shift in [false, true] {
        let s = spectrum(
            &img,
            &SpectrumParams {
                shift,
                log_image: false,
                phase: true,
            },
        )
        .unwrap();
        let back = inverse(
            SpectrumInput::Polar {
                magnitude: &s.magnitude,
                phase: s.phase.as_ref().unwrap(),
            },
            shift,
        )
        .unwrap();
        for (a, b) in img.data().iter().zip(back.data()) {
            assert!((a - b).abs() < 1e-5, "polar shift={shift}");
        }
        let c = spectrum_complex(&img, shift).unwrap();
        let back = inverse(SpectrumInput::Complex(&c), shift).unwrap();
        for (a, b) in img.data().iter().zip(back.data()) {
            assert!((a - b).abs() < 1e-5, "complex shift={shift}");
        }
    }
    assert!(inverse(SpectrumInput::Complex(&Image::zeros(3, 3, 3)), false).is_err());
}

#[test]
fn lowpass_keeps_a_slow_cosine_and_removes_a_fast_one() {
    let (w, h) = (64, 32);
    // 2/64 cycles/px horizontally plus 16/64 = 0.25 cycles/px.
    let slow = |x: usize| (2.0 * std::f32::consts::PI * 2.0 * x as f32 / 64.0).cos();
    let fast = |x: usize| (2.0 * std::f32::consts::PI * 16.0 * x as f32 / 64.0).cos();
    let img = Image::from_fn(w, h, 1, |x, _, _| slow(x) + fast(x));
    for profile in [Profile::Ideal, Profile::Butterworth(8)] {
        let p = FilterParams {
            kind: FilterKind::LowPass { cutoff: 0.2 },
            profile,
            unit: FrequencyUnit::Nyquist, // 0.1 cycles/px
        };
        let out = filter(&img, &p).unwrap();
        for y in 0..h {
            for x in 0..w {
                let tol = if profile == Profile::Ideal {
                    1e-4
                } else {
                    2e-3
                };
                assert!((out.get(x, y, 0) - slow(x)).abs() < tol, "{profile:?}");
            }
        }
        let hp = FilterParams {
            kind: FilterKind::HighPass { cutoff: 0.1 },
            profile,
            unit: FrequencyUnit::CyclesPerPixel,
        };
        let out = filter(&img, &hp).unwrap();
        assert!((out.get(5, 3, 0) - fast(5)).abs() < 2e-3);
    }
}

#[test]
fn gaussian_lowpass_attenuates_by_its_formula_and_bands_compose() {
    let (w, h) = (40, 40);
    let f0 = 4.0 / 40.0; // 0.1 cycles/px
    let img = Image::from_fn(w, h, 1, |_, y, _| {
        (2.0 * std::f32::consts::PI * f0 * y as f32).sin()
    });
    let c = 0.08;
    let out = filter(
        &img,
        &FilterParams {
            kind: FilterKind::LowPass { cutoff: c },
            profile: Profile::Gaussian,
            unit: FrequencyUnit::CyclesPerPixel,
        },
    )
    .unwrap();
    let gain = (-(f0 * f0) / (2.0 * c * c)).exp();
    for (a, b) in out.data().iter().zip(img.data()) {
        assert!((a - gain * b).abs() < 1e-4);
    }
    // Band-pass + band-stop = identity.
    let bp = |kind| {
        filter(
            &img,
            &FilterParams {
                kind,
                profile: Profile::Gaussian,
                unit: FrequencyUnit::CyclesPerPixel,
            },
        )
        .unwrap()
    };
    let a = bp(FilterKind::BandPass {
        low: 0.05,
        high: 0.2,
    });
    let b = bp(FilterKind::BandStop {
        low: 0.05,
        high: 0.2,
    });
    for ((x, y), z) in a.data().iter().zip(b.data()).zip(img.data()) {
        assert!((x + y - z).abs() < 1e-4);
    }
}

#[test]
fn notch_removes_a_periodic_pattern_and_keeps_the_rest() {
    let (w, h) = (48, 48);
    let base = noise(w, h, 1, 5);
    // Pattern at (fu, fv) = (6/48, 9/48) cycles/px.
    let (fu, fv) = (6.0 / 48.0, 9.0 / 48.0);
    let pattern = Image::from_fn(w, h, 1, |x, y, _| {
        0.5 * (2.0 * std::f32::consts::PI * (fu * x as f32 + fv * y as f32)).cos()
    });
    let mut img = base.clone();
    img.data_mut()
        .iter_mut()
        .zip(pattern.data())
        .for_each(|(a, b)| *a += b);
    let p = FilterParams {
        kind: FilterKind::Notch {
            points: vec![(fu, fv)],
            radius: 0.5 / 48.0,
        },
        profile: Profile::Ideal,
        unit: FrequencyUnit::CyclesPerPixel,
    };
    let out = filter(&img, &p).unwrap();
    let base_f = filter(&base, &p).unwrap();
    for (a, b) in out.data().iter().zip(base_f.data()) {
        assert!((a - b).abs() < 1e-4);
    }
    // Only the two notched bins of the noise are lost: the output is still close to `base`.
    let err: f32 = out
        .data()
        .iter()
        .zip(base.data())
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f32>()
        / (w * h) as f32;
    assert!(err < 1e-3, "{err}");
}

#[test]
fn custom_mask_centred_or_not() {
    let (w, h) = (9, 6);
    let img = noise(w, h, 1, 8);
    let mut mask = vec![0.0f32; w * h];
    mask[0] = 1.0; // DC only
    let m = Image::from_vec(w, h, 1, mask.clone()).unwrap();
    let out = filter(
        &img,
        &FilterParams {
            kind: FilterKind::Mask {
                mask: m,
                centred: false,
            },
            ..FilterParams::default()
        },
    )
    .unwrap();
    let mean = img.data().iter().sum::<f32>() / (w * h) as f32;
    assert!(out.data().iter().all(|v| (v - mean).abs() < 1e-5));
    let centred = Image::from_vec(w, h, 1, fftshift(&mask, w, h)).unwrap();
    let out2 = filter(
        &img,
        &FilterParams {
            kind: FilterKind::Mask {
                mask: centred,
                centred: true,
            },
            ..FilterParams::default()
        },
    )
    .unwrap();
    assert_eq!(out, out2);
}

#[test]
fn bad_parameters_name_their_field() {
    let img = noise(8, 8, 1, 1);
    let err = |kind, profile| match filter(
        &img,
        &FilterParams {
            kind,
            profile,
            unit: FrequencyUnit::CyclesPerPixel,
        },
    ) {
        Err(KernelError::Invalid { field, .. }) => field.to_string(),
        other => panic!("{other:?}"),
    };
    assert_eq!(
        err(FilterKind::LowPass { cutoff: 0.0 }, Profile::Ideal),
        "cutoff"
    );
    assert_eq!(
        err(
            FilterKind::BandPass {
                low: 0.3,
                high: 0.1
            },
            Profile::Ideal
        ),
        "high"
    );
    assert_eq!(
        err(FilterKind::LowPass { cutoff: 0.1 }, Profile::Butterworth(0)),
        "order"
    );
    assert!(phase_swap(&img, &noise(8, 7, 1, 1)).is_err());
    assert!(spectrum(&Image::zeros(0, 3, 1), &SpectrumParams::default()).is_err());
}

#[test]
fn phase_swap_keeps_each_magnitude() {
    let a = noise(12, 10, 1, 21);
    let b = noise(12, 10, 1, 22);
    let (ab, ba) = phase_swap(&a, &b).unwrap();
    let p = SpectrumParams {
        shift: false,
        log_image: false,
        phase: true,
    };
    let (sa, sb) = (spectrum(&a, &p).unwrap(), spectrum(&b, &p).unwrap());
    let (sab, sba) = (spectrum(&ab, &p).unwrap(), spectrum(&ba, &p).unwrap());
    for i in 0..120 {
        assert!((sab.magnitude.data()[i] - sa.magnitude.data()[i]).abs() < 1e-4);
        assert!((sba.magnitude.data()[i] - sb.magnitude.data()[i]).abs() < 1e-4);
        if sb.magnitude.data()[i] > 1e-3 && sa.magnitude.data()[i] > 1e-3 {
            let d = (sab.phase.as_ref().unwrap().data()[i] - sb.phase.as_ref().unwrap().data()[i])
                .abs();
            assert!(d.min(2.0 * std::f32::consts::PI - d) < 1e-2);
        }
    }
    // Swapping twice gives the originals back.
    let (a2, _) = phase_swap(&ab, &ba).unwrap();
    for (x, y) in a2.data().iter().zip(a.data()) {
        assert!((x - y).abs() < 1e-4);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn prop_round_trip_and_parseval(w in 1usize..24, h in 1usize..24, seed in 0u64..1000) {
        let img = noise(w, h, 1, seed);
        let s = spectrum(&img, &SpectrumParams { shift: true, log_image: false, phase: true }).unwrap();
        let back = inverse(SpectrumInput::Polar { magnitude: &s.magnitude, phase: s.phase.as_ref().unwrap() }, true).unwrap();
        for (a, b) in img.data().iter().zip(back.data()) {
            prop_assert!((a - b).abs() < 1e-5);
        }
        // Parseval with the 1/(WH) normalisation: sum |F|^2 = mean(x^2).
        let e1: f32 = s.magnitude.data().iter().map(|m| m * m).sum();
        let e2: f32 = img.data().iter().map(|v| v * v).sum::<f32>() / (w * h) as f32;
        prop_assert!((e1 - e2).abs() < 1e-4 * e2.max(1.0));
    }
}

#[test]
fn fast_ln_1p_matches_the_library_on_a_sweep() {
    // Zero, subnormals, tiny values (where ln(1 + x) = x), around 1 + x crossing powers of two
    // and sqrt 2, up to f32::MAX; every tier the CPU has runs the same code.
    let mut xs = vec![
        0.0f32,
        1e-45,
        1e-38,
        1e-12,
        1e-7,
        5.96e-8,
        0.414_213_56,
        1.0,
        3.0,
        7.0,
    ];
    let mut x = 1e-30f32;
    while x < 3e38 {
        xs.push(x);
        x *= 1.000_731;
    }
    xs.push(f32::MAX);
    let mut worst = 0.0f64;
    for isa in crate::kernels::cpu::available() {
        let ours: Vec<f32> = isa.run(
            #[inline(always)]
            || xs.iter().map(|&x| super::fast_ln_1p(x)).collect(),
        );
        for (&x, &o) in xs.iter().zip(&ours) {
            let want = (x as f64).ln_1p();
            let rel = if want == 0.0 {
                o.abs() as f64
            } else {
                ((o as f64 - want) / want).abs()
            };
            worst = worst.max(rel);
            assert!(rel < 3e-7, "{isa:?} ln_1p({x:e}) = {o:e}, want {want:e}");
        }
    }
    assert!(worst > 0.0, "a sweep that never differs is suspicious");
    assert_eq!(super::fast_ln_1p(f32::INFINITY), f32::INFINITY);
}

#[test]
fn shifted_and_unshifted_planes_agree_on_odd_and_even_sizes() {
    // The mirrored half and the rotation: shift(unshifted) equals shifted, and the unshifted
    // planes match the full complex DFT's magnitude and phase.
    for &(w, h) in &[(8, 6), (7, 5), (9, 4), (6, 11), (1, 3), (5, 1), (2, 2)] {
        let img = Image::from_fn(w, h, 1, |x, y, _| {
            ((x * 37 + y * 91 + x * y * 13) % 17) as f32 / 17.0
        });
        let all = |shift| SpectrumParams {
            shift,
            log_image: true,
            phase: true,
        };
        let a = spectrum(&img, &all(false)).unwrap();
        let b = spectrum(&img, &all(true)).unwrap();
        let full = crate::kernels::fft::fft2_real(img.data(), w, h);
        let n = (w * h) as f32;
        for y in 0..h {
            for x in 0..w {
                let (sx, sy) = ((x + w / 2) % w, (y + h / 2) % h);
                for (p, q) in [
                    (&a.magnitude, &b.magnitude),
                    (&a.log_image.clone().unwrap(), &b.log_image.clone().unwrap()),
                ] {
                    assert_eq!(p.get(x, y, 0), q.get(sx, sy, 0), "{w}x{h} ({x}, {y})");
                }
                let z = full[y * w + x];
                assert!(
                    (a.magnitude.get(x, y, 0) - z.norm() / n).abs() < 1e-5,
                    "{w}x{h} ({x}, {y})"
                );
                let (pa, pb) = (
                    a.phase.as_ref().unwrap().get(x, y, 0),
                    b.phase.as_ref().unwrap().get(sx, sy, 0),
                );
                assert_eq!(pa, pb);
                if z.norm() > 1e-3 {
                    let d = (pa - z.arg()).abs();
                    assert!(
                        d < 1e-4 || (d - 2.0 * std::f32::consts::PI).abs() < 1e-4,
                        "{w}x{h} ({x}, {y}): {pa} vs {}",
                        z.arg()
                    );
                }
            }
        }
    }
}

/// The spectrum planes straight from the half spectrum of [`fft::rfft2`], coefficient by
/// coefficient with the same scalar expressions as the fused pass: output `(ox, oy)` holds
/// source `(u, v) = (ox - dx, oy - dy) mod (w, h)`, read from the half when `u <= w / 2`, else
/// mirrored from `(w - u, -v)` (same magnitude, negated phase with `-pi` written as `pi`); the
/// log image over the largest `ln(1 + |z|)` of the half.
fn spectrum_reference(img: &Image, params: &SpectrumParams) -> Spectrum {
    let (w, h) = img.dims();
    let hw = crate::kernels::fft::half_width(w);
    let scale = 1.0 / (w * h) as f32;
    let (dx, dy) = if params.shift { (w / 2, h / 2) } else { (0, 0) };
    let (mut mags, mut phases, mut logs) = (vec![], vec![], vec![]);
    for plane in img.split() {
        let half = crate::kernels::fft::rfft2(plane.data(), w, h);
        let r = |z: Complex32| (z.re * z.re + z.im * z.im).sqrt();
        let top = half
            .iter()
            .map(|&z| super::fast_ln_1p(r(z)))
            .fold(0.0f32, f32::max);
        let inv_top = if top > 0.0 { 1.0 / top } else { 1.0 };
        let (mut m, mut p, mut l) = (
            Image::zeros(w, h, 1),
            Image::zeros(w, h, 1),
            Image::zeros(w, h, 1),
        );
        for oy in 0..h {
            for ox in 0..w {
                let (u, v) = ((ox + w - dx) % w, (oy + h - dy) % h);
                let (z, mirrored) = if u < hw {
                    (half[v * hw + u], false)
                } else {
                    (half[((h - v) % h) * hw + (w - u)], true)
                };
                let mut q = super::fast_atan2(z.im, z.re);
                if mirrored {
                    q = -q;
                    if q <= -std::f32::consts::PI {
                        q = std::f32::consts::PI;
                    }
                }
                m.set(ox, oy, 0, r(z) * scale);
                p.set(ox, oy, 0, q);
                l.set(ox, oy, 0, super::fast_ln_1p(r(z)) * inv_top);
            }
        }
        mags.push(m);
        phases.push(p);
        logs.push(l);
    }
    Spectrum {
        magnitude: Image::merge(&mags).unwrap(),
        phase: params.phase.then(|| Image::merge(&phases).unwrap()),
        log_image: params.log_image.then(|| Image::merge(&logs).unwrap()),
        shifted: params.shift,
    }
}

#[test]
fn fused_spectrum_is_the_reference_bit_for_bit_on_every_tier() {
    // Odd and even sizes both ways, widths of less than, exactly and more than a column block
    // of the half (16), one-pixel and one-row images, 1 and 3 channels, every plane choice.
    let sizes = [
        (1, 1),
        (1, 5),
        (5, 1),
        (2, 2),
        (7, 5),
        (8, 6),
        (30, 9),
        (31, 17),
        (33, 4),
        (64, 3),
        (65, 20),
    ];
    for &(w, h) in &sizes {
        for c in [1, 3] {
            let img = noise(w, h, c, (w * 131 + h * 7 + c) as u64);
            for shift in [false, true] {
                for (phase, log_image) in
                    [(true, true), (true, false), (false, true), (false, false)]
                {
                    let params = SpectrumParams {
                        shift,
                        log_image,
                        phase,
                    };
                    let want = spectrum_reference(&img, &params);
                    for isa in crate::kernels::cpu::available() {
                        let got = spectrum_with(&img, &params, isa).unwrap();
                        let what = format!("{w}x{h}x{c} {params:?} {isa:?}");
                        let bits =
                            |i: &Image| i.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                        assert_eq!(bits(&got.magnitude), bits(&want.magnitude), "{what}");
                        assert_eq!(
                            got.phase.as_ref().map(bits),
                            want.phase.as_ref().map(bits),
                            "{what}"
                        );
                        assert_eq!(
                            got.log_image.as_ref().map(bits),
                            want.log_image.as_ref().map(bits),
                            "{what}"
                        );
                        assert_eq!(got.shifted, shift);
                    }
                }
            }
        }
    }
}
