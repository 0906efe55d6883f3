//! Typed rows of the run directory's CSV tables: one struct per table, one header, one
//! writer and one parser, so the world that writes a row and the plot that reads it back
//! cannot disagree about a column.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::limits::MAX_AGENTS;

/// A table row: its header, how it is written, how it is read back.
pub trait Row: Sized {
    /// The header line (no newline).
    const HEADER: &'static str;
    /// Appends the row (no newline) to `out`.
    fn write(&self, out: &mut String);
    /// Parses one line, given the header's column positions.
    fn parse(cols: &Columns, fields: &[&str]) -> Result<Self, String>;
}

/// Column name → position, from a file's header line.
pub struct Columns(Vec<String>);

impl Columns {
    fn get<'a>(&self, fields: &[&'a str], name: &str) -> Option<&'a str> {
        self.0
            .iter()
            .position(|c| c == name)
            .and_then(|i| fields.get(i).copied())
    }

    fn req<'a>(&self, fields: &[&'a str], name: &str) -> Result<&'a str, String> {
        self.get(fields, name)
            .ok_or_else(|| format!("no column `{name}`"))
    }

    fn num<T: std::str::FromStr>(&self, fields: &[&str], name: &str) -> Result<T, String> {
        let s = self.req(fields, name)?;
        s.parse()
            .map_err(|_| format!("`{name}`: `{s}` is not a number"))
    }

    /// An optional float: empty means none; a column an older file lacks too.
    fn opt(&self, fields: &[&str], name: &str) -> Result<Option<f64>, String> {
        match self.get(fields, name) {
            None | Some("") => Ok(None),
            Some(s) => s
                .parse()
                .map(Some)
                .map_err(|_| format!("`{name}`: `{s}` is not a number")),
        }
    }
}

/// Why a table could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: line {line}: {message}")]
    Bad {
        path: PathBuf,
        line: usize,
        message: String,
    },
}

/// Largest table read back (`ticks.csv`, `trajectories.csv`, `results.csv`): a 1000-agent
/// run's trajectories of a simulated hour are about 1 GiB.
pub const MAX_TABLE_BYTES: u64 = 2 << 30;

/// Reads a whole table. A last line cut short (a process killed mid-write) is dropped; any
/// other bad line is an error naming the file and line.
pub fn read_rows<R: Row>(path: &Path) -> Result<Vec<R>, ReadError> {
    let text =
        crate::bounded::read_to_string(path, MAX_TABLE_BYTES).map_err(|source| ReadError::Io {
            path: path.to_owned(),
            source,
        })?;
    let bad = |line: usize, message: String| ReadError::Bad {
        path: path.to_owned(),
        line,
        message,
    };
    let mut lines = text.lines();
    let header = lines.next().ok_or_else(|| bad(1, "empty file".into()))?;
    let cols = Columns(header.split(',').map(str::to_string).collect());
    let complete = text.ends_with('\n');
    let n_lines = text.lines().count();
    let mut out = Vec::new();
    for (i, line) in lines.enumerate() {
        let lineno = i + 2;
        let fields: Vec<&str> = line.split(',').collect();
        let cut_short = !complete && lineno == n_lines;
        if fields.len() != cols.0.len() {
            if cut_short {
                break;
            }
            return Err(bad(
                lineno,
                format!("{} fields, the header has {}", fields.len(), cols.0.len()),
            ));
        }
        match R::parse(&cols, &fields) {
            Ok(r) => out.push(r),
            Err(_) if cut_short => break,
            Err(m) => return Err(bad(lineno, m)),
        }
    }
    Ok(out)
}

fn opt4(out: &mut String, v: Option<f64>) {
    if let Some(v) = v.filter(|v| v.is_finite()) {
        let _ = write!(out, "{v:.4}");
    }
}

