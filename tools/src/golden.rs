//! `hil golden`.

use std::process::ExitCode;

/// Options of `hil golden`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn main(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("hil golden is not available in this build yet")
}
