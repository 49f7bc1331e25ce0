//! Vicon Nexus Trajectories CSV: round trip, the committed fixture, and malformed files.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::path::PathBuf;

use common::*;
use mocap::{
    Flag, LabelConfig, Marker, MarkerFrame, MocapError, ProbeCalibration, label_frame,
    parse_nexus_csv, write_nexus_csv,
};

const FIXTURE: &str = "nexus_trajectories_cv5.csv";
const FIXTURE_RATE_HZ: f64 = 100.0;
const FIXTURE_START_NS: u64 = 1_700_000_000_000_000_000;

fn fixture_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/mocap")
        .join(FIXTURE)
}

/// The fixture's frames and true contact arc lengths: test id cv5, 12 force levels from onset
/// to 0.1 N, 0.1 mm noise, positions rounded to 1e-4 mm as Nexus prints them, `cm_4`
/// occluded on frame 105 and `cm_9` on frame 108.
fn fixture_frames() -> (Vec<MarkerFrame>, Vec<f64>) {
    let config = LabelConfig::default();
    let cal = ProbeCalibration::default();
    let t = test_ids().into_iter().find(|t| t.name == "cv5").unwrap();
    let sc = scenario(&t, &config, 12);
    let mut rng = Rng::new(2026);
    let mut frames = Vec::new();
    let mut truth = Vec::new();
    for (i, (_, shape)) in sc.shapes.iter().enumerate() {
        let frame_no = 100 + i as u64;
        let occlude: &[usize] = match frame_no {
            105 => &[3],
            108 => &[8],
            _ => &[],
        };
        let mut f = make_frame(
            &config,
            &cal,
            shape,
            sc.probe_centre,
            sc.gauge_dir,
            &mut rng,
            frame_no,
            occlude,
        );
        for m in &mut f.markers {
            for v in &mut m.position_mm {
                *v = (*v * 1e4).round() / 1e4;
            }
        }
        frames.push(f);
        truth.push(shape.s_c);
    }
    (frames, truth)
}

fn fixture_text() -> String {
    let (frames, _) = fixture_frames();
    let mut out = Vec::new();
    write_nexus_csv(&mut out, &frames, "clf_rig", FIXTURE_RATE_HZ).unwrap();
    String::from_utf8(out).unwrap()
}

/// Regenerate with `MOCAP_REGENERATE_FIXTURES=1 cargo test -p mocap --test vicon_csv`.
#[test]
fn fixture_is_what_the_generator_writes() {
    let generated = fixture_text();
    let path = fixture_path();
    if std::env::var_os("MOCAP_REGENERATE_FIXTURES").is_some() {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        // write then rename, so the other tests never read a half-written file
        let tmp = path.with_extension("csv.tmp");
        std::fs::write(&tmp, &generated).unwrap();
        std::fs::rename(&tmp, &path).unwrap();
    }
    let committed = std::fs::read_to_string(&path).expect("fixture present");
    let a = parse_nexus_csv(&committed, FIXTURE_START_NS).unwrap();
    let b = parse_nexus_csv(&generated, FIXTURE_START_NS).unwrap();
    assert_eq!(a.marker_names, b.marker_names);
    assert_eq!(a.frames.len(), b.frames.len());
    for (fa, fb) in a.frames.iter().zip(&b.frames) {
        assert_eq!(fa.frame, fb.frame);
        for (ma, mb) in fa.markers.iter().zip(&fb.markers) {
            assert_eq!(ma.name, mb.name);
            assert_eq!(ma.occluded, mb.occluded);
            if !ma.occluded {
                for k in 0..3 {
                    // libm differences across platforms may move the last printed digit
                    assert!((ma.position_mm[k] - mb.position_mm[k]).abs() < 2e-4);
                }
            }
        }
    }
}

#[test]
fn fixture_parses_and_labels_within_target() {
    // While regenerating, the file may be rewritten under this test: check the new text.
    let text = if std::env::var_os("MOCAP_REGENERATE_FIXTURES").is_some() {
        fixture_text()
    } else {
        std::fs::read_to_string(fixture_path()).unwrap()
    };
    let t = parse_nexus_csv(&text, FIXTURE_START_NS).unwrap();
    assert_eq!(t.rate_hz, FIXTURE_RATE_HZ);
    assert_eq!(t.frames.len(), 12);
    assert_eq!(t.marker_names.len(), 15);
    assert_eq!(t.frames[0].frame, 100);
    assert_eq!(t.frames[0].host_time_ns, FIXTURE_START_NS);
    assert_eq!(t.frames[3].host_time_ns, FIXTURE_START_NS + 30_000_000);
    assert!(t.frames[5].get("cm_4").unwrap().occluded);
    let (_, truth) = fixture_frames();
    let config = LabelConfig::default();
    let cal = ProbeCalibration::default();
    for (f, s) in t.frames.iter().zip(&truth) {
        let l = label_frame(f, &config, &cal).unwrap();
        let est = l.location_mm().unwrap();
        assert!((est - s).abs() < 1.0, "frame {}: {est} vs {s}", f.frame);
        if f.frame == 105 {
            assert!(l.flags.contains(&Flag::BackboneMarkerMissing {
                name: "cm_4".into()
            }));
        }
    }
}

