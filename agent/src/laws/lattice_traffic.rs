//! Traffic rules for laws that fly the lattice (`docs/benchmarks.md` §4, "Apart"): every UAV
//! ends every tick on a cell centre, or on a parking slot of a base, and no two end a tick on
//! one cell centre or slot, so no two are ever closer at a tick than a slot spacing.
//!
//! Why rules and not a push: a lattice tick is 1 s and a UAV moves up to a diagonal cell
//! (14.1 m) in it, so a velocity-based push (`sweep`'s in continuous worlds) sees each
//! approach only after it happened. A king's move onto a cell centre is decided whole, and a
//! UAV can tell from what it hears (every UAV's position) which cells the others may take:
//! - **Free.** A UAV moves onto a cell only if no UAV is over it now (dead ones included:
//!   their airframes stay where the failsafe holds them).
//! - **Right of way.** Of the live UAVs one king's move from that cell, one may move onto it:
//!   they take turns tick by tick in id order (a fixed order would let a UAV idling beside a
//!   cell keep a higher id off it for good); a UAV parked in a base cell yields to every
//!   other, and among parked ones the one nearest the cell goes first. Every UAV computes this
//!   alike from the same positions, so at most one moves onto a cell.
//! - **No crossing.** Of two UAVs on the two diagonals of one square, only the one whose turn
//!   it is flies its diagonal (the other may be flying the crossing one).
//! - **Bases.** A base's cell holds parking slots (a hexagonal pattern inside the refill
//!   radius, `slot_m` apart). Only a UAV that is refilling enters it, from a neighbouring cell,
//!   onto a free slot within one tick's reach; the UAVs next to the base cell take the free
//!   slots in id order. The base cell and its eight neighbours together hold at most as many
//!   UAVs as there are slots (a UAV steps into that block only if, with every lower id one
//!   step off it, it would not be over), so every UAV next to the base cell has a slot to go
//!   to; a UAV that is not refilling moves out of the base's two rings, one ring a tick, so
//!   none idles where UAVs come in.
//!
//! A UAV that may not take the move it wants takes the best one it may, or stays.
//! The rules read positions heard this tick: with radio faults (stale or lost states) the
//! guarantee holds only as far as what was heard is true.

use firefleet_common::{Control, Scenario};

use crate::controller::Observation;
use crate::laws::lattice_view::{MOVES, fly_to};

/// Slot spacing per `[safety] min_separation_m`: the same margin `sweep` keeps in continuous
/// worlds (its clearance).
const SLOT_PER_MIN_SEP: f64 = 2.5;

/// The slots keep inside this share of the refill radius (a slot on its edge could fall out of
/// it by rounding).
const SLOT_REACH: f64 = 0.9;

/// Rings of cells around a base that a UAV which is not refilling keeps clear of.
const CLEAR_RINGS: i32 = 2;

/// A cell (column, row).
pub type Cell = (i32, i32);

fn cheb(a: Cell, b: Cell) -> i32 {
    (a.0 - b.0).abs().max((a.1 - b.1).abs())
}

pub struct Traffic {
    cell_m: f64,
    cols: i32,
    rows: i32,
    reach_m: f64,
    slot_m: f64,
    /// Slot offsets from a base's position, m; the base itself first.
    slots: Vec<[f64; 2]>,
    /// This tick: every UAV's cell, by id.
    cells: Vec<Cell>,
    /// This tick: each base's cell.
    base_cells: Vec<Cell>,
}

impl Traffic {
    pub fn new(sc: &Scenario) -> Self {
        let slot_m = (SLOT_PER_MIN_SEP * sc.safety.min_separation_m).max(1e-3);
        let radius_m = SLOT_REACH * sc.vehicle.suppress_radius_m.min(sc.terrain.cell_m / 2.0);
        Traffic {
            cell_m: sc.terrain.cell_m,
            cols: sc.grid_cols() as i32,
            rows: sc.grid_rows() as i32,
            reach_m: sc.vehicle.max_speed_mps * sc.dt_s,
            slot_m,
            slots: hex_slots(slot_m, radius_m),
            cells: Vec::new(),
            base_cells: Vec::new(),
        }
    }

    /// How many UAVs a base cell holds at once.
    pub fn slots_per_base(&self) -> usize {
        self.slots.len()
    }

    pub fn cell_of(&self, p: [f64; 2]) -> Cell {
        (
            (p[0] / self.cell_m).floor() as i32,
            (p[1] / self.cell_m).floor() as i32,
        )
    }

