//! The committed recording `tests/fixtures/recordings/cv3.mcap` (made by `clf-rig record` on the
//! virtual rig; see the README beside it) read by the dataset builder and by the command line.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::Command;

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/recordings/cv3.mcap")
}

#[test]
fn the_dataset_builder_reads_the_recorded_fixture() {
    let partial = recording::build_dataset(
        &[fixture()],
        recording::DatasetOptions::default(),
        Box::new(recording::TruthLocation),
    )
    .unwrap();
    assert!(partial.damage.is_none(), "{:?}", partial.damage);
    let ds = partial.value;
    ds.check().unwrap();
    // About 15 s of recording at 20 Hz.
    assert!(ds.len() > 150, "{} samples", ds.len());
    assert_eq!(ds.gauge_count, 263);
    assert!(ds.test_id.iter().all(|t| t.is_empty() || t == "cv3"));
    let mut reps: Vec<u8> = ds.repetition.clone();
    reps.sort_unstable();
    reps.dedup();
    assert!(
        reps.contains(&1) && reps.contains(&2) && reps.contains(&3),
        "{reps:?}"
    );
    // Contact samples (force >= 0.01 N) carry the truth's location on the manipulator, except
    // where the gauge (noise, filter lag) and the truth disagree near onset and release; the
    // rest are NaN.
    let mut contacts = 0;
    let mut located = 0;
    for i in 0..ds.len() {
        if ds.contact[i] {
            contacts += 1;
            assert!(ds.force_n[i] >= 0.01);
            let s = ds.location_mm[i];
            if s.is_finite() {
                located += 1;
                assert!((0.0..=170.0).contains(&s), "location {s} mm");
            }
        } else {
            assert!(ds.location_mm[i].is_nan());
        }
    }
    assert!(contacts > 10, "{contacts} contact samples");
    assert!(
        located * 10 >= contacts * 8,
        "{located} of {contacts} contact samples located"
    );
    assert_eq!(
        ds.reports[0].contact_without_location,
        (contacts - located) as u64
    );
    let peak = ds.force_n.iter().copied().fold(f64::MIN, f64::max);
    assert!((0.10..=0.12).contains(&peak), "peak {peak} N");
    // Bending toward the fiber: strain grows tensile with the pull.
    let i = (0..ds.len())
        .max_by(|a, b| ds.motor_mm[*a].total_cmp(&ds.motor_mm[*b]))
        .unwrap();
    let row = ds.strain_row(i).unwrap();
    let mean = row.iter().filter(|v| v.is_finite()).sum::<f32>() / row.len() as f32;
    assert!(mean > 10.0, "mean strain {mean} µε at the deepest pull");
}

fn clf_rig(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_clf-rig"))
        .args(args)
        .env_remove("RUST_LOG")
        .output()
        .unwrap()
}

#[test]
fn dataset_command_writes_csv_and_parquet() {
    let dir = tempfile::tempdir().unwrap();
    let fx = fixture();
    let csv = dir.path().join("d.csv");
    let out = clf_rig(&[
        "dataset",
        fx.to_str().unwrap(),
        "--out",
        csv.to_str().unwrap(),
        "--rate",
        "10",
    ]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let n = summary["samples"].as_u64().unwrap();
    assert!(n > 75, "{summary}");
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(
        text.lines().count() as u64,
        n + 1,
        "header plus one line per sample"
    );

    let pq = dir.path().join("d.parquet");
    let out = clf_rig(&[
        "dataset",
        fx.to_str().unwrap(),
        "--out",
        pq.to_str().unwrap(),
    ]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(std::fs::metadata(&pq).unwrap().len() > 1000);

    let out = clf_rig(&["dataset", fx.to_str().unwrap(), "--out", "d.txt"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains(".csv or .parquet"));
}

#[test]
fn recover_rewrites_a_truncated_copy_of_the_fixture() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(fixture()).unwrap();
    // Cut the file in the middle of its chunks (a crash): no summary, no footer.
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let fixed = dir.path().join("fixed.mcap");
    let out = clf_rig(&[
        "recover",
        cut.to_str().unwrap(),
        "--out",
        fixed.to_str().unwrap(),
    ]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["input_was_complete"], false);
    assert!(summary["messages"].as_u64().unwrap() > 1000, "{summary}");
    let mut r = recording::RecordingReader::open(&fixed).unwrap();
    let end = r.for_each_message(|_| Ok(())).unwrap();
    assert!(end.complete);
    assert_eq!(Some(end.messages), summary["messages"].as_u64());

    let out = clf_rig(&["recover", "/nonexistent.mcap"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent.mcap"));
}
