//! Loopy belief propagation on the 4-connected pixel grid (Felzenszwalb and Huttenlocher, "Efficient
//! Belief Propagation for Early Vision", IJCV 2006), min-sum, as an alternative optimiser to SGM.
//!
//! Energy: `E(f) = sum_p D_p(f_p) + sum_{p~q} V(f_p - f_q)` with the (filtered) matching cost as
//! `D` and the truncated linear smoothness `V(a) = min(s |a|, t)`.
//!
//! Message from `p` to its neighbour `q`:
//! `m_pq(d') = min_d (h(d) + V(d - d'))`, `h = D_p + sum_{r~p, r != q} m_rp`, computed in
//! `O(labels)` by the distance transform of `V` (a forward and a backward pass of
//! `m(d) = min(m(d), m(d -+ 1) + s)`, then `min(m, min h + t)`), and normalised to `min m = 0`
//! (so every message lies in `[0, t]` and fits `u16`).
//!
//! Schedule: red-black (checkerboard): one iteration updates the messages into the nodes with
//! `x + y` even from their (odd) neighbours, then the messages into the odd nodes; a node's four
//! incoming messages are stored with the node, per colour, so each half-iteration reads one colour
//! and writes the other (rows in parallel).
//!
//! Multi-scale: level `l + 1` groups `2 x 2` nodes of level `l` (`D` summed over the block);
//! levels run coarsest first, each starting from the messages of its parent node on the level
//! above (zero on the coarsest). The beliefs `b_q = D_q + sum_p m_pq` of the finest level are the
//! output volume (`u16`, same layout as the cost volume).
//!
//! All arithmetic is integer (quantised cost units), so the result does not depend on the
//! schedule's parallel split.

use rayon::prelude::*;

use super::cost::CostVolume;
use crate::kernels::{KernelError, Stop};

/// Settings in quantised cost units.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BpSettings {
    /// Slope `s` of `V` per label.
    pub slope: u32,
    /// Truncation `t` of `V` (`<= 65535`).
    pub truncation: u32,
    /// Iterations per level.
    pub iterations: usize,
    /// Number of levels (1 = single scale).
    pub levels: usize,
}

/// Sides a message comes from: from the left neighbour, the right one, above, below.
const LEFT: usize = 0;
const RIGHT: usize = 1;
const UP: usize = 2;
const DOWN: usize = 3;
/// `(dx, dy)` from a node to the neighbour on each side.
const OFFSET: [(isize, isize); 4] = [(-1, 0), (1, 0), (0, -1), (0, 1)];
/// The side `q` is on, seen from its neighbour `p` on side `s`.
const OPPOSITE: [usize; 4] = [RIGHT, LEFT, DOWN, UP];

/// The distance transform of the truncated linear smoothness: `out(d') = min_d (h(d) + min(s |d -
/// d'|, t)) - min h`. `tmp` is scratch of `h`'s length.
#[inline]
pub(crate) fn message(h: &[u32], s: u32, t: u32, tmp: &mut [u32], out: &mut [u16]) {
    let n = h.len();
    tmp.copy_from_slice(h);
    for d in 1..n {
        tmp[d] = tmp[d].min(tmp[d - 1] + s);
    }
    for d in (0..n - 1).rev() {
        tmp[d] = tmp[d].min(tmp[d + 1] + s);
    }
    let lo = tmp.iter().copied().min().unwrap_or(0);
    let cap = lo + t;
    for (o, &m) in out.iter_mut().zip(tmp.iter()) {
        *o = (m.min(cap) - lo) as u16;
    }
}

/// One grid level: data costs and the messages into every node, stored per colour
/// (`(x + y) % 2`) and side, at compact index `(y * hw + x / 2) * nd`, `hw = ceil(w / 2)`.
struct Level {
    w: usize,
    h: usize,
    nd: usize,
    data: Vec<u32>,
    msg: [[Vec<u16>; 4]; 2],
}

impl Level {
    fn new(w: usize, h: usize, nd: usize, data: Vec<u32>) -> Self {
        let n = h * w.div_ceil(2) * nd;
        Self {
            w,
            h,
            nd,
            data,
            msg: std::array::from_fn(|_| std::array::from_fn(|_| vec![0u16; n])),
        }
    }

    fn hw(&self) -> usize {
        self.w.div_ceil(2)
    }

    /// Compact offset of node `(x, y)` in its colour's arrays.
    fn at(&self, x: usize, y: usize) -> usize {
        (y * self.hw() + x / 2) * self.nd
    }

