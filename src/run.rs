//! `firefleet run`: resolve every flag into a plan (nothing is created or printed before it
//! is valid), make the run directory, fly the swarm on the chosen transport, write the
//! summary and the pictures.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Instant;

use anyhow::{Context, bail};

use firefleet_common::presets;
use firefleet_common::rundir::{self, EndReason, Summary};
use firefleet_common::scenario::Scenario;
use firefleet_common::wake::Wake;
use firefleet_ipc::supervise::Ipc;
use firefleet_supervisor::flight::{self, ProcessLayer, Transport};
use firefleet_supervisor::plan::{
    AgentProgram, SwarmPlan, check_checkpoint_every_s, check_realtime_factor,
    check_rejoin_timeout_s, check_tick_deadline_ms,
};
use firefleet_supervisor::signals;
use firefleet_world::faults::FaultPlan;

use crate::cli::RunArgs;
use crate::out;

/// A run, resolved.
pub struct RunPlan {
    pub swarm: SwarmPlan,
    /// The flags that override the scenario's controllers, for the replay command.
    pub controller: Option<String>,
    pub agent_cmd: Option<String>,
    pub agent_label: Option<String>,
    pub transport: Transport,
    /// The fault plan file's text, copied into the run directory (the replay reads it).
    pub faults_text: Option<String>,
    pub out: Option<PathBuf>,
    pub force: bool,
    pub quiet: bool,
    pub no_plots: bool,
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
    if !args.hosts.is_empty() {
        sc.hosts = args.hosts.clone();
    }
    if let Err((key, msg)) = sc.validate() {
        let flag = match key.as_str() {
            "agents" if args.agents.is_some() => "--agents",
            "duration_s" if args.duration.is_some() => "--duration",
            k if k.starts_with("hosts") && !args.hosts.is_empty() => "--host",
            _ => "",
        };
        if flag.is_empty() {
            bail!("`{key}`: {msg}");
        }
        bail!("{flag}: {msg}");
    }
    Ok(sc)
}

/// What a run was started with beyond its scenario and fault plan (`run.json` in its
/// directory): what `--resume` needs to continue it exactly.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct RunFile {
    pub transport: Transport,
    pub programs: Vec<AgentProgram>,
    pub tick_deadline_ms: u64,
    pub rejoin_timeout_s: f64,
    pub realtime_factor: Option<f64>,
    pub checkpoint_every_s: Option<f64>,
    pub fixtures: Vec<(usize, firefleet_agent::fixture::Fixture)>,
    pub controller: Option<String>,
    pub agent_cmd: Option<String>,
    pub agent_label: Option<String>,
    /// `--wake` (absent: datagram).
    #[serde(default, skip_serializing_if = "is_datagram")]
    pub wake: Wake,
    /// `--key-file` (the hosts are in the scenario).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub key_file: Option<PathBuf>,
}

fn is_datagram(w: &Wake) -> bool {
    *w == Wake::Datagram
}

pub const RUN_JSON: &str = "run.json";
/// Largest `run.json` or `faults.toml` a resumed run reads (each is a few kilobytes).
const MAX_RUN_FILE_BYTES: u64 = 1 << 20;

