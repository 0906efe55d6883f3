//! The world's pure core: fire, vehicles and time, stepped by commands.
//!
//! `World` never reads a clock and never does IPC: the in-process run and the world process
//! drive the same `step`, which is why their trajectories agree bit for bit. One tick is:
//! integrate every vehicle under its command (or the failsafe brake), advance sim time, let
//! the live UAVs put out the cells beneath them, advance the fire when a fire step falls due,
//! refit the front (track), and measure (Ψ, separation, front fit) and hash the new state.

use firefleet_agent::control::{self, Observation, PsiParts};
use firefleet_common::rng::SplitMix64;
use firefleet_common::scenario::{FireModel, Scenario, Task};
use firefleet_common::{CellIndex, Control, FrontEllipse, VehicleState};
use sha2::{Digest, Sha256};

use crate::fire::envelope::EnvelopeFront;
use crate::fire::grid::FireGrid;
use crate::fire::spread::SpreadRates;
use crate::geometry::{self, FrontFit};
use crate::{fit, vehicle};

/// Largest |u| a command may ask for when the scenario sets no acceleration limit: beyond
/// 10⁶ m/s² a command is garbage from a misbehaving agent, not control.
pub const ABS_MAX_ACCEL_MPS2: f64 = 1.0e6;

/// Purpose tags for the run's random streams (see [`SplitMix64::fork`]).
pub const RNG_START_POSITIONS: u64 = 1;

/// Why the world refused a command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Reject {
    #[error("command is not finite")]
    NotFinite,
    #[error("command exceeds the acceleration limit")]
    OutOfRange,
}

/// The fire, in whichever model the scenario asks for.
#[derive(Debug)]
pub enum Fire {
    Grid(Box<FireGrid>),
    Envelope(EnvelopeFront),
    Static(FrontEllipse),
}

/// What one tick measured; one row of `ticks.csv`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TickRecord {
    pub tick: u64,
    pub sim_time_s: f64,
    pub burning_cells: usize,
    pub affected_cells: usize,
    pub psi: PsiParts,
    /// ∂U/∂t by finite difference of U over the tick (positions held: the fire's part).
    pub du_dt: f64,
    pub separation_min_m: f64,
    /// Track task only.
    pub front: Option<FrontFit>,
    /// Vehicles flown by the failsafe this tick (missing, late or rejected command).
    pub failsafe: usize,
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

pub struct World {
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
    separation_min_m: f64,
    hasher: Sha256,
    last: TickRecord,
    /// Per UAV: cells it may still put out this tick under `suppress_rate_cells_per_s`
    /// (fractional credit carries over, capped at one tick's worth plus one cell).
    suppress_credit: Vec<f64>,
}

