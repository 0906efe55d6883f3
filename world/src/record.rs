//! The per-tick logs of a run (`ticks.csv`, `trajectories.csv`) and the world's outcome.
//!
//! Whoever owns the `World` writes them — the world process in an ipc run, the run itself
//! in-process — so both transports leave the same files. The outcome is written as
//! `world.json`; the supervisor folds it into `summary.json`.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::sim::{Fire, TickRecord, World};
use crate::snapshot;
use firefleet_common::scenario::Task;

/// What the world measured over a run (the physics half of `summary.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WorldOutcome {
    pub ticks: u64,
    pub sim_time_s: f64,
    pub fire_out_time_s: Option<f64>,
    pub burning_cells_final: usize,
    pub affected_cells: usize,
    pub front_distance_mean_m: Option<f64>,
    pub front_gap_ratio_max: Option<f64>,
    /// `None` only for a single UAV.
    pub separation_min_m: Option<f64>,
    pub trajectory_sha256: String,
    pub deadline_misses: u64,
    pub rejected_commands: u64,
    /// True when the run reached its end (duration or fire out) rather than being stopped.
    pub completed: bool,
    /// Commands that came too late for their tick (after the world moved on).
    #[serde(default)]
    pub late_commands: u64,
    /// Per-link latencies (ipc runs only).
    #[serde(default)]
    pub latency_us: Option<crate::latency::LinkLatencies>,
}

impl WorldOutcome {
    pub fn from_world(w: &World, deadline_misses: u64, rejected_commands: u64) -> Self {
        let last = w.last_record();
        let front = if w.scenario().task == Task::Track {
            last.front
        } else {
            None
        };
        WorldOutcome {
            ticks: w.tick(),
            sim_time_s: w.sim_time_s(),
            fire_out_time_s: w.fire_out_time_s(),
            burning_cells_final: last.burning_cells,
            affected_cells: w.affected_cells(),
            front_distance_mean_m: front.map(|f| f.distance_mean_m),
            front_gap_ratio_max: front.map(|f| f.gap_ratio_max),
            separation_min_m: Some(w.separation_min_m()).filter(|s| s.is_finite()),
            trajectory_sha256: w.trajectory_sha256(),
            deadline_misses,
            rejected_commands,
            completed: w.is_done(),
            late_commands: 0,
            latency_us: None,
        }
    }

    pub fn write(&self, path: &Path) -> io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(io::Error::other)?;
        std::fs::write(path, text)
    }

    pub fn read(path: &Path) -> io::Result<Self> {
        let text = std::fs::read_to_string(path)?;
        serde_json::from_str(&text).map_err(io::Error::other)
    }
}

pub const TICKS_CSV: &str = "ticks.csv";
pub const TRAJECTORIES_CSV: &str = "trajectories.csv";
pub const WORLD_JSON: &str = "world.json";

/// Streams one row per tick to `ticks.csv` and one row per vehicle per tick to
/// `trajectories.csv`, buffered: the hot loop never waits on the disk for long.
pub struct Recorder {
    ticks: BufWriter<File>,
    traj: BufWriter<File>,
    snaps: Snapshots,
}

/// Fire snapshots (`snapshots/`): taken every `every_ticks`, at the start and at the end.
struct Snapshots {
    dir: PathBuf,
    index: BufWriter<File>,
    /// 0 until the first record (then chosen from the scenario, unless set).
    every_ticks: u64,
    every_s: Option<f64>,
    last_tick: Option<u64>,
}

/// Snapshots a run takes when nobody says otherwise: about this many…
pub const SNAPSHOTS_PER_RUN: f64 = 120.0;
/// …but fewer on big grids: at most this many grid cells written over the run (≥ 6 snapshots).
pub const SNAPSHOT_CELL_BUDGET: f64 = 30.0e6;

/// The default snapshot interval: the first round number of seconds (1, 2, 5, 10, 20, 30, 60, …)
/// giving about [`SNAPSHOTS_PER_RUN`] snapshots over the run's duration.
pub fn default_snapshot_every_s(sc: &firefleet_common::Scenario) -> f64 {
    let cells = (sc.grid_cols() * sc.grid_rows()) as f64;
    let n = if sc.fire.model == firefleet_common::scenario::FireModel::Grid {
        (SNAPSHOT_CELL_BUDGET / cells.max(1.0)).clamp(6.0, SNAPSHOTS_PER_RUN)
    } else {
        SNAPSHOTS_PER_RUN
    };
    let want = sc.duration_s / n;
    const NICE_S: [f64; 13] = [
        1.0, 2.0, 5.0, 10.0, 20.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1200.0, 1800.0, 3600.0,
    ];
    NICE_S
        .iter()
        .copied()
        .find(|&s| s >= want)
        .unwrap_or_else(|| want.ceil())
}

