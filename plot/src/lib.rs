//! Pictures of a run, like the paper's Figs. 5–10, rendered from the run directory's files
//! alone (`summary.json`, `scenario.toml`, `ticks.csv`, `trajectories.csv`, `snapshots/`).
//!
//! [`render`] writes into the run directory:
//! - `snapshots.png`: four panels at t = 0, T/3, 2T/3 and T (T the last snapshot): fire cells
//!   (burning red, burnt black, suppressed blue) or the fire front (track), and the UAVs with
//!   short trails (Figs. 5, 6, 7, 9);
//! - `burning_cells.png` (suppress): cells on fire vs time (Figs. 8, 10), or
//!   `front_distance.png` (track): distance to the front and the gap ratio vs time;
//! - `separation_psi.png`: the smallest distance between two UAVs, and Ψ with its parts;
//! - `replay.html`: the whole run to play back in a browser, offline (see [`replay`]).
//!
//! Rendering is a pure function of those files: no clock, no system fonts (the text is drawn
//! by ab_glyph from a font embedded at build time), so the same files give the same bytes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{Context, Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

mod eval;
mod replay;
pub use eval::{render_eval, render_eval_faults};
pub use replay::REPLAY_HTML;

use firefleet_common::rundir::events::EventLine;
use firefleet_common::rundir::{
    self, AscGrid, SnapshotRow, Summary, TickRow, TrajectoryRow, events, read_asc, read_rows,
};
use firefleet_common::scenario::FireModel;

/// The only font family the pictures use (registered from an embedded TTF).
const FONT: &str = "sans-serif";

pub const SNAPSHOTS_PNG: &str = "snapshots.png";
pub const BURNING_PNG: &str = "burning_cells.png";
pub const FRONT_PNG: &str = "front_distance.png";
pub const SEPARATION_PNG: &str = "separation_psi.png";

const BURNING: RGBColor = RGBColor(222, 38, 24);
const BURNT: RGBColor = RGBColor(35, 35, 35);
const SUPPRESSED: RGBColor = RGBColor(110, 165, 240);
/// Snapshot code 4 (rock, water, roads: cells that cannot burn).
const UNBURNABLE: RGBColor = RGBColor(150, 140, 125);
/// Fuel that burns faster / slower than the map's multiplier 1 (drawn under the fire).
const FAST_FUEL: RGBColor = RGBColor(245, 222, 150);
const SLOW_FUEL: RGBColor = RGBColor(200, 230, 190);
/// A base where tanks are refilled.
const BASE: RGBColor = RGBColor(30, 90, 200);
const UAV: RGBColor = RGBColor(0, 150, 60);
const FRONT: RGBColor = RGBColor(230, 90, 0);
const GRID_LINE: RGBColor = RGBColor(225, 225, 225);

fn init_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let ok = register_font(FONT, FontStyle::Normal, epaint_default_fonts::HACK_REGULAR).is_ok();
        debug_assert!(ok, "the embedded font parses");
    });
}

/// A picture of `size` pixels, drawn by `draw` into memory and written as a PNG to `path`
/// (to a temporary, then renamed: a crash leaves no half picture). The PNG is encoded here
/// with the `png` crate (fixed settings), so one run's files give the same bytes.
fn draw_into(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<()>,
) -> Result<PathBuf> {
    let (w, h) = size;
    let mut rgb = vec![0u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        draw(&root)?;
        root.present()?;
    }
    let mut png_bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut png_bytes, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        // Flat colours and lines: per-row adaptive filtering makes them 3-5x smaller.
        enc.set_adaptive_filter(png::AdaptiveFilterType::Adaptive);
        let mut writer = enc.write_header()?;
        writer.write_image_data(&rgb)?;
    }
    rundir::write_replace(path, &png_bytes)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path.to_owned())
}

/// Renders every picture of the run in `dir` (into `dir`), and its replay page, returning
/// their paths.
pub fn render(dir: &Path) -> Result<Vec<PathBuf>> {
    init_font();
    let mut run = Run::load(dir)?;
    // The event log, read once: its fault windows shade the pictures, the page draws it all.
    let events = events::read_events(&dir.join(rundir::EVENTS_JSONL))
        .map(|lines| lines.map(|v| v.into_iter().map(|(_, e)| e).collect::<Vec<EventLine>>()));
    if let Ok(Some(lines)) = &events {
        let last_t = run.ticks.col("sim_time_s").last().copied().unwrap_or(0.0);
        run.windows = replay::fault_windows(lines, last_t);
    }
    let mut out = Vec::new();
    if !run.snaps.is_empty() {
        let p = draw_into(&dir.join(SNAPSHOTS_PNG), (1600, 1740), |r| {
            snapshots_figure(&run, r)
        })
        .context("drawing snapshots.png")?;
        out.push(p);
    }
    if run.is_track() {
        let p = draw_into(&dir.join(FRONT_PNG), (1400, 1100), |r| {
            front_figure(&run, r)
        })
        .context("drawing front_distance.png")?;
        out.push(p);
    } else {
        let p = draw_into(&dir.join(BURNING_PNG), (1400, 860), |r| {
            burning_figure(&run, r)
        })
        .context("drawing burning_cells.png")?;
        out.push(p);
    }
    let p = draw_into(&dir.join(SEPARATION_PNG), (1400, 1100), |r| {
        separation_figure(&run, r)
    })
    .context("drawing separation_psi.png")?;
    out.push(p);
    out.push(replay::write(&run, events).context("writing replay.html")?);
    Ok(out)
}

/// A CSV of numbers by column name (an empty field reads as NaN).
#[derive(Default)]
struct Table {
    cols: BTreeMap<String, Vec<f64>>,
}

impl Table {
    /// `ticks.csv`'s numeric columns, from its typed rows (an absent value reads as NaN).
    fn of_ticks(rows: &[TickRow]) -> Self {
        let opt = |v: Option<f64>| v.unwrap_or(f64::NAN);
        let mut cols: BTreeMap<String, Vec<f64>> = BTreeMap::new();
        let mut put = |name: &str, f: &dyn Fn(&TickRow) -> f64| {
            cols.insert(name.to_string(), rows.iter().map(f).collect());
        };
        put("sim_time_s", &|r| r.sim_time_s);
        put("burning_cells", &|r| r.burning_cells as f64);
        put("affected_cells", &|r| r.affected_cells as f64);
        put("psi", &|r| r.psi);
        put("psi_u", &|r| r.psi_u);
        put("psi_v", &|r| r.psi_v);
        put("psi_kinetic", &|r| r.psi_kinetic);
        put("separation_min_m", &|r| opt(r.separation_min_m));
        put("front_distance_mean_m", &|r| opt(r.front_distance_mean_m));
        put("front_distance_max_m", &|r| opt(r.front_distance_max_m));
        put("front_gap_ratio", &|r| opt(r.front_gap_ratio));
        Table { cols }
    }

