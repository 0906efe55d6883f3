//! `firefleet host`: the daemon on another machine (`docs/hosts.md`).
//!
//! dora's daemon is the model: the run's supervisor stays the one supervisor; a daemon waits
//! for a run, and then, for that run only, is the world of its host's agents. It
//! * makes a namespace of its own on its host (a private root, a lock, iceoryx2 services named
//!   and sized as the world's), so its agents speak the local protocol unchanged
//!   (`docs/protocol.md`): a Python or `--agent-cmd` agent runs here as it would beside the
//!   world;
//! * spawns, signals and reaps the agents the run places here, and reports each one's fate;
//! * relays: each broadcast that arrives from the run is published to its agents (down), each
//!   message its agents send goes to the run (up), with the stamps that separate the
//!   network's share of the round trip from the host's.
//!
//! It serves one run at a time (a second run's hello is refused, saying which run it serves),
//! ends that run's agents when the run says goodbye or its token goes (the run's supervisor
//! died, the link was cut), cleans up, and waits for the next. Only nodes that know the key
//! reach it; a node that does not is refused by zenoh and the refusal is logged on stderr.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use zenoh::Wait;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

use firefleet_common::agent_to_world::AgentMessageKind;
use firefleet_common::clock::Nanos;
use firefleet_common::scenario::check_endpoint;
use firefleet_common::supervisor_to_world::ExitKind;
use firefleet_common::wake::Wake;
use firefleet_supervisor::plan::AgentProgram;

use super::key::{self, Dictionary};
use super::wire::{
    DAEMON_ALIVE_PREFIX, DownFrame, HELLO_KEY, HOST_PROTOCOL_VERSION, HostToRun, Keys,
    MAX_UP_MESSAGES, RunToHost, UpFrame, UpMessage, decode_control, encode_control,
};
use super::zconf;
use crate::agent::AGENT_CONFIG_ENV;
use crate::namespace::{self as ffipc, RunIpc, RunLock};
use crate::spawn::{Pidfd, proc_state, secret_pipe, spawn_child_with, wait_exit};
use crate::world::{Broadcaster, CommandInbox};

#[derive(clap::Args, Debug, Clone)]
pub struct HostArgs {
    /// Where to wait for runs: tcp/ADDRESS:PORT (e.g. tcp/0.0.0.0:7447).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: String,
    /// The key file the runs must know too (never the key itself on a command line).
    #[arg(long, value_name = "FILE")]
    pub key_file: PathBuf,
    /// Serve this many runs, then exit (default: until SIGINT or SIGTERM).
    #[arg(long, value_name = "N")]
    pub runs: Option<u64>,
}

/// How long a run's agents have to exit after its goodbye before SIGKILL.
pub const AGENT_EXIT_GRACE: Duration = Duration::from_secs(3);
/// How long a SIGSTOPped agent may take to show as stopped.
pub const STOP_CONFIRM: Duration = Duration::from_secs(2);
/// How long the relay threads may take to make the host's services.
pub const SERVICES_TIMEOUT: Duration = Duration::from_secs(10);

/// What the daemon's loop waits for.
enum Input {
    Hello(Vec<u8>),
    Control(Vec<u8>),
    Exited {
        id: usize,
        incarnation: u32,
        exit: ExitKind,
    },
    /// The run's token went: its supervisor died, or the link was cut.
    RunGone,
    Stop,
}

