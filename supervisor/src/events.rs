//! `events.jsonl`: every process and fault event of a run, one JSON object a line, with the
//! wall time since the run started and the last sim time the supervisor knew.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::Instant;

pub struct EventLog {
    out: BufWriter<File>,
    t0: Instant,
}

impl EventLog {
    pub fn create(path: &Path) -> std::io::Result<Self> {
        Ok(EventLog {
            out: BufWriter::new(firefleet_common::rundir::create_new_file(path)?),
            t0: Instant::now(),
        })
    }

    /// Continues an existing log (a resumed run appends to its run directory's log).
    pub fn append(path: &Path) -> std::io::Result<Self> {
        use std::os::unix::fs::OpenOptionsExt;
        let f = std::fs::OpenOptions::new()
            .append(true)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
            .open(path)?;
        Ok(EventLog {
            out: BufWriter::new(f),
            t0: Instant::now(),
        })
    }

    /// Appends one event; `fields` (a JSON object) is merged into the line. Events are rare,
    /// so each line is flushed at once: a killed supervisor loses nothing already logged.
    pub fn log(&mut self, sim_s: f64, event: &str, fields: serde_json::Value) {
        let mut line = serde_json::json!({
            "wall_s": (self.t0.elapsed().as_secs_f64() * 1e6).round() / 1e6,
            "sim_s": sim_s,
            "event": event,
        });
        if let (Some(obj), serde_json::Value::Object(extra)) = (line.as_object_mut(), fields) {
            obj.extend(extra);
        }
        let _ = writeln!(self.out, "{line}");
        let _ = self.out.flush();
    }
}
