//! Bad input: every refusal is a typed error, every doubtful label is flagged.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::*;
use mocap::{
    Flag, LabelConfig, Marker, MarkerFrame, MocapError, ProbeCalibration, RigidBody, Severity,
    label_frame, reconstruct_backbone, relabel,
};

fn clean_frame(
    name: &str,
    force_index: usize,
) -> (MarkerFrame, f64, LabelConfig, ProbeCalibration) {
    let config = LabelConfig::default();
    let cal = ProbeCalibration::default();
    let t = test_ids().into_iter().find(|t| t.name == name).unwrap();
    let sc = scenario(&t, &config, 6);
    let (_, shape) = sc.shapes[force_index];
    let mut rng = Rng::new(7);
    let f = make_frame(
        &config,
        &cal,
        &shape,
        sc.probe_centre,
        sc.gauge_dir,
        &mut rng,
        3,
        &[],
    );
    (f, shape.s_c, config, cal)
}

fn marker_mut<'a>(f: &'a mut MarkerFrame, name: &str) -> &'a mut Marker {
    f.markers.iter_mut().find(|m| m.name == name).unwrap()
}

#[test]
fn clean_frame_is_valid() {
    let (f, truth, config, cal) = clean_frame("cv5", 3);
    let l = label_frame(&f, &config, &cal).unwrap();
    assert!(l.is_valid(), "{:?}", l.flags);
    assert!((l.location_mm().unwrap() - truth).abs() < 1.0);
    assert!(l.contact.gap_mm.abs() < 0.5);
}

#[test]
fn missing_base_marker_is_an_error() {
    let (mut f, _, config, cal) = clean_frame("cv5", 3);
    *marker_mut(&mut f, "base_2") = Marker::occluded("base_2");
    let e = label_frame(&f, &config, &cal).unwrap_err();
    assert!(
        matches!(e, MocapError::MissingMarker { ref name } if name == "base_2"),
        "{e}"
    );
    f.markers.retain(|m| m.name != "base_2");
    assert!(matches!(
        label_frame(&f, &config, &cal),
        Err(MocapError::MissingMarker { .. })
    ));
}

#[test]
fn nan_mount_marker_is_an_error() {
    let (mut f, _, config, cal) = clean_frame("cc3", 2);
    marker_mut(&mut f, "mount_3").position_mm[1] = f64::NAN;
    let e = label_frame(&f, &config, &cal).unwrap_err();
    assert!(
        matches!(e, MocapError::NonFinitePosition { ref name, .. } if name == "mount_3"),
        "{e}"
    );
    // The backbone alone can still be reconstructed.
    assert!(reconstruct_backbone(&f, &config).is_ok());
}

#[test]
fn occluded_mount_marker_is_an_error() {
    let (mut f, _, config, cal) = clean_frame("cc3", 2);
    marker_mut(&mut f, "mount_1").occluded = true;
    assert!(matches!(
        label_frame(&f, &config, &cal),
        Err(MocapError::MissingMarker { ref name }) if name == "mount_1"
    ));
}

#[test]
fn non_rigid_mount_is_an_error_with_the_numbers() {
    let (mut f, _, config, cal) = clean_frame("cv2", 4);
    marker_mut(&mut f, "mount_2").position_mm[0] += 3.0;
    let e = label_frame(&f, &config, &cal).unwrap_err();
    match &e {
        MocapError::NonRigid {
            body,
            expected_mm,
            measured_mm,
            tolerance_mm,
            ..
        } => {
            assert_eq!(*body, RigidBody::Mount);
            assert!((expected_mm - measured_mm).abs() > *tolerance_mm);
        }
        other => panic!("{other}"),
    }
    let msg = e.to_string();
    assert!(
        msg.contains("gauge mount is not rigid") && msg.contains("tolerance 1.000 mm"),
        "{msg}"
    );
}

