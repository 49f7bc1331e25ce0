//! Every bundle shipped under `models/` (`models/default` first) loads with every check of
//! the loader and reproduces its golden cases through the Rust cascade.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use clf_infer::{Bundle, Cascade, CascadeConfig};

fn models() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models")
}

#[test]
fn every_shipped_bundle_passes_its_golden_cases() {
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
    for dir in dirs {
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