/// One row of `ticks.csv`: what the world measured after a tick (tick 0: the start).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TickRow {
    pub tick: u64,
    pub sim_time_s: f64,
    pub burning_cells: usize,
    /// Cells that ever burnt (burning, burnt or put out while burning).
    pub affected_cells: usize,
    pub psi: f64,
    pub psi_u: f64,
    pub psi_v: f64,
    pub psi_kinetic: f64,
    /// ∂U/∂t: U at the tick's start positions, after the fire moved, minus U before, over dt
    /// (positions held; exactly 0 on a static fire).
    pub du_dt: f64,
    /// dU/dt along the trajectory: (U(q_{k+1}, t_{k+1}) − U(q_k, t_k))/dt.
    pub du_dt_total: f64,
    /// Smallest distance between two UAVs (`None` for one UAV).
    pub separation_min_m: Option<f64>,
    /// Track task: mean and largest distance of the UAVs to the front, largest gap over the
    /// even gap.
    pub front_distance_mean_m: Option<f64>,
    pub front_distance_max_m: Option<f64>,
    pub front_gap_ratio: Option<f64>,
    /// Vehicles flown by the failsafe this tick.
    pub failsafe: usize,
    pub deadline_misses: u64,
    /// The fire touches the terrain edge (a burning or burnt cell in the outermost ring).
    pub fire_at_edge: bool,
    /// Cells of suppressant left in the swarm's tanks (`None`: unlimited tanks).
    pub suppressant_left_cells: Option<u64>,
}

impl Row for TickRow {
    const HEADER: &'static str = "tick,sim_time_s,burning_cells,affected_cells,psi,psi_u,psi_v,psi_kinetic,du_dt,\
separation_min_m,front_distance_mean_m,front_distance_max_m,front_gap_ratio,failsafe,deadline_misses,\
du_dt_total,fire_at_edge,suppressant_left_cells";

    fn write(&self, out: &mut String) {
        let _ = write!(
            out,
            "{},{:.3},{},{},{:.6},{:.6},{:.6},{:.6},{:.6},",
            self.tick,
            self.sim_time_s,
            self.burning_cells,
            self.affected_cells,
            self.psi,
            self.psi_u,
            self.psi_v,
            self.psi_kinetic,
            self.du_dt
        );
        opt4(out, self.separation_min_m);
        out.push(',');
        opt4(out, self.front_distance_mean_m);
        out.push(',');
        opt4(out, self.front_distance_max_m);
        out.push(',');
        opt4(out, self.front_gap_ratio);
        let _ = write!(
            out,
            ",{},{},{:.6},{}",
            self.failsafe, self.deadline_misses, self.du_dt_total, self.fire_at_edge as u8
        );
        out.push(',');
        if let Some(n) = self.suppressant_left_cells {
            let _ = write!(out, "{n}");
        }
    }

    fn parse(c: &Columns, f: &[&str]) -> Result<Self, String> {
        Ok(TickRow {
            tick: c.num(f, "tick")?,
            sim_time_s: c.num(f, "sim_time_s")?,
            burning_cells: c.num(f, "burning_cells")?,
            affected_cells: c.num(f, "affected_cells")?,
            psi: c.num(f, "psi")?,
            psi_u: c.num(f, "psi_u")?,
            psi_v: c.num(f, "psi_v")?,
            psi_kinetic: c.num(f, "psi_kinetic")?,
            du_dt: c.num(f, "du_dt")?,
            du_dt_total: c.opt(f, "du_dt_total")?.unwrap_or(0.0),
            separation_min_m: c.opt(f, "separation_min_m")?,
            front_distance_mean_m: c.opt(f, "front_distance_mean_m")?,
            front_distance_max_m: c.opt(f, "front_distance_max_m")?,
            front_gap_ratio: c.opt(f, "front_gap_ratio")?,
            failsafe: c.num(f, "failsafe")?,
            deadline_misses: c.num(f, "deadline_misses")?,
            fire_at_edge: c.get(f, "fire_at_edge") == Some("1"),
            // Older files have no such column: unlimited tanks, as they were.
            suppressant_left_cells: match c.get(f, "suppressant_left_cells") {
                None | Some("") => None,
                Some(s) => Some(s.parse().map_err(|_| {
                    format!("`suppressant_left_cells`: `{s}` is not a whole number")
                })?),
            },
        })
    }
}

