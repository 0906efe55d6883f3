//! `firefleet bench`: the control loop's latency, measured against the floor in one run.
//!
//! For every payload size C and swarm size N it runs, back to back, the floor (see
//! [`crate::floor`]) for half the ticks, the real swarm for all the ticks, and the floor for
//! the other half (A-B-A: a machine whose state drifts during the bench biases neither side),
//! and reports both tick latencies, their ratio, and firefleet's per-link percentiles.
//!
//! The real swarm is the `paper-suppress-single` preset with N agents, run as processes by
//! [`ipc_run::run`] for exactly K ticks: its fire neither spreads nor goes out (no
//! suppression, a creeping spread rate, no pre-burn), and the world broadcasts a synthetic
//! slice of C burning cells instead of its own fire, so every agent runs the suppress law over
//! C cells each tick. The tick is the world's `tick` link (publish → last command in); the
//! agents' work over the cells shows separately as `agent_compute`, the transport as
//! `world_to_agent` (publish stamped after the world wrote the cells) and `agent_to_world`.
//! Zero-copy means the transport links stay flat while C grows by orders of magnitude.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::{Context, bail};
use hdrhistogram::Histogram;
use serde::Serialize;

use firefleet_common::rundir::{LinkLatencies, Percentiles};
use firefleet_common::{MAX_AGENTS, Scenario};

use crate::floor::{self, LivePids};
use crate::ipc_run;
use crate::plan::SwarmPlan;
use crate::spawn::signal_pid as signal;

/// `firefleet bench`.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Swarm sizes to measure, comma-separated.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "1,10,32"
    )]
    pub agents: Vec<usize>,
    /// Lockstep ticks per measurement (the floor runs as many, in two halves around the swarm).
    #[arg(long, value_name = "K", default_value_t = 1000)]
    pub ticks: u64,
    /// Synthetic burning cells the world broadcasts each tick, comma-separated (0: none).
    /// Large sizes are slow only through the agents' compute over the cells: use few agents
    /// and ticks for them (e.g. --agents 2 --ticks 50 --payload-cells 0,10000,1000000,4000000).
    #[arg(long, value_name = "LIST", value_delimiter = ',', default_value = "0")]
    pub payload_cells: Vec<usize>,
    /// Where the results go (JSON).
    #[arg(long, value_name = "FILE.json")]
    pub out: PathBuf,
    /// Per-tick deadline of the real swarm (a runnable late agent is waited for longer).
    #[arg(long, value_name = "MS", default_value_t = 1000)]
    pub tick_deadline_ms: u64,
    /// Keep the swarm's run directories (summary, logs) under this directory.
    #[arg(long, value_name = "DIR")]
    pub keep_runs: Option<PathBuf>,
    /// Fly the swarm with this external agent program instead of the built-in agent (as
    /// `run --agent-cmd`): its latency per link against the same floor.
    #[arg(long, value_name = "CMD")]
    pub agent_cmd: Option<String>,
}

/// One (N, C) measurement.
#[derive(Clone, Debug, Serialize)]
pub struct BenchResult {
    pub agents: usize,
    pub payload_cells: usize,
    pub ticks: u64,
    /// firefleet's lockstep tick (world publish → last command in).
    pub tick_us: Percentiles,
    /// The floor's tick, same N and K, measured around firefleet's run.
    pub baseline_us: Percentiles,
    /// tick_us.p50 / baseline_us.p50.
    pub ratio_p50: f64,
    pub ratio_p99: f64,
    pub links_us: LinkLatencies,
    /// Ticks of the swarm that hit their deadline, and of the floor that timed out.
    pub deadline_misses: u64,
    pub baseline_misses: u64,
    /// Wall time of the swarm run and of both floor halves, start-up included.
    pub wall_s: f64,
    pub baseline_wall_s: f64,
    /// 1-minute load average before and after this measurement (other load on the machine
    /// makes both sides slower, not always equally).
    pub loadavg_1m: [f64; 2],
}

#[derive(Clone, Debug, Serialize)]
pub struct Machine {
    pub hostname: String,
    pub kernel: String,
    pub os: String,
    pub cpus: usize,
    pub cpu_model: String,
    pub mem_total_mib: u64,
    pub firefleet: &'static str,
    pub iceoryx2: &'static str,
}

#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    pub machine: Machine,
    pub ticks: u64,
    pub results: Vec<BenchResult>,
}

