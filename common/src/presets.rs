//! The paper's four experiments, built in. The paper states neither gains, nor spread rates,
//! nor speeds; `docs/presets.md` has the sweeps that chose the values here, what they give
//! over seeds 1–30, and where the law is weak.
//!
//! * **Suppress** (Figs. 7–10): the paper's model where it states it — 100×100 m, 1 m cells,
//!   10 UAVs at random over the terrain, a 10 m suppression disc that puts out at once what is
//!   beneath it — and a fire and a swarm chosen so that the paper's experiment comes out *as
//!   the paper ran it*: when the UAVs start, every hot spot is a 15 m ring well inside the
//!   terrain (no fire within 10 cells of the edge; the two of the double experiment are two
//!   separate fires), and the fires go out in 4–5 and about 10 minutes (medians over seeds
//!   1–5: 279 s and 539 s). That timeline forces a slow swarm: a windless fire at 0.0042 m/s
//!   (60 min of free burning makes the 15 m rings) and UAVs limited to 0.0667 m/s. Faster UAVs
//!   put a fire of this size out in seconds, and a fire fast enough to last the paper's minutes
//!   runs to the edge first, where the edge does the UAVs' work. With the speed limit binding,
//!   the gains hardly matter (b = 3, d = 0.5 m, a = 2, d0 = 40 m, c = 1.5, as before).
//! * **Track** (Figs. 5–6): k_h = 1000, a = 200 (k = 1, the paper's), c = 1.5. h = (Q − 1)² is
//!   dimensionless, so its pull falls with the ellipse size as 1/e², and k_h must be large; the
//!   repulsion a/r must even the UAVs out along the front within the 5 min yet leave them on it
//!   (the outward offset grows with a/k_h, ≈ 0.1 m here). The growing front: the envelope model
//!   at a 0.2 m/s head rate and a 2.9 m/s wind (Anderson LB ≈ 1.87), 120 s of free burning.
//! * **Vehicles**: the paper's unicycle with point-P feedback linearisation, P 0.5 m ahead of
//!   the centre, M = 1 kg, J = 1 kg·m²; the speed limit of P is 5 m/s for track and 0.0667 m/s
//!   for suppress (above).
//! * The grid fire uses a neighbourhood of radius 5 cells: the burnt area of a free fire stays
//!   within 1.4 % of the analytic ellipse (radius 3: −10 %).

use crate::scenario::{
    Base, Comm, EllipseSpec, Fire, FireModel, Gains, IpcSettings, LATTICE_ALPHA,
    LATTICE_DELTA_BETA, LatticeSpec, Safety, Scenario, Sensing, Start, Task, Terrain, Vehicle,
    VehicleModel, WindChange, lattice_beta,
};

/// Name and one-line description of each built-in preset.
pub const PRESETS: [(&str, &str); 12] = [
    (
        "paper-track-static",
        "Fig. 5: 10 UAVs from random starts settle evenly on a fixed ellipse (5 min)",
    ),
    (
        "paper-track-growing",
        "Fig. 6: 10 UAVs follow a front grown by the envelope model (5 min)",
    ),
    (
        "paper-suppress-single",
        "Figs. 7-8: 10 UAVs put out one hot spot on 100x100 m, 1 m cells (out < 5 min)",
    ),
    (
        "paper-suppress-double",
        "Figs. 9-10: hot spots at (25,25) and (75,75) (out in about 10 min)",
    ),
    (
        "hard-tanks-small",
        "harder world in seconds: 300x300 m, river, fast patch, wind shift, 8 UAVs with tanks, 2 bases, 120 m sensing",
    ),
    (
        "hard-tanks-km2",
        "harder world: 1 km2, five fires, river, fast and slow fuel, wind shift, 30 UAVs with tanks, 2 bases",
    ),
    (
        "lattice-10",
        "Haksar & Schwager's benchmark: 50x50 stochastic lattice forest, 4x4 fire, 10 UAVs",
    ),
    ("lattice-50", "the lattice benchmark with 50 UAVs"),
    ("lattice-100", "the lattice benchmark with 100 UAVs"),
    (
        "lattice-10-capped",
        "the lattice benchmark, 10 UAVs with their water cap (10 treatments, base at cell (4,4))",
    ),
    (
        "lattice-50-capped",
        "the lattice benchmark, 50 UAVs with the water cap",
    ),
    (
        "lattice-100-capped",
        "the lattice benchmark, 100 UAVs with the water cap",
    ),
];

