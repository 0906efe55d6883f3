//! Runs: the plan resolved once, the in-process run, and (ipc) the supervisor that spawns,
//! watches and reaps the world and agent processes — a sans-IO state machine in a thin loop.

pub mod bench;
pub mod eval;
pub mod events;
pub mod floor;
pub mod inproc;
pub mod ipc_run;
pub mod machine;
pub mod plan;
pub mod rawfloor;
pub mod signals;
pub mod spawn;
pub mod summary;
