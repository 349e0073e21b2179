//! 1x1 convolution as a GEMM, with bias, activation, an optional per-(frame, input channel)
//! scale (fused squeeze-excitation) and an optional residual add: tiled (`shaders/pointwise.wgsl`)
//! or register-blocked (the emitted pointwise_rb and pointwise_sg). Bindings: x, w
//! [Cin4*4][Cout4] (vec4), bias, scale, residual, frames, y. With f16 storage and channels in
//! multiples of 8, the subgroup kernel can run packed (the emitted pointwise_sgh): x, w,
//! residual and y as words of 8 f16 values.

#[cfg(doc)]
use super::Selector;
use super::{ceil_div, gemm_tile, pad4, Act, Emitted, Shader, Variant, POINTWISE};

#[derive(Debug, Clone, PartialEq)]
pub struct Pointwise {
    /// Pixels per frame.
    pub m: u32,
    /// Input channels (the buffer holds them padded to 4).
    pub k: u32,
    /// Output channels (padded to 4 in the buffer).
    pub n: u32,
    pub act: Act,
    pub scale: bool,
    pub residual: bool,
    pub variant: Variant,
    /// Packed f16 (pointwise_sgh): activations, residual, output and weights are read
    /// and written as `vec4<u32>` words of 8 f16 values; weights f16-rounded
    /// ([`Pointwise::weight_buffer`]). Set by the plan where [`Selector::packs_pointwise`]
    /// says so; only valid where [`Pointwise::packable`].
    pub packed: bool,
}

impl Pointwise {
    /// The environment variable of [`crate::kernels::Tuning::f16_packed`].
    pub const PACKED_ENV: &'static str = crate::env::F16_PACKED;

    /// The weight buffer for this kernel from the GEMM layout `[pad4(k)][pad4(n)]` (f32): that
    /// layout as is, or packed (two f16 per 32-bit word, low half first, as `pack2x16float`
    /// and `vec4<f16>` arrays store them) with each word's bits carried in an f32 slot of the
    /// weight arena.
    pub fn weight_buffer(&self, gemm: Vec<f32>) -> Vec<f32> {
        if !self.packed {
            return gemm;
        }
        gemm.chunks(2)
            .map(|p| {
                let h = |v: f32| half::f16::from_f32(v).to_bits() as u32;
                f32::from_bits(h(p[0]) | h(p.get(1).copied().unwrap_or(0.0)) << 16)
            })
            .collect()
    }

    /// The shader of a layer with `variant`, run `packed` or not.
    pub fn shader_of(variant: Variant, packed: bool) -> Shader {
        match variant {
            _ if packed => Shader::Emitted(Emitted::PointwiseSgh),
            Variant::SubgroupBlocked { .. } => Shader::Emitted(Emitted::PointwiseSg),
            Variant::RegisterBlocked { .. } => Shader::Emitted(Emitted::PointwiseRb),
            Variant::Tiled => (&POINTWISE).into(),
        }
    }

    /// The tiled kernel's workgroup tile, `(TX, TK4)` ([`gemm_tile`]).
    fn tile(&self) -> (u32, u32) {
        gemm_tile(self.m, pad4(self.n) / 4)
    }

    pub fn constants(&self) -> Vec<(&'static str, f64)> {
        // Channels in units of what the shader loads: words of 8 when packed, else vec4s.
        let (k, n) = if self.packed {
            (("K8", self.k / 8), ("N8", self.n / 8))
        } else {
            (("K4", pad4(self.k) / 4), ("N4", pad4(self.n) / 4))
        };
        let mut c = vec![
            ("M", self.m as f64),
            (k.0, k.1 as f64),
            (n.0, n.1 as f64),
            ("ACT", self.act as u32 as f64),
            ("HAS_SCALE", self.scale as u32 as f64),
            ("HAS_RES", self.residual as u32 as f64),
        ];
        match self.variant {
            Variant::Tiled => {
                let (tx, tk4) = self.tile();
                c.extend([("TX", tx as f64), ("TK4", tk4 as f64)])
            }
            Variant::RegisterBlocked { rm, cn } => c.extend([("RM", rm as f64), ("CN", cn as f64)]),
            // Groups of rows span frame slots except with the SE scale, which the kernel loads
            // once per k step for all of a lane's rows (`sg_row_space` in the emitter).
            Variant::SubgroupBlocked { rm, cn } => {
                c.extend([("RM", rm as f64), ("CN", cn as f64), ("FLAT", !self.scale as u32 as f64)])
            }
        }
        c
    }

    pub fn workgroups(&self) -> (u32, u32) {
        match self.variant {
            Variant::Tiled => {
                let (tx, _) = self.tile();
                (ceil_div(self.m, 4 * (256 / tx)), ceil_div(pad4(self.n) / 4, tx))
            }
            Variant::RegisterBlocked { rm, cn } => {
                (ceil_div(ceil_div(self.m, rm) * ceil_div(pad4(self.n) / 4, cn), 64), 1)
            }
            // Subgroups of 8 lanes, each lane `rm` rows: blocks of 8 * rm rows per column block.
            Variant::SubgroupBlocked { rm, cn } => {
                (ceil_div(8 * ceil_div(self.m, 8 * rm) * ceil_div(pad4(self.n) / 4, cn), 64), 1)
            }
        }
    }
}
