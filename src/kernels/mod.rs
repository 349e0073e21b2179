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
mod fma_peak;
mod gate_compact;
mod linear;
mod pointwise;
mod pool;
mod preprocess;
mod runner;
pub mod wgsl;

pub use conv2d::Conv2d;
pub use depthwise::Depthwise;
pub use dw_project::DepthwiseProject;
pub use expand_dw::{ExpandDepthwise, ExpandDwFile};
pub use fma_peak::measure_fma_peak;
pub use gate_compact::GateCompact;
pub use linear::Linear;
pub use pointwise::Pointwise;
pub use pool::PoolMean;
pub use preprocess::Preprocess;
pub use runner::{run_kernel, run_kernel_io, run_kernel_typed};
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

/// A hand-written shader of `shaders/`.
macro_rules! shader_file {
    ($name:literal, $writable:expr) => {
        ShaderFile { name: $name, text: include_str!(concat!("../../shaders/", $name, ".wgsl")), writable: $writable }
    };
}

pub static PREPROCESS: ShaderFile = shader_file!("preprocess", &[false, false, true]);
pub static POINTWISE: ShaderFile = shader_file!("pointwise", &[false, false, false, false, false, false, true]);
pub static DEPTHWISE: ShaderFile = shader_file!("depthwise", &[false, false, false, false, true]);
pub static CONV2D: ShaderFile = shader_file!("conv2d", &[false, false, false, false, true]);
pub static POOL_MEAN: ShaderFile = shader_file!("pool_mean", &[false, false, true]);
/// The same pool reduced with subgroup operations ([`PoolMean::subgroups`]).
pub static POOL_MEAN_SG: ShaderFile = shader_file!("pool_mean_sg", &[false, false, true]);
pub static LINEAR: ShaderFile = shader_file!("linear", &[false, false, false, true]);
pub static GATE_COMPACT: ShaderFile = shader_file!("gate_compact", &[false, false, false, true, true, true]);
/// The FMA peak probe of [`measure_fma_peak`] (not a kernel of a plan).
pub static FMA_PEAK: ShaderFile = shader_file!("fma_peak", &[false, true]);

/// Every hand-written shader of the crate.
pub static HAND_WRITTEN: &[&ShaderFile] =
    &[&PREPROCESS, &POINTWISE, &DEPTHWISE, &CONV2D, &POOL_MEAN, &POOL_MEAN_SG, &LINEAR, &GATE_COMPACT, &FMA_PEAK];

/// The depthwise_sg kernel unrolled for kernel size `ks` and `stride` (its packed-f16
/// depthwise_sgh twin when `packed`), where the plan has one ([`Depthwise::SG_SHAPES`]).
pub fn depthwise_sg_shader(ks: u32, stride: u32, packed: bool) -> Option<Shader> {
    Depthwise::SG_SHAPES.contains(&(ks, stride)).then_some(Shader::Emitted(Emitted::DepthwiseSg { ks, stride, packed }))
}

/// Every shader a plan can launch (and the FMA probe): the hand-written ones and each emitter
/// key the kernels' selection produces, found by asking that selection for every variant,
/// packing, store width, kernel size and stride it distinguishes (naga validates them all in
/// `cargo test`).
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

/// Which family of kernels a plan uses. GPUs get workgroup-tiled kernels; CPU adapters
/// (lavapipe), where every storage load is a per-lane scalar loop, get register-blocked ones
/// that reuse each loaded value many times. Both compute the same function and are tested
/// against the same references.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Variant {
    Tiled,
    /// Each thread computes `rm` pixels x `cn` vec4 output channels (depthwise: `rm` pixels
    /// along x).
    RegisterBlocked {
        rm: u32,
        cn: u32,
    },
    /// Register-blocked, weights shared across a subgroup of exactly 8 consecutive
    /// invocations by broadcast (1x1, dense and depthwise convolutions; depthwise: `rm` pixels
    /// along x x `cn` output rows).
    SubgroupBlocked {
        rm: u32,
        cn: u32,
    },
}

/// Kernel family for a whole plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum KernelProfile {
    Tiled,
    RegisterBlocked,
    /// Register-blocked, with subgroup broadcasts for 1x1, dense and depthwise convolutions
    /// (subgroups of 8).
    RegisterBlockedSubgroup,
}

