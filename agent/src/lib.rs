//! One UAV's flight computer: the decentralized control laws, pure (the agent process that
//! flies them over iceoryx2 is `firefleet_ipc::agent`).
//!
//! A law sees only what one agent observes — its own state, the others' broadcast states, the
//! alive mask and the fire information — never anything global ([`controller::Observation`]).

pub mod command;
pub mod controller;
pub mod fixture;
pub mod laws;
pub mod learn;

pub use command::FlightComputer;
pub use controller::{Controller, LawInfo, Observation, law};
