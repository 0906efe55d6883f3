//! From observation to the command an agent sends: the control law, then the vehicle's
//! acceleration limit. The paper's law is unbounded (far from a small ellipse the shape
//! gradient grows with the cube of the distance); a real flight computer never asks its
//! airframe for more than it can give, and the world refuses commands above the limit.

use firefleet_common::{Control, Scenario};

use crate::control::{self, Observation};

/// Agent `obs.id`'s command for this tick.
pub fn command(sc: &Scenario, obs: &Observation) -> Control {
    let u = control::control(sc.task, &sc.control, obs);
    clamp_accel(u, sc.vehicle.max_accel_mps2)
}

/// Scales `u` down to `max_mps2` (0 = no limit), keeping its direction.
pub fn clamp_accel(u: Control, max_mps2: f64) -> Control {
    let n = u.ux_mps2.hypot(u.uy_mps2);
    if max_mps2 > 0.0 && n > max_mps2 {
        let k = max_mps2 / n;
        Control {
            ux_mps2: u.ux_mps2 * k,
            uy_mps2: u.uy_mps2 * k,
        }
    } else {
        u
    }
}
