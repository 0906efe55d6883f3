//! The swarm as real processes over iceoryx2.

use std::time::{Duration, Instant};

use crate::util::{
    Guarded, TempDir, alive, children_of, ff, run_id_of_world, run_root, run_with_watchdog,
    shm_files_of_run, summary, text,
};

const T: Duration = Duration::from_secs(120);

fn out_arg(dir: &TempDir, name: &str) -> String {
    dir.join(name).to_str().unwrap().to_string()
}

#[test]
fn an_ipc_run_is_one_process_per_agent_plus_the_world() {
    let dir = TempDir::new("procs");
    let mut cmd = ff();
    // Paced so there is time to look at the process tree.
    cmd.args([
        "run",
        "--agents",
        "6",
        "--duration",
        "4",
        "--realtime-factor",
        "4",
        "--quiet",
        "--out",
        &out_arg(&dir, "r"),
    ]);
    let run = Guarded::spawn(cmd);
    let sup = run.pid();
    let t0 = Instant::now();
    let mut seen = std::collections::BTreeMap::new();
    while t0.elapsed() < Duration::from_secs(30) && alive(sup) {
        for (pid, cmdline) in children_of(sup) {
            // A zombie (exited, not yet reaped) has an empty command line: keep what we saw.
            if !cmdline.is_empty() {
                seen.insert(pid, cmdline);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = run.wait(T);
    assert!(out.status.success(), "{}", text(&out));
    let worlds = seen.values().filter(|c| c.contains(" world ")).count();
    let agents = seen.values().filter(|c| c.contains(" agent ")).count();
    assert_eq!((worlds, agents), (1, 6), "{seen:#?}");
    let s = summary(&dir.join("r"));
    assert_eq!(s["transport"], "ipc");
    assert_eq!(s["processes"]["spawned"], 7);
    assert_eq!(s["processes"]["exited_clean"], 7);
    for pid in seen.keys() {
        assert!(!alive(*pid), "child {pid} outlived the run");
    }
}

#[test]
fn ipc_and_inproc_give_bit_identical_trajectories() {
    let dir = TempDir::new("same");
    let a = run_with_watchdog(
        &[
            "run",
            "--agents",
            "10",
            "--seed",
            "3",
            "--duration",
            "30",
            "--quiet",
            "--out",
            &out_arg(&dir, "ipc"),
        ],
        T,
    );
    assert!(a.status.success(), "{}", text(&a));
    let b = run_with_watchdog(
        &[
            "run",
            "--agents",
            "10",
            "--seed",
            "3",
            "--duration",
            "30",
            "--quiet",
            "--transport",
            "inproc",
            "--out",
            &out_arg(&dir, "inproc"),
        ],
        T,
    );
    assert!(b.status.success(), "{}", text(&b));
    let (sa, sb) = (summary(&dir.join("ipc")), summary(&dir.join("inproc")));
    assert_eq!(
        sa["deadline_misses"], 0,
        "a fault-free run missed no deadline"
    );
    assert_eq!(
        sa["trajectory_sha256"], sb["trajectory_sha256"],
        "reproduce with --seed 3"
    );
    assert_eq!(sa["ticks"], sb["ticks"]);
}

#[test]
fn two_concurrent_runs_with_one_seed_are_isolated_and_identical() {
    let dir = TempDir::new("conc");
    let mk = |name: &str| {
        let mut c = ff();
        c.args([
            "run",
            "--agents",
            "8",
            "--seed",
            "5",
            "--duration",
            "20",
            "--quiet",
            "--out",
            &out_arg(&dir, name),
        ]);
        Guarded::spawn(c)
    };
    let (a, b) = (mk("a"), mk("b"));
    let (oa, ob) = (a.wait(T), b.wait(T));
    assert!(oa.status.success(), "{}", text(&oa));
    assert!(ob.status.success(), "{}", text(&ob));
    assert_eq!(
        summary(&dir.join("a"))["trajectory_sha256"],
        summary(&dir.join("b"))["trajectory_sha256"]
    );
}

#[test]
fn a_sigkilled_supervisor_takes_every_process_with_it_and_the_next_run_starts_clean() {
    let dir = TempDir::new("kill");
    let mut cmd = ff();
    cmd.args([
        "run",
        "--agents",
        "6",
        "--realtime-factor",
        "2",
        "--quiet",
        "--out",
        &out_arg(&dir, "a"),
    ]);
    let run = Guarded::spawn(cmd);
    let sup = run.pid();
    let t0 = Instant::now();
    let mut kids = Vec::new();
    while t0.elapsed() < Duration::from_secs(30) {
        kids = children_of(sup);
        if kids.len() >= 7 {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(kids.len() >= 7, "only {} children", kids.len());
    let run_id = kids
        .iter()
        .find_map(|(p, c)| c.contains(" world ").then(|| run_id_of_world(*p)).flatten())
        .unwrap();
    std::thread::sleep(Duration::from_millis(300));
    // SAFETY: kill by the pid of our own child.
    unsafe { libc::kill(sup, libc::SIGKILL) };
    drop(run); // reaps the supervisor
    let t0 = Instant::now();
    while kids.iter().any(|(p, _)| alive(*p)) && t0.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let left: Vec<_> = kids.iter().filter(|(p, _)| alive(*p)).collect();
    for (p, _) in &left {
        // SAFETY: kill by pid, our own grandchildren.
        unsafe { libc::kill(*p, libc::SIGKILL) };
    }
    assert!(left.is_empty(), "outlived the supervisor by 3 s: {left:?}");
    // The next run sweeps the dead run's shared memory.
    let out = run_with_watchdog(
        &[
            "run",
            "--agents",
            "4",
            "--duration",
            "5",
            "--quiet",
            "--out",
            &out_arg(&dir, "b"),
        ],
        T,
    );
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(
        shm_files_of_run(&run_id),
        Vec::<String>::new(),
        "the killed run's shared memory was swept"
    );
    assert!(!run_root().join(&run_id).exists());
}

#[test]
fn misbehaving_agents_cannot_stall_or_corrupt_the_world() {
    let dir = TempDir::new("bad");
    let out = run_with_watchdog(
        &[
            "run",
            "--agents",
            "6",
            "--duration",
            "5",
            "--quiet",
            "--agent-fixture",
            "0=nan",
            "--agent-fixture",
            "1=wrong-tick",
            "--agent-fixture",
            "2=silent",
            "--agent-fixture",
            "3=flood",
            "--out",
            &out_arg(&dir, "r"),
        ],
        T,
    );
    assert!(out.status.success(), "{}", text(&out));
    let s = summary(&dir.join("r"));
    let ticks = s["ticks"].as_u64().unwrap();
    assert_eq!(ticks, 50, "the run went to its end");
    let rejected = s["rejected_commands"].as_u64().unwrap();
    // NaN every tick, a future tick every tick, 49 duplicates per tick from the flooder
    // (some dropped by the bounded queue): far more than 2 per tick.
    assert!(rejected >= 2 * ticks, "rejected {rejected}");
    // The silent agent costs one deadline, then is no longer waited for.
    let misses = s["deadline_misses"].as_u64().unwrap();
    assert!((1..=3).contains(&misses), "deadline misses {misses}");
    // Nothing non-finite reached the dynamics.
    let traj = std::fs::read_to_string(dir.join("r").join("trajectories.csv")).unwrap();
    assert!(
        !traj.to_lowercase().contains("nan") && !traj.contains("inf"),
        "non-finite state integrated"
    );
}

/// `firefleet run --agents N` under a shell's `ulimit` setting: it must fail before
/// anything starts, and what it said.
fn refused_under(limit: &str, agents: usize) -> String {
    let mut cmd = std::process::Command::new("bash");
    cmd.arg("-c").arg(format!(
        "ulimit {limit} && exec {} run --agents {agents} --quiet --no-plots --out /dev/null/x",
        env!("CARGO_BIN_EXE_firefleet")
    ));
    let out = Guarded::spawn(cmd).wait(T);
    assert!(!out.status.success());
    text(&out)
}

#[test]
fn too_low_a_file_descriptor_limit_is_refused_with_a_clear_message() {
    // A hard limit of 64 open files cannot serve 100 agents' connections in the world.
    let msg = refused_under("-n 64", 100);
    assert!(
        msg.contains("open-file limit") && msg.contains("ulimit -n"),
        "{msg}"
    );
}

#[test]
fn too_low_a_process_limit_is_refused_with_a_clear_message() {
    // 300 agents need about 664 processes and threads of this user; a limit of 100 is
    // refused before anything starts (root is not held to RLIMIT_NPROC by the kernel, so
    // the check is firefleet's own).
    let msg = refused_under("-u 100", 300);
    assert!(
        msg.contains("process limit is 100") && msg.contains("ulimit -u"),
        "{msg}"
    );
}

/// Past the broadcast's old 256-agent layout (protocol 3 makes room for 1024): 300 agent
/// processes fly a few ticks with no deadline missed, every process spawned and ended, and
/// the in-process run's trajectory.
#[test]
fn a_swarm_of_300_processes_flies_the_in_process_trajectory() {
    let dir = TempDir::new("s300");
    let sc = dir.join("s300.toml");
    std::fs::write(
        &sc,
        "preset = \"paper-track-static\"\nagents = 300\nduration_s = 0.5\n\
         [terrain]\nwidth_m = 200.0\nheight_m = 200.0\n\
         [start]\nregion_m = [0.0, 0.0, 150.0, 150.0]\n",
    )
    .unwrap();
    let sc = sc.to_str().unwrap();
    let mut outs = Vec::new();
    for transport in ["ipc", "inproc"] {
        let out = run_with_watchdog(
            &[
                "run",
                "--scenario",
                sc,
                "--transport",
                transport,
                "--quiet",
                "--no-plots",
                "--out",
                &out_arg(&dir, transport),
            ],
            Duration::from_secs(240),
        );
        assert!(out.status.success(), "{transport}: {}", text(&out));
        outs.push(summary(&dir.join(transport)));
    }
    let ipc = &outs[0];
    assert_eq!(ipc["agents"], 300);
    assert_eq!(ipc["deadline_misses"], 0);
    assert_eq!(ipc["processes"]["spawned"], 301, "{}", ipc["processes"]);
    assert_eq!(
        ipc["processes"]["exited_clean"], 301,
        "{}",
        ipc["processes"]
    );
    assert_eq!(ipc["trajectory_sha256"], outs[1]["trajectory_sha256"]);
    assert_eq!(ipc["ticks"], 5);
    let run_id = ipc["run_id"].as_str().unwrap();
    assert!(shm_files_of_run(run_id).is_empty(), "shared memory left");
}

#[test]
fn ctrl_c_stops_an_ipc_run_cleanly_and_keeps_what_was_measured() {
    let dir = TempDir::new("sigint");
    let mut cmd = ff();
    cmd.args([
        "run",
        "--agents",
        "4",
        "--realtime-factor",
        "2",
        "--quiet",
        "--no-plots",
        "--out",
        &out_arg(&dir, "r"),
    ]);
    let run = Guarded::spawn(cmd);
    let sup = run.pid();
    let t0 = Instant::now();
    let mut kids = Vec::new();
    while t0.elapsed() < Duration::from_secs(30) && kids.len() < 5 {
        kids = children_of(sup);
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(800));
    // SAFETY: SIGINT to our own child, by pid (what a terminal's Ctrl-C delivers to it).
    unsafe { libc::kill(sup, libc::SIGINT) };
    let out = run.wait(T);
    assert!(
        !out.status.success(),
        "an interrupted run is not a completed one"
    );
    let s = summary(&dir.join("r"));
    assert_eq!(s["completed"], false);
    assert_eq!(s["end_reason"], "interrupted");
    assert!(
        s["ticks"].as_u64().unwrap() > 0,
        "what was measured so far is kept"
    );
    let rows = std::fs::read_to_string(dir.join("r").join("ticks.csv"))
        .unwrap()
        .lines()
        .count() as u64
        - 1;
    assert_eq!(rows, s["ticks"].as_u64().unwrap() + 1);
    for (pid, _) in &kids {
        assert!(!alive(*pid), "child {pid} outlived the run");
    }
    assert_eq!(
        shm_files_of_run(s["run_id"].as_str().unwrap()),
        Vec::<String>::new()
    );
}

/// An in-process run computes its agents' laws and steps its vehicles on `--threads`
/// threads (default: every core); the run is the same on any number: with faults (kills,
/// restarts, a hang, a lossy radio) on 160 UAVs, and on a 100-UAV lattice with tanks, the
/// hash and every per-tick file match those of the run on one thread and of the ipc run, whose
/// world steps on one. `--threads` over ipc is refused.
#[test]
fn an_in_process_run_is_the_same_on_any_number_of_threads() {
    let dir = TempDir::new("threads");
    let plan = dir.join("plan.toml");
    std::fs::write(
        &plan,
        "restart = \"on-failure\"\n\
         [[fault]]\nat_s = 2.0\naction = \"kill\"\ntarget = \"agent:random\"\ncount = 5\nevery_s = 1.0\n\
         [[fault]]\nat_s = 4.0\naction = \"hang\"\ntarget = \"agent:7\"\nduration_s = 3.0\n\
         [[fault]]\nat_s = 3.0\naction = \"drop\"\ntarget = \"all\"\nprobability = 0.3\nduration_s = 5.0\n",
    )
    .unwrap();
    let plan = plan.to_str().unwrap();
    let cases: [(&str, &[&str]); 2] = [
        (
            "faults",
            &[
                "--preset",
                "paper-suppress-double",
                "--agents",
                "160",
                "--duration",
                "20",
                "--faults",
                plan,
            ],
        ),
        (
            "lattice",
            &["--preset", "lattice-100-capped", "--duration", "120"],
        ),
    ];
    for (name, args) in cases {
        let mut files = Vec::new();
        for threads in ["1", "2", "3", "ipc"] {
            let out_dir = dir.join(&format!("{name}-{threads}"));
            let mut a: Vec<&str> = vec!["run", "--quiet", "--no-plots"];
            a.extend_from_slice(args);
            if threads == "ipc" {
                a.extend(["--transport", "ipc"]);
            } else {
                a.extend(["--transport", "inproc", "--threads", threads]);
            }
            a.extend(["--out", out_dir.to_str().unwrap()]);
            let out = run_with_watchdog(&a, T);
            assert!(out.status.success(), "{name} {threads}: {}", text(&out));
            let read = |f: &str| std::fs::read(out_dir.join(f)).unwrap();
            files.push((
                threads,
                summary(&out_dir)["trajectory_sha256"].clone(),
                read("ticks.csv"),
                read("trajectories.csv"),
            ));
        }
        let (_, hash, ticks, trajectories) = &files[0];
        for (threads, h, t, tr) in &files[1..] {
            assert_eq!(h, hash, "{name}: the hash on {threads} threads");
            assert!(t == ticks, "{name}: ticks.csv on {threads} threads");
            assert!(tr == trajectories, "{name}: trajectories.csv on {threads}");
        }
    }
    let out = run_with_watchdog(
        &["run", "--preset", "paper-track-static", "--threads", "2"],
        T,
    );
    assert!(!out.status.success());
    assert!(
        text(&out).contains("--threads: only with --transport inproc"),
        "{}",
        text(&out)
    );
}
