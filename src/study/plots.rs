//! Figures of an analysis (MODEL §6), each written as PNG and SVG: per model label ⟨h⟩(w) with a ±σ_h band
//! (one panel per L), P_clog(w) with Wilson intervals, the PDFs of h; and, over all models, w_t against 1/L
//! with both fits, and the histogram of the grains per clogging arch (one panel per model, MODEL §6.4).
//!
//! Text uses the DejaVu Sans font embedded from the `dejavu` crate, as in [`crate::io::plot`], so no system
//! font is needed; each figure is drawn once per backend and written atomically.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::analyze::{Analysis, LengthAnalysis, ModelAnalysis};
use crate::error::{Error, Result};
use crate::io::fsio::atomic_write;
use crate::io::plot::{encode_png, register_font, COLOURS};

fn colour(k: usize) -> RGBColor {
    COLOURS[k % COLOURS.len()]
}

/// What drawing a figure returns: plotters' errors as text.
pub(crate) type Draw = std::result::Result<(), String>;

/// A plotters error as text.
pub(crate) fn e<T: std::fmt::Display>(err: T) -> String {
    err.to_string()
}

/// A figure that draws itself on any plotters backend.
pub(crate) trait Figure {
    /// Size in pixels (PNG) and user units (SVG).
    fn size(&self) -> (u32, u32);
    /// Draws on `root`.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Draw;
}

/// Writes `stem.png` and `stem.svg` in `dir`.
pub(crate) fn save(fig: &impl Figure, dir: &Path, stem: &str) -> Result<Vec<PathBuf>> {
    register_font();
    let (w, h) = fig.size();
    let png_path = dir.join(format!("{stem}.png"));
    let fail = |path: &Path, what: String| {
        Error::io(
            path,
            std::io::Error::other(format!("drawing the plot: {what}")),
        )
    };
    let mut rgb = vec![255_u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        fig.draw(&root)
            .and_then(|()| root.present().map_err(e))
            .map_err(|m| fail(&png_path, m))?;
    }
    let png = encode_png(&rgb, (w, h)).map_err(|m| fail(&png_path, m))?;
    atomic_write(&png_path, &png)?;
    let svg_path = dir.join(format!("{stem}.svg"));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        fig.draw(&root)
            .and_then(|()| root.present().map_err(e))
            .map_err(|m| fail(&svg_path, m))?;
    }
    atomic_write(&svg_path, svg.as_bytes())?;
    Ok(vec![png_path, svg_path])
}

/// A file-name-safe form of a model label: `contact_length/chord` → `contact_length_chord`.
pub fn slug(label: &str) -> String {
    label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// A range padded by 5% (or ±0.5 when empty).
fn padded(lo: f64, hi: f64) -> std::ops::Range<f64> {
    if lo.is_nan() || hi.is_nan() || hi <= lo {
        return lo - 0.5..hi + 0.5;
    }
    let p = 0.05 * (hi - lo);
    lo - p..hi + p
}

/// Panels in a grid of two columns.
fn panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    n: usize,
) -> Vec<DrawingArea<DB, Shift>> {
    let cols = n.clamp(1, 2);
    root.split_evenly((n.div_ceil(cols).max(1), cols))
}

fn panel_size(n: usize) -> (u32, u32) {
    let cols = n.clamp(1, 2) as u32;
    let rows = n.div_ceil(2).max(1) as u32;
    (600 * cols, 60 + 400 * rows)
}

/// ⟨h⟩(w) with the ±σ_h band and w_t, one panel per L.
struct HFigure<'a>(&'a ModelAnalysis);

impl Figure for HFigure<'_> {
    fn size(&self) -> (u32, u32) {
        panel_size(self.0.lengths.len())
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Draw {
        root.fill(&WHITE).map_err(e)?;
        let root = root
            .titled(
                &format!("{}: ⟨h⟩ ± σ_h against the orifice width", self.0.model),
                ("sans-serif", 24),
            )
            .map_err(e)?;
        for (k, (area, l)) in panels(&root, self.0.lengths.len())
            .iter()
            .zip(&self.0.lengths)
            .enumerate()
        {
            h_panel(area, l, colour(k))?;
        }
        Ok(())
    }
}

