//! Codec: framing, reply parsing, sign conventions, units, LIST, and bad input.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use gauge::codec::{
    GaugeSign, ListSettings, Mode, Polarity, PrintFormat, PushLoads, ReadingFormat, format_reading,
    parse_reading, parse_text,
};
use gauge::{FrameError, GaugeErrorCode, LineDecoder, ReplyError, Unit};
use rand::{RngExt, SeedableRng};

fn lines(dec: &mut LineDecoder) -> Vec<Result<String, FrameError>> {
    std::iter::from_fn(|| dec.next_line()).collect()
}

fn fmt() -> ReadingFormat {
    ReadingFormat::default()
}

#[test]
fn cr_lf_and_crlf_all_end_lines() {
    let mut dec = LineDecoder::default();
    dec.feed(b"1.000 N\r\n2.000 N\r3.000 N\n4.000 N\r\n");
    let got: Vec<String> = lines(&mut dec).into_iter().map(Result::unwrap).collect();
    assert_eq!(got, ["1.000 N", "2.000 N", "3.000 N", "4.000 N"]);
    // A CRLF split across reads is still one terminator.
    dec.feed(b"5.000 N\r");
    assert_eq!(lines(&mut dec).len(), 1);
    dec.feed(b"\n6.000 N\r\n");
    let got: Vec<String> = lines(&mut dec).into_iter().map(Result::unwrap).collect();
    assert_eq!(got, ["6.000 N"]);
    // An empty line (an acknowledgement) is a line.
    dec.feed(b"\r\n");
    assert_eq!(lines(&mut dec), [Ok(String::new())]);
}

#[test]
fn partial_lines_wait_and_can_be_discarded() {
    let mut dec = LineDecoder::default();
    dec.feed(b"0.12");
    assert!(dec.next_line().is_none());
    assert_eq!(dec.pending_len(), 4);
    dec.feed(b"3 N\r\n");
    assert_eq!(dec.next_line(), Some(Ok("0.123 N".into())));
    dec.feed(b"0.5");
    assert_eq!(dec.clear(), (0, 3));
    dec.feed(b"1.000 N\r\n");
    assert_eq!(dec.next_line(), Some(Ok("1.000 N".into())));
}

#[test]
fn overlong_lines_are_bounded_and_the_stream_recovers() {
    let mut dec = LineDecoder::new(16);
    let long = vec![b'7'; 1000];
    dec.feed(&long);
    assert!(dec.next_line().is_none());
    dec.feed(b"\r\n1.000 N\r\n");
    assert_eq!(
        dec.next_line(),
        Some(Err(FrameError::LineTooLong { len: 1000, max: 16 }))
    );
    assert_eq!(dec.next_line(), Some(Ok("1.000 N".into())));
    // Exactly at the limit is fine.
    dec.feed(b"0123456789abcdef\r\n");
    assert_eq!(dec.next_line(), Some(Ok("0123456789abcdef".into())));
}

#[test]
fn non_ascii_bytes_are_a_typed_error() {
    let mut dec = LineDecoder::default();
    dec.feed(b"1.0\xff\x00 N\r\n2.000 N\r\n");
    assert_eq!(
        dec.next_line(),
        Some(Err(FrameError::NotAscii {
            count: 2,
            first: 0xff
        }))
    );
    assert_eq!(dec.next_line(), Some(Ok("2.000 N".into())));
}

#[test]
fn random_bytes_never_panic() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut dec = LineDecoder::new(64);
    for _ in 0..2000 {
        let len = rng.random_range(0..80usize);
        let chunk: Vec<u8> = (0..len)
            .map(|_| {
                // Bias towards the characters of real replies so parsing gets exercised.
                const ALPHABET: &[u8] = b"0123456789.-+ NmklbFozg*\r\n";
                if rng.random_bool(0.8) {
                    ALPHABET[rng.random_range(0..ALPHABET.len())]
                } else {
                    rng.random()
                }
            })
            .collect();
        dec.feed(&chunk);
        while let Some(line) = dec.next_line() {
            if let Ok(l) = line {
                let _ = parse_reading(&l, &fmt());
                let _ = parse_text(&l);
                let _ = ListSettings::parse(&l);
                let _ = GaugeErrorCode::parse(&l);
                let _ = gauge::Command::parse(&l);
            }
        }
    }
}

