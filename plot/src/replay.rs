//! `replay.html`: the whole run in one HTML file that plays back in any browser, from disk,
//! with no network: the terrain and the fire, the UAVs with short trails and their ids, the
//! main time series under it with a cursor, the faults on the timeline; play/pause, speed, a
//! time slider and the keyboard (space, arrows).
//!
//! Everything the page needs is inside it: the script and style inline, the data as one JSON
//! document, no font, image or stylesheet from anywhere, and a Content-Security-Policy that
//! forbids the browser to fetch anything even if a value in the data looked like an address.
//! Nothing is compressed (a page that needs a decompression library, or a browser API some
//! browsers lack, would not open "in any browser"); instead the data is made small:
//!
//! - UAV positions: sampled every `stride` ticks so that at most [`MAX_UAV_FRAMES`] fixes
//!   are kept (the page interpolates between them), x and y quantised to i16 on a step of at
//!   least 1 cm around the centre of everything drawn, heading to 7 bits with the alive bit
//!   beside it; base64 of the little-endian bytes.
//! - Fire cells: per snapshot, only the cells that changed since the previous one, as runs
//!   `(skip, run, value)` of LEB128 varints and one byte (the first against an all-unburnt
//!   grid); if that passes [`MAX_GRID_BYTES`], every other snapshot is dropped, then the grid
//!   is coarsened (the most telling state of each block wins) until it fits.
//! - Fronts (track): ring points quantised like the positions, thinned to
//!   [`MAX_FRONT_POINTS`].
//! - Time series: at most [`MAX_SERIES_POINTS`] points each, min and max of each bucket kept.
//!
//! A 10-UAV 4-minute run makes a page of a few hundred KB; 256 UAVs over 10 minutes stay
//! under 10 MB by construction (the budgets above add up to about 7 MB of base64).
//!
//! The run directory is untrusted input here as everywhere in this crate: every file is read
//! with a size bound, every count is capped, grids must agree on their geometry, and strings
//! from the files reach the page only as JSON text (with `<` escaped) or HTML-escaped.
//!
//! Same files, same bytes: no clock, no randomness, maps with a fixed order.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

use firefleet_common::rundir::events::{
    self, CommFaultAction, EventLine, ProcessFaultAction, RunEvent,
};
use firefleet_common::rundir::{self, AscGrid, EndReason, read_asc};

use super::{BURNING, BURNT, FRONT, RGBColor, Run, SUPPRESSED, UAV, UNBURNABLE};

/// File name of the page in the run directory.
pub const REPLAY_HTML: &str = "replay.html";

/// The page's markup, style and script; `/*REPLAY_DATA*/` and `REPLAY_TITLE` are filled in.
const TEMPLATE: &str = include_str!("replay_template.html");

/// UAV fixes kept (UAVs × frames): 5 bytes each, 2.7 MB of base64 at most. 256 UAVs over
/// 6000 ticks are sampled every 4th tick (0.4 s): enough to interpolate a 5 m/s UAV.
pub(crate) const MAX_UAV_FRAMES: usize = 400_000;
/// Bytes of the fire-cell change lists (before base64).
pub(crate) const MAX_GRID_BYTES: usize = 2_500_000;
/// Cells of the grid the page draws; a larger terrain is coarsened to at most this many.
const MAX_DRAWN_CELLS: usize = 1024 * 1024;
/// Front ring points over all snapshots (4 bytes each).
pub(crate) const MAX_FRONT_POINTS: usize = 200_000;
/// Points of one time series.
const MAX_SERIES_POINTS: usize = 2_000;
/// Bases and wind changes drawn (the scenario bounds both far below these).
const MAX_BASES_DRAWN: usize = 64;
const MAX_WIND_DRAWN: usize = 64;

/// Timeline markers (deadline misses, rejoins, ...) and fault windows kept.
const MAX_MARKS: usize = 2_000;
const MAX_WINDOWS: usize = 500;
/// Largest file read: a snapshot grid (a 4096² grid is 32 MB of text), a GeoJSON, the event log.
pub(crate) const MAX_ASC_BYTES: u64 = 256 << 20;
pub(crate) const MAX_GEOJSON_BYTES: u64 = 64 << 20;
/// Snapshots considered (a run writes about 120).
const MAX_SNAPSHOTS: usize = 10_000;
/// The i16 value that marks "no fix" (a UAV not in the table at that tick).
const ABSENT: i16 = i16::MIN;

