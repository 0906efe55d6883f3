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
use firefleet_common::agent_to_world::{SUP_AGENT_DOWN, SUP_RESUME, SUP_STOP, SupervisorToWorld};
use firefleet_common::ipc::{self as ffipc, RunLock};
use firefleet_common::{MAX_AGENTS, Scenario};
use firefleet_world::record::{WORLD_JSON, WorldOutcome};

use crate::faults::{Action, Fault, FaultPlan, RestartPolicy, Target, pause_times};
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
    /// Faults to inject and the restart policy.
    pub faults: FaultPlan,
    /// Moved to the world's tick each sim second (from its status lines), if given.
    pub progress: Option<indicatif::ProgressBar>,
    /// (bench) The world broadcasts this many synthetic burning cells instead of its fire.
    pub synthetic_cells: Option<usize>,
}

/// What the supervisor measured.
#[derive(Clone, Debug, Default)]
pub struct IpcResult {
    pub outcome: Option<WorldOutcome>,
    pub processes: Processes,
    pub end_reason: String,
    pub run_id: String,
    pub shm_left: Vec<String>,
    pub faults: Vec<FaultRecord>,
}

/// One injected fault and what the supervisor saw of it (`summary.json` `faults`).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct FaultRecord {
    pub action: &'static str,
    pub target: String,
    pub pid: Option<i32>,
    pub at_s: f64,
    /// Sim time the fault actually landed (the world paused before this tick's broadcast).
    pub injected_sim_s: f64,
    pub detected: bool,
    /// Injection → the supervisor knew (reaped for kill/term, a missed deadline for hang).
    pub detect_ms: Option<f64>,
    /// How it was detected: "reaped" or "missed-deadline".
    pub detected_by: Option<&'static str>,
    pub restarted: bool,
    /// Restart (hang: SIGCONT) → the agent's first accepted command.
    pub rejoin_ms: Option<f64>,
    #[serde(skip)]
    injected_at: Option<Instant>,
    #[serde(skip)]
    restart_at: Option<Instant>,
    #[serde(skip)]
    agent: Option<usize>,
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
    let set = crate::signals::block_stop_signals();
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
                // Cannot happen while the count is right; resynchronise and wait for a spawn.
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
    /// Restarts so far per agent id (its next incarnation) and their wall times.
    incarnation: Vec<u32>,
    restart_times: Vec<Vec<Instant>>,
    /// Pending restarts: (due, agent id).
    restarts_due: Vec<(Instant, usize)>,
    schedule: Vec<Fault>,
    next_fault: usize,
    /// Hangs waiting for their SIGCONT: (resume sim time, fault index).
    hangs: Vec<(f64, usize)>,
    records: Vec<FaultRecord>,
    /// While the world is paused for a fault: the pids whose exit we wait for, and how long.
    awaiting_exit: Vec<i32>,
    resume_by: Option<Instant>,
    sim_s: f64,
    finishing: bool,
    events: crate::events::EventLog,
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
                if let Some(c) = self.opts.synthetic_cells {
                    cmd.arg("--synthetic-cells").arg(c.to_string());
                }
                let pauses = pause_times(&self.schedule);
                if !pauses.is_empty() {
                    let list: Vec<String> = pauses.iter().map(|t| t.to_string()).collect();
                    cmd.arg("--pause-at-s").arg(list.join(","));
                }
            }
            Role::Agent(id) => {
                cmd.arg("agent")
                    .arg("--run-id")
                    .arg(&self.run_id)
                    .arg("--id")
                    .arg(id.to_string())
                    .arg("--incarnation")
                    .arg(self.incarnation[id].to_string())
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
        let child =
            spawn_child(cmd, role == Role::World).with_context(|| format!("spawning {role:?}"))?;
        // Counted only once the child exists, so the reaper's waitpid never sees "no children"
        // while one is about to be born (it would lose count and leave a zombie unreaped).
        self.count.add();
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
        let (r, id) = role_fields(role);
        let inc = if let Role::Agent(i) = role {
            self.incarnation[i]
        } else {
            0
        };
        self.events.log(
            self.sim_s,
            "spawn",
            serde_json::json!({"role": r, "id": id, "pid": pid, "incarnation": inc}),
        );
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
        let (r, id) = role_fields(role);
        self.events.log(
            self.sim_s,
            "exit",
            serde_json::json!({"role": r, "id": id, "pid": pid, "how": kind.to_string()}),
        );
        // A kill/term fault on this pid is detected now.
        let now = Instant::now();
        for (i, f) in self.records.iter_mut().enumerate() {
            if f.pid == Some(pid) && !f.detected && f.action != "hang" && !self.finishing {
                f.detected = true;
                f.detected_by = Some("reaped");
                f.detect_ms = f.injected_at.map(|t| ms(now - t));
                self.events.log(
                    self.sim_s,
                    "detected",
                    serde_json::json!({"fault": i, "by": "reaped", "detect_ms": f.detect_ms}),
                );
            }
        }
        self.awaiting_exit.retain(|p| *p != pid);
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
    let schedule = opts
        .faults
        .schedule(sc.agents, sc.seed)
        .map_err(|e| anyhow::anyhow!("fault plan: {e}"))?;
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
        incarnation: vec![0; sc.agents],
        restart_times: vec![Vec::new(); sc.agents],
        restarts_due: Vec::new(),
        schedule,
        next_fault: 0,
        hangs: Vec::new(),
        records: Vec::new(),
        awaiting_exit: Vec::new(),
        resume_by: None,
        sim_s: 0.0,
        finishing: false,
        events: crate::events::EventLog::create(&dir.join("events.jsonl"))?,
    };
    let result = supervise(&mut sup, &rx, sc);
    // Whatever happened: no child outlives the run, nothing of it stays on disk.
    sup.finishing = true;
    sup.end_all(&rx);
    drop(lock);
    ffipc::remove_run(&run_id);
    let shm_left = ffipc::shm_files(&run_id);
    let (end_reason, completed_world) = result?;
    let outcome = if completed_world {
        WorldOutcome::read(&dir.join(WORLD_JSON)).ok()
    } else {
        // The world died: what it measured up to its last flushed tick is in ticks.csv.
        partial_outcome(&dir)
    };
    sup.events.log(
        sup.sim_s,
        "run-end",
        serde_json::json!({"reason": end_reason, "shm_left": shm_left.len()}),
    );
    Ok(IpcResult {
        outcome,
        processes: sup.processes,
        end_reason,
        run_id,
        shm_left,
        faults: sup.records,
    })
}