#[test]
fn readings_parse_with_and_without_unit() {
    let r = parse_reading("4.285 N", &fmt()).unwrap();
    assert_eq!(
        (r.force_n, r.unit, r.unit_in_reply),
        (4.285, Unit::Newton, true)
    );
    let r = parse_reading("  -0.012  ", &fmt()).unwrap();
    assert_eq!((r.force_n, r.unit_in_reply), (-0.012, false));
    let r = parse_reading("12.3N", &fmt()).unwrap();
    assert_eq!((r.force_n, r.unit), (12.3, Unit::Newton));
    let r = parse_reading("+1.5 N", &fmt()).unwrap();
    assert_eq!(r.force_n, 1.5);
    // The manual's example: 18.78 lbF of tension. Beyond a 10 N gauge's range, so widen it.
    let wide = ReadingFormat {
        limit_n: 1000.0,
        ..fmt()
    };
    let r = parse_reading("-18.78 lbF", &wide).unwrap();
    assert_eq!(r.printed_n, -18.78 * 4.4482216152605);
    assert_eq!(r.unit, Unit::PoundForce);
    // Every unit token.
    for (line, n) in [
        ("250 mN", 0.25),
        ("0.001 kN", 1.0),
        ("1 kgF", 9.80665),
        ("100 gF", 0.980665),
        ("1 ozF", 4.4482216152605 / 16.0),
        ("1 LBF", 4.4482216152605),
    ] {
        let r = parse_reading(line, &wide).unwrap();
        assert!((r.force_n - n).abs() < 1e-15, "{line}: {}", r.force_n);
    }
    // Numeric-only replies take the configured unit.
    let mn = ReadingFormat {
        unit: Unit::Millinewton,
        ..fmt()
    };
    assert_eq!(parse_reading("250", &mn).unwrap().force_n, 0.25);
}

#[test]
fn bad_replies_are_typed_errors() {
    let cases: Vec<(&str, ReplyError)> = vec![
        ("", ReplyError::Empty),
        ("   ", ReplyError::Empty),
        (
            "*10",
            ReplyError::Gauge {
                code: GaugeErrorCode::IllegalCommand,
            },
        ),
        (
            "*11",
            ReplyError::Gauge {
                code: GaugeErrorCode::NotApplicable,
            },
        ),
        (
            "*12",
            ReplyError::Gauge {
                code: GaugeErrorCode::InvalidSpecifier,
            },
        ),
        (
            "*22",
            ReplyError::Gauge {
                code: GaugeErrorCode::ValueTooLarge,
            },
        ),
        (
            "1.0 furlong",
            ReplyError::UnknownUnit {
                unit: "furlong".into(),
                line: "1.0 furlong".into(),
            },
        ),
        (
            "1.0 N extra",
            ReplyError::TooManyTokens {
                line: "1.0 N extra".into(),
                tokens: 3,
            },
        ),
        ("abc", ReplyError::BadNumber { text: "abc".into() }),
        (
            "1.2.3 N",
            ReplyError::BadNumber {
                text: "1.2.3".into(),
            },
        ),
        (
            "OVER",
            ReplyError::BadNumber {
                text: "OVER".into(),
            },
        ),
        (
            "99.000 N",
            ReplyError::OutOfRange {
                force_n: 99.0,
                limit_n: 15.0,
            },
        ),
    ];
    for (line, want) in cases {
        assert_eq!(parse_reading(line, &fmt()), Err(want), "{line:?}");
    }
    let strict = ReadingFormat {
        strict_unit: true,
        ..fmt()
    };
    assert_eq!(
        parse_reading("1 mN", &strict),
        Err(ReplyError::UnexpectedUnit {
            expected: Unit::Newton,
            got: Unit::Millinewton
        })
    );
    // Error messages carry the numbers.
    let e = parse_reading("99.000 N", &fmt()).unwrap_err();
    assert_eq!(
        e.to_string(),
        "reading 99 N is beyond the plausible range of ±15 N"
    );
    let e = parse_reading("*22", &fmt()).unwrap_err();
    assert_eq!(
        e.to_string(),
        "gauge replied with error *22 (value too large)"
    );
}

