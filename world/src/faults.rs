//! Fault plans and the fault timeline: what happens to which process at which tick
//! (`firefleet run --faults PLAN.toml`; the format is in `docs/faults.md`).
//!
//! ```toml
//! restart = "on-failure"      # never | on-failure | always
//! restart_delay_s = 1.0       # sim seconds from an agent's death to its restart
//! max_restarts = 5            # per agent, within restart_window_s (OTP's intensity/period)
//! restart_window_s = 60.0     # sim seconds
//!
//! [[fault]]
//! at_s = 20.0                 # sim time
//! action = "kill"             # kill = SIGKILL, term = SIGTERM, hang = SIGSTOP … SIGCONT
//! target = "agent:3"          # agent:ID, agent:random (drawn from the run's seed), world
//! duration_s = 10.0           # hang only: sim seconds until SIGCONT
//! count = 1                   # how many times …
//! every_s = 5.0               # … and how far apart (sim seconds)
//! ```
//!
//! **Everything is in sim time**, so a plan with a seed is a reproducible experiment: the plan
//! is expanded once into a schedule of ticks (random targets drawn from the seed), and the
//! [`FaultTimeline`] — owned by whoever owns time, the world — decides at each tick, from the
//! schedule and the restart policy alone, which process actions are due, which faults are
//! skipped (their target is down or restarting at that tick) and when a dead agent comes back.
//! The world then holds the lockstep at those ticks until the supervisor has acted (and, for a
//! restart, until the new process has answered), so wall time never decides anything.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use firefleet_common::limits::MAX_TICKS;
use firefleet_common::rng::SplitMix64;
use firefleet_common::supervisor_to_world::ExitKind;
use firefleet_common::world_to_supervisor::ProcessAction;

/// Purpose tag of the fault-target random stream.
pub const RNG_FAULT_TARGETS: u64 = 2;
/// Purpose tag of the communication faults' random targets (their own stream: adding a comm
/// fault never changes which agent a process fault picks).
pub const RNG_COMM_TARGETS: u64 = 3;
/// Longest `delay` a plan may ask for, ticks.
pub const MAX_DELAY_TICKS: u32 = 600;
/// Upper bound on scheduled faults (after `count` expansion).
pub const MAX_FAULTS: usize = 10_000;
/// Upper bound on `[[fault]]` tables in a plan.
pub const MAX_FAULT_SPECS: usize = 256;
/// Largest plan file read.
pub const MAX_PLAN_BYTES: u64 = 64 * 1024;
/// Longest sim time any plan value may name (the longest run there can be).
pub const MAX_PLAN_S: f64 = MAX_TICKS as f64;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// A dead agent stays dead.
    #[default]
    Never,
    /// Restart an agent that died abnormally (signal, non-zero exit).
    OnFailure,
    /// Restart an agent whenever it exits before the run ends.
    Always,
}

impl RestartPolicy {
    pub fn wants_restart(self, exit: ExitKind) -> bool {
        match self {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => !exit.is_clean(),
            RestartPolicy::Always => true,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Action {
    Kill,
    Term,
    Hang,
    /// Radio: each message to (or from) the target is lost with `probability`.
    Drop,
    /// Radio: the target hears everything `ticks` ticks late.
    Delay,
    /// Radio: `targets` hear none of the others and the others none of them.
    Partition,
}

impl Action {
    pub fn as_str(&self) -> &'static str {
        match self {
            Action::Kill => "kill",
            Action::Term => "term",
            Action::Hang => "hang",
            Action::Drop => "drop",
            Action::Delay => "delay",
            Action::Partition => "partition",
        }
    }

    /// A communication fault (applied by the radio model), not a process fault.
    pub fn is_comm(&self) -> bool {
        matches!(self, Action::Drop | Action::Delay | Action::Partition)
    }
}

/// Which way a drop loses messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Link {
    /// What the UAV hears (the others' states): the default.
    #[default]
    Down,
    /// Its command to the world: the failsafe flies it that tick.
    Up,
}

#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    pub at_s: f64,
    pub action: Action,
    /// Every action but `partition`; `drop` and `delay` also take `"all"`.
    #[serde(default)]
    pub target: String,
    /// `partition` only: the agents cut off from the others.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub targets: Option<Vec<String>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub duration_s: Option<f64>,
    /// `drop`: the chance each message is lost, in [0, 1].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probability: Option<f64>,
    /// `drop`: `"down"` (what the target hears; the default) or `"up"` (its commands).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link: Option<Link>,
    /// `delay`: how many ticks late the target hears.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ticks: Option<u32>,
    #[serde(default = "one")]
    pub count: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub every_s: Option<f64>,
}

