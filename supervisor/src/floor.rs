//! The floor: the least a lockstep tick can cost on this machine with iceoryx2.
//!
//! A minimal program with firefleet's process topology and wake mechanism, and nothing else:
//! one world-like process publishes a 16-byte sample and notifies an event; N agent-like
//! processes wake in a WaitSet, answer with a 16-byte sample and a notification; the world
//! waits in a WaitSet until all N answered. No physics, no control law, no 14 KB header, no
//! bookkeeping. `firefleet bench` runs it beside the real swarm (same N, same tick count, same
//! services' sizing, same iceoryx2 configuration) so the comparison is made on one machine in
//! one state; firefleet's tick minus this floor is firefleet's own overhead.
//!
//! Roles are hidden subcommands of the firefleet binary (`floor-world`, `floor-agent`), started
//! by [`run`] with [`spawn_child`] so that they die with their parent and inherit no fds.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use firefleet_common::ipc::{self as ffipc, RunIpc, RunLock};
use firefleet_world::process::SPARE_PORTS;

use crate::spawn::spawn_child;

/// Services of the floor (inside the run's own prefix and root, like firefleet's).
pub const SVC_TICK: &str = "floor/world_to_agent/tick";
pub const SVC_TICK_EVENT: &str = "floor/world_to_agent/event";
pub const SVC_REPLY: &str = "floor/agent_to_world/reply";
pub const SVC_REPLY_EVENT: &str = "floor/agent_to_world/event";

/// The tick an agent's hello carries.
const HELLO: u64 = u64::MAX;
/// Per-tick wait before the floor world gives up on missing replies (counted as a miss).
pub const TICK_TIMEOUT: Duration = Duration::from_secs(2);
/// How long the floor world waits for every hello.
pub const STARTUP_TIMEOUT: Duration = Duration::from_secs(60);
/// An agent checks that its parent still lives at least this often.
const LIVENESS_PERIOD: Duration = Duration::from_millis(500);

/// World → agents: which tick, or "done".
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, ZeroCopySend)]
pub struct FloorTick {
    pub tick: u64,
    pub done: u64,
}
const _: () = assert!(size_of::<FloorTick>() == 16);

/// Agent → world: "agent `id` answered `tick`".
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, ZeroCopySend)]
pub struct FloorReply {
    pub tick: u64,
    pub id: u64,
}
const _: () = assert!(size_of::<FloorReply>() == 16);

/// `firefleet floor-world` (internal).
#[derive(clap::Args, Debug, Clone)]
pub struct FloorWorldArgs {
    #[arg(long)]
    pub run_id: String,
    #[arg(long)]
    pub agents: usize,
    #[arg(long)]
    pub ticks: u64,
    /// Where the per-tick latencies (ns, one per line) go.
    #[arg(long)]
    pub out: PathBuf,
}

/// `firefleet floor-agent` (internal).
#[derive(clap::Args, Debug, Clone)]
pub struct FloorAgentArgs {
    #[arg(long)]
    pub run_id: String,
    #[arg(long)]
    pub id: usize,
    #[arg(long)]
    pub parent_pid: u32,
}

fn e<E: std::fmt::Debug>(what: &'static str) -> impl Fn(E) -> anyhow::Error {
    move |err| anyhow::anyhow!("{what}: {err:?}")
}

fn svc(name: &str) -> anyhow::Result<ServiceName> {
    ServiceName::new(name).map_err(e("service name"))
}

