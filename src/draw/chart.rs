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

/// The plot area in pixels and the data range it shows.
struct Plot {
    px: f32,
    l: f32,
    t: f32,
    pw: f32,
    ph: f32,
    x: (f64, f64),
    y: (f64, f64),
    ystep: f64,
}

impl Plot {
    fn sx(&self, x: f64) -> f32 {
        self.l + ((x - self.x.0) / (self.x.1 - self.x.0).max(1e-9)) as f32 * self.pw
    }
    fn sy(&self, y: f64) -> f32 {
        self.t + ((self.y.1 - y) / (self.y.1 - self.y.0).max(1e-9)) as f32 * self.ph
    }
}

const INK: Rgb<u8> = Rgb([30, 30, 30]);

impl Chart {
    /// Render at `w` x `h` px.
    pub fn render(&self, w: u32, h: u32) -> RgbImage {
        let fonts = Fonts::load();
        let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
        let plot = self.plot(w, h);
        draw_axes(&mut img, &fonts, &plot);
        for s in &self.series {
            draw_series(&mut img, &plot, s);
        }
        self.draw_labels(&mut img, &fonts, &plot, (w, h));
        img
    }

    /// The plot area of a `w` x `h` image, over the range of the finite points (0 included
    /// on y, rounded out to whole ticks).
    fn plot(&self, w: u32, h: u32) -> Plot {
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
        Plot { px, l, t, pw, ph, x: (x0, x1), y: (y0, y1), ystep }
    }

    /// Title, axis labels and the legend (in the lower right corner of the plot).
    fn draw_labels(&self, img: &mut RgbImage, fonts: &Fonts, p: &Plot, (w, h): (u32, u32)) {
        let (px, l, t, pw, ph) = (p.px, p.l, p.t, p.pw, p.ph);
        let tw = text_width(&fonts.bold, px * 1.1, &self.title);
        draw_text(img, &fonts.bold, px * 1.1, (w as f32 - tw) / 2.0, px * 0.6, INK, &self.title);
        let tw = text_width(&fonts.regular, px * 0.9, &self.x_label);
        draw_text(img, &fonts.regular, px * 0.9, l + (pw - tw) / 2.0, h as f32 - px * 1.6, INK, &self.x_label);
        draw_text(img, &fonts.regular, px * 0.9, px * 0.3, t - px * 1.6, INK, &self.y_label);
        let mut ly = t + ph - px * (0.5 + 1.3 * self.series.len() as f32);
        for s in &self.series {
            let lw = text_width(&fonts.regular, px * 0.8, &s.label);
            let lx = l + pw - lw - px * 2.5;
            fill(
                img,
                (lx - px * 0.3) as i64,
                (ly - px * 0.1) as i64,
                (l + pw - px * 0.2) as i64,
                (ly + px * 1.1) as i64,
                Rgb([255, 255, 255]),
                0.85,
            );
            line(img, (lx + lw + px * 0.5, ly + px * 0.5), (lx + lw + px * 1.8, ly + px * 0.5), 2.5, Rgb(s.color));
            draw_text(img, &fonts.regular, px * 0.8, lx, ly, INK, &s.label);
            ly += px * 1.3;
        }
    }
}

/// Grid lines with y ticks, x ticks, and the two axes.
fn draw_axes(img: &mut RgbImage, fonts: &Fonts, p: &Plot) {
    let (px, l, t, pw, ph) = (p.px, p.l, p.t, p.pw, p.ph);
    let grid = Rgb([225, 225, 225]);
    let mut y = p.y.0;
    while y <= p.y.1 + 1e-9 {
        let yy = p.sy(y);
        line(img, (l, yy), (l + pw, yy), 1.0, if y.abs() < 1e-9 { INK } else { grid });
        let label = format!("{y:+.0}");
        let tw = text_width(&fonts.regular, px * 0.8, &label);
        draw_text(img, &fonts.regular, px * 0.8, l - tw - px * 0.4, yy - px * 0.5, INK, &label);
        y += p.ystep;
    }
    let xstep = nice_step(p.x.1 - p.x.0).max(1.0);
    let mut x = p.x.0;
    while x <= p.x.1 + 1e-9 {
        let xx = p.sx(x);
        line(img, (xx, t + ph), (xx, t + ph + px * 0.3), 1.0, INK);
        let label = format!("{x:.0}");
        let tw = text_width(&fonts.regular, px * 0.8, &label);
        draw_text(img, &fonts.regular, px * 0.8, xx - tw / 2.0, t + ph + px * 0.4, INK, &label);
        x += xstep;
    }
    line(img, (l, t), (l, t + ph), 1.5, INK);
    line(img, (l, t + ph), (l + pw, t + ph), 1.5, INK);
}

/// One series: its line (dashed in 10 pieces per segment, or solid) and a square marker per
/// point.
fn draw_series(img: &mut RgbImage, p: &Plot, s: &Series) {
    let c = Rgb(s.color);
    for win in s.points.windows(2) {
        let (a, bb) = ((p.sx(win[0].0), p.sy(win[0].1)), (p.sx(win[1].0), p.sy(win[1].1)));
        if s.dashed {
            for i in 0..10 {
                if i % 2 == 0 {
                    let f = |k: f32| (a.0 + (bb.0 - a.0) * k, a.1 + (bb.1 - a.1) * k);
                    line(img, f(i as f32 / 10.0), f((i + 1) as f32 / 10.0), 2.0, c);
                }
            }
        } else {
            line(img, a, bb, 2.5, c);
        }
    }
    for &(x, y) in &s.points {
        let (xx, yy) = (p.sx(x), p.sy(y));
        let m = p.px * 0.3;
        fill(img, (xx - m) as i64, (yy - m) as i64, (xx + m) as i64, (yy + m) as i64, c, 1.0);
    }
}
