//! The agent process (`firefleet agent`, started by the supervisor): one UAV's flight
//! computer. It waits for the world's broadcast (event-driven, in a WaitSet), computes its
//! command from exactly what it observes, and sends it back, once per tick.
//!
//! It dies with its supervisor (`PR_SET_PDEATHSIG`, set before exec, plus a parent check on
//! every wake-up) and exits cleanly on SIGTERM (the WaitSet reports the termination request).
//! Fixtures (`--fixture`) turn it into a deliberately misbehaving agent for the tests.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use firefleet_common::agent_to_world::AgentToWorld;
use firefleet_common::ipc::{self as ffipc, HELLO_TICK};
use firefleet_common::world_to_agent::WorldToAgentHeader;
use firefleet_common::{CellIndex, Control, Scenario};

use crate::command;
use crate::control::Observation;

/// How long an agent keeps trying to open the world's services.
pub const OPEN_TIMEOUT: Duration = Duration::from_secs(30);
/// Bound on drain rounds per wake-up.
pub const MAX_DRAIN_ROUNDS: usize = 64;
/// Longest wait between two checks that the supervisor still lives.
pub const LIVENESS_PERIOD: Duration = Duration::from_millis(500);

/// Deliberate misbehaviour, for tests of the world's and supervisor's defences.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Fixture {
    /// Sends NaN commands.
    Nan,
    /// Answers for a tick far in the future.
    WrongTick,
    /// Connects, then never answers.
    Silent,
    /// Exits with status 3 before connecting.
    CrashAtStart,
    /// Connects, then hangs (sleeps) forever.
    HangAfterInit,
    /// Ignores SIGTERM (needs SIGKILL).
    IgnoreTerm,
    /// Sends 50 commands per tick.
    Flood,
}

#[derive(Clone, Debug)]
pub struct AgentArgs {
    pub run_id: String,
    pub id: usize,
    pub incarnation: u32,
    pub scenario: PathBuf,
    /// The supervisor's pid: if the parent changes, the supervisor died.
    pub parent_pid: u32,
    pub fixture: Option<Fixture>,
}

