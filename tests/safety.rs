//! Safe on a shared machine and under hostile input: a private run root that is refused
//! (with nothing behind it touched) when it is a link, foreign or open to others; values that
//! would hang or panic refused with their key; a closed stdout or a hang-up is the end of the
//! output or the run, cleanly; no agent can speak for another or for the supervisor; a
//! crafted run directory cannot make `firefleet plot` read outside it or allocate without
//! bound.

use std::os::unix::fs::PermissionsExt;
use std::process::Command;
use std::time::{Duration, Instant};

use crate::util::{
    Guarded, RunEvent, TempDir, count, events, ff, run_with_watchdog, shm_files_of_run, summary,
    text,
};

const T: Duration = Duration::from_secs(120);

/// `firefleet ARGS` with XDG_RUNTIME_DIR set to `xdg` (so the run root is `xdg/firefleet`).
fn with_root(xdg: &std::path::Path, args: &[&str]) -> std::process::Output {
    let mut c = ff();
    c.args(args).env("XDG_RUNTIME_DIR", xdg);
    Guarded::spawn(c).wait(T)
}

/// A short directory for XDG_RUNTIME_DIR (a run root must be short: iceoryx2's socket names
/// live below it), removed on drop.
fn short_dir(tag: &str) -> TempDir {
    let p = std::path::PathBuf::from(format!("/tmp/ffx{}{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).unwrap();
    TempDir(p)
}

#[test]
fn a_linked_foreign_or_open_run_root_is_refused_and_nothing_behind_it_is_touched() {
    let dir = short_dir("r");
    let precious = dir.join("precious");
    std::fs::create_dir_all(precious.join("deadbeef00000000")).unwrap();
    std::fs::write(precious.join("deadbeef00000000").join("notes.txt"), "keep").unwrap();
    std::fs::create_dir_all(precious.join("project/src")).unwrap();
    std::fs::write(precious.join("project/src/main.rs"), "fn main() {}").unwrap();
    let out = dir.join("r");
    // A link as the run root.
    let xdg = dir.join("l");
    std::fs::create_dir_all(&xdg).unwrap();
    std::os::unix::fs::symlink(&precious, xdg.join("firefleet")).unwrap();
    let o = with_root(
        &xdg,
        &[
            "run",
            "--quiet",
            "--duration",
            "2",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(!o.status.success());
    assert!(text(&o).contains("symbolic link"), "{}", text(&o));
    assert!(!out.exists(), "refused before anything was created");
    // Open to others.
    let xdg = dir.join("o");
    std::fs::create_dir_all(xdg.join("firefleet")).unwrap();
    std::fs::set_permissions(
        xdg.join("firefleet"),
        std::fs::Permissions::from_mode(0o777),
    )
    .unwrap();
    let o = with_root(
        &xdg,
        &[
            "run",
            "--quiet",
            "--duration",
            "2",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(
        !o.status.success() && text(&o).contains("chmod 700"),
        "{}",
        text(&o)
    );
    // Owned by someone else (root can hand it to nobody; skip that part otherwise).
    // SAFETY: getuid has no preconditions.
    if unsafe { libc::getuid() } == 0 {
        let xdg = dir.join("f");
        let root = xdg.join("firefleet");
        std::fs::create_dir_all(&root).unwrap();
        std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o700)).unwrap();
        let c = std::ffi::CString::new(root.to_str().unwrap()).unwrap();
        // SAFETY: chown on a path we created, to uid/gid 65534 (nobody).
        assert_eq!(unsafe { libc::chown(c.as_ptr(), 65534, 65534) }, 0);
        let o = with_root(
            &xdg,
            &[
                "run",
                "--quiet",
                "--duration",
                "2",
                "--out",
                out.to_str().unwrap(),
            ],
        );
        assert!(
            !o.status.success() && text(&o).contains("not by you"),
            "{}",
            text(&o)
        );
    }
    assert_eq!(
        std::fs::read_to_string(precious.join("project/src/main.rs")).unwrap(),
        "fn main() {}"
    );
    assert!(precious.join("deadbeef00000000/notes.txt").exists());
    // A private root works.
    let xdg = dir.join("k");
    std::fs::create_dir_all(&xdg).unwrap();
    let o = with_root(
        &xdg,
        &[
            "run",
            "--quiet",
            "--no-plots",
            "--duration",
            "2",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let mode = std::fs::metadata(xdg.join("firefleet"))
        .unwrap()
        .permissions()
        .mode();
    assert_eq!(mode & 0o777, 0o700, "created private");
}

#[test]
fn values_that_would_hang_or_panic_are_refused_with_their_key() {
    let dir = TempDir::new("values");
    let scen = dir.join("s.toml");
    std::fs::write(&scen, "[fire]\nstep_s = 1e-300\n").unwrap();
    let plan = dir.join("p.toml");
    std::fs::write(&plan, "restart = \"always\"\nrestart_window_s = 1e20\n").unwrap();
    let out = dir.join("r");
    for (args, needle) in [
        (
            vec!["run", "--scenario", scen.to_str().unwrap()],
            "fire.step_s",
        ),
        (vec!["check", scen.to_str().unwrap()], "fire.step_s"),
        (
            vec!["run", "--realtime-factor", "1e-300"],
            "--realtime-factor",
        ),
        (vec!["run", "--realtime-factor", "0"], "--realtime-factor"),
        (
            vec!["run", "--faults", plan.to_str().unwrap()],
            "restart_window_s",
        ),
        (vec!["run", "--tick-deadline-ms", "0"], "--tick-deadline-ms"),
        (
            vec!["run", "--checkpoint-every-s", "nan"],
            "--checkpoint-every-s",
        ),
    ] {
        let mut a = args.clone();
        a.extend(["--out", out.to_str().unwrap()]);
        if a[0] == "check" {
            a.truncate(2);
        }
        let t0 = Instant::now();
        let o = run_with_watchdog(&a, T);
        assert!(!o.status.success(), "{a:?} accepted");
        let msg = text(&o);
        assert!(msg.contains(needle), "{a:?}: {msg}");
        assert!(!msg.contains("panicked"), "{a:?}: {msg}");
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "{a:?} was not refused up front"
        );
        assert!(
            !out.exists(),
            "{a:?}: nothing is created before every flag is checked"
        );
    }
    // An oversized scenario is refused before it is parsed.
    let big = dir.join("big.toml");
    let mut text_big = String::from("[fire]\nignitions = [");
    while text_big.len() < 300 * 1024 {
        text_big += "[1.0, 1.0], ";
    }
    text_big += "]\n";
    std::fs::write(&big, text_big).unwrap();
    let o = run_with_watchdog(&["check", big.to_str().unwrap()], T);
    assert!(
        !o.status.success() && text(&o).contains("at most"),
        "{}",
        text(&o)
    );
}

#[test]
fn a_closed_stdout_ends_the_output_not_the_run() {
    let dir = TempDir::new("pipe");
    let out = dir.join("r");
    let exe = env!("CARGO_BIN_EXE_firefleet");
    let script = format!(
        "{exe} run --duration 10 --out {} | head -c 10 >/dev/null; echo \"run=${{PIPESTATUS[0]}}\"; \
         {exe} presets | head -1 >/dev/null; echo \"presets=${{PIPESTATUS[0]}}\"",
        out.display()
    );
    let mut c = Command::new("bash");
    c.arg("-c").arg(&script);
    let o = Guarded::spawn(c).wait(T);
    let t = text(&o);
    assert!(t.contains("run=0") && t.contains("presets=0"), "{t}");
    assert!(
        !t.contains("panicked") && !t.contains("failed printing"),
        "{t}"
    );
    let s = summary(&out);
    assert_eq!(s["completed"], true, "the run wrote everything");
    assert!(out.join("snapshots.png").exists(), "and its pictures");
}

#[test]
fn a_hang_up_stops_a_run_cleanly_and_leaves_nothing() {
    let dir = TempDir::new("hup");
    let out = dir.join("r");
    let mut c = ff();
    c.args([
        "run",
        "--quiet",
        "--no-plots",
        "--agents",
        "4",
        "--realtime-factor",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    let g = Guarded::spawn(c);
    let t0 = Instant::now();
    while !out.join("status.json").exists() && t0.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: SIGHUP to our own child, by pid (what a closed terminal delivers).
    unsafe { libc::kill(g.pid(), libc::SIGHUP) };
    let o = g.wait(T);
    assert!(!o.status.success());
    let s = summary(&out);
    assert_eq!(s["end_reason"], "interrupted", "{}", text(&o));
    assert_eq!(
        shm_files_of_run(s["run_id"].as_str().unwrap()),
        Vec::<String>::new()
    );
}

#[test]
fn no_agent_can_speak_for_another_or_for_the_supervisor() {
    let dir = TempDir::new("forge");
    let (a, b) = (dir.join("forged"), dir.join("clean"));
    let o = run_with_watchdog(
        &[
            "run",
            "--quiet",
            "--no-plots",
            "--agents",
            "5",
            "--duration",
            "15",
            "--agent-fixture",
            "3=forge-others",
            "--agent-fixture",
            "4=forge-stop",
            "--out",
            a.to_str().unwrap(),
        ],
        T,
    );
    assert!(
        o.status.success(),
        "the forged stop did not stop the run: {}",
        text(&o)
    );
    assert!(
        text(&o).contains("forge-stop fixture: refused"),
        "{}",
        text(&o)
    );
    let o2 = run_with_watchdog(
        &[
            "run",
            "--quiet",
            "--no-plots",
            "--agents",
            "5",
            "--duration",
            "15",
            "--out",
            b.to_str().unwrap(),
        ],
        T,
    );
    assert!(o2.status.success());
    let (sa, sb) = (summary(&a), summary(&b));
    // Every forged hello and command for agent 0 was refused: agent 0 flew as it would have.
    assert_eq!(sa["trajectory_sha256"], sb["trajectory_sha256"]);
    // One forged command per tick, sent after agent 3's own: the world may take its last
    // step (and end) before the last one arrives, so 149 or 150 of the 150 are counted.
    assert!(sa["rejected_commands"].as_u64().unwrap() >= 149, "{sa}");
    // The forgeries of agent 0's slot: its first refusal of each kind is logged, every one
    // counted.
    let events = events(&a);
    assert!(
        count(&events, |e| matches!(
            e,
            RunEvent::AgentRejected { id: 0, .. }
        )) >= 1,
        "{events:#?}"
    );
    assert_eq!(
        sa["refusals"]["total"].as_u64(),
        sa["rejected_commands"].as_u64(),
        "{sa}"
    );
    assert_eq!(sa["ticks"], 150);
}

#[test]
fn a_crafted_run_directory_cannot_make_plot_read_outside_it_or_blow_up() {
    let dir = TempDir::new("crafted");
    let r = dir.join("r");
    let o = run_with_watchdog(
        &[
            "run",
            "--quiet",
            "--no-plots",
            "--duration",
            "5",
            "--transport",
            "inproc",
            "--out",
            r.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success());
    let traj = std::fs::read_to_string(r.join("trajectories.csv")).unwrap();
    let index = std::fs::read_to_string(r.join("snapshots/index.csv")).unwrap();
    for (file, content, needle) in [
        (
            "trajectories.csv",
            format!("{traj}0,0.0,100000000000000000,1.0,1.0,0.0,0.0,1,\n"),
            "id",
        ),
        (
            "snapshots/index.csv",
            format!("{index}50,5.0,../../../etc/passwd,x.geojson\n"),
            "plain file name",
        ),
    ] {
        let d = dir.join(&format!("c-{}", file.replace('/', "-")));
        let _ = Command::new("cp").arg("-r").arg(&r).arg(&d).status();
        std::fs::write(d.join(file), content).unwrap();
        let o = run_with_watchdog(&["plot", d.to_str().unwrap()], T);
        assert!(!o.status.success(), "{file}: accepted");
        let t = text(&o);
        assert!(t.contains(needle) && t.contains("line"), "{file}: {t}");
        assert!(
            !t.contains("panicked") && o.status.code().is_some(),
            "{file}: {t}"
        );
    }
    // A grid header claiming 10^8 × 10^8 cells is refused, not allocated.
    let d = dir.join("c-asc");
    let _ = Command::new("cp").arg("-r").arg(&r).arg(&d).status();
    let asc = std::fs::read_dir(d.join("snapshots"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "asc"))
        .unwrap();
    std::fs::write(
        &asc,
        "ncols 100000000\nnrows 100000000\nxllcorner 0\nyllcorner 0\ncellsize 1\n0\n",
    )
    .unwrap();
    let o = run_with_watchdog(&["plot", d.to_str().unwrap()], T);
    assert!(
        !o.status.success() && text(&o).contains("ncols"),
        "{}",
        text(&o)
    );
    // A link planted in the run directory is replaced by the picture, its target untouched.
    let victim = dir.join("victim.txt");
    std::fs::write(&victim, "keep").unwrap();
    let _ = std::fs::remove_file(r.join("snapshots.png"));
    std::os::unix::fs::symlink(&victim, r.join("snapshots.png")).unwrap();
    let o = run_with_watchdog(&["plot", r.to_str().unwrap()], T);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep");
    assert!(
        !std::fs::symlink_metadata(r.join("snapshots.png"))
            .unwrap()
            .file_type()
            .is_symlink()
    );
}
