//! Pictures of piles, as in the study's figures: free grains as filled disks on a white background, the
//! substrate row in a distinct colour, the orifice marked by a red bar under the gap, the aspect ratio kept.
//!
//! Every pile is drawn in its frame of axes with tick labels in d (x along the substrate, y up from its
//! centre line), with a scale bar (5 d, or 1 d for piles under 15 d) under the last pile, the orifice's gap
//! written under its bar, and a header line: the pile's label, what is known about it (its caption, e.g.
//! `w = 4 d · clogged, h = 6.7 d (h0 = 12.2 d)`) and, when an arch is marked ([`ArchMark`]), the arch's
//! caption. The arch's grains are drawn in orange (outlined in orange when the grains are coloured by a
//! value) and joined by a line from foot to foot.
//!
//! Grains can be coloured by their number of contacts or by the sum of the elastic normal forces k_n δ on them
//! (both found geometrically from the state, see [`crate::io::export::overlapping_pairs`]), with a colour-scale
//! legend; an optional tick from each centre to its rim shows the grain's orientation.
//!
//! One layout is drawn on two backends: PNG through tiny-skia (text rasterised with ab_glyph from the embedded
//! DejaVu Sans font, so no system font is needed) and SVG through the `svg` crate. The output file's extension
//! chooses the backend; [`render_pixmap`] draws in memory (the frames of a movie, [`crate::io::frames`]). In
//! the SVG, the drawing's furniture (axes, scale bar, orifice, arch line, legend) carries a `class` attribute
//! (`axes`, `scale`, `orifice`, `arch`, `legend`); the grains' disks and ticks carry none.

use std::collections::HashSet;
use std::path::Path;

use ab_glyph::{Font, FontRef, PxScale, ScaleFont};
use tiny_skia::{FillRule, Paint, PathBuilder, Pixmap, Rect, Stroke, Transform};

use crate::error::{Error, Result};
use crate::io::export::{
    contact_counts, elastic_force_sums, extension, overlapping_pairs, validate,
};
use crate::io::fsio::atomic_write;
use crate::state::{GrainId, Grains};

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

/// Options of [`render`], [`render_many`] and [`render_views`].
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
    /// Axes with tick labels in d around every pile and a scale bar (module docs).
    pub axes: bool,
    /// The world box every pile is drawn in, `[x0, x1, y0, y1]` in d; `None` fits each pile's grains. Grains
    /// whose centre lies outside are not drawn. The frames of a movie share one box so that they line up.
    pub view: Option<[f64; 4]>,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            by: ColourBy::None,
            k_n: 1000.0,
            ticks: false,
            width: 1600,
            title: None,
            axes: true,
            view: None,
        }
    }
}

/// Grains to highlight as the arch over the orifice (found by [`crate::protocol::arch::find_arch`]), in
/// chain order from the left foot to the right one, and what to say about them (e.g.
/// `arch: 7 grains, span 5.2 d`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ArchMark {
    /// Grain ids, left foot to right foot.
    pub grains: Vec<GrainId>,
    /// Shown in the pile's header, in the arch's colour.
    pub caption: String,
}

/// One pile of a picture and what is said about it.
#[derive(Clone, Debug)]
pub struct PileView<'a> {
    /// The grains.
    pub grains: &'a Grains,
    /// Its name (a `--label` or a file stem), first in its header; may be empty.
    pub label: String,
    /// What is known about it (model, L, grains, h0; w, outcome, h), after the label in grey; may be empty.
    pub caption: String,
    /// The arch to highlight.
    pub arch: Option<ArchMark>,
}