#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("scenario: {0}")]
    Scenario(#[from] firefleet_common::ScenarioError),
    #[error("agent id {id} is out of range for {agents} agents")]
    BadId { id: usize, agents: usize },
    #[error("iceoryx2: {0}")]
    Ipc(String),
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

pub fn run(args: &AgentArgs) -> Result<AgentEnd, AgentError> {
    if args.fixture == Some(Fixture::CrashAtStart) {
        std::process::exit(3);
    }
    let mode = if args.fixture == Some(Fixture::IgnoreTerm) {
        // SAFETY: setting a signal disposition to SIG_IGN.
        unsafe { libc::signal(libc::SIGTERM, libc::SIG_IGN) };
        SignalHandlingMode::Disabled
    } else {
        SignalHandlingMode::HandleTerminationRequests
    };
    let sc = Scenario::from_file(&args.scenario)?;
    if args.id >= sc.agents {
        return Err(AgentError::BadId {
            id: args.id,
            agents: sc.agents,
        });
    }
    let cfg = ffipc::config(&args.run_id, true).map_err(|e| AgentError::Ipc(e.to_string()))?;
    let node = ipc!(
        "node",
        NodeBuilder::new()
            .name(&ipc!(
                "node name",
                NodeName::new(&ffipc::agent_node_name(args.id))
            ))
            .config(&cfg)
            .signal_handling_mode(mode)
            .create::<ipc::Service>()
    );
    let t0 = Instant::now();
    // The supervisor starts agents only once the world has created every service, so the
    // first open normally succeeds; retry briefly anyway (bounded).
    macro_rules! open {
        ($b:expr, $what:expr) => {{
            loop {
                match $b {
                    Ok(s) => break s,
                    Err(e) if t0.elapsed() >= OPEN_TIMEOUT || !parent_alive(args.parent_pid) => {
                        return Err(AgentError::Ipc(format!("open {}: {e:?}", $what)));
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(20)),
                }
            }
        }};
    }
    let svc =
        |s: &str| ServiceName::new(s).map_err(|e| AgentError::Ipc(format!("service name: {e:?}")));
    let bc = open!(
        node.service_builder(&svc(ffipc::SVC_BROADCAST)?)
            .publish_subscribe::<[CellIndex]>()
            .user_header::<WorldToAgentHeader>()
            .open(),
        "broadcast"
    );
    let bc_sub = ipc!("broadcast subscriber", bc.subscriber_builder().create());
    let bc_ev = open!(
        node.service_builder(&svc(ffipc::SVC_BROADCAST_EVENT)?)
            .event()
            .open(),
        "broadcast event"
    );
    let bc_listener = ipc!("broadcast listener", bc_ev.listener_builder().create());
    let cmd = open!(
        node.service_builder(&svc(ffipc::SVC_COMMAND)?)
            .publish_subscribe::<AgentToWorld>()
            .open(),
        "command"
    );
    let cmd_pub = ipc!("command publisher", cmd.publisher_builder().create());
    let cmd_ev = open!(
        node.service_builder(&svc(ffipc::SVC_COMMAND_EVENT)?)
            .event()
            .open(),
        "command event"
    );
    let cmd_notifier = ipc!("command notifier", cmd_ev.notifier_builder().create());
    let waitset = ipc!(
        "waitset",
        WaitSetBuilder::new()
            .signal_handling_mode(mode)
            .create::<ipc::Service>()
    );
    let _guard = ipc!("waitset attach", waitset.attach_notification(&bc_listener));

    let pid = std::process::id();
    let msg = |tick: u64, control: Control, received_ns: u64| AgentToWorld {
        agent_id: args.id as u32,
        incarnation: args.incarnation,
        pid,
        _pad: 0,
        tick,
        control,
        received_ns,
        sent_ns: ffipc::monotonic_ns(),
    };
    ipc!(
        "hello",
        cmd_pub.send_copy(msg(HELLO_TICK, Control::default(), 0))
    );
    ipc!("notify", cmd_notifier.notify());

    if args.fixture == Some(Fixture::HangAfterInit) {
        while parent_alive(args.parent_pid) {
            std::thread::sleep(LIVENESS_PERIOD);
        }
        return Ok(AgentEnd::Orphaned);
    }

    let mut alive = vec![false; sc.agents];
    let mut last_tick = None;
    loop {
        let r = ipc!(
            "wait",
            waitset.wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                LIVENESS_PERIOD
            )
        );
        if r == WaitSetRunResult::TerminationRequest {
            return Ok(AgentEnd::Terminated);
        }
        if !parent_alive(args.parent_pid) {
            return Ok(AgentEnd::Orphaned);
        }
        // Events first, then keep only the newest sample. Drain until a try_wait finds no
        // event, so iceoryx2 0.10's listener flag is clear before the next sleep (see the
        // world's `Io::drain` for the lost wake-up this prevents).
        let mut latest = None;
        for _ in 0..MAX_DRAIN_ROUNDS {
            let events = ipc!("listener", bc_listener.try_wait(|_| {}));
            while let Some(s) = ipc!("receive", bc_sub.receive()) {
                latest = Some(s);
            }
            if events == 0 {
                break;
            }
        }
        let Some(sample) = latest else { continue };
        let received_ns = ffipc::monotonic_ns();
        let h = sample.user_header();
        if h.done != 0 {
            return Ok(AgentEnd::RunDone);
        }
        if last_tick == Some(h.tick) || args.fixture == Some(Fixture::Silent) {
            continue;
        }
        last_tick = Some(h.tick);
        let agents = (h.agents as usize).min(sc.agents);
        for (id, a) in alive.iter_mut().enumerate().take(agents) {
            *a = h.is_alive(id);
        }
        let obs = Observation {
            id: args.id,
            vehicles: &h.vehicles[..agents],
            alive: &alive[..agents],
            front: h.front,
            burning: sample.payload(),
            cell_m: sc.terrain.cell_m,
        };
        let mut u = command(&sc, &obs);
        let mut tick = h.tick;
        match args.fixture {
            Some(Fixture::Nan) => {
                u = Control {
                    ux_mps2: f64::NAN,
                    uy_mps2: 0.0,
                }
            }
            Some(Fixture::WrongTick) => tick += 1000,
            _ => {}
        }
        drop(sample);
        let copies = if args.fixture == Some(Fixture::Flood) {
            50
        } else {
            1
        };
        for _ in 0..copies {
            ipc!("send", cmd_pub.send_copy(msg(tick, u, received_ns)));
            ipc!("notify", cmd_notifier.notify());
        }
    }
}