/// Runs the daemon until a stop signal (or `--runs` runs). `exe` is the firefleet binary
/// built-in agents are started from.
pub fn main(args: &HostArgs, exe: &Path) -> anyhow::Result<()> {
    check_endpoint(&args.listen).map_err(|m| anyhow::anyhow!("--listen: {m}"))?;
    let key = key::load(&args.key_file)?;
    let root = ffipc::run_root()?;
    let (tx, rx) = mpsc::channel();
    start_signal_thread(tx.clone());
    let session = {
        // Zenoh reads the dictionary when the session opens; it is removed right after.
        let dict = Dictionary::write(&root, &key).context("writing the key's dictionary")?;
        let cfg = zconf::daemon(&args.listen, &key, &dict.path().display().to_string())
            .map_err(|e| anyhow::anyhow!("zenoh configuration: {e}"))?;
        zenoh::open(cfg)
            .wait()
            .map_err(|e| anyhow::anyhow!("cannot listen on {}: {e}", args.listen))?
    };
    let _alive = session
        .liveliness()
        .declare_token(format!("{DAEMON_ALIVE_PREFIX}/{}", session.zid()))
        .wait()
        .map_err(|e| anyhow::anyhow!("liveliness token: {e}"))?;
    let hello_tx = tx.clone();
    let _hellos = session
        .declare_subscriber(HELLO_KEY)
        .callback(move |s| {
            let _ = hello_tx.send(Input::Hello(s.payload().to_bytes().into_owned()));
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("subscriber: {e}"))?;
    // `firefleet bench --host`'s floor: pings answered for as long as the daemon lives.
    let _echo = super::echo::serve(&session)?;
    eprintln!(
        "firefleet host: listening on {} (pid {}, zenoh id {}); waiting for a run",
        args.listen,
        std::process::id(),
        session.zid()
    );
    let mut served = 0u64;
    while args.runs.is_none_or(|n| served < n) {
        match rx.recv() {
            Ok(Input::Hello(b)) => {
                let Some(h) = hello_of(&session, &b) else {
                    continue;
                };
                served += 1;
                let run_id = h.run_id.clone();
                match serve(&session, h, &rx, &tx, exe, &root) {
                    Ok(Served::Ended) => {
                        eprintln!("firefleet host: run {run_id} over; waiting for a run")
                    }
                    Ok(Served::Stopped) => break,
                    Err(e) => eprintln!("firefleet host: run {run_id}: {e:#}"),
                }
            }
            Ok(Input::Stop) | Err(_) => break,
            Ok(_) => {} // left over from a run already over
        }
    }
    eprintln!("firefleet host: stopped");
    Ok(())
}

/// A hello, parsed and checked; a refusal (another version) is answered at once.
struct Hello {
    run_id: String,
    host: String,
    swarm: usize,
    agents: Vec<usize>,
    views: bool,
}

fn hello_of(session: &zenoh::Session, b: &[u8]) -> Option<Hello> {
    let m: RunToHost = match decode_control(b) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("firefleet host: a hello that does not parse: {e}");
            return None;
        }
    };
    let RunToHost::Hello {
        version,
        run_id,
        host,
        swarm,
        agents,
        views,
    } = m
    else {
        return None;
    };
    let fine_id = ffipc::is_run_id(&run_id) && host.len() <= 32;
    if !fine_id {
        eprintln!("firefleet host: a hello with an impossible run id or host name");
        return None;
    }
    if version != HOST_PROTOCOL_VERSION || swarm == 0 || swarm > firefleet_common::MAX_AGENTS {
        reply(
            session,
            &Keys::new(&run_id, &host),
            &HostToRun::Refused {
                why: format!(
                    "host link version {version} ({HOST_PROTOCOL_VERSION} here), {swarm} agents"
                ),
            },
        );
        return None;
    }
    Some(Hello {
        run_id,
        host,
        swarm,
        agents,
        views,
    })
}

fn reply(session: &zenoh::Session, keys: &Keys, m: &HostToRun) {
    let r = session
        .put(&keys.to_run, encode_control(m))
        .congestion_control(CongestionControl::Block)
        .express(true)
        .wait();
    if let Err(e) = r {
        eprintln!("firefleet host: cannot answer the run: {e}");
    }
}

/// How serving a run ended.
enum Served {
    /// The run said goodbye, or is gone: wait for the next.
    Ended,
    /// A stop signal: the daemon ends.
    Stopped,
}

