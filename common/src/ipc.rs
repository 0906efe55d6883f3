//! Names, configuration and clean-up of one run's iceoryx2 resources.
//!
//! Every run has its own id; its iceoryx2 prefix (`ff_<id>_`) and root path
//! (`/tmp/firefleet/<id>/iox2/`) carry it, so two runs on one machine never see each other.
//! The supervisor holds an exclusive `flock` on `/tmp/firefleet/<id>/lock` for the run's
//! whole life: a run whose lock can be taken is dead, and any later run sweeps its leftovers
//! (a SIGKILLed supervisor cannot clean up after itself).

use std::fs::File;
use std::os::fd::AsRawFd;
use std::path::{Path as StdPath, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::prelude::*;

/// Everything of every run lives below this directory.
pub const RUNS_ROOT: &str = "/tmp/firefleet";

/// World → agents broadcast (slice of burning cells + [`crate::world_to_agent::WorldToAgentHeader`]).
pub const SVC_BROADCAST: &str = "firefleet/world_to_agent/broadcast";
/// "A broadcast is ready" (world notifies, agents listen).
pub const SVC_BROADCAST_EVENT: &str = "firefleet/world_to_agent/event";
/// Agent → world commands (one shared service: ~5 fds per agent in the world instead of ~8).
pub const SVC_COMMAND: &str = "firefleet/agent_to_world/command";
/// "A command (or a supervisor message) is waiting" (agents and supervisor notify, world listens).
pub const SVC_COMMAND_EVENT: &str = "firefleet/agent_to_world/event";
/// Supervisor → world control messages.
pub const SVC_SUPERVISOR: &str = "firefleet/supervisor_to_world/control";

/// The tick an agent's first message carries: "I am connected" (never a real tick).
pub const HELLO_TICK: u64 = u64::MAX;

/// Iceoryx2 node name of agent `id` (the supervisor maps dead nodes back to ids by it).
pub fn agent_node_name(id: usize) -> String {
    format!("agent-{id}")
}

pub fn world_node_name() -> &'static str {
    "world"
}

pub fn supervisor_node_name() -> &'static str {
    "supervisor"
}

/// A fresh run id: pid and nanoseconds, short enough for iceoryx2's file-name limits.
pub fn new_run_id() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    format!("{:x}{:08x}", std::process::id(), nanos & 0xffff_ffff)
}

pub fn run_dir(run_id: &str) -> PathBuf {
    StdPath::new(RUNS_ROOT).join(run_id)
}

pub fn prefix(run_id: &str) -> String {
    format!("ff_{run_id}_")
}

/// The iceoryx2 configuration of a run. `lean` (agents) turns off the dead-node scans that
/// every node creation and service open would otherwise do: with N agents starting at once
/// they cost O(N²) (256 agents: ~20 s instead of ~3 s); the supervisor cleans up instead.
pub fn config(run_id: &str, lean: bool) -> Result<Config, IpcSetupError> {
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(prefix(run_id).as_bytes())
        .map_err(|e| IpcSetupError(format!("prefix: {e:?}")))?;
    let root = format!("{}/iox2/", run_dir(run_id).display());
    cfg.global.set_root_path(
        &Path::new(root.as_bytes()).map_err(|e| IpcSetupError(format!("root path: {e:?}")))?,
    );
    if lean {
        cfg.global.node.cleanup_dead_nodes_on_creation = false;
        cfg.global.node.cleanup_dead_nodes_on_destruction = false;
        cfg.global.service.cleanup_dead_nodes_on_open = false;
    }
    Ok(cfg)
}

#[derive(Debug, thiserror::Error)]
#[error("iceoryx2 set-up: {0}")]
pub struct IpcSetupError(pub String);

/// What removing a dead node found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeadNode {
    pub name: String,
    pub pid: i32,
}

/// Lists the run's nodes; removes the stale resources of every dead one and returns them.
pub fn remove_dead_nodes(cfg: &Config) -> Vec<DeadNode> {
    use iceoryx2::node::NodeView;
    let mut dead = Vec::new();
    let _ = Node::<ipc::Service>::list(cfg, |state| {
        if let NodeState::Dead(view) = state {
            let (name, pid) = view
                .details()
                .as_ref()
                .map(|d| (d.name().as_str().to_string(), d.process_id().value()))
                .unwrap_or_default();
            let _ = view.try_remove_stale_resources();
            dead.push(DeadNode { name, pid });
        }
        CallbackProgression::Continue
    });
    dead
}

/// Number of live nodes of the run.
pub fn alive_nodes(cfg: &Config) -> usize {
    let mut n = 0;
    let _ = Node::<ipc::Service>::list(cfg, |state| {
        if let NodeState::Alive(_) = state {
            n += 1;
        }
        CallbackProgression::Continue
    });
    n
}

/// Removes every trace of a run: dead nodes' resources, the global management segment, any
/// shared-memory file with the run's prefix, and the run's directory. Only call once no
/// process of the run is alive.
pub fn remove_run(run_id: &str) {
    if let Ok(cfg) = config(run_id, false) {
        remove_dead_nodes(&cfg);
        // SAFETY: no process of this run is alive any more (the caller's contract), so nobody
        // uses the segment.
        let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&cfg) };
    }
    let p = prefix(run_id);
    if let Ok(dir) = std::fs::read_dir("/dev/shm") {
        for e in dir.flatten() {
            if e.file_name().to_string_lossy().starts_with(&p) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    let _ = std::fs::remove_dir_all(run_dir(run_id));
}

/// The supervisor's hold on its run: while it lives, no other run sweeps this one.
pub struct RunLock {
    run_id: String,
    _file: File,
}

impl RunLock {
    pub fn acquire(run_id: &str) -> std::io::Result<Self> {
        let dir = run_dir(run_id);
        std::fs::create_dir_all(&dir)?;
        let file = File::create(dir.join("lock"))?;
        // SAFETY: flock on an fd we own.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(RunLock {
            run_id: run_id.to_string(),
            _file: file,
        })
    }

    pub fn run_id(&self) -> &str {
        &self.run_id
    }
}

/// Removes the leftovers of every run whose supervisor is gone (its lock is free). Returns
/// the ids swept. Runs that are alive are never touched.
pub fn sweep_dead_runs() -> Vec<String> {
    let mut swept = Vec::new();
    let Ok(dir) = std::fs::read_dir(RUNS_ROOT) else {
        return swept;
    };
    for e in dir.flatten() {
        let id = e.file_name().to_string_lossy().to_string();
        let lock = e.path().join("lock");
        let Ok(file) = File::options().write(true).open(&lock) else {
            // No lock file: a run directory being created right now, or garbage; leave it
            // unless it is older than a minute.
            let old = e
                .metadata()
                .and_then(|m| m.modified())
                .map(|t| t.elapsed().map(|d| d.as_secs() > 60).unwrap_or(false))
                .unwrap_or(false);
            if old {
                remove_run(&id);
                swept.push(id);
            }
            continue;
        };
        // SAFETY: flock on an fd we own; released when `file` drops.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
            remove_run(&id);
            swept.push(id);
        }
    }
    swept
}

/// Files in /dev/shm that belong to a run.
pub fn shm_files(run_id: &str) -> Vec<String> {
    let p = prefix(run_id);
    let mut v: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|f| f.starts_with(&p))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// CLOCK_MONOTONIC in nanoseconds: comparable across the processes of one machine, which is
/// what the per-link latencies need.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid pointer to a timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}
