//! Batch mode: whole protocol runs without sockets or real time (paper section III-A), on the
//! deployed path's own parts.
//!
//! The protocol is the one `clf-rig record` runs: [`experiment::Runner`] with the rig's
//! [`experiment::ProtocolParams`], fed in simulated time. Its actions drive a servo modelled by
//! the simulated XM430's own motion profile ([`actuator::profile::Trajectory`]: a goal write is
//! planned from the present position and velocity with the profile velocity `record` writes and
//! the configured Profile Acceleration), and its force readings come from the `gauge` crate's
//! simulated DFG55 ([`gauge::sim::SimGauge`]: internal samples with noise, the `FLTP` moving
//! average, quantisation), tared once per test id as `record` tares it. The recorder's habits
//! are kept too: the servo is read at [`BatchParams::servo_poll_hz`], the gauge at
//! [`BatchParams::gauge_poll_hz`], a stop is a goal write of the newest polled position, and
//! every repetition restarts the rig's run when the runner begins to settle (as the recorder
//! asks the virtual rig to).
//!
//! Between those events the mechanics advance in steps of [`BatchParams::mechanics_step_s`];
//! the gauge measures the axial force of the newest equilibrium. One [`Frame`] per output tick
//! ([`BatchParams::rate_hz`], 20 Hz by default) carries what the dataset builder takes from a
//! recording at that tick: the newest strain frame, the newest servo reading, the newest gauge
//! reading, plus the ground truth. The label `contact` is `gauge_force_n >=
//! contact_threshold_n`, as in the paper and in `recording::dataset`.
//!
//! [`BatchParams`]: crate::params::BatchParams
//! [`BatchParams::servo_poll_hz`]: crate::params::BatchParams::servo_poll_hz
//! [`BatchParams::gauge_poll_hz`]: crate::params::BatchParams::gauge_poll_hz
//! [`BatchParams::mechanics_step_s`]: crate::params::BatchParams::mechanics_step_s
//! [`BatchParams::rate_hz`]: crate::params::BatchParams::rate_hz

use actuator::profile::{ProfileParams, Trajectory};
use actuator::units::{BallScrew, Direction};
use experiment::{Action, EventKind, Input, Outcome, Runner, StopReason};
use gauge::sim::{SettableForce, SimGauge};
use serde::{Deserialize, Serialize};

pub use experiment::Phase;

use crate::error::SimError;
use crate::geometry::TestId;
use crate::rig::{MarkerSample, Rig, Truth};

/// What to put in each frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct BatchOptions {
    /// Include the 15 marker positions.
    pub markers: bool,
    /// Include the per-gauge quality factor.
    pub quality: bool,
}

/// One output frame of a protocol run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Frame index within the repetition.
    pub index: u32,
    /// Time since the repetition started (its settle began), s.
    pub time_s: f64,
    /// Device-clock jitter of the strain frame, ms.
    pub strain_jitter_ms: f64,
    /// Whether the interrogator missed its frame here (the strain is the previous one).
    pub strain_missed: bool,
    /// Test id.
    pub test_id: TestId,
    /// Repetition 1..
    pub repetition: u32,
    /// Protocol phase (the runner's).
    #[serde(with = "phase_name")]
    pub phase: Phase,
    /// Motor position as tendon travel from home, mm: the newest servo reading.
    pub motor_mm: f64,
    /// Motor position, ticks from home: the newest servo reading.
    pub motor_ticks: i64,
    /// Gauge reading, N (compression positive): the newest one.
    pub gauge_force_n: f64,
    /// Contact label: gauge reading at or above the contact threshold.
    pub contact: bool,
    /// Ground truth.
    pub truth: Truth,
    /// Strain at each gauge, µε (NaN = dropout, written as `null` in JSON).
    pub strain_ue: Vec<f32>,
    /// Quality factor per gauge (empty unless requested).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub quality: Vec<f32>,
    /// Markers (absent unless requested).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub markers: Option<Vec<MarkerSample>>,
}

/// The phase as its name (`settling`, `approach`, ...), in JSON.
mod phase_name {
    use experiment::Phase;
    use serde::{Deserialize, Deserializer, Serializer};

    const ALL: [Phase; 7] = [
        Phase::NotStarted,
        Phase::Settling,
        Phase::Approach,
        Phase::Stopping,
        Phase::Returning,
        Phase::AbortReturning,
        Phase::Done,
    ];

