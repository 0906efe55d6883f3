//! The supervisor of an ipc run: spawns the world and N agents, watches them, reaps them,
//! and leaves nothing behind.
//!
//! It stays off the per-tick data path: world and agents talk directly. The supervisor
//! learns what happens from three event sources, each turned into a message on one channel
//! its main loop blocks on (no polling): a reaper thread blocked in `waitpid(-1)` (prompt
//! reaping is what lets iceoryx2 see a dead node as dead), a thread reading the world's status
//! lines, and a thread blocked in `sigwait` for SIGINT/SIGTERM. It tells the world about dead
//! agents and stop requests over iceoryx2 (a message plus a wake-up on the world's listener).

use std::collections::HashMap;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use iceoryx2::prelude::*;

use firefleet_agent::process::Fixture;
use firefleet_common::agent_to_world::{SUP_AGENT_DOWN, SUP_STOP, SupervisorToWorld};
use firefleet_common::ipc::{self as ffipc, RunLock};
use firefleet_common::{MAX_AGENTS, Scenario};
use firefleet_world::record::{WORLD_JSON, WorldOutcome};

use crate::spawn::{ExitKind, signal, spawn_child};
use crate::summary::Processes;

/// Options of an ipc run beyond the scenario.
#[derive(Clone, Debug)]
pub struct IpcOptions {
    /// The firefleet executable to start children from (normally the running one).
    pub exe: PathBuf,
    pub tick_deadline_ms: u64,
    pub realtime_factor: Option<f64>,
    /// Test fixtures: agent id → misbehaviour.
    pub fixtures: Vec<(usize, Fixture)>,
}

/// What the supervisor measured.
#[derive(Clone, Debug, Default)]
pub struct IpcResult {
    pub outcome: Option<WorldOutcome>,
    pub processes: Processes,
    pub end_reason: String,
    pub run_id: String,
    pub shm_left: Vec<String>,
}

/// How long the world may take to create its services, and the agents to say hello.
pub const STARTUP_TIMEOUT: Duration = Duration::from_secs(60);
/// Grace for children to exit after the run ended, before SIGKILL.
pub const EXIT_GRACE: Duration = Duration::from_secs(3);

enum Event {
    World(String),
    WorldEof,
    Exit { pid: i32, kind: ExitKind },
    Signal(i32),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
    World,
    Agent(usize),
}

/// Counts live children for the reaper, so it blocks instead of spinning on ECHILD.
#[derive(Default)]
struct ChildCount {
    n: Mutex<usize>,
    cv: Condvar,
}

impl ChildCount {
    fn add(&self) {
        *self.n.lock().unwrap() += 1;
        self.cv.notify_all();
    }
    fn sub(&self) {
        let mut n = self.n.lock().unwrap();
        *n = n.saturating_sub(1);
    }
}

/// Blocks SIGINT and SIGTERM in this thread (and the threads it starts) and receives them in
/// a thread of their own. Call before starting any other thread.
fn start_signal_thread(tx: Sender<Event>) {
    // SAFETY: plain signal-mask calls on a zeroed sigset.
    let set = unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGINT);
        libc::sigaddset(&mut set, libc::SIGTERM);
        libc::pthread_sigmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
        set
    };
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

fn start_reaper(tx: Sender<Event>, count: Arc<ChildCount>) {
    std::thread::spawn(move || {
        loop {
            {
                let mut n = count.n.lock().unwrap();
                while *n == 0 {
                    n = count.cv.wait(n).unwrap();
                }
            }
            let mut status: libc::c_int = 0;
            // SAFETY: waitpid with a valid status pointer.
            let pid = unsafe { libc::waitpid(-1, &mut status, 0) };
            if pid > 0 {
                count.sub();
                if tx
                    .send(Event::Exit {
                        pid,
                        kind: ExitKind::from_wait_status(status),
                    })
                    .is_err()
                {
                    return;
                }
            } else if std::io::Error::last_os_error().raw_os_error() == Some(libc::ECHILD) {
                // A spawn was counted but has not happened (or failed): wait for the next.
                let mut n = count.n.lock().unwrap();
                *n = 0;
            }
        }
    });
}

