//! Every child's output, kept in the run directory: `logs/world.log` (the world's stderr; its
//! stdout is the event pipe) and `logs/agent-ID.log` (an agent's stdout and stderr, every
//! incarnation appended under a header line), as dora keeps one log per node. Each line also
//! goes on to the supervisor's stderr, as before. A file stops growing at its cap (a chatty
//! or hostile agent cannot fill the disk); what the run says when an agent fails at start is
//! the tail of its file.

use std::fs::{File, OpenOptions};
use std::io::{self, BufRead, BufReader, Read, Seek, SeekFrom, Write};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The run directory's folder of logs.
pub const LOGS_DIR: &str = "logs";
/// Cap of one agent's log over all its incarnations.
pub const MAX_AGENT_LOG_BYTES: u64 = 256 * 1024;
/// Cap of the world's log over all its epochs.
pub const MAX_WORLD_LOG_BYTES: u64 = 4 * 1024 * 1024;
/// Longest line kept whole (a longer one is cut there, the rest dropped).
const MAX_LINE_BYTES: u64 = 4096;
/// Stack of a pump thread: it only copies lines (a run of 1000 agents has 1000 of them).
const PUMP_STACK_BYTES: usize = 64 * 1024;

/// `logs/agent-ID.log` of `dir`.
pub fn agent_log(dir: &Path, id: usize) -> PathBuf {
    dir.join(LOGS_DIR).join(format!("agent-{id}.log"))
}

/// `logs/world.log` of `dir`.
pub fn world_log(dir: &Path) -> PathBuf {
    dir.join(LOGS_DIR).join("world.log")
}

/// Opens `path` for appending (created 0644 with its folder; a link is refused).
fn open_log(path: &Path) -> io::Result<File> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d)?;
    }
    OpenOptions::new()
        .create(true)
        .append(true)
        .mode(0o644)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
        .open(path)
}

/// Copies `from` (a child's pipe) line by line into `path` (after `header`) and on to this
/// process's stderr, in a thread that ends at the pipe's EOF (the child and everything it
/// started have closed it). The file takes at most `cap` bytes in all, with one line saying
/// where it was cut.
pub fn pump(
    from: impl Read + Send + 'static,
    path: PathBuf,
    header: String,
    cap: u64,
) -> io::Result<JoinHandle<()>> {
    let mut file = open_log(&path)?;
    let mut written = file.metadata().map(|m| m.len()).unwrap_or(0);
    if written < cap {
        let _ = file.write_all(header.as_bytes());
        written += header.len() as u64;
    }
    std::thread::Builder::new()
        .name("log-pump".into())
        .stack_size(PUMP_STACK_BYTES)
        .spawn(move || {
            let mut r = BufReader::new(from);
            let mut line = Vec::with_capacity(256);
            let mut capped = written >= cap;
            loop {
                line.clear();
                match (&mut r).take(MAX_LINE_BYTES).read_until(b'\n', &mut line) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {}
                }
                if line.last() != Some(&b'\n') {
                    // Cut at the cap, or the last line without its newline: drop the rest.
                    let mut rest = Vec::new();
                    let _ = (&mut r).take(1 << 20).read_until(b'\n', &mut rest);
                    line.push(b'\n');
                }
                let _ = io::stderr().write_all(&line);
                if capped {
                    continue;
                }
                if written + line.len() as u64 > cap {
                    let _ = writeln!(
                        file,
                        "[firefleet: this log stops at {cap} bytes; the rest went only to the terminal]"
                    );
                    capped = true;
                    continue;
                }
                let _ = file.write_all(&line);
                written += line.len() as u64;
            }
        })
}

/// Waits up to `limit` for `h` to end (a child's pipe reaches EOF a moment after the child
/// is reaped); true if it did.
pub fn wait_for(h: &JoinHandle<()>, limit: Duration) -> bool {
    let until = Instant::now() + limit;
    while !h.is_finished() {
        if Instant::now() >= until {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    true
}

/// The last `lines` lines of `path` (read from at most its last 16 KiB), lossy UTF-8.
pub fn tail(path: &Path, lines: usize) -> Vec<String> {
    let Ok(mut f) = firefleet_common::bounded::open_regular(path, u64::MAX) else {
        return Vec::new();
    };
    let len = f.metadata().map(|m| m.len()).unwrap_or(0);
    let from = len.saturating_sub(16 * 1024);
    if f.seek(SeekFrom::Start(from)).is_err() {
        return Vec::new();
    }
    let mut buf = Vec::new();
    let _ = f.take(16 * 1024).read_to_end(&mut buf);
    let text = String::from_utf8_lossy(&buf);
    let all: Vec<&str> = text.lines().collect();
    let skip = usize::from(from > 0); // a first line cut in the middle
    let start = all.len().saturating_sub(lines).max(skip.min(all.len()));
    all[start..].iter().map(|l| l.to_string()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(tag: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("ff-logs-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        p
    }

    #[test]
    fn a_log_keeps_lines_to_its_cap_and_says_where_it_stops() {
        let d = tmp("cap");
        let path = agent_log(&d, 3);
        let text: String = (0..100).map(|i| format!("line {i}\n")).collect();
        let h = pump(
            io::Cursor::new(text.into_bytes()),
            path.clone(),
            "--- a\n".into(),
            200,
        )
        .unwrap();
        assert!(wait_for(&h, Duration::from_secs(5)));
        let got = std::fs::read_to_string(&path).unwrap();
        assert!(got.starts_with("--- a\nline 0\n"), "{got}");
        assert!(got.len() < 300, "{}", got.len());
        assert!(
            got.trim_end()
                .ends_with("the rest went only to the terminal]"),
            "{got}"
        );
        // A second incarnation appends, and finds the cap already reached.
        let h = pump(
            io::Cursor::new(b"more\n".to_vec()),
            path.clone(),
            "--- b\n".into(),
            200,
        )
        .unwrap();
        assert!(wait_for(&h, Duration::from_secs(5)));
        assert!(!std::fs::read_to_string(&path).unwrap().contains("more"));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn the_tail_is_the_last_lines() {
        let d = tmp("tail");
        let path = world_log(&d);
        let h = pump(
            io::Cursor::new(b"a\nb\nc\nno newline".to_vec()),
            path.clone(),
            String::new(),
            1 << 20,
        )
        .unwrap();
        assert!(wait_for(&h, Duration::from_secs(5)));
        assert_eq!(tail(&path, 2), vec!["c", "no newline"]);
        assert!(tail(&d.join("nothing"), 2).is_empty());
        let _ = std::fs::remove_dir_all(&d);
    }
}
