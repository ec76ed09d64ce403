//! Pictures of piles, as in the study's figures: free grains as filled disks on a white background, the
//! substrate row in a distinct colour, the orifice marked by a red bar under the gap, the aspect ratio kept.
//!
//! Grains can be coloured by their number of contacts or by the sum of the elastic normal forces k_n δ on them
//! (both found geometrically from the state, see [`crate::io::export::overlapping_pairs`]), with a colour-scale
//! legend; an optional tick from each centre to its rim shows the grain's orientation.
//!
//! One layout is drawn on two backends: PNG through tiny-skia (text rasterised with ab_glyph from the embedded
//! DejaVu Sans font, so no system font is needed) and SVG through the `svg` crate. The output file's extension
//! chooses the backend.

use std::path::Path;

use ab_glyph::{Font, FontRef, PxScale, ScaleFont};
use tiny_skia::{FillRule, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

use crate::error::{Error, Result};
use crate::io::export::{
    contact_counts, elastic_force_sums, extension, overlapping_pairs, validate,
};
use crate::io::fsio::atomic_write;
use crate::state::Grains;

/// What colours the free grains.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum ColourBy {
    /// One colour for every free grain.
    #[default]
    None,
    /// Number of contacts of each grain.
    Contacts,
    /// Sum of the elastic normal forces k_n δ on each grain (MODEL §3.1).
    Force,
}

/// Options of [`render`] and [`render_many`].
#[derive(Clone, Debug, PartialEq)]
pub struct RenderOptions {
    /// Colouring of the free grains.
    pub by: ColourBy,
    /// Normal stiffness k_n for [`ColourBy::Force`] (MODEL §3.1; the paper's value is 1000).
    pub k_n: f64,
    /// Draw a tick from each free grain's centre to its rim along its orientation angle.
    pub ticks: bool,
    /// Picture width in pixels (PNG) or user units (SVG), 200 to 16384. The height follows the pile's aspect
    /// ratio (capped at 16384; a taller pile is drawn at a smaller scale).
    pub width: u32,
    /// A title drawn above the picture.
    pub title: Option<String>,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            by: ColourBy::None,
            k_n: 1000.0,
            ticks: false,
            width: 1600,
            title: None,
        }
    }
}

/// The orifice of a pile: the largest gap between neighbouring substrate (fixed) disks within the substrate
/// span, as `(x_left, x_right)` of the free interval between the two disks' rims. `None` when there are fewer
/// than two fixed grains or no gap wider than half the median substrate diameter (a closed substrate).
pub fn orifice(grains: &Grains) -> Option<(f64, f64)> {
    let mut fixed: Vec<(f64, f64)> = (grains.n_free..grains.len())
        .map(|s| (grains.x[s], grains.radius[s]))
        .collect();
    if fixed.len() < 2 {
        return None;
    }
    fixed.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut diameters: Vec<f64> = fixed.iter().map(|f| 2.0 * f.1).collect();
    diameters.sort_by(f64::total_cmp);
    let median = diameters[diameters.len() / 2];
    let (left, right) = fixed
        .windows(2)
        .map(|w| (w[0].0 + w[0].1, w[1].0 - w[1].1))
        .max_by(|a, b| (a.1 - a.0).total_cmp(&(b.1 - b.0)))?;
    (right - left > 0.5 * median).then_some((left, right))
}

/// Draws one pile to `path` (`.png` or `.svg`).
pub fn render(grains: &Grains, opts: &RenderOptions, path: &Path) -> Result<()> {
    render_many(&[("", grains)], opts, path)
}

