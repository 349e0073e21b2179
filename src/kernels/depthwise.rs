//! Depthwise KSxKS convolution with bias and activation: tiled (`shaders/depthwise.wgsl`) or
//! register-blocked (the emitted depthwise_rb, and depthwise_sg unrolled per kernel size and
//! stride). Bindings: x, w [KS*KS][C4] (vec4), bias, frames, y.
//! With f16 storage and channels in multiples of 8, the subgroup kernel can run packed (the
//! emitted depthwise_sgh): x and y as words of 8 f16 values, weights f32.

#[cfg(doc)]
use super::Selector;
use super::{ceil_div, depthwise_sg_shader, pad4, Act, Emitted, Shader, Variant, DEPTHWISE};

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
    /// Packed f16 (depthwise_sgh): activations read and written as `vec4<u32>` words
    /// of 8 f16 values (weights stay f32). Set by the plan where [`Selector::depthwise`]
    /// says so; only valid where [`Depthwise::packable`].
    pub packed: bool,
}

impl Depthwise {
    /// (kernel size, stride) pairs with an unrolled subgroup kernel (depthwise_sg and its
    /// packed twin): the kernel sizes and strides of the shipped networks.
    pub const SG_SHAPES: [(u32, u32); 4] = [(3, 1), (3, 2), (5, 1), (5, 2)];

    /// Channel units per pixel, as the shader indexes them: words of 8 when packed, else vec4s.
    fn channel_units(&self) -> u32 {
        if self.packed {
            self.c / 8
        } else {
            pad4(self.c) / 4
        }
    }

    pub fn shader(&self) -> Shader {
        if self.packed {
            if let Some(s) = depthwise_sg_shader(self.ks, self.stride, true) {
                return s;
            }
        }
        match self.effective_variant() {
            Variant::SubgroupBlocked { .. } => {
                depthwise_sg_shader(self.ks, self.stride, false).unwrap_or((&DEPTHWISE).into())
            }
            Variant::RegisterBlocked { .. } => Shader::Emitted(Emitted::DepthwiseRb),
            Variant::Tiled => (&DEPTHWISE).into(),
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
            // depthwise_sg (KS and STRIDE are constants of its kernel): `rm` pixels along x and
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
