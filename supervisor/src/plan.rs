//! What a run does, resolved once (ripgrep's `LowArgs` → `HiArgs` is the model): the CLI
//! parses flags into values, [`SwarmPlan`] and the run options hold the result, and nothing
//! downstream re-checks a flag. Every value is validated here, before anything is created
//! or printed.

use std::path::PathBuf;

use firefleet_agent::fixture::Fixture;
use firefleet_common::Scenario;
use firefleet_world::faults::{Fault, FaultPlan};

/// Who flies one UAV.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum AgentProgram {
    /// A built-in law (`firefleet agent` with that controller).
    BuiltIn { law: String },
    /// An external program, started once per UAV through `/bin/sh -c 'exec COMMAND'`, that
    /// speaks `docs/protocol.md`.
    External { command: String, label: String },
}

impl AgentProgram {
    /// The label in `summary.json` `controllers`.
    pub fn label(&self) -> String {
        match self {
            AgentProgram::BuiltIn { law } => law.clone(),
            AgentProgram::External { label, .. } => label.clone(),
        }
    }
}

/// A swarm run, whichever transport flies it.
#[derive(Clone, Debug)]
pub struct SwarmPlan {
    pub scenario: Scenario,
    /// The firefleet executable children are started from (normally the running one).
    pub exe: PathBuf,
    /// Per-tick deadline for the agents' commands (ipc).
    pub tick_deadline_ms: u64,
    /// How long a planned rejoin may take (ipc) before it is reported as failed.
    pub rejoin_timeout_s: f64,
    /// Sim seconds per wall second; `None`: as fast as the lockstep allows.
    pub realtime_factor: Option<f64>,
    pub faults: FaultPlan,
    /// The plan expanded with the run's seed (validated against the swarm size).
    pub schedule: Vec<Fault>,
    /// Per agent id.
    pub programs: Vec<AgentProgram>,
    /// Test fixtures: agent id → misbehaviour (ipc only).
    pub fixtures: Vec<(usize, Fixture)>,
    /// (bench) The world broadcasts this many synthetic burning cells instead of its fire.
    pub synthetic_cells: Option<usize>,
    /// Checkpoint every this many sim seconds (and before each fault); `None`: never.
    pub checkpoint_every_s: Option<f64>,
    /// Continue the run directory's interrupted run from its checkpoint.
    pub resume: bool,
    /// How the run's processes wake each other (`Wake::SWARM`); from the
    /// scenario's `[ipc] wake` unless set after.
    pub wake: firefleet_common::wake::Wake,
    /// The key the run's other hosts know (`scenario.hosts`, `docs/hosts.md`); required
    /// when there are hosts.
    pub key_file: Option<PathBuf>,
    /// In-process: how many threads the agents' laws are computed on each tick (1: in turn,
    /// on the driver's thread). The result is the same whatever the count (each law reads
    /// only its own observation; the commands are taken in id order). `eval` gives each of
    /// its side-by-side runs its share of the cores.
    pub inproc_threads: usize,
}

/// The cores this machine offers (at most 8): what a single in-process run computes its
/// agents' laws on.
pub fn default_inproc_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get().min(8))
}

impl SwarmPlan {
    /// A plan for `scenario` with every agent flying `law`, no faults, default limits.
    pub fn new(scenario: Scenario, exe: PathBuf, law: &str) -> Self {
        let programs = vec![
            AgentProgram::BuiltIn {
                law: law.to_string()
            };
            scenario.agents
        ];
        let wake = scenario.ipc.wake;
        SwarmPlan {
            scenario,
            exe,
            tick_deadline_ms: DEFAULT_TICK_DEADLINE_MS,
            rejoin_timeout_s: DEFAULT_REJOIN_TIMEOUT_S,
            realtime_factor: None,
            faults: FaultPlan::default(),
            schedule: Vec::new(),
            programs,
            fixtures: Vec::new(),
            synthetic_cells: None,
            checkpoint_every_s: Some(DEFAULT_CHECKPOINT_EVERY_S),
            resume: false,
            wake,
            key_file: None,
            inproc_threads: default_inproc_threads(),
        }
    }

