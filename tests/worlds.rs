//! Harder worlds than the paper's, from outside: a scenario file with its own fuel map (a
//! river of fuel 0), a wind shift, finite tanks and bases, run over both transports; and the
//! bad inputs a user gets wrong, each refused naming the key.

use std::path::Path;
use std::time::Duration;

use crate::util::{
    RunEvent, TempDir, count, eval_rows, events, ff, quiet_eval, run_with_watchdog, summary, text,
};

const T: Duration = Duration::from_secs(180);

/// A 200×120 m world in 1 m cells; the map (5 m cells) has a river of fuel 0 at x 110–120 m
/// and a fast patch (2.5) west of it. Two fires west of the river, the wind pushing east at
/// them and turning north-east at 60 s; 6 UAVs with tanks of 60 cells, a base each side.
fn write_world(dir: &Path) {
    let mut map = String::from(
        "ncols 40\nnrows 24\nxllcorner 0\nyllcorner 0\ncellsize 5\nNODATA_value -9999\n",
    );
    for _row in 0..24 {
        let vals: Vec<&str> = (0..40)
            .map(|c| match c {
                22 | 23 => "0",
                10..=15 => "2.5",
                _ => "1",
            })
            .collect();
        map += &(vals.join(" ") + "\n");
    }
    std::fs::create_dir_all(dir.join("maps")).unwrap();
    std::fs::write(dir.join("maps/river.asc"), map).unwrap();
    std::fs::write(
        dir.join("world.toml"),
        r#"preset = "hard-tanks-small"
agents = 6
duration_s = 150.0
[terrain]
width_m = 200.0
height_m = 120.0
cell_m = 1.0
[fire]
ignitions = [[60.0, 40.0], [80.0, 90.0]]
fuel_map = "maps/river.asc"
wind_speed_mps = 2.0
wind_dir_deg = 90.0
preburn_s = 600.0
[[fire.wind_schedule]]
at_s = 60.0
speed_mps = 3.0
dir_deg = 45.0
[vehicle]
tank_cells = 60
refill_s = 5.0
[start]
region_m = [0.0, 0.0, 100.0, 120.0]
[sensing]
range_m = 80.0
[[bases]]
x_m = 10.0
y_m = 10.0
[[bases]]
x_m = 190.0
y_m = 110.0
"#,
    )
    .unwrap();
}

/// One run of `scenario` with `how` (e.g. `["--transport", "inproc"]`) into `out`.
fn run(scenario: &Path, how: &[&str], out: &Path) -> serde_json::Value {
    let mut args = vec!["run", "--scenario", scenario.to_str().unwrap()];
    args.extend_from_slice(how);
    args.extend_from_slice(&["--quiet", "--no-plots", "--out", out.to_str().unwrap()]);
    let o = run_with_watchdog(&args, T);
    assert!(o.status.success(), "{how:?}: {}", text(&o));
    summary(out)
}

/// Every `.asc` snapshot of a run: the river's cells are always 4 (unburnable) and nothing
/// east of it ever burns (no fire starts there).
fn assert_river_holds(run: &Path) {
    let snaps = run.join("snapshots");
    let mut n = 0;
    let mut reached = false;
    for e in std::fs::read_dir(&snaps).unwrap().flatten() {
        let p = e.path();
        if p.extension().is_none_or(|x| x != "asc") {
            continue;
        }
        n += 1;
        let t = std::fs::read_to_string(&p).unwrap();
        for (row, line) in t.lines().skip(6).enumerate() {
            for (ix, v) in line.split_whitespace().enumerate() {
                let want = match ix {
                    110..=119 => Some("4"),
                    120.. => Some("0"),
                    _ => None,
                };
                if let Some(w) = want {
                    assert_eq!(v, w, "{}: row {row} col {ix}", p.display());
                }
                reached |= (100..110).contains(&ix) && v != "0";
            }
        }
    }
    assert!(n >= 3, "{n} snapshots");
    assert!(reached, "the fire never came within 10 m of the river");
}

