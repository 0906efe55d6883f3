//! `firefleet eval`: the table of many runs, each row the single run it stands for, and bad
//! input refused before anything runs.

use std::time::Duration;

use crate::util::{TempDir, eval_rows, quiet_eval, run_with_watchdog, summary, text};

const T: Duration = Duration::from_secs(300);

fn eval(args: &[&str]) -> std::process::Output {
    quiet_eval(args, T)
}

#[test]
fn every_row_is_the_single_run_it_stands_for() {
    let t = TempDir::new("eval");
    // A short track scenario from a file, beside a preset: both kinds of LIST item.
    let track = t.join("short-track.toml");
    std::fs::write(
        &track,
        "preset = \"paper-track-static\"\nagents = 4\nduration_s = 20.0\n",
    )
    .unwrap();
    let scenarios = format!("paper-suppress-single,{}", track.display());
    let d = t.join("e");
    let out = eval(&[
        "--scenarios",
        &scenarios,
        "--seeds",
        "1-2",
        "--controllers",
        "paper,sweep",
        "--jobs",
        "2",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let r = eval_rows(&d);
    assert_eq!(r.len(), 2 * 2 * 2, "scenarios × controllers × seeds");
    for col in [
        "scenario",
        "controller",
        "seed",
        "completed",
        "fire_out_time_s",
        "affected_cells",
        "burnt_area_m2",
        "separation_min_m",
        "wall_time_s",
        "front_distance_mean_m",
        "front_gap_ratio_max",
    ] {
        assert!(r[0].contains_key(col), "no column {col}");
    }
    let track_rows: Vec<_> = r
        .iter()
        .filter(|x| x["scenario"] == "short-track")
        .collect();
    assert_eq!(track_rows.len(), 4);
    assert!(
        track_rows
            .iter()
            .all(|x| !x["front_distance_mean_m"].is_empty())
    );

    // The row of (preset, law, seed) equals `firefleet run --transport inproc` with them.
    for (law, seed) in [("paper", "2"), ("sweep", "1")] {
        let one = t.join(&format!("one-{law}-{seed}"));
        let o = run_with_watchdog(
            &[
                "run",
                "--preset",
                "paper-suppress-single",
                "--controller",
                law,
                "--seed",
                seed,
                "--transport",
                "inproc",
                "--quiet",
                "--no-plots",
                "--out",
                one.to_str().unwrap(),
            ],
            T,
        );
        assert!(o.status.success(), "{}", text(&o));
        let s = summary(&one);
        let row = r
            .iter()
            .find(|x| {
                x["scenario"] == "paper-suppress-single"
                    && x["controller"] == law
                    && x["seed"] == seed
            })
            .unwrap();
        assert_eq!(
            row["affected_cells"],
            s["affected_cells"].to_string(),
            "{law} seed {seed}"
        );
        assert_eq!(
            row["fire_out_time_s"].parse::<f64>().ok(),
            s["fire_out_time_s"].as_f64(),
            "{law} seed {seed}"
        );
        assert_eq!(
            row["trajectory_sha256"],
            s["trajectory_sha256"].as_str().unwrap()
        );
        // The run's own directory holds a scenario that replays it.
        let own = d.join(&row["run_dir"]);
        assert!(own.join("scenario.toml").exists() && own.join("summary.json").exists());
    }

    // Statistics per scenario × controller, and the comparison against the first controller.
    let s = summary(&d);
    let groups = s["groups"].as_array().unwrap();
    assert_eq!(groups.len(), 4);
    let g = &groups[1];
    assert_eq!(
        (g["scenario"].as_str(), g["controller"].as_str()),
        (Some("paper-suppress-single"), Some("sweep"))
    );
    for key in ["median", "p90", "mean", "ci95"] {
        assert!(!g["affected_cells"][key].is_null(), "affected_cells.{key}");
        assert!(
            !g["fire_out_time_s"][key].is_null(),
            "fire_out_time_s.{key}"
        );
    }
    assert_eq!(g["runs"], 2);
    assert!(
        g["vs_first"]["affected_cells"]["ratio_of_medians"]
            .as_f64()
            .is_some()
    );
    assert!(groups[0]["vs_first"].is_null());
    assert!(std::fs::metadata(d.join("eval.png")).unwrap().len() > 1000);
    let md = std::fs::read_to_string(d.join("report.md")).unwrap();
    assert!(md.contains("| paper-suppress-single | sweep | 2 |"), "{md}");

    // One thread or two: the same runs.
    let d1 = t.join("e1");
    let out = eval(&[
        "--scenarios",
        &scenarios,
        "--seeds",
        "1-2",
        "--controllers",
        "paper,sweep",
        "--jobs",
        "1",
        "--out",
        d1.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let hashes = |rows: &[std::collections::BTreeMap<String, String>]| -> Vec<String> {
        rows.iter()
            .map(|x| x["trajectory_sha256"].clone())
            .collect()
    };
    assert_eq!(hashes(&eval_rows(&d1)), hashes(&r));

    // The directory now holds an eval: refused, then replaced with --force.
    let again = [
        "--scenarios",
        "paper-suppress-single",
        "--seeds",
        "1",
        "--controllers",
        "sweep",
        "--out",
        d.to_str().unwrap(),
    ];
    let out = eval(&again);
    assert!(!out.status.success());
    assert!(
        text(&out).contains("already holds files") && text(&out).contains(d.to_str().unwrap()),
        "{}",
        text(&out)
    );
    let mut forced = again.to_vec();
    forced.push("--force");
    let out = eval(&forced);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(eval_rows(&d).len(), 1);
}

#[test]
fn bad_input_is_refused_before_anything_runs() {
    let t = TempDir::new("eval-bad");
    let typo = t.join("typo.toml");
    std::fs::write(&typo, "agents = 4\n[fire]\nwind_sped_mps = 3.0\n").unwrap();
    let bad_law = t.join("bad-law.toml");
    std::fs::write(&bad_law, "[control]\ncontroller = \"nope\"\n").unwrap();
    let d = t.join("never");
    let dir = d.to_str().unwrap();
    let typo_s = typo.to_str().unwrap();
    let bad_law_s = bad_law.to_str().unwrap();
    for (args, says) in [
        (
            ["paper-suppress-single", "1-2", "paper,nope"],
            vec!["unknown controller `nope`", "known: paper, sweep"],
        ),
        (
            ["paper-nope", "1-2", "paper"],
            vec!["unknown preset `paper-nope`", "paper-suppress-single"],
        ),
        (
            ["paper-suppress-single", "", "paper"],
            vec!["--seeds", "empty"],
        ),
        (
            ["paper-suppress-single", "5-1", "paper"],
            vec!["--seeds", "5 > 1"],
        ),
        (
            ["paper-suppress-single", "1-x", "paper"],
            vec!["`x` is not a seed"],
        ),
        (
            [typo_s, "1", "paper"],
            vec![typo_s, "line 3", "wind_sped_mps"],
        ),
        (
            [bad_law_s, "1", "paper"],
            vec![bad_law_s, "control.controller", "unknown controller `nope`"],
        ),
    ] {
        let out = eval(&[
            "--scenarios",
            args[0],
            "--seeds",
            args[1],
            "--controllers",
            args[2],
            "--out",
            dir,
        ]);
        let msg = text(&out);
        assert!(!out.status.success(), "{args:?}: {msg}");
        for s in says {
            assert!(msg.contains(s), "{args:?}: want {s:?} in: {msg}");
        }
        assert!(
            !d.exists(),
            "{args:?}: nothing is created before the input is checked"
        );
    }
}

/// A drop of 30 % of what every UAV hears, for the whole run.
const DROP30: &str = "[[fault]]\nat_s = 0.0\naction = \"drop\"\ntarget = \"all\"\nprobability = 0.3\nduration_s = 100000.0\n";

#[test]
fn fault_plans_are_an_axis_and_each_row_is_its_single_run_under_the_plan() {
    let t = TempDir::new("eval-faults");
    let drop30 = t.join("drop30.toml");
    std::fs::write(&drop30, DROP30).unwrap();
    // A comm range in the scenario, a drop in the plan.
    let near = t.join("near.toml");
    std::fs::write(
        &near,
        "preset = \"paper-suppress-single\"\n[comm]\nrange_m = 30.0\n",
    )
    .unwrap();
    let scenarios = format!("paper-suppress-single,{}", near.display());
    let plans = format!("none,{}", drop30.display());
    let d = t.join("e");
    let out = eval(&[
        "--scenarios",
        &scenarios,
        "--faults",
        &plans,
        "--seeds",
        "1-2",
        "--controllers",
        "paper,sweep",
        "--jobs",
        "2",
        "--out",
        d.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let r = eval_rows(&d);
    assert_eq!(
        r.len(),
        2 * 2 * 2 * 2,
        "scenarios × plans × controllers × seeds"
    );
    let find = |sc: &str, plan: &str, law: &str, seed: &str| {
        r.iter()
            .find(|x| {
                x["scenario"] == sc
                    && x["faults"] == plan
                    && x["controller"] == law
                    && x["seed"] == seed
            })
            .unwrap_or_else(|| panic!("no row {sc} {plan} {law} {seed}"))
            .clone()
    };
    // Without faults nothing is lost; with them something is, and the paper's law (whose
    // cohesion term weighs every other UAV's position) flies differently. (`sweep` may fly the
    // same: a lost state is coasted, and its target tile often stays the same.)
    for law in ["paper", "sweep"] {
        let clean = find("paper-suppress-single", "none", law, "2");
        let lossy = find("paper-suppress-single", "drop30", law, "2");
        assert_eq!(clean["comm_dropped"], "0");
        assert!(
            lossy["comm_dropped"].parse::<u64>().unwrap() > 0,
            "{lossy:?}"
        );
        if law == "paper" {
            assert_ne!(clean["trajectory_sha256"], lossy["trajectory_sha256"]);
        }
    }
    // Each row under a plan (and a comm range) is `firefleet run --faults PLAN`, bit for bit.
    for (scenario, file, law, seed) in [
        ("paper-suppress-single", None, "sweep", "2"),
        ("near", Some(&near), "paper", "1"),
    ] {
        let one = t.join(&format!("one-{scenario}-{law}-{seed}"));
        let mut args = vec!["run"];
        let f;
        match file {
            Some(p) => {
                f = p.to_str().unwrap().to_string();
                args.extend(["--scenario", &f]);
            }
            None => args.extend(["--preset", scenario]),
        }
        args.extend([
            "--faults",
            drop30.to_str().unwrap(),
            "--controller",
            law,
            "--seed",
            seed,
            "--transport",
            "inproc",
            "--quiet",
            "--no-plots",
            "--out",
            one.to_str().unwrap(),
        ]);
        let o = run_with_watchdog(&args, T);
        assert!(o.status.success(), "{}", text(&o));
        let s = summary(&one);
        let row = find(scenario, "drop30", law, seed);
        assert_eq!(
            row["trajectory_sha256"],
            s["trajectory_sha256"].as_str().unwrap()
        );
        assert_eq!(row["affected_cells"], s["affected_cells"].to_string());
        assert_eq!(
            row["fire_out_time_s"].parse::<f64>().ok(),
            s["fire_out_time_s"].as_f64()
        );
        assert_eq!(row["comm_dropped"], s["comm"]["dropped"].to_string());
        // The run's directory holds the plan beside the scenario: it replays alone.
        let own = d.join(&row["run_dir"]);
        assert!(
            row["run_dir"].contains("/drop30/") && own.join("faults.toml").exists(),
            "{}",
            row["run_dir"]
        );
    }
    // A group per scenario × plan × controller, compared within its plan.
    let s = summary(&d);
    let groups = s["groups"].as_array().unwrap();
    assert_eq!(groups.len(), 8);
    assert_eq!(s["faults"], serde_json::json!(["none", "drop30"]));
    let g = &groups[3];
    assert_eq!(
        (
            g["scenario"].as_str(),
            g["faults"].as_str(),
            g["controller"].as_str()
        ),
        (Some("paper-suppress-single"), Some("drop30"), Some("sweep"))
    );
    assert!(
        g["vs_first"]["affected_cells"]["ratio_of_medians"]
            .as_f64()
            .is_some()
    );
    let md = std::fs::read_to_string(d.join("report.md")).unwrap();
    assert!(md.contains("| near | drop30 | sweep | 2 |"), "{md}");
    assert!(std::fs::metadata(d.join("eval.png")).unwrap().len() > 1000);
}

#[test]
fn a_bad_fault_plan_is_refused_before_anything_runs() {
    let t = TempDir::new("eval-faults-bad");
    let write = |name: &str, body: &str| {
        let p = t.join(name);
        std::fs::write(&p, body).unwrap();
        p.to_str().unwrap().to_string()
    };
    let good = write("drop30.toml", DROP30);
    let prob = write("prob.toml", &DROP30.replace("0.3", "1.5"));
    let part = write(
        "part.toml",
        "[[fault]]\nat_s = 1.0\naction = \"partition\"\ntargets = [\"agent:0\", \"agent:42\"]\nduration_s = 5.0\n",
    );
    let none_file = write("none.toml", DROP30);
    let d = t.join("never");
    let dir = d.to_str().unwrap();
    let pair = format!("{good},{good}");
    let missing = t.join("nope.toml");
    let missing = missing.to_str().unwrap();
    for (plans, says) in [
        (prob.as_str(), vec![prob.as_str(), "probability", "[0, 1]"]),
        (
            part.as_str(),
            vec![
                "plan `part`",
                "paper-suppress-single",
                "agent 42 does not exist",
            ],
        ),
        (none_file.as_str(), vec!["none"]),
        (pair.as_str(), vec!["--faults", "given twice"]),
        (missing, vec![missing]),
        ("none,", vec!["--faults", "empty"]),
    ] {
        let out = eval(&[
            "--scenarios",
            "paper-suppress-single",
            "--seeds",
            "1-2",
            "--controllers",
            "paper,sweep",
            "--faults",
            plans,
            "--out",
            dir,
        ]);
        let msg = text(&out);
        assert!(!out.status.success(), "{plans}: {msg}");
        for s in says {
            assert!(msg.contains(s), "{plans}: want {s:?} in: {msg}");
        }
        assert!(
            !d.exists(),
            "{plans}: nothing is created before the input is checked"
        );
    }
}
