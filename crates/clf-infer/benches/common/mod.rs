//! Shared bench inputs: the fixture bundle and frames derived from its golden cases.
#![allow(dead_code)]

use std::path::PathBuf;

use clf_infer::{Bundle, Cascade, CascadeConfig, Golden, Truth};

pub fn bundle_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bundle")
}

/// The fixture bundle of the `clf2` recipe (the LocalNet regressor).
pub fn clf2_bundle_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bundle-clf2")
}

/// The cascade and its golden cases.
pub fn load(config: CascadeConfig) -> (Cascade, Golden) {
    load_from(&bundle_dir(), config)
}

/// The cascade of the bundle in `dir` and its golden cases.
pub fn load_from(dir: &std::path::Path, config: CascadeConfig) -> (Cascade, Golden) {
    let bundle = Bundle::load(dir).expect("fixture bundle loads");
    let golden = Golden::from_json(&bundle.golden_json).expect("golden parses");
    (Cascade::new(bundle, config), golden)
}

/// The first golden case the classifier calls contact, as (frame, motor mm).
pub fn contact_frame(golden: &Golden) -> (Vec<f32>, f64) {
    let c = golden
        .cases
        .iter()
        .find(|c| c.expected.contact && c.strain.iter().all(Option::is_some))
        .expect("a contact case without NaN");
    (c.frame(), c.motor_mm)
}

/// `n` frames cycling through the golden cases, each with a small deterministic offset so no
/// two consecutive frames are identical, with a ground truth: the golden case's classifier
/// decision as the label (so replay regresses the same frames as the live cascade plus none),
/// its force and location.
pub fn replay_frames(golden: &Golden, n: usize) -> Vec<(Vec<f32>, f64, Truth)> {
    (0..n)
        .map(|i| {
            let c = &golden.cases[i % golden.cases.len()];
            #[allow(clippy::cast_precision_loss)]
            let d = ((i * 7919) % 13) as f32 * 0.05;
            let frame = c.frame().iter().map(|v| v + d).collect();
            let truth = Truth {
                contact: c.expected.contact,
                force_n: c.expected.force_n,
                location_mm: c.expected.location_mm,
            };
            (frame, c.motor_mm, truth)
        })
        .collect()
}
