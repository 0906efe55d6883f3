//! The learning environment (`python/`, docs/learning.md): the package builds and installs
//! into a venv from the package index, passes PettingZoo's and Gymnasium's API checkers, is
//! deterministic, applies fault plans and refuses NaN (`python/tests/env_checks.py`); and a
//! policy's env rollout and its flight as one process per UAV (`--agent-cmd
//! examples/python/policy_agent.py`) give the same `trajectory_sha256`, without faults and
//! with a kill and a radio drop.
//!
//! The venv (`target/learn-venv`) is made once from `python/requirements-test.txt` and kept
//! until that file changes; the package itself is reinstalled from this checkout by every
//! test run (maturin builds it into the workspace's target directory).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::Duration;

use crate::util::{TempDir, checked_step, run_group, run_with_watchdog, summary, text};

/// Making the venv downloads its packages on a fresh clone; building the package compiles
/// the binding crate (the workspace's release build is reused).
const INSTALL_T: Duration = Duration::from_secs(1200);
const T: Duration = Duration::from_secs(300);

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The venv's python with the package of this checkout installed (one test process at a
/// time: a file lock).
fn python() -> &'static Path {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(|| {
        venv("learn-venv", "python/requirements-test.txt").unwrap_or_else(|e| panic!("{e}"))
    })
}

/// `target/NAME` made from `requirements` (kept until that file changes) with the package
/// of this checkout installed; the failing step's output on failure.
fn venv(name: &str, requirements: &str) -> Result<PathBuf, String> {
    let (py, _lock) = crate::util::venv(name, &repo().join(requirements), INSTALL_T)?;
    let bin = py.parent().expect("the venv's bin").to_path_buf();
    // The package of this checkout, its dependencies already in the venv.
    let mut pip = Command::new(&py);
    pip.args([
        "-m",
        "pip",
        "install",
        "--disable-pip-version-check",
        "-q",
        "--no-deps",
        "--no-build-isolation",
        "--force-reinstall",
    ])
    .arg(repo().join("python"));
    // Without build isolation the build backend is the venv's own maturin: on the PATH.
    let path = std::env::var("PATH").unwrap_or_default();
    pip.env("PATH", format!("{}:{path}", bin.display()));
    checked_step("pip install ./python", pip, INSTALL_T)?;
    Ok(py)
}

/// Ray RLlib's PPO trains on the env under RLlib's own PettingZoo wrapper for two
/// iterations (`examples/python/learn/rllib_ppo.py`), when Ray and torch install here from
/// the package index (about 6 GB, 3 minutes on a fresh venv); if they do not, the test
/// says SKIP and why.
#[test]
fn rllib_trains_on_the_env_when_ray_installs() {
    let py = match venv("rllib-venv", "python/requirements-rllib.txt") {
        Ok(py) => py,
        Err(e) => {
            eprintln!(
                "SKIP: Ray RLlib did not install here: {}",
                &e[..e.len().min(2000)]
            );
            return;
        }
    };
    let dir = TempDir::new("rllib");
    let mut cmd = Command::new(py);
    cmd.arg(repo().join("examples/python/learn/rllib_ppo.py"))
        .args(["--iterations", "2", "--duration-s", "10", "--batch", "800"])
        .args(["--runners", "1"])
        .current_dir(dir.path())
        // Ray's session files and its token stay in the test's directory.
        .env("RAY_TMPDIR", dir.path())
        .env("HOME", dir.path());
    // Ray starts helpers (its GCS, raylet, workers): in the script's process group, which
    // is SIGKILLed whole at the deadline and after the script's exit.
    let out = run_group(cmd, T);
    assert!(out.status.success(), "rllib_ppo.py failed:\n{}", text(&out));
    let out = text(&out);
    let returns: Vec<f64> = out
        .lines()
        .filter_map(|l| l.split("episode return mean ").nth(1))
        .filter_map(|r| r.split(',').next()?.trim().parse().ok())
        .collect();
    assert_eq!(returns.len(), 2, "two iterations reported:\n{out}");
    assert!(returns.iter().all(|r| r.is_finite()), "{returns:?}\n{out}");
}

const FAULTS: &str = "[[fault]]\nat_s = 2.0\naction = \"kill\"\ntarget = \"agent:1\"\n\n\
    [[fault]]\nat_s = 1.0\naction = \"drop\"\ntarget = \"all\"\nprobability = 0.3\nduration_s = 10.0\n";

/// The env's checks pass, and the policy's process runs hash as its env rollouts.
#[test]
fn the_env_passes_its_checks_and_a_deployed_policy_flies_the_env_rollout() {
    let dir = TempDir::new("learn");
    let faults = dir.join("faults.toml");
    std::fs::write(&faults, FAULTS).unwrap();
    let mut checks = Command::new(python());
    checks
        .arg(repo().join("python/tests/env_checks.py"))
        .arg(dir.path())
        .arg(&faults);
    let out =
        checked_step("python/tests/env_checks.py", checks, T).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(out.matches("ok: ").count(), 8, "every check ran:\n{out}");
    let rollouts: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("rollouts.json")).unwrap()).unwrap();
    let agent_cmd = format!(
        "'{}' '{}' '{}'",
        python().display(),
        repo().join("examples/python/policy_agent.py").display(),
        dir.join("policy.npz").display()
    );
    let duration = rollouts["duration_s"].as_f64().unwrap().to_string();
    for (name, key, plan) in [
        ("plain", "seed3", None),
        ("faults", "seed3_faults", Some(&faults)),
    ] {
        let run_dir = dir.join(name);
        let mut args = vec![
            "run",
            "--preset",
            "hard-tanks-small",
            "--seed",
            "3",
            "--duration",
            &duration,
            "--quiet",
            "--no-plots",
            "--agent-cmd",
            &agent_cmd,
            "--out",
            run_dir.to_str().unwrap(),
        ];
        if let Some(p) = plan {
            args.extend(["--faults", p.to_str().unwrap()]);
        }
        let out = run_with_watchdog(&args, T);
        assert!(out.status.success(), "{name}: {}", text(&out));
        let s = summary(&run_dir);
        assert_eq!(
            s["trajectory_sha256"], rollouts[key],
            "{name}: the process run and the env rollout of the same policy and seed"
        );
    }
}
