//! The adapter's measured FMA throughput (`fma_peak.wgsl`): the roof the benchmark reports
//! achieved GFLOP/s against. A tool of the bench, not a kernel of the library (also used by
//! `examples/load_probe.rs`).

use std::time::Instant;

use gated_ssd::{GpuContext, Result};
use wgpu::util::DeviceExt;

const SOURCE: &str = include_str!("fma_peak.wgsl");

/// Best GFLOP/s of a pure-FMA kernel over `runs` timed dispatches (after a warm-up), sized to
/// take tens of milliseconds, timed on the host around submit and wait (so launch overhead
/// counts against it). The best run, not the median: this is the roof the achieved
/// figures are compared with, and on a shared CPU adapter slow runs are interference.
pub fn measure_fma_peak(ctx: &GpuContext, runs: usize) -> Result<f64> {
    let device = ctx.device();
    let iters = 2048u32;
    let seed: [f32; 8] = [0.5, 0.25, 0.125, 0.0625, 0.999, 0.998, 0.997, 0.996];
    let workgroups = (256u32, 4u32); // 262144 threads
    let threads = workgroups.0 as u64 * workgroups.1 as u64 * 256;
    let flops = threads as f64 * iters as f64 * 16.0 * 4.0 * 2.0;
    let out = ctx.scoped("FMA peak probe", || {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("fma_peak"),
            source: wgpu::ShaderSource::Wgsl(SOURCE.into()),
        });
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("fma_peak"),
            layout: None,
            module: &module,
            entry_point: Some("main"),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants: &[("ITERS", iters as f64)],
                zero_initialize_workgroup_memory: false,
            },
            cache: None,
        });
        let seed_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: None,
            contents: bytemuck::cast_slice(&seed),
            usage: wgpu::BufferUsages::STORAGE,
        });
        let y = device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: threads * 16,
            usage: wgpu::BufferUsages::STORAGE,
            mapped_at_creation: false,
        });
        let bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &pipeline.get_bind_group_layout(0),
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: seed_buf.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: y.as_entire_binding() },
            ],
        });
        (pipeline, bg, y)
    })?;
    let (pipeline, bg, _y) = out;
    let mut times = Vec::new();
    for r in 0..runs + 1 {
        let mut enc = device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&pipeline);
            pass.set_bind_group(0, &bg, &[]);
            pass.dispatch_workgroups(workgroups.0, workgroups.1, 1);
        }
        let t = Instant::now();
        ctx.queue().submit([enc.finish()]);
        ctx.wait("FMA peak probe")?;
        if r > 0 {
            times.push(t.elapsed().as_secs_f64());
        }
    }
    let best = times.iter().copied().fold(f64::INFINITY, f64::min);
    Ok(flops / best / 1e9)
}
