//! Sensor, nuisance and batch-protocol behaviour of the rig model.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use rig_sim::{BatchOptions, Phase, Rig, RigParams, TestId, run_repetition};

fn test_id(s: &str) -> TestId {
    s.parse().unwrap()
}

#[test]
fn batch_runs_are_deterministic_for_a_seed_and_differ_between_seeds() {
    let opts = BatchOptions {
        markers: true,
        quality: true,
    };
    let run = |seed| {
        let mut rig = Rig::new(RigParams::default(), seed).unwrap();
        run_repetition(&mut rig, test_id("cc3"), 2, opts).unwrap()
    };
    let a = run(11);
    let b = run(11);
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
    let c = run(12);
    assert_ne!(a.last().unwrap().strain_ue, c.last().unwrap().strain_ue);
    // A repetition does not depend on what ran before it on the same rig.
    let mut rig = Rig::new(RigParams::default(), 11).unwrap();
    run_repetition(&mut rig, test_id("cv8"), 1, opts).unwrap();
    let d = run_repetition(&mut rig, test_id("cc3"), 2, opts).unwrap();
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&d).unwrap()
    );
}

#[test]
fn protocol_stops_after_the_stop_force_and_returns_home() {
    let mut rig = Rig::new(RigParams::default(), 5).unwrap();
    for test in ["cv2", "cc7"] {
        let frames = run_repetition(&mut rig, test_id(test), 1, BatchOptions::default()).unwrap();
        let phases: Vec<Phase> = frames.iter().map(|f| f.phase).collect();
        let first_stop = frames
            .iter()
            .position(|f| f.phase == Phase::Stopping)
            .unwrap();
        // The runner stops at the first gauge reading at the stop force: no frame before the
        // stop saw one; the first stopping frame holds that reading or one just after it (the
        // servo backs off to its newest polled position, 3 mN of noise).
        assert!(frames[..first_stop].iter().all(|f| f.gauge_force_n < 0.10));
        assert!(
            frames[first_stop].gauge_force_n >= 0.08,
            "{}",
            frames[first_stop].gauge_force_n
        );
        // Phase order: the runner's.
        let order = [
            Phase::Settling,
            Phase::Approach,
            Phase::Stopping,
            Phase::Returning,
        ];
        let mut last = 0;
        for p in &phases {
            let k = order.iter().position(|o| o == p).unwrap();
            assert!(k >= last, "phase went back");
            last = k;
        }
        // The settle before the approach lasts the protocol's 2 s (40 frames at 20 Hz).
        let settling = phases.iter().filter(|p| **p == Phase::Settling).count();
        assert!(
            (40..=41).contains(&settling),
            "{test}: {settling} settling frames"
        );
        // Run-on after the stop: the servo decelerates at its Profile Acceleration (0.01 mm
        // from 0.5 mm/s at 11.9 mm/s²) and holds the newest polled position.
        let stop_pos = frames[first_stop - 1].motor_mm;
        let max_true = frames.iter().map(|f| f.truth.travel_mm).fold(0.0, f64::max);
        eprintln!("{test}: stop at {stop_pos:.4} mm, furthest {max_true:.4} mm");
        assert!(
            max_true > stop_pos && max_true < stop_pos + 0.05,
            "{test}: run-on {}",
            max_true - stop_pos
        );
        // Back within the return tolerance.
        assert!(frames.last().unwrap().motor_mm.abs() <= 0.05);
        // Labels follow the gauge; the true force exists before the label turns on.
        for f in &frames {
            assert_eq!(f.contact, f.gauge_force_n >= 0.01);
            assert_eq!(f.strain_ue.len(), 263);
            assert_eq!(f.test_id, test_id(test));
        }
        // Before true contact the label is on only through gauge noise, rarely.
        let first_truth = frames.iter().position(|f| f.truth.in_contact).unwrap();
        let false_labels = frames[..first_truth].iter().filter(|f| f.contact).count();
        assert!(
            false_labels * 10 < first_truth,
            "{test}: {false_labels} labels before contact"
        );
        let contact_frames = frames[first_truth..first_stop]
            .iter()
            .filter(|f| f.contact)
            .count();
        // Approach frames at the protocol's 0.5 mm/s.
        let approach = phases.iter().filter(|p| **p == Phase::Approach).count();
        eprintln!(
            "{test}: {approach} approach frames, {contact_frames} labelled contact before the stop, {} frames",
            frames.len()
        );
        assert!(contact_frames > 20, "{test}: {contact_frames}");
        assert!(
            (150..=500).contains(&approach),
            "{test}: {approach} approach frames"
        );
        // Ticks follow the ball screw: 2 mm/rev, 4096 ticks/rev.
        let f = &frames[first_stop];
        assert_eq!(f.motor_ticks, (f.motor_mm / 2.0 * 4096.0).round() as i64);
    }
}