#[test]
fn non_rigid_base_is_an_error() {
    let (mut f, _, config, cal) = clean_frame("cv2", 4);
    // Distances only see a displacement along an edge: move base_3 away from base_1.
    let p1 = f.get("base_1").unwrap().position_mm;
    let m3 = marker_mut(&mut f, "base_3");
    let d: Vec<f64> = (0..3).map(|k| m3.position_mm[k] - p1[k]).collect();
    let n = d.iter().map(|v| v * v).sum::<f64>().sqrt();
    for (p, dk) in m3.position_mm.iter_mut().zip(&d) {
        *p += 2.5 * dk / n;
    }
    assert!(matches!(
        label_frame(&f, &config, &cal),
        Err(MocapError::NonRigid {
            body: RigidBody::Base,
            ..
        })
    ));
}

#[test]
fn three_occluded_backbone_markers_are_refused() {
    let (mut f, _, config, cal) = clean_frame("cv7", 5);
    for n in ["cm_2", "cm_5", "cm_8"] {
        marker_mut(&mut f, n).occluded = true;
    }
    let e = label_frame(&f, &config, &cal).unwrap_err();
    assert!(
        matches!(e, MocapError::TooFewBackboneMarkers { present: 6, required: 7, ref missing } if missing.len() == 3),
        "{e}"
    );
}

#[test]
fn nan_backbone_marker_is_flagged_and_worked_around() {
    let (mut f, truth, config, cal) = clean_frame("cv7", 5);
    marker_mut(&mut f, "cm_4").position_mm[2] = f64::INFINITY;
    let l = label_frame(&f, &config, &cal).unwrap();
    assert!(l.flags.contains(&Flag::NonFiniteMarker {
        name: "cm_4".into()
    }));
    assert!(l.flags.contains(&Flag::BackboneMarkerMissing {
        name: "cm_4".into()
    }));
    assert_eq!(l.backbone_markers_used, 8);
    assert!((l.location_mm().unwrap() - truth).abs() < 1.0);
}

#[test]
fn duplicate_marker_is_an_error() {
    let (mut f, _, config, cal) = clean_frame("cv1", 1);
    let dup = f.get("cm_3").unwrap().clone();
    f.markers.push(dup);
    assert!(matches!(
        label_frame(&f, &config, &cal),
        Err(MocapError::DuplicateMarker { ref name, count: 2 }) if name == "cm_3"
    ));
}

#[test]
fn probe_far_from_the_body_is_flagged_invalid() {
    let (f, _, config, mut cal) = clean_frame("cc6", 3);
    // 20 mm back along the gauge axis: away from the body.
    cal.probe_centre_mm[0] += 20.0;
    let l = label_frame(&f, &config, &cal).unwrap();
    assert!(
        l.flags
            .iter()
            .any(|x| matches!(x, Flag::ProbeFar { gap_mm, .. } if *gap_mm > 15.0)),
        "{:?}",
        l.flags
    );
    assert_eq!(l.location_mm(), None);
    // Hundreds of mm away (wrong subject or mount): still flagged, never a label.
    cal.probe_centre_mm = [-500.0, 300.0, 0.0];
    let l = label_frame(&f, &config, &cal).unwrap();
    assert_eq!(l.location_mm(), None);
    assert!(l.flags.iter().any(|x| x.severity() == Severity::Invalid));
}

#[test]
fn probe_inside_the_body_is_flagged_invalid() {
    let (f, _, config, mut cal) = clean_frame("cc6", 3);
    cal.probe_centre_mm[0] -= 5.0;
    let l = label_frame(&f, &config, &cal).unwrap();
    assert!(
        l.flags
            .iter()
            .any(|x| matches!(x, Flag::ProbePenetrates { gap_mm, .. } if *gap_mm < -4.0)),
        "{:?}",
        l.flags
    );
    assert_eq!(l.location_mm(), None);
}

#[test]
fn probe_out_of_the_bending_plane_is_flagged_invalid() {
    let (f, _, config, mut cal) = clean_frame("cv4", 3);
    cal.probe_centre_mm[2] += 12.0;
    let l = label_frame(&f, &config, &cal).unwrap();
    assert!(
        l.flags
            .iter()
            .any(|x| matches!(x, Flag::ProbeOutOfPlane { .. })),
        "{:?}",
        l.flags
    );
    assert_eq!(l.location_mm(), None);
}