/// `--resume DIR`: the plan of the run in DIR, from its own files.
fn resolve_resume(args: &RunArgs, dir: &Path) -> anyhow::Result<RunPlan> {
    let read = |name: &str| {
        firefleet_common::bounded::read_to_string(&dir.join(name), MAX_RUN_FILE_BYTES)
            .with_context(|| format!("{}: cannot resume: reading {name}", dir.display()))
    };
    let rf: RunFile = serde_json::from_str(&read(RUN_JSON)?)
        .with_context(|| format!("{}: {RUN_JSON}", dir.display()))?;
    if let Ok(s) = Summary::read(dir)
        && s.completed
    {
        bail!(
            "{}: the run completed; there is nothing to resume",
            dir.display()
        );
    }
    if !dir
        .join(firefleet_world::checkpoint::CHECKPOINT_FILE)
        .exists()
    {
        bail!(
            "{}: no checkpoint to resume from (was it run with --checkpoint-every-s 0?)",
            dir.display()
        );
    }
    let sc = Scenario::from_file(&dir.join(rundir::SCENARIO_TOML))?;
    let faults_text = dir
        .join(FAULTS_TOML)
        .exists()
        .then(|| read(FAULTS_TOML))
        .transpose()?;
    let faults = match &faults_text {
        Some(_) => FaultPlan::from_file(&dir.join(FAULTS_TOML))?,
        None => FaultPlan::default(),
    };
    let schedule = faults
        .schedule(sc.agents, sc.seed, sc.dt_s)
        .map_err(|e| anyhow::anyhow!("{}: {e}", dir.join(FAULTS_TOML).display()))?;
    let transport = rf.transport;
    if rf.programs.len() != sc.agents {
        bail!(
            "{}: {RUN_JSON} names {} agents, the scenario {}",
            dir.display(),
            rf.programs.len(),
            sc.agents
        );
    }
    check_resumed(&rf, &sc, dir, args.trust_commands)?;
    if transport == Transport::Ipc {
        Ipc.preflight(sc.agents)?;
    }
    let mut swarm = SwarmPlan::new(
        sc,
        std::env::current_exe().context("locating the firefleet executable")?,
        firefleet_agent::laws::DEFAULT_LAW,
    );
    swarm.tick_deadline_ms = rf.tick_deadline_ms;
    swarm.rejoin_timeout_s = rf.rejoin_timeout_s;
    swarm.realtime_factor = rf.realtime_factor;
    swarm.checkpoint_every_s = rf.checkpoint_every_s;
    if let Some(n) = check_threads(args.threads, transport == Transport::Ipc)? {
        swarm.inproc_threads = n;
    }
    swarm.faults = faults;
    swarm.schedule = schedule;
    swarm.programs = rf.programs;
    swarm.fixtures = rf.fixtures;
    swarm.wake = rf.wake;
    swarm.key_file = rf.key_file;
    swarm.resume = true;
    Ok(RunPlan {
        swarm,
        controller: rf.controller,
        agent_cmd: rf.agent_cmd,
        agent_label: rf.agent_label,
        transport,
        faults_text,
        out: Some(dir.to_owned()),
        force: false,
        quiet: args.quiet,
        no_plots: args.no_plots,
    })
}

/// A resumed run's values, checked as their flags were when it started (a run directory
/// may come from elsewhere: `docs/design.md`, "Threat model"); the programs it would start
/// are shown and need `--trust-commands`.
fn check_resumed(rf: &RunFile, sc: &Scenario, dir: &Path, trust: bool) -> anyhow::Result<()> {
    let file = dir.join(RUN_JSON);
    let bad = |key: &str, m: String| {
        anyhow::anyhow!(
            "{}: `{key}`: {m} (a resumed run's values are checked as its flags were)",
            file.display()
        )
    };
    if let Some(f) = rf.realtime_factor {
        check_realtime_factor(f).map_err(|m| bad("realtime_factor", m))?;
    }
    check_tick_deadline_ms(rf.tick_deadline_ms).map_err(|m| bad("tick_deadline_ms", m))?;
    check_rejoin_timeout_s(rf.rejoin_timeout_s).map_err(|m| bad("rejoin_timeout_s", m))?;
    if let Some(s) = rf.checkpoint_every_s {
        match check_checkpoint_every_s(s) {
            Ok(Some(_)) => {}
            Ok(None) => return Err(bad("checkpoint_every_s", "0 is written as null".into())),
            Err(m) => return Err(bad("checkpoint_every_s", m)),
        }
    }
    let ipc = rf.transport == Transport::Ipc;
    if let Some((id, _)) = rf.fixtures.iter().find(|(id, _)| *id >= sc.agents) {
        return Err(bad(
            "fixtures",
            format!("agent {id} does not exist ({} agents)", sc.agents),
        ));
    }
    if !ipc && !rf.fixtures.is_empty() {
        return Err(bad("fixtures", "need the ipc transport".into()));
    }
    let mut commands: Vec<(&str, Vec<usize>)> = Vec::new();
    for (id, p) in rf.programs.iter().enumerate() {
        match p {
            AgentProgram::BuiltIn { law } => {
                firefleet_agent::controller::law(law)
                    .map_err(|e| bad("programs", e.to_string()))?;
            }
            AgentProgram::External { command, .. } => {
                match commands.iter_mut().find(|(c, _)| c == command) {
                    Some((_, ids)) => ids.push(id),
                    None => commands.push((command, vec![id])),
                }
            }
        }
    }
    if !commands.is_empty() {
        if !ipc {
            return Err(bad(
                "programs",
                "external programs need the ipc transport".into(),
            ));
        }
        if rf.wake != Wake::Datagram {
            return Err(bad(
                "wake",
                "external programs speak the datagram wake path".into(),
            ));
        }
        if !trust {
            let list: Vec<String> = commands
                .iter()
                .map(|(c, ids)| format!("  {c}    (agents {})", ids_text(ids)))
                .collect();
            bail!(
                "{}: resuming this run starts these programs:\n{}\na run directory can hold any command: read them, then add --trust-commands to run them",
                file.display(),
                list.join("\n")
            );
        }
    }
    if !sc.hosts.is_empty() {
        check_hosts(ipc, rf.wake, rf.key_file.as_deref())?;
    }
    Ok(())
}

