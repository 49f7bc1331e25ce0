//! The rig configuration: one TOML file for devices, protocol, safety limits and output.
//!
//! Every value is checked on load; an error names the key (`protocol.stop_force_n`), the value
//! and the rule it breaks. Unknown keys are refused, so a typo never silently falls back to a
//! default. The `[safety]` section is required, every one of its keys with it: an empty file or
//! a file without `[safety]` is refused rather than run on built-in limits. Each value that
//! bears on safety has a range ([`BOUNDS`], the table in the README's safety section) and is
//! refused by name outside it. Device settings deserialize into the driver crates' own types
//! ([`odisi::CrcMode`], [`actuator::units::Direction`], [`gauge::GaugeSign`]) and baud rates are
//! checked against the drivers' lists ([`actuator::control_table::BAUD_RATES`],
//! [`gauge::BAUD_RATES`]). See `examples/virtual-rig.toml` and `examples/hardware.toml` for
//! complete files.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use experiment::ProtocolParams;

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read configuration {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("configuration {path} is not valid: {source}")]
    Parse {
        path: PathBuf,
        source: Box<toml::de::Error>,
    },
    #[error(
        "configuration has no [{section}] section: it is required (every limit stated, none taken from defaults; see examples/virtual-rig.toml)"
    )]
    MissingSection { section: &'static str },
    #[error(
        "configuration key `{key}` = {value} is outside its range [{min}, {max}] {unit}: {why}"
    )]
    OutOfRange {
        key: &'static str,
        value: f64,
        min: f64,
        max: f64,
        unit: &'static str,
        why: &'static str,
    },
    #[error("configuration key `{key}`: {problem}")]
    Invalid { key: &'static str, problem: String },
}

fn invalid(key: &'static str, problem: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key,
        problem: problem.into(),
    }
}

/// The range of one configuration value, inclusive at both ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bound {
    pub key: &'static str,
    pub min: f64,
    pub max: f64,
    pub unit: &'static str,
    /// Why the range is what it is (printed with a refusal and in the README's table).
    pub why: &'static str,
}

