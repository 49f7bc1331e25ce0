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
//! stuck reading, extra latency.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

use crate::clock::Clock;
use crate::codec::{
    Command, GaugeErrorCode, GaugeSign, IdentityField, LineDecoder, MAX_FILTER, Mode, PrintFormat,
    ReadingKind, format_reading, list_unit_token,
};
use crate::error::FrameError;
use crate::units::{Decimal, Unit, quantise};

/// Most internal samples generated for one command; older gaps are skipped.
pub const MAX_CATCH_UP: usize = 4096;

/// True force along the gauge axis, as the virtual rig sees it.
pub trait ForceSource: Send + 'static {
    /// True force along the gauge axis at host time `t_ns`, N, compression positive.
    fn force_n(&mut self, t_ns: u64) -> f64;
}

impl<F: FnMut(u64) -> f64 + Send + 'static> ForceSource for F {
    fn force_n(&mut self, t_ns: u64) -> f64 {
        self(t_ns)
    }
}

/// A constant force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConstantForce(pub f64);

impl ForceSource for ConstantForce {
    fn force_n(&mut self, _t_ns: u64) -> f64 {
        self.0
    }
}

/// A triangle wave from 0 up to `peak_n` and back over `period_s`, starting at `t0_ns`; useful
/// for checking a setup by eye (sign, unit, rate). Before `t0_ns` it is 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangleForce {
    /// Peak force, N (negative for tension).
    pub peak_n: f64,
    /// Full period (up and down), s.
    pub period_s: f64,
    /// Start time, ns since the epoch.
    pub t0_ns: u64,
}

impl ForceSource for TriangleForce {
    fn force_n(&mut self, t_ns: u64) -> f64 {
        if self.period_s <= 0.0 || t_ns < self.t0_ns {
            return 0.0;
        }
        // Precision loss is irrelevant for a test waveform.
        #[allow(clippy::cast_precision_loss)]
        let t = (t_ns - self.t0_ns) as f64 * 1e-9;
        let phase = (t / self.period_s).fract();
        let up = if phase < 0.5 { phase } else { 1.0 - phase };
        self.peak_n * 2.0 * up
    }
}

/// A force that another task sets (tests, a rig that pushes values rather than being asked).
#[derive(Debug, Clone)]
pub struct SettableForce {
    bits: Arc<AtomicU64>,
}

impl SettableForce {
    /// A settable source starting at `initial_n`.
    pub fn new(initial_n: f64) -> Self {
        Self {
            bits: Arc::new(AtomicU64::new(initial_n.to_bits())),
        }
    }

    /// Set the force, N, compression positive.
    pub fn set(&self, force_n: f64) {
        self.bits.store(force_n.to_bits(), Ordering::Relaxed);
    }

    /// The force now.
    pub fn get(&self) -> f64 {
        f64::from_bits(self.bits.load(Ordering::Relaxed))
    }
}

impl ForceSource for SettableForce {
    fn force_n(&mut self, _t_ns: u64) -> f64 {
        self.get()
    }
}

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

/// The state of the simulated gauge, for tests and the rig.
#[derive(Debug, Clone, PartialEq)]
pub struct SimState {
    /// Selected unit.
    pub unit: Unit,
    /// Display mode.
    pub mode: Mode,
    /// `FLTC` exponent.
    pub filter_displayed: u8,
    /// `FLTP` exponent.
    pub filter_current: u8,
    /// Tare, N.
    pub tare_n: f64,
    /// Peak compression since the last clear, N (compression positive).
    pub peak_compression_n: f64,
    /// Peak tension since the last clear, N (negative).
    pub peak_tension_n: f64,
    /// Current reading (filtered, tared, not quantised), N.
    pub current_n: f64,
    /// `SAVE` count.
    pub saves: u32,
}

/// The gauge model: commands in, reply lines out. No I/O; time is an argument.
pub struct SimGauge<S> {
    config: SimConfig,
    source: S,
    rng: ChaCha8Rng,
    samples: VecDeque<f64>,
    since_resum: u32,
    sum_current: f64,
    sum_displayed: f64,
    next_sample_ns: Option<u64>,
    state: SimState,
    set_high: Option<Decimal>,
    set_low: Option<Decimal>,
    bits: [bool; 4],
    auto_off: u8,
}

