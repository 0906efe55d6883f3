//! Vehicle dynamics: what a commanded acceleration `u` does to one vehicle over one tick.
//!
//! Pure functions, no clock: the world calls [`step`] with its `dt_s`, so the in-process and
//! the multi-process runs integrate bit-identically.
//!
//! Two models (scenario `vehicle.model`):
//! * **Double integrator** (paper eq. 18), `q̈ = u`, integrated with semi-implicit
//!   (symplectic) Euler: `p += u·dt; q += p·dt`. Symplectic matters: with the stiff
//!   potentials of the control laws, a non-symplectic scheme pumps energy into the swarm and
//!   Ψ (eq. 19) would grow from the integrator alone.
//! * **Unicycle** (paper eqs. 5–11): a body with centre C, heading θ, speed Ẋ_T and turn rate
//!   ω, mass M and inertia J. The control laws steer the point P = C + L(cosθ, sinθ); the
//!   force F and torque T that make P accelerate at exactly `u` come from inverting eq. 10
//!   (eq. 11), and the body is integrated with RK4 sub-steps, `u` held over the tick (a
//!   zero-order hold, as a real flight computer applies it). P then moves as the *exact*
//!   solution of `q̈ = u` under that hold, `q += p·dt + ½u·dt²` — which differs from the
//!   semi-implicit Euler double integrator by exactly `(dt/2)·(p_end − p_start)` (the sum of
//!   the `½u·dt²` terms), a bounded offset, not a drift.
//!
//! Limits (each off when 0): `|u| ≤ max_accel_mps2`, then `|p| ≤ max_speed_mps` on the
//! controlled point, then (unicycle) `|ω| ≤ max_turn_rate_radps`. The turn-rate clamp
//! deliberately breaks the exact linearisation: a real aircraft cannot turn arbitrarily fast.

use firefleet_common::scenario::{Vehicle, VehicleModel};
use firefleet_common::{Control, VehicleState};

/// Largest body rotation one RK4 sub-step may cover (radians). The unicycle's internal
/// dynamics (the body swinging in behind P) have a time constant L/|p| — 0.1 s for the paper
/// presets (L = 0.5 m, 5 m/s), as short as a tick — so a tick is split until each sub-step
/// turns the body by at most this much. Measured over 100 s of busy manoeuvres at dt = 0.1 s
/// (see the tests): P stays within 1.6e-5 m of the exact solution at 0.03 rad (2.4e-4 m at
/// 0.05 rad, 1.5e-5 m at 0.02 rad); about 35 sub-steps per tick at the presets' 5 m/s.
const MAX_SUBSTEP_ROTATION_RAD: f64 = 0.03;

/// Upper bound on RK4 sub-steps per tick (a bounded loop whatever the state holds).
const MAX_SUBSTEPS: usize = 1024;

/// Below this speed a double integrator keeps its last heading (atan2 of noise is noise).
const HEADING_MIN_SPEED_MPS: f64 = 1e-9;

/// A vehicle at rest at `(x_m, y_m)` facing `heading_rad`. For the unicycle `(x_m, y_m)` is
/// the controlled point P; the body centre is `P − L(cosθ, sinθ)`.
pub fn spawn(model: &Vehicle, x_m: f64, y_m: f64, heading_rad: f64) -> VehicleState {
    // Same state for both models: the unicycle's centre is derived from P and θ on demand.
    let _ = model;
    VehicleState {
        x_m,
        y_m,
        vx_mps: 0.0,
        vy_mps: 0.0,
        heading_rad: wrap_angle_rad(heading_rad),
        speed_mps: 0.0,
        omega_radps: 0.0,
    }
}

/// The failsafe command for a vehicle whose agent is dead, hung or late (`docs/design.md` §2): pure
/// damping `u = −c·p`, which brings it to rest without reference to anyone else.
pub fn failsafe(v: &VehicleState, c_damping: f64) -> Control {
    Control {
        ux_mps2: -c_damping * v.vx_mps,
        uy_mps2: -c_damping * v.vy_mps,
    }
}

/// The body centre C of a unicycle (P − L·(cosθ, sinθ)); for the double integrator, the point
/// itself.
pub fn body_centre_m(v: &VehicleState, model: &Vehicle) -> [f64; 2] {
    match model.model {
        VehicleModel::DoubleIntegrator => [v.x_m, v.y_m],
        VehicleModel::Unicycle => {
            let (s, c) = v.heading_rad.sin_cos();
            [v.x_m - model.offset_m * c, v.y_m - model.offset_m * s]
        }
    }
}

