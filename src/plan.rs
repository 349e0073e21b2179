//! The static execution plan, built once at load: weights uploaded into one buffer, tensors
//! packed into a small arena of reusable buffers (liveness-based), one bind group and pipeline
//! per op, staging buffers for what the host reads back. Per batch nothing is allocated: the
//! host writes the inputs, encodes one compute pass per stage and reads back only gate logits
//! and the head outputs of dispatched frames.

use std::collections::BTreeMap;
use std::num::NonZeroU64;
use std::sync::Arc;
use web_time::Instant;

use wgpu::util::DeviceExt;

use crate::error::Result;
use crate::gpu::GpuContext;
use crate::kernels::Dtype;
use crate::model::{Bind, FrameSet, Graph, Op, Stage, GATE_STRIDE};
use crate::pipelines::{bind_whole_buffers, Compiled, PipelineCache};
use crate::readback::{map_read_into, map_read_with};
use Launch::Direct;

/// One launch: its pipeline, what it binds and its grid (shared by every runtime of a plan).
struct Step {
    name: String,
    kernel: String,
    macs: u64,
    stage: Stage,
    compiled: Arc<Compiled>,
    binds: Vec<Bind>,
    workgroups: (u32, u32),
}

/// What the runtimes of one plan share: weights, pipelines, launches and the arena's layout.
/// A second runtime ([`Plan::twin`]) costs only its own buffers and bind groups.
struct Program {
    weights: wgpu::Buffer,
    steps: Vec<Step>,
    /// The GPU gate's compaction, and the early gate's where the graph has one.
    compact: Arc<Compiled>,
    compact_early: Option<Arc<Compiled>>,
    /// Tensor -> arena buffer, and each arena buffer's bytes for `max_batch` slots.
    tensor_buffer: Vec<usize>,
    sizes: Vec<u64>,
    stats: PlanStats,
    io: crate::model::Io,
}

/// GPU timestamp queries, two per stage.
struct Timestamps {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    read: wgpu::Buffer,
    period_ns: f64,
}

/// How a stage's launches get their number of frame slots.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Launch {
    /// Over this many slots, known on the host.
    Direct(u32),
    /// Over the count a GPU compaction wrote (the stages after a gate).
    Indirect,
}

/// Which frames of a run go through extras and heads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Dispatch<'a> {
    /// Every frame, in the same submission as the backbone.
    All,
    /// These frames (ascending slots), after the gate's submission.
    Listed(&'a [u32]),
    /// The frames whose person probability is above the threshold, decided on the host
    /// between two submissions.
    HostGate(f32),
    /// The same decided on the GPU: extras and heads launch indirectly in one submission.
    GpuGate(f32),
}

/// What one run of the plan does, as data: the detector's gate mode and its dispatched frames.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Schedule<'a> {
    /// Frame slots holding input (`write_inputs`).
    pub frames: u32,
    /// Run the gates and read their logits back.
    pub gate: bool,
    /// The early gate's threshold, with [`Dispatch::HostGate`] / [`Dispatch::GpuGate`] on a
    /// graph that has one.
    pub early_threshold: f32,
    pub dispatch: Dispatch<'a>,
    /// With [`Dispatch::HostGate`] / [`Dispatch::GpuGate`]: slots dispatched whatever the gate
    /// says (ascending), added to the frames it keeps.
    pub also: &'a [u32],
    /// Time each stage with timestamp queries (where the adapter has them).
    pub profile: bool,
}

/// Host wall-clock milliseconds of a run's phases.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Phases {
    /// Submit of preprocess + backbone (+ gate) until the gate logits are on the host (runs
    /// that decide on the host only).
    pub backbone_gate_ms: f64,
    /// Gate decision and upload of the compacted frame list.
    pub decide_ms: f64,
    /// Extras + heads until their outputs are on the host (one-submission runs: all of it).
    pub heads_ms: f64,
}

/// What a run brought back; the buffers are sized once for `max_batch` frames.
#[derive(Debug, Default)]
pub(crate) struct Outputs {
    /// Gate logits, `GATE_STRIDE` floats per frame (for the frames in `early`, when the gate ran).
    pub gate: Vec<f32>,
    /// The early gate's logits per frame (when it ran).
    pub early_gate: Vec<f32>,
    /// The frames that went on after features.5, ascending (every frame without an early gate):
    /// slot `k` of features.6..8 and the gate holds frame `early[k]`.
    pub early: Vec<u32>,
    /// The dispatched frames, ascending; head slot `k` holds frame `dispatched[k]`.
    pub dispatched: Vec<u32>,
    /// The `early` slot of each dispatched frame (host decisions; the GPU-driven gate keeps
    /// them on the GPU).
    pub dispatched_slots: Vec<u32>,
    /// Gate logits as read, per `early` slot.
    gate_slots: Vec<f32>,
    /// Box regression and class logits per dispatched frame.
    pub loc: Vec<f32>,
    pub conf: Vec<f32>,
    pub phases: Phases,
    /// GPU milliseconds per stage that ran (when profiling).
    pub gpu_ms: BTreeMap<Stage, f64>,
}

impl Outputs {
    /// Frame `i`'s gate logits (background, person).
    pub fn gate_logits(&self, i: usize) -> [f32; 2] {
        [self.gate[i * GATE_STRIDE], self.gate[i * GATE_STRIDE + 1]]
    }

    /// `softmax(gate logits)[1]` of frame `i`.
    pub fn gate_prob(&self, i: usize) -> f32 {
        prob(self.gate_logits(i))
    }

    /// Frame `i`'s early gate logits.
    pub fn early_gate_logits(&self, i: usize) -> [f32; 2] {
        [self.early_gate[i * GATE_STRIDE], self.early_gate[i * GATE_STRIDE + 1]]
    }

    /// `softmax(early gate logits)[1]` of frame `i`.
    pub fn early_gate_prob(&self, i: usize) -> f32 {
        prob(self.early_gate_logits(i))
    }

