#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Dataset builder against a brute-force reading of the same recording.

use std::path::Path;

use recording::synth::{SynthConfig, SynthRig, write_any};
use recording::*;

fn cfg(seconds: f64) -> SynthConfig {
    SynthConfig {
        duration_s: seconds,
        strain_hz: 200.0,
        cycle_s: 4.0,
        // Not on the 50 ms grid, so ticks fall between frames.
        start_ns: 1_796_000_000_003_141_592,
        ..Default::default()
    }
}

fn write(path: &Path, msgs: &[AnyMessage]) {
    let info = RecordingInfo {
        virtual_rig: true,
        test_id: "cv1".into(),
        ..Default::default()
    };
    let mut w = RecordingWriter::create(path, &info, WriterOptions::default()).unwrap();
    for m in msgs {
        write_any(&mut w, m).unwrap();
    }
    w.finish().unwrap();
}

fn stamp(m: &AnyMessage) -> u64 {
    m.log_time_ns()
}

/// The latest message matching `pick` at or before `tick`, by brute force.
fn latest<'a, T>(
    msgs: &'a [AnyMessage],
    tick: u64,
    pick: impl Fn(&'a AnyMessage) -> Option<T>,
) -> Option<T> {
    msgs.iter()
        .filter(|m| stamp(m) <= tick)
        .filter_map(|m| pick(m).map(|v| (stamp(m), v)))
        .max_by_key(|(t, _)| *t)
        .map(|(_, v)| v)
}

#[test]
fn samples_follow_the_latest_at_or_before_rule() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.mcap");
    let msgs: Vec<AnyMessage> = SynthRig::new(cfg(9.0)).collect();
    write(&path, &msgs);
    let ds = build_dataset(&[&path], DatasetOptions::default(), Box::new(TruthLocation))
        .unwrap()
        .into_result()
        .unwrap();
    ds.check().unwrap();
    let report = &ds.reports[0];
    // 9 s at 20 Hz; the first ticks come before the first force/motor value.
    assert!(
        (175..=181).contains(&ds.len()),
        "{} samples, {report:?}",
        ds.len()
    );
    assert!(report.contact_samples > 10 && report.contact_samples < ds.len() as u64);
    assert_eq!(report.contact_without_location, 0);
    for i in 0..ds.len() {
        let tick = ds.time_ns[i];
        assert_eq!(tick % 50_000_000, 0);
        let strain = latest(&msgs, tick, |m| match m {
            AnyMessage::Strain(s) => Some(&s.strain),
            _ => None,
        })
        .unwrap();
        assert_eq!(ds.strain_row(i).unwrap(), strain.as_slice());
        let motor = latest(&msgs, tick, |m| match m {
            AnyMessage::ActuatorState(a) => Some(a.position_mm),
            _ => None,
        })
        .unwrap();
        assert_eq!(ds.motor_mm[i], motor);
        let force = latest(&msgs, tick, |m| match m {
            AnyMessage::Force(f) => Some(f.force_n),
            _ => None,
        })
        .unwrap();
        assert_eq!(ds.force_n[i], force);
        assert_eq!(ds.contact[i], force >= 0.01);
        let truth = latest(&msgs, tick, |m| match m {
            AnyMessage::ContactTruth(t) => Some(t.location_mm),
            _ => None,
        })
        .unwrap();
        if ds.contact[i] {
            assert_eq!(ds.location_mm[i].to_bits(), truth.to_bits(), "sample {i}");
        } else {
            assert!(ds.location_mm[i].is_nan());
        }
        let (id, rep) = latest(&msgs, tick, |m| match m {
            AnyMessage::ProtocolEvent(e) => Some((e.test_id.clone(), e.repetition)),
            _ => None,
        })
        .unwrap();
        assert_eq!(
            (ds.test_id[i].as_str(), ds.repetition[i]),
            (id.as_str(), rep)
        );
        assert_eq!(ds.recording[i], 0);
    }
    // Targets: zero rows without contact, a Gaussian peaking near the location with contact.
    let regions = clf_infer::Regions::default();
    let targets = clf_infer::targets::dataset_targets(
        &regions,
        2.65,
        &ds.contact,
        &ds.force_n,
        &ds.location_mm,
    )
    .unwrap();
    for i in 0..ds.len() {
        let row = &targets[i * 64..(i + 1) * 64];
        if ds.contact[i] {
            let (j, peak) = row
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.total_cmp(b.1))
                .unwrap();
            assert!(
                (regions.centre_mm(j) - ds.location_mm[i]).abs() <= regions.width_mm() / 2.0 + 1e-9
            );
            assert!(f64::from(*peak) <= ds.force_n[i] + 1e-9);
        } else {
            assert!(row.iter().all(|v| *v == 0.0));
        }
    }
}

