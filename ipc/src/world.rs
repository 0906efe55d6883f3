//! The world process (`firefleet world`, started by the supervisor): owns the `World` core
//! and drives it with the one tick driver (`firefleet_world::driver`) over iceoryx2.
//!
//! Its whole configuration is one [`WorldConfig`], handed over once in the
//! `FIREFLEET_WORLD_CONFIG` environment variable (JSON) and read once. It reports to the
//! supervisor with [`WorldEvent`] lines on stdout (a pipe), and hears from it on the
//! supervisor's own service ([`SupervisorCommand`]).
//!
//! The world never blocks on an agent: every port has safe overflow on, every wait has a
//! timeout, and every receive loop is bounded per call ([`MAX_MESSAGES_PER_DRAIN`]) and checks
//! the stop flag, so a flooding sender cannot hold the world.

use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::Service;
use iceoryx2::waitset::WaitSetRunResult;
use serde::{Deserialize, Serialize};

use crate::namespace::{self as ffipc, RunIpc};
use crate::wake::{self, DeadlineAlarm, semaphore};
use firefleet_common::agent_to_world::AgentToWorld;
use firefleet_common::clock::Nanos;
use firefleet_common::limits::{MAX_BROADCAST_CELLS, REMOTE_PID_BASE};
use firefleet_common::relay_to_world::RelayToWorld;
use firefleet_common::rundir::CheckpointCost;
use firefleet_common::rundir::EndReason;
use firefleet_common::supervisor_to_world::{SupervisorCommand, SupervisorToWorld};
use firefleet_common::wake::Wake;
use firefleet_common::world_to_agent::{HeardVehicle, ViewsHeader, WorldToAgentHeader};
use firefleet_common::world_to_supervisor::{AgentStatus, ProcessAction, WorldEvent};
use firefleet_common::{CellIndex, PROTOCOL_VERSION, Scenario};

use firefleet_world::driver::{
    AgentLink, Begin, BeginError, Closed, Exit, ProcessControl, RunSpec, Start,
};
use firefleet_world::faults::FaultPlan;
use firefleet_world::latency::LinkHistograms;
use firefleet_world::lockstep::{Deadlines, Heard, Lockstep, Probe, ProcState, Verdict};
use firefleet_world::radio::Radio;
use firefleet_world::record;
use firefleet_world::sim::World;

/// The environment variable that carries a [`WorldConfig`].
pub const WORLD_CONFIG_ENV: &str = "FIREFLEET_WORLD_CONFIG";

/// Spare subscriber/publisher slots beyond the agent count, for restarted agents whose dead
/// predecessor's port is not cleaned yet.
pub const SPARE_PORTS: usize = 8;

/// Upper bound on messages taken from one port per drain call: a flooding agent gets the
/// world's attention at most this long before the world checks its deadline and stop flag.
pub const MAX_MESSAGES_PER_DRAIN: usize = 4 * firefleet_common::MAX_AGENTS + 64;

/// Bound on `try_wait` rounds per drain (the lost-wake-up guard below).
pub const MAX_DRAIN_ROUNDS: usize = 64;

/// Longest the world holds for the supervisor to perform process actions.
pub const ACT_TIMEOUT: Duration = Duration::from_secs(30);

/// The world process's whole configuration, written once by the supervisor.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct WorldConfig {
    pub protocol_version: u32,
    pub ipc: RunIpc,
    /// The resolved scenario (parsed once, by the parent).
    pub scenario: Scenario,
    pub out_dir: PathBuf,
    /// Per-tick deadline for the agents' commands.
    pub tick_deadline_ms: u64,
    /// How long a planned rejoin (restart, end of a hang) may take before it is reported as
    /// failed.
    pub rejoin_timeout_s: f64,
    /// Sim seconds per wall second; `None`: as fast as lockstep allows.
    pub realtime_factor: Option<f64>,
    /// How long to wait for every agent's hello at start-up; the run goes on without those
    /// that did not attach by then.
    pub startup_timeout_s: f64,
    /// The fault plan (validated); the world expands it and runs its timeline.
    pub faults: FaultPlan,
    /// (bench) Broadcast this many synthetic burning cells each tick instead of the fire's
    /// own: a fixed load of known size for `firefleet bench`.
    pub synthetic_cells: Option<usize>,
    /// Checkpoint every this many sim seconds (and before each fault); `None`: never.
    pub checkpoint_every_s: Option<f64>,
    /// Start from `out_dir`'s checkpoint instead of tick 0 (a world restored after its
    /// predecessor died, or a resumed run).
    pub restore: bool,
    /// This world's incarnation (0, then +1 per restore): the broadcast's `epoch`.
    pub epoch: u32,
    /// How the run's processes wake each other (`crate::wake`; `Wake::SWARM`): datagram
    /// (WaitSets, the default) or semaphore (the world `blocking_wait`s on its command
    /// listener, which the supervisor notifies too, its deadline from a [`DeadlineAlarm`]).
    #[serde(default)]
    pub wake: Wake,
    /// How many other hosts fly some of the agents (`crate::hosts`): their messages come
    /// through a relay service, and their processes' states are not in this host's `/proc`.
    #[serde(default)]
    pub hosts: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum WorldProcessError {
    #[error("config: {0}")]
    Config(String),
    #[error("world: {0}")]
    World(#[from] firefleet_world::sim::WorldError),
    #[error("{0}")]
    Begin(#[from] BeginError),
    #[error("iceoryx2: {0}")]
    Ipc(String),
    #[error("writing the run's files: {0}")]
    Io(#[from] std::io::Error),
    #[error(
        "the supervisor reported only some of {agents} agent processes within {timeout_s} s ({attached} attached)"
    )]
    Startup {
        attached: usize,
        agents: usize,
        timeout_s: f64,
    },
    #[error(
        "the supervisor did not perform the process actions before tick {tick} within {ACT_TIMEOUT:?}"
    )]
    ActTimeout { tick: u64 },
}

fn ipc_err(what: &str) -> impl Fn(&dyn std::fmt::Debug) -> WorldProcessError + '_ {
    move |e| WorldProcessError::Ipc(format!("{what}: {e:?}"))
}

