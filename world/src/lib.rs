//! The world: fire dynamics, vehicle dynamics, integration and time.
//!
//! Everything here is a pure core (no clock, no IPC), stepped by the in-process run and by
//! the world process (`firefleet_ipc::world`) alike.

pub mod checkpoint;
pub mod cost;
pub mod driver;
pub mod faults;
pub mod fire;
pub mod fit;
pub mod geometry;
pub mod latency;
pub mod lockstep;
pub mod radio;
pub mod record;
pub mod sim;
pub mod snapshot;
pub mod vehicle;
