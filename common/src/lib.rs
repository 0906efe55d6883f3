//! Types every firefleet process agrees on.
//!
//! The world, the agents and the supervisor are separate OS processes that exchange these
//! types over iceoryx2 shared memory (and, world → supervisor, a pipe), so each is defined
//! exactly once, here: two definitions of one payload type would fail at run time with
//! `IncompatibleTypes`. This crate is pure: it does not link iceoryx2 (the payloads only
//! implement its `ZeroCopySend` marker, from iceoryx2's dependency-free traits crate), so
//! `plot`, `eval` and the Python bindings read a run without the process layer; the
//! iceoryx2 plumbing is the `firefleet-ipc` crate. Messages are named by direction (`world_to_agent`, …). The pure cores
//! (fire, vehicles, control laws) also speak these types, which is what lets the in-process
//! run and the multi-process run produce bit-identical trajectories.

pub mod agent_to_world;
pub mod bounded;
pub mod cellgrid;
pub mod clock;
pub mod farfield;
pub mod fuel;
pub mod limits;
pub mod potential;
pub mod presets;
pub mod relay_to_world;
pub mod rng;
pub mod rundir;
pub mod scenario;
pub mod shares;
pub mod state;
pub mod supervisor_to_world;
pub mod wake;
pub mod world_to_agent;
pub mod world_to_supervisor;

pub use limits::MAX_AGENTS;

/// The marker iceoryx2 needs on a payload, re-exported for whoever names it in bounds.
pub use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Implements [`ZeroCopySend`] for a `#[repr(C)]` struct of plain fields, as iceoryx2's
/// derive macro would (without the macro crate and its dependencies): `type_name` is the
/// versioned name the other side matches (none: Rust's own type name, for types that are
/// only ever fields of a payload), and every field must be `ZeroCopySend` itself. The
/// fields are listed as a pattern, so a field added to the struct and not here does not
/// compile.
#[macro_export]
macro_rules! zero_copy_send {
    ($t:ident $(, $name:literal)?, [$($field:ident),* $(,)?]) => {
        // SAFETY: `$t` is `#[repr(C)]` and holds only the fields below, each checked to be
        // `ZeroCopySend` (no pointers, no heap): its bytes mean the same in any process.
        unsafe impl $crate::ZeroCopySend for $t {
            $(
                unsafe fn type_name() -> &'static str {
                    $name
                }
            )?
            fn __is_zero_copy_send(&self) {
                let $t { $($field),* } = self;
                $( $crate::ZeroCopySend::__is_zero_copy_send($field); )*
            }
        }
    };
}
pub use scenario::{Scenario, ScenarioError, Task};
pub use state::{CellIndex, Control, FrontEllipse, VehicleState};

/// Version of the world ↔ agent protocol (`docs/protocol.md`). Both sides check it: the
/// world refuses a hello of another version, and an agent refuses a config or broadcast of
/// another version. Version 2 added the tanks to the broadcast (`tank_capacity_cells`,
/// `tank_left_cells`) and the harder-world keys to the scenario; version 3 lays the
/// broadcast out for 1024 agents (`MAX_AGENTS`).
pub const PROTOCOL_VERSION: u32 = 3;

#[cfg(test)]
mod tests {
    use super::ZeroCopySend;

    /// The names the other side of iceoryx2 matches a payload by (`docs/protocol.md` §2): a
    /// change here is a protocol change.
    #[test]
    fn payload_type_names_are_the_protocols() {
        // SAFETY: `type_name` only returns a static string.
        let name = |f: unsafe fn() -> &'static str| unsafe { f() };
        use crate::{
            agent_to_world as a, state as s, supervisor_to_world as v, world_to_agent as w,
        };
        assert_eq!(
            name(<s::CellIndex as ZeroCopySend>::type_name),
            "firefleet.CellIndex.v1"
        );
        assert_eq!(
            name(<w::WorldToAgentHeader as ZeroCopySend>::type_name),
            "firefleet.WorldToAgentHeader.v3"
        );
        assert_eq!(
            name(<w::HeardVehicle as ZeroCopySend>::type_name),
            "firefleet.HeardVehicle.v1"
        );
        assert_eq!(
            name(<w::ViewsHeader as ZeroCopySend>::type_name),
            "firefleet.ViewsHeader.v1"
        );
        assert_eq!(
            name(<a::AgentToWorld as ZeroCopySend>::type_name),
            "firefleet.AgentToWorld.v1"
        );
        assert_eq!(
            name(<v::SupervisorToWorld as ZeroCopySend>::type_name),
            "firefleet.SupervisorToWorld.v1"
        );
    }
}