fn h_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    l: &LengthAnalysis,
    c: RGBColor,
) -> Draw {
    let pts: Vec<(f64, f64, f64)> = l
        .widths
        .iter()
        .filter_map(|w| Some((w.width, w.mean_h?, w.sd_h.unwrap_or(0.0))))
        .collect();
    let (x0, x1) = (
        l.widths.first().map_or(0.0, |w| w.width),
        l.widths.last().map_or(1.0, |w| w.width),
    );
    let y1 = pts
        .iter()
        .map(|p| p.1 + p.2)
        .fold(l.median_h0, f64::max)
        .max(1e-9);
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!("L = {} ({} piles)", l.length, l.piles),
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(padded(x0, x1), 0.0..1.05 * y1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("w (d)")
        .y_desc("h (d)")
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 15))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(e)?;
    if pts.len() > 1 {
        let band: Vec<(f64, f64)> = pts
            .iter()
            .map(|p| (p.0, p.1 + p.2))
            .chain(pts.iter().rev().map(|p| (p.0, (p.1 - p.2).max(0.0))))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(band, c.mix(0.2).filled())))
            .map_err(e)?;
    }
    chart
        .draw_series(LineSeries::new(
            pts.iter().map(|p| (p.0, p.1)),
            c.stroke_width(2),
        ))
        .map_err(e)?;
    chart
        .draw_series(pts.iter().map(|p| Circle::new((p.0, p.1), 3, c.filled())))
        .map_err(e)?;
    if let Some(t) = &l.threshold {
        chart
            .draw_series(DashedLineSeries::new(
                [(t.w_t, 0.0), (t.w_t, 1.05 * y1)],
                6,
                4,
                BLACK.stroke_width(1),
            ))
            .map_err(e)?
            .label(format!("w_t = {:.2} ± {:.2}", t.w_t, t.w_t_err))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(1)));
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(e)?;
    }
    Ok(())
}

/// P_clog(w) with Wilson 95% intervals, one line per L.
struct ClogFigure<'a>(&'a ModelAnalysis);

impl Figure for ClogFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (1000, 600)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Draw {
        root.fill(&WHITE).map_err(e)?;
        let ws = self.0.lengths.iter().flat_map(|l| l.widths.iter());
        let x0 = ws.clone().map(|w| w.width).fold(f64::INFINITY, f64::min);
        let x1 = ws.map(|w| w.width).fold(f64::NEG_INFINITY, f64::max);
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!("{}: jamming probability", self.0.model),
                ("sans-serif", 24),
            )
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(60)
            .build_cartesian_2d(padded(x0, x1), -0.02..1.02)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("w (d)")
            .y_desc("P_clog (Wilson 95%)")
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 16))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(e)?;
        for (k, l) in self.0.lengths.iter().enumerate() {
            let c = colour(k);
            let pts: Vec<(f64, f64, f64, f64)> = l
                .widths
                .iter()
                .filter_map(|w| Some((w.width, w.p_clog?, w.p_clog_lo?, w.p_clog_hi?)))
                .collect();
            chart
                .draw_series(
                    pts.iter()
                        .map(|p| ErrorBar::new_vertical(p.0, p.2, p.1, p.3, c.stroke_width(1), 6)),
                )
                .map_err(e)?;
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|p| (p.0, p.1)),
                    c.stroke_width(2),
                ))
                .map_err(e)?
                .label(format!("L = {}", l.length))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(3))
                });
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(e)?;
        Ok(())
    }
}

/// PDFs of h, one panel per L with PDFs, one step line per width.
struct PdfFigure<'a>(&'a ModelAnalysis);

impl PdfFigure<'_> {
    fn lengths(&self) -> Vec<&LengthAnalysis> {
        self.0
            .lengths
            .iter()
            .filter(|l| !l.pdfs.is_empty())
            .collect()
    }
}

