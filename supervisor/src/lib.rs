//! Runs, without the process layer: the plan resolved once, the in-process run, `eval`, and
//! the supervisor's decisions as a sans-IO state machine. The loop that spawns, watches and
//! reaps real processes around that machine is `firefleet_ipc::supervise`; nothing here links
//! iceoryx2.

pub mod book;
pub mod env;
pub mod eval;
pub mod flight;
pub mod inproc;
pub mod machine;
pub mod plan;
pub mod scale;
pub mod signals;
pub mod summary;