impl<S: ForceSource> SimGauge<S> {
    /// A gauge at power-on.
    pub fn new(config: SimConfig, source: S) -> Self {
        let state = SimState {
            unit: config.unit,
            mode: config.mode,
            filter_displayed: config.filter_displayed.min(MAX_FILTER),
            filter_current: config.filter_current.min(MAX_FILTER),
            tare_n: 0.0,
            peak_compression_n: 0.0,
            peak_tension_n: 0.0,
            current_n: 0.0,
            saves: 0,
        };
        Self {
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            config,
            source,
            samples: VecDeque::with_capacity(1 << MAX_FILTER),
            since_resum: 0,
            sum_current: 0.0,
            sum_displayed: 0.0,
            next_sample_ns: None,
            state,
            set_high: None,
            set_low: None,
            bits: [false; 4],
            auto_off: 0,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The state now.
    pub fn state(&self) -> &SimState {
        &self.state
    }

    /// The force source.
    pub fn source_mut(&mut self) -> &mut S {
        &mut self.source
    }

    fn sample_period_ns(&self) -> u64 {
        let hz = if self.config.sample_rate_hz > 0.0 {
            self.config.sample_rate_hz
        } else {
            7000.0
        };
        // A positive, finite period well inside u64.
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let ns = (1e9 / hz).round().max(1.0) as u64;
        ns
    }

    fn window(n: u8) -> usize {
        1usize << n.min(MAX_FILTER)
    }

    fn resum(&mut self) {
        let len = self.samples.len();
        let sum_last = |n: usize| -> f64 { self.samples.iter().skip(len.saturating_sub(n)).sum() };
        self.sum_current = sum_last(Self::window(self.state.filter_current));
        self.sum_displayed = sum_last(Self::window(self.state.filter_displayed));
        self.since_resum = 0;
    }

    fn push_sample(&mut self, x: f64) {
        let cap = Self::window(MAX_FILTER);
        let len = self.samples.len();
        for (sum, n) in [
            (
                &mut self.sum_current,
                Self::window(self.state.filter_current),
            ),
            (
                &mut self.sum_displayed,
                Self::window(self.state.filter_displayed),
            ),
        ] {
            *sum += x;
            if len >= n
                && let Some(old) = self.samples.get(len - n)
            {
                *sum -= old;
            }
        }
        if len >= cap {
            self.samples.pop_front();
        }
        self.samples.push_back(x);
        self.since_resum += 1;
        if self.since_resum >= 1 << 16 {
            self.resum();
        }
        let current = self.mean(self.state.filter_current, self.sum_current) - self.state.tare_n;
        self.state.current_n = current;
        self.state.peak_compression_n = self.state.peak_compression_n.max(current);
        self.state.peak_tension_n = self.state.peak_tension_n.min(current);
    }

    fn mean(&self, n: u8, sum: f64) -> f64 {
        let count = self.samples.len().min(Self::window(n)).max(1);
        // count <= 1024: exact in f64.
        #[allow(clippy::cast_precision_loss)]
        let c = count as f64;
        sum / c
    }

    /// Generate internal samples up to `t_ns`.
    pub fn advance(&mut self, t_ns: u64) {
        let dt = self.sample_period_ns();
        let mut next = self.next_sample_ns.unwrap_or(t_ns);
        if next > t_ns {
            return;
        }
        let pending = (t_ns - next) / dt + 1;
        if pending > MAX_CATCH_UP as u64 {
            next = t_ns.saturating_sub((MAX_CATCH_UP as u64 - 1) * dt);
        }
        while next <= t_ns {
            let noise: f64 = StandardNormal.sample(&mut self.rng);
            let x =
                self.source.force_n(next) + self.config.bias_n + self.config.noise_sigma_n * noise;
            self.push_sample(x);
            next += dt;
        }
        self.next_sample_ns = Some(next);
    }

    fn displayed_n(&self) -> f64 {
        match self.state.mode {
            Mode::Current => {
                self.mean(self.state.filter_displayed, self.sum_displayed) - self.state.tare_n
            }
            Mode::PeakTension => self.state.peak_tension_n,
            Mode::PeakCompression => self.state.peak_compression_n,
        }
    }

    /// The current reading at `t_ns` as the driver would report it with the default polarity:
    /// filtered, tared, quantised in the selected unit, back in newtons (compression positive).
    /// For batch runs that need the gauge's force label without formatting and parsing text.
    pub fn current_reading_n(&mut self, t_ns: u64) -> f64 {
        self.advance(t_ns);
        let unit = self.state.unit;
        let (step, _) = self.config.capacity.step(unit);
        quantise(self.state.current_n / unit.newtons_per_unit(), step) * unit.newtons_per_unit()
    }

    /// Format a compression-positive value in newtons as the gauge prints it now.
    pub fn print(&self, compression_n: f64) -> String {
        let unit = self.state.unit;
        let (step, decimals) = self.config.capacity.step(unit);
        let value = quantise(compression_n / unit.newtons_per_unit(), step);
        format_reading(
            value,
            unit,
            decimals,
            PrintFormat {
                with_unit: self.config.with_unit,
                sign: self.config.sign,
            },
        )
    }

    fn ack(&self) -> Option<String> {
        match &self.config.ack {
            AckStyle::Silent => None,
            AckStyle::EmptyLine => Some(String::new()),
            AckStyle::Text(t) => Some(t.clone()),
        }
    }

    fn list(&self) -> String {
        let s = &self.state;
        format!(
            "V{};{};{};FLTC{};FLTP{};AOUT00;AOFF{};FULL;MIT;POL;B0",
            self.config.identity.firmware,
            list_unit_token(s.unit),
            s.mode.token(),
            s.filter_displayed,
            s.filter_current,
            self.auto_off
        )
    }

    /// Handle one command line received at `t_ns`; the reply line without terminator, if any.
    pub fn handle_line(&mut self, line: &str, t_ns: u64) -> Option<String> {
        self.advance(t_ns);
        let command = match Command::parse(line) {
            Ok(c) => c,
            Err(e) => return Some(GaugeErrorCode::from(&e).reply()),
        };
        let na = || Some(GaugeErrorCode::NotApplicable.reply());
        match command {
            Command::Read(kind) => match kind {
                ReadingKind::Current => Some(self.print(self.state.current_n)),
                ReadingKind::Displayed => Some(self.print(self.displayed_n())),
                ReadingKind::PeakTension => Some(self.print(self.state.peak_tension_n)),
                ReadingKind::PeakCompression => Some(self.print(self.state.peak_compression_n)),
                // External-trigger and average modes are not simulated.
                ReadingKind::ExternalTrigger | ReadingKind::Average => na(),
            },
            Command::SetUnit(u) => {
                self.state.unit = u;
                self.ack()
            }
            Command::SetMode(m) => {
                self.state.mode = m;
                self.ack()
            }
            Command::ClearPeaks => {
                self.clear_peaks();
                self.ack()
            }
            Command::Zero => {
                let raw = self.state.current_n + self.state.tare_n;
                self.state.tare_n = raw;
                self.state.current_n = 0.0;
                self.clear_peaks();
                self.ack()
            }
            Command::FilterDisplayed(n) => {
                self.state.filter_displayed = n;
                self.resum();
                self.ack()
            }
            Command::FilterCurrent(n) => {
                self.state.filter_current = n;
                self.resum();
                self.state.current_n = self.mean(n, self.sum_current) - self.state.tare_n;
                self.ack()
            }
            Command::Identity(field) => Some(match field {
                IdentityField::Name => self.config.identity.name.clone(),
                IdentityField::Model => self.config.identity.model.clone(),
                IdentityField::Firmware => self.config.identity.firmware.clone(),
                IdentityField::Serial => self.config.identity.serial.clone(),
            }),
            Command::List => Some(self.list()),
            Command::Save => {
                self.state.saves += 1;
                self.ack()
            }
            // Memory and statistics are not simulated.
            Command::Memory | Command::Statistics => na(),
            Command::ClearMemory => self.ack(),
            Command::SetPointHigh(d) => {
                self.set_high = Some(d);
                self.ack()
            }
            Command::SetPointLow(d) => {
                self.set_low = Some(d);
                self.ack()
            }
            Command::SetPointHighOff => {
                self.set_high = None;
                self.ack()
            }
            Command::SetPointLowOff => {
                self.set_low = None;
                self.ack()
            }
            Command::ExternalTrigger(_) => self.ack(),
            Command::SetBit(n) | Command::ClearBit(n) => {
                let on = matches!(command, Command::SetBit(_));
                if let Some(b) = self.bits.get_mut(usize::from(n)) {
                    *b = on;
                }
                self.ack()
            }
            Command::ReadBit(n) => {
                Some(if self.bits.get(usize::from(n)).copied().unwrap_or(false) {
                    "1".into()
                } else {
                    "0".into()
                })
            }
            Command::AutoOff(n) => {
                self.auto_off = n;
                self.ack()
            }
        }
    }

    fn clear_peaks(&mut self) {
        self.state.peak_compression_n = self.state.current_n;
        self.state.peak_tension_n = self.state.current_n;
    }
}

/// A fault to inject.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Fault {
    /// Normal operation.
    #[default]
    None,
    /// Commands are read and ignored: no replies (a hung gauge, a cable pulled on the RX side).
    Silent,
    /// Every reply is replaced by a line of random bytes.
    Garbage,
    /// Every reply loses its second half and its terminator.
    Truncate,
    /// Reading replies repeat the last reading given before the fault.
    Stuck,
}

/// Counters of the simulator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SimStats {
    /// Command lines received.
    pub commands: u64,
    /// Reply lines written.
    pub replies: u64,
    /// Commands not answered because of a fault.
    pub suppressed: u64,
    /// Received lines that were not valid text.
    pub bad_lines: u64,
}

