//! Runs: the in-process loop, and (ipc) the supervisor that spawns, watches and reaps the
//! world and agent processes.

pub mod inproc;
pub mod rundir;
pub mod signals;
pub mod summary;
