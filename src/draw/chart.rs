//! A small line chart (series of (x, y) points with markers, axes, ticks, legend), enough for
//! the benchmark's "gain vs number of frames with people" figure.

use image::{Rgb, RgbImage};

use super::{draw_text, fill, line, text_width, Fonts};

pub struct Series {
    pub label: String,
    pub color: [u8; 3],
    pub points: Vec<(f64, f64)>,
    /// Dashed line for reference series (e.g. published figures).
    pub dashed: bool,
}

pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
}

fn nice_step(span: f64) -> f64 {
    let raw = span / 6.0;
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    mag * if f < 1.5 {
        1.0
    } else if f < 3.5 {
        2.0
    } else if f < 7.5 {
        5.0
    } else {
        10.0
    }
}

impl Chart {
    /// Render at `w` x `h` px.
    pub fn render(&self, w: u32, h: u32) -> RgbImage {
        let fonts = Fonts::load();
        let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
        let (ink, grid) = (Rgb([30, 30, 30]), Rgb([225, 225, 225]));
        let px = (h as f32 / 32.0).clamp(11.0, 22.0);
        let (l, r, t, b) = (px * 5.0, px * 1.5, px * 3.0, px * 3.5);
        let (pw, ph) = (w as f32 - l - r, h as f32 - t - b);
        let pts = self.series.iter().flat_map(|s| s.points.iter());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(x, y) in pts {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
        if x0 > x1 {
            (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
        }
        y0 = y0.min(0.0);
        y1 = y1.max(0.0);
        let ystep = nice_step((y1 - y0).max(1e-9));
        y0 = (y0 / ystep).floor() * ystep;
        y1 = (y1 / ystep).ceil() * ystep;
        let sx = |x: f64| l + ((x - x0) / (x1 - x0).max(1e-9)) as f32 * pw;
        let sy = |y: f64| t + ((y1 - y) / (y1 - y0).max(1e-9)) as f32 * ph;
        // Grid and ticks.
        let mut y = y0;
        while y <= y1 + 1e-9 {
            let yy = sy(y);
            line(&mut img, (l, yy), (l + pw, yy), 1.0, if y.abs() < 1e-9 { ink } else { grid });
            let label = format!("{y:+.0}");
            let tw = text_width(&fonts.regular, px * 0.8, &label);
            draw_text(&mut img, &fonts.regular, px * 0.8, l - tw - px * 0.4, yy - px * 0.5, ink, &label);
            y += ystep;
        }
        let xstep = nice_step(x1 - x0).max(1.0);
        let mut x = x0;
        while x <= x1 + 1e-9 {
            let xx = sx(x);
            line(&mut img, (xx, t + ph), (xx, t + ph + px * 0.3), 1.0, ink);
            let label = format!("{x:.0}");
            let tw = text_width(&fonts.regular, px * 0.8, &label);
            draw_text(&mut img, &fonts.regular, px * 0.8, xx - tw / 2.0, t + ph + px * 0.4, ink, &label);
            x += xstep;
        }
        line(&mut img, (l, t), (l, t + ph), 1.5, ink);
        line(&mut img, (l, t + ph), (l + pw, t + ph), 1.5, ink);
        // Series.
        for s in &self.series {
            let c = Rgb(s.color);
            for win in s.points.windows(2) {
                let (a, bb) = ((sx(win[0].0), sy(win[0].1)), (sx(win[1].0), sy(win[1].1)));
                if s.dashed {
                    for i in 0..10 {
                        if i % 2 == 0 {
                            let f = |k: f32| (a.0 + (bb.0 - a.0) * k, a.1 + (bb.1 - a.1) * k);
                            line(&mut img, f(i as f32 / 10.0), f((i + 1) as f32 / 10.0), 2.0, c);
                        }
                    }
                } else {
                    line(&mut img, a, bb, 2.5, c);
                }
            }
            for &(x, y) in &s.points {
                let (xx, yy) = (sx(x), sy(y));
                let m = px * 0.3;
                fill(&mut img, (xx - m) as i64, (yy - m) as i64, (xx + m) as i64, (yy + m) as i64, c, 1.0);
            }
        }
        // Title, axis labels, legend.
        let tw = text_width(&fonts.bold, px * 1.1, &self.title);
        draw_text(&mut img, &fonts.bold, px * 1.1, (w as f32 - tw) / 2.0, px * 0.6, ink, &self.title);
        let tw = text_width(&fonts.regular, px * 0.9, &self.x_label);
        draw_text(&mut img, &fonts.regular, px * 0.9, l + (pw - tw) / 2.0, h as f32 - px * 1.6, ink, &self.x_label);
        draw_text(&mut img, &fonts.regular, px * 0.9, px * 0.3, t - px * 1.6, ink, &self.y_label);
        // Legend in the lower right corner of the plot.
        let mut ly = t + ph - px * (0.5 + 1.3 * self.series.len() as f32);
        for s in &self.series {
            let lw = text_width(&fonts.regular, px * 0.8, &s.label);
            let lx = l + pw - lw - px * 2.5;
            fill(
                &mut img,
                (lx - px * 0.3) as i64,
                (ly - px * 0.1) as i64,
                (l + pw - px * 0.2) as i64,
                (ly + px * 1.1) as i64,
                Rgb([255, 255, 255]),
                0.85,
            );
            line(&mut img, (lx + lw + px * 0.5, ly + px * 0.5), (lx + lw + px * 1.8, ly + px * 0.5), 2.5, Rgb(s.color));
            draw_text(&mut img, &fonts.regular, px * 0.8, lx, ly, ink, &s.label);
            ly += px * 1.3;
        }
        img
    }
}
