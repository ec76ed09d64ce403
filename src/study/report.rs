//! The markdown report of an [`Analysis`]: readable in a terminal, and written as `analysis.md`.

use std::fmt;

use super::analyze::{Analysis, ArchAnalysis, LengthAnalysis, ModelAnalysis, Moments, PeakMethod};

/// A markdown table with columns padded to a common width: numbers right-aligned, text (the first column
/// and those whose header is in `TEXT_COLUMNS`) left-aligned.
fn table(header: &[&str], rows: &[Vec<String>]) -> String {
    let left: Vec<bool> = header
        .iter()
        .enumerate()
        .map(|(k, h)| k == 0 || TEXT_COLUMNS.contains(h))
        .collect();
    let width = |s: &str| s.chars().count();
    let mut widths: Vec<usize> = header.iter().map(|h| width(h)).collect();
    for row in rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(width(cell));
        }
    }
    let line = |cells: &mut dyn Iterator<Item = &str>| {
        let mut s = String::from("|");
        for (k, (cell, &w)) in cells.zip(&widths).enumerate() {
            let pad = " ".repeat(w - width(cell));
            if left[k] {
                s += &format!(" {cell}{pad} |");
            } else {
                s += &format!(" {pad}{cell} |");
            }
        }
        s + "\n"
    };
    let mut out = line(&mut header.iter().copied());
    out += "|";
    for (k, &w) in widths.iter().enumerate() {
        out += &if left[k] {
            format!(":{}|", "-".repeat(w + 1))
        } else {
            format!("{}:|", "-".repeat(w + 1))
        };
    }
    out += "\n";
    for row in rows {
        out += &line(&mut row.iter().map(String::as_str));
    }
    out
}

/// Headers of the text columns.
const TEXT_COLUMNS: [&str; 4] = ["form", "flagged", "in fit", "note"];

fn num(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".into(), |x| format!("{x:.digits$}"))
}

fn pm(v: f64, e: f64) -> String {
    format!("{v:.3} ± {e:.3}")
}

/// `mean ± sd` to two decimals, `mean` alone for one value, `–` for none.
fn moments(m: Option<Moments>) -> String {
    match m {
        Some(Moments { mean, sd: Some(sd) }) => format!("{mean:.2} ± {sd:.2}"),
        Some(Moments { mean, sd: None }) => format!("{mean:.2}"),
        None => "–".into(),
    }
}

