//! The world's pure core: fire, vehicles and time, stepped by commands.
//!
//! `World` never reads a clock and never does IPC: both transports drive the same
//! [`World::step`], which is why their trajectories agree bit for bit. A step is named
//! stages over the world's state, in this order (`docs/design.md` §3):
//!
//! 1. [`integrate`](World::integrate): every vehicle under its command (or the failsafe brake);
//! 2. [`suppress`](World::suppress): the live UAVs put out the burning cells beneath them, as
//!    far as their suppressant flow and tank allow;
//! 3. [`refill`](World::refill): UAVs that have stayed at a base long enough leave it full;
//! 4. [`advance_fire`](World::advance_fire): the fire spreads, when a fire step falls due,
//!    under the wind the schedule gives at each moment;
//! 5. [`refit_front`](World::refit_front): the track task's ellipse is fitted again;
//! 6. [`measure`](World::measure): Ψ and its parts, ∂U/∂t, separation, the front fit, the
//!    edge contact, the suppressant left; the new state is hashed.
//!
//! Invariants are checked at the step's entry and exit.

use std::sync::OnceLock as OnceCell;

use firefleet_common::cellgrid::CellGrid;
use firefleet_common::farfield::{CellTree, FarField};
use firefleet_common::potential::{R_MIN_M, ln_plus_inverse, psi_parts_on, task_potential_on};
use firefleet_common::rng::SplitMix64;
use firefleet_common::rundir::TickRow;
use firefleet_common::scenario::{FireModel, Scenario, Task, WindChange};
use firefleet_common::{CellIndex, Control, FrontEllipse, VehicleState};
use sha2::{Digest, Sha256};

use crate::cost::{Laps, Stage};
use crate::fire::envelope::EnvelopeFront;
use crate::fire::grid::{FireGrid, Lattice};
use crate::fire::spread::SpreadRates;
use crate::geometry;
use crate::{fit, vehicle};

/// Largest |u| a command may ask for when the scenario sets no acceleration limit: beyond
/// 10⁶ m/s² a command is garbage from a misbehaving agent, not control.
pub const ABS_MAX_ACCEL_MPS2: f64 = 1.0e6;

/// Purpose tags for the run's random streams (see [`SplitMix64::fork`]).
pub const RNG_START_POSITIONS: u64 = 1;
/// The lattice fire's draws.
pub const RNG_LATTICE: u64 = 2;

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
    #[error("`fire.fuel_map` = {0:?} was not loaded (Scenario::load_files)")]
    FuelNotLoaded(String),
    #[error("stopped during the fire's pre-burn, before tick 0 (nothing was recorded)")]
    Stopped,
}

/// Below this many vehicles per thread they are integrated in turn: starting a thread costs
/// more than stepping a few double integrators.
const MIN_VEHICLES_PER_THREAD: usize = 32;

/// Below this many live UAVs per thread their U queries of the far-field tree stay on one
/// (a query is a few microseconds; a thread's start tens).
const MIN_UAVS_PER_U_THREAD: usize = 32;

/// A UAV refilled its tank at a base (reported through the tick driver to `events.jsonl`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Refill {
    pub agent: usize,
    pub base: usize,
    pub tick: u64,
    pub sim_time_s: f64,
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
    /// Next entry of `fire.wind_schedule` to apply.
    wind_next: usize,
    /// Per UAV: cells left in its tank (`vehicle.tank_cells`; unused when unlimited).
    tank_left: Vec<u32>,
    /// Per UAV: consecutive ticks spent at a base while not full.
    at_base_ticks: Vec<u64>,
    refills: u64,
    /// Cells put out over the run (a cell of suppressant each).
    suppressant_used: u64,
    /// Refills of the last step, for the driver to report.
    refill_events: Vec<Refill>,
    /// Threads the vehicles are integrated on (1: in turn). Not state: a restored world
    /// integrates the same whatever its count, so checkpoints do not carry it.
    threads: usize,
    /// Ticks with a pair closer than `safety.min_separation_m`.
    near_miss_ticks: u64,
    /// Every pair (lower id first) that ever was.
    near_miss_pairs: std::collections::BTreeSet<(u32, u32)>,
    /// The closest approach so far: (distance, sim time, pair), the first one if repeated.
    closest: Option<(f64, f64, [usize; 2])>,
    /// Per UAV: whether it treats what burns beneath it (all but the `none` law's,
    /// [`Scenario::treats`]).
    treats: Vec<bool>,
    /// The far-field index of the burning cells as they are now (built on first use after
    /// each change of the fire; derived, never checkpointed).
    #[serde(skip)]
    far: OnceCell<Option<CellTree>>,
    /// The grid over `front_poly`'s segments (built on first use after each refit; derived,
    /// never checkpointed).
    #[serde(skip)]
    front_index: OnceCell<Option<geometry::FrontIndex>>,
    /// The burning cells bucketed for sensing (`sensing.range_m` > 0; built on first use
    /// after each change of the fire; derived, never checkpointed).
    #[serde(skip)]
    sensing_grid: OnceCell<CellGrid>,
}

impl World {
    /// Builds the world at sim time 0: the fire has burnt freely for `preburn_s`, the UAVs
    /// sit at rest at seeded random positions.
    pub fn new(sc: &Scenario) -> Result<Self, WorldError> {
        Self::new_until(sc, &|| false)
    }

