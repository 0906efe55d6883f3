//! The far field of the suppress task's potential: burning cells far from a UAV summed as
//! groups, Barnes–Hut style (`docs/design.md` §3, "The far field").
//!
//! The suppress law sums, for every burning cell at p, the pull `f'(r)·(p − q)/r` of
//! `f(r) = b(ln r + d/r)` on the UAV at q; the world sums `f` itself for Ψ's U. Both cost
//! N·M per tick for N UAVs and M burning cells. A [`CellTree`] — a quadtree over the cells,
//! leaves of 8×8 cells, each node holding the complex moments `M_m = Σ δ^m` (m = 0..=8) of
//! its cells' offsets δ from the node's centre — makes a UAV's sum cost the cells near it
//! plus O(log M) groups:
//!
//! * The `ln r` part is the real part of a complex logarithm: with z = p − q as a complex
//!   number, its pull is `b/conj(z)`, and over a group around centre Z,
//!   `Σ 1/(Z + δ) = Σ_m (−1)^m M_m / Z^(m+1)` (and `Σ ln|Z + δ|` likewise), truncated after
//!   m = 8. Within the opening criterion (node side s ≤ θ·distance) |δ/Z| ≤ 0.28 at θ = 0.5,
//!   so a group's relative error is below 0.28⁹ ≈ 10⁻⁵: enough where the pulls of a ring
//!   around the UAV cancel to a thousandth of their sum and only that thousandth steers.
//! * The `d/r` part is not harmonic: `z/|z|³ = z^(−1/2)·conj(z)^(−3/2)` is expanded in δ/Z
//!   and its conjugate to third order, with the mixed moments `Σ|δ|²` and `Σ δ²·conj(δ)`.
//! * Every cell within `near_m` of the UAV, and every group the criterion opens, is summed
//!   cell by cell with the exact formula.
//!
//! The tree is a pure function of the cell list (its order included), so every process that
//! builds it from the same broadcast gets bit-identical sums.

use crate::potential::{R_MIN_M, ln_plus_inverse};
use crate::state::CellIndex;

/// Leaf side in cells.
pub const LEAF_CELLS: u32 = 8;
const NONE: u32 = u32::MAX;
/// Moments kept per node: M_0 ..= M_ORDER.
const ORDER: usize = 8;

/// How a sum over cells is taken.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FarField {
    /// Opening angle: a group of side s at distance r (to its box) is used when s ≤ θ·r;
    /// 0 sums every cell.
    pub theta: f64,
    /// Cells within this distance of the UAV are summed one by one.
    pub near_m: f64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct C(f64, f64);

impl C {
    #[inline]
    fn add(self, o: C) -> C {
        C(self.0 + o.0, self.1 + o.1)
    }
    #[inline]
    fn sub(self, o: C) -> C {
        C(self.0 - o.0, self.1 - o.1)
    }
    #[inline]
    fn mul(self, o: C) -> C {
        C(self.0 * o.0 - self.1 * o.1, self.0 * o.1 + self.1 * o.0)
    }
    #[inline]
    fn scale(self, k: f64) -> C {
        C(self.0 * k, self.1 * k)
    }
    #[inline]
    fn inv(self) -> C {
        let n = self.0 * self.0 + self.1 * self.1;
        C(self.0 / n, -self.1 / n)
    }
}

#[derive(Clone, Debug)]
struct Node {
    /// Box centre, m.
    centre: [f64; 2],
    /// Half the box side, m.
    half: f64,
    count: u32,
    /// M_1 ..= M_ORDER about the box centre (M_0 is `count`).
    m: [C; ORDER],
    /// The mixed moments the `d/r` part needs: `Σ|δ|²` and `Σ δ²·conj(δ)`.
    t11: f64,
    u21: C,
    /// Children (inner node) or `[start, len, NONE, NONE]` into `cells` (leaf).
    kids: [u32; 4],
    leaf: bool,
    /// Grid coordinates of the node at its level (for building).
    key: (u32, u32),
}

/// A quadtree of burning cells with their moments (see the module docs).
#[derive(Clone, Debug, Default)]
pub struct CellTree {
    cell_m: f64,
    nodes: Vec<Node>,
    root: Option<usize>,
    /// Cell centres, m, grouped by leaf (each leaf's cells contiguous, in the input's order).
    cells: Vec<[f64; 2]>,
    len: usize,
}