/// The floor's world role: creates the services (sized like firefleet's), waits for every
/// hello, runs `ticks` lockstep ticks and writes their latencies.
pub fn world_main(a: &FloorWorldArgs) -> anyhow::Result<()> {
    let n = a.agents;
    let cfg = RunIpc::new(&ffipc::run_root_path(), &a.run_id).config(false)?;
    let node = NodeBuilder::new()
        .name(&NodeName::new("floor-world").map_err(e("node name"))?)
        .config(&cfg)
        .create::<ipc::Service>()
        .map_err(e("node"))?;
    let ports = n + SPARE_PORTS;
    let nodes = n + 2 * SPARE_PORTS;
    let tick_svc = node
        .service_builder(&svc(SVC_TICK)?)
        .publish_subscribe::<FloorTick>()
        .max_publishers(1)
        .max_subscribers(ports)
        .max_nodes(nodes)
        .history_size(0)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .enable_safe_overflow(true)
        .create()
        .map_err(e("tick service"))?;
    let tick_pub = tick_svc
        .publisher_builder()
        .create()
        .map_err(e("tick publisher"))?;
    let tick_ev = node
        .service_builder(&svc(SVC_TICK_EVENT)?)
        .event()
        .max_notifiers(1)
        .max_listeners(ports)
        .max_nodes(nodes)
        .create()
        .map_err(e("tick event"))?;
    let tick_notifier = tick_ev
        .notifier_builder()
        .create()
        .map_err(e("tick notifier"))?;
    let reply_svc = node
        .service_builder(&svc(SVC_REPLY)?)
        .publish_subscribe::<FloorReply>()
        .max_publishers(ports)
        .max_subscribers(1)
        .max_nodes(nodes)
        .history_size(0)
        .subscriber_max_buffer_size(4)
        .enable_safe_overflow(true)
        .create()
        .map_err(e("reply service"))?;
    let reply_sub = reply_svc
        .subscriber_builder()
        .create()
        .map_err(e("reply subscriber"))?;
    let reply_ev = node
        .service_builder(&svc(SVC_REPLY_EVENT)?)
        .event()
        .max_notifiers(ports + 1)
        .max_listeners(1)
        .max_nodes(nodes)
        .create()
        .map_err(e("reply event"))?;
    let listener = reply_ev
        .listener_builder()
        .create()
        .map_err(e("reply listener"))?;
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(e("waitset"))?;
    let _guard = waitset
        .attach_notification(&listener)
        .map_err(e("waitset attach"))?;
    println!("ready");
    std::io::stdout().flush()?;

    // Returns false on SIGTERM/SIGINT.
    let wait = |timeout: Duration| -> anyhow::Result<bool> {
        let r = waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            .map_err(e("wait"))?;
        Ok(r != WaitSetRunResult::TerminationRequest)
    };
    let mut hello = vec![false; n];
    let t0 = Instant::now();
    let mut go = true;
    while go && hello.iter().any(|h| !h) {
        let Some(left) = STARTUP_TIMEOUT.checked_sub(t0.elapsed()) else {
            bail!(
                "only {} of {n} floor agents connected",
                hello.iter().filter(|h| **h).count()
            );
        };
        listener.try_wait(|_| {}).map_err(e("listener"))?;
        while let Some(s) = reply_sub.receive().map_err(e("receive"))? {
            if s.payload().tick == HELLO && (s.payload().id as usize) < n {
                hello[s.payload().id as usize] = true;
            }
        }
        if hello.iter().any(|h| !h) {
            go = wait(left.min(Duration::from_millis(100)))?;
        }
    }
    let mut lat_ns = Vec::with_capacity(a.ticks as usize);
    let mut misses = 0u64;
    let mut answered = vec![false; n];
    for k in 0..a.ticks {
        if !go {
            break;
        }
        answered.fill(false);
        let mut left = n;
        let t_pub = Instant::now();
        tick_pub
            .send_copy(FloorTick { tick: k, done: 0 })
            .map_err(e("send"))?;
        tick_notifier.notify().map_err(e("notify"))?;
        let until = t_pub + TICK_TIMEOUT;
        loop {
            // Events first, then samples, and sleep only after a try_wait that found nothing
            // (as the world does: it avoids iceoryx2 0.10's lost wake-up).
            let events = listener.try_wait(|_| {}).map_err(e("listener"))?;
            while let Some(s) = reply_sub.receive().map_err(e("receive"))? {
                let r = *s.payload();
                let id = r.id as usize;
                if r.tick == k && id < n && !answered[id] {
                    answered[id] = true;
                    left -= 1;
                }
            }
            if left == 0 {
                lat_ns.push(t_pub.elapsed().as_nanos() as u64);
                break;
            }
            let Some(rest) = until.checked_duration_since(Instant::now()) else {
                misses += 1;
                break;
            };
            if events > 0 {
                continue;
            }
            if !wait(rest)? {
                go = false;
                break;
            }
        }
    }
    let _ = tick_pub.send_copy(FloorTick {
        tick: a.ticks,
        done: 1,
    });
    let _ = tick_notifier.notify();
    let mut text = format!("# misses {misses}\n");
    for ns in &lat_ns {
        text += &format!("{ns}\n");
    }
    std::fs::write(&a.out, text).with_context(|| format!("writing {}", a.out.display()))?;
    println!("done");
    std::io::stdout().flush()?;
    Ok(())
}

