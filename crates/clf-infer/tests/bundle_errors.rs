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

/// Rewrite `SHA256SUMS` for the files as they are now (what an editor of a bundle who knows
/// the format would do: the content checks must still catch the edit).
fn seal(dir: &Path) {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n != "SHA256SUMS")
        .collect();
    names.sort();
    let text: String = names
        .iter()
        .map(|n| {
            format!(
                "{}  {n}\n",
                sha256_hex(&std::fs::read(dir.join(n)).unwrap())
            )
        })
        .collect();
    std::fs::write(dir.join("SHA256SUMS"), text).unwrap();
}

/// Edit `bundle.json` and re-seal.
fn edit_manifest(dir: &Path, f: impl FnOnce(&mut Value)) {
    edit_json(dir, "bundle.json", f);
}

fn edit_json(dir: &Path, file: &str, f: impl FnOnce(&mut Value)) {
    let p = dir.join(file);
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    seal(dir);
}

fn rehash(dir: &Path, _key: &str) {
    seal(dir);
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
fn every_file_is_hashed_bundle_json_included() {
    // An edit of bundle.json without re-sealing is a hash mismatch of bundle.json itself.
    let d = copy();
    let p = d.path().join("bundle.json");
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(
        &p,
        text.replacen("\"threshold\": 0.5", "\"threshold\": 0.05", 1),
    )
    .unwrap();
    let e = err(d.path());
    assert!(
        matches!(&e, BundleError::HashMismatch { file, .. } if file == "bundle.json"),
        "{e}"
    );
    // So are README.md and any file added to the folder.
    let d = copy();
    std::fs::write(d.path().join("README.md"), "edited").unwrap();
    assert!(matches!(err(d.path()), BundleError::HashMismatch { file, .. } if file == "README.md"));
    let d = copy();
    std::fs::write(d.path().join("notes.txt"), "x").unwrap();
    assert!(matches!(err(d.path()), BundleError::Unlisted { file } if file == "notes.txt"));
    // A wrong hash in SHA256SUMS names the file and both hashes.
    let d = copy();
    let sums = std::fs::read_to_string(d.path().join("SHA256SUMS")).unwrap();
    let line = sums.lines().find(|l| l.ends_with("  gb.json")).unwrap();
    std::fs::write(
        d.path().join("SHA256SUMS"),
        sums.replace(line, &format!("{}  gb.json", "00".repeat(32))),
    )
    .unwrap();
    let e = err(d.path());
    assert!(
        matches!(&e, BundleError::HashMismatch { file, .. } if file == "gb.json"),
        "{e}"
    );
    assert!(e.to_string().contains(&"00".repeat(32)));
    // No SHA256SUMS, a malformed one, a path outside the folder.
    let d = copy();
    std::fs::remove_file(d.path().join("SHA256SUMS")).unwrap();
    assert!(matches!(err(d.path()), BundleError::Io { path, .. } if path.ends_with("SHA256SUMS")));
    for (text, want) in [
        ("abc  gb.json\n", "64 hex"),
        (&*format!("{}  ../gb.json\n", "0".repeat(64)), "outside"),
        (
            &*format!("{0}  gb.json\n{0}  gb.json\n", "0".repeat(64)),
            "twice",
        ),
    ] {
        let d = copy();
        std::fs::write(d.path().join("SHA256SUMS"), text).unwrap();
        let e = err(d.path()).to_string();
        assert!(e.contains(want), "{text:?}: {e}");
    }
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
    assert!(matches!(err(d.path()), BundleError::Missing { file } if file == "golden.json"));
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
fn unknown_keys_are_refused() {
    for (file, edit) in [
        (
            "bundle.json",
            &(|v: &mut Value| v["preprocessing"]["strain_mean_offset"] = Value::from(1))
                as &dyn Fn(&mut Value),
        ),
        ("bundle.json", &|v: &mut Value| {
            v["classifier"]["treshold"] = Value::from(0.5)
        }),
        ("bundle.json", &|v: &mut Value| {
            v["extra"] = Value::from(true)
        }),
        ("gb.json", &|v: &mut Value| {
            v["trees"][0]["weight"] = Value::from(2.0)
        }),
        ("golden.json", &|v: &mut Value| {
            v["cases"][0]["expected"]["note"] = Value::from("x")
        }),
    ] {
        let d = copy();
        edit_json(d.path(), file, edit);
        let e = err(d.path()).to_string();
        assert!(e.contains("unknown field"), "{file}: {e}");
    }
}

#[test]
fn values_are_range_checked() {
    for (edit, want) in [
        (
            &(|v: &mut Value| v["classifier"]["threshold"] = Value::from(0.0))
                as &dyn Fn(&mut Value),
            "classifier.threshold",
        ),
        (
            &|v: &mut Value| v["classifier"]["threshold"] = Value::from(1.0),
            "classifier.threshold",
        ),
        (
            &|v: &mut Value| v["target"]["sigma_mm"] = Value::from(-1.0),
            "target.sigma_mm",
        ),
        (
            &|v: &mut Value| v["preprocessing"]["motor_std_mm"] = Value::from(0.0),
            "preprocessing.motor_std_mm",
        ),
        (
            &|v: &mut Value| v["preprocessing"]["max_nan_fraction"] = Value::from(2.0),
            "preprocessing.max_nan_fraction",
        ),
    ] {
        let d = copy();
        edit_manifest(d.path(), edit);
        let e = err(d.path()).to_string();
        assert!(e.contains(want), "{want}: {e}");
    }
    // init_raw beyond f64 is not a number the trees accept.
    let d = copy();
    let p = d.path().join("gb.json");
    let text = std::fs::read_to_string(&p).unwrap();
    let at = text.find("\"init_raw\"").unwrap();
    let end = at + text[at..].find(',').unwrap();
    std::fs::write(
        &p,
        format!("{}\"init_raw\": 1e999{}", &text[..at], &text[end..]),
    )
    .unwrap();
    seal(d.path());
    assert!(matches!(err(d.path()), BundleError::Trees { .. }));
    // Golden tolerances too loose to mean anything, no cases, wrong shapes.
    for (edit, want) in [
        (
            &(|v: &mut Value| v["tolerance"]["tau"] = Value::from(1.0)) as &dyn Fn(&mut Value),
            "tolerance.tau",
        ),
        (&|v: &mut Value| v["cases"] = Value::Array(vec![]), "cases"),
        (
            &|v: &mut Value| {
                v["cases"][1]["expected"]["tau"]
                    .as_array_mut()
                    .unwrap()
                    .pop();
            },
            "cases[1].expected.tau",
        ),
        (
            &|v: &mut Value| {
                v["cases"][2]["strain"].as_array_mut().unwrap().pop();
            },
            "cases[2].strain",
        ),
    ] {
        let d = copy();
        edit_json(d.path(), "golden.json", edit);
        let e = err(d.path()).to_string();
        assert!(e.contains(want), "{want}: {e}");
    }
}

/// Edited statistics or weights under a correct SHA256SUMS load as files but fail the golden
/// cases, and the cascade (what `infer` and `replay` use) is refused naming the first case.
#[test]
fn golden_cases_run_at_load() {
    let first_case = |d: &Path| -> String {
        let g: Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("golden.json")).unwrap()).unwrap();
        g["cases"][0]["name"].as_str().unwrap().to_string()
    };
    let d = copy();
    edit_manifest(d.path(), |v| {
        for m in v["preprocessing"]["strain_mean"].as_array_mut().unwrap() {
            *m = Value::from(m.as_f64().unwrap() + 500.0);
        }
    });
    Bundle::load(d.path()).expect("the files themselves are consistent");
    let e = clf_infer::Cascade::load(d.path(), clf_infer::CascadeConfig::default()).unwrap_err();
    match &e {
        BundleError::GoldenCase { case, what } => {
            assert_eq!(*case, first_case(d.path()));
            assert!(what.contains("tau"), "{what}");
        }
        e => panic!("{e}"),
    }
    // A flipped weight in the ONNX model (re-sealed): still decodes, fails the cases.
    let d = copy();
    let p = d.path().join("cnn_film.onnx");
    let mut bytes = std::fs::read(&p).unwrap();
    let at = bytes.len() - 4096;
    for b in &mut bytes[at..at + 512] {
        *b ^= 0x55;
    }
    std::fs::write(&p, &bytes).unwrap();
    seal(d.path());
    let e = clf_infer::Cascade::load(d.path(), clf_infer::CascadeConfig::default()).unwrap_err();
    assert!(
        matches!(
            e,
            BundleError::GoldenCase { .. } | BundleError::Regressor(_)
        ),
        "{e}"
    );
    // The untouched fixture passes.
    clf_infer::Cascade::load(fixture(), clf_infer::CascadeConfig::default()).unwrap();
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