#[derive(Debug, Default)]
struct Shared {
    fault: Fault,
    extra_latency: Duration,
    stats: SimStats,
    state: Option<SimState>,
    inject: Vec<Vec<u8>>,
    shutdown: bool,
}

/// Control of a running simulator: fault injection, counters, state.
#[derive(Debug, Clone, Default)]
pub struct SimHandle {
    shared: Arc<Mutex<Shared>>,
}

impl SimHandle {
    fn lock(&self) -> MutexGuard<'_, Shared> {
        self.shared.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Set the fault (`Fault::None` to heal).
    pub fn set_fault(&self, fault: Fault) {
        self.lock().fault = fault;
    }

    /// The fault now.
    pub fn fault(&self) -> Fault {
        self.lock().fault
    }

    /// Add latency on top of the configured reply latency.
    pub fn set_extra_latency(&self, latency: Duration) {
        self.lock().extra_latency = latency;
    }

    /// Write these bytes, unsolicited, before the next reply (a stray line, a burst of noise).
    pub fn inject(&self, bytes: &[u8]) {
        self.lock().inject.push(bytes.to_vec());
    }

    /// Ask [`Simulator::serve_blocking`] to return (within its port's read timeout).
    pub fn shutdown(&self) {
        self.lock().shutdown = true;
    }

