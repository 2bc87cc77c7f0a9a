//! Training curves as a PNG: one panel per curve, stacked, each with its title, the y range
//! printed at its corners and the x range (e.g. policy steps) under the last panel.

use super::font;
use super::render::Image;
use anyhow::{ensure, Result};

const PANEL_W: u32 = 640;
const PANEL_H: u32 = 150;
const MARGIN: u32 = 12;
const TEXT_H: u32 = 9;
const BACKGROUND: [u8; 3] = [250, 250, 250];
const AXIS: [u8; 3] = [120, 120, 120];
const LINE: [u8; 3] = [30, 90, 200];
const TEXT: [u8; 3] = [20, 20, 20];

/// One curve: a title and (x, y) points in x order.
pub struct Curve<'a> {
    pub title: &'a str,
    pub points: Vec<(f64, f64)>,
}

/// Plots `curves` as stacked panels sharing the x axis named `x_label`.
pub fn plot_curves(curves: &[Curve], x_label: &str) -> Result<Image> {
    ensure!(!curves.is_empty(), "nothing to plot");
    let height = curves.len() as u32 * (PANEL_H + MARGIN) + MARGIN + TEXT_H + MARGIN;
    let width = PANEL_W + 2 * MARGIN;
    let mut img = Image { width, height, rgb: BACKGROUND.iter().copied().cycle().take((width * height * 3) as usize).collect() };
    let finite: Vec<(f64, f64)> = curves.iter().flat_map(|c| c.points.iter().copied()).filter(|p| p.0.is_finite()).collect();
    let (x0, x1) = range(finite.iter().map(|p| p.0));
    for (k, c) in curves.iter().enumerate() {
        let top = MARGIN + k as u32 * (PANEL_H + MARGIN);
        let pts: Vec<(f64, f64)> = c.points.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
        let (y0, y1) = range(pts.iter().map(|p| p.1));
        let plot_top = top + TEXT_H + 2;
        let plot_h = PANEL_H - TEXT_H - 2;
        let to_px = |(x, y): (f64, f64)| -> (i64, i64) {
            let u = MARGIN as f64 + (x - x0) / (x1 - x0) * (PANEL_W - 1) as f64;
            let v = (plot_top + plot_h - 1) as f64 - (y - y0) / (y1 - y0) * (plot_h - 1) as f64;
            (u.round() as i64, v.round() as i64)
        };
        line(&mut img, (MARGIN as i64, (plot_top + plot_h - 1) as i64), ((MARGIN + PANEL_W - 1) as i64, (plot_top + plot_h - 1) as i64), AXIS);
        line(&mut img, (MARGIN as i64, plot_top as i64), (MARGIN as i64, (plot_top + plot_h - 1) as i64), AXIS);
        for w in pts.windows(2) {
            line(&mut img, to_px(w[0]), to_px(w[1]), LINE);
        }
        if let [only] = pts[..] {
            line(&mut img, to_px(only), to_px(only), LINE);
        }
        text(&mut img, MARGIN, top, &format!("{}  [{} .. {}]", c.title, short(y0), short(y1)));
    }
    let bottom = height - MARGIN - TEXT_H;
    text(&mut img, MARGIN, bottom, &format!("{x_label}: {} .. {}", short(x0), short(x1)));
    Ok(img)
}

/// (min, max) with a non-empty span.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 { (lo - 0.5, hi + 0.5) } else { (lo, hi) }
}

fn short(v: f64) -> String {
    if v.abs() >= 1e4 || (v != 0.0 && v.abs() < 1e-2) { format!("{v:.2e}") } else { format!("{v:.3}") }
}

fn put(img: &mut Image, x: i64, y: i64, c: [u8; 3]) {
    if x >= 0 && y >= 0 && (x as u32) < img.width && (y as u32) < img.height {
        let i = ((y as u32 * img.width + x as u32) * 3) as usize;
        img.rgb[i..i + 3].copy_from_slice(&c);
    }
}

/// Bresenham line, both ends included.
fn line(img: &mut Image, (mut x, mut y): (i64, i64), (x1, y1): (i64, i64), c: [u8; 3]) {
    let (dx, dy) = ((x1 - x).abs(), -(y1 - y).abs());
    let (sx, sy) = (if x < x1 { 1 } else { -1 }, if y < y1 { 1 } else { -1 });
    let mut err = dx + dy;
    loop {
        put(img, x, y, c);
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

/// Text in the 5×7 font (scale 1), top-left at (`x`, `y`).
fn text(img: &mut Image, x: u32, y: u32, s: &str) {
    for (k, ch) in s.chars().enumerate() {
        let x0 = x + k as u32 * (font::GLYPH_W + 1);
        for row in 0..font::GLYPH_H {
            for col in 0..font::GLYPH_W {
                if font::is_set(ch, col, row) {
                    put(img, (x0 + col) as i64, (y + row) as i64, TEXT);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rising_curve_is_drawn_from_bottom_left_to_top_right() {
        let c = Curve { title: "reward", points: (0..=10).map(|i| (i as f64, i as f64)).collect() };
        let img = plot_curves(&[c], "steps").expect("plot");
        let top = MARGIN + TEXT_H + 2;
        let bottom = top + PANEL_H - TEXT_H - 2 - 1;
        assert_eq!(img.pixel(MARGIN, bottom), Some(LINE), "first point at the bottom left");
        assert_eq!(img.pixel(MARGIN + PANEL_W - 1, top), Some(LINE), "last point at the top right");
        assert_eq!(img.pixel(MARGIN + PANEL_W - 1, bottom - 1), Some(BACKGROUND));
    }
}
