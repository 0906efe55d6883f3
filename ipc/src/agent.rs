//! The agent process (`firefleet agent`, started by the supervisor): one UAV's flight
//! computer. It waits for the world's broadcast (event-driven, in a WaitSet), computes its
//! command from exactly what it observes, and sends it back, once per tick.
//!
//! Its whole configuration is one [`AgentConfig`], handed over once in the
//! `FIREFLEET_AGENT_CONFIG` environment variable (JSON) and read once — the same contract an
//! external agent program gets (`docs/protocol.md`).
//!
//! It dies with its supervisor (`PR_SET_PDEATHSIG`, set before exec, plus a parent check at
//! least every [`LIVENESS_PERIOD`]) and exits cleanly on SIGTERM (the WaitSet reports the
//! termination request).
//! A [`Fixture`] turns it into a deliberately misbehaving agent for the tests.

use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::Service;
use iceoryx2::waitset::WaitSetRunResult;
use serde::{Deserialize, Serialize};

use crate::namespace::{self as ffipc, RunIpc};
use crate::spawn::TOKEN_FD;
use crate::wake::{self, semaphore};
use firefleet_common::agent_to_world::{AgentMessageKind, AgentToWorld};
use firefleet_common::supervisor_to_world::{SupervisorCommand, SupervisorToWorld};
use firefleet_common::wake::Wake;
use firefleet_common::world_to_agent::{HeardVehicle, ViewsHeader, WorldToAgentHeader};
use firefleet_common::{CellIndex, Control, MAX_AGENTS, PROTOCOL_VERSION, Scenario, VehicleState};

use firefleet_agent::FlightComputer;
use firefleet_agent::controller::{Observation, Senses, Tank, heard_into};
use firefleet_agent::fixture::Fixture;

/// The environment variable that carries an [`AgentConfig`].
pub const AGENT_CONFIG_ENV: &str = "FIREFLEET_AGENT_CONFIG";
/// How long an agent keeps trying to open the world's services.
pub const OPEN_TIMEOUT: Duration = Duration::from_secs(30);
/// Bound on drain rounds per wake-up.
pub const MAX_DRAIN_ROUNDS: usize = 64;
/// Longest wait between two checks that the supervisor still lives.
pub const LIVENESS_PERIOD: Duration = Duration::from_millis(500);
/// Semaphore path: the longest sleep between two looks for the first broadcast.
pub const PRESTART_POLL_MAX: Duration = Duration::from_millis(32);

/// Names of the services an agent opens (in its config, so an external agent needs no
/// constant of ours).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ServiceNames {
    pub broadcast: String,
    pub broadcast_event: String,
    pub command: String,
    pub command_event: String,
    /// What each UAV heard (only read when the config's `views` is true).
    #[serde(default = "default_views_service")]
    pub views: String,
}

fn default_views_service() -> String {
    ffipc::SVC_VIEWS.into()
}

impl Default for ServiceNames {
    fn default() -> Self {
        ServiceNames {
            broadcast: ffipc::SVC_BROADCAST.into(),
            broadcast_event: ffipc::SVC_BROADCAST_EVENT.into(),
            command: ffipc::SVC_COMMAND.into(),
            command_event: ffipc::SVC_COMMAND_EVENT.into(),
            views: default_views_service(),
        }
    }
}

/// One agent process's whole configuration, written once by the supervisor
/// (`docs/protocol.md` documents every field).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AgentConfig {
    pub protocol_version: u32,
    pub ipc: RunIpc,
    pub services: ServiceNames,
    pub agent_id: usize,
    /// How often this id was (re)started; goes into every message.
    pub incarnation: u32,
    /// The per-spawn secret; goes into every message. Between hosts it travels in the
    /// config (`crate::hosts`); to a process never in its environment: over [`TOKEN_FD`]
    /// (`token_fd`), see [`AgentConfig::to_env_value`].
    #[serde(default)]
    pub token: u64,
    /// Where a process reads its token (`docs/protocol.md` §1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub token_fd: Option<i32>,
    /// The supervisor's pid: when the parent changes, the supervisor died.
    pub supervisor_pid: u32,
    /// The built-in law this agent flies (`firefleet controllers`).
    pub controller: String,
    /// The radio is not perfect (a range limit or comm faults): the others' states come from
    /// this agent's row of the views service, not from the broadcast (`docs/protocol.md` §3).
    #[serde(default)]
    pub views: bool,
    /// The resolved scenario: task, gains, limits, terrain.
    pub scenario: Scenario,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fixture: Option<Fixture>,
    /// How the run's processes wake each other (`crate::wake`): absent, `datagram` (the
    /// iceoryx2 default service, WaitSets); `semaphore` only for the built-in agent.
    #[serde(default, skip_serializing_if = "is_datagram")]
    pub wake: Wake,
}