    fn col(&self, name: &str) -> &[f64] {
        self.cols.get(name).map(Vec::as_slice).unwrap_or(&[])
    }
}

#[derive(Clone, Copy)]
struct Fix {
    t: f64,
    x: f64,
    y: f64,
    heading_rad: f64,
    alive: bool,
    /// Cells left in its tank (finite tanks only).
    tank: Option<u32>,
}

struct Snap {
    t: f64,
    asc: Option<String>,
    geojson: String,
}

/// Everything the pictures show, read from the run directory.
struct Run {
    dir: PathBuf,
    preset: String,
    seed: String,
    agents: usize,
    task: String,
    fire_out_s: Option<f64>,
    duration_s: f64,
    width_m: f64,
    height_m: f64,
    ticks: Table,
    /// Per UAV, its fixes in time order.
    tracks: Vec<Vec<Fix>>,
    snaps: Vec<Snap>,
    /// The run's outcome, when it got as far as writing one.
    summary: Option<Summary>,
    /// Where tanks are refilled (`[[bases]]`) and within what distance.
    bases: Vec<[f64; 2]>,
    base_reach_m: f64,
    /// A full tank, cells (`vehicle.tank_cells`; `None`: unlimited or no scenario).
    tank_capacity_cells: Option<u32>,
    /// The wind (speed m/s, direction ° clockwise from north) from each sim time on, the
    /// first from the start (`fire.wind_*` and its schedule; empty without a scenario).
    wind: Vec<(f64, f64, f64)>,
    /// The run's fuel map (its copy in the run directory), when it has one.
    fuel: Option<AscGrid>,
    /// The disc beneath a UAV it puts out (grid suppress runs; the lattice treats a cell).
    suppress_radius_m: Option<f64>,
    /// Fault windows from `events.jsonl` (sim s from, sim s to, label), as the replay page
    /// draws them: shaded behind every time series (set by [`render`], which reads the log
    /// once for the pictures and the page).
    windows: Vec<(f64, f64, String)>,
}

impl Run {
    /// The wind in force at sim time `t_s`: (speed m/s, direction °).
    fn wind_at(&self, t_s: f64) -> Option<(f64, f64)> {
        self.wind
            .iter()
            .rev()
            .find(|w| w.0 <= t_s)
            .map(|w| (w.1, w.2))
    }
}

impl Run {
    fn load(dir: &Path) -> Result<Self> {
        // The summary may be missing (a run cut short before it was written); one that is
        // there but cannot be read (not a regular file, too large, not a summary) is an
        // error, not a picture drawn without it.
        let summary = match Summary::read(dir) {
            Ok(s) => Some(s),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => return Err(anyhow!(e)),
        };
        let sc_path = dir.join(rundir::SCENARIO_TOML);
        let sc = match std::fs::symlink_metadata(&sc_path) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            _ => Some(firefleet_common::Scenario::from_file(&sc_path)?),
        };
        let preset = summary
            .as_ref()
            .and_then(|s| s.preset.clone())
            .or_else(|| sc.as_ref().and_then(|s| s.preset.clone()))
            .unwrap_or_else(|| "scenario".into());
        let seed = summary
            .as_ref()
            .map(|s| s.seed)
            .or(sc.as_ref().map(|s| s.seed))
            .map(|s| s.to_string())
            .unwrap_or_else(|| "?".into());
        let task = summary
            .as_ref()
            .map(|s| s.task.clone())
            .or_else(|| sc.as_ref().map(|s| s.task.as_str().to_string()))
            .unwrap_or_else(|| "suppress".into());
        let tick_rows: Vec<TickRow> = read_rows(&dir.join(rundir::TICKS_CSV))?;
        let ticks = Table::of_ticks(&tick_rows);
        let traj: Vec<TrajectoryRow> = read_rows(&dir.join(rundir::TRAJECTORIES_CSV))?;
        let mut tracks: Vec<Vec<Fix>> = Vec::new();
        for r in &traj {
            // Ids are bounded by the reader (below MAX_AGENTS).
            if r.id >= tracks.len() {
                tracks.resize_with(r.id + 1, Vec::new);
            }
            tracks[r.id].push(Fix {
                t: r.sim_time_s,
                x: r.x_m,
                y: r.y_m,
                heading_rad: r.heading_rad,
                alive: r.alive,
                tank: r.tank_cells,
            });
        }
        let index = dir
            .join(rundir::SNAPSHOT_DIR)
            .join(rundir::SNAPSHOT_INDEX_CSV);
        let snaps: Vec<Snap> = if index.exists() {
            read_rows::<SnapshotRow>(&index)?
                .into_iter()
                .map(|r| Snap {
                    t: r.sim_time_s,
                    asc: (!r.asc.is_empty()).then_some(r.asc),
                    geojson: r.geojson,
                })
                .collect()
        } else {
            Vec::new()
        };
        let agents = summary.as_ref().map_or(tracks.len(), |s| s.agents);
        let last_t = ticks.col("sim_time_s").last().copied().unwrap_or(0.0);
        let (width_m, height_m) = sc
            .as_ref()
            .map(|s| (s.terrain.width_m, s.terrain.height_m))
            .unwrap_or_else(|| bounds_of(&tracks));
        Ok(Run {
            windows: Vec::new(),
            dir: dir.to_path_buf(),
            preset,
            seed,
            agents,
            task,
            fire_out_s: summary.as_ref().and_then(|s| s.fire_out_time_s),
            duration_s: sc.as_ref().map_or(last_t, |s| s.duration_s),
            width_m,
            height_m,
            ticks,
            tracks,
            snaps,
            summary,
            bases: sc
                .as_ref()
                .map(|s| s.bases.iter().map(|b| [b.x_m, b.y_m]).collect())
                .unwrap_or_default(),
            base_reach_m: sc.as_ref().map_or(0.0, |s| s.vehicle.suppress_radius_m),
            tank_capacity_cells: sc
                .as_ref()
                .filter(|s| s.vehicle.tank_cells > 0)
                .map(|s| s.vehicle.tank_cells as u32),
            suppress_radius_m: sc
                .as_ref()
                .filter(|s| s.fire.model == FireModel::Grid && s.vehicle.suppress_radius_m > 0.0)
                .map(|s| s.vehicle.suppress_radius_m),
            fuel: match sc.as_ref().map(|s| s.fire.fuel_map.is_empty()) {
                Some(false) => {
                    let p = dir.join(firefleet_common::fuel::RUN_DIR_FUEL_MAP);
                    match replay::read_bounded(&p, replay::MAX_ASC_BYTES) {
                        Ok(text) => {
                            Some(read_asc(&text).map_err(|e| anyhow!("{}: {e}", p.display()))?)
                        }
                        Err(_) => None,
                    }
                }
                _ => None,
            },
            wind: sc
                .as_ref()
                .filter(|s| s.fire.model.on_cells() || s.fire.model == FireModel::Envelope)
                .map(|s| {
                    std::iter::once((
                        f64::NEG_INFINITY,
                        s.fire.wind_speed_mps,
                        s.fire.wind_dir_deg,
                    ))
                    .chain(
                        s.fire
                            .wind_schedule
                            .iter()
                            .map(|w| (w.at_s, w.speed_mps, w.dir_deg)),
                    )
                    .collect()
                })
                .unwrap_or_default(),
        })
    }

    fn is_track(&self) -> bool {
        self.task == "track"
    }

    fn title(&self, what: &str) -> String {
        format!(
            "{what} · {} · seed {} · {} UAVs",
            self.preset, self.seed, self.agents
        )
    }

    fn snap_path(&self, name: &str) -> PathBuf {
        self.dir.join(rundir::SNAPSHOT_DIR).join(name)
    }

    /// Seconds of trail drawn behind each UAV: three quarters of the time between panels.
    fn trail_s(&self) -> f64 {
        let t_end = self.snaps.last().map_or(self.duration_s, |s| s.t);
        (t_end / 4.0).clamp(1.0, 150.0).round()
    }
}

