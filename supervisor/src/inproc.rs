//! The whole swarm in one process: the same tick driver, slot table and fault timeline as
//! the world process, with the laws called directly and the process table simulated.
//!
//! Each agent's command is computed from exactly the observation the world broadcasts, and
//! goes through the same slot table (tokens, validation, deadline policy), so this run is
//! the reference the multi-process run matches bit for bit — with a fault plan too: a killed
//! agent's vehicle is flown by the failsafe from the same tick, a hung one misses the same
//! tick, a restarted one rejoins at the same tick, with a fresh flight computer (its law's
//! initial state), as a restarted process would.

use std::path::Path;

use firefleet_agent::FlightComputer;
use firefleet_agent::controller::{Observation, Senses, Tank, heard_into, law};
use firefleet_common::agent_to_world::{AgentMessageKind, AgentToWorld};
use firefleet_common::rundir::{EndReason, FaultRecord, Processes, WorldOutcome};
use firefleet_common::supervisor_to_world::ExitKind;
use firefleet_common::world_to_supervisor::AgentLifeState;
use firefleet_common::world_to_supervisor::{ProcessAction, WorldEvent};
use firefleet_common::{Control, PROTOCOL_VERSION, VehicleState};
use firefleet_world::checkpoint;
use firefleet_world::driver::{
    self, Checkpointing, Closed, Controllers, DriveOptions, Exit, Start,
};
use firefleet_world::faults::FaultTimeline;
use firefleet_world::lockstep::{Deadlines, Heard, Lockstep, Probe, ProcState, Verdict};
use firefleet_world::radio::Radio;
use firefleet_world::record::{self, Recorder};
use firefleet_world::sim::World;

use crate::events::EventLog;
use crate::machine::FaultLedger;
use crate::plan::{AgentProgram, SwarmPlan};

/// A simulated agent process.
enum Proc {
    Running(FlightComputer),
    Stopped(FlightComputer),
    Dead,
}

/// What an in-process run measured.
#[derive(Clone, Debug, Default)]
pub struct InprocResult {
    pub outcome: WorldOutcome,
    pub processes: Processes,
    pub faults: Vec<FaultRecord>,
}

struct InprocControllers<'a> {
    plan: &'a SwarmPlan,
    procs: Vec<Proc>,
    exits: Vec<Exit>,
    ledger: FaultLedger,
    processes: Processes,
    stop: &'a dyn Fn() -> bool,
    progress: &'a mut dyn FnMut(u64),
    ages: Vec<u32>,
    /// One receiver's heard states (an imperfect radio).
    heard: Vec<VehicleState>,
    sim_s: f64,
    /// Ticks count as nanoseconds of the simulated clock: every answer is instant, and a
    /// stopped process never answers, so the deadline policy decides on the process state.
    now_ns: u64,
    /// `events.jsonl`: the world's events as the ipc supervisor logs them.
    events: EventLog,
    /// Per agent: the sensing filter's buffers.
    senses: Vec<Senses>,
}

/// The simulated process table's probe: a stopped agent is not running.
struct SimProbe<'a>(&'a [Proc]);

impl Probe for SimProbe<'_> {
    fn state(&self, pid: u32) -> ProcState {
        match self.0.get(pid as usize) {
            Some(Proc::Running(_)) => ProcState::Runnable,
            _ => ProcState::NotRunning,
        }
    }
}

fn flight(plan: &SwarmPlan, id: usize) -> FlightComputer {
    let name = match &plan.programs[id] {
        AgentProgram::BuiltIn { law } => law.as_str(),
        // Refused when the plan was resolved: external programs need processes.
        AgentProgram::External { .. } => unreachable!("external agents run over ipc only"),
    };
    FlightComputer::new(law(name).expect("law checked by the plan"), &plan.scenario)
}

/// The token of a simulated process: its id and incarnation, so a stale one never matches.
fn token(id: usize, incarnation: u32) -> u64 {
    ((incarnation as u64) << 32) | id as u64 | 1 << 63
}

