//! The per-tick logs of a run (`ticks.csv`, `trajectories.csv`) and the world's outcome.
//!
//! Whoever owns the `World` writes them — the world process in an ipc run, the run itself
//! in-process — so both transports leave the same files. The outcome is written as
//! `world.json`; the supervisor folds it into `summary.json`.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::sim::{TickRecord, World};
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
        Ok(Recorder { ticks, traj })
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
        Ok(())
    }

    pub fn finish(mut self) -> io::Result<()> {
        self.ticks.flush()?;
        self.traj.flush()
    }
}
