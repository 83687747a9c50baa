//! `hil compare`.

use std::process::ExitCode;

/// Options of `hil compare`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn main(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("hil compare is not available in this build yet")
}