/// Writes `replay.html` into the run's directory from what [`Run::load`] read, the snapshot
/// files and `events` (its `events.jsonl` as [`render`](crate::render) read it: a log that
/// could not be read is this page's error); returns its path.
pub(crate) fn write(
    run: &Run,
    events: std::result::Result<Option<Vec<EventLine>>, events::EventsError>,
) -> Result<PathBuf> {
    let events: Vec<EventLine> = events?.unwrap_or_default();
    let html = page(run, &events)?;
    let path = run.dir.join(REPLAY_HTML);
    rundir::write_replace(&path, html.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// The whole page for `run`; `events` is its `events.jsonl` (empty if it has none).
fn page(run: &Run, events: &[EventLine]) -> Result<String> {
    let grid = grid_data(run)?;
    let fronts = if grid.is_none() {
        front_data(run)?
    } else {
        None
    };
    let mut bounds = Bounds::of_terrain(run.width_m, run.height_m);
    for f in run.tracks.iter().flatten() {
        bounds.add(f.x, f.y);
    }
    if let Some(fr) = &fronts {
        for ring in fr.iter().flat_map(|(_, rings)| rings) {
            for &(x, y) in ring {
                bounds.add(x, y);
            }
        }
    }
    let q = Quant::of(&bounds);
    let uavs = uav_data(run, &q);
    let t_end = t_end_s(run);
    let (windows, mut marks) = fault_marks(events, t_end);
    // The wind's shifts, beside the faults on the timeline.
    for &(t, v, d) in run.wind.iter().skip(1).take(MAX_WIND_DRAWN) {
        if (0.0..=t_end).contains(&t) && marks.len() < MAX_MARKS {
            marks.push(json!({
                "t_s": round3(t), "kind": "wind",
                "label": format!("wind {v:.1} m/s toward {d:.0}°"),
            }));
        }
    }
    let title = title(run);
    let data = json!({
        "title": title,
        "subtitle": subtitle(run),
        "task": run.task,
        "terrain": {"width_m": run.width_m, "height_m": run.height_m},
        "t_end_s": round3(t_end),
        "trail_s": trail_s(t_end),
        "quant": {"xc_m": q.xc_m, "yc_m": q.yc_m, "step_m": q.step_m},
        "colors": {
            "burning": css(BURNING), "burnt": css(BURNT), "suppressed": css(SUPPRESSED),
            "unburnable": css(UNBURNABLE), "uav": css(UAV), "front": css(FRONT),
        },
        "uav": uavs,
        "grid": grid.map(|g| g.json()),
        "front": fronts.map(|f| front_json(&f, &q)),
        "series": series(run),
        "windows": windows,
        "marks": marks,
        "bases": run.bases.iter().take(MAX_BASES_DRAWN).map(|b| [round3(b[0]), round3(b[1])]).collect::<Vec<_>>(),
        "base_reach_m": round3(run.base_reach_m),
        // The wind from each sim time on (the first from the start: null).
        "wind": run.wind.iter().take(MAX_WIND_DRAWN).map(|&(t, v, d)| json!({
            "t_s": t.is_finite().then(|| round3(t)), "speed_mps": round3(v), "dir_deg": round3(d),
        })).collect::<Vec<_>>(),
    });
    let data = serde_json::to_string(&data)?.replace('<', "\\u003c");
    let html = TEMPLATE
        .replace("REPLAY_TITLE", &html_escape(&title))
        .replace("/*REPLAY_DATA*/", &data);
    Ok(html)
}

fn css(c: RGBColor) -> String {
    format!("rgb({},{},{})", c.0, c.1, c.2)
}

fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn round3(v: f64) -> f64 {
    (v * 1e3).round() / 1e3
}

/// Four significant digits, enough for a line on a 1000-pixel chart.
fn round_sig4(v: f64) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let e = v.abs().log10().floor() as i32;
    let scale = 10f64.powi(3 - e);
    (v * scale).round() / scale
}

/// The last time anything was recorded.
fn t_end_s(run: &Run) -> f64 {
    let mut t: f64 = run.ticks.col("sim_time_s").last().copied().unwrap_or(0.0);
    for f in run.tracks.iter().filter_map(|tr| tr.last()) {
        t = t.max(f.t);
    }
    if let Some(s) = run.snaps.last() {
        t = t.max(s.t);
    }
    t.max(0.0)
}

/// Seconds of trail behind each UAV: short, so a swarm stays readable.
fn trail_s(t_end_s: f64) -> f64 {
    (t_end_s / 20.0).clamp(2.0, 20.0).round()
}

/// `preset · seed · agents · outcome`, from summary.json (or what the tables say).
fn title(run: &Run) -> String {
    let outcome = match &run.summary {
        None => "no summary.json (the run was cut short?)".to_string(),
        Some(s) => match s.end_reason {
            EndReason::FireOut => match s.fire_out_time_s {
                Some(t) => format!("fire out at {t:.1} s"),
                None => "fire out".into(),
            },
            EndReason::Duration => format!("flew the full {:.0} s", s.sim_time_s),
            EndReason::Interrupted => format!("interrupted at {:.1} s", s.sim_time_s),
            EndReason::WorldDied => format!("world died at {:.1} s", s.sim_time_s),
            EndReason::AgentFailed => "an agent's program failed at start".into(),
        },
    };
    let safety = match &run.summary {
        Some(s) if s.safety.near_miss_ticks > 0 => format!(
            " · {} near-miss ticks under {} m (closest {:.2} m)",
            s.safety.near_miss_ticks,
            s.safety.min_separation_m,
            s.safety.closest_m.unwrap_or(f64::NAN)
        ),
        _ => String::new(),
    };
    format!(
        "{} · seed {} · {} UAVs · {}{safety}",
        run.preset, run.seed, run.agents, outcome
    )
}

fn subtitle(run: &Run) -> String {
    let mut parts = vec![format!("{} task", run.task)];
    if let Some(s) = &run.summary {
        parts.push(format!("{} transport", s.transport));
        parts.push(format!("{} ticks of {} s", s.ticks, s.dt_s));
        if let Some(m) = s.separation_min_m {
            parts.push(format!("min separation {m:.2} m"));
        }
        if let Some(g) = s.front_gap_ratio_max {
            parts.push(format!("max gap ratio {g:.2}"));
        }
        if !s.faults.is_empty() {
            parts.push(format!("{} faults injected", s.faults.len()));
        }
        if s.deadline_misses > 0 {
            parts.push(format!("{} deadline misses", s.deadline_misses));
        }
    }
    parts.join(" · ")
}

/// Reads a run directory's file of at most `max` bytes as text (a regular file only:
/// `firefleet_common::bounded`).
pub(crate) fn read_bounded(path: &Path, max: u64) -> Result<String> {
    firefleet_common::bounded::read_to_string(path, max)
        .with_context(|| format!("reading {}", path.display()))
}

/// A window on the timeline (a fault, a comm fault) and where it ends.
struct Window {
    kind: String,
    label: String,
    t0_s: f64,
    t1_s: f64,
    /// The window never closed in the log: it lasts to the end of the run.
    open: bool,
}

/// The agent id of a fault target `agent:ID`.
fn agent_of(target: &str) -> Option<usize> {
    target.strip_prefix("agent:")?.parse().ok()
}

/// Fault windows and point markers from the event log.
///
/// - `fault` kill/term: from the injection until the target flies again (`rejoin` of that
///   agent; for the world, the restored world's `started`), else to the end: the UAV is down
///   or restarting all that time.
/// - `fault` hang: until its `fault-end` (SIGCONT) with the same fault index.
/// - `comm-window-open` … `comm-window-close`: the radio fault's window, matched on the
///   fault index, action and targets.
/// - point markers: deadline misses, restarts, rejoins, skipped faults, failures, refusals.
fn fault_marks(events: &[EventLine], t_end_s: f64) -> (Vec<Value>, Vec<Value>) {
    let mut windows: Vec<Window> = Vec::new();
    // Open windows: kill/term by the agent they took down (None: the world), hangs and
    // radio windows by their fault index.
    let mut down: Vec<(usize, Option<usize>)> = Vec::new();
    // Wall time of each open kill/term window's injection (the world's downtime is wall
    // time: sim time stands still until it is restored).
    let mut down_wall: Vec<f64> = Vec::new();
    let mut hung: Vec<(usize, usize)> = Vec::new();
    let mut comm: Vec<(usize, usize, CommFaultAction, Vec<String>)> = Vec::new();
    let mut marks = Vec::new();
    let close = |windows: &mut Vec<Window>, w: usize, t: f64| {
        windows[w].t1_s = t;
        windows[w].open = false;
    };
    for line in events {
        let t = Some(line.at.sim_s).filter(|t| t.is_finite()).unwrap_or(0.0);
        let open = |windows: &mut Vec<Window>, kind: &str, label: String| {
            windows.push(Window {
                kind: kind.to_string(),
                label: label.chars().take(60).collect(),
                t0_s: t,
                t1_s: t_end_s,
                open: true,
            });
            windows.len() - 1
        };
        let e = &line.event;
        match e {
            RunEvent::Fault {
                fault,
                action,
                target,
                ..
            } => {
                let w = open(
                    &mut windows,
                    action.as_str(),
                    format!("{} {target}", action.as_str()),
                );
                match action {
                    ProcessFaultAction::Hang => hung.push((w, *fault)),
                    ProcessFaultAction::Kill | ProcessFaultAction::Term => {
                        down.push((w, agent_of(target)));
                        down_wall.push(line.wall_s);
                    }
                }
            }
            RunEvent::FaultEnd { fault, .. } => {
                if let Some(k) = hung.iter().position(|h| h.1 == *fault) {
                    let (w, _) = hung.remove(k);
                    close(&mut windows, w, t);
                }
            }
            RunEvent::CommWindowOpen {
                fault,
                action,
                targets,
            } => {
                let w = open(
                    &mut windows,
                    "comm",
                    format!("comm {} {}", action.as_str(), targets.join(",")),
                );
                comm.push((w, *fault, *action, targets.clone()));
            }
            RunEvent::CommWindowClose {
                fault,
                action,
                targets,
            } => {
                if let Some(k) = comm
                    .iter()
                    .position(|c| c.1 == *fault && c.2 == *action && &c.3 == targets)
                {
                    let (w, ..) = comm.remove(k);
                    close(&mut windows, w, t);
                }
            }
            RunEvent::Rejoin { id, .. } => {
                if let Some(k) = down.iter().position(|d| d.1 == Some(*id)) {
                    let (w, _) = down.remove(k);
                    down_wall.remove(k);
                    close(&mut windows, w, t);
                }
            }
            RunEvent::Started { epoch, .. } if *epoch > 0 => {
                if let Some(k) = down.iter().position(|d| d.1.is_none()) {
                    let (w, _) = down.remove(k);
                    let wall = line.wall_s - down_wall.remove(k);
                    close(&mut windows, w, t);
                    let label = format!("{} (restored in {wall:.2} s wall)", windows[w].label);
                    windows[w].label = label.chars().take(60).collect();
                }
            }
            _ => {}
        }
        let who = match e {
            RunEvent::DeadlineMiss { id }
            | RunEvent::Rejoin { id, .. }
            | RunEvent::RejoinFailed { id, .. }
            | RunEvent::RestartLimit { id, .. }
            | RunEvent::AgentRejected { id, .. }
            | RunEvent::TermTimeout { id, .. }
            | RunEvent::Restart { id, .. }
            | RunEvent::Refill { id, .. } => format!(" agent:{id}"),
            RunEvent::FaultSkipped { target, .. } => format!(" {target}"),
            RunEvent::WorldDied { .. } => String::new(),
            _ => continue,
        };
        if marks.len() < MAX_MARKS {
            let kind = e.name();
            marks.push(json!({"t_s": round3(t), "kind": kind, "label": format!("{kind}{who}")}));
        }
    }
    (windows_json(windows), marks)
}

/// The fault windows of an event log as (sim s from, sim s to, label), for the PNGs.
pub(crate) fn fault_windows(events: &[EventLine], t_end_s: f64) -> Vec<(f64, f64, String)> {
    fault_marks(events, t_end_s)
        .0
        .iter()
        .filter_map(|w| {
            Some((
                w["t0_s"].as_f64()?,
                w["t1_s"].as_f64()?,
                w["label"].as_str()?.to_string(),
            ))
        })
        .collect()
}

/// Windows as JSON, each on the first lane where it overlaps no other.
fn windows_json(mut windows: Vec<Window>) -> Vec<Value> {
    windows.truncate(MAX_WINDOWS);
    windows.sort_by(|a, b| a.t0_s.total_cmp(&b.t0_s));
    const LANES: usize = 4;
    let mut lane_end = [f64::NEG_INFINITY; LANES];
    windows
        .iter()
        .map(|w| {
            let lane = (0..LANES)
                .find(|&l| lane_end[l] <= w.t0_s)
                .unwrap_or(LANES - 1);
            lane_end[lane] = lane_end[lane].max(w.t1_s);
            json!({
                "kind": w.kind, "label": w.label, "t0_s": round3(w.t0_s),
                "t1_s": round3(w.t1_s.max(w.t0_s)), "open": w.open, "lane": lane,
            })
        })
        .collect()
}

/// The time series under the map, each decimated to `[t, v, t, v, ...]`.
fn series(run: &Run) -> Value {
    let t = run.ticks.col("sim_time_s");
    let one = |col: &str| -> Value {
        let pts = super::decimate(t, run.ticks.col(col), MAX_SERIES_POINTS);
        let flat: Vec<f64> = pts
            .iter()
            .flat_map(|&(x, y)| [round3(x), round_sig4(y)])
            .collect();
        json!(flat)
    };
    let mut out = serde_json::Map::new();
    let cols: &[&str] = if run.is_track() {
        &[
            "front_distance_mean_m",
            "front_distance_max_m",
            "front_gap_ratio",
            "separation_min_m",
        ]
    } else {
        &["burning_cells", "affected_cells", "separation_min_m"]
    };
    for c in cols {
        out.insert((*c).to_string(), one(c));
    }
    Value::Object(out)
}

/// The box everything drawn lies in, metres.
struct Bounds {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
}

impl Bounds {
    fn of_terrain(w: f64, h: f64) -> Self {
        Bounds {
            x0: 0.0,
            y0: 0.0,
            x1: w.max(0.0),
            y1: h.max(0.0),
        }
    }
    fn add(&mut self, x: f64, y: f64) {
        if x.is_finite() && y.is_finite() {
            self.x0 = self.x0.min(x);
            self.y0 = self.y0.min(y);
            self.x1 = self.x1.max(x);
            self.y1 = self.y1.max(y);
        }
    }
}

/// Positions as i16 steps of `step_m` around a centre: 1 cm on a terrain up to 650 m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Quant {
    pub xc_m: f64,
    pub yc_m: f64,
    pub step_m: f64,
}

