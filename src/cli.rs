//! Argument parsing and dispatch. Each subcommand is a few lines that call a library.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};

use firefleet_agent::process::{AgentArgs, Fixture};
use firefleet_common::presets;
use firefleet_common::scenario::Scenario;
use firefleet_supervisor::faults::FaultPlan;
use firefleet_supervisor::ipc_run::{self, IpcOptions};
use firefleet_supervisor::summary::{Summary, TickLatency};
use firefleet_supervisor::{bench, floor, inproc, rundir, signals};
use firefleet_world::process::WorldArgs;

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
    /// Validate a scenario file without running it.
    Check { file: PathBuf },
    /// Re-render a run directory's pictures (PNG) from its files alone.
    Plot {
        /// The run directory (as `run --out DIR` left it).
        dir: PathBuf,
    },
    /// (internal) The world process of an ipc run, started by `run`.
    #[command(hide = true)]
    World(WorldRole),
    /// (internal) One agent process of an ipc run, started by `run`.
    #[command(hide = true)]
    Agent(AgentRole),
    /// Measure the control loop's tick latency against the iceoryx2 floor, per swarm size
    /// and broadcast size.
    Bench(bench::BenchArgs),
    /// (internal) The floor's world process, started by `bench`.
    #[command(hide = true)]
    FloorWorld(floor::FloorWorldArgs),
    /// (internal) One floor agent process, started by `bench`.
    #[command(hide = true)]
    FloorAgent(floor::FloorAgentArgs),
}

#[derive(Args, Debug)]
pub struct WorldRole {
    #[arg(long)]
    run_id: String,
    #[arg(long)]
    scenario: PathBuf,
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    tick_deadline_ms: u64,
    #[arg(long)]
    realtime_factor: Option<f64>,
    #[arg(long, default_value_t = 60.0)]
    startup_timeout_s: f64,
    #[arg(long, value_delimiter = ',')]
    pause_at_s: Vec<f64>,
    #[arg(long)]
    synthetic_cells: Option<usize>,
}

