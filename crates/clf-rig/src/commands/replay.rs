//! `clf-rig replay FILE.mcap --model DIR`: the live cascade over a recording, as fast as it
//! runs, scored against the recording's labels with the paper's metrics.
//!
//! # What is paired with each strain frame
//!
//! Every `/odisi/strain` frame of the chosen channel is one cascade input. It is paired with the
//! **latest message at or before it** (by host time; nothing is interpolated) of:
//!
//! * `/actuator/state` — the motor position. A reading up to `max_motor_age_ns` (100 ms) older
//!   than the frame is used (`MotorInput::LastKnown`); an older one, or none, means the
//!   regressor is not run for that frame (the classifier still is), exactly as live.
//! * the label (see [`Labels`]):
//!   - `gauge` (default, the paper's labels): contact = `/gauge/force` `force_n ≥
//!     --contact-threshold` (0.01 N), force label = that gauge force; location label, only on
//!     contact frames, from `--location`: `truth` = `/sim/truth` `location_mm` while the truth
//!     says contact (virtual rig), `mocap` = the mocap crate's backbone reconstruction of the
//!     latest `/mocap/markers` frame (`recording::MocapLocation`, the dataset builder's source,
//!     default rig geometry and probe calibration; frames it refuses or flags invalid give no
//!     location). Default: `truth` when the file has `/sim/truth`, else `mocap`. Without either
//!     topic the localisation MAE is `null`.
//!   - `truth`: contact, force and location all from `/sim/truth` (virtual rig only).
//!
//! A frame whose label is missing or older than `--max-label-age-ms` (250 ms, as the dataset
//! builder) is skipped and counted (`unlabelled`).
//!
//! The regressor runs on every frame the classifier calls contact **and** on every true-contact
//! frame (`Cascade::estimate_with(.., truth.contact)`), so the force and localisation MAE over
//! ground-truth contact frames is defined as in the paper; `cascade_*` MAEs are over true
//! positives only. Without `--live`, frames go through the cascade [`REPLAY_BATCH`] at a
//! time (the CNN–FiLM regresses a batch's frames together, after its batch plan reproduced
//! the golden cases; frame by frame if it did not) and latency is the batch's cascade time
//! over its frames; with `--live`, frame by frame, latency the cascade time per frame;
//! `frames_per_s` is frames over the time spent in the cascade loop (reading and decoding the
//! file are timed apart as `read_s`; waiting for the recorded pace is left out).
//!
//! # Live (`--live [ADDR]`, `--speed X`)
//!
//! With `--live` the replay runs at the recorded pace (times `--speed`; 0 = as fast as it
//! runs) and serves the recording's own messages (strain, actuator state, gauge force,
//! protocol events, the virtual rig's truth: the recorded payloads) beside what it computes
//! for each labelled frame: `/clf/estimate`, and the shape from the frame's strain
//! (`/clf/shape`, `/clf/scene`, [`crate::live_view::ShapeStream`] with the recorded motor
//! position), the same topics, schemas and CDR as `infer --live`. The server's counts go to
//! stderr at the end.

use std::io::Write;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, anyhow, bail};
use clf_infer::{MotorInput, ReplayAccumulator, ReplayMetrics, Truth};
use recording::{
    ActuatorState, AnyMessage, ContactTruth, Force, LocationSource, MocapLocation, RecordingError,
    RecordingReader, RosMessage, StrainFrame, Topic, TruthLocation,
};
use serde::Serialize;

use crate::cli::{Labels, Location, ReplayArgs};
use crate::estimate::load_cascade;
use crate::exit;
use crate::messages::known_pitch;

impl Location {
    fn topic(self) -> &'static str {
        match self {
            Location::Truth => "/sim/truth",
            Location::Mocap => "/mocap/markers",
        }
    }
}

/// The JSON object of `--json`: the clf-infer metrics plus what was replayed.
#[derive(Debug, Serialize)]
pub struct ReplayReport {
    pub file: String,
    pub model: String,
    pub labels: Labels,
    /// Location label source (`--labels gauge`); `null` with `--labels truth`.
    pub location: Option<Location>,
    pub channel: u8,
    /// Strain frames of the channel in the file.
    pub strain_frames: u64,
    /// Frames skipped for want of a (fresh) label.
    pub unlabelled: u64,
    /// Frames that had no motor reading within the age limit (classifier only).
    pub motor_missing: u64,
    /// Frames over the time spent in the cascade loop.
    pub frames_per_s: f64,
    /// Time spent in the cascade loop, s.
    pub cascade_s: f64,
    /// Time spent reading and decoding the file, s.
    pub read_s: f64,
    /// Shapes made from strain (with `--live`; 0 otherwise).
    pub shapes: u64,
    #[serde(flatten)]
    pub metrics: ReplayMetrics,
}

