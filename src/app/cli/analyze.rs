//! `granpile analyze`: the order parameter, the threshold w_t(L) and the critical width w_c (MODEL §6) of
//! results files written by a sweep ([`crate::study`]).

use std::io::Write;
use std::path::PathBuf;

use clap::Args;

use super::{check_output, whole, OutputKind};
use crate::error::{Error, Result};
use crate::study::{self, analyze, Options, PeakMethod};

/// `granpile analyze`.
#[derive(Debug, Args)]
pub struct AnalyzeArgs {
    /// Results files: JSON lines, one discharge per line (shards of one sweep may be merged; identical
    /// duplicates count once).
    #[arg(value_name = "RESULTS", required = true)]
    pub results: Vec<PathBuf>,
    /// Print exactly one JSON object (the analysis) on stdout instead of the markdown report.
    #[arg(long)]
    pub json: bool,
    /// Write analysis.json, analysis.md and the plots (PNG and SVG) into DIR.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Widths at which to give the PDF of h (comma-separated; default: the widths nearest w_t and their
    /// neighbours).
    #[arg(
        long = "pdf-widths",
        value_name = "W",
        value_delimiter = ',',
        allow_negative_numbers = true
    )]
    pub pdf_widths: Vec<f64>,
    /// Bootstrap replicates for the error of w_t, 2 to 1 000 000.
    #[arg(long, value_name = "B", default_value_t = analyze::DEFAULT_BOOTSTRAP as u64,
          allow_negative_numbers = true, value_parser = whole(2, 1_000_000))]
    pub bootstrap: u64,
    /// Seed of the bootstrap generator, a whole number ≥ 0 (the output is reproducible for a given seed).
    #[arg(long = "bootstrap-seed", value_name = "S", default_value_t = analyze::DEFAULT_SEED,
          allow_negative_numbers = true, value_parser = whole(0, u64::MAX))]
    pub bootstrap_seed: u64,
    /// Lengths whose median h0 is below H (in d) do not stand: flagged and left out of the fits
    /// (default 3: above the one- and two-layer heights 1 and 2).
    #[arg(long = "min-h0", value_name = "H", default_value_t = analyze::DEFAULT_MIN_H0,
          allow_negative_numbers = true)]
    pub min_h0: f64,
    /// Histogram bins of the PDFs of h, 1 to 10 000.
    #[arg(long, value_name = "N", default_value_t = analyze::DEFAULT_BINS as u64,
          allow_negative_numbers = true, value_parser = whole(1, 10_000))]
    pub bins: u64,
    /// Which estimate of w_t is reported and fitted (both are computed).
    #[arg(long, value_enum, default_value_t = PeakMethod::Parabola)]
    pub peak: PeakMethod,
}

impl AnalyzeArgs {
    /// The analysis settings, after checking the values clap cannot.
    pub fn options(&self) -> Result<Options> {
        if !(self.min_h0.is_finite() && self.min_h0 >= 0.0) {
            return Err(Error::input(
                "--min-h0",
                format!("must be a finite number ≥ 0 (in d), got {}", self.min_h0),
            ));
        }
        if let Some(w) = self
            .pdf_widths
            .iter()
            .find(|w| !(w.is_finite() && **w > 0.0))
        {
            return Err(Error::input(
                "--pdf-widths",
                format!("a width must be a finite number > 0 (in d), got {w}"),
            ));
        }
        Ok(Options {
            bootstrap: self.bootstrap as usize,
            seed: self.bootstrap_seed,
            min_h0: self.min_h0,
            pdf_widths: self.pdf_widths.clone(),
            bins: self.bins as usize,
            peak: self.peak,
        })
    }
}

/// Prints to stdout; a closed pipe (`| head`) is not an error worth a panic.
fn say(text: &str) {
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes());
    let _ = out.flush();
}

/// Runs `granpile analyze`.
pub fn execute(args: AnalyzeArgs) -> Result<()> {
    let opts = args.options()?;
    if let Some(dir) = &args.out {
        check_output("--out", dir, OutputKind::Folder { what: "outputs" })?;
    }
    let analysis = study::run(&args.results, &opts)?;
    let written = match &args.out {
        Some(dir) => study::write_outputs(&analysis, dir)?,
        None => Vec::new(),
    };
    if args.json {
        let mut text = serde_json::to_string(&analysis).expect("an analysis serialises to JSON");
        text.push('\n');
        say(&text);
    } else {
        let mut text = analysis.to_string();
        if let Some(dir) = &args.out {
            text += &format!("\nwrote {} files in {}\n", written.len(), dir.display());
        }
        say(&text);
    }
    Ok(())
}