/// One row of `trajectories.csv`: one UAV after one tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrajectoryRow {
    pub tick: u64,
    pub sim_time_s: f64,
    pub id: usize,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    pub speed_mps: f64,
    /// Flown by its agent (true) or by the failsafe.
    pub alive: bool,
    /// Cells of suppressant left in its tank (`None`, an empty column: unlimited tanks, and
    /// files written before the column existed). The replay page draws it under the UAV.
    pub tank_cells: Option<u32>,
}

impl Row for TrajectoryRow {
    const HEADER: &'static str =
        "tick,sim_time_s,id,x_m,y_m,heading_rad,speed_mps,alive,tank_cells";

    fn write(&self, out: &mut String) {
        let _ = write!(
            out,
            "{},{:.3},{},{:.4},{:.4},{:.4},{:.4},{}",
            self.tick,
            self.sim_time_s,
            self.id,
            self.x_m,
            self.y_m,
            self.heading_rad,
            self.speed_mps,
            self.alive as u8
        );
        out.push(',');
        if let Some(t) = self.tank_cells {
            let _ = write!(out, "{t}");
        }
    }

    fn parse(c: &Columns, f: &[&str]) -> Result<Self, String> {
        let id: usize = c.num(f, "id")?;
        if id >= MAX_AGENTS {
            return Err(format!("`id`: {id} is not below {MAX_AGENTS}"));
        }
        let r = TrajectoryRow {
            tick: c.num(f, "tick")?,
            sim_time_s: c.num(f, "sim_time_s")?,
            id,
            x_m: c.num(f, "x_m")?,
            y_m: c.num(f, "y_m")?,
            heading_rad: c.num(f, "heading_rad")?,
            speed_mps: c.num(f, "speed_mps")?,
            alive: c.req(f, "alive")? == "1",
            tank_cells: match c.get(f, "tank_cells") {
                None | Some("") => None,
                Some(s) => Some(
                    s.parse()
                        .map_err(|_| format!("`tank_cells`: `{s}` is not a whole number"))?,
                ),
            },
        };
        if ![r.sim_time_s, r.x_m, r.y_m, r.heading_rad, r.speed_mps]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err("a value is not finite".into());
        }
        Ok(r)
    }
}

/// One row of `snapshots/index.csv`: which files hold the fire at one tick (`asc` empty when
/// the fire is not a grid). Names are plain file names inside `snapshots/`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SnapshotRow {
    pub tick: u64,
    pub sim_time_s: f64,
    pub asc: String,
    pub geojson: String,
}

impl Row for SnapshotRow {
    const HEADER: &'static str = "tick,sim_time_s,asc,geojson";

    fn write(&self, out: &mut String) {
        let _ = write!(
            out,
            "{},{:.3},{},{}",
            self.tick, self.sim_time_s, self.asc, self.geojson
        );
    }

    fn parse(c: &Columns, f: &[&str]) -> Result<Self, String> {
        let name = |col: &str| -> Result<String, String> {
            let s = c.req(f, col)?;
            if s.is_empty() {
                return Ok(String::new());
            }
            super::confined_name(s)
                .map(str::to_string)
                .ok_or_else(|| format!("`{col}`: `{s}` is not a plain file name"))
        };
        Ok(SnapshotRow {
            tick: c.num(f, "tick")?,
            sim_time_s: c.num(f, "sim_time_s")?,
            asc: name("asc")?,
            geojson: name("geojson")?,
        })
    }
}

