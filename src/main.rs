//! `firefleet`: thin entry point; everything lives in the library.

use std::process::ExitCode;

fn main() -> ExitCode {
    firefleet::cli::main()
}
