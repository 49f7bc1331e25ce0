//! Corrupt and mismatched bundles are refused with errors that say what differs.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use clf_infer::bundle::sha256_hex;
use clf_infer::{Bundle, BundleError, RegressorError};
use serde_json::Value;

fn fixture() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bundle")
}

fn copy() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for e in std::fs::read_dir(fixture()).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dir.path().join(e.file_name())).unwrap();
    }
    dir
}

fn edit_manifest(dir: &Path, f: impl FnOnce(&mut Value)) {
    let p = dir.join("bundle.json");
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

fn rehash(dir: &Path, key: &str) {
    let file = {
        let v: Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("bundle.json")).unwrap())
                .unwrap();
        v[key]["file"].as_str().unwrap().to_string()
    };
    let h = sha256_hex(&std::fs::read(dir.join(file)).unwrap());
    edit_manifest(dir, |v| v[key]["sha256"] = Value::String(h));
}

fn err(dir: &Path) -> BundleError {
    Bundle::load(dir).expect_err("bundle should be refused")
}

#[test]
fn the_fixture_loads() {
    let b = Bundle::load(fixture()).unwrap();
    assert_eq!(b.manifest.preprocessing.gauge_count, 263);
    assert_eq!(b.classifier.n_features(), 32);
}

#[test]
fn flipped_onnx_byte_is_a_hash_mismatch() {
    let d = copy();
    let p = d.path().join("cnn_film.onnx");
    let mut bytes = std::fs::read(&p).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    std::fs::write(&p, &bytes).unwrap();
    match err(d.path()) {
        BundleError::HashMismatch {
            file,
            expected,
            computed,
        } => {
            assert_eq!(file, "cnn_film.onnx");
            assert_ne!(expected, computed);
        }
        e => panic!("{e}"),
    }
}

#[test]
fn corrupt_onnx_with_matching_hash_is_a_regressor_error() {
    let d = copy();
    let p = d.path().join("cnn_film.onnx");
    let bytes = std::fs::read(&p).unwrap();
    // truncate in the middle of the weights: the protobuf no longer decodes
    std::fs::write(&p, &bytes[..bytes.len() / 3]).unwrap();
    rehash(d.path(), "regressor");
    let e = err(d.path());
    assert!(
        matches!(e, BundleError::Regressor(RegressorError::Decode { .. })),
        "{e}"
    );
    // and garbage that is not ONNX at all
    std::fs::write(&p, b"this is not an onnx model").unwrap();
    rehash(d.path(), "regressor");
    let e = err(d.path());
    assert!(matches!(e, BundleError::Regressor(_)), "{e}");
}

#[test]
fn wrong_hash_in_manifest() {
    let d = copy();
    edit_manifest(d.path(), |v| {
        v["classifier"]["sha256"] = Value::String("00".repeat(32))
    });
    let e = err(d.path());
    assert!(
        matches!(&e, BundleError::HashMismatch { file, .. } if file == "gb.json"),
        "{e}"
    );
    assert!(e.to_string().contains(&"00".repeat(32)));
}

#[test]
fn wrong_version_and_format() {
    let d = copy();
    edit_manifest(d.path(), |v| v["format_version"] = Value::from(2));
    let e = err(d.path());
    assert_eq!(
        e.to_string(),
        "bundle.json `format_version`: expected 1, found 2"
    );
    edit_manifest(d.path(), |v| v["format"] = Value::from("something-else"));
    assert!(matches!(err(d.path()), BundleError::Field { field, .. } if field == "format"));
}

#[test]
fn wrong_gauge_count_is_refused() {
    // A bundle for 300 gauges whose statistics still have 263 entries.
    let d = copy();
    edit_manifest(d.path(), |v| {
        v["preprocessing"]["gauge_count"] = Value::from(300)
    });
    let e = err(d.path());
    assert_eq!(
        e.to_string(),
        "bundle.json `preprocessing.strain_mean`: expected 300 entries (gauge_count), found 263 entries"
    );
    // Consistent statistics, but the ONNX model takes 263 gauges.
    let d = copy();
    edit_manifest(d.path(), |v| {
        let p = &mut v["preprocessing"];
        p["gauge_count"] = Value::from(262);
        for k in ["strain_mean", "strain_std"] {
            p[k].as_array_mut().unwrap().pop();
        }
    });
    match err(d.path()) {
        BundleError::Regressor(RegressorError::TensorMismatch {
            name,
            expected,
            found,
            ..
        }) => {
            assert_eq!(name, "strain");
            assert!(
                expected.contains("262") && found.contains("263"),
                "{expected} / {found}"
            );
        }
        e => panic!("{e}"),
    }
}

