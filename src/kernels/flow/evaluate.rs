//! Flow accuracy against a ground truth (Baker et al., "A database and evaluation methodology
//! for optical flow", IJCV 2011).

use super::io::UNKNOWN_FLOW_THRESH;
use crate::kernels::Image;

/// Mean errors of a flow over the pixels where the ground truth is known.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlowErrors {
    /// Mean endpoint error `sqrt((u - u_gt)^2 + (v - v_gt)^2)`, pixels.
    pub epe: f64,
    /// Mean angular error, degrees: `acos((u u_gt + v v_gt + 1) / sqrt((u^2 + v^2 + 1)(u_gt^2 + v_gt^2 + 1)))`.
    pub aae_deg: f64,
    /// Fraction of known pixels with endpoint error above 1 pixel.
    pub bad_1px: f64,
    /// Number of pixels with known ground truth (both components `|.| <= 1e9`).
    pub known: usize,
}

/// Endpoint and angular errors of `flow` against `gt` (both 2-channel, same size; `gt`
/// components with `|value| > 1e9` are unknown and skipped). All zeros when no pixel is known
/// or the sizes differ (`known == 0` tells).
pub fn evaluate(flow: &Image, gt: &Image) -> FlowErrors {
    let mut e = FlowErrors {
        epe: 0.0,
        aae_deg: 0.0,
        bad_1px: 0.0,
        known: 0,
    };
    if flow.dims() != gt.dims() || flow.channels() != 2 || gt.channels() != 2 {
        return e;
    }
    let (mut sum_epe, mut sum_ae, mut bad) = (0.0f64, 0.0f64, 0usize);
    for (f, g) in flow.data().chunks_exact(2).zip(gt.data().chunks_exact(2)) {
        let (gu, gv) = (g[0] as f64, g[1] as f64);
        if !(gu.abs() <= UNKNOWN_FLOW_THRESH as f64 && gv.abs() <= UNKNOWN_FLOW_THRESH as f64) {
            continue;
        }
        let (u, v) = (f[0] as f64, f[1] as f64);
        let epe = (u - gu).hypot(v - gv);
        let c =
            (u * gu + v * gv + 1.0) / ((u * u + v * v + 1.0) * (gu * gu + gv * gv + 1.0)).sqrt();
        sum_epe += epe;
        sum_ae += c.clamp(-1.0, 1.0).acos();
        bad += usize::from(epe > 1.0);
        e.known += 1;
    }
    if e.known > 0 {
        let n = e.known as f64;
        e.epe = sum_epe / n;
        e.aae_deg = (sum_ae / n).to_degrees();
        e.bad_1px = bad as f64 / n;
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_errors_and_unknowns() {
        let gt = Image::from_vec(3, 1, 2, vec![1.0, 0.0, 0.0, 0.0, 5e9, 0.0]).unwrap();
        let f = Image::from_vec(3, 1, 2, vec![1.0, 1.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
        let e = evaluate(&f, &gt);
        assert_eq!(e.known, 2);
        assert!((e.epe - 0.5).abs() < 1e-12);
        // Pixel 0: (1,1,1).(1,0,1) / (sqrt 3 sqrt 2) -> acos(2/sqrt 6) = 35.26 deg; pixel 1: 0.
        let want = (2.0f64 / 6f64.sqrt()).acos().to_degrees() / 2.0;
        assert!((e.aae_deg - want).abs() < 1e-9);
        assert_eq!(e.bad_1px, 0.0);
    }
}
