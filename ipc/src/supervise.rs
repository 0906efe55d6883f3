//! The supervisor of an ipc run: the thin loop around [`firefleet_supervisor::machine::Machine`].
//!
//! It stays off the per-tick data path: world and agents talk directly. Everything that
//! happens reaches one channel the loop blocks on (no polling): a waiter thread per child
//! (`Child::wait` reaps exactly that child, promptly — prompt reaping is what lets iceoryx2
//! see a dead node as dead), a thread reading the world's report lines, and a thread in
//! `sigwait` for SIGINT, SIGTERM and SIGHUP. The loop feeds each event to the machine and
//! performs the actions it returns: spawn, signal (by pidfd), tell the world, log.
//!
//! Order of the set-up matters: the supervisor creates its own iceoryx2 services (one
//! publisher port, its own) before the first child exists, and every child gets all
//! inherited fds marked close-on-exec, so no child holds a supervisor port.

use std::collections::{HashMap, VecDeque};
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::service::Service;

use crate::agent::{AGENT_CONFIG_ENV, AgentConfig, ServiceNames};
use crate::namespace::{self as ffipc, RunIpc, RunLock};
use crate::wake::semaphore;
use crate::world::{WORLD_CONFIG_ENV, WorldConfig};
use firefleet_common::rundir::{self, EndReason, TickRow, WorldOutcome};
use firefleet_common::supervisor_to_world::{ExitKind, SupervisorToWorld};
use firefleet_common::wake::Wake;
use firefleet_common::world_to_supervisor::WorldEvent;
use firefleet_common::{MAX_AGENTS, PROTOCOL_VERSION};

use crate::spawn::{Pidfd, proc_state, secret_pipe, spawn_child_with, wait_exit};
use firefleet_common::clock::Nanos;
use firefleet_common::rundir::events::{EventLog, RunEvent, RunTime};
use firefleet_supervisor::flight::{ProcessLayer, RunResult};

use crate::hosts::remote::Remotes;
use firefleet_supervisor::machine::{Action, Event, Fate, Machine, Role, STARTUP_TIMEOUT};
use firefleet_supervisor::plan::{AgentProgram, SwarmPlan};

/// In a live run's directory in the run root: the path of its run directory (how
/// `firefleet top` finds the newest running run).
pub const RUN_DIR_POINTER: &str = "out";

/// Grace for children to exit after the run ended, before SIGKILL.
pub const EXIT_GRACE: Duration = Duration::from_secs(3);
/// How long a SIGSTOPped process may take to show as stopped.
pub const STOP_CONFIRM: Duration = Duration::from_secs(2);

/// The process layer `run` and `eval` fly through (`firefleet_supervisor::flight`).
pub struct Ipc;

impl ProcessLayer for Ipc {
    fn preflight(&self, agents: usize) -> anyhow::Result<()> {
        ensure_fd_limit(agents)?;
        ensure_process_limit(agents)?;
        ffipc::run_root()?;
        Ok(())
    }

    fn fly(
        &self,
        plan: &SwarmPlan,
        dir: &Path,
        progress: &mut dyn FnMut(u64),
    ) -> anyhow::Result<RunResult> {
        run(plan, dir, progress)
    }
}

/// Checks the file-descriptor limit against what N agents need, raising the soft limit to
/// the hard one when that is enough. The world holds ~5 fds per agent plus ~30 (measured:
/// 527 at N = 100, 1307 at N = 256).
pub fn ensure_fd_limit(agents: usize) -> anyhow::Result<()> {
    let need = (40 + 8 * agents) as libc::rlim_t;
    raise_soft_limit(libc::RLIMIT_NOFILE, need).map_err(|lim| {
        anyhow::anyhow!(
            "the open-file limit is {} (hard {}), but {agents} agents need about {need} file \
             descriptors in the world process; raise it with `ulimit -n {need}`",
            lim.rlim_cur,
            lim.rlim_max
        )
    })
}

