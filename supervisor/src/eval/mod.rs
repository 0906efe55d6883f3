//! `firefleet eval`: every scenario × controller × seed, in parallel, into one table with
//! statistics.
//!
//! * **Resolved once, checked before anything runs** ([`resolve`]): every controller is a
//!   built-in law, every scenario a preset or a file that passes `firefleet check`, the seeds
//!   a non-empty list, every fault plan valid for every scenario and seed, the output
//!   directory new or empty (or `--force`). An error names what is wrong; nothing has been created.
//! * **In-process runs on threads** ([`run`]): a run of [`inproc::run`] is a pure function of
//!   its plan — no global state, no clock in the trajectory — so `--jobs` worker threads take
//!   runs off one queue and the numbers are those of `firefleet run --transport inproc`, bit
//!   for bit, whatever the order or the number of threads. Threads rather than child
//!   processes: no process start-up or re-parsing per run, one progress bar fed directly, and
//!   the results stay typed values. The cost is that a law that panics takes down the run it
//!   panicked in (caught, reported, the other runs go on), where a process would have
//!   isolated memory corruption too — and the built-in laws are safe Rust. `--transport ipc`
//!   flies real swarms (a process per UAV), one run at a time.
//! * **Files** in the output directory: [`EVAL_RESULTS_CSV`] (one [`EvalRow`] per run),
//!   [`EVAL_SUMMARY_JSON`] (per scenario, fault plan and controller: the statistics of [`stats`] and the
//!   paired comparison against the first controller), [`EVAL_REPORT_MD`] (a table), and
//!   `runs/SCENARIO/[PLAN/]CONTROLLER/sSEED/` per run: its `scenario.toml` (runnable with
//!   `firefleet run --scenario`) and `summary.json` (with `--keep-runs` also its per-tick logs).
//!   The picture (`eval.png`) is drawn by the plot crate from `results.csv`.

pub mod stats;

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::{Context, bail};

use firefleet_common::presets;
use firefleet_common::rundir::{
    self, EVAL_REPORT_MD, EVAL_RESULTS_CSV, EVAL_RUNS_DIR, EVAL_SUMMARY_JSON, EvalRow, Row, Summary,
};
use firefleet_common::scenario::{Scenario, Task};
use firefleet_world::faults::FaultPlan;

use crate::flight::{self, ProcessLayer, Transport};
use crate::plan::SwarmPlan;
use crate::signals;

use stats::{BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, Stats};

/// At most this many runs in one eval (a typo like `--seeds 1-1000000` is refused, not run).
pub const MAX_RUNS: usize = 100_000;
/// At most this many worker threads.
pub const MAX_JOBS: usize = 256;

#[derive(clap::Args, Debug, Clone)]
pub struct EvalArgs {
    /// Comma-separated preset names and/or scenario files (TOML).
    #[arg(long, value_name = "LIST")]
    pub scenarios: String,
    /// Seeds: a range `1-20`, a list `1,4,9`, or both (`1-5,9`).
    #[arg(long, value_name = "RANGE")]
    pub seeds: String,
    /// Comma-separated built-in laws (see `firefleet controllers`); the first is the baseline
    /// the others are compared against.
    #[arg(long, value_name = "LIST", default_value = "")]
    pub controllers: String,
    /// An external agent program as one more controller of the table, under NAME (a learned
    /// policy: `--agent-cmd es="python3 examples/python/policy_agent.py policy.npz"`,
    /// docs/learning.md). Repeatable; needs `--transport ipc` (a program is a process).
    #[arg(long = "agent-cmd", value_name = "NAME=COMMAND")]
    pub agent_cmds: Vec<String>,
    /// The eval directory. It must be new or empty: an eval never overwrites another.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Replace an existing --out directory whole.
    #[arg(long)]
    pub force: bool,
    /// Runs at once (in-process; default: every core). The ipc transport runs one at a time.
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    #[arg(long, value_enum, default_value_t = Transport::Inproc)]
    pub transport: Transport,
    /// Fault plans (TOML, docs/faults.md), comma-separated; `none` is the plan without
    /// faults. Every scenario × controller × seed runs under each plan: one more axis of the
    /// table (a `faults` column, a group per plan).
    #[arg(long, value_name = "PLAN[,PLAN...]")]
    pub faults: Option<String>,
    /// Keep every run's per-tick logs and snapshots (by default a run keeps its scenario.toml
    /// and summary.json).
    #[arg(long)]
    pub keep_runs: bool,
    /// No progress bar and no line per run.
    #[arg(long)]
    pub quiet: bool,
}

/// One scenario of the eval, under its name (the preset's, or the file's stem).
#[derive(Clone, Debug)]
pub struct NamedScenario {
    pub name: String,
    pub scenario: Scenario,
}

/// One fault plan of the eval, under its name (the file's stem; `none`: no faults; empty:
/// `--faults` not given).
#[derive(Clone, Debug, Default)]
pub struct NamedPlan {
    pub name: String,
    pub plan: FaultPlan,
    /// The plan file's text (copied beside every run under it).
    pub text: Option<String>,
}

/// An eval, resolved: everything checked, nothing created.
#[derive(Clone, Debug)]
pub struct EvalPlan {
    pub scenarios: Vec<NamedScenario>,
    pub controllers: Vec<String>,
    /// Controllers that are external programs (`--agent-cmd NAME=COMMAND`): name → command.
    pub external: std::collections::BTreeMap<String, String>,
    pub seeds: Vec<u64>,
    pub jobs: usize,
    pub transport: Transport,
    /// At least one (without `--faults`: one unnamed empty plan).
    pub plans: Vec<NamedPlan>,
    pub out: PathBuf,
    pub force: bool,
    pub keep_runs: bool,
    pub quiet: bool,
    /// The firefleet executable (ipc children are started from it).
    pub exe: PathBuf,
    /// The command line, for the report.
    pub command: String,
}

/// One run of the eval.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Job {
    pub scenario: usize,
    /// Index into [`EvalPlan::plans`].
    pub faults: usize,
    pub controller: usize,
    pub seed: u64,
}

impl EvalPlan {
    /// Every run, scenario-major, then fault plan, then controller, then seed (the order of
    /// `results.csv`).
    pub fn jobs(&self) -> Vec<Job> {
        let mut out = Vec::new();
        for scenario in 0..self.scenarios.len() {
            for faults in 0..self.plans.len() {
                for controller in 0..self.controllers.len() {
                    for &seed in &self.seeds {
                        out.push(Job {
                            scenario,
                            faults,
                            controller,
                            seed,
                        });
                    }
                }
            }
        }
        out
    }

    /// The fault plans have names (`--faults` was given).
    pub fn named_plans(&self) -> bool {
        self.plans.iter().any(|p| !p.name.is_empty())
    }

    /// "scenario", or "scenario / plan" with `--faults`.
    fn label(&self, job: &Job) -> String {
        let p = &self.plans[job.faults].name;
        let s = &self.scenarios[job.scenario].name;
        if p.is_empty() {
            s.clone()
        } else {
            format!("{s} / {p}")
        }
    }

