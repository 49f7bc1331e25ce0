//! The bundle loader's parsers and checks (`bundle.json`, `gb.json`, `golden.json`,
//! `SHA256SUMS`) on arbitrary bytes: never a panic, never an allocation from an unchecked size.
//! The input is the four texts separated by NUL bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut parts = data.splitn(4, |&b| b == 0);
    let (m, t, g, c) = (
        parts.next().unwrap_or_default(),
        parts.next().unwrap_or_default(),
        parts.next().unwrap_or_default(),
        parts.next().unwrap_or_default(),
    );
    clf_infer::bundle::__fuzz_bundle_texts(m, t, g, c);
});
