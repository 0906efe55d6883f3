//! The run's side of its other hosts (`docs/hosts.md`): a Zenoh session per host, its agents'
//! processes as the supervisor's loop sees them, and the relay of its traffic.
//!
//! To the supervisor machine a remote agent is an agent like any other: it is spawned, it
//! exits, it is signalled; its pid is one the process layer makes up (from
//! [`REMOTE_PID_BASE`]), mapped here to its host and its process there. What the host's
//! daemon says comes back on the supervisor's one channel as the same events a local child
//! gives ([`Event::Spawned`], [`Event::Reaped`]), so every decision stays the machine's. A
//! host lost is a [`HostNote::Lost`] followed by each of its agents reaped as
//! [`ExitKind::Lost`]; a daemon that comes back is said hello to again.
//!
//! The relay, per host, is two threads in this process: down (the world's broadcast, and the
//! views of the host's agents, to the host each tick) and up (the host's agents' messages to
//! the world's relay service, with the network's share of their round trip).

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::Sender;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use zenoh::Wait;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

use firefleet_common::CellIndex;
use firefleet_common::clock::Nanos;
use firefleet_common::limits::REMOTE_PID_BASE;
use firefleet_common::relay_to_world::RelayToWorld;
use firefleet_common::rundir::HostRecord;
use firefleet_common::scenario::HostPlacement;
use firefleet_common::supervisor_to_world::ExitKind;
use firefleet_common::world_to_agent::{HeardVehicle, ViewsHeader, WorldToAgentHeader};
use firefleet_supervisor::machine::{Event, HostNote, Role};
use firefleet_supervisor::plan::AgentProgram;

use super::key::NetKey;
use super::wire::{
    DAEMON_ALIVE_PREFIX, DownFrame, HELLO_KEY, HOST_PROTOCOL_VERSION, HostToRun, HostViews, Keys,
    RunToHost, UpFrame, decode_control, encode_control, on_run_clock,
};
use super::zconf;
use crate::agent::AgentConfig;
use crate::namespace::{self as ffipc, RunIpc};

/// A start asked of a host that is lost: to the world the agent is lost with it.
#[derive(Debug, thiserror::Error)]
#[error("host {0} is down")]
pub struct HostDown(pub String);

/// How long a run waits for a host's daemon to take it.
pub const WELCOME_TIMEOUT: Duration = Duration::from_secs(10);
/// How long a signal to a remote agent may take to be confirmed (a SIGSTOP: seen stopped).
pub const SIGNAL_TIMEOUT: Duration = Duration::from_secs(3);
/// How long the run waits at its end for the hosts to report their agents' exits.
pub const BYE_TIMEOUT: Duration = Duration::from_secs(8);

/// A remote agent process, by the pid the supervisor knows it by.
#[derive(Clone, Copy, Debug)]
struct RemoteProc {
    host: usize,
    id: usize,
    incarnation: u32,
    /// Its exit was sent to the supervisor's loop (which then forgets it: [`Remotes::reaped`]).
    gone: bool,
}

/// What the control callbacks share with the loop.
#[derive(Default)]
struct Table {
    procs: HashMap<i32, RemoteProc>,
    /// Spawns asked for and not answered: (host, id, incarnation) → token.
    pending: HashMap<(usize, usize, u32), u64>,
    next_pid: u32,
    /// Signals confirmed (by sequence number) and whether they were sent.
    acks: HashMap<u64, bool>,
}

type Shared = Arc<(Mutex<Table>, Condvar)>;

/// What a host's link measured.
struct Stats {
    frames_down: AtomicU64,
    frames_up: AtomicU64,
    lost_up: AtomicU64,
    lost_down: AtomicU64,
    round_trip: Mutex<Histogram<u64>>,
}

impl Default for Stats {
    fn default() -> Self {
        Stats {
            frames_down: AtomicU64::new(0),
            frames_up: AtomicU64::new(0),
            lost_up: AtomicU64::new(0),
            lost_down: AtomicU64::new(0),
            round_trip: Mutex::new(
                Histogram::new_with_bounds(1, 100_000_000, 3).expect("static bounds"),
            ),
        }
    }
}

