//! Reading the recording: its messages decoded into time-sorted tracks, the strain channel
//! chosen, the label sources checked and chosen, and the stream checked against the bundle.

use std::collections::BTreeSet;
use std::time::Instant;

use anyhow::{Context, anyhow, bail};
use clf_infer::Cascade;
use recording::{
    ActuatorState, AnyMessage, ContactTruth, Force, LocationSource, MocapLocation, RecordingError,
    RecordingReader, RosMessage, StrainFrame, Topic, TruthLocation,
};

use super::live::LIVE_RECORDED;
use super::tracks::{FrameInputs, RawTrack, Track, TruthSample};
use crate::cli::{Labels, Location, ReplayArgs};
use crate::exit;
use crate::messages::known_pitch;

/// What a replay takes from the recording.
pub(super) struct Recording {
    /// Strain frames of the channel, in time order.
    pub(super) strain: Vec<StrainFrame>,
    pub(super) channel: u8,
    /// What each frame is paired with.
    pub(super) inputs: FrameInputs,
    /// The recorded messages `--live` serves as they are (empty without `--live`).
    pub(super) recorded: Vec<AnyMessage>,
    /// Time spent reading and decoding the file, s.
    pub(super) read_s: f64,
}

/// Every message of the file the replay uses, time-sorted.
struct Messages {
    strain: Vec<StrainFrame>,
    /// The channels that have strain (before `--channel` selects one).
    channels: BTreeSet<u8>,
    motor: Vec<(u64, f64)>,
    force: Vec<(u64, f64)>,
    truth: Vec<(u64, TruthSample)>,
    // Raw payloads of the location topics, labelled lazily (a backbone fit per used frame).
    truth_raw: Vec<(u64, Vec<u8>)>,
    markers_raw: Vec<(u64, Vec<u8>)>,
    recorded: Vec<AnyMessage>,
}

/// Read the recording into the tracks of a replay (the stream is checked apart, by
/// [`check_stream`]).
pub(super) fn read(args: &ReplayArgs, max_label_age_ns: u64) -> anyhow::Result<Recording> {
    let read_start = Instant::now();
    let mut m = read_messages(args)?;
    let channel = choose_channel(args, &mut m.strain, &m.channels);
    check_topics(args, &m, channel)?;
    // Location labels for `--labels gauge`.
    let location_from = match args.location {
        Some(l) => l,
        None if !m.truth_raw.is_empty() => Location::Truth,
        None if !m.markers_raw.is_empty() => Location::Mocap,
        None => Location::Truth,
    };
    let (location_source, location_raw): (Box<dyn LocationSource>, _) = match location_from {
        Location::Truth => (Box::new(TruthLocation), m.truth_raw),
        Location::Mocap => (Box::new(MocapLocation::default()), m.markers_raw),
    };
    if args.labels == Labels::Gauge && location_raw.is_empty() {
        tracing::warn!(
            "{}: no {} messages: no location labels; localisation MAE will be null",
            args.file.display(),
            location_from.topic()
        );
    }
    let read_s = read_start.elapsed().as_secs_f64();
    Ok(Recording {
        strain: m.strain,
        channel,
        inputs: FrameInputs {
            motor: Track::new(m.motor),
            force: Track::new(m.force),
            truth: Track::new(m.truth),
            location: RawTrack::new(location_raw),
            location_source,
            location_from,
            labels: args.labels,
            contact_threshold: args.contact_threshold,
            max_label_age_ns,
        },
        recorded: m.recorded,
        read_s,
    })
}

/// Decode the messages of the topics a replay uses; damage after some messages keeps what
/// came before.
fn read_messages(args: &ReplayArgs) -> anyhow::Result<Messages> {
    let mut reader = RecordingReader::open(&args.file)
        .with_context(|| format!("opening recording {}", args.file.display()))?;
    let mut strain = Vec::new();
    let mut motor = Vec::new();
    let mut force = Vec::new();
    let mut truth = Vec::new();
    let mut truth_raw: Vec<(u64, Vec<u8>)> = Vec::new();
    let mut markers_raw: Vec<(u64, Vec<u8>)> = Vec::new();
    let mut recorded: Vec<AnyMessage> = Vec::new();
    let mut channels = BTreeSet::new();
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
    match read {
        Ok(_) => {}
        // Damage after some messages: replay what came before, as the reader intends.
        Err(e @ RecordingError::Damaged { .. }) => tracing::warn!(
            "{e}; replaying the {} strain frames before the damage (`clf-rig recover` repairs the file)",
            strain.len()
        ),
        Err(e) => return Err(anyhow!(e).context(format!("reading {}", args.file.display()))),
    }
    // Time order (file order is chunk order; topics may interleave slightly out of order).
    strain.sort_by_key(|f| f.host_time_ns);
    motor.sort_by_key(|(t, _)| *t);
    force.sort_by_key(|(t, _)| *t);
    truth.sort_by_key(|(t, _)| *t);
    truth_raw.sort_by_key(|(t, _)| *t);
    markers_raw.sort_by_key(|(t, _)| *t);
    recorded.sort_by_key(AnyMessage::log_time_ns);
    Ok(Messages {
        strain,
        channels,
        motor,
        force,
        truth,
        truth_raw,
        markers_raw,
        recorded,
    })
}

/// `--channel`, or the one channel with strain, or (with a warning) the first of several,
/// whose frames alone are kept.
fn choose_channel(args: &ReplayArgs, strain: &mut Vec<StrainFrame>, channels: &BTreeSet<u8>) -> u8 {
    match args.channel {
        Some(c) => c,
        None if channels.len() <= 1 => channels.first().copied().unwrap_or(1),
        None => {
            let first = channels.first().copied().unwrap_or(1);
            strain.retain(|f| f.channel == first);
            tracing::warn!(
                "{}: strain on channels {channels:?}; replaying channel {first} (choose with --channel)",
                args.file.display()
            );
            first
        }
    }
}

/// Refuse a file without strain on the channel or without the labels' topic; warn when
/// there is no motor position.
fn check_topics(args: &ReplayArgs, m: &Messages, channel: u8) -> anyhow::Result<()> {
    let file = args.file.display();
    let channels = &m.channels;
    if m.strain.is_empty() {
        bail!(
            "{file}: no /odisi/strain frames on channel {channel} (channels with strain: {channels:?}); nothing to replay"
        );
    }
    if m.motor.is_empty() {
        tracing::warn!(
            "{file}: no /actuator/state: the regressor cannot run (no motor position); force and location MAE will be null"
        );
    }
    match args.labels {
        Labels::Gauge if m.force.is_empty() => bail!(
            "{file}: no /gauge/force messages: the gauge labels need them (a virtual-rig recording can use --labels truth)"
        ),
        Labels::Truth if m.truth.is_empty() => bail!(
            "{file}: no /sim/truth messages: --labels truth needs a virtual-rig recording (use --labels gauge)"
        ),
        _ => {}
    }
    Ok(())
}

/// Same stream check as live: gauge count and pitch of the first frame.
pub(super) fn check_stream(
    cascade: &Cascade,
    strain: &[StrainFrame],
    args: &ReplayArgs,
) -> anyhow::Result<()> {
    let Some(first) = strain.first() else {
        return Ok(());
    };
    let file = args.file.display();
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
    Ok(())
}
