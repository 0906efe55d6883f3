//! `firefleet bench`: the control loop's latency, measured against the floor in one run.
//!
//! For every payload size C and swarm size N it runs, back to back, the floor (see
//! [`crate::floor`]) for half the ticks, the real swarm for all the ticks, and the floor for
//! the other half (A-B-A: a machine whose state drifts during the bench biases neither side),
//! and reports both tick latencies, their ratio, and firefleet's per-link percentiles.
//!
//! The real swarm is the `paper-suppress-single` preset with N agents, run as processes by
//! [`supervise::run`] for exactly K ticks: its fire neither spreads nor goes out (no
//! suppression, a creeping spread rate, no pre-burn), and the world broadcasts a synthetic
//! slice of C burning cells instead of its own fire, so every agent runs the suppress law over
//! C cells each tick. The tick is the world's `tick` link (publish → last command in); the
//! agents' work over the cells shows separately as `agent_compute`, the transport as
//! `world_to_agent` (publish stamped after the world wrote the cells) and `agent_to_world`.
//! Zero-copy means the transport links stay flat while C grows by orders of magnitude.
//!
//! Beside the swarm it measures floors, each a column: the **raw floor**
//! ([`crate::rawfloor`]: bare semaphores, what the wake-ups alone cost), and the iceoryx2
//! floor on every wake path asked for (`--wake`; `datagram`, the swarm's own path, is always
//! measured: it is the `baseline_us` firefleet's tick is compared with), each at every CPU
//! placement asked for (`--placement`; the swarm itself always runs unplaced). Every column
//! carries its ratio to the raw floor. The floors run in the two halves around the swarm, the
//! second half in reverse order, so a drift of the machine's state biases none of them.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::{Context, bail};
use hdrhistogram::Histogram;
use serde::Serialize;

use firefleet_common::rundir::{LinkLatencies, Percentiles, TickCost};
use firefleet_common::{MAX_AGENTS, Scenario};

use firefleet_common::wake::Wake;

use crate::floor::{self, FloorSpec, LivePids, Placement};
use crate::spawn::signal_pid as signal;
use crate::supervise;
use firefleet_supervisor::plan::SwarmPlan;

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
    /// Wake paths to measure, comma-separated: datagram, datagram-select, datagram-direct,
    /// semaphore, semaphore-adaptive, semaphore-spin, or `all`. The iceoryx2 floor runs on
    /// each; the swarm too on those a run can fly (datagram, semaphore; built-in agents
    /// only). `datagram` (the default path) is always measured.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "datagram",
        value_parser = parse_wakes
    )]
    pub wake: Vec<Vec<Wake>>,
    /// CPU placements to measure every floor at, comma-separated: none, spread, isolate,
    /// packed, fifo, spread-fifo, world-fifo, batch (see `floor::Placement`). Floors only: the swarm runs
    /// unplaced.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "none"
    )]
    pub placement: Vec<Placement>,
    /// Measure the remote tick instead (`docs/hosts.md`): every agent on the `firefleet
    /// host` daemon at ENDPOINT (tcp/ADDRESS:PORT), beside the local tick and Zenoh's own
    /// round trip to that daemon (the floor), all in this one bench.
    #[arg(long, value_name = "ENDPOINT", requires = "key_file")]
    pub host: Option<String>,
    /// With --host: the key file the daemon knows.
    #[arg(long, value_name = "FILE", requires = "host")]
    pub key_file: Option<PathBuf>,
}

fn parse_wakes(s: &str) -> Result<Vec<Wake>, String> {
    if s == "all" {
        Ok(Wake::ALL.to_vec())
    } else {
        Ok(vec![s.parse()?])
    }
}

/// firefleet's tick on one wake path.
#[derive(Clone, Debug, Serialize)]
pub struct SwarmColumn {
    pub tick_us: Percentiles,
    pub deadline_misses: u64,
    /// Wall time of the swarm run, start-up included.
    pub wall_s: f64,
    /// tick_us / the raw floor's (placement none), p50 and p99.
    pub over_raw_p50: f64,
    pub over_raw_p99: f64,
    /// tick_us.p50 / the iceoryx2 floor's on the same wake path (placement none).
    pub over_floor_p50: f64,
    /// Every link and the world's phases (`world_publish`, `world_fanout`,
    /// `between_ticks`): where the tick and the period between ticks go.
    pub links_us: LinkLatencies,
    /// The world process's tick by stage (`summary.json` `tick_cost_us`): the exchange is
    /// the wait for the agents, the rest the world's own work.
    pub world_stages_us: TickCost,
}

