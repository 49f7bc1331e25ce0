//! Logging to stderr: `-v` raises the level, `-q` lowers it, `RUST_LOG` overrides both.
//! Data (JSON lines, tables) goes to stdout and never mixes with logs.

use std::io::IsTerminal;

use tracing_subscriber::EnvFilter;

/// Install the global subscriber. `verbosity` counts `-v` minus `-q`. The DDS stack's own logs
/// (`rustdds`, `ros2_client`: per-sample warnings about peers, shutdown noise) are off unless
/// `RUST_LOG` asks for them; the ROS 2 publisher reports its own errors and counts.
pub fn init(verbosity: i8) {
    let level = match verbosity {
        i8::MIN..=-2 => "error",
        -1 => "warn",
        0 => "info",
        1 => "debug",
        _ => "trace",
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        EnvFilter::new(format!(
            "{level},tract_core=warn,tract_hir=warn,tract_onnx=warn,tract_linalg=warn,rustdds=off,ros2_client=off"
        ))
    });
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
}
