//! `clf-rig recover`.

use std::process::ExitCode;

use crate::cli::RecoverArgs;

pub fn run(_args: RecoverArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`clf-rig recover` needs the device and recording crates, which this build lacks")
}
