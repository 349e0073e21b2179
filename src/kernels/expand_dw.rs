//! Fused MBConv expand + depthwise convolution (the emitted expand_dw, unrolled per kernel
//! size, stride and input channels; subgroup family only): the expand 1x1 conv (+ BN, act) is computed where the depthwise conv reads it,
//! so the expanded map, the largest tensor of the network, is never written or read back.
//! Bindings: x (K input channels), we [pad4(K)][C4] (vec4, the 1x1 GEMM layout), be, w
//! [KS*KS][C4] (vec4, the depthwise layout), bias, frames, y.
//!
//! The plan fuses a block where a kernel exists for its kernel size, stride and input channels
//! ([`ExpandDwFile::find`]: the early stride-2 blocks, where the expand conv has few input
//! channels and each expanded value is computed by about 1.2 (3x3) or 1.6 (5x5) threads), in
//! the subgroup family, unless `Tuning::fuse` is off (`GATED_SSD_FUSE=0`). Everything else
//! runs the two kernels. The expanded values stay f32 in registers, also under f16 storage.

use super::{ceil_div, pad4, Act, Emitted, Shader};

/// The fused kernels the plan uses, one per (kernel size, stride, input channels): the blocks
/// that measured faster fused on lavapipe (docs/PERFORMANCE.md, "Fused expand + depthwise").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ExpandDwFile {
    /// 3x3, stride 2, 16 input channels (`features.2.0` of both backbones).
    K3S2I16,
    /// 5x5, stride 2, 24 input channels (`features.3.0`).
    K5S2I24,
}

impl ExpandDwFile {
    pub const ALL: [ExpandDwFile; 2] = [ExpandDwFile::K3S2I16, ExpandDwFile::K5S2I24];

    /// (kernel size, stride, input vec4s) the kernel is unrolled for.
    pub fn shape(self) -> (u32, u32, u32) {
        match self {
            ExpandDwFile::K3S2I16 => (3, 2, 4),
            ExpandDwFile::K5S2I24 => (5, 2, 6),
        }
    }

    /// The kernel for a block with `k` input channels and a `ks` x `ks` depthwise at `stride`.
    pub fn find(k: u32, ks: u32, stride: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|f| f.shape() == (ks, stride, pad4(k) / 4))
    }

    pub fn shader(self) -> Shader {
        let (ks, stride, k4) = self.shape();
        Shader::Emitted(Emitted::ExpandDw { ks, stride, k4 })
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct ExpandDepthwise {
    /// Input map (and expanded map) height and width.
    pub h: u32,
    pub w: u32,
    /// Input channels of the expand conv (padded to 4 in the buffer; `pad4(k) / 4` must be the
    /// kernel's input vec4s, as [`ExpandDepthwise::new`] checks).
    pub k: u32,
    /// Expanded channels (padded to 4 in the buffer).
    pub c: u32,
    pub ho: u32,
    pub wo: u32,
    pub pad_t: u32,
    pub pad_l: u32,
    /// Activation after the expand conv and after the depthwise conv.
    pub act: Act,
    /// Kernel size, stride and input channels are the kernel's.
    pub file: ExpandDwFile,
}

impl ExpandDepthwise {
    /// The environment variable of [`crate::kernels::Tuning::fuse`].
    pub const ENV: &'static str = crate::env::FUSE;

    /// The fused layer, if there is a kernel for its input channels, kernel size and stride.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        h: u32,
        w: u32,
        k: u32,
        c: u32,
        (ho, wo): (u32, u32),
        ks: u32,
        stride: u32,
        (pad_t, pad_l): (u32, u32),
        act: Act,
    ) -> Option<Self> {
        let file = ExpandDwFile::find(k, ks, stride)?;
        Some(ExpandDepthwise { h, w, k, c, ho, wo, pad_t, pad_l, act, file })
    }

    pub fn ks(&self) -> u32 {
        self.file.shape().0
    }

    pub fn stride(&self) -> u32 {
        self.file.shape().1
    }

    pub fn constants(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("H", self.h as f64),
            ("W", self.w as f64),
            ("C4", (pad4(self.c) / 4) as f64),
            ("HO", self.ho as f64),
            ("WO", self.wo as f64),
            ("PAD_T", self.pad_t as f64),
            ("PAD_L", self.pad_l as f64),
            ("ACT", self.act as u32 as f64),
        ]
    }

    /// Subgroups of 8 lanes take 8 channel vec4s of one block of 4 rows x 8 pixels.
    pub fn workgroups(&self) -> (u32, u32) {
        let blocks = ceil_div(self.ho, 4) * ceil_div(self.wo, 8);
        (ceil_div(8 * ceil_div(pad4(self.c) / 4, 8) * blocks, 64), 1)
    }

    /// Multiply-adds per frame of the two layers it replaces (what GFLOP/s figures count; the
    /// kernel recomputes the expanded values on the overlap of neighbouring blocks on top).
    pub fn macs(&self) -> u64 {
        (self.h * self.w) as u64 * self.k as u64 * self.c as u64
            + (self.ho * self.wo * self.c * self.ks() * self.ks()) as u64
    }
}