macro_rules! ipc {
    ($what:expr, $e:expr) => {
        $e.map_err(|e| ipc_err($what)(&e))?
    };
}

impl WorldConfig {
    pub fn from_env() -> Result<Self, WorldProcessError> {
        let text = std::env::var(WORLD_CONFIG_ENV).map_err(|_| {
            WorldProcessError::Config(format!(
                "{WORLD_CONFIG_ENV} is not set: the world role is started by `firefleet run`"
            ))
        })?;
        let c: WorldConfig = serde_json::from_str(&text)
            .map_err(|e| WorldProcessError::Config(format!("{WORLD_CONFIG_ENV}: {e}")))?;
        if c.protocol_version != PROTOCOL_VERSION {
            return Err(WorldProcessError::Config(format!(
                "protocol version {} from the supervisor, this world speaks {PROTOCOL_VERSION}",
                c.protocol_version
            )));
        }
        Ok(c)
    }

    pub fn to_env_value(&self) -> String {
        serde_json::to_string(self).expect("a world config always serialises")
    }
}

/// The world's reports to the supervisor: one JSON line each on stdout.
fn report_line(event: &WorldEvent) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{}", event.to_line());
    let _ = out.flush();
}

/// `/proc/PID/stat`: running or runnable (`R`), or in the kernel (`D`), is slow, not hung.
/// A process on another host (its pid from [`REMOTE_PID_BASE`]) is not in this `/proc`: it is
/// slow unless the fault timeline has it hung (`remote_hung`), since the world cannot tell
/// a slow network from a sleeping process there (`docs/hosts.md`).
pub struct ProcProbe<'a> {
    pub remote_hung: &'a [u32],
}

impl Probe for ProcProbe<'_> {
    fn state(&self, pid: u32) -> ProcState {
        if pid >= REMOTE_PID_BASE {
            return if self.remote_hung.contains(&pid) {
                ProcState::NotRunning
            } else {
                ProcState::Runnable
            };
        }
        if pid == 0 {
            return ProcState::NotRunning;
        }
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            return ProcState::NotRunning;
        };
        // "pid (comm) S ...": comm may contain spaces and parentheses: take the last ')'.
        let running = stat
            .rfind(')')
            .and_then(|i| stat[i + 1..].split_whitespace().next())
            .is_some_and(|st| st == "R" || st == "D");
        if running {
            ProcState::Runnable
        } else {
            ProcState::NotRunning
        }
    }
}

type BroadcastPublisher<S> = Publisher<S, [CellIndex], WorldToAgentHeader>;
type ViewsPublisher<S> = Publisher<S, [HeardVehicle], ViewsHeader>;

/// The broadcast's first data segment holds slices of this many cells (or the terrain's
/// cell count, if smaller); it grows by powers of two as the fire does. Sizing it by the
/// terrain up front cost 873 MB of sparse `/dev/shm` for 4 agents on a 2048² grid.
pub const INITIAL_BROADCAST_CELLS: usize = 4096;

/// Free bytes of the file system behind `/dev/shm` (`None` if it cannot be read).
fn shm_free_bytes() -> Option<u64> {
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: a NUL-terminated path and a valid out-pointer.
    let r = unsafe { libc::statvfs(c"/dev/shm".as_ptr(), &mut st) };
    (r == 0).then(|| st.f_bavail as u64 * st.f_frsize as u64)
}

/// The broadcast's slice capacity after publishing `n` cells: unchanged if they fit, else
/// the next power of two (what iceoryx2's `PowerOfTwo` strategy allocates) — refused with the
/// numbers if the new segment would not fit in `/dev/shm`'s free space (a full tmpfs would
/// otherwise SIGBUS the world when it writes the sample). `shm_free` is asked only for a
/// growth: a `statvfs` every tick was a system call inside the tick for nothing.
fn broadcast_growth(
    n: usize,
    capacity: usize,
    samples: usize,
    shm_free: impl FnOnce() -> Option<u64>,
) -> Result<usize, String> {
    if n <= capacity {
        return Ok(capacity);
    }
    let cap = n.next_power_of_two().min(MAX_BROADCAST_CELLS);
    let need = (samples * (cap * size_of::<CellIndex>() + size_of::<WorldToAgentHeader>())) as u64;
    match shm_free() {
        Some(free) if need > free => Err(format!(
            "the broadcast of {n} burning cells needs a {} MB shared-memory segment ({samples} \
             samples), and /dev/shm has {} MB free: fewer agents, a coarser terrain.cell_m, or \
             a larger /dev/shm",
            need >> 20,
            free >> 20
        )),
        _ => Ok(cap),
    }
}

/// Shared memory the views publisher may preallocate. The worst case iceoryx2 sizes for is
/// every subscriber holding distinct samples (N × 2 × N² entries: 1 GiB at N = 256); an agent
/// copies its row out and releases the sample at once, so only the current and previous
/// tick's samples (and one per agent caught mid-copy) are ever live.
pub const VIEWS_SEGMENT_BUDGET_BYTES: usize = 64 << 20;
/// The fewest views samples preallocated, whatever their size.
pub const MIN_VIEWS_SAMPLES: usize = 16;

/// What publishes the agents' broadcast (and views) on a host: the world, or, for the agents
/// of another host, that host's daemon (`crate::hosts`). Services are sized for `agents`
/// plus spares, in one place.
pub(crate) struct Broadcaster<S: Service> {
    broadcast: BroadcastPublisher<S>,
    /// The slice length the broadcast's data segment holds now, and how many samples a
    /// segment has: a growth is checked against `/dev/shm` before iceoryx2 makes it, so an
    /// oversized fire is a clear error, not a SIGBUS on a full tmpfs.
    broadcast_capacity: std::cell::Cell<usize>,
    broadcast_samples: usize,
    broadcast_notifier: Notifier<S>,
    /// Only when the radio is not perfect.
    views: Option<ViewsPublisher<S>>,
}