/// One agent process of the run.
struct Agent {
    incarnation: u32,
    pid: i32,
    pidfd: Option<Pidfd>,
}

/// The two relay threads of a run, and what they share.
struct Relays {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
    frames_down: Arc<AtomicU64>,
    lost_down: Arc<AtomicU64>,
}

impl Relays {
    fn end(self) -> (u64, u64) {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.threads {
            let _ = t.join();
        }
        (
            self.frames_down.load(Ordering::Relaxed),
            self.lost_down.load(Ordering::Relaxed),
        )
    }
}

/// The broadcasts this host delivered lately: (epoch, tick) → (the run's relay stamp, when
/// it was delivered here), so each answer goes up with the stamps of what it answers.
type Delivered = Arc<Mutex<Vec<((u32, u64), (u64, u64))>>>;
/// Ticks remembered (an answer older than this goes up untimed).
const DELIVERED_KEPT: usize = 16;

fn serve(
    session: &zenoh::Session,
    h: Hello,
    rx: &Receiver<Input>,
    tx: &Sender<Input>,
    exe: &Path,
    root: &Path,
) -> anyhow::Result<Served> {
    let keys = Keys::new(&h.run_id, &h.host);
    let ztry = |what: &'static str| move |e: zenoh::Error| anyhow::anyhow!("{what}: {e}");
    let ctl_tx = tx.clone();
    let _control = session
        .declare_subscriber(&keys.to_host)
        .callback(move |s| {
            let _ = ctl_tx.send(Input::Control(s.payload().to_bytes().into_owned()));
        })
        .wait()
        .map_err(ztry("control subscriber"))?;
    let gone_tx = tx.clone();
    let _run_watch = session
        .liveliness()
        .declare_subscriber(&keys.run_alive)
        .callback(move |s| {
            if s.kind() == SampleKind::Delete {
                let _ = gone_tx.send(Input::RunGone);
            }
        })
        .wait()
        .map_err(ztry("run watch"))?;
    // The host's own namespace for this run.
    let swept = ffipc::sweep_dead_runs(root);
    if !swept.is_empty() {
        tracing::info!(?swept, "removed leftovers of dead runs");
    }
    let local_id = ffipc::new_run_id();
    let lock = RunLock::acquire(root, &local_id).context("taking the host's run identity")?;
    let ipc = lock.ipc();
    let relays = start_relays(session, &keys, &ipc, &h)?;
    let _token = session
        .liveliness()
        .declare_token(&keys.host_alive)
        .wait()
        .map_err(ztry("liveliness token"))?;
    eprintln!(
        "firefleet host: serving run {} as {} (agents {:?}, local run {local_id})",
        h.run_id, h.host, h.agents
    );
    reply(
        session,
        &keys,
        &HostToRun::Welcome {
            version: HOST_PROTOCOL_VERSION,
            daemon_pid: std::process::id(),
        },
    );
    let mut agents: HashMap<usize, Agent> = HashMap::new();
    let cfg = ipc.config(true).context("iceoryx2 configuration")?;
    let mut served = Served::Ended;
    while let Ok(input) = rx.recv() {
        match input {
            Input::Hello(b) => {
                // Another run: this host serves one at a time.
                if let Ok(RunToHost::Hello { run_id, host, .. }) = decode_control::<RunToHost>(&b)
                    && ffipc::is_run_id(&run_id)
                    && run_id != h.run_id
                {
                    reply(
                        session,
                        &Keys::new(&run_id, &host),
                        &HostToRun::Refused {
                            why: format!("this host serves run {} now", h.run_id),
                        },
                    );
                }
            }
            Input::Control(b) => match decode_control::<RunToHost>(&b) {
                Ok(RunToHost::Spawn { program, config }) => {
                    let (id, incarnation) = (config.agent_id, config.incarnation);
                    let m = match spawn_agent(&program, *config, &ipc, exe, tx, &h) {
                        Ok(a) => {
                            let pid = a.pid as u32;
                            agents.insert(id, a);
                            HostToRun::Spawned {
                                id,
                                incarnation,
                                pid,
                            }
                        }
                        Err(e) => HostToRun::SpawnFailed {
                            id,
                            incarnation,
                            error: format!("{e:#}"),
                        },
                    };
                    reply(session, &keys, &m);
                }
                Ok(RunToHost::Signal {
                    id,
                    incarnation,
                    sig,
                    seq,
                }) => {
                    let ok = match agents.get(&id) {
                        Some(a) if a.incarnation == incarnation => signal(a, sig),
                        _ => false,
                    };
                    reply(session, &keys, &HostToRun::Signalled { seq, ok });
                }
                Ok(RunToHost::Bye) => break,
                Ok(RunToHost::Hello { .. }) => {} // the run's own, again
                Err(e) => eprintln!("firefleet host: a control message that does not parse: {e}"),
            },
            Input::Exited {
                id,
                incarnation,
                exit,
            } => {
                if agents
                    .get(&id)
                    .is_some_and(|a| a.incarnation == incarnation)
                {
                    agents.remove(&id);
                }
                if !exit.is_clean() {
                    let dead = ffipc::remove_dead_nodes_of::<ipc::Service>(&cfg);
                    tracing::info!(?dead, "removed stale resources");
                }
                reply(
                    session,
                    &keys,
                    &HostToRun::Exited {
                        id,
                        incarnation,
                        exit,
                    },
                );
            }
            Input::RunGone => {
                eprintln!(
                    "firefleet host: run {} is gone; ending its agents",
                    h.run_id
                );
                break;
            }
            Input::Stop => {
                served = Served::Stopped;
                break;
            }
        }
    }
    end_agents(&mut agents, rx, &keys, session);
    let (frames_down, lost_down) = relays.end();
    reply(
        session,
        &keys,
        &HostToRun::Stats {
            frames_down,
            lost_down,
        },
    );
    drop(lock);
    ffipc::remove_run(root, &local_id);
    Ok(served)
}