impl CellTree {
    /// The tree of `cells` (grid cells of side `cell_m`).
    pub fn build(cells: &[CellIndex], cell_m: f64) -> Self {
        let mut t = CellTree {
            cell_m,
            len: cells.len(),
            ..CellTree::default()
        };
        if cells.is_empty() {
            return t;
        }
        let max_side = cells.iter().map(|c| c.ix.max(c.iy)).max().unwrap_or(0) + 1;
        let leaves_per_side = max_side.div_ceil(LEAF_CELLS).max(1);
        let levels = 32 - (leaves_per_side - 1).leading_zeros(); // ceil(log2)
        let lps = 1usize << levels;
        // Leaves: a dense slot map over the leaf grid, then a counting sort of the cells.
        let mut slot_of = vec![NONE; lps * lps];
        let mut cell_slot: Vec<u32> = Vec::with_capacity(cells.len());
        let mut counts: Vec<u32> = Vec::new();
        let mut keys: Vec<(u32, u32)> = Vec::new();
        for c in cells {
            let (lx, ly) = (c.ix / LEAF_CELLS, c.iy / LEAF_CELLS);
            let id = ly as usize * lps + lx as usize;
            let mut s = slot_of[id];
            if s == NONE {
                s = counts.len() as u32;
                slot_of[id] = s;
                counts.push(0);
                keys.push((lx, ly));
            }
            counts[s as usize] += 1;
            cell_slot.push(s);
        }
        let mut start: Vec<u32> = Vec::with_capacity(counts.len());
        let mut acc = 0u32;
        for &n in &counts {
            start.push(acc);
            acc += n;
        }
        let mut fill = start.clone();
        t.cells = vec![[0.0; 2]; cells.len()];
        for (c, &s) in cells.iter().zip(&cell_slot) {
            let k = &mut fill[s as usize];
            t.cells[*k as usize] = c.centre_m(cell_m);
            *k += 1;
        }
        let leaf_half = 0.5 * LEAF_CELLS as f64 * cell_m;
        for (s, &(lx, ly)) in keys.iter().enumerate() {
            let centre = [
                (2 * lx + 1) as f64 * leaf_half,
                (2 * ly + 1) as f64 * leaf_half,
            ];
            let (a, n) = (start[s] as usize, counts[s] as usize);
            let mut m = [C::default(); ORDER];
            let (mut t11, mut u21) = (0.0, C::default());
            for p in &t.cells[a..a + n] {
                let d = C(p[0] - centre[0], p[1] - centre[1]);
                let mut pw = d;
                for mk in m.iter_mut() {
                    *mk = mk.add(pw);
                    pw = pw.mul(d);
                }
                let abs2 = d.0 * d.0 + d.1 * d.1;
                t11 += abs2;
                u21 = u21.add(d.scale(abs2));
            }
            t.nodes.push(Node {
                centre,
                half: leaf_half,
                count: n as u32,
                m,
                t11,
                u21,
                kids: [start[s], n as u32, NONE, NONE],
                leaf: true,
                key: (lx, ly),
            });
        }
        // Upper levels: each parent's moments from its children's, shifted to its centre
        // (binomial: Σ(δ + t)^m = Σ_j C(m, j) t^(m−j) M_j).
        let mut level: Vec<usize> = (0..t.nodes.len()).collect();
        let mut half = leaf_half;
        for lv in 1..=levels {
            half *= 2.0;
            let side = lps >> lv;
            let mut parent_of = vec![NONE; side * side];
            let mut next: Vec<usize> = Vec::new();
            for &k in &level {
                let (cx, cy) = t.nodes[k].key;
                let key = (cx / 2, cy / 2);
                let id = key.1 as usize * side + key.0 as usize;
                let p = if parent_of[id] == NONE {
                    let p = t.nodes.len();
                    parent_of[id] = p as u32;
                    t.nodes.push(Node {
                        centre: [(2 * key.0 + 1) as f64 * half, (2 * key.1 + 1) as f64 * half],
                        half,
                        count: 0,
                        m: [C::default(); ORDER],
                        t11: 0.0,
                        u21: C::default(),
                        kids: [NONE; 4],
                        leaf: false,
                        key,
                    });
                    next.push(p);
                    p
                } else {
                    parent_of[id] as usize
                };
                let child = t.nodes[k].clone();
                let parent = &mut t.nodes[p];
                let sh = C(
                    child.centre[0] - parent.centre[0],
                    child.centre[1] - parent.centre[1],
                );
                let shifted = shift(child.count as f64, &child.m, sh);
                // Σ|δ + t|² and Σ(δ + t)²·conj(δ + t), from the child's moments.
                let (n, m1, m2) = (child.count as f64, child.m[0], child.m[1]);
                let (tc, t2) = (C(sh.0, -sh.1), sh.0 * sh.0 + sh.1 * sh.1);
                let m1c = C(m1.0, -m1.1);
                let t11 = child.t11 + 2.0 * (tc.mul(m1)).0 + n * t2;
                let u21 = child
                    .u21
                    .add(tc.mul(m2))
                    .add(sh.scale(2.0 * child.t11))
                    .add(m1.scale(2.0 * t2))
                    .add(sh.mul(sh).mul(m1c))
                    .add(sh.mul(sh).mul(tc).scale(n));
                parent.t11 += t11;
                parent.u21 = parent.u21.add(u21);
                parent.count += child.count;
                for (pm, s) in parent.m.iter_mut().zip(shifted) {
                    *pm = pm.add(s);
                }
                let q = ((cx & 1) + 2 * (cy & 1)) as usize;
                parent.kids[q] = k as u32;
            }
            level = next;
        }
        debug_assert_eq!(level.len(), 1);
        t.root = level.first().copied();
        t
    }

