//! Metadata JSON: whatever the sizes, counts and numbers, the decoder never panics, never
//! allocates from an unchecked size, and every layout it delivers passes its own check.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    odisi::__fuzz_metadata(data);
});
