//! Names, configuration, ownership and clean-up of one run's iceoryx2 resources
//! (`docs/design.md` §2, "Run isolation").
//!
//! Every run has its own id; its iceoryx2 prefix (`ff_<id>_`) and root path
//! (`<run root>/<id>/`) carry it, so two runs on one machine never see each other.
//!
//! **The run root is private to the user**: `$XDG_RUNTIME_DIR/firefleet` when that is set,
//! else `/tmp/firefleet-<uid>`, created 0700. It is refused — and nothing in it touched — when
//! it is a symbolic link, is not owned by the user, or is writable by group or others, so no
//! other user can plant, rename or replace what a run keeps there.
//!
//! **A run's identity is taken atomically**: its directory is built under a hidden name, its
//! `lock` file created and `flock`ed inside, and only then renamed to the run id. The
//! supervisor holds that lock for the run's whole life, so a run directory whose lock can be
//! taken is provably dead, and any later run sweeps its leftovers (a SIGKILLed supervisor
//! cannot clean up after itself). The sweep walks the root without following links, and
//! removes only what it proves is a dead run of this user: a directory with its own lock,
//! and `/dev/shm` files with that run's prefix owned by this user. Only "no such file" means
//! "no lock"; any other error (EACCES, EMFILE, …) leaves the run alone.

use std::fs::{File, OpenOptions};
use std::io;
use std::os::fd::AsRawFd;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt};
use std::path::{Path as StdPath, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};

/// World → agents broadcast (slice of burning cells + [`crate::world_to_agent::WorldToAgentHeader`]).
pub const SVC_BROADCAST: &str = "firefleet/world_to_agent/broadcast";
/// World → agents: what each UAV heard over the radio (a slice of N × N
/// [`crate::world_to_agent::HeardVehicle`] + [`crate::world_to_agent::ViewsHeader`]),
/// published before the broadcast of the same tick, only when the radio is not perfect.
pub const SVC_VIEWS: &str = "firefleet/world_to_agent/views";
/// "A broadcast is ready" (world notifies, agents listen).
pub const SVC_BROADCAST_EVENT: &str = "firefleet/world_to_agent/event";
/// Agent → world commands (one shared service: ~5 fds per agent in the world instead of ~8).
pub const SVC_COMMAND: &str = "firefleet/agent_to_world/command";
/// "A command is waiting" (agents notify, the world listens).
pub const SVC_COMMAND_EVENT: &str = "firefleet/agent_to_world/event";
/// Supervisor → world messages (created by the supervisor: one publisher, one subscriber).
pub const SVC_SUPERVISOR: &str = "firefleet/supervisor_to_world/control";
/// Relays → world: the messages of agents on other hosts (`crate::hosts`).
pub const SVC_RELAY: &str = "firefleet/relay_to_world/command";
/// "A supervisor message is waiting" (the supervisor notifies, the world listens).
pub const SVC_SUPERVISOR_EVENT: &str = "firefleet/supervisor_to_world/event";

/// The largest event id any firefleet event service carries: 0, the default every notifier
/// uses, and 1 for [`crate::wake::ALARM_EVENT_ID`]. Every event service is created with it
/// (`event_id_max_value`), not with iceoryx2's default 255, because both of iceoryx2 0.10's
/// event concepts keep one counter per possible id and *every* wait and `try_wait` swaps all
/// of them to zero (`CountingBitSet::reset_all`): 256 atomic swaps per wait, several per agent
/// per tick, were the largest single cost of a tick above the wake itself (docs/latency.md).
pub const EVENT_ID_MAX: usize = 1;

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

/// A run id as [`new_run_id`] makes them (hex digits only): anything else in the run root
/// is not a run and is never swept.
pub fn is_run_id(s: &str) -> bool {
    (8..=24).contains(&s.len()) && s.bytes().all(|b| b.is_ascii_hexdigit())
}

/// iceoryx2 prefix of a run's shared-memory files.
pub fn prefix(run_id: &str) -> String {
    format!("ff_{run_id}_")
}

