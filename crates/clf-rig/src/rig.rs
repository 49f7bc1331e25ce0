//! One rig description and one bring-up, used by `record`, `infer` and `sim`.
//!
//! The description is the configuration ([`Config`]): every command reads the same file
//! (`--config rig.toml`; without one, [`Config::default`]) and its flags only override values of
//! it, after which the whole is validated again ([`apply`]), so a flag meets the same bounds as
//! the file. Each driver's settings come from here, never from a driver crate's defaults:
//! [`screw`], [`travel`], [`motor_driver_config`], [`gauge_driver_config`],
//! [`odisi_client_config`] and, for the virtual rig, [`virtual_rig_config`].
//!
//! Bring-up shared by the commands lives here too: [`connect_interrogator`] (connect and wait
//! for the first frame; [`Interrogator::check_gauges`] against the configuration) and
//! [`open_motor_read_only`] (ping only: `infer` never commands the servo). `record`'s own
//! bring-up (look at the servo and the gauge before touching them, start-up checks, then
//! homing and taring) builds on [`motor_driver_config`] and [`gauge_driver_config`].

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use rig_sim::RigParams;
use rig_sim::devices::VirtualRigConfig;
use rig_sim::servo::CurrentModel;
use tokio::sync::{mpsc, watch};

use crate::config::Config;
use crate::exit;

/// The configuration of `path`, or the built-in one without a path; a refusal is a usage
/// error (exit 2) naming the key.
pub fn load(path: Option<&Path>) -> anyhow::Result<Config> {
    match path {
        Some(p) => Config::load(p).map_err(exit::usage),
        None => Ok(Config::default()),
    }
}

/// Apply a command's overrides to the configuration and check the result as a whole.
pub fn apply(mut config: Config, edit: impl FnOnce(&mut Config)) -> anyhow::Result<Config> {
    edit(&mut config);
    config.validate().map_err(exit::usage)?;
    Ok(config)
}

/// The ball screw of `motor.lead_mm_per_rev` and `motor.direction`.
pub fn screw(config: &Config) -> actuator::units::BallScrew {
    actuator::units::BallScrew {
        lead_mm_per_rev: config.motor.lead_mm_per_rev,
        direction: config.motor.direction,
    }
}

/// The software travel limits of `[safety]`.
pub fn travel(config: &Config) -> actuator::driver::TravelLimits {
    actuator::driver::TravelLimits {
        min_mm: config.safety.travel_min_mm,
        max_mm: config.safety.travel_max_mm,
    }
}

/// The XM430 driver's settings: id, baud, profile acceleration, screw and travel limits.
pub fn motor_driver_config(config: &Config) -> actuator::driver::DriverConfig {
    actuator::driver::DriverConfig {
        id: config.motor.id,
        baud: config.motor.baud,
        profile_acceleration: config.motor.profile_acceleration,
        screw: screw(config),
        travel: travel(config),
        bus_watchdog: (config.motor.bus_watchdog_ms > 0)
            .then(|| Duration::from_millis(u64::from(config.motor.bus_watchdog_ms))),
        ..actuator::driver::DriverConfig::default()
    }
}

/// The gauge driver's settings (the probe is pushed into the gauge: compression).
pub fn gauge_driver_config(config: &Config) -> gauge::DriverConfig {
    let g = &config.gauge;
    gauge::DriverConfig {
        poll: if g.poll_hz > 0.0 {
            gauge::PollRate::Hz(g.poll_hz)
        } else {
            gauge::PollRate::AsFastAsPossible
        },
        reply_timeout: Duration::from_millis(g.reply_timeout_ms),
        polarity: gauge::Polarity {
            gauge: g.polarity,
            push: gauge::PushLoads::Compression,
        },
        zero_on_connect: g.zero_on_start,
        ..gauge::DriverConfig::default()
    }
}

/// The OMSP client's settings: `odisi.crc`, `odisi.stall_timeout_s`, and a lossless queue of `lossless` events for a
/// recording (`None`: newest-only, as `infer` alone uses it).
pub fn odisi_client_config(config: &Config, lossless: Option<usize>) -> odisi::ClientConfig {
    odisi::ClientConfig {
        decoder: odisi::DecoderConfig {
            crc_mode: config.odisi.crc,
            ..odisi::DecoderConfig::default()
        },
        lossless_capacity: lossless,
        // Bounded (0.1 – 600 s) by the configuration's check.
        stall_timeout: Duration::from_secs_f64(config.odisi.stall_timeout_s),
        ..odisi::ClientConfig::default()
    }
}

/// Events the recorder's lossless interrogator queue holds (about 10 min at 100 Hz).
pub const RECORDING_QUEUE: usize = 65_536;

