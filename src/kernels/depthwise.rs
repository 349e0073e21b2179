//! Depthwise KSxKS convolution (`shaders/depthwise.wgsl`) with bias and activation.
//! Bindings: x, w [KS*KS][C4] (vec4), bias, frames, y.

use super::{ceil_div, pad4, Act, Variant};

#[derive(Debug, Clone, PartialEq)]
pub struct Depthwise {
    pub h: u32,
    pub w: u32,
    pub c: u32,
    pub ho: u32,
    pub wo: u32,
    pub ks: u32,
    pub stride: u32,
    pub pad_t: u32,
    pub pad_l: u32,
    pub act: Act,
    pub variant: Variant,
}

impl Depthwise {
    pub fn constants(&self) -> Vec<(&'static str, f64)> {
        let mut c = vec![
            ("H", self.h as f64),
            ("W", self.w as f64),
            ("C4", (pad4(self.c) / 4) as f64),
            ("HO", self.ho as f64),
            ("WO", self.wo as f64),
            ("KS", self.ks as f64),
            ("STRIDE", self.stride as f64),
            ("PAD_T", self.pad_t as f64),
            ("PAD_L", self.pad_l as f64),
            ("ACT", self.act as u32 as f64),
        ];
        match self.variant {
            Variant::Tiled => {}
            Variant::RegisterBlocked { rm, .. } => c.push(("RX", rm as f64)),
            // depthwise_sg: `rm` pixels along x and `cn` output rows per thread.
            Variant::SubgroupBlocked { rm, cn } => c.extend([("RX", rm as f64), ("RY", cn as f64)]),
        }
        c
    }

    pub fn workgroups(&self) -> (u32, u32) {
        let c4 = pad4(self.c) / 4;
        match self.variant {
            Variant::Tiled => (ceil_div(self.ho * self.wo * c4, 64), 1),
            // `rm` output pixels along x per thread.
            Variant::RegisterBlocked { rm, .. } => (ceil_div(self.ho * ceil_div(self.wo, rm) * c4, 64), 1),
            // Subgroups of 8 lanes share a channel vec4 and take 8 blocks of `cn` rows x `rm` pixels.
            Variant::SubgroupBlocked { rm, cn } => {
                (ceil_div(8 * c4 * ceil_div(ceil_div(self.ho, cn) * ceil_div(self.wo, rm), 8), 64), 1)
            }
        }
    }
}
