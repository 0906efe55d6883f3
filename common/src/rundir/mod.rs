//! The run directory: its file names, the typed rows of its tables, its summary, and how one
//! is created. Whoever writes a file and whoever reads it back (the world, the supervisor,
//! `firefleet plot`, the tests) use these types, so the schema exists once.
//!
//! A run directory is also *untrusted input* when `firefleet plot DIR` reads it: every reader
//! here bounds what it allocates (ids, grid sizes, line counts) and confines file names to the
//! directory, and says which file and line is wrong.
//!
//! | file | what |
//! | --- | --- |
//! | [`SUMMARY_JSON`] | [`Summary`]: the run's outcome, the contract scripts read |
//! | [`SCENARIO_TOML`] | the resolved scenario, runnable with `--scenario` |
//! | [`TICKS_CSV`] | one [`TickRow`] per tick (and t = 0) |
//! | [`TRAJECTORIES_CSV`] | one [`TrajectoryRow`] per UAV per tick |
//! | [`EVENTS_JSONL`] | process and fault events, one typed [`events::EventLine`] a line |
//! | [`LATENCY_TXT`] | per-link latency percentiles |
//! | [`STATUS_JSON`] | a running run's live state, for `firefleet top` |
//! | [`SNAPSHOT_DIR`]`/` | fire snapshots and their index ([`SnapshotRow`]) |

mod asc;
mod create;
pub mod events;
pub mod rows;
mod status;
mod summary;

pub use asc::{AscError, AscGrid, NODATA, read_asc, write_asc};
pub use create::{
    MARKER, RunDirError, check_out_dir, create_new_file, create_run_dir, utc_stamp, write_new_file,
    write_replace,
};
pub use rows::{
    EvalRow, ReadError, Row, SnapshotRow, TickRow, TrajectoryRow, plain_field, read_rows,
};
pub use status::{AgentRow, RunStatus};
pub use summary::{
    CheckpointCost, CommStats, EndReason, FaultRecord, HostOutage, HostRecord, LatticeStats,
    LinkLatencies, Percentiles, Processes, RefusalCount, Refusals, SafetyStats, StageCost, Summary,
    TickCost, TickLatency, UnplannedExit, WorldOutcome,
};

pub const SUMMARY_JSON: &str = "summary.json";
pub const SCENARIO_TOML: &str = "scenario.toml";
pub const TICKS_CSV: &str = "ticks.csv";
pub const TRAJECTORIES_CSV: &str = "trajectories.csv";
pub const EVENTS_JSONL: &str = "events.jsonl";
pub const LATENCY_TXT: &str = "latency.txt";
/// A running ipc run's live state ([`RunStatus`]), for `firefleet top`.
pub const STATUS_JSON: &str = "status.json";
/// Sub-directory of the run directory that holds the fire snapshots.
pub const SNAPSHOT_DIR: &str = "snapshots";
/// One [`SnapshotRow`] per snapshot, in [`SNAPSHOT_DIR`].
pub const SNAPSHOT_INDEX_CSV: &str = "index.csv";

/// An eval directory (`firefleet eval --out DIR`): one [`EvalRow`] per run…
pub const EVAL_RESULTS_CSV: &str = "results.csv";
/// …the statistics per scenario and controller…
pub const EVAL_SUMMARY_JSON: &str = "summary.json";
/// …a short table, the picture, and each run's own directory under [`EVAL_RUNS_DIR`].
pub const EVAL_REPORT_MD: &str = "report.md";
pub const EVAL_PNG: &str = "eval.png";
/// With several fault plans: each scenario × controller's medians across the plans.
pub const EVAL_FAULTS_PNG: &str = "eval-faults.png";
pub const EVAL_RUNS_DIR: &str = "runs";

/// Name of the cell grid taken at sim time `t_s` (`fire_t00060.0.asc`): zero-padded, so the
/// names sort by time.
pub fn asc_name(t_s: f64) -> String {
    format!("fire_t{t_s:07.1}.asc")
}

/// Name of the perimeter taken at sim time `t_s` (`front_t00060.0.geojson`).
pub fn geojson_name(t_s: f64) -> String {
    format!("front_t{t_s:07.1}.geojson")
}

/// A file name read from a run directory's own files (the snapshot index) is used only if it
/// is a plain name inside the directory: no separator, no `..`, not absolute, not empty.
pub fn confined_name(name: &str) -> Option<&str> {
    let plain = !name.is_empty()
        && name != "."
        && name != ".."
        && !name.contains('/')
        && !name.contains('\\')
        && !name.contains('\0');
    plain.then_some(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_plain_names_are_confined() {
        assert_eq!(
            confined_name("fire_t00001.0.asc"),
            Some("fire_t00001.0.asc")
        );
        for bad in ["", ".", "..", "../x", "/etc/passwd", "a/b", "a\\b"] {
            assert_eq!(confined_name(bad), None, "{bad}");
        }
    }

    #[test]
    fn snapshot_names_sort_by_time() {
        assert_eq!(asc_name(60.0), "fire_t00060.0.asc");
        assert!(geojson_name(9.5) < geojson_name(10.0));
    }
}