fn parent_alive(parent: u32) -> bool {
    // SAFETY: getppid has no preconditions.
    unsafe { libc::getppid() as u32 == parent }
}

/// The floor's agent role: wake, take the newest tick, answer, sleep again.
pub fn agent_main(a: &FloorAgentArgs) -> anyhow::Result<()> {
    let cfg = RunIpc::new(&ffipc::run_root_path(), &a.run_id).config(true)?;
    let node = NodeBuilder::new()
        .name(&NodeName::new(&format!("floor-agent-{}", a.id)).map_err(e("node name"))?)
        .config(&cfg)
        .create::<ipc::Service>()
        .map_err(e("node"))?;
    let tick_sub = node
        .service_builder(&svc(SVC_TICK)?)
        .publish_subscribe::<FloorTick>()
        .open()
        .map_err(e("open tick"))?
        .subscriber_builder()
        .create()
        .map_err(e("tick subscriber"))?;
    let tick_listener = node
        .service_builder(&svc(SVC_TICK_EVENT)?)
        .event()
        .open()
        .map_err(e("open tick event"))?
        .listener_builder()
        .create()
        .map_err(e("tick listener"))?;
    let reply_pub = node
        .service_builder(&svc(SVC_REPLY)?)
        .publish_subscribe::<FloorReply>()
        .open()
        .map_err(e("open reply"))?
        .publisher_builder()
        .create()
        .map_err(e("reply publisher"))?;
    let reply_notifier = node
        .service_builder(&svc(SVC_REPLY_EVENT)?)
        .event()
        .open()
        .map_err(e("open reply event"))?
        .notifier_builder()
        .create()
        .map_err(e("reply notifier"))?;
    let waitset = WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(e("waitset"))?;
    let _guard = waitset
        .attach_notification(&tick_listener)
        .map_err(e("waitset attach"))?;
    let id = a.id as u64;
    reply_pub
        .send_copy(FloorReply { tick: HELLO, id })
        .map_err(e("hello"))?;
    reply_notifier.notify().map_err(e("notify"))?;
    let mut last = None;
    loop {
        let r = waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, LIVENESS_PERIOD)
            .map_err(e("wait"))?;
        if r == WaitSetRunResult::TerminationRequest || !parent_alive(a.parent_pid) {
            return Ok(());
        }
        let mut latest = None;
        for _ in 0..firefleet_agent::process::MAX_DRAIN_ROUNDS {
            let events = tick_listener.try_wait(|_| {}).map_err(e("listener"))?;
            while let Some(s) = tick_sub.receive().map_err(e("receive"))? {
                latest = Some(*s.payload());
            }
            if events == 0 {
                break;
            }
        }
        let Some(t) = latest else { continue };
        if t.done != 0 {
            return Ok(());
        }
        if last == Some(t.tick) {
            continue;
        }
        last = Some(t.tick);
        reply_pub
            .send_copy(FloorReply { tick: t.tick, id })
            .map_err(e("send"))?;
        reply_notifier.notify().map_err(e("notify"))?;
    }
}

