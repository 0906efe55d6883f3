//! `firefleet scale`: how the world's per-tick cost grows with the swarm and the terrain
//! (`docs/latency.md` §6).
//!
//! For every preset, swarm size N and terrain size (cells) asked for, one in-process run of
//! a fixed number of ticks, as `firefleet run --transport inproc` flies it (its files, its
//! checkpoints), reports its per-stage tick cost (`summary.json`'s `tick_cost_us`); then, per
//! preset, the exponent of a power law fitted to the tick's cost against N (at each terrain
//! size) and against the cells (at each N). In-process, so the table is the world's and the
//! laws' compute alone, without the transport (`firefleet bench` measures that).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use serde::Serialize;

use firefleet_common::Scenario;
use firefleet_common::limits::MAX_TICKS;
use firefleet_common::rundir::TickCost;

use crate::inproc;
use crate::plan::SwarmPlan;

/// `firefleet scale`.
#[derive(clap::Args, Debug, Clone)]
pub struct ScaleArgs {
    /// Presets to measure, comma-separated.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "paper-track-static,paper-suppress-single"
    )]
    pub presets: Vec<String>,
    /// Swarm sizes, comma-separated.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "10,32,100,256,1000"
    )]
    pub agents: Vec<usize>,
    /// Terrain sizes in cells, comma-separated (the cell size kept, both sides scaled; a
    /// preset with a fuel map keeps its own).
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "10000,100000,1000000,4000000"
    )]
    pub cells: Vec<u64>,
    /// Ticks per run (after the set-up and pre-burn, which are not counted).
    #[arg(long, value_name = "K", default_value_t = 300)]
    pub ticks: u64,
    /// The law every UAV flies (default: each preset's own).
    #[arg(long, value_name = "NAME")]
    pub controller: Option<String>,
    /// Threads each run computes its laws, vehicle steps and Ψ on (`run --threads`; default:
    /// every core, at most 8).
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Where the results go (JSON); the table goes to the terminal.
    #[arg(long, value_name = "FILE.json")]
    pub out: PathBuf,
}

/// Most runs one `scale` takes (a typo in a list should not start a night's work).
pub const MAX_SCALE_RUNS: usize = 256;