fn one() -> u32 {
    1
}

/// A fault plan as written (validated).
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct FaultPlan {
    #[serde(default)]
    pub restart: RestartPolicy,
    #[serde(default = "default_delay_s")]
    pub restart_delay_s: f64,
    /// Refused with a pointer to `restart_delay_s`: restart delays are sim time now.
    #[serde(default, skip_serializing)]
    pub restart_delay_ms: Option<f64>,
    #[serde(default = "default_max")]
    pub max_restarts: u32,
    #[serde(default = "default_window")]
    pub restart_window_s: f64,
    #[serde(default, rename = "fault")]
    pub faults: Vec<FaultSpec>,
}

fn default_delay_s() -> f64 {
    1.0
}
fn default_max() -> u32 {
    5
}
fn default_window() -> f64 {
    60.0
}

impl Default for FaultPlan {
    fn default() -> Self {
        FaultPlan {
            restart: RestartPolicy::Never,
            restart_delay_s: default_delay_s(),
            restart_delay_ms: None,
            max_restarts: default_max(),
            restart_window_s: default_window(),
            faults: Vec::new(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{path}: `{key}`: {message}")]
    Invalid {
        path: PathBuf,
        key: String,
        message: String,
    },
}

/// Who a scheduled action hits.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Target {
    Agent(usize),
    World,
}

impl std::fmt::Display for Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Target::Agent(id) => write!(f, "agent:{id}"),
            Target::World => write!(f, "world"),
        }
    }
}

/// One fault of the expanded schedule.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Fault {
    /// Planned sim time, and the tick it lands before.
    pub at_s: f64,
    pub tick: u64,
    pub action: Action,
    pub target: Target,
    /// Hang only: the tick before which SIGCONT follows.
    pub resume_tick: Option<u64>,
}

impl FaultPlan {
    pub fn from_file(path: &Path) -> Result<Self, PlanError> {
        let io = |source| PlanError::Io {
            path: path.to_owned(),
            source,
        };
        let len = std::fs::metadata(path).map_err(io)?.len();
        if len > MAX_PLAN_BYTES {
            return Err(PlanError::Invalid {
                path: path.to_owned(),
                key: "(file)".into(),
                message: format!("{len} bytes; a fault plan may be at most {MAX_PLAN_BYTES}"),
            });
        }
        let text = std::fs::read_to_string(path).map_err(io)?;
        Self::from_toml(&text, path)
    }

    pub fn from_toml(text: &str, path: &Path) -> Result<Self, PlanError> {
        let plan: FaultPlan =
            firefleet_common::scenario::parse_toml(text).map_err(|message| PlanError::Parse {
                path: path.to_owned(),
                message,
            })?;
        plan.validate()
            .map_err(|(key, message)| PlanError::Invalid {
                path: path.to_owned(),
                key,
                message,
            })?;
        Ok(plan)
    }