    /// The coarser level: `2 x 2` blocks, data summed.
    fn coarser(&self) -> Level {
        let (w2, h2, nd) = (self.w.div_ceil(2), self.h.div_ceil(2), self.nd);
        let mut data = vec![0u32; w2 * h2 * nd];
        data.par_chunks_mut(w2 * nd)
            .enumerate()
            .for_each(|(y2, row)| {
                for y in 2 * y2..(2 * y2 + 2).min(self.h) {
                    for x in 0..self.w {
                        let src = &self.data[(y * self.w + x) * nd..][..nd];
                        let dst = &mut row[(x / 2) * nd..][..nd];
                        dst.iter_mut().zip(src).for_each(|(d, &s)| *d += s);
                    }
                }
            });
        Level::new(w2, h2, nd, data)
    }

    /// Messages initialised from the parent nodes on the coarser level `up`.
    fn init_from(&mut self, up: &Level) {
        let (w, nd, hw) = (self.w, self.nd, self.hw());
        for c in 0..2 {
            for side in 0..4 {
                self.msg[c][side]
                    .par_chunks_mut(hw * nd)
                    .enumerate()
                    .for_each(|(y, row)| {
                        for (i, dst) in row.chunks_exact_mut(nd).enumerate() {
                            let x = 2 * i + ((y + c) & 1);
                            if x >= w {
                                continue;
                            }
                            let (px, py) = (x / 2, y / 2);
                            let pc = (px + py) & 1;
                            dst.copy_from_slice(&up.msg[pc][side][up.at(px, py)..][..nd]);
                        }
                    });
            }
        }
    }

    /// `D_p + sum of the four messages into p` for every node `p` of colour `c` (compact layout).
    fn totals(&self, c: usize, tot: &mut [u32]) {
        let (w, nd, hw) = (self.w, self.nd, self.hw());
        let msg = &self.msg[c];
        tot.par_chunks_mut(hw * nd)
            .enumerate()
            .for_each(|(y, row)| {
                for (i, t) in row.chunks_exact_mut(nd).enumerate() {
                    let x = 2 * i + ((y + c) & 1);
                    if x >= w {
                        continue;
                    }
                    let p = (y * hw + i) * nd;
                    t.copy_from_slice(&self.data[(y * w + x) * nd..][..nd]);
                    for m in msg {
                        t.iter_mut()
                            .zip(&m[p..p + nd])
                            .for_each(|(a, &b)| *a += u32::from(b));
                    }
                }
            });
    }

    /// One half-iteration: recompute the messages into the nodes of colour `c` from their
    /// neighbours (of the other colour). `tot` is scratch of one colour's size.
    fn update(
        &mut self,
        c: usize,
        s: &BpSettings,
        tot: &mut [u32],
        stop: Stop<'_>,
    ) -> Result<(), KernelError> {
        let (w, h, nd, hw) = (self.w, self.h, self.nd, self.hw());
        self.totals(1 - c, tot);
        let tot = &*tot;
        let [m0, m1] = &mut self.msg;
        let (dst, src) = if c == 0 { (m0, &*m1) } else { (m1, &*m0) };
        let [d0, d1, d2, d3] = dst;
        d0.par_chunks_mut(hw * nd)
            .zip(d1.par_chunks_mut(hw * nd))
            .zip(d2.par_chunks_mut(hw * nd))
            .zip(d3.par_chunks_mut(hw * nd))
            .enumerate()
            .try_for_each(|(y, (((r0, r1), r2), r3))| {
                stop.check()?;
                let mut hbuf = vec![0u32; nd];
                let mut tmp = vec![0u32; nd];
                let mut rows: [&mut [u16]; 4] = [r0, r1, r2, r3];
                for i in 0..hw {
                    let x = 2 * i + ((y + c) & 1);
                    if x >= w {
                        continue;
                    }
                    for (side, row) in rows.iter_mut().enumerate() {
                        let (dx, dy) = OFFSET[side];
                        let (px, py) = (x as isize + dx, y as isize + dy);
                        if px < 0 || py < 0 || px >= w as isize || py >= h as isize {
                            continue;
                        }
                        let (px, py) = (px as usize, py as usize);
                        let p = (py * hw + px / 2) * nd;
                        // h = D_p + the messages into p except the one from q.
                        let back = &src[OPPOSITE[side]][p..p + nd];
                        for ((o, &t), &b) in hbuf.iter_mut().zip(&tot[p..p + nd]).zip(back) {
                            *o = t - u32::from(b);
                        }
                        let out = &mut row[i * nd..(i + 1) * nd];
                        message(&hbuf, s.slope, s.truncation, &mut tmp, out);
                    }
                }
                Ok(())
            })
    }

