//! The static execution plan, built once at load: weights uploaded into one buffer, tensors
//! packed into a small arena of reusable buffers (liveness-based), one bind group and pipeline
//! per op, staging buffers for what the host reads back. Per batch nothing is allocated: the
//! host writes the inputs, encodes one compute pass per stage and reads back only gate logits
//! and the head outputs of dispatched frames.

use std::collections::BTreeMap;
use std::num::NonZeroU64;
use std::sync::Arc;

use wgpu::util::DeviceExt;

use crate::error::Result;
use crate::gpu::GpuContext;
use crate::kernels::Dtype;
use crate::model::{Bind, FrameSet, Graph, Stage, GATE_STRIDE};
use crate::pipelines::{bind_whole_buffers, Compiled, PipelineCache};

struct Dispatch {
    name: String,
    kernel: String,
    macs: u64,
    stage: Stage,
    compiled: Arc<Compiled>,
    bind_group: wgpu::BindGroup,
    workgroups: (u32, u32),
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
    /// Over the count the GPU gate wrote (extras and heads only).
    Indirect,
}

/// The GPU-driven gate's pipeline and buffers.
struct GpuGate {
    compiled: Arc<Compiled>,
    bind_group: wgpu::BindGroup,
    params: wgpu::Buffer,
    info: wgpu::Buffer,
    info_read: wgpu::Buffer,
    args: wgpu::Buffer,
    /// For each dispatch of the plan, its index among the indirect launches.
    launch_of: Vec<Option<usize>>,
    _dims: wgpu::Buffer,
}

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

