//! Shared test helpers: GPU contexts (one shared, or one per test thread), the synth-v1 weight
//! generator (the Rust twin of `tools/fixtures/make_goldens.py`), fixture loading and
//! comparisons with stated tolerances.
#![allow(dead_code)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use gated_ssd::GpuContext;
use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;

pub fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

/// One context for the whole test binary (tests run in parallel threads and share it): tests
/// that load detectors of the same model share its compiled pipelines through the driver.
pub fn ctx() -> Arc<GpuContext> {
    static CTX: OnceLock<Arc<GpuContext>> = OnceLock::new();
    CTX.get_or_init(|| {
        let c = GpuContext::new().expect("a GPU adapter (install mesa-vulkan-drivers for lavapipe)");
        eprintln!("adapter: {}", c.report());
        c
    })
    .clone()
}

/// A context no other running test uses: its own device and queue, for tests that compile
/// pipelines the other tests running beside them do not (tests/kernels.rs, tests/golden.rs'
/// one test per model). lavapipe compiles the pipelines of one device one at a time (measured:
/// two test threads on one context keep 1.1 of 2 cores busy), so such tests keep every core
/// busy only on a device each. A test thread leases a context
/// for its life and hands it back when it ends, so the next test reuses its device and
/// compiled pipelines.
pub fn leased_ctx() -> Arc<GpuContext> {
    static FREE: Mutex<Vec<Arc<GpuContext>>> = Mutex::new(Vec::new());
    struct Lease(Arc<GpuContext>);
    impl Drop for Lease {
        fn drop(&mut self) {
            FREE.lock().unwrap_or_else(|e| e.into_inner()).push(self.0.clone());
        }
    }
    thread_local! {
        static LEASE: Lease = {
            let free = FREE.lock().unwrap_or_else(|e| e.into_inner()).pop();
            Lease(free.unwrap_or_else(|| {
                let c = GpuContext::new().expect("a GPU adapter (install mesa-vulkan-drivers for lavapipe)");
                eprintln!("adapter: {}", c.report());
                c
            }))
        };
    }
    LEASE.with(|l| l.0.clone())
}

// ---- synth-v1 -------------------------------------------------------------------------

pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for &b in bytes {
        h = (h ^ b as u64).wrapping_mul(0x100000001b3);
    }
    h
}

pub struct SplitMix64(pub u64);

impl SplitMix64 {
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^ (z >> 31)
    }

    /// Uniform in [-1, 1), exactly as synth-v1 (24 bits).
    pub fn symmetric(&mut self) -> f32 {
        let u = (self.next() >> 40) as f32;
        2.0f32 * (u * (1.0f32 / 16_777_216.0)) - 1.0f32
    }
}

/// The synth-v1 values of one tensor.
pub fn synth_tensor(name: &str, shape: &[usize], seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64(fnv1a64(name.as_bytes()) ^ seed);
    let n: usize = shape.iter().product();
    let s: Vec<f32> = (0..n).map(|_| rng.symmetric()).collect();
    if shape.len() >= 2 {
        let fan_in: usize = shape[1..].iter().product();
        let a = (3.0f64 / fan_in as f64).sqrt() as f32;
        s.into_iter().map(|v| v * a).collect()
    } else if name.ends_with("weight") {
        s.into_iter().map(|v| 1.0f32 + v * 0.5f32).collect()
    } else if name.ends_with("bias") {
        s.into_iter().map(|v| v * 0.1f32).collect()
    } else {
        panic!("synth-v1 does not cover {name}")
    }
}

/// A tensor to serialise: name, shape, dtype and little-endian bytes.
pub struct OwnedTensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub dtype: Dtype,
    pub data: Vec<u8>,
}

pub fn f32_tensor(name: &str, shape: &[usize], v: &[f32]) -> OwnedTensor {
    OwnedTensor { name: name.into(), shape: shape.to_vec(), dtype: Dtype::F32, data: bytemuck::cast_slice(v).to_vec() }
}

pub fn serialize(tensors: &[OwnedTensor], metadata: &[(&str, &str)]) -> Vec<u8> {
    let views: Vec<(String, TensorView)> = tensors
        .iter()
        .map(|t| (t.name.clone(), TensorView::new(t.dtype, t.shape.clone(), &t.data).expect("valid tensor")))
        .collect();
    let md: HashMap<String, String> = metadata.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
    safetensors::serialize(views, Some(md)).expect("serialise")
}

pub struct Manifest {
    pub json: serde_json::Value,
    pub tensors: Vec<(String, Vec<usize>, String)>,
}

