//! The learning environment (`docs/learning.md`): the in-process run, stepped from outside.
//!
//! An episode is an in-process run ([`crate::inproc`]) whose agents answer with the commands
//! the caller gives instead of their laws: the same tick driver, slot table (tokens,
//! validation, the deadline policy), fault timeline and radio, so a policy trained here meets
//! the kills, hangs and comm faults of a fault plan exactly as its processes will, and the
//! same seed and commands give the trajectory hash of `firefleet run`. Each agent observes
//! what an agent process builds from the broadcast ([`crate::inproc::observe`]), encoded by
//! [`firefleet_agent::learn`]. No files are written; no clock is read.

use std::sync::Arc;

use firefleet_agent::FlightComputer;
use firefleet_agent::command::clamp_accel;
use firefleet_agent::controller::Senses;
use firefleet_agent::learn::{Encoding, OBS_LEN};
use firefleet_common::rundir::{EndReason, WorldOutcome};
use firefleet_common::scenario::Task;
use firefleet_common::{Control, Scenario, VehicleState};
use firefleet_world::faults::FaultPlan;
use firefleet_world::record;

use crate::inproc::{Inproc, observe};
use crate::plan::SwarmPlan;

/// Weights of the team reward, paid to every agent each tick (`docs/learning.md` §3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reward {
    /// Per cell newly affected (burning or burnt) this tick.
    pub per_affected_cell: f64,
    /// Per cell of suppressant used this tick.
    pub per_suppressant_cell: f64,
    /// Per sim second (a price on time).
    pub per_s: f64,
    /// Once, on the tick the fire goes out.
    pub fire_out: f64,
    /// Track task: per metre of mean distance to the front, per sim second.
    pub per_front_m_s: f64,
}

impl Default for Reward {
    fn default() -> Self {
        Reward {
            per_affected_cell: -0.01,
            per_suppressant_cell: -0.001,
            per_s: 0.0,
            fire_out: 10.0,
            per_front_m_s: -0.01,
        }
    }
}

/// What one step gives back.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepOut {
    /// The team reward of the tick just flown.
    pub reward: f64,
    /// The fire is out (suppress task): the episode is over.
    pub terminated: bool,
    /// The duration is flown (or the world is gone, a world fault not restored): the
    /// episode is over.
    pub truncated: bool,
}

/// Why an environment could not be made or stepped.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error("`{key}`: {message}")]
    Scenario { key: String, message: String },
    #[error("fault plan: {0}")]
    Plan(String),
    #[error("{0}")]
    Shape(String),
    #[error("the episode is over: reset it first")]
    Over,
    #[error(transparent)]
    Run(#[from] anyhow::Error),
}

/// One environment: a scenario, a fault plan, and the episode in flight.
pub struct Env {
    scenario: Scenario,
    faults: FaultPlan,
    reward: Reward,
    enc: Encoding,
    run: Option<Inproc<'static>>,
    /// How the episode ended; `None` while a tick is open for actions.
    end: Option<EndReason>,
    affected_before: usize,
    used_before: u64,
    commands: Vec<Control>,
    heard: Vec<VehicleState>,
    ages: Vec<u32>,
    senses: Vec<Senses>,
    /// A built-in law's flight computers, one per agent, asked for what they would command
    /// ([`Env::expert`]): a teacher for imitation, fresh each episode.
    expert: Option<(&'static firefleet_agent::LawInfo, Vec<FlightComputer>)>,
}

impl Env {
    /// An environment over `scenario` (checked; its files loaded) with `faults`; no episode
    /// until [`Env::reset`]. Every agent is flown by the caller, as `--agent-cmd` flies every
    /// agent by one program: the scenario's per-agent laws are dropped.
    pub fn new(mut scenario: Scenario, faults: FaultPlan, reward: Reward) -> Result<Env, EnvError> {
        scenario.control.agents.clear();
        scenario.control.controller = firefleet_agent::laws::DEFAULT_LAW.to_string();
        scenario
            .validate()
            .map_err(|(key, message)| EnvError::Scenario { key, message })?;
        if !scenario.hosts.is_empty() {
            return Err(EnvError::Scenario {
                key: "hosts".into(),
                message: "the learning environment runs in one process: no [[hosts]]".into(),
            });
        }
        for (what, w) in [
            ("per_affected_cell", reward.per_affected_cell),
            ("per_suppressant_cell", reward.per_suppressant_cell),
            ("per_s", reward.per_s),
            ("fire_out", reward.fire_out),
            ("per_front_m_s", reward.per_front_m_s),
        ] {
            if !w.is_finite() {
                return Err(EnvError::Scenario {
                    key: format!("reward.{what}"),
                    message: format!("must be a finite number, not {w}"),
                });
            }
        }
        faults
            .schedule(scenario.agents, scenario.seed, scenario.dt_s)
            .map_err(EnvError::Plan)?;
        Ok(Env {
            enc: Encoding::new(&scenario),
            scenario,
            faults,
            reward,
            run: None,
            end: Some(EndReason::Interrupted),
            affected_before: 0,
            used_before: 0,
            commands: Vec::new(),
            heard: Vec::new(),
            ages: Vec::new(),
            senses: Vec::new(),
            expert: None,
        })
    }

