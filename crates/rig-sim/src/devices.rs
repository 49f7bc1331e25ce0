//! The virtual rig: the simulated interrogator on TCP, the simulated gauge on a pty, and the
//! servo driving the mechanics, all fed by one [`SharedRig`] in real time.
//!
//! [`VirtualRig::start_with_motor`] takes any [`MotorSource`] and the endpoint a client should
//! open for it; [`VirtualRig::start`] uses the actuator crate's simulated XM430 on a pty
//! through [`crate::servo::ServoMotor`], with a [`WireTap`] on the servo's side of the pty that
//! timestamps every Goal Position write as it arrives ([`VirtualRig::take_goal_writes`]: the
//! stop latency is measured on the servo's wire). The gauge's force can be offset on purpose
//! ([`VirtualRig::set_force_offset_n`]) to stand for someone pressing on the probe. The
//! endpoints serialise to the JSON line
//! `{"odisi": "127.0.0.1:PORT", "motor": "/dev/pts/N", "gauge": "/dev/pts/M"}`.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::geometry::TestId;
use crate::params::RigParams;
use crate::rig::{MarkerSample, Rig};
use crate::virtual_rig::{
    MotorSource, RigForce, RigStats, RigStrain, SharedRig, StepConfig, TruthSample,
};
use crate::wire_tap::{GoalWrite, GoalWriteLog, WireTap};

/// Errors of starting or running the virtual rig.
#[derive(Debug, thiserror::Error)]
pub enum VirtualRigError {
    /// The rig model rejected its parameters.
    #[error(transparent)]
    Model(#[from] SimError),
    /// The simulated interrogator could not start.
    #[error("simulated interrogator on {bind}: {source}")]
    Odisi {
        /// Address it tried to bind.
        bind: SocketAddr,
        /// Cause.
        source: odisi::Error,
    },
    /// A pseudo-terminal could not be opened for a serial device.
    #[error("pty for the simulated {device}: {source}")]
    Pty {
        /// "gauge" or "motor".
        device: &'static str,
        /// Cause.
        source: std::io::Error,
    },
    /// The simulated gauge's thread could not be started.
    #[error("thread for the simulated gauge: {0}")]
    GaugeThread(std::io::Error),
    /// The XM430 has no such baud rate.
    #[error("the XM430 has no baud rate {baud} (it has 9600, 57600, 115200, 1M, 2M, 3M, 4M, 4.5M)")]
    UnsupportedBaud {
        /// The baud rate asked for.
        baud: u32,
    },
}

/// Where clients connect.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Endpoints {
    /// Interrogator address, `host:port`.
    pub odisi: String,
    /// Servo serial device (a pty path).
    pub motor: String,
    /// Gauge serial device (a pty path).
    pub gauge: String,
}

/// Configuration of the virtual rig.
#[derive(Debug, Clone)]
pub struct VirtualRigConfig {
    /// Rig model parameters.
    pub params: RigParams,
    /// Seed of every random stream.
    pub seed: u64,
    /// Interrogator bind address. Default `127.0.0.1:50000` (OMSP's default port); port 0
    /// picks a free one.
    pub odisi_bind: SocketAddr,
    /// Strain rate, Hz. Default 100 (the paper streams at 1 kHz; up to 1000 works).
    pub strain_rate_hz: f64,
    /// Period of the interrogator's metadata messages. Default 2 s.
    pub metadata_period: Duration,
    /// Obstacle placement at start (None: no obstacle), and the repetition number.
    pub test: Option<TestId>,
    /// Repetition at start. Default 1.
    pub repetition: u32,
    /// The gauge simulator's configuration (noise, filters, latency, baud imitation). Its
    /// `stiffness_n_per_mm` sets the probe compliance of the mechanics.
    pub gauge: gauge::sim::SimConfig,
    /// Real-time stepping.
    pub step: StepConfig,
    /// The servo simulator's configuration.
    pub motor: actuator::sim::SimConfig,
    /// +1 when increasing servo ticks pull the tendon, −1 when they release it.
    pub motor_direction: f64,
    /// Tendon tension → Present Current.
    pub current: crate::servo::CurrentModel,
    /// Pass the missed frames drawn by the rig's noise model on as skipped sequence numbers.
    /// Default true; false keeps the stream contiguous (gaps can still be injected on the
    /// interrogator's handle).
    pub missed_frames: bool,
    /// Serve the gauge on its own thread with blocking I/O instead of a tokio task. Default
    /// false; use it with `gauge.precise_timing`, whose spin would otherwise hold a worker.
    pub gauge_thread: bool,
    /// Goal Position writes the servo's wire tap keeps until taken (the oldest are dropped and
    /// counted beyond). Default 4096.
    pub goal_write_capacity: usize,
}

