//! Cross-check against the virtual rig's own truth (crates/rig-sim): the markers rig-sim
//! publishes, labelled by this crate, against rig-sim's true rolling contact point.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::contact_accuracy;
use mocap::{LabelConfig, Marker, MarkerFrame, ProbeCalibration, Severity};
use rig_sim::{BatchOptions, Rig, RigParams, TestId, run_repetition};

/// Contact frames (every fourth one) of repetition 1 of each test id, as marker frames plus
/// the true contact arc length, one entry per test id.
fn virtual_rig_runs(noise_mm: f64) -> Vec<(Vec<MarkerFrame>, Vec<f64>)> {
    let mut p = RigParams::default();
    p.markers.noise_mm = noise_mm;
    p.markers.occlusion_prob = 0.0;
    let mut runs = Vec::new();
    for test in TestId::all() {
        let mut rig = Rig::new(p.clone(), 7).unwrap();
        let opts = BatchOptions {
            markers: true,
            quality: false,
        };
        let run = run_repetition(&mut rig, test, 1, opts).unwrap();
        let mut frames = Vec::new();
        let mut truth = Vec::new();
        for f in run.iter().filter(|f| f.truth.in_contact).step_by(4) {
            let markers = f
                .markers
                .as_ref()
                .unwrap()
                .iter()
                .map(|m| Marker {
                    name: m.name.clone(),
                    position_mm: m.position_mm,
                    occluded: m.occluded,
                })
                .collect();
            frames.push(MarkerFrame {
                frame: u64::from(f.index),
                host_time_ns: (f.time_s * 1e9) as u64,
                markers,
            });
            truth.push(f.truth.s_c_mm);
        }
        runs.push((frames, truth));
    }
    runs
}

#[test]
fn virtual_rig_contact_arc_length() {
    let config = LabelConfig::default();
    let cal = ProbeCalibration::default();
    let runs = virtual_rig_runs(0.1);
    let frames: Vec<MarkerFrame> = runs.iter().flat_map(|r| r.0.clone()).collect();
    let truth: Vec<f64> = runs.iter().flat_map(|r| r.1.clone()).collect();

    let (s, _) = contact_accuracy(&frames, &truth, &config, &cal);
    eprintln!("virtual rig, all markers: {s:?}");
    assert_eq!(s.missing, 0);
    assert!(s.rms_mm <= 0.5 && s.max_abs_mm <= 1.0, "{s:?}");

    let mut one = frames.clone();
    for (k, f) in one.iter_mut().enumerate() {
        let name = format!("cm_{}", k % 9 + 1);
        f.markers
            .iter_mut()
            .find(|m| m.name == name)
            .unwrap()
            .occluded = true;
    }
    let (s, labels) = contact_accuracy(&one, &truth, &config, &cal);
    eprintln!("virtual rig, one backbone marker occluded: {s:?}");
    // A frame may be flagged (never silently wrong): with `cm_9` occluded and the contact a
    // few mm from the tip, the extrapolated surface can miss the probe by more than 1.5 mm.
    for l in &labels {
        let l = l.as_ref().unwrap();
        assert!(l.is_valid() || l.flags.iter().any(|f| f.severity() == Severity::Invalid));
    }
    assert!(s.missing * 100 <= frames.len(), "{s:?}");
    assert!(s.rms_mm <= 1.0, "{s:?}");

    // Against a static setup: base and gauge averaged over each run.
    let mut est = Vec::new();
    for (f, _) in &runs {
        let (_, l) = mocap::relabel_static(f, &config, &cal, 0.5).unwrap();
        est.extend(l.iter().map(|l| l.as_ref().unwrap().location_mm()));
    }
    let s = mocap::compare_locations(&est, &truth).unwrap();
    eprintln!("virtual rig, static setup: {s:?}");
    assert_eq!(s.missing, 0);
    assert!(s.rms_mm <= 0.25, "{s:?}");
}
