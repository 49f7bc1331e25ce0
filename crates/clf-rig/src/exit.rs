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

/// An error that carries its exit code (configuration problems exit 2, not 1). It shows as
/// the whole chain of the error it wraps, and has no source of its own (so the chain is not
/// printed twice).
#[derive(Debug, thiserror::Error)]
#[error("{}", render(error))]
pub struct WithCode {
    pub code: u8,
    pub error: anyhow::Error,
}

/// The text of an error and its causes, each said once: `a: b: c`, skipping a cause whose
/// text the message already holds (a library error that writes its source into its own
/// message, as `"{path}: {source}"` does, would otherwise print as "X: X").
pub fn render(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if text.is_empty() || out.contains(text.as_str()) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

/// Mark an error as a refused start-up check (exit 4).
pub fn startup(e: impl Into<anyhow::Error>) -> anyhow::Error {
    anyhow::Error::new(WithCode {
        code: STARTUP,
        error: e.into(),
    })
}

/// Mark an error as bad usage (exit 2).
pub fn usage(e: impl Into<anyhow::Error>) -> anyhow::Error {
    anyhow::Error::new(WithCode {
        code: USAGE,
        error: e.into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("configuration x.toml is not valid: {source}")]
    struct Embeds {
        source: std::io::Error,
    }

    #[test]
    fn each_error_is_said_once() {
        let io = std::io::Error::other("TOML parse error at line 3");
        let e = usage(anyhow::Error::new(Embeds { source: io }).context("loading the rig"));
        let text = render(&e);
        assert_eq!(
            text,
            "loading the rig: configuration x.toml is not valid: TOML parse error at line 3"
        );
        assert_eq!(text.matches("TOML parse error").count(), 1);
        assert_eq!(e.downcast_ref::<WithCode>().map(|w| w.code), Some(USAGE));
    }
}
