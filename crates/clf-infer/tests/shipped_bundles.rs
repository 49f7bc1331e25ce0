//! Every bundle shipped under `models/` loads and reproduces its golden cases through the Rust
//! cascade (whichever recipe made it: the bundle format is the contract).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use clf_infer::{Bundle, Cascade, CascadeConfig, Golden};

fn models_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models")
}

#[test]
fn every_shipped_bundle_passes_its_golden_cases() {
    let mut names = Vec::new();
    for entry in std::fs::read_dir(models_dir()).unwrap() {
        let dir = entry.unwrap().path();
        if !dir.join("bundle.json").is_file() {
            continue;
        }
        let bundle = Bundle::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        let golden = Golden::from_json(&bundle.golden_json).unwrap();
        assert!(golden.cases.iter().any(|c| c.expected.contact));
        let mut cascade = Cascade::new(bundle, CascadeConfig::default());
        let report = golden.verify(&mut cascade).unwrap();
        assert!(report.passed(), "{}: {:#?}", dir.display(), report.failures);
        assert_eq!(report.cases, golden.cases.len());
        names.push(dir.file_name().unwrap().to_string_lossy().into_owned());
    }
    assert!(
        names.iter().any(|n| n == "default"),
        "models/default missing: {names:?}"
    );
}
