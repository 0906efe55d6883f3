//! Deliberately misbehaving agents, for the tests of the world's and supervisor's defences
//! (dora's `tests/fault_tolerance/` is the model: crash, hang, ignore SIGTERM, …).

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Fixture {
    /// Sends NaN commands.
    Nan,
    /// Answers for a tick far in the future.
    WrongTick,
    /// Connects, then never answers.
    Silent,
    /// Exits with status 3 before connecting.
    CrashAtStart,
    /// Connects, then hangs (sleeps) forever.
    HangAfterInit,
    /// Ignores SIGTERM (needs SIGKILL).
    IgnoreTerm,
    /// Sends 50 commands per tick.
    Flood,
    /// Also sends, every tick, a hello and a command in agent 0's name (with a made-up token
    /// and the largest incarnation): an impersonation attempt the world must refuse.
    ForgeOthers,
    /// Tries to publish a stop and a resume to the world on the supervisor's service.
    ForgeStop,
}