/// Draws several piles in one picture (e.g. three piles of the same L), each with its label above it, at one
/// common scale and one common colour range. Piles wider than tall are stacked in a column sharing the x axis
/// (so x = 0 lines up), others are placed side by side in a row sharing the y axis.
pub fn render_many(piles: &[(&str, &Grains)], opts: &RenderOptions, path: &Path) -> Result<()> {
    let backend = match extension(path).as_deref() {
        Some("png") => Backend::Png,
        Some("svg") => Backend::Svg,
        other => {
            return Err(Error::input(
                "--out",
                format!(
                    "cannot draw a picture as {}: use a file name ending in .png or .svg",
                    other.map_or("a file without extension".to_string(), |e| format!(".{e}"))
                ),
            ))
        }
    };
    check_options(opts)?;
    if piles.is_empty() {
        return Err(Error::input("state", "no pile to draw"));
    }
    let mut panels = Vec::with_capacity(piles.len());
    for (label, g) in piles {
        validate(g)?;
        if g.is_empty() {
            return Err(Error::input(
                "state",
                format!("pile {label:?} holds no grains: nothing to draw"),
            ));
        }
        panels.push(Panel::new(label, g, opts));
    }
    let scene = Scene::layout(&panels, opts);
    let bytes = match backend {
        Backend::Png => {
            let mut c = PngCanvas::new(scene.width, scene.height)?;
            scene.draw(&panels, opts, &mut c);
            c.pixmap
                .encode_png()
                .map_err(|e| Error::io(path, std::io::Error::other(format!("PNG encoding: {e}"))))?
        }
        Backend::Svg => {
            let mut c = SvgCanvas::new(scene.width, scene.height);
            scene.draw(&panels, opts, &mut c);
            c.doc.to_string().into_bytes()
        }
    };
    atomic_write(path, &bytes)
}

fn check_options(opts: &RenderOptions) -> Result<()> {
    if !(200..=16384).contains(&opts.width) {
        return Err(Error::input(
            "--width",
            format!("is {} pixels; use 200 to 16384", opts.width),
        ));
    }
    if opts.by == ColourBy::Force && !(opts.k_n.is_finite() && opts.k_n > 0.0) {
        return Err(Error::input(
            "--kn",
            format!(
                "is {}; colouring by force needs a positive normal stiffness (the paper's is 1000)",
                opts.k_n
            ),
        ));
    }
    Ok(())
}

enum Backend {
    Png,
    Svg,
}

/// An RGB colour.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Rgb(u8, u8, u8);

impl Rgb {
    fn hex(self) -> String {
        format!("#{:02x}{:02x}{:02x}", self.0, self.1, self.2)
    }
    /// Relative luminance in [0, 1] (Rec. 709 weights on the gamma-encoded values; enough to pick a contrast).
    fn luminance(self) -> f64 {
        (0.2126 * self.0 as f64 + 0.7152 * self.1 as f64 + 0.0722 * self.2 as f64) / 255.0
    }
}

const WHITE: Rgb = Rgb(255, 255, 255);
const BLACK: Rgb = Rgb(0, 0, 0);
const TEXT: Rgb = Rgb(20, 20, 20);
const FREE_FILL: Rgb = Rgb(0x9d, 0xbc, 0xdc);
const FREE_EDGE: Rgb = Rgb(0x2b, 0x4a, 0x6f);
const COLOURED_EDGE: Rgb = Rgb(0x30, 0x30, 0x30);
const SUBSTRATE: Rgb = Rgb(0x6b, 0x6b, 0x6b);
const ORIFICE: Rgb = Rgb(0xd6, 0x27, 0x28);

/// Viridis at nine evenly spaced stops: perceptually uniform and readable in grey scale.
const VIRIDIS: [Rgb; 9] = [
    Rgb(68, 1, 84),
    Rgb(72, 40, 120),
    Rgb(62, 73, 137),
    Rgb(49, 104, 142),
    Rgb(38, 130, 142),
    Rgb(31, 158, 137),
    Rgb(53, 183, 121),
    Rgb(110, 206, 88),
    Rgb(253, 231, 37),
];

/// The colour (RGB) of `t` ∈ [0, 1] on the pictures' colour scale (viridis; `t` is clamped, NaN gives the low
/// end). A grain of value v is drawn in `colour_scale(v / max)`, max over the free grains of all piles drawn.
pub fn colour_scale(t: f64) -> [u8; 3] {
    let c = viridis(t);
    [c.0, c.1, c.2]
}