/// The virtual rig for a rig configuration: the `[virtual_rig]` seed and strain rate, the servo
/// at `motor.baud` on a ball screw of `motor.lead_mm_per_rev`, the gauge's line at
/// `gauge.baud`, the interrogator on any free port of 127.0.0.1, no obstacle at start.
///
/// Beyond rig-sim's defaults: the strain stream has no sequence gaps of its own (gaps are
/// injected on the interrogator's handle), the gauge replies after 1 ms, imitates its line to
/// the microsecond on its own thread and draws its noise from the rig's seed, the probe
/// compliance is the rig model's own, and the servo's load current is the tendon torque
/// through the XM430-W350's torque constant (about 1.3 N·m/A at 12 V: 4.1 N·m stall at 2.3 A,
/// read off the e-manual's performance graph, an estimate) with no no-load part.
pub fn virtual_rig_config(config: &Config) -> anyhow::Result<VirtualRigConfig> {
    let params = rig_params(config);
    let compliance = params.probe.compliance_mm_per_n;
    let seed = config.virtual_rig.seed;
    let gauge_model = params.gauge.clone();
    let mut vr = VirtualRigConfig {
        params,
        seed,
        odisi_bind: std::net::SocketAddr::from(([127, 0, 0, 1], 0)),
        strain_rate_hz: config.virtual_rig.strain_rate_hz,
        test: None,
        // The rig model's gauge reading model (noise, filter, resolution), as the batch mode
        // uses it; the link and its timing from the configuration.
        gauge: gauge_model.sim_config(gauge::sim::SimConfig {
            wire: Some(gauge::sim::WireModel {
                baud: config.gauge.baud,
            }),
            precise_timing: true,
            reply_latency: Duration::from_millis(1),
            seed,
            // The rig model's probe compliance (the virtual rig takes it from the gauge).
            stiffness_n_per_mm: if compliance > 0.0 {
                1.0 / compliance
            } else {
                0.0
            },
            ..gauge::sim::SimConfig::default()
        }),
        current: CurrentModel {
            no_load_ma: 0.0,
            torque_constant_nm_per_a: 1.3,
            efficiency: 1.0,
            lead_mm_per_rev: config.motor.lead_mm_per_rev,
        },
        missed_frames: false,
        gauge_thread: true,
        ..VirtualRigConfig::default()
    };
    vr.set_motor_baud(config.motor.baud)?;
    Ok(vr)
}

/// The virtual rig's model for this configuration: the default rig with the configuration's
/// ball-screw lead, its protocol ([`Config::protocol_params`]) and, for the batch mode, the
/// recorder's servo poll rate and Profile Acceleration. The in-process virtual rig runs it in
/// real time; `rig_sim::run_test` on it runs the same protocol in simulated time.
pub fn rig_params(config: &Config) -> RigParams {
    let mut params = RigParams::default();
    params.tendon.screw_lead_mm_per_rev = config.motor.lead_mm_per_rev;
    params.protocol = config.protocol_params();
    params.batch.servo_poll_hz =
        1.0 / crate::config::motor_poll_period(config.motor.baud).as_secs_f64();
    params.batch.profile_acceleration = config.motor.profile_acceleration;
    params
}

/// A connected interrogator.
pub struct Interrogator {
    pub client: odisi::Client,
    /// The lossless queue, when one was asked for.
    pub lossless: Option<mpsc::Receiver<odisi::ClientEvent>>,
    /// Newest-only frames of `odisi.channel`.
    pub newest: watch::Receiver<Option<Arc<odisi::Received>>>,
    /// Data values per frame of the first frame.
    pub gauges: usize,
}

/// Connect to the interrogator at `addr` on `odisi.channel` and wait (up to
/// `odisi.connect_timeout_s`) for its first frame.
pub async fn connect_interrogator(
    config: &Config,
    addr: &str,
    lossless: Option<usize>,
) -> anyhow::Result<Interrogator> {
    let channel = config.odisi.channel;
    let mut client = odisi::Client::connect(addr, odisi_client_config(config, lossless));
    let lossless = match lossless {
        Some(_) => Some(
            client
                .take_lossless()
                .ok_or_else(|| anyhow::anyhow!("the interrogator client has no lossless queue"))?,
        ),
        None => None,
    };
    let mut newest = client
        .newest(channel)
        .ok_or_else(|| exit::usage(anyhow::anyhow!("odisi.channel {channel} has no stream")))?;
    let timeout = Duration::from_secs_f64(config.odisi.connect_timeout_s);
    let gauges = match tokio::time::timeout(timeout, newest.wait_for(Option::is_some)).await {
        Ok(Ok(m)) => m.as_ref().map_or(0, |m| m.measurement.data.len()),
        Ok(Err(_)) => anyhow::bail!("the OMSP client of {addr} ended before a frame arrived"),
        Err(_) => anyhow::bail!(
            "no strain frame on channel {channel} from {addr} within {:.1} s (is the interrogator streaming, and is it the right channel?)",
            timeout.as_secs_f64()
        ),
    };
    tracing::info!("interrogator {addr}: channel {channel} streaming {gauges} gauges");
    Ok(Interrogator {
        client,
        lossless,
        newest,
        gauges,
    })
}