    /// Spread the gate logits read per `early` slot over the frames.
    fn scatter_gate(&mut self) {
        for (k, &f) in self.early.iter().enumerate() {
            let (src, dst) = (k * GATE_STRIDE, f as usize * GATE_STRIDE);
            self.gate[dst..dst + GATE_STRIDE].copy_from_slice(&self.gate_slots[src..src + GATE_STRIDE]);
        }
    }
}

/// The compacted list a GPU gate over `n` slots wrote in the last batch.
async fn read_compaction(
    ctx: &GpuContext,
    c: &Compaction,
    n: usize,
    after: &wgpu::SubmissionIndex,
    out: &mut Vec<u32>,
) -> Result<()> {
    let range = (0, 4 * (1 + n as u64));
    map_read_with(ctx, &c.info_read, range, after, "reading a gate's frame list", |b| {
        let v: &[u32] = bytemuck::cast_slice(b);
        let k = (v[0] as usize).min(n);
        out.clear();
        out.extend_from_slice(&v[1..1 + k]);
    })
    .await
}

/// `softmax(logits)[1]`, as the compaction shader computes it.
fn prob([l0, l1]: [f32; 2]) -> f32 {
    1.0 / (1.0 + (l0 - l1).exp())
}

fn set_frames(list: &mut Vec<u32>, frames: impl IntoIterator<Item = u32>) {
    list.clear();
    list.extend(frames);
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// A GPU-driven gate's compaction (`shaders/gate_compact.wgsl`): its pipeline and buffers.
struct Compaction {
    compiled: Arc<Compiled>,
    bind_group: wgpu::BindGroup,
    params: wgpu::Buffer,
    info: wgpu::Buffer,
    info_read: wgpu::Buffer,
    args: wgpu::Buffer,
    /// For each dispatch of the plan, its index among the launches this compaction sizes.
    launch_of: Vec<Option<usize>>,
    _dims: wgpu::Buffer,
}

/// What one compaction reads and writes.
struct CompactionIo<'a> {
    logits: &'a wgpu::Buffer,
    /// (count, frame per slot): the early compaction's `info`, or an identity list.
    source: &'a wgpu::Buffer,
    frames: &'a wgpu::Buffer,
    slots: &'a wgpu::Buffer,
}

/// The stages whose launches the early gate's compaction sizes, and the gate's.
const AFTER_EARLY: [Stage; 2] = [Stage::Late, Stage::Gate];
const AFTER_GATE: [Stage; 1] = [Stage::Heads];

/// GPU time of one dispatch (from [`crate::Detector::profile_ops`]).
#[derive(Debug, Clone)]
pub struct OpTime {
    pub name: String,
    pub kernel: String,
    pub stage: &'static str,
    /// Multiply-adds of the dispatch (all its frame slots).
    pub macs: u64,
    pub ms: f64,
}

/// Memory and launch counts of a plan, for reports.
#[derive(Debug, Clone, Default)]
pub struct PlanStats {
    /// The kernel family the plan was built with.
    pub kernels: Option<crate::kernels::KernelProfile>,
    /// How feature maps are stored (f16 storage, or f32).
    pub maps: Dtype,
    /// f16 storage was asked for (it falls back to f32 where the adapter lacks `shader-f16`).
    pub f16_requested: bool,
    pub max_batch: u32,
    pub arena_buffers: usize,
    pub arena_bytes: u64,
    pub weight_bytes: u64,
    pub pipelines: usize,
    pub dispatches: BTreeMap<&'static str, usize>,
    /// Multiply-adds per frame per stage.
    pub macs: BTreeMap<&'static str, u64>,
    /// Every launch in order: what runs, what it writes and where.
    pub ops: Vec<OpSummary>,
}

/// One launch of the plan, for `gated-ssd info --ops` and docs/ARCHITECTURE.md.
#[derive(Debug, Clone)]
pub struct OpSummary {
    pub stage: &'static str,
    pub name: String,
    pub shader: String,
    /// The tensor it writes and that tensor's arena buffer.
    pub output: String,
    pub buffer: usize,
    pub floats_per_frame: usize,
    pub macs_per_frame: u64,
}

/// A plan runtime: the shared program and one set of arena, input, output and staging
/// buffers (one batch in flight).
pub(crate) struct Plan {
    program: Arc<Program>,
    buffers: Vec<wgpu::Buffer>,
    /// The frame lists kernels read ([`FrameSet`]), written by the host or a compaction.
    frames_dispatched: wgpu::Buffer,
    frames_early: wgpu::Buffer,
    frames_dispatched_late: wgpu::Buffer,
    /// One per step of the program.
    bind_groups: Vec<wgpu::BindGroup>,
    gate_read: wgpu::Buffer,
    early_read: wgpu::Buffer,
    /// Staging for `heads`: per frame slot [bbox_regression | cls_logits].
    heads_read: wgpu::Buffer,
    timestamps: Option<Timestamps>,
    /// The GPU gate's compaction, and the early gate's where the graph has one.
    gpu_gate: Compaction,
    gpu_early: Option<Compaction>,
    _keep: Vec<wgpu::Buffer>,
}

/// A run whose first submission is queued: what [`Plan::finish`] needs to complete it.
pub(crate) struct Submitted {
    index: wgpu::SubmissionIndex,
    stages: Vec<(Stage, Launch)>,
    one_pass: bool,
    started: Instant,
}

fn buffer(device: &wgpu::Device, label: &str, size: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size.max(16),
        usage,
        mapped_at_creation: false,
    })
}

