//! Types every firefleet process agrees on.
//!
//! The world, the agents and the supervisor are separate OS processes that exchange these
//! types over iceoryx2 shared memory (and, world → supervisor, a pipe), so each is defined
//! exactly once, here: two definitions of one payload type would fail at run time with
//! `IncompatibleTypes`. Messages are named by direction (`world_to_agent`, …). The pure cores
//! (fire, vehicles, control laws) also speak these types, which is what lets the in-process
//! run and the multi-process run produce bit-identical trajectories.

pub mod agent_to_world;
pub mod farfield;
pub mod fuel;
pub mod ipc;
pub mod limits;
pub mod potential;
pub mod presets;
pub mod rng;
pub mod rundir;
pub mod scenario;
pub mod state;
pub mod supervisor_to_world;
pub mod wake;
pub mod world_to_agent;
pub mod world_to_supervisor;

pub use limits::MAX_AGENTS;
pub use scenario::{Scenario, ScenarioError, Task};
pub use state::{CellIndex, Control, FrontEllipse, VehicleState};

/// Version of the world ↔ agent protocol (`docs/protocol.md`). Both sides check it: the
/// world refuses a hello of another version, and an agent refuses a config or broadcast of
/// another version. Version 2 added the tanks to the broadcast (`tank_capacity_cells`,
/// `tank_left_cells`) and the harder-world keys to the scenario.
pub const PROTOCOL_VERSION: u32 = 2;
