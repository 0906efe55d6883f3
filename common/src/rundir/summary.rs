//! `summary.json`: the contract a run leaves for its user and for scripts, written by the
//! run and read back by `firefleet plot`, `firefleet eval` and the tests.

use std::collections::BTreeMap;
use std::io;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::agent_to_world::Refusal;

/// Why a run ended.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EndReason {
    /// Suppress task: no cell burns any more.
    FireOut,
    /// The scenario's duration was flown.
    #[default]
    Duration,
    /// Ctrl-C, SIGTERM or SIGHUP (or the supervisor's stop).
    Interrupted,
    /// The world process died and could not be brought back.
    WorldDied,
    /// An agent's program ended while the run was starting (outside a fault plan): the run
    /// was stopped rather than flown with that UAV on the failsafe.
    AgentFailed,
}

impl EndReason {
    /// Its name in `summary.json` (`fire-out`, `duration`, …), from the one serde spelling.
    pub fn name(self) -> String {
        serde_json::to_value(self)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default()
    }

    /// The run reached its end (fire out or duration), rather than being cut short.
    pub fn completed(self) -> bool {
        matches!(self, EndReason::FireOut | EndReason::Duration)
    }
}

/// Percentiles of one link, µs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    pub count: u64,
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    #[serde(rename = "p99.9")]
    pub p999: f64,
    pub max: f64,
}

/// Every link of the control loop (ipc runs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LinkLatencies {
    /// World publish → last command of that tick in (the whole lockstep tick).
    pub tick: Percentiles,
    /// World publish → agent took the broadcast.
    pub world_to_agent: Percentiles,
    /// Agent took the broadcast → agent sent its command (its control computation).
    pub agent_compute: Percentiles,
    /// Agent sent → world received.
    pub agent_to_world: Percentiles,
    /// Inside the tick, in the world: from the tick's start until its broadcast is written
    /// (the header filled in the loan, the views, the cells), before any wake-up.
    #[serde(default)]
    pub world_publish: Percentiles,
    /// Inside the tick, in the world: the send and the notify of every agent (the fan-out;
    /// on few cores the agents it wakes run inside it).
    #[serde(default)]
    pub world_fanout: Percentiles,
    /// Between two ticks, in the world: from the last command of one tick to the start of
    /// the next (the world's step, its records, checkpoints, and the pacing sleep of
    /// `--realtime-factor`); ticks after a fault's act or a rejoin are left out. Tick plus
    /// this is the period a lockstep run goes at.
    #[serde(default)]
    pub between_ticks: Percentiles,
    /// Agents on other hosts (`docs/hosts.md`): the network's share of broadcast out →
    /// command back, which the three links above then leave out (empty without hosts).
    #[serde(default)]
    pub network: Percentiles,
}

impl LinkLatencies {
    /// The per-link percentile table written as `latency.txt`.
    pub fn table(&self) -> String {
        let mut s = String::from(
            "link             count       p50_us     p90_us     p99_us   p99.9_us     max_us\n",
        );
        for (name, p) in [
            ("tick", &self.tick),
            ("world_to_agent", &self.world_to_agent),
            ("agent_compute", &self.agent_compute),
            ("agent_to_world", &self.agent_to_world),
            ("world_publish", &self.world_publish),
            ("world_fanout", &self.world_fanout),
            ("between_ticks", &self.between_ticks),
            ("network", &self.network),
        ] {
            s += &format!(
                "{name:<14} {:>8} {:>10.0} {:>10.0} {:>10.0} {:>10.0} {:>10.0}\n",
                p.count, p.p50, p.p90, p.p99, p.p999, p.max
            );
        }
        s
    }
}

/// Tick latency percentiles in microseconds and every link in full (`tick_*` stay for the
/// scripts that read them).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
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

/// Process bookkeeping of a run (in-process: what the simulated processes did).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Processes {
    /// Every process started (the world counts as one; each restart as one more).
    pub spawned: u64,
    /// … that exited with status 0,
    pub exited_clean: u64,
    /// … with a non-zero status,
    #[serde(default)]
    pub exited_error: u64,
    /// … or by a signal. Once every child is reaped, these add up to `spawned`, with
    pub killed: u64,
    /// … the processes lost with their host (`docs/hosts.md`): never reaped, gone from the run.
    #[serde(default)]
    pub lost: u64,
    /// Agent processes started again (a restart policy), counted in `spawned` too.
    pub restarted: u64,
}

