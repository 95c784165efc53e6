//! Accuracy of the default (`accurate`) dense flow and of the `fast` preset on the six
//! Middlebury training sequences
//! with public ground truth, against OpenCV DIS (medium preset) measured on the same gray
//! frames (cv2 5.1, see bench/compare_flow.py).

mod common;

use fovea::kernels::Stop;
use fovea::kernels::flow::{
    AccurateParams, DenseFlowParams, DenseMethod, DisParams, dense_flow, evaluate, read_flo,
};
use rayon::prelude::*;

/// (sequence, OpenCV DIS medium average EPE on the gray frames).
const SEQUENCES: [(&str, f64); 6] = [
    ("Dimetrodon", 0.153),
    ("Grove2", 0.324),
    ("Hydrangea", 0.251),
    ("RubberWhale", 0.223),
    ("Urban2", 0.652),
    ("Venus", 0.391),
];

#[test]
fn accurate_beats_dis_medium_on_middlebury() {
    let params = DenseFlowParams::default();
    let rows: Vec<(&str, f64, f64, f64)> = SEQUENCES
        .par_iter()
        .map(|&(seq, dis)| {
            let (f1, f2) = common::flow_frames(seq);
            let flo = common::data(format!("middlebury-flow/{seq}/flow10.flo"));
            let gt = read_flo(&std::fs::read(flo).unwrap()).unwrap();
            let flow = dense_flow(&f1, &f2, &params, Stop::never()).unwrap();
            let e = evaluate(&flow, &gt);
            (seq, e.epe, e.aae_deg, dis)
        })
        .collect();
    println!(
        "{:<12} {:>8} {:>8} {:>8} {:>6}",
        "sequence", "EPE", "AAE", "DIS EPE", "ratio"
    );
    let (mut sum, mut sum_dis) = (0.0, 0.0);
    for &(seq, epe, aae, dis) in &rows {
        println!(
            "{seq:<12} {epe:>8.3} {aae:>8.2} {dis:>8.3} {:>6.2}",
            epe / dis
        );
        sum += epe;
        sum_dis += dis;
    }
    let (mean, mean_dis) = (sum / 6.0, sum_dis / 6.0);
    println!(
        "{:<12} {mean:>8.4} {:>8} {mean_dis:>8.4} {:>6.2}",
        "mean",
        "",
        mean / mean_dis
    );
    for &(seq, epe, _, dis) in &rows {
        assert!(
            epe < dis,
            "{seq}: EPE {epe:.3} not below DIS medium {dis:.3}"
        );
    }
    assert!(
        mean <= 0.8 * mean_dis,
        "mean EPE {mean:.4} not 20% below DIS mean {mean_dis:.4}"
    );
}

#[test]
fn fast_preset_beats_dis_medium_on_middlebury() {
    let params = DenseFlowParams {
        method: DenseMethod::Accurate(AccurateParams::fast()),
    };
    let rows: Vec<(&str, f64, f64)> = SEQUENCES
        .par_iter()
        .map(|&(seq, dis)| {
            let (f1, f2) = common::flow_frames(seq);
            let flo = common::data(format!("middlebury-flow/{seq}/flow10.flo"));
            let gt = read_flo(&std::fs::read(flo).unwrap()).unwrap();
            let flow = dense_flow(&f1, &f2, &params, Stop::never()).unwrap();
            (seq, evaluate(&flow, &gt).epe, dis)
        })
        .collect();
    let mut sum = 0.0;
    for &(seq, epe, dis) in &rows {
        println!("fast {seq:<12} EPE {epe:.3} (DIS medium {dis:.3})");
        sum += epe;
    }
    let mean = sum / 6.0;
    println!("fast mean EPE {mean:.4}");
    for &(seq, epe, dis) in &rows {
        assert!(
            epe < dis,
            "{seq}: fast EPE {epe:.3} not below DIS medium {dis:.3}"
        );
    }
    assert!(mean < 0.27, "fast mean EPE {mean:.4}");
}

/// The `fast` method (dense inverse search, DIS medium's operating point) on all six
/// sequences: each within 1.5x of OpenCV DIS medium's EPE on the same frames and the mean
/// below 0.35 (measured: 0.325; DIS medium 0.332). A broken step (no refinement, no
/// propagation, a wrong sign in the patch update) lands well above.
#[test]
fn dis_fast_matches_dis_medium_on_middlebury() {
    let params = DenseFlowParams {
        method: DenseMethod::Dis(DisParams::default()),
    };
    let rows: Vec<(&str, f64, f64, f64)> = SEQUENCES
        .iter()
        .map(|&(seq, dis)| {
            let (f1, f2) = common::flow_frames(seq);
            let flo = common::data(format!("middlebury-flow/{seq}/flow10.flo"));
            let gt = read_flo(&std::fs::read(flo).unwrap()).unwrap();
            let t = std::time::Instant::now();
            let flow = dense_flow(&f1, &f2, &params, Stop::never()).unwrap();
            let ms = t.elapsed().as_secs_f64() * 1e3;
            (seq, evaluate(&flow, &gt).epe, dis, ms)
        })
        .collect();
    let (mut sum, mut sum_dis) = (0.0, 0.0);
    for &(seq, epe, dis, ms) in &rows {
        println!("dis-fast {seq:<12} EPE {epe:.3} (DIS medium {dis:.3}) {ms:.1} ms");
        sum += epe;
        sum_dis += dis;
    }
    let (mean, mean_dis) = (sum / 6.0, sum_dis / 6.0);
    println!("dis-fast mean EPE {mean:.4} (DIS medium {mean_dis:.4})");
    for &(seq, epe, dis, _) in &rows {
        assert!(
            epe < 1.5 * dis,
            "{seq}: fast EPE {epe:.3} vs DIS medium {dis:.3}"
        );
    }
    assert!(
        mean < 0.35,
        "fast mean EPE {mean:.4} (DIS medium {mean_dis:.4})"
    );
}
