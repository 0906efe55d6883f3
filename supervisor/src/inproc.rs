//! The whole swarm in one process: the same tick driver, slot table, fault timeline and
//! run book as the world process and its supervisor, with the laws called directly and the
//! process table simulated.
//!
//! Each agent's command is computed from exactly the observation the world broadcasts, and
//! goes through the same slot table (tokens, validation, deadline policy), so this run is
//! the reference the multi-process run matches bit for bit — with a fault plan too: a killed
//! agent's vehicle is flown by the failsafe from the same tick, a hung one misses the same
//! tick, a restarted one rejoins at the same tick, with a fresh flight computer (its law's
//! initial state), as a restarted process would. The simulated processes (the world among
//! them) are booked by the same [`Book`] as real ones, so `events.jsonl`, the fault records
//! and the process counts are those of the ipc run, but for what only real processes have
//! (pids, wall-clock times). Its clock is the sim time.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use firefleet_agent::FlightComputer;
use firefleet_agent::controller::{Observation, Senses, Tank, heard_into, law};
use firefleet_common::agent_to_world::{AgentMessageKind, AgentToWorld};
use firefleet_common::clock::Nanos;
use firefleet_common::rundir::EndReason;
use firefleet_common::rundir::events::{EventLog, RunEvent, Who};
use firefleet_common::supervisor_to_world::ExitKind;
use firefleet_common::world_to_supervisor::{AgentLifeState, ProcessAction, WorldEvent};
use firefleet_common::{Control, PROTOCOL_VERSION, VehicleState};
use firefleet_world::driver::{
    AgentLink, Begin, BeginError, Closed, Exit, ProcessControl, RunSpec, Start,
};
use firefleet_world::lockstep::{Deadlines, Heard, Lockstep, Probe, ProcState, SlotState, Verdict};
use firefleet_world::radio::Radio;
use firefleet_world::record;
use firefleet_world::sim::World;

use crate::book::{Book, Note};
use crate::flight::RunResult;
use crate::plan::{AgentProgram, SwarmPlan};

/// A simulated agent process.
enum Proc {
    Running(FlightComputer),
    Stopped(FlightComputer),
    Dead,
}

pub(crate) struct InprocControllers<'a> {
    pub(crate) plan: Arc<SwarmPlan>,
    procs: Vec<Proc>,
    exits: Vec<Exit>,
    /// The run's record, kept as the ipc supervisor keeps it, and its one writer.
    book: Book,
    events: EventLog,
    /// The simulated world process's incarnation (a restore makes a new one).
    world_epoch: u32,
    /// How many more times a killed world would be restored (the plan's restart policy).
    world_restores_left: u32,
    /// A world fault ended the run: a kill not restored (`WorldDied`, the simulated world is
    /// gone), a term (`Interrupted`, a clean stop).
    pub(crate) ended: Option<EndReason>,
    stop: Box<dyn Fn() -> bool + Send + 'a>,
    progress: Box<dyn FnMut(u64) + Send + 'a>,
    /// The learning environment's commands for this tick, per agent (`docs/learning.md`):
    /// `Some`, the agents answer with these instead of their laws.
    pub(crate) given: Option<Vec<Control>>,
    /// Warnings are dropped, not printed (the learning environment: every refusal is
    /// counted in the outcome's `refusals` all the same).
    pub(crate) quiet: bool,
    ages: Vec<u32>,
    /// One receiver's heard states (an imperfect radio).
    heard: Vec<VehicleState>,
    /// The simulated clock: the sim time of the tick being flown. Every answer is instant,
    /// and a stopped process never answers, so the deadline policy decides on the process
    /// state alone.
    now: Nanos,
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

