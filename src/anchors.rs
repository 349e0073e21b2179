//! torchvision's `DefaultBoxGenerator` for SSD300: 8732 anchors as (x1, y1, x2, y2) in input
//! pixels, in the heads' order (level, y, x, anchor), with float32 arithmetic as torchvision.

use crate::arch::{anchors_per_location, ASPECT_RATIOS, INPUT_SIZE, SCALES, STEPS};

/// Anchors for feature maps of the given sizes (one per level, square).
pub fn default_boxes(grid: &[u32]) -> Vec<[f32; 4]> {
    let size = INPUT_SIZE as f32;
    let mut out = Vec::new();
    for (k, &f) in grid.iter().enumerate() {
        // Width/height pairs: s_k, sqrt(s_k s_k+1), then (s_k sqrt(ar), s_k / sqrt(ar)) both ways.
        let s_k = SCALES[k];
        let s_prime = (SCALES[k] * SCALES[k + 1]).sqrt();
        let mut wh: Vec<[f32; 2]> = vec![[s_k as f32, s_k as f32], [s_prime as f32, s_prime as f32]];
        for ar in ASPECT_RATIOS[k] {
            let sq = ar.sqrt();
            let (w, h) = ((s_k * sq) as f32, (s_k / sq) as f32);
            wh.push([w, h]);
            wh.push([h, w]);
        }
        debug_assert_eq!(wh.len() as u32, anchors_per_location(k));
        let f_k = (INPUT_SIZE as f64 / STEPS[k]) as f32;
        for y in 0..f {
            let cy = (y as f32 + 0.5) / f_k;
            for x in 0..f {
                let cx = (x as f32 + 0.5) / f_k;
                for p in &wh {
                    let (w, h) = (p[0].clamp(0.0, 1.0), p[1].clamp(0.0, 1.0));
                    out.push([
                        (cx - 0.5 * w) * size,
                        (cy - 0.5 * h) * size,
                        (cx + 0.5 * w) * size,
                        (cy + 0.5 * h) * size,
                    ]);
                }
            }
        }
    }
    out
}

/// The SSD300 feature-map sizes of this model.
pub const GRID: [u32; 6] = [38, 19, 10, 5, 3, 1];

#[cfg(test)]
mod tests {
    #[test]
    fn count_is_8732() {
        assert_eq!(super::default_boxes(&super::GRID).len(), 8732);
    }
}
