//! Bring-up of `record`: where the devices come from, connecting and looking at them, homing,
//! the motor poll task, and the estimator of `--infer`.

use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use rig_sim::TestId;
use tokio::sync::{mpsc, watch};

use super::RecordOptions;
use super::checks::startup_findings;
use crate::config::RigKind;
use crate::exit;
use crate::{estimate, messages, rig, sim_control};
use rig_sim::devices::VirtualRig;

/// The devices, connected.
pub(super) struct Devices {
    pub(super) odisi: odisi::Client,
    pub(super) strain: mpsc::Receiver<odisi::ClientEvent>,
    pub(super) motor: Arc<actuator::driver::Xm430>,
    pub(super) motor_rx: mpsc::Receiver<MotorPoll>,
    pub(super) motor_task: tokio::task::JoinHandle<()>,
    pub(super) gauge: gauge::GaugeHandle,
    pub(super) sim: SimLink,
    /// What the start-up checks found, when they were overridden.
    pub(super) startup_overridden: Option<String>,
    /// Newest frame of the configured channel (for live estimates).
    pub(super) newest: watch::Receiver<Option<Arc<odisi::Received>>>,
    /// Data values per frame of the first frame.
    pub(super) gauges: usize,
    /// Newest motor position, published for live estimates.
    pub(super) motor_position: watch::Sender<estimate::MotorReading>,
    /// The ROS 2 publisher (`--ros2`): estimates, and with `--ros2-streams` every device
    /// reading the recorder logs (strain, actuator state, force).
    pub(super) ros2: Option<crate::ros2::Ros2Handle>,
}

pub(super) enum SimLink {
    None,
    InProcess(Box<VirtualRig>),
    Remote(Box<sim_control::Client>),
}

impl SimLink {
    pub(super) fn local(&self) -> Option<&VirtualRig> {
        match self {
            SimLink::InProcess(v) => Some(v),
            _ => None,
        }
    }
    pub(super) fn is_virtual(&self) -> bool {
        !matches!(self, SimLink::None)
    }
    pub(super) async fn set_test(&mut self, test: TestId, repetition: u32) -> anyhow::Result<()> {
        match self {
            SimLink::None => Ok(()),
            SimLink::InProcess(v) => Ok(v.set_test(Some(test), repetition)?),
            SimLink::Remote(c) => {
                c.request(&sim_control::Request::SetTest {
                    test: test.to_string(),
                    repetition,
                })
                .await
            }
        }
    }
}

pub(super) enum MotorPoll {
    State(actuator::driver::ActuatorState),
    Alert { bits: u8 },
    Error(String),
}