fn sim_clock(sim_time_s: f64) -> Nanos {
    Nanos((sim_time_s.max(0.0) * 1e9).round() as u64)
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

    /// Writes what the book has: its lines to `events.jsonl`, its warnings to stderr.
    fn write_notes(&mut self) {
        for n in self.book.take() {
            match n {
                Note::Log(at, e) => {
                    self.events.log(at, e);
                }
                Note::Warn(m) if !self.quiet => eprintln!("firefleet: {m}"),
                Note::Warn(_) => {}
            }
        }
    }

    fn die(&mut self, lockstep: &mut Lockstep, id: usize, exit: ExitKind) {
        self.procs[id] = Proc::Dead;
        let incarnation = lockstep.incarnation(id);
        lockstep.exited(id, incarnation);
        self.book
            .exited(Who::Agent { id, incarnation }, None, exit, true, self.now);
        self.exits.push(Exit {
            id,
            incarnation,
            exit,
        });
    }

    /// A killed world process, as the supervisor would see it: reaped, and (if the plan's
    /// policy restores it) started again from the checkpoint just taken, which leaves the
    /// run exactly as it was.
    fn world_killed(&mut self, tick: u64, sim_time_s: f64) {
        let exit = ExitKind::Signal(libc::SIGKILL);
        let who = Who::World {
            epoch: self.world_epoch,
        };
        self.book.exited(who, None, exit, true, self.now);
        self.book.log(RunEvent::WorldDied {
            how: format!("the world process died ({exit})"),
        });
        if self.world_restores_left == 0 {
            self.ended = Some(EndReason::WorldDied);
            return;
        }
        self.world_restores_left -= 1;
        self.world_epoch += 1;
        self.book.world_restart(self.world_epoch, self.now);
        self.book.spawned(
            Who::World {
                epoch: self.world_epoch,
            },
            None,
            self.now,
        );
        let n = self.procs.len();
        for e in [
            WorldEvent::Restored {
                tick,
                sim_time_s,
                agents: Vec::new(),
            },
            WorldEvent::Started { agents: n },
        ] {
            self.book.world(&e, self.now);
        }
    }
}

impl ProcessControl for InprocControllers<'_> {
    type Error = anyhow::Error;

    fn act(
        &mut self,
        tick: u64,
        sim_time_s: f64,
        actions: &[ProcessAction],
        lockstep: &mut Lockstep,
    ) -> anyhow::Result<()> {
        self.now = sim_clock(sim_time_s);
        self.book.world(
            &WorldEvent::Act {
                tick,
                sim_time_s,
                actions: Vec::new(),
            },
            self.now,
        );
        let now = self.now;
        for &a in actions {
            match a {
                ProcessAction::Kill { id, .. } | ProcessAction::Term { id, .. } => {
                    if matches!(self.procs[id], Proc::Dead) {
                        self.book.not_acted(a, now);
                        continue;
                    }
                    self.book.acted(a, None, now);
                    // SIGKILL kills; SIGTERM makes a well-behaved agent exit cleanly.
                    let exit = match a {
                        ProcessAction::Kill { .. } => ExitKind::Signal(libc::SIGKILL),
                        _ => ExitKind::Code(0),
                    };
                    self.die(lockstep, id, exit);
                }
                ProcessAction::Stop { id, .. } => {
                    match std::mem::replace(&mut self.procs[id], Proc::Dead) {
                        Proc::Running(fc) => {
                            self.procs[id] = Proc::Stopped(fc);
                            self.book.acted(a, None, now);
                        }
                        p => {
                            self.procs[id] = p;
                            self.book.not_acted(a, now);
                        }
                    }
                }
                ProcessAction::Cont { id, .. } => {
                    if let Proc::Stopped(fc) = std::mem::replace(&mut self.procs[id], Proc::Dead) {
                        self.procs[id] = Proc::Running(fc);
                        self.book.acted(a, None, now);
                    }
                }
                ProcessAction::Restart { id, incarnation } => {
                    self.procs[id] = Proc::Running(flight(&self.plan, id));
                    self.book.spawned(Who::Agent { id, incarnation }, None, now);
                    self.hello(lockstep, id, incarnation);
                }
                // The world is this process: a kill is simulated as the restore from the
                // checkpoint it would be (or the end of the run); a term as its clean stop.
                ProcessAction::KillWorld { .. } => {
                    self.book.acted(a, None, now);
                    self.world_killed(tick, sim_time_s);
                }
                ProcessAction::TermWorld { .. } => {
                    self.book.acted(a, None, now);
                    self.ended = Some(EndReason::Interrupted);
                }
            }
        }
        self.write_notes();
        Ok(())
    }

    fn take_exits(&mut self) -> Vec<Exit> {
        std::mem::take(&mut self.exits)
    }

    fn report(&mut self, event: WorldEvent) {
        if let WorldEvent::Progress { tick, .. } = event {
            (self.progress)(tick);
        }
        self.book.world(&event, self.now);
        self.write_notes();
    }

    fn stop_requested(&self) -> bool {
        self.ended.is_some() || (self.stop)()
    }
}

