//! Every failure the library reports: typed, with the context (file, tensor, layer, frame) a
//! caller needs to act on it. The library never panics on bad input.

use std::path::PathBuf;

/// Result alias used throughout the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// What went wrong while reading a weights file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WeightsProblem {
    #[error("cannot read the file: {0}")]
    Io(String),
    #[error("not a valid safetensors file: {0}")]
    Format(String),
    #[error("unknown arch {found:?} (known: {known})")]
    UnknownArch { found: String, known: String },
    #[error("tensor {tensor:?} is missing")]
    Missing { tensor: String },
    #[error("tensor {tensor:?} is not part of the {arch} model")]
    Unexpected { tensor: String, arch: String },
    #[error("tensor {tensor:?} has shape {found:?}, expected {expected}")]
    Shape { tensor: String, expected: String, found: Vec<usize> },
    #[error("tensor {tensor:?} has dtype {found}, expected F32, F16 or BF16")]
    Dtype { tensor: String, found: String },
    #[error("tensor {tensor:?} holds a non-finite value ({value}) at element {index}")]
    NonFinite { tensor: String, index: usize, value: f32 },
    #[error("metadata {key:?}: {reason}")]
    Metadata { key: String, reason: String },
}

/// Every error of the crate.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("weights {file}: {problem}")]
    Weights { file: String, problem: WeightsProblem },

    #[error("no GPU adapter found{filter}. {hint}")]
    NoAdapter { filter: String, hint: &'static str },

    #[error("GPU device request failed on {adapter}: {reason}")]
    DeviceRequest { adapter: String, reason: String },

    #[error("the GPU lacks what gated-ssd needs: {0}")]
    Unsupported(String),

    #[error("GPU out of memory while {context}")]
    OutOfMemory { context: String },

    #[error("GPU device lost ({reason}); create a new GpuContext and Detector")]
    DeviceLost { reason: String },

    #[error("GPU error in {context}: {message}")]
    Gpu { context: String, message: String },

    #[error("image {index}: {reason}")]
    Image { index: usize, reason: String },

    #[error("image {path}: {reason}")]
    ImageFile { path: PathBuf, reason: String },

    /// A frame tagged with a camera a [`crate::Cameras`] does not have.
    #[error("camera {camera} is unknown (cameras are 0..{cameras})")]
    UnknownCamera { camera: usize, cameras: usize },

    /// A camera given two frames in one [`crate::Cameras::step`].
    #[error("camera {camera} has two frames in one step (one frame per camera and step)")]
    DuplicateCamera { camera: usize },

    #[error("invalid option {option}: {reason}")]
    InvalidOption { option: &'static str, reason: String },

    /// A shipped file was found in none of the places [`crate::locate`] searches.
    #[error("no {what} found; looked in, in order: {}{}", list_places(tried), env_hint(*env))]
    NotFound { what: &'static str, env: Option<&'static str>, tried: Vec<crate::locate::Place> },

    #[error("{context}: {source}")]
    Io {
        context: String,
        #[source]
        source: std::io::Error,
    },
}

fn list_places(tried: &[crate::locate::Place]) -> String {
    tried.iter().map(|p| p.to_string()).collect::<Vec<_>>().join(", ")
}

fn env_hint(env: Option<&str>) -> String {
    env.map_or(String::new(), |v| format!(". Give the path explicitly or set {v}"))
}

impl Error {
    pub(crate) fn weights(file: &str, problem: WeightsProblem) -> Self {
        Error::Weights { file: file.to_string(), problem }
    }

    /// Whether the GPU context that produced this error is unusable and must be recreated.
    pub fn is_device_lost(&self) -> bool {
        matches!(self, Error::DeviceLost { .. })
    }
}
