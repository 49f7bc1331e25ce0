//! A bundle of the `clf2` recipe (`crates/clf-infer/tests/fixtures/bundle-clf2`, made by the
//! Python training: its README gives the commands) runs in `clf-rig replay` over a recording of
//! the virtual rig and in `clf-rig infer` against odisi's simulated interrogator, with the
//! outputs its golden cases state.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use clf_infer::{Cascade, CascadeConfig};
use serde_json::Value;

fn bundle_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../clf-infer/tests/fixtures/bundle-clf2")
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

fn read_json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn the_fixture_is_a_clf2_bundle_that_passes_its_golden_cases() {
    let b = read_json(&bundle_dir().join("bundle.json"));
    assert_eq!(b["training"]["config"]["recipe"], "clf2");
    // One strain scale for the whole fiber (the clf2 normalisation).
    let std: Vec<f64> = b["preprocessing"]["strain_std"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(std.windows(2).all(|w| w[0] == w[1]), "{:?}", &std[..3]);
    // The loader runs the golden cases before the bundle is used.
    Cascade::load(bundle_dir(), CascadeConfig::default()).unwrap();
}

#[test]
fn replay_runs_a_clf2_bundle_over_a_virtual_rig_recording() {
    let rec =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/recordings/cv3.mcap");
    let out = clf_rig(&[
        "replay",
        rec.to_str().unwrap(),
        "--model",
        bundle_dir().to_str().unwrap(),
        "--json",
        "--max-frames",
        "500",
        "--location",
        "truth",
    ]);
    assert_eq!(out.status.code(), Some(0), "{}", stderr(&out));
    let got: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(got["frames"], 500);
    assert!(got["contact_frames"].as_u64().unwrap() > 50, "{got}");
    // The classifier was trained on another virtual robot's cv3 among others: it finds the
    // contacts. The fixture's regressor is too small to localise well (6 epochs): the test
    // asks that it ran on every contact frame and gave values on the robot.
    assert!(got["confusion"]["tp"].as_u64().unwrap() > 25, "{got}");
    assert!(got["roc_auc"].as_f64().unwrap() > 0.8, "{got}");
    assert_eq!(got["contact_frames_without_regression"], 0, "{got}");
    assert_eq!(got["refused"], 0, "{got}");
    let loc = got["loc_mae_mm"].as_f64().unwrap();
    assert!(
        loc.is_finite() && loc < 170.0,
        "localisation MAE {loc} mm: {got}"
    );
    let force = got["force_mae_n"].as_f64().unwrap();
    assert!(force < 0.05, "force MAE {force} N: {got}");
}

async fn serve(strain: Vec<f32>) -> odisi::SimServer {
    let config = odisi::SimConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        rate_hz: 100.0,
        metadata_period: Duration::from_millis(200),
        ..odisi::SimConfig::default()
    };
    let source =
        odisi::ProfileSource::new(odisi::SensorLayout::robot(), odisi::Profile::Static(strain));
    odisi::SimServer::spawn(config, source).await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn infer_runs_a_clf2_bundle_and_gives_its_golden_outputs() {
    // A golden case in contact without NaN gauges, streamed as every frame.
    let golden = read_json(&bundle_dir().join("golden.json"));
    let case = golden["cases"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| {
            c["expected"]["contact"] == true
                && c["strain"].as_array().unwrap().iter().all(|v| v.is_f64())
        })
        .expect("a contact case without NaN");
    let strain: Vec<f32> = case["strain"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect();
    let motor = case["motor_mm"].as_f64().unwrap();
    let want = &case["expected"];

    let server = serve(strain).await;
    let addr = server.local_addr().to_string();
    let motor_arg = format!("{motor}");
    let args: Vec<String> = [
        "infer",
        "--model",
        bundle_dir().to_str().unwrap(),
        "--odisi",
        &addr,
        "--duration",
        "1.5",
        "--motor-mm",
        &motor_arg,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let out = tokio::task::spawn_blocking(move || {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        clf_rig(&a)
    })
    .await
    .unwrap();
    server.abort();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{err}");
    let lines: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert!(lines.len() >= 10, "{} lines\n{err}", lines.len());
    let p = want["contact_probability"].as_f64().unwrap();
    let f = want["force_n"].as_f64().unwrap();
    let s = want["location_mm"].as_f64().unwrap();
    for l in &lines {
        assert_eq!(l["contact"], true, "{l}");
        assert_eq!(l["motor"], "assumed");
        assert!(
            (l["contact_probability"].as_f64().unwrap() - p).abs() < 1e-6,
            "{l}"
        );
        assert!(
            (l["force_n"].as_f64().unwrap() - f).abs() < 1e-4 * f.max(0.01),
            "{l}"
        );
        assert!((l["location_mm"].as_f64().unwrap() - s).abs() < 1e-6, "{l}");
    }
}
