//! The command line's standard output, which may be a pipe that closes early
//! (`firefleet presets | head -1`): a closed stdout is the end of the output, never a panic.
//! The first failed write marks stdout closed; later writes are dropped, and a run goes on to
//! write every file of its run directory.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};

static CLOSED: AtomicBool = AtomicBool::new(false);

/// Writes one line to stdout unless it was found closed.
pub fn line(args: std::fmt::Arguments) {
    if CLOSED.load(Ordering::Relaxed) {
        return;
    }
    let mut o = std::io::stdout().lock();
    if writeln!(o, "{args}").and_then(|_| o.flush()).is_err() {
        CLOSED.store(true, Ordering::Relaxed);
    }
}

/// Whether a write to stdout has failed (the reader went away).
pub fn closed() -> bool {
    CLOSED.load(Ordering::Relaxed)
}

/// `println!` that treats a closed stdout as the end of the output.
#[macro_export]
macro_rules! out {
    ($($t:tt)*) => { $crate::out::line(format_args!($($t)*)) };
}