impl Quant {
    fn of(b: &Bounds) -> Self {
        let span = (b.x1 - b.x0).max(b.y1 - b.y0);
        // 65000 steps span the box with room to spare for rounding.
        let step_m = (span / 65_000.0).max(0.01);
        Quant {
            xc_m: ((b.x0 + b.x1) / 2.0).round(),
            yc_m: ((b.y0 + b.y1) / 2.0).round(),
            step_m,
        }
    }
    fn q(v: f64, c: f64, step: f64) -> i16 {
        ((v - c) / step).round().clamp(-32_767.0, 32_767.0) as i16
    }
    pub fn x(&self, x: f64) -> i16 {
        Self::q(x, self.xc_m, self.step_m)
    }
    pub fn y(&self, y: f64) -> i16 {
        Self::q(y, self.yc_m, self.step_m)
    }
}

/// Heading in 7 bits (2.8° steps) and the alive bit as bit 7.
pub(crate) fn heading_byte(heading_rad: f64, alive: bool) -> u8 {
    let tau = std::f64::consts::TAU;
    let h = (heading_rad.rem_euclid(tau) / tau * 128.0).round() as u32 % 128;
    h as u8 | ((alive as u8) << 7)
}

/// Every `stride`-th tick of the trajectories (and the last), so that UAVs × frames stays
/// within [`MAX_UAV_FRAMES`].
pub(crate) fn frame_stride(uavs: usize, times: usize) -> usize {
    (uavs * times).div_ceil(MAX_UAV_FRAMES).max(1)
}

