//! The real-time core of the virtual rig: one [`Rig`] shared by the device simulators.
//!
//! Each simulator asks for its reading at a host time `t_ns` (the simulated interrogator for
//! strain, the simulated gauge for the true axial force, a marker stream for markers). The
//! first thing every request does is [`SharedRig::advance`]: it reads the servo's position at
//! `t_ns` from a [`MotorSource`], steps the mechanics forward in sub-steps of at most
//! `max_step`, and hands the tendon tension back to the motor source (it becomes the servo's
//! Present Current). Requests closer together than `min_step` reuse the current equilibrium, so
//! a gauge that samples its source at 7 kHz does not cost 7000 solves per second. Requests from
//! the past (a late thread) never move the rig backwards.
//!
//! Ground truth is kept as a bounded ring of [`TruthSample`]s (and the newest on request), for
//! `/sim/truth` logging. The operator's obstacle moves go through [`SharedRig::set_test`].
//!
//! Determinism: for a seed, the mechanics are a deterministic function of the servo trajectory
//! and of the times at which the rig is advanced; in real time those times depend on when the
//! clients poll, so two live sessions agree only as far as their request timing does. The batch
//! mode ([`crate::batch`]) is fully deterministic.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};

use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::geometry::TestId;
use crate::rig::{MarkerSample, Rig, Truth};
use crate::sensor::NoiseReport;

/// Where the motor is. Implemented by the adapter to the simulated servo; tests use closures.
pub trait MotorSource: Send + 'static {
    /// Motor position at host time `t_ns`, ticks from home (positive = pulling the tendon).
    fn position_ticks(&mut self, t_ns: u64) -> f64;
    /// The tendon tension the motor now holds, N (default: ignored).
    fn report_tension(&mut self, _tension_n: f64) {}
}

impl<F: FnMut(u64) -> f64 + Send + 'static> MotorSource for F {
    fn position_ticks(&mut self, t_ns: u64) -> f64 {
        self(t_ns)
    }
}

/// Ground truth at one host time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthSample {
    /// Host time, ns since the Unix epoch.
    pub host_time_ns: u64,
    /// Test id of the current obstacle placement (None: no obstacle).
    pub test_id: Option<TestId>,
    /// Truth at that time.
    pub truth: Truth,
}

/// Timing of the real-time stepping.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepConfig {
    /// Requests closer than this reuse the current equilibrium, ns. Default 1 ms.
    pub min_step_ns: u64,
    /// Longest single mechanics step; longer gaps are sub-stepped, ns. Default 10 ms.
    pub max_step_ns: u64,
    /// Truth samples kept for [`SharedRig::drain_truth`]. Default 10 000.
    pub truth_capacity: usize,
}

impl Default for StepConfig {
    fn default() -> Self {
        Self {
            min_step_ns: 1_000_000,
            max_step_ns: 10_000_000,
            truth_capacity: 10_000,
        }
    }
}

/// Counters of the real-time core.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RigStats {
    /// Mechanics steps taken.
    pub steps: u64,
    /// Requests answered from the current equilibrium.
    pub reused: u64,
    /// Requests from before the rig's time (answered with the current state).
    pub late_requests: u64,
    /// Solves that failed (the previous equilibrium was kept).
    pub solve_failures: u64,
    /// Truth samples dropped because the ring was full.
    pub truth_dropped: u64,
}

struct Core {
    rig: Rig,
    motor: Box<dyn MotorSource>,
    config: StepConfig,
    last_t_ns: Option<u64>,
    truth: VecDeque<TruthSample>,
    stats: RigStats,
    last_error: Option<SimError>,
}

impl Core {
    fn advance(&mut self, t_ns: u64) {
        let Some(last) = self.last_t_ns else {
            let ticks = self.motor.position_ticks(t_ns);
            let travel = self.rig.ticks_to_travel(ticks);
            self.solve(0.0, travel);
            self.last_t_ns = Some(t_ns);
            self.record(t_ns);
            return;
        };
        if t_ns < last {
            self.stats.late_requests += 1;
            return;
        }
        let gap = t_ns - last;
        if gap < self.config.min_step_ns {
            self.stats.reused += 1;
            return;
        }
        let max = self.config.max_step_ns.max(1);
        let n = gap.div_ceil(max);
        for k in 1..=n {
            let tk = last + gap * k / n;
            let ticks = self.motor.position_ticks(tk);
            let travel = self.rig.ticks_to_travel(ticks);
            #[allow(clippy::cast_precision_loss)] // ns steps of at most a few seconds
            let dt = (gap / n) as f64 * 1e-9;
            self.solve(dt, travel);
        }
        self.last_t_ns = Some(t_ns);
        self.record(t_ns);
    }

    fn solve(&mut self, dt_s: f64, travel_mm: f64) {
        match self.rig.step(dt_s, travel_mm) {
            Ok(eq) => {
                let tension = eq.tension_base;
                self.stats.steps += 1;
                self.motor.report_tension(tension);
            }
            Err(e) => {
                self.stats.solve_failures += 1;
                if self.last_error.is_none() {
                    tracing::warn!(error = %e, "virtual rig: solve failed, keeping the previous equilibrium");
                }
                self.last_error = Some(e);
            }
        }
    }

