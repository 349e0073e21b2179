//! Bounded, deterministic fuzzing of the weights loader on stable Rust: the same property as
//! the cargo-fuzz targets in `fuzz/` (`fuzz/harness.rs`): `WeightFile::from_bytes` then
//! `model::build` on any bytes returns `Ok` or `Error::Weights` naming the file, and never
//! panics (a panic is caught and reported with the seed; an abort fails the test binary).
//!
//! Three generators, each driven by SplitMix64 from a fixed seed:
//! - structured mutations of the real synth-b0 header (rename, drop, duplicate, reshape,
//!   re-type tensors, edit metadata), usually re-laid out so the offsets are consistent, with
//!   a zero-filled data section: these reach the name table, shape checks and metadata;
//! - byte-level mutations (flips, splices, truncation, length fields) of small files;
//! - byte-level mutations of the real header's JSON text.
//!
//! Bounded by iterations and by time: `GATED_SSD_FUZZ_SECS` (default 20) per generator.
//! A failing input is written to `target/tmp/reliability_fuzz/` for `cargo fuzz run` or a
//! unit test to replay.

mod common;

#[path = "../fuzz/harness.rs"]
mod harness;

use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::{Duration, Instant};

use common::SplitMix64;
use harness::Outcome;
use serde_json::{json, Map, Value};

fn budget() -> Duration {
    let secs = std::env::var("GATED_SSD_FUZZ_SECS").ok().and_then(|s| s.parse().ok()).unwrap_or(20.0);
    Duration::from_secs_f64(secs)
}

struct Rng(SplitMix64);

impl Rng {
    fn below(&mut self, n: usize) -> usize {
        (self.0.next() % n.max(1) as u64) as usize
    }
    fn chance(&mut self, p: f64) -> bool {
        (self.0.next() >> 11) as f64 / (1u64 << 53) as f64 <= p
    }
    fn pick<'a, T>(&mut self, v: &'a [T]) -> &'a T {
        &v[self.below(v.len())]
    }
}

/// Run one input through the harness, catching panics; on a violation write the input out
/// and fail with the generator and seed.
fn one(kind: &str, seed: u64, bytes: Vec<u8>, counts: &mut BTreeMap<&'static str, usize>) {
    let keep = bytes.clone();
    let r = catch_unwind(AssertUnwindSafe(|| harness::check(bytes)));
    let fail = match r {
        Ok(Ok(o)) => {
            *counts
                .entry(match o {
                    Outcome::Built => "built",
                    Outcome::FormatError => "format error",
                    Outcome::ModelError => "model error",
                })
                .or_default() += 1;
            return;
        }
        Ok(Err(violation)) => violation,
        Err(p) => format!(
            "panic: {}",
            p.downcast_ref::<String>().cloned().or(p.downcast_ref::<&str>().map(|s| s.to_string())).unwrap_or_default()
        ),
    };
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("reliability_fuzz");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{kind}-{seed:016x}.safetensors"));
    std::fs::write(&path, &keep).unwrap();
    panic!("{kind} seed {seed:#x}: {fail} (input written to {})", path.display());
}

fn report(kind: &str, n: usize, t: Instant, counts: &BTreeMap<&'static str, usize>) {
    eprintln!("{kind}: {n} inputs in {:.1} s, no crash: {counts:?}", t.elapsed().as_secs_f64());
}

/// The real synth-b0 header as JSON, with its metadata.
fn real_header() -> Map<String, Value> {
    let bytes = common::synth_weights("efficientnet_b0");
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    serde_json::from_slice(&bytes[8..8 + n]).expect("header JSON")
}

const DTYPES: &[&str] = &["F32", "F16", "BF16", "F64", "I64", "I32", "I8", "U8", "BOOL", "F8_E4M3", "F4", "XYZ"];
const KEYS: &[&str] = &["arch", "classes", "gate_threshold", "image_mean", "image_std", "other"];
const VALUES: &[&str] = &[
    "efficientnet_b0",
    "efficientnet_lite0",
    "EfficientNet_B0",
    "",
    "background,person",
    "background,person,car",
    "background",
    ",,,,,,,,",
    "0.5",
    "1.0",
    "-0",
    "nan",
    "1e40",
    "0.485,0.456,0.406",
    "0,0,0",
    "1,2,3,4",
    "\u{0}\u{ffff}",
    "人,车",
];

fn dtype_size_bits(d: &str) -> Option<u64> {
    Some(match d {
        "F64" | "I64" => 64,
        "F32" | "I32" => 32,
        "F16" | "BF16" => 16,
        "I8" | "U8" | "BOOL" | "F8_E4M3" => 8,
        "F4" => 4,
        _ => return None,
    })
}

fn shape_of(t: &Value) -> Vec<u64> {
    t["shape"].as_array().map(|a| a.iter().filter_map(|d| d.as_u64()).collect()).unwrap_or_default()
}