/// Starts the down and up relay threads; returns once both have made their services.
fn start_relays(
    session: &zenoh::Session,
    keys: &Keys,
    ipc: &RunIpc,
    h: &Hello,
) -> anyhow::Result<Relays> {
    let stop = Arc::new(AtomicBool::new(false));
    let frames_down = Arc::new(AtomicU64::new(0));
    let lost_down = Arc::new(AtomicU64::new(0));
    let delivered: Delivered = Arc::new(Mutex::new(Vec::new()));
    let (ready_tx, ready_rx) = mpsc::channel::<Result<(), String>>();
    let down_sub = session
        .declare_subscriber(&keys.down)
        .with(zenoh::handlers::FifoChannel::new(64))
        .wait()
        .map_err(|e| anyhow::anyhow!("down subscriber: {e}"))?;
    let up_pub = session
        .declare_publisher(keys.up.clone())
        .congestion_control(CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(|e| anyhow::anyhow!("up publisher: {e}"))?;
    let mut threads = Vec::new();
    {
        let (ipc, stop, ready, delivered) = (
            ipc.clone(),
            stop.clone(),
            ready_tx.clone(),
            delivered.clone(),
        );
        let (frames, lost) = (frames_down.clone(), lost_down.clone());
        let (swarm, views) = (h.swarm, h.views);
        threads.push(std::thread::spawn(move || {
            let r = down(
                &ipc, swarm, views, &down_sub, &stop, &ready, &delivered, &frames, &lost,
            );
            if let Err(e) = r {
                let _ = ready.send(Err(format!("{e:#}")));
                eprintln!("firefleet host: the down relay stopped: {e:#}");
            }
        }));
    }
    {
        let (ipc, stop, ready, delivered) = (ipc.clone(), stop.clone(), ready_tx, delivered);
        let swarm = h.swarm;
        threads.push(std::thread::spawn(move || {
            if let Err(e) = up(&ipc, swarm, &up_pub, &stop, &ready, &delivered) {
                let _ = ready.send(Err(format!("{e:#}")));
                eprintln!("firefleet host: the up relay stopped: {e:#}");
            }
        }));
    }
    let relays = Relays {
        stop,
        threads,
        frames_down,
        lost_down,
    };
    for _ in 0..2 {
        match ready_rx.recv_timeout(SERVICES_TIMEOUT) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                relays.end();
                bail!("the host's services: {e}");
            }
            Err(_) => {
                relays.end();
                bail!("the host's services were not made within {SERVICES_TIMEOUT:?}");
            }
        }
    }
    Ok(relays)
}

