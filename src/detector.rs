//! The detector: load weights, build the static plan, and run batches of frames through
//! preprocess -> backbone -> gate -> (dispatched frames only) extras + heads -> decode/NMS.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{Arc, Mutex};
use web_time::Instant;

use crate::anchors;
use crate::arch::INPUT_SIZE;
use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::kernels::{self, Dtype, KernelChoice, KernelProfile, Selector, Tuning};
use crate::model::{self, Graph, ModelInfo, Stage};
use crate::plan::{Dispatch, Outputs, Plan, PlanStats, Schedule};
use crate::postprocess::{self, Detection, PostprocessOptions, Scratch};
use crate::preprocess::{self, FrameSource};
use crate::weights::WeightFile;

mod stream;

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
    /// Use the weights' early gate (`gate_early.*`, on the features.5 tap) where the file has
    /// one: with [`GateMode::Gated`], frames it rejects skip features.6..8 and the gate too.
    /// `false` builds the plan of a file without one (the paper's gate alone).
    pub early_gate: bool,
    /// Person probability a frame must exceed at the early gate to go on; `None` takes the
    /// weights' `early_gate_threshold`, or 0.5 when the file has none.
    pub early_gate_threshold: Option<f32>,
    pub gate: GateMode,
    pub postprocess: PostprocessOptions,
    /// Frames per GPU batch; longer inputs are split. Clamped to what the GPU's limits allow.
    pub max_batch: u32,
    /// Record GPU time per stage with timestamp queries (when the adapter has them).
    pub profile: bool,
    /// With [`GateMode::Gated`]: let the GPU compact the dispatched frames and launch extras
    /// and heads indirectly, in one submission (no host round trip between gate and heads).
    /// `None` (the default) turns it on for GPU adapters, where a batch takes milliseconds and
    /// the round trip would be a large share of it, and off for CPU adapters such as lavapipe,
    /// where it measured no faster (docs/PERFORMANCE.md, "Options").
    pub gpu_gate: Option<bool>,
    /// Kernel family; `None` takes [`Tuning::kernels`], else picks by adapter
    /// (register-blocked on CPU adapters, tiled on GPUs).
    pub kernels: Option<KernelProfile>,
    /// Keep every intermediate tensor in its own buffer so [`Detector::debug_tensor`] can read
    /// it after a batch (debugging; costs memory).
    pub keep_intermediates: bool,
    /// Store feature maps as f16 (arithmetic stays f32; gate logits and head outputs stay f32,
    /// and weights too except in the packed 1x1 kernel, which holds them as f16) where the
    /// adapter has `shader-f16` and f16 <-> f32 packing (`SHADER_F16_IN_F32`), f32 elsewhere.
    /// `None`: [`Tuning::f16`] (off unless `GATED_SSD_F16=1`). Off by default: see
    /// docs/PERFORMANCE.md for its measured accuracy. [`PlanStats::maps`] says what was used.
    pub f16_storage: Option<bool>,
    /// The kernel selection's tuning knobs; `None` reads them from the environment
    /// ([`Tuning::from_env`]) when the detector is created, so a malformed variable is an
    /// error there. `Some(Tuning::default())` is the built-in rules whatever the environment.
    pub tuning: Option<Tuning>,
}

/// Environment override for [`DetectorOptions::f16_storage`] ([`Tuning::f16`]).
pub const F16_ENV: &str = crate::env::F16;

