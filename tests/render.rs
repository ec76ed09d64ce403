//! Pictures of piles: the layout is read back from the SVG (circles, bars, lines, text) and checked against the
//! state; the PNG is checked to draw the same layout pixel for pixel at grain centres and on the orifice bar.
//! Set GRANPILE_KEEP_OUTPUTS=DIR to keep the pictures for a look.

#[path = "common/outputs_pile.rs"]
mod pile;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use granpile::error::Error;
use granpile::io::export::{contact_counts, elastic_force_sums, overlapping_pairs};
use granpile::io::render::{
    arch_fill, colour_scale, orifice, render, render_many, render_views, ArchMark, ColourBy,
    PileView, RenderOptions,
};
use granpile::protocol::arch::find_arch;
use granpile::state::{GrainSpec, Grains};
use svg::node::element::tag;
use svg::parser::Event;
use tiny_skia::Pixmap;

#[derive(Debug)]
struct Shape {
    tag: String,
    attrs: HashMap<String, String>,
}

impl Shape {
    fn f(&self, k: &str) -> f64 {
        self.attrs[k].parse().unwrap()
    }
}

/// Shapes in drawing order, texts, and the picture size.
struct Svg {
    shapes: Vec<Shape>,
    texts: Vec<String>,
    size: (f64, f64),
}

impl Svg {
    fn read(path: &Path) -> Self {
        let content = std::fs::read_to_string(path).unwrap();
        let mut shapes = Vec::new();
        let mut texts = Vec::new();
        let mut size = (0.0, 0.0);
        let mut in_text = false;
        for ev in svg::read(&content).unwrap() {
            match ev {
                Event::Tag(name, ty, attributes) => {
                    let attrs: HashMap<String, String> = attributes
                        .iter()
                        .map(|(k, v)| (k.clone(), v.to_string()))
                        .collect();
                    if name == tag::SVG && ty == tag::Type::Start {
                        size = (
                            attrs["width"].parse().unwrap(),
                            attrs["height"].parse().unwrap(),
                        );
                    }
                    if name == tag::Text {
                        in_text = ty == tag::Type::Start;
                    }
                    if ty != tag::Type::End {
                        shapes.push(Shape {
                            tag: name.to_string(),
                            attrs,
                        });
                    }
                }
                Event::Text(t) if in_text => texts.push(t.to_string()),
                _ => {}
            }
        }
        Svg {
            shapes,
            texts,
            size,
        }
    }
    /// The shapes of the grains: those without a `class` (the furniture has one).
    fn of(&self, tag: &str) -> Vec<&Shape> {
        self.shapes
            .iter()
            .filter(|s| s.tag == tag && !s.attrs.contains_key("class"))
            .collect()
    }
    /// The furniture of one class (`axes`, `scale`, `orifice`, `arch`, `legend`).
    fn class(&self, tag: &str, class: &str) -> Vec<&Shape> {
        self.shapes
            .iter()
            .filter(|s| s.tag == tag && s.attrs.get("class").is_some_and(|c| c == class))
            .collect()
    }
}

/// World → pixel map of one panel: px = ox + s x, py = oy − s y.
struct Map {
    s: f64,
    ox: f64,
    oy: f64,
}

impl Map {
    fn px(&self, x: f64, y: f64) -> (f64, f64) {
        (self.ox + self.s * x, self.oy - self.s * y)
    }
}

/// Fits the map from the circles of the grains (substrate first, then free grains, as drawn) and checks that
/// every grain is drawn where the one map puts it: the same scale along x and y, y pointing up.
fn fit_map(g: &Grains, circles: &[&Shape]) -> Map {
    assert!(circles.len() >= g.len());
    let slot_of_circle: Vec<usize> = (g.n_free..g.len()).chain(0..g.n_free).collect();
    let at = |slot: usize| {
        let c = circles[slot_of_circle.iter().position(|&s| s == slot).unwrap()];
        (c.f("cx"), c.f("cy"))
    };
    // The two outermost substrate grains (slots of fixed grains are not in x order).
    let by_x = |a: &usize, b: &usize| g.x[*a].total_cmp(&g.x[*b]);
    let a = (g.n_free..g.len()).min_by(by_x).unwrap();
    let b = (g.n_free..g.len()).max_by(by_x).unwrap();
    let s = (at(b).0 - at(a).0) / (g.x[b] - g.x[a]);
    let (lo, hi) = (0, g.n_free - 1); // bottom-left and top free grains
    let s_y = (at(lo).1 - at(hi).1) / (g.y[hi] - g.y[lo]);
    assert!(
        (s_y / s - 1.0).abs() < 1e-3,
        "x scale {s} px/d, y scale {s_y} px/d: aspect ratio not kept"
    );
    let m = Map {
        s,
        ox: at(a).0 - s * g.x[a],
        oy: at(a).1 + s * g.y[a],
    };
    for (k, &slot) in slot_of_circle.iter().enumerate() {
        let (px, py) = m.px(g.x[slot], g.y[slot]);
        let c = circles[k];
        assert!(
            (c.f("cx") - px).abs() < 0.02 && (c.f("cy") - py).abs() < 0.02,
            "grain slot {slot}"
        );
        // Substrate disks are drawn at their radius (half a pixel at least), free ones with the outline
        // inside their radius.
        let r = g.radius[slot] * m.s;
        let rc = c.f("r");
        if g.is_free(slot) {
            assert!(
                rc < r + 0.01 && rc > r - 2.0,
                "free radius {rc} px vs {r} px"
            );
        } else {
            assert!(
                (rc - r.max(0.5)).abs() < 0.01,
                "substrate radius {rc} px vs {r} px"
            );
        }
    }
    m
}