/// Checks the file-descriptor limit against what N agents need, raising the soft limit to
/// the hard one when that is enough. The world holds ~5 fds per agent plus ~30 (measured:
/// 527 at N = 100, 1307 at N = 256).
pub fn ensure_fd_limit(agents: usize) -> anyhow::Result<()> {
    let need = (40 + 8 * agents) as libc::rlim_t;
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: valid pointer to an rlimit.
    if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut lim) } != 0 || lim.rlim_cur >= need {
        return Ok(());
    }
    if lim.rlim_max >= need {
        let raised = libc::rlimit {
            rlim_cur: need.max(lim.rlim_cur),
            rlim_max: lim.rlim_max,
        };
        // SAFETY: valid pointer to an rlimit.
        if unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &raised) } == 0 {
            return Ok(());
        }
    }
    bail!(
        "the open-file limit is {} (hard {}), but {agents} agents need about {need} file descriptors \
         in the world process; raise it with `ulimit -n {need}`",
        lim.rlim_cur,
        lim.rlim_max
    )
}

struct Supervisor {
    run_id: String,
    scenario: PathBuf,
    out_dir: PathBuf,
    opts: IpcOptions,
    tx: Sender<Event>,
    count: Arc<ChildCount>,
    children: HashMap<i32, Role>,
    agent_pids: Vec<Option<i32>>,
    world_pid: Option<i32>,
    processes: Processes,
}

impl Supervisor {
    fn spawn(&mut self, role: Role) -> anyhow::Result<i32> {
        let mut cmd = Command::new(&self.opts.exe);
        let parent = std::process::id().to_string();
        match role {
            Role::World => {
                cmd.arg("world")
                    .arg("--run-id")
                    .arg(&self.run_id)
                    .arg("--scenario")
                    .arg(&self.scenario)
                    .arg("--out")
                    .arg(&self.out_dir)
                    .arg("--tick-deadline-ms")
                    .arg(self.opts.tick_deadline_ms.to_string())
                    .arg("--startup-timeout-s")
                    .arg(STARTUP_TIMEOUT.as_secs().to_string());
                if let Some(f) = self.opts.realtime_factor {
                    cmd.arg("--realtime-factor").arg(f.to_string());
                }
            }
            Role::Agent(id) => {
                cmd.arg("agent")
                    .arg("--run-id")
                    .arg(&self.run_id)
                    .arg("--id")
                    .arg(id.to_string())
                    .arg("--incarnation")
                    .arg("0")
                    .arg("--scenario")
                    .arg(&self.scenario)
                    .arg("--parent-pid")
                    .arg(&parent);
                if let Some((_, f)) = self.opts.fixtures.iter().find(|(i, _)| *i == id) {
                    use clap::ValueEnum;
                    let name = f
                        .to_possible_value()
                        .map(|v| v.get_name().to_string())
                        .unwrap_or_default();
                    cmd.arg("--fixture").arg(name);
                }
            }
        }
        self.count.add();
        let child = match spawn_child(cmd, role == Role::World) {
            Ok(c) => c,
            Err(e) => {
                self.count.sub();
                return Err(e).with_context(|| format!("spawning {role:?}"));
            }
        };
        let pid = child.id() as i32;
        if let Some(out) = child.stdout {
            let tx = self.tx.clone();
            std::thread::spawn(move || {
                for line in std::io::BufReader::new(out).lines() {
                    match line {
                        Ok(l) => {
                            if tx.send(Event::World(l)).is_err() {
                                return;
                            }
                        }
                        Err(_) => break,
                    }
                }
                let _ = tx.send(Event::WorldEof);
            });
        }
        self.processes.spawned += 1;
        self.children.insert(pid, role);
        match role {
            Role::World => self.world_pid = Some(pid),
            Role::Agent(id) => self.agent_pids[id] = Some(pid),
        }
        tracing::info!(?role, pid, "spawned");
        Ok(pid)
    }

    /// Books a reaped child; returns its role.
    fn reaped(&mut self, pid: i32, kind: ExitKind) -> Option<Role> {
        let role = self.children.remove(&pid)?;
        match kind {
            ExitKind::Code(0) => self.processes.exited_clean += 1,
            ExitKind::Signal(_) => self.processes.killed += 1,
            ExitKind::Code(_) => {}
        }
        match role {
            Role::World => self.world_pid = None,
            Role::Agent(id) => {
                if self.agent_pids[id] == Some(pid) {
                    self.agent_pids[id] = None;
                }
            }
        }
        tracing::info!(?role, pid, %kind, "reaped");
        Some(role)
    }

    /// Ends every child still running: SIGTERM, then SIGKILL after the grace, reaping all.
    fn end_all(&mut self, rx: &Receiver<Event>) {
        for pid in self.children.keys() {
            signal(*pid, libc::SIGTERM);
        }
        let until = Instant::now() + EXIT_GRACE;
        self.drain_exits(rx, until);
        for pid in self.children.keys() {
            signal(*pid, libc::SIGKILL);
        }
        self.drain_exits(rx, Instant::now() + EXIT_GRACE);
    }