fn bounds_of(tracks: &[Vec<Fix>]) -> (f64, f64) {
    let (mut w, mut h) = (1.0f64, 1.0f64);
    for f in tracks.iter().flatten() {
        w = w.max(f.x);
        h = h.max(f.y);
    }
    (w, h)
}

/// Indices of four snapshots nearest t = 0, T/3, 2T/3, T.
fn four_snapshots(snaps: &[Snap]) -> Vec<usize> {
    let t_end = snaps.last().map_or(0.0, |s| s.t);
    let mut out = Vec::new();
    for k in 0..4 {
        let target = t_end * k as f64 / 3.0;
        let best = (0..snaps.len())
            .min_by(|&a, &b| {
                (snaps[a].t - target)
                    .abs()
                    .total_cmp(&(snaps[b].t - target).abs())
            })
            .unwrap_or(0);
        if out.last() != Some(&best) {
            out.push(best);
        }
    }
    out
}

/// Polygons (rings in metres) of the features of a snapshot's GeoJSON whose `region` is
/// `region`.
fn geojson_rings(text: &str, region: &str) -> Vec<Vec<(f64, f64)>> {
    let Ok(v) = serde_json::from_str::<serde_json::Value>(text) else {
        return Vec::new();
    };
    let mut rings = Vec::new();
    for f in v["features"].as_array().into_iter().flatten() {
        if f["properties"]["region"].as_str() != Some(region) {
            continue;
        }
        let g = &f["geometry"];
        let polys: Vec<&serde_json::Value> = match g["type"].as_str() {
            Some("MultiPolygon") => g["coordinates"].as_array().into_iter().flatten().collect(),
            Some("Polygon") => vec![&g["coordinates"]],
            _ => Vec::new(),
        };
        for poly in polys {
            for ring in poly.as_array().into_iter().flatten() {
                let pts: Vec<(f64, f64)> = ring
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter_map(|p| Some((p[0].as_f64()?, p[1].as_f64()?)))
                    .collect();
                if pts.len() >= 2 {
                    rings.push(pts);
                }
            }
        }
    }
    rings
}

/// Labels on an axis: every chart asks plotters for at most this many (`x_labels`).
const AXIS_LABELS: usize = 6;

/// The step plotters puts between at most [`AXIS_LABELS`] labels over `span`: the smallest
/// 1, 2 or 5 × 10ᵏ that leaves no more than that many.
fn label_step(span: f64) -> f64 {
    let raw = (span / AXIS_LABELS as f64).abs();
    if !(raw > 0.0 && raw.is_finite()) {
        return 1.0;
    }
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|s| *s >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * p)
}

/// Tick labels with as many decimals as the labels' own step needs, so no two read alike
/// ("0 0 1 2 2 2" came from whole numbers on a 0.5 step).
fn tick_fmt(span: f64) -> impl Fn(&f64) -> String {
    let step = label_step(span);
    let decimals = (-(step.log10() + 1e-9).floor()).clamp(0.0, 6.0) as usize;
    move |v: &f64| {
        let t = format!("{v:.decimals$}");
        if t.starts_with('-') && t[1..].chars().all(|c| c == '0' || c == '.') {
            t[1..].to_string()
        } else {
            t
        }
    }
}