#[test]
fn sign_conventions() {
    let with = |gauge, push| ReadingFormat {
        polarity: Polarity { gauge, push },
        ..fmt()
    };
    use GaugeSign::*;
    use PushLoads::*;
    // Factory default: the printed sign is compression-positive, a push is compression.
    assert_eq!(
        parse_reading("0.100 N", &with(CompressionPositive, Compression))
            .unwrap()
            .force_n,
        0.1
    );
    assert_eq!(
        parse_reading("-0.100 N", &with(CompressionPositive, Compression))
            .unwrap()
            .force_n,
        -0.1
    );
    // Inverted polarity menu.
    assert_eq!(
        parse_reading("-0.100 N", &with(TensionPositive, Compression))
            .unwrap()
            .force_n,
        0.1
    );
    // A mount where a push puts the gauge in tension.
    assert_eq!(
        parse_reading("-0.100 N", &with(CompressionPositive, Tension))
            .unwrap()
            .force_n,
        0.1
    );
    assert_eq!(
        parse_reading("0.100 N", &with(TensionPositive, Tension))
            .unwrap()
            .force_n,
        0.1
    );
    // Sign omitted: magnitude taken as a push.
    assert_eq!(
        parse_reading("0.100 N", &with(Omitted, Compression))
            .unwrap()
            .force_n,
        0.1
    );
    assert_eq!(
        parse_reading("0.100 N", &with(Omitted, Tension))
            .unwrap()
            .force_n,
        0.1
    );
}

#[test]
fn printing_matches_the_manual_examples_and_round_trips() {
    let units = PrintFormat {
        with_unit: true,
        sign: GaugeSign::CompressionPositive,
    };
    assert_eq!(
        format_reading(-18.78, Unit::PoundForce, 2, units),
        "-18.78 lbF"
    );
    assert_eq!(format_reading(4.285, Unit::Newton, 3, units), "4.285 N");
    assert_eq!(format_reading(-0.0001, Unit::Newton, 3, units), "0.000 N");
    let numeric = PrintFormat {
        with_unit: false,
        ..units
    };
    assert_eq!(format_reading(0.5, Unit::Newton, 3, numeric), "0.500");
    for sign in [
        GaugeSign::CompressionPositive,
        GaugeSign::TensionPositive,
        GaugeSign::Omitted,
    ] {
        for v in [-2.5, -0.013, 0.0, 0.007, 9.999] {
            for unit in Unit::ALL {
                let p = PrintFormat {
                    with_unit: true,
                    sign,
                };
                let text = format_reading(v, unit, 4, p);
                let parsed = parse_reading(
                    &text,
                    &ReadingFormat {
                        polarity: Polarity {
                            gauge: sign,
                            push: PushLoads::Compression,
                        },
                        limit_n: 1e6,
                        ..fmt()
                    },
                )
                .unwrap();
                let expected = if sign == GaugeSign::Omitted {
                    v.abs()
                } else {
                    v
                };
                let printed = format!("{expected:.4}").parse::<f64>().unwrap();
                let want_n = printed.abs() * unit.newtons_per_unit();
                assert!(
                    (parsed.force_n.abs() - want_n).abs() < 1e-9 * want_n.max(1.0),
                    "{text}"
                );
                assert_eq!(parsed.unit, unit);
            }
        }
    }
}

#[test]
fn list_reply_parses() {
    let s = ListSettings::parse("V1.00;LBF;CUR;FLTC8;FLTP1;AOUT00;AOFF5;FULL;MIT;POL;B0").unwrap();
    assert_eq!(s.firmware.as_deref(), Some("V1.00"));
    assert_eq!(s.unit, Some(Unit::PoundForce));
    assert_eq!(s.mode, Some(Mode::Current));
    assert_eq!(s.filter_displayed, Some(8));
    assert_eq!(s.filter_current, Some(1));
    assert_eq!(s.auto_off_min, Some(5));
    assert_eq!(s.battery, Some(0));
    assert_eq!(s.other, ["AOUT00", "FULL", "MIT", "POL"]);
    let s = ListSettings::parse("V2.1;N;PC;FLTC0;FLTP10;B3").unwrap();
    assert_eq!(
        (s.unit, s.mode, s.filter_current, s.battery),
        (
            Some(Unit::Newton),
            Some(Mode::PeakCompression),
            Some(10),
            Some(3)
        )
    );
    assert_eq!(
        ListSettings::parse("*10"),
        Err(ReplyError::Gauge {
            code: GaugeErrorCode::IllegalCommand
        })
    );
    assert_eq!(ListSettings::parse(""), Err(ReplyError::Empty));
}