impl Interrogator {
    /// Refuse a stream with fewer gauges than `odisi.first_gauge + odisi.gauge_count`.
    pub fn check_gauges(&self, config: &Config) -> anyhow::Result<()> {
        let o = &config.odisi;
        if self.gauges < o.first_gauge + o.gauge_count {
            anyhow::bail!(
                "interrogator channel {} streams {} gauges; the configuration needs {} from gauge {}",
                o.channel,
                self.gauges,
                o.gauge_count,
                o.first_gauge
            );
        }
        Ok(())
    }
}

/// Bring up an opened servo (torque on, Bus Watchdog armed) and set its home: `home_ticks`, or
/// its present position.
pub async fn home_motor(
    config: &Config,
    mut motor: actuator::driver::Xm430,
    path: &str,
    home_ticks: Option<i64>,
) -> anyhow::Result<actuator::driver::Xm430> {
    let ping = motor
        .bring_up()
        .await
        .with_context(|| format!("bringing up XM430 id {} on {path}", config.motor.id))?;
    let home = match home_ticks {
        Some(t) => {
            motor.set_home_ticks(t);
            t
        }
        None => i64::from(motor.set_home_here().await.context("homing the motor")?),
    };
    tracing::info!(
        "motor {path}: model {} firmware {}, home at {home} ticks",
        ping.model_number,
        ping.firmware
    );
    Ok(motor)
}

/// Open the servo at `path` read-only: one ping, no write (its torque is never enabled).
pub async fn open_motor_read_only(
    config: &Config,
    path: &str,
) -> anyhow::Result<actuator::driver::Xm430> {
    let m = &config.motor;
    let driver = actuator::driver::Xm430::open(path, motor_driver_config(config))
        .with_context(|| format!("opening the servo on {path}"))?;
    let ping = driver
        .ping()
        .await
        .with_context(|| format!("servo id {} on {path} at {} baud", m.id, m.baud))?;
    tracing::info!(
        "servo id {} (model {}, firmware {}) on {path}: read-only",
        m.id,
        ping.model_number,
        ping.firmware
    );
    Ok(driver)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_driver_setting_comes_from_the_configuration() {
        let mut c = Config::default();
        c.motor.lead_mm_per_rev = 3.0;
        c.motor.direction = actuator::units::Direction::Reversed;
        c.motor.id = 7;
        c.motor.baud = 1_000_000;
        c.safety.travel_min_mm = -2.0;
        c.safety.travel_max_mm = 15.0;
        c.motor.bus_watchdog_ms = 300;
        c.odisi.crc = odisi::CrcMode::Off;
        c.gauge.baud = 38_400;
        c.gauge.polarity = gauge::GaugeSign::TensionPositive;
        let d = motor_driver_config(&c);
        assert_eq!(d.screw.lead_mm_per_rev, 3.0);
        assert_eq!(d.screw.direction, actuator::units::Direction::Reversed);
        assert_eq!((d.id, d.baud), (7, 1_000_000));
        assert_eq!((d.travel.min_mm, d.travel.max_mm), (-2.0, 15.0));
        assert_eq!(d.bus_watchdog, Some(Duration::from_millis(300)));
        assert_eq!(
            odisi_client_config(&c, None).decoder.crc_mode,
            odisi::CrcMode::Off
        );
        assert_eq!(
            gauge_driver_config(&c).polarity.gauge,
            gauge::GaugeSign::TensionPositive
        );
        let v = virtual_rig_config(&c).unwrap();
        assert_eq!(v.params.tendon.screw_lead_mm_per_rev, 3.0);
        assert_eq!(v.current.lead_mm_per_rev, 3.0);
        assert_eq!(v.gauge.wire.map(|w| w.baud), Some(38_400));
        assert_eq!(v.motor.baud_code, 3);
    }

    #[test]
    fn overrides_meet_the_same_bounds_as_the_file() {
        let e = apply(Config::default(), |c| c.motor.lead_mm_per_rev = 500.0).unwrap_err();
        assert!(format!("{e:#}").contains("motor.lead_mm_per_rev"), "{e:#}");
        let c = apply(Config::default(), |c| c.odisi.channel = 3).unwrap();
        assert_eq!(c.odisi.channel, 3);
    }
}
