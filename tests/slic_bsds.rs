//! SLIC on two BSDS500 test images (tests/data/segment/bsds, SOURCE.md) against scikit-image's
//! `slic` on the same images with the same `segments` and `compactness`: boundary recall at
//! least, undersegmentation error at most, count within 25% of the request (connectivity is
//! checked by the kernel's unit tests).
//!
//! The scikit-image figures were measured by `bench/compare_slic_bsds.py` (scikit-image 0.26.0,
//! `slic(rgb, n_segments=200, compactness=10, start_label=0)`, its defaults otherwise) with the
//! metrics computed here: boundary recall with a 2 px tolerance (a human boundary pixel of
//! `<id>_bdry<k>.png` counts when a superpixel boundary pixel, one whose right or lower
//! neighbour has another label, lies in the 5 x 5 square around it), averaged over annotators;
//! undersegmentation error (Neubert and Protzel): sum over human segments G and superpixels S
//! meeting G of min(|S & G|, |S - G|) over the pixels, averaged over annotators.

mod common;

use std::collections::HashMap;

use fovea::kernels::Stop;
use fovea::kernels::segment::{SlicParams, boundary_mask, slic};

/// (image, BR skimage, UE skimage) at segments 200, compactness 10.
const SKIMAGE: [(&str, f64, f64); 2] = [("3063", 0.8762, 0.0571), ("8068", 0.8358, 0.0802)];

fn annotators(id: &str) -> usize {
    (1..)
        .take_while(|k| common::data(format!("segment/bsds/{id}_seg{k}.png")).exists())
        .count()
}

fn recall(labels: &[u32], w: usize, h: usize, truth: &[u8]) -> f64 {
    let b = boundary_mask(labels, w, h);
    let (mut hit, mut n) = (0usize, 0usize);
    for y in 0..h {
        for x in 0..w {
            if truth[y * w + x] == 0 {
                continue;
            }
            n += 1;
            let near = (y.saturating_sub(2)..(y + 3).min(h))
                .any(|yy| (x.saturating_sub(2)..(x + 3).min(w)).any(|xx| b[yy * w + xx]));
            hit += usize::from(near);
        }
    }
    hit as f64 / n.max(1) as f64
}

fn under(labels: &[u32], truth: &[u16]) -> f64 {
    let mut size: HashMap<u32, usize> = HashMap::new();
    let mut pair: HashMap<(u32, u16), usize> = HashMap::new();
    for (&s, &g) in labels.iter().zip(truth) {
        *size.entry(s).or_default() += 1;
        *pair.entry((s, g)).or_default() += 1;
    }
    let e: usize = pair.iter().map(|(&(s, _), &n)| n.min(size[&s] - n)).sum();
    e as f64 / labels.len() as f64
}

#[test]
fn slic_beats_scikit_image_on_bsds500() {
    for (id, br_sk, ue_sk) in SKIMAGE {
        let img = common::load_rgb(format!("segment/bsds/{id}.jpg"));
        let (w, h) = img.dims();
        let sp = slic(
            &img,
            None,
            &SlicParams {
                segments: 200,
                compactness: 10.0,
                ..Default::default()
            },
            Stop::never(),
        )
        .unwrap();
        let k = annotators(id);
        assert!(k >= 5);
        let (mut br, mut ue) = (0.0, 0.0);
        for a in 1..=k {
            let (_, _, bdry) = common::load_levels(format!("segment/bsds/{id}_bdry{a}.png"));
            br += recall(&sp.labels, w, h, &bdry) / k as f64;
            let seg = common::open(format!("segment/bsds/{id}_seg{a}.png"))
                .to_luma16()
                .into_raw();
            ue += under(&sp.labels, &seg) / k as f64;
        }
        println!(
            "BSDS {id}: BR {br:.4} (skimage {br_sk}), UE {ue:.4} (skimage {ue_sk}), count {} of 200",
            sp.count
        );
        assert!(br >= br_sk, "{id}: boundary recall {br} < {br_sk}");
        assert!(ue <= ue_sk, "{id}: undersegmentation error {ue} > {ue_sk}");
        assert!((150..=250).contains(&sp.count), "{id}: count {}", sp.count);
    }
}