/// Agent ids as ranges: `0-3, 7`.
fn ids_text(ids: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < ids.len() {
        let mut j = i;
        while j + 1 < ids.len() && ids[j + 1] == ids[j] + 1 {
            j += 1;
        }
        out.push(if j > i {
            format!("{}-{}", ids[i], ids[j])
        } else {
            ids[i].to_string()
        });
        i = j + 1;
    }
    out.join(", ")
}

/// Most threads `--threads` takes.
const MAX_THREADS: usize = 64;

/// `--threads`: 1..=64, and only in-process (an ipc run's agents are processes of their own).
fn check_threads(threads: Option<usize>, ipc: bool) -> anyhow::Result<Option<usize>> {
    match threads {
        None => Ok(None),
        Some(_) if ipc => anyhow::bail!(
            "--threads: only with --transport inproc (over ipc every agent is a process of its own)"
        ),
        Some(n) if !(1..=MAX_THREADS).contains(&n) => {
            anyhow::bail!("--threads: must be 1..={MAX_THREADS}, found {n}")
        }
        Some(n) => Ok(Some(n)),
    }
}

/// Every flag, checked and resolved. Creates nothing.
pub fn resolve(args: &RunArgs) -> anyhow::Result<RunPlan> {
    if let Some(dir) = &args.resume {
        return resolve_resume(args, dir);
    }
    let mut sc = resolve_scenario(args)?;
    let ipc = args.transport == Transport::Ipc;
    let realtime_factor = args
        .realtime_factor
        .map(check_realtime_factor)
        .transpose()
        .map_err(|m| anyhow::anyhow!("--realtime-factor: {m}"))?;
    let tick_deadline_ms = check_tick_deadline_ms(args.tick_deadline_ms)
        .map_err(|m| anyhow::anyhow!("--tick-deadline-ms: {m}"))?;
    let threads = check_threads(args.threads, ipc)?;
    let checkpoint_every_s = check_checkpoint_every_s(args.checkpoint_every_s)
        .map_err(|m| anyhow::anyhow!("--checkpoint-every-s: {m}"))?;
    check_rejoin_timeout_s(args.rejoin_timeout_s)
        .map_err(|m| anyhow::anyhow!("--rejoin-timeout-s: {m}"))?;
    let (faults, faults_text) = match &args.faults {
        Some(p) => {
            let plan = FaultPlan::from_file(p)?;
            let text = firefleet_common::bounded::read_to_string(
                p,
                firefleet_world::faults::MAX_PLAN_BYTES,
            )
            .with_context(|| format!("reading {}", p.display()))?;
            (plan, Some(text))
        }
        None => (FaultPlan::default(), None),
    };
    let schedule = faults.schedule(sc.agents, sc.seed, sc.dt_s).map_err(|e| {
        anyhow::anyhow!(
            "{}: {e}",
            args.faults.as_deref().unwrap_or(Path::new("")).display()
        )
    })?;
    for (id, _) in &args.agent_fixture {
        if *id >= sc.agents {
            bail!(
                "--agent-fixture: agent {id} does not exist ({} agents)",
                sc.agents
            );
        }
    }
    if !ipc && !args.agent_fixture.is_empty() {
        bail!("--agent-fixture needs the ipc transport (fixtures are misbehaving processes)");
    }
    let programs = programs(args, &sc)?;
    // The recorded scenario names the law flown (the world reads from it who treats nothing:
    // `Scenario::treats`); external programs always treat.
    if let Some(law) = &args.controller {
        sc.control.controller = law.clone();
    }
    if args.agent_cmd.is_some() {
        sc.control.controller = firefleet_agent::laws::DEFAULT_LAW.to_string();
    }
    if !ipc
        && let Some(AgentProgram::External { .. }) = programs
            .iter()
            .find(|p| matches!(p, AgentProgram::External { .. }))
    {
        bail!(
            "external agent programs (--agent-cmd, or `command` in [[control.agents]]) need the ipc transport: a program is a process"
        );
    }
    // `--wake`, else the scenario's `[ipc] wake` (which the in-process transport ignores).
    let wake = match args.wake {
        Some(w) => {
            if w != Wake::Datagram && !ipc {
                bail!("--wake {w}: needs the ipc transport (it is how processes wake)");
            }
            w
        }
        None if ipc => sc.ipc.wake,
        None => Wake::Datagram,
    };
    if wake != Wake::Datagram
        && programs
            .iter()
            .any(|p| matches!(p, AgentProgram::External { .. }))
    {
        let whence = match args.wake {
            Some(_) => format!("--wake {wake}"),
            None => format!(
                "the scenario's `[ipc] wake = \"{wake}\"` (give --wake datagram to override it)"
            ),
        };
        bail!(
            "{whence}: built-in agents only (an external program speaks the default iceoryx2 service, docs/protocol.md)"
        );
    }
    if !sc.hosts.is_empty() {
        check_hosts(ipc, wake, args.key_file.as_deref())?;
    }
    if ipc {
        // Before anything is created: a run that cannot open its connections fails up front.
        Ipc.preflight(sc.agents)?;
    }
    if let Some(out) = &args.out {
        rundir::check_out_dir(out, args.force)?;
    }
    let mut swarm = SwarmPlan::new(
        sc,
        std::env::current_exe().context("locating the firefleet executable")?,
        firefleet_agent::laws::DEFAULT_LAW,
    );
    swarm.tick_deadline_ms = tick_deadline_ms;
    swarm.rejoin_timeout_s = args.rejoin_timeout_s;
    swarm.realtime_factor = realtime_factor;
    if let Some(n) = threads {
        swarm.inproc_threads = n;
    }
    swarm.faults = faults;
    swarm.schedule = schedule;
    swarm.programs = programs;
    swarm.fixtures = args.agent_fixture.clone();
    swarm.checkpoint_every_s = checkpoint_every_s;
    swarm.wake = wake;
    swarm.key_file = args.key_file.clone();
    Ok(RunPlan {
        swarm,
        controller: args.controller.clone(),
        agent_cmd: args.agent_cmd.clone(),
        agent_label: args.agent_label.clone(),
        transport: args.transport,
        faults_text,
        out: args.out.clone(),
        force: args.force,
        quiet: args.quiet,
        no_plots: args.no_plots,
    })
}

