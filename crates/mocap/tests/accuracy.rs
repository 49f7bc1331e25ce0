//! Accuracy of the contact arc length from noisy markers against the generator's truth.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::*;
use mocap::{Flag, LabelConfig, ProbeCalibration};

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

/// Occlude each backbone marker in turn on every frame (5 force levels × 16 test ids).
#[test]
fn one_backbone_marker_occluded() {
    let config = LabelConfig::default();
    let cal = ProbeCalibration::default();
    let mut all_est = Vec::new();
    let mut all_truth = Vec::new();
    for i in 0..9 {
        let (frames, truth) = dataset(&config, &cal, 5, 1, 100 + i as u64, &[i]);
        let (s, labels) = contact_accuracy(&frames, &truth, &config, &cal);
        eprintln!(
            "cm_{} occluded: rms {:.3} mm, max {:.3} mm, missing {}",
            i + 1,
            s.rms_mm,
            s.max_abs_mm,
            s.missing
        );
        for l in &labels {
            let l = l.as_ref().unwrap();
            assert!(l.flags.contains(&Flag::BackboneMarkerMissing {
                name: format!("cm_{}", i + 1)
            }));
            assert_eq!(l.backbone_markers_used, 8);
            all_est.push(l.location_mm());
        }
        all_truth.extend(truth);
    }
    let s = mocap::compare_locations(&all_est, &all_truth).unwrap();
    eprintln!("one occluded, all: {s:?}");
    assert_eq!(s.missing, 0);
    assert!(s.rms_mm <= 1.0, "{s:?}");
}

/// Two backbone markers occluded (every adjacent pair, the worst case for a gap): still
/// labelled and flagged. With both tip markers gone, contacts more than one marker spacing
/// beyond `cm_7` are flagged `ContactBeyondMarkers` (invalid) instead of labelled from an
/// extrapolation.
#[test]
fn two_backbone_markers_occluded() {
    let config = LabelConfig::default();
    let cal = ProbeCalibration::default();
    let mut est = Vec::new();
    let mut truth_all = Vec::new();
    let mut beyond = 0;
    for i in 0..8 {
        let (frames, truth) = dataset(&config, &cal, 3, 1, 200 + i as u64, &[i, i + 1]);
        let (s, labels) = contact_accuracy(&frames, &truth, &config, &cal);
        eprintln!(
            "cm_{}+cm_{} occluded: rms {:.3} mm, max {:.3} mm, not labelled {}",
            i + 1,
            i + 2,
            s.rms_mm,
            s.max_abs_mm,
            s.missing
        );
        for (k, l) in labels.iter().enumerate() {
            let l = l.as_ref().unwrap();
            assert_eq!(l.backbone_markers_used, 7);
            if l.is_valid() {
                est.push(l.location_mm());
                truth_all.push(truth[k]);
            } else {
                // only the distal pair may cost labels, and only by this flag
                assert_eq!(i, 7, "truth {}: {:?} {:?}", truth[k], l.contact, l.flags);
                assert!(
                    l.flags
                        .iter()
                        .any(|f| matches!(f, Flag::ContactBeyondMarkers { .. })),
                    "{:?}",
                    l.flags
                );
                beyond += 1;
            }
        }
    }
    let s = mocap::compare_locations(&est, &truth_all).unwrap();
    eprintln!("two adjacent occluded, labelled frames: {s:?}, flagged beyond markers: {beyond}");
    assert!(beyond > 0);
    assert_eq!(s.missing, 0);
    assert!(s.rms_mm <= 1.0, "{s:?}");
}

/// Fixed base and gauge over a run: poses averaged over the run's frames.
#[test]
fn static_setup_per_run() {
    let config = LabelConfig::default();
    let cal = ProbeCalibration::default();
    let (frames, truth) = dataset(&config, &cal, 11, 3, 1, &[]);
    let mut est = Vec::new();
    // 33 frames per test id (11 force levels × 3 repetitions, same jig position)
    for run in frames.chunks(33) {
        let (setup, labels) = mocap::relabel_static(run, &config, &cal, 0.5).unwrap();
        assert_eq!(setup.mount_frames, 33);
        assert!(setup.mount_scatter_mm < 0.25, "{setup:?}");
        est.extend(labels.iter().map(|l| l.as_ref().unwrap().location_mm()));
    }
    let s = mocap::compare_locations(&est, &truth).unwrap();
    eprintln!("static setup per run: {s:?}");
    assert_eq!(s.missing, 0);
    assert!(s.rms_mm <= 0.25, "{s:?}");
    assert!(s.max_abs_mm <= 0.75, "{s:?}");
}

/// A base layout measured 2° off (rotation about z) tilts the clamped base tangent; backbone
/// and probe are both expressed in the same (wrong) base frame, so the contact arc length
/// barely moves.
#[test]
fn base_layout_error_of_two_degrees() {
    let config = LabelConfig::default();
    let cal = ProbeCalibration::default();
    let (frames, truth) = dataset(&config, &cal, 6, 1, 1, &[]);
    let mut off = config.clone();
    let (s, c) = 2f64.to_radians().sin_cos();
    for p in &mut off.geometry.base_layout_mm {
        let (x, y) = (p[0], p[1]);
        p[0] = c * x - s * y;
        p[1] = s * x + c * y;
    }
    let (sum, _) = contact_accuracy(&frames, &truth, &off, &cal);
    eprintln!("base layout 2 deg off: {sum:?}");
    assert_eq!(sum.missing, 0);
    assert!(sum.rms_mm <= 0.5 && sum.max_abs_mm <= 1.0, "{sum:?}");
}
