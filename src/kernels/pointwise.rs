//! 1x1 convolution as a tiled GEMM (`shaders/pointwise.wgsl`), with bias, activation, an
//! optional per-(frame, input channel) scale (fused squeeze-excitation) and an optional
//! residual add. Bindings: x, w [Cin4*4][Cout4] (vec4), bias, scale, residual, frames, y.

use super::{ceil_div, pad4, Act, Variant};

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
}

impl Pointwise {
    /// Workgroup tile width in vec4 columns, chosen so narrow layers do not idle threads.
    fn tx(&self) -> u32 {
        match pad4(self.n) / 4 {
            0..=4 => 4,
            5..=8 => 8,
            _ => 16,
        }
    }

    fn tk4(&self) -> u32 {
        if self.tx() == 4 {
            2
        } else {
            4
        }
    }

    pub fn constants(&self) -> Vec<(&'static str, f64)> {
        let mut c = vec![
            ("M", self.m as f64),
            ("K4", (pad4(self.k) / 4) as f64),
            ("N4", (pad4(self.n) / 4) as f64),
            ("ACT", self.act as u32 as f64),
            ("HAS_SCALE", self.scale as u32 as f64),
            ("HAS_RES", self.residual as u32 as f64),
        ];
        match self.variant {
            Variant::Tiled => c.extend([("TX", self.tx() as f64), ("TK4", self.tk4() as f64)]),
            Variant::RegisterBlocked { rm, cn } | Variant::SubgroupBlocked { rm, cn } => {
                c.extend([("RM", rm as f64), ("CN", cn as f64)])
            }
        }
        c
    }

    pub fn workgroups(&self) -> (u32, u32) {
        match self.variant {
            Variant::Tiled => {
                let tm = 4 * (256 / self.tx());
                (ceil_div(self.m, tm), ceil_div(pad4(self.n) / 4, self.tx()))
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