impl VirtualRigConfig {
    /// Set the simulated servo's baud rate (its replies are paced like that wire).
    pub fn set_motor_baud(&mut self, baud: u32) -> Result<(), VirtualRigError> {
        self.motor.baud_code =
            crate::servo::xm430_baud_code(baud).ok_or(VirtualRigError::UnsupportedBaud { baud })?;
        Ok(())
    }
}

impl Default for VirtualRigConfig {
    fn default() -> Self {
        let params = RigParams::default();
        // The rig's reading model (the batch mode's too), on a 115 200 baud link like the rig's.
        let gauge = params.gauge.sim_config(gauge::sim::SimConfig {
            wire: Some(gauge::sim::WireModel { baud: 115_200 }),
            ..gauge::sim::SimConfig::default()
        });
        Self {
            params,
            seed: 1,
            odisi_bind: SocketAddr::from(([127, 0, 0, 1], odisi::DEFAULT_PORT)),
            strain_rate_hz: 100.0,
            metadata_period: Duration::from_secs(2),
            test: None,
            repetition: 1,
            gauge,
            step: StepConfig::default(),
            motor: actuator::sim::SimConfig::default(),
            motor_direction: 1.0,
            current: crate::servo::CurrentModel::default(),
            missed_frames: true,
            gauge_thread: false,
            goal_write_capacity: 4096,
        }
    }
}

/// A running virtual rig. Dropping it stops the simulators.
pub struct VirtualRig {
    shared: SharedRig,
    endpoints: Endpoints,
    params: RigParams,
    seed: u64,
    odisi: odisi::SimServer,
    gauge_task: GaugeTask,
    gauge_handle: gauge::sim::SimHandle,
    _gauge_pty: gauge::sim::PtyGuard,
    force_offset: Arc<AtomicU64>,
    _motor_guard: Option<Box<dyn Send>>,
    servo: Option<actuator::sim::SimHandle>,
    goal_writes: GoalWriteLog,
}

enum GaugeTask {
    Task(tokio::task::JoinHandle<()>),
    Thread(Option<std::thread::JoinHandle<()>>),
}

/// The gauge's force source: the rig's true axial force plus an injectable offset.
struct OffsetForce {
    rig: RigForce,
    offset: Arc<AtomicU64>,
}

impl gauge::sim::ForceSource for OffsetForce {
    fn force_n(&mut self, t_ns: u64) -> f64 {
        self.rig.force_n(t_ns) + f64::from_bits(self.offset.load(Ordering::Relaxed))
    }
}

