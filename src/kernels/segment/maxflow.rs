//! Exact max-flow / min-cut with integer capacities.
//!
//! A [`GraphBuilder`] collects nodes, terminal capacities (`source -> i` and `i -> sink`) and
//! pairs of opposite arcs `i -> j`, `j -> i`; [`GraphBuilder::build`] lays the arcs out
//! contiguously per node (compressed rows), and [`Graph::maxflow`] runs Boykov and
//! Kolmogorov's augmenting-path algorithm ("An experimental comparison of min-cut/max-flow
//! algorithms for energy minimization in vision", TPAMI 2004; the algorithm of their
//! `maxflow-v3` code that PyMaxflow wraps): a search tree grows from each terminal through
//! residual arcs; where the trees touch, flow is pushed along the path; nodes whose tree arc
//! saturated become orphans and look for a new parent in their tree (preferring the shortest
//! path to the terminal, with the time-stamp and distance marks of the paper) or become free.
//! The trees are kept between augmentations, which is what makes the method fast on grids.
//!
//! After [`Graph::maxflow`], [`Graph::in_source_set`] is the source side of a minimum cut: the
//! nodes still reachable from the source in the residual graph (free nodes go with the sink).
//! Capacities are at most [`MAX_CAPACITY`], so no residual overflows `i32`; the flow is `i64`.
//!
//! [`dinic_maxflow`] is a plain Dinic (BFS levels, blocking flows by DFS) on an edge list: the
//! reference the tests check the flow value against.

use std::collections::VecDeque;

use crate::kernels::{KernelError, Stop};

/// Largest capacity of an arc or a terminal link.
pub const MAX_CAPACITY: i32 = 1 << 29;

const NONE: u32 = u32::MAX;
const TERMINAL: u32 = u32::MAX - 1;
const ORPHAN: u32 = u32::MAX - 2;

/// A graph under construction.
#[derive(Debug, Clone, Default)]
pub struct GraphBuilder {
    n: usize,
    /// Residual terminal capacity `source cap - sink cap` per node.
    tr: Vec<i64>,
    /// Flow already through both terminal links of a node.
    flow: i64,
    /// `(i, j, cap i->j, cap j->i)`.
    edges: Vec<(u32, u32, i32, i32)>,
}

impl GraphBuilder {
    /// A graph of `n` nodes, room for `edges` edges.
    pub fn new(n: usize, edges: usize) -> Self {
        Self {
            n,
            tr: vec![0; n],
            flow: 0,
            edges: Vec::with_capacity(edges),
        }
    }

    fn cap(field: &'static str, c: i32) -> Result<(), KernelError> {
        if !(0..=MAX_CAPACITY).contains(&c) {
            return Err(KernelError::invalid(
                field,
                format!("capacity must be in [0, {MAX_CAPACITY}], got {c}"),
            ));
        }
        Ok(())
    }

    /// Adds `source -> i` of `source` and `i -> sink` of `sink` (added to what is there).
    pub fn add_tweights(&mut self, i: usize, source: i32, sink: i32) -> Result<(), KernelError> {
        Self::cap("source", source)?;
        Self::cap("sink", sink)?;
        let t = &mut self.tr[i];
        // Kolmogorov's reduction: the common part flows at once.
        let (s, k) = (i64::from(source), i64::from(sink));
        let (s, k) = if *t > 0 { (s + *t, k) } else { (s, k - *t) };
        self.flow += s.min(k);
        *t = s - k;
        if t.abs() > i64::from(MAX_CAPACITY) {
            return Err(KernelError::invalid(
                "source",
                format!("terminal capacity of node {i} exceeds {MAX_CAPACITY}"),
            ));
        }
        Ok(())
    }

    /// Adds the arcs `i -> j` of `cap` and `j -> i` of `rev`.
    pub fn add_edge(&mut self, i: usize, j: usize, cap: i32, rev: i32) -> Result<(), KernelError> {
        Self::cap("capacity", cap)?;
        Self::cap("capacity", rev)?;
        if i >= self.n || j >= self.n || i == j {
            return Err(KernelError::invalid(
                "edge",
                format!("({i}, {j}) must join two distinct nodes of {}", self.n),
            ));
        }
        self.edges.push((i as u32, j as u32, cap, rev));
        Ok(())
    }