fn viridis(t: f64) -> Rgb {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let f = t * (VIRIDIS.len() - 1) as f64;
    let k = (f.floor() as usize).min(VIRIDIS.len() - 2);
    let u = f - k as f64;
    let (a, b) = (VIRIDIS[k], VIRIDIS[k + 1]);
    let mix = |x: u8, y: u8| (x as f64 + u * (y as f64 - x as f64)).round() as u8;
    Rgb(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Horizontal text anchor.
#[derive(Clone, Copy)]
enum Anchor {
    Start,
    Middle,
}

/// Drawing primitives in pixel coordinates (y down).
trait Canvas {
    fn disk(&mut self, cx: f64, cy: f64, r: f64, fill: Rgb, edge: Option<(Rgb, f64)>);
    fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, colour: Rgb, width: f64);
    fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, fill: Rgb);
    /// Text with its baseline at `y`.
    fn text(&mut self, x: f64, y: f64, size: f64, colour: Rgb, anchor: Anchor, s: &str);
}

struct PngCanvas {
    pixmap: Pixmap,
    font: FontRef<'static>,
}

impl PngCanvas {
    fn new(w: u32, h: u32) -> Result<Self> {
        let mut pixmap = Pixmap::new(w, h).ok_or_else(|| {
            Error::input(
                "--width",
                format!("a {w}×{h} picture is too large; lower --width"),
            )
        })?;
        pixmap.fill(tiny_skia::Color::WHITE);
        Ok(Self {
            pixmap,
            font: embedded_font(),
        })
    }
}

fn embedded_font() -> FontRef<'static> {
    FontRef::try_from_slice(dejavu::sans::regular()).expect("the embedded DejaVu Sans font parses")
}

fn paint(c: Rgb) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(c.0, c.1, c.2, 255);
    p.anti_alias = true;
    p
}

impl Canvas for PngCanvas {
    fn disk(&mut self, cx: f64, cy: f64, r: f64, fill: Rgb, edge: Option<(Rgb, f64)>) {
        // Half a pixel at least, so the 0.1 d substrate stays visible in wide pictures.
        let Some(path) = PathBuilder::from_circle(cx as f32, cy as f32, r.max(0.5) as f32) else {
            return;
        };
        self.pixmap.fill_path(
            &path,
            &paint(fill),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
        if let Some((c, w)) = edge {
            let stroke = Stroke {
                width: w as f32,
                ..Stroke::default()
            };
            self.pixmap
                .stroke_path(&path, &paint(c), &stroke, Transform::identity(), None);
        }
    }

    fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, colour: Rgb, width: f64) {
        let mut pb = PathBuilder::new();
        pb.move_to(x0 as f32, y0 as f32);
        pb.line_to(x1 as f32, y1 as f32);
        if let Some(path) = pb.finish() {
            let stroke = Stroke {
                width: width as f32,
                line_cap: tiny_skia::LineCap::Round,
                ..Stroke::default()
            };
            self.pixmap
                .stroke_path(&path, &paint(colour), &stroke, Transform::identity(), None);
        }
    }

    fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, fill: Rgb) {
        if let Some(r) = Rect::from_xywh(x as f32, y as f32, w as f32, h as f32) {
            self.pixmap
                .fill_rect(r, &paint(fill), Transform::identity(), None);
        }
    }

    fn text(&mut self, x: f64, y: f64, size: f64, colour: Rgb, anchor: Anchor, s: &str) {
        let scale = PxScale::from(size as f32);
        let font = self.font.as_scaled(scale);
        let width = text_width(&self.font, size, s);
        let mut caret = match anchor {
            Anchor::Start => x,
            Anchor::Middle => x - width / 2.0,
        } as f32;
        let (w, h) = (self.pixmap.width() as i32, self.pixmap.height() as i32);
        let data = self.pixmap.data_mut();
        let mut prev = None;
        for ch in s.chars() {
            let gid = font.glyph_id(ch);
            if let Some(p) = prev {
                caret += font.kern(p, gid);
            }
            prev = Some(gid);
            let glyph = gid.with_scale_and_position(scale, ab_glyph::point(caret, y as f32));
            caret += font.h_advance(gid);
            let Some(outline) = self.font.outline_glyph(glyph) else {
                continue;
            };
            let bounds = outline.px_bounds();
            outline.draw(|gx, gy, coverage| {
                let px = bounds.min.x as i32 + gx as i32;
                let py = bounds.min.y as i32 + gy as i32;
                if px < 0 || py < 0 || px >= w || py >= h {
                    return;
                }
                // Source-over on premultiplied RGBA.
                let a = coverage.clamp(0.0, 1.0);
                let k = 4 * (py as usize * w as usize + px as usize);
                for (c, src) in [colour.0, colour.1, colour.2, 255].into_iter().enumerate() {
                    let d = data[k + c] as f32;
                    data[k + c] = (src as f32 * a + d * (1.0 - a)).round() as u8;
                }
            });
        }
    }
}

