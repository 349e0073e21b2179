//! The detector: load weights, build the static plan, and run batches of frames through
//! preprocess -> backbone -> gate -> (dispatched frames only) extras + heads -> decode/NMS.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use crate::anchors;
use crate::arch::INPUT_SIZE;
use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::kernels::{Dtype, KernelProfile};
use crate::model::{self, Graph, ModelInfo, Stage, GATE_STRIDE};
use crate::plan::{Launch, Launch::Direct, Plan, PlanStats};
use crate::postprocess::{self, Detection, PostprocessOptions, Scratch};
use crate::preprocess::{self, FrameSource};
use crate::weights::WeightFile;

/// How the frame gate is used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GateMode {
    /// Backbone and gate on every frame; extras, heads and post-processing only for frames
    /// whose person probability is above the threshold (the paper's modified SSD).
    Gated,
    /// Every frame goes through extras and heads; the gate is still evaluated and reported.
    Ungated,
    /// The paper's default SSD: no gate at all, every frame dispatched, `gate_prob` is `None`.
    Off,
}

/// Options of a [`Detector`]. `Default` gives torchvision's post-processing settings.
#[derive(Debug, Clone)]
pub struct DetectorOptions {
    /// Person probability a frame must exceed to be dispatched; `None` takes the weights'
    /// recommended `gate_threshold`, or 0.5 when the file has none.
    pub gate_threshold: Option<f32>,
    pub gate: GateMode,
    pub postprocess: PostprocessOptions,
    /// Frames per GPU batch; longer inputs are split. Clamped to what the GPU's limits allow.
    pub max_batch: u32,
    /// Record GPU time per stage with timestamp queries (when the adapter has them).
    pub profile: bool,
    /// With [`GateMode::Gated`]: let the GPU compact the dispatched frames and launch extras
    /// and heads indirectly, in one submission (no host round trip between gate and heads).
    pub gpu_gate: bool,
    /// Kernel family; `None` picks by adapter (register-blocked on CPU adapters, tiled on GPUs;
    /// `GATED_SSD_KERNELS=tiled|blocked` overrides).
    pub kernels: Option<KernelProfile>,
    /// Keep every intermediate tensor in its own buffer so [`Detector::debug_tensor`] can read
    /// it after a batch (debugging; costs memory).
    pub keep_intermediates: bool,
    /// Store feature maps as f16 (arithmetic stays f32; gate logits and head outputs stay f32,
    /// and weights too except in the packed 1x1 kernel, which holds them as f16) where the
    /// adapter has `shader-f16` and f16 <-> f32 packing (`SHADER_F16_IN_F32`), f32 elsewhere. `None`: the environment
    /// variable `GATED_SSD_F16` (`1`/`0`), else off. Off by default: see docs/PERFORMANCE.md
    /// for its measured accuracy. [`PlanStats::maps`] says what was used.
    pub f16_storage: Option<bool>,
}

/// Environment override for [`DetectorOptions::f16_storage`].
pub const F16_ENV: &str = "GATED_SSD_F16";

fn f16_from_env() -> Result<bool> {
    match std::env::var(F16_ENV) {
        Err(_) => Ok(false),
        Ok(v) => match v.trim().to_ascii_lowercase().as_str() {
            "" | "0" | "off" | "false" | "no" => Ok(false),
            "1" | "on" | "true" | "yes" => Ok(true),
            other => Err(Error::InvalidOption { option: F16_ENV, reason: format!("{other:?} is not 1 or 0") }),
        },
    }
}

impl Default for DetectorOptions {
    fn default() -> Self {
        DetectorOptions {
            gate_threshold: None,
            gate: GateMode::Gated,
            postprocess: PostprocessOptions::default(),
            max_batch: 6,
            profile: false,
            gpu_gate: false,
            kernels: None,
            keep_intermediates: false,
            f16_storage: None,
        }
    }
}

/// Result for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    /// Gate logits (background, person); `None` with [`GateMode::Off`].
    pub gate_logits: Option<[f32; 2]>,
    /// `softmax(gate logits)[1]`: probability that a person is in the frame.
    pub gate_prob: Option<f32>,
    /// Whether the frame went through extras, heads and post-processing.
    pub dispatched: bool,
    pub detections: Vec<Detection>,
}

