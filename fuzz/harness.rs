//! What the weights fuzz targets check, shared by `fuzz/fuzz_targets/*.rs` (cargo-fuzz,
//! libFuzzer) and the bounded stable-Rust mutation test in `tests/reliability_fuzz.rs`.
//!
//! The property: `WeightFile::from_bytes` followed by `model::build` on any bytes either
//! succeeds or returns `Error::Weights` naming the file — never a panic, never another kind
//! of error, and never unbounded memory (libFuzzer's `-rss_limit_mb` / the test's budget).

use gated_ssd::weights::WeightFile;
use gated_ssd::{model, Error};

/// The name the bytes are given; every error must carry it.
pub const NAME: &str = "fuzz-input.safetensors";

/// Largest data section `header_to_file` appends (the real b0 file needs about 29 MB).
pub const MAX_DATA: usize = 64 << 20;

/// Outcome of one input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The file parsed and the graph was built.
    Built,
    /// Refused by the safetensors parser.
    FormatError,
    /// Parsed, then refused by the model builder (name table, shapes, dtypes, metadata).
    ModelError,
}

/// Parse and build; `Err` describes a violated property (the fuzz target panics on it).
pub fn check(bytes: Vec<u8>) -> Result<Outcome, String> {
    let named = |e: &Error| match e {
        Error::Weights { file, .. } if file == NAME => Ok(()),
        other => Err(format!("error is not a weights error naming the file: {other:?}")),
    };
    let wf = match WeightFile::from_bytes(bytes, NAME) {
        Ok(wf) => wf,
        Err(e) => return named(&e).map(|_| Outcome::FormatError),
    };
    match model::build(&wf) {
        Ok(g) => {
            if g.info.classes.len() < 2 {
                return Err(format!("built a model with classes {:?}", g.info.classes));
            }
            Ok(Outcome::Built)
        }
        Err(e) => named(&e).map(|_| Outcome::ModelError),
    }
}

/// A safetensors file from a header alone: the 8-byte length, the header, and a zero-filled
/// data section as long as the header's largest `data_offsets` end (when that parses and is
/// at most `MAX_DATA`). Lets a fuzzer mutate names, shapes, dtypes, offsets and metadata of
/// a real header and still reach the model builder.
pub fn header_to_file(header: &[u8]) -> Vec<u8> {
    let data = data_len(header).unwrap_or(0);
    let mut out = Vec::with_capacity(8 + header.len() + data);
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    out.extend_from_slice(header);
    out.resize(8 + header.len() + data, 0);
    out
}

fn data_len(header: &[u8]) -> Option<usize> {
    let v: serde_json::Value = serde_json::from_slice(header).ok()?;
    let mut end = 0u64;
    for (k, t) in v.as_object()? {
        if k == "__metadata__" {
            continue;
        }
        if let Some(e) = t.get("data_offsets").and_then(|o| o.get(1)).and_then(|e| e.as_u64()) {
            end = end.max(e);
        }
    }
    (end <= MAX_DATA as u64).then_some(end as usize)
}
