//! From observation to the command an agent sends: the control law, then the vehicle's
//! acceleration limit. The paper's law is unbounded (far from a small ellipse the shape
//! gradient grows with the cube of the distance); a real flight computer never asks its
//! airframe for more than it can give, and the world refuses commands above the limit.

use firefleet_common::{Control, Scenario};

use crate::controller::{Controller, LawInfo, Observation};

/// One UAV's flight computer: a control law and the airframe's acceleration limit. Both
/// transports fly agents through this, so a law's output is limited the same way in both.
pub struct FlightComputer {
    law: Box<dyn Controller>,
    max_accel_mps2: f64,
}

impl FlightComputer {
    /// A fresh flight computer (a restarted agent gets a fresh one: its law's initial state).
    pub fn new(law: &LawInfo, sc: &Scenario) -> Self {
        FlightComputer {
            law: (law.make)(sc),
            max_accel_mps2: sc.vehicle.max_accel_mps2,
        }
    }

    /// Agent `obs.id`'s command for this tick.
    pub fn command(&mut self, obs: &Observation) -> Control {
        clamp_accel(self.law.control(obs), self.max_accel_mps2)
    }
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
