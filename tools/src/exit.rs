//! Error classification for exit codes.

use std::fmt;
use std::process::ExitCode;

/// Exit code for success.
pub const OK: u8 = 0;
/// Exit code for a run or command that failed (a fault).
pub const FAULT: u8 = 1;
/// Exit code for input that cannot be used.
pub const BAD_INPUT: u8 = 2;

/// Marks an error as the user's input being unusable; `main` then exits with code 2.
#[derive(Debug)]
pub struct BadInput(pub String);

impl fmt::Display for BadInput {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

/// Prints the error with its whole context chain and chooses the exit code.
pub fn report(e: &anyhow::Error) -> ExitCode {
    // Never panics on a closed stderr (a terminal gone with SIGHUP).
    {
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), "error: {e:#}");
    }
    if e.chain().any(|c| c.downcast_ref::<BadInput>().is_some()) {
        ExitCode::from(BAD_INPUT)
    } else {
        ExitCode::from(FAULT)
    }
}