    pub fn serialize<S: Serializer>(p: &Phase, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(p)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Phase, D::Error> {
        let name = String::deserialize(d)?;
        ALL.into_iter()
            .find(|p| p.to_string() == name)
            .ok_or_else(|| serde::de::Error::custom(format!("unknown phase `{name}`")))
    }
}

/// Longest simulated time of one test id before the run is given up, s.
const MAX_RUN_S: f64 = 3600.0;

const NS: f64 = 1e9;

fn ns(seconds: f64) -> u64 {
    // Positive, finite and far below 2^64 ns (validated parameters).
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let n = (seconds * NS).round().max(1.0) as u64;
    n
}

fn secs(ns: u64) -> f64 {
    #[allow(clippy::cast_precision_loss)] // hours of simulated time in ns: exact enough
    let s = ns as f64 / NS;
    s
}

/// The servo: the XM430's motion profile, read at the recorder's poll rate.
struct Servo {
    traj: Trajectory,
    profile: ProfileParams,
    screw: BallScrew,
    ticks_per_mm: f64,
    /// The newest reading: ticks from home, tendon mm.
    polled: (i64, f64),
}

impl Servo {
    fn new(rig: &Rig, profile_acceleration: u32) -> Self {
        let lead = rig.params().tendon.screw_lead_mm_per_rev;
        let ticks_per_rev = rig.params().tendon.ticks_per_rev;
        Self {
            traj: Trajectory::hold(0, 0.0),
            profile: ProfileParams {
                velocity: 0,
                acceleration: profile_acceleration,
                time_based: false,
                // Never used: the recorder always writes a profile velocity.
                step_speed_ticks_s: 1e5,
            },
            screw: BallScrew {
                lead_mm_per_rev: lead,
                direction: Direction::Normal,
            },
            ticks_per_mm: ticks_per_rev / lead,
            polled: (0, 0.0),
        }
    }

    /// Fractional ticks from home at `t_ns`.
    fn position(&self, t_ns: u64) -> f64 {
        self.traj.sample(t_ns).position
    }

    /// A goal write at `t_ns` (ticks from home).
    fn goal(&mut self, t_ns: u64, goal_ticks: f64) {
        let now = self.traj.sample(t_ns);
        self.traj = Trajectory::plan(t_ns, now.position, now.velocity, goal_ticks, &self.profile);
    }

    /// `clf-rig record`'s move: the profile velocity for `speed_mm_s` and the goal, in one
    /// write.
    fn move_to(&mut self, t_ns: u64, position_mm: f64, speed_mm_s: f64) {
        let units = (self.screw.mm_s_to_rpm(speed_mm_s) / actuator::control_table::RPM_PER_UNIT)
            .round()
            .clamp(1.0, 32_767.0);
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // clamped above
        let units = units as u32;
        self.profile.velocity = units;
        self.goal(t_ns, (position_mm * self.ticks_per_mm).round());
    }

    /// A state read at `t_ns`: the position, and whether the profile is still running.
    fn poll(&mut self, t_ns: u64) -> (f64, bool) {
        let s = self.traj.sample(t_ns);
        #[allow(clippy::cast_possible_truncation)] // a few turns of ticks
        let ticks = s.position.round() as i64;
        #[allow(clippy::cast_precision_loss)]
        let mm = ticks as f64 / self.ticks_per_mm;
        self.polled = (ticks, mm);
        (mm, s.in_progress)
    }
}

/// One test id (or one repetition of it) on the batch rig.
struct Session<'a> {
    rig: &'a mut Rig,
    test: TestId,
    opts: BatchOptions,
    runner: Runner,
    servo: Servo,
    gauge: SimGauge<SettableForce>,
    force: SettableForce,
    /// The repetition the rig runs (the label of the frames).
    repetition: u32,
    /// Added to the runner's repetition to get the rig's (0 for a whole test id).
    repetition_offset: u32,
    last_force_n: f64,
    peak_force_n: f64,
    /// Simulated time of the last mechanics step, ns.
    mech_ns: u64,
    /// Start of the current repetition, ns.
    rep_start_ns: u64,
    frames: Vec<Frame>,
    rep_frames: u32,
    strain: Vec<f64>,
    quality: Vec<f32>,
    last_strain: Vec<f32>,
    outcome: Option<Outcome>,
    error: Option<SimError>,
}