fn is_datagram(w: &Wake) -> bool {
    *w == Wake::Datagram
}

impl AgentConfig {
    /// The config from the environment and the token from its descriptor (read once and
    /// closed). The process first makes itself non-dumpable, so that another process of the
    /// user can neither read its memory nor open its descriptors through `/proc`.
    pub fn from_env() -> Result<Self, AgentError> {
        // SAFETY: prctl(PR_SET_DUMPABLE, 0) only changes this process's own flag.
        unsafe { libc::prctl(libc::PR_SET_DUMPABLE, 0 as libc::c_ulong) };
        let text = std::env::var(AGENT_CONFIG_ENV).map_err(|_| {
            AgentError::Config(format!(
                "{AGENT_CONFIG_ENV} is not set: the agent role is started by `firefleet run`"
            ))
        })?;
        let mut c: AgentConfig = serde_json::from_str(&text)
            .map_err(|e| AgentError::Config(format!("{AGENT_CONFIG_ENV}: {e}")))?;
        if c.protocol_version != PROTOCOL_VERSION {
            return Err(AgentError::Config(format!(
                "protocol version {} in the config, this agent speaks {PROTOCOL_VERSION}",
                c.protocol_version
            )));
        }
        if c.agent_id >= c.scenario.agents {
            return Err(AgentError::Config(format!(
                "agent id {} is out of range for {} agents",
                c.agent_id, c.scenario.agents
            )));
        }
        let fd = c
            .token_fd
            .take()
            .ok_or_else(|| AgentError::Config(format!("{AGENT_CONFIG_ENV}: no `token_fd`")))?;
        c.token = read_token(fd)?;
        Ok(c)
    }

    /// The config as the environment variable's value: everything but the token, which goes
    /// over [`TOKEN_FD`] ([`crate::spawn::secret_pipe`]).
    pub fn to_env_value(&self) -> String {
        let mut c = self.clone();
        c.token = 0;
        c.token_fd = Some(TOKEN_FD);
        let mut v = serde_json::to_value(&c).expect("an agent config always serialises");
        if let Some(o) = v.as_object_mut() {
            o.remove("token");
        }
        v.to_string()
    }
}

/// Reads the token line from `fd` (at most 32 bytes) and closes it.
fn read_token(fd: i32) -> Result<u64, AgentError> {
    use std::io::Read;
    use std::os::fd::FromRawFd;
    if fd < 0 {
        return Err(AgentError::Config(format!(
            "token_fd {fd} is not a descriptor"
        )));
    }
    // SAFETY: the descriptor was handed to this process for this one read (the config says
    // which); taking ownership closes it when the read is done.
    let f = unsafe { std::fs::File::from_raw_fd(fd) };
    let mut text = String::new();
    f.take(32)
        .read_to_string(&mut text)
        .map_err(|e| AgentError::Config(format!("reading the token from fd {fd}: {e}")))?;
    text.trim()
        .parse()
        .map_err(|_| AgentError::Config(format!("fd {fd} does not hold a token")))
}

#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("config: {0}")]
    Config(String),
    #[error("iceoryx2: {0}")]
    Ipc(String),
    #[error("{0}")]
    Law(#[from] firefleet_agent::controller::UnknownLaw),
}

macro_rules! ipc {
    ($what:expr, $e:expr) => {
        $e.map_err(|e| AgentError::Ipc(format!("{}: {e:?}", $what)))?
    };
}

/// How the agent's run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AgentEnd {
    /// The world said the run is over.
    RunDone,
    /// SIGTERM/SIGINT.
    Terminated,
    /// The supervisor is gone.
    Orphaned,
}

fn parent_alive(parent: u32) -> bool {
    // SAFETY: getppid has no preconditions.
    unsafe { libc::getppid() as u32 == parent }
}