    fn validate(&self) -> Result<(), (String, String)> {
        let in_range = |key: &str, v: f64, lo_open: bool, lo: f64, hi: f64| {
            let ok = v.is_finite() && (if lo_open { v > lo } else { v >= lo }) && v <= hi;
            if ok {
                Ok(())
            } else {
                let open = if lo_open { "(" } else { "[" };
                Err((
                    key.to_string(),
                    format!("must be in {open}{lo}, {hi}] sim seconds, found {v}"),
                ))
            }
        };
        if self.restart_delay_ms.is_some() {
            return Err((
                "restart_delay_ms".into(),
                "restart delays are sim time now, so that a fault run replays: write \
                 `restart_delay_s` (e.g. restart_delay_s = 0.1)"
                    .into(),
            ));
        }
        in_range(
            "restart_window_s",
            self.restart_window_s,
            true,
            0.0,
            MAX_PLAN_S,
        )?;
        in_range("restart_delay_s", self.restart_delay_s, false, 0.0, 3600.0)?;
        if self.max_restarts > 10_000 {
            return Err((
                "max_restarts".into(),
                format!("must be at most 10000, found {}", self.max_restarts),
            ));
        }
        if self.faults.len() > MAX_FAULT_SPECS {
            return Err((
                "fault".into(),
                format!(
                    "{} [[fault]] tables; at most {MAX_FAULT_SPECS} (use count and every_s)",
                    self.faults.len()
                ),
            ));
        }
        let mut total = 0usize;
        for (i, f) in self.faults.iter().enumerate() {
            let key = |k: &str| format!("fault[{i}].{k}");
            in_range(&key("at_s"), f.at_s, false, 0.0, MAX_PLAN_S)?;
            let only = |field: &str, present: bool, who: &str| -> Result<(), (String, String)> {
                if present {
                    return Err((key(field), format!("only {who} takes `{field}`")));
                }
                Ok(())
            };
            only(
                "probability",
                f.probability.is_some() && f.action != Action::Drop,
                "a drop",
            )?;
            only(
                "link",
                f.link.is_some() && f.action != Action::Drop,
                "a drop",
            )?;
            only(
                "ticks",
                f.ticks.is_some() && f.action != Action::Delay,
                "a delay",
            )?;
            only(
                "targets",
                f.targets.is_some() && f.action != Action::Partition,
                "a partition",
            )?;
            if f.action.is_comm() {
                let d = f.duration_s.ok_or_else(|| {
                    (
                        key("duration_s"),
                        format!("a {} needs duration_s (sim seconds)", f.action.as_str()),
                    )
                })?;
                in_range(&key("duration_s"), d, true, 0.0, MAX_PLAN_S)?;
                match f.action {
                    Action::Drop => {
                        let p = f.probability.ok_or_else(|| {
                            (
                                key("probability"),
                                "a drop needs probability, in [0, 1]".into(),
                            )
                        })?;
                        if !(0.0..=1.0).contains(&p) {
                            return Err((
                                key("probability"),
                                format!("must be in [0, 1], found {p}"),
                            ));
                        }
                    }
                    Action::Delay => {
                        let t = f.ticks.ok_or_else(|| {
                            (
                                key("ticks"),
                                format!("a delay needs ticks, 1..={MAX_DELAY_TICKS}"),
                            )
                        })?;
                        if !(1..=MAX_DELAY_TICKS).contains(&t) {
                            return Err((
                                key("ticks"),
                                format!("must be 1..={MAX_DELAY_TICKS}, found {t}"),
                            ));
                        }
                    }
                    _ => {}
                }
                if f.action == Action::Partition {
                    if !f.target.is_empty() {
                        return Err((key("target"), "a partition names its `targets`".into()));
                    }
                    let ts = f.targets.as_deref().unwrap_or_default();
                    if ts.is_empty() {
                        return Err((
                            key("targets"),
                            "a partition needs targets = [\"agent:ID\", ...]".into(),
                        ));
                    }
                    for t in ts {
                        match parse_target(t).map_err(|m| (key("targets"), m))? {
                            ParsedTarget::Agent(_) => {}
                            _ => {
                                return Err((
                                    key("targets"),
                                    format!("a partition names agents (\"agent:ID\"), found {t:?}"),
                                ));
                            }
                        }
                    }
                } else {
                    match parse_target(&f.target).map_err(|m| (key("target"), m))? {
                        ParsedTarget::World => {
                            return Err((key("target"), "the world has no radio".into()));
                        }
                        ParsedTarget::All | ParsedTarget::Agent(_) | ParsedTarget::Random => {}
                    }
                }
            } else if matches!(
                parse_target(&f.target).map_err(|m| (key("target"), m))?,
                ParsedTarget::All
            ) {
                return Err((key("target"), "\"all\" is for drop and delay".into()));
            }
            match (f.action, f.duration_s) {
                (Action::Hang, None) => {
                    return Err((
                        key("duration_s"),
                        "a hang needs duration_s (sim seconds)".into(),
                    ));
                }
                (Action::Hang, Some(d)) => in_range(&key("duration_s"), d, true, 0.0, MAX_PLAN_S)?,
                (Action::Kill | Action::Term, Some(_)) => {
                    return Err((key("duration_s"), "a kill or a term has no duration".into()));
                }
                _ => {}
            }
            if f.count == 0 {
                return Err((key("count"), "must be >= 1".into()));
            }
            match f.every_s {
                None if f.count > 1 => {
                    return Err((key("every_s"), "count > 1 needs every_s".into()));
                }
                Some(e) => in_range(&key("every_s"), e, true, 0.0, MAX_PLAN_S)?,
                _ => {}
            }
            if f.target == "world" && f.action == Action::Hang {
                return Err((
                    key("action"),
                    "the world cannot be hung (it owns time); kill or term it".into(),
                ));
            }
            total += f.count as usize;
            if total > MAX_FAULTS {
                return Err((
                    key("count"),
                    format!("more than {MAX_FAULTS} faults in all"),
                ));
            }
        }
        Ok(())
    }

