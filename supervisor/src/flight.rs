//! One plan → one [`Summary`]: how `run` and `eval` fly a swarm, on either transport.
//!
//! `firefleet run` and every run of `firefleet eval` go through [`fly`]: the in-process run is
//! called here, the multi-process run through the [`ProcessLayer`] the binary hands in (the
//! `firefleet-ipc` crate implements it), so this crate — and `eval` with it — never links
//! iceoryx2. Whatever the transport, the summary is put together by one function from one
//! kind of record, and written to the run directory with the per-link latency table.

use std::path::Path;
use std::time::Instant;

use anyhow::Context;

use firefleet_common::rundir::{
    self, EndReason, FaultRecord, HostRecord, Processes, Summary, UnplannedExit, WorldOutcome,
};

use crate::plan::SwarmPlan;
use crate::summary::{RunRecord, summary};

/// How the swarm of a run flies.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// One OS process per UAV plus a world process, over iceoryx2 shared memory.
    Ipc,
    /// Everything in this process (the bit-exact reference).
    Inproc,
}

impl Transport {
    pub fn as_str(self) -> &'static str {
        match self {
            Transport::Ipc => "ipc",
            Transport::Inproc => "inproc",
        }
    }
}

impl std::fmt::Display for Transport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What a run measured: the world's outcome and the supervisor's record (in-process: of the
/// simulated processes; `run_id`, `died` and `shm_left` are a real run's only).
#[derive(Clone, Debug, Default)]
pub struct RunResult {
    /// What the world measured (from its `Done` report; after a world death, rebuilt from
    /// its `ticks.csv`, without a trajectory hash).
    pub outcome: WorldOutcome,
    pub end: EndReason,
    /// Why the world died, when it did.
    pub died: Option<String>,
    pub processes: Processes,
    pub run_id: String,
    /// The run's `/dev/shm` files still there after its clean-up (none, normally).
    pub shm_left: Vec<String>,
    pub faults: Vec<FaultRecord>,
    pub unplanned_exits: Vec<UnplannedExit>,
    /// The other hosts that flew some of the agents (`docs/hosts.md`).
    pub hosts: Vec<HostRecord>,
}

/// The process layer as the orchestration sees it: a swarm of real processes.
pub trait ProcessLayer: Sync {
    /// Checks, before anything is created, that a swarm of `agents` processes can run here
    /// (the open-file limit, the private run root).
    fn preflight(&self, agents: usize) -> anyhow::Result<()>;

    /// Flies `plan` as processes, its files in `dir` (which exists); `progress(tick)` about
    /// once per sim second.
    fn fly(
        &self,
        plan: &SwarmPlan,
        dir: &Path,
        progress: &mut dyn FnMut(u64),
    ) -> anyhow::Result<RunResult>;
}

/// For builds and tools without processes (unit tests, the Python bindings): every ipc run
/// is refused with a clear error, in-process runs fly as always.
pub struct InprocOnly;

impl ProcessLayer for InprocOnly {
    fn preflight(&self, _agents: usize) -> anyhow::Result<()> {
        anyhow::bail!("this build has no process layer: use the inproc transport")
    }

    fn fly(&self, _: &SwarmPlan, _: &Path, _: &mut dyn FnMut(u64)) -> anyhow::Result<RunResult> {
        self.preflight(0).map(|_| RunResult::default())
    }
}

/// What [`fly`] leaves beside the summary it wrote.
#[derive(Clone, Debug)]
pub struct Flown {
    pub summary: Summary,
    /// Why the world died, when it did (ipc).
    pub died: Option<String>,
    /// Shared memory the run left behind (ipc; empty normally).
    pub shm_left: Vec<String>,
}

/// Flies `plan` on `transport` into `dir` (which exists and holds the resolved scenario),
/// writes `summary.json` (and `latency.txt` for processes), and returns the summary.
/// `replay` is the command that replays the run; `stop()` ends an in-process run early (an
/// ipc run takes the stop signals itself).
pub fn fly(
    plan: &SwarmPlan,
    transport: Transport,
    dir: &Path,
    replay: String,
    layer: &dyn ProcessLayer,
    progress: &mut (dyn FnMut(u64) + Send),
    stop: &(dyn Fn() -> bool + Sync),
) -> anyhow::Result<Flown> {
    let t0 = Instant::now();
    let r = match transport {
        Transport::Inproc => crate::inproc::run(plan, dir, progress, stop)?,
        Transport::Ipc => layer.fly(plan, dir, progress)?,
    };
    let mut outcome = r.outcome;
    outcome.end = r.end;
    if let Some(l) = &outcome.latency_us {
        rundir::write_replace(&dir.join(rundir::LATENCY_TXT), l.table().as_bytes())
            .context("writing latency.txt")?;
    }
    let s = summary(RunRecord {
        plan,
        transport: transport.as_str(),
        outcome: &outcome,
        wall_time_s: t0.elapsed().as_secs_f64(),
        processes: r.processes,
        faults: r.faults,
        unplanned_exits: r.unplanned_exits,
        hosts: r.hosts,
        run_id: (transport == Transport::Ipc).then_some(r.run_id),
        replay,
    });
    s.write(dir).context("writing summary.json")?;
    Ok(Flown {
        summary: s,
        died: r.died,
        shm_left: r.shm_left,
    })
}
