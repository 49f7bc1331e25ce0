//! `clf-rig record`: connect and check all devices, home and zero, then run the protocol
//! ([`experiment::Runner`]) per test id, carrying out its actions on the devices and logging
//! every stream at its native rate to one MCAP per test id.
//!
//! # Where the devices come from
//! - `rig.kind = "hardware"`: the configured endpoints, or `--odisi`, `--motor`, `--gauge`.
//! - `rig.kind = "virtual"` and none of those flags: the virtual rig is started **in-process**
//!   ([`rig_sim::devices::VirtualRig`], configured by [`crate::rig::virtual_rig_config`]);
//!   the obstacle is moved by the recorder itself and `/sim/truth` and
//!   `/mocap/markers` are logged from it.
//! - `rig.kind = "virtual"` with the endpoints of a `clf-rig sim` started by hand: pass its
//!   `--odisi`, `--motor`, `--gauge` and `--sim-control` (all four are in the line it prints); the
//!   obstacle is moved and truth and markers are read over the control channel. Without
//!   `--sim-control` the run is treated like hardware (the operator is prompted).
//!
//! # The stop path
//! Every gauge reading goes to the runner before it is logged; a `Stop` action is carried out at
//! once as a single Goal Position write of the newest polled position (no extra read), so the
//! latency from the gauge reply to the stop on the servo's wire is the wait for at most one
//! servo transaction in flight plus the write itself. The recorder measures it for every stop:
//! reply → command issued on the host and, on the in-process virtual rig, reply → packet complete
//! on the servo's side of the wire (`stop_latency` in the summary line and the `stop` events).
//!
//! # Start-up checks
//! Before homing (home = the present position, or `--home-ticks`) and taring, `record` looks at
//! what it was handed and refuses (exit 4, naming the reading) a gauge that reads more than
//! `startup_checks.preload_n` before taring, a servo that is moving, one holding torque with its
//! goal more than `startup_checks.goal_tolerance_mm` from its position, a hardware error, and,
//! with `--home-ticks`, a servo outside the travel limits or away from the start position; an
//! expired Bus Watchdog (the previous host died with torque on) is named as well. On refusal the servo's
//! torque is turned off. `--override-startup-checks` goes on anyway, with a warning and a
//! `startup_checks_overridden` entry in each file's metadata.
//!
//! # Motion
//! The approach advances in short steps (see [`experiment::Runner`]): each goal is at most
//! [`Config::approach_lead_s`] of travel ahead of the servo, written with its speed in one
//! packet. Bring-up arms the servo's Bus Watchdog (`motor.bus_watchdog_ms`), so a recorder that
//! dies leaves a servo that stops by itself.
//!
//! # Interlocks
//! The runner's interlocks (force limit, gauge silent, strain lost, servo fault, travel limit,
//! device errors, operator stop) all stop first. The recorder adds two device checks: the gauge
//! driver's health `Stuck` or `Stopped`, and a motor command or poll that fails, become device
//! errors. Ctrl-C or SIGTERM is an operator stop: stop, return to the start position, finish the
//! file; a second one during the return turns the torque off.
//!
//! After the run the file gets a `clf_rig_outcome` metadata record (`outcome`, `reason`,
//! `repetitions`, peak forces, stop latencies, `interrogator_defects` by name) and the last `/protocol/event` says why it ended.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use recording::{RecordingInfo, RecordingWriter, WriterOptions};
use rig_sim::TestId;
use tokio::sync::{mpsc, watch};

use crate::cli::RecordArgs;
use crate::config::{Config, RigKind};
use crate::exit;
use crate::signals::OperatorSignals;
use crate::writer::{self, WriterHandle};
use crate::{estimate, messages, rig, sim_control};
use experiment::{
    Action, Device, EventKind, Input, Outcome, Phase, ProtocolEvent, Runner, StopCause, StopReason,
};
use odisi::system_now_ns as now_ns;
use rig_sim::devices::{VirtualRig, VirtualRigConfig};
use rig_sim::wire_tap::GoalWrite;

/// What to record, with everything the command line can set.
pub struct RecordOptions {
    pub config: Config,
    pub config_path: Option<PathBuf>,
    pub tests: Vec<TestId>,
    pub out_dir: PathBuf,
    pub odisi: Option<String>,
    pub motor: Option<String>,
    pub gauge: Option<String>,
    pub sim_control: Option<String>,
    /// The control token `clf-rig sim` printed (required with `sim_control`).
    pub sim_token: Option<String>,
    pub quiet: bool,
    pub overwrite: bool,
    /// Model bundle to estimate with while recording (`--infer`): every estimate is logged as
    /// `/clf/estimate` in the file being written.
    pub infer: Option<PathBuf>,
    /// With `infer`: also one JSON line per estimate to this file (`--estimates`).
    pub estimates: Option<PathBuf>,
    /// With `infer`: publish the estimates on the ROS 2 graph (`--ros2`).
    pub ros2: crate::cli::Ros2Args,
    /// Called on every protocol event with the in-process virtual rig (if any); returning
    /// `true` is an operator stop. Tests inject simulator faults here.
    pub on_event: Option<EventHook>,
    /// Options for the in-process virtual rig (default:
    /// [`crate::rig::virtual_rig_config`] of the configuration).
    pub virtual_rig: Option<VirtualRigConfig>,
    /// Go on when the start-up checks refuse (logged).
    pub override_startup_checks: bool,
    /// Present Position of the rig's home, ticks (`None`: home is where the servo stands).
    pub home_ticks: Option<i64>,
}