impl KernelProfile {
    /// Environment override `GATED_SSD_KERNELS` (`tiled` | `blocked`).
    pub const ENV: &'static str = "GATED_SSD_KERNELS";

    /// Register-blocked on CPU adapters (with subgroup broadcasts when their subgroups are
    /// exactly 8 wide), tiled elsewhere, unless `GATED_SSD_KERNELS` says `tiled`, `blocked` or
    /// `subgroup`.
    pub fn for_adapter(report: &crate::AdapterReport) -> Self {
        let sg8 = report.subgroups && report.subgroup_sizes == (8, 8);
        match std::env::var(Self::ENV).map(|v| v.to_ascii_lowercase()).as_deref() {
            Ok("tiled") => KernelProfile::Tiled,
            Ok("blocked") | Ok("register-blocked") => KernelProfile::RegisterBlocked,
            Ok("subgroup") if sg8 => KernelProfile::RegisterBlockedSubgroup,
            _ if report.device_type == "Cpu" && sg8 => KernelProfile::RegisterBlockedSubgroup,
            _ if report.device_type == "Cpu" => KernelProfile::RegisterBlocked,
            _ => KernelProfile::Tiled,
        }
    }

    /// The kernel for a 1x1 or dense convolution of `m` pixels and `n` output channels.
    pub fn conv_variant(self, m: u32, n: u32) -> Variant {
        match (self, self.blocked(m, n)) {
            (KernelProfile::RegisterBlockedSubgroup, Variant::RegisterBlocked { rm, cn }) => {
                Variant::SubgroupBlocked { rm, cn }
            }
            (_, v) => v,
        }
    }

    /// The kernel for a 1x1 convolution of `m` pixels and `n` output channels that does not
    /// run packed. Like [`KernelProfile::conv_variant`], except that the subgroup family's 1x1
    /// kernel takes up to 16 vec4 columns per thread, split evenly ([`subgroup_columns`]).
    /// `GATED_SSD_PW_CN=8` keeps `conv_variant`'s rule (at most 8 columns) for A/B runs, and a
    /// valid `GATED_SSD_RB` forces one block for every layer as before.
    pub fn pointwise_variant(self, m: u32, n: u32) -> Variant {
        self.wide_columns(m, n, "GATED_SSD_PW_CN")
    }

    /// The kernel for a dense KxK convolution (stem, extras, heads) of `m` output pixels and
    /// `n` output channels: the same wide, even column blocks as the 1x1 kernel in the subgroup
    /// family (conv2d_sg takes up to `wgsl::MAX_CN_SG` too); `GATED_SSD_CONV_CN=8` keeps `conv_variant`.
    pub fn dense_variant(self, m: u32, n: u32) -> Variant {
        self.wide_columns(m, n, "GATED_SSD_CONV_CN")
    }

    /// `conv_variant`, with the subgroup family's columns from [`subgroup_columns`] unless the
    /// A/B knob `knob` says 8 or `GATED_SSD_RB` forces a block.
    fn wide_columns(self, m: u32, n: u32, knob: &str) -> Variant {
        match self.conv_variant(m, n) {
            Variant::SubgroupBlocked { rm, .. } if rb_override().is_none() && env_choice(knob, &[8, 16]) != Some(8) => {
                Variant::SubgroupBlocked { rm, cn: subgroup_columns(pad4(n) / 4) }
            }
            v => v,
        }
    }

