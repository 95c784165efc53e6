//! Shi-Tomasi "good features to track" (`cv2.goodFeaturesToTrack`), the fast path behind
//! [`crate::kernels::flow::good_features`].
//!
//! On the gray image in 8-bit units (`255 x` the channel mean of 3 or 4 channels): 3x3 Sobel
//! derivatives (replicated borders, unscaled), the products `Ix^2, Ix Iy, Iy^2` summed over a
//! `block x block` box (replicated borders), the score = the smaller eigenvalue
//! `((a + c) - sqrt((a - c)^2 + 4 b^2)) / 2` of `[a, b; b, c]`; corners are 3x3 maxima of the
//! score (no neighbour strictly larger) at least `quality_level x` the best score, taken
//! strongest first (ties in raster order) while at least `min_distance` (Euclidean) from every
//! corner already kept. Returns integer pixel positions `[x, y]`.
//!
//! Rows run in parallel, the Sobel, box and score loops on the widest ISA tier with the same
//! arithmetic as the one-pixel-at-a-time definition (sums in the same order, no fused
//! multiply-adds), so the corners are the same on every tier; the distance test looks only at
//! the kept corners in the 3x3 grid cells (cells `ceil(min_distance)` px wide) around a
//! candidate, the only ones that can be nearer than `min_distance`.

use rayon::prelude::*;

use crate::kernels::cpu::{self, Isa};
use crate::kernels::flow::FeatureParams;
use crate::kernels::flow::lk::{BLOCK_SIZE, MAX_CORNERS, MIN_DISTANCE, QUALITY_LEVEL};
use crate::kernels::{Image, KernelError};

/// Rows per parallel task.
const BAND: usize = 16;

/// Checks the settings as `cv2.goodFeaturesToTrack`'s ranges here.
fn validate(params: &FeatureParams) -> Result<(), KernelError> {
    MAX_CORNERS.check("max_corners", params.max_corners)?;
    QUALITY_LEVEL.check("quality_level", params.quality_level)?;
    MIN_DISTANCE.check("min_distance", params.min_distance)?;
    BLOCK_SIZE.check("block_size", params.block_size)?;
    if params.block_size.is_multiple_of(2) {
        return Err(KernelError::invalid(
            "block_size",
            format!("must be odd, got {}", params.block_size),
        ));
    }
    Ok(())
}

/// The gray plane in 8-bit units: `255 x` the sample (one channel) or `255 x` the mean of the
/// first three channels (three or four), as `Image::to_gray_mean` sums them.
fn gray255(img: &Image) -> Result<Vec<f32>, KernelError> {
    let c = img.channels();
    if !matches!(c, 1 | 3 | 4) {
        return Err(KernelError::invalid(
            "image",
            format!("must have 1, 3 or 4 channels, got {c}"),
        ));
    }
    let mut out = vec![0.0f32; img.width() * img.height()];
    out.par_chunks_mut(1 << 14)
        .zip(img.data().par_chunks(c << 14))
        .for_each(|(o, s)| {
            if c == 1 {
                o.iter_mut().zip(s).for_each(|(o, &v)| *o = v * 255.0);
            } else {
                for (o, px) in o.iter_mut().zip(s.chunks_exact(c)) {
                    *o = ((px[0] + px[1]) + px[2]) / 3.0 * 255.0;
                }
            }
        });
    Ok(out)
}

/// `Ix^2, Ix Iy, Iy^2` of row `b` (rows `a` above and `c` below, already clamped), replicate
/// borders in `x`.
#[inline(always)]
fn products_row(a: &[f32], b: &[f32], c: &[f32], xx: &mut [f32], xy: &mut [f32], yy: &mut [f32]) {
    let w = b.len();
    assert!(a.len() == w && c.len() == w && xx.len() == w && xy.len() == w && yy.len() == w);
    let mut at = |x: usize| {
        let (l, r) = (x.saturating_sub(1), (x + 1).min(w - 1));
        let gx = (a[r] + 2.0 * b[r] + c[r]) - (a[l] + 2.0 * b[l] + c[l]);
        let gy = (c[l] + 2.0 * c[x] + c[r]) - (a[l] + 2.0 * a[x] + a[r]);
        (xx[x], xy[x], yy[x]) = (gx * gx, gx * gy, gy * gy);
    };
    at(0);
    at(w - 1);
    if w < 3 {
        return;
    }
    let n = w - 2;
    let (a0, a1, a2) = (&a[..n], &a[1..n + 1], &a[2..]);
    let (b0, b2) = (&b[..n], &b[2..]);
    let (c0, c1, c2) = (&c[..n], &c[1..n + 1], &c[2..]);
    let (oxx, oxy, oyy) = (&mut xx[1..n + 1], &mut xy[1..n + 1], &mut yy[1..n + 1]);
    for i in 0..n {
        let gx = (a2[i] + 2.0 * b2[i] + c2[i]) - (a0[i] + 2.0 * b0[i] + c0[i]);
        let gy = (c0[i] + 2.0 * c1[i] + c2[i]) - (a0[i] + 2.0 * a1[i] + a2[i]);
        oxx[i] = gx * gx;
        oxy[i] = gx * gy;
        oyy[i] = gy * gy;
    }
}

