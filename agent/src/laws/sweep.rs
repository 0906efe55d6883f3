//! `sweep`: a decentralized law that splits the swarm among the fires and sweeps each fire's
//! burning cells, instead of descending the paper's b·ln r potential.
//!
//! Every UAV computes, from its own observation only (the broadcast states and alive mask,
//! the burning cells), the same three things, and then flies its own part:
//!
//! 1. **Tiles and fires.** The burning cells are binned into square tiles a UAV covers from
//!    their centroid (side 0.7·R, R the suppression radius), and the tiles into fires
//!    (connected within two tiles).
//! 2. **Who goes to which fire.** Each fire gets a quota of the live UAVs proportional to its
//!    burning cells (D'Hondt, at least one each while there are UAVs enough), and the UAVs
//!    are matched to fires greedily by distance. The paper's swarm stays between fires;
//!    here a fire far away gets its own UAV.
//! 3. **Which part of the fire.** Within a fire, each tile belongs to the nearest UAV sent
//!    there (a Voronoi split), and a UAV flies at full speed to the nearest tile of its own;
//!    with none of its own, to the tile where it is least outdone.
//!
//! The command tracks the velocity toward the target with time constant `TAU_S`, plus a push
//! away from every vehicle it would pass too close to (`docs/eval.md` §2, step 5): each
//! pair's closest approach over the next `HORIZON_S` is predicted from the velocity wanted
//! and the other's heard velocity, and a predicted miss inside the clearance pushes both
//! apart, the harder the closer and the sooner. Empty UAVs park on slots of their own around a
//! base instead of on the base's point, and a UAV that follows another while searching stops
//! short of it.
//!
//! Deterministic and stateless: the output is a pure function of the observation (every
//! loop in index order, ties by index, no hash maps); the law's fields are scratch buffers
//! rebuilt every tick, so a restarted agent or a restored world replays it exactly.
//!
//! **Finite tanks** (`vehicle.tank_cells`): a UAV whose tank is empty flies to the base that
//! costs least on the way back to the fire — its distance to the base plus the base's to the
//! nearest burning tile it sees — brakes onto it and holds there until the world has refilled
//! it; then it fights again. A UAV that sees nothing burning tops its tank up the same way.
//! **Wind shifts** (`[[fire.wind_schedule]]`): the rim's threat is reckoned with the wind that
//! blows at the observation's sim time.
//!
//! Track task: the paper's law (the growing front's spacing is its own problem).

use firefleet_common::scenario::{FireModel, Gains, Task, WindChange};
use firefleet_common::{Control, Scenario};

use crate::controller::{Controller, LawInfo, Observation};
use crate::laws::lattice_traffic::Traffic;
use crate::laws::paper;

pub const INFO: LawInfo = LawInfo {
    name: "sweep",
    description: "splits the swarm among the fires (quota by size, matched by distance) and sweeps each fire's burning cells in a Voronoi split, at full speed",
    recommended: true,
    make: |sc| Box::new(SweepLaw::new(sc)),
};

/// Variants under comparison (development only).
pub const VARIANTS: &[LawInfo] = &[
    LawInfo {
        name: "sweep-nosplit",
        description: "sweep without the split among fires: one Voronoi split of every rim",
        recommended: false,
        make: |sc| {
            Box::new(SweepLaw::with(
                sc,
                Params {
                    split: false,
                    ..PARAMS
                },
            ))
        },
    },
    LawInfo {
        name: "sweep-plain",
        description: "sweep, nearest tile first, fires by burning cells",
        recommended: false,
        make: |sc| {
            Box::new(SweepLaw::with(
                sc,
                Params {
                    rim_first: false,
                    head: 0.0,
                    demand_by_rim: false,
                    split: true,
                },
            ))
        },
    },
    LawInfo {
        name: "sweep-head1",
        description: "sweep, rim first, head weight 1",
        recommended: false,
        make: |sc| {
            Box::new(SweepLaw::with(
                sc,
                Params {
                    head: 1.0,
                    ..PARAMS
                },
            ))
        },
    },
    LawInfo {
        name: "sweep-head3",
        description: "sweep, rim first, head weight 3",
        recommended: false,
        make: |sc| {
            Box::new(SweepLaw::with(
                sc,
                Params {
                    head: 3.0,
                    ..PARAMS
                },
            ))
        },
    },
    LawInfo {
        name: "sweep-rimcells",
        description: "sweep, rim first, fires by burning cells",
        recommended: false,
        make: |sc| {
            Box::new(SweepLaw::with(
                sc,
                Params {
                    demand_by_rim: false,
                    ..PARAMS
                },
            ))
        },
    },
];

/// Velocity tracking time constant.
const TAU_S: f64 = 0.5;
/// Speed when the scenario sets no limit.
const DEFAULT_SPEED_MPS: f64 = 5.0;
/// Tiles within this many tiles (Chebyshev) belong to one fire.
const LINK_TILES: i64 = 2;
const NONE: u32 = u32::MAX;
/// Another UAV not heard for this long is left out of the split (its share is taken over).
const STALE_S: f64 = 20.0;
/// A state heard a while ago is carried on at its velocity for at most this long.
const COAST_S: f64 = 3.0;
/// An empty UAV brakes onto its base within this many tiles of it.
const BRAKE_TILES: f64 = 1.0;
/// How far ahead a pair's closest approach is predicted: about three times the velocity's
/// time constant, the time a push needs to take effect.
const HORIZON_S: f64 = 2.0;
/// A predicted conflict this close in time (or now) outranks the goal: for that tick the UAV
/// flies the push alone (without it, a UAV whose target lies behind another flew into it).
const IMMINENT_S: f64 = 0.5;
/// The push's strength, in units of the top speed, is at most this.
const PUSH_MAX: f64 = 4.0;
/// The clearance the law keeps, in units of `safety.min_separation_m` (at least the old
/// safety distance `safe_m`).
const CLEAR_PER_MIN_SEP: f64 = 2.5;
/// Parking slots around a base: on a ring at this fraction of the suppression radius (the
/// refill radius), one clearance apart.
const SLOT_REACH: f64 = 0.7;
/// On the lattice, a UAV whose goal a mate is this many cells nearer waits this many cells
/// off it (`frontier`'s rule as well).
const LATTICE_WAIT_CELLS: f64 = 2.0;