    /// The register block (or tiling) for a layer of `m` pixels and `n` output channels.
    fn blocked(self, m: u32, n: u32) -> Variant {
        match self {
            KernelProfile::Tiled => Variant::Tiled,
            KernelProfile::RegisterBlocked | KernelProfile::RegisterBlockedSubgroup => {
                if let Some((rm, cn)) = rb_override() {
                    return Variant::RegisterBlocked { rm, cn };
                }
                let n4 = pad4(n) / 4;
                // Pixels per lane: 8, or 4 below 64 pixels; in the subgroup family 2 on maps of
                // at most 16 pixels (the 3x3 and 1x1 extras and heads), where a subgroup's 32
                // would be mostly past the map: on lavapipe those rows still cost their loads
                // and FMAs, while the weight loads, shared by the subgroup, stay the same. (The
                // plain family loads its own weights per thread, so fewer rows would cost it.)
                let rm = if m >= 64 {
                    8
                } else if m > 16 || self != KernelProfile::RegisterBlockedSubgroup {
                    4
                } else {
                    2
                };
                // Subgroup kernels load a weight block once per 8 lanes, so wider column blocks
                // pay: each activation load then feeds 4*cn FMAs. Measured per layer on lavapipe
                // (docs/PERFORMANCE.md, `examples/block_scan.rs`): 8 columns win from 24 channels
                // up (4 x 8 over 4 x 4 on the small extras and heads too), 4 below; the plain
                // family keeps its measured 8 x 2.
                let cn = match self {
                    KernelProfile::RegisterBlockedSubgroup if n4 >= 6 => 8,
                    KernelProfile::RegisterBlockedSubgroup if n4 >= 3 => 4,
                    _ if n4 >= 2 => 2,
                    _ => 1,
                };
                Variant::RegisterBlocked { rm, cn }
            }
        }
    }

    /// Depthwise on an output `wo` pixels wide: `rm` output pixels along x per thread; with
    /// subgroups of 8 the lanes of a subgroup share a channel and its tap weights.
    pub fn depthwise_variant(self, wo: u32) -> Variant {
        // 8 pixels per thread measured ~30 % faster than 4 on lavapipe (docs/PERFORMANCE.md);
        // tuning knobs: GATED_SSD_DW_RX=4|8, GATED_SSD_DW_SG=0 for the plain kernel.
        let knob = env_choice("GATED_SSD_DW_RX", &[4, 8]);
        let rm = knob.unwrap_or(8);
        match self {
            KernelProfile::Tiled => Variant::Tiled,
            KernelProfile::RegisterBlockedSubgroup if std::env::var("GATED_SSD_DW_SG").as_deref() != Ok("0") => {
                // `cn` = output rows per thread (GATED_SSD_DW_RY=1|2|4). Pixels along x: the
                // fewest blocks of at most 8, split evenly (at least 4), so that a 10-wide map
                // takes 2 x 5 pixels instead of 2 x 8 and a 19-wide one 3 x 7 instead of 3 x 8:
                // on lavapipe the pixels past the edge cost their loads and FMAs like real ones.
                let rm = knob.unwrap_or_else(|| even_blocks(wo, 8).max(4));
                Variant::SubgroupBlocked { rm, cn: env_choice("GATED_SSD_DW_RY", &[1, 2, 4]).unwrap_or(4) }
            }
            KernelProfile::RegisterBlocked | KernelProfile::RegisterBlockedSubgroup => {
                Variant::RegisterBlocked { rm, cn: 1 }
            }
        }
    }
}

/// Vec4 columns per thread of the subgroup 1x1 and dense kernels for `n4` vec4 output
/// columns: the fewest column blocks of at most 16 columns, split evenly. On lavapipe every
/// activation load is a loop over the lanes, and each column block reloads the activations, so
/// fewer blocks save loads; even splits keep the FMAs on columns that exist
/// (docs/PERFORMANCE.md, "16-column 1x1 blocks" and "16-column dense blocks").
pub fn subgroup_columns(n4: u32) -> u32 {
    even_blocks(n4, wgsl::MAX_CN_SG)
}

/// The size of each of the fewest blocks of at most `most` that cover `n` (at least 1), split
/// as evenly as they can be.
fn even_blocks(n: u32, most: u32) -> u32 {
    let n = n.max(1);
    ceil_div(n, ceil_div(n, most))
}

/// Tuning knob `GATED_SSD_RB=rm,cn` (rm 2|4|8, cn 1|2|4|8): one block for every 1x1 and dense
/// layer; any other value is ignored.
fn rb_override() -> Option<(u32, u32)> {
    let v = std::env::var("GATED_SSD_RB").ok()?;
    let (a, b) = v.split_once(',')?;
    let (rm, cn) = (a.trim().parse().ok()?, b.trim().parse().ok()?);
    (matches!(rm, 2 | 4 | 8) && matches!(cn, 1 | 2 | 4 | 8)).then_some((rm, cn))
}

/// A tuning knob: the value of environment variable `name` when it is one of `allowed`.
fn env_choice(name: &str, allowed: &[u32]) -> Option<u32> {
    std::env::var(name).ok()?.parse().ok().filter(|v| allowed.contains(v))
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