fn node(ipc: &RunIpc, name: &str) -> anyhow::Result<Node<ipc::Service>> {
    let cfg = ipc.config(true).context("iceoryx2 configuration")?;
    ipc.guard_segments()?;
    let node = NodeBuilder::new()
        .name(&NodeName::new(name).map_err(|e| anyhow::anyhow!("node name: {e:?}"))?)
        .config(&cfg)
        // The daemon takes the stop signals itself (a sigwait thread).
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("node: {e:?}"))?;
    ipc.guard_segments()?;
    Ok(node)
}

/// Down: each frame from the run, published to this host's agents (views first, then the
/// broadcast and its wake-up, as the world does).
#[allow(clippy::too_many_arguments)]
fn down(
    ipc: &RunIpc,
    swarm: usize,
    views: bool,
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    stop: &AtomicBool,
    ready: &Sender<Result<(), String>>,
    delivered: &Delivered,
    frames: &AtomicU64,
    lost: &AtomicU64,
) -> anyhow::Result<()> {
    let node = node(ipc, "host-down")?;
    let out = Broadcaster::open(
        &node,
        swarm,
        firefleet_common::limits::MAX_BROADCAST_CELLS,
        views,
    )
    .map_err(|e| anyhow::anyhow!("{e}"))?;
    let _ = ready.send(Ok(()));
    let mut last_seq: Option<u64> = None;
    let mut rows: Vec<firefleet_common::world_to_agent::HeardVehicle> = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        let Ok(Some(s)) = sub.recv_timeout(Duration::from_millis(200)) else {
            continue;
        };
        let f = match DownFrame::decode(&s.payload().to_bytes()) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("firefleet host: a down frame that does not decode: {e}");
                continue;
            }
        };
        frames.fetch_add(1, Ordering::Relaxed);
        if let Some(prev) = last_seq
            && f.seq > prev + 1
        {
            lost.fetch_add(f.seq - prev - 1, Ordering::Relaxed);
        }
        last_seq = Some(f.seq);
        if let Some((vh, frame_rows)) = &f.views {
            let n = vh.agents as usize;
            rows.clear();
            rows.resize(n * n, Default::default());
            for (id, row) in frame_rows {
                let id = *id as usize;
                if id < n && row.len() == n {
                    rows[id * n..(id + 1) * n].copy_from_slice(row);
                }
            }
            out.publish_views(*vh, &rows)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        let host_in_ns = Nanos::monotonic().0;
        {
            let mut d = delivered.lock().expect("delivered");
            if d.len() == DELIVERED_KEPT {
                d.remove(0);
            }
            d.push((
                (f.header.epoch, f.header.tick),
                (f.relay_out_ns, host_in_ns),
            ));
        }
        let header = f.header;
        // The world's header as it was (`publish` stamps the moment it goes out here).
        out.publish(|h| *h = header, &f.cells)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    Ok(())
}

/// How long the up relay holds a tick's first commands for the rest of them (see [`up`]).
pub const UP_LINGER: Duration = Duration::from_micros(1000);

