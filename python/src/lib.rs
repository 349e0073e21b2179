//! `gated_ssd._native`: the engine's Detector for Python. The pure-Python layer
//! (`gated_ssd/__init__.py`) finds the weights, converts PIL images and paths, and wraps the
//! tuples returned here in dataclasses; this module holds the GPU work, done with the GIL
//! released.

mod errors;
mod frames;

use std::sync::RwLock;

use gated_ssd::{Error, FrameSource, GateMode, GpuContext, GpuOptions, RawHeads, RunOptions};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyByteArray, PyList, PyTuple};

use errors::{to_py, DeviceError, GatedSsdError, ImageError, WeightsError};
use frames::{BufferFrame, Given};

/// Per input frame its result or why it failed, plus the raw head outputs when asked for
/// (frame indices counted over the caller's whole list).
type Outcome = (Vec<Result<gated_ssd::Frame, Error>>, Vec<RawHeads>);

fn gate_mode(name: &str) -> PyResult<GateMode> {
    match name {
        "gated" => Ok(GateMode::Gated),
        "ungated" => Ok(GateMode::Ungated),
        "off" => Ok(GateMode::Off),
        other => {
            Err(PyValueError::new_err(format!("gate_mode: {other:?} is not one of \"gated\", \"ungated\", \"off\"")))
        }
    }
}

fn gate_mode_name(m: GateMode) -> &'static str {
    match m {
        GateMode::Gated => "gated",
        GateMode::Ungated => "ungated",
        GateMode::Off => "off",
    }
}

/// The loaded model and its GPU plan (see `gated_ssd.Detector` for the documented API).
#[pyclass(frozen, module = "gated_ssd._native")]
struct Detector {
    // Setters need `&mut`; runs share the read side (the detector serialises them itself).
    inner: RwLock<gated_ssd::Detector>,
    weights: String,
}