impl Figure for PdfFigure<'_> {
    fn size(&self) -> (u32, u32) {
        panel_size(self.lengths().len())
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Draw {
        root.fill(&WHITE).map_err(e)?;
        let root = root
            .titled(&format!("{}: PDF of h", self.0.model), ("sans-serif", 24))
            .map_err(e)?;
        let lengths = self.lengths();
        for (area, l) in panels(&root, lengths.len()).iter().zip(lengths) {
            let x1 = l
                .pdfs
                .iter()
                .filter_map(|p| p.edges.last().copied())
                .fold(1e-9, f64::max);
            let y1 = l
                .pdfs
                .iter()
                .flat_map(|p| p.density.iter().copied())
                .fold(1e-9, f64::max);
            let mut chart = ChartBuilder::on(area)
                .caption(format!("L = {}", l.length), ("sans-serif", 18))
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..x1, 0.0..1.05 * y1)
                .map_err(e)?;
            chart
                .configure_mesh()
                .x_desc("h (d)")
                .y_desc("probability density (1/d)")
                .label_style(("sans-serif", 14))
                .axis_desc_style(("sans-serif", 15))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(e)?;
            for (k, p) in l.pdfs.iter().enumerate() {
                let c = colour(k);
                let mut steps = vec![(0.0, 0.0)];
                for (b, &d) in p.density.iter().enumerate() {
                    steps.push((p.edges[b], d));
                    steps.push((p.edges[b + 1], d));
                }
                steps.push((x1, 0.0));
                chart
                    .draw_series(LineSeries::new(steps, c.stroke_width(2)))
                    .map_err(e)?
                    .label(format!("w = {} (n = {})", p.width, p.n))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(3))
                    });
            }
            chart
                .configure_series_labels()
                .label_font(("sans-serif", 14))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperMiddle)
                .draw()
                .map_err(e)?;
        }
        Ok(())
    }
}

/// w_t against 1/L with both fits, every model.
struct WtFigure<'a>(&'a [ModelAnalysis]);

impl Figure for WtFigure<'_> {
    fn size(&self) -> (u32, u32) {
        (1000, 650)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Draw {
        root.fill(&WHITE).map_err(e)?;
        let pts = self.0.iter().flat_map(|m| m.w_t.iter());
        let x1 = pts.clone().map(|p| 1.0 / p.length).fold(1e-9, f64::max) * 1.1;
        let mut y0 = pts
            .clone()
            .map(|p| p.w_t - p.w_t_err)
            .fold(f64::INFINITY, f64::min);
        let mut y1 = pts
            .map(|p| p.w_t + p.w_t_err)
            .fold(f64::NEG_INFINITY, f64::max);
        for m in self.0 {
            if let Some(f) = &m.fits.linear {
                y0 = y0.min(f.w_c - f.w_c_err);
                y1 = y1.max(f.w_c + f.w_c_err);
            }
            if let Some(f) = &m.fits.power_law {
                // The power law's w_c may be far off when ν is poorly determined: keep it on the plot only
                // when it is within the span of the data plus the linear fit.
                if f.w_c.is_finite() && (f.w_c - y0).abs() < 3.0 * (y1 - y0).max(1.0) {
                    y0 = y0.min(f.w_c);
                    y1 = y1.max(f.w_c);
                }
            }
        }
        let yr = padded(y0, y1);
        let mut chart = ChartBuilder::on(root)
            .caption(
                "w_t against 1/L: w_c + a/L (solid), w_c + a L^-ν (dashed); hollow: not in the fits",
                ("sans-serif", 22),
            )
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..x1, yr.clone())
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("1/L (1/d)")
            .y_desc("w_t (d)")
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 16))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(e)?;
        // A fit curve stops where it leaves the frame (plotters would run it along the edge).
        let curve = |f: &dyn Fn(f64) -> f64| -> Vec<(f64, f64)> {
            (0..=200)
                .map(|k| x1 * k as f64 / 200.0)
                .map(|x| (x, f(x)))
                .take_while(|&(_, y)| yr.contains(&y))
                .collect()
        };
        for (k, m) in self.0.iter().enumerate() {
            let c = colour(k);
            chart
                .draw_series(m.w_t.iter().map(|p| {
                    let x = 1.0 / p.length;
                    ErrorBar::new_vertical(
                        x,
                        p.w_t - p.w_t_err,
                        p.w_t,
                        p.w_t + p.w_t_err,
                        c.stroke_width(1),
                        8,
                    )
                }))
                .map_err(e)?;
            // Filled: in the fits; hollow: left out.
            chart
                .draw_series(m.w_t.iter().map(|p| {
                    let style = if p.in_fit {
                        c.filled()
                    } else {
                        c.stroke_width(2)
                    };
                    Circle::new((1.0 / p.length, p.w_t), 5, style)
                }))
                .map_err(e)?
                .label(m.model.clone())
                .legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
            if let Some(f) = &m.fits.linear {
                let (w_c, a) = (f.w_c, f.a);
                chart
                    .draw_series(LineSeries::new(curve(&|x| w_c + a * x), c.stroke_width(2)))
                    .map_err(e)?;
            }
            if let Some(f) = &m.fits.power_law {
                let (w_c, a, nu) = (f.w_c, f.a, f.nu);
                chart
                    .draw_series(DashedLineSeries::new(
                        curve(&|x| w_c + a * x.powf(nu)),
                        8,
                        5,
                        c.stroke_width(2),
                    ))
                    .map_err(e)?;
            }
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(e)?;
        Ok(())
    }
}