/// One structured mutation of the header's tensor table or metadata.
fn mutate_header(h: &mut Map<String, Value>, r: &mut Rng) {
    let names: Vec<String> = h.keys().filter(|k| *k != "__metadata__").cloned().collect();
    let name = r.pick(&names).clone();
    match r.below(9) {
        0 => {
            h.remove(&name);
        }
        1 => {
            // Rename: to another tensor's name (a swap), a near miss, or junk.
            let other = r.pick(&names).clone();
            let t = h.remove(&name).unwrap();
            let new = match r.below(3) {
                0 => {
                    if let Some(o) = h.remove(&other) {
                        h.insert(name.clone(), o);
                    }
                    other
                }
                1 => format!("{name}x"),
                _ => name.replace(".weight", ".bias"),
            };
            h.insert(new, t);
        }
        2 => {
            let t = h[&name].clone();
            h.insert(format!("{name}.copy"), t);
        }
        3 => {
            let mut s = shape_of(&h[&name]);
            let dims = [0u64, 1, 2, 3, 4, 7, 8, 40, 1280, 1 << 20, 1 << 40, u32::MAX as u64 + 8, u64::MAX];
            match r.below(4) {
                0 if !s.is_empty() => {
                    let i = r.below(s.len());
                    s[i] = *r.pick(&dims);
                }
                1 => s.push(*r.pick(&dims)),
                2 if !s.is_empty() => {
                    s.pop();
                }
                _ => s.reverse(),
            }
            h.get_mut(&name).unwrap()["shape"] = json!(s);
        }
        4 => {
            h.get_mut(&name).unwrap()["dtype"] = json!(*r.pick(DTYPES));
        }
        5 => {
            // Metadata: set, remove or replace with a random string.
            let md = h.entry("__metadata__").or_insert_with(|| json!({}));
            if let Some(md) = md.as_object_mut() {
                let key = (*r.pick(KEYS)).to_string();
                match r.below(3) {
                    0 => {
                        md.remove(&key);
                    }
                    1 => {
                        md.insert(key, json!(*r.pick(VALUES)));
                    }
                    _ => {
                        let n = r.below(12);
                        let s: String = (0..n).map(|_| *r.pick(&[',', 'a', '0', '.', '-', 'e', ' ', 'é'])).collect();
                        md.insert(key, json!(s));
                    }
                }
            }
        }
        6 => {
            // The class count from the first head: widths that are not whole classes, one
            // class, many classes.
            let head = "head.classification_head.module_list.0.weight";
            if let Some(t) = h.get_mut(head) {
                let mut s = shape_of(t);
                if !s.is_empty() {
                    s[0] = *r.pick(&[0, 1, 4, 6, 7, 12, 400, 1 << 40]);
                    t["shape"] = json!(s);
                }
            }
        }
        7 => {
            let t = h.get_mut(&name).unwrap();
            t["data_offsets"] = json!([r.below(1000), r.below(1 << 26)]);
        }
        _ => {
            h.insert(name, r.pick(&[json!(null), json!(1), json!("x"), json!([]), json!({"dtype": "F32"})]).clone());
        }
    }
}

/// Make `data_offsets` consistent with the (mutated) shapes and dtypes, in the original
/// offset order; `None` when a size does not fit.
fn relayout(h: &mut Map<String, Value>) -> Option<()> {
    let mut order: Vec<(u64, String)> = h
        .iter()
        .filter(|(k, _)| *k != "__metadata__")
        .map(|(k, t)| (t["data_offsets"][0].as_u64().unwrap_or(0), k.clone()))
        .collect();
    order.sort();
    let mut at = 0u64;
    for (_, k) in order {
        let t = h.get_mut(&k)?.as_object_mut()?;
        let bits = dtype_size_bits(t.get("dtype")?.as_str()?)?;
        let n = shape_of(&Value::Object(t.clone())).iter().try_fold(1u64, |a, d| a.checked_mul(*d))?;
        let size = n.checked_mul(bits)?.div_ceil(8);
        let end = at.checked_add(size).filter(|e| *e <= harness::MAX_DATA as u64)?;
        t.insert("data_offsets".into(), json!([at, end]));
        at = end;
    }
    Some(())
}

#[test]
fn fuzz_structured_header_mutations() {
    let base = real_header();
    let limit = budget();
    let (t, mut n, mut counts) = (Instant::now(), 0usize, BTreeMap::new());
    // The unmutated header builds: the generator starts from a file that reaches the end.
    assert_eq!(harness::check(harness::header_to_file(&serde_json::to_vec(&base).unwrap())), Ok(Outcome::Built));
    while n < 20_000 && t.elapsed() < limit {
        let seed = 0x5eed_0000 + n as u64;
        let mut r = Rng(SplitMix64(seed));
        let mut h = base.clone();
        for _ in 0..1 + r.below(3) {
            mutate_header(&mut h, &mut r);
        }
        if r.chance(0.8) {
            let _ = relayout(&mut h);
        }
        one("structured", seed, harness::header_to_file(&serde_json::to_vec(&h).unwrap()), &mut counts);
        n += 1;
    }
    report("structured header mutations", n, t, &counts);
    assert!(
        counts.get("model error").copied().unwrap_or(0) > n / 4,
        "the generator reaches the model builder: {counts:?}"
    );
}