/// One host of the run.
struct HostLink {
    placement: HostPlacement,
    session: zenoh::Session,
    keys: Keys,
    /// Its daemon serves the run now.
    up: Arc<AtomicBool>,
    stats: Arc<Stats>,
    relay: Option<Relay>,
    // Kept alive: undeclared when dropped.
    _control: zenoh::pubsub::Subscriber<()>,
    _alive: zenoh::pubsub::Subscriber<()>,
    _daemon: zenoh::pubsub::Subscriber<()>,
    _token: zenoh::liveliness::LivelinessToken,
}

/// The relay threads of one host.
struct Relay {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

/// The run's hosts.
pub struct Remotes {
    hosts: Vec<HostLink>,
    /// Per agent id: the index of its host, if it is not on this one.
    placed: Vec<Option<usize>>,
    shared: Shared,
    seq: AtomicU64,
    run_id: String,
    views: bool,
}

impl Remotes {
    /// Reaches every host of `placements` with `key` and has its daemon take the run
    /// (`run_id`) before anything else happens: a host that cannot be reached, refuses the
    /// key or is busy is an error that names it. What the daemons say later goes to `tx`.
    pub fn connect(
        placements: &[HostPlacement],
        swarm: usize,
        views: bool,
        key: &NetKey,
        run_id: &str,
        tx: &Sender<Event>,
    ) -> anyhow::Result<Remotes> {
        let shared: Shared = Arc::default();
        let mut placed = vec![None; swarm];
        let mut hosts = Vec::new();
        for (hi, p) in placements.iter().enumerate() {
            for &id in &p.agents {
                if let Some(slot) = placed.get_mut(id) {
                    *slot = Some(hi);
                }
            }
            hosts.push(HostLink::connect(
                hi, p, swarm, views, key, run_id, tx, &shared,
            )?);
        }
        Ok(Remotes {
            hosts,
            placed,
            shared,
            seq: AtomicU64::new(1),
            run_id: run_id.into(),
            views,
        })
    }

    /// The host agent `id` flies on, if not this one.
    pub fn host_of(&self, id: usize) -> Option<usize> {
        self.placed.get(id).copied().flatten()
    }

    /// A pid the process layer made up for a remote agent.
    pub fn owns(&self, pid: i32) -> bool {
        pid as u32 >= REMOTE_PID_BASE
    }

    /// Asks agent `config.agent_id`'s host to start it; its [`Event::Spawned`] (or
    /// `SpawnFailed`) comes on the channel. The relays start with the first spawn (the
    /// world's services exist by then).
    pub fn spawn(
        &mut self,
        program: &AgentProgram,
        config: AgentConfig,
        world: &RunIpc,
    ) -> anyhow::Result<()> {
        let id = config.agent_id;
        let Some(hi) = self.host_of(id) else {
            bail!("agent {id} is not placed on another host");
        };
        let run_id = self.run_id.clone();
        let views = self.views;
        let h = &mut self.hosts[hi];
        if !h.up.load(Ordering::SeqCst) {
            return Err(HostDown(h.placement.name.clone()).into());
        }
        if h.relay.is_none() {
            h.relay = Some(Relay::start(hi, h, world, views, &run_id)?);
        }
        self.shared
            .0
            .lock()
            .expect("table")
            .pending
            .insert((hi, id, config.incarnation), config.token);
        let m = RunToHost::Spawn {
            program: program.clone(),
            config: Box::new(config),
        };
        h.tell(&m)
    }