/// Makes `resource`'s soft limit at least `need`, raising it up to the hard limit; `Err`
/// with the limit as it is when the hard limit is lower (or the raise is refused). An
/// unlimited limit is `RLIM_INFINITY`, above any need; a limit that cannot be read is not
/// in the way.
fn raise_soft_limit(
    resource: libc::__rlimit_resource_t,
    need: libc::rlim_t,
) -> Result<(), libc::rlimit> {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: valid pointer to an rlimit.
    if unsafe { libc::getrlimit(resource, &mut lim) } != 0 || lim.rlim_cur >= need {
        return Ok(());
    }
    if lim.rlim_max >= need {
        let raised = libc::rlimit {
            rlim_cur: need,
            rlim_max: lim.rlim_max,
        };
        // SAFETY: valid pointer to an rlimit.
        if unsafe { libc::setrlimit(resource, &raised) } == 0 {
            return Ok(());
        }
    }
    Err(lim)
}

/// Checks that this user may start the run's processes: the per-user task limit
/// (`RLIMIT_NPROC`, which counts threads; raised to the hard limit when that is enough) and
/// the kernel's `pid_max`, for one process per agent with its threads plus the world and the
/// supervisor. A thousand agents need about 2 100 tasks.
pub fn ensure_process_limit(agents: usize) -> anyhow::Result<()> {
    let need = (2 * agents + 64) as libc::rlim_t;
    let pid_max: Option<u64> = std::fs::read_to_string("/proc/sys/kernel/pid_max")
        .ok()
        .and_then(|s| s.trim().parse().ok());
    if let Some(max) = pid_max.filter(|m| *m < need) {
        bail!(
            "{agents} agents need about {need} processes and threads, but the kernel's pid_max is {max}"
        );
    }
    raise_soft_limit(libc::RLIMIT_NPROC, need).map_err(|lim| {
        anyhow::anyhow!(
            "the process limit is {} (hard {}), but {agents} agents need about {need} processes \
             and threads of this user; raise it with `ulimit -u {need}`",
            lim.rlim_cur,
            lim.rlim_max
        )
    })
}

/// The supervisor's two services: its messages to the world and their wake-up.
struct Link<S: Service> {
    publisher: Publisher<S, SupervisorToWorld, ()>,
    notifier: Notifier<S>,
    /// Semaphore path only: a notifier on the world's command event, the one listener the
    /// world sleeps on there; opened once the world has made the service.
    command_notifier: std::cell::OnceCell<Notifier<S>>,
    wake: Wake,
    cfg: iceoryx2::config::Config,
    // Last: the ports above go before their node.
    node: Node<S>,
}

/// [`Link`] on the run's wake path (`crate::wake`).
enum WorldLink {
    Datagram(Link<ipc::Service>),
    Semaphore(Link<semaphore::Service>),
}

impl WorldLink {
    fn create(ipc: &RunIpc, wake: Wake) -> anyhow::Result<Self> {
        Ok(match wake {
            Wake::Semaphore => WorldLink::Semaphore(Link::create(ipc, wake)?),
            Wake::Datagram => WorldLink::Datagram(Link::create(ipc, wake)?),
            other => bail!("wake path {other}: only the bench's floor flies it"),
        })
    }

    fn tell(&self, m: SupervisorToWorld) {
        match self {
            WorldLink::Datagram(l) => l.tell(m),
            WorldLink::Semaphore(l) => l.tell(m),
        }
    }

    /// Removes the stale resources of the run's dead nodes (with the run's concepts).
    fn remove_dead_nodes(&self) -> Vec<ffipc::DeadNode> {
        match self {
            WorldLink::Datagram(l) => ffipc::remove_dead_nodes_of::<ipc::Service>(&l.cfg),
            WorldLink::Semaphore(l) => ffipc::remove_dead_nodes_of::<semaphore::Service>(&l.cfg),
        }
    }
}

