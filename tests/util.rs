//! Helpers shared by the integration tests.

#![allow(dead_code)]

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use firefleet_common::rundir::events::read_events;
pub use firefleet_common::rundir::events::{EventLine, RunEvent};

pub fn ff() -> Command {
    Command::new(env!("CARGO_BIN_EXE_firefleet"))
}

/// A temporary directory removed on drop (also when the test fails).
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> Self {
        static N: AtomicU64 = AtomicU64::new(0);
        let p = std::env::temp_dir().join(format!(
            "firefleet-test-{}-{}-{tag}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p)
    }
    pub fn path(&self) -> &Path {
        &self.0
    }
    pub fn join(&self, s: &str) -> PathBuf {
        self.0.join(s)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Kills a child by pid (SIGKILL) when dropped, unless it has been waited for.
pub struct Guarded {
    pub child: Option<Child>,
}

impl Guarded {
    pub fn spawn(mut cmd: Command) -> Self {
        cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
        Guarded {
            child: Some(cmd.spawn().expect("spawn firefleet")),
        }
    }
    pub fn pid(&self) -> i32 {
        self.child.as_ref().unwrap().id() as i32
    }
    /// Waits up to `timeout`; on expiry SIGKILLs the run and panics with what it printed.
    pub fn wait(mut self, timeout: Duration) -> Output {
        let mut child = self.child.take().unwrap();
        let t0 = Instant::now();
        loop {
            match child.try_wait().unwrap() {
                Some(_) => return child.wait_with_output().unwrap(),
                None if t0.elapsed() > timeout => {
                    let _ = child.kill();
                    let out = child.wait_with_output().unwrap();
                    panic!(
                        "watchdog: run did not end within {timeout:?}\nstdout:\n{}\nstderr:\n{}",
                        String::from_utf8_lossy(&out.stdout),
                        String::from_utf8_lossy(&out.stderr)
                    );
                }
                None => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }
}

impl Drop for Guarded {
    fn drop(&mut self) {
        if let Some(c) = self.child.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Runs `firefleet ARGS` to its end under a watchdog.
pub fn run_with_watchdog(args: &[&str], timeout: Duration) -> Output {
    let mut cmd = ff();
    cmd.args(args);
    Guarded::spawn(cmd).wait(timeout)
}

pub fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// A run directory's `events.jsonl`, read back typed (empty when it has none).
pub fn events(dir: &Path) -> Vec<EventLine> {
    read_events(&dir.join("events.jsonl"))
        .unwrap_or_else(|e| panic!("{e}"))
        .unwrap_or_default()
        .into_iter()
        .map(|(_, l)| l)
        .collect()
}

/// How many lines of `events` are `pred`.
pub fn count(events: &[EventLine], pred: impl Fn(&RunEvent) -> bool) -> usize {
    events.iter().filter(|l| pred(&l.event)).count()
}

pub fn summary(dir: &Path) -> serde_json::Value {
    let p = dir.join("summary.json");
    let s = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&s).unwrap()
}

/// Direct children of `pid` (from /proc), with their command lines.
pub fn children_of(pid: i32) -> Vec<(i32, String)> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in dir.flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{p}/stat")) else {
            continue;
        };
        let Some(rest) = stat.rfind(')').map(|i| &stat[i + 2..]) else {
            continue;
        };
        let ppid: i32 = rest
            .split_whitespace()
            .nth(1)
            .and_then(|x| x.parse().ok())
            .unwrap_or(-1);
        if ppid == pid {
            let cmdline = std::fs::read(format!("/proc/{p}/cmdline"))
                .map(|b| String::from_utf8_lossy(&b).replace('\0', " "))
                .unwrap_or_default();
            out.push((p, cmdline));
        }
    }
    out
}

pub fn alive(pid: i32) -> bool {
    // A zombie is dead for our purposes.
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => stat.rfind(')').map(|i| &stat[i + 2..i + 3]) != Some("Z"),
        Err(_) => false,
    }
}

/// /dev/shm files of one run (by its iceoryx2 prefix).
pub fn shm_files_of_run(run_id: &str) -> Vec<String> {
    let prefix = format!("ff_{run_id}_");
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().to_string())
                .filter(|f| f.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// The run id of a world process, from the config in its environment.
pub fn run_id_of_world(pid: i32) -> Option<String> {
    let env = std::fs::read(format!("/proc/{pid}/environ")).ok()?;
    let var = env
        .split(|b| *b == 0)
        .find_map(|kv| kv.strip_prefix(b"FIREFLEET_WORLD_CONFIG="))?;
    let v: serde_json::Value = serde_json::from_slice(var).ok()?;
    v["ipc"]["run_id"].as_str().map(str::to_string)
}

/// This user's run root (where a run keeps its lock and iceoryx2 files while it lives).
pub fn run_root() -> PathBuf {
    match std::env::var_os("XDG_RUNTIME_DIR") {
        Some(d) if !d.is_empty() && Path::new(&d).is_absolute() => Path::new(&d).join("firefleet"),
        // SAFETY: getuid has no preconditions.
        _ => PathBuf::from(format!("/tmp/firefleet-{}", unsafe { libc::getuid() })),
    }
}

pub fn on_path(name: &str) -> Option<PathBuf> {
    std::env::split_paths(&std::env::var_os("PATH")?)
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// apt-get update + install of a package and its libraries on a slow mirror.
pub const INSTALL_T: Duration = Duration::from_secs(900);

/// Runs `cmd` in its own process group under a watchdog: on expiry the whole group (the
/// browser and its helpers) is SIGKILLed by its id; after a normal exit any helper left in
/// the group is too.
pub fn run_group(mut cmd: Command, timeout: Duration) -> Output {
    cmd.stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .stdin(Stdio::null())
        .process_group(0);
    let what = format!("{cmd:?}");
    let mut child = cmd
        .spawn()
        .unwrap_or_else(|e| panic!("spawning {what}: {e}"));
    let pgid = child.id() as i32;
    // Read the pipes while waiting, so a chatty child never blocks on a full pipe.
    let mut out_pipe = child.stdout.take().unwrap();
    let mut err_pipe = child.stderr.take().unwrap();
    let out_t = std::thread::spawn(move || {
        let mut b = Vec::new();
        let _ = std::io::Read::read_to_end(&mut out_pipe, &mut b);
        b
    });
    let err_t = std::thread::spawn(move || {
        let mut b = Vec::new();
        let _ = std::io::Read::read_to_end(&mut err_pipe, &mut b);
        b
    });
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > timeout {
            // SAFETY: kill(2) on our own child's process group.
            unsafe { libc::kill(-pgid, libc::SIGKILL) };
            let _ = child.wait();
            panic!("watchdog: {what} did not end within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    // SAFETY: as above; ESRCH when the group is already empty.
    unsafe { libc::kill(-pgid, libc::SIGKILL) };
    Output {
        status,
        stdout: out_t.join().unwrap(),
        stderr: err_t.join().unwrap(),
    }
}

/// A tool from a Debian package (`chromium`, `tmux`), installed with apt-get when missing
/// (CI starts clean); `None` (the caller skips, saying so) only when there is no apt-get.
pub fn debian_tool(binary: &str, package: &str) -> Option<PathBuf> {
    if let Some(p) = on_path(binary) {
        return Some(p);
    }
    let Some(apt) = on_path("apt-get") else {
        eprintln!(
            "SKIP: no {binary} and no apt-get to install it (install the Debian package `{package}`)"
        );
        return None;
    };
    for args in [
        &["update", "-qq"][..],
        &["install", "-y", "-qq", package][..],
    ] {
        let mut cmd = Command::new(&apt);
        cmd.args(args).env("DEBIAN_FRONTEND", "noninteractive");
        let out = run_group(cmd, INSTALL_T);
        assert!(
            out.status.success(),
            "apt-get {args:?} failed (a test needs {package}):\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Some(on_path(binary).unwrap_or_else(|| panic!("{binary} on PATH after installing {package}")))
}

/// A venv `target/NAME` with `requirements` installed from the package index, made on first
/// use and reused until that file changes (one test process at a time: a file lock, held
/// while the returned guard lives). The failing step's output on failure.
pub fn venv(
    name: &str,
    requirements: &Path,
    timeout: Duration,
) -> Result<(PathBuf, std::fs::File), String> {
    use std::os::fd::AsRawFd;
    let target = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .expect("CARGO_TARGET_TMPDIR is target/tmp")
        .to_path_buf();
    let venv = target.join(name);
    let lock = std::fs::File::create(target.join(format!("{name}.lock"))).unwrap();
    // SAFETY: flock on an fd we own; released when `lock` is dropped.
    assert_eq!(unsafe { libc::flock(lock.as_raw_fd(), libc::LOCK_EX) }, 0);
    let reqs = std::fs::read_to_string(requirements).unwrap();
    let stamp = venv.join("firefleet-requirements.txt");
    let py = venv.join("bin/python");
    if py.exists() && std::fs::read_to_string(&stamp).ok().as_deref() == Some(&reqs) {
        return Ok((py, lock));
    }
    let _ = std::fs::remove_dir_all(&venv);
    let mut mk = Command::new("python3");
    mk.args(["-m", "venv"]).arg(&venv);
    checked_step("python3 -m venv", mk, timeout)?;
    let mut pip = Command::new(&py);
    pip.args([
        "-m",
        "pip",
        "install",
        "--disable-pip-version-check",
        "-q",
        "-r",
    ])
    .arg(requirements);
    checked_step(
        &format!("pip install -r {}", requirements.display()),
        pip,
        timeout,
    )?;
    std::fs::write(&stamp, &reqs).unwrap();
    Ok((py, lock))
}

/// Runs `cmd` under the watchdog; its output, or what failed and what it said.
pub fn checked_step(what: &str, cmd: Command, timeout: Duration) -> Result<String, String> {
    let out = Guarded::spawn(cmd).wait(timeout);
    match out.status.success() {
        true => Ok(text(&out)),
        false => Err(format!("{what} failed:\n{}", text(&out))),
    }
}

/// `firefleet eval --quiet ARGS…` under a watchdog.
pub fn quiet_eval(args: &[&str], timeout: Duration) -> Output {
    let mut all = vec!["eval", "--quiet"];
    all.extend_from_slice(args);
    run_with_watchdog(&all, timeout)
}

/// An eval directory's `results.csv` as (header → value) maps, one per row.
pub fn eval_rows(dir: &Path) -> Vec<std::collections::BTreeMap<String, String>> {
    let csv = std::fs::read_to_string(dir.join("results.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines
        .map(|l| {
            header
                .iter()
                .zip(l.split(','))
                .map(|(h, v)| (h.to_string(), v.to_string()))
                .collect()
        })
        .collect()
}