    /// Counters.
    pub fn stats(&self) -> SimStats {
        self.lock().stats
    }

    /// The gauge state after the last command.
    pub fn state(&self) -> Option<SimState> {
        self.lock().state.clone()
    }
}

/// The simulated gauge serving one byte stream.
pub struct Simulator<S> {
    gauge: SimGauge<S>,
    handle: SimHandle,
    clock: Arc<dyn Clock>,
}

impl<S: ForceSource> Simulator<S> {
    /// A simulator for `source` with `config`, stamping time with `clock`.
    pub fn new(config: SimConfig, source: S, clock: Arc<dyn Clock>) -> Self {
        Self {
            gauge: SimGauge::new(config, source),
            handle: SimHandle::default(),
            clock,
        }
    }

    /// The control handle.
    pub fn handle(&self) -> SimHandle {
        self.handle.clone()
    }

    /// Handle one received line: the bytes to send back (if any), the time from the command's
    /// arrival until they may start to leave, and their own time on the line.
    fn respond(
        &mut self,
        line: Result<String, FrameError>,
        last: &mut Option<String>,
    ) -> Option<Planned> {
        let line = match line {
            Ok(l) => l,
            Err(_) => {
                self.handle.lock().stats.bad_lines += 1;
                // The gauge answers unreadable input as an illegal command.
                "\u{1}".to_owned()
            }
        };
        if line.trim().is_empty() {
            // A bare terminator (or the LF of a CRLF after a lone CR) is not a command.
            return None;
        }
        let t_ns = self.clock.now_ns();
        let (fault, extra, injected) = {
            let mut s = self.handle.lock();
            s.stats.commands += 1;
            (s.fault, s.extra_latency, std::mem::take(&mut s.inject))
        };
        let is_reading = matches!(Command::parse(&line), Ok(Command::Read(_)));
        let reply = self.gauge.handle_line(&line, t_ns);
        self.handle.lock().state = Some(self.gauge.state().clone());
        let mut reply = reply?;
        if is_reading && !reply.starts_with('*') {
            if fault == Fault::Stuck {
                if let Some(l) = last.as_ref() {
                    reply = l.clone();
                }
            } else {
                *last = Some(reply.clone());
            }
        }
        let mut bytes = Vec::with_capacity(reply.len() + 2);
        for b in injected {
            bytes.extend_from_slice(&b);
        }
        match fault {
            Fault::Silent => {
                self.handle.lock().stats.suppressed += 1;
                return None;
            }
            Fault::Garbage => bytes.extend_from_slice(&garbage_line(&mut self.gauge.rng)),
            Fault::Truncate => {
                let keep = reply.len() / 2;
                bytes.extend_from_slice(reply.as_bytes().get(..keep).unwrap_or_default());
            }
            Fault::None | Fault::Stuck => {
                bytes.extend_from_slice(reply.as_bytes());
                bytes.extend_from_slice(b"\r\n");
            }
        }
        let latency = self.gauge.config.reply_latency + extra;
        Some(match self.gauge.config.wire {
            // The command needed its own wire time to arrive; the reply needs its own to leave.
            Some(wire) => Planned::on_wire(bytes, wire.time(line.len() + 1) + latency, wire),
            None => Planned {
                delay: latency,
                on_wire: Duration::ZERO,
                last_byte: Duration::ZERO,
                held: 0,
                bytes,
            },
        })
    }