impl<S: Service> Link<S> {
    /// Creates the services with exactly one publisher and one notifier (ours) and one
    /// subscriber and one listener (the world's): no agent can speak for the supervisor.
    fn create(ipc: &RunIpc, wake: Wake) -> anyhow::Result<Self> {
        // Lean: no automatic dead-node clean-up in the supervisor's node (iceoryx2 would do
        // one on its destruction, falling back to its global, shared namespace for a node
        // without details). The supervisor cleans dead nodes itself (`remove_dead_nodes`, on
        // every death it reaps), and the run's directory and shared memory go with the run.
        let cfg = ipc.config(true)?;
        let e = |what: &'static str| {
            move |err: &dyn std::fmt::Debug| anyhow::anyhow!("{what}: {err:?}")
        };
        let node = NodeBuilder::new()
            .name(&NodeName::new(ffipc::supervisor_node_name()).map_err(|x| e("node name")(&x))?)
            .config(&cfg)
            .create::<S>()
            .map_err(|x| e("supervisor node")(&x))?;
        // The run's first node made its management segment: private from now on.
        ipc.guard_segments()?;
        let svc = node
            .service_builder(&ServiceName::new(ffipc::SVC_SUPERVISOR).map_err(|x| e("name")(&x))?)
            .publish_subscribe::<SupervisorToWorld>()
            .max_publishers(1)
            .max_subscribers(1)
            .history_size(0)
            .subscriber_max_buffer_size(2 * MAX_AGENTS + 16)
            .enable_safe_overflow(true)
            .create()
            .map_err(|x| e("supervisor service")(&x))?;
        let publisher = svc
            .publisher_builder()
            .create()
            .map_err(|x| e("publisher")(&x))?;
        let ev = node
            .service_builder(
                &ServiceName::new(ffipc::SVC_SUPERVISOR_EVENT).map_err(|x| e("name")(&x))?,
            )
            .event()
            .event_id_max_value(ffipc::EVENT_ID_MAX)
            .max_notifiers(1)
            .max_listeners(1)
            .create()
            .map_err(|x| e("supervisor event")(&x))?;
        let notifier = ev
            .notifier_builder()
            .create()
            .map_err(|x| e("notifier")(&x))?;
        Ok(Link {
            publisher,
            notifier,
            command_notifier: std::cell::OnceCell::new(),
            wake,
            cfg,
            node,
        })
    }

    /// The notifier on the world's command event (semaphore path), opened on first use;
    /// None until the world has made the service (the world then looks again within its
    /// longest wait, 500 ms).
    fn command_notifier(&self) -> Option<&Notifier<S>> {
        if let Some(n) = self.command_notifier.get() {
            return Some(n);
        }
        let n = ServiceName::new(ffipc::SVC_COMMAND_EVENT)
            .ok()
            .and_then(|name| self.node.service_builder(&name).event().open().ok())
            .and_then(|ev| ev.notifier_builder().create().ok())?;
        Some(self.command_notifier.get_or_init(|| n))
    }

    fn tell(&self, m: SupervisorToWorld) {
        if self.publisher.send_copy(m).is_err() || self.notifier.notify().is_err() {
            tracing::warn!(?m, "could not reach the world");
        }
        if self.wake.is_semaphore() {
            match self.command_notifier() {
                Some(n) => {
                    if n.notify().is_err() {
                        tracing::warn!(?m, "could not wake the world");
                    }
                }
                None => tracing::debug!(?m, "the world's command event is not there yet"),
            }
        }
    }
}

/// Blocks SIGINT, SIGTERM and SIGHUP in this thread (and the threads it starts later) and
/// receives them in a thread of their own. Call before starting any other thread.
fn start_signal_thread(tx: Sender<Event>) {
    let set = firefleet_supervisor::signals::block_stop_signals();
    std::thread::spawn(move || {
        loop {
            let mut sig: libc::c_int = 0;
            // SAFETY: `set` is a valid, initialised sigset.
            if unsafe { libc::sigwait(&set, &mut sig) } == 0 && tx.send(Event::Signal(sig)).is_err()
            {
                return;
            }
        }
    });
}

/// What the loop needs to start and signal children.
struct Executor<'a> {
    plan: &'a SwarmPlan,
    /// The run's other hosts (`crate::hosts`), if it has any.
    remotes: Option<Remotes>,
    ipc: RunIpc,
    out_dir: PathBuf,
    tx: Sender<Event>,
    link: WorldLink,
    pidfds: HashMap<i32, Pidfd>,
    /// Each local child's log pump (`crate::logs`), by pid.
    pumps: HashMap<i32, std::thread::JoinHandle<()>>,
    events: EventLog,
    progress: &'a mut dyn FnMut(u64),
    /// The last few logged events, for `status.json`.
    recent: VecDeque<String>,
    run_id: String,
    t0: Instant,
}

/// Lines of a failed agent's log the run's error shows.
const FAILED_TAIL_LINES: usize = 12;