/// `out[x] = sum_{j < k} src[clamp(x + j - k/2)]`, the terms added in order of `j`.
#[inline(always)]
fn box_row(src: &[f32], k: usize, ext: &mut Vec<f32>, out: &mut [f32]) {
    let (w, r) = (src.len(), k / 2);
    ext.clear();
    ext.extend(std::iter::repeat_n(src[0], r));
    ext.extend_from_slice(src);
    ext.extend(std::iter::repeat_n(src[w - 1], r));
    out.copy_from_slice(&ext[..w]);
    for j in 1..k {
        out.iter_mut()
            .zip(&ext[j..j + w])
            .for_each(|(o, &v)| *o += v);
    }
}

/// The smaller eigenvalue of the box-summed structure tensor, rows `0 .. h`: the horizontal
/// box sums of the products per row, then the vertical sums and the eigenvalue.
fn scores(g: &[f32], w: usize, h: usize, k: usize, isa: Isa) -> Vec<f32> {
    let n = w * h;
    let (mut hxx, mut hxy, mut hyy) = (vec![0.0f32; n], vec![0.0f32; n], vec![0.0f32; n]);
    let band = w * BAND;
    hxx.par_chunks_mut(band)
        .zip(hxy.par_chunks_mut(band))
        .zip(hyy.par_chunks_mut(band))
        .enumerate()
        .for_each(|(t, ((bxx, bxy), byy))| {
            let mut p = [vec![0.0f32; w], vec![0.0f32; w], vec![0.0f32; w]];
            let mut ext = Vec::with_capacity(w + k);
            isa.run(
                #[inline(always)]
                || {
                    let row = |y: usize| &g[y * w..(y + 1) * w];
                    for (j, ((oxx, oxy), oyy)) in bxx
                        .chunks_exact_mut(w)
                        .zip(bxy.chunks_exact_mut(w))
                        .zip(byy.chunks_exact_mut(w))
                        .enumerate()
                    {
                        let y = t * BAND + j;
                        let (a, c) = (row(y.saturating_sub(1)), row((y + 1).min(h - 1)));
                        let [pxx, pxy, pyy] = &mut p;
                        products_row(a, row(y), c, pxx, pxy, pyy);
                        box_row(pxx, k, &mut ext, oxx);
                        box_row(pxy, k, &mut ext, oxy);
                        box_row(pyy, k, &mut ext, oyy);
                    }
                },
            )
        });
    let r = k / 2;
    let mut score = vec![0.0f32; n];
    score.par_chunks_mut(band).enumerate().for_each(|(t, out)| {
        let mut s = [vec![0.0f32; w], vec![0.0f32; w], vec![0.0f32; w]];
        isa.run(
            #[inline(always)]
            || {
                for (j, o) in out.chunks_exact_mut(w).enumerate() {
                    let y = t * BAND + j;
                    for (acc, plane) in s.iter_mut().zip([&hxx, &hxy, &hyy]) {
                        acc.fill(0.0);
                        for jj in 0..k {
                            let sy = (y + jj).saturating_sub(r).min(h - 1);
                            let src = &plane[sy * w..(sy + 1) * w];
                            acc.iter_mut().zip(src).for_each(|(a, &b)| *a += b);
                        }
                    }
                    let [sa, sb, sc] = &s;
                    for (((o, &a), &b), &c) in o.iter_mut().zip(sa).zip(sb).zip(sc) {
                        *o = 0.5 * (a + c - ((a - c) * (a - c) + 4.0 * b * b).sqrt());
                    }
                }
            },
        )
    });
    score
}

/// 3x3 maxima (no neighbour in the clamped window strictly larger) with `score >= thresh`
/// (and NaN scores, as the comparisons fall), `(score, x, y)` in raster order.
fn candidates(score: &[f32], w: usize, h: usize, thresh: f32) -> Vec<(f32, usize, usize)> {
    let rows: Vec<Vec<(f32, usize, usize)>> = (0..h)
        .into_par_iter()
        .with_min_len(BAND)
        .map(|y| {
            let mut out = Vec::new();
            let (y0, y1) = (y.saturating_sub(1), (y + 1).min(h - 1));
            for x in 0..w {
                let s = score[y * w + x];
                if s < thresh {
                    continue;
                }
                let (x0, x1) = (x.saturating_sub(1), (x + 1).min(w - 1));
                let larger =
                    (y0..=y1).any(|yy| score[yy * w + x0..=yy * w + x1].iter().any(|&v| v > s));
                let is_max = !larger;
                if is_max {
                    out.push((s, x, y));
                }
            }
            out
        })
        .collect();
    rows.concat()
}

