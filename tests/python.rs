//! External agents in Python (`examples/python/`, docs/protocol.md): the paper's law ported to
//! numpy flies what the Rust law flies, alone or in a mixed swarm, under faults; programs that
//! never attach or speak another protocol version never hang a run.
//!
//! The Python side needs a venv with `examples/python/requirements.txt`: it is made once in
//! the target directory (`target/python-venv`, from the package index) and reused until
//! requirements.txt changes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::OnceLock;
use std::time::Duration;

use crate::util::{RunEvent, TempDir, alive, count, events, run_with_watchdog, summary, text};

const T: Duration = Duration::from_secs(300);
/// Creating the venv downloads numpy and iceoryx2 on a fresh clone.
const VENV_T: Duration = Duration::from_secs(900);
/// How far the Python port may stray from the Rust law over the first 10 sim-s.
const TOLERANCE_M: f64 = 1e-3;

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn examples() -> PathBuf {
    repo().join("examples/python")
}

fn sh_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

fn toml_str(s: &str) -> String {
    format!("\"{}\"", s.replace('\\', r"\\").replace('"', "\\\""))
}

/// The venv's python, made on first use.
fn python() -> &'static Path {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(|| {
        crate::util::venv("python-venv", &examples().join("requirements.txt"), VENV_T)
            .unwrap_or_else(|e| panic!("{e}"))
            .0
    })
}

/// `--agent-cmd` for a Python program.
fn python_cmd(script: &Path) -> String {
    format!(
        "{} {}",
        sh_quote(python().to_str().unwrap()),
        sh_quote(script.to_str().unwrap())
    )
}

fn paper_agent_cmd() -> String {
    python_cmd(&examples().join("paper_agent.py"))
}

/// `firefleet run ARGS --out DIR/NAME` under the watchdog; its directory and output.
fn run(dir: &TempDir, name: &str, args: &[&str]) -> (PathBuf, Output) {
    let out_dir = dir.join(name);
    let mut all = vec![
        "run",
        "--quiet",
        "--no-plots",
        "--out",
        out_dir.to_str().unwrap(),
    ];
    all.extend_from_slice(args);
    let out = run_with_watchdog(&all, T);
    assert!(out.status.success(), "{name}: {}", text(&out));
    (out_dir, out)
}

/// trajectories.csv: (tick, id) → (sim time, x, y).
fn trajectories(dir: &Path) -> BTreeMap<(u64, u32), (f64, f64, f64)> {
    let text = std::fs::read_to_string(dir.join("trajectories.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let (tick, t, id, x, y) = (
        col("tick"),
        col("sim_time_s"),
        col("id"),
        col("x_m"),
        col("y_m"),
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let num = |i: usize| f[i].parse::<f64>().unwrap();
            (
                (f[tick].parse().unwrap(), f[id].parse().unwrap()),
                (num(t), num(x), num(y)),
            )
        })
        .collect()
}

/// Largest |Δx|, |Δy| between two runs over the rows up to `until_s`; every row of `a` in
/// that span must be in `b`.
fn deviation_m(a: &Path, b: &Path, until_s: f64) -> f64 {
    let (ta, tb) = (trajectories(a), trajectories(b));
    let mut worst: f64 = 0.0;
    let mut rows = 0;
    for (k, &(t, x, y)) in &ta {
        if t > until_s {
            continue;
        }
        let &(_, xb, yb) = tb.get(k).unwrap_or_else(|| panic!("row {k:?} missing"));
        worst = worst.max((x - xb).abs()).max((y - yb).abs());
        rows += 1;
    }
    assert!(rows > 0, "no rows up to {until_s} s");
    worst
}

fn assert_same_flight(rust: &Path, python: &Path) {
    let dev10 = deviation_m(rust, python, 10.0);
    let dev_all = deviation_m(rust, python, f64::INFINITY);
    let same_hash = summary(rust)["trajectory_sha256"] == summary(python)["trajectory_sha256"];
    eprintln!(
        "python vs rust: max deviation {dev10:.2e} m over 10 s, {dev_all:.2e} m over the run; identical trajectory hash: {same_hash}"
    );
    assert!(
        dev10 <= TOLERANCE_M,
        "the Python port strays {dev10} m from the Rust law within 10 s"
    );
    assert_eq!(
        trajectories(rust).len(),
        trajectories(python).len(),
        "row counts"
    );
}

