//! `haksar`: the hand-tuned heuristic of Haksar & Schwager (IROS 2018), the baseline of their
//! lattice benchmark, as their 2018 code flies it (`docs/benchmarks.md` §2 quotes the rules).
//!
//! A UAV flies toward the fire's centre (the lattice's centre, which all of theirs know) by
//! king's moves until its own cell burns or has burnt; from then on ("seen fire") it circles
//! the centre clockwise, hugging the burning edge:
//! 1. the tangent move: of the eight, the one whose direction is the most clockwise about the
//!    centre (smallest cross product with the unit vector from the centre);
//! 2. an outward move instead if its cell burns (or else has burnt): the two "left" moves
//!    of the tangent, in order;
//! 3. else an inward move ("right") if the tangent cell is healthy and at least 6 of its 8
//!    neighbours are (the fire edge is inward);
//! 4. it stays instead if that cell is within one cell of the closest other UAV (by L1) and
//!    its own id is the higher one.
//!
//! Each move ends on a cell centre within one tick (`lattice_view::fly_to`); the cell a UAV
//! ends a tick on is what it treats. With a tank (`-capped`): an empty UAV flies to the
//! nearest base and, full again, forgets the fire and approaches anew, as theirs did after
//! their instant refill (theirs teleported to the base; ours flies there).

use firefleet_common::{Control, Scenario};

use crate::controller::{Controller, LawInfo, Observation};
use crate::laws::lattice_view::{
    BURNING, BURNT, HEALTHY, LatticeView, MOVES, fly_to, hold, nearest_base,
};

pub const INFO: LawInfo = LawInfo {
    name: "haksar",
    description: "lattice benchmark: Haksar & Schwager's heuristic (IROS 2018), circle the fire clockwise along its burning edge by king's moves",
    recommended: false,
    make: |sc| Box::new(Haksar::new(sc)),
};

/// Their outward ("left") moves of each tangent move, action numbers 1..=8, in their order.
fn left_of(a: usize) -> [usize; 2] {
    match a {
        1 => [6, 4],
        2 => [4, 1],
        3 => [1, 2],
        5 => [2, 3],
        8 => [3, 5],
        7 => [5, 8],
        6 => [8, 7],
        4 => [7, 6],
        _ => unreachable!("actions are 1..=8"),
    }
}

/// Their inward ("right") move of each tangent move.
fn right_of(a: usize) -> usize {
    match a {
        1 => 2,
        2 => 3,
        3 => 5,
        5 => 8,
        8 => 7,
        7 => 6,
        6 => 4,
        4 => 1,
        _ => unreachable!("actions are 1..=8"),
    }
}

/// Python's `min` over tuples, as their code takes it: the first item that no later one is
/// strictly below (lexicographic, floats by `<`).
fn python_min<T: PartialOrd>(items: impl Iterator<Item = T>) -> Option<T> {
    items.fold(None, |best, x| match best {
        Some(b) if x.partial_cmp(&b) != Some(std::cmp::Ordering::Less) => Some(b),
        _ => Some(x),
    })
}

pub struct Haksar {
    view: LatticeView,
    centre: [f64; 2],
    dt_s: f64,
    /// The tick the UAV first stood on a burning or burnt cell since its last refill.
    seen_fire_at: Option<u64>,
    /// Flying to a base with an empty tank.
    to_base: bool,
}

impl Haksar {
    pub fn new(sc: &Scenario) -> Self {
        let view = LatticeView::new(sc);
        // Their centre (grid_size + 1)/2 in 1-based cells: (cols − 1)/2 in ours.
        let centre = [(view.cols - 1) as f64 / 2.0, (view.rows - 1) as f64 / 2.0];
        Haksar {
            view,
            centre,
            dt_s: sc.dt_s,
            seen_fire_at: None,
            to_base: false,
        }
    }

