//! The WGSL compute kernels: one file per kernel here, its shader in `shaders/`. Each kernel is
//! a parameter struct (shapes, activation, options) that becomes the shader's `override`
//! constants, a workgroup count, and a fixed list of bindings. Shapes are never baked into
//! source: one shader serves every layer, specialised at pipeline creation.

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

pub use conv2d::Conv2d;
pub use depthwise::Depthwise;
pub use dw_project::{DepthwiseProject, DW_PROJECT_K3S1};
pub use expand_dw::{ExpandDepthwise, ExpandDwFile, EXPAND_DW_K3S2_I16, EXPAND_DW_K5S2_I24};
pub use gate_compact::GateCompact;
pub use linear::Linear;
pub use pointwise::Pointwise;
pub use pool::PoolMean;
pub use preprocess::Preprocess;
#[cfg(feature = "testing")]
pub use runner::{run_kernel, run_kernel_io, run_kernel_typed};
pub use select::{
    family, subgroup_columns, KernelChoice, KernelProfile, Packing, Rule, Selector, Tuning, Variant, BLOCK_COLUMNS,
    BLOCK_ROWS, DW_RX, DW_RY,
};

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

/// A shader file and the access of its bindings, in binding order (group 0).
#[derive(Debug)]
pub struct Shader {
    pub name: &'static str,
    pub source: &'static str,
    /// `true` for the (single, last) read-write output binding.
    pub writable: &'static [bool],
}

impl Shader {
    /// The source for `storage`. Kernels that move activations declare `alias XS = f32;` and
    /// `alias YS = f32;` and convert at every load and store; f16 storage rewrites those two
    /// lines and enables f16 (types cannot be `override` constants, so this is the one textual
    /// specialisation). Shapes stay `override` constants.
    pub fn source_for(&self, storage: Storage) -> Result<std::borrow::Cow<'static, str>, String> {
        if storage == Storage::F32 {
            return Ok(self.source.into());
        }
        let mut src = String::with_capacity(self.source.len() + 16);
        src.push_str("enable f16;\n");
        let mut text = self.source.to_string();
        for (alias, dtype) in [("XS", storage.x), ("YS", storage.y)] {
            let line = format!("alias {alias} = f32;");
            if dtype == Dtype::F16 {
                if !text.contains(&line) {
                    return Err(format!("shader {} has no {alias} storage alias for f16", self.name));
                }
                text = text.replacen(&line, &format!("alias {alias} = {};", dtype.wgsl()), 1);
            }
        }
        src.push_str(&text);
        Ok(src.into())
    }
}

pub static PREPROCESS: Shader = Shader {
    name: "preprocess",
    source: include_str!("../../shaders/preprocess.wgsl"),
    writable: &[false, false, true],
};
pub static POINTWISE: Shader = Shader {
    name: "pointwise",
    source: include_str!("../../shaders/pointwise.wgsl"),
    writable: &[false, false, false, false, false, false, true],
};
pub static DEPTHWISE: Shader = Shader {
    name: "depthwise",
    source: include_str!("../../shaders/depthwise.wgsl"),
    writable: &[false, false, false, false, true],
};
pub static CONV2D: Shader = Shader {
    name: "conv2d",
    source: include_str!("../../shaders/conv2d.wgsl"),
    writable: &[false, false, false, false, true],
};
pub static POOL_MEAN: Shader =
    Shader { name: "pool_mean", source: include_str!("../../shaders/pool_mean.wgsl"), writable: &[false, false, true] };
/// The same pool reduced with subgroup operations ([`PoolMean::subgroups`]).
pub static POOL_MEAN_SG: Shader = Shader {
    name: "pool_mean_sg",
    source: include_str!("../../shaders/pool_mean_sg.wgsl"),
    writable: &[false, false, true],
};
pub static LINEAR: Shader = Shader {
    name: "linear",
    source: include_str!("../../shaders/linear.wgsl"),
    writable: &[false, false, false, true],
};

