//! The paper's decentralized gradient laws (Kumar, Cohen & HomChaudhuri 2011, eqs. 12–17,
//! 28, 31, with the signs `docs/design.md` §3 corrects), as a [`Controller`].
//!
//! `u_i = −∇_{q_i}U − ∇_{q_i}V − c·p_i`, with the potentials of
//! [`firefleet_common::potential`]:
//! * **Track** (task 1): the shape function pulls the UAV onto the fitted front, `V = a/r^k`
//!   spreads the UAVs along it. No valid front: brake only (never chase a stale one).
//! * **Suppress** (task 2): every burning cell pulls with `b(1/r − d/r²)` toward itself;
//!   `V = a(ln r + d0/r)` keeps the swarm together yet spread over the fire.
//!
//! The law uses the last-heard states as they are and ignores their ages (the paper assumes
//! perfect communication).
//!
//! **Finite suppressant** (the paper's "return to its base after it has exhausted its fire
//! suppressant", `vehicle.tank_cells`): a UAV whose tank is empty flies to the nearest base —
//! a spring `k = c²/4` toward it (critically damped with the damping c), its pull capped at
//! `c·v` so it cruises at the speed limit v (5 m/s without one) — keeping clear of the others
//! only within `dead_repulsion_m` (a crowd at a base must not hold a UAV off it); the world
//! refills it there, and with a full tank it fights again. With unlimited tanks (`None`), or
//! no base to go to, this never happens and the law is the paper's, bit for bit.
//!
//! **Large fires**: when the observation carries a far-field index (`control.far_field_*`),
//! the cells' pull is summed with it — exact within `far_field_near_m`, grouped beyond
//! (within 1 % of the exact sum at the default setting; `common::farfield`).

use firefleet_common::farfield::{FarField, cell_pull};
use firefleet_common::potential::{ShapeEllipse, away_from, pair_potential};
use firefleet_common::scenario::{Gains, Task};
use firefleet_common::{Control, Scenario};

use crate::controller::{Controller, LawInfo, Observation};

pub const INFO: LawInfo = LawInfo {
    name: "paper",
    description: "the paper's gradient law: pulled by every burning cell (or onto the fitted front), kept apart by a pair potential",
    recommended: false,
    make: |sc| Box::new(PaperLaw::new(sc)),
};

/// The paper's law for the scenario's task and gains.
#[derive(Clone, Debug)]
pub struct PaperLaw {
    task: Task,
    gains: Gains,
    /// Cruise speed toward a base (the speed limit, or 5 m/s without one).
    return_mps: f64,
}

/// Cruise speed to a base when the scenario sets no speed limit.
pub const RETURN_SPEED_MPS: f64 = 5.0;

impl PaperLaw {
    pub fn new(sc: &Scenario) -> Self {
        PaperLaw {
            task: sc.task,
            gains: sc.control.clone(),
            return_mps: if sc.vehicle.max_speed_mps > 0.0 {
                sc.vehicle.max_speed_mps
            } else {
                RETURN_SPEED_MPS
            },
        }
    }
}

impl Controller for PaperLaw {
    fn control(&mut self, obs: &Observation) -> Control {
        if self.task == Task::Suppress
            && obs.tank.is_some_and(|t| t.left_cells == 0)
            && let Some(u) = to_base(&self.gains, self.return_mps, obs)
        {
            return u;
        }
        control(self.task, &self.gains, obs)
    }
}

/// An empty UAV's command: to the nearest base (ties: the lower index), damped, clear of the
/// others within `dead_repulsion_m`. `None` without a base.
pub fn to_base(gains: &Gains, cruise_mps: f64, obs: &Observation) -> Option<Control> {
    let me = obs.me();
    let q = me.pos();
    let base = obs
        .bases
        .iter()
        .map(|b| (b.x_m - q[0]).hypot(b.y_m - q[1]))
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
        .map(|(k, _)| obs.bases[k])?;
    let c = gains.c_damping;
    let k = 0.25 * c * c;
    let (mut fx, mut fy) = (k * (base.x_m - q[0]), k * (base.y_m - q[1]));
    let f = fx.hypot(fy);
    let cap = c * cruise_mps;
    if f > cap {
        fx *= cap / f;
        fy *= cap / f;
    }
    let (mut ux, mut uy) = (fx - c * me.vx_mps, fy - c * me.vy_mps);
    for (j, other) in obs.vehicles.iter().enumerate() {
        if j == obs.id {
            continue;
        }
        let (e, r) = away_from(obs.id, q, j, other.pos());
        // The short-range repulsion a dead vehicle gets: collision avoidance only.
        if let Some((_, dv)) = pair_potential(Task::Suppress, gains, false, r) {
            ux -= dv * e[0];
            uy -= dv * e[1];
        }
    }
    Some(Control {
        ux_mps2: ux,
        uy_mps2: uy,
    })
}

