//! The lattice benchmark (`docs/benchmarks.md`): firefleet's lattice burns like an
//! independent reference written from Haksar & Schwager's rules (`scripts/lattice_reference.py`,
//! Python's own random stream), their heuristic reproduced flies like the reference's, and a
//! lattice run is one run whatever the transport, across a world restored from its
//! checkpoint, with its measures in `summary.json`.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use crate::util::{
    Guarded, RunEvent, TempDir, count, eval_rows, events, on_path, quiet_eval, run_with_watchdog,
    summary, text,
};

const T: Duration = Duration::from_secs(300);

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The reference's healthy fractions and fire steps over seeds 0..n.
fn reference(seeds: usize, uavs: usize) -> (Vec<f64>, Vec<f64>) {
    let py = on_path("python3").expect("python3 runs the reference");
    let mut cmd = Command::new(py);
    cmd.arg(repo().join("scripts/lattice_reference.py")).args([
        "--seeds",
        &seeds.to_string(),
        "--uavs",
        &uavs.to_string(),
    ]);
    let out = Guarded::spawn(cmd).wait(T);
    assert!(out.status.success(), "{}", text(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let list = |k: &str| -> Vec<f64> {
        v[k].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    (list("healthy_fraction"), list("steps"))
}

/// firefleet's healthy fractions and fire steps: `eval` of `preset` with `law` over seeds 1..=n.
fn ours(dir: &TempDir, preset: &str, law: &str, seeds: usize) -> (Vec<f64>, Vec<f64>) {
    let out = dir.join(&format!("eval-{law}"));
    let o = quiet_eval(
        &[
            "--scenarios",
            preset,
            "--controllers",
            law,
            "--seeds",
            &format!("1-{seeds}"),
            "--out",
            out.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success(), "{}", text(&o));
    eval_rows(&out)
        .iter()
        .map(|r| {
            let f = |k: &str| r[k].parse::<f64>().unwrap();
            (f("healthy_fraction"), f("lattice_steps"))
        })
        .unzip()
}

fn mean_se(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, (var / n).sqrt())
}

/// The two means agree within `z` standard errors of their difference (plus `floor`, for
/// quantities that hardly vary).
fn agree(what: &str, a: &[f64], b: &[f64], z: f64, floor: f64) {
    let ((ma, sa), (mb, sb)) = (mean_se(a), mean_se(b));
    let tol = z * sa.hypot(sb) + floor;
    assert!(
        (ma - mb).abs() <= tol,
        "{what}: firefleet {ma:.4} ± {sa:.4}, reference {mb:.4} ± {sb:.4}: differ by more than {tol:.4}"
    );
}

#[test]
fn the_uncontrolled_lattice_burns_like_the_independent_reference() {
    let dir = TempDir::new("lattice-none");
    let (h, s) = ours(&dir, "lattice-10", "none", 60);
    let (rh, rs) = reference(60, 0);
    // Without UAVs the fire takes nearly the whole forest after about 140 fire steps.
    agree("fire steps", &s, &rs, 4.0, 0.5);
    agree("healthy fraction", &h, &rh, 4.0, 0.0005);
    let (m, _) = mean_se(&h);
    assert!(
        m < 0.02,
        "the uncontrolled fire must burn nearly everything: {m}"
    );
}

#[test]
fn their_heuristic_reproduced_saves_as_much_forest_as_the_reference_heuristic() {
    let dir = TempDir::new("lattice-haksar");
    let (h, _) = ours(&dir, "lattice-10", "haksar", 80);
    let (rh, _) = reference(80, 10);
    // The healthy fraction is bimodal (the fire is stopped early or not at all), so the
    // standard errors are wide; a broken treatment or a lost UAV is far outside them.
    agree("healthy fraction", &h, &rh, 3.5, 0.0);
    let (m, _) = mean_se(&h);
    assert!(m > 0.15, "the heuristic must save forest: {m}");
}

#[test]
fn a_lattice_run_is_one_run_over_ipc_in_process_and_across_a_world_restore() {
    let dir = TempDir::new("lattice-run");
    let plan = dir.join("kill.toml");
    std::fs::write(
        &plan,
        "restart = \"on-failure\"\n[[fault]]\nat_s = 40.0\naction = \"kill\"\ntarget = \"world\"\n",
    )
    .unwrap();
    let run = |name: &str, extra: &[&str]| {
        let out = dir.join(name);
        let mut args = vec![
            "run",
            "--preset",
            "lattice-10",
            "--controller",
            "frontier",
            "--seed",
            "4",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let o = run_with_watchdog(&args, T);
        assert!(o.status.success(), "{name}: {}", text(&o));
        (summary(&out), out)
    };
    let (a, _) = run("inproc", &["--transport", "inproc"]);
    let (b, _) = run("ipc", &[]);
    let plan = plan.to_str().unwrap();
    let (k, kdir) = run("ipc-world-kill", &["--faults", plan]);
    let hash = |s: &serde_json::Value| s["trajectory_sha256"].as_str().unwrap().to_string();
    assert_eq!(hash(&a), hash(&b), "in-process and over ipc");
    assert_eq!(hash(&a), hash(&k), "across the world's restore");
    assert_eq!(
        count(&events(&kdir), |e| matches!(
            e,
            RunEvent::WorldRestored { .. }
        )),
        1
    );
    let l = &a["lattice"];
    assert_eq!(l, &b["lattice"]);
    let cells = 2500.0;
    let healthy = l["healthy_cells"].as_f64().unwrap();
    assert_eq!(healthy, cells - a["affected_cells"].as_f64().unwrap());
    assert_eq!(l["healthy_fraction"].as_f64().unwrap(), healthy / cells);
    // Their step count: the ignition is step 1, then one a fire step (6 s) until it is out.
    let out_s = a["fire_out_time_s"].as_f64().expect("frontier puts it out");
    assert_eq!(l["steps"].as_f64().unwrap(), 1.0 + out_s / 6.0);
    assert!(a["suppressant_used_cells"].as_u64().unwrap() > 0);
}

#[test]
fn the_none_law_treats_nothing_and_holds_still() {
    let dir = TempDir::new("lattice-hold");
    let out = dir.join("none");
    let o = run_with_watchdog(
        &[
            "run",
            "--preset",
            "lattice-50",
            "--controller",
            "none",
            "--transport",
            "inproc",
            "--out",
            out.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success(), "{}", text(&o));
    let s = summary(&out);
    assert_eq!(
        s["suppressant_used_cells"], 0,
        "the baseline treats nothing"
    );
    assert!(s["lattice"]["healthy_fraction"].as_f64().unwrap() < 0.05);
    // It holds: every UAV's last position is its first.
    let csv = std::fs::read_to_string(out.join("trajectories.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let (t, x, y) = (
        header.iter().position(|h| *h == "tick").unwrap(),
        header.iter().position(|h| *h == "x_m").unwrap(),
        header.iter().position(|h| *h == "y_m").unwrap(),
    );
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let first: Vec<(&str, &str)> = rows
        .iter()
        .filter(|r| r[t] == "0")
        .map(|r| (r[x], r[y]))
        .collect();
    let last_tick = rows.last().unwrap()[t];
    let last: Vec<(&str, &str)> = rows
        .iter()
        .filter(|r| r[t] == last_tick)
        .map(|r| (r[x], r[y]))
        .collect();
    assert_eq!(first.len(), 50);
    assert_eq!(first, last);
}

/// The lattice's traffic rules (`agent/src/laws/lattice_traffic.rs`, `docs/benchmarks.md` §4)
/// keep `frontier` and `sweep` apart where they used to meet: on every lattice preset both
/// laws had near misses before (`sweep` on every seed, a median of 6–120 ticks a run;
/// `frontier` stacked its UAVs on the base's point, 28–641 a run capped). Now no UAV ends a
/// tick within a parking slot's spacing (2.5 m at the 1 m default limit) of another, and
/// the refilling swarm does not jam at the base: the capped runs put the fire out, most
/// saving most of the forest.
#[test]
fn frontier_and_sweep_fly_the_lattice_without_a_near_miss() {
    let dir = TempDir::new("lattice-safe");
    let out_dir = dir.join("e");
    let out = quiet_eval(
        &[
            "--scenarios",
            "lattice-10,lattice-100,lattice-50-capped,lattice-100-capped",
            "--controllers",
            "frontier,sweep",
            "--seeds",
            "1-4",
            "--out",
            out_dir.to_str().unwrap(),
        ],
        T,
    );
    assert!(out.status.success(), "{}", text(&out));
    let rows = eval_rows(&out_dir);
    assert_eq!(rows.len(), 32);
    let mut saved_capped = 0;
    for r in &rows {
        assert_eq!(r["near_miss_ticks"], "0", "a near miss: {r:?}");
        assert!(
            r["separation_min_m"].parse::<f64>().unwrap() >= 2.5 - 1e-9,
            "{r:?}"
        );
        assert!(!r["fire_out_time_s"].is_empty(), "still burning: {r:?}");
        if r["scenario"].ends_with("-capped") && r["healthy_fraction"].parse::<f64>().unwrap() > 0.8
        {
            saved_capped += 1;
        }
    }
    // Over seeds 1-4 the capped runs of both laws keep more than 80 % healthy in 13 of 16
    // (before the traffic rules `frontier` did in 3 of 4 at 100 UAVs, 1 of 4 at 50).
    assert!(saved_capped >= 12, "{saved_capped} of 16 capped runs saved");
}