    /// Serve `port` until it closes or fails. Returns the counters.
    pub async fn serve<P>(mut self, mut port: P) -> std::io::Result<SimStats>
    where
        P: AsyncRead + AsyncWrite + Unpin,
    {
        let mut decoder = LineDecoder::new(256);
        let mut buf = [0u8; 512];
        let mut last_reading: Option<String> = None;
        let mut tx_free_at = tokio::time::Instant::now();
        loop {
            let n = match port.read(&mut buf).await {
                Ok(0) => break,
                Ok(n) => n,
                // A pty whose other side closed reports EIO.
                Err(e) if e.raw_os_error() == Some(5) => break,
                Err(e) => return Err(e),
            };
            let arrived = tokio::time::Instant::now();
            decoder.feed(buf.get(..n).unwrap_or_default());
            while let Some(line) = decoder.next_line() {
                let Some(plan) = self.respond(line, &mut last_reading) else {
                    continue;
                };
                // After any reply still on the line.
                let ready = (arrived + plan.delay).max(tx_free_at) + plan.on_wire;
                tx_free_at = ready;
                // In one piece: a second timed wait on the runtime costs more than it saves.
                wait_until(ready, self.gauge.config.precise_timing).await;
                port.write_all(&plan.bytes).await?;
                port.flush().await?;
                self.handle.lock().stats.replies += 1;
            }
        }
        Ok(self.handle.stats())
    }

    /// Serve a blocking port (e.g. the master of a [`Pty`] from [`Pty::into_blocking`]) on the
    /// calling thread until it closes, fails, or [`SimHandle::shutdown`] is called. Replies are
    /// timed with the thread's own sleep and a short spin, without an async runtime's wake-ups,
    /// which keeps an imitated 115 200 baud line accurate on a busy machine.
    ///
    /// With [`SimConfig::precise_timing`] and a wire model, the calling thread (which should be
    /// one dedicated to the simulator) asks for a 0.1 ms scheduler time slice, keeping its policy
    /// and nice value: on Linux 6.12 and later a thread that wakes up with a due reply then
    /// preempts a CPU-bound neighbour at once instead of waiting for the end of its slice (the
    /// main cause of late replies on a loaded machine). Other kernels ignore the hint.
    pub fn serve_blocking<P>(mut self, mut port: P) -> std::io::Result<SimStats>
    where
        P: std::io::Read + std::io::Write,
    {
        use std::io::ErrorKind;
        let mut decoder = LineDecoder::new(256);
        let mut buf = [0u8; 512];
        let mut last_reading: Option<String> = None;
        let mut tx_free_at = std::time::Instant::now();
        if self.gauge.config.precise_timing && self.gauge.config.wire.is_some() {
            // This thread is the gauge: let it preempt a CPU-bound neighbour when a reply is due.
            let _ = request_short_slice();
        }
        while !self.handle.lock().shutdown {
            let n = match port.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => n,
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                    ) =>
                {
                    continue;
                }
                Err(e) if e.raw_os_error() == Some(5) => break,
                Err(e) => return Err(e),
            };
            let arrived = std::time::Instant::now();
            decoder.feed(buf.get(..n).unwrap_or_default());
            while let Some(line) = decoder.next_line() {
                let Some(plan) = self.respond(line, &mut last_reading) else {
                    continue;
                };
                let ready = (arrived + plan.delay).max(tx_free_at) + plan.on_wire;
                tx_free_at = ready;
                let (head, last) = plan.split();
                sleep_until_precise(ready - plan.last_byte);
                port.write_all(head)?;
                port.flush()?;
                if !last.is_empty() {
                    sleep_until_precise(ready);
                    port.write_all(last)?;
                    port.flush()?;
                }
                self.handle.lock().stats.replies += 1;
            }
        }
        Ok(self.handle.stats())
    }
}

struct Planned {
    bytes: Vec<u8>,
    delay: Duration,
    on_wire: Duration,
    /// Wire time of the reply's line terminator (CR LF or CR). A line delivers a reply byte by
    /// byte, so everything before the terminator is on the receiving side that long before the
    /// reply is complete; the terminator itself (which completes the line for a reader that
    /// accepts CR alone as well as CR LF) is released when its last byte would have arrived, so a
    /// line is never complete earlier than on the wire. Zero without a wire model or without a
    /// terminator: the reply is written at once.
    last_byte: Duration,
    /// Bytes at the end of `bytes` (the terminator) released `last_byte` after the rest; 0 when
    /// the reply is written at once.
    held: usize,
}

/// Length of the line terminator at the end of `bytes`: 2 for CR LF, 1 for a lone CR or LF.
fn terminator_len(bytes: &[u8]) -> usize {
    match bytes {
        [.., b'\r', b'\n'] => 2,
        [.., b'\r' | b'\n'] => 1,
        _ => 0,
    }
}

impl Planned {
    /// A reply sent over `wire` after `delay`: the whole reply takes its wire time, and its line
    /// terminator is held back for the terminator's own wire time.
    fn on_wire(bytes: Vec<u8>, delay: Duration, wire: WireModel) -> Self {
        let held = terminator_len(&bytes);
        Self {
            delay,
            on_wire: wire.time(bytes.len()),
            last_byte: wire.time(held),
            held,
            bytes,
        }
    }

    /// The reply split where the line model delivers it: the text at `ready - last_byte`, the
    /// terminator at `ready`.
    fn split(&self) -> (&[u8], &[u8]) {
        self.bytes
            .split_at(self.bytes.len().saturating_sub(self.held))
    }
}

