//! `firefleet top` in a real terminal (tmux): attached to a running ipc run it shows one row
//! per agent with its pid; q leaves it without touching the run; when the run ends top says
//! how and keeps its last state on the screen until q. tmux (the Debian package) is installed when missing.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use crate::util::{Guarded, TempDir, children_of, debian_tool, ff, summary, text};

const T: Duration = Duration::from_secs(120);

/// A tmux session, killed when dropped (also when the test fails).
struct Session {
    tmux: std::path::PathBuf,
    name: String,
}

impl Session {
    fn start(tmux: &Path, name: &str, cmd: &str) -> Self {
        let ok = Command::new(tmux)
            .args([
                "new-session",
                "-d",
                "-s",
                name,
                "-x",
                "200",
                "-y",
                "60",
                cmd,
            ])
            .status()
            .unwrap()
            .success();
        assert!(ok, "tmux new-session");
        Session {
            tmux: tmux.to_owned(),
            name: name.to_string(),
        }
    }

    fn screen(&self) -> String {
        let out = Command::new(&self.tmux)
            .args(["capture-pane", "-p", "-t", &self.name])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).to_string()
    }

    fn keys(&self, k: &str) {
        let _ = Command::new(&self.tmux)
            .args(["send-keys", "-t", &self.name, k])
            .status();
    }

    fn alive(&self) -> bool {
        Command::new(&self.tmux)
            .args(["has-session", "-t", &self.name])
            .output()
            .map(|o| o.status.success())
            .unwrap_or(false)
    }

    /// Waits until `pred(screen)` holds or the time is up; returns the last screen.
    fn wait_for(&self, timeout: Duration, pred: impl Fn(&str) -> bool) -> String {
        let t0 = Instant::now();
        loop {
            let s = self.screen();
            if pred(&s) || t0.elapsed() > timeout {
                return s;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        let _ = Command::new(&self.tmux)
            .args(["kill-session", "-t", &self.name])
            .output();
    }
}

#[test]
fn top_shows_every_agent_of_a_running_run_and_leaves_it_untouched() {
    let Some(tmux) = debian_tool("tmux", "tmux") else {
        return;
    };
    let dir = TempDir::new("top");
    let out = dir.join("r");
    let mut cmd = ff();
    cmd.args([
        "run",
        "--quiet",
        "--no-plots",
        "--agents",
        "6",
        "--seed",
        "2",
        "--duration",
        "20",
        "--realtime-factor",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    let run = Guarded::spawn(cmd);
    // The agents' pids, from the process tree.
    let t0 = Instant::now();
    let mut agents = Vec::new();
    while t0.elapsed() < Duration::from_secs(30) && agents.len() < 6 {
        agents = children_of(run.pid())
            .into_iter()
            .filter(|(_, c)| c.contains(" agent "))
            .map(|(p, _)| p)
            .collect();
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(agents.len(), 6, "the run's agents");
    let name = format!("fftop-{}", std::process::id());
    let exe = env!("CARGO_BIN_EXE_firefleet");
    let s = Session::start(&tmux, &name, &format!("{exe} top {}", out.display()));
    let screen = s.wait_for(Duration::from_secs(15), |sc| {
        agents.iter().all(|p| sc.contains(&p.to_string()))
    });
    for p in &agents {
        assert!(
            screen.contains(&p.to_string()),
            "pid {p} not shown:\n{screen}"
        );
    }
    assert!(
        screen.contains("running") && screen.contains("agents"),
        "{screen}"
    );
    // Leaving top leaves the run alone.
    s.keys("q");
    let t1 = Instant::now();
    while s.alive() && t1.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(!s.alive(), "q did not leave top");
    let o = run.wait(T);
    assert!(
        o.status.success(),
        "the run went on to its end: {}",
        text(&o)
    );
    assert_eq!(summary(&out)["completed"], true);
}

#[test]
fn top_follows_a_run_to_its_end_and_says_how_it_ended() {
    let Some(tmux) = debian_tool("tmux", "tmux") else {
        return;
    };
    let dir = TempDir::new("topend");
    let out = dir.join("r");
    let mut cmd = ff();
    cmd.args([
        "run",
        "--quiet",
        "--no-plots",
        "--agents",
        "3",
        "--duration",
        "6",
        "--realtime-factor",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    let run = Guarded::spawn(cmd);
    let t0 = Instant::now();
    while !out.join("status.json").exists() && t0.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let name = format!("fftopend-{}", std::process::id());
    let exe = env!("CARGO_BIN_EXE_firefleet");
    // Keep the pane after top exits, to read what it said last.
    let s = Session::start(
        &tmux,
        &name,
        &format!("{exe} top {}; echo TOP-EXITED $?; sleep 30", out.display()),
    );
    // The run's end stays on the screen (its last numbers) until the user leaves.
    let screen = s.wait_for(Duration::from_secs(40), |sc| sc.contains("last state"));
    assert!(screen.contains("ended: duration"), "{screen}");
    std::thread::sleep(Duration::from_millis(600));
    assert!(!s.screen().contains("TOP-EXITED"), "top left by itself");
    s.keys("q");
    let screen = s.wait_for(Duration::from_secs(20), |sc| sc.contains("TOP-EXITED"));
    assert!(screen.contains("TOP-EXITED 0"), "{screen}");
    assert!(screen.contains("ended: duration"), "{screen}");
    let o = run.wait(T);
    assert!(o.status.success(), "{}", text(&o));
    // Nothing to attach to once the run is over: a clear error, not a hang.
    let o = crate::util::run_with_watchdog(&["top", out.to_str().unwrap()], T);
    assert!(
        !o.status.success() && text(&o).contains("has ended"),
        "{}",
        text(&o)
    );
}

/// `status.json` (what top shows) carries each UAV's tank on a world with finite tanks.
#[test]
fn the_status_carries_each_uavs_tank() {
    let dir = TempDir::new("toptank");
    let out = dir.join("r");
    let mut cmd = ff();
    cmd.args([
        "run",
        "--quiet",
        "--no-plots",
        "--preset",
        "hard-tanks-small",
        "--duration",
        "20",
        "--realtime-factor",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    let run = Guarded::spawn(cmd);
    let t0 = Instant::now();
    let mut tanks = None;
    while tanks.is_none() && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(100));
        let Ok(text) = std::fs::read_to_string(out.join("status.json")) else {
            continue;
        };
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
            continue;
        };
        let t: Vec<f64> = v["agents"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|a| a["tank_cells"].as_f64())
            .collect();
        if t.len() == 8 {
            tanks = Some(t);
        }
    }
    let tanks = tanks.expect("no tank in status.json");
    assert!(tanks.iter().all(|t| *t >= 0.0), "{tanks:?}");
    let o = run.wait(T);
    assert!(o.status.success(), "{}", text(&o));
}