/// What one floor run measured.
#[derive(Debug)]
pub struct FloorResult {
    /// Tick latencies in µs (1 µs .. 100 s, 3 significant digits).
    pub hist: Histogram<u64>,
    /// Ticks whose replies did not all arrive within [`TICK_TIMEOUT`].
    pub misses: u64,
}

/// The pids of the children of the floor run in progress, for a signal thread to stop them.
pub type LivePids = std::sync::Arc<std::sync::Mutex<Vec<i32>>>;

/// Runs the floor with `agents` agents for `ticks` ticks: spawns the world and the agents
/// from `exe`, reaps them, removes every file of the run. `scratch` is a directory for the
/// world's result file.
pub fn run(
    exe: &Path,
    agents: usize,
    ticks: u64,
    scratch: &Path,
    pids: &LivePids,
) -> anyhow::Result<FloorResult> {
    let root = ffipc::run_root()?;
    let run_id = ffipc::new_run_id();
    let lock = RunLock::acquire(&root, &run_id).context("taking the floor run's identity")?;
    let out = scratch.join(format!("floor-{run_id}.txt"));
    let mut children: Vec<Child> = Vec::new();
    let r = run_children(exe, &run_id, agents, ticks, &out, &mut children, pids);
    // Whatever happened: end and reap every child, then remove the run's files.
    if r.is_err() {
        for c in &mut children {
            let _ = c.kill();
        }
    }
    let until = Instant::now() + Duration::from_secs(5);
    for c in &mut children {
        while matches!(c.try_wait(), Ok(None)) {
            if Instant::now() >= until {
                let _ = c.kill();
                let _ = c.wait();
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    pids.lock().unwrap().clear();
    drop(lock);
    ffipc::remove_run(&root, &run_id);
    r?;
    let text = std::fs::read_to_string(&out).with_context(|| format!("reading {}", out.display()));
    let _ = std::fs::remove_file(&out);
    let text = text?;
    let mut hist = Histogram::new_with_bounds(1, 100_000_000, 3).expect("static bounds");
    let mut misses = 0;
    for line in text.lines() {
        if let Some(m) = line.strip_prefix("# misses ") {
            misses = m.trim().parse().unwrap_or(0);
        } else if let Ok(ns) = line.trim().parse::<u64>() {
            let _ = hist.record((ns / 1000).clamp(1, 100_000_000));
        }
    }
    Ok(FloorResult { hist, misses })
}

fn run_children(
    exe: &Path,
    run_id: &str,
    agents: usize,
    ticks: u64,
    out: &Path,
    children: &mut Vec<Child>,
    pids: &LivePids,
) -> anyhow::Result<()> {
    let mut cmd = Command::new(exe);
    cmd.arg("floor-world")
        .arg("--run-id")
        .arg(run_id)
        .arg("--agents")
        .arg(agents.to_string())
        .arg("--ticks")
        .arg(ticks.to_string())
        .arg("--out")
        .arg(out);
    let mut world = spawn_child(cmd, true).context("spawning the floor world")?;
    let stdout = world.stdout.take().expect("piped");
    pids.lock().unwrap().push(world.id() as i32);
    children.push(world);
    let mut lines = BufReader::new(stdout).lines();
    let mut expect = |want: &str| -> anyhow::Result<()> {
        match lines.next() {
            Some(Ok(l)) if l == want => Ok(()),
            Some(Ok(l)) => bail!("floor world said {l:?}, expected {want:?}"),
            _ => bail!("the floor world exited before `{want}` (see its message above)"),
        }
    };
    expect("ready")?;
    let parent = std::process::id().to_string();
    for id in 0..agents {
        let mut cmd = Command::new(exe);
        cmd.arg("floor-agent")
            .arg("--run-id")
            .arg(run_id)
            .arg("--id")
            .arg(id.to_string())
            .arg("--parent-pid")
            .arg(&parent);
        let c = spawn_child(cmd, false).context("spawning a floor agent")?;
        pids.lock().unwrap().push(c.id() as i32);
        children.push(c);
    }
    expect("done")
}
