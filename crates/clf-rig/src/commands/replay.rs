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
//!     --contact-threshold` (0.01 N), force label = that gauge force; location label =
//!     `/sim/truth` `location_mm` while the truth says contact (virtual-rig recordings). A
//!     recording without `/sim/truth` has no location label here and the localisation MAE is
//!     reported as `null` (a hardware recording's location comes from the motion-capture
//!     markers: build it with `clf-rig dataset --labels mocap`).
//!   - `truth`: contact, force and location all from `/sim/truth` (virtual rig only).
//!
//! A frame whose label is missing or older than `--max-label-age-ms` (250 ms, as the dataset
//! builder) is skipped and counted (`unlabelled`).
//!
//! The regressor runs on every frame the classifier calls contact **and** on every true-contact
//! frame (`Cascade::estimate_with(.., truth.contact)`), so the force and localisation MAE over
//! ground-truth contact frames is defined as in the paper; `cascade_*` MAEs are over true
//! positives only. Latency is the cascade time per frame (`Instant` around the call);
//! `frames_per_s` is frames over the time spent in the cascade loop (reading and decoding the
//! file are timed apart as `read_s`).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, anyhow, bail};
use clap::{Args, ValueEnum};
use clf_infer::{Cascade, CascadeConfig, MotorInput, ReplayAccumulator, ReplayMetrics, Truth};
use recording::{AnyMessage, ReadFilter, RecordingReader, Topic};
use serde::Serialize;

use crate::exit;

/// Where the labels of `replay` come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Labels {
    /// Contact and force from `/gauge/force` (force ≥ threshold), location from `/sim/truth`.
    Gauge,
    /// Contact, force and location from the virtual rig's `/sim/truth`.
    Truth,
}

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recording.
    #[arg(value_name = "FILE.mcap")]
    pub file: PathBuf,
    /// Model bundle folder (bundle.json, gb.json, cnn_film.onnx, golden.json).
    #[arg(long, value_name = "DIR")]
    pub model: PathBuf,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Label source.
    #[arg(long, value_enum, default_value_t = Labels::Gauge)]
    pub labels: Labels,
    /// ODiSI channel to replay (default: the only channel in the file, else 1).
    #[arg(long, value_name = "N")]
    pub channel: Option<u8>,
    /// Gauge force at and above which a frame is labelled contact, N (`--labels gauge`).
    #[arg(long, default_value_t = 0.01, value_name = "N")]
    pub contact_threshold: f64,
    /// Oldest label (force or truth) still paired with a frame, ms.
    #[arg(long, default_value_t = 250.0, value_name = "MS")]
    pub max_label_age_ms: f64,
}

/// The JSON object of `--json`: the clf-infer metrics plus what was replayed.
#[derive(Debug, Serialize)]
pub struct ReplayReport {
    pub file: String,
    pub model: String,
    pub labels: Labels,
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

/// Latest value at or before a time in a time-sorted series, walked forward.
struct Track<T> {
    items: Vec<(u64, T)>,
    next: usize,
}

impl<T> Track<T> {
    fn new(items: Vec<(u64, T)>) -> Self {
        Self { items, next: 0 }
    }

    fn at(&mut self, t: u64) -> Option<&(u64, T)> {
        while self.items.get(self.next).is_some_and(|(ti, _)| *ti <= t) {
            self.next += 1;
        }
        self.next.checked_sub(1).and_then(|i| self.items.get(i))
    }
}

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
    // f64 ms to whole ns; the range is checked above and saturates far beyond any recording.
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let max_label_age_ns = (args.max_label_age_ms * 1e6) as u64;

    let mut cascade = load_cascade(&args.model)?;