    /// The run's plan: the scenario with this seed, every UAV flying this controller, the
    /// run's fault plan — exactly what `firefleet run --scenario S --seed N --controller C
    /// [--faults P]` resolves to.
    pub fn swarm(&self, job: &Job) -> anyhow::Result<SwarmPlan> {
        let mut sc = self.scenarios[job.scenario].scenario.clone();
        let name = &self.controllers[job.controller];
        let command = self.external.get(name);
        // An external program flies as `run --agent-cmd` does: the default law recorded.
        let law = match command {
            Some(_) => firefleet_agent::laws::DEFAULT_LAW,
            None => name.as_str(),
        };
        sc.seed = job.seed;
        sc.control.controller = law.to_string();
        let faults = &self.plans[job.faults].plan;
        let schedule = faults
            .schedule(sc.agents, sc.seed, sc.dt_s)
            .map_err(|e| anyhow::anyhow!("fault plan: {e}"))?;
        let agents = sc.agents;
        let mut plan = SwarmPlan::new(sc, self.exe.clone(), law);
        // The runs side by side share the cores: each its share (1 with a job per core).
        plan.inproc_threads = (plan.inproc_threads / self.jobs.max(1)).max(1);
        plan.faults = faults.clone();
        plan.schedule = schedule;
        if let Some(command) = command {
            plan.programs = vec![
                crate::plan::AgentProgram::External {
                    command: command.clone(),
                    label: format!("external:{name}"),
                };
                agents
            ];
        }
        Ok(plan)
    }

    /// Where a run's own files go, relative to the eval directory.
    pub fn run_dir(&self, job: &Job) -> PathBuf {
        let mut d = Path::new(EVAL_RUNS_DIR).join(&self.scenarios[job.scenario].name);
        if self.named_plans() {
            d.push(&self.plans[job.faults].name);
        }
        d.join(&self.controllers[job.controller])
            .join(format!("s{}", job.seed))
    }
}

/// Comma-separated items, trimmed; an empty item is an error.
pub fn parse_list(flag: &str, s: &str) -> anyhow::Result<Vec<String>> {
    let items: Vec<String> = s.split(',').map(|x| x.trim().to_string()).collect();
    if s.trim().is_empty() {
        bail!("{flag}: empty list");
    }
    if let Some(i) = items.iter().position(String::is_empty) {
        bail!("{flag}: item {} of `{s}` is empty", i + 1);
    }
    for (i, x) in items.iter().enumerate() {
        if items[..i].contains(x) {
            bail!("{flag}: `{x}` is given twice");
        }
    }
    Ok(items)
}

/// `1-20`, `1,4,9`, or both (`1-5,9`): the seeds in the order given; duplicates, an empty
/// list or a backward range are errors.
pub fn parse_seeds(s: &str) -> Result<Vec<u64>, String> {
    if s.trim().is_empty() {
        return Err("empty seed list (give a range like 1-20 or a list like 1,4,9)".into());
    }
    let num = |t: &str| -> Result<u64, String> {
        t.trim()
            .parse::<u64>()
            .map_err(|_| format!("`{}` is not a seed (a whole number 0 or more)", t.trim()))
    };
    let mut out: Vec<u64> = Vec::new();
    for item in s.split(',') {
        if item.trim().is_empty() {
            return Err(format!("`{s}`: an empty item"));
        }
        let (a, b) = match item.split_once('-') {
            Some((a, b)) => (num(a)?, num(b)?),
            None => {
                let x = num(item)?;
                (x, x)
            }
        };
        if a > b {
            return Err(format!("`{}`: the range is empty ({a} > {b})", item.trim()));
        }
        if (b - a) as usize >= MAX_RUNS || out.len() + (b - a) as usize >= MAX_RUNS {
            return Err(format!("`{s}`: more than {MAX_RUNS} seeds"));
        }
        for x in a..=b {
            if out.contains(&x) {
                return Err(format!("seed {x} is given twice"));
            }
            out.push(x);
        }
    }
    Ok(out)
}

/// A name usable as a directory and a CSV field.
fn plain_name(name: &str) -> bool {
    !name.is_empty()
        && name != "."
        && name != ".."
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "._+-".contains(c))
}

/// One item of `--scenarios`: a preset, else a scenario file (which must pass `check`).
fn scenario_item(item: &str) -> anyhow::Result<NamedScenario> {
    let path = Path::new(item);
    let looks_like_file = item.contains('/') || item.ends_with(".toml") || path.is_file();
    if !looks_like_file {
        if presets::by_name(item).is_none() {
            bail!(
                "--scenarios: unknown preset `{item}` (known: {}), and no file of that name",
                presets::names().join(", ")
            );
        }
        // As `firefleet run --preset` has it: with its shipped files (a fuel map) loaded.
        let sc = Scenario::preset(item).map_err(|e| anyhow::anyhow!("--scenarios: {e}"))?;
        return Ok(NamedScenario {
            name: item.to_string(),
            scenario: sc,
        });
    }
    let sc = Scenario::from_file(path).map_err(|e| anyhow::anyhow!("--scenarios: {e}"))?;
    crate::plan::check_laws(&sc)
        .map_err(|e| anyhow::anyhow!("--scenarios: {}: {e:#}", path.display()))?;
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    if !plain_name(&name) {
        bail!(
            "--scenarios: {}: the file's name `{name}` names the scenario in results.csv and a directory; use letters, digits and . _ + - only",
            path.display()
        );
    }
    Ok(NamedScenario { name, scenario: sc })
}

/// One item of `--faults`: `none`, else a fault plan file.
fn plan_item(item: &str) -> anyhow::Result<NamedPlan> {
    if item == "none" {
        return Ok(NamedPlan {
            name: "none".into(),
            ..NamedPlan::default()
        });
    }
    let path = Path::new(item);
    let plan = FaultPlan::from_file(path).map_err(|e| anyhow::anyhow!("--faults: {e}"))?;
    let text =
        firefleet_common::bounded::read_to_string(path, firefleet_world::faults::MAX_PLAN_BYTES)
            .with_context(|| format!("reading {}", path.display()))?;
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    if !plain_name(&name) || name == "none" {
        bail!(
            "--faults: {}: the file's name `{name}` names the plan in results.csv and a directory; use letters, digits and . _ + - only (and not `none`)",
            path.display()
        );
    }
    Ok(NamedPlan {
        name,
        plan,
        text: Some(text),
    })
}