/// The UAVs as frames: times, then x, y (i16) and heading/alive (u8) frame-major.
fn uav_data(run: &Run, q: &Quant) -> Value {
    let n = run.tracks.len();
    let mut times: Vec<f64> = run.tracks.iter().flatten().map(|f| f.t).collect();
    times.sort_by(f64::total_cmp);
    times.dedup();
    let stride = frame_stride(n, times.len());
    let mut frames: Vec<f64> = times.iter().copied().step_by(stride).collect();
    if let (Some(&last), Some(&kept)) = (times.last(), frames.last())
        && last != kept
    {
        frames.push(last);
    }
    let mut xs = Vec::with_capacity(frames.len() * n * 2);
    let mut ys = Vec::with_capacity(frames.len() * n * 2);
    let mut hb = Vec::with_capacity(frames.len() * n);
    // Tanks: a full one (the scenario's, else the most any UAV held) and per fix the
    // fraction left in 1/250ths, NO_TANK where a fix has none.
    let full = run.tank_capacity_cells.or_else(|| {
        run.tracks
            .iter()
            .flatten()
            .filter_map(|f| f.tank)
            .max()
            .filter(|&m| m > 0)
    });
    let mut tanks = Vec::with_capacity(if full.is_some() { frames.len() * n } else { 0 });
    // Per UAV, the index of its next fix not after the frame time (tracks are in time order).
    let mut at = vec![0usize; n];
    for &t in &frames {
        for (i, track) in run.tracks.iter().enumerate() {
            while at[i] + 1 < track.len() && track[at[i] + 1].t <= t {
                at[i] += 1;
            }
            let fix = track.get(at[i]).filter(|f| f.t <= t);
            let (x, y, h) = match fix {
                Some(f) => (q.x(f.x), q.y(f.y), heading_byte(f.heading_rad, f.alive)),
                None => (ABSENT, ABSENT, 0),
            };
            xs.extend_from_slice(&x.to_le_bytes());
            ys.extend_from_slice(&y.to_le_bytes());
            hb.push(h);
            if let Some(full) = full {
                tanks.push(tank_byte(fix.and_then(|f| f.tank), full));
            }
        }
    }
    let dt_s = times.windows(2).next().map_or(0.0, |w| w[1] - w[0]);
    json!({
        "count": n,
        "stride_ticks": stride,
        "dt_s": round3(dt_s * stride as f64),
        "t": frames.iter().map(|&t| round3(t)).collect::<Vec<_>>(),
        "x": base64(&xs),
        "y": base64(&ys),
        "h": base64(&hb),
        "tank": full.map(|_| base64(&tanks)),
        "tank_cells": full,
    })
}