/// The law's choices (one set per registered variant while they are compared).
#[derive(Clone, Copy, Debug)]
pub struct Params {
    /// Target the fire's outer rim (where it spreads) before its interior.
    pub rim_first: bool,
    /// How much the head is preferred: a rim tile's cost is d·(1 + head·(1 − threat)).
    pub head: f64,
    /// Fires are given UAVs by their rim's threat (else by their burning cells).
    pub demand_by_rim: bool,
    /// Split the swarm among the fires (else one Voronoi split over every fire's tiles).
    pub split: bool,
}

pub const PARAMS: Params = Params {
    rim_first: true,
    head: 0.0,
    demand_by_rim: true,
    split: true,
};

/// The fire's spread model as a UAV carries it (design.md §3): Anderson's length-to-breadth
/// ratio from the wind, the head-to-back ratio, and the Huygens wavelet's radius per second
/// in a direction ψ from the direction of maximum spread, as a fraction of the head rate.
#[derive(Clone, Copy, Debug)]
struct Spread {
    /// Unit vector of maximum spread (x east, y north).
    dir: [f64; 2],
    a: f64,
    b: f64,
    c: f64,
}

impl Spread {
    fn new(wind_mps: f64, dir_deg: f64) -> Self {
        let u = wind_mps.clamp(0.0, 8.0);
        let lb = (0.936 * (0.2566 * u).exp() + 0.461 * (-0.1548 * u).exp() - 0.397).max(1.0);
        let sq = (lb * lb - 1.0).max(0.0).sqrt();
        let hb = (lb + sq) / (lb - sq);
        let back = 1.0 / hb;
        let b = 0.5 * (1.0 + back);
        let t = dir_deg.to_radians();
        Spread {
            dir: [t.sin(), t.cos()],
            a: b / lb,
            b,
            c: 0.5 * (1.0 - back),
        }
    }

    /// Spread rate outward along the unit vector `e`, over the head rate (1 at the head).
    fn threat(&self, e: [f64; 2]) -> f64 {
        let co = (e[0] * self.dir[0] + e[1] * self.dir[1]).clamp(-1.0, 1.0);
        let si2 = (1.0 - co * co).max(0.0);
        let (a, b, c) = (self.a, self.b, self.c);
        let ss = si2 / (a * a) + co * co / (b * b);
        let k = c * co / (b * b);
        let disc = k * k + ss * (1.0 - c * c / (b * b));
        (k + disc.max(0.0).sqrt()) / ss
    }
}

#[derive(Clone, Copy, Debug)]
struct Tile {
    idx: u32,
    sum_ix: u64,
    sum_iy: u64,
    x: f64,
    y: f64,
    cells: u32,
    fire: u32,
    /// On the fire's outer rim (no burning tile farther out from the fire's centre).
    rim: bool,
    /// Outward spread rate over the head rate (rim tiles).
    threat: f64,
}

pub struct SweepLaw {
    params: Params,
    /// The spread model under the wind that blows now (see `wind_at`).
    spread: Spread,
    /// The wind at the start, and its changes.
    wind0: (f64, f64),
    wind_schedule: Vec<WindChange>,
    task: Task,
    gains: Gains,
    v_max: f64,
    tile_m: f64,
    cols: usize,
    rows: usize,
    /// The clearance kept from every other vehicle (`CLEAR_PER_MIN_SEP`).
    clear_m: f64,
    /// Inside this the push is at its strongest: half the near-miss distance.
    hard_m: f64,
    /// Offsets of the parking slots from a base's point; UAV `id` takes slot
    /// `id % len` (distinct for every UAV while there are slots enough).
    slots: Vec<[f64; 2]>,
    // Scratch, rebuilt every tick.
    slot: Vec<u32>,
    tiles: Vec<Tile>,
    live: Vec<usize>,
    /// Where each of `live` is reckoned to be.
    seen: Vec<[f64; 2]>,
    dt_s: f64,
    /// `sensing.range_m` (0: every burning cell is seen): a UAV may see nothing while fire
    /// burns elsewhere.
    sensing_m: f64,
    suppress_m: f64,
    centre: [f64; 2],
    /// On the lattice (`fire.model = "lattice"`): king's moves by its traffic rules instead of
    /// free flight with the push (`docs/eval.md` §2 step 9).
    lattice: Option<Traffic>,
    /// This tick's [`SweepLaw::target`] margin: how much nearer a mate is to its goal.
    outdone_m: f64,
}

impl SweepLaw {
    pub fn new(sc: &Scenario) -> Self {
        Self::with(sc, PARAMS)
    }

    pub fn with(sc: &Scenario, params: Params) -> Self {
        let r = sc.vehicle.suppress_radius_m;
        let cell = sc.terrain.cell_m;
        let tile_m = (0.7 * r).max(cell);
        let cols = (sc.terrain.width_m / tile_m).ceil().max(1.0) as usize;
        let rows = (sc.terrain.height_m / tile_m).ceil().max(1.0) as usize;
        let safe_m = (r / 3.0).clamp(1.5, 4.0);
        let min_sep = sc.safety.min_separation_m;
        let clear_m = safe_m.max(CLEAR_PER_MIN_SEP * min_sep);
        let v_max = if sc.vehicle.max_speed_mps > 0.0 {
            sc.vehicle.max_speed_mps
        } else {
            DEFAULT_SPEED_MPS
        };
        SweepLaw {
            params,
            spread: Spread::new(sc.fire.wind_speed_mps, sc.fire.wind_dir_deg),
            wind0: (sc.fire.wind_speed_mps, sc.fire.wind_dir_deg),
            wind_schedule: sc.fire.wind_schedule.clone(),
            task: sc.task,
            gains: sc.control.clone(),
            v_max,
            tile_m,
            cols,
            rows,
            clear_m,
            hard_m: 0.5 * min_sep,
            slots: parking_slots(clear_m, SLOT_REACH * r),
            slot: vec![NONE; cols * rows],
            tiles: Vec::new(),
            live: Vec::new(),
            seen: Vec::new(),
            dt_s: sc.dt_s,
            sensing_m: sc.sensing.range_m,
            suppress_m: r,
            centre: [0.5 * sc.terrain.width_m, 0.5 * sc.terrain.height_m],
            lattice: (sc.fire.model == FireModel::Lattice).then(|| Traffic::new(sc)),
            outdone_m: 0.0,
        }
    }

