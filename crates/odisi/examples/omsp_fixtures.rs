//! Regenerates the OMSP byte captures in `tests/fixtures/omsp/` (see the README there).
//!
//! `cargo run -p odisi --example omsp_fixtures [-- OUT_DIR]`
//!
//! Each `sim_*.omsp` is what a TCP client received from the simulated interrogator on
//! loopback, with a fixed clock and a fixed strain profile, cut after the last complete
//! message. Faults are injected through the simulator's handle, either before the client
//! connects or after a given number of messages (at 20 Hz, well before the next one is due).
//! Each `bad_*.omsp` and `manual_examples.omsp` is deliberately malformed or taken from the
//! manual's text, built by the code below.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use odisi::{
    CrcMode, Profile, ProfileSource, SensorLayout, SimConfig, SimHandle, SimServer, SystemStatus,
};
use tokio::io::AsyncReadExt;
use tokio::net::TcpStream;

/// 2025-12-06T05:46:40Z, advanced 50 ms per reading of the clock.
static CLOCK: AtomicU64 = AtomicU64::new(START_NS);
const START_NS: u64 = 1_765_000_000_000_000_000;

fn fixed_clock() -> u64 {
    CLOCK.fetch_add(50_000_000, Ordering::Relaxed)
}

type Action = fn(&SimHandle);

struct Capture {
    name: &'static str,
    config: SimConfig,
    layout: SensorLayout,
    setup: Action,
    /// (after this many complete messages, do this).
    trigger: Option<(usize, Action)>,
    /// Complete messages (NULs) to capture.
    messages: usize,
}

fn base_config() -> SimConfig {
    SimConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        rate_hz: 20.0,
        metadata_period: Duration::from_secs(3600),
        test_name: "fixture".into(),
        clock: fixed_clock,
        ..SimConfig::default()
    }
}

fn profile() -> Profile {
    Profile::Sine {
        amplitude: 850.0,
        frequency_hz: 0.5,
        wavelength_mm: 60.0,
        offset: -12.5,
    }
}

async fn capture(c: Capture) -> Vec<u8> {
    CLOCK.store(START_NS, Ordering::Relaxed);
    let server = SimServer::spawn(c.config, ProfileSource::new(c.layout, profile()))
        .await
        .unwrap();
    let h = server.handle();
    (c.setup)(&h);
    let mut s = TcpStream::connect(server.local_addr()).await.unwrap();
    let mut bytes = Vec::new();
    let mut buf = vec![0u8; 1 << 16];
    let mut nuls = 0;
    let mut triggered = false;
    'read: loop {
        let n = tokio::time::timeout(Duration::from_secs(10), s.read(&mut buf))
            .await
            .expect("simulator silent")
            .unwrap();
        assert!(n > 0, "simulator closed");
        for (i, &b) in buf[..n].iter().enumerate() {
            bytes.push(b);
            if b == 0 {
                nuls += 1;
                if let Some((at, f)) = c.trigger
                    && !triggered
                    && nuls == at
                {
                    f(&h);
                    triggered = true;
                }
                if nuls == c.messages {
                    let _ = i;
                    break 'read;
                }
            }
        }
    }
    server.abort();
    bytes
}

/// The frames of a capture, each with its NUL.
fn frames(bytes: &[u8]) -> Vec<Vec<u8>> {
    bytes
        .split_inclusive(|&b| b == 0)
        .map(<[u8]>::to_vec)
        .collect()
}

fn frame(json: &str, crc: Option<u16>) -> Vec<u8> {
    let mut out = json.as_bytes().to_vec();
    match crc {
        None => {
            let c = CrcMode::ArcWithCrlf.compute(json.as_bytes()).unwrap();
            out.extend(format!("\r\n{c:04X}\0").as_bytes());
        }
        Some(c) => out.extend(format!("\r\n{c:04X}\0").as_bytes()),
    }
    out
}

