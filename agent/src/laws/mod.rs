//! The built-in control laws. Adding one: a file here implementing
//! [`crate::controller::Controller`] with a `pub const INFO: LawInfo`, and one line in [`LAWS`].

pub mod frontier;
pub mod haksar;
pub mod lattice_traffic;
pub mod lattice_view;
pub mod none;
pub mod paper;
pub mod sweep;

use crate::controller::LawInfo;

/// Every built-in law, the default first.
pub const LAWS: &[LawInfo] = &[
    paper::INFO,
    sweep::INFO,
    sweep::VARIANTS[0],
    sweep::VARIANTS[1],
    sweep::VARIANTS[2],
    sweep::VARIANTS[3],
    sweep::VARIANTS[4],
    none::INFO,
    haksar::INFO,
    frontier::INFO,
];

/// The law a run uses when neither `--controller` nor the scenario names one.
pub const DEFAULT_LAW: &str = "paper";
