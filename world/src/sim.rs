//! The world's pure core: fire, vehicles and time, stepped by commands.
//!
//! `World` never reads a clock and never does IPC: both transports drive the same
//! [`World::step`], which is why their trajectories agree bit for bit. A step is named
//! stages over the world's state, in this order (`docs/design.md` §3):
//!
//! 1. [`integrate`](World::integrate): every vehicle under its command (or the failsafe brake);
//! 2. [`suppress`](World::suppress): the live UAVs put out the burning cells beneath them;
//! 3. [`advance_fire`](World::advance_fire): the fire spreads, when a fire step falls due;
//! 4. [`refit_front`](World::refit_front): the track task's ellipse is fitted again;
//! 5. [`measure`](World::measure): Ψ and its parts, ∂U/∂t, separation, the front fit, the
//!    edge contact; the new state is hashed.
//!
//! Invariants are checked at the step's entry and exit.

use firefleet_common::potential::{psi_parts, task_potential};
use firefleet_common::rng::SplitMix64;
use firefleet_common::rundir::TickRow;
use firefleet_common::scenario::{FireModel, Scenario, Task};
use firefleet_common::{CellIndex, Control, FrontEllipse, VehicleState};
use sha2::{Digest, Sha256};

use crate::fire::envelope::EnvelopeFront;
use crate::fire::grid::FireGrid;
use crate::fire::spread::SpreadRates;
use crate::geometry;
use crate::{fit, vehicle};

/// Largest |u| a command may ask for when the scenario sets no acceleration limit: beyond
/// 10⁶ m/s² a command is garbage from a misbehaving agent, not control.
pub const ABS_MAX_ACCEL_MPS2: f64 = 1.0e6;

/// Purpose tags for the run's random streams (see [`SplitMix64::fork`]).
pub const RNG_START_POSITIONS: u64 = 1;

/// The fire, in whichever model the scenario asks for.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
pub enum Fire {
    Grid(Box<FireGrid>),
    Envelope(EnvelopeFront),
    Static(FrontEllipse),
}

#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("could not place {agents} UAVs {sep_m} m apart in start.region_m after {tries} tries")]
    Placement {
        agents: usize,
        sep_m: f64,
        tries: usize,
    },
}

/// The whole state of a run's physics: everything a checkpoint must hold to continue the
/// run bit for bit (it derives its serialisation, so a field added here is checkpointed).
#[derive(serde::Serialize, serde::Deserialize)]
pub struct World {
    /// As JSON inside the checkpoint: the scenario's serde form skips empty fields, which a
    /// positional binary format cannot.
    #[serde(with = "as_json")]
    sc: Scenario,
    tick: u64,
    vehicles: Vec<VehicleState>,
    alive: Vec<bool>,
    fire: Fire,
    rates: SpreadRates,
    front: FrontEllipse,
    /// The front as a polyline (track task), refreshed with the front.
    front_poly: Vec<[f64; 2]>,
    fire_step_ticks: u64,
    fire_out_tick: Option<u64>,
    /// Sim time the fire first touched the terrain edge (negative: during the pre-burn).
    edge_reached_s: Option<f64>,
    separation_min_m: f64,
    /// The trajectory hash chain: digest_k = SHA-256(digest_{k−1} ‖ state_k), so it can be
    /// saved in a checkpoint and continued.
    hash: [u8; 32],
    last: TickRow,
    /// The alive mask the last measure used (∂U/∂t reuses its U only under the same mask).
    last_alive: Vec<bool>,
    /// Per UAV: cells it may still put out this tick under `suppress_rate_cells_per_s`
    /// (fractional credit carries over, capped at one tick's worth plus one cell).
    suppress_credit: Vec<f64>,
}