/// See [`RecordOptions::on_event`].
pub type EventHook = Box<dyn FnMut(&ProtocolEvent, Option<&VirtualRig>) -> bool + Send>;

/// How one test id went.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TestReport {
    pub test_id: String,
    pub path: PathBuf,
    pub completed: bool,
    /// `completed`, or the interlock kind (`gauge-silent`, `operator-stop`, ...).
    pub outcome: String,
    pub detail: String,
    pub repetitions: usize,
    pub peak_force_n: Vec<f64>,
    pub returned_position_mm: Vec<f64>,
    pub final_position_mm: Option<f64>,
    pub stop_latency: Vec<StopLatency>,
    pub strain_frames: u64,
    pub strain_sequence_gaps: u64,
    pub gauge_readings: u64,
    pub actuator_states: u64,
    pub truth_samples: u64,
    pub dropped: u64,
    /// `/clf/estimate` messages logged (`--infer`; `null` without).
    pub estimates: Option<u64>,
    /// The interrogator stream's defects over the run (the decoder's non-zero defect counters
    /// by name, e.g. `metadata dropped for its layout`; empty when the stream was clean).
    pub interrogator_defects: BTreeMap<String, u64>,
    /// The interlock that ended the run, if one did.
    #[serde(skip)]
    pub stopped_by: Option<StopReason>,
}

/// One measured stop.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct StopLatency {
    /// Gauge reply (host receive time) → stop command handed to the servo's port task, ms.
    pub reply_to_command_ms: f64,
    /// Gauge reply → stop packet complete on the servo's side of the wire (in-process virtual
    /// rig only), ms.
    pub reply_to_wire_ms: Option<f64>,
    /// Gauge reply → the servo acknowledged the write, ms.
    pub reply_to_ack_ms: f64,
}

/// The rig `record` drives: the configuration of `--config` (endpoint flags choose devices,
/// they change no value of it).
pub fn rig_config(args: &RecordArgs) -> anyhow::Result<Config> {
    rig::load(Some(&args.config))
}

pub fn run(args: RecordArgs) -> anyhow::Result<ExitCode> {
    if args.ros2.ros2 && args.infer.is_none() {
        return Err(exit::usage(anyhow::anyhow!(
            "--ros2 publishes the live estimates: it needs --infer MODEL"
        )));
    }
    if args.ros2.ros2_streams {
        return Err(exit::usage(anyhow::anyhow!(
            "--ros2-streams is not available with record yet (record --infer --ros2 publishes the estimates; infer --ros2 --ros2-streams publishes the strain frames)"
        )));
    }
    let config = rig_config(&args)?;
    let tests = if args.all {
        TestId::all()
    } else {
        args.tests
            .iter()
            .map(|t| {
                t.parse::<TestId>()
                    .map_err(|e| exit::usage(anyhow::anyhow!("--test {t}: {e}")))
            })
            .collect::<anyhow::Result<Vec<_>>>()?
    };
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| config.output.dir.clone());
    let opts = RecordOptions {
        config,
        config_path: Some(args.config.clone()),
        tests,
        out_dir,
        odisi: args.odisi,
        motor: args.motor,
        gauge: args.gauge,
        sim_control: args.sim_control,
        sim_token: args.sim_token,
        quiet: args.quiet,
        overwrite: args.force,
        infer: args.infer,
        estimates: args.estimates,
        ros2: args.ros2,
        on_event: None,
        virtual_rig: None,
        override_startup_checks: args.override_startup_checks,
        home_ticks: args.home_ticks,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let reports = rt.block_on(record(opts))?;
    let code = if reports.iter().all(|r| r.completed) {
        exit::OK
    } else if reports
        .iter()
        .any(|r| matches!(r.stopped_by, Some(StopReason::Operator)))
    {
        exit::OPERATOR
    } else {
        exit::INTERLOCK
    };
    Ok(exit::code(code))
}

/// The devices, connected.
struct Devices {
    odisi: odisi::Client,
    strain: mpsc::Receiver<odisi::ClientEvent>,
    motor: Arc<actuator::driver::Xm430>,
    motor_rx: mpsc::Receiver<MotorPoll>,
    motor_task: tokio::task::JoinHandle<()>,
    gauge: gauge::GaugeHandle,
    sim: SimLink,
    /// What the start-up checks found, when they were overridden.
    startup_overridden: Option<String>,
    /// Newest frame of the configured channel (for live estimates).
    newest: watch::Receiver<Option<Arc<odisi::Received>>>,
    /// Data values per frame of the first frame.
    gauges: usize,
    /// Newest motor position, published for live estimates.
    motor_position: watch::Sender<estimate::MotorReading>,
}

enum SimLink {
    None,
    InProcess(Box<VirtualRig>),
    Remote(Box<sim_control::Client>),
}

