//! Rank filters: median, minimum, maximum over a footprint.
//!
//! `out(x, y) = rank_k { in(x + dx, y + dy) : (dx, dy) in footprint }` with samples outside the
//! image given by the [`Padding`] (default replicate, OpenCV `medianBlur`'s border; for min/max
//! with a footprint containing its anchor, replicate is the same as treating outside pixels as
//! absent). The median is the sample of rank `count / 2` (0-based) of the `count` samples
//! under the footprint: the middle one for odd counts, the upper middle for even counts (SciPy
//! `median_filter`). Channels are filtered independently.
//!
//! Algorithms (all compute exactly the definition):
//! - exactly-8-bit input (see [`super::pixelwise`]) runs on `u8` planes, float input on `f32`
//!   (`planes.rs`: padding, (de)interleaving, the per-plane u8/f32 dispatch);
//! - min/max over a rectangle: separable 1-D passes, direct for short windows and van Herk /
//!   Gil-Werman (3 comparisons per sample whatever the length) for long ones; other footprints
//!   are decomposed into horizontal runs, each run length filtered once (1-D), then the runs
//!   combined row by row (`minmax.rs`);
//! - median 3x3 and 5x5: sorting networks (Paeth / Devillard) evaluated on vectors of lanes
//!   (`network.rs`);
//! - median of larger squares on `u8`: Perreault & Hebert's constant-time histogram median
//!   (column histograms, 16-bin coarse + lazily updated 256-bin fine kernel histograms,
//!   `histogram.rs`);
//! - everything else (float data with large squares, non-square footprints): per-pixel
//!   selection (`select_nth_unstable`) over the gathered samples (here).

mod histogram;
mod minmax;
pub(crate) mod network;
mod planes;

pub(crate) use planes::{PlaneOp, deinterleave, interleave, map_planes_u8, map_planes_u8_or_f32};

use rayon::prelude::*;

use super::footprint::Footprint;
use crate::kernels::border::{Padding, source_index};
use crate::kernels::cpu;
use crate::kernels::{Image, Image8, KernelError, Stop};
use histogram::median_ctmf_band;
use minmax::{
    DIRECT_MAX_H, DIRECT_STREAM_V, minmax_rect, minmax_runs, minmax_runs_stream, minmax_stream,
};
use network::median_net_band;
use planes::{Plane, Source, pad_plane};

/// Which order statistic a rank filter takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RankOp {
    /// Rank `count / 2`.
    Median,
    /// Smallest sample.
    Min,
    /// Largest sample.
    Max,
}

/// Sample types the order kernels run on.
pub(crate) trait Sample: Copy + Send + Sync + Default + PartialOrd + 'static {
    /// Identity of `min`.
    const TOP: Self;
    /// Identity of `max`.
    const BOTTOM: Self;
    fn mn(self, o: Self) -> Self;
    fn mx(self, o: Self) -> Self;
}

impl Sample for u8 {
    const TOP: Self = u8::MAX;
    const BOTTOM: Self = 0;
    #[inline(always)]
    fn mn(self, o: Self) -> Self {
        self.min(o)
    }
    #[inline(always)]
    fn mx(self, o: Self) -> Self {
        self.max(o)
    }
}

impl Sample for f32 {
    const TOP: Self = f32::INFINITY;
    const BOTTOM: Self = f32::NEG_INFINITY;
    #[inline(always)]
    fn mn(self, o: Self) -> Self {
        if o < self { o } else { self }
    }
    #[inline(always)]
    fn mx(self, o: Self) -> Self {
        if o > self { o } else { self }
    }
}

/// Tier of the streaming min/max over non-rectangular footprints.
const RUNS_ISA: cpu::Isa = cpu::Isa::Avx2;

/// Output rows per parallel band.
const BAND: usize = 32;

fn square_offsets(n: usize) -> Vec<(usize, usize)> {
    (0..n * n).map(|k| (k % n, k / n)).collect()
}

/// Median by selection over `offs` (relative to the padded window's top-left) for output row
/// `y`.
fn median_select_row<T: Sample>(p: &Plane<T>, offs: &[(usize, usize)], y: usize, o: &mut [T]) {
    let mut buf: Vec<T> = Vec::with_capacity(offs.len());
    let k = offs.len() / 2;
    for (x, d) in o.iter_mut().enumerate() {
        buf.clear();
        buf.extend(offs.iter().map(|&(i, j)| p.data[(y + j) * p.w + x + i]));
        let (_, m, _) = buf.select_nth_unstable_by(k, |a, b| {
            a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal)
        });
        *d = *m;
    }
}

