//! The per-tick logs of a run (`ticks.csv`, `trajectories.csv`, `snapshots/`) and the world's
//! outcome, in the run directory's schema (`firefleet_common::rundir`).
//!
//! The tick driver owns the one [`Recorder`] of a run, whichever transport it runs on, so both
//! transports leave the same files.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use firefleet_common::rundir::{
    self, EndReason, Row, SnapshotRow, TickRow, TrajectoryRow, WorldOutcome, create_new_file,
};
use firefleet_common::scenario::{Scenario, Task};

use crate::sim::{Fire, World};
use crate::snapshot;

/// Snapshots a run takes when nobody says otherwise: about this many…
pub const SNAPSHOTS_PER_RUN: f64 = 120.0;
/// …but fewer on big grids: at most this many grid cells written over the run (≥ 6 snapshots).
pub const SNAPSHOT_CELL_BUDGET: f64 = 30.0e6;

/// Below this many vehicles per thread their rows are formatted on one.
const MIN_ROWS_PER_THREAD: usize = 64;

/// The default snapshot interval: the first round number of seconds (1, 2, 5, 10, 20, 30, 60, …)
/// giving about [`SNAPSHOTS_PER_RUN`] snapshots over the run's duration.
pub fn default_snapshot_every_s(sc: &Scenario) -> f64 {
    let cells = (sc.grid_cols() * sc.grid_rows()) as f64;
    let n = if sc.fire.model.on_cells() {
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

/// A sim time as `summary.json` shows it: to the microsecond, so that tick × dt reads as
/// 315.4, not 315.40000000000003.
fn us(t_s: f64) -> f64 {
    (t_s * 1e6).round() / 1e6
}

/// What the world measured over a run, for `summary.json`.
pub fn outcome(w: &World, lockstep: &crate::lockstep::Lockstep, end: EndReason) -> WorldOutcome {
    let counters = &lockstep.counters;
    let last = w.last_record();
    let track = w.scenario().task == Task::Track;
    WorldOutcome {
        ticks: w.tick(),
        sim_time_s: us(w.sim_time_s()),
        fire_out_time_s: w.fire_out_time_s().map(us),
        edge_reached_s: w.edge_reached_s().map(us),
        burning_cells_final: last.burning_cells,
        affected_cells: w.affected_cells(),
        front_distance_mean_m: last.front_distance_mean_m.filter(|_| track),
        front_gap_ratio_max: last.front_gap_ratio.filter(|_| track),
        separation_min_m: Some(w.separation_min_m()).filter(|s| s.is_finite()),
        trajectory_sha256: w.trajectory_sha256(),
        deadline_misses: counters.deadline_misses,
        // Every message that did not fly: bad values, future ticks, duplicates, forgeries.
        rejected_commands: counters.rejected + counters.refused,
        late_commands: counters.late,
        end,
        latency_us: None,
        checkpoints: None,
        tick_cost_us: None,
        refills: w.refills(),
        suppressant_used_cells: w.suppressant_used_cells(),
        burnt_area_m2: w.affected_cells() as f64 * w.cell_m() * w.cell_m(),
        comm: Default::default(),
        refusals: lockstep.refusals(),
        safety: w.safety_stats(),
        lattice: w.lattice_stats(),
    }
}

/// How a run that stopped at `w` ended: its own end, or cut short.
pub fn end_reason(w: &World) -> EndReason {
    if w.fire_out_time_s().is_some() {
        EndReason::FireOut
    } else if w.is_done() {
        EndReason::Duration
    } else {
        EndReason::Interrupted
    }
}

/// Where a recorder stood at a checkpoint: how long each file was, and the snapshot
/// bookkeeping. A resumed recorder cuts the files back to these lengths (and removes the
/// snapshots taken after), so nothing is written twice.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RecorderState {
    pub ticks_bytes: u64,
    pub trajectories_bytes: u64,
    pub index_bytes: u64,
    pub every_ticks: u64,
    pub every_s: Option<f64>,
    pub last_snapshot_tick: Option<u64>,
}

/// Streams one row per tick to `ticks.csv` and one row per vehicle per tick to
/// `trajectories.csv`, buffered: the hot loop never waits on the disk for long.
pub struct Recorder {
    /// `None`: a recorder that writes nothing ([`Recorder::discard`]).
    files: Option<Files>,
    line: String,
}

struct Files {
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

fn header(f: &mut BufWriter<File>, h: &str) -> io::Result<()> {
    writeln!(f, "{h}")
}

impl Recorder {
    pub fn create(dir: &Path) -> io::Result<Self> {
        let mut ticks =
            BufWriter::with_capacity(1 << 16, create_new_file(&dir.join(rundir::TICKS_CSV))?);
        let mut traj = BufWriter::with_capacity(
            1 << 16,
            create_new_file(&dir.join(rundir::TRAJECTORIES_CSV))?,
        );
        header(&mut ticks, TickRow::HEADER)?;
        header(&mut traj, TrajectoryRow::HEADER)?;
        let snap_dir = dir.join(rundir::SNAPSHOT_DIR);
        std::fs::create_dir(&snap_dir)
            .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", snap_dir.display())))?;
        let mut index =
            BufWriter::new(create_new_file(&snap_dir.join(rundir::SNAPSHOT_INDEX_CSV))?);
        header(&mut index, SnapshotRow::HEADER)?;
        let snaps = Snapshots {
            dir: snap_dir,
            index,
            every_ticks: 0,
            every_s: None,
            last_tick: None,
        };
        Ok(Recorder {
            files: Some(Files { ticks, traj, snaps }),
            line: String::with_capacity(256),
        })
    }

    /// A recorder that writes no file: the learning environment's (`docs/learning.md`),
    /// whose episodes are thousands of runs nobody plots. The world's trajectory hash is the
    /// world's own, so it is the same with or without files.
    pub fn discard() -> Self {
        Recorder {
            files: None,
            line: String::new(),
        }
    }

    /// Flushes and says where every file stands (for a checkpoint).
    pub fn checkpoint(&mut self) -> io::Result<RecorderState> {
        self.flush()?;
        let Some(f) = &mut self.files else {
            return Ok(RecorderState {
                ticks_bytes: 0,
                trajectories_bytes: 0,
                index_bytes: 0,
                every_ticks: 0,
                every_s: None,
                last_snapshot_tick: None,
            });
        };
        f.snaps.index.flush()?;
        let len = |w: &BufWriter<File>| w.get_ref().metadata().map(|m| m.len());
        Ok(RecorderState {
            ticks_bytes: len(&f.ticks)?,
            trajectories_bytes: len(&f.traj)?,
            index_bytes: len(&f.snaps.index)?,
            every_ticks: f.snaps.every_ticks,
            every_s: f.snaps.every_s,
            last_snapshot_tick: f.snaps.last_tick,
        })
    }

    /// Reopens a run directory's files where a checkpoint left them: each cut back to its
    /// recorded length, the snapshots indexed after it removed.
    pub fn resume(dir: &Path, st: &RecorderState) -> io::Result<Self> {
        use std::os::unix::fs::OpenOptionsExt;
        let open = |p: &Path, len: u64| -> io::Result<File> {
            let f = std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
                .open(p)
                .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", p.display())))?;
            let have = f.metadata()?.len();
            if have < len {
                return Err(io::Error::new(
                    io::ErrorKind::InvalidData,
                    format!(
                        "{} holds {have} bytes, the checkpoint knows {len}: not this run's file",
                        p.display()
                    ),
                ));
            }
            f.set_len(len)?;
            let mut f = f;
            std::io::Seek::seek(&mut f, std::io::SeekFrom::End(0))?;
            Ok(f)
        };
        let snap_dir = dir.join(rundir::SNAPSHOT_DIR);
        let index_path = snap_dir.join(rundir::SNAPSHOT_INDEX_CSV);
        // The snapshots indexed after the checkpoint are taken again: remove them first.
        let text = firefleet_common::bounded::read_to_string(&index_path, 256 << 20)?;
        if let Some(after) = text.get(st.index_bytes as usize..) {
            for line in after.lines() {
                for name in line.split(',').skip(2) {
                    if let Some(n) = rundir::confined_name(name) {
                        let _ = std::fs::remove_file(snap_dir.join(n));
                    }
                }
            }
        }
        Ok(Recorder {
            files: Some(Files {
                ticks: BufWriter::with_capacity(
                    1 << 16,
                    open(&dir.join(rundir::TICKS_CSV), st.ticks_bytes)?,
                ),
                traj: BufWriter::with_capacity(
                    1 << 16,
                    open(&dir.join(rundir::TRAJECTORIES_CSV), st.trajectories_bytes)?,
                ),
                snaps: Snapshots {
                    dir: snap_dir,
                    index: BufWriter::new(open(&index_path, st.index_bytes)?),
                    every_ticks: st.every_ticks,
                    every_s: st.every_s,
                    last_tick: st.last_snapshot_tick,
                },
            }),
            line: String::with_capacity(256),
        })
    }

    /// Takes fire snapshots every `s` sim seconds instead of the default
    /// ([`default_snapshot_every_s`]).
    pub fn with_snapshot_every_s(mut self, s: f64) -> Self {
        if let Some(f) = &mut self.files {
            f.snaps.every_s = Some(s);
        }
        self
    }

    /// Writes the fire as it is now into `snapshots/` (`.asc` for the grid, `.geojson`
    /// always) and indexes it; a second call on the same tick does nothing. [`Self::record`]
    /// calls it when one is due and at the run's end; call it before [`Self::finish`] when
    /// a run is stopped early.
    pub fn snapshot(&mut self, w: &World) -> io::Result<()> {
        let Some(f) = &mut self.files else {
            return Ok(());
        };
        Self::snapshot_into(f, &mut self.line, w)
    }

    fn snapshot_into(files: &mut Files, line: &mut String, w: &World) -> io::Result<()> {
        let snaps = &mut files.snaps;
        if snaps.last_tick == Some(w.tick()) {
            return Ok(());
        }
        snaps.last_tick = Some(w.tick());
        let t = w.sim_time_s();
        let asc = match w.fire() {
            Fire::Grid(g) => {
                let name = rundir::asc_name(t);
                let mut f = BufWriter::new(create_new_file(&snaps.dir.join(&name))?);
                snapshot::write_grid_asc(&mut f, g)?;
                f.flush()?;
                name
            }
            _ => String::new(),
        };
        let geojson = rundir::geojson_name(t);
        rundir::write_new_file(
            &snaps.dir.join(&geojson),
            snapshot::fire_geojson(w).as_bytes(),
        )?;
        let row = SnapshotRow {
            tick: w.tick(),
            sim_time_s: t,
            asc,
            geojson,
        };
        line.clear();
        row.write(line);
        writeln!(snaps.index, "{line}")?;
        snaps.index.flush()
    }

    /// Records the world's current state; `deadline_misses` is this tick's count.
    pub fn record(&mut self, w: &World, deadline_misses: u64) -> io::Result<()> {
        let Some(f) = &mut self.files else {
            return Ok(());
        };
        let row = TickRow {
            deadline_misses,
            ..*w.last_record()
        };
        self.line.clear();
        row.write(&mut self.line);
        writeln!(f.ticks, "{}", self.line)?;
        // The vehicles' rows, formatted on the world's threads (formatting the numbers is the
        // cost) in contiguous shares and written in id order: the same bytes on any number.
        let rows = |ids: std::ops::Range<usize>| {
            let mut out = String::with_capacity(ids.len() * 64);
            for id in ids {
                let v = &w.vehicles()[id];
                TrajectoryRow {
                    tick: row.tick,
                    sim_time_s: row.sim_time_s,
                    id,
                    x_m: v.x_m,
                    y_m: v.y_m,
                    heading_rad: v.heading_rad,
                    speed_mps: v.speed_mps,
                    alive: w.alive()[id],
                    tank_cells: w.tank_capacity().map(|_| w.tank_left()[id]),
                }
                .write(&mut out);
                out.push('\n');
            }
            out
        };
        let n = w.vehicles().len();
        let threads = w.threads().min(n / MIN_ROWS_PER_THREAD).max(1);
        if threads == 1 {
            f.traj.write_all(rows(0..n).as_bytes())?;
        } else {
            let parts = firefleet_common::shares::on_ranges(
                &firefleet_common::shares::equal_ranges(n, threads),
                rows,
            );
            for p in &parts {
                f.traj.write_all(p.as_bytes())?;
            }
        }
        if f.snaps.every_ticks == 0 {
            let sc = w.scenario();
            let every_s = f
                .snaps
                .every_s
                .unwrap_or_else(|| default_snapshot_every_s(sc));
            f.snaps.every_ticks = ((every_s / sc.dt_s).round() as u64).max(1);
        }
        if w.tick().is_multiple_of(f.snaps.every_ticks) || w.is_done() {
            Self::snapshot_into(f, &mut self.line, w)?;
        }
        Ok(())
    }

    /// Pushes buffered rows to the files, so a world killed later loses nothing before this.
    pub fn flush(&mut self) -> io::Result<()> {
        let Some(f) = &mut self.files else {
            return Ok(());
        };
        f.ticks.flush()?;
        f.traj.flush()
    }

    pub fn finish(mut self) -> io::Result<()> {
        self.flush()
    }
}