/// "exited with status 2", "was killed by SIGSEGV".
fn exit_words(exit: ExitKind) -> String {
    match exit {
        ExitKind::Code(c) => format!("exited with status {c}"),
        ExitKind::Signal(s) => format!("was ended by signal {s}"),
        other => format!("ended ({other})"),
    }
}

/// Events `status.json` keeps (newest last).
const RECENT_EVENTS: usize = 8;

impl Executor<'_> {
    /// Forgets a reaped child (a local one's pidfd, a remote one's entry).
    fn reaped(&mut self, pid: i32) {
        self.pidfds.remove(&pid);
        if let Some(r) = &self.remotes {
            r.reaped(pid);
        }
    }

    /// Writes a line to `events.jsonl`, and (but for the start-up's) to the live view's
    /// recent events.
    fn log(&mut self, at: RunTime, e: RunEvent) {
        if !matches!(e, RunEvent::Spawn { .. } | RunEvent::Started { .. }) {
            let mut line = format!("{:8.1} s  {}", at.sim_s, e.name());
            if let Ok(serde_json::Value::Object(m)) = serde_json::to_value(&e) {
                for (k, v) in m.iter().filter(|(k, _)| *k != "event").take(4) {
                    line += &format!(" {k}={v}");
                }
            }
            if self.recent.len() == RECENT_EVENTS {
                self.recent.pop_front();
            }
            self.recent.push_back(line);
        }
        self.events.log(at, e);
    }

    /// Starts `role`'s process: the event that says so, or none yet (a process on another
    /// host: its host's answer comes on the channel).
    fn spawn(&mut self, role: Role) -> Option<Event> {
        match self.try_spawn(role) {
            Ok(Some((pid, token))) => Some(Event::Spawned { role, pid, token }),
            Ok(None) => None,
            Err(e) => Some(Event::SpawnFailed {
                role,
                host_down: e.downcast_ref::<crate::hosts::remote::HostDown>().is_some(),
                error: format!("{e:#}"),
            }),
        }
    }

    fn try_spawn(&mut self, role: Role) -> anyhow::Result<Option<(i32, u64)>> {
        let token = ffipc::new_token();
        let sc = &self.plan.scenario;
        let mut cmd;
        // An agent's token, for it to read on its descriptor 3 (`docs/protocol.md` §1).
        let mut token_pipe = None;
        // Where the child's output goes: (pipe, file, who, cap).
        let log;
        match role {
            Role::World { epoch, restore } => {
                cmd = Command::new(&self.plan.exe);
                cmd.arg("world");
                let config = WorldConfig {
                    protocol_version: PROTOCOL_VERSION,
                    ipc: self.ipc.clone(),
                    scenario: sc.clone(),
                    out_dir: self.out_dir.clone(),
                    tick_deadline_ms: self.plan.tick_deadline_ms,
                    rejoin_timeout_s: self.plan.rejoin_timeout_s,
                    realtime_factor: self.plan.realtime_factor,
                    startup_timeout_s: self.plan.rejoin_timeout_s,
                    faults: self.plan.faults.clone(),
                    synthetic_cells: self.plan.synthetic_cells,
                    checkpoint_every_s: self.plan.checkpoint_every_s,
                    restore,
                    epoch,
                    wake: self.plan.wake,
                    hosts: sc.hosts.len(),
                };
                cmd.env(WORLD_CONFIG_ENV, config.to_env_value());
                let (r, w) = std::io::pipe().context("the world's log pipe")?;
                cmd.stderr(w);
                log = Some((
                    r,
                    crate::logs::world_log(&self.out_dir),
                    format!("world, epoch {epoch}"),
                    crate::logs::MAX_WORLD_LOG_BYTES,
                ));
            }
            Role::Agent { id, incarnation } => {
                let program = &self.plan.programs[id];
                let law = match program {
                    AgentProgram::BuiltIn { law } => law.clone(),
                    AgentProgram::External { .. } => String::new(),
                };
                let config = AgentConfig {
                    protocol_version: PROTOCOL_VERSION,
                    ipc: self.ipc.clone(),
                    services: ServiceNames::default(),
                    agent_id: id,
                    incarnation,
                    token,
                    token_fd: None,
                    supervisor_pid: std::process::id(),
                    controller: law,
                    views: !firefleet_world::radio::is_perfect(sc, &self.plan.faults),
                    scenario: sc.clone(),
                    fixture: self
                        .plan
                        .fixtures
                        .iter()
                        .find(|(i, _)| *i == id)
                        .map(|(_, f)| *f),
                    wake: self.plan.wake,
                };
                if let Some(remotes) = &mut self.remotes
                    && remotes.host_of(id).is_some()
                {
                    remotes.spawn(program, config, &self.ipc)?;
                    return Ok(None);
                }
                match program {
                    AgentProgram::BuiltIn { .. } => {
                        cmd = Command::new(&self.plan.exe);
                        cmd.arg("agent");
                    }
                    AgentProgram::External { command, .. } => {
                        cmd = Command::new("/bin/sh");
                        cmd.arg("-c").arg(format!("exec {command}"));
                    }
                }
                cmd.env(AGENT_CONFIG_ENV, config.to_env_value());
                token_pipe = Some(secret_pipe(token).context("the token's pipe")?);
                // An agent's stdout and stderr go to its log and on to the supervisor's
                // stderr (`crate::logs`).
                let (r, w) = std::io::pipe().context("the agent's log pipe")?;
                cmd.stdout(w.try_clone().context("the agent's log pipe")?);
                cmd.stderr(w);
                log = Some((
                    r,
                    crate::logs::agent_log(&self.out_dir, id),
                    format!("agent {id}, incarnation {incarnation}"),
                    crate::logs::MAX_AGENT_LOG_BYTES,
                ));
            }
        }
        // `cmd` (and the pipes' write ends it holds) is gone once the child has started.
        let mut child =
            spawn_child_with(cmd, role.is_world(), token_pipe.as_ref()).context("spawning")?;
        drop(token_pipe);
        let pid = child.id() as i32;
        if let Some((r, path, who, cap)) = log {
            let now_s = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs());
            let header = format!(
                "--- {who}, pid {pid}, {} UTC ---\n",
                rundir::utc_stamp(now_s)
            );
            match crate::logs::pump(r, path, header, cap) {
                Ok(h) => {
                    self.pumps.insert(pid, h);
                }
                Err(e) => tracing::warn!(pid, %e, "log file"),
            }
        }
        match Pidfd::open(pid) {
            Ok(fd) => {
                self.pidfds.insert(pid, fd);
            }
            Err(e) => tracing::warn!(pid, %e, "pidfd_open"),
        }
        if let Some(out) = child.stdout.take() {
            let tx = self.tx.clone();
            std::thread::spawn(move || {
                for line in std::io::BufReader::new(out).lines() {
                    let Ok(l) = line else { break };
                    let ev = match WorldEvent::from_line(&l) {
                        Ok(w) => Event::World(w),
                        Err(_) => Event::WorldGarbage(l),
                    };
                    if tx.send(ev).is_err() {
                        return;
                    }
                }
                let _ = tx.send(Event::WorldEof);
            });
        }
        let tx = self.tx.clone();
        std::thread::spawn(move || {
            let exit = wait_exit(&mut child);
            let _ = tx.send(Event::Reaped { pid, exit });
        });
        tracing::info!(?role, pid, "spawned");
        Ok(Some((pid, token)))
    }

    /// What the run says of agent `id` (process `pid`) that ended while the run started:
    /// how it ended, the last lines it wrote and where its whole log is.
    fn failed_at_start(&self, id: usize, pid: i32, exit: ExitKind) -> String {
        if let Some(h) = self.pumps.get(&pid) {
            crate::logs::wait_for(h, Duration::from_secs(1));
        }
        let path = crate::logs::agent_log(&self.out_dir, id);
        let program = match &self.plan.programs[id] {
            AgentProgram::BuiltIn { law } => format!("firefleet's agent ({law})"),
            AgentProgram::External { command, .. } => format!("`{command}`"),
        };
        let lines: Vec<String> = crate::logs::tail(&path, FAILED_TAIL_LINES)
            .into_iter()
            .filter(|l| !l.starts_with("--- agent "))
            .collect();
        let said = if lines.is_empty() {
            "it wrote nothing".to_string()
        } else {
            format!("its last lines:\n    {}", lines.join("\n    "))
        };
        format!(
            "agent {id} ({program}, pid {pid}) {} before the run started, outside any fault \
             plan; {said}\n  whole log: {}",
            exit_words(exit),
            path.display()
        )
    }

    /// Rewrites `status.json` (atomically): what `firefleet top` shows.
    fn write_status(&self, machine: &Machine, end: Option<EndReason>) {
        let v = machine.status_view();
        let sc = &self.plan.scenario;
        let st = rundir::RunStatus {
            run_id: self.run_id.clone(),
            supervisor_pid: std::process::id(),
            preset: sc.preset.clone(),
            task: sc.task.as_str().into(),
            seed: sc.seed,
            state: if end.is_some() { "finished" } else { v.state }.into(),
            end_reason: end,
            tick: v.tick,
            sim_time_s: v.sim_time_s,
            duration_s: sc.duration_s,
            wall_s: self.t0.elapsed().as_secs_f64(),
            written_unix_ms: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_millis() as u64)
                .unwrap_or(0),
            burning_cells: v.burning_cells,
            affected_cells: v.affected_cells,
            agents: v.agents,
            recent: self.recent.iter().cloned().collect(),
        };
        if let Err(e) = st.write(&self.out_dir) {
            tracing::warn!(%e, "writing status.json");
        }
    }

    fn signal(&self, pid: i32, sig: i32) {
        if let Some(remotes) = self.remotes.as_ref().filter(|r| r.owns(pid)) {
            if !remotes.signal(pid, sig) {
                tracing::warn!(pid, sig, "a remote agent's signal was not confirmed");
            }
            return;
        }
        let sent = match self.pidfds.get(&pid) {
            Some(fd) => fd.signal(sig),
            None => false,
        };
        if sent && sig == libc::SIGSTOP {
            // The world resumes only once the target is really stopped, so the hang lands
            // before the same tick however the scheduler runs it.
            let until = Instant::now() + STOP_CONFIRM;
            while proc_state(pid).is_some_and(|s| s != 'T' && s != 't' && s != 'Z')
                && Instant::now() < until
            {
                std::thread::sleep(Duration::from_micros(200));
            }
        }
    }

    /// Performs one action; `Finish` is returned to the loop.
    fn perform(&mut self, a: Action, machine: &Machine, fed: &mut VecDeque<Event>) -> Option<Fate> {
        match a {
            Action::Spawn(role) => fed.extend(self.spawn(role)),
            Action::Signal { pid, sig } => self.signal(pid, sig),
            Action::Tell(c) => self.link.tell(c.into()),
            Action::CleanDeadNodes => match self.ipc.guard_segments() {
                Ok(()) => {
                    let dead = self.link.remove_dead_nodes();
                    tracing::info!(?dead, "removed stale resources");
                }
                // iceoryx2's clean-up would wait for ever: the run goes on without it.
                Err(e) => eprintln!("firefleet: warning: not cleaning dead nodes: {e}"),
            },
            Action::Log(at, e) => self.log(at, e),
            Action::WriteStatus => self.write_status(machine, None),
            Action::Warn(m) => eprintln!("firefleet: {m}"),
            Action::Progress { tick } => (self.progress)(tick),
            Action::Finish(f) => return Some(f),
        }
        None
    }
}