/// Up: every message this host's agents send, to the run. One frame per tick where it can:
/// the commands of a tick are held until as many have come as the tick before had (the
/// host's agents that answer), or for at most [`UP_LINGER`] after the first, so a tick costs
/// one network send instead of one per wake-up. A hello, or a tick whose agents fall
/// behind, goes at once or after the linger: nothing waits longer, far below any deadline.
fn up(
    ipc: &RunIpc,
    swarm: usize,
    publisher: &zenoh::pubsub::Publisher<'static>,
    stop: &AtomicBool,
    ready: &Sender<Result<(), String>>,
    delivered: &Delivered,
) -> anyhow::Result<()> {
    let node = node(ipc, "host-up")?;
    let inbox = CommandInbox::open(&node, swarm, 0).map_err(|e| anyhow::anyhow!("{e}"))?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))?;
    let _guard = waitset
        .attach_notification(&inbox.listener)
        .map_err(|e| anyhow::anyhow!("waitset attach: {e:?}"))?;
    let _ = ready.send(Ok(()));
    let mut seq = 0u64;
    let mut messages: Vec<UpMessage> = Vec::new();
    // The tick being answered, its commands so far (sent or held), and the last tick's count.
    let (mut tick, mut answered, mut expect) = (0u64, 0usize, 0usize);
    let mut hello = false;
    let mut held_since: Option<Instant> = None;
    while !stop.load(Ordering::Relaxed) {
        let timeout = match held_since {
            Some(t) => UP_LINGER.saturating_sub(t.elapsed()),
            None => Duration::from_millis(200),
        };
        let r = waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout)
            .map_err(|e| anyhow::anyhow!("wait: {e:?}"))?;
        if r == WaitSetRunResult::TerminationRequest {
            break;
        }
        // Drain until a try_wait finds nothing (iceoryx2 0.10's lost wake-up: see the world).
        for _ in 0..crate::world::MAX_DRAIN_ROUNDS {
            let events = inbox
                .listener
                .try_wait(|_| {})
                .map_err(|e| anyhow::anyhow!("listener: {e:?}"))?;
            while messages.len() < MAX_UP_MESSAGES {
                let Some(s) = inbox
                    .commands
                    .receive()
                    .map_err(|e| anyhow::anyhow!("receive: {e:?}"))?
                else {
                    break;
                };
                let msg = *s.payload();
                drop(s);
                let stamps = delivered
                    .lock()
                    .expect("delivered")
                    .iter()
                    .rev()
                    .find(|((_, tick), _)| *tick == msg.tick && msg.kind == 2)
                    .map(|(_, st)| *st);
                let (relay_out_ns, host_in_ns) = stamps.unwrap_or((0, 0));
                if msg.kind != AgentMessageKind::Command.code() {
                    hello = true;
                } else if msg.tick == tick {
                    answered += 1;
                } else if msg.tick > tick || tick - msg.tick > 1 {
                    // A new tick (or a world restored to an earlier one); a command one tick
                    // late counts for nothing.
                    (tick, expect, answered) = (msg.tick, answered, 1);
                }
                messages.push(UpMessage {
                    msg,
                    relay_out_ns,
                    host_in_ns,
                    host_out_ns: 0,
                });
            }
            if events == 0 {
                break;
            }
        }
        if messages.is_empty() {
            continue;
        }
        let held = *held_since.get_or_insert_with(Instant::now);
        let full = messages.len() >= MAX_UP_MESSAGES;
        if !hello && !full && answered < expect && held.elapsed() < UP_LINGER {
            continue;
        }
        (held_since, hello) = (None, false);
        let now = Nanos::monotonic().0;
        for m in &mut messages {
            m.host_out_ns = now;
        }
        seq += 1;
        let frame = UpFrame {
            seq,
            messages: std::mem::take(&mut messages),
        };
        publisher
            .put(frame.encode())
            .wait()
            .map_err(|e| anyhow::anyhow!("up put: {e}"))?;
    }
    Ok(())
}