/// A fix's tank byte: 0–250 for empty to full, [`NO_TANK`] without a level.
const NO_TANK: u8 = 255;

pub(crate) fn tank_byte(left_cells: Option<u32>, full_cells: u32) -> u8 {
    match left_cells {
        Some(left) if full_cells > 0 => {
            (250.0 * (left.min(full_cells) as f64 / full_cells as f64)).round() as u8
        }
        _ => NO_TANK,
    }
}

/// Snapshot codes: 0 unburnt, 1 burning, 2 burnt, 3 suppressed, 4 unburnable (anything else,
/// NODATA included, reads as unburnt).
pub(crate) fn code_of(grid: &AscGrid, i: usize) -> u8 {
    let v = grid.values[i];
    if (1.0..=4.0).contains(&v) && v.fract() == 0.0 {
        v as u8
    } else {
        0
    }
}

/// Which state of a block a coarsened cell shows: burning first, then suppressed, burnt,
/// unburnable, unburnt (the fire must not vanish when a big terrain is drawn small).
fn rank(code: u8) -> u8 {
    [0, 4, 2, 3, 1][code as usize]
}

/// A grid coarsened by `f` (cells of `f × f`), `values[iy * cols + ix]`, row 0 south.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Codes {
    pub cols: usize,
    pub rows: usize,
    pub values: Vec<u8>,
}

pub(crate) fn coarsen(grid: &AscGrid, f: usize) -> Codes {
    let (cols, rows) = (grid.cols.div_ceil(f), grid.rows.div_ceil(f));
    let mut values = vec![0u8; cols * rows];
    for iy in 0..grid.rows {
        for ix in 0..grid.cols {
            let c = code_of(grid, iy * grid.cols + ix);
            let o = &mut values[(iy / f) * cols + ix / f];
            if rank(c) > rank(*o) {
                *o = c;
            }
        }
    }
    Codes { cols, rows, values }
}

fn varint(out: &mut Vec<u8>, mut v: usize) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// Appends the change list from `prev` to `cur`: runs `(skip, run, value)`, skip counted from
/// the end of the previous run.
pub(crate) fn encode_changes(prev: &[u8], cur: &[u8], out: &mut Vec<u8>) {
    let (mut i, mut last_end) = (0, 0);
    while i < cur.len() {
        if prev[i] == cur[i] {
            i += 1;
            continue;
        }
        let (start, v) = (i, cur[i]);
        while i < cur.len() && prev[i] != cur[i] && cur[i] == v {
            i += 1;
        }
        varint(out, start - last_end);
        varint(out, i - start);
        out.push(v);
        last_end = i;
    }
}

/// Applies a change list (what the page does); `None` if it is malformed.
#[cfg(test)]
pub(crate) fn apply_changes(grid: &mut [u8], mut bytes: &[u8]) -> Option<()> {
    fn take(b: &mut &[u8]) -> Option<usize> {
        let (mut v, mut shift) = (0usize, 0);
        loop {
            let (&c, rest) = b.split_first()?;
            *b = rest;
            v |= ((c & 0x7f) as usize) << shift;
            if c < 0x80 {
                return Some(v);
            }
            shift += 7;
        }
    }
    let mut pos = 0;
    while !bytes.is_empty() {
        pos += take(&mut bytes)?;
        let run = take(&mut bytes)?;
        let (&v, rest) = bytes.split_first()?;
        bytes = rest;
        grid.get_mut(pos..pos + run)?.fill(v);
        pos += run;
    }
    Some(())
}

/// The fire cells of every (kept) snapshot.
struct GridData {
    cols: usize,
    rows: usize,
    xll_m: f64,
    yll_m: f64,
    /// Side of a drawn cell (the grid's, times the coarsening factor).
    cell_m: f64,
    factor: usize,
    stride: usize,
    t: Vec<f64>,
    /// Where each snapshot's change list starts in `bytes` (and one past the last).
    offsets: Vec<usize>,
    bytes: Vec<u8>,
    /// Burning cells of each kept snapshot, as counted here (the page counts what it draws).
    burning: Vec<usize>,
}

impl GridData {
    fn json(&self) -> Value {
        json!({
            "cols": self.cols, "rows": self.rows, "xll_m": self.xll_m, "yll_m": self.yll_m,
            "cell_m": self.cell_m, "factor": self.factor, "stride_snapshots": self.stride,
            "t": self.t.iter().map(|&t| round3(t)).collect::<Vec<_>>(),
            "offsets": self.offsets, "burning": self.burning, "data": base64(&self.bytes),
        })
    }
}

fn read_grid(run: &Run, name: &str) -> Result<AscGrid> {
    let text = read_bounded(&run.snap_path(name), MAX_ASC_BYTES)?;
    read_asc(&text).map_err(|e| anyhow::anyhow!("snapshots/{name}: {e}"))
}