/// Free burning before the UAVs start, suppress presets: 15 m / 0.0042 m/s, so that each hot
/// spot is a ring of 15 m radius when the UAVs start (a smaller "dot" is put out in the first
/// tick by a UAV that happens to start on it: 6 of 10 seeds of the double experiment).
pub const SUPPRESS_PREBURN_S: f64 = 3571.0;

/// Head rate of the suppress presets' (windless) fire: 0.25 m/min.
pub const SUPPRESS_HEAD_RATE_MPS: f64 = 0.0042;

/// Speed limit of the suppress presets' UAVs: 4 m/min. It sets the timeline (fire-out times
/// scale as its inverse, with the fire's rates scaled alike).
pub const SUPPRESS_MAX_SPEED_MPS: f64 = 0.0667;

/// The far field's opening angle by default (`control.far_field_theta`): the error against
/// the exact sum stays below 1 % (`common::farfield` tests it).
pub const FAR_FIELD_THETA: f64 = 0.5;
/// Cells within this distance are always summed exactly (`control.far_field_near_m`).
pub const FAR_FIELD_NEAR_M: f64 = 20.0;
/// The far field is used only above this many observed cells (`control.far_field_min_cells`):
/// the paper presets burn at most 536 at once, so they always sum exactly, as before.
pub const FAR_FIELD_MIN_CELLS: usize = 2000;

/// The default run (`firefleet run` with no flags).
pub const DEFAULT_PRESET: &str = "paper-suppress-single";

pub fn names() -> Vec<&'static str> {
    PRESETS.iter().map(|(n, _)| *n).collect()
}

pub fn default_scenario() -> Scenario {
    suppress_single()
}

pub fn by_name(name: &str) -> Option<Scenario> {
    Some(match name {
        "paper-track-static" => track_static(),
        "paper-track-growing" => track_growing(),
        "paper-suppress-single" => suppress_single(),
        "paper-suppress-double" => suppress_double(),
        "hard-tanks-small" => hard_small(),
        "hard-tanks-km2" => hard_km2(),
        "lattice-10" => lattice(10, false),
        "lattice-50" => lattice(50, false),
        "lattice-100" => lattice(100, false),
        "lattice-10-capped" => lattice(10, true),
        "lattice-50-capped" => lattice(50, true),
        "lattice-100-capped" => lattice(100, true),
        _ => return None,
    })
}

fn paper_vehicle() -> Vehicle {
    Vehicle {
        model: VehicleModel::Unicycle,
        max_speed_mps: 5.0,
        max_accel_mps2: 0.0,
        max_turn_rate_radps: 0.0,
        mass_kg: 1.0,
        inertia_kgm2: 1.0,
        offset_m: 0.5,
        suppress_radius_m: 10.0,
        suppress_rate_cells_per_s: 0.0,
        tank_cells: 0,
        refill_s: 30.0,
    }
}

fn paper_gains() -> Gains {
    Gains {
        c_damping: 1.5,
        track_k_h: 1000.0,
        track_a: 200.0,
        track_k: 1.0,
        suppress_b: 3.0,
        suppress_d_m: 0.5,
        suppress_a: 2.0,
        suppress_d0_m: 40.0,
        dead_repulsion_m: 3.0,
        far_field_theta: FAR_FIELD_THETA,
        far_field_near_m: FAR_FIELD_NEAR_M,
        far_field_min_cells: FAR_FIELD_MIN_CELLS,
        controller: "paper".into(),
        agents: Vec::new(),
    }
}