/// Runs the swarm as processes, its files in `dir` (which must exist).
pub fn run(
    plan: &SwarmPlan,
    dir: &Path,
    progress: &mut dyn FnMut(u64),
) -> anyhow::Result<RunResult> {
    let sc = &plan.scenario;
    if sc.agents > MAX_AGENTS {
        bail!(
            "{} agents requested; the services are sized for at most {MAX_AGENTS}",
            sc.agents
        );
    }
    ensure_fd_limit(sc.agents)?;
    ensure_process_limit(sc.agents)?;
    let root = ffipc::run_root()?;
    let swept = ffipc::sweep_dead_runs(&root);
    if !swept.is_empty() {
        tracing::info!(?swept, "removed leftovers of dead runs");
    }
    let run_id = ffipc::new_run_id();
    let lock = RunLock::acquire(&root, &run_id).context("taking the run's identity")?;
    let dir = std::fs::canonicalize(dir)?;
    let (tx, rx) = mpsc::channel();
    start_signal_thread(tx.clone());
    let opened = (|| {
        let link = WorldLink::create(&lock.ipc(), plan.wake)?;
        let events = if plan.resume {
            EventLog::append(&dir.join(rundir::EVENTS_JSONL))?
        } else {
            EventLog::create(&dir.join(rundir::EVENTS_JSONL))?
        };
        // The other hosts take the run before anything starts: one that cannot is an error
        // that names it.
        let remotes = if sc.hosts.is_empty() {
            None
        } else {
            let key_file = plan
                .key_file
                .as_deref()
                .context("agents on other hosts need --key-file")?;
            let key = crate::hosts::key::load(key_file)?;
            let views = !firefleet_world::radio::is_perfect(sc, &plan.faults);
            Some(Remotes::connect(
                &sc.hosts, sc.agents, views, &key, &run_id, &tx,
            )?)
        };
        anyhow::Ok((link, events, remotes))
    })();
    let (link, events, remotes) = match opened {
        Ok(o) => o,
        Err(e) => {
            // Nothing of the run is left: no process was started, and its nodes' files go.
            drop(lock);
            ffipc::remove_run(&root, &run_id);
            return Err(e);
        }
    };
    let mut ex = Executor {
        plan,
        remotes,
        ipc: lock.ipc(),
        out_dir: dir.clone(),
        tx,
        link,
        pidfds: HashMap::new(),
        pumps: HashMap::new(),
        events,
        progress,
        recent: VecDeque::new(),
        run_id: run_id.clone(),
        t0: Instant::now(),
    };
    // Where `firefleet top` finds this run while it lives.
    let _ = rundir::write_new_file(
        &root.join(&run_id).join(RUN_DIR_POINTER),
        dir.display().to_string().as_bytes(),
    );
    let mut machine = Machine::new(
        sc.agents,
        plan.schedule.clone(),
        Nanos::monotonic(),
        STARTUP_TIMEOUT + Duration::from_secs_f64(plan.rejoin_timeout_s),
        plan.world_restarts(),
    );
    for (id, _) in &plan.fixtures {
        machine.may_fail_at_start(*id);
    }
    let fate = supervise(&mut machine, &mut ex, &rx);
    ex.write_status(&machine, Some(fate.end_reason()));
    // Whatever happened: no child outlives the run; clean up only once all are reaped.
    let all_reaped = end_all(
        &mut machine,
        &mut ex,
        &rx,
        matches!(fate, Fate::Finished(_)),
    );
    // Its log is complete once its pipe's last writer is gone (the run's children are).
    let failed_why = match &fate {
        Fate::AgentFailed { id, pid, exit } => Some(ex.failed_at_start(*id, *pid, *exit)),
        _ => None,
    };
    let hosts = match ex.remotes.take() {
        Some(r) => {
            let mut records = r.records();
            for h in &mut records {
                h.outages = machine.book.outages_of(&h.name);
            }
            r.close();
            records
        }
        None => Vec::new(),
    };
    let shm_before_cleanup = ffipc::shm_files(&run_id);
    drop(ex.link);
    if all_reaped {
        drop(lock);
        ffipc::remove_run(&root, &run_id);
    } else {
        eprintln!(
            "firefleet: warning: a child of run {run_id} could not be reaped; leaving its files ({} in /dev/shm)",
            shm_before_cleanup.len()
        );
        std::mem::forget(lock);
    }
    let shm_left = ffipc::shm_files(&run_id);
    let (outcome, died) = match &fate {
        Fate::Finished(o) => (*o.clone(), None),
        Fate::WorldDied { why, .. } => (partial_outcome(&dir), Some(why.clone())),
        Fate::Aborted => (partial_outcome(&dir), None),
        Fate::AgentFailed { .. } => {
            let mut o = partial_outcome(&dir);
            o.end = EndReason::AgentFailed;
            (o, failed_why)
        }
    };
    for a in machine.end(fate.end_reason(), shm_left.len()) {
        if let Action::Log(at, e) = a {
            ex.events.log(at, e);
        }
    }
    Ok(RunResult {
        end: fate.end_reason(),
        outcome,
        died,
        processes: machine.book.processes.clone(),
        run_id,
        shm_left,
        faults: machine.book.ledger.records(),
        unplanned_exits: machine.book.unplanned_exits(),
        hosts,
    })
}

