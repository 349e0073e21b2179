//! Safetensors weights, memory-mapped, looked up through one name table with shape and dtype
//! checks. Every problem names the file and the tensor.

use std::collections::{BTreeSet, HashMap};
use std::path::Path;
use std::sync::Mutex;

use safetensors::tensor::{Dtype, Metadata, TensorInfo};
use safetensors::SafeTensors;

use crate::error::{Error, Result, WeightsProblem};

enum Storage {
    #[cfg(not(target_arch = "wasm32"))]
    Mapped(memmap2::Mmap),
    Owned(Vec<u8>),
}

impl Storage {
    fn bytes(&self) -> &[u8] {
        match self {
            #[cfg(not(target_arch = "wasm32"))]
            Storage::Mapped(m) => m,
            Storage::Owned(v) => v,
        }
    }

    /// The whole file, memory-mapped.
    #[cfg(not(target_arch = "wasm32"))]
    fn map(file: &std::fs::File) -> std::io::Result<Self> {
        // SAFETY: the map is read-only; a file truncated under us while mapped is the one
        // case memmap cannot guard against, as with every mmap-based loader.
        unsafe { memmap2::Mmap::map(file) }.map(Storage::Mapped)
    }

    /// The whole file, read (wasm32 has no file mapping; in a browser it has no files either,
    /// so this reports std's "unsupported" error, and pages load weights from bytes).
    #[cfg(target_arch = "wasm32")]
    fn map(mut file: &std::fs::File) -> std::io::Result<Self> {
        let mut v = Vec::new();
        std::io::Read::read_to_end(&mut file, &mut v)?;
        Ok(Storage::Owned(v))
    }
}

/// An opened weights file: header parsed, data left in place until a tensor is taken.
pub struct WeightFile {
    name: String,
    storage: Storage,
    data_start: usize,
    tensors: HashMap<String, TensorInfo>,
    metadata: HashMap<String, String>,
    taken: Mutex<BTreeSet<String>>,
}

impl std::fmt::Debug for WeightFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WeightFile").field("name", &self.name).field("tensors", &self.tensors.len()).finish()
    }
}

impl WeightFile {
    /// Memory-map and parse a safetensors file.
    pub fn open(path: &Path) -> Result<Self> {
        let name = path.display().to_string();
        let io = |e: std::io::Error| Error::weights(&name, WeightsProblem::Io(e.to_string()));
        let file = std::fs::File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        if len < 8 {
            return Err(Error::weights(
                &name,
                WeightsProblem::Format(format!("file is {len} bytes, too short for a header")),
            ));
        }
        let storage = Storage::map(&file).map_err(io)?;
        Self::parse(name, storage)
    }

    /// Parse a safetensors file held in memory; `name` is used in error messages.
    pub fn from_bytes(bytes: Vec<u8>, name: &str) -> Result<Self> {
        Self::parse(name.to_string(), Storage::Owned(bytes))
    }

    fn parse(name: String, storage: Storage) -> Result<Self> {
        let (header_len, meta): (usize, Metadata) = SafeTensors::read_metadata(storage.bytes())
            .map_err(|e| Error::weights(&name, WeightsProblem::Format(format!("{e:?}"))))?;
        let metadata = meta.metadata().clone().unwrap_or_default();
        let tensors: HashMap<String, TensorInfo> = meta.tensors().into_iter().map(|(k, v)| (k, v.clone())).collect();
        // A zero-element tensor costs no bytes whatever its other dimensions claim
        // (`[2^40, 0, 3, 3]`), and widths are read from shapes: refuse empty tensors (none of
        // these models has one) so every dimension stays bounded by the file's size.
        if let Some((t, info)) = tensors.iter().filter(|(_, i)| i.shape.contains(&0)).min_by_key(|(k, _)| *k) {
            return Err(Error::weights(
                &name,
                WeightsProblem::Shape {
                    tensor: t.clone(),
                    expected: "at least one element".into(),
                    found: info.shape.clone(),
                },
            ));
        }
        Ok(WeightFile {
            name,
            storage,
            data_start: 8 + header_len,
            tensors,
            metadata,
            taken: Mutex::new(BTreeSet::new()),
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// The `__metadata__` map (empty when absent).
    pub fn metadata(&self) -> &HashMap<String, String> {
        &self.metadata
    }

    pub fn contains(&self, tensor: &str) -> bool {
        self.tensors.contains_key(tensor)
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(|s| s.as_str())
    }

    pub(crate) fn err(&self, problem: WeightsProblem) -> Error {
        Error::weights(&self.name, problem)
    }

    /// Shape of a tensor, or a `Missing` error.
    pub fn shape(&self, tensor: &str) -> Result<&[usize]> {
        self.tensors
            .get(tensor)
            .map(|t| t.shape.as_slice())
            .ok_or_else(|| self.err(WeightsProblem::Missing { tensor: tensor.to_string() }))
    }

    /// Read a tensor as f32 after checking its shape and dtype and that every value is finite.
    pub fn take(&self, tensor: &str, expected: &[usize]) -> Result<Vec<f32>> {
        let info =
            self.tensors.get(tensor).ok_or_else(|| self.err(WeightsProblem::Missing { tensor: tensor.to_string() }))?;
        if info.shape != expected {
            return Err(self.err(WeightsProblem::Shape {
                tensor: tensor.to_string(),
                expected: format!("{expected:?}"),
                found: info.shape.clone(),
            }));
        }
        let (a, b) = info.data_offsets;
        let raw = &self.storage.bytes()[self.data_start + a..self.data_start + b];
        let values: Vec<f32> = match info.dtype {
            Dtype::F32 => raw.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
            Dtype::F16 => raw.chunks_exact(2).map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
            Dtype::BF16 => raw.chunks_exact(2).map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32()).collect(),
            other => {
                return Err(self.err(WeightsProblem::Dtype { tensor: tensor.to_string(), found: format!("{other:?}") }))
            }
        };
        if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(self.err(WeightsProblem::NonFinite { tensor: tensor.to_string(), index, value }));
        }
        if let Ok(mut t) = self.taken.lock() {
            t.insert(tensor.to_string());
        }
        Ok(values)
    }

    /// Refuse tensors the model does not use (BatchNorm's `num_batches_tracked` aside).
    pub fn check_all_used(&self, arch: &str) -> Result<()> {
        let taken = self.taken.lock().map(|t| t.clone()).unwrap_or_default();
        let mut extra: Vec<&String> =
            self.tensors.keys().filter(|k| !taken.contains(*k) && !k.ends_with("num_batches_tracked")).collect();
        extra.sort();
        match extra.first() {
            Some(t) => Err(self.err(WeightsProblem::Unexpected { tensor: t.to_string(), arch: arch.to_string() })),
            None => Ok(()),
        }
    }
}
