//! One UAV's flight computer: the decentralized control laws (pure) and the agent process.
//!
//! The control law sees only what one agent observes — its own state, the others' broadcast
//! states, the alive mask and the fire information — never anything global.

pub mod command;
pub mod control;
pub mod process;

pub use command::command;
