//! The one tick driver, for both transports (`docs/design.md` §2, "One tick").
//!
//! Each tick: the fault timeline's steps due now (process actions, performed by the
//! transport, then the restart policy on what died); the alive mask from the slot table; the
//! exchange (broadcast the world, collect one command per agent under the deadline policy);
//! the world's step; the record. Pacing, progress and flushing are here too, so the
//! in-process run and the world process cannot drift apart in what a tick is.
//!
//! The transport is a [`Controllers`]: the world process implements it over iceoryx2 (its
//! supervisor performs the process actions), the in-process run by calling the laws directly
//! and simulating the process table. Both feed the same [`Lockstep`], so they decide alike.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use firefleet_common::Scenario;
use firefleet_common::rundir::EndReason;
use firefleet_common::supervisor_to_world::ExitKind;
use firefleet_common::world_to_supervisor::{AgentAtCheckpoint, ProcessAction, WorldEvent};

use crate::checkpoint::{self, CheckpointRef};
use crate::cost::{Laps, Stage, StageClock};
use crate::faults::{AfterExit, FaultPlan, FaultTimeline, Step};
use crate::latency::HistogramsState;
use crate::lockstep::{Deadlines, Lockstep};
use crate::radio::Radio;
use crate::record::{self, Recorder};
use crate::sim::World;

/// An agent process that ended, as the transport learnt it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Exit {
    pub id: usize,
    pub incarnation: u32,
    pub exit: ExitKind,
}

/// How one exchange ended.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Closed {
    /// Members that missed the tick (flown by the failsafe from it on).
    pub misses: Vec<usize>,
    /// Held slots that did not answer at their planned rejoin tick.
    pub rejoin_failures: Vec<usize>,
    /// Slots that fly again from this tick.
    pub rejoined: Vec<usize>,
}

/// The world's control of the agents' processes, as a transport has it: performs the fault
/// timeline's process actions, learns the processes' fates, and tells whoever watches the run.
/// In-process it is a simulated process table; in a process run it is the supervisor, which
/// signals a local process itself and one on another host through that host's daemon
/// (`docs/hosts.md`): one more implementation behind the same calls, the cores untouched.
pub trait ProcessControl {
    type Error: From<std::io::Error>;

    /// Performs the process actions due before `tick` and returns once they are done; what it
    /// learns (spawns, exits) goes into `lockstep` and [`ProcessControl::take_exits`].
    fn act(
        &mut self,
        tick: u64,
        sim_time_s: f64,
        actions: &[ProcessAction],
        lockstep: &mut Lockstep,
    ) -> Result<(), Self::Error>;

    /// Agent exits learnt since the last call (kills the transport performed, processes
    /// that died on their own, agents lost with their host).
    fn take_exits(&mut self) -> Vec<Exit>;

    /// Agents whose host (`docs/hosts.md`) serves the run again since the last call (none
    /// on one host).
    fn take_hosts_back(&mut self) -> Vec<usize> {
        Vec::new()
    }

    /// Tells whoever watches the run (the supervisor, or the in-process run's log).
    fn report(&mut self, event: WorldEvent);

    /// A stop was requested (Ctrl-C, the supervisor's stop).
    fn stop_requested(&self) -> bool;
}

/// The world's link to the agents: its broadcast out, their messages in, under the deadline
/// policy. In-process it calls each law; in a process run it is iceoryx2, where the relay of
/// the run's other hosts is one more source of agent messages (`docs/hosts.md` §5).
pub trait AgentLink: ProcessControl {
    /// Before a broadcast: waits (bounded) for the hello of every held slot, so a restarted
    /// agent is subscribed when its planned tick goes out. Returns the slots that gave up.
    fn attach(&mut self, lockstep: &mut Lockstep) -> Result<Vec<usize>, Self::Error>;

    /// Broadcasts the world's tick (and, when the radio is not perfect, what each agent
    /// heard) and collects the agents' commands into `lockstep` until the deadline policy
    /// closes the tick.
    fn exchange(
        &mut self,
        world: &World,
        radio: &Radio,
        lockstep: &mut Lockstep,
    ) -> Result<Closed, Self::Error>;

    /// The link's latency histograms, for a checkpoint (none in-process).
    fn latency(&self) -> Option<HistogramsState> {
        None
    }
}

/// A whole transport: the agent link over its process control. Implemented for every
/// [`AgentLink`].
pub trait Controllers: AgentLink {}

impl<T: AgentLink> Controllers for T {}

