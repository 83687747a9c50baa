//! `hil bench-test`.

use std::process::ExitCode;

/// Options of `hil bench-test`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn main(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("hil bench-test is not available in this build yet")
}
