//! The paper's four experiments, built in (`docs/presets.md`).
//!
//! The paper states neither gains nor spread rates. The values here were chosen by measuring
//! over seeds 1–5 (docs/presets.md has the sweeps, the results and the law's weak points):
//!
//! * Fire: head rate 0.4 m/s, length-to-breadth from a 2.9 m/s wind (Anderson: LB ≈ 1.87, so
//!   the flank rate is ≈ 0.116 m/s and the back rate ≈ 0.034 m/s), residence 240 s, 300 s of
//!   free burning before the UAVs start in the suppress presets (see [`SUPPRESS_PREBURN_S`]),
//!   the fire stepped once a second. UAVs put out every burning cell within 10 m at once, as
//!   the paper assumes (`suppress_rate_cells_per_s = 0`). The grid fire uses a
//!   neighbourhood of radius 5 cells. After 180 s of free burning, radius 3 (16 spread
//!   directions) burns 2305 cells, 10 % short of the analytic ellipse's 2564 m²; radius 5
//!   burns 2527 cells (−1.4 %).
//! * Suppress: b = 3, d = 0.5 m, a = 2, d0 = 40 m, c = 1.5, speed limit 5 m/s. The cell
//!   potential b·ln r is 2-D gravity. Inside a ring of burning cells its pull cancels, and
//!   the part of the fire under the swarm is put out within seconds, so what burns on is a ring
//!   that does not pull the UAVs out to it. With d0 = 15 m the swarm bunched up and the ring
//!   escaped: 3 (a = 0.5) or 4 (a = 2) seeds of 5 burnt 92–99 % of the terrain in the double
//!   fire. A repulsion range d0 = 40 m with a = 2 spreads the swarm onto the ring. b/a = 1.5
//!   keeps the pull of the last few cells ahead of the swarm's cohesion: at a = 16, 1–10 cells
//!   stayed alight for minutes, the local minimum the paper warns of.
//! * Track: k_h = 1000, a = 200 (k = 1, the paper's), c = 1.5. h = (Q − 1)² is dimensionless,
//!   so its pull falls with the ellipse size as 1/e², and k_h must be large. The repulsion a/r
//!   must be strong enough to even the UAVs out along the front within the 5 min: a = 1 left
//!   gaps 1.8–6 times the even one, and UAVs came within 0.06 m of each other while
//!   converging. It must also leave them on the front: the outward offset grows with a/k_h
//!   (≈ 0.1 m here). k_h = 5000 is too stiff for 0.1 s steps: front distance 0.3–0.5 m,
//!   closest approach 0.77 m.
//! * Vehicles: the paper's unicycle with point-P feedback linearisation, P 0.5 m ahead of
//!   the centre, M = 1 kg, J = 1 kg·m², 5 m/s speed limit on P.

use crate::scenario::{
    EllipseSpec, Fire, FireModel, Gains, Scenario, Start, Task, Terrain, Vehicle, VehicleModel,
};

/// Name and one-line description of each built-in preset.
pub const PRESETS: [(&str, &str); 4] = [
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
];

/// Free burning before the UAVs start, suppress presets. 300 s (not the 180 s first tried): with
/// 180 s the swarm puts either fire out in under a minute, far from the paper's "just before
/// 5 min" and "about 10 min"; 300 s gives 77–225 s and 109–332 s over seeds 1–5.
pub const SUPPRESS_PREBURN_S: f64 = 300.0;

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
    }
}

fn square(side_m: f64) -> Terrain {
    Terrain {
        width_m: side_m,
        height_m: side_m,
        cell_m: 1.0,
    }
}

fn suppress_single() -> Scenario {
    let mut fire = paper_fire(FireModel::Grid, vec![[40.0, 40.0]]);
    fire.preburn_s = SUPPRESS_PREBURN_S;
    Scenario {
        preset: Some("paper-suppress-single".into()),
        task: Task::Suppress,
        agents: 10,
        seed: 1,
        duration_s: 600.0,
        dt_s: 0.1,
        terrain: square(100.0),
        fire,
        vehicle: paper_vehicle(),
        control: paper_gains(),
        start: Start {
            region_m: [0.0, 0.0, 100.0, 100.0],
            min_separation_m: 3.0,
        },
    }
}

fn suppress_double() -> Scenario {
    Scenario {
        preset: Some("paper-suppress-double".into()),
        duration_s: 1200.0,
        fire: Fire {
            preburn_s: SUPPRESS_PREBURN_S,
            ..paper_fire(FireModel::Grid, vec![[25.0, 25.0], [75.0, 75.0]])
        },
        ..suppress_single()
    }
}

fn track_static() -> Scenario {
    Scenario {
        preset: Some("paper-track-static".into()),
        task: Task::Track,
        duration_s: 300.0,
        fire: paper_fire(FireModel::StaticEllipse, vec![]),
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
        },
        ..suppress_single()
    }
}