/// Assign tensors to arena buffers by liveness: a tensor's buffer is free again after the last
/// op that touches it. Returns (tensor -> buffer, buffer sizes in bytes per slot).
fn allocate(graph: &Graph, keep_all: bool) -> (Vec<usize>, Vec<usize>) {
    let n = graph.tensors.len();
    let mut last_use = vec![0usize; n];
    for (i, op) in graph.ops.iter().enumerate() {
        for b in &op.binds {
            if let Bind::Tensor(t) = b {
                last_use[*t] = i;
            }
        }
    }
    let mut assign = vec![usize::MAX; n];
    let mut sizes: Vec<usize> = Vec::new();
    let mut free: Vec<usize> = Vec::new();
    for (i, op) in graph.ops.iter().enumerate() {
        let out = op.output();
        if assign[out] == usize::MAX {
            let need = graph.tensors[out].bytes();
            let pinned = keep_all || graph.tensors[out].pinned;
            // Best fit among free buffers; otherwise grow the largest free one; otherwise new.
            let pick = if pinned {
                None
            } else {
                free.iter()
                    .enumerate()
                    .filter(|(_, &b)| sizes[b] >= need)
                    .min_by_key(|(_, &b)| sizes[b])
                    .or_else(|| free.iter().enumerate().max_by_key(|(_, &b)| sizes[b]))
                    .map(|(j, _)| j)
            };
            let b = match pick {
                Some(j) => free.swap_remove(j),
                None => {
                    sizes.push(0);
                    sizes.len() - 1
                }
            };
            sizes[b] = sizes[b].max(need);
            assign[out] = b;
        }
        for bind in &op.binds {
            if let Bind::Tensor(t) = bind {
                let t = *t;
                if last_use[t] == i && !(keep_all || graph.tensors[t].pinned) && !free.contains(&assign[t]) {
                    free.push(assign[t]);
                }
            }
        }
    }
    // Host inputs are written, not produced by an op: give each its own buffer.
    for (a, t) in assign.iter_mut().zip(&graph.tensors) {
        if *a == usize::MAX {
            sizes.push(t.bytes());
            *a = sizes.len() - 1;
        }
    }
    (assign, sizes)
}

/// The buffers a plan binds: what each [`Bind`] of an op resolves to.
struct Bound<'a> {
    buffers: &'a [wgpu::Buffer],
    assign: &'a [usize],
    weights: &'a wgpu::Buffer,
    identity: &'a wgpu::Buffer,
    dispatched: &'a wgpu::Buffer,
    early: &'a wgpu::Buffer,
    dispatched_late: &'a wgpu::Buffer,
    unused: &'a wgpu::Buffer,
}

impl Bound<'_> {
    /// The bind group of `step` on these buffers.
    fn bind_group(&self, device: &wgpu::Device, step: &Step) -> wgpu::BindGroup {
        let entries: Vec<wgpu::BindGroupEntry> = step
            .binds
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let resource = match b {
                    Bind::Tensor(t) => self.buffers[self.assign[*t]].as_entire_binding(),
                    Bind::Weight(r) => wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: self.weights,
                        offset: r.offset as u64 * 4,
                        size: NonZeroU64::new((r.len.max(4) as u64) * 4),
                    }),
                    Bind::Frames(FrameSet::Identity) => self.identity.as_entire_binding(),
                    Bind::Frames(FrameSet::Dispatched) => self.dispatched.as_entire_binding(),
                    Bind::Frames(FrameSet::Early) => self.early.as_entire_binding(),
                    Bind::Frames(FrameSet::DispatchedLate) => self.dispatched_late.as_entire_binding(),
                    Bind::Unused => self.unused.as_entire_binding(),
                };
                wgpu::BindGroupEntry { binding: i as u32, resource }
            })
            .collect();
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(&step.name),
            layout: &step.compiled.layout,
            entries: &entries,
        })
    }
}

/// `op`'s launch with its pipeline from `cache`.
fn step(device: &wgpu::Device, cache: &mut PipelineCache, op: &Op) -> Result<Step> {
    Ok(Step {
        name: op.name.clone(),
        kernel: op.kernel.shader().name().into_owned(),
        macs: op.kernel.macs(),
        stage: op.stage,
        compiled: cache.get(device, &op.kernel, op.storage)?,
        binds: op.binds.clone(),
        workgroups: op.kernel.workgroups(),
    })
}

/// Launch counts, multiply-adds and the launch table of a plan (buffers and pipelines are
/// counted by the caller).
fn summary(graph: &Graph, assign: &[usize], max_batch: u32) -> PlanStats {
    let mut stats = PlanStats { max_batch, weight_bytes: graph.weights.len() as u64 * 4, ..Default::default() };
    for op in &graph.ops {
        *stats.dispatches.entry(op.stage.name()).or_default() += 1;
        *stats.macs.entry(op.stage.name()).or_default() += op.kernel.macs();
        let out = op.output();
        stats.ops.push(OpSummary {
            stage: op.stage.name(),
            name: op.name.clone(),
            shader: op.kernel.shader().name().into_owned(),
            output: graph.tensors[out].name.clone(),
            buffer: assign[out],
            floats_per_frame: graph.tensors[out].floats,
            macs_per_frame: op.kernel.macs(),
        });
    }
    stats
}

impl Timestamps {
    /// Two queries per stage, where the device has timestamp queries.
    fn new(ctx: &GpuContext) -> Option<Self> {
        let device = &ctx.device;
        let read = wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST;
        ctx.features().contains(wgpu::Features::TIMESTAMP_QUERY).then(|| {
            let n = 2 * Stage::ALL.len() as u32;
            Timestamps {
                set: device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("stage timestamps"),
                    ty: wgpu::QueryType::Timestamp,
                    count: n,
                }),
                resolve: buffer(
                    device,
                    "timestamps",
                    wgpu::QUERY_RESOLVE_BUFFER_ALIGNMENT * Stage::ALL.len() as u64,
                    wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                ),
                read: buffer(device, "timestamps.read", n as u64 * 8, read),
                period_ns: ctx.queue.get_timestamp_period() as f64,
            }
        })
    }
}

impl Compaction {
    /// The compaction kernel for the launches of `stages` among `steps`.
    fn kernel(steps: &[Step], stages: &[Stage]) -> crate::kernels::Kernel {
        let launches = steps.iter().filter(|d| stages.contains(&d.stage)).count() as u32;
        crate::kernels::Kernel::GateCompact(crate::kernels::GateCompact { launches })
    }