#[derive(Args, Debug)]
pub struct AgentRole {
    #[arg(long)]
    run_id: String,
    #[arg(long)]
    id: usize,
    #[arg(long, default_value_t = 0)]
    incarnation: u32,
    #[arg(long)]
    scenario: PathBuf,
    #[arg(long)]
    parent_pid: u32,
    #[arg(long, value_enum)]
    fixture: Option<Fixture>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Transport {
    /// One OS process per UAV plus a world process, over iceoryx2 shared memory.
    Ipc,
    /// Everything in this process (the bit-exact reference).
    Inproc,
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
    /// Run directory (default: a fresh runs/<time>-<preset>-s<seed>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Do not render the pictures at the end (`firefleet plot DIR` renders them later).
    #[arg(long)]
    pub no_plots: bool,
    #[arg(long, value_enum, default_value_t = Transport::Ipc)]
    pub transport: Transport,
    /// Pace the world at F sim-seconds per wall-second (default: as fast as lockstep allows).
    #[arg(long, value_name = "F")]
    pub realtime_factor: Option<f64>,
    /// Per-tick deadline for the agents' commands (ipc). A late agent that is still running is
    /// waited for longer (up to 20 deadlines), so a busy machine does not change a fault-free
    /// run; a stopped or hung one misses the tick and is flown by the failsafe.
    #[arg(long, value_name = "MS", default_value_t = 200)]
    pub tick_deadline_ms: u64,
    /// Fault plan (TOML): kill, term or hang agents or the world at sim times, with a
    /// restart policy. See `supervisor/src/faults.rs` or the README for the format.
    #[arg(long, value_name = "PLAN")]
    pub faults: Option<PathBuf>,
    /// (testing) Make agent ID misbehave: ID=KIND, KIND one of nan, wrong-tick, silent,
    /// crash-at-start, hang-after-init, ignore-term, flood. Repeatable.
    #[arg(long, value_name = "ID=KIND", hide = true, value_parser = parse_fixture)]
    pub agent_fixture: Vec<(usize, Fixture)>,
}

fn parse_fixture(s: &str) -> Result<(usize, Fixture), String> {
    let (id, kind) = s.split_once('=').ok_or("expected ID=KIND")?;
    let id = id.parse().map_err(|e| format!("agent id: {e}"))?;
    let kind = <Fixture as ValueEnum>::from_str(kind, true)?;
    Ok((id, kind))
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    init_tracing();
    match dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("firefleet: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

fn dispatch(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.cmd {
        Cmd::Run(args) => run(&args),
        Cmd::Presets { show: None } => {
            for (name, what) in presets::PRESETS {
                println!("{name:24} {what}");
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Presets { show: Some(name) } => {
            let sc = Scenario::preset(&name)?;
            println!("# firefleet scenario: preset {name}");
            println!("# Run it with: firefleet run --scenario FILE");
            print!("{}", sc.to_toml());
            Ok(ExitCode::SUCCESS)
        }
        Cmd::World(w) => {
            let args = WorldArgs {
                run_id: w.run_id,
                scenario: w.scenario,
                out_dir: w.out,
                tick_deadline_ms: w.tick_deadline_ms,
                realtime_factor: w.realtime_factor,
                startup_timeout_s: w.startup_timeout_s,
                pause_at_s: w.pause_at_s,
                synthetic_cells: w.synthetic_cells,
            };
            let outcome = firefleet_world::process::run(&args)?;
            Ok(if outcome.completed {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(3)
            })
        }
        Cmd::Agent(a) => {
            let args = AgentArgs {
                run_id: a.run_id,
                id: a.id,
                incarnation: a.incarnation,
                scenario: a.scenario,
                parent_pid: a.parent_pid,
                fixture: a.fixture,
            };
            firefleet_agent::process::run(&args)?;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Bench(b) => {
            let exe = std::env::current_exe().context("locating the firefleet executable")?;
            bench::run(&b, &exe)?;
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
            let pngs = firefleet_plot::render(&dir)
                .with_context(|| format!("rendering the pictures of {}", dir.display()))?;
            println!(
                "firefleet: {} pictures in {:.2} s: {}",
                pngs.len(),
                t0.elapsed().as_secs_f64(),
                list_paths(&pngs)
            );
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Check { file } => {
            let sc = Scenario::from_file(&file)?;
            println!(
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

/// The scenario a run uses: file or preset, then the command-line overrides, validated.
pub fn resolve_scenario(args: &RunArgs) -> anyhow::Result<Scenario> {
    let mut sc = match (&args.scenario, &args.preset) {
        (Some(file), _) => Scenario::from_file(file)?,
        (None, Some(name)) => Scenario::preset(name)?,
        (None, None) => Scenario::preset(presets::DEFAULT_PRESET)?,
    };
    if let Some(n) = args.agents {
        sc.agents = n;
    }
    if let Some(s) = args.seed {
        sc.seed = s;
    }
    if let Some(d) = args.duration {
        sc.duration_s = d;
    }
    if let Err((key, msg)) = sc.validate() {
        let flag = match key.as_str() {
            "agents" => "--agents",
            "duration_s" => "--duration",
            _ => "",
        };
        if flag.is_empty() {
            bail!("`{key}`: {msg}");
        }
        bail!("{flag}: {msg}");
    }
    Ok(sc)
}

fn run(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let sc = resolve_scenario(args)?;
    let faults = match &args.faults {
        Some(p) => {
            if args.transport == Transport::Inproc {
                bail!(
                    "--faults needs the ipc transport (there are no processes to kill in-process)"
                );
            }
            let plan = FaultPlan::from_file(p)?;
            plan.schedule(sc.agents, sc.seed)
                .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
            Some(plan)
        }
        None => None,
    };
    if args.transport == Transport::Ipc {
        // Before anything is created: a run that cannot open its connections fails up front.
        ipc_run::ensure_fd_limit(sc.agents)?;
    }
    let label = format!(
        "{}-s{}",
        sc.preset.as_deref().unwrap_or("scenario"),
        sc.seed
    );
    let dir = rundir::create(args.out.as_deref(), &label).context("creating the run directory")?;
    std::fs::write(dir.join("scenario.toml"), sc.to_toml()).context("writing scenario.toml")?;
    let transport = match args.transport {
        Transport::Ipc => "ipc",
        Transport::Inproc => "inproc",
    };
    println!(
        "firefleet: {} ({}), {} agents, seed {}, transport {} -> {}",
        sc.preset.as_deref().unwrap_or("scenario"),
        sc.task.as_str(),
        sc.agents,
        sc.seed,
        transport,
        dir.display()
    );
    let t0 = Instant::now();
    let summary = match args.transport {
        Transport::Inproc => {
            let stop = signals::install_stop_flag();
            let bar = progress_bar(args.quiet, sc.ticks());
            let outcome = inproc::run(
                &sc,
                &dir,
                |k, _| {
                    if let Some(b) = &bar {
                        b.set_position(k);
                    }
                },
                || stop.load(Ordering::Relaxed),
            )?;
            if let Some(b) = bar {
                b.finish_and_clear();
            }
            Summary::new(&sc, transport, &outcome, t0.elapsed().as_secs_f64())
        }
        Transport::Ipc => {
            if let Some(f) = args.realtime_factor
                && !(f.is_finite() && f > 0.0)
            {
                bail!("--realtime-factor: must be a positive number, found {f}");
            }
            let opts = IpcOptions {
                exe: std::env::current_exe().context("locating the firefleet executable")?,
                tick_deadline_ms: args.tick_deadline_ms,
                realtime_factor: args.realtime_factor,
                fixtures: args.agent_fixture.clone(),
                faults: faults.clone().unwrap_or_default(),
                progress: progress_bar(args.quiet, sc.ticks()),
                synthetic_cells: None,
            };
            let r = ipc_run::run(&sc, &dir, &opts);
            if let Some(b) = &opts.progress {
                b.finish_and_clear();
            }
            let r = r?;
            let outcome = r.outcome.clone().unwrap_or_default();
            let mut s = Summary::new(&sc, transport, &outcome, t0.elapsed().as_secs_f64());
            s.processes = r.processes.clone();
            s.latency_us = outcome.latency_us.as_ref().map(TickLatency::from);
            if let Some(l) = outcome.latency_us {
                std::fs::write(dir.join("latency.txt"), l.table())
                    .context("writing latency.txt")?;
            }
            s.faults = r.faults.clone();
            s.run_id = Some(r.run_id.clone());
            if r.end_reason != "completed" || r.outcome.is_none() {
                s.completed = false;
                s.end_reason = r.end_reason.clone();
            }
            if r.end_reason == "world-died" {
                eprintln!(
                    "firefleet: error: the world process died at sim time {:.1} s; summary.json holds what was measured up to tick {}",
                    s.sim_time_s, s.ticks
                );
            }
            if !r.shm_left.is_empty() {
                eprintln!(
                    "firefleet: warning: shared memory left behind: {:?}",
                    r.shm_left
                );
            }
            s
        }
    };
    summary.write(&dir).context("writing summary.json")?;
    report(&summary, &dir);
    if !args.no_plots {
        let t1 = Instant::now();
        match firefleet_plot::render(&dir) {
            Ok(pngs) if !args.quiet => println!(
                "firefleet: {} pictures in {:.2} s: {}",
                pngs.len(),
                t1.elapsed().as_secs_f64(),
                list_paths(&pngs)
            ),
            Ok(_) => {}
            Err(e) => eprintln!("firefleet: warning: rendering the pictures: {e:#}"),
        }
    }
    Ok(if summary.completed {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn list_paths(paths: &[PathBuf]) -> String {
    let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    names.join(", ")
}

/// A progress bar over the run's ticks, on a terminal only and not with `--quiet`.
fn progress_bar(quiet: bool, ticks: u64) -> Option<indicatif::ProgressBar> {
    use std::io::IsTerminal;
    if quiet || !std::io::stdout().is_terminal() {
        return None;
    }
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(ticks),
        indicatif::ProgressDrawTarget::stdout(),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] tick {pos}/{len} ({percent}%), {eta} left",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    Some(bar)
}

fn report(s: &Summary, dir: &Path) {
    let out = match s.fire_out_time_s {
        Some(t) => format!("fire out at {t:.1} s"),
        None if s.task == "suppress" => {
            format!("fire not out ({} cells burning)", s.burning_cells_final)
        }
        None => match (s.front_distance_mean_m, s.front_gap_ratio_max) {
            (Some(d), Some(g)) => format!("front distance {d:.2} m, gap ratio {g:.2}"),
            _ => "no front".into(),
        },
    };
    println!(
        "firefleet: {} after {:.1} sim-s ({} ticks) in {:.2} s wall; {}; min separation {}; summary {}",
        s.end_reason,
        s.sim_time_s,
        s.ticks,
        s.wall_time_s,
        out,
        s.separation_min_m
            .map(|d| format!("{d:.2} m"))
            .unwrap_or_else(|| "-".into()),
        dir.join("summary.json").display()
    );
}