/// Applies `u` (the commanded acceleration of the controlled point) for `dt_s` seconds.
///
/// A non-finite `u` is replaced by zero acceleration: the world should already have swapped
/// it for [`failsafe`], but NaN must never enter the state, where it would poison Ψ, the
/// separation metric and every neighbour's control.
pub fn step(v: &mut VehicleState, u: Control, model: &Vehicle, dt_s: f64) {
    assert!(
        dt_s.is_finite() && dt_s > 0.0,
        "dt_s must be > 0, got {dt_s}"
    );
    let u = if u.is_finite() { u } else { Control::default() };
    let u = limit(v, u, model, dt_s);
    match model.model {
        VehicleModel::DoubleIntegrator => step_double_integrator(v, u, dt_s),
        VehicleModel::Unicycle => step_unicycle(v, u, model, dt_s),
    }
    debug_assert!(
        v.fields().iter().all(|x| x.is_finite()),
        "vehicle state went non-finite: {v:?}"
    );
}

/// The acceleration and speed limits, in that order.
///
/// The speed limit projects the velocity the command would produce, `p + u·dt`, onto the
/// disc `|p| ≤ max_speed` and takes the acceleration that reaches that point. Projection
/// rather than scaling `u`: at top speed, a sideways command still turns the vehicle
/// (scaling would have to cancel it entirely). Projection onto a convex set never moves two
/// points further apart, so when `|p| ≤ max_speed` the result is no longer than `u` and the
/// acceleration limit still holds. Only when `|p|` already exceeds the limit (the turn-rate
/// clamp can cause that) may the projection ask for more than `max_accel`; it is then
/// shortened again, and the speed comes down over several ticks.
fn limit(v: &VehicleState, u: Control, model: &Vehicle, dt_s: f64) -> Control {
    let (mut ux, mut uy) = (u.ux_mps2, u.uy_mps2);
    let a_max = model.max_accel_mps2;
    let clamp_accel = |ux: &mut f64, uy: &mut f64| {
        if a_max > 0.0 {
            let a = ux.hypot(*uy);
            if a > a_max {
                *ux *= a_max / a;
                *uy *= a_max / a;
            }
        }
    };
    clamp_accel(&mut ux, &mut uy);
    let v_max = model.max_speed_mps;
    if v_max > 0.0 {
        let (wx, wy) = (v.vx_mps + ux * dt_s, v.vy_mps + uy * dt_s);
        let w = wx.hypot(wy);
        if w > v_max {
            let k = v_max / w;
            ux = (wx * k - v.vx_mps) / dt_s;
            uy = (wy * k - v.vy_mps) / dt_s;
            clamp_accel(&mut ux, &mut uy);
        }
    }
    Control {
        ux_mps2: ux,
        uy_mps2: uy,
    }
}

fn step_double_integrator(v: &mut VehicleState, u: Control, dt_s: f64) {
    v.vx_mps += u.ux_mps2 * dt_s;
    v.vy_mps += u.uy_mps2 * dt_s;
    v.x_m += v.vx_mps * dt_s;
    v.y_m += v.vy_mps * dt_s;
    v.speed_mps = v.vx_mps.hypot(v.vy_mps);
    // The double integrator has no body; heading is the direction of travel, and ω its rate
    // of change over the tick, so logs and plots read the same for both models.
    if v.speed_mps > HEADING_MIN_SPEED_MPS {
        let heading = v.vy_mps.atan2(v.vx_mps);
        v.omega_radps = wrap_angle_rad(heading - v.heading_rad) / dt_s;
        v.heading_rad = heading;
    } else {
        v.omega_radps = 0.0;
    }
}

/// Body state of the unicycle: centre (x, y), heading θ, speed Ẋ_T, turn rate ω.
#[derive(Clone, Copy, Debug)]
struct Body {
    x_m: f64,
    y_m: f64,
    theta_rad: f64,
    v_mps: f64,
    omega_radps: f64,
}

impl Body {
    fn add(self, d: Body, h: f64) -> Body {
        Body {
            x_m: self.x_m + h * d.x_m,
            y_m: self.y_m + h * d.y_m,
            theta_rad: self.theta_rad + h * d.theta_rad,
            v_mps: self.v_mps + h * d.v_mps,
            omega_radps: self.omega_radps + h * d.omega_radps,
        }
    }
}

