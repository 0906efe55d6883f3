//! `summary.json`: the contract a run leaves for its user and for scripts.

use std::io;
use std::path::Path;

use serde::Serialize;

use firefleet_common::Scenario;
use firefleet_world::latency::LinkLatencies;
use firefleet_world::record::WorldOutcome;

/// Process bookkeeping of a run (all zero for the in-process transport but `spawned`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Processes {
    pub spawned: u64,
    pub exited_clean: u64,
    pub killed: u64,
    pub restarted: u64,
}

/// Tick latency percentiles in microseconds (world publish → last command of that tick in),
/// and every link of the loop in full (`tick_*` stay for the scripts that read them): tick,
/// world_to_agent (published → agent took it), agent_compute (took it → sent its command),
/// agent_to_world (sent → world received), each count/p50/p90/p99/p99.9/max.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TickLatency {
    pub tick_p50: f64,
    pub tick_p99: f64,
    pub tick_max: f64,
    #[serde(flatten)]
    pub links: LinkLatencies,
}

impl From<&LinkLatencies> for TickLatency {
    fn from(l: &LinkLatencies) -> Self {
        TickLatency {
            tick_p50: l.tick.p50,
            tick_p99: l.tick.p99,
            tick_max: l.tick.max,
            links: *l,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub preset: Option<String>,
    pub task: &'static str,
    pub agents: usize,
    pub seed: u64,
    pub transport: &'static str,
    pub ticks: u64,
    pub dt_s: f64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub fire_out_time_s: Option<f64>,
    pub burning_cells_final: usize,
    pub affected_cells: usize,
    pub front_distance_mean_m: Option<f64>,
    pub front_gap_ratio_max: Option<f64>,
    pub separation_min_m: Option<f64>,
    pub trajectory_sha256: String,
    pub processes: Processes,
    pub deadline_misses: u64,
    pub rejected_commands: u64,
    pub latency_us: Option<TickLatency>,
    /// True when the run reached its end (duration or fire out).
    pub completed: bool,
    /// Why the run ended: "fire-out", "duration", "interrupted", "world-died", …
    pub end_reason: String,
    /// The iceoryx2 run id (ipc): its shared memory is `/dev/shm/ff_<run_id>_*` while it runs.
    pub run_id: Option<String>,
    /// Injected faults and what was seen of them (ipc runs with `--faults`).
    pub faults: Vec<crate::ipc_run::FaultRecord>,
}

impl Summary {
    pub fn new(sc: &Scenario, transport: &'static str, w: &WorldOutcome, wall_time_s: f64) -> Self {
        let end_reason = if !w.completed {
            "interrupted"
        } else if w.fire_out_time_s.is_some() {
            "fire-out"
        } else {
            "duration"
        };
        Summary {
            preset: sc.preset.clone(),
            task: sc.task.as_str(),
            agents: sc.agents,
            seed: sc.seed,
            transport,
            ticks: w.ticks,
            dt_s: sc.dt_s,
            sim_time_s: w.sim_time_s,
            wall_time_s,
            fire_out_time_s: w.fire_out_time_s,
            burning_cells_final: w.burning_cells_final,
            affected_cells: w.affected_cells,
            front_distance_mean_m: w.front_distance_mean_m,
            front_gap_ratio_max: w.front_gap_ratio_max,
            separation_min_m: w.separation_min_m,
            trajectory_sha256: w.trajectory_sha256.clone(),
            processes: Processes::default(),
            deadline_misses: w.deadline_misses,
            rejected_commands: w.rejected_commands,
            latency_us: None,
            completed: w.completed,
            end_reason: end_reason.into(),
            run_id: None,
            faults: Vec::new(),
        }
    }

    pub fn write(&self, dir: &Path) -> io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(io::Error::other)?;
        std::fs::write(dir.join("summary.json"), text + "\n")
    }
}