/// One floor column of a measurement.
#[derive(Clone, Debug, Serialize)]
pub struct FloorColumn {
    /// `raw`, or the iceoryx2 floor's wake path.
    pub wake: String,
    pub placement: String,
    pub tick_us: Percentiles,
    /// The world's publish and notify of all N, before it waits at all: p50, p99 (µs).
    pub fanout_us: [f64; 2],
    /// How often the world went to sleep per measured tick (a wake that finds only some of
    /// the answers sleeps again; 1: one wake for all N).
    pub sleeps_per_tick: f64,
    /// Ticks that timed out.
    pub misses: u64,
    /// Floor processes that did not exit cleanly by themselves (see `floor::FloorResult`).
    pub unclean_exits: usize,
    /// Wall time of both halves, start-up included.
    pub wall_s: f64,
    /// tick_us / the raw floor's (placement none), p50 and p99.
    pub over_raw_p50: f64,
    pub over_raw_p99: f64,
}

/// A column's name: `raw` or the wake path, `@placement` unless none.
pub fn column_name(wake: Option<Wake>, placement: Placement) -> String {
    let w = wake.map_or("raw", |w| w.name());
    if placement == Placement::None {
        w.to_string()
    } else {
        format!("{w}@{placement}")
    }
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
    /// The raw semaphore floor (placement none), and the tick's ratios to it.
    pub raw_floor_us: Percentiles,
    pub tick_over_raw_p50: f64,
    pub tick_over_raw_p99: f64,
    /// Every floor measured, by column name ([`column_name`]): `raw`, `datagram` (=
    /// baseline_us), `semaphore`, `semaphore@spread`, …
    pub floors: BTreeMap<String, FloorColumn>,
    /// firefleet's tick on every wake path the swarm flew (`--wake` ∩ `Wake::SWARM`), by
    /// wake path: `datagram` (= tick_us), `semaphore`.
    pub swarms: BTreeMap<String, SwarmColumn>,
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
    /// The floor columns in the order measured (and printed).
    pub columns: Vec<String>,
    /// What the bench could not measure as asked, and why (e.g. SCHED_FIFO refused).
    pub notes: Vec<String>,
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
pub(crate) fn start_signal_thread(pids: LivePids) {
    let set = firefleet_supervisor::signals::block_stop_signals();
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

pub(crate) fn hist_us(h: &Histogram<u64>) -> Percentiles {
    firefleet_world::latency::percentiles(h)
}

/// Runs the bench; writes the JSON and prints the table. The report (None with `--host`,
/// whose report is [`crate::bench_hosts::HostBenchReport`]).
pub fn run(args: &BenchArgs, exe: &Path) -> anyhow::Result<Option<BenchReport>> {
    if !(1..=1_000_000).contains(&args.ticks) {
        bail!("--ticks: must be 1..=1000000, found {}", args.ticks);
    }
    if let Err(m) = firefleet_supervisor::plan::check_tick_deadline_ms(args.tick_deadline_ms) {
        bail!("--tick-deadline-ms: {m}");
    }
    if args.agents.is_empty() || args.agents.iter().any(|n| *n == 0 || *n > MAX_AGENTS) {
        bail!("--agents: every size must be 1..={MAX_AGENTS}");
    }
    let max_cells = firefleet_common::limits::MAX_BROADCAST_CELLS;
    if let Some(c) = args.payload_cells.iter().find(|c| **c > max_cells) {
        bail!("--payload-cells: {c} is more than the broadcast limit {max_cells}");
    }
    supervise::ensure_fd_limit(*args.agents.iter().max().unwrap_or(&1))?;
    if let Some(endpoint) = &args.host {
        return crate::bench_hosts::run(args, exe, endpoint).map(|_| None);
    }
    let (columns, notes) = plan_columns(args);
    for n in &notes {
        eprintln!("firefleet bench: {n}");
    }
    let pids: LivePids = Arc::new(Mutex::new(Vec::new()));
    start_signal_thread(pids.clone());
    let scratch = std::env::temp_dir().join(format!("firefleet-bench-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).context("creating the bench's scratch directory")?;
    let r = measure_all(args, exe, &scratch, &pids, &columns);
    let _ = std::fs::remove_dir_all(&scratch);
    let report = BenchReport {
        machine: machine(),
        ticks: args.ticks,
        columns: columns.iter().map(|c| c.name()).collect(),
        notes,
        results: r?,
    };
    let text = serde_json::to_string_pretty(&report)? + "\n";
    std::fs::write(&args.out, text).with_context(|| format!("writing {}", args.out.display()))?;
    print!("{}", table(&report));
    Ok(Some(report))
}

/// One floor to measure: the raw floor (`wake` None) or the iceoryx2 floor on a wake path,
/// at a placement.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Column {
    pub wake: Option<Wake>,
    pub placement: Placement,
}

impl Column {
    pub fn name(&self) -> String {
        column_name(self.wake, self.placement)
    }
}

/// The columns `args` asks for, in order (per placement: raw, then each wake path, datagram
/// first), and notes on what is left out and why.
pub fn plan_columns(args: &BenchArgs) -> (Vec<Column>, Vec<String>) {
    let mut notes = Vec::new();
    let mut wakes = vec![Wake::Datagram];
    for w in args.wake.iter().flatten() {
        if !wakes.contains(w) {
            wakes.push(*w);
        }
    }
    let mut placements = vec![Placement::None];
    for p in &args.placement {
        if !placements.contains(p) {
            placements.push(*p);
        }
    }
    if placements.iter().any(|p| p.fifo())
        && let Err(why) = floor::fifo_permitted()
    {
        notes.push(format!(
            "SCHED_FIFO refused ({why}): placements fifo, spread-fifo and world-fifo not measured"
        ));
        placements.retain(|p| !p.fifo());
    }
    let mut columns = Vec::new();
    for &placement in &placements {
        columns.push(Column {
            wake: None,
            placement,
        });
        for &w in &wakes {
            // A SCHED_FIFO process that yields in a loop (the adaptive wait) starves every
            // normal process on its CPU for as long as it waits: not on a shared machine.
            if placement.fifo() && w == Wake::SemaphoreAdaptive {
                notes.push(format!(
                    "{}: not measured (a SCHED_FIFO process yielding in a loop starves its CPU)",
                    column_name(Some(w), placement)
                ));
                continue;
            }
            columns.push(Column {
                wake: Some(w),
                placement,
            });
        }
    }
    (columns, notes)
}

/// The wake paths besides datagram the swarm flies in this bench: those of `--wake` that a
/// run can fly, with the built-in agent only (an external program speaks the default
/// service).
pub fn swarm_wakes(args: &BenchArgs) -> Vec<Wake> {
    let mut v = Vec::new();
    if args.agent_cmd.is_some() {
        return v;
    }
    for &w in args.wake.iter().flatten() {
        if w.flies_swarm() && w != Wake::Datagram && !v.contains(&w) {
            v.push(w);
        }
    }
    v
}

/// What the floors of one (N, C) measurement gave, per column, summed over both halves.
struct FloorSums {
    hist: Histogram<u64>,
    fanout_ns: Histogram<u64>,
    sleeps: u64,
    misses: u64,
    unclean_exits: usize,
    wall_s: f64,
}

fn measure_all(
    args: &BenchArgs,
    exe: &Path,
    scratch: &Path,
    pids: &LivePids,
    columns: &[Column],
) -> anyhow::Result<Vec<BenchResult>> {
    let progress = Progress {
        tty: std::io::stderr().is_terminal(),
        total: args.agents.len() * args.payload_cells.len(),
    };
    let mut results = Vec::new();
    let k = args.ticks;
    let swarm_wakes = swarm_wakes(args);
    for &cells in &args.payload_cells {
        for &n in &args.agents {
            let i = results.len();
            let label = format!("{n} agents, {cells} cells, {k} ticks");
            let load0 = loadavg_1m();
            let mut sums: Vec<FloorSums> = Vec::new();
            for _ in columns {
                sums.push(FloorSums {
                    hist: Histogram::<u64>::new_with_bounds(1, 100_000_000, 3)?,
                    fanout_ns: Histogram::<u64>::new_with_bounds(1, 100_000_000_000, 3)?,
                    sleeps: 0,
                    misses: 0,
                    unclean_exits: 0,
                    wall_s: 0.0,
                });
            }
            let mut floor_half = |ticks: u64, half: &str, reverse: bool| -> anyhow::Result<()> {
                let mut order: Vec<usize> = (0..columns.len()).collect();
                if reverse {
                    order.reverse();
                }
                for c in order {
                    let col = columns[c];
                    progress.show(i, &format!("{label}: floor {} ({half})", col.name()));
                    let t0 = Instant::now();
                    if ticks > 0 {
                        let (hist, fanout, sleeps, misses, unclean) = match col.wake {
                            None => {
                                let r = crate::rawfloor::run(
                                    n,
                                    ticks,
                                    floor::TICK_TIMEOUT,
                                    col.placement,
                                    &STOP,
                                )?;
                                (r.hist, r.fanout_ns, r.sleeps, r.misses, 0)
                            }
                            Some(wake) => {
                                let spec = FloorSpec {
                                    agents: n,
                                    ticks,
                                    wake,
                                    placement: col.placement,
                                };
                                let r = floor::run(exe, spec, scratch, pids)
                                    .with_context(|| format!("floor {}", col.name()))?;
                                (r.hist, r.fanout_ns, r.sleeps, r.misses, r.unclean_exits)
                            }
                        };
                        sums[c].hist.add(&hist)?;
                        sums[c].fanout_ns.add(&fanout)?;
                        sums[c].sleeps += sleeps;
                        sums[c].misses += misses;
                        sums[c].unclean_exits += unclean;
                    }
                    sums[c].wall_s += t0.elapsed().as_secs_f64();
                    stop_check()?;
                }
                Ok(())
            };
            floor_half(k.div_ceil(2), "1st half", false)?;
            progress.show(i, &format!("{label}: firefleet"));
            let t0 = Instant::now();
            let (lat, misses, stages) =
                swarm(args, exe, scratch, n, cells, Wake::Datagram, None)?.latency();
            let wall_s = t0.elapsed().as_secs_f64();
            stop_check()?;
            // The swarm on every other wake path it flies (the floors' halves enclose them all).
            let mut other_swarms = Vec::new();
            for &w in &swarm_wakes {
                progress.show(i, &format!("{label}: firefleet ({w})"));
                let t0 = Instant::now();
                let (l, m, st) = swarm(args, exe, scratch, n, cells, w, None)?.latency();
                other_swarms.push((w, l, m, st, t0.elapsed().as_secs_f64()));
                stop_check()?;
            }
            floor_half(k / 2, "2nd half", true)?;
            let ratio = |a: f64, b: f64| if b > 0.0 { round2(a / b) } else { 0.0 };
            let raw_idx = columns
                .iter()
                .position(|c| c.wake.is_none() && c.placement == Placement::None)
                .expect("the raw floor is always a column");
            let base_idx = columns
                .iter()
                .position(|c| c.wake == Some(Wake::Datagram) && c.placement == Placement::None)
                .expect("the datagram floor is always a column");
            let raw = hist_us(&sums[raw_idx].hist);
            let mut floors = BTreeMap::new();
            for (c, col) in columns.iter().enumerate() {
                let p = hist_us(&sums[c].hist);
                floors.insert(
                    col.name(),
                    FloorColumn {
                        wake: col.wake.map_or("raw", |w| w.name()).to_string(),
                        placement: col.placement.name().to_string(),
                        tick_us: p,
                        fanout_us: [50.0, 99.0].map(|q| {
                            round2(sums[c].fanout_ns.value_at_quantile(q / 100.0) as f64 / 1e3)
                        }),
                        sleeps_per_tick: if sums[c].hist.is_empty() {
                            0.0
                        } else {
                            round2(sums[c].sleeps as f64 / sums[c].hist.len() as f64)
                        },
                        misses: sums[c].misses,
                        unclean_exits: sums[c].unclean_exits,
                        wall_s: round2(sums[c].wall_s),
                        over_raw_p50: ratio(p.p50, raw.p50),
                        over_raw_p99: ratio(p.p99, raw.p99),
                    },
                );
            }
            let tick_us: Percentiles = lat.tick;
            let baseline_us = hist_us(&sums[base_idx].hist);
            let mut swarms = BTreeMap::new();
            let swarm_col = |l: LinkLatencies, m: u64, st: TickCost, wall: f64| SwarmColumn {
                tick_us: l.tick,
                links_us: l,
                world_stages_us: st,
                deadline_misses: m,
                wall_s: round2(wall),
                over_raw_p50: ratio(l.tick.p50, raw.p50),
                over_raw_p99: ratio(l.tick.p99, raw.p99),
                over_floor_p50: 0.0,
            };
            swarms.insert(
                Wake::Datagram.name().to_string(),
                SwarmColumn {
                    over_floor_p50: ratio(tick_us.p50, baseline_us.p50),
                    ..swarm_col(lat, misses, stages.clone(), wall_s)
                },
            );
            for (w, l, m, st, wall) in other_swarms {
                let floor_p50 = floors.get(w.name()).map_or(0.0, |f| f.tick_us.p50);
                swarms.insert(
                    w.name().to_string(),
                    SwarmColumn {
                        over_floor_p50: ratio(l.tick.p50, floor_p50),
                        ..swarm_col(l, m, st, wall)
                    },
                );
            }
            results.push(BenchResult {
                agents: n,
                payload_cells: cells,
                ticks: k,
                tick_us,
                baseline_us,
                ratio_p50: ratio(tick_us.p50, baseline_us.p50),
                ratio_p99: ratio(tick_us.p99, baseline_us.p99),
                raw_floor_us: raw,
                tick_over_raw_p50: ratio(tick_us.p50, raw.p50),
                tick_over_raw_p99: ratio(tick_us.p99, raw.p99),
                floors,
                swarms,
                links_us: lat,
                deadline_misses: misses,
                baseline_misses: sums[base_idx].misses,
                wall_s: round2(wall_s),
                baseline_wall_s: round2(sums[base_idx].wall_s),
                loadavg_1m: [load0, loadavg_1m()],
            });
        }
    }
    progress.done();
    Ok(results)
}

pub(crate) fn loadavg_1m() -> f64 {
    read_trim("/proc/loadavg")
        .split_whitespace()
        .next()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0)
}

pub(crate) fn round2(x: f64) -> f64 {
    (x * 100.0).round() / 100.0
}

pub(crate) fn stop_check() -> anyhow::Result<()> {
    if STOP.load(Ordering::SeqCst) {
        bail!("interrupted");
    }
    Ok(())
}

/// What one run of the real swarm measured.
pub(crate) struct SwarmRun {
    pub links_us: LinkLatencies,
    pub deadline_misses: u64,
    pub tick_cost: TickCost,
    /// Its other hosts' links (empty: every agent local).
    pub hosts: Vec<firefleet_common::rundir::HostRecord>,
}

impl SwarmRun {
    fn latency(self) -> (LinkLatencies, u64, TickCost) {
        (self.links_us, self.deadline_misses, self.tick_cost)
    }
}

/// Every agent of a bench swarm on the daemon at `endpoint`.
pub(crate) struct RemoteAgents<'a> {
    pub endpoint: &'a str,
    pub key_file: &'a Path,
}

/// One run of the real swarm (on this host, or with every agent on `remote`'s).
pub(crate) fn swarm(
    args: &BenchArgs,
    exe: &Path,
    scratch: &Path,
    agents: usize,
    cells: usize,
    wake: Wake,
    remote: Option<&RemoteAgents>,
) -> anyhow::Result<SwarmRun> {
    let mut sc = scenario(agents, args.ticks)?;
    if let Some(r) = remote {
        sc.hosts = vec![firefleet_common::scenario::HostPlacement {
            name: "bench".into(),
            endpoint: r.endpoint.to_string(),
            agents: (0..agents).collect(),
        }];
    }
    let mut name = if wake == Wake::Datagram {
        format!("n{agents}-c{cells}")
    } else {
        format!("n{agents}-c{cells}-{wake}")
    };
    if remote.is_some() {
        name += "-remote";
    }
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
    plan.wake = wake;
    plan.key_file = remote.map(|r| r.key_file.to_path_buf());
    if let Some(cmd) = &args.agent_cmd {
        plan.programs = vec![
            firefleet_supervisor::plan::AgentProgram::External {
                command: cmd.clone(),
                label: "external".into(),
            };
            agents
        ];
    }
    let r = supervise::run(&plan, &dir, &mut |_| {})?;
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
    Ok(SwarmRun {
        links_us: lat,
        deadline_misses: outcome.deadline_misses,
        tick_cost: outcome.tick_cost_us.unwrap_or_default(),
        hosts: r.hosts,
    })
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
        if let Some(sw) = x.swarms.get(Wake::Datagram.name()) {
            s += &format!(
                "       world's tick by stage (us): {}\n",
                sw.world_stages_us.costliest(4)
            );
        }
    }
    s += &floors_table(r);
    for n in &r.notes {
        s += &format!("note: {n}\n");
    }
    s
}

