//! The replay metrics agree with scikit-learn and the paper's definitions (fixtures/metrics.json).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use clf_infer::cascade::{Flags, MotorStatus};
use clf_infer::{Estimate, ReplayAccumulator, Truth};
use serde_json::Value;

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap_or(f64::NAN))
        .collect()
}

fn bools(v: &Value) -> Vec<bool> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_bool().unwrap())
        .collect()
}

#[test]
fn replay_metrics_match_sklearn() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/metrics.json");
    let d: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let label = bools(&d["label"]);
    let contact = bools(&d["contact"]);
    let p = floats(&d["probability"]);
    let (tf, tl) = (floats(&d["true_force_n"]), floats(&d["true_location_mm"]));
    let (pf, pl) = (floats(&d["force_n"]), floats(&d["location_mm"]));
    let mut acc = ReplayAccumulator::new();
    for i in 0..label.len() {
        let truth = Truth {
            contact: label[i],
            force_n: tf[i],
            location_mm: tl[i],
        };
        // the regressor output exists on true-contact frames (replay regresses them) and on
        // classifier contacts; elsewhere it is absent, as in the live cascade
        let regressed = label[i] || contact[i];
        let est = Estimate {
            contact_probability: p[i],
            contact: contact[i],
            force_n: regressed.then_some(pf[i]),
            location_mm: regressed.then_some(pl[i]),
            refined_location_mm: regressed.then_some(pl[i]),
            region: None,
            tau: None,
            flags: Flags {
                nan_gauges: 0,
                motor: MotorStatus::Measured,
                regressor_skipped: false,
            },
        };
        acc.push(&truth, &est);
    }
    let m = acc.finish();
    let e = &d["expected"];
    let close = |a: f64, key: &str| {
        let b = e[key].as_f64().unwrap();
        assert!(
            (a - b).abs() < 1e-12,
            "{key}: {a} vs scikit-learn/numpy {b}"
        );
    };
    // many tied probabilities (finite leaves): exercises the tie rule of the AUC
    let distinct: std::collections::BTreeSet<u64> = p.iter().map(|v| v.to_bits()).collect();
    assert!(distinct.len() < p.len());
    close(m.roc_auc.unwrap(), "roc_auc");
    close(m.precision.unwrap(), "precision");
    close(m.recall.unwrap(), "recall");
    close(m.force_mae_n.unwrap(), "force_mae_n");
    close(m.loc_mae_mm.unwrap(), "loc_mae_mm");
    close(m.cascade_force_mae_n.unwrap(), "cascade_force_mae_n");
    close(m.cascade_loc_mae_mm.unwrap(), "cascade_loc_mae_mm");
    assert_eq!(m.contact_frames_without_regression, 0);
    assert_eq!(m.frames, label.len() as u64);
    let json = serde_json::to_value(&m).unwrap();
    for key in [
        "roc_auc",
        "recall",
        "precision",
        "force_mae_n",
        "loc_mae_mm",
    ] {
        assert!(json.get(key).is_some(), "report key {key}");
    }
}