    /// Sends `sig` to the remote agent `pid`; true once its host confirmed it (a SIGSTOP: the
    /// process is stopped).
    pub fn signal(&self, pid: i32, sig: i32) -> bool {
        let Some(p) = self
            .shared
            .0
            .lock()
            .expect("table")
            .procs
            .get(&pid)
            .copied()
        else {
            return false;
        };
        let seq = self.seq.fetch_add(1, Ordering::Relaxed);
        let m = RunToHost::Signal {
            id: p.id,
            incarnation: p.incarnation,
            sig,
            seq,
        };
        if self.hosts[p.host].tell(&m).is_err() {
            return false;
        }
        let (lock, cv) = &*self.shared;
        let until = Instant::now() + SIGNAL_TIMEOUT;
        let mut t = lock.lock().expect("table");
        loop {
            if let Some(ok) = t.acks.remove(&seq) {
                return ok;
            }
            let Some(left) = until.checked_duration_since(Instant::now()) else {
                return false;
            };
            t = cv.wait_timeout(t, left).expect("table").0;
        }
    }

    /// Remote agent processes the supervisor's loop has not seen reaped yet.
    pub fn live(&self) -> usize {
        self.shared.0.lock().expect("table").procs.len()
    }

    /// The supervisor's loop took the exit of remote process `pid`.
    pub fn reaped(&self, pid: i32) {
        self.shared.0.lock().expect("table").procs.remove(&pid);
    }

    /// The run is over: each host ends its agents (their exits come on the channel) and
    /// forgets the run.
    pub fn bye(&self) {
        for h in &self.hosts {
            let _ = h.tell(&RunToHost::Bye);
        }
    }

    /// Stops the relays and closes the sessions.
    pub fn close(mut self) {
        for h in &mut self.hosts {
            if let Some(r) = h.relay.take() {
                r.stop();
            }
        }
    }