pub fn run(args: ReplayArgs) -> anyhow::Result<ExitCode> {
    let report = replay(&args)?;
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer(&mut out, &report)?;
        writeln!(out)?;
    } else {
        write!(out, "{}", table(&report))?;
    }
    out.flush()?;
    Ok(exit::code(exit::OK))
}

/// Latest value at or before a time in a time-sorted series ([`recording::latest_at_or_before`]).
struct Track<T> {
    items: Vec<(u64, T)>,
    /// Index of the item the last lookup found.
    last: Option<usize>,
}

impl<T> Track<T> {
    fn new(items: Vec<(u64, T)>) -> Self {
        Self { items, last: None }
    }

    fn at(&mut self, t: u64) -> Option<&(u64, T)> {
        self.last = recording::latest_at_or_before(&self.items, t, |(ti, _)| *ti);
        self.last.and_then(|i| self.items.get(i))
    }
}

/// Latest raw message at or before a time, labelled by a [`LocationSource`] at most once.
struct RawTrack {
    track: Track<Vec<u8>>,
    cache: Option<(usize, f64)>,
}

impl RawTrack {
    /// `(message time, location mm)` of the latest message at or before `t`.
    fn at(
        &mut self,
        t: u64,
        source: &mut dyn LocationSource,
    ) -> Result<Option<(u64, f64)>, recording::CdrError> {
        let Some(&(lt, _)) = self.track.at(t) else {
            return Ok(None);
        };
        let Some(idx) = self.track.last else {
            return Ok(None);
        };
        if let Some((i, v)) = self.cache
            && i == idx
        {
            return Ok(Some((lt, v)));
        }
        let data = self
            .track
            .items
            .get(idx)
            .map(|(_, d)| d.as_slice())
            .unwrap_or_default();
        let v = source.location_mm(lt, data)?;
        self.cache = Some((idx, v));
        Ok(Some((lt, v)))
    }
}

/// The recorded pace of `--live`: frame time `t` is due `(t − t0)/speed` after the start.
struct Pace {
    t0: u64,
    start: Instant,
    speed: f64,
    /// Time spent waiting, left out of the cascade loop's time.
    waited: std::time::Duration,
}

impl Pace {
    fn wait_for(&mut self, t: u64) {
        if self.speed <= 0.0 {
            return;
        }
        #[allow(clippy::cast_precision_loss)]
        let due_s = t.saturating_sub(self.t0) as f64 * 1e-9 / self.speed;
        let due = std::time::Duration::from_secs_f64(due_s.min(1e9));
        let now = self.start.elapsed();
        if due > now {
            let w0 = Instant::now();
            std::thread::sleep(due - now);
            self.waited += w0.elapsed();
        }
    }
}

/// What `--live` serves and remembers during a replay.
struct LiveReplay {
    server: live::LiveServer,
    pace: Pace,
    /// The recording's own messages to serve, in time order, and the next one due.
    recorded: Vec<AnyMessage>,
    next: usize,
    shapes: crate::live_view::ShapeStream,
    made: u64,
    shape_errors: u64,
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
}

/// The topics of a recording that `--live` serves as recorded.
const LIVE_RECORDED: [Topic; 5] = [
    Topic::ActuatorState,
    Topic::Force,
    Topic::ProtocolEvent,
    Topic::ContactTruth,
    Topic::Markers,
];

#[derive(Debug, Clone, Copy)]
struct TruthSample {
    contact: bool,
    force_n: f64,
    location_mm: f64,
}

