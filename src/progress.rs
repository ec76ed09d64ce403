//! Progress of long work, the one display of every command (`run`, `deposit`, `discharge`, `sweep`): a bar
//! with ETA on a terminal, a log line every [`LOG_EVERY`] elsewhere (a batch job's log, a pipe), or nothing
//! (`--progress auto|always|never`).
//!
//! A display counts units (steps, rows, tasks) against a total that is exact (a run's steps), estimated (a
//! deposition's rows, shown as `≈`, see [`crate::protocol::deposit::expected_rows`]) or unknown (a
//! discharge, which ends when it clogs or empties: no ETA). A log line reads
//! `deposition: rows 23/≈40 (57%), rain t = 31.9, pile 48, free 70; elapsed 12 s, ETA ≈9 s`.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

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
    /// A bar on a terminal; elsewhere a log line every 10 s (none for work shorter than that). The command
    /// line's default.
    Auto,
    /// As `auto`, and outside a terminal also a line at the start and at the end, however short the work.
    Always,
    /// Nothing (`--quiet`). The default of library callers ([`Default`]).
    #[default]
    Never,
}

impl From<bool> for ProgressMode {
    /// `true` is [`ProgressMode::Auto`], `false` [`ProgressMode::Never`] (for callers with a show flag).
    fn from(show: bool) -> Self {
        if show {
            ProgressMode::Auto
        } else {
            ProgressMode::Never
        }
    }
}

/// Seconds between two log lines when stderr is not a terminal.
pub const LOG_EVERY: Duration = Duration::from_secs(10);

/// How much work there is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Total {
    /// Exactly this many units.
    Exact(u64),
    /// About this many units (shown with `≈`).
    About(u64),
    /// Unknown: no percentage, no ETA.
    Unknown,
}

impl Total {
    fn units(self) -> Option<u64> {
        match self {
            Total::Exact(n) | Total::About(n) => Some(n),
            Total::Unknown => None,
        }
    }
    fn mark(self) -> &'static str {
        if matches!(self, Total::About(_)) {
            "≈"
        } else {
            ""
        }
    }
}

/// Where displays that run at the same time share the terminal (the widths of one `discharge` run side by
/// side): each bar keeps a line of its own instead of overwriting the others'. Log lines need no board: each
/// is one `eprintln!`, labelled with its display's label.
#[derive(Clone, Debug, Default)]
pub struct Board(MultiProgress);

impl Board {
    /// An empty board on stderr.
    pub fn new() -> Self {
        Self::default()
    }
}

/// A progress display (module docs). Shared by threads (`&self` everywhere).
#[derive(Debug)]
pub struct Progress {
    bar: Option<ProgressBar>,
    log: Option<Mutex<LogState>>,
    label: String,
    unit: String,
    start: Instant,
}

#[derive(Debug)]
struct LogState {
    done: u64,
    total: Total,
    message: String,
    /// When the last line was printed; `None` before the first.
    last: Option<Instant>,
    /// `--progress always`: a line at the first update and at the end.
    always: bool,
}

impl Progress {
    /// A display for exactly `total` units (tasks of a sweep), labelled `label`.
    pub fn new(mode: ProgressMode, label: &str, total: u64) -> Self {
        Self::with_total(mode, label, "", Total::Exact(total))
    }

    /// A display of `unit`s (`"steps"`, `"rows"`; empty for tasks) against `total`.
    pub fn with_total(mode: ProgressMode, label: &str, unit: &str, total: Total) -> Self {
        Self::on_board(None, mode, label, unit, total)
    }

    /// [`Self::with_total`], its terminal bar a line of `board` (if given) among the board's other bars.
    pub fn on_board(
        board: Option<&Board>,
        mode: ProgressMode,
        label: &str,
        unit: &str,
        total: Total,
    ) -> Self {
        let terminal = std::io::stderr().is_terminal();
        let (bar, log) = match (mode, terminal) {
            (ProgressMode::Never, _) => (None, None),
            (_, true) => (Some(terminal_bar(board, label, unit, total)), None),
            (_, false) => (
                None,
                Some(Mutex::new(LogState {
                    done: 0,
                    total,
                    message: String::new(),
                    last: None,
                    always: mode == ProgressMode::Always,
                })),
            ),
        };
        Self {
            bar,
            log,
            label: label.to_string(),
            unit: unit.to_string(),
            start: Instant::now(),
        }
    }