/// Advance width of `s` in pixels at `size`.
fn text_width(font: &FontRef<'static>, size: f64, s: &str) -> f64 {
    let font = font.as_scaled(PxScale::from(size as f32));
    let mut w = 0.0_f32;
    let mut prev = None;
    for ch in s.chars() {
        let gid = font.glyph_id(ch);
        if let Some(p) = prev {
            w += font.kern(p, gid);
        }
        w += font.h_advance(gid);
        prev = Some(gid);
    }
    w as f64
}

struct SvgCanvas {
    doc: svg::Document,
}

/// Coordinates with two decimals: 1/100 pixel is invisible and keeps files small.
fn c2(v: f64) -> String {
    format!("{v:.2}")
}

impl SvgCanvas {
    fn new(w: u32, h: u32) -> Self {
        let doc = svg::Document::new()
            .set("width", w)
            .set("height", h)
            .set("viewBox", (0, 0, w, h))
            .add(
                svg::node::element::Rectangle::new()
                    .set("width", "100%")
                    .set("height", "100%")
                    .set("fill", WHITE.hex()),
            );
        Self { doc }
    }
    fn add(&mut self, node: impl Into<Box<dyn svg::Node>>) {
        let doc = std::mem::replace(&mut self.doc, svg::Document::new());
        self.doc = doc.add(node);
    }
}

impl Canvas for SvgCanvas {
    fn disk(&mut self, cx: f64, cy: f64, r: f64, fill: Rgb, edge: Option<(Rgb, f64)>) {
        let mut c = svg::node::element::Circle::new()
            .set("cx", c2(cx))
            .set("cy", c2(cy))
            .set("r", c2(r.max(0.5)))
            .set("fill", fill.hex());
        if let Some((e, w)) = edge {
            c = c.set("stroke", e.hex()).set("stroke-width", c2(w));
        }
        self.add(c);
    }

    fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, colour: Rgb, width: f64) {
        self.add(
            svg::node::element::Line::new()
                .set("x1", c2(x0))
                .set("y1", c2(y0))
                .set("x2", c2(x1))
                .set("y2", c2(y1))
                .set("stroke", colour.hex())
                .set("stroke-width", c2(width))
                .set("stroke-linecap", "round"),
        );
    }

    fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, fill: Rgb) {
        self.add(
            svg::node::element::Rectangle::new()
                .set("x", c2(x))
                .set("y", c2(y))
                .set("width", c2(w))
                .set("height", c2(h))
                .set("fill", fill.hex()),
        );
    }

    fn text(&mut self, x: f64, y: f64, size: f64, colour: Rgb, anchor: Anchor, s: &str) {
        let anchor = match anchor {
            Anchor::Start => "start",
            Anchor::Middle => "middle",
        };
        self.add(
            svg::node::element::Text::new(s)
                .set("x", c2(x))
                .set("y", c2(y))
                .set("font-family", "DejaVu Sans, Verdana, sans-serif")
                .set("font-size", c2(size))
                .set("fill", colour.hex())
                .set("text-anchor", anchor),
        );
    }
}

/// One pile with what is needed to draw it.
struct Panel<'a> {
    label: &'a str,
    grains: &'a Grains,
    /// Colour value per slot (contacts or force), when colouring.
    values: Option<Vec<f64>>,
    orifice: Option<(f64, f64)>,
    /// World bounding box (x0, x1, y0, y1) including the orifice marker and a margin.
    bbox: [f64; 4],
}

/// Height of the orifice bar, below the substrate, in d.
const BAR: f64 = 0.3;