    /// Makes the built-in law `name` this environment's teacher: from the next reset on,
    /// [`Env::expert`] says what it would command.
    pub fn set_expert(&mut self, name: &str) -> Result<(), EnvError> {
        let info = firefleet_agent::law(name).map_err(|e| EnvError::Scenario {
            key: "expert".into(),
            message: e.to_string(),
        })?;
        self.expert = Some((info, Vec::new()));
        Ok(())
    }

    /// What the teacher law would command this tick, agent by agent (agents × 2, m/s², as
    /// its process would send them), from the observation each agent has. Call it once per
    /// tick, before the step: a law keeps state between ticks and sees only the ticks it
    /// is asked about.
    pub fn expert(&mut self, out: &mut [f32]) -> Result<(), EnvError> {
        let n = self.scenario.agents;
        sized("expert actions", out.len(), 2 * n, "agents × 2")?;
        let run = self.run.as_ref().ok_or(EnvError::Over)?;
        let Some((_, fcs)) = &mut self.expert else {
            return Err(EnvError::Scenario {
                key: "expert".into(),
                message: "no teacher law set (expert=\"sweep\")".into(),
            });
        };
        self.senses.resize_with(n, Senses::default);
        for (id, o) in out.chunks_exact_mut(2).enumerate() {
            let obs = observe(
                &self.scenario,
                &run.b.world,
                &run.b.radio,
                id,
                (&mut self.heard, &mut self.ages, &mut self.senses[id]),
            );
            let u = fcs[id].command(&obs);
            o[0] = u.ux_mps2 as f32;
            o[1] = u.uy_mps2 as f32;
        }
        Ok(())
    }

