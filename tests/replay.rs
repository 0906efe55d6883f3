//! The replay page in a real browser: headless Chromium opens a run's `replay.html` from disk
//! with every host name unresolvable, and what the page reports it drew at a chosen time
//! (`#t=S&state` writes `window.replay.state()` into the DOM, `--dump-dom` prints it) is
//! checked against the run's own files: the fire cells of the snapshot, every UAV where
//! trajectories.csv has it, the killed agent drawn as down, the kill on the timeline, and
//! nothing loaded from anywhere.
//!
//! Chromium is the Debian package `chromium`; a machine without it gets it installed here
//! (CI starts clean). Only a machine without apt-get skips, and says so.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use firefleet_common::rundir::{self, SnapshotRow, TrajectoryRow, read_asc, read_rows};

use crate::util::{TempDir, debian_tool, run_group, run_with_watchdog, text};

const T: Duration = Duration::from_secs(120);
const BROWSER_T: Duration = Duration::from_secs(90);

/// The chromium binary, installed with apt-get when missing; `None` (skip) only when there
/// is no apt-get to install it with.
fn chromium() -> Option<PathBuf> {
    static BROWSER: OnceLock<Option<PathBuf>> = OnceLock::new();
    BROWSER
        .get_or_init(|| debian_tool("chromium", "chromium"))
        .clone()
}

/// Opens `page#FRAGMENT&state` in headless Chromium, a fresh profile each time, with the
/// network unreachable (every host name maps to nothing), and returns the page's `state()`
/// as it last wrote it into the DOM (at the start, and when playback stops).
fn page_state(browser: &Path, page: &Path, fragment: &str, tmp: &TempDir) -> serde_json::Value {
    static PROFILES: AtomicUsize = AtomicUsize::new(0);
    let profile = tmp.join(&format!(
        "chromium-profile-{}",
        PROFILES.fetch_add(1, Ordering::Relaxed)
    ));
    let mut cmd = Command::new(browser);
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--host-resolver-rules=MAP * ~NOTFOUND",
        "--window-size=1280,900",
        "--virtual-time-budget=5000",
        "--dump-dom",
    ])
    .arg(format!("--user-data-dir={}", profile.display()))
    .arg(format!("file://{}#{fragment}&state", page.display()));
    let out = run_group(cmd, BROWSER_T);
    let dom = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "chromium failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let start = dom
        .find("id=\"replay-state\"")
        .and_then(|i| dom[i..].find('>').map(|j| i + j + 1))
        .unwrap_or_else(|| panic!("no #replay-state in the DOM:\n{dom}"));
    let end = start + dom[start..].find("</pre>").expect("</pre>");
    let json = dom[start..end]
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&amp;", "&");
    assert!(
        !json.is_empty(),
        "the page wrote no state (its script failed?):\n{dom}"
    );
    serde_json::from_str(&json).unwrap_or_else(|e| panic!("state is not JSON ({e}): {json}"))
}

/// What could make a browser fetch something: none of it may be in the page.
fn assert_offline(html: &str) {
    for needle in [
        "http://",
        "https://",
        "//cdn",
        "<link",
        "<img",
        "<iframe",
        " src=",
        "@import",
        "url(",
        "fetch(",
        "XMLHttpRequest",
        "import(",
        "WebSocket",
    ] {
        assert!(!html.contains(needle), "replay.html contains `{needle}`");
    }
    assert!(html.contains("Content-Security-Policy") && html.contains("default-src 'none'"));
}

