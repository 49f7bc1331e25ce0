//! Every bundle shipped under `models/` (`models/default` first) loads with every check of
//! the loader and reproduces its golden cases through the Rust cascade.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use clf_infer::{Bundle, Cascade, CascadeConfig};

fn models() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models")
}

/// The shipped bundles' folders, sorted.
fn shipped() -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(models())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.join("bundle.json").is_file())
        .collect();
    dirs.sort();
    assert!(
        dirs.iter().any(|d| d.ends_with("default")),
        "models/default is shipped: {dirs:?}"
    );
    dirs
}

/// On every shipped bundle's golden cases, the regressor's plan the cascade runs (rewritten
/// by `clf-infer`'s tuning) gives the force distribution of tract's own plan of the same
/// model within 1e-5 N.
#[test]
fn tuned_regressor_matches_tracts_own_plan_on_golden_cases() {
    for dir in shipped() {
        let bundle = Bundle::load(&dir).unwrap();
        let pre = bundle.manifest.preprocessing.clone();
        let mut reference = bundle.regressor.__tract_plan().unwrap();
        let mut tuned = bundle.regressor;
        let mut worst = 0.0f32;
        for case in &bundle.golden.cases {
            let input = pre.run(&case.frame()).unwrap();
            let motor = pre.motor_input(case.motor_mm);
            let want = reference.run(&input.cnn_strain, motor).unwrap();
            let got = tuned.run(&input.cnn_strain, motor).unwrap();
            for (a, b) in want.iter().zip(&got) {
                worst = worst.max((a - b).abs());
            }
        }
        assert!(
            worst <= 1e-5,
            "{}: the tuned plan differs from tract's by {worst:e} N",
            dir.display()
        );
    }
}

#[test]
fn every_shipped_bundle_passes_its_golden_cases() {
    for dir in shipped() {
        // The loader runs the golden cases itself and refuses a failing bundle ...
        Cascade::load(&dir, CascadeConfig::default())
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        // ... and the report says how close it came.
        let bundle = Bundle::load(&dir).unwrap();
        let golden = bundle.golden.clone();
        let mut cascade = Cascade::new(bundle, CascadeConfig::default());
        let report = golden.verify(&mut cascade).unwrap();
        assert!(report.passed(), "{}: {:?}", dir.display(), report.failures);
        assert_eq!(report.cases, golden.cases.len());
        assert!(
            report.cases >= 8,
            "{}: {} cases",
            dir.display(),
            report.cases
        );
        assert!(golden.cases.iter().any(|c| c.expected.contact));
        assert!(golden.cases.iter().any(|c| !c.expected.contact));
    }
}
