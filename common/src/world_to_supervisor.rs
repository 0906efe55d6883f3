//! World → supervisor: what the world tells the process that watches it.
//!
//! One JSON object per line on the world's stdout (a pipe only the supervisor reads).
//! A pipe keeps order and ends with EOF after the last line, which is what lets the
//! supervisor tell a world that finished (it said [`WorldEvent::Done`], then exited) from one
//! that died: it decides only once it has both reaped the world and read its output to EOF.

use serde::{Deserialize, Serialize};

use crate::agent_to_world::Refusal;
use crate::rundir::WorldOutcome;
use crate::rundir::events::CommFaultAction;

/// A process action the world asks the supervisor for, before a tick (the fault timeline
/// runs in sim time in the world; the supervisor owns the processes). `fault` indexes the
/// run's expanded fault schedule.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "do", rename_all = "kebab-case")]
pub enum ProcessAction {
    /// SIGKILL agent `id`.
    Kill { id: usize, fault: usize },
    /// SIGTERM agent `id` (SIGKILL after a grace if it does not exit).
    Term { id: usize, fault: usize },
    /// SIGSTOP agent `id`: a hang begins.
    Stop { id: usize, fault: usize },
    /// SIGCONT agent `id`: the hang ends.
    Cont { id: usize, fault: usize },
    /// Start agent `id` again as `incarnation` (restart policy).
    Restart { id: usize, incarnation: u32 },
    /// SIGKILL the world itself (the asker).
    KillWorld { fault: usize },
    /// SIGTERM the world itself.
    TermWorld { fault: usize },
}

impl ProcessAction {
    /// The signal that carries it out (a restart starts a process instead).
    pub fn signal(self) -> Option<i32> {
        match self {
            ProcessAction::Kill { .. } | ProcessAction::KillWorld { .. } => Some(libc::SIGKILL),
            ProcessAction::Term { .. } | ProcessAction::TermWorld { .. } => Some(libc::SIGTERM),
            ProcessAction::Stop { .. } => Some(libc::SIGSTOP),
            ProcessAction::Cont { .. } => Some(libc::SIGCONT),
            ProcessAction::Restart { .. } => None,
        }
    }
}

/// What the fault timeline says an agent's process is doing at a tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AgentLifeState {
    /// Running (flying, or about to be waited for).
    Up,
    /// SIGSTOPped by a hang fault.
    Hung,
    /// Dead (killed, exited), perhaps with a restart planned.
    Down,
}

/// One agent as a restored world needs it: its incarnation and what its process must be doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct AgentAtCheckpoint {
    pub id: usize,
    pub incarnation: u32,
    pub life: AgentLifeState,
}

/// One agent in a [`WorldEvent::Status`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentStatus {
    pub id: usize,
    /// Flown by its agent this tick (false: by the failsafe).
    pub alive: bool,
    /// Its last command's round trip: broadcast published → command received, µs.
    pub latency_us: u32,
    pub deadline_misses: u64,
    /// Suppressant left, cells (finite tanks only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tank_cells: Option<u32>,
    /// At a base, filling its tank.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub refilling: bool,
}

/// Everything the world reports. An unknown or misspelt event does not parse: the
/// supervisor logs it as a protocol error, never guesses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "kebab-case")]
pub enum WorldEvent {
    /// The world created its services; agents may attach.
    Ready,
    /// The world restored itself from its checkpoint at `tick` and opened its services; the
    /// supervisor brings every agent's process to what `agents` says (re-announcing the
    /// processes that match, killing, stopping or starting the others), then says `Resume`.
    Restored {
        tick: u64,
        sim_time_s: f64,
        agents: Vec<AgentAtCheckpoint>,
    },
    /// Every agent said hello; tick 0 follows.
    Started { agents: usize },
    /// Once per sim second.
    Progress { tick: u64, sim_time_s: f64 },
    /// A few times a wall second (for `firefleet top`): the fire and each agent as the world
    /// sees them.
    Status {
        tick: u64,
        sim_time_s: f64,
        burning_cells: usize,
        affected_cells: usize,
        agents: Vec<AgentStatus>,
    },
    /// The world holds before `tick` until the supervisor has done `actions` and said
    /// `Resume`.
    Act {
        tick: u64,
        sim_time_s: f64,
        actions: Vec<ProcessAction>,
    },
    /// A planned fault found its target not running (down or restarting): nothing was done.
    FaultSkipped {
        fault: usize,
        id: usize,
        tick: u64,
        sim_time_s: f64,
    },
    /// A communication fault's window opens or closes before `tick`.
    CommWindow {
        open: bool,
        fault: usize,
        action: CommFaultAction,
        targets: Vec<String>,
        tick: u64,
        sim_time_s: f64,
    },
    /// Agent `id` did not answer `tick` in time; its vehicle is flown by the failsafe.
    DeadlineMiss {
        id: usize,
        tick: u64,
        sim_time_s: f64,
    },
    /// Agent `id` flies again from `tick` on.
    Rejoin {
        id: usize,
        tick: u64,
        sim_time_s: f64,
        incarnation: u32,
    },
    /// Agent `id` did not answer at its planned rejoin `tick` within the rejoin timeout.
    RejoinFailed {
        id: usize,
        tick: u64,
        sim_time_s: f64,
        incarnation: u32,
    },
    /// Agent `id` died more often than the restart policy allows: it stays down.
    RestartLimit {
        id: usize,
        tick: u64,
        sim_time_s: f64,
        max_restarts: u32,
    },
    /// Agent `id`'s process did not say hello within the attach timeout at start-up: the run
    /// goes on without it (it joins when it answers a tick).
    NeverAttached { id: usize },
    /// The first message of this kind claiming to be agent `id` that was refused (every
    /// refusal is counted in the outcome's `refusals`); `why` in words.
    AgentRejected {
        id: usize,
        reason: Refusal,
        why: String,
        tick: u64,
        sim_time_s: f64,
    },
    /// Agent `id`'s UAV refilled its tank at base `base` (its index in `[[bases]]`) in `tick`.
    Refill {
        id: usize,
        base: usize,
        tick: u64,
        sim_time_s: f64,
    },
    /// The run is over: agents exiting from now on are the run ending, not failures.
    Ending { tick: u64, sim_time_s: f64 },
    /// The world wrote its files; this is what it measured. It exits next.
    Done { outcome: Box<WorldOutcome> },
}

impl WorldEvent {
    /// The line written to the pipe (no newline).
    pub fn to_line(&self) -> String {
        serde_json::to_string(self).expect("a world event always serialises")
    }

    pub fn from_line(line: &str) -> Result<Self, serde_json::Error> {
        serde_json::from_str(line)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_round_trip_and_a_misspelt_one_is_an_error() {
        for e in [
            WorldEvent::Ready,
            WorldEvent::Act {
                tick: 20,
                sim_time_s: 2.0,
                actions: vec![
                    ProcessAction::Kill { id: 3, fault: 0 },
                    ProcessAction::Restart {
                        id: 1,
                        incarnation: 2,
                    },
                ],
            },
            WorldEvent::Refill {
                id: 4,
                base: 1,
                tick: 900,
                sim_time_s: 90.0,
            },
            WorldEvent::Done {
                outcome: Box::default(),
            },
        ] {
            assert_eq!(WorldEvent::from_line(&e.to_line()).unwrap(), e);
        }
        assert!(WorldEvent::from_line(r#"{"event":"redy"}"#).is_err());
        assert!(WorldEvent::from_line("done completed").is_err());
    }
}
