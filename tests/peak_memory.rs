//! The memory estimates of the heavy kernels against their measured peaks: a counting global
//! allocator records the largest number of bytes live at once while a kernel runs (every thread,
//! rayon's included), and each kernel's `peak_bytes` must be within 2x of it (above half and
//! below twice the measured figure). Printed, then asserted.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use fovea::kernels::flow::{
    AccurateParams, DenseFlowParams, DenseLkParams, DenseMethod, DisParams, HornSchunckParams,
    dense_flow,
};
use fovea::kernels::restore::deconvolve::{DeconvolveMethod, DeconvolveParams, Psf, deconvolve};
use fovea::kernels::stereo::{Aggregation, StereoParams, disparity};
use fovea::kernels::{Image, Stop};

struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(l) };
        if !p.is_null() {
            let now = LIVE.fetch_add(l.size(), Ordering::Relaxed) + l.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) };
        LIVE.fetch_sub(l.size(), Ordering::Relaxed);
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        let q = unsafe { System.realloc(p, l, new) };
        if !q.is_null() {
            if new >= l.size() {
                let now = LIVE.fetch_add(new - l.size(), Ordering::Relaxed) + new - l.size();
                PEAK.fetch_max(now, Ordering::Relaxed);
            } else {
                LIVE.fetch_sub(l.size() - new, Ordering::Relaxed);
            }
        }
        q
    }
}

#[global_allocator]
static A: Counting = Counting;

/// One measurement at a time (the counters are global).
static ONE: Mutex<()> = Mutex::new(());

/// Bytes allocated beyond what was live before `f`, at the peak while it ran (its result
/// included).
fn measure<T>(f: impl FnOnce() -> T) -> (T, u64) {
    let base = LIVE.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let r = f();
    let peak = PEAK.load(Ordering::Relaxed);
    (r, (peak - base) as u64)
}

fn textured(w: usize, h: usize, c: usize, shift: f32) -> Image {
    Image::from_fn(w, h, c, |x, y, ch| {
        let x = x as f32 + shift;
        let v = ((x * 0.37).sin() * (y as f32 * 0.23).cos()
            + ((x * 0.11 + y as f32 * 0.07 + ch as f32).sin()))
            * 0.25
            + 0.5;
        v.clamp(0.0, 1.0)
    })
}

fn check(name: &str, estimate: u64, measured: u64) {
    let ratio = estimate as f64 / measured.max(1) as f64;
    println!(
        "{name}: estimate {:.2} MiB, measured peak {:.2} MiB, ratio {ratio:.2}",
        estimate as f64 / 1048576.0,
        measured as f64 / 1048576.0
    );
    assert!(
        (0.5..=2.0).contains(&ratio),
        "{name}: estimate {estimate} vs measured {measured}"
    );
}

#[test]
fn stereo_estimates_within_2x() {
    let _g = ONE.lock().unwrap();
    let flag = AtomicBool::new(false);
    for (w, h, c, nd, agg) in [
        (160, 120, 3, 32, Aggregation::Sgm),
        (320, 240, 3, 64, Aggregation::Sgm),
        (320, 240, 1, 48, Aggregation::Wta),
        (240, 180, 3, 32, Aggregation::Bp),
    ] {
        let l = textured(w, h, c, 0.0);
        let r = textured(w, h, c, 5.0);
        let p = StereoParams {
            max_disparity: nd,
            aggregation: agg,
            ..StereoParams::default()
        };
        let (out, m) = measure(|| disparity(&l, &r, &p, Stop::new(&flag)));
        out.unwrap();
        check(
            &format!("stereo {w}x{h}x{c} nd {nd} {agg:?}"),
            fovea::kernels::stereo::peak_bytes(w, h, c, &p),
            m,
        );
    }
}

#[test]
fn flow_estimates_within_2x() {
    let _g = ONE.lock().unwrap();
    let flag = AtomicBool::new(false);
    let methods = [
        ("accurate", DenseMethod::Accurate(AccurateParams::default())),
        ("fast", DenseMethod::Dis(DisParams::default())),
        (
            "horn-schunck",
            DenseMethod::HornSchunck(HornSchunckParams {
                iterations: 20,
                ..HornSchunckParams::default()
            }),
        ),
        (
            "lucas-kanade",
            DenseMethod::LucasKanade(DenseLkParams::default()),
        ),
    ];
    for (w, h, c) in [(128, 96, 3), (256, 192, 1)] {
        for (name, m) in &methods {
            let f1 = textured(w, h, c, 0.0);
            let f2 = textured(w, h, c, 1.5);
            let p = DenseFlowParams { method: m.clone() };
            let (out, meas) = measure(|| dense_flow(&f1, &f2, &p, Stop::new(&flag)));
            out.unwrap();
            check(
                &format!("flow {name} {w}x{h}x{c}"),
                fovea::kernels::flow::dense::peak_bytes(w, h, c, &p),
                meas,
            );
        }
    }
}

#[test]
fn fft_restoration_estimates_within_2x() {
    let _g = ONE.lock().unwrap();
    let flag = AtomicBool::new(false);
    for (w, h, c, method, psf) in [
        (
            256,
            256,
            1,
            DeconvolveMethod::Wiener,
            Psf::Gaussian { sigma: 2.0 },
        ),
        (
            300,
            200,
            3,
            DeconvolveMethod::Wiener,
            Psf::Motion {
                length: 15.0,
                angle: 30.0,
            },
        ),
        (
            256,
            192,
            3,
            DeconvolveMethod::RichardsonLucy,
            Psf::Gaussian { sigma: 1.5 },
        ),
        (
            200,
            200,
            1,
            DeconvolveMethod::Gradient,
            Psf::Gaussian { sigma: 3.0 },
        ),
    ] {
        let img = textured(w, h, c, 0.0);
        let p = DeconvolveParams {
            method,
            iterations: 5,
            ..DeconvolveParams::default()
        };
        let (out, m) = measure(|| deconvolve(&img, &psf, &p, Stop::new(&flag)));
        out.unwrap();
        check(
            &format!("deconvolve {method:?} {w}x{h}x{c}"),
            fovea::kernels::restore::deconvolve::peak_bytes(w, h, c, &psf, &p),
            m,
        );
    }
}