pub fn run(c: &AgentConfig) -> Result<AgentEnd, AgentError> {
    match c.wake {
        Wake::Datagram => run_on::<ipc::Service>(c),
        Wake::Semaphore => run_on::<semaphore::Service>(c),
        other => Err(AgentError::Config(format!(
            "wake path {other}: only the bench's floor flies it (a run: datagram or semaphore)"
        ))),
    }
}

/// Sleeps until the broadcast's notification; with a timeout (until the first broadcast,
/// to say hello again) at most that long. True when a stop signal was caught.
type WaitFn<'a> = dyn FnMut(Option<Duration>) -> Result<bool, AgentError> + 'a;

/// How the agent sleeps on a wake path (`crate::wake`).
trait AgentWake: Service {
    fn with_wait<R>(
        listener: &Listener<Self>,
        mode: SignalHandlingMode,
        f: impl FnOnce(&mut WaitFn<'_>) -> Result<R, AgentError>,
    ) -> Result<R, AgentError>;
}

impl AgentWake for ipc::Service {
    /// A WaitSet with the broadcast listener attached, woken at least every
    /// [`LIVENESS_PERIOD`] to check that the supervisor lives.
    fn with_wait<R>(
        listener: &Listener<Self>,
        mode: SignalHandlingMode,
        f: impl FnOnce(&mut WaitFn<'_>) -> Result<R, AgentError>,
    ) -> Result<R, AgentError> {
        let waitset = ipc!(
            "waitset",
            WaitSetBuilder::new()
                .signal_handling_mode(mode)
                .create::<ipc::Service>()
        );
        let _guard = ipc!("waitset attach", waitset.attach_notification(listener));
        let mut wait = |_: Option<Duration>| -> Result<bool, AgentError> {
            let r = ipc!(
                "wait",
                waitset.wait_and_process_once_with_timeout(
                    |_| CallbackProgression::Continue,
                    LIVENESS_PERIOD
                )
            );
            Ok(r == WaitSetRunResult::TerminationRequest)
        };
        f(&mut wait)
    }
}

impl AgentWake for semaphore::Service {
    /// Once the run has started, a `blocking_wait` (a `sem_wait`) on the broadcast listener:
    /// the world wakes it every tick and at the end, SIGTERM/SIGINT interrupt it (a handler
    /// without `SA_RESTART`, unless the test fixture ignores SIGTERM), and the agent dies
    /// with its supervisor by `PR_SET_PDEATHSIG`. Before the first broadcast, a poll up to
    /// the timeout, so the agent can say hello again: every millisecond at first, backing
    /// off to [`PRESTART_POLL_MAX`] (256 agents polling every millisecond while the rest
    /// are still being spawned slow the start-up down), so the first broadcast may be seen
    /// that much late, once per agent process.
    fn with_wait<R>(
        listener: &Listener<Self>,
        mode: SignalHandlingMode,
        f: impl FnOnce(&mut WaitFn<'_>) -> Result<R, AgentError>,
    ) -> Result<R, AgentError> {
        if mode != SignalHandlingMode::Disabled {
            wake::install_stop_handler().map_err(|e| AgentError::Ipc(format!("signals: {e}")))?;
        }
        let mut poll = Duration::from_millis(1);
        let mut wait = |timeout: Option<Duration>| -> Result<bool, AgentError> {
            if wake::stop_requested() {
                return Ok(true);
            }
            let Some(timeout) = timeout else {
                return match listener.blocking_wait(|_| {}) {
                    Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(wake::stop_requested()),
                    Err(e) => Err(AgentError::Ipc(format!("wait: {e:?}"))),
                };
            };
            let until = Instant::now() + timeout;
            while Instant::now() < until && !wake::stop_requested() {
                if ipc!("listener", listener.try_wait(|_| {})) > 0 {
                    break;
                }
                std::thread::sleep(poll);
                poll = (poll * 2).min(PRESTART_POLL_MAX);
            }
            Ok(wake::stop_requested())
        };
        f(&mut wait)
    }
}

/// The agent's iceoryx2 endpoints, behind what it does with them (the iceoryx2 examples'
/// `event_based_communication` shape): send a message, take the newest broadcast, read its
/// row of the views.
struct Ports<S: Service> {
    broadcast: Subscriber<S, [CellIndex], WorldToAgentHeader>,
    listener: Listener<S>,
    /// Only when the radio is not perfect.
    views: Option<Subscriber<S, [HeardVehicle], ViewsHeader>>,
    command: Publisher<S, AgentToWorld, ()>,
    notifier: Notifier<S>,
    // Last: the ports above go before their node.
    node: Node<S>,
}

type Broadcast<S> = Sample<S, [CellIndex], WorldToAgentHeader>;

impl<S: Service> Ports<S> {
    /// Opens the node and the world's services. The supervisor starts agents only once the
    /// world has created every service, so the first open normally succeeds; each is retried
    /// briefly anyway (bounded by [`OPEN_TIMEOUT`], and only while the supervisor lives).
    fn open(c: &AgentConfig, mode: SignalHandlingMode) -> Result<Self, AgentError> {
        let cfg = c
            .ipc
            .config(true)
            .map_err(|e| AgentError::Ipc(e.to_string()))?;
        c.ipc
            .guard_segments()
            .map_err(|e| AgentError::Ipc(e.to_string()))?;
        let node = ipc!(
            "node",
            NodeBuilder::new()
                .name(&ipc!(
                    "node name",
                    NodeName::new(&ffipc::agent_node_name(c.agent_id))
                ))
                .config(&cfg)
                .signal_handling_mode(if c.wake == Wake::Datagram {
                    mode
                } else {
                    SignalHandlingMode::Disabled
                })
                .create::<S>()
        );
        let t0 = Instant::now();
        let retry = |what: &str, e: &dyn std::fmt::Debug| -> Result<(), AgentError> {
            if t0.elapsed() >= OPEN_TIMEOUT || !parent_alive(c.supervisor_pid) {
                return Err(AgentError::Ipc(format!("open {what}: {e:?}")));
            }
            std::thread::sleep(Duration::from_millis(20));
            Ok(())
        };
        let name = |s: &str| {
            ServiceName::new(s).map_err(|e| AgentError::Ipc(format!("service name: {e:?}")))
        };
        let svc = &c.services;
        let bc = loop {
            match node
                .service_builder(&name(&svc.broadcast)?)
                .publish_subscribe::<[CellIndex]>()
                .user_header::<WorldToAgentHeader>()
                .open()
            {
                Ok(s) => break s,
                Err(e) => retry("broadcast", &e)?,
            }
        };
        let bc_ev = loop {
            match node
                .service_builder(&name(&svc.broadcast_event)?)
                .event()
                .open()
            {
                Ok(s) => break s,
                Err(e) => retry("broadcast event", &e)?,
            }
        };
        let views = if c.views {
            let v = loop {
                match node
                    .service_builder(&name(&svc.views)?)
                    .publish_subscribe::<[HeardVehicle]>()
                    .user_header::<ViewsHeader>()
                    .open()
                {
                    Ok(s) => break s,
                    Err(e) => retry("views", &e)?,
                }
            };
            Some(ipc!("views subscriber", v.subscriber_builder().create()))
        } else {
            None
        };
        let cmd = loop {
            match node
                .service_builder(&name(&svc.command)?)
                .publish_subscribe::<AgentToWorld>()
                .open()
            {
                Ok(s) => break s,
                Err(e) => retry("command", &e)?,
            }
        };
        let cmd_ev = loop {
            match node
                .service_builder(&name(&svc.command_event)?)
                .event()
                .open()
            {
                Ok(s) => break s,
                Err(e) => retry("command event", &e)?,
            }
        };
        Ok(Ports {
            broadcast: ipc!("broadcast subscriber", bc.subscriber_builder().create()),
            listener: ipc!("broadcast listener", bc_ev.listener_builder().create()),
            views,
            command: ipc!("command publisher", cmd.publisher_builder().create()),
            notifier: ipc!("command notifier", cmd_ev.notifier_builder().create()),
            node,
        })
    }