/// Sleep until `end`, then spin the last 150 µs (a thread's wake-up is late by tens of µs).
fn sleep_until_precise(end: std::time::Instant) {
    let spin = Duration::from_micros(150);
    let rest = end.saturating_duration_since(std::time::Instant::now());
    if rest > spin {
        std::thread::sleep(rest - spin);
    }
    while std::time::Instant::now() < end {
        std::hint::spin_loop();
    }
}

/// A pseudo-terminal pair for serving the simulator where a serial device path is expected.
///
/// The simulator serves the master side; a driver (or any serial program) opens `path`. The
/// slave side is kept open (by the [`PtyGuard`]) so that a client closing and reopening the path
/// does not end the session.
#[cfg(unix)]
pub struct Pty {
    master: serialport::TTYPort,
    /// The slave device path (`/dev/pts/N`).
    pub path: String,
    slave: serialport::TTYPort,
}

#[cfg(unix)]
impl Pty {
    /// Open a pty pair.
    pub fn open() -> std::io::Result<Pty> {
        use serialport::SerialPort;
        // The slave from `pair` holds no flock and no TIOCEXCL, so a client can open the path
        // (exclusively, as serialport does by default) while this process keeps it open.
        // `set_exclusive(false)` would take a shared flock and lock such clients out.
        let (master, slave) = serialport::TTYPort::pair().map_err(std::io::Error::from)?;
        let path = slave
            .name()
            .ok_or_else(|| std::io::Error::other("pty slave has no path"))?;
        Ok(Pty {
            master,
            path,
            slave,
        })
    }

    /// The master as an async stream for [`Simulator::serve`] (needs a tokio runtime), the
    /// path, and the guard that keeps the slave open.
    pub fn into_parts(self) -> std::io::Result<(tokio_serial::SerialStream, String, PtyGuard)> {
        let master =
            tokio_serial::SerialStream::try_from(self.master).map_err(std::io::Error::from)?;
        Ok((master, self.path, PtyGuard { _slave: self.slave }))
    }

    /// The master as a blocking port for [`Simulator::serve_blocking`], the path, and the guard.
    pub fn into_blocking(self) -> (serialport::TTYPort, String, PtyGuard) {
        (self.master, self.path, PtyGuard { _slave: self.slave })
    }
}

/// Keeps the slave side of a [`Pty`] open.
#[cfg(unix)]
pub struct PtyGuard {
    _slave: serialport::TTYPort,
}

/// Wait until `deadline`; with `precise`, to better than the timer wheel's 1 ms: tokio's timer for
/// the bulk, a blocking sleep on the blocking pool for most of the rest, and the last stretch
/// yielding on the task itself, so that the wake-up of the task after the sleep is not added to
/// the reply's delay.
async fn wait_until(deadline: tokio::time::Instant, precise: bool) {
    let now = tokio::time::Instant::now();
    if deadline <= now {
        return;
    }
    if !precise {
        tokio::time::sleep_until(deadline).await;
        return;
    }
    let coarse = Duration::from_millis(2);
    if deadline - now > coarse {
        tokio::time::sleep_until(deadline - coarse).await;
    }
    let rest = deadline.saturating_duration_since(tokio::time::Instant::now());
    // The same clock as tokio's when time is not paused; under paused time (a misuse) this ends
    // in real time rather than never.
    let end = std::time::Instant::now() + rest;
    if rest > TASK_SPIN {
        // A thread's sleep is precise to tens of µs, tokio's timer to 1 ms. If the pool is gone,
        // the yielding below only takes longer.
        let sleep = rest - TASK_SPIN;
        let _ = tokio::task::spawn_blocking(move || std::thread::sleep(sleep)).await;
    }
    // Other tasks (the driver's, on a shared runtime) run between the checks.
    while std::time::Instant::now() < end {
        tokio::task::yield_now().await;
    }
}

/// How long before a reply is due [`wait_until`] stops sleeping on the blocking pool and yields
/// on the task: a thread's oversleep (timer slack, wake-up) plus the wake-up of the task after it.
const TASK_SPIN: Duration = Duration::from_micros(200);