/// The same harder world over ipc (on both wake paths) and in-process: the same trajectory
/// hash, refills logged in every event log, the river never burning, the run directory
/// holding its own fuel map — and the replay command from that directory alone gives the
/// same hash again.
#[test]
fn a_harder_world_runs_alike_over_both_transports_and_the_river_holds() {
    let tmp = TempDir::new("worlds");
    write_world(tmp.path());
    let scn = tmp.join("world.toml");
    let (a, b, c) = (tmp.join("inproc"), tmp.join("ipc"), tmp.join("semaphore"));
    let si = run(&scn, &["--transport", "inproc"], &a);
    let sp = run(&scn, &["--transport", "ipc"], &b);
    let ss = run(&scn, &["--transport", "ipc", "--wake", "semaphore"], &c);
    assert_eq!(si["trajectory_sha256"], sp["trajectory_sha256"]);
    assert_eq!(si["trajectory_sha256"], ss["trajectory_sha256"]);
    assert_eq!(sp["deadline_misses"], 0, "a disturbed run: rerun it");
    for (s, dir) in [(&si, &a), (&sp, &b), (&ss, &c)] {
        let refills = s["refills"].as_u64().unwrap();
        assert!(refills > 0, "no refill: {s}");
        let events = events(dir);
        let logged = count(&events, |e| matches!(e, RunEvent::Refill { .. })) as u64;
        assert_eq!(logged, refills, "{events:#?}");
        assert!(s["suppressant_used_cells"].as_u64().unwrap() > 0);
        assert!(s["burnt_area_m2"].as_f64().unwrap() > 1000.0, "{s}");
        assert_river_holds(dir);
        let resolved = std::fs::read_to_string(dir.join("scenario.toml")).unwrap();
        assert!(
            resolved.contains("fuel_map = \"fuel_map.asc\""),
            "{resolved}"
        );
        assert_eq!(
            std::fs::read_to_string(dir.join("fuel_map.asc")).unwrap(),
            std::fs::read_to_string(tmp.join("maps/river.asc")).unwrap()
        );
        let ticks = std::fs::read_to_string(dir.join("ticks.csv")).unwrap();
        let header: Vec<&str> = ticks.lines().next().unwrap().split(',').collect();
        let col = header
            .iter()
            .position(|c| *c == "suppressant_left_cells")
            .unwrap();
        let left: Vec<u64> = ticks
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
            .collect();
        assert_eq!(left[0], 6 * 60, "every UAV starts full");
        assert!(left.iter().any(|&l| l < 6 * 60));
    }
    // The run directory alone replays it (the map travels with it).
    let replay = tmp.join("replayed");
    let s = run(
        &a.join("scenario.toml"),
        &["--transport", "inproc"],
        &replay,
    );
    assert_eq!(s["trajectory_sha256"], si["trajectory_sha256"]);
}

/// Bad harder-world inputs are refused before anything runs, naming the key (and, for a
/// broken map, its file and line).
#[test]
fn bad_harder_world_inputs_are_refused_naming_the_key() {
    let tmp = TempDir::new("worlds-bad");
    write_world(tmp.path());
    let base = std::fs::read_to_string(tmp.join("world.toml")).unwrap();
    std::fs::write(
        tmp.join("maps/broken.asc"),
        "ncols 2\nnrows 1\nxllcorner 0\nyllcorner 0\ncellsize 200\n1 one\n",
    )
    .unwrap();
    std::fs::write(
        tmp.join("maps/small.asc"),
        "ncols 2\nnrows 1\nxllcorner 0\nyllcorner 0\ncellsize 50\n1 1\n",
    )
    .unwrap();
    for (what, edit, needles) in [
        (
            "base off the terrain",
            base.replace("x_m = 190.0", "x_m = 250.0"),
            vec!["bases[1].x_m", "off the terrain"],
        ),
        (
            "negative tank",
            base.replace("tank_cells = 60", "tank_cells = -60"),
            vec!["vehicle.tank_cells", "-60"],
        ),
        (
            "wind schedule out of order",
            base.replace(
                "dir_deg = 45.0\n",
                "dir_deg = 45.0\n[[fire.wind_schedule]]\nat_s = 30.0\nspeed_mps = 1.0\ndir_deg = 0.0\n",
            ),
            vec!["fire.wind_schedule[1].at_s", "in order"],
        ),
        (
            "unreadable map",
            base.replace("maps/river.asc", "maps/broken.asc"),
            vec!["fire.fuel_map", "broken.asc", "line 6"],
        ),
        (
            "map too small",
            base.replace("maps/river.asc", "maps/small.asc"),
            vec!["fire.fuel_map", "does not cover the terrain"],
        ),
        (
            "missing map",
            base.replace("maps/river.asc", "maps/none.asc"),
            vec!["fire.fuel_map", "none.asc"],
        ),
    ] {
        let p = tmp.join("bad.toml");
        std::fs::write(&p, &edit).unwrap();
        let out = run_with_watchdog(
            &[
                "run",
                "--scenario",
                p.to_str().unwrap(),
                "--transport",
                "inproc",
                "--quiet",
                "--out",
                tmp.join("never").to_str().unwrap(),
            ],
            T,
        );
        let msg = text(&out);
        assert!(!out.status.success(), "{what}: accepted\n{msg}");
        for n in needles {
            assert!(msg.contains(n), "{what}: no `{n}` in\n{msg}");
        }
        assert!(!tmp.join("never").exists(), "{what}: a run directory was made");
    }
    // `presets --show` documents every new key.
    let out = ff()
        .args(["presets", "--show", "hard-tanks-km2"])
        .output()
        .unwrap();
    let shown = String::from_utf8_lossy(&out.stdout);
    for key in [
        "tank_cells",
        "refill_s",
        "[[bases]]",
        "fuel_map = \"builtin:river-km2.asc\"",
        "[[fire.wind_schedule]]",
        "range_m",
        "far_field_theta",
    ] {
        assert!(shown.contains(key), "presets --show lacks {key}:\n{shown}");
    }
}

