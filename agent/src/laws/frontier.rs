//! `frontier`: firefleet's law for the lattice forest (`docs/benchmarks.md` §4).
//!
//! On the lattice a treatment lowers a burning cell's chance to keep burning for one fire
//! step only, and only a burning cell with healthy 4-neighbours can spread. So what counts
//! is to treat, in every fire step, as many such *frontier* cells as possible, each once:
//! - **Value.** A frontier cell is worth its number of healthy 4-neighbours.
//! - **Who treats what.** Each UAV owns the frontier cells nearer to it (in king's moves)
//!   than to any other live UAV, ties to the lower id — a Voronoi split every UAV computes
//!   alike from the states it hears.
//! - **Not twice.** A UAV remembers which burning cells a live UAV stood on since the last
//!   fire step (it hears every UAV's position each tick and knows the fire step's period):
//!   those are treated already until the next step.
//! - **Where next.** Of its nine moves (stay included) it takes the one that lands on the
//!   most valuable untreated cell of its own, looking one move further (the best cell next to
//!   it, weighted 0.9), ties by move order. With nothing of its own within two moves it heads
//!   for its nearest untreated frontier cell, or else its nearest frontier cell, or else the
//!   frontier cell where it is least outdone (its distance minus the owner's): by king's
//!   moves while more than two cells away, then by its own cells. Where every owner is more
//!   than two moves nearer, it waits three cells off that cell to take over (near a base it
//!   moves out of the way instead).
//! - **Apart.** Every move is a king's move onto a cell centre under the lattice's traffic
//!   rules (`lattice_traffic.rs`: one UAV a cell, turns for the right of way, no crossing
//!   diagonals); near the fire it moves only onto cells of its own Voronoi split as well. Of
//!   UAVs over one cell anyway (a start or a restore that put them there) the lowest id stays
//!   a tick and the others leave it, each for another free neighbour.
//! - **Tanks.** Empty, it flies to the nearest base and parks on a free slot of it
//!   (`lattice_traffic.rs`) to be refilled.
//!
//! Its memory (what burnt, who treated what) is keyed by tick, so a world restored from a
//! checkpoint is seen as it was.

use firefleet_common::{Control, Scenario};

use crate::controller::{Controller, LawInfo, Observation};
use crate::laws::lattice_traffic::Traffic;
use crate::laws::lattice_view::{BURNING, LatticeView, MOVES, fly_to, nearest_base};

pub const INFO: LawInfo = LawInfo {
    name: "frontier",
    description: "lattice benchmark: treat each fire step's frontier cells (burning, with healthy neighbours) once, split among the UAVs by a Voronoi split",
    recommended: false,
    make: |sc| Box::new(Frontier::new(sc)),
};

/// A UAV with no frontier cell of its own holds its position unless, somewhere, it is at most
/// this many king's moves farther than the cell's owner.
const IDLE_OUTDONE_CELLS: i32 = 2;

/// Weight of the best cell one move beyond the next.
const LOOKAHEAD_WEIGHT: f64 = 0.9;

pub struct Frontier {
    view: LatticeView,
    traffic: Traffic,
    dt_s: f64,
    fire_step_ticks: u64,
    /// (cell, tick) of each burning cell a live UAV stood on in the current fire step.
    treated: Vec<((i32, i32), u64)>,
    /// Scratch: this tick's frontier cells.
    frontier: Vec<(i32, i32)>,
    /// Scratch: the other live UAVs' cells.
    others: Vec<((i32, i32), usize)>,
}

fn cheb(a: (i32, i32), b: (i32, i32)) -> i32 {
    (a.0 - b.0).abs().max((a.1 - b.1).abs())
}

impl Frontier {
    pub fn new(sc: &Scenario) -> Self {
        Frontier {
            view: LatticeView::new(sc),
            traffic: Traffic::new(sc),
            dt_s: sc.dt_s,
            fire_step_ticks: sc.fire_step_ticks(),
            treated: Vec::new(),
            frontier: Vec::new(),
            others: Vec::new(),
        }
    }

