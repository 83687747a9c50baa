//! `hil study`.

use std::process::ExitCode;

/// Options of `hil study`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn main(_args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("hil study is not available in this build yet")
}
