#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Write synthetic streams, read them back, compare everything.

use recording::synth::{SynthConfig, SynthRig, write_any};
use recording::*;

fn write_synth(
    path: &std::path::Path,
    cfg: SynthConfig,
    options: WriterOptions,
) -> Vec<AnyMessage> {
    let info = RecordingInfo {
        virtual_rig: true,
        test_id: "cv3".into(),
        software_version: "0.1.0".into(),
        rig_config_json: "{\"gauges\":263}".into(),
        sim_params_json: "{\"noise_ue\":3.0}".into(),
        sim_seed: Some(cfg.seed),
        extra: Default::default(),
    };
    let mut w = RecordingWriter::create(path, &info, options).unwrap();
    let msgs: Vec<AnyMessage> = SynthRig::new(cfg).collect();
    for m in &msgs {
        write_any(&mut w, m).unwrap();
    }
    let summary = w.finish().unwrap();
    assert_eq!(summary.messages, msgs.len() as u64);
    msgs
}

/// NaN-aware equality through the Debug form (NaN != NaN otherwise).
fn same(a: &AnyMessage, b: &AnyMessage) -> bool {
    format!("{a:?}") == format!("{b:?}")
}

#[test]
fn everything_written_is_read_back_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.mcap");
    let cfg = SynthConfig {
        duration_s: 3.0,
        ..Default::default()
    };
    let written = write_synth(&path, cfg, WriterOptions::default());
    let mut reader = RecordingReader::open(&path).unwrap();
    let read = reader.read_messages(&ReadFilter::default());
    assert!(read.damage.is_none(), "{:?}", read.damage);
    assert_eq!(read.value.len(), written.len());
    for (a, b) in written.iter().zip(&read.value) {
        assert!(same(a, &b.message), "{a:?} != {b:?}");
    }
    let info = reader.info().unwrap();
    assert!(info.virtual_rig);
    assert_eq!(info.test_id, "cv3");
    assert_eq!(info.sim_seed, Some(1));
    // Every channel has its schema, ros2msg, cdr.
    let channels: Vec<_> = reader.channels().cloned().collect();
    assert_eq!(channels.len(), 8);
    for c in &channels {
        assert_eq!(c.checked_topic(&path).unwrap(), c.topic);
        assert!(c.metadata.contains_key("offered_qos_profiles"));
    }
}

#[test]
fn filter_by_topic_and_time() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.mcap");
    let cfg = SynthConfig {
        duration_s: 2.0,
        ..Default::default()
    };
    let start = cfg.start_ns;
    write_synth(&path, cfg, WriterOptions::default());
    let filter = ReadFilter {
        topics: Some(vec![Topic::Force]),
        start_ns: Some(start + 500_000_000),
        end_ns: Some(start + 1_000_000_000),
        sort_by_time: true,
    };
    let got = RecordingReader::open(&path).unwrap().read_messages(&filter);
    // 50 Hz over half a second.
    assert_eq!(got.value.len(), 25);
    assert!(
        got.value
            .iter()
            .all(|m| matches!(m.message, AnyMessage::Force(_)))
    );
    let forces = read_topic::<Force>(&path, true)
        .unwrap()
        .into_result()
        .unwrap();
    assert_eq!(forces.len(), 100);
    assert!(
        forces
            .windows(2)
            .all(|w| w[0].host_time_ns < w[1].host_time_ns)
    );
}

#[test]
fn chunks_close_once_a_second_of_log_time() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.mcap");
    let cfg = SynthConfig {
        duration_s: 5.0,
        ..Default::default()
    };
    write_synth(&path, cfg, WriterOptions::default());
    let mut reader = RecordingReader::open(&path).unwrap();
    let end = reader.for_each_message(|_| Ok(())).unwrap();
    assert!(end.complete);
    let stats = end.statistics.unwrap();
    // 5 s at <= 1 s per chunk: at least 5 chunks (size limit 4 MiB is not what closes them).
    assert!(stats.chunk_count >= 5, "{} chunks", stats.chunk_count);
    assert!(stats.chunk_count <= 7, "{} chunks", stats.chunk_count);
}

#[test]
fn odisi_metadata_is_written_when_it_changes_and_idle_chunks_close_on_poll() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.mcap");
    let mut w = RecordingWriter::create(&path, &RecordingInfo::default(), WriterOptions::default())
        .unwrap();
    let t0 = 1_796_000_000_000_000_000u64;
    assert!(w.write_odisi_metadata_if_changed(t0, "{\"a\":1}").unwrap());
    assert!(
        !w.write_odisi_metadata_if_changed(t0 + 1, "{\"a\":1}")
            .unwrap()
    );
    assert!(
        w.write_odisi_metadata_if_changed(t0 + 2, "{\"a\":2}")
            .unwrap()
    );
    assert_eq!(w.chunks_closed(), 0);
    // Nothing more arrives: the timer's poll closes the chunk after the interval.
    w.poll(t0 + 500_000_000).unwrap();
    assert_eq!(w.chunks_closed(), 0);
    w.poll(t0 + 1_000_000_000).unwrap();
    assert_eq!(w.chunks_closed(), 1);
    // Closed and flushed: a reader sees both messages before finish().
    let mut n = 0;
    let _ = RecordingReader::open(&path).unwrap().for_each_message(|_| {
        n += 1;
        Ok(())
    });
    assert_eq!(n, 2);
    w.finish().unwrap();
    let got = read_topic::<OdisiMetadata>(&path, false)
        .unwrap()
        .into_result()
        .unwrap();
    assert_eq!(got.len(), 2);
    assert_eq!(got[1].json, "{\"a\":2}");
    assert_eq!(got[1].host_time_ns, t0 + 2);
}