    /// Cell `c` is nearer to `me` (id `id`) than to every other live UAV.
    fn mine(&self, c: (i32, i32), me: (i32, i32), id: usize) -> bool {
        let d = cheb(c, me);
        self.others
            .iter()
            .all(|&(o, j)| cheb(c, o) > d || (cheb(c, o) == d && id < j))
    }

    fn is_treated(&self, c: (i32, i32)) -> bool {
        self.treated.iter().any(|(t, _)| *t == c)
    }

    /// What treating `c` now is worth: its healthy neighbours if it burns and no UAV
    /// treated it this fire step, else 0.
    fn value(&self, c: (i32, i32)) -> u32 {
        if self.view.state(c.0, c.1) == BURNING && !self.is_treated(c) {
            self.view.healthy_neighbours(c.0, c.1)
        } else {
            0
        }
    }

    /// The value of landing on `c`: [`Frontier::value`] if the cell is this UAV's, else 0.
    fn gain(&self, c: (i32, i32), me: (i32, i32), id: usize) -> f64 {
        let w = self.value(c);
        if w == 0 || !self.mine(c, me, id) {
            return 0.0;
        }
        w as f64
    }
}

impl Controller for Frontier {
    fn control(&mut self, obs: &Observation) -> Control {
        self.view.update(obs);
        let t = obs.tick;
        // The current fire step's treatments: ticks in (K·⌊t/K⌋, t].
        let window_start = t - t % self.fire_step_ticks;
        self.treated.retain(|(_, k)| *k > window_start && *k <= t);
        if !t.is_multiple_of(self.fire_step_ticks) {
            for (j, v) in obs.vehicles.iter().enumerate() {
                let c = self.view.cell_of(v.pos());
                if obs.alive[j] && self.view.state(c.0, c.1) == BURNING && !self.is_treated(c) {
                    self.treated.push((c, t));
                }
            }
        }
        let me = obs.me();
        self.traffic.update(obs);
        if let Some(tank) = obs.tank
            && tank.left_cells == 0
        {
            return match nearest_base(obs, me.pos()) {
                Some(b) => self.traffic.refill_at(obs, b, self.dt_s),
                None => self.traffic.stay(obs, self.dt_s),
            };
        }
        let at = self.view.cell_of(me.pos());
        self.others.clear();
        for (j, v) in obs.vehicles.iter().enumerate() {
            if j != obs.id && obs.alive[j] {
                self.others.push((self.view.cell_of(v.pos()), j));
            }
        }
        self.frontier.clear();
        for c in obs.burning {
            let p = (c.ix as i32, c.iy as i32);
            if self.view.healthy_neighbours(p.0, p.1) > 0 {
                self.frontier.push(p);
            }
        }
        let nearest = self
            .frontier
            .iter()
            .copied()
            .min_by_key(|&c| ((c.0 - at.0).pow(2) + (c.1 - at.1).pow(2), c));
        if self.traffic.is_base_cell(at)
            || (self.traffic.near_base(at) && nearest.is_none_or(|c| !self.traffic.near_base(c)))
        {
            // Near a base and not refilling: out of its way, toward the nearest frontier cell
            // (a fire that reached the base is fought there). Parked in a base's cell, where
            // others park too, always by the traffic rules.
            let goal = nearest.unwrap_or((self.view.cols / 2, self.view.rows / 2));
            return self
                .traffic
                .toward(obs, self.view.centre_of(goal.0, goal.1), self.dt_s);
        }
        // UAVs over one cell: all but the lowest id (which stays) leave it (every cell around
        // is as near to each of them, so the split gives the others nothing), the k-th lowest
        // to the k-th free neighbour, the most valuable first: each picks another.
        let rank = self
            .others
            .iter()
            .filter(|&&(o, j)| o == at && j < obs.id)
            .count();
        if rank == 0 && self.others.iter().any(|&(o, _)| o == at) {
            // The lowest id keeps the cell for this tick while the others fan out.
            return fly_to(obs, self.view.centre_of(at.0, at.1), self.dt_s);
        }
        if rank > 0 {
            // The ring of 8, else (a crowd) the ring of 16 around it.
            let ring = |r: i32| {
                let mut cells = Vec::new();
                for dy in -r..=r {
                    for dx in -r..=r {
                        if dx.abs().max(dy.abs()) == r {
                            cells.push((at.0 + dx, at.1 + dy));
                        }
                    }
                }
                cells
            };
            let free_in = |cells: Vec<(i32, i32)>| -> Vec<(u32, usize, (i32, i32))> {
                cells
                    .into_iter()
                    .enumerate()
                    .filter(|(_, n)| {
                        (0..self.view.cols).contains(&n.0)
                            && (0..self.view.rows).contains(&n.1)
                            && self.others.iter().all(|(o, _)| o != n)
                    })
                    .map(|(k, n)| (u32::MAX - self.value(n), k, n))
                    .collect()
            };
            let mut free = free_in(
                MOVES
                    .iter()
                    .map(|(dx, dy)| (at.0 + dx, at.1 + dy))
                    .collect(),
            );
            if free.is_empty() {
                free = free_in(ring(2));
            }
            free.sort_unstable();
            if let Some(&(_, _, n)) = free.get((rank - 1) % free.len().max(1)) {
                return fly_to(obs, self.view.centre_of(n.0, n.1), self.dt_s);
            }
        }
        // The best of the nine moves, looking one move further.
        let mut best: Option<(f64, (i32, i32))> = None;
        for step in std::iter::once((0, 0)).chain(MOVES) {
            let n = (at.0 + step.0, at.1 + step.1);
            if step != (0, 0) && !(self.mine(n, at, obs.id) && self.traffic.may_enter(obs, n)) {
                // Only onto cells nearer to it than to any other UAV (ties by id) that the
                // traffic rules let it take: two UAVs never land on one cell, nor on a cell
                // another is over, nor cross.
                continue;
            }
            let now = self.gain(n, at, obs.id);
            let then = MOVES
                .iter()
                .map(|(dx, dy)| (n.0 + dx, n.1 + dy))
                .filter(|&m| m != n)
                .map(|m| self.gain(m, at, obs.id))
                .fold(0.0, f64::max);
            let score = now + LOOKAHEAD_WEIGHT * then;
            if score > 0.0 && best.is_none_or(|(s, _)| score > s) {
                best = Some((score, n));
            }
        }
        if let Some((_, n)) = best {
            return fly_to(obs, self.view.centre_of(n.0, n.1), self.dt_s);
        }
        // Nothing within two moves: toward its nearest untreated frontier cell, else its
        // nearest frontier cell, else the frontier cell where it is least outdone (its
        // distance minus its owner's); straight at full speed while far, by its own cells
        // when near.
        let near = |cells: &mut dyn Iterator<Item = (i32, i32)>| {
            cells.min_by_key(|&c| ((c.0 - at.0).pow(2) + (c.1 - at.1).pow(2), c))
        };
        let f = &self.frontier;
        let outdone = |c: (i32, i32)| {
            let owner = self
                .others
                .iter()
                .map(|(o, _)| cheb(c, *o))
                .min()
                .unwrap_or(0);
            cheb(c, at) - owner
        };
        let target = near(
            &mut f
                .iter()
                .copied()
                .filter(|&c| !self.is_treated(c) && self.mine(c, at, obs.id)),
        )
        .or_else(|| near(&mut f.iter().copied().filter(|&c| self.mine(c, at, obs.id))))
        .or_else(|| {
            f.iter()
                .copied()
                .min_by_key(|&c| (outdone(c), (c.0 - at.0).pow(2) + (c.1 - at.1).pow(2), c))
        });
        let Some(t) = target else {
            return self.traffic.idle(obs, self.dt_s);
        };
        if !self.mine(t, at, obs.id)
            && outdone(t) > IDLE_OUTDONE_CELLS
            && cheb(t, at) <= IDLE_OUTDONE_CELLS + 1
        {
            // Others are much nearer everywhere: wait here, near the fire, to take over (by
            // the traffic rules a crowd is safe; one waiting far off, say at a base, stood in
            // the way of the UAVs coming in to refill).
            return self.traffic.idle(obs, self.dt_s);
        }
        if cheb(t, at) > 2 {
            return self
                .traffic
                .toward(obs, self.view.centre_of(t.0, t.1), self.dt_s);
        }
        let d2 = |c: (i32, i32)| (c.0 - t.0).pow(2) + (c.1 - t.1).pow(2);
        let step = std::iter::once(at)
            .chain(MOVES.iter().map(|(dx, dy)| (at.0 + dx, at.1 + dy)))
            .filter(|&n| n == at || (self.mine(n, at, obs.id) && self.traffic.may_enter(obs, n)))
            .min_by_key(|&n| d2(n))
            .unwrap_or(at);
        fly_to(obs, self.view.centre_of(step.0, step.1), self.dt_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::laws::lattice_view::fixture::{self, at_cell};
    use firefleet_common::{CellIndex, VehicleState};

    fn sc(agents: usize) -> Scenario {
        let mut sc = Scenario::preset("lattice-10").unwrap();
        sc.agents = agents;
        sc
    }

    /// Where the command takes the UAV in one tick (the dead-beat double integrator).
    fn lands(obs: &Observation, u: Control) -> (i32, i32) {
        let me = obs.me();
        let (vx, vy) = (me.vx_mps + u.ux_mps2, me.vy_mps + u.uy_mps2);
        let (x, y) = (me.x_m + vx, me.y_m + vy);
        ((x / 10.0).floor() as i32, (y / 10.0).floor() as i32)
    }

    fn obs<'a>(
        id: usize,
        vs: &'a [VehicleState],
        alive: &'a [bool],
        ages: &'a [u32],
        burning: &'a [CellIndex],
    ) -> Observation<'a> {
        fixture::obs(id, vs, alive, ages, burning, &[])
    }

