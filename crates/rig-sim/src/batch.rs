//! Batch mode: whole protocol runs without sockets or real time (paper section III-A).
//!
//! Per repetition: hold at home (lead-in), pull at constant tendon speed until the gauge reads
//! the stop force, keep moving for 1–2 frames (the logger's stopping overshoot), decelerate,
//! dwell, return home at the same speed, settle. One [`Frame`] per output tick (20 Hz by
//! default), each with the strain the interrogator would deliver, the motor position, the
//! gauge reading and the ground truth.
//!
//! The gauge reading here comes from [`GaugeModel`] (lag, zero offset, noise, quantisation);
//! the label `contact` is `gauge_force_n >= contact_force_n`, as in the paper.

use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::geometry::TestId;
use crate::rig::{GaugeModel, MarkerSample, Rig, Truth};

/// Phase of the protocol a frame belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// At home before the pull.
    LeadIn,
    /// Pulling at constant speed.
    Approach,
    /// Stop force read; the motor is still moving (overshoot and deceleration).
    Stopping,
    /// Holding at the turning point.
    Dwell,
    /// Returning home.
    Return,
    /// Holding at home after the return.
    Settle,
}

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
    /// Time since the repetition started, s.
    pub time_s: f64,
    /// Device-clock jitter of the strain frame, ms.
    pub strain_jitter_ms: f64,
    /// Whether the interrogator missed its frame here (the strain is the previous one).
    pub strain_missed: bool,
    /// Test id.
    pub test_id: TestId,
    /// Repetition 1..
    pub repetition: u32,
    /// Protocol phase.
    pub phase: Phase,
    /// Motor position as tendon travel from home, mm.
    pub motor_mm: f64,
    /// Motor position, ticks.
    pub motor_ticks: i64,
    /// Gauge reading, N (compression positive).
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

struct Recorder<'a> {
    rig: &'a mut Rig,
    gauge: GaugeModel,
    opts: BatchOptions,
    test: TestId,
    dt: f64,
    frames: Vec<Frame>,
    strain: Vec<f64>,
    quality: Vec<f32>,
    last_strain: Vec<f32>,
}

impl Recorder<'_> {
    fn frame(&mut self, phase: Phase, motor_mm: f64) -> Result<f64, SimError> {
        self.rig.step(self.dt, motor_mm)?;
        let truth = self.rig.truth();
        let gauge = self.gauge.read(truth.axial_force_n, self.dt);
        let (missed, jitter_ns) = self.rig.frame_timing();
        self.rig
            .measured_strain(&mut self.strain, &mut self.quality);
        #[allow(clippy::cast_possible_truncation)] // µε fit f32
        if !missed || self.last_strain.is_empty() {
            self.last_strain = self.strain.iter().map(|&e| e as f32).collect();
        }
        let markers = if self.opts.markers {
            Some(self.rig.markers())
        } else {
            None
        };
        let contact_threshold = self.rig.params().protocol.contact_force_n;
        #[allow(clippy::cast_possible_truncation)] // ticks of a few turns
        let motor_ticks = self.rig.travel_to_ticks(motor_mm).round() as i64;
        #[allow(clippy::cast_possible_truncation)]
        let index = self.frames.len() as u32;
        #[allow(clippy::cast_precision_loss)]
        self.frames.push(Frame {
            index,
            time_s: f64::from(index) * self.dt,
            strain_jitter_ms: jitter_ns as f64 * 1e-6,
            strain_missed: missed,
            test_id: self.test,
            repetition: self.rig.repetition(),
            phase,
            motor_mm,
            motor_ticks,
            gauge_force_n: gauge,
            contact: gauge >= contact_threshold,
            truth,
            strain_ue: self.last_strain.clone(),
            quality: if self.opts.quality {
                self.quality.clone()
            } else {
                Vec::new()
            },
            markers,
        });
        Ok(gauge)
    }
}

/// Run one repetition of the protocol for `test` and return its frames.
pub fn run_repetition(
    rig: &mut Rig,
    test: TestId,
    repetition: u32,
    opts: BatchOptions,
) -> Result<Vec<Frame>, SimError> {
    if rig.test() != Some(test) {
        rig.set_test(Some(test))?;
    }
    rig.start_run(repetition)?;
    let pp = rig.params().protocol.clone();
    let gauge = GaugeModel::new(&rig.params().gauge, rig.protocol_rng(1));
    let mut decisions = rig.protocol_rng(0);
    let dt = 1.0 / pp.rate_hz;
    let mut rec = Recorder {
        rig,
        gauge,
        opts,
        test,
        dt,
        frames: Vec::new(),
        strain: Vec::new(),
        quality: Vec::new(),
        last_strain: Vec::new(),
    };
    let frames_for = |seconds: f64| -> u32 {
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // small, non-negative
        let n = (seconds * pp.rate_hz).round().max(0.0) as u32;
        n
    };
    for _ in 0..frames_for(pp.lead_in_s) {
        rec.frame(Phase::LeadIn, 0.0)?;
    }
    // Approach.
    let (mut pos, mut vel) = (0.0_f64, 0.0_f64);
    let mut peak = f64::NEG_INFINITY;
    loop {
        let v_new = (vel + pp.accel_mm_s2 * dt).min(pp.speed_mm_s);
        pos += 0.5 * (vel + v_new) * dt;
        vel = v_new;
        if pos > pp.max_travel_mm {
            return Err(SimError::StopForceNotReached {
                test_id: test.to_string(),
                repetition,
                stop_force_n: pp.stop_force_n,
                max_travel_mm: pp.max_travel_mm,
                peak_force_n: peak,
            });
        }
        let g = rec.frame(Phase::Approach, pos)?;
        peak = peak.max(g);
        if g >= pp.stop_force_n {
            break;
        }
    }
    // Stopping overshoot: the stop takes effect 1–2 frames later, then the motor decelerates.
    let overshoot = decisions.random_range(pp.overshoot_frames[0]..=pp.overshoot_frames[1]);
    for _ in 0..overshoot {
        pos += vel * dt;
        rec.frame(Phase::Stopping, pos)?;
    }
    while vel > 0.0 {
        let v_new = (vel - pp.accel_mm_s2 * dt).max(0.0);
        pos += 0.5 * (vel + v_new) * dt;
        vel = v_new;
        rec.frame(Phase::Stopping, pos)?;
    }
    for _ in 0..frames_for(pp.dwell_s) {
        rec.frame(Phase::Dwell, pos)?;
    }
    // Return home with a trapezoidal profile that lands exactly on 0.
    let mut speed = 0.0_f64;
    while pos > 0.0 {
        let brake = (2.0 * pp.accel_mm_s2 * pos).sqrt();
        let target = pp.speed_mm_s.min(brake);
        let s_new = if speed < target {
            (speed + pp.accel_mm_s2 * dt).min(target)
        } else {
            target
        };
        pos -= 0.5 * (speed + s_new) * dt;
        speed = s_new;
        if pos < 1e-4 {
            pos = 0.0;
        }
        rec.frame(Phase::Return, pos)?;
    }
    for _ in 0..frames_for(pp.settle_s) {
        rec.frame(Phase::Settle, 0.0)?;
    }
    Ok(rec.frames)
}

/// Run every repetition of `test` (1..=protocol.repetitions).
pub fn run_test(rig: &mut Rig, test: TestId, opts: BatchOptions) -> Result<Vec<Frame>, SimError> {
    let mut all = Vec::new();
    for rep in 1..=rig.params().protocol.repetitions {
        all.extend(run_repetition(rig, test, rep, opts)?);
    }
    Ok(all)
}
