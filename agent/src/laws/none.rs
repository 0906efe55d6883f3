//! `none`: the uncontrolled baseline every benchmark table needs. Each UAV holds its position
//! and treats (or puts out) nothing: the world reads the law from the scenario
//! (`Scenario::treats`), so the fire burns as if there were no swarm.

use firefleet_common::Control;

use crate::controller::{Controller, LawInfo, Observation};
use crate::laws::lattice_view::hold;

pub const INFO: LawInfo = LawInfo {
    name: firefleet_common::scenario::NO_CONTROL_LAW,
    description: "the uncontrolled baseline: every UAV holds its position and treats nothing",
    recommended: false,
    make: |sc| Box::new(NoControl { dt_s: sc.dt_s }),
};

pub struct NoControl {
    dt_s: f64,
}

impl Controller for NoControl {
    fn control(&mut self, obs: &Observation) -> Control {
        hold(obs, self.dt_s)
    }
}