/// A run with agents on other hosts (`docs/hosts.md`) needs processes, the default wake path
/// and a key file fit to use: checked before anything starts.
fn check_hosts(ipc: bool, wake: Wake, key_file: Option<&Path>) -> anyhow::Result<()> {
    if !ipc {
        bail!(
            "agents on other hosts (--host, [[hosts]]) need the ipc transport: they are processes"
        );
    }
    if wake != Wake::Datagram {
        bail!(
            "agents on other hosts need the datagram wake path (the relay waits in a WaitSet); drop --wake or [ipc] wake"
        );
    }
    let Some(key) = key_file else {
        bail!(
            "agents on other hosts need --key-file FILE, the key their `firefleet host` daemons know"
        );
    };
    firefleet_ipc::hosts::key::load(key)?;
    Ok(())
}

/// An agent program's command names a program that exists, and a `.py` script it is given
/// too, before anything starts (a typo used to surface only as every agent exiting at once).
/// Commands run through `/bin/sh` in the current directory: a relative path is taken from
/// there, a bare name is looked for in `PATH`. A command using shell syntax in its first word
/// is left to the shell.
fn check_program(cmd: &str, key: &str) -> anyhow::Result<()> {
    use std::os::unix::fs::PermissionsExt;
    let shellish =
        |w: &str| w.contains(['$', '`', '(', ')', ';', '|', '&', '<', '>', '\'', '"', '=']);
    let mut words = cmd.split_whitespace();
    let Some(first) = words.next().filter(|w| !shellish(w)) else {
        return Ok(());
    };
    let cwd = std::env::current_dir().unwrap_or_default();
    let runnable = |p: &Path| {
        std::fs::metadata(p).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
    };
    if first.contains('/') {
        if !runnable(Path::new(first)) {
            bail!(
                "{key}: `{first}` is not an executable file (a relative path is taken from the current directory, {})",
                cwd.display()
            );
        }
    } else {
        let path = std::env::var_os("PATH").unwrap_or_default();
        if !std::env::split_paths(&path).any(|d| runnable(&d.join(first))) {
            bail!("{key}: no program `{first}` in PATH");
        }
    }
    for w in words.take_while(|w| !shellish(w)) {
        if w.ends_with(".py") && !w.starts_with('-') && !Path::new(w).is_file() {
            bail!(
                "{key}: the script `{w}` does not exist (a relative path is taken from the current directory, {})",
                cwd.display()
            );
        }
    }
    Ok(())
}