impl<'a> PileView<'a> {
    /// A pile with no header text and no arch.
    pub fn new(grains: &'a Grains) -> Self {
        Self {
            grains,
            label: String::new(),
            caption: String::new(),
            arch: None,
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
    render_views(&[PileView::new(grains)], opts, path)
}

/// Draws several piles in one picture (e.g. three piles of the same L), each with its label above it, at one
/// common scale and one common colour range. Piles wider than tall are stacked in a column sharing the x axis
/// (so x = 0 lines up), others are placed side by side in a row sharing the y axis.
pub fn render_many(piles: &[(&str, &Grains)], opts: &RenderOptions, path: &Path) -> Result<()> {
    let views: Vec<PileView> = piles
        .iter()
        .map(|(label, g)| PileView {
            label: label.to_string(),
            ..PileView::new(g)
        })
        .collect();
    render_views(&views, opts, path)
}

/// [`render_many`] with a caption and an arch per pile.
pub fn render_views(views: &[PileView], opts: &RenderOptions, path: &Path) -> Result<()> {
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
    let (panels, scene) = prepare(views, opts)?;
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

/// Draws the piles as [`render_views`] does for a PNG, into a pixmap in memory (opaque: every pixel has
/// alpha 255).
pub fn render_pixmap(views: &[PileView], opts: &RenderOptions) -> Result<Pixmap> {
    let (panels, scene) = prepare(views, opts)?;
    let mut c = PngCanvas::new(scene.width, scene.height)?;
    scene.draw(&panels, opts, &mut c);
    Ok(c.pixmap)
}

/// Checks the options and the piles, and lays them out.
fn prepare<'a>(views: &'a [PileView<'a>], opts: &RenderOptions) -> Result<(Vec<Panel<'a>>, Scene)> {
    check_options(opts)?;
    if views.is_empty() {
        return Err(Error::input("state", "no pile to draw"));
    }
    let mut panels = Vec::with_capacity(views.len());
    for v in views {
        validate(v.grains)?;
        if v.grains.is_empty() {
            return Err(Error::input(
                "state",
                format!("pile {:?} holds no grains: nothing to draw", v.label),
            ));
        }
        panels.push(Panel::new(v, opts));
    }
    let scene = Scene::layout(&panels, opts);
    Ok((panels, scene))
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
    if let Some(v) = opts.view {
        if !(v.iter().all(|c| c.is_finite()) && v[1] > v[0] && v[3] > v[2]) {
            return Err(Error::input(
                "view",
                format!("the box {v:?} is not [x0, x1, y0, y1] with x0 < x1 and y0 < y1"),
            ));
        }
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
const GREY_TEXT: Rgb = Rgb(0x55, 0x55, 0x55);
const AXIS: Rgb = Rgb(0x60, 0x60, 0x60);
const FREE_FILL: Rgb = Rgb(0x9d, 0xbc, 0xdc);
const FREE_EDGE: Rgb = Rgb(0x2b, 0x4a, 0x6f);
const COLOURED_EDGE: Rgb = Rgb(0x30, 0x30, 0x30);
const SUBSTRATE: Rgb = Rgb(0x6b, 0x6b, 0x6b);
const ORIFICE: Rgb = Rgb(0xd6, 0x27, 0x28);
/// The arch: orange fill, dark orange outline and chain.
const ARCH_FILL: Rgb = Rgb(0xf6, 0xa3, 0x3c);
const ARCH_EDGE: Rgb = Rgb(0xb8, 0x4a, 0x00);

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

/// The fill (RGB) of an arch grain in a picture without colouring ([`ColourBy::None`]).
pub fn arch_fill() -> [u8; 3] {
    [ARCH_FILL.0, ARCH_FILL.1, ARCH_FILL.2]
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
    End,
}

/// Drawing primitives in pixel coordinates (y down).
trait Canvas {
    /// The class of the elements drawn from now on (SVG only; `None`: the grains).
    fn class(&mut self, _class: Option<&'static str>) {}
    fn disk(&mut self, cx: f64, cy: f64, r: f64, fill: Rgb, edge: Option<(Rgb, f64)>);
    fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, colour: Rgb, width: f64);
    /// A polyline through `pts` (rounded joins and caps).
    fn polyline(&mut self, pts: &[(f64, f64)], colour: Rgb, width: f64);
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
        self.polyline(&[(x0, y0), (x1, y1)], colour, width);
    }

    fn polyline(&mut self, pts: &[(f64, f64)], colour: Rgb, width: f64) {
        let Some((first, rest)) = pts.split_first() else {
            return;
        };
        let mut pb = PathBuilder::new();
        pb.move_to(first.0 as f32, first.1 as f32);
        for p in rest {
            pb.line_to(p.0 as f32, p.1 as f32);
        }
        if let Some(path) = pb.finish() {
            let stroke = Stroke {
                width: width as f32,
                line_cap: tiny_skia::LineCap::Round,
                line_join: tiny_skia::LineJoin::Round,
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
            Anchor::End => x - width,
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
    class: Option<&'static str>,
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
        Self { doc, class: None }
    }
    fn add<N: svg::Node>(&mut self, mut node: N) {
        if let Some(c) = self.class {
            node.assign("class", c);
        }
        let doc = std::mem::replace(&mut self.doc, svg::Document::new());
        self.doc = doc.add(node);
    }
}

impl Canvas for SvgCanvas {
    fn class(&mut self, class: Option<&'static str>) {
        self.class = class;
    }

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

    fn polyline(&mut self, pts: &[(f64, f64)], colour: Rgb, width: f64) {
        let points: Vec<String> = pts
            .iter()
            .map(|p| format!("{},{}", c2(p.0), c2(p.1)))
            .collect();
        self.add(
            svg::node::element::Polyline::new()
                .set("points", points.join(" "))
                .set("fill", "none")
                .set("stroke", colour.hex())
                .set("stroke-width", c2(width))
                .set("stroke-linecap", "round")
                .set("stroke-linejoin", "round"),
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
            Anchor::End => "end",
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
    view: &'a PileView<'a>,
    /// Colour value per slot (contacts or force), when colouring.
    values: Option<Vec<f64>>,
    orifice: Option<(f64, f64)>,
    /// Slots of the arch's grains, in chain order.
    arch: Vec<usize>,
    /// World bounding box (x0, x1, y0, y1) including the orifice marker and a margin, or the view asked for.
    bbox: [f64; 4],
}

/// Height of the orifice bar, below the substrate, in d.
const BAR: f64 = 0.3;

impl<'a> Panel<'a> {
    fn new(view: &'a PileView<'a>, opts: &RenderOptions) -> Self {
        let g = view.grains;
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
        let orifice = orifice(g);
        let bbox = opts.view.unwrap_or_else(|| {
            let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for s in 0..g.len() {
                let r = g.radius[s];
                x0 = x0.min(g.x[s] - r);
                x1 = x1.max(g.x[s] + r);
                y0 = y0.min(g.y[s] - r);
                y1 = y1.max(g.y[s] + r);
            }
            if orifice.is_some() {
                y0 = y0.min(substrate_bottom(g) - 2.5 * BAR);
            }
            let margin = 0.5;
            [x0 - margin, x1 + margin, y0 - margin, y1 + margin]
        });
        let arch = view.arch.as_ref().map_or_else(Vec::new, |a| {
            a.grains.iter().filter_map(|&id| g.slot(id)).collect()
        });
        Self {
            view,
            values,
            orifice,
            arch,
            bbox,
        }
    }
    fn world_w(&self) -> f64 {
        self.bbox[1] - self.bbox[0]
    }
    fn world_h(&self) -> f64 {
        self.bbox[3] - self.bbox[2]
    }
    /// The header's pieces of text and their colours: label, caption, arch caption.
    fn header(&self) -> Vec<(String, Rgb, f64)> {
        let v = self.view;
        let mut out = Vec::new();
        if !v.label.is_empty() {
            out.push((v.label.clone(), TEXT, LABEL_SIZE));
        }
        if !v.caption.is_empty() {
            out.push((v.caption.clone(), GREY_TEXT, CAPTION_SIZE));
        }
        if let Some(a) = &v.arch {
            if !a.caption.is_empty() {
                out.push((a.caption.clone(), ARCH_EDGE, CAPTION_SIZE));
            }
        }
        out
    }
}

/// Lowest rim of the fixed grains (the substrate's underside).
fn substrate_bottom(g: &Grains) -> f64 {
    (g.n_free..g.len())
        .map(|s| g.y[s] - g.radius[s])
        .fold(f64::MAX, f64::min)
}

/// One line of a header: pieces of text at their x offsets from the panel's left edge.
type HeaderLine = Vec<(f64, String, Rgb, f64)>;

/// Pixel layout of one panel.
struct Frame {
    /// Pixel position (left, top) of the world box's top-left corner.
    origin: [f64; 2],
    /// The world box shown.
    bbox: [f64; 4],
    /// Header lines, drawn above the world box.
    header: Vec<HeaderLine>,
}

/// Pixel layout of a picture.
struct Scene {
    width: u32,
    height: u32,
    /// Pixels per d.
    scale: f64,
    /// Per panel.
    frames: Vec<Frame>,
    /// Which panel carries the scale bar.
    scale_bar_panel: usize,
    /// Top of the legend strip.
    legend_top: f64,
    /// Colour range (min, max) when colouring.
    range: Option<(f64, f64)>,
}

const PAD: f64 = 16.0;
const TITLE: f64 = 24.0;
const TITLE_SIZE: f64 = 18.0;
const LABEL_SIZE: f64 = 15.0;
const CAPTION_SIZE: f64 = 14.0;
const HEADER_LINE: f64 = 21.0;
/// Space between a header and the world box below it.
const HEADER_BELOW: f64 = 6.0;
/// Space between header pieces on one line.
const HEADER_GAP: f64 = 18.0;
const TICK_SIZE: f64 = 12.0;
/// The y axis's strip, left of the world box (tick labels).
const AXIS_LEFT: f64 = 40.0;
/// First line of the bottom strip: tick marks and their labels.
const AXIS_TICKS: f64 = 22.0;
/// Second line of the bottom strip: scale bar, orifice gap, axis units.
const AXIS_NOTES: f64 = 20.0;
const LEGEND: f64 = 74.0;
const MAX_PX: f64 = 16384.0;

impl Scene {
    fn layout(panels: &[Panel], opts: &RenderOptions) -> Self {
        let font = embedded_font();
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
        let axis_left = if opts.axes { AXIS_LEFT } else { 0.0 };
        let any_orifice = panels.iter().any(|p| p.orifice.is_some());
        let bottom = if opts.axes {
            AXIS_TICKS + AXIS_NOTES
        } else if any_orifice {
            AXIS_NOTES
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
        let (world_w, world_h) = if column {
            (u1 - u0, boxes.iter().map(|b| b[3] - b[2]).sum::<f64>())
        } else {
            (boxes.iter().map(|b| b[1] - b[0]).sum::<f64>(), u1 - u0)
        };
        let avail_w = width
            - 2.0 * PAD
            - if column {
                axis_left
            } else {
                gaps + n * axis_left
            };
        let mut scale = avail_w / world_w;
        // Headers wrap within their panel's width.
        let headers: Vec<Vec<HeaderLine>> = panels
            .iter()
            .zip(&boxes)
            .map(|(p, b)| wrap_header(&font, &p.header(), axis_left + (b[1] - b[0]) * scale))
            .collect();
        // A header keeps clear of the y axis's top tick label.
        let header_h = |lines: usize| {
            if lines == 0 {
                0.0
            } else {
                lines as f64 * HEADER_LINE + HEADER_BELOW
            }
        };
        let row_header = headers.iter().map(Vec::len).max().unwrap_or(0);
        let fixed_h = 2.0 * PAD
            + title_h
            + legend_h
            + if column {
                headers.iter().map(|h| header_h(h.len())).sum::<f64>() + n * bottom + gaps
            } else {
                header_h(row_header) + bottom
            };
        if world_h * scale > MAX_PX - fixed_h {
            scale = (MAX_PX - fixed_h) / world_h;
        }
        let mut frames = Vec::with_capacity(panels.len());
        let top0 = PAD + title_h;
        let (mut cx, mut cy) = (PAD, top0);
        for (b, header) in boxes.iter().zip(headers) {
            let (w, h) = ((b[1] - b[0]) * scale, (b[3] - b[2]) * scale);
            let hh = if column {
                header_h(header.len())
            } else {
                header_h(row_header)
            };
            frames.push(Frame {
                origin: [cx + axis_left, cy + hh],
                bbox: *b,
                header,
            });
            if column {
                cy += hh + h + bottom + PAD;
            } else {
                cx += axis_left + w + PAD;
            }
        }
        let content_bottom = if column {
            cy - PAD
        } else {
            top0 + header_h(row_header) + world_h * scale + bottom
        };
        let range = panels
            .iter()
            .filter_map(|p| p.values.as_ref().map(|v| (p, v)))
            .fold(None, |acc: Option<(f64, f64)>, (p, v)| {
                // The range covers free grains only: the substrate keeps its own colour.
                let m = v[..p.view.grains.n_free]
                    .iter()
                    .cloned()
                    .fold(0.0_f64, f64::max);
                Some((0.0, acc.map_or(m, |a| a.1.max(m))))
            });
        let range = range.map(|(lo, hi)| (lo, if hi > lo { hi } else { lo + 1.0 }));
        Self {
            width: opts.width,
            height: (content_bottom + legend_h + PAD).ceil() as u32,
            scale,
            frames,
            scale_bar_panel: if column { panels.len() - 1 } else { 0 },
            legend_top: content_bottom + 8.0,
            range,
        }
    }

    fn draw(&self, panels: &[Panel], opts: &RenderOptions, c: &mut dyn Canvas) {
        let s = self.scale;
        if let Some(t) = &opts.title {
            c.text(
                self.width as f64 / 2.0,
                PAD + TITLE - 6.0,
                TITLE_SIZE,
                TEXT,
                Anchor::Middle,
                t,
            );
        }
        let axis_left = if opts.axes { AXIS_LEFT } else { 0.0 };
        for (index, (p, f)) in panels.iter().zip(&self.frames).enumerate() {
            let g = p.view.grains;
            let (origin, b) = (f.origin, f.bbox);
            let to_px = |x: f64, y: f64| (origin[0] + (x - b[0]) * s, origin[1] + (b[3] - y) * s);
            let inside = |slot: usize| {
                (b[0]..=b[1]).contains(&g.x[slot]) && (b[2]..=b[3]).contains(&g.y[slot])
            };
            let n_lines = f.header.len() as f64;
            for (line, pieces) in f.header.iter().enumerate() {
                let y = origin[1] - HEADER_BELOW - (n_lines - line as f64) * HEADER_LINE + 15.0;
                for (dx, text, colour, size) in pieces {
                    c.text(
                        origin[0] - axis_left + dx,
                        y,
                        *size,
                        *colour,
                        Anchor::Start,
                        text,
                    );
                }
            }
            if opts.axes {
                c.class(Some("axes"));
                self.axes(f, c);
                c.class(None);
            }
            for k in g.n_free..g.len() {
                if !inside(k) {
                    continue;
                }
                let (px, py) = to_px(g.x[k], g.y[k]);
                c.disk(px, py, g.radius[k] * s, SUBSTRATE, None);
            }
            let edge_w = (0.04 * s).clamp(0.4, 2.0);
            let arch: HashSet<usize> = p.arch.iter().copied().collect();
            for k in 0..g.n_free {
                if !inside(k) {
                    continue;
                }
                let (px, py) = to_px(g.x[k], g.y[k]);
                let r = g.radius[k] * s;
                let in_arch = arch.contains(&k);
                let (fill, edge, w) = match (&p.values, self.range, in_arch) {
                    (Some(v), Some((lo, hi)), false) => {
                        (viridis((v[k] - lo) / (hi - lo)), COLOURED_EDGE, edge_w)
                    }
                    // A coloured arch grain keeps its colour inside a thick orange ring.
                    (Some(v), Some((lo, hi)), true) => (
                        viridis((v[k] - lo) / (hi - lo)),
                        ARCH_EDGE,
                        (0.14 * s).clamp(1.5, 5.0),
                    ),
                    (_, _, true) => (ARCH_FILL, ARCH_EDGE, (0.08 * s).clamp(1.0, 3.0)),
                    _ => (FREE_FILL, FREE_EDGE, edge_w),
                };
                // Draw the outline inside the disk so neighbours in contact stay distinct.
                c.disk(px, py, (r - w / 2.0).max(0.5), fill, Some((edge, w)));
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
            if p.arch.len() > 1 {
                // The chain from foot to foot, through the centres.
                let pts: Vec<(f64, f64)> = p.arch.iter().map(|&k| to_px(g.x[k], g.y[k])).collect();
                c.class(Some("arch"));
                c.polyline(&pts, ARCH_EDGE, (0.1 * s).clamp(1.2, 4.0));
                c.class(None);
            }
            let notes_y = origin[1]
                + (b[3] - b[2]) * s
                + if opts.axes { AXIS_TICKS } else { 0.0 }
                + AXIS_NOTES
                - 6.0;
            if let Some((l, r)) = p.orifice {
                c.class(Some("orifice"));
                let top = substrate_bottom(g) - 0.3 * BAR;
                let (x0, y0) = to_px(l, top);
                let (x1, _) = to_px(r, top);
                let h = (BAR * s).clamp(3.0, 10.0);
                c.rect(x0, y0, (x1 - x0).max(2.0), h, ORIFICE);
                c.text(
                    (x0 + x1) / 2.0,
                    notes_y,
                    TICK_SIZE,
                    ORIFICE,
                    Anchor::Middle,
                    &format!("orifice gap {:.2} d", r - l),
                );
                c.class(None);
            }
            if opts.axes {
                c.class(Some("axes"));
                c.text(
                    origin[0] + (b[1] - b[0]) * s,
                    notes_y,
                    TICK_SIZE,
                    GREY_TEXT,
                    Anchor::End,
                    "x, y in d",
                );
                c.class(None);
                if index == self.scale_bar_panel {
                    c.class(Some("scale"));
                    self.scale_bar(f, notes_y, c);
                    c.class(None);
                }
            }
        }
        if let Some((lo, hi)) = self.range {
            let has_orifice = panels.iter().any(|p| p.orifice.is_some());
            let has_arch = panels.iter().any(|p| !p.arch.is_empty());
            c.class(Some("legend"));
            self.legend(opts, lo, hi, has_orifice, has_arch, c);
            c.class(None);
        }
    }

    /// The frame's axes: a line along the bottom and the left of the world box, ticks at round multiples of
    /// d with their labels.
    fn axes(&self, f: &Frame, c: &mut dyn Canvas) {
        let s = self.scale;
        let (o, b) = (f.origin, f.bbox);
        let (w, h) = ((b[1] - b[0]) * s, (b[3] - b[2]) * s);
        let (left, bottom) = (o[0], o[1] + h);
        c.line(left, bottom, left + w, bottom, AXIS, 1.0);
        c.line(left, o[1], left, bottom, AXIS, 1.0);
        let step = axis_step(s);
        let ticks = |lo: f64, hi: f64| {
            let (k0, k1) = ((lo / step).ceil() as i64, (hi / step).floor() as i64);
            (k0..=k1).map(move |k| k as f64 * step)
        };
        for x in ticks(b[0], b[1]) {
            let px = left + (x - b[0]) * s;
            c.line(px, bottom, px, bottom + 4.0, AXIS, 1.0);
            c.text(
                px,
                bottom + 16.0,
                TICK_SIZE,
                GREY_TEXT,
                Anchor::Middle,
                &axis_label(x),
            );
        }
        for y in ticks(b[2], b[3]) {
            let py = o[1] + (b[3] - y) * s;
            c.line(left - 4.0, py, left, py, AXIS, 1.0);
            c.text(
                left - 6.0,
                py + 4.0,
                TICK_SIZE,
                GREY_TEXT,
                Anchor::End,
                &axis_label(y),
            );
        }
    }

    /// A bar of 5 d (1 d for piles narrower than 15 d) with a mark every d, at the left of the notes line.
    fn scale_bar(&self, f: &Frame, baseline: f64, c: &mut dyn Canvas) {
        let s = self.scale;
        let d = if f.bbox[1] - f.bbox[0] >= 15.0 {
            5.0
        } else {
            1.0
        };
        let (x0, len) = (f.origin[0], d * s);
        let y = baseline - 4.0;
        c.rect(x0, y - 2.0, len, 4.0, TEXT);
        for k in 0..=(d as usize) {
            let x = x0 + k as f64 * s;
            let tall = k == 0 || k == d as usize;
            c.line(x, y - if tall { 6.0 } else { 4.0 }, x, y + 2.0, TEXT, 1.0);
        }
        c.text(
            x0 + len + 6.0,
            baseline,
            TICK_SIZE,
            TEXT,
            Anchor::Start,
            &format!("{d} d"),
        );
    }

    /// Colour bar with caption and tick labels, bottom left.
    fn legend(
        &self,
        opts: &RenderOptions,
        lo: f64,
        hi: f64,
        has_orifice: bool,
        has_arch: bool,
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
            let key = |c: &mut dyn Canvas, row: f64, label: &str| {
                c.text(
                    kx + 18.0,
                    bar_y + bar_h / 2.0 + 4.0 + row * 16.0,
                    12.0,
                    TEXT,
                    Anchor::Start,
                    label,
                );
            };
            c.disk(kx + 6.0, bar_y + bar_h / 2.0, 6.0, SUBSTRATE, None);
            key(c, 0.0, "substrate");
            let mut row = 1.0;
            if has_orifice {
                c.rect(
                    kx,
                    bar_y + bar_h / 2.0 + row * 16.0 - 2.5,
                    12.0,
                    5.0,
                    ORIFICE,
                );
                key(c, row, "orifice");
                row += 1.0;
            }
            if has_arch {
                c.disk(
                    kx + 6.0,
                    bar_y + bar_h / 2.0 + row * 16.0,
                    5.0,
                    WHITE,
                    Some((ARCH_EDGE, 2.0)),
                );
                key(c, row, "arch");
            }
        }
    }
}

/// Splits a header's pieces into lines no wider than `width` pixels (a piece wider than that gets a line of
/// its own).
fn wrap_header(
    font: &FontRef<'static>,
    pieces: &[(String, Rgb, f64)],
    width: f64,
) -> Vec<HeaderLine> {
    let mut lines: Vec<HeaderLine> = Vec::new();
    let mut x = 0.0;
    for (text, colour, size) in pieces {
        let w = text_width(font, *size, text);
        match lines.last_mut() {
            Some(line) if x + HEADER_GAP + w <= width => {
                x += HEADER_GAP;
                line.push((x, text.clone(), *colour, *size));
                x += w;
            }
            _ => {
                lines.push(vec![(0.0, text.clone(), *colour, *size)]);
                x = w;
            }
        }
    }
    lines
}

/// The step between axis ticks: the smallest of 1, 2, 5 × 10^k d that puts ticks at least 44 pixels apart.
fn axis_step(px_per_d: f64) -> f64 {
    let min = 44.0 / px_per_d;
    let mag = 10f64.powf(min.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|&s| s >= min * (1.0 - 1e-9))
        .unwrap_or(10.0 * mag)
}

/// An axis tick label: the value with the digits its step needs, a true minus sign for negative values.
fn axis_label(v: f64) -> String {
    let s = tick_label(v);
    match s.strip_prefix('-') {
        Some(rest) => format!("−{rest}"),
        None => s,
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
    fn axis_steps_keep_ticks_apart() {
        assert_eq!(axis_step(60.0), 1.0);
        assert_eq!(axis_step(15.0), 5.0);
        assert_eq!(axis_step(4.0), 20.0);
        assert_eq!(axis_step(44.0), 1.0);
        assert_eq!(axis_step(300.0), 0.2);
        assert_eq!(axis_label(-20.0), "−20");
        assert_eq!(axis_label(0.5), "0.5");
    }

    #[test]
    fn headers_wrap_within_the_panel() {
        let font = embedded_font();
        let pieces = vec![
            ("label".to_string(), TEXT, LABEL_SIZE),
            (
                "a long caption of the pile".to_string(),
                GREY_TEXT,
                CAPTION_SIZE,
            ),
            ("arch".to_string(), ARCH_EDGE, CAPTION_SIZE),
        ];
        assert_eq!(wrap_header(&font, &pieces, 2000.0).len(), 1);
        let w = |k: usize| text_width(&font, pieces[k].2, &pieces[k].0);
        // Room for the caption and the arch on one line, not for the label and the caption.
        let width = w(1) + HEADER_GAP + w(2) + 1.0;
        assert!(w(0) + HEADER_GAP + w(1) > width);
        let narrow = wrap_header(&font, &pieces, width);
        assert_eq!(narrow.len(), 2, "{narrow:?}");
        assert_eq!(narrow[1][0].1, "a long caption of the pile");
        assert_eq!(narrow[1][1].1, "arch");
        assert_eq!(narrow[1][1].0, w(1) + HEADER_GAP);
        assert!(wrap_header(&font, &[], 100.0).is_empty());
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick_label(0.0), "0");
        assert_eq!(tick_label(12.5), "12.5");
        assert_eq!(tick_label(1.0 / 3.0), "0.333");
        assert_eq!(tick_label(25000.0), "2.50e4");
    }
}
