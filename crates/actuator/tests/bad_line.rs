//! Bad bytes on the line come back as typed errors, never panics: a scripted "servo" on the
//! other end of an in-memory stream.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use actuator::driver::{DriverConfig, Error, Xm430};
use actuator::protocol::{PacketFinder, ProtocolError, encode_status};
use tokio::io::{AsyncReadExt, AsyncWriteExt, DuplexStream};

/// Answer each instruction with the bytes `script` returns for it.
fn scripted(mut port: DuplexStream, mut script: impl FnMut(usize) -> Vec<u8> + Send + 'static) {
    tokio::spawn(async move {
        let mut f = PacketFinder::new();
        let mut buf = [0u8; 256];
        let mut n_inst = 0;
        loop {
            let Ok(n) = port.read(&mut buf).await else {
                return;
            };
            if n == 0 {
                return;
            }
            f.push(&buf[..n]);
            while let Some(Ok(_)) = f.next_packet() {
                let out = script(n_inst);
                n_inst += 1;
                if port.write_all(&out).await.is_err() {
                    return;
                }
            }
        }
    });
}

fn status(id: u8, err: u8, data: &[u8]) -> Vec<u8> {
    let mut v = Vec::new();
    encode_status(id, err, data, &mut v).unwrap();
    v
}

fn driver(script: impl FnMut(usize) -> Vec<u8> + Send + 'static) -> Xm430 {
    let (a, b) = tokio::io::duplex(4096);
    scripted(b, script);
    Xm430::spawn(a, DriverConfig::default())
}

#[tokio::test(start_paused = true)]
async fn noise_and_a_truncated_packet_before_the_reply_are_skipped() {
    let dxl = driver(|_| {
        let good = status(1, 0, &[0xFC, 0x03, 46]);
        let mut v = vec![0x00, 0x13, 0xFF, 0xFD];
        v.extend_from_slice(&good[..6]); // truncated
        v.extend_from_slice(&good);
        v
    });
    // The truncated packet's length field takes a byte of the next header (too long: rejected),
    // the finder resumes one byte later and finds the good reply within the same attempt.
    assert_eq!(dxl.ping().await.unwrap().model_number, 1020);
}

#[tokio::test(start_paused = true)]
async fn pure_noise_is_a_timeout_then_retries_exhausted() {
    let dxl = driver(|_| vec![0x55; 40]);
    let e = dxl.ping().await.unwrap_err();
    assert!(
        matches!(e, Error::RetriesExhausted { attempts: 4, ref last } if matches!(**last, Error::Timeout { id: 1, .. })),
        "{e}"
    );
}

#[tokio::test(start_paused = true)]
async fn wrong_id_is_typed() {
    let dxl = driver(|_| status(2, 0, &[0xFC, 0x03, 46]));
    let e = dxl.ping().await.unwrap_err();
    assert!(
        matches!(e, Error::RetriesExhausted { ref last, .. } if matches!(**last, Error::WrongId { expected: 1, got: 2 })),
        "{e}"
    );
}

#[tokio::test(start_paused = true)]
async fn corrupt_then_good_recovers() {
    let dxl = driver(|n| {
        let mut v = status(1, 0, &[0xFC, 0x03, 46]);
        if n == 0 {
            let last = v.len() - 1;
            v[last] ^= 1;
        }
        v
    });
    assert_eq!(dxl.ping().await.unwrap().model_number, 1020);
}

#[tokio::test(start_paused = true)]
async fn short_reply_is_typed() {
    let dxl = driver(|_| status(1, 0, &[1, 2]));
    let e = dxl.read(132, 4).await.unwrap_err();
    assert!(
        matches!(e, Error::RetriesExhausted { ref last, .. } if matches!(**last, Error::UnexpectedLength { expected: 4, got: 2 })),
        "{e}"
    );
}

#[tokio::test(start_paused = true)]
async fn error_byte_and_alert_bit_are_typed() {
    let dxl = driver(|n| match n {
        0 => status(1, 0x06, &[]),
        // Alert: then the driver reads addr 70 (gets 0x04, overheating) and turns torque off.
        1 => status(1, 0x80, &[0xFC, 0x03, 46]),
        2 => status(1, 0x80, &[0x04]),
        _ => status(1, 0x80, &[]),
    });
    let e = dxl.write(116, &[0, 0, 0, 0]).await.unwrap_err();
    assert!(
        matches!(
            e,
            Error::Device {
                error: actuator::protocol::DeviceError::DataLimit,
                ..
            }
        ),
        "{e}"
    );
    let e = dxl.ping().await.unwrap_err();
    assert!(matches!(e, Error::HardwareAlert { bits: 0x04, .. }), "{e}");
    assert!(e.to_string().contains("overheating"));
}

#[tokio::test(start_paused = true)]
async fn closed_line_is_an_io_error() {
    let (a, b) = tokio::io::duplex(64);
    drop(b);
    let dxl = Xm430::spawn(a, DriverConfig::default());
    let e = dxl.ping().await.unwrap_err();
    assert!(matches!(e, Error::Io(_)), "{e}");
    let _ = ProtocolError::MissingErrorByte;
}

#[tokio::test(start_paused = true)]
async fn device_crc_error_is_retried() {
    let dxl = driver(|n| {
        if n == 0 {
            status(1, 0x03, &[])
        } else {
            status(1, 0, &[0xFC, 0x03, 46])
        }
    });
    assert_eq!(dxl.ping().await.unwrap().model_number, 1020);
}
