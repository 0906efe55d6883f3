//! What a UAV knows of a lattice forest (`docs/benchmarks.md`): the broadcast gives the cells
//! burning now; a cell it once saw burning and no longer does has burnt out (the lattice never
//! puts a cell out). Shared by the laws written for the lattice (`haksar`, `frontier`), with
//! the king's moves they fly and the command that flies one.
//!
//! The memory is keyed by tick (the tick a cell was first seen burning), so a world restored
//! from a checkpoint, which broadcasts ticks the agent saw before, is seen as it was then.

use firefleet_common::{Control, Scenario};

use crate::controller::Observation;

/// A cell's state as the lattice benchmark names it.
pub const HEALTHY: u8 = 0;
pub const BURNING: u8 = 1;
pub const BURNT: u8 = 2;

/// The eight king's moves in their action order 1..=8 (`docs/benchmarks.md` §2): up-left,
/// up, up-right, left, right, down-left, down, down-right (y up).
pub const MOVES: [(i32, i32); 8] = [
    (-1, 1),
    (0, 1),
    (1, 1),
    (-1, 0),
    (1, 0),
    (-1, -1),
    (0, -1),
    (1, -1),
];

/// The lattice as one UAV has seen it.
#[derive(Clone, Debug)]
pub struct LatticeView {
    pub cols: i32,
    pub rows: i32,
    pub cell_m: f64,
    /// Per cell: the first tick it was seen burning (`u64::MAX`: never).
    first_seen: Vec<u64>,
    /// Per cell: burning in the current observation.
    burning: Vec<bool>,
    /// The cells set in `burning`, to clear them next tick.
    set: Vec<usize>,
    tick: u64,
}

impl LatticeView {
    pub fn new(sc: &Scenario) -> Self {
        let (cols, rows) = (sc.grid_cols(), sc.grid_rows());
        LatticeView {
            cols: cols as i32,
            rows: rows as i32,
            cell_m: sc.terrain.cell_m,
            first_seen: vec![u64::MAX; cols * rows],
            burning: vec![false; cols * rows],
            set: Vec::new(),
            tick: 0,
        }
    }

    /// Takes in one observation's burning cells.
    pub fn update(&mut self, obs: &Observation) {
        for &i in &self.set {
            self.burning[i] = false;
        }
        self.set.clear();
        self.tick = obs.tick;
        for c in obs.burning {
            if let Some(i) = self.index(c.ix as i32, c.iy as i32) {
                self.burning[i] = true;
                self.set.push(i);
                self.first_seen[i] = self.first_seen[i].min(obs.tick);
            }
        }
    }

    fn index(&self, x: i32, y: i32) -> Option<usize> {
        (x >= 0 && y >= 0 && x < self.cols && y < self.rows).then(|| (y * self.cols + x) as usize)
    }

    /// [`HEALTHY`], [`BURNING`] or [`BURNT`] as of the last observation; off the lattice is
    /// healthy (their image pads with healthy cells).
    pub fn state(&self, x: i32, y: i32) -> u8 {
        match self.index(x, y) {
            Some(i) if self.burning[i] => BURNING,
            Some(i) if self.first_seen[i] <= self.tick => BURNT,
            _ => HEALTHY,
        }
    }

    /// Healthy 4-neighbours of cell (x, y): what its fire can still spread to.
    pub fn healthy_neighbours(&self, x: i32, y: i32) -> u32 {
        [(-1, 0), (1, 0), (0, -1), (0, 1)]
            .iter()
            .filter(|(dx, dy)| {
                self.index(x + dx, y + dy).is_some() && self.state(x + dx, y + dy) == HEALTHY
            })
            .count() as u32
    }

    /// The cell a point lies in (may be off the lattice).
    pub fn cell_of(&self, p: [f64; 2]) -> (i32, i32) {
        (
            (p[0] / self.cell_m).floor() as i32,
            (p[1] / self.cell_m).floor() as i32,
        )
    }

    pub fn centre_of(&self, x: i32, y: i32) -> [f64; 2] {
        [
            (x as f64 + 0.5) * self.cell_m,
            (y as f64 + 0.5) * self.cell_m,
        ]
    }
}

/// The command that brings the controlled point from `obs.me()` to `target_m` by the end of
/// the tick and stops its motion there (a double integrator's dead-beat step; the world's
/// speed limit shortens a longer hop into a straight flight at full speed).
pub fn fly_to(obs: &Observation, target_m: [f64; 2], dt_s: f64) -> Control {
    let me = obs.me();
    let want = [(target_m[0] - me.x_m) / dt_s, (target_m[1] - me.y_m) / dt_s];
    Control {
        ux_mps2: (want[0] - me.vx_mps) / dt_s,
        uy_mps2: (want[1] - me.vy_mps) / dt_s,
    }
}

/// Holds the UAV where it is (stops it within a tick).
pub fn hold(obs: &Observation, dt_s: f64) -> Control {
    let me = obs.me();
    fly_to(obs, [me.x_m, me.y_m], dt_s)
}

/// The nearest base to `p` (ties by index), if any.
pub fn nearest_base(obs: &Observation, p: [f64; 2]) -> Option<[f64; 2]> {
    obs.bases.iter().map(|b| [b.x_m, b.y_m]).min_by(|a, b| {
        let d = |q: &[f64; 2]| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
        d(a).total_cmp(&d(b))
    })
}

/// The lattice laws' tests' fixtures: a UAV on a cell centre of the 10 m lattice, and an
/// observation of a few UAVs.
#[cfg(test)]
pub(crate) mod fixture {
    use firefleet_common::scenario::Base;
    use firefleet_common::{CellIndex, FrontEllipse, VehicleState};

    use crate::controller::Observation;

    pub fn at_cell(x: i32, y: i32) -> VehicleState {
        VehicleState {
            x_m: (x as f64 + 0.5) * 10.0,
            y_m: (y as f64 + 0.5) * 10.0,
            ..VehicleState::default()
        }
    }

    /// What UAV `id` observes at tick 1 on the 10 m lattice (unlimited tanks).
    pub fn obs<'a>(
        id: usize,
        vs: &'a [VehicleState],
        alive: &'a [bool],
        ages: &'a [u32],
        burning: &'a [CellIndex],
        bases: &'a [Base],
    ) -> Observation<'a> {
        Observation {
            id,
            tick: 1,
            sim_time_s: 1.0,
            vehicles: vs,
            alive,
            age_ticks: ages,
            front: FrontEllipse::default(),
            burning,
            cell_m: 10.0,
            far_field: None,
            tank: None,
            bases,
        }
    }
}
