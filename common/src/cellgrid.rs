//! The burning cells bucketed by square blocks, so that what one UAV senses within
//! `sensing.range_m` costs the cells near it, not every burning cell
//! (`docs/latency.md` §6).
//!
//! The index only narrows the candidates: the sensing filter still applies its own exact
//! test to each, in the order of the burning list, so a UAV senses the very same cells in the
//! same order with or without it (the agent process, which sees the broadcast once per
//! tick, filters the whole list; the in-process run shares one index over all its agents).

use crate::state::CellIndex;

/// Buckets of blocks of cells over the burning cells' bounding box; each bucket holds the
/// positions (in the burning list) of its cells, ascending.
#[derive(Clone, Debug, Default)]
pub struct CellGrid {
    /// Cells per block side.
    block: u32,
    /// The first block's column and row, in blocks.
    bx0: u32,
    by0: u32,
    cols: u32,
    rows: u32,
    buckets: Vec<Vec<u32>>,
    /// Cells indexed.
    cells: usize,
}

impl CellGrid {
    /// Most buckets: a sensing range small against a large fire would otherwise make the
    /// index bigger than the list it indexes; blocks are made larger instead.
    const MAX_BUCKETS: u64 = 1 << 16;

    /// The index of `cells` for queries within `range_m` (cells of `cell_m`): blocks about
    /// the range's side, so a query reads about nine of them.
    pub fn build(cells: &[CellIndex], range_m: f64, cell_m: f64) -> CellGrid {
        let Some(first) = cells.first() else {
            return CellGrid::default();
        };
        let (mut lo, mut hi) = ((first.ix, first.iy), (first.ix, first.iy));
        for c in cells {
            lo = (lo.0.min(c.ix), lo.1.min(c.iy));
            hi = (hi.0.max(c.ix), hi.1.max(c.iy));
        }
        let mut block = (range_m / cell_m).ceil().clamp(1.0, u32::MAX as f64) as u32;
        let dims = |block: u32| {
            let (bx0, by0) = (lo.0 / block, lo.1 / block);
            (bx0, by0, hi.0 / block - bx0 + 1, hi.1 / block - by0 + 1)
        };
        while {
            let (_, _, c, r) = dims(block);
            c as u64 * r as u64 > Self::MAX_BUCKETS
        } {
            block = block.saturating_mul(2);
        }
        let (bx0, by0, cols, rows) = dims(block);
        let mut buckets = vec![Vec::new(); (cols * rows) as usize];
        for (k, c) in cells.iter().enumerate() {
            let (bx, by) = (c.ix / block - bx0, c.iy / block - by0);
            buckets[(by * cols + bx) as usize].push(k as u32);
        }
        CellGrid {
            block,
            bx0,
            by0,
            cols,
            rows,
            buckets,
            cells: cells.len(),
        }
    }

    /// Into `out` (cleared first): the positions, ascending, of every indexed cell whose
    /// centre may lie within `range_m` of `q` (a superset of those that do: the caller's
    /// exact test decides). Returns false, with `out` empty, when the candidates would be
    /// most of the cells (the range spans the fire): then testing the whole list in order is
    /// cheaper than gathering and sorting them.
    pub fn near(&self, q: [f64; 2], range_m: f64, cell_m: f64, out: &mut Vec<u32>) -> bool {
        out.clear();
        if self.buckets.is_empty() {
            return true;
        }
        if !(q[0].is_finite() && q[1].is_finite()) {
            return false;
        }
        // Cells whose centre is within range lie within one cell of the square around q.
        let span = |v: f64| {
            let lo = ((v - range_m) / cell_m - 1.0).floor();
            let hi = ((v + range_m) / cell_m + 1.0).ceil();
            (lo, hi)
        };
        let block_range = |(lo, hi): (f64, f64), b0: u32, n: u32| -> Option<(u32, u32)> {
            let b = self.block as f64;
            let first = (lo / b).floor() - b0 as f64;
            let last = (hi / b).floor() - b0 as f64;
            if last < 0.0 || first > (n - 1) as f64 {
                return None;
            }
            Some((first.max(0.0) as u32, last.min((n - 1) as f64) as u32))
        };
        let (Some((c0, c1)), Some((r0, r1))) = (
            block_range(span(q[0]), self.bx0, self.cols),
            block_range(span(q[1]), self.by0, self.rows),
        ) else {
            return true;
        };
        let blocks = ((c1 - c0 + 1) * (r1 - r0 + 1)) as usize;
        if 2 * blocks > self.buckets.len() {
            return false;
        }
        for r in r0..=r1 {
            for c in c0..=c1 {
                out.extend_from_slice(&self.buckets[(r * self.cols + c) as usize]);
            }
        }
        if 2 * out.len() > self.cells {
            out.clear();
            return false;
        }
        out.sort_unstable();
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    /// What the exact filter keeps of `cells` around `q`: positions in list order.
    fn exact(cells: &[CellIndex], q: [f64; 2], range_m: f64, cell_m: f64) -> Vec<u32> {
        (0..cells.len() as u32)
            .filter(|&k| {
                let p = cells[k as usize].centre_m(cell_m);
                (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) <= range_m * range_m
            })
            .collect()
    }

    #[test]
    fn the_candidates_hold_every_cell_within_range_in_list_order() {
        let mut rng = SplitMix64::new(3);
        for (range_m, cell_m, spread) in [
            (30.0, 2.0, 400),
            (5.0, 10.0, 60),
            (1e5, 1.0, 50),
            (0.5, 2.0, 3000),
        ] {
            let cells: Vec<CellIndex> = (0..5000)
                .map(|_| CellIndex {
                    ix: 1000 + rng.below(spread) as u32,
                    iy: 7 + rng.below(spread) as u32,
                })
                .collect();
            let g = CellGrid::build(&cells, range_m, cell_m);
            assert!(g.buckets.len() as u64 <= CellGrid::MAX_BUCKETS);
            let mut near = Vec::new();
            for _ in 0..300 {
                let q = [
                    rng.uniform(900.0, 1100.0 + spread as f64) * cell_m,
                    rng.uniform(-100.0, 100.0 + spread as f64) * cell_m,
                ];
                if !g.near(q, range_m, cell_m, &mut near) {
                    // Not narrowed: the whole list is to be tested.
                    assert!(near.is_empty());
                    near = (0..cells.len() as u32).collect();
                }
                assert!(
                    near.windows(2).all(|w| w[0] < w[1]),
                    "ascending, no repeats"
                );
                let kept: Vec<u32> = near
                    .iter()
                    .copied()
                    .filter(|&k| {
                        exact(&cells[k as usize..=k as usize], q, range_m, cell_m).len() == 1
                    })
                    .collect();
                assert_eq!(
                    kept,
                    exact(&cells, q, range_m, cell_m),
                    "q {q:?} range {range_m}"
                );
            }
        }
        let mut near = vec![1];
        assert!(CellGrid::build(&[], 10.0, 1.0).near([0.0, 0.0], 10.0, 1.0, &mut near));
        assert!(near.is_empty());
    }
}
