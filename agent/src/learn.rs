//! What a learned policy sees: one agent's [`Observation`] as a fixed-length vector
//! (`docs/learning.md` §2 gives every entry).
//!
//! The learning environment and the deployed policy's agent process encode with this one
//! function, from the same observation (the environment builds it as the in-process run
//! does; the process from the broadcast, through the Python binding), so a policy trained in
//! the environment sees, bit for bit, what it sees when it flies as a process. Pure: no
//! clock, no IPC.

use firefleet_common::Scenario;

use crate::controller::Observation;

/// Neighbours described, nearest first (by squared distance, then id).
pub const NEIGHBOURS: usize = 4;
/// Values per neighbour: dx, dy, dvx, dvy, alive, age.
pub const NEIGHBOUR_LEN: usize = 6;
/// The fire map is this many bins a side, centred on the UAV.
pub const FIRE_BINS: usize = 8;
/// Own state: x, y, vx, vy, tank fraction, has a tank, alive, time fraction.
pub const OWN_LEN: usize = 8;
/// After the map: the nearest sensed burning cell (its direction as a unit vector, its
/// distance, any), the sensed cells' centroid (direction, distance), their count.
pub const FIRE_EXTRA_LEN: usize = 8;
/// The nearest base: direction (a unit vector), distance, any.
pub const BASE_LEN: usize = 4;
/// Length of one agent's observation vector.
pub const OBS_LEN: usize =
    OWN_LEN + NEIGHBOURS * NEIGHBOUR_LEN + FIRE_BINS * FIRE_BINS + FIRE_EXTRA_LEN + BASE_LEN;
/// Where each part starts in the vector.
pub const NEIGHBOURS_AT: usize = OWN_LEN;
pub const FIRE_MAP_AT: usize = NEIGHBOURS_AT + NEIGHBOURS * NEIGHBOUR_LEN;
pub const FIRE_EXTRA_AT: usize = FIRE_MAP_AT + FIRE_BINS * FIRE_BINS;
pub const BASE_AT: usize = FIRE_EXTRA_AT + FIRE_EXTRA_LEN;
/// Ages are told up to this many ticks (then 1.0).
pub const AGE_CAP_TICKS: f64 = 100.0;
/// The count of sensed cells reads 1.0 at this many.
pub const CELLS_SCALE: f64 = 1000.0;
/// Half the fire map's side when the scenario senses without limit.
pub const UNLIMITED_VIEW_M: f64 = 100.0;

/// The scales of one scenario's encoding.
#[derive(Clone, Debug, PartialEq)]
pub struct Encoding {
    /// Positions and long vectors are divided by this: the terrain's longer side.
    pub span_m: f64,
    /// Velocities are divided by this: the vehicle's speed limit.
    pub speed_mps: f64,
    /// Half the fire map's side, and the scale of the neighbours' offsets: the sensing range
    /// (or [`UNLIMITED_VIEW_M`], bounded by the span).
    pub view_m: f64,
    pub cell_m: f64,
    pub duration_s: f64,
    bases: Vec<[f64; 2]>,
}

impl Encoding {
    pub fn new(sc: &Scenario) -> Self {
        let span_m = sc.terrain.width_m.max(sc.terrain.height_m);
        let view_m = if sc.sensing.range_m > 0.0 {
            sc.sensing.range_m
        } else {
            UNLIMITED_VIEW_M.min(span_m)
        };
        Encoding {
            span_m,
            speed_mps: sc.vehicle.max_speed_mps.max(1e-9),
            view_m,
            cell_m: sc.terrain.cell_m,
            duration_s: sc.duration_s,
            bases: sc.bases.iter().map(|b| [b.x_m, b.y_m]).collect(),
        }
    }

