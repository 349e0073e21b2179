//! The WGSL compute kernels: one file per kernel here, its shader either hand-written in
//! `shaders/` (the tiled GPU kernels and the small ones) or written by the emitter in
//! [`wgsl`] (the unrolled register-blocked kernels) when its pipeline is first needed. Each
//! kernel is a parameter struct (shapes, activation, options) that becomes the shader's
//! `override` constants, a workgroup count, and a fixed list of bindings. Shapes are never
//! baked into source: one shader serves every layer of its key, specialised at pipeline
//! creation.

mod conv2d;
mod depthwise;
mod dw_project;
mod expand_dw;
mod gate_compact;
mod linear;
mod pointwise;
mod pool;
mod preprocess;
#[cfg(feature = "testing")]
mod runner;
mod select;
pub mod wgsl;

pub use conv2d::Conv2d;
pub use depthwise::Depthwise;
pub use dw_project::DepthwiseProject;
pub use expand_dw::{ExpandDepthwise, ExpandDwFile};
pub use gate_compact::GateCompact;
pub use linear::Linear;
pub use pointwise::Pointwise;
pub use pool::PoolMean;
pub use preprocess::Preprocess;
#[cfg(feature = "testing")]
pub use runner::{pipelines_compiled, run_kernel, run_kernel_io, run_kernel_typed};
pub use select::{
    family, gemm_tile, pool_parts, subgroup_columns, KernelChoice, KernelProfile, Packing, Rule, Selector, Tuning,
    Variant, BLOCK_COLUMNS, BLOCK_ROWS, DW_RX, DW_RY,
};
pub use wgsl::Emitted;

use std::borrow::Cow;

/// Activation fused into the producing kernel (the shader's `ACT` constant).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Act {
    None = 0,
    Relu = 1,
    Relu6 = 2,
    Silu = 3,
    Sigmoid = 4,
}

impl Act {
    /// The activation in f64, for references.
    pub fn apply(self, v: f64) -> f64 {
        match self {
            Act::None => v,
            Act::Relu => v.max(0.0),
            Act::Relu6 => v.clamp(0.0, 6.0),
            Act::Silu => v / (1.0 + (-v).exp()),
            Act::Sigmoid => 1.0 / (1.0 + (-v).exp()),
        }
    }
}

/// How a tensor is stored in GPU memory. Arithmetic is f32 either way; `F16` halves the
/// bytes moved and needs the adapter's `shader-f16`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Dtype {
    #[default]
    F32,
    F16,
}

impl Dtype {
    pub fn bytes(self) -> usize {
        match self {
            Dtype::F32 => 4,
            Dtype::F16 => 2,
        }
    }

    fn wgsl(self) -> &'static str {
        match self {
            Dtype::F32 => "f32",
            Dtype::F16 => "f16",
        }
    }
}

/// Storage types of one launch: `x` for the activations it reads (x and the residual), `y`
/// for what it writes. These become the shader's `XS` / `YS` aliases (see
/// [`Shader::source_for`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Storage {
    pub x: Dtype,
    pub y: Dtype,
}

impl Storage {
    pub const F32: Storage = Storage { x: Dtype::F32, y: Dtype::F32 };
    pub const F16: Storage = Storage { x: Dtype::F16, y: Dtype::F16 };
}

/// A hand-written shader of `shaders/` and the access of its bindings, in binding order
/// (group 0): `true` for the (single, last) read-write output binding.
#[derive(Debug)]
pub struct ShaderFile {
    pub name: &'static str,
    pub text: &'static str,
    pub writable: &'static [bool],
}

/// A kernel's shader: a hand-written file, or a kernel of the emitter ([`wgsl::Emitted`]),
/// written when its pipeline is first needed.
#[derive(Debug, Clone, Copy)]
pub enum Shader {
    File(&'static ShaderFile),
    Emitted(Emitted),
}

/// What identifies a shader's module (with the storage types): its file's name or its emitter
/// key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ShaderKey {
    File(&'static str),
    Emitted(Emitted),
}

impl Shader {
    pub fn key(&self) -> ShaderKey {
        match *self {
            Shader::File(f) => ShaderKey::File(f.name),
            Shader::Emitted(e) => ShaderKey::Emitted(e),
        }
    }

    pub fn name(&self) -> Cow<'static, str> {
        match self {
            Shader::File(f) => f.name.into(),
            Shader::Emitted(e) => e.name().into(),
        }
    }