/// Tick labels of a log axis: powers of ten as `1e5`, the rest plainly.
fn log_tick(v: &f64) -> String {
    if *v >= 1e4 || *v < 1e-2 {
        format!("{v:e}")
    } else {
        let t = format!("{v:.2}");
        t.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

fn minutes(t_s: f64) -> String {
    format!("{:.2} min", t_s / 60.0)
}

fn font(size: f64) -> TextStyle<'static> {
    (FONT, size).into_font().color(&BLACK)
}

/// A small legend swatch and its label at pixel `(x, y)`; returns the x after it.
fn swatch(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    x: i32,
    y: i32,
    color: RGBColor,
    kind: Swatch,
    label: &str,
) -> Result<i32> {
    match kind {
        Swatch::Cell => area.draw(&Rectangle::new(
            [(x, y - 9), (x + 18, y + 9)],
            color.filled(),
        ))?,
        Swatch::Uav => {
            area.draw(&Rectangle::new(
                [(x + 2, y - 7), (x + 16, y + 7)],
                color.filled(),
            ))?;
            area.draw(&Rectangle::new(
                [(x + 2, y - 7), (x + 16, y + 7)],
                BLACK.stroke_width(1),
            ))?;
        }
        Swatch::Line => area.draw(&PathElement::new(
            vec![(x, y), (x + 30, y)],
            color.stroke_width(4),
        ))?,
        Swatch::Ring => area.draw(&Circle::new((x + 9, y), 9, color.stroke_width(2)))?,
    }
    let style = font(24.0).pos(plotters::style::text_anchor::Pos::new(
        plotters::style::text_anchor::HPos::Left,
        plotters::style::text_anchor::VPos::Center,
    ));
    area.draw_text(label, &style, (x + 40, y))?;
    let (w, _) = area.estimate_text_size(label, &font(24.0))?;
    Ok(x + 40 + w as i32 + 40)
}

/// A legend row that wraps onto a second line when the next swatch would pass `max_x`.
struct Legend {
    x: i32,
    y: i32,
    start_x: i32,
    max_x: i32,
    row_px: i32,
}

impl Legend {
    fn add(
        &mut self,
        area: &DrawingArea<BitMapBackend<'_>, Shift>,
        color: RGBColor,
        kind: Swatch,
        label: &str,
    ) -> Result<()> {
        let (w, _) = area.estimate_text_size(label, &font(24.0))?;
        if self.x > self.start_x && self.x + 40 + w as i32 > self.max_x {
            self.x = self.start_x;
            self.y += self.row_px;
        }
        self.x = swatch(area, self.x, self.y, color, kind, label)?;
        Ok(())
    }
}

/// A caption's font size: `max_px`, smaller for a caption too long for its `width_px` (a
/// long scenario name, a long label), never below `min_px`. The monospace font's advance is
/// about 0.6 of its size; the caption may fill 92 % of the width.
pub(crate) fn caption_fit_px(label: &str, width_px: u32, min_px: f64, max_px: f64) -> f64 {
    let fit = 0.92 * width_px as f64 / (0.6 * label.chars().count().max(1) as f64);
    fit.clamp(min_px, max_px)
}

#[derive(Clone, Copy)]
enum Swatch {
    Cell,
    Uav,
    Line,
    Ring,
}

fn snapshots_figure(run: &Run, root: &DrawingArea<BitMapBackend<'_>, Shift>) -> Result<()> {
    let w = root.dim_in_pixel().0;
    root.fill(&WHITE)?;
    let (head, body) = root.split_vertically(120);
    let what = if run.is_track() {
        "Fire front and UAVs"
    } else {
        "Fire and UAVs"
    };
    let centre = plotters::style::text_anchor::Pos::new(
        plotters::style::text_anchor::HPos::Center,
        plotters::style::text_anchor::VPos::Top,
    );
    head.draw_text(
        &run.title(what),
        &font(38.0).pos(centre),
        (w as i32 / 2, 14),
    )?;
    let trail = run.trail_s();
    let mut legend = Legend {
        x: 60,
        y: 74,
        start_x: 60,
        max_x: w as i32 - 30,
        row_px: 32,
    };
    if run.is_track() {
        legend.add(&head, FRONT, Swatch::Line, "fire front")?;
    } else {
        legend.add(&head, BURNING, Swatch::Cell, "burning")?;
        legend.add(&head, BURNT, Swatch::Cell, "burnt")?;
        legend.add(&head, SUPPRESSED, Swatch::Cell, "suppressed")?;
        if let Some(f) = &run.fuel {
            let has = |p: &dyn Fn(f32) -> bool| f.values.iter().any(|v| !v.is_nan() && p(*v));
            if has(&|v| v <= 0.0) || f.values.iter().any(|v| v.is_nan()) {
                legend.add(&head, UNBURNABLE, Swatch::Cell, "unburnable (fuel 0)")?;
            }
            if has(&|v| v > 1.0) {
                legend.add(&head, FAST_FUEL, Swatch::Cell, "faster fuel")?;
            }
            if has(&|v| v > 0.0 && v < 1.0) {
                legend.add(&head, SLOW_FUEL, Swatch::Cell, "slower fuel")?;
            }
        }
    }
    if !run.bases.is_empty() {
        legend.add(&head, BASE, Swatch::Cell, "base (its reach)")?;
    }
    legend.add(&head, UAV, Swatch::Uav, "UAV")?;
    if let Some(r) = run.suppress_radius_m {
        legend.add(
            &head,
            UAV,
            Swatch::Ring,
            &format!("what it puts out (within {r} m)"),
        )?;
    }
    legend.add(
        &head,
        UAV,
        Swatch::Line,
        &format!("its path over the last {trail:.0} s"),
    )?;

    let panels = body.split_evenly((2, 2));
    for (k, (&si, area)) in four_snapshots(&run.snaps).iter().zip(&panels).enumerate() {
        let snap = &run.snaps[si];
        let grid = match &snap.asc {
            Some(name) => {
                let text = replay::read_bounded(&run.snap_path(name), replay::MAX_ASC_BYTES)
                    .with_context(|| format!("reading snapshots/{name}"))?;
                Some(read_asc(&text).map_err(|e| anyhow!("snapshots/{name}: {e}"))?)
            }
            None => None,
        };
        let mut label = format!("{}) t = {}", (b'a' + k as u8) as char, minutes(snap.t));
        if let Some(g) = &grid {
            let burning = g.values.iter().filter(|v| **v == 1.0).count();
            let cells = if burning == 1 { "cell" } else { "cells" };
            label.push_str(&format!(", {burning} {cells} burning"));
        }
        if let Some((v, d)) = run.wind_at(snap.t).filter(|w| w.0 > 0.0) {
            label.push_str(&format!(", wind {v:.1} m/s toward {d:.0}°"));
        }
        panel(run, area, &label, snap, grid.as_ref(), trail)?;
    }
    Ok(())
}

fn panel_builder<'a, 'b, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    label: &str,
    extra_right: u32,
    extra_bottom: u32,
) -> ChartBuilder<'a, 'b, DB> {
    let mut b = ChartBuilder::on(area);
    b.caption(
        label,
        font(caption_fit_px(label, area.dim_in_pixel().0, 16.0, 30.0)),
    )
    .margin_top(8)
    .margin_bottom(14 + extra_bottom)
    .margin_left(14)
    .margin_right(30 + extra_right)
    .x_label_area_size(56)
    .y_label_area_size(76);
    b
}