impl Session<'_> {
    /// Carry out the runner's actions at `t_ns`.
    fn execute(&mut self, actions: Vec<Action>, t_ns: u64) {
        for a in actions {
            match a {
                // The recorder holds the newest polled position.
                #[allow(clippy::cast_precision_loss)]
                Action::Stop { .. } => self.servo.goal(t_ns, self.servo.polled.0 as f64),
                Action::MoveTo {
                    position_mm,
                    speed_mm_s,
                    ..
                } => self.servo.move_to(t_ns, position_mm, speed_mm_s),
                Action::TorqueOff { .. } => {
                    let here = self.servo.position(t_ns);
                    self.servo.traj = Trajectory::hold(t_ns, here);
                }
                Action::Event(e) => {
                    if let EventKind::Phase(Phase::Settling) = e.kind {
                        // A new repetition: the rig starts a fresh run (as the recorder asks the
                        // virtual rig to); the servo is at the start position.
                        self.repetition = e.repetition + self.repetition_offset;
                        self.rep_start_ns = t_ns;
                        self.rep_frames = 0;
                        self.peak_force_n = f64::NEG_INFINITY;
                        let r = self
                            .rig
                            .set_test(Some(self.test))
                            .and_then(|()| self.rig.start_run(self.repetition));
                        if let Err(err) = r {
                            self.error.get_or_insert(err);
                        }
                    }
                }
                Action::Finished(o) => self.outcome = Some(o),
            }
        }
    }

    fn feed(&mut self, input: Input, t_ns: u64) {
        let actions = self.runner.handle(input);
        self.execute(actions, t_ns);
    }

    /// Advance the mechanics to `t_ns` with the servo's position there.
    fn mechanics(&mut self, t_ns: u64) -> Result<(), SimError> {
        let dt = secs(t_ns.saturating_sub(self.mech_ns));
        let travel = self.rig.ticks_to_travel(self.servo.position(t_ns));
        self.rig.step(dt, travel).map_err(|e| SimError::InRun {
            test_id: self.test.to_string(),
            repetition: self.repetition,
            source: Box::new(e),
        })?;
        self.mech_ns = t_ns;
        self.force.set(self.rig.truth().axial_force_n);
        Ok(())
    }

    fn gauge_reading(&mut self, t_ns: u64) {
        let f = self.gauge.current_reading_n(t_ns);
        self.last_force_n = f;
        self.peak_force_n = self.peak_force_n.max(f);
        self.feed(
            Input::Force {
                now_ns: t_ns,
                force_n: f,
            },
            t_ns,
        );
    }

    fn servo_reading(&mut self, t_ns: u64) {
        let (position_mm, moving) = self.servo.poll(t_ns);
        self.feed(
            Input::Actuator {
                now_ns: t_ns,
                position_mm,
                moving,
                hardware_error: 0,
                alert: false,
            },
            t_ns,
        );
    }

    fn frame(&mut self, t_ns: u64) {
        let truth = self.rig.truth();
        let (missed, jitter_ns) = self.rig.frame_timing();
        self.rig
            .measured_strain(&mut self.strain, &mut self.quality);
        #[allow(clippy::cast_possible_truncation)] // µε fit f32
        if !missed || self.last_strain.is_empty() {
            self.last_strain = self.strain.iter().map(|&e| e as f32).collect();
        }
        let markers = self.opts.markers.then(|| self.rig.markers());
        let threshold = self.runner.params().procedure.contact_threshold_n;
        let (motor_ticks, motor_mm) = self.servo.polled;
        #[allow(clippy::cast_precision_loss)]
        self.frames.push(Frame {
            index: self.rep_frames,
            time_s: secs(t_ns.saturating_sub(self.rep_start_ns)),
            strain_jitter_ms: jitter_ns as f64 * 1e-6,
            strain_missed: missed,
            test_id: self.test,
            repetition: self.repetition,
            phase: self.runner.phase(),
            motor_mm,
            motor_ticks,
            gauge_force_n: self.last_force_n,
            contact: self.last_force_n >= threshold,
            truth,
            strain_ue: self.last_strain.clone(),
            quality: if self.opts.quality {
                self.quality.clone()
            } else {
                Vec::new()
            },
            markers,
        });
        self.rep_frames += 1;
        self.feed(
            Input::Strain {
                now_ns: t_ns,
                sequence: self.rep_frames,
            },
            t_ns,
        );
    }

    fn error_of(&self, outcome: &Outcome) -> Option<SimError> {
        let Outcome::Aborted { reason, .. } = outcome else {
            return None;
        };
        let p = self.runner.params();
        Some(match reason {
            StopReason::NoContact { .. } => SimError::StopForceNotReached {
                test_id: self.test.to_string(),
                repetition: self.repetition,
                stop_force_n: p.procedure.stop_force_n,
                max_travel_mm: p.procedure.max_approach_mm,
                peak_force_n: self.peak_force_n,
            },
            other => SimError::ProtocolAborted {
                test_id: self.test.to_string(),
                repetition: self.repetition,
                reason: other.to_string(),
            },
        })
    }

    /// Run the runner to its end in simulated time.
    fn run(mut self) -> Result<Vec<Frame>, SimError> {
        let b = self.rig.params().batch.clone();
        let mech = ns(b.mechanics_step_s);
        let gauge_dt = ns(1.0 / b.gauge_poll_hz);
        let servo_dt = ns(1.0 / b.servo_poll_hz);
        let frame_dt = ns(1.0 / b.rate_hz);
        // The gauge samples at rest, then `record` tares it (`gauge.zero_on_start`).
        let mut t = ns(b.tare_after_s);
        self.mechanics(0)?;
        self.mechanics(t)?;
        let _ = self.gauge.handle_line("Z", t);
        let start = self.runner.start(t);
        self.execute(start, t);
        self.servo_reading(t);
        self.gauge_reading(t);
        let (mut next_mech, mut next_gauge, mut next_servo, mut next_frame) =
            (t + mech, t + gauge_dt, t + servo_dt, t);
        let end = t + ns(MAX_RUN_S);
        while self.outcome.is_none() {
            if let Some(e) = self.error.take() {
                return Err(e);
            }
            t = next_mech.min(next_gauge).min(next_servo).min(next_frame);
            if t > end {
                return Err(SimError::ProtocolAborted {
                    test_id: self.test.to_string(),
                    repetition: self.repetition,
                    reason: format!("not finished after {MAX_RUN_S} s of simulated time"),
                });
            }
            if t == next_mech {
                self.mechanics(t)?;
                next_mech += mech;
            }
            if t == next_frame {
                self.frame(t);
                next_frame += frame_dt;
            }
            if t == next_servo {
                self.servo_reading(t);
                next_servo += servo_dt;
            }
            if t == next_gauge {
                self.gauge_reading(t);
                next_gauge += gauge_dt;
            }
            self.feed(Input::Tick { now_ns: t }, t);
        }
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        match self.outcome.as_ref().and_then(|o| self.error_of(o)) {
            Some(e) => Err(e),
            None => Ok(self.frames),
        }
    }
}

