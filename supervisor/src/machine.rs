//! The supervisor as a sans-IO state machine (`docs/design.md` §2, "The supervisor").
//!
//! [`Machine::on_event`] takes one event — a world report, a reaped child, a spawn's result, a
//! signal, a timer — with the time `now`, and returns the [`Action`]s to perform. It reads no
//! clock, starts no process and touches no file; the loop in `firefleet_ipc::supervise` only waits, feeds it,
//! and performs what it says. So every decision here — what a world report means, when the
//! run is over, how a fault's detection and rejoin are booked — is unit-tested event by
//! event, with no process and no sleep.
//!
//! Who decides what:
//! * The world owns time and the fault timeline: it asks for process actions before a tick
//!   ([`WorldEvent::Act`]); the supervisor performs them, reports each spawn and each exit,
//!   then says [`SupervisorCommand::Resume`].
//! * An agent process that dies on its own is reported the moment it is reaped; the world's
//!   timeline decides whether it comes back.
//! * The run is over only when the world has been reaped **and** its output read to EOF: a
//!   world that said `Done` and then exited is a finished run, never a death, however the
//!   reaper's report and the pipe's last line interleave.

use std::time::Duration;

use firefleet_common::clock::Nanos;
use firefleet_common::rundir::events::{RunEvent, RunTime, Who};
use firefleet_common::rundir::{EndReason, WorldOutcome};
use firefleet_common::supervisor_to_world::{ExitKind, SupervisorCommand, signal_name};
use firefleet_common::world_to_supervisor::{ProcessAction, WorldEvent};
use firefleet_world::faults::Fault;

use crate::book::{Book, Note};

/// Grace for an agent to exit after SIGTERM before SIGKILL (systemd's TimeoutStopSec).
pub const TERM_GRACE: Duration = Duration::from_secs(2);
/// How long a kill may take to be reaped before the supervisor resumes the world anyway.
pub const REAP_TIMEOUT: Duration = Duration::from_secs(5);
/// After the world was reaped, how long its pipe may take to reach EOF.
pub const EOF_GRACE: Duration = Duration::from_secs(5);
/// How long the world may take to create its services (the agents' attach timeout comes on
/// top: the world waits that long for their hellos).
pub const STARTUP_TIMEOUT: Duration = Duration::from_secs(60);
/// How long a clean agent exit during the run waits for the world's `Ending`. The world
/// tells the supervisor (its stdout pipe) before it tells the agents (shared memory), but
/// the two arrive on different threads: an agent that exits at once on the last broadcast
/// can be reaped before the `Ending` line is read, and was then counted an unplanned exit.
pub const CLEAN_EXIT_GRACE: Duration = Duration::from_millis(250);

/// Who a process is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// The world; `epoch` 0 is the first, each restore from a checkpoint one more.
    World {
        epoch: u32,
        restore: bool,
    },
    Agent {
        id: usize,
        incarnation: u32,
    },
}

impl Role {
    pub fn is_world(&self) -> bool {
        matches!(self, Role::World { .. })
    }
}

/// What the loop feeds the machine.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// A line the world wrote, parsed.
    World(WorldEvent),
    /// A line the world wrote that is not a [`WorldEvent`] (a protocol error).
    WorldGarbage(String),
    /// The world's output reached EOF.
    WorldEof,
    /// A child was reaped.
    Reaped { pid: i32, exit: ExitKind },
    /// A [`Action::Spawn`] succeeded.
    Spawned { role: Role, pid: i32, token: u64 },
    /// A [`Action::Spawn`] failed; `host_down`: its host (`docs/hosts.md`) is lost, so to
    /// the world the agent is lost with it, not crashed.
    SpawnFailed {
        role: Role,
        error: String,
        host_down: bool,
    },
    /// SIGINT, SIGTERM or SIGHUP reached the supervisor.
    Signal(i32),
    /// The time the machine asked to be woken at ([`Machine::next_timer`]) has come.
    Timer,
    /// One of the run's other hosts (`docs/hosts.md`) came, went, or refused the run. Its
    /// agents' fates come as the usual [`Event::Spawned`] and [`Event::Reaped`].
    Host(HostNote),
}

/// What the process layer says of one of the run's other hosts.
#[derive(Clone, Debug, PartialEq)]
pub enum HostNote {
    /// Its daemon serves the run (first, or again after it was lost); `agents` are the ones
    /// placed there.
    Up {
        host: String,
        endpoint: String,
        agents: Vec<usize>,
    },
    /// Lost (its daemon, or the link): its agents were reported lost with it.
    Lost { host: String, why: String },
    /// Its daemon would not serve the run.
    Refused { host: String, why: String },
}

/// What the machine asks the loop to do.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    Spawn(Role),
    /// Send `sig` to `pid` (a child of this run, by its pidfd). SIGSTOP returns once the
    /// process is seen stopped (bounded).
    Signal {
        pid: i32,
        sig: i32,
    },
    /// Tell the world (iceoryx2 message and wake-up).
    Tell(SupervisorCommand),
    /// Remove dead nodes' iceoryx2 resources (before a restart reconnects).
    CleanDeadNodes,
    /// Append this line to `events.jsonl` (the run's time it belongs to, from the book).
    Log(RunTime, RunEvent),
    /// Tell the user (stderr).
    Warn(String),
    /// Move the progress bar.
    Progress {
        tick: u64,
    },
    /// The live status changed: rewrite `status.json` ([`Machine::status_view`]).
    WriteStatus,
    /// The run is over: end every child still running and write the summary.
    Finish(Fate),
}

/// How the run ended, from the supervisor's side.
#[derive(Clone, Debug, PartialEq)]
pub enum Fate {
    /// The world finished and reported what it measured.
    Finished(Box<WorldOutcome>),
    /// The world died (or was never ready); what it measured is only in its files.
    WorldDied { exit: Option<ExitKind>, why: String },
    /// A second stop signal: end everything at once.
    Aborted,
    /// An agent's process ended while the run was starting, outside any fault plan or
    /// fixture (`docs/faults.md`): a program that cannot run (a typo in `--agent-cmd`, a
    /// missing module) would otherwise leave its UAV on the failsafe for the whole run with
    /// nothing said, and the run "complete".
    AgentFailed { id: usize, pid: i32, exit: ExitKind },
}

impl Fate {
    pub fn end_reason(&self) -> EndReason {
        match self {
            Fate::Finished(o) => o.end,
            Fate::WorldDied { .. } => EndReason::WorldDied,
            Fate::Aborted => EndReason::Interrupted,
            Fate::AgentFailed { .. } => EndReason::AgentFailed,
        }
    }
}

