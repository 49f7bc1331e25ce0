//! Vicon Nexus Trajectories CSV: round trip, the committed fixture, and malformed files.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use mocap::{
    Flag, LabelConfig, Marker, MarkerFrame, MocapError, ProbeCalibration, label_frame,
    parse_nexus_csv, write_nexus_csv,
};
use rig_sim::{BatchOptions, Rig, RigParams, TestId, run_repetition};

const FIXTURE: &str = "nexus_trajectories_cv5.csv";
const FIXTURE_START_NS: u64 = 1_700_000_000_000_000_000;

fn fixture_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/mocap")
        .join(FIXTURE)
}

/// The fixture's frames, capture rate and true contact arc lengths, from the virtual rig
/// (crates/rig-sim, default parameters, seed 2026, marker noise 0.1 mm, random occlusion off):
/// test id cv5, repetition 1, 12 frames evenly spread over the contact phase, positions
/// rounded to 1e-4 mm as Nexus prints them, `cm_4` occluded on the 6th frame and `cm_9` on
/// the 9th.
fn fixture_frames() -> (Vec<MarkerFrame>, f64, Vec<f64>) {
    let mut p = RigParams::default();
    p.markers.noise_mm = 0.1;
    p.markers.occlusion_prob = 0.0;
    let mut rig = Rig::new(p, 2026).unwrap();
    let rate_hz = rig.params().batch.rate_hz;
    let test: TestId = "cv5".parse().unwrap();
    let opts = BatchOptions {
        markers: true,
        quality: false,
    };
    let run = run_repetition(&mut rig, test, 1, opts).unwrap();
    let contact: Vec<_> = run.iter().filter(|f| f.truth.in_contact).collect();
    assert!(contact.len() >= 12, "{} contact frames", contact.len());
    let mut frames = Vec::new();
    let mut truth = Vec::new();
    for k in 0..12 {
        let f = contact[k * (contact.len() - 1) / 11];
        let mut markers: Vec<Marker> = f
            .markers
            .as_ref()
            .unwrap()
            .iter()
            .map(|m| {
                let mut p = m.position_mm;
                for v in &mut p {
                    *v = (*v * 1e4).round() / 1e4;
                }
                Marker {
                    name: m.name.clone(),
                    position_mm: p,
                    occluded: m.occluded,
                }
            })
            .collect();
        let hide = match k {
            5 => Some("cm_4"),
            8 => Some("cm_9"),
            _ => None,
        };
        if let Some(h) = hide {
            *markers.iter_mut().find(|m| m.name == h).unwrap() = Marker::occluded(h);
        }
        frames.push(MarkerFrame {
            frame: u64::from(f.index),
            host_time_ns: FIXTURE_START_NS + (f.time_s * 1e9).round() as u64,
            markers,
        });
        truth.push(f.truth.s_c_mm);
    }
    (frames, rate_hz, truth)
}

fn fixture_text() -> String {
    let (frames, rate_hz, _) = fixture_frames();
    let mut out = Vec::new();
    write_nexus_csv(&mut out, &frames, "clf_rig", rate_hz).unwrap();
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
    let (frames, rate_hz, truth) = fixture_frames();
    assert_eq!(t.rate_hz, rate_hz);
    assert_eq!(t.frames.len(), 12);
    assert_eq!(t.marker_names.len(), 15);
    assert_eq!(t.frames[0].frame, frames[0].frame);
    assert_eq!(t.frames[0].host_time_ns, FIXTURE_START_NS);
    // host time from the frame number and the rate
    let dt = (t.frames[3].frame - t.frames[0].frame) as f64 / rate_hz;
    assert_eq!(
        t.frames[3].host_time_ns,
        FIXTURE_START_NS + (dt * 1e9).round() as u64
    );
    assert!(t.frames[5].get("cm_4").unwrap().occluded);
    assert!(t.frames[8].get("cm_9").unwrap().occluded);
    let config = LabelConfig::default();
    let cal = ProbeCalibration::default();
    for (k, (f, s)) in t.frames.iter().zip(&truth).enumerate() {
        let l = label_frame(f, &config, &cal).unwrap();
        let est = l.location_mm().unwrap();
        assert!((est - s).abs() < 1.0, "frame {}: {est} vs {s}", f.frame);
        if k == 5 {
            assert!(l.flags.contains(&Flag::BackboneMarkerMissing {
                name: "cm_4".into()
            }));
        }
    }
}

#[test]
fn round_trip_is_exact() {
    let (mut frames, _, _) = fixture_frames();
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
    // host time from the frame numbers at 250 Hz: 4 ms per frame
    let df = back.frames[1].frame - back.frames[0].frame;
    assert_eq!(back.frames[1].host_time_ns, 5 + df * 4_000_000);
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