pub fn manifest(config: &str) -> Manifest {
    let text = std::fs::read_to_string(fixtures().join(format!("synth_{config}.manifest.json"))).expect("manifest");
    let json: serde_json::Value = serde_json::from_str(&text).expect("manifest json");
    let tensors = json["tensors"]
        .as_array()
        .expect("tensors")
        .iter()
        .map(|t| {
            let name = t[0].as_str().unwrap().to_string();
            let shape = t[1].as_array().unwrap().iter().map(|d| d.as_u64().unwrap() as usize).collect();
            (name, shape, t[2].as_str().unwrap().to_string())
        })
        .collect();
    Manifest { json, tensors }
}

/// The full synth-v1 state dict of a fixture config as tensors (F32; BN stats from the
/// committed file).
pub fn synth_tensors(config: &str) -> (Vec<OwnedTensor>, Manifest) {
    let m = manifest(config);
    let seed = m.json["seed"].as_u64().unwrap();
    let bn_bytes = std::fs::read(fixtures().join(m.json["bnstats"].as_str().unwrap())).expect("bnstats");
    let bn = SafeTensors::deserialize(&bn_bytes).expect("bnstats safetensors");
    let mut out = Vec::new();
    for (name, shape, dtype) in &m.tensors {
        if name.ends_with("num_batches_tracked") {
            out.push(OwnedTensor { name: name.clone(), shape: shape.clone(), dtype: Dtype::I64, data: vec![0u8; 8] });
            assert_eq!(dtype, "I64");
        } else if name.ends_with("running_mean") || name.ends_with("running_var") {
            let t = bn.tensor(name).expect("bn stat");
            out.push(OwnedTensor {
                name: name.clone(),
                shape: shape.clone(),
                dtype: Dtype::F32,
                data: t.data().to_vec(),
            });
        } else {
            out.push(f32_tensor(name, shape, &synth_tensor(name, shape, seed)));
        }
    }
    (out, m)
}

/// synth-v1 weights file bytes of a fixture config, with its arch/classes metadata.
pub fn synth_weights(config: &str) -> Vec<u8> {
    let (tensors, m) = synth_tensors(config);
    let classes: Vec<String> =
        m.json["classes"].as_array().unwrap().iter().map(|c| c.as_str().unwrap().to_string()).collect();
    let classes = classes.join(",");
    serialize(&tensors, &[("arch", m.json["arch"].as_str().unwrap()), ("classes", &classes)])
}

// ---- goldens --------------------------------------------------------------------------

pub struct Golden {
    bytes: Vec<u8>,
}

impl Golden {
    pub fn open(config: &str) -> Self {
        Golden { bytes: std::fs::read(fixtures().join(format!("golden_{config}.safetensors"))).expect("golden file") }
    }

    fn st(&self) -> SafeTensors<'_> {
        SafeTensors::deserialize(&self.bytes).expect("golden safetensors")
    }

    pub fn has(&self, name: &str) -> bool {
        self.st().tensor(name).is_ok()
    }

    pub fn metadata(&self, key: &str) -> String {
        let (_, md) = SafeTensors::read_metadata(&self.bytes).unwrap();
        md.metadata().as_ref().and_then(|m| m.get(key).cloned()).unwrap_or_default()
    }

    /// A tensor as f32 (F32, F16 or I64 stored).
    pub fn get(&self, name: &str) -> (Vec<usize>, Vec<f32>) {
        let st = self.st();
        let t = st.tensor(name).unwrap_or_else(|_| panic!("golden tensor {name}"));
        let v = match t.dtype() {
            Dtype::F32 => t.data().chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect(),
            Dtype::F16 => t.data().chunks_exact(2).map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
            Dtype::I64 => t.data().chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().unwrap()) as f32).collect(),
            d => panic!("unexpected dtype {d:?}"),
        };
        (t.shape().to_vec(), v)
    }

    pub fn images(&self) -> Vec<PathBuf> {
        let list: Vec<String> = serde_json::from_str(&self.metadata("images")).unwrap();
        list.iter().map(|n| fixtures().join("images").join(n)).collect()
    }
}

/// Max |a - b| over max |b| (the error relative to the tensor's scale).
pub fn scaled_error(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    let scale = b.iter().fold(0f64, |m, v| m.max(v.abs() as f64)).max(1e-30);
    let err = a.iter().zip(b).fold(0f64, |m, (x, y)| m.max((*x as f64 - *y as f64).abs()));
    err / scale
}

/// Assert `scaled_error(ours, golden) <= tol`, naming the tensor.
pub fn assert_close(what: &str, ours: &[f32], golden: &[f32], tol: f64) {
    let e = scaled_error(ours, golden);
    eprintln!("{what}: max |ours - torch| / max |torch| = {e:.2e} (tolerance {tol:.0e})");
    assert!(e <= tol, "{what}: scaled error {e:.3e} exceeds {tol:.0e}");
}

pub fn load_image(path: &Path) -> image::DynamicImage {
    image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}