/// Every bounded value. Values related to each other are checked as well (stop force between
/// the contact threshold and the hard limit, the approach inside the travel limits, the
/// run-on after a stop at the approach speed at most [`MAX_RUN_ON_MM`]).
pub const BOUNDS: &[Bound] = &[
    Bound {
        key: "protocol.approach_speed_mm_s",
        min: 0.01,
        max: 2.0,
        unit: "mm/s",
        why: "the stop is one goal write after a gauge reply; faster approaches overshoot the stop force (the paper: 0.5 mm/s)",
    },
    Bound {
        key: "protocol.return_speed_mm_s",
        min: 0.01,
        max: 10.0,
        unit: "mm/s",
        why: "the return runs unattended to the start position",
    },
    Bound {
        key: "protocol.stop_force_n",
        min: 0.005,
        max: 1.0,
        unit: "N",
        why: "the paper stops at 0.10 N; it must also lie between the contact threshold and the hard limit",
    },
    Bound {
        key: "protocol.contact_threshold_n",
        min: 0.001,
        max: 0.5,
        unit: "N",
        why: "the paper's contact label is 0.01 N; below 1 mN the gauge's noise decides",
    },
    Bound {
        key: "protocol.repetitions",
        min: 1.0,
        max: 100.0,
        unit: "",
        why: "the paper runs 3 per test id",
    },
    Bound {
        key: "protocol.start_position_mm",
        min: -50.0,
        max: 50.0,
        unit: "mm",
        why: "inside the travel limits",
    },
    Bound {
        key: "protocol.max_approach_mm",
        min: 0.1,
        max: 50.0,
        unit: "mm",
        why: "start plus approach must stay inside the travel limits",
    },
    Bound {
        key: "protocol.return_tolerance_mm",
        min: 0.001,
        max: 1.0,
        unit: "mm",
        why: "a repetition starts only this close to the start position",
    },
    Bound {
        key: "protocol.settle_s",
        min: 0.0,
        max: 60.0,
        unit: "s",
        why: "the manipulator rests this long before each approach",
    },
    Bound {
        key: "safety.hard_force_limit_n",
        min: 0.01,
        max: 2.0,
        unit: "N",
        why: "stops everything at once; above the stop force, far below what the fiber and the probe mount take",
    },
    Bound {
        key: "safety.gauge_silence_ms",
        min: 10.0,
        max: 1000.0,
        unit: "ms",
        why: "the gauge answers every few ms; a longer silence lets the approach run blind (2 mm at 2 mm/s in 1 s)",
    },
    Bound {
        key: "safety.strain_silence_ms",
        min: 20.0,
        max: 2000.0,
        unit: "ms",
        why: "the interrogator streams at 100 Hz and more; a recording must not run on without strain",
    },
    Bound {
        key: "safety.travel_min_mm",
        min: -50.0,
        max: 50.0,
        unit: "mm",
        why: "software travel limits of the ball screw, below travel_max_mm",
    },
    Bound {
        key: "safety.travel_max_mm",
        min: -50.0,
        max: 50.0,
        unit: "mm",
        why: "software travel limits of the ball screw, above travel_min_mm",
    },
    Bound {
        key: "motor.lead_mm_per_rev",
        min: 0.1,
        max: 20.0,
        unit: "mm/rev",
        why: "converts ticks to mm: a wrong lead moves every limit and the model's motor input",
    },
    Bound {
        key: "motor.profile_acceleration",
        min: 1.0,
        max: 32767.0,
        unit: "× 214.577 rev/min²",
        why: "Profile Acceleration(108); sets the run-on after a stop (see the run-on rule)",
    },
    Bound {
        key: "motor.bus_watchdog_ms",
        min: 0.0,
        max: 2540.0,
        unit: "ms",
        why: "Bus Watchdog(98), steps of 20 ms: the servo stops by itself this long after its host falls silent; 0 = off (firmware before v38 only)",
    },
    Bound {
        key: "startup_checks.preload_n",
        min: 0.0,
        max: 0.1,
        unit: "N",
        why: "record refuses a gauge reading more than this before taring (a loaded probe); below the stop force",
    },
    Bound {
        key: "startup_checks.goal_tolerance_mm",
        min: 0.01,
        max: 5.0,
        unit: "mm",
        why: "record refuses a servo found holding torque with its goal farther than this from its position",
    },
    Bound {
        key: "gauge.poll_hz",
        min: 0.0,
        max: 1000.0,
        unit: "Hz",
        why: "0 polls as fast as the gauge answers",
    },
    Bound {
        key: "gauge.reply_timeout_ms",
        min: 5.0,
        max: 1000.0,
        unit: "ms",
        why: "a reply at 115 200 baud takes about 1 ms; must be below safety.gauge_silence_ms",
    },
    Bound {
        key: "odisi.connect_timeout_s",
        min: 0.1,
        max: 600.0,
        unit: "s",
        why: "the wait for the first strain frame",
    },
    Bound {
        key: "odisi.stall_timeout_s",
        min: 0.1,
        max: 600.0,
        unit: "s",
        why: "a connection silent this long is closed and reopened (logged with its duration)",
    },
    Bound {
        key: "odisi.gauge_count",
        min: 1.0,
        max: 100_000.0,
        unit: "",
        why: "gauges along the manipulator (the paper: 263)",
    },
    Bound {
        key: "virtual_rig.strain_rate_hz",
        min: 1.0,
        max: 1000.0,
        unit: "Hz",
        why: "the simulated interrogator's frame rate (as `clf-rig sim --strain-rate-hz`)",
    },
];

/// Longest run-on after a stop at the approach speed, mm: `v² / (2 a)` with `a` the profile
/// acceleration on the configured lead.
pub const MAX_RUN_ON_MM: f64 = 0.05;

/// The bound of `key` (a key of [`BOUNDS`]).
pub fn bound(key: &str) -> Option<&'static Bound> {
    BOUNDS.iter().find(|b| b.key == key)
}

fn in_bounds(key: &'static str, value: f64) -> Result<(), ConfigError> {
    let Some(b) = bound(key) else {
        return Err(invalid(key, "has no stated range (a bug in clf-rig)"));
    };
    if value.is_finite() && value >= b.min && value <= b.max {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            key: b.key,
            value,
            min: b.min,
            max: b.max,
            unit: b.unit,
            why: b.why,
        })
    }
}

/// Whether the devices are real or the in-process virtual rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum RigKind {
    /// Start the virtual rig inside `clf-rig record` unless endpoints are given.
    #[default]
    Virtual,
    /// Connect to the configured device endpoints.
    Hardware,
}

