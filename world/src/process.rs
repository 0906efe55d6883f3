//! The world process (`firefleet world`, started by the supervisor): owns the `World` core
//! and drives it in lockstep with the agent processes over iceoryx2.
//!
//! One tick: publish the broadcast for tick k and notify; collect the agents' commands for
//! tick k until every waited-for agent answered or the deadline passed; step the core.
//!
//! Deadline policy (why fault-free runs stay reproducible): when the deadline passes with
//! answers missing, the world looks at each missing agent's scheduler state in
//! `/proc/PID/stat`. An agent that is runnable (`R`) is merely slow — the machine is busy —
//! and is waited for longer, up to [`SLOW_AGENT_CAP_FACTOR`] deadlines. An agent that is
//! stopped (SIGSTOP), sleeping with the broadcast pending (hung), a zombie, or gone misses the
//! tick: its vehicle gets the failsafe brake, the miss is counted, and it is no longer waited
//! for (so one hung agent costs one deadline, not one per tick) until a command from it
//! arrives again. A dead agent is reported by the supervisor the moment it reaps it, and
//! is not waited for at all.
//!
//! The world never blocks on an agent: every port has safe overflow on, and every wait has a
//! timeout. Status lines for the supervisor go to stdout (`ready`, `started`, `t`, `miss`,
//! `rejoin`, `done`); diagnostics go to stderr.

use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use firefleet_common::agent_to_world::{
    AgentToWorld, SUP_AGENT_DOWN, SUP_RESUME, SUP_STOP, SupervisorToWorld,
};
use firefleet_common::ipc::{self as ffipc, HELLO_TICK};
use firefleet_common::limits::MAX_BROADCAST_CELLS;
use firefleet_common::world_to_agent::WorldToAgentHeader;
use firefleet_common::{CellIndex, Control, Scenario};

use crate::latency::LinkHistograms;
use crate::record::{Recorder, WORLD_JSON, WorldOutcome};
use crate::sim::World;

/// A runnable-but-late agent is waited for at most this many deadlines.
pub const SLOW_AGENT_CAP_FACTOR: u32 = 20;

/// Bound on drain rounds per wake-up (a flooding agent cannot keep the world draining).
pub const MAX_DRAIN_ROUNDS: usize = 64;

/// Spare subscriber/publisher slots beyond the agent count, for restarted agents whose dead
/// predecessor's port is not cleaned yet.
pub const SPARE_PORTS: usize = 8;

#[derive(Clone, Debug)]
pub struct WorldArgs {
    pub run_id: String,
    pub scenario: PathBuf,
    pub out_dir: PathBuf,
    pub tick_deadline_ms: u64,
    /// Sim seconds per wall second; `None`: as fast as lockstep allows.
    pub realtime_factor: Option<f64>,
    /// How long to wait for every agent's hello.
    pub startup_timeout_s: f64,
    /// Sim times (sorted) at which the world pauses before the next broadcast, prints
    /// `at TICK SIM_S` and waits for the supervisor's resume: faults land before a fixed tick.
    pub pause_at_s: Vec<f64>,
    /// (bench) Broadcast this many synthetic burning cells each tick instead of the fire's
    /// own: a fixed load of known size for `firefleet bench`.
    pub synthetic_cells: Option<usize>,
}

/// Longest a pause for the supervisor may last before the world goes on by itself.
pub const PAUSE_TIMEOUT: Duration = Duration::from_secs(10);