    /// How often a dead world may be restored from its checkpoint: by the fault plan's restart
    /// policy (never: the run ends with the world), at most `max_restarts` times.
    pub fn world_restarts(&self) -> u32 {
        match (self.faults.restart, self.checkpoint_every_s) {
            (firefleet_world::faults::RestartPolicy::Never, _) | (_, None) => 0,
            _ => self.faults.max_restarts,
        }
    }

    /// `controllers` of `summary.json`: label → number of agents.
    pub fn controllers(&self) -> std::collections::BTreeMap<String, usize> {
        let mut m = std::collections::BTreeMap::new();
        for p in &self.programs {
            *m.entry(p.label()).or_insert(0) += 1;
        }
        m
    }
}

pub const DEFAULT_TICK_DEADLINE_MS: u64 = 200;
/// Checkpoints every 5 sim seconds by default: a restored world redoes at most that much.
pub const DEFAULT_CHECKPOINT_EVERY_S: f64 = 5.0;
pub const DEFAULT_REJOIN_TIMEOUT_S: f64 = 30.0;

/// Bounds of the run's own flags (each keeps the run finite; the error says the range).
pub const MAX_TICK_DEADLINE_MS: u64 = 600_000;
pub const MIN_REALTIME_FACTOR: f64 = 1e-3;
pub const MAX_REALTIME_FACTOR: f64 = 1e6;

/// Checks a realtime factor: finite, within [`MIN_REALTIME_FACTOR`]..=[`MAX_REALTIME_FACTOR`].
pub fn check_realtime_factor(f: f64) -> Result<f64, String> {
    if f.is_finite() && (MIN_REALTIME_FACTOR..=MAX_REALTIME_FACTOR).contains(&f) {
        Ok(f)
    } else {
        Err(format!(
            "must be a number in [{MIN_REALTIME_FACTOR}, {MAX_REALTIME_FACTOR}] sim-seconds per wall-second, found {f}"
        ))
    }
}

/// Checks a checkpoint period: 0 is off (None), else [0.1, 86400] sim seconds.
pub fn check_checkpoint_every_s(s: f64) -> Result<Option<f64>, String> {
    match s {
        0.0 => Ok(None),
        s if s.is_finite() && (0.1..=86_400.0).contains(&s) => Ok(Some(s)),
        s => Err(format!(
            "must be 0 (off) or in [0.1, 86400] sim seconds, found {s}"
        )),
    }
}

/// Checks a rejoin timeout: [0.1, 3600] wall seconds.
pub fn check_rejoin_timeout_s(s: f64) -> Result<f64, String> {
    if s.is_finite() && (0.1..=3600.0).contains(&s) {
        Ok(s)
    } else {
        Err(format!("must be in [0.1, 3600] s, found {s}"))
    }
}

pub fn check_tick_deadline_ms(ms: u64) -> Result<u64, String> {
    if (1..=MAX_TICK_DEADLINE_MS).contains(&ms) {
        Ok(ms)
    } else {
        Err(format!("must be 1..={MAX_TICK_DEADLINE_MS} ms, found {ms}"))
    }
}

/// The built-in laws a scenario names exist (what `firefleet check` adds to the scenario's
/// own validation, which cannot see the agent crate's registry).
pub fn check_laws(sc: &Scenario) -> anyhow::Result<()> {
    firefleet_agent::controller::law(&sc.control.controller)
        .map_err(|e| anyhow::anyhow!("`control.controller`: {e}"))?;
    for (i, o) in sc.control.agents.iter().enumerate() {
        if let Some(l) = &o.controller {
            firefleet_agent::controller::law(l)
                .map_err(|e| anyhow::anyhow!("`control.agents[{i}].controller`: {e}"))?;
        }
    }
    Ok(())
}
