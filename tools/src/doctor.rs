//! `hil doctor`.

use std::process::ExitCode;

/// Options of `hil doctor`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn main(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("hil doctor is not available in this build yet")
}