impl InprocControllers<'_> {
    fn hello(&mut self, lockstep: &mut Lockstep, id: usize, incarnation: u32) {
        // The simulated pid is the id: the probe looks the process up by it.
        lockstep.spawned(id, incarnation, id as u32, token(id, incarnation), true);
        let h = lockstep.heard(&AgentToWorld {
            agent_id: id as u32,
            incarnation,
            protocol_version: PROTOCOL_VERSION,
            kind: AgentMessageKind::Hello.code(),
            token: token(id, incarnation),
            ..AgentToWorld::default()
        });
        debug_assert_eq!(h, Heard::Hello { id });
    }

    fn die(&mut self, lockstep: &mut Lockstep, id: usize, exit: ExitKind) {
        self.procs[id] = Proc::Dead;
        let incarnation = lockstep.incarnation(id);
        lockstep.exited(id, incarnation);
        match exit {
            ExitKind::Code(0) => self.processes.exited_clean += 1,
            ExitKind::Signal(_) => self.processes.killed += 1,
            ExitKind::Code(_) => {}
        }
        self.exits.push(Exit {
            id,
            incarnation,
            exit,
        });
    }
}

impl Controllers for InprocControllers<'_> {
    type Error = anyhow::Error;

    fn act(
        &mut self,
        _tick: u64,
        sim_time_s: f64,
        actions: &[ProcessAction],
        lockstep: &mut Lockstep,
    ) -> anyhow::Result<()> {
        let now = std::time::Instant::now();
        self.sim_s = sim_time_s;
        for a in actions {
            match *a {
                ProcessAction::Kill { id, fault } | ProcessAction::Term { id, fault } => {
                    self.ledger.injected(fault, None, sim_time_s, now);
                    if matches!(self.procs[id], Proc::Dead) {
                        continue;
                    }
                    // SIGKILL kills; SIGTERM makes a well-behaved agent exit cleanly.
                    let exit = if matches!(a, ProcessAction::Kill { .. }) {
                        ExitKind::Signal(libc::SIGKILL)
                    } else {
                        ExitKind::Code(0)
                    };
                    self.die(lockstep, id, exit);
                    self.ledger.reaped_simulated(fault);
                }
                ProcessAction::Stop { id, fault } => {
                    self.ledger.injected(fault, None, sim_time_s, now);
                    if let Proc::Running(fc) = std::mem::replace(&mut self.procs[id], Proc::Dead) {
                        self.procs[id] = Proc::Stopped(fc);
                    }
                }
                ProcessAction::Cont { id, .. } => {
                    if let Proc::Stopped(fc) = std::mem::replace(&mut self.procs[id], Proc::Dead) {
                        self.procs[id] = Proc::Running(fc);
                    }
                    self.ledger.restarted(id, true, now);
                }
                ProcessAction::Restart { id, incarnation } => {
                    self.procs[id] = Proc::Running(flight(self.plan, id));
                    self.processes.spawned += 1;
                    self.processes.restarted += 1;
                    self.ledger.restarted(id, false, now);
                    self.hello(lockstep, id, incarnation);
                }
                // The world is this process: a world fault is simulated as the restore from
                // a checkpoint it would be, which leaves the run as it was.
                ProcessAction::KillWorld { fault } | ProcessAction::TermWorld { fault } => {
                    self.ledger.injected(fault, None, sim_time_s, now);
                }
            }
        }
        Ok(())
    }

    fn attach(&mut self, _lockstep: &mut Lockstep) -> anyhow::Result<Vec<usize>> {
        Ok(vec![]) // hellos are instant
    }

    fn exchange(
        &mut self,
        world: &World,
        radio: &Radio,
        lockstep: &mut Lockstep,
    ) -> anyhow::Result<Closed> {
        let tick = world.tick();
        self.now_ns += 1;
        lockstep.begin_tick(tick, self.now_ns);
        let n = world.vehicles().len();
        self.senses.resize_with(n, Senses::default);
        let mut closed = Closed::default();
        for id in 0..n {
            let Proc::Running(fc) = &mut self.procs[id] else {
                continue;
            };
            if lockstep.state(id) == firefleet_world::lockstep::SlotState::Down {
                continue;
            }
            if radio.is_perfect() {
                self.heard.clear();
                self.heard.extend_from_slice(world.vehicles());
                self.ages.clear();
                self.ages.resize(n, 0);
            } else {
                heard_into(radio.row(id), tick, &mut self.heard, &mut self.ages);
            }
            let plan = self.plan;
            let sc = &plan.scenario;
            let q = world.vehicles()[id].pos();
            // Without a sensing range every agent sees the same cells: the world's own
            // far-field index of them is the one each agent process builds.
            let shared = if sc.sensing.range_m > 0.0 {
                None
            } else {
                world.far_field()
            };
            let (burning, far_field) = self.senses[id].sense(sc, world.burning(), q, shared);
            let obs = Observation {
                id,
                tick,
                sim_time_s: world.sim_time_s(),
                vehicles: &self.heard,
                alive: world.alive(),
                age_ticks: &self.ages,
                front: world.front(),
                burning,
                cell_m: world.cell_m(),
                far_field,
                tank: world.tank_capacity().map(|capacity_cells| Tank {
                    left_cells: world.tank_left()[id],
                    capacity_cells,
                }),
                bases: &sc.bases,
            };
            let control: Control = fc.command(&obs);
            let incarnation = lockstep.incarnation(id);
            let h = lockstep.heard(&AgentToWorld {
                agent_id: id as u32,
                incarnation,
                protocol_version: PROTOCOL_VERSION,
                kind: AgentMessageKind::Command.code(),
                token: token(id, incarnation),
                tick,
                control,
                ..AgentToWorld::default()
            });
            if let Heard::Command { rejoined: true, .. } = h {
                closed.rejoined.push(id);
            }
        }
        if !lockstep.complete() {
            // Whoever has not answered is stopped (a hang): past every deadline at once.
            match lockstep.on_deadline(u64::MAX, &SimProbe(&self.procs)) {
                Verdict::Close {
                    misses,
                    rejoin_failures,
                } => {
                    closed.misses = misses;
                    closed.rejoin_failures = rejoin_failures;
                }
                Verdict::WaitUntil(_) => unreachable!("no deadline is later than u64::MAX"),
            }
        }
        Ok(closed)
    }

    fn take_exits(&mut self) -> Vec<Exit> {
        std::mem::take(&mut self.exits)
    }

    fn report(&mut self, event: WorldEvent) {
        let now = std::time::Instant::now();
        match event {
            WorldEvent::Progress { tick, sim_time_s } => {
                self.sim_s = sim_time_s;
                (self.progress)(tick);
            }
            WorldEvent::FaultSkipped {
                fault,
                id,
                tick,
                sim_time_s,
            } => {
                self.ledger.skipped(fault, sim_time_s);
                self.events.log(
                    sim_time_s,
                    "fault-skipped",
                    serde_json::json!({ "fault": fault, "target": format!("agent:{id}"), "tick": tick, "why": "not running (down or restarting)" }),
                );
            }
            WorldEvent::DeadlineMiss {
                id,
                tick,
                sim_time_s,
            } => {
                self.ledger.missed(id, now);
                self.events.log(
                    sim_time_s,
                    "deadline-miss",
                    serde_json::json!({ "id": id, "tick": tick }),
                );
            }
            WorldEvent::Rejoin {
                id,
                tick,
                incarnation,
            } => {
                self.ledger.rejoined(id, tick, now);
                self.events.log(
                    self.sim_s,
                    "rejoin",
                    serde_json::json!({ "id": id, "tick": tick, "incarnation": incarnation }),
                );
            }
            WorldEvent::RejoinFailed { id, .. } => self.ledger.rejoin_failed(id),
            WorldEvent::RestartLimit {
                id,
                tick,
                max_restarts,
            } => self.events.log(
                self.sim_s,
                "restart-limit",
                serde_json::json!({ "id": id, "tick": tick, "max_restarts": max_restarts }),
            ),
            WorldEvent::Refill {
                id,
                base,
                tick,
                sim_time_s,
            } => {
                self.sim_s = sim_time_s;
                self.events.log(
                    sim_time_s,
                    "refill",
                    serde_json::json!({ "id": id, "base": base, "tick": tick }),
                );
            }
            _ => {}
        }
    }

    fn stop_requested(&self) -> bool {
        (self.stop)()
    }
}

