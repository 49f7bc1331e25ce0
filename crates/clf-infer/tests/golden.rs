//! The fixture bundle reproduces its golden cases through the whole cascade.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use clf_infer::preprocess::{fill_nan_linear, segment_mean};
use clf_infer::{Bundle, Cascade, CascadeConfig, Golden, MotorInput, MotorStatus, RegressorPolicy};

fn bundle_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bundle")
}

fn load() -> (Cascade, Golden) {
    let bundle = Bundle::load(bundle_dir()).unwrap();
    let golden = Golden::from_json(&bundle.golden_json).unwrap();
    (Cascade::new(bundle, CascadeConfig::default()), golden)
}

#[test]
fn every_golden_case_reproduces() {
    let (mut cascade, golden) = load();
    assert!(golden.cases.len() >= 8);
    assert!(golden.cases.iter().any(|c| c.expected.contact));
    assert!(golden.cases.iter().any(|c| !c.expected.contact));
    assert!(
        golden
            .cases
            .iter()
            .any(|c| c.strain.iter().any(Option::is_none))
    );
    let report = golden.verify(&mut cascade).unwrap();
    eprintln!("{report:?}");
    assert!(report.passed(), "{:#?}", report.failures);
    assert_eq!(report.cases, golden.cases.len());
}

#[test]
fn features_are_bit_identical_to_the_reference() {
    let (cascade, golden) = load();
    let p = &cascade.manifest().preprocessing;
    for case in &golden.cases {
        let (filled, _) = fill_nan_linear(&case.frame(), p.max_nan_fraction).unwrap();
        let f = segment_mean(&filled, p.gb_downsample_dim).unwrap();
        assert_eq!(f, case.expected.gb_features, "case {}", case.name);
    }
}

#[test]
fn regressor_runs_only_on_contact_by_default() {
    let (mut cascade, golden) = load();
    for case in &golden.cases {
        let est = cascade
            .estimate(&case.frame(), MotorInput::Measured(case.motor_mm))
            .unwrap();
        assert_eq!(est.contact, case.expected.contact, "case {}", case.name);
        assert_eq!(est.force_n.is_some(), est.contact, "case {}", case.name);
        if est.contact {
            let f = est.force_n.unwrap();
            assert!((f - case.expected.force_n).abs() < 1e-5);
            assert_eq!(est.tau.as_ref().unwrap().len(), 64);
        }
        assert_eq!(est.flags.motor, MotorStatus::Measured);
        let nan = case.strain.iter().filter(|v| v.is_none()).count();
        assert_eq!(est.flags.nan_gauges, nan);
    }
}

#[test]
fn motor_fallbacks_are_flagged_and_never_invent_a_position() {
    let (mut cascade, golden) = load();
    let case = golden.cases.iter().find(|c| c.expected.contact).unwrap();
    let frame = case.frame();

    let missing = cascade.estimate(&frame, MotorInput::Missing).unwrap();
    assert!(missing.contact && missing.flags.regressor_skipped);
    assert_eq!(missing.flags.motor, MotorStatus::Missing);
    assert!(missing.force_n.is_none() && missing.location_mm.is_none());
    assert!((missing.contact_probability - case.expected.contact_probability).abs() < 1e-9);

    let nan = cascade
        .estimate(&frame, MotorInput::Measured(f64::NAN))
        .unwrap();
    assert_eq!(nan.flags.motor, MotorStatus::Missing);
    assert!(nan.force_n.is_none());

    let fresh = cascade
        .estimate(
            &frame,
            MotorInput::LastKnown {
                position_mm: case.motor_mm,
                age_ns: 50_000_000,
            },
        )
        .unwrap();
    assert_eq!(fresh.flags.motor, MotorStatus::LastKnown);
    assert!((fresh.force_n.unwrap() - case.expected.force_n).abs() < 1e-5);

    let stale = cascade
        .estimate(
            &frame,
            MotorInput::LastKnown {
                position_mm: case.motor_mm,
                age_ns: 500_000_000,
            },
        )
        .unwrap();
    assert_eq!(stale.flags.motor, MotorStatus::Stale);
    assert!(stale.flags.regressor_skipped && stale.force_n.is_none());

    let assumed = cascade
        .estimate(&frame, MotorInput::Assumed(case.motor_mm))
        .unwrap();
    assert_eq!(assumed.flags.motor, MotorStatus::Assumed);
    assert!(assumed.force_n.is_some());
}

#[test]
fn bad_frames_are_typed_errors() {
    use clf_infer::{EstimateError, PreprocessError};
    let (mut cascade, _) = load();
    let short = vec![0.0f32; 200];
    match cascade.estimate(&short, MotorInput::Measured(1.0)) {
        Err(EstimateError::Preprocess(PreprocessError::FrameTooShort {
            got: 200,
            needed: 263,
            ..
        })) => {}
        other => panic!("{other:?}"),
    }
    let all_nan = vec![f32::NAN; 263];
    assert!(matches!(
        cascade.estimate(&all_nan, MotorInput::Measured(1.0)),
        Err(EstimateError::Preprocess(PreprocessError::AllNan {
            total: 263
        }))
    ));
    let mut holes = vec![10.0f32; 263];
    for v in holes.iter_mut().step_by(3) {
        *v = f32::NAN;
    }
    assert!(matches!(
        cascade.estimate(&holes, MotorInput::Measured(1.0)),
        Err(EstimateError::Preprocess(PreprocessError::TooManyNan {
            nan: 88,
            total: 263,
            allowed: 52,
            ..
        }))
    ));
    // a longer frame (fiber beyond the tip) is windowed, not refused
    let mut long = vec![5.0f32; 300];
    long[263..].fill(f32::NAN);
    assert!(cascade.estimate(&long, MotorInput::Measured(1.0)).is_ok());
}