    /// Sends one message to the world and wakes it.
    fn send(&self, m: AgentToWorld) -> Result<(), AgentError> {
        ipc!("send", self.command.send_copy(m));
        ipc!("notify", self.notifier.notify());
        Ok(())
    }

    /// The newest broadcast waiting, if any; the older ones are released at once. Drains the
    /// events until a `try_wait` finds none, so iceoryx2 0.10's listener flag is clear before
    /// the next sleep (see the world's drain for the lost wake-up this prevents).
    fn latest(&self) -> Result<Option<Broadcast<S>>, AgentError> {
        let mut latest = None;
        for _ in 0..MAX_DRAIN_ROUNDS {
            let events = ipc!("listener", self.listener.try_wait(|_| {}));
            while let Some(s) = ipc!("receive", self.broadcast.receive()) {
                latest = Some(s);
            }
            if events == 0 {
                break;
            }
        }
        Ok(latest)
    }

    /// What this UAV heard for broadcast `h` (its row of the views sent just before it),
    /// copied into `heard` and `ages`, so the sample goes back at once (the world's views
    /// pool is small). False if no views of that tick are there.
    fn views_row(
        &self,
        h: &WorldToAgentHeader,
        id: usize,
        agents: usize,
        heard: &mut Vec<VehicleState>,
        ages: &mut Vec<u32>,
    ) -> Result<bool, AgentError> {
        let Some(vs) = &self.views else {
            return Ok(false);
        };
        let mut row = false;
        while let Some(v) = ipc!("views receive", vs.receive()) {
            let vh = v.user_header();
            let m = vh.agents as usize;
            if (vh.epoch, vh.tick) == (h.epoch, h.tick) && m == agents && v.payload().len() == m * m
            {
                heard_into(&v.payload()[id * m..(id + 1) * m], h.tick, heard, ages);
                row = true;
            }
        }
        Ok(row)
    }
}

/// The test fixtures' misbehaviours, each at the point of the agent's life where it acts
/// (dora's `tests/fault_tolerance/` nodes are the model): nothing else in the agent knows of
/// them.
#[derive(Clone, Copy, Debug)]
struct Hooks(Option<Fixture>);

impl Hooks {
    /// Before anything: `crash-at-start` exits 3; `ignore-term` ignores SIGTERM (iceoryx2's
    /// handler off). Returns the signal handling the agent's waits use.
    fn at_start(self) -> SignalHandlingMode {
        match self.0 {
            Some(Fixture::CrashAtStart) => std::process::exit(3),
            Some(Fixture::IgnoreTerm) => {
                // SAFETY: setting a signal disposition to SIG_IGN.
                unsafe { libc::signal(libc::SIGTERM, libc::SIG_IGN) };
                SignalHandlingMode::Disabled
            }
            _ => SignalHandlingMode::HandleTerminationRequests,
        }
    }

