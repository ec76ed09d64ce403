//! `--frames DIR [--every T]` of `deposit` and `discharge`: the frame series ([`crate::io::frames`]) of a
//! run, set up before it and finished after it (also after a failed or cancelled run, with the frames taken so
//! far).

use std::path::{Path, PathBuf};

use super::render::{arch_mark, deposition_caption, discharge_caption, model_name};
use crate::check;
use crate::error::Result;
use crate::io::checkpoint::Checkpoint;
use crate::io::frames::{FinalFrame, FrameRecorder, FrameSettings, FrameSummary, SharedFrames};
use crate::io::render::RenderOptions;
use crate::protocol::arch::find_arch;
use crate::protocol::{
    DepositionOutcome, DepositionScenario, DepositionSpec, DischargeEnd, DischargeOutcome,
};

/// Default time between the frames of a deposition (the rain and relaxation last hundreds of time units).
pub const DEPOSIT_EVERY: f64 = 5.0;
/// Default time between the frames of a discharge.
pub const DISCHARGE_EVERY: f64 = 0.5;

/// Checks `--every` (when given, it needs `--frames`, which clap enforces).
pub fn check_every(every: Option<f64>) -> Result<()> {
    match every {
        Some(t) => check::positive("--every", t),
        None => Ok(()),
    }
}

/// The recorder of a deposition's series: the world box spans the substrate and the release line.
pub fn deposit(
    dir: Option<&Path>,
    every: Option<f64>,
    scenario: &DepositionScenario,
) -> Result<Option<SharedFrames>> {
    let Some(dir) = dir else {
        return Ok(None);
    };
    let cfg = &scenario.deposition;
    let model = model_name(&scenario.laws);
    let mut settings = FrameSettings::new(
        every.unwrap_or(DEPOSIT_EVERY),
        format!("deposition · seed {}", scenario.seed),
        format!("L = {} d · {model} · rain", cfg.length),
    );
    let half = 0.5 * cfg.length + 1.5;
    settings.render = RenderOptions {
        view: Some([-half, half, -1.5, cfg.release_height() + 1.0]),
        ..settings.render
    };
    Ok(Some(FrameRecorder::new(dir, settings)?.shared()))
}

/// Finishes a deposition's series: the final pile with its caption.
pub fn finish_deposit(
    frames: Option<SharedFrames>,
    outcome: Option<&DepositionOutcome>,
    scenario: &DepositionScenario,
) -> Result<Option<FrameSummary>> {
    let last = outcome.map(|o| FinalFrame {
        grains: &o.checkpoint.grains,
        time: o.checkpoint.time,
        caption: deposition_caption(&scenario.laws, &o.report),
        arch: None,
    });
    finish(frames, last)
}

/// The folder of one width's series: DIR itself for a single width, `DIR/w<W>` for several.
pub fn discharge_dir(dir: &Path, width: f64, several: bool) -> PathBuf {
    if several {
        dir.join(format!("w{width}"))
    } else {
        dir.to_path_buf()
    }
}

/// The recorder of one discharge's series (the world box: the opened pile, down to y = −1.5 d).
pub fn discharge(
    dir: Option<&Path>,
    every: Option<f64>,
    source: &Checkpoint,
    width: f64,
) -> Result<Option<SharedFrames>> {
    let Some(dir) = dir else {
        return Ok(None);
    };
    let spec: Option<DepositionSpec> = serde_json::from_value(source.scenario.clone()).ok();
    let pile = spec.as_ref().map_or(String::new(), |s| {
        format!(" · L = {} d, {}", s.deposition.length, model_name(&s.laws))
    });
    let settings = FrameSettings::new(
        every.unwrap_or(DISCHARGE_EVERY),
        format!("discharge w = {width} d{pile}"),
        format!(
            "w = {width} d · h0 = {:.1} d · {} grains",
            crate::protocol::measure::height_at_centre(&source.grains),
            source.grains.n_free
        ),
    );
    Ok(Some(FrameRecorder::new(dir, settings)?.shared()))
}

/// Finishes a discharge's series: the remaining pile with the outcome and, for a clog, the arch.
pub fn finish_discharge(
    frames: Option<SharedFrames>,
    outcome: Option<&DischargeOutcome>,
    source: &Checkpoint,
) -> Result<Option<FrameSummary>> {
    let spec: Option<DepositionSpec> = serde_json::from_value(source.scenario.clone()).ok();
    let last = outcome.map(|o| FinalFrame {
        grains: &o.checkpoint.grains,
        time: o.checkpoint.time,
        caption: discharge_caption(
            &o.result,
            spec.as_ref().map(|s| model_name(&s.laws)).as_deref(),
        ),
        arch: (o.result.outcome == DischargeEnd::Clogged)
            .then(|| arch_mark(find_arch(&o.checkpoint.grains).as_ref())),
    });
    finish(frames, last)
}

fn finish(frames: Option<SharedFrames>, last: Option<FinalFrame>) -> Result<Option<FrameSummary>> {
    let Some(frames) = frames else {
        return Ok(None);
    };
    let mut recorder = frames.lock().unwrap_or_else(|p| p.into_inner());
    recorder.finish(last).map(Some)
}