impl<'a> Panel<'a> {
    fn new(label: &'a str, g: &'a Grains, opts: &RenderOptions) -> Self {
        let values = match opts.by {
            ColourBy::None => None,
            ColourBy::Contacts => Some(
                contact_counts(g, &overlapping_pairs(g))
                    .into_iter()
                    .map(f64::from)
                    .collect(),
            ),
            ColourBy::Force => Some(elastic_force_sums(g, &overlapping_pairs(g), opts.k_n)),
        };
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for s in 0..g.len() {
            let r = g.radius[s];
            x0 = x0.min(g.x[s] - r);
            x1 = x1.max(g.x[s] + r);
            y0 = y0.min(g.y[s] - r);
            y1 = y1.max(g.y[s] + r);
        }
        let orifice = orifice(g);
        if orifice.is_some() {
            y0 = y0.min(substrate_bottom(g) - 2.5 * BAR);
        }
        let margin = 0.5;
        Self {
            label,
            grains: g,
            values,
            orifice,
            bbox: [x0 - margin, x1 + margin, y0 - margin, y1 + margin],
        }
    }
    fn world_w(&self) -> f64 {
        self.bbox[1] - self.bbox[0]
    }
    fn world_h(&self) -> f64 {
        self.bbox[3] - self.bbox[2]
    }
}

/// Lowest rim of the fixed grains (the substrate's underside).
fn substrate_bottom(g: &Grains) -> f64 {
    (g.n_free..g.len())
        .map(|s| g.y[s] - g.radius[s])
        .fold(f64::MAX, f64::min)
}

/// Pixel layout of a picture.
struct Scene {
    width: u32,
    height: u32,
    /// Pixels per d.
    scale: f64,
    /// Per panel: pixel origin (left, top) of its world box and the world box it shows.
    frames: Vec<([f64; 2], [f64; 4])>,
    /// Top of the legend strip.
    legend_top: f64,
    /// Colour range (min, max) when colouring.
    range: Option<(f64, f64)>,
}

const PAD: f64 = 16.0;
const TITLE: f64 = 22.0;
const LABEL: f64 = 18.0;
const LEGEND: f64 = 74.0;
const MAX_PX: f64 = 16384.0;

impl Scene {
    fn layout(panels: &[Panel], opts: &RenderOptions) -> Self {
        let width = opts.width as f64;
        let column = panels
            .iter()
            .map(|p| p.world_w() / p.world_h())
            .sum::<f64>()
            / panels.len() as f64
            >= 1.0;
        // Shared axis: the union of the panels' ranges along it.
        let mut boxes: Vec<[f64; 4]> = panels.iter().map(|p| p.bbox).collect();
        let (lo, hi) = if column { (0, 1) } else { (2, 3) };
        let u0 = boxes.iter().map(|b| b[lo]).fold(f64::MAX, f64::min);
        let u1 = boxes.iter().map(|b| b[hi]).fold(f64::MIN, f64::max);
        for b in &mut boxes {
            b[lo] = u0;
            b[hi] = u1;
        }
        let label_h = if panels.iter().any(|p| !p.label.is_empty()) {
            LABEL + 4.0
        } else {
            0.0
        };
        let title_h = if opts.title.is_some() {
            TITLE + 6.0
        } else {
            0.0
        };
        let legend_h = if opts.by == ColourBy::None {
            0.0
        } else {
            LEGEND
        };
        let n = panels.len() as f64;
        let gaps = PAD * (n - 1.0);
        let fixed_h = 2.0 * PAD + title_h + legend_h + n * label_h;
        let (world_w, world_h) = if column {
            (u1 - u0, boxes.iter().map(|b| b[3] - b[2]).sum::<f64>())
        } else {
            (boxes.iter().map(|b| b[1] - b[0]).sum::<f64>(), u1 - u0)
        };
        let avail_w = width - 2.0 * PAD - if column { 0.0 } else { gaps };
        let mut scale = avail_w / world_w;
        let avail_h = MAX_PX - fixed_h - if column { gaps } else { 0.0 };
        if world_h * scale > avail_h {
            scale = avail_h / world_h;
        }
        let mut frames = Vec::with_capacity(panels.len());
        let top0 = PAD + title_h;
        let (mut cx, mut cy) = (PAD, top0);
        for b in &boxes {
            let (w, h) = ((b[1] - b[0]) * scale, (b[3] - b[2]) * scale);
            frames.push(([cx, cy + label_h], *b));
            if column {
                cy += label_h + h + PAD;
            } else {
                cx += w + PAD;
            }
        }
        let content_bottom = if column {
            cy - PAD
        } else {
            top0 + label_h + world_h * scale
        };
        let range = panels
            .iter()
            .filter_map(|p| p.values.as_ref().map(|v| (p, v)))
            .fold(None, |acc: Option<(f64, f64)>, (p, v)| {
                // The range covers free grains only: the substrate keeps its own colour.
                let m = v[..p.grains.n_free].iter().cloned().fold(0.0_f64, f64::max);
                Some((0.0, acc.map_or(m, |a| a.1.max(m))))
            });
        let range = range.map(|(lo, hi)| (lo, if hi > lo { hi } else { lo + 1.0 }));
        Self {
            width: opts.width,
            height: (content_bottom + legend_h + PAD).ceil() as u32,
            scale,
            frames,
            legend_top: content_bottom + 8.0,
            range,
        }
    }

