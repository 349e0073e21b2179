//! Run one kernel on host data: the path the kernel tests take, through the same pipeline
//! cache and binding order as the engine.

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use wgpu::util::DeviceExt;

use super::{Kernel, Storage};
use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::pipelines::{bind_whole_buffers, Compiled, PipelineCache, PipelineKey};

/// The pipelines the harness compiled, by context and pipeline key: a launch with the same
/// shader, storage and override constants as an earlier one on the same context reuses its
/// pipeline (a test binary checks many kernels whose constants coincide, and on a CPU adapter
/// each compile is the main cost). The lock is held only for the lookup and the insert, so
/// tests on several threads still compile in parallel.
static COMPILED: Mutex<Option<HashMap<Key, Arc<Compiled>>>> = Mutex::new(None);
/// Pipelines compiled by the harness in this process (see [`pipelines_compiled`]).
static COMPILES: AtomicUsize = AtomicUsize::new(0);

/// How many pipelines the harness has compiled in this process (launches that found theirs
/// already compiled are not counted).
pub fn pipelines_compiled() -> usize {
    COMPILES.load(Ordering::Relaxed)
}

/// [`GpuContext::id`] (not the device: device handles of two contexts can be equal) and the
/// pipeline key.
type Key = (u64, PipelineKey);

/// The pipeline of `key`, and whether it was compiled now (then it is remembered by
/// [`remember`] once its error scope came back clean, so a pipeline that failed validation
/// is compiled again, and fails again, on every launch).
fn pipeline(device: &wgpu::Device, key: &Key, kernel: &Kernel, storage: Storage) -> Result<(Arc<Compiled>, bool)> {
    let cached = COMPILED.lock().unwrap_or_else(|e| e.into_inner()).get_or_insert_with(HashMap::new).get(key).cloned();
    if let Some(p) = cached {
        return Ok((p, false));
    }
    COMPILES.fetch_add(1, Ordering::Relaxed);
    Ok((PipelineCache::default().get(device, kernel, storage)?, true))
}

fn remember(key: Key, compiled: Arc<Compiled>) {
    COMPILED.lock().unwrap_or_else(|e| e.into_inner()).get_or_insert_with(HashMap::new).insert(key, compiled);
}

/// Run `kernel` once over `slots` frame slots. `inputs` are the bytes of each read-only binding
/// in binding order; the output binding (the last) is `out_bytes` long, zero-initialised, and
/// returned.
pub fn run_kernel(
    ctx: &GpuContext,
    kernel: &Kernel,
    inputs: &[&[u8]],
    out_bytes: usize,
    slots: u32,
) -> Result<Vec<u8>> {
    run_kernel_typed(ctx, kernel, Storage::F32, inputs, out_bytes, slots)
}

/// [`run_kernel`] with activations stored as `storage` (the input and output bytes are then
/// f16 where `storage` says so).
pub fn run_kernel_typed(
    ctx: &GpuContext,
    kernel: &Kernel,
    storage: Storage,
    inputs: &[&[u8]],
    out_bytes: usize,
    slots: u32,
) -> Result<Vec<u8>> {
    let zeros = vec![0u8; out_bytes];
    let mut all: Vec<&[u8]> = inputs.to_vec();
    all.push(&zeros);
    let mut outs = run_io(ctx, kernel, storage, &all, slots)?;
    Ok(outs.pop().unwrap_or_default())
}

/// Run `kernel` once over `slots` frame slots with the given contents for every binding (in
/// binding order); returns the contents of the writable bindings afterwards.
pub fn run_kernel_io(ctx: &GpuContext, kernel: &Kernel, data: &[&[u8]], slots: u32) -> Result<Vec<Vec<u8>>> {
    run_io(ctx, kernel, Storage::F32, data, slots)
}

fn run_io(ctx: &GpuContext, kernel: &Kernel, storage: Storage, data: &[&[u8]], slots: u32) -> Result<Vec<Vec<u8>>> {
    let shader = kernel.shader();
    if data.len() != shader.writable().len() {
        return Err(Error::InvalidOption {
            option: "inputs",
            reason: format!("{} has {} bindings, got {}", shader.name(), shader.writable().len(), data.len()),
        });
    }
    let device = &ctx.device;
    let padded = |n: usize| (n.max(16).div_ceil(4) * 4) as u64;
    let key = (ctx.id(), crate::pipelines::key_of(kernel, storage));
    let (reads, compiled, index) = ctx.scoped("run_kernel", || {
        let (compiled, new) = pipeline(device, &key, kernel, storage)?;
        // Zero-length bindings are not allowed; pad every buffer to at least 16 bytes.
        let bufs: Vec<wgpu::Buffer> = data
            .iter()
            .map(|bytes| {
                let mut v = bytes.to_vec();
                v.resize(padded(v.len()) as usize, 0);
                let usage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC;
                device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: None, contents: &v, usage })
            })
            .collect();
        let bg = bind_whole_buffers(device, None, &compiled, &bufs.iter().collect::<Vec<_>>());
        let mut enc = device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&compiled.pipeline);
            pass.set_bind_group(0, &bg, &[]);
            let (x, y) = kernel.workgroups();
            pass.dispatch_workgroups(x, y, slots);
        }
        let mut reads = Vec::new();
        for (i, b) in bufs.iter().enumerate().filter(|(i, _)| shader.writable()[*i]) {
            let size = padded(data[i].len());
            let read = device.create_buffer(&wgpu::BufferDescriptor {
                label: None,
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            enc.copy_buffer_to_buffer(b, 0, &read, 0, size);
            reads.push((read, size, data[i].len()));
        }
        let index = ctx.queue.submit([enc.finish()]);
        Ok::<_, Error>((reads, new.then_some(compiled), index))
    })??;
    if let Some(compiled) = compiled {
        remember(key, compiled);
    }
    reads
        .iter()
        .map(|(read, size, len)| {
            let read_back =
                crate::readback::map_read_with(ctx, read, (0, *size), &index, "run_kernel", |b| b[..*len].to_vec());
            pollster::block_on(read_back)
        })
        .collect()
}