    fn cells(list: &[(u32, u32)]) -> Vec<CellIndex> {
        list.iter().map(|&(ix, iy)| CellIndex { ix, iy }).collect()
    }

    #[test]
    fn it_steps_onto_the_most_valuable_frontier_cell_next_to_it() {
        // A burning column at x = 20, y 22-25, and (21, 24). A cell's value is its healthy
        // 4-neighbours: the top end (20, 25) has three (west, north, east), (20, 24) one.
        let burning = cells(&[(20, 22), (20, 23), (20, 24), (20, 25), (21, 24)]);
        let vs = vec![at_cell(19, 26)];
        let (alive, ages) = (vec![true], vec![0]);
        let o = obs(0, &vs, &alive, &ages, &burning);
        let mut law = Frontier::new(&sc(1));
        let to = lands(&o, law.control(&o));
        // (20, 25) is the top end: west, north, east healthy (3); it is a king's move away.
        assert_eq!(to, (20, 25));
    }

    #[test]
    fn uavs_over_one_cell_leave_it_for_distinct_cells() {
        let burning = cells(&[(10, 10), (11, 10), (12, 10), (10, 11), (11, 11)]);
        let vs = vec![at_cell(11, 11), at_cell(11, 11), at_cell(11, 11)];
        let (alive, ages) = (vec![true; 3], vec![0; 3]);
        let s = sc(3);
        let to: Vec<(i32, i32)> = (0..3)
            .map(|id| {
                let o = obs(id, &vs, &alive, &ages, &burning);
                lands(&o, Frontier::new(&s).control(&o))
            })
            .collect();
        assert_ne!(to[0], to[1], "{to:?}");
        assert_ne!(to[0], to[2], "{to:?}");
        assert_ne!(to[1], to[2], "{to:?}");
    }

    #[test]
    fn it_never_steps_onto_a_cell_another_uav_is_over() {
        // The only frontier cell next to UAV 0 is under UAV 1.
        let burning = cells(&[(5, 5)]);
        let vs = vec![at_cell(4, 5), at_cell(5, 5)];
        let (alive, ages) = (vec![true; 2], vec![0; 2]);
        let o = obs(0, &vs, &alive, &ages, &burning);
        let to = lands(&o, Frontier::new(&sc(2)).control(&o));
        assert_ne!(to, (5, 5));
    }
}