#[pymethods]
impl Detector {
    #[new]
    #[pyo3(signature = (weights, gate_threshold=None, f16=false, adapter=None, gate_mode="gated", score_threshold=None, iou=0.45, max_detections=200, max_batch=6, early_gate=true, early_gate_threshold=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        weights: String,
        gate_threshold: Option<f32>,
        f16: bool,
        adapter: Option<String>,
        gate_mode: &str,
        score_threshold: Option<f32>,
        iou: f32,
        max_detections: usize,
        max_batch: u32,
        early_gate: bool,
        early_gate_threshold: Option<f32>,
    ) -> PyResult<Self> {
        let mut opts = gated_ssd::DetectorOptions {
            gate_threshold,
            early_gate,
            early_gate_threshold,
            gate: self::gate_mode(gate_mode)?,
            max_batch,
            // `False` leaves GATED_SSD_F16 in charge, as the CLI without --f16.
            f16_storage: f16.then_some(true),
            ..Default::default()
        };
        opts.postprocess.nms_iou = iou;
        opts.postprocess.max_detections = max_detections;
        let path = weights.clone();
        let built = py.detach(move || -> Result<gated_ssd::Detector, Error> {
            let mut gpu = GpuOptions::from_env()?;
            if let Some(a) = adapter {
                gpu.adapter_name = Some(a);
            }
            let ctx = GpuContext::with_options(&gpu)?;
            let mut det = gated_ssd::Detector::from_path(ctx, &path, opts)?;
            // The weights' recommended display score, as the CLI's default; torchvision's 0.01
            // when the file has none.
            let s = score_threshold.or(det.info().score_threshold).unwrap_or(0.01);
            det.set_score_threshold(s)?;
            Ok(det)
        });
        let det = built.map_err(|e| to_py(py, e, None))?;
        Ok(Detector { inner: RwLock::new(det), weights })
    }

    /// Per frame a tuple (width, height, gate_logits, gate_prob, dispatched, and the
    /// native-endian bytes of boxes f32 [N, 4], scores f32 [N], class ids i64 [N]; labels;
    /// early_gate_prob), or the ImageError instance of a frame that failed.
    fn detect<'py>(&self, py: Python<'py>, frames: &Bound<'py, PyAny>) -> PyResult<Vec<Py<PyAny>>> {
        let (results, _) = self.run(py, frames, false, None)?;
        results.into_iter().enumerate().map(|(i, r)| frame_to_py(py, i, r)).collect()
    }

    /// (per frame result as in `detect`, anchors, classes, and the native-endian bytes of
    /// gate_logits f32 [N, 2], frame_index i64 [K], loc f32 [K, A, 4], conf f32 [K, A, C]);
    /// every frame is dispatched where `force_dispatch[i]` is true.
    #[pyo3(signature = (frames, force_dispatch=None))]
    fn raw<'py>(
        &self,
        py: Python<'py>,
        frames: &Bound<'py, PyAny>,
        force_dispatch: Option<Vec<bool>>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let (results, raw) = self.run(py, frames, true, force_dispatch)?;
        let (anchors, classes) = {
            let d = self.read()?;
            (d.num_anchors(), d.classes().len())
        };
        let logits: Vec<f32> =
            results.iter().flat_map(|r| r.as_ref().ok().and_then(|f| f.gate_logits).unwrap_or([f32::NAN; 2])).collect();
        let index: Vec<u8> = raw.iter().flat_map(|r| (r.frame as i64).to_ne_bytes()).collect();
        let loc: Vec<f32> = raw.iter().flat_map(|r| r.loc.iter().copied()).collect();
        let conf: Vec<f32> = raw.iter().flat_map(|r| r.conf.iter().copied()).collect();
        let per_frame: Vec<Py<PyAny>> =
            results.into_iter().enumerate().map(|(i, r)| frame_to_py(py, i, r)).collect::<PyResult<_>>()?;
        let items: Vec<Py<PyAny>> = vec![
            PyList::new(py, per_frame)?.into_any().unbind(),
            anchors.into_pyobject(py)?.into_any().unbind(),
            classes.into_pyobject(py)?.into_any().unbind(),
            f32_bytes(py, &logits),
            PyByteArray::new(py, &index).into_any().unbind(),
            f32_bytes(py, &loc),
            f32_bytes(py, &conf),
        ];
        PyTuple::new(py, items)
    }

    #[getter]
    fn weights(&self) -> &str {
        &self.weights
    }

    /// Class names, background first.
    #[getter]
    fn classes(&self) -> PyResult<Vec<String>> {
        Ok(self.read()?.classes().to_vec())
    }

    #[getter]
    fn gate_threshold(&self) -> PyResult<f32> {
        Ok(self.read()?.gate_threshold())
    }

    #[setter]
    fn set_gate_threshold(&self, py: Python<'_>, t: f32) -> PyResult<()> {
        self.write(py, |d| d.set_gate_threshold(t))
    }

    /// The early gate's threshold, or None when the plan has no early gate.
    #[getter]
    fn early_gate_threshold(&self) -> PyResult<Option<f32>> {
        let d = self.read()?;
        Ok(d.has_early_gate().then(|| d.early_gate_threshold()))
    }

    #[getter]
    fn score_threshold(&self) -> PyResult<f32> {
        Ok(self.read()?.options().postprocess.score_threshold)
    }

    #[setter]
    fn set_score_threshold(&self, py: Python<'_>, s: f32) -> PyResult<()> {
        self.write(py, |d| d.set_score_threshold(s))
    }

    #[getter]
    fn gate_mode(&self) -> PyResult<&'static str> {
        Ok(gate_mode_name(self.read()?.options().gate))
    }

    #[setter]
    fn set_gate_mode(&self, py: Python<'_>, mode: &str) -> PyResult<()> {
        let m = self::gate_mode(mode)?;
        self.write(py, |d| {
            d.set_gate_mode(m);
            Ok(())
        })
    }

    #[getter]
    fn max_batch(&self) -> PyResult<u32> {
        Ok(self.read()?.max_batch())
    }

    /// The adapter in words (name, backend, type, driver, features).
    #[getter]
    fn adapter(&self) -> PyResult<String> {
        Ok(self.read()?.context().report().to_string())
    }

    /// Whether feature maps are stored as f16 (asked for and supported by the adapter).
    #[getter]
    fn f16(&self) -> PyResult<bool> {
        Ok(self.read()?.plan_stats().maps == gated_ssd::kernels::Dtype::F16)
    }

    /// The weights file's metadata (arch, classes, recommended thresholds, ...).
    #[getter]
    fn metadata(&self) -> PyResult<std::collections::BTreeMap<String, String>> {
        Ok(self.read()?.info().metadata.clone())
    }

    /// Notes about defaults taken for metadata the weights file lacks.
    #[getter]
    fn notes(&self) -> PyResult<Vec<String>> {
        Ok(self.read()?.info().notes.clone())
    }
}