/// Runs the table of `args`: every combination, in order, with a line per run on stderr.
pub fn run(args: &ScaleArgs) -> anyhow::Result<ScaleReport> {
    let runs = args.presets.len() * args.agents.len() * args.cells.len();
    if runs == 0 || runs > MAX_SCALE_RUNS {
        bail!("--presets × --agents × --cells: {runs} runs; 1..={MAX_SCALE_RUNS} allowed");
    }
    if !(1..=MAX_TICKS).contains(&args.ticks) {
        bail!("--ticks: must be 1..={MAX_TICKS}, found {}", args.ticks);
    }
    if let Some(law) = &args.controller {
        firefleet_agent::controller::law(law).map_err(|e| anyhow::anyhow!("--controller: {e}"))?;
    }
    let threads = match args.threads {
        None => crate::plan::default_inproc_threads(),
        Some(n) if (1..=64).contains(&n) => n,
        Some(n) => bail!("--threads: must be 1..=64, found {n}"),
    };
    let mut bases = Vec::new();
    for p in &args.presets {
        bases.push(Scenario::preset(p).map_err(|e| anyhow::anyhow!("--presets: {e}"))?);
    }
    // Every combination checked before the first run.
    let mut todo = Vec::new();
    let mut skipped = Vec::new();
    for base in &bases {
        let name = base.preset.clone().unwrap_or_default();
        let mut seen = std::collections::BTreeSet::new();
        for &n in &args.agents {
            for &c in &args.cells {
                match scaled(base, n, Some(c), args.ticks) {
                    // A preset with its own map flies each N once.
                    Ok(sc) if seen.insert((n, cells_of(&sc))) => todo.push(sc),
                    Ok(_) => {}
                    Err(e) => skipped.push(format!("{name}, N = {n}, {c} cells: {e}")),
                }
            }
        }
    }
    crate::signals::install_stop_flag();
    let work = std::env::temp_dir().join(format!("firefleet-scale-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&work);
    let total = todo.len();
    let flown = (|| {
        let mut rows = Vec::new();
        for (k, sc) in todo.into_iter().enumerate() {
            if crate::signals::stop_requested() {
                bail!("interrupted after {k} of {total} runs (nothing written)");
            }
            eprintln!(
                "firefleet scale: [{}/{total}] {} N = {} cells = {}",
                k + 1,
                sc.preset.as_deref().unwrap_or(""),
                sc.agents,
                cells_of(&sc)
            );
            rows.push(fly_row(sc, args.controller.as_deref(), threads, &work)?);
        }
        Ok(rows)
    })();
    // The work directory goes however the table ended.
    let _ = std::fs::remove_dir_all(&work);
    let rows = flown?;
    let report = ScaleReport {
        fits: fits(&rows),
        rows,
        skipped,
    };
    let json = serde_json::to_string_pretty(&report)?;
    std::fs::write(&args.out, json).with_context(|| format!("writing {}", args.out.display()))?;
    Ok(report)
}

/// One run of the table.
#[derive(Clone, Debug, Serialize)]
pub struct ScaleRow {
    pub preset: String,
    pub agents: usize,
    /// Cells of the terrain flown (its own when the preset has a fuel map).
    pub cells: u64,
    /// Burning cells at the end of the run.
    pub burning_cells: usize,
    pub ticks: u64,
    /// The run ended before the ticks asked (its fire out): its fixed costs (the first
    /// snapshot and checkpoint) weigh on few ticks, so it is left out of the fits.
    pub ended_early: bool,
    /// Sim seconds per wall second over the ticks (the set-up and pre-burn not counted).
    pub realtime_x: f64,
    /// Wall time of the whole run with its set-up (the pre-burn), s.
    pub wall_s: f64,
    pub cost: TickCost,
    /// `--threads` of the run.
    pub threads: usize,
}

/// A power law fitted to the tick's cost: cost ∝ x^exponent over the `points` runs whose
/// other variable was `at`.
#[derive(Clone, Debug, Serialize)]
pub struct Fit {
    pub preset: String,
    /// `agents` or `cells`: what varied.
    pub over: String,
    /// The other variable's value.
    pub at: u64,
    pub points: usize,
    pub exponent: f64,
    /// The same fit per stage (stages costing < 1 % of the tick left out).
    pub stages: Vec<(String, f64)>,
}

#[derive(Clone, Debug, Serialize)]
pub struct ScaleReport {
    pub rows: Vec<ScaleRow>,
    /// Combinations that could not be flown, and why (a start region too small for N).
    pub skipped: Vec<String>,
    pub fits: Vec<Fit>,
}

/// `base` with `agents` UAVs on a terrain of about `cells` cells (scaled in both directions,
/// the cell size kept; `None` or a preset with a fuel map: its own), its start region grown
/// about its centre when N UAVs would not fit it at their start separation, for `ticks`
/// ticks. Refused (with why) when N does not fit on the terrain.
pub fn scaled(
    base: &Scenario,
    agents: usize,
    cells: Option<u64>,
    ticks: u64,
) -> Result<Scenario, String> {
    let mut sc = base.clone();
    sc.agents = agents;
    sc.duration_s = ticks as f64 * sc.dt_s;
    if let Some(cells) = cells.filter(|_| sc.fire.fuel_map.is_empty()) {
        let now =
            (sc.terrain.width_m / sc.terrain.cell_m) * (sc.terrain.height_m / sc.terrain.cell_m);
        let f = (cells as f64 / now).sqrt();
        let snap = |m: f64| ((m * f / sc.terrain.cell_m).round().max(1.0)) * sc.terrain.cell_m;
        sc.terrain.width_m = snap(sc.terrain.width_m);
        sc.terrain.height_m = snap(sc.terrain.height_m);
    }
    // Random sequential placement fills about half the plane with its discs: ask for a
    // region of N·(2·sep)² at least.
    let [x0, y0, x1, y1] = sc.start.region_m;
    let sep = sc.start.min_separation_m.max(sc.terrain.cell_m);
    let need_m2 = agents as f64 * (2.0 * sep).powi(2);
    let have_m2 = (x1 - x0) * (y1 - y0);
    if need_m2 > have_m2 {
        let g = (need_m2 / have_m2).sqrt();
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let (hw, hh) = ((x1 - x0) * g / 2.0, (y1 - y0) * g / 2.0);
        let (w, h) = (sc.terrain.width_m, sc.terrain.height_m);
        if 2.0 * hw > w || 2.0 * hh > h {
            return Err(format!(
                "{agents} UAVs need a start region of {:.0} m × {:.0} m; the terrain is {w} m × {h} m",
                2.0 * hw,
                2.0 * hh
            ));
        }
        let (cx, cy) = (cx.clamp(hw, w - hw), cy.clamp(hh, h - hh));
        sc.start.region_m = [cx - hw, cy - hh, cx + hw, cy + hh];
    }
    sc.validate()
        .map_err(|(key, message)| format!("`{key}`: {message}"))?;
    Ok(sc)
}

/// Slope of ln y on ln x (least squares); `None` with fewer than two distinct x.
pub fn power_law_exponent(points: &[(f64, f64)]) -> Option<f64> {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0)
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (pts.len() >= 2 && sxx > 0.0).then(|| (sxy / sxx * 100.0).round() / 100.0)
}

/// Flies one row in a fresh directory under `work` (removed after).
pub fn fly_row(
    sc: Scenario,
    law: Option<&str>,
    threads: usize,
    work: &Path,
) -> anyhow::Result<ScaleRow> {
    let name = sc.preset.clone().unwrap_or_else(|| "scenario".into());
    let dir = work.join(format!("{name}-n{}-c{}", sc.agents, cells_of(&sc)));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let law = law.unwrap_or(&sc.control.controller).to_string();
    // The world reads from the scenario which law treats nothing (`Scenario::treats`), as
    // `run --controller` records it.
    let mut sc = sc;
    sc.control.controller = law.clone();
    let mut plan = SwarmPlan::new(sc.clone(), "firefleet".into(), &law);
    plan.inproc_threads = threads;
    let t0 = Instant::now();
    let r = inproc::run(&plan, &dir, &mut |_| {}, &crate::signals::stop_requested);
    let wall_s = t0.elapsed().as_secs_f64();
    let _ = std::fs::remove_dir_all(&dir);
    let r = r?;
    let cost = r.outcome.tick_cost_us.clone().unwrap_or_default();
    Ok(ScaleRow {
        preset: name,
        agents: sc.agents,
        cells: cells_of(&sc),
        burning_cells: r.outcome.burning_cells_final,
        ticks: r.outcome.ticks,
        ended_early: r.outcome.ticks < sc.ticks(),
        realtime_x: if cost.total_us > 0.0 {
            (sc.dt_s * 1e6 / cost.total_us * 10.0).round() / 10.0
        } else {
            0.0
        },
        wall_s: (wall_s * 100.0).round() / 100.0,
        cost,
        threads,
    })
}

fn cells_of(sc: &Scenario) -> u64 {
    ((sc.terrain.width_m / sc.terrain.cell_m).round()
        * (sc.terrain.height_m / sc.terrain.cell_m).round()) as u64
}

/// The fits of `rows`: per preset, against N at every terrain size flown with ≥ 2 sizes of N,
/// and against the cells at every N flown on ≥ 2 terrains.
pub fn fits(rows: &[ScaleRow]) -> Vec<Fit> {
    let mut out = Vec::new();
    let mut presets: Vec<&str> = rows.iter().map(|r| r.preset.as_str()).collect();
    presets.dedup();
    for p in presets {
        let mine: Vec<&ScaleRow> = rows
            .iter()
            .filter(|r| r.preset == p && !r.ended_early)
            .collect();
        for (over, key, x) in [
            (
                "agents",
                (|r: &ScaleRow| r.cells) as fn(&ScaleRow) -> u64,
                (|r: &ScaleRow| r.agents as f64) as fn(&ScaleRow) -> f64,
            ),
            (
                "cells",
                |r: &ScaleRow| r.agents as u64,
                |r: &ScaleRow| r.cells as f64,
            ),
        ] {
            let mut ats: Vec<u64> = mine.iter().map(|r| key(r)).collect();
            ats.sort_unstable();
            ats.dedup();
            for at in ats {
                let group: Vec<&&ScaleRow> = mine.iter().filter(|r| key(r) == at).collect();
                let total: Vec<(f64, f64)> =
                    group.iter().map(|r| (x(r), r.cost.total_us)).collect();
                let Some(exponent) = power_law_exponent(&total) else {
                    continue;
                };
                let names: Vec<String> = group[0]
                    .cost
                    .stages
                    .iter()
                    .map(|s| s.stage.clone())
                    .collect();
                let stages = names
                    .iter()
                    .enumerate()
                    .filter(|(k, _)| {
                        group
                            .iter()
                            .any(|r| r.cost.stages.get(*k).is_some_and(|s| s.share >= 0.01))
                    })
                    .filter_map(|(k, name)| {
                        let pts: Vec<(f64, f64)> = group
                            .iter()
                            .filter_map(|r| Some((x(r), r.cost.stages.get(k)?.mean_us)))
                            .collect();
                        Some((name.clone(), power_law_exponent(&pts)?))
                    })
                    .collect();
                out.push(Fit {
                    preset: p.to_string(),
                    over: over.into(),
                    at,
                    points: group.len(),
                    exponent,
                    stages,
                });
            }
        }
    }
    out
}

/// The table as text: one row per run, its tick cost, the real-time factor and the three
/// costliest stages.
pub fn table(r: &ScaleReport) -> String {
    let mut s = format!(
        "{:<22} {:>5} {:>9} {:>8} {:>10} {:>8}  costliest stages (µs/tick)\n",
        "preset", "N", "cells", "burning", "tick µs", "× real"
    );
    for row in &r.rows {
        s += &format!(
            "{:<22} {:>5} {:>9} {:>8} {:>10.0} {:>8.1}  {}{}\n",
            row.preset,
            row.agents,
            row.cells,
            row.burning_cells,
            row.cost.total_us,
            row.realtime_x,
            row.cost.costliest(3),
            if row.ended_early {
                format!("  [ended at tick {}: not fitted]", row.ticks)
            } else {
                String::new()
            }
        );
    }
    for k in &r.skipped {
        s += &format!("skipped: {k}\n");
    }
    if !r.fits.is_empty() {
        s += "\nfitted exponents (tick cost ∝ x^e):\n";
        for f in &r.fits {
            let st: Vec<String> = f.stages.iter().map(|(n, e)| format!("{n} {e}")).collect();
            s += &format!(
                "{:<22} over {:<6} at {:>9}: e = {:>5.2} ({} runs; {})\n",
                f.preset,
                f.over,
                f.at,
                f.exponent,
                f.points,
                st.join(", ")
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_power_law_is_fitted_exactly_and_one_point_gives_none() {
        let pts: Vec<(f64, f64)> = [10.0, 100.0, 1000.0]
            .iter()
            .map(|&x: &f64| (x, 3.0 * x.powf(1.5)))
            .collect();
        assert_eq!(power_law_exponent(&pts), Some(1.5));
        assert_eq!(power_law_exponent(&pts[..1]), None);
        assert_eq!(power_law_exponent(&[(5.0, 1.0), (5.0, 2.0)]), None);
    }

    #[test]
    fn a_scaled_scenario_has_the_cells_asked_and_room_for_its_swarm_or_says_why_not() {
        let mut base = Scenario::preset("paper-track-static").unwrap();
        base.start.min_separation_m = 10.0;
        let sc = scaled(&base, 256, Some(1_000_000), 30).unwrap();
        assert_eq!(cells_of(&sc), 1_000_000);
        assert_eq!(sc.ticks(), 30);
        let [x0, y0, x1, y1] = sc.start.region_m;
        assert!(
            (x1 - x0) * (y1 - y0) >= 256.0 * 400.0 - 1e-6,
            "{:?}",
            sc.start.region_m
        );
        assert!(x0 >= 0.0 && y0 >= 0.0 && x1 <= sc.terrain.width_m && y1 <= sc.terrain.height_m);
        let e = scaled(&base, 256, Some(10_000), 30).unwrap_err();
        assert!(e.contains("256 UAVs need a start region"), "{e}");
        // The small swarm keeps the preset's own region.
        assert_eq!(
            scaled(&base, 10, None, 30).unwrap().start.region_m,
            base.start.region_m
        );
    }
}