/// Ask the scheduler for a short time slice (0.1 ms) for the calling thread, keeping its policy
/// and nice value, so that it preempts a CPU-bound thread promptly when it wakes up rather than at
/// the end of that thread's slice. A latency hint for a thread that imitates a device: Linux 6.12
/// and later use `sched_runtime` as the slice of a normal (`SCHED_OTHER`) thread, older kernels
/// ignore it. Returns whether the kernel accepted it; nothing depends on that.
#[cfg(target_os = "linux")]
#[allow(unsafe_code)]
pub fn request_short_slice() -> bool {
    const SLICE_NS: u64 = 100_000;
    let size = std::mem::size_of::<libc::sched_attr>();
    let mut attr = libc::sched_attr {
        size: u32::try_from(size).unwrap_or(0),
        sched_policy: 0,
        sched_flags: 0,
        sched_nice: 0,
        sched_priority: 0,
        sched_runtime: 0,
        sched_deadline: 0,
        sched_period: 0,
    };
    // SAFETY: `attr` is a valid, writable `sched_attr` of `size` bytes that outlives the call;
    // pid 0 is the calling thread; the kernel writes at most `size` bytes.
    let got = unsafe {
        libc::syscall(
            libc::SYS_sched_getattr,
            0,
            &raw mut attr,
            libc::c_uint::try_from(size).unwrap_or(0),
            0,
        )
    };
    if got != 0 || i64::from(attr.sched_policy) != i64::from(libc::SCHED_OTHER) {
        return false;
    }
    attr.sched_runtime = SLICE_NS;
    attr.size = u32::try_from(size).unwrap_or(0);
    // SAFETY: as above; the kernel only reads `attr`.
    let set = unsafe { libc::syscall(libc::SYS_sched_setattr, 0, &raw const attr, 0) };
    set == 0
}

/// Not Linux: no such hint; returns false.
#[cfg(not(target_os = "linux"))]
pub fn request_short_slice() -> bool {
    false
}

