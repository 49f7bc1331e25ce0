//! Dataset builder: recordings in, fixed-rate samples out (the paper's 20 Hz by default).
//!
//! # Sampling
//! Ticks lie on a grid of period `1 / rate_hz` aligned to the Unix epoch (a tick is a whole
//! multiple of the period in ns), from the first tick at or after the recording's first strain
//! frame to its last strain frame. Aligning to the epoch rather than to the first frame makes the
//! sample times of a recording the same however it is cut or recovered.
//!
//! # Resampling rule, per stream
//! Every stream uses its **latest value at or before the tick** (a value stamped exactly at the
//! tick counts), by MCAP log time = host receive time. Nothing is interpolated, so a sample only
//! holds values the rig had actually produced by that instant, as the live cascade would.
//! - `/odisi/strain`: the latest frame's `strain[first_gauge .. first_gauge + gauge_count]` (µε, NaN
//!   kept as NaN). A frame with fewer gauges than that is an error
//!   ([`RecordingError::GaugeCountMismatch`]), as in the model bundle's rule.
//!   Only one ODiSI channel is sampled: `strain_channel`, or by default the channel of the
//!   recording's first strain frame; frames of other channels are skipped and counted.
//! - `/actuator/state`: `position_mm` (tendon travel from home, mm).
//! - `/gauge/force`: `force_n` (N, sign convention applied by the driver).
//! - contact label: `force_n >= contact_threshold_n` (0.01 N by default) on that same force value.
//! - contact location: the location source's latest value (`/sim/truth` `location_mm` with
//!   [`TruthLocation`], or the mocap crate's label of `/mocap/markers` with
//!   [`crate::MocapLocation`]), reported only when the label is contact (NaN otherwise, and NaN
//!   when the source has no valid value then).
//! - test id and repetition: those of the latest `/protocol/event` at or before the tick, unless
//!   that event is a `TEST_END` or `ABORT` (then `""` and 0: between tests; also before the
//!   first event). A recording with no protocol events takes the test id of its file metadata
//!   and repetition 0.
//!
//! A sample is dropped (and counted in [`RecordingReport`]) when strain, motor or force has no
//! value yet at the tick, or when its latest value is older than `max_age_ns` (250 ms by
//! default): a stream that stopped does not get silently repeated. Samples outside a test
//! (empty test id) are dropped too unless `keep_outside_tests` is set. Every sampled frame must
//! have the gauge pitch of the first one (within 1e-6 mm, as the model bundle requires), else
//! [`RecordingError::GaugePitchMismatch`].
//!
//! # Force targets
//! The CNN–FiLM regression targets (`docs/bundle-format.md`) are part of the bundle's contract
//! and live with it in `clf-infer` (`clf_infer::targets::dataset_targets` gives the table's
//! target columns from [`Dataset::contact`], [`Dataset::force_n`] and [`Dataset::location_mm`]).

use std::path::{Path, PathBuf};

use crate::cdr::CdrReader;
use crate::error::{RecordingError, Result};
use crate::msg::{
    ActuatorState, ContactTruth, EventKind, Force, ProtocolEvent, RosMessage, StrainFrame, Topic,
};
use crate::reader::{Partial, RecordingReader};

/// Where contact locations come from.
///
/// The builder keeps the raw messages of [`LocationSource::topic`] and calls
/// [`LocationSource::location_mm`] only on the message each tick uses (the latest at or before
/// it), at most once per message, so an expensive source (a backbone fit per motion-capture
/// frame) costs the sample rate, not the stream rate.
pub trait LocationSource {
    /// Topic the source reads.
    fn topic(&self) -> Topic;
    /// What the location is for, in error messages.
    fn describe(&self) -> &'static str;
    /// The contact location (mm from the base) this message gives; NaN when it gives none
    /// (no contact, or a frame the source refuses). An error only for a payload that does not
    /// decode.
    fn location_mm(
        &mut self,
        log_time_ns: u64,
        data: &[u8],
    ) -> std::result::Result<f64, crate::CdrError>;
}

/// Location from the virtual rig's ground truth (`/sim/truth`).
#[derive(Debug, Clone, Copy, Default)]
pub struct TruthLocation;