impl AgentLink for InprocControllers<'_> {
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
        self.now = sim_clock(world.sim_time_s());
        lockstep.begin_tick(tick, self.now);
        let n = world.vehicles().len();
        self.senses.resize_with(n, Senses::default);
        let mut closed = Closed::default();
        let answering: Vec<usize> = (0..n)
            .filter(|&id| {
                matches!(self.procs[id], Proc::Running(_)) && lockstep.state(id) != SlotState::Down
            })
            .collect();
        let controls = match &self.given {
            Some(given) => answering.iter().map(|&id| (id, given[id])).collect(),
            None => self.commands(world, radio, &answering),
        };
        for (id, control) in controls {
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
            match lockstep.on_deadline(Nanos::MAX, &SimProbe(&self.procs)) {
                Verdict::Close {
                    misses,
                    rejoin_failures,
                } => {
                    closed.misses = misses;
                    closed.rejoin_failures = rejoin_failures;
                }
                Verdict::WaitUntil(_) => unreachable!("no deadline is later than Nanos::MAX"),
            }
        }
        Ok(closed)
    }
}

/// Below this many agents per thread the laws are computed in turn: a thread's start costs
/// tens of microseconds, a small swarm's laws less.
const MIN_AGENTS_PER_THREAD: usize = 32;

impl InprocControllers<'_> {
    /// The commands of agents `ids` (each running), in id order: each law on its own
    /// observation, on up to `plan.inproc_threads` threads (contiguous shares of the ids).
    fn commands(&mut self, world: &World, radio: &Radio, ids: &[usize]) -> Vec<(usize, Control)> {
        let sc = &self.plan.scenario;
        let threads = self
            .plan
            .inproc_threads
            .min(ids.len() / MIN_AGENTS_PER_THREAD)
            .max(1);
        if threads == 1 {
            return ids
                .iter()
                .map(|&id| {
                    let Proc::Running(fc) = &mut self.procs[id] else {
                        unreachable!("only running agents answer")
                    };
                    let obs = observe(
                        sc,
                        world,
                        radio,
                        id,
                        (&mut self.heard, &mut self.ages, &mut self.senses[id]),
                    );
                    (id, fc.command(&obs))
                })
                .collect();
        }
        let mut work: Vec<(usize, &mut FlightComputer, &mut Senses)> = self
            .procs
            .iter_mut()
            .zip(self.senses.iter_mut())
            .enumerate()
            .filter_map(|(id, (p, senses))| match p {
                Proc::Running(fc) if ids.binary_search(&id).is_ok() => Some((id, fc, senses)),
                _ => None,
            })
            .collect();
        firefleet_common::shares::on_shares_mut(&mut work, threads, |_, part| {
            let (mut heard, mut ages) = (Vec::new(), Vec::new());
            part.iter_mut()
                .map(|(id, fc, senses)| {
                    let obs = observe(sc, world, radio, *id, (&mut heard, &mut ages, senses));
                    (*id, fc.command(&obs))
                })
                .collect::<Vec<_>>()
        })
        .concat()
    }
}