#[test]
fn ideal_free_bending_strain_is_delta_times_curvature() {
    let p = RigParams::ideal();
    let mut rig = Rig::new(p.clone(), 1).unwrap();
    rig.step(0.05, 4.0).unwrap();
    let mut e = Vec::new();
    rig.clean_strain(&mut e);
    let kappa = 4.0 / 5.5 / 170.0; // 1/mm, uniform moment over a harmonic-mean EI
    let expected = p.fiber.delta_mm * kappa * 1e6;
    let centres = &rig.layout().centres_mm;
    for (s, v) in centres.iter().zip(&e) {
        if *s > 0.5 && *s < 169.5 {
            assert!(
                (v - expected).abs() < 1e-6 * expected,
                "s {s}: {v} vs {expected}"
            );
        }
    }
    // The last gauge reaches past the tip (263 × 0.65 = 170.95 mm) and sees less bending.
    assert!(*e.last().unwrap() < 0.5 * expected);
}

#[test]
fn odisi_noise_has_the_configured_statistics() {
    let mut p = RigParams::ideal();
    p.odisi.enabled = true;
    p.odisi.white_ue = 3.0;
    p.odisi.outlier_prob = 0.01;
    p.odisi.dropout_prob = 0.005;
    let mut rig = Rig::new(p, 3).unwrap();
    rig.step(0.05, 3.0).unwrap();
    let mut clean = Vec::new();
    rig.clean_strain(&mut clean);
    let (mut sum2, mut n, mut outliers, mut nans, mut frames) =
        (0.0, 0usize, 0usize, 0usize, 0usize);
    let mut q_nan = Vec::new();
    let mut q_good = Vec::new();
    let (mut e, mut q) = (Vec::new(), Vec::new());
    for _ in 0..200 {
        let rep = rig.measured_strain(&mut e, &mut q);
        frames += 1;
        for ((v, c), qq) in e.iter().zip(&clean).zip(&q) {
            if v.is_nan() {
                nans += 1;
                q_nan.push(*qq);
            } else if (v - c).abs() > 40.0 {
                outliers += 1;
            } else {
                sum2 += (v - c) * (v - c);
                n += 1;
                q_good.push(*qq);
            }
        }
        assert_eq!(rep.dropouts, e.iter().filter(|v| v.is_nan()).count());
    }
    let sigma = (sum2 / n as f64).sqrt();
    assert!((sigma - 3.0).abs() < 0.15, "white noise {sigma}");
    let total = (frames * 263) as f64;
    let out_rate = outliers as f64 / total;
    let nan_rate = nans as f64 / total;
    assert!(
        (0.007..0.013).contains(&out_rate),
        "outlier rate {out_rate}"
    );
    assert!(
        (0.003..0.008).contains(&nan_rate),
        "dropout rate {nan_rate}"
    );
    let mean = |v: &[f32]| v.iter().map(|x| f64::from(*x)).sum::<f64>() / v.len() as f64;
    assert!(
        mean(&q_nan) < 0.5 * mean(&q_good),
        "quality falls on dropped gauges"
    );
}

#[test]
fn viscoelastic_relaxation_lowers_tension_at_constant_travel() {
    let mut p = RigParams::ideal();
    p.visco.enabled = true;
    let beta = p.visco.fraction;
    let mut rig = Rig::new(p, 1).unwrap();
    rig.step(0.001, 5.0).unwrap();
    let t0 = rig.truth().tension_n;
    for _ in 0..400 {
        rig.step(0.05, 5.0).unwrap();
    }
    let t_inf = rig.truth().tension_n;
    // Instantaneous stiffness EI/(1−β), long-term EI: tension relaxes by the factor (1−β).
    assert!(
        ((t_inf / t0) - (1.0 - beta)).abs() < 0.01,
        "relaxed ratio {}",
        t_inf / t0
    );
}

