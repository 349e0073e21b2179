//! Frames handed over from Python: numpy arrays read in place (no copy) and image files
//! decoded here, with the GIL released.

use std::path::PathBuf;

use gated_ssd::FrameSource;
use numpy::ndarray::{ArrayView3, Axis};
use numpy::{PyArray3, PyArrayMethods, PyReadonlyArray3, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyString;

/// An `HxWx3` `uint8` array, any strides.
pub struct ArrayFrame<'a>(pub ArrayView3<'a, u8>);

fn pack(r: u8, g: u8, b: u8) -> u32 {
    r as u32 | (g as u32) << 8 | (b as u32) << 16
}

impl FrameSource for ArrayFrame<'_> {
    fn dimensions(&self) -> (u32, u32) {
        // Sizes were checked to fit u32 when the frame was taken.
        (self.0.len_of(Axis(1)) as u32, self.0.len_of(Axis(0)) as u32)
    }
    fn rgb(&self, x: u32, y: u32) -> u32 {
        let (x, y) = (x as usize, y as usize);
        pack(self.0[[y, x, 0]], self.0[[y, x, 1]], self.0[[y, x, 2]])
    }
    fn rgb_row(&self, y: u32, xs: &[u32], out: &mut [u32]) {
        let row = self.0.index_axis(Axis(0), y as usize);
        match row.as_slice() {
            // C-contiguous row: interleaved RGB, read directly.
            Some(raw) => {
                for (o, &x) in out.iter_mut().zip(xs) {
                    let p = &raw[x as usize * 3..][..3];
                    *o = pack(p[0], p[1], p[2]);
                }
            }
            None => {
                for (o, &x) in out.iter_mut().zip(xs) {
                    let x = x as usize;
                    *o = pack(row[[x, 0]], row[[x, 1]], row[[x, 2]]);
                }
            }
        }
    }
}

/// One element of `frames` as given: an array (borrowed for the call) or an image file.
pub enum Given<'py> {
    Array(PyReadonlyArray3<'py, u8>),
    Path(PathBuf),
}

/// Take `frames[i]`: a `str` path or an `HxWx3` `uint8` numpy array. Anything else is a
/// `TypeError`, a wrong shape or dtype a `ValueError`, both naming `frames[i]`.
pub fn take<'py>(i: usize, item: &Bound<'py, PyAny>) -> PyResult<Given<'py>> {
    if let Ok(s) = item.cast::<PyString>() {
        return Ok(Given::Path(PathBuf::from(s.to_cow()?.into_owned())));
    }
    let Ok(arr) = item.cast::<PyUntypedArray>() else {
        let ty = item.get_type().name()?;
        return Err(PyTypeError::new_err(format!(
            "frames[{i}]: expected an HxWx3 uint8 numpy array, a path or a PIL image, got {ty}"
        )));
    };
    let shape = arr.shape().to_vec();
    if shape.len() != 3 || shape[2] != 3 {
        return Err(PyValueError::new_err(format!("frames[{i}]: expected an HxWx3 array (RGB), got shape {shape:?}")));
    }
    if shape[0] > u32::MAX as usize || shape[1] > u32::MAX as usize {
        return Err(PyValueError::new_err(format!("frames[{i}]: shape {shape:?} is too large")));
    }
    let Ok(typed) = arr.cast::<PyArray3<u8>>() else {
        let dt = arr.dtype().to_string();
        return Err(PyValueError::new_err(format!(
            "frames[{i}]: expected dtype uint8, got {dt} (convert with .astype(numpy.uint8) after scaling to 0..255)"
        )));
    };
    let ro = typed
        .try_readonly()
        .map_err(|e| PyValueError::new_err(format!("frames[{i}]: cannot borrow the array: {e}")))?;
    Ok(Given::Array(ro))
}
