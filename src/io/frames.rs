//! Frame series of a run (`deposit --frames`, `discharge --frames`): pictures of the grains every T units of
//! simulated time, an animated GIF of them, and a VTK series that ParaView plays as a movie.
//!
//! ## Files, in the series' folder
//! - `frame_0000.png`, `frame_0001.png`, …: one picture per frame ([`crate::io::render`]), all drawn in one
//!   world box and one size, the time since the first frame in the title;
//! - `frame_0000.vtu`, …: the grains of each frame as XML VTK ([`crate::io::export::vtu_text`]);
//! - [`GIF_FILE`]: the frames as an animated GIF (looping; the last frame held for 2 s);
//! - [`PVD_FILE`]: the ParaView collection listing every `.vtu` with its time (open it, press Play).
//!
//! ## When frames are taken
//! The driver ([`crate::protocol::driver`]) shows the recorder the grains before every step
//! ([`FrameRecorder::observe`]); a frame is taken at the first step at or after each multiple of `every`
//! (within dt/2), counted from the first state shown. [`FrameRecorder::finish`] adds the final state (with
//! the outcome and, for a clog, the arch) and writes the GIF and the collection.
//!
//! ## At most `max_frames`
//! A run longer than `max_frames × every` would make too many frames: when the series reaches the cap,
//! every other frame is dropped (its files deleted, the rest renumbered) and `every` doubles, so the series
//! always covers the whole run. [`FrameSummary::every`] is the spacing in the end and
//! [`FrameSummary::message`] says when it changed.
//!
//! Frames are plain writes (a series is a by-product, not a result); the GIF and the collection, written
//! last, are atomic.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};
use crate::io::export::{validate, vtu_text, write_pvd};
use crate::io::fsio::atomic_write;
use crate::io::render::{render_pixmap, ArchMark, PileView, RenderOptions};
use crate::state::Grains;

/// The animation's file name in the series' folder.
pub const GIF_FILE: &str = "frames.gif";
/// The ParaView collection's file name in the series' folder.
pub const PVD_FILE: &str = "frames.pvd";
/// Default cap on the number of frames of a series.
pub const DEFAULT_MAX_FRAMES: usize = 400;
/// Picture width of the frames, in pixels.
pub const DEFAULT_FRAME_WIDTH: u32 = 960;

/// A recorder shared between the caller, which creates and finishes it, and the driver, which feeds it.
pub type SharedFrames = Arc<Mutex<FrameRecorder>>;

/// How a series is recorded.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameSettings {
    /// Simulated time between two frames (> 0).
    pub every: f64,
    /// At most this many frames, the final one included (module docs), ≥ 4.
    pub max_frames: usize,
    /// Start of each frame's title; ` · t = <time>` follows.
    pub title: String,
    /// The pile's caption in each frame's header.
    pub caption: String,
    /// Width, colouring and the world box. Without a box, the first frame's grains fix it (with room down
    /// to y = −1.5 d, where grains that fell through the orifice leave), and every frame uses it.
    pub render: RenderOptions,
    /// Time each frame of the GIF is shown, in hundredths of a second.
    pub delay_cs: u16,
}

impl FrameSettings {
    /// A series of one frame every `every`, with the other settings at their defaults.
    pub fn new(every: f64, title: impl Into<String>, caption: impl Into<String>) -> Self {
        Self {
            every,
            max_frames: DEFAULT_MAX_FRAMES,
            title: title.into(),
            caption: caption.into(),
            render: RenderOptions {
                width: DEFAULT_FRAME_WIDTH,
                ..RenderOptions::default()
            },
            delay_cs: 8,
        }
    }
}

/// The last frame of a series: the final state, what it came to, and the arch to mark.
#[derive(Clone, Debug)]
pub struct FinalFrame<'a> {
    /// The grains at the end.
    pub grains: &'a Grains,
    /// Their (engine) time.
    pub time: f64,
    /// The caption of the last frame (the outcome).
    pub caption: String,
    /// The arch, for a clogged discharge.
    pub arch: Option<ArchMark>,
}

