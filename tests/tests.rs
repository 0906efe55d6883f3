//! Integration tests: the `firefleet` binary driven as a user drives it.
//!
//! Every test that starts processes runs them under a watchdog (`util::run_with_watchdog`):
//! a stuck run is SIGKILLed by pid, which takes its whole process tree with it
//! (PR_SET_PDEATHSIG), so no test can hang CI or leave processes behind.

mod cli;
mod comm;
mod eval;
mod faults;
mod hostile;
mod hosts;
mod lattice;
mod learn;
mod outputs;
mod python;
mod record;
mod replay;
mod safety;
mod swarm;
mod top;
mod util;
mod wake;
mod worlds;
