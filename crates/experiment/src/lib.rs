//! The experiment protocol of the paper (section II-E) as a pure state machine.
//!
//! For each repetition the motor pulls the tendon slowly until the gauge reads the stop force
//! (0.10 N), stops, returns to the start position and lets the manipulator settle. The runner
//! takes time and device observations as [`Input`]s and answers with [`Action`]s for the
//! application to carry out; it never reads a clock or touches a device, so every interlock is
//! tested without hardware or real time.
//!
//! Time is whatever the caller says it is: `clf-rig record` passes host time, a simulation may
//! pass its own simulated clock. Nothing here depends on the wall clock or on I/O.
//!
//! # Interlocks
//! Each one emits [`Action::Stop`] (hold the present position) *before* anything else, then an
//! event naming the cause:
//! - force at or above the hard limit ([`StopReason::ForceLimit`]);
//! - no gauge reading for longer than the gauge silence timeout ([`StopReason::GaugeSilent`]);
//! - no strain frame for longer than the strain silence timeout ([`StopReason::StrainLost`]);
//! - a servo hardware error or alert bit ([`StopReason::ServoFault`]); the motor is then put
//!   torque-off instead of being driven home;
//! - the motor outside the travel limits ([`StopReason::TravelLimit`]);
//! - the approach reaching its maximum travel without the stop force ([`StopReason::NoContact`]);
//! - a device error reported by a driver ([`StopReason::DeviceError`]);
//! - an operator stop: Ctrl-C or SIGTERM ([`StopReason::Operator`]).
//!
//! # Motion that stops when its commander dies
//! The approach is not one long move toward its end point: on every servo reading the runner
//! moves the goal on to at most [`ProtocolParams::approach_lead_s`] of travel (at the approach
//! speed) beyond the reported position. If the program carrying out the actions dies, or stops
//! reading the servo, the servo reaches the last goal within that time and stands still, short
//! of the obstacle's next fraction of a millimetre. (The servo's own Bus Watchdog, armed by the
//! driver, stops every other move as well.)
//!
//! After an interlock the runner returns the motor to the start position when it is safe to
//! (`return_after_abort`, and the servo is healthy) and then finishes with
//! [`Outcome::Aborted`]. A second operator stop during that return turns the torque off at once.

use std::fmt;

/// The test procedure: speeds, forces, repetitions, positions and settle time. `clf-rig`'s
/// `[protocol]` section deserializes into it (and checks the ranges there); the virtual rig's
/// batch mode runs the same values.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Procedure {
    /// Tendon speed while approaching the obstacle, mm/s.
    pub approach_speed_mm_s: f64,
    /// Tendon speed when returning to the start position, mm/s.
    pub return_speed_mm_s: f64,
    /// Force at which the approach stops, N (paper: 0.10 N).
    pub stop_force_n: f64,
    /// Force at and above which a sample counts as contact, N (paper: 0.01 N).
    pub contact_threshold_n: f64,
    /// Repetitions per test id (paper: 3).
    pub repetitions: u32,
    /// Position the motor starts from and returns to, mm of tendon travel.
    pub start_position_mm: f64,
    /// Largest approach travel from the start position before giving up, mm.
    pub max_approach_mm: f64,
    /// Distance from the start position that counts as returned, mm.
    pub return_tolerance_mm: f64,
    /// Time to let the manipulator settle before each approach, s.
    pub settle_s: f64,
}

impl Default for Procedure {
    fn default() -> Self {
        Self {
            approach_speed_mm_s: 0.5,
            return_speed_mm_s: 2.0,
            stop_force_n: 0.10,
            contact_threshold_n: 0.01,
            repetitions: 3,
            start_position_mm: 0.0,
            max_approach_mm: 14.0,
            return_tolerance_mm: 0.05,
            settle_s: 2.0,
        }
    }
}

/// Protocol and safety parameters: the [`Procedure`] and the limits its interlocks enforce.
/// `clf-rig` fills them from its configuration file and checks their ranges there.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProtocolParams {
    /// The test procedure.
    pub procedure: Procedure,
    /// Force that stops everything at once, N.
    pub hard_force_limit_n: f64,
    /// Longest tolerated gap between gauge readings, s.
    pub gauge_silence_s: f64,
    /// Longest tolerated gap between strain frames, s.
    pub strain_silence_s: f64,
    /// Software travel limits of the ball screw, mm.
    pub travel_min_mm: f64,
    /// Software travel limits of the ball screw, mm.
    pub travel_max_mm: f64,
    /// Drive back to the start position after an interlock when the servo is healthy.
    pub return_after_abort: bool,
    /// How far an approach goal may lead the servo's reported position, in seconds of travel at
    /// the approach speed: the servo runs on at most this long after its commander dies. It must
    /// cover the time between two servo readings plus the reading's age and the servo's
    /// deceleration, or the approach slows down (see `clf-rig record`).
    pub approach_lead_s: f64,
}

impl Default for ProtocolParams {
    fn default() -> Self {
        Self {
            procedure: Procedure::default(),
            hard_force_limit_n: 0.30,
            gauge_silence_s: 0.25,
            strain_silence_s: 0.5,
            travel_min_mm: -1.0,
            travel_max_mm: 16.0,
            return_after_abort: true,
            approach_lead_s: 0.06,
        }
    }
}