/// What a finished series holds.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameSummary {
    /// The folder.
    pub dir: PathBuf,
    /// Frames written (PNG, VTU, GIF frames alike).
    pub frames: usize,
    /// The spacing of the frames in the end (the requested one, doubled each time the cap was reached).
    pub every: f64,
    /// The animation.
    pub gif: PathBuf,
    /// The ParaView collection.
    pub pvd: PathBuf,
    /// Time of the last frame since the first.
    pub duration: f64,
    /// When the cap thinned the series: what happened, for the user.
    pub message: Option<String>,
}

impl std::fmt::Display for FrameSummary {
    /// `frames: 83 every 0.5 (t = 0 – 41.0) in DIR: frame_*.png, frames.gif, frame_*.vtu + frames.pvd`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "frames: {} every {} (t = 0 – {:.1}) in {}: frame_*.png, {GIF_FILE}, frame_*.vtu and {PVD_FILE}",
            self.frames,
            self.every,
            self.duration,
            self.dir.display()
        )?;
        if let Some(m) = &self.message {
            write!(f, "\n{m}")?;
        }
        Ok(())
    }
}

/// Records a frame series (module docs).
#[derive(Debug)]
pub struct FrameRecorder {
    dir: PathBuf,
    settings: FrameSettings,
    /// The requested spacing (`settings.every` doubles at the cap).
    requested: f64,
    /// Engine time of the first frame.
    t0: Option<f64>,
    /// Time (since t0) at which the next frame is due.
    next: f64,
    /// Time (since t0) of each frame written, by file number.
    times: Vec<f64>,
}

/// The file name of frame `k` with extension `ext`.
pub fn frame_name(k: usize, ext: &str) -> String {
    format!("frame_{k:04}.{ext}")
}

/// Whether a file name is one a series writes.
fn is_series_file(name: &str) -> bool {
    name == GIF_FILE
        || name == PVD_FILE
        || name
            .strip_prefix("frame_")
            .and_then(|r| r.strip_suffix(".png").or_else(|| r.strip_suffix(".vtu")))
            .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
}