/// Where and how often the driver checkpoints (`docs/design.md` §4).
#[derive(Clone, Debug)]
pub struct Checkpointing {
    pub path: PathBuf,
    /// [`checkpoint::run_digest`] of the run.
    pub digest: [u8; 32],
    /// Every this many ticks (0: only before faults).
    pub every_ticks: u64,
}

/// How a drive begins.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// At tick 0 of a new run.
    Fresh,
    /// From a checkpoint: the restored tick's fault steps were already performed.
    Restored,
}

/// What one checkpoint cost.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CheckpointStats {
    pub written: u64,
    pub last_bytes: u64,
    pub total_ns: u64,
}

/// Options of the loop.
#[derive(Clone, Debug, Default)]
pub struct DriveOptions {
    /// Sim seconds per wall second; `None`: as fast as the lockstep allows.
    pub realtime_factor: Option<f64>,
    pub checkpointing: Option<Checkpointing>,
}

/// What a run's world starts from: the scenario, the plan, where its files go, and whether
/// it continues from the checkpoint there.
#[derive(Clone, Copy)]
pub struct RunSpec<'a> {
    pub scenario: &'a Scenario,
    pub faults: &'a FaultPlan,
    /// The run directory: its files, its checkpoint, the files the scenario names.
    pub out_dir: &'a Path,
    /// Write the run's per-tick files there (false: the learning environment's episodes,
    /// which keep no files; the trajectory hash is the world's own either way).
    pub files: bool,
    /// Continue from `out_dir`'s checkpoint (a restored world, a resumed run).
    pub restore: bool,
    /// The tick's wall-clock bounds (the in-process run's are nominal: it never waits).
    pub deadlines: Deadlines,
    pub realtime_factor: Option<f64>,
    /// Checkpoint every this many sim seconds (and before each fault); `None`: never.
    pub checkpoint_every_s: Option<f64>,
    /// Asked during the set-up's long loops (the pre-burn): yes ends it with
    /// [`WorldError::Stopped`](crate::sim::WorldError::Stopped).
    pub stop: &'a dyn Fn() -> bool,
}