/// Every flag, checked and resolved. Creates nothing.
pub fn resolve(
    args: &EvalArgs,
    exe: PathBuf,
    command: String,
    layer: &dyn ProcessLayer,
) -> anyhow::Result<EvalPlan> {
    let mut controllers = if args.controllers.trim().is_empty() {
        Vec::new()
    } else {
        parse_list("--controllers", &args.controllers)?
    };
    for c in &controllers {
        firefleet_agent::controller::law(c).map_err(|e| anyhow::anyhow!("--controllers: {e}"))?;
    }
    let mut external = std::collections::BTreeMap::new();
    for item in &args.agent_cmds {
        let Some((name, command)) = item.split_once('=') else {
            bail!("--agent-cmd `{item}`: NAME=COMMAND (the name is the controller's in the table)");
        };
        let (name, command) = (name.trim(), command.trim());
        if name.is_empty()
            || !name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            bail!("--agent-cmd `{item}`: the name must be letters, digits, `-` or `_`");
        }
        if command.is_empty() {
            bail!("--agent-cmd `{item}`: empty command");
        }
        if controllers.iter().any(|c| c == name) {
            bail!("--agent-cmd `{item}`: `{name}` is already a controller of this eval");
        }
        if args.transport != Transport::Ipc {
            bail!("--agent-cmd: needs --transport ipc (an external program is a process)");
        }
        controllers.push(name.to_string());
        external.insert(name.to_string(), command.to_string());
    }
    if controllers.is_empty() {
        bail!("--controllers: at least one controller (or an --agent-cmd)");
    }
    let seeds = parse_seeds(&args.seeds).map_err(|m| anyhow::anyhow!("--seeds: {m}"))?;
    let mut scenarios: Vec<NamedScenario> = Vec::new();
    for item in parse_list("--scenarios", &args.scenarios)? {
        let s = scenario_item(&item)?;
        if scenarios.iter().any(|o| o.name == s.name) {
            bail!(
                "--scenarios: two scenarios are named `{}` (a preset and a file, or two files of one name)",
                s.name
            );
        }
        if !s.scenario.control.agents.is_empty() {
            bail!(
                "--scenarios: `{item}` gives some agents their own program (`[[control.agents]]`); eval flies every UAV with the controller under test: remove them"
            );
        }
        scenarios.push(s);
    }
    let mut plans: Vec<NamedPlan> = Vec::new();
    match &args.faults {
        None => plans.push(NamedPlan::default()),
        Some(list) => {
            for item in parse_list("--faults", list)? {
                let p = plan_item(&item)?;
                if plans.iter().any(|o| o.name == p.name) {
                    bail!(
                        "--faults: two plans are named `{}` (two files of one name)",
                        p.name
                    );
                }
                plans.push(p);
            }
        }
    }
    let runs = scenarios.len() * plans.len() * controllers.len() * seeds.len();
    if runs > MAX_RUNS {
        bail!("{runs} runs asked for; an eval runs at most {MAX_RUNS}");
    }
    // Each plan is validated once; its targets must exist in every scenario, for every seed.
    for p in &plans {
        for s in &scenarios {
            for &seed in &seeds {
                p.plan
                    .schedule(s.scenario.agents, seed, s.scenario.dt_s)
                    .map_err(|e| {
                        anyhow::anyhow!("--faults: plan `{}`: scenario `{}`: {e}", p.name, s.name)
                    })?;
            }
        }
    }
    let jobs = match (args.transport, args.jobs) {
        (_, Some(n)) if !(1..=MAX_JOBS).contains(&n) => {
            bail!("--jobs: must be 1..={MAX_JOBS}, found {n}")
        }
        (Transport::Ipc, _) => 1,
        (_, Some(n)) => n,
        (_, None) => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    if args.transport == Transport::Ipc {
        let most = scenarios
            .iter()
            .map(|s| s.scenario.agents)
            .max()
            .unwrap_or(1);
        layer.preflight(most)?;
    }
    // Before anything is created: a directory that holds files is refused (--force replaces
    // only an eval or run directory, and never the current one, a parent, home or root).
    rundir::check_out_dir(&args.out, args.force)?;
    Ok(EvalPlan {
        scenarios,
        controllers,
        external,
        seeds,
        jobs,
        transport: args.transport,
        plans,
        out: args.out.clone(),
        force: args.force,
        keep_runs: args.keep_runs,
        quiet: args.quiet,
        exe,
        command,
    })
}

/// What one run left: its row, or why it failed.
type RunResult = Result<EvalRow, String>;

/// What an eval did.
#[derive(Debug)]
pub struct EvalOutcome {
    pub dir: PathBuf,
    pub rows: Vec<EvalRow>,
    /// Runs that failed (scenario, controller, seed: why).
    pub failed: Vec<String>,
    /// Runs not started or cut short by a stop signal.
    pub interrupted: bool,
    /// Its `throughput` is the eval's wall time and runs a minute.
    pub summary: EvalSummary,
}

/// Runs the eval: makes the directory, flies every run, writes `results.csv`,
/// `summary.json` and `report.md`.
pub fn run(plan: &EvalPlan, layer: &dyn ProcessLayer) -> anyhow::Result<EvalOutcome> {
    let t0 = Instant::now();
    let dir = rundir::create_run_dir(Some(&plan.out), "eval", plan.force)?;
    std::fs::create_dir(dir.join(EVAL_RUNS_DIR))
        .with_context(|| format!("cannot write in {}", dir.display()))?;
    let jobs = plan.jobs();
    let stop = signals::install_stop_flag();
    let bar = progress_bar(plan.quiet, jobs.len());
    let results: Vec<Mutex<Option<RunResult>>> = jobs.iter().map(|_| Mutex::new(None)).collect();
    let done = AtomicUsize::new(0);
    let say = |line: String| {
        if plan.quiet {
            return;
        }
        match &bar {
            Some(b) => b.println(line),
            // A closed stdout (a pipe whose reader left) ends the output, not the eval.
            None => {
                use std::io::Write;
                let _ = writeln!(std::io::stdout(), "{line}");
            }
        }
    };
    let finish = |i: usize, r: RunResult| {
        let n = done.fetch_add(1, Ordering::Relaxed) + 1;
        let job = &jobs[i];
        let what = format!(
            "[{n}/{}] {} {} seed {}",
            jobs.len(),
            plan.label(job),
            plan.controllers[job.controller],
            job.seed
        );
        say(match &r {
            Ok(row) => format!("{what}: {}", brief(row)),
            Err(e) => format!("{what}: FAILED: {e}"),
        });
        if let Some(b) = &bar {
            b.set_message(format!("runs {n}/{}", jobs.len()));
        }
        *results[i].lock().unwrap() = Some(r);
    };
    match plan.transport {
        Transport::Inproc => {
            let next = AtomicUsize::new(0);
            std::thread::scope(|scope| {
                for _ in 0..plan.jobs.min(jobs.len()) {
                    scope.spawn(|| {
                        loop {
                            let i = next.fetch_add(1, Ordering::Relaxed);
                            if i >= jobs.len() || stop.load(Ordering::Relaxed) {
                                return;
                            }
                            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                                one_run(plan, layer, &dir, &jobs[i], bar.as_ref(), &|| {
                                    stop.load(Ordering::Relaxed)
                                })
                            }))
                            .unwrap_or_else(|p| Err(format!("panicked: {}", panic_text(&p))));
                            finish(i, r);
                        }
                    });
                }
            });
        }
        Transport::Ipc => {
            for (i, job) in jobs.iter().enumerate() {
                if stop.load(Ordering::Relaxed) || signals::stop_requested() {
                    break;
                }
                // The supervisor of an ipc run takes the stop signals itself: a run it
                // reports interrupted ends the eval.
                let r = one_run(
                    plan,
                    layer,
                    &dir,
                    job,
                    bar.as_ref(),
                    &signals::stop_requested,
                );
                let cut = matches!(&r, Ok(row) if row.end_reason == "interrupted");
                finish(i, r);
                if cut {
                    break;
                }
            }
        }
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let mut rows = Vec::new();
    let mut failed = Vec::new();
    let mut missing = 0;
    for (job, r) in jobs.iter().zip(results) {
        match r.into_inner().unwrap() {
            Some(Ok(row)) => rows.push(row),
            Some(Err(e)) => failed.push(format!(
                "{} {} seed {}: {e}",
                plan.label(job),
                plan.controllers[job.controller],
                job.seed
            )),
            None => missing += 1,
        }
    }
    let interrupted = missing > 0 || rows.iter().any(|r| !r.completed);
    write_results(&dir.join(EVAL_RESULTS_CSV), &rows)?;
    let mut summary = summarize(plan, &rows);
    summary.throughput = Throughput::new(rows.len(), plan.jobs, t0.elapsed().as_secs_f64());
    let text = serde_json::to_string_pretty(&summary)? + "\n";
    rundir::write_new_file(&dir.join(EVAL_SUMMARY_JSON), text.as_bytes())
        .context("writing summary.json")?;
    rundir::write_new_file(
        &dir.join(EVAL_REPORT_MD),
        report_md(plan, &summary).as_bytes(),
    )
    .context("writing report.md")?;
    Ok(EvalOutcome {
        dir,
        rows,
        failed,
        interrupted,
        summary,
    })
}