    fn draw(&self, panels: &[Panel], opts: &RenderOptions, c: &mut dyn Canvas) {
        let s = self.scale;
        if let Some(t) = &opts.title {
            c.text(
                self.width as f64 / 2.0,
                PAD + TITLE - 4.0,
                TITLE * 0.8,
                TEXT,
                Anchor::Middle,
                t,
            );
        }
        for (p, (origin, b)) in panels.iter().zip(&self.frames) {
            let g = p.grains;
            let to_px = |x: f64, y: f64| (origin[0] + (x - b[0]) * s, origin[1] + (b[3] - y) * s);
            if !p.label.is_empty() {
                c.text(
                    origin[0],
                    origin[1] - 6.0,
                    LABEL * 0.85,
                    TEXT,
                    Anchor::Start,
                    p.label,
                );
            }
            for k in g.n_free..g.len() {
                let (px, py) = to_px(g.x[k], g.y[k]);
                c.disk(px, py, g.radius[k] * s, SUBSTRATE, None);
            }
            let edge_w = (0.04 * s).clamp(0.4, 2.0);
            for k in 0..g.n_free {
                let (px, py) = to_px(g.x[k], g.y[k]);
                let r = g.radius[k] * s;
                let (fill, edge) = match (&p.values, self.range) {
                    (Some(v), Some((lo, hi))) => (viridis((v[k] - lo) / (hi - lo)), COLOURED_EDGE),
                    _ => (FREE_FILL, FREE_EDGE),
                };
                // Draw the outline inside the disk so neighbours in contact stay distinct.
                c.disk(
                    px,
                    py,
                    (r - edge_w / 2.0).max(0.5),
                    fill,
                    Some((edge, edge_w)),
                );
                if opts.ticks {
                    let a = g.angle[k];
                    let tick = if fill.luminance() > 0.45 {
                        BLACK
                    } else {
                        WHITE
                    };
                    let (qx, qy) = to_px(
                        g.x[k] + 0.85 * g.radius[k] * a.cos(),
                        g.y[k] + 0.85 * g.radius[k] * a.sin(),
                    );
                    c.line(px, py, qx, qy, tick, (0.07 * s).clamp(0.6, 3.0));
                }
            }
            if let Some((l, r)) = p.orifice {
                let top = substrate_bottom(g) - 0.3 * BAR;
                let (x0, y0) = to_px(l, top);
                let (x1, _) = to_px(r, top);
                let h = (BAR * s).max(3.0);
                c.rect(x0, y0, (x1 - x0).max(2.0), h, ORIFICE);
                c.text(
                    (x0 + x1) / 2.0,
                    y0 + h + 13.0,
                    12.0,
                    ORIFICE,
                    Anchor::Middle,
                    &format!("w = {:.2} d", r - l),
                );
            }
        }
        if let Some((lo, hi)) = self.range {
            let has_orifice = panels.iter().any(|p| p.orifice.is_some());
            self.legend(opts, lo, hi, has_orifice, c);
        }
    }