    fn drain_exits(&mut self, rx: &Receiver<Event>, until: Instant) {
        while !self.children.is_empty() {
            let Some(left) = until.checked_duration_since(Instant::now()) else {
                return;
            };
            match rx.recv_timeout(left) {
                Ok(Event::Exit { pid, kind }) => {
                    self.reaped(pid, kind);
                }
                Ok(_) => {}
                Err(_) => return,
            }
        }
    }
}

/// The supervisor's channel to the world: a control message plus a wake-up.
struct WorldLink {
    _node: Node<ipc::Service>,
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, SupervisorToWorld, ()>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    cfg: iceoryx2::config::Config,
}

impl WorldLink {
    fn open(run_id: &str) -> anyhow::Result<Self> {
        let cfg = ffipc::config(run_id, false)?;
        let e = |what: &'static str| {
            move |err: &dyn std::fmt::Debug| anyhow::anyhow!("{what}: {err:?}")
        };
        let node = NodeBuilder::new()
            .name(&NodeName::new(ffipc::supervisor_node_name()).map_err(|x| e("node name")(&x))?)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|x| e("supervisor node")(&x))?;
        let svc = node
            .service_builder(&ServiceName::new(ffipc::SVC_SUPERVISOR).map_err(|x| e("name")(&x))?)
            .publish_subscribe::<SupervisorToWorld>()
            .open()
            .map_err(|x| e("open supervisor service")(&x))?;
        let publisher = svc
            .publisher_builder()
            .create()
            .map_err(|x| e("publisher")(&x))?;
        let ev = node
            .service_builder(
                &ServiceName::new(ffipc::SVC_COMMAND_EVENT).map_err(|x| e("name")(&x))?,
            )
            .event()
            .open()
            .map_err(|x| e("open command event")(&x))?;
        let notifier = ev
            .notifier_builder()
            .create()
            .map_err(|x| e("notifier")(&x))?;
        Ok(WorldLink {
            _node: node,
            publisher,
            notifier,
            cfg,
        })
    }

    fn send(&self, kind: u32, agent_id: usize, incarnation: u32) {
        let m = SupervisorToWorld {
            kind,
            agent_id: agent_id as u32,
            incarnation,
            _pad: 0,
        };
        if self.publisher.send_copy(m).is_err() || self.notifier.notify().is_err() {
            tracing::warn!(kind, agent_id, "could not reach the world");
        }
    }
}

/// Runs the scenario as processes. `dir` must hold `scenario.toml`.
pub fn run(sc: &Scenario, dir: &Path, opts: &IpcOptions) -> anyhow::Result<IpcResult> {
    if sc.agents > MAX_AGENTS {
        bail!(
            "{} agents requested; the services are sized for at most {MAX_AGENTS}",
            sc.agents
        );
    }
    ensure_fd_limit(sc.agents)?;
    let swept = ffipc::sweep_dead_runs();
    if !swept.is_empty() {
        tracing::info!(?swept, "removed leftovers of dead runs");
    }
    let run_id = ffipc::new_run_id();
    let lock = RunLock::acquire(&run_id).context("taking the run lock")?;
    let dir = std::fs::canonicalize(dir)?;
    let (tx, rx) = mpsc::channel();
    start_signal_thread(tx.clone());
    let count = Arc::new(ChildCount::default());
    start_reaper(tx.clone(), count.clone());
    let mut sup = Supervisor {
        run_id: run_id.clone(),
        scenario: dir.join("scenario.toml"),
        out_dir: dir.clone(),
        opts: opts.clone(),
        tx,
        count,
        children: HashMap::new(),
        agent_pids: vec![None; sc.agents],
        world_pid: None,
        processes: Processes::default(),
    };
    let result = supervise(&mut sup, &rx, sc);
    // Whatever happened: no child outlives the run, nothing of it stays on disk.
    sup.end_all(&rx);
    drop(lock);
    ffipc::remove_run(&run_id);
    let shm_left = ffipc::shm_files(&run_id);
    let (end_reason, completed_world) = result?;
    let outcome = if completed_world {
        WorldOutcome::read(&dir.join(WORLD_JSON)).ok()
    } else {
        None
    };
    Ok(IpcResult {
        outcome,
        processes: sup.processes,
        end_reason,
        run_id,
        shm_left,
    })
}