#[derive(Debug, Clone, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RigSection {
    #[serde(default)]
    pub kind: RigKind,
    /// Free text recorded in the file metadata.
    #[serde(default)]
    pub name: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OdisiSection {
    /// `host:port` of the interrogator's OMSP stream.
    pub address: String,
    /// Channel whose sensor runs along the manipulator (1-8).
    pub channel: u8,
    /// Gauges along the manipulator (paper: 263 at 0.65 mm).
    pub gauge_count: usize,
    /// Index of the first of them in the channel's data array.
    pub first_gauge: usize,
    /// OMSP checksum mode: arc_with_crlf, arc_no_crlf, buypass_with_crlf, buypass_no_crlf, off.
    pub crc: odisi::CrcMode,
    /// Give up connecting after this long, s.
    pub connect_timeout_s: f64,
    /// Close and reopen a connection on which nothing arrived for this long, s.
    pub stall_timeout_s: f64,
}

impl Default for OdisiSection {
    fn default() -> Self {
        Self {
            address: "127.0.0.1:50000".into(),
            channel: 1,
            gauge_count: 263,
            first_gauge: 0,
            crc: odisi::CrcMode::ArcWithCrlf,
            connect_timeout_s: 10.0,
            stall_timeout_s: 15.0,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotorSection {
    /// Serial port of the U2D2 (e.g. `/dev/ttyUSB0`); omitted for the in-process virtual rig.
    pub port: Option<String>,
    /// One of the XM430's [`actuator::control_table::BAUD_RATES`].
    pub baud: u32,
    /// Dynamixel id (0-252).
    pub id: u8,
    /// Ball-screw lead, mm of tendon travel per motor revolution.
    pub lead_mm_per_rev: f64,
    /// `normal` (positive ticks pull the tendon) or `reversed`.
    pub direction: actuator::units::Direction,
    /// Profile Acceleration(108), 214.577 rev/min² units (1-32767). It sets how far the motor
    /// runs on after a stop: at 100 (11.9 mm/s² on a 2 mm lead) a 0.5 mm/s approach stops within
    /// 0.011 mm.
    pub profile_acceleration: u32,
    /// Bus Watchdog(98) period armed at bring-up, ms: 20-2540 in steps of 20 (default 200).
    /// The servo stops by itself when no instruction reaches it for this long with torque on.
    /// 0 leaves it off (only for firmware older than v38).
    pub bus_watchdog_ms: u32,
}

impl Default for MotorSection {
    fn default() -> Self {
        Self {
            port: None,
            baud: 57_600,
            id: 1,
            lead_mm_per_rev: 2.0,
            direction: actuator::units::Direction::Normal,
            profile_acceleration: 100,
            bus_watchdog_ms: 200,
        }
    }
}

impl MotorSection {
    /// Profile Acceleration(108) in mm/s² of tendon travel on this lead.
    pub fn acceleration_mm_s2(&self) -> f64 {
        f64::from(self.profile_acceleration) * 214.577 / 3600.0 * self.lead_mm_per_rev
    }

    /// How far the motor runs on after a stop from `speed_mm_s`, mm.
    pub fn run_on_mm(&self, speed_mm_s: f64) -> f64 {
        speed_mm_s * speed_mm_s / (2.0 * self.acceleration_mm_s2())
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GaugeSection {
    pub port: Option<String>,
    /// One of the gauge's [`gauge::BAUD_RATES`] (also the virtual gauge's line speed).
    pub baud: u32,
    /// How the gauge prints signs: `compression_positive` (factory), `tension_positive` or
    /// `omitted`; the probe is pushed into the gauge (compression).
    pub polarity: gauge::GaugeSign,
    /// Poll rate for `?C`, Hz; 0 polls as fast as the gauge answers.
    pub poll_hz: f64,
    /// Longest wait for one reply, ms.
    pub reply_timeout_ms: u64,
    /// Zero (tare) the gauge before the first repetition of each test id.
    pub zero_on_start: bool,
}

impl Default for GaugeSection {
    fn default() -> Self {
        Self {
            port: None,
            baud: 115_200,
            polarity: gauge::GaugeSign::CompressionPositive,
            poll_hz: 0.0,
            reply_timeout_ms: 100,
            zero_on_start: true,
        }
    }
}

/// The `[protocol]` section: the experiment crate's [`experiment::Procedure`] itself (its
/// defaults, its keys), range-checked by [`BOUNDS`].
pub type ProtocolSection = experiment::Procedure;

/// The safety limits. In a file every key is required (no defaults: the file states its
/// limits); [`Default`] is for programs that build a configuration in code.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetySection {
    pub hard_force_limit_n: f64,
    pub gauge_silence_ms: f64,
    pub strain_silence_ms: f64,
    pub travel_min_mm: f64,
    pub travel_max_mm: f64,
    pub return_after_abort: bool,
}

/// What `record` accepts before it homes and tares (see `clf-rig record`'s start-up checks).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StartupChecksSection {
    /// The gauge may read at most this before it is tared, N (default 0.02).
    pub preload_n: f64,
    /// A servo found holding torque may have its goal at most this far from its position, mm
    /// (default 0.5).
    pub goal_tolerance_mm: f64,
}

impl Default for StartupChecksSection {
    fn default() -> Self {
        Self {
            preload_n: 0.02,
            goal_tolerance_mm: 0.5,
        }
    }
}

impl Default for SafetySection {
    fn default() -> Self {
        let p = ProtocolParams::default();
        Self {
            hard_force_limit_n: p.hard_force_limit_n,
            gauge_silence_ms: p.gauge_silence_s * 1e3,
            strain_silence_ms: p.strain_silence_s * 1e3,
            travel_min_mm: p.travel_min_mm,
            travel_max_mm: p.travel_max_mm,
            return_after_abort: p.return_after_abort,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputSection {
    /// Folder for one MCAP per test id.
    pub dir: PathBuf,
}

impl Default for OutputSection {
    fn default() -> Self {
        Self {
            dir: PathBuf::from("recordings"),
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VirtualRigSection {
    /// Seed of every random process in the virtual rig.
    pub seed: u64,
    /// Strain frame rate of the simulated interrogator, Hz.
    pub strain_rate_hz: f64,
}

impl Default for VirtualRigSection {
    fn default() -> Self {
        Self {
            seed: 1,
            strain_rate_hz: 100.0,
        }
    }
}

/// A complete, validated configuration.
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct Config {
    #[serde(default)]
    pub rig: RigSection,
    #[serde(default)]
    pub odisi: OdisiSection,
    #[serde(default)]
    pub motor: MotorSection,
    #[serde(default)]
    pub gauge: GaugeSection,
    #[serde(default)]
    pub protocol: ProtocolSection,
    pub safety: SafetySection,
    #[serde(default)]
    pub startup_checks: StartupChecksSection,
    #[serde(default)]
    pub output: OutputSection,
    #[serde(default)]
    pub virtual_rig: VirtualRigSection,
}

impl Config {
    /// Read, parse and validate a configuration file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text).map_err(|e| match e {
            ConfigError::Parse { source, .. } => ConfigError::Parse {
                path: path.to_path_buf(),
                source,
            },
            other => other,
        })
    }

    /// Parse and validate configuration text.
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        let parse_err = |source| ConfigError::Parse {
            path: PathBuf::from("<text>"),
            source: Box::new(source),
        };
        let table: toml::Table = toml::from_str(text).map_err(parse_err)?;
        if !table.contains_key("safety") {
            return Err(ConfigError::MissingSection { section: "safety" });
        }
        let cfg: Config = table.try_into().map_err(parse_err)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Check every value; the first problem found is returned, naming its key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let o = &self.odisi;
        match o.address.rsplit_once(':') {
            Some((host, port)) if !host.is_empty() && port.parse::<u16>().is_ok() => {}
            _ => {
                return Err(invalid(
                    "odisi.address",
                    format!("expected host:port, got {:?}", o.address),
                ));
            }
        }
        if !(1..=8).contains(&o.channel) {
            return Err(invalid(
                "odisi.channel",
                format!("must be 1-8, got {}", o.channel),
            ));
        }
        #[allow(clippy::cast_precision_loss)] // bounded far below 2^52 by the check itself
        in_bounds("odisi.gauge_count", o.gauge_count as f64)?;
        in_bounds("odisi.connect_timeout_s", o.connect_timeout_s)?;
        in_bounds("odisi.stall_timeout_s", o.stall_timeout_s)?;

        let m = &self.motor;
        if actuator::control_table::baud_code(m.baud).is_none() {
            return Err(invalid(
                "motor.baud",
                format!(
                    "the XM430 supports {:?}, got {}",
                    actuator::control_table::BAUD_RATES,
                    m.baud
                ),
            ));
        }
        if m.id > 252 {
            return Err(invalid("motor.id", format!("must be 0-252, got {}", m.id)));
        }
        in_bounds("motor.lead_mm_per_rev", m.lead_mm_per_rev)?;
        in_bounds(
            "motor.profile_acceleration",
            f64::from(m.profile_acceleration),
        )?;
        in_bounds("motor.bus_watchdog_ms", f64::from(m.bus_watchdog_ms))?;
        if !m.bus_watchdog_ms.is_multiple_of(20) {
            return Err(invalid(
                "motor.bus_watchdog_ms",
                format!(
                    "must be 0 (off) or a multiple of 20 (the Bus Watchdog's unit), got {}",
                    m.bus_watchdog_ms
                ),
            ));
        }

        let g = &self.gauge;
        if !gauge::BAUD_RATES.contains(&g.baud) {
            return Err(invalid(
                "gauge.baud",
                format!(
                    "the gauge's menu offers {:?}, got {}",
                    gauge::BAUD_RATES,
                    g.baud
                ),
            ));
        }
        in_bounds("gauge.poll_hz", g.poll_hz)?;
        #[allow(clippy::cast_precision_loss)] // refused above 1000 by the check itself
        in_bounds("gauge.reply_timeout_ms", g.reply_timeout_ms as f64)?;

        if self.rig.kind == RigKind::Hardware {
            if m.port.is_none() {
                return Err(invalid(
                    "motor.port",
                    "required when rig.kind = \"hardware\" (or pass --motor PATH)",
                ));
            }
            if g.port.is_none() {
                return Err(invalid(
                    "gauge.port",
                    "required when rig.kind = \"hardware\" (or pass --gauge PATH)",
                ));
            }
        }

        let p = &self.protocol;
        in_bounds("protocol.approach_speed_mm_s", p.approach_speed_mm_s)?;
        in_bounds("protocol.return_speed_mm_s", p.return_speed_mm_s)?;
        in_bounds("protocol.contact_threshold_n", p.contact_threshold_n)?;
        in_bounds("protocol.stop_force_n", p.stop_force_n)?;
        in_bounds("protocol.repetitions", f64::from(p.repetitions))?;
        in_bounds("protocol.start_position_mm", p.start_position_mm)?;
        in_bounds("protocol.max_approach_mm", p.max_approach_mm)?;
        in_bounds("protocol.return_tolerance_mm", p.return_tolerance_mm)?;
        in_bounds("protocol.settle_s", p.settle_s)?;
        if p.stop_force_n <= p.contact_threshold_n {
            return Err(invalid(
                "protocol.stop_force_n",
                format!(
                    "must exceed protocol.contact_threshold_n ({}), got {}",
                    p.contact_threshold_n, p.stop_force_n
                ),
            ));
        }
        let run_on = m.run_on_mm(p.approach_speed_mm_s);
        if run_on > MAX_RUN_ON_MM {
            return Err(invalid(
                "motor.profile_acceleration",
                format!(
                    "{} ({:.1} mm/s² on a {} mm lead) lets a stop from protocol.approach_speed_mm_s = {} run on {run_on:.3} mm, more than {MAX_RUN_ON_MM} mm",
                    m.profile_acceleration,
                    m.acceleration_mm_s2(),
                    m.lead_mm_per_rev,
                    p.approach_speed_mm_s
                ),
            ));
        }

        let s = &self.safety;
        in_bounds("safety.hard_force_limit_n", s.hard_force_limit_n)?;
        in_bounds("safety.gauge_silence_ms", s.gauge_silence_ms)?;
        in_bounds("safety.strain_silence_ms", s.strain_silence_ms)?;
        in_bounds("safety.travel_min_mm", s.travel_min_mm)?;
        in_bounds("safety.travel_max_mm", s.travel_max_mm)?;
        let c = &self.startup_checks;
        in_bounds("startup_checks.preload_n", c.preload_n)?;
        in_bounds("startup_checks.goal_tolerance_mm", c.goal_tolerance_mm)?;
        if c.preload_n >= p.stop_force_n {
            return Err(invalid(
                "startup_checks.preload_n",
                format!(
                    "must be below protocol.stop_force_n ({}), got {}",
                    p.stop_force_n, c.preload_n
                ),
            ));
        }
        if s.hard_force_limit_n <= p.stop_force_n {
            return Err(invalid(
                "safety.hard_force_limit_n",
                format!(
                    "must exceed protocol.stop_force_n ({}), got {}",
                    p.stop_force_n, s.hard_force_limit_n
                ),
            ));
        }
        #[allow(clippy::cast_precision_loss)] // at most 1000, checked above
        if g.reply_timeout_ms as f64 >= s.gauge_silence_ms {
            return Err(invalid(
                "gauge.reply_timeout_ms",
                format!(
                    "must be below safety.gauge_silence_ms ({}), got {}",
                    s.gauge_silence_ms, g.reply_timeout_ms
                ),
            ));
        }
        if s.travel_min_mm >= s.travel_max_mm {
            return Err(invalid(
                "safety.travel_min_mm",
                format!(
                    "must be below safety.travel_max_mm ({}), got {}",
                    s.travel_max_mm, s.travel_min_mm
                ),
            ));
        }
        if !(s.travel_min_mm..=s.travel_max_mm).contains(&p.start_position_mm) {
            return Err(invalid(
                "protocol.start_position_mm",
                format!(
                    "{} lies outside the travel limits [{}, {}]",
                    p.start_position_mm, s.travel_min_mm, s.travel_max_mm
                ),
            ));
        }
        if p.start_position_mm + p.max_approach_mm > s.travel_max_mm {
            return Err(invalid(
                "protocol.max_approach_mm",
                format!(
                    "start {} + approach {} exceeds safety.travel_max_mm ({})",
                    p.start_position_mm, p.max_approach_mm, s.travel_max_mm
                ),
            ));
        }
        in_bounds(
            "virtual_rig.strain_rate_hz",
            self.virtual_rig.strain_rate_hz,
        )?;
        Ok(())
    }

    /// The bounds as the Markdown table of the README's safety section.
    pub fn bounds_table() -> String {
        let mut t = String::from("| key | range | unit | why |\n|---|---|---|---|\n");
        for b in BOUNDS {
            t.push_str(&format!(
                "| `{}` | {} – {} | {} | {} |\n",
                b.key, b.min, b.max, b.unit, b.why
            ));
        }
        t
    }

    /// The protocol runner's parameters.
    pub fn protocol_params(&self) -> ProtocolParams {
        let p = &self.protocol;
        let s = &self.safety;
        ProtocolParams {
            procedure: p.clone(),
            hard_force_limit_n: s.hard_force_limit_n,
            gauge_silence_s: s.gauge_silence_ms * 1e-3,
            strain_silence_s: s.strain_silence_ms * 1e-3,
            travel_min_mm: s.travel_min_mm,
            travel_max_mm: s.travel_max_mm,
            return_after_abort: s.return_after_abort,
            approach_lead_s: self.approach_lead_s(),
        }
    }

    /// How far an approach goal may lead the servo (see
    /// [`experiment::ProtocolParams::approach_lead_s`]): two servo poll periods (one between
    /// readings, one for the reading's age and the write) plus the servo's deceleration from the
    /// approach speed at its Profile Acceleration, as travel time. 61 ms at 57 600 baud with the
    /// defaults (0.5 mm/s, 11.9 mm/s²): 0.03 mm.
    pub fn approach_lead_s(&self) -> f64 {
        let m = &self.motor;
        let poll = motor_poll_period(m.baud).as_secs_f64();
        // 214.577 rev/min² per unit → rev/s² → mm/s².
        let accel_mm_s2 = f64::from(m.profile_acceleration) * 214.577 / 3600.0 * m.lead_mm_per_rev;
        let v = self.protocol.approach_speed_mm_s;
        2.0 * poll + v / (2.0 * accel_mm_s2)
    }
}

/// How often `record` reads the servo. At least the 50 Hz the recording needs, with room for
/// commands on the bus: one state read takes ~0.5 ms on the wire at 1 Mbps (poll at 100 Hz) but
/// ~7.5 ms at 57 600 baud (50 Hz), and each approach step adds a goal write of ~5 ms.
pub fn motor_poll_period(baud: u32) -> std::time::Duration {
    if baud >= 1_000_000 {
        std::time::Duration::from_millis(10)
    } else {
        std::time::Duration::from_millis(20)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn examples_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples")
    }

    /// A complete `[safety]` section, for cases about the other sections.
    const SAFETY: &str = "[safety]\nhard_force_limit_n = 0.30\ngauge_silence_ms = 250\nstrain_silence_ms = 500\ntravel_min_mm = -1.0\ntravel_max_mm = 16.0\nreturn_after_abort = true\n";

    #[test]
    fn shipped_configurations_load() {
        let v = Config::load(&examples_dir().join("virtual-rig.toml")).unwrap();
        assert_eq!(v.rig.kind, RigKind::Virtual);
        let h = Config::load(&examples_dir().join("hardware.toml")).unwrap();
        assert_eq!(h.rig.kind, RigKind::Hardware);
        assert_eq!(h.motor.baud, 57_600);
        assert_eq!(h.gauge.baud, 115_200);
        assert_eq!(h.odisi.crc, odisi::CrcMode::ArcWithCrlf);
        assert_eq!(h.motor.direction, actuator::units::Direction::Normal);
        assert_eq!(h.gauge.polarity, gauge::GaugeSign::CompressionPositive);
        assert_eq!(h.protocol_params().procedure.stop_force_n, 0.10);
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        for other in [
            "scripts/demo-rig.toml",
            "tests/fixtures/recordings/virtual-fixture.toml",
        ] {
            Config::load(&root.join(other)).unwrap_or_else(|e| panic!("{other}: {e}"));
        }
    }

    #[test]
    fn an_empty_file_or_a_missing_safety_section_is_refused() {
        for text in ["", "[protocol]\nstop_force_n = 0.1\n"] {
            match Config::parse(text) {
                Err(ConfigError::MissingSection { section }) => assert_eq!(section, "safety"),
                other => panic!("{text:?}: {other:?}"),
            }
        }
        // Every safety key is stated: one left out is named.
        let partial = SAFETY.replace("strain_silence_ms = 500\n", "");
        let e = Config::parse(&partial).unwrap_err();
        assert!(e.to_string().contains("strain_silence_ms"), "{e}");
        // With the section, the rest is the paper's protocol.
        let p = Config::parse(SAFETY).unwrap().protocol_params();
        assert_eq!(p.procedure.stop_force_n, 0.10);
        assert_eq!(p.procedure.contact_threshold_n, 0.01);
        assert_eq!(p.procedure.repetitions, 3);
    }

    fn key_of(text: &str) -> String {
        match Config::parse(text) {
            Err(ConfigError::Invalid { key, .. } | ConfigError::OutOfRange { key, .. }) => {
                key.to_string()
            }
            other => panic!("expected an invalid key, got {other:?}"),
        }
    }

    #[test]
    fn each_rule_names_its_key() {
        let cases = [
            ("[odisi]\naddress = \"localhost\"", "odisi.address"),
            ("[odisi]\nchannel = 9", "odisi.channel"),
            ("[motor]\nbaud = 12345", "motor.baud"),
            ("[gauge]\nbaud = 12345", "gauge.baud"),
            ("[motor]\nid = 253", "motor.id"),
            ("[motor]\nlead_mm_per_rev = 0.0", "motor.lead_mm_per_rev"),
            (
                "[motor]\nprofile_acceleration = 0",
                "motor.profile_acceleration",
            ),
            // 10 units on a 2 mm lead: a stop from 0.5 mm/s runs on 0.105 mm.
            (
                "[motor]\nprofile_acceleration = 10",
                "motor.profile_acceleration",
            ),
            ("[gauge]\npoll_hz = -1.0", "gauge.poll_hz"),
            ("[gauge]\nreply_timeout_ms = 300", "gauge.reply_timeout_ms"),
            ("[protocol]\nstop_force_n = 0.005", "protocol.stop_force_n"),
            ("[protocol]\nrepetitions = 0", "protocol.repetitions"),
            (
                "[protocol]\napproach_speed_mm_s = nan",
                "protocol.approach_speed_mm_s",
            ),
            (
                "[protocol]\nmax_approach_mm = 40.0",
                "protocol.max_approach_mm",
            ),
            ("[rig]\nkind = \"hardware\"", "motor.port"),
            (
                "[rig]\nkind = \"hardware\"\n[motor]\nport = \"/dev/ttyUSB0\"",
                "gauge.port",
            ),
        ];
        for (text, key) in cases {
            assert_eq!(key_of(&format!("{text}\n{SAFETY}")), key, "for {text:?}");
        }
        let safety_cases = [
            (
                "hard_force_limit_n = 0.30",
                "hard_force_limit_n = 0.05",
                "safety.hard_force_limit_n",
            ),
            (
                "travel_min_mm = -1.0",
                "travel_min_mm = 20.0",
                "safety.travel_min_mm",
            ),
        ];
        for (from, to, key) in safety_cases {
            assert_eq!(key_of(&SAFETY.replace(from, to)), key, "for {to:?}");
        }
    }

    #[test]
    fn device_settings_are_the_drivers_types_by_their_names() {
        let c = Config::parse(&format!(
            "[odisi]\ncrc = \"buypass_no_crlf\"\n[motor]\ndirection = \"reversed\"\n[gauge]\npolarity = \"tension_positive\"\n{SAFETY}"
        ))
        .unwrap();
        assert_eq!(c.odisi.crc, odisi::CrcMode::BuypassNoCrlf);
        assert_eq!(c.motor.direction, actuator::units::Direction::Reversed);
        assert_eq!(c.gauge.polarity, gauge::GaugeSign::TensionPositive);
        for (text, key) in [
            ("[odisi]\ncrc = \"md5\"", "crc"),
            ("[motor]\ndirection = \"sideways\"", "direction"),
            ("[gauge]\npolarity = \"up\"", "polarity"),
        ] {
            let e = Config::parse(&format!("{text}\n{SAFETY}")).unwrap_err();
            assert!(matches!(e, ConfigError::Parse { .. }), "{e:?}");
            assert!(e.to_string().contains(key), "{e}");
        }
    }

    /// Bounded keys whose values are whole numbers.
    const INTEGER_KEYS: [&str; 5] = [
        "odisi.gauge_count",
        "motor.bus_watchdog_ms",
        "motor.profile_acceleration",
        "gauge.reply_timeout_ms",
        "protocol.repetitions",
    ];

    /// `key` of the shipped virtual-rig configuration set to `value` (truncated to an integer
    /// for [`INTEGER_KEYS`]).
    fn with_value(key: &str, value: f64) -> String {
        let text = std::fs::read_to_string(examples_dir().join("virtual-rig.toml")).unwrap();
        let mut table: toml::Table = toml::from_str(&text).unwrap();
        let (section, field) = key.split_once('.').unwrap();
        let sec = table
            .get_mut(section)
            .and_then(toml::Value::as_table_mut)
            .unwrap();
        #[allow(clippy::cast_possible_truncation)]
        let v = if INTEGER_KEYS.contains(&key) {
            toml::Value::Integer(value as i64)
        } else {
            toml::Value::Float(value)
        };
        sec.insert(field.to_string(), v);
        toml::to_string(&table).unwrap()
    }

    #[test]
    fn every_bound_refuses_values_outside_it_by_name() {
        for b in BOUNDS {
            let above = if b.max > 0.0 {
                b.max * 10.0 + 1.0
            } else {
                b.max + 100.0
            };
            let mut outside = vec![above];
            if !INTEGER_KEYS.contains(&b.key) {
                outside.push(f64::NAN);
            }
            if b.min > 0.0 {
                outside.push(b.min / 2.0 - 1.0);
            }
            for v in outside {
                let text = with_value(b.key, v);
                match Config::parse(&text) {
                    Err(ConfigError::OutOfRange { key, .. }) => assert_eq!(key, b.key, "{v}"),
                    // A value that also breaks a rule between keys may be refused by it first.
                    Err(ConfigError::Invalid { .. }) if b.key.starts_with("safety.travel") => {}
                    other => panic!("{} = {v}: {other:?}", b.key),
                }
            }
        }
    }

    #[test]
    fn unknown_and_mistyped_keys_are_refused_by_name() {
        let e = Config::parse(&format!("[protocol]\nstop_forse_n = 0.1\n{SAFETY}")).unwrap_err();
        assert!(e.to_string().contains("stop_forse_n"), "{e}");
        let e = Config::parse(&format!("[motor]\nbaud = \"fast\"\n{SAFETY}")).unwrap_err();
        assert!(e.to_string().contains("baud"), "{e}");
    }
}