/// Every floor and the tick, side by side, one row each per measurement: p50 and p99 (µs),
/// each over the raw semaphore floor's, and the floor's timed-out ticks and unclean exits.
pub fn floors_table(r: &BenchReport) -> String {
    let w = r
        .columns
        .iter()
        .map(|c| "floor ".len() + c.len())
        .chain(["firefleet tick (semaphore)".len()])
        .max()
        .unwrap_or(0);
    let mut s = String::from(
        "\nthe tick and every floor, side by side: p50, p99 (us) and each over the raw \
         semaphore floor's; the world's fan-out p50 (us: publish and notify all N; for the \
         swarm: the send and notify, after its broadcast was written in `publish`); for a \
         floor its sleeps per tick; for the swarm the world's publish and its time between \
         ticks p50 (us)\n",
    );
    s += &format!(
        "agents      cells  {:<w$} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7}  notes\n",
        "what", "p50", "p99", "p50/raw", "p99/raw", "fan-out", "sleeps"
    );
    for x in &r.results {
        let row = |name: &str, p: &Percentiles, o50: f64, o99: f64, extra: String, note: String| {
            format!(
                "{:>6} {:>10}  {name:<w$} {:>8.0} {:>8.0} {o50:>7.2}x {o99:>7.2}x {extra:>16}  {note}\n",
                x.agents, x.payload_cells, p.p50, p.p99
            )
            .trim_end()
            .to_string()
                + "\n"
        };
        for name in &r.columns {
            let Some(f) = x.floors.get(name) else {
                continue;
            };
            let mut note = Vec::new();
            if f.misses > 0 {
                note.push(format!("{} ticks timed out", f.misses));
            }
            if f.unclean_exits > 0 {
                note.push(format!("{} unclean exits", f.unclean_exits));
            }
            s += &row(
                &format!("floor {name}"),
                &f.tick_us,
                f.over_raw_p50,
                f.over_raw_p99,
                format!("{:>8.1} {:>7.2}", f.fanout_us[0], f.sleeps_per_tick),
                note.join(", "),
            );
        }
        let note = |t: &SwarmColumn| {
            let mut n = format!(
                "publish {:.0}, between ticks {:.0}",
                t.links_us.world_publish.p50, t.links_us.between_ticks.p50
            );
            if t.deadline_misses > 0 {
                n += &format!(", {} deadline misses", t.deadline_misses);
            }
            n
        };
        let datagram_first = x
            .swarms
            .iter()
            .filter(|(w, _)| *w == Wake::Datagram.name())
            .chain(x.swarms.iter().filter(|(w, _)| *w != Wake::Datagram.name()));
        for (w, t) in datagram_first {
            s += &row(
                &format!("firefleet tick ({w})"),
                &t.tick_us,
                t.over_raw_p50,
                t.over_raw_p99,
                format!("{:>8.1} {:>7}", t.links_us.world_fanout.p50, ""),
                note(t),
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
        let col = |wake: &str| FloorColumn {
            wake: wake.into(),
            placement: "none".into(),
            tick_us: Percentiles::default(),
            fanout_us: [0.0, 0.0],
            sleeps_per_tick: 1.0,
            misses: 0,
            unclean_exits: 0,
            wall_s: 0.0,
            over_raw_p50: 1.0,
            over_raw_p99: 1.0,
        };
        let floors: BTreeMap<String, FloorColumn> = ["raw", "datagram", "semaphore"]
            .into_iter()
            .map(|w| (w.to_string(), col(w)))
            .collect();
        let r = BenchResult {
            agents: 32,
            payload_cells: 0,
            ticks: 10,
            tick_us: Percentiles::default(),
            baseline_us: Percentiles::default(),
            ratio_p50: 1.0,
            ratio_p99: 1.0,
            raw_floor_us: Percentiles::default(),
            tick_over_raw_p50: 1.0,
            tick_over_raw_p99: 1.0,
            floors,
            swarms: ["datagram", "semaphore"]
                .into_iter()
                .map(|w| {
                    let mut links_us = LinkLatencies::default();
                    links_us.between_ticks.p50 = 377.0;
                    let c = SwarmColumn {
                        tick_us: Percentiles::default(),
                        deadline_misses: 0,
                        wall_s: 0.0,
                        over_raw_p50: 1.0,
                        over_raw_p99: 1.0,
                        over_floor_p50: 1.0,
                        links_us,
                        world_stages_us: TickCost::default(),
                    };
                    (w.to_string(), c)
                })
                .collect(),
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
            columns: vec!["raw".into(), "datagram".into(), "semaphore".into()],
            notes: vec![],
            results: vec![r.clone(), r],
        };
        let t = table(&report);
        // Two rows in the firefleet-vs-floor table; in the floors table, per result, one
        // per floor column and one per wake path the swarm flew (datagram first).
        assert_eq!(
            t.lines()
                .filter(|l| l.trim_start().starts_with("32"))
                .count(),
            2 + 2 * (3 + 2)
        );
        let dg = t.find("firefleet tick (datagram)").unwrap();
        assert!(dg < t.find("firefleet tick (semaphore)").unwrap());
        assert!(t.contains("between ticks 377"), "{t}");
        let json = serde_json::to_value(&report).unwrap();
        assert_eq!(json["results"][0]["agents"], 32);
        assert!(json["results"][0]["baseline_us"]["p50"].is_number());
        assert!(json["results"][0]["links_us"]["agent_compute"]["p99.9"].is_number());
        assert!(json["machine"]["cpus"].as_u64().unwrap() >= 1);
        assert!(json["results"][0]["floors"]["semaphore"]["over_raw_p50"].is_number());
        assert!(json["results"][0]["raw_floor_us"]["p99"].is_number());
    }

    #[test]
    fn the_columns_always_hold_the_raw_and_the_datagram_floor_once_each() {
        use clap::Parser;
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            bench: BenchArgs,
        }
        let args = |extra: &[&str]| {
            let mut v = vec!["bench", "--out", "x.json"];
            v.extend_from_slice(extra);
            Cli::try_parse_from(v).unwrap().bench
        };
        let names =
            |a: &BenchArgs| -> Vec<String> { plan_columns(a).0.iter().map(|c| c.name()).collect() };
        assert_eq!(names(&args(&[])), ["raw", "datagram"]);
        assert_eq!(
            names(&args(&["--wake", "semaphore,datagram,semaphore"])),
            ["raw", "datagram", "semaphore"]
        );
        assert_eq!(names(&args(&["--wake", "all"])).len(), 1 + Wake::ALL.len());
        assert_eq!(
            names(&args(&["--wake", "semaphore", "--placement", "spread"])),
            [
                "raw",
                "datagram",
                "semaphore",
                "raw@spread",
                "datagram@spread",
                "semaphore@spread"
            ]
        );
        assert!(Cli::try_parse_from(["bench", "--out", "x", "--wake", "smoke-signals"]).is_err());
    }
}