/// Raw head outputs of one dispatched frame, in torchvision's order, before softmax/decoding.
#[derive(Debug, Clone, PartialEq)]
pub struct RawHeads {
    /// Position of the frame in the input slice.
    pub frame: usize,
    /// `bbox_regression` [anchors, 4].
    pub loc: Vec<f32>,
    /// `cls_logits` [anchors, classes].
    pub conf: Vec<f32>,
}

/// Where the time of a call went (summed over its GPU batches). Wall-clock milliseconds on
/// the host; `gpu_ms` from timestamp queries when profiling is on and the adapter has them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Timing {
    pub frames: usize,
    pub dispatched: usize,
    pub batches: usize,
    /// Gathering source pixels and uploading them.
    pub prepare_ms: f64,
    /// Submit of preprocess + backbone (+ gate) until the gate logits are on the host.
    pub backbone_gate_ms: f64,
    /// Gate decision and upload of the compacted index buffer.
    pub decide_ms: f64,
    /// Submit of extras + heads until their outputs are on the host.
    pub heads_ms: f64,
    /// Decode, NMS and mapping boxes back to image pixels.
    pub postprocess_ms: f64,
    pub total_ms: f64,
    /// GPU time per stage (`preprocess`, `backbone`, `gate`, `extras+heads`).
    pub gpu_ms: BTreeMap<&'static str, f64>,
}

/// Per-call knobs of [`Detector::run_with`].
#[derive(Debug, Clone, Default)]
pub struct RunOptions<'a> {
    /// Return the raw head outputs of dispatched frames.
    pub keep_raw: bool,
    /// With [`GateMode::Gated`]: dispatch exactly these frames (one flag per input image)
    /// instead of what the gate decides. The gate still runs and is reported; for benchmarks
    /// on synthetic inputs.
    pub force_dispatch: Option<&'a [bool]>,
}

/// Everything one call produced.
#[derive(Debug)]
pub struct BatchReport {
    /// Per input image, in input order: its result or why it could not be processed.
    pub frames: Vec<Result<Frame>>,
    /// Raw outputs of dispatched frames (only when asked for), ascending frame order.
    pub raw: Vec<RawHeads>,
    pub timing: Timing,
}

/// Host-side buffers reused for every batch.
struct Runtime {
    plan: Plan,
    pixels: Vec<u32>,
    lambdas: Vec<f32>,
    gate: Vec<f32>,
    loc: Vec<f32>,
    conf: Vec<f32>,
    scratch: Scratch,
}

/// A loaded model with its static GPU plan. `detect` may be called from several threads;
/// calls on one detector run one at a time.
pub struct Detector {
    ctx: Arc<GpuContext>,
    graph_info: ModelInfo,
    anchors: Vec<[f32; 4]>,
    opts: DetectorOptions,
    threshold: f32,
    stats: PlanStats,
    num_anchors: usize,
    graph: Option<Graph>,
    rt: Mutex<Runtime>,
}

impl std::fmt::Debug for Detector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Detector")
            .field("arch", &self.graph_info.arch)
            .field("classes", &self.graph_info.classes)
            .finish()
    }
}

fn check_unit(option: &'static str, v: f32) -> Result<()> {
    if v.is_finite() && (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        Err(Error::InvalidOption { option, reason: format!("{v} is not in [0, 1]") })
    }
}

impl Detector {
    /// Load a safetensors weights file (memory-mapped).
    pub fn from_path(ctx: Arc<GpuContext>, path: impl AsRef<Path>, opts: DetectorOptions) -> Result<Self> {
        let wf = WeightFile::open(path.as_ref())?;
        Self::from_weights(ctx, &wf, opts)
    }

    /// Load weights held in memory; `name` appears in error messages.
    pub fn from_bytes(ctx: Arc<GpuContext>, bytes: Vec<u8>, name: &str, opts: DetectorOptions) -> Result<Self> {
        let wf = WeightFile::from_bytes(bytes, name)?;
        Self::from_weights(ctx, &wf, opts)
    }

