//! One UAV's flight computer: the decentralized control laws (pure) and the agent process.
//!
//! A law sees only what one agent observes — its own state, the others' broadcast states, the
//! alive mask and the fire information — never anything global ([`controller::Observation`]).

pub mod command;
pub mod controller;
pub mod fixture;
pub mod laws;
pub mod process;

pub use command::FlightComputer;
pub use controller::{Controller, LawInfo, Observation, law};
