//! Probe calibration from a recorded touch and from a touch at a known arc length.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::*;
use mocap::{
    LabelConfig, MarkerFrame, MocapError, ProbeCalibration, ProbeSide, calibrate_probe_at_arc,
    calibrate_probe_from_pointer, label_frame, mount_layout_from_frame,
};

/// Frames of one test id's contact phase (onset to 0.1 N), `reps` noise repetitions.
fn touch_frames(
    name: &str,
    steps: usize,
    reps: usize,
    seed: u64,
) -> (Vec<MarkerFrame>, Vec<f64>, [f64; 2]) {
    let config = LabelConfig::default();
    let cal = ProbeCalibration::default();
    let t = test_ids().into_iter().find(|t| t.name == name).unwrap();
    let sc = scenario(&t, &config, steps);
    let mut rng = Rng::new(seed);
    let mut frames = Vec::new();
    let mut truth = Vec::new();
    for _ in 0..reps {
        for (_, s) in &sc.shapes {
            let n = frames.len() as u64;
            frames.push(make_frame(
                &config,
                &cal,
                s,
                sc.probe_centre,
                sc.gauge_dir,
                &mut rng,
                n,
                &[],
            ));
            truth.push(s.s_c);
        }
    }
    (frames, truth, sc.probe_centre)
}

/// Probe centre in the base frame implied by a calibration, averaged over frames.
fn centre_in_base(frames: &[MarkerFrame], cal: &ProbeCalibration) -> [f64; 2] {
    let config = LabelConfig::default();
    let mut c = [0.0; 2];
    for f in frames {
        let l = label_frame(f, &config, cal).unwrap();
        c[0] += l.contact.probe_centre_mm[0] / frames.len() as f64;
        c[1] += l.contact.probe_centre_mm[1] / frames.len() as f64;
    }
    c
}

#[test]
fn pointer_touch_recovers_the_probe_centre() {
    let config = LabelConfig::default();
    for (name, seed) in [("cv6", 1u64), ("cc3", 2)] {
        let (mut frames, truth, c_true) = touch_frames(name, 2, 10, seed);
        // A pointer marker held on the probe axis 15 mm above the bending plane, seen with the
        // same 0.1 mm noise, in the world frame.
        let (rw, tw) = world_from_base();
        let mut rng = Rng::new(seed + 50);
        for f in &mut frames {
            let q = rw * nalgebra::Vector3::new(c_true[0], c_true[1], 15.0) + tw;
            f.markers.push(mocap::Marker::new(
                "pointer",
                [
                    q.x + SIGMA_MM * rng.normal(),
                    q.y + SIGMA_MM * rng.normal(),
                    q.z + SIGMA_MM * rng.normal(),
                ],
            ));
        }
        frames[3].markers.retain(|m| m.name != "pointer");
        let layout = mount_layout_from_frame(&frames[0]).unwrap();
        let pc =
            calibrate_probe_from_pointer(&frames, "pointer", 15.0, &layout, &config, 0.5).unwrap();
        assert_eq!(pc.frames_used, 19);
        assert_eq!(pc.frames_skipped, 1);
        let c = centre_in_base(&frames, &pc.calibration);
        let err = ((c[0] - c_true[0]).powi(2) + (c[1] - c_true[1]).powi(2)).sqrt();
        eprintln!(
            "{name}: pointer calibration centre error {err:.3} mm, scatter {:.3} mm",
            pc.rms_scatter_mm
        );
        assert!(err < 0.2, "{name}: {err}");
        let (s, _) = contact_accuracy(&frames, &truth, &config, &pc.calibration);
        assert_eq!(s.missing, 0);
        assert!(s.rms_mm <= 0.5, "{s:?}");
    }
}

#[test]
fn touch_at_known_arc_length() {
    let config = LabelConfig::default();
    for (name, side) in [("cv4", ProbeSide::Left), ("cc7", ProbeSide::Right)] {
        let (frames, truth, c_true) = touch_frames(name, 2, 1, 9);
        // frame 0 is the onset: the body touches the probe at the jig location
        let layout = ProbeCalibration::default().mount_layout_mm;
        let cal = calibrate_probe_at_arc(&frames[0], truth[0], side, &layout, &config).unwrap();
        let c = centre_in_base(&frames[..1], &cal);
        let err = ((c[0] - c_true[0]).powi(2) + (c[1] - c_true[1]).powi(2)).sqrt();
        assert!(err < 0.5, "{name}: {err}");
    }
    let (frames, _, _) = touch_frames("cv4", 2, 1, 9);
    let layout = ProbeCalibration::default().mount_layout_mm;
    assert!(matches!(
        calibrate_probe_at_arc(&frames[0], 171.0, ProbeSide::Left, &layout, &config),
        Err(MocapError::ArcLengthOutOfRange { .. })
    ));
}

#[test]
fn pointer_calibration_refuses_bad_recordings() {
    let config = LabelConfig::default();
    let (frames, _, _) = touch_frames("cv5", 2, 5, 4);
    let layout = mount_layout_from_frame(&frames[0]).unwrap();
    // no pointer marker at all
    assert!(matches!(
        calibrate_probe_from_pointer(&frames, "pointer", 0.0, &layout, &config, 0.5),
        Err(MocapError::NotEnoughTouchFrames {
            usable: 0,
            given: 10,
            ..
        })
    ));
    // a pointer that wanders (not held on the probe): scatter above the limit
    let mut wandering = frames.clone();
    for (i, f) in wandering.iter_mut().enumerate() {
        let p = f.get("mount_1").unwrap().position_mm;
        f.markers.push(mocap::Marker::new(
            "pointer",
            [p[0] + 3.0 * i as f64, p[1], p[2]],
        ));
    }
    assert!(matches!(
        calibrate_probe_from_pointer(&wandering, "pointer", 0.0, &layout, &config, 0.5),
        Err(MocapError::CalibrationResidual { .. })
    ));
}
