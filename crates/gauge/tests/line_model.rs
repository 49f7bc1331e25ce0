//! The simulator's serial-line model never releases a reply before the command and the reply
//! would have crossed the imitated line (8N1: 10 bits per byte). Paused tokio time and the
//! injected clock: exact and instant.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::time::Duration;

use common::*;
use gauge::sim::{ConstantForce, SimConfig, WireModel};
use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};
use tokio::time::Instant;

const WIRE: WireModel = WireModel { baud: 115_200 };

fn wired(with_unit: bool) -> SimConfig {
    SimConfig {
        wire: Some(WIRE),
        with_unit,
        ..quiet_sim()
    }
}

/// Read until `lines` CRLF-terminated lines have arrived; the arrival time of each.
async fn read_lines(port: &mut DuplexStream, lines: usize) -> Vec<(String, Instant)> {
    let mut out = Vec::new();
    let mut line = Vec::new();
    let mut buf = [0u8; 64];
    while out.len() < lines {
        let n = port.read(&mut buf).await.unwrap();
        assert!(n > 0, "simulator closed");
        let at = Instant::now();
        for &b in &buf[..n] {
            line.push(b);
            if b == b'\n' {
                out.push((String::from_utf8(std::mem::take(&mut line)).unwrap(), at));
            }
        }
    }
    out
}

#[test]
fn wire_time_is_ten_bits_per_byte() {
    // 12 bytes at 115 200 baud: 120 bits, 1041.666 µs.
    assert_eq!(WIRE.time(12), Duration::from_nanos(1_041_666));
    assert_eq!(WIRE.time(0), Duration::ZERO);
}

#[tokio::test(start_paused = true)]
async fn a_reply_waits_for_the_command_and_itself_on_the_line() {
    for with_unit in [true, false] {
        let (mut port, handle) = start_sim(wired(with_unit), ConstantForce(1.234));
        let t0 = Instant::now();
        port.write_all(b"?C\r").await.unwrap();
        let got = read_lines(&mut port, 1).await;
        let (reply, at) = &got[0];
        let expected = if with_unit {
            "1.234 N\r\n"
        } else {
            "1.234\r\n"
        };
        assert_eq!(reply, expected);
        let bound = WIRE.time(3 + reply.len());
        let took = *at - t0;
        assert!(
            took >= bound,
            "{reply:?} after {took:?}, the line needs {bound:?}"
        );
        // Not grossly pessimistic either: tokio's timer rounds up to the next millisecond.
        assert!(took <= bound + Duration::from_millis(2), "{took:?}");
        assert_eq!(handle.stats().replies, 1);
    }
}

#[tokio::test(start_paused = true)]
async fn back_to_back_replies_queue_on_the_line() {
    let (mut port, _handle) = start_sim(wired(true), ConstantForce(0.5));
    let t0 = Instant::now();
    // Three commands at once: each reply leaves after the one before it has left.
    port.write_all(b"?C\r?C\r?C\r").await.unwrap();
    let got = read_lines(&mut port, 3).await;
    let mut on_line = 3;
    for (reply, at) in &got {
        assert_eq!(reply, "0.500 N\r\n");
        on_line += reply.len();
        let bound = WIRE.time(on_line);
        assert!(*at - t0 >= bound, "{:?} < {bound:?}", *at - t0);
    }
}

#[tokio::test(start_paused = true)]
async fn a_command_split_across_reads_counts_from_its_last_byte() {
    let (mut port, _handle) = start_sim(wired(true), ConstantForce(0.5));
    port.write_all(b"?C").await.unwrap();
    tokio::time::sleep(Duration::from_millis(5)).await;
    let t_last = Instant::now();
    port.write_all(b"\r").await.unwrap();
    let got = read_lines(&mut port, 1).await;
    let (reply, at) = &got[0];
    let bound = WIRE.time(3 + reply.len());
    assert!(*at - t_last >= bound, "{:?} < {bound:?}", *at - t_last);
}