impl fmt::Display for Analysis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = &self.settings;
        // The failure columns appear only when something failed (older reports are unchanged).
        let any_failed = self
            .models
            .iter()
            .flat_map(|m| &m.lengths)
            .any(|l| l.failed > 0);
        writeln!(f, "# granpile analyze\n")?;
        writeln!(
            f,
            "{} file(s), {} discharges ({} identical duplicates counted once). w_t: the width of largest σ_h \
             (MODEL §6), reported as the {}; errors from a bootstrap over piles, B = {}, seed {:#x}. Lengths \
             with median h0 < {} d are flagged and left out of the fits. Runs stopped at the time limit are \
             counted but left out of every average and of P_clog{}.\n",
            self.inputs.files.len(),
            self.inputs.records,
            self.inputs.duplicates,
            match s.peak {
                PeakMethod::Grid => "grid argmax (the parabola vertex alongside)",
                PeakMethod::Parabola => "parabola vertex through the largest σ_h and its neighbours (the grid argmax alongside)",
            },
            s.bootstrap,
            s.seed,
            s.min_h0,
            if any_failed {
                "; so are failed runs (a deposition or discharge stopped by an error), listed per length"
            } else {
                ""
            }
        )?;
        for m in &self.models {
            write!(f, "{m}")?;
        }
        writeln!(f, "## Summary\n")?;
        let mut rows = Vec::new();
        for m in &self.models {
            for l in &m.lengths {
                let t = l.threshold.as_ref();
                rows.push(vec![
                    m.model.clone(),
                    format!("{}", l.length),
                    l.piles.to_string(),
                    if l.failed_piles == l.piles {
                        "–".into()
                    } else {
                        format!("{:.3}", l.median_h0)
                    },
                    t.map_or("–".into(), |t| pm(t.w_t, t.w_t_err)),
                    t.map_or("–".into(), |t| {
                        let e = match t.method {
                            PeakMethod::Grid => &t.grid,
                            PeakMethod::Parabola => &t.parabola,
                        };
                        format!("{:.3} – {:.3}", e.q16, e.q84)
                    }),
                    t.map_or("–".into(), |t| pm(t.grid.w_t, t.grid.err)),
                    t.map_or("–".into(), |t| pm(t.parabola.w_t, t.parabola.err)),
                    l.non_monotone.piles.to_string(),
                    l.time_limit.to_string(),
                    if l.flagged { "does not stand" } else { "" }.into(),
                    match &l.excluded {
                        None => "yes".into(),
                        Some(_) => "no".into(),
                    },
                ]);
                if any_failed {
                    let row = rows.last_mut().expect("just pushed");
                    row.insert(10, format!("{} ({} piles)", l.failed, l.failed_piles));
                }
            }
        }
        let mut header = vec![
            "model",
            "L",
            "piles",
            "median h0",
            "w_t",
            "16–84%",
            "w_t (grid)",
            "w_t (parabola)",
            "non-monotone",
            "time limit",
            "flagged",
            "in fit",
        ];
        if any_failed {
            header.insert(10, "failed");
        }
        f.write_str(&table(&header, &rows))?;
        writeln!(f, "\n## Fits of w_t(L)\n")?;
        let mut rows = Vec::new();
        for m in &self.models {
            if let Some(l) = &m.fits.linear {
                rows.push(vec![
                    m.model.clone(),
                    "w_c + a/L".into(),
                    pm(l.w_c, l.w_c_err),
                    pm(l.a, l.a_err),
                    "1 (fixed)".into(),
                    l.points.to_string(),
                    if l.dof > 0 {
                        format!("{:.2}", l.chi2 / l.dof as f64)
                    } else {
                        "–".into()
                    },
                    l.note.clone(),
                ]);
            }
            if let Some(p) = &m.fits.power_law {
                rows.push(vec![
                    m.model.clone(),
                    "w_c + a L^-ν".into(),
                    pm(p.w_c, p.w_c_err),
                    pm(p.a, p.a_err),
                    match p.nu_err {
                        Some(e) => pm(p.nu, e),
                        None => format!("{:.3}", p.nu),
                    },
                    p.points.to_string(),
                    if p.dof > 0 {
                        format!("{:.2}", p.chi2 / p.dof as f64)
                    } else {
                        "–".into()
                    },
                    p.note.clone(),
                ]);
            }
        }
        f.write_str(&table(
            &["model", "form", "w_c", "a", "ν", "points", "χ²/dof", "note"],
            &rows,
        ))?;
        for m in &self.models {
            for n in &m.fits.notes {
                writeln!(f, "- {}: {n}", m.model)?;
            }
        }
        if !self.warnings.is_empty() {
            writeln!(f, "\n## Warnings\n")?;
            for w in &self.warnings {
                writeln!(f, "- {w}")?;
            }
        }
        Ok(())
    }
}

impl fmt::Display for ModelAnalysis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "## {}\n", self.model)?;
        for l in &self.lengths {
            write!(f, "{l}")?;
        }
        if self.arches.clogged > 0 {
            write!(f, "{}", self.arches)?;
        }
        Ok(())
    }
}

impl fmt::Display for ArchAnalysis {
    /// The arches of the clogged discharges (all L): per width, then the distribution of their grains.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "### Arches (clogged discharges, all L; MODEL §6.4)\n\n{} clogged discharge(s), {} with their arch; \
             grains per arch {}.\n",
            self.clogged,
            self.with_arch,
            moments(self.grains)
        )?;
        if self.with_arch == 0 {
            return writeln!(
                f,
                "No record carries its arch (results written before sweeps recorded arches, or no chain found).\n"
            );
        }
        let rows: Vec<Vec<String>> = self
            .per_width
            .iter()
            .map(|w| {
                vec![
                    format!("{}", w.width),
                    w.clogged.to_string(),
                    w.with_arch.to_string(),
                    moments(w.grains),
                    moments(w.span),
                    moments(w.height),
                ]
            })
            .collect();
        f.write_str(&table(
            &[
                "w",
                "clogged",
                "with arch",
                "grains",
                "span (d)",
                "height (d)",
            ],
            &rows,
        ))?;
        let peak = self
            .histogram
            .iter()
            .map(|c| c.count)
            .max()
            .unwrap_or(0)
            .max(1);
        writeln!(f, "\nGrains per arch (all widths):\n```")?;
        for c in &self.histogram {
            writeln!(
                f,
                "{:>4} grains {:>6} {}",
                c.grains,
                c.count,
                "#".repeat((40 * c.count).div_ceil(peak))
            )?;
        }
        writeln!(f, "```\n")
    }
}