/// Run the replay and return the report (also used by tests and benches).
pub fn replay(args: &ReplayArgs) -> anyhow::Result<ReplayReport> {
    if !(args.contact_threshold.is_finite() && args.contact_threshold > 0.0) {
        return Err(exit::usage(anyhow!(
            "--contact-threshold must be a positive number of N, got {}",
            args.contact_threshold
        )));
    }
    if !(args.max_label_age_ms.is_finite() && args.max_label_age_ms >= 0.0) {
        return Err(exit::usage(anyhow!(
            "--max-label-age-ms must be a non-negative number, got {}",
            args.max_label_age_ms
        )));
    }
    if let Some(x) = args.speed
        && !(x.is_finite() && x >= 0.0)
    {
        return Err(exit::usage(anyhow!(
            "--speed must be a non-negative number (1 = as recorded, 0 = as fast as it runs), got {x}"
        )));
    }
    // f64 ms to whole ns; the range is checked above and saturates far beyond any recording.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let max_label_age_ns = (args.max_label_age_ms * 1e6) as u64;

    let mut cascade = load_cascade(&args.model)?;

    let read_start = Instant::now();
    let mut reader = RecordingReader::open(&args.file)
        .with_context(|| format!("opening recording {}", args.file.display()))?;
    let mut strain = Vec::new();
    let mut motor = Vec::new();
    let mut force = Vec::new();
    let mut truth = Vec::new();
    // Raw payloads of the location topics, labelled lazily (a backbone fit per used frame).
    let mut truth_raw: Vec<(u64, Vec<u8>)> = Vec::new();
    let mut markers_raw: Vec<(u64, Vec<u8>)> = Vec::new();
    // The recorded messages `--live` serves as they are.
    let mut recorded: Vec<AnyMessage> = Vec::new();
    let mut channels = std::collections::BTreeSet::new();
    let path = args.file.clone();
    let read = reader.for_each_message(|m| {
        let Some(topic) = m.channel.checked_topic(&path)? else {
            return Ok(());
        };
        let t = m.log_time_ns;
        let decode_err = |source| RecordingError::Decode {
            path: path.clone(),
            topic: m.channel.topic_name.clone(),
            sequence: m.sequence,
            log_time_ns: t,
            source,
        };
        if args.live.live.is_some() && LIVE_RECORDED.contains(&topic) {
            recorded.push(AnyMessage::decode(topic, m.data, t).map_err(decode_err)?);
        }
        match topic {
            Topic::Strain => {
                let f = StrainFrame::from_cdr(m.data, t).map_err(decode_err)?;
                channels.insert(f.channel);
                if args.channel.is_none_or(|c| c == f.channel) {
                    strain.push(f);
                }
            }
            Topic::ActuatorState => {
                let s = ActuatorState::from_cdr(m.data, t).map_err(decode_err)?;
                motor.push((t, s.position_mm));
            }
            Topic::Force => {
                let f = Force::from_cdr(m.data, t).map_err(decode_err)?;
                force.push((t, f.force_n));
            }
            Topic::ContactTruth => {
                let c = ContactTruth::from_cdr(m.data, t).map_err(decode_err)?;
                truth.push((
                    t,
                    TruthSample {
                        contact: c.contact,
                        force_n: c.force_n,
                        location_mm: c.location_mm,
                    },
                ));
                truth_raw.push((t, m.data.to_vec()));
            }
            Topic::Markers => markers_raw.push((t, m.data.to_vec())),
            _ => {}
        }
        Ok(())
    });
    let file = args.file.display();
    match read {
        Ok(_) => {}
        // Damage after some messages: replay what came before, as the reader intends.
        Err(e @ RecordingError::Damaged { .. }) => tracing::warn!(
            "{e}; replaying the {} strain frames before the damage (`clf-rig recover` repairs the file)",
            strain.len()
        ),
        Err(e) => return Err(anyhow!(e).context(format!("reading {file}"))),
    }
    // Time order (file order is chunk order; topics may interleave slightly out of order).
    strain.sort_by_key(|f| f.host_time_ns);
    motor.sort_by_key(|(t, _)| *t);
    force.sort_by_key(|(t, _)| *t);
    truth.sort_by_key(|(t, _)| *t);
    truth_raw.sort_by_key(|(t, _)| *t);
    markers_raw.sort_by_key(|(t, _)| *t);
    recorded.sort_by_key(AnyMessage::log_time_ns);
    let channel = match args.channel {
        Some(c) => c,
        None if channels.len() <= 1 => channels.first().copied().unwrap_or(1),
        None => {
            let first = channels.first().copied().unwrap_or(1);
            strain.retain(|f| f.channel == first);
            tracing::warn!(
                "{file}: strain on channels {channels:?}; replaying channel {first} (choose with --channel)"
            );
            first
        }
    };
    if strain.is_empty() {
        bail!(
            "{file}: no /odisi/strain frames on channel {channel} (channels with strain: {channels:?}); nothing to replay"
        );
    }
    if motor.is_empty() {
        tracing::warn!(
            "{file}: no /actuator/state: the regressor cannot run (no motor position); force and location MAE will be null"
        );
    }
    match args.labels {
        Labels::Gauge if force.is_empty() => bail!(
            "{file}: no /gauge/force messages: the gauge labels need them (a virtual-rig recording can use --labels truth)"
        ),
        Labels::Truth if truth.is_empty() => bail!(
            "{file}: no /sim/truth messages: --labels truth needs a virtual-rig recording (use --labels gauge)"
        ),
        _ => {}
    }
    // Location labels for `--labels gauge`.
    let location_from = match args.location {
        Some(l) => l,
        None if !truth_raw.is_empty() => Location::Truth,
        None if !markers_raw.is_empty() => Location::Mocap,
        None => Location::Truth,
    };
    let (mut location_source, location_raw): (Box<dyn LocationSource>, _) = match location_from {
        Location::Truth => (Box::new(TruthLocation), truth_raw),
        Location::Mocap => (Box::new(MocapLocation::default()), markers_raw),
    };
    if args.labels == Labels::Gauge && location_raw.is_empty() {
        tracing::warn!(
            "{file}: no {} messages: no location labels; localisation MAE will be null",
            location_from.topic()
        );
    }
    let read_s = read_start.elapsed().as_secs_f64();

    // Same stream check as live: gauge count and pitch of the first frame.
    if let Some(first) = strain.first() {
        let pitch = known_pitch(first.gauge_pitch_mm);
        if pitch.is_none() {
            tracing::warn!(
                "{file}: gauge_pitch_mm unknown (the interrogator's metadata gave none when it was recorded): the bundle's pitch of {} mm is not checked against it",
                cascade.manifest().preprocessing.gauge_pitch_mm
            );
        }
        cascade
            .check_stream(first.strain.len(), pitch)
            .map_err(|e| {
                exit::usage(anyhow!(
                    "{file}: the model bundle {} does not fit this recording: {e}",
                    args.model.display()
                ))
            })?;
    }

    let max_motor_age_ns = cascade.config().max_motor_age_ns;
    let mut motor = Track::new(motor);
    let mut force = Track::new(force);
    let mut truth = Track::new(truth);
    let mut location = RawTrack {
        track: Track::new(location_raw),
        cache: None,
    };
    if let Some(n) = args.max_frames {
        strain.truncate(n);
    }
    let mut acc = ReplayAccumulator::new();
    let mut unlabelled = 0u64;
    let mut motor_missing = 0u64;
    let mut refusals_logged = 0u32;
    let strain_frames = strain.len() as u64;

    let mut live = match args.live.live {
        Some(addr) => {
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
            Some(LiveReplay {
                server,
                pace: Pace {
                    t0: strain.first().map_or(0, |f| f.host_time_ns),
                    start: Instant::now(),
                    speed: args.speed.unwrap_or(1.0),
                    waited: std::time::Duration::ZERO,
                },
                recorded,
                next: 0,
                shapes: crate::live_view::ShapeStream::new(),
                made: 0,
                shape_errors: 0,
            })
        }
        None => None,
    };

    // Without the live view, frames go through the cascade a batch at a time (the CNN–FiLM
    // runs on the batch's frames to regress together), or one at a time if the batch plan is
    // refused. The live view paces and publishes frame by frame.
    let batch = if live.is_some() {
        1
    } else {
        match cascade.enable_batches(REPLAY_BATCH) {
            Ok(()) => REPLAY_BATCH,
            Err(e) => {
                tracing::warn!("replay: frame by frame, the batched regressor is refused: {e}");
                1
            }
        }
    };
    let mut pending: Vec<(&StrainFrame, MotorInput, Truth)> = Vec::with_capacity(batch);
    let loop_start = Instant::now();
    for frame in &strain {
        let t = frame.host_time_ns;
        if let Some(l) = &mut live {
            l.pace.wait_for(t);
            l.catch_up(t);
            l.server.offer(AnyMessage::Strain(frame.clone()));
        }
        let fresh = |lt: u64| t.saturating_sub(lt) <= max_label_age_ns;
        let truth_now = truth.at(t).copied().filter(|(lt, _)| fresh(*lt));
        let label = match args.labels {
            Labels::Gauge => force
                .at(t)
                .copied()
                .filter(|(lt, _)| fresh(*lt))
                .map(|(_, f)| {
                    let contact = f >= args.contact_threshold;
                    let location_mm = if contact {
                        match location.at(t, location_source.as_mut()) {
                            Ok(Some((lt, v))) if fresh(lt) => v,
                            Ok(_) => f64::NAN,
                            Err(e) => {
                                tracing::warn!("{} at {t} ns: {e}", location_from.topic());
                                f64::NAN
                            }
                        }
                    } else {
                        f64::NAN
                    };
                    Truth {
                        contact,
                        force_n: f,
                        location_mm,
                    }
                }),
            Labels::Truth => truth_now.map(|(_, s)| Truth {
                contact: s.contact,
                force_n: s.force_n,
                location_mm: if s.contact { s.location_mm } else { f64::NAN },
            }),
        };
        let Some(label) = label else {
            unlabelled += 1;
            continue;
        };
        let motor_in = match motor.at(t) {
            Some(&(mt, mm)) if t.saturating_sub(mt) <= max_motor_age_ns && mm.is_finite() => {
                MotorInput::LastKnown {
                    position_mm: mm,
                    age_ns: t.saturating_sub(mt),
                }
            }
            _ => {
                motor_missing += 1;
                MotorInput::Missing
            }
        };
        if batch > 1 {
            pending.push((frame, motor_in, label));
            if pending.len() == batch {
                flush(&mut cascade, &mut pending, &mut acc, &mut refusals_logged);
            }
            continue;
        }
        let t0 = Instant::now();
        let result = cascade.estimate_with(&frame.strain, motor_in, label.contact);
        let dt = t0.elapsed();
        acc.push_latency_ns(u64::try_from(dt.as_nanos()).unwrap_or(u64::MAX));
        match result {
            Ok(est) => {
                acc.push(&label, &est);
                if let Some(l) = &mut live {
                    publish(l, frame, &est, motor_in, truth_now.map(|(_, s)| s));
                }
            }
            Err(e) => {
                if refusals_logged < 5 {
                    tracing::warn!("frame {} at {t} ns: {e}", frame.sequence);
                    refusals_logged += 1;
                }
                acc.push_refused(&label);
            }
        }
    }
    flush(&mut cascade, &mut pending, &mut acc, &mut refusals_logged);
    let mut shapes = 0;
    let mut cascade_s = loop_start.elapsed().as_secs_f64();
    if let Some(mut l) = live {
        cascade_s -= l.pace.waited.as_secs_f64();
        l.catch_up(u64::MAX);
        shapes = l.made;
        if l.shape_errors > 0 {
            tracing::warn!("{} frames gave no shape", l.shape_errors);
        }
        let url = l.server.url();
        let mut stats = l.server.shutdown();
        // Recorded frames are not received now: their age says nothing about the server.
        stats.frame_latency_ns.clear();
        eprint!("{}", stats.text(&url));
    }
    let metrics = acc.finish();
    if metrics.frames == 0 {
        bail!(
            "{file}: none of the {strain_frames} strain frames has a label within {} ms (labels: {:?})",
            args.max_label_age_ms,
            args.labels
        );
    }
    #[allow(clippy::cast_precision_loss)]
    let frames_per_s = if cascade_s > 0.0 {
        metrics.frames as f64 / cascade_s
    } else {
        f64::INFINITY
    };
    Ok(ReplayReport {
        file: args.file.display().to_string(),
        model: args.model.display().to_string(),
        labels: args.labels,
        location: (args.labels == Labels::Gauge).then_some(location_from),
        channel,
        strain_frames,
        unlabelled,
        motor_missing,
        frames_per_s,
        cascade_s,
        read_s,
        shapes,
        metrics,
    })
}