/// Force and torque that give P the acceleration `u` (paper eq. 11).
///
/// Eq. 10 reads `u = A·[F, T] + b` with `A = [[cosθ/M, −L·sinθ/J], [sinθ/M, L·cosθ/J]]`
/// (det A = L/(MJ), never 0 for L > 0) and `b` the velocity terms of P's acceleration. The
/// analytic inverse is `A⁻¹ = [[M·cosθ, M·sinθ], [−J·sinθ/L, J·cosθ/L]]`: F is M times the
/// along-heading part of `u − b`, T is J/L times its across part.
/// `(s, c)` is the body heading's sine and cosine (taken once per stage by the caller).
fn force_torque(b: &Body, (s, c): (f64, f64), u: Control, model: &Vehicle) -> (f64, f64) {
    let (m, j, l) = (model.mass_kg, model.inertia_kgm2, model.offset_m);
    let (v, w) = (b.v_mps, b.omega_radps);
    // b of eq. 10: P's acceleration with F = T = 0.
    let bx = -v * s * w - l * c * w * w;
    let by = v * c * w - l * s * w * w;
    let (rx, ry) = (u.ux_mps2 - bx, u.uy_mps2 - by);
    let force_n = m * (c * rx + s * ry);
    let torque_nm = j / l * (-s * rx + c * ry);
    (force_n, torque_nm)
}

/// Time derivative of the body state (eqs. 5 and 9) under the eq. 11 force and torque. One
/// `sin_cos` of the heading serves both (the substeps' trigonometry was most of a tick's
/// integration at 256 UAVs).
fn body_rate(b: &Body, u: Control, model: &Vehicle) -> Body {
    let (s, c) = b.theta_rad.sin_cos();
    let (force_n, torque_nm) = force_torque(b, (s, c), u, model);
    Body {
        x_m: b.v_mps * c,
        y_m: b.v_mps * s,
        theta_rad: b.omega_radps,
        v_mps: force_n / model.mass_kg,
        omega_radps: torque_nm / model.inertia_kgm2,
    }
}

fn step_unicycle(v: &mut VehicleState, u: Control, model: &Vehicle, dt_s: f64) {
    let l = model.offset_m;
    let (s, c) = v.heading_rad.sin_cos();
    let mut b = Body {
        x_m: v.x_m - l * c,
        y_m: v.y_m - l * s,
        theta_rad: v.heading_rad,
        v_mps: v.speed_mps,
        omega_radps: v.omega_radps,
    };
    // Bound on the body's turn rate during the tick: its current ω, plus what P's speed at
    // the end of the tick can demand (|Lω| ≤ |p|), plus what the command can add.
    let p_end_mps = v.vx_mps.hypot(v.vy_mps) + u.ux_mps2.hypot(u.uy_mps2) * dt_s;
    let rate_radps = b.omega_radps.abs() + p_end_mps / l;
    let n = ((rate_radps * dt_s / MAX_SUBSTEP_ROTATION_RAD).ceil() as usize).clamp(1, MAX_SUBSTEPS);
    let h = dt_s / n as f64;
    let w_max = model.max_turn_rate_radps;
    for _ in 0..n {
        let k1 = body_rate(&b, u, model);
        let k2 = body_rate(&b.add(k1, h / 2.0), u, model);
        let k3 = body_rate(&b.add(k2, h / 2.0), u, model);
        let k4 = body_rate(&b.add(k3, h), u, model);
        b = Body {
            x_m: b.x_m + h / 6.0 * (k1.x_m + 2.0 * k2.x_m + 2.0 * k3.x_m + k4.x_m),
            y_m: b.y_m + h / 6.0 * (k1.y_m + 2.0 * k2.y_m + 2.0 * k3.y_m + k4.y_m),
            theta_rad: b.theta_rad
                + h / 6.0 * (k1.theta_rad + 2.0 * k2.theta_rad + 2.0 * k3.theta_rad + k4.theta_rad),
            v_mps: b.v_mps + h / 6.0 * (k1.v_mps + 2.0 * k2.v_mps + 2.0 * k3.v_mps + k4.v_mps),
            omega_radps: b.omega_radps
                + h / 6.0
                    * (k1.omega_radps
                        + 2.0 * k2.omega_radps
                        + 2.0 * k3.omega_radps
                        + k4.omega_radps),
        };
        if w_max > 0.0 {
            b.omega_radps = b.omega_radps.clamp(-w_max, w_max);
        }
    }
    let theta = wrap_angle_rad(b.theta_rad);
    let (s, c) = theta.sin_cos();
    v.x_m = b.x_m + l * c;
    v.y_m = b.y_m + l * s;
    // Eq. 7 differentiated once: P's velocity.
    v.vx_mps = b.v_mps * c - l * b.omega_radps * s;
    v.vy_mps = b.v_mps * s + l * b.omega_radps * c;
    v.heading_rad = theta;
    v.speed_mps = b.v_mps;
    v.omega_radps = b.omega_radps;
}

