//! # gated-ssd
//!
//! A portable GPU pedestrian detector: EfficientNet-B0 SSD300 with a binary *frame gate*
//! after the backbone. Frames the gate judges empty skip the SSD extras, the detection heads
//! and post-processing. Every layer is a WGSL compute pipeline run by wgpu (Vulkan, Metal,
//! DX12, or a software adapter such as lavapipe), within WebGPU's default limits.
//!
//! ```no_run
//! use gated_ssd::{Detector, DetectorOptions, GpuContext};
//! let ctx = GpuContext::new()?;
//! let det = Detector::from_path(ctx, "weights/person.safetensors", DetectorOptions::default())?;
//! let img = image::open("frame.jpg").map_err(|e| gated_ssd::Error::ImageFile { path: "frame.jpg".into(), reason: e.to_string() })?;
//! for frame in det.detect(&[img])? {
//!     let frame = frame?;
//!     println!("p(person) = {:?}, {} detections", frame.gate_prob, frame.detections.len());
//! }
//! # Ok::<(), gated_ssd::Error>(())
//! ```
//!
//! Where to look: `arch.rs` (the network's shape), `model/` (weights -> kernel launches),
//! `kernels/select.rs` (which kernel and block each launch gets, and why), `plan.rs` (buffers,
//! bind groups, passes; it runs a schedule), `kernels/` + `shaders/` (one file per kernel),
//! `detector.rs` (the batch flow and the gate), `cameras.rs` (per-camera memory over time), `postprocess.rs` (decode + NMS), `env.rs`
//! (every environment variable, read once).

pub mod anchors;
pub mod arch;
mod cameras;
mod detector;
pub mod draw;
pub mod env;
mod error;
mod gpu;
pub mod image_file;
pub mod kernels;
pub mod locate;
pub mod model;
mod pipeline_cache;
mod pipelines;
mod plan;
pub mod postprocess;
pub mod preprocess;
mod readback;
#[cfg(all(target_arch = "wasm32", feature = "web"))]
pub mod web;
pub mod weights;

pub use cameras::{CameraFrame, CameraPolicy, CameraState, Cameras, Outcome, Reason, StepReport};
pub use detector::{BatchReport, Detector, DetectorOptions, Frame, GateMode, RawHeads, RunOptions, Timing, F16_ENV};
pub use error::{Error, Result, WeightsProblem};
pub use gpu::{AdapterReport, GpuContext, GpuOptions, ENV_ADAPTER, ENV_BACKEND};
pub use kernels::{KernelChoice, Tuning};
pub use model::ModelInfo;
pub use pipeline_cache::{ENV_CACHE_DIR, ENV_PIPELINE_CACHE};
pub use plan::{OpSummary, OpTime, PlanStats};
pub use postprocess::{Detection, PostprocessOptions};
pub use preprocess::FrameSource;