fn out(dir: &Path, name: &str) -> PathBuf {
    dir.join(name)
}

fn hex(c: [u8; 3]) -> String {
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

fn pixel(p: &Pixmap, x: f64, y: f64) -> [u8; 3] {
    let c = p.pixel(x.floor() as u32, y.floor() as u32).unwrap();
    assert_eq!(c.alpha(), 255);
    [c.red(), c.green(), c.blue()]
}

fn parse_hex(s: &str) -> [u8; 3] {
    let v = |k: usize| u8::from_str_radix(&s[1 + 2 * k..3 + 2 * k], 16).unwrap();
    [v(0), v(1), v(2)]
}

/// The orifice bar: the rectangle under the substrate spanning the orifice's rims.
fn orifice_bar<'a>(svg: &'a Svg, m: &Map, (l, r): (f64, f64)) -> Option<&'a Shape> {
    let (x0, y_sub) = m.px(l, 0.0);
    let (x1, _) = m.px(r, 0.0);
    svg.class("rect", "orifice").into_iter().find(|s| {
        s.attrs.contains_key("x")
            && (s.f("x") - x0).abs() < 0.02
            && (s.f("width") - (x1 - x0)).abs() < 0.05
            && s.f("y") > y_sub
    })
}

#[test]
fn orifice_is_the_largest_substrate_gap() {
    let g = pile::pile(true);
    let (l, r) = orifice(&g).unwrap();
    // Neighbours of the gap: substrate grains k = ±10, rims at ±(10 d_s − d_s/2).
    assert!((l - (-10.0 * pile::D_S + pile::D_S / 2.0)).abs() < 1e-12);
    assert!((r - (10.0 * pile::D_S - pile::D_S / 2.0)).abs() < 1e-12);
    assert_eq!(orifice(&pile::pile(false)), None);

    // A gap off centre, wider than the central one, wins.
    let mut g = pile::pile(true);
    let far: Vec<u32> = (g.n_free..g.len())
        .filter(|&s| (g.x[s] - 4.0).abs() < 1.2)
        .map(|s| g.id[s])
        .collect();
    for id in far {
        g.remove(id);
    }
    let (l, r) = orifice(&g).unwrap();
    assert!(l > 2.0 && r < 6.0 && r - l > 2.0, "({l}, {r})");

    let mut lone = Grains::new();
    lone.push(&GrainSpec::at_rest([0.0, 0.0], 0.05, 0.0, true));
    lone.push(&GrainSpec::at_rest([0.0, 0.6], 0.5, 1.0, false));
    assert_eq!(orifice(&lone), None);
}

