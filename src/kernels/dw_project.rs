//! Fused MBConv depthwise + projection 1x1 conv (the emitted dw_project_k3s1, subgroup
//! family, blocks without squeeze-excitation): the depthwise values are computed where the
//! projection GEMM reads them, so the depthwise map is never stored and read back (on lavapipe
//! every such access is a loop over the lanes).
//! Bindings: x (the depthwise input, C channels), w [9][C4] (vec4, the depthwise layout), bias,
//! wp [pad4(C)][N4] (vec4, the 1x1 GEMM layout), bp, res (the block input, or unused), frames, y.
//!
//! The plan fuses a block where its depthwise conv is 3x3 stride 1, it has no SE (the scale
//! would need the whole depthwise map first), its projection fits one column block
//! ([`DepthwiseProject::MAX_N4`] output vec4s: otherwise each block would recompute the
//! depthwise values) and maps are f32, in the subgroup family unless `GATED_SSD_FUSE=0`: in
//! EfficientNet-Lite0 `features.1.0` and `.2.1`.

use super::{ceil_div, pad4, wgsl, Act, Emitted, Shader};

#[derive(Debug, Clone, PartialEq)]
pub struct DepthwiseProject {
    /// Input map (depthwise input) height and width; the output has the same size (3x3, stride 1).
    pub h: u32,
    pub w: u32,
    /// Depthwise channels (the projection's input channels).
    pub c: u32,
    /// Zero padding on every side.
    pub pad: u32,
    /// Activation after the depthwise conv (the projection has none).
    pub act: Act,
    /// Projection output channels.
    pub n: u32,
    /// The block input is added to the projection (stride 1, same channels).
    pub residual: bool,
}

impl DepthwiseProject {
    /// The widest projection the kernel takes in one column block (vec4s).
    pub const MAX_N4: u32 = wgsl::DWP_MAX_CN;
    /// The depthwise conv's kernel size and stride.
    pub const KS: u32 = 3;
    pub const STRIDE: u32 = 1;
    pub const SHADER: Shader = Shader::Emitted(Emitted::DwProject { ks: Self::KS, stride: Self::STRIDE });

    fn n4(&self) -> u32 {
        pad4(self.n) / 4
    }

    /// Output height and width.
    pub fn out_hw(&self) -> (u32, u32) {
        let out = |n: u32| (n + 2 * self.pad).saturating_sub(Self::KS) / Self::STRIDE + 1;
        (out(self.h), out(self.w))
    }

    pub fn constants(&self) -> Vec<(&'static str, f64)> {
        let (ho, wo) = self.out_hw();
        vec![
            ("H", self.h as f64),
            ("W", self.w as f64),
            ("C4", (pad4(self.c) / 4) as f64),
            ("HO", ho as f64),
            ("WO", wo as f64),
            ("PAD_T", self.pad as f64),
            ("PAD_L", self.pad as f64),
            ("ACT", self.act as u32 as f64),
            ("N4", self.n4() as f64),
            ("HAS_RES", if self.residual { 1.0 } else { 0.0 }),
            ("CN", self.n4().min(Self::MAX_N4) as f64),
        ]
    }

    /// Subgroups of 8 lanes take 8 blocks of 4 rows x 8 pixels and one column block.
    pub fn workgroups(&self) -> (u32, u32) {
        let (ho, wo) = self.out_hw();
        let blocks = ceil_div(ho, 4) * ceil_div(wo, 8);
        let col_blocks = ceil_div(self.n4(), self.n4().min(Self::MAX_N4));
        (ceil_div(8 * col_blocks * ceil_div(blocks, 8), 64), 1)
    }

    /// Multiply-adds per frame of the two layers it replaces.
    pub fn macs(&self) -> u64 {
        let (ho, wo) = self.out_hw();
        (ho * wo) as u64 * self.c as u64 * ((Self::KS * Self::KS) as u64 + self.n as u64)
    }
}