    /// What each host's link measured, for `summary.json` (the outages come from the book).
    pub fn records(&self) -> Vec<HostRecord> {
        self.hosts
            .iter()
            .map(|h| {
                let s = &h.stats;
                HostRecord {
                    name: h.placement.name.clone(),
                    endpoint: h.placement.endpoint.clone(),
                    agents: h.placement.agents.clone(),
                    round_trip_us: firefleet_world::latency::percentiles(
                        &s.round_trip.lock().expect("stats"),
                    ),
                    frames_down: s.frames_down.load(Ordering::Relaxed),
                    frames_up: s.frames_up.load(Ordering::Relaxed),
                    lost_down: s.lost_down.load(Ordering::Relaxed),
                    lost_up: s.lost_up.load(Ordering::Relaxed),
                    outages: Vec::new(),
                }
            })
            .collect()
    }
}

/// The hello a run sends a host.
fn hello(run_id: &str, p: &HostPlacement, swarm: usize, views: bool) -> RunToHost {
    RunToHost::Hello {
        version: HOST_PROTOCOL_VERSION,
        run_id: run_id.into(),
        host: p.name.clone(),
        swarm,
        agents: p.agents.clone(),
        views,
    }
}

impl HostLink {
    #[allow(clippy::too_many_arguments)]
    fn connect(
        hi: usize,
        p: &HostPlacement,
        swarm: usize,
        views: bool,
        key: &NetKey,
        run_id: &str,
        tx: &Sender<Event>,
        shared: &Shared,
    ) -> anyhow::Result<HostLink> {
        let cfg = zconf::run(&p.endpoint, key).map_err(|e| anyhow::anyhow!("{e}"))?;
        let session = zenoh::open(cfg).wait().map_err(|e| {
            if super::observe::refused_by_peer() {
                anyhow::anyhow!(
                    "host {} ({}): its daemon refused this key (--key-file must be the file its `firefleet host --key-file` reads)",
                    p.name,
                    p.endpoint
                )
            } else {
                tracing::info!(%e, "zenoh open");
                anyhow::anyhow!(
                    "host {} ({}): no daemon answered within {} ms (is `firefleet host --listen {}` running there, and the port open?)",
                    p.name,
                    p.endpoint,
                    zconf::CONNECT_TIMEOUT_MS,
                    p.endpoint
                )
            }
        })?;
        let keys = Keys::new(run_id, &p.name);
        let up = Arc::new(AtomicBool::new(false));
        let stats = Arc::new(Stats::default());
        let (welcome_tx, welcome_rx) = std::sync::mpsc::channel::<Result<u32, String>>();
        let ztry = |what: &'static str| move |e: zenoh::Error| anyhow::anyhow!("{what}: {e}");
        let control = {
            let (tx, shared, up, stats) = (tx.clone(), shared.clone(), up.clone(), stats.clone());
            let place = p.clone();
            session
                .declare_subscriber(&keys.to_run)
                .callback(move |s| {
                    let m = match decode_control::<HostToRun>(&s.payload().to_bytes()) {
                        Ok(m) => m,
                        Err(e) => {
                            tracing::warn!(host = %place.name, %e, "a control message that does not parse");
                            return;
                        }
                    };
                    on_control(hi, &place, m, &tx, &shared, &up, &stats, &welcome_tx);
                })
                .wait()
                .map_err(ztry("control subscriber"))?
        };
        let alive = {
            let (tx, shared, up) = (tx.clone(), shared.clone(), up.clone());
            let name = p.name.clone();
            session
                .liveliness()
                .declare_subscriber(&keys.host_alive)
                .callback(move |s| {
                    if s.kind() == SampleKind::Delete && up.swap(false, Ordering::SeqCst) {
                        lost(hi, &name, "its link closed", &tx, &shared);
                    }
                })
                .wait()
                .map_err(ztry("host watch"))?
        };
        // A daemon that comes back (restarted, or reached again) is said hello to again.
        let daemon = {
            let (session2, up) = (session.clone(), up.clone());
            let m = encode_control(&hello(run_id, p, swarm, views));
            session
                .liveliness()
                .declare_subscriber(format!("{DAEMON_ALIVE_PREFIX}/*"))
                .callback(move |s| {
                    if s.kind() == SampleKind::Put && !up.load(Ordering::SeqCst) {
                        let _ = session2.put(HELLO_KEY, m.clone()).wait();
                    }
                })
                .wait()
                .map_err(ztry("daemon watch"))?
        };
        let token = session
            .liveliness()
            .declare_token(&keys.run_alive)
            .wait()
            .map_err(ztry("liveliness token"))?;
        let hello_bytes = encode_control(&hello(run_id, p, swarm, views));
        let until = Instant::now() + WELCOME_TIMEOUT;
        loop {
            session
                .put(HELLO_KEY, hello_bytes.clone())
                .congestion_control(CongestionControl::Block)
                .wait()
                .map_err(ztry("hello"))?;
            match welcome_rx.recv_timeout(Duration::from_millis(250)) {
                Ok(Ok(daemon_pid)) => {
                    tracing::info!(host = %p.name, daemon_pid, "host took the run");
                    break;
                }
                Ok(Err(why)) => bail!("host {} ({}) refused the run: {why}", p.name, p.endpoint),
                Err(_) if Instant::now() >= until => bail!(
                    "host {} ({}): its daemon did not take the run within {WELCOME_TIMEOUT:?}",
                    p.name,
                    p.endpoint
                ),
                Err(_) => {}
            }
        }
        Ok(HostLink {
            placement: p.clone(),
            session,
            keys,
            up,
            stats,
            relay: None,
            _control: control,
            _alive: alive,
            _daemon: daemon,
            _token: token,
        })
    }