/// The iceoryx2 identity of a run: what every process of it (and an external agent) needs to
/// join its services. Handed to children in their config.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunIpc {
    pub run_id: String,
    /// `global.prefix` of the iceoryx2 config.
    pub prefix: String,
    /// `global.root_path` of the iceoryx2 config (ends with `/`).
    pub root_path: String,
}

impl RunIpc {
    pub fn new(root: &StdPath, run_id: &str) -> Self {
        RunIpc {
            run_id: run_id.to_string(),
            prefix: prefix(run_id),
            root_path: format!("{}/", root.join(run_id).display()),
        }
    }

    /// The iceoryx2 configuration of the run. `lean` (agents, the supervisor) turns off the
    /// dead-node scans that every node creation and service open would otherwise do: with N
    /// agents starting at once they cost O(N²) (256 agents: ~20 s instead of ~3 s); the
    /// supervisor cleans up explicitly (`remove_dead_nodes_of`).
    pub fn config(&self, lean: bool) -> Result<Config, IpcSetupError> {
        let mut cfg = Config::default();
        cfg.global.prefix = FileName::new(self.prefix.as_bytes())
            .map_err(|e| IpcSetupError(format!("prefix: {e:?}")))?;
        cfg.global.set_root_path(
            &Path::new(self.root_path.as_bytes())
                .map_err(|e| IpcSetupError(format!("root path: {e:?}")))?,
        );
        if lean {
            cfg.global.node.cleanup_dead_nodes_on_creation = false;
            cfg.global.node.cleanup_dead_nodes_on_destruction = false;
            cfg.global.service.cleanup_dead_nodes_on_open = false;
        }
        Ok(cfg)
    }

    /// Makes `cfg` (this run's) iceoryx2's *global* configuration in this process, so that
    /// nothing iceoryx2 does on its own can leave the run's namespace. iceoryx2 0.10 falls
    /// back to `Config::global_config()` when it cleans up a dead node that died before it
    /// had written its details (an agent killed while starting), and the global default is
    /// iceoryx2's shared namespace (`/tmp/iceoryx2`, `/dev/shm/iox2_*`), not the run's. For
    /// a process of one run (the world): iceoryx2 takes a global configuration only from a
    /// file, so `cfg` goes through one in the run's directory, read back and removed. Once
    /// per process: a later call keeps the first (returns false).
    pub fn pin_global_config(&self, cfg: &Config) -> Result<bool, IpcSetupError> {
        let text = toml::to_string(cfg).map_err(|e| IpcSetupError(format!("config: {e}")))?;
        let path = PathBuf::from(&self.root_path)
            .join(format!("iceoryx2-global-{}.toml", std::process::id()));
        firefleet_common::rundir::write_replace(&path, text.as_bytes())
            .map_err(|e| IpcSetupError(format!("{}: {e}", path.display())))?;
        let r = FilePath::new(path.as_os_str().as_encoded_bytes())
            .map_err(|e| IpcSetupError(format!("config path: {e:?}")))
            .and_then(|f| {
                Config::setup_global_config_from_file(&f)
                    .map_err(|e| IpcSetupError(format!("{}: {e:?}", path.display())))
            });
        let _ = std::fs::remove_file(&path);
        let global = r?;
        Ok(global.global.prefix == cfg.global.prefix
            && global.global.root_path() == cfg.global.root_path())
    }
}

#[derive(Debug, thiserror::Error)]
#[error("iceoryx2 set-up: {0}")]
pub struct IpcSetupError(pub String);

/// Why the run root cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum RunRootError {
    #[error(
        "run root {0}: is a symbolic link; refusing to use it (remove it, or set XDG_RUNTIME_DIR)"
    )]
    Symlink(PathBuf),
    #[error("run root {0}: is not a directory")]
    NotADirectory(PathBuf),
    #[error("run root {path}: owned by uid {owner}, not by you (uid {uid}); refusing to use it")]
    NotOwned { path: PathBuf, owner: u32, uid: u32 },
    #[error(
        "run root {path}: mode {mode:o} lets group or others write or enter it; refusing to use it (chmod 700 it)"
    )]
    Open { path: PathBuf, mode: u32 },
    #[error("run root {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}

