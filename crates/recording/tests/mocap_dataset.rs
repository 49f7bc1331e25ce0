#![allow(clippy::unwrap_used, clippy::expect_used)]
//! Contact locations from motion-capture markers (mocap crate) against the truth topic.

use recording::synth::{SynthConfig, SynthRig, write_any};
use recording::*;

/// Markers of a straight manipulator touching the probe at `s_c` (or with the probe 10 mm
/// away when there is no contact), as the mocap crate's own generator places them.
fn markers(t: u64, frame: u64, contact: bool, s_c: f64) -> Markers {
    let config = mocap::LabelConfig::default();
    let cal = mocap::ProbeCalibration::default();
    let g = &config.geometry;
    let backbone: Vec<[f64; 2]> = g.backbone_arc_mm.iter().map(|s| [*s, 0.0]).collect();
    let s = if s_c.is_finite() { s_c } else { 100.0 };
    let gap = if contact { 0.0 } else { 10.0 };
    let centre = [s, g.body_radius_mm + g.probe_radius_mm + gap];
    let mount = mocap::mount_pose_for_probe(centre, [0.0, 1.0], &cal);
    let m = mocap::synthesize_markers(&config, &cal, &mocap::Pose::identity(), &backbone, &mount)
        .unwrap();
    Markers::from(&mocap::MarkerFrame {
        frame,
        host_time_ns: t,
        markers: m,
    })
}

#[test]
fn mocap_locations_match_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mocap.mcap");
    let mut w = RecordingWriter::create(&path, &RecordingInfo::default(), WriterOptions::default())
        .unwrap();
    let mut last_truth = (false, f64::NAN);
    for m in SynthRig::new(SynthConfig {
        duration_s: 6.0,
        strain_hz: 100.0,
        cycle_s: 3.0,
        ..Default::default()
    }) {
        match &m {
            AnyMessage::ContactTruth(t) => {
                last_truth = (t.contact, t.location_mm);
                write_any(&mut w, &m).unwrap();
            }
            // The synthetic marker frames are replaced by ones the mocap crate can label.
            AnyMessage::Markers(k) => {
                w.write(&markers(
                    k.host_time_ns,
                    k.frame,
                    last_truth.0,
                    last_truth.1,
                ))
                .unwrap();
            }
            _ => write_any(&mut w, &m).unwrap(),
        }
    }
    w.finish().unwrap();
    let truth = build_dataset(&[&path], DatasetOptions::default(), Box::new(TruthLocation))
        .unwrap()
        .into_result()
        .unwrap();
    let mocap = build_dataset(
        &[&path],
        DatasetOptions::default(),
        Box::new(MocapLocation::default()),
    )
    .unwrap()
    .into_result()
    .unwrap();
    assert_eq!(truth.len(), mocap.len());
    assert_eq!(truth.contact, mocap.contact);
    let mut compared = 0;
    for i in 0..truth.len() {
        if truth.contact[i] && truth.location_mm[i].is_finite() && mocap.location_mm[i].is_finite()
        {
            assert!(
                (truth.location_mm[i] - mocap.location_mm[i]).abs() < 0.5,
                "sample {i}"
            );
            compared += 1;
        }
    }
    assert!(compared > 10, "{compared} samples compared");
}