/// One injected fault and what was seen of it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FaultRecord {
    /// `kill`, `term` or `hang`.
    pub action: String,
    /// `agent:ID` (a random target is resolved) or `world`.
    pub target: String,
    pub pid: Option<i32>,
    /// Planned sim time.
    pub at_s: f64,
    /// Sim time and tick it landed (before that tick's broadcast).
    pub injected_sim_s: f64,
    pub injected_tick: u64,
    /// The target was not running (down or restarting) at that sim time: nothing was done.
    pub skipped: bool,
    pub detected: bool,
    /// Injection → the supervisor knew (reaped for kill/term, a missed deadline for hang), ms
    /// of wall time (ipc only).
    pub detect_ms: Option<f64>,
    /// The tick it was detected at (both transports).
    #[serde(default)]
    pub detect_tick: Option<u64>,
    /// How it was detected: `reaped` or `missed-deadline`.
    pub detected_by: Option<String>,
    pub restarted: bool,
    /// Tick at which the restarted (or resumed) agent flew again.
    pub rejoin_tick: Option<u64>,
    /// Restart (hang: SIGCONT) → the agent's first accepted command, ms of wall time (ipc
    /// only: in-process no wall time passes; `rejoin_tick` says when in both).
    pub rejoin_ms: Option<f64>,
    /// The agent did not answer at its planned rejoin tick within the rejoin timeout: from
    /// there on the run is not the planned experiment.
    pub rejoin_failed: bool,
}

/// An agent process that died without a planned fault (a crash, an exit of its own), and
/// how it came back.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UnplannedExit {
    pub id: usize,
    pub incarnation: u32,
    pub pid: Option<i32>,
    pub exit: crate::supervisor_to_world::ExitKind,
    /// The tick the supervisor reaped it at (as far as it knew the world's tick).
    pub tick: u64,
    /// The tick its next incarnation was started, if the restart policy brought it back.
    pub restart_tick: Option<u64>,
    /// The tick it flew again, and the wall time from its restart to then (ipc).
    pub rejoin_tick: Option<u64>,
    pub rejoin_ms: Option<f64>,
}

/// What the world measured over a run (the physics half of `summary.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WorldOutcome {
    pub ticks: u64,
    pub sim_time_s: f64,
    pub fire_out_time_s: Option<f64>,
    /// First sim time at which the fire touched the terrain edge (None: never).
    pub edge_reached_s: Option<f64>,
    pub burning_cells_final: usize,
    pub affected_cells: usize,
    pub front_distance_mean_m: Option<f64>,
    pub front_gap_ratio_max: Option<f64>,
    /// `None` only for a single UAV.
    pub separation_min_m: Option<f64>,
    pub trajectory_sha256: String,
    pub deadline_misses: u64,
    pub rejected_commands: u64,
    /// Commands that came too late for their tick (after the world moved on).
    pub late_commands: u64,
    pub end: EndReason,
    /// Per-link latencies (ipc runs only).
    pub latency_us: Option<LinkLatencies>,
    /// What checkpointing cost (none when the run took no checkpoint).
    #[serde(default)]
    pub checkpoints: Option<CheckpointCost>,
    /// Where the ticks' wall time went, by stage (`docs/latency.md` §6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tick_cost_us: Option<TickCost>,
    /// Tank refills at bases over the run.
    #[serde(default)]
    pub refills: u64,
    /// Cells put out over the run (one cell of suppressant each).
    #[serde(default)]
    pub suppressant_used_cells: u64,
    /// Area the fire reached (burning, burnt or put out), m².
    #[serde(default)]
    pub burnt_area_m2: f64,
    /// What the radio lost, delayed and cut (all zero with a perfect radio).
    #[serde(default)]
    pub comm: CommStats,
    /// Every refused message, per agent and reason.
    #[serde(default)]
    pub refusals: Refusals,
    /// Near misses (`[safety]`).
    #[serde(default)]
    pub safety: SafetyStats,
    /// The lattice benchmark's own measures (`fire.model = "lattice"` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lattice: Option<LatticeStats>,
}

