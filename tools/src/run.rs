//! `hil run`.

use std::process::ExitCode;

/// Options of `hil run`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn main(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("hil run is not available in this build yet")
}
