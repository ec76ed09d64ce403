//! Line plots of time series (kinetic energy against time and the like) as PNG, drawn with plotters.
//!
//! Text uses the DejaVu Sans font embedded from the `dejavu` crate and registered with plotters' ab_glyph
//! backend, so no system font, fontconfig or freetype is needed. Pixels are encoded with tiny-skia's PNG
//! writer and written atomically.

use std::ops::Range;
use std::path::Path;
use std::sync::Once;

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;

use crate::error::{Error, Result};
use crate::io::export::extension;
use crate::io::fsio::atomic_write;

/// Picture size in pixels.
const SIZE: (u32, u32) = (1000, 600);

/// Line colours, one per series in turn (Tableau 10); every plot of granpile uses them.
pub const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// Registers the embedded DejaVu Sans as plotters' "sans-serif" (once per process): pure-Rust text, no
/// system fonts.
pub fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded font is a valid TTF; a failure would leave text out, which the plot then reports.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

/// Whether [`time_series`] draws the point `(x, y)`: finite, and y > 0 on a logarithmic axis.
fn drawn(x: f64, y: f64, log_y: bool) -> bool {
    x.is_finite() && y.is_finite() && (!log_y || y > 0.0)
}

/// Whether [`time_series`] has any point of `series` to draw (it errors otherwise), for a caller that skips
/// the picture instead.
pub fn has_points(series: &[(&str, &[(f64, f64)])], log_y: bool) -> bool {
    (series.iter()).any(|(_, pts)| pts.iter().any(|&(x, y)| drawn(x, y, log_y)))
}

/// Plots each series `(name, points)` as a line against x, with a legend of the names, to a PNG at `path`.
///
/// Non-finite points are skipped; with `log_y` the y axis is logarithmic and points with y ≤ 0 are skipped
/// too (a kinetic energy of exactly 0 at the start of a run, say). Errors when no point is left to draw
/// ([`has_points`]).
pub fn time_series(
    path: &Path,
    title: &str,
    x_label: &str,
    series: &[(&str, &[(f64, f64)])],
    log_y: bool,
) -> Result<()> {
    if extension(path).as_deref() != Some("png") {
        return Err(Error::input(
            "--out",
            "plots are written as PNG: use a file name ending in .png",
        ));
    }
    let kept: Vec<(&str, Vec<(f64, f64)>)> = series
        .iter()
        .map(|(name, pts)| {
            let pts = pts
                .iter()
                .copied()
                .filter(|&(x, y)| drawn(x, y, log_y))
                .collect();
            (*name, pts)
        })
        .collect();
    let all = || kept.iter().flat_map(|(_, p)| p.iter());
    if all().next().is_none() {
        return Err(Error::input(
            "series",
            if log_y {
                "no finite point with y > 0 to plot on a logarithmic axis"
            } else {
                "no finite point to plot"
            },
        ));
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in all() {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x1 <= x0 {
        (x0, x1) = (x0 - 0.5, x1 + 0.5);
    }
    register_font();
    let mut rgb = vec![255_u8; (SIZE.0 * SIZE.1 * 3) as usize];
    let drawn = if log_y {
        let (lo, hi) = if y1 > y0 {
            (y0, y1)
        } else {
            (y0 / 2.0, y1 * 2.0)
        };
        // A little headroom in decades so the extreme points do not sit on the frame.
        let pad = (hi / lo).powf(0.03);
        draw(
            &mut rgb,
            title,
            x_label,
            &kept,
            x0..x1,
            (lo / pad..hi * pad).log_scale(),
        )
    } else {
        let span = if y1 > y0 { y1 - y0 } else { y0.abs().max(1.0) };
        draw(
            &mut rgb,
            title,
            x_label,
            &kept,
            x0..x1,
            y0 - 0.05 * span..y1 + 0.05 * span,
        )
    };
    drawn.map_err(|e| {
        Error::io(
            path,
            std::io::Error::other(format!("drawing the plot: {e}")),
        )
    })?;
    let png = encode_png(&rgb, SIZE)
        .map_err(|e| Error::io(path, std::io::Error::other(format!("PNG encoding: {e}"))))?;
    atomic_write(path, &png)
}

fn draw<Y>(
    rgb: &mut [u8],
    title: &str,
    x_label: &str,
    series: &[(&str, Vec<(f64, f64)>)],
    xr: Range<f64>,
    yr: Y,
) -> std::result::Result<(), String>
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let root = BitMapBackend::with_buffer(rgb, SIZE).into_drawing_area();
    let err = |e: &dyn std::fmt::Display| e.to_string();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 26))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(80)
        .build_cartesian_2d(xr, yr)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_label_formatter(&|v: &f64| tick_label(*v))
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 18))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| err(&e))?;
    for (k, (name, pts)) in series.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let style = colour.stroke_width(2);
        if pts.len() == 1 {
            // A single point draws no line: show it as a dot.
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(|e| err(&e))?;
        }
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), style))
            .map_err(|e| err(&e))?
            .label(*name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
            });
    }
    if series.iter().any(|(n, _)| !n.is_empty()) {
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// A short tick label: plain digits from 1e-3 to 1e4, else mantissa and exponent (`1e-5`, `2.5e7`).
fn tick_label(v: f64) -> String {
    let a = v.abs();
    let trim = |s: String| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    if a < 1e-12 {
        "0".into()
    } else if (1e-3..1e4).contains(&a) {
        trim(format!("{v:.4}"))
    } else {
        let s = format!("{v:.2e}");
        let (m, e) = s.split_once('e').expect("exponent form");
        format!("{}e{e}", trim(m.to_string()))
    }
}

/// Encodes an RGB buffer as PNG (through tiny-skia, which the pile pictures already use); every plot uses it.
pub fn encode_png(rgb: &[u8], (w, h): (u32, u32)) -> std::result::Result<Vec<u8>, String> {
    let rgba: Vec<u8> = rgb
        .chunks_exact(3)
        .flat_map(|p| [p[0], p[1], p[2], 255])
        .collect();
    let size = tiny_skia::IntSize::from_wh(w, h).ok_or("empty picture")?;
    let pixmap = tiny_skia::Pixmap::from_vec(rgba, size).ok_or("buffer size mismatch")?;
    pixmap.encode_png().map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(9.999999999e-5), "1e-4");
        assert_eq!(tick_label(2.5e-6), "2.5e-6");
        assert_eq!(tick_label(0.001), "0.001");
        assert_eq!(tick_label(0.1), "0.1");
        assert_eq!(tick_label(1e-17), "0");
        assert_eq!(tick_label(250.0), "250");
        assert_eq!(tick_label(3.0e7), "3e7");
    }
}