/// What hears the agents' messages on a host (the world, or another host's daemon).
pub(crate) struct CommandInbox<S: Service> {
    pub(crate) commands: Subscriber<S, AgentToWorld, ()>,
    pub(crate) listener: Listener<S>,
}

/// Ports and nodes per service: the agents' and spares for restarted agents whose dead
/// predecessor's port is not cleaned yet.
fn sizing(agents: usize) -> (usize, usize) {
    (agents + SPARE_PORTS, agents + 2 * SPARE_PORTS)
}

fn service_name(s: &str) -> Result<ServiceName, WorldProcessError> {
    ServiceName::new(s).map_err(|e| ipc_err("service name")(&e))
}

impl<S: Service> Broadcaster<S> {
    /// Opens (a restored world finds them still there: the agents keep them open) or creates
    /// the broadcast, its event and, with `views`, the views service, for `agents` agents and
    /// fires of up to `max_cells` burning cells.
    pub(crate) fn open(
        node: &Node<S>,
        agents: usize,
        max_cells: usize,
        views: bool,
    ) -> Result<Self, WorldProcessError> {
        let (ports, nodes) = sizing(agents);
        let bc_svc = ipc!(
            "broadcast service",
            node.service_builder(&service_name(ffipc::SVC_BROADCAST)?)
                .publish_subscribe::<[CellIndex]>()
                .user_header::<WorldToAgentHeader>()
                .max_publishers(1)
                .max_subscribers(ports)
                .max_nodes(nodes)
                .history_size(0)
                .subscriber_max_buffer_size(1)
                // Two: an agent keeps the newest sample while it receives the next one.
                .subscriber_max_borrowed_samples(2)
                .enable_safe_overflow(true)
                .open_or_create()
        );
        let initial_cells = max_cells.min(INITIAL_BROADCAST_CELLS);
        let broadcast = ipc!(
            "broadcast publisher",
            bc_svc
                .publisher_builder()
                .initial_max_slice_len(initial_cells)
                .allocation_strategy(AllocationStrategy::PowerOfTwo)
                .create()
        );
        let bc_ev = ipc!(
            "broadcast event",
            node.service_builder(&service_name(ffipc::SVC_BROADCAST_EVENT)?)
                .event()
                .event_id_max_value(ffipc::EVENT_ID_MAX)
                .max_notifiers(1)
                .max_listeners(ports)
                .max_nodes(nodes)
                .open_or_create()
        );
        let broadcast_notifier = ipc!("broadcast notifier", bc_ev.notifier_builder().create());
        let views = if views {
            let entries = (agents * agents).max(1);
            let sample_bytes = entries * size_of::<HeardVehicle>();
            let budget = (VIEWS_SEGMENT_BUDGET_BYTES / sample_bytes).max(MIN_VIEWS_SAMPLES);
            let svc = ipc!(
                "views service",
                node.service_builder(&service_name(ffipc::SVC_VIEWS)?)
                    .publish_subscribe::<[HeardVehicle]>()
                    .user_header::<ViewsHeader>()
                    .max_publishers(1)
                    .max_subscribers(ports)
                    .max_nodes(nodes)
                    .history_size(0)
                    .subscriber_max_buffer_size(1)
                    .subscriber_max_borrowed_samples(1)
                    .enable_safe_overflow(true)
                    .open_or_create()
            );
            Some(ipc!(
                "views publisher",
                svc.publisher_builder()
                    .initial_max_slice_len(entries)
                    .override_sample_preallocation(move |worst| worst.min(budget))
                    .create()
            ))
        } else {
            None
        };
        Ok(Broadcaster {
            broadcast,
            broadcast_capacity: std::cell::Cell::new(initial_cells),
            // iceoryx2's worst case: every subscriber buffering one and borrowing two, one loaned.
            broadcast_samples: ports * 3 + 1,
            broadcast_notifier,
            views,
        })
    }

    /// What each UAV heard this tick, sent (not yet notified) ahead of the broadcast of the
    /// same tick: an agent woken by the broadcast finds its views already delivered.
    pub(crate) fn publish_views(
        &self,
        h: ViewsHeader,
        views: &[HeardVehicle],
    ) -> Result<(), WorldProcessError> {
        let Some(p) = &self.views else {
            return Ok(());
        };
        let mut sample = ipc!("views loan", p.loan_slice_uninit(views.len()));
        *sample.user_header_mut() = h;
        ipc!("views send", sample.write_from_slice(views).send());
        Ok(())
    }

    /// Loans a sample, lets `fill` write its header in place (the loan starts it from
    /// `Default`; a header of 14 KB copied through the stack twice a tick was measurable at
    /// N = 10), writes the cells, sends, notifies; returns the publish time.
    pub(crate) fn publish(
        &self,
        fill: impl FnOnce(&mut WorldToAgentHeader),
        cells: &[CellIndex],
    ) -> Result<u64, WorldProcessError> {
        let n = cells.len().min(MAX_BROADCAST_CELLS);
        let cap = broadcast_growth(
            n,
            self.broadcast_capacity.get(),
            self.broadcast_samples,
            shm_free_bytes,
        )
        .map_err(WorldProcessError::Ipc)?;
        self.broadcast_capacity.set(cap);
        let mut sample = ipc!("loan", self.broadcast.loan_slice_uninit(n));
        let h = sample.user_header_mut();
        fill(h);
        h.cells_truncated = (cells.len() - n) as u64;
        let mut sample = sample.write_from_slice(&cells[..n]);
        // Stamped once the cells are written: the world → agent link is transport only,
        // however large the fire map.
        let published_ns = ffipc::monotonic_ns();
        sample.user_header_mut().published_ns = published_ns;
        ipc!("send", sample.send());
        ipc!("notify", self.broadcast_notifier.notify());
        Ok(published_ns)
    }
}