    pub fn agents(&self) -> usize {
        self.scenario.agents
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The largest |u| an agent may command (m/s²): the scenario's limit, else the world's
    /// absolute bound. Larger commands are scaled down to it, as the deployed policy's
    /// process does (`examples/python/policy_agent.py`), so both fly the same command.
    pub fn action_limit_mps2(&self) -> f64 {
        if self.scenario.vehicle.max_accel_mps2 > 0.0 {
            self.scenario.vehicle.max_accel_mps2
        } else {
            firefleet_world::sim::ABS_MAX_ACCEL_MPS2
        }
    }

    /// Starts an episode with `seed` (the run's seed: start positions, fire, fault plan);
    /// the first tick is open for actions.
    pub fn reset(&mut self, seed: u64) -> Result<(), EnvError> {
        let mut sc = self.scenario.clone();
        sc.seed = seed;
        let schedule = self
            .faults
            .schedule(sc.agents, seed, sc.dt_s)
            .map_err(EnvError::Plan)?;
        let mut plan = SwarmPlan::new(sc, "firefleet".into(), firefleet_agent::laws::DEFAULT_LAW);
        plan.faults = self.faults.clone();
        plan.schedule = schedule;
        let mut run = Inproc::begin(Arc::new(plan), None, Box::new(|_| {}), Box::new(|| false))?;
        run.c.quiet = true;
        if let Some((info, fcs)) = &mut self.expert {
            *fcs = (0..self.scenario.agents)
                .map(|_| FlightComputer::new(info, &self.scenario))
                .collect();
        }
        run.b.start_drive().map_err(anyhow::Error::from)?;
        self.affected_before = run.b.world.affected_cells();
        self.used_before = run.b.world.suppressant_used_cells();
        self.end = if run.b.open_tick(&mut run.c)? {
            None
        } else {
            Some(Self::finish(&mut run)?)
        };
        self.run = Some(run);
        Ok(())
    }

    /// The end of an episode's drive, and why: a world fault's end, or the run's own.
    fn finish(run: &mut Inproc<'static>) -> Result<EndReason, EnvError> {
        let (end, _) = run.b.end_drive(&mut run.c)?;
        Ok(match run.c.ended {
            Some(e) => e,
            None => end,
        })
    }

    /// Flies the open tick with `actions` (agents × 2: u_x, u_y in m/s², agent by agent),
    /// then opens the next. A command beyond [`Env::action_limit_mps2`] is scaled down to it;
    /// one that is not finite is rejected by the slot table and counted (the vehicle flies
    /// the failsafe that tick), as from a process.
    pub fn step(&mut self, actions: &[f32]) -> Result<StepOut, EnvError> {
        let n = self.scenario.agents;
        sized("actions", actions.len(), 2 * n, "agents × 2")?;
        if self.end.is_some() {
            return Err(EnvError::Over);
        }
        let limit = self.action_limit_mps2();
        self.commands.clear();
        self.commands.extend(actions.chunks_exact(2).map(|u| {
            clamp_accel(
                Control {
                    ux_mps2: u[0] as f64,
                    uy_mps2: u[1] as f64,
                },
                limit,
            )
        }));
        let run = self.run.as_mut().ok_or(EnvError::Over)?;
        use firefleet_world::driver::{AgentLink, ProcessControl};
        run.c.given = Some(std::mem::take(&mut self.commands));
        let closed = run
            .c
            .exchange(&run.b.world, &run.b.radio, &mut run.b.lockstep)?;
        // The commands' buffer is kept for the next tick.
        self.commands = run.c.given.take().unwrap_or_default();
        // A world fault that ends the run (a kill not restored) stops it before the step.
        let stopped = run.c.stop_requested();
        if !stopped {
            run.b.close_tick(&mut run.c, closed)?;
        }
        let w = &run.b.world;
        let dt = self.scenario.dt_s;
        let (affected, used) = (w.affected_cells(), w.suppressant_used_cells());
        let r = &self.reward;
        let mut reward = r.per_affected_cell * affected.saturating_sub(self.affected_before) as f64
            + r.per_suppressant_cell * used.saturating_sub(self.used_before) as f64
            + r.per_s * dt;
        if self.scenario.task == Task::Track
            && let Some(d) = w.last_record().front_distance_mean_m
        {
            reward += r.per_front_m_s * d * dt;
        }
        (self.affected_before, self.used_before) = (affected, used);
        if stopped || !run.b.open_tick(&mut run.c)? {
            self.end = Some(Self::finish(run)?);
        }
        let fire_out = self.end == Some(EndReason::FireOut);
        if fire_out {
            reward += r.fire_out;
        }
        Ok(StepOut {
            reward,
            terminated: fire_out,
            truncated: self.end.is_some() && !fire_out,
        })
    }

    /// Every agent's observation of the open tick (after the episode's end: of its last
    /// state), agent by agent, [`OBS_LEN`] values each, into `out` (agents × [`OBS_LEN`]).
    pub fn observe(&mut self, out: &mut [f32]) -> Result<(), EnvError> {
        let n = self.scenario.agents;
        sized("observations", out.len(), n * OBS_LEN, "agents × OBS_LEN")?;
        let run = self.run.as_ref().ok_or(EnvError::Over)?;
        self.senses.resize_with(n, Senses::default);
        for (id, o) in out.chunks_exact_mut(OBS_LEN).enumerate() {
            let obs = observe(
                &self.scenario,
                &run.b.world,
                &run.b.radio,
                id,
                (&mut self.heard, &mut self.ages, &mut self.senses[id]),
            );
            self.enc.encode(&obs, o);
        }
        Ok(())
    }

    /// Per agent: its vehicle is flown by its policy (false: killed, hung, or refused, so
    /// flown by the failsafe; its actions are not used).
    pub fn alive(&self) -> &[bool] {
        match &self.run {
            Some(r) => r.b.world.alive(),
            None => &[],
        }
    }

    /// The episode is over (or none began).
    pub fn is_over(&self) -> bool {
        self.end.is_some()
    }

    pub fn tick(&self) -> u64 {
        self.run.as_ref().map_or(0, |r| r.b.world.tick())
    }

    /// What `summary.json` would say of the episode so far (its `end` once it is over).
    pub fn outcome(&self) -> Option<WorldOutcome> {
        let r = self.run.as_ref()?;
        let mut o = record::outcome(
            &r.b.world,
            &r.b.lockstep,
            self.end.unwrap_or(EndReason::Interrupted),
        );
        o.comm = r.b.radio.stats();
        Some(o)
    }

    /// The trajectory hash of the episode so far: `summary.json`'s `trajectory_sha256`.
    pub fn trajectory_sha256(&self) -> Option<String> {
        self.run.as_ref().map(|r| r.b.world.trajectory_sha256())
    }
}

/// An array of `got` values where `want` (`shape`) belong is refused, naming both.
fn sized(what: &str, got: usize, want: usize, shape: &str) -> Result<(), EnvError> {
    if got == want {
        return Ok(());
    }
    Err(EnvError::Shape(format!(
        "{what}: {got} values, expected {want} ({shape})"
    )))
}

/// Several environments stepped together on `threads` threads: stacked arrays in and out,
/// no per-agent objects (the Python binding's `vector_env`).
pub struct VecEnv {
    pub envs: Vec<Env>,
    threads: usize,
}

impl VecEnv {
    pub fn new(envs: Vec<Env>, threads: usize) -> Result<VecEnv, EnvError> {
        if envs.is_empty() {
            return Err(EnvError::Shape(
                "a vector of environments needs at least one".into(),
            ));
        }
        let n = envs[0].agents();
        if envs.iter().any(|e| e.agents() != n) {
            return Err(EnvError::Shape(
                "every environment needs the same number of agents".into(),
            ));
        }
        Ok(VecEnv {
            envs,
            threads: threads.max(1),
        })
    }