#[test]
fn two_recordings_concatenate_with_their_index() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.mcap");
    let b = dir.path().join("b.mcap");
    write(&a, &SynthRig::new(cfg(2.0)).collect::<Vec<_>>());
    let mut c = cfg(3.0);
    c.seed = 7;
    write(&b, &SynthRig::new(c).collect::<Vec<_>>());
    let ds = build_dataset(
        &[&a, &b],
        DatasetOptions::default(),
        Box::new(TruthLocation),
    )
    .unwrap()
    .into_result()
    .unwrap();
    let n0 = ds.reports[0].samples as usize;
    let n1 = ds.reports[1].samples as usize;
    assert_eq!(ds.len(), n0 + n1);
    assert!(ds.recording[..n0].iter().all(|r| *r == 0));
    assert!(ds.recording[n0..].iter().all(|r| *r == 1));
    assert_eq!(ds.time_s[n0], 0.0);
    assert_eq!(ds.sources, vec![a, b]);
}

#[test]
fn wrong_gauge_count_keeps_the_samples_before_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("short.mcap");
    let mut msgs: Vec<AnyMessage> = SynthRig::new(cfg(4.0)).collect();
    let switch = msgs[0].clone();
    let cut = stamp(&switch) + 2_000_000_000;
    for m in &mut msgs {
        if let AnyMessage::Strain(s) = m
            && s.host_time_ns >= cut
        {
            s.strain.truncate(200);
            s.quality.truncate(200);
        }
    }
    write(&path, &msgs);
    let got = build_dataset(&[&path], DatasetOptions::default(), Box::new(TruthLocation)).unwrap();
    let err = got.damage.expect("gauge count mismatch");
    match &err {
        RecordingError::GaugeCountMismatch {
            path: p,
            expected: 263,
            found: 200,
            ..
        } => {
            assert_eq!(p, &path)
        }
        e => panic!("{e}"),
    }
    assert!(err.to_string().contains("short.mcap"));
    let ds = got.value;
    assert!(ds.len() >= 35 && ds.len() <= 40, "{}", ds.len());
    assert!(ds.time_ns.iter().all(|t| *t < cut));
    assert!(ds.reports[0].damage.is_some());
    // Asking for the 200 gauges it has works.
    let opts = DatasetOptions {
        gauge_count: 200,
        ..Default::default()
    };
    let ds = build_dataset(&[&path], opts, Box::new(TruthLocation))
        .unwrap()
        .into_result()
        .unwrap();
    assert!(ds.len() > 70);
}

#[test]
fn missing_topics_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let msgs: Vec<AnyMessage> = SynthRig::new(cfg(3.0)).collect();
    let no_force: Vec<_> = msgs
        .iter()
        .filter(|m| !matches!(m, AnyMessage::Force(_)))
        .cloned()
        .collect();
    let p = dir.path().join("noforce.mcap");
    write(&p, &no_force);
    let err = build_dataset(&[&p], DatasetOptions::default(), Box::new(TruthLocation))
        .unwrap()
        .damage
        .unwrap();
    assert!(
        matches!(
            err,
            RecordingError::MissingTopic {
                topic: "/gauge/force",
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("noforce.mcap"));

    let no_truth: Vec<_> = msgs
        .iter()
        .filter(|m| !matches!(m, AnyMessage::ContactTruth(_)))
        .cloned()
        .collect();
    let p = dir.path().join("hardware.mcap");
    write(&p, &no_truth);
    let got = build_dataset(&[&p], DatasetOptions::default(), Box::new(TruthLocation)).unwrap();
    let err = got.damage.unwrap();
    assert!(
        matches!(
            err,
            RecordingError::MissingTopic {
                topic: "/sim/truth",
                ..
            }
        ),
        "{err}"
    );
    // The samples are there; their locations are unknown.
    assert!(got.value.len() > 50);
    assert_eq!(
        got.value.reports[0].contact_without_location,
        got.value.reports[0].contact_samples
    );
}

#[test]
fn truncated_recording_gives_the_samples_before_the_cut() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("full.mcap");
    write(&path, &SynthRig::new(cfg(5.0)).collect::<Vec<_>>());
    let full = build_dataset(&[&path], DatasetOptions::default(), Box::new(TruthLocation))
        .unwrap()
        .into_result()
        .unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let got = build_dataset(&[&cut], DatasetOptions::default(), Box::new(TruthLocation)).unwrap();
    assert!(
        matches!(got.damage, Some(RecordingError::Damaged { .. })),
        "{:?}",
        got.damage
    );
    let part = got.value;
    assert!(
        part.len() > 20 && part.len() < full.len(),
        "{} of {}",
        part.len(),
        full.len()
    );
    // Same samples as the full file, except possibly the very last one.
    for i in 0..part.len() - 1 {
        assert_eq!(part.time_ns[i], full.time_ns[i]);
        assert_eq!(part.strain_row(i), full.strain_row(i));
        assert_eq!(part.force_n[i], full.force_n[i]);
    }
}