fn garbage_line(rng: &mut ChaCha8Rng) -> Vec<u8> {
    use rand::RngExt;
    let len = rng.random_range(3..24usize);
    let mut v: Vec<u8> = (0..len)
        .map(|_| {
            let b: u8 = rng.random();
            // Keep terminators out so one garbage reply is one line.
            if b == b'\r' || b == b'\n' { b'#' } else { b }
        })
        .collect();
    v.extend_from_slice(b"\r\n");
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reply_is_released_as_its_text_then_its_terminator() {
        let wire = WireModel { baud: 115_200 };
        let plan = |bytes: &[u8]| Planned::on_wire(bytes.to_vec(), Duration::ZERO, wire);
        let p = plan(b"1.234 N\r\n");
        assert_eq!(p.split(), (&b"1.234 N"[..], &b"\r\n"[..]));
        assert_eq!(p.last_byte, wire.time(2));
        let p = plan(b"-0.250\r");
        assert_eq!(p.split(), (&b"-0.250"[..], &b"\r"[..]));
        // No terminator (a truncated reply): written at once.
        let p = plan(b"1.2");
        assert_eq!(p.split(), (&b"1.2"[..], &b""[..]));
        assert!(p.last_byte.is_zero());
    }

    fn quiet() -> SimConfig {
        SimConfig {
            noise_sigma_n: 0.0,
            ..SimConfig::default()
        }
    }

    #[test]
    fn steps_follow_capacity() {
        let c = Capacity::DFG55_10N;
        assert_eq!(c.step(Unit::Newton), (0.001, 3));
        assert_eq!(c.step(Unit::Millinewton), (1.0, 0));
        assert_eq!(c.step(Unit::PoundForce).1, 4);
        assert!((c.step(Unit::PoundForce).0 - 0.0005).abs() < 1e-15);
        assert!((c.step(Unit::GramForce).0 - 0.2).abs() < 1e-12);
    }

    #[test]
    fn current_reading_quantised_and_signed() {
        let mut g = SimGauge::new(quiet(), ConstantForce(1.23456));
        assert_eq!(g.handle_line("?C", 1_000_000).as_deref(), Some("1.235 N"));
        g.source_mut().0 = -0.5;
        assert_eq!(g.handle_line("?C", 2_000_000).as_deref(), Some("-0.500 N"));
        assert_eq!(g.handle_line("MN", 2_000_000), None);
        assert_eq!(g.handle_line("?C", 3_000_000).as_deref(), Some("-500 mN"));
        assert_eq!(g.handle_line("LB", 3_000_000), None);
        assert_eq!(
            g.handle_line("?C", 4_000_000).as_deref(),
            Some("-0.1125 lbF")
        );
    }

    #[test]
    fn peaks_zero_and_filter() {
        let src = SettableForce::new(0.0);
        let mut g = SimGauge::new(quiet(), src.clone());
        src.set(2.0);
        g.handle_line("?C", 1_000_000);
        src.set(-1.0);
        g.handle_line("?C", 2_000_000);
        src.set(0.5);
        assert_eq!(g.handle_line("?PC", 3_000_000).as_deref(), Some("2.000 N"));
        assert_eq!(g.handle_line("?PT", 3_000_000).as_deref(), Some("-1.000 N"));
        assert_eq!(g.handle_line("Z", 3_000_000), None);
        assert_eq!(g.handle_line("?C", 4_000_000).as_deref(), Some("0.000 N"));
        assert_eq!(g.handle_line("?PC", 4_000_000).as_deref(), Some("0.000 N"));
        // A step seen through a 2^4 filter takes 16 samples to settle.
        assert_eq!(g.handle_line("?C", 10_000_000).as_deref(), Some("0.000 N"));
        g.handle_line("FLTP4", 10_000_000);
        src.set(1.5);
        let dt = g.sample_period_ns();
        let first = g.handle_line("?C", 10_000_000 + dt).unwrap();
        assert_eq!(first, "0.063 N");
        let settled = g.handle_line("?C", 10_000_000 + 20 * dt).unwrap();
        assert_eq!(settled, "1.000 N");
    }

    #[test]
    fn displayed_reading_follows_mode_and_its_own_filter() {
        let src = SettableForce::new(0.0);
        let mut g = SimGauge::new(quiet(), src.clone());
        g.handle_line("FLTC10", 0);
        // One second at 7 kHz fills the 1024-sample window.
        g.handle_line("?C", 1_000_000_000);
        src.set(1.0);
        let dt = g.sample_period_ns();
        let t = 1_000_000_000 + 8 * dt;
        // The current reading (FLTP0) has the step; the displayed one (2^10 samples) barely moves.
        assert_eq!(g.handle_line("?C", t).as_deref(), Some("1.000 N"));
        assert_eq!(g.handle_line("?", t).as_deref(), Some("0.008 N"));
        src.set(-0.5);
        g.handle_line("?C", t + dt);
        g.handle_line("PT", t + dt);
        assert_eq!(g.handle_line("?", t + dt).as_deref(), Some("-0.500 N"));
        g.handle_line("PC", t + dt);
        assert_eq!(g.handle_line("?", t + dt).as_deref(), Some("1.000 N"));
        g.handle_line("CLR", t + dt);
        assert_eq!(g.handle_line("?", t + dt).as_deref(), Some("-0.500 N"));
    }

    #[test]
    fn batch_reading_matches_the_printed_reply() {
        let cfg = SimConfig {
            bias_n: 0.0123,
            ..SimConfig::default()
        };
        let mut a = SimGauge::new(cfg.clone(), ConstantForce(0.5));
        let mut b = SimGauge::new(cfg, ConstantForce(0.5));
        for i in 1..50u64 {
            let t = i * 1_000_000;
            let printed = a.handle_line("?C", t).unwrap();
            let n: f64 = printed.trim_end_matches(" N").parse().unwrap();
            assert!((b.current_reading_n(t) - n).abs() < 1e-12, "{printed}");
        }
    }

    #[test]
    fn polarity_and_numeric_only() {
        let cfg = SimConfig {
            with_unit: false,
            sign: GaugeSign::TensionPositive,
            ..quiet()
        };
        let mut g = SimGauge::new(cfg, ConstantForce(0.25));
        assert_eq!(g.handle_line("?C", 1).as_deref(), Some("-0.250"));
        let cfg = SimConfig {
            sign: GaugeSign::Omitted,
            ..quiet()
        };
        let mut g = SimGauge::new(cfg, ConstantForce(-0.25));
        assert_eq!(g.handle_line("?C", 1).as_deref(), Some("0.250 N"));
    }

    #[test]
    fn errors_and_list() {
        let mut g = SimGauge::new(quiet(), ConstantForce(0.0));
        assert_eq!(g.handle_line("XYZ", 1).as_deref(), Some("*10"));
        assert_eq!(g.handle_line("?A", 1).as_deref(), Some("*11"));
        assert_eq!(g.handle_line("FLTCq", 1).as_deref(), Some("*12"));
        assert_eq!(g.handle_line("FLTC11", 1).as_deref(), Some("*22"));
        g.handle_line("FLTC3", 1);
        g.handle_line("PC", 1);
        assert_eq!(
            g.handle_line("LIST", 1).as_deref(),
            Some("V1.00;N;PC;FLTC3;FLTP0;AOUT00;AOFF0;FULL;MIT;POL;B0")
        );
    }

    #[test]
    fn noise_is_seeded_and_averaged() {
        let cfg = SimConfig {
            noise_sigma_n: 0.01,
            capacity: Capacity {
                capacity_n: 10.0,
                resolution_n: 1e-6,
            },
            ..SimConfig::default()
        };
        let run = |filter: &str| {
            let mut g = SimGauge::new(cfg.clone(), ConstantForce(0.0));
            g.handle_line(filter, 0);
            let mut v = Vec::new();
            for i in 1..400u64 {
                let line = g.handle_line("?C", i * 1_000_000).unwrap();
                v.push(line.trim_end_matches(" N").parse::<f64>().unwrap());
            }
            v
        };
        let a = run("FLTP0");
        assert_eq!(a, run("FLTP0"), "same seed, same noise");
        let sd = |v: &[f64]| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
        };
        let s0 = sd(&a);
        let s6 = sd(&run("FLTP6"));
        assert!((0.007..0.013).contains(&s0), "{s0}");
        assert!(s6 < s0 / 4.0, "{s6} vs {s0}");
    }
}