fn uid() -> u32 {
    // SAFETY: getuid has no preconditions.
    unsafe { libc::getuid() }
}

/// Longest run root: iceoryx2 names an event's socket `<root>/<run id>/ff_<run id>_<30
/// digits>.event`, and a socket path has at most 107 bytes (run ids have at most 14 chars).
pub const MAX_RUN_ROOT_BYTES: usize = 107 - (1 + 14 + 1 + 3 + 14 + 1 + 30 + 6);

/// Where this user's runs live: `$XDG_RUNTIME_DIR/firefleet`, else (or when that path is too
/// long for iceoryx2's socket names) `/tmp/firefleet-<uid>`.
pub fn run_root_path() -> PathBuf {
    match std::env::var_os("XDG_RUNTIME_DIR") {
        Some(d) if !d.is_empty() && StdPath::new(&d).is_absolute() => {
            let p = StdPath::new(&d).join("firefleet");
            if p.as_os_str().len() <= MAX_RUN_ROOT_BYTES {
                return p;
            }
            tracing::warn!(
                "{} is longer than {MAX_RUN_ROOT_BYTES} bytes (iceoryx2's socket names); using /tmp/firefleet-{}",
                p.display(),
                uid()
            );
            PathBuf::from(format!("/tmp/firefleet-{}", uid()))
        }
        _ => PathBuf::from(format!("/tmp/firefleet-{}", uid())),
    }
}

/// The run root, created 0700 if missing, checked (not a link, owned by this user, not open
/// to group or others) either way.
pub fn run_root() -> Result<PathBuf, RunRootError> {
    let path = run_root_path();
    match std::fs::DirBuilder::new().mode(0o700).create(&path) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {}
        Err(source) => return Err(RunRootError::Io { path, source }),
    }
    check_private_dir(&path)?;
    Ok(path)
}

/// A directory is private to this user: not a link, a directory, owned by us, mode `?700`.
pub fn check_private_dir(path: &StdPath) -> Result<(), RunRootError> {
    let meta = std::fs::symlink_metadata(path).map_err(|source| RunRootError::Io {
        path: path.to_owned(),
        source,
    })?;
    if meta.file_type().is_symlink() {
        return Err(RunRootError::Symlink(path.to_owned()));
    }
    if !meta.is_dir() {
        return Err(RunRootError::NotADirectory(path.to_owned()));
    }
    if meta.uid() != uid() {
        return Err(RunRootError::NotOwned {
            path: path.to_owned(),
            owner: meta.uid(),
            uid: uid(),
        });
    }
    if meta.mode() & 0o077 != 0 {
        return Err(RunRootError::Open {
            path: path.to_owned(),
            mode: meta.mode() & 0o7777,
        });
    }
    Ok(())
}

/// iceoryx2 0.10 makes each run's node-counter segment (`/dev/shm/<prefix>…global_mgmt`)
/// readable and writable by everyone (0666: `enable_global_access`), and *every* later node
/// of the run, and iceoryx2's own dead-node clean-up, waits for ever on opening one that is
/// empty (a zero-size mapping is retried without its timeout). So another user who truncated
/// it hung the run beyond two Ctrl-C, and every later run of the user in its sweep.
///
/// [`RunIpc::guard_segments`] makes it 0600 as soon as it exists (the supervisor calls it
/// right after the run's first node), and before any step that would open it again checks
/// that it is this user's and not empty: an error that names it, never a wait without bound.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {why}")]
pub struct SegmentError {
    pub path: String,
    pub why: String,
}

impl RunIpc {
    pub fn guard_segments(&self) -> Result<(), SegmentError> {
        let Ok(dir) = std::fs::read_dir("/dev/shm") else {
            return Ok(());
        };
        for e in dir.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if name.starts_with(&self.prefix) && name.ends_with("global_mgmt") {
                guard_segment(&e.path())?;
            }
        }
        Ok(())
    }
}