/// Haksar & Schwager's measures of a lattice run (`docs/benchmarks.md` §3). Their adjusted
/// score is a measure of many runs: `eval` reports it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LatticeStats {
    /// Fire steps until nothing burned (or until the run ended), the ignition counted as
    /// step 1 as theirs did.
    pub steps: u64,
    /// Cells the fire never reached, of all cells, at the end.
    pub healthy_fraction: f64,
    pub healthy_cells: u64,
}

/// How close the UAVs came (`[safety] min_separation_m`): measured by the world every tick on
/// every pair of controlled points, alive or not.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SafetyStats {
    /// The near-miss distance this run counted with.
    pub min_separation_m: f64,
    /// Ticks (t = 0 included) on which some pair was closer.
    pub near_miss_ticks: u64,
    /// Distinct pairs that ever were.
    pub near_miss_pairs: u64,
    /// The closest approach over the run (None: one UAV), when (first) and who.
    pub closest_m: Option<f64>,
    pub closest_at_s: Option<f64>,
    pub closest_pair: Option<[usize; 2]>,
}

/// Refused messages of one agent for one reason.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RefusalCount {
    pub id: usize,
    pub reason: Refusal,
    pub count: u64,
    /// The tick the first came in (it is logged in `events.jsonl`, `agent-rejected`).
    pub first_tick: u64,
}

/// Every refused message of a run (`docs/protocol.md` §5): per agent and reason, and those
/// claiming an agent id the run does not have.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Refusals {
    /// All of them.
    pub total: u64,
    /// Per agent and reason, by agent id then reason.
    pub by_agent: Vec<RefusalCount>,
    /// Messages for an agent id the run does not have.
    pub unknown_id: u64,
}

/// Checkpoints a run took: how many, the size of the last, the mean time to write one.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CheckpointCost {
    pub written: u64,
    pub last_bytes: u64,
    pub mean_us: f64,
}

/// Mean wall time per tick by stage, over a run's ticks: what a tick costs and where it
/// goes (the stages of `world::cost::Stage`, in the order they run).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TickCost {
    pub ticks: u64,
    /// Sum over the stages, µs per tick (pacing's sleep not counted).
    pub total_us: f64,
    pub stages: Vec<StageCost>,
}

impl TickCost {
    /// The `k` costliest stages, as `name µs` (µs per tick), costliest first: what a table
    /// row says of where its ticks went.
    pub fn costliest(&self, k: usize) -> String {
        let mut st: Vec<&StageCost> = self.stages.iter().collect();
        st.sort_by(|a, b| b.mean_us.total_cmp(&a.mean_us));
        st.iter()
            .take(k)
            .map(|s| format!("{} {:.0}", s.stage, s.mean_us))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// One stage's part of [`TickCost`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageCost {
    pub stage: String,
    pub mean_us: f64,
    /// Of the total (0–1).
    pub share: f64,
}

/// Communication-fault counts (see the comm model); all zero with a perfect radio.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CommStats {
    pub dropped: u64,
    pub delayed: u64,
    pub partitioned_ticks: u64,
    pub age_mean_ticks: f64,
    pub age_max_ticks: u64,
}

/// One host of a run's agents (`docs/hosts.md`), and what its link did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HostRecord {
    pub name: String,
    pub endpoint: String,
    pub agents: Vec<usize>,
    /// Per relayed command: the network's share of broadcast out → command back, µs.
    pub round_trip_us: Percentiles,
    /// Frames sent to the host (broadcasts) and received from it (command batches).
    pub frames_down: u64,
    pub frames_up: u64,
    /// Frames that did not arrive, by the receiver's sequence numbers.
    pub lost_down: u64,
    pub lost_up: u64,
    /// Every time the host was lost, and when it came back.
    pub outages: Vec<HostOutage>,
}

/// A host lost: when, why, and when it served the run again.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HostOutage {
    pub tick: u64,
    pub sim_s: f64,
    pub why: String,
    pub back_tick: Option<u64>,
}