/// The built-in laws a scenario names exist (`firefleet check`, `firefleet eval`).
pub use firefleet_supervisor::plan::check_laws;

/// Who flies each agent: `--agent-cmd` (everyone), else the scenario's `[[control.agents]]`
/// overrides over `--controller` or `control.controller`. Every law name is checked.
fn programs(args: &RunArgs, sc: &Scenario) -> anyhow::Result<Vec<AgentProgram>> {
    let external = |command: &str, label: Option<&str>| AgentProgram::External {
        command: command.to_string(),
        label: match label {
            Some(n) => format!("external:{n}"),
            None => "external".to_string(),
        },
    };
    // Programs placed on other hosts are looked for there, by their daemons.
    let local = sc.hosts.is_empty();
    if let Some(cmd) = &args.agent_cmd {
        if cmd.trim().is_empty() {
            bail!("--agent-cmd: empty command");
        }
        if local {
            check_program(cmd, "--agent-cmd")?;
        }
        return Ok(vec![external(cmd, args.agent_label.as_deref()); sc.agents]);
    }
    let default = args.controller.as_deref().unwrap_or(&sc.control.controller);
    let check = |name: &str, key: &str| -> anyhow::Result<AgentProgram> {
        firefleet_agent::controller::law(name).map_err(|e| anyhow::anyhow!("{key}: {e}"))?;
        Ok(AgentProgram::BuiltIn {
            law: name.to_string(),
        })
    };
    let key = if args.controller.is_some() {
        "--controller".to_string()
    } else {
        "`control.controller`".to_string()
    };
    let mut out = vec![check(default, &key)?; sc.agents];
    for (i, o) in sc.control.agents.iter().enumerate() {
        let p = match (&o.controller, &o.command) {
            (Some(law), _) => check(law, &format!("`control.agents[{i}].controller`"))?,
            (None, Some(cmd)) => {
                if local {
                    check_program(cmd, &format!("`control.agents[{i}].command`"))?;
                }
                external(cmd, o.label.as_deref())
            }
            (None, None) => unreachable!("validated by the scenario"),
        };
        for &id in &o.ids {
            out[id] = p.clone();
        }
    }
    Ok(out)
}

/// The one command that replays a run from its own directory.
fn replay_command(plan: &RunPlan, dir: &Path) -> String {
    let q = |p: &Path| shell_quote(&p.display().to_string());
    let mut s = format!(
        "firefleet run --scenario {} --transport {}",
        q(&dir.join(rundir::SCENARIO_TOML)),
        plan.transport.as_str()
    );
    if plan.faults_text.is_some() {
        s += &format!(" --faults {}", q(&dir.join(FAULTS_TOML)));
    }
    // The scenario file holds the laws and programs per agent; only the flags that
    // override it for everyone are repeated.
    if let Some(cmd) = &plan.agent_cmd {
        s += &format!(" --agent-cmd {}", shell_quote(cmd));
        if let Some(l) = &plan.agent_label {
            s += &format!(" --agent-label {}", shell_quote(l));
        }
    } else if let Some(law) = &plan.controller {
        s += &format!(" --controller {law}");
    }
    if let Some(f) = plan.swarm.realtime_factor {
        s += &format!(" --realtime-factor {f}");
    }
    if plan.swarm.wake != Wake::Datagram {
        s += &format!(" --wake {}", plan.swarm.wake);
    }
    s += &format!(" --out {}", q(&dir.with_extension("replay")));
    s
}

fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"/._-:=,+".contains(&b))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// The fault plan as the run used it, beside its scenario.
pub const FAULTS_TOML: &str = "faults.toml";

