//! The pieces of the `clf-rig` command that are tested without devices: the configuration and
//! the experiment protocol's state machine with its interlocks.

pub mod config;
pub mod protocol;