fn panel(
    run: &Run,
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    label: &str,
    snap: &Snap,
    grid: Option<&AscGrid>,
    trail_s: f64,
) -> Result<()> {
    let (wm, hm) = (run.width_m, run.height_m);
    // Lay the panel out once off-screen, then add margin so one metre is as long in x as in
    // y (the terrain is not stretched).
    let (aw, ah) = area.dim_in_pixel();
    let (pw, ph) = {
        let mut buf = vec![0u8; aw as usize * ah as usize * 3];
        let scratch = BitMapBackend::with_buffer(&mut buf, (aw, ah)).into_drawing_area();
        let c = panel_builder(&scratch, label, 0, 0).build_cartesian_2d(0.0..wm, 0.0..hm)?;
        c.plotting_area().dim_in_pixel()
    };
    let want_w = (ph as f64 * wm / hm).round() as u32;
    let (extra_r, extra_b) = if pw > want_w {
        (pw - want_w, 0)
    } else {
        let want_h = (pw as f64 * hm / wm).round() as u32;
        (0, ph.saturating_sub(want_h))
    };
    let mut chart =
        panel_builder(area, label, extra_r, extra_b).build_cartesian_2d(0.0..wm, 0.0..hm)?;
    let (fx, fy) = (tick_fmt(wm), tick_fmt(hm));
    chart
        .configure_mesh()
        .light_line_style(GRID_LINE.mix(0.0))
        .bold_line_style(GRID_LINE)
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style(font(22.0))
        .axis_desc_style(font(24.0))
        .x_labels(AXIS_LABELS)
        .y_labels(AXIS_LABELS)
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .draw()?;
    // Fuel patches under the fire: faster and slower fuel, lightly.
    if let Some(f) = &run.fuel {
        let c = f.cell_m;
        let cells = (0..f.rows).flat_map(|iy| (0..f.cols).map(move |ix| (ix, iy)));
        chart.draw_series(cells.filter_map(|(ix, iy)| {
            let v = f.get(ix, iy)?;
            let color = if v > 1.0 {
                FAST_FUEL
            } else if v > 0.0 && v < 1.0 {
                SLOW_FUEL
            } else {
                return None;
            };
            let (x0, y0) = (f.xll + ix as f64 * c, f.yll + iy as f64 * c);
            Some(Rectangle::new([(x0, y0), (x0 + c, y0 + c)], color.filled()))
        }))?;
    }
    if let Some(g) = grid {
        let c = g.cell_m;
        let cells = (0..g.rows).flat_map(|iy| (0..g.cols).map(move |ix| (ix, iy)));
        chart.draw_series(cells.filter_map(|(ix, iy)| {
            let color = match g.code(ix, iy) {
                1 => BURNING,
                2 => BURNT,
                3 => SUPPRESSED,
                4 => UNBURNABLE,
                _ => return None,
            };
            let (x0, y0) = (g.xll + ix as f64 * c, g.yll + iy as f64 * c);
            Some(Rectangle::new([(x0, y0), (x0 + c, y0 + c)], color.filled()))
        }))?;
        // A few burning cells are a few pixels: ring them so they are seen.
        let burning: Vec<(f64, f64)> = (0..g.rows)
            .flat_map(|iy| (0..g.cols).map(move |ix| (ix, iy)))
            .filter(|&(ix, iy)| g.code(ix, iy) == 1)
            .map(|(ix, iy)| (g.xll + (ix as f64 + 0.5) * c, g.yll + (iy as f64 + 0.5) * c))
            .collect();
        if burning.len() <= 40 {
            chart.draw_series(
                burning
                    .into_iter()
                    .map(|p| Circle::new(p, 13, BURNING.stroke_width(3))),
            )?;
        }
    }
    if run.is_track() {
        let text = replay::read_bounded(&run.snap_path(&snap.geojson), replay::MAX_GEOJSON_BYTES)
            .unwrap_or_default();
        for ring in geojson_rings(&text, "front") {
            outlined(&mut chart, ring, FRONT, 4)?;
        }
    }
    // Bases: their reach (where a UAV refills) and a square.
    for b in &run.bases {
        let r = run.base_reach_m.max(wm.max(hm) / 200.0);
        outlined(&mut chart, circle_m((b[0], b[1]), r, 48), BASE, 2)?;
        let marker =
            EmptyElement::at((b[0], b[1])) + Rectangle::new([(-7, -7), (7, 7)], BASE.filled());
        chart.draw_series(std::iter::once(marker))?;
    }
    let t = snap.t;
    for track in &run.tracks {
        let pts: Vec<(f64, f64)> = track
            .iter()
            .filter(|f| f.t >= t - trail_s - 1e-6 && f.t <= t + 1e-6)
            .map(|f| (f.x, f.y))
            .collect();
        if pts.len() >= 2 {
            chart.draw_series(std::iter::once(PathElement::new(
                pts,
                UAV.mix(0.7).stroke_width(2),
            )))?;
        }
    }
    for track in &run.tracks {
        let Some(f) = track
            .iter()
            .rev()
            .find(|f| f.t <= t + 1e-6)
            .or(track.first())
        else {
            continue;
        };
        if let Some(rm) = run.suppress_radius_m.filter(|_| f.alive) {
            chart.draw_series(std::iter::once(PathElement::new(
                circle_m((f.x, f.y), rm, 36),
                UAV.mix(0.8).stroke_width(2),
            )))?;
        }
        let r = 8;
        let marker = EmptyElement::at((f.x, f.y))
            + Rectangle::new(
                [(-r, -r), (r, r)],
                if f.alive {
                    UAV.filled()
                } else {
                    WHITE.filled()
                },
            )
            + Rectangle::new(
                [(-r, -r), (r, r)],
                if f.alive {
                    BLACK.stroke_width(2)
                } else {
                    RGBColor(120, 120, 120).stroke_width(3)
                },
            );
        chart.draw_series(std::iter::once(marker))?;
    }
    Ok(())
}

/// A closed circle of radius `r_m` around `c`, as `n` + 1 points on a map panel.
fn circle_m(c: (f64, f64), r_m: f64, n: usize) -> Vec<(f64, f64)> {
    (0..=n)
        .map(|k| {
            let a = k as f64 / n as f64 * std::f64::consts::TAU;
            (c.0 + r_m * a.cos(), c.1 + r_m * a.sin())
        })
        .collect()
}

/// A region on a map panel: lightly filled in `color`, outlined `width` px.
fn outlined(
    chart: &mut ChartContext<
        '_,
        BitMapBackend<'_>,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    ring: Vec<(f64, f64)>,
    color: RGBColor,
    width: u32,
) -> Result<()> {
    chart.draw_series(std::iter::once(Polygon::new(
        ring.clone(),
        color.mix(0.12).filled(),
    )))?;
    chart.draw_series(std::iter::once(PathElement::new(
        ring,
        color.stroke_width(width),
    )))?;
    Ok(())
}

/// At most about `max` points of `(x, y)` pairs with finite y, keeping each bucket's minimum
/// and maximum so spikes survive.
fn decimate(xs: &[f64], ys: &[f64], max: usize) -> Vec<(f64, f64)> {
    let pts: Vec<(f64, f64)> = xs
        .iter()
        .zip(ys)
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .map(|(x, y)| (*x, *y))
        .collect();
    if pts.len() <= max {
        return pts;
    }
    let per = pts.len().div_ceil(max / 2);
    let mut out = Vec::with_capacity(max + 2);
    for chunk in pts.chunks(per) {
        let (mut lo, mut hi) = (0, 0);
        for (i, p) in chunk.iter().enumerate() {
            if p.1 < chunk[lo].1 {
                lo = i;
            }
            if p.1 > chunk[hi].1 {
                hi = i;
            }
        }
        let (a, b) = (lo.min(hi), lo.max(hi));
        out.push(chunk[a]);
        if b != a {
            out.push(chunk[b]);
        }
    }
    out
}

