//! Argument parsing and dispatch. Each subcommand is a few lines that call a library.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::{Args, Parser, Subcommand, ValueEnum};
use tracing_subscriber::Layer;

use firefleet_agent::fixture::Fixture;
use firefleet_common::presets;
use firefleet_common::scenario::Scenario;
use firefleet_common::wake::Wake;
use firefleet_ipc::supervise::Ipc;
use firefleet_ipc::{bench, floor};
use firefleet_supervisor::flight::Transport;

use crate::out;

#[derive(Parser, Debug)]
#[command(
    name = "firefleet",
    version,
    about = "UAV swarms fighting wildfires: one OS process per UAV over iceoryx2"
)]
pub struct Cli {
    #[command(subcommand)]
    pub cmd: Cmd,
}

#[derive(Subcommand, Debug)]
pub enum Cmd {
    /// Run a scenario (default: the paper-suppress-single preset, 10 agents).
    Run(RunArgs),
    /// List the built-in presets, or print one as a scenario file.
    Presets {
        /// Print this preset as a TOML scenario file that `--scenario` accepts.
        #[arg(long, value_name = "NAME")]
        show: Option<String>,
    },
    /// List the built-in control laws.
    Controllers {
        /// As JSON: [{"name", "description", "recommended"}].
        #[arg(long)]
        json: bool,
    },
    /// Run every scenario × controller × seed (in parallel, in-process) into one table with
    /// statistics, a report and a picture.
    Eval(firefleet_supervisor::eval::EvalArgs),
    /// Validate a scenario file (or a fault plan, which it says is one) without running it.
    Check { file: PathBuf },
    /// Re-render a run directory's pictures (PNG) from its files alone (an eval directory:
    /// eval.png, and eval-faults.png with several fault plans).
    Plot {
        /// The run directory (as `run --out DIR` left it).
        dir: PathBuf,
    },
    /// Watch a running ipc run live: sim time, ticks/s, the fire, one row per agent.
    Top {
        /// The run directory (default: the newest running run).
        dir: Option<PathBuf>,
    },
    /// Measure the control loop's tick latency against the iceoryx2 floor, per swarm size
    /// and broadcast size.
    Bench(bench::BenchArgs),
    /// Measure how the world's per-tick cost grows with the swarm and the terrain, by
    /// stage, in-process (docs/latency.md §6).
    Scale(firefleet_supervisor::scale::ScaleArgs),
    /// Fly agents of runs started on another machine: a daemon that waits for a run, spawns
    /// and reaps the agents it places here, and relays their traffic (docs/hosts.md).
    Host(firefleet_ipc::hosts::daemon::HostArgs),
    /// (internal) The world process of an ipc run, started by `run` (its config is in the
    /// FIREFLEET_WORLD_CONFIG environment variable).
    #[command(hide = true)]
    World,
    /// (internal) One agent process of an ipc run, started by `run` (its config is in the
    /// FIREFLEET_AGENT_CONFIG environment variable).
    #[command(hide = true)]
    Agent,
    /// (internal) The floor's world process, started by `bench`.
    #[command(hide = true)]
    FloorWorld(floor::FloorWorldArgs),
    /// (internal) One floor agent process, started by `bench`.
    #[command(hide = true)]
    FloorAgent(floor::FloorAgentArgs),
}

