//! Depthwise KSxKS convolution (`shaders/depthwise.wgsl`) with bias and activation.
//! Bindings: x, w [KS*KS][C4] (vec4), bias, frames, y.

//! With f16 storage and channels in multiples of 8, the subgroup kernel can run packed
//! (`shaders/depthwise_sgh_k*s*.wgsl`): x and y as words of 8 f16 values, weights f32.

#[cfg(doc)]
use super::Selector;
use super::{ceil_div, depthwise_sg_shader, pad4, Act, Shader, Variant, DEPTHWISE, DEPTHWISE_RB};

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
    /// Packed f16 (`depthwise_sgh_*.wgsl`): activations read and written as `vec4<u32>` words
    /// of 8 f16 values (weights stay f32). Set by the plan where [`Selector::depthwise`]
    /// says so; only valid where [`Depthwise::packable`].
    pub packed: bool,
}

impl Depthwise {
    /// Channel units per pixel, as the shader indexes them: words of 8 when packed, else vec4s.
    fn channel_units(&self) -> u32 {
        if self.packed {
            self.c / 8
        } else {
            pad4(self.c) / 4
        }
    }

    pub fn shader(&self) -> &'static Shader {
        if self.packed {
            if let Some(s) = depthwise_sg_shader(self.ks, self.stride, true) {
                return s;
            }
        }
        match self.effective_variant() {
            Variant::SubgroupBlocked { .. } => depthwise_sg_shader(self.ks, self.stride, false).unwrap_or(&DEPTHWISE),
            Variant::RegisterBlocked { .. } => &DEPTHWISE_RB,
            Variant::Tiled => &DEPTHWISE,
        }
    }

    pub fn constants(&self) -> Vec<(&'static str, f64)> {
        let mut c = vec![
            ("H", self.h as f64),
            ("W", self.w as f64),
            (if self.packed { "C8" } else { "C4" }, self.channel_units() as f64),
            ("HO", self.ho as f64),
            ("WO", self.wo as f64),
            ("PAD_T", self.pad_t as f64),
            ("PAD_L", self.pad_l as f64),
            ("ACT", self.act as u32 as f64),
        ];
        match self.effective_variant() {
            Variant::Tiled => c.extend([("KS", self.ks as f64), ("STRIDE", self.stride as f64)]),
            Variant::RegisterBlocked { rm, .. } => {
                c.extend([("KS", self.ks as f64), ("STRIDE", self.stride as f64), ("RX", rm as f64)])
            }
            // depthwise_sg (KS and STRIDE are constants of its file): `rm` pixels along x and
            // `cn` output rows per thread.
            Variant::SubgroupBlocked { rm, cn } => c.extend([("RX", rm as f64), ("RY", cn as f64)]),
        }
        c
    }

    pub fn workgroups(&self) -> (u32, u32) {
        let c4 = self.channel_units();
        match self.effective_variant() {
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
