//! Accuracy of the contact arc length from noisy markers against the generator's truth.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::*;
use mocap::{LabelConfig, ProbeCalibration};

#[test]
fn generator_is_self_consistent() {
    let config = LabelConfig::default();
    for t in test_ids() {
        let sc = scenario(&t, &config, 6);
        // the contact point moves distally a little as the body rolls over the probe
        let last = sc.shapes.last().unwrap().1;
        eprintln!(
            "{} s_k {} -> s_c {:.2}, kf {:.5} -> {:.5}",
            t.name, t.s_k, last.s_c, sc.shapes[0].1.kappa_free, last.kappa_free
        );
        assert!(
            last.s_c >= t.s_k - 0.5 && last.s_c < t.s_k + 15.0,
            "{}: {}",
            t.name,
            last.s_c
        );
    }
}

#[test]
fn all_markers_visible() {
    let config = LabelConfig::default();
    let cal = ProbeCalibration::default();
    let (frames, truth) = dataset(&config, &cal, 11, 3, 1, &[]);
    let (s, labels) = contact_accuracy(&frames, &truth, &config, &cal);
    eprintln!("all markers: {s:?}");
    let worst_gap = labels
        .iter()
        .map(|l| l.as_ref().unwrap().contact.gap_mm.abs())
        .fold(0.0, f64::max);
    eprintln!("all markers: worst |gap| {worst_gap:.3} mm");
    assert_eq!(s.missing, 0);
    assert_eq!(s.compared, 16 * 11 * 3);
    assert!(s.rms_mm <= 0.5, "{s:?}");
    assert!(s.max_abs_mm <= 1.0, "{s:?}");
}
