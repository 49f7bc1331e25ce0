//! The virtual rig: the simulated interrogator on TCP, the simulated gauge on a pty, and the
//! servo driving the mechanics, all fed by one [`SharedRig`] in real time.
//!
//! [`VirtualRig::start_with_motor`] takes any [`MotorSource`] and the endpoint a client should
//! open for it; [`VirtualRig::start`] (see `servo`) uses the actuator crate's simulated XM430
//! on a pty. The endpoints serialise to the JSON line `clf-rig sim` prints:
//! `{"odisi": "127.0.0.1:PORT", "motor": "/dev/pts/N", "gauge": "/dev/pts/M"}`.

use std::net::SocketAddr;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::geometry::TestId;
use crate::params::RigParams;
use crate::rig::{MarkerSample, Rig};
use crate::virtual_rig::{
    MotorSource, RigForce, RigStats, RigStrain, SharedRig, StepConfig, TruthSample,
};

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
}

impl Default for VirtualRigConfig {
    fn default() -> Self {
        let gauge = gauge::sim::SimConfig {
            // 115 200 baud like the rig's gauge link.
            wire: Some(gauge::sim::WireModel { baud: 115_200 }),
            ..gauge::sim::SimConfig::default()
        };
        Self {
            params: RigParams::default(),
            seed: 1,
            odisi_bind: SocketAddr::from(([127, 0, 0, 1], odisi::DEFAULT_PORT)),
            strain_rate_hz: 100.0,
            metadata_period: Duration::from_secs(2),
            test: None,
            repetition: 1,
            gauge,
            step: StepConfig::default(),
        }
    }
}

/// A running virtual rig. Dropping it stops the simulators.
pub struct VirtualRig {
    shared: SharedRig,
    endpoints: Endpoints,
    odisi: odisi::SimServer,
    gauge_task: tokio::task::JoinHandle<()>,
    gauge_handle: gauge::sim::SimHandle,
    _gauge_pty: gauge::sim::PtyGuard,
    _motor_guard: Option<Box<dyn Send + Sync>>,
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
        motor_guard: Option<Box<dyn Send + Sync>>,
    ) -> Result<Self, VirtualRigError> {
        if config.gauge.stiffness_n_per_mm > 0.0 {
            config.params.probe.compliance_mm_per_n = 1.0 / config.gauge.stiffness_n_per_mm;
        }
        let mut rig = Rig::new(config.params.clone(), config.seed)?;
        rig.set_test(config.test)?;
        rig.start_run(config.repetition)?;
        let shared = SharedRig::new(rig, motor, config.step);
        let source = RigStrain::new(shared.clone());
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
        let (master, gauge_path, guard) =
            pty.into_parts().map_err(|source| VirtualRigError::Pty {
                device: "gauge",
                source,
            })?;
        let clock: std::sync::Arc<dyn gauge::Clock> = std::sync::Arc::new(gauge::SystemClock);
        let sim = gauge::sim::Simulator::new(config.gauge.clone(), RigForce(shared.clone()), clock);
        let gauge_handle = sim.handle();
        let gauge_task = tokio::spawn(async move {
            if let Err(e) = sim.serve(master).await {
                tracing::warn!(error = %e, "virtual rig: simulated gauge stopped");
            }
        });
        let endpoints = Endpoints {
            odisi: odisi.local_addr().to_string(),
            motor: motor_endpoint,
            gauge: gauge_path,
        };
        Ok(Self {
            shared,
            endpoints,
            odisi,
            gauge_task,
            gauge_handle,
            _gauge_pty: guard,
            _motor_guard: motor_guard,
        })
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
        self.gauge_task.abort();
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