impl LocationSource for TruthLocation {
    fn topic(&self) -> Topic {
        Topic::ContactTruth
    }

    fn describe(&self) -> &'static str {
        "contact location from /sim/truth"
    }

    fn location_mm(
        &mut self,
        log_time_ns: u64,
        data: &[u8],
    ) -> std::result::Result<f64, crate::CdrError> {
        let t = ContactTruth::from_cdr(data, log_time_ns)?;
        Ok(if t.contact { t.location_mm } else { f64::NAN })
    }
}

/// Resolves the location stream at each tick: the latest message at or before the tick, once a
/// later message (or the end of the file) shows that no other can come.
#[derive(Default)]
struct LocationTrack {
    /// Recent messages: the one the last resolved tick used, and everything after it.
    history: std::collections::VecDeque<(u64, Vec<u8>)>,
    /// Per tick (same index as the builder's tick list): time of the message used and location.
    resolved: Vec<Option<(u64, f64)>>,
    cache: Option<(u64, f64)>,
    out_of_order: u64,
}

impl LocationTrack {
    fn push(&mut self, t: u64, data: &[u8]) {
        if self.history.back().is_some_and(|(last, _)| t < *last) {
            self.out_of_order += 1;
            return;
        }
        self.history.push_back((t, data.to_vec()));
    }

    /// With no tick pending, forget messages that no tick at or after `next_tick` can use.
    fn prune_before(&mut self, pending: bool, next_tick: u64) {
        if pending {
            return;
        }
        let keep_from = self
            .history
            .partition_point(|(t, _)| *t <= next_tick)
            .saturating_sub(1);
        self.history.drain(..keep_from);
    }

    /// Resolve every pending tick that is before the newest message (all of them at the end).
    fn resolve(
        &mut self,
        ticks: &[(u64, u64)],
        at_end: bool,
        source: &mut dyn LocationSource,
    ) -> std::result::Result<(), (u64, crate::CdrError)> {
        let newest = self.history.back().map(|(t, _)| *t);
        while let Some(&(tick, _)) = ticks.get(self.resolved.len()) {
            if !at_end && newest.is_none_or(|n| n <= tick) {
                break;
            }
            // Latest at or before the tick.
            let idx = crate::latest_at_or_before(self.history.make_contiguous(), tick, |(t, _)| *t);
            let value = match idx.and_then(|i| self.history.get(i)) {
                None => None,
                Some((t, data)) => match self.cache {
                    Some((ct, v)) if ct == *t => Some((ct, v)),
                    _ => {
                        let v = source.location_mm(*t, data).map_err(|e| (*t, e))?;
                        self.cache = Some((*t, v));
                        Some((*t, v))
                    }
                },
            };
            self.resolved.push(value);
            // Later ticks can only use this message or newer ones.
            if let Some(i) = idx {
                self.history.drain(..i);
            }
        }
        Ok(())
    }
}

/// How samples are made.
#[derive(Debug, Clone)]
pub struct DatasetOptions {
    /// Sample rate, Hz (the paper: 20).
    pub rate_hz: f64,
    /// Gauges per sample (the robot's 263).
    pub gauge_count: usize,
    /// First gauge of the window in the frame.
    pub first_gauge: usize,
    /// Contact when the gauge force is at least this, N.
    pub contact_threshold_n: f64,
    /// Oldest value a sample may use, ns.
    pub max_age_ns: u64,
    /// ODiSI channel to sample. `None`: the channel of the recording's first strain frame.
    /// Frames of other channels are skipped and counted.
    pub strain_channel: Option<u8>,
    /// Keep samples taken outside a test (empty test id: before the first protocol event,
    /// between a `TEST_END`/`ABORT` and the next event, or all of a recording without events
    /// or metadata test id). Default false: the paper's datasets hold test samples only.
    pub keep_outside_tests: bool,
}

impl Default for DatasetOptions {
    fn default() -> Self {
        Self {
            rate_hz: 20.0,
            gauge_count: 263,
            first_gauge: 0,
            contact_threshold_n: 0.01,
            max_age_ns: 250_000_000,
            strain_channel: None,
            keep_outside_tests: false,
        }
    }
}