/// The pure rule for the world's fate: decided only once it was reaped and its output read
/// to EOF (or the EOF grace ran out); then a `Done` report means a finished run.
pub fn world_fate(
    done: Option<&WorldOutcome>,
    exited: Option<ExitKind>,
    eof: bool,
    eof_grace_over: bool,
) -> Option<Fate> {
    let exit = exited?;
    if !eof && !eof_grace_over {
        return None;
    }
    Some(match done {
        Some(o) => Fate::Finished(Box::new(o.clone())),
        None => Fate::WorldDied {
            exit: Some(exit),
            why: format!("the world process died ({exit})"),
        },
    })
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum AgentState {
    NotStarted,
    Starting,
    Running { pid: i32 },
    Stopped { pid: i32 },
    Exited,
}

#[derive(Clone, Copy, Debug)]
struct AgentProc {
    state: AgentState,
    incarnation: u32,
    /// The per-spawn secret of its current process (re-announced to a restored world).
    token: u64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    Starting,
    Running,
    /// The world said `Ending`: agents exiting now are the run ending.
    Ending,
    /// A stop was requested and told to the world.
    Stopping,
    Finished,
}

/// A process action the world waits for.
#[derive(Clone, Debug, PartialEq)]
enum Wait {
    Exit {
        id: usize,
        term_kill_at: Option<Nanos>,
    },
    /// A restore's kill: not told to the world (its checkpoint already has the agent down, or
    /// a process of another incarnation); `then_spawn` starts the checkpoint's incarnation.
    Replace {
        id: usize,
        then_spawn: Option<u32>,
    },
    Spawn {
        id: usize,
    },
    /// A world fault: the world is not resumed (a SIGTERMed world would otherwise step once
    /// more before it saw the signal, as the scheduler pleases); its reaping ends the wait.
    WorldGone,
}

#[derive(Clone, Debug)]
struct PendingAct {
    tick: u64,
    waits: Vec<Wait>,
    give_up_at: Nanos,
}

/// The supervisor's state.
pub struct Machine {
    agents: Vec<AgentProc>,
    world_pid: Option<i32>,
    world_exit: Option<ExitKind>,
    world_eof: bool,
    world_done: Option<WorldOutcome>,
    world_eof_by: Option<Nanos>,
    startup_by: Nanos,
    phase: Phase,
    pending: Option<PendingAct>,
    /// The run's record: event lines, fault records, process counts.
    pub book: Book,
    stop_signals: u32,
    startup_timeout: Duration,
    /// The world's incarnation, and how many more times it may be restored from a checkpoint.
    world_epoch: u32,
    world_restarts_left: u32,
    /// Agents being replaced by a restore: their exits are not told to the world.
    replacing: Vec<bool>,
    /// Agents expected to misbehave (a fixture): their exit at start is not a failure.
    may_fail_at_start: Vec<bool>,
    /// Clean agent exits seen while the run flies, held until the world's `Ending` or their
    /// grace ([`CLEAN_EXIT_GRACE`]): (pid, exit, until).
    held_exits: Vec<(i32, ExitKind, Nanos)>,
    /// Agents whose failed start was told to the user (until one starts again).
    spawn_warned: Vec<bool>,
    /// Hosts (`docs/hosts.md`) lost and not back yet.
    hosts_lost: Vec<String>,
    /// What the world's last status said, and restarts per agent, for `firefleet top`.
    view: StatusView,
}

/// The live state `firefleet top` shows, as the machine knows it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StatusView {
    pub state: &'static str,
    pub tick: u64,
    pub sim_time_s: f64,
    pub burning_cells: usize,
    pub affected_cells: usize,
    pub agents: Vec<firefleet_common::rundir::AgentRow>,
}

impl Machine {
    /// `world_restarts`: how often a dead world may be restored from its checkpoint (0: the
    /// run ends when it dies).
    pub fn new(
        agents: usize,
        schedule: Vec<Fault>,
        now: Nanos,
        startup_timeout: Duration,
        world_restarts: u32,
    ) -> Self {
        Machine {
            agents: vec![
                AgentProc {
                    state: AgentState::NotStarted,
                    incarnation: 0,
                    token: 0,
                };
                agents
            ],
            world_pid: None,
            world_exit: None,
            world_eof: false,
            world_done: None,
            world_eof_by: None,
            startup_by: now + startup_timeout,
            phase: Phase::Starting,
            pending: None,
            book: Book::new(agents, schedule, false),
            stop_signals: 0,
            startup_timeout,
            world_epoch: 0,
            world_restarts_left: world_restarts,
            replacing: vec![false; agents],
            may_fail_at_start: vec![false; agents],
            held_exits: Vec::new(),
            spawn_warned: vec![false; agents],
            hosts_lost: Vec::new(),
            view: StatusView {
                agents: (0..agents)
                    .map(|id| firefleet_common::rundir::AgentRow {
                        id,
                        ..Default::default()
                    })
                    .collect(),
                ..StatusView::default()
            },
        }
    }

    /// The live state for `status.json`: each agent's process as the supervisor knows it,
    /// with what the world last said of it.
    pub fn status_view(&self) -> StatusView {
        let mut v = self.view.clone();
        v.state = match self.phase {
            Phase::Starting if self.world_epoch > 0 => "restoring",
            Phase::Starting => "starting",
            Phase::Running => "running",
            Phase::Ending | Phase::Stopping => "ending",
            Phase::Finished => "finished",
        };
        v.sim_time_s = v.sim_time_s.max(self.book.at().sim_s);
        for (row, a) in v.agents.iter_mut().zip(&self.agents) {
            row.incarnation = a.incarnation;
            let (pid, state) = match a.state {
                AgentState::NotStarted => (None, "starting"),
                AgentState::Starting if a.incarnation > 0 => (None, "restarting"),
                AgentState::Starting => (None, "starting"),
                AgentState::Running { pid } if row.state == "failsafe" => (Some(pid), "failsafe"),
                AgentState::Running { pid } => (Some(pid), "running"),
                AgentState::Stopped { pid } => (Some(pid), "hung"),
                AgentState::Exited => (None, "down"),
            };
            row.pid = pid;
            row.state = state.into();
        }
        v
    }

    /// The actions that start the run: the world first (it creates the services).
    pub fn start(&mut self) -> Vec<Action> {
        vec![Action::Spawn(Role::World {
            epoch: 0,
            restore: false,
        })]
    }

    /// The actions that resume an interrupted run: a world restored from the run directory's
    /// checkpoint, which then says which agents to start.
    pub fn start_resumed(&mut self) -> Vec<Action> {
        self.world_epoch = 1;
        self.book.log(RunEvent::RunResumed);
        let mut out = Vec::new();
        self.take_notes(&mut out);
        out.push(Action::Spawn(Role::World {
            epoch: 1,
            restore: true,
        }));
        out
    }

    /// The run is over and cleaned up: its last line (`shm_left`: files of the run still in
    /// `/dev/shm`).
    pub fn end(&mut self, reason: EndReason, shm_left: usize) -> Vec<Action> {
        // Exits still held for the world's `Ending` are the run ending.
        for (pid, exit, until) in std::mem::take(&mut self.held_exits) {
            if let Some(who) = self.who_has(pid) {
                self.book.exited(who, Some(pid), exit, false, until);
            }
        }
        self.book.log(RunEvent::RunEnd { reason, shm_left });
        let mut out = Vec::new();
        self.take_notes(&mut out);
        out
    }

    /// The run's time as the world last reported it.
    pub fn at(&self) -> RunTime {
        self.book.at()
    }

    /// Pids of every child still running (for the final clean-up).
    pub fn running_pids(&self) -> Vec<i32> {
        let mut v: Vec<i32> = self
            .agents
            .iter()
            .filter_map(|a| match a.state {
                AgentState::Running { pid } | AgentState::Stopped { pid } => Some(pid),
                _ => None,
            })
            .collect();
        if self.world_exit.is_none() {
            v.extend(self.world_pid);
        }
        v
    }

    /// Agent `id` is meant to misbehave (a fixture such as `crash-at-start`): its process
    /// ending while the run starts is part of the experiment, not a failed start.
    pub fn may_fail_at_start(&mut self, id: usize) {
        if let Some(f) = self.may_fail_at_start.get_mut(id) {
            *f = true;
        }
    }