/// Why a run's world could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum BeginError {
    #[error("`{key}`: {message}")]
    Scenario { key: String, message: String },
    #[error("fault plan: {0}")]
    Plan(String),
    #[error("cannot restore: {0}")]
    Restore(#[from] checkpoint::CheckpointError),
    #[error("cannot restore: the checkpoint is not of this run: {0}")]
    Mismatch(String),
    #[error(transparent)]
    World(#[from] crate::sim::WorldError),
    #[error("writing the run's files: {0}")]
    Io(#[from] std::io::Error),
}

/// A run's world, set up and ready to drive: the one start-up path of both transports.
pub struct Begin {
    pub world: World,
    pub timeline: FaultTimeline,
    pub radio: Radio,
    pub lockstep: Lockstep,
    pub recorder: Recorder,
    /// The latency histograms a restored world had (ipc).
    pub latency: Option<HistogramsState>,
    pub start: Start,
    opts: DriveOptions,
    pace: Pace,
}

impl Begin {
    /// Sets the run up: from `spec.out_dir`'s checkpoint (checked against this scenario and
    /// plan by its digest) when restoring, else fresh at tick 0 (the scenario's files read
    /// from the run directory if they are not loaded yet).
    pub fn new(spec: &RunSpec) -> Result<Begin, BeginError> {
        let sc = spec.scenario;
        let digest = checkpoint::run_digest(sc, spec.faults);
        let ck_path = spec.out_dir.join(checkpoint::CHECKPOINT_FILE);
        let opts = DriveOptions {
            realtime_factor: spec.realtime_factor,
            checkpointing: spec.checkpoint_every_s.map(|every_s| Checkpointing {
                path: ck_path.clone(),
                digest,
                every_ticks: ((every_s / sc.dt_s).round() as u64).max(1),
            }),
        };
        if spec.restore {
            let ck = checkpoint::read(&ck_path, &digest)?;
            ck.world.check_restored(sc).map_err(BeginError::Mismatch)?;
            for (what, len) in [
                ("fault timeline", ck.timeline.lives().len()),
                ("slot table", ck.lockstep.agents()),
                ("radio", ck.radio.agents()),
            ] {
                if len != sc.agents {
                    return Err(BeginError::Mismatch(format!(
                        "its {what} has {len} agents, the scenario {}",
                        sc.agents
                    )));
                }
            }
            let lockstep =
                Lockstep::restore(&ck.lockstep, spec.deadlines, ck.world.command_limit_mps2());
            return Ok(Begin {
                recorder: Recorder::resume(spec.out_dir, &ck.recorder)?,
                latency: ck.latency,
                world: ck.world,
                timeline: ck.timeline,
                radio: ck.radio,
                lockstep,
                start: Start::Restored,
                opts,
                pace: Pace::default(),
            });
        }
        let world = if !sc.fire.fuel_map.is_empty() && sc.fire.fuel_data.0.is_none() {
            // A resolved scenario names its files relative to the run directory (a fuel map
            // copied there by the run).
            let mut with_files = sc.clone();
            with_files
                .load_files(spec.out_dir)
                .map_err(|(key, message)| BeginError::Scenario { key, message })?;
            World::new_until(&with_files, spec.stop)?
        } else {
            World::new_until(sc, spec.stop)?
        };
        let schedule = spec
            .faults
            .schedule(sc.agents, sc.seed, sc.dt_s)
            .map_err(BeginError::Plan)?;
        let windows = spec
            .faults
            .comm_windows(sc.agents, sc.seed, sc.dt_s)
            .map_err(BeginError::Plan)?;
        Ok(Begin {
            radio: Radio::new(sc, windows, world.vehicles()),
            timeline: FaultTimeline::new(schedule, spec.faults.restart_rules(sc.dt_s), sc.agents),
            lockstep: Lockstep::new(sc.agents, spec.deadlines, world.command_limit_mps2()),
            recorder: if spec.files {
                Recorder::create(spec.out_dir)?
            } else {
                Recorder::discard()
            },
            latency: None,
            world,
            start: Start::Fresh,
            opts,
            pace: Pace::default(),
        })
    }

    /// Every agent as the timeline has it now: what a restored world tells the supervisor
    /// to bring the processes back to.
    pub fn agents_at_checkpoint(&self) -> Vec<AgentAtCheckpoint> {
        self.timeline
            .lives()
            .into_iter()
            .enumerate()
            .map(|(id, (incarnation, life))| AgentAtCheckpoint {
                id,
                incarnation,
                life,
            })
            .collect()
    }

    /// Runs the world to its end (or a stop) over `controllers`: the stepped drive below,
    /// with the exchange of each tick in between its halves.
    pub fn drive<C: Controllers>(
        &mut self,
        controllers: &mut C,
    ) -> Result<(EndReason, CheckpointStats), C::Error> {
        self.start_drive()?;
        while self.open_tick(controllers)? {
            let closed = controllers.exchange(&self.world, &self.radio, &mut self.lockstep)?;
            if controllers.stop_requested() {
                break;
            }
            self.close_tick(controllers, closed)?;
        }
        self.end_drive(controllers)
    }

    /// Starts a stepped drive (the learning environment's, `docs/learning.md`: it builds the
    /// observations itself between [`Begin::open_tick`] and [`Begin::close_tick`]). Records
    /// tick 0 of a fresh run. [`Begin::drive`] is this, the two halves per tick with the
    /// exchange between, and [`Begin::end_drive`].
    pub fn start_drive(&mut self) -> std::io::Result<()> {
        self.pace = Pace {
            stats: CheckpointStats::default(),
            restored_tick: match self.start {
                Start::Fresh => {
                    self.recorder.record(&self.world, 0)?;
                    None
                }
                Start::Restored => Some(self.world.tick()),
            },
            wall0: Instant::now(),
            sim0: self.world.sim_time_s(),
            next_progress_s: self.world.sim_time_s(),
            clock: StageClock::default(),
        };
        Ok(())
    }

    /// The first half of the next tick, up to its exchange: pacing, progress, the fault
    /// timeline's steps due now (process actions, checkpoint, world faults), what each UAV
    /// hears, the held slots' hellos, the alive mask. Returns false when the run is over (its
    /// end, or a stop): then only [`Begin::end_drive`] is left.
    pub fn open_tick<C: Controllers>(&mut self, controllers: &mut C) -> Result<bool, C::Error> {
        let (world, timeline, radio, lockstep, recorder, opts, pace) = (
            &mut self.world,
            &mut self.timeline,
            &mut self.radio,
            &mut self.lockstep,
            &mut self.recorder,
            &self.opts,
            &mut self.pace,
        );
        if world.is_done() || controllers.stop_requested() {
            return Ok(false);
        }
        let k = world.tick();
        let t = world.sim_time_s();
        if let Some(f) = opts.realtime_factor {
            let due = Duration::from_secs_f64(((t - pace.sim0) / f).min(1e9));
            if let Some(wait) = due.checked_sub(pace.wall0.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        pace.clock.restart();
        if t >= pace.next_progress_s {
            recorder.flush()?;
            controllers.report(WorldEvent::Progress {
                tick: k,
                sim_time_s: t,
            });
            pace.next_progress_s = t.floor() + 1.0;
        }
        // A restored tick's fault steps were performed before its checkpoint was taken.
        if pace.restored_tick.take() != Some(k) {
            let steps = timeline.due(k);
            let mut world_faults = Vec::new();
            let mut actions = Vec::new();
            for s in &steps {
                match *s {
                    Step::Act(a) => {
                        if let ProcessAction::Cont { id, .. } = a {
                            lockstep.hold(id);
                        }
                        actions.push(a);
                    }
                    Step::Skip { fault, id } => controllers.report(WorldEvent::FaultSkipped {
                        fault,
                        id,
                        tick: k,
                        sim_time_s: t,
                    }),
                    Step::WorldFault(a) => world_faults.push(a),
                }
            }
            if !actions.is_empty() {
                recorder.flush()?;
                controllers.act(k, t, &actions, lockstep)?;
            }
            report_refusals(controllers, lockstep, t);
            after_exits(controllers, timeline, k, t);
            if let Some(cp) = &opts.checkpointing {
                let periodic = cp.every_ticks > 0 && k.is_multiple_of(cp.every_ticks);
                if periodic || !steps.is_empty() {
                    write_checkpoint(
                        cp,
                        world,
                        timeline,
                        radio,
                        lockstep,
                        recorder,
                        controllers,
                        &mut pace.stats,
                    )?;
                }
            }
            if !world_faults.is_empty() {
                // Before a world fault: a world killed by it loses nothing recorded so far,
                // and restarts from the checkpoint just taken.
                recorder.flush()?;
                controllers.act(k, t, &world_faults, lockstep)?;
            }
        }
        after_exits(controllers, timeline, k, t);
        if controllers.stop_requested() {
            return Ok(false);
        }
        pace.clock.lap(Stage::Driver);
        // What each UAV hears this tick, before any law sees anything.
        for e in radio.listen(k, world.vehicles(), world.alive()) {
            controllers.report(WorldEvent::CommWindow {
                open: e.open,
                fault: e.spec,
                action: e.action,
                targets: e.targets,
                tick: k,
                sim_time_s: t,
            });
        }
        for id in controllers.attach(lockstep)? {
            controllers.report(WorldEvent::RejoinFailed {
                id,
                tick: k,
                sim_time_s: t,
                incarnation: lockstep.incarnation(id),
            });
        }
        for id in 0..lockstep.len() {
            world.set_alive(id, lockstep.is_member(id));
        }
        pace.clock.lap(Stage::Radio);
        Ok(true)
    }

    /// The second half of the tick [`Begin::open_tick`] opened, once its exchange `closed`:
    /// the misses and rejoins reported, the commands taken from the slot table (an up-link
    /// drop loses its command), the world's step, the record.
    pub fn close_tick<C: Controllers>(
        &mut self,
        controllers: &mut C,
        closed: Closed,
    ) -> Result<(), C::Error> {
        let (world, radio, lockstep, recorder, clock) = (
            &mut self.world,
            &mut self.radio,
            &mut self.lockstep,
            &mut self.recorder,
            &mut self.pace.clock,
        );
        clock.lap(Stage::Exchange);
        let k = world.tick();
        let t = world.sim_time_s();
        for &id in &closed.misses {
            controllers.report(WorldEvent::DeadlineMiss {
                id,
                tick: k,
                sim_time_s: t,
            });
        }
        report_refusals(controllers, lockstep, t);
        for &id in &closed.rejoin_failures {
            controllers.report(WorldEvent::RejoinFailed {
                id,
                tick: k,
                sim_time_s: t,
                incarnation: lockstep.incarnation(id),
            });
        }
        for &id in &closed.rejoined {
            controllers.report(WorldEvent::Rejoin {
                id,
                tick: k,
                sim_time_s: t,
                incarnation: lockstep.incarnation(id),
            });
        }
        for id in 0..lockstep.len() {
            world.set_alive(id, lockstep.is_member(id));
        }
        let mut commands = lockstep.end_tick();
        for (id, c) in commands.iter_mut().enumerate() {
            // An up-link drop: the command was sent, and lost on its way.
            if c.is_some() && radio.uplink_lost(id, k) {
                *c = None;
            }
        }
        clock.lap(Stage::Driver);
        world.step_laps(&commands, clock);
        for r in world.take_refills() {
            controllers.report(WorldEvent::Refill {
                id: r.agent,
                base: r.base,
                tick: r.tick,
                sim_time_s: r.sim_time_s,
            });
        }
        recorder.record(world, closed.misses.len() as u64)?;
        clock.lap(Stage::Record);
        clock.tick_done();
        Ok(())
    }

    /// Where the ticks driven so far spent their wall time, by stage.
    pub fn tick_cost(&self) -> firefleet_common::rundir::TickCost {
        self.pace.clock.cost()
    }

    /// Ends a drive: the last snapshot, the files flushed, the refusals not yet reported.
    /// Returns how the run ended and what its checkpoints cost.
    pub fn end_drive<C: Controllers>(
        &mut self,
        controllers: &mut C,
    ) -> Result<(EndReason, CheckpointStats), C::Error> {
        // A stopped run is resumed from its last checkpoint (taken at a tick's top, the one
        // point a run can continue from); what ran after it is run again, the files cut back
        // to it.
        self.recorder.snapshot(&self.world)?;
        self.recorder.flush()?;
        report_refusals(controllers, &mut self.lockstep, self.world.sim_time_s());
        Ok((record::end_reason(&self.world), self.pace.stats))
    }
}

/// A drive's own variables between ticks: what its checkpoints cost, its pacing, its
/// progress reports.
#[derive(Clone, Copy, Debug)]
struct Pace {
    stats: CheckpointStats,
    /// The restored tick, whose fault steps were performed before its checkpoint.
    restored_tick: Option<u64>,
    wall0: Instant,
    sim0: f64,
    next_progress_s: f64,
    /// Where the ticks' wall time went, by stage.
    clock: StageClock,
}

impl Default for Pace {
    fn default() -> Self {
        Pace {
            stats: CheckpointStats::default(),
            restored_tick: None,
            wall0: Instant::now(),
            sim0: 0.0,
            next_progress_s: 0.0,
            clock: StageClock::default(),
        }
    }
}

/// Writes a checkpoint of the run as it stands (the top of tick `world.tick()`).
#[allow(clippy::too_many_arguments)]
fn write_checkpoint<C: Controllers>(
    cp: &Checkpointing,
    world: &World,
    timeline: &FaultTimeline,
    radio: &Radio,
    lockstep: &Lockstep,
    recorder: &mut Recorder,
    controllers: &C,
    stats: &mut CheckpointStats,
) -> std::io::Result<()> {
    let t0 = Instant::now();
    let c = CheckpointRef {
        world,
        timeline,
        radio,
        lockstep: lockstep.checkpoint(),
        recorder: recorder.checkpoint()?,
        latency: controllers.latency(),
    };
    stats.last_bytes = checkpoint::write(&cp.path, &cp.digest, &c)?;
    stats.written += 1;
    stats.total_ns += t0.elapsed().as_nanos() as u64;
    Ok(())
}

/// Reports the first refusal of each reason per agent since the last call (each is booked
/// at the tick it came in; `sim_time_s` is that of the tick being driven).
fn report_refusals<C: Controllers>(controllers: &mut C, lockstep: &mut Lockstep, sim_time_s: f64) {
    for r in lockstep.take_first_refusals() {
        controllers.report(WorldEvent::AgentRejected {
            id: r.id,
            reason: r.reason,
            why: r.why,
            tick: r.tick,
            sim_time_s,
        });
    }
}

/// Feeds the restart policy the exits the transport learnt (kills it performed, processes
/// that died on their own, agents lost with their host) and the hosts that came back.
fn after_exits<C: Controllers>(
    controllers: &mut C,
    timeline: &mut FaultTimeline,
    k: u64,
    sim_time_s: f64,
) {
    for e in controllers.take_exits() {
        if let AfterExit::RestartLimit = timeline.on_exit(e.id, e.incarnation, e.exit, k) {
            controllers.report(WorldEvent::RestartLimit {
                id: e.id,
                tick: k,
                sim_time_s,
                max_restarts: timeline.rules().max_restarts,
            });
        }
    }
    for id in controllers.take_hosts_back() {
        timeline.host_back(id, k);
    }
}
