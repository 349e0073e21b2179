//! Run one kernel on host data: the path the kernel tests take, through the same pipeline
//! cache and binding order as the engine.

use wgpu::util::DeviceExt;

use super::Kernel;
use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::pipelines::PipelineCache;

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
    let shader = kernel.shader();
    let n_in = shader.writable.len() - 1;
    if inputs.len() != n_in {
        return Err(Error::InvalidOption {
            option: "inputs",
            reason: format!("{} takes {n_in} inputs, got {}", shader.name, inputs.len()),
        });
    }
    let device = &ctx.device;
    ctx.scoped("run_kernel", || {
        let mut cache = PipelineCache::default();
        let compiled = cache.get(device, kernel);
        // Zero-length bindings are not allowed; pad every buffer to at least 16 bytes.
        let make = |bytes: &[u8], usage| {
            let mut v = bytes.to_vec();
            v.resize(v.len().max(16).div_ceil(4) * 4, 0);
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: None, contents: &v, usage })
        };
        let bufs: Vec<wgpu::Buffer> = inputs.iter().map(|b| make(b, wgpu::BufferUsages::STORAGE)).collect();
        let out_size = (out_bytes.max(16).div_ceil(4) * 4) as u64;
        let out = make(&vec![0u8; out_size as usize], wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC);
        let read = device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: out_size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut entries: Vec<wgpu::BindGroupEntry> = bufs
            .iter()
            .enumerate()
            .map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() })
            .collect();
        entries.push(wgpu::BindGroupEntry { binding: n_in as u32, resource: out.as_entire_binding() });
        let bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &compiled.layout,
            entries: &entries,
        });
        let mut enc = device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&compiled.pipeline);
            pass.set_bind_group(0, &bg, &[]);
            let (x, y) = kernel.workgroups();
            pass.dispatch_workgroups(x, y, slots);
        }
        enc.copy_buffer_to_buffer(&out, 0, &read, 0, out_size);
        ctx.queue.submit([enc.finish()]);
        read
    })
    .and_then(|read| {
        let len = out_bytes.max(16).div_ceil(4) as u64 * 4;
        crate::readback::map_read_with(ctx, &read, 0, len, "run_kernel", |b| b[..out_bytes].to_vec())
    })
}
