//! `clf-rig dataset`.

use std::process::ExitCode;

use crate::cli::DatasetArgs;

pub fn run(_args: DatasetArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("`clf-rig dataset` needs the device and recording crates, which this build lacks")
}
