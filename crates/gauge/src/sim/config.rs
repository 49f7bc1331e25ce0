//! The simulated gauge's configuration: capacity and resolution, filters, noise, timing, identity.

use std::time::Duration;

use crate::codec::{GaugeSign, Mode};
use crate::units::Unit;

/// Capacity and resolution of the modelled gauge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capacity {
    /// Full scale, N.
    pub capacity_n: f64,
    /// Display resolution in newtons (the step in N; other units use the nearest 1-2-5 step at or
    /// above it).
    pub resolution_n: f64,
}

impl Capacity {
    /// The default 10 N model: 0.001 N resolution (unverified for the DFG55; see physics notes).
    pub const DFG55_10N: Capacity = Capacity {
        capacity_n: 10.0,
        resolution_n: 0.001,
    };

    /// The display step and number of decimals in `unit`.
    pub fn step(&self, unit: Unit) -> (f64, usize) {
        let raw = self.resolution_n / unit.newtons_per_unit();
        if !(raw.is_finite() && raw > 0.0) {
            return (1.0, 0);
        }
        let exp = raw.log10().floor();
        let base = 10f64.powf(exp);
        let mut step = base * 10.0;
        for m in [1.0, 2.0, 5.0, 10.0] {
            if base * m >= raw * (1.0 - 1e-9) {
                step = base * m;
                break;
            }
        }
        // Decimals: enough to show the step exactly (0.0005 → 4).
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let decimals = if step >= 1.0 {
            0
        } else {
            (-(step.log10().floor())) as usize
        };
        (step, decimals.min(9))
    }
}

/// How the simulated gauge acknowledges setting commands (`N`, `Z`, `FLTP0`, ...). The manuals do
/// not say whether a real gauge answers them; the driver copes with any of these.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum AckStyle {
    /// No reply.
    #[default]
    Silent,
    /// An empty line (`\r\n`).
    EmptyLine,
    /// A fixed text line.
    Text(String),
}

/// Serial-line timing the simulator imitates on a pty (which has no baud rate of its own).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WireModel {
    /// Baud rate; 8N1 framing, 10 bits per byte.
    pub baud: u32,
}

impl WireModel {
    /// Time to move `bytes` over the line.
    pub fn time(&self, bytes: usize) -> Duration {
        let bits = u64::try_from(bytes).unwrap_or(u64::MAX).saturating_mul(10);
        Duration::from_nanos(bits.saturating_mul(1_000_000_000) / u64::from(self.baud.max(1)))
    }
}

/// Identity strings for `RN RM RV RS` (formats unverified on real hardware).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SimIdentity {
    /// `RN`.
    pub name: String,
    /// `RM`.
    pub model: String,
    /// `RV`.
    pub firmware: String,
    /// `RS`.
    pub serial: String,
}

impl Default for SimIdentity {
    fn default() -> Self {
        Self {
            name: "DFG55".into(),
            model: "DFG55-10".into(),
            firmware: "1.00".into(),
            serial: "SIM0000001".into(),
        }
    }
}

/// Configuration of the simulated gauge.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Capacity and resolution.
    pub capacity: Capacity,
    /// Unit at power-on.
    pub unit: Unit,
    /// Print the unit after values (false = "Numeric only").
    pub with_unit: bool,
    /// Sign printing (normal, inverted, omitted).
    pub sign: GaugeSign,
    /// Display mode at power-on.
    pub mode: Mode,
    /// `FLTC` exponent at power-on.
    pub filter_displayed: u8,
    /// `FLTP` exponent at power-on.
    pub filter_current: u8,
    /// Internal sampling rate, Hz (about 7 kHz is quoted for Series 5; unverified).
    pub sample_rate_hz: f64,
    /// Noise per internal sample, N (1 σ).
    pub noise_sigma_n: f64,
    /// Offset of the load cell before zeroing, N.
    pub bias_n: f64,
    /// Processing delay before each reply.
    pub reply_latency: Duration,
    /// Imitate a serial line of this speed (None: reply as fast as the stream carries).
    pub wire: Option<WireModel>,
    /// Time replies to better than tokio's 1 ms timer by finishing each wait with a short
    /// blocking sleep and a spin (or, in [`Simulator::serve`], yielding). Needed to imitate
    /// 115 200 baud (about 1 ms per poll); must stay off under paused tokio time, where only tokio
    /// timers advance the clock. With a wire model, [`Simulator::serve_blocking`] also asks the
    /// kernel for a short time slice for its thread (see there).
    pub precise_timing: bool,
    /// Reply to setting commands.
    pub ack: AckStyle,
    /// Identity strings.
    pub identity: SimIdentity,
    /// Probe/load-cell stiffness, N/mm, for [`SimConfig::deflection_mm`]; the rig applies it.
    pub stiffness_n_per_mm: f64,
    /// Noise seed.
    pub seed: u64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            capacity: Capacity::DFG55_10N,
            unit: Unit::Newton,
            with_unit: true,
            sign: GaugeSign::CompressionPositive,
            mode: Mode::Current,
            filter_displayed: 0,
            filter_current: 0,
            sample_rate_hz: 7000.0,
            noise_sigma_n: 0.003,
            bias_n: 0.0,
            reply_latency: Duration::ZERO,
            wire: None,
            precise_timing: false,
            ack: AckStyle::Silent,
            identity: SimIdentity::default(),
            stiffness_n_per_mm: 50.0,
            seed: 0x00DF_6550,
        }
    }
}

impl SimConfig {
    /// Deflection of the probe under `force_n` (compression positive), mm. The virtual rig adds it
    /// to the probe position (physics notes: a small probe/load-cell compliance).
    pub fn deflection_mm(&self, force_n: f64) -> f64 {
        if self.stiffness_n_per_mm > 0.0 {
            force_n / self.stiffness_n_per_mm
        } else {
            0.0
        }
    }
}