fn minutes_of(ticks: &Table) -> Vec<f64> {
    ticks.col("sim_time_s").iter().map(|t| t / 60.0).collect()
}

/// The span a log axis shows: at most [`LOG_DECADES`] decades ending at the largest value,
/// within [`LOG_LIMIT`]⁻¹..[`LOG_LIMIT`]. A run directory may come from elsewhere: a Ψ of
/// 1e306 or 1e-320 in its `ticks.csv` made the axis span hundreds of decades (or overflow to
/// infinity), and drawing it did not end. Values outside are drawn at the edge.
fn log_window(lo: f64, hi: f64) -> (f64, f64) {
    let hi = hi.clamp(1.0 / LOG_LIMIT, LOG_LIMIT);
    let lo = lo.clamp(hi / 10f64.powi(LOG_DECADES), hi);
    if lo < hi {
        (lo, hi)
    } else {
        (hi / 10.0, hi * 10.0)
    }
}

/// One chart line: (minutes, value) points.
type Series = Vec<(f64, f64)>;

/// Series for a log axis: their positive points, the axis's span ([`log_window`] of theirs,
/// `empty` when there is none) and the points clamped into it.
fn on_log_axis(series: Vec<Series>, empty: (f64, f64)) -> ((f64, f64), Vec<Series>) {
    let series: Vec<Series> = series
        .into_iter()
        .map(|s| s.into_iter().filter(|p| p.1 > 0.0).collect())
        .collect();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in series.iter().flatten() {
        lo = lo.min(p.1);
        hi = hi.max(p.1);
    }
    if !lo.is_finite() {
        (lo, hi) = empty;
    }
    let (lo, hi) = log_window(lo, hi);
    let series = series
        .into_iter()
        .map(|s| s.into_iter().map(|(t, v)| (t, v.clamp(lo, hi))).collect())
        .collect();
    ((lo, hi), series)
}

/// Largest magnitude a log axis shows (Ψ of a real run stays far below).
const LOG_LIMIT: f64 = 1e100;
/// Most decades a log axis spans.
const LOG_DECADES: i32 = 16;

/// (min, max) of the finite values of several series, padded; never empty.
fn y_range(series: &[&[(f64, f64)]], from_zero: bool) -> std::ops::Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for p in s.iter() {
            lo = lo.min(p.1);
            hi = hi.max(p.1);
        }
    }
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    // Hostile numbers (±1e308: their span overflows) are drawn at the edge of a span that
    // stays finite.
    let (lo, hi) = (lo.max(-LINEAR_LIMIT), hi.min(LINEAR_LIMIT));
    let mut lo = lo.min(hi);
    if from_zero {
        lo = lo.min(0.0);
    }
    let pad = ((hi - lo) * 0.06).max(1e-9 + hi.abs() * 1e-6);
    let lo = if from_zero && lo >= 0.0 {
        0.0
    } else {
        lo - pad
    };
    lo..hi + pad
}

/// Largest magnitude a linear axis shows.
const LINEAR_LIMIT: f64 = 1e100;

fn t_range(run: &Run) -> std::ops::Range<f64> {
    let t = run.ticks.col("sim_time_s").last().copied().unwrap_or(0.0);
    // A little room past the end, so a line at the last tick (fire out) is not the axis.
    0.0..(t / 60.0 * 1.02).max(1e-3)
}

/// The grid, axis titles and tick labels every time-series chart shares: minutes along x,
/// `y_desc` up y, labels rounded to the ranges shown.
fn time_mesh(
    chart: &mut ChartContext<
        '_,
        BitMapBackend<'_>,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    run: &Run,
    y_desc: &str,
) -> Result<()> {
    let yr = chart.y_range();
    chart
        .configure_mesh()
        .light_line_style(GRID_LINE.mix(0.5))
        .bold_line_style(GRID_LINE)
        .x_desc("time (min)")
        .y_desc(y_desc)
        .label_style(font(22.0))
        .axis_desc_style(font(26.0))
        .x_labels(AXIS_LABELS)
        .y_labels(AXIS_LABELS)
        .x_label_formatter(&tick_fmt(t_range(run).end))
        .y_label_formatter(&tick_fmt(yr.end - yr.start))
        .draw()?;
    let (lo, hi) = (yr.start, yr.end);
    shade_windows(chart, run, lo, hi)
}

/// Fault windows shade every time series (the replay page's, `events.jsonl`).
const WINDOW: RGBColor = RGBColor(200, 60, 60);

/// Shades the run's fault windows over `lo..hi` of a time chart (x in minutes, y linear or
/// log), each at least a visible sliver wide (a world killed and restored takes no sim
/// time), labelled while there are few enough to read.
fn shade_windows<Y>(
    chart: &mut ChartContext<
        '_,
        BitMapBackend<'_>,
        Cartesian2d<plotters::coord::types::RangedCoordf64, Y>,
    >,
    run: &Run,
    lo: f64,
    hi: f64,
) -> Result<()>
where
    Y: plotters::coord::ranged1d::Ranged<ValueType = f64>,
{
    let span = t_range(run).end;
    let labelled = run.windows.len() <= 6;
    for (t0, t1, label) in &run.windows {
        let (x0, x1) = (t0 / 60.0, (t1 / 60.0).max(t0 / 60.0 + span * 0.004));
        chart.draw_series(std::iter::once(Rectangle::new(
            [(x0, lo), (x1, hi)],
            WINDOW.mix(0.12).filled(),
        )))?;
        if labelled {
            chart.draw_series(std::iter::once(Text::new(
                label.clone(),
                (x0, hi),
                font(16.0).color(&WINDOW),
            )))?;
        }
    }
    Ok(())
}

/// [`time_mesh`] for a chart whose values are on a log axis.
fn log_time_mesh(
    chart: &mut ChartContext<
        '_,
        BitMapBackend<'_>,
        Cartesian2d<
            plotters::coord::types::RangedCoordf64,
            plotters::coord::combinators::LogCoord<f64>,
        >,
    >,
    run: &Run,
    y_desc: &str,
) -> Result<()> {
    chart
        .configure_mesh()
        .light_line_style(GRID_LINE.mix(0.5))
        .bold_line_style(GRID_LINE)
        .x_desc("time (min)")
        .y_desc(y_desc)
        .label_style(font(22.0))
        .axis_desc_style(font(26.0))
        .x_labels(AXIS_LABELS)
        .x_label_formatter(&tick_fmt(t_range(run).end))
        .y_label_formatter(&log_tick)
        .draw()?;
    let yr = chart.y_range();
    let (lo, hi) = (yr.start, yr.end);
    shade_windows(chart, run, lo, hi)
}