/// The commanded acceleration of agent `obs.id`'s controlled point.
pub fn control(task: Task, gains: &Gains, obs: &Observation) -> Control {
    let i = obs.id;
    assert!(
        i < obs.vehicles.len() && obs.alive.len() == obs.vehicles.len(),
        "observation: id {i}, {} vehicles, alive mask of {}",
        obs.vehicles.len(),
        obs.alive.len()
    );
    let me = &obs.vehicles[i];
    let c = gains.c_damping;
    let (mut ux, mut uy) = (-c * me.vx_mps, -c * me.vy_mps);
    let q = me.pos();
    match task {
        Task::Track => {
            let Some(ellipse) = ShapeEllipse::new(&obs.front) else {
                // No front known: hold still rather than chase a stale one.
                return Control {
                    ux_mps2: ux,
                    uy_mps2: uy,
                };
            };
            let (_, g) = ellipse.h_and_grad(q);
            ux -= gains.track_k_h * g[0];
            uy -= gains.track_k_h * g[1];
        }
        Task::Suppress => {
            let (b, d) = (gains.suppress_b, gains.suppress_d_m);
            let grouped = obs.far_field.filter(|_| gains.far_field_theta > 0.0);
            if let Some(tree) = grouped {
                let ff = FarField {
                    theta: gains.far_field_theta,
                    near_m: gains.far_field_near_m,
                };
                let p = tree.pull(q, b, d, ff);
                ux += p[0];
                uy += p[1];
            }
            let exact: &[firefleet_common::CellIndex] =
                if grouped.is_some() { &[] } else { obs.burning };
            for cell in exact {
                // −∇_{q_i} f(|q − q_i|); nothing exactly over a cell's centre.
                if let Some([px, py]) = cell_pull(cell.centre_m(obs.cell_m), q, b, d) {
                    ux += px;
                    uy += py;
                }
            }
        }
    }
    for (j, (other, &alive)) in obs.vehicles.iter().zip(obs.alive).enumerate() {
        if j == i {
            continue;
        }
        let (e, r) = away_from(i, q, j, other.pos());
        let Some((_, dv)) = pair_potential(task, gains, alive, r) else {
            continue;
        };
        // −∇_{q_i} V(|q_i − q_j|) = −V'(r)·(q_i − q_j)/r.
        ux -= dv * e[0];
        uy -= dv * e[1];
    }
    Control {
        ux_mps2: ux,
        uy_mps2: uy,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firefleet_common::potential::psi_parts;
    use firefleet_common::{CellIndex, FrontEllipse, VehicleState};

    /// The paper's law ignores ages; any slice will do.
    const NO_AGE: &[u32] = &[0; 64];

    /// Knuth's MMIX LCG: a tiny deterministic generator for test configurations.
    struct Lcg(u64);
    impl Lcg {
        fn next_f64(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.next_f64()
        }
    }

    fn gains() -> Gains {
        Gains {
            c_damping: 1.5,
            track_k_h: 200.0,
            track_a: 1.0,
            track_k: 1.0,
            suppress_b: 2.0,
            suppress_d_m: 0.5,
            suppress_a: 0.5,
            suppress_d0_m: 15.0,
            dead_repulsion_m: 3.0,
            far_field_theta: 0.5,
            far_field_near_m: 20.0,
            far_field_min_cells: 2000,
            controller: "paper".into(),
            agents: vec![],
        }
    }

    /// The paper-track-static preset's ellipse.
    fn ellipse() -> FrontEllipse {
        FrontEllipse {
            xc_m: 50.0,
            yc_m: 50.0,
            e_m: 30.0,
            f_m: 18.0,
            alpha_rad: 30f64.to_radians(),
            valid: 1,
            _pad: 0,
        }
    }

    fn at(x_m: f64, y_m: f64) -> VehicleState {
        VehicleState {
            x_m,
            y_m,
            ..Default::default()
        }
    }

    /// N vehicles at rest, uniformly in [lo, hi]², at least `sep_m` apart.
    fn scatter(rng: &mut Lcg, n: usize, lo: f64, hi: f64, sep_m: f64) -> Vec<VehicleState> {
        let mut out: Vec<VehicleState> = Vec::new();
        while out.len() < n {
            let v = at(rng.uniform(lo, hi), rng.uniform(lo, hi));
            if out
                .iter()
                .all(|o| (o.x_m - v.x_m).hypot(o.y_m - v.y_m) >= sep_m)
            {
                out.push(v);
            }
        }
        out
    }

    fn cells_around(cx: u32, cy: u32) -> Vec<CellIndex> {
        // A dozen burning cells: a ragged 4×3 patch.
        let mut out = Vec::new();
        for dx in 0..4 {
            for dy in 0..3 {
                out.push(CellIndex {
                    ix: cx + dx * 2,
                    iy: cy + dy * 3 + dx % 2,
                });
            }
        }
        out
    }

    fn u_all(
        task: Task,
        g: &Gains,
        vs: &[VehicleState],
        alive: &[bool],
        front: FrontEllipse,
        burning: &[CellIndex],
    ) -> Vec<Control> {
        (0..vs.len())
            .map(|id| {
                control(
                    task,
                    g,
                    &Observation {
                        id,
                        vehicles: vs,
                        alive,
                        front,
                        burning,
                        cell_m: 1.0,
                        tick: 0,
                        sim_time_s: 0.0,
                        age_ticks: NO_AGE,
                        far_field: None,
                        tank: None,
                        bases: &[],
                    },
                )
            })
            .collect()
    }

    #[test]
    fn gradients_match_finite_differences_of_u_plus_v() {
        // At rest (p = 0) the control is exactly −∇_{q_i}(U + V); compare with central
        // differences of psi_parts. One vehicle in four is dead and placed within the dead
        // repulsion radius of a live one, so that branch is checked too.
        let g = gains();
        let mut rng = Lcg(12345);
        let burning = cells_around(40, 45);
        let mut worst_rel: f64 = 0.0;
        for task in [Task::Track, Task::Suppress] {
            for _trial in 0..20 {
                let mut vs = scatter(&mut rng, 8, 10.0, 90.0, 4.0);
                let alive: Vec<bool> = (0..vs.len()).map(|i| i % 4 != 3).collect();
                for j in (3..vs.len()).step_by(4) {
                    let near = vs[j - 1];
                    let phi = rng.uniform(0.0, std::f64::consts::TAU);
                    let r = rng.uniform(1.0, 2.5);
                    vs[j] = at(near.x_m + r * phi.cos(), near.y_m + r * phi.sin());
                }
                let us = u_all(task, &g, &vs, &alive, ellipse(), &burning);
                let potential = |vs: &[VehicleState]| {
                    let p = psi_parts(task, &g, vs, &alive, ellipse(), &burning, 1.0);
                    p.u + p.v
                };
                for i in (0..vs.len()).filter(|&i| alive[i]) {
                    let h = 1e-5;
                    let mut grad = [0.0; 2];
                    for (axis, gk) in grad.iter_mut().enumerate() {
                        let mut plus = vs.clone();
                        let mut minus = vs.clone();
                        if axis == 0 {
                            plus[i].x_m += h;
                            minus[i].x_m -= h;
                        } else {
                            plus[i].y_m += h;
                            minus[i].y_m -= h;
                        }
                        *gk = (potential(&plus) - potential(&minus)) / (2.0 * h);
                    }
                    let (ax, ay) = (us[i].ux_mps2, us[i].uy_mps2);
                    let err = (ax + grad[0]).hypot(ay + grad[1]);
                    let scale = grad[0].hypot(grad[1]).max(1e-3);
                    worst_rel = worst_rel.max(err / scale);
                    assert!(
                        err <= 1e-5 * scale,
                        "{task:?} agent {i}: u = ({ax}, {ay}), −∇ = ({}, {})",
                        -grad[0],
                        -grad[1]
                    );
                }
            }
        }
        eprintln!("worst relative gradient error {worst_rel:.2e}");
    }

    /// Semi-implicit Euler double integrator with an optional speed limit (projection of the
    /// new velocity onto the disc, as the world's vehicle model does).
    fn step_all(vs: &mut [VehicleState], us: &[Control], dt_s: f64, v_max_mps: f64) {
        for (v, u) in vs.iter_mut().zip(us) {
            let (mut px, mut py) = (v.vx_mps + u.ux_mps2 * dt_s, v.vy_mps + u.uy_mps2 * dt_s);
            let s = px.hypot(py);
            if v_max_mps > 0.0 && s > v_max_mps {
                px *= v_max_mps / s;
                py *= v_max_mps / s;
            }
            v.vx_mps = px;
            v.vy_mps = py;
            v.x_m += px * dt_s;
            v.y_m += py * dt_s;
        }
    }

    fn min_separation_m(vs: &[VehicleState]) -> f64 {
        let mut m = f64::INFINITY;
        for (i, a) in vs.iter().enumerate() {
            for b in &vs[i + 1..] {
                m = m.min((a.x_m - b.x_m).hypot(a.y_m - b.y_m));
            }
        }
        m
    }

    #[test]
    fn psi_does_not_increase_on_a_static_ellipse() {
        // 10 UAVs, dt = 0.01 s, 60 s, no limits (the analysis assumes none). Semi-implicit
        // Euler is not exactly Ψ-monotone: allow a per-step rise of 1e-6·Ψ(0).
        let g = gains();
        let mut rng = Lcg(7);
        let mut vs = scatter(&mut rng, 10, 20.0, 80.0, 3.0);
        let alive = vec![true; vs.len()];
        let psi =
            |vs: &[VehicleState]| psi_parts(Task::Track, &g, vs, &alive, ellipse(), &[], 1.0).psi();
        let psi0 = psi(&vs);
        let mut prev = psi0;
        let mut worst_rise: f64 = 0.0;
        for _ in 0..6000 {
            let us = u_all(Task::Track, &g, &vs, &alive, ellipse(), &[]);
            step_all(&mut vs, &us, 0.01, 0.0);
            let now = psi(&vs);
            worst_rise = worst_rise.max(now - prev);
            prev = now;
        }
        eprintln!(
            "Ψ: {psi0:.4} -> {prev:.4}; worst per-step rise {worst_rise:.3e} ({:.3e} of Ψ0)",
            worst_rise / psi0
        );
        assert!(worst_rise <= 1e-6 * psi0, "rise {worst_rise} vs Ψ0 {psi0}");
        assert!(prev < 0.5 * psi0, "Ψ must actually fall: {psi0} -> {prev}");
    }

    #[test]
    fn no_collisions_on_the_static_ellipse_or_over_a_fire() {
        // The paper's Proposition 2 with the gains the paper presets ship (all four share
        // them), double integrator, 5 m/s limit, dt = 0.1 s, 300 s, seeds 1–5. Proposition 2
        // only promises r > 0; the presets must keep 1 m. (With the first-draft gains
        // k_h = 200, a = 1 the track task came within 0.83 m: a was too weak.)
        let g = firefleet_common::presets::by_name("paper-track-static")
            .unwrap()
            .control;
        let mut closest_track: f64 = f64::INFINITY;
        let mut closest_suppress: f64 = f64::INFINITY;
        let burning = cells_around(40, 40);
        for seed in 1..=5 {
            for task in [Task::Track, Task::Suppress] {
                let mut rng = Lcg(seed);
                let mut vs = scatter(&mut rng, 10, 0.0, 100.0, 3.0);
                let alive = vec![true; vs.len()];
                let mut closest = f64::INFINITY;
                for _ in 0..3000 {
                    let us = u_all(task, &g, &vs, &alive, ellipse(), &burning);
                    step_all(&mut vs, &us, 0.1, 5.0);
                    closest = closest.min(min_separation_m(&vs));
                }
                match task {
                    Task::Track => closest_track = closest_track.min(closest),
                    Task::Suppress => closest_suppress = closest_suppress.min(closest),
                }
            }
        }
        eprintln!("closest approach: track {closest_track:.3} m, suppress {closest_suppress:.3} m");
        assert!(closest_track > 1.0, "track: {closest_track}");
        assert!(closest_suppress > 1.0, "suppress: {closest_suppress}");
    }

    #[test]
    fn a_burning_cell_attracts() {
        let g = gains();
        let vs = [at(10.0, 20.0)];
        let cell = [CellIndex { ix: 30, iy: 50 }]; // centre (30.5, 50.5)
        let u = control(
            Task::Suppress,
            &g,
            &Observation {
                id: 0,
                vehicles: &vs,
                alive: &[true],
                front: FrontEllipse::default(),
                burning: &cell,
                cell_m: 1.0,
                tick: 0,
                sim_time_s: 0.0,
                age_ticks: NO_AGE,
                far_field: None,
                tank: None,
                bases: &[],
            },
        );
        let to_fire = [30.5 - 10.0, 50.5 - 20.0];
        let cos = (u.ux_mps2 * to_fire[0] + u.uy_mps2 * to_fire[1])
            / (u.ux_mps2.hypot(u.uy_mps2) * to_fire[0].hypot(to_fire[1]));
        assert!(cos > 1.0 - 1e-12, "u = {u:?} does not point at the fire");
    }

    #[test]
    fn track_pulls_onto_the_front_and_brakes_without_one() {
        let g = gains();
        let mut front = ellipse();
        let centre = [at(50.0, 50.0)];
        let obs = |front| Observation {
            id: 0,
            vehicles: &centre,
            alive: &[true],
            front,
            burning: &[],
            cell_m: 1.0,
            tick: 0,
            sim_time_s: 0.0,
            age_ticks: NO_AGE,
            far_field: None,
            tank: None,
            bases: &[],
        };
        // Off the centre a little: pushed outward, toward the front.
        let inside = [at(52.0, 50.0)];
        let u = control(
            Task::Track,
            &g,
            &Observation {
                vehicles: &inside,
                ..obs(front)
            },
        );
        assert!(u.ux_mps2 > 0.0, "{u:?}");
        front.valid = 0;
        let moving = [VehicleState {
            vx_mps: 2.0,
            vy_mps: -1.0,
            ..inside[0]
        }];
        let u = control(
            Task::Track,
            &g,
            &Observation {
                vehicles: &moving,
                ..obs(front)
            },
        );
        assert_eq!((u.ux_mps2, u.uy_mps2), (-3.0, 1.5));
    }

    #[test]
    fn coincident_vehicles_push_apart_finitely() {
        let g = gains();
        let vs = [at(5.0, 5.0), at(5.0, 5.0), at(5.0, 5.0 + 1e-9)];
        let alive = [true, true, false];
        for task in [Task::Track, Task::Suppress] {
            let us = u_all(task, &g, &vs, &alive, ellipse(), &[]);
            assert!(us.iter().all(Control::is_finite), "{us:?}");
            let p = psi_parts(task, &g, &vs, &alive, ellipse(), &[], 1.0);
            assert!(p.psi().is_finite(), "{p:?}");
        }
        // The pair (0, 1) alone, with no fire: equal and opposite.
        let us = u_all(Task::Suppress, &g, &vs[..2], &alive[..2], ellipse(), &[]);
        assert!((us[0].ux_mps2 + us[1].ux_mps2).abs() < 1e-9 * us[0].ux_mps2.abs().max(1.0));
        assert!(us[0].ux_mps2.hypot(us[0].uy_mps2) > 1.0);
    }

    /// Tanks: an empty UAV heads for the nearest base (not the fire), a full or partly full
    /// one — and one with an unlimited tank — flies exactly the paper's law.
    #[test]
    fn an_empty_tank_goes_to_the_nearest_base_and_a_full_one_fights() {
        use crate::controller::Tank;
        use firefleet_common::scenario::Base;
        let sc = firefleet_common::presets::by_name("paper-suppress-single").unwrap();
        let mut law = PaperLaw::new(&sc);
        let vs = [at(50.0, 50.0), at(52.0, 80.0)];
        let cells = cells_around(70, 40);
        let bases = [
            Base {
                x_m: 10.0,
                y_m: 45.0,
            },
            Base {
                x_m: 95.0,
                y_m: 95.0,
            },
        ];
        let obs = |tank| Observation {
            id: 0,
            vehicles: &vs,
            alive: &[true, true],
            front: FrontEllipse::default(),
            burning: &cells,
            cell_m: 1.0,
            tick: 0,
            sim_time_s: 0.0,
            age_ticks: NO_AGE,
            far_field: None,
            tank,
            bases: &bases,
        };
        let paper = control(Task::Suppress, &sc.control, &obs(None));
        for tank in [
            None,
            Some(Tank {
                left_cells: 30,
                capacity_cells: 30,
            }),
            Some(Tank {
                left_cells: 1,
                capacity_cells: 30,
            }),
        ] {
            let u = law.control(&obs(tank));
            assert_eq!(
                (u.ux_mps2.to_bits(), u.uy_mps2.to_bits()),
                (paper.ux_mps2.to_bits(), paper.uy_mps2.to_bits()),
                "{tank:?}"
            );
        }
        let u = law.control(&obs(Some(Tank {
            left_cells: 0,
            capacity_cells: 30,
        })));
        // Toward (10, 45) from (50, 50): west, a little south; the fire is to the east.
        assert!(u.ux_mps2 < 0.0 && u.uy_mps2 < 0.0, "{u:?}");
        let cos = (u.ux_mps2 * -40.0 + u.uy_mps2 * -5.0)
            / (u.ux_mps2.hypot(u.uy_mps2) * 40.0f64.hypot(5.0));
        assert!(cos > 0.999, "{u:?}");
        assert!(paper.ux_mps2 > 0.0, "the fire pulls east: {paper:?}");
    }

    /// With a far-field index the law's pull is within 1 % of the exact law's (away from the
    /// ring's very centre, where the pulls cancel to nothing and any error is all there is:
    /// there it is within 1e-4 of the pulls' sum).
    #[test]
    fn the_far_field_law_is_within_one_percent_of_the_exact_law() {
        use firefleet_common::farfield::CellTree;
        let sc = firefleet_common::presets::by_name("paper-suppress-single").unwrap();
        let mut cells = Vec::new();
        for iy in 0..400u32 {
            for ix in 0..400u32 {
                let r = (ix as f64 - 250.0).hypot(iy as f64 - 180.0);
                if (80.0..86.0).contains(&r) {
                    cells.push(CellIndex { ix, iy });
                }
            }
        }
        let tree = CellTree::build(&cells, 1.0);
        for q in [
            [10.0, 10.0],
            [230.0, 170.0],
            [330.0, 185.0],
            [160.0, 260.0],
            [250.0, 180.0],
        ] {
            let vs = [at(q[0], q[1])];
            let o = |far_field| Observation {
                id: 0,
                vehicles: &vs,
                alive: &[true],
                front: FrontEllipse::default(),
                burning: &cells,
                cell_m: 1.0,
                tick: 0,
                sim_time_s: 0.0,
                age_ticks: NO_AGE,
                far_field,
                tank: None,
                bases: &[],
            };
            let e = control(Task::Suppress, &sc.control, &o(None));
            let a = control(Task::Suppress, &sc.control, &o(Some(&tree)));
            let err = (a.ux_mps2 - e.ux_mps2).hypot(a.uy_mps2 - e.uy_mps2);
            let mag = e.ux_mps2.hypot(e.uy_mps2);
            if q == [250.0, 180.0] {
                // Σ|pull| ≈ b·N/r.
                let sum = 3.0 * cells.len() as f64 / 83.0;
                assert!(err <= 1e-4 * sum, "centre: {a:?} vs exact {e:?}");
            } else {
                assert!(err <= 0.01 * mag, "at {q:?}: {a:?} vs exact {e:?}");
            }
        }
    }

    #[test]
    fn output_does_not_depend_on_the_order_of_the_others() {
        let g = gains();
        let mut rng = Lcg(99);
        let vs = scatter(&mut rng, 9, 0.0, 100.0, 3.0);
        let alive: Vec<bool> = (0..9).map(|i| i != 5).collect();
        let burning = cells_around(30, 60);
        for task in [Task::Track, Task::Suppress] {
            let u = u_all(task, &g, &vs, &alive, ellipse(), &burning)[0];
            // Reverse everyone but agent 0 (which stays at index 0).
            let mut vs2 = vs.clone();
            let mut alive2 = alive.clone();
            vs2[1..].reverse();
            alive2[1..].reverse();
            let u2 = u_all(task, &g, &vs2, &alive2, ellipse(), &burning)[0];
            let err = (u.ux_mps2 - u2.ux_mps2).hypot(u.uy_mps2 - u2.uy_mps2);
            assert!(
                err <= 1e-12 * u.ux_mps2.hypot(u.uy_mps2).max(1.0),
                "{task:?}: {u:?} vs {u2:?}"
            );
        }
    }
}