    /// Expands counts and random targets into a schedule sorted by tick (stable: faults at
    /// one tick keep the plan's order); checks agent ids against the swarm size.
    pub fn schedule(&self, agents: usize, seed: u64, dt_s: f64) -> Result<Vec<Fault>, String> {
        let mut rng = SplitMix64::new(seed).fork(RNG_FAULT_TARGETS);
        let tick_of = |t_s: f64| (t_s / dt_s).round() as u64;
        let mut out = Vec::new();
        self.comm_windows(agents, seed, dt_s)?;
        for (i, f) in self.faults.iter().enumerate() {
            if f.action.is_comm() {
                continue;
            }
            for k in 0..f.count {
                let at_s = f.at_s + f.every_s.unwrap_or(0.0) * k as f64;
                let target = match parse_target(&f.target)? {
                    ParsedTarget::Agent(id) if id >= agents => {
                        return Err(format!(
                            "fault[{i}].target: agent {id} does not exist ({agents} agents: 0..{})",
                            agents - 1
                        ));
                    }
                    ParsedTarget::Agent(id) => Target::Agent(id),
                    ParsedTarget::Random => Target::Agent(rng.below(agents as u64) as usize),
                    ParsedTarget::World => Target::World,
                    ParsedTarget::All => unreachable!("validated: all is for comm faults"),
                };
                out.push(Fault {
                    at_s,
                    tick: tick_of(at_s),
                    action: f.action,
                    target,
                    resume_tick: f
                        .duration_s
                        .map(|d| tick_of(at_s + d).max(tick_of(at_s) + 1)),
                });
            }
        }
        out.sort_by_key(|f| f.tick);
        Ok(out)
    }

    /// The communication faults, expanded like the process faults into windows of ticks
    /// (random targets from their own stream of the seed), checked against the swarm size.
    /// The plan has a drop, delay or partition: the radio is not perfect.
    pub fn has_comm(&self) -> bool {
        self.faults.iter().any(|f| f.action.is_comm())
    }

    pub fn comm_windows(
        &self,
        agents: usize,
        seed: u64,
        dt_s: f64,
    ) -> Result<Vec<CommWindow>, String> {
        let mut rng = SplitMix64::new(seed).fork(RNG_COMM_TARGETS);
        let tick_of = |t_s: f64| (t_s / dt_s).round() as u64;
        let agent = |i: usize, t: &str, rng: &mut SplitMix64| -> Result<Option<usize>, String> {
            match parse_target(t)? {
                ParsedTarget::Agent(id) if id >= agents => Err(format!(
                    "fault[{i}]: agent {id} does not exist ({agents} agents: 0..{})",
                    agents - 1
                )),
                ParsedTarget::Agent(id) => Ok(Some(id)),
                ParsedTarget::Random => Ok(Some(rng.below(agents as u64) as usize)),
                ParsedTarget::All => Ok(None),
                ParsedTarget::World => Err(format!("fault[{i}]: the world has no radio")),
            }
        };
        let mut out = Vec::new();
        for (i, f) in self
            .faults
            .iter()
            .enumerate()
            .filter(|(_, f)| f.action.is_comm())
        {
            for k in 0..f.count {
                let at_s = f.at_s + f.every_s.unwrap_or(0.0) * k as f64;
                let start_tick = tick_of(at_s);
                let end_tick = tick_of(at_s + f.duration_s.unwrap_or(0.0)).max(start_tick + 1);
                let kind = match f.action {
                    Action::Drop => CommKind::Drop {
                        probability: f.probability.unwrap_or(0.0),
                        link: f.link.unwrap_or_default(),
                        who: agent(i, &f.target, &mut rng)?,
                    },
                    Action::Delay => CommKind::Delay {
                        ticks: f.ticks.unwrap_or(1),
                        who: agent(i, &f.target, &mut rng)?,
                    },
                    Action::Partition => {
                        let mut members = Vec::new();
                        for t in f.targets.as_deref().unwrap_or_default() {
                            if let Some(id) = agent(i, t, &mut rng)?
                                && !members.contains(&id)
                            {
                                members.push(id);
                            }
                        }
                        members.sort_unstable();
                        CommKind::Partition { members }
                    }
                    _ => unreachable!("comm actions only"),
                };
                out.push(CommWindow {
                    spec: i,
                    start_tick,
                    end_tick,
                    kind,
                });
            }
        }
        out.sort_by_key(|w| w.start_tick);
        Ok(out)
    }

    /// The restart rules in ticks.
    pub fn restart_rules(&self, dt_s: f64) -> RestartRules {
        RestartRules {
            policy: self.restart,
            // A restart lands at the earliest on the tick after the death.
            delay_ticks: ((self.restart_delay_s / dt_s).round() as u64).max(1),
            max_restarts: self.max_restarts,
            window_ticks: ((self.restart_window_s / dt_s).round() as u64).max(1),
        }
    }
}