impl<S: Service> CommandInbox<S> {
    /// Opens or creates the command service and its event for `agents` agents, the event
    /// allowing `extra` notifiers (and nodes) beyond the agents' (waking the world's
    /// semaphore listener, the relays of other hosts).
    pub(crate) fn open(
        node: &Node<S>,
        agents: usize,
        extra: usize,
    ) -> Result<Self, WorldProcessError> {
        let (ports, nodes) = sizing(agents);
        let cmd_svc = ipc!(
            "command service",
            node.service_builder(&service_name(ffipc::SVC_COMMAND)?)
                .publish_subscribe::<AgentToWorld>()
                .max_publishers(ports)
                .max_subscribers(1)
                .max_nodes(nodes)
                .history_size(0)
                .subscriber_max_buffer_size(4)
                .enable_safe_overflow(true)
                .open_or_create()
        );
        let commands = ipc!("command subscriber", cmd_svc.subscriber_builder().create());
        let cmd_ev = ipc!(
            "command event",
            node.service_builder(&service_name(ffipc::SVC_COMMAND_EVENT)?)
                .event()
                .event_id_max_value(ffipc::EVENT_ID_MAX)
                .max_notifiers(ports + extra)
                .max_listeners(1)
                .max_nodes(nodes + extra)
                .open_or_create()
        );
        let listener = ipc!("command listener", cmd_ev.listener_builder().create());
        Ok(CommandInbox { commands, listener })
    }
}

/// The world's iceoryx2 endpoints, behind what it does with them.
struct Ports<S: Service> {
    out: Broadcaster<S>,
    inbox: CommandInbox<S>,
    /// Agents on other hosts: their messages, from the relays (`crate::hosts`).
    relay: Option<Subscriber<S, RelayToWorld, ()>>,
    supervisor: Subscriber<S, SupervisorToWorld, ()>,
    supervisor_listener: Listener<S>,
    // Last: the ports above go before their node.
    node: Node<S>,
}

/// Notifiers and nodes the command event allows beyond the agents' on the semaphore path:
/// the supervisor's notifier (it wakes the world there, which has no WaitSet to watch the
/// supervisor's event) and the world's [`DeadlineAlarm`], each with its node.
pub const SEMAPHORE_EXTRA_NOTIFIERS: usize = 2;

/// Relay publishers (and their nodes) the relay service allows per host: one, and one spare
/// for a host's relay restarted before the old one's port is cleaned.
pub const RELAY_PORTS_PER_HOST: usize = 2;

impl<S: Service> Ports<S> {
    fn open(c: &WorldConfig, max_cells: usize, radio: &Radio) -> Result<Self, WorldProcessError> {
        let cfg = c
            .ipc
            .config(false)
            .map_err(|e| WorldProcessError::Ipc(e.to_string()))?;
        // The world's node cleans up dead nodes on its own (on creation, on every open, on
        // destruction): keep iceoryx2's fallback for a node without details inside the run.
        c.ipc
            .pin_global_config(&cfg)
            .map_err(|e| WorldProcessError::Ipc(e.to_string()))?;
        c.ipc
            .guard_segments()
            .map_err(|e| WorldProcessError::Ipc(e.to_string()))?;
        let node = ipc!(
            "node",
            NodeBuilder::new()
                .name(&ipc!("node name", NodeName::new(ffipc::world_node_name())))
                .config(&cfg)
                // On the semaphore path the world catches SIGTERM itself (wake::install_stop_handler).
                .signal_handling_mode(if c.wake.is_semaphore() {
                    SignalHandlingMode::Disabled
                } else {
                    SignalHandlingMode::HandleTerminationRequests
                })
                .create::<S>()
        );
        let n = c.scenario.agents;
        let out = Broadcaster::open(&node, n, max_cells, !radio.is_perfect())?;
        let relays = c.hosts * RELAY_PORTS_PER_HOST;
        let extra = if c.wake.is_semaphore() {
            SEMAPHORE_EXTRA_NOTIFIERS
        } else {
            0
        } + relays;
        let inbox = CommandInbox::open(&node, n, extra)?;
        let relay = if c.hosts > 0 {
            let svc = ipc!(
                "relay service",
                node.service_builder(&service_name(ffipc::SVC_RELAY)?)
                    .publish_subscribe::<RelayToWorld>()
                    .max_publishers(relays)
                    .max_subscribers(1)
                    .max_nodes(relays + 1)
                    .history_size(0)
                    // A host's batch of a tick at once, and room for a flooding agent's.
                    .subscriber_max_buffer_size(4 * n.max(1))
                    .enable_safe_overflow(true)
                    .open_or_create()
            );
            Some(ipc!("relay subscriber", svc.subscriber_builder().create()))
        } else {
            None
        };
        // The supervisor created its two services (one publisher, one subscriber: ours).
        let sup_svc = ipc!(
            "supervisor service",
            node.service_builder(&service_name(ffipc::SVC_SUPERVISOR)?)
                .publish_subscribe::<SupervisorToWorld>()
                .open()
        );
        let supervisor = ipc!(
            "supervisor subscriber",
            sup_svc.subscriber_builder().create()
        );
        let sup_ev = ipc!(
            "supervisor event",
            node.service_builder(&service_name(ffipc::SVC_SUPERVISOR_EVENT)?)
                .event()
                .open()
        );
        let supervisor_listener = ipc!("supervisor listener", sup_ev.listener_builder().create());
        Ok(Ports {
            out,
            inbox,
            relay,
            supervisor,
            supervisor_listener,
            node,
        })
    }
}

/// Sleeps until a notification or the timeout; true when a stop signal was caught.
type WaitFn<'a> = dyn FnMut(Duration) -> Result<bool, WorldProcessError> + 'a;