    /// Beliefs `D + sum of the incoming messages`, `[y][x][k]`, saturated to `u16`.
    fn beliefs(&self) -> Vec<u16> {
        let (w, nd) = (self.w, self.nd);
        let mut b = vec![0u16; w * self.h * nd];
        b.par_chunks_mut(w * nd).enumerate().for_each(|(y, row)| {
            for (x, out) in row.chunks_exact_mut(nd).enumerate() {
                let c = (x + y) & 1;
                let p = self.at(x, y);
                let d = &self.data[(y * w + x) * nd..][..nd];
                for (k, o) in out.iter_mut().enumerate() {
                    let v = d[k] + self.msg[c].iter().map(|m| u32::from(m[p + k])).sum::<u32>();
                    *o = v.min(u32::from(u16::MAX)) as u16;
                }
            }
        });
        b
    }
}

/// Beliefs of the finest level after multi-scale red-black BP on `vol` (see the module docs).
pub(crate) fn bp(
    vol: &CostVolume,
    s: &BpSettings,
    stop: Stop<'_>,
) -> Result<Vec<u16>, KernelError> {
    let (w, h, nd) = (vol.width, vol.height, vol.ndisp);
    let data = vol.data.iter().map(|&v| u32::from(v)).collect();
    let mut levels = vec![Level::new(w, h, nd, data)];
    while levels.len() < s.levels.max(1) {
        let last = levels.last().expect("at least one level");
        if last.w < 2 && last.h < 2 {
            break;
        }
        let next = last.coarser();
        levels.push(next);
    }
    for l in (0..levels.len()).rev() {
        if l + 1 < levels.len() {
            let (fine, coarse) = levels.split_at_mut(l + 1);
            fine[l].init_from(&coarse[0]);
            // The coarse level's messages are no longer needed.
            coarse[0] = Level::new(0, 0, nd, Vec::new());
        }
        let lv = &mut levels[l];
        let mut tot = vec![0u32; lv.h * lv.hw() * nd];
        for _ in 0..s.iterations {
            lv.update(0, s, &mut tot, stop)?;
            lv.update(1, s, &mut tot, stop)?;
        }
    }
    Ok(levels[0].beliefs())
}

/// Bytes of the BP buffers per cost-volume element (`u16` element of the volume = 2 bytes): the
/// `u32` data of all levels (`4 * 4/3`), the `u16` messages of two adjacent levels
/// (`4 * 2 * 5/4`), the `u32` sender totals of one colour and the `u16` beliefs.
pub(crate) const BP_BYTES_PER_ELEMENT: usize = 6 + 10 + 2 + 2;

/// Slow reference: synchronous min-sum BP on one level by brute force (`m_pq(d') = min_d (h(d) +
/// min(s |d - d'|, t))` over all `d`), `i64`, messages normalised to `min 0`; after
/// `iterations` rounds of the same red-black schedule, the beliefs.
#[cfg(test)]
pub(crate) fn bp_reference(vol: &CostVolume, s: &BpSettings) -> Vec<u16> {
    let (w, h, nd) = (vol.width, vol.height, vol.ndisp);
    let v =
        |a: usize, b: usize| i64::from(s.slope * a.abs_diff(b) as u32).min(i64::from(s.truncation));
    // msg[side][node][k]: into node from the neighbour on `side`.
    let mut msg = vec![vec![vec![0i64; nd]; w * h]; 4];
    let d = |p: usize, k: usize| i64::from(vol.data[p * nd + k]);
    for _ in 0..s.iterations {
        for c in 0..2 {
            for y in 0..h {
                for x in 0..w {
                    if (x + y) & 1 != c {
                        continue;
                    }
                    let q = y * w + x;
                    for side in 0..4 {
                        let (dx, dy) = OFFSET[side];
                        let (px, py) = (x as isize + dx, y as isize + dy);
                        if px < 0 || py < 0 || px >= w as isize || py >= h as isize {
                            continue;
                        }
                        let p = py as usize * w + px as usize;
                        let hp: Vec<i64> = (0..nd)
                            .map(|k| {
                                d(p, k)
                                    + (0..4)
                                        .filter(|&r| r != OPPOSITE[side])
                                        .map(|r| msg[r][p][k])
                                        .sum::<i64>()
                            })
                            .collect();
                        let m: Vec<i64> = (0..nd)
                            .map(|k2| (0..nd).map(|k| hp[k] + v(k, k2)).min().unwrap())
                            .collect();
                        let lo = *m.iter().min().unwrap();
                        msg[side][q] = m.iter().map(|&a| a - lo).collect();
                    }
                }
            }
        }
    }
    (0..w * h)
        .flat_map(|p| {
            let msg = &msg;
            (0..nd).map(move |k| (d(p, k) + (0..4).map(|r| msg[r][p][k]).sum::<i64>()) as u16)
        })
        .collect()
}