    /// Bins the burning cells into tiles (sorted by tile index) and numbers the fires.
    fn build_tiles(&mut self, obs: &Observation) -> usize {
        for t in &self.tiles {
            self.slot[t.idx as usize] = NONE;
        }
        self.tiles.clear();
        let (cols, rows) = (self.cols, self.rows);
        for c in obs.burning {
            let [x, y] = c.centre_m(obs.cell_m);
            let tx = ((x / self.tile_m) as usize).min(cols - 1);
            let ty = ((y / self.tile_m) as usize).min(rows - 1);
            let idx = ty * cols + tx;
            let s = self.slot[idx];
            if s == NONE {
                self.slot[idx] = self.tiles.len() as u32;
                self.tiles.push(Tile {
                    idx: idx as u32,
                    sum_ix: c.ix as u64,
                    sum_iy: c.iy as u64,
                    x: 0.0,
                    y: 0.0,
                    cells: 1,
                    fire: NONE,
                    rim: true,
                    threat: 1.0,
                });
            } else {
                let t = &mut self.tiles[s as usize];
                t.sum_ix += c.ix as u64;
                t.sum_iy += c.iy as u64;
                t.cells += 1;
            }
        }
        self.tiles.sort_by_key(|t| t.idx);
        for (k, t) in self.tiles.iter_mut().enumerate() {
            // Integer sums: the centroid does not depend on the order of the cells.
            t.x = (t.sum_ix as f64 / t.cells as f64 + 0.5) * obs.cell_m;
            t.y = (t.sum_iy as f64 / t.cells as f64 + 0.5) * obs.cell_m;
            self.slot[t.idx as usize] = k as u32;
        }
        // Fires: connected components, tiles within LINK_TILES of each other.
        let mut fires = 0u32;
        let mut stack: Vec<usize> = Vec::new();
        for start in 0..self.tiles.len() {
            if self.tiles[start].fire != NONE {
                continue;
            }
            self.tiles[start].fire = fires;
            stack.push(start);
            while let Some(k) = stack.pop() {
                let idx = self.tiles[k].idx as usize;
                let (tx, ty) = ((idx % cols) as i64, (idx / cols) as i64);
                for dy in -LINK_TILES..=LINK_TILES {
                    for dx in -LINK_TILES..=LINK_TILES {
                        let (nx, ny) = (tx + dx, ty + dy);
                        if nx < 0 || ny < 0 || nx >= cols as i64 || ny >= rows as i64 {
                            continue;
                        }
                        let s = self.slot[ny as usize * cols + nx as usize];
                        if s != NONE && self.tiles[s as usize].fire == NONE {
                            self.tiles[s as usize].fire = fires;
                            stack.push(s as usize);
                        }
                    }
                }
            }
            fires += 1;
        }
        self.find_rims(fires as usize);
        fires as usize
    }

    /// Marks each fire's rim: per angular sector around the fire's centre, the tiles within
    /// one tile of the farthest one. A fire grows outward from its ignition, so its rim is
    /// where it spreads; what lies inside burns out by itself.
    fn find_rims(&mut self, fires: usize) {
        let mut centre = vec![[0.0f64; 3]; fires];
        for t in &self.tiles {
            let c = &mut centre[t.fire as usize];
            let w = t.cells as f64;
            c[0] += w * t.x;
            c[1] += w * t.y;
            c[2] += w;
        }
        for c in &mut centre {
            c[0] /= c[2];
            c[1] /= c[2];
        }
        let mut reach = vec![0.0f64; fires];
        for t in &self.tiles {
            let c = centre[t.fire as usize];
            let r = (t.x - c[0]).hypot(t.y - c[1]);
            let e = &mut reach[t.fire as usize];
            *e = e.max(r);
        }
        const MAX_SECTORS: usize = 256;
        let sectors: Vec<usize> = reach
            .iter()
            .map(|r| {
                ((std::f64::consts::TAU * r / self.tile_m).round() as usize).clamp(8, MAX_SECTORS)
            })
            .collect();
        let mut far = vec![0.0f64; fires * MAX_SECTORS];
        let sector = |x: f64, y: f64, n: usize| -> usize {
            let a = y.atan2(x) + std::f64::consts::PI;
            ((a / std::f64::consts::TAU * n as f64) as usize).min(n - 1)
        };
        for t in &self.tiles {
            let f = t.fire as usize;
            let c = centre[f];
            let (dx, dy) = (t.x - c[0], t.y - c[1]);
            let k = f * MAX_SECTORS + sector(dx, dy, sectors[f]);
            far[k] = far[k].max(dx.hypot(dy));
        }
        for t in &mut self.tiles {
            let f = t.fire as usize;
            let c = centre[f];
            let (dx, dy) = (t.x - c[0], t.y - c[1]);
            let r = dx.hypot(dy);
            if reach[f] < 2.0 * self.tile_m {
                t.rim = true;
            } else {
                let k = f * MAX_SECTORS + sector(dx, dy, sectors[f]);
                t.rim = r >= far[k] - self.tile_m;
            }
            t.threat = if r > 1e-9 {
                self.spread.threat([dx / r, dy / r])
            } else {
                1.0
            };
        }
    }

    /// The wind (speed, direction) that blows at sim time `t_s`: the latest change at or
    /// before it, else the scenario's.
    fn wind_at(&self, t_s: f64) -> (f64, f64) {
        let mut best: Option<&WindChange> = None;
        for w in &self.wind_schedule {
            if w.at_s <= t_s && best.is_none_or(|b| w.at_s >= b.at_s) {
                best = Some(w);
            }
        }
        best.map_or(self.wind0, |w| (w.speed_mps, w.dir_deg))
    }

    /// The point this UAV flies to (`None`: nothing burns in view).
    pub fn aim(&mut self, obs: &Observation) -> Option<[f64; 2]> {
        if !self.wind_schedule.is_empty() {
            let (u, dir) = self.wind_at(obs.sim_time_s);
            self.spread = Spread::new(u, dir);
        }
        self.outdone_m = 0.0;
        let fires = self.build_tiles(obs);
        if fires == 0 {
            return None;
        }
        self.live.clear();
        self.seen.clear();
        for j in 0..obs.vehicles.len() {
            if let Some(p) = self.seen_at(obs, j) {
                self.live.push(j);
                self.seen.push(p);
            }
        }
        let (p, outdone_m) = self.target(obs, fires)?;
        self.outdone_m = outdone_m;
        Some(p)
    }

    /// The base an empty UAV at `q` goes to: the one with the least distance to it plus its
    /// distance on to the nearest burning tile (this tick's tiles; ties: the lower index).
    fn base_for(&self, obs: &Observation, q: [f64; 2]) -> Option<[f64; 2]> {
        let mut best: Option<(f64, [f64; 2])> = None;
        for b in obs.bases {
            let p = [b.x_m, b.y_m];
            let back = self
                .tiles
                .iter()
                .map(|t| (t.x - p[0]).hypot(t.y - p[1]))
                .fold(f64::INFINITY, f64::min);
            let back = if back.is_finite() { back } else { 0.0 };
            let c = (p[0] - q[0]).hypot(p[1] - q[1]) + back;
            if best.is_none_or(|x| c < x.0) {
                best = Some((c, p));
            }
        }
        best.map(|b| b.1)
    }