    /// After the hello: `forge-stop` tries to speak for the supervisor; `hang-after-init`
    /// sleeps until its supervisor is gone (then the agent's run is over).
    fn after_hello<S: Service>(self, ports: &Ports<S>, c: &AgentConfig) -> Option<AgentEnd> {
        match self.0 {
            Some(Fixture::ForgeStop) => {
                if let Ok(name) = ServiceName::new(ffipc::SVC_SUPERVISOR) {
                    forge_stop(&ports.node, &name);
                }
                None
            }
            Some(Fixture::HangAfterInit) => {
                while parent_alive(c.supervisor_pid) {
                    std::thread::sleep(LIVENESS_PERIOD);
                }
                Some(AgentEnd::Orphaned)
            }
            _ => None,
        }
    }

    /// `silent` answers no broadcast.
    fn answers(self) -> bool {
        self.0 != Some(Fixture::Silent)
    }

    /// What goes out for tick `tick` instead of the law's `u`: `nan` sends NaN, `wrong-tick`
    /// answers a tick far in the future.
    fn command(self, u: Control, tick: u64) -> (Control, u64) {
        match self.0 {
            Some(Fixture::Nan) => (
                Control {
                    ux_mps2: f64::NAN,
                    uy_mps2: 0.0,
                },
                tick,
            ),
            Some(Fixture::WrongTick) => (u, tick + 1000),
            _ => (u, tick),
        }
    }

    /// How many times the command is sent: `flood` sends 50.
    fn copies(self) -> usize {
        if self.0 == Some(Fixture::Flood) {
            50
        } else {
            1
        }
    }