/// A communication fault over its ticks `[start_tick, end_tick)`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CommWindow {
    /// Which `[[fault]]` table it came from.
    pub spec: usize,
    pub start_tick: u64,
    pub end_tick: u64,
    pub kind: CommKind,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum CommKind {
    /// `who` None: every agent.
    Drop {
        probability: f64,
        link: Link,
        who: Option<usize>,
    },
    Delay {
        ticks: u32,
        who: Option<usize>,
    },
    Partition {
        members: Vec<usize>,
    },
}

impl CommKind {
    pub fn action(&self) -> &'static str {
        match self {
            CommKind::Drop { .. } => "drop",
            CommKind::Delay { .. } => "delay",
            CommKind::Partition { .. } => "partition",
        }
    }

    /// Its targets as the event log names them.
    pub fn targets(&self) -> Vec<String> {
        match self {
            CommKind::Drop { who, .. } | CommKind::Delay { who, .. } => match who {
                Some(id) => vec![format!("agent:{id}")],
                None => vec!["all".into()],
            },
            CommKind::Partition { members } => {
                members.iter().map(|id| format!("agent:{id}")).collect()
            }
        }
    }
}

enum ParsedTarget {
    Agent(usize),
    Random,
    World,
    All,
}

fn parse_target(s: &str) -> Result<ParsedTarget, String> {
    match s {
        "world" => Ok(ParsedTarget::World),
        "all" => Ok(ParsedTarget::All),
        "agent:random" => Ok(ParsedTarget::Random),
        _ => s
            .strip_prefix("agent:")
            .and_then(|id| id.parse().ok())
            .map(ParsedTarget::Agent)
            .ok_or_else(|| {
                format!(
                    "must be \"agent:ID\", \"agent:random\", \"world\" or (drop, delay) \"all\", found {s:?}"
                )
            }),
    }
}

/// The restart policy in ticks (OTP's intensity/period: at most `max_restarts` restarts of
/// one agent within any `window_ticks`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RestartRules {
    pub policy: RestartPolicy,
    pub delay_ticks: u64,
    pub max_restarts: u32,
    pub window_ticks: u64,
}

/// What the timeline decides at a tick, in the order it is to be done.
#[derive(Clone, Debug, PartialEq)]
pub enum Step {
    /// A process action for the supervisor (or the simulated process table).
    Act(ProcessAction),
    /// Fault `fault` (index into the schedule) hits the world process.
    WorldFault { fault: usize, action: Action },
    /// Fault `fault` found agent `id` not running: nothing done.
    Skip { fault: usize, id: usize },
}

/// What the timeline says after an agent's death.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AfterExit {
    /// It comes back as `incarnation` before `tick`.
    RestartAt { tick: u64, incarnation: u32 },
    /// The policy does not restart this kind of exit.
    StaysDown,
    /// It died more often than the policy allows.
    RestartLimit,
}

/// What the timeline says an agent's process is doing.
pub use firefleet_common::world_to_supervisor::AgentLifeState;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
enum Life {
    Up,
    /// SIGSTOPped by fault `fault` until `until` (SIGCONT before that tick).
    Hung {
        until: u64,
        fault: usize,
    },
    /// Dead (or being killed); `restart_at` once the policy decided.
    Down {
        restart_at: Option<u64>,
    },
}

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
struct AgentLife {
    life: Life,
    incarnation: u32,
    /// Ticks of this agent's recent restarts (within the window).
    restarts: VecDeque<u64>,
}

/// The fault timeline of a run, in ticks. Deterministic: fed the same schedule, rules and
/// exits at the same ticks, it decides the same steps. Checkpointed whole.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct FaultTimeline {
    schedule: Vec<Fault>,
    next: usize,
    rules: RestartRules,
    agents: Vec<AgentLife>,
}

impl FaultTimeline {
    pub fn new(schedule: Vec<Fault>, rules: RestartRules, agents: usize) -> Self {
        FaultTimeline {
            schedule,
            next: 0,
            rules,
            agents: vec![
                AgentLife {
                    life: Life::Up,
                    incarnation: 0,
                    restarts: VecDeque::new(),
                };
                agents
            ],
        }
    }

    pub fn schedule(&self) -> &[Fault] {
        &self.schedule
    }

    pub fn rules(&self) -> RestartRules {
        self.rules
    }

