//! `clf-rig sim`.

use std::process::ExitCode;

use crate::cli::SimArgs;

pub fn run(_args: SimArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`clf-rig sim` needs the device and recording crates, which this build lacks")
}
