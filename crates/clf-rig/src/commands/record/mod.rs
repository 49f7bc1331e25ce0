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
//!
//! # Module map
//! - this file: the options, the per-test report, `run` and the sequence of test ids;
//! - [`bringup`]: endpoints (in-process virtual rig, a `clf-rig sim` by hand, hardware), the
//!   devices connected, looked at and homed, the motor poll task, the live estimator;
//! - [`checks`]: the start-up checks before homing and taring;
//! - [`actions`]: the recorder's state for one test id, carrying out the runner's actions;
//! - [`test_loop`]: one test id, from its file's creation to its outcome (the protocol loop);
//! - [`output`]: the file's metadata, the sim streams logged, the summary line and progress.

mod actions;
mod bringup;
mod checks;
mod output;
mod test_loop;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Context;
use recording::Topic;
use rig_sim::TestId;

use crate::cli::RecordArgs;
use crate::config::Config;
use crate::exit;
use crate::signals::OperatorSignals;
use crate::{estimate, rig};
use experiment::{ProtocolEvent, StopReason};
use rig_sim::devices::{VirtualRig, VirtualRigConfig};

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
    /// With `infer`: the rehearsal before each frame (`--warm-up-us`; `None` for 0).
    pub warm_up: Option<crate::estimate::WarmUp>,
    /// Publish on the ROS 2 graph: the estimates with `infer` (`--ros2`), the device streams
    /// with `--ros2-streams`.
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
    /// Serve the recording live on this address (`--live`).
    pub live: Option<std::net::SocketAddr>,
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
    if args.ros2.ros2 && args.infer.is_none() && !args.ros2.ros2_streams {
        return Err(exit::usage(anyhow::anyhow!(
            "--ros2 would publish nothing: it needs --infer MODEL (the live estimates) or --ros2-streams (the device streams)"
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
        warm_up: (args.warm_up_us > 0).then(|| crate::estimate::WarmUp {
            lead: std::time::Duration::from_micros(args.warm_up_us),
        }),
        ros2: args.ros2,
        on_event: None,
        virtual_rig: None,
        override_startup_checks: args.override_startup_checks,
        home_ticks: args.home_ticks,
        live: args.live.live,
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
    // Before any device is opened, so that a bad ROS 2 environment is refused first.
    let ros2 = crate::ros2::start(
        &opts.ros2,
        opts.infer.is_some(),
        &[
            recording::Topic::Strain,
            recording::Topic::ActuatorState,
            recording::Topic::Force,
        ],
    )?;
    let mut dev = bringup::connect(&opts).await?;
    dev.ros2 = ros2.as_ref().map(crate::ros2::Ros2Output::handle);
    let view = match opts.live {
        Some(addr) => {
            let mut topics = vec![
                Topic::Strain,
                Topic::ActuatorState,
                Topic::ActuatorCommand,
                Topic::Force,
                Topic::ProtocolEvent,
            ];
            if dev.sim.is_virtual() {
                topics.extend([Topic::ContactTruth, Topic::Markers]);
            }
            if cascade.is_some() {
                topics.extend([Topic::ContactEstimate, Topic::Shape, Topic::Scene]);
            }
            crate::live_view::start(Some(addr), "clf-rig record", &topics)?
        }
        None => None,
    };
    let sender = view.as_ref().map(live::LiveServer::sender);
    let live = match cascade {
        Some(c) => Some(bringup::start_live(c, &opts, &dev, sender.clone())?),
        None => None,
    };
    let mut reports = Vec::new();
    let tests = opts.tests.clone();
    for (i, test) in tests.iter().enumerate() {
        if !dev.sim.is_virtual() {
            prompt_operator(*test, i, tests.len()).await?;
        }
        let report = test_loop::run_test(
            &mut opts,
            &mut dev,
            *test,
            &mut signals,
            (live.as_ref(), sender.as_ref()),
        )
        .await?;
        let stop = !report.completed;
        output::print_summary(&report, opts.quiet)?;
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
    if let Some(v) = view {
        tracing::info!("{}", crate::live_view::summary(v).0.trim_end());
    }
    if let Some(r) = ros2 {
        dev.ros2 = None;
        tracing::info!("ROS 2 publisher:\n{}", r.finish().trim_end());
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

/// Where the recording of `test` goes in `dir`.
pub fn recording_path(dir: &Path, test: TestId) -> PathBuf {
    dir.join(format!("{test}.mcap"))
}