/// Refuses a folder that is a file or already holds a series (its frames would mix with the new ones).
/// `field` names the flag in the error.
pub fn check_dir(field: &str, dir: &Path) -> Result<()> {
    if dir.is_file() {
        return Err(Error::input(
            field,
            format!("{} is a file; give a folder for the frames", dir.display()),
        ));
    }
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if is_series_file(&name) {
                return Err(Error::input(
                    field,
                    format!(
                        "{} already holds a frame series ({name}); give a new or empty folder, or delete the \
                         old frames",
                        dir.display()
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Digits after the point that show multiples of `every` exactly (up to 4).
fn time_digits(every: f64) -> usize {
    (0..4)
        .find(|&d| {
            let v = every * 10f64.powi(d as i32);
            (v - v.round()).abs() < 1e-6 * v.max(1.0)
        })
        .unwrap_or(4)
}

impl FrameRecorder {
    /// A recorder writing into `dir` (created if needed; refused if it holds a series, see [`check_dir`]).
    pub fn new(dir: &Path, settings: FrameSettings) -> Result<Self> {
        if !(settings.every.is_finite() && settings.every > 0.0) {
            return Err(Error::input(
                "--every",
                format!(
                    "the time between frames must be a finite number > 0 (in sqrt(d/g)), got {}",
                    settings.every
                ),
            ));
        }
        if settings.max_frames < 4 {
            return Err(Error::input(
                "max_frames",
                format!(
                    "is {}; a series needs at least 4 frames",
                    settings.max_frames
                ),
            ));
        }
        check_dir("--frames", dir)?;
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            requested: settings.every,
            settings,
            t0: None,
            next: 0.0,
            times: Vec::new(),
        })
    }

    /// This recorder, shared with a driver ([`crate::protocol::ProtocolOptions::frames`]).
    pub fn shared(self) -> SharedFrames {
        Arc::new(Mutex::new(self))
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Frames written so far.
    pub fn frames(&self) -> usize {
        self.times.len()
    }

    /// Shows the recorder the grains at engine time `time` (time step `dt`): takes a frame if one is due.
    pub fn observe(&mut self, grains: &Grains, time: f64, dt: f64) -> Result<()> {
        let t0 = *self.t0.get_or_insert(time);
        let t = time - t0;
        if t + 0.5 * dt < self.next {
            return Ok(());
        }
        let caption = self.settings.caption.clone();
        self.write(self.times.len(), grains, t, &caption, None, false)?;
        self.times.push(t);
        let every = self.settings.every;
        self.next = ((t + 0.5 * dt) / every).floor() * every + every;
        // One place is kept for the final frame.
        if self.times.len() + 1 >= self.settings.max_frames {
            self.thin()?;
        }
        Ok(())
    }

    /// Drops every other frame, renumbers the rest, doubles the spacing.
    fn thin(&mut self) -> Result<()> {
        let mut kept = Vec::with_capacity(self.times.len() / 2 + 1);
        for (k, &t) in self.times.iter().enumerate() {
            for ext in ["png", "vtu"] {
                let from = self.dir.join(frame_name(k, ext));
                if k % 2 == 1 {
                    std::fs::remove_file(&from).map_err(|e| Error::io(&from, e))?;
                } else if k > 0 {
                    let to = self.dir.join(frame_name(k / 2, ext));
                    std::fs::rename(&from, &to).map_err(|e| Error::io(&to, e))?;
                }
            }
            if k % 2 == 0 {
                kept.push(t);
            }
        }
        self.times = kept;
        self.settings.every *= 2.0;
        let last = self.times.last().copied().unwrap_or(0.0);
        let every = self.settings.every;
        self.next = (last / every + 1e-9).floor() * every + every;
        Ok(())
    }

    /// Draws and writes frame number `k` at time `t` (since the first frame); the `last` frame's title gives
    /// the time to one more digit and says it is the end.
    fn write(
        &mut self,
        k: usize,
        grains: &Grains,
        t: f64,
        caption: &str,
        arch: Option<ArchMark>,
        last: bool,
    ) -> Result<()> {
        validate(grains)?;
        let view = *self
            .settings
            .render
            .view
            .get_or_insert_with(|| first_view(grains));
        let digits = time_digits(self.requested);
        let title = if last {
            let digits = digits + 1;
            format!("{} · t = {t:.digits$} (end)", self.settings.title)
        } else {
            format!("{} · t = {t:.digits$}", self.settings.title)
        };
        let opts = RenderOptions {
            title: Some(title),
            view: Some(view),
            ..self.settings.render.clone()
        };
        let pile = PileView {
            grains,
            label: String::new(),
            caption: caption.to_string(),
            arch,
        };
        let png = render_pixmap(&[pile], &opts)?;
        let path = self.dir.join(frame_name(k, "png"));
        let bytes = png
            .encode_png()
            .map_err(|e| Error::io(&path, std::io::Error::other(format!("PNG encoding: {e}"))))?;
        std::fs::write(&path, bytes).map_err(|e| Error::io(&path, e))?;
        let path = self.dir.join(frame_name(k, "vtu"));
        std::fs::write(&path, vtu_text(grains)).map_err(|e| Error::io(&path, e))?;
        Ok(())
    }

    /// Adds the final frame (replacing the last one when it shows the same time), then writes the GIF and the
    /// ParaView collection. Without a final frame (a run that stopped on an error) the series ends with the
    /// last frame taken.
    pub fn finish(&mut self, last: Option<FinalFrame>) -> Result<FrameSummary> {
        let thinned = self.settings.every != self.requested;
        if let Some(f) = last {
            let t0 = *self.t0.get_or_insert(f.time);
            let t = f.time - t0;
            let k = match self.times.last() {
                Some(&prev) if (t - prev).abs() < 1e-9 => self.times.len() - 1,
                _ => self.times.len(),
            };
            self.write(k, f.grains, t, &f.caption, f.arch, true)?;
            self.times.truncate(k);
            self.times.push(t);
        }
        if self.times.is_empty() {
            return Err(Error::input(
                "--frames",
                "the run ended before its first frame: nothing to write",
            ));
        }
        let gif = self.dir.join(GIF_FILE);
        atomic_write(&gif, &self.animation()?)?;
        let pvd = self.dir.join(PVD_FILE);
        let entries: Vec<(f64, String)> = self
            .times
            .iter()
            .enumerate()
            .map(|(k, &t)| (t, frame_name(k, "vtu")))
            .collect();
        write_pvd(&pvd, &entries)?;
        Ok(FrameSummary {
            dir: self.dir.clone(),
            frames: self.times.len(),
            every: self.settings.every,
            gif,
            pvd,
            duration: *self.times.last().unwrap(),
            message: thinned.then(|| {
                format!(
                    "frames: more than {} frames at one per {} would be needed; every other frame was dropped \
                     until one per {} covered the run (ask for fewer with a larger --every)",
                    self.settings.max_frames, self.requested, self.settings.every
                )
            }),
        })
    }

    /// The frames' PNGs as one animated GIF. One palette serves every frame (NeuQuant over the first, middle
    /// and last frames, 255 colours and a transparent index), so a pixel that did not change keeps its index:
    /// each frame after the first holds only the rectangle that changed, its unchanged pixels transparent over
    /// the previous frame. A discharge that moves a few grains then costs a few kilobytes per frame.
    fn animation(&self) -> Result<Vec<u8>> {
        let read = |k: usize| -> Result<tiny_skia::Pixmap> {
            let path = self.dir.join(frame_name(k, "png"));
            let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
            tiny_skia::Pixmap::decode_png(&bytes)
                .map_err(|e| Error::io(&path, std::io::Error::other(format!("PNG decoding: {e}"))))
        };
        let gif_error = |e: gif::EncodingError| {
            Error::io(
                self.dir.join(GIF_FILE),
                std::io::Error::other(format!("GIF encoding: {e}")),
            )
        };
        let n = self.times.len();
        // The screen: the largest frame (frames share one layout; a longer final caption may add a line).
        let (mut w, mut h) = (0, 0);
        for k in 0..n {
            let p = read(k)?;
            w = w.max(p.width());
            h = h.max(p.height());
        }
        if w > u16::MAX as u32 || h > u16::MAX as u32 {
            return Err(Error::input(
                "--frames",
                format!("frames of {w}×{h} pixels are too large for a GIF"),
            ));
        }
        // Frame k on a white screen of the full size, RGBA.
        let screen = |k: usize| -> Result<Vec<u8>> {
            let p = read(k)?;
            let mut out = vec![255_u8; (w * h * 4) as usize];
            let row = (p.width() * 4) as usize;
            for (y, src) in p.data().chunks_exact(row).enumerate() {
                let at = y * (w * 4) as usize;
                out[at..at + row].copy_from_slice(src);
            }
            Ok(out)
        };
        let mut sample = Vec::new();
        for k in [0, n / 2, n - 1] {
            sample.extend(screen(k)?);
        }
        let nq = color_quant::NeuQuant::new(10, 255, &sample);
        drop(sample);
        let mut palette = nq.color_map_rgb();
        palette.extend_from_slice(&[255, 255, 255]);
        const CLEAR: u8 = 255;
        let mut memo: std::collections::HashMap<[u8; 3], u8> = std::collections::HashMap::new();
        let mut out = Vec::new();
        {
            let mut enc =
                gif::Encoder::new(&mut out, w as u16, h as u16, &palette).map_err(gif_error)?;
            enc.set_repeat(gif::Repeat::Infinite).map_err(gif_error)?;
            let mut prev: Option<Vec<u8>> = None;
            for k in 0..n {
                let indices: Vec<u8> = screen(k)?
                    .chunks_exact(4)
                    .map(|p| {
                        let c = [p[0], p[1], p[2]];
                        *memo.entry(c).or_insert_with(|| nq.index_of(p) as u8)
                    })
                    .collect();
                let (x0, y0, x1, y1) = match &prev {
                    None => (0, 0, w, h),
                    Some(before) => changed(before, &indices, w, h).unwrap_or((0, 0, 1, 1)),
                };
                let mut crop = Vec::with_capacity(((x1 - x0) * (y1 - y0)) as usize);
                for y in y0..y1 {
                    let at = (y * w + x0) as usize;
                    let now = &indices[at..at + (x1 - x0) as usize];
                    match &prev {
                        Some(before) => crop.extend(
                            now.iter()
                                .zip(&before[at..at + (x1 - x0) as usize])
                                .map(|(&a, &b)| if a == b { CLEAR } else { a }),
                        ),
                        None => crop.extend_from_slice(now),
                    }
                }
                let frame = gif::Frame {
                    left: x0 as u16,
                    top: y0 as u16,
                    width: (x1 - x0) as u16,
                    height: (y1 - y0) as u16,
                    delay: if k + 1 == n {
                        200
                    } else {
                        self.settings.delay_cs
                    },
                    dispose: gif::DisposalMethod::Keep,
                    transparent: prev.is_some().then_some(CLEAR),
                    buffer: std::borrow::Cow::Owned(crop),
                    ..gif::Frame::default()
                };
                enc.write_frame(&frame).map_err(gif_error)?;
                prev = Some(indices);
            }
        }
        Ok(out)
    }
}

/// The bounding rectangle `(x0, y0, x1, y1)` (end exclusive) of the pixels (one byte each, `w` × `h`) that
/// differ, `None` if none do.
fn changed(a: &[u8], b: &[u8], w: u32, h: u32) -> Option<(u32, u32, u32, u32)> {
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
    for y in 0..h {
        let row = (y * w) as usize..((y + 1) * w) as usize;
        let (ra, rb) = (&a[row.clone()], &b[row]);
        let first = ra.iter().zip(rb).position(|(p, q)| p != q);
        let last = ra.iter().zip(rb).rposition(|(p, q)| p != q);
        if let (Some(f), Some(l)) = (first, last) {
            x0 = x0.min(f as u32);
            x1 = x1.max(l as u32 + 1);
            y0 = y0.min(y);
            y1 = y1.max(y + 1);
        }
    }
    (x1 > x0).then_some((x0, y0, x1, y1))
}

/// The world box of a series without one: the first frame's grains with half a diameter around them, and
/// room down to y = −1.5 d.
fn first_view(g: &Grains) -> [f64; 4] {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for s in 0..g.len() {
        let r = g.radius[s];
        x0 = x0.min(g.x[s] - r);
        x1 = x1.max(g.x[s] + r);
        y0 = y0.min(g.y[s] - r);
        y1 = y1.max(g.y[s] + r);
    }
    if g.is_empty() {
        return [-1.0, 1.0, -1.5, 1.0];
    }
    [x0 - 0.5, x1 + 0.5, (y0 - 0.5).min(-1.5), y1 + 0.5]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_files_are_recognised() {
        for n in [
            "frame_0000.png",
            "frame_0012.vtu",
            "frames.gif",
            "frames.pvd",
        ] {
            assert!(is_series_file(n), "{n}");
        }
        for n in ["frame_.png", "frame_00a1.png", "pile.png", "frame_0001.txt"] {
            assert!(!is_series_file(n), "{n}");
        }
    }

    #[test]
    fn time_digits_show_the_spacing() {
        assert_eq!(time_digits(5.0), 0);
        assert_eq!(time_digits(0.5), 1);
        assert_eq!(time_digits(0.25), 2);
        assert_eq!(time_digits(1.0 / 3.0), 4);
    }

    #[test]
    fn the_changed_rectangle_bounds_the_differences() {
        let (w, h) = (5, 4);
        let a = vec![0_u8; (w * h) as usize];
        assert_eq!(changed(&a, &a, w, h), None);
        let mut b = a.clone();
        b[(2 * w + 1) as usize] = 9;
        b[(3 * w + 3) as usize] = 9;
        assert_eq!(changed(&a, &b, w, h), Some((1, 2, 4, 4)));
    }
}
