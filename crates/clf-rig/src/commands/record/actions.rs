//! The recorder's state for one test id and how it carries out [`experiment::Runner`]'s
//! actions on the devices: stop (with its latency measured), move, torque off, events.

use std::collections::VecDeque;

use experiment::{
    Action, Device, EventKind, Input, Outcome, Phase, ProtocolEvent, Runner, StopCause,
};
use odisi::system_now_ns as now_ns;
use rig_sim::TestId;
use rig_sim::wire_tap::GoalWrite;

use super::bringup::Devices;
use super::{EventHook, StopLatency};
use crate::messages;
use crate::writer::WriterHandle;

/// The recorder's state for one test id.
pub(super) struct Run<'a> {
    pub(super) test: TestId,
    pub(super) runner: Runner,
    pub(super) dev: &'a mut Devices,
    pub(super) out: WriterHandle,
    pub(super) dropped: u64,
    pub(super) last_ticks: Option<i32>,
    pub(super) last_position_mm: Option<f64>,
    pub(super) pending: VecDeque<Input>,
    pub(super) stop_latency: Vec<StopLatency>,
    pub(super) outcome: Option<Outcome>,
    pub(super) on_event: Option<&'a mut EventHook>,
    pub(super) operator_stop_requested: bool,
    pub(super) strain_channel: u8,
    pub(super) last_strain_seq: Option<u32>,
    pub(super) strain_frames: u64,
    pub(super) strain_gaps: u64,
    pub(super) gauge_readings: u64,
    pub(super) actuator_states: u64,
    pub(super) truth_samples: u64,
    pub(super) strain_times: VecDeque<u64>,
    pub(super) stale_goal_writes: usize,
    /// `--live`: every message of the file goes there too.
    pub(super) view: Option<live::LiveSender>,
    /// `--infer` on the virtual rig: the true tips the shapes are scored against.
    pub(super) truth_tips: Option<crate::estimate::TruthTips>,
}

impl Run<'_> {
    /// Queue the interrogator's metadata (written when it changed).
    pub(super) fn odisi_metadata(&mut self, host_time_ns: u64, json: &str) {
        if !self.out.odisi_metadata(host_time_ns, json) {
            self.dropped += 1;
        }
    }

    /// Queue a message for the file; a full queue drops it and counts it in `dropped`. With
    /// `--ros2-streams`, a device reading is published on the ROS 2 graph first (never waits).
    pub(super) fn send(&mut self, m: impl Into<recording::AnyMessage>) {
        let m = m.into();
        if let Some(v) = &self.view {
            v.offer(m.clone());
        }
        if let Some(r) = &self.dev.ros2
            && r.publishes(m.topic())
        {
            r.offer(m.clone());
        }
        if !self.out.send(m) {
            self.dropped += 1;
        }
    }

    pub(super) async fn execute(&mut self, actions: Vec<Action>, trigger_ns: Option<u64>) {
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

    pub(super) async fn feed(&mut self, input: Input) {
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

    pub(super) fn on_strain(
        &mut self,
        r: &odisi::Received,
        metadata: Option<&odisi::Metadata>,
    ) -> bool {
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

pub(super) fn ms(t: u64, since: u64) -> f64 {
    #[allow(clippy::cast_precision_loss)] // differences of a few ms
    let d = t.saturating_sub(since) as f64;
    d * 1e-6
}
