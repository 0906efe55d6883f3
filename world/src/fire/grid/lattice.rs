//! The stochastic lattice forest (Haksar & Schwager, IROS 2018; `docs/benchmarks.md` §1) as a
//! mode of [`FireGrid`]: the same cells, burning list, counters, changes and checkpoints, so
//! every consumer of the grid (the broadcast, the laws, the replay, the plots) reads it
//! unchanged; only how the fire moves differs.
//!
//! One fire step, in their order (their `FireSimulator.step`, 2018):
//! 1. **Spread.** For each cell burning at the step's start, in burning-list order, each of
//!    its 4-neighbours (x−1, x+1, y−1, y+1) that is healthy and not yet looked at this step
//!    ignites with `1 − (1 − α)^k`, k its burning 4-neighbours: one draw per healthy cell.
//!    Nothing is written yet, so every probability sees the step's starting state.
//! 2. **Burn-out.** Each cell burning at the step's start keeps burning with β, or β − Δβ if
//!    a UAV treated it since the last step (treatments do not add up): one draw per cell.
//! 3. The cells of step 1 start burning. The treatments are forgotten.
//!
//! The draws come from one SplitMix64 stream forked from the run's seed, in this order, so a
//! seed gives one fire whatever the transport, and a checkpoint carries the stream's state.

use std::collections::BTreeSet;

use firefleet_common::CellIndex;
use firefleet_common::rng::SplitMix64;

use super::{CellState, FireGrid};

/// 4-neighbour offsets in their order: (x−1), (x+1), (y−1), (y+1).
const NEIGHBOURS_4: [(i32, i32); 4] = [(-1, 0), (1, 0), (0, -1), (0, 1)];

/// The lattice's rules and the state between its steps.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Lattice {
    /// Ignition chance per burning 4-neighbour and fire step.
    pub alpha: f64,
    /// Chance a burning cell keeps burning for one fire step.
    pub beta: f64,
    /// What a treatment takes off `beta` for the next fire step.
    pub delta_beta: f64,
    /// Fire time between two steps, s.
    pub step_s: f64,
    /// The SplitMix64 state of the fire's stream.
    rng_state: u64,
    /// Fire steps taken so far.
    steps: u64,
    /// Burning cells treated since the last step (cell indices).
    treated: BTreeSet<u32>,
    /// Step stamp of each cell looked at by step 1 (derived scratch, rebuilt on use).
    #[serde(skip)]
    looked: Vec<u64>,
}

impl Lattice {
    pub fn new(alpha: f64, beta: f64, delta_beta: f64, step_s: f64, rng: SplitMix64) -> Self {
        assert!((0.0..=1.0).contains(&alpha) && (0.0..=1.0).contains(&beta));
        assert!((0.0..=beta).contains(&delta_beta));
        assert!(step_s > 0.0 && step_s.is_finite());
        Lattice {
            alpha,
            beta,
            delta_beta,
            step_s,
            rng_state: rng.state(),
            steps: 0,
            treated: BTreeSet::new(),
            looked: Vec::new(),
        }
    }

    /// Fire steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Cells treated since the last step.
    pub fn treated_count(&self) -> usize {
        self.treated.len()
    }
}

impl FireGrid {
    /// Turns this grid into the lattice model (call before the first ignition): its Huygens
    /// neighbours, residence time and rates are not used from then on.
    pub fn with_lattice(mut self, lattice: Lattice) -> Self {
        assert_eq!(self.affected, 0, "the model is set before the fire starts");
        self.lattice = Some(Box::new(lattice));
        self
    }

    /// The lattice's rules and state, if this grid is one.
    pub fn lattice(&self) -> Option<&Lattice> {
        self.lattice.as_deref()
    }

    /// A UAV that flew from `from_m` to `to_m` in a tick treats the burning cells at both
    /// ends (theirs treated the cell a UAV left and the one it reached, each agent step), at
    /// most `max_cells`, the one it left first; returns how many. A treatment costs a cell of
    /// suppressant each time, as their water did, even on a cell already treated this step.
    /// Not a lattice: 0.
    pub fn treat_path(&mut self, from_m: [f64; 2], to_m: [f64; 2], max_cells: usize) -> usize {
        if self.lattice.is_none() {
            return 0;
        }
        let a = self.cell_at(from_m[0], from_m[1]);
        let b = self.cell_at(to_m[0], to_m[1]).filter(|b| Some(*b) != a);
        let mut n = 0;
        for idx in [a, b].into_iter().flatten() {
            if n < max_cells && self.state[idx as usize] == CellState::Burning {
                self.lattice.as_mut().expect("checked").treated.insert(idx);
                n += 1;
            }
        }
        n
    }

    /// [`FireGrid::treat_path`] of a UAV that stayed over `pos_m` (the tests' shorthand).
    #[cfg(test)]
    pub fn treat_at(&mut self, pos_m: [f64; 2], max_cells: usize) -> usize {
        self.treat_path(pos_m, pos_m, max_cells)
    }