/// What the command line prints at the end: the table's gist and where the files are.
pub fn ending(o: &EvalOutcome) -> String {
    let mut s = String::new();
    for g in &o.summary.groups {
        let v = g.vs_first.as_ref();
        let line = match g.task.as_str() {
            "suppress" => format!(
                "  {} / {}: {} runs, out {}, affected cells median {}{}, fire-out median {} s{}",
                g.label(),
                g.controller,
                g.runs,
                g.out_fraction
                    .map_or("-".into(), |f| format!("{:.0} %", 100.0 * f)),
                fmt_stats(&g.affected_cells, 0),
                v.and_then(|c| c.affected_cells.as_ref())
                    .map_or(String::new(), |r| format!(" (x{})", fmt_ratio(Some(r)))),
                fmt_stats(&g.fire_out_time_s, 1),
                v.and_then(|c| c.fire_out_time_s.as_ref())
                    .map_or(String::new(), |r| format!(" (x{})", fmt_ratio(Some(r)))),
            ),
            _ => format!(
                "  {} / {}: {} runs, front distance median {} m, gap ratio median {}",
                g.label(),
                g.controller,
                g.runs,
                fmt_stats(&g.front_distance_mean_m, 3),
                fmt_stats(&g.front_gap_ratio_max, 2),
            ),
        };
        s += &line;
        s.push('\n');
    }
    for f in &o.failed {
        s += &format!("  FAILED {f}\n");
    }
    if o.interrupted {
        s += "  interrupted: the statistics are over the runs that completed\n";
    }
    // Two plans or more: the eval also draws the medians across them.
    let plans: std::collections::BTreeSet<&str> =
        o.rows.iter().map(|r| r.faults.as_str()).collect();
    let faults_png = if plans.len() >= 2 {
        ", eval-faults.png"
    } else {
        ""
    };
    let tp = &o.summary.throughput;
    s += &format!(
        "firefleet: eval: {} runs in {:.1} s ({:.0} runs a minute) -> {} (results.csv, \
         summary.json, report.md, eval.png{faults_png})",
        tp.runs,
        tp.wall_time_s,
        tp.runs_per_minute,
        o.dir.display()
    );
    s
}

fn panic_text(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic".into())
}

/// One line per finished run.
fn brief(r: &EvalRow) -> String {
    let fire = match (r.task.as_str(), r.fire_out_time_s) {
        ("track", _) => format!(
            "front distance {} m, gap {}",
            r.front_distance_mean_m
                .map_or("-".into(), |d| format!("{d:.2}")),
            r.front_gap_ratio_max
                .map_or("-".into(), |g| format!("{g:.2}"))
        ),
        (_, Some(t)) => format!("fire out at {t:.1} s, {} cells", r.affected_cells),
        (_, None) => format!(
            "not out at {:.0} s ({} burning), {} cells",
            r.sim_time_s, r.burning_cells_final, r.affected_cells
        ),
    };
    let end = if r.completed {
        String::new()
    } else {
        format!(" [{}]", r.end_reason)
    };
    format!("{fire}{end} ({:.1} s)", r.wall_time_s)
}

/// A progress bar over the runs (each run counts in thousandths as it flies), with an ETA;
/// on a terminal only.
fn progress_bar(quiet: bool, runs: usize) -> Option<indicatif::ProgressBar> {
    if quiet || !std::io::stdout().is_terminal() {
        return None;
    }
    let bar = indicatif::ProgressBar::with_draw_target(
        Some(runs as u64 * PER_RUN),
        indicatif::ProgressDrawTarget::stdout(),
    );
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:40}] {msg} ({percent}%), {eta} left",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(format!("runs 0/{runs}"));
    Some(bar)
}

/// Progress units of one run.
const PER_RUN: u64 = 1000;

/// Flies one run into its own directory and returns its row.
fn one_run(
    plan: &EvalPlan,
    layer: &dyn ProcessLayer,
    dir: &Path,
    job: &Job,
    bar: Option<&indicatif::ProgressBar>,
    stop: &(dyn Fn() -> bool + Sync),
) -> RunResult {
    one_run_inner(plan, layer, dir, job, bar, stop).map_err(|e| format!("{e:#}"))
}

fn one_run_inner(
    plan: &EvalPlan,
    layer: &dyn ProcessLayer,
    dir: &Path,
    job: &Job,
    bar: Option<&indicatif::ProgressBar>,
    stop: &(dyn Fn() -> bool + Sync),
) -> anyhow::Result<EvalRow> {
    let swarm = plan.swarm(job)?;
    let rel = plan.run_dir(job);
    let run_dir = dir.join(&rel);
    std::fs::create_dir_all(&run_dir).with_context(|| format!("creating {}", run_dir.display()))?;
    let sc = &swarm.scenario;
    rundir::write_new_file(
        &run_dir.join(rundir::SCENARIO_TOML),
        sc.to_toml().as_bytes(),
    )
    .context("writing scenario.toml")?;
    let mut replay = format!(
        "firefleet run --scenario {} --transport {}",
        run_dir.join(rundir::SCENARIO_TOML).display(),
        plan.transport.as_str()
    );
    if let Some(text) = &plan.plans[job.faults].text {
        let p = run_dir.join(FAULTS_TOML);
        rundir::write_new_file(&p, text.as_bytes()).context("writing faults.toml")?;
        replay += &format!(" --faults {}", p.display());
    }
    if let Some(command) = plan.external.get(&plan.controllers[job.controller]) {
        replay += &format!(" --agent-cmd '{}'", command.replace('\'', r"'\''"));
    }
    replay += &format!(" --out {}", run_dir.with_extension("replay").display());
    let ticks = sc.ticks().max(1);
    let shown = AtomicU64::new(0);
    let advance = |units: u64| {
        let before = shown.fetch_max(units, Ordering::Relaxed);
        if let Some(b) = bar
            && units > before
        {
            b.inc(units - before);
        }
    };
    let flown = flight::fly(
        &swarm,
        plan.transport,
        &run_dir,
        replay,
        layer,
        &mut |k| advance(k.min(ticks) * PER_RUN / ticks),
        stop,
    )?;
    if let Some(why) = &flown.died {
        eprintln!("firefleet: {}: {why}", rel.display());
    }
    let s = flown.summary;
    advance(PER_RUN);
    if !plan.keep_runs {
        for f in [
            rundir::TICKS_CSV,
            rundir::TRAJECTORIES_CSV,
            firefleet_world::checkpoint::CHECKPOINT_FILE,
        ] {
            let _ = std::fs::remove_file(run_dir.join(f));
        }
        let _ = std::fs::remove_dir_all(run_dir.join(rundir::SNAPSHOT_DIR));
    }
    Ok(row_of(
        &plan.scenarios[job.scenario].name,
        &plan.plans[job.faults].name,
        &plan.controllers[job.controller],
        sc,
        &s,
        &rel,
    ))
}

