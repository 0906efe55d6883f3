//! `events.jsonl`: the record of what happened to a run's processes and faults, one typed
//! [`EventLine`] a line.
//!
//! Every line kind is a [`RunEvent`] variant (the `event` field names it), written by one
//! writer ([`EventLog`]) that both transports use and read back typed ([`read_events`]) by the
//! replay page, `plot` and the tests: nothing matches event names as strings. The same fault
//! plan gives the same lines in-process and over ipc except for what only a real process
//! has — the wall time (`wall_s`), pids and the wall-clock measurements (`detect_ms`,
//! `rejoin_ms`); [`EventLine::replayable`] blanks exactly those.
//!
//! Every line says when, in the run's own time: `tick` and `sim_s` (the tick it happened
//! before or in, and that tick's sim time), plus `wall_s`, the wall seconds since the
//! supervisor started.

use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::agent_to_world::Refusal;
use crate::rundir::EndReason;
use crate::supervisor_to_world::ExitKind;

/// Which process a line is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "role", rename_all = "kebab-case")]
pub enum Who {
    /// The world; `epoch` 0 is the first, one more per restore from a checkpoint.
    World {
        epoch: u32,
    },
    Agent {
        id: usize,
        incarnation: u32,
    },
}

/// A process fault's action, as the log names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProcessFaultAction {
    Kill,
    Term,
    Hang,
}

impl ProcessFaultAction {
    pub fn as_str(self) -> &'static str {
        match self {
            ProcessFaultAction::Kill => "kill",
            ProcessFaultAction::Term => "term",
            ProcessFaultAction::Hang => "hang",
        }
    }
}

/// A radio fault's action.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CommFaultAction {
    Drop,
    Delay,
    Partition,
}

impl CommFaultAction {
    pub fn as_str(self) -> &'static str {
        match self {
            CommFaultAction::Drop => "drop",
            CommFaultAction::Delay => "delay",
            CommFaultAction::Partition => "partition",
        }
    }
}

/// How a fault was noticed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Detection {
    /// The supervisor reaped the process (kill, term).
    Reaped,
    /// The process missed a tick's deadline (hang).
    MissedDeadline,
}

impl Detection {
    pub fn as_str(self) -> &'static str {
        match self {
            Detection::Reaped => "reaped",
            Detection::MissedDeadline => "missed-deadline",
        }
    }
}

/// Why a planned fault did nothing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SkipReason {
    /// The fault timeline has its target down or restarting at that tick.
    NotRunning,
    /// The supervisor found no live process for it.
    NoProcess,
}