fn read_trim(path: &str) -> String {
    std::fs::read_to_string(path)
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

pub fn machine() -> Machine {
    let cpuinfo = read_trim("/proc/cpuinfo");
    let cpu_model = cpuinfo
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, v)| v.trim().to_string())
        .unwrap_or_default();
    let mem_total_mib = read_trim("/proc/meminfo")
        .lines()
        .find(|l| l.starts_with("MemTotal:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<u64>().ok())
        .map(|kb| kb / 1024)
        .unwrap_or(0);
    let os = read_trim("/etc/os-release")
        .lines()
        .find_map(|l| l.strip_prefix("PRETTY_NAME="))
        .map(|v| v.trim_matches('"').to_string())
        .unwrap_or_default();
    Machine {
        hostname: read_trim("/proc/sys/kernel/hostname"),
        kernel: read_trim("/proc/sys/kernel/osrelease"),
        os,
        cpus: std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        cpu_model,
        mem_total_mib,
        firefleet: env!("CARGO_PKG_VERSION"),
        iceoryx2: "0.10.0",
    }
}

/// The swarm the bench runs: `paper-suppress-single` with `agents` UAVs for exactly `ticks`
/// ticks, whose own fire never changes (so the run never ends early and the world's work is
/// the same every tick); the broadcast cells come from the synthetic payload.
pub fn scenario(agents: usize, ticks: u64) -> anyhow::Result<Scenario> {
    let mut sc = Scenario::preset("paper-suppress-single")?;
    sc.agents = agents;
    sc.duration_s = ticks as f64 * sc.dt_s;
    sc.vehicle.suppress_radius_m = 0.0;
    sc.fire.preburn_s = 0.0;
    sc.fire.head_rate_mps = 1e-6;
    sc.fire.residence_s = 1e7;
    if let Err((key, msg)) = sc.validate() {
        bail!("bench scenario: `{key}`: {msg}");
    }
    if sc.ticks() != ticks {
        bail!("bench scenario: {} ticks instead of {ticks}", sc.ticks());
    }
    Ok(sc)
}

/// Shows progress on a terminal only.
struct Progress {
    tty: bool,
    total: usize,
}

impl Progress {
    fn show(&self, i: usize, what: &str) {
        if self.tty {
            eprint!("\r\x1b[2K[{}/{}] {what}", i + 1, self.total);
        }
    }
    fn done(&self) {
        if self.tty {
            eprint!("\r\x1b[2K");
        }
    }
}

static STOP: AtomicBool = AtomicBool::new(false);

/// SIGINT/SIGTERM: stop after the measurement in progress (a floor run is ended at once).
fn start_signal_thread(pids: LivePids) {
    let set = crate::signals::block_stop_signals();
    std::thread::spawn(move || {
        loop {
            let mut sig: libc::c_int = 0;
            // SAFETY: `set` is a valid, initialised sigset.
            if unsafe { libc::sigwait(&set, &mut sig) } == 0 {
                STOP.store(true, Ordering::SeqCst);
                for pid in pids.lock().unwrap().iter() {
                    signal(*pid, libc::SIGTERM);
                }
                // A swarm run in progress: its supervisor's own signal thread may not have
                // been the one to get the signal, so end its world, which ends the run.
                for pid in children_of(std::process::id()) {
                    signal(pid, libc::SIGTERM);
                }
            }
        }
    });
}

/// Pids whose parent is `parent` (from /proc).
fn children_of(parent: u32) -> Vec<i32> {
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    dir.flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<i32>().ok())
        .filter(|pid| {
            let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
            // "pid (comm) S ppid ...": comm may hold spaces and parentheses.
            stat.rfind(')')
                .and_then(|i| stat[i + 1..].split_whitespace().nth(1))
                .and_then(|pp| pp.parse::<u32>().ok())
                == Some(parent)
        })
        .collect()
}

fn hist_us(h: &Histogram<u64>) -> Percentiles {
    firefleet_world::latency::percentiles(h)
}