impl World {
    /// Builds the world at sim time 0: the fire has burnt freely for `preburn_s`, the UAVs
    /// sit at rest at seeded random positions.
    pub fn new(sc: &Scenario) -> Result<Self, WorldError> {
        let rates = SpreadRates::from_fire(&sc.fire);
        let preburn_s = sc.fire.preburn_s;
        let mut edge_reached_s = None;
        let fire = match sc.fire.model {
            FireModel::Grid => {
                let mut g = FireGrid::new(
                    sc.grid_cols(),
                    sc.grid_rows(),
                    sc.terrain.cell_m,
                    rates,
                    sc.fire.residence_s,
                    sc.fire.neighbourhood_cells,
                );
                for p in &sc.fire.ignitions {
                    g.ignite_at(p[0], p[1], 0.0);
                }
                let mut t = 0.0;
                while t < preburn_s {
                    t = (t + sc.fire.step_s).min(preburn_s);
                    g.advance_to(t);
                }
                Fire::Grid(Box::new(g))
            }
            FireModel::Envelope => {
                let mut f = EnvelopeFront::ignite(
                    &sc.fire.ignitions,
                    sc.fire.initial_radius_m,
                    sc.fire.vertex_spacing_m,
                );
                let mut t = 0.0;
                while t < preburn_s {
                    let dt = sc.fire.step_s.min(preburn_s - t);
                    f.step(&rates, dt);
                    t += dt;
                    if edge_reached_s.is_none() && front_at_edge(f.vertices(), sc) {
                        edge_reached_s = Some(t - preburn_s);
                    }
                }
                Fire::Envelope(f)
            }
            FireModel::StaticEllipse => Fire::Static(fit::ellipse_from_spec(&sc.fire.ellipse)),
        };
        let vehicles = start_positions(sc)?;
        let mut w = World {
            alive: vec![true; sc.agents],
            fire_step_ticks: sc.fire_step_ticks(),
            sc: sc.clone(),
            tick: 0,
            vehicles,
            fire,
            rates,
            front: FrontEllipse::default(),
            front_poly: Vec::new(),
            fire_out_tick: None,
            edge_reached_s,
            separation_min_m: f64::INFINITY,
            hash: [0; 32],
            last: TickRow::default(),
            last_alive: vec![true; sc.agents],
            suppress_credit: vec![0.0; sc.agents],
        };
        w.refit_front();
        w.hash_state();
        w.measure(0, 0.0);
        Ok(w)
    }

    pub fn scenario(&self) -> &Scenario {
        &self.sc
    }
    pub fn tick(&self) -> u64 {
        self.tick
    }
    pub fn sim_time_s(&self) -> f64 {
        self.tick as f64 * self.sc.dt_s
    }
    pub fn vehicles(&self) -> &[VehicleState] {
        &self.vehicles
    }
    pub fn alive(&self) -> &[bool] {
        &self.alive
    }
    pub fn front(&self) -> FrontEllipse {
        self.front
    }
    pub fn fire(&self) -> &Fire {
        &self.fire
    }
    pub fn cell_m(&self) -> f64 {
        self.sc.terrain.cell_m
    }
    /// Burning cells (suppress task), the slice broadcast to the agents.
    pub fn burning(&self) -> &[CellIndex] {
        match &self.fire {
            Fire::Grid(g) => g.burning(),
            _ => &[],
        }
    }
    /// The record of the last tick (or of the start).
    pub fn last_record(&self) -> &TickRow {
        &self.last
    }
    pub fn fire_out_time_s(&self) -> Option<f64> {
        self.fire_out_tick.map(|k| k as f64 * self.sc.dt_s)
    }
    pub fn edge_reached_s(&self) -> Option<f64> {
        self.edge_reached_s
    }
    pub fn separation_min_m(&self) -> f64 {
        self.separation_min_m
    }
    pub fn affected_cells(&self) -> usize {
        match &self.fire {
            Fire::Grid(g) => g.affected_count(),
            _ => 0,
        }
    }