    pub fn centre_of(&self, c: Cell) -> [f64; 2] {
        [
            (c.0 as f64 + 0.5) * self.cell_m,
            (c.1 as f64 + 0.5) * self.cell_m,
        ]
    }

    /// Takes in where every UAV is this tick.
    pub fn update(&mut self, obs: &Observation) {
        self.cells.clear();
        for v in obs.vehicles {
            let c = self.cell_of(v.pos());
            self.cells.push(c);
        }
        self.base_cells.clear();
        for b in obs.bases {
            let c = self.cell_of([b.x_m, b.y_m]);
            self.base_cells.push(c);
        }
    }

    /// Cell `c` is within `CLEAR_RINGS` of a base cell: a UAV there that is not refilling
    /// moves out.
    pub fn near_base(&self, c: Cell) -> bool {
        self.approach_of(c).is_some()
    }

    /// Cell `c` is a base's cell (where several UAVs park at once).
    pub fn is_base_cell(&self, c: Cell) -> bool {
        self.base_cells.contains(&c)
    }

    /// The base cell whose block (it and its eight neighbours) holds `c`, if any.
    fn block_of(&self, c: Cell) -> Option<Cell> {
        self.base_cells.iter().copied().find(|&b| cheb(b, c) <= 1)
    }

    /// The base cell within `CLEAR_RINGS` of `c`, if any: a UAV there that is not refilling
    /// moves out, so that none idles where UAVs come in to refill.
    fn approach_of(&self, c: Cell) -> Option<Cell> {
        self.base_cells
            .iter()
            .copied()
            .find(|&b| cheb(b, c) <= CLEAR_RINGS)
    }

    /// Of live UAVs `ids` (sorted), the one whose turn it is at `tick`: the turn goes round
    /// them tick by tick, so a UAV that never takes the cell (one idling beside it) keeps no
    /// other off it for more than a few ticks.
    fn turn(ids: &[usize], tick: u64) -> usize {
        ids[(tick % ids.len() as u64) as usize]
    }

    /// Does this UAV have the right of way onto cell `n` this tick? The live UAVs one move
    /// from it take turns ([`Traffic::turn`]), parked ones included (a fixed precedence of
    /// those flying kept a full base cell from ever emptying while UAVs waited around it).
    fn right_of_way(&self, obs: &Observation, n: Cell) -> bool {
        let id = obs.id;
        let near: Vec<usize> = (0..self.cells.len())
            .filter(|&j| (j == id || obs.alive[j]) && cheb(self.cells[j], n) == 1)
            .collect();
        Self::turn(&near, obs.tick) == id
    }

    /// May this UAV move onto `n`, a king's move from its cell, this tick? (Not for a base
    /// cell: [`Traffic::refill_at`] enters those.)
    pub fn may_enter(&self, obs: &Observation, n: Cell) -> bool {
        let id = obs.id;
        let at = self.cells[id];
        if cheb(at, n) != 1 || !(0..self.cols).contains(&n.0) || !(0..self.rows).contains(&n.1) {
            return false;
        }
        if self.is_base_cell(n) || self.cells.contains(&n) {
            return false;
        }
        // (From a slot off its cell's centre a diagonal neighbour may be out of reach.)
        let (p, c) = (obs.me().pos(), self.centre_of(n));
        if (p[0] - c[0]).hypot(p[1] - c[1]) > self.reach_m {
            return false;
        }
        if !self.right_of_way(obs, n) {
            return false;
        }
        if n.0 != at.0 && n.1 != at.1 {
            // Of two UAVs on the two diagonals of one square, the one whose turn it is.
            let sides = [(n.0, at.1), (at.0, n.1)];
            if (0..self.cells.len()).any(|j| {
                j != id
                    && obs.alive[j]
                    && sides.contains(&self.cells[j])
                    && Self::turn(&[id.min(j), id.max(j)], obs.tick) == j
            }) {
                return false;
            }
        }
        // Into a base's block from outside: only with room for every lower id that may step
        // in with it.
        if let Some(b) = self.block_of(n)
            && cheb(b, at) > 1
        {
            let inside = self.cells.iter().filter(|&&c| cheb(b, c) <= 1).count();
            let coming = (0..id)
                .filter(|&j| obs.alive[j] && cheb(b, self.cells[j]) == 2)
                .count();
            if inside + coming + 1 > self.slots.len() {
                return false;
            }
        }
        true
    }