    /// After the command: `forge-others` also sends a hello and a command in agent 0's name
    /// (a made-up token, the largest incarnation), which the world must refuse.
    fn after_send<S: Service>(self, ports: &Ports<S>, c: &AgentConfig, own: AgentToWorld) {
        if self.0 != Some(Fixture::ForgeOthers) || c.agent_id == 0 {
            return;
        }
        let forged = |kind: AgentMessageKind, incarnation: u32| AgentToWorld {
            agent_id: 0,
            incarnation,
            kind: kind.code(),
            token: c.token ^ 0x5a5a,
            control: Control {
                ux_mps2: 1e3,
                uy_mps2: 0.0,
            },
            ..own
        };
        let _ = ports
            .command
            .send_copy(forged(AgentMessageKind::Hello, u32::MAX));
        let _ = ports
            .command
            .send_copy(forged(AgentMessageKind::Command, 0));
        let _ = ports.notifier.notify();
    }
}

/// One UAV's flight computer and what it keeps between broadcasts.
struct Flight<'c> {
    c: &'c AgentConfig,
    law: FlightComputer,
    senses: Senses,
    alive: Vec<bool>,
    ages: Vec<u32>,
    heard: Vec<VehicleState>,
    /// The (epoch, tick) last answered: a broadcast seen again is not answered twice.
    last: Option<(u32, u64)>,
}

/// What a broadcast came to.
enum Step {
    /// Answer it with this command.
    Answer(Control),
    /// Leave it unanswered (already answered, or no views for it).
    Skip,
    /// The run is over.
    Done,
}

impl<'c> Flight<'c> {
    fn new(c: &'c AgentConfig) -> Result<Self, AgentError> {
        let law = firefleet_agent::controller::law(&c.controller)?;
        let n = c.scenario.agents.min(MAX_AGENTS);
        Ok(Flight {
            c,
            law: FlightComputer::new(law, &c.scenario),
            senses: Senses::default(),
            alive: vec![false; n],
            ages: vec![0; n],
            heard: Vec::with_capacity(n),
            last: None,
        })
    }