/// The loop: wait for the next event (or the machine's timer), feed it, perform.
fn supervise(machine: &mut Machine, ex: &mut Executor, rx: &Receiver<Event>) -> Fate {
    let mut fed: VecDeque<Event> = VecDeque::new();
    let mut actions = if ex.plan.resume {
        machine.start_resumed()
    } else {
        machine.start()
    };
    loop {
        for a in actions.drain(..) {
            if let Some(f) = ex.perform(a, machine, &mut fed) {
                return f;
            }
        }
        let ev = if let Some(e) = fed.pop_front() {
            e
        } else {
            let timeout = machine
                .next_timer()
                .map(|t| t.since(Nanos::monotonic()))
                .unwrap_or(Duration::from_secs(3600));
            match rx.recv_timeout(timeout) {
                Ok(e) => e,
                Err(RecvTimeoutError::Timeout) => Event::Timer,
                Err(RecvTimeoutError::Disconnected) => {
                    return Fate::WorldDied {
                        exit: None,
                        why: "the supervisor's event channel closed".into(),
                    };
                }
            }
        };
        if let Event::Reaped { pid, .. } = &ev {
            ex.reaped(*pid);
        }
        actions = machine.on_event(ev, Nanos::monotonic());
    }
}

/// Ends every child still running: after a finished run they have [`EXIT_GRACE`] to exit on
/// their own (agents got the done broadcast), then SIGTERM, then SIGKILL, reaping all. True
/// if every child was reaped.
fn end_all(machine: &mut Machine, ex: &mut Executor, rx: &Receiver<Event>, finished: bool) -> bool {
    let remote_live = |ex: &Executor| ex.remotes.as_ref().map_or(0, Remotes::live);
    for (sig, grace) in [
        (0, EXIT_GRACE),
        (libc::SIGTERM, EXIT_GRACE),
        (libc::SIGKILL, EXIT_GRACE),
    ] {
        if ex.pidfds.is_empty() && remote_live(ex) == 0 {
            break;
        }
        if sig == 0 && !finished {
            continue;
        }
        if sig != 0 {
            for fd in ex.pidfds.values() {
                fd.signal(sig);
            }
        }
        if sig == libc::SIGTERM
            && let Some(r) = &ex.remotes
        {
            // Each host ends its agents (SIGTERM, a grace, SIGKILL) and reports them.
            r.bye();
        }
        let grace = if remote_live(ex) > 0 {
            grace.max(crate::hosts::remote::BYE_TIMEOUT)
        } else {
            grace
        };
        let until = Instant::now() + grace;
        while !ex.pidfds.is_empty() || remote_live(ex) > 0 {
            let Some(left) = until.checked_duration_since(Instant::now()) else {
                break;
            };
            match rx.recv_timeout(left) {
                Ok(ev @ (Event::Reaped { .. } | Event::Host(_))) => {
                    if let Event::Reaped { pid, .. } = &ev {
                        ex.reaped(*pid);
                    }
                    for a in machine.on_event(ev, Nanos::monotonic()) {
                        match a {
                            Action::Log(at, e) => {
                                ex.events.log(at, e);
                            }
                            Action::Warn(m) => eprintln!("firefleet: {m}"),
                            _ => {}
                        }
                    }
                }
                Ok(_) => {}
                Err(_) => break,
            }
        }
    }
    if let Some(r) = &ex.remotes {
        r.bye();
    }
    ex.pidfds.is_empty()
}

/// Rebuilds what a dead world measured from its `ticks.csv` (flushed every sim second and
/// before every fault): ticks, time, fire state, separation, deadline misses. The trajectory
/// hash cannot be rebuilt and stays empty.
pub fn partial_outcome(dir: &Path) -> WorldOutcome {
    let rows: Vec<TickRow> = rundir::read_rows(&dir.join(rundir::TICKS_CSV)).unwrap_or_default();
    let mut o = WorldOutcome {
        end: EndReason::WorldDied,
        ..WorldOutcome::default()
    };
    let mut sep = f64::INFINITY;
    for r in &rows {
        o.ticks = r.tick;
        o.sim_time_s = r.sim_time_s;
        o.burning_cells_final = r.burning_cells;
        o.affected_cells = r.affected_cells;
        o.deadline_misses += r.deadline_misses;
        if let Some(d) = r.separation_min_m {
            sep = sep.min(d);
        }
        if r.fire_at_edge && o.edge_reached_s.is_none() {
            o.edge_reached_s = Some(r.sim_time_s);
        }
    }
    o.separation_min_m = Some(sep).filter(|s| s.is_finite());
    o
}