/// An observation or a tick handed to the runner. Every input carries host time in ns.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// Time passes; timeouts are checked.
    Tick { now_ns: u64 },
    /// A gauge reading, sign convention applied (positive = the manipulator pushes the probe).
    Force { now_ns: u64, force_n: f64 },
    /// A servo state reading.
    Actuator {
        now_ns: u64,
        position_mm: f64,
        moving: bool,
        /// Hardware Error Status (control table 70); 0 when healthy.
        hardware_error: u8,
        /// The alert bit of the last status packet.
        alert: bool,
    },
    /// A strain frame arrived.
    Strain { now_ns: u64, sequence: u32 },
    /// A driver gave up on its device.
    DeviceError {
        now_ns: u64,
        device: Device,
        message: String,
    },
    /// Ctrl-C, SIGTERM or an operator's stop.
    OperatorStop { now_ns: u64 },
}

impl Input {
    fn now_ns(&self) -> u64 {
        match self {
            Input::Tick { now_ns }
            | Input::Force { now_ns, .. }
            | Input::Actuator { now_ns, .. }
            | Input::Strain { now_ns, .. }
            | Input::DeviceError { now_ns, .. }
            | Input::OperatorStop { now_ns } => *now_ns,
        }
    }
}

/// The rig's devices, as named in events.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Device {
    Interrogator,
    Motor,
    Gauge,
    Mocap,
}

impl fmt::Display for Device {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Device::Interrogator => "interrogator",
            Device::Motor => "motor",
            Device::Gauge => "gauge",
            Device::Mocap => "mocap",
        })
    }
}

/// What the application must do, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Hold the present position now (goal = present position).
    Stop { cause: StopCause },
    /// Move to `position_mm` at `speed_mm_s`.
    MoveTo {
        position_mm: f64,
        speed_mm_s: f64,
        why: MoveReason,
    },
    /// Disable torque: the servo cannot be trusted to move, or the operator insists.
    TorqueOff { cause: StopCause },
    /// Log this on `/protocol/event`.
    Event(ProtocolEvent),
    /// The run is over; close the recording.
    Finished(Outcome),
}

/// Why the motor is commanded somewhere (logged on `/actuator/command`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MoveReason {
    Approach,
    Return,
    AbortReturn,
}

impl fmt::Display for MoveReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            MoveReason::Approach => "approach",
            MoveReason::Return => "return",
            MoveReason::AbortReturn => "abort-return",
        })
    }
}

/// The phase the runner is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    NotStarted,
    Settling,
    Approach,
    Stopping,
    Returning,
    AbortReturning,
    Done,
}

impl fmt::Display for Phase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Phase::NotStarted => "not-started",
            Phase::Settling => "settling",
            Phase::Approach => "approach",
            Phase::Stopping => "stopping",
            Phase::Returning => "returning",
            Phase::AbortReturning => "abort-returning",
            Phase::Done => "done",
        })
    }
}

/// Why the motor is stopped ([`Action::Stop`]) or switched off ([`Action::TorqueOff`]).
#[derive(Debug, Clone, PartialEq)]
pub enum StopCause {
    /// The approach reached the stop force: the normal end of an approach.
    StopForce { force_n: f64, stop_force_n: f64 },
    /// An interlock tripped.
    Interlock(StopReason),
    /// A second operator stop while returning after an abort: no more motion at all.
    SecondOperatorStop,
}

impl fmt::Display for StopCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StopCause::StopForce {
                force_n,
                stop_force_n,
            } => write!(
                f,
                "force {force_n:.4} N reached the stop force {stop_force_n:.4} N"
            ),
            StopCause::Interlock(reason) => reason.fmt(f),
            StopCause::SecondOperatorStop => f.write_str("second operator stop during the return"),
        }
    }
}

/// Why a run stopped early.
#[derive(Debug, Clone, PartialEq)]
pub enum StopReason {
    ForceLimit {
        force_n: f64,
        limit_n: f64,
    },
    GaugeSilent {
        silent_s: f64,
        limit_s: f64,
    },
    StrainLost {
        silent_s: f64,
        limit_s: f64,
    },
    ServoFault {
        hardware_error: u8,
        alert: bool,
    },
    TravelLimit {
        position_mm: f64,
        min_mm: f64,
        max_mm: f64,
    },
    NoContact {
        travel_mm: f64,
        force_n: f64,
    },
    DeviceError {
        device: Device,
        message: String,
    },
    Operator,
}

impl StopReason {
    /// A short machine-readable name (`force-limit`, `operator-stop`, ...), logged as the
    /// event's name.
    pub fn kind(&self) -> &'static str {
        match self {
            StopReason::ForceLimit { .. } => "force-limit",
            StopReason::GaugeSilent { .. } => "gauge-silent",
            StopReason::StrainLost { .. } => "strain-lost",
            StopReason::ServoFault { .. } => "servo-fault",
            StopReason::TravelLimit { .. } => "travel-limit",
            StopReason::NoContact { .. } => "no-contact",
            StopReason::DeviceError { .. } => "device-error",
            StopReason::Operator => "operator-stop",
        }
    }

    /// The motor must not be driven after this fault.
    fn servo_untrusted(&self) -> bool {
        matches!(
            self,
            StopReason::ServoFault { .. }
                | StopReason::TravelLimit { .. }
                | StopReason::DeviceError {
                    device: Device::Motor,
                    ..
                }
        )
    }
}