    /// Per agent: its incarnation, and whether the timeline has it up, hung or down (what a
    /// restored world tells the supervisor to bring the processes back to).
    pub fn lives(&self) -> Vec<(u32, AgentLifeState)> {
        self.agents
            .iter()
            .map(|a| {
                let s = match a.life {
                    Life::Up => AgentLifeState::Up,
                    Life::Hung { .. } => AgentLifeState::Hung,
                    Life::Down { .. } => AgentLifeState::Down,
                };
                (a.incarnation, s)
            })
            .collect()
    }

    /// The steps due before tick `tick`: hangs that end, restarts, then the faults planned
    /// for this tick. Call once per tick, in tick order.
    pub fn due(&mut self, tick: u64) -> Vec<Step> {
        let mut steps = Vec::new();
        for (id, a) in self.agents.iter_mut().enumerate() {
            match a.life {
                Life::Hung { until, fault } if until <= tick => {
                    a.life = Life::Up;
                    steps.push(Step::Act(ProcessAction::Cont { id, fault }));
                }
                Life::Down {
                    restart_at: Some(at),
                } if at <= tick => {
                    a.incarnation += 1;
                    a.life = Life::Up;
                    steps.push(Step::Act(ProcessAction::Restart {
                        id,
                        incarnation: a.incarnation,
                    }));
                }
                _ => {}
            }
        }
        while self.next < self.schedule.len() && self.schedule[self.next].tick <= tick {
            let fault = self.next;
            let f = self.schedule[fault].clone();
            self.next += 1;
            let id = match f.target {
                Target::World => {
                    steps.push(Step::WorldFault {
                        fault,
                        action: f.action,
                    });
                    continue;
                }
                Target::Agent(id) => id,
            };
            let a = &mut self.agents[id];
            let step = match (a.life, f.action) {
                (Life::Down { .. }, _) | (Life::Hung { .. }, Action::Hang) => {
                    Step::Skip { fault, id }
                }
                (_, Action::Kill) => {
                    a.life = Life::Down { restart_at: None };
                    Step::Act(ProcessAction::Kill { id, fault })
                }
                (_, Action::Term) => {
                    a.life = Life::Down { restart_at: None };
                    Step::Act(ProcessAction::Term { id, fault })
                }
                (Life::Up, Action::Hang) => {
                    a.life = Life::Hung {
                        until: f.resume_tick.unwrap_or(tick + 1),
                        fault,
                    };
                    Step::Act(ProcessAction::Stop { id, fault })
                }
                (_, Action::Drop | Action::Delay | Action::Partition) => {
                    unreachable!("the schedule holds process faults only; comm faults are windows")
                }
            };
            steps.push(step);
        }
        steps
    }

