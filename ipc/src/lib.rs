//! The process layer: iceoryx2 inside a host, Zenoh between hosts.
//!
//! The cores (`firefleet-world`, `firefleet-agent`), the run's record and the orchestration
//! (`firefleet-supervisor`: the plan, the sans-IO supervisor machine, the in-process run,
//! `eval`) know nothing of iceoryx2; this crate is where a run becomes processes:
//!
//! | module | what |
//! | --- | --- |
//! | [`namespace`] | a run's iceoryx2 identity: its id, prefix, private root, lock, sweep, clean-up |
//! | [`wake`] | the wake paths' iceoryx2 service variants (semaphore, select) and the deadline alarm |
//! | [`world`] | the world process: the tick driver over iceoryx2 (`firefleet world`) |
//! | [`agent`] | the agent process: one UAV's flight computer (`firefleet agent`, `docs/protocol.md`) |
//! | [`supervise`] | the supervisor's loop around the machine: spawn, reap, signal, tell the world |
//! | [`spawn`] | how a child starts (close-on-exec, `PR_SET_PDEATHSIG`, its own process group) |
//! | [`hosts`] | agents on other hosts over Zenoh: the host daemon (`firefleet host`), the run's side, the relay |
//! | [`bench`], [`floor`], [`rawfloor`] | `firefleet bench`: the swarm against the iceoryx2 and raw floors |
//! | [`bench_hosts`] | `firefleet bench --host`: the remote tick against Zenoh's round trip and the local tick |

pub mod agent;
pub mod bench;
pub mod bench_hosts;
pub mod floor;
pub mod hosts;
pub mod logs;
pub mod namespace;
pub mod rawfloor;
pub mod spawn;
pub mod supervise;
pub mod wake;
pub mod world;