impl Detector {
    fn read(&self) -> PyResult<std::sync::RwLockReadGuard<'_, gated_ssd::Detector>> {
        self.inner.read().map_err(|_| DeviceError::new_err("the detector is unusable: a previous call panicked"))
    }

    /// Change a setting. The lock is taken without the GIL, so a run in another thread can
    /// finish (it needs the GIL to return) while this waits.
    fn write(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&mut gated_ssd::Detector) -> Result<(), Error> + Send,
    ) -> PyResult<()> {
        let r = py.detach(|| match self.inner.write() {
            Ok(mut d) => Ok(f(&mut d)),
            Err(_) => Err(()),
        });
        match r {
            Ok(res) => res.map_err(|e| to_py(py, e, None)),
            Err(()) => Err(DeviceError::new_err("the detector is unusable: a previous call panicked")),
        }
    }

    /// Take the frames (checking every one before any GPU work), then run them with the GIL
    /// released.
    fn run<'py>(
        &self,
        py: Python<'py>,
        frames: &Bound<'py, PyAny>,
        keep_raw: bool,
        force: Option<Vec<bool>>,
    ) -> PyResult<Outcome> {
        let items: Vec<Bound<'py, PyAny>> = frames
            .try_iter()
            .map_err(|_| pyo3::exceptions::PyTypeError::new_err("frames: expected a list of frames"))?
            .collect::<PyResult<_>>()?;
        let given: Vec<Given> = items.iter().enumerate().map(|(i, it)| frames::take(i, it)).collect::<PyResult<_>>()?;
        if let Some(f) = &force {
            if f.len() != given.len() {
                return Err(PyValueError::new_err(format!(
                    "force_dispatch: {} flags for {} frames",
                    f.len(),
                    given.len()
                )));
            }
        }
        let inputs: Vec<Input<'_>> = given
            .iter()
            .map(|g| match g {
                Given::Buffer { buf, width, height } => Input::Array(frames::buffer_frame(buf, *width, *height)),
                Given::Path(p) => Input::Path(p.clone()),
            })
            .collect();
        let out = py.detach(|| -> Result<Outcome, Error> {
            let det = self
                .inner
                .read()
                .map_err(|_| Error::Gpu { context: "detector".into(), message: "a previous call panicked".into() })?;
            run_inputs(&det, &inputs, keep_raw, force.as_deref())
        });
        out.map_err(|e| to_py(py, e, None))
    }
}

/// A frame ready for the GPU: borrowed from an array, or a file to decode.
enum Input<'a> {
    Array(BufferFrame<'a>),
    Path(std::path::PathBuf),
}

