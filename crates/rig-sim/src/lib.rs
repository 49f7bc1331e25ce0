#![doc = include_str!("../README.md")]

pub mod batch;
pub mod devices;
pub mod error;
pub mod geometry;
pub mod params;
pub mod rig;
pub mod rod;
pub mod sensor;
pub mod servo;
pub mod virtual_rig;
pub mod wire_tap;

pub use batch::{BatchOptions, Frame, Phase, run_repetition, run_test};
pub use error::SimError;
pub use geometry::{Placement, Side, TestId};
pub use params::{BatchParams, GaugeParams, RigParams};
pub use rig::{MarkerSample, Rig, Truth};