    /// The compaction pipeline over a gate's logits, writing `io`'s lists and the indirect
    /// arguments of every launch of `stages` among `steps`, for `mb` slots.
    fn new(
        device: &wgpu::Device,
        compiled: Arc<Compiled>,
        (steps, stages): (&[Step], &[Stage]),
        io: CompactionIo,
        mb: u64,
    ) -> Self {
        let mut launch_of = vec![None; steps.len()];
        let mut dims: Vec<[u32; 2]> = Vec::new();
        for (i, d) in steps.iter().enumerate() {
            if stages.contains(&d.stage) {
                launch_of[i] = Some(dims.len());
                dims.push([d.workgroups.0, d.workgroups.1]);
            }
        }
        let dims_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("gate.dims"),
            contents: bytemuck::cast_slice(&dims),
            usage: wgpu::BufferUsages::STORAGE,
        });
        let read = wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST;
        // Threshold bits, N, then one force flag per slot.
        let params =
            buffer(device, "gate.params", 4 * (2 + mb), wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST);
        let info =
            buffer(device, "gate.info", 4 * (1 + mb), wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC);
        let info_read = buffer(device, "gate.info.read", 4 * (1 + mb), read);
        let args = buffer(
            device,
            "gate.args",
            12 * dims.len() as u64,
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::INDIRECT,
        );
        let bound = [io.logits, &params, &dims_buf, io.source, io.frames, io.slots, &info, &args];
        let bind_group = bind_whole_buffers(device, Some("gate compaction"), &compiled, &bound);
        Compaction { compiled, bind_group, params, info, info_read, args, launch_of, _dims: dims_buf }
    }
}

impl Plan {
    /// Largest batch whose biggest tensor fits one storage binding.
    pub fn batch_limit(graph: &Graph, limits: &wgpu::Limits) -> u32 {
        let biggest = graph.tensors.iter().map(|t| t.bytes() as u64).max().unwrap_or(1);
        let by_binding = limits.max_storage_buffer_binding_size / biggest;
        let by_buffer = limits.max_buffer_size / biggest;
        by_binding.min(by_buffer).min(limits.max_compute_workgroups_per_dimension as u64).max(1) as u32
    }