impl DatasetOptions {
    fn period_ns(&self) -> Result<u64> {
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 1e6) {
            return Err(RecordingError::InvalidOption {
                option: "rate_hz",
                value: self.rate_hz.to_string(),
                reason: "must be in (0, 1e6] Hz",
            });
        }
        if self.gauge_count == 0 {
            return Err(RecordingError::InvalidOption {
                option: "gauge_count",
                value: "0".into(),
                reason: "must be positive",
            });
        }
        Ok((1e9 / self.rate_hz).round() as u64)
    }
}

/// Samples of one or more recordings, column by column (numpy-ready).
#[derive(Debug, Clone, Default)]
pub struct Dataset {
    pub gauge_count: usize,
    pub rate_hz: f64,
    /// Gauge pitch of the sampled frames, mm (every recording must agree within 1e-6 mm).
    pub gauge_pitch_mm: Option<f32>,
    /// Location along the fiber of the window's first gauge, mm (from the first sampled frame).
    pub window_start_mm: Option<f64>,
    /// `[len, gauge_count]` row-major, µε.
    pub strain: Vec<f32>,
    pub motor_mm: Vec<f64>,
    pub force_n: Vec<f64>,
    pub contact: Vec<bool>,
    /// mm from the base; NaN without contact.
    pub location_mm: Vec<f64>,
    pub test_id: Vec<String>,
    pub repetition: Vec<u8>,
    /// Tick time, ns since the Unix epoch.
    pub time_ns: Vec<u64>,
    /// Seconds since the recording's first sample.
    pub time_s: Vec<f64>,
    /// Index into `sources`.
    pub recording: Vec<u32>,
    pub sources: Vec<PathBuf>,
    pub reports: Vec<RecordingReport>,
}

impl Dataset {
    pub fn len(&self) -> usize {
        self.time_ns.len()
    }

    pub fn is_empty(&self) -> bool {
        self.time_ns.is_empty()
    }

    /// Strain of sample `i`.
    pub fn strain_row(&self, i: usize) -> Option<&[f32]> {
        self.strain
            .get(i * self.gauge_count..(i + 1) * self.gauge_count)
    }

    /// Check that every column has `len` entries.
    pub fn check(&self) -> Result<()> {
        let n = self.len();
        let cols: [(&'static str, usize); 10] = [
            ("strain", self.strain.len() / self.gauge_count.max(1)),
            ("motor_mm", self.motor_mm.len()),
            ("force_n", self.force_n.len()),
            ("contact", self.contact.len()),
            ("location_mm", self.location_mm.len()),
            ("test_id", self.test_id.len()),
            ("repetition", self.repetition.len()),
            ("time_s", self.time_s.len()),
            ("recording", self.recording.len()),
            ("time_ns", n),
        ];
        for (column, len) in cols {
            if len != n {
                return Err(RecordingError::RaggedDataset {
                    column,
                    rows: n,
                    len,
                });
            }
        }
        Ok(())
    }
}

/// What happened to one recording.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecordingReport {
    pub path: PathBuf,
    pub strain_frames: u64,
    pub ticks: u64,
    pub samples: u64,
    pub dropped_no_motor: u64,
    pub dropped_no_force: u64,
    pub dropped_stale_strain: u64,
    pub dropped_stale_motor: u64,
    pub dropped_stale_force: u64,
    /// Strain frames of another ODiSI channel than the one sampled (skipped).
    pub other_channel_frames: u64,
    /// Strain frames whose log time went backwards (skipped).
    pub strain_out_of_order: u64,
    /// Location-topic messages whose log time went backwards (skipped).
    pub location_out_of_order: u64,
    pub contact_samples: u64,
    /// Samples outside a test (empty test id), dropped unless `keep_outside_tests`.
    pub dropped_outside_test: u64,
    /// Contact samples whose location was unknown (NaN).
    pub contact_without_location: u64,
    /// Damage that ended the read early (samples before it are kept).
    pub damage: Option<String>,
}

/// Scalar time series, sorted by time once the file is read.
#[derive(Debug, Default)]
struct Series<T> {
    t: Vec<u64>,
    v: Vec<T>,
}

impl<T: Clone> Series<T> {
    fn push(&mut self, t: u64, v: T) {
        self.t.push(t);
        self.v.push(v);
    }