impl fmt::Display for StopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StopReason::ForceLimit { force_n, limit_n } => {
                write!(
                    f,
                    "force {force_n:.4} N reached the hard limit {limit_n:.4} N"
                )
            }
            StopReason::GaugeSilent { silent_s, limit_s } => write!(
                f,
                "no gauge reading for {:.0} ms (limit {:.0} ms)",
                silent_s * 1e3,
                limit_s * 1e3
            ),
            StopReason::StrainLost { silent_s, limit_s } => write!(
                f,
                "no strain frame for {:.0} ms (limit {:.0} ms)",
                silent_s * 1e3,
                limit_s * 1e3
            ),
            StopReason::ServoFault {
                hardware_error,
                alert,
            } => write!(
                f,
                "servo hardware error status 0x{hardware_error:02X} (alert bit {alert})"
            ),
            StopReason::TravelLimit {
                position_mm,
                min_mm,
                max_mm,
            } => write!(
                f,
                "motor at {position_mm:.3} mm is outside the travel limits [{min_mm:.3}, {max_mm:.3}] mm"
            ),
            StopReason::NoContact { travel_mm, force_n } => write!(
                f,
                "approach travelled {travel_mm:.3} mm without reaching the stop force (last force {force_n:.4} N)"
            ),
            StopReason::DeviceError { device, message } => write!(f, "{device} failed: {message}"),
            StopReason::Operator => f.write_str("operator stop (Ctrl-C or SIGTERM)"),
        }
    }
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Every repetition reached the stop force and returned.
    Completed { repetitions: u32 },
    /// An interlock ended the run; `returned` tells whether the motor made it back to start.
    Aborted { reason: StopReason, returned: bool },
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Outcome::Completed { repetitions } => {
                write!(f, "completed {repetitions} repetitions")
            }
            Outcome::Aborted { reason, returned } => write!(
                f,
                "aborted: {reason}; motor {}",
                if *returned {
                    "returned to start"
                } else {
                    "held where it stopped"
                }
            ),
        }
    }
}

/// What happened, with its figures.
#[derive(Debug, Clone, PartialEq)]
pub enum EventKind {
    /// A phase begins.
    Phase(Phase),
    /// The approach reached the stop force.
    StopForce { force_n: f64, stop_force_n: f64 },
    /// A repetition is back at the start position; its peak force.
    Peak { peak_force_n: f64 },
    /// An interlock tripped (the motor was stopped just before).
    Interlock(StopReason),
    /// The run is over.
    Finished(Outcome),
}

impl EventKind {
    /// A short machine-readable name: `phase`, `stop-force`, `peak`, the interlock's
    /// [`StopReason::kind`], `finished`.
    pub fn name(&self) -> &'static str {
        match self {
            EventKind::Phase(_) => "phase",
            EventKind::StopForce { .. } => "stop-force",
            EventKind::Peak { .. } => "peak",
            EventKind::Interlock(reason) => reason.kind(),
            EventKind::Finished(_) => "finished",
        }
    }
}

/// The event's detail, for people: the phase name, a force, the interlock or the outcome.
impl fmt::Display for EventKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EventKind::Phase(phase) => phase.fmt(f),
            EventKind::StopForce { force_n, .. } => write!(f, "{force_n:.4} N"),
            EventKind::Peak { peak_force_n } => write!(f, "{peak_force_n:.4} N"),
            EventKind::Interlock(reason) => reason.fmt(f),
            EventKind::Finished(outcome) => outcome.fmt(f),
        }
    }
}

/// One entry of `/protocol/event`.
#[derive(Debug, Clone, PartialEq)]
pub struct ProtocolEvent {
    pub host_time_ns: u64,
    pub test_id: String,
    pub repetition: u32,
    /// The phase the runner is in once the event has happened.
    pub phase: Phase,
    pub kind: EventKind,
}

/// Per-repetition summary, kept for the operator display and tests.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RepetitionSummary {
    pub peak_force_n: f64,
    pub stop_position_mm: f64,
    pub returned_position_mm: f64,
    /// Host time of the reading that crossed the stop force.
    pub stop_trigger_ns: u64,
}

/// The protocol runner for one test id.
#[derive(Debug)]
pub struct Runner {
    params: ProtocolParams,
    test_id: String,
    phase: Phase,
    repetition: u32,
    phase_since_ns: u64,
    started_ns: u64,
    last_force: Option<(u64, f64)>,
    last_strain_ns: Option<u64>,
    /// Newest reported motor position, mm.
    last_position_mm: Option<f64>,
    /// The newest approach goal sent, mm.
    approach_goal_mm: f64,
    abort: Option<StopReason>,
    summaries: Vec<RepetitionSummary>,
    current: RepetitionSummary,
}