    /// When the machine wants a [`Event::Timer`].
    pub fn next_timer(&self) -> Option<Nanos> {
        let mut t: Vec<Nanos> = Vec::new();
        if self.phase == Phase::Starting {
            t.push(self.startup_by);
        }
        if let Some(p) = &self.pending {
            t.push(p.give_up_at);
            t.extend(p.waits.iter().filter_map(|w| match w {
                Wait::Exit { term_kill_at, .. } => *term_kill_at,
                Wait::Spawn { .. } | Wait::Replace { .. } | Wait::WorldGone => None,
            }));
        }
        t.extend(self.world_eof_by);
        t.extend(self.held_exits.iter().map(|h| h.2));
        t.into_iter().min()
    }

    pub fn on_event(&mut self, ev: Event, now: Nanos) -> Vec<Action> {
        let mut out = Vec::new();
        if self.phase == Phase::Finished {
            // Only the record now: children reaped while the run is wound up still exit in
            // the log and the counts.
            let held = std::mem::take(&mut self.held_exits).into_iter();
            let reaped = match ev {
                Event::Reaped { pid, exit } => Some((pid, exit)),
                _ => None,
            };
            for (pid, exit) in held.map(|(p, e, _)| (p, e)).chain(reaped) {
                let who = self.who_has(pid);
                if let Some(Who::Agent { id, .. }) = who {
                    self.agents[id].state = AgentState::Exited;
                }
                if let Some(who) = who {
                    self.book.exited(who, Some(pid), exit, false, now);
                }
                if self.world_pid == Some(pid) {
                    self.world_exit = Some(exit);
                }
            }
            self.take_notes(&mut out);
            return out;
        }
        match ev {
            Event::World(w) => self.on_world(w, now, &mut out),
            Event::WorldGarbage(line) => self.book.log(RunEvent::WorldProtocolError { line }),
            Event::WorldEof => self.world_eof = true,
            Event::Reaped { pid, exit } => self.on_reaped(pid, exit, now, &mut out),
            Event::Spawned { role, pid, token } => self.on_spawned(role, pid, token, now, &mut out),
            Event::SpawnFailed {
                role,
                error,
                host_down,
            } => match role {
                Role::World { .. } => out.push(Action::Finish(Fate::WorldDied {
                    exit: None,
                    why: format!("could not start the world process: {error}"),
                })),
                Role::Agent { id, incarnation } => {
                    // Once per agent until it starts again (a restart policy retrying an
                    // agent of a host that is down would say it at every attempt).
                    if !std::mem::replace(&mut self.spawn_warned[id], true) {
                        out.push(Action::Warn(format!("could not start agent {id}: {error}")));
                    }
                    self.agents[id].state = AgentState::Exited;
                    // To the world it is an agent that died at once (or one lost with its
                    // host, which its restart policy waits for).
                    out.push(Action::Tell(SupervisorCommand::AgentExited {
                        id: id as u32,
                        incarnation,
                        exit: if host_down {
                            ExitKind::Lost
                        } else {
                            ExitKind::Code(127)
                        },
                    }));
                    self.satisfy(Wait::Spawn { id }, &mut out);
                }
            },
            Event::Signal(sig) => {
                self.stop_signals += 1;
                self.book.log(RunEvent::StopRequested {
                    signal: signal_name(sig).into(),
                });
                if self.stop_signals > 1 || self.phase == Phase::Starting {
                    out.push(Action::Warn(format!(
                        "{} received again: stopping at once",
                        signal_name(sig)
                    )));
                    self.take_notes(&mut out);
                    out.push(Action::Finish(Fate::Aborted));
                    self.phase = Phase::Finished;
                    return out;
                }
                out.push(Action::Warn(format!(
                    "{} received, stopping the run",
                    signal_name(sig)
                )));
                self.phase = Phase::Stopping;
                out.push(Action::Tell(SupervisorCommand::Stop));
            }
            Event::Timer => self.on_timer(now, &mut out),
            Event::Host(h) => self.on_host(h, &mut out),
        }
        self.release_held_exits(now, &mut out);
        self.take_notes(&mut out);
        self.decide(now, &mut out);
        self.take_notes(&mut out);
        // The loop stops at `Finish`: everything else, the last lines included, comes first.
        out.sort_by_key(|a| matches!(a, Action::Finish(_)));
        out
    }

    /// The book's lines and warnings, as actions (before anything that follows them).
    fn take_notes(&mut self, out: &mut Vec<Action>) {
        for n in self.book.take() {
            out.push(match n {
                Note::Log(at, e) => Action::Log(at, e),
                Note::Warn(m) => Action::Warn(m),
            });
        }
    }

    /// Which of the run's processes has `pid`.
    fn who_has(&self, pid: i32) -> Option<Who> {
        if self.world_pid == Some(pid) {
            return Some(Who::World {
                epoch: self.world_epoch,
            });
        }
        (0..self.agents.len())
            .find(|&i| self.pid_of(i) == Some(pid))
            .map(|id| Who::Agent {
                id,
                incarnation: self.agents[id].incarnation,
            })
    }

    /// A world report: first into the book (the record of the run), then what it means for
    /// the processes.
    fn on_world(&mut self, w: WorldEvent, now: Nanos, out: &mut Vec<Action>) {
        self.book.world(&w, now);
        match w {
            WorldEvent::Ready => {
                for id in 0..self.agents.len() {
                    self.agents[id].state = AgentState::Starting;
                    out.push(Action::Spawn(Role::Agent { id, incarnation: 0 }));
                }
            }
            WorldEvent::Started { .. } => self.phase = Phase::Running,
            WorldEvent::Restored { tick, agents, .. } => self.on_restored(tick, &agents, now, out),
            WorldEvent::Progress { tick, .. } => out.push(Action::Progress { tick }),
            WorldEvent::Status {
                tick,
                sim_time_s,
                burning_cells,
                affected_cells,
                agents,
            } => {
                let v = &mut self.view;
                (v.tick, v.sim_time_s) = (tick, sim_time_s);
                (v.burning_cells, v.affected_cells) = (burning_cells, affected_cells);
                for a in agents {
                    if let Some(row) = v.agents.get_mut(a.id) {
                        row.latency_us = a.latency_us;
                        row.deadline_misses = a.deadline_misses;
                        row.tank_cells = a.tank_cells.map(f64::from);
                        row.refilling = a.refilling;
                        // Refined by the process state in status_view.
                        row.state = if a.alive { "running" } else { "failsafe" }.into();
                    }
                }
                out.push(Action::WriteStatus);
            }
            WorldEvent::Act { tick, actions, .. } => self.on_act(tick, &actions, now, out),
            WorldEvent::Ending { .. } => {
                if self.phase != Phase::Stopping {
                    self.phase = Phase::Ending;
                }
            }
            WorldEvent::Done { outcome } => {
                self.world_done = Some(*outcome);
                if self.phase == Phase::Running || self.phase == Phase::Starting {
                    self.phase = Phase::Ending;
                }
            }
            // The record only: the book logged them (and told the user what needs telling).
            WorldEvent::FaultSkipped { .. }
            | WorldEvent::CommWindow { .. }
            | WorldEvent::DeadlineMiss { .. }
            | WorldEvent::Rejoin { .. }
            | WorldEvent::RejoinFailed { .. }
            | WorldEvent::RestartLimit { .. }
            | WorldEvent::NeverAttached { .. }
            | WorldEvent::AgentRejected { .. }
            | WorldEvent::Refill { .. } => {}
        }
    }