/// One kind of line of `events.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "kebab-case")]
pub enum RunEvent {
    /// A process started (the world, or an agent's first incarnation).
    Spawn {
        #[serde(flatten)]
        who: Who,
        pid: Option<i32>,
    },
    /// An agent's process started again (incarnation > 0): a restart.
    Restart {
        id: usize,
        incarnation: u32,
        pid: Option<i32>,
    },
    /// Every agent attached (or the attach timeout passed); the world flies from here.
    Started { agents: usize, epoch: u32 },
    /// A process was reaped.
    Exit {
        #[serde(flatten)]
        who: Who,
        pid: Option<i32>,
        exit: ExitKind,
    },
    /// A planned process fault was carried out.
    Fault {
        fault: usize,
        action: ProcessFaultAction,
        /// `agent:ID` or `world`.
        target: String,
        pid: Option<i32>,
        /// The signal sent (`SIGKILL`, `SIGTERM`, `SIGSTOP`).
        signal: String,
    },
    /// A hang ended (SIGCONT).
    FaultEnd {
        fault: usize,
        id: usize,
        pid: Option<i32>,
    },
    /// A planned fault found nothing to act on.
    FaultSkipped {
        fault: usize,
        target: String,
        why: SkipReason,
    },
    /// A fault was noticed; `detect_ms` is the wall time from its injection (ipc only).
    Detected {
        fault: usize,
        by: Detection,
        detect_ms: Option<f64>,
    },
    /// A SIGTERMed agent did not exit within the grace: SIGKILL follows.
    TermTimeout { id: usize, pid: Option<i32> },
    /// Agent `id` did not answer this tick in time; the failsafe flies it.
    DeadlineMiss { id: usize },
    /// Agent `id` flies again from this tick; `rejoin_ms` is the wall time from its restart
    /// (or SIGCONT) to this first accepted command (ipc only).
    Rejoin {
        id: usize,
        incarnation: u32,
        rejoin_ms: Option<f64>,
    },
    /// A planned rejoin did not happen within the rejoin timeout.
    RejoinFailed { id: usize, incarnation: u32 },
    /// Agent `id` died more often than the restart policy allows; it stays down.
    RestartLimit { id: usize, max_restarts: u32 },
    /// A radio fault's window opens before this tick.
    CommWindowOpen {
        fault: usize,
        action: CommFaultAction,
        targets: Vec<String>,
    },
    /// … and closes.
    CommWindowClose {
        fault: usize,
        action: CommFaultAction,
        targets: Vec<String>,
    },
    /// The first refusal of this kind for agent `id` (every one is counted in
    /// `summary.json` `refusals`).
    AgentRejected {
        id: usize,
        reason: Refusal,
        /// The reason in words.
        why: String,
    },
    /// Agent `id` started but never said hello within the attach timeout.
    AgentNeverAttached { id: usize },
    /// Agent `id`'s UAV refilled its tank at base `base` (its index in `[[bases]]`).
    Refill { id: usize, base: usize },
    /// A stop signal reached the supervisor.
    StopRequested { signal: String },
    /// The world process died.
    WorldDied { how: String },
    /// A new world is started from the last checkpoint.
    WorldRestart { epoch: u32 },
    /// The new world restored itself at this tick.
    WorldRestored { epoch: u32 },
    /// The world wrote a line the supervisor could not read.
    WorldProtocolError { line: String },
    /// A host's daemon took the run (first, or again after it was lost).
    HostUp { host: String, endpoint: String },
    /// A host was lost (its daemon or its link): its agents are gone from the run.
    HostLost { host: String, why: String },
    /// A host's daemon would not serve the run (wrong key, busy with another run).
    HostRefused { host: String, why: String },
    /// `--resume`: the run goes on from its checkpoint.
    RunResumed,
    /// The run is over (the last line).
    RunEnd { reason: EndReason, shm_left: usize },
}

impl RunEvent {
    /// The `event` field of this line (for messages and the live view).
    pub fn name(&self) -> &'static str {
        match self {
            RunEvent::Spawn { .. } => "spawn",
            RunEvent::Restart { .. } => "restart",
            RunEvent::Started { .. } => "started",
            RunEvent::Exit { .. } => "exit",
            RunEvent::Fault { .. } => "fault",
            RunEvent::FaultEnd { .. } => "fault-end",
            RunEvent::FaultSkipped { .. } => "fault-skipped",
            RunEvent::Detected { .. } => "detected",
            RunEvent::TermTimeout { .. } => "term-timeout",
            RunEvent::DeadlineMiss { .. } => "deadline-miss",
            RunEvent::Rejoin { .. } => "rejoin",
            RunEvent::RejoinFailed { .. } => "rejoin-failed",
            RunEvent::RestartLimit { .. } => "restart-limit",
            RunEvent::CommWindowOpen { .. } => "comm-window-open",
            RunEvent::CommWindowClose { .. } => "comm-window-close",
            RunEvent::AgentRejected { .. } => "agent-rejected",
            RunEvent::AgentNeverAttached { .. } => "agent-never-attached",
            RunEvent::Refill { .. } => "refill",
            RunEvent::StopRequested { .. } => "stop-requested",
            RunEvent::WorldDied { .. } => "world-died",
            RunEvent::WorldRestart { .. } => "world-restart",
            RunEvent::WorldRestored { .. } => "world-restored",
            RunEvent::WorldProtocolError { .. } => "world-protocol-error",
            RunEvent::HostUp { .. } => "host-up",
            RunEvent::HostLost { .. } => "host-lost",
            RunEvent::HostRefused { .. } => "host-refused",
            RunEvent::RunResumed => "run-resumed",
            RunEvent::RunEnd { .. } => "run-end",
        }
    }
}

