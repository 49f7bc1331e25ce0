//! A simulated DFG55 (Mark-10 Series 5) that speaks GCL2 on any byte stream (a pty, a
//! `tokio::io::duplex` pipe).
//!
//! The model, per [`SimConfig`]:
//!
//! ```text
//! x_k      = source(t_k) + bias + σ·N(0,1)         internal samples at `sample_rate_hz`
//! current  = mean of the last 2^FLTP samples − tare  (what `?C` reports)
//! display  = mean of the last 2^FLTC samples − tare  (what `?` reports in CUR mode)
//! printed  = quantise(value in the selected unit, resolution of the capacity in that unit)
//! ```
//!
//! Peaks (`?PT`, `?PC`) follow the current reading at every internal sample. `Z` takes the current
//! reading as the tare and clears the peaks. Internal samples are generated lazily when a command
//! arrives (at most [`MAX_CATCH_UP`] per command), so a source is called about
//! `sample_rate_hz / poll rate` times per poll; peaks between widely spaced polls are only seen
//! at the samples generated.
//!
//! Faults are injected through a [`SimHandle`]: silence, garbage replies, truncated replies, a
//! stuck reading, extra latency.//!
//! # Module map
//! - [`source`]: the true force the simulated gauge measures ([`ForceSource`] and simple ones);
//! - [`config`]: [`SimConfig`] (capacity, filters, noise, timing, identity);
//! - [`model`]: [`SimGauge`], the gauge itself, sans-IO: commands in, reply lines out, time an
//!   argument (the virtual rig's batch mode reads it directly, without the text);
//! - [`serve`]: [`Simulator`] serving a byte stream (async or blocking), fault injection through
//!   [`SimHandle`], the serial-line timing;
//! - [`pty`]: a pseudo-terminal pair to serve it on.

mod config;
mod model;
#[cfg(unix)]
mod pty;
mod serve;
mod source;

pub use config::{AckStyle, Capacity, SimConfig, SimIdentity, WireModel};
pub use model::{SimGauge, SimState};
#[cfg(unix)]
pub use pty::{Pty, PtyGuard};
pub use serve::{Fault, SimHandle, SimStats, Simulator, request_short_slice};
pub use source::{ConstantForce, ForceSource, SettableForce, TriangleForce};

/// Most internal samples generated for one command; older gaps are skipped.
pub const MAX_CATCH_UP: usize = 4096;