    fn tell(&self, m: &RunToHost) -> anyhow::Result<()> {
        self.session
            .put(&self.keys.to_host, encode_control(m))
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(|e| anyhow::anyhow!("host {}: {e}", self.placement.name))
    }
}

/// A daemon's message: into the table, and as the supervisor's events.
#[allow(clippy::too_many_arguments)]
fn on_control(
    hi: usize,
    place: &HostPlacement,
    m: HostToRun,
    tx: &Sender<Event>,
    shared: &Shared,
    up: &AtomicBool,
    stats: &Stats,
    welcome: &std::sync::mpsc::Sender<Result<u32, String>>,
) {
    let (lock, cv) = &**shared;
    match m {
        HostToRun::Welcome { daemon_pid, .. } => {
            if !up.swap(true, Ordering::SeqCst) {
                let _ = tx.send(Event::Host(HostNote::Up {
                    host: place.name.clone(),
                    endpoint: place.endpoint.clone(),
                    agents: place.agents.clone(),
                }));
            }
            let _ = welcome.send(Ok(daemon_pid));
        }
        HostToRun::Refused { why } => {
            let _ = welcome.send(Err(why.clone()));
            let _ = tx.send(Event::Host(HostNote::Refused {
                host: place.name.clone(),
                why,
            }));
        }
        HostToRun::Spawned {
            id,
            incarnation,
            pid: _,
        } => {
            let mut t = lock.lock().expect("table");
            let Some(token) = t.pending.remove(&(hi, id, incarnation)) else {
                return;
            };
            let pid = (REMOTE_PID_BASE + t.next_pid) as i32;
            t.next_pid += 1;
            t.procs.insert(
                pid,
                RemoteProc {
                    host: hi,
                    id,
                    incarnation,
                    gone: false,
                },
            );
            drop(t);
            let _ = tx.send(Event::Spawned {
                role: Role::Agent { id, incarnation },
                pid,
                token,
            });
        }
        HostToRun::SpawnFailed {
            id,
            incarnation,
            error,
        } => {
            lock.lock()
                .expect("table")
                .pending
                .remove(&(hi, id, incarnation));
            let _ = tx.send(Event::SpawnFailed {
                role: Role::Agent { id, incarnation },
                error: format!("on host {}: {error}", place.name),
                host_down: false,
            });
        }
        HostToRun::Exited {
            id,
            incarnation,
            exit,
        } => {
            let mut t = lock.lock().expect("table");
            let found = t.procs.iter_mut().find(|(_, p)| {
                p.host == hi && p.id == id && p.incarnation == incarnation && !p.gone
            });
            if let Some((&pid, p)) = found {
                p.gone = true;
                drop(t);
                let _ = tx.send(Event::Reaped { pid, exit });
            }
        }
        HostToRun::Signalled { seq, ok } => {
            lock.lock().expect("table").acks.insert(seq, ok);
            cv.notify_all();
        }
        HostToRun::Stats {
            frames_down: _,
            lost_down,
        } => stats.lost_down.store(lost_down, Ordering::Relaxed),
    }
}

/// Host `hi` is lost: said so, then each of its agents reaped as lost.
fn lost(hi: usize, name: &str, why: &str, tx: &Sender<Event>, shared: &Shared) {
    let _ = tx.send(Event::Host(HostNote::Lost {
        host: name.into(),
        why: why.into(),
    }));
    let mut t = shared.0.lock().expect("table");
    // Starts it was asked for and will never answer: lost with it too.
    let pending: Vec<_> = t
        .pending
        .keys()
        .filter(|(h, ..)| *h == hi)
        .copied()
        .collect();
    for key @ (_, id, incarnation) in pending {
        t.pending.remove(&key);
        let _ = tx.send(Event::SpawnFailed {
            role: Role::Agent { id, incarnation },
            error: format!("host {name} was lost before it started the agent"),
            host_down: true,
        });
    }
    for (&pid, p) in t.procs.iter_mut().filter(|(_, p)| p.host == hi && !p.gone) {
        p.gone = true;
        let _ = tx.send(Event::Reaped {
            pid,
            exit: ExitKind::Lost,
        });
    }
}

impl Relay {
    fn start(
        hi: usize,
        h: &HostLink,
        world: &RunIpc,
        views: bool,
        run_id: &str,
    ) -> anyhow::Result<Relay> {
        let stop = Arc::new(AtomicBool::new(false));
        let publisher = h
            .session
            .declare_publisher(h.keys.down.clone())
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(|e| anyhow::anyhow!("down publisher: {e}"))?;
        let sub = h
            .session
            .declare_subscriber(h.keys.up.clone())
            .with(zenoh::handlers::FifoChannel::new(256))
            .wait()
            .map_err(|e| anyhow::anyhow!("up subscriber: {e}"))?;
        let mut threads = Vec::new();
        let agents = h.placement.agents.clone();
        {
            let (ipc, stop, stats) = (world.clone(), stop.clone(), h.stats.clone());
            let name = format!("relay-down-{run_id}-{hi}");
            threads.push(std::thread::spawn(move || {
                if let Err(e) = down(&ipc, &agents, views, &publisher, &stop, &stats) {
                    eprintln!("firefleet: {name}: {e:#}");
                }
            }));
        }
        {
            let (ipc, stop, stats) = (world.clone(), stop.clone(), h.stats.clone());
            threads.push(std::thread::spawn(move || {
                if let Err(e) = up(hi, &ipc, &sub, &stop, &stats) {
                    eprintln!("firefleet: the up relay of host {hi}: {e:#}");
                }
            }));
        }
        Ok(Relay { stop, threads })
    }