/// Runs the swarm to its end (or until `stop()` says so), writing the per-tick logs into
/// `out_dir`; `progress(tick)` is called once per sim second.
pub fn run(
    plan: &SwarmPlan,
    out_dir: &Path,
    progress: &mut dyn FnMut(u64),
    stop: &dyn Fn() -> bool,
) -> anyhow::Result<InprocResult> {
    let sc = &plan.scenario;
    let bounds = Deadlines {
        tick_ns: 1,
        rejoin_ns: 1,
    };
    let digest = checkpoint::run_digest(sc, &plan.faults);
    let ck_path = out_dir.join(checkpoint::CHECKPOINT_FILE);
    let ck = if plan.resume {
        Some(checkpoint::read(&ck_path, &digest)?)
    } else {
        None
    };
    let events_path = out_dir.join(firefleet_common::rundir::EVENTS_JSONL);
    let events = if plan.resume && events_path.exists() {
        EventLog::append(&events_path)?
    } else {
        EventLog::create(&events_path)?
    };
    let mut c = InprocControllers {
        plan,
        procs: Vec::new(),
        exits: Vec::new(),
        ledger: FaultLedger::simulated(plan.schedule.clone()),
        processes: Processes::default(),
        stop,
        progress,
        ages: Vec::new(),
        heard: Vec::new(),
        sim_s: 0.0,
        now_ns: 0,
        events,
        senses: Vec::new(),
    };
    let (mut world, mut timeline, mut radio, mut lockstep, mut recorder, start) = match ck {
        None => {
            let world = World::new(sc)?;
            let windows = plan
                .faults
                .comm_windows(sc.agents, sc.seed, sc.dt_s)
                .map_err(anyhow::Error::msg)?;
            let radio = Radio::new(sc, windows, world.vehicles());
            let timeline = FaultTimeline::new(
                plan.schedule.clone(),
                plan.faults.restart_rules(sc.dt_s),
                sc.agents,
            );
            let mut lockstep = Lockstep::new(sc.agents, bounds, world.command_limit_mps2());
            c.procs = (0..sc.agents)
                .map(|id| Proc::Running(flight(plan, id)))
                .collect();
            c.processes.spawned = sc.agents as u64;
            for id in 0..sc.agents {
                c.hello(&mut lockstep, id, 0);
            }
            (
                world,
                timeline,
                radio,
                lockstep,
                Recorder::create(out_dir)?,
                Start::Fresh,
            )
        }
        Some(ck) => {
            // The processes as the checkpoint has them, each with a fresh flight computer
            // (its law's initial state, as a restarted process would have).
            let mut lockstep =
                Lockstep::restore(&ck.lockstep, bounds, ck.world.command_limit_mps2());
            for (id, (incarnation, life)) in ck.timeline.lives().into_iter().enumerate() {
                c.procs.push(match life {
                    AgentLifeState::Up => Proc::Running(flight(plan, id)),
                    AgentLifeState::Hung => Proc::Stopped(flight(plan, id)),
                    AgentLifeState::Down => Proc::Dead,
                });
                if life != AgentLifeState::Down {
                    c.processes.spawned += 1;
                    lockstep.rebind(id, incarnation, id as u32, token(id, incarnation), true);
                }
            }
            let recorder = Recorder::resume(out_dir, &ck.recorder)?;
            (
                ck.world,
                ck.timeline,
                ck.radio,
                lockstep,
                recorder,
                Start::Restored,
            )
        }
    };
    let checkpointing = plan.checkpoint_every_s.map(|every_s| Checkpointing {
        path: ck_path,
        digest,
        every_ticks: ((every_s / sc.dt_s).round() as u64).max(1),
    });
    let (end, _) = driver::drive(
        &mut world,
        &mut timeline,
        &mut radio,
        &mut lockstep,
        &mut c,
        &mut recorder,
        &DriveOptions {
            realtime_factor: plan.realtime_factor,
            checkpointing,
        },
        start,
    )?;
    recorder.finish()?;
    // The run is over: every agent still flying exits cleanly, as its process would.
    c.processes.exited_clean += c.procs.iter().filter(|p| !matches!(p, Proc::Dead)).count() as u64;
    let end = if (c.stop)() && !end.completed() {
        EndReason::Interrupted
    } else {
        end
    };
    let mut outcome = record::outcome(&world, &lockstep.counters, end);
    outcome.comm = radio.stats();
    Ok(InprocResult {
        outcome,
        processes: c.processes.clone(),
        faults: c.ledger.records(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use firefleet_common::Scenario;

    /// One in-process run of `preset` with `seed`, in a fresh directory.
    fn run_preset(preset: &str, seed: u64) -> WorldOutcome {
        let mut sc = Scenario::preset(preset).unwrap();
        sc.seed = seed;
        let plan = SwarmPlan::new(sc, "firefleet".into(), "paper");
        let dir =
            std::env::temp_dir().join(format!("ff-inproc-{}-{preset}-{seed}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let r = run(&plan, &dir, &mut |_| {}, &|| false).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        r.outcome
    }

    fn median(mut v: Vec<f64>) -> f64 {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }

    /// The paper's four experiments come out over seeds 1–5 (`docs/presets.md`): the single
    /// hot spot out in 240–300 s (median; ≥ 4 of 5 by 420 s), the double in 480–720 s (≥ 4 of
    /// 5 by 900 s), the static ellipse tracked within 0.5 m with gaps within 1.5× the even gap,
    /// the growing front within 1 m; no two UAVs closer than 1 m; the fire never reaches the
    /// terrain edge. Reproduce one with `firefleet run --preset NAME --seed S --transport inproc`.
    #[test]
    fn the_four_presets_give_the_papers_results_over_seeds_1_to_5() {
        let presets = [
            "paper-suppress-single",
            "paper-suppress-double",
            "paper-track-static",
            "paper-track-growing",
        ];
        let jobs: Vec<(&str, u64)> = presets
            .iter()
            .flat_map(|p| (1..=5).map(move |s| (*p, s)))
            .collect();
        // Two threads: the machine has two cores.
        let results: Vec<(&str, u64, WorldOutcome)> = std::thread::scope(|scope| {
            let (a, b) = jobs.split_at(jobs.len() / 2);
            let h: Vec<_> = [a, b]
                .into_iter()
                .map(|part| {
                    scope.spawn(move || {
                        part.iter()
                            .map(|&(p, s)| (p, s, run_preset(p, s)))
                            .collect::<Vec<_>>()
                    })
                })
                .collect();
            h.into_iter().flat_map(|t| t.join().unwrap()).collect()
        });
        let of = |p: &'static str| results.iter().filter(move |r| r.0 == p);
        for (p, lo, hi, cap) in [
            ("paper-suppress-single", 240.0, 300.0, 420.0),
            ("paper-suppress-double", 480.0, 720.0, 900.0),
        ] {
            let outs: Vec<f64> = of(p)
                .map(|r| r.2.fire_out_time_s.unwrap_or(f64::INFINITY))
                .collect();
            let m = median(outs.clone());
            assert!(
                (lo..=hi).contains(&m),
                "{p}: median fire-out {m} s ({outs:?})"
            );
            assert!(
                outs.iter().filter(|t| **t > cap).count() <= 1,
                "{p}: more than one seed past {cap} s ({outs:?})"
            );
        }
        for r in of("paper-track-static") {
            let (d, g) = (
                r.2.front_distance_mean_m.unwrap(),
                r.2.front_gap_ratio_max.unwrap(),
            );
            assert!(
                d <= 0.5 && g <= 1.5,
                "static seed {}: distance {d} m, gap {g}",
                r.1
            );
        }
        for r in of("paper-track-growing") {
            let d = r.2.front_distance_mean_m.unwrap();
            assert!(d <= 1.0, "growing seed {}: distance {d} m", r.1);
        }
        for (p, s, o) in &results {
            let sep = o.separation_min_m.unwrap();
            assert!(sep >= 1.0, "{p} seed {s}: UAVs {sep} m apart");
            assert_eq!(
                o.edge_reached_s, None,
                "{p} seed {s}: the fire reached the edge"
            );
            assert!(o.end.completed(), "{p} seed {s}: {:?}", o.end);
        }
    }
}