#[test]
fn round_trip_is_exact() {
    let (mut frames, _) = fixture_frames();
    // absent from a frame and NaN without the occluded flag both become empty cells
    frames[2].markers.retain(|m| m.name != "mount_2");
    frames[3].markers[0].position_mm[0] = f64::NAN;
    let mut out = Vec::new();
    write_nexus_csv(&mut out, &frames, "S", 250.0).unwrap();
    let text = String::from_utf8(out).unwrap();
    assert!(text.starts_with("Trajectories\n250\n,,S:base_1,,,S:base_2,,,"));
    let back = parse_nexus_csv(&text, 5).unwrap();
    assert_eq!(back.frames.len(), frames.len());
    for (a, b) in frames.iter().zip(&back.frames) {
        assert_eq!(a.frame, b.frame);
        for mb in &b.markers {
            match a.get(&mb.name) {
                Some(ma) if !ma.occluded && ma.position_mm.iter().all(|v| v.is_finite()) => {
                    assert!(!mb.occluded);
                    assert_eq!(ma.position_mm, mb.position_mm);
                }
                _ => assert!(mb.occluded, "{}", mb.name),
            }
        }
    }
    assert_eq!(back.frames[1].host_time_ns, 5 + 4_000_000);
}

#[test]
fn nexus_quirks_are_accepted() {
    // Hand-written on purpose: a BOM, CRLF line ends, lines before the section, a subject
    // prefix per marker, a short row (trailing occluded marker) and a following section.
    let text = "\u{feff}Devices\r\n100\r\n\r\nTrajectories\r\n200\r\n,,A:cm_1,,,B:cm_2,,\r\nFrame,Sub Frame,X,Y,Z,X,Y,Z\r\n,,mm,mm,mm,mm,mm,mm\r\n7,0,1.5,2,3,4,5,6\r\n8,0,1,2,3\r\n\r\nModel Outputs\r\n100\r\n";
    let t = parse_nexus_csv(text, 0).unwrap();
    assert_eq!(t.rate_hz, 200.0);
    assert_eq!(t.marker_names, vec!["cm_1", "cm_2"]);
    assert_eq!(t.frames.len(), 2);
    assert_eq!(t.frames[0].markers[0], Marker::new("cm_1", [1.5, 2.0, 3.0]));
    assert!(t.frames[1].markers[1].occluded);
    assert_eq!(t.frames[1].host_time_ns, 5_000_000);
}

fn header(names: &str, cols: &str, units: &str) -> String {
    format!("Trajectories\n100\n{names}\n{cols}\n{units}\n")
}

const NAMES: &str = ",,S:cm_1,,,S:cm_2,,";
const COLS: &str = "Frame,Sub Frame,X,Y,Z,X,Y,Z";
const UNITS: &str = ",,mm,mm,mm,mm,mm,mm";

#[test]
fn malformed_files_are_typed_errors() {
    // Deliberately malformed inputs, hand-written.
    let ok = header(NAMES, COLS, UNITS);
    assert!(parse_nexus_csv(&(ok.clone() + "1,0,1,2,3,4,5,6\n"), 0).is_ok());

    let e = parse_nexus_csv("Frame,Sub Frame\n1,0\n", 0).unwrap_err();
    assert!(
        matches!(e, MocapError::CsvNoTrajectories { lines: 2 }),
        "{e}"
    );

    let e = parse_nexus_csv("Trajectories\nfast\n", 0).unwrap_err();
    assert!(matches!(e, MocapError::CsvHeader { line: 2, .. }), "{e}");

    let e = parse_nexus_csv("Trajectories\n100\n", 0).unwrap_err();
    assert!(matches!(e, MocapError::CsvHeader { line: 3, .. }), "{e}");

    let e = parse_nexus_csv(&header(",,S:cm_1,S:cm_2,,", COLS, UNITS), 0).unwrap_err();
    assert!(matches!(e, MocapError::CsvHeader { line: 3, .. }), "{e}");

    let e = parse_nexus_csv(&header(NAMES, "Frame,Sub Frame,X,Y,Z,X,Z,Y", UNITS), 0).unwrap_err();
    assert!(matches!(e, MocapError::CsvHeader { line: 4, .. }), "{e}");

    let e = parse_nexus_csv(&header(NAMES, COLS, ",,mm,mm,mm,m,m,m"), 0).unwrap_err();
    assert!(
        matches!(e, MocapError::CsvUnit { line: 5, column: 6, ref unit } if unit == "m"),
        "{e}"
    );

    let e = parse_nexus_csv(&header(",,S:cm_1,,,T:cm_1,,", COLS, UNITS), 0).unwrap_err();
    assert!(matches!(e, MocapError::DuplicateMarker { .. }), "{e}");

    let e = parse_nexus_csv(&(ok.clone() + "1,0,1,,3,4,5,6\n"), 0).unwrap_err();
    assert!(
        matches!(e, MocapError::CsvPartialMarker { line: 6, ref marker, empty: 1 } if marker == "cm_1"),
        "{e}"
    );

    let e = parse_nexus_csv(&(ok.clone() + "1,0,1,2,3,4,5,6,7\n"), 0).unwrap_err();
    assert!(
        matches!(
            e,
            MocapError::CsvRowLength {
                line: 6,
                expected: 8,
                found: 9
            }
        ),
        "{e}"
    );

    let e = parse_nexus_csv(&(ok.clone() + "1,0,1,2,3,4,5e,6\n"), 0).unwrap_err();
    assert!(
        matches!(e, MocapError::CsvField { line: 6, column: 7, ref text } if text == "5e"),
        "{e}"
    );

    let e = parse_nexus_csv(&(ok.clone() + "x,0,1,2,3,4,5,6\n"), 0).unwrap_err();
    assert!(
        matches!(
            e,
            MocapError::CsvField {
                line: 6,
                column: 1,
                ..
            }
        ),
        "{e}"
    );

    let e = write_nexus_csv(Vec::new(), &[], "S", 0.0).unwrap_err();
    assert!(
        matches!(
            e,
            MocapError::InvalidConfig {
                field: "rate_hz",
                ..
            }
        ),
        "{e}"
    );
}