    /// Largest |u| the world accepts from an agent (the scenario's limit, else
    /// [`ABS_MAX_ACCEL_MPS2`]).
    pub fn command_limit_mps2(&self) -> f64 {
        if self.sc.vehicle.max_accel_mps2 > 0.0 {
            self.sc.vehicle.max_accel_mps2 * (1.0 + 1e-9)
        } else {
            ABS_MAX_ACCEL_MPS2
        }
    }

    /// Marks an agent's vehicle as flown by its agent (true) or by the failsafe (false);
    /// the flag goes out in the next broadcast's alive mask.
    pub fn set_alive(&mut self, id: usize, alive: bool) {
        self.alive[id] = alive;
    }

    /// The run is over: duration reached, or (suppress) the fire is out.
    pub fn is_done(&self) -> bool {
        self.tick >= self.sc.ticks() || self.fire_out_tick.is_some()
    }

    /// Advances one tick. `commands[i]` is agent i's validated command for this tick, or
    /// `None` (missing, late, rejected, dead): that vehicle gets the failsafe brake.
    pub fn step(&mut self, commands: &[Option<Control>]) -> &TickRow {
        assert_eq!(
            commands.len(),
            self.vehicles.len(),
            "one command slot per vehicle"
        );
        assert!(!self.is_done(), "step after the run ended");
        self.check_invariants();
        // U at the tick's start positions and fire, under the mask this tick flies with.
        let u_total_before = self.last.psi_u;
        let held = self.vehicles.clone();
        let u_held_before = if self.alive == self.last_alive {
            u_total_before
        } else {
            self.task_potential_at(&held)
        };
        let failsafe = self.integrate(commands);
        self.tick += 1;
        self.suppress();
        self.advance_fire();
        if self.tick.is_multiple_of(self.fire_step_ticks) {
            self.refit_front();
        }
        self.hash_state();
        let u_held_after = self.task_potential_at(&held);
        let dt = self.sc.dt_s;
        self.measure(failsafe, u_total_before);
        self.last.du_dt = (u_held_after - u_held_before) / dt;
        self.check_invariants();
        &self.last
    }

    /// Stage 1: every vehicle under its command, or the failsafe brake. Returns how many
    /// vehicles the failsafe flew.
    fn integrate(&mut self, commands: &[Option<Control>]) -> usize {
        let mut failsafe = 0;
        for (v, cmd) in self.vehicles.iter_mut().zip(commands) {
            let u = match cmd {
                Some(u) => *u,
                None => {
                    failsafe += 1;
                    vehicle::failsafe(v, self.sc.control.c_damping)
                }
            };
            vehicle::step(v, u, &self.sc.vehicle, self.sc.dt_s);
        }
        failsafe
    }

    /// Stage 2: each live UAV puts out the burning cells within its suppression radius (at
    /// most its suppressant flow allows).
    fn suppress(&mut self) {
        let Fire::Grid(g) = &mut self.fire else {
            return;
        };
        let radius_m = self.sc.vehicle.suppress_radius_m;
        let rate = self.sc.vehicle.suppress_rate_cells_per_s;
        let per_tick = rate * self.sc.dt_s;
        for ((v, alive), credit) in self
            .vehicles
            .iter()
            .zip(&self.alive)
            .zip(&mut self.suppress_credit)
        {
            if !*alive || radius_m <= 0.0 {
                continue;
            }
            if rate > 0.0 {
                *credit = (*credit + per_tick).min(per_tick + 1.0);
                let n = g.suppress_disc_limited(v.pos(), radius_m, credit.floor() as usize);
                *credit -= n as f64;
            } else {
                g.suppress_disc(v.pos(), radius_m);
            }
        }
    }