fn paper_fire(model: FireModel, ignitions: Vec<[f64; 2]>) -> Fire {
    Fire {
        model,
        ignitions,
        wind_speed_mps: 2.9,
        wind_dir_deg: 45.0,
        head_rate_mps: 0.4,
        residence_s: 240.0,
        preburn_s: 180.0,
        step_s: 1.0,
        neighbourhood_cells: 5,
        initial_radius_m: 1.0,
        vertex_spacing_m: 1.0,
        ellipse: EllipseSpec {
            xc_m: 50.0,
            yc_m: 50.0,
            e_m: 30.0,
            f_m: 18.0,
            alpha_deg: 30.0,
        },
        lattice: LatticeSpec {
            alpha: LATTICE_ALPHA,
            beta: lattice_beta(),
            delta_beta: LATTICE_DELTA_BETA,
        },
        ignition_block_cells: 1,
        fuel_map: String::new(),
        wind_schedule: Vec::new(),
        fuel_data: Default::default(),
    }
}

fn square(side_m: f64) -> Terrain {
    Terrain {
        width_m: side_m,
        height_m: side_m,
        cell_m: 1.0,
    }
}

/// The suppress presets' fire: windless (circles keep both hot spots inside the terrain and
/// apart), slow, burning 768 s a cell (a cell must burn longer than one cell at the head rate,
/// 238 s, to spread at all; 768 s gives a burning ring about 3 cells deep at the start).
fn suppress_fire(ignitions: Vec<[f64; 2]>) -> Fire {
    Fire {
        wind_speed_mps: 0.0,
        head_rate_mps: SUPPRESS_HEAD_RATE_MPS,
        residence_s: 768.0,
        preburn_s: SUPPRESS_PREBURN_S,
        ..paper_fire(FireModel::Grid, ignitions)
    }
}

fn suppress_single() -> Scenario {
    // (60, 50): over seeds 1–30 no point of a 5×5 grid around the centre was easier or harder
    // (30-seed medians 252–317 s); this one balances seeds 1–5 against 6–10.
    let fire = suppress_fire(vec![[60.0, 50.0]]);
    Scenario {
        preset: Some("paper-suppress-single".into()),
        task: Task::Suppress,
        agents: 10,
        seed: 1,
        duration_s: 600.0,
        dt_s: 0.1,
        terrain: square(100.0),
        fire,
        vehicle: Vehicle {
            max_speed_mps: SUPPRESS_MAX_SPEED_MPS,
            ..paper_vehicle()
        },
        control: paper_gains(),
        start: Start {
            region_m: [0.0, 0.0, 100.0, 100.0],
            min_separation_m: 3.0,
            on_cell_centres: false,
        },
        sensing: Sensing { range_m: 0.0 },
        bases: Vec::new(),
        comm: Comm { range_m: 0.0 },
        safety: Safety::default(),
        ipc: IpcSettings::default(),
        hosts: Vec::new(),
    }
}

fn suppress_double() -> Scenario {
    Scenario {
        preset: Some("paper-suppress-double".into()),
        duration_s: 1200.0,
        fire: suppress_fire(vec![[25.0, 25.0], [75.0, 75.0]]),
        ..suppress_single()
    }
}

fn track_static() -> Scenario {
    Scenario {
        preset: Some("paper-track-static".into()),
        task: Task::Track,
        duration_s: 300.0,
        fire: paper_fire(FireModel::StaticEllipse, vec![]),
        vehicle: paper_vehicle(),
        ..suppress_single()
    }
}

fn track_growing() -> Scenario {
    let mut fire = paper_fire(FireModel::Envelope, vec![[70.0, 70.0]]);
    fire.head_rate_mps = 0.2;
    fire.preburn_s = 120.0;
    Scenario {
        preset: Some("paper-track-growing".into()),
        task: Task::Track,
        duration_s: 300.0,
        terrain: square(200.0),
        fire,
        start: Start {
            region_m: [20.0, 20.0, 120.0, 120.0],
            min_separation_m: 3.0,
            on_cell_centres: false,
        },
        vehicle: paper_vehicle(),
        ..suppress_single()
    }
}

/// The harder worlds' fire: a grid fire at 3 m/min in fuel 1 (the maps' dry grass burns at
/// twice that, the wet meadow at half), a wind that shifts, a radius-5 neighbourhood.
fn hard_fire(ignitions: Vec<[f64; 2]>, map: &str) -> Fire {
    Fire {
        model: FireModel::Grid,
        ignitions,
        wind_speed_mps: 2.0,
        wind_dir_deg: 90.0,
        head_rate_mps: 0.05,
        residence_s: 300.0,
        preburn_s: 600.0,
        fuel_map: format!("{}{map}", crate::fuel::BUILTIN_PREFIX),
        ..paper_fire(FireModel::Grid, vec![])
    }
}