    /// Nothing to do: stay, or near a base, move out of the way.
    pub fn idle(&self, obs: &Observation, dt_s: f64) -> Control {
        match self.approach_of(self.cells[obs.id]) {
            Some(b) => {
                let c = self.centre_of(b);
                // (Far out along the line from the base: outside its rings.)
                let p = obs.me().pos();
                let (dx, dy) = if (p[0] - c[0]).hypot(p[1] - c[1]) < 1e-6 {
                    (1.0, 1.0)
                } else {
                    (p[0] - c[0], p[1] - c[1])
                };
                let away = [p[0] + 10.0 * dx, p[1] + 10.0 * dy];
                self.toward(obs, away, dt_s)
            }
            None => self.stay(obs, dt_s),
        }
    }

    /// Stay on its cell: back onto the centre (or, parked, where it is).
    pub fn stay(&self, obs: &Observation, dt_s: f64) -> Control {
        let at = self.cells[obs.id];
        if self.is_base_cell(at) {
            return fly_to(obs, obs.me().pos(), dt_s);
        }
        fly_to(obs, self.centre_of(at), dt_s)
    }

    /// The move toward `goal_m` for a UAV that is not refilling: of its cell and the king's
    /// moves it may take, the centre nearest the goal (ties: staying, then move order). Near a
    /// base (`CLEAR_RINGS`) it moves out, a ring a tick, by the move nearest the goal.
    pub fn toward(&self, obs: &Observation, goal_m: [f64; 2], dt_s: f64) -> Control {
        let at = self.cells[obs.id];
        let d2 = |c: Cell| {
            let p = self.centre_of(c);
            (p[0] - goal_m[0]).powi(2) + (p[1] - goal_m[1]).powi(2)
        };
        // (Unless the goal is near the base itself: a fire that reached it is fought there.)
        let block = self
            .approach_of(at)
            .filter(|&b| cheb(b, self.cell_of(goal_m)) > CLEAR_RINGS);
        let mut best: Option<(f64, Cell)> = match block {
            Some(_) => None,
            None => Some((d2(at), at)),
        };
        for (dx, dy) in MOVES {
            let n = (at.0 + dx, at.1 + dy);
            if let Some(b) = block
                && cheb(b, n) <= cheb(b, at)
            {
                continue;
            }
            if self.may_enter(obs, n) && best.is_none_or(|(d, _)| d2(n) < d) {
                best = Some((d2(n), n));
            }
        }
        match best {
            Some((_, n)) if n != at => fly_to(obs, self.centre_of(n), dt_s),
            _ => self.stay(obs, dt_s),
        }
    }

    /// The move of a UAV that is refilling at the base at `base_m`: toward its cell by the
    /// moves it may take; next to it, onto the free slot the id order gives it; parked, it
    /// waits.
    pub fn refill_at(&self, obs: &Observation, base_m: [f64; 2], dt_s: f64) -> Control {
        let id = obs.id;
        let at = self.cells[id];
        let b = self.cell_of(base_m);
        match cheb(at, b) {
            0 => fly_to(obs, obs.me().pos(), dt_s),
            1 => match self.slot_for(obs, base_m, b) {
                Some(s) => fly_to(obs, s, dt_s),
                None => self.stay(obs, dt_s),
            },
            _ => self.toward_base(obs, base_m, dt_s),
        }
    }

    /// Toward a base from outside its block: like [`Traffic::toward`], but a UAV already out
    /// of its way stays rather than stepping farther.
    fn toward_base(&self, obs: &Observation, base_m: [f64; 2], dt_s: f64) -> Control {
        let at = self.cells[obs.id];
        let d2 = |c: Cell| {
            let p = self.centre_of(c);
            (p[0] - base_m[0]).powi(2) + (p[1] - base_m[1]).powi(2)
        };
        let mut best = (d2(at), at);
        for (dx, dy) in MOVES {
            let n = (at.0 + dx, at.1 + dy);
            if d2(n) < best.0 && self.may_enter(obs, n) {
                best = (d2(n), n);
            }
        }
        if best.1 == at {
            self.stay(obs, dt_s)
        } else {
            fly_to(obs, self.centre_of(best.1), dt_s)
        }
    }