impl SimLink {
    fn local(&self) -> Option<&VirtualRig> {
        match self {
            SimLink::InProcess(v) => Some(v),
            _ => None,
        }
    }
    fn is_virtual(&self) -> bool {
        !matches!(self, SimLink::None)
    }
    async fn set_test(&mut self, test: TestId, repetition: u32) -> anyhow::Result<()> {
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

enum MotorPoll {
    State(actuator::driver::ActuatorState),
    Alert { bits: u8 },
    Error(String),
}

/// Record every test id of `opts` in turn. Stops the sequence after an interlock.
pub async fn record(mut opts: RecordOptions) -> anyhow::Result<Vec<TestReport>> {
    std::fs::create_dir_all(&opts.out_dir)
        .with_context(|| format!("creating {}", opts.out_dir.display()))?;
    for t in &opts.tests {
        let p = opts.out_dir.join(format!("{t}.mcap"));
        if p.exists() && !opts.overwrite {
            return Err(exit::usage(anyhow::anyhow!(
                "{} exists (pass --force to overwrite)",
                p.display()
            )));
        }
    }
    // A bundle that is refused stops the run before any device is touched.
    let cascade = opts
        .infer
        .as_deref()
        .map(estimate::load_cascade)
        .transpose()?;
    let mut signals = OperatorSignals::listen().context("installing the Ctrl-C handler")?;
    let mut dev = connect(&opts).await?;
    let live = match cascade {
        Some(c) => Some(start_live(c, &opts, &dev)?),
        None => None,
    };
    let mut reports = Vec::new();
    let tests = opts.tests.clone();
    for (i, test) in tests.iter().enumerate() {
        if !dev.sim.is_virtual() {
            prompt_operator(*test, i, tests.len()).await?;
        }
        let report = run_test(&mut opts, &mut dev, *test, &mut signals, live.as_ref()).await?;
        let stop = !report.completed;
        print_summary(&report, opts.quiet)?;
        reports.push(report);
        if stop {
            break;
        }
    }
    // Torque off first: the motor is left without drive (and its Bus Watchdog idle) before the
    // poll that feeds the watchdog ends.
    if let Err(e) = dev.motor.torque_off().await {
        tracing::warn!("motor torque-off at the end failed: {e}");
    }
    drop(signals);
    if let Some(l) = live {
        tracing::info!("{}", l.finish().text());
    }
    dev.motor_task.abort();
    let _ = dev.gauge.stop().await;
    dev.odisi.shutdown();
    if let Ok(m) = Arc::try_unwrap(dev.motor)
        && let Err(e) = m.shutdown().await
    {
        tracing::warn!("motor torque-off at the end failed: {e}");
    }
    Ok(reports)
}

fn print_summary(r: &TestReport, quiet: bool) -> anyhow::Result<()> {
    use std::io::Write;
    if !quiet {
        tracing::info!(
            "{}: {} ({} repetitions, peaks {:?} N) -> {}",
            r.test_id,
            r.outcome,
            r.repetitions,
            r.peak_force_n,
            r.path.display()
        );
    }
    writeln!(std::io::stdout(), "{}", serde_json::to_string(r)?)?;
    Ok(())
}

async fn prompt_operator(test: TestId, i: usize, n: usize) -> anyhow::Result<()> {
    let side = match test.side() {
        rig_sim::Side::Convex => "cv (toward the fiber)",
        rig_sim::Side::Concave => "cc (away from the fiber)",
    };
    eprintln!(
        "[{}/{}] {test}: place the gauge probe at jig location {} on side {side}, probe free, then press Enter",
        i + 1,
        n,
        test.location()
    );
    let line = tokio::task::spawn_blocking(|| {
        let mut s = String::new();
        std::io::stdin().read_line(&mut s).map(|n| (n, s))
    })
    .await??;
    if line.0 == 0 {
        anyhow::bail!("stdin closed while waiting for the operator to place the gauge for {test}");
    }
    Ok(())
}

async fn connect(opts: &RecordOptions) -> anyhow::Result<Devices> {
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
    })
}

/// The estimator of `record --infer`, after the bundle is checked against the stream (gauge
/// count, and the pitch when the metadata gives it).
fn start_live(
    cascade: clf_infer::Cascade,
    opts: &RecordOptions,
    dev: &Devices,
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
    let ros2 = crate::ros2::start(&opts.ros2)?;
    estimate::LiveEstimates::start(
        cascade,
        dev.newest.clone(),
        dev.motor_position.subscribe(),
        crate::config::motor_poll_period(opts.config.motor.baud),
        opts.estimates.as_deref(),
        ros2,
    )
}