#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    /// Built-in preset to run (see `firefleet presets`).
    #[arg(long, value_name = "NAME", conflicts_with = "scenario")]
    pub preset: Option<String>,
    /// Scenario file (TOML); may start from a preset with `preset = "NAME"`.
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Number of UAVs (overrides the scenario).
    #[arg(long, value_name = "N")]
    pub agents: Option<usize>,
    /// Seed of the run (overrides the scenario); the same seed gives the same run.
    #[arg(long, value_name = "S")]
    pub seed: Option<u64>,
    /// Sim seconds to fly (overrides the scenario's duration_s).
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// Run directory (default: a fresh runs/<time>-<preset>-s<seed>). It must be new or
    /// empty: a run never overwrites another.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// With --out: replace an existing run directory whole.
    #[arg(long, requires = "out")]
    pub force: bool,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Do not render the pictures at the end (`firefleet plot DIR` renders them later).
    #[arg(long)]
    pub no_plots: bool,
    #[arg(long, value_enum, default_value_t = Transport::Ipc)]
    pub transport: Transport,
    /// Pace the run at F sim-seconds per wall-second (default: as fast as lockstep allows).
    #[arg(long, value_name = "F")]
    pub realtime_factor: Option<f64>,
    /// In-process: compute the agents' laws and step the vehicles on N threads each tick
    /// (default: every core, at most 8). The run is the same on any number (same hash).
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// Per-tick deadline for the agents' commands (ipc). A late agent that is still running is
    /// waited for longer (up to 20 deadlines), so a busy machine does not change a fault-free
    /// run; a stopped or hung one misses the tick and is flown by the failsafe.
    #[arg(long, value_name = "MS", default_value_t = firefleet_supervisor::plan::DEFAULT_TICK_DEADLINE_MS)]
    pub tick_deadline_ms: u64,
    /// How long a planned rejoin (a restart, the end of a hang) may take, wall seconds (ipc);
    /// past it the rejoin is reported as failed.
    #[arg(long, value_name = "S", default_value_t = firefleet_supervisor::plan::DEFAULT_REJOIN_TIMEOUT_S)]
    pub rejoin_timeout_s: f64,
    /// Fault plan (TOML): kill, term or hang agents or the world at sim times, with a
    /// restart policy (docs/faults.md).
    #[arg(long, value_name = "PLAN")]
    pub faults: Option<PathBuf>,
    /// The built-in control law every agent flies (see `firefleet controllers`); overrides
    /// the scenario's `[control] controller`.
    #[arg(long, value_name = "NAME")]
    pub controller: Option<String>,
    /// Fly every UAV with this program instead (started once per UAV as `sh -c 'exec CMD'`,
    /// speaking docs/protocol.md; its config is in FIREFLEET_AGENT_CONFIG).
    #[arg(long, value_name = "CMD", conflicts_with = "controller")]
    pub agent_cmd: Option<String>,
    /// Label of --agent-cmd agents in summary.json `controllers` (`external:NAME`).
    #[arg(long, value_name = "NAME", requires = "agent_cmd")]
    pub agent_label: Option<String>,
    /// How the run's processes wake each other (ipc): `datagram` (iceoryx2's default event,
    /// unix datagram sockets, every process in a WaitSet) or `semaphore` (a counting
    /// semaphore in shared memory per listener, a blocking wait; faster, built-in agents
    /// only). Both fly bit-identical trajectories (docs/latency.md). Default: the scenario's
    /// `[ipc] wake`, else datagram.
    #[arg(long, value_name = "PATH", value_parser = Wake::parse_swarm)]
    pub wake: Option<Wake>,
    /// Checkpoint the run every S sim seconds (and before each fault), so that a dead world is
    /// restored (with a fault plan's restart policy) and an interrupted run can be resumed
    /// (--resume); 0 turns checkpoints off.
    #[arg(long, value_name = "S", default_value_t = firefleet_supervisor::plan::DEFAULT_CHECKPOINT_EVERY_S)]
    pub checkpoint_every_s: f64,
    /// Continue the interrupted run in DIR (Ctrl-C, a killed supervisor) from its last
    /// checkpoint, into the same directory, with the flags it was started with.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["preset", "scenario", "agents", "seed", "duration", "out", "force", "faults", "controller", "agent_cmd", "transport", "wake", "hosts", "key_file"])]
    pub resume: Option<PathBuf>,
    /// With --resume: start the external programs the run directory names (shown when it
    /// would without this: a run directory from elsewhere can hold any command).
    #[arg(long, requires = "resume")]
    pub trust_commands: bool,
    /// Fly agents AGENTS (`5-9`, `1,3`) on another machine whose `firefleet host` daemon
    /// listens at ENDPOINT (`tcp/ADDRESS:PORT`): NAME=ENDPOINT:AGENTS. Repeatable; replaces
    /// the scenario's `[[hosts]]`. Needs --key-file.
    #[arg(long = "host", value_name = "NAME=ENDPOINT:AGENTS", value_parser = parse_host)]
    pub hosts: Vec<firefleet_common::scenario::HostPlacement>,
    /// The key file the hosts' daemons know too (chmod 600; never the key on a command line).
    #[arg(long, value_name = "FILE")]
    pub key_file: Option<PathBuf>,
    /// (testing) Make agent ID misbehave: ID=KIND, KIND one of nan, wrong-tick, silent,
    /// crash-at-start, hang-after-init, ignore-term, flood, forge-others, forge-stop.
    /// Repeatable.
    #[arg(long, value_name = "ID=KIND", hide = true, value_parser = parse_fixture)]
    pub agent_fixture: Vec<(usize, Fixture)>,
}

