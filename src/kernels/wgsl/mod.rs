//! The register-blocked kernels' WGSL, written here when a pipeline first needs it.
//!
//! WGSL has no macros, and these kernels must be fully unrolled: on CPU adapters (lavapipe)
//! every storage-buffer load is a per-lane scalar loop, so a kernel is fast only when each
//! loaded value feeds many FMAs held in registers, and a loop the driver does not unroll turns
//! its accumulator array into slow indexed memory. Each [`Emitted`] key names one kernel; its
//! [`Emitted::source`] is the unrolled text. The block sizes stay `override` constants: every
//! row/column/tap beyond the block is behind an `if` on an override, which the driver folds
//! away at pipeline creation (the subgroup kernels' broadcasts past the block are not guarded:
//! their values go unused, and the driver drops them). Kernel size, stride and (fused expand)
//! input channels are part of the key where broadcast lanes and register indices must be
//! constants.
//!
//! The limits below are the host's too: the kernels' selection never asks for a block past them.

mod conv2d;
mod depthwise;
mod dw_project;
mod expand_dw;
mod gemm;
mod pointwise;
mod text;

/// Rows (pixels) per thread of the 1x1 and dense kernels (`RM`: 2, 4 or 8).
pub const MAX_RM: u32 = 8;
/// Vec4 output-channel columns per thread of the plain blocked kernels and the packed 1x1
/// kernel (`CN`).
pub const MAX_CN: u32 = 8;
/// Vec4 columns per thread of the subgroup 1x1 and dense kernels: each column block reloads
/// the activations (a per-lane loop on lavapipe), so the plan covers a layer's columns with as
/// few blocks as it can.
pub const MAX_CN_SG: u32 = 16;
/// Projection vec4 columns of the fused depthwise + projection kernel: the plan fuses only
/// where the projection fits one such block, since each further column block would compute the
/// depthwise values again.
pub const DWP_MAX_CN: u32 = 8;
/// Output pixels along x per thread of the depthwise kernels (`RX`: 4 to 8).
pub const MAX_RX: u32 = 8;
/// Output rows per thread of depthwise_sg (`RY`: 1, 2 or 4).
pub const MAX_RY: u32 = 4;
/// The largest kernel size of depthwise_rb.
pub const MAX_KS: u32 = 5;
/// Input pixels a depthwise_rb row segment needs at stride 2.
const MAX_SEG: u32 = (MAX_RX - 1) * 2 + MAX_KS;

/// Rows whose FMAs are interleaved in the GEMM kernels: each broadcast weight value feeds
/// ROW_GROUP rows in turn before the next one is needed. On lavapipe a thread's accumulators
/// live in memory (an 8 x 16 block of vec4s is 512 SIMD registers' worth): with two rows, the
/// two rows' accumulators of one column stay in registers for the k step's four components and
/// each weight value is fetched once for both. Measured with `examples/block_scan.rs`: the 34
/// 1x1 launches 196.1 ms with 1 row, 186.7 with 2, 195.4 with 4; in a second scan 192.8 ->
/// 182.4 ms (1 -> 2 rows, 33 of 34 launches faster), the dense launches 3-6 % faster too.
const ROW_GROUP: usize = 2;

/// One emitted kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Emitted {
    /// 1x1 convolution, register-blocked.
    PointwiseRb,
    /// 1x1 convolution, weights shared across a subgroup of 8.
    PointwiseSg,
    /// `PointwiseSg` over packed f16 words (8 channels per access).
    PointwiseSgh,
    /// Dense KHxKW convolution, register-blocked.
    Conv2dRb,
    /// Dense convolution, weights shared across a subgroup of 8; `v4`: whole-vec4 stores.
    Conv2dSg { v4: bool },
    /// Depthwise convolution of any kernel size up to [`MAX_KS`], stride up to 2.
    DepthwiseRb,
    /// Depthwise `ks` x `ks` at `stride`, taps shared across a subgroup of 8; `packed`: over
    /// packed f16 words.
    DepthwiseSg { ks: u32, stride: u32, packed: bool },
    /// Fused MBConv expand 1x1 + depthwise `ks` x `ks` at `stride`, `k4` input vec4s.
    ExpandDw { ks: u32, stride: u32, k4: u32 },
    /// Fused MBConv depthwise `ks` x `ks` at `stride` + projection 1x1.
    DwProject { ks: u32, stride: u32 },
}

impl Emitted {
    /// The kernel's name (pipeline labels, op reports).
    pub fn name(&self) -> String {
        match *self {
            Emitted::PointwiseRb => "pointwise_rb".into(),
            Emitted::PointwiseSg => "pointwise_sg".into(),
            Emitted::PointwiseSgh => "pointwise_sgh".into(),
            Emitted::Conv2dRb => "conv2d_rb".into(),
            Emitted::Conv2dSg { v4: false } => "conv2d_sg".into(),
            Emitted::Conv2dSg { v4: true } => "conv2d_sg_v4".into(),
            Emitted::DepthwiseRb => "depthwise_rb".into(),
            Emitted::DepthwiseSg { ks, stride, packed } => {
                format!("depthwise_{}_k{ks}s{stride}", if packed { "sgh" } else { "sg" })
            }
            Emitted::ExpandDw { ks, stride, k4 } => format!("expand_dw_k{ks}s{stride}_i{}", 4 * k4),
            Emitted::DwProject { ks, stride } => format!("dw_project_k{ks}s{stride}"),
        }
    }

    /// The WGSL text, f32 storage aliases in place (`Shader::source_for` rewrites them).
    pub fn source(&self) -> String {
        use text::typed_storage;
        match *self {
            Emitted::PointwiseRb => typed_storage(&pointwise::pointwise(false)),
            Emitted::PointwiseSg => typed_storage(&pointwise::pointwise(true)),
            // Packed f16 words throughout: no typed_storage (their loads and stores are words).
            Emitted::PointwiseSgh => pointwise::pointwise_sg_packed(),
            Emitted::Conv2dRb => typed_storage(&conv2d::conv2d(false, false)),
            Emitted::Conv2dSg { v4 } => typed_storage(&conv2d::conv2d(true, v4)),
            Emitted::DepthwiseRb => typed_storage(&depthwise::depthwise()),
            Emitted::DepthwiseSg { ks, stride, packed: true } => depthwise::depthwise_sg(ks, stride, true),
            Emitted::DepthwiseSg { ks, stride, packed: false } => {
                typed_storage(&depthwise::depthwise_sg(ks, stride, false))
            }
            Emitted::ExpandDw { ks, stride, k4 } => typed_storage(&expand_dw::expand_dw(ks, stride, k4)),
            Emitted::DwProject { ks, stride } => typed_storage(&dw_project::dw_project(ks, stride)),
        }
    }

    /// The access of the kernel's bindings, in binding order: `true` for the (single, last)
    /// read-write output.
    pub fn writable(&self) -> &'static [bool] {
        match self {
            Emitted::PointwiseRb | Emitted::PointwiseSg | Emitted::PointwiseSgh | Emitted::ExpandDw { .. } => {
                &[false, false, false, false, false, false, true]
            }
            Emitted::Conv2dRb | Emitted::Conv2dSg { .. } | Emitted::DepthwiseRb | Emitted::DepthwiseSg { .. } => {
                &[false, false, false, false, true]
            }
            Emitted::DwProject { .. } => &[false, false, false, false, false, false, false, true],
        }
    }
}