/// What agent `id` observes of `world` this tick (through `radio`), built in the caller's
/// buffers (heard states, their ages, the sensing filter): exactly what an agent process
/// builds from the broadcast, so a law or a learned policy sees the same in both.
pub(crate) fn observe<'s>(
    sc: &'s firefleet_common::Scenario,
    world: &'s World,
    radio: &'s Radio,
    id: usize,
    (heard, ages, senses): (&'s mut Vec<VehicleState>, &'s mut Vec<u32>, &'s mut Senses),
) -> Observation<'s> {
    let tick = world.tick();
    let n = world.vehicles().len();
    // A perfect radio hears every state as it is: the law reads the world's own (as an
    // agent process reads the broadcast in place), not a copy of N states per agent.
    let perfect = radio.is_perfect();
    if perfect {
        if ages.len() != n || ages.iter().any(|&a| a != 0) {
            ages.clear();
            ages.resize(n, 0);
        }
    } else {
        heard_into(radio.row(id), tick, heard, ages);
    }
    let heard: &[VehicleState] = if perfect { world.vehicles() } else { heard };
    let q = world.vehicles()[id].pos();
    // Without a sensing range every agent sees the same cells: the world's own far-field
    // index of them is the one each agent process builds.
    let shared = if sc.sensing.range_m > 0.0 {
        None
    } else {
        world.far_field()
    };
    let (burning, far_field) = senses.sense(sc, world.burning(), q, shared, world.sensing_grid());
    Observation {
        id,
        tick,
        sim_time_s: world.sim_time_s(),
        vehicles: heard,
        alive: world.alive(),
        age_ticks: ages,
        front: world.front(),
        burning,
        cell_m: world.cell_m(),
        far_field,
        tank: world.tank_capacity().map(|capacity_cells| Tank {
            left_cells: world.tank_left()[id],
            capacity_cells,
        }),
        bases: &sc.bases,
    }
}

/// The in-process run's nominal deadlines: it never waits for an answer.
const INPROC_DEADLINES: Deadlines = Deadlines {
    tick: Duration::from_nanos(1),
    rejoin: Duration::from_nanos(1),
};

/// Runs the swarm to its end (or until `stop()` says so), writing the run's files into
/// `out_dir`; `progress(tick)` is called once per sim second.
pub fn run(
    plan: &SwarmPlan,
    out_dir: &Path,
    progress: &mut (dyn FnMut(u64) + Send),
    stop: &(dyn Fn() -> bool + Sync),
) -> anyhow::Result<RunResult> {
    let mut r = Inproc::begin(
        Arc::new(plan.clone()),
        Some(out_dir),
        Box::new(progress),
        Box::new(stop),
    )?;
    let (end, _) = r.b.drive(&mut r.c)?;
    r.finish(end)
}

/// An in-process run set up: its world's drive and its simulated processes. [`run`] drives
/// it to the end; the learning environment (`crate::env`) steps it.
pub(crate) struct Inproc<'a> {
    pub(crate) b: Begin,
    pub(crate) c: InprocControllers<'a>,
}