/// What the start-up checks object to, each naming its reading (empty: all clear).
fn startup_findings(
    cfg: &Config,
    screw: &actuator::units::BallScrew,
    found: &actuator::driver::ServoCondition,
    preload_n: Option<f64>,
    home_ticks: Option<i64>,
) -> Vec<String> {
    let s = &cfg.startup_checks;
    let mut out = Vec::new();
    match preload_n {
        Some(f) if f.is_nan() || f.abs() > s.preload_n => out.push(format!(
            "gauge reads {f:.4} N before taring, more than startup_checks.preload_n ({} N): the probe is loaded",
            s.preload_n
        )),
        Some(_) => {}
        None => out.push("gauge gave no first reading".to_string()),
    }
    let offset_mm = screw
        .ticks_to_mm(i64::from(found.goal_ticks) - i64::from(found.present_ticks))
        .abs();
    if found.moving {
        out.push(format!(
            "servo is moving (Present Position {} ticks, Goal Position {} ticks)",
            found.present_ticks, found.goal_ticks
        ));
    } else if found.torque_enabled && (offset_mm.is_nan() || offset_mm > s.goal_tolerance_mm) {
        out.push(format!(
            "servo holds torque with its goal {offset_mm:.3} mm from its position, more than startup_checks.goal_tolerance_mm ({} mm)",
            s.goal_tolerance_mm
        ));
    }
    if let Some(home) = home_ticks {
        let mm = screw.ticks_to_mm(i64::from(found.present_ticks) - home);
        let (lo, hi) = (cfg.safety.travel_min_mm, cfg.safety.travel_max_mm);
        let (start, tol) = (
            cfg.protocol.start_position_mm,
            cfg.protocol.return_tolerance_mm,
        );
        if !(lo..=hi).contains(&mm) {
            out.push(format!(
                "servo at {mm:.3} mm from home (--home-ticks {home}) is outside the travel limits [{lo}, {hi}] mm"
            ));
        } else if (mm - start).abs() > tol {
            out.push(format!(
                "servo at {mm:.3} mm from home (--home-ticks {home}) is not at the start position {start} mm (protocol.return_tolerance_mm {tol})"
            ));
        }
    }
    if found.hardware_error != 0 {
        out.push(format!(
            "servo reports hardware error status 0x{:02X}",
            found.hardware_error
        ));
    }
    if found.watchdog_expired() && !out.is_empty() {
        out.push(
            "the servo's Bus Watchdog had expired: its previous host went silent with torque on"
                .to_string(),
        );
    }
    out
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

/// The recorder's state for one test id.
struct Run<'a> {
    test: TestId,
    runner: Runner,
    dev: &'a mut Devices,
    out: WriterHandle,
    dropped: u64,
    last_ticks: Option<i32>,
    last_position_mm: Option<f64>,
    pending: VecDeque<Input>,
    stop_latency: Vec<StopLatency>,
    outcome: Option<Outcome>,
    on_event: Option<&'a mut EventHook>,
    operator_stop_requested: bool,
    strain_channel: u8,
    last_strain_seq: Option<u32>,
    strain_frames: u64,
    strain_gaps: u64,
    gauge_readings: u64,
    actuator_states: u64,
    truth_samples: u64,
    strain_times: VecDeque<u64>,
    stale_goal_writes: usize,
}