fn guard_segment(path: &StdPath) -> Result<(), SegmentError> {
    let err = |why: String| SegmentError {
        path: path.display().to_string(),
        why,
    };
    let f = OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK | libc::O_CLOEXEC)
        .open(path)
        .map_err(|e| {
            err(format!(
                "cannot open the run's iceoryx2 management segment: {e}"
            ))
        })?;
    let m = f.metadata().map_err(|e| err(e.to_string()))?;
    if m.uid() != uid() || !m.file_type().is_file() {
        return Err(err(
            "the run's iceoryx2 management segment is not this user's file".into(),
        ));
    }
    if m.len() == 0 {
        return Err(err(
            "the run's iceoryx2 management segment is empty (truncated by another process); iceoryx2 would wait for it for ever".into(),
        ));
    }
    if m.mode() & 0o077 != 0 {
        // SAFETY: fchmod on a file descriptor we own.
        if unsafe { libc::fchmod(f.as_raw_fd(), 0o600) } != 0 {
            return Err(err(format!(
                "cannot make it private: {}",
                io::Error::last_os_error()
            )));
        }
    }
    Ok(())
}

/// What removing a dead node found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeadNode {
    pub name: String,
    pub pid: i32,
}

/// Lists the run's nodes; removes the stale resources of every dead one and returns them.
pub fn remove_dead_nodes(cfg: &Config) -> Vec<DeadNode> {
    remove_dead_nodes_of::<ipc::Service>(cfg)
}