pub(super) async fn connect(opts: &RecordOptions) -> anyhow::Result<Devices> {
    let cfg = &opts.config;
    let any_endpoint = opts.odisi.is_some() || opts.motor.is_some() || opts.gauge.is_some();
    let (sim, odisi_addr, motor_path, gauge_path) = if cfg.rig.kind == RigKind::Virtual
        && !any_endpoint
    {
        let vo = match &opts.virtual_rig {
            Some(vo) => vo.clone(),
            None => rig::virtual_rig_config(cfg)?,
        };
        let vr = VirtualRig::start(vo)
            .await
            .context("starting the virtual rig")?;
        let ep = vr.endpoints();
        tracing::info!(
            "virtual rig in-process: odisi {}, motor {}, gauge {} (seed {})",
            ep.odisi,
            ep.motor,
            ep.gauge,
            vr.seed()
        );
        let (a, m, g) = (ep.odisi.clone(), ep.motor.clone(), ep.gauge.clone());
        (SimLink::InProcess(Box::new(vr)), a, m, g)
    } else {
        let a = opts
            .odisi
            .clone()
            .unwrap_or_else(|| cfg.odisi.address.clone());
        let m = opts
            .motor
            .clone()
            .or_else(|| cfg.motor.port.clone())
            .ok_or_else(|| {
                exit::usage(anyhow::anyhow!(
                    "no motor port: set motor.port or pass --motor"
                ))
            })?;
        let g = opts
            .gauge
            .clone()
            .or_else(|| cfg.gauge.port.clone())
            .ok_or_else(|| {
                exit::usage(anyhow::anyhow!(
                    "no gauge port: set gauge.port or pass --gauge"
                ))
            })?;
        let sim = match &opts.sim_control {
                Some(c) => SimLink::Remote(Box::new(
                    sim_control::Client::connect(
                        c,
                        opts.sim_token.as_deref().ok_or_else(|| {
                            exit::usage(anyhow::anyhow!(
                                "--sim-control needs --sim-token (the `token` of clf-rig sim's endpoints line)"
                            ))
                        })?,
                        true,
                    )
                    .await
                    .with_context(|| {
                        format!("connecting to the virtual rig's control port {c}")
                    })?,
                )),
                None => SimLink::None,
            };
        (sim, a, m, g)
    };

    // Interrogator: lossless queue for the recording; it must be streaming before we go on.
    let mut ifc = rig::connect_interrogator(cfg, &odisi_addr, Some(rig::RECORDING_QUEUE)).await?;
    ifc.check_gauges(cfg)?;
    let strain = ifc
        .lossless
        .take()
        .ok_or_else(|| anyhow::anyhow!("the interrogator client has no lossless queue"))?;
    let client = ifc.client;
    let newest = ifc.newest;
    let gauges = ifc.gauges;

    // Motor: open and look, before anything is written.
    let motor = actuator::driver::Xm430::open(&motor_path, rig::motor_driver_config(cfg))
        .with_context(|| format!("opening the motor port {motor_path}"))?;
    // Look before touching: what the servo does now (bring-up turns torque off).
    let found = motor
        .inspect()
        .await
        .with_context(|| format!("reading XM430 id {} on {motor_path}", cfg.motor.id))?;

    // Gauge: identity, unit, settings check, first reading (not tared yet); then poll.
    let port = gauge::open_serial(&gauge_path, cfg.gauge.baud)
        .with_context(|| format!("opening the gauge port {gauge_path}"))?;
    let gcfg = gauge::DriverConfig {
        // Tared per test id, after the start-up checks have seen the untared reading.
        zero_on_connect: false,
        ..rig::gauge_driver_config(cfg)
    };
    let g = gauge::Gauge::connect(port, gcfg, Arc::new(gauge::SystemClock))
        .await
        .with_context(|| format!("connecting to the gauge on {gauge_path}"))?;
    tracing::info!("gauge {gauge_path}: {}", g.info().model);
    let preload_n = g.info().first_reading.as_ref().map(|r| r.force_n);

    let findings = startup_findings(
        cfg,
        &motor.config().screw,
        &found,
        preload_n,
        opts.home_ticks,
    );
    let startup_overridden = if findings.is_empty() {
        None
    } else {
        let text = findings.join("; ");
        if !opts.override_startup_checks {
            // Dropping the motor handle turns its torque off.
            drop(motor);
            return Err(exit::startup(anyhow::anyhow!(
                "start-up check refused homing and taring: {text}. Servo torque turned off; make the rig safe (unload the probe, stop whatever drives the servo) or pass --override-startup-checks"
            )));
        }
        tracing::warn!("start-up checks overridden (--override-startup-checks): {text}");
        Some(text)
    };
    if found.watchdog_expired() && findings.is_empty() {
        tracing::warn!(
            "the servo's Bus Watchdog had expired: its previous host went silent with torque on"
        );
    }

    // Motor: bring up (ping, model, mode, profile, torque on, Bus Watchdog) and home here.
    let motor = Arc::new(rig::home_motor(cfg, motor, &motor_path, opts.home_ticks).await?);
    let (mtx, motor_rx) = mpsc::channel(1024);
    let motor_task = tokio::spawn(poll_motor(motor.clone(), mtx));
    let gauge = g.spawn();

    Ok(Devices {
        odisi: client,
        strain,
        motor,
        motor_rx,
        motor_task,
        gauge,
        sim,
        startup_overridden,
        newest,
        gauges,
        motor_position: watch::Sender::new(None),
        ros2: None,
    })
}

/// The estimator of `record --infer`, after the bundle is checked against the stream (gauge
/// count, and the pitch when the metadata gives it).
pub(super) fn start_live(
    cascade: clf_infer::Cascade,
    opts: &RecordOptions,
    dev: &Devices,
    view: Option<live::LiveSender>,
) -> anyhow::Result<estimate::LiveEstimates> {
    let channel = opts.config.odisi.channel;
    let md = dev.odisi.metadata().borrow().clone();
    let (pitch, _) = messages::gauge_layout(md.as_deref(), channel);
    cascade.check_stream(dev.gauges, pitch).map_err(|e| {
        exit::usage(anyhow::anyhow!(
            "the model bundle does not fit channel {channel}: {e}"
        ))
    })?;
    if pitch.is_none() {
        tracing::warn!(
            "no gauge pitch in the metadata of channel {channel}: estimating with the gauge count checked, the pitch unchecked"
        );
    }
    tracing::info!(
        "live estimates with {} on channel {channel}, logged as /clf/estimate",
        cascade.manifest().name
    );
    estimate::LiveEstimates::start(
        cascade,
        dev.newest.clone(),
        dev.motor_position.subscribe(),
        crate::config::motor_poll_period(opts.config.motor.baud),
        opts.estimates.as_deref(),
        dev.ros2.clone(),
        estimate::ShapeSinkConfig {
            live: view,
            metadata: dev.odisi.metadata(),
            channel,
        },
        opts.warm_up,
    )
}

async fn poll_motor(motor: Arc<actuator::driver::Xm430>, tx: mpsc::Sender<MotorPoll>) {
    let period = crate::config::motor_poll_period(motor.config().baud);
    let mut iv = tokio::time::interval(period);
    iv.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        iv.tick().await;
        let msg = match motor.state().await {
            Ok(s) => MotorPoll::State(s),
            Err(actuator::driver::Error::HardwareAlert { bits, .. }) => MotorPoll::Alert { bits },
            Err(e) => MotorPoll::Error(e.to_string()),
        };
        let fatal = matches!(msg, MotorPoll::Alert { .. } | MotorPoll::Error(_));
        if tx.send(msg).await.is_err() {
            return;
        }
        if fatal {
            // Keep reporting at a slower pace: the runner already stopped.
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
}