impl Run<'_> {
    /// Queue the interrogator's metadata (written when it changed).
    fn odisi_metadata(&mut self, host_time_ns: u64, json: &str) {
        if !self.out.odisi_metadata(host_time_ns, json) {
            self.dropped += 1;
        }
    }

    /// Queue a message for the file; a full queue drops it and counts it in `dropped`.
    fn send(&mut self, m: impl Into<recording::AnyMessage>) {
        if !self.out.send(m) {
            self.dropped += 1;
        }
    }

    async fn execute(&mut self, actions: Vec<Action>, trigger_ns: Option<u64>) {
        for a in actions {
            match a {
                Action::Stop { cause } => {
                    let t_cmd = now_ns();
                    let r = match self.last_ticks {
                        Some(t) => self
                            .dev
                            .motor
                            .write_item(&actuator::control_table::GOAL_POSITION, i64::from(t))
                            .await
                            .map(|()| t),
                        None => self.dev.motor.stop().await,
                    };
                    let t_ack = now_ns();
                    let ticks = r.as_ref().ok().copied().unwrap_or_default();
                    if let Some(trig) = trigger_ns
                        && matches!(cause, StopCause::StopForce { .. })
                    {
                        let wire = self.wire_time_of(ticks, t_cmd);
                        self.stop_latency.push(StopLatency {
                            reply_to_command_ms: ms(t_cmd, trig),
                            reply_to_wire_ms: wire.map(|w| ms(w, trig)),
                            reply_to_ack_ms: ms(t_ack, trig),
                        });
                    }
                    self.send(recording::ActuatorCommand {
                        host_time_ns: t_cmd,
                        kind: recording::CommandKind::Stop,
                        goal_position_mm: self.last_position_mm.unwrap_or(f64::NAN),
                        goal_ticks: ticks,
                        profile_velocity_mm_s: 0.0,
                        reason: cause.to_string(),
                    });
                    if let Err(e) = r {
                        tracing::error!("stop command failed: {e}");
                        self.pending.push_back(Input::DeviceError {
                            now_ns: now_ns(),
                            device: Device::Motor,
                            message: format!("stop failed: {e}"),
                        });
                    }
                }
                Action::MoveTo {
                    position_mm,
                    speed_mm_s,
                    why,
                } => {
                    let t = now_ns();
                    let r = self.move_to(position_mm, speed_mm_s).await;
                    self.send(recording::ActuatorCommand {
                        host_time_ns: t,
                        kind: recording::CommandKind::GoalPosition,
                        goal_position_mm: position_mm,
                        goal_ticks: *r.as_ref().unwrap_or(&0),
                        profile_velocity_mm_s: speed_mm_s,
                        reason: why.to_string(),
                    });
                    if let Err(e) = r {
                        tracing::error!("move to {position_mm:.3} mm failed: {e}");
                        self.pending.push_back(Input::DeviceError {
                            now_ns: now_ns(),
                            device: Device::Motor,
                            message: format!("move to {position_mm:.3} mm ({why}) failed: {e}"),
                        });
                    }
                }
                Action::TorqueOff { cause } => {
                    let t = now_ns();
                    let r = self.dev.motor.torque_off().await;
                    self.send(recording::ActuatorCommand {
                        host_time_ns: t,
                        kind: recording::CommandKind::TorqueOff,
                        goal_position_mm: f64::NAN,
                        goal_ticks: 0,
                        profile_velocity_mm_s: 0.0,
                        reason: format!("torque off: {cause}"),
                    });
                    if let Err(e) = r {
                        // A faulted servo has turned its torque off already.
                        tracing::warn!("torque off: {e}");
                    }
                }
                Action::Event(e) => self.event(e).await,
                Action::Finished(o) => self.outcome = Some(o),
            }
        }
    }

    fn wire_time_of(&mut self, ticks: i32, after_ns: u64) -> Option<u64> {
        let v = self.dev.sim.local()?;
        // The stop write reaches the servo within a few ms; the tap records it.
        let writes: Vec<GoalWrite> = v.take_goal_writes();
        self.stale_goal_writes += writes.len();
        writes
            .iter()
            .find(|w| w.ticks == ticks && w.wire_time_ns + 1_000_000 >= after_ns)
            .map(|w| w.wire_time_ns)
    }

    async fn move_to(&self, position_mm: f64, speed_mm_s: f64) -> anyhow::Result<i32> {
        let screw = self.dev.motor.config().screw;
        let units = (screw.mm_s_to_rpm(speed_mm_s) / 0.229)
            .round()
            .clamp(1.0, 32_767.0);
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // clamped above
        let units = units as u32;
        // Speed and goal in one write: each approach step costs one packet.
        Ok(self.dev.motor.move_to_mm_at(position_mm, units).await?)
    }

    async fn event(&mut self, e: ProtocolEvent) {
        use recording::EventKind as K;
        let kind = match &e.kind {
            EventKind::Phase(Phase::Settling) => K::TestStart,
            EventKind::Phase(_) => K::Phase,
            EventKind::StopForce { .. } => K::Stop,
            EventKind::Peak { .. } | EventKind::Finished(Outcome::Completed { .. }) => K::TestEnd,
            EventKind::Interlock(_) | EventKind::Finished(Outcome::Aborted { .. }) => K::Abort,
        };
        if kind == K::TestStart {
            // A new repetition: the virtual rig starts a fresh run (as the operator would
            // re-seat the gauge). The motor is at the start position.
            if let Err(err) = self.dev.sim.set_test(self.test, e.repetition).await {
                tracing::error!("virtual rig: {err:#}");
            }
        }
        let latency = if matches!(e.kind, EventKind::StopForce { .. }) {
            self.stop_latency
                .last()
                .map(|l| {
                    format!(
                        "; stop command {:.2} ms after the reply",
                        l.reply_to_command_ms
                    )
                })
                .unwrap_or_default()
        } else {
            String::new()
        };
        let phase = e.phase.to_string();
        self.send(recording::ProtocolEvent {
            host_time_ns: e.host_time_ns,
            kind,
            event: e.kind.name().to_string(),
            test_id: e.test_id.clone(),
            repetition: u8::try_from(e.repetition).unwrap_or(u8::MAX),
            phase: phase.clone(),
            reason: format!("{}{latency}", e.kind),
        });
        tracing::debug!(
            "{} rep {} {}: {} {}",
            e.test_id,
            e.repetition,
            phase,
            e.kind.name(),
            e.kind
        );
        if let Some(h) = self.on_event.as_mut()
            && h(&e, self.dev.sim.local())
        {
            self.operator_stop_requested = true;
        }
    }

    async fn feed(&mut self, input: Input) {
        let trigger = match &input {
            Input::Force { now_ns, .. } => Some(*now_ns),
            _ => None,
        };
        let actions = self.runner.handle(input);
        self.execute(actions, trigger).await;
        while let Some(i) = self.pending.pop_front() {
            let actions = self.runner.handle(i);
            self.execute(actions, None).await;
        }
    }

    fn on_strain(&mut self, r: &odisi::Received, metadata: Option<&odisi::Metadata>) -> bool {
        let m = &r.measurement;
        self.send(messages::strain_frame(r, metadata));
        if m.channel != self.strain_channel {
            return false;
        }
        if let Some(prev) = self.last_strain_seq
            && m.sequence != prev.wrapping_add(1)
        {
            self.strain_gaps += 1;
        }
        self.last_strain_seq = Some(m.sequence);
        self.strain_frames += 1;
        self.strain_times.push_back(r.host_time_ns);
        while self
            .strain_times
            .front()
            .is_some_and(|t| *t + 1_000_000_000 < r.host_time_ns)
        {
            self.strain_times.pop_front();
        }
        true
    }
}

fn ms(t: u64, since: u64) -> f64 {
    #[allow(clippy::cast_precision_loss)] // differences of a few ms
    let d = t.saturating_sub(since) as f64;
    d * 1e-6
}

fn recording_info(opts: &RecordOptions, test: TestId, dev: &Devices) -> RecordingInfo {
    let mut extra = BTreeMap::new();
    if let Some(p) = &opts.config_path {
        extra.insert("config_path".into(), p.display().to_string());
    }
    extra.insert("rig_name".into(), opts.config.rig.name.clone());
    if let Some(text) = &dev.startup_overridden {
        extra.insert("startup_checks_overridden".into(), text.clone());
    }
    let (sim_params_json, sim_seed) = match &dev.sim {
        SimLink::InProcess(v) => (
            serde_json::to_string(v.params()).unwrap_or_default(),
            Some(v.seed()),
        ),
        SimLink::Remote(_) => {
            extra.insert(
                "sim_control".into(),
                opts.sim_control.clone().unwrap_or_default(),
            );
            (String::new(), None)
        }
        SimLink::None => (String::new(), None),
    };
    RecordingInfo {
        virtual_rig: dev.sim.is_virtual(),
        test_id: test.to_string(),
        software_version: env!("CARGO_PKG_VERSION").to_string(),
        rig_config_json: serde_json::to_string(&opts.config).unwrap_or_default(),
        sim_params_json,
        sim_seed,
        extra,
    }
}