    /// Whether anything is shown.
    pub fn is_shown(&self) -> bool {
        self.bar.is_some() || self.log.is_some()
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
            s.message = what.to_string();
            let finished = s.total.units() == Some(s.done);
            self.maybe_log(&mut s, finished);
        }
    }

    /// `done` units so far of `total`, with a status `message`.
    pub fn set(&self, done: u64, total: Total, message: &str) {
        if let Some(bar) = &self.bar {
            if let Some(n) = total.units() {
                bar.set_length(n.max(done));
            }
            bar.set_position(done);
            bar.set_message(message.to_string());
        }
        if let Some(log) = &self.log {
            let mut s = log.lock().expect("no panics while logging");
            s.done = done;
            s.total = total;
            s.message = message.to_string();
            self.maybe_log(&mut s, false);
        }
    }

    /// Clears the bar; the log gets its closing line if it printed any (or always, with `always`).
    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
        if let Some(log) = &self.log {
            let mut s = log.lock().expect("no panics while logging");
            if s.last.is_some() || s.always {
                self.print(&mut s);
            }
        }
    }

    fn maybe_log(&self, s: &mut LogState, finished: bool) {
        let due = match s.last {
            None => s.always || self.start.elapsed() >= LOG_EVERY,
            Some(t) => t.elapsed() >= LOG_EVERY,
        };
        if due || (finished && s.last.is_some()) {
            self.print(s);
        }
    }

    fn print(&self, s: &mut LogState) {
        s.last = Some(Instant::now());
        eprintln!("{}", self.line(s));
    }

    /// One log line: `label: [unit ]done/[≈]total (pct%), message; elapsed E s[, ETA [≈]T s]`.
    fn line(&self, s: &LogState) -> String {
        let elapsed = self.start.elapsed().as_secs_f64();
        let unit = if self.unit.is_empty() {
            String::new()
        } else {
            format!("{} ", self.unit)
        };
        let mut line = format!("{}: ", self.label);
        let mut eta = None;
        match s.total.units() {
            Some(n) => {
                let n = n.max(s.done);
                line += &format!(
                    "{unit}{}/{}{n} ({:.0}%)",
                    s.done,
                    s.total.mark(),
                    100.0 * s.done as f64 / n.max(1) as f64
                );
                if s.done > 0 {
                    eta = Some(elapsed * (n - s.done) as f64 / s.done as f64);
                }
            }
            None => line += &format!("{unit}{}", s.done),
        }
        if !s.message.is_empty() {
            line += &format!(", {}", s.message);
        }
        line += &format!("; elapsed {elapsed:.0} s");
        if let Some(eta) = eta {
            line += &format!(", ETA {}{eta:.0} s", s.total.mark());
        }
        line
    }
}

/// The terminal bar: position against a (possibly estimated) length, or a spinner for unknown work; a line
/// of `board` if given, else alone on stderr.
fn terminal_bar(board: Option<&Board>, label: &str, unit: &str, total: Total) -> ProgressBar {
    let new_bar = |length| {
        let bar = ProgressBar::with_draw_target(length, ProgressDrawTarget::stderr());
        match board {
            Some(b) => b.0.add(bar),
            None => bar,
        }
    };
    let bar = match total.units() {
        Some(n) => {
            let bar = new_bar(Some(n));
            let template = format!(
                "{{prefix}} [{{elapsed_precise}}] {{wide_bar}} {{pos}}/{}{{len}} {unit} ETA {}{{eta}} {{msg}}",
                total.mark(),
                total.mark()
            );
            if let Ok(style) = ProgressStyle::with_template(&template) {
                bar.set_style(style);
            }
            bar
        }
        None => {
            let bar = new_bar(None);
            if let Ok(style) =
                ProgressStyle::with_template("{spinner} {prefix} [{elapsed_precise}] {msg}")
            {
                bar.set_style(style);
            }
            bar.enable_steady_tick(Duration::from_millis(250));
            bar
        }
    };
    bar.set_prefix(label.to_string());
    bar
}

#[cfg(test)]
mod tests {
    use super::*;

    fn log(total: Total, done: u64, message: &str) -> String {
        let p = Progress {
            bar: None,
            log: None,
            label: "deposition".into(),
            unit: "rows".into(),
            start: Instant::now(),
        };
        p.line(&LogState {
            done,
            total,
            message: message.into(),
            last: None,
            always: false,
        })
    }

    #[test]
    fn log_lines_mark_estimates_and_leave_out_an_unknown_eta() {
        let line = log(Total::About(40), 10, "rain t = 12.0");
        assert!(
            line.starts_with("deposition: rows 10/≈40 (25%), rain t = 12.0; elapsed 0 s, ETA ≈"),
            "{line}"
        );
        let line = log(Total::Exact(4), 4, "");
        assert!(
            line.starts_with("deposition: rows 4/4 (100%); elapsed"),
            "{line}"
        );
        let line = log(Total::Unknown, 7, "t = 3.0");
        assert_eq!(line, "deposition: rows 7, t = 3.0; elapsed 0 s");
        // An estimate that was too low never shows more than 100%.
        assert!(log(Total::About(5), 9, "").contains("9/≈9 (100%)"));
    }

    #[test]
    fn library_callers_are_quiet_by_default() {
        assert_eq!(ProgressMode::default(), ProgressMode::Never);
        assert_eq!(ProgressMode::from(true), ProgressMode::Auto);
        assert!(!Progress::new(ProgressMode::Never, "x", 3).is_shown());
    }
}