    pub fn from_weights(ctx: Arc<GpuContext>, wf: &WeightFile, opts: DetectorOptions) -> Result<Self> {
        let profile = opts.kernels.unwrap_or_else(|| KernelProfile::for_adapter(ctx.report()));
        let f16_requested = match opts.f16_storage {
            Some(on) => on,
            None => f16_from_env()?,
        };
        let maps = if f16_requested && ctx.report().f16 { Dtype::F16 } else { Dtype::F32 };
        let graph = model::build_for(wf, profile, maps, ctx.report().subgroups)?;
        let threshold = opts.gate_threshold.or(graph.info.gate_threshold).unwrap_or(0.5);
        check_unit("gate_threshold", threshold)?;
        check_unit("score_threshold", opts.postprocess.score_threshold)?;
        check_unit("nms_iou", opts.postprocess.nms_iou)?;
        if opts.max_batch == 0 {
            return Err(Error::InvalidOption { option: "max_batch", reason: "must be at least 1".into() });
        }
        let max_batch = opts.max_batch.min(Plan::batch_limit(&graph, ctx.limits()));
        let plan = Plan::new(&ctx, &graph, max_batch, opts.keep_intermediates)?;
        let mut stats = plan.stats.clone();
        stats.kernels = Some(profile);
        stats.maps = maps;
        stats.f16_requested = f16_requested;
        let mb = max_batch as usize;
        let side = INPUT_SIZE as usize;
        let rt = Runtime {
            pixels: vec![0; mb * 4 * side * side],
            lambdas: vec![0.0; mb * 2 * side],
            gate: vec![0.0; mb * GATE_STRIDE],
            loc: vec![0.0; mb * plan.head_floats().0],
            conf: vec![0.0; mb * plan.head_floats().1],
            scratch: Scratch::default(),
            plan,
        };
        let num_anchors = graph.num_anchors;
        let anchors = anchors::default_boxes(&anchors::GRID);
        debug_assert_eq!(anchors.len(), num_anchors);
        let info = graph.info.clone();
        let keep = opts.keep_intermediates.then_some(graph);
        Ok(Detector {
            ctx,
            graph_info: info,
            anchors,
            opts,
            threshold,
            stats,
            num_anchors,
            graph: keep,
            rt: Mutex::new(rt),
        })
    }

    pub fn info(&self) -> &ModelInfo {
        &self.graph_info
    }

    pub fn classes(&self) -> &[String] {
        &self.graph_info.classes
    }

    pub fn options(&self) -> &DetectorOptions {
        &self.opts
    }

    /// The gate threshold in use.
    pub fn gate_threshold(&self) -> f32 {
        self.threshold
    }

    pub fn set_gate_mode(&mut self, mode: GateMode) {
        self.opts.gate = mode;
    }

    /// Switch between the GPU-driven gate and the host-readback gate (see [`DetectorOptions::gpu_gate`]).
    pub fn set_gpu_gate(&mut self, on: bool) {
        self.opts.gpu_gate = on;
    }

    pub fn set_gate_threshold(&mut self, t: f32) -> Result<()> {
        check_unit("gate_threshold", t)?;
        self.threshold = t;
        Ok(())
    }

    /// Minimum class score of a reported detection (see [`PostprocessOptions::score_threshold`]).
    pub fn set_score_threshold(&mut self, s: f32) -> Result<()> {
        check_unit("score_threshold", s)?;
        self.opts.postprocess.score_threshold = s;
        Ok(())
    }

    /// Frames per GPU batch after clamping to the device limits.
    pub fn max_batch(&self) -> u32 {
        self.stats.max_batch
    }

    pub fn plan_stats(&self) -> &PlanStats {
        &self.stats
    }

    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    pub fn num_anchors(&self) -> usize {
        self.num_anchors
    }

    /// Detect in every image: per image its [`Frame`] or the reason it could not be processed.
    /// The outer error is for failures that cost the whole call (device lost).
    pub fn detect<I: FrameSource>(&self, images: &[I]) -> Result<Vec<Result<Frame>>> {
        Ok(self.run(images, false)?.frames)
    }

