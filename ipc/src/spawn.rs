//! Starting child processes so that they can never outlive the supervisor, never inherit
//! its iceoryx2 file descriptors (they are not close-on-exec), and never see the terminal's
//! Ctrl-C directly; and signalling them by pidfd, never by a pid that may have been reused.

use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};

/// Spawns `cmd` as a child that
/// * dies by SIGKILL when the supervisor dies (`PR_SET_PDEATHSIG`, checked against a race
///   with the supervisor dying before the call),
/// * gets every inherited fd above stderr marked close-on-exec (iceoryx2's fds are not
///   close-on-exec: `docs/design.md` §2, hazards),
/// * starts with no blocked signals (the supervisor blocks SIGINT/SIGTERM to `sigwait` them),
/// * runs in its own process group, so Ctrl-C reaches only the supervisor, which then stops
///   the run in order.
pub fn spawn_child(cmd: Command, stdout_piped: bool) -> std::io::Result<Child> {
    spawn_child_with(cmd, stdout_piped, None)
}

/// The descriptor an agent reads its token from ([`secret_pipe`], `docs/protocol.md` §1).
pub const TOKEN_FD: i32 = 3;

/// A pipe holding `secret` (one decimal line) for a child to read once on [`TOKEN_FD`]: the
/// read end to hand to [`spawn_child_with`]. Unlike the environment (`/proc/PID/environ`,
/// readable by every process of the user for the process's whole life), a pipe's bytes are
/// gone once read. Small enough for the pipe's buffer, so writing it never blocks.
pub fn secret_pipe(secret: u64) -> std::io::Result<std::os::fd::OwnedFd> {
    use std::io::Write;
    use std::os::fd::FromRawFd;
    let mut fds = [0; 2];
    // SAFETY: pipe2 writes two fresh descriptors into the array.
    if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: both are fresh descriptors owned by nobody else.
    let (r, w) = unsafe {
        (
            std::os::fd::OwnedFd::from_raw_fd(fds[0]),
            std::os::fd::OwnedFd::from_raw_fd(fds[1]),
        )
    };
    std::fs::File::from(w).write_all(format!("{secret}\n").as_bytes())?;
    Ok(r)
}

/// [`spawn_child`], handing `pass` (if any) to the child as [`TOKEN_FD`]: the only inherited
/// descriptor above stderr.
pub fn spawn_child_with(
    mut cmd: Command,
    stdout_piped: bool,
    pass: Option<&std::os::fd::OwnedFd>,
) -> std::io::Result<Child> {
    use std::os::fd::AsRawFd;
    let pass = pass.map(|f| f.as_raw_fd());
    // SAFETY: getpid has no preconditions.
    let parent = unsafe { libc::getpid() };
    cmd.stdin(Stdio::null());
    if stdout_piped {
        cmd.stdout(Stdio::piped());
    }
    cmd.process_group(0);
    // SAFETY: the closure only makes async-signal-safe system calls (prctl, getppid,
    // sigprocmask, close_range/fcntl, dup2, _exit), as required between fork and exec.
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
            if let Some(fd) = pass {
                // dup2 onto a different number clears close-on-exec on the copy; onto itself
                // it does nothing, so clear it by hand.
                if fd == TOKEN_FD {
                    libc::fcntl(fd, libc::F_SETFD, 0);
                } else if libc::dup2(fd, TOKEN_FD) < 0 {
                    libc::_exit(1);
                }
            }
            Ok(())
        });
    }
    cmd.spawn()
}

/// Waits for `child` and says how it ended (a failed wait counts as exit code -1).
pub fn wait_exit(child: &mut Child) -> firefleet_common::supervisor_to_world::ExitKind {
    use firefleet_common::supervisor_to_world::ExitKind;
    use std::os::unix::process::ExitStatusExt;
    match child.wait() {
        Ok(st) => match st.signal() {
            Some(s) => ExitKind::Signal(s),
            None => ExitKind::Code(st.code().unwrap_or(-1)),
        },
        Err(_) => ExitKind::Code(-1),
    }
}

/// A child's pidfd: signals go to exactly that process, never to a pid the kernel has
/// reused after the child was reaped (`pidfd_send_signal` answers ESRCH instead).
pub struct Pidfd(std::os::fd::OwnedFd);

impl Pidfd {
    pub fn open(pid: i32) -> std::io::Result<Self> {
        use std::os::fd::FromRawFd;
        // SAFETY: pidfd_open with a pid and no flags; the fd returned is ours to own.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid, 0) };
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // SAFETY: a fresh fd from the kernel, owned by nobody else.
        Ok(Pidfd(unsafe {
            std::os::fd::OwnedFd::from_raw_fd(fd as i32)
        }))
    }

    /// Sends `sig`; false if the process is gone.
    pub fn signal(&self, sig: i32) -> bool {
        use std::os::fd::AsRawFd;
        // SAFETY: pidfd_send_signal on our own pidfd, no siginfo, no flags.
        unsafe {
            libc::syscall(
                libc::SYS_pidfd_send_signal,
                self.0.as_raw_fd(),
                sig,
                std::ptr::null::<libc::siginfo_t>(),
                0,
            ) == 0
        }
    }
}

/// The state letter of `/proc/PID/stat` (`R`, `S`, `T`, `Z`, …), if the process exists.
pub fn proc_state(pid: i32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat.rfind(')')
        .and_then(|i| stat[i + 1..].split_whitespace().next())
        .and_then(|s| s.chars().next())
}

/// Sends `sig` to `pid` by number. Only for the bench's Ctrl-C forwarding to its own live
/// children; a run signals its children by [`Pidfd`].
pub fn signal_pid(pid: i32, sig: i32) -> bool {
    // SAFETY: kill with a specific positive pid.
    pid > 0 && unsafe { libc::kill(pid, sig) } == 0
}
