//! Connected components against OpenCV: `cv2.connectedComponents` labels of two thresholded
//! images (a real photo and fragmented noise), 8- and 4-connectivity, pixel for pixel
//! (fixtures: `tests/data/segment/`, made by `bench/gen_segment_fixtures.py`; SOURCE.md).

mod common;

use fovea::kernels::Stop;
use fovea::kernels::segment::{Connectivity, connected_components};

/// A 16-bit label PNG as labels.
fn labels(rel: &str) -> (usize, usize, Vec<u32>) {
    let img = common::open(rel).to_luma16();
    let (w, h) = img.dimensions();
    (
        w as usize,
        h as usize,
        img.into_raw().into_iter().map(u32::from).collect(),
    )
}

#[test]
fn components_are_identical_to_opencv() {
    for name in ["fruits", "noise"] {
        let (w, h, mask) = common::load_levels(format!("segment/cc_{name}_mask.png"));
        for (conn, tag) in [(Connectivity::Eight, 8), (Connectivity::Four, 4)] {
            let (cw, ch, want) = labels(&format!("segment/cc_{name}_cv2_{tag}.png"));
            assert_eq!((cw, ch), (w, h));
            let got = connected_components(&mask, w, h, conn, Stop::never()).unwrap();
            let differ = got
                .labels
                .to_u32()
                .iter()
                .zip(&want)
                .filter(|(a, b)| a != b)
                .count();
            let n = want.iter().copied().max().unwrap();
            println!(
                "{name} {tag}-connectivity: {} components (OpenCV {n}), {differ} pixels differ",
                got.count
            );
            assert_eq!(got.count as u32, n);
            assert_eq!(differ, 0);
        }
    }
}