/// Serve one frame's estimate, shape and scene (`--live`).
fn publish(
    l: &mut LiveReplay,
    frame: &StrainFrame,
    est: &clf_infer::Estimate,
    motor_in: MotorInput,
    truth: Option<TruthSample>,
) {
    // Everything served keeps the recording's time base: the estimate is stamped with its frame.
    let t = frame.host_time_ns;
    l.server
        .offer(AnyMessage::ContactEstimate(crate::messages::estimate(
            t, t, est,
        )));
    let contact_at = est
        .contact
        .then(|| est.refined_location_mm.or(est.location_mm))
        .flatten();
    let first = f64::from(frame.first_gauge_location_mm);
    match l.shapes.frame(&crate::live_view::ShapeFrame {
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
            l.made += 1;
            l.server.offer(AnyMessage::Shape(out.message));
            l.server.offer(AnyMessage::Scene(out.scene));
        }
        Err(e) => {
            l.shape_errors += 1;
            if l.shape_errors <= 3 {
                tracing::warn!("frame {}: no shape: {e}", frame.sequence);
            }
        }
    }
}

/// Frames per cascade batch in replay.
pub const REPLAY_BATCH: usize = 16;

/// Runs the cascade on the pending frames (one batch) and scores them; each frame's latency
/// is the batch's time over its frames.
fn flush(
    cascade: &mut clf_infer::Cascade,
    pending: &mut Vec<(&StrainFrame, MotorInput, Truth)>,
    acc: &mut ReplayAccumulator,
    refusals_logged: &mut u32,
) {
    if pending.is_empty() {
        return;
    }
    let input: Vec<clf_infer::BatchFrame<'_>> = pending
        .iter()
        .map(|(f, motor, label)| clf_infer::BatchFrame {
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
        acc.push_latency_ns(u64::try_from(per_frame).unwrap_or(u64::MAX));
        match result {
            Ok(est) => acc.push(label, &est),
            Err(e) => {
                if *refusals_logged < 5 {
                    tracing::warn!("frame {} at {} ns: {e}", frame.sequence, frame.host_time_ns);
                    *refusals_logged += 1;
                }
                acc.push_refused(label);
            }
        }
    }
    pending.clear();
}

fn opt(v: Option<f64>, decimals: usize, unit: &str) -> String {
    match v {
        Some(x) => format!("{x:.decimals$}{unit}"),
        None => "n/a".into(),
    }
}

/// The human-readable table.
pub fn table(r: &ReplayReport) -> String {
    let m = &r.metrics;
    let c = &m.confusion;
    let lat = m.latency.as_ref();
    let mut rows: Vec<(&str, String)> = vec![
        ("recording", r.file.clone()),
        ("model", r.model.clone()),
        (
            "labels",
            match r.location {
                Some(l) => format!("gauge force, location from {}", l.topic()),
                None => "/sim/truth".into(),
            },
        ),
        (
            "frames",
            format!(
                "{} scored ({} strain frames, {} unlabelled, {} refused, {} without motor)",
                m.frames, r.strain_frames, r.unlabelled, m.refused, r.motor_missing
            ),
        ),
        ("contact frames", m.contact_frames.to_string()),
        ("ROC-AUC", opt(m.roc_auc, 4, "")),
        ("precision", opt(m.precision, 4, "")),
        ("recall", opt(m.recall, 4, "")),
        (
            "confusion",
            format!("tp {} fp {} tn {} fn {}", c.tp, c.fp, c.tn, c.fn_),
        ),
        (
            "force MAE",
            format!(
                "{} over {} frames",
                opt(m.force_mae_n, 4, " N"),
                m.force_samples
            ),
        ),
        (
            "localisation MAE",
            format!(
                "{} (refined {}) over {} frames",
                opt(m.loc_mae_mm, 2, " mm"),
                opt(m.refined_loc_mae_mm, 2, " mm"),
                m.loc_samples
            ),
        ),
        (
            "cascade MAE (TP)",
            format!(
                "force {}, location {}",
                opt(m.cascade_force_mae_n, 4, " N"),
                opt(m.cascade_loc_mae_mm, 2, " mm")
            ),
        ),
        ("frames/s", format!("{:.0}", r.frames_per_s)),
    ];
    if let Some(l) = lat {
        rows.push((
            "latency",
            format!(
                "p50 {:.1} µs, p90 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
                l.p50_us, l.p90_us, l.p99_us, l.max_us
            ),
        ));
    }
    let width = rows.iter().map(|(k, _)| k.len()).max().unwrap_or(0);
    let mut s = String::new();
    for (k, v) in rows {
        s.push_str(&format!("{k:<width$}  {v}\n"));
    }
    s
}