    fn sort(&mut self) {
        if self.t.windows(2).all(|w| w[0] <= w[1]) {
            return;
        }
        let mut idx: Vec<usize> = (0..self.t.len()).collect();
        idx.sort_by_key(|&i| self.t.get(i).copied().unwrap_or_default());
        let t = idx.iter().filter_map(|&i| self.t.get(i).copied()).collect();
        let v = idx.iter().filter_map(|&i| self.v.get(i).cloned()).collect();
        self.t = t;
        self.v = v;
    }

    /// Latest value at or before `tick`, with its time.
    fn at(&self, tick: u64) -> Option<(u64, &T)> {
        let i = crate::latest_at_or_before(&self.t, tick, |&t| t)?;
        Some((*self.t.get(i)?, self.v.get(i)?))
    }
}

/// Builds a [`Dataset`] recording by recording.
pub struct DatasetBuilder {
    options: DatasetOptions,
    period_ns: u64,
    location: Box<dyn LocationSource>,
    data: Dataset,
    frame: StrainFrame,
}

impl DatasetBuilder {
    pub fn new(options: DatasetOptions, location: Box<dyn LocationSource>) -> Result<Self> {
        let period_ns = options.period_ns()?;
        Ok(Self {
            data: Dataset {
                gauge_count: options.gauge_count,
                rate_hz: options.rate_hz,
                ..Default::default()
            },
            options,
            period_ns,
            location,
            frame: StrainFrame::default(),
        })
    }

    /// Add the samples of one recording. On an error (damage, wrong gauge count, missing topic,
    /// unknown schema) the samples made before it are kept, and the report says so.
    pub fn add_recording(&mut self, path: impl AsRef<Path>) -> Result<&RecordingReport> {
        let path = path.as_ref();
        let index = u32::try_from(self.data.sources.len()).unwrap_or(u32::MAX);
        self.data.sources.push(path.to_path_buf());
        let mut report = RecordingReport {
            path: path.to_path_buf(),
            ..Default::default()
        };
        let result = self.read_one(path, index, &mut report);
        if let Err(e) = &result {
            report.damage = Some(e.to_string());
        }
        self.data.reports.push(report);
        result?;
        match self.data.reports.last() {
            Some(r) => Ok(r),
            None => Err(RecordingError::NothingRecoverable {
                path: path.to_path_buf(),
            }),
        }
    }

    pub fn finish(self) -> Dataset {
        self.data
    }