    /// Cells in the tree.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// `Σ_cells f'(r)·(p − q)/r` with `f(r) = b(ln r + d/r)`: the pull of every cell on a UAV
    /// at `q` (toward the cells beyond d), the far cells in groups.
    pub fn pull(&self, q: [f64; 2], b: f64, d: f64, ff: FarField) -> [f64; 2] {
        let (mut ux, mut uy) = (0.0, 0.0);
        self.walk(q, ff, |node| match node {
            Visit::Cells(cells) => {
                for p in cells {
                    if let Some([px, py]) = cell_pull(*p, q, b, d) {
                        ux += px;
                        uy += py;
                    }
                }
            }
            Visit::Group(n) => {
                let z = C(n.centre[0] - q[0], n.centre[1] - q[1]);
                let inv = z.inv();
                // Σ 1/(Z + δ) = inv·(M0 − inv·(M1 − inv·(M2 − inv·(M3 − inv·M4)))).
                let mut acc = n.m[ORDER - 1];
                for k in (0..ORDER - 1).rev() {
                    acc = n.m[k].sub(inv.mul(acc));
                }
                let s = inv.mul(C(n.count as f64, 0.0).sub(inv.mul(acc)));
                // The ln part pulls with b/conj(z) per cell: b·conj(Σ 1/z).
                ux += b * s.0;
                uy -= b * s.1;
                // The d/r part: −b·d·Σ z/|z|³, z/|z|³ = z^(−1/2)·conj(z)^(−3/2) expanded
                // in δ/Z and conj(δ/Z) to third order.
                let g = n.d_series(z, inv, -0.5, -1.5);
                let r = z.0.hypot(z.1);
                let k = b * d / (r * r * r);
                let v = z.mul(g).scale(k);
                ux -= v.0;
                uy -= v.1;
            }
        });
        [ux, uy]
    }

    /// `Σ_cells f(|p − q|)`, `f(r) = b(ln r + d/r)`: the suppress potential of one UAV at `q`,
    /// the far cells in groups.
    pub fn potential(&self, q: [f64; 2], b: f64, d: f64, ff: FarField) -> f64 {
        let mut u = 0.0;
        self.walk(q, ff, |node| match node {
            Visit::Cells(cells) => {
                for p in cells {
                    let r = (p[0] - q[0]).hypot(p[1] - q[1]);
                    u += ln_plus_inverse(b, d, r.max(R_MIN_M)).0;
                }
            }
            Visit::Group(n) => {
                let z = C(n.centre[0] - q[0], n.centre[1] - q[1]);
                let cnt = n.count as f64;
                // Re[M0·log Z + Σ_{m≥1} (−1)^(m+1) M_m / (m·Z^m)].
                let inv = z.inv();
                let mut pw = inv;
                let mut series = 0.0;
                for (k, mk) in n.m.iter().enumerate() {
                    let m = (k + 1) as f64;
                    let term = mk.mul(pw).scale(1.0 / m);
                    series += if k % 2 == 0 { term.0 } else { -term.0 };
                    pw = pw.mul(inv);
                }
                let r = z.0.hypot(z.1);
                let ln = cnt * r.ln() + series;
                // Σ 1/|z| = |Z|^(−1)·Σ (1 + δ/Z)^(−1/2)·(1 + conj(δ/Z))^(−1/2).
                let inv_abs = n.d_series(z, inv, -0.5, -0.5).0 / r;
                u += b * ln + b * d * inv_abs;
            }
        });
        u
    }

