//! Fully connected layer on per-frame vectors (`shaders/linear.wgsl`): squeeze-excitation
//! fc1/fc2 and the gate's classifier. Bindings: x [slot][I4] (vec4), w [O][I4] (vec4),
//! bias [O] (f32), y [slot][pad4(O)] (f32); x may hold several vectors per slot, added as they
//! are read (a pool's parts).

use super::{ceil_div, pad4, Act};

#[derive(Debug, Clone, PartialEq)]
pub struct Linear {
    pub i: u32,
    pub o: u32,
    pub act: Act,
    /// Input vectors per slot, summed as they are read: the parts of the pool that feeds the
    /// layer ([`super::PoolMean::parts`]), else 1.
    pub parts: u32,
}

impl Linear {
    pub fn constants(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("I4", (pad4(self.i) / 4) as f64),
            ("O", self.o as f64),
            ("OUT_STRIDE", pad4(self.o) as f64),
            ("ACT", self.act as u32 as f64),
            ("PARTS", self.parts as f64),
        ]
    }

    pub fn workgroups(&self) -> (u32, u32) {
        (ceil_div(pad4(self.o), 8), 1)
    }
}