/// `NAME=tcp/ADDRESS:PORT:AGENTS`: the agents after the last `:`.
fn parse_host(s: &str) -> Result<firefleet_common::scenario::HostPlacement, String> {
    let (name, rest) = s
        .split_once('=')
        .ok_or("expected NAME=ENDPOINT:AGENTS (e.g. h1=tcp/198.18.0.2:7447:5-9)")?;
    let (endpoint, agents) = rest
        .rsplit_once(':')
        .ok_or("expected NAME=ENDPOINT:AGENTS (e.g. h1=tcp/198.18.0.2:7447:5-9)")?;
    firefleet_common::scenario::check_endpoint(endpoint)?;
    Ok(firefleet_common::scenario::HostPlacement {
        name: name.to_string(),
        endpoint: endpoint.to_string(),
        agents: firefleet_common::scenario::parse_agent_ids(agents)?,
    })
}

fn parse_fixture(s: &str) -> Result<(usize, Fixture), String> {
    let (id, kind) = s.split_once('=').ok_or("expected ID=KIND")?;
    let id = id.parse().map_err(|e| format!("agent id: {e}"))?;
    let kind = <Fixture as ValueEnum>::from_str(kind, true)?;
    Ok((id, kind))
}

/// An error and its causes on one line, each cause said once: an error whose message already
/// quotes its cause (`{path}: cannot read: {source}`) is not followed by that cause again.
pub fn error_text(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !text.contains(&c) {
            text += ": ";
            text += &c;
        }
    }
    text
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    init_tracing();
    match dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("firefleet: error: {}", error_text(&e));
            ExitCode::FAILURE
        }
    }
}

/// The log on stderr: `RUST_LOG` (default warnings), zenoh's own lines off unless named, and
/// the watcher that reports a host link's refusals (`firefleet_ipc::hosts::observe`).
fn init_tracing() {
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    let quiet: String = firefleet_ipc::hosts::observe::QUIET_TARGETS
        .iter()
        .map(|t| format!(",{t}=off"))
        .collect();
    let filter = match std::env::var("RUST_LOG") {
        Ok(v) if !v.trim().is_empty() => tracing_subscriber::EnvFilter::new(v),
        _ => tracing_subscriber::EnvFilter::new(format!("warn{quiet}")),
    };
    let fmt = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_filter(filter);
    let _ = tracing_subscriber::registry()
        .with(fmt)
        .with(firefleet_ipc::hosts::observe::layer())
        .try_init();
}