/// The main loop. Returns (end reason, whether the world wrote its outcome).
fn supervise(
    sup: &mut Supervisor,
    rx: &Receiver<Event>,
    sc: &Scenario,
) -> anyhow::Result<(String, bool)> {
    sup.spawn(Role::World)?;
    // 1. The world creates the services.
    wait_for_line(sup, rx, "ready", STARTUP_TIMEOUT)?;
    let link = WorldLink::open(&sup.run_id)?;
    // 2. The agents connect and say hello; the world starts once all did.
    for id in 0..sc.agents {
        sup.spawn(Role::Agent(id))?;
    }
    wait_for_line_with(
        sup,
        rx,
        "started",
        STARTUP_TIMEOUT + Duration::from_secs(5),
        Some(&link),
    )?;
    // 3. The run.
    let mut stopping = false;
    loop {
        let ev = match rx.recv() {
            Ok(ev) => ev,
            Err(_) => bail!("supervisor event channel closed"),
        };
        match ev {
            Event::World(line) => {
                if line.starts_with("done") {
                    return finish_world(sup, rx, line.contains("completed"));
                }
                handle_world_line(&line);
            }
            Event::WorldEof => {}
            Event::Exit { pid, kind } => match sup.reaped(pid, kind) {
                Some(Role::World) => {
                    eprintln!("firefleet: the world process died ({kind}); stopping the agents");
                    return Ok(("world-died".into(), false));
                }
                Some(Role::Agent(id)) => {
                    agent_down(sup, &link, id, kind);
                }
                None => {}
            },
            Event::Signal(sig) => {
                if stopping {
                    // Second Ctrl-C: stop at once.
                    return Ok(("interrupted".into(), false));
                }
                eprintln!(
                    "firefleet: {} received, stopping the run",
                    crate::spawn::signal_name(sig)
                );
                stopping = true;
                link.send(SUP_STOP, 0, 0);
            }
        }
    }
}

fn handle_world_line(line: &str) {
    let mut it = line.split_whitespace();
    match it.next() {
        Some("miss") => tracing::info!(line, "agent missed its deadline"),
        Some("rejoin") => tracing::info!(line, "agent rejoined"),
        _ => {}
    }
}

fn agent_down(_sup: &mut Supervisor, link: &WorldLink, id: usize, kind: ExitKind) {
    // Remove its stale iceoryx2 resources at once (so a restart can reconnect) and tell the
    // world to stop waiting for it.
    let dead = ffipc::remove_dead_nodes(&link.cfg);
    tracing::info!(id, %kind, ?dead, "agent down");
    link.send(SUP_AGENT_DOWN, id, 0);
}

/// The world said "done": wait for it and the agents to exit on their own.
fn finish_world(
    sup: &mut Supervisor,
    rx: &Receiver<Event>,
    completed: bool,
) -> anyhow::Result<(String, bool)> {
    sup.drain_exits(rx, Instant::now() + EXIT_GRACE);
    Ok((
        if completed {
            "completed".into()
        } else {
            "interrupted".into()
        },
        true,
    ))
}

fn wait_for_line(
    sup: &mut Supervisor,
    rx: &Receiver<Event>,
    want: &str,
    timeout: Duration,
) -> anyhow::Result<()> {
    wait_for_line_with(sup, rx, want, timeout, None)
}

fn wait_for_line_with(
    sup: &mut Supervisor,
    rx: &Receiver<Event>,
    want: &str,
    timeout: Duration,
    link: Option<&WorldLink>,
) -> anyhow::Result<()> {
    let until = Instant::now() + timeout;
    loop {
        let left = until.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(Event::World(l)) if l == want => return Ok(()),
            Ok(Event::World(_)) | Ok(Event::WorldEof) => {}
            Ok(Event::Exit { pid, kind }) => match sup.reaped(pid, kind) {
                Some(Role::World) => bail!(
                    "the world process exited during start-up ({kind}); see its message above"
                ),
                Some(Role::Agent(id)) => {
                    eprintln!("firefleet: agent {id} exited during start-up ({kind})");
                    if let Some(link) = link {
                        agent_down(sup, link, id, kind);
                    }
                }
                None => {}
            },
            Ok(Event::Signal(_)) => bail!("interrupted during start-up"),
            Err(RecvTimeoutError::Timeout) => {
                bail!("start-up timed out waiting for the world's `{want}`")
            }
            Err(RecvTimeoutError::Disconnected) => bail!("supervisor event channel closed"),
        }
    }
}
