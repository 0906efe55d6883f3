//! Hostile input, round two (`docs/design.md` §2, "Threat model"): every file here is made by
//! the test in its own temporary directory, every run is under the watchdog.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use crate::util::{Guarded, TempDir, ff, text};

const T: Duration = Duration::from_secs(120);

/// `firefleet ARGS` in `cwd`, to its end under the watchdog.
fn ff_in(cwd: &Path, args: &[&str]) -> std::process::Output {
    let mut c: Command = ff();
    c.current_dir(cwd).args(args);
    Guarded::spawn(c).wait(T)
}

fn tree(dir: &Path) -> Vec<String> {
    let mut v = Vec::new();
    for e in walk(dir) {
        v.push(e.strip_prefix(dir).unwrap().display().to_string());
    }
    v.sort();
    v
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            out.push(p.clone());
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                out.extend(walk(&p));
            }
        }
    }
    out
}

/// `--force` replaces only a firefleet run or eval directory, and never the current
/// directory, one above it, home or root; a link given to `--out` is refused even when it
/// points at an empty directory. Each refusal touches nothing and exits non-zero.
#[test]
fn force_never_empties_a_directory_firefleet_did_not_make() {
    let t = TempDir::new("force");
    let project = t.join("project");
    std::fs::create_dir_all(project.join(".git/refs")).unwrap();
    std::fs::write(project.join(".git/HEAD"), "ref: refs/heads/main\n").unwrap();
    std::fs::write(project.join("notes.txt"), "mine").unwrap();
    std::fs::create_dir_all(project.join("sub")).unwrap();
    let before = tree(&project);
    let short = [
        "--duration",
        "1",
        "--quiet",
        "--no-plots",
        "--transport",
        "inproc",
    ];
    for (cwd, out, want) in [
        (project.clone(), ".", "the current directory"),
        (
            project.join("sub"),
            "..",
            "a directory above the current one",
        ),
        (
            t.path().to_path_buf(),
            "project",
            "not a firefleet run or eval directory",
        ),
    ] {
        let mut args = vec!["run", "--out", out, "--force"];
        args.extend(short);
        let o = ff_in(&cwd, &args);
        assert!(!o.status.success(), "run --out {out} --force succeeded");
        assert!(text(&o).contains(want), "run --out {out}: {}", text(&o));
        let o = ff_in(
            &cwd,
            &[
                "eval",
                "--scenarios",
                "paper-suppress-single",
                "--seeds",
                "1",
                "--controllers",
                "paper",
                "--out",
                out,
                "--force",
            ],
        );
        assert!(!o.status.success(), "eval --out {out} --force succeeded");
        assert!(text(&o).contains(want), "eval --out {out}: {}", text(&o));
        assert_eq!(
            tree(&project),
            before,
            "--out {out} --force touched the project"
        );
    }
    // A link to an empty directory: refused, with and without --force.
    let empty = t.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    std::os::unix::fs::symlink(&empty, t.join("link")).unwrap();
    for force in [false, true] {
        let mut args = vec!["run", "--out", "link"];
        if force {
            args.push("--force");
        }
        args.extend(short);
        let o = ff_in(t.path(), &args);
        assert!(
            !o.status.success() && text(&o).contains("symbolic link"),
            "{}",
            text(&o)
        );
        assert_eq!(std::fs::read_dir(&empty).unwrap().count(), 0);
    }
    // What firefleet made it replaces: a run directory, forced.
    let mut args = vec!["run", "--out", "r"];
    args.extend(short);
    assert!(ff_in(t.path(), &args).status.success());
    assert!(t.join("r").join(".firefleet").is_file());
    args.push("--force");
    let o = ff_in(t.path(), &args);
    assert!(o.status.success(), "{}", text(&o));
}

/// Replaces `path` with a link to /dev/zero (`fifo` false) or a FIFO nobody writes.
fn poison(path: &Path, fifo: bool) {
    let _ = std::fs::remove_file(path);
    if fifo {
        let c = std::ffi::CString::new(path.to_str().unwrap()).unwrap();
        // SAFETY: mkfifo on a path in the test's own temporary directory.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    } else {
        std::os::unix::fs::symlink("/dev/zero", path).unwrap();
    }
}