impl fmt::Display for LengthAnalysis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Every pile failed: no h0 to take the median of.
        let median_h0 = if self.failed_piles == self.piles {
            "–".to_string()
        } else {
            format!("{:.3} d", self.median_h0)
        };
        writeln!(
            f,
            "### L = {} ({} piles, {} discharges, median h0 = {median_h0})\n",
            self.length, self.piles, self.records
        )?;
        let rows: Vec<Vec<String>> = self
            .widths
            .iter()
            .map(|w| {
                vec![
                    format!("{}", w.width),
                    num(w.gap, 3),
                    w.used().to_string(),
                    w.time_limit.to_string(),
                    w.failed.to_string(),
                    num(w.mean_h, 3),
                    num(w.sd_h, 3),
                    num(w.mean_h_rel, 3),
                    num(w.sd_h_rel, 3),
                    num(w.p_clog, 3),
                    match (w.p_clog_lo, w.p_clog_hi) {
                        (Some(lo), Some(hi)) => format!("{lo:.3} – {hi:.3}"),
                        _ => "–".into(),
                    },
                ]
            })
            .collect();
        let mut header = vec![
            "w",
            "gap",
            "n",
            "time limit",
            "failed",
            "⟨h⟩",
            "σ_h",
            "⟨h/h0⟩",
            "σ_h/h0",
            "P_clog",
            "95% (Wilson)",
        ];
        // The failure column appears only when something failed (older reports are unchanged).
        let mut rows = rows;
        if self.failed == 0 {
            header.remove(4);
            for r in &mut rows {
                r.remove(4);
            }
        }
        f.write_str(&table(&header, &rows))?;
        writeln!(f)?;
        match &self.threshold {
            Some(t) => writeln!(
                f,
                "w_t = {:.3} ± {:.3} ({:?}; grid argmax {} ± {:.3}, parabola {:.3} ± {:.3}); largest σ_h = {:.3}; \
                 {} of {} bootstrap replicates had a peak{}",
                t.w_t,
                t.w_t_err,
                t.method,
                t.grid.w_t,
                t.grid.err,
                t.parabola.w_t,
                t.parabola.err,
                t.sd_h_max,
                t.replicates_with_peak,
                t.replicates,
                t.at_edge
                    .map_or(String::new(), |e| format!("; at the {e} width: a bound only")),
            )?,
            None => writeln!(f, "no σ_h peak")?,
        }
        writeln!(
            f,
            "non-monotone piles (emptied at one width, clogged at a wider one): {} of {}{}",
            self.non_monotone.piles,
            self.piles,
            if self.non_monotone.seeds.is_empty() {
                String::new()
            } else {
                format!(
                    " (seeds {})",
                    self.non_monotone
                        .seeds
                        .iter()
                        .take(12)
                        .map(|s| s.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                        + if self.non_monotone.seeds.len() > 12 {
                            ", …"
                        } else {
                            ""
                        }
                )
            }
        )?;
        if self.time_limit > 0 {
            writeln!(
                f,
                "{} discharge(s) stopped at the time limit: left out of the statistics",
                self.time_limit
            )?;
        }
        if self.failed > 0 {
            writeln!(
                f,
                "{} record(s) failed ({} pile(s) whose deposition failed, at every width; {} discharge(s)): \
                 left out of the statistics",
                self.failed,
                self.failed_piles,
                self.failures.len() - self.failed_piles
            )?;
            const SHOWN: usize = 10;
            for t in self.failures.iter().take(SHOWN) {
                let at = match t.width {
                    Some(w) => format!("seed {}, w = {w}, discharge", t.seed),
                    None => format!("seed {}, deposition", t.seed),
                };
                writeln!(f, "- failed: {at}: {}", t.error)?;
            }
            if self.failures.len() > SHOWN {
                writeln!(
                    f,
                    "- … {} more (analysis.json lists them all)",
                    self.failures.len() - SHOWN
                )?;
            }
        }
        if let Some(why) = &self.excluded {
            writeln!(f, "**left out of the fits**: {why}")?;
        }
        for p in &self.pdfs {
            let peak = p.counts.iter().copied().max().unwrap_or(0).max(1);
            writeln!(
                f,
                "\nPDF of h at w = {} ({} discharges, bins of {:.3} d):\n```",
                p.width,
                p.n,
                p.edges.get(1).copied().unwrap_or(0.0)
            )?;
            for (k, &c) in p.counts.iter().enumerate() {
                writeln!(
                    f,
                    "{:>8.3} – {:<8.3} {:>5} {}",
                    p.edges[k],
                    p.edges[k + 1],
                    c,
                    "#".repeat((40 * c).div_ceil(peak))
                )?;
            }
            writeln!(f, "```")?;
        }
        writeln!(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_are_aligned_markdown() {
        let t = table(
            &["w", "⟨h⟩"],
            &[
                vec!["1".into(), "10.5".into()],
                vec!["12.25".into(), "3".into()],
            ],
        );
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines[0], "| w     |  ⟨h⟩ |");
        assert_eq!(lines[1], "|:------|-----:|");
        assert_eq!(lines[2], "| 1     | 10.5 |");
        assert_eq!(lines[3], "| 12.25 |    3 |");
    }
}