#[test]
fn tendon_friction_makes_pull_and_return_differ() {
    let mut p = RigParams::ideal();
    p.tendon.friction = 0.05;
    let mut rig = Rig::new(p, 1).unwrap();
    let mut travel = 0.0;
    let mut pull = 0.0;
    while travel < 6.0 {
        travel += 0.05;
        rig.step(0.05, travel).unwrap();
        if (travel - 4.0).abs() < 1e-9 {
            pull = rig.truth().tension_n;
        }
    }
    while travel > 4.0 + 1e-9 {
        travel -= 0.05;
        rig.step(0.05, travel).unwrap();
    }
    let ret = rig.truth().tension_n;
    // Capstan law: the motor-side tension differs by exp(μ·θ_tip) between pull and return.
    let ratio = (0.05 * 4.0 / 5.5_f64).exp();
    assert!(
        ((pull / ret) / ratio - 1.0).abs() < 0.01,
        "pull {pull} N vs return {ret} N, expected ratio {ratio}"
    );
}

#[test]
fn markers_follow_the_backbone_and_the_mount() {
    let mut p = RigParams::ideal();
    p.markers.world_yaw_deg = 0.0;
    p.markers.world_origin_mm = [0.0, 0.0, 0.0];
    let mut rig = Rig::new(p.clone(), 1).unwrap();
    rig.set_test(Some(test_id("cv5"))).unwrap();
    rig.start_run(1).unwrap();
    rig.step(0.05, 2.0).unwrap();
    let m = rig.markers();
    let names: Vec<&str> = m.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names.len(), 15);
    assert_eq!(&names[..4], &["base_1", "base_2", "base_3", "cm_1"]);
    assert_eq!(names[11], "cm_9");
    assert_eq!(names[14], "mount_3");
    let cm9 = m[11].position_mm;
    let tip = rig
        .equilibrium()
        .shape
        .point_at(0.17, rig.rod().cell_length());
    assert!((cm9[0] - tip[0] * 1e3).abs() < 1e-9 && (cm9[1] - tip[1] * 1e3).abs() < 1e-9);
    assert!((cm9[2] - p.markers.height_mm).abs() < 1e-12);
    // With noise and occlusion on, occluded markers are NaN and flagged.
    let mut p = RigParams::default();
    p.markers.occlusion_prob = 0.2;
    let mut rig = Rig::new(p, 2).unwrap();
    let mut occluded = 0;
    for _ in 0..50 {
        for mk in rig.markers() {
            if mk.occluded {
                occluded += 1;
                assert!(mk.position_mm[0].is_nan());
            }
        }
    }
    assert!(occluded > 50);
}

#[test]
fn moving_the_obstacle_changes_where_contact_happens() {
    let mut rig = Rig::new(RigParams::ideal(), 1).unwrap();
    let mut s = Vec::new();
    for test in ["cv2", "cv7"] {
        rig.set_test(Some(test_id(test))).unwrap();
        rig.start_run(1).unwrap();
        let mut travel = 0.0;
        while !rig.truth().in_contact {
            travel += 0.05;
            rig.step(0.05, travel).unwrap();
        }
        s.push(rig.truth().s_c_mm);
        assert_eq!(
            rig.truth().design_s_mm,
            if test == "cv2" { 40.0 } else { 140.0 }
        );
    }
    assert!(
        (s[0] - 40.0).abs() < 1.0 && (s[1] - 140.0).abs() < 1.0,
        "{s:?}"
    );
    rig.set_test(None).unwrap();
    rig.step(0.05, 12.0).unwrap();
    assert!(!rig.truth().in_contact);
}

#[test]
fn marker_frames_label_with_the_mocap_crate_at_the_true_contact() {
    let mut p = RigParams::default();
    p.markers.occlusion_prob = 0.0;
    let mut rig = Rig::new(p, 4).unwrap();
    rig.set_test(Some(test_id("cc5"))).unwrap();
    rig.start_run(1).unwrap();
    let mut travel = 0.0;
    while rig.truth().axial_force_n < 0.05 {
        travel += 0.05;
        rig.step(0.05, travel).unwrap();
    }
    let frame = rig.marker_frame(7, 123);
    assert_eq!(frame.markers.len(), 15);
    let label = mocap::label_frame(
        &frame,
        &mocap::LabelConfig::default(),
        &mocap::ProbeCalibration::default(),
    )
    .unwrap();
    let s = label.location_mm().expect("a valid location");
    let truth = rig.truth().s_c_mm;
    assert!((s - truth).abs() < 1.5, "mocap {s} mm vs truth {truth} mm");
}