/// `hard-tanks-small`: 300×300 m at 1 m, a river 15 m wide at x 150–165 m (fuel 0) and a
/// fast patch (2.0) around (80, 210); two fires west of the river, a west wind (toward the
/// east, 1.5 m/s) that turns north-east and strengthens at 300 s; 8 UAVs at 3 m/s with tanks
/// of 150 cells (20 cells/s), two bases, a 120 m sensing range; 15 min.
fn hard_small() -> Scenario {
    let mut fire = hard_fire(vec![[70.0, 215.0], [95.0, 80.0]], "river-small.asc");
    fire.wind_speed_mps = 1.5;
    fire.preburn_s = 900.0;
    fire.wind_schedule = vec![WindChange {
        at_s: 300.0,
        speed_mps: 3.0,
        dir_deg: 30.0,
    }];
    Scenario {
        preset: Some("hard-tanks-small".into()),
        task: Task::Suppress,
        agents: 8,
        seed: 1,
        duration_s: 900.0,
        dt_s: 0.1,
        terrain: square(300.0),
        fire,
        vehicle: Vehicle {
            max_speed_mps: 3.0,
            suppress_radius_m: 6.0,
            suppress_rate_cells_per_s: 20.0,
            tank_cells: 150,
            refill_s: 15.0,
            ..paper_vehicle()
        },
        control: paper_gains(),
        start: Start {
            region_m: [0.0, 0.0, 140.0, 300.0],
            min_separation_m: 5.0,
            on_cell_centres: false,
        },
        sensing: Sensing { range_m: 120.0 },
        bases: vec![
            Base {
                x_m: 20.0,
                y_m: 20.0,
            },
            Base {
                x_m: 20.0,
                y_m: 280.0,
            },
        ],
        comm: Comm { range_m: 0.0 },
        safety: Safety::default(),
        ipc: IpcSettings::default(),
        hosts: Vec::new(),
    }
}

/// `hard-tanks-km2`: 1 km² at 2 m (500×500 cells) over the shipped map — a meandering river
/// 24 m wide near x = 520 m (fuel 0), dry grass (2.0) around (250, 700), a wet meadow (0.5)
/// at x 650–900, y 100–350 — five fires (one in the grass, one in the meadow, one east of the
/// river), a 2 m/s wind toward the east (the river) that turns north-east at 4 m/s after
/// 15 min; 5 m/min in fuel 1, 20 min of free burning first (fronts of ~6000 cells); 30 UAVs
/// at 5 m/s with tanks of 200 cells (20 cells/s, 10 m radius), refilling in 20 s at two
/// bases, one each side of the river; 30 min.
fn hard_km2() -> Scenario {
    let mut fire = hard_fire(
        vec![
            [230.0, 660.0],
            [300.0, 250.0],
            [420.0, 860.0],
            [760.0, 600.0],
            [780.0, 220.0],
        ],
        "river-km2.asc",
    );
    fire.head_rate_mps = 0.08;
    fire.residence_s = 400.0;
    fire.preburn_s = 1200.0;
    fire.wind_schedule = vec![WindChange {
        at_s: 900.0,
        speed_mps: 4.0,
        dir_deg: 45.0,
    }];
    Scenario {
        preset: Some("hard-tanks-km2".into()),
        task: Task::Suppress,
        agents: 30,
        seed: 1,
        duration_s: 1800.0,
        dt_s: 0.1,
        terrain: Terrain {
            width_m: 1000.0,
            height_m: 1000.0,
            cell_m: 2.0,
        },
        fire,
        vehicle: Vehicle {
            max_speed_mps: 5.0,
            suppress_radius_m: 10.0,
            suppress_rate_cells_per_s: 20.0,
            tank_cells: 200,
            refill_s: 20.0,
            ..paper_vehicle()
        },
        control: paper_gains(),
        start: Start {
            region_m: [0.0, 0.0, 1000.0, 1000.0],
            min_separation_m: 5.0,
            on_cell_centres: false,
        },
        sensing: Sensing { range_m: 0.0 },
        bases: vec![
            Base {
                x_m: 100.0,
                y_m: 100.0,
            },
            Base {
                x_m: 900.0,
                y_m: 900.0,
            },
        ],
        comm: Comm { range_m: 0.0 },
        safety: Safety::default(),
        ipc: IpcSettings::default(),
        hosts: Vec::new(),
    }
}

