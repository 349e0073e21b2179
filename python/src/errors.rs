//! The library's errors as Python exceptions: one class per kind under `GatedSsdError`, with
//! the Rust message (file, tensor, frame, adapter) and the fields a caller can act on.

use gated_ssd::Error;
use pyo3::exceptions::{PyException, PyValueError};
use pyo3::prelude::*;

pyo3::create_exception!(
    gated_ssd,
    GatedSsdError,
    PyException,
    "Base class of every error gated_ssd raises for its own reasons."
);
pyo3::create_exception!(
    gated_ssd,
    WeightsError,
    GatedSsdError,
    "A weights file is missing, unreadable, or not a model this engine runs (`file` names it)."
);
pyo3::create_exception!(
    gated_ssd,
    ImageError,
    GatedSsdError,
    "One frame could not be processed (`index` is its position, `path` its file when it came from one)."
);
pyo3::create_exception!(
    gated_ssd,
    DeviceError,
    GatedSsdError,
    "No usable GPU adapter, or the GPU failed (device lost, out of memory)."
);

/// The exception for `e`, with its fields as attributes. `index` is the frame's position in
/// the caller's list (the library's own index counts only the frames that reached the GPU).
pub fn to_py(py: Python<'_>, e: Error, index: Option<usize>) -> PyErr {
    let msg = match (&e, index) {
        (Error::Image { reason, .. }, Some(i)) => format!("image {i}: {reason}"),
        _ => e.to_string(),
    };
    let err = match &e {
        Error::Weights { .. } => WeightsError::new_err(msg),
        Error::Image { .. } | Error::ImageFile { .. } => ImageError::new_err(msg),
        Error::NoAdapter { .. }
        | Error::DeviceRequest { .. }
        | Error::Unsupported(_)
        | Error::OutOfMemory { .. }
        | Error::DeviceLost { .. }
        | Error::Gpu { .. } => DeviceError::new_err(msg),
        Error::InvalidOption { .. } => PyValueError::new_err(msg),
        _ => GatedSsdError::new_err(msg),
    };
    let value = err.value(py);
    // Attributes are best effort: an exception without them still carries the message.
    let _ = match &e {
        Error::Weights { file, .. } => value.setattr("file", file),
        Error::ImageFile { path, .. } => {
            value.setattr("path", path.display().to_string()).and_then(|_| value.setattr("index", index))
        }
        Error::Image { index: own, .. } => {
            value.setattr("path", py.None()).and_then(|_| value.setattr("index", index.unwrap_or(*own)))
        }
        Error::DeviceLost { .. } => value.setattr("device_lost", true),
        _ => Ok(()),
    };
    err
}