    /// Stage 3: the fire spreads to the current fire time when a fire step falls due; the
    /// first tick with nothing burning is the fire-out time.
    fn advance_fire(&mut self) {
        let due = self.tick.is_multiple_of(self.fire_step_ticks);
        let fire_t_s = self.sc.fire.preburn_s + self.sim_time_s();
        match &mut self.fire {
            Fire::Grid(g) => {
                if due {
                    g.advance_to(fire_t_s);
                }
                if g.is_out() && self.fire_out_tick.is_none() {
                    self.fire_out_tick = Some(self.tick);
                }
            }
            Fire::Envelope(f) => {
                if due {
                    f.step(&self.rates, self.fire_step_ticks as f64 * self.sc.dt_s);
                }
            }
            Fire::Static(_) => {}
        }
    }

    /// Stage 4 (track task): the ellipse the agents steer by, and the front polyline the
    /// measures use.
    fn refit_front(&mut self) {
        if self.sc.task != Task::Track {
            return;
        }
        match &self.fire {
            Fire::Static(el) => {
                self.front = *el;
                if self.front_poly.is_empty() {
                    self.front_poly = geometry::ellipse_polyline(el, geometry::ELLIPSE_SAMPLES);
                }
            }
            Fire::Envelope(f) => {
                let pts: Vec<[f64; 2]> = f.vertices().collect();
                self.front = fit::fit_ellipse(&pts).unwrap_or_default();
                // The largest polygon is "the" front for the measures.
                self.front_poly = f
                    .polygons()
                    .iter()
                    .max_by_key(|p| p.len())
                    .cloned()
                    .unwrap_or_default();
            }
            Fire::Grid(_) => {}
        }
    }

    /// The task potential U over the live UAVs at `vehicles`, with the fire as it is now.
    fn task_potential_at(&self, vehicles: &[VehicleState]) -> f64 {
        task_potential(
            self.sc.task,
            &self.sc.control,
            vehicles,
            &self.alive,
            self.front,
            self.burning(),
            self.sc.terrain.cell_m,
        )
    }

    /// The hash chain so far, in hex: equal hashes mean bit-identical trajectories.
    pub fn trajectory_sha256(&self) -> String {
        self.hash.iter().map(|b| format!("{b:02x}")).collect()
    }

    /// One link of the chain: SHA-256 of the previous digest, then the tick and per vehicle
    /// its seven f64 fields and the alive flag, all little-endian, so the hash is the same on
    /// every run of the same trajectory.
    fn hash_state(&mut self) {
        let mut h = Sha256::new();
        h.update(self.hash);
        h.update(self.tick.to_le_bytes());
        for (v, a) in self.vehicles.iter().zip(&self.alive) {
            for x in v.fields() {
                h.update(x.to_le_bytes());
            }
            h.update([*a as u8]);
        }
        self.hash = h.finalize().into();
    }

    /// Stage 5: what this tick measured, as its `ticks.csv` row. `u_before` is U at the
    /// start of the tick (for the total derivative).
    fn measure(&mut self, failsafe: usize, u_before: f64) {
        let psi = psi_parts(
            self.sc.task,
            &self.sc.control,
            &self.vehicles,
            &self.alive,
            self.front,
            self.burning(),
            self.sc.terrain.cell_m,
        );
        let front = if self.sc.task == Task::Track {
            let pts: Vec<[f64; 2]> = self
                .vehicles
                .iter()
                .zip(&self.alive)
                .filter(|(_, a)| **a)
                .map(|(v, _)| v.pos())
                .collect();
            geometry::front_fit(&self.front_poly, &pts)
        } else {
            None
        };
        let (burning_cells, affected_cells) = match &self.fire {
            Fire::Grid(g) => (g.burning_count(), g.affected_count()),
            _ => (0, 0),
        };
        let fire_at_edge = match &self.fire {
            Fire::Grid(g) => g.edge_burning_count() > 0,
            Fire::Envelope(f) => front_at_edge(f.vertices(), &self.sc),
            Fire::Static(_) => front_at_edge(self.front_poly.iter().copied(), &self.sc),
        };
        if self.edge_reached_s.is_none() {
            self.edge_reached_s = match &self.fire {
                Fire::Grid(g) => g
                    .edge_first_ignition_s()
                    .map(|t| t - self.sc.fire.preburn_s),
                _ => fire_at_edge.then(|| self.sim_time_s()),
            };
        }
        let separation = separation_min_m(&self.vehicles);
        self.separation_min_m = self.separation_min_m.min(separation);
        let dt = self.sc.dt_s;
        self.last = TickRow {
            tick: self.tick,
            sim_time_s: self.sim_time_s(),
            burning_cells,
            affected_cells,
            psi: psi.psi(),
            psi_u: psi.u,
            psi_v: psi.v,
            psi_kinetic: psi.kinetic,
            du_dt: 0.0,
            du_dt_total: if self.tick == 0 {
                0.0
            } else {
                (psi.u - u_before) / dt
            },
            separation_min_m: Some(separation).filter(|s| s.is_finite()),
            front_distance_mean_m: front.map(|f| f.distance_mean_m),
            front_distance_max_m: front.map(|f| f.distance_max_m),
            front_gap_ratio: front.map(|f| f.gap_ratio_max),
            failsafe,
            deadline_misses: 0,
            fire_at_edge,
        };
        self.last_alive.clone_from(&self.alive);
    }