#[test]
fn svg_and_png_draw_the_pile_to_scale_with_the_orifice_marked() {
    let dir = tempfile::tempdir().unwrap();
    let g = pile::pile(true);
    let opts = RenderOptions {
        width: 800,
        ..RenderOptions::default()
    };
    let (svg_path, png_path) = (out(dir.path(), "pile.svg"), out(dir.path(), "pile.png"));
    render(&g, &opts, &svg_path).unwrap();
    render(&g, &opts, &png_path).unwrap();
    pile::keep(&svg_path);
    pile::keep(&png_path);

    let svg = Svg::read(&svg_path);
    let circles = svg.of("circle");
    assert_eq!(circles.len(), g.len(), "one disk per grain, nothing else");
    assert_eq!(svg.size.0, 800.0);
    assert!(
        svg.size.1 < svg.size.0,
        "a pile wider than tall gives a landscape picture"
    );
    let m = fit_map(&g, &circles);
    // The whole substrate (12.1 d) fits in the width, beside the y axis's labels.
    assert!(m.s * 12.1 < 800.0 && m.s * 12.1 > 620.0, "{} px/d", m.s);

    // Free grains share one fill, the substrate another.
    let fills = |r: std::ops::Range<usize>| -> Vec<&String> {
        r.map(|k| &circles[k].attrs["fill"]).collect()
    };
    let n_fixed = g.len() - g.n_free;
    let sub = fills(0..n_fixed);
    let free = fills(n_fixed..g.len());
    assert!(sub.iter().all(|f| *f == sub[0]) && free.iter().all(|f| *f == free[0]));
    assert_ne!(sub[0], free[0]);

    let gap = orifice(&g).unwrap();
    let bar = orifice_bar(&svg, &m, gap).expect("a bar under the orifice");
    assert!(svg
        .texts
        .iter()
        .any(|t| t == &format!("orifice gap {:.2} d", gap.1 - gap.0)));

    // The PNG has the same layout: pixel colours at grain centres are the SVG fills.
    let png = Pixmap::decode_png(&std::fs::read(&png_path).unwrap()).unwrap();
    assert_eq!((png.width() as f64, png.height() as f64), svg.size);
    assert_eq!(pixel(&png, 1.0, 1.0), [255, 255, 255], "white background");
    for slot in 0..g.len() {
        let (px, py) = m.px(g.x[slot], g.y[slot]);
        let want = if g.is_free(slot) { free[0] } else { sub[0] };
        assert_eq!(pixel(&png, px, py), parse_hex(want), "slot {slot}");
    }
    let [r, gr, b] = pixel(
        &png,
        bar.f("x") + bar.f("width") / 2.0,
        bar.f("y") + bar.f("height") / 2.0,
    );
    assert!(
        r > 200 && gr < 80 && b < 80,
        "the orifice bar is red: {r} {gr} {b}"
    );
    // Above the bar, in the gap between substrate disks: background.
    let (gx, gy) = m.px(0.0, 0.0);
    assert_eq!(pixel(&png, gx, gy), [255, 255, 255]);
}

#[test]
fn a_closed_substrate_has_no_marker() {
    let dir = tempfile::tempdir().unwrap();
    let g = pile::pile(false);
    let p = out(dir.path(), "closed.svg");
    render(&g, &RenderOptions::default(), &p).unwrap();
    let svg = Svg::read(&p);
    // Only the background rectangle, and no orifice.
    assert_eq!(svg.of("rect").len(), 1);
    assert!(svg.class("rect", "orifice").is_empty());
    assert!(svg.texts.iter().all(|t| !t.starts_with("orifice")));
    fit_map(&g, &svg.of("circle"));
}

#[test]
fn colour_by_contacts_follows_the_geometric_counts() {
    let dir = tempfile::tempdir().unwrap();
    let g = pile::pile(true);
    let counts = contact_counts(&g, &overlapping_pairs(&g));
    let max = *counts[..g.n_free].iter().max().unwrap();
    let min = *counts[..g.n_free].iter().min().unwrap();
    assert!(
        max > min,
        "the fixture has grains with different contact numbers"
    );
    let opts = RenderOptions {
        by: ColourBy::Contacts,
        width: 800,
        ..RenderOptions::default()
    };
    let (svg_path, png_path) = (
        out(dir.path(), "contacts.svg"),
        out(dir.path(), "contacts.png"),
    );
    render(&g, &opts, &svg_path).unwrap();
    render(&g, &opts, &png_path).unwrap();
    pile::keep(&png_path);
    pile::keep(&svg_path);
    let svg = Svg::read(&svg_path);
    let circles = svg.of("circle");
    let m = fit_map(&g, &circles);
    let n_fixed = g.len() - g.n_free;
    for slot in 0..g.n_free {
        let want = hex(colour_scale(counts[slot] as f64 / max as f64));
        assert_eq!(
            circles[n_fixed + slot].attrs["fill"],
            want,
            "slot {slot}, {} contacts",
            counts[slot]
        );
    }
    // Legend: caption and one label per contact number.
    assert!(svg.texts.iter().any(|t| t == "contacts per grain"));
    for c in 0..=max {
        assert!(
            svg.texts.iter().any(|t| t == &c.to_string()),
            "legend label {c}"
        );
    }
    // PNG: the grains carry the same colours, and the legend below the pile shows both ends of the scale.
    let png = Pixmap::decode_png(&std::fs::read(&png_path).unwrap()).unwrap();
    for (slot, &count) in counts[..g.n_free].iter().enumerate() {
        let (px, py) = m.px(g.x[slot], g.y[slot]);
        assert_eq!(pixel(&png, px, py), colour_scale(count as f64 / max as f64));
    }
    let below = m.px(0.0, -1.0).1 as u32;
    let legend_has = |c: [u8; 3]| {
        (below..png.height())
            .any(|y| (0..png.width()).any(|x| pixel(&png, x as f64, y as f64) == c))
    };
    assert!(legend_has(colour_scale(0.0)) && legend_has(colour_scale(1.0)));
    let plain = out(dir.path(), "plain.png");
    render(
        &g,
        &RenderOptions {
            width: 800,
            ..RenderOptions::default()
        },
        &plain,
    )
    .unwrap();
    let plain = Pixmap::decode_png(&std::fs::read(&plain).unwrap()).unwrap();
    assert!(png.height() > plain.height(), "the legend adds a strip");
}