#[test]
fn bad_options_are_rejected() {
    for rate in [0.0, -1.0, f64::NAN] {
        let opts = DatasetOptions {
            rate_hz: rate,
            ..Default::default()
        };
        assert!(matches!(
            DatasetBuilder::new(opts, Box::new(TruthLocation)),
            Err(RecordingError::InvalidOption {
                option: "rate_hz",
                ..
            })
        ));
    }
}

/// Counts the calls, to show the source is asked once per used message, not per message.
struct Counting(TruthLocation, std::rc::Rc<std::cell::Cell<u64>>);

impl LocationSource for Counting {
    fn topic(&self) -> Topic {
        self.0.topic()
    }
    fn describe(&self) -> &'static str {
        self.0.describe()
    }
    fn location_mm(&mut self, t: u64, data: &[u8]) -> Result<f64, CdrError> {
        self.1.set(self.1.get() + 1);
        self.0.location_mm(t, data)
    }
}

#[test]
fn location_source_is_asked_per_tick_and_tolerates_file_order() {
    let dir = tempfile::tempdir().unwrap();
    let msgs: Vec<AnyMessage> = SynthRig::new(cfg(8.0)).collect();
    let in_order = dir.path().join("in_order.mcap");
    write(&in_order, &msgs);
    // The same messages with every truth message written 30 ms of stream later in the file
    // (as a slow device task would), timestamps unchanged.
    let mut late: Vec<(u64, AnyMessage)> = msgs
        .iter()
        .map(|m| {
            let delay = if matches!(m, AnyMessage::ContactTruth(_)) {
                30_000_000
            } else {
                0
            };
            (stamp(m) + delay, m.clone())
        })
        .collect();
    late.sort_by_key(|(t, _)| *t);
    let late_path = dir.path().join("late.mcap");
    write(
        &late_path,
        &late.into_iter().map(|(_, m)| m).collect::<Vec<_>>(),
    );

    let calls = std::rc::Rc::new(std::cell::Cell::new(0));
    let a = build_dataset(
        &[&in_order],
        DatasetOptions::default(),
        Box::new(Counting(TruthLocation, calls.clone())),
    )
    .unwrap()
    .into_result()
    .unwrap();
    let truth_messages = msgs
        .iter()
        .filter(|m| matches!(m, AnyMessage::ContactTruth(_)))
        .count() as u64;
    assert!(
        calls.get() <= a.reports[0].ticks,
        "{} calls for {} ticks",
        calls.get(),
        a.reports[0].ticks
    );
    assert!(calls.get() * 4 < truth_messages);
    let b = build_dataset(
        &[&late_path],
        DatasetOptions::default(),
        Box::new(TruthLocation),
    )
    .unwrap()
    .into_result()
    .unwrap();
    assert_eq!(a.len(), b.len());
    assert_eq!(a.contact, b.contact);
    assert!(
        a.location_mm
            .iter()
            .zip(&b.location_mm)
            .all(|(x, y)| x.to_bits() == y.to_bits())
    );
    assert!(a.contact.iter().any(|c| *c));
}

