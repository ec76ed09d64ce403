//! Progress of long work: a bar with ETA on a terminal, a log line every few seconds elsewhere (a batch job's
//! log, a pipe), or nothing.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// When to show progress (`--progress`).
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    clap::ValueEnum,
    serde::Serialize,
    serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum ProgressMode {
    /// A bar on a terminal, log lines otherwise.
    #[default]
    Auto,
    /// A bar on a terminal, log lines otherwise, even when the command would be quiet by default.
    Always,
    /// Nothing.
    Never,
}

/// Seconds between two log lines when stderr is not a terminal.
pub const LOG_EVERY: Duration = Duration::from_secs(10);

/// A bounded progress display over `total` units of work.
pub struct Progress {
    bar: Option<ProgressBar>,
    log: Option<Mutex<LogState>>,
    label: String,
    total: u64,
    start: Instant,
}

struct LogState {
    done: u64,
    last: Instant,
}

impl Progress {
    /// A display for `total` units, labelled `label`.
    pub fn new(mode: ProgressMode, label: &str, total: u64) -> Self {
        let terminal = std::io::stderr().is_terminal();
        let (bar, log) = match (mode, terminal) {
            (ProgressMode::Never, _) => (None, None),
            (_, true) => {
                let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
                bar.set_style(
                    ProgressStyle::with_template(
                        "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} ETA {eta} {msg}",
                    )
                    .expect("valid template"),
                );
                bar.set_prefix(label.to_string());
                (Some(bar), None)
            }
            (_, false) => (
                None,
                Some(Mutex::new(LogState {
                    done: 0,
                    last: Instant::now(),
                })),
            ),
        };
        Self {
            bar,
            log,
            label: label.to_string(),
            total,
            start: Instant::now(),
        }
    }

    /// `n` more units done; `what` names the last one.
    pub fn inc(&self, n: u64, what: &str) {
        if let Some(bar) = &self.bar {
            bar.inc(n);
            bar.set_message(what.to_string());
        }
        if let Some(log) = &self.log {
            let mut s = log.lock().expect("no panics while logging");
            s.done += n;
            if s.last.elapsed() >= LOG_EVERY || s.done == self.total {
                s.last = Instant::now();
                let elapsed = self.start.elapsed().as_secs_f64();
                let eta = if s.done > 0 {
                    elapsed * (self.total - s.done.min(self.total)) as f64 / s.done as f64
                } else {
                    f64::NAN
                };
                eprintln!(
                    "{}: {}/{} ({:.0}%) elapsed {:.0} s, ETA {:.0} s; last: {what}",
                    self.label,
                    s.done,
                    self.total,
                    100.0 * s.done as f64 / self.total.max(1) as f64,
                    elapsed,
                    eta
                );
            }
        }
    }

    /// Clears the bar.
    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