#[test]
fn colour_by_force_follows_the_elastic_forces() {
    let dir = tempfile::tempdir().unwrap();
    let g = pile::pile(true);
    let k_n = 1000.0;
    let f = elastic_force_sums(&g, &overlapping_pairs(&g), k_n);
    let max = f[..g.n_free].iter().cloned().fold(0.0, f64::max);
    assert!(max > 0.0);
    let opts = RenderOptions {
        by: ColourBy::Force,
        k_n,
        ..RenderOptions::default()
    };
    let p = out(dir.path(), "force.svg");
    render(&g, &opts, &p).unwrap();
    let png = out(dir.path(), "force.png");
    render(&g, &opts, &png).unwrap();
    pile::keep(&png);
    let svg = Svg::read(&p);
    let circles = svg.of("circle");
    fit_map(&g, &circles);
    let n_fixed = g.len() - g.n_free;
    for slot in 0..g.n_free {
        assert_eq!(
            circles[n_fixed + slot].attrs["fill"],
            hex(colour_scale(f[slot] / max))
        );
    }
    assert!(
        svg.texts.iter().any(|t| t.contains("k_n = 1000")),
        "{:?}",
        svg.texts
    );
}

#[test]
fn orientation_ticks_point_along_the_angle() {
    let dir = tempfile::tempdir().unwrap();
    let g = pile::pile(true);
    let opts = RenderOptions {
        ticks: true,
        width: 800,
        ..RenderOptions::default()
    };
    let (svg_path, png_path) = (out(dir.path(), "ticks.svg"), out(dir.path(), "ticks.png"));
    render(&g, &opts, &svg_path).unwrap();
    render(&g, &opts, &png_path).unwrap();
    pile::keep(&png_path);
    let svg = Svg::read(&svg_path);
    let m = fit_map(&g, &svg.of("circle"));
    let lines = svg.of("line");
    assert_eq!(lines.len(), g.n_free);
    let png = Pixmap::decode_png(&std::fs::read(&png_path).unwrap()).unwrap();
    for (slot, l) in lines.iter().enumerate() {
        let (cx, cy) = m.px(g.x[slot], g.y[slot]);
        assert!((l.f("x1") - cx).abs() < 0.02 && (l.f("y1") - cy).abs() < 0.02);
        let (dx, dy) = (l.f("x2") - cx, l.f("y2") - cy);
        let a = g.angle[slot];
        let len = (dx * dx + dy * dy).sqrt();
        // Pixel y points down: the tick goes along (cos a, −sin a).
        assert!((dx / len - a.cos()).abs() < 1e-3 && (dy / len + a.sin()).abs() < 1e-3);
        assert!(len > 0.5 * g.radius[slot] * m.s && len < g.radius[slot] * m.s);
        let [r, gr, b] = pixel(&png, cx + 0.5 * dx, cy + 0.5 * dy);
        assert!(
            r < 90 && gr < 90 && b < 90,
            "tick pixel of slot {slot} is dark: {r} {gr} {b}"
        );
    }
}