/// Runs the bench; writes the JSON and prints the table.
pub fn run(args: &BenchArgs, exe: &Path) -> anyhow::Result<BenchReport> {
    if !(1..=1_000_000).contains(&args.ticks) {
        bail!("--ticks: must be 1..=1000000, found {}", args.ticks);
    }
    if let Err(m) = crate::plan::check_tick_deadline_ms(args.tick_deadline_ms) {
        bail!("--tick-deadline-ms: {m}");
    }
    if args.agents.is_empty() || args.agents.iter().any(|n| *n == 0 || *n > MAX_AGENTS) {
        bail!("--agents: every size must be 1..={MAX_AGENTS}");
    }
    let max_cells = firefleet_common::limits::MAX_BROADCAST_CELLS;
    if let Some(c) = args.payload_cells.iter().find(|c| **c > max_cells) {
        bail!("--payload-cells: {c} is more than the broadcast limit {max_cells}");
    }
    ipc_run::ensure_fd_limit(*args.agents.iter().max().unwrap_or(&1))?;
    let pids: LivePids = Arc::new(Mutex::new(Vec::new()));
    start_signal_thread(pids.clone());
    let scratch = std::env::temp_dir().join(format!("firefleet-bench-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).context("creating the bench's scratch directory")?;
    let r = measure_all(args, exe, &scratch, &pids);
    let _ = std::fs::remove_dir_all(&scratch);
    let report = BenchReport {
        machine: machine(),
        ticks: args.ticks,
        results: r?,
    };
    let text = serde_json::to_string_pretty(&report)? + "\n";
    std::fs::write(&args.out, text).with_context(|| format!("writing {}", args.out.display()))?;
    print!("{}", table(&report));
    Ok(report)
}

fn measure_all(
    args: &BenchArgs,
    exe: &Path,
    scratch: &Path,
    pids: &LivePids,
) -> anyhow::Result<Vec<BenchResult>> {
    let progress = Progress {
        tty: std::io::stderr().is_terminal(),
        total: args.agents.len() * args.payload_cells.len(),
    };
    let mut results = Vec::new();
    let k = args.ticks;
    for &cells in &args.payload_cells {
        for &n in &args.agents {
            let i = results.len();
            let label = format!("{n} agents, {cells} cells, {k} ticks");
            let load0 = loadavg_1m();
            let mut base = Histogram::<u64>::new_with_bounds(1, 100_000_000, 3)?;
            let mut base_misses = 0;
            let mut base_wall = 0.0;
            let mut floor_half = |ticks: u64, what: &str| -> anyhow::Result<()> {
                progress.show(i, &format!("{label}: {what}"));
                let t0 = Instant::now();
                if ticks > 0 {
                    let f = floor::run(exe, n, ticks, scratch, pids)?;
                    base.add(&f.hist)?;
                    base_misses += f.misses;
                }
                base_wall += t0.elapsed().as_secs_f64();
                Ok(())
            };
            floor_half(k.div_ceil(2), "floor (1st half)")?;
            stop_check()?;
            progress.show(i, &format!("{label}: firefleet"));
            let t0 = Instant::now();
            let (lat, misses) = swarm(args, exe, scratch, n, cells)?;
            let wall_s = t0.elapsed().as_secs_f64();
            stop_check()?;
            floor_half(k / 2, "floor (2nd half)")?;
            stop_check()?;
            let tick_us: Percentiles = lat.tick;
            let baseline_us = hist_us(&base);
            let ratio = |a: f64, b: f64| if b > 0.0 { round2(a / b) } else { 0.0 };
            results.push(BenchResult {
                agents: n,
                payload_cells: cells,
                ticks: k,
                tick_us,
                baseline_us,
                ratio_p50: ratio(tick_us.p50, baseline_us.p50),
                ratio_p99: ratio(tick_us.p99, baseline_us.p99),
                links_us: lat,
                deadline_misses: misses,
                baseline_misses: base_misses,
                wall_s: round2(wall_s),
                baseline_wall_s: round2(base_wall),
                loadavg_1m: [load0, loadavg_1m()],
            });
        }
    }
    progress.done();
    Ok(results)
}

fn loadavg_1m() -> f64 {
    read_trim("/proc/loadavg")
        .split_whitespace()
        .next()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0)
}

fn round2(x: f64) -> f64 {
    (x * 100.0).round() / 100.0
}

fn stop_check() -> anyhow::Result<()> {
    if STOP.load(Ordering::SeqCst) {
        bail!("interrupted");
    }
    Ok(())
}

/// One run of the real swarm; returns its per-link latencies and deadline misses.
fn swarm(
    args: &BenchArgs,
    exe: &Path,
    scratch: &Path,
    agents: usize,
    cells: usize,
) -> anyhow::Result<(LinkLatencies, u64)> {
    let sc = scenario(agents, args.ticks)?;
    let name = format!("n{agents}-c{cells}");
    let dir = match &args.keep_runs {
        Some(d) => d.join(name),
        None => scratch.join(name),
    };
    firefleet_common::rundir::create_run_dir(Some(&dir), "bench", true)
        .with_context(|| format!("creating {}", dir.display()))?;
    std::fs::write(dir.join("scenario.toml"), sc.to_toml())?;
    let mut plan = SwarmPlan::new(sc, exe.to_path_buf(), firefleet_agent::laws::DEFAULT_LAW);
    plan.tick_deadline_ms = args.tick_deadline_ms;
    plan.synthetic_cells = Some(cells);
    plan.checkpoint_every_s = None;
    if let Some(cmd) = &args.agent_cmd {
        plan.programs = vec![
            crate::plan::AgentProgram::External {
                command: cmd.clone(),
                label: "external".into(),
            };
            agents
        ];
    }
    let r = ipc_run::run(&plan, &dir, None)?;
    if args.keep_runs.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    if !r.shm_left.is_empty() {
        eprintln!(
            "firefleet: warning: shared memory left behind: {:?}",
            r.shm_left
        );
    }
    let outcome = r.outcome;
    if !r.end.completed() {
        bail!(
            "the swarm run ({agents} agents) ended early: {:?}{}",
            r.end,
            r.died.map(|d| format!(" ({d})")).unwrap_or_default()
        );
    }
    if outcome.ticks != args.ticks {
        bail!(
            "the swarm run ({agents} agents) ran {} ticks, not {}",
            outcome.ticks,
            args.ticks
        );
    }
    let lat = outcome
        .latency_us
        .context("the world reported no latencies")?;
    Ok((lat, outcome.deadline_misses))
}

/// The readable table.
pub fn table(r: &BenchReport) -> String {
    let m = &r.machine;
    let mut s = format!(
        "firefleet bench: {} ticks per measurement; {} cpus ({}), kernel {}\n",
        r.ticks, m.cpus, m.cpu_model, m.kernel
    );
    s += "                  |   firefleet tick (us)   |     floor tick (us)     | ratio |  firefleet links p50 (us)\n";
    s += "agents      cells |    p50     p99     max  |    p50     p99     max  |  p50  | w->a  compute  a->w\n";
    for x in &r.results {
        s += &format!(
            "{:>6} {:>10} | {:>6.0} {:>7.0} {:>7.0}  | {:>6.0} {:>7.0} {:>7.0}  | {:>5.2} | {:>5.0} {:>8.0} {:>5.0}\n",
            x.agents,
            x.payload_cells,
            x.tick_us.p50,
            x.tick_us.p99,
            x.tick_us.max,
            x.baseline_us.p50,
            x.baseline_us.p99,
            x.baseline_us.max,
            x.ratio_p50,
            x.links_us.world_to_agent.p50,
            x.links_us.agent_compute.p50,
            x.links_us.agent_to_world.p50,
        );
        if x.deadline_misses > 0 || x.baseline_misses > 0 {
            s += &format!(
                "       (deadline misses: firefleet {}, floor {})\n",
                x.deadline_misses, x.baseline_misses
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bench_scenario_runs_exactly_k_ticks_and_its_fire_never_goes_out() {
        for k in [1, 7, 1000, 123_457] {
            let sc = scenario(32, k).unwrap();
            assert_eq!(sc.ticks(), k);
            assert_eq!(sc.agents, 32);
        }
        let sc = scenario(4, 300).unwrap();
        let mut w = firefleet_world::sim::World::new(&sc).unwrap();
        let cmds = vec![None; sc.agents];
        while !w.is_done() {
            w.step(&cmds);
        }
        assert_eq!(w.tick(), 300);
        assert!(w.fire_out_time_s().is_none(), "the fire went out");
    }

    #[test]
    fn the_table_has_one_row_per_result() {
        let r = BenchResult {
            agents: 32,
            payload_cells: 0,
            ticks: 10,
            tick_us: Percentiles::default(),
            baseline_us: Percentiles::default(),
            ratio_p50: 1.0,
            ratio_p99: 1.0,
            links_us: LinkLatencies::default(),
            deadline_misses: 0,
            baseline_misses: 0,
            wall_s: 0.0,
            baseline_wall_s: 0.0,
            loadavg_1m: [0.0, 0.0],
        };
        let report = BenchReport {
            machine: machine(),
            ticks: 10,
            results: vec![r.clone(), r],
        };
        let t = table(&report);
        assert_eq!(
            t.lines()
                .filter(|l| l.trim_start().starts_with("32"))
                .count(),
            2
        );
        let json = serde_json::to_value(&report).unwrap();
        assert_eq!(json["results"][0]["agents"], 32);
        assert!(json["results"][0]["baseline_us"]["p50"].is_number());
        assert!(json["results"][0]["links_us"]["agent_compute"]["p99.9"].is_number());
        assert!(json["machine"]["cpus"].as_u64().unwrap() >= 1);
    }
}