pub static GATE_COMPACT: Shader = Shader {
    name: "gate_compact",
    source: include_str!("../../shaders/gate_compact.wgsl"),
    writable: &[false, false, false, true, true, true],
};

pub static POINTWISE_RB: Shader = Shader {
    name: "pointwise_rb",
    source: include_str!("../../shaders/pointwise_rb.wgsl"),
    writable: &[false, false, false, false, false, false, true],
};
pub static POINTWISE_SG: Shader = Shader {
    name: "pointwise_sg",
    source: include_str!("../../shaders/pointwise_sg.wgsl"),
    writable: &[false, false, false, false, false, false, true],
};
/// Packed-f16 words (8 channels per access) for f16 storage: see [`Pointwise::packed`].
pub static POINTWISE_SGH: Shader = Shader {
    name: "pointwise_sgh",
    source: include_str!("../../shaders/pointwise_sgh.wgsl"),
    writable: &[false, false, false, false, false, false, true],
};
pub static CONV2D_SG: Shader = Shader {
    name: "conv2d_sg",
    source: include_str!("../../shaders/conv2d_sg.wgsl"),
    writable: &[false, false, false, false, true],
};
/// `conv2d_sg` storing whole vec4s, for outputs laid out in whole vec4s ([`Conv2d::vec4_store`]).
pub static CONV2D_SG_V4: Shader = Shader {
    name: "conv2d_sg_v4",
    source: include_str!("../../shaders/conv2d_sg_v4.wgsl"),
    writable: &[false, false, false, false, true],
};
pub static DEPTHWISE_RB: Shader = Shader {
    name: "depthwise_rb",
    source: include_str!("../../shaders/depthwise_rb.wgsl"),
    writable: &[false, false, false, false, true],
};
// depthwise_sg: one file per (kernel size, stride) it is unrolled for (`depthwise_sg_shader`).
pub static DEPTHWISE_SG_K3S1: Shader = Shader {
    name: "depthwise_sg_k3s1",
    source: include_str!("../../shaders/depthwise_sg_k3s1.wgsl"),
    writable: &[false, false, false, false, true],
};
pub static DEPTHWISE_SG_K3S2: Shader = Shader {
    name: "depthwise_sg_k3s2",
    source: include_str!("../../shaders/depthwise_sg_k3s2.wgsl"),
    writable: &[false, false, false, false, true],
};
pub static DEPTHWISE_SG_K5S1: Shader = Shader {
    name: "depthwise_sg_k5s1",
    source: include_str!("../../shaders/depthwise_sg_k5s1.wgsl"),
    writable: &[false, false, false, false, true],
};
pub static DEPTHWISE_SG_K5S2: Shader = Shader {
    name: "depthwise_sg_k5s2",
    source: include_str!("../../shaders/depthwise_sg_k5s2.wgsl"),
    writable: &[false, false, false, false, true],
};

// depthwise_sgh: the packed-f16 depthwise_sg, one file per (kernel size, stride) too.
pub static DEPTHWISE_SGH_K3S1: Shader = Shader {
    name: "depthwise_sgh_k3s1",
    source: include_str!("../../shaders/depthwise_sgh_k3s1.wgsl"),
    writable: &[false, false, false, false, true],
};
pub static DEPTHWISE_SGH_K3S2: Shader = Shader {
    name: "depthwise_sgh_k3s2",
    source: include_str!("../../shaders/depthwise_sgh_k3s2.wgsl"),
    writable: &[false, false, false, false, true],
};
pub static DEPTHWISE_SGH_K5S1: Shader = Shader {
    name: "depthwise_sgh_k5s1",
    source: include_str!("../../shaders/depthwise_sgh_k5s1.wgsl"),
    writable: &[false, false, false, false, true],
};
pub static DEPTHWISE_SGH_K5S2: Shader = Shader {
    name: "depthwise_sgh_k5s2",
    source: include_str!("../../shaders/depthwise_sgh_k5s2.wgsl"),
    writable: &[false, false, false, false, true],
};