/// Side of a lattice cell, m: their 50×50 forest becomes 500×500 m.
pub const LATTICE_CELL_M: f64 = 10.0;

/// Their UAV moves one cell (a king's move) per agent step; one agent step is our tick of
/// 1 s, so a diagonal move covers 10·√2 = 14.14 m in a tick: the speed limit lets exactly
/// that through, in any direction (`docs/benchmarks.md`, "Mapping their moves").
pub const LATTICE_MAX_SPEED_MPS: f64 = 14.15;

/// Their fire advances once every 6 agent steps.
pub const LATTICE_FIRE_STEP_S: f64 = 6.0;

/// Their water cap: 10 treatments a tank.
pub const LATTICE_TANK_CELLS: u64 = 10;

/// `lattice-N[-capped]`: Haksar & Schwager's experiment (IROS 2018; their 2018 code, read
/// for `docs/benchmarks.md`) — 50×50 cells, a 4×4 fire at the centre, N UAVs starting on
/// random cells, a fire step per 6 UAV moves, the run over when nothing burns. Capped: 10
/// treatments a tank, one base at their cell (5, 5), i.e. our cell (4, 4).
fn lattice(agents: usize, capped: bool) -> Scenario {
    let side_m = 50.0 * LATTICE_CELL_M;
    let centre_m = side_m / 2.0;
    let fire = Fire {
        model: FireModel::Lattice,
        wind_speed_mps: 0.0,
        preburn_s: 0.0,
        step_s: LATTICE_FIRE_STEP_S,
        ignition_block_cells: 4,
        ..paper_fire(FireModel::Lattice, vec![[centre_m, centre_m]])
    };
    let name = if capped {
        format!("lattice-{agents}-capped")
    } else {
        format!("lattice-{agents}")
    };
    Scenario {
        preset: Some(name),
        task: Task::Suppress,
        agents,
        seed: 1,
        // 600 fire steps: their runs end when nothing burns, which the uncontrolled fire
        // reaches after about 140.
        duration_s: 3600.0,
        dt_s: 1.0,
        terrain: Terrain {
            width_m: side_m,
            height_m: side_m,
            cell_m: LATTICE_CELL_M,
        },
        fire,
        vehicle: Vehicle {
            model: VehicleModel::DoubleIntegrator,
            max_speed_mps: LATTICE_MAX_SPEED_MPS,
            // The lattice treats the cell beneath a UAV; the radius is only the base's reach.
            suppress_radius_m: LATTICE_CELL_M / 2.0,
            suppress_rate_cells_per_s: 0.0,
            tank_cells: if capped { LATTICE_TANK_CELLS } else { 0 },
            // Theirs refill at once: one tick at the base.
            refill_s: 1.0,
            ..paper_vehicle()
        },
        control: Gains {
            // The law written for the lattice; `--controller haksar` flies theirs.
            controller: "frontier".into(),
            ..paper_gains()
        },
        start: Start {
            // Their start cells: x, y in 0..=48 (1-based, so column −1..=47); ours 0..=47.
            region_m: [0.0, 0.0, 48.0 * LATTICE_CELL_M, 48.0 * LATTICE_CELL_M],
            // Theirs may start two on one cell; ours start on distinct cells (a swarm never
            // starts stacked, and the paper's pair potential is infinite at distance 0).
            min_separation_m: LATTICE_CELL_M,
            on_cell_centres: true,
        },
        sensing: Sensing { range_m: 0.0 },
        bases: if capped {
            vec![Base {
                x_m: 4.5 * LATTICE_CELL_M,
                y_m: 4.5 * LATTICE_CELL_M,
            }]
        } else {
            Vec::new()
        },
        comm: Comm { range_m: 0.0 },
        safety: Safety::default(),
        ipc: IpcSettings::default(),
        hosts: Vec::new(),
    }
}