/// Starts one agent of the run on this host, in the host's namespace, a child of this
/// daemon (it dies with it), and a thread that reaps it.
fn spawn_agent(
    program: &AgentProgram,
    mut config: crate::agent::AgentConfig,
    ipc: &RunIpc,
    exe: &Path,
    tx: &Sender<Input>,
    h: &Hello,
) -> anyhow::Result<Agent> {
    let (id, incarnation) = (config.agent_id, config.incarnation);
    if !h.agents.contains(&id) {
        bail!("agent {id} is not placed on this host");
    }
    config.ipc = ipc.clone();
    config.supervisor_pid = std::process::id();
    // This host's services are iceoryx2's default ones (`docs/hosts.md`).
    config.wake = Wake::Datagram;
    let mut cmd = match program {
        AgentProgram::BuiltIn { .. } => {
            let mut c = Command::new(exe);
            c.arg("agent");
            c
        }
        AgentProgram::External { command, .. } => {
            let mut c = Command::new("/bin/sh");
            c.arg("-c").arg(format!("exec {command}"));
            c
        }
    };
    cmd.env(AGENT_CONFIG_ENV, config.to_env_value());
    cmd.stdout(Stdio::inherit());
    let token = secret_pipe(config.token).context("the token's pipe")?;
    let mut child = spawn_child_with(cmd, false, Some(&token)).context("spawning")?;
    drop(token);
    let pid = child.id() as i32;
    let pidfd = Pidfd::open(pid).ok();
    let tx = tx.clone();
    std::thread::spawn(move || {
        let exit = wait_exit(&mut child);
        let _ = tx.send(Input::Exited {
            id,
            incarnation,
            exit,
        });
    });
    Ok(Agent {
        incarnation,
        pid,
        pidfd,
    })
}

/// Sends `sig`; a SIGSTOP returns once the process is seen stopped (bounded).
fn signal(a: &Agent, sig: i32) -> bool {
    let sent = a.pidfd.as_ref().is_some_and(|fd| fd.signal(sig));
    if sent && sig == libc::SIGSTOP {
        let until = Instant::now() + STOP_CONFIRM;
        while proc_state(a.pid).is_some_and(|s| s != 'T' && s != 't' && s != 'Z')
            && Instant::now() < until
        {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    sent
}

/// Ends every agent still running: SIGTERM, a grace, SIGKILL, each exit reported.
fn end_agents(
    agents: &mut HashMap<usize, Agent>,
    rx: &Receiver<Input>,
    keys: &Keys,
    session: &zenoh::Session,
) {
    for (sig, grace) in [
        (libc::SIGTERM, AGENT_EXIT_GRACE),
        (libc::SIGKILL, AGENT_EXIT_GRACE),
    ] {
        if agents.is_empty() {
            return;
        }
        for a in agents.values() {
            if let Some(fd) = &a.pidfd {
                // A stopped agent gets SIGCONT too, or it would never see the SIGTERM.
                fd.signal(libc::SIGCONT);
                fd.signal(sig);
            }
        }
        let until = Instant::now() + grace;
        while !agents.is_empty() {
            let Some(left) = until.checked_duration_since(Instant::now()) else {
                break;
            };
            if let Ok(Input::Exited {
                id,
                incarnation,
                exit,
            }) = rx.recv_timeout(left)
            {
                agents.remove(&id);
                reply(
                    session,
                    keys,
                    &HostToRun::Exited {
                        id,
                        incarnation,
                        exit,
                    },
                );
            }
        }
    }
}

/// SIGINT, SIGTERM and SIGHUP stop the daemon (its agents end with it, in order).
fn start_signal_thread(tx: Sender<Input>) {
    let set = firefleet_supervisor::signals::block_stop_signals();
    std::thread::spawn(move || {
        let mut sig: libc::c_int = 0;
        // SAFETY: `set` is a valid, initialised sigset.
        while unsafe { libc::sigwait(&set, &mut sig) } == 0 {
            if tx.send(Input::Stop).is_err() {
                return;
            }
        }
    });
}