    /// Writes `obs`'s vector into `out` (length [`OBS_LEN`]).
    pub fn encode(&self, obs: &Observation, out: &mut [f32]) {
        assert_eq!(out.len(), OBS_LEN, "an observation vector is OBS_LEN long");
        let mut v = [0.0f64; OBS_LEN];
        let me = *obs.me();
        let (x, y) = (me.x_m, me.y_m);
        let (l, s, r) = (self.span_m, self.speed_mps, self.view_m);
        let (tank_fraction, has_tank) = match obs.tank {
            Some(t) if t.capacity_cells > 0 => (t.left_cells as f64 / t.capacity_cells as f64, 1.0),
            _ => (1.0, 0.0),
        };
        let flag = |b: bool| if b { 1.0 } else { 0.0 };
        v[..OWN_LEN].copy_from_slice(&[
            x / l,
            y / l,
            me.vx_mps / s,
            me.vy_mps / s,
            tank_fraction,
            has_tank,
            flag(obs.alive.get(obs.id).copied().unwrap_or(false)),
            obs.sim_time_s / self.duration_s.max(1e-9),
        ]);
        // Neighbours: the K nearest others as this UAV heard them.
        let mut near: [(f64, usize); NEIGHBOURS] = [(f64::INFINITY, usize::MAX); NEIGHBOURS];
        for (j, o) in obs.vehicles.iter().enumerate() {
            if j == obs.id {
                continue;
            }
            let (dx, dy) = (o.x_m - x, o.y_m - y);
            let d2 = dx * dx + dy * dy;
            // Insertion into the sorted K: (d2, id) ascending, so ties go to the lower id.
            if let Some(at) = near.iter().position(|&(e, i)| (d2, j) < (e, i)) {
                near[at..].rotate_right(1);
                near[at] = (d2, j);
            }
        }
        for (k, &(_, j)) in near.iter().enumerate() {
            let at = NEIGHBOURS_AT + k * NEIGHBOUR_LEN;
            let slot = &mut v[at..at + NEIGHBOUR_LEN];
            let Some(o) = obs.vehicles.get(j) else {
                // No such neighbour: zeros, not alive, as old as can be told.
                slot.copy_from_slice(&[0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
                continue;
            };
            let age = obs.age_ticks.get(j).copied().unwrap_or(0) as f64;
            slot.copy_from_slice(&[
                (o.x_m - x) / r,
                (o.y_m - y) / r,
                (o.vx_mps - me.vx_mps) / s,
                (o.vy_mps - me.vy_mps) / s,
                flag(obs.alive.get(j).copied().unwrap_or(false)),
                age.min(AGE_CAP_TICKS) / AGE_CAP_TICKS,
            ]);
        }
        // The fire: a map of the sensed burning cells around the UAV (each bin's share of its
        // cells that burn), the nearest one, their centroid and count.
        let bin_m = 2.0 * r / FIRE_BINS as f64;
        let per_bin_cells = ((bin_m / self.cell_m) * (bin_m / self.cell_m)).max(1.0);
        let mut counts = [0u32; FIRE_BINS * FIRE_BINS];
        let (mut best_d2, mut best) = (f64::INFINITY, [0.0, 0.0]);
        let (mut sx, mut sy) = (0.0, 0.0);
        for c in obs.burning {
            let p = c.centre_m(self.cell_m);
            let (dx, dy) = (p[0] - x, p[1] - y);
            sx += dx;
            sy += dy;
            let d2 = dx * dx + dy * dy;
            if d2 < best_d2 {
                best_d2 = d2;
                best = [dx, dy];
            }
            let (bx, by) = ((dx + r) / bin_m, (dy + r) / bin_m);
            if (0.0..FIRE_BINS as f64).contains(&bx) && (0.0..FIRE_BINS as f64).contains(&by) {
                counts[by as usize * FIRE_BINS + bx as usize] += 1;
            }
        }
        for (i, &n) in counts.iter().enumerate() {
            v[FIRE_MAP_AT + i] = (n as f64 / per_bin_cells).min(1.0);
        }
        let m = obs.burning.len();
        let any = m > 0;
        let (near, near_m) = unit(best);
        let (centre, centre_m) = if any {
            unit([sx / m as f64, sy / m as f64])
        } else {
            ([0.0, 0.0], 0.0)
        };
        v[FIRE_EXTRA_AT..FIRE_EXTRA_AT + FIRE_EXTRA_LEN].copy_from_slice(&[
            near[0],
            near[1],
            near_m / l,
            flag(any),
            centre[0],
            centre[1],
            centre_m / l,
            (m as f64 / CELLS_SCALE).min(1.0),
        ]);
        let mut base = (f64::INFINITY, [0.0, 0.0]);
        for b in &self.bases {
            let (dx, dy) = (b[0] - x, b[1] - y);
            let d2 = dx * dx + dy * dy;
            if d2 < base.0 {
                base = (d2, [dx, dy]);
            }
        }
        let (to_base, base_m) = unit(base.1);
        v[BASE_AT..BASE_AT + BASE_LEN].copy_from_slice(&[
            to_base[0],
            to_base[1],
            base_m / l,
            flag(!self.bases.is_empty()),
        ]);
        for (o, x) in out.iter_mut().zip(v) {
            *o = x as f32;
        }
    }
}

/// A vector's direction (a unit vector; zero for the zero vector) and length: a policy turns
/// toward a direction more easily than toward a tiny offset.
fn unit(d: [f64; 2]) -> ([f64; 2], f64) {
    let len = (d[0] * d[0] + d[1] * d[1]).sqrt();
    if len > 0.0 {
        ([d[0] / len, d[1] / len], len)
    } else {
        ([0.0, 0.0], 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller::Tank;
    use firefleet_common::{CellIndex, FrontEllipse, VehicleState};

    fn state(x_m: f64, y_m: f64) -> VehicleState {
        VehicleState {
            x_m,
            y_m,
            ..VehicleState::default()
        }
    }

    /// The vector's parts say what the docs say: own position over the span, the nearest
    /// neighbour first with ties to the lower id, missing neighbours as not alive, a burning
    /// cell in its bin, the nearest base.
    #[test]
    fn every_part_lands_where_the_docs_put_it() {
        let sc = Scenario::preset("hard-tanks-small").unwrap();
        let enc = Encoding::new(&sc);
        assert_eq!(enc.view_m, sc.sensing.range_m);
        let vehicles = [state(100.0, 100.0), state(130.0, 100.0), state(70.0, 100.0)];
        let burning = [CellIndex { ix: 100, iy: 100 }];
        let obs = Observation {
            id: 0,
            tick: 5,
            sim_time_s: 0.5,
            vehicles: &vehicles,
            alive: &[true, true, false],
            age_ticks: &[0, 3, 0],
            front: FrontEllipse::default(),
            burning: &burning,
            cell_m: 1.0,
            far_field: None,
            tank: Some(Tank {
                left_cells: 75,
                capacity_cells: 150,
            }),
            bases: &sc.bases,
        };
        let mut out = [0f32; OBS_LEN];
        enc.encode(&obs, &mut out);
        assert_eq!(out[0], (100.0 / 300.0) as f32);
        assert_eq!(out[4], 0.5, "half a tank");
        assert_eq!(out[5], 1.0);
        // Agents 1 and 2 are equally far: agent 1 (lower id) first.
        let n0 = &out[NEIGHBOURS_AT..NEIGHBOURS_AT + NEIGHBOUR_LEN];
        assert_eq!(n0[0], (30.0 / 120.0) as f32);
        assert_eq!(n0[4], 1.0);
        assert_eq!(n0[5], 0.03);
        let n1 = &out[NEIGHBOURS_AT + NEIGHBOUR_LEN..NEIGHBOURS_AT + 2 * NEIGHBOUR_LEN];
        assert_eq!((n1[0], n1[4]), ((-30.0 / 120.0) as f32, 0.0));
        let n2 = &out[NEIGHBOURS_AT + 2 * NEIGHBOUR_LEN..NEIGHBOURS_AT + 3 * NEIGHBOUR_LEN];
        assert_eq!(n2, [0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        // The cell's centre (100.5, 100.5) is just right of and above the UAV: bin (4, 4).
        let lit: Vec<usize> = (0..FIRE_BINS * FIRE_BINS)
            .filter(|&i| out[FIRE_MAP_AT + i] > 0.0)
            .collect();
        assert_eq!(lit, vec![4 * FIRE_BINS + 4]);
        assert_eq!(out[FIRE_EXTRA_AT + 3], 1.0);
        let half = (0.5f64 / (0.5f64 * 0.5 * 2.0).sqrt()) as f32;
        assert_eq!((out[FIRE_EXTRA_AT], out[FIRE_EXTRA_AT + 1]), (half, half));
        // Nearest base (20, 20): south-west, 80·√2 m away.
        let sw = -(0.5f64.sqrt()) as f32;
        assert!((out[BASE_AT] - sw).abs() < 1e-6 && (out[BASE_AT + 1] - sw).abs() < 1e-6);
        assert_eq!(out[BASE_AT + 2], (80.0 * 2f64.sqrt() / 300.0) as f32);
        assert_eq!(out[BASE_AT + 3], 1.0);
        assert!(out.iter().all(|v| v.is_finite()));
    }
}