/// A band kernel for large square medians: `(padded plane, first output row, output rows,
/// output width)`.
type Ctmf<T> = dyn Fn(&Plane<T>, usize, &mut [T], usize) + Sync;

/// Median of a plane over the footprint, band by band: each band pads its own rows (so the
/// image is never copied whole, and the copy stays in cache). `false` when stopped.
fn median_plane<T: Sample, const L: usize>(
    s: &Source<'_, T>,
    fp: &Footprint,
    out: &mut [T],
    stop: Stop<'_>,
    ctmf: Option<&Ctmf<T>>,
) -> bool {
    let (kw, kh) = (fp.width(), fp.height());
    let ow = s.w;
    let pw = ow + kw - 1;
    let square = fp.is_rect() && kw == kh;
    let band = if square && kw > 5 {
        (2 * kw).max(64)
    } else {
        BAND
    };
    let offs: Vec<(usize, usize)> = fp
        .offsets()
        .iter()
        .map(|&(dx, dy)| {
            (
                (dx + fp.anchor().0 as isize) as usize,
                (dy + fp.anchor().1 as isize) as usize,
            )
        })
        .collect();
    let isa = cpu::isa();
    out.par_chunks_mut(ow * band)
        .enumerate()
        .for_each(|(bi, chunk)| {
            if stop.raised() {
                return;
            }
            let rows_in = chunk.len() / ow + kh - 1;
            let mut data = vec![T::default(); rows_in * pw];
            for (j, row) in data.chunks_exact_mut(pw).enumerate() {
                s.padded_row(bi * band + j, row);
            }
            let p = &Plane {
                w: pw,
                h: rows_in,
                data,
            };
            // Rows of the band's own padded plane.
            let y0 = 0;
            if square && (kw == 3 || kw == 5) {
                // AVX-512's 32 vector registers hold a whole 5 x 5 network.
                isa.run(
                    #[inline(always)]
                    || median_net_band::<T, L>(p, kw, y0, chunk, ow),
                );
                return;
            }
            if square && let Some(f) = ctmf {
                f(p, y0, chunk, ow);
                return;
            }
            for (yy, o) in chunk.chunks_exact_mut(ow).enumerate() {
                if stop.raised() {
                    return;
                }
                median_select_row(p, &offs, y0 + yy, o);
            }
        });
    !stop.raised()
}

/// Rank filter of one plane on `T` samples; `fill` where the padding supplies constants.
#[allow(clippy::too_many_arguments)]
fn rank_plane<T: Sample, const L: usize>(
    src: &[T],
    w: usize,
    h: usize,
    op: RankOp,
    fp: &Footprint,
    padding: Padding,
    fill: T,
    stop: Stop<'_>,
    ctmf: Option<&Ctmf<T>>,
) -> Option<Vec<T>> {
    let s = Source {
        src,
        w,
        h,
        reach: fp.reach(),
        padding,
        fill,
    };
    let (kw, kh) = (fp.width(), fp.height());
    if fp.is_rect() && op != RankOp::Median && kh <= DIRECT_STREAM_V && kw <= DIRECT_MAX_H {
        return if op == RankOp::Min {
            minmax_stream::<T, true>(&s, kw, kh, stop)
        } else {
            minmax_stream::<T, false>(&s, kw, kh, stop)
        };
    }
    if op != RankOp::Median && kh <= DIRECT_STREAM_V && kw <= DIRECT_MAX_H {
        return if op == RankOp::Min {
            minmax_runs_stream::<T, true>(&s, fp, RUNS_ISA, stop)
        } else {
            minmax_runs_stream::<T, false>(&s, fp, RUNS_ISA, stop)
        };
    }
    let mut out = vec![T::default(); w * h];
    if fp.is_rect() && op != RankOp::Median {
        let done = if op == RankOp::Min {
            minmax_rect::<T, true>(&s, fp.width(), fp.height(), &mut out, stop)
        } else {
            minmax_rect::<T, false>(&s, fp.width(), fp.height(), &mut out, stop)
        };
        return done.then_some(out);
    }
    let done = match op {
        RankOp::Min | RankOp::Max => {
            let p = pad_plane(src, w, h, fp.reach(), padding, fill);
            if op == RankOp::Min {
                minmax_runs::<T, true>(&p, fp, &mut out, stop)
            } else {
                minmax_runs::<T, false>(&p, fp, &mut out, stop)
            }
        }
        RankOp::Median => median_plane::<T, L>(&s, fp, &mut out, stop, ctmf),
    };
    done.then_some(out)
}

