//! firefleet's command line: parses arguments, resolves them into a plan once, and hands
//! over to the libraries.

pub mod cli;
pub mod out;
pub mod run;
pub mod top;