/// The snapshot grids as change lists within [`MAX_GRID_BYTES`]: all of them at full
/// resolution when that fits, else every 2nd, 4th, ... snapshot, else a coarser grid.
fn grid_data(run: &Run) -> Result<Option<GridData>> {
    let snaps: Vec<(f64, &str)> = run
        .snaps
        .iter()
        .filter_map(|s| Some((s.t, s.asc.as_deref()?)))
        .take(MAX_SNAPSHOTS)
        .collect();
    let Some(&(_, first)) = snaps.first() else {
        return Ok(None);
    };
    let g0 = read_grid(run, first)?;
    let side = g0.cols.max(g0.rows);
    let mut factor = 1;
    while g0.cols.div_ceil(factor) * g0.rows.div_ceil(factor) > MAX_DRAWN_CELLS {
        factor *= 2;
    }
    let mut stride = 1;
    loop {
        if let Some(g) = encode_grids(run, &snaps, &g0, factor, stride)? {
            return Ok(Some(g));
        }
        if stride < snaps.len() {
            stride *= 2;
        } else if factor < side {
            factor *= 2;
            stride = 1;
        } else {
            bail!("the snapshot grids do not fit in {MAX_GRID_BYTES} bytes even as one cell");
        }
    }
}

/// One attempt: every `stride`-th snapshot (and the last) coarsened by `factor`; `None` if
/// it passes the budget.
fn encode_grids(
    run: &Run,
    snaps: &[(f64, &str)],
    g0: &AscGrid,
    factor: usize,
    stride: usize,
) -> Result<Option<GridData>> {
    let mut kept: Vec<usize> = (0..snaps.len()).step_by(stride).collect();
    if kept.last() != Some(&(snaps.len() - 1)) {
        kept.push(snaps.len() - 1);
    }
    let first = coarsen(g0, factor);
    let mut prev = vec![0u8; first.values.len()];
    let mut out = GridData {
        cols: first.cols,
        rows: first.rows,
        xll_m: g0.xll,
        yll_m: g0.yll,
        cell_m: g0.cell_m * factor as f64,
        factor,
        stride,
        t: Vec::new(),
        offsets: vec![0],
        bytes: Vec::new(),
        burning: Vec::new(),
    };
    for k in kept {
        let (t, name) = snaps[k];
        let codes = if k == 0 {
            first.clone()
        } else {
            let g = read_grid(run, name)?;
            if (g.cols, g.rows, g.cell_m, g.xll, g.yll)
                != (g0.cols, g0.rows, g0.cell_m, g0.xll, g0.yll)
            {
                bail!(
                    "snapshots/{name}: a {}×{} grid of {} m cells at ({}, {}), but the first \
                     snapshot is {}×{} of {} m at ({}, {})",
                    g.cols,
                    g.rows,
                    g.cell_m,
                    g.xll,
                    g.yll,
                    g0.cols,
                    g0.rows,
                    g0.cell_m,
                    g0.xll,
                    g0.yll
                );
            }
            coarsen(&g, factor)
        };
        encode_changes(&prev, &codes.values, &mut out.bytes);
        if out.bytes.len() > MAX_GRID_BYTES {
            return Ok(None);
        }
        out.offsets.push(out.bytes.len());
        out.t.push(t);
        out.burning
            .push(codes.values.iter().filter(|&&c| c == 1).count());
        prev = codes.values;
    }
    Ok(Some(out))
}

/// Per snapshot (track runs), its time and the rings of its `front` region.
type Fronts = Vec<(f64, Vec<Vec<(f64, f64)>>)>;

fn front_data(run: &Run) -> Result<Option<Fronts>> {
    let mut out = Vec::new();
    for s in run.snaps.iter().take(MAX_SNAPSHOTS) {
        if s.geojson.is_empty() {
            continue;
        }
        let text = read_bounded(&run.snap_path(&s.geojson), MAX_GEOJSON_BYTES)?;
        out.push((s.t, super::geojson_rings(&text, "front")));
    }
    Ok((!out.is_empty()).then_some(out))
}

/// Fronts as JSON: times, per snapshot its rings' point counts, and every point (i16 x, y
/// interleaved), thinned to [`MAX_FRONT_POINTS`].
fn front_json(fronts: &Fronts, q: &Quant) -> Value {
    let total: usize = fronts.iter().flat_map(|(_, r)| r).map(Vec::len).sum();
    let keep_every = total.div_ceil(MAX_FRONT_POINTS).max(1);
    let mut xy = Vec::new();
    let mut counts = Vec::new();
    for (_, rings) in fronts {
        let mut per = Vec::new();
        for ring in rings {
            let mut pts: Vec<(f64, f64)> = ring.iter().copied().step_by(keep_every).collect();
            if let (Some(&last), Some(&kept)) = (ring.last(), pts.last())
                && last != kept
            {
                pts.push(last);
            }
            for &(x, y) in &pts {
                xy.extend_from_slice(&q.x(x).to_le_bytes());
                xy.extend_from_slice(&q.y(y).to_le_bytes());
            }
            per.push(pts.len());
        }
        counts.push(per);
    }
    json!({
        "t": fronts.iter().map(|(t, _)| round3(*t)).collect::<Vec<_>>(),
        "rings": counts,
        "xy": base64(&xy),
    })
}

