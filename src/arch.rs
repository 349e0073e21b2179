//! The network's shape: EfficientNet backbones (torchvision's block table), the SSD300 extras
//! and the anchor layout. Everything here is a constant of the architecture; widths that a
//! weights file may change (classes, gate width) are read from its tensor shapes.

use crate::kernels::Act;

/// Input side of the network (torchvision's SSD300 fixed size).
pub const INPUT_SIZE: u32 = 300;
/// Channels of the stem and of `features.8` (not scaled for B0 / Lite0).
pub const STEM_CHANNELS: u32 = 32;
pub const HEAD_CHANNELS: u32 = 1280;
/// `features.{i}` whose outputs feed the detection heads.
pub const TAP_FEATURES: [usize; 3] = [3, 5, 8];
/// The features index the early gate reads (a tap of the heads too).
pub const EARLY_TAP: usize = 5;

/// One stage of MBConv blocks, as in torchvision's `_efficientnet_conf` (width/depth 1.0).
#[derive(Debug, Clone, Copy)]
pub struct StageSpec {
    pub expand: u32,
    pub kernel: u32,
    pub stride: u32,
    pub cout: u32,
    pub repeats: u32,
}

/// A backbone family member.
#[derive(Debug)]
pub struct Arch {
    pub name: &'static str,
    /// Activation of the backbone's convolutions.
    pub act: Act,
    /// Whether MBConv blocks carry squeeze-excitation.
    pub se: bool,
    /// TF "SAME" padding (asymmetric on stride 2) instead of PyTorch's symmetric (k-1)/2.
    pub same_padding: bool,
    pub bn_eps: f64,
    pub stages: &'static [StageSpec],
}

const B0_STAGES: [StageSpec; 7] = [
    StageSpec { expand: 1, kernel: 3, stride: 1, cout: 16, repeats: 1 },
    StageSpec { expand: 6, kernel: 3, stride: 2, cout: 24, repeats: 2 },
    StageSpec { expand: 6, kernel: 5, stride: 2, cout: 40, repeats: 2 },
    StageSpec { expand: 6, kernel: 3, stride: 2, cout: 80, repeats: 3 },
    StageSpec { expand: 6, kernel: 5, stride: 1, cout: 112, repeats: 3 },
    StageSpec { expand: 6, kernel: 5, stride: 2, cout: 192, repeats: 4 },
    StageSpec { expand: 6, kernel: 3, stride: 1, cout: 320, repeats: 1 },
];

/// torchvision's `efficientnet_b0().features`.
pub static EFFICIENTNET_B0: Arch =
    Arch { name: "efficientnet_b0", act: Act::Silu, se: true, same_padding: false, bn_eps: 1e-5, stages: &B0_STAGES };

/// EfficientNet-Lite0 in torchvision naming (`tools/gated_ssd/LITE0.md`): no squeeze-excitation,
/// ReLU6, TF "SAME" padding and BatchNorm eps 1e-3 as the ImageNet checkpoint was trained.
pub static EFFICIENTNET_LITE0: Arch = Arch {
    name: "efficientnet_lite0",
    act: Act::Relu6,
    se: false,
    same_padding: true,
    bn_eps: 1e-3,
    stages: &B0_STAGES,
};

pub static ARCHS: [&Arch; 2] = [&EFFICIENTNET_B0, &EFFICIENTNET_LITE0];

pub fn arch_by_name(name: &str) -> Option<&'static Arch> {
    ARCHS.iter().copied().find(|a| a.name == name)
}

impl Arch {
    /// Output size and leading (top/left) padding of a `k`x`k` stride-`s` convolution.
    pub fn conv_geometry(&self, input: u32, k: u32, s: u32) -> (u32, u32) {
        if self.same_padding {
            let out = input.div_ceil(s);
            let total = ((out - 1) * s + k).saturating_sub(input);
            (out, total / 2)
        } else {
            symmetric_geometry(input, k, s, (k - 1) / 2)
        }
    }
}

/// PyTorch's `Conv2d(padding=p)` output size.
pub fn symmetric_geometry(input: u32, k: u32, s: u32, p: u32) -> (u32, u32) {
    ((input + 2 * p - k) / s + 1, p)
}

/// SSD extra layers: 1x1 to `mid` channels, then 3x3 with `stride`/`pad` to `cout`, both ReLU.
#[derive(Debug, Clone, Copy)]
pub struct ExtraSpec {
    pub cin: u32,
    pub mid: u32,
    pub cout: u32,
    pub stride: u32,
    pub pad: u32,
}

pub const EXTRAS: [ExtraSpec; 3] = [
    ExtraSpec { cin: 1280, mid: 256, cout: 512, stride: 2, pad: 1 },
    ExtraSpec { cin: 512, mid: 128, cout: 256, stride: 2, pad: 1 },
    ExtraSpec { cin: 256, mid: 128, cout: 256, stride: 1, pad: 0 },
];

/// `DefaultBoxGenerator` settings: aspect ratios per level, scales, steps.
pub const ASPECT_RATIOS: [&[f64]; 6] = [&[2.0], &[2.0, 3.0], &[2.0, 3.0], &[2.0, 3.0], &[2.0], &[2.0]];
pub const SCALES: [f64; 7] = [0.07, 0.15, 0.33, 0.51, 0.69, 0.87, 1.05];
pub const STEPS: [f64; 6] = [8.0, 16.0, 32.0, 64.0, 100.0, 300.0];

/// Anchors per feature-map location at each level (2 + 2 per aspect ratio).
pub fn anchors_per_location(level: usize) -> u32 {
    2 + 2 * ASPECT_RATIOS[level].len() as u32
}