    /// To a base and hold on it: full speed, braking within `BRAKE_TILES` tiles of it.
    fn to_base(&self, q: [f64; 2], base: [f64; 2]) -> [f64; 2] {
        let (dx, dy) = (base[0] - q[0], base[1] - q[1]);
        let d = dx.hypot(dy);
        if d < 1e-9 {
            return [0.0, 0.0];
        }
        let v = self.v_max * (d / (BRAKE_TILES * self.tile_m)).min(1.0);
        [v * dx / d, v * dy / d]
    }

    fn suppress(&mut self, obs: &Observation) -> Control {
        let me = obs.me();
        let q = me.pos();
        let target = self.aim(obs);
        // A tank that is empty (or not full, with nothing in view to fight) goes to a base.
        let refill = obs.tank.is_some_and(|t| {
            t.left_cells == 0 || (target.is_none() && t.left_cells < t.capacity_cells)
        });
        if let Some(traffic) = self.lattice.as_mut() {
            traffic.update(obs);
        }
        if refill && let Some(base) = self.base_for(obs, q) {
            if let Some(traffic) = &self.lattice {
                return traffic.refill_at(obs, base, self.dt_s);
            }
            let s = self.slots[obs.id % self.slots.len()];
            let mut want = self.to_base(q, [base[0] + s[0], base[1] + s[1]]);
            self.avoid(obs, &mut want);
            return Control {
                ux_mps2: (want[0] - me.vx_mps) / TAU_S,
                uy_mps2: (want[1] - me.vy_mps) / TAU_S,
            };
        }
        let goal = match target {
            Some(p) => Some((p, 0.0)),
            None => self.search(obs),
        };
        if let Some(traffic) = &self.lattice {
            // A UAV whose goal is a mate's by more than `LATTICE_WAIT_CELLS` waits that far
            // off it: a swarm packed around a small fire would wall in those of it that must
            // fly out to refill.
            let wait_m = LATTICE_WAIT_CELLS * self.tile_m;
            return match goal {
                Some((p, _))
                    if self.outdone_m > wait_m
                        && (p[0] - q[0]).abs().max((p[1] - q[1]).abs()) <= wait_m + 1e-9 =>
                {
                    traffic.idle(obs, self.dt_s)
                }
                Some((p, _)) => traffic.toward(obs, p, self.dt_s),
                None => traffic.idle(obs, self.dt_s),
            };
        }
        let mut want = match goal {
            Some(([tx, ty], short_m)) => {
                let (dx, dy) = (tx - q[0], ty - q[1]);
                let d = dx.hypot(dy);
                // Full speed; to stop `short_m` off the goal, braking over the tile before.
                let v = if short_m == 0.0 {
                    self.v_max
                } else {
                    self.v_max * ((d - short_m) / self.tile_m).clamp(0.0, 1.0)
                };
                if d > 1e-9 && v > 0.0 {
                    [v * dx / d, v * dy / d]
                } else {
                    [0.0, 0.0]
                }
            }
            None => [0.0, 0.0],
        };
        self.avoid(obs, &mut want);
        Control {
            ux_mps2: (want[0] - me.vx_mps) / TAU_S,
            uy_mps2: (want[1] - me.vy_mps) / TAU_S,
        }
    }

    /// With a sensing range and nothing in view: toward the nearest other UAV that is away
    /// from the bases and more than half the sensing range off (it is likely at a fire, or on
    /// its way to one), stopping two clearances short of it; with none, to the terrain's
    /// centre; there it waits. Stateless, like the rest: what the UAV does is a function of
    /// what it observes now. Returns the goal and how far short of it to stop.
    fn search(&self, obs: &Observation) -> Option<([f64; 2], f64)> {
        if self.sensing_m <= 0.0 {
            return None;
        }
        let q = obs.me().pos();
        let at_base = |p: [f64; 2]| {
            obs.bases
                .iter()
                .any(|b| (b.x_m - p[0]).hypot(b.y_m - p[1]) <= self.suppress_m)
        };
        let mut best: Option<(f64, [f64; 2])> = None;
        for j in 0..obs.vehicles.len() {
            if j == obs.id {
                continue;
            }
            let Some(p) = self.seen_at(obs, j) else {
                continue;
            };
            let d = (p[0] - q[0]).hypot(p[1] - q[1]);
            if d > 0.5 * self.sensing_m && !at_base(p) && best.is_none_or(|b| d < b.0) {
                best = Some((d, p));
            }
        }
        if let Some((_, p)) = best {
            return Some((p, 2.0 * self.clear_m));
        }
        let c = self.centre;
        ((c[0] - q[0]).hypot(c[1] - q[1]) > self.tile_m).then_some((c, 0.0))
    }

    /// Where this UAV reckons UAV `j` is: its own position; another's as last heard, carried on
    /// at its last velocity for at most `COAST_S`; `None` for a UAV that is not alive or not
    /// heard for `STALE_S` (it may be gone: its share is taken over).
    fn seen_at(&self, obs: &Observation, j: usize) -> Option<[f64; 2]> {
        let v = &obs.vehicles[j];
        if j == obs.id {
            return Some(v.pos());
        }
        if obs.alive.get(j) != Some(&true) {
            return None;
        }
        (self.age_s(obs, j) <= STALE_S).then(|| self.coasted(obs, j))
    }

    /// How long ago UAV `j`'s state was heard.
    fn age_s(&self, obs: &Observation, j: usize) -> f64 {
        obs.age_ticks.get(j).copied().unwrap_or(0) as f64 * self.dt_s
    }

    /// UAV `j`'s position as heard, carried on at its heard velocity for at most `COAST_S`.
    fn coasted(&self, obs: &Observation, j: usize) -> [f64; 2] {
        let v = &obs.vehicles[j];
        let t = self.age_s(obs, j).min(COAST_S);
        [v.x_m + v.vx_mps * t, v.y_m + v.vy_mps * t]
    }

