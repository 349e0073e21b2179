//! The browser API (wasm32 with feature `web`; `tools/web.sh` builds it, `web/main.js` calls
//! it): a detector on the browser's WebGPU adapter, weights and images from bytes, one batch
//! of up to six frames per call, results as JSON text. Every failure reaches JavaScript as an
//! exception with the library's message; a frame that cannot be decoded fails alone.

use std::cell::{Cell, RefCell};
use std::rc::Rc;

use serde_json::{json, Value};
use wasm_bindgen::prelude::*;
use web_time::Instant;

use crate::kernels::KernelProfile;
use crate::{Detector, DetectorOptions, Error, Frame, GateMode, GpuContext, GpuOptions, RunOptions};

/// Frames per call: the page's six cameras, one GPU batch.
const MAX_FRAMES: usize = 6;

struct Inner {
    det: RefCell<Detector>,
    /// Set while a batch runs: a second call is refused rather than interleaved with it.
    busy: Cell<bool>,
}

/// A detector on the browser's GPU.
#[wasm_bindgen]
pub struct WebDetector {
    inner: Rc<Inner>,
}

fn js_err(e: impl std::fmt::Display) -> JsError {
    JsError::new(&e.to_string())
}

#[wasm_bindgen]
impl WebDetector {
    /// The adapter the browser offers, the weights in `bytes` (`name` is for messages), and a
    /// plan within WebGPU's default limits whose kernels follow what the adapter reports.
    /// Every pipeline is compiled (by the browser's shader compiler) and run once, so that
    /// the first batch's time is the batch's, not the compiler's.
    /// `kernels` (`tiled`, `blocked`, `subgroup`) overrides the family, as `GATED_SSD_KERNELS`
    /// does natively (a page has no environment).
    pub async fn create(bytes: Vec<u8>, name: String, kernels: Option<String>) -> Result<WebDetector, JsError> {
        console_panics();
        let ctx = GpuContext::with_options_async(&GpuOptions::default()).await.map_err(js_err)?;
        let opts =
            DetectorOptions { kernels: kernel_family(kernels.as_deref()).map_err(js_err)?, ..Default::default() };
        let mut det = Detector::from_bytes(ctx.clone(), bytes, &name, opts).map_err(js_err)?;
        ctx.load_verdict("loading the detector").await.map_err(js_err)?;
        // The weights' recommended score, else torchvision's, as `gated-ssd detect` does (so the
        // two can be compared).
        let score = det.info().score_threshold.unwrap_or(crate::PostprocessOptions::default().score_threshold);
        det.set_score_threshold(score).map_err(js_err)?;
        let inner = Rc::new(Inner { det: RefCell::new(det), busy: Cell::new(false) });
        let warm = image::RgbaImage::from_pixel(64, 48, image::Rgba([128, 128, 128, 255]));
        timed_run(&inner, &[&warm as &dyn crate::FrameSource], GateMode::Off).await.map_err(js_err)?;
        Ok(WebDetector { inner })
    }

    /// What was chosen, as JSON: adapter name (empty in most browsers), device type, f16,
    /// subgroups, the kernel family and why, thresholds.
    pub fn adapter(&self) -> String {
        let det = self.inner.det.borrow();
        let r = det.context().report();
        let (family, why) = det.kernel_family();
        json!({
            "name": r.name, "backend": r.backend, "device_type": r.device_type,
            "f16": r.f16, "subgroups": r.subgroups, "subgroup_sizes": [r.subgroup_sizes.0, r.subgroup_sizes.1],
            "timestamps": r.timestamps, "kernels": format!("{family:?}"), "kernels_rule": why,
            "gate_threshold": det.gate_threshold(), "score_threshold": det.options().postprocess.score_threshold,
        })
        .to_string()
    }

    /// Run up to six images, each a `Uint8Array` of an encoded image (PNG, JPEG, …) or an
    /// `ImageData`-like `{data, width, height}` (RGBA). Resolves to JSON text: per frame its
    /// gate probability, decision and detections, or its error; and the batch's time as the
    /// default SSD (every frame through the heads) and gated.
    pub fn detect(&self, images: js_sys::Array) -> js_sys::Promise {
        let inner = self.inner.clone();
        wasm_bindgen_futures::future_to_promise(async move {
            if inner.busy.replace(true) {
                return Err(js_err("a batch is already running on this detector").into());
            }
            let out = detect_batch(&inner, &images).await;
            inner.busy.set(false);
            out.map(|v| JsValue::from_str(&v.to_string())).map_err(|e| js_err(e).into())
        })
    }
}