fn session(
    rig: &mut Rig,
    test: TestId,
    repetitions: u32,
    repetition_offset: u32,
    opts: BatchOptions,
) -> Result<Session<'_>, SimError> {
    rig.set_test(Some(test))?;
    rig.start_run(1 + repetition_offset)?;
    let mut params = rig.params().protocol.clone();
    params.procedure.repetitions = repetitions;
    let force = SettableForce::new(0.0);
    let gauge_config = rig.params().gauge.sim_config(gauge::sim::SimConfig {
        seed: rig.gauge_seed(repetition_offset),
        ..gauge::sim::SimConfig::default()
    });
    let servo = Servo::new(rig, rig.params().batch.profile_acceleration);
    Ok(Session {
        runner: Runner::new(params, test.to_string()),
        servo,
        gauge: SimGauge::new(gauge_config, force.clone()),
        force,
        test,
        opts,
        repetition: 1 + repetition_offset,
        repetition_offset,
        last_force_n: f64::NAN,
        peak_force_n: f64::NEG_INFINITY,
        mech_ns: 0,
        rep_start_ns: 0,
        frames: Vec::new(),
        rep_frames: 0,
        strain: Vec::new(),
        quality: Vec::new(),
        last_strain: Vec::new(),
        outcome: None,
        error: None,
        rig,
    })
}

/// Run one repetition of the protocol for `test` (the runner with one repetition, the rig's
/// run `repetition`, the gauge tared at its start) and return its frames.
pub fn run_repetition(
    rig: &mut Rig,
    test: TestId,
    repetition: u32,
    opts: BatchOptions,
) -> Result<Vec<Frame>, SimError> {
    session(rig, test, 1, repetition.saturating_sub(1), opts)?.run()
}

/// Run every repetition of `test` (1..=`protocol.procedure.repetitions`) as `clf-rig record`
/// runs one test id: one runner, the gauge tared once at the start.
pub fn run_test(rig: &mut Rig, test: TestId, opts: BatchOptions) -> Result<Vec<Frame>, SimError> {
    let reps = rig.params().protocol.procedure.repetitions;
    session(rig, test, reps, 0, opts)?.run()
}