impl Default for DetectorOptions {
    fn default() -> Self {
        DetectorOptions {
            gate_threshold: None,
            early_gate: true,
            early_gate_threshold: None,
            gate: GateMode::Gated,
            postprocess: PostprocessOptions::default(),
            max_batch: 6,
            profile: false,
            gpu_gate: None,
            kernels: None,
            keep_intermediates: false,
            f16_storage: None,
            tuning: None,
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
    /// `softmax(gate logits)[1]`: probability that a person is in the frame. `None` also for
    /// a frame the early gate stopped (the gate did not run on it).
    pub gate_prob: Option<f32>,
    /// The early gate's probability, with weights that have one (`None` with [`GateMode::Off`]).
    pub early_gate_prob: Option<f32>,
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
    /// With [`GateMode::Gated`]: dispatch these frames (one flag per input image) in addition
    /// to what the gate (or `force_dispatch`) decides, on the host and the GPU-driven gate
    /// alike (per-camera memory: [`crate::Cameras`]).
    pub also_dispatch: Option<&'a [bool]>,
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
    out: Outputs,
    /// One per post-processing thread.
    scratch: Vec<Scratch>,
}

impl Runtime {
    /// Host buffers for `plan`'s `max_batch` frames.
    fn new(plan: Plan) -> Self {
        let side = INPUT_SIZE as usize;
        let mb = plan.stats().max_batch as usize;
        Runtime {
            pixels: vec![0; mb * 4 * side * side],
            lambdas: vec![0.0; mb * 2 * side],
            out: plan.outputs(),
            scratch: Vec::new(),
            plan,
        }
    }
}

/// What [`Detector::graph`] chose besides the graph.
struct Chosen {
    profile: KernelProfile,
    family_rule: &'static str,
    maps: Dtype,
    f16_requested: bool,
}

/// A frame's result and, when asked for, its raw head outputs (loc, conf).
type FrameOut = (Frame, Option<(Vec<f32>, Vec<f32>)>);

/// A loaded model with its static GPU plan. `detect` may be called from several threads;
/// calls on one detector run one at a time.
pub struct Detector {
    ctx: Arc<GpuContext>,
    graph_info: ModelInfo,
    anchors: Vec<[f32; 4]>,
    opts: DetectorOptions,
    threshold: f32,
    /// The early gate's threshold (unused without one).
    early_threshold: f32,
    stats: PlanStats,
    num_anchors: usize,
    graph: Option<Graph>,
    choices: Vec<KernelChoice>,
    family: (KernelProfile, &'static str),
    rt: Mutex<Runtime>,
    /// A second runtime for [`Detector::stream`] (built by its first call).
    twin: Mutex<Option<Runtime>>,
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

    pub fn from_weights(ctx: Arc<GpuContext>, wf: &WeightFile, mut opts: DetectorOptions) -> Result<Self> {
        let (graph, chosen) = Self::graph(&ctx, wf, &opts)?;
        opts.gpu_gate = Some(opts.gpu_gate.unwrap_or(ctx.report().device_type != "Cpu"));
        let threshold = opts.gate_threshold.or(graph.info.gate_threshold).unwrap_or(0.5);
        check_unit("gate_threshold", threshold)?;
        let early_threshold = opts.early_gate_threshold.or(graph.info.early_gate_threshold).unwrap_or(0.5);
        check_unit("early_gate_threshold", early_threshold)?;
        check_unit("score_threshold", opts.postprocess.score_threshold)?;
        check_unit("nms_iou", opts.postprocess.nms_iou)?;
        if opts.max_batch == 0 {
            return Err(Error::InvalidOption { option: "max_batch", reason: "must be at least 1".into() });
        }
        let max_batch = opts.max_batch.min(Plan::batch_limit(&graph, ctx.limits()));
        let plan = Plan::new(&ctx, &graph, max_batch, opts.keep_intermediates)?;
        let mut stats = plan.stats().clone();
        stats.kernels = Some(chosen.profile);
        stats.maps = chosen.maps;
        stats.f16_requested = chosen.f16_requested;
        let rt = Runtime::new(plan);
        let anchors = anchors::default_boxes(&anchors::GRID);
        debug_assert_eq!(anchors.len(), graph.num_anchors);
        let choices = graph.ops.iter().map(|op| KernelChoice::new(op.stage.name(), &op.name, &op.kernel, op.rule));
        Ok(Detector {
            ctx,
            graph_info: graph.info.clone(),
            anchors,
            threshold,
            early_threshold,
            stats,
            num_anchors: graph.num_anchors,
            choices: choices.collect(),
            family: (chosen.profile, chosen.family_rule),
            graph: opts.keep_intermediates.then_some(graph),
            opts,
            rt: Mutex::new(rt),
            twin: Mutex::new(None),
        })
    }

    /// The graph for `opts` on this adapter: the tuning (from the environment unless given),
    /// the kernel family and why, the feature maps' storage.
    fn graph(ctx: &GpuContext, wf: &WeightFile, opts: &DetectorOptions) -> Result<(Graph, Chosen)> {
        let tuning = match &opts.tuning {
            Some(t) => t.clone(),
            None => Tuning::from_env()?,
        };
        tuning.validate()?;
        let (profile, why) = match opts.kernels {
            Some(k) => (k, "DetectorOptions::kernels"),
            None => kernels::family(ctx.report(), tuning.kernels),
        };
        let f16_requested = opts.f16_storage.unwrap_or(tuning.f16);
        let maps = if f16_requested && ctx.report().f16 { Dtype::F16 } else { Dtype::F32 };
        let sel = Selector::new(profile, tuning, ctx.report().subgroups);
        let chosen = Chosen { profile, family_rule: why, maps, f16_requested };
        Ok((model::build_graph(wf, &sel, maps, opts.early_gate)?, chosen))
    }

    /// Every launch of the plan with its kernel, block and the selection rule that chose them,
    /// in launch order (`gated-ssd info --ops`).
    pub fn kernel_choices(&self) -> &[KernelChoice] {
        &self.choices
    }

    /// The kernel family of the plan and why it was chosen.
    pub fn kernel_family(&self) -> (KernelProfile, &'static str) {
        self.family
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
        self.opts.gpu_gate = Some(on);
    }

    /// Whether the gated mode decides on the GPU ([`DetectorOptions::gpu_gate`], as resolved for
    /// this adapter).
    pub fn gpu_gate(&self) -> bool {
        self.opts.gpu_gate == Some(true)
    }

    pub fn set_gate_threshold(&mut self, t: f32) -> Result<()> {
        check_unit("gate_threshold", t)?;
        self.threshold = t;
        Ok(())
    }

    /// Whether the plan runs an early gate (the weights have one and
    /// [`DetectorOptions::early_gate`] is on).
    pub fn has_early_gate(&self) -> bool {
        self.stats.dispatches.contains_key(Stage::EarlyGate.name())
    }

    /// The early gate's threshold in use (meaningful with [`Detector::has_early_gate`]).
    pub fn early_gate_threshold(&self) -> f32 {
        self.early_threshold
    }

    pub fn set_early_gate_threshold(&mut self, t: f32) -> Result<()> {
        check_unit("early_gate_threshold", t)?;
        self.early_threshold = t;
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

    /// [`Detector::detect`] as a future: it awaits the GPU instead of blocking on it (the
    /// synchronous calls are this, run by `pollster`).
    pub async fn detect_async<I: FrameSource>(&self, images: &[I]) -> Result<Vec<Result<Frame>>> {
        Ok(self.run_with_async(images, &RunOptions::default()).await?.frames)
    }

    /// Like [`Detector::detect`], with timing and optionally the raw head outputs.
    pub fn run<I: FrameSource>(&self, images: &[I], keep_raw: bool) -> Result<BatchReport> {
        self.run_with(images, &RunOptions { keep_raw, ..Default::default() })
    }

    /// [`Detector::run`] with every knob: raw outputs, and a forced gate decision.
    pub fn run_with<I: FrameSource>(&self, images: &[I], ro: &RunOptions) -> Result<BatchReport> {
        pollster::block_on(self.run_with_async(images, ro))
    }

    /// [`Detector::run_with`] as a future.
    // The runtime's guard is held across the GPU awaits on purpose: calls on one detector run
    // one at a time (the synchronous wrappers block on the lock, as before).
    #[allow(clippy::await_holding_lock)]
    pub async fn run_with_async<I: FrameSource>(&self, images: &[I], ro: &RunOptions<'_>) -> Result<BatchReport> {
        for (option, flags) in [("force_dispatch", ro.force_dispatch), ("also_dispatch", ro.also_dispatch)] {
            if let Some(f) = flags.filter(|f| f.len() != images.len()) {
                let reason = format!("{} decisions for {} images", f.len(), images.len());
                return Err(Error::InvalidOption { option, reason });
            }
        }
        let t0 = Instant::now();
        let (mut frames, valid) = check_images(images);
        let mut timing = Timing { frames: images.len(), ..Default::default() };
        let mut raw = Vec::new();
        let mut guard = self.runtime()?;
        let rt = &mut *guard;
        for chunk in valid.chunks(self.stats.max_batch as usize) {
            let srcs: Vec<&dyn FrameSource> = chunk.iter().map(|&i| &images[i] as &dyn FrameSource).collect();
            // Slots (ascending) of the frames forced through, and of those added to the gate's.
            let also_at = |i: usize| ro.also_dispatch.is_some_and(|a| a[i]);
            let slots = |keep: &dyn Fn(usize) -> bool| -> Vec<u32> {
                chunk.iter().enumerate().filter(|(_, &i)| keep(i)).map(|(s, _)| s as u32).collect()
            };
            let also = slots(&also_at);
            let force = ro.force_dispatch.map(|f| slots(&|i| f[i] || also_at(i)));
            self.upload(rt, &srcs, &mut timing);
            let schedule = self.schedule(srcs.len() as u32, force.as_deref(), &also);
            rt.plan.run(&self.ctx, &schedule, &mut rt.out).await?;
            let dims: Vec<(u32, u32)> = srcs.iter().map(|img| img.dimensions()).collect();
            for (j, (frame, r)) in self.collect(rt, &dims, ro.keep_raw, &mut timing).into_iter().enumerate() {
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

    fn runtime(&self) -> Result<std::sync::MutexGuard<'_, Runtime>> {
        self.rt.lock().map_err(|_| poisoned())
    }

    /// Gather and upload one batch of at most `max_batch` frames into `rt`'s input buffers.
    fn upload(&self, rt: &mut Runtime, imgs: &[&dyn FrameSource], timing: &mut Timing) {
        let t = Instant::now();
        let n = imgs.len();
        let side = INPUT_SIZE as usize;
        let (px_stride, lam_stride) = (4 * side * side, 2 * side);
        for (slot, img) in imgs.iter().enumerate() {
            let px = &mut rt.pixels[slot * px_stride..(slot + 1) * px_stride];
            preprocess::gather(*img, INPUT_SIZE, px, &mut rt.lambdas[slot * lam_stride..(slot + 1) * lam_stride]);
        }
        rt.plan.write_inputs(&self.ctx, &rt.pixels[..n * px_stride], &rt.lambdas[..n * lam_stride]);
        timing.prepare_ms += ms(t);
        timing.batches += 1;
    }

    /// The plan's schedule for `n` uploaded frames in this detector's gate mode.
    fn schedule<'a>(&self, n: u32, forced: Option<&'a [u32]>, also: &'a [u32]) -> Schedule<'a> {
        let dispatch = match (self.opts.gate, forced) {
            (GateMode::Gated, Some(frames)) => Dispatch::Listed(frames),
            (GateMode::Gated, None) if self.gpu_gate() => Dispatch::GpuGate(self.threshold),
            (GateMode::Gated, None) => Dispatch::HostGate(self.threshold),
            (GateMode::Ungated | GateMode::Off, _) => Dispatch::All,
        };
        let gate = self.opts.gate != GateMode::Off;
        Schedule { frames: n, gate, early_threshold: self.early_threshold, dispatch, also, profile: self.opts.profile }
    }

    /// Add the plan's phases to `timing` and post-process what it brought back for frames of
    /// sizes `dims`.
    fn collect(&self, rt: &mut Runtime, dims: &[(u32, u32)], keep_raw: bool, timing: &mut Timing) -> Vec<FrameOut> {
        let out = &rt.out;
        timing.backbone_gate_ms += out.phases.backbone_gate_ms;
        timing.decide_ms += out.phases.decide_ms;
        timing.heads_ms += out.phases.heads_ms;
        for (s, v) in &out.gpu_ms {
            *timing.gpu_ms.entry(s.name()).or_default() += v;
        }
        timing.dispatched += out.dispatched.len();
        let t = Instant::now();
        let frames = self.frames(rt, dims, keep_raw);
        timing.postprocess_ms += ms(t);
        frames
    }

    /// Each frame's result from the plan's outputs: its gate, and the decoded detections (and
    /// raw outputs when `keep_raw`) of the dispatched ones.
    fn frames(&self, rt: &mut Runtime, dims: &[(u32, u32)], keep_raw: bool) -> Vec<FrameOut> {
        let (lf, cf) = rt.plan.head_floats();
        let out = &rt.out;
        let mut slot_of = vec![None; dims.len()];
        for (k, &f) in out.dispatched.iter().enumerate() {
            slot_of[f as usize] = Some(k);
        }
        let jobs: Vec<(usize, usize)> = slot_of.iter().enumerate().filter_map(|(i, s)| s.map(|k| (i, k))).collect();
        // In frame order, as `jobs`.
        let mut decoded = self.decode((out, (lf, cf)), &jobs, dims, &mut rt.scratch).into_iter();
        let gated = self.opts.gate != GateMode::Off;
        let early = gated && self.has_early_gate();
        let mut went_on = vec![false; dims.len()];
        for &f in &out.early {
            went_on[f as usize] = true;
        }
        let mut frames = Vec::with_capacity(dims.len());
        for (i, &(width, height)) in dims.iter().enumerate() {
            let (detections, raw) = match slot_of[i] {
                Some(k) => {
                    let raw = || (out.loc[k * lf..(k + 1) * lf].to_vec(), out.conf[k * cf..(k + 1) * cf].to_vec());
                    (decoded.next().unwrap_or_default(), keep_raw.then(raw))
                }
                None => (Vec::new(), None),
            };
            let frame = Frame {
                width,
                height,
                gate_logits: (gated && went_on[i]).then(|| out.gate_logits(i)),
                gate_prob: (gated && went_on[i]).then(|| out.gate_prob(i)),
                early_gate_prob: early.then(|| out.early_gate_prob(i)),
                dispatched: slot_of[i].is_some(),
                detections,
            };
            frames.push((frame, raw));
        }
        frames
    }

    /// Decode and NMS of each (frame, head slot) of `jobs`, in order. Frames are independent,
    /// so on native they are split over the cores, each thread with its own scratch; on wasm32
    /// (no threads) they run in turn. The results are the same either way.
    fn decode(
        &self,
        (out, (lf, cf)): (&Outputs, (usize, usize)),
        jobs: &[(usize, usize)],
        dims: &[(u32, u32)],
        scratch: &mut Vec<Scratch>,
    ) -> Vec<Vec<Detection>> {
        // The fields, not `self`: on wasm32 the detector's GPU objects are not `Sync`, and the
        // threaded branch must still compile there.
        let (anchors, classes, opts) = (&self.anchors, &self.graph_info.classes, &self.opts.postprocess);
        let one = move |&(i, k): &(usize, usize), s: &mut Scratch| {
            let (loc, conf) = (&out.loc[k * lf..(k + 1) * lf], &out.conf[k * cf..(k + 1) * cf]);
            postprocess::detections(loc, conf, anchors, classes, dims[i], opts, s)
        };
        let cores =
            if cfg!(target_arch = "wasm32") { 1 } else { std::thread::available_parallelism().map_or(1, |n| n.get()) };
        let threads = cores.min(jobs.len()).max(1);
        if scratch.len() < threads {
            scratch.resize_with(threads, Scratch::default);
        }
        if threads == 1 {
            return jobs.iter().map(|j| one(j, &mut scratch[0])).collect();
        }
        std::thread::scope(|sc| {
            let parts = jobs.chunks(jobs.len().div_ceil(threads)).zip(scratch.iter_mut());
            let handles: Vec<_> =
                parts.map(|(part, s)| sc.spawn(move || part.iter().map(|j| one(j, s)).collect::<Vec<_>>())).collect();
            handles.into_iter().flat_map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p))).collect()
        })
    }

    /// Run `images` once (buffers get real data), then time each kernel launch separately
    /// over all of their frames with timestamp queries (every stage over every frame, whatever
    /// the gate decided). Empty when the adapter has no timestamp queries.
    pub fn profile_ops<I: FrameSource>(&self, images: &[I]) -> Result<Vec<crate::plan::OpTime>> {
        let n = images.len().min(self.stats.max_batch as usize);
        self.run(&images[..n], false)?;
        let rt = self.runtime()?;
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
        let rt = self.runtime()?;
        rt.plan.read_tensor(&self.ctx, id, graph.tensors[id].dtype, graph.tensors[id].floats * slots)
    }
}

/// Per image, an error for those with no pixels (the rest stay `None`, to be filled), and the
/// indices of the valid ones.
fn check_images<I: FrameSource>(images: &[I]) -> (Vec<Option<Result<Frame>>>, Vec<usize>) {
    let mut frames: Vec<Option<Result<Frame>>> = (0..images.len()).map(|_| None).collect();
    let mut valid = Vec::new();
    for (i, img) in images.iter().enumerate() {
        let (w, h) = img.dimensions();
        if w == 0 || h == 0 {
            let reason = format!("image is {w}x{h}; it needs at least one pixel");
            frames[i] = Some(Err(Error::Image { index: i, reason }));
        } else {
            valid.push(i);
        }
    }
    (frames, valid)
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// The error of a call that finds a runtime's lock poisoned by an earlier call's panic.
fn poisoned() -> Error {
    Error::Gpu { context: "detector".into(), message: "a previous call panicked".into() }
}