/// An angle brought into (−π, π], so headings stay small numbers over long runs.
fn wrap_angle_rad(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI { w + TAU } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firefleet_common::rng::SplitMix64;

    fn model(kind: VehicleModel) -> Vehicle {
        Vehicle {
            model: kind,
            max_speed_mps: 0.0,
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

    /// A smooth but busy command sequence: turns, reversals (which swing the unicycle body
    /// round), and speeds up to a few m/s.
    fn command(t_s: f64, k: usize) -> Control {
        let phase = k as f64;
        Control {
            ux_mps2: 1.5 * (0.31 * t_s + phase).sin() + 0.4 * (1.7 * t_s).cos(),
            uy_mps2: 1.5 * (0.23 * t_s + 2.0 * phase).cos() - 0.3 * (1.1 * t_s).sin(),
        }
    }

    #[test]
    fn unicycle_point_p_follows_the_exact_double_integrator() {
        // 100 s at dt = 0.1 s from several headings, against the exact zero-order-hold
        // solution q += p·dt + ½u·dt², and against the semi-implicit Euler double integrator
        // corrected by its known offset (dt/2)·(p_end − p_start).
        let dt_s = 0.1;
        let uni = model(VehicleModel::Unicycle);
        let di = model(VehicleModel::DoubleIntegrator);
        let mut worst_exact_m: f64 = 0.0;
        let mut worst_di_m: f64 = 0.0;
        let mut worst_vel_mps: f64 = 0.0;
        let mut raw_di_m: f64 = 0.0;
        for k in 0..6 {
            let heading = -3.0 + k as f64;
            let mut a = spawn(&uni, 10.0, -5.0, heading);
            let mut d = spawn(&di, 10.0, -5.0, heading);
            let (mut qx, mut qy, mut px, mut py) = (10.0, -5.0, 0.0, 0.0);
            for n in 0..1000 {
                let u = command(n as f64 * dt_s, k);
                step(&mut a, u, &uni, dt_s);
                step(&mut d, u, &di, dt_s);
                qx += px * dt_s + 0.5 * u.ux_mps2 * dt_s * dt_s;
                qy += py * dt_s + 0.5 * u.uy_mps2 * dt_s * dt_s;
                px += u.ux_mps2 * dt_s;
                py += u.uy_mps2 * dt_s;
                worst_exact_m = worst_exact_m.max((a.x_m - qx).hypot(a.y_m - qy));
                worst_vel_mps = worst_vel_mps.max((a.vx_mps - px).hypot(a.vy_mps - py));
                raw_di_m = raw_di_m.max((a.x_m - d.x_m).hypot(a.y_m - d.y_m));
                let (ox, oy) = (0.5 * dt_s * d.vx_mps, 0.5 * dt_s * d.vy_mps);
                worst_di_m = worst_di_m.max((a.x_m + ox - d.x_m).hypot(a.y_m + oy - d.y_m));
            }
        }
        eprintln!(
            "unicycle P vs exact: {worst_exact_m:.3e} m, {worst_vel_mps:.3e} m/s; \
             vs semi-implicit DI: {raw_di_m:.3e} m raw, {worst_di_m:.3e} m offset-corrected"
        );
        assert!(worst_exact_m < 1e-3, "{worst_exact_m}");
        assert!(worst_vel_mps < 1e-3, "{worst_vel_mps}");
        assert!(worst_di_m < 1e-3, "{worst_di_m}");
    }

    #[test]
    fn speed_limit_holds_for_both_models() {
        for kind in [VehicleModel::DoubleIntegrator, VehicleModel::Unicycle] {
            let mut m = model(kind);
            m.max_speed_mps = 5.0;
            m.max_accel_mps2 = 3.0;
            let mut v = spawn(&m, 0.0, 0.0, 0.3);
            let mut rng = SplitMix64::new(11);
            let mut top: f64 = 0.0;
            for n in 0..3000 {
                // Long pushes one way, then random yanks.
                let u = if n < 1000 {
                    Control {
                        ux_mps2: 50.0,
                        uy_mps2: 20.0,
                    }
                } else {
                    Control {
                        ux_mps2: rng.uniform(-40.0, 40.0),
                        uy_mps2: rng.uniform(-40.0, 40.0),
                    }
                };
                let before = v;
                step(&mut v, u, &m, 0.1);
                let a = (v.vx_mps - before.vx_mps).hypot(v.vy_mps - before.vy_mps) / 0.1;
                assert!(a <= 3.0 + 1e-6, "{kind:?}: |Δp/dt| = {a}");
                top = top.max(v.vx_mps.hypot(v.vy_mps));
            }
            eprintln!("{kind:?}: top speed {top}");
            assert!(top <= 5.0 + 1e-6, "{kind:?}: {top}");
            assert!(
                top > 4.9,
                "{kind:?}: the limit, not something else, capped it"
            );
        }
    }

    #[test]
    fn turn_rate_limit_holds() {
        let mut m = model(VehicleModel::Unicycle);
        m.max_turn_rate_radps = 0.3;
        let free = model(VehicleModel::Unicycle);
        let mut v = spawn(&m, 0.0, 0.0, 0.0);
        let mut unlimited = v;
        let mut peak_free: f64 = 0.0;
        for n in 0..300 {
            // Fly forward at 6 m/s, then a hard sideways pull, then brake.
            let u = match n {
                0..30 => Control {
                    ux_mps2: 2.0,
                    uy_mps2: 0.0,
                },
                30..50 => Control {
                    ux_mps2: 0.0,
                    uy_mps2: 6.0,
                },
                _ => failsafe(&v, 1.5),
            };
            step(&mut v, u, &m, 0.1);
            step(&mut unlimited, u, &free, 0.1);
            assert!(v.omega_radps.abs() <= 0.3, "{}", v.omega_radps);
            assert!(v.x_m.is_finite() && v.vx_mps.is_finite());
            peak_free = peak_free.max(unlimited.omega_radps.abs());
        }
        eprintln!("unlimited peak turn rate {peak_free:.3} rad/s");
        assert!(
            peak_free > 0.6,
            "the manoeuvre must need the limit: {peak_free}"
        );
    }

    #[test]
    fn failsafe_brings_a_moving_vehicle_to_rest() {
        for kind in [VehicleModel::DoubleIntegrator, VehicleModel::Unicycle] {
            let m = model(kind);
            let mut v = spawn(&m, 0.0, 0.0, 1.0);
            for _ in 0..30 {
                step(
                    &mut v,
                    Control {
                        ux_mps2: 1.0,
                        uy_mps2: 1.5,
                    },
                    &m,
                    0.1,
                );
            }
            assert!(v.vx_mps.hypot(v.vy_mps) > 3.0);
            for _ in 0..300 {
                let u = failsafe(&v, 1.5);
                step(&mut v, u, &m, 0.1);
            }
            let speed = v.vx_mps.hypot(v.vy_mps);
            assert!(speed < 1e-3, "{kind:?}: {speed}");
            assert!(
                v.speed_mps.abs() < 1e-3 && v.omega_radps.abs() < 1e-2,
                "{v:?}"
            );
        }
    }

    #[test]
    fn non_finite_command_never_enters_the_state() {
        let m = model(VehicleModel::Unicycle);
        let mut v = spawn(&m, 1.0, 2.0, 0.0);
        step(
            &mut v,
            Control {
                ux_mps2: f64::NAN,
                uy_mps2: 1.0,
            },
            &m,
            0.1,
        );
        assert_eq!((v.x_m, v.y_m, v.vx_mps), (1.0, 2.0, 0.0));
    }

    #[test]
    fn unicycle_spawn_puts_p_ahead_of_the_centre() {
        let m = model(VehicleModel::Unicycle);
        let v = spawn(&m, 3.0, 4.0, std::f64::consts::FRAC_PI_2);
        let c = body_centre_m(&v, &m);
        assert!(
            (c[0] - 3.0).abs() < 1e-12 && (c[1] - 3.5).abs() < 1e-12,
            "{c:?}"
        );
    }
}