impl Recorder {
    pub fn create(dir: &Path) -> io::Result<Self> {
        let mut ticks = BufWriter::with_capacity(1 << 16, File::create(dir.join(TICKS_CSV))?);
        let mut traj = BufWriter::with_capacity(1 << 16, File::create(dir.join(TRAJECTORIES_CSV))?);
        writeln!(
            ticks,
            "tick,sim_time_s,burning_cells,affected_cells,psi,psi_u,psi_v,psi_kinetic,du_dt,\
             separation_min_m,front_distance_mean_m,front_distance_max_m,front_gap_ratio,failsafe,deadline_misses"
        )?;
        writeln!(
            traj,
            "tick,sim_time_s,id,x_m,y_m,heading_rad,speed_mps,alive"
        )?;
        let snap_dir = dir.join(snapshot::SNAPSHOT_DIR);
        std::fs::create_dir_all(&snap_dir)?;
        let mut index = BufWriter::new(File::create(snap_dir.join(snapshot::INDEX_CSV))?);
        writeln!(index, "tick,sim_time_s,asc,geojson")?;
        let snaps = Snapshots {
            dir: snap_dir,
            index,
            every_ticks: 0,
            every_s: None,
            last_tick: None,
        };
        Ok(Recorder { ticks, traj, snaps })
    }

    /// Takes fire snapshots every `s` sim seconds instead of the default
    /// ([`default_snapshot_every_s`]).
    pub fn with_snapshot_every_s(mut self, s: f64) -> Self {
        self.snaps.every_s = Some(s);
        self
    }

    /// Writes the fire as it is now into `snapshots/` (`.asc` for the grid, `.geojson`
    /// always) and indexes it; a second call on the same tick does nothing. [`Self::record`]
    /// calls it when one is due and at the run's end; call it before [`Self::finish`] when
    /// a run is stopped early.
    pub fn snapshot(&mut self, w: &World) -> io::Result<()> {
        if self.snaps.last_tick == Some(w.tick()) {
            return Ok(());
        }
        self.snaps.last_tick = Some(w.tick());
        let t = w.sim_time_s();
        let asc = match w.fire() {
            Fire::Grid(g) => {
                let name = snapshot::asc_name(t);
                let mut f = BufWriter::new(File::create(self.snaps.dir.join(&name))?);
                snapshot::write_grid_asc(&mut f, g)?;
                f.flush()?;
                name
            }
            _ => String::new(),
        };
        let gj = snapshot::geojson_name(t);
        std::fs::write(self.snaps.dir.join(&gj), snapshot::fire_geojson(w))?;
        writeln!(self.snaps.index, "{},{:.3},{},{}", w.tick(), t, asc, gj)?;
        self.snaps.index.flush()
    }

    /// Records the world's current state; `deadline_misses` is this tick's count.
    pub fn record(&mut self, w: &World, deadline_misses: u64) -> io::Result<()> {
        let r: &TickRecord = w.last_record();
        let sep = if r.separation_min_m.is_finite() {
            format!("{:.4}", r.separation_min_m)
        } else {
            String::new()
        };
        let (fd, fm, fg) = match r.front {
            Some(f) => (
                format!("{:.4}", f.distance_mean_m),
                format!("{:.4}", f.distance_max_m),
                format!("{:.4}", f.gap_ratio_max),
            ),
            None => (String::new(), String::new(), String::new()),
        };
        writeln!(
            self.ticks,
            "{},{:.3},{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{},{},{},{},{},{}",
            r.tick,
            r.sim_time_s,
            r.burning_cells,
            r.affected_cells,
            r.psi.psi(),
            r.psi.u,
            r.psi.v,
            r.psi.kinetic,
            r.du_dt,
            sep,
            fd,
            fm,
            fg,
            r.failsafe,
            deadline_misses
        )?;
        for (id, (v, a)) in w.vehicles().iter().zip(w.alive()).enumerate() {
            writeln!(
                self.traj,
                "{},{:.3},{},{:.4},{:.4},{:.4},{:.4},{}",
                r.tick, r.sim_time_s, id, v.x_m, v.y_m, v.heading_rad, v.speed_mps, *a as u8
            )?;
        }
        if self.snaps.every_ticks == 0 {
            let sc = w.scenario();
            let every_s = self
                .snaps
                .every_s
                .unwrap_or_else(|| default_snapshot_every_s(sc));
            self.snaps.every_ticks = ((every_s / sc.dt_s).round() as u64).max(1);
        }
        if w.tick().is_multiple_of(self.snaps.every_ticks) || w.is_done() {
            self.snapshot(w)?;
        }
        Ok(())
    }

    /// Pushes buffered rows to the files, so a world killed later loses nothing before this.
    pub fn flush(&mut self) -> io::Result<()> {
        self.ticks.flush()?;
        self.traj.flush()
    }

    pub fn finish(mut self) -> io::Result<()> {
        self.ticks.flush()?;
        self.traj.flush()
    }
}