    /// Lattice: runs every fire step due by fire time `t_s` (step k at k·step_s), lighting
    /// the ignition points due before each.
    pub(super) fn advance_lattice(&mut self, t_s: f64) {
        let step_s = self.lattice.as_ref().expect("a lattice").step_s;
        loop {
            let steps = self.lattice.as_ref().expect("a lattice").steps;
            let next_s = (steps + 1) as f64 * step_s;
            // A step due at t_s up to rounding (t_s is a tick count times dt_s).
            if next_s > t_s + 1e-9 * step_s.max(1.0) {
                break;
            }
            while let Some(ev) = self.pending.peek().copied() {
                if ev.time_s > next_s {
                    break;
                }
                self.pending.pop();
                if self.state[ev.target as usize] == CellState::Unburnt {
                    self.ignite(ev.target, ev.time_s);
                }
            }
            self.lattice_step(next_s);
        }
        self.time_s = t_s;
    }

    /// One fire step at fire time `t_s` (the module's rules 1–3).
    fn lattice_step(&mut self, t_s: f64) {
        let cells = self.cols * self.rows;
        let l = self.lattice.as_mut().expect("a lattice");
        l.steps += 1;
        let stamp = l.steps;
        let (alpha, beta, delta_beta) = (l.alpha, l.beta, l.delta_beta);
        let mut rng = SplitMix64::from_state(l.rng_state);
        let treated = std::mem::take(&mut l.treated);
        let mut looked = std::mem::take(&mut l.looked);
        if looked.len() != cells {
            looked = vec![0; cells];
        }
        let (cols, rows) = (self.cols as i32, self.rows as i32);
        let at = |x: i32, y: i32| {
            (x >= 0 && y >= 0 && x < cols && y < rows).then(|| (y * cols + x) as usize)
        };
        let start: Vec<CellIndex> = self.burning.clone();
        let mut ignite: Vec<u32> = Vec::new();
        for c in &start {
            for (dx, dy) in NEIGHBOURS_4 {
                let Some(n) = at(c.ix as i32 + dx, c.iy as i32 + dy) else {
                    continue;
                };
                if self.state[n] != CellState::Unburnt || looked[n] == stamp {
                    continue;
                }
                looked[n] = stamp;
                let (nx, ny) = ((n % self.cols) as i32, (n / self.cols) as i32);
                let k = NEIGHBOURS_4
                    .iter()
                    .filter_map(|(ex, ey)| at(nx + ex, ny + ey))
                    .filter(|&m| self.state[m] == CellState::Burning)
                    .count() as i32;
                let p = 1.0 - (1.0 - alpha).powi(k);
                // Theirs: `rand() <= prob`.
                if rng.next_f64() <= p {
                    ignite.push(n as u32);
                }
            }
        }
        let mut out: Vec<u32> = Vec::new();
        for c in &start {
            let idx = c.iy * self.cols as u32 + c.ix;
            let delta = if treated.contains(&idx) {
                delta_beta
            } else {
                0.0
            };
            // Theirs: burns out when `rand() > beta − delta`.
            if rng.next_f64() > beta - delta {
                out.push(idx);
            }
        }
        for idx in out {
            self.state[idx as usize] = CellState::Burnt;
            self.burnt += 1;
            self.remove_burning(idx);
        }
        // `ignite` sees the lattice and schedules nothing.
        for idx in ignite {
            self.ignite(idx, t_s);
        }
        let l = self.lattice.as_mut().expect("a lattice");
        l.looked = looked;
        l.rng_state = rng.state();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fire::SpreadRates;

    fn lattice_grid(n: usize, alpha: f64, beta: f64, seed: u64) -> FireGrid {
        let rates = SpreadRates::new(1.0, 0.0, 0.0);
        FireGrid::new(n, n, 1.0, rates, 1.0, 1).with_lattice(Lattice::new(
            alpha,
            beta,
            0.5 * beta,
            1.0,
            SplitMix64::new(seed),
        ))
    }

    #[test]
    fn alpha_one_spreads_one_ring_a_step_and_beta_one_never_burns_out() {
        let mut g = lattice_grid(21, 1.0, 1.0, 3);
        g.ignite_at(10.5, 10.5, 0.0);
        for k in 1..=5u32 {
            g.advance_to(k as f64);
            // The 4-neighbour ball of radius k: 2k² + 2k + 1 cells, all burning.
            let want = (2 * k * k + 2 * k + 1) as usize;
            assert_eq!((g.affected_count(), g.burning_count()), (want, want), "{k}");
        }
        assert_eq!(g.lattice().unwrap().steps(), 5);
        // The Huygens queues stay empty: the lattice's steps alone move the fire.
        assert_eq!(g.pending_count(), 0);
    }

    #[test]
    fn beta_zero_burns_out_in_one_step_and_the_fire_stops_at_the_edges() {
        let mut g = lattice_grid(5, 1.0, 0.0, 3);
        g.ignite_at(0.5, 0.5, 0.0);
        g.advance_to(1.0);
        // The corner burnt out, its two neighbours caught.
        assert_eq!(g.state(0, 0), CellState::Burnt);
        assert_eq!(g.burning_count(), 2);
        g.advance_to(100.0);
        assert!(g.is_out());
        assert_eq!(g.affected_count(), 25);
        assert_eq!(g.burnt_count(), 25);
    }

    #[test]
    fn a_step_waits_for_its_time_and_several_due_steps_all_run() {
        let mut g = lattice_grid(21, 1.0, 1.0, 3);
        g.ignite_at(10.5, 10.5, 0.0);
        g.advance_to(0.999);
        assert_eq!(g.affected_count(), 1);
        g.advance_to(3.0);
        assert_eq!(g.lattice().unwrap().steps(), 3);
        assert_eq!(g.affected_count(), 25);
    }

    #[test]
    fn treatment_lowers_persistence_for_one_step_only() {
        // β = 1 keeps untreated cells burning; β − Δβ = 0.5 lets a treated one burn out.
        let mut burnt_treated = 0;
        let mut burnt_untreated = 0;
        for seed in 0..400 {
            let mut g = lattice_grid(3, 0.0, 1.0, seed);
            g.ignite_at(0.5, 0.5, 0.0);
            g.ignite_at(2.5, 2.5, 0.0);
            assert_eq!(g.treat_at([0.5, 0.5], 1), 1);
            // Treating twice costs twice but counts once.
            assert_eq!(g.treat_at([0.2, 0.7], 1), 1);
            assert_eq!(g.treat_at([1.5, 1.5], 1), 0, "nothing burns there");
            assert_eq!(g.treat_at([0.5, 0.5], 0), 0, "an empty tank treats nothing");
            // A path treats both ends, once each, within the limit.
            assert_eq!(g.treat_path([0.5, 0.5], [2.5, 2.5], 1), 1);
            assert_eq!(g.treat_path([0.5, 0.5], [0.6, 0.9], 5), 1);
            g.advance_to(1.0);
            burnt_treated += (g.state(0, 0) == CellState::Burnt) as u32;
            burnt_untreated += (g.state(2, 2) == CellState::Burnt) as u32;
            assert_eq!(g.lattice().unwrap().treated_count(), 0);
            if g.state(0, 0) == CellState::Burning {
                // Untreated now: it never burns out again.
                g.advance_to(20.0);
                assert_eq!(g.state(0, 0), CellState::Burning);
            }
        }
        assert_eq!(burnt_untreated, 0);
        // Binomial(400, 0.5): 200 ± 10; 4.5 sigma either way.
        assert!((155..=245).contains(&burnt_treated), "{burnt_treated}");
    }

    #[test]
    fn the_ignition_chance_grows_with_burning_neighbours() {
        // A healthy centre between k burning neighbours catches with 1 − (1 − α)^k.
        let alpha = 0.3;
        for k in 1..=4usize {
            let mut caught = 0u32;
            let trials = 4000;
            for seed in 0..trials {
                let mut g = lattice_grid(3, alpha, 1.0, seed as u64 + 1000 * k as u64);
                for (x, y) in [(0.5, 1.5), (2.5, 1.5), (1.5, 0.5), (1.5, 2.5)]
                    .iter()
                    .take(k)
                {
                    g.ignite_at(*x, *y, 0.0);
                }
                g.advance_to(1.0);
                caught += (g.state(1, 1) == CellState::Burning) as u32;
            }
            let p = 1.0 - (1.0f64 - alpha).powi(k as i32);
            let mean = trials as f64 * p;
            let sd = (trials as f64 * p * (1.0 - p)).sqrt();
            assert!(
                (caught as f64 - mean).abs() < 4.5 * sd,
                "k = {k}: {caught} of {trials}, expected {mean:.0} ± {sd:.0}"
            );
        }
    }

    #[test]
    fn same_seed_same_fire_and_a_checkpoint_continues_it() {
        let run = |seed: u64, restore_at: Option<f64>| {
            let mut g = lattice_grid(30, 0.2763, (-0.1f64).exp(), seed);
            g.ignite_at(15.5, 15.5, 0.0);
            let mut t = 0.0;
            while t < 60.0 {
                t += 1.0;
                g.treat_at([15.5, 15.5], 1);
                g.advance_to(t);
                if restore_at == Some(t) {
                    // Through the checkpoint's own serialisation.
                    let bytes = postcard::to_allocvec(&g).unwrap();
                    g = postcard::from_bytes(&bytes).unwrap();
                }
            }
            (g.affected_count(), g.burning_count(), g.burning().to_vec())
        };
        assert_eq!(run(5, None), run(5, None));
        assert_eq!(run(5, None), run(5, Some(17.0)));
        assert_ne!(run(5, None), run(6, None));
    }
}