fn dispatch(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.cmd {
        Cmd::Run(args) => crate::run::run(&args),
        Cmd::Presets { show: None } => {
            for (name, what) in presets::PRESETS {
                out!("{name:24} {what}");
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Presets { show: Some(name) } => {
            let sc = Scenario::preset(&name)?;
            out!("# firefleet scenario: preset {name}");
            out!("# Run it with: firefleet run --scenario FILE");
            out!("{}", commented(sc.to_toml().trim_end()));
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Controllers { json } => {
            let laws = firefleet_agent::laws::LAWS;
            if json {
                let v: Vec<serde_json::Value> = laws
                    .iter()
                    .map(|l| {
                        serde_json::json!({
                            "name": l.name,
                            "description": l.description,
                            "recommended": l.recommended,
                        })
                    })
                    .collect();
                out!("{}", serde_json::to_string_pretty(&v)?);
            } else {
                // The two laws a user chooses between, then the variants of `sweep` that
                // docs/eval.md measures it against (each takes one of its choices out).
                let ablation = |name: &str| name.contains('-');
                for l in laws.iter().filter(|l| !ablation(l.name)) {
                    let rec = if l.recommended { " (recommended)" } else { "" };
                    out!("{:16} {}{rec}", l.name, l.description);
                }
                let ablations: Vec<_> = laws.iter().filter(|l| ablation(l.name)).collect();
                if !ablations.is_empty() {
                    out!("\nablations of sweep (docs/eval.md compares them with it):");
                    for l in ablations {
                        out!("  {:14} {}", l.name, l.description);
                    }
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Top { dir } => {
            crate::top::run(dir)?;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Eval(args) => {
            let exe = std::env::current_exe().context("locating the firefleet executable")?;
            let command = std::env::args().collect::<Vec<_>>().join(" ");
            let plan = firefleet_supervisor::eval::resolve(&args, exe, command, &Ipc)?;
            let o = firefleet_supervisor::eval::run(&plan, &Ipc)?;
            if let Err(e) = firefleet_plot::render_eval(&o.dir) {
                eprintln!("firefleet: warning: drawing eval.png: {e:#}");
            }
            if let Err(e) = firefleet_plot::render_eval_faults(&o.dir) {
                eprintln!("firefleet: warning: drawing eval-faults.png: {e:#}");
            }
            out!("{}", firefleet_supervisor::eval::ending(&o));
            Ok(if o.failed.is_empty() && !o.interrupted {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Cmd::World => {
            let c = firefleet_ipc::world::WorldConfig::from_env()?;
            firefleet_ipc::world::run(&c)?;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Agent => {
            let c = firefleet_ipc::agent::AgentConfig::from_env()?;
            firefleet_ipc::agent::run(&c)?;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Bench(b) => {
            let exe = std::env::current_exe().context("locating the firefleet executable")?;
            bench::run(&b, &exe)?;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Scale(a) => {
            let report = firefleet_supervisor::scale::run(&a)?;
            out!("{}", firefleet_supervisor::scale::table(&report));
            out!("results: {}", a.out.display());
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Host(h) => {
            let exe = std::env::current_exe().context("locating the firefleet executable")?;
            firefleet_ipc::hosts::daemon::main(&h, &exe)?;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::FloorWorld(a) => {
            floor::world_main(&a)?;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::FloorAgent(a) => {
            floor::agent_main(&a)?;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Plot { dir } => {
            let t0 = Instant::now();
            // An eval directory (`firefleet eval --out DIR`): its pictures from results.csv.
            if dir
                .join(firefleet_common::rundir::EVAL_RESULTS_CSV)
                .is_file()
            {
                let mut pngs = vec![firefleet_plot::render_eval(&dir)?];
                pngs.extend(firefleet_plot::render_eval_faults(&dir)?);
                out!(
                    "firefleet: drew {} files in {:.2} s: {}",
                    pngs.len(),
                    t0.elapsed().as_secs_f64(),
                    crate::run::list_paths(&pngs)
                );
                return Ok(ExitCode::SUCCESS);
            }
            let pngs = firefleet_plot::render(&dir).with_context(|| {
                format!(
                    "rendering the pictures and replay page of {}",
                    dir.display()
                )
            })?;
            out!(
                "firefleet: drew {} files in {:.2} s: {}",
                pngs.len(),
                t0.elapsed().as_secs_f64(),
                crate::run::list_paths(&pngs)
            );
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Check { file } => {
            if let Some(n) = fault_plan_faults(&file)? {
                out!(
                    "{}: ok, a fault plan ({n} fault entries): give it to `firefleet run --faults {}`",
                    file.display(),
                    file.display()
                );
                return Ok(ExitCode::SUCCESS);
            }
            let sc = Scenario::from_file(&file)?;
            crate::run::check_laws(&sc)
                .map_err(|e| anyhow::anyhow!("{}: {e:#}", file.display()))?;
            out!(
                "{}: ok ({} task, {} agents, {} s, seed {})",
                file.display(),
                sc.task.as_str(),
                sc.agents,
                sc.duration_s,
                sc.seed
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// `Some(entries)` when `file` is a fault plan rather than a scenario (its top level is only
/// `[[fault]]` tables and restart keys), checked as `--faults` checks it; `None` for anything
/// else (then it is checked as a scenario, which names what is wrong).
fn fault_plan_faults(file: &std::path::Path) -> anyhow::Result<Option<usize>> {
    const PLAN_KEYS: [&str; 5] = [
        "fault",
        "restart",
        "restart_delay_s",
        "max_restarts",
        "restart_window_s",
    ];
    let Ok(text) = firefleet_common::bounded::read_to_string(file, 1 << 20) else {
        return Ok(None);
    };
    let Ok(serde_json::Value::Object(top)) =
        firefleet_common::scenario::parse_toml::<serde_json::Value>(&text)
    else {
        return Ok(None);
    };
    if top.is_empty() || !top.keys().all(|k| PLAN_KEYS.contains(&k.as_str())) {
        return Ok(None);
    }
    let plan = firefleet_world::faults::FaultPlan::from_file(file)?;
    Ok(Some(plan.faults.len()))
}

/// What a scenario key means where its name does not say it all (`presets --show`).
const KEY_NOTES: &[(&str, &str)] = &[
    (
        "task",
        "track (follow the front) or suppress (put the fire out)",
    ),
    ("agents", "UAVs, one process each over ipc"),
    ("seed", "drives every random draw of the run"),
    ("duration_s", "sim time the UAVs fly"),
    ("dt_s", "vehicle and control step"),
    ("model", "a choice: see docs/presets.md"),
    (
        "ignitions",
        "[x_m, y_m] of each fire at the start of the pre-burn",
    ),
    ("head_rate_mps", "spread rate of the head of the fire"),
    ("residence_s", "how long a cell burns"),
    (
        "preburn_s",
        "the fire burns freely this long before the UAVs start",
    ),
    ("step_s", "fire step"),
    (
        "neighbourhood_cells",
        "a burning cell's neighbours lie within this many cells (1-8)",
    ),
    ("max_accel_mps2", "never commanded more; 0 = no limit"),
    (
        "fuel_map",
        "ESRI ASCII grid of spread multipliers (empty: uniform)",
    ),
    (
        "wind_dir_deg",
        "toward which the wind pushes, clockwise from north",
    ),
    ("tank_cells", "cells a full tank puts out (0: unlimited)"),
    ("refill_s", "time at a base to refill"),
    (
        "suppress_radius_m",
        "cells within this of a UAV are treated",
    ),
    ("c_damping", "c of the paper's u = -grad U - grad V - c p"),
    ("controller", "the built-in law (firefleet controllers)"),
    ("dead_repulsion_m", "how far UAVs keep from a dead one"),
    (
        "far_field_theta",
        "Barnes-Hut opening angle of the far field (0: exact)",
    ),
    ("range_m", "0 = unlimited"),
    ("region_m", "[x0, y0, x1, y1] where the UAVs start"),
    (
        "min_separation_m",
        "start: no two UAVs closer at t = 0; safety: closer is a near miss",
    ),
    (
        "wake",
        "datagram or semaphore: how processes wake each other",
    ),
    (
        "ignition_block_cells",
        "each ignition lights a square this many cells a side",
    ),
    (
        "alpha",
        "lattice: ignition chance per burning 4-neighbour and fire step",
    ),
    (
        "beta",
        "lattice: chance a burning cell keeps burning one fire step",
    ),
    (
        "delta_beta",
        "lattice: a treatment lowers beta by this for one fire step",
    ),
    (
        "on_cell_centres",
        "each UAV starts at the centre of its random point's cell",
    ),
];

/// Units from a key's suffix (every numeric key carries one).
const UNIT_SUFFIXES: &[(&str, &str)] = &[
    ("_cells_per_s", "cells per second"),
    ("_radps", "rad/s"),
    ("_mps2", "m/s²"),
    ("_mps", "m/s"),
    ("_kgm2", "kg·m²"),
    ("_kg", "kg"),
    ("_deg", "degrees"),
    ("_m2", "m²"),
    ("_m", "metres"),
    ("_s", "seconds"),
    ("_cells", "cells"),
];

/// `to_toml` text with a comment after each key: its unit and, for some, what it means.
fn commented(toml: &str) -> String {
    let mut out = String::new();
    for line in toml.lines() {
        let key = line.split_once(" = ").map(|(k, _)| k.trim());
        let note = key.and_then(|k| KEY_NOTES.iter().find(|(n, _)| *n == k).map(|(_, d)| *d));
        let unit = key.and_then(|k| {
            UNIT_SUFFIXES
                .iter()
                .find(|(suf, _)| k.ends_with(suf))
                .map(|(_, u)| *u)
        });
        out += line;
        match (unit, note) {
            (Some(u), Some(n)) => out += &format!("  # {u}; {n}"),
            (Some(u), None) => out += &format!("  # {u}"),
            (None, Some(n)) => out += &format!("  # {n}"),
            (None, None) => {}
        }
        out.push('\n');
    }
    out.trim_end().to_string()
}