/// Rebuilds what a dead world measured from its `ticks.csv` (flushed every sim second and
/// before every fault): ticks, time, fire state, separation, deadline misses. The trajectory
/// hash cannot be rebuilt and stays empty; `completed` is false.
pub fn partial_outcome(dir: &Path) -> Option<WorldOutcome> {
    let text = std::fs::read_to_string(dir.join(firefleet_world::record::TICKS_CSV)).ok()?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next()?.split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let (ct, cs, cb, ca, csep, cm) = (
        col("tick")?,
        col("sim_time_s")?,
        col("burning_cells")?,
        col("affected_cells")?,
        col("separation_min_m")?,
        col("deadline_misses")?,
    );
    let mut o = WorldOutcome::default();
    let mut sep = f64::INFINITY;
    let mut any = false;
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != header.len() {
            break; // a row cut short by the kill
        }
        any = true;
        o.ticks = f[ct].parse().unwrap_or(o.ticks);
        o.sim_time_s = f[cs].parse().unwrap_or(o.sim_time_s);
        o.burning_cells_final = f[cb].parse().unwrap_or(o.burning_cells_final);
        o.affected_cells = f[ca].parse().unwrap_or(o.affected_cells);
        o.deadline_misses += f[cm].parse::<u64>().unwrap_or(0);
        if let Ok(d) = f[csep].parse::<f64>() {
            sep = sep.min(d);
        }
    }
    o.separation_min_m = Some(sep).filter(|s| s.is_finite());
    any.then_some(o)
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
    sup.events
        .log(0.0, "started", serde_json::json!({"agents": sc.agents}));
    // 3. The run: block on the next event, or the next timer (restart due, pause overdue).
    let mut stopping = false;
    loop {
        let next_timer = sup
            .restarts_due
            .iter()
            .map(|(t, _)| *t)
            .chain(sup.resume_by)
            .min();
        let ev = match next_timer {
            Some(t) => match rx.recv_timeout(t.saturating_duration_since(Instant::now())) {
                Ok(ev) => Some(ev),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => bail!("supervisor event channel closed"),
            },
            None => Some(rx.recv().context("supervisor event channel closed")?),
        };
        match ev {
            None => {}
            Some(Event::World(line)) => {
                if line == "ending" {
                    sup.finishing = true;
                }
                if line.starts_with("done") {
                    sup.finishing = true;
                    return finish_world(sup, rx, line.contains("completed"));
                }
                handle_world_line(sup, &link, &line);
            }
            Some(Event::WorldEof) => {}
            Some(Event::Exit { pid, kind }) => match sup.reaped(pid, kind) {
                Some(Role::World) => {
                    eprintln!("firefleet: the world process died ({kind}); stopping the agents");
                    sup.finishing = true;
                    sup.events.log(
                        sup.sim_s,
                        "world-died",
                        serde_json::json!({"how": kind.to_string()}),
                    );
                    return Ok(("world-died".into(), false));
                }
                Some(Role::Agent(id)) => agent_down(sup, &link, id, kind),
                None => {}
            },
            Some(Event::Signal(sig)) => {
                if stopping {
                    // Second Ctrl-C: stop at once.
                    return Ok(("interrupted".into(), false));
                }
                eprintln!(
                    "firefleet: {} received, stopping the run",
                    crate::spawn::signal_name(sig)
                );
                sup.events.log(
                    sup.sim_s,
                    "stop-requested",
                    serde_json::json!({"signal": crate::spawn::signal_name(sig)}),
                );
                stopping = true;
                link.send(SUP_STOP, 0, 0);
            }
        }
        // Timers and the end of a pause.
        let now = Instant::now();
        let due: Vec<usize> = sup
            .restarts_due
            .iter()
            .filter(|(t, _)| *t <= now)
            .map(|(_, id)| *id)
            .collect();
        sup.restarts_due.retain(|(t, _)| *t > now);
        for id in due {
            restart(sup, id)?;
        }
        if let Some(by) = sup.resume_by
            && (sup.awaiting_exit.is_empty() || now >= by)
        {
            sup.resume_by = None;
            sup.awaiting_exit.clear();
            link.send(SUP_RESUME, 0, 0);
        }
    }
}