    pub fn agents(&self) -> usize {
        self.envs[0].agents()
    }

    /// Runs `f` on every environment with its index, on the vector's threads.
    fn each<T: Send>(
        &mut self,
        f: impl Fn(usize, &mut Env) -> Result<T, EnvError> + Sync,
    ) -> Result<Vec<T>, EnvError> {
        let per = self.envs.len().div_ceil(self.threads);
        let total = self.envs.len();
        let f = &f;
        std::thread::scope(|s| {
            let hs: Vec<_> = self
                .envs
                .chunks_mut(per)
                .enumerate()
                .map(|(c, chunk)| {
                    s.spawn(move || {
                        chunk
                            .iter_mut()
                            .enumerate()
                            .map(|(i, e)| f(c * per + i, e))
                            .collect::<Result<Vec<T>, EnvError>>()
                    })
                })
                .collect();
            let mut out = Vec::with_capacity(total);
            for h in hs {
                out.extend(h.join().expect("an environment thread panicked")?);
            }
            Ok(out)
        })
    }

    /// Resets environment i with `seeds[i]`.
    pub fn reset(&mut self, seeds: &[u64]) -> Result<(), EnvError> {
        if seeds.len() != self.envs.len() {
            return Err(EnvError::Shape(format!(
                "{} seeds for {} environments",
                seeds.len(),
                self.envs.len()
            )));
        }
        self.each(|i, e| e.reset(seeds[i])).map(|_| ())
    }

    /// Steps every environment whose episode is not over with its slice of `actions`
    /// (envs × agents × 2); an environment whose episode is over stays so (reward 0) until
    /// it is reset.
    pub fn step(&mut self, actions: &[f32]) -> Result<Vec<StepOut>, EnvError> {
        let per_env = 2 * self.agents();
        sized(
            "actions",
            actions.len(),
            per_env * self.envs.len(),
            "envs × agents × 2",
        )?;
        self.each(|i, e| {
            if e.is_over() {
                return Ok(StepOut {
                    reward: 0.0,
                    terminated: e.end == Some(EndReason::FireOut),
                    truncated: e.end != Some(EndReason::FireOut),
                });
            }
            e.step(&actions[i * per_env..(i + 1) * per_env])
        })
    }

    /// Every environment's observations (envs × agents × [`OBS_LEN`]) into `out`.
    pub fn observe(&mut self, out: &mut [f32]) -> Result<(), EnvError> {
        let per_env = self.agents() * OBS_LEN;
        sized(
            "observations",
            out.len(),
            per_env * self.envs.len(),
            "envs × agents × OBS_LEN",
        )?;
        let per = self.envs.len().div_ceil(self.threads);
        std::thread::scope(|s| {
            let hs: Vec<_> = self
                .envs
                .chunks_mut(per)
                .zip(out.chunks_mut(per * per_env))
                .map(|(envs, out)| {
                    s.spawn(move || {
                        envs.iter_mut()
                            .zip(out.chunks_exact_mut(per_env))
                            .try_for_each(|(e, o)| e.observe(o))
                    })
                })
                .collect();
            hs.into_iter()
                .try_for_each(|h| h.join().expect("an environment thread panicked"))
        })
    }
}