/// Greedy selection, strongest first, of candidates at least `min_distance` from every kept
/// corner, at most `max` of them; kept corners are looked up in a grid of
/// `ceil(min_distance)`-px cells.
fn select(
    cands: &[(f32, usize, usize)],
    w: usize,
    h: usize,
    min_distance: f32,
    max: usize,
) -> Vec<[f32; 2]> {
    let md2 = min_distance * min_distance;
    let cell = (min_distance.ceil() as usize).max(1);
    let (gw, gh) = (w.div_ceil(cell), h.div_ceil(cell));
    let mut grid: Vec<Vec<[f32; 2]>> = vec![Vec::new(); gw * gh];
    let mut out: Vec<[f32; 2]> = Vec::new();
    for &(_, x, y) in cands {
        let p = [x as f32, y as f32];
        let (cx, cy) = (x / cell, y / cell);
        let far = (cy.saturating_sub(1)..=(cy + 1).min(gh - 1)).all(|gy| {
            (cx.saturating_sub(1)..=(cx + 1).min(gw - 1)).all(|gx| {
                grid[gy * gw + gx]
                    .iter()
                    .all(|q| (q[0] - p[0]) * (q[0] - p[0]) + (q[1] - p[1]) * (q[1] - p[1]) >= md2)
            })
        });
        if far {
            grid[cy * gw + cx].push(p);
            out.push(p);
            if out.len() == max {
                break;
            }
        }
    }
    out
}

/// Shi-Tomasi corners; see the module docs.
pub fn good_features_to_track(
    img: &Image,
    params: &FeatureParams,
) -> Result<Vec<[f32; 2]>, KernelError> {
    good_features_with(img, params, cpu::isa())
}