fn role_fields(role: Role) -> (&'static str, Option<usize>) {
    match role {
        Role::World => ("world", None),
        Role::Agent(id) => ("agent", Some(id)),
    }
}

fn ms(d: Duration) -> f64 {
    (d.as_secs_f64() * 1e6).round() / 1e3
}

fn handle_world_line(sup: &mut Supervisor, link: &WorldLink, line: &str) {
    let f: Vec<&str> = line.split_whitespace().collect();
    match f.as_slice() {
        ["t", tick, sim] => {
            sup.sim_s = sim.parse().unwrap_or(sup.sim_s);
            if let (Some(bar), Ok(k)) = (&sup.opts.progress, tick.parse::<u64>()) {
                bar.set_position(k);
            }
        }
        ["at", _tick, sim] => {
            sup.sim_s = sim.parse().unwrap_or(sup.sim_s);
            inject_due(sup);
            // Resume once every killed/terminated target was reaped (bounded wait).
            sup.resume_by = Some(Instant::now() + Duration::from_secs(1));
            if sup.awaiting_exit.is_empty() {
                sup.resume_by = None;
                link.send(SUP_RESUME, 0, 0);
            }
        }
        ["miss", id, tick, sim] => {
            sup.sim_s = sim.parse().unwrap_or(sup.sim_s);
            let id: usize = id.parse().unwrap_or(usize::MAX);
            sup.events.log(
                sup.sim_s,
                "deadline-miss",
                serde_json::json!({"id": id, "tick": tick.parse::<u64>().ok()}),
            );
            let now = Instant::now();
            for (i, r) in sup.records.iter_mut().enumerate() {
                if r.agent == Some(id) && r.action == "hang" && !r.detected {
                    r.detected = true;
                    r.detected_by = Some("missed-deadline");
                    r.detect_ms = r.injected_at.map(|t| ms(now - t));
                    sup.events.log(sup.sim_s, "detected", serde_json::json!({"fault": i, "by": "missed-deadline", "detect_ms": r.detect_ms}));
                }
            }
        }
        ["rejoin", id, tick, inc] => {
            let id: usize = id.parse().unwrap_or(usize::MAX);
            let now = Instant::now();
            let mut rejoin_ms = None;
            for r in sup.records.iter_mut() {
                if r.agent == Some(id)
                    && r.rejoin_ms.is_none()
                    && let Some(t) = r.restart_at
                {
                    r.rejoin_ms = Some(ms(now - t));
                    rejoin_ms = r.rejoin_ms;
                }
            }
            sup.events.log(
                sup.sim_s,
                "rejoin",
                serde_json::json!({"id": id, "tick": tick.parse::<u64>().ok(), "incarnation": inc.parse::<u32>().ok(), "rejoin_ms": rejoin_ms}),
            );
        }
        _ => {}
    }
}

