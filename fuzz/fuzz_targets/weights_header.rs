//! The input is a safetensors *header* (JSON); the harness appends a zero-filled data
//! section of the size the header claims, so mutations of a real header reach deep into
//! the model builder (name table, shapes, dtypes, metadata) instead of stopping at the
//! length checks.
#![no_main]

#[path = "../harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Err(violation) = harness::check(harness::header_to_file(data)) {
        panic!("{violation}");
    }
});