/// The whole of `summary.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub preset: Option<String>,
    pub task: String,
    pub agents: usize,
    pub seed: u64,
    /// `ipc` or `inproc`.
    pub transport: String,
    /// How the processes of an ipc run woke each other (`datagram`, the default, or
    /// `semaphore`; `docs/latency.md`); null in-process. Same trajectories either way.
    #[serde(default)]
    pub wake: Option<String>,
    pub ticks: u64,
    pub dt_s: f64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub fire_out_time_s: Option<f64>,
    pub edge_reached_s: Option<f64>,
    pub burning_cells_final: usize,
    pub affected_cells: usize,
    /// Area the fire reached (burning, burnt or put out), m².
    #[serde(default)]
    pub burnt_area_m2: f64,
    /// Tank refills at bases over the run (`vehicle.tank_cells`).
    #[serde(default)]
    pub refills: u64,
    /// Cells put out over the run, one cell of suppressant each.
    #[serde(default)]
    pub suppressant_used_cells: u64,
    pub front_distance_mean_m: Option<f64>,
    pub front_gap_ratio_max: Option<f64>,
    pub separation_min_m: Option<f64>,
    pub trajectory_sha256: String,
    /// Control law (or external program) label → number of agents flying it.
    pub controllers: BTreeMap<String, usize>,
    pub processes: Processes,
    pub deadline_misses: u64,
    pub rejected_commands: u64,
    pub late_commands: u64,
    pub latency_us: Option<TickLatency>,
    /// Where the ticks' wall time went, by stage: mean µs per tick (`docs/latency.md` §6).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tick_cost_us: Option<TickCost>,
    /// True when the run reached its end (duration or fire out).
    pub completed: bool,
    pub end_reason: EndReason,
    /// The iceoryx2 run id (ipc): its shared memory is `/dev/shm/ff_<run_id>_*` while it runs.
    pub run_id: Option<String>,
    /// Injected faults and what was seen of them.
    pub faults: Vec<FaultRecord>,
    /// Agent processes that died without a planned fault, and how they came back.
    #[serde(default)]
    pub unplanned_exits: Vec<UnplannedExit>,
    /// The other hosts that flew some of the agents (empty: every process on this one).
    #[serde(default)]
    pub hosts: Vec<HostRecord>,
    /// What the radio lost, delayed and cut, and the ages of the neighbour information the
    /// laws used.
    pub comm: CommStats,
    /// Every refused message, per agent and reason (`docs/protocol.md` §5).
    #[serde(default)]
    pub refusals: Refusals,
    /// Near misses and the closest approach (`[safety]`).
    #[serde(default)]
    pub safety: SafetyStats,
    /// The lattice benchmark's measures (`fire.model = "lattice"` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lattice: Option<LatticeStats>,
    /// The one command that replays this run (same scenario, seed, plan and transport).
    pub replay: String,
}

/// Largest `summary.json` read back (a run's is tens of kilobytes).
pub const MAX_SUMMARY_BYTES: u64 = 16 << 20;

impl Summary {
    pub fn write(&self, dir: &Path) -> io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(io::Error::other)?;
        super::create::write_replace(&dir.join(super::SUMMARY_JSON), (text + "\n").as_bytes())
    }

    pub fn read(dir: &Path) -> io::Result<Self> {
        let p = dir.join(super::SUMMARY_JSON);
        let text = crate::bounded::read_to_string(&p, MAX_SUMMARY_BYTES)
            .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", p.display())))?;
        serde_json::from_str(&text).map_err(|e| {
            io::Error::new(io::ErrorKind::InvalidData, format!("{}: {e}", p.display()))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_summary_reads_back_what_was_written() {
        let dir = std::env::temp_dir().join(format!("ff-summary-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut s = Summary {
            task: "suppress".into(),
            agents: 3,
            end_reason: EndReason::FireOut,
            completed: true,
            fire_out_time_s: Some(12.5),
            ..Summary::default()
        };
        s.controllers.insert("paper".into(), 3);
        s.write(&dir).unwrap();
        let text = std::fs::read_to_string(dir.join("summary.json")).unwrap();
        assert!(text.contains("\"end_reason\": \"fire-out\""), "{text}");
        assert_eq!(Summary::read(&dir).unwrap(), s);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