impl<'a> Inproc<'a> {
    /// Sets a run up: its files in `out_dir`, or none (`None`: the learning environment's
    /// episodes, whose scenario has its files loaded already).
    pub(crate) fn begin(
        plan: Arc<SwarmPlan>,
        out_dir: Option<&Path>,
        progress: Box<dyn FnMut(u64) + Send + 'a>,
        stop: Box<dyn Fn() -> bool + Send + 'a>,
    ) -> anyhow::Result<Inproc<'a>> {
        let sc = &plan.scenario;
        let mut b = Begin::new(&RunSpec {
            scenario: sc,
            faults: &plan.faults,
            out_dir: out_dir.unwrap_or(Path::new(".")),
            files: out_dir.is_some(),
            restore: plan.resume,
            deadlines: INPROC_DEADLINES,
            realtime_factor: plan.realtime_factor,
            checkpoint_every_s: plan.checkpoint_every_s.filter(|_| out_dir.is_some()),
            stop: &*stop,
        })
        .map_err(|e| match e {
            BeginError::Restore(_) | BeginError::Mismatch(_) => anyhow::anyhow!("{e}"),
            e => anyhow::Error::new(e),
        })?;
        b.world.set_threads(plan.inproc_threads);
        let events = match out_dir {
            Some(dir) => {
                let path = dir.join(firefleet_common::rundir::EVENTS_JSONL);
                if plan.resume {
                    EventLog::append(&path)?
                } else {
                    EventLog::create(&path)?
                }
            }
            None => EventLog::discard(),
        };
        let mut c = InprocControllers {
            book: Book::new(sc.agents, plan.schedule.clone(), true),
            events,
            procs: Vec::new(),
            exits: Vec::new(),
            world_epoch: 0,
            world_restores_left: plan.world_restarts(),
            ended: None,
            stop,
            progress,
            given: None,
            quiet: false,
            ages: Vec::new(),
            heard: Vec::new(),
            now: sim_clock(b.world.sim_time_s()),
            senses: Vec::new(),
            plan: plan.clone(),
        };
        let now = c.now;
        match b.start {
            Start::Fresh => {
                c.book.spawned(Who::World { epoch: 0 }, None, now);
                c.procs = (0..sc.agents)
                    .map(|id| Proc::Running(flight(&plan, id)))
                    .collect();
                for id in 0..sc.agents {
                    c.book.spawned(Who::Agent { id, incarnation: 0 }, None, now);
                    c.hello(&mut b.lockstep, id, 0);
                }
            }
            Start::Restored => {
                // A resumed run: a new world restored from the checkpoint, and the processes
                // as the checkpoint has them, each with a fresh flight computer (its law's
                // initial state, as a restarted process would have).
                c.world_epoch = 1;
                c.book.log(RunEvent::RunResumed);
                c.book.spawned(Who::World { epoch: 1 }, None, now);
                let (tick, sim_time_s) = (b.world.tick(), b.world.sim_time_s());
                c.book.world(
                    &WorldEvent::Restored {
                        tick,
                        sim_time_s,
                        agents: Vec::new(),
                    },
                    now,
                );
                for (id, (incarnation, life)) in b.timeline.lives().into_iter().enumerate() {
                    c.procs.push(match life {
                        AgentLifeState::Up => Proc::Running(flight(&plan, id)),
                        AgentLifeState::Hung => Proc::Stopped(flight(&plan, id)),
                        AgentLifeState::Down => Proc::Dead,
                    });
                    if life != AgentLifeState::Down {
                        c.book.spawned(Who::Agent { id, incarnation }, None, now);
                        b.lockstep
                            .rebind(id, incarnation, id as u32, token(id, incarnation), true);
                    }
                }
            }
        }
        c.book
            .world(&WorldEvent::Started { agents: sc.agents }, now);
        c.write_notes();
        Ok(Inproc { b, c })
    }

    /// Ends a run driven to `end` ([`Begin::drive`], or the stepped drive's
    /// [`Begin::end_drive`]): every simulated process still running exits cleanly, the world
    /// last, and the run's result as the ipc supervisor would book it.
    pub(crate) fn finish(mut self, end: EndReason) -> anyhow::Result<RunResult> {
        let (b, c) = (&mut self.b, &mut self.c);
        b.recorder.flush()?;
        let (tick, sim_time_s) = (b.world.tick(), b.world.sim_time_s());
        c.now = sim_clock(sim_time_s);
        c.book
            .world(&WorldEvent::Ending { tick, sim_time_s }, c.now);
        for id in 0..c.procs.len() {
            if !matches!(c.procs[id], Proc::Dead) {
                let incarnation = b.lockstep.incarnation(id);
                c.book.exited(
                    Who::Agent { id, incarnation },
                    None,
                    ExitKind::Code(0),
                    false,
                    c.now,
                );
            }
        }
        if c.ended != Some(EndReason::WorldDied) {
            // As the supervisor does: the world's exit detects a world fault that caused it.
            c.book.exited(
                Who::World {
                    epoch: c.world_epoch,
                },
                None,
                ExitKind::Code(0),
                true,
                c.now,
            );
        }
        let end = match c.ended {
            Some(e) => e,
            None if (c.stop)() && !end.completed() => EndReason::Interrupted,
            None => end,
        };
        c.book.log(RunEvent::RunEnd {
            reason: end,
            shm_left: 0,
        });
        c.write_notes();
        let mut outcome = record::outcome(&b.world, &b.lockstep, end);
        outcome.comm = b.radio.stats();
        outcome.tick_cost_us = Some(b.tick_cost());
        Ok(RunResult {
            end: outcome.end,
            outcome,
            processes: c.book.processes.clone(),
            faults: c.book.ledger.records(),
            unplanned_exits: c.book.unplanned_exits(),
            ..RunResult::default()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use firefleet_common::Scenario;
    use firefleet_common::rundir::WorldOutcome;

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
