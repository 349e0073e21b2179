//! Compute pipelines, created once at load: one shader module and bind-group layout per shader
//! and storage types (an emitted shader's text is written when its module is first needed),
//! one pipeline per distinct set of `override` constants (layers of the same shape share one).

use std::collections::HashMap;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::gpu::GpuContext;
use crate::kernels::{Kernel, Shader, ShaderKey, Storage};

pub(crate) struct Compiled {
    pub pipeline: wgpu::ComputePipeline,
    pub layout: wgpu::BindGroupLayout,
}

/// A shader module with its bind-group and pipeline layouts.
type Module = (wgpu::ShaderModule, wgpu::BindGroupLayout, wgpu::PipelineLayout);
/// Shader, storage types and the bit patterns of its override constants.
pub(crate) type PipelineKey = (ShaderKey, Storage, Vec<(&'static str, u64)>);

#[derive(Default)]
pub(crate) struct PipelineCache {
    modules: HashMap<(ShaderKey, Storage), Module>,
    pipelines: HashMap<PipelineKey, Arc<Compiled>>,
}

impl PipelineCache {
    /// The pipeline of `kernel` with activations stored as `storage` (compiled now unless
    /// [`PipelineCache::prepare`] already did).
    pub fn get(&mut self, device: &wgpu::Device, kernel: &Kernel, storage: Storage) -> Result<Arc<Compiled>> {
        let key = key_of(kernel, storage);
        if let Some(p) = self.pipelines.get(&key) {
            return Ok(p.clone());
        }
        let shader = kernel.shader();
        let (module, bgl, layout) = self.module(device, &shader, storage)?;
        let compiled = Arc::new(compile(device, &shader.name(), module, bgl, layout, &kernel.constants(), None));
        self.pipelines.insert(key, compiled.clone());
        Ok(compiled)
    }

    /// Compile the pipelines of all `kernels` that are not cached yet, on up to
    /// `available_parallelism` threads: the driver's shader compiler dominates load time
    /// (lavapipe compiles each unrolled kernel through LLVM) and Vulkan allows pipeline
    /// creation from several threads. Each thread reports its validation and out-of-memory
    /// errors through its own error scopes (they are thread-local), labelled with the shader.
    pub fn prepare(&mut self, ctx: &GpuContext, kernels: &[(&Kernel, Storage)]) -> Result<()> {
        let device = &ctx.device;
        let mut todo: Vec<(PipelineKey, &Kernel, Storage)> = Vec::new();
        for &(kernel, storage) in kernels {
            let key = key_of(kernel, storage);
            if !self.pipelines.contains_key(&key) && !todo.iter().any(|(k, _, _)| *k == key) {
                self.module(device, &kernel.shader(), storage)?;
                todo.push((key, kernel, storage));
            }
        }
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).min(todo.len()).max(1);
        let next = std::sync::atomic::AtomicUsize::new(0);
        let modules = &self.modules;
        let work = || -> Result<Vec<(usize, Compiled)>> {
            let mut done = Vec::new();
            loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some((_, kernel, storage)) = todo.get(i) else { return Ok(done) };
                let shader = kernel.shader();
                let (module, bgl, layout) = &modules[&(shader.key(), *storage)];
                let name = shader.name();
                let context = format!("compiling the {name} pipeline");
                let compiled = ctx.scoped(&context, || {
                    let cache = ctx.wgpu_pipeline_cache();
                    compile(device, &name, module, bgl, layout, &kernel.constants(), cache)
                })?;
                done.push((i, compiled));
            }
        };
        let results = on_threads(threads, work);
        let mut keys: Vec<Option<PipelineKey>> = todo.into_iter().map(|(k, _, _)| Some(k)).collect();
        for r in results {
            for (i, compiled) in r? {
                if let Some(key) = keys[i].take() {
                    self.pipelines.insert(key, Arc::new(compiled));
                }
            }
        }
        ctx.save_pipeline_cache();
        Ok(())
    }

    /// The module of `shader` for `storage`, created (and an emitted shader written) on the
    /// first request.
    fn module(&mut self, device: &wgpu::Device, shader: &Shader, storage: Storage) -> Result<&Module> {
        Ok(match self.modules.entry((shader.key(), storage)) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => {
                let source =
                    shader.source_for(storage).map_err(|reason| Error::InvalidOption { option: "storage", reason })?;
                e.insert(module_for(device, shader, source))
            }
        })
    }

    pub fn len(&self) -> usize {
        self.pipelines.len()
    }
}

/// `work` on `threads` threads (each takes jobs until none is left), or on this one.
#[cfg(not(target_arch = "wasm32"))]
fn on_threads<T: Send>(threads: usize, work: impl Fn() -> Result<T> + Sync) -> Vec<Result<T>> {
    if threads == 1 {
        return vec![work()];
    }
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads).map(|_| s.spawn(&work)).collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    Err(Error::Gpu {
                        context: "compiling pipelines".into(),
                        message: "a compiler thread panicked".into(),
                    })
                })
            })
            .collect()
    })
}

/// A browser page has one thread (and wgpu's WebGPU objects cannot leave it).
#[cfg(target_arch = "wasm32")]
fn on_threads<T>(_threads: usize, work: impl Fn() -> Result<T>) -> Vec<Result<T>> {
    vec![work()]
}

pub(crate) fn key_of(kernel: &Kernel, storage: Storage) -> PipelineKey {
    (kernel.shader().key(), storage, kernel.constants().iter().map(|(k, v)| (*k, v.to_bits())).collect())
}

fn compile(
    device: &wgpu::Device,
    name: &str,
    module: &wgpu::ShaderModule,
    bgl: &wgpu::BindGroupLayout,
    layout: &wgpu::PipelineLayout,
    constants: &[(&str, f64)],
    cache: Option<&wgpu::PipelineCache>,
) -> Compiled {
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(name),
        layout: Some(layout),
        module,
        entry_point: Some("main"),
        compilation_options: wgpu::PipelineCompilationOptions {
            constants,
            // Every workgroup array is fully written before it is read.
            zero_initialize_workgroup_memory: false,
        },
        cache,
    });
    Compiled { pipeline, layout: bgl.clone() }
}

/// A bind group of whole buffers, binding i = `buffers[i]` (the layout of every shader here).
pub(crate) fn bind_whole_buffers(
    device: &wgpu::Device,
    label: Option<&str>,
    compiled: &Compiled,
    buffers: &[&wgpu::Buffer],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> = buffers
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() })
        .collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor { label, layout: &compiled.layout, entries: &entries })
}

fn module_for(device: &wgpu::Device, shader: &Shader, source: std::borrow::Cow<'static, str>) -> Module {
    let name = shader.name();
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(&name),
        source: wgpu::ShaderSource::Wgsl(source),
    });
    let entries: Vec<wgpu::BindGroupLayoutEntry> = shader
        .writable()
        .iter()
        .enumerate()
        .map(|(i, &w)| wgpu::BindGroupLayoutEntry {
            binding: i as u32,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only: !w },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        })
        .collect();
    let bgl =
        device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some(&name), entries: &entries });
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(&name),
        bind_group_layouts: &[Some(&bgl)],
        immediate_size: 0,
    });
    (module, bgl, layout)
}