#[test]
fn wrong_names_and_regions() {
    let d = copy();
    edit_manifest(d.path(), |v| {
        v["regressor"]["motor_input"] = Value::from("tendon")
    });
    assert!(matches!(
        err(d.path()),
        BundleError::Regressor(RegressorError::MissingTensor { name, .. }) if name == "tendon"
    ));
    let d = copy();
    edit_manifest(d.path(), |v| v["regions"]["count"] = Value::from(32));
    assert!(matches!(
        err(d.path()),
        BundleError::Regressor(RegressorError::TensorMismatch { name, .. }) if name == "tau"
    ));
}

#[test]
fn downsample_dimension_must_match_the_trees() {
    let d = copy();
    edit_manifest(d.path(), |v| {
        v["preprocessing"]["gb_downsample_dim"] = Value::from(16)
    });
    let e = err(d.path());
    assert_eq!(
        e.to_string(),
        "bundle.json `preprocessing.gb_downsample_dim`: expected 32 (n_features of gb.json), found 16"
    );
    let d = copy();
    edit_manifest(d.path(), |v| {
        v["preprocessing"]["gb_downsample_dim"] = Value::from(0)
    });
    assert!(
        matches!(err(d.path()), BundleError::Field { field, .. } if field == "preprocessing.gb_downsample_dim")
    );
}

#[test]
fn absurd_window_is_refused() {
    let d = copy();
    edit_manifest(d.path(), |v| {
        v["preprocessing"]["first_gauge"] = Value::from(u64::MAX)
    });
    assert!(matches!(
        err(d.path()),
        BundleError::Field { field, .. } if field == "preprocessing.first_gauge + gauge_count"
    ));
}

#[test]
fn bad_statistics_are_refused() {
    let d = copy();
    edit_manifest(d.path(), |v| {
        v["preprocessing"]["strain_std"][17] = Value::from(0.0)
    });
    assert!(
        matches!(err(d.path()), BundleError::Field { field, .. } if field == "preprocessing.strain_std[17]")
    );
    let d = copy();
    edit_manifest(d.path(), |v| {
        v["preprocessing"]["nan_fill"] = Value::from("zero")
    });
    assert!(
        matches!(err(d.path()), BundleError::Field { field, .. } if field == "preprocessing.nan_fill")
    );
}

#[test]
fn missing_files() {
    let d = copy();
    std::fs::remove_file(d.path().join("golden.json")).unwrap();
    assert!(matches!(err(d.path()), BundleError::Io { path, .. } if path.ends_with("golden.json")));
    let d = copy();
    std::fs::remove_file(d.path().join("bundle.json")).unwrap();
    assert!(matches!(err(d.path()), BundleError::Io { .. }));
    let d = copy();
    edit_manifest(d.path(), |v| {
        v["classifier"]["file"] = Value::from("../gb.json")
    });
    assert!(matches!(
        err(d.path()),
        BundleError::FileOutsideBundle { .. }
    ));
}

#[test]
fn corrupt_trees_are_refused() {
    let d = copy();
    let p = d.path().join("gb.json");
    let text =
        std::fs::read_to_string(&p)
            .unwrap()
            .replacen("\"feature\":[", "\"feature\":[99,", 1);
    std::fs::write(&p, text).unwrap();
    rehash(d.path(), "classifier");
    assert!(matches!(err(d.path()), BundleError::Trees { .. }));
}

#[test]
fn a_bundle_with_a_hist_gradient_boosting_classifier_loads_and_runs() {
    let d = copy();
    let hgb = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/trees/hgb.json");
    std::fs::copy(hgb, d.path().join("gb.json")).unwrap();
    rehash(d.path(), "classifier");
    let b = Bundle::load(d.path()).unwrap();
    assert_eq!(
        b.classifier.source(),
        "sklearn.ensemble.HistGradientBoostingClassifier"
    );
    let golden = clf_infer::Golden::from_json(&b.golden_json).unwrap();
    let mut cascade = clf_infer::Cascade::new(b, clf_infer::CascadeConfig::default());
    for case in &golden.cases {
        let e = cascade
            .estimate(
                &case.frame(),
                clf_infer::MotorInput::Measured(case.motor_mm),
            )
            .unwrap();
        assert!((0.0..=1.0).contains(&e.contact_probability));
    }
    // the golden probabilities are the GradientBoostingClassifier's: verification must say so
    let report = golden.verify(&mut cascade).unwrap();
    assert!(!report.passed());
    assert!(
        report.failures.iter().any(|f| f.contains("probability")),
        "{:?}",
        report.failures
    );
}