#[test]
fn several_piles_share_scale_and_x_axis() {
    let dir = tempfile::tempdir().unwrap();
    let a = pile::pile(true);
    let b = pile::pile(false);
    let mut c = pile::pile(true);
    // Fewer grains: the top two rows gone.
    let top: Vec<u32> = (0..c.n_free)
        .filter(|&s| c.y[s] > 2.0)
        .map(|s| c.id[s])
        .collect();
    for id in top {
        c.remove(id);
    }
    let piles = [("sample 1", &a), ("sample 2", &b), ("sample 3", &c)];
    let opts = RenderOptions {
        by: ColourBy::Contacts,
        title: Some("three piles".into()),
        width: 900,
        ..RenderOptions::default()
    };
    let svg_path = out(dir.path(), "many.svg");
    let png_path = out(dir.path(), "many.png");
    render_many(&piles, &opts, &svg_path).unwrap();
    render_many(&piles, &opts, &png_path).unwrap();
    pile::keep(&svg_path);
    pile::keep(&png_path);
    let svg = Svg::read(&svg_path);
    for label in ["sample 1", "sample 2", "sample 3", "three piles"] {
        assert!(svg.texts.iter().any(|t| t == label), "{label}");
    }
    let circles = svg.of("circle");
    let mut start = 0;
    let mut maps = Vec::new();
    for (_, g) in piles {
        maps.push(fit_map(g, &circles[start..start + g.len()]));
        start += g.len();
    }
    for m in &maps[1..] {
        assert!((m.s - maps[0].s).abs() < 1e-6, "one scale");
        assert!((m.ox - maps[0].ox).abs() < 0.02, "x = 0 lines up");
    }
    assert!(
        maps[0].oy < maps[1].oy && maps[1].oy < maps[2].oy,
        "stacked top to bottom"
    );
    // One colour range over all piles.
    let max = piles
        .iter()
        .flat_map(|(_, g)| contact_counts(g, &overlapping_pairs(g))[..g.n_free].to_vec())
        .max()
        .unwrap();
    let counts_c = contact_counts(&c, &overlapping_pairs(&c));
    let first_c = a.len() + b.len() + (c.len() - c.n_free);
    for slot in 0..c.n_free {
        assert_eq!(
            circles[first_c + slot].attrs["fill"],
            hex(colour_scale(counts_c[slot] as f64 / max as f64))
        );
    }
    let png = Pixmap::decode_png(&std::fs::read(&png_path).unwrap()).unwrap();
    assert_eq!((png.width() as f64, png.height() as f64), svg.size);
}

fn input_field(e: Error) -> String {
    match e {
        Error::Input { field, .. } => field,
        other => panic!("expected an input error, got {other}"),
    }
}

