//! What a run leaves for people: logs, fire snapshots a GIS opens, and pictures that
//! `firefleet plot DIR` rebuilds byte for byte from those files alone.

use std::path::Path;
use std::time::Duration;

use crate::util::{TempDir, run_with_watchdog, summary, text};

const T: Duration = Duration::from_secs(120);

fn pngs(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "png"))
        .map(|e| {
            (
                e.file_name().to_string_lossy().to_string(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    out.sort();
    out
}

/// Runs a short in-process run into `dir`, checks its files, then deletes the pictures and
/// re-renders them with `firefleet plot`: the same bytes must come back.
fn run_then_replot(preset: &str, duration_s: &str, dir: &Path, want_png: &[&str]) {
    let out = run_with_watchdog(
        &[
            "run",
            "--preset",
            preset,
            "--agents",
            "6",
            "--duration",
            duration_s,
            "--transport",
            "inproc",
            "--quiet",
            "--out",
            dir.to_str().unwrap(),
        ],
        T,
    );
    assert!(out.status.success(), "{}", text(&out));
    let s = summary(dir);
    let ticks = s["ticks"].as_u64().unwrap();
    let rows = std::fs::read_to_string(dir.join("ticks.csv"))
        .unwrap()
        .lines()
        .count() as u64
        - 1;
    assert_eq!(rows, ticks + 1, "ticks.csv: one row per tick plus t = 0");
    let traj = std::fs::read_to_string(dir.join("trajectories.csv")).unwrap();
    assert!(
        traj.starts_with("tick,sim_time_s,id,x_m,y_m,heading_rad,speed_mps,alive,tank_cells\n")
    );
    // Unlimited tanks (these presets): the tank column is there and empty.
    assert!(
        traj.lines().skip(1).all(|l| l.ends_with(',')),
        "tank_cells empty"
    );
    assert_eq!(traj.lines().count() as u64 - 1, (ticks + 1) * 6);

    let index = std::fs::read_to_string(dir.join("snapshots/index.csv")).unwrap();
    let snaps: Vec<&str> = index.lines().skip(1).collect();
    assert!(snaps.len() >= 4, "t = 0, the end and some between: {index}");
    assert!(snaps[0].starts_with("0,0.000,"), "{index}");
    let last: Vec<&str> = snaps.last().unwrap().split(',').collect();
    assert_eq!(
        last[0].parse::<u64>().unwrap(),
        ticks,
        "a snapshot at the end"
    );
    for row in &snaps {
        let f: Vec<&str> = row.split(',').collect();
        let gj = std::fs::read_to_string(dir.join("snapshots").join(f[3])).unwrap();
        let v: serde_json::Value = serde_json::from_str(&gj).unwrap();
        assert_eq!(v["type"], "FeatureCollection");
        if !f[2].is_empty() {
            let asc = std::fs::read_to_string(dir.join("snapshots").join(f[2])).unwrap();
            assert!(asc.starts_with("ncols"), "{}", f[2]);
        }
    }

    let before = pngs(dir);
    let names: Vec<&str> = before.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, want_png);
    for (name, bytes) in &before {
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{name}");
        assert!(bytes.len() > 20_000, "{name}: only {} bytes", bytes.len());
        std::fs::remove_file(dir.join(name)).unwrap();
    }
    let out = run_with_watchdog(&["plot", dir.to_str().unwrap()], T);
    assert!(out.status.success(), "{}", text(&out));
    let after = pngs(dir);
    assert_eq!(after.len(), before.len());
    for ((n0, b0), (n1, b1)) in before.iter().zip(&after) {
        assert_eq!(n0, n1);
        assert!(b0 == b1, "{n0} differs when re-rendered from the files");
    }
}

#[test]
fn a_suppress_run_leaves_logs_grids_and_pictures_plot_rebuilds_identically() {
    let dir = TempDir::new("outputs-suppress");
    let run = dir.join("r");
    run_then_replot(
        "paper-suppress-single",
        "30",
        &run,
        &["burning_cells.png", "separation_psi.png", "snapshots.png"],
    );
    let index = std::fs::read_to_string(run.join("snapshots/index.csv")).unwrap();
    assert!(
        index.lines().skip(1).all(|r| r.contains(".asc,")),
        "{index}"
    );
}

#[test]
fn a_track_run_draws_the_front_and_plot_rebuilds_identically() {
    let dir = TempDir::new("outputs-track");
    let run = dir.join("r");
    run_then_replot(
        "paper-track-growing",
        "30",
        &run,
        &["front_distance.png", "separation_psi.png", "snapshots.png"],
    );
    let index = std::fs::read_to_string(run.join("snapshots/index.csv")).unwrap();
    let last = index.lines().last().unwrap().split(',').nth(3).unwrap();
    let gj = std::fs::read_to_string(run.join("snapshots").join(last)).unwrap();
    let v: serde_json::Value = serde_json::from_str(&gj).unwrap();
    let f = &v["features"][0];
    assert_eq!(f["properties"]["region"], "front");
    let ring = f["geometry"]["coordinates"][0][0].as_array().unwrap();
    assert!(ring.len() > 10);
    assert_eq!(ring.first(), ring.last(), "a closed ring");
}

#[test]
fn no_plots_skips_the_pictures_and_plot_of_a_missing_dir_fails_clearly() {
    let dir = TempDir::new("outputs-noplots");
    let run = dir.join("r");
    let out = run_with_watchdog(
        &[
            "run",
            "--agents",
            "3",
            "--duration",
            "2",
            "--transport",
            "inproc",
            "--quiet",
            "--no-plots",
            "--out",
            run.to_str().unwrap(),
        ],
        T,
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(pngs(&run).is_empty());
    let out = run_with_watchdog(&["plot", dir.join("nope").to_str().unwrap()], T);
    assert!(!out.status.success());
    assert!(text(&out).contains("ticks.csv"), "{}", text(&out));
}