    /// Agent `id`'s process `incarnation` exited (`exit`) while the world was at `tick`
    /// (planned: the tick of the kill; unplanned: whenever it was reaped).
    pub fn on_exit(&mut self, id: usize, incarnation: u32, exit: ExitKind, tick: u64) -> AfterExit {
        let rules = self.rules;
        let Some(a) = self.agents.get_mut(id) else {
            return AfterExit::StaysDown;
        };
        if incarnation != a.incarnation {
            return AfterExit::StaysDown; // an older process: already accounted for
        }
        a.life = Life::Down { restart_at: None };
        if !rules.policy.wants_restart(exit) {
            return AfterExit::StaysDown;
        }
        let at = tick + rules.delay_ticks;
        while a
            .restarts
            .front()
            .is_some_and(|t| at.saturating_sub(*t) >= rules.window_ticks)
        {
            a.restarts.pop_front();
        }
        if a.restarts.len() as u32 >= rules.max_restarts {
            return AfterExit::RestartLimit;
        }
        a.restarts.push_back(at);
        a.life = Life::Down {
            restart_at: Some(at),
        };
        AfterExit::RestartAt {
            tick: at,
            incarnation: a.incarnation + 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(text: &str) -> Result<FaultPlan, PlanError> {
        FaultPlan::from_toml(text, Path::new("plan.toml"))
    }

    fn timeline(text: &str, agents: usize) -> FaultTimeline {
        let p = plan(text).unwrap();
        FaultTimeline::new(
            p.schedule(agents, 4, 0.1).unwrap(),
            p.restart_rules(0.1),
            agents,
        )
    }

    #[test]
    fn radio_faults_expand_into_windows_and_leave_the_process_schedule_alone() {
        let p = plan(
            "[[fault]]\nat_s = 5.0\naction = \"drop\"\ntarget = \"agent:random\"\nprobability = 0.3\nduration_s = 2.0\ncount = 3\nevery_s = 10.0\n\
             [[fault]]\nat_s = 1.0\naction = \"partition\"\ntargets = [\"agent:4\", \"agent:1\"]\nduration_s = 0.5\n\
             [[fault]]\nat_s = 2.0\naction = \"kill\"\ntarget = \"agent:0\"\n",
        )
        .unwrap();
        assert!(p.has_comm());
        let w = p.comm_windows(6, 4, 0.1).unwrap();
        assert_eq!(w, p.comm_windows(6, 4, 0.1).unwrap(), "seeded targets");
        assert_eq!(w.len(), 4, "three drops and a partition");
        let drops: Vec<_> = w.iter().filter(|x| x.spec == 0).collect();
        assert_eq!(
            drops
                .iter()
                .map(|x| (x.start_tick, x.end_tick))
                .collect::<Vec<_>>(),
            vec![(50, 70), (150, 170), (250, 270)]
        );
        for d in &drops {
            let CommKind::Drop { who, link, .. } = d.kind else {
                panic!("{d:?}")
            };
            assert!(who.is_some_and(|id| id < 6) && link == Link::Down);
        }
        let part = w.iter().find(|x| x.spec == 1).unwrap();
        assert_eq!(
            part.kind,
            CommKind::Partition {
                members: vec![1, 4]
            },
            "sorted"
        );
        assert_eq!((part.start_tick, part.end_tick), (10, 15));
        // The process schedule holds the kill only.
        assert_eq!(p.schedule(6, 4, 0.1).unwrap().len(), 1);
        // A partition of an agent the swarm does not have is refused with its table.
        let e = p.comm_windows(3, 4, 0.1).unwrap_err();
        assert!(e.contains("fault[1]") && e.contains("agent 4"), "{e}");
    }

    #[test]
    fn the_issue_plan_expands_with_a_seeded_random_target() {
        let p = plan(
            "restart = \"on-failure\"\n[[fault]]\nat_s = 20.0\naction = \"kill\"\ntarget = \"agent:3\"\n\
             [[fault]]\nat_s = 40.0\naction = \"kill\"\ntarget = \"agent:random\"\n\
             [[fault]]\nat_s = 60.0\naction = \"hang\"\ntarget = \"agent:5\"\nduration_s = 10.0\n",
        )
        .unwrap();
        assert_eq!(p.restart, RestartPolicy::OnFailure);
        let a = p.schedule(10, 4, 0.1).unwrap();
        assert_eq!(
            a,
            p.schedule(10, 4, 0.1).unwrap(),
            "same seed, same random target"
        );
        assert_eq!(a.len(), 3);
        assert_eq!(
            a.iter().map(|f| f.tick).collect::<Vec<_>>(),
            vec![200, 400, 600]
        );
        assert_eq!(a[2].resume_tick, Some(700));
    }

    #[test]
    fn a_kill_then_a_restart_after_the_delay_in_ticks() {
        let mut t = timeline(
            "restart = \"on-failure\"\nrestart_delay_s = 0.5\n[[fault]]\nat_s = 1.0\naction = \"kill\"\ntarget = \"agent:1\"\n",
            3,
        );
        assert!(t.due(9).is_empty());
        assert_eq!(
            t.due(10),
            vec![Step::Act(ProcessAction::Kill { id: 1, fault: 0 })]
        );
        assert_eq!(
            t.on_exit(1, 0, ExitKind::Signal(9), 10),
            AfterExit::RestartAt {
                tick: 15,
                incarnation: 1
            }
        );
        for k in 11..15 {
            assert!(t.due(k).is_empty(), "tick {k}");
        }
        assert_eq!(
            t.due(15),
            vec![Step::Act(ProcessAction::Restart {
                id: 1,
                incarnation: 1
            })]
        );
    }

    #[test]
    fn a_fault_on_a_restarting_agent_is_skipped_by_sim_time_alone() {
        // Kills of agent 0 every 0.3 s with a 0.5 s restart delay: every other one finds it
        // down. Which ones is a matter of ticks, never of wall time.
        let mut t = timeline(
            "restart = \"on-failure\"\nrestart_delay_s = 0.5\n[[fault]]\nat_s = 1.0\naction = \"kill\"\ntarget = \"agent:0\"\ncount = 4\nevery_s = 0.3\n",
            2,
        );
        let mut log = Vec::new();
        for k in 0..40 {
            for s in t.due(k) {
                if let Step::Act(ProcessAction::Kill { id, .. }) = s {
                    t.on_exit(id, t.agents[id].incarnation, ExitKind::Signal(9), k);
                }
                log.push((k, s));
            }
        }
        let kinds: Vec<String> = log
            .iter()
            .map(|(k, s)| match s {
                Step::Act(ProcessAction::Kill { .. }) => format!("{k}:kill"),
                Step::Act(ProcessAction::Restart { .. }) => format!("{k}:restart"),
                Step::Skip { .. } => format!("{k}:skip"),
                other => format!("{k}:{other:?}"),
            })
            .collect();
        assert_eq!(
            kinds,
            [
                "10:kill",
                "13:skip",
                "15:restart",
                "16:kill",
                "19:skip",
                "21:restart"
            ]
        );
    }

    #[test]
    fn a_hang_stops_then_continues_and_a_second_hang_meanwhile_is_skipped() {
        let mut t = timeline(
            "[[fault]]\nat_s = 1.0\naction = \"hang\"\ntarget = \"agent:0\"\nduration_s = 0.5\n\
             [[fault]]\nat_s = 1.2\naction = \"hang\"\ntarget = \"agent:0\"\nduration_s = 9.0\n",
            1,
        );
        assert_eq!(
            t.due(10),
            vec![Step::Act(ProcessAction::Stop { id: 0, fault: 0 })]
        );
        assert_eq!(t.due(12), vec![Step::Skip { fault: 1, id: 0 }]);
        assert_eq!(
            t.due(15),
            vec![Step::Act(ProcessAction::Cont { id: 0, fault: 0 })]
        );
    }

    #[test]
    fn the_intensity_limit_counts_restarts_in_sim_time() {
        let mut t = FaultTimeline::new(
            vec![],
            RestartRules {
                policy: RestartPolicy::Always,
                delay_ticks: 1,
                max_restarts: 2,
                window_ticks: 100,
            },
            1,
        );
        assert!(matches!(
            t.on_exit(0, 0, ExitKind::Code(3), 0),
            AfterExit::RestartAt { .. }
        ));
        t.due(1);
        assert!(matches!(
            t.on_exit(0, 1, ExitKind::Code(3), 5),
            AfterExit::RestartAt { .. }
        ));
        t.due(6);
        assert_eq!(
            t.on_exit(0, 2, ExitKind::Code(3), 9),
            AfterExit::RestartLimit
        );
        // Outside the window it would have come back.
        let mut t2 = FaultTimeline::new(vec![], t.rules, 1);
        t2.on_exit(0, 0, ExitKind::Code(3), 0);
        t2.due(1);
        t2.on_exit(0, 1, ExitKind::Code(3), 5);
        t2.due(6);
        assert!(matches!(
            t2.on_exit(0, 2, ExitKind::Code(3), 500),
            AfterExit::RestartAt { .. }
        ));
    }

    #[test]
    fn on_failure_leaves_a_clean_exit_down_and_stale_exits_change_nothing() {
        let mut t = timeline("restart = \"on-failure\"\n", 1);
        assert_eq!(t.on_exit(0, 0, ExitKind::Code(0), 3), AfterExit::StaysDown);
        assert_eq!(
            t.on_exit(0, 7, ExitKind::Signal(9), 3),
            AfterExit::StaysDown
        );
    }

    #[test]
    fn bad_plans_are_refused_with_file_and_key() {
        for (text, needle) in [
            (
                "[[fault]]\nat_s = 1.0\naction = \"explode\"\ntarget = \"agent:1\"\n",
                "line 3",
            ),
            (
                "[[fault]]\nat_s = 1.0\naction = \"kill\"\ntarget = \"agent:x\"\n",
                "fault[0].target",
            ),
            (
                "[[fault]]\nat_s = 1.0\naction = \"hang\"\ntarget = \"agent:1\"\n",
                "fault[0].duration_s",
            ),
            (
                "[[fault]]\nat_s = -1.0\naction = \"kill\"\ntarget = \"agent:1\"\n",
                "fault[0].at_s",
            ),
            (
                "[[fault]]\nat_s = 1.0\naction = \"kill\"\ntarget = \"agent:1\"\ncount = 3\n",
                "fault[0].every_s",
            ),
            ("restart = \"sometimes\"\n", "line 1"),
            ("restart_window_s = 1e20\n", "restart_window_s"),
            ("restart_delay_ms = 50\n", "restart_delay_s"),
            (
                "[[fault]]\nat_s = 1.0\naction = \"kill\"\ntarget = \"agent:1\"\nextra = 1\n",
                "extra",
            ),
        ] {
            let err = plan(text).unwrap_err().to_string();
            assert!(
                err.contains("plan.toml") && err.contains(needle),
                "{text}: {err}"
            );
        }
        let p = plan("[[fault]]\nat_s = 1.0\naction = \"kill\"\ntarget = \"agent:12\"\n").unwrap();
        assert!(p.schedule(10, 1, 0.1).unwrap_err().contains("agent 12"));
    }
}