    /// [`World::new`], asked `stop()` at every fire step of the pre-burn (a pre-burn of a big
    /// world takes seconds: Ctrl-C must end it, not wait for it); [`WorldError::Stopped`]
    /// when it said yes.
    pub fn new_until(sc: &Scenario, stop: &dyn Fn() -> bool) -> Result<Self, WorldError> {
        let mut rates = SpreadRates::from_fire(&sc.fire);
        let preburn_s = sc.fire.preburn_s;
        let mut edge_reached_s = None;
        let mut wind_next = 0;
        let fire = match sc.fire.model {
            FireModel::Grid | FireModel::Lattice => {
                let mut g = FireGrid::new(
                    sc.grid_cols(),
                    sc.grid_rows(),
                    sc.terrain.cell_m,
                    rates,
                    sc.fire.residence_s,
                    sc.fire.neighbourhood_cells,
                );
                if !sc.fire.fuel_map.is_empty() {
                    let m = sc
                        .fuel_multipliers()
                        .ok_or_else(|| WorldError::FuelNotLoaded(sc.fire.fuel_map.clone()))?;
                    g = g.with_fuel(&m);
                }
                if sc.fire.model == FireModel::Lattice {
                    let l = &sc.fire.lattice;
                    g = g.with_lattice(Lattice::new(
                        l.alpha,
                        l.beta,
                        l.delta_beta,
                        sc.fire.step_s,
                        SplitMix64::new(sc.seed).fork(RNG_LATTICE),
                    ));
                }
                for p in &sc.fire.ignitions {
                    for q in ignition_block(sc, *p) {
                        g.ignite_at(q[0], q[1], 0.0);
                    }
                }
                let mut t = 0.0;
                while t < preburn_s {
                    if stop() {
                        return Err(WorldError::Stopped);
                    }
                    t = (t + sc.fire.step_s).min(preburn_s);
                    advance_grid(&mut g, t, sc, &mut wind_next);
                }
                let _ = g.take_changes();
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
                    if stop() {
                        return Err(WorldError::Stopped);
                    }
                    let dt = sc.fire.step_s.min(preburn_s - t);
                    while let Some(w) = due_wind(sc, wind_next, t) {
                        rates = wind_rates(sc, w);
                        wind_next += 1;
                    }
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
            wind_next,
            tank_left: vec![sc.vehicle.tank_cells as u32; sc.agents],
            at_base_ticks: vec![0; sc.agents],
            refills: 0,
            suppressant_used: 0,
            refill_events: Vec::new(),
            threads: 1,
            near_miss_ticks: 0,
            near_miss_pairs: Default::default(),
            closest: None,
            treats: (0..sc.agents).map(|id| sc.treats(id)).collect(),
            far: OnceCell::new(),
            front_index: OnceCell::new(),
            sensing_grid: OnceCell::new(),
        };
        w.refit_front();
        w.hash_state();
        w.measure(0, 0.0, &mut ());
        Ok(w)
    }

    /// A world read from a checkpoint, checked against the scenario it is to continue
    /// before any of it is used: a checkpoint's digests are computable by anyone, so a
    /// world grafted from another run must be caught by what it holds (its own scenario, its
    /// per-UAV vectors, its fire's model and grid), not by an index out of bounds later.
    pub fn check_restored(&self, sc: &Scenario) -> Result<(), String> {
        let json = |s: &Scenario| serde_json::to_value(s).ok();
        if json(&self.sc) != json(sc) {
            return Err("its world was made from another scenario".into());
        }
        let n = sc.agents;
        for (what, len) in [
            ("vehicles", self.vehicles.len()),
            ("alive mask", self.alive.len()),
            ("last alive mask", self.last_alive.len()),
            ("suppression credits", self.suppress_credit.len()),
            ("treating flags", self.treats.len()),
        ] {
            if len != n {
                return Err(format!("its world has {len} {what} for {n} agents"));
            }
        }
        if self.tank_capacity().is_some() && self.tank_left.len() != n {
            return Err(format!(
                "its world has {} tanks for {n} agents",
                self.tank_left.len()
            ));
        }
        match (&self.fire, sc.fire.model) {
            (Fire::Grid(g), FireModel::Grid | FireModel::Lattice) => {
                if g.lattice().is_some() != (sc.fire.model == FireModel::Lattice) {
                    return Err("its fire is of another model than the scenario's".into());
                }
                if (g.cols(), g.rows()) != (sc.grid_cols(), sc.grid_rows()) {
                    return Err(format!(
                        "its fire grid is {}x{} cells, the scenario's {}x{}",
                        g.cols(),
                        g.rows(),
                        sc.grid_cols(),
                        sc.grid_rows()
                    ));
                }
            }
            (Fire::Envelope(_), FireModel::Envelope)
            | (Fire::Static(_), FireModel::StaticEllipse) => {}
            _ => return Err("its fire is of another model than the scenario's".into()),
        }
        Ok(())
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
    /// The spread rates in force now (the wind schedule changes them).
    pub fn fire_rates(&self) -> &SpreadRates {
        &self.rates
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

    /// The lattice benchmark's measures so far (`None`: not a lattice).
    pub fn lattice_stats(&self) -> Option<firefleet_common::rundir::LatticeStats> {
        let Fire::Grid(g) = &self.fire else {
            return None;
        };
        let l = g.lattice()?;
        let cells = (g.cols() * g.rows()) as u64;
        let healthy_cells = cells - g.affected_count() as u64;
        Some(firefleet_common::rundir::LatticeStats {
            steps: 1 + l.steps(),
            healthy_fraction: healthy_cells as f64 / cells as f64,
            healthy_cells,
        })
    }

    /// Near misses and the closest approach so far (`[safety]`).
    pub fn safety_stats(&self) -> firefleet_common::rundir::SafetyStats {
        firefleet_common::rundir::SafetyStats {
            min_separation_m: self.sc.safety.min_separation_m,
            near_miss_ticks: self.near_miss_ticks,
            near_miss_pairs: self.near_miss_pairs.len() as u64,
            closest_m: self.closest.map(|c| c.0),
            closest_at_s: self.closest.map(|c| (c.1 * 1e6).round() / 1e6),
            closest_pair: self.closest.map(|c| c.2),
        }
    }

    /// This tick's part of [`World::safety_stats`], given its smallest separation: the pairs
    /// are looked for only on a tick that has a near miss or a new closest approach, so a
    /// safe swarm pays one comparison a tick.
    /// `close`, when given, holds every pair within the near-miss distance and the closest
    /// ones ([`close_pairs`]): then only those are looked at.
    fn measure_safety(&mut self, separation: f64, close: Option<&ClosePairs>) {
        if !separation.is_finite() {
            return;
        }
        let limit = self.sc.safety.min_separation_m;
        let closer = self.closest.is_none_or(|c| separation < c.0);
        if separation >= limit && !closer {
            return;
        }
        if separation < limit {
            self.near_miss_ticks += 1;
        }
        // The pairs to look at, in (i, j) order: the close ones, or all of them.
        let n = self.vehicles.len();
        let all = || (0..n).flat_map(move |i| (i + 1..n).map(move |j| (i, j)));
        let pairs: Box<dyn Iterator<Item = (usize, usize)>> = match close {
            Some(c) => Box::new(c.pairs.iter().map(|&(i, j)| (i as usize, j as usize))),
            None => Box::new(all()),
        };
        let t = self.sim_time_s();
        let v = &self.vehicles;
        for (i, j) in pairs {
            let d = (v[i].x_m - v[j].x_m).hypot(v[i].y_m - v[j].y_m);
            if d < limit && self.near_miss_pairs.len() < MAX_NEAR_MISS_PAIRS {
                self.near_miss_pairs.insert((i as u32, j as u32));
            }
            if closer && d == separation && self.closest.is_none_or(|c| d < c.0) {
                self.closest = Some((d, t, [i, j]));
            }
        }
    }
    pub fn affected_cells(&self) -> usize {
        match &self.fire {
            Fire::Grid(g) => g.affected_count(),
            _ => 0,
        }
    }

    /// The tank's capacity in cells; `None`: unlimited (the paper).
    pub fn tank_capacity(&self) -> Option<u32> {
        (self.sc.vehicle.tank_cells > 0).then_some(self.sc.vehicle.tank_cells as u32)
    }

    /// Cells left in each UAV's tank (meaningful only with a finite tank).
    /// UAV `id` sits at a base filling its tank (`vehicle.refill_s` not over yet).
    pub fn refilling(&self, id: usize) -> bool {
        self.at_base_ticks.get(id).is_some_and(|t| *t > 0)
    }

    pub fn tank_left(&self) -> &[u32] {
        &self.tank_left
    }

    /// Refills over the run so far.
    pub fn refills(&self) -> u64 {
        self.refills
    }

    /// Cells put out over the run so far.
    pub fn suppressant_used_cells(&self) -> u64 {
        self.suppressant_used
    }

    /// The refills of the last step (the driver reports them, once).
    pub fn take_refills(&mut self) -> Vec<Refill> {
        std::mem::take(&mut self.refill_events)
    }

    /// How the suppress task's sums over burning cells are taken: the scenario's far field,
    /// when more cells than `control.far_field_min_cells` burn (else exactly).
    pub fn far_field_setting(&self) -> Option<FarField> {
        let g = &self.sc.control;
        (g.far_field_theta > 0.0).then_some(FarField {
            theta: g.far_field_theta,
            near_m: g.far_field_near_m,
        })
    }

    /// The burning cells bucketed for what each UAV senses within `sensing.range_m` (`None`
    /// with unlimited sensing): one index shared by every agent of an in-process run.
    pub fn sensing_grid(&self) -> Option<&CellGrid> {
        let range_m = self.sc.sensing.range_m;
        (range_m > 0.0).then(|| {
            self.sensing_grid
                .get_or_init(|| CellGrid::build(self.burning(), range_m, self.sc.terrain.cell_m))
        })
    }

    /// The far-field index of the burning cells now, if the sums use one (more cells burn
    /// than `control.far_field_min_cells` and `control.far_field_theta` > 0). An agent that
    /// builds the index from the broadcast gets the very same tree.
    pub fn far_field(&self) -> Option<&CellTree> {
        self.far
            .get_or_init(|| {
                let cells = self.burning();
                (self.far_field_setting().is_some()
                    && cells.len() > self.sc.control.far_field_min_cells)
                    .then(|| CellTree::build(cells, self.sc.terrain.cell_m))
            })
            .as_ref()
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
        self.step_laps(commands, &mut ())
    }

    /// [`World::step`], marking the end of each of its stages on `laps` (the driver's
    /// clock: `summary.json`'s `tick_cost_us`). The core reads no clock itself.
    pub fn step_laps(&mut self, commands: &[Option<Control>], laps: &mut dyn Laps) -> &TickRow {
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
        // A large fire's U is summed in groups (the far field): ∂U/∂t is then taken from the
        // cells that changed, exactly, not as the difference of two approximations.
        let grouped_before = self.far_field().is_some();
        let u_held_before = if grouped_before || self.alive == self.last_alive {
            u_total_before
        } else {
            self.task_potential_at(&held)
        };
        laps.lap(Stage::Potential);
        let failsafe = self.integrate(commands);
        self.tick += 1;
        laps.lap(Stage::Integrate);
        self.suppress(&held);
        self.refill();
        laps.lap(Stage::Suppress);
        self.advance_fire();
        if self.tick.is_multiple_of(self.fire_step_ticks) {
            self.refit_front();
        }
        let changes = match &mut self.fire {
            Fire::Grid(g) => g.take_changes(),
            _ => Vec::new(),
        };
        if !changes.is_empty() {
            // The same cells in the same order give the same tree: rebuilt only on a change.
            self.far = OnceCell::new();
            self.sensing_grid = OnceCell::new();
        }
        laps.lap(Stage::Fire);
        self.hash_state();
        laps.lap(Stage::Hash);
        let dt = self.sc.dt_s;
        let du_dt = if grouped_before || self.far_field().is_some() {
            self.potential_change(&held, &changes) / dt
        } else {
            (self.task_potential_at(&held) - u_held_before) / dt
        };
        laps.lap(Stage::Potential);
        self.measure(failsafe, u_total_before, laps);
        self.last.du_dt = du_dt;
        self.check_invariants();
        laps.lap(Stage::Separation);
        &self.last
    }

    /// Σ over the live UAVs at `held` of the potential of the cells that started burning,
    /// minus that of the cells that stopped: U(fire after) − U(fire before), positions held.
    fn potential_change(&self, held: &[VehicleState], changes: &[(CellIndex, i8)]) -> f64 {
        let (b, d) = (self.sc.control.suppress_b, self.sc.control.suppress_d_m);
        let cell_m = self.sc.terrain.cell_m;
        let mut du = 0.0;
        for (v, &alive) in held.iter().zip(&self.alive) {
            if !alive {
                continue;
            }
            let q = v.pos();
            for (c, sign) in changes {
                let p = c.centre_m(cell_m);
                let r = (p[0] - q[0]).hypot(p[1] - q[1]);
                du += *sign as f64 * ln_plus_inverse(b, d, r.max(R_MIN_M)).0;
            }
        }
        du
    }

    /// Stage 1: every vehicle under its command, or the failsafe brake. Returns how many
    /// vehicles the failsafe flew.
    /// Each vehicle is stepped alone from its own state and command, so the result is the
    /// same on any number of threads ([`World::set_threads`]).
    fn integrate(&mut self, commands: &[Option<Control>]) -> usize {
        let (model, dt_s, c) = (&self.sc.vehicle, self.sc.dt_s, self.sc.control.c_damping);
        let fly = move |vs: &mut [VehicleState], cmds: &[Option<Control>]| -> usize {
            let mut failsafe = 0;
            for (v, cmd) in vs.iter_mut().zip(cmds) {
                let u = match cmd {
                    Some(u) => *u,
                    None => {
                        failsafe += 1;
                        vehicle::failsafe(v, c)
                    }
                };
                vehicle::step(v, u, model, dt_s);
            }
            failsafe
        };
        let n = self.vehicles.len();
        let threads = self.threads.min(n / MIN_VEHICLES_PER_THREAD).max(1);
        if threads == 1 {
            return fly(&mut self.vehicles, commands);
        }
        firefleet_common::shares::on_shares_mut(&mut self.vehicles, threads, |first, vs| {
            fly(vs, &commands[first..first + vs.len()])
        })
        .into_iter()
        .sum()
    }

    /// Integrates the vehicles on up to `threads` threads (the in-process run: the cores its
    /// agents' laws use too; the world process of an ipc run keeps 1, leaving the cores to
    /// the agent processes). The trajectories do not depend on it.
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads.max(1);
    }

    /// [`World::set_threads`]'s count (the recorder formats the rows on as many).
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Stage 2: each live UAV puts out the burning cells within its suppression radius (at
    /// most its suppressant flow allows).
    fn suppress(&mut self, held: &[VehicleState]) {
        let Fire::Grid(g) = &mut self.fire else {
            return;
        };
        let radius_m = self.sc.vehicle.suppress_radius_m;
        let rate = self.sc.vehicle.suppress_rate_cells_per_s;
        let per_tick = rate * self.sc.dt_s;
        let tank = self.sc.vehicle.tank_cells > 0;
        let lattice = g.lattice().is_some();
        for (((((v, from), alive), credit), left), treats) in self
            .vehicles
            .iter()
            .zip(held)
            .zip(&self.alive)
            .zip(&mut self.suppress_credit)
            .zip(&mut self.tank_left)
            .zip(&self.treats)
        {
            if !*alive || !*treats || (radius_m <= 0.0 && !lattice) {
                continue;
            }
            // An empty tank puts out nothing (its flow credit waits, capped as always).
            let cap = if tank { *left as usize } else { usize::MAX };
            let limit = if rate > 0.0 {
                *credit = (*credit + per_tick).min(per_tick + 1.0);
                (credit.floor() as usize).min(cap)
            } else {
                cap
            };
            // The lattice treats the burning cells the UAV left and reached this tick; the
            // grid puts out its disc. Both under the same flow credit and tank.
            let n = if lattice {
                g.treat_path(from.pos(), v.pos(), limit)
            } else {
                g.suppress_disc_limited(v.pos(), radius_m, limit)
            };
            if rate > 0.0 {
                *credit -= n as f64;
            }
            if tank {
                *left -= n as u32;
            }
            self.suppressant_used += n as u64;
        }
    }

    /// Stage 3: a live UAV that is not full and stays within its suppression radius of a base
    /// for `vehicle.refill_s` (at least one tick) leaves it full. Leaving the base before then
    /// starts the count again.
    fn refill(&mut self) {
        let Some(cap) = self.tank_capacity() else {
            return;
        };
        if self.sc.task != Task::Suppress {
            return;
        }
        let need = ((self.sc.vehicle.refill_s / self.sc.dt_s).round() as u64).max(1);
        let r2 = self.sc.vehicle.suppress_radius_m.powi(2);
        for (i, v) in self.vehicles.iter().enumerate() {
            let q = v.pos();
            let base = self
                .sc
                .bases
                .iter()
                .enumerate()
                .map(|(k, b)| (k, (b.x_m - q[0]).powi(2) + (b.y_m - q[1]).powi(2)))
                .filter(|(_, d2)| *d2 <= r2)
                .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
                .map(|(k, _)| k);
            match base {
                Some(k) if self.alive[i] && self.tank_left[i] < cap => {
                    self.at_base_ticks[i] += 1;
                    if self.at_base_ticks[i] >= need {
                        self.tank_left[i] = cap;
                        self.at_base_ticks[i] = 0;
                        self.refills += 1;
                        self.refill_events.push(Refill {
                            agent: i,
                            base: k,
                            tick: self.tick,
                            // To the microsecond, as summary.json shows times.
                            sim_time_s: (self.sim_time_s() * 1e6).round() / 1e6,
                        });
                    }
                }
                _ => self.at_base_ticks[i] = 0,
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
                    advance_grid(g, fire_t_s, &self.sc, &mut self.wind_next);
                    self.rates = *g.rates();
                }
                if g.is_out() && self.fire_out_tick.is_none() {
                    self.fire_out_tick = Some(self.tick);
                }
            }
            Fire::Envelope(f) => {
                if due {
                    let step_s = self.fire_step_ticks as f64 * self.sc.dt_s;
                    // The step starts at fire time fire_t_s − step_s: the wind due by then.
                    while let Some(w) = due_wind(&self.sc, self.wind_next, fire_t_s - step_s) {
                        self.rates = wind_rates(&self.sc, w);
                        self.wind_next += 1;
                    }
                    f.step(&self.rates, step_s);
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
                    self.front_index = OnceCell::new();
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
                self.front_index = OnceCell::new();
            }
            Fire::Grid(_) => {}
        }
    }

    /// The task potential U over the live UAVs at `vehicles`, with the fire as it is now (a
    /// large fire's far cells in groups).
    fn task_potential_at(&self, vehicles: &[VehicleState]) -> f64 {
        if let (Some(tree), Some(ff)) = (self.far_field(), self.far_field_setting()) {
            let (b, d) = (self.sc.control.suppress_b, self.sc.control.suppress_d_m);
            let at: Vec<[f64; 2]> = vehicles
                .iter()
                .zip(&self.alive)
                .filter(|(_, a)| **a)
                .map(|(v, _)| v.pos())
                .collect();
            let u = |qs: &[[f64; 2]]| -> Vec<f64> {
                qs.iter().map(|&q| tree.potential(q, b, d, ff)).collect()
            };
            // Each UAV's U is a query of the tree of its own: on the threads, then added here
            // in id order, the one-thread sum's bits.
            let threads = self.threads.min(at.len() / MIN_UAVS_PER_U_THREAD).max(1);
            if threads == 1 {
                return u(&at).into_iter().sum();
            }
            let values: Vec<f64> = firefleet_common::shares::on_ranges(
                &firefleet_common::shares::equal_ranges(at.len(), threads),
                |r| u(&at[r]),
            )
            .concat();
            return values.into_iter().sum();
        }
        task_potential_on(
            self.threads,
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
    fn measure(&mut self, failsafe: usize, u_before: f64, laps: &mut dyn Laps) {
        let mut psi = psi_parts_on(
            self.threads,
            self.sc.task,
            &self.sc.control,
            &self.vehicles,
            &self.alive,
            self.front,
            if self.far_field().is_some() {
                &[]
            } else {
                self.burning()
            },
            self.sc.terrain.cell_m,
        );
        if self.far_field().is_some() {
            psi.u = self.task_potential_at(&self.vehicles);
        }
        laps.lap(Stage::Psi);
        let front = if self.sc.task == Task::Track {
            let pts: Vec<[f64; 2]> = self
                .vehicles
                .iter()
                .zip(&self.alive)
                .filter(|(_, a)| **a)
                .map(|(v, _)| v.pos())
                .collect();
            let index = self
                .front_index
                .get_or_init(|| geometry::FrontIndex::new(&self.front_poly));
            geometry::front_fit(&self.front_poly, index.as_ref(), &pts)
        } else {
            None
        };
        laps.lap(Stage::Front);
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
        let close = close_pairs(&self.vehicles, self.sc.safety.min_separation_m);
        let separation = match &close {
            Some(c) => c.separation_m,
            None => separation_min_m(&self.vehicles),
        };
        self.separation_min_m = self.separation_min_m.min(separation);
        self.measure_safety(separation, close.as_ref());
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
            suppressant_left_cells: self
                .tank_capacity()
                .map(|_| self.tank_left.iter().map(|&t| t as u64).sum()),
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

/// The spread rates under one entry of the wind schedule.
fn wind_rates(sc: &Scenario, w: &WindChange) -> SpreadRates {
    SpreadRates::new(sc.fire.head_rate_mps, w.speed_mps, w.dir_deg.to_radians())
}

/// The next wind change, if it is due by fire time `fire_t_s` (fire time = pre-burn + sim).
fn due_wind(sc: &Scenario, next: usize, fire_t_s: f64) -> Option<&WindChange> {
    sc.fire
        .wind_schedule
        .get(next)
        .filter(|w| sc.fire.preburn_s + w.at_s <= fire_t_s)
}

/// Runs the grid fire to fire time `t_s`, stopping at each wind change due on the way to
/// apply it at its exact time ([`FireGrid::set_rates`]).
fn advance_grid(g: &mut FireGrid, t_s: f64, sc: &Scenario, next: &mut usize) {
    while let Some(w) = due_wind(sc, *next, t_s) {
        g.advance_to(sc.fire.preburn_s + w.at_s);
        g.set_rates(wind_rates(sc, w));
        *next += 1;
    }
    g.advance_to(t_s);
}

/// Most distinct near-miss pairs kept (a swarm of 1000 has half a million pairs).
const MAX_NEAR_MISS_PAIRS: usize = 1 << 16;

/// Smallest distance between any two vehicles (∞ for one vehicle), bit for bit the minimum
/// of `hypot` over every pair ([`separation_min_m_exhaustive`]) at a fraction of its cost:
/// the world measures it every tick, and at N = 256 the 32 640 `hypot`s were a third of the
/// time between two ticks. A first pass finds the smallest squared distance; `hypot` is then
/// taken only for the pairs whose squared distance lies within a relative 1e-9 of it, a
/// margin a million times wider than the rounding of either (a few units of 1e-16), so the
/// pair with the smallest `hypot` is always among them. Where squares could under- or
/// overflow (or a coordinate is not finite), every pair is measured.
pub fn separation_min_m(vehicles: &[VehicleState]) -> f64 {
    let sq = |a: &VehicleState, b: &VehicleState| {
        let (dx, dy) = (a.x_m - b.x_m, a.y_m - b.y_m);
        dx * dx + dy * dy
    };
    if vehicles.len() < 2 {
        return f64::INFINITY;
    }
    let mut best_sq = f64::INFINITY;
    for (i, a) in vehicles.iter().enumerate() {
        for b in &vehicles[i + 1..] {
            best_sq = best_sq.min(sq(a, b));
        }
    }
    if !(1e-280..=1e280).contains(&best_sq) {
        return separation_min_m_exhaustive(vehicles);
    }
    let within = best_sq * (1.0 + 1e-9);
    let mut best = f64::INFINITY;
    for (i, a) in vehicles.iter().enumerate() {
        for b in &vehicles[i + 1..] {
            if sq(a, b) <= within {
                best = best.min((a.x_m - b.x_m).hypot(a.y_m - b.y_m));
            }
        }
    }
    best
}

/// Below this many vehicles the all-pairs measures are cheaper than a grid.
const CLOSE_PAIRS_MIN_VEHICLES: usize = 64;

/// The pairs near enough to matter this tick, found on a grid instead of among all N²/2:
/// the smallest separation (bit for bit [`separation_min_m`]) and, in (i, j) order, every
/// pair within `max(limit_m, separation)` (a relative 1e-9 wider), which holds every near
/// miss and every pair at the smallest separation.
#[derive(Clone, Debug)]
pub struct ClosePairs {
    pub separation_m: f64,
    pub pairs: Vec<(u32, u32)>,
}

/// [`ClosePairs`] of `vehicles`; `None` when the grid cannot answer exactly (fewer than
/// [`CLOSE_PAIRS_MIN_VEHICLES`], coordinates whose squares could under- or overflow, or no
/// pair within the grid's reach): then the all-pairs measures are the answer.
///
/// Cells of side r = max(limit, 2·√(area/N)) over the swarm's bounding box: every pair
/// closer than r lies in the same or adjacent cells, so if the smallest squared distance
/// found there is ≤ r² (a relative 1e-9 inside it), it is the smallest of all pairs.
pub fn close_pairs(vehicles: &[VehicleState], limit_m: f64) -> Option<ClosePairs> {
    let n = vehicles.len();
    if n < CLOSE_PAIRS_MIN_VEHICLES {
        return None;
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for v in vehicles {
        lo = [lo[0].min(v.x_m), lo[1].min(v.y_m)];
        hi = [hi[0].max(v.x_m), hi[1].max(v.y_m)];
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]);
    if !(span.is_finite() && span < 1e100 && limit_m.is_finite()) {
        return None;
    }
    let area = ((hi[0] - lo[0]) * (hi[1] - lo[1])).max(span * span / n as f64);
    // A little over the limit, so that a pair just under it is inside the reach below.
    let r = (limit_m * 1.001).max(2.0 * (area / n as f64).sqrt());
    if r.is_nan() || r <= 1e-100 {
        return None;
    }
    // Cells per side capped: r grows instead (a line of UAVs has a huge box of few cells).
    let r = r.max(span / 4096.0);
    let cell = |x: f64, o: f64| ((x - o) / r).floor() as i64;
    let mut by_cell: std::collections::HashMap<(i64, i64), Vec<u32>> =
        std::collections::HashMap::with_capacity(n);
    for (k, v) in vehicles.iter().enumerate() {
        by_cell
            .entry((cell(v.x_m, lo[0]), cell(v.y_m, lo[1])))
            .or_default()
            .push(k as u32);
    }
    let sq = |a: &VehicleState, b: &VehicleState| {
        let (dx, dy) = (a.x_m - b.x_m, a.y_m - b.y_m);
        dx * dx + dy * dy
    };
    let reach_sq = r * r * (1.0 - 1e-9);
    let mut near: Vec<(u32, u32, f64)> = Vec::new();
    for (i, a) in vehicles.iter().enumerate() {
        let (cx, cy) = (cell(a.x_m, lo[0]), cell(a.y_m, lo[1]));
        for dy in -1..=1 {
            for dx in -1..=1 {
                let Some(list) = by_cell.get(&(cx + dx, cy + dy)) else {
                    continue;
                };
                for &j in list {
                    if j as usize > i {
                        let d2 = sq(a, &vehicles[j as usize]);
                        if d2 <= reach_sq {
                            near.push((i as u32, j, d2));
                        }
                    }
                }
            }
        }
    }
    let best_sq = near.iter().map(|p| p.2).fold(f64::INFINITY, f64::min);
    if !(1e-280..=1e280).contains(&best_sq) {
        return None;
    }
    let within = best_sq * (1.0 + 1e-9);
    if within > reach_sq {
        return None;
    }
    let mut separation_m = f64::INFINITY;
    for &(i, j, d2) in &near {
        if d2 <= within {
            let (a, b) = (&vehicles[i as usize], &vehicles[j as usize]);
            separation_m = separation_m.min((a.x_m - b.x_m).hypot(a.y_m - b.y_m));
        }
    }
    // Near misses are below `limit_m`, the closest pairs at `separation_m`: keep the pairs
    // that could be either (squares a relative 1e-9 wide of their hypot).
    let keep_sq = limit_m.max(separation_m).powi(2) * (1.0 + 1e-9);
    let mut pairs: Vec<(u32, u32)> = near
        .iter()
        .filter(|p| p.2 <= keep_sq)
        .map(|p| (p.0, p.1))
        .collect();
    pairs.sort_unstable();
    Some(ClosePairs {
        separation_m,
        pairs,
    })
}

/// The minimum of `hypot` over every pair: the definition [`separation_min_m`] equals.
pub fn separation_min_m_exhaustive(vehicles: &[VehicleState]) -> f64 {
    let mut best = f64::INFINITY;
    for i in 0..vehicles.len() {
        for j in i + 1..vehicles.len() {
            let d = (vehicles[i].x_m - vehicles[j].x_m).hypot(vehicles[i].y_m - vehicles[j].y_m);
            best = best.min(d);
        }
    }
    best
}

/// The points whose cells an ignition point `p` lights: the centres of the
/// `fire.ignition_block_cells`² cells around it (cells whose centres lie within the square of
/// that side centred on `p`), or `p` itself for a block of one. Off-grid cells are skipped by
/// the grid.
fn ignition_block(sc: &Scenario, p: [f64; 2]) -> Vec<[f64; 2]> {
    let n = sc.fire.ignition_block_cells.max(1);
    if n == 1 {
        return vec![p];
    }
    let cell = sc.terrain.cell_m;
    let half = n as f64 * cell / 2.0;
    // Cells whose centre (i + 0.5)·cell lies in [p − half, p + half).
    let first = |c: f64| ((c - half) / cell - 0.5).ceil() as i64;
    let (x0, y0) = (first(p[0]), first(p[1]));
    let mut out = Vec::with_capacity((n * n) as usize);
    for j in 0..n as i64 {
        for i in 0..n as i64 {
            out.push([
                (x0 + i) as f64 * cell + 0.5 * cell,
                (y0 + j) as f64 * cell + 0.5 * cell,
            ]);
        }
    }
    out
}

/// Seeded start positions: uniform in the start region (on cell centres if
/// `start.on_cell_centres`), no two closer than `start.min_separation_m`, random headings, at
/// rest.
fn start_positions(sc: &Scenario) -> Result<Vec<VehicleState>, WorldError> {
    const TRIES_PER_UAV: usize = 10_000;
    let mut rng = SplitMix64::new(sc.seed).fork(RNG_START_POSITIONS);
    let [x0, y0, x1, y1] = sc.start.region_m;
    let sep = sc.start.min_separation_m;
    let mut out: Vec<VehicleState> = Vec::with_capacity(sc.agents);
    let cell = sc.terrain.cell_m;
    let snap = |v: f64| ((v / cell).floor() + 0.5) * cell;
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
        let (mut x, mut y) = (rng.uniform(x0, x1), rng.uniform(y0, y1));
        if sc.start.on_cell_centres {
            (x, y) = (snap(x), snap(y));
        }
        let heading = rng.uniform(-std::f64::consts::PI, std::f64::consts::PI);
        if out.iter().all(|v| (v.x_m - x).hypot(v.y_m - y) >= sep) {
            out.push(vehicle::spawn(&sc.vehicle, x, y, heading));
        }
    }
    Ok(out)
}

#[cfg(test)]
pub(crate) mod tests {
    /// The fast minimum separation equals the exhaustive one bit for bit: random swarms at
    /// every scale, ties at equal distances in different directions, coincident vehicles,
    /// tiny and huge offsets (the fallbacks), one vehicle and none.
    #[test]
    fn the_fast_minimum_separation_is_bit_for_bit_the_exhaustive_one() {
        let at = |x: f64, y: f64| VehicleState {
            x_m: x,
            y_m: y,
            ..VehicleState::default()
        };
        let mut rng = firefleet_common::rng::SplitMix64::new(7);
        let mut cases: Vec<Vec<VehicleState>> = vec![vec![], vec![at(1.0, 2.0)]];
        for n in [2usize, 3, 10, 100, 256] {
            for scale in [1e-3, 1.0, 123.456, 1e5] {
                for _ in 0..20 {
                    cases.push(
                        (0..n)
                            .map(|_| at(rng.uniform(0.0, scale), rng.uniform(0.0, scale)))
                            .collect(),
                    );
                }
            }
        }
        // Equal distances along different directions (3-4-5 and 5-0), and near-ties.
        cases.push(vec![
            at(0.0, 0.0),
            at(3.0, 4.0),
            at(10.0, 0.0),
            at(15.0, 0.0),
        ]);
        cases.push(vec![
            at(0.1, 0.2),
            at(0.4, 0.6),
            at(5.1, 0.2),
            at(5.1 + 0.5, 0.2),
        ]);
        cases.push(vec![
            at(1.0, 1.0),
            at(1.0 + 1e-12, 1.0),
            at(7.0, 7.0),
            at(7.0, 7.0 + 1e-12 * (1.0 + 1e-15)),
        ]);
        cases.push(vec![at(2.0, 2.0), at(2.0, 2.0), at(9.0, 9.0)]);
        cases.push(vec![at(0.0, 0.0), at(1e-170, 0.0), at(5.0, 5.0)]);
        cases.push(vec![at(0.0, 0.0), at(3e150, 0.0), at(-3e150, 1.0)]);
        for (k, c) in cases.iter().enumerate() {
            let (fast, slow) = (separation_min_m(c), separation_min_m_exhaustive(c));
            assert_eq!(fast.to_bits(), slow.to_bits(), "case {k}: {fast} vs {slow}");
        }
    }

    use super::*;
    use crate::fire::grid::CellState;

    /// The grid's pairs answer as all pairs do: the smallest separation to the bit, and
    /// every near miss and every pair at the smallest separation among them, in (i, j)
    /// order; swarms spread, clumped, on a line, coincident, of every size from the grid's
    /// threshold up.
    #[test]
    fn the_grid_finds_every_close_pair_and_the_exact_smallest_separation() {
        let at = |x: f64, y: f64| VehicleState {
            x_m: x,
            y_m: y,
            ..VehicleState::default()
        };
        let mut rng = firefleet_common::rng::SplitMix64::new(11);
        let mut cases: Vec<(Vec<VehicleState>, f64)> = Vec::new();
        for n in [64usize, 65, 200, 700] {
            for scale in [5.0, 60.0, 1000.0, 1e5] {
                for limit in [0.0, 1.0, 7.5] {
                    cases.push((
                        (0..n)
                            .map(|_| at(rng.uniform(0.0, scale), rng.uniform(0.0, scale)))
                            .collect(),
                        limit,
                    ));
                }
            }
            // Clumps far apart, a line, a grid of equal spacings (ties), coincident pairs.
            let clumps = (0..n)
                .map(|k| {
                    let c = (k % 3) as f64 * 5000.0;
                    at(c + rng.uniform(0.0, 3.0), c + rng.uniform(0.0, 3.0))
                })
                .collect();
            cases.push((clumps, 1.0));
            cases.push(((0..n).map(|k| at(k as f64 * 2.5, 7.0)).collect(), 1.0));
            cases.push((
                (0..n).map(|k| at((k % 8) as f64, (k / 8) as f64)).collect(),
                1.0,
            ));
            let mut dup: Vec<VehicleState> = (0..n).map(|k| at(k as f64 * 3.0, 0.0)).collect();
            dup[n - 1] = dup[0];
            cases.push((dup, 1.0));
        }
        let mut answered = 0;
        for (k, (v, limit)) in cases.iter().enumerate() {
            let Some(c) = close_pairs(v, *limit) else {
                continue;
            };
            answered += 1;
            let want = separation_min_m_exhaustive(v);
            assert_eq!(c.separation_m.to_bits(), want.to_bits(), "case {k}");
            assert!(c.pairs.windows(2).all(|w| w[0] < w[1]), "case {k}: ordered");
            for i in 0..v.len() {
                for j in i + 1..v.len() {
                    let d = (v[i].x_m - v[j].x_m).hypot(v[i].y_m - v[j].y_m);
                    if d < *limit || d == want {
                        assert!(
                            c.pairs.binary_search(&(i as u32, j as u32)).is_ok(),
                            "case {k}: pair ({i}, {j}) at {d} missing"
                        );
                    }
                }
            }
        }
        assert!(
            answered >= cases.len() * 3 / 4,
            "{answered} of {}",
            cases.len()
        );
        assert!(
            close_pairs(&vec![at(0.0, 0.0); 10], 1.0).is_none(),
            "too few"
        );
    }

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

    /// A harder world in small: 120×60 m, a river of fuel 0 at x 80–82 m, a wind shift at
    /// 30 s, two UAVs (double integrators) starting over the fire, tanks of 10 cells, two
    /// bases.
    pub(crate) fn harder(seed: u64) -> Scenario {
        let mut sc = preset("paper-suppress-single", seed);
        sc.agents = 2;
        sc.terrain.width_m = 120.0;
        sc.terrain.height_m = 60.0;
        sc.duration_s = 120.0;
        sc.fire.ignitions = vec![[40.0, 30.0]];
        sc.fire.head_rate_mps = 0.3;
        sc.fire.wind_speed_mps = 2.0;
        sc.fire.wind_dir_deg = 90.0;
        sc.fire.residence_s = 60.0;
        sc.fire.preburn_s = 40.0;
        sc.fire.wind_schedule = vec![WindChange {
            at_s: 30.0,
            speed_mps: 3.0,
            dir_deg: 45.0,
        }];
        sc.vehicle.model = firefleet_common::scenario::VehicleModel::DoubleIntegrator;
        sc.vehicle.max_speed_mps = 5.0;
        sc.vehicle.tank_cells = 10;
        sc.vehicle.refill_s = 2.0;
        sc.vehicle.suppress_radius_m = 6.0;
        sc.start.region_m = [38.0, 28.0, 42.0, 32.0];
        sc.start.min_separation_m = 1.0;
        sc.bases = vec![
            firefleet_common::scenario::Base { x_m: 5.0, y_m: 5.0 },
            firefleet_common::scenario::Base {
                x_m: 115.0,
                y_m: 55.0,
            },
        ];
        let row: String = (0..24)
            .map(|ix| if ix == 16 { "0" } else { "1" })
            .collect::<Vec<_>>()
            .join(" ");
        let text = format!(
            "ncols 24\nnrows 12\nxllcorner 0\nyllcorner 0\ncellsize 5\n{}",
            format!("{row}\n").repeat(12)
        );
        sc.set_fuel_map_text("river.asc", &text).unwrap();
        sc.validate().unwrap();
        sc
    }

    /// Commands flying every vehicle toward `goal` (a damped spring, capped).
    fn toward(w: &World, goal: [f64; 2]) -> Vec<Option<Control>> {
        w.vehicles()
            .iter()
            .map(|v| {
                let (ex, ey) = (goal[0] - v.x_m, goal[1] - v.y_m);
                Some(Control {
                    ux_mps2: (0.5 * ex - 1.5 * v.vx_mps).clamp(-5.0, 5.0),
                    uy_mps2: (0.5 * ey - 1.5 * v.vy_mps).clamp(-5.0, 5.0),
                })
            })
            .collect()
    }

    /// A tank empties over the fire (each UAV puts out exactly its load, then nothing), and
    /// refills at a base after `refill_s` there: the refill is counted and reported once.
    #[test]
    fn a_tank_empties_over_the_fire_and_refills_at_a_base() {
        let sc = harder(1);
        let mut w = World::new(&sc).unwrap();
        assert_eq!(w.tank_left(), &[10, 10], "every UAV starts full");
        let hover = |w: &World| toward(w, [40.0, 30.0]);
        let c = hover(&w);
        w.step(&c);
        assert_eq!(w.tank_left(), &[0, 0], "two loads put out at once");
        assert_eq!(w.suppressant_used_cells(), 20);
        assert_eq!(w.last_record().suppressant_left_cells, Some(0));
        let Fire::Grid(g) = w.fire() else { panic!() };
        let put_out = g.suppressed_count();
        assert_eq!(put_out, 20);
        for _ in 0..20 {
            let c = hover(&w);
            w.step(&c);
            assert!(w.take_refills().is_empty());
        }
        let Fire::Grid(g) = w.fire() else { panic!() };
        assert_eq!(
            g.suppressed_count(),
            put_out,
            "an empty tank puts out nothing"
        );
        // To the south-west base, and wait there.
        let mut refills = Vec::new();
        for _ in 0..600 {
            let c = toward(&w, [5.0, 5.0]);
            w.step(&c);
            refills.extend(w.take_refills());
        }
        assert_eq!(w.refills(), 2, "{refills:?}");
        assert_eq!(refills.len(), 2);
        assert!(refills.iter().all(|r| r.base == 0));
        assert_eq!(w.tank_left(), &[10, 10]);
        // Refilled only after refill_s at the base: 20 ticks within its 6 m.
        let first = refills.iter().map(|r| r.tick).min().unwrap();
        assert!(first > 21 + 20, "refill at tick {first}");
    }

    /// The river never burns and nothing east of it does, through a wind shift pushing the
    /// fire at it; the shift happens (the rates change at 30 s).
    #[test]
    fn a_restored_world_that_does_not_fit_its_scenario_is_named() {
        let sc = Scenario::preset("paper-suppress-single").unwrap();
        let w = World::new(&sc).unwrap();
        assert_eq!(w.check_restored(&sc), Ok(()));
        let mut other = sc.clone();
        other.seed += 1;
        assert!(
            w.check_restored(&other)
                .unwrap_err()
                .contains("another scenario")
        );
        let mut grafted = World::new(&sc).unwrap();
        grafted.vehicles.push(grafted.vehicles[0]);
        assert!(
            grafted
                .check_restored(&sc)
                .unwrap_err()
                .contains("11 vehicles for 10")
        );
        let mut grafted = World::new(&sc).unwrap();
        grafted.suppress_credit.pop();
        assert!(
            grafted
                .check_restored(&sc)
                .unwrap_err()
                .contains("suppression credits")
        );
        let mut grafted = World::new(&sc).unwrap();
        grafted.fire = Fire::Static(grafted.front);
        assert!(
            grafted
                .check_restored(&sc)
                .unwrap_err()
                .contains("another model")
        );
    }

    #[test]
    fn the_river_holds_through_a_wind_shift() {
        let mut sc = harder(2);
        sc.vehicle.suppress_radius_m = 0.0;
        sc.duration_s = 400.0;
        let mut w = World::new(&sc).unwrap();
        let before = *w.fire_rates();
        while !w.is_done() {
            let c = toward(&w, [10.0, 50.0]);
            w.step(&c);
            if w.sim_time_s() > 30.05 {
                assert_ne!(*w.fire_rates(), before, "the wind changed at 30 s");
            }
        }
        let Fire::Grid(g) = w.fire() else { panic!() };
        for iy in 0..60u32 {
            for ix in 80..120u32 {
                let st = g.state(ix, iy);
                if ix < 85 {
                    assert_eq!(st, CellState::Unburnable, "({ix},{iy})");
                } else {
                    assert_eq!(st, CellState::Unburnt, "({ix},{iy}) beyond the river");
                }
            }
        }
        assert!(
            (0..60u32).any(|iy| g.state(79, iy) != CellState::Unburnt),
            "fire reached it"
        );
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