fn num(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn the_replay_page_draws_the_fire_and_the_uavs_offline_with_the_kill_marked() {
    let dir = TempDir::new("replay");
    let plan = dir.join("plan.toml");
    std::fs::write(
        &plan,
        "restart = \"on-failure\"\n[[fault]]\nat_s = 10.0\naction = \"kill\"\ntarget = \"agent:1\"\n",
    )
    .unwrap();
    let run = dir.join("r");
    let out = run_with_watchdog(
        &[
            "run",
            "--quiet",
            "--seed",
            "4",
            "--agents",
            "6",
            "--duration",
            "30",
            "--faults",
            plan.to_str().unwrap(),
            "--out",
            run.to_str().unwrap(),
        ],
        T,
    );
    assert!(out.status.success(), "{}", text(&out));
    let page = run.join("replay.html");
    let html = std::fs::read_to_string(&page).expect("replay.html in the run directory");
    assert!(html.len() < 2_000_000, "{} bytes", html.len());
    assert_offline(&html);

    // The chosen time: the first tick at which the killed agent's UAV is flown by the
    // failsafe (the kill lands at 10 s; the restarted agent rejoins a little later).
    let traj: Vec<TrajectoryRow> = read_rows(&run.join(rundir::TRAJECTORIES_CSV)).unwrap();
    let down = traj
        .iter()
        .find(|r| r.id == 1 && !r.alive)
        .expect("agent 1 flown by the failsafe after its kill");
    let t_s = down.sim_time_s;
    assert!((10.0..15.0).contains(&t_s), "{t_s}");
    let at: Vec<&TrajectoryRow> = traj.iter().filter(|r| r.tick == down.tick).collect();
    assert_eq!(at.len(), 6);
    // The fire as the latest snapshot at or before that time has it.
    let snaps: Vec<SnapshotRow> = read_rows(
        &run.join(rundir::SNAPSHOT_DIR)
            .join(rundir::SNAPSHOT_INDEX_CSV),
    )
    .unwrap();
    let snap = snaps
        .iter()
        .rev()
        .find(|s| s.sim_time_s <= t_s + 1e-6)
        .unwrap();
    let grid =
        read_asc(&std::fs::read_to_string(run.join(rundir::SNAPSHOT_DIR).join(&snap.asc)).unwrap())
            .unwrap();
    let burning = grid.values.iter().filter(|v| **v == 1.0).count();
    assert!(burning > 0, "a fire at {t_s} s");

    let Some(browser) = chromium() else { return };
    let s = page_state(&browser, &page, &format!("t={t_s}"), &dir);
    let ctx = format!("state: {s}");
    assert!((num(&s["t_s"]) - t_s).abs() < 1e-9, "{ctx}");
    assert!((num(&s["frame_t_s"]) - t_s).abs() < 1e-6, "{ctx}");
    assert!(
        (num(&s["snapshot_t_s"]) - snap.sim_time_s).abs() < 1e-6,
        "{ctx}"
    );
    assert_eq!(s["burning_cells_drawn"], burning, "{ctx}");
    assert!(num(&s["pixels"]["burning"]) > 0.0, "{ctx}");
    assert!(num(&s["pixels"]["uav"]) > 0.0, "{ctx}");
    assert!(num(&s["map_colours"]) >= 20.0, "{ctx}");
    // Every UAV drawn where the table has it (1 cm quantisation), the killed one as down.
    let uavs = s["uavs"].as_array().expect("uavs");
    assert_eq!(uavs.len(), 6, "{ctx}");
    for u in uavs {
        let id = u["id"].as_u64().unwrap() as usize;
        let r = at.iter().find(|r| r.id == id).unwrap();
        assert!(
            (num(&u["x_m"]) - r.x_m).abs() < 0.01 && (num(&u["y_m"]) - r.y_m).abs() < 0.01,
            "UAV {id} drawn at ({}, {}), flown at ({}, {})",
            u["x_m"],
            u["y_m"],
            r.x_m,
            r.y_m
        );
        assert_eq!(u["alive"], r.alive, "UAV {id}");
        assert!(u["tank"].is_null(), "unlimited tanks draw no level: {u}");
    }
    assert_eq!(
        s["failsafe_drawn"],
        at.iter().filter(|r| !r.alive).count(),
        "{ctx}"
    );
    // The kill is on the timeline, and it is on now.
    let kill = s["fault_windows"]
        .as_array()
        .unwrap()
        .iter()
        .find(|w| w["label"] == "kill agent:1")
        .unwrap_or_else(|| panic!("no kill window: {ctx}"));
    assert!(
        num(&kill["t0_s"]) <= t_s && t_s < num(&kill["t1_s"]),
        "{kill}"
    );
    assert!(
        s["faults_now"]
            .as_array()
            .unwrap()
            .contains(&"kill agent:1".into()),
        "{ctx}"
    );
    // Nothing was loaded, and nothing was refused by the page's policy either.
    assert_eq!(s["resources"], serde_json::json!([]), "{ctx}");
    assert_eq!(s["csp_violations"], 0, "{ctx}");

    // Played from there at 100×, it stops at the end with every UAV where the last tick has it.
    let end = page_state(&browser, &page, &format!("t={t_s}&speed=100&play"), &dir);
    let last = traj.last().unwrap();
    assert_eq!(end["playing"], false, "{end}");
    assert!((num(&end["t_s"]) - last.sim_time_s).abs() < 1e-6, "{end}");
    let at_end: Vec<&TrajectoryRow> = traj.iter().filter(|r| r.tick == last.tick).collect();
    for u in end["uavs"].as_array().unwrap() {
        let r = at_end.iter().find(|r| r.id as u64 == u["id"]).unwrap();
        assert!((num(&u["x_m"]) - r.x_m).abs() < 0.01, "{u} vs {r:?}");
    }

    // `firefleet plot DIR` rebuilds the page from the files alone, byte for byte.
    std::fs::remove_file(&page).unwrap();
    let out = run_with_watchdog(&["plot", run.to_str().unwrap()], T);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(std::fs::read_to_string(&page).unwrap(), html);
}

/// With finite tanks each fix carries the UAV's tank (`trajectories.csv` `tank_cells`) and
/// the page draws it: at a time when some tanks are part used, each UAV's level on the page
/// is the table's to the page's 1/250 steps.
#[test]
fn the_replay_page_draws_each_uavs_tank_from_the_trajectories() {
    let dir = TempDir::new("replay-tanks");
    let run = dir.join("r");
    let out = run_with_watchdog(
        &[
            "run",
            "--quiet",
            "--preset",
            "hard-tanks-small",
            "--controller",
            "sweep",
            "--transport",
            "inproc",
            "--duration",
            "60",
            "--out",
            run.to_str().unwrap(),
        ],
        T,
    );
    assert!(out.status.success(), "{}", text(&out));
    let traj: Vec<TrajectoryRow> = read_rows(&run.join(rundir::TRAJECTORIES_CSV)).unwrap();
    let full = traj[0].tank_cells.expect("finite tanks are in the table");
    assert!(traj.iter().all(|r| r.tank_cells.is_some_and(|t| t <= full)));
    // The first tick at which some tank is part used and none is full.
    let used = traj
        .iter()
        .find(|r| r.tank_cells.is_some_and(|t| 0 < t && t < full))
        .expect("a tank part used within 60 s");
    let at: Vec<&TrajectoryRow> = traj.iter().filter(|r| r.tick == used.tick).collect();
    let Some(browser) = chromium() else { return };
    let page = run.join("replay.html");
    let s = page_state(&browser, &page, &format!("t={}", used.sim_time_s), &dir);
    let uavs = s["uavs"].as_array().expect("uavs");
    assert_eq!(uavs.len(), at.len(), "{s}");
    for u in uavs {
        let r = at.iter().find(|r| r.id as u64 == u["id"]).unwrap();
        let want = (250.0 * r.tank_cells.unwrap() as f64 / full as f64).round() / 250.0;
        assert!((num(&u["tank"]) - want).abs() < 1e-3, "{u} vs {r:?}");
    }
}

#[test]
fn a_track_replay_draws_the_front() {
    let dir = TempDir::new("replay-track");
    let run = dir.join("r");
    let out = run_with_watchdog(
        &[
            "run",
            "--quiet",
            "--preset",
            "paper-track-growing",
            "--agents",
            "5",
            "--duration",
            "20",
            "--transport",
            "inproc",
            "--out",
            run.to_str().unwrap(),
        ],
        T,
    );
    assert!(out.status.success(), "{}", text(&out));
    let page = run.join("replay.html");
    let html = std::fs::read_to_string(&page).unwrap();
    assert_offline(&html);
    let index = run
        .join(rundir::SNAPSHOT_DIR)
        .join(rundir::SNAPSHOT_INDEX_CSV);
    let snaps: Vec<SnapshotRow> = read_rows(&index).unwrap();
    assert!(
        snaps.iter().all(|s| s.asc.is_empty()),
        "a track run has fronts, no cell grids"
    );
    let Some(browser) = chromium() else { return };
    let s = page_state(&browser, &page, "t=10", &dir);
    assert!(num(&s["front_points_drawn"]) >= 10.0, "{s}");
    assert_eq!(s["uavs_drawn"], 5, "{s}");
    assert_eq!(s["failsafe_drawn"], 0, "{s}");
    assert_eq!(s["burning_cells_drawn"], 0, "{s}");
    assert!(num(&s["pixels"]["uav"]) > 0.0, "{s}");
    assert_eq!(s["resources"], serde_json::json!([]), "{s}");
}
