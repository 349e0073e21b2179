//! Any bytes as a weights file: safetensors parsing, then the model builder.
#![no_main]

#[path = "../harness.rs"]
mod harness;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Err(violation) = harness::check(data.to_vec()) {
        panic!("{violation}");
    }
});
