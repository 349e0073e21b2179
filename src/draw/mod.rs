//! Pictures: text with a real font (DejaVu Sans, shipped in `src/draw/fonts/`, licence beside
//! it) rasterised by coverage, filled and outlined rectangles, thick lines, and the line chart
//! of `gated-ssd bench`. Used by the CLI and `examples/six_cam`.

pub mod chart;

pub use ab_glyph::FontRef;
use ab_glyph::{point, Font, PxScale, ScaleFont};
use image::{Rgb, RgbImage};

const FONT_REGULAR: &[u8] = include_bytes!("fonts/DejaVuSans.ttf");
const FONT_BOLD: &[u8] = include_bytes!("fonts/DejaVuSans-Bold.ttf");

/// The two shipped faces.
pub struct Fonts {
    pub regular: FontRef<'static>,
    pub bold: FontRef<'static>,
}

impl Fonts {
    pub fn load() -> Self {
        // The fonts are compiled in and known to parse (tested).
        Fonts {
            regular: FontRef::try_from_slice(FONT_REGULAR).expect("shipped font parses"),
            bold: FontRef::try_from_slice(FONT_BOLD).expect("shipped font parses"),
        }
    }
}

/// Width in px of `text` at `px`.
pub fn text_width(font: &FontRef, px: f32, text: &str) -> f32 {
    let f = font.as_scaled(PxScale::from(px));
    let mut w = 0.0;
    let mut prev = None;
    for ch in text.chars() {
        let g = f.glyph_id(ch);
        if let Some(p) = prev {
            w += f.kern(p, g);
        }
        w += f.h_advance(g);
        prev = Some(g);
    }
    w
}

/// Draw `text` with its top-left at (x, y), blending by glyph coverage.
pub fn draw_text(img: &mut RgbImage, font: &FontRef, px: f32, x: f32, y: f32, color: Rgb<u8>, text: &str) {
    let f = font.as_scaled(PxScale::from(px));
    let base = y + f.ascent();
    let mut caret = x;
    let mut prev = None;
    let (w, h) = img.dimensions();
    for ch in text.chars() {
        let id = f.glyph_id(ch);
        if let Some(p) = prev {
            caret += f.kern(p, id);
        }
        let glyph = id.with_scale_and_position(PxScale::from(px), point(caret, base));
        caret += f.h_advance(id);
        prev = Some(id);
        if let Some(outline) = font.outline_glyph(glyph) {
            let b = outline.px_bounds();
            outline.draw(|gx, gy, cov| {
                let (px_, py_) = (b.min.x as i32 + gx as i32, b.min.y as i32 + gy as i32);
                if px_ >= 0 && py_ >= 0 && (px_ as u32) < w && (py_ as u32) < h {
                    blend(img.get_pixel_mut(px_ as u32, py_ as u32), color, cov.min(1.0));
                }
            });
        }
    }
}

/// Mix `c` into `p` with weight `a`.
pub fn blend(p: &mut Rgb<u8>, c: Rgb<u8>, a: f32) {
    for k in 0..3 {
        p.0[k] = (p.0[k] as f32 * (1.0 - a) + c.0[k] as f32 * a).round() as u8;
    }
}

/// Fill [x0, x1) x [y0, y1), clipped; `alpha` 1 paints, less blends.
pub fn fill(img: &mut RgbImage, x0: i64, y0: i64, x1: i64, y1: i64, c: Rgb<u8>, alpha: f32) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    for y in y0.max(0)..y1.min(h) {
        for x in x0.max(0)..x1.min(w) {
            let p = img.get_pixel_mut(x as u32, y as u32);
            if alpha >= 1.0 {
                *p = c;
            } else {
                blend(p, c, alpha);
            }
        }
    }
}

/// A rectangle's border `t` px wide, inside [x0, x1] x [y0, y1] (inclusive).
pub fn frame_rect(img: &mut RgbImage, r: [i64; 4], t: i64, c: Rgb<u8>) {
    let [x0, y0, x1, y1] = r;
    fill(img, x0, y0, x1 + 1, y0 + t, c, 1.0);
    fill(img, x0, y1 - t + 1, x1 + 1, y1 + 1, c, 1.0);
    fill(img, x0, y0, x0 + t, y1 + 1, c, 1.0);
    fill(img, x1 - t + 1, y0, x1 + 1, y1 + 1, c, 1.0);
}

/// A line `width` px thick from (x0, y0) to (x1, y1), as a row of filled squares.
pub fn line(img: &mut RgbImage, (x0, y0): (f32, f32), (x1, y1): (f32, f32), width: f32, c: Rgb<u8>) {
    let steps = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
    let r = width / 2.0;
    for i in 0..=steps {
        let t = i as f32 / steps as f32;
        let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
        fill(
            img,
            (x - r).round() as i64,
            (y - r).round() as i64,
            (x + r).round() as i64,
            (y + r).round() as i64,
            c,
            1.0,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fonts_parse_and_text_has_width() {
        let f = Fonts::load();
        assert!(text_width(&f.regular, 20.0, "gated-ssd") > 50.0);
        assert!(text_width(&f.bold, 20.0, "") == 0.0);
    }

    #[test]
    fn text_and_lines_paint_pixels_inside_the_image_only() {
        let f = Fonts::load();
        let mut img = RgbImage::from_pixel(40, 20, Rgb([255, 255, 255]));
        draw_text(&mut img, &f.regular, 16.0, -5.0, 0.0, Rgb([0, 0, 0]), "WWWWWWWW");
        line(&mut img, (-10.0, 10.0), (100.0, 10.0), 2.0, Rgb([255, 0, 0]));
        assert!(img.pixels().any(|p| p.0 == [0, 0, 0]));
        assert_eq!(img.get_pixel(20, 10).0, [255, 0, 0]);
    }
}