fn burning_figure(run: &Run, root: &DrawingArea<BitMapBackend<'_>, Shift>) -> Result<()> {
    root.fill(&WHITE)?;
    let tm = minutes_of(&run.ticks);
    let burning = decimate(&tm, run.ticks.col("burning_cells"), 4000);
    let affected = decimate(&tm, run.ticks.col("affected_cells"), 4000);
    let final_affected = affected.last().map_or(0.0, |p| p.1);
    let mut note = match run.fire_out_s {
        Some(t) => format!("fire out at {}", minutes(t)),
        None => format!(
            "fire still burning at {} ({} cells)",
            minutes(run.ticks.col("sim_time_s").last().copied().unwrap_or(0.0)),
            burning.last().map_or(0.0, |p| p.1)
        ),
    };
    // Burnt and suppressed at the end, from the last cell snapshot.
    if let Some(g) = run
        .snaps
        .iter()
        .rev()
        .find_map(|s| s.asc.as_ref())
        .and_then(|n| replay::read_bounded(&run.snap_path(n), replay::MAX_ASC_BYTES).ok())
        .and_then(|t| read_asc(&t).ok())
    {
        let count = |v: f32| g.values.iter().filter(|x| **x == v).count();
        note.push_str(&format!(
            "; {final_affected:.0} cells affected: {} burnt, {} suppressed",
            count(2.0),
            count(3.0)
        ));
    }
    let (head, body) = root.split_vertically(60);
    let centre = plotters::style::text_anchor::Pos::new(
        plotters::style::text_anchor::HPos::Center,
        plotters::style::text_anchor::VPos::Top,
    );
    head.draw_text(
        &run.title("Cells on fire"),
        &font(34.0).pos(centre),
        (700, 14),
    )?;
    let mut chart = ChartBuilder::on(&body)
        .caption(note, font(24.0))
        .margin(20)
        .margin_right(40)
        .x_label_area_size(60)
        .y_label_area_size(100)
        .build_cartesian_2d(t_range(run), y_range(&[&burning], true))?;
    time_mesh(&mut chart, run, "cells on fire")?;
    chart.draw_series(AreaSeries::new(
        burning.iter().copied(),
        0.0,
        BURNING.mix(0.18),
    ))?;
    chart
        .draw_series(LineSeries::new(
            burning.iter().copied(),
            BURNING.stroke_width(4),
        ))?
        .label("burning cells")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 30, y)], BURNING.stroke_width(4)));
    if let Some(t) = run.fire_out_s {
        let ymax = chart.y_range().end;
        chart
            .draw_series(DashedLineSeries::new(
                vec![(t / 60.0, 0.0), (t / 60.0, ymax)],
                12,
                8,
                BLACK.stroke_width(2),
            ))?
            .label("fire out")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 30, y)], BLACK.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .label_font(font(24.0))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.4))
        .legend_area_size(45)
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    Ok(())
}

fn front_figure(run: &Run, root: &DrawingArea<BitMapBackend<'_>, Shift>) -> Result<()> {
    root.fill(&WHITE)?;
    let (head, body) = root.split_vertically(60);
    let centre = plotters::style::text_anchor::Pos::new(
        plotters::style::text_anchor::HPos::Center,
        plotters::style::text_anchor::VPos::Top,
    );
    head.draw_text(
        &run.title("Tracking the front"),
        &font(34.0).pos(centre),
        (700, 14),
    )?;
    let (top, bottom) = body.split_vertically(540);
    let tm = minutes_of(&run.ticks);
    let mean = decimate(&tm, run.ticks.col("front_distance_mean_m"), 4000);
    let max = decimate(&tm, run.ticks.col("front_distance_max_m"), 4000);
    let gap = decimate(&tm, run.ticks.col("front_gap_ratio"), 4000);
    let last = |s: &[(f64, f64)]| s.last().map_or(f64::NAN, |p| p.1);
    // The distance falls from tens of metres to centimetres: a log axis shows both ends.
    let ((lo, hi), on_axis) = on_log_axis(vec![mean.clone(), max.clone()], (1e-2, 1.0));
    let (mean_l, max_l) = (&on_axis[0], &on_axis[1]);
    let mut chart = ChartBuilder::on(&top)
        .caption(
            format!(
                "distance from the UAVs to the front (at the end: mean {:.2} m, max {:.2} m)",
                last(&mean),
                last(&max)
            ),
            font(24.0),
        )
        .margin(20)
        .margin_right(40)
        .x_label_area_size(50)
        .y_label_area_size(100)
        .build_cartesian_2d(t_range(run), (lo / 2.0..hi * 2.0).log_scale())?;
    log_time_mesh(&mut chart, run, "distance (m, log scale)")?;
    let blue = RGBColor(30, 90, 200);
    chart
        .draw_series(LineSeries::new(
            max_l.iter().copied(),
            FRONT.stroke_width(3),
        ))?
        .label("farthest UAV")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 30, y)], FRONT.stroke_width(3)));
    chart
        .draw_series(LineSeries::new(
            mean_l.iter().copied(),
            blue.stroke_width(4),
        ))?
        .label("mean over UAVs")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 30, y)], blue.stroke_width(4)));
    chart
        .configure_series_labels()
        .label_font(font(24.0))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.4))
        .legend_area_size(45)
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    let mut chart = ChartBuilder::on(&bottom)
        .caption(
            format!(
                "spacing along the front: largest gap / even gap (1 = evenly spread; at the end {:.2})",
                last(&gap)
            ),
            font(24.0),
        )
        .margin(20)
        .margin_right(40)
        .x_label_area_size(60)
        .y_label_area_size(100)
        .build_cartesian_2d(t_range(run), y_range(&[&gap, &[(0.0, 1.0)]], true))?;
    time_mesh(&mut chart, run, "gap ratio")?;
    chart.draw_series(DashedLineSeries::new(
        vec![(0.0, 1.0), (t_range(run).end, 1.0)],
        12,
        8,
        BLACK.mix(0.6).stroke_width(2),
    ))?;
    chart.draw_series(LineSeries::new(
        gap.iter().copied(),
        RGBColor(120, 40, 160).stroke_width(4),
    ))?;
    Ok(())
}