/// The servo simulator served through the wire tap on its own thread (with its own
/// current-thread runtime), like a servo's own microcontroller: the interrogator, the gauge and
/// the mechanics on the rig's runtime cannot hold up a reply, so it leaves on the time of its
/// wire (Return Delay Time plus the bytes at the baud rate) also when that runtime is busy.
/// Dropping it stops the simulator and joins the thread.
struct TappedServo {
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl TappedServo {
    fn start(
        pty: gauge::sim::Pty,
        handle: actuator::sim::SimHandle,
        goal_writes: GoalWriteLog,
    ) -> std::io::Result<Self> {
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<std::io::Result<()>>();
        let thread = std::thread::Builder::new()
            .name("xm430-sim".into())
            .spawn(move || {
                // A latency hint only (see the gauge simulator): preempt a CPU-bound neighbour
                // when a reply is due.
                let _ = gauge::sim::request_short_slice();
                let rt = match tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                {
                    Ok(rt) => rt,
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                rt.block_on(async move {
                    let (master, _path, _guard) = match pty.into_parts() {
                        Ok(p) => p,
                        Err(e) => {
                            let _ = ready_tx.send(Err(e));
                            return;
                        }
                    };
                    let _ = ready_tx.send(Ok(()));
                    let serve = actuator::sim::serve(
                        WireTap::new(master, goal_writes),
                        handle,
                        actuator::sim::ServeOptions {
                            pacing: actuator::sim::Pacing::OwnThread,
                            capture: None,
                        },
                    );
                    tokio::select! {
                        r = serve => {
                            if let Err(e) = r {
                                tracing::warn!(error = %e, "virtual rig: simulated servo stopped");
                            }
                        }
                        _ = stopped => {}
                    }
                });
            })?;
        let servo = Self {
            stop: Some(stop),
            thread: Some(thread),
        };
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(servo),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(std::io::Error::other("the simulated servo's thread ended")),
        }
    }
}

impl Drop for TappedServo {
    fn drop(&mut self) {
        drop(self.stop.take());
        if let Some(t) = self.thread.take()
            && t.join().is_err()
        {
            tracing::error!("the simulated servo's thread panicked");
        }
    }
}

impl std::fmt::Debug for VirtualRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VirtualRig")
            .field("endpoints", &self.endpoints)
            .finish_non_exhaustive()
    }
}

impl VirtualRig {
    /// Start the interrogator and the gauge, with the mechanics driven by `motor`; `motor_endpoint`
    /// is reported as the motor endpoint and `motor_guard` is kept alive as long as the rig.
    /// Needs a tokio runtime.
    pub async fn start_with_motor(
        mut config: VirtualRigConfig,
        motor: impl MotorSource,
        motor_endpoint: String,
        motor_guard: Option<Box<dyn Send>>,
    ) -> Result<Self, VirtualRigError> {
        if config.gauge.stiffness_n_per_mm > 0.0 {
            config.params.probe.compliance_mm_per_n = 1.0 / config.gauge.stiffness_n_per_mm;
        }
        let mut rig = Rig::new(config.params.clone(), config.seed)?;
        rig.set_test(config.test)?;
        rig.start_run(config.repetition)?;
        let shared = SharedRig::new(rig, motor, config.step);
        let source = RigStrain::new(shared.clone()).with_missed_frames(config.missed_frames);
        let odisi_config = odisi::SimConfig {
            bind: config.odisi_bind,
            rate_hz: config.strain_rate_hz,
            metadata_period: config.metadata_period,
            ..odisi::SimConfig::default()
        };
        let odisi = odisi::SimServer::spawn(odisi_config, source.clone())
            .await
            .map_err(|source| VirtualRigError::Odisi {
                bind: config.odisi_bind,
                source,
            })?;
        source.attach(odisi.handle());
        let pty = gauge::sim::Pty::open().map_err(|source| VirtualRigError::Pty {
            device: "gauge",
            source,
        })?;
        let clock: Arc<dyn gauge::Clock> = Arc::new(gauge::SystemClock);
        let force_offset = Arc::new(AtomicU64::new(0f64.to_bits()));
        let force = OffsetForce {
            rig: RigForce(shared.clone()),
            offset: force_offset.clone(),
        };
        let sim = gauge::sim::Simulator::new(config.gauge.clone(), force, clock);
        let gauge_handle = sim.handle();
        let (gauge_task, gauge_path, guard) = if config.gauge_thread {
            let (master, path, guard) = pty.into_blocking();
            let thread = std::thread::Builder::new()
                .name("dfg55-sim".into())
                .spawn(move || {
                    if let Err(e) = sim.serve_blocking(master) {
                        tracing::warn!(error = %e, "virtual rig: simulated gauge stopped");
                    }
                })
                .map_err(VirtualRigError::GaugeThread)?;
            (GaugeTask::Thread(Some(thread)), path, guard)
        } else {
            let (master, path, guard) =
                pty.into_parts().map_err(|source| VirtualRigError::Pty {
                    device: "gauge",
                    source,
                })?;
            let task = tokio::spawn(async move {
                if let Err(e) = sim.serve(master).await {
                    tracing::warn!(error = %e, "virtual rig: simulated gauge stopped");
                }
            });
            (GaugeTask::Task(task), path, guard)
        };
        let endpoints = Endpoints {
            odisi: odisi.local_addr().to_string(),
            motor: motor_endpoint,
            gauge: gauge_path,
        };
        Ok(Self {
            shared,
            endpoints,
            params: config.params,
            seed: config.seed,
            odisi,
            gauge_task,
            gauge_handle,
            _gauge_pty: guard,
            force_offset,
            _motor_guard: motor_guard,
            servo: None,
            goal_writes: GoalWriteLog::new(config.goal_write_capacity),
        })
    }