#[test]
fn python_agents_fly_what_the_rust_law_flies() {
    let dir = TempDir::new("py-paper");
    let cmd = paper_agent_cmd();
    let common = ["--seed", "1", "--duration", "20"];
    let (py, _) = run(&dir, "py", &[&common[..], &["--agent-cmd", &cmd]].concat());
    let (rs, _) = run(&dir, "rs", &common);
    let s = summary(&py);
    assert_eq!(s["completed"], true, "{s}");
    assert_eq!(s["controllers"], serde_json::json!({"external": 10}));
    assert_eq!(
        summary(&rs)["controllers"],
        serde_json::json!({"paper": 10})
    );
    assert_eq!(s["processes"]["exited_clean"], 11, "{s}");
    assert_eq!(s["rejected_commands"], 0);
    assert_same_flight(&rs, &py);
}

/// With an imperfect radio the others' states come from the views service: a Python agent
/// reading its row flies exactly what the Rust agent flies.
#[test]
fn python_agents_hear_through_the_radio_as_rust_agents_do() {
    let dir = TempDir::new("py-radio");
    let plan = dir.join("comm.toml");
    std::fs::write(
        &plan,
        "[[fault]]\nat_s = 2.0\naction = \"drop\"\ntarget = \"all\"\nprobability = 0.4\nduration_s = 8.0\n\
         [[fault]]\nat_s = 4.0\naction = \"delay\"\ntarget = \"agent:1\"\nticks = 7\nduration_s = 6.0\n",
    )
    .unwrap();
    let scenario = dir.join("range.toml");
    std::fs::write(
        &scenario,
        "preset = \"paper-track-growing\"\nduration_s = 15.0\n[comm]\nrange_m = 25.0\n",
    )
    .unwrap();
    let common = [
        "--seed",
        "3",
        "--scenario",
        scenario.to_str().unwrap(),
        "--faults",
        plan.to_str().unwrap(),
    ];
    let cmd = paper_agent_cmd();
    let (py, _) = run(&dir, "py", &[&common[..], &["--agent-cmd", &cmd]].concat());
    let (rs, _) = run(&dir, "rs", &common);
    let s = summary(&py);
    assert_eq!(s["completed"], true, "{s}");
    assert!(s["comm"]["dropped"].as_u64().unwrap() > 0, "{s}");
    assert_eq!(s["comm"], summary(&rs)["comm"]);
    assert_eq!(s["deadline_misses"], 0, "every views sample arrived: {s}");
    assert_same_flight(&rs, &py);
}

/// A harder world — fuel map, wind shift, 120 m sensing, finite tanks and two bases: the
/// Python paper agent filters what it senses, flies home when empty and fights again when
/// refilled, exactly as the Rust law does. The far field is off (the Python port sums every
/// cell exactly; `paper_agent.py` says so).
#[test]
fn python_agents_fly_home_to_refill_as_the_rust_law_does() {
    let dir = TempDir::new("py-tanks");
    let scenario = dir.join("tanks.toml");
    std::fs::write(
        &scenario,
        "preset = \"hard-tanks-small\"\nduration_s = 100.0\n[control]\nfar_field_theta = 0.0\n",
    )
    .unwrap();
    let common = ["--scenario", scenario.to_str().unwrap()];
    let cmd = paper_agent_cmd();
    let (py, _) = run(&dir, "py", &[&common[..], &["--agent-cmd", &cmd]].concat());
    let (rs, _) = run(&dir, "rs", &common);
    let s = summary(&py);
    assert_eq!(s["completed"], true, "{s}");
    assert!(s["refills"].as_u64().unwrap() > 0, "no UAV went home: {s}");
    assert_eq!(s["refills"], summary(&rs)["refills"]);
    assert_eq!(s["rejected_commands"], 0);
    assert_same_flight(&rs, &py);
    assert_eq!(
        s["trajectory_sha256"],
        summary(&rs)["trajectory_sha256"],
        "bit for bit over the whole run"
    );
}

#[test]
fn a_mixed_swarm_of_rust_and_python_agents_flies_as_the_rust_one() {
    let dir = TempDir::new("py-mixed");
    let scenario = dir.join("mixed.toml");
    std::fs::write(
        &scenario,
        format!(
            "preset = \"paper-suppress-single\"\nduration_s = 20.0\n\n[[control.agents]]\nids = [8, 9]\ncommand = {}\nlabel = \"py\"\n",
            toml_str(&paper_agent_cmd())
        ),
    )
    .unwrap();
    let (mixed, _) = run(
        &dir,
        "mixed",
        &["--seed", "1", "--scenario", scenario.to_str().unwrap()],
    );
    let (rs, _) = run(&dir, "rs", &["--seed", "1", "--duration", "20"]);
    let s = summary(&mixed);
    assert_eq!(s["completed"], true, "{s}");
    assert_eq!(
        s["controllers"],
        serde_json::json!({"paper": 8, "external:py": 2})
    );
    assert_same_flight(&rs, &mixed);
}