    /// Invariants at step entry and exit (TigerBeetle's style: assert what must hold).
    fn check_invariants(&self) {
        assert_eq!(self.vehicles.len(), self.sc.agents);
        assert_eq!(self.alive.len(), self.sc.agents);
        assert!(
            self.vehicles
                .iter()
                .all(|v| v.fields().iter().all(|x| x.is_finite())),
            "a vehicle state is not finite at tick {}",
            self.tick
        );
        if let Fire::Grid(g) = &self.fire {
            assert!(g.burning_count() <= g.affected_count());
        }
    }
}

/// A value carried as a JSON string inside a binary serialisation.
mod as_json {
    use serde::de::DeserializeOwned;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<T: Serialize, S: Serializer>(v: &T, s: S) -> Result<S::Ok, S::Error> {
        let text = serde_json::to_string(v).map_err(serde::ser::Error::custom)?;
        s.serialize_str(&text)
    }

    pub fn deserialize<'de, T: DeserializeOwned, D: Deserializer<'de>>(
        d: D,
    ) -> Result<T, D::Error> {
        let text = String::deserialize(d)?;
        serde_json::from_str(&text).map_err(serde::de::Error::custom)
    }
}

/// The front touches the terrain edge: a vertex within one cell of it (or beyond).
fn front_at_edge(mut vertices: impl Iterator<Item = [f64; 2]>, sc: &Scenario) -> bool {
    let (w, h, c) = (sc.terrain.width_m, sc.terrain.height_m, sc.terrain.cell_m);
    vertices.any(|p| p[0] < c || p[1] < c || p[0] > w - c || p[1] > h - c)
}

/// Smallest distance between any two vehicles (∞ for one vehicle).
pub fn separation_min_m(vehicles: &[VehicleState]) -> f64 {
    let mut best = f64::INFINITY;
    for i in 0..vehicles.len() {
        for j in i + 1..vehicles.len() {
            let d = (vehicles[i].x_m - vehicles[j].x_m).hypot(vehicles[i].y_m - vehicles[j].y_m);
            best = best.min(d);
        }
    }
    best
}