#[test]
fn stream_checks() {
    use clf_infer::StreamMismatch;
    let (cascade, _) = load();
    assert!(cascade.check_stream(263, Some(0.65)).is_ok());
    assert!(cascade.check_stream(400, None).is_ok());
    assert_eq!(
        cascade.check_stream(262, Some(0.65)),
        Err(StreamMismatch::TooFewGauges {
            stream_gauges: 262,
            needed: 263,
            first_gauge: 0,
            gauge_count: 263
        })
    );
    assert!(matches!(
        cascade.check_stream(263, Some(0.5)),
        Err(StreamMismatch::Pitch { .. })
    ));
}

#[test]
fn always_policy_regresses_every_frame() {
    let (mut cascade, golden) = load();
    cascade.set_config(CascadeConfig {
        regressor: RegressorPolicy::Always,
        ..CascadeConfig::default()
    });
    for case in &golden.cases {
        let est = cascade
            .estimate(&case.frame(), MotorInput::Measured(case.motor_mm))
            .unwrap();
        assert!(est.force_n.is_some());
        assert!((est.location_mm.unwrap() - case.expected.location_mm).abs() < 1e-9);
    }
}

#[test]
fn estimate_line_has_the_documented_fields() {
    let (mut cascade, golden) = load();
    let case = golden.cases.iter().find(|c| c.expected.contact).unwrap();
    let est = cascade
        .estimate(&case.frame(), MotorInput::Measured(case.motor_mm))
        .unwrap();
    let line = clf_infer::EstimateLine::new(1_700_000_000_000_000_000, 42, 61_500, &est);
    let v: serde_json::Value =
        serde_json::from_str(&serde_json::to_string(&line).unwrap()).unwrap();
    assert_eq!(v["sequence"], 42);
    assert_eq!(v["latency_us"], 61.5);
    assert_eq!(v["motor"], "measured");
    assert_eq!(v["contact"], true);
    for key in [
        "time_ns",
        "contact_probability",
        "location_mm",
        "refined_location_mm",
        "force_n",
    ] {
        assert!(v[key].is_number(), "{key}: {}", v[key]);
    }
    let free = golden.cases.iter().find(|c| !c.expected.contact).unwrap();
    let est = cascade
        .estimate(&free.frame(), MotorInput::Measured(free.motor_mm))
        .unwrap();
    let v = serde_json::to_value(clf_infer::EstimateLine::new(0, 1, 1000, &est)).unwrap();
    assert!(v["force_n"].is_null() && v["location_mm"].is_null());
}

#[test]
fn cascade_can_move_to_another_thread() {
    fn is_send<T: Send>(_: &T) {}
    let (cascade, golden) = load();
    is_send(&cascade);
    let case = golden.cases[0].clone();
    let h = std::thread::spawn(move || {
        let mut c = cascade;
        c.estimate(&case.frame(), MotorInput::Measured(case.motor_mm))
            .map(|e| e.contact_probability)
            .ok()
    });
    assert!(h.join().unwrap().is_some());
}

/// The regressor planned for batches gives each frame the single-frame result (within
/// 1e-5 N), frames mixed as replay sends them: contact and free, regressed anyway or not,
/// motor missing, a bad frame, and a last batch shorter than the plan.
#[test]
fn batched_estimates_equal_frame_by_frame() {
    let (mut cascade, golden) = load();
    cascade.enable_batches(4).unwrap();
    assert_eq!(cascade.batch_size(), Some(4));
    let first = cascade.manifest().preprocessing.first_gauge;
    let mut frames: Vec<(Vec<f32>, MotorInput, bool)> = Vec::new();
    for (i, c) in golden.cases.iter().cycle().take(23).enumerate() {
        let mut f = vec![0.0f32; first];
        f.extend(c.frame().iter().map(|v| v + (i % 5) as f32 * 0.3));
        let motor = if i % 7 == 3 {
            MotorInput::Missing
        } else {
            MotorInput::Measured(c.motor_mm)
        };
        frames.push((f, motor, i % 3 == 0));
    }
    frames.insert(9, (vec![1.0; 3], MotorInput::Measured(0.0), true));
    let input: Vec<clf_infer::BatchFrame<'_>> = frames
        .iter()
        .map(|(f, m, anyway)| clf_infer::BatchFrame {
            data: f,
            motor: *m,
            regress_anyway: *anyway,
        })
        .collect();
    let mut out = Vec::new();
    cascade.estimate_batch(&input, &mut out);
    assert_eq!(out.len(), frames.len());
    let mut regressed = 0;
    for ((f, m, anyway), got) in frames.iter().zip(&out) {
        let want = cascade.estimate_with(f, *m, *anyway);
        match (got, want) {
            (Ok(a), Ok(b)) => {
                assert_eq!(a.contact_probability, b.contact_probability);
                assert_eq!((a.contact, a.flags), (b.contact, b.flags));
                assert_eq!(a.tau.is_some(), b.tau.is_some());
                if let (Some(x), Some(y)) = (&a.tau, &b.tau) {
                    regressed += 1;
                    let worst = x
                        .iter()
                        .zip(y)
                        .map(|(p, q)| (p - q).abs())
                        .fold(0.0, f32::max);
                    assert!(worst <= 1e-5, "{worst}");
                    assert_eq!(a.region, b.region);
                }
            }
            (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
            (a, b) => panic!("batched {a:?} vs single {b:?}"),
        }
    }
    assert!(regressed >= 10, "{regressed}");
    // Without a batch plan, the same call runs frame by frame.
    let (mut plain, _) = load();
    let mut out2 = Vec::new();
    plain.estimate_batch(&input, &mut out2);
    assert_eq!(out2.len(), out.len());
}