    /// Start the whole virtual rig: the interrogator, the gauge, and the simulated XM430 on a
    /// pty whose motion drives the mechanics (its Present Current follows the tendon tension),
    /// its replies paced like its wire, and the wire tap on the servo's side of the pty.
    /// Needs a tokio runtime.
    pub async fn start(mut config: VirtualRigConfig) -> Result<Self, VirtualRigError> {
        config.current.lead_mm_per_rev = config.params.tendon.screw_lead_mm_per_rev;
        let pty_error = |source| VirtualRigError::Pty {
            device: "motor",
            source,
        };
        let pty = gauge::sim::Pty::open().map_err(pty_error)?;
        let path = pty.path.clone();
        let handle = actuator::sim::SimHandle::new(config.motor.clone());
        let motor =
            crate::servo::ServoMotor::new(handle.clone(), config.motor_direction, config.current);
        let goal_writes = GoalWriteLog::new(config.goal_write_capacity);
        let servo =
            TappedServo::start(pty, handle.clone(), goal_writes.clone()).map_err(pty_error)?;
        let mut rig = Self::start_with_motor(config, motor, path, Some(Box::new(servo))).await?;
        rig.servo = Some(handle);
        rig.goal_writes = goal_writes;
        Ok(rig)
    }

    /// Goal Position writes seen on the servo's wire since the last call, oldest first (none
    /// when started with [`Self::start_with_motor`]).
    pub fn take_goal_writes(&self) -> Vec<GoalWrite> {
        self.goal_writes.take()
    }

    /// Goal Position writes the wire tap dropped because nobody took them.
    pub fn goal_writes_dropped(&self) -> u64 {
        self.goal_writes.dropped()
    }

    /// Add `offset_n` to the force the gauge measures (fault injection: someone pressing on
    /// the probe, a load spike); 0 heals.
    pub fn set_force_offset_n(&self, offset_n: f64) {
        self.force_offset
            .store(offset_n.to_bits(), Ordering::Relaxed);
    }

    /// The rig model's parameters (with the probe compliance the gauge set).
    pub fn params(&self) -> &RigParams {
        &self.params
    }

    /// The seed of every random stream.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The servo simulator's handle (snapshot, fault injection), when started with [`Self::start`].
    pub fn servo_handle(&self) -> Option<actuator::sim::SimHandle> {
        self.servo.clone()
    }

    /// Where clients connect.
    pub fn endpoints(&self) -> &Endpoints {
        &self.endpoints
    }

    /// The endpoints as the one JSON line `clf-rig sim` prints.
    pub fn endpoints_json(&self) -> String {
        serde_json::to_string(&self.endpoints).unwrap_or_default()
    }