    /// A restored world: bring every agent's process to what its checkpoint says. A process
    /// of the right incarnation is re-announced (and stopped or continued as the checkpoint
    /// has it); a missing one is started; one that should be down, or is of another
    /// incarnation, is killed (quietly: the world already has it down) and, if needed,
    /// replaced. Then `Resume`.
    fn on_restored(
        &mut self,
        tick: u64,
        agents: &[firefleet_common::world_to_supervisor::AgentAtCheckpoint],
        now: Nanos,
        out: &mut Vec<Action>,
    ) {
        use firefleet_common::world_to_supervisor::AgentLifeState as Life;
        let mut waits = Vec::new();
        for a in agents {
            let Some(p) = self.agents.get(a.id).copied() else {
                continue;
            };
            let pid = self.pid_of(a.id);
            let same = pid.is_some() && p.incarnation == a.incarnation;
            match (a.life, same) {
                (Life::Down, _) => {
                    if let Some(pid) = pid {
                        self.replacing[a.id] = true;
                        out.push(Action::Signal {
                            pid,
                            sig: libc::SIGKILL,
                        });
                        waits.push(Wait::Replace {
                            id: a.id,
                            then_spawn: None,
                        });
                    }
                }
                (life, true) => {
                    let pid = pid.expect("same process");
                    let stopped = matches!(p.state, AgentState::Stopped { .. });
                    if life == Life::Hung && !stopped {
                        self.agents[a.id].state = AgentState::Stopped { pid };
                        out.push(Action::Signal {
                            pid,
                            sig: libc::SIGSTOP,
                        });
                    } else if life == Life::Up && stopped {
                        self.agents[a.id].state = AgentState::Running { pid };
                        out.push(Action::Signal {
                            pid,
                            sig: libc::SIGCONT,
                        });
                    }
                    out.push(Action::Tell(SupervisorCommand::AgentSpawned {
                        id: a.id as u32,
                        incarnation: p.incarnation,
                        pid: pid as u32,
                        token: p.token,
                        attached: true,
                    }));
                }
                (_, false) => {
                    if let Some(pid) = pid {
                        self.replacing[a.id] = true;
                        out.push(Action::Signal {
                            pid,
                            sig: libc::SIGKILL,
                        });
                        waits.push(Wait::Replace {
                            id: a.id,
                            then_spawn: Some(a.incarnation),
                        });
                    } else {
                        self.agents[a.id].state = AgentState::Starting;
                        self.agents[a.id].incarnation = a.incarnation;
                        out.push(Action::Spawn(Role::Agent {
                            id: a.id,
                            incarnation: a.incarnation,
                        }));
                        waits.push(Wait::Spawn { id: a.id });
                    }
                }
            }
        }
        self.pending = Some(PendingAct {
            tick,
            waits,
            give_up_at: now + REAP_TIMEOUT,
        });
        self.maybe_resume(out);
    }

    fn pid_of(&self, id: usize) -> Option<i32> {
        match self.agents.get(id)?.state {
            AgentState::Running { pid } | AgentState::Stopped { pid } => Some(pid),
            _ => None,
        }
    }

    fn on_act(&mut self, tick: u64, actions: &[ProcessAction], now: Nanos, out: &mut Vec<Action>) {
        let mut waits = Vec::new();
        for &a in actions {
            let pid = match a {
                ProcessAction::Kill { id, .. }
                | ProcessAction::Term { id, .. }
                | ProcessAction::Stop { id, .. }
                | ProcessAction::Cont { id, .. } => self.pid_of(id),
                ProcessAction::KillWorld { .. } | ProcessAction::TermWorld { .. } => self.world_pid,
                ProcessAction::Restart { id, incarnation } => {
                    if id < self.agents.len() && self.pid_of(id).is_none() {
                        self.agents[id].state = AgentState::Starting;
                        self.agents[id].incarnation = incarnation;
                        out.push(Action::CleanDeadNodes);
                        out.push(Action::Spawn(Role::Agent { id, incarnation }));
                        waits.push(Wait::Spawn { id });
                    }
                    continue;
                }
            };
            let (Some(pid), Some(sig)) = (pid, a.signal()) else {
                self.book.not_acted(a, now);
                continue;
            };
            out.push(Action::Signal { pid, sig });
            self.book.acted(a, Some(pid), now);
            match a {
                ProcessAction::KillWorld { .. } | ProcessAction::TermWorld { .. } => {
                    waits.push(Wait::WorldGone)
                }
                ProcessAction::Kill { id, .. } | ProcessAction::Term { id, .. } => {
                    let term = matches!(a, ProcessAction::Term { .. });
                    waits.push(Wait::Exit {
                        id,
                        term_kill_at: term.then_some(now + TERM_GRACE),
                    });
                }
                ProcessAction::Stop { id, .. } => {
                    self.agents[id].state = AgentState::Stopped { pid }
                }
                ProcessAction::Cont { id, .. } => {
                    self.agents[id].state = AgentState::Running { pid }
                }
                _ => {}
            }
        }
        self.pending = Some(PendingAct {
            tick,
            waits,
            give_up_at: now + REAP_TIMEOUT,
        });
        self.maybe_resume(out);
    }

    fn satisfy(&mut self, done: Wait, out: &mut Vec<Action>) {
        if let Some(p) = &mut self.pending {
            p.waits.retain(|w| match (w, &done) {
                (Wait::Exit { id: a, .. }, Wait::Exit { id: b, .. }) => a != b,
                (Wait::Spawn { id: a }, Wait::Spawn { id: b }) => a != b,
                (Wait::Replace { id: a, .. }, Wait::Replace { id: b, .. }) => a != b,
                _ => true,
            });
        }
        self.maybe_resume(out);
    }

    fn maybe_resume(&mut self, out: &mut Vec<Action>) {
        if let Some(p) = &self.pending
            && p.waits.is_empty()
        {
            out.push(Action::Tell(SupervisorCommand::Resume { tick: p.tick }));
            self.pending = None;
        }
    }

    /// Held clean exits ([`CLEAN_EXIT_GRACE`]) go on once the run is no longer flying (then
    /// they are the run ending) or their grace is over (then they are what they look like).
    fn release_held_exits(&mut self, now: Nanos, out: &mut Vec<Action>) {
        let flying = self.phase == Phase::Running;
        let (due, keep): (Vec<_>, Vec<_>) = std::mem::take(&mut self.held_exits)
            .into_iter()
            .partition(|h| !flying || now >= h.2);
        self.held_exits = keep;
        for (pid, exit, _) in due {
            self.agent_reaped(pid, exit, now, out);
        }
    }

    fn on_reaped(&mut self, pid: i32, exit: ExitKind, now: Nanos, out: &mut Vec<Action>) {
        if self.phase == Phase::Running
            && exit.is_clean()
            && matches!(self.who_has(pid), Some(Who::Agent { .. }))
        {
            self.held_exits.push((pid, exit, now + CLEAN_EXIT_GRACE));
            return;
        }
        self.agent_reaped(pid, exit, now, out);
    }

