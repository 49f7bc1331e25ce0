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
//!
//! # Module map
//! - this file: the report ([`ReplayReport`], [`table`]), `run`, and [`replay`] as its steps;
//! - [`read`]: the recording read into time-sorted tracks, the channel and label sources
//!   chosen, the stream checked against the bundle;
//! - [`tracks`]: latest at or before, and from it each frame's label and motor input;
//! - [`live`]: `--live`: the recorded pace, the recording's messages served, each frame's
//!   estimate, shape and scene;
//! - [`batches`]: the cascade loop, a batch at a time or frame by frame, scored.

mod batches;
mod live;
mod read;
mod tracks;

use std::io::Write;
use std::process::ExitCode;

use anyhow::{anyhow, bail};
use clf_infer::ReplayMetrics;
use serde::Serialize;

use crate::cli::{Labels, Location, ReplayArgs};
use crate::estimate::load_cascade;
use crate::exit;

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

/// Frames per cascade batch in replay.
pub const REPLAY_BATCH: usize = 16;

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

/// Run the replay and return the report (also used by tests and benches).
pub fn replay(args: &ReplayArgs) -> anyhow::Result<ReplayReport> {
    let max_label_age_ns = check_args(args)?;
    let mut cascade = load_cascade(&args.model)?;
    let mut rec = read::read(args, max_label_age_ns)?;
    read::check_stream(&cascade, &rec.strain, args)?;
    let max_motor_age_ns = cascade.config().max_motor_age_ns;
    if let Some(n) = args.max_frames {
        rec.strain.truncate(n);
    }
    let strain_frames = rec.strain.len() as u64;

    let mut live = live::start(args, &rec.strain, std::mem::take(&mut rec.recorded))?;
    let batch = batches::batch_size(&mut cascade, live.is_some());
    let scored = batches::score(
        &mut cascade,
        &rec.strain,
        &mut rec.inputs,
        max_motor_age_ns,
        &mut live,
        batch,
    );
    let mut cascade_s = scored.loop_s;
    let mut shapes = 0;
    if let Some(l) = live {
        let end = l.finish();
        cascade_s -= end.waited_s;
        shapes = end.shapes;
    }

    let metrics = scored.acc.finish();
    if metrics.frames == 0 {
        bail!(
            "{}: none of the {strain_frames} strain frames has a label within {} ms (labels: {:?})",
            args.file.display(),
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
        location: (args.labels == Labels::Gauge).then_some(rec.inputs.location_from),
        channel: rec.channel,
        strain_frames,
        unlabelled: scored.unlabelled,
        motor_missing: scored.motor_missing,
        frames_per_s,
        cascade_s,
        read_s: rec.read_s,
        shapes,
        metrics,
    })
}

/// The usage checks of the numbers given; the label age limit in ns.
fn check_args(args: &ReplayArgs) -> anyhow::Result<u64> {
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
    Ok(max_label_age_ns)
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