#[test]
fn bad_inputs_name_the_field_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let g = pile::pile(true);
    let o = RenderOptions::default();
    for name in ["pile.jpg", "pile", "pile.pdf"] {
        let p = out(dir.path(), name);
        assert_eq!(input_field(render(&g, &o, &p).unwrap_err()), "--out");
    }
    let p = out(dir.path(), "pile.png");
    let narrow = RenderOptions {
        width: 10,
        ..o.clone()
    };
    assert_eq!(input_field(render(&g, &narrow, &p).unwrap_err()), "--width");
    let soft = RenderOptions {
        by: ColourBy::Force,
        k_n: 0.0,
        ..o.clone()
    };
    assert_eq!(input_field(render(&g, &soft, &p).unwrap_err()), "--kn");
    let mut broken = g.clone();
    broken.x[0] = f64::NAN;
    assert_eq!(input_field(render(&broken, &o, &p).unwrap_err()), "state");
    assert_eq!(
        input_field(render(&Grains::new(), &o, &p).unwrap_err()),
        "state"
    );
    assert_eq!(input_field(render_many(&[], &o, &p).unwrap_err()), "state");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn axes_scale_bar_and_header_say_where_and_what() {
    let dir = tempfile::tempdir().unwrap();
    let g = pile::pile(true);
    let view = PileView {
        label: "sample".into(),
        caption: "w = 2 d · clogged, h = 4.3 d (h0 = 4.3 d)".into(),
        ..PileView::new(&g)
    };
    let opts = RenderOptions {
        width: 800,
        title: Some("a title".into()),
        ..RenderOptions::default()
    };
    let (svg_path, png_path) = (out(dir.path(), "axes.svg"), out(dir.path(), "axes.png"));
    render_views(std::slice::from_ref(&view), &opts, &svg_path).unwrap();
    render_views(std::slice::from_ref(&view), &opts, &png_path).unwrap();
    pile::keep(&svg_path);
    pile::keep(&png_path);
    let svg = Svg::read(&svg_path);
    for t in [
        "a title",
        "sample",
        "w = 2 d · clogged, h = 4.3 d (h0 = 4.3 d)",
        "x, y in d",
    ] {
        assert!(svg.texts.iter().any(|x| x == t), "{t:?} in {:?}", svg.texts);
    }
    let m = fit_map(&g, &svg.of("circle"));
    // Tick labels every d (the pile is 60 px/d wide): under the x axis at their x, left of the y axis at
    // their y; negative values with a true minus sign.
    let texts: Vec<&Shape> = svg.class("text", "axes");
    let label_at = |label: &str| texts.iter().find(|t| svg_text(&svg, t) == label).copied();
    for x in [-6.0_f64, -1.0, 0.0, 3.0, 6.0] {
        let label = if x < 0.0 {
            format!("−{}", -x)
        } else {
            format!("{x}")
        };
        let t = label_at(&label).unwrap_or_else(|| panic!("x tick {label}"));
        assert!((t.f("x") - m.px(x, 0.0).0).abs() < 0.05, "tick {label}");
    }
    let (_, y0) = m.px(0.0, 0.0);
    let five = texts
        .iter()
        .filter(|t| svg_text(&svg, t) == "4")
        .map(|t| t.f("y"))
        .collect::<Vec<_>>();
    assert!(
        five.iter()
            .any(|&y| (y - 4.0 - m.px(0.0, 4.0).1).abs() < 0.05),
        "y tick 4 at its height: {five:?}"
    );
    // The axis lines: one along the bottom, below the substrate; one up the left side.
    let lines = svg.class("line", "axes");
    assert!(lines
        .iter()
        .any(|l| l.f("y1") == l.f("y2") && l.f("y1") > y0 && l.f("x2") - l.f("x1") > 12.0 * m.s));
    assert!(lines
        .iter()
        .any(|l| l.f("x1") == l.f("x2") && l.f("y1") - l.f("y2") < -4.0 * m.s));
    // The scale bar: 1 d for a pile narrower than 15 d, as long as one d on the axes.
    let bar = svg.class("rect", "scale");
    assert_eq!(bar.len(), 1);
    assert!(
        (bar[0].f("width") - m.s).abs() < 0.05,
        "{} px",
        bar[0].f("width")
    );
    assert!(svg.texts.iter().any(|t| t == "1 d"));
    // The PNG: the axis line is drawn in grey under the pile.
    let png = Pixmap::decode_png(&std::fs::read(&png_path).unwrap()).unwrap();
    let axis_y = lines
        .iter()
        .find(|l| l.f("y1") == l.f("y2"))
        .unwrap()
        .f("y1");
    let [r, gr, b] = pixel(&png, m.px(2.5, 0.0).0, axis_y);
    assert!(r < 200 && r == gr && gr == b, "axis pixel {r} {gr} {b}");
    // Without axes: none of that.
    let bare = RenderOptions {
        axes: false,
        ..opts
    };
    render_views(&[view], &bare, &svg_path).unwrap();
    let svg = Svg::read(&svg_path);
    assert!(svg.class("line", "axes").is_empty() && svg.class("rect", "scale").is_empty());
}

/// The text content of a `<text>` shape (texts are read in drawing order).
fn svg_text(svg: &Svg, shape: &Shape) -> String {
    let k = svg
        .shapes
        .iter()
        .filter(|s| s.tag == "text")
        .position(|s| std::ptr::eq(s, shape))
        .unwrap();
    svg.texts[k].clone()
}

/// A hand-built clog: a substrate with a 2 d gap, an arch of five grains over it and two grains above.
fn arch_pile() -> Grains {
    let mut g = Grains::new();
    for k in -40..=40 {
        let x = k as f64 * 0.1;
        if x.abs() >= 1.0 {
            g.push(&GrainSpec::at_rest([x, 0.0], 0.05, 0.0, true));
        }
    }
    // Lowest first and highest last (the map fit reads them there); the first grain rests alone.
    for (x, y) in [
        (-2.6, 0.54),
        (-1.4, 0.54),
        (-0.73, 1.25),
        (0.0, 1.55),
        (0.73, 1.25),
        (1.4, 0.54),
        (0.0, 2.54),
    ] {
        g.push(&GrainSpec::at_rest([x, y], 0.5, 1.0, false));
    }
    g
}

