//! The rig configuration: one TOML file for devices, protocol, safety limits and output.
//!
//! Every value is checked on load; an error names the key (`protocol.stop_force_n`), the value
//! and the rule it breaks. Unknown keys are refused, so a typo never silently falls back to a
//! default. See `examples/virtual-rig.toml` and `examples/hardware.toml` for complete files.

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
    #[error("configuration key `{key}`: {problem}")]
    Invalid { key: &'static str, problem: String },
}

fn invalid(key: &'static str, problem: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        key,
        problem: problem.into(),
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
    pub crc: String,
    /// Give up connecting after this long, s.
    pub connect_timeout_s: f64,
}

impl Default for OdisiSection {
    fn default() -> Self {
        Self {
            address: "127.0.0.1:50000".into(),
            channel: 1,
            gauge_count: 263,
            first_gauge: 0,
            crc: "arc_with_crlf".into(),
            connect_timeout_s: 10.0,
        }
    }
}

/// Which way positive tendon travel turns the motor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    #[default]
    Normal,
    Reversed,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotorSection {
    /// Serial port of the U2D2 (e.g. `/dev/ttyUSB0`); omitted for the in-process virtual rig.
    pub port: Option<String>,
    pub baud: u32,
    /// Dynamixel id (0-252).
    pub id: u8,
    /// Ball-screw lead, mm of tendon travel per motor revolution.
    pub lead_mm_per_rev: f64,
    pub direction: Direction,
    /// Profile Acceleration(108), 214.577 rev/min² units (1-32767). It sets how far the motor
    /// runs on after a stop: at 100 (11.9 mm/s² on a 2 mm lead) a 0.5 mm/s approach stops within
    /// 0.011 mm.
    pub profile_acceleration: u32,
}

impl Default for MotorSection {
    fn default() -> Self {
        Self {
            port: None,
            baud: 57_600,
            id: 1,
            lead_mm_per_rev: 2.0,
            direction: Direction::Normal,
            profile_acceleration: 100,
        }
    }
}