async fn run_test(
    opts: &mut RecordOptions,
    dev: &mut Devices,
    test: TestId,
    signals: &mut OperatorSignals,
    live: Option<&estimate::LiveEstimates>,
) -> anyhow::Result<TestReport> {
    let path = opts.out_dir.join(format!("{test}.mcap"));
    let info = recording_info(opts, test, dev);
    let writer = RecordingWriter::create(&path, &info, WriterOptions::default())
        .with_context(|| format!("creating {}", path.display()))?;
    let (out, writer_thread) = writer::spawn(writer);
    dev.sim.set_test(test, 1).await?;
    if opts.config.gauge.zero_on_start {
        dev.gauge.zero().await.context("zeroing the gauge")?;
    }
    // Frames queued between test ids belong to no file.
    while dev.strain.try_recv().is_ok() {}
    // Estimates go into this file from here on (of frames it records).
    if let Some(l) = live {
        l.attach(out.clone());
    }
    while dev.gauge.readings.try_recv().is_ok() {}
    if let SimLink::Remote(c) = &mut dev.sim {
        while c.truth.try_recv().is_ok() {}
        while c.markers.try_recv().is_ok() {}
    }
    if let Some(v) = dev.sim.local() {
        let _ = v.drain_truth();
        let _ = v.take_goal_writes();
    }

    let params = opts.config.protocol_params();
    let reps = params.repetitions;
    let progress = progress_bar(opts.quiet);
    let mut metadata: Option<Arc<odisi::Metadata>> = None;
    let mut metadata_rx = dev.odisi.metadata();
    let channel = opts.config.odisi.channel;
    let mut run = Run {
        test,
        runner: Runner::new(params, test.to_string()),
        dev,
        out,
        dropped: 0,
        last_ticks: None,
        last_position_mm: None,
        pending: VecDeque::new(),
        stop_latency: Vec::new(),
        outcome: None,
        on_event: opts.on_event.as_mut(),
        operator_stop_requested: false,
        strain_channel: channel,
        last_strain_seq: None,
        strain_frames: 0,
        strain_gaps: 0,
        gauge_readings: 0,
        actuator_states: 0,
        truth_samples: 0,
        strain_times: VecDeque::new(),
        stale_goal_writes: 0,
    };
    // The interrogator's metadata (sensor layout, status) heads every file; changes follow.
    if let Some(md) = metadata_rx.borrow_and_update().clone() {
        run.odisi_metadata(now_ns(), &md.raw_json);
        metadata = Some(md);
    }
    let start = run.runner.start(now_ns());
    run.execute(start, None).await;
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut marker_frame = 0u64;
    let mut last_draw = 0u64;
    while run.outcome.is_none() {
        tokio::select! {
            biased;
            r = run.dev.gauge.readings.recv() => {
                let Some(r) = r else {
                    run.feed(Input::DeviceError { now_ns: now_ns(), device: Device::Gauge, message: "the gauge driver stopped".into() }).await;
                    continue;
                };
                run.feed(Input::Force { now_ns: r.host_time_ns, force_n: r.force_n }).await;
                run.gauge_readings += 1;
                run.send(messages::force(&r));
            }
            () = signals.next() => {
                tracing::warn!("operator stop");
                run.feed(Input::OperatorStop { now_ns: now_ns() }).await;
            }
            m = run.dev.motor_rx.recv() => {
                let input = match m {
                    Some(MotorPoll::State(s)) => {
                        run.last_ticks = Some(s.ticks);
                        run.last_position_mm = s.position_mm;
                        run.actuator_states += 1;
                        run.send(messages::actuator_state(&s));
                        run.dev
                            .motor_position
                            .send_replace(s.position_mm.map(|mm| (s.host_time_ns, mm)));
                        Input::Actuator {
                            now_ns: s.host_time_ns,
                            position_mm: s.position_mm.unwrap_or(f64::NAN),
                            moving: s.moving,
                            hardware_error: s.hardware_error,
                            alert: s.hardware_error != 0,
                        }
                    }
                    Some(MotorPoll::Alert { bits }) => Input::Actuator {
                        now_ns: now_ns(),
                        position_mm: run.last_position_mm.unwrap_or(f64::NAN),
                        moving: false,
                        hardware_error: bits,
                        alert: true,
                    },
                    Some(MotorPoll::Error(message)) => Input::DeviceError { now_ns: now_ns(), device: Device::Motor, message },
                    None => Input::DeviceError { now_ns: now_ns(), device: Device::Motor, message: "motor poll ended".into() },
                };
                run.feed(input).await;
            }
            ev = run.dev.strain.recv() => {
                match ev {
                    Some(odisi::ClientEvent::Measurement(r)) => {
                        if metadata_rx.has_changed().unwrap_or(false) {
                            metadata = metadata_rx.borrow_and_update().clone();
                        }
                        if run.on_strain(&r, metadata.as_deref()) {
                            run.feed(Input::Strain { now_ns: r.host_time_ns, sequence: r.measurement.sequence }).await;
                        }
                    }
                    Some(odisi::ClientEvent::Metadata { host_time_ns, metadata: md }) => {
                        run.odisi_metadata(host_time_ns, &md.raw_json);
                        metadata = Some(md);
                    }
                    Some(odisi::ClientEvent::Overflow { dropped }) => {
                        tracing::error!("interrogator queue overflowed: {dropped} events lost");
                        run.dropped += dropped;
                    }
                    Some(odisi::ClientEvent::Disconnected { reason, .. }) => tracing::warn!("interrogator disconnected: {reason}"),
                    Some(other) => tracing::debug!("interrogator: {other:?}"),
                    None => run.feed(Input::DeviceError { now_ns: now_ns(), device: Device::Interrogator, message: "the interrogator client stopped".into() }).await,
                }
            }
            _ = tick.tick() => {
                let now = now_ns();
                if run.operator_stop_requested {
                    run.operator_stop_requested = false;
                    run.feed(Input::OperatorStop { now_ns: now }).await;
                }
                let health = run.dev.gauge.health.borrow().clone();
                if matches!(health.state, gauge::HealthState::Stuck | gauge::HealthState::Stopped) {
                    run.feed(Input::DeviceError {
                        now_ns: now,
                        device: Device::Gauge,
                        message: format!("gauge health {:?}{}", health.state, health.stop_reason.map(|r| format!(": {r}")).unwrap_or_default()),
                    }).await;
                }
                run.feed(Input::Tick { now_ns: now }).await;
                log_sim_streams(&mut run, now, &mut marker_frame);
                run.out.poll(now);
                if now.saturating_sub(last_draw) >= 100_000_000 {
                    last_draw = now;
                    progress.set_message(format!(
                        "{test} rep {}/{reps} {:<15} force {:>7.4} N  motor {:>7.3} mm  strain {:>4} Hz  gaps {}  drops {}",
                        run.runner.repetition(),
                        run.runner.phase().to_string(),
                        run.runner.last_force_n().unwrap_or(f64::NAN),
                        run.last_position_mm.unwrap_or(f64::NAN),
                        run.strain_times.len(),
                        run.strain_gaps,
                        run.dropped + health.dropped,
                    ));
                }
            }
        }
    }
    progress.finish_and_clear();
    // Log what arrived up to the end (the last states show the motor where it stopped).
    let now = now_ns();
    log_sim_streams(&mut run, now, &mut marker_frame);
    let outcome = run
        .outcome
        .clone()
        .unwrap_or(Outcome::Completed { repetitions: 0 });
    let summaries = run.runner.summaries().to_vec();
    let interrogator_defects: BTreeMap<String, u64> = run
        .dev
        .odisi
        .stats()
        .decoder
        .nonzero_defects()
        .into_iter()
        .map(|(what, n)| (what.to_string(), n))
        .collect();
    if !interrogator_defects.is_empty() {
        let list: Vec<String> = interrogator_defects
            .iter()
            .map(|(what, n)| format!("{what} {n}"))
            .collect();
        tracing::warn!("{test}: interrogator stream defects: {}", list.join(", "));
    }
    let (completed, kind, detail) = match &outcome {
        Outcome::Completed { .. } => (true, "completed".to_string(), outcome.to_string()),
        Outcome::Aborted { reason, .. } => (false, reason.kind().to_string(), outcome.to_string()),
    };
    let mut report = TestReport {
        test_id: test.to_string(),
        path: path.clone(),
        completed,
        outcome: kind,
        detail,
        repetitions: summaries.len(),
        peak_force_n: summaries.iter().map(|s| s.peak_force_n).collect(),
        returned_position_mm: summaries.iter().map(|s| s.returned_position_mm).collect(),
        final_position_mm: run.last_position_mm,
        stop_latency: run.stop_latency.clone(),
        strain_frames: run.strain_frames,
        strain_sequence_gaps: run.strain_gaps,
        gauge_readings: run.gauge_readings,
        actuator_states: run.actuator_states,
        truth_samples: run.truth_samples,
        dropped: run.dropped,
        estimates: live.map(estimate::LiveEstimates::detach),
        interrogator_defects,
        stopped_by: match &outcome {
            Outcome::Completed { .. } => None,
            Outcome::Aborted { reason, .. } => Some(reason.clone()),
        },
    };
    let mut map = BTreeMap::new();
    map.insert("outcome".into(), report.outcome.clone());
    map.insert("detail".into(), report.detail.clone());
    map.insert("repetitions".into(), report.repetitions.to_string());
    map.insert(
        "peak_force_n".into(),
        serde_json::to_string(&report.peak_force_n).unwrap_or_default(),
    );
    map.insert(
        "stop_latency".into(),
        serde_json::to_string(&report.stop_latency).unwrap_or_default(),
    );
    map.insert("dropped".into(), report.dropped.to_string());
    map.insert(
        "interrogator_defects".into(),
        serde_json::to_string(&report.interrogator_defects).unwrap_or_default(),
    );
    if let Some(n) = report.estimates {
        map.insert("estimates".into(), n.to_string());
    }
    drop(run);
    let summary = writer_thread
        .finish("clf_rig_outcome", map)
        .with_context(|| format!("writing {}", path.display()))?;
    tracing::debug!("{}: {} messages", path.display(), summary.messages);
    report.path = path;
    Ok(report)
}