    /// Pushes the wanted velocity away from every vehicle this UAV would pass closer to than
    /// the clearance within `HORIZON_S` (docs/eval.md §2, step 5). The other is where it was
    /// heard, carried on at its velocity for at most `COAST_S`; every vehicle counts, a dead
    /// agent's too (its airframe is still there). The pair's relative motion is this UAV's
    /// wanted velocity against the other's heard one; at the closest
    /// approach t* (0 when they are parting) the predicted offset m gives the direction, and
    /// the push is v_max·min((C − |m|)/(|m| − h), PUSH_MAX)/(1 + t*/τ): a barrier at h, half
    /// the near-miss distance, softened for a conflict that is still seconds away; within
    /// `IMMINENT_S` of a conflict the goal is dropped and the push alone is flown. Both UAVs
    /// of a pair see opposite offsets, so they give way to opposite sides; a head-on course
    /// (m ≈ 0) turns each to the left of its velocity relative to the other.
    fn avoid(&self, obs: &Observation, want: &mut [f64; 2]) {
        let q = obs.me().pos();
        let w0 = *want;
        let reach_m = self.clear_m + 2.0 * self.v_max * HORIZON_S;
        let mut push = [0.0, 0.0];
        let mut imminent = false;
        for (j, v) in obs.vehicles.iter().enumerate() {
            if j == obs.id {
                continue;
            }
            let qj = self.coasted(obs, j);
            let (e0, r) = firefleet_common::potential::away_from(obs.id, q, j, qj);
            if r > reach_m {
                continue;
            }
            let p = [q[0] - qj[0], q[1] - qj[1]];
            let w = [w0[0] - v.vx_mps, w0[1] - v.vy_mps];
            let ww = w[0] * w[0] + w[1] * w[1];
            let t_star = if ww > 1e-12 {
                (-(p[0] * w[0] + p[1] * w[1]) / ww).clamp(0.0, HORIZON_S)
            } else {
                0.0
            };
            let m = [p[0] + w[0] * t_star, p[1] + w[1] * t_star];
            let dm = m[0].hypot(m[1]);
            if dm >= self.clear_m {
                continue;
            }
            let e = if t_star == 0.0 || r < 1e-9 {
                e0
            } else if dm > 1e-6 {
                [m[0] / dm, m[1] / dm]
            } else {
                let n = ww.sqrt();
                [-w[1] / n, w[0] / n]
            };
            let barrier = ((self.clear_m - dm) / (dm - self.hard_m).max(1e-9)).min(PUSH_MAX);
            let k = self.v_max * barrier / (1.0 + t_star / TAU_S);
            push[0] += k * e[0];
            push[1] += k * e[1];
            if t_star <= IMMINENT_S {
                imminent = true;
            }
        }
        // Safety first: with a conflict this close in time the goal is dropped for the tick.
        if imminent {
            *want = [0.0, 0.0];
        }
        want[0] += push[0];
        want[1] += push[1];
    }

    /// Where this UAV flies: its share of its fire; and by how much a mate is nearer that
    /// point (0 when it is this UAV's own).
    fn target(&self, obs: &Observation, fires: usize) -> Option<([f64; 2], f64)> {
        let live = &self.live;
        let n = live.len();
        let seen = &self.seen;
        // Distance from each live UAV to each fire's nearest tile, and each fire's cells.
        let mut near = vec![f64::INFINITY; n * fires];
        let mut cells = vec![0u64; fires];
        let mut rim_demand = vec![0.0f64; fires];
        for t in &self.tiles {
            cells[t.fire as usize] += t.cells as u64;
            if t.rim {
                rim_demand[t.fire as usize] += t.threat * t.cells as f64;
            }
        }
        let demand: Vec<f64> = if self.params.demand_by_rim {
            rim_demand
        } else {
            cells.iter().map(|&c| c as f64).collect()
        };
        // (Over the rim tiles only: a fire's nearest point to a UAV outside it is on its rim.)
        for (a, &p) in seen.iter().enumerate() {
            for t in self.tiles.iter().filter(|t| t.rim) {
                let (dx, dy) = (t.x - p[0], t.y - p[1]);
                let d2 = dx * dx + dy * dy;
                let e = &mut near[a * fires + t.fire as usize];
                if d2 < *e {
                    *e = d2;
                }
            }
        }
        near.iter_mut().for_each(|d| *d = d.sqrt());
        // Quotas: one each while there are UAVs, then D'Hondt on the burning cells.
        let mut quota = vec![0usize; fires];
        let mut left = n;
        if n >= fires {
            quota.iter_mut().for_each(|q| *q = 1);
            left -= fires;
        } else {
            quota.iter_mut().for_each(|q| *q = 1);
            left = 0;
        }
        for _ in 0..left {
            let mut best = 0;
            let mut best_v = -1.0;
            for (f, &c) in demand.iter().enumerate() {
                let v = c / (quota[f] + 1) as f64;
                if v > best_v {
                    best_v = v;
                    best = f;
                }
            }
            quota[best] += 1;
        }
        // Greedy matching by distance.
        let mut pairs: Vec<(f64, usize, usize)> = Vec::with_capacity(n * fires);
        for a in 0..n {
            for f in 0..fires {
                pairs.push((near[a * fires + f], a, f));
            }
        }
        pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
        let mut fire_of = vec![NONE; n];
        let mut assigned = 0;
        for &(_, a, f) in &pairs {
            if fire_of[a] != NONE || quota[f] == 0 {
                continue;
            }
            fire_of[a] = f as u32;
            quota[f] -= 1;
            assigned += 1;
            if assigned == n {
                break;
            }
        }
        let me_a = live.iter().position(|&j| j == obs.id)?;
        let my_fire = fire_of[me_a];
        if my_fire == NONE {
            // More fires than UAVs and none left for me: the nearest fire.
            let f = (0..fires)
                .min_by(|&x, &y| near[me_a * fires + x].total_cmp(&near[me_a * fires + y]))?;
            return self
                .nearest_tile_of(obs.me().pos(), f as u32)
                .map(|p| (p, 0.0));
        }
        // Voronoi split of my fire among the UAVs sent there.
        let split = self.params.split;
        let mates: Vec<usize> = (0..n)
            .filter(|&a| !split || fire_of[a] == my_fire)
            .collect();
        let mine = |t: &Tile| !split || t.fire == my_fire;
        let q = seen[me_a];
        let mut best_own: Option<(f64, [f64; 2], f64)> = None;
        let mut best_other: Option<(f64, [f64; 2], f64)> = None;
        let rim_only = self.params.rim_first && self.tiles.iter().any(|t| mine(t) && t.rim);
        for t in self
            .tiles
            .iter()
            .filter(|t| mine(t) && (t.rim || !rim_only))
        {
            let d_me = (t.x - q[0]).hypot(t.y - q[1]);
            let w = if rim_only {
                1.0 + self.params.head * (1.0 - t.threat)
            } else {
                1.0
            };
            let mut d_rival = f64::INFINITY;
            for &a in &mates {
                let j = live[a];
                if j == obs.id {
                    continue;
                }
                let p = seen[a];
                let d = (t.x - p[0]).hypot(t.y - p[1]);
                // Ties go to the lower id.
                let d = if d == d_me && j > obs.id {
                    d + 1e-12
                } else {
                    d
                };
                d_rival = d_rival.min(d);
            }
            if d_me < d_rival {
                if best_own.is_none_or(|b| d_me * w < b.0) {
                    best_own = Some((d_me * w, [t.x, t.y], 0.0));
                }
            } else {
                let c = d_me - d_rival;
                if best_other.is_none_or(|b| c < b.0) {
                    best_other = Some((c, [t.x, t.y], c));
                }
            }
        }
        best_own.or(best_other).map(|b| (b.1, b.2))
    }