#[test]
fn probe_beyond_the_tip_is_flagged_invalid() {
    let (f, _, config, cal) = clean_frame("cv4", 3);
    let fit = reconstruct_backbone(&f, &config).unwrap();
    let tip = fit.point_mm(170.0);
    let th = fit.angle_rad(170.0);
    let c = [tip[0] + 9.5 * th.cos(), tip[1] + 9.5 * th.sin(), 0.0];
    let (contact, flags) = mocap::locate_contact(&fit, c, &config);
    assert!((contact.s_mm - 170.0).abs() < 1e-6);
    assert!(
        flags.iter().any(|x| matches!(x, Flag::ContactAtEnd { .. })),
        "{flags:?}"
    );
    let _ = cal;
}

/// A label swap makes a shape no smooth curve fits: refused or flagged, never labelled.
fn assert_not_labelled(r: Result<mocap::FrameLabel, MocapError>) {
    match r {
        Err(MocapError::FitDidNotConverge { rms_mm, .. }) => assert!(rms_mm > 1.0),
        Ok(l) => {
            assert!(
                l.flags
                    .iter()
                    .any(|x| matches!(x, Flag::BackboneFitPoor { .. })),
                "{:?}",
                l.flags
            );
            assert_eq!(l.location_mm(), None);
        }
        Err(e) => panic!("unexpected error {e}"),
    }
}

#[test]
fn swapped_backbone_labels_are_never_labelled() {
    for (a, b) in [("cm_3", "cm_6"), ("cm_4", "cm_5"), ("cm_8", "cm_9")] {
        let (mut f, _, config, cal) = clean_frame("cv8", 5);
        let pa = f.get(a).unwrap().position_mm;
        let pb = f.get(b).unwrap().position_mm;
        marker_mut(&mut f, a).position_mm = pb;
        marker_mut(&mut f, b).position_mm = pa;
        assert_not_labelled(label_frame(&f, &config, &cal));
    }
}

#[test]
fn wrong_marker_height_is_flagged_out_of_plane() {
    let (f, _, mut config, cal) = clean_frame("cv3", 2);
    config.geometry.marker_height_mm = 20.0;
    let l = label_frame(&f, &config, &cal).unwrap();
    assert!(
        l.flags
            .iter()
            .any(|x| matches!(x, Flag::BackboneOutOfPlane { rms_mm, .. } if *rms_mm > 7.0)),
        "{:?}",
        l.flags
    );
    assert_eq!(l.location_mm(), None);
}

#[test]
fn invalid_configuration_is_an_error() {
    let (f, _, mut config, cal) = clean_frame("cv3", 2);
    config.geometry.backbone_arc_mm.swap(2, 3);
    assert!(matches!(
        label_frame(&f, &config, &cal),
        Err(MocapError::InvalidConfig {
            field: "backbone_arc_mm",
            ..
        })
    ));
    let (f, _, mut config, _) = clean_frame("cv3", 2);
    config.tolerances.min_backbone_markers = 10;
    assert!(matches!(
        label_frame(&f, &config, &ProbeCalibration::default()),
        Err(MocapError::InvalidConfig {
            field: "tolerances.min_backbone_markers",
            ..
        })
    ));
    let (f, _, config, mut cal) = clean_frame("cv3", 2);
    cal.probe_centre_mm[1] = f64::NAN;
    assert!(matches!(
        label_frame(&f, &config, &cal),
        Err(MocapError::InvalidConfig { .. })
    ));
    cal.mount_layout_mm = [[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]];
    cal.probe_centre_mm = [80.0, 0.0, 0.0];
    assert!(matches!(
        label_frame(&f, &config, &cal),
        Err(MocapError::DegenerateTriangle {
            body: RigidBody::Mount,
            ..
        })
    ));
}

