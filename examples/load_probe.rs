//! What one memory access costs on this adapter, per lane, against the loop alone: the numbers
//! behind the register-blocking decisions (docs/PERFORMANCE.md). On lavapipe every access at a
//! lane-divergent address runs as a loop over the lanes, so the count of accesses, not their
//! width in bytes, sets the price.
//!
//! ```sh
//! cargo run --release --example load_probe
//! ```
//!
//! Prints, per kind (`examples/load_probe.wgsl`), the best of 7 interleaved rounds as ns per
//! access per lane with the loop-only kernel subtracted, and the same in units of one vec4 FMA
//! per lane at the adapter's measured FMA peak.

use std::time::Instant;

use wgpu::util::DeviceExt;

// The bench's FMA probe (a tool of the command line, not of the library).
#[path = "../src/cli/fma_peak.rs"]
mod fma_peak;

const KINDS: [(u32, &str); 5] = [
    (0, "vec4<f32> load"),
    (1, "f32 load"),
    (2, "vec4<u32> load = 8 packed f16, unpacked"),
    (3, "vec4<f32> store"),
    (4, "subgroupBroadcast vec4<f32>"),
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let ctx = gated_ssd::GpuContext::new()?;
    let (device, queue) = (ctx.device(), ctx.queue());
    eprintln!("adapter: {}", ctx.report());
    let peak = fma_peak::measure_fma_peak(&ctx, 5)?;
    // One vec4 FMA per lane = 8 flops.
    let fma_ns = 8.0 / peak;
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("load_probe"),
        source: wgpu::ShaderSource::Wgsl(include_str!("load_probe.wgsl").into()),
    });
    let bytes = 262_144u64 * 16;
    let init: Vec<f32> = (0..bytes / 4).map(|i| (i % 97) as f32 * 1e-3).collect();
    let x = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("x"),
        contents: bytemuck::cast_slice(&init),
        usage: wgpu::BufferUsages::STORAGE,
    });
    let y = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("y"),
        size: bytes,
        usage: wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    let (iters, groups) = (256u32, 512u32);
    let accesses = (groups as f64) * 64.0 * iters as f64 * 8.0;
    let pipelines: Vec<(wgpu::ComputePipeline, wgpu::BindGroup)> = (0..6u32)
        .map(|kind| {
            let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some("load_probe"),
                layout: None,
                module: &module,
                entry_point: Some("main"),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &[("ITERS", iters as f64), ("KIND", kind as f64)],
                    zero_initialize_workgroup_memory: false,
                },
                cache: None,
            });
            let bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: None,
                layout: &pipeline.get_bind_group_layout(0),
                entries: &[
                    wgpu::BindGroupEntry { binding: 0, resource: x.as_entire_binding() },
                    wgpu::BindGroupEntry { binding: 1, resource: x.as_entire_binding() },
                    wgpu::BindGroupEntry { binding: 2, resource: x.as_entire_binding() },
                    wgpu::BindGroupEntry { binding: 3, resource: y.as_entire_binding() },
                ],
            });
            (pipeline, bg)
        })
        .collect();
    // Kinds interleaved within each round and the best round kept per kind, so that a burst of
    // host load does not land on one kind only.
    let mut best = [f64::INFINITY; 6];
    for round in 0..8 {
        for (kind, (pipeline, bg)) in pipelines.iter().enumerate() {
            let mut enc = device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                pass.set_pipeline(pipeline);
                pass.set_bind_group(0, bg, &[]);
                pass.dispatch_workgroups(groups, 1, 1);
            }
            let t = Instant::now();
            queue.submit([enc.finish()]);
            device.poll(wgpu::PollType::wait_indefinitely())?;
            if round > 0 {
                best[kind] = best[kind].min(t.elapsed().as_secs_f64() * 1e9 / accesses);
            }
        }
    }
    let base = best[5];
    println!("FMA peak {peak:.1} GFLOP/s: one vec4 FMA per lane = {fma_ns:.3} ns; loop + address alone {base:.3} ns");
    println!("| access | ns per lane | in vec4 FMAs |\n|---|---|---|");
    for (kind, name) in KINDS {
        let ns = (best[kind as usize] - base).max(0.0);
        println!("| {name} | {ns:.3} | {:.1} |", ns / fma_ns);
    }
    Ok(())
}