    /// The slot this UAV, next to base cell `b`, flies onto: the UAVs next to it (all of them,
    /// as any may be coming in) in id order each take the first free slot within a tick's
    /// reach of it.
    fn slot_for(&self, obs: &Observation, base_m: [f64; 2], b: Cell) -> Option<[f64; 2]> {
        let parked: Vec<[f64; 2]> = (0..self.cells.len())
            .filter(|&j| self.cells[j] == b)
            .map(|j| obs.vehicles[j].pos())
            .collect();
        let mut taken: Vec<bool> = self
            .slots
            .iter()
            .map(|s| {
                let p = [base_m[0] + s[0], base_m[1] + s[1]];
                parked
                    .iter()
                    .any(|q| (q[0] - p[0]).hypot(q[1] - p[1]) < self.slot_m / 2.0)
            })
            .collect();
        for j in 0..self.cells.len() {
            if !(j == obs.id || obs.alive[j]) || cheb(self.cells[j], b) != 1 {
                continue;
            }
            let q = obs.vehicles[j].pos();
            let pick = self.slots.iter().enumerate().position(|(k, s)| {
                let p = [base_m[0] + s[0], base_m[1] + s[1]];
                !taken[k] && (q[0] - p[0]).hypot(q[1] - p[1]) <= self.reach_m
            });
            if j == obs.id {
                return pick.map(|k| [base_m[0] + self.slots[k][0], base_m[1] + self.slots[k][1]]);
            }
            if let Some(k) = pick {
                taken[k] = true;
            }
        }
        None
    }
}

