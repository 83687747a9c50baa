//! `hil map`.

use std::process::ExitCode;

/// Options of `hil map`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn main(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("hil map is not available in this build yet")
}
