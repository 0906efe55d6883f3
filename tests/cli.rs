//! The command line as a user meets it: presets, scenario checks, clear errors, determinism.

use std::time::Duration;

use crate::util::{TempDir, ff, run_with_watchdog, summary, text};

const T: Duration = Duration::from_secs(120);

#[test]
fn presets_lists_all_four_and_show_prints_a_file_check_accepts() {
    let out = ff().arg("presets").output().unwrap();
    let listing = text(&out);
    for p in [
        "paper-track-static",
        "paper-track-growing",
        "paper-suppress-single",
        "paper-suppress-double",
    ] {
        assert!(listing.contains(p), "{listing}");
        let shown = ff().args(["presets", "--show", p]).output().unwrap();
        assert!(shown.status.success());
        // Every key with a unit says it in a comment (and the file still reads back).
        for l in String::from_utf8_lossy(&shown.stdout).lines() {
            if let Some((k, _)) = l.split_once(" = ")
                && (k.ends_with("_m") || k.ends_with("_s") || k.ends_with("_mps"))
            {
                assert!(l.contains("  # "), "{p}: no unit for `{k}`: {l}");
            }
        }
        let dir = TempDir::new("show");
        let f = dir.join("s.toml");
        std::fs::write(&f, &shown.stdout).unwrap();
        let check = ff().arg("check").arg(&f).output().unwrap();
        assert!(check.status.success(), "{p}: {}", text(&check));
    }
}

#[test]
fn a_typo_in_a_scenario_names_file_line_and_key_and_exits_nonzero() {
    let dir = TempDir::new("typo");
    let f = dir.join("typo.toml");
    std::fs::write(
        &f,
        "preset = \"paper-suppress-single\"\nagents = 4\n[fire]\nwind_sped_mps = 3.0\n",
    )
    .unwrap();
    let out = ff().arg("check").arg(&f).output().unwrap();
    let msg = text(&out);
    assert!(!out.status.success());
    assert!(
        msg.contains("typo.toml") && msg.contains("line 4") && msg.contains("wind_sped_mps"),
        "{msg}"
    );
    assert!(!msg.contains("panicked"), "{msg}");
    // The same file refused by `run`, before anything starts.
    let out = ff()
        .args(["run", "--scenario"])
        .arg(&f)
        .args(["--out"])
        .arg(dir.join("r"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(text(&out).contains("wind_sped_mps"));
}

#[test]
fn impossible_values_say_what_is_allowed() {
    let dir = TempDir::new("values");
    for (body, needle) in [
        ("agents = 0", "agents"),
        ("duration_s = nan", "duration_s"),
        ("[fire]\nignitions = [[-5.0, 20.0]]", "fire.ignitions[0]"),
        ("dt_s = -0.1", "dt_s"),
    ] {
        let f = dir.join("bad.toml");
        std::fs::write(&f, body).unwrap();
        let out = ff().arg("check").arg(&f).output().unwrap();
        let msg = text(&out);
        assert!(!out.status.success(), "{body}: accepted");
        assert!(
            msg.contains(needle) && msg.contains("bad.toml"),
            "{body}: {msg}"
        );
    }
    let out = ff()
        .args(["run", "--agents", "0", "--transport", "inproc"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(text(&out).contains("--agents"), "{}", text(&out));
    let out = ff().args(["run", "--agents", "1025"]).output().unwrap();
    assert!(!out.status.success());
    assert!(text(&out).contains("1024"), "{}", text(&out));
}

#[test]
fn inproc_runs_are_deterministic_for_a_seed_and_differ_across_seeds() {
    let dir = TempDir::new("det");
    let mut hashes = Vec::new();
    for (name, seed) in [("a", "7"), ("b", "7"), ("c", "8")] {
        let out = run_with_watchdog(
            &[
                "run",
                "--transport",
                "inproc",
                "--seed",
                seed,
                "--duration",
                "20",
                "--quiet",
                "--out",
                dir.join(name).to_str().unwrap(),
            ],
            T,
        );
        assert!(out.status.success(), "{}", text(&out));
        assert!(
            text(&out).contains(&format!("seed {seed}")),
            "the seed is printed"
        );
        hashes.push(
            summary(&dir.join(name))["trajectory_sha256"]
                .as_str()
                .unwrap()
                .to_string(),
        );
    }
    assert_eq!(hashes[0], hashes[1], "same seed, same trajectory");
    assert_ne!(hashes[0], hashes[2], "another seed, another trajectory");
}

#[test]
fn the_single_hot_spot_goes_out_before_five_minutes_in_process() {
    let dir = TempDir::new("single");
    let out = run_with_watchdog(
        &[
            "run",
            "--preset",
            "paper-suppress-single",
            "--transport",
            "inproc",
            "--quiet",
            "--out",
            dir.path().to_str().unwrap(),
        ],
        T,
    );
    assert!(out.status.success(), "{}", text(&out));
    let s = summary(dir.path());
    let t = s["fire_out_time_s"].as_f64().expect("fire out");
    assert!(t <= 300.0, "fire out at {t} s");
    assert!(
        s["separation_min_m"].as_f64().unwrap() >= 1.0,
        "no collision"
    );
    assert_eq!(s["burning_cells_final"], 0);
    // ticks.csv: one row per tick plus the start.
    let rows = std::fs::read_to_string(dir.join("ticks.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(rows as u64, s["ticks"].as_u64().unwrap() + 1);
}
