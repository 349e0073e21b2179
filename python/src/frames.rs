//! Frames handed over from Python: arrays read in place through the buffer protocol (no
//! copy) and image files decoded here, with the GIL released.

use std::path::PathBuf;

use gated_ssd::FrameSource;
use pyo3::buffer::PyBuffer;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyString;

/// A C-contiguous `HxWx3` `uint8` buffer.
pub struct BufferFrame<'a> {
    pub data: &'a [u8],
    pub width: u32,
    pub height: u32,
}

fn pack(p: &[u8]) -> u32 {
    p[0] as u32 | (p[1] as u32) << 8 | (p[2] as u32) << 16
}

impl FrameSource for BufferFrame<'_> {
    fn dimensions(&self) -> (u32, u32) {
        (self.width, self.height)
    }
    fn rgb(&self, x: u32, y: u32) -> u32 {
        pack(&self.data[(y as usize * self.width as usize + x as usize) * 3..])
    }
    fn rgb_row(&self, y: u32, xs: &[u32], out: &mut [u32]) {
        let line = self.width as usize * 3;
        let row = &self.data[y as usize * line..][..line];
        for (o, &x) in out.iter_mut().zip(xs) {
            *o = pack(&row[x as usize * 3..]);
        }
    }
}

/// One element of `frames` as given: an array's buffer (held for the call) or an image file.
pub enum Given {
    Buffer { buf: PyBuffer<u8>, width: u32, height: u32 },
    Path(PathBuf),
}

/// The pixels of a buffer taken by [`take`]. The buffer stays exported for as long as `buf`
/// lives, so the memory stays valid; the caller must not write to the array during the call.
pub fn buffer_frame(buf: &PyBuffer<u8>, width: u32, height: u32) -> BufferFrame<'_> {
    // SAFETY: a C-contiguous buffer of `len_bytes` u8 (checked in `take`), alive while `buf`
    // is; a Python thread writing to it meanwhile would only change the pixels read
    // (documented on Detector.detect).
    let data = unsafe { std::slice::from_raw_parts(buf.buf_ptr() as *const u8, buf.len_bytes()) };
    BufferFrame { data, width, height }
}

/// Take `frames[i]`: a `str` path or a C-contiguous `HxWx3` `uint8` array (anything with the
/// buffer protocol; the Python layer makes strided numpy arrays contiguous first). Another
/// type is a `TypeError`, a wrong shape, dtype or layout a `ValueError`, naming `frames[i]`.
pub fn take(i: usize, item: &Bound<'_, PyAny>) -> PyResult<Given> {
    if let Ok(s) = item.cast::<PyString>() {
        return Ok(Given::Path(PathBuf::from(s.to_cow()?.into_owned())));
    }
    let untyped = pyo3::buffer::PyUntypedBuffer::get(item).map_err(|_| {
        let ty = item.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into());
        PyTypeError::new_err(format!(
            "frames[{i}]: expected an HxWx3 uint8 numpy array, a path or a PIL image, got {ty}"
        ))
    })?;
    let shape = untyped.shape().to_vec();
    if shape.len() != 3 || shape[2] != 3 {
        return Err(PyValueError::new_err(format!("frames[{i}]: expected an HxWx3 array (RGB), got shape {shape:?}")));
    }
    if shape[0] > u32::MAX as usize || shape[1] > u32::MAX as usize {
        return Err(PyValueError::new_err(format!("frames[{i}]: shape {shape:?} is too large")));
    }
    let format = untyped.format().to_string_lossy().into_owned();
    let buf = untyped.into_typed::<u8>().map_err(|_| {
        PyValueError::new_err(format!("frames[{i}]: expected dtype uint8, got buffer format {format:?}"))
    })?;
    if !buf.is_c_contiguous() {
        return Err(PyValueError::new_err(format!("frames[{i}]: the array must be C-contiguous")));
    }
    Ok(Given::Buffer { buf, width: shape[1] as u32, height: shape[0] as u32 })
}
