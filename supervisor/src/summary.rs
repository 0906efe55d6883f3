//! Putting `summary.json` together from what a run measured (the schema is
//! `firefleet_common::rundir::Summary`).

use firefleet_common::rundir::{
    FaultRecord, HostRecord, Processes, Summary, TickLatency, UnplannedExit, WorldOutcome,
};

use crate::plan::SwarmPlan;

/// What a run produced, whichever transport flew it.
pub struct RunRecord<'a> {
    pub plan: &'a SwarmPlan,
    pub transport: &'static str,
    pub outcome: &'a WorldOutcome,
    pub wall_time_s: f64,
    pub processes: Processes,
    pub faults: Vec<FaultRecord>,
    pub unplanned_exits: Vec<UnplannedExit>,
    pub hosts: Vec<HostRecord>,
    pub run_id: Option<String>,
    pub replay: String,
}

pub fn summary(r: RunRecord) -> Summary {
    let sc = &r.plan.scenario;
    let o = r.outcome;
    Summary {
        preset: sc.preset.clone(),
        task: sc.task.as_str().into(),
        agents: sc.agents,
        seed: sc.seed,
        transport: r.transport.into(),
        wake: (r.transport == "ipc").then(|| r.plan.wake.to_string()),
        ticks: o.ticks,
        dt_s: sc.dt_s,
        sim_time_s: o.sim_time_s,
        wall_time_s: r.wall_time_s,
        fire_out_time_s: o.fire_out_time_s,
        edge_reached_s: o.edge_reached_s,
        burning_cells_final: o.burning_cells_final,
        affected_cells: o.affected_cells,
        burnt_area_m2: o.burnt_area_m2,
        refills: o.refills,
        suppressant_used_cells: o.suppressant_used_cells,
        front_distance_mean_m: o.front_distance_mean_m,
        front_gap_ratio_max: o.front_gap_ratio_max,
        separation_min_m: o.separation_min_m,
        trajectory_sha256: o.trajectory_sha256.clone(),
        controllers: r.plan.controllers(),
        processes: r.processes,
        deadline_misses: o.deadline_misses,
        rejected_commands: o.rejected_commands,
        late_commands: o.late_commands,
        latency_us: o.latency_us.as_ref().map(TickLatency::from),
        tick_cost_us: o.tick_cost_us.clone(),
        completed: o.end.completed(),
        end_reason: o.end,
        run_id: r.run_id,
        faults: r.faults,
        unplanned_exits: r.unplanned_exits,
        hosts: r.hosts,
        comm: o.comm.clone(),
        refusals: o.refusals.clone(),
        safety: o.safety.clone(),
        lattice: o.lattice,
        replay: r.replay,
    }
}
