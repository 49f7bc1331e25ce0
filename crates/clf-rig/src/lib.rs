//! The `clf-rig` command: configuration and one module per subcommand. The experiment protocol's
//! state machine and its interlocks live in the `experiment` crate.
//!
//! `main` only turns [`run`] into an exit code (see [`exit`]). Logs go to stderr through
//! [`logging`]; data (JSON lines, tables, summaries) goes to stdout.

pub mod cli;
pub mod commands;
pub mod config;
pub mod estimate;
pub mod exit;
pub mod live_view;
pub mod logging;
pub mod messages;
pub mod rig;
pub mod ros2;
pub mod signals;
pub mod sim_control;
pub mod writer;

use std::process::ExitCode;

use clap::Parser;

/// Parse the command line, set up logging and run the subcommand.
pub fn run() -> ExitCode {
    let cli = match cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            // --help and --version print to stdout and exit 0; usage errors exit 2.
            let _ = e.print();
            return ExitCode::from(u8::try_from(e.exit_code()).unwrap_or(exit::USAGE));
        }
    };
    logging::init(cli.verbosity());
    let result = match cli.command {
        cli::Command::Record(a) => commands::record::run(a),
        cli::Command::Sim(a) => commands::sim::run(a),
        cli::Command::Recover(a) => commands::recover::run(a),
        cli::Command::Dataset(a) => commands::dataset::run(a),
        cli::Command::Infer(a) => commands::infer::run(a),
        cli::Command::Replay(a) => commands::replay::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            let code = e
                .downcast_ref::<exit::WithCode>()
                .map_or(exit::ERROR, |w| w.code);
            tracing::error!("{}", exit::render(&e));
            exit::code(code)
        }
    }
}