    /// The shared rig (truth, markers, obstacle moves).
    pub fn rig(&self) -> &SharedRig {
        &self.shared
    }

    /// Move the obstacle for `test` (None: remove it) and start `repetition`, as the operator
    /// does between tests.
    pub fn set_test(&self, test: Option<TestId>, repetition: u32) -> Result<(), SimError> {
        self.shared.set_test(test, repetition)
    }

    /// Ground truth recorded since the last call, oldest first (for `/sim/truth`).
    pub fn drain_truth(&self) -> Vec<TruthSample> {
        self.shared.drain_truth()
    }

    /// Markers now.
    pub fn markers(&self) -> Vec<MarkerSample> {
        self.shared.markers(odisi::system_now_ns())
    }

    /// The interrogator's fault-injection handle.
    pub fn odisi_handle(&self) -> odisi::SimHandle {
        self.odisi.handle()
    }

    /// The gauge's fault-injection handle.
    pub fn gauge_handle(&self) -> gauge::sim::SimHandle {
        self.gauge_handle.clone()
    }

    /// Counters of the mechanics.
    pub fn stats(&self) -> RigStats {
        self.shared.stats()
    }

    /// Stop the simulators.
    pub fn shutdown(self) {
        drop(self);
    }
}

impl Drop for VirtualRig {
    fn drop(&mut self) {
        self.odisi.abort();
        self.gauge_handle.shutdown();
        match &mut self.gauge_task {
            GaugeTask::Task(t) => t.abort(),
            GaugeTask::Thread(t) => {
                if let Some(t) = t.take() {
                    let _ = t.join();
                }
            }
        }
    }
}

/// An operator command for a running virtual rig (one line of text, e.g. from stdin).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum OperatorCommand {
    /// `test cv3 [repetition]`: move the obstacle to the jig position of a test id and start
    /// a repetition (default 1).
    Test {
        /// Test id.
        test: TestId,
        /// Repetition.
        repetition: u32,
    },
    /// `clear`: remove the obstacle.
    Clear,
    /// `truth`: print the newest ground truth.
    Truth,
    /// `stats`: print the counters.
    Stats,
}

/// A line that is not an operator command.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "bad command `{line}`: {reason} (commands: test <cv1..cc8> [repetition] | clear | truth | stats)"
)]
pub struct CommandError {
    /// The line.
    pub line: String,
    /// What is wrong with it.
    pub reason: String,
}

impl std::str::FromStr for OperatorCommand {
    type Err = CommandError;
    fn from_str(line: &str) -> Result<Self, Self::Err> {
        let bad = |reason: &str| CommandError {
            line: line.to_owned(),
            reason: reason.to_owned(),
        };
        let mut words = line.split_whitespace();
        let cmd = match words.next() {
            Some("test") => {
                let test = words.next().ok_or_else(|| bad("missing test id"))?;
                let test: TestId = test.parse().map_err(|e: SimError| bad(&e.to_string()))?;
                let repetition = match words.next() {
                    Some(r) => r
                        .parse::<u32>()
                        .ok()
                        .filter(|r| *r >= 1)
                        .ok_or_else(|| bad("repetition must be >= 1"))?,
                    None => 1,
                };
                OperatorCommand::Test { test, repetition }
            }
            Some("clear") => OperatorCommand::Clear,
            Some("truth") => OperatorCommand::Truth,
            Some("stats") => OperatorCommand::Stats,
            Some(_) => return Err(bad("unknown command")),
            None => return Err(bad("empty line")),
        };
        if words.next().is_some() {
            return Err(bad("too many words"));
        }
        Ok(cmd)
    }
}

