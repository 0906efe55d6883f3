//! Starting child processes so that they can never outlive the supervisor, never inherit
//! its iceoryx2 file descriptors, and never see the terminal's Ctrl-C directly.

use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};

/// Spawns `cmd` as a child that
/// * dies by SIGKILL when the supervisor dies (`PR_SET_PDEATHSIG`, checked against a race
///   with the supervisor dying before the call),
/// * gets every inherited fd above stderr marked close-on-exec (iceoryx2's fds are not
///   CLOEXEC, see IPC-NOTES),
/// * starts with no blocked signals (the supervisor blocks SIGINT/SIGTERM to `sigwait` them),
/// * runs in its own process group, so Ctrl-C reaches only the supervisor, which then stops
///   the run in order.
pub fn spawn_child(mut cmd: Command, stdout_piped: bool) -> std::io::Result<Child> {
    // SAFETY: getpid has no preconditions.
    let parent = unsafe { libc::getpid() };
    cmd.stdin(Stdio::null());
    if stdout_piped {
        cmd.stdout(Stdio::piped());
    }
    cmd.process_group(0);
    // SAFETY: the closure only makes async-signal-safe system calls (prctl, getppid,
    // sigprocmask, close_range/fcntl, _exit), as required between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong);
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            let mut set: libc::sigset_t = std::mem::zeroed();
            libc::sigemptyset(&mut set);
            libc::pthread_sigmask(libc::SIG_SETMASK, &set, std::ptr::null_mut());
            const CLOSE_RANGE_CLOEXEC: libc::c_uint = 4;
            if libc::syscall(
                libc::SYS_close_range,
                3 as libc::c_uint,
                libc::c_uint::MAX,
                CLOSE_RANGE_CLOEXEC,
            ) != 0
            {
                for fd in 3..4096 {
                    libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC);
                }
            }
            Ok(())
        });
    }
    cmd.spawn()
}

/// How a reaped child ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExitKind {
    Code(i32),
    Signal(i32),
}

impl ExitKind {
    pub fn from_wait_status(status: libc::c_int) -> Self {
        if libc::WIFSIGNALED(status) {
            ExitKind::Signal(libc::WTERMSIG(status))
        } else {
            ExitKind::Code(libc::WEXITSTATUS(status))
        }
    }

    pub fn is_clean(&self) -> bool {
        *self == ExitKind::Code(0)
    }
}

impl std::fmt::Display for ExitKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ExitKind::Code(c) => write!(f, "exit {c}"),
            ExitKind::Signal(s) => write!(f, "signal {s} ({})", signal_name(*s)),
        }
    }
}

pub fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGSTOP => "SIGSTOP",
        libc::SIGCONT => "SIGCONT",
        _ => "signal",
    }
}

/// Sends `sig` to one process, by pid (never by name).
pub fn signal(pid: i32, sig: i32) -> bool {
    // SAFETY: kill with a specific positive pid.
    pid > 0 && unsafe { libc::kill(pid, sig) } == 0
}