/// Every file firefleet reads from a run directory or the command line is opened, checked
/// to be a regular file and read to a cap: a link to /dev/zero or a FIFO in its place is
/// refused at once, naming the file, where it used to read until memory ran out or hang.
#[test]
fn a_run_directory_of_links_to_dev_zero_and_fifos_is_refused_not_read_for_ever() {
    let t = TempDir::new("zero");
    let run = t.join("run");
    let o = ff_in(
        t.path(),
        &[
            "run",
            "--duration",
            "12",
            "--quiet",
            "--no-plots",
            "--transport",
            "inproc",
            "--out",
            "run",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let snap = std::fs::read_dir(run.join("snapshots"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .find(|n| n.ends_with(".asc"))
        .expect("a snapshot grid");
    let pristine = t.join("pristine");
    std::fs::rename(&run, &pristine).unwrap();
    let fresh = || {
        let _ = std::fs::remove_dir_all(&run);
        let o = Command::new("cp")
            .args(["-a", pristine.to_str().unwrap(), run.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(o.status.success());
    };
    let quick = Duration::from_secs(30);
    let check = |args: &[&str], what: &str| {
        let mut c = ff();
        c.current_dir(t.path()).args(args);
        let o = Guarded::spawn(c).wait(quick);
        assert!(
            !o.status.success(),
            "{args:?} with {what} poisoned succeeded"
        );
        assert!(
            text(&o).contains("not a regular file"),
            "{args:?} with {what} poisoned: {}",
            text(&o)
        );
    };
    for fifo in [false, true] {
        let kind = if fifo { "a FIFO" } else { "/dev/zero" };
        // `plot` reads the summary, the tables and the snapshots.
        for name in ["summary.json", "ticks.csv", &format!("snapshots/{snap}")] {
            fresh();
            poison(&run.join(name), fifo);
            check(&["plot", "run"], &format!("{name} as {kind}"));
        }
        // `--resume` reads run.json, the scenario and the checkpoint of an interrupted run.
        for name in ["run.json", "scenario.toml", "checkpoint.ckpt"] {
            fresh();
            std::fs::remove_file(run.join("summary.json")).unwrap();
            poison(&run.join(name), fifo);
            check(
                &["run", "--resume", "run", "--quiet"],
                &format!("{name} as {kind}"),
            );
        }
        // A scenario, a fault plan, an eval's scenario list given on the command line.
        let f = t.join("input.toml");
        poison(&f, fifo);
        check(&["check", "input.toml"], &format!("a scenario as {kind}"));
        check(
            &[
                "run",
                "--faults",
                "input.toml",
                "--transport",
                "inproc",
                "--quiet",
            ],
            &format!("a fault plan as {kind}"),
        );
        check(
            &[
                "eval",
                "--scenarios",
                "input.toml",
                "--seeds",
                "1",
                "--controllers",
                "paper",
                "--out",
                "ev",
            ],
            &format!("an eval scenario as {kind}"),
        );
        let _ = std::fs::remove_file(&f);
    }
}

/// A checkpoint grafted from another run, its header digest recomputed for this run (anyone
/// can: it is the scenario's and plan's digest), is refused by what its world holds, with an
/// error, not a panic: a 5-agent world into a 3-agent run, and a world of another grid.
#[test]
fn a_grafted_checkpoint_is_refused_by_what_it_holds() {
    use firefleet_common::Scenario;
    use firefleet_world::checkpoint::{CHECKPOINT_FILE, run_digest};
    use firefleet_world::faults::FaultPlan;
    let t = TempDir::new("graft");
    let run = |name: &str, extra: &[&str]| {
        let mut args = vec![
            "run",
            "--duration",
            "12",
            "--quiet",
            "--no-plots",
            "--transport",
            "inproc",
            "--out",
            name,
        ];
        args.extend_from_slice(extra);
        let o = ff_in(t.path(), &args);
        assert!(o.status.success(), "{}", text(&o));
        t.join(name)
    };
    let victim = run("victim", &["--agents", "3"]);
    let bigger = run("bigger", &["--agents", "5"]);
    let wider = t.join("wider.toml");
    std::fs::write(
        &wider,
        "preset = \"paper-suppress-single\"\nagents = 3\n[terrain]\nwidth_m = 260.0\n",
    )
    .unwrap();
    let other_grid = run("grid", &["--scenario", wider.to_str().unwrap()]);
    for (donor, want) in [
        (&bigger, "another scenario"),
        (&other_grid, "another scenario"),
    ] {
        let sc = Scenario::from_file(&victim.join("scenario.toml")).unwrap();
        let digest = run_digest(&sc, &FaultPlan::default());
        let mut bytes = std::fs::read(donor.join(CHECKPOINT_FILE)).unwrap();
        bytes[12..44].copy_from_slice(&digest);
        std::fs::write(victim.join(CHECKPOINT_FILE), &bytes).unwrap();
        let _ = std::fs::remove_file(victim.join("summary.json"));
        let o = ff_in(
            t.path(),
            &["run", "--resume", "victim", "--quiet", "--no-plots"],
        );
        assert_eq!(o.status.code(), Some(1), "{}", text(&o));
        assert!(
            text(&o).contains("not of this run") && text(&o).contains(want),
            "{}",
            text(&o)
        );
    }
}

/// `--resume` trusts nothing in the run directory: every value of its `run.json` goes
/// through its flag's check (values that used to panic or hang the world), and a program it
/// would start is shown and needs `--trust-commands`.
#[test]
fn resume_checks_run_json_as_flags_and_shows_commands_before_running_them() {
    let t = TempDir::new("resume");
    let o = ff_in(
        t.path(),
        &[
            "run",
            "--duration",
            "12",
            "--quiet",
            "--no-plots",
            "--transport",
            "inproc",
            "--out",
            "r",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let r = t.join("r");
    std::fs::remove_file(r.join("summary.json")).unwrap();
    let pristine: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(r.join("run.json")).unwrap()).unwrap();
    let resume = |v: &serde_json::Value, extra: &[&str]| {
        std::fs::write(r.join("run.json"), serde_json::to_string(v).unwrap()).unwrap();
        let mut args = vec!["run", "--resume", "r", "--quiet", "--no-plots"];
        args.extend_from_slice(extra);
        ff_in(t.path(), &args)
    };
    for (key, value, want) in [
        (
            "rejoin_timeout_s",
            serde_json::json!(-1.0),
            "rejoin_timeout_s",
        ),
        (
            "rejoin_timeout_s",
            serde_json::json!(1e300),
            "rejoin_timeout_s",
        ),
        (
            "realtime_factor",
            serde_json::json!(-2.0),
            "realtime_factor",
        ),
        (
            "realtime_factor",
            serde_json::json!(1e-300),
            "realtime_factor",
        ),
        ("tick_deadline_ms", serde_json::json!(0), "tick_deadline_ms"),
        (
            "checkpoint_every_s",
            serde_json::json!(1e-9),
            "checkpoint_every_s",
        ),
    ] {
        let mut v = pristine.clone();
        v[key] = value.clone();
        let o = resume(&v, &[]);
        assert_eq!(o.status.code(), Some(1), "{key} = {value}: {}", text(&o));
        assert!(text(&o).contains(want), "{key} = {value}: {}", text(&o));
    }
    // A program: shown, and not started without --trust-commands.
    let witness = t.join("ran");
    let mut v = pristine.clone();
    v["transport"] = "ipc".into();
    v["rejoin_timeout_s"] = 0.5.into();
    let cmd = format!("touch {}", witness.display());
    v["programs"] = serde_json::json!(
        (0..10)
            .map(|_| serde_json::json!({"kind": "external", "command": cmd, "label": "x"}))
            .collect::<Vec<_>>()
    );
    let o = resume(&v, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains(&cmd)
            && text(&o).contains("--trust-commands")
            && text(&o).contains("agents 0-9"),
        "{}",
        text(&o)
    );
    assert!(
        !witness.exists(),
        "a command of the run directory ran untrusted"
    );
    // Trusted, it runs (and the program, not an agent, fails the run: that is not the point).
    let _ = resume(&v, &["--trust-commands"]);
    assert!(
        witness.exists(),
        "--trust-commands did not start the program"
    );
}

/// The run's iceoryx2 management segment (`…global_mgmt`, made 0666 by iceoryx2) is made
/// private as soon as the run has started; emptied under a live run (what another user could
/// do before), the run ends within its duration with an error that names the segment rather
/// than hanging in iceoryx2's open, and its files are gone afterwards, so the next run's
/// sweep does not hang either.
#[test]
fn an_emptied_management_segment_ends_the_run_with_an_error_not_a_hang() {
    use std::os::unix::fs::PermissionsExt;
    let dir = TempDir::new("mgmt");
    let plan = dir.join("plan.toml");
    std::fs::write(
        &plan,
        "restart = \"on-failure\"\n[[fault]]\nat_s = 6.0\naction = \"kill\"\ntarget = \"agent:1\"\n",
    )
    .unwrap();
    let out_dir = dir.join("run");
    let mut c = ff();
    c.args([
        "run",
        "--agents",
        "3",
        "--duration",
        "16",
        "--realtime-factor",
        "2",
        "--faults",
        plan.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    let g = Guarded::spawn(c);
    let t0 = std::time::Instant::now();
    // The world's config names the run; its management segment appears with the first node.
    let (run_id, seg) = loop {
        assert!(t0.elapsed() < T, "no management segment appeared");
        let found = crate::util::children_of(g.pid())
            .into_iter()
            .find_map(|(pid, _)| crate::util::run_id_of_world(pid))
            .and_then(|id| {
                crate::util::shm_files_of_run(&id)
                    .into_iter()
                    .find(|f| f.ends_with("global_mgmt"))
                    .map(|f| (id, f))
            });
        if let Some(x) = found {
            break x;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let seg = Path::new("/dev/shm").join(seg);
    // Once the world ticks, every process of the run has its node (and the supervisor made
    // the segment private right after the run's first one). Emptied earlier, a process
    // between its check and its node would wait in iceoryx2 until the start-up timeout;
    // once private, only this user can empty it.
    let ticks = out_dir.join("ticks.csv");
    while std::fs::read_to_string(&ticks).map_or(0, |t| t.lines().count()) < 3 {
        assert!(t0.elapsed() < T, "the run never ticked");
        std::thread::sleep(Duration::from_millis(50));
    }
    let mode = std::fs::metadata(&seg).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600, "{} is {mode:o}", seg.display());
    // As another user (when the tests run as root, as CI does): refused by the mode.
    if let Some(setpriv) = crate::util::on_path("setpriv")
        // SAFETY: getuid has no preconditions.
        && unsafe { libc::getuid() } == 0
    {
        let other = Command::new(setpriv)
            .args([
                "--reuid=65534",
                "--regid=65534",
                "--clear-groups",
                "truncate",
                "-s",
                "0",
            ])
            .arg(&seg)
            .output()
            .unwrap();
        assert!(
            !other.status.success(),
            "another user emptied {}",
            seg.display()
        );
        assert!(std::fs::metadata(&seg).unwrap().len() > 0);
    }
    std::fs::OpenOptions::new()
        .write(true)
        .truncate(true)
        .open(&seg)
        .unwrap();
    // The kill at 6 s makes a new agent node, which would open the emptied segment.
    let out = g.wait(T);
    let all = text(&out);
    assert!(
        all.contains("management segment is empty"),
        "the error names the emptied segment:\n{all}"
    );
    assert!(
        crate::util::shm_files_of_run(&run_id).is_empty(),
        "{:?}",
        crate::util::shm_files_of_run(&run_id)
    );
    // The next run's sweep of dead runs does not wait on anything of the first.
    let next = ff_in(
        dir.path(),
        &["run", "--agents", "2", "--duration", "2", "--out", "next"],
    );
    assert!(next.status.success(), "{}", text(&next));
}

/// A file named as a fuel map by mistake is not quoted in the error (a password hash, the
/// environment): the error names the file, line and column. A private map stays private in
/// the run directory.
#[test]
fn a_fuel_map_error_says_where_not_the_bytes_and_a_private_map_stays_private() {
    use std::os::unix::fs::PermissionsExt;
    let dir = TempDir::new("fuel");
    for (name, body) in [
        ("shadow", "root:$6$hunter2hash:20228:0:99999:7:::\n"),
        ("environ", "SECRET_TOKEN=hunter2\0HOME=/root\0"),
        ("late", "ncols 60\nnrows hunter2\n"),
    ] {
        std::fs::write(dir.join(name), body).unwrap();
        std::fs::write(
            dir.join("s.toml"),
            format!("preset = \"hard-tanks-small\"\n[fire]\nfuel_map = \"{name}\"\n"),
        )
        .unwrap();
        let out = ff_in(dir.path(), &["run", "--scenario", "s.toml", "--out", "r"]);
        let all = text(&out);
        assert_eq!(out.status.code(), Some(1), "{all}");
        assert!(all.contains(name) && all.contains("line "), "{all}");
        for secret in ["hunter2", "root", "SECRET", "20228"] {
            assert!(!all.contains(secret), "quotes the file: {all}");
        }
    }
    let map = dir.join("private.asc");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/worlds/river-small.asc"),
        &map,
    )
    .unwrap();
    std::fs::set_permissions(&map, std::fs::Permissions::from_mode(0o600)).unwrap();
    std::fs::write(
        dir.join("s.toml"),
        "preset = \"hard-tanks-small\"\nduration_s = 2.0\n[fire]\nfuel_map = \"private.asc\"\n",
    )
    .unwrap();
    let out = ff_in(
        dir.path(),
        &[
            "run",
            "--scenario",
            "s.toml",
            "--transport",
            "inproc",
            "--out",
            "ok",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let copy = dir.join("ok/fuel_map.asc");
    let mode = std::fs::metadata(&copy).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o600, "{} is {mode:o}", copy.display());
}

/// `plot` draws any finite number a run directory's `ticks.csv` may hold (it may come from
/// elsewhere): huge, tiny and subnormal values in every column end in pictures, not in a
/// drawing loop that does not end (a Ψ of 1e306 used to) or a panic.
#[test]
fn plot_draws_extreme_numbers_in_every_column_and_ends() {
    let dir = TempDir::new("extreme");
    let out = ff_in(
        dir.path(),
        &[
            "run",
            "--preset",
            "paper-track-static",
            "--agents",
            "3",
            "--duration",
            "4",
            "--transport",
            "inproc",
            "--out",
            "base",
        ],
    );
    assert!(out.status.success(), "{}", text(&out));
    let ticks = std::fs::read_to_string(dir.join("base/ticks.csv")).unwrap();
    let mut lines: Vec<&str> = ticks.lines().collect();
    let header: Vec<&str> = lines.remove(0).split(',').collect();
    for (col, name) in header.iter().enumerate() {
        for v in ["1e306", "1.7e308", "-1.7e308", "1e-320", "5e-324"] {
            let mut body = header.join(",") + "\n";
            for (i, l) in lines.iter().enumerate() {
                let mut cells: Vec<String> = l.split(',').map(str::to_string).collect();
                if i == 3 {
                    cells[col] = v.to_string();
                }
                body += &(cells.join(",") + "\n");
            }
            let case = dir.join("case");
            let _ = std::fs::remove_dir_all(&case);
            std::fs::create_dir(&case).unwrap();
            for e in std::fs::read_dir(dir.join("base")).unwrap().flatten() {
                if e.file_type().unwrap().is_file() {
                    std::fs::copy(e.path(), case.join(e.file_name())).unwrap();
                }
            }
            std::fs::write(case.join("ticks.csv"), body).unwrap();
            let mut c: Command = ff();
            c.current_dir(dir.path()).args(["plot", "case"]);
            let out = Guarded::spawn(c).wait(Duration::from_secs(30));
            let all = text(&out);
            // A value a column cannot hold (a cell count of 1e306) is refused by name.
            assert!(
                out.status.success() || (out.status.code() == Some(1) && all.contains(name)),
                "{name} = {v}: {all}"
            );
        }
    }
}

/// Ctrl-C ends an in-process run in its pre-burn (a day of fire on a 4096² grid takes far
/// longer than anyone waits): the run stops within the watchdog with exit 1 and says so, and
/// its empty directory goes.
#[test]
fn ctrl_c_ends_an_in_process_pre_burn() {
    let dir = TempDir::new("preburn");
    std::fs::write(
        dir.join("big.toml"),
        "preset = \"hard-tanks-km2\"\nduration_s = 1.0\n[terrain]\nwidth_m = 8192.0\n\
         height_m = 8192.0\ncell_m = 2.0\n[fire]\nfuel_map = \"\"\npreburn_s = 86400.0\n",
    )
    .unwrap();
    let mut c: Command = ff();
    c.current_dir(dir.path()).args([
        "run",
        "--scenario",
        "big.toml",
        "--transport",
        "inproc",
        "--no-plots",
        "--out",
        "r",
    ]);
    let g = Guarded::spawn(c);
    std::thread::sleep(Duration::from_millis(1500));
    // SAFETY: a signal to our own child, by its pid.
    unsafe { libc::kill(g.pid(), libc::SIGINT) };
    let out = g.wait(Duration::from_secs(30));
    let all = text(&out);
    assert_eq!(out.status.code(), Some(1), "{all}");
    assert!(all.contains("pre-burn"), "{all}");
    assert!(!dir.join("r").exists(), "{all}");
}

/// An agent's token is not in its environment (any process of the user could read it in
/// `/proc/PID/environ` and fly that UAV): the config says `token_fd` and the token comes over
/// that pipe. Run as a plain user (nobody, when the tests run as root), another process of
/// that same user cannot even read the agent's environment: the agent made itself
/// non-dumpable. The run still flies every agent (the token arrived).
#[test]
fn an_agents_token_is_not_in_its_environment() {
    use std::os::unix::fs::PermissionsExt;
    let dir = TempDir::new("token");
    std::fs::set_permissions(dir.path(), std::fs::Permissions::from_mode(0o777)).unwrap();
    let exe = env!("CARGO_BIN_EXE_firefleet");
    let as_nobody = |c: &mut Command| {
        c.args([
            "--reuid=65534",
            "--regid=65534",
            "--clear-groups",
            "env",
            "-u",
        ])
        .args(["XDG_RUNTIME_DIR", &format!("HOME={}", dir.path().display())]);
    };
    // SAFETY: getuid has no preconditions.
    let root = unsafe { libc::getuid() } == 0;
    let setpriv = crate::util::on_path("setpriv").filter(|p| {
        root && {
            let mut c = Command::new(p);
            as_nobody(&mut c);
            c.args(["test", "-x", exe])
                .status()
                .is_ok_and(|s| s.success())
        }
    });
    let args = [
        "run",
        "--agents",
        "3",
        "--duration",
        "8",
        "--realtime-factor",
        "2",
        "--no-plots",
        "--out",
    ];
    let out_dir = dir.join("r");
    let mut c = match &setpriv {
        Some(p) => {
            let mut c = Command::new(p);
            as_nobody(&mut c);
            c.arg(exe);
            c
        }
        None => ff(),
    };
    c.current_dir(dir.path()).args(args).arg(&out_dir);
    let g = Guarded::spawn(c);
    let t0 = std::time::Instant::now();
    let ticks = out_dir.join("ticks.csv");
    while std::fs::read_to_string(&ticks).map_or(0, |t| t.lines().count()) < 3 {
        assert!(t0.elapsed() < T, "the run never ticked");
        std::thread::sleep(Duration::from_millis(50));
    }
    let agents: Vec<i32> = crate::util::children_of(g.pid())
        .into_iter()
        .filter(|(_, cmd)| cmd.trim_end().ends_with(" agent"))
        .map(|(p, _)| p)
        .collect();
    assert_eq!(agents.len(), 3, "{:?}", crate::util::children_of(g.pid()));
    for pid in agents {
        let env = std::fs::read(format!("/proc/{pid}/environ")).unwrap();
        let config = env
            .split(|b| *b == 0)
            .find_map(|kv| kv.strip_prefix(b"FIREFLEET_AGENT_CONFIG="))
            .expect("the agent's config");
        let v: serde_json::Value = serde_json::from_slice(config).unwrap();
        assert!(
            v.get("token").is_none(),
            "the token is in the environment: {v}"
        );
        assert_eq!(v["token_fd"], 3);
        if let Some(p) = &setpriv {
            let mut c = Command::new(p);
            as_nobody(&mut c);
            let peek = c
                .args(["cat", &format!("/proc/{pid}/environ")])
                .output()
                .unwrap();
            assert!(
                !peek.status.success(),
                "another process of the same user read agent {pid}'s environment"
            );
        }
    }
    let out = g.wait(T);
    assert!(out.status.success(), "{}", text(&out));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(s["completed"], true, "{s}");
}