/// Slots of a hexagonal pattern `spacing_m` apart within `radius_m` of the origin, nearest
/// first (the origin first; ties counter-clockwise from +x). At least the origin.
fn hex_slots(spacing_m: f64, radius_m: f64) -> Vec<[f64; 2]> {
    let mut out = vec![[0.0, 0.0]];
    if !(spacing_m > 0.0 && radius_m.is_finite() && radius_m >= spacing_m) {
        return out;
    }
    let k = (radius_m / spacing_m).ceil() as i32 + 1;
    let h = spacing_m * 3f64.sqrt() / 2.0;
    let mut more = Vec::new();
    for r in -k..=k {
        for q in -k..=k {
            let p = [spacing_m * (q as f64 + r as f64 / 2.0), h * r as f64];
            let d = p[0].hypot(p[1]);
            if d > 1e-9 && d <= radius_m {
                more.push((d, p[1].atan2(p[0]).rem_euclid(std::f64::consts::TAU), p));
            }
        }
    }
    more.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    out.extend(more.into_iter().map(|m| m.2).take(1024));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::laws::lattice_view::fixture::{self, at_cell};
    use firefleet_common::VehicleState;
    use firefleet_common::scenario::Base;

    fn obs<'a>(
        id: usize,
        vs: &'a [VehicleState],
        alive: &'a [bool],
        ages: &'a [u32],
        bases: &'a [Base],
    ) -> Observation<'a> {
        fixture::obs(id, vs, alive, ages, &[], bases)
    }

    /// Where a command takes UAV `id` in one tick (the dead-beat double integrator).
    fn lands(vs: &[VehicleState], id: usize, u: Control) -> [f64; 2] {
        let v = &vs[id];
        [v.x_m + v.vx_mps + u.ux_mps2, v.y_m + v.vy_mps + u.uy_mps2]
    }

    #[test]
    fn the_slots_are_apart_and_inside_the_refill_radius() {
        let s = hex_slots(2.5, 4.5);
        assert_eq!(s.len(), 13, "{s:?}");
        for (i, a) in s.iter().enumerate() {
            assert!(a[0].hypot(a[1]) <= 4.5);
            for b in &s[i + 1..] {
                assert!((a[0] - b[0]).hypot(a[1] - b[1]) >= 2.5 - 1e-9);
            }
        }
        assert_eq!(hex_slots(5.0, 4.5), vec![[0.0, 0.0]]);
    }

    /// Three UAVs around one free cell all want it: on every tick exactly one may take it,
    /// and each gets its turn; of two UAVs on the diagonals of a square exactly one crosses.
    #[test]
    fn one_uav_a_tick_takes_a_cell_in_turns_and_diagonals_do_not_cross() {
        let sc = Scenario::preset("lattice-10").unwrap();
        let vs = vec![at_cell(11, 10), at_cell(9, 10), at_cell(10, 11)];
        let (alive, ages) = (vec![true; 3], vec![0; 3]);
        let mut t = Traffic::new(&sc);
        let mut turns = Vec::new();
        for tick in 0..3 {
            let takes: Vec<usize> = (0..3)
                .filter(|&id| {
                    let mut o = obs(id, &vs, &alive, &ages, &[]);
                    o.tick = tick;
                    t.update(&o);
                    t.may_enter(&o, (10, 10))
                })
                .collect();
            assert_eq!(takes.len(), 1, "tick {tick}: {takes:?}");
            turns.push(takes[0]);
        }
        turns.sort_unstable();
        assert_eq!(turns, vec![0, 1, 2]);
        // 0 at (0,0) to (1,1); 1 at (1,0) to (0,1): their paths would cross mid-tick.
        let vs = vec![at_cell(0, 0), at_cell(1, 0)];
        let (alive, ages) = (vec![true; 2], vec![0; 2]);
        for tick in 0..2 {
            let mut o0 = obs(0, &vs, &alive, &ages, &[]);
            o0.tick = tick;
            t.update(&o0);
            let a = t.may_enter(&o0, (1, 1));
            let mut o1 = obs(1, &vs, &alive, &ages, &[]);
            o1.tick = tick;
            t.update(&o1);
            let b = t.may_enter(&o1, (0, 1));
            assert!(a != b, "tick {tick}: exactly one crosses ({a}, {b})");
        }
    }

    /// Eight UAVs around a base cell all come in to refill: each flies onto its own slot,
    /// within reach, and no two land closer than the slot spacing.
    #[test]
    fn uavs_next_to_a_base_park_on_distinct_slots() {
        let mut sc = Scenario::preset("lattice-10-capped").unwrap();
        sc.agents = 8;
        let bases = sc.bases.clone();
        let b = (4, 4);
        let vs: Vec<VehicleState> = MOVES
            .iter()
            .map(|(dx, dy)| at_cell(b.0 + dx, b.1 + dy))
            .collect();
        let (alive, ages) = (vec![true; 8], vec![0; 8]);
        let mut t = Traffic::new(&sc);
        let base_m = [bases[0].x_m, bases[0].y_m];
        let to: Vec<[f64; 2]> = (0..8)
            .map(|id| {
                let o = obs(id, &vs, &alive, &ages, &bases);
                t.update(&o);
                lands(&vs, id, t.refill_at(&o, base_m, 1.0))
            })
            .collect();
        for (i, p) in to.iter().enumerate() {
            assert!(
                (p[0] - base_m[0]).hypot(p[1] - base_m[1]) <= sc.vehicle.suppress_radius_m,
                "UAV {i} at {p:?}"
            );
            let from = vs[i].pos();
            assert!((p[0] - from[0]).hypot(p[1] - from[1]) <= sc.vehicle.max_speed_mps);
            for q in &to[i + 1..] {
                assert!((p[0] - q[0]).hypot(p[1] - q[1]) >= 2.5 - 1e-9, "{to:?}");
            }
        }
    }

    /// The block around a base holds no more UAVs than its slots: a UAV outside it waits
    /// while the block is full, and a full UAV parked in it leaves.
    #[test]
    fn the_block_around_a_base_is_entered_only_with_room() {
        let sc = Scenario::preset("lattice-10-capped").unwrap();
        let bases = sc.bases.clone();
        let t0 = Traffic::new(&sc);
        let n_slots = t0.slots_per_base();
        // Parked: n_slots − 1 UAVs on the slots; one more two rings out (id n_slots − 1)...
        let base_m = [bases[0].x_m, bases[0].y_m];
        let mut vs: Vec<VehicleState> = t0.slots[..n_slots - 1]
            .iter()
            .map(|s| VehicleState {
                x_m: base_m[0] + s[0],
                y_m: base_m[1] + s[1],
                ..VehicleState::default()
            })
            .collect();
        vs.push(at_cell(6, 6));
        // ... and one more, a lower id's worth of room: a second one outside (the last id).
        vs.push(at_cell(6, 4));
        let n = vs.len();
        let (alive, ages) = (vec![true; n], vec![0; n]);
        let mut t = Traffic::new(&sc);
        let mut o = obs(n_slots - 1, &vs, &alive, &ages, &bases);
        // (Its turn at (5, 5), which the parked ones and the last UAV are next to as well.)
        o.tick = (n_slots - 1) as u64;
        t.update(&o);
        assert!(t.may_enter(&o, (5, 5)), "room for one");
        let o = obs(n - 1, &vs, &alive, &ages, &bases);
        t.update(&o);
        assert!(!t.may_enter(&o, (5, 4)), "no room for a second");
        // A parked UAV that is not refilling leaves the base cell: toward (0, 0), the one
        // parked nearest (3, 3) onto it.
        let c = t.centre_of((3, 3));
        let d = |j: usize| (vs[j].x_m - c[0]).hypot(vs[j].y_m - c[1]);
        let j = (0..n_slots - 1)
            .min_by(|&a, &b| d(a).total_cmp(&d(b)))
            .unwrap();
        let mut o = obs(j, &vs, &alive, &ages, &bases);
        // (Its turn among the parked ones, ids 0.. in order, all next to (3, 3).)
        o.tick = j as u64;
        t.update(&o);
        let p = lands(&vs, j, t.toward(&o, [0.0, 0.0], 1.0));
        assert_eq!(t.cell_of(p), (3, 3), "out of the base cell: {p:?}");
    }
}