/// Grains per arch, one panel per model label that has arches.
struct ArchFigure<'a>(Vec<&'a ModelAnalysis>);

impl Figure for ArchFigure<'_> {
    fn size(&self) -> (u32, u32) {
        panel_size(self.0.len())
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Draw {
        root.fill(&WHITE).map_err(e)?;
        let root = root
            .titled(
                "Grains per clogging arch (clogged discharges, all L and w)",
                ("sans-serif", 24),
            )
            .map_err(e)?;
        // One grain axis for every panel, so that the models compare at a glance.
        let counts = self.0.iter().flat_map(|m| m.arches.histogram.iter());
        let g0 = counts.clone().map(|c| c.grains).min().unwrap_or(1);
        let g1 = counts.map(|c| c.grains).max().unwrap_or(1);
        for (k, (area, m)) in panels(&root, self.0.len()).iter().zip(&self.0).enumerate() {
            let a = &m.arches;
            let top = a
                .histogram
                .iter()
                .map(|c| c.count)
                .max()
                .unwrap_or(1)
                .max(1);
            let c = colour(k);
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!(
                        "{}: {} arches, {}",
                        m.model,
                        a.with_arch,
                        a.grains.map_or("–".into(), |g| match g.sd {
                            Some(sd) => format!("{:.2} ± {:.2} grains", g.mean, sd),
                            None => format!("{:.2} grains", g.mean),
                        })
                    ),
                    ("sans-serif", 18),
                )
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(56)
                .build_cartesian_2d(g0 as f64 - 0.6..g1 as f64 + 0.6, 0.0..1.08 * top as f64)
                .map_err(e)?;
            chart
                .configure_mesh()
                .x_desc("grains in the arch")
                .y_desc("arches")
                .disable_x_mesh()
                .x_labels((g1 - g0 + 1).min(20))
                .x_label_formatter(&|v| format!("{v:.0}"))
                .y_label_formatter(&|v| format!("{v:.0}"))
                .label_style(("sans-serif", 14))
                .axis_desc_style(("sans-serif", 15))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(e)?;
            chart
                .draw_series(a.histogram.iter().filter(|h| h.count > 0).map(|h| {
                    let x = h.grains as f64;
                    Rectangle::new([(x - 0.4, 0.0), (x + 0.4, h.count as f64)], c.filled())
                }))
                .map_err(e)?;
        }
        Ok(())
    }
}

/// File stem of the w_t figure.
pub const WT_STEM: &str = "w_t_vs_inv_L";
/// File stem of the figure of grains per arch.
pub const ARCH_STEM: &str = "arch_grains";

/// Writes every figure of `analysis` into `dir` (PNG and SVG each); returns the files.
///
/// Per model label `<slug>` ([`slug`]): `h_vs_w_<slug>`, `p_clog_<slug>`, `pdf_h_<slug>` (when it has PDFs);
/// over all models: [`WT_STEM`] (when some length has a threshold) and [`ARCH_STEM`] (when some record
/// carries an arch).
pub fn write_all(analysis: &Analysis, dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for m in &analysis.models {
        let s = slug(&m.model);
        files.extend(save(&HFigure(m), dir, &format!("h_vs_w_{s}"))?);
        files.extend(save(&ClogFigure(m), dir, &format!("p_clog_{s}"))?);
        if m.lengths.iter().any(|l| !l.pdfs.is_empty()) {
            files.extend(save(&PdfFigure(m), dir, &format!("pdf_h_{s}"))?);
        }
    }
    if analysis.models.iter().any(|m| !m.w_t.is_empty()) {
        files.extend(save(&WtFigure(&analysis.models), dir, WT_STEM)?);
    }
    let with_arches: Vec<&ModelAnalysis> = analysis
        .models
        .iter()
        .filter(|m| m.arches.with_arch > 0)
        .collect();
    if !with_arches.is_empty() {
        files.extend(save(&ArchFigure(with_arches), dir, ARCH_STEM)?);
    }
    Ok(files)
}