/// The fault plan beside a run's scenario (the name `firefleet run` uses).
pub const FAULTS_TOML: &str = "faults.toml";

/// A run's row, from its summary.
pub fn row_of(
    scenario: &str,
    faults: &str,
    controller: &str,
    sc: &Scenario,
    s: &Summary,
    rel: &Path,
) -> EvalRow {
    let end_reason = s.end_reason.name();
    EvalRow {
        scenario: scenario.to_string(),
        faults: faults.to_string(),
        controller: controller.to_string(),
        seed: s.seed,
        task: s.task.clone(),
        completed: s.completed,
        end_reason,
        fire_out_time_s: s.fire_out_time_s,
        sim_time_s: s.sim_time_s,
        duration_s: sc.duration_s,
        affected_cells: s.affected_cells,
        burnt_area_m2: s.affected_cells as f64 * sc.terrain.cell_m * sc.terrain.cell_m,
        burning_cells_final: s.burning_cells_final,
        edge_reached_s: s.edge_reached_s,
        separation_min_m: s.separation_min_m,
        front_distance_mean_m: s.front_distance_mean_m,
        front_gap_ratio_max: s.front_gap_ratio_max,
        comm_dropped: s.comm.dropped,
        comm_age_mean_ticks: s.comm.age_mean_ticks,
        near_miss_ticks: s.safety.near_miss_ticks,
        healthy_fraction: s.lattice.map(|l| l.healthy_fraction),
        lattice_steps: s.lattice.map(|l| l.steps),
        wall_time_s: s.wall_time_s,
        trajectory_sha256: s.trajectory_sha256.clone(),
        run_dir: rel.display().to_string(),
    }
}

fn write_results(path: &Path, rows: &[EvalRow]) -> anyhow::Result<()> {
    let mut text = String::from(EvalRow::HEADER);
    text.push('\n');
    for r in rows {
        r.write(&mut text);
        text.push('\n');
    }
    rundir::write_new_file(path, text.as_bytes()).context("writing results.csv")
}

/// `summary.json` of an eval.
#[derive(Clone, Debug, serde::Serialize)]
pub struct EvalSummary {
    pub command: String,
    pub transport: String,
    pub scenarios: Vec<String>,
    pub controllers: Vec<String>,
    pub seeds: Vec<u64>,
    /// The fault plans' names (empty without `--faults`).
    pub faults: Vec<String>,
    /// How the numbers below were computed.
    pub method: Method,
    /// How fast this machine flew the eval (wall clock: not part of any result).
    pub throughput: Throughput,
    pub groups: Vec<Group>,
}

/// The eval's own speed, so a user can size the next one (issue 29 asks for it).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Throughput {
    /// Runs that ended (completed or not) over the eval's wall time.
    pub runs: usize,
    pub jobs: usize,
    pub wall_time_s: f64,
    pub runs_per_minute: f64,
}