/// Injects every scheduled fault whose time has come, and ends hangs that are over.
fn inject_due(sup: &mut Supervisor) {
    let sim = sup.sim_s + 1e-9;
    // Hangs that are over: SIGCONT (the rejoin is timed from here).
    let over: Vec<usize> = sup
        .hangs
        .iter()
        .filter(|(t, _)| *t <= sim)
        .map(|(_, i)| *i)
        .collect();
    sup.hangs.retain(|(t, _)| *t > sim);
    for i in over {
        if let Some(pid) = sup.records[i].pid {
            signal(pid, libc::SIGCONT);
            sup.records[i].restart_at = Some(Instant::now());
            sup.events.log(
                sup.sim_s,
                "fault-end",
                serde_json::json!({"fault": i, "action": "hang", "pid": pid, "signal": "SIGCONT"}),
            );
        }
    }
    while sup.next_fault < sup.schedule.len() && sup.schedule[sup.next_fault].at_s <= sim {
        let f = sup.schedule[sup.next_fault].clone();
        sup.next_fault += 1;
        let pid = match f.target {
            Target::World => sup.world_pid,
            Target::Agent(id) => sup.agent_pids[id],
        };
        let idx = sup.records.len();
        sup.records.push(FaultRecord {
            action: f.action.as_str(),
            target: f.target.to_string(),
            pid,
            at_s: f.at_s,
            injected_sim_s: sup.sim_s,
            injected_at: Some(Instant::now()),
            agent: if let Target::Agent(id) = f.target {
                Some(id)
            } else {
                None
            },
            ..FaultRecord::default()
        });
        let Some(pid) = pid else {
            sup.events.log(sup.sim_s, "fault-skipped", serde_json::json!({"fault": idx, "target": f.target.to_string(), "why": "no live process"}));
            continue;
        };
        let sig = match f.action {
            Action::Kill => libc::SIGKILL,
            Action::Term => libc::SIGTERM,
            Action::Hang => libc::SIGSTOP,
        };
        signal(pid, sig);
        sup.events.log(
            sup.sim_s,
            "fault",
            serde_json::json!({"fault": idx, "action": f.action.as_str(), "target": f.target.to_string(), "pid": pid, "signal": crate::spawn::signal_name(sig)}),
        );
        match f.action {
            Action::Kill | Action::Term => sup.awaiting_exit.push(pid),
            Action::Hang => sup.hangs.push((f.resume_at_s.unwrap_or(f.at_s), idx)),
        }
    }
}

fn agent_down(sup: &mut Supervisor, link: &WorldLink, id: usize, kind: ExitKind) {
    // Remove its stale iceoryx2 resources at once (so a restart can reconnect) and tell the
    // world to stop waiting for it.
    if sup.finishing {
        return; // the run is ending: agents exit because the world said so
    }
    // A clean exit removed its own node; only a dead one leaves resources to clean (the
    // scan lists every node of the run, so it is not done for every clean exit).
    if !kind.is_clean() {
        let dead = ffipc::remove_dead_nodes(&link.cfg);
        tracing::info!(id, %kind, ?dead, "removed stale resources");
    }
    link.send(SUP_AGENT_DOWN, id, sup.incarnation[id]);
    let plan = &sup.opts.faults;
    let wanted = match plan.restart {
        RestartPolicy::Never => false,
        RestartPolicy::OnFailure => !kind.is_clean(),
        RestartPolicy::Always => true,
    };
    if !wanted {
        return;
    }
    // Intensity: at most max_restarts within restart_window_s per agent (OTP), then it stays down.
    let now = Instant::now();
    let window = Duration::from_secs_f64(plan.restart_window_s);
    sup.restart_times[id].retain(|t| now.duration_since(*t) < window);
    if sup.restart_times[id].len() as u32 >= plan.max_restarts {
        eprintln!(
            "firefleet: agent {id} restarted {} times within {:?}; leaving it down",
            plan.max_restarts, window
        );
        sup.events.log(sup.sim_s, "restart-limit", serde_json::json!({"id": id, "max_restarts": plan.max_restarts, "window_s": plan.restart_window_s}));
        return;
    }
    sup.restart_times[id].push(now);
    sup.restarts_due
        .push((now + Duration::from_millis(plan.restart_delay_ms), id));
}

fn restart(sup: &mut Supervisor, id: usize) -> anyhow::Result<()> {
    if sup.finishing || sup.agent_pids[id].is_some() {
        return Ok(());
    }
    sup.incarnation[id] += 1;
    let pid = sup.spawn(Role::Agent(id))?;
    sup.processes.restarted += 1;
    let now = Instant::now();
    // The most recent detected kill/term fault on this agent is the one this restart answers.
    if let Some(r) = sup
        .records
        .iter_mut()
        .rev()
        .find(|r| r.agent == Some(id) && r.action != "hang" && r.detected)
        && !r.restarted
    {
        r.restarted = true;
        r.restart_at = Some(now);
    }
    sup.events.log(
        sup.sim_s,
        "restart",
        serde_json::json!({"id": id, "pid": pid, "incarnation": sup.incarnation[id]}),
    );
    Ok(())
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