/// How the gauge's sign maps onto the recorded force.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Polarity {
    /// The gauge's default: compression positive. The manipulator pushes the probe.
    #[default]
    CompressionPositive,
    /// The gauge menu inverts the sign.
    TensionPositive,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GaugeSection {
    pub port: Option<String>,
    pub baud: u32,
    pub polarity: Polarity,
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
            polarity: Polarity::CompressionPositive,
            poll_hz: 0.0,
            reply_timeout_ms: 100,
            zero_on_start: true,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProtocolSection {
    pub approach_speed_mm_s: f64,
    pub return_speed_mm_s: f64,
    pub stop_force_n: f64,
    pub contact_threshold_n: f64,
    pub repetitions: u32,
    pub start_position_mm: f64,
    pub max_approach_mm: f64,
    pub return_tolerance_mm: f64,
    pub settle_s: f64,
}

impl Default for ProtocolSection {
    fn default() -> Self {
        let p = ProtocolParams::default();
        Self {
            approach_speed_mm_s: p.approach_speed_mm_s,
            return_speed_mm_s: p.return_speed_mm_s,
            stop_force_n: p.stop_force_n,
            contact_threshold_n: p.contact_threshold_n,
            repetitions: p.repetitions,
            start_position_mm: p.start_position_mm,
            max_approach_mm: p.max_approach_mm,
            return_tolerance_mm: p.return_tolerance_mm,
            settle_s: p.settle_s,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetySection {
    pub hard_force_limit_n: f64,
    pub gauge_silence_ms: f64,
    pub strain_silence_ms: f64,
    pub travel_min_mm: f64,
    pub travel_max_mm: f64,
    pub return_after_abort: bool,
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
    #[serde(default)]
    pub safety: SafetySection,
    #[serde(default)]
    pub output: OutputSection,
    #[serde(default)]
    pub virtual_rig: VirtualRigSection,
}

/// Baud rates the XM430 can be set to (control table item 8).
pub const XM430_BAUDS: [u32; 8] = [
    9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000,
];

/// OMSP checksum modes understood by the interrogator client.
pub const CRC_MODES: [&str; 5] = [
    "arc_with_crlf",
    "arc_no_crlf",
    "buypass_with_crlf",
    "buypass_no_crlf",
    "off",
];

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
        let cfg: Config = toml::from_str(text).map_err(|source| ConfigError::Parse {
            path: PathBuf::from("<text>"),
            source: Box::new(source),
        })?;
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
        if o.gauge_count == 0 {
            return Err(invalid("odisi.gauge_count", "must be at least 1"));
        }
        if !CRC_MODES.contains(&o.crc.as_str()) {
            return Err(invalid(
                "odisi.crc",
                format!("must be one of {}, got {:?}", CRC_MODES.join(", "), o.crc),
            ));
        }
        positive("odisi.connect_timeout_s", o.connect_timeout_s)?;

        let m = &self.motor;
        if !XM430_BAUDS.contains(&m.baud) {
            return Err(invalid(
                "motor.baud",
                format!("the XM430 supports {XM430_BAUDS:?}, got {}", m.baud),
            ));
        }
        if m.id > 252 {
            return Err(invalid("motor.id", format!("must be 0-252, got {}", m.id)));
        }
        positive("motor.lead_mm_per_rev", m.lead_mm_per_rev)?;
        if !(1..=32_767).contains(&m.profile_acceleration) {
            return Err(invalid(
                "motor.profile_acceleration",
                format!("must be 1-32767, got {}", m.profile_acceleration),
            ));
        }

        let g = &self.gauge;
        if g.baud == 0 {
            return Err(invalid("gauge.baud", "must be positive"));
        }
        if !(g.poll_hz.is_finite() && g.poll_hz >= 0.0) {
            return Err(invalid(
                "gauge.poll_hz",
                format!(
                    "must be >= 0 (0 = as fast as the gauge answers), got {}",
                    g.poll_hz
                ),
            ));
        }
        if g.reply_timeout_ms == 0 {
            return Err(invalid("gauge.reply_timeout_ms", "must be positive"));
        }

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
        positive("protocol.approach_speed_mm_s", p.approach_speed_mm_s)?;
        positive("protocol.return_speed_mm_s", p.return_speed_mm_s)?;
        positive("protocol.contact_threshold_n", p.contact_threshold_n)?;
        positive("protocol.stop_force_n", p.stop_force_n)?;
        positive("protocol.max_approach_mm", p.max_approach_mm)?;
        positive("protocol.return_tolerance_mm", p.return_tolerance_mm)?;
        non_negative("protocol.settle_s", p.settle_s)?;
        finite("protocol.start_position_mm", p.start_position_mm)?;
        if p.stop_force_n <= p.contact_threshold_n {
            return Err(invalid(
                "protocol.stop_force_n",
                format!(
                    "must exceed protocol.contact_threshold_n ({}), got {}",
                    p.contact_threshold_n, p.stop_force_n
                ),
            ));
        }
        if p.repetitions == 0 {
            return Err(invalid("protocol.repetitions", "must be at least 1"));
        }

        let s = &self.safety;
        positive("safety.hard_force_limit_n", s.hard_force_limit_n)?;
        positive("safety.gauge_silence_ms", s.gauge_silence_ms)?;
        positive("safety.strain_silence_ms", s.strain_silence_ms)?;
        finite("safety.travel_min_mm", s.travel_min_mm)?;
        finite("safety.travel_max_mm", s.travel_max_mm)?;
        if s.hard_force_limit_n <= p.stop_force_n {
            return Err(invalid(
                "safety.hard_force_limit_n",
                format!(
                    "must exceed protocol.stop_force_n ({}), got {}",
                    p.stop_force_n, s.hard_force_limit_n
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
        positive(
            "virtual_rig.strain_rate_hz",
            self.virtual_rig.strain_rate_hz,
        )?;
        Ok(())
    }

    /// The protocol runner's parameters.
    pub fn protocol_params(&self) -> ProtocolParams {
        let p = &self.protocol;
        let s = &self.safety;
        ProtocolParams {
            approach_speed_mm_s: p.approach_speed_mm_s,
            return_speed_mm_s: p.return_speed_mm_s,
            stop_force_n: p.stop_force_n,
            contact_threshold_n: p.contact_threshold_n,
            repetitions: p.repetitions,
            start_position_mm: p.start_position_mm,
            max_approach_mm: p.max_approach_mm,
            return_tolerance_mm: p.return_tolerance_mm,
            settle_s: p.settle_s,
            hard_force_limit_n: s.hard_force_limit_n,
            gauge_silence_s: s.gauge_silence_ms * 1e-3,
            strain_silence_s: s.strain_silence_ms * 1e-3,
            travel_min_mm: s.travel_min_mm,
            travel_max_mm: s.travel_max_mm,
            return_after_abort: s.return_after_abort,
        }
    }
}

fn finite(key: &'static str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(invalid(key, format!("must be a finite number, got {v}")))
    }
}

fn positive(key: &'static str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("must be a positive number, got {v}")))
    }
}

fn non_negative(key: &'static str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(key, format!("must be zero or positive, got {v}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn examples_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples")
    }

    #[test]
    fn shipped_examples_load() {
        let v = Config::load(&examples_dir().join("virtual-rig.toml")).unwrap();
        assert_eq!(v.rig.kind, RigKind::Virtual);
        let h = Config::load(&examples_dir().join("hardware.toml")).unwrap();
        assert_eq!(h.rig.kind, RigKind::Hardware);
        assert_eq!(h.motor.baud, 57_600);
        assert_eq!(h.gauge.baud, 115_200);
        assert_eq!(h.protocol_params().stop_force_n, 0.10);
    }

    #[test]
    fn empty_file_is_the_paper_protocol() {
        let c = Config::parse("").unwrap();
        let p = c.protocol_params();
        assert_eq!(p.stop_force_n, 0.10);
        assert_eq!(p.contact_threshold_n, 0.01);
        assert_eq!(p.repetitions, 3);
    }

    fn key_of(text: &str) -> String {
        match Config::parse(text) {
            Err(ConfigError::Invalid { key, .. }) => key.to_string(),
            other => panic!("expected an invalid key, got {other:?}"),
        }
    }

    #[test]
    fn each_rule_names_its_key() {
        let cases = [
            ("[odisi]\naddress = \"localhost\"", "odisi.address"),
            ("[odisi]\nchannel = 9", "odisi.channel"),
            ("[odisi]\ncrc = \"md5\"", "odisi.crc"),
            ("[motor]\nbaud = 12345", "motor.baud"),
            ("[motor]\nid = 253", "motor.id"),
            ("[motor]\nlead_mm_per_rev = 0.0", "motor.lead_mm_per_rev"),
            (
                "[motor]\nprofile_acceleration = 0",
                "motor.profile_acceleration",
            ),
            ("[gauge]\npoll_hz = -1.0", "gauge.poll_hz"),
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
            (
                "[safety]\nhard_force_limit_n = 0.05",
                "safety.hard_force_limit_n",
            ),
            ("[safety]\ntravel_min_mm = 20.0", "safety.travel_min_mm"),
            ("[rig]\nkind = \"hardware\"", "motor.port"),
            (
                "[rig]\nkind = \"hardware\"\n[motor]\nport = \"/dev/ttyUSB0\"",
                "gauge.port",
            ),
        ];
        for (text, key) in cases {
            assert_eq!(key_of(text), key, "for {text:?}");
        }
    }

    #[test]
    fn unknown_and_mistyped_keys_are_refused_by_name() {
        let e = Config::parse("[protocol]\nstop_forse_n = 0.1").unwrap_err();
        assert!(e.to_string().contains("stop_forse_n"), "{e}");
        let e = Config::parse("[motor]\nbaud = \"fast\"").unwrap_err();
        assert!(e.to_string().contains("baud"), "{e}");
    }
}