#[derive(Debug, thiserror::Error)]
pub enum WorldProcessError {
    #[error("scenario: {0}")]
    Scenario(#[from] firefleet_common::ScenarioError),
    #[error("world: {0}")]
    World(#[from] crate::sim::WorldError),
    #[error("iceoryx2: {0}")]
    Ipc(String),
    #[error("writing the run's files: {0}")]
    Io(#[from] std::io::Error),
    #[error("only {connected} of {agents} agents connected within {timeout_s} s")]
    Startup {
        connected: usize,
        agents: usize,
        timeout_s: f64,
    },
}

fn ipc_err(what: &str) -> impl Fn(&dyn std::fmt::Debug) -> WorldProcessError + '_ {
    move |e| WorldProcessError::Ipc(format!("{what}: {e:?}"))
}

macro_rules! ipc {
    ($what:expr, $e:expr) => {
        $e.map_err(|e| ipc_err($what)(&e))?
    };
}

/// One agent as the world sees it.
#[derive(Clone, Copy, Debug, Default)]
struct Slot {
    pid: u32,
    incarnation: u32,
    /// Its process exists as far as the world knows (hello seen, no "down" since).
    connected: bool,
    /// The supervisor reported its process gone (start-up stops waiting for its hello).
    gone: bool,
    /// Lockstep member: the world waits for its command each tick.
    waited: bool,
    /// This tick's accepted command.
    cmd: Option<Control>,
    answered: bool,
}

/// Status line to the supervisor; stdout is a pipe the supervisor reads line by line.
fn status(line: std::fmt::Arguments) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

pub fn run(args: &WorldArgs) -> Result<WorldOutcome, WorldProcessError> {
    let sc = Scenario::from_file(&args.scenario)?;
    let mut world = World::new(&sc)?;
    let n = sc.agents;
    let cfg =
        ffipc::config(&args.run_id, false).map_err(|e| WorldProcessError::Ipc(e.to_string()))?;
    let node = ipc!(
        "node",
        NodeBuilder::new()
            .name(&ipc!("node name", NodeName::new(ffipc::world_node_name())))
            .config(&cfg)
            .create::<ipc::Service>()
    );
    let ports = n + SPARE_PORTS;
    let nodes = n + 2 * SPARE_PORTS;
    let name = |s: &str| ServiceName::new(s).map_err(|e| ipc_err("service name")(&e));

    let bc_svc = ipc!(
        "broadcast service",
        node.service_builder(&name(ffipc::SVC_BROADCAST)?)
            .publish_subscribe::<[CellIndex]>()
            .user_header::<WorldToAgentHeader>()
            .max_publishers(1)
            .max_subscribers(ports)
            .max_nodes(nodes)
            .history_size(0)
            .subscriber_max_buffer_size(1)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(true)
            .create()
    );
    let synthetic = args.synthetic_cells.map(synthetic_cells);
    let max_cells = match &synthetic {
        Some(c) => c.len().clamp(1, MAX_BROADCAST_CELLS),
        None => (sc.grid_cols() * sc.grid_rows()).clamp(1, MAX_BROADCAST_CELLS),
    };
    let bc_pub = ipc!(
        "broadcast publisher",
        bc_svc
            .publisher_builder()
            .initial_max_slice_len(max_cells)
            .create()
    );
    let bc_ev = ipc!(
        "broadcast event",
        node.service_builder(&name(ffipc::SVC_BROADCAST_EVENT)?)
            .event()
            .max_notifiers(1)
            .max_listeners(ports)
            .max_nodes(nodes)
            .create()
    );
    let bc_notifier = ipc!("broadcast notifier", bc_ev.notifier_builder().create());
    let cmd_svc = ipc!(
        "command service",
        node.service_builder(&name(ffipc::SVC_COMMAND)?)
            .publish_subscribe::<AgentToWorld>()
            .max_publishers(ports)
            .max_subscribers(1)
            .max_nodes(nodes)
            .history_size(0)
            .subscriber_max_buffer_size(4)
            .enable_safe_overflow(true)
            .create()
    );
    let cmd_sub = ipc!("command subscriber", cmd_svc.subscriber_builder().create());
    let cmd_ev = ipc!(
        "command event",
        node.service_builder(&name(ffipc::SVC_COMMAND_EVENT)?)
            .event()
            .max_notifiers(ports + 1)
            .max_listeners(1)
            .max_nodes(nodes)
            .create()
    );
    let cmd_listener = ipc!("command listener", cmd_ev.listener_builder().create());
    let sup_svc = ipc!(
        "supervisor service",
        node.service_builder(&name(ffipc::SVC_SUPERVISOR)?)
            .publish_subscribe::<SupervisorToWorld>()
            .max_publishers(2)
            .max_subscribers(1)
            .max_nodes(nodes)
            .history_size(0)
            .subscriber_max_buffer_size(64)
            .enable_safe_overflow(true)
            .create()
    );
    let sup_sub = ipc!(
        "supervisor subscriber",
        sup_svc.subscriber_builder().create()
    );
    let waitset = ipc!("waitset", WaitSetBuilder::new().create::<ipc::Service>());
    let _guard = ipc!("waitset attach", waitset.attach_notification(&cmd_listener));
    let io = Io {
        waitset: &waitset,
        listener: &cmd_listener,
        cmds: &cmd_sub,
        sup: &sup_sub,
    };

    status(format_args!("ready"));

    // Every agent says hello before the first tick.
    let mut slots = vec![Slot::default(); n];
    let mut stop = false;
    let t0 = Instant::now();
    let startup = Duration::from_secs_f64(args.startup_timeout_s);
    let mut counters = Counters::default();
    while slots.iter().any(|s| !s.connected && !s.gone) && !stop {
        let Some(left) = startup.checked_sub(t0.elapsed()) else {
            return Err(WorldProcessError::Startup {
                connected: slots.iter().filter(|s| s.connected).count(),
                agents: n,
                timeout_s: args.startup_timeout_s,
            });
        };
        stop |= io.wait(left.min(Duration::from_millis(100)))?;
        stop |= io.drain(&mut slots, &mut world, u64::MAX, None, &mut counters)?;
    }
    for s in &mut slots {
        s.waited = s.connected;
    }
    status(format_args!("started"));

    let mut rec = Recorder::create(&args.out_dir)?;
    rec.record(&world, 0)?;
    let mut hist = LinkHistograms::new();
    let deadline = Duration::from_millis(args.tick_deadline_ms.max(1));
    let wall0 = Instant::now();
    let mut header = Box::<WorldToAgentHeader>::default();
    let mut next_status_s = 0.0;
    let mut pauses = args.pause_at_s.iter().copied().peekable();
    while !world.is_done() && !stop {
        let k = world.tick();
        if let Some(f) = args.realtime_factor {
            let due = Duration::from_secs_f64(world.sim_time_s() / f);
            if let Some(wait) = due.checked_sub(wall0.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        if world.sim_time_s() >= next_status_s {
            rec.flush()?;
            status(format_args!("t {k} {:.3}", world.sim_time_s()));
            next_status_s = world.sim_time_s().floor() + 1.0;
        }
        if pauses.peek().is_some_and(|t| world.sim_time_s() >= *t) {
            while pauses.peek().is_some_and(|t| world.sim_time_s() >= *t) {
                pauses.next();
            }
            rec.flush()?;
            counters.resumed = false;
            status(format_args!("at {k} {:.3}", world.sim_time_s()));
            let until = Instant::now() + PAUSE_TIMEOUT;
            while !counters.resumed && !stop {
                let Some(left) = until.checked_duration_since(Instant::now()) else {
                    eprintln!(
                        "firefleet world: no resume from the supervisor within {PAUSE_TIMEOUT:?}; going on"
                    );
                    break;
                };
                stop |= io.wait(left)?;
                stop |= io.drain(&mut slots, &mut world, k, None, &mut counters)?;
            }
            if stop {
                break;
            }
        }
        for s in &mut slots {
            s.cmd = None;
            s.answered = false;
        }
        // The tick's latency runs from here (before the loan) to the last command in.
        let t_pub = Instant::now();
        fill_header(&mut header, &world, false);
        let cells = synthetic.as_deref().unwrap_or(world.burning());
        let published_ns = publish(&bc_pub, &mut header, cells)?;
        ipc!("notify", bc_notifier.notify());
        // Collect until every waited-for agent answered, or the deadline (see module doc).
        let mut wait_until = t_pub + deadline;
        let cap = t_pub + deadline * SLOW_AGENT_CAP_FACTOR;
        loop {
            stop |= io.drain(
                &mut slots,
                &mut world,
                k,
                Some((published_ns, &mut hist)),
                &mut counters,
            )?;
            if stop || slots.iter().all(|s| !s.waited || s.answered) {
                if slots.iter().any(|s| s.waited) {
                    LinkHistograms::record_ns(&mut hist.tick, t_pub.elapsed().as_nanos() as u64);
                }
                break;
            }
            let now = Instant::now();
            if now >= wait_until {
                let slow: Vec<bool> = slots
                    .iter()
                    .map(|s| s.waited && !s.answered && is_runnable(s.pid))
                    .collect();
                if slow.iter().any(|x| *x) && now < cap {
                    wait_until = (now + deadline).min(cap);
                    continue;
                }
                for (id, s) in slots.iter_mut().enumerate() {
                    if s.waited && !s.answered {
                        s.waited = false;
                        counters.deadline_misses += 1;
                        counters.misses_this_tick += 1;
                        world.set_alive(id, false);
                        status(format_args!("miss {id} {k} {:.3}", world.sim_time_s()));
                    }
                }
                break;
            }
            stop |= io.wait(wait_until - now)?;
        }
        if stop {
            break;
        }
        let cmds: Vec<Option<Control>> = slots.iter().map(|s| s.cmd).collect();
        world.step(&cmds);
        rec.record(&world, counters.misses_this_tick)?;
        counters.misses_this_tick = 0;
    }
    // Tell the supervisor first (agents exiting from now on are the run ending, not
    // failures), then the agents; they exit cleanly.
    status(format_args!("ending"));
    fill_header(&mut header, &world, true);
    let _ = publish(&bc_pub, &mut header, &[]);
    let _ = bc_notifier.notify();
    rec.snapshot(&world)?;
    rec.finish()?;
    let mut outcome = WorldOutcome::from_world(&world, counters.deadline_misses, counters.rejected);
    outcome.late_commands = counters.late;
    outcome.latency_us = Some(hist.summary());
    outcome.write(&args.out_dir.join(WORLD_JSON))?;
    status(format_args!(
        "done {}",
        if outcome.completed {
            "completed"
        } else {
            "stopped"
        }
    ));
    Ok(outcome)
}

#[derive(Default)]
struct Counters {
    deadline_misses: u64,
    misses_this_tick: u64,
    rejected: u64,
    late: u64,
    resumed: bool,
}

struct Io<'a> {
    waitset: &'a WaitSet<ipc::Service>,
    listener: &'a Listener<ipc::Service>,
    cmds: &'a Subscriber<ipc::Service, AgentToWorld, ()>,
    sup: &'a Subscriber<ipc::Service, SupervisorToWorld, ()>,
}

impl Io<'_> {
    /// Waits for a command/supervisor notification or the timeout; true on SIGTERM/SIGINT.
    fn wait(&self, timeout: Duration) -> Result<bool, WorldProcessError> {
        let r = ipc!(
            "wait",
            self.waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
        );
        Ok(r == WaitSetRunResult::TerminationRequest)
    }

    /// Takes every pending notification, supervisor message and command. Returns true when
    /// the supervisor asked the run to stop. `tick == u64::MAX`: start-up, only hellos count.
    ///
    /// It returns only after a `try_wait` that found no event, then receiving once more.
    /// iceoryx2 0.10's listener can lose a wake-up: a notify that lands between its reset of
    /// the "notified" flag and its emptying of the socket leaves the flag set with no datagram,
    /// and the next notifiers, seeing the flag, send none, so a WaitSet would sleep through
    /// them. A `try_wait` that finds nothing proves the flag is clear before we sleep.
    fn drain(
        &self,
        slots: &mut [Slot],
        world: &mut World,
        tick: u64,
        mut lat: Option<(u64, &mut LinkHistograms)>,
        c: &mut Counters,
    ) -> Result<bool, WorldProcessError> {
        let mut stop = false;
        for _ in 0..MAX_DRAIN_ROUNDS {
            // Events first, then samples: a command sent before its notify is always seen.
            let events = ipc!("listener", self.listener.try_wait(|_| {}));
            stop |= self.receive(
                slots,
                world,
                tick,
                lat.as_mut().map(|(p, h)| (*p, &mut **h)),
                c,
            )?;
            if events == 0 {
                break;
            }
        }
        Ok(stop)
    }

    fn receive(
        &self,
        slots: &mut [Slot],
        world: &mut World,
        tick: u64,
        mut lat: Option<(u64, &mut LinkHistograms)>,
        c: &mut Counters,
    ) -> Result<bool, WorldProcessError> {
        let mut stop = false;
        while let Some(m) = ipc!("supervisor receive", self.sup.receive()) {
            let m = *m.payload();
            let id = m.agent_id as usize;
            match m.kind {
                SUP_STOP => stop = true,
                SUP_RESUME => c.resumed = true,
                SUP_AGENT_DOWN if id < slots.len() && m.incarnation >= slots[id].incarnation => {
                    slots[id].connected = false;
                    slots[id].gone = true;
                    slots[id].waited = false;
                    world.set_alive(id, false);
                }
                _ => {}
            }
        }
        while let Some(s) = ipc!("command receive", self.cmds.receive()) {
            let m = *s.payload();
            let recv_ns = ffipc::monotonic_ns();
            let id = m.agent_id as usize;
            let Some(slot) = slots.get_mut(id) else {
                c.rejected += 1;
                continue;
            };
            if m.tick == HELLO_TICK {
                if m.incarnation >= slot.incarnation {
                    slot.pid = m.pid;
                    slot.incarnation = m.incarnation;
                    slot.connected = true;
                    slot.gone = false;
                }
                continue;
            }
            if tick == u64::MAX || m.incarnation != slot.incarnation || m.pid != slot.pid {
                c.late += 1;
                continue;
            }
            if m.tick > tick {
                c.rejected += 1;
                continue;
            }
            if m.tick < tick {
                // Late: it answered a tick the world already left. It is alive again, so
                // wait for it from the next tick on.
                c.late += 1;
                if !slot.waited && slot.connected && m.tick + 1 == tick {
                    slot.waited = true;
                    world.set_alive(id, true);
                    status(format_args!("rejoin {id} {tick} {}", slot.incarnation));
                }
                continue;
            }
            if slot.answered {
                c.rejected += 1; // a second command for one tick
                continue;
            }
            slot.answered = true;
            match world.validate(m.control) {
                Ok(u) => slot.cmd = Some(u),
                Err(_) => c.rejected += 1,
            }
            if !slot.waited {
                slot.waited = true;
                world.set_alive(id, true);
                status(format_args!("rejoin {id} {tick} {}", slot.incarnation));
            }
            if let Some((pub_ns, h)) = lat.as_mut() {
                LinkHistograms::record_ns(
                    &mut h.world_to_agent,
                    m.received_ns.saturating_sub(*pub_ns),
                );
                LinkHistograms::record_ns(
                    &mut h.agent_compute,
                    m.sent_ns.saturating_sub(m.received_ns),
                );
                LinkHistograms::record_ns(&mut h.agent_to_world, recv_ns.saturating_sub(m.sent_ns));
            }
        }
        Ok(stop)
    }
}

fn fill_header(h: &mut WorldToAgentHeader, w: &World, done: bool) {
    h.tick = w.tick();
    h.sim_time_s = w.sim_time_s();
    h.agents = w.vehicles().len() as u32;
    h.done = done as u32;
    for (id, a) in w.alive().iter().enumerate() {
        h.set_alive(id, *a);
    }
    h.front = w.front();
    h.vehicles[..w.vehicles().len()].copy_from_slice(w.vehicles());
}

type BroadcastPublisher =
    iceoryx2::port::publisher::Publisher<ipc::Service, [CellIndex], WorldToAgentHeader>;

/// Loans a sample, writes header and cells, sends; returns the publish timestamp.
fn publish(
    p: &BroadcastPublisher,
    h: &mut WorldToAgentHeader,
    cells: &[CellIndex],
) -> Result<u64, WorldProcessError> {
    let n = cells.len().min(MAX_BROADCAST_CELLS);
    h.cells_truncated = (cells.len() - n) as u64;
    let mut sample = ipc!("loan", p.loan_slice_uninit(n));
    *sample.user_header_mut() = *h;
    let mut sample = sample.write_from_slice(&cells[..n]);
    // Stamped once the cells are written: the world → agent link is transport only, however
    // large the fire map.
    h.published_ns = ffipc::monotonic_ns();
    sample.user_header_mut().published_ns = h.published_ns;
    ipc!("send", sample.send());
    Ok(h.published_ns)
}

/// True if the process is running or runnable (state `R`, or `D`: in the kernel).
fn is_runnable(pid: u32) -> bool {
    if pid == 0 {
        return false;
    }
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    // Format: "pid (comm) S ..."; comm may contain spaces and parentheses: take the last ')'.
    stat.rfind(')')
        .and_then(|i| stat[i + 1..].split_whitespace().next())
        .is_some_and(|st| st == "R" || st == "D")
}

/// `n` synthetic burning cells: a square block from the origin, row by row (the world's own
/// fire is not involved; only the agents' load and the broadcast's size matter).
fn synthetic_cells(n: usize) -> Vec<CellIndex> {
    let n = n.min(MAX_BROADCAST_CELLS);
    let side = (n as f64).sqrt().ceil().max(1.0) as usize;
    (0..n)
        .map(|i| CellIndex {
            ix: (i % side) as u32,
            iy: (i / side) as u32,
        })
        .collect()
}