    /// The access of the bindings, in binding order (`true`: the read-write output).
    pub fn writable(&self) -> &'static [bool] {
        match self {
            Shader::File(f) => f.writable,
            Shader::Emitted(e) => e.writable(),
        }
    }

    /// The WGSL text with f32 storage (an emitted kernel is written now).
    pub fn source(&self) -> Cow<'static, str> {
        match self {
            Shader::File(f) => f.text.into(),
            Shader::Emitted(e) => e.source().into(),
        }
    }

    /// The source for `storage`. Kernels that move activations declare `alias XS = f32;` and
    /// `alias YS = f32;` and convert at every load and store; f16 storage rewrites those two
    /// lines and enables f16 (types cannot be `override` constants, so this is the one textual
    /// specialisation besides the emitter's keys). Shapes stay `override` constants.
    pub fn source_for(&self, storage: Storage) -> Result<Cow<'static, str>, String> {
        let text = self.source();
        if storage == Storage::F32 {
            return Ok(text);
        }
        let mut text = text.into_owned();
        for (alias, dtype) in [("XS", storage.x), ("YS", storage.y)] {
            let line = format!("alias {alias} = f32;");
            if dtype == Dtype::F16 {
                if !text.contains(&line) {
                    return Err(format!("shader {} has no {alias} storage alias for f16", self.name()));
                }
                text = text.replacen(&line, &format!("alias {alias} = {};", dtype.wgsl()), 1);
            }
        }
        Ok(format!("enable f16;\n{text}").into())
    }

    /// The storage types the shader can run with: every combination of f32 and f16 where it
    /// declares both storage aliases, f32 only elsewhere.
    pub fn storages(&self) -> Vec<Storage> {
        let src = self.source();
        if !(src.contains("alias XS = f32;") && src.contains("alias YS = f32;")) {
            return vec![Storage::F32];
        }
        let both = [Dtype::F32, Dtype::F16];
        both.iter().flat_map(|&x| both.iter().map(move |&y| Storage { x, y })).collect()
    }
}

impl From<&'static ShaderFile> for Shader {
    fn from(f: &'static ShaderFile) -> Self {
        Shader::File(f)
    }
}

/// A hand-written shader of `shaders/`, with the shared parts it names appended (WGSL has no
/// include; module-scope declarations may come in any order).
macro_rules! shader_file {
    ($name:literal, $writable:expr $(, $part:literal)*) => {
        ShaderFile {
            name: $name,
            text: concat!(
                include_str!(concat!("../../shaders/", $name, ".wgsl"))
                $(, include_str!(concat!("../../shaders/", $part, ".wgsl")))*
            ),
            writable: $writable,
        }
    };
}

pub static PREPROCESS: ShaderFile = shader_file!("preprocess", &[false, false, true]);
pub static POINTWISE: ShaderFile =
    shader_file!("pointwise", &[false, false, false, false, false, false, true], "gemm_tile");
pub static DEPTHWISE: ShaderFile = shader_file!("depthwise", &[false, false, false, false, true]);
pub static CONV2D: ShaderFile = shader_file!("conv2d", &[false, false, false, false, true], "gemm_tile");
pub static POOL_MEAN: ShaderFile = shader_file!("pool_mean", &[false, false, true]);
/// The same pool reduced with subgroup operations ([`PoolMean::subgroups`]).
pub static POOL_MEAN_SG: ShaderFile = shader_file!("pool_mean_sg", &[false, false, true]);
pub static LINEAR: ShaderFile = shader_file!("linear", &[false, false, false, true]);
pub static GATE_COMPACT: ShaderFile =
    shader_file!("gate_compact", &[false, false, false, false, true, true, true, true]);

/// Every hand-written shader of the library (the bench's FMA probe, `src/cli/fma_peak.wgsl`,
/// is validated by `tests/shaders.rs` on its own).
pub static HAND_WRITTEN: &[&ShaderFile] =
    &[&PREPROCESS, &POINTWISE, &DEPTHWISE, &CONV2D, &POOL_MEAN, &POOL_MEAN_SG, &LINEAR, &GATE_COMPACT];

/// The depthwise_sg kernel unrolled for kernel size `ks` and `stride` (its packed-f16
/// depthwise_sgh twin when `packed`), where the plan has one ([`Depthwise::SG_SHAPES`]).
pub fn depthwise_sg_shader(ks: u32, stride: u32, packed: bool) -> Option<Shader> {
    Depthwise::SG_SHAPES.contains(&(ks, stride)).then_some(Shader::Emitted(Emitted::DepthwiseSg { ks, stride, packed }))
}