    fn stop(self) {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.threads {
            let _ = t.join();
        }
    }
}

fn node(ipc: &RunIpc, name: &str) -> anyhow::Result<Node<ipc::Service>> {
    let cfg = ipc.config(true).context("iceoryx2 configuration")?;
    ipc.guard_segments()?;
    NodeBuilder::new()
        .name(&NodeName::new(name).map_err(|e| anyhow::anyhow!("node name: {e:?}"))?)
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("node: {e:?}"))
}

fn service(s: &str) -> anyhow::Result<ServiceName> {
    ServiceName::new(s).map_err(|e| anyhow::anyhow!("service name: {e:?}"))
}

/// Down: the world's broadcast of each tick (and the host's agents' rows of its views), to
/// the host, stamped on this host's clock.
fn down(
    world: &RunIpc,
    agents: &[usize],
    views: bool,
    publisher: &zenoh::pubsub::Publisher<'static>,
    stop: &AtomicBool,
    stats: &Stats,
) -> anyhow::Result<()> {
    let node = node(world, "relay-down")?;
    let bc = node
        .service_builder(&service(ffipc::SVC_BROADCAST)?)
        .publish_subscribe::<[CellIndex]>()
        .user_header::<WorldToAgentHeader>()
        .open()
        .map_err(|e| anyhow::anyhow!("broadcast: {e:?}"))?;
    let sub = bc
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("broadcast subscriber: {e:?}"))?;
    let ev = node
        .service_builder(&service(ffipc::SVC_BROADCAST_EVENT)?)
        .event()
        .open()
        .map_err(|e| anyhow::anyhow!("broadcast event: {e:?}"))?;
    let listener = ev
        .listener_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("broadcast listener: {e:?}"))?;
    let views_sub = if views {
        let v = node
            .service_builder(&service(ffipc::SVC_VIEWS)?)
            .publish_subscribe::<[HeardVehicle]>()
            .user_header::<ViewsHeader>()
            .open()
            .map_err(|e| anyhow::anyhow!("views: {e:?}"))?;
        Some(
            v.subscriber_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("views subscriber: {e:?}"))?,
        )
    } else {
        None
    };
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))?;
    let _guard = waitset
        .attach_notification(&listener)
        .map_err(|e| anyhow::anyhow!("waitset attach: {e:?}"))?;
    let mut seq = 0u64;
    let mut last: Option<(u32, u64)> = None;
    let mut rows: Option<HostViews> = None;
    while !stop.load(Ordering::Relaxed) {
        let r = waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                Duration::from_millis(200),
            )
            .map_err(|e| anyhow::anyhow!("wait: {e:?}"))?;
        if r == WaitSetRunResult::TerminationRequest {
            break;
        }
        let mut latest = None;
        for _ in 0..crate::world::MAX_DRAIN_ROUNDS {
            let events = listener
                .try_wait(|_| {})
                .map_err(|e| anyhow::anyhow!("listener: {e:?}"))?;
            while let Some(s) = sub
                .receive()
                .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
            {
                latest = Some(s);
            }
            if events == 0 {
                break;
            }
        }
        // The views of a tick go out before its broadcast: take them first.
        if let Some(vs) = &views_sub {
            while let Some(v) = vs.receive().map_err(|e| anyhow::anyhow!("views: {e:?}"))? {
                let vh = *v.user_header();
                let n = vh.agents as usize;
                if v.payload().len() == n * n {
                    let mine = agents
                        .iter()
                        .filter(|&&id| id < n)
                        .map(|&id| (id as u32, v.payload()[id * n..(id + 1) * n].to_vec()))
                        .collect();
                    rows = Some((vh, mine));
                }
            }
        }
        let Some(sample) = latest else { continue };
        let h = *sample.user_header();
        if last == Some((h.epoch, h.tick)) && h.done == 0 {
            continue;
        }
        last = Some((h.epoch, h.tick));
        seq += 1;
        let views = rows
            .as_ref()
            .filter(|(vh, _)| (vh.epoch, vh.tick) == (h.epoch, h.tick))
            .cloned();
        let frame = DownFrame {
            seq,
            relay_out_ns: 0,
            header: h,
            cells: sample.payload().to_vec(),
            views,
        };
        drop(sample);
        let mut frame = frame;
        frame.relay_out_ns = Nanos::monotonic().0;
        publisher
            .put(frame.encode())
            .wait()
            .map_err(|e| anyhow::anyhow!("down put: {e}"))?;
        stats.frames_down.fetch_add(1, Ordering::Relaxed);
    }
    Ok(())
}