/// Copies the files the scenario names (its fuel map) into the run directory and points the
/// scenario at the copies (relative to the run directory's `scenario.toml`), so the run
/// directory alone replays and resumes the run.
fn bring_files(sc: &mut Scenario, dir: &Path) -> anyhow::Result<()> {
    if sc.fire.fuel_map.is_empty() {
        return Ok(());
    }
    let loaded = sc
        .fire
        .fuel_data
        .0
        .clone()
        .context("the fuel map was not loaded")?;
    // The copy is as private as the map it came from (made so before a byte is written).
    (|| {
        use std::io::Write as _;
        use std::os::unix::fs::PermissionsExt as _;
        let mut f = rundir::create_new_file(&dir.join(firefleet_common::fuel::RUN_DIR_FUEL_MAP))?;
        f.set_permissions(std::fs::Permissions::from_mode(loaded.mode & 0o666))?;
        f.write_all(loaded.text.as_bytes())
    })()
    .with_context(|| format!("writing {}", firefleet_common::fuel::RUN_DIR_FUEL_MAP))?;
    sc.fire.fuel_map = firefleet_common::fuel::RUN_DIR_FUEL_MAP.to_string();
    Ok(())
}

/// A new run that failed before its world started (a host refused the key, a daemon did not
/// answer, a program would not start) recorded nothing: its directory would only be a
/// run-shaped leftover for `firefleet report` to trip on, so it goes. A resumed run's
/// directory, or one with any event, stays as the record.
fn discard_if_nothing_ran(dir: &Path, resume: bool) {
    let events = dir.join(rundir::EVENTS_JSONL);
    let empty = std::fs::metadata(&events).map_or(true, |m| m.len() == 0);
    if !resume && empty && std::fs::remove_dir_all(dir).is_ok() {
        eprintln!("firefleet: nothing ran; removed {}", dir.display());
    }
}