#[test]
fn relabel_with_another_calibration() {
    let config = LabelConfig::default();
    let cal = ProbeCalibration::default();
    let t = &test_ids()[5];
    let sc = scenario(t, &config, 6);
    let mut rng = Rng::new(11);
    let frames: Vec<MarkerFrame> = sc
        .shapes
        .iter()
        .enumerate()
        .map(|(i, (_, s))| {
            make_frame(
                &config,
                &cal,
                s,
                sc.probe_centre,
                sc.gauge_dir,
                &mut rng,
                i as u64,
                &[],
            )
        })
        .collect();
    let a = relabel(&frames, &config, &cal);
    // The probe centre moved 1 mm along mount y (sideways across the gauge axis).
    let mut moved = cal.clone();
    moved.probe_centre_mm[1] += 1.0;
    let b = relabel(&frames, &config, &moved);
    assert_eq!(a.len(), frames.len());
    assert_eq!(b.len(), frames.len());
    for (x, y) in a.iter().zip(&b) {
        let (x, y) = (x.as_ref().unwrap(), y.as_ref().unwrap());
        assert_eq!(x.frame, y.frame);
        let d = (x.contact.s_mm - y.contact.s_mm).abs();
        assert!(d > 0.3 && d < 2.0, "{d}");
    }
}

#[test]
fn a_mount_bumped_during_the_run_is_an_error() {
    let config = LabelConfig::default();
    let cal = ProbeCalibration::default();
    let t = &test_ids()[2];
    let sc = scenario(t, &config, 6);
    let mut rng = Rng::new(21);
    let mut frames: Vec<MarkerFrame> = sc
        .shapes
        .iter()
        .enumerate()
        .map(|(i, (_, s))| {
            make_frame(
                &config,
                &cal,
                s,
                sc.probe_centre,
                sc.gauge_dir,
                &mut rng,
                i as u64,
                &[],
            )
        })
        .collect();
    assert!(mocap::estimate_static_setup(&frames, &config, &cal, 0.5).is_ok());
    for f in frames.iter_mut().skip(3) {
        for m in f
            .markers
            .iter_mut()
            .filter(|m| m.name.starts_with("mount_"))
        {
            m.position_mm[1] += 2.0;
        }
    }
    assert!(matches!(
        mocap::estimate_static_setup(&frames, &config, &cal, 0.5),
        Err(MocapError::SetupMoved {
            body: RigidBody::Mount,
            ..
        })
    ));
}

#[test]
fn static_setup_survives_occluded_base_and_mount_markers() {
    let config = LabelConfig::default();
    let cal = ProbeCalibration::default();
    let t = &test_ids()[12];
    let sc = scenario(t, &config, 11);
    let mut rng = Rng::new(31);
    let mut frames: Vec<MarkerFrame> = sc
        .shapes
        .iter()
        .enumerate()
        .map(|(i, (_, s))| {
            make_frame(
                &config,
                &cal,
                s,
                sc.probe_centre,
                sc.gauge_dir,
                &mut rng,
                i as u64,
                &[],
            )
        })
        .collect();
    let truth: Vec<f64> = sc.shapes.iter().map(|(_, s)| s.s_c).collect();
    marker_mut(&mut frames[2], "mount_2").occluded = true;
    marker_mut(&mut frames[5], "base_1").occluded = true;
    marker_mut(&mut frames[7], "mount_3").position_mm = [f64::NAN; 3];
    // per frame: those three frames are refused
    let per_frame = relabel(&frames, &config, &cal);
    assert_eq!(per_frame.iter().filter(|r| r.is_err()).count(), 3);
    // static: the poses come from the other frames, every frame is labelled
    let (setup, labels) = mocap::relabel_static(&frames, &config, &cal, 0.5).unwrap();
    assert_eq!(setup.base_frames, 10);
    assert_eq!(setup.mount_frames, 9);
    for (l, s) in labels.iter().zip(&truth) {
        let est = l.as_ref().unwrap().location_mm().unwrap();
        assert!((est - s).abs() < 1.0, "{est} vs {s}");
    }
}