    fn agent_reaped(&mut self, pid: i32, exit: ExitKind, now: Nanos, out: &mut Vec<Action>) {
        let Some(who) = self.who_has(pid) else {
            return;
        };
        let ending = matches!(self.phase, Phase::Ending | Phase::Stopping);
        let Who::Agent { id, incarnation } = who else {
            // Whatever the world was waiting for is moot: it is gone.
            self.pending = None;
            self.world_exit = Some(exit);
            self.world_eof_by = Some(now + EOF_GRACE);
            self.book.exited(who, Some(pid), exit, true, now);
            return;
        };
        self.agents[id].state = AgentState::Exited;
        let replaced = std::mem::replace(&mut self.replacing[id], false);
        // An agent exiting as the run ends, or replaced by a restore, detects no fault.
        self.book
            .exited(who, Some(pid), exit, !ending && !replaced, now);
        if replaced {
            // A restore replaced it: the world has it as its checkpoint says.
            out.push(Action::CleanDeadNodes);
            let then = self.pending.as_ref().and_then(|p| {
                p.waits.iter().find_map(|w| match w {
                    Wait::Replace { id: i, then_spawn } if *i == id => Some(*then_spawn),
                    _ => None,
                })
            });
            if let Some(Some(incarnation)) = then {
                self.agents[id].state = AgentState::Starting;
                self.agents[id].incarnation = incarnation;
                out.push(Action::Spawn(Role::Agent { id, incarnation }));
                if let Some(p) = &mut self.pending {
                    p.waits.push(Wait::Spawn { id });
                }
            }
            self.satisfy(
                Wait::Replace {
                    id,
                    then_spawn: None,
                },
                out,
            );
            return;
        }
        if ending {
            return; // the run is ending: agents exit because the world said so
        }
        if self.phase == Phase::Starting
            && self.world_epoch == 0
            && incarnation == 0
            && exit != ExitKind::Lost
            && !self.may_fail_at_start[id]
        {
            out.push(Action::Finish(Fate::AgentFailed { id, pid, exit }));
            self.phase = Phase::Finished;
            return;
        }
        // A clean exit removed its own node; only a dead one leaves resources to clean.
        if !exit.is_clean() {
            out.push(Action::CleanDeadNodes);
        }
        out.push(Action::Tell(SupervisorCommand::AgentExited {
            id: id as u32,
            incarnation,
            exit,
        }));
        self.satisfy(
            Wait::Exit {
                id,
                term_kill_at: None,
            },
            out,
        );
    }

    fn on_spawned(&mut self, role: Role, pid: i32, token: u64, now: Nanos, out: &mut Vec<Action>) {
        match role {
            Role::World { epoch, .. } => {
                self.world_pid = Some(pid);
                self.book.spawned(Who::World { epoch }, Some(pid), now);
            }
            Role::Agent { id, incarnation } => {
                if incarnation > 0
                    && let Some(row) = self.view.agents.get_mut(id)
                {
                    row.restarts += 1;
                }
                self.agents[id] = AgentProc {
                    state: AgentState::Running { pid },
                    incarnation,
                    token,
                };
                self.spawn_warned[id] = false;
                self.book
                    .spawned(Who::Agent { id, incarnation }, Some(pid), now);
                out.push(Action::Tell(SupervisorCommand::AgentSpawned {
                    id: id as u32,
                    incarnation,
                    pid: pid as u32,
                    token,
                    attached: false,
                }));
                self.satisfy(Wait::Spawn { id }, out);
            }
        }
    }

    /// A host came, went or refused: booked; one that comes back after it was lost gets its
    /// agents back, for the world's restart policy to start again.
    fn on_host(&mut self, note: HostNote, out: &mut Vec<Action>) {
        match &note {
            HostNote::Lost { host, .. } if !self.hosts_lost.contains(host) => {
                self.hosts_lost.push(host.clone())
            }
            HostNote::Up { host, agents, .. } if self.hosts_lost.contains(host) => {
                self.hosts_lost.retain(|h| h != host);
                for &id in agents.iter().filter(|&&id| id < self.agents.len()) {
                    self.spawn_warned[id] = false;
                    out.push(Action::Tell(SupervisorCommand::HostBack { id: id as u32 }));
                }
            }
            _ => {}
        }
        self.book.host(note);
    }

    fn on_timer(&mut self, now: Nanos, out: &mut Vec<Action>) {
        if self.phase == Phase::Starting && now >= self.startup_by && self.world_exit.is_none() {
            out.push(Action::Finish(Fate::WorldDied {
                exit: None,
                why: format!("start-up did not finish within {:?}", self.startup_timeout),
            }));
            self.phase = Phase::Finished;
            return;
        }
        let mut kills = Vec::new();
        if let Some(p) = &mut self.pending {
            for w in &mut p.waits {
                if let Wait::Exit { id, term_kill_at } = w
                    && term_kill_at.is_some_and(|t| now >= t)
                {
                    *term_kill_at = None;
                    kills.push(*id);
                }
            }
        }
        for id in kills {
            if let Some(pid) = self.pid_of(id) {
                out.push(Action::Signal {
                    pid,
                    sig: libc::SIGKILL,
                });
                self.book.log(RunEvent::TermTimeout { id, pid: Some(pid) });
            }
        }
        if let Some(p) = &self.pending
            && now >= p.give_up_at
        {
            out.push(Action::Warn(format!(
                "process actions before tick {} not confirmed within {REAP_TIMEOUT:?}; resuming the world",
                p.tick
            )));
            out.push(Action::Tell(SupervisorCommand::Resume { tick: p.tick }));
            self.pending = None;
        }
    }

