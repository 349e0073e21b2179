//! Compute pipelines, created once at load: one shader module and bind-group layout per shader,
//! one pipeline per distinct set of `override` constants (layers of the same shape share one).

use std::collections::HashMap;
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::kernels::{Kernel, Shader, Storage};

pub(crate) struct Compiled {
    pub pipeline: wgpu::ComputePipeline,
    pub layout: wgpu::BindGroupLayout,
}

/// A shader module with its bind-group and pipeline layouts.
type Module = (wgpu::ShaderModule, wgpu::BindGroupLayout, wgpu::PipelineLayout);
/// Shader, storage types and the bit patterns of its override constants.
type PipelineKey = (&'static str, Storage, Vec<(&'static str, u64)>);

#[derive(Default)]
pub(crate) struct PipelineCache {
    modules: HashMap<(&'static str, Storage), Module>,
    pipelines: HashMap<PipelineKey, Arc<Compiled>>,
}

impl PipelineCache {
    /// The pipeline of `kernel` with activations stored as `storage`.
    pub fn get(&mut self, device: &wgpu::Device, kernel: &Kernel, storage: Storage) -> Result<Arc<Compiled>> {
        let shader = kernel.shader();
        let constants = kernel.constants();
        let key = (shader.name, storage, constants.iter().map(|(k, v)| (*k, v.to_bits())).collect::<Vec<_>>());
        if let Some(p) = self.pipelines.get(&key) {
            return Ok(p.clone());
        }
        let (module, bgl, layout) = match self.modules.entry((shader.name, storage)) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => {
                let source =
                    shader.source_for(storage).map_err(|reason| Error::InvalidOption { option: "storage", reason })?;
                e.insert(module_for(device, shader, source))
            }
        };
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(shader.name),
            layout: Some(layout),
            module,
            entry_point: Some("main"),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants: &constants,
                // Every workgroup array is fully written before it is read.
                zero_initialize_workgroup_memory: false,
            },
            cache: None,
        });
        let compiled = Arc::new(Compiled { pipeline, layout: bgl.clone() });
        self.pipelines.insert(key, compiled.clone());
        Ok(compiled)
    }

    pub fn len(&self) -> usize {
        self.pipelines.len()
    }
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
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(shader.name),
        source: wgpu::ShaderSource::Wgsl(source),
    });
    let entries: Vec<wgpu::BindGroupLayoutEntry> = shader
        .writable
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
    let bgl = device
        .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some(shader.name), entries: &entries });
    let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(shader.name),
        bind_group_layouts: &[Some(&bgl)],
        immediate_size: 0,
    });
    (module, bgl, layout)
}