    fn walk(&self, q: [f64; 2], ff: FarField, mut visit: impl FnMut(Visit)) {
        let Some(root) = self.root else {
            return;
        };
        let mut stack: Vec<usize> = Vec::with_capacity(64);
        stack.push(root);
        while let Some(k) = stack.pop() {
            let n = &self.nodes[k];
            let dx = ((q[0] - n.centre[0]).abs() - n.half).max(0.0);
            let dy = ((q[1] - n.centre[1]).abs() - n.half).max(0.0);
            let dist = dx.hypot(dy);
            if ff.theta > 0.0 && dist > 0.0 && dist >= ff.near_m && 2.0 * n.half <= ff.theta * dist
            {
                visit(Visit::Group(n));
            } else if n.leaf {
                let (a, len) = (n.kids[0] as usize, n.kids[1] as usize);
                visit(Visit::Cells(&self.cells[a..a + len]));
            } else {
                for &c in n.kids.iter().rev() {
                    if c != NONE {
                        stack.push(c as usize);
                    }
                }
            }
        }
    }

    /// Side of the cells, m.
    pub fn cell_m(&self) -> f64 {
        self.cell_m
    }
}

impl Node {
    /// `Σ_k (1 + δ_k/Z)^α · (1 + conj(δ_k/Z))^β`, to third order in δ/Z (`inv` = 1/Z).
    fn d_series(&self, _z: C, inv: C, alpha: f64, beta: f64) -> C {
        let bin = |a: f64, k: u32| -> f64 {
            let mut c = 1.0;
            for i in 0..k {
                c *= (a - i as f64) / (i + 1) as f64;
            }
            c
        };
        let (a1, a2, a3) = (bin(alpha, 1), bin(alpha, 2), bin(alpha, 3));
        let (b1, b2, b3) = (bin(beta, 1), bin(beta, 2), bin(beta, 3));
        let w = inv;
        let wc = C(inv.0, -inv.1);
        let conj = |c: C| C(c.0, -c.1);
        let (m1, m2, m3) = (self.m[0], self.m[1], self.m[2]);
        let (w2, wc2) = (w.mul(w), wc.mul(wc));
        let mut acc = C(self.count as f64, 0.0);
        acc = acc.add(m1.mul(w).scale(a1));
        acc = acc.add(conj(m1).mul(wc).scale(b1));
        acc = acc.add(m2.mul(w2).scale(a2));
        acc = acc.add(w.mul(wc).scale(a1 * b1 * self.t11));
        acc = acc.add(conj(m2).mul(wc2).scale(b2));
        acc = acc.add(m3.mul(w2.mul(w)).scale(a3));
        acc = acc.add(self.u21.mul(w2.mul(wc)).scale(a2 * b1));
        acc = acc.add(conj(self.u21).mul(w.mul(wc2)).scale(a1 * b2));
        acc = acc.add(conj(m3).mul(wc2.mul(wc)).scale(b3));
        acc
    }
}

