//! Global average pool per frame (`shaders/pool_mean.wgsl`, or `shaders/pool_mean_sg.wgsl`
//! where the device has subgroups), over one or more pixel ranges. Bindings: x, frames,
//! y [slot][parts][C4].

use super::{ceil_div, pad4};

#[derive(Debug, Clone, PartialEq)]
pub struct PoolMean {
    /// Pixels per frame.
    pub hw: u32,
    /// Channels (padded to 4 in the buffers).
    pub c: u32,
    /// Reduce with subgroup operations (`pool_mean_sg.wgsl`: a subgroup per channel vec4, its
    /// lanes over the pixels, `subgroupAdd`); otherwise the workgroup-memory tree of
    /// `pool_mean.wgsl`. Needs the `subgroups` device feature.
    pub subgroups: bool,
    /// Pixel ranges, one row of workgroups each: the output holds `parts` partial means per
    /// slot (`y [slot][parts][C4]`), which the consumer ([`super::Linear::parts`]) adds.
    pub parts: u32,
}

impl PoolMean {
    /// Channel vec4s per pixel.
    fn c4(&self) -> u32 {
        pad4(self.c) / 4
    }

    /// vec4 channels per workgroup of the workgroup reduction: as many as there are, up to
    /// 64; the rest of the 256 threads split the pixels.
    fn tc(&self) -> u32 {
        self.c4().next_power_of_two().clamp(1, 64)
    }

    pub fn constants(&self) -> Vec<(&'static str, f64)> {
        let c4 = self.c4() as f64;
        if self.subgroups {
            return vec![("HW", self.hw as f64), ("C4", c4), ("PARTS", self.parts as f64)];
        }
        let tc = self.tc();
        let parts = self.parts as f64;
        vec![("HW", self.hw as f64), ("C4", c4), ("TC", tc as f64), ("TR", (256 / tc) as f64), ("PARTS", parts)]
    }

    pub fn workgroups(&self) -> (u32, u32) {
        if self.subgroups {
            // Up to 32 channel vec4s per workgroup: 4 per subgroup of 8 lanes (lavapipe), more
            // on wider subgroups, in the shader's grid-stride loop (so the tests run it).
            return (ceil_div(self.c4(), 32), self.parts);
        }
        (ceil_div(self.c4(), self.tc()), self.parts)
    }
}
