//! `hil bench`.

use std::process::ExitCode;

/// Options of `hil bench`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn main(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("hil bench is not available in this build yet")
}
