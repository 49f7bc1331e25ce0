//! `clf-rig replay` on recordings made here with the recording crate's writer from the clf-infer
//! test bundle's golden inputs, `clf-rig infer` against odisi's simulated interrogator, and the
//! bad inputs of both (each a clear message and a non-zero exit code).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use clf_infer::{Cascade, CascadeConfig, MotorInput, ReplayAccumulator, Truth};
use recording::{
    ActuatorState, ContactTruth, Force, RecordingInfo, RecordingWriter, StrainFrame, WriterOptions,
};
use serde_json::Value;

fn bundle_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../clf-infer/tests/fixtures/bundle")
}

fn clf_rig(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_clf-rig"))
        .args(args)
        .env_remove("RUST_LOG")
        .output()
        .expect("run clf-rig")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// One golden case of the fixture bundle: strain (null = NaN), motor mm, and the label the
/// recording gets (the `contact-*` cases are pressed at 0.05 N, the `free-*` ones are free).
struct Case {
    strain: Vec<f32>,
    motor_mm: f64,
    contact: bool,
    location_mm: f64,
}

fn golden_cases() -> Vec<Case> {
    let text = std::fs::read_to_string(bundle_dir().join("golden.json")).unwrap();
    let g: Value = serde_json::from_str(&text).unwrap();
    g["cases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| Case {
            strain: c["strain"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().map_or(f32::NAN, |x| x as f32))
                .collect(),
            motor_mm: c["motor_mm"].as_f64().unwrap(),
            contact: c["name"].as_str().unwrap().starts_with("contact"),
            location_mm: c["expected"]["location_mm"].as_f64().unwrap() + 3.0,
        })
        .collect()
}

const T0: u64 = 1_800_000_000_000_000_000;
const PERIOD: u64 = 10_000_000; // 100 Hz

struct Spec {
    frames: usize,
    gauges: Option<usize>,
    strain: bool,
    truth: bool,
    /// Recorded gauge pitch (NaN: the interrogator's metadata gave none).
    pitch_mm: f32,
}

impl Default for Spec {
    fn default() -> Self {
        Self {
            frames: 200,
            gauges: None,
            strain: true,
            truth: true,
            pitch_mm: 0.65,
        }
    }
}

/// A recording cycling through the golden cases: per frame an actuator state, a gauge force and
/// a truth sample 1 ms before the strain frame.
fn make_recording(path: &Path, spec: &Spec) -> Vec<(Vec<f32>, f64, Truth)> {
    let cases = golden_cases();
    let info = RecordingInfo {
        virtual_rig: true,
        test_id: "cv4".into(),
        software_version: "test".into(),
        ..RecordingInfo::default()
    };
    let mut w = RecordingWriter::create(path, &info, WriterOptions::default()).unwrap();
    let mut frames = Vec::new();
    for k in 0..spec.frames {
        let c = &cases[k % cases.len()];
        let t = T0 + k as u64 * PERIOD;
        let force_n = if c.contact { 0.05 } else { 0.001 };
        w.write(&ActuatorState {
            host_time_ns: t - 1_000_000,
            position_mm: c.motor_mm,
            ticks: (c.motor_mm * 1024.0) as i32,
            ..ActuatorState::default()
        })
        .unwrap();
        w.write(&Force {
            host_time_ns: t - 1_000_000,
            force_n,
            unit: "N".into(),
            raw: format!("{force_n:.3}N"),
        })
        .unwrap();
        if spec.truth {
            w.write(&ContactTruth {
                host_time_ns: t - 1_000_000,
                contact: c.contact,
                location_mm: if c.contact { c.location_mm } else { f64::NAN },
                force_n: if c.contact { 0.05 } else { 0.0 },
            })
            .unwrap();
        }
        let mut strain = c.strain.clone();
        if let Some(n) = spec.gauges {
            strain.resize(n, 0.0);
        }
        if spec.strain {
            w.write_strain(&StrainFrame {
                host_time_ns: t,
                sequence: k as u32,
                channel: 1,
                gauge_pitch_mm: spec.pitch_mm,
                strain: strain.clone(),
                ..StrainFrame::default()
            })
            .unwrap();
        }
        frames.push((
            strain,
            c.motor_mm,
            Truth {
                contact: c.contact,
                force_n,
                location_mm: if c.contact && spec.truth {
                    c.location_mm
                } else {
                    f64::NAN
                },
            },
        ));
    }
    w.finish().unwrap();
    frames
}