/// Near misses are counted, not enforced (`[safety] min_separation_m`; the paper's law, which
/// does not read the limit, so a wider one is crossed): the closest approach
/// is the run's minimum separation, with its pair and time; a larger limit counts more ticks
/// and pairs, a tiny one none; the ipc run counts what the in-process one does; an
/// impossible limit is refused by its key.
#[test]
fn near_misses_are_counted_with_the_closest_approach_and_its_pair() {
    let dir = TempDir::new("safety");
    let mut seen = Vec::new();
    for (name, limit, transport) in [
        ("wide", "5.0", "inproc"),
        ("tiny", "0.01", "inproc"),
        ("wide-ipc", "5.0", "ipc"),
    ] {
        let sc = dir.join(&format!("{name}.toml"));
        std::fs::write(
            &sc,
            format!(
                "preset = \"hard-tanks-small\"\nduration_s = 120.0\n[control]\ncontroller = \"paper\"\n\
                 [safety]\nmin_separation_m = {limit}\n"
            ),
        )
        .unwrap();
        let out_dir = dir.join(name);
        let out = run_with_watchdog(
            &[
                "run",
                "--scenario",
                sc.to_str().unwrap(),
                "--transport",
                transport,
                "--no-plots",
                "--out",
                out_dir.to_str().unwrap(),
            ],
            T,
        );
        assert!(out.status.success(), "{}", text(&out));
        let s = summary(&out_dir);
        let safety = s["safety"].clone();
        assert_eq!(safety["closest_m"], s["separation_min_m"], "{safety}");
        let pair = safety["closest_pair"].as_array().unwrap();
        assert!(pair[0].as_u64() < pair[1].as_u64() && pair[1].as_u64() < Some(8));
        seen.push(safety);
    }
    let ticks = |i: usize| seen[i]["near_miss_ticks"].as_u64().unwrap();
    assert!(
        ticks(0) > 0 && seen[0]["near_miss_pairs"].as_u64() > Some(0),
        "{seen:?}"
    );
    assert_eq!(ticks(1), 0, "{seen:?}");
    assert_eq!(seen[0], seen[2], "ipc counts what inproc does");

    std::fs::write(
        dir.join("bad.toml"),
        "preset = \"hard-tanks-small\"\n[safety]\nmin_separation_m = -1.0\n",
    )
    .unwrap();
    let out = run_with_watchdog(&["check", dir.join("bad.toml").to_str().unwrap()], T);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        text(&out).contains("safety.min_separation_m"),
        "{}",
        text(&out)
    );
}

/// `sweep` keeps its distance (docs/eval.md §2, step 5) where it used to come within a metre:
/// on `hard-tanks-small` every seed had 10–42 near-miss ticks (0.06–0.48 m) before the
/// predicted-approach push and the parking slots at the bases; now none of seeds 1–6 has
/// one, and each fire is still out. A wider `[safety]` limit is kept too: the law reads it.
#[test]
fn sweep_flies_hard_tanks_small_without_a_near_miss() {
    let dir = TempDir::new("sweep-safe");
    let wide = dir.join("wide.toml");
    std::fs::write(
        &wide,
        "preset = \"hard-tanks-small\"\n[safety]\nmin_separation_m = 1.5\n",
    )
    .unwrap();
    let out_dir = dir.join("e");
    let scenarios = format!("hard-tanks-small,{}", wide.display());
    let out = quiet_eval(
        &[
            "--scenarios",
            &scenarios,
            "--controllers",
            "sweep",
            "--seeds",
            "1-6",
            "--out",
            out_dir.to_str().unwrap(),
        ],
        T,
    );
    assert!(out.status.success(), "{}", text(&out));
    let rows = eval_rows(&out_dir);
    assert_eq!(rows.len(), 12);
    for r in &rows {
        assert_eq!(r["near_miss_ticks"], "0", "a near miss: {r:?}");
        assert!(
            !r["fire_out_time_s"].is_empty(),
            "the fire is not out: {r:?}"
        );
        let limit = if r["scenario"] == "wide" { 1.5 } else { 1.0 };
        assert!(
            r["separation_min_m"].parse::<f64>().unwrap() >= limit,
            "{r:?}"
        );
    }
}