/// When, in the run's own time: the tick an event happened before or in, and its sim time.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunTime {
    pub tick: u64,
    pub sim_s: f64,
}

/// One line of `events.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EventLine {
    /// Wall seconds since the supervisor started (µs resolution).
    pub wall_s: f64,
    #[serde(flatten)]
    pub at: RunTime,
    #[serde(flatten)]
    pub event: RunEvent,
}

impl EventLine {
    /// The line without what only real processes and a wall clock give (`wall_s`, pids,
    /// `detect_ms`, `rejoin_ms`): what must be equal for one fault plan on both transports.
    pub fn replayable(&self) -> EventLine {
        let mut e = self.event.clone();
        match &mut e {
            RunEvent::Spawn { pid, .. }
            | RunEvent::Restart { pid, .. }
            | RunEvent::Exit { pid, .. }
            | RunEvent::Fault { pid, .. }
            | RunEvent::FaultEnd { pid, .. }
            | RunEvent::TermTimeout { pid, .. } => *pid = None,
            RunEvent::Detected { detect_ms, .. } => *detect_ms = None,
            RunEvent::Rejoin { rejoin_ms, .. } => *rejoin_ms = None,
            RunEvent::RunEnd { shm_left, .. } => *shm_left = 0,
            _ => {}
        }
        EventLine {
            wall_s: 0.0,
            at: self.at,
            event: e,
        }
    }
}

/// The one writer of `events.jsonl`. Events are rare, so each line is flushed at once: a
/// killed supervisor loses nothing already logged.
pub struct EventLog {
    /// `None`: a log that keeps nothing ([`EventLog::discard`]).
    out: Option<BufWriter<std::fs::File>>,
    t0: Instant,
}

impl EventLog {
    /// A new log (refused if the file exists).
    pub fn create(path: &Path) -> std::io::Result<Self> {
        Ok(EventLog {
            out: Some(BufWriter::new(super::create_new_file(path)?)),
            t0: Instant::now(),
        })
    }

    /// A log that writes nothing: the learning environment's episodes (`docs/learning.md`).
    pub fn discard() -> Self {
        EventLog {
            out: None,
            t0: Instant::now(),
        }
    }

    /// Continues an existing log (a resumed run appends to its run directory's log), or
    /// starts one.
    pub fn append(path: &Path) -> std::io::Result<Self> {
        use std::os::unix::fs::OpenOptionsExt;
        if !path.exists() {
            return Self::create(path);
        }
        let f = std::fs::OpenOptions::new()
            .append(true)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
            .open(path)?;
        Ok(EventLog {
            out: Some(BufWriter::new(f)),
            t0: Instant::now(),
        })
    }

    /// Appends one line stamped with the wall time; returns it.
    pub fn log(&mut self, at: RunTime, event: RunEvent) -> EventLine {
        let line = EventLine {
            wall_s: (self.t0.elapsed().as_secs_f64() * 1e6).round() / 1e6,
            at,
            event,
        };
        if let Some(out) = &mut self.out
            && let Ok(text) = serde_json::to_string(&line)
        {
            let _ = writeln!(out, "{text}");
            let _ = out.flush();
        }
        line
    }
}

/// Largest `events.jsonl` read back (a hostile run directory cannot make a reader allocate
/// more).
pub const MAX_EVENTS_BYTES: u64 = 64 << 20;

/// Why `events.jsonl` could not be read.
#[derive(Debug, thiserror::Error)]
pub enum EventsError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: larger than {MAX_EVENTS_BYTES} bytes")]
    TooLarge { path: String },
    #[error("{path}: line {line}: {message}")]
    Line {
        path: String,
        line: usize,
        message: String,
    },
}