/// Seeded start positions: uniform in the start region, no two closer than
/// `start.min_separation_m`, random headings, at rest.
fn start_positions(sc: &Scenario) -> Result<Vec<VehicleState>, WorldError> {
    const TRIES_PER_UAV: usize = 10_000;
    let mut rng = SplitMix64::new(sc.seed).fork(RNG_START_POSITIONS);
    let [x0, y0, x1, y1] = sc.start.region_m;
    let sep = sc.start.min_separation_m;
    let mut out: Vec<VehicleState> = Vec::with_capacity(sc.agents);
    let mut tries = 0;
    while out.len() < sc.agents {
        tries += 1;
        if tries > TRIES_PER_UAV * sc.agents {
            return Err(WorldError::Placement {
                agents: sc.agents,
                sep_m: sep,
                tries,
            });
        }
        let (x, y) = (rng.uniform(x0, x1), rng.uniform(y0, y1));
        let heading = rng.uniform(-std::f64::consts::PI, std::f64::consts::PI);
        if out.iter().all(|v| (v.x_m - x).hypot(v.y_m - y) >= sep) {
            out.push(vehicle::spawn(&sc.vehicle, x, y, heading));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fire::grid::CellState;

    fn preset(name: &str, seed: u64) -> Scenario {
        let mut sc = Scenario::preset(name).unwrap();
        sc.seed = seed;
        sc
    }

    /// 8-connected groups of burning or burnt cells, and the smallest distance (in cells) of
    /// any of them to the outermost ring.
    fn fires(g: &FireGrid) -> (usize, usize) {
        let (c, r) = (g.cols(), g.rows());
        let on = |ix: usize, iy: usize| {
            matches!(
                g.state(ix as u32, iy as u32),
                CellState::Burning | CellState::Burnt
            )
        };
        let mut seen = vec![false; c * r];
        let (mut groups, mut edge) = (0, usize::MAX);
        for start in 0..c * r {
            if seen[start] || !on(start % c, start / c) {
                continue;
            }
            groups += 1;
            let mut stack = vec![start];
            seen[start] = true;
            while let Some(i) = stack.pop() {
                let (x, y) = (i % c, i / c);
                edge = edge.min(x.min(y).min(c - 1 - x).min(r - 1 - y));
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                        if nx < 0 || ny < 0 || nx >= c as i64 || ny >= r as i64 {
                            continue;
                        }
                        let j = ny as usize * c + nx as usize;
                        if !seen[j] && on(nx as usize, ny as usize) {
                            seen[j] = true;
                            stack.push(j);
                        }
                    }
                }
            }
        }
        (groups, edge)
    }

    /// The paper's suppress experiments as the paper ran them: when the UAVs start, no fire is
    /// within 2 cells of the terrain edge, and the double experiment is still two fires.
    #[test]
    fn the_suppress_presets_start_with_fires_inside_the_terrain_and_apart() {
        for (name, want_groups) in [("paper-suppress-single", 1), ("paper-suppress-double", 2)] {
            let w = World::new(&preset(name, 1)).unwrap();
            let Fire::Grid(g) = w.fire() else {
                panic!("{name}: not a grid fire")
            };
            let (groups, edge) = fires(g);
            assert_eq!(groups, want_groups, "{name}: fires at the start");
            assert!(
                edge > 2,
                "{name}: fire {edge} cells from the edge at the start"
            );
            assert!(w.edge_reached_s().is_none(), "{name}");
            assert!(!w.last_record().fire_at_edge);
            assert!(g.burning_count() > 100, "{name}: a real fire, not a dot");
        }
    }

    /// ∂U/∂t is the partial derivative (positions held): on the static ellipse exactly 0 at
    /// every tick, while the total derivative along the trajectory is not.
    #[test]
    fn du_dt_is_exactly_zero_on_the_static_ellipse() {
        let sc = preset("paper-track-static", 2);
        let mut w = World::new(&sc).unwrap();
        let mut total_moved = false;
        for k in 0..200 {
            // Some motion: every vehicle accelerates toward the ellipse's centre.
            let cmds: Vec<Option<Control>> = w
                .vehicles()
                .iter()
                .map(|v| {
                    Some(Control {
                        ux_mps2: (50.0 - v.x_m) * 0.1,
                        uy_mps2: (50.0 - v.y_m) * 0.1 + (k as f64).sin(),
                    })
                })
                .collect();
            let r = *w.step(&cmds);
            assert_eq!(r.du_dt, 0.0, "tick {}", r.tick);
            total_moved |= r.du_dt_total != 0.0;
        }
        assert!(total_moved, "the total derivative sees the motion");
    }
}