/// The world process's transport: iceoryx2 to the agents, the supervisor for processes.
struct IpcControllers<'a, S: Service> {
    ports: &'a Ports<S>,
    /// The wake path's wait: a WaitSet with both listeners attached (datagram), or a
    /// blocking wait on the command listener under a deadline alarm (semaphore).
    wait: &'a mut WaitFn<'a>,
    /// When the current tick's broadcast went out (CLOCK_MONOTONIC ns): the start of every
    /// link latency.
    published_ns: u64,
    /// When the last tick closed (CLOCK_MONOTONIC ns), for `between_ticks`; None after a
    /// restore or an act, whose waits are not the world's own work.
    closed_ns: Option<u64>,
    synthetic: Option<Vec<CellIndex>>,
    tick_deadline: Duration,
    stop: bool,
    exits: Vec<Exit>,
    /// Agents whose host serves the run again (the supervisor's `HostBack`).
    hosts_back: Vec<usize>,
    hist: LinkHistograms,
    resumed: Option<u64>,
    rejoin_timeout: Duration,
    /// Between a restore and the supervisor's resume: announcements rebind restored slots.
    restoring: bool,
    epoch: u32,
    /// For the status the supervisor shows in `firefleet top`: per agent, its last round
    /// trip and its misses; when the last status went out.
    agent_latency_us: Vec<u32>,
    agent_misses: Vec<u64>,
    last_status: Instant,
    /// Pids of the remote agents the fault timeline has hung (their state is not in this
    /// host's `/proc`).
    remote_hung: Vec<u32>,
}

/// How often the world tells the supervisor how each agent is doing (wall time).
pub const STATUS_PERIOD: Duration = Duration::from_millis(250);

impl<S: Service> IpcControllers<'_, S> {
    /// Takes every pending notification, supervisor message and agent message (each port
    /// bounded per call), feeding the slot table. Returns what the agents' messages came to.
    ///
    /// It returns only after a `try_wait` that found no event, then receiving once more:
    /// iceoryx2 0.10's listener can lose a wake-up (a notify that lands between its reset of
    /// the "notified" flag and its emptying of the socket leaves the flag set with no
    /// datagram, and the next notifiers, seeing the flag, send none), so a WaitSet would
    /// sleep through them. A `try_wait` that finds nothing proves the flag clear before we
    /// sleep.
    fn drain(&mut self, lockstep: &mut Lockstep) -> Result<Vec<Heard>, WorldProcessError> {
        let mut heard = Vec::new();
        for _ in 0..MAX_DRAIN_ROUNDS {
            let events = ipc!("listener", self.ports.inbox.listener.try_wait(|_| {}))
                + ipc!("listener", self.ports.supervisor_listener.try_wait(|_| {}));
            self.receive(lockstep, &mut heard)?;
            if events == 0 || self.stop {
                break;
            }
        }
        Ok(heard)
    }

    fn receive(
        &mut self,
        lockstep: &mut Lockstep,
        heard: &mut Vec<Heard>,
    ) -> Result<(), WorldProcessError> {
        for _ in 0..MAX_MESSAGES_PER_DRAIN {
            let Some(m) = ipc!("supervisor receive", self.ports.supervisor.receive()) else {
                break;
            };
            let wire = *m.payload();
            drop(m);
            match SupervisorCommand::try_from(wire) {
                Ok(SupervisorCommand::Stop) => self.stop = true,
                Ok(SupervisorCommand::HostBack { id }) => self.hosts_back.push(id as usize),
                Ok(SupervisorCommand::Resume { tick }) => self.resumed = Some(tick),
                Ok(SupervisorCommand::AgentSpawned {
                    id,
                    incarnation,
                    pid,
                    token,
                    attached,
                }) => {
                    if self.restoring {
                        // A restored slot keeps the checkpoint's state; only its process is new.
                        lockstep.rebind(id as usize, incarnation, pid, token, attached);
                    } else {
                        // A start the timeline planned (or start-up) is held to its tick.
                        lockstep.spawned(id as usize, incarnation, pid, token, true);
                    }
                }
                Ok(SupervisorCommand::AgentExited {
                    id,
                    incarnation,
                    exit,
                }) => {
                    lockstep.exited(id as usize, incarnation);
                    self.exits.push(Exit {
                        id: id as usize,
                        incarnation,
                        exit,
                    });
                }
                Err(e) => eprintln!("firefleet world: ignoring a supervisor message: {e}"),
            }
        }
        for _ in 0..MAX_MESSAGES_PER_DRAIN {
            let Some(s) = ipc!("command receive", self.ports.inbox.commands.receive()) else {
                break;
            };
            let m = *s.payload();
            drop(s);
            self.hear(lockstep, &m, 0, heard);
        }
        if let Some(relay) = &self.ports.relay {
            for _ in 0..MAX_MESSAGES_PER_DRAIN {
                let Some(s) = ipc!("relay receive", relay.receive()) else {
                    break;
                };
                let r = *s.payload();
                drop(s);
                self.hear(lockstep, &r.msg, r.network_ns, heard);
            }
        }
        Ok(())
    }

    /// One agent message into the slot table, and its links into the histograms: the
    /// network's share of a relayed one (`network_ns`, 0 for a local agent) on its own.
    fn hear(
        &mut self,
        lockstep: &mut Lockstep,
        m: &AgentToWorld,
        network_ns: u64,
        heard: &mut Vec<Heard>,
    ) {
        let recv_ns = ffipc::monotonic_ns();
        let h = lockstep.heard(m);
        if let Heard::Command {
            id,
            control: Some(_),
            received_ns,
            sent_ns,
            ..
        } = h
        {
            let pub_ns = self.published_ns;
            if let Some(l) = self.agent_latency_us.get_mut(id) {
                *l = (recv_ns.saturating_sub(pub_ns) / 1000).min(u32::MAX as u64) as u32;
            }
            LinkHistograms::record_ns(
                &mut self.hist.world_to_agent,
                received_ns.saturating_sub(pub_ns),
            );
            LinkHistograms::record_ns(
                &mut self.hist.agent_compute,
                sent_ns.saturating_sub(received_ns),
            );
            LinkHistograms::record_ns(
                &mut self.hist.agent_to_world,
                recv_ns.saturating_sub(sent_ns).saturating_sub(network_ns),
            );
            if network_ns > 0 {
                LinkHistograms::record_ns(&mut self.hist.network, network_ns);
            }
        }
        heard.push(h);
    }

    /// Waits until `deadline` for anything; sets the stop flag on SIGTERM/SIGINT.
    fn wait_until(&mut self, deadline: Nanos) -> Result<(), WorldProcessError> {
        let left = deadline.since(Nanos::monotonic());
        if (self.wait)(left.min(Duration::from_millis(500)))? {
            self.stop = true;
        }
        Ok(())
    }

    /// Writes tick `w.tick()`'s broadcast header into `h`, which starts from `Default` (a
    /// fresh loan): every field not written here stays zero.
    fn fill_header(h: &mut WorldToAgentHeader, epoch: u32, w: &World, done: bool) {
        h.protocol_version = PROTOCOL_VERSION;
        h.epoch = epoch;
        h.tick = w.tick();
        h.sim_time_s = w.sim_time_s();
        h.agents = w.vehicles().len() as u32;
        h.done = done as u32;
        for (id, a) in w.alive().iter().enumerate() {
            h.set_alive(id, *a);
        }
        h.front = w.front();
        h.vehicles[..w.vehicles().len()].copy_from_slice(w.vehicles());
        h.tank_capacity_cells = w.tank_capacity().unwrap_or(0);
        if h.tank_capacity_cells > 0 {
            h.tank_left_cells[..w.tank_left().len()].copy_from_slice(w.tank_left());
        }
    }

    /// At most every [`STATUS_PERIOD`]: how the fire and each agent are doing, for the
    /// supervisor's status file (`firefleet top` reads it). Off the lockstep's hot path:
    /// once per period, not per tick.
    fn status(&mut self, world: &World, lockstep: &Lockstep) {
        if self.last_status.elapsed() < STATUS_PERIOD {
            return;
        }
        self.last_status = Instant::now();
        let agents = (0..lockstep.len())
            .map(|id| AgentStatus {
                id,
                alive: lockstep.is_member(id),
                latency_us: self.agent_latency_us.get(id).copied().unwrap_or(0),
                deadline_misses: self.agent_misses.get(id).copied().unwrap_or(0),
                tank_cells: world
                    .tank_capacity()
                    .and_then(|_| world.tank_left().get(id).copied()),
                refilling: world.refilling(id),
            })
            .collect();
        report_line(&WorldEvent::Status {
            tick: world.tick(),
            sim_time_s: world.sim_time_s(),
            burning_cells: world.burning().len(),
            affected_cells: world.affected_cells(),
            agents,
        });
    }

    /// After a restore or a process action (a kill, a term, a hang the supervisor performs):
    /// until the supervisor says `Resume` for `tick` (after a restore it re-announces or
    /// restarts every agent first).
    fn await_resume(
        &mut self,
        lockstep: &mut Lockstep,
        tick: u64,
    ) -> Result<(), WorldProcessError> {
        let until = Nanos::monotonic() + ACT_TIMEOUT;
        while self.resumed != Some(tick) && !self.stop {
            self.drain(lockstep)?;
            if self.resumed == Some(tick) || self.stop {
                break;
            }
            if Nanos::monotonic() >= until {
                return Err(WorldProcessError::ActTimeout { tick });
            }
            self.wait_until(until)?;
        }
        Ok(())
    }

    /// Start-up: every agent the supervisor started says hello (or dies) before tick 0.
    fn start(
        &mut self,
        lockstep: &mut Lockstep,
        agents: usize,
        timeout: Duration,
    ) -> Result<(), WorldProcessError> {
        let until = Nanos::monotonic() + timeout;
        let mut reported = vec![false; agents];
        loop {
            self.drain(lockstep)?;
            for (id, r) in reported.iter_mut().enumerate() {
                *r |= lockstep.incarnation(id) > 0
                    || lockstep.state(id) != firefleet_world::lockstep::SlotState::Down
                    || self.exits.iter().any(|e| e.id == id);
            }
            if self.stop || (reported.iter().all(|r| *r) && lockstep.unattached() == 0) {
                return Ok(());
            }
            if Nanos::monotonic() >= until {
                if !reported.iter().all(|r| *r) {
                    return Err(WorldProcessError::Startup {
                        attached: (0..agents).filter(|&i| lockstep.is_member(i)).count(),
                        agents,
                        timeout_s: timeout.as_secs_f64(),
                    });
                }
                // Started but silent (a program that never attaches): go on without them.
                for id in 0..agents {
                    if lockstep.state(id) == firefleet_world::lockstep::SlotState::Spawned {
                        report_line(&WorldEvent::NeverAttached { id });
                    }
                }
                return Ok(());
            }
            self.wait_until(until)?;
        }
    }
}

