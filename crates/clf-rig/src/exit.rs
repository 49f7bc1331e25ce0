//! Exit codes of the `clf-rig` command.
//!
//! | code | meaning |
//! |---|---|
//! | 0 | success |
//! | 1 | an error (device, file, I/O): the message is on stderr |
//! | 2 | bad usage or a configuration refused (clap's usage errors are 2 as well) |
//! | 3 | a recording ended early on an interlock (the file is valid and names the cause) |
//! | 4 | `record` refused to start: a start-up check found the rig loaded or the servo moving (the message names the reading) |
//! | 130 | stopped by the operator (Ctrl-C or SIGTERM); files are closed and valid |

use std::process::ExitCode;

pub const OK: u8 = 0;
pub const ERROR: u8 = 1;
pub const USAGE: u8 = 2;
pub const INTERLOCK: u8 = 3;
pub const STARTUP: u8 = 4;
pub const OPERATOR: u8 = 130;

pub fn code(c: u8) -> ExitCode {
    ExitCode::from(c)
}

/// An error that carries its exit code (configuration problems exit 2, not 1).
#[derive(Debug, thiserror::Error)]
#[error("{source:#}")]
pub struct WithCode {
    pub code: u8,
    #[source]
    pub source: anyhow::Error,
}

/// Mark an error as a refused start-up check (exit 4).
pub fn startup(e: impl Into<anyhow::Error>) -> anyhow::Error {
    anyhow::Error::new(WithCode {
        code: STARTUP,
        source: e.into(),
    })
}

/// Mark an error as bad usage (exit 2).
pub fn usage(e: impl Into<anyhow::Error>) -> anyhow::Error {
    anyhow::Error::new(WithCode {
        code: USAGE,
        source: e.into(),
    })
}