impl Runner {
    pub fn new(params: ProtocolParams, test_id: impl Into<String>) -> Self {
        Self {
            params,
            test_id: test_id.into(),
            phase: Phase::NotStarted,
            repetition: 0,
            phase_since_ns: 0,
            started_ns: 0,
            last_force: None,
            last_strain_ns: None,
            last_position_mm: None,
            approach_goal_mm: f64::NEG_INFINITY,
            abort: None,
            summaries: Vec::new(),
            current: RepetitionSummary::default(),
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    pub fn repetition(&self) -> u32 {
        self.repetition
    }

    pub fn params(&self) -> &ProtocolParams {
        &self.params
    }

    /// Completed repetitions so far.
    pub fn summaries(&self) -> &[RepetitionSummary] {
        &self.summaries
    }

    /// The newest force reading, if any.
    pub fn last_force_n(&self) -> Option<f64> {
        self.last_force.map(|(_, f)| f)
    }

    pub fn is_done(&self) -> bool {
        self.phase == Phase::Done
    }

    /// Begin the run: the first repetition starts with a settle.
    pub fn start(&mut self, now_ns: u64) -> Vec<Action> {
        let mut out = Vec::new();
        if self.phase != Phase::NotStarted {
            return out;
        }
        self.started_ns = now_ns;
        self.repetition = 1;
        self.current = RepetitionSummary::default();
        self.enter(Phase::Settling, now_ns, &mut out);
        out
    }

    /// Feed one input; returns what to do, in order.
    pub fn handle(&mut self, input: Input) -> Vec<Action> {
        let mut out = Vec::new();
        if matches!(self.phase, Phase::Done | Phase::NotStarted) {
            return out;
        }
        let now = input.now_ns();
        match input {
            Input::Tick { .. } => {}
            Input::Force { force_n, .. } => {
                self.last_force = Some((now, force_n));
                self.on_force(now, force_n, &mut out);
            }
            Input::Actuator {
                position_mm,
                moving,
                hardware_error,
                alert,
                ..
            } => {
                self.last_position_mm = Some(position_mm);
                if hardware_error != 0 || alert {
                    self.trip(
                        StopReason::ServoFault {
                            hardware_error,
                            alert,
                        },
                        now,
                        &mut out,
                    );
                } else if position_mm < self.params.travel_min_mm
                    || position_mm > self.params.travel_max_mm
                {
                    self.trip(
                        StopReason::TravelLimit {
                            position_mm,
                            min_mm: self.params.travel_min_mm,
                            max_mm: self.params.travel_max_mm,
                        },
                        now,
                        &mut out,
                    );
                } else {
                    self.on_actuator(now, position_mm, moving, &mut out);
                }
            }
            Input::Strain { .. } => self.last_strain_ns = Some(now),
            Input::DeviceError {
                device, message, ..
            } => self.trip(StopReason::DeviceError { device, message }, now, &mut out),
            Input::OperatorStop { .. } => {
                if self.phase == Phase::AbortReturning {
                    // A second stop while returning: no more motion at all.
                    out.push(Action::Stop {
                        cause: StopCause::SecondOperatorStop,
                    });
                    out.push(Action::TorqueOff {
                        cause: StopCause::SecondOperatorStop,
                    });
                    self.finish(false, now, &mut out);
                } else {
                    self.trip(StopReason::Operator, now, &mut out);
                }
            }
        }
        if self.phase != Phase::Done {
            self.check_timeouts(now, &mut out);
        }
        out
    }

    fn on_force(&mut self, now: u64, force_n: f64, out: &mut Vec<Action>) {
        if force_n >= self.params.hard_force_limit_n {
            self.trip(
                StopReason::ForceLimit {
                    force_n,
                    limit_n: self.params.hard_force_limit_n,
                },
                now,
                out,
            );
            return;
        }
        if matches!(self.phase, Phase::Approach | Phase::Stopping) {
            self.current.peak_force_n = self.current.peak_force_n.max(force_n);
        }
        if self.phase == Phase::Approach && force_n >= self.params.procedure.stop_force_n {
            let stop_force_n = self.params.procedure.stop_force_n;
            out.push(Action::Stop {
                cause: StopCause::StopForce {
                    force_n,
                    stop_force_n,
                },
            });
            self.current.stop_trigger_ns = now;
            self.current.stop_position_mm = self.last_position_mm.unwrap_or(f64::NAN);
            self.event(
                now,
                EventKind::StopForce {
                    force_n,
                    stop_force_n,
                },
                out,
            );
            self.enter(Phase::Stopping, now, out);
        }
    }

    fn on_actuator(&mut self, now: u64, position_mm: f64, moving: bool, out: &mut Vec<Action>) {
        let p = &self.params;
        match self.phase {
            Phase::Approach => {
                let travel = position_mm - p.procedure.start_position_mm;
                if travel >= p.procedure.max_approach_mm - p.procedure.return_tolerance_mm
                    && !moving
                {
                    let force_n = self.last_force.map(|(_, f)| f).unwrap_or(f64::NAN);
                    self.trip(
                        StopReason::NoContact {
                            travel_mm: travel,
                            force_n,
                        },
                        now,
                        out,
                    );
                } else {
                    self.advance_approach(position_mm, out);
                }
            }
            Phase::Stopping => {
                // Only a reading taken after the stop counts: wait for the servo to report
                // standing still at least once after the stop was commanded.
                if now > self.phase_since_ns && !moving {
                    self.current.stop_position_mm = position_mm;
                    let speed = p.procedure.return_speed_mm_s;
                    out.push(Action::MoveTo {
                        position_mm: p.procedure.start_position_mm,
                        speed_mm_s: speed,
                        why: MoveReason::Return,
                    });
                    self.enter(Phase::Returning, now, out);
                }
            }
            Phase::Returning | Phase::AbortReturning => {
                if now > self.phase_since_ns
                    && !moving
                    && (position_mm - p.procedure.start_position_mm).abs()
                        <= p.procedure.return_tolerance_mm
                {
                    if self.phase == Phase::AbortReturning {
                        self.finish(true, now, out);
                    } else {
                        self.current.returned_position_mm = position_mm;
                        self.event(
                            now,
                            EventKind::Peak {
                                peak_force_n: self.current.peak_force_n,
                            },
                            out,
                        );
                        self.summaries.push(self.current);
                        if self.repetition >= p.procedure.repetitions {
                            self.finish(true, now, out);
                        } else {
                            self.repetition += 1;
                            self.current = RepetitionSummary::default();
                            self.enter(Phase::Settling, now, out);
                        }
                    }
                }
            }
            Phase::NotStarted | Phase::Settling | Phase::Done => {}
        }
    }

    fn check_timeouts(&mut self, now: u64, out: &mut Vec<Action>) {
        let p = &self.params;
        // Silence is measured from the later of the last reading and the run start, so a
        // device that never spoke trips as well.
        let since = |last: Option<u64>, start: u64| secs(now.saturating_sub(last.unwrap_or(start)));
        let gauge_silent = since(self.last_force.map(|(t, _)| t), self.started_ns);
        let strain_silent = since(self.last_strain_ns, self.started_ns);
        let in_abort = self.phase == Phase::AbortReturning;
        if !in_abort && gauge_silent > p.gauge_silence_s {
            let limit_s = p.gauge_silence_s;
            self.trip(
                StopReason::GaugeSilent {
                    silent_s: gauge_silent,
                    limit_s,
                },
                now,
                out,
            );
        } else if !in_abort && strain_silent > p.strain_silence_s {
            let limit_s = p.strain_silence_s;
            self.trip(
                StopReason::StrainLost {
                    silent_s: strain_silent,
                    limit_s,
                },
                now,
                out,
            );
        } else if self.phase == Phase::Settling
            && secs(now.saturating_sub(self.phase_since_ns)) >= self.params.procedure.settle_s
        {
            let from = self
                .last_position_mm
                .unwrap_or(self.params.procedure.start_position_mm);
            self.approach_goal_mm = f64::NEG_INFINITY;
            self.advance_approach(from, out);
            self.enter(Phase::Approach, now, out);
        }
    }

    /// The approach goal for a servo at `position_mm`: the lead ahead, never past the end.
    pub fn approach_goal_mm(&self, position_mm: f64) -> f64 {
        let p = &self.params;
        let end = p.procedure.start_position_mm + p.procedure.max_approach_mm;
        (position_mm + p.procedure.approach_speed_mm_s * p.approach_lead_s).min(end)
    }

    /// Move the approach goal on, if the servo has moved on enough to be worth a write.
    fn advance_approach(&mut self, position_mm: f64, out: &mut Vec<Action>) {
        /// Smallest goal change worth a write, mm (two ticks on a 2 mm lead).
        const MIN_STEP_MM: f64 = 1e-3;
        if !position_mm.is_finite() {
            return;
        }
        let goal = self.approach_goal_mm(position_mm);
        let end = self.params.procedure.start_position_mm + self.params.procedure.max_approach_mm;
        let last_step = goal >= end && self.approach_goal_mm < end;
        if goal > self.approach_goal_mm + MIN_STEP_MM || last_step {
            self.approach_goal_mm = goal;
            out.push(Action::MoveTo {
                position_mm: goal,
                speed_mm_s: self.params.procedure.approach_speed_mm_s,
                why: MoveReason::Approach,
            });
        }
    }

    /// An interlock: stop first, say why, then return or switch off.
    fn trip(&mut self, reason: StopReason, now: u64, out: &mut Vec<Action>) {
        if self.abort.is_some() {
            // Already aborting: only faults that forbid motion change anything.
            if reason.servo_untrusted() && self.phase == Phase::AbortReturning {
                out.push(Action::Stop {
                    cause: StopCause::Interlock(reason.clone()),
                });
                out.push(Action::TorqueOff {
                    cause: StopCause::Interlock(reason.clone()),
                });
                self.event(now, EventKind::Interlock(reason), out);
                self.finish(false, now, out);
            }
            return;
        }
        out.push(Action::Stop {
            cause: StopCause::Interlock(reason.clone()),
        });
        self.event(now, EventKind::Interlock(reason.clone()), out);
        let untrusted = reason.servo_untrusted();
        self.abort = Some(reason.clone());
        if untrusted {
            out.push(Action::TorqueOff {
                cause: StopCause::Interlock(reason),
            });
            self.finish(false, now, out);
        } else if self.params.return_after_abort {
            out.push(Action::MoveTo {
                position_mm: self.params.procedure.start_position_mm,
                speed_mm_s: self.params.procedure.return_speed_mm_s,
                why: MoveReason::AbortReturn,
            });
            self.enter(Phase::AbortReturning, now, out);
        } else {
            self.finish(false, now, out);
        }
    }

    fn finish(&mut self, returned: bool, now: u64, out: &mut Vec<Action>) {
        let outcome = match self.abort.clone() {
            Some(reason) => Outcome::Aborted { reason, returned },
            None => Outcome::Completed {
                repetitions: self.summaries.len() as u32,
            },
        };
        self.event(now, EventKind::Finished(outcome.clone()), out);
        self.phase = Phase::Done;
        out.push(Action::Finished(outcome));
    }

    fn enter(&mut self, phase: Phase, now: u64, out: &mut Vec<Action>) {
        self.phase = phase;
        self.phase_since_ns = now;
        self.event(now, EventKind::Phase(phase), out);
    }

    fn event(&self, now: u64, kind: EventKind, out: &mut Vec<Action>) {
        out.push(Action::Event(ProtocolEvent {
            host_time_ns: now,
            test_id: self.test_id.clone(),
            repetition: self.repetition,
            phase: self.phase,
            kind,
        }));
    }
}

fn secs(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    /// A plant for the runner: a servo that moves at the commanded speed and a spring-like
    /// obstacle that pushes back past `contact_mm`.
    struct Plant {
        position: f64,
        goal: f64,
        speed: f64,
        contact_mm: f64,
        stiffness_n_per_mm: f64,
        torque: bool,
    }

    impl Plant {
        fn new() -> Self {
            Self {
                position: 0.0,
                goal: 0.0,
                speed: 0.0,
                contact_mm: 6.0,
                stiffness_n_per_mm: 0.05,
                torque: true,
            }
        }
        fn force(&self) -> f64 {
            ((self.position - self.contact_mm) * self.stiffness_n_per_mm).max(0.0)
        }
        fn moving(&self) -> bool {
            self.torque && (self.goal - self.position).abs() > 1e-9
        }
        fn step(&mut self, dt: f64) {
            if !self.torque {
                return;
            }
            let d = self.goal - self.position;
            let max = self.speed * dt;
            self.position += d.clamp(-max, max);
        }
        fn apply(&mut self, actions: &[Action]) {
            for a in actions {
                match a {
                    Action::Stop { .. } => self.goal = self.position,
                    Action::MoveTo {
                        position_mm,
                        speed_mm_s,
                        ..
                    } => {
                        self.goal = *position_mm;
                        self.speed = *speed_mm_s;
                    }
                    Action::TorqueOff { .. } => self.torque = false,
                    Action::Event(_) | Action::Finished(_) => {}
                }
            }
        }
    }

    struct Faults {
        gauge_silent_after_ns: Option<u64>,
        strain_silent_after_ns: Option<u64>,
        hardware_error_at_ns: Option<u64>,
        force_spike_at_ns: Option<u64>,
    }

    impl Faults {
        fn none() -> Self {
            Self {
                gauge_silent_after_ns: None,
                strain_silent_after_ns: None,
                hardware_error_at_ns: None,
                force_spike_at_ns: None,
            }
        }
    }

    /// Run the runner against the plant at 100 Hz gauge/actuator/strain rates until it is done
    /// or `max_s` passes. Returns every action in order and the plant.
    fn simulate(
        params: ProtocolParams,
        mut plant: Plant,
        faults: Faults,
        operator_stop_at_ns: Option<u64>,
        max_s: f64,
    ) -> (Vec<Action>, Plant, Runner) {
        let mut r = Runner::new(params, "cv3");
        let mut all = r.start(0);
        plant.apply(&all);
        let dt_ns = 10 * MS;
        let mut now = 0;
        while !r.is_done() && secs(now) < max_s {
            now += dt_ns;
            plant.step(dt_ns as f64 * 1e-9);
            let mut inputs = vec![Input::Tick { now_ns: now }];
            if faults.gauge_silent_after_ns.is_none_or(|t| now < t) {
                let spike = faults.force_spike_at_ns.is_some_and(|t| now >= t);
                let force_n = if spike { 1.0 } else { plant.force() };
                inputs.push(Input::Force {
                    now_ns: now,
                    force_n,
                });
            }
            if faults.strain_silent_after_ns.is_none_or(|t| now < t) {
                inputs.push(Input::Strain {
                    now_ns: now,
                    sequence: (now / dt_ns) as u32,
                });
            }
            let hw = faults.hardware_error_at_ns.is_some_and(|t| now >= t);
            inputs.push(Input::Actuator {
                now_ns: now,
                position_mm: plant.position,
                moving: plant.moving(),
                hardware_error: if hw { 0x20 } else { 0 },
                alert: hw,
            });
            if operator_stop_at_ns == Some(now) {
                inputs.push(Input::OperatorStop { now_ns: now });
            }
            for input in inputs {
                let actions = r.handle(input);
                plant.apply(&actions);
                all.extend(actions);
            }
        }
        (all, plant, r)
    }

    fn finished(actions: &[Action]) -> Option<&Outcome> {
        actions.iter().find_map(|a| match a {
            Action::Finished(o) => Some(o),
            _ => None,
        })
    }

    /// The first action after the interlock event must have been a stop.
    fn assert_stop_first(actions: &[Action], kind: &str) {
        let i = actions
            .iter()
            .position(|a| matches!(a, Action::Event(e) if e.kind.name() == kind))
            .unwrap_or_else(|| panic!("no {kind} event in {actions:#?}"));
        assert!(
            matches!(
                &actions[i - 1],
                Action::Stop { cause: StopCause::Interlock(r) } if r.kind() == kind
            ),
            "action before the {kind} event is {:?}",
            actions[i - 1]
        );
    }

    #[test]
    fn three_repetitions_stop_at_force_and_return() {
        let params = ProtocolParams::default();
        let (actions, plant, runner) =
            simulate(params.clone(), Plant::new(), Faults::none(), None, 200.0);
        assert_eq!(
            finished(&actions),
            Some(&Outcome::Completed { repetitions: 3 })
        );
        assert_eq!(runner.summaries().len(), 3);
        for s in runner.summaries() {
            assert!(
                s.peak_force_n >= params.procedure.stop_force_n && s.peak_force_n < 0.11,
                "peak {}",
                s.peak_force_n
            );
            assert!(s.returned_position_mm.abs() <= params.procedure.return_tolerance_mm);
        }
        assert!(plant.position.abs() <= params.procedure.return_tolerance_mm);
        let stops = actions
            .iter()
            .filter(|a| {
                matches!(
                    a,
                    Action::Stop {
                        cause: StopCause::StopForce { .. }
                    }
                )
            })
            .count();
        assert_eq!(stops, 3);
        let peaks = actions
            .iter()
            .filter(|a| {
                matches!(
                    a,
                    Action::Event(ProtocolEvent {
                        kind: EventKind::Peak { .. },
                        ..
                    })
                )
            })
            .count();
        assert_eq!(peaks, 3);
    }

    /// Feed the runner like `simulate` until `until` says so; then the commander "dies": the
    /// plant runs on alone. Returns (position when it died, position 5 s later, last goal).
    fn die_when(params: ProtocolParams, until: impl Fn(&Plant) -> bool) -> (f64, f64, f64) {
        let mut plant = Plant::new();
        let mut r = Runner::new(params.clone(), "cv2");
        plant.apply(&r.start(0));
        let dt_ns = 10 * MS;
        let mut now = 0;
        let mut max_lead: f64 = 0.0;
        while !until(&plant) {
            assert!(secs(now) < 100.0, "condition never met");
            now += dt_ns;
            plant.step(dt_ns as f64 * 1e-9);
            for input in [
                Input::Force {
                    now_ns: now,
                    force_n: plant.force(),
                },
                Input::Strain {
                    now_ns: now,
                    sequence: 0,
                },
                Input::Actuator {
                    now_ns: now,
                    position_mm: plant.position,
                    moving: plant.moving(),
                    hardware_error: 0,
                    alert: false,
                },
            ] {
                let actions = r.handle(input);
                for a in &actions {
                    if let Action::MoveTo {
                        position_mm,
                        why: MoveReason::Approach,
                        ..
                    } = a
                    {
                        max_lead = max_lead.max(position_mm - plant.position);
                    }
                }
                plant.apply(&actions);
            }
        }
        let lead_mm = params.procedure.approach_speed_mm_s * params.approach_lead_s;
        assert!(
            max_lead <= lead_mm + 1e-9,
            "an approach goal led the servo by {max_lead} mm (> {lead_mm})"
        );
        let died_at = plant.position;
        for _ in 0..500 {
            plant.step(dt_ns as f64 * 1e-9);
        }
        (died_at, plant.position, plant.goal)
    }

    #[test]
    fn approach_goal_leads_the_servo_by_one_lead_at_most() {
        let params = ProtocolParams::default();
        let lead_mm = params.procedure.approach_speed_mm_s * params.approach_lead_s;
        // Dies in free travel, and in contact just below the stop force.
        for f in [0.0, 0.05, 0.09] {
            let (died, after, goal) = die_when(params.clone(), |p| {
                p.position > 1.0 && p.force() >= f && p.goal > p.position
            });
            assert!(
                after - died <= lead_mm + 1e-9,
                "ran on {} mm after its commander died at {died} mm (force {f} N)",
                after - died
            );
            assert!((after - goal).abs() < 1e-9, "stands at its last goal");
        }
        // The approach still ends at its full travel when nothing is touched.
        let mut plant = Plant::new();
        plant.contact_mm = 1e9;
        let (actions, plant, _) = simulate(
            ProtocolParams::default(),
            plant,
            Faults::none(),
            None,
            120.0,
        );
        assert_stop_first(&actions, "no-contact");
        let furthest = actions
            .iter()
            .filter_map(|a| match a {
                Action::MoveTo {
                    position_mm,
                    why: MoveReason::Approach,
                    ..
                } => Some(*position_mm),
                _ => None,
            })
            .fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(
            furthest,
            params.procedure.start_position_mm + params.procedure.max_approach_mm
        );
        assert!(plant.position.abs() <= 0.05);
    }

    #[test]
    fn stop_is_commanded_on_the_crossing_reading() {
        // Sparse inputs here: silence limits are raised so that only the stop logic is tested.
        let params = ProtocolParams {
            gauge_silence_s: 10.0,
            strain_silence_s: 10.0,
            ..ProtocolParams::default()
        };
        let mut r = Runner::new(params, "cc5");
        r.start(0);
        r.handle(Input::Strain {
            now_ns: 0,
            sequence: 0,
        });
        r.handle(Input::Force {
            now_ns: 0,
            force_n: 0.0,
        });
        // Settle, then approach.
        let t = 2_100 * MS;
        let mut a = r.handle(Input::Strain {
            now_ns: t,
            sequence: 1,
        });
        a.extend(r.handle(Input::Force {
            now_ns: t,
            force_n: 0.0,
        }));
        assert!(a.iter().any(|a| matches!(
            a,
            Action::MoveTo {
                why: MoveReason::Approach,
                ..
            }
        )));
        assert_eq!(r.phase(), Phase::Approach);
        let a = r.handle(Input::Force {
            now_ns: t + MS,
            force_n: 0.0999,
        });
        assert!(!a.iter().any(|a| matches!(a, Action::Stop { .. })));
        let a = r.handle(Input::Force {
            now_ns: t + 2 * MS,
            force_n: 0.1001,
        });
        assert!(
            matches!(
                a.first(),
                Some(Action::Stop {
                    cause: StopCause::StopForce { force_n, .. }
                }) if *force_n == 0.1001
            ),
            "{a:?}"
        );
        assert_eq!(r.phase(), Phase::Stopping);
    }

    #[test]
    fn force_limit_stops_then_returns() {
        let faults = Faults {
            force_spike_at_ns: Some(3_000 * MS),
            ..Faults::none()
        };
        let (actions, plant, _) =
            simulate(ProtocolParams::default(), Plant::new(), faults, None, 60.0);
        assert_stop_first(&actions, "force-limit");
        assert!(matches!(
            finished(&actions),
            Some(Outcome::Aborted {
                reason: StopReason::ForceLimit { .. },
                returned: true
            })
        ));
        assert!(plant.position.abs() <= 0.05);
    }

    #[test]
    fn gauge_silence_trips_within_its_timeout() {
        let params = ProtocolParams::default();
        let faults = Faults {
            gauge_silent_after_ns: Some(4_000 * MS),
            ..Faults::none()
        };
        let (actions, _, _) = simulate(params.clone(), Plant::new(), faults, None, 60.0);
        assert_stop_first(&actions, "gauge-silent");
        let ev = actions
            .iter()
            .find_map(|a| match a {
                Action::Event(ProtocolEvent {
                    kind: EventKind::Interlock(StopReason::GaugeSilent { .. }),
                    host_time_ns,
                    ..
                }) => Some(*host_time_ns),
                _ => None,
            })
            .unwrap();
        let delay = secs(ev - 4_000 * MS);
        assert!(
            delay <= params.gauge_silence_s + 0.011,
            "tripped {delay} s after silence"
        );
    }

    #[test]
    fn strain_loss_trips() {
        let faults = Faults {
            strain_silent_after_ns: Some(4_000 * MS),
            ..Faults::none()
        };
        let (actions, plant, _) =
            simulate(ProtocolParams::default(), Plant::new(), faults, None, 60.0);
        assert_stop_first(&actions, "strain-lost");
        assert!(matches!(
            finished(&actions),
            Some(Outcome::Aborted {
                reason: StopReason::StrainLost { .. },
                returned: true
            })
        ));
        assert!(plant.position.abs() <= 0.05);
    }

    #[test]
    fn servo_fault_stops_and_switches_torque_off() {
        let faults = Faults {
            hardware_error_at_ns: Some(5_000 * MS),
            ..Faults::none()
        };
        let (actions, plant, _) =
            simulate(ProtocolParams::default(), Plant::new(), faults, None, 60.0);
        assert_stop_first(&actions, "servo-fault");
        assert!(
            actions
                .iter()
                .any(|a| matches!(a, Action::TorqueOff { .. }))
        );
        assert!(!plant.torque);
        assert!(matches!(
            finished(&actions),
            Some(Outcome::Aborted {
                returned: false,
                ..
            })
        ));
    }

    #[test]
    fn travel_limit_trips_when_the_obstacle_is_missing() {
        let mut plant = Plant::new();
        plant.contact_mm = 1e9; // nothing to touch
        let params = ProtocolParams {
            procedure: Procedure {
                max_approach_mm: 20.0, // beyond the travel limit on purpose
                ..Procedure::default()
            },
            ..ProtocolParams::default()
        };
        let (actions, plant, _) = simulate(params, plant, Faults::none(), None, 120.0);
        assert_stop_first(&actions, "travel-limit");
        assert!(!plant.torque);
    }

    #[test]
    fn no_contact_within_max_travel_returns() {
        let mut plant = Plant::new();
        plant.contact_mm = 1e9;
        let (actions, plant, _) = simulate(
            ProtocolParams::default(),
            plant,
            Faults::none(),
            None,
            120.0,
        );
        assert_stop_first(&actions, "no-contact");
        assert!(plant.position.abs() <= 0.05);
    }

    #[test]
    fn operator_stop_returns_and_second_stop_cuts_torque() {
        let (actions, plant, _) = simulate(
            ProtocolParams::default(),
            Plant::new(),
            Faults::none(),
            Some(5_000 * MS),
            60.0,
        );
        assert_stop_first(&actions, "operator-stop");
        assert!(matches!(
            finished(&actions),
            Some(Outcome::Aborted {
                reason: StopReason::Operator,
                returned: true
            })
        ));
        assert!(plant.position.abs() <= 0.05);

        let mut r = Runner::new(ProtocolParams::default(), "cv1");
        r.start(0);
        r.handle(Input::OperatorStop { now_ns: MS });
        assert_eq!(r.phase(), Phase::AbortReturning);
        let a = r.handle(Input::OperatorStop { now_ns: 2 * MS });
        assert!(matches!(a.first(), Some(Action::Stop { .. })));
        assert!(a.iter().any(|a| matches!(a, Action::TorqueOff { .. })));
        assert!(r.is_done());
    }

    #[test]
    fn motor_device_error_forbids_motion() {
        let mut r = Runner::new(ProtocolParams::default(), "cv1");
        r.start(0);
        let a = r.handle(Input::DeviceError {
            now_ns: MS,
            device: Device::Motor,
            message: "no reply from id 1 after 3 retries".into(),
        });
        assert!(matches!(a.first(), Some(Action::Stop { .. })));
        assert!(a.iter().any(|a| matches!(a, Action::TorqueOff { .. })));
        assert!(!a.iter().any(|a| matches!(a, Action::MoveTo { .. })));
        assert!(r.is_done());
    }

    #[test]
    fn nothing_happens_after_done() {
        let mut r = Runner::new(ProtocolParams::default(), "cv1");
        r.start(0);
        r.handle(Input::DeviceError {
            now_ns: MS,
            device: Device::Motor,
            message: "gone".into(),
        });
        assert!(
            r.handle(Input::Force {
                now_ns: 2 * MS,
                force_n: 5.0
            })
            .is_empty()
        );
    }
}
