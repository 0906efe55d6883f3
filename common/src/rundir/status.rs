//! `status.json`: a running ipc run's live state, rewritten (atomically) by its supervisor a
//! few times a second, for `firefleet top`. Reading it costs the run nothing.

use serde::{Deserialize, Serialize};

use super::EndReason;

/// One agent as `firefleet top` shows it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AgentRow {
    pub id: usize,
    pub pid: Option<i32>,
    /// `running`, `failsafe` (its vehicle flown by the failsafe), `hung` (stopped), `down`,
    /// `starting`, `restarting`.
    pub state: String,
    pub incarnation: u32,
    pub restarts: u32,
    /// Its last command's round trip (broadcast → command in), µs.
    pub latency_us: u32,
    pub deadline_misses: u64,
    /// Suppressant left, cells (finite tanks only).
    #[serde(default)]
    pub tank_cells: Option<f64>,
    /// At a base, filling its tank.
    #[serde(default)]
    pub refilling: bool,
}

/// The whole status file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunStatus {
    pub run_id: String,
    pub supervisor_pid: u32,
    pub preset: Option<String>,
    pub task: String,
    pub seed: u64,
    /// `starting`, `running`, `restoring` (a world restored from its checkpoint), `ending`,
    /// `finished`.
    pub state: String,
    pub end_reason: Option<EndReason>,
    pub tick: u64,
    pub sim_time_s: f64,
    pub duration_s: f64,
    /// Wall seconds since the run started, and when this was written (ms since the epoch).
    pub wall_s: f64,
    pub written_unix_ms: u64,
    pub burning_cells: usize,
    pub affected_cells: usize,
    pub agents: Vec<AgentRow>,
    /// The last few process and fault events, newest last, one line each.
    pub recent: Vec<String>,
}

impl RunStatus {
    pub fn write(&self, dir: &std::path::Path) -> std::io::Result<()> {
        let text = serde_json::to_string(self).map_err(std::io::Error::other)?;
        super::create::write_replace(&dir.join(super::STATUS_JSON), text.as_bytes())
    }

    pub fn read(dir: &std::path::Path) -> std::io::Result<Self> {
        let p = dir.join(super::STATUS_JSON);
        let text = crate::bounded::read_to_string(&p, 16 << 20)
            .map_err(|e| std::io::Error::new(e.kind(), format!("{}: {e}", p.display())))?;
        serde_json::from_str(&text).map_err(|e| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("{}: {e}", p.display()),
            )
        })
    }
}