enum Visit<'a> {
    Cells(&'a [[f64; 2]]),
    Group(&'a Node),
}

/// Moments M_1..=M_ORDER (with M_0 = `count`) of offsets δ, re-expressed for offsets δ + t.
fn shift(count: f64, m: &[C; ORDER], t: C) -> [C; ORDER] {
    // all[j] = M_j for j = 0..=ORDER.
    let mut all = [C::default(); ORDER + 1];
    all[0] = C(count, 0.0);
    all[1..].copy_from_slice(m);
    let mut out = [C::default(); ORDER];
    // Pascal's triangle up to ORDER.
    let mut bin = [[0.0f64; ORDER + 1]; ORDER + 1];
    for m in 0..=ORDER {
        bin[m][0] = 1.0;
        for j in 1..=m {
            bin[m][j] = bin[m - 1][j - 1] + if j < m { bin[m - 1][j] } else { 0.0 };
        }
    }
    let mut tp = [C(1.0, 0.0); ORDER + 1];
    for k in 1..=ORDER {
        tp[k] = tp[k - 1].mul(t);
    }
    for (mi, o) in out.iter_mut().enumerate() {
        let m = mi + 1;
        let mut acc = C::default();
        for j in 0..=m {
            acc = acc.add(all[j].mul(tp[m - j]).scale(bin[m][j]));
        }
        *o = acc;
    }
    out
}

/// The exact sums, cell by cell in the slice's order: what [`CellTree`] approximates.
pub fn exact_pull(cells: &[CellIndex], cell_m: f64, q: [f64; 2], b: f64, d: f64) -> [f64; 2] {
    let (mut ux, mut uy) = (0.0, 0.0);
    for c in cells {
        if let Some([px, py]) = cell_pull(c.centre_m(cell_m), q, b, d) {
            ux += px;
            uy += py;
        }
    }
    [ux, uy]
}

/// One cell's pull on a UAV at `q`: `f'(r)·(p − q)/r`, toward the cell beyond d (the
/// gradient of `f(r) = b(ln r + d/r)`, `docs/design.md` §3). `None` exactly over the cell's
/// centre, where the potential is symmetric and has no direction. Every sum over cells (the
/// exact one, the far field's near cells, the paper law's) adds these in its own order, so
/// the three agree bit for bit where they sum the same cells.
#[inline]
pub fn cell_pull(p: [f64; 2], q: [f64; 2], b: f64, d: f64) -> Option<[f64; 2]> {
    let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
    let r = dx.hypot(dy);
    if r == 0.0 {
        return None;
    }
    let (_, df) = ln_plus_inverse(b, d, r.max(R_MIN_M));
    Some([df * dx / r, df * dy / r])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Fire-like cell sets: rings (burning fronts) of several fires, a filled patch, a line.
    fn fires(seed: u64) -> Vec<CellIndex> {
        let mut out = Vec::new();
        let mut s = seed;
        let mut rnd = || {
            s = s
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..5 {
            let (cx, cy) = (100.0 + 800.0 * rnd(), 100.0 + 800.0 * rnd());
            let r0 = 20.0 + 120.0 * rnd();
            let depth = 3.0 + 8.0 * rnd();
            let (x0, x1) = ((cx - r0 - depth) as i64, (cx + r0 + depth) as i64);
            let (y0, y1) = ((cy - r0 - depth) as i64, (cy + r0 + depth) as i64);
            for iy in y0.max(0)..y1.min(1000) {
                for ix in x0.max(0)..x1.min(1000) {
                    let r = (ix as f64 + 0.5 - cx).hypot(iy as f64 + 0.5 - cy);
                    if r >= r0 && r < r0 + depth && rnd() < 0.9 {
                        out.push(CellIndex {
                            ix: ix as u32,
                            iy: iy as u32,
                        });
                    }
                }
            }
        }
        out.sort();
        out.dedup();
        out
    }

    /// At the default setting (θ = 0.5, exact within 20 m) the grouped pull is within 1 % of
    /// the exact one, in magnitude and direction, for UAVs anywhere over five burning fronts
    /// of ~10⁴ cells — inside the rings, on them and far away; and so is the potential.
    #[test]
    fn the_far_field_is_within_one_percent_of_the_exact_sum() {
        let ff = FarField {
            theta: crate::presets::FAR_FIELD_THETA,
            near_m: crate::presets::FAR_FIELD_NEAR_M,
        };
        let (b, d) = (3.0, 0.5);
        let (mut worst_rel, mut worst_angle, mut worst_u) = (0.0f64, 0.0f64, 0.0f64);
        let mut n = 0;
        for seed in 1..=4 {
            let cells = fires(seed);
            assert!(cells.len() > 5000, "{}", cells.len());
            let tree = CellTree::build(&cells, 1.0);
            assert_eq!(tree.len(), cells.len());
            for i in 0..60 {
                let q = [
                    -100.0 + 1200.0 * ((i * 37 % 60) as f64 / 60.0),
                    -100.0 + 1200.0 * ((i * 17 % 60) as f64 / 60.0 + 0.003 * i as f64),
                ];
                let exact = exact_pull(&cells, 1.0, q, b, d);
                let approx = tree.pull(q, b, d, ff);
                let mag = exact[0].hypot(exact[1]);
                let err = (approx[0] - exact[0]).hypot(approx[1] - exact[1]);
                let angle = (exact[0] * approx[1] - exact[1] * approx[0])
                    .atan2(exact[0] * approx[0] + exact[1] * approx[1])
                    .abs();
                let mag_rel = (approx[0].hypot(approx[1]) / mag - 1.0).abs();
                worst_rel = worst_rel.max(err / mag);
                worst_angle = worst_angle.max(angle);
                assert!(
                    mag_rel <= 0.01 && angle <= 0.01,
                    "seed {seed} q {q:?}: |exact| {mag}, magnitude off {mag_rel}, angle {angle} rad"
                );
                let ue: f64 = cells
                    .iter()
                    .map(|c| {
                        let p = c.centre_m(1.0);
                        let r = (p[0] - q[0]).hypot(p[1] - q[1]);
                        ln_plus_inverse(b, d, r.max(R_MIN_M)).0
                    })
                    .sum();
                let ua = tree.potential(q, b, d, ff);
                worst_u = worst_u.max((ua / ue - 1.0).abs());
                n += 1;
            }
        }
        eprintln!(
            "far field at θ = {}, near {} m over {n} positions: worst |Δu|/|u| {worst_rel:.2e}, \
             worst angle {worst_angle:.2e} rad, worst |ΔU|/|U| {worst_u:.2e}",
            ff.theta, ff.near_m
        );
        assert!(worst_rel <= 0.01, "{worst_rel}");
        assert!(worst_u <= 0.01, "{worst_u}");
    }

    /// Inside a burning ring the pulls cancel to a thousandth of their sum; the far field
    /// still holds 1 % of what is left, everywhere but within a metre of the exact centre.
    #[test]
    fn the_far_field_holds_inside_a_ring_where_the_pulls_cancel() {
        let mut cells = Vec::new();
        for iy in 0..400u32 {
            for ix in 0..400u32 {
                let r = (ix as f64 - 250.0).hypot(iy as f64 - 180.0);
                if (80.0..86.0).contains(&r) {
                    cells.push(CellIndex { ix, iy });
                }
            }
        }
        let tree = CellTree::build(&cells, 1.0);
        let ff = FarField {
            theta: crate::presets::FAR_FIELD_THETA,
            near_m: crate::presets::FAR_FIELD_NEAR_M,
        };
        let (mut worst, mut at) = (0.0f64, [0.0; 2]);
        for gy in 0..21 {
            for gx in 0..21 {
                let q = [
                    150.0 + 10.0 * gx as f64 + 0.37,
                    80.0 + 10.0 * gy as f64 + 0.21,
                ];
                if (q[0] - 250.0).hypot(q[1] - 180.0) < 1.0 {
                    continue;
                }
                let e = exact_pull(&cells, 1.0, q, 3.0, 0.5);
                let a = tree.pull(q, 3.0, 0.5, ff);
                let rel = (a[0] - e[0]).hypot(a[1] - e[1]) / e[0].hypot(e[1]);
                if rel > worst {
                    (worst, at) = (rel, q);
                }
            }
        }
        eprintln!(
            "inside and around a ring of {} cells: worst |Δu|/|u| {worst:.2e} at {at:?}",
            cells.len()
        );
        assert!(worst <= 0.01, "{worst} at {at:?}");
    }

    /// θ = 0 sums every cell: the same value as the exact sum up to the order of summation.
    #[test]
    fn theta_zero_is_the_exact_sum_and_an_empty_tree_is_zero() {
        let cells = fires(9);
        let tree = CellTree::build(&cells, 2.0);
        let ff = FarField {
            theta: 0.0,
            near_m: 0.0,
        };
        let q = [333.0, 444.0];
        let (a, e) = (
            tree.pull(q, 3.0, 0.5, ff),
            exact_pull(&cells, 2.0, q, 3.0, 0.5),
        );
        assert!(
            (a[0] - e[0]).abs() <= 1e-9 * e[0].abs().max(1.0),
            "{a:?} {e:?}"
        );
        assert!(
            (a[1] - e[1]).abs() <= 1e-9 * e[1].abs().max(1.0),
            "{a:?} {e:?}"
        );
        let empty = CellTree::build(&[], 1.0);
        assert!(empty.is_empty());
        assert_eq!(empty.pull(q, 3.0, 0.5, ff), [0.0, 0.0]);
        assert_eq!(empty.potential(q, 3.0, 0.5, ff), 0.0);
    }

    /// The same cells in the same order give the same sums, bit for bit (every process that
    /// builds the tree from one broadcast agrees).
    #[test]
    fn the_tree_is_deterministic() {
        let cells = fires(3);
        let ff = FarField {
            theta: 0.5,
            near_m: 20.0,
        };
        let a = CellTree::build(&cells, 1.0).pull([10.0, 20.0], 3.0, 0.5, ff);
        let b = CellTree::build(&cells, 1.0).pull([10.0, 20.0], 3.0, 0.5, ff);
        assert_eq!(a[0].to_bits(), b[0].to_bits());
        assert_eq!(a[1].to_bits(), b[1].to_bits());
    }
}
