//! Fault plans: what to do to which process when (`firefleet run --faults PLAN.toml`).
//!
//! ```toml
//! restart = "on-failure"      # never | on-failure | always
//! restart_delay_ms = 100      # wait before a restart (systemd's RestartSec)
//! max_restarts = 5            # per agent, within restart_window_s (OTP's intensity/period)
//! restart_window_s = 60.0     # wall-clock seconds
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
//! The plan is expanded once, up front, into a schedule of signal actions at sim times, so a
//! seed always draws the same random targets; the world pauses at those times until the
//! supervisor has acted, so a fault always lands before the same tick.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use firefleet_common::rng::SplitMix64;

/// Purpose tag of the fault-target random stream.
pub const RNG_FAULT_TARGETS: u64 = 2;
/// Upper bound on scheduled faults (after `count` expansion).
pub const MAX_FAULTS: usize = 100_000;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Default)]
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

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Action {
    Kill,
    Term,
    Hang,
}

impl Action {
    pub fn as_str(&self) -> &'static str {
        match self {
            Action::Kill => "kill",
            Action::Term => "term",
            Action::Hang => "hang",
        }
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    pub at_s: f64,
    pub action: Action,
    pub target: String,
    pub duration_s: Option<f64>,
    #[serde(default = "one")]
    pub count: u32,
    pub every_s: Option<f64>,
}

fn one() -> u32 {
    1
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultPlan {
    #[serde(default)]
    pub restart: RestartPolicy,
    #[serde(default = "default_delay")]
    pub restart_delay_ms: u64,
    #[serde(default = "default_max")]
    pub max_restarts: u32,
    #[serde(default = "default_window")]
    pub restart_window_s: f64,
    #[serde(default, rename = "fault")]
    pub faults: Vec<FaultSpec>,
}

fn default_delay() -> u64 {
    100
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
            restart_delay_ms: default_delay(),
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
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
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
#[derive(Clone, Debug, PartialEq)]
pub struct Fault {
    pub at_s: f64,
    pub action: Action,
    pub target: Target,
    /// Hang only: when SIGCONT follows.
    pub resume_at_s: Option<f64>,
}

impl FaultPlan {
    pub fn from_file(path: &Path) -> Result<Self, PlanError> {
        let text = std::fs::read_to_string(path).map_err(|source| PlanError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    pub fn from_toml(text: &str, path: &Path) -> Result<Self, PlanError> {
        let plan: FaultPlan = toml::from_str(text).map_err(|e| PlanError::Parse {
            path: path.to_owned(),
            message: firefleet_common::scenario::one_line(&e.to_string()),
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
        if !(self.restart_window_s.is_finite() && self.restart_window_s > 0.0) {
            return Err((
                "restart_window_s".into(),
                format!("must be > 0 s, found {}", self.restart_window_s),
            ));
        }
        if self.restart_delay_ms > 600_000 {
            return Err((
                "restart_delay_ms".into(),
                format!("must be at most 600000 ms, found {}", self.restart_delay_ms),
            ));
        }
        let mut total = 0usize;
        for (i, f) in self.faults.iter().enumerate() {
            let key = |k: &str| format!("fault[{i}].{k}");
            if !(f.at_s.is_finite() && f.at_s >= 0.0) {
                return Err((
                    key("at_s"),
                    format!("must be a finite sim time >= 0 s, found {}", f.at_s),
                ));
            }
            parse_target(&f.target).map_err(|m| (key("target"), m))?;
            match (f.action, f.duration_s) {
                (Action::Hang, None) => {
                    return Err((
                        key("duration_s"),
                        "a hang needs duration_s (sim seconds)".into(),
                    ));
                }
                (Action::Hang, Some(d)) if !(d.is_finite() && d > 0.0) => {
                    return Err((key("duration_s"), format!("must be > 0 s, found {d}")));
                }
                (Action::Kill | Action::Term, Some(_)) => {
                    return Err((key("duration_s"), "only a hang has a duration".into()));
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
                Some(e) if !(e.is_finite() && e > 0.0) => {
                    return Err((key("every_s"), format!("must be > 0 s, found {e}")));
                }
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

    /// Expands counts and random targets into a schedule sorted by time; checks agent ids
    /// against the swarm size.
    pub fn schedule(&self, agents: usize, seed: u64) -> Result<Vec<Fault>, String> {
        let mut rng = SplitMix64::new(seed).fork(RNG_FAULT_TARGETS);
        let mut out = Vec::new();
        for (i, f) in self.faults.iter().enumerate() {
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
                };
                out.push(Fault {
                    at_s,
                    action: f.action,
                    target,
                    resume_at_s: f.duration_s.map(|d| at_s + d),
                });
            }
        }
        out.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        Ok(out)
    }
}

enum ParsedTarget {
    Agent(usize),
    Random,
    World,
}

fn parse_target(s: &str) -> Result<ParsedTarget, String> {
    match s {
        "world" => Ok(ParsedTarget::World),
        "agent:random" => Ok(ParsedTarget::Random),
        _ => s
            .strip_prefix("agent:")
            .and_then(|id| id.parse().ok())
            .map(ParsedTarget::Agent)
            .ok_or_else(|| {
                format!("must be \"agent:ID\", \"agent:random\" or \"world\", found {s:?}")
            }),
    }
}

/// The sim times the world must pause at so the supervisor can act (faults and hang ends).
pub fn pause_times(schedule: &[Fault]) -> Vec<f64> {
    let mut t: Vec<f64> = schedule
        .iter()
        .flat_map(|f| std::iter::once(f.at_s).chain(f.resume_at_s))
        .collect();
    t.sort_by(f64::total_cmp);
    t.dedup();
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(text: &str) -> Result<FaultPlan, PlanError> {
        FaultPlan::from_toml(text, Path::new("plan.toml"))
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
        let a = p.schedule(10, 4).unwrap();
        let b = p.schedule(10, 4).unwrap();
        assert_eq!(a, b, "same seed, same random target");
        assert_eq!(a.len(), 3);
        assert_eq!(a[2].resume_at_s, Some(70.0));
        assert_eq!(pause_times(&a), vec![20.0, 40.0, 60.0, 70.0]);
    }

    #[test]
    fn repeated_faults_are_spread_by_every_s() {
        let p = plan("[[fault]]\nat_s = 5.0\naction = \"kill\"\ntarget = \"agent:random\"\ncount = 4\nevery_s = 2.5\n").unwrap();
        let s = p.schedule(3, 1).unwrap();
        let t: Vec<f64> = s.iter().map(|f| f.at_s).collect();
        assert_eq!(t, vec![5.0, 7.5, 10.0, 12.5]);
        assert!(
            s.iter()
                .all(|f| matches!(f.target, Target::Agent(i) if i < 3))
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
        assert!(p.schedule(10, 1).unwrap_err().contains("agent 12"));
    }
}