/// Up: each frame of the host's agents' messages, to the world's relay service, on this
/// host's clock, with the network's share of the round trip apart.
fn up(
    hi: usize,
    world: &RunIpc,
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    stop: &AtomicBool,
    stats: &Stats,
) -> anyhow::Result<()> {
    let node = node(world, "relay-up")?;
    let svc = node
        .service_builder(&service(ffipc::SVC_RELAY)?)
        .publish_subscribe::<RelayToWorld>()
        .open()
        .map_err(|e| anyhow::anyhow!("relay service: {e:?}"))?;
    let publisher = svc
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("relay publisher: {e:?}"))?;
    let ev = node
        .service_builder(&service(ffipc::SVC_COMMAND_EVENT)?)
        .event()
        .open()
        .map_err(|e| anyhow::anyhow!("command event: {e:?}"))?;
    let notifier = ev
        .notifier_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("command notifier: {e:?}"))?;
    let mut last_seq: Option<u64> = None;
    while !stop.load(Ordering::Relaxed) {
        let Ok(Some(s)) = sub.recv_timeout(Duration::from_millis(200)) else {
            continue;
        };
        let relay_in_ns = Nanos::monotonic().0;
        let f = match UpFrame::decode(&s.payload().to_bytes()) {
            Ok(f) => f,
            Err(e) => {
                tracing::warn!(%e, "an up frame that does not decode");
                continue;
            }
        };
        stats.frames_up.fetch_add(1, Ordering::Relaxed);
        if let Some(prev) = last_seq
            && f.seq > prev + 1
        {
            stats.lost_up.fetch_add(f.seq - prev - 1, Ordering::Relaxed);
        }
        last_seq = Some(f.seq);
        for m in &f.messages {
            let (msg, network_ns) = on_run_clock(m, relay_in_ns);
            if network_ns > 0 {
                let _ = stats
                    .round_trip
                    .lock()
                    .expect("stats")
                    .record((network_ns / 1000).clamp(1, 100_000_000));
            }
            publisher
                .send_copy(RelayToWorld {
                    msg,
                    network_ns,
                    host: hi as u32,
                    _pad: 0,
                })
                .map_err(|e| anyhow::anyhow!("relay send: {e:?}"))?;
        }
        notifier
            .notify()
            .map_err(|e| anyhow::anyhow!("notify: {e:?}"))?;
    }
    Ok(())
}