/// One row of an eval's `results.csv` (`firefleet eval`): one run of one scenario with one
/// controller and one seed, with the numbers of its `summary.json`. Floats are written in
/// Rust's shortest round-trip form, so a row reads back to exactly the run's values.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EvalRow {
    /// The preset name, or the scenario file's stem.
    pub scenario: String,
    /// The fault plan's name (its file's stem, or `none`); empty without `--faults`.
    pub faults: String,
    pub controller: String,
    pub seed: u64,
    /// `suppress` or `track`.
    pub task: String,
    /// The run reached its end (fire out or duration), rather than being cut short.
    pub completed: bool,
    /// `fire-out`, `duration`, `interrupted` or `world-died`.
    pub end_reason: String,
    /// Empty when the fire was not out (or for a track scenario).
    pub fire_out_time_s: Option<f64>,
    pub sim_time_s: f64,
    /// The scenario's `duration_s` (what a fire that is not out counts as in the statistics).
    pub duration_s: f64,
    pub affected_cells: usize,
    /// `affected_cells` × the cell's area.
    pub burnt_area_m2: f64,
    pub burning_cells_final: usize,
    pub edge_reached_s: Option<f64>,
    pub separation_min_m: Option<f64>,
    pub front_distance_mean_m: Option<f64>,
    pub front_gap_ratio_max: Option<f64>,
    /// Radio messages lost (`summary.json` `comm.dropped`).
    pub comm_dropped: u64,
    /// Mean age of the neighbour states the laws were given (`comm.age_mean_ticks`).
    pub comm_age_mean_ticks: f64,
    /// Ticks with two UAVs closer than `[safety] min_separation_m` (`safety.near_miss_ticks`).
    pub near_miss_ticks: u64,
    /// Lattice runs: the fraction of cells never reached (`summary.json` `lattice`).
    pub healthy_fraction: Option<f64>,
    /// Lattice runs: fire steps, the ignition counted as 1.
    pub lattice_steps: Option<u64>,
    pub wall_time_s: f64,
    pub trajectory_sha256: String,
    /// The run's own directory, relative to the eval directory.
    pub run_dir: String,
}

impl EvalRow {
    /// The group a row belongs to in the tables and the picture: "scenario", or
    /// "scenario / plan" with a fault plan.
    pub fn label(&self) -> String {
        if self.faults.is_empty() {
            self.scenario.clone()
        } else {
            format!("{} / {}", self.scenario, self.faults)
        }
    }
}

fn opt_exact(out: &mut String, v: Option<f64>) {
    if let Some(v) = v.filter(|v| v.is_finite()) {
        let _ = write!(out, "{v}");
    }
}

/// A text field of a CSV row: no separator, quote or line break (the writer refuses them, so
/// the file needs no quoting).
pub fn plain_field(s: &str) -> bool {
    !s.chars().any(|c| c == ',' || c == '"' || c.is_control())
}

impl Row for EvalRow {
    const HEADER: &'static str = "scenario,faults,controller,seed,task,completed,end_reason,fire_out_time_s,\
sim_time_s,duration_s,affected_cells,burnt_area_m2,burning_cells_final,edge_reached_s,separation_min_m,\
front_distance_mean_m,front_gap_ratio_max,comm_dropped,comm_age_mean_ticks,near_miss_ticks,healthy_fraction,lattice_steps,wall_time_s,\
trajectory_sha256,run_dir";

    fn write(&self, out: &mut String) {
        for s in [
            &self.scenario,
            &self.faults,
            &self.controller,
            &self.task,
            &self.end_reason,
            &self.trajectory_sha256,
            &self.run_dir,
        ] {
            assert!(plain_field(s), "a results.csv field must be plain: {s:?}");
        }
        let _ = write!(
            out,
            "{},{},{},{},{},{},{},",
            self.scenario,
            self.faults,
            self.controller,
            self.seed,
            self.task,
            self.completed,
            self.end_reason
        );
        opt_exact(out, self.fire_out_time_s);
        let _ = write!(
            out,
            ",{},{},{},{},{},",
            self.sim_time_s,
            self.duration_s,
            self.affected_cells,
            self.burnt_area_m2,
            self.burning_cells_final
        );
        for v in [
            self.edge_reached_s,
            self.separation_min_m,
            self.front_distance_mean_m,
            self.front_gap_ratio_max,
        ] {
            opt_exact(out, v);
            out.push(',');
        }
        let _ = write!(
            out,
            "{},{},{},",
            self.comm_dropped, self.comm_age_mean_ticks, self.near_miss_ticks,
        );
        opt_exact(out, self.healthy_fraction);
        out.push(',');
        if let Some(n) = self.lattice_steps {
            let _ = write!(out, "{n}");
        }
        let _ = write!(
            out,
            ",{},{},{}",
            self.wall_time_s, self.trajectory_sha256, self.run_dir
        );
    }

