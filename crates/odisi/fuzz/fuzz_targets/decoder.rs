//! Bytes in any split, any CRC mode, a small size bound: the decoder must never panic, never
//! buffer past the bound, and its measurement fast path must agree with the serde path.
#![no_main]

use libfuzzer_sys::fuzz_target;
use odisi::{CrcMode, Decoder, DecoderConfig, MismatchPolicy, SequenceScope};

fuzz_target!(|data: &[u8]| {
    let Some((&seed, bytes)) = data.split_first() else {
        return;
    };
    let max = 256 + usize::from(seed) * 64;
    let mut dec = Decoder::new(DecoderConfig {
        crc_mode: CrcMode::ALL[usize::from(seed) % 5],
        on_mismatch: if seed & 8 == 0 {
            MismatchPolicy::Deliver
        } else {
            MismatchPolicy::Drop
        },
        max_message_len: max,
        sequence_scope: if seed & 16 == 0 {
            SequenceScope::PerChannel
        } else {
            SequenceScope::Global
        },
    });
    let chunk = 1 + usize::from(seed >> 5) * 37;
    for (i, piece) in bytes.chunks(chunk).enumerate() {
        dec.push(piece, i as u64);
        assert!(dec.buffered_len() <= max);
        while dec.poll_event().is_some() {}
        if i % 7 == 6 {
            dec.reset();
        }
    }
    // Each NUL-separated piece, minus a trailer, through both JSON paths.
    for frame in bytes.split(|&b| b == 0) {
        let json = frame.len().checked_sub(6).map_or(frame, |n| &frame[..n]);
        odisi::__check_fast_path(json);
        odisi::__check_fast_path(frame);
    }
});
