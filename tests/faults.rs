//! Fault injection and supervision: kills, hangs, SIGTERM, restart limits, world death.
//! Each run is under the watchdog; each checks that nothing of the run is left behind.

use std::time::Duration;

use crate::util::{
    EventLine, RunEvent, TempDir, count, events, run_root, run_with_watchdog, shm_files_of_run,
    summary, text,
};

const T: Duration = Duration::from_secs(120);

fn plan(dir: &TempDir, body: &str) -> String {
    let p = dir.join("plan.toml");
    std::fs::write(&p, body).unwrap();
    p.to_str().unwrap().to_string()
}

fn run(dir: &TempDir, extra: &[&str]) -> (std::process::Output, serde_json::Value, Vec<EventLine>) {
    let out_dir = dir.join("r");
    let mut args = vec!["run", "--quiet", "--out", out_dir.to_str().unwrap()];
    args.extend_from_slice(extra);
    let out = run_with_watchdog(&args, T);
    let s = summary(&out_dir);
    let events = events(&out_dir);
    if let Some(id) = s["run_id"].as_str() {
        assert_eq!(
            shm_files_of_run(id),
            Vec::<String>::new(),
            "shared memory left behind"
        );
        assert!(!run_root().join(id).exists(), "run directory left behind");
    }
    (out, s, events)
}

