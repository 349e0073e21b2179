//! Dense convolution (`shaders/conv2d.wgsl`, a tiled implicit GEMM, or the emitted conv2d_rb, conv2d_sg and
//! conv2d_sg_v4): stem, SSD extras, detection heads. Writes scalar
//! output with free strides (`out_frame`, `out_offset`, `out_pix`) so a head writes directly
//! into the `[frame, anchor, value]` layout torchvision returns; output channels from `split`
//! on go to a second region (`out2_offset`, `out2_pix`), so that one launch computes both heads
//! of a feature map (box regression, then class logits) from one pass over its input.
//! Bindings: x, w [KH*KW*Cin4*4][Cout4] (vec4), bias, frames, y (f32).

use super::{ceil_div, gemm_tile, pad4, Act, Emitted, Shader, Variant, CONV2D};

#[derive(Debug, Clone, PartialEq)]
pub struct Conv2d {
    pub h: u32,
    pub w: u32,
    /// Input channels (padded to 4 in the buffer).
    pub ci: u32,
    pub ho: u32,
    pub wo: u32,
    pub kh: u32,
    pub kw: u32,
    pub stride: u32,
    pub pad_t: u32,
    pub pad_l: u32,
    /// Output channels (exact).
    pub co: u32,
    pub act: Act,
    /// Floats per frame slot of the output buffer.
    pub out_frame: u32,
    /// Float offset of this layer inside a frame slot.
    pub out_offset: u32,
    /// Floats per output pixel.
    pub out_pix: u32,
    /// Output channels `split..co` go to the second region (`split >= co`: none).
    pub split: u32,
    /// Float offset of the second region inside a frame slot.
    pub out2_offset: u32,
    /// Floats per output pixel in the second region.
    pub out2_pix: u32,
    pub variant: Variant,
}

impl Conv2d {
    pub fn constants(&self) -> Vec<(&'static str, f64)> {
        let mut c = vec![
            ("H", self.h as f64),
            ("W", self.w as f64),
            ("C4", (pad4(self.ci) / 4) as f64),
            ("HO", self.ho as f64),
            ("WO", self.wo as f64),
            ("KH", self.kh as f64),
            ("KW", self.kw as f64),
            ("STRIDE", self.stride as f64),
            ("PAD_T", self.pad_t as f64),
            ("PAD_L", self.pad_l as f64),
            ("CO", self.co as f64),
            ("ACT", self.act as u32 as f64),
            ("OUT_FRAME", self.out_frame as f64),
            ("OUT_OFFSET", self.out_offset as f64),
            ("OUT_PIX", self.out_pix as f64),
            ("SPLIT", self.split.min(self.co) as f64),
            ("OUT2_OFFSET", self.out2_offset as f64),
            ("OUT2_PIX", self.out2_pix as f64),
        ];
        match self.variant {
            Variant::RegisterBlocked { rm, cn } | Variant::SubgroupBlocked { rm, cn } => {
                c.extend([("RM", rm as f64), ("CN", cn as f64)])
            }
            Variant::Tiled => {
                let (tx, tk4) = self.tile();
                c.extend([("TX", tx as f64), ("TK4", tk4 as f64)])
            }
        }
        c
    }

    /// The shader of a layer with `variant`, storing whole vec4s where `vec4_store`
    /// ([`Conv2d::vec4_store`]; the subgroup kernel only).
    pub fn shader_of(variant: Variant, vec4_store: bool) -> Shader {
        match variant {
            Variant::SubgroupBlocked { .. } => Shader::Emitted(Emitted::Conv2dSg { v4: vec4_store }),
            Variant::RegisterBlocked { .. } => Shader::Emitted(Emitted::Conv2dRb),
            Variant::Tiled => (&CONV2D).into(),
        }
    }

    /// Whether every output vec4 (4 consecutive channels from a multiple of 4) lands on 4
    /// consecutive floats at a multiple of 4 in either region, so that the subgroup kernel can
    /// store it as one vec4 (conv2d_sg_v4; on lavapipe a store costs about the same
    /// whatever its width). True for the stem, the extras and the fused heads of the two-class
    /// models (both backbones); other layouts take the scalar stores of conv2d_sg.
    pub fn vec4_store(&self) -> bool {
        let whole = |v: u32| (v & 3) == 0; // a multiple of 4
        let second = self.split >= self.co || (whole(self.split) && whole(self.out2_offset) && whole(self.out2_pix));
        whole(self.co) && whole(self.out_frame) && whole(self.out_offset) && whole(self.out_pix) && second
    }

    /// The tiled kernel's workgroup tile, `(TX, TK4)` ([`gemm_tile`]).
    fn tile(&self) -> (u32, u32) {
        gemm_tile(self.ho * self.wo, pad4(self.co) / 4)
    }

    pub fn workgroups(&self) -> (u32, u32) {
        let co4 = pad4(self.co) / 4;
        match self.variant {
            Variant::Tiled => {
                let (tx, _) = self.tile();
                (ceil_div(self.ho * self.wo, 4 * (256 / tx)), ceil_div(co4, tx))
            }
            Variant::RegisterBlocked { rm, cn } => {
                (ceil_div(ceil_div(self.ho * self.wo, rm) * ceil_div(co4, cn), 64), 1)
            }
            // Subgroups of 8 lanes, each lane `rm` pixels.
            Variant::SubgroupBlocked { rm, cn } => {
                (ceil_div(8 * ceil_div(self.ho * self.wo, 8 * rm) * ceil_div(co4, cn), 64), 1)
            }
        }
    }
}