/// Distance from p to the segment ab.
fn to_segment(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let t = (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
    ((p.0 - a.0 - t * dx).powi(2) + (p.1 - a.1 - t * dy).powi(2)).sqrt()
}

#[test]
fn the_arch_is_highlighted_grain_by_grain() {
    let dir = tempfile::tempdir().unwrap();
    let g = arch_pile();
    let arch = find_arch(&g).expect("the hand-built arch spans the gap");
    assert_eq!(arch.grains.len(), 5);
    let caption = format!(
        "arch: {} grains, span {:.1} d",
        arch.grains.len(),
        arch.span
    );
    let view = PileView {
        arch: Some(ArchMark {
            grains: arch.grains.clone(),
            caption: caption.clone(),
        }),
        ..PileView::new(&g)
    };
    let opts = RenderOptions {
        width: 800,
        ..RenderOptions::default()
    };
    let (svg_path, png_path) = (out(dir.path(), "arch.svg"), out(dir.path(), "arch.png"));
    render_views(std::slice::from_ref(&view), &opts, &svg_path).unwrap();
    render_views(std::slice::from_ref(&view), &opts, &png_path).unwrap();
    pile::keep(&svg_path);
    pile::keep(&png_path);
    let svg = Svg::read(&svg_path);
    assert!(svg.texts.iter().any(|t| t == &caption), "{:?}", svg.texts);
    let circles = svg.of("circle");
    let m = fit_map(&g, &circles);
    let n_fixed = g.len() - g.n_free;
    let in_arch = |slot: usize| arch.grains.contains(&g.id[slot]);
    let arch_hex = hex(arch_fill());
    for slot in 0..g.n_free {
        let fill = &circles[n_fixed + slot].attrs["fill"];
        assert_eq!(fill == &arch_hex, in_arch(slot), "slot {slot}: {fill}");
    }
    // The chain through the centres, foot to foot.
    let chain = svg.class("polyline", "arch");
    assert_eq!(chain.len(), 1);
    let points: Vec<(f64, f64)> = chain[0].attrs["points"]
        .split(' ')
        .map(|p| {
            let (x, y) = p.split_once(',').unwrap();
            (x.parse().unwrap(), y.parse().unwrap())
        })
        .collect();
    assert_eq!(points.len(), 5);
    for (p, id) in points.iter().zip(&arch.grains) {
        let s = g.slot(*id).unwrap();
        let (px, py) = m.px(g.x[s], g.y[s]);
        assert!((p.0 - px).abs() < 0.02 && (p.1 - py).abs() < 0.02);
    }
    // PNG: inside an arch grain, away from the chain, the arch's orange; inside the others their blue.
    let png = Pixmap::decode_png(&std::fs::read(&png_path).unwrap()).unwrap();
    let free_fill = parse_hex(&circles[n_fixed].attrs["fill"]);
    assert_ne!(free_fill, arch_fill());
    for slot in 0..g.n_free {
        let (cx, cy) = m.px(g.x[slot], g.y[slot]);
        let r = 0.45 * g.radius[slot] * m.s;
        // Of eight points at 0.45 R around the centre, the one farthest from the chain.
        let p = (0..8)
            .map(|k| {
                let a = k as f64 * std::f64::consts::FRAC_PI_4;
                (cx + r * a.cos(), cy + r * a.sin())
            })
            .max_by(|&a, &b| {
                let d = |p| {
                    points
                        .windows(2)
                        .map(|w| to_segment(p, w[0], w[1]))
                        .fold(f64::INFINITY, f64::min)
                };
                d(a).total_cmp(&d(b))
            })
            .unwrap();
        let got = pixel(&png, p.0, p.1);
        if in_arch(slot) {
            assert_eq!(got, arch_fill(), "arch slot {slot}");
        } else {
            assert_eq!(got, free_fill, "slot {slot}");
        }
    }
    // Coloured by contacts, an arch grain keeps its colour inside an orange ring.
    let coloured = RenderOptions {
        by: ColourBy::Contacts,
        ..opts
    };
    render_views(&[view], &coloured, &svg_path).unwrap();
    let svg = Svg::read(&svg_path);
    let circles = svg.of("circle");
    let counts = contact_counts(&g, &overlapping_pairs(&g));
    let max = *counts[..g.n_free].iter().max().unwrap() as f64;
    for slot in 0..g.n_free {
        let c = &circles[n_fixed + slot];
        assert_eq!(
            c.attrs["fill"],
            hex(colour_scale(counts[slot] as f64 / max))
        );
        assert_eq!(c.attrs["stroke"] == "#b84a00", in_arch(slot), "slot {slot}");
    }
}

// Time-series plots (plot.rs) share this file: they are pictures too.

/// Mean pixel row of each column holding pixels of `colour`.
fn trace(p: &Pixmap, colour: [u8; 3]) -> Vec<(f64, f64)> {
    (0..p.width())
        .filter_map(|x| {
            let rows: Vec<f64> = (0..p.height())
                .filter(|&y| pixel(p, x as f64, y as f64) == colour)
                .map(|y| y as f64)
                .collect();
            (!rows.is_empty()).then(|| (x as f64, rows.iter().sum::<f64>() / rows.len() as f64))
        })
        .collect()
}

/// Largest distance of the points from their least-squares line, in pixels.
fn straightness(pts: &[(f64, f64)]) -> f64 {
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let b = sxy / sxx;
    pts.iter()
        .map(|p| (p.1 - my - b * (p.0 - mx)).abs())
        .fold(0.0, f64::max)
}

#[test]
fn time_series_plot_draws_exponential_decay_straight_on_a_log_axis() {
    let dir = tempfile::tempdir().unwrap();
    // E(t) = e^{-2t} on [0, 8]: eight decades; a leading exact zero must be skipped on the log axis.
    let decay: Vec<(f64, f64)> = std::iter::once((0.0, 0.0))
        .chain((1..=400).map(|k| {
            let t = k as f64 * 0.02;
            (t, (-2.0 * t).exp())
        }))
        .collect();
    let other: Vec<(f64, f64)> = decay.iter().map(|&(t, e)| (t, 0.5 * e + 1e-6)).collect();
    let series: [(&str, &[(f64, f64)]); 2] = [("kinetic energy", &decay), ("other", &other)];
    let log = dir.path().join("ke_log.png");
    let lin = dir.path().join("ke_lin.png");
    granpile::io::plot::time_series(&log, "Kinetic energy", "t / sqrt(d/g)", &series, true)
        .unwrap();
    granpile::io::plot::time_series(&lin, "Kinetic energy", "t / sqrt(d/g)", &series, false)
        .unwrap();
    pile::keep(&log);
    pile::keep(&lin);
    let blue = [31, 119, 180]; // the first series' colour
    let red = [214, 39, 40]; // the second's
    let log = Pixmap::decode_png(&std::fs::read(&log).unwrap()).unwrap();
    let lin = Pixmap::decode_png(&std::fs::read(&lin).unwrap()).unwrap();
    assert_eq!((log.width(), log.height()), (1000, 600));
    assert_eq!(pixel(&log, 2.0, 2.0), [255, 255, 255]);
    // Both series drawn; the legend swatch adds a few columns of each colour at the upper right, so keep the
    // plot's left part for the shape test.
    let t_log = trace(&log, blue);
    assert!(!trace(&log, red).is_empty());
    let body: Vec<(f64, f64)> = t_log.iter().copied().filter(|p| p.0 < 600.0).collect();
    assert!(body.len() > 300, "{} columns", body.len());
    assert!(
        straightness(&body) < 3.0,
        "log axis: e^-2t is a straight line"
    );
    let body_lin: Vec<(f64, f64)> = trace(&lin, blue)
        .into_iter()
        .filter(|p| p.0 < 600.0)
        .collect();
    assert!(
        straightness(&body_lin) > 50.0,
        "linear axis: e^-2t is a curve"
    );
    // Text (caption, tick labels) is drawn: dark grey-to-black pixels above the plot area.
    let dark = (0..1000)
        .filter(|&x| (0..40).any(|y| pixel(&log, x as f64, y as f64)[0] < 100))
        .count();
    assert!(dark > 50, "caption drawn ({dark} dark columns)");
}

#[test]
fn time_series_plot_refuses_what_it_cannot_draw() {
    let dir = tempfile::tempdir().unwrap();
    let field = |e: Error| match e {
        Error::Input { field, .. } => field,
        other => panic!("expected an input error, got {other}"),
    };
    let pts = [(0.0, 1.0), (1.0, 2.0)];
    let ok: [(&str, &[(f64, f64)]); 1] = [("a", &pts)];
    let p = dir.path().join("x.svg");
    assert_eq!(
        field(granpile::io::plot::time_series(&p, "t", "x", &ok, false).unwrap_err()),
        "--out"
    );
    let p = dir.path().join("x.png");
    let zeros = [(0.0, 0.0), (1.0, -1.0), (2.0, f64::NAN)];
    let bad: [(&str, &[(f64, f64)]); 1] = [("a", &zeros)];
    assert_eq!(
        field(granpile::io::plot::time_series(&p, "t", "x", &bad, true).unwrap_err()),
        "series"
    );
    assert_eq!(
        field(granpile::io::plot::time_series(&p, "t", "x", &[], false).unwrap_err()),
        "series"
    );
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    // One point, or one x value: still a picture.
    let one = [(3.0, 2.0)];
    granpile::io::plot::time_series(&p, "t", "x", &[("one", &one)], true).unwrap();
    assert!(p.exists());
}
