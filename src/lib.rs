//! firefleet's command line: parses arguments and hands over to the libraries.

pub mod cli;
