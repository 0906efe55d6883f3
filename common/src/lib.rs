//! Types every firefleet process agrees on.
//!
//! The world, the agents and the supervisor are separate OS processes that exchange these
//! types over iceoryx2 shared memory, so each is defined exactly once, here: two definitions
//! of one payload type would fail at run time with `IncompatibleTypes`. The pure cores (fire,
//! vehicles, control laws) also speak these types, which is what lets the in-process run and
//! the multi-process run produce bit-identical trajectories.

pub mod agent_to_world;
pub mod ipc;
pub mod limits;
pub mod presets;
pub mod rng;
pub mod scenario;
pub mod state;
pub mod world_to_agent;

pub use limits::MAX_AGENTS;
pub use scenario::{Scenario, ScenarioError, Task};
pub use state::{CellIndex, Control, FrontEllipse, VehicleState};