    pub fn new(ctx: &GpuContext, graph: &Graph, max_batch: u32, keep_all: bool) -> Result<Self> {
        let device = &ctx.device;
        let (assign, sizes) = allocate(graph, keep_all);
        let mb = max_batch as u64;
        let program = ctx.scoped("building the execution plan", || {
            let weights = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("weights"),
                contents: bytemuck::cast_slice(&graph.weights),
                usage: wgpu::BufferUsages::STORAGE,
            });
            let mut cache = PipelineCache::default();
            let wanted: Vec<_> = graph.ops.iter().map(|op| (&op.kernel, op.storage)).collect();
            cache.prepare(ctx, &wanted)?;
            let steps: Vec<Step> = graph.ops.iter().map(|op| step(device, &mut cache, op)).collect::<Result<_>>()?;
            let f32s = crate::kernels::Storage::F32;
            let compact = cache.get(device, &Compaction::kernel(&steps, &AFTER_GATE), f32s)?;
            let compact_early = match graph.io.early_gate_logits {
                Some(_) => Some(cache.get(device, &Compaction::kernel(&steps, &AFTER_EARLY), f32s)?),
                None => None,
            };
            let mut stats = summary(graph, &assign, max_batch);
            stats.arena_buffers = sizes.len();
            stats.arena_bytes = sizes.iter().map(|&b| b as u64 * mb).sum();
            stats.pipelines = cache.len();
            let sizes = sizes.iter().map(|&b| b as u64 * mb).collect();
            Ok::<_, crate::error::Error>(Program {
                weights,
                steps,
                compact,
                compact_early,
                tensor_buffer: assign,
                sizes,
                stats,
                io: graph.io,
            })
        })??;
        Self::runtime(ctx, Arc::new(program))
    }

    /// A second runtime of the same program (weights and pipelines shared), so that one batch
    /// can run while the previous one is read back.
    pub fn twin(&self, ctx: &GpuContext) -> Result<Self> {
        Self::runtime(ctx, self.program.clone())
    }

    /// Arena, input, output and staging buffers and bind groups for `program`.
    fn runtime(ctx: &GpuContext, program: Arc<Program>) -> Result<Self> {
        let device = &ctx.device;
        let p = &*program;
        let mb = p.stats.max_batch as u64;
        ctx.scoped("allocating the plan's buffers", || {
            let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC;
            let buffers: Vec<wgpu::Buffer> =
                p.sizes.iter().enumerate().map(|(i, &b)| buffer(device, &format!("arena{i}"), b, usage)).collect();
            let identity: Vec<u32> = (0..mb as u32).collect();
            let init = |label, contents: &[u8], usage| {
                device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: Some(label), contents, usage })
            };
            let frames_identity = init("frames.identity", bytemuck::cast_slice(&identity), wgpu::BufferUsages::STORAGE);
            // The source list of a gate over every frame: count "all", frame k in slot k.
            let all: Vec<u32> = std::iter::once(u32::MAX).chain(0..mb as u32).collect();
            let source_all = init("frames.all", bytemuck::cast_slice(&all), wgpu::BufferUsages::STORAGE);
            let list_usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
            let list = |label| init(label, bytemuck::cast_slice(&identity), list_usage);
            let frames_dispatched = list("frames.dispatched");
            let frames_early = list("frames.early");
            let frames_dispatched_late = list("frames.dispatched_late");
            let early_slots = list("frames.early_slots");
            let unused = buffer(device, "unused", 16, wgpu::BufferUsages::STORAGE);
            let bound = Bound {
                buffers: &buffers,
                assign: &p.tensor_buffer,
                weights: &p.weights,
                identity: &frames_identity,
                dispatched: &frames_dispatched,
                early: &frames_early,
                dispatched_late: &frames_dispatched_late,
                unused: &unused,
            };
            let bind_groups = p.steps.iter().map(|d| bound.bind_group(device, d)).collect();
            let read = wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST;
            let gate_read = buffer(device, "gate.read", (GATE_STRIDE as u64) * 4 * mb, read);
            let early_read = buffer(device, "gate_early.read", (GATE_STRIDE as u64) * 4 * mb, read);
            let heads_read = buffer(device, "heads.read", (p.io.loc_floats + p.io.conf_floats) as u64 * 4 * mb, read);
            let tensor = |t: usize| &buffers[p.tensor_buffer[t]];
            let gpu_early = p.compact_early.as_ref().zip(p.io.early_gate_logits).map(|(compiled, logits)| {
                let io = CompactionIo {
                    logits: tensor(logits),
                    source: &source_all,
                    frames: &frames_early,
                    slots: &early_slots,
                };
                Compaction::new(device, compiled.clone(), (&p.steps, &AFTER_EARLY), io, mb)
            });
            let io = CompactionIo {
                logits: tensor(p.io.gate_logits),
                source: gpu_early.as_ref().map_or(&source_all, |e| &e.info),
                frames: &frames_dispatched,
                slots: &frames_dispatched_late,
            };
            let gpu_gate = Compaction::new(device, p.compact.clone(), (&p.steps, &AFTER_GATE), io, mb);
            Plan {
                gpu_gate,
                gpu_early,
                buffers,
                frames_dispatched,
                frames_early,
                frames_dispatched_late,
                bind_groups,
                gate_read,
                early_read,
                heads_read,
                timestamps: Timestamps::new(ctx),
                _keep: vec![frames_identity, source_all, early_slots, unused],
                program: program.clone(),
            }
        })
    }

    /// Memory and launch counts.
    pub fn stats(&self) -> &PlanStats {
        &self.program.stats
    }

    /// Host buffers for the outputs of up to `max_batch` frames.
    pub fn outputs(&self) -> Outputs {
        let mb = self.program.stats.max_batch as usize;
        let (lf, cf) = self.head_floats();
        Outputs {
            gate: vec![0.0; mb * GATE_STRIDE],
            early_gate: vec![0.0; mb * GATE_STRIDE],
            gate_slots: vec![0.0; mb * GATE_STRIDE],
            early: Vec::with_capacity(mb),
            dispatched: Vec::with_capacity(mb),
            dispatched_slots: Vec::with_capacity(mb),
            loc: vec![0.0; mb * lf],
            conf: vec![0.0; mb * cf],
            ..Default::default()
        }
    }

    /// Run `s`: every stage it asks for over its frames, extras and heads over the frames it
    /// dispatches, and read back into `out` what the host needs (gate logits when the gate ran,
    /// the dispatched list, their head outputs, stage times when profiling).
    pub async fn run(&self, ctx: &GpuContext, s: &Schedule<'_>, out: &mut Outputs) -> Result<()> {
        let submitted = self.submit(ctx, s, out).await?;
        self.finish(ctx, s, submitted, out).await
    }

    /// Whether the graph has an early gate (features.6..8 and the gate run per early-list slot).
    fn split(&self) -> bool {
        self.program.io.early_gate_logits.is_some()
    }

    /// Queue the first submission of `s` (all of it with [`Dispatch::All`] and
    /// [`Dispatch::GpuGate`]) without waiting for it: [`Plan::finish`] completes the run.
    pub async fn submit(&self, ctx: &GpuContext, s: &Schedule<'_>, out: &mut Outputs) -> Result<Submitted> {
        let n = s.frames;
        let profile = s.profile && self.timestamps.is_some();
        (out.phases, out.gpu_ms) = (Phases::default(), BTreeMap::new());
        let started = Instant::now();
        let early = self.split() && s.gate;
        let gpu = matches!(s.dispatch, Dispatch::GpuGate(_));
        // The host decides after the early gate: the first submission ends with it.
        let host_early = early && matches!(s.dispatch, Dispatch::HostGate(_));
        // One submission, unless the host decides between the gates and the stages after them.
        let one_pass = matches!(s.dispatch, Dispatch::All | Dispatch::GpuGate(_));
        if !(early && (gpu || host_early)) {
            set_frames(&mut out.early, 0..n); // every frame goes on after features.5
            if self.split() {
                self.write_list(ctx, &self.frames_early, &out.early);
            }
        }
        if s.dispatch == Dispatch::All {
            set_frames(&mut out.dispatched, 0..n);
            set_frames(&mut out.dispatched_slots, 0..n);
            self.write_dispatched(ctx, out);
        }
        let mut stages = vec![(Stage::Preprocess, Direct(n)), (Stage::Backbone, Direct(n))];
        if early {
            stages.push((Stage::EarlyGate, Direct(n)));
        }
        // After the early gate (features.6..8, the gate) and after the gate (extras, heads).
        let (mut middle, mut tail) = (Vec::new(), Vec::new());
        if !host_early {
            let launch = if gpu && early { Launch::Indirect } else { Direct(n) };
            if self.split() {
                middle.push((Stage::Late, launch));
            }
            if s.gate {
                middle.push((Stage::Gate, launch));
            }
            match s.dispatch {
                Dispatch::All => tail.push((Stage::Heads, Direct(n))),
                Dispatch::GpuGate(_) => tail.push((Stage::Heads, Launch::Indirect)),
                Dispatch::Listed(_) | Dispatch::HostGate(_) => {}
            }
        }
        let context = match s.dispatch {
            Dispatch::All => "running the network",
            Dispatch::GpuGate(_) => "running the GPU-gated network",
            Dispatch::Listed(_) | Dispatch::HostGate(_) => "running backbone and gate",
        };
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        let index = ctx
            .scoped_async(context, || {
                self.encode(&mut enc, &stages, profile);
                if let Some(t) = self.program.io.early_gate_logits.filter(|_| early) {
                    self.copy_logits(&mut enc, t, &self.early_read, n);
                }
                if let (true, Some(c), Dispatch::GpuGate(_)) = (early, &self.gpu_early, s.dispatch) {
                    // The GPU decides and compacts; the stages after each gate launch
                    // indirectly over the frames it keeps: no round trip in the middle.
                    self.encode_compaction(ctx, &mut enc, c, (n, s.early_threshold), s.also);
                }
                self.encode(&mut enc, &middle, profile);
                if s.gate && !host_early {
                    self.copy_logits(&mut enc, self.program.io.gate_logits, &self.gate_read, n);
                }
                if let Dispatch::GpuGate(threshold) = s.dispatch {
                    self.encode_compaction(ctx, &mut enc, &self.gpu_gate, (n, threshold), s.also);
                }
                self.encode(&mut enc, &tail, profile);
                if one_pass {
                    self.copy_heads(&mut enc, n);
                }
                ctx.queue.submit([enc.finish()])
            })
            .await?;
        stages.extend(middle);
        stages.extend(tail);
        Ok(Submitted { index, stages, one_pass, started })
    }

    /// Complete a run [`Plan::submit`] queued: wait for its submission only (not the whole
    /// queue), read back what the host needs, and with host decisions run the stages after
    /// each gate.
    pub async fn finish(&self, ctx: &GpuContext, s: &Schedule<'_>, sub: Submitted, out: &mut Outputs) -> Result<()> {
        let Submitted { mut index, mut stages, one_pass, started } = sub;
        let n = s.frames as usize;
        let profile = s.profile && self.timestamps.is_some();
        let early = self.split() && s.gate;
        if early {
            let logits = &mut out.early_gate[..n * GATE_STRIDE];
            map_read_into(ctx, &self.early_read, 0, &index, logits, "reading early gate logits").await?;
        }
        if let Dispatch::GpuGate(_) = s.dispatch {
            if let (true, Some(c)) = (early, &self.gpu_early) {
                read_compaction(ctx, c, n, &index, &mut out.early).await?;
            }
            read_compaction(ctx, &self.gpu_gate, n, &index, &mut out.dispatched).await?;
        }
        if early && matches!(s.dispatch, Dispatch::HostGate(_)) {
            if let Some((late, ran)) = self.run_late_after_early(ctx, s, out, profile).await? {
                stages.extend(ran);
                index = late;
            }
        }
        let k = out.early.len();
        if s.gate && k > 0 {
            let logits = &mut out.gate_slots[..k * GATE_STRIDE];
            map_read_into(ctx, &self.gate_read, 0, &index, logits, "reading gate logits").await?;
            out.scatter_gate();
        }
        if one_pass {
            self.read_dispatched_heads(ctx, &index, out).await?;
            out.phases.heads_ms = ms(started);
        } else {
            out.phases.backbone_gate_ms = ms(started) - out.phases.decide_ms;
            if let Some(heads) = self.run_heads_after_gate(ctx, s, out, profile).await? {
                stages.push((Stage::Heads, Direct(out.dispatched.len() as u32)));
                index = heads;
            }
        }
        if profile {
            let ran: Vec<Stage> = stages.iter().map(|(stage, _)| *stage).collect();
            out.gpu_ms = self.read_timestamps(ctx, &index, &ran).await?;
        }
        Ok(())
    }

    /// The host's half after the early gate: keep the frames it passes (and those in
    /// `s.also`), then run features.6..8 and the gate over them in a second submission.
    /// Returns that submission and its stages when any frame went on.
    async fn run_late_after_early(
        &self,
        ctx: &GpuContext,
        s: &Schedule<'_>,
        out: &mut Outputs,
        profile: bool,
    ) -> Result<Option<(wgpu::SubmissionIndex, [(Stage, Launch); 2])>> {
        let t = Instant::now();
        out.early.clear();
        for i in 0..s.frames {
            if out.early_gate_prob(i as usize) > s.early_threshold || s.also.contains(&i) {
                out.early.push(i);
            }
        }
        self.write_list(ctx, &self.frames_early, &out.early);
        out.phases.decide_ms += ms(t);
        let k = out.early.len() as u32;
        if k == 0 {
            return Ok(None);
        }
        let stages = [(Stage::Late, Direct(k)), (Stage::Gate, Direct(k))];
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        let index = ctx
            .scoped_async("running features.6-8 and the gate", || {
                self.encode(&mut enc, &stages, profile);
                self.copy_logits(&mut enc, self.program.io.gate_logits, &self.gate_read, k);
                ctx.queue.submit([enc.finish()])
            })
            .await?;
        Ok(Some((index, stages)))
    }

    /// The host's half of a gated run: decide the dispatched frames from the logits (or take
    /// the listed ones), then run extras and heads over them in a second submission. Returns
    /// that submission when the heads ran.
    async fn run_heads_after_gate(
        &self,
        ctx: &GpuContext,
        s: &Schedule<'_>,
        out: &mut Outputs,
        profile: bool,
    ) -> Result<Option<wgpu::SubmissionIndex>> {
        let t = Instant::now();
        out.dispatched.clear();
        out.dispatched_slots.clear();
        match s.dispatch {
            // Every frame went on after features.5: slot k holds frame k.
            Dispatch::Listed(frames) => {
                out.dispatched.extend_from_slice(frames);
                out.dispatched_slots.extend_from_slice(frames);
            }
            Dispatch::HostGate(threshold) => {
                for (k, &f) in out.early.iter().enumerate() {
                    if out.gate_prob(f as usize) > threshold || s.also.contains(&f) {
                        out.dispatched.push(f);
                        out.dispatched_slots.push(k as u32);
                    }
                }
            }
            // Decided with the first submission.
            Dispatch::All | Dispatch::GpuGate(_) => {}
        }
        self.write_dispatched(ctx, out);
        out.phases.decide_ms += ms(t);
        let t = Instant::now();
        let k = out.dispatched.len() as u32;
        let mut ran = None;
        if k > 0 {
            let mut enc = ctx.device.create_command_encoder(&Default::default());
            let index = ctx
                .scoped_async("running extras and heads", || {
                    self.encode(&mut enc, &[(Stage::Heads, Direct(k))], profile);
                    self.copy_heads(&mut enc, k);
                    ctx.queue.submit([enc.finish()])
                })
                .await?;
            self.read_dispatched_heads(ctx, &index, out).await?;
            ran = Some(index);
        }
        out.phases.heads_ms = ms(t);
        Ok(ran)
    }

    /// The head outputs of the dispatched frames into `out.loc` / `out.conf`.
    async fn read_dispatched_heads(
        &self,
        ctx: &GpuContext,
        after: &wgpu::SubmissionIndex,
        out: &mut Outputs,
    ) -> Result<()> {
        let k = out.dispatched.len();
        let (lf, cf) = self.head_floats();
        self.read_heads(ctx, after, &mut out.loc[..k * lf], &mut out.conf[..k * cf]).await
    }

    /// Upload the gathered pixels and interpolation weights of `n` frames.
    pub fn write_inputs(&self, ctx: &GpuContext, pixels: &[u32], lambdas: &[f32]) {
        ctx.queue.write_buffer(
            &self.buffers[self.program.tensor_buffer[self.program.io.pixels]],
            0,
            bytemuck::cast_slice(pixels),
        );
        ctx.queue.write_buffer(
            &self.buffers[self.program.tensor_buffer[self.program.io.lambdas]],
            0,
            bytemuck::cast_slice(lambdas),
        );
    }

    /// Set a frame list kernels read.
    fn write_list(&self, ctx: &GpuContext, list: &wgpu::Buffer, frames: &[u32]) {
        if !frames.is_empty() {
            ctx.queue.write_buffer(list, 0, bytemuck::cast_slice(frames));
        }
    }

    /// Set the lists of dispatched frames the extras and heads read: the frames, and with an
    /// early gate their early-list slots.
    fn write_dispatched(&self, ctx: &GpuContext, out: &Outputs) {
        self.write_list(ctx, &self.frames_dispatched, &out.dispatched);
        if self.split() {
            self.write_list(ctx, &self.frames_dispatched_late, &out.dispatched_slots);
        }
    }

    /// Encode the passes of `stages` (one compute pass per stage, with timestamps when the
    /// adapter has them and `profile` is set).
    fn encode(&self, enc: &mut wgpu::CommandEncoder, stages: &[(Stage, Launch)], profile: bool) {
        for &(stage, launch) in stages {
            if launch == Launch::Direct(0) {
                continue;
            }
            let si = Stage::ALL.iter().position(|s| *s == stage).unwrap_or(0) as u32;
            let ts = self.timestamps.as_ref().filter(|_| profile).map(|t| wgpu::ComputePassTimestampWrites {
                query_set: &t.set,
                beginning_of_pass_write_index: Some(2 * si),
                end_of_pass_write_index: Some(2 * si + 1),
            });
            let mut pass = enc
                .begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some(stage.name()), timestamp_writes: ts });
            let steps = self.program.steps.iter().zip(&self.bind_groups).enumerate();
            for (i, (d, bind_group)) in steps.filter(|(_, (d, _))| d.stage == stage) {
                pass.set_pipeline(&d.compiled.pipeline);
                pass.set_bind_group(0, bind_group, &[]);
                match launch {
                    Launch::Direct(slots) => pass.dispatch_workgroups(d.workgroups.0, d.workgroups.1, slots),
                    Launch::Indirect => {
                        // The compaction after the gate sizes the heads, the early one the rest.
                        let c =
                            if AFTER_GATE.contains(&stage) { Some(&self.gpu_gate) } else { self.gpu_early.as_ref() };
                        let c = c.expect("only stages after a gate launch indirectly");
                        let slot = c.launch_of[i].expect("only stages after a gate launch indirectly");
                        pass.dispatch_workgroups_indirect(&c.args, 12 * slot as u64);
                    }
                }
            }
        }
        if profile {
            if let Some(t) = &self.timestamps {
                for &(stage, launch) in stages {
                    let si = Stage::ALL.iter().position(|s| *s == stage).unwrap_or(0) as u32;
                    if launch != Launch::Direct(0) {
                        // Resolve offsets must be 256-byte aligned: one 256-byte slot per stage.
                        let slot = wgpu::QUERY_RESOLVE_BUFFER_ALIGNMENT * si as u64;
                        enc.resolve_query_set(&t.set, 2 * si..2 * si + 2, &t.resolve, slot);
                        enc.copy_buffer_to_buffer(&t.resolve, slot, &t.read, 16 * si as u64, 16);
                    }
                }
            }
        }
    }

    /// A GPU-driven gate over `n` slots: compact the frames it keeps, write the indirect
    /// arguments of the launches after it, and copy the compacted list for the host. The
    /// frames in `also` are kept whatever their probability.
    fn encode_compaction(
        &self,
        ctx: &GpuContext,
        enc: &mut wgpu::CommandEncoder,
        c: &Compaction,
        (n, threshold): (u32, f32),
        also: &[u32],
    ) {
        let mut params = vec![0u32; 2 + n as usize];
        params[..2].copy_from_slice(&[threshold.to_bits(), n]);
        for &i in also.iter().filter(|&&i| i < n) {
            params[2 + i as usize] = 1;
        }
        ctx.queue.write_buffer(&c.params, 0, bytemuck::cast_slice(&params));
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("gate compaction"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&c.compiled.pipeline);
            pass.set_bind_group(0, &c.bind_group, &[]);
            pass.dispatch_workgroups(1, 1, 1);
        }
        enc.copy_buffer_to_buffer(&c.info, 0, &c.info_read, 0, 4 * (1 + n as u64));
    }

    /// Copy the logits of a gate (`tensor`) for `n` slots into `read`.
    fn copy_logits(&self, enc: &mut wgpu::CommandEncoder, tensor: usize, read: &wgpu::Buffer, n: u32) {
        let bytes = GATE_STRIDE as u64 * 4 * n as u64;
        enc.copy_buffer_to_buffer(&self.buffers[self.program.tensor_buffer[tensor]], 0, read, 0, bytes);
    }

    fn copy_heads(&self, enc: &mut wgpu::CommandEncoder, k: u32) {
        let (lf, cf) = self.head_floats();
        let bytes = (lf + cf) as u64 * 4 * k as u64;
        enc.copy_buffer_to_buffer(
            &self.buffers[self.program.tensor_buffer[self.program.io.heads]],
            0,
            &self.heads_read,
            0,
            bytes,
        );
    }

    /// Floats per frame of the box regression and of the class logits.
    pub fn head_floats(&self) -> (usize, usize) {
        (self.program.io.loc_floats, self.program.io.conf_floats)
    }

    /// The head outputs of the first `loc.len() / loc_floats` frame slots, split into box
    /// regression and class logits (no allocation).
    async fn read_heads(
        &self,
        ctx: &GpuContext,
        after: &wgpu::SubmissionIndex,
        loc: &mut [f32],
        conf: &mut [f32],
    ) -> Result<()> {
        let (lf, cf) = self.head_floats();
        let k = loc.len() / lf;
        debug_assert!(loc.len() == k * lf && conf.len() == k * cf, "read_heads: whole frame slots");
        if k == 0 {
            return Ok(());
        }
        let bytes = ((lf + cf) * k * 4) as u64;
        map_read_with(ctx, &self.heads_read, (0, bytes), after, "reading head outputs", |b| {
            let v: &[f32] = bytemuck::cast_slice(b);
            for ((slot, l), c) in v.chunks_exact(lf + cf).zip(loc.chunks_exact_mut(lf)).zip(conf.chunks_exact_mut(cf)) {
                l.copy_from_slice(&slot[..lf]);
                c.copy_from_slice(&slot[lf..]);
            }
        })
        .await
    }

    /// GPU milliseconds of the stages the last `encode` calls timed.
    async fn read_timestamps(
        &self,
        ctx: &GpuContext,
        after: &wgpu::SubmissionIndex,
        stages: &[Stage],
    ) -> Result<BTreeMap<Stage, f64>> {
        let mut out = BTreeMap::new();
        let Some(t) = &self.timestamps else {
            return Ok(out);
        };
        let n = 2 * Stage::ALL.len();
        let mut ticks = vec![0u64; n];
        map_read_with(ctx, &t.read, (0, n as u64 * 8), after, "reading timestamps", |b| {
            ticks.copy_from_slice(bytemuck::cast_slice(b))
        })
        .await?;
        for s in stages {
            let si = Stage::ALL.iter().position(|x| x == s).unwrap_or(0);
            let (a, b) = (ticks[2 * si], ticks[2 * si + 1]);
            out.insert(*s, b.saturating_sub(a) as f64 * t.period_ns / 1e6);
        }
        Ok(out)
    }

    /// Time every dispatch on its own (one pass with timestamps each) over `slots(stage)`
    /// frame slots, after a batch has filled the buffers. Diagnostics only: allocates.
    pub fn profile_ops(&self, ctx: &GpuContext, slots: impl Fn(Stage) -> u32) -> Result<Vec<OpTime>> {
        let Some(t) = &self.timestamps else { return Ok(Vec::new()) };
        let device = &ctx.device;
        let n = self.program.steps.len() as u32;
        let set = device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("op timestamps"),
            ty: wgpu::QueryType::Timestamp,
            count: 2 * n,
        });
        let bytes = 16 * n as u64;
        let resolve =
            buffer(device, "op.resolve", bytes, wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC);
        let read = buffer(device, "op.read", bytes, wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST);
        let mut enc = device.create_command_encoder(&Default::default());
        for (i, (d, bind_group)) in self.program.steps.iter().zip(&self.bind_groups).enumerate() {
            let ts = wgpu::ComputePassTimestampWrites {
                query_set: &set,
                beginning_of_pass_write_index: Some(2 * i as u32),
                end_of_pass_write_index: Some(2 * i as u32 + 1),
            };
            let mut pass =
                enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes: Some(ts) });
            pass.set_pipeline(&d.compiled.pipeline);
            pass.set_bind_group(0, bind_group, &[]);
            pass.dispatch_workgroups(d.workgroups.0, d.workgroups.1, slots(d.stage).max(1));
        }
        enc.resolve_query_set(&set, 0..2 * n, &resolve, 0);
        enc.copy_buffer_to_buffer(&resolve, 0, &read, 0, bytes);
        let index = ctx.queue.submit([enc.finish()]);
        let mut ticks = vec![0u64; 2 * n as usize];
        pollster::block_on(map_read_with(ctx, &read, (0, bytes), &index, "reading op timestamps", |b| {
            ticks.copy_from_slice(bytemuck::cast_slice(b))
        }))?;
        Ok(self
            .program
            .steps
            .iter()
            .enumerate()
            .map(|(i, d)| OpTime {
                name: d.name.clone(),
                kernel: d.kernel.clone(),
                stage: d.stage.name(),
                macs: d.macs * slots(d.stage).max(1) as u64,
                ms: ticks[2 * i + 1].saturating_sub(ticks[2 * i]) as f64 * t.period_ns / 1e6,
            })
            .collect())
    }

    /// Read any tensor of the last batch (tests and debugging; meaningful for tensors still
    /// live at the end, or all of them with `keep_all`).
    /// f16 tensors are widened to f32.
    pub fn read_tensor(&self, ctx: &GpuContext, tensor: usize, dtype: Dtype, floats: usize) -> Result<Vec<f32>> {
        let src = &self.buffers[self.program.tensor_buffer[tensor]];
        // Copies must be multiples of 4 bytes; f16 tensors hold whole vec4s, so this only pads.
        let bytes = (floats * dtype.bytes()).div_ceil(4) as u64 * 4;
        let tmp = buffer(&ctx.device, "debug.read", bytes, wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(src, 0, &tmp, 0, bytes);
        let index = ctx.queue.submit([enc.finish()]);
        pollster::block_on(map_read_with(ctx, &tmp, (0, bytes), &index, "reading a tensor", |b| match dtype {
            Dtype::F32 => bytemuck::cast_slice::<u8, f32>(b)[..floats].to_vec(),
            Dtype::F16 => {
                b.chunks_exact(2).take(floats).map(|h| half::f16::from_le_bytes([h[0], h[1]]).to_f32()).collect()
            }
        }))
    }
}