    /// Their approach move: the L1 distance to the centre after the move plus a bias by
    /// action (−0.8 for "up" … −0.1 for "down-left"); ties by new position, then action.
    fn approach(&self, x: i32, y: i32) -> (i32, i32) {
        let moves = [2usize, 5, 7, 4, 1, 3, 8, 6]
            .into_iter()
            .enumerate()
            .map(|(idx, a)| {
                let (dx, dy) = MOVES[a - 1];
                let n = (x + dx, y + dy);
                let bias = -((8 - idx) as f64) * 0.1;
                let score = (self.centre[0] - n.0 as f64).abs()
                    + (self.centre[1] - n.1 as f64).abs()
                    + bias;
                (score, n, a)
            });
        python_min(moves).expect("eight moves").1
    }

    /// Their circling move from (x, y), with the closest other UAV `close` (id, cell).
    fn circle(&self, id: usize, x: i32, y: i32, close: Option<(usize, (i32, i32))>) -> (i32, i32) {
        let st = |p: (i32, i32)| self.view.state(p.0, p.1);
        let (cx, cy) = (x as f64 - self.centre[0], y as f64 - self.centre[1]);
        let norm = cx.hypot(cy);
        let (cx, cy) = (cx / norm, cy / norm);
        let tangent = python_min((1..=8usize).map(|a| {
            let (dx, dy) = MOVES[a - 1];
            let m = (dx as f64).hypot(dy as f64);
            let cross = cx * (dy as f64 / m) - cy * (dx as f64 / m);
            (cross, (x + dx, y + dy), a)
        }));
        let (_, tan_pos, tan_act) = tangent.expect("eight moves");
        let target = |a: usize| (x + MOVES[a - 1].0, y + MOVES[a - 1].1);
        let left = left_of(tan_act);
        let out = left
            .iter()
            .map(|&a| target(a))
            .find(|&p| st(p) == BURNING)
            .or_else(|| left.iter().map(|&a| target(a)).find(|&p| st(p) == BURNT));
        let mut pos = out.unwrap_or(tan_pos);
        if out.is_none() && st(tan_pos) == HEALTHY {
            let healthy = MOVES
                .iter()
                .filter(|(dx, dy)| st((tan_pos.0 + dx, tan_pos.1 + dy)) == HEALTHY)
                .count();
            if healthy >= 6 {
                pos = target(right_of(tan_act));
            }
        }
        if let Some((cid, cp)) = close {
            let d = ((pos.0 - cp.0) as f64).hypot((pos.1 - cp.1) as f64);
            if d <= 1.0 && id > cid {
                pos = (x, y);
            }
        }
        pos
    }
}

impl Controller for Haksar {
    fn control(&mut self, obs: &Observation) -> Control {
        self.view.update(obs);
        if self.seen_fire_at.is_some_and(|t| t > obs.tick) {
            // A restored world replays earlier ticks: forget what was seen after them.
            self.seen_fire_at = None;
        }
        let me = obs.me();
        if let Some(tank) = obs.tank {
            if tank.left_cells == 0 {
                self.to_base = true;
            }
            if self.to_base {
                if tank.left_cells == tank.capacity_cells {
                    // Full again: forget the fire, approach anew.
                    self.to_base = false;
                    self.seen_fire_at = None;
                } else if let Some(b) = nearest_base(obs, me.pos()) {
                    return fly_to(obs, b, self.dt_s);
                } else {
                    return hold(obs, self.dt_s);
                }
            }
        }
        let (x, y) = self.view.cell_of(me.pos());
        if matches!(self.view.state(x, y), BURNING | BURNT) && self.seen_fire_at.is_none() {
            self.seen_fire_at = Some(obs.tick);
        }
        let next = if self.seen_fire_at.is_some() {
            // Their closest UAV: L1 over cells, ties to the lower id.
            let close = obs
                .vehicles
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != obs.id)
                .map(|(j, v)| {
                    let c = self.view.cell_of(v.pos());
                    ((c.0 - x).abs() + (c.1 - y).abs(), j, c)
                })
                .min()
                .map(|(_, j, c)| (j, c));
            self.circle(obs.id, x, y, close)
        } else {
            self.approach(x, y)
        };
        fly_to(obs, self.view.centre_of(next.0, next.1), self.dt_s)
    }
}