    fn record(&mut self, t_ns: u64) {
        if self.truth.len() >= self.config.truth_capacity.max(1) {
            self.truth.pop_front();
            self.stats.truth_dropped += 1;
        }
        let sample = TruthSample {
            host_time_ns: t_ns,
            test_id: self.rig.test(),
            truth: self.rig.truth(),
        };
        self.truth.push_back(sample);
    }
}

/// The rig shared by the simulators (cheap to clone).
#[derive(Clone)]
pub struct SharedRig {
    core: Arc<Mutex<Core>>,
}

impl std::fmt::Debug for SharedRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SharedRig")
            .field("stats", &self.stats())
            .finish()
    }
}

impl SharedRig {
    /// Share `rig`, driven by `motor`.
    pub fn new(rig: Rig, motor: impl MotorSource, config: StepConfig) -> Self {
        Self {
            core: Arc::new(Mutex::new(Core {
                rig,
                motor: Box::new(motor),
                config,
                last_t_ns: None,
                truth: VecDeque::new(),
                stats: RigStats::default(),
                last_error: None,
            })),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Core> {
        // A panic while holding the lock leaves plain data behind; keep serving it.
        self.core
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Bring the mechanics to host time `t_ns` and return the truth there.
    pub fn advance(&self, t_ns: u64) -> Truth {
        let mut c = self.lock();
        c.advance(t_ns);
        c.rig.truth()
    }

    /// True force along the gauge axis at `t_ns`, N (compression positive).
    pub fn axial_force_n(&self, t_ns: u64) -> f64 {
        self.advance(t_ns).axial_force_n
    }

    /// The strain frame at `t_ns` as the interrogator reports it (µε, NaN = null), with the
    /// quality factor; whether the interrogator misses this frame and its clock jitter (ns).
    pub fn strain(
        &self,
        t_ns: u64,
        strain: &mut Vec<f64>,
        quality: &mut Vec<f32>,
    ) -> (NoiseReport, bool, i64) {
        let mut c = self.lock();
        c.advance(t_ns);
        let report = c.rig.measured_strain(strain, quality);
        let (missed, jitter) = c.rig.frame_timing();
        (report, missed, jitter)
    }

    /// Markers at `t_ns`.
    pub fn markers(&self, t_ns: u64) -> Vec<MarkerSample> {
        let mut c = self.lock();
        c.advance(t_ns);
        c.rig.markers()
    }

    /// Move the obstacle to the jig position of `test` (None: remove it), as the operator does;
    /// `repetition` starts a new run (fresh spread, re-tare, relaxed rod).
    pub fn set_test(&self, test: Option<TestId>, repetition: u32) -> Result<(), SimError> {
        let mut c = self.lock();
        c.rig.set_test(test)?;
        c.rig.start_run(repetition)?;
        c.last_t_ns = None;
        Ok(())
    }

    /// The current test id.
    pub fn test(&self) -> Option<TestId> {
        self.lock().rig.test()
    }

    /// Newest truth sample.
    pub fn latest_truth(&self) -> Option<TruthSample> {
        self.lock().truth.back().copied()
    }

    /// Take every truth sample recorded since the last call (oldest first).
    pub fn drain_truth(&self) -> Vec<TruthSample> {
        self.lock().truth.drain(..).collect()
    }

    /// Counters.
    pub fn stats(&self) -> RigStats {
        self.lock().stats
    }

    /// The last solve error, if any solve failed.
    pub fn last_error(&self) -> Option<SimError> {
        self.lock().last_error.clone()
    }

    /// Gauge layout (gauge centres in mm along the rod).
    pub fn gauge_centres_mm(&self) -> Vec<f64> {
        self.lock().rig.layout().centres_mm.clone()
    }

    /// Run `f` on the rig (for configuration and inspection).
    pub fn with_rig<R>(&self, f: impl FnOnce(&mut Rig) -> R) -> R {
        f(&mut self.lock().rig)
    }
}

/// The gauge simulator's force source: the true axial force of the shared rig.
#[derive(Debug, Clone)]
pub struct RigForce(pub SharedRig);

impl gauge::sim::ForceSource for RigForce {
    fn force_n(&mut self, t_ns: u64) -> f64 {
        self.0.axial_force_n(t_ns)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::params::RigParams;
    use std::sync::atomic::{AtomicU64, Ordering};

    /// A servo moving at 0.8 mm/s (2 mm/rev, 4096 ticks/rev) from t = 0.
    fn ramp(t_ns: u64) -> f64 {
        let t = t_ns as f64 * 1e-9;
        0.8 * t / 2.0 * 4096.0
    }

    #[test]
    fn the_servo_drives_the_mechanics_and_the_gauge_sees_the_contact() {
        let rig = Rig::new(RigParams::default(), 1).unwrap();
        let tension = Arc::new(AtomicU64::new(0));
        struct Motor(Arc<AtomicU64>);
        impl MotorSource for Motor {
            fn position_ticks(&mut self, t_ns: u64) -> f64 {
                ramp(t_ns)
            }
            fn report_tension(&mut self, t: f64) {
                self.0.store(t.to_bits(), Ordering::Relaxed);
            }
        }
        let shared = SharedRig::new(rig, Motor(tension.clone()), StepConfig::default());
        shared.set_test(Some("cv4".parse().unwrap()), 1).unwrap();
        let mut force = RigForce(shared.clone());
        use gauge::sim::ForceSource;
        let mut first_contact = None;
        // Poll like a 7 kHz gauge for 12 s of servo motion.
        let mut t = 0u64;
        while t < 12_000_000_000 {
            let f = force.force_n(t);
            if f > 0.0 && first_contact.is_none() {
                first_contact = Some(t);
            }
            t += 142_857;
        }
        let onset = first_contact.expect("contact within 12 s");
        assert!(
            (5_000_000_000..11_000_000_000).contains(&onset),
            "onset at {onset} ns"
        );
        let stats = shared.stats();
        // At most one solve per millisecond of servo time.
        assert!(stats.steps <= 12_001 && stats.steps > 10_000, "{stats:?}");
        assert!(stats.reused > 50_000);
        assert_eq!(stats.solve_failures, 0);
        assert!(f64::from_bits(tension.load(Ordering::Relaxed)) > 1.0);
        // Late requests never move the rig back.
        let before = shared.latest_truth().unwrap();
        shared.advance(1_000);
        assert_eq!(shared.stats().late_requests, 1);
        assert_eq!(
            shared.latest_truth().unwrap().host_time_ns,
            before.host_time_ns
        );
        let truth = shared.drain_truth();
        assert!(truth.len() <= 10_000);
        assert!(truth.last().unwrap().truth.in_contact);
        assert!(shared.drain_truth().is_empty());
    }

    #[test]
    fn long_gaps_are_sub_stepped() {
        let rig = Rig::new(RigParams::default(), 1).unwrap();
        let shared = SharedRig::new(rig, ramp, StepConfig::default());
        shared.advance(0);
        shared.advance(1_000_000_000);
        // 1 s in steps of at most 10 ms, plus the first solve.
        assert_eq!(shared.stats().steps, 101);
        let mut e = Vec::new();
        let mut q = Vec::new();
        shared.strain(1_000_000_000, &mut e, &mut q);
        assert_eq!(e.len(), 263);
        assert!(e[100] > 50.0, "bending after 0.8 mm of travel: {}", e[100]);
    }
}

/// The simulated interrogator's strain source: the shared rig's measured strain.
///
/// Missed frames drawn by the rig's noise model are passed on as skipped sequence numbers
/// once the interrogator's handle is attached with [`RigStrain::attach`]; the interrogator
/// stamps its own device time, so the rig's timestamp-jitter draw is not applied there.
#[derive(Debug, Clone)]
pub struct RigStrain {
    shared: SharedRig,
    layout: odisi::SensorLayout,
    handle: Arc<std::sync::OnceLock<odisi::SimHandle>>,
    strain: Vec<f64>,
    quality: Vec<f32>,
}

impl RigStrain {
    /// A source for the shared rig on channel 1, with the rig's own gauge count and pitch.
    pub fn new(shared: SharedRig) -> Self {
        let (count, pitch) =
            shared.with_rig(|r| (r.layout().centres_mm.len(), r.params().fiber.pitch_mm));
        let layout = odisi::SensorLayout {
            sensors: vec![odisi::SensorSpec {
                channel: 1,
                name: "robot".into(),
                gauge_count: count,
                pitch_mm: pitch,
                first_location_mm: 0.0,
            }],
        };
        Self {
            shared,
            layout,
            handle: Arc::new(std::sync::OnceLock::new()),
            strain: Vec::new(),
            quality: Vec::new(),
        }
    }

    /// Give the source the interrogator's handle (for skipped sequence numbers). Clones share it.
    pub fn attach(&self, handle: odisi::SimHandle) {
        let _ = self.handle.set(handle);
    }
}

impl odisi::StrainSource for RigStrain {
    fn layout(&self) -> odisi::SensorLayout {
        self.layout.clone()
    }

    fn sample(&mut self, channel: u8, t_ns: u64, strain: &mut Vec<f32>, quality: &mut Vec<f32>) {
        if channel != 1 {
            return;
        }
        let (_, missed, _) = self
            .shared
            .strain(t_ns, &mut self.strain, &mut self.quality);
        if missed && let Some(h) = self.handle.get() {
            h.skip_sequence(1);
        }
        #[allow(clippy::cast_possible_truncation)] // µε fit f32
        strain.extend(self.strain.iter().map(|&e| e as f32));
        quality.extend_from_slice(&self.quality);
    }
}