impl World {
    /// Builds the world at sim time 0: the fire has burnt freely for `preburn_s`, the UAVs
    /// sit at rest at seeded random positions.
    pub fn new(sc: &Scenario) -> Result<Self, WorldError> {
        let rates = SpreadRates::from_fire(&sc.fire);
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
                while t < sc.fire.preburn_s {
                    t = (t + sc.fire.step_s).min(sc.fire.preburn_s);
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
                while t < sc.fire.preburn_s {
                    let dt = sc.fire.step_s.min(sc.fire.preburn_s - t);
                    f.step(&rates, dt);
                    t += dt;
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
            separation_min_m: f64::INFINITY,
            hasher: Sha256::new(),
            last: TickRecord::default(),
            suppress_credit: vec![0.0; sc.agents],
        };
        w.refresh_front();
        w.hash_state();
        w.last = w.measure(0);
        w.separation_min_m = w.last.separation_min_m;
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
    /// Burning cells (suppress task), the slice broadcast to the agents.
    pub fn burning(&self) -> &[CellIndex] {
        match &self.fire {
            Fire::Grid(g) => g.burning(),
            _ => &[],
        }
    }
    /// The record of the last tick (or of the start).
    pub fn last_record(&self) -> &TickRecord {
        &self.last
    }
    pub fn fire_out_time_s(&self) -> Option<f64> {
        self.fire_out_tick.map(|k| k as f64 * self.sc.dt_s)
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

    /// Marks an agent's vehicle as flown by its agent (true) or by the failsafe (false);
    /// the flag goes out in the next broadcast's alive mask.
    pub fn set_alive(&mut self, id: usize, alive: bool) {
        self.alive[id] = alive;
    }

    /// The run is over: duration reached, or (suppress) the fire is out.
    pub fn is_done(&self) -> bool {
        self.tick >= self.sc.ticks() || self.fire_out_tick.is_some()
    }

    /// What agent `id` observes now: exactly what the world broadcasts.
    pub fn observation(&self, id: usize) -> Observation<'_> {
        Observation {
            id,
            vehicles: &self.vehicles,
            alive: &self.alive,
            front: self.front,
            burning: self.burning(),
            cell_m: self.sc.terrain.cell_m,
        }
    }

    /// Checks one agent's command before it may touch the dynamics.
    pub fn validate(&self, u: Control) -> Result<Control, Reject> {
        if !u.is_finite() {
            return Err(Reject::NotFinite);
        }
        let limit = if self.sc.vehicle.max_accel_mps2 > 0.0 {
            self.sc.vehicle.max_accel_mps2 * (1.0 + 1e-9)
        } else {
            ABS_MAX_ACCEL_MPS2
        };
        if u.ux_mps2.hypot(u.uy_mps2) > limit {
            return Err(Reject::OutOfRange);
        }
        Ok(u)
    }

    /// Advances one tick. `commands[i]` is agent i's validated command for this tick, or
    /// `None` (missing, late, rejected, dead): that vehicle gets the failsafe brake.
    pub fn step(&mut self, commands: &[Option<Control>]) -> &TickRecord {
        assert_eq!(
            commands.len(),
            self.vehicles.len(),
            "one command slot per vehicle"
        );
        assert!(!self.is_done(), "step after the run ended");
        let u_before = self.last.psi.u;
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
        self.tick += 1;
        let fire_t_s = self.sc.fire.preburn_s + self.sim_time_s();
        let radius_m = self.sc.vehicle.suppress_radius_m;
        let rate = self.sc.vehicle.suppress_rate_cells_per_s;
        let per_tick = rate * self.sc.dt_s;
        match &mut self.fire {
            Fire::Grid(g) => {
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
                if self.tick.is_multiple_of(self.fire_step_ticks) {
                    g.advance_to(fire_t_s);
                }
                if g.is_out() && self.fire_out_tick.is_none() {
                    self.fire_out_tick = Some(self.tick);
                }
            }
            Fire::Envelope(f) => {
                if self.tick.is_multiple_of(self.fire_step_ticks) {
                    f.step(&self.rates, self.fire_step_ticks as f64 * self.sc.dt_s);
                }
            }
            Fire::Static(_) => {}
        }
        if self.tick.is_multiple_of(self.fire_step_ticks) {
            self.refresh_front();
        }
        self.hash_state();
        let mut rec = self.measure(failsafe);
        rec.du_dt = (rec.psi.u - u_before) / self.sc.dt_s;
        self.separation_min_m = self.separation_min_m.min(rec.separation_min_m);
        self.last = rec;
        &self.last
    }

    /// Hex SHA-256 over every vehicle state of every tick so far.
    pub fn trajectory_sha256(&self) -> String {
        let digest = self.hasher.clone().finalize();
        digest.iter().map(|b| format!("{b:02x}")).collect()
    }

    fn refresh_front(&mut self) {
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

    /// Canonical bytes: tick, then per vehicle its seven f64 fields and the alive flag, all
    /// little-endian, so the hash is the same on every run of the same trajectory.
    fn hash_state(&mut self) {
        self.hasher.update(self.tick.to_le_bytes());
        for (v, a) in self.vehicles.iter().zip(&self.alive) {
            for x in v.fields() {
                self.hasher.update(x.to_le_bytes());
            }
            self.hasher.update([*a as u8]);
        }
    }

    fn measure(&self, failsafe: usize) -> TickRecord {
        let psi = control::psi_parts(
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
        TickRecord {
            tick: self.tick,
            sim_time_s: self.sim_time_s(),
            burning_cells,
            affected_cells,
            psi,
            du_dt: 0.0,
            separation_min_m: separation_min_m(&self.vehicles),
            front,
            failsafe,
        }
    }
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