#[tokio::main(flavor = "current_thread")]
async fn main() {
    let out: PathBuf = std::env::args().nth(1).map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/omsp"),
        PathBuf::from,
    );
    std::fs::create_dir_all(&out).unwrap();
    let robot = SensorLayout::robot;
    let none: fn(&SimHandle) = |_| {};
    let captures = vec![
        Capture {
            name: "sim_clean",
            config: base_config(),
            layout: robot(),
            setup: none,
            trigger: None,
            messages: 2 + 10,
        },
        Capture {
            name: "sim_nan_gauges",
            config: base_config(),
            layout: robot(),
            setup: |h| h.set_nan_gauges(vec![0, 131, 262]),
            trigger: None,
            messages: 2 + 5,
        },
        Capture {
            name: "sim_empty_frames",
            config: base_config(),
            layout: robot(),
            setup: |h| h.send_empty_frames(2),
            trigger: None,
            messages: 2 + 6,
        },
        Capture {
            name: "sim_sequence_skip",
            config: base_config(),
            layout: robot(),
            setup: none,
            trigger: Some((2 + 3, |h| h.skip_sequence(5))),
            messages: 2 + 6,
        },
        Capture {
            name: "sim_bad_checksum",
            config: base_config(),
            layout: robot(),
            setup: none,
            trigger: Some((2 + 2, |h| h.corrupt_checksum(1))),
            messages: 2 + 5,
        },
        Capture {
            name: "sim_truncated",
            config: base_config(),
            layout: robot(),
            setup: none,
            trigger: Some((2 + 2, |h| h.truncate_messages(1))),
            messages: 2 + 5,
        },
        Capture {
            name: "sim_tare",
            config: base_config(),
            layout: robot(),
            setup: none,
            trigger: Some((2 + 1, SimHandle::send_tare)),
            messages: 2 + 1 + 1 + 2,
        },
        Capture {
            name: "sim_stopped",
            config: base_config(),
            layout: robot(),
            setup: none,
            trigger: Some((2 + 2, |h| h.set_status(SystemStatus::Stopped))),
            messages: 2 + 2 + 1,
        },
        Capture {
            name: "sim_buypass_crlf",
            config: SimConfig {
                crc_mode: CrcMode::BuypassWithCrlf,
                ..base_config()
            },
            layout: robot(),
            setup: none,
            trigger: None,
            messages: 2 + 3,
        },
        Capture {
            name: "sim_sequence_wrap",
            config: SimConfig {
                first_sequence: u32::MAX - 2,
                ..base_config()
            },
            layout: robot(),
            setup: none,
            trigger: None,
            messages: 2 + 5,
        },
        Capture {
            name: "sim_two_channels",
            config: base_config(),
            layout: SensorLayout::uniform(2, 100, 1.3),
            setup: none,
            trigger: None,
            messages: 2 + 6,
        },
    ];
    let mut clean = Vec::new();
    for c in captures {
        let name = c.name;
        let bytes = capture(c).await;
        if name == "sim_clean" {
            clean = bytes.clone();
        }
        std::fs::write(out.join(format!("{name}.omsp")), &bytes).unwrap();
        println!("{name}.omsp: {} bytes", bytes.len());
    }

    // Deliberately malformed cases, built from the clean capture.
    let f = frames(&clean);
    let (ack, md, m) = (&f[0], &f[1], &f[2..]);
    let mut cases: Vec<(&str, Vec<u8>)> = Vec::new();

    let mut b = b"\xff\xfeHELLO\r\n".to_vec();
    b.extend(ack);
    b.extend(md);
    b.extend(b"\0\0");
    b.extend(&m[0]);
    b.extend(b"noise between messages");
    b.extend(&m[1]);
    cases.push(("bad_garbage", b));

    let mut b = [ack.clone(), md.clone(), m[0].clone()].concat();
    b.extend(&m[1][..m[1].len() / 3]);
    b.extend(&m[2]);
    b.extend(&md[..md.len() / 2]);
    b.extend(&m[3]);
    cases.push(("bad_truncated", b));

    let mut b = [ack.clone(), md.clone(), m[0].clone()].concat();
    b.extend(b"{\"message type\": \"measurement\", \"data\": [");
    b.extend(std::iter::repeat_n(b"1.0, ".as_slice(), 14_000).flatten());
    b.extend(b"1.0]}\r\n0000\0");
    b.extend(&m[1]);
    cases.push(("bad_oversized", b));

    let mut b = [ack.clone(), md.clone()].concat();
    let j0 = std::str::from_utf8(&m[0][..m[0].len() - 7]).unwrap();
    b.extend(format!("{j0}AF37\0").as_bytes()); // no CRLF, as printed in the manual
    b.extend(format!("{j0}\r\nAF3G\0").as_bytes()); // not hex
    b.extend(format!("{j0}\r\n\r\nAF37\0").as_bytes()); // CRLF twice
    b.extend(&m[1]);
    cases.push(("bad_trailers", b));

    let mut b = [ack.clone(), md.clone()].concat();
    let j1 = std::str::from_utf8(&m[1][..m[1].len() - 7]).unwrap();
    b.extend(frame(
        "{\"message type\": \"measurement\", \"channel\": }",
        None,
    ));
    b.extend(frame("{\"message type\": \"calibration\"}", None));
    b.extend(frame(&j1.replace("\"sequence number\": 1, ", ""), None));
    b.extend(frame(
        &j1.replace("\"number of gages\": 263", "\"number of gages\": 262"),
        None,
    ));
    b.extend(frame(&j1.replace("\"channel\": 1", "\"channel\": 9"), None));
    b.extend(frame(&j1.replace("SIM0001", "SIM\u{FFFD}0001"), None));
    let mut invalid_utf8 = j1.as_bytes().to_vec();
    let at = j1.find("SIM0001").unwrap();
    invalid_utf8[at] = 0xC3;
    let c = CrcMode::ArcWithCrlf.compute(&invalid_utf8).unwrap();
    b.extend(&invalid_utf8);
    b.extend(format!("\r\n{c:04X}\0").as_bytes());
    b.extend(&m[2]);
    cases.push(("bad_json", b));

    // The manual's examples (p.89 and p.91): missing comma restored, their printed
    // checksums kept (they match no CRC variant tried), so a mismatch is expected.
    let mut b = Vec::new();
    b.extend(frame(r#"{"message type": "measurement", "message version": 1, "product": "ODiSI 6", "system serial number": "2017ODB10032", "sequence number": 125, "year": 2017, "month": 1, "day": 13, "hours": 13, "minutes": 23, "seconds": 14, "milliseconds": 56, "time zone": "EST UTC-5", "channel": 1, "number of gages": 4, "data": [ 805, -754.5, null, 901 ], "quality factor": [ 0.3544, 0.384, 0.367, 0.391 ] }"#, Some(0xAF37)));
    b.extend(frame(r#"{ "message type": "tare", "message version": 1, "product": "ODiSI 6", "system serial number": "2017ODB10032", "channel": 1, "number of gages": 4, "data": [ 103, -57.5, null, 91 ] }"#, Some(0xB3F4)));
    cases.push(("manual_examples", b));

    for (name, bytes) in cases {
        std::fs::write(out.join(format!("{name}.omsp")), &bytes).unwrap();
        println!("{name}.omsp: {} bytes", bytes.len());
    }
}