    /// Like [`Detector::detect`], with timing and optionally the raw head outputs.
    pub fn run<I: FrameSource>(&self, images: &[I], keep_raw: bool) -> Result<BatchReport> {
        self.run_with(images, &RunOptions { keep_raw, force_dispatch: None })
    }

    /// [`Detector::run`] with every knob: raw outputs, and a forced gate decision.
    pub fn run_with<I: FrameSource>(&self, images: &[I], ro: &RunOptions) -> Result<BatchReport> {
        if let Some(f) = ro.force_dispatch {
            if f.len() != images.len() {
                return Err(Error::InvalidOption {
                    option: "force_dispatch",
                    reason: format!("{} decisions for {} images", f.len(), images.len()),
                });
            }
        }
        let t0 = Instant::now();
        let mut frames: Vec<Option<Result<Frame>>> = (0..images.len()).map(|_| None).collect();
        let mut valid = Vec::new();
        for (i, img) in images.iter().enumerate() {
            let (w, h) = img.dimensions();
            if w == 0 || h == 0 {
                frames[i] = Some(Err(Error::Image {
                    index: i,
                    reason: format!("image is {w}x{h}; it needs at least one pixel"),
                }));
            } else {
                valid.push(i);
            }
        }
        let mut timing = Timing { frames: images.len(), ..Default::default() };
        let mut raw = Vec::new();
        let mut rt = self
            .rt
            .lock()
            .map_err(|_| Error::Gpu { context: "detector".into(), message: "a previous call panicked".into() })?;
        for chunk in valid.chunks(self.stats.max_batch as usize) {
            let srcs: Vec<&dyn FrameSource> = chunk.iter().map(|&i| &images[i] as &dyn FrameSource).collect();
            let force: Option<Vec<bool>> = ro.force_dispatch.map(|f| chunk.iter().map(|&i| f[i]).collect());
            let out = self.run_chunk(&mut rt, &srcs, ro.keep_raw, force.as_deref(), &mut timing)?;
            for (j, (frame, r)) in out.into_iter().enumerate() {
                frames[chunk[j]] = Some(Ok(frame));
                if let Some((loc, conf)) = r {
                    raw.push(RawHeads { frame: chunk[j], loc, conf });
                }
            }
        }
        timing.total_ms = ms(t0);
        let frames = frames.into_iter().map(|f| f.expect("every frame is either invalid or processed")).collect();
        Ok(BatchReport { frames, raw, timing })
    }