impl Throughput {
    pub fn new(runs: usize, jobs: usize, wall_time_s: f64) -> Self {
        let runs_per_minute = if wall_time_s > 0.0 {
            runs as f64 * 60.0 / wall_time_s
        } else {
            0.0
        };
        Self {
            runs,
            jobs,
            wall_time_s,
            runs_per_minute,
        }
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Method {
    pub quantiles: &'static str,
    pub ci95: &'static str,
    pub comparison: &'static str,
    pub fire_out_time_s: &'static str,
    pub runs_counted: &'static str,
}

const METHOD: Method = Method {
    quantiles: "linear interpolation between order statistics (type 7, as numpy and R); the median is the 0.5 quantile",
    ci95: "for the median: the exact distribution-free order-statistic interval [x(k), x(n+1-k)], the shortest whose binomial coverage is >= 95 % (coverage given as ci95_coverage; below 6 runs [min, max] with its lower coverage); deterministic",
    comparison: "against the first controller, paired by seed: ratio of medians (this controller / first) with a 95 % percentile interval from a paired bootstrap over seeds (10000 resamples, SplitMix64 seed 12); deterministic",
    fire_out_time_s: "a fire not out by the end counts as out at the scenario's duration",
    runs_counted: "only completed runs (fire out or duration) enter the statistics",
};

/// One scenario × fault plan × controller.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Group {
    pub scenario: String,
    /// The fault plan's name (`None` without `--faults`).
    pub faults: Option<String>,
    pub controller: String,
    pub task: String,
    /// Completed runs (the statistics are over these).
    pub runs: usize,
    /// Runs asked for.
    pub planned: usize,
    /// Suppress: the fraction of runs whose fire went out.
    pub out_fraction: Option<f64>,
    pub fire_out_time_s: Option<Stats>,
    pub affected_cells: Option<Stats>,
    pub burnt_area_m2: Option<Stats>,
    pub separation_min_m: Option<Stats>,
    /// Ticks per run with two UAVs closer than `[safety] min_separation_m`.
    pub near_miss_ticks: Option<Stats>,
    pub front_distance_mean_m: Option<Stats>,
    pub front_gap_ratio_max: Option<Stats>,
    pub wall_time_s: Option<Stats>,
    /// Messages lost per run (radio faults).
    pub comm_dropped: Option<Stats>,
    /// Lattice scenarios: Haksar & Schwager's measures over the group's runs.
    pub lattice: Option<LatticeScores>,
    /// Against the first controller on the same scenario, plan and seeds (`None` for the
    /// first).
    pub vs_first: Option<Comparison>,
}

impl Group {
    /// "scenario", or "scenario / plan".
    pub fn label(&self) -> String {
        match &self.faults {
            Some(p) => format!("{} / {p}", self.scenario),
            None => self.scenario.clone(),
        }
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Comparison {
    pub controller: String,
    /// Seeds completed by both.
    pub pairs: usize,
    pub fire_out_time_s: Option<Ratio>,
    pub affected_cells: Option<Ratio>,
    pub front_distance_mean_m: Option<Ratio>,
    pub front_gap_ratio_max: Option<Ratio>,
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Ratio {
    /// median(this) / median(first).
    pub ratio_of_medians: f64,
    pub ci95: [f64; 2],
}

/// The metrics a comparison and the statistics use, per row.
fn fire_out_or_duration(r: &EvalRow) -> f64 {
    r.fire_out_time_s.unwrap_or(r.duration_s)
}

fn metric(rows: &[&EvalRow], f: impl Fn(&EvalRow) -> Option<f64>) -> Option<Stats> {
    let xs: Vec<f64> = rows.iter().filter_map(|r| f(r)).collect();
    stats::stats(&xs)
}

/// The statistics of every group, and the paired comparisons. Pure.
pub fn summarize(plan: &EvalPlan, rows: &[EvalRow]) -> EvalSummary {
    let mut groups = Vec::new();
    for (s, p) in plan
        .scenarios
        .iter()
        .flat_map(|s| plan.plans.iter().map(move |p| (s, p)))
    {
        let suppress = s.scenario.task == Task::Suppress;
        let of = |c: &str| -> Vec<&EvalRow> {
            rows.iter()
                .filter(|r| {
                    r.scenario == s.name && r.faults == p.name && r.controller == c && r.completed
                })
                .collect()
        };
        let first = of(&plan.controllers[0]);
        for (ci, c) in plan.controllers.iter().enumerate() {
            let g = of(c);
            let vs_first = (ci > 0).then(|| compare(&plan.controllers[0], &first, &g, suppress));
            groups.push(Group {
                scenario: s.name.clone(),
                faults: (!p.name.is_empty()).then(|| p.name.clone()),
                controller: c.clone(),
                task: s.scenario.task.as_str().to_string(),
                runs: g.len(),
                planned: plan.seeds.len(),
                out_fraction: (suppress && !g.is_empty()).then(|| {
                    g.iter().filter(|r| r.fire_out_time_s.is_some()).count() as f64 / g.len() as f64
                }),
                fire_out_time_s: suppress
                    .then(|| metric(&g, |r| Some(fire_out_or_duration(r))))
                    .flatten(),
                affected_cells: suppress
                    .then(|| metric(&g, |r| Some(r.affected_cells as f64)))
                    .flatten(),
                burnt_area_m2: suppress
                    .then(|| metric(&g, |r| Some(r.burnt_area_m2)))
                    .flatten(),
                separation_min_m: metric(&g, |r| r.separation_min_m),
                near_miss_ticks: metric(&g, |r| Some(r.near_miss_ticks as f64)),
                front_distance_mean_m: metric(&g, |r| r.front_distance_mean_m),
                front_gap_ratio_max: metric(&g, |r| r.front_gap_ratio_max),
                wall_time_s: metric(&g, |r| Some(r.wall_time_s)),
                lattice: lattice_scores(&g),
                comm_dropped: plan
                    .named_plans()
                    .then(|| metric(&g, |r| Some(r.comm_dropped as f64)))
                    .flatten(),
                vs_first,
            });
        }
    }
    EvalSummary {
        command: plan.command.clone(),
        transport: plan.transport.as_str().into(),
        scenarios: plan.scenarios.iter().map(|s| s.name.clone()).collect(),
        controllers: plan.controllers.clone(),
        seeds: plan.seeds.clone(),
        faults: plan
            .plans
            .iter()
            .filter(|p| !p.name.is_empty())
            .map(|p| p.name.clone())
            .collect(),
        method: METHOD,
        throughput: Throughput::default(),
        groups,
    }
}

/// Haksar & Schwager's measures of a group of lattice runs (`docs/benchmarks.md` §3).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LatticeScores {
    pub runs: usize,
    /// Mean healthy fraction, with a normal 95 % interval (mean ± 1.96 standard errors).
    pub healthy_fraction_mean: f64,
    pub healthy_fraction_ci95: [f64; 2],
    /// Their adjusted score: (share of runs at or above the mean healthy fraction) × (those
    /// runs' mean healthy fraction) × 100, with a 95 % percentile interval from a bootstrap
    /// over the runs (10000 resamples, SplitMix64 seed 12).
    pub adjusted_score: f64,
    pub adjusted_score_ci95: [f64; 2],
    /// Mean fire steps (the ignition counted as 1).
    pub steps_mean: f64,
    /// Their three classes: the share of runs with healthy fraction ≤ 0.2, in (0.2, 0.8], > 0.8.
    pub splits: [f64; 3],
}

/// Their adjusted score of healthy fractions `xs` (`results_adj.ipynb`, after its fix).
pub fn adjusted_score(xs: &[f64]) -> Option<f64> {
    if xs.is_empty() {
        return None;
    }
    let mean = xs.iter().sum::<f64>() / xs.len() as f64;
    let above: Vec<f64> = xs.iter().copied().filter(|&x| x >= mean).collect();
    let above_mean = above.iter().sum::<f64>() / above.len() as f64;
    Some(above.len() as f64 / xs.len() as f64 * above_mean * 100.0)
}

fn lattice_scores(rows: &[&EvalRow]) -> Option<LatticeScores> {
    let xs: Vec<f64> = rows.iter().filter_map(|r| r.healthy_fraction).collect();
    let n = xs.len();
    let adjusted = adjusted_score(&xs)?;
    let mean = xs.iter().sum::<f64>() / n as f64;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n.max(2) - 1) as f64;
    let half = 1.96 * (var / n as f64).sqrt();
    let mut rng = firefleet_common::rng::SplitMix64::new(BOOTSTRAP_SEED);
    let mut boot: Vec<f64> = (0..BOOTSTRAP_RESAMPLES)
        .map(|_| {
            let sample: Vec<f64> = (0..n).map(|_| xs[rng.below(n as u64) as usize]).collect();
            adjusted_score(&sample).expect("non-empty")
        })
        .collect();
    boot.sort_by(f64::total_cmp);
    let at = |q: f64| boot[((q * (boot.len() - 1) as f64).round() as usize).min(boot.len() - 1)];
    let steps: Vec<f64> = rows
        .iter()
        .filter_map(|r| r.lattice_steps)
        .map(|s| s as f64)
        .collect();
    let share = |f: &dyn Fn(f64) -> bool| xs.iter().filter(|&&x| f(x)).count() as f64 / n as f64;
    Some(LatticeScores {
        runs: n,
        healthy_fraction_mean: mean,
        healthy_fraction_ci95: [mean - half, mean + half],
        adjusted_score: adjusted,
        adjusted_score_ci95: [at(0.025), at(0.975)],
        steps_mean: steps.iter().sum::<f64>() / steps.len().max(1) as f64,
        splits: [
            share(&|x| x <= 0.2),
            share(&|x| x > 0.2 && x <= 0.8),
            share(&|x| x > 0.8),
        ],
    })
}

/// `group` against `first`, paired by seed.
fn compare(first_name: &str, first: &[&EvalRow], group: &[&EvalRow], suppress: bool) -> Comparison {
    let pairs: Vec<(&EvalRow, &EvalRow)> = first
        .iter()
        .filter_map(|b| group.iter().find(|r| r.seed == b.seed).map(|r| (*b, *r)))
        .collect();
    let ratio = |f: &dyn Fn(&EvalRow) -> Option<f64>| -> Option<Ratio> {
        let (bs, ns): (Vec<f64>, Vec<f64>) = pairs
            .iter()
            .filter_map(|(b, n)| Some((f(b)?, f(n)?)))
            .filter(|(b, n)| b.is_finite() && n.is_finite())
            .unzip();
        let (r, ci) =
            stats::paired_ratio_of_medians(&bs, &ns, 0.95, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED)?;
        Some(Ratio {
            ratio_of_medians: r,
            ci95: [ci.lo, ci.hi],
        })
    };
    Comparison {
        controller: first_name.to_string(),
        pairs: pairs.len(),
        fire_out_time_s: if suppress {
            ratio(&|r| Some(fire_out_or_duration(r)))
        } else {
            None
        },
        affected_cells: if suppress {
            ratio(&|r| Some(r.affected_cells as f64))
        } else {
            None
        },
        front_distance_mean_m: ratio(&|r| r.front_distance_mean_m),
        front_gap_ratio_max: ratio(&|r| r.front_gap_ratio_max),
    }
}

fn fmt_stats(s: &Option<Stats>, digits: usize) -> String {
    match s {
        Some(s) => format!(
            "{:.d$} [{:.d$}, {:.d$}]",
            s.median,
            s.ci95[0],
            s.ci95[1],
            d = digits
        ),
        None => "-".into(),
    }
}

fn fmt_ratio(r: Option<&Ratio>) -> String {
    match r {
        Some(r) => format!(
            "{:.2} [{:.2}, {:.2}]",
            r.ratio_of_medians, r.ci95[0], r.ci95[1]
        ),
        None => "-".into(),
    }
}

/// `report.md`: one table for the suppress scenarios, one for the track scenarios.
pub fn report_md(plan: &EvalPlan, s: &EvalSummary) -> String {
    let first = &plan.controllers[0];
    // Below six runs no order-statistic interval reaches 95 %: say what [min, max] covers.
    let lowest = s
        .groups
        .iter()
        .filter_map(|g| {
            g.affected_cells
                .as_ref()
                .or(g.front_distance_mean_m.as_ref())
        })
        .map(|st| (st.ci95_coverage, st.n))
        .min_by(|a, b| a.0.total_cmp(&b.0));
    let coverage = match lowest {
        Some((c, n)) if c < 0.95 => format!(
            "; with {n} runs a group's interval is [min, max], which holds the median with \
             probability {:.1} % only",
            100.0 * c
        ),
        _ => String::new(),
    };
    let named = plan.named_plans();
    let mut out = format!(
        "# firefleet eval\n\n    {}\n\n{} scenarios × {}{} controllers × {} seeds ({}), transport {}.\n\n\
Medians over the completed runs with a distribution-free order-statistic interval for the median \
(the shortest whose coverage is at least 95 %{coverage}); `× {first}` is the \
ratio of medians against `{first}` over the same seeds, with a paired-bootstrap 95 % interval. \
A fire that is not out counts as out at the scenario's duration. \
{} runs in {:.1} s on {} worker threads ({:.0} runs a minute on this machine).\n\n![eval](eval.png)\n",
        plan.command,
        plan.scenarios.len(),
        if named {
            format!(
                "{} fault plans ({}) × ",
                s.faults.len(),
                s.faults.join(", ")
            )
        } else {
            String::new()
        },
        plan.controllers.len(),
        plan.seeds.len(),
        seed_text(&plan.seeds),
        plan.transport.as_str(),
        s.throughput.runs,
        s.throughput.wall_time_s,
        s.throughput.jobs,
        s.throughput.runs_per_minute,
    );
    // With fault plans, a column for the plan and one for the messages lost.
    let (fh, fl) = if named {
        (" faults |", " --- |")
    } else {
        ("", "")
    };
    let fcol = |g: &Group| match &g.faults {
        Some(p) => format!(" {p} |"),
        None => String::new(),
    };
    let suppress: Vec<&Group> = s.groups.iter().filter(|g| g.task == "suppress").collect();
    if !suppress.is_empty() {
        let (dh, dl) = if named {
            (" dropped |", " --- |")
        } else {
            ("", "")
        };
        out += &format!(
            "\n| scenario |{fh} controller | runs | fire out | affected cells | × {first} | fire-out time (s) | × {first} |{dh}\n\
| --- |{fl} --- | --- | --- | --- | --- | --- | --- |{dl}\n"
        );
        for g in suppress {
            let v = g.vs_first.as_ref();
            let dropped = if named {
                format!(" {} |", fmt_stats(&g.comm_dropped, 0))
            } else {
                String::new()
            };
            out += &format!(
                "| {} |{} {} | {} | {} | {} | {} | {} | {} |{dropped}\n",
                g.scenario,
                fcol(g),
                g.controller,
                g.runs,
                g.out_fraction
                    .map_or("-".into(), |f| format!("{:.0} %", 100.0 * f)),
                fmt_stats(&g.affected_cells, 0),
                fmt_ratio(v.and_then(|c| c.affected_cells.as_ref())),
                fmt_stats(&g.fire_out_time_s, 1),
                fmt_ratio(v.and_then(|c| c.fire_out_time_s.as_ref())),
            );
        }
    }
    let lattice: Vec<&Group> = s.groups.iter().filter(|g| g.lattice.is_some()).collect();
    if !lattice.is_empty() {
        out += &format!(
            "\nThe lattice benchmark's measures (docs/benchmarks.md): the mean healthy fraction with a \
normal 95 % interval, their adjusted score with a bootstrap 95 % interval, mean fire steps, and the \
share of runs with healthy fraction ≤ 0.2 / (0.2, 0.8] / > 0.8.\n\n\
| scenario |{fh} controller | runs | healthy fraction | adjusted score | fire steps | low / mid / high |\n\
| --- |{fl} --- | --- | --- | --- | --- | --- |\n"
        );
        for g in lattice {
            let l = g.lattice.as_ref().expect("filtered");
            out += &format!(
                "| {} |{} {} | {} | {:.3} [{:.3}, {:.3}] | {:.1} [{:.1}, {:.1}] | {:.1} | {:.0} / {:.0} / {:.0} % |\n",
                g.scenario,
                fcol(g),
                g.controller,
                l.runs,
                l.healthy_fraction_mean,
                l.healthy_fraction_ci95[0],
                l.healthy_fraction_ci95[1],
                l.adjusted_score,
                l.adjusted_score_ci95[0],
                l.adjusted_score_ci95[1],
                l.steps_mean,
                100.0 * l.splits[0],
                100.0 * l.splits[1],
                100.0 * l.splits[2],
            );
        }
    }
    let track: Vec<&Group> = s.groups.iter().filter(|g| g.task == "track").collect();
    if !track.is_empty() {
        out += &format!(
            "\n| scenario |{fh} controller | runs | front distance (m) | × {first} | gap ratio | × {first} |\n\
| --- |{fl} --- | --- | --- | --- | --- | --- |\n"
        );
        for g in track {
            let v = g.vs_first.as_ref();
            out += &format!(
                "| {} |{} {} | {} | {} | {} | {} | {} |\n",
                g.scenario,
                fcol(g),
                g.controller,
                g.runs,
                fmt_stats(&g.front_distance_mean_m, 3),
                fmt_ratio(v.and_then(|c| c.front_distance_mean_m.as_ref())),
                fmt_stats(&g.front_gap_ratio_max, 2),
                fmt_ratio(v.and_then(|c| c.front_gap_ratio_max.as_ref())),
            );
        }
    }
    out
}

/// `1-20`, or the list when it is not one range.
fn seed_text(seeds: &[u64]) -> String {
    let contiguous = seeds.windows(2).all(|w| w[1] == w[0] + 1);
    match (seeds.first(), seeds.last()) {
        (Some(a), Some(b)) if contiguous && seeds.len() > 1 => format!("seeds {a}-{b}"),
        _ => format!(
            "seeds {}",
            seeds
                .iter()
                .map(u64::to_string)
                .collect::<Vec<_>>()
                .join(",")
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flight::InprocOnly;

    #[test]
    fn seeds_parse_as_ranges_and_lists() {
        assert_eq!(parse_seeds("1-4").unwrap(), vec![1, 2, 3, 4]);
        assert_eq!(parse_seeds("1,4,9").unwrap(), vec![1, 4, 9]);
        assert_eq!(parse_seeds(" 1-3, 7 ").unwrap(), vec![1, 2, 3, 7]);
        assert_eq!(parse_seeds("5").unwrap(), vec![5]);
        for (bad, says) in [
            ("", "empty seed list"),
            ("  ", "empty seed list"),
            ("4-1", "the range is empty"),
            ("1,,2", "an empty item"),
            ("a-3", "`a` is not a seed"),
            ("1-", "`` is not a seed"),
            ("-3", "is not a seed"),
            ("1-3,2", "seed 2 is given twice"),
            ("0-999999999", "more than"),
        ] {
            let e = parse_seeds(bad).unwrap_err();
            assert!(e.contains(says), "{bad:?}: {e}");
        }
    }

    #[test]
    fn lists_refuse_empty_and_repeated_items() {
        assert_eq!(
            parse_list("--x", "a, b").unwrap(),
            vec!["a".to_string(), "b".to_string()]
        );
        assert!(parse_list("--x", "").is_err());
        assert!(parse_list("--x", "a,,b").is_err());
        assert!(
            parse_list("--x", "a,a")
                .unwrap_err()
                .to_string()
                .contains("twice")
        );
    }

    fn args(scenarios: &str, seeds: &str, controllers: &str) -> EvalArgs {
        EvalArgs {
            scenarios: scenarios.into(),
            seeds: seeds.into(),
            controllers: controllers.into(),
            agent_cmds: Vec::new(),
            out: std::env::temp_dir().join(format!("ff-eval-unit-{}", std::process::id())),
            force: false,
            jobs: Some(2),
            transport: Transport::Inproc,
            faults: None,
            keep_runs: false,
            quiet: true,
        }
    }

    #[test]
    fn bad_input_is_refused_naming_what_is_wrong() {
        let r = |a: EvalArgs| {
            resolve(&a, "firefleet".into(), String::new(), &InprocOnly)
                .unwrap_err()
                .to_string()
        };
        // An external program as a controller: NAME=COMMAND, a fresh name, processes only.
        for (cmds, transport, want) in [
            (vec!["nocommand"], Transport::Ipc, "NAME=COMMAND"),
            (
                vec!["paper=python3 x.py"],
                Transport::Ipc,
                "already a controller",
            ),
            (vec!["a b=python3 x.py"], Transport::Ipc, "letters, digits"),
            (vec!["es="], Transport::Ipc, "empty command"),
            (
                vec!["es=python3 x.py"],
                Transport::Inproc,
                "needs --transport ipc",
            ),
        ] {
            let mut a = args("paper-suppress-single", "1-2", "paper");
            a.agent_cmds = cmds.into_iter().map(String::from).collect();
            a.transport = transport;
            let e = r(a);
            assert!(e.contains("--agent-cmd") && e.contains(want), "{e}");
        }
        let e = r(args("paper-suppress-single", "1-2", "paper,nope"));
        assert!(
            e.contains("unknown controller `nope`") && e.contains("paper"),
            "{e}"
        );
        let e = r(args("paper-nope", "1-2", "paper"));
        assert!(
            e.contains("unknown preset `paper-nope`") && e.contains("paper-suppress-double"),
            "{e}"
        );
        let e = r(args("paper-suppress-single", "3-1", "paper"));
        assert!(e.contains("--seeds") && e.contains("empty"), "{e}");
        let e = r(args("/no/such/file.toml", "1", "paper"));
        assert!(e.contains("/no/such/file.toml"), "{e}");
        let mut a = args("paper-suppress-single", "1", "paper");
        a.jobs = Some(0);
        assert!(r(a).contains("--jobs"));
        let p = resolve(
            &args("paper-suppress-single,paper-track-static", "1-3", "paper"),
            "firefleet".into(),
            String::new(),
            &InprocOnly,
        )
        .unwrap();
        assert_eq!(p.jobs().len(), 6);
        // A preset's shipped files are loaded, as `firefleet run --preset` loads them.
        let h = resolve(
            &args("hard-tanks-small", "1", "sweep"),
            "firefleet".into(),
            String::new(),
            &InprocOnly,
        )
        .unwrap();
        assert!(h.scenarios[0].scenario.fire.fuel_data.0.is_some());
        assert_eq!(
            p.run_dir(&p.jobs()[4]),
            Path::new("runs/paper-track-static/paper/s2")
        );
    }

    fn row(scenario: &str, controller: &str, seed: u64, cells: usize, out: Option<f64>) -> EvalRow {
        EvalRow {
            scenario: scenario.into(),
            controller: controller.into(),
            seed,
            task: "suppress".into(),
            completed: true,
            end_reason: if out.is_some() {
                "fire-out"
            } else {
                "duration"
            }
            .into(),
            fire_out_time_s: out,
            sim_time_s: out.unwrap_or(600.0),
            duration_s: 600.0,
            affected_cells: cells,
            burnt_area_m2: cells as f64,
            wall_time_s: 0.5,
            ..EvalRow::default()
        }
    }

    #[test]
    fn groups_count_a_fire_not_out_as_the_duration_and_pair_by_seed() {
        let plan = resolve(
            &args("paper-suppress-single", "1-4", "paper,paper"),
            "firefleet".into(),
            String::new(),
            &InprocOnly,
        );
        // Two controllers of one name are refused…
        assert!(plan.is_err());
        let mut plan = resolve(
            &args("paper-suppress-single", "1-4", "paper"),
            "firefleet".into(),
            String::new(),
            &InprocOnly,
        )
        .unwrap();
        // …so a second, fictitious controller is added by hand for this pure test.
        plan.controllers.push("other".into());
        let s = "paper-suppress-single";
        let rows = vec![
            row(s, "paper", 1, 100, Some(300.0)),
            row(s, "paper", 2, 200, None),
            row(s, "paper", 3, 300, Some(200.0)),
            row(s, "paper", 4, 400, Some(100.0)),
            row(s, "other", 4, 200, Some(50.0)),
            row(s, "other", 3, 150, Some(100.0)),
            row(s, "other", 2, 100, Some(300.0)),
            row(s, "other", 1, 50, Some(150.0)),
        ];
        let sum = summarize(&plan, &rows);
        let g = &sum.groups[0];
        assert_eq!((g.runs, g.out_fraction), (4, Some(0.75)));
        // 100, 200, 300, 600 (not out = the duration).
        assert_eq!(g.fire_out_time_s.as_ref().unwrap().median, 250.0);
        let v = sum.groups[1].vs_first.as_ref().unwrap();
        assert_eq!(v.pairs, 4);
        let a = v.affected_cells.unwrap();
        assert_eq!(a.ratio_of_medians, 0.5);
        assert_eq!(a.ci95, [0.5, 0.5], "every pair is exactly half");
        let f = v.fire_out_time_s.unwrap();
        assert_eq!(f.ratio_of_medians, 125.0 / 250.0);
        let md = report_md(&plan, &sum);
        assert!(
            md.contains("| paper-suppress-single | other | 4 | 100 % |"),
            "{md}"
        );
        assert_eq!(
            serde_json::to_value(&sum).unwrap()["groups"][0]["affected_cells"]["ci95"],
            serde_json::json!([100.0, 400.0])
        );
    }
}