/// Rank filter on one 8-bit plane (`w x h`, row-major): the 8-bit kernel behind
/// [`rank_filter`]. `fill` is used where `padding` supplies a constant (zero / constant).
#[allow(clippy::too_many_arguments)]
pub fn rank_filter_u8(
    src: &[u8],
    w: usize,
    h: usize,
    op: RankOp,
    footprint: &Footprint,
    padding: Padding,
    fill: u8,
    stop: Stop<'_>,
) -> Result<Vec<u8>, KernelError> {
    if src.len() != w * h {
        return Err(KernelError::invalid("image", "plane size mismatch"));
    }
    if w == 0 || h == 0 {
        return Ok(Vec::new());
    }
    let square = footprint.is_rect() && footprint.width() == footprint.height();
    let n = footprint.width();
    let ctmf =
        move |p: &Plane<u8>, y0: usize, o: &mut [u8], ow: usize| median_ctmf_band(p, n, y0, o, ow);
    rank_plane::<u8, 32>(
        src,
        w,
        h,
        op,
        footprint,
        padding,
        fill,
        stop,
        square.then_some(&ctmf as &Ctmf<u8>),
    )
    .ok_or(KernelError::Cancelled)
}

/// Rank filter (see the module doc) of every channel of `img` over `footprint`, samples
/// outside the image given by `padding`.
pub fn rank_filter(
    img: &Image,
    op: RankOp,
    footprint: &Footprint,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image, KernelError> {
    let (w, h) = img.dims();
    if w == 0 || h == 0 {
        return Ok(img.clone());
    }
    let fill_u8 = padding.constant_u8();
    let u8_op = |pl: &[u8], fill: u8| rank_filter_u8(pl, w, h, op, footprint, padding, fill, stop);
    let u8_op = fill_u8.map(|fill| move |pl: &[u8]| u8_op(pl, fill));
    map_planes_u8_or_f32(
        img,
        u8_op.as_ref().map(|f| f as &PlaneOp<u8>),
        &|pl: &[f32]| {
            rank_plane::<f32, 8>(
                pl,
                w,
                h,
                op,
                footprint,
                padding,
                padding.constant(),
                stop,
                None,
            )
            .ok_or(KernelError::Cancelled)
        },
    )
}

/// [`rank_filter`] on an 8-bit image: the same answer (it is one of the input values), in bytes.
/// A `constant` padding value that is not an 8-bit level is refused (use the float image).
pub fn rank_filter8(
    img: &Image8,
    op: RankOp,
    footprint: &Footprint,
    padding: Padding,
    stop: Stop<'_>,
) -> Result<Image8, KernelError> {
    let (w, h) = img.dims();
    if w == 0 || h == 0 {
        return Ok(img.clone());
    }
    let fill = padding
        .constant_u8()
        .ok_or_else(|| KernelError::invalid("value", "is not an 8-bit level k / 255"))?;
    map_planes_u8(img, &|pl: &[u8]| {
        rank_filter_u8(pl, w, h, op, footprint, padding, fill, stop)
    })
}

/// Min/max of one plane with pixels outside the image absent (morphology's border): padding
/// with the operation's identity.
pub(crate) fn minmax_absent<T: Sample, const L: usize>(
    src: &[T],
    w: usize,
    h: usize,
    min: bool,
    fp: &Footprint,
    stop: Stop<'_>,
) -> Option<Vec<T>> {
    let (op, fill) = if min {
        (RankOp::Min, T::TOP)
    } else {
        (RankOp::Max, T::BOTTOM)
    };
    rank_plane::<T, L>(src, w, h, op, fp, Padding::Zero, fill, stop, None)
}

/// The obviously-right reference: for every pixel, gather the footprint's samples (padding
/// outside) and sort them.
pub fn rank_filter_naive(
    img: &Image,
    op: RankOp,
    footprint: &Footprint,
    padding: Padding,
) -> Image {
    let (w, h, c) = (img.width(), img.height(), img.channels());
    let offs = footprint.offsets();
    Image::from_fn(w, h, c, |x, y, ch| {
        let mut v: Vec<f32> = offs
            .iter()
            .map(|&(dx, dy)| {
                let sx = source_index(x as isize + dx, w, padding);
                let sy = source_index(y as isize + dy, h, padding);
                match (sx, sy) {
                    (Some(i), Some(j)) => img.get(i, j, ch),
                    _ => padding.constant(),
                }
            })
            .collect();
        v.sort_by(|a, b| a.total_cmp(b));
        match op {
            RankOp::Min => v[0],
            RankOp::Max => v[v.len() - 1],
            RankOp::Median => v[v.len() / 2],
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::filter::footprint::FootprintShape;
    use crate::kernels::testutil::rng;

    pub(super) fn random_u8_image(w: usize, h: usize, c: usize, levels: u64, seed: u64) -> Image {
        let mut r = rng(seed);
        Image::from_fn(w, h, c, |_, _, _| (r() % levels) as f32 / 255.0)
    }

    pub(super) fn random_f32_image(w: usize, h: usize, c: usize, seed: u64) -> Image {
        let mut r = rng(seed);
        Image::from_fn(w, h, c, |_, _, _| (r() % 1_000_000) as f32 / 999_983.0)
    }

    #[test]
    fn matches_naive_u8_and_float() {
        let pads = [
            Padding::Replicate,
            Padding::Reflect,
            Padding::Zero,
            Padding::Constant(0.2),
            Padding::Constant(51.0 / 255.0),
            Padding::Symmetric,
            Padding::Circular,
        ];
        let fps = [
            Footprint::square(1).unwrap(),
            Footprint::square(3).unwrap(),
            Footprint::square(5).unwrap(),
            Footprint::square(7).unwrap(),
            Footprint::square(9).unwrap(),
            Footprint::disk(5).unwrap(),
            Footprint::cross(7).unwrap(),
            Footprint::rect(3, 8).unwrap(),
            Footprint::from_mask(
                4,
                3,
                vec![
                    true, false, false, true, false, true, true, false, true, true, false, false,
                ],
                Some((1, 2)),
            )
            .unwrap(),
        ];
        let imgs = [
            random_u8_image(45, 37, 1, 256, 1),
            random_u8_image(40, 70, 3, 5, 2),
            random_f32_image(41, 38, 2, 3),
            random_u8_image(3, 4, 1, 256, 4),
        ];
        let mut k = 0;
        for img in &imgs {
            for fp in &fps {
                for op in [RankOp::Median, RankOp::Min, RankOp::Max] {
                    let pad = pads[k % pads.len()];
                    k += 1;
                    let got = rank_filter(img, op, fp, pad, Stop::never()).unwrap();
                    let want = rank_filter_naive(img, op, fp, pad);
                    assert_eq!(
                        got,
                        want,
                        "{op:?} {}x{} {pad:?} on {}x{}x{}",
                        fp.width(),
                        fp.height(),
                        img.width(),
                        img.height(),
                        img.channels()
                    );
                }
            }
        }
    }

    #[test]
    fn large_float_footprints_match_naive() {
        let f = random_f32_image(70, 50, 1, 10);
        let fp = Footprint::new(FootprintShape::Disk, 13).unwrap();
        for op in [RankOp::Median, RankOp::Min, RankOp::Max] {
            let got = rank_filter(&f, op, &fp, Padding::Reflect, Stop::never()).unwrap();
            assert_eq!(
                got,
                rank_filter_naive(&f, op, &fp, Padding::Reflect),
                "{op:?}"
            );
        }
    }

    #[test]
    fn cancelled_when_stopped() {
        let flag = std::sync::atomic::AtomicBool::new(true);
        let img = random_u8_image(20, 20, 1, 256, 1);
        for fp in [Footprint::disk(7).unwrap(), Footprint::square(3).unwrap()] {
            assert_eq!(
                rank_filter(&img, RankOp::Min, &fp, Padding::Replicate, Stop::new(&flag)),
                Err(KernelError::Cancelled)
            );
        }
        let fp = Footprint::square(3).unwrap();
        assert_eq!(
            rank_filter(
                &img,
                RankOp::Median,
                &fp,
                Padding::Replicate,
                Stop::new(&flag)
            ),
            Err(KernelError::Cancelled)
        );
    }

    proptest::proptest! {
        #[test]
        fn min_le_median_le_max(w in 1usize..20, h in 1usize..20, seed in 0u64..1000, n in 0usize..4) {
            let img = random_f32_image(w, h, 1, seed);
            let fp = Footprint::square(2 * n + 1).unwrap();
            let lo = rank_filter(&img, RankOp::Min, &fp, Padding::Replicate, Stop::never()).unwrap();
            let md = rank_filter(&img, RankOp::Median, &fp, Padding::Replicate, Stop::never()).unwrap();
            let hi = rank_filter(&img, RankOp::Max, &fp, Padding::Replicate, Stop::never()).unwrap();
            for ((a, b), c) in lo.data().iter().zip(md.data()).zip(hi.data()) {
                proptest::prop_assert!(a <= b && b <= c);
            }
        }
    }
}