    /// The command for one broadcast (`docs/protocol.md` §4): its alive mask, what the radio
    /// delivered (the views' row, or the broadcast's own states read in place with a perfect
    /// radio: copying N states into this process's cold memory every tick cost more than the
    /// law reading them), the cells this UAV senses, its tank.
    fn on_broadcast<S: Service>(
        &mut self,
        ports: &Ports<S>,
        h: &WorldToAgentHeader,
        cells: &[CellIndex],
    ) -> Result<Step, AgentError> {
        let c = self.c;
        if h.done != 0 {
            return Ok(Step::Done);
        }
        if h.protocol_version != PROTOCOL_VERSION {
            return Err(AgentError::Config(format!(
                "the world broadcasts protocol version {}, this agent speaks {PROTOCOL_VERSION}",
                h.protocol_version
            )));
        }
        if self.last == Some((h.epoch, h.tick)) {
            return Ok(Step::Skip);
        }
        self.last = Some((h.epoch, h.tick));
        let agents = (h.agents as usize).min(self.alive.len());
        for (id, a) in self.alive.iter_mut().enumerate().take(agents) {
            *a = h.is_alive(id);
        }
        let vehicles: &[VehicleState] = if c.views {
            if !ports.views_row(h, c.agent_id, agents, &mut self.heard, &mut self.ages)? {
                // Never fly on what the radio did not deliver: no answer, the world's
                // deadline policy takes over for this tick.
                eprintln!(
                    "firefleet agent {}: no views for tick {} (epoch {}); not answering it",
                    c.agent_id, h.tick, h.epoch
                );
                return Ok(Step::Skip);
            }
            &self.heard
        } else {
            &h.vehicles[..agents]
        };
        let sc = &c.scenario;
        let me = h.vehicles[c.agent_id.min(MAX_AGENTS - 1)].pos();
        let (burning, far_field) = self.senses.sense(sc, cells, me, None, None);
        let obs = Observation {
            id: c.agent_id,
            tick: h.tick,
            sim_time_s: h.sim_time_s,
            vehicles,
            alive: &self.alive[..agents],
            age_ticks: &self.ages[..agents],
            front: h.front,
            burning,
            cell_m: sc.terrain.cell_m,
            far_field,
            tank: h.tank(c.agent_id).map(|(left_cells, capacity_cells)| Tank {
                left_cells,
                capacity_cells,
            }),
            bases: &sc.bases,
        };
        Ok(Step::Answer(self.law.command(&obs)))
    }
}

fn run_on<S: AgentWake>(c: &AgentConfig) -> Result<AgentEnd, AgentError> {
    let hooks = Hooks(c.fixture);
    let mode = hooks.at_start();
    let mut flight = Flight::new(c)?;
    let ports = Ports::<S>::open(c, mode)?;
    S::with_wait(&ports.listener, mode, |wait| {
        fly(c, &ports, hooks, &mut flight, wait)
    })
}

/// The agent's loop (`docs/protocol.md` §4): hello, then one answer per broadcast until the
/// run is done, a stop signal comes, or the supervisor is gone.
fn fly<S: Service>(
    c: &AgentConfig,
    ports: &Ports<S>,
    hooks: Hooks,
    flight: &mut Flight,
    wait: &mut WaitFn<'_>,
) -> Result<AgentEnd, AgentError> {
    let msg =
        |kind: AgentMessageKind, tick: u64, control: Control, received_ns: u64| AgentToWorld {
            agent_id: c.agent_id as u32,
            incarnation: c.incarnation,
            protocol_version: PROTOCOL_VERSION,
            kind: kind.code(),
            token: c.token,
            tick,
            control,
            received_ns,
            sent_ns: ffipc::monotonic_ns(),
        };
    let hello = || msg(AgentMessageKind::Hello, 0, Control::default(), 0);
    ports.send(hello())?;
    if let Some(end) = hooks.after_hello(ports, c) {
        return Ok(end);
    }
    let mut hello_at = Instant::now();
    let mut parent_checked = Instant::now();
    loop {
        let started = flight.last.is_some();
        // Until the first broadcast arrives, say hello again now and then: a hello the world
        // could not place yet (it overtook the supervisor's report) is not lost.
        if !started && hello_at.elapsed() >= LIVENESS_PERIOD {
            ports.send(hello())?;
            hello_at = Instant::now();
        }
        if wait((!started).then_some(LIVENESS_PERIOD))? {
            return Ok(AgentEnd::Terminated);
        }
        // PR_SET_PDEATHSIG ends an orphan; the check by getppid is the second line, at most
        // once per liveness period (a system call per tick bought nothing).
        if parent_checked.elapsed() >= LIVENESS_PERIOD {
            if !parent_alive(c.supervisor_pid) {
                return Ok(AgentEnd::Orphaned);
            }
            parent_checked = Instant::now();
        }
        let Some(sample) = ports.latest()? else {
            continue;
        };
        let received_ns = ffipc::monotonic_ns();
        if !hooks.answers() && sample.user_header().done == 0 {
            continue;
        }
        let step = flight.on_broadcast(ports, sample.user_header(), sample.payload())?;
        let tick = sample.user_header().tick;
        drop(sample);
        let u = match step {
            Step::Done => return Ok(AgentEnd::RunDone),
            Step::Skip => continue,
            Step::Answer(u) => u,
        };
        let (u, tick) = hooks.command(u, tick);
        let own = msg(AgentMessageKind::Command, tick, u, received_ns);
        for _ in 0..hooks.copies() {
            ports.send(own)?;
        }
        hooks.after_send(ports, c, own);
    }
}

/// The forge-stop fixture: try to become a second publisher on the supervisor's service and
/// send stop and resume. The service allows exactly one publisher (the supervisor's), so the
/// attempt must fail; the outcome goes to stderr for the test to read.
fn forge_stop<S: Service>(node: &Node<S>, name: &ServiceName) {
    let attempt = node
        .service_builder(name)
        .publish_subscribe::<SupervisorToWorld>()
        .open()
        .map_err(|e| format!("{e:?}"))
        .and_then(|s| s.publisher_builder().create().map_err(|e| format!("{e:?}")));
    match attempt {
        Ok(p) => {
            let _ = p.send_copy(SupervisorCommand::Stop.into());
            let _ = p.send_copy(SupervisorCommand::Resume { tick: 0 }.into());
            eprintln!("forge-stop fixture: sent a forged stop");
        }
        Err(e) => eprintln!("forge-stop fixture: refused: {e}"),
    }
}