#[test]
fn one_odisi_channel_is_sampled() {
    let dir = tempfile::tempdir().unwrap();
    let mut msgs = Vec::new();
    for m in SynthRig::new(cfg(3.0)) {
        if let AnyMessage::Strain(s) = &m {
            let mut other = s.clone();
            other.channel = 2;
            other.host_time_ns += 1_000;
            other.strain.iter_mut().for_each(|v| *v = -12_345.0);
            msgs.push(m);
            msgs.push(AnyMessage::Strain(other));
        } else {
            msgs.push(m);
        }
    }
    let path = dir.path().join("two.mcap");
    write(&path, &msgs);
    let first = build_dataset(&[&path], DatasetOptions::default(), Box::new(TruthLocation))
        .unwrap()
        .into_result()
        .unwrap();
    assert!(first.strain.iter().all(|v| *v != -12_345.0));
    assert_eq!(
        first.reports[0].other_channel_frames,
        first.reports[0].strain_frames
    );
    let opts = DatasetOptions {
        strain_channel: Some(2),
        ..Default::default()
    };
    let second = build_dataset(&[&path], opts, Box::new(TruthLocation))
        .unwrap()
        .into_result()
        .unwrap();
    assert!(second.strain.iter().all(|v| *v == -12_345.0));
    assert_eq!(second.len(), first.len());
}

#[test]
fn test_id_follows_the_latest_protocol_event() {
    let dir = tempfile::tempdir().unwrap();
    let c = cfg(6.0);
    let t0 = c.start_ns;
    let mut msgs: Vec<AnyMessage> = SynthRig::new(c).collect();
    let event = |dt_ms: u64, kind: EventKind, id: &str, rep: u8| {
        AnyMessage::ProtocolEvent(ProtocolEvent {
            host_time_ns: t0 + dt_ms * 1_000_000,
            kind,
            event: "phase".into(),
            test_id: id.into(),
            repetition: rep,
            phase: "returning".into(),
            reason: String::new(),
        })
    };
    msgs.push(event(1000, EventKind::Phase, "cv1", 1));
    msgs.push(event(2000, EventKind::TestEnd, "cv1", 1));
    msgs.sort_by_key(stamp);
    let path = dir.path().join("events.mcap");
    write(&path, &msgs);
    // By default the samples between the TEST_END and the next test are left out.
    let tests_only = build_dataset(&[&path], DatasetOptions::default(), Box::new(TruthLocation))
        .unwrap()
        .into_result()
        .unwrap();
    assert!(tests_only.test_id.iter().all(|t| !t.is_empty()));
    let outside = tests_only.reports[0].dropped_outside_test as usize;
    assert!((38..=41).contains(&outside), "{outside}");
    let opts = DatasetOptions {
        keep_outside_tests: true,
        ..Default::default()
    };
    let ds = build_dataset(&[&path], opts, Box::new(TruthLocation))
        .unwrap()
        .into_result()
        .unwrap();
    assert_eq!(ds.len(), tests_only.len() + outside);
    let mut seen = [0usize; 3];
    for i in 0..ds.len() {
        let dt = ds.time_ns[i] - t0;
        let expected = if dt < 2_000_000_000 {
            ("cv1", 1)
        } else if dt < 4_000_000_000 {
            ("", 0)
        } else {
            ("cv2", 1)
        };
        assert_eq!(
            (ds.test_id[i].as_str(), ds.repetition[i]),
            expected,
            "t = {dt} ns"
        );
        seen[usize::from(dt >= 2_000_000_000) + usize::from(dt >= 4_000_000_000)] += 1;
    }
    assert!(seen.iter().all(|n| *n > 10), "{seen:?}");
}

#[test]
fn gauge_pitch_must_agree_across_recordings() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.mcap");
    let b = dir.path().join("b.mcap");
    write(&a, &SynthRig::new(cfg(2.0)).collect::<Vec<_>>());
    let mut msgs: Vec<AnyMessage> = SynthRig::new(cfg(2.0)).collect();
    for m in &mut msgs {
        if let AnyMessage::Strain(s) = m {
            s.gauge_pitch_mm = 1.3;
        }
    }
    write(&b, &msgs);
    let got = build_dataset(
        &[&a, &b],
        DatasetOptions::default(),
        Box::new(TruthLocation),
    )
    .unwrap();
    let err = got.damage.expect("pitch mismatch");
    assert!(
        matches!(&err, RecordingError::GaugePitchMismatch { path, expected_mm, found_mm, .. }
            if path == &b && *expected_mm == 0.65 && *found_mm == 1.3),
        "{err}"
    );
    let ds = got.value;
    assert_eq!(ds.gauge_pitch_mm, Some(0.65));
    assert_eq!(ds.window_start_mm, Some(0.0));
    assert_eq!(ds.len() as u64, ds.reports[0].samples);
}
