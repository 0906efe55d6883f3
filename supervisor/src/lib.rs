//! Runs: the in-process loop, and (ipc) the supervisor that spawns, watches and reaps the
//! world and agent processes.

pub mod bench;
pub mod events;
pub mod faults;
pub mod floor;
pub mod inproc;
pub mod ipc_run;
pub mod rundir;
pub mod signals;
pub mod spawn;
pub mod summary;
