//! `clf-rig record`.

use std::process::ExitCode;

use crate::cli::RecordArgs;
use crate::config::Config;
use crate::exit;

pub fn run(args: RecordArgs) -> anyhow::Result<ExitCode> {
    let _config = Config::load(&args.config).map_err(exit::usage)?;
    anyhow::bail!("`clf-rig record` needs the device and recording crates, which this build lacks")
}