/// A recording whose pitch is unknown (NaN, the rule of `clf_rig::messages`) replays with a
/// warning that names it; a wrong known pitch is refused.
#[test]
fn replay_names_an_unknown_pitch_and_refuses_a_wrong_one() {
    let dir = tempfile::tempdir().unwrap();
    let m = bundle_dir();
    let m = m.to_str().unwrap();
    for (pitch, code, said) in [
        (f32::NAN, 0, "gauge_pitch_mm unknown"),
        (0.0, 0, "gauge_pitch_mm unknown"),
        (1.3, 2, "pitch"),
    ] {
        let rec = dir.path().join(format!("pitch-{pitch}.mcap"));
        make_recording(
            &rec,
            &Spec {
                frames: 20,
                pitch_mm: pitch,
                ..Spec::default()
            },
        );
        let out = clf_rig(&["replay", rec.to_str().unwrap(), "--model", m, "--json"]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(code), "{pitch}: {err}");
        assert!(err.contains(said), "{pitch}: {err}");
    }
    let rec = dir.path().join("known.mcap");
    make_recording(
        &rec,
        &Spec {
            frames: 20,
            ..Spec::default()
        },
    );
    let out = clf_rig(&["replay", rec.to_str().unwrap(), "--model", m, "--json"]);
    assert_eq!(out.status.code(), Some(0));
    assert!(
        !stderr(&out).contains("gauge_pitch_mm unknown"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn replay_json_equals_the_cascade_run_directly() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("golden.mcap");
    let frames = make_recording(&rec, &Spec::default());

    // The same frames through clf-infer directly.
    let mut cascade = Cascade::load(bundle_dir(), CascadeConfig::default()).unwrap();
    let mut acc = ReplayAccumulator::new();
    for (strain, mm, truth) in &frames {
        let motor = MotorInput::LastKnown {
            position_mm: *mm,
            age_ns: 1_000_000,
        };
        match cascade.estimate_with(strain, motor, truth.contact) {
            Ok(e) => acc.push(truth, &e),
            Err(_) => acc.push_refused(truth),
        }
    }
    let want = acc.finish();

    let out = clf_rig(&[
        "replay",
        rec.to_str().unwrap(),
        "--model",
        bundle_dir().to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.lines().count(), 1, "one JSON object: {text}");
    let got: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(got["frames"], 200);
    assert_eq!(got["strain_frames"], 200);
    assert_eq!(got["unlabelled"], 0);
    assert_eq!(got["labels"], "gauge");
    assert_eq!(got["contact_frames"], want.contact_frames);
    assert_eq!(got["contact_frames"], 120);
    assert_eq!(got["refused"], want.refused);
    for k in ["tp", "fp", "tn", "fn"] {
        assert_eq!(
            got["confusion"][k],
            serde_json::to_value(want.confusion).unwrap()[k],
            "{k}"
        );
    }
    let close = |key: &str, w: Option<f64>| {
        let g = got[key].as_f64();
        match (g, w) {
            (Some(g), Some(w)) => assert!(
                (g - w).abs() <= 1e-9 * w.abs().max(1.0),
                "{key}: {g} vs {w}"
            ),
            (g, w) => assert_eq!(g, w, "{key}"),
        }
    };
    close("roc_auc", want.roc_auc);
    close("precision", want.precision);
    close("recall", want.recall);
    close("force_mae_n", want.force_mae_n);
    close("loc_mae_mm", want.loc_mae_mm);
    close("refined_loc_mae_mm", want.refined_loc_mae_mm);
    assert!(want.loc_mae_mm.is_some() && want.force_mae_n.is_some());
    assert!(got["frames_per_s"].as_f64().unwrap() > 0.0);
    assert_eq!(got["latency"]["count"], 200);
    assert!(
        got["latency"]["p99_us"].as_f64().unwrap() >= got["latency"]["p50_us"].as_f64().unwrap()
    );

    // The table says the same in words.
    let out = clf_rig(&[
        "replay",
        rec.to_str().unwrap(),
        "--model",
        bundle_dir().to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let table = String::from_utf8(out.stdout).unwrap();
    for row in [
        "ROC-AUC",
        "precision",
        "recall",
        "force MAE",
        "localisation MAE",
        "frames/s",
        "latency",
    ] {
        assert!(table.contains(row), "{row} missing:\n{table}");
    }
    assert!(
        table.contains(&format!("{:.4}", want.recall.unwrap())),
        "{table}"
    );
}

#[test]
fn replay_with_truth_labels_and_without_truth() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("a.mcap");
    make_recording(&rec, &Spec::default());
    let out = clf_rig(&[
        "replay",
        rec.to_str().unwrap(),
        "--model",
        bundle_dir().to_str().unwrap(),
        "--json",
        "--labels",
        "truth",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let got: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(got["labels"], "truth");
    assert_eq!(got["contact_frames"], 120);

    // No /sim/truth: gauge labels still work, the location MAE is null; truth labels refuse.
    let rec = dir.path().join("hw.mcap");
    make_recording(
        &rec,
        &Spec {
            truth: false,
            ..Spec::default()
        },
    );
    let out = clf_rig(&[
        "replay",
        rec.to_str().unwrap(),
        "--model",
        bundle_dir().to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let got: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(got["loc_mae_mm"].is_null());
    assert!(got["force_mae_n"].is_f64());
    assert!(stderr(&out).contains("no /sim/truth"), "{}", stderr(&out));
    let out = clf_rig(&[
        "replay",
        rec.to_str().unwrap(),
        "--model",
        bundle_dir().to_str().unwrap(),
        "--labels",
        "truth",
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("no /sim/truth"), "{}", stderr(&out));
}

/// Copy the fixture bundle and let `edit` change bundle.json (as a JSON value).
fn edited_bundle(dir: &Path, edit: impl FnOnce(&mut Value, &Path)) -> PathBuf {
    let out = dir.join("bundle");
    std::fs::create_dir_all(&out).unwrap();
    for f in [
        "bundle.json",
        "gb.json",
        "cnn_film.onnx",
        "golden.json",
        "README.md",
    ] {
        std::fs::copy(bundle_dir().join(f), out.join(f)).unwrap();
    }
    let mut v: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("bundle.json")).unwrap()).unwrap();
    edit(&mut v, &out);
    std::fs::write(
        out.join("bundle.json"),
        serde_json::to_string_pretty(&v).unwrap(),
    )
    .unwrap();
    // Re-seal SHA256SUMS over the edited files, as an editor who knows the format would.
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n != "SHA256SUMS")
        .collect();
    names.sort();
    let sums: String = names
        .iter()
        .map(|n| {
            format!(
                "{}  {n}\n",
                sha256_hex(&std::fs::read(out.join(n)).unwrap())
            )
        })
        .collect();
    std::fs::write(out.join("SHA256SUMS"), sums).unwrap();
    out
}

fn sha256_hex(bytes: &[u8]) -> String {
    clf_infer::bundle::sha256_hex(bytes)
}

#[test]
fn replay_refuses_bad_bundles_and_recordings() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("a.mcap");
    make_recording(
        &rec,
        &Spec {
            frames: 20,
            ..Spec::default()
        },
    );
    let rec = rec.to_str().unwrap();

    // A bundle made for another configuration: 263 gauges after 10 leading ones.
    let other = tempfile::tempdir().unwrap();
    let b = edited_bundle(other.path(), |v, _| {
        v["preprocessing"]["first_gauge"] = 10.into();
    });
    let out = clf_rig(&["replay", rec, "--model", b.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let e = stderr(&out);
    assert!(
        e.contains("stream has 263 gauges") && e.contains("273"),
        "{e}"
    );
    assert!(out.stdout.is_empty());

    // Another gauge pitch.
    let other = tempfile::tempdir().unwrap();
    let b = edited_bundle(other.path(), |v, _| {
        v["preprocessing"]["gauge_pitch_mm"] = 1.3.into();
    });
    let out = clf_rig(&["replay", rec, "--model", b.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("pitch"), "{}", stderr(&out));

    // A corrupt ONNX file whose hash bundle.json matches (so the ONNX parser sees it).
    let other = tempfile::tempdir().unwrap();
    let b = edited_bundle(other.path(), |v, dir| {
        let junk = b"\x08\x07\x12\x04not an onnx model at all".repeat(20);
        std::fs::write(dir.join("cnn_film.onnx"), &junk).unwrap();
        let _ = v;
    });
    let out = clf_rig(&["replay", rec, "--model", b.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    let e = stderr(&out);
    assert!(
        e.contains("refused") && e.to_lowercase().contains("onnx"),
        "{e}"
    );

    // The same corruption without the hash updated: the hash check names the file.
    let other = tempfile::tempdir().unwrap();
    let b = edited_bundle(other.path(), |_, _| {});
    std::fs::write(b.join("cnn_film.onnx"), b"garbage").unwrap();
    let out = clf_rig(&["replay", rec, "--model", b.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("cnn_film.onnx: SHA-256"),
        "{}",
        stderr(&out)
    );

    // Edited statistics under a re-sealed SHA256SUMS: the golden cases run at load refuse the
    // bundle in replay and in infer, naming the first failing case.
    let other = tempfile::tempdir().unwrap();
    let b = edited_bundle(other.path(), |v, _| {
        for m in v["preprocessing"]["strain_mean"].as_array_mut().unwrap() {
            *m = (m.as_f64().unwrap() + 500.0).into();
        }
    });
    let first: Value =
        serde_json::from_str(&std::fs::read_to_string(b.join("golden.json")).unwrap()).unwrap();
    let first = format!(
        "golden case `{}` fails",
        first["cases"][0]["name"].as_str().unwrap()
    );
    for args in [
        vec!["replay", rec, "--model", b.to_str().unwrap()],
        vec![
            "infer",
            "--model",
            b.to_str().unwrap(),
            "--odisi",
            "127.0.0.1:1",
        ],
    ] {
        let out = clf_rig(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(&first), "{args:?}: {}", stderr(&out));
        assert_eq!(stderr(&out).matches("golden case").count(), 1, "said once");
    }

    // A missing model folder.
    let out = clf_rig(&["replay", rec, "--model", "/nonexistent/model"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        stderr(&out).contains("/nonexistent/model: no such folder"),
        "{}",
        stderr(&out)
    );

    // A recording without strain.
    let nostrain = dir.path().join("nostrain.mcap");
    make_recording(
        &nostrain,
        &Spec {
            frames: 5,
            strain: false,
            ..Spec::default()
        },
    );
    let out = clf_rig(&[
        "replay",
        nostrain.to_str().unwrap(),
        "--model",
        bundle_dir().to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("no /odisi/strain frames"),
        "{}",
        stderr(&out)
    );

    // Too few gauges in the recording.
    let short = dir.path().join("short.mcap");
    make_recording(
        &short,
        &Spec {
            frames: 5,
            gauges: Some(200),
            ..Spec::default()
        },
    );
    let out = clf_rig(&[
        "replay",
        short.to_str().unwrap(),
        "--model",
        bundle_dir().to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("stream has 200 gauges"),
        "{}",
        stderr(&out)
    );

    // Not a recording at all, and a missing file.
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"hello").unwrap();
    let out = clf_rig(&[
        "replay",
        junk.to_str().unwrap(),
        "--model",
        bundle_dir().to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("junk.mcap"), "{}", stderr(&out));
    let out = clf_rig(&[
        "replay",
        "/nonexistent/r.mcap",
        "--model",
        bundle_dir().to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("/nonexistent/r.mcap"),
        "{}",
        stderr(&out)
    );

    // Usage errors.
    let out = clf_rig(&["replay", rec]);
    assert_eq!(out.status.code(), Some(2));
    let out = clf_rig(&[
        "replay",
        rec,
        "--model",
        bundle_dir().to_str().unwrap(),
        "--labels",
        "x",
    ]);
    assert_eq!(out.status.code(), Some(2));
}

// ---- infer against the simulated interrogator ----

async fn sim(layout: odisi::SensorLayout, rate_hz: f64) -> odisi::SimServer {
    let config = odisi::SimConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        rate_hz,
        metadata_period: Duration::from_millis(200),
        ..odisi::SimConfig::default()
    };
    let source = odisi::ProfileSource::new(
        layout,
        odisi::Profile::Sine {
            amplitude: 150.0,
            frequency_hz: 0.5,
            wavelength_mm: 60.0,
            offset: 300.0,
        },
    );
    odisi::SimServer::spawn(config, source).await.unwrap()
}

async fn clf_rig_async(args: Vec<String>) -> Output {
    tokio::task::spawn_blocking(move || {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        clf_rig(&a)
    })
    .await
    .unwrap()
}

fn infer_args(addr: &str, extra: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = [
        "infer",
        "--model",
        bundle_dir().to_str().unwrap(),
        "--odisi",
        addr,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    v.extend(extra.iter().map(|s| s.to_string()));
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn infer_streams_json_lines_and_records_them() {
    let server = sim(odisi::SensorLayout::robot(), 100.0).await;
    let addr = server.local_addr().to_string();
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("live.mcap");
    let out = clf_rig_async(infer_args(
        &addr,
        &[
            "--duration",
            "1.5",
            "--motor-mm",
            "3.0",
            "--mcap",
            mcap.to_str().unwrap(),
        ],
    ))
    .await;
    server.abort();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert!(
        lines.len() >= 10,
        "{} lines at 100 Hz for 1.5 s\n{err}",
        lines.len()
    );
    let mut last_seq = None;
    for l in &lines {
        let p = l["contact_probability"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&p));
        let contact = l["contact"].as_bool().unwrap();
        assert!(l["time_ns"].as_u64().unwrap() > 1_600_000_000_000_000_000);
        assert!(l["latency_us"].as_f64().unwrap() > 0.0);
        assert_eq!(l["motor"], "assumed");
        assert_eq!(l["nan_gauges"], 0);
        assert_eq!(l["regressor_skipped"], false);
        for k in ["location_mm", "refined_location_mm", "force_n"] {
            // Regressor output exactly on contact (the motor position is stated).
            assert_eq!(l[k].is_f64(), contact, "{k} in {l}");
        }
        let seq = l["sequence"].as_u64().unwrap();
        if let Some(prev) = last_seq {
            assert!(seq > prev, "sequence {seq} after {prev}");
        }
        last_seq = Some(seq);
    }
    for s in [
        "frames seen",
        "estimates",
        "dropped",
        "p50",
        "p99",
        "--duration",
    ] {
        assert!(err.contains(s), "{s} missing from the summary:\n{err}");
    }

    // The MCAP holds each estimate and the strain frame it used.
    let strain: Vec<StrainFrame> = recording::read_topic(&mcap, true)
        .unwrap()
        .into_result()
        .unwrap();
    let est: Vec<recording::ContactEstimate> = recording::read_topic(&mcap, true)
        .unwrap()
        .into_result()
        .unwrap();
    assert_eq!(strain.len(), lines.len());
    assert_eq!(est.len(), lines.len());
    for ((f, e), l) in strain.iter().zip(&est).zip(&lines) {
        assert_eq!(f.strain.len(), 263);
        assert!((f.gauge_pitch_mm - 0.65).abs() < 1e-6);
        assert_eq!(u64::from(f.sequence), l["sequence"].as_u64().unwrap());
        assert_eq!(e.frame_host_time_ns, f.host_time_ns);
        assert_eq!(e.contact, l["contact"].as_bool().unwrap());
        assert_eq!(e.force_distribution.len(), if e.contact { 64 } else { 0 });
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn infer_without_a_motor_flags_every_estimate_and_caps_the_rate() {
    let server = sim(odisi::SensorLayout::robot(), 200.0).await;
    let addr = server.local_addr().to_string();
    let out = clf_rig_async(infer_args(&addr, &["--duration", "1.5", "--rate", "10"])).await;
    server.abort();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");
    let lines: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // At most one estimate per 100 ms of frame time over 1.5 s.
    assert!(
        !lines.is_empty() && lines.len() <= 16,
        "{} lines\n{err}",
        lines.len()
    );
    for w in lines.windows(2) {
        let dt = w[1]["time_ns"].as_u64().unwrap() - w[0]["time_ns"].as_u64().unwrap();
        assert!(dt >= 100_000_000, "{dt} ns between estimates");
    }
    for l in &lines {
        assert_eq!(l["motor"], "missing");
        assert!(l["force_n"].is_null() && l["location_mm"].is_null());
        assert_eq!(l["regressor_skipped"], l["contact"]);
    }
    assert!(!err.contains("skipped by --rate 0,"), "{err}");
    assert!(err.contains("classifier only"), "{err}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn infer_refuses_a_stream_the_bundle_does_not_fit() {
    let server = sim(odisi::SensorLayout::uniform(1, 200, 0.65), 100.0).await;
    let addr = server.local_addr().to_string();
    let out = clf_rig_async(infer_args(&addr, &["--duration", "5"])).await;
    server.abort();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("stream has 200 gauges"),
        "{}",
        stderr(&out)
    );
    assert!(out.stdout.is_empty());

    let server = sim(odisi::SensorLayout::uniform(1, 263, 1.3), 100.0).await;
    let addr = server.local_addr().to_string();
    let out = clf_rig_async(infer_args(&addr, &["--duration", "5"])).await;
    server.abort();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("pitch is 1.3 mm"), "{}", stderr(&out));
    assert!(out.stdout.is_empty(), "no estimate before the pitch check");
}

#[test]
fn infer_exit_codes_for_bad_inputs() {
    // Nobody listening: exit 1 after the connect timeout, naming the endpoint.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let addr = format!("127.0.0.1:{port}");
    let args = infer_args(&addr, &["--connect-timeout", "0.5"]);
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = clf_rig(&a);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(stderr(&out).contains(&addr), "{}", stderr(&out));

    // A missing model folder is refused before connecting.
    let out = clf_rig(&["infer", "--model", "/nonexistent/m", "--odisi", &addr]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("no such folder"));

    // Usage: --motor needs a home, --motor and --motor-mm conflict, bad numbers.
    let m = bundle_dir();
    let m = m.to_str().unwrap();
    for bad in [
        vec!["--motor", "/dev/null"],
        vec!["--motor", "/dev/null", "--motor-mm", "2"],
        vec!["--rate", "0"],
        vec!["--duration", "-1"],
        vec!["--channel", "9"],
        vec!["--home-here"],
    ] {
        let mut a = vec!["infer", "--model", m, "--odisi", &addr];
        a.extend(&bad);
        let out = clf_rig(&a);
        assert_eq!(out.status.code(), Some(2), "{bad:?}: {}", stderr(&out));
    }
    // A motor port that does not exist: exit 1 naming it.
    let out = clf_rig(&[
        "infer",
        "--model",
        m,
        "--odisi",
        &addr,
        "--motor",
        "/nonexistent/tty",
        "--home-here",
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("/nonexistent/tty"),
        "{}",
        stderr(&out)
    );

    let out = clf_rig(&["infer", "--help"]);
    assert_eq!(out.status.code(), Some(0));
    let help = String::from_utf8_lossy(&out.stdout);
    for f in [
        "--model",
        "--odisi",
        "--channel",
        "--motor",
        "--baud",
        "--id",
        "--lead",
        "--duration",
        "--rate",
        "--mcap",
        "--motor-mm",
    ] {
        assert!(help.contains(f), "{f} missing from help");
    }
}

/// The recorded fixture (`tests/fixtures/recordings/cv3.mcap`, made by `clf-rig record` on the
/// virtual rig): labels paired as documented, and the mocap location agrees with the truth.
#[test]
fn replay_the_recorded_fixture_with_truth_and_mocap_locations() {
    let rec =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/recordings/cv3.mcap");
    let n = 500usize;
    // Independent count: strain frames whose latest gauge force at or before is >= 0.01 N.
    let strain: Vec<StrainFrame> = recording::read_topic(&rec, true)
        .unwrap()
        .into_result()
        .unwrap();
    let force: Vec<Force> = recording::read_topic(&rec, true)
        .unwrap()
        .into_result()
        .unwrap();
    let want_contact = strain
        .iter()
        .take(n)
        .filter(|f| {
            force
                .iter()
                .rev()
                .find(|g| g.host_time_ns <= f.host_time_ns)
                .is_some_and(|g| {
                    g.force_n >= 0.01 && f.host_time_ns - g.host_time_ns <= 250_000_000
                })
        })
        .count();
    assert!(
        want_contact > 50,
        "the first {n} frames hold contact: {want_contact}"
    );

    let run = |location: &str| -> Value {
        let out = clf_rig(&[
            "replay",
            rec.to_str().unwrap(),
            "--model",
            bundle_dir().to_str().unwrap(),
            "--json",
            "--max-frames",
            &n.to_string(),
            "--location",
            location,
        ]);
        assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let truth = run("truth");
    assert_eq!(truth["strain_frames"], n);
    assert_eq!(truth["frames"], n);
    assert_eq!(truth["location"], "truth");
    assert_eq!(truth["contact_frames"], want_contact);
    assert_eq!(truth["motor_missing"], 0);
    let mocap = run("mocap");
    assert_eq!(mocap["location"], "mocap");
    assert_eq!(mocap["contact_frames"], want_contact);
    // Same estimates, same force labels: the force MAE is identical; the location labels from
    // the markers differ from the truth by the mocap reconstruction error only.
    assert_eq!(truth["force_mae_n"], mocap["force_mae_n"]);
    let (lt, lm) = (
        truth["loc_mae_mm"].as_f64().unwrap(),
        mocap["loc_mae_mm"].as_f64().unwrap(),
    );
    assert!((lt - lm).abs() < 2.0, "truth {lt} mm vs mocap {lm} mm");
    assert!(
        mocap["loc_samples"].as_u64().unwrap() * 10 >= truth["loc_samples"].as_u64().unwrap() * 8,
        "the labeller refuses or flags only a few contact frames: {} of {}",
        mocap["loc_samples"],
        truth["loc_samples"]
    );
}

/// Instructions (and, for writes, address and data) of every Dynamixel 2.0 packet in `bytes`.
fn instructions(bytes: &[u8]) -> Vec<(u8, Vec<u8>)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i + 8 <= bytes.len() {
        if bytes[i..i + 4] == [0xFF, 0xFF, 0xFD, 0x00] {
            let len = usize::from(u16::from_le_bytes([bytes[i + 5], bytes[i + 6]]));
            let inst = bytes[i + 7];
            // params between the instruction and the 2-byte CRC
            let end = (i + 7 + len).min(bytes.len());
            let params = bytes
                .get(i + 8..end.saturating_sub(2))
                .unwrap_or_default()
                .to_vec();
            out.push((inst, params));
            i += 7 + len;
        } else {
            i += 1;
        }
    }
    out
}

/// `infer --motor` against a simulated XM430 on a pty: positions are read and used, and the only
/// write the servo ever sees is the driver's closing Torque Enable = 0.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn infer_reads_the_motor_and_never_commands_it() {
    let dir = tempfile::tempdir().unwrap();
    let capture = dir.path().join("to_servo.bin");
    let servo = actuator::sim::PtySim::start(
        actuator::sim::SimConfig::default(),
        actuator::sim::ServeOptions {
            capture: Some(std::fs::File::create(&capture).unwrap()),
            ..actuator::sim::ServeOptions::default()
        },
    )
    .unwrap();
    let before = servo.handle.snapshot();
    let server = sim(odisi::SensorLayout::robot(), 100.0).await;
    let addr = server.local_addr().to_string();
    let home = (before.present_position_ticks - 2048).to_string(); // 0.5 rev: 1 mm at 2 mm/rev
    let out = clf_rig_async(infer_args(
        &addr,
        &[
            "--duration",
            "1.5",
            "--motor",
            &servo.path,
            "--home-ticks",
            &home,
            "--motor-poll-hz",
            "50",
        ],
    ))
    .await;
    server.abort();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");
    let lines: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(lines.len() >= 10, "{err}");
    let measured = lines
        .iter()
        .filter(|l| l["motor"] == "measured" || l["motor"] == "last_known")
        .count();
    assert!(
        measured * 2 > lines.len(),
        "most estimates use a reading: {measured} of {}",
        lines.len()
    );
    assert!(err.contains("read-only"), "{err}");

    let after = servo.handle.snapshot();
    assert!(!after.torque_enabled);
    assert_eq!(after.goal_position_ticks, before.goal_position_ticks);
    assert_eq!(after.present_position_ticks, before.present_position_ticks);
    assert_eq!(after.operating_mode, before.operating_mode);
    drop(servo);
    let sent = instructions(&std::fs::read(&capture).unwrap());
    assert!(sent.len() > 10, "{} packets", sent.len());
    for (inst, params) in &sent {
        match inst {
            0x01 | 0x02 => {} // ping, read
            // write: only Torque Enable (64) = 0
            0x03 => assert_eq!(params, &[64, 0, 0], "write {params:?}"),
            other => panic!("instruction {other:#04x} sent to the servo ({params:?})"),
        }
    }
}

/// Ctrl-C (SIGINT) ends a run without `--duration`: summary on stderr, exit 130.
#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn infer_ends_on_sigint_with_exit_130() {
    use std::io::BufRead;
    let server = sim(odisi::SensorLayout::robot(), 100.0).await;
    let addr = server.local_addr().to_string();
    let args = infer_args(&addr, &["--motor-mm", "1.0"]);
    let out = tokio::task::spawn_blocking(move || {
        let mut child = Command::new(env!("CARGO_BIN_EXE_clf-rig"))
            .args(&args)
            .env_remove("RUST_LOG")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // Wait for the first estimate, then interrupt.
        let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
        let mut first = String::new();
        stdout.read_line(&mut first).unwrap();
        let status = Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        let mut rest = String::new();
        std::io::Read::read_to_string(&mut stdout, &mut rest).unwrap();
        let out = child.wait_with_output().unwrap();
        (first, rest, out)
    })
    .await
    .unwrap();
    server.abort();
    let (first, rest, out) = out;
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(130), "{err}");
    let v: Value = serde_json::from_str(&first).unwrap();
    assert!(v["contact_probability"].is_f64());
    for l in rest.lines() {
        serde_json::from_str::<Value>(l).unwrap();
    }
    assert!(err.contains("ended by the operator"), "{err}");
}

/// A stand-in for the virtual rig's control channel: streams `{"truth":{...}}` lines (the
/// crate's own `ServerLine`) every millisecond, in contact at 100 mm with 0.05 N and the tendon
/// at 2.5 mm, stamped `offset_ns` after the host time they are sent at.
async fn truth_server(offset_ns: u64) -> (String, tokio::task::JoinHandle<()>) {
    use tokio::io::AsyncWriteExt;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let task = tokio::spawn(async move {
        let (mut sock, _) = listener.accept().await.unwrap();
        loop {
            let line = clf_rig::sim_control::ServerLine::Truth(clf_rig::sim_control::TruthLine {
                host_time_ns: odisi::system_now_ns() + offset_ns,
                test_id: Some("cv3".into()),
                in_contact: true,
                s_c_mm: Some(100.0),
                axial_force_n: Some(0.05),
                normal_force_n: Some(0.05),
                tension_n: Some(1.0),
                travel_mm: Some(2.5),
                tip_x_mm: None,
                tip_y_mm: None,
                tip_angle_deg: None,
            });
            let mut s = serde_json::to_string(&line).unwrap();
            s.push('\n');
            if sock.write_all(s.as_bytes()).await.is_err() {
                return;
            }
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
    });
    (addr, task)
}

/// `--sim-control`: the truth nearest at or before each frame rides on its line, the tendon
/// position comes from the rig's travel flagged `last_known` (never `measured`), and the
/// summary scores the estimates against the truth; truth stamped after every frame is not used.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn infer_with_sim_control_adds_truth_and_takes_the_rig_travel() {
    let server = sim(odisi::SensorLayout::robot(), 100.0).await;
    let addr = server.local_addr().to_string();

    let (control, truth) = truth_server(0).await;
    let out = clf_rig_async(infer_args(
        &addr,
        &[
            "--duration",
            "1.5",
            "--sim-control",
            &control,
            "--sim-token",
            "t",
        ],
    ))
    .await;
    truth.abort();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");
    let lines: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(lines.len() > 20, "{} lines\n{err}", lines.len());
    let with_truth: Vec<&Value> = lines.iter().filter(|l| !l["truth"].is_null()).collect();
    assert!(
        with_truth.len() > 20,
        "{} with truth\n{err}",
        with_truth.len()
    );
    for l in &with_truth {
        let t = &l["truth"];
        assert_eq!(t["contact"], true);
        assert_eq!(t["location_mm"], 100.0);
        assert_eq!(t["force_n"], 0.05);
        let age = t["age_ms"].as_f64().unwrap();
        assert!(age >= 0.0, "truth after the frame: {age} ms");
        assert!(
            ["last_known", "stale"].contains(&l["motor"].as_str().unwrap()),
            "{l}"
        );
        assert_ne!(l["motor"], "measured");
    }
    for l in lines.iter().filter(|l| l["truth"].is_null()) {
        assert_eq!(l["motor"], "missing", "{l}");
    }
    // Every truth sample says contact: recall is the share of scored lines that said contact.
    let said = with_truth.iter().filter(|l| l["contact"] == true).count();
    let missed = with_truth.len() - said;
    assert!(
        err.contains(&format!(
            "(tp {said}, fp 0, tn 0, fn {missed}; {} contact frames)",
            with_truth.len()
        )),
        "{err}"
    );
    assert!(
        err.contains(&format!(
            "{} estimates scored, {} without a truth sample",
            with_truth.len(),
            lines.len() - with_truth.len()
        )),
        "{err}"
    );
    assert!(err.contains("the virtual rig's travel"), "{err}");

    // Truth stamped 10 s after it is sent: no sample is at or before any frame.
    let (control, truth) = truth_server(10_000_000_000).await;
    let out = clf_rig_async(infer_args(
        &addr,
        &[
            "--duration",
            "1.0",
            "--sim-control",
            &control,
            "--sim-token",
            "t",
        ],
    ))
    .await;
    truth.abort();
    server.abort();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");
    let lines: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(!lines.is_empty(), "{err}");
    for l in &lines {
        assert!(l["truth"].is_null(), "{l}");
        assert_eq!(l["motor"], "missing");
    }
    assert!(
        err.contains(&format!(
            "0 estimates scored, {} without a truth sample",
            lines.len()
        )),
        "{err}"
    );

    // A control channel nobody listens on: a clear error before any frame.
    let out = clf_rig_async(infer_args(
        &addr,
        &["--sim-control", "127.0.0.1:1", "--sim-token", "t"],
    ))
    .await;
    assert_ne!(out.status.code(), Some(0));
    assert!(
        stderr(&out).contains("control channel 127.0.0.1:1"),
        "{}",
        stderr(&out)
    );
}
