//! Host side of preprocessing: for each output row and column of the 300x300 network input,
//! the two source rows/columns bilinear interpolation reads and the weight of the second,
//! exactly as `torch.nn.functional.interpolate(mode="bilinear", align_corners=False)`
//! computes them (float32 arithmetic). The host gathers those pixels (four per output pixel,
//! whatever the image size); `shaders/preprocess.wgsl` normalises and interpolates.

use image::{DynamicImage, GenericImageView, ImageBuffer, Pixel};

/// Source indices and weight for one output coordinate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tap {
    pub i0: u32,
    pub i1: u32,
    /// Weight of `i1` (PyTorch's `lambda1`); `i0` gets `1 - lambda1`.
    pub lambda1: f32,
}

/// PyTorch's `compute_source_index_and_lambda` for one axis.
pub fn axis_taps(input: u32, output: u32) -> Vec<Tap> {
    (0..output)
        .map(|o| {
            if input == output {
                return Tap { i0: o, i1: o, lambda1: 0.0 };
            }
            let scale = input as f32 / output as f32;
            let src = (scale * (o as f32 + 0.5) - 0.5).max(0.0);
            let i0 = (src.floor() as u32).min(input - 1);
            let lambda1 = (src - i0 as f32).clamp(0.0, 1.0);
            let i1 = if i0 < input - 1 { i0 + 1 } else { i0 };
            Tap { i0, i1, lambda1 }
        })
        .collect()
}

/// An image the detector can read: its size and RGB at a pixel. Alpha is dropped and gray is
/// replicated, as PIL's `convert("RGB")` does.
pub trait FrameSource {
    fn dimensions(&self) -> (u32, u32);
    /// RGB packed as `r | g << 8 | b << 16`.
    fn rgb(&self, x: u32, y: u32) -> u32;
    /// `out[i] = self.rgb(xs[i], y)`. The gather reads four source pixels per network input
    /// pixel (2.16 M for a batch of six), so sources backed by an interleaved RGB8 / RGBA8
    /// buffer read the row directly instead of a call per pixel.
    fn rgb_row(&self, y: u32, xs: &[u32], out: &mut [u32]) {
        per_pixel_row(self, y, xs, out)
    }
}

/// [`FrameSource::rgb_row`] by one `rgb` call per pixel: the default, and what the sources
/// with a fast path fall back to for other pixel formats.
fn per_pixel_row<S: FrameSource + ?Sized>(src: &S, y: u32, xs: &[u32], out: &mut [u32]) {
    for (o, &x) in out.iter_mut().zip(xs) {
        *o = src.rgb(x, y);
    }
}

fn pack(p: [u8; 3]) -> u32 {
    p[0] as u32 | (p[1] as u32) << 8 | (p[2] as u32) << 16
}

/// [`FrameSource::rgb_row`] of an interleaved 8-bit buffer, `stride` bytes per pixel with R, G
/// and B first.
fn interleaved_row(raw: &[u8], width: u32, stride: usize, y: u32, xs: &[u32], out: &mut [u32]) {
    let line = width as usize * stride;
    let row = &raw[y as usize * line..][..line];
    for (o, &x) in out.iter_mut().zip(xs) {
        let p = &row[x as usize * stride..][..3];
        *o = pack([p[0], p[1], p[2]]);
    }
}

impl FrameSource for DynamicImage {
    fn dimensions(&self) -> (u32, u32) {
        GenericImageView::dimensions(self)
    }
    fn rgb(&self, x: u32, y: u32) -> u32 {
        match self {
            DynamicImage::ImageRgb8(b) => pack(b.get_pixel(x, y).0),
            DynamicImage::ImageLuma8(b) => pack([b.get_pixel(x, y).0[0]; 3]),
            _ => {
                let p = self.get_pixel(x, y).0;
                pack([p[0], p[1], p[2]])
            }
        }
    }
    fn rgb_row(&self, y: u32, xs: &[u32], out: &mut [u32]) {
        match self {
            DynamicImage::ImageRgb8(b) => interleaved_row(b.as_raw(), b.width(), 3, y, xs, out),
            DynamicImage::ImageRgba8(b) => interleaved_row(b.as_raw(), b.width(), 4, y, xs, out),
            _ => per_pixel_row(self, y, xs, out),
        }
    }
}

impl<P, C> FrameSource for ImageBuffer<P, C>
where
    P: Pixel<Subpixel = u8> + 'static,
    C: std::ops::Deref<Target = [u8]>,
{
    fn dimensions(&self) -> (u32, u32) {
        ImageBuffer::dimensions(self)
    }
    fn rgb(&self, x: u32, y: u32) -> u32 {
        pack(self.get_pixel(x, y).to_rgb().0)
    }
    fn rgb_row(&self, y: u32, xs: &[u32], out: &mut [u32]) {
        // The image crate's own RGB8 / RGBA8 pixels only: `Pixel` is open to other types,
        // whose layout or `to_rgb` may differ.
        use std::any::TypeId;
        let p = TypeId::of::<P>();
        if p == TypeId::of::<image::Rgb<u8>>() {
            interleaved_row(self.as_raw(), self.width(), 3, y, xs, out)
        } else if p == TypeId::of::<image::Rgba<u8>>() {
            interleaved_row(self.as_raw(), self.width(), 4, y, xs, out)
        } else {
            per_pixel_row(self, y, xs, out)
        }
    }
}

impl<T: FrameSource + ?Sized> FrameSource for &T {
    fn dimensions(&self) -> (u32, u32) {
        (**self).dimensions()
    }
    fn rgb(&self, x: u32, y: u32) -> u32 {
        (**self).rgb(x, y)
    }
    fn rgb_row(&self, y: u32, xs: &[u32], out: &mut [u32]) {
        (**self).rgb_row(y, xs, out)
    }
}