pub(crate) struct Plan {
    tensor_buffer: Vec<usize>,
    buffers: Vec<wgpu::Buffer>,
    frames_dispatched: wgpu::Buffer,
    dispatches: Vec<Dispatch>,
    gate_read: wgpu::Buffer,
    /// Staging for `heads`: per frame slot [bbox_regression | cls_logits].
    heads_read: wgpu::Buffer,
    timestamps: Option<Timestamps>,
    gpu_gate: GpuGate,
    pub stats: PlanStats,
    io: crate::model::Io,
    _keep: Vec<wgpu::Buffer>,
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
        ctx.scoped("building the execution plan", || {
            let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC;
            let buffers: Vec<wgpu::Buffer> = sizes
                .iter()
                .enumerate()
                .map(|(i, &b)| buffer(device, &format!("arena{i}"), b as u64 * mb, usage))
                .collect();
            let weights = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("weights"),
                contents: bytemuck::cast_slice(&graph.weights),
                usage: wgpu::BufferUsages::STORAGE,
            });
            let identity: Vec<u32> = (0..max_batch).collect();
            let frames_identity = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("frames.identity"),
                contents: bytemuck::cast_slice(&identity),
                usage: wgpu::BufferUsages::STORAGE,
            });
            let frames_dispatched = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("frames.dispatched"),
                contents: bytemuck::cast_slice(&identity),
                usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            });
            let unused = buffer(device, "unused", 16, wgpu::BufferUsages::STORAGE);
            let mut cache = PipelineCache::default();
            let wanted: Vec<_> = graph.ops.iter().map(|op| (&op.kernel, op.storage)).collect();
            cache.prepare(ctx, &wanted)?;
            let mut stats = PlanStats { max_batch, ..Default::default() };
            let dispatches: Vec<Dispatch> = graph
                .ops
                .iter()
                .map(|op| {
                    let compiled = cache.get(device, &op.kernel, op.storage)?;
                    let entries: Vec<wgpu::BindGroupEntry> = op
                        .binds
                        .iter()
                        .enumerate()
                        .map(|(i, b)| {
                            let resource = match b {
                                Bind::Tensor(t) => buffers[assign[*t]].as_entire_binding(),
                                Bind::Weight(r) => wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                                    buffer: &weights,
                                    offset: r.offset as u64 * 4,
                                    size: NonZeroU64::new((r.len.max(4) as u64) * 4),
                                }),
                                Bind::Frames(FrameSet::Identity) => frames_identity.as_entire_binding(),
                                Bind::Frames(FrameSet::Dispatched) => frames_dispatched.as_entire_binding(),
                                Bind::Unused => unused.as_entire_binding(),
                            };
                            wgpu::BindGroupEntry { binding: i as u32, resource }
                        })
                        .collect();
                    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                        label: Some(&op.name),
                        layout: &compiled.layout,
                        entries: &entries,
                    });
                    *stats.dispatches.entry(op.stage.name()).or_default() += 1;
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
                    *stats.macs.entry(op.stage.name()).or_default() += op.kernel.macs();
                    Ok(Dispatch {
                        name: op.name.clone(),
                        kernel: op.kernel.shader().name().into_owned(),
                        macs: op.kernel.macs(),
                        stage: op.stage,
                        compiled,
                        bind_group,
                        workgroups: op.kernel.workgroups(),
                    })
                })
                .collect::<Result<_>>()?;
            stats.arena_buffers = buffers.len();
            stats.arena_bytes = sizes.iter().map(|&b| b as u64 * mb).sum();
            stats.weight_bytes = graph.weights.len() as u64 * 4;
            let read = wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST;
            let gate_read = buffer(device, "gate.read", (GATE_STRIDE as u64) * 4 * mb, read);
            let heads_read =
                buffer(device, "heads.read", (graph.io.loc_floats + graph.io.conf_floats) as u64 * 4 * mb, read);
            let timestamps = ctx.features().contains(wgpu::Features::TIMESTAMP_QUERY).then(|| {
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
            });
            // The GPU-driven gate: indirect arguments for every extras/heads launch.
            let mut launch_of = vec![None; dispatches.len()];
            let mut dims: Vec<[u32; 2]> = Vec::new();
            for (i, d) in dispatches.iter().enumerate() {
                if d.stage == Stage::Heads {
                    launch_of[i] = Some(dims.len());
                    dims.push([d.workgroups.0, d.workgroups.1]);
                }
            }
            let compact =
                crate::kernels::Kernel::GateCompact(crate::kernels::GateCompact { launches: dims.len() as u32 });
            let compiled = cache.get(device, &compact, crate::kernels::Storage::F32)?;
            let dims_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("gate.dims"),
                contents: bytemuck::cast_slice(&dims),
                usage: wgpu::BufferUsages::STORAGE,
            });
            let params = buffer(device, "gate.params", 8, wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST);
            let info =
                buffer(device, "gate.info", 4 * (1 + mb), wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC);
            let info_read = buffer(device, "gate.info.read", 4 * (1 + mb), read);
            let args = buffer(
                device,
                "gate.args",
                12 * dims.len() as u64,
                wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::INDIRECT,
            );
            let bound = [&buffers[assign[graph.io.gate_logits]], &params, &dims_buf, &frames_dispatched, &info, &args];
            let bind_group = bind_whole_buffers(device, Some("gate compaction"), &compiled, &bound);
            let gpu_gate = GpuGate { compiled, bind_group, params, info, info_read, args, launch_of, _dims: dims_buf };
            stats.pipelines = cache.len();
            Ok(Plan {
                tensor_buffer: assign,
                gpu_gate,
                buffers,
                frames_dispatched,
                dispatches,
                gate_read,
                heads_read,
                timestamps,
                stats,
                io: graph.io,
                _keep: vec![weights, frames_identity, unused],
            })
        })?
    }

    pub fn has_timestamps(&self) -> bool {
        self.timestamps.is_some()
    }

    /// Upload the gathered pixels and interpolation weights of `n` frames.
    pub fn write_inputs(&self, ctx: &GpuContext, pixels: &[u32], lambdas: &[f32]) {
        ctx.queue.write_buffer(&self.buffers[self.tensor_buffer[self.io.pixels]], 0, bytemuck::cast_slice(pixels));
        ctx.queue.write_buffer(&self.buffers[self.tensor_buffer[self.io.lambdas]], 0, bytemuck::cast_slice(lambdas));
    }

    /// Set the compacted list of dispatched frames read by the extras and heads.
    pub fn write_dispatched(&self, ctx: &GpuContext, frames: &[u32]) {
        if !frames.is_empty() {
            ctx.queue.write_buffer(&self.frames_dispatched, 0, bytemuck::cast_slice(frames));
        }
    }

    /// Encode the passes of `stages` (one compute pass per stage, with timestamps when the
    /// adapter has them and `profile` is set).
    pub fn encode(&self, enc: &mut wgpu::CommandEncoder, stages: &[(Stage, Launch)], profile: bool) {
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
            for (i, d) in self.dispatches.iter().enumerate().filter(|(_, d)| d.stage == stage) {
                pass.set_pipeline(&d.compiled.pipeline);
                pass.set_bind_group(0, &d.bind_group, &[]);
                match launch {
                    Launch::Direct(slots) => pass.dispatch_workgroups(d.workgroups.0, d.workgroups.1, slots),
                    Launch::Indirect => {
                        let slot = self.gpu_gate.launch_of[i].expect("only extras/heads launch indirectly");
                        pass.dispatch_workgroups_indirect(&self.gpu_gate.args, 12 * slot as u64);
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

    /// The GPU-driven gate for `n` frames: compact the dispatched frames, write the indirect
    /// arguments of every extras/heads launch, and copy the compacted list for the host.
    pub fn encode_gate_compaction(&self, ctx: &GpuContext, enc: &mut wgpu::CommandEncoder, n: u32, threshold: f32) {
        let g = &self.gpu_gate;
        ctx.queue.write_buffer(&g.params, 0, bytemuck::cast_slice(&[threshold.to_bits(), n]));
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("gate compaction"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&g.compiled.pipeline);
            pass.set_bind_group(0, &g.bind_group, &[]);
            pass.dispatch_workgroups(1, 1, 1);
        }
        enc.copy_buffer_to_buffer(&g.info, 0, &g.info_read, 0, 4 * (1 + n as u64));
    }

    /// The compacted list the GPU gate wrote in the last batch.
    pub fn read_compaction(&self, ctx: &GpuContext, n: u32, out: &mut Vec<u32>) -> Result<()> {
        let g = &self.gpu_gate;
        crate::readback::map_read_with(ctx, &g.info_read, 0, 4 * (1 + n as u64), "reading the gate's frame list", |b| {
            let v: &[u32] = bytemuck::cast_slice(b);
            let k = (v[0] as usize).min(n as usize);
            out.clear();
            out.extend_from_slice(&v[1..1 + k]);
        })
    }

    pub fn copy_gate(&self, enc: &mut wgpu::CommandEncoder, n: u32) {
        let bytes = GATE_STRIDE as u64 * 4 * n as u64;
        enc.copy_buffer_to_buffer(&self.buffers[self.tensor_buffer[self.io.gate_logits]], 0, &self.gate_read, 0, bytes);
    }

    pub fn copy_heads(&self, enc: &mut wgpu::CommandEncoder, k: u32) {
        let (lf, cf) = self.head_floats();
        let bytes = (lf + cf) as u64 * 4 * k as u64;
        enc.copy_buffer_to_buffer(&self.buffers[self.tensor_buffer[self.io.heads]], 0, &self.heads_read, 0, bytes);
    }

    pub fn read_gate(&self, ctx: &GpuContext, dst: &mut [f32]) -> Result<()> {
        crate::readback::map_read_into(ctx, &self.gate_read, 0, dst, "reading gate logits")
    }

    /// Floats per frame of the box regression and of the class logits.
    pub fn head_floats(&self) -> (usize, usize) {
        (self.io.loc_floats, self.io.conf_floats)
    }

    /// The head outputs of the first `loc.len() / loc_floats` frame slots, split into box
    /// regression and class logits (no allocation).
    pub fn read_heads(&self, ctx: &GpuContext, loc: &mut [f32], conf: &mut [f32]) -> Result<()> {
        let (lf, cf) = self.head_floats();
        let k = loc.len() / lf;
        debug_assert!(loc.len() == k * lf && conf.len() == k * cf, "read_heads: whole frame slots");
        if k == 0 {
            return Ok(());
        }
        let bytes = ((lf + cf) * k * 4) as u64;
        crate::readback::map_read_with(ctx, &self.heads_read, 0, bytes, "reading head outputs", |b| {
            let v: &[f32] = bytemuck::cast_slice(b);
            for ((slot, l), c) in v.chunks_exact(lf + cf).zip(loc.chunks_exact_mut(lf)).zip(conf.chunks_exact_mut(cf)) {
                l.copy_from_slice(&slot[..lf]);
                c.copy_from_slice(&slot[lf..]);
            }
        })
    }

    /// GPU milliseconds of the stages the last `encode` calls timed.
    pub fn read_timestamps(&self, ctx: &GpuContext, stages: &[Stage]) -> Result<BTreeMap<Stage, f64>> {
        let mut out = BTreeMap::new();
        let Some(t) = &self.timestamps else {
            return Ok(out);
        };
        let n = 2 * Stage::ALL.len();
        let mut ticks = vec![0u64; n];
        crate::readback::map_read_with(ctx, &t.read, 0, n as u64 * 8, "reading timestamps", |b| {
            ticks.copy_from_slice(bytemuck::cast_slice(b))
        })?;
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
        let n = self.dispatches.len() as u32;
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
        for (i, d) in self.dispatches.iter().enumerate() {
            let ts = wgpu::ComputePassTimestampWrites {
                query_set: &set,
                beginning_of_pass_write_index: Some(2 * i as u32),
                end_of_pass_write_index: Some(2 * i as u32 + 1),
            };
            let mut pass =
                enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes: Some(ts) });
            pass.set_pipeline(&d.compiled.pipeline);
            pass.set_bind_group(0, &d.bind_group, &[]);
            pass.dispatch_workgroups(d.workgroups.0, d.workgroups.1, slots(d.stage).max(1));
        }
        enc.resolve_query_set(&set, 0..2 * n, &resolve, 0);
        enc.copy_buffer_to_buffer(&resolve, 0, &read, 0, bytes);
        ctx.queue.submit([enc.finish()]);
        let mut ticks = vec![0u64; 2 * n as usize];
        crate::readback::map_read_with(ctx, &read, 0, bytes, "reading op timestamps", |b| {
            ticks.copy_from_slice(bytemuck::cast_slice(b))
        })?;
        Ok(self
            .dispatches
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
        let src = &self.buffers[self.tensor_buffer[tensor]];
        // Copies must be multiples of 4 bytes; f16 tensors hold whole vec4s, so this only pads.
        let bytes = (floats * dtype.bytes()).div_ceil(4) as u64 * 4;
        let tmp = buffer(&ctx.device, "debug.read", bytes, wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(src, 0, &tmp, 0, bytes);
        ctx.queue.submit([enc.finish()]);
        crate::readback::map_read_with(ctx, &tmp, 0, bytes, "reading a tensor", |b| match dtype {
            Dtype::F32 => bytemuck::cast_slice::<u8, f32>(b)[..floats].to_vec(),
            Dtype::F16 => {
                b.chunks_exact(2).take(floats).map(|h| half::f16::from_le_bytes([h[0], h[1]]).to_f32()).collect()
            }
        })
    }
}