fn log_sim_streams(run: &mut Run<'_>, now: u64, marker_frame: &mut u64) {
    let mut truth: Vec<sim_control::TruthLine> = Vec::new();
    let mut markers = Vec::new();
    match &mut run.dev.sim {
        SimLink::None => {}
        SimLink::InProcess(v) => {
            truth = v
                .drain_truth()
                .iter()
                .map(sim_control::TruthLine::from)
                .collect();
            *marker_frame += 1;
            markers.push(sim_control::MarkerLine::new(
                now,
                *marker_frame,
                v.rig().markers(now),
            ));
        }
        SimLink::Remote(c) => {
            while let Ok(t) = c.truth.try_recv() {
                truth.push(t);
            }
            while let Ok(m) = c.markers.try_recv() {
                markers.push(m);
            }
        }
    }
    for t in truth {
        run.truth_samples += 1;
        run.send(recording::ContactTruth {
            host_time_ns: t.host_time_ns,
            contact: t.in_contact,
            location_mm: t.s_c_mm.unwrap_or(f64::NAN),
            force_n: t.axial_force_n.unwrap_or(f64::NAN),
        });
    }
    for m in markers {
        run.send(recording::Markers {
            host_time_ns: m.host_time_ns,
            frame: m.frame,
            markers: m
                .markers
                .into_iter()
                .map(|k| recording::Marker {
                    position_mm: k.position_or_nan(),
                    name: k.name,
                    occluded: k.occluded,
                })
                .collect(),
        });
    }
}