    let read_start = Instant::now();
    let mut reader = RecordingReader::open(&args.file)
        .with_context(|| format!("opening recording {}", args.file.display()))?;
    let filter = ReadFilter {
        sort_by_time: true,
        ..ReadFilter::topics(&[
            Topic::Strain,
            Topic::ActuatorState,
            Topic::Force,
            Topic::ContactTruth,
        ])
    };
    let partial = reader.read_messages(&filter);
    if let Some(damage) = &partial.damage {
        tracing::warn!(
            "{}: {damage}; replaying the {} messages before the damage (`clf-rig recover` repairs the file)",
            args.file.display(),
            partial.value.len()
        );
    }
    let mut strain = Vec::new();
    let mut motor = Vec::new();
    let mut force = Vec::new();
    let mut truth = Vec::new();
    let mut channels = std::collections::BTreeSet::new();
    for m in partial.value {
        match m.message {
            AnyMessage::Strain(f) => {
                channels.insert(f.channel);
                strain.push(f);
            }
            AnyMessage::ActuatorState(s) => motor.push((m.log_time_ns, s.position_mm)),
            AnyMessage::Force(f) => force.push((m.log_time_ns, f.force_n)),
            AnyMessage::ContactTruth(t) => truth.push((
                m.log_time_ns,
                TruthSample {
                    contact: t.contact,
                    force_n: t.force_n,
                    location_mm: t.location_mm,
                },
            )),
            _ => {}
        }
    }
    let file = args.file.display();
    let channel = match (args.channel, channels.len()) {
        (Some(c), _) => c,
        (None, 1) => channels.first().copied().unwrap_or(1),
        (None, _) => 1,
    };
    strain.retain(|f| f.channel == channel);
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
    if args.labels == Labels::Gauge && truth.is_empty() {
        tracing::warn!("{file}: no /sim/truth: no location labels; localisation MAE will be null");
    }
    let read_s = read_start.elapsed().as_secs_f64();

    // Same stream check as live: gauge count and pitch of the first frame.
    if let Some(first) = strain.first() {
        cascade
            .check_stream(first.strain.len(), known_pitch(first.gauge_pitch_mm))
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
    let mut acc = ReplayAccumulator::new();
    let mut unlabelled = 0u64;
    let mut motor_missing = 0u64;
    let mut refusals_logged = 0u32;
    let strain_frames = strain.len() as u64;

    let loop_start = Instant::now();
    for frame in &strain {
        let t = frame.host_time_ns;
        let fresh = |lt: u64| t.saturating_sub(lt) <= max_label_age_ns;
        let truth_now = truth.at(t).copied().filter(|(lt, _)| fresh(*lt));
        let label = match args.labels {
            Labels::Gauge => force
                .at(t)
                .copied()
                .filter(|(lt, _)| fresh(*lt))
                .map(|(_, f)| {
                    let contact = f >= args.contact_threshold;
                    let location_mm = match truth_now {
                        Some((_, s)) if contact && s.contact => s.location_mm,
                        _ => f64::NAN,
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
        let t0 = Instant::now();
        let result = cascade.estimate_with(&frame.strain, motor_in, label.contact);
        let dt = t0.elapsed();
        acc.push_latency_ns(u64::try_from(dt.as_nanos()).unwrap_or(u64::MAX));
        match result {
            Ok(est) => acc.push(&label, &est),
            Err(e) => {
                if refusals_logged < 5 {
                    tracing::warn!("frame {} at {t} ns: {e}", frame.sequence);
                    refusals_logged += 1;
                }
                acc.push_refused(&label);
            }
        }
    }
    let cascade_s = loop_start.elapsed().as_secs_f64();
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
        channel,
        strain_frames,
        unlabelled,
        motor_missing,
        frames_per_s,
        cascade_s,
        read_s,
        metrics,
    })
}

/// A recorded pitch of 0 or NaN means the interrogator's metadata gave none.
fn known_pitch(p: f32) -> Option<f64> {
    (p.is_finite() && p > 0.0).then_some(f64::from(p))
}

/// Load a bundle with the live settings; a bundle that is refused exits 2 (a configuration
/// problem, not a device failure).
pub fn load_cascade(dir: &Path) -> anyhow::Result<Cascade> {
    if !dir.is_dir() {
        return Err(exit::usage(anyhow!(
            "model bundle {}: no such folder",
            dir.display()
        )));
    }
    Cascade::load(dir, CascadeConfig::default())
        .map_err(|e| exit::usage(anyhow!("model bundle {} refused: {e}", dir.display())))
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
        ("labels", format!("{:?}", r.labels).to_lowercase()),
        (
            "frames",
            format!(
                "{} scored ({} strain frames, {} unlabelled, {} refused, {} without motor)",
                m.frames, r.strain_frames, r.unlabelled, m.refused, r.motor_missing
            ),
        ),
        ("contact frames", m.contact_frames.to_string()),
        ("ROC-AUC", opt(m.roc_auc, 4, "")),
        ("precision", format!("{:.4}", m.precision)),
        ("recall", format!("{:.4}", m.recall)),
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
