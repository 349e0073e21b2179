//! Normalise + bilinear resize (`shaders/preprocess.wgsl`). The host side
//! ([`crate::preprocess`]) gathers the source pixels each output pixel reads.
//! Bindings: px [slot][OH][OW][4] (RGBA8 u32: the four source pixels of an output pixel), lam [slot][OH+OW] (f32), y [slot][OH][OW] (vec4).

use super::ceil_div;

#[derive(Debug, Clone, PartialEq)]
pub struct Preprocess {
    pub oh: u32,
    pub ow: u32,
    pub mean: [f32; 3],
    pub std: [f32; 3],
}

impl Preprocess {
    pub fn constants(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("OH", self.oh as f64),
            ("OW", self.ow as f64),
            ("MEAN_R", self.mean[0] as f64),
            ("MEAN_G", self.mean[1] as f64),
            ("MEAN_B", self.mean[2] as f64),
            ("STD_R", self.std[0] as f64),
            ("STD_G", self.std[1] as f64),
            ("STD_B", self.std[2] as f64),
        ]
    }

    pub fn workgroups(&self) -> (u32, u32) {
        (ceil_div(self.ow, 16), ceil_div(self.oh, 16))
    }
}