    /// Lays the arcs out per node.
    pub fn build(self) -> Graph {
        let n = self.n;
        let mut first = vec![0u32; n + 1];
        for &(i, j, _, _) in &self.edges {
            first[i as usize + 1] += 1;
            first[j as usize + 1] += 1;
        }
        for k in 0..n {
            first[k + 1] += first[k];
        }
        let mut fill = first.clone();
        let m = first[n] as usize;
        let mut arcs = vec![
            Arc {
                head: 0,
                sister: 0,
                rcap: 0
            };
            m
        ];
        for &(i, j, c, r) in &self.edges {
            let a = fill[i as usize];
            fill[i as usize] += 1;
            let b = fill[j as usize];
            fill[j as usize] += 1;
            arcs[a as usize] = Arc {
                head: j,
                sister: b,
                rcap: c,
            };
            arcs[b as usize] = Arc {
                head: i,
                sister: a,
                rcap: r,
            };
        }
        let nodes = self
            .tr
            .iter()
            .map(|&t| Node {
                parent: NONE,
                tr: t as i32,
                ts: 0,
                dist: 0,
                sink: false,
                active: false,
            })
            .collect();
        Graph {
            first,
            arcs,
            nodes,
            flow: self.flow,
            done: false,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Arc {
    head: u32,
    sister: u32,
    rcap: i32,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    /// Arc to the parent, or `NONE` (free), `TERMINAL`, `ORPHAN`.
    parent: u32,
    /// Residual terminal capacity: > 0 from the source, < 0 to the sink.
    tr: i32,
    /// Time stamp of `dist`.
    ts: u32,
    /// Distance to the terminal (valid at `ts`).
    dist: u32,
    /// In the sink tree.
    sink: bool,
    /// In the active queue (or the node being grown).
    active: bool,
}

/// A graph with its arcs laid out per node (from [`GraphBuilder::build`]).
#[derive(Debug, Clone)]
pub struct Graph {
    first: Vec<u32>,
    arcs: Vec<Arc>,
    nodes: Vec<Node>,
    flow: i64,
    done: bool,
}

impl Graph {
    /// Number of nodes.
    pub fn nodes(&self) -> usize {
        self.nodes.len()
    }

    /// The maximum flow from source to sink (computed once; later calls return it).
    pub fn maxflow(&mut self, stop: Stop<'_>) -> Result<i64, KernelError> {
        if !self.done {
            Bk::new(self).run(stop)?;
            self.done = true;
        }
        Ok(self.flow)
    }

    /// Whether node `i` is on the source side of the minimum cut (after [`Graph::maxflow`]).
    pub fn in_source_set(&self, i: usize) -> bool {
        let n = &self.nodes[i];
        n.parent != NONE && !n.sink
    }
}

/// The state of one run.
struct Bk<'g> {
    g: &'g mut Graph,
    queue: VecDeque<u32>,
    orphans: VecDeque<u32>,
    time: u32,
}

impl<'g> Bk<'g> {
    fn new(g: &'g mut Graph) -> Self {
        Self {
            g,
            queue: VecDeque::new(),
            orphans: VecDeque::new(),
            time: 0,
        }
    }

    #[inline]
    fn set_active(&mut self, i: u32) {
        let n = &mut self.g.nodes[i as usize];
        if !n.active {
            n.active = true;
            self.queue.push_back(i);
        }
    }

    fn next_active(&mut self) -> Option<u32> {
        while let Some(i) = self.queue.pop_front() {
            let n = &mut self.g.nodes[i as usize];
            n.active = false;
            if n.parent != NONE {
                return Some(i);
            }
        }
        None
    }

    fn run(mut self, stop: Stop<'_>) -> Result<(), KernelError> {
        for i in 0..self.g.nodes.len() {
            let n = &mut self.g.nodes[i];
            if n.tr != 0 {
                n.sink = n.tr < 0;
                n.parent = TERMINAL;
                n.ts = 0;
                n.dist = 1;
                self.set_active(i as u32);
            }
        }
        let mut current: Option<u32> = None;
        let mut rounds = 0u32;
        loop {
            rounds = rounds.wrapping_add(1);
            if rounds.is_multiple_of(4096) {
                stop.check()?;
            }
            let i = match current.take() {
                Some(i) if self.g.nodes[i as usize].parent != NONE => {
                    self.g.nodes[i as usize].active = false;
                    i
                }
                Some(i) => {
                    self.g.nodes[i as usize].active = false;
                    match self.next_active() {
                        Some(i) => i,
                        None => break,
                    }
                }
                None => match self.next_active() {
                    Some(i) => i,
                    None => break,
                },
            };
            let middle = self.grow(i);
            self.time += 1;
            if let Some(a) = middle {
                // Keep growing from `i` after the augmentation (it is marked active so the
                // orphan step does not queue it twice).
                self.g.nodes[i as usize].active = true;
                current = Some(i);
                self.augment(a);
                while let Some(o) = self.orphans.pop_front() {
                    if self.g.nodes[o as usize].sink {
                        self.adopt_sink(o);
                    } else {
                        self.adopt_source(o);
                    }
                }
            }
        }
        Ok(())
    }

    /// Grows the tree of `i` through its residual arcs; returns the arc from the source tree
    /// to the sink tree where the trees meet.
    fn grow(&mut self, i: u32) -> Option<u32> {
        let g = &mut *self.g;
        let ni = g.nodes[i as usize];
        let (lo, hi) = (g.first[i as usize], g.first[i as usize + 1]);
        for a in lo..hi {
            let arc = g.arcs[a as usize];
            let residual = if ni.sink {
                g.arcs[arc.sister as usize].rcap
            } else {
                arc.rcap
            };
            if residual == 0 {
                continue;
            }
            let j = arc.head as usize;
            let nj = &mut g.nodes[j];
            if nj.parent == NONE {
                nj.sink = ni.sink;
                nj.parent = arc.sister;
                nj.ts = ni.ts;
                nj.dist = ni.dist + 1;
                if !nj.active {
                    nj.active = true;
                    self.queue.push_back(j as u32);
                }
            } else if nj.sink != ni.sink {
                return Some(if ni.sink { arc.sister } else { a });
            } else if nj.ts <= ni.ts && nj.dist > ni.dist {
                // `i` is a closer parent of `j`.
                nj.parent = arc.sister;
                nj.ts = ni.ts;
                nj.dist = ni.dist + 1;
            }
        }
        None
    }

    fn augment(&mut self, middle: u32) {
        let g = &mut *self.g;
        let m = g.arcs[middle as usize];
        let mut b = m.rcap;
        // Source side: from the tail of `middle` up to the source.
        let tail = g.arcs[m.sister as usize].head;
        let mut i = tail;
        loop {
            let a = g.nodes[i as usize].parent;
            if a == TERMINAL {
                break;
            }
            let arc = g.arcs[a as usize];
            b = b.min(g.arcs[arc.sister as usize].rcap);
            i = arc.head;
        }
        b = b.min(g.nodes[i as usize].tr);
        // Sink side.
        let mut i = m.head;
        loop {
            let a = g.nodes[i as usize].parent;
            if a == TERMINAL {
                break;
            }
            let arc = g.arcs[a as usize];
            b = b.min(arc.rcap);
            i = arc.head;
        }
        b = b.min(-g.nodes[i as usize].tr);
        // Push `b`.
        g.arcs[m.sister as usize].rcap += b;
        g.arcs[middle as usize].rcap -= b;
        let mut i = tail;
        loop {
            let a = g.nodes[i as usize].parent;
            if a == TERMINAL {
                break;
            }
            let arc = g.arcs[a as usize];
            g.arcs[a as usize].rcap += b;
            g.arcs[arc.sister as usize].rcap -= b;
            if g.arcs[arc.sister as usize].rcap == 0 {
                g.nodes[i as usize].parent = ORPHAN;
                self.orphans.push_front(i);
            }
            i = arc.head;
        }
        g.nodes[i as usize].tr -= b;
        if g.nodes[i as usize].tr == 0 {
            g.nodes[i as usize].parent = ORPHAN;
            self.orphans.push_front(i);
        }
        let mut i = m.head;
        loop {
            let a = g.nodes[i as usize].parent;
            if a == TERMINAL {
                break;
            }
            let arc = g.arcs[a as usize];
            g.arcs[arc.sister as usize].rcap += b;
            g.arcs[a as usize].rcap -= b;
            if g.arcs[a as usize].rcap == 0 {
                g.nodes[i as usize].parent = ORPHAN;
                self.orphans.push_front(i);
            }
            i = arc.head;
        }
        g.nodes[i as usize].tr += b;
        if g.nodes[i as usize].tr == 0 {
            g.nodes[i as usize].parent = ORPHAN;
            self.orphans.push_front(i);
        }
        g.flow += i64::from(b);
    }

    /// The distance from `j` to its tree's terminal through parents, or `None` when the path
    /// ends at an orphan; marks the nodes on the path with the current time.
    fn origin(&mut self, j0: u32) -> Option<u32> {
        let g = &mut *self.g;
        let time = self.time;
        let mut j = j0;
        let mut d = 0u32;
        loop {
            let nj = g.nodes[j as usize];
            if nj.ts == time {
                d += nj.dist;
                break;
            }
            d += 1;
            match nj.parent {
                TERMINAL => {
                    g.nodes[j as usize].ts = time;
                    g.nodes[j as usize].dist = 1;
                    break;
                }
                ORPHAN | NONE => return None,
                a => j = g.arcs[a as usize].head,
            }
        }
        // Mark the path.
        let mut j = j0;
        let mut dd = d;
        while g.nodes[j as usize].ts != time {
            let nj = &mut g.nodes[j as usize];
            nj.ts = time;
            nj.dist = dd;
            dd -= 1;
            j = g.arcs[nj.parent as usize].head;
        }
        Some(d)
    }

    fn adopt_source(&mut self, i: u32) {
        self.adopt(i, false);
    }

    fn adopt_sink(&mut self, i: u32) {
        self.adopt(i, true);
    }

    /// Looks for a new parent of orphan `i` in its tree, or frees it.
    fn adopt(&mut self, i: u32, sink: bool) {
        let (lo, hi) = (self.g.first[i as usize], self.g.first[i as usize + 1]);
        let mut best: Option<(u32, u32)> = None;
        for a0 in lo..hi {
            let arc = self.g.arcs[a0 as usize];
            // Residual towards `i` (source tree) or from `i` (sink tree).
            let residual = if sink {
                arc.rcap
            } else {
                self.g.arcs[arc.sister as usize].rcap
            };
            if residual == 0 {
                continue;
            }
            let nj = self.g.nodes[arc.head as usize];
            if nj.sink != sink || nj.parent == NONE {
                continue;
            }
            if let Some(d) = self.origin(arc.head)
                && best.is_none_or(|(_, bd)| d < bd)
            {
                best = Some((a0, d));
            }
        }
        let g = &mut *self.g;
        if let Some((a0, d)) = best {
            let ni = &mut g.nodes[i as usize];
            ni.parent = a0;
            ni.ts = self.time;
            ni.dist = d + 1;
            return;
        }
        g.nodes[i as usize].parent = NONE;
        for a0 in lo..hi {
            let arc = g.arcs[a0 as usize];
            let j = arc.head;
            let nj = g.nodes[j as usize];
            if nj.sink != sink || nj.parent == NONE {
                continue;
            }
            let residual = if sink {
                arc.rcap
            } else {
                g.arcs[arc.sister as usize].rcap
            };
            if residual != 0 && !nj.active {
                g.nodes[j as usize].active = true;
                self.queue.push_back(j);
            }
            if nj.parent != TERMINAL && nj.parent != ORPHAN && g.arcs[nj.parent as usize].head == i
            {
                g.nodes[j as usize].parent = ORPHAN;
                self.orphans.push_back(j);
            }
        }
    }
}

/// Max-flow value by Dinic's algorithm on `n` nodes plus source `n` and sink `n + 1`: `tweights`
/// are `(node, source cap, sink cap)`, `edges` are `(i, j, cap i->j, cap j->i)`. The reference
/// of the tests.
pub fn dinic_maxflow(
    n: usize,
    tweights: &[(usize, i64, i64)],
    edges: &[(usize, usize, i64, i64)],
) -> i64 {
    let (s, t) = (n, n + 1);
    let mut adj: Vec<Vec<usize>> = vec![Vec::new(); n + 2];
    let mut to = Vec::new();
    let mut cap: Vec<i64> = Vec::new();
    let mut add = |a: usize, b: usize, c: i64, r: i64, adj: &mut Vec<Vec<usize>>| {
        adj[a].push(to.len());
        to.push(b);
        cap.push(c);
        adj[b].push(to.len());
        to.push(a);
        cap.push(r);
    };
    for &(i, cs, ct) in tweights {
        add(s, i, cs, 0, &mut adj);
        add(i, t, ct, 0, &mut adj);
    }
    for &(i, j, c, r) in edges {
        add(i, j, c, r, &mut adj);
    }
    let mut flow = 0;
    loop {
        let mut level = vec![usize::MAX; n + 2];
        level[s] = 0;
        let mut q = VecDeque::from([s]);
        while let Some(u) = q.pop_front() {
            for &e in &adj[u] {
                if cap[e] > 0 && level[to[e]] == usize::MAX {
                    level[to[e]] = level[u] + 1;
                    q.push_back(to[e]);
                }
            }
        }
        if level[t] == usize::MAX {
            return flow;
        }
        let mut it = vec![0usize; n + 2];
        #[allow(clippy::too_many_arguments)] // a reference: plain recursion over plain slices
        fn dfs(
            u: usize,
            t: usize,
            f: i64,
            adj: &[Vec<usize>],
            to: &[usize],
            cap: &mut [i64],
            level: &[usize],
            it: &mut [usize],
        ) -> i64 {
            if u == t {
                return f;
            }
            while it[u] < adj[u].len() {
                let e = adj[u][it[u]];
                let v = to[e];
                if cap[e] > 0 && level[v] == level[u] + 1 {
                    let d = dfs(v, t, f.min(cap[e]), adj, to, cap, level, it);
                    if d > 0 {
                        cap[e] -= d;
                        cap[e ^ 1] += d;
                        return d;
                    }
                }
                it[u] += 1;
            }
            0
        }
        loop {
            let f = dfs(s, t, i64::MAX, &adj, &to, &mut cap, &level, &mut it);
            if f == 0 {
                break;
            }
            flow += f;
        }
    }
}