/// Run the frames in batches of the detector's size, decoding files one batch at a time so
/// memory stays bounded. A file that does not decode costs only its own result.
fn run_inputs(
    det: &gated_ssd::Detector,
    inputs: &[Input<'_>],
    keep_raw: bool,
    force: Option<&[bool]>,
) -> Result<Outcome, Error> {
    let mut results = Vec::with_capacity(inputs.len());
    let mut raw = Vec::new();
    let batch = det.max_batch().max(1) as usize;
    for (c, chunk) in inputs.chunks(batch).enumerate() {
        let base = c * batch;
        let decoded: Vec<Result<Option<image::DynamicImage>, Error>> = chunk
            .iter()
            .map(|i| match i {
                Input::Array(_) => Ok(None),
                Input::Path(p) => gated_ssd::image_file::open(p).map(Some),
            })
            .collect();
        let mut good: Vec<&dyn FrameSource> = Vec::new();
        let mut good_index = Vec::new();
        for (j, (input, d)) in chunk.iter().zip(&decoded).enumerate() {
            match (input, d) {
                (Input::Array(a), _) => good.push(a),
                (_, Ok(Some(img))) => good.push(img),
                _ => continue,
            }
            good_index.push(base + j);
        }
        let flags: Option<Vec<bool>> = force.map(|f| good_index.iter().map(|&i| f[i]).collect());
        let report =
            det.run_with(&good, &RunOptions { keep_raw, force_dispatch: flags.as_deref(), ..Default::default() })?;
        let mut frames = report.frames.into_iter();
        for d in decoded {
            results.push(match d {
                Err(e) => Err(e),
                Ok(_) => frames.next().unwrap_or_else(|| {
                    Err(Error::Gpu { context: "detector".into(), message: "returned fewer frames than given".into() })
                }),
            });
        }
        raw.extend(report.raw.into_iter().map(|r| RawHeads { frame: good_index[r.frame], ..r }));
    }
    Ok((results, raw))
}

/// One frame's result as the tuple the Python layer wraps, or its exception instance.
fn frame_to_py(py: Python<'_>, index: usize, r: Result<gated_ssd::Frame, Error>) -> PyResult<Py<PyAny>> {
    let f = match r {
        Ok(f) => f,
        Err(e) => return Ok(to_py(py, e, Some(index)).into_value(py).into_any()),
    };
    let boxes: Vec<f32> = f.detections.iter().flat_map(|d| d.bbox).collect();
    let scores: Vec<f32> = f.detections.iter().map(|d| d.score).collect();
    let ids: Vec<u8> = f.detections.iter().flat_map(|d| (d.class_id as i64).to_ne_bytes()).collect();
    let labels: Vec<String> = f.detections.iter().map(|d| d.label.clone()).collect();
    let items: Vec<Py<PyAny>> = vec![
        f.width.into_pyobject(py)?.into_any().unbind(),
        f.height.into_pyobject(py)?.into_any().unbind(),
        f.gate_logits.map(|g| (g[0], g[1])).into_pyobject(py)?.into_any().unbind(),
        f.gate_prob.into_pyobject(py)?.into_any().unbind(),
        pyo3::types::PyBool::new(py, f.dispatched).to_owned().into_any().unbind(),
        f32_bytes(py, &boxes),
        f32_bytes(py, &scores),
        PyByteArray::new(py, &ids).into_any().unbind(),
        PyList::new(py, labels)?.into_any().unbind(),
        f.early_gate_prob.into_pyobject(py)?.into_any().unbind(),
    ];
    Ok(PyTuple::new(py, items)?.into_any().unbind())
}

/// Native-endian f32 bytes, for the Python layer to view as a writable numpy array.
fn f32_bytes(py: Python<'_>, v: &[f32]) -> Py<PyAny> {
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_ne_bytes()).collect();
    PyByteArray::new(py, &bytes).into_any().unbind()
}

/// Where this extension was built from: `weights/person.safetensors` of that checkout is the
/// last place the Python layer looks for the shipped weights.
#[pyfunction]
fn build_checkout() -> &'static str {
    concat!(env!("CARGO_MANIFEST_DIR"), "/..")
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<Detector>()?;
    m.add_function(wrap_pyfunction!(build_checkout, m)?)?;
    m.add("GatedSsdError", py.get_type::<GatedSsdError>())?;
    m.add("WeightsError", py.get_type::<WeightsError>())?;
    m.add("ImageError", py.get_type::<ImageError>())?;
    m.add("DeviceError", py.get_type::<DeviceError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