/// [`good_features_to_track`] with the vector loops on tier `isa`.
fn good_features_with(
    img: &Image,
    params: &FeatureParams,
    isa: Isa,
) -> Result<Vec<[f32; 2]>, KernelError> {
    validate(params)?;
    let g = gray255(img)?;
    let (w, h) = img.dims();
    if w < 3 || h < 3 {
        return Err(KernelError::invalid("image", "must be at least 3x3"));
    }
    let score = scores(&g, w, h, params.block_size, isa);
    drop(g);
    let best = score
        .par_chunks(1 << 14)
        .map(|c| c.iter().copied().fold(0.0f32, f32::max))
        .reduce(|| 0.0f32, f32::max);
    if best <= 0.0 {
        return Ok(Vec::new());
    }
    let mut cands = candidates(&score, w, h, params.quality_level * best);
    drop(score);
    // Strongest first; ties in raster order (a stable sort).
    cands.par_sort_by(|a, b| b.0.total_cmp(&a.0));
    Ok(select(
        &cands,
        w,
        h,
        params.min_distance,
        params.max_corners,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testutil::noise;

    /// The detector as it was, one pixel at a time on one core (the reference).
    fn reference(img: &Image, params: &FeatureParams) -> Vec<[f32; 2]> {
        let mut g = match img.channels() {
            1 => img.clone(),
            _ => img.to_gray_mean(),
        };
        g.data_mut().iter_mut().for_each(|v| *v *= 255.0);
        let (w, h) = g.dims();
        let d = g.data();
        let at = |x: isize, y: isize| {
            d[y.clamp(0, h as isize - 1) as usize * w + x.clamp(0, w as isize - 1) as usize]
        };
        let (mut xx, mut xy, mut yy) = (
            vec![0.0f32; w * h],
            vec![0.0f32; w * h],
            vec![0.0f32; w * h],
        );
        for y in 0..h as isize {
            for x in 0..w as isize {
                let gx = (at(x + 1, y - 1) + 2.0 * at(x + 1, y) + at(x + 1, y + 1))
                    - (at(x - 1, y - 1) + 2.0 * at(x - 1, y) + at(x - 1, y + 1));
                let gy = (at(x - 1, y + 1) + 2.0 * at(x, y + 1) + at(x + 1, y + 1))
                    - (at(x - 1, y - 1) + 2.0 * at(x, y - 1) + at(x + 1, y - 1));
                let i = y as usize * w + x as usize;
                xx[i] = gx * gx;
                xy[i] = gx * gy;
                yy[i] = gy * gy;
            }
        }
        let k = params.block_size;
        let r = k / 2;
        let boxed = |p: &[f32]| {
            let mut tmp = vec![0.0f32; w * h];
            for y in 0..h {
                for x in 0..w {
                    tmp[y * w + x] = (0..k)
                        .map(|j| p[y * w + (x + j).saturating_sub(r).min(w - 1)])
                        .sum();
                }
            }
            let mut out = vec![0.0f32; w * h];
            for y in 0..h {
                for x in 0..w {
                    for j in 0..k {
                        out[y * w + x] += tmp[(y + j).saturating_sub(r).min(h - 1) * w + x];
                    }
                }
            }
            out
        };
        let (xx, xy, yy) = (boxed(&xx), boxed(&xy), boxed(&yy));
        let score: Vec<f32> = (0..w * h)
            .map(|i| {
                let (a, b, c) = (xx[i], xy[i], yy[i]);
                0.5 * (a + c - ((a - c).powi(2) + 4.0 * b * b).sqrt())
            })
            .collect();
        let best = score.iter().copied().fold(0.0f32, f32::max);
        if best <= 0.0 {
            return Vec::new();
        }
        let thresh = params.quality_level * best;
        let mut cands = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let s = score[y * w + x];
                if s < thresh {
                    continue;
                }
                let mut is_max = true;
                for yy in y.saturating_sub(1)..=(y + 1).min(h - 1) {
                    for xx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                        if score[yy * w + xx] > s {
                            is_max = false;
                        }
                    }
                }
                if is_max {
                    cands.push((s, x, y));
                }
            }
        }
        cands.sort_by(|a, b| b.0.total_cmp(&a.0));
        let md2 = params.min_distance * params.min_distance;
        let mut out: Vec<[f32; 2]> = Vec::new();
        for (_, x, y) in cands {
            let p = [x as f32, y as f32];
            if out
                .iter()
                .all(|q| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) >= md2)
            {
                out.push(p);
                if out.len() == params.max_corners {
                    break;
                }
            }
        }
        out
    }

    /// Same corners, in the same order, as the reference on every tier: tiny, odd, wide and
    /// tall images, 1, 3 and 4 channels, every block size parity case, distances 0 to large,
    /// few and many corners, flat images.
    #[test]
    fn equals_the_reference_on_every_tier() {
        let mut cases = Vec::new();
        for (w, h, c, seed) in [
            (3, 3, 1, 1),
            (4, 7, 1, 2),
            (9, 3, 3, 3),
            (37, 29, 1, 4),
            (64, 41, 4, 5),
            (130, 17, 1, 6),
        ] {
            cases.push(noise(w, h, c, seed));
        }
        cases.push(Image::zeros(12, 10, 1));
        cases.push(Image::from_fn(50, 40, 1, |x, y, _| {
            if (10..30).contains(&x) && (8..25).contains(&y) {
                0.8
            } else {
                0.2
            }
        }));
        let settings = [
            FeatureParams::default(),
            FeatureParams {
                max_corners: 5,
                quality_level: 0.1,
                min_distance: 3.0,
                block_size: 5,
            },
            FeatureParams {
                max_corners: 100_000,
                quality_level: 0.001,
                min_distance: 0.0,
                block_size: 3,
            },
            FeatureParams {
                max_corners: 50,
                quality_level: 0.01,
                min_distance: 2.5,
                block_size: 7,
            },
            FeatureParams {
                max_corners: 1000,
                quality_level: 0.05,
                min_distance: 40.0,
                block_size: 31,
            },
        ];
        for img in &cases {
            for p in &settings {
                let want = reference(img, p);
                for isa in cpu::available() {
                    let got = good_features_with(img, p, isa).unwrap();
                    assert_eq!(
                        got,
                        want,
                        "{}x{}x{} {p:?} {isa:?}",
                        img.width(),
                        img.height(),
                        img.channels()
                    );
                }
            }
        }
    }

    #[test]
    fn refuses_bad_input_naming_the_field() {
        let p = FeatureParams::default();
        let err = |img: &Image, p: &FeatureParams| match good_features_to_track(img, p) {
            Err(KernelError::Invalid { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        assert_eq!(err(&Image::zeros(2, 5, 1), &p), "image");
        assert_eq!(err(&Image::zeros(5, 5, 2), &p), "image");
        let even = FeatureParams {
            block_size: 4,
            ..p.clone()
        };
        assert_eq!(err(&Image::zeros(5, 5, 1), &even), "block_size");
        let none = FeatureParams {
            max_corners: 0,
            ..p
        };
        assert_eq!(err(&Image::zeros(5, 5, 1), &none), "max_corners");
    }
}