fn separation_figure(run: &Run, root: &DrawingArea<BitMapBackend<'_>, Shift>) -> Result<()> {
    root.fill(&WHITE)?;
    let (head, body) = root.split_vertically(60);
    let centre = plotters::style::text_anchor::Pos::new(
        plotters::style::text_anchor::HPos::Center,
        plotters::style::text_anchor::VPos::Top,
    );
    head.draw_text(
        &run.title("Separation and utility"),
        &font(34.0).pos(centre),
        (700, 14),
    )?;
    let (top, bottom) = body.split_vertically(500);
    let tm = minutes_of(&run.ticks);
    let sep = decimate(&tm, run.ticks.col("separation_min_m"), 4000);
    let overall = sep.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let caption = if overall.is_finite() {
        let at = sep.iter().find(|p| p.1 == overall).map_or(0.0, |p| p.0);
        format!(
            "smallest distance between two UAVs (overall minimum {overall:.2} m at {at:.2} min)"
        )
    } else {
        "smallest distance between two UAVs (one UAV: none)".to_string()
    };
    let mut chart = ChartBuilder::on(&top)
        .caption(caption, font(24.0))
        .margin(20)
        .margin_right(40)
        .x_label_area_size(50)
        .y_label_area_size(100)
        .build_cartesian_2d(t_range(run), y_range(&[&sep], true))?;
    time_mesh(&mut chart, run, "min separation (m)")?;
    // The near-miss distance the run counted with (`[safety]`), as a red line.
    if let Some(limit) = run
        .summary
        .as_ref()
        .map(|s| s.safety.min_separation_m)
        .filter(|l| *l > 0.0 && l.is_finite() && *l < chart.y_range().end)
    {
        let t = t_range(run);
        chart.draw_series(LineSeries::new(
            [(t.start, limit), (t.end, limit)],
            RGBColor(200, 30, 30).stroke_width(2),
        ))?;
        chart.draw_series(std::iter::once(Text::new(
            format!("near miss below {limit} m"),
            (t.end * 0.01, limit),
            font(20.0)
                .color(&RGBColor(200, 30, 30))
                .pos(plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Left,
                    plotters::style::text_anchor::VPos::Bottom,
                )),
        )))?;
    }
    chart.draw_series(LineSeries::new(
        sep.iter().copied(),
        RGBColor(30, 90, 200).stroke_width(4),
    ))?;

    let parts: [(&str, &str, RGBColor, u32); 4] = [
        ("psi", "Ψ = U + V + kinetic", RGBColor(110, 110, 110), 8),
        ("psi_u", "U (task utility)", BURNING, 3),
        ("psi_v", "V (UAV interaction)", RGBColor(30, 90, 200), 3),
        ("psi_kinetic", "kinetic", RGBColor(0, 150, 60), 3),
    ];
    let series: Vec<Vec<(f64, f64)>> = parts
        .iter()
        .map(|(col, ..)| decimate(&tm, run.ticks.col(col), 4000))
        .collect();
    // Ψ falls by orders of magnitude and its parts differ as much: a log axis shows all four.
    let ((lo, hi), series) = on_log_axis(series, (1e-3, 1.0));
    let mut chart = ChartBuilder::on(&bottom)
        .caption(
            "Ψ, what the control law drives down, and its parts (log scale)",
            font(24.0),
        )
        .margin(20)
        .margin_right(350)
        .x_label_area_size(60)
        .y_label_area_size(100)
        .build_cartesian_2d(t_range(run), (lo / 2.0..hi * 2.0).log_scale())?;
    log_time_mesh(&mut chart, run, "Ψ")?;
    // Ψ first (wide, grey), its parts over it; the legend sits right of the plot.
    let (bw, _) = bottom.dim_in_pixel();
    let mut y = 120;
    for ((_, label, color, width), s) in parts.iter().zip(&series) {
        chart.draw_series(LineSeries::new(
            s.iter().copied(),
            color.stroke_width(*width),
        ))?;
        let x = bw as i32 - 330;
        bottom.draw(&PathElement::new(
            vec![(x, y), (x + 30, y)],
            color.stroke_width(*width),
        ))?;
        let style = font(22.0).pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Left,
            plotters::style::text_anchor::VPos::Center,
        ));
        bottom.draw_text(label, &style, (x + 40, y))?;
        y += 40;
    }
    Ok(())
}

#[cfg(test)]
mod tests {

    /// Labels on the steps plotters picks never read alike: a 5-minute run's time axis used
    /// to say "0 0 1 2 2 2 3 4 4 4 5".
    #[test]
    fn tick_labels_on_their_step_are_all_different() {
        for span in [0.05, 0.9, 2.6, 5.1, 7.3, 12.0, 61.0, 333.0, 1e4] {
            let step = label_step(span);
            let f = tick_fmt(span);
            let labels: Vec<String> = (0..=AXIS_LABELS + 1)
                .map(|k| f(&(k as f64 * step)))
                .collect();
            let mut unique = labels.clone();
            unique.dedup();
            assert_eq!(unique, labels, "span {span}, step {step}");
            assert!(
                span / step <= AXIS_LABELS as f64 + 1e-9,
                "span {span}, step {step}"
            );
        }
    }
    use super::*;

    #[test]
    fn decimation_keeps_extremes() {
        let xs: Vec<f64> = (0..10_000).map(f64::from).collect();
        let mut ys = vec![0.0; 10_000];
        ys[5_555] = 7.0;
        ys[1_234] = -3.0;
        let d = decimate(&xs, &ys, 1000);
        assert!(d.len() <= 1002);
        assert!(d.contains(&(5555.0, 7.0)) && d.contains(&(1234.0, -3.0)));
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
    }

    #[test]
    fn four_panels_span_the_run() {
        let snaps: Vec<Snap> = (0..=60)
            .map(|k| Snap {
                t: k as f64 * 5.0,
                asc: None,
                geojson: String::new(),
            })
            .collect();
        let t: Vec<f64> = four_snapshots(&snaps).iter().map(|&i| snaps[i].t).collect();
        assert_eq!(t, [0.0, 100.0, 200.0, 300.0]);
    }

    #[test]
    fn rings_come_from_the_named_region() {
        let text = r#"{"type":"FeatureCollection","features":[
            {"type":"Feature","properties":{"region":"front"},"geometry":{"type":"MultiPolygon","coordinates":[[[[0,0],[1,0],[1,1],[0,0]]]]}},
            {"type":"Feature","properties":{"region":"burning"},"geometry":{"type":"MultiPolygon","coordinates":[]}}]}"#;
        let r = geojson_rings(text, "front");
        assert_eq!(
            r,
            vec![vec![(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 0.0)]]
        );
        assert!(geojson_rings(text, "burning").is_empty());
    }
}