/// Reads `events.jsonl` back typed, with each line's number; `Ok(None)` when the run has no
/// log. A last line cut short (a supervisor killed mid-write) is dropped; any other line that
/// is not an [`EventLine`] is an error naming the file and line.
pub fn read_events(path: &Path) -> Result<Option<Vec<(usize, EventLine)>>, EventsError> {
    let p = path.display().to_string();
    let text = match crate::bounded::read_to_string(path, MAX_EVENTS_BYTES) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(EventsError::Io { path: p, source }),
    };
    let n_lines = text.lines().count();
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<EventLine>(line) {
            Ok(e) => out.push((i + 1, e)),
            Err(_) if i + 1 == n_lines && !text.ends_with('\n') => break,
            Err(e) => {
                return Err(EventsError::Line {
                    path: p,
                    line: i + 1,
                    message: e.to_string(),
                });
            }
        }
    }
    Ok(Some(out))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(tick: u64) -> RunTime {
        RunTime {
            tick,
            sim_s: tick as f64 / 10.0,
        }
    }

    #[test]
    fn every_line_kind_round_trips_with_its_documented_field_names() {
        let dir = std::env::temp_dir().join(format!("ff-events-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("events.jsonl");
        let mut log = EventLog::create(&p).unwrap();
        let events = vec![
            RunEvent::Spawn {
                who: Who::Agent {
                    id: 3,
                    incarnation: 0,
                },
                pid: Some(1234),
            },
            RunEvent::Exit {
                who: Who::World { epoch: 1 },
                pid: None,
                exit: ExitKind::Signal(9),
            },
            RunEvent::Fault {
                fault: 0,
                action: ProcessFaultAction::Hang,
                target: "agent:3".into(),
                pid: Some(7),
                signal: "SIGSTOP".into(),
            },
            RunEvent::AgentRejected {
                id: 2,
                reason: Refusal::NotFinite,
                why: "not finite".into(),
            },
            RunEvent::CommWindowOpen {
                fault: 1,
                action: CommFaultAction::Partition,
                targets: vec!["agent:0".into()],
            },
            RunEvent::RunResumed,
            RunEvent::RunEnd {
                reason: EndReason::FireOut,
                shm_left: 0,
            },
        ];
        for (k, e) in events.iter().enumerate() {
            log.log(at(k as u64), e.clone());
        }
        drop(log);
        let text = std::fs::read_to_string(&p).unwrap();
        let first: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
        assert_eq!(first["event"], "spawn");
        assert_eq!(first["role"], "agent");
        assert_eq!(first["id"], 3);
        assert_eq!(first["tick"], 0);
        let back: Vec<RunEvent> = read_events(&p)
            .unwrap()
            .unwrap()
            .into_iter()
            .map(|(_, l)| l.event)
            .collect();
        assert_eq!(back, events);
        for e in &events {
            assert!(
                text.contains(&format!("\"event\":\"{}\"", e.name())),
                "{e:?}"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_line_cut_short_at_the_end_is_dropped_and_garbage_elsewhere_names_its_line() {
        let dir = std::env::temp_dir().join(format!("ff-events-bad-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("events.jsonl");
        let good = r#"{"wall_s":0.1,"tick":1,"sim_s":0.1,"event":"deadline-miss","id":2}"#;
        std::fs::write(&p, format!("{good}\n{{\"wall_s\":0.2,\"ti")).unwrap();
        assert_eq!(read_events(&p).unwrap().unwrap().len(), 1);
        std::fs::write(&p, format!("{good}\n{{\"event\":\"redy\"}}\n{good}\n")).unwrap();
        let e = read_events(&p).unwrap_err().to_string();
        assert!(e.contains("line 2"), "{e}");
        assert!(read_events(&dir.join("none.jsonl")).unwrap().is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn replayable_lines_drop_only_what_a_wall_clock_or_a_real_process_gives() {
        let l = EventLine {
            wall_s: 3.5,
            at: at(20),
            event: RunEvent::Detected {
                fault: 0,
                by: Detection::Reaped,
                detect_ms: Some(2.5),
            },
        };
        let r = l.replayable();
        assert_eq!(r.wall_s, 0.0);
        assert_eq!(r.at, l.at);
        assert_eq!(
            r.event,
            RunEvent::Detected {
                fault: 0,
                by: Detection::Reaped,
                detect_ms: None
            }
        );
    }
}