#[test]
fn python_agents_take_kill_term_and_hang_faults_as_rust_agents_do() {
    // A term fault must end the program cleanly, and the SIGCONT that ends a hang must not
    // (it interrupts the bindings' wait); then the planned timeline is flown exactly.
    let dir = TempDir::new("py-faults");
    let plan = dir.join("plan.toml");
    std::fs::write(
        &plan,
        "restart = \"always\"\n\
         [[fault]]\nat_s = 3.0\naction = \"kill\"\ntarget = \"agent:3\"\n\
         [[fault]]\nat_s = 5.0\naction = \"term\"\ntarget = \"agent:4\"\n\
         [[fault]]\nat_s = 6.0\naction = \"hang\"\ntarget = \"agent:5\"\nduration_s = 2.0\n",
    )
    .unwrap();
    let cmd = paper_agent_cmd();
    let common = [
        "--seed",
        "1",
        "--duration",
        "12",
        "--faults",
        plan.to_str().unwrap(),
    ];
    let (py, _) = run(&dir, "py", &[&common[..], &["--agent-cmd", &cmd]].concat());
    let (rs, _) = run(&dir, "rs", &common);
    let (s, r) = (summary(&py), summary(&rs));
    assert_eq!(s["processes"], r["processes"], "{:#?}", events(&py));
    let outcome = |s: &serde_json::Value| -> Vec<String> {
        s["faults"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| {
                format!(
                    "{} {} restarted={} rejoin_tick={}",
                    f["action"], f["detected_by"], f["restarted"], f["rejoin_tick"]
                )
            })
            .collect()
    };
    assert_eq!(outcome(&s), outcome(&r));
    assert_same_flight(&rs, &py);
}

#[test]
fn a_program_that_never_attaches_does_not_hang_the_run() {
    let dir = TempDir::new("py-never");
    let (out, _) = run(
        &dir,
        "r",
        &[
            "--agents",
            "3",
            "--duration",
            "2",
            "--rejoin-timeout-s",
            "2",
            "--agent-cmd",
            "sleep 600",
        ],
    );
    let s = summary(&out);
    assert_eq!(s["completed"], true, "{s}");
    let ev = events(&out);
    assert_eq!(
        count(&ev, |e| matches!(e, RunEvent::AgentNeverAttached { .. })),
        3,
        "{ev:#?}"
    );
    // The sleeping programs were ended with the run.
    for l in &ev {
        if let RunEvent::Spawn {
            who: firefleet_common::rundir::events::Who::Agent { .. },
            pid: Some(pid),
        } = l.event
        {
            assert!(!alive(pid), "agent program {pid} outlived the run");
        }
    }
}

#[test]
fn a_program_of_another_protocol_version_is_refused_with_the_reason() {
    let dir = TempDir::new("py-version");
    let script = dir.join("version4.py");
    std::fs::write(
        &script,
        format!(
            "import sys\n\
             sys.path.insert(0, {examples:?})\n\
             import firefleet_agent as ff\n\
             agent = ff.Agent(ff.load_config())\n\
             agent.msg.protocol_version = 4  # every message says version 4\n\
             sys.exit(agent.loop(lambda obs: (0.0, 0.0)))\n",
            examples = examples().to_str().unwrap()
        ),
    )
    .unwrap();
    let cmd = python_cmd(&script);
    let (out, _) = run(
        &dir,
        "r",
        &[
            "--agents",
            "2",
            "--duration",
            "2",
            "--rejoin-timeout-s",
            "2",
            "--agent-cmd",
            &cmd,
        ],
    );
    let s = summary(&out);
    assert_eq!(s["completed"], true, "{s}");
    let ev = events(&out);
    let rejected: Vec<&RunEvent> = ev
        .iter()
        .map(|l| &l.event)
        .filter(|e| matches!(e, RunEvent::AgentRejected { .. }))
        .collect();
    // Each agent's first refusal of its kind, with what it said.
    assert_eq!(rejected.len(), 2, "{ev:#?}");
    assert!(
        rejected
            .iter()
            .all(|e| matches!(e, RunEvent::AgentRejected {
            reason: firefleet_common::agent_to_world::Refusal::ProtocolVersion,
            why,
            ..
        } if why.contains("version 4"))),
        "{rejected:#?}"
    );
    assert_eq!(
        count(&ev, |e| matches!(e, RunEvent::AgentNeverAttached { .. })),
        2,
        "{ev:#?}"
    );
    // Every refusal is counted: two agents re-sending their hello for 2 s.
    let per_agent = s["refusals"]["by_agent"].as_array().unwrap();
    assert_eq!(per_agent.len(), 2, "{s}");
}