    fn nearest_tile_of(&self, q: [f64; 2], fire: u32) -> Option<[f64; 2]> {
        self.tiles
            .iter()
            .filter(|t| t.fire == fire)
            .map(|t| ((t.x - q[0]).hypot(t.y - q[1]), [t.x, t.y]))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|b| b.1)
    }
}

/// Parking slots on a ring of radius `radius_m` about the origin, at least `spacing_m` apart
/// along it, counter-clockwise from +x; just the origin when the ring has room for fewer than
/// two. On a ring, a UAV flying in to its slot or out of it passes between parked ones, never
/// over one.
fn parking_slots(spacing_m: f64, radius_m: f64) -> Vec<[f64; 2]> {
    let k = if spacing_m > 0.0 && radius_m.is_finite() && radius_m > 0.0 {
        (std::f64::consts::TAU * radius_m / spacing_m).floor() as usize
    } else {
        0
    };
    if k < 2 {
        return vec![[0.0, 0.0]];
    }
    (0..k.min(1024))
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / k as f64;
            [radius_m * a.cos(), radius_m * a.sin()]
        })
        .collect()
}

impl Controller for SweepLaw {
    fn control(&mut self, obs: &Observation) -> Control {
        match self.task {
            Task::Track => paper::control(Task::Track, &self.gains, obs),
            Task::Suppress => self.suppress(obs),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::Tank;
    use firefleet_common::scenario::Base;
    use firefleet_common::{CellIndex, FrontEllipse, VehicleState};

    /// 200 x 200 m, 1 m cells, R = 7 m, 4 m/s, a 2 m/s wind toward the north-east.
    fn scenario(agents: usize) -> Scenario {
        let mut sc = Scenario::preset("paper-suppress-double").unwrap();
        sc.agents = agents;
        sc.terrain.width_m = 200.0;
        sc.terrain.height_m = 200.0;
        sc.vehicle.max_speed_mps = 4.0;
        sc.vehicle.suppress_radius_m = 7.0;
        sc.fire.wind_speed_mps = 2.0;
        sc.fire.wind_dir_deg = 45.0;
        sc
    }

    fn at(x_m: f64, y_m: f64) -> VehicleState {
        VehicleState {
            x_m,
            y_m,
            ..Default::default()
        }
    }

    /// Burning cells of the annulus r_in ≤ r < r_out around (cx, cy).
    fn ring(cx: f64, cy: f64, r_in: f64, r_out: f64) -> Vec<CellIndex> {
        let mut out = Vec::new();
        for iy in 0..200u32 {
            for ix in 0..200u32 {
                let r = (ix as f64 + 0.5 - cx).hypot(iy as f64 + 0.5 - cy);
                if (r_in..r_out).contains(&r) {
                    out.push(CellIndex { ix, iy });
                }
            }
        }
        out
    }

    struct World {
        vs: Vec<VehicleState>,
        alive: Vec<bool>,
        ages: Vec<u32>,
        burning: Vec<CellIndex>,
        tank: Option<Tank>,
        bases: Vec<Base>,
    }

    impl World {
        fn new(vs: Vec<VehicleState>, burning: Vec<CellIndex>) -> Self {
            let n = vs.len();
            World {
                vs,
                alive: vec![true; n],
                ages: vec![0; n],
                burning,
                tank: None,
                bases: Vec::new(),
            }
        }
        fn obs(&self, id: usize) -> Observation<'_> {
            Observation {
                id,
                tick: 0,
                sim_time_s: 0.0,
                vehicles: &self.vs,
                alive: &self.alive,
                age_ticks: &self.ages,
                front: FrontEllipse::default(),
                burning: &self.burning,
                cell_m: 1.0,
                far_field: None,
                tank: self.tank,
                bases: &self.bases,
            }
        }
        fn aims(&self, sc: &Scenario) -> Vec<Option<[f64; 2]>> {
            (0..self.vs.len())
                .map(|id| SweepLaw::new(sc).aim(&self.obs(id)))
                .collect()
        }
    }

    fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    #[test]
    fn a_far_fire_gets_its_own_uav() {
        // Four UAVs beside a big fire at (50, 50), a small one at (160, 160) far from all.
        let sc = scenario(4);
        let mut burning = ring(50.0, 50.0, 0.0, 20.0);
        burning.extend(ring(160.0, 160.0, 0.0, 5.0));
        let w = World::new(
            vec![
                at(20.0, 20.0),
                at(25.0, 20.0),
                at(20.0, 25.0),
                at(80.0, 80.0),
            ],
            burning,
        );
        let aims = w.aims(&sc);
        let to_far = aims
            .iter()
            .filter(|a| a.is_some_and(|p| dist(p, [160.0, 160.0]) < 10.0))
            .count();
        assert_eq!(to_far, 1, "{aims:?}");
        // The one sent is the nearest to it.
        assert!(dist(aims[3].unwrap(), [160.0, 160.0]) < 10.0, "{aims:?}");
    }

    #[test]
    fn uavs_on_one_ring_take_its_rim_apart() {
        // A burning ring 8 m deep (a burnt core inside): its outer tiles are the rim, its inner
        // ones not; two UAVs inside, on opposite sides, each go to the rim on their own side.
        let sc = scenario(2);
        let w = World::new(
            vec![at(85.0, 100.0), at(115.0, 100.0)],
            ring(100.0, 100.0, 22.0, 30.0),
        );
        let mut law = SweepLaw::new(&sc);
        assert_eq!(law.build_tiles(&w.obs(0)), 1, "one fire");
        let (mut inner, mut inner_rim) = (0, 0);
        for t in &law.tiles {
            let r = dist([t.x, t.y], [100.0, 100.0]);
            if r < 24.0 {
                inner += 1;
                inner_rim += t.rim as usize;
            }
            if r > 27.5 {
                assert!(t.rim, "outer tile at r = {r} not on the rim");
            }
        }
        // The rim is one tile (4.9 m) deep from the farthest tile of each sector.
        assert!(
            inner > 10 && inner_rim * 5 < inner,
            "{inner_rim} of {inner} inner tiles taken for the rim"
        );
        let aims = w.aims(&sc);
        let (a, b) = (aims[0].unwrap(), aims[1].unwrap());
        assert!(a[0] < 100.0 && b[0] > 100.0, "{aims:?}");
        for p in [a, b] {
            let r = dist(p, [100.0, 100.0]);
            assert!(r > 23.5, "aimed at the inner edge: {p:?} (r = {r})");
        }
    }

    #[test]
    fn the_command_is_a_pure_function_of_the_observation() {
        // A used law and a fresh one, and the cells in another order: bit-identical commands.
        let sc = scenario(5);
        let mut burning = ring(60.0, 70.0, 10.0, 18.0);
        burning.extend(ring(150.0, 40.0, 0.0, 9.0));
        let vs = vec![
            at(10.0, 10.0),
            at(90.0, 30.0),
            at(120.0, 150.0),
            at(40.0, 180.0),
            at(100.0, 100.0),
        ];
        let w = World::new(vs.clone(), burning.clone());
        let mut used = SweepLaw::new(&sc);
        for id in 0..5 {
            used.control(&w.obs(id));
        }
        let mut shuffled = burning;
        shuffled.reverse();
        shuffled.rotate_left(37);
        let w2 = World::new(vs, shuffled);
        for id in 0..5 {
            let a = used.control(&w.obs(id));
            let b = SweepLaw::new(&sc).control(&w.obs(id));
            let c = SweepLaw::new(&sc).control(&w2.obs(id));
            assert_eq!(a, b, "agent {id}: state leaked between ticks");
            assert_eq!(b, c, "agent {id}: the order of the cells mattered");
            assert!(a.is_finite());
        }
    }

    #[test]
    fn a_dead_or_long_unheard_uav_is_left_out() {
        let sc = scenario(2);
        let mut w = World::new(
            vec![at(60.0, 100.0), at(95.0, 100.0)],
            ring(100.0, 100.0, 0.0, 6.0),
        );
        // UAV 1 is nearer: UAV 0 has no tile of its own and aims where it is least outdone.
        let alone = SweepLaw::new(&sc).aim(&w.obs(0)).unwrap();
        w.alive[1] = false;
        let dead = SweepLaw::new(&sc).aim(&w.obs(0)).unwrap();
        w.alive[1] = true;
        w.ages[1] = (STALE_S / sc.dt_s) as u32 + 10;
        let stale = SweepLaw::new(&sc).aim(&w.obs(0)).unwrap();
        // Without UAV 1, UAV 0 takes the nearest tile of the fire: on its own (west) side.
        assert_eq!(dead, stale);
        assert!(dead[0] < 100.0, "{dead:?}");
        assert!(alone[0].is_finite());
    }

    /// Two UAVs on one line, each with its goal behind the other (the course that flew one
    /// into another before the predicted-approach push), flown as double integrators with the
    /// law's velocity tracking: they pass each other, never closer than the near-miss
    /// distance, to opposite sides. Without the push they would meet head on.
    #[test]
    fn two_uavs_on_a_head_on_course_pass_without_a_near_miss() {
        let sc = scenario(2);
        let law = SweepLaw::new(&sc);
        let (dt, v_max) = (0.1, sc.vehicle.max_speed_mps);
        let goals = [[140.0, 100.0], [60.0, 100.0]];
        let mut w = World::new(vec![at(80.0, 100.0), at(120.0, 100.0)], Vec::new());
        let mut closest = f64::INFINITY;
        let mut sides = [0.0f64; 2];
        for _ in 0..400 {
            let mut next = w.vs.clone();
            for id in 0..2 {
                let me = w.vs[id];
                let (dx, dy) = (goals[id][0] - me.x_m, goals[id][1] - me.y_m);
                let d = dx.hypot(dy).max(1e-9);
                let v = v_max.min(d / dt);
                let mut want = [v * dx / d, v * dy / d];
                law.avoid(&w.obs(id), &mut want);
                let n = &mut next[id];
                n.vx_mps += (want[0] - me.vx_mps) / TAU_S * dt;
                n.vy_mps += (want[1] - me.vy_mps) / TAU_S * dt;
                let s = n.vx_mps.hypot(n.vy_mps);
                if s > v_max {
                    n.vx_mps *= v_max / s;
                    n.vy_mps *= v_max / s;
                }
                n.x_m += n.vx_mps * dt;
                n.y_m += n.vy_mps * dt;
            }
            w.vs = next;
            let r = dist(w.vs[0].pos(), w.vs[1].pos());
            if r < closest {
                closest = r;
                sides = [w.vs[0].y_m - 100.0, w.vs[1].y_m - 100.0];
            }
        }
        assert!(closest >= sc.safety.min_separation_m, "closest {closest} m");
        assert!(
            sides[0] * sides[1] < 0.0,
            "they give way to opposite sides: {sides:?}"
        );
        assert!(dist(w.vs[0].pos(), goals[0]) < 2.0 && dist(w.vs[1].pos(), goals[1]) < 2.0);
    }

    /// A conflict half a second off or less outranks the goal (the push alone is flown); one
    /// seconds away only bends the course; a vehicle parting or far off changes nothing.
    #[test]
    fn an_imminent_conflict_outranks_the_goal_and_a_far_one_only_bends_the_course() {
        let sc = scenario(2);
        let law = SweepLaw::new(&sc);
        let mut other = at(101.5, 100.0);
        other.vx_mps = -4.0;
        let w = World::new(vec![at(100.0, 100.0), other], Vec::new());
        let mut want = [4.0, 0.0];
        law.avoid(&w.obs(0), &mut want);
        assert!(
            want[0] <= 0.0 && want[1] != 0.0,
            "nothing left of the goal's pull, a push aside: {want:?}"
        );
        let mut far = at(112.0, 100.5);
        far.vx_mps = -4.0;
        let w = World::new(vec![at(100.0, 100.0), far], Vec::new());
        let mut want = [4.0, 0.0];
        law.avoid(&w.obs(0), &mut want);
        assert!(
            want[0] > 3.0 && want[1] < 0.0,
            "bent away, still going: {want:?}"
        );
        let mut parting = at(97.0, 100.0);
        parting.vx_mps = -4.0;
        let w = World::new(vec![at(100.0, 100.0), parting], Vec::new());
        let mut want = [4.0, 0.0];
        law.avoid(&w.obs(0), &mut want);
        assert_eq!(want, [4.0, 0.0]);
    }

    /// The parking slots: on the ring at 0.7 R, one clearance apart, each UAV its own while
    /// there are slots enough; a ring too small for two is the base's point.
    #[test]
    fn parking_slots_are_apart_on_a_ring_inside_the_refill_radius() {
        let s = parking_slots(2.5, 4.2);
        assert_eq!(s.len(), 10);
        for (i, p) in s.iter().enumerate() {
            assert!((p[0].hypot(p[1]) - 4.2).abs() < 1e-9);
            for q in &s[i + 1..] {
                assert!(dist(*p, *q) >= 2.5, "{p:?} {q:?}");
            }
        }
        assert_eq!(parking_slots(2.5, 0.3), vec![[0.0, 0.0]]);
        assert_eq!(parking_slots(0.0, 4.2), vec![[0.0, 0.0]]);
    }

    #[test]
    fn nothing_burning_brakes() {
        let sc = scenario(1);
        let mut v = at(10.0, 10.0);
        v.vx_mps = 2.0;
        let w = World::new(vec![v], vec![]);
        let u = SweepLaw::new(&sc).control(&w.obs(0));
        assert!(u.ux_mps2 < 0.0 && u.uy_mps2 == 0.0, "{u:?}");
    }

    #[test]
    fn an_empty_tank_goes_to_the_base_on_the_way_back_and_a_full_one_fights() {
        // A fire at (150, 150); the UAV at (100, 100); bases at (90, 100) (nearest to the UAV,
        // farther from the fire) and (120, 125) (on the way).
        let sc = scenario(1);
        let mut w = World::new(vec![at(100.0, 100.0)], ring(150.0, 150.0, 0.0, 6.0));
        w.bases = vec![
            Base {
                x_m: 90.0,
                y_m: 100.0,
            },
            Base {
                x_m: 120.0,
                y_m: 125.0,
            },
        ];
        let fights = SweepLaw::new(&sc).control(&w.obs(0));
        w.tank = Some(Tank {
            left_cells: 5,
            capacity_cells: 100,
        });
        assert_eq!(
            SweepLaw::new(&sc).control(&w.obs(0)),
            fights,
            "not empty: it fights"
        );
        w.tank = Some(Tank {
            left_cells: 0,
            capacity_cells: 100,
        });
        let u = SweepLaw::new(&sc).control(&w.obs(0));
        // Toward its parking slot at (120, 125): north-east.
        let slot = SweepLaw::new(&sc).slots[0];
        let (sx, sy) = (20.0 + slot[0], 25.0 + slot[1]);
        let cos = (u.ux_mps2 * sx + u.uy_mps2 * sy) / (u.ux_mps2.hypot(u.uy_mps2) * sx.hypot(sy));
        assert!(cos > 0.999, "{u:?}");
        // On its slot it holds still (brakes).
        w.vs[0] = at(120.0 + slot[0], 125.0 + slot[1]);
        w.vs[0].vx_mps = 1.0;
        let u = SweepLaw::new(&sc).control(&w.obs(0));
        assert!(u.ux_mps2 < 0.0 && u.uy_mps2.abs() < 1e-12, "{u:?}");
        // Nothing burning and not full: it tops up; full, it waits.
        w.burning.clear();
        w.vs[0] = at(100.0, 100.0);
        w.tank = Some(Tank {
            left_cells: 50,
            capacity_cells: 100,
        });
        let u = SweepLaw::new(&sc).control(&w.obs(0));
        assert!(u.ux_mps2 < 0.0, "to the nearest base, (90, 100): {u:?}");
        w.tank = Some(Tank {
            left_cells: 100,
            capacity_cells: 100,
        });
        let u = SweepLaw::new(&sc).control(&w.obs(0));
        assert_eq!((u.ux_mps2, u.uy_mps2), (0.0, 0.0));
    }

    #[test]
    fn with_nothing_in_view_it_follows_a_uav_away_from_the_bases_else_the_centre() {
        let mut sc = scenario(3);
        sc.sensing.range_m = 50.0;
        // UAV 0 at a base sees nothing; UAV 1 at the other base; UAV 2 far off, in the field.
        let mut w = World::new(
            vec![at(10.0, 10.0), at(10.0, 190.0), at(150.0, 40.0)],
            vec![],
        );
        w.bases = vec![
            Base {
                x_m: 10.0,
                y_m: 10.0,
            },
            Base {
                x_m: 10.0,
                y_m: 190.0,
            },
        ];
        let u = SweepLaw::new(&sc).control(&w.obs(0));
        let cos = (u.ux_mps2 * 140.0 + u.uy_mps2 * 30.0)
            / (u.ux_mps2.hypot(u.uy_mps2) * 140.0f64.hypot(30.0));
        assert!(cos > 0.999, "toward UAV 2: {u:?}");
        // UAV 2 at a base too: to the terrain's centre (100, 100).
        w.vs[2] = at(12.0, 190.0);
        let u = SweepLaw::new(&sc).control(&w.obs(0));
        assert!(
            (u.ux_mps2 - u.uy_mps2).abs() < 1e-9 && u.ux_mps2 > 0.0,
            "{u:?}"
        );
        // Without a sensing range, nothing in view is nothing burning: it waits.
        sc.sensing.range_m = 0.0;
        let u = SweepLaw::new(&sc).control(&w.obs(0));
        assert_eq!((u.ux_mps2, u.uy_mps2), (0.0, 0.0));
    }

    #[test]
    fn the_wind_that_blows_now_sets_the_threat() {
        let mut sc = scenario(1);
        sc.fire.wind_schedule = vec![WindChange {
            at_s: 300.0,
            speed_mps: 4.0,
            dir_deg: 270.0,
        }];
        let law = SweepLaw::new(&sc);
        assert_eq!(law.wind_at(0.0), (2.0, 45.0));
        assert_eq!(law.wind_at(299.9), (2.0, 45.0));
        assert_eq!(law.wind_at(300.0), (4.0, 270.0));
        assert_eq!(law.wind_at(1e6), (4.0, 270.0));
    }
}