pub fn run(args: &RunArgs) -> anyhow::Result<ExitCode> {
    let mut plan = resolve(args)?;
    let label = format!(
        "{}-s{}",
        plan.swarm.scenario.preset.as_deref().unwrap_or("scenario"),
        plan.swarm.scenario.seed
    );
    let dir = if plan.swarm.resume {
        plan.out.clone().expect("a resumed run has its directory")
    } else {
        let dir = rundir::create_run_dir(plan.out.as_deref(), &label, plan.force)?;
        bring_files(&mut plan.swarm.scenario, &dir)?;
        dir
    };
    let plan = plan;
    let sc = &plan.swarm.scenario;
    if !plan.swarm.resume {
        rundir::write_new_file(&dir.join(rundir::SCENARIO_TOML), sc.to_toml().as_bytes())
            .context("writing scenario.toml")?;
        if let Some(text) = &plan.faults_text {
            rundir::write_new_file(&dir.join(FAULTS_TOML), text.as_bytes())
                .context("writing faults.toml")?;
        }
        let rf = RunFile {
            transport: plan.transport,
            programs: plan.swarm.programs.clone(),
            tick_deadline_ms: plan.swarm.tick_deadline_ms,
            rejoin_timeout_s: plan.swarm.rejoin_timeout_s,
            realtime_factor: plan.swarm.realtime_factor,
            checkpoint_every_s: plan.swarm.checkpoint_every_s,
            fixtures: plan.swarm.fixtures.clone(),
            controller: plan.controller.clone(),
            agent_cmd: plan.agent_cmd.clone(),
            agent_label: plan.agent_label.clone(),
            wake: plan.swarm.wake,
            key_file: plan.swarm.key_file.clone(),
        };
        rundir::write_new_file(
            &dir.join(RUN_JSON),
            (serde_json::to_string_pretty(&rf)? + "\n").as_bytes(),
        )
        .context("writing run.json")?;
    }
    let transport = plan.transport.as_str();
    // `--quiet` leaves only errors and the result line (which says the seed too).
    if !plan.quiet {
        out!(
            "firefleet: {}{} ({}), {} agents, seed {}, transport {} -> {}",
            if plan.swarm.resume { "resuming " } else { "" },
            sc.preset.as_deref().unwrap_or("scenario"),
            sc.task.as_str(),
            sc.agents,
            sc.seed,
            transport,
            dir.display()
        );
    }
    let replay = replay_command(&plan, &dir);
    let bar = progress_bar(plan.quiet, sc.ticks());
    // In-process the flag is the stop; an ipc run's supervisor takes the signals itself.
    let stop = match plan.transport {
        Transport::Inproc => Some(signals::install_stop_flag()),
        Transport::Ipc => None,
    };
    let flown = flight::fly(
        &plan.swarm,
        plan.transport,
        &dir,
        replay,
        &Ipc,
        &mut |k| {
            if let Some(b) = &bar {
                b.set_position(k);
            }
        },
        &|| stop.as_ref().is_some_and(|f| f.load(Ordering::Relaxed)),
    );
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let flown = match flown {
        Ok(f) => f,
        Err(e) => {
            discard_if_nothing_ran(&dir, plan.swarm.resume);
            return Err(e);
        }
    };
    let s = flown.summary;
    let failed_start = s.end_reason == EndReason::AgentFailed;
    match &flown.died {
        // Nothing flew: the agent's own words and its log say the rest.
        Some(why) if failed_start => eprintln!("firefleet: error: {why}"),
        Some(why) => eprintln!(
            "firefleet: error: {why} at sim time {:.1} s; summary.json holds what was measured up to tick {}",
            s.sim_time_s, s.ticks
        ),
        None => {}
    }
    if !flown.shm_left.is_empty() {
        eprintln!(
            "firefleet: warning: shared memory left behind: {:?}",
            flown.shm_left
        );
    }
    if failed_start {
        return Ok(ExitCode::FAILURE);
    }
    report(&s, &dir);
    if !plan.no_plots {
        let t1 = Instant::now();
        match firefleet_plot::render(&dir) {
            Ok(pngs) if !plan.quiet => out!(
                "firefleet: drew {} files in {:.2} s: {}",
                pngs.len(),
                t1.elapsed().as_secs_f64(),
                list_paths(&pngs)
            ),
            Ok(_) => {}
            Err(e) => {
                eprintln!("firefleet: warning: rendering the pictures and replay page: {e:#}")
            }
        }
    }
    if s.end_reason == EndReason::Interrupted
        && dir
            .join(firefleet_world::checkpoint::CHECKPOINT_FILE)
            .is_file()
    {
        eprintln!(
            "firefleet: continue it with: firefleet run --resume {}",
            dir.display()
        );
    }
    if s.task == "suppress"
        && s.fire_out_time_s.is_none()
        && s.end_reason == EndReason::Duration
        && s.controllers.contains_key("paper")
    {
        out!(
            "firefleet: the paper's law did not put this fire out; `--controller sweep` is the \
             recommended law for harder fires (`firefleet controllers`, docs/eval.md)"
        );
    }
    let surprising = !s.completed || s.faults.iter().any(|f| f.rejoin_failed);
    if surprising && !s.faults.is_empty() {
        eprintln!("firefleet: replay it with: {}", s.replay);
    }
    Ok(if s.completed {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

pub fn list_paths(paths: &[PathBuf]) -> String {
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
    // "fire out after 155.5 sim-s …" says it once; otherwise how the run ended, then where
    // the fire or the front stands.
    let reason = match s.end_reason {
        EndReason::FireOut => "fire out after",
        EndReason::Duration => "flew its duration,",
        EndReason::Interrupted => "interrupted after",
        EndReason::WorldDied => "world died after",
        EndReason::AgentFailed => "an agent failed at start, after",
    };
    let done = match s.fire_out_time_s {
        Some(_) => String::new(),
        None if s.task == "suppress" => {
            format!("; fire not out ({} cells burning)", s.burning_cells_final)
        }
        None => match (s.front_distance_mean_m, s.front_gap_ratio_max) {
            (Some(d), Some(g)) => format!("; front distance {d:.2} m, gap ratio {g:.2}"),
            _ => "; no front".into(),
        },
    };
    out!(
        "firefleet: {} {:.1} sim-s ({} ticks) in {:.2} s wall{}; min separation {}; seed {}, hash {}; summary {}",
        reason,
        s.sim_time_s,
        s.ticks,
        s.wall_time_s,
        done,
        match (s.separation_min_m, s.safety.near_miss_ticks) {
            (None, _) => "-".into(),
            (Some(d), 0) => format!("{d:.2} m"),
            (Some(d), n) => format!(
                "{d:.2} m ({n} near-miss ticks under {} m)",
                s.safety.min_separation_m
            ),
        },
        s.seed,
        &s.trajectory_sha256.get(..12).unwrap_or("-"),
        dir.join(rundir::SUMMARY_JSON).display()
    );
}