/// Standard base64 with padding (what the page's `atob` reads).
pub(crate) fn base64(bytes: &[u8]) -> String {
    const ABC: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let n = (c[0] as u32) << 16
            | (*c.get(1).unwrap_or(&0) as u32) << 8
            | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            if k <= c.len() {
                out.push(ABC[(n >> (18 - 6 * k)) as usize & 63] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unbase64(s: &str) -> Vec<u8> {
        let val = |c: u8| match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            _ => 63,
        };
        let mut out = Vec::new();
        for chunk in s.as_bytes().chunks(4) {
            let pad = chunk.iter().filter(|&&c| c == b'=').count();
            let n = chunk
                .iter()
                .map(|&c| if c == b'=' { 0 } else { val(c) as u32 })
                .fold(0, |n, v| n << 6 | v);
            out.extend_from_slice(&n.to_be_bytes()[1..4 - pad]);
        }
        out
    }

    #[test]
    fn base64_round_trips() {
        for n in 0..20usize {
            let bytes: Vec<u8> = (0..n).map(|i| (i * 37 + 11) as u8).collect();
            let s = base64(&bytes);
            assert_eq!(s.len(), n.div_ceil(3) * 4);
            assert_eq!(unbase64(&s), bytes, "{n}");
        }
        assert_eq!(base64(b"Man"), "TWFu");
        assert_eq!(base64(b"Ma"), "TWE=");
    }

    /// A spreading fire: a disc of burning cells growing, burnt inside, some put out, and a
    /// band of unburnable cells.
    fn fire(cols: usize, rows: usize, k: usize) -> Vec<u8> {
        let mut v = vec![0u8; cols * rows];
        for iy in 0..rows {
            for ix in 0..cols {
                let r = (((ix as f64 - 40.0).powi(2) + (iy as f64 - 40.0).powi(2)).sqrt()) as usize;
                let c = &mut v[iy * cols + ix];
                *c = if ix == 70 {
                    4
                } else if r < k.saturating_sub(3) {
                    if ix % 7 == 0 { 3 } else { 2 }
                } else if r < k {
                    1
                } else {
                    0
                };
            }
        }
        v
    }

    #[test]
    fn change_lists_round_trip_and_stay_small() {
        let (cols, rows) = (100, 100);
        let mut prev = vec![0u8; cols * rows];
        let mut page = vec![0u8; cols * rows];
        let mut total = 0;
        for k in 0..50 {
            let cur = fire(cols, rows, k);
            let mut bytes = Vec::new();
            encode_changes(&prev, &cur, &mut bytes);
            apply_changes(&mut page, &bytes).expect("well-formed");
            assert_eq!(page, cur, "snapshot {k}");
            total += bytes.len();
            prev = cur;
        }
        // 50 full grids would be 500 000 cells; the changes are a small part of that.
        assert!(total < 60_000, "{total} bytes");
        // Nothing changed: nothing written.
        let mut bytes = Vec::new();
        encode_changes(&prev, &prev, &mut bytes);
        assert!(bytes.is_empty());
        // A long run needs multi-byte varints.
        let mut bytes = Vec::new();
        let big = vec![0u8; 100_000];
        let mut cur = big.clone();
        cur[99_999] = 1;
        encode_changes(&big, &cur, &mut bytes);
        let mut page = big.clone();
        apply_changes(&mut page, &bytes).unwrap();
        assert_eq!(page, cur);
        // A crafted list that runs past the grid is refused, not written past it.
        assert!(apply_changes(&mut [0u8; 4], &[3, 5, 1]).is_none());
    }

    #[test]
    fn coarsening_keeps_the_fire() {
        let g = AscGrid {
            cols: 5,
            rows: 3,
            xll: 0.0,
            yll: 0.0,
            cell_m: 1.0,
            values: vec![
                0.0,
                2.0,
                0.0,
                4.0,
                0.0, //
                0.0,
                0.0,
                0.0,
                0.0,
                3.0, //
                1.0,
                f32::NAN,
                0.0,
                0.0,
                0.0,
            ],
        };
        let c = coarsen(&g, 2);
        assert_eq!((c.cols, c.rows), (3, 2));
        assert_eq!(c.values, vec![2, 4, 3, 1, 0, 0]);
        assert_eq!(coarsen(&g, 1).values[11], 0, "NODATA reads as unburnt");
    }

    #[test]
    fn uav_frames_fit_the_budget_for_256_uavs_over_ten_minutes() {
        let ticks = 6001;
        let stride = frame_stride(256, ticks);
        let frames = ticks.div_ceil(stride) + 1;
        assert!(256 * frames <= MAX_UAV_FRAMES + 256, "{stride} {frames}");
        assert!(stride <= 4, "at least 2.5 fixes a second: {stride}");
        assert_eq!(frame_stride(10, 2251), 1, "a default run keeps every tick");
        // x, y and the heading byte, in base64, with the grid and front budgets and a
        // generous megabyte for the series, events, snapshot times and the page: < 10 MB.
        let uav_b64 = (MAX_UAV_FRAMES + 256) * 5 * 4 / 3;
        let budget = uav_b64 + MAX_GRID_BYTES * 4 / 3 + MAX_FRONT_POINTS * 4 * 4 / 3;
        assert!(budget + 1_000_000 < 9_000_000, "{budget}");
    }

    #[test]
    fn quantised_positions_are_within_half_a_step() {
        let mut b = Bounds::of_terrain(100.0, 100.0);
        b.add(-20.0, 130.0);
        let q = Quant::of(&b);
        assert_eq!(q.step_m, 0.01);
        for &(x, y) in &[(0.0, 0.0), (-20.0, 130.0), (55.555, 12.345), (100.0, 100.0)] {
            let (qx, qy) = (q.x(x), q.y(y));
            assert!((q.xc_m + qx as f64 * q.step_m - x).abs() <= q.step_m / 2.0 + 1e-9);
            assert!((q.yc_m + qy as f64 * q.step_m - y).abs() <= q.step_m / 2.0 + 1e-9);
            assert_ne!(qx, ABSENT);
        }
        let big = Quant::of(&Bounds::of_terrain(4096.0, 100.0));
        assert!(big.step_m > 0.06 && big.step_m < 0.07, "{big:?}");
        assert!(big.x(4096.0) < i16::MAX && big.x(0.0) > ABSENT);
    }

    #[test]
    fn tank_byte_spans_empty_to_full_and_marks_no_level() {
        assert_eq!(tank_byte(Some(0), 40), 0);
        assert_eq!(tank_byte(Some(40), 40), 250);
        assert_eq!(tank_byte(Some(10), 40), 63);
        assert_eq!(tank_byte(Some(99), 40), 250, "more than full draws as full");
        assert_eq!(tank_byte(None, 40), NO_TANK);
        assert_eq!(tank_byte(Some(3), 0), NO_TANK);
    }

    #[test]
    fn heading_byte_carries_alive_and_wraps() {
        assert_eq!(heading_byte(0.0, true), 0x80);
        assert_eq!(heading_byte(std::f64::consts::PI, false), 64);
        assert_eq!(heading_byte(-std::f64::consts::FRAC_PI_2, true), 0x80 | 96);
        assert_eq!(heading_byte(std::f64::consts::TAU - 1e-9, false), 0);
    }

    fn line(tick: u64, event: RunEvent) -> EventLine {
        EventLine {
            wall_s: 0.0,
            at: events::RunTime {
                tick,
                sim_s: tick as f64 / 10.0,
            },
            event,
        }
    }

    #[test]
    fn fault_windows_close_on_rejoin_fault_end_and_comm_close() {
        let fault = |fault: usize, action: ProcessFaultAction, target: &str| RunEvent::Fault {
            fault,
            action,
            target: target.into(),
            pid: None,
            signal: String::new(),
        };
        let window = |open: bool, fault: usize, action: CommFaultAction, targets: &[&str]| {
            let targets = targets.iter().map(|t| t.to_string()).collect();
            if open {
                RunEvent::CommWindowOpen {
                    fault,
                    action,
                    targets,
                }
            } else {
                RunEvent::CommWindowClose {
                    fault,
                    action,
                    targets,
                }
            }
        };
        let ev = vec![
            line(200, fault(0, ProcessFaultAction::Kill, "agent:3")),
            line(
                210,
                RunEvent::Restart {
                    id: 3,
                    incarnation: 1,
                    pid: None,
                },
            ),
            line(
                210,
                RunEvent::Rejoin {
                    id: 3,
                    incarnation: 1,
                    rejoin_ms: None,
                },
            ),
            line(400, fault(1, ProcessFaultAction::Hang, "agent:5")),
            line(400, RunEvent::DeadlineMiss { id: 5 }),
            line(
                500,
                RunEvent::FaultEnd {
                    fault: 1,
                    id: 5,
                    pid: None,
                },
            ),
            line(
                600,
                window(true, 2, CommFaultAction::Drop, &["agent:1", "agent:2"]),
            ),
            line(
                700,
                window(false, 2, CommFaultAction::Drop, &["agent:1", "agent:2"]),
            ),
            line(800, fault(3, ProcessFaultAction::Term, "agent:1")),
            line(850, window(true, 4, CommFaultAction::Partition, &["all"])),
        ];
        let (w, m) = fault_marks(&ev, 100.0);
        let spans: Vec<(String, f64, f64, bool)> = w
            .iter()
            .map(|w| {
                (
                    w["label"].as_str().unwrap().to_string(),
                    w["t0_s"].as_f64().unwrap(),
                    w["t1_s"].as_f64().unwrap(),
                    w["open"].as_bool().unwrap(),
                )
            })
            .collect();
        assert_eq!(
            spans,
            vec![
                ("kill agent:3".into(), 20.0, 21.0, false),
                ("hang agent:5".into(), 40.0, 50.0, false),
                ("comm drop agent:1,agent:2".into(), 60.0, 70.0, false),
                ("term agent:1".into(), 80.0, 100.0, true),
                ("comm partition all".into(), 85.0, 100.0, true),
            ]
        );
        // Overlapping windows go on separate lanes.
        assert_eq!(w[3]["lane"], 0);
        assert_eq!(w[4]["lane"], 1);
        let kinds: Vec<&str> = m.iter().map(|m| m["kind"].as_str().unwrap()).collect();
        assert_eq!(kinds, ["restart", "rejoin", "deadline-miss"]);
    }

    #[test]
    fn a_killed_and_restored_world_is_drawn_closed_with_its_wall_downtime() {
        // Sim time stands still while the world is down: the window is closed at once and
        // says how long the restore took in wall time, not "to the end".
        let kill = RunEvent::Fault {
            fault: 0,
            action: ProcessFaultAction::Kill,
            target: "world".into(),
            pid: None,
            signal: String::new(),
        };
        let mut down = line(400, kill);
        down.wall_s = 1.0;
        let mut back = line(
            400,
            RunEvent::Started {
                agents: 3,
                epoch: 1,
            },
        );
        back.wall_s = 1.3;
        let (w, _) = fault_marks(&[down, back], 100.0);
        assert_eq!(w.len(), 1);
        assert_eq!(w[0]["open"], false, "{w:?}");
        assert_eq!(w[0]["t0_s"], 40.0);
        assert_eq!(w[0]["t1_s"], 40.0);
        assert_eq!(w[0]["label"], "kill world (restored in 0.30 s wall)");
        // The PNGs shade the same windows.
        let mut down = line(
            400,
            RunEvent::Fault {
                fault: 0,
                action: ProcessFaultAction::Hang,
                target: "agent:1".into(),
                pid: None,
                signal: String::new(),
            },
        );
        down.wall_s = 1.0;
        let end = line(
            450,
            RunEvent::FaultEnd {
                fault: 0,
                id: 1,
                pid: None,
            },
        );
        assert_eq!(
            fault_windows(&[down, end], 100.0),
            vec![(40.0, 45.0, "hang agent:1".to_string())]
        );
    }

    #[test]
    fn strings_from_the_run_cannot_close_the_script() {
        let v = json!({"title": "</script><script>alert(1)</script>"});
        let s = serde_json::to_string(&v).unwrap().replace('<', "\\u003c");
        assert!(!s.contains("</"));
        let back: Value = serde_json::from_str(&s).unwrap();
        assert_eq!(back, v);
        assert_eq!(html_escape("<a&\">"), "&lt;a&amp;&quot;&gt;");
    }

    #[test]
    fn four_significant_digits() {
        assert_eq!(round_sig4(1234.567), 1235.0);
        assert_eq!(round_sig4(0.000123456), 0.0001235);
        assert_eq!(round_sig4(-5.55555), -5.556);
        assert_eq!(round_sig4(0.0), 0.0);
    }
}
