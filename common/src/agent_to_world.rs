//! Agent → world: one command per tick, and the world ↔ supervisor control messages.

use iceoryx2::prelude::ZeroCopySend;

use crate::limits::MAX_AGENTS;
use crate::state::Control;

/// Agent i's answer to the broadcast of `tick`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
pub struct AgentToWorld {
    pub agent_id: u32,
    /// How often this agent id was (re)started; lets the world tell a restarted agent apart.
    pub incarnation: u32,
    /// The agent's process id: the world looks at its scheduler state when it is late.
    pub pid: u32,
    pub _pad: u32,
    /// The tick this command answers.
    pub tick: u64,
    pub control: Control,
    /// CLOCK_MONOTONIC when the agent took the broadcast, and when it sent this.
    pub received_ns: u64,
    pub sent_ns: u64,
}
const _: () = assert!(size_of::<AgentToWorld>() == 56);

/// What the supervisor tells the world (rare, never per tick).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, ZeroCopySend)]
pub struct SupervisorToWorld {
    /// One of the `SUP_*` kinds.
    pub kind: u32,
    pub agent_id: u32,
    pub incarnation: u32,
    pub _pad: u32,
}
const _: () = assert!(size_of::<SupervisorToWorld>() == 16);

/// The agent's process is gone: stop waiting for it, fly its vehicle by the failsafe.
pub const SUP_AGENT_DOWN: u32 = 1;
/// The agent (re)started: wait for it again once it answers.
pub const SUP_AGENT_UP: u32 = 2;
/// Stop the run now (Ctrl-C or a fatal supervisor condition); write what was measured.
pub const SUP_STOP: u32 = 3;
/// The world paused at a fault time (`at` status line); the supervisor acted: go on.
pub const SUP_RESUME: u32 = 4;

/// What the world reports to the supervisor: its progress, and per agent how it answers.
/// Published each tick (latest value only); the supervisor reads it when it wakes.
#[repr(C)]
#[derive(Clone, Copy, Debug, ZeroCopySend)]
pub struct WorldStatus {
    pub tick: u64,
    pub sim_time_s: f64,
    /// 1 once the run is over (the world then writes its outcome and exits).
    pub done: u32,
    pub agents: u32,
    pub deadline_misses: u64,
    pub rejected_commands: u64,
    /// Per agent: the last tick whose command was accepted (u64::MAX: none yet).
    pub last_accepted_tick: [u64; MAX_AGENTS],
    /// Per agent: ticks missed in a row (a hang shows here first).
    pub missed_streak: [u32; MAX_AGENTS],
}
const _: () = assert!(size_of::<WorldStatus>() == 40 + 8 * MAX_AGENTS + 4 * MAX_AGENTS);

impl Default for WorldStatus {
    fn default() -> Self {
        Self {
            tick: 0,
            sim_time_s: 0.0,
            done: 0,
            agents: 0,
            deadline_misses: 0,
            rejected_commands: 0,
            last_accepted_tick: [u64::MAX; MAX_AGENTS],
            missed_streak: [0; MAX_AGENTS],
        }
    }
}