/// [`remove_dead_nodes`] for a run on another service variant (`crate::wake`): the stale
/// resources are removed with the concepts they were made with.
pub fn remove_dead_nodes_of<S: iceoryx2::service::Service>(cfg: &Config) -> Vec<DeadNode> {
    use iceoryx2::node::NodeView;
    let mut dead = Vec::new();
    let _ = Node::<S>::list(cfg, |state| {
        if let NodeState::Dead(view) = state {
            // A node that died while being created has no details yet; iceoryx2 0.10 would
            // clean it up with its *global* configuration (`Node::cleanup_dead_node` falls
            // back to `Config::global_config()`), i.e. in iceoryx2's default namespace, not
            // the run's: leave it, it holds no ports, and the run's own files go with the run.
            let Some((name, pid)) = view
                .details()
                .as_ref()
                .map(|d| (d.name().as_str().to_string(), d.process_id().value()))
            else {
                return CallbackProgression::Continue;
            };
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

/// Removes every trace of a run: dead nodes' resources, the global management segment, this
/// user's shared-memory files with the run's prefix, and the run's directory (links inside
/// it are removed, never followed). Only call once no process of the run is alive.
pub fn remove_run(root: &StdPath, run_id: &str) {
    let ipc = RunIpc::new(root, run_id);
    // A management segment someone emptied would hang iceoryx2's clean-up: then the files
    // below go without it.
    if let (Ok(cfg), Ok(())) = (ipc.config(false), ipc.guard_segments()) {
        remove_dead_nodes(&cfg);
        // SAFETY: no process of this run is alive any more (the caller's contract), so nobody
        // uses the segment.
        let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&cfg) };
    }
    let me = uid();
    if let Ok(dir) = std::fs::read_dir("/dev/shm") {
        for e in dir.flatten() {
            let ours = e
                .metadata()
                .map(|m| m.uid() == me && !m.file_type().is_symlink())
                .unwrap_or(false);
            if ours && e.file_name().to_string_lossy().starts_with(&ipc.prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    let _ = std::fs::remove_dir_all(root.join(run_id));
}

/// The supervisor's hold on its run: while it lives, no other run sweeps this one.
pub struct RunLock {
    root: PathBuf,
    run_id: String,
    _file: File,
}

fn flock_now(f: &File) -> bool {
    // SAFETY: flock on an fd we own; released when the file closes.
    unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) == 0 }
}

impl RunLock {
    /// Takes a fresh run's identity in `root` (see the module doc: hidden directory, lock
    /// taken inside it, then renamed into place).
    pub fn acquire(root: &StdPath, run_id: &str) -> io::Result<Self> {
        let hidden = root.join(format!(".{run_id}.new"));
        std::fs::DirBuilder::new().mode(0o700).create(&hidden)?;
        // The lock is taken under another name and then renamed to `lock`: a `lock` that
        // exists is always held from the start, so a concurrent run's sweep, which takes a
        // free `lock` as proof of a dead run, can never catch this one between its creation
        // and its flock.
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
            .mode(0o600)
            .open(hidden.join("lock.taking"))?;
        if !flock_now(&file) {
            return Err(io::Error::last_os_error());
        }
        std::fs::rename(hidden.join("lock.taking"), hidden.join("lock"))?;
        std::fs::rename(&hidden, root.join(run_id))?;
        Ok(RunLock {
            root: root.to_owned(),
            run_id: run_id.to_string(),
            _file: file,
        })
    }

    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    pub fn root(&self) -> &StdPath {
        &self.root
    }

    pub fn ipc(&self) -> RunIpc {
        RunIpc::new(&self.root, &self.run_id)
    }
}

/// Is the run `run_id` in `root` provably dead? Only if its lock file exists, is a plain file
/// and can be locked now. Any doubt (no lock, a link, EACCES, EMFILE …) says "not proven".
pub fn run_is_dead(root: &StdPath, run_id: &str) -> bool {
    let dir = root.join(run_id);
    match std::fs::symlink_metadata(&dir) {
        Ok(m) if m.is_dir() && m.uid() == uid() => {}
        _ => return false,
    }
    match OpenOptions::new()
        .write(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
        .open(dir.join("lock"))
    {
        Ok(f) => f.metadata().map(|m| m.is_file()).unwrap_or(false) && flock_now(&f),
        Err(_) => false,
    }
}

/// Is the run `run_id` in `root` alive (its supervisor holds its lock)? Only a lock that
/// cannot be taken because another holds it says yes.
pub fn run_is_live(root: &StdPath, run_id: &str) -> bool {
    let Ok(f) = OpenOptions::new()
        .write(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
        .open(root.join(run_id).join("lock"))
    else {
        return false;
    };
    // SAFETY: flock on an fd we own; a lock taken here is released when `f` closes.
    let r = unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    r != 0 && io::Error::last_os_error().raw_os_error() == Some(libc::EWOULDBLOCK)
}

/// Removes the leftovers of every run in `root` whose supervisor is gone (its lock is free).
/// Returns the ids swept. Runs that are alive, and anything that is not provably a dead run of
/// this user, are never touched.
pub fn sweep_dead_runs(root: &StdPath) -> Vec<String> {
    let mut swept = Vec::new();
    let Ok(dir) = std::fs::read_dir(root) else {
        return swept;
    };
    for e in dir.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        // A hidden ".<id>.new" is a run being created, or one whose creator died before the
        // rename: its lock tells which.
        let id = name
            .strip_prefix('.')
            .and_then(|n| n.strip_suffix(".new"))
            .unwrap_or(&name)
            .to_string();
        if !is_run_id(&id) || !run_is_dead(root, &name) {
            continue;
        }
        if name.starts_with('.') {
            let _ = std::fs::remove_dir_all(root.join(&name));
        } else {
            remove_run(root, &id);
        }
        swept.push(id);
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

/// A per-spawn secret: 53 random bits (exact in every JSON reader, JavaScript's included).
pub fn new_token() -> u64 {
    let mut b = [0u8; 8];
    // SAFETY: getrandom writes at most b.len() bytes into b.
    let n = unsafe { libc::getrandom(b.as_mut_ptr().cast(), b.len(), 0) };
    if n != b.len() as isize {
        // No entropy source (cannot happen on Linux ≥ 3.17): fall back to time and pid.
        b = (monotonic_ns() ^ ((std::process::id() as u64) << 32)).to_le_bytes();
    }
    (u64::from_le_bytes(b) & ((1u64 << 53) - 1)).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp_root(tag: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("ff-root-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::DirBuilder::new().mode(0o700).create(&p).unwrap();
        p
    }

    /// The only test of this binary that touches iceoryx2's global configuration: after the
    /// pin it is the run's (its prefix and root path), and the file it went through is gone.
    #[test]
    fn pinning_makes_the_runs_config_iceoryx2s_global_one() {
        let root = tmp_root("pin");
        let id = new_run_id();
        let ipc = RunIpc::new(&root, &id);
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(root.join(&id))
            .unwrap();
        let cfg = ipc.config(false).unwrap();
        assert!(ipc.pin_global_config(&cfg).unwrap());
        let global = Config::global_config();
        assert_eq!(global.global.prefix, cfg.global.prefix);
        assert_eq!(global.global.root_path(), cfg.global.root_path());
        assert_eq!(std::fs::read_dir(root.join(&id)).unwrap().count(), 0);
        // A second run's config cannot replace it (once per process).
        let other = RunIpc::new(&root, &new_run_id());
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(root.join(&other.run_id))
            .unwrap();
        assert!(
            !other
                .pin_global_config(&other.config(false).unwrap())
                .unwrap()
        );
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_held_run_is_never_swept_and_a_released_one_is() {
        let root = tmp_root("sweep");
        let id = new_run_id();
        let lock = RunLock::acquire(&root, &id).unwrap();
        assert!(root.join(&id).join("lock").exists());
        assert!(sweep_dead_runs(&root).is_empty(), "a live run is not swept");
        drop(lock);
        assert_eq!(sweep_dead_runs(&root), vec![id.clone()]);
        assert!(!root.join(&id).exists());
        let _ = std::fs::remove_dir_all(&root);
    }

    /// A run between creating its lock file and taking the lock (preempted there on a busy
    /// machine) must not look dead to a concurrent run's sweep: the file it creates is not
    /// `lock` until it is held. (Under load, two test runs starting at once lost their
    /// identity to each other's sweep this way.)
    #[test]
    fn a_run_taking_its_identity_is_never_swept_by_a_concurrent_one() {
        let root = tmp_root("race");
        // The state acquire() passes through: the hidden directory with its unheld file.
        let id = new_run_id();
        let hidden = root.join(format!(".{id}.new"));
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&hidden)
            .unwrap();
        std::fs::write(hidden.join("lock.taking"), b"").unwrap();
        assert!(sweep_dead_runs(&root).is_empty());
        assert!(hidden.exists(), "not swept while its lock is being taken");
        // And acquiring while another thread sweeps without pause never fails.
        let stop = std::sync::atomic::AtomicBool::new(false);
        std::thread::scope(|s| {
            s.spawn(|| {
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    sweep_dead_runs(&root);
                }
            });
            for _ in 0..300 {
                let id = new_run_id();
                let lock = RunLock::acquire(&root, &id);
                assert!(lock.is_ok(), "{id}: {:?}", lock.err());
            }
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
        });
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn the_sweep_touches_nothing_it_cannot_prove_is_a_dead_run() {
        let root = tmp_root("strangers");
        // A directory without a lock, a non-run name, and a link to precious data.
        let precious = tmp_root("precious");
        std::fs::write(precious.join("notes.txt"), "keep").unwrap();
        std::fs::create_dir_all(root.join("deadbeef00000000")).unwrap();
        std::fs::create_dir_all(root.join("project")).unwrap();
        std::os::unix::fs::symlink(&precious, root.join("cafe000000000000")).unwrap();
        assert!(sweep_dead_runs(&root).is_empty());
        assert!(root.join("deadbeef00000000").exists() && root.join("project").exists());
        assert!(precious.join("notes.txt").exists());
        let _ = std::fs::remove_dir_all(&root);
        let _ = std::fs::remove_dir_all(&precious);
    }

    #[test]
    fn a_root_open_to_others_or_a_link_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let root = tmp_root("modes");
        check_private_dir(&root).unwrap();
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o755)).unwrap();
        assert!(matches!(
            check_private_dir(&root),
            Err(RunRootError::Open { .. })
        ));
        let link = root.with_extension("link");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(&root, &link).unwrap();
        assert!(matches!(
            check_private_dir(&link),
            Err(RunRootError::Symlink(_))
        ));
        let _ = std::fs::remove_file(&link);
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn tokens_are_53_bit_and_differ() {
        let (a, b) = (new_token(), new_token());
        assert!(a < 1 << 53 && b < 1 << 53 && a != 0);
        assert_ne!(a, b);
    }
}