    #[allow(clippy::type_complexity)]
    fn run_chunk(
        &self,
        rt: &mut Runtime,
        imgs: &[&dyn FrameSource],
        keep_raw: bool,
        force: Option<&[bool]>,
        timing: &mut Timing,
    ) -> Result<Vec<(Frame, Option<(Vec<f32>, Vec<f32>)>)>> {
        let ctx = &*self.ctx;
        let n = imgs.len() as u32;
        let side = INPUT_SIZE as usize;
        let (px_stride, lam_stride) = (4 * side * side, 2 * side);
        let t = Instant::now();
        for (slot, img) in imgs.iter().enumerate() {
            let (px, lam) = (
                &mut rt.pixels[slot * px_stride..(slot + 1) * px_stride],
                &mut rt.lambdas[slot * lam_stride..(slot + 1) * lam_stride],
            );
            preprocess::gather(*img, INPUT_SIZE, px, lam);
        }
        rt.plan.write_inputs(ctx, &rt.pixels[..n as usize * px_stride], &rt.lambdas[..n as usize * lam_stride]);
        timing.prepare_ms += ms(t);
        timing.batches += 1;

        let mode = self.opts.gate;
        let profile = self.opts.profile && rt.plan.has_timestamps();
        let mut stages_run = vec![Stage::Preprocess, Stage::Backbone];
        let dispatched: Vec<u32>;
        let t = Instant::now();
        if mode == GateMode::Gated && self.opts.gpu_gate && force.is_none() {
            // The GPU decides and compacts; extras and heads launch indirectly over the K
            // dispatched frames in the same submission: no round trip in the middle.
            stages_run.extend([Stage::Gate, Stage::Heads]);
            let mut enc = ctx.device.create_command_encoder(&Default::default());
            ctx.scoped("running the GPU-gated network", || {
                rt.plan.encode(
                    &mut enc,
                    &[(Stage::Preprocess, Direct(n)), (Stage::Backbone, Direct(n)), (Stage::Gate, Direct(n))],
                    profile,
                );
                rt.plan.encode_gate_compaction(ctx, &mut enc, n, self.threshold);
                rt.plan.encode(&mut enc, &[(Stage::Heads, Launch::Indirect)], profile);
                rt.plan.copy_gate(&mut enc, n);
                rt.plan.copy_heads(&mut enc, n);
                ctx.queue.submit([enc.finish()]);
            })?;
            rt.plan.read_gate(ctx, &mut rt.gate[..n as usize * GATE_STRIDE])?;
            let mut list = Vec::with_capacity(n as usize);
            rt.plan.read_compaction(ctx, n, &mut list)?;
            dispatched = list;
            let k = dispatched.len();
            let (lf, cf) = rt.plan.head_floats();
            rt.plan.read_heads(ctx, &mut rt.loc[..k * lf], &mut rt.conf[..k * cf])?;
            timing.heads_ms += ms(t);
        } else if mode == GateMode::Gated {
            stages_run.push(Stage::Gate);
            let mut enc = ctx.device.create_command_encoder(&Default::default());
            ctx.scoped("running backbone and gate", || {
                rt.plan.encode(
                    &mut enc,
                    &[(Stage::Preprocess, Direct(n)), (Stage::Backbone, Direct(n)), (Stage::Gate, Direct(n))],
                    profile,
                );
                rt.plan.copy_gate(&mut enc, n);
                ctx.queue.submit([enc.finish()]);
            })?;
            rt.plan.read_gate(ctx, &mut rt.gate[..n as usize * GATE_STRIDE])?;
            timing.backbone_gate_ms += ms(t);
            let t = Instant::now();
            dispatched = match force {
                Some(f) => (0..n).filter(|&i| f[i as usize]).collect(),
                None => (0..n).filter(|&i| gate_prob(&rt.gate, i as usize) > self.threshold).collect(),
            };
            rt.plan.write_dispatched(ctx, &dispatched);
            timing.decide_ms += ms(t);
            let k = dispatched.len() as u32;
            let t = Instant::now();
            if k > 0 {
                stages_run.push(Stage::Heads);
                let mut enc = ctx.device.create_command_encoder(&Default::default());
                ctx.scoped("running extras and heads", || {
                    rt.plan.encode(&mut enc, &[(Stage::Heads, Direct(k))], profile);
                    rt.plan.copy_heads(&mut enc, k);
                    ctx.queue.submit([enc.finish()]);
                })?;
                let (lf, cf) = rt.plan.head_floats();
                rt.plan.read_heads(ctx, &mut rt.loc[..k as usize * lf], &mut rt.conf[..k as usize * cf])?;
            }
            timing.heads_ms += ms(t);
        } else {
            // Every frame dispatched: one submission, no round trip in the middle.
            dispatched = (0..n).collect();
            rt.plan.write_dispatched(ctx, &dispatched);
            let mut stages = vec![(Stage::Preprocess, Direct(n)), (Stage::Backbone, Direct(n))];
            if mode == GateMode::Ungated {
                stages.push((Stage::Gate, Direct(n)));
                stages_run.push(Stage::Gate);
            }
            stages.push((Stage::Heads, Direct(n)));
            stages_run.push(Stage::Heads);
            let mut enc = ctx.device.create_command_encoder(&Default::default());
            ctx.scoped("running the network", || {
                rt.plan.encode(&mut enc, &stages, profile);
                if mode == GateMode::Ungated {
                    rt.plan.copy_gate(&mut enc, n);
                }
                rt.plan.copy_heads(&mut enc, n);
                ctx.queue.submit([enc.finish()]);
            })?;
            if mode == GateMode::Ungated {
                rt.plan.read_gate(ctx, &mut rt.gate[..n as usize * GATE_STRIDE])?;
            }
            let (lf, cf) = rt.plan.head_floats();
            rt.plan.read_heads(ctx, &mut rt.loc[..n as usize * lf], &mut rt.conf[..n as usize * cf])?;
            timing.heads_ms += ms(t);
        }
        if profile {
            for (s, v) in rt.plan.read_timestamps(ctx, &stages_run)? {
                *timing.gpu_ms.entry(s.name()).or_default() += v;
            }
        }
        timing.dispatched += dispatched.len();

        let t = Instant::now();
        let (lf, cf) = rt.plan.head_floats();
        let mut out = Vec::with_capacity(imgs.len());
        let mut slot_of = vec![None; imgs.len()];
        for (k, &f) in dispatched.iter().enumerate() {
            slot_of[f as usize] = Some(k);
        }
        for (i, img) in imgs.iter().enumerate() {
            let (w, h) = img.dimensions();
            let (gate_logits, gate_p) = if mode == GateMode::Off {
                (None, None)
            } else {
                let g = &rt.gate[i * GATE_STRIDE..];
                (Some([g[0], g[1]]), Some(gate_prob(&rt.gate, i)))
            };
            let (detections, raw) = match slot_of[i] {
                Some(k) => {
                    let loc = &rt.loc[k * lf..(k + 1) * lf];
                    let conf = &rt.conf[k * cf..(k + 1) * cf];
                    let d = postprocess::detections(
                        loc,
                        conf,
                        &self.anchors,
                        &self.graph_info.classes,
                        (w, h),
                        &self.opts.postprocess,
                        &mut rt.scratch,
                    );
                    (d, keep_raw.then(|| (loc.to_vec(), conf.to_vec())))
                }
                None => (Vec::new(), None),
            };
            out.push((
                Frame {
                    width: w,
                    height: h,
                    gate_logits,
                    gate_prob: gate_p,
                    dispatched: slot_of[i].is_some(),
                    detections,
                },
                raw,
            ));
        }
        timing.postprocess_ms += ms(t);
        Ok(out)
    }