/// Small safetensors files: a few tensors (among them the two whose shapes give widths) and
/// metadata.
fn small_seeds() -> Vec<Vec<u8>> {
    let f = |name: &str, shape: &[usize]| {
        let n: usize = shape.iter().product();
        common::f32_tensor(name, shape, &vec![0.25; n])
    };
    let head = "head.classification_head.module_list.0.weight";
    let meta = [("arch", "efficientnet_b0"), ("classes", "background,person")];
    vec![
        common::serialize(&[f(head, &[8, 40, 3, 3]), f("gate.conv.weight", &[256, 1280, 1, 1])], &meta),
        common::serialize(&[f(head, &[8, 40, 3, 3]), f("gate.conv.weight", &[4, 1280, 1, 1])], &[]),
        common::serialize(&[f("backbone.features.0.0.weight", &[32, 3, 3, 3]), f("x", &[1])], &meta),
        common::serialize(&[], &meta),
    ]
}

/// Byte-level mutations: flip, set, insert, delete, splice, truncate, rewrite the length.
fn mutate_bytes(b: &mut Vec<u8>, r: &mut Rng) {
    if b.is_empty() {
        b.push(0);
    }
    match r.below(7) {
        0 => {
            let i = r.below(b.len());
            b[i] ^= 1 << r.below(8);
        }
        1 => {
            let i = r.below(b.len());
            b[i] = *r.pick(&[0, 0xff, b'"', b'{', b'}', b'[', b']', b',', b':', b'0', b'9', b'-', b'e']);
        }
        2 => {
            let i = r.below(b.len());
            let v = r.below(256) as u8;
            b.insert(i, v);
        }
        3 => {
            let i = r.below(b.len());
            let n = r.below(16).min(b.len() - i);
            b.drain(i..i + n);
        }
        4 => {
            let (i, j) = (r.below(b.len()), r.below(b.len()));
            let n = r.below(32).min(b.len() - i.max(j));
            let piece = b[i..i + n].to_vec();
            b.splice(j..j + n, piece);
        }
        5 => {
            let n = r.below(b.len() + 1);
            b.truncate(n);
        }
        _ if b.len() >= 8 => {
            let n = u64::from_le_bytes(b[..8].try_into().unwrap());
            let v =
                *r.pick(&[0, 1, n.wrapping_sub(1), n.wrapping_add(1), b.len() as u64, u64::MAX, 1 << 32, 100_000_001]);
            b[..8].copy_from_slice(&v.to_le_bytes());
        }
        _ => b.clear(),
    }
}

#[test]
fn fuzz_byte_mutations_of_small_files() {
    let seeds = small_seeds();
    let limit = budget();
    let (t, mut n, mut counts) = (Instant::now(), 0usize, BTreeMap::new());
    while n < 200_000 && t.elapsed() < limit {
        let seed = 0xb17e_0000 + n as u64;
        let mut r = Rng(SplitMix64(seed));
        let mut b = r.pick(&seeds).clone();
        for _ in 0..1 + r.below(4) {
            mutate_bytes(&mut b, &mut r);
        }
        one("bytes", seed, b, &mut counts);
        n += 1;
    }
    report("byte mutations of small files", n, t, &counts);
    assert!(n >= 1000, "too few inputs in the time budget: {n}");
}

#[test]
fn fuzz_byte_mutations_of_the_real_header() {
    let text = serde_json::to_vec(&real_header()).unwrap();
    let limit = budget();
    let (t, mut n, mut counts) = (Instant::now(), 0usize, BTreeMap::new());
    while n < 20_000 && t.elapsed() < limit {
        let seed = 0x7e47_0000 + n as u64;
        let mut r = Rng(SplitMix64(seed));
        let mut h = text.clone();
        for _ in 0..1 + r.below(3) {
            // Mutate past the 8-byte length field `mutate_bytes` knows about.
            let mut tail = h.split_off(8.min(h.len()));
            mutate_bytes(&mut tail, &mut r);
            h.extend(tail);
        }
        one("header-bytes", seed, harness::header_to_file(&h), &mut counts);
        n += 1;
    }
    report("byte mutations of the real header", n, t, &counts);
}

/// The seed corpus for `cargo fuzz run weights_header` / `weights_raw` (see
/// docs/RELIABILITY.md): the real headers and the small files.
#[test]
#[ignore = "writes fuzz/corpus/; run before cargo fuzz"]
fn write_fuzz_corpus() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    let hdir = root.join("weights_header");
    let rdir = root.join("weights_raw");
    std::fs::create_dir_all(&hdir).unwrap();
    std::fs::create_dir_all(&rdir).unwrap();
    for config in ["efficientnet_b0", "efficientnet_b0_c3w64", "efficientnet_lite0"] {
        let bytes = common::synth_weights(config);
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        std::fs::write(hdir.join(format!("{config}.json")), &bytes[8..8 + n]).unwrap();
    }
    for (i, s) in small_seeds().into_iter().enumerate() {
        std::fs::write(rdir.join(format!("small{i}.safetensors")), s).unwrap();
    }
}