/// Fill one frame slot: `pixels` `[out][out][4]` (the four source pixels of each output pixel,
/// rows then columns: (r0, c0), (r0, c1), (r1, c0), (r1, c1)) and `lambdas` (out rows, then out
/// columns).
pub fn gather(img: &dyn FrameSource, out: u32, pixels: &mut [u32], lambdas: &mut [f32]) {
    let (w, h) = img.dimensions();
    let rows = axis_taps(h, out);
    let cols = axis_taps(w, out);
    // Each output row reads two source rows at the same 2 * out columns.
    let xs: Vec<u32> = cols.iter().flat_map(|c| [c.i0, c.i1]).collect();
    let (mut top, mut bottom) = (vec![0; xs.len()], vec![0; xs.len()]);
    let line = 4 * out as usize;
    for (oy, r) in rows.iter().enumerate() {
        img.rgb_row(r.i0, &xs, &mut top);
        img.rgb_row(r.i1, &xs, &mut bottom);
        let dst = &mut pixels[oy * line..(oy + 1) * line];
        for (ox, d) in dst.chunks_exact_mut(4).enumerate() {
            d.copy_from_slice(&[top[2 * ox], top[2 * ox + 1], bottom[2 * ox], bottom[2 * ox + 1]]);
        }
    }
    for (i, t) in rows.iter().chain(cols.iter()).enumerate() {
        lambdas[i] = t.lambda1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_size_copies() {
        let t = axis_taps(300, 300);
        assert!(t.iter().enumerate().all(|(i, t)| t.i0 == i as u32 && t.lambda1 == 0.0));
    }

    #[test]
    fn downscale_matches_pytorch_formula() {
        // 640 -> 300: scale 2.1333; output 0 reads src 0.5667 -> i0 0, lambda 0.5667.
        let t = axis_taps(640, 300);
        assert_eq!((t[0].i0, t[0].i1), (0, 1));
        assert!((t[0].lambda1 - 0.566_666_7).abs() < 1e-6);
        let last = t[299];
        assert_eq!((last.i0, last.i1), (638, 639));
    }

    /// An image whose "RGB" is its coordinates, to see which source pixel lands where.
    struct Coords(u32, u32);
    impl FrameSource for Coords {
        fn dimensions(&self) -> (u32, u32) {
            (self.0, self.1)
        }
        fn rgb(&self, x: u32, y: u32) -> u32 {
            y << 12 | x
        }
    }

    #[test]
    fn gather_puts_each_output_pixels_four_sources_side_by_side() {
        let (out, img) = (5u32, Coords(11, 7));
        let (rows, cols) = (axis_taps(7, out), axis_taps(11, out));
        let mut px = vec![0; 4 * (out * out) as usize];
        let mut lam = vec![0.0; 2 * out as usize];
        gather(&img, out, &mut px, &mut lam);
        for (oy, r) in rows.iter().enumerate() {
            for (ox, c) in cols.iter().enumerate() {
                let want = [(c.i0, r.i0), (c.i1, r.i0), (c.i0, r.i1), (c.i1, r.i1)].map(|(x, y)| y << 12 | x);
                let at = 4 * (oy * out as usize + ox);
                assert_eq!(px[at..at + 4], want, "output pixel ({oy}, {ox})");
            }
        }
        let want_lam: Vec<f32> = rows.iter().chain(cols.iter()).map(|t| t.lambda1).collect();
        assert_eq!(lam, want_lam);
    }

    /// The row reads of every source type give what the per-pixel `rgb` gives (which goes
    /// through `image`'s own pixel access).
    #[test]
    fn row_reads_match_per_pixel_reads() {
        let rgb = image::RgbImage::from_fn(13, 5, |x, y| image::Rgb([x as u8 * 7, y as u8 * 31, (x + y) as u8]));
        let rgba = image::RgbaImage::from_fn(13, 5, |x, y| image::Rgba([x as u8, y as u8 * 3, 200, (x * y) as u8]));
        let luma = image::GrayImage::from_fn(13, 5, |x, y| image::Luma([(x * 11 + y) as u8]));
        // A buffer over a container longer than its pixels (allowed by `from_raw`).
        let mut raw = rgb.as_raw().clone();
        raw.extend([1, 2, 3, 4, 5]);
        let longer = image::RgbImage::from_raw(13, 5, raw).unwrap();
        let sources: Vec<Box<dyn FrameSource>> = vec![
            Box::new(longer),
            Box::new(rgb.clone()),
            Box::new(rgba.clone()),
            Box::new(luma.clone()),
            Box::new(DynamicImage::ImageRgb8(rgb)),
            Box::new(DynamicImage::ImageRgba8(rgba)),
            Box::new(DynamicImage::ImageLuma8(luma)),
        ];
        let xs = [0, 12, 3, 3, 7];
        for (i, src) in sources.iter().enumerate() {
            for y in 0..5 {
                let mut out = [0; 5];
                src.rgb_row(y, &xs, &mut out);
                assert_eq!(out, xs.map(|x| src.rgb(x, y)), "source {i}, row {y}");
            }
        }
    }

    #[test]
    fn upscale_clamps_at_both_edges() {
        let t = axis_taps(2, 300);
        assert_eq!((t[0].i0, t[0].i1, t[0].lambda1), (0, 1, 0.0));
        assert_eq!((t[299].i0, t[299].i1), (1, 1));
        let one = axis_taps(1, 300);
        assert!(one.iter().all(|t| t.i0 == 0 && t.i1 == 0));
    }
}