    /// Colour bar with caption and tick labels, bottom left.
    fn legend(
        &self,
        opts: &RenderOptions,
        lo: f64,
        hi: f64,
        has_orifice: bool,
        c: &mut dyn Canvas,
    ) {
        let (x, top) = (PAD, self.legend_top);
        let bar_w = (self.width as f64 - 2.0 * PAD).min(420.0);
        let bar_h = 14.0;
        let bar_y = top + 20.0;
        let caption = match opts.by {
            ColourBy::Contacts => "contacts per grain".to_string(),
            _ => format!("Σ k_n δ per grain (m_max g), k_n = {}", opts.k_n),
        };
        c.text(x, top + 13.0, 13.0, TEXT, Anchor::Start, &caption);
        let discrete = opts.by == ColourBy::Contacts && hi - lo <= 20.0;
        if discrete {
            // One box per contact number.
            let n = (hi - lo).round() as usize + 1;
            let w = bar_w / n as f64;
            for k in 0..n {
                let v = lo + k as f64;
                c.rect(
                    x + k as f64 * w,
                    bar_y,
                    w - 1.0,
                    bar_h,
                    viridis((v - lo) / (hi - lo)),
                );
                c.text(
                    x + (k as f64 + 0.5) * w,
                    bar_y + bar_h + 14.0,
                    12.0,
                    TEXT,
                    Anchor::Middle,
                    &format!("{}", v as u64),
                );
            }
        } else {
            let steps = 96;
            let w = bar_w / steps as f64;
            for k in 0..steps {
                let t = (k as f64 + 0.5) / steps as f64;
                // Overlap by half a pixel so no white seams show.
                c.rect(x + k as f64 * w, bar_y, w + 0.5, bar_h, viridis(t));
            }
            // Ticks at round values within the range (the bar still spans [lo, hi]).
            let ticks = nice_ticks(hi);
            for (k, &v) in ticks.iter().enumerate() {
                let tx = x + (v - lo) / (hi - lo) * bar_w;
                c.line(tx, bar_y + bar_h, tx, bar_y + bar_h + 4.0, TEXT, 1.0);
                let anchor = if k == 0 {
                    Anchor::Start
                } else {
                    Anchor::Middle
                };
                c.text(tx, bar_y + bar_h + 16.0, 12.0, TEXT, anchor, &tick_label(v));
            }
        }
        // Key for the fixed colours.
        let kx = x + bar_w + 30.0;
        if kx + 200.0 < self.width as f64 {
            c.disk(kx + 6.0, bar_y + bar_h / 2.0, 6.0, SUBSTRATE, None);
            c.text(
                kx + 18.0,
                bar_y + bar_h / 2.0 + 4.0,
                12.0,
                TEXT,
                Anchor::Start,
                "substrate",
            );
            if has_orifice {
                c.rect(kx, bar_y + bar_h + 6.0, 12.0, 5.0, ORIFICE);
                c.text(
                    kx + 18.0,
                    bar_y + bar_h + 14.0,
                    12.0,
                    TEXT,
                    Anchor::Start,
                    "orifice",
                );
            }
        }
    }
}

/// Round tick values 0, s, 2s, … ≤ `hi`, with the step s one of 1, 2, 2.5, 5 × 10^k giving three to six ticks.
fn nice_ticks(hi: f64) -> Vec<f64> {
    let raw = hi / 4.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|&s| s >= raw)
        .unwrap_or(10.0 * mag);
    // Within a hair of hi counts as ≤ hi (rounding of k·step).
    (0..)
        .map(|k| k as f64 * step)
        .take_while(|&v| v <= hi * (1.0 + 1e-9))
        .collect()
}

/// A short label for a tick value.
fn tick_label(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if (0.01..1e4).contains(&a) {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.2e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn viridis_ends_and_clamps() {
        assert_eq!(viridis(0.0), VIRIDIS[0]);
        assert_eq!(viridis(1.0), VIRIDIS[8]);
        assert_eq!(viridis(2.0), VIRIDIS[8]);
        assert_eq!(viridis(f64::NAN), VIRIDIS[0]);
        assert_eq!(viridis(0.5), VIRIDIS[4]);
    }

    #[test]
    fn ticks_are_round() {
        assert_eq!(nice_ticks(23.378), vec![0.0, 10.0, 20.0]);
        assert_eq!(nice_ticks(1.0), vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        assert_eq!(nice_ticks(7.0), vec![0.0, 2.0, 4.0, 6.0]);
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(0.0), "0");
        assert_eq!(tick_label(12.5), "12.5");
        assert_eq!(tick_label(1.0 / 3.0), "0.333");
        assert_eq!(tick_label(25000.0), "2.50e4");
    }
}
