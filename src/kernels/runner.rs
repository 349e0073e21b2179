//! Run one kernel on host data: the path the kernel tests take, through the same pipeline
//! cache and binding order as the engine.

use wgpu::util::DeviceExt;

use super::{Kernel, Storage};
use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::pipelines::{bind_whole_buffers, PipelineCache};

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
    let reads = ctx.scoped("run_kernel", || {
        let mut cache = PipelineCache::default();
        let compiled = cache.get(device, kernel, storage)?;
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
        ctx.queue.submit([enc.finish()]);
        Ok::<_, Error>(reads)
    })??;
    reads
        .iter()
        .map(|(read, size, len)| {
            crate::readback::map_read_with(ctx, read, 0, *size, "run_kernel", |b| b[..*len].to_vec())
        })
        .collect()
}