    /// Once the world is reaped and its output read (or the grace is over), the run is over.
    fn decide(&mut self, now: Nanos, out: &mut Vec<Action>) {
        if self.phase == Phase::Finished {
            return;
        }
        let grace_over = self.world_eof_by.is_some_and(|t| now >= t);
        if let Some(fate) = world_fate(
            self.world_done.as_ref(),
            self.world_exit,
            self.world_eof,
            grace_over,
        ) {
            if let Fate::WorldDied { why, .. } = &fate {
                self.book.log(RunEvent::WorldDied { how: why.clone() });
                let stopping = matches!(self.phase, Phase::Stopping | Phase::Ending);
                if self.world_restarts_left > 0 && !stopping {
                    // Restore it from its last checkpoint: the agents keep running and are
                    // brought to what the checkpoint says when it reports back.
                    self.world_restarts_left -= 1;
                    self.world_epoch += 1;
                    self.world_pid = None;
                    self.world_exit = None;
                    self.world_eof = false;
                    self.world_eof_by = None;
                    self.phase = Phase::Starting;
                    self.startup_by = now + self.startup_timeout;
                    out.push(Action::Warn(format!(
                        "{why}; restoring it from its last checkpoint"
                    )));
                    self.book.world_restart(self.world_epoch, now);
                    out.push(Action::CleanDeadNodes);
                    out.push(Action::Spawn(Role::World {
                        epoch: self.world_epoch,
                        restore: true,
                    }));
                    return;
                }
            }
            out.push(Action::Finish(fate));
            self.phase = Phase::Finished;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firefleet_world::faults::{ProcessFault, Target};

    fn t0() -> Nanos {
        Nanos(1_000_000_000)
    }

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    fn tells(actions: &[Action]) -> Vec<SupervisorCommand> {
        actions
            .iter()
            .filter_map(|a| match a {
                Action::Tell(c) => Some(*c),
                _ => None,
            })
            .collect()
    }

    fn finished(actions: &[Action]) -> Option<&Fate> {
        actions.iter().find_map(|a| match a {
            Action::Finish(f) => Some(f),
            _ => None,
        })
    }

    /// A machine whose world (pid 100) and `n` agents (pids 200+id) are running.
    fn running(n: usize, schedule: Vec<Fault>) -> (Machine, Nanos) {
        running_restorable(n, schedule, 0)
    }

    /// As [`running`], with a world that may be restored `world_restarts` times.
    fn running_restorable(n: usize, schedule: Vec<Fault>, world_restarts: u32) -> (Machine, Nanos) {
        let now = t0();
        let mut m = Machine::new(n, schedule, now, STARTUP_TIMEOUT, world_restarts);
        assert_eq!(
            m.start(),
            vec![Action::Spawn(Role::World {
                epoch: 0,
                restore: false
            })]
        );
        m.on_event(
            Event::Spawned {
                role: Role::World {
                    epoch: 0,
                    restore: false,
                },
                pid: 100,
                token: 0,
            },
            now,
        );
        let a = m.on_event(Event::World(WorldEvent::Ready), now);
        assert_eq!(
            a.iter().filter(|x| matches!(x, Action::Spawn(_))).count(),
            n
        );
        for id in 0..n {
            let a = m.on_event(
                Event::Spawned {
                    role: Role::Agent { id, incarnation: 0 },
                    pid: 200 + id as i32,
                    token: 7,
                },
                now,
            );
            assert_eq!(
                tells(&a),
                vec![SupervisorCommand::AgentSpawned {
                    id: id as u32,
                    incarnation: 0,
                    pid: 200 + id as u32,
                    token: 7,
                    attached: false
                }]
            );
        }
        m.on_event(Event::World(WorldEvent::Started { agents: n }), now);
        (m, now)
    }

    fn kill_fault(id: usize, tick: u64) -> Fault {
        Fault {
            at_s: tick as f64 / 10.0,
            tick,
            target: Target::Agent(id),
            kind: ProcessFault::Kill,
        }
    }

    #[test]
    fn a_world_that_said_done_then_exited_finished_whatever_the_order() {
        // The completion race: the reaper's report may come before the pipe's last line.
        for reap_first in [true, false] {
            let (mut m, now) = running(2, vec![]);
            let outcome = WorldOutcome {
                end: EndReason::FireOut,
                ..WorldOutcome::default()
            };
            let done = Event::World(WorldEvent::Done {
                outcome: Box::new(outcome),
            });
            let reaped = Event::Reaped {
                pid: 100,
                exit: ExitKind::Code(0),
            };
            let mut all = Vec::new();
            if reap_first {
                all.extend(m.on_event(reaped, now));
                assert!(finished(&all).is_none(), "no decision before EOF");
                all.extend(m.on_event(done, now));
            } else {
                all.extend(m.on_event(done, now));
                all.extend(m.on_event(reaped, now));
            }
            assert!(finished(&all).is_none(), "no decision before EOF");
            let a = m.on_event(Event::WorldEof, now);
            assert!(
                matches!(finished(&a), Some(Fate::Finished(o)) if o.end == EndReason::FireOut),
                "{a:?}"
            );
        }
    }

    #[test]
    fn a_world_that_exited_without_done_died() {
        let (mut m, now) = running(1, vec![]);
        m.on_event(
            Event::Reaped {
                pid: 100,
                exit: ExitKind::Signal(9),
            },
            now,
        );
        let a = m.on_event(Event::WorldEof, now);
        assert!(
            matches!(finished(&a), Some(Fate::WorldDied { .. })),
            "{a:?}"
        );
        // And if EOF never comes (a grandchild holds the pipe), the grace decides.
        let (mut m, now) = running(1, vec![]);
        m.on_event(
            Event::Reaped {
                pid: 100,
                exit: ExitKind::Code(0),
            },
            now,
        );
        assert!(m.next_timer().is_some());
        let a = m.on_event(Event::Timer, now + EOF_GRACE);
        assert!(
            matches!(finished(&a), Some(Fate::WorldDied { .. })),
            "{a:?}"
        );
    }

    #[test]
    fn a_planned_kill_is_signalled_reaped_reported_then_resumed() {
        let (mut m, now) = running(3, vec![kill_fault(1, 20)]);
        let a = m.on_event(
            Event::World(WorldEvent::Act {
                tick: 20,
                sim_time_s: 2.0,
                actions: vec![ProcessAction::Kill { id: 1, fault: 0 }],
            }),
            now,
        );
        assert!(a.contains(&Action::Signal {
            pid: 201,
            sig: libc::SIGKILL
        }));
        assert!(tells(&a).is_empty(), "no resume before the reap");
        let later = now + ms(3);
        let a = m.on_event(
            Event::Reaped {
                pid: 201,
                exit: ExitKind::Signal(9),
            },
            later,
        );
        assert_eq!(
            tells(&a),
            vec![
                SupervisorCommand::AgentExited {
                    id: 1,
                    incarnation: 0,
                    exit: ExitKind::Signal(9)
                },
                SupervisorCommand::Resume { tick: 20 }
            ]
        );
        assert!(a.contains(&Action::CleanDeadNodes));
        let r = &m.book.ledger.records()[0];
        assert!(r.detected && r.detected_by.as_deref() == Some("reaped"));
        assert_eq!(r.detect_ms, Some(3.0));
        assert_eq!(r.pid, Some(201));
    }

    #[test]
    fn a_restart_is_spawned_announced_with_its_token_and_its_rejoin_timed() {
        let (mut m, now) = running(2, vec![kill_fault(0, 10)]);
        m.on_event(
            Event::World(WorldEvent::Act {
                tick: 10,
                sim_time_s: 1.0,
                actions: vec![ProcessAction::Kill { id: 0, fault: 0 }],
            }),
            now,
        );
        m.on_event(
            Event::Reaped {
                pid: 200,
                exit: ExitKind::Signal(9),
            },
            now,
        );
        let a = m.on_event(
            Event::World(WorldEvent::Act {
                tick: 20,
                sim_time_s: 2.0,
                actions: vec![ProcessAction::Restart {
                    id: 0,
                    incarnation: 1,
                }],
            }),
            now,
        );
        assert!(a.contains(&Action::Spawn(Role::Agent {
            id: 0,
            incarnation: 1
        })));
        assert!(tells(&a).is_empty());
        let a = m.on_event(
            Event::Spawned {
                role: Role::Agent {
                    id: 0,
                    incarnation: 1,
                },
                pid: 300,
                token: 99,
            },
            now,
        );
        assert_eq!(
            tells(&a),
            vec![
                SupervisorCommand::AgentSpawned {
                    id: 0,
                    incarnation: 1,
                    pid: 300,
                    token: 99,
                    attached: false
                },
                SupervisorCommand::Resume { tick: 20 }
            ]
        );
        m.on_event(
            Event::World(WorldEvent::Rejoin {
                id: 0,
                tick: 20,
                sim_time_s: 2.0,
                incarnation: 1,
            }),
            now + ms(40),
        );
        let r = &m.book.ledger.records()[0];
        assert!(r.restarted);
        assert_eq!(r.rejoin_tick, Some(20));
        assert!(r.rejoin_ms.is_some());
        assert_eq!(m.book.processes.restarted, 1);
    }

    #[test]
    fn a_term_that_is_ignored_becomes_a_kill_after_the_grace() {
        let mut f = kill_fault(0, 5);
        f.kind = ProcessFault::Term;
        let (mut m, now) = running(1, vec![f]);
        let a = m.on_event(
            Event::World(WorldEvent::Act {
                tick: 5,
                sim_time_s: 0.5,
                actions: vec![ProcessAction::Term { id: 0, fault: 0 }],
            }),
            now,
        );
        assert!(a.contains(&Action::Signal {
            pid: 200,
            sig: libc::SIGTERM
        }));
        assert_eq!(m.next_timer(), Some(now + TERM_GRACE));
        let a = m.on_event(Event::Timer, now + TERM_GRACE);
        assert!(a.contains(&Action::Signal {
            pid: 200,
            sig: libc::SIGKILL
        }));
        let a = m.on_event(
            Event::Reaped {
                pid: 200,
                exit: ExitKind::Signal(9),
            },
            now + TERM_GRACE,
        );
        assert!(tells(&a).contains(&SupervisorCommand::Resume { tick: 5 }));
    }

    #[test]
    fn a_hang_is_stopped_detected_by_a_miss_and_continued() {
        let f = Fault {
            kind: ProcessFault::Hang { resume_tick: 30 },
            ..kill_fault(0, 10)
        };
        let (mut m, now) = running(2, vec![f]);
        let a = m.on_event(
            Event::World(WorldEvent::Act {
                tick: 10,
                sim_time_s: 1.0,
                actions: vec![ProcessAction::Stop { id: 0, fault: 0 }],
            }),
            now,
        );
        assert!(a.contains(&Action::Signal {
            pid: 200,
            sig: libc::SIGSTOP
        }));
        assert_eq!(tells(&a), vec![SupervisorCommand::Resume { tick: 10 }]);
        m.on_event(
            Event::World(WorldEvent::DeadlineMiss {
                id: 0,
                tick: 10,
                sim_time_s: 1.0,
            }),
            now + ms(200),
        );
        let a = m.on_event(
            Event::World(WorldEvent::Act {
                tick: 30,
                sim_time_s: 3.0,
                actions: vec![ProcessAction::Cont { id: 0, fault: 0 }],
            }),
            now,
        );
        assert!(a.contains(&Action::Signal {
            pid: 200,
            sig: libc::SIGCONT
        }));
        let r = &m.book.ledger.records()[0];
        assert_eq!(r.detected_by.as_deref(), Some("missed-deadline"));
        assert_eq!(r.detect_ms, Some(200.0));
        assert!(!r.restarted);
    }

    #[test]
    fn an_unplanned_death_is_told_to_the_world_but_not_while_the_run_ends() {
        let (mut m, now) = running(2, vec![]);
        let a = m.on_event(
            Event::Reaped {
                pid: 201,
                exit: ExitKind::Code(3),
            },
            now,
        );
        assert_eq!(
            tells(&a),
            vec![SupervisorCommand::AgentExited {
                id: 1,
                incarnation: 0,
                exit: ExitKind::Code(3)
            }]
        );
        m.on_event(
            Event::World(WorldEvent::Ending {
                tick: 50,
                sim_time_s: 5.0,
            }),
            now,
        );
        let a = m.on_event(
            Event::Reaped {
                pid: 200,
                exit: ExitKind::Code(0),
            },
            now,
        );
        assert!(tells(&a).is_empty());
        assert_eq!(m.book.processes.exited_clean, 1);
    }

    /// The completion race of the agents: one that exits cleanly on the last broadcast can
    /// be reaped before the world's `Ending` is read. Held for its grace, it is the run
    /// ending; a clean exit with no `Ending` within the grace is an exit the world is told.
    #[test]
    fn a_clean_exit_reaped_before_the_worlds_ending_is_the_run_ending() {
        let (mut m, now) = running(2, vec![]);
        let clean = |pid| Event::Reaped {
            pid,
            exit: ExitKind::Code(0),
        };
        assert!(tells(&m.on_event(clean(200), now)).is_empty());
        assert_eq!(m.next_timer(), Some(now + CLEAN_EXIT_GRACE));
        let a = m.on_event(
            Event::World(WorldEvent::Ending {
                tick: 50,
                sim_time_s: 5.0,
            }),
            now,
        );
        assert!(tells(&a).is_empty(), "{a:?}");
        assert_eq!(m.book.processes.exited_clean, 1);
        assert!(m.book.unplanned_exits().is_empty());

        let (mut m, now) = running(2, vec![]);
        assert!(tells(&m.on_event(clean(201), now)).is_empty());
        let a = m.on_event(Event::Timer, now + CLEAN_EXIT_GRACE);
        assert_eq!(
            tells(&a),
            vec![SupervisorCommand::AgentExited {
                id: 1,
                incarnation: 0,
                exit: ExitKind::Code(0)
            }]
        );
        assert_eq!(m.book.unplanned_exits().len(), 1);
    }

    /// An agent's program that ends while the run starts stops the run (a typo in
    /// `--agent-cmd` used to fly the whole run on the failsafe, exit 0); one meant to (a
    /// fixture) does not.
    #[test]
    fn an_agent_that_ends_at_start_fails_the_run_unless_it_is_meant_to() {
        for meant in [false, true] {
            let now = t0();
            let mut m = Machine::new(2, vec![], now, STARTUP_TIMEOUT, 0);
            if meant {
                m.may_fail_at_start(1);
            }
            m.start();
            let world = Role::World {
                epoch: 0,
                restore: false,
            };
            m.on_event(
                Event::Spawned {
                    role: world,
                    pid: 100,
                    token: 0,
                },
                now,
            );
            m.on_event(Event::World(WorldEvent::Ready), now);
            for id in 0..2 {
                m.on_event(
                    Event::Spawned {
                        role: Role::Agent { id, incarnation: 0 },
                        pid: 200 + id as i32,
                        token: 7,
                    },
                    now,
                );
            }
            let a = m.on_event(
                Event::Reaped {
                    pid: 201,
                    exit: ExitKind::Code(2),
                },
                now,
            );
            match finished(&a) {
                Some(Fate::AgentFailed { id, pid, exit }) => {
                    assert!(!meant);
                    assert_eq!((*id, *pid, *exit), (1, 201, ExitKind::Code(2)));
                    assert_eq!(
                        Fate::AgentFailed {
                            id: 1,
                            pid: 201,
                            exit: ExitKind::Code(2)
                        }
                        .end_reason(),
                        EndReason::AgentFailed
                    );
                }
                None => assert!(meant, "{a:?}"),
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn one_signal_stops_the_run_in_order_a_second_aborts() {
        let (mut m, now) = running(1, vec![]);
        let a = m.on_event(Event::Signal(libc::SIGHUP), now);
        assert_eq!(tells(&a), vec![SupervisorCommand::Stop]);
        assert!(finished(&a).is_none());
        let a = m.on_event(Event::Signal(libc::SIGINT), now);
        assert_eq!(finished(&a), Some(&Fate::Aborted));
    }

    #[test]
    fn a_world_that_never_gets_ready_fails_the_start_up() {
        let now = t0();
        let mut m = Machine::new(1, vec![], now, STARTUP_TIMEOUT, 0);
        m.start();
        m.on_event(
            Event::Spawned {
                role: Role::World {
                    epoch: 0,
                    restore: false,
                },
                pid: 100,
                token: 0,
            },
            now,
        );
        assert_eq!(m.next_timer(), Some(now + STARTUP_TIMEOUT));
        let a = m.on_event(Event::Timer, now + STARTUP_TIMEOUT);
        assert!(matches!(finished(&a), Some(Fate::WorldDied { .. })));
    }

    #[test]
    fn garbage_from_the_world_is_logged_not_guessed() {
        let (mut m, now) = running(1, vec![]);
        let a = m.on_event(Event::WorldGarbage("done completed".into()), now);
        assert!(matches!(
            &a[0],
            Action::Log(_, RunEvent::WorldProtocolError { line }) if line == "done completed"
        ));
        assert!(finished(&a).is_none());
    }

    fn world_kill(tick: u64) -> Fault {
        Fault {
            target: Target::World,
            ..kill_fault(0, tick)
        }
    }

    fn logged(actions: &[Action]) -> Vec<&RunEvent> {
        actions
            .iter()
            .filter_map(|a| match a {
                Action::Log(_, e) => Some(e),
                _ => None,
            })
            .collect()
    }

    /// Kills the world of `m` (pid 100) at `tick` and lets it be reaped and its pipe close;
    /// returns what the machine did about it.
    fn kill_the_world(m: &mut Machine, now: Nanos, tick: u64) -> Vec<Action> {
        let a = m.on_event(
            Event::World(WorldEvent::Act {
                tick,
                sim_time_s: tick as f64 / 10.0,
                actions: vec![ProcessAction::KillWorld { fault: 0 }],
            }),
            now,
        );
        assert!(a.contains(&Action::Signal {
            pid: 100,
            sig: libc::SIGKILL
        }));
        let mut all = m.on_event(
            Event::Reaped {
                pid: 100,
                exit: ExitKind::Signal(9),
            },
            now,
        );
        all.extend(m.on_event(Event::WorldEof, now));
        all
    }

    #[test]
    fn a_dead_world_is_restored_and_each_agent_brought_to_what_its_checkpoint_says() {
        use firefleet_common::world_to_supervisor::{AgentAtCheckpoint, AgentLifeState as Life};
        let (mut m, now) = running_restorable(3, vec![world_kill(20)], 1);
        let a = kill_the_world(&mut m, now, 20);
        assert!(finished(&a).is_none(), "restored, not over: {a:?}");
        assert!(a.contains(&Action::Spawn(Role::World {
            epoch: 1,
            restore: true
        })));
        let ev = logged(&a);
        assert!(
            ev.iter().any(|e| matches!(e, RunEvent::WorldDied { .. })),
            "{ev:?}"
        );
        assert!(ev.contains(&&RunEvent::WorldRestart { epoch: 1 }), "{ev:?}");
        m.on_event(
            Event::Spawned {
                role: Role::World {
                    epoch: 1,
                    restore: true,
                },
                pid: 101,
                token: 0,
            },
            now,
        );
        // The checkpoint: agent 0 flies as it does, agent 1 was down then, agent 2 hung.
        let life = |id, life| AgentAtCheckpoint {
            id,
            incarnation: 0,
            life,
        };
        let a = m.on_event(
            Event::World(WorldEvent::Restored {
                tick: 20,
                sim_time_s: 2.0,
                agents: vec![life(0, Life::Up), life(1, Life::Down), life(2, Life::Hung)],
            }),
            now,
        );
        let announced = |id: u32| SupervisorCommand::AgentSpawned {
            id,
            incarnation: 0,
            pid: 200 + id,
            token: 7,
            attached: true,
        };
        assert_eq!(tells(&a), vec![announced(0), announced(2)], "no resume yet");
        assert!(a.contains(&Action::Signal {
            pid: 201,
            sig: libc::SIGKILL
        }));
        assert!(a.contains(&Action::Signal {
            pid: 202,
            sig: libc::SIGSTOP
        }));
        // Agent 1's process is replaced quietly: the restored world already has it down.
        let a = m.on_event(
            Event::Reaped {
                pid: 201,
                exit: ExitKind::Signal(9),
            },
            now,
        );
        assert_eq!(tells(&a), vec![SupervisorCommand::Resume { tick: 20 }]);
        assert!(
            !logged(&a)
                .iter()
                .any(|e| matches!(e, RunEvent::Detected { .. })),
            "a replaced process detects no fault: {a:?}"
        );
        m.on_event(Event::World(WorldEvent::Started { agents: 3 }), now);
        let r = &m.book.ledger.records()[0];
        assert_eq!(r.target, "world");
        assert!(r.detected && r.restarted, "{r:?}");
        assert_eq!(r.rejoin_tick, Some(20));
        assert_eq!(m.status_view().state, "running");
    }

    #[test]
    fn a_restore_replaces_an_agent_of_another_incarnation_with_the_checkpoints() {
        use firefleet_common::world_to_supervisor::{AgentAtCheckpoint, AgentLifeState as Life};
        let (mut m, now) = running_restorable(1, vec![world_kill(40)], 1);
        // Agent 0 was restarted (incarnation 1) after the checkpoint the world restores.
        m.on_event(
            Event::Reaped {
                pid: 200,
                exit: ExitKind::Signal(9),
            },
            now,
        );
        m.on_event(
            Event::World(WorldEvent::Act {
                tick: 30,
                sim_time_s: 3.0,
                actions: vec![ProcessAction::Restart {
                    id: 0,
                    incarnation: 1,
                }],
            }),
            now,
        );
        m.on_event(
            Event::Spawned {
                role: Role::Agent {
                    id: 0,
                    incarnation: 1,
                },
                pid: 300,
                token: 8,
            },
            now,
        );
        kill_the_world(&mut m, now, 40);
        m.on_event(
            Event::Spawned {
                role: Role::World {
                    epoch: 1,
                    restore: true,
                },
                pid: 101,
                token: 0,
            },
            now,
        );
        let a = m.on_event(
            Event::World(WorldEvent::Restored {
                tick: 20,
                sim_time_s: 2.0,
                agents: vec![AgentAtCheckpoint {
                    id: 0,
                    incarnation: 0,
                    life: Life::Up,
                }],
            }),
            now,
        );
        assert!(a.contains(&Action::Signal {
            pid: 300,
            sig: libc::SIGKILL
        }));
        assert!(tells(&a).is_empty());
        let a = m.on_event(
            Event::Reaped {
                pid: 300,
                exit: ExitKind::Signal(9),
            },
            now,
        );
        assert!(a.contains(&Action::Spawn(Role::Agent {
            id: 0,
            incarnation: 0
        })));
        assert!(
            tells(&a).is_empty(),
            "resumed only once the new process is there"
        );
        let a = m.on_event(
            Event::Spawned {
                role: Role::Agent {
                    id: 0,
                    incarnation: 0,
                },
                pid: 301,
                token: 9,
            },
            now,
        );
        assert_eq!(
            tells(&a),
            vec![
                SupervisorCommand::AgentSpawned {
                    id: 0,
                    incarnation: 0,
                    pid: 301,
                    token: 9,
                    attached: false
                },
                SupervisorCommand::Resume { tick: 20 }
            ]
        );
    }

    #[test]
    fn a_world_that_cannot_be_restored_again_ends_the_run() {
        let (mut m, now) = running_restorable(1, vec![world_kill(20)], 0);
        let a = kill_the_world(&mut m, now, 20);
        assert!(
            matches!(finished(&a), Some(Fate::WorldDied { .. })),
            "{a:?}"
        );
        // The log's last lines come before the loop stops.
        assert!(matches!(a.last(), Some(Action::Finish(_))), "{a:?}");
        assert!(
            logged(&a)
                .iter()
                .any(|e| matches!(e, RunEvent::WorldDied { .. }))
        );
    }

    #[test]
    fn agents_reaped_after_the_run_is_over_still_exit_in_the_log_and_the_counts() {
        let (mut m, now) = running(2, vec![]);
        let done = WorldEvent::Done {
            outcome: Box::new(WorldOutcome {
                end: EndReason::Duration,
                ..WorldOutcome::default()
            }),
        };
        m.on_event(Event::World(done), now);
        m.on_event(
            Event::Reaped {
                pid: 100,
                exit: ExitKind::Code(0),
            },
            now,
        );
        let a = m.on_event(Event::WorldEof, now);
        assert!(finished(&a).is_some());
        for (pid, exit) in [(200, ExitKind::Code(0)), (201, ExitKind::Signal(15))] {
            let a = m.on_event(Event::Reaped { pid, exit }, now);
            assert!(
                matches!(logged(&a)[..], [RunEvent::Exit { pid: Some(p), .. }] if *p == pid),
                "{a:?}"
            );
        }
        let p = &m.book.processes;
        assert_eq!((p.spawned, p.exited_clean, p.killed), (3, 2, 1), "{p:?}");
    }
}
