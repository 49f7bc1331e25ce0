//! The cascade loop: each labelled strain frame through the cascade, a batch at a time (or
//! frame by frame with `--live`, or when the batch plan is refused), scored as it comes out.

use std::fmt::Display;
use std::time::Instant;

use clf_infer::{BatchFrame, Cascade, MotorInput, ReplayAccumulator, Truth};
use recording::StrainFrame;

use super::REPLAY_BATCH;
use super::live::LiveReplay;
use super::tracks::{FrameInputs, TruthSample};

/// Frames per cascade call: [`REPLAY_BATCH`] without the live view, when the cascade accepts
/// the batch plan; 1 otherwise (the live view paces and publishes frame by frame).
pub(super) fn batch_size(cascade: &mut Cascade, live: bool) -> usize {
    if live {
        return 1;
    }
    match cascade.enable_batches(REPLAY_BATCH) {
        Ok(()) => REPLAY_BATCH,
        Err(e) => {
            tracing::warn!("replay: frame by frame, the batched regressor is refused: {e}");
            1
        }
    }
}

/// What the cascade loop counted and scored.
pub(super) struct Scored {
    pub(super) acc: ReplayAccumulator,
    /// Frames skipped for want of a (fresh) label.
    pub(super) unlabelled: u64,
    /// Frames that had no motor reading within the age limit (classifier only).
    pub(super) motor_missing: u64,
    /// Time spent in the loop, s (waiting for the recorded pace included).
    pub(super) loop_s: f64,
}

/// The accumulator and the refusals logged so far (the first five are).
struct Scorer {
    acc: ReplayAccumulator,
    refusals_logged: u32,
}

impl Scorer {
    fn refused(&mut self, frame: &StrainFrame, label: &Truth, e: impl Display) {
        if self.refusals_logged < 5 {
            tracing::warn!("frame {} at {} ns: {e}", frame.sequence, frame.host_time_ns);
            self.refusals_logged += 1;
        }
        self.acc.push_refused(label);
    }

    /// One frame through the cascade, timed; its estimate scored and, with `--live`, served.
    fn one(
        &mut self,
        cascade: &mut Cascade,
        frame: &StrainFrame,
        motor_in: MotorInput,
        label: &Truth,
        live: Option<(&mut LiveReplay, Option<TruthSample>)>,
    ) {
        let t0 = Instant::now();
        let result = cascade.estimate_with(&frame.strain, motor_in, label.contact);
        let dt = t0.elapsed();
        self.acc
            .push_latency_ns(u64::try_from(dt.as_nanos()).unwrap_or(u64::MAX));
        match result {
            Ok(est) => {
                self.acc.push(label, &est);
                if let Some((l, truth_now)) = live {
                    l.publish(frame, &est, motor_in, truth_now);
                }
            }
            Err(e) => self.refused(frame, label, e),
        }
    }

    /// Runs the cascade on the pending frames (one batch) and scores them; each frame's
    /// latency is the batch's time over its frames.
    fn flush(
        &mut self,
        cascade: &mut Cascade,
        pending: &mut Vec<(&StrainFrame, MotorInput, Truth)>,
    ) {
        if pending.is_empty() {
            return;
        }
        let input: Vec<BatchFrame<'_>> = pending
            .iter()
            .map(|(f, motor, label)| BatchFrame {
                data: &f.strain,
                motor: *motor,
                regress_anyway: label.contact,
            })
            .collect();
        let mut out = Vec::with_capacity(input.len());
        let t0 = Instant::now();
        cascade.estimate_batch(&input, &mut out);
        let per_frame = t0.elapsed().as_nanos() / pending.len() as u128;
        for ((frame, _, label), result) in pending.iter().zip(out) {
            self.acc
                .push_latency_ns(u64::try_from(per_frame).unwrap_or(u64::MAX));
            match result {
                Ok(est) => self.acc.push(label, &est),
                Err(e) => self.refused(frame, label, e),
            }
        }
        pending.clear();
    }
}

/// Every strain frame in turn: paced and served (`--live`), labelled (or skipped and
/// counted), given its motor input, and through the cascade `batch` frames at a time.
pub(super) fn score(
    cascade: &mut Cascade,
    strain: &[StrainFrame],
    inputs: &mut FrameInputs,
    max_motor_age_ns: u64,
    live: &mut Option<LiveReplay>,
    batch: usize,
) -> Scored {
    let mut scorer = Scorer {
        acc: ReplayAccumulator::new(),
        refusals_logged: 0,
    };
    let mut unlabelled = 0u64;
    let mut motor_missing = 0u64;
    let mut pending: Vec<(&StrainFrame, MotorInput, Truth)> = Vec::with_capacity(batch);
    let loop_start = Instant::now();
    for frame in strain {
        let t = frame.host_time_ns;
        if let Some(l) = live.as_mut() {
            l.frame(frame);
        }
        let (label, truth_now) = inputs.label(t);
        let Some(label) = label else {
            unlabelled += 1;
            continue;
        };
        let motor_in = inputs.motor(t, max_motor_age_ns);
        if matches!(motor_in, MotorInput::Missing) {
            motor_missing += 1;
        }
        if batch > 1 {
            pending.push((frame, motor_in, label));
            if pending.len() == batch {
                scorer.flush(cascade, &mut pending);
            }
            continue;
        }
        let live = live.as_mut().map(|l| (l, truth_now));
        scorer.one(cascade, frame, motor_in, &label, live);
    }
    scorer.flush(cascade, &mut pending);
    Scored {
        acc: scorer.acc,
        unlabelled,
        motor_missing,
        loop_s: loop_start.elapsed().as_secs_f64(),
    }
}