impl VirtualRig {
    /// Apply an operator command; returns the JSON line to print for `truth` and `stats`.
    pub fn apply(&self, cmd: &OperatorCommand) -> Result<Option<String>, SimError> {
        Ok(match cmd {
            OperatorCommand::Test { test, repetition } => {
                self.set_test(Some(*test), *repetition)?;
                None
            }
            OperatorCommand::Clear => {
                self.set_test(None, 1)?;
                None
            }
            OperatorCommand::Truth => {
                self.shared.advance(odisi::system_now_ns());
                Some(serde_json::to_string(&self.shared.latest_truth()).unwrap_or_default())
            }
            OperatorCommand::Stats => {
                Some(serde_json::to_string(&self.shared.stats()).unwrap_or_default())
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn operator_commands_parse_and_reject_bad_lines() {
        assert_eq!(
            "test cc3 2".parse::<OperatorCommand>(),
            Ok(OperatorCommand::Test {
                test: "cc3".parse().unwrap_or_else(|_| unreachable!()),
                repetition: 2
            })
        );
        assert!(matches!(
            "test cv8".parse(),
            Ok(OperatorCommand::Test { repetition: 1, .. })
        ));
        assert_eq!(
            "clear".parse::<OperatorCommand>(),
            Ok(OperatorCommand::Clear)
        );
        assert_eq!(
            " truth ".parse::<OperatorCommand>(),
            Ok(OperatorCommand::Truth)
        );
        for bad in [
            "",
            "test",
            "test cv9",
            "test cv1 0",
            "test cv1 x",
            "move cv1",
            "clear now",
        ] {
            let e = bad.parse::<OperatorCommand>().unwrap_err();
            assert_eq!(e.line, bad);
        }
        let e = "test cv9".parse::<OperatorCommand>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "bad command `test cv9`: unknown test id `cv9` (expected cv1..cv8 or cc1..cc8) (commands: test <cv1..cc8> [repetition] | clear | truth | stats)"
        );
    }
}

/// Options of [`run`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    /// How often the mechanics are advanced and the truth log flushed when no client asks.
    pub tick: Duration,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            tick: Duration::from_millis(50),
        }
    }
}

/// Run a started virtual rig until `shutdown` completes or `commands` ends: print the endpoints
/// JSON line to `out` first, apply each operator command line (answers to `truth` and `stats`
/// go to `out`, bad lines are answered with their error), and append every truth sample as a
/// JSON line to `truth_out`. This is the body of `clf-rig sim`.
pub async fn run<C, O, T, S>(
    rig: &VirtualRig,
    commands: C,
    mut out: O,
    mut truth_out: Option<T>,
    shutdown: S,
    options: RunOptions,
) -> std::io::Result<()>
where
    C: tokio::io::AsyncBufRead + Unpin,
    O: std::io::Write,
    T: std::io::Write,
    S: std::future::Future<Output = ()>,
{
    use tokio::io::AsyncBufReadExt;
    writeln!(out, "{}", rig.endpoints_json())?;
    out.flush()?;
    let mut lines = commands.lines();
    let mut tick = tokio::time::interval(options.tick);
    tokio::pin!(shutdown);
    let mut commands_open = true;
    loop {
        tokio::select! {
            () = &mut shutdown => break,
            line = lines.next_line(), if commands_open => {
                match line? {
                    None => commands_open = false,
                    Some(line) if line.trim().is_empty() => {}
                    Some(line) => {
                        let reply = match line.parse::<OperatorCommand>() {
                            Ok(cmd) => match rig.apply(&cmd) {
                                Ok(r) => r,
                                Err(e) => Some(serde_json::json!({ "error": e.to_string() }).to_string()),
                            },
                            Err(e) => Some(serde_json::json!({ "error": e.to_string() }).to_string()),
                        };
                        if let Some(r) = reply {
                            writeln!(out, "{r}")?;
                            out.flush()?;
                        }
                    }
                }
            }
            _ = tick.tick() => {
                rig.rig().advance(odisi::system_now_ns());
                if let Some(t) = truth_out.as_mut() {
                    for sample in rig.drain_truth() {
                        serde_json::to_writer(&mut *t, &sample).map_err(std::io::Error::other)?;
                        t.write_all(b"\n")?;
                    }
                    t.flush()?;
                }
            }
        }
    }
    Ok(())
}
