//! One file per subcommand. Each exposes `run(args) -> anyhow::Result<ExitCode>`; the exit code
//! says how a run ended when it ended without an error (see [`crate::exit`]).

pub mod dataset;
pub mod infer;
pub mod record;
pub mod recover;
pub mod replay;
pub mod sim;