    /// Run `images` once (buffers get real data), then time each kernel launch separately
    /// over all of their frames with timestamp queries (every stage over every frame, whatever
    /// the gate decided). Empty when the adapter has no timestamp queries.
    pub fn profile_ops<I: FrameSource>(&self, images: &[I]) -> Result<Vec<crate::plan::OpTime>> {
        let n = images.len().min(self.stats.max_batch as usize);
        self.run(&images[..n], false)?;
        let rt = self
            .rt
            .lock()
            .map_err(|_| Error::Gpu { context: "detector".into(), message: "a previous call panicked".into() })?;
        rt.plan.profile_ops(&self.ctx, |_| n as u32)
    }

    /// Read an intermediate tensor of the last batch by name (`input`, `backbone.features.3.1.block.3`,
    /// `gate.fc`, `heads` = per slot `bbox_regression` then `cls_logits`, ...), as
    /// [slots][floats per slot] for `slots` slots. Needs `keep_intermediates`.
    pub fn debug_tensor(&self, name: &str, slots: usize) -> Result<Vec<f32>> {
        let graph = self.graph.as_ref().ok_or(Error::InvalidOption {
            option: "keep_intermediates",
            reason: "debug_tensor needs a detector built with keep_intermediates".into(),
        })?;
        let id = graph
            .tensors
            .iter()
            .rposition(|t| t.name == name)
            .ok_or_else(|| Error::InvalidOption { option: "name", reason: format!("no tensor named {name:?}") })?;
        let rt = self
            .rt
            .lock()
            .map_err(|_| Error::Gpu { context: "detector".into(), message: "a previous call panicked".into() })?;
        rt.plan.read_tensor(&self.ctx, id, graph.tensors[id].dtype, graph.tensors[id].floats * slots)
    }
}

fn gate_prob(gate: &[f32], i: usize) -> f32 {
    let (l0, l1) = (gate[i * GATE_STRIDE], gate[i * GATE_STRIDE + 1]);
    1.0 / (1.0 + (l0 - l1).exp())
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}