/// Every shader a plan can launch: the hand-written ones and each emitter key the kernels'
/// selection produces, found by asking that selection for every variant, packing, store width,
/// kernel size and stride it distinguishes (naga validates them all in `cargo test`).
pub fn all_shaders() -> Vec<Shader> {
    let mut all: Vec<Shader> = HAND_WRITTEN.iter().map(|&f| Shader::File(f)).collect();
    let variants =
        [Variant::Tiled, Variant::RegisterBlocked { rm: 8, cn: 2 }, Variant::SubgroupBlocked { rm: 8, cn: 8 }];
    for variant in variants {
        for flag in [false, true] {
            all.push(Pointwise::shader_of(variant, flag));
            all.push(Conv2d::shader_of(variant, flag));
            for ks in 1..=wgsl::MAX_KS + 2 {
                for stride in 1..=3 {
                    let (h, w, c, act, packed) = (9, 9, 8, Act::Relu, flag);
                    let dw = Depthwise { h, w, c, ho: h, wo: w, ks, stride, pad_t: 0, pad_l: 0, act, variant, packed };
                    all.push(dw.shader());
                }
            }
        }
    }
    all.extend(ExpandDwFile::ALL.map(ExpandDwFile::shader));
    all.push(DepthwiseProject::SHADER);
    let mut seen = std::collections::HashSet::new();
    all.retain(|s| seen.insert(s.key()));
    all
}

/// One kernel launch description: which shader, its constants, its workgroup grid per slot.
#[derive(Debug, Clone, PartialEq)]
pub enum Kernel {
    Preprocess(Preprocess),
    Pointwise(Pointwise),
    Depthwise(Depthwise),
    /// An MBConv block's expand and depthwise convs in one launch.
    ExpandDepthwise(ExpandDepthwise),
    /// An MBConv block's depthwise and projection convs in one launch (no SE).
    DepthwiseProject(DepthwiseProject),
    Conv2d(Conv2d),
    PoolMean(PoolMean),
    Linear(Linear),
    GateCompact(GateCompact),
}

impl Kernel {
    pub fn shader(&self) -> Shader {
        match self {
            Kernel::Preprocess(_) => (&PREPROCESS).into(),
            Kernel::Pointwise(k) => Pointwise::shader_of(k.variant, k.packed),
            Kernel::Depthwise(k) => k.shader(),
            Kernel::ExpandDepthwise(k) => k.file.shader(),
            Kernel::DepthwiseProject(_) => DepthwiseProject::SHADER,
            Kernel::Conv2d(k) => Conv2d::shader_of(k.variant, k.vec4_store()),
            Kernel::PoolMean(k) if k.subgroups => (&POOL_MEAN_SG).into(),
            Kernel::PoolMean(_) => (&POOL_MEAN).into(),
            Kernel::Linear(_) => (&LINEAR).into(),
            Kernel::GateCompact(_) => (&GATE_COMPACT).into(),
        }
    }

    /// Values of the shader's `override` constants.
    pub fn constants(&self) -> Vec<(&'static str, f64)> {
        match self {
            Kernel::Preprocess(k) => k.constants(),
            Kernel::Pointwise(k) => k.constants(),
            Kernel::Depthwise(k) => k.constants(),
            Kernel::ExpandDepthwise(k) => k.constants(),
            Kernel::DepthwiseProject(k) => k.constants(),
            Kernel::Conv2d(k) => k.constants(),
            Kernel::PoolMean(k) => k.constants(),
            Kernel::Linear(k) => k.constants(),
            Kernel::GateCompact(k) => vec![("LAUNCHES", k.launches as f64)],
        }
    }

    /// Workgroups along x and y; z is the number of frame slots of the dispatch.
    pub fn workgroups(&self) -> (u32, u32) {
        match self {
            Kernel::Preprocess(k) => k.workgroups(),
            Kernel::Pointwise(k) => k.workgroups(),
            Kernel::Depthwise(k) => k.workgroups(),
            Kernel::ExpandDepthwise(k) => k.workgroups(),
            Kernel::DepthwiseProject(k) => k.workgroups(),
            Kernel::Conv2d(k) => k.workgroups(),
            Kernel::PoolMean(k) => k.workgroups(),
            Kernel::Linear(k) => k.workgroups(),
            Kernel::GateCompact(_) => (1, 1),
        }
    }

    /// Multiply-adds per frame slot (for GFLOP/s reports).
    pub fn macs(&self) -> u64 {
        match self {
            Kernel::Preprocess(_) | Kernel::PoolMean(_) | Kernel::GateCompact(_) => 0,
            Kernel::Pointwise(k) => k.m as u64 * k.k as u64 * k.n as u64,
            Kernel::Depthwise(k) => (k.ho * k.wo * k.c * k.ks * k.ks) as u64,
            Kernel::ExpandDepthwise(k) => k.macs(),
            Kernel::DepthwiseProject(k) => k.macs(),
            Kernel::Conv2d(k) => (k.ho * k.wo) as u64 * k.co as u64 * (k.kh * k.kw * k.ci) as u64,
            Kernel::Linear(k) => k.i as u64 * k.o as u64,
        }
    }
}

pub(crate) fn ceil_div(a: u32, b: u32) -> u32 {
    a.div_ceil(b)
}

/// Channels rounded up to a whole vec4.
pub fn pad4(c: u32) -> u32 {
    c.div_ceil(4) * 4
}