fn progress_bar(quiet: bool) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new_spinner();
    if let Ok(style) = indicatif::ProgressStyle::with_template("{spinner} {elapsed_precise} {msg}")
    {
        pb.set_style(style);
    }
    pb.enable_steady_tick(Duration::from_millis(200));
    pb
}

/// Where the recording of `test` goes in `dir`.
pub fn recording_path(dir: &Path, test: TestId) -> PathBuf {
    dir.join(format!("{test}.mcap"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use actuator::driver::ServoCondition;

    fn idle() -> ServoCondition {
        ServoCondition {
            torque_enabled: false,
            moving: false,
            present_ticks: 1000,
            goal_ticks: 50_000,
            hardware_error: 0,
            bus_watchdog: Some(0),
        }
    }

    #[test]
    fn start_up_checks_name_each_reading() {
        let cfg = Config::default();
        let screw = crate::rig::motor_driver_config(&cfg).screw;
        // A free probe and a servo at rest without torque (its old goal does not matter).
        assert!(startup_findings(&cfg, &screw, &idle(), Some(0.004), None).is_empty());
        // Loaded probe.
        let f = startup_findings(&cfg, &screw, &idle(), Some(0.0812), None);
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(f[0].contains("0.0812 N") && f[0].contains("startup_checks.preload_n"));
        // A negative reading counts as well (the probe pulled), and so does no reading.
        assert_eq!(
            startup_findings(&cfg, &screw, &idle(), Some(-0.05), None).len(),
            1
        );
        assert_eq!(startup_findings(&cfg, &screw, &idle(), None, None).len(), 1);
        // Torque on with the goal 2048 ticks (1 mm on a 2 mm lead) away: something drives it.
        let driven = ServoCondition {
            torque_enabled: true,
            goal_ticks: 1000 + 2048,
            ..idle()
        };
        let f = startup_findings(&cfg, &screw, &driven, Some(0.0), None);
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(f[0].contains("1.000 mm"), "{f:?}");
        // ...but holding its own position is fine.
        let holding = ServoCondition {
            torque_enabled: true,
            goal_ticks: 1010,
            ..idle()
        };
        assert!(startup_findings(&cfg, &screw, &holding, Some(0.0), None).is_empty());
        // Moving, with a hardware error, and a lapsed watchdog named beside them.
        let moving = ServoCondition {
            moving: true,
            hardware_error: 0x20,
            bus_watchdog: Some(-1),
            ..idle()
        };
        let f = startup_findings(&cfg, &screw, &moving, Some(0.0), None);
        assert_eq!(f.len(), 3, "{f:?}");
        assert!(f[0].contains("servo is moving"));
        assert!(f[1].contains("0x20"));
        assert!(f[2].contains("Bus Watchdog"));
        // A lapsed watchdog alone is only logged.
        let lapsed = ServoCondition {
            bus_watchdog: Some(-1),
            ..idle()
        };
        assert!(startup_findings(&cfg, &screw, &lapsed, Some(0.0), None).is_empty());
        // With a home given: present 1000 ticks. At the start position (0 mm) passes...
        assert!(startup_findings(&cfg, &screw, &idle(), Some(0.0), Some(1000)).is_empty());
        // ...14 mm out (the approach's end) is not the start, 20 mm is beyond the travel limits.
        let f = startup_findings(&cfg, &screw, &idle(), Some(0.0), Some(1000 - 14 * 2048));
        assert_eq!(f.len(), 1, "{f:?}");
        assert!(
            f[0].contains("14.000 mm") && f[0].contains("start position"),
            "{f:?}"
        );
        let f = startup_findings(&cfg, &screw, &idle(), Some(0.0), Some(1000 - 20 * 2048));
        assert!(f[0].contains("outside the travel limits"), "{f:?}");
    }
}