impl<S: Service> ProcessControl for IpcControllers<'_, S> {
    type Error = WorldProcessError;

    fn act(
        &mut self,
        tick: u64,
        sim_time_s: f64,
        actions: &[ProcessAction],
        lockstep: &mut Lockstep,
    ) -> Result<(), WorldProcessError> {
        self.resumed = None;
        self.closed_ns = None;
        report_line(&WorldEvent::Act {
            tick,
            sim_time_s,
            actions: actions.to_vec(),
        });
        self.await_resume(lockstep, tick)?;
        // A remote agent's hang as the timeline has it: the deadline policy's probe for it.
        for a in actions {
            match *a {
                ProcessAction::Stop { id, .. } if lockstep.pid(id) >= REMOTE_PID_BASE => {
                    self.remote_hung.push(lockstep.pid(id))
                }
                ProcessAction::Cont { id, .. } => {
                    let pid = lockstep.pid(id);
                    self.remote_hung.retain(|p| *p != pid);
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn take_exits(&mut self) -> Vec<Exit> {
        std::mem::take(&mut self.exits)
    }

    fn take_hosts_back(&mut self) -> Vec<usize> {
        std::mem::take(&mut self.hosts_back)
    }

    fn report(&mut self, event: WorldEvent) {
        report_line(&event);
    }

    fn stop_requested(&self) -> bool {
        self.stop
    }
}

impl<S: Service> AgentLink for IpcControllers<'_, S> {
    fn attach(&mut self, lockstep: &mut Lockstep) -> Result<Vec<usize>, WorldProcessError> {
        if lockstep.awaiting_hello().is_empty() {
            return Ok(vec![]);
        }
        self.closed_ns = None;
        let until = Nanos::monotonic() + self.rejoin_timeout;
        while !lockstep.awaiting_hello().is_empty() && !self.stop {
            self.drain(lockstep)?;
            if lockstep.awaiting_hello().is_empty() {
                break;
            }
            if Nanos::monotonic() >= until {
                let late = lockstep.awaiting_hello();
                for &id in &late {
                    lockstep.release_hold(id);
                }
                return Ok(late);
            }
            self.wait_until(until)?;
        }
        Ok(vec![])
    }

    fn exchange(
        &mut self,
        world: &World,
        radio: &Radio,
        lockstep: &mut Lockstep,
    ) -> Result<Closed, WorldProcessError> {
        let t_pub = Nanos::monotonic();
        let t_pub_ns = t_pub.0;
        if let Some(closed_ns) = self.closed_ns.take() {
            LinkHistograms::record_ns(&mut self.hist.between_ticks, t_pub_ns - closed_ns);
        }
        self.ports.out.publish_views(
            ViewsHeader {
                tick: world.tick(),
                epoch: self.epoch,
                agents: world.vehicles().len() as u32,
            },
            radio.views(),
        )?;
        let cells: &[CellIndex] = match &self.synthetic {
            Some(c) => c,
            None => world.burning(),
        };
        let epoch = self.epoch;
        self.published_ns = self
            .ports
            .out
            .publish(|h| Self::fill_header(h, epoch, world, false), cells)?;
        let fanned_ns = ffipc::monotonic_ns();
        LinkHistograms::record_ns(
            &mut self.hist.world_publish,
            self.published_ns.saturating_sub(t_pub_ns),
        );
        LinkHistograms::record_ns(
            &mut self.hist.world_fanout,
            fanned_ns.saturating_sub(self.published_ns),
        );
        lockstep.begin_tick(world.tick(), t_pub);
        let mut closed = Closed::default();
        let mut wake = t_pub + self.tick_deadline;
        loop {
            let heard = self.drain(lockstep)?;
            for h in &heard {
                match h {
                    Heard::Command {
                        id, rejoined: true, ..
                    }
                    | Heard::Late { id, rejoined: true } => closed.rejoined.push(*id),
                    _ => {}
                }
            }
            if self.stop {
                return Ok(closed);
            }
            if lockstep.complete() {
                // One stamp ends the tick and starts `between_ticks`: tick + between = period.
                let closed_ns = ffipc::monotonic_ns();
                LinkHistograms::record_ns(&mut self.hist.tick, closed_ns - t_pub_ns);
                self.closed_ns = Some(closed_ns);
                self.status(world, lockstep);
                return Ok(closed);
            }
            let now = Nanos::monotonic();
            if now >= wake {
                let probe = ProcProbe {
                    remote_hung: &self.remote_hung,
                };
                match lockstep.on_deadline(now, &probe) {
                    Verdict::WaitUntil(t) => wake = t,
                    Verdict::Close {
                        misses,
                        rejoin_failures,
                    } => {
                        for &id in &misses {
                            if let Some(m) = self.agent_misses.get_mut(id) {
                                *m += 1;
                            }
                        }
                        closed.misses = misses;
                        closed.rejoin_failures = rejoin_failures;
                        self.closed_ns = Some(ffipc::monotonic_ns());
                        self.status(world, lockstep);
                        return Ok(closed);
                    }
                }
            }
            self.wait_until(wake)?;
        }
    }

    fn latency(&self) -> Option<firefleet_world::latency::HistogramsState> {
        Some(self.hist.checkpoint())
    }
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

/// Runs the world process to its end. The outcome goes to the supervisor in the `Done`
/// event; the exit status is 0 whenever that event was written.
pub fn run(c: &WorldConfig) -> Result<(), WorldProcessError> {
    match c.wake {
        Wake::Datagram => run_on::<ipc::Service>(c),
        Wake::Semaphore => run_on::<semaphore::Service>(c),
        other => Err(WorldProcessError::Config(format!(
            "wake path {other}: only the bench's floor flies it (a run: datagram or semaphore)"
        ))),
    }
}

/// How the world sleeps on a wake path (`crate::wake`).
trait WorldWake: Service {
    /// Sets up the world's wait over `ports` and runs `f` with it.
    fn with_wait<R>(
        ports: &Ports<Self>,
        f: impl FnOnce(&mut WaitFn<'_>) -> Result<R, WorldProcessError>,
    ) -> Result<R, WorldProcessError>;
}

impl WorldWake for ipc::Service {
    /// A WaitSet with both listeners attached; iceoryx2's handler reports SIGTERM/SIGINT.
    fn with_wait<R>(
        ports: &Ports<Self>,
        f: impl FnOnce(&mut WaitFn<'_>) -> Result<R, WorldProcessError>,
    ) -> Result<R, WorldProcessError> {
        let waitset = ipc!("waitset", WaitSetBuilder::new().create::<ipc::Service>());
        let _commands_attached = ipc!(
            "waitset attach",
            waitset.attach_notification(&ports.inbox.listener)
        );
        let _supervisor_attached = ipc!(
            "waitset attach",
            waitset.attach_notification(&ports.supervisor_listener)
        );
        let mut wait = |timeout: Duration| -> Result<bool, WorldProcessError> {
            let r = ipc!(
                "wait",
                waitset
                    .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            );
            Ok(r == WaitSetRunResult::TerminationRequest)
        };
        f(&mut wait)
    }
}

impl WorldWake for semaphore::Service {
    /// A `blocking_wait` (a `sem_wait`) on the command listener, which the agents and the
    /// supervisor notify, and a [`DeadlineAlarm`] that notifies it when the timeout passes.
    /// SIGTERM/SIGINT interrupt the wait (`wake::install_stop_handler`, no `SA_RESTART`); a
    /// signal the alarm thread took instead is seen within the timeout (at most 500 ms).
    fn with_wait<R>(
        ports: &Ports<Self>,
        f: impl FnOnce(&mut WaitFn<'_>) -> Result<R, WorldProcessError>,
    ) -> Result<R, WorldProcessError> {
        wake::install_stop_handler()?;
        let alarm = DeadlineAlarm::start::<semaphore::Service>(
            ports.node.config(),
            ffipc::SVC_COMMAND_EVENT,
            &format!("{}-alarm", ffipc::world_node_name()),
        )
        .map_err(|e| WorldProcessError::Ipc(e.to_string()))?;
        let listener = &ports.inbox.listener;
        let mut wait = |timeout: Duration| -> Result<bool, WorldProcessError> {
            if wake::stop_requested() {
                return Ok(true);
            }
            alarm.arm_in(timeout);
            match listener.blocking_wait(|_| {}) {
                Ok(_) | Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => {
                    Ok(wake::stop_requested())
                }
                Err(e) => Err(ipc_err("wait")(&e)),
            }
        };
        let r = f(&mut wait);
        drop(alarm);
        r
    }
}

fn run_on<S: WorldWake>(c: &WorldConfig) -> Result<(), WorldProcessError> {
    let sc = &c.scenario;
    let rejoin_timeout =
        Duration::try_from_secs_f64(c.rejoin_timeout_s).unwrap_or(Duration::from_secs(3600));
    let mut b = Begin::new(&RunSpec {
        scenario: sc,
        faults: &c.faults,
        out_dir: &c.out_dir,
        files: true,
        restore: c.restore,
        deadlines: Deadlines {
            tick: Duration::from_millis(c.tick_deadline_ms.max(1)),
            rejoin: rejoin_timeout,
        },
        realtime_factor: c.realtime_factor,
        checkpoint_every_s: c.checkpoint_every_s,
        // Before the world's node exists a stop signal has its default action (it ends the
        // process in the pre-burn); the flag covers the semaphore path's handler.
        stop: &wake::stop_requested,
    })?;
    let hist = b
        .latency
        .take()
        .as_ref()
        .map(LinkHistograms::restore)
        .unwrap_or_default();
    let start = b.start;
    let synthetic = c.synthetic_cells.map(synthetic_cells);
    let max_cells = match &synthetic {
        Some(s) => s.len().clamp(1, MAX_BROADCAST_CELLS),
        None => (sc.grid_cols() * sc.grid_rows()).clamp(1, MAX_BROADCAST_CELLS),
    };
    let ports = Ports::<S>::open(c, max_cells, &b.radio)?;
    let r = S::with_wait(&ports, |wait| {
        let mut link = IpcControllers {
            ports: &ports,
            wait,
            published_ns: 0,
            closed_ns: None,
            synthetic,
            tick_deadline: Duration::from_millis(c.tick_deadline_ms.max(1)),
            stop: false,
            exits: Vec::new(),
            hosts_back: Vec::new(),
            hist,
            resumed: None,
            rejoin_timeout,
            restoring: start == Start::Restored,
            epoch: c.epoch,
            agent_latency_us: vec![0; sc.agents],
            agent_misses: vec![0; sc.agents],
            last_status: Instant::now() - STATUS_PERIOD,
            remote_hung: Vec::new(),
        };
        match start {
            Start::Fresh => {
                report_line(&WorldEvent::Ready);
                link.start(
                    &mut b.lockstep,
                    sc.agents,
                    Duration::from_secs_f64(c.startup_timeout_s),
                )?;
            }
            Start::Restored => {
                let agents = b.agents_at_checkpoint();
                let tick = b.world.tick();
                // The supervisor brings each agent's process to what the checkpoint says, then
                // resumes us at the restored tick.
                link.resumed = None;
                report_line(&WorldEvent::Restored {
                    tick,
                    sim_time_s: b.world.sim_time_s(),
                    agents,
                });
                link.await_resume(&mut b.lockstep, tick)?;
                link.restoring = false;
            }
        }
        report_line(&WorldEvent::Started { agents: sc.agents });
        let (end, ck) = b.drive(&mut link)?;
        let tick_cost = b.tick_cost();
        // The checkpoints' cost goes into summary.json (`checkpoints`), not onto the terminal.
        // Tell the supervisor first (agents exiting from now on are the run ending, not
        // failures), then the agents; they exit cleanly.
        let world = &b.world;
        report_line(&WorldEvent::Ending {
            tick: world.tick(),
            sim_time_s: world.sim_time_s(),
        });
        let epoch = link.epoch;
        let _ = link.ports.out.publish(
            |h| IpcControllers::<S>::fill_header(h, epoch, world, true),
            &[],
        );
        b.recorder.finish()?;
        let end = if link.stop && !end.completed() {
            EndReason::Interrupted
        } else {
            end
        };
        let mut outcome = record::outcome(&b.world, &b.lockstep, end);
        outcome.latency_us = Some(link.hist.summary());
        outcome.tick_cost_us = Some(tick_cost);
        outcome.comm = b.radio.stats();
        outcome.checkpoints = Some(CheckpointCost {
            written: ck.written,
            last_bytes: ck.last_bytes,
            mean_us: if ck.written > 0 {
                (ck.total_ns as f64 / ck.written as f64 / 1e3).round()
            } else {
                0.0
            },
        });
        report_line(&WorldEvent::Done {
            outcome: Box::new(outcome),
        });
        Ok(())
    });
    // The world's node cleans up dead nodes when it is dropped, and iceoryx2 would wait for
    // ever on an emptied management segment (`RunIpc::guard_segments`): then the process
    // ends without that clean-up, and the supervisor removes the run's files itself.
    if let Err(e) = c.ipc.guard_segments() {
        eprintln!("firefleet world: not cleaning up through iceoryx2: {e}");
        std::mem::forget(ports);
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_broadcast_grows_by_powers_of_two_and_never_past_dev_shm() {
        assert_eq!(
            broadcast_growth(100, 4096, 37, || panic!("asked /dev/shm without a growth")),
            Ok(4096),
            "fits: no growth"
        );
        assert_eq!(broadcast_growth(5000, 4096, 37, || None), Ok(8192));
        assert_eq!(broadcast_growth(5000, 4096, 37, || Some(1 << 30)), Ok(8192));
        let e = broadcast_growth(3_000_000, 4096, 793, || Some(1 << 30)).unwrap_err();
        assert!(
            e.contains("3000000 burning cells") && e.contains("1024 MB free"),
            "{e}"
        );
    }
}
