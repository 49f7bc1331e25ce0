//! `--live`: the recorded pace (`--speed`), the recording's own messages served as they fall
//! due, and each scored frame's estimate, shape and scene.

use std::time::{Duration, Instant};

use anyhow::anyhow;
use recording::{AnyMessage, StrainFrame, Topic};

use super::tracks::TruthSample;
use crate::cli::ReplayArgs;
use crate::live_view::{ShapeFrame, ShapeStream};
use crate::messages::known_pitch;

/// The topics of a recording that `--live` serves as recorded.
pub(super) const LIVE_RECORDED: [Topic; 5] = [
    Topic::ActuatorState,
    Topic::Force,
    Topic::ProtocolEvent,
    Topic::ContactTruth,
    Topic::Markers,
];

/// The recorded pace of `--live`: frame time `t` is due `(t − t0)/speed` after the start.
struct Pace {
    t0: u64,
    start: Instant,
    speed: f64,
    /// Time spent waiting, left out of the cascade loop's time.
    waited: Duration,
}

impl Pace {
    fn wait_for(&mut self, t: u64) {
        if self.speed <= 0.0 {
            return;
        }
        #[allow(clippy::cast_precision_loss)]
        let due_s = t.saturating_sub(self.t0) as f64 * 1e-9 / self.speed;
        let due = Duration::from_secs_f64(due_s.min(1e9));
        let now = self.start.elapsed();
        if due > now {
            let w0 = Instant::now();
            std::thread::sleep(due - now);
            self.waited += w0.elapsed();
        }
    }
}

/// What `--live` serves and remembers during a replay.
pub(super) struct LiveReplay {
    server: live::LiveServer,
    pace: Pace,
    /// The recording's own messages to serve, in time order, and the next one due.
    recorded: Vec<AnyMessage>,
    next: usize,
    shapes: ShapeStream,
    made: u64,
    shape_errors: u64,
}

/// What `--live` reports at the end.
pub(super) struct LiveEnd {
    /// Shapes made from strain.
    pub(super) shapes: u64,
    /// Time spent waiting for the recorded pace, s.
    pub(super) waited_s: f64,
}

/// Start the live view (`None` without `--live`): the computed topics and the recorded ones
/// the file has; the pace starts at the first strain frame.
pub(super) fn start(
    args: &ReplayArgs,
    strain: &[StrainFrame],
    recorded: Vec<AnyMessage>,
) -> anyhow::Result<Option<LiveReplay>> {
    let Some(addr) = args.live.live else {
        return Ok(None);
    };
    let mut topics = vec![
        Topic::Strain,
        Topic::ContactEstimate,
        Topic::Shape,
        Topic::Scene,
    ];
    for t in LIVE_RECORDED {
        if recorded.iter().any(|m| m.topic() == t) {
            topics.push(t);
        }
    }
    let server = crate::live_view::start(Some(addr), "clf-rig replay", &topics)?
        .ok_or_else(|| anyhow!("the live view did not start"))?;
    Ok(Some(LiveReplay {
        server,
        pace: Pace {
            t0: strain.first().map_or(0, |f| f.host_time_ns),
            start: Instant::now(),
            speed: args.speed.unwrap_or(1.0),
            waited: Duration::ZERO,
        },
        recorded,
        next: 0,
        shapes: ShapeStream::new(),
        made: 0,
        shape_errors: 0,
    }))
}

impl LiveReplay {
    /// Offer every recorded message up to time `t`.
    fn catch_up(&mut self, t: u64) {
        while let Some(m) = self.recorded.get(self.next) {
            if m.log_time_ns() > t {
                break;
            }
            self.server.offer(m.clone());
            self.next += 1;
        }
    }

    /// Wait until the frame is due, serve what was recorded up to it, then the frame.
    pub(super) fn frame(&mut self, frame: &StrainFrame) {
        let t = frame.host_time_ns;
        self.pace.wait_for(t);
        self.catch_up(t);
        self.server.offer(AnyMessage::Strain(frame.clone()));
    }

    /// Serve one frame's estimate, shape and scene.
    pub(super) fn publish(
        &mut self,
        frame: &StrainFrame,
        est: &clf_infer::Estimate,
        motor_in: clf_infer::MotorInput,
        truth: Option<TruthSample>,
    ) {
        // Everything served keeps the recording's time base: the estimate is stamped with its
        // frame.
        let t = frame.host_time_ns;
        self.server
            .offer(AnyMessage::ContactEstimate(crate::messages::estimate(
                t, t, est,
            )));
        let contact_at = est
            .contact
            .then(|| est.refined_location_mm.or(est.location_mm))
            .flatten();
        let first = f64::from(frame.first_gauge_location_mm);
        match self.shapes.frame(&ShapeFrame {
            strain_ue: &frame.strain,
            first_gauge_mm: first.is_finite().then_some(first),
            pitch_mm: known_pitch(frame.gauge_pitch_mm),
            motor_mm: crate::live_view::motor_mm(motor_in),
            contact: contact_at.map(|c| (c, est.force_n.unwrap_or(f64::NAN))),
            truth_contact_mm: truth.filter(|s| s.contact).map(|s| s.location_mm),
            host_time_ns: t,
            frame_host_time_ns: t,
            sequence: frame.sequence,
        }) {
            Ok(out) => {
                self.made += 1;
                self.server.offer(AnyMessage::Shape(out.message));
                self.server.offer(AnyMessage::Scene(out.scene));
            }
            Err(e) => {
                self.shape_errors += 1;
                if self.shape_errors <= 3 {
                    tracing::warn!("frame {}: no shape: {e}", frame.sequence);
                }
            }
        }
    }

    /// Serve the rest of the recording, stop the server and print its counts to stderr.
    pub(super) fn finish(mut self) -> LiveEnd {
        let waited_s = self.pace.waited.as_secs_f64();
        self.catch_up(u64::MAX);
        if self.shape_errors > 0 {
            tracing::warn!("{} frames gave no shape", self.shape_errors);
        }
        let url = self.server.url();
        let mut stats = self.server.shutdown();
        // Recorded frames are not received now: their age says nothing about the server.
        stats.frame_latency_ns.clear();
        eprint!("{}", stats.text(&url));
        LiveEnd {
            shapes: self.made,
            waited_s,
        }
    }
}