/// Decode, run default then gated, and put the gated results with both times.
async fn detect_batch(inner: &Inner, images: &js_sys::Array) -> Result<Value, Error> {
    let n = images.length() as usize;
    if n == 0 || n > MAX_FRAMES {
        return Err(Error::InvalidOption { option: "images", reason: format!("{n} images; give 1 to {MAX_FRAMES}") });
    }
    let decoded: Vec<Result<image::DynamicImage, String>> = images.iter().map(|v| decode(&v)).collect();
    let ok: Vec<&dyn crate::FrameSource> =
        decoded.iter().filter_map(|d| d.as_ref().ok()).map(|d| d as &dyn crate::FrameSource).collect();
    let (mut results, mut default_ms, mut gated_ms) = (Vec::new(), 0.0, 0.0);
    if !ok.is_empty() {
        default_ms = timed_run(inner, &ok, GateMode::Off).await?.1;
        let (r, ms) = timed_run(inner, &ok, GateMode::Gated).await?;
        (results, gated_ms) = (r, ms);
    }
    let mut results = results.into_iter();
    let frames: Vec<Value> = decoded
        .iter()
        .map(|d| match d {
            Err(e) => json!({ "error": e }),
            Ok(_) => match results.next() {
                Some(Ok(f)) => frame_json(&f),
                Some(Err(e)) => json!({ "error": e.to_string() }),
                None => json!({ "error": "not processed" }),
            },
        })
        .collect();
    let det = inner.det.borrow();
    let dispatched = frames.iter().filter(|f| f["dispatched"] == true).count();
    Ok(json!({
        "frames": frames, "dispatched": dispatched, "default_ms": default_ms, "gated_ms": gated_ms,
        "gate_threshold": det.gate_threshold(), "score_threshold": det.options().postprocess.score_threshold,
    }))
}

/// One run of `images` in `mode`, and its wall time in milliseconds.
async fn timed_run(
    inner: &Inner,
    images: &[&dyn crate::FrameSource],
    mode: GateMode,
) -> Result<(Vec<Result<Frame, Error>>, f64), Error> {
    inner.det.borrow_mut().set_gate_mode(mode);
    let det = inner.det.borrow();
    let t = Instant::now();
    let report = det.run_with_async(images, &RunOptions::default()).await?;
    Ok((report.frames, t.elapsed().as_secs_f64() * 1e3))
}

fn kernel_family(name: Option<&str>) -> Result<Option<KernelProfile>, Error> {
    Ok(Some(match name {
        None | Some("") => return Ok(None),
        Some("tiled") => KernelProfile::Tiled,
        Some("blocked") => KernelProfile::RegisterBlocked,
        Some("subgroup") => KernelProfile::RegisterBlockedSubgroup,
        Some(other) => {
            let reason = format!("unknown family {other:?}; use tiled, blocked or subgroup");
            return Err(Error::InvalidOption { option: "kernels", reason });
        }
    }))
}

fn frame_json(f: &Frame) -> Value {
    let dets: Vec<Value> = f
        .detections
        .iter()
        .map(|d| json!({ "box": d.bbox, "score": d.score, "label": d.label, "class_id": d.class_id }))
        .collect();
    json!({
        "width": f.width, "height": f.height, "gate_prob": f.gate_prob, "early_gate_prob": f.early_gate_prob, "dispatched": f.dispatched,
        "detections": dets,
    })
}

/// An encoded image (`Uint8Array`) through the same decoder as the native CLI, or RGBA
/// `ImageData`; the error says which of the two was wrong.
fn decode(v: &JsValue) -> Result<image::DynamicImage, String> {
    if let Some(bytes) = v.dyn_ref::<js_sys::Uint8Array>() {
        return image::load_from_memory(&bytes.to_vec()).map_err(|e| format!("cannot decode the image: {e}"));
    }
    let get = |k: &str| js_sys::Reflect::get(v, &JsValue::from_str(k)).ok();
    let dim = |k: &str| get(k).and_then(|x| x.as_f64()).filter(|x| x.fract() == 0.0 && *x >= 0.0).map(|x| x as u32);
    let (Some(w), Some(h), Some(data)) = (dim("width"), dim("height"), get("data")) else {
        return Err("not an image: expected a Uint8Array of an encoded image, or ImageData".into());
    };
    let rgba = js_sys::Uint8Array::new(&data).to_vec();
    image::RgbaImage::from_raw(w, h, rgba)
        .map(image::DynamicImage::ImageRgba8)
        .ok_or_else(|| format!("ImageData of {w}x{h} needs {} bytes of RGBA", 4 * w as u64 * h as u64))
}

/// A panic (a bug: the library reports bad input as errors) goes to the console with its
/// message instead of wasm's bare "unreachable".
fn console_panics() {
    std::panic::set_hook(Box::new(|info| {
        web_sys_console_error(&info.to_string());
    }));
}

#[wasm_bindgen]
extern "C" {
    #[wasm_bindgen(js_namespace = console, js_name = error)]
    fn web_sys_console_error(s: &str);
}