#[test]
fn a_killed_agent_is_detected_restarted_and_rejoins() {
    let dir = TempDir::new("kill");
    let p = plan(
        &dir,
        "restart = \"on-failure\"\n[[fault]]\nat_s = 2.0\naction = \"kill\"\ntarget = \"agent:1\"\n",
    );
    let (out, s, events) = run(
        &dir,
        &[
            "--agents",
            "4",
            "--duration",
            "12",
            "--realtime-factor",
            "5",
            "--faults",
            &p,
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let f = &s["faults"][0];
    assert_eq!(f["action"], "kill");
    assert_eq!(f["target"], "agent:1");
    assert_eq!(f["detected"], true);
    assert_eq!(f["detected_by"], "reaped");
    assert_eq!(f["restarted"], true);
    assert!(f["rejoin_ms"].as_f64().is_some(), "{f}");
    assert_eq!(s["processes"]["restarted"], 1);
    assert_eq!(s["processes"]["killed"], 1);
    assert_eq!(s["processes"]["spawned"], 6);
    // Paced (12 sim-s at 5x): the restart has seconds of wall time to rejoin even on a
    // loaded machine; nothing here asserts a wall-clock bound.
    for (what, n) in [
        (
            "fault",
            count(&events, |e| matches!(e, RunEvent::Fault { .. })),
        ),
        (
            "detected",
            count(&events, |e| matches!(e, RunEvent::Detected { .. })),
        ),
        (
            "restart",
            count(&events, |e| matches!(e, RunEvent::Restart { .. })),
        ),
        (
            "rejoin",
            count(&events, |e| matches!(e, RunEvent::Rejoin { .. })),
        ),
    ] {
        assert_eq!(n, 1, "{what} in events.jsonl: {events:#?}");
    }
}

#[test]
fn a_hung_agent_is_found_by_missed_ticks_and_rejoins_after_sigcont() {
    let dir = TempDir::new("hang");
    let p = plan(
        &dir,
        "[[fault]]\nat_s = 1.0\naction = \"hang\"\ntarget = \"agent:2\"\nduration_s = 2.0\n",
    );
    let (out, s, _) = run(
        &dir,
        &[
            "--agents",
            "4",
            "--duration",
            "6",
            "--realtime-factor",
            "3",
            "--faults",
            &p,
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let f = &s["faults"][0];
    assert_eq!(f["detected"], true, "{f}");
    assert_eq!(f["detected_by"], "missed-deadline");
    assert!(
        f["rejoin_ms"].as_f64().is_some(),
        "it answered again after SIGCONT: {f}"
    );
    // One miss: after it the hung agent is not waited for until it answers again.
    assert_eq!(s["deadline_misses"], 1);
    assert_eq!(s["ticks"], 60, "the hang did not stall the run");
}

#[test]
fn sigterm_ends_an_agent_cleanly_and_on_failure_leaves_it_down() {
    let dir = TempDir::new("term");
    let p = plan(
        &dir,
        "restart = \"on-failure\"\n[[fault]]\nat_s = 1.0\naction = \"term\"\ntarget = \"agent:0\"\n",
    );
    let (out, s, _) = run(&dir, &["--agents", "3", "--duration", "3", "--faults", &p]);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s["faults"][0]["detected"], true);
    assert_eq!(
        s["faults"][0]["restarted"], false,
        "a clean exit is not a failure"
    );
    assert_eq!(s["processes"]["restarted"], 0);
    assert_eq!(s["processes"]["exited_clean"], 4);
}

#[test]
fn an_agent_that_ignores_sigterm_is_killed_after_the_grace_and_the_run_goes_on() {
    let dir = TempDir::new("ignterm");
    let p = plan(
        &dir,
        "[[fault]]\nat_s = 1.0\naction = \"term\"\ntarget = \"agent:1\"\n",
    );
    let (out, s, events) = run(
        &dir,
        &[
            "--agents",
            "3",
            "--duration",
            "3",
            "--faults",
            &p,
            "--agent-fixture",
            "1=ignore-term",
        ],
    );
    assert_eq!(
        count(&events, |e| matches!(
            e,
            RunEvent::TermTimeout { id: 1, .. }
        )),
        1,
        "{events:#?}"
    );
    assert!(out.status.success(), "{}", text(&out));
    let f = &s["faults"][0];
    assert_eq!(f["detected"], true, "{f}");
    assert!(
        f["detect_ms"].as_f64().unwrap() >= 2000.0,
        "killed only after the 2 s grace: {f}"
    );
    assert_eq!(s["processes"]["killed"], 1);
    assert_eq!(s["ticks"], 30);
}

#[test]
fn the_restart_intensity_limit_leaves_a_crashing_agent_down() {
    let dir = TempDir::new("limit");
    let p = plan(
        &dir,
        "restart = \"always\"\nrestart_delay_s = 0.1\nmax_restarts = 3\nrestart_window_s = 60.0\n",
    );
    let (out, s, events) = run(
        &dir,
        &[
            "--agents",
            "3",
            "--duration",
            "5",
            "--realtime-factor",
            "2",
            "--faults",
            &p,
            "--agent-fixture",
            "2=crash-at-start",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s["processes"]["restarted"], 3);
    assert_eq!(
        count(&events, |e| matches!(
            e,
            RunEvent::RestartLimit { id: 2, .. }
        )),
        1,
        "{events:#?}"
    );
}

#[test]
fn a_dead_world_stops_the_run_with_a_clear_error_and_a_partial_summary() {
    let dir = TempDir::new("world");
    let p = plan(
        &dir,
        "[[fault]]\nat_s = 2.0\naction = \"kill\"\ntarget = \"world\"\n",
    );
    let (out, s, events) = run(&dir, &["--agents", "3", "--duration", "10", "--faults", &p]);
    assert!(!out.status.success(), "a run whose world died must fail");
    assert!(text(&out).contains("world process died"), "{}", text(&out));
    assert_eq!(s["completed"], false);
    assert_eq!(s["end_reason"], "world-died");
    assert_eq!(s["ticks"], 20, "everything up to the last completed tick");
    assert_eq!(s["faults"][0]["detected"], true);
    assert_eq!(
        count(&events, |e| matches!(e, RunEvent::WorldDied { .. })),
        1,
        "{events:#?}"
    );
}

/// A soak: hundreds of random kills with restarts; nothing may leak. Run with
/// `cargo test --workspace -- --ignored soak` (about half a minute: 310 sim-s at 10x).
#[test]
#[ignore]
fn soak_hundreds_of_random_kills_leak_nothing() {
    soak(&[]);
}

/// The soak on the semaphore wake path (`--wake semaphore`): nothing leaks there either, and
/// it flies the datagram soak's trajectories.
#[test]
#[ignore]
fn soak_on_the_semaphore_path_leaks_nothing_and_matches_the_datagram_hash() {
    let datagram = soak(&[]);
    let semaphore = soak(&["--wake", "semaphore"]);
    assert_eq!(
        datagram["trajectory_sha256"], semaphore["trajectory_sha256"],
        "the same kills, the same trajectories"
    );
}

/// Runs the soak with `extra` flags; returns its summary.
fn soak(extra: &[&str]) -> serde_json::Value {
    let dir = TempDir::new("soak");
    let p = plan(
        &dir,
        "restart = \"always\"\nrestart_delay_s = 0.1\nmax_restarts = 1000\n\
         [[fault]]\nat_s = 1.0\naction = \"kill\"\ntarget = \"agent:random\"\ncount = 300\nevery_s = 1.0\n",
    );
    let fds_before = std::fs::read_dir("/proc/self/fd").unwrap().count();
    let mut args = vec![
        "--agents",
        "10",
        "--duration",
        "310",
        "--preset",
        "paper-track-static",
        "--realtime-factor",
        "10",
        "--faults",
        &p,
    ];
    args.extend_from_slice(extra);
    let (out, s, _) = run(&dir, &args);
    assert!(out.status.success(), "{}", text(&out));
    let faults = s["faults"].as_array().unwrap();
    assert_eq!(faults.len(), 300);
    // A random target still restarting (0.1 s of sim time) is skipped, decided by sim time.
    let landed: Vec<_> = faults.iter().filter(|f| !f["pid"].is_null()).collect();
    assert!(
        landed.len() >= 290,
        "only {} of 300 kills landed",
        landed.len()
    );
    assert!(
        landed.iter().all(|f| f["detected"] == true),
        "every kill that landed was detected"
    );
    assert_eq!(
        s["processes"]["restarted"].as_u64().unwrap(),
        landed.len() as u64
    );
    assert_eq!(
        s["processes"]["spawned"].as_u64().unwrap(),
        11 + landed.len() as u64
    );
    assert_eq!(
        std::fs::read_dir("/proc/self/fd").unwrap().count(),
        fds_before,
        "fds leaked"
    );
    let run_id = s["run_id"].as_str().unwrap();
    let stray = std::fs::read_dir("/proc")
        .unwrap()
        .flatten()
        .filter(|e| {
            std::fs::read(e.path().join("cmdline"))
                .is_ok_and(|c| String::from_utf8_lossy(&c).contains(run_id))
        })
        .count();
    assert_eq!(stray, 0, "processes of the run left behind");
    eprintln!(
        "soak {extra:?}: {} kills, spawned {}, killed {}, deadline misses {}",
        faults.len(),
        s["processes"]["spawned"],
        s["processes"]["killed"],
        s["deadline_misses"]
    );
    s
}

#[test]
fn an_agent_that_hangs_after_connecting_costs_one_deadline_not_one_per_tick() {
    let dir = TempDir::new("hanginit");
    let (out, s, _) = run(
        &dir,
        &[
            "--agents",
            "3",
            "--duration",
            "3",
            "--agent-fixture",
            "1=hang-after-init",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(s["ticks"], 30);
    assert_eq!(s["deadline_misses"], 1);
}

/// The issue's experiment: ten random kills every 3 sim-s from 5 s, one SIGTERM and a hang,
/// restarts on failure. A fault plan with a seed is a reproducible experiment: two ipc runs
/// and one in-process run give one trajectory hash (and it differs from the fault-free run).
#[test]
fn a_fault_plan_replays_bit_for_bit_over_ipc_and_in_process() {
    let dir = TempDir::new("replay");
    let p = plan(
        &dir,
        "restart = \"on-failure\"\nrestart_delay_s = 0.5\n\
         [[fault]]\nat_s = 5.0\naction = \"kill\"\ntarget = \"agent:random\"\ncount = 10\nevery_s = 3.0\n\
         [[fault]]\nat_s = 12.0\naction = \"term\"\ntarget = \"agent:2\"\n\
         [[fault]]\nat_s = 20.0\naction = \"hang\"\ntarget = \"agent:6\"\nduration_s = 4.0\n",
    );
    let mut hashes = Vec::new();
    for (name, transport, rtf) in [
        ("a", "ipc", "1000"),
        ("b", "ipc", "20"),
        ("c", "inproc", "1000"),
    ] {
        let out = dir.join(name);
        let o = run_with_watchdog(
            &[
                "run",
                "--quiet",
                "--no-plots",
                "--seed",
                "1",
                "--duration",
                "40",
                "--faults",
                &p,
                "--transport",
                transport,
                "--realtime-factor",
                rtf,
                "--out",
                out.to_str().unwrap(),
            ],
            T,
        );
        assert!(o.status.success(), "{}", text(&o));
        let s = summary(&out);
        let skipped = s["faults"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|f| f["skipped"] == true)
            .count();
        hashes.push((
            s["trajectory_sha256"].as_str().unwrap().to_string(),
            skipped,
        ));
    }
    assert_eq!(
        hashes[0], hashes[1],
        "ipc twice, at different paces: {hashes:?}"
    );
    assert_eq!(hashes[0], hashes[2], "ipc and in-process: {hashes:?}");
    let free = dir.join("free");
    let o = run_with_watchdog(
        &[
            "run",
            "--quiet",
            "--no-plots",
            "--seed",
            "1",
            "--duration",
            "40",
            "--transport",
            "inproc",
            "--out",
            free.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success());
    assert_ne!(
        summary(&free)["trajectory_sha256"].as_str().unwrap(),
        hashes[0].0
    );
}

/// A world SIGKILLed mid-run is restored from its last checkpoint by the supervisor, the
/// agents re-attach, and the run ends with the hash of the run that was never disturbed.
#[test]
fn a_killed_world_is_restored_and_the_run_ends_with_the_undisturbed_hash() {
    let dir = TempDir::new("worldrestore");
    let p = plan(
        &dir,
        "restart = \"on-failure\"\n[[fault]]\nat_s = 17.3\naction = \"kill\"\ntarget = \"world\"\n",
    );
    let (out, s, events) = run(&dir, &["--agents", "6", "--duration", "30", "--faults", &p]);
    assert!(out.status.success(), "{}", text(&out));
    let f = &s["faults"][0];
    assert_eq!(f["target"], "world");
    assert_eq!(f["detected"], true, "{f}");
    assert_eq!(f["restarted"], true, "{f}");
    assert!(f["rejoin_ms"].as_f64().is_some(), "recovery timed: {f}");
    assert_eq!(
        count(&events, |e| matches!(
            e,
            RunEvent::WorldRestored { epoch: 1 }
        )),
        1,
        "{events:#?}"
    );
    let free = dir.join("free");
    let o = run_with_watchdog(
        &[
            "run",
            "--quiet",
            "--no-plots",
            "--agents",
            "6",
            "--duration",
            "30",
            "--out",
            free.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success());
    assert_eq!(s["trajectory_sha256"], summary(&free)["trajectory_sha256"]);
    assert_eq!(s["ticks"], 300);
}

/// `--resume` continues an interrupted run (Ctrl-C; a SIGKILLed supervisor) from its last
/// checkpoint into the same directory: complete, the undisturbed hash, the same files.
#[test]
fn an_interrupted_run_resumes_to_the_same_hash_and_files() {
    use crate::util::{Guarded, ff};
    let dir = TempDir::new("resume");
    let free = dir.join("free");
    let o = run_with_watchdog(
        &[
            "run",
            "--quiet",
            "--no-plots",
            "--duration",
            "40",
            "--out",
            free.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success(), "{}", text(&o));
    for (name, sig) in [("int", libc::SIGINT), ("kill", libc::SIGKILL)] {
        let out = dir.join(name);
        let mut cmd = ff();
        cmd.args([
            "run",
            "--quiet",
            "--no-plots",
            "--duration",
            "40",
            "--realtime-factor",
            "20",
            "--out",
            out.to_str().unwrap(),
        ]);
        let g = Guarded::spawn(cmd);
        // Past the first checkpoints (every 5 sim-s; 20x: 0.25 s of wall time each).
        std::thread::sleep(std::time::Duration::from_millis(1200));
        // SAFETY: a signal to our own child, by pid.
        unsafe { libc::kill(g.pid(), sig) };
        let o = g.wait(T);
        assert!(
            !o.status.success(),
            "{name}: an interrupted run did not complete"
        );
        let o = run_with_watchdog(
            &[
                "run",
                "--quiet",
                "--no-plots",
                "--resume",
                out.to_str().unwrap(),
            ],
            T,
        );
        assert!(o.status.success(), "{name}: {}", text(&o));
        let s = summary(&out);
        assert_eq!(s["completed"], true, "{name}");
        assert_eq!(
            s["trajectory_sha256"],
            summary(&free)["trajectory_sha256"],
            "{name}"
        );
        for f in ["ticks.csv", "trajectories.csv"] {
            assert_eq!(
                std::fs::read(out.join(f)).unwrap(),
                std::fs::read(free.join(f)).unwrap(),
                "{name}: {f} written once, nothing lost"
            );
        }
        let o = run_with_watchdog(&["run", "--resume", out.to_str().unwrap()], T);
        assert!(
            !o.status.success() && text(&o).contains("nothing to resume"),
            "{}",
            text(&o)
        );
    }
}

/// A corrupt or foreign checkpoint is refused with a message that says so, never loaded.
#[test]
fn a_corrupt_or_foreign_checkpoint_is_refused() {
    let dir = TempDir::new("badckpt");
    let out = dir.join("r");
    let o = run_with_watchdog(
        &[
            "run",
            "--quiet",
            "--no-plots",
            "--duration",
            "12",
            "--transport",
            "inproc",
            "--out",
            out.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success());
    // Pretend it was interrupted, then damage its checkpoint.
    std::fs::remove_file(out.join("summary.json")).unwrap();
    let ck = out.join("checkpoint.ckpt");
    let mut bytes = std::fs::read(&ck).unwrap();
    let n = bytes.len();
    bytes[n - 3] ^= 0xff;
    std::fs::write(&ck, &bytes).unwrap();
    let o = run_with_watchdog(
        &[
            "run",
            "--quiet",
            "--no-plots",
            "--resume",
            out.to_str().unwrap(),
        ],
        T,
    );
    assert!(!o.status.success());
    assert!(text(&o).contains("corrupt checkpoint"), "{}", text(&o));
    // A checkpoint of another run (its scenario changed) is foreign.
    let scen = out.join("scenario.toml");
    let t = std::fs::read_to_string(&scen)
        .unwrap()
        .replace("seed = 1", "seed = 2");
    std::fs::write(&scen, t).unwrap();
    let o = run_with_watchdog(
        &[
            "run",
            "--quiet",
            "--no-plots",
            "--resume",
            out.to_str().unwrap(),
        ],
        T,
    );
    assert!(!o.status.success());
    assert!(
        text(&o).contains("another run") || text(&o).contains("corrupt"),
        "{}",
        text(&o)
    );
}

/// An agent program that cannot run (here: one that says why and exits 3) stops the run at
/// start with exit 1, its own last words and the path of its log; it used to fly the whole
/// run on the failsafe and exit 0. Each process's output is kept in `logs/`.
#[test]
fn an_agent_program_that_fails_at_start_stops_the_run_loudly() {
    let dir = TempDir::new("fail-loud");
    let (out, s, _) = run(
        &dir,
        &[
            "--agents",
            "3",
            "--duration",
            "600",
            "--agent-cmd",
            "sh -c 'echo cannot-import-numpy-42 >&2; exit 3'",
        ],
    );
    let all = text(&out);
    assert_eq!(out.status.code(), Some(1), "{all}");
    assert_eq!(s["end_reason"], "agent-failed", "{s}");
    assert_eq!(s["completed"], false);
    assert!(all.contains("exited with status 3"), "{all}");
    assert!(all.contains("cannot-import-numpy-42"), "{all}");
    assert!(all.contains("logs/agent-"), "{all}");
    let logs: Vec<String> = (0..3)
        .filter_map(|id| std::fs::read_to_string(dir.join(&format!("r/logs/agent-{id}.log"))).ok())
        .collect();
    assert!(
        logs.iter().any(|l| l.contains("cannot-import-numpy-42")),
        "{logs:?}"
    );

    // A healthy run keeps the world's log and every agent's, each opened by its header.
    let dir = TempDir::new("logs");
    let (out, _, _) = run(&dir, &["--agents", "2", "--duration", "2"]);
    assert!(out.status.success(), "{}", text(&out));
    for f in ["world.log", "agent-0.log", "agent-1.log"] {
        let l = std::fs::read_to_string(dir.join(&format!("r/logs/{f}"))).unwrap();
        assert!(l.starts_with("--- "), "{f}: {l}");
    }
}

/// A program or script that does not exist is refused before anything starts, saying where a
/// relative path is taken from (the current directory) and that a bare name is looked for in
/// PATH; no run directory is left.
#[test]
fn a_missing_agent_program_is_refused_before_the_run_starts() {
    let dir = TempDir::new("missing-program");
    for (cmd, says) in [
        ("python3 nonexistent-law.py", "current directory"),
        ("no-such-program-firefleet --x", "in PATH"),
        ("./nope.sh", "current directory"),
    ] {
        let out_dir = dir.join("r");
        let out = run_with_watchdog(
            &[
                "run",
                "--agents",
                "2",
                "--agent-cmd",
                cmd,
                "--out",
                out_dir.to_str().unwrap(),
            ],
            T,
        );
        let all = text(&out);
        assert_eq!(out.status.code(), Some(1), "{cmd}: {all}");
        assert!(
            all.contains("--agent-cmd") && all.contains(says),
            "{cmd}: {all}"
        );
        assert!(!out_dir.exists(), "{cmd}: a run directory was left");
    }
}
