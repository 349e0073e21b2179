//! Global average pool per frame (`shaders/pool_mean.wgsl`). Bindings: x, frames, y [slot][C4].

use super::{ceil_div, pad4};

#[derive(Debug, Clone, PartialEq)]
pub struct PoolMean {
    /// Pixels per frame.
    pub hw: u32,
    /// Channels (padded to 4 in the buffers).
    pub c: u32,
}

impl PoolMean {
    /// vec4 channels per workgroup: as many as there are, up to 64; the rest of the 256
    /// threads split the pixels.
    fn tc(&self) -> u32 {
        (pad4(self.c) / 4).next_power_of_two().clamp(1, 64)
    }

    pub fn constants(&self) -> Vec<(&'static str, f64)> {
        let tc = self.tc();
        vec![("HW", self.hw as f64), ("C4", (pad4(self.c) / 4) as f64), ("TC", tc as f64), ("TR", (256 / tc) as f64)]
    }

    pub fn workgroups(&self) -> (u32, u32) {
        (ceil_div(pad4(self.c) / 4, self.tc()), 1)
    }
}