/// The depthwise_sg shader unrolled for kernel size `ks` and `stride` (its packed-f16
/// depthwise_sgh twin when `packed`), if there is one.
pub fn depthwise_sg_shader(ks: u32, stride: u32, packed: bool) -> Option<&'static Shader> {
    match (ks, stride, packed) {
        (3, 1, false) => Some(&DEPTHWISE_SG_K3S1),
        (3, 2, false) => Some(&DEPTHWISE_SG_K3S2),
        (5, 1, false) => Some(&DEPTHWISE_SG_K5S1),
        (5, 2, false) => Some(&DEPTHWISE_SG_K5S2),
        (3, 1, true) => Some(&DEPTHWISE_SGH_K3S1),
        (3, 2, true) => Some(&DEPTHWISE_SGH_K3S2),
        (5, 1, true) => Some(&DEPTHWISE_SGH_K5S1),
        (5, 2, true) => Some(&DEPTHWISE_SGH_K5S2),
        _ => None,
    }
}
pub static CONV2D_RB: Shader = Shader {
    name: "conv2d_rb",
    source: include_str!("../../shaders/conv2d_rb.wgsl"),
    writable: &[false, false, false, false, true],
};

/// Every shader of the crate (validated by naga in `cargo test`).
pub static ALL_SHADERS: &[&Shader] = &[
    &PREPROCESS,
    &POINTWISE,
    &DEPTHWISE,
    &CONV2D,
    &POOL_MEAN,
    &POOL_MEAN_SG,
    &LINEAR,
    &POINTWISE_RB,
    &DEPTHWISE_RB,
    &CONV2D_RB,
    &POINTWISE_SG,
    &POINTWISE_SGH,
    &CONV2D_SG,
    &CONV2D_SG_V4,
    &DEPTHWISE_SG_K3S1,
    &DEPTHWISE_SG_K3S2,
    &DEPTHWISE_SG_K5S1,
    &DEPTHWISE_SG_K5S2,
    &DEPTHWISE_SGH_K3S1,
    &DEPTHWISE_SGH_K3S2,
    &DEPTHWISE_SGH_K5S1,
    &DEPTHWISE_SGH_K5S2,
    &DW_PROJECT_K3S1,
    &EXPAND_DW_K3S2_I16,
    &EXPAND_DW_K5S2_I24,
    &GATE_COMPACT,
];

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
    pub fn shader(&self) -> &'static Shader {
        match self {
            Kernel::Preprocess(_) => &PREPROCESS,
            Kernel::Pointwise(k) if k.packed => &POINTWISE_SGH,
            Kernel::Pointwise(k) if matches!(k.variant, Variant::SubgroupBlocked { .. }) => &POINTWISE_SG,
            Kernel::Pointwise(k) if k.variant != Variant::Tiled => &POINTWISE_RB,
            Kernel::Pointwise(_) => &POINTWISE,
            Kernel::Depthwise(k) => k.shader(),
            Kernel::ExpandDepthwise(k) => k.shader(),
            Kernel::DepthwiseProject(_) => &DW_PROJECT_K3S1,
            Kernel::Conv2d(k) if matches!(k.variant, Variant::SubgroupBlocked { .. }) && k.vec4_store() => {
                &CONV2D_SG_V4
            }
            Kernel::Conv2d(k) if matches!(k.variant, Variant::SubgroupBlocked { .. }) => &CONV2D_SG,
            Kernel::Conv2d(k) if k.variant != Variant::Tiled => &CONV2D_RB,
            Kernel::Conv2d(_) => &CONV2D,
            Kernel::PoolMean(k) if k.subgroups => &POOL_MEAN_SG,
            Kernel::PoolMean(_) => &POOL_MEAN,
            Kernel::Linear(_) => &LINEAR,
            Kernel::GateCompact(_) => &GATE_COMPACT,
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