    fn parse(c: &Columns, f: &[&str]) -> Result<Self, String> {
        let text = |col: &str| c.req(f, col).map(str::to_string);
        let completed = match c.req(f, "completed")? {
            "true" => true,
            "false" => false,
            s => return Err(format!("`completed`: `{s}` is not true or false")),
        };
        Ok(EvalRow {
            scenario: text("scenario")?,
            // Columns an older file lacks: no plan, nothing lost.
            faults: c.get(f, "faults").unwrap_or("").to_string(),
            controller: text("controller")?,
            seed: c.num(f, "seed")?,
            task: text("task")?,
            completed,
            end_reason: text("end_reason")?,
            fire_out_time_s: c.opt(f, "fire_out_time_s")?,
            sim_time_s: c.num(f, "sim_time_s")?,
            duration_s: c.num(f, "duration_s")?,
            affected_cells: c.num(f, "affected_cells")?,
            burnt_area_m2: c.num(f, "burnt_area_m2")?,
            burning_cells_final: c.num(f, "burning_cells_final")?,
            edge_reached_s: c.opt(f, "edge_reached_s")?,
            separation_min_m: c.opt(f, "separation_min_m")?,
            front_distance_mean_m: c.opt(f, "front_distance_mean_m")?,
            front_gap_ratio_max: c.opt(f, "front_gap_ratio_max")?,
            comm_dropped: c.opt(f, "comm_dropped")?.map_or(0, |v| v as u64),
            comm_age_mean_ticks: c.opt(f, "comm_age_mean_ticks")?.unwrap_or(0.0),
            near_miss_ticks: c.opt(f, "near_miss_ticks")?.map_or(0, |v| v as u64),
            healthy_fraction: c.opt(f, "healthy_fraction")?,
            lattice_steps: c.opt(f, "lattice_steps")?.map(|v: f64| v as u64),
            wall_time_s: c.num(f, "wall_time_s")?,
            trajectory_sha256: text("trajectory_sha256")?,
            run_dir: text("run_dir")?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip<R: Row + PartialEq + std::fmt::Debug>(r: &R) -> R {
        let mut line = String::new();
        r.write(&mut line);
        let cols = Columns(R::HEADER.split(',').map(str::to_string).collect());
        let fields: Vec<&str> = line.split(',').collect();
        assert_eq!(fields.len(), cols.0.len(), "{line}");
        R::parse(&cols, &fields).unwrap()
    }

    #[test]
    fn rows_round_trip_through_their_header() {
        let t = TickRow {
            tick: 7,
            sim_time_s: 0.7,
            burning_cells: 12,
            affected_cells: 40,
            psi: 1.5,
            du_dt: -0.25,
            separation_min_m: Some(3.25),
            front_gap_ratio: Some(1.125),
            failsafe: 2,
            deadline_misses: 1,
            fire_at_edge: true,
            suppressant_left_cells: Some(1234),
            ..TickRow::default()
        };
        assert_eq!(round_trip(&t), t);
        assert_eq!(
            round_trip(&TickRow::default()).suppressant_left_cells,
            None,
            "unlimited tanks: an empty column"
        );
        let r = TrajectoryRow {
            tick: 3,
            sim_time_s: 0.3,
            id: 9,
            x_m: 1.5,
            y_m: -2.25,
            heading_rad: 0.5,
            speed_mps: 4.0,
            alive: true,
            tank_cells: Some(7),
        };
        assert_eq!(round_trip(&r), r);
        let unlimited = TrajectoryRow {
            tank_cells: None,
            ..r
        };
        assert_eq!(round_trip(&unlimited), unlimited);
        let s = SnapshotRow {
            tick: 10,
            sim_time_s: 1.0,
            asc: "fire_t00001.0.asc".into(),
            geojson: "front_t00001.0.geojson".into(),
        };
        assert_eq!(round_trip(&s), s);
        let e = EvalRow {
            scenario: "paper-suppress-single".into(),
            controller: "paper".into(),
            seed: 3,
            task: "suppress".into(),
            completed: true,
            end_reason: "fire-out".into(),
            fire_out_time_s: Some(315.4),
            sim_time_s: 315.4,
            duration_s: 600.0,
            affected_cells: 755,
            burnt_area_m2: 755.0,
            separation_min_m: Some(5.894205413896733),
            wall_time_s: 0.1 + 0.2,
            trajectory_sha256: "21d2".into(),
            run_dir: "runs/a/b/s3".into(),
            ..EvalRow::default()
        };
        assert_eq!(round_trip(&e), e, "floats read back exactly");
    }

    /// A ticks.csv written before the suppressant column existed still reads (unlimited).
    #[test]
    fn an_older_ticks_csv_reads_with_unlimited_tanks() {
        let dir = std::env::temp_dir().join(format!("ff-rows-old-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("ticks.csv");
        let old_header = TickRow::HEADER.trim_end_matches(",suppressant_left_cells");
        std::fs::write(
            &p,
            format!("{old_header}\n0,0.000,5,9,1.0,1.0,0.0,0.0,0.0,3.0,,,,0,0,0.0,0\n"),
        )
        .unwrap();
        let rows = read_rows::<TickRow>(&p).unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].burning_cells, 5);
        assert_eq!(rows[0].suppressant_left_cells, None);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn crafted_rows_are_refused_with_file_and_line() {
        let dir = std::env::temp_dir().join(format!("ff-rows-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("t.csv");
        std::fs::write(
            &p,
            format!(
                "{}\n0,0.0,100000000000000000,1,2,0,0,1,\n",
                TrajectoryRow::HEADER
            ),
        )
        .unwrap();
        let e = read_rows::<TrajectoryRow>(&p).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("id"), "{e}");
        std::fs::write(
            &p,
            format!("{}\n0,0.0,1,1,2,0,0,1,-3\n", TrajectoryRow::HEADER),
        )
        .unwrap();
        let e = read_rows::<TrajectoryRow>(&p).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("tank_cells"), "{e}");
        // A file from before the tank column reads with no tank level.
        std::fs::write(
            &p,
            "tick,sim_time_s,id,x_m,y_m,heading_rad,speed_mps,alive\n0,0.0,1,1,2,0,0,1\n",
        )
        .unwrap();
        let rows = read_rows::<TrajectoryRow>(&p).unwrap();
        assert_eq!(rows[0].tank_cells, None);
        std::fs::write(
            &p,
            format!(
                "{}\n0,0.0,../../etc/passwd,x.geojson\n",
                SnapshotRow::HEADER
            ),
        )
        .unwrap();
        let e = read_rows::<SnapshotRow>(&p).unwrap_err().to_string();
        assert!(e.contains("plain file name"), "{e}");
        // A last line cut short by a kill is dropped, not an error.
        std::fs::write(
            &p,
            format!(
                "{}\n0,0.0,1,1.0,2.0,0.0,0.0,1,\n1,0.1,1,1.",
                TrajectoryRow::HEADER
            ),
        )
        .unwrap();
        assert_eq!(read_rows::<TrajectoryRow>(&p).unwrap().len(), 1);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