    fn read_one(&mut self, path: &Path, index: u32, report: &mut RecordingReport) -> Result<()> {
        let mut reader = RecordingReader::open(path)?;
        let period = self.period_ns;
        let opts = self.options.clone();
        let location_topic = self.location.topic();

        // Strain ticks are made while streaming (only frames that a tick uses are decoded);
        // the scalar streams are collected and joined afterwards.
        let mut ticks: Vec<(u64, u64)> = Vec::new(); // (tick, frame time)
        let mut strain_rows: Vec<f32> = Vec::new();
        let mut prev: Vec<u8> = Vec::with_capacity(2048);
        let mut prev_t: Option<u64> = None;
        let mut next_tick: u64 = 0;
        let mut motor = Series::<f64>::default();
        let mut force = Series::<f64>::default();
        let mut loc = LocationTrack::default();
        let mut events = Series::<(EventKind, String, u8)>::default();
        let mut seen = [false; Topic::ALL.len()];
        let mut strain_channel: Option<Option<u8>> = opts.strain_channel.map(Some);
        let frame = &mut self.frame;
        let mut pitch = self.data.gauge_pitch_mm;
        let mut window_start = self.data.window_start_mm;
        let location = &mut self.location;

        let mut emit = |tick: u64,
                        frame_t: u64,
                        raw: &[u8],
                        report: &mut RecordingReport,
                        ticks: &mut Vec<(u64, u64)>,
                        rows: &mut Vec<f32>|
         -> Result<()> {
            report.ticks += 1;
            if tick.saturating_sub(frame_t) > opts.max_age_ns {
                report.dropped_stale_strain += 1;
                return Ok(());
            }
            let mut r = CdrReader::new(raw)
                .map_err(|source| decode_err(path, Topic::Strain, frame_t, source))?;
            frame
                .decode_into(&mut r)
                .map_err(|source| decode_err(path, Topic::Strain, frame_t, source))?;
            let end = opts.first_gauge + opts.gauge_count;
            let Some(window) = frame.strain.get(opts.first_gauge..end) else {
                return Err(RecordingError::GaugeCountMismatch {
                    path: path.to_path_buf(),
                    sequence: frame.sequence,
                    host_time_ns: frame_t,
                    expected: opts.gauge_count,
                    first_gauge: opts.first_gauge,
                    found: frame.strain.len(),
                });
            };
            match pitch {
                None => {
                    pitch = Some(frame.gauge_pitch_mm);
                    window_start = Some(frame.gauge_location_mm(opts.first_gauge));
                }
                Some(p) if (f64::from(p) - f64::from(frame.gauge_pitch_mm)).abs() > 1e-6 => {
                    return Err(RecordingError::GaugePitchMismatch {
                        path: path.to_path_buf(),
                        sequence: frame.sequence,
                        expected_mm: p,
                        found_mm: frame.gauge_pitch_mm,
                    });
                }
                Some(_) => {}
            }
            rows.extend_from_slice(window);
            ticks.push((tick, frame_t));
            Ok(())
        };

        let result = reader.for_each_message(|m| {
            let Some(topic) = m.channel.checked_topic(path)? else {
                return Ok(());
            };
            if let Some(s) = Topic::ALL
                .iter()
                .position(|t| *t == topic)
                .and_then(|i| seen.get_mut(i))
            {
                *s = true;
            }
            let t = m.log_time_ns;
            match topic {
                Topic::Strain => {
                    let channel = StrainFrame::peek_channel(m.data);
                    let wanted = *strain_channel.get_or_insert(channel);
                    if channel != wanted {
                        report.other_channel_frames += 1;
                        return Ok(());
                    }
                    report.strain_frames += 1;
                    match prev_t {
                        None => next_tick = t.div_ceil(period) * period,
                        Some(p) if t < p => {
                            report.strain_out_of_order += 1;
                            return Ok(());
                        }
                        Some(p) => {
                            while next_tick < t {
                                emit(next_tick, p, &prev, report, &mut ticks, &mut strain_rows)?;
                                next_tick += period;
                            }
                        }
                    }
                    prev.clear();
                    prev.extend_from_slice(m.data);
                    prev_t = Some(t);
                }
                Topic::ActuatorState => {
                    let a = ActuatorState::from_cdr(m.data, t)
                        .map_err(|source| decode_err(path, topic, t, source))?;
                    motor.push(t, a.position_mm);
                }
                Topic::Force => {
                    let f = Force::from_cdr(m.data, t)
                        .map_err(|source| decode_err(path, topic, t, source))?;
                    force.push(t, f.force_n);
                }
                Topic::ProtocolEvent => {
                    let e = ProtocolEvent::from_cdr(m.data, t)
                        .map_err(|source| decode_err(path, topic, t, source))?;
                    events.push(t, (e.kind, e.test_id, e.repetition));
                }
                _ => {}
            }
            if topic == location_topic {
                loc.push(t, m.data);
            }
            loc.resolve(&ticks, false, location.as_mut())
                .map_err(|(t, source)| decode_err(path, location_topic, t, source))?;
            if prev_t.is_some() {
                loc.prune_before(loc.resolved.len() < ticks.len(), next_tick);
            }
            Ok(())
        });
        // The last frame also serves a tick stamped exactly at its time.
        let mut result = result.map(|_| ());
        if result.is_ok()
            && let Some(p) = prev_t
            && next_tick == p
        {
            result = emit(next_tick, p, &prev, report, &mut ticks, &mut strain_rows);
        }

        let seen_topic = |t: Topic| {
            Topic::ALL
                .iter()
                .position(|x| *x == t)
                .and_then(|i| seen.get(i).copied())
                .unwrap_or(false)
        };
        if result.is_ok() {
            for (topic, needed_for) in [
                (Topic::Strain, "the strain of every sample"),
                (Topic::ActuatorState, "the motor position of every sample"),
                (Topic::Force, "the force and contact label of every sample"),
            ] {
                if !seen_topic(topic) {
                    result = Err(RecordingError::MissingTopic {
                        path: path.to_path_buf(),
                        topic: topic.name(),
                        needed_for,
                    });
                    break;
                }
            }
        }

        if let Err((t, source)) = loc.resolve(&ticks, true, self.location.as_mut())
            && result.is_ok()
        {
            result = Err(decode_err(path, location_topic, t, source));
        }
        report.location_out_of_order = loc.out_of_order;
        motor.sort();
        force.sort();
        events.sort();
        let default_test = reader.info().map(|i| i.test_id).unwrap_or_default();
        let location_present = seen_topic(location_topic);

        let first_tick = ticks.first().map(|(t, _)| *t).unwrap_or_default();
        let d = &mut self.data;
        d.gauge_pitch_mm = pitch;
        d.window_start_mm = window_start;
        for (row, (tick, _)) in ticks.iter().enumerate() {
            let Some((tm, m)) = motor.at(*tick) else {
                report.dropped_no_motor += 1;
                continue;
            };
            let Some((tf, f)) = force.at(*tick) else {
                report.dropped_no_force += 1;
                continue;
            };
            if tick.saturating_sub(tm) > opts.max_age_ns {
                report.dropped_stale_motor += 1;
                continue;
            }
            if tick.saturating_sub(tf) > opts.max_age_ns {
                report.dropped_stale_force += 1;
                continue;
            }
            let (test_id, repetition) = if events.t.is_empty() {
                (default_test.clone(), 0)
            } else {
                match events.at(*tick) {
                    Some((_, (EventKind::TestEnd | EventKind::Abort, _, _))) | None => {
                        (String::new(), 0)
                    }
                    Some((_, (_, id, rep))) => (id.clone(), *rep),
                }
            };
            if test_id.is_empty() && !opts.keep_outside_tests {
                report.dropped_outside_test += 1;
                continue;
            }
            let contact = *f >= opts.contact_threshold_n;
            let location = if contact {
                report.contact_samples += 1;
                match loc.resolved.get(row).copied().flatten() {
                    Some((tl, l))
                        if tick.saturating_sub(tl) <= opts.max_age_ns && l.is_finite() =>
                    {
                        l
                    }
                    _ => {
                        report.contact_without_location += 1;
                        f64::NAN
                    }
                }
            } else {
                f64::NAN
            };
            let Some(strain) =
                strain_rows.get(row * opts.gauge_count..(row + 1) * opts.gauge_count)
            else {
                continue;
            };
            d.strain.extend_from_slice(strain);
            d.motor_mm.push(*m);
            d.force_n.push(*f);
            d.contact.push(contact);
            d.location_mm.push(location);
            d.test_id.push(test_id);
            d.repetition.push(repetition);
            d.time_ns.push(*tick);
            d.time_s.push(tick.saturating_sub(first_tick) as f64 * 1e-9);
            d.recording.push(index);
            report.samples += 1;
        }
        if result.is_ok() && report.contact_samples > 0 && !location_present {
            result = Err(RecordingError::MissingTopic {
                path: path.to_path_buf(),
                topic: location_topic.name(),
                needed_for: self.location.describe(),
            });
        }
        result
    }
}

fn decode_err(path: &Path, topic: Topic, t: u64, source: crate::CdrError) -> RecordingError {
    RecordingError::Decode {
        path: path.to_path_buf(),
        topic: topic.name().to_string(),
        sequence: 0,
        log_time_ns: t,
        source,
    }
}

/// Build a dataset from `paths` in order. Stops at the first recording that fails; the samples
/// made until then (including those of the failing recording before its damage) are returned
/// with the error.
pub fn build_dataset<P: AsRef<Path>>(
    paths: &[P],
    options: DatasetOptions,
    location: Box<dyn LocationSource>,
) -> Result<Partial<Dataset>> {
    let mut b = DatasetBuilder::new(options, location)?;
    for p in paths {
        if let Err(e) = b.add_recording(p) {
            return Ok(Partial {
                value: b.finish(),
                damage: Some(e),
            });
        }
    }
    Ok(Partial {
        value: b.finish(),
        damage: None,
    })
}
