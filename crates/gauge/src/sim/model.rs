//! The gauge model, sans-IO: commands in, reply lines out, time an argument.

use std::collections::VecDeque;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::MAX_CATCH_UP;
use super::config::{AckStyle, SimConfig};
use super::source::ForceSource;
use crate::codec::{
    Command, GaugeErrorCode, IdentityField, MAX_FILTER, Mode, PrintFormat, ReadingKind,
    format_reading, list_unit_token,
};
use crate::units::{Decimal, Unit, quantise};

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

    /// The noise generator (the server draws its garbage replies from it).
    pub(super) fn rng_mut(&mut self) -> &mut ChaCha8Rng {
        &mut self.rng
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::GaugeSign;
    use crate::sim::{Capacity, ConstantForce, SettableForce};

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
