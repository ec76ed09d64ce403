//! `granpile bench --vs-lammps`: the benchmark heap stepped by LAMMPS and by granpile's engines, side by side.
//!
//! The native f64 engine lets the heap fall and settle (the warm-up of [`super::bench`]); the settled state is
//! written as a LAMMPS data file (`io::export`, exact masses) next to `bench/lammps/in.bench` (the laws matched
//! to granpile's, see bench/lammps/README.md), and every granpile engine starts from that same state and its
//! contact histories. Then `repeats` rounds alternate: one LAMMPS process timing `steps` steps (its own
//! "Loop time", start-up excluded), then a block of `steps` steps of each granpile engine. Medians over
//! rounds are reported, counting all particles (free and fixed) and per free grain, with ratios to LAMMPS.
//! Pin the whole run to one core (`taskset -c 0 granpile bench --vs-lammps`): LAMMPS inherits it and runs one
//! MPI rank with `OMP_NUM_THREADS=1`.

use std::fmt;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde::Serialize;

use super::bench::{bench_scenario, median, time_block, BenchOptions, Heap};
use crate::engine::{self, Engine, EngineKind, Precision};
use crate::error::{Error, Result};
use crate::io::export::{export, ExportFormat};
use crate::protocol::driver::{Driver, Guard, Until};

/// The LAMMPS input of the comparison (kept in the repository as bench/lammps/in.bench).
pub const IN_BENCH: &str = include_str!("../../bench/lammps/in.bench");

/// One code's result in the comparison.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CodeBench {
    /// "lammps", or the granpile engine and precision.
    pub code: String,
    /// Particles stepped (free and fixed).
    pub particles: usize,
    /// Free grains.
    pub free_grains: usize,
    /// Median over rounds of particles × steps / wall time.
    pub particle_steps_per_s: f64,
    /// Median over rounds of free grains × steps / wall time.
    pub free_steps_per_s: f64,
    /// Rate (all particles) of every round, in order.
    pub samples: Vec<f64>,
}

/// The comparison's report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VsLammpsReport {
    /// Timed steps per round.
    pub steps: u64,
    /// Rounds.
    pub repeats: usize,
    /// The LAMMPS executable used.
    pub lammps: PathBuf,
    /// Where the data file and input were written.
    pub dir: PathBuf,
    /// LAMMPS first, then the granpile engines.
    pub codes: Vec<CodeBench>,
}

/// The LAMMPS executable: `explicit`, else `$LAMMPS`, else `lmp`, `lmp_serial` or `lmp_mpi` on `PATH`.
/// Missing: an input error (exit code 2) that says how to get it.
pub fn find_lammps(explicit: Option<&Path>) -> Result<PathBuf> {
    let how =
        "install it with `python3 -m venv VENV && VENV/bin/pip install lammps mpich`, then pass \
               --lammps VENV/bin/lmp (its VENV/lib is put on LD_LIBRARY_PATH), or set $LAMMPS";
    if let Some(p) = explicit {
        return if p.is_file() {
            Ok(p.to_path_buf())
        } else {
            Err(Error::input(
                "--lammps",
                format!("{} is not a file; {how}", p.display()),
            ))
        };
    }
    if let Some(p) = std::env::var_os("LAMMPS").map(PathBuf::from) {
        if p.is_file() {
            return Ok(p);
        }
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    for dir in std::env::split_paths(&path) {
        for name in ["lmp", "lmp_serial", "lmp_mpi"] {
            let p = dir.join(name);
            if p.is_file() {
                return Ok(p);
            }
        }
    }
    Err(Error::input(
        "--lammps",
        format!("no LAMMPS executable found (neither $LAMMPS nor lmp on PATH); {how}"),
    ))
}

/// Runs LAMMPS once on the data file: (atoms, loop seconds) of the timed run.
fn run_lammps(
    lmp: &Path,
    dir: &Path,
    steps: u64,
    dt: f64,
    skin: f64,
    g: f64,
) -> Result<(usize, f64)> {
    let log = dir.join("log.lammps");
    let mut cmd = Command::new(lmp);
    cmd.current_dir(dir)
        .args(["-in", "in.bench", "-screen", "none", "-log", "log.lammps"])
        .args(["-var", "data", "bench.data"])
        .args(["-var", "steps", &steps.to_string()])
        .args(["-var", "dt", &dt.to_string()])
        .args(["-var", "skin", &skin.to_string()])
        .args(["-var", "gravity", &g.to_string()])
        .env("OMP_NUM_THREADS", "1");
    // A venv's lmp needs the venv's lib (MPICH) on the library path.
    if let Some(lib) = lmp
        .parent()
        .and_then(Path::parent)
        .map(|p| p.join("lib"))
        .filter(|l| l.is_dir())
    {
        let old = std::env::var_os("LD_LIBRARY_PATH").unwrap_or_default();
        let mut paths = vec![lib];
        paths.extend(std::env::split_paths(&old));
        if let Ok(joined) = std::env::join_paths(paths) {
            cmd.env("LD_LIBRARY_PATH", joined);
        }
    }
    let out = cmd.output().map_err(|e| Error::io(lmp, e))?;
    let text = std::fs::read_to_string(&log).unwrap_or_default();
    // The last "Loop time of T on P procs for N steps with M atoms" is the timed run.
    let parsed = text
        .lines()
        .rev()
        .find(|l| l.starts_with("Loop time of"))
        .and_then(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            Some((w.get(11)?.parse().ok()?, w.get(3)?.parse().ok()?))
        });
    match parsed {
        Some(r) if out.status.success() => Ok(r),
        _ => Err(Error::input(
            "--lammps",
            format!(
                "{} failed on {} ({}); its log: {}\n{}",
                lmp.display(),
                dir.join("in.bench").display(),
                out.status,
                log.display(),
                text.lines()
                    .rev()
                    .take(8)
                    .collect::<Vec<_>>()
                    .into_iter()
                    .rev()
                    .collect::<Vec<_>>()
                    .join("\n")
            ),
        )),
    }
}

/// Runs the comparison (see the module docs).
pub fn vs_lammps(opts: &BenchOptions, lammps: Option<&Path>) -> Result<VsLammpsReport> {
    let lmp = find_lammps(lammps)?;
    let s = bench_scenario(opts.grains)?;
    let prepared = s.prepare()?;
    let setup = prepared.setup.clone();
    let guard = Some(Guard {
        limits: s.overlap_guard,
        field: "overlap_guard".into(),
        k_n: s.laws.normal.k_n,
    });
    let mut first = engine::build(EngineKind::Native, Precision::F64, prepared.setup);
    Driver {
        removal: s.remove_below,
        guard: guard.clone(),
        until: Until::step(opts.warmup),
        ..Driver::default()
    }
    .run(
        first.as_mut(),
        &mut Heap {
            last: Some(opts.warmup),
        },
    )?;
    let settled = first.grains().clone();
    let contacts = first.contacts();
    let dir = std::env::temp_dir().join(format!("granpile-vs-lammps-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    export(&settled, ExportFormat::Lammps, &dir.join("bench.data"))?;
    let input = dir.join("in.bench");
    std::fs::write(&input, IN_BENCH).map_err(|e| Error::io(&input, e))?;

    let mut engines: Vec<(String, Box<dyn Engine>)> = vec![("native f64".into(), first)];
    let mut rapier = engine::build(
        EngineKind::Rapier,
        Precision::F64,
        engine::Setup {
            grains: settled.clone(),
            ..setup.clone()
        },
    );
    rapier.restore_contacts(&contacts);
    engines.push(("rapier f64".into(), rapier));
    let gravity = -setup.gravity[1];
    let mut lammps_rates = Vec::new();
    let mut lammps_atoms = 0;
    let mut rates = vec![Vec::new(); engines.len()];
    for _ in 0..opts.repeats {
        let (atoms, secs) = run_lammps(&lmp, &dir, opts.steps, setup.dt, setup.skin, gravity)?;
        lammps_atoms = atoms;
        lammps_rates.push((atoms as u64 * opts.steps) as f64 / secs.max(f64::MIN_POSITIVE));
        for (k, (_, e)) in engines.iter_mut().enumerate() {
            rates[k].push(time_block(e.as_mut(), &guard, opts.steps)?.0);
        }
    }
    let n_fixed = settled.len() - settled.n_free;
    let code = |name: String, particles: usize, samples: Vec<f64>| {
        let rate = median(&samples);
        let free = particles.saturating_sub(n_fixed);
        CodeBench {
            code: name,
            particles,
            free_grains: free,
            particle_steps_per_s: rate,
            free_steps_per_s: rate * free as f64 / particles.max(1) as f64,
            samples,
        }
    };
    let mut codes = vec![code("lammps".into(), lammps_atoms, lammps_rates)];
    for ((name, e), samples) in engines.iter().zip(rates) {
        codes.push(code(name.clone(), e.grains().len(), samples));
    }
    Ok(VsLammpsReport {
        steps: opts.steps,
        repeats: opts.repeats,
        lammps: lmp,
        dir,
        codes,
    })
}

impl fmt::Display for VsLammpsReport {
    /// A table: one line per code with its medians and the ratios to LAMMPS.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} rounds of {} steps, alternating; LAMMPS: {}; files in {}",
            self.repeats,
            self.steps,
            self.lammps.display(),
            self.dir.display()
        )?;
        writeln!(
            f,
            "{:<11} {:>9} {:>6} {:>18} {:>14} {:>16} {:>14}",
            "code",
            "particles",
            "free",
            "particle-steps/s",
            "vs LAMMPS",
            "free-grain-st/s",
            "vs LAMMPS"
        )?;
        let (l_all, l_free) = self
            .codes
            .first()
            .map_or((1.0, 1.0), |c| (c.particle_steps_per_s, c.free_steps_per_s));
        for c in &self.codes {
            writeln!(
                f,
                "{:<11} {:>9} {:>6} {:>18.4e} {:>13.2}x {:>16.4e} {:>13.2}x",
                c.code,
                c.particles,
                c.free_grains,
                c.particle_steps_per_s,
                c.particle_steps_per_s / l_all,
                c.free_steps_per_s,
                c.free_steps_per_s / l_free
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use granpile_hooks::rolling::{RollingConfig, REFERENCE_RADIUS};

    /// `rolling sds k_roll gamma_roll mu_roll` of the `pair_coeff` line for `types` in in.bench.
    fn sds(types: &str) -> [f64; 3] {
        let mut lines = IN_BENCH.lines();
        while let Some(line) = lines.next() {
            if !line.starts_with(&format!("pair_coeff      {types} ")) {
                continue;
            }
            // The line continues (`&`) until the rolling model.
            let mut text = line.to_string();
            while !text.contains("rolling sds") {
                text.push_str(lines.next().expect("the pair_coeff continues"));
            }
            let rest = text.split("rolling sds").nth(1).unwrap();
            let v: Vec<f64> = rest
                .split_whitespace()
                .take(3)
                .map(|x| x.parse().unwrap())
                .collect();
            return [v[0], v[1], v[2]];
        }
        panic!("no pair_coeff {types} in in.bench");
    }

    /// MODEL §3.3: `displacement = rolling_velocity` is LAMMPS `rolling sds` with k_roll = k_r/R_ref² and
    /// mu_roll = μ_r/R_ref, R_ref = d/4. For the bench heap's fixed law (k_r = 2.5, μ_r = 0.025) those are
    /// in.bench's coefficients for every type pair (`* *`: k_roll = 40, mu_roll = 0.1, unit disks); its
    /// free–substrate line (`1 2`, R_eff = 1/22) is the same `spin` law rescaled per pair, which is what
    /// `rolling_velocity` does not do.
    #[test]
    fn in_bench_rolling_coefficients_are_the_rolling_velocity_mapping() {
        let laws = bench_scenario(100).unwrap().laws.clone();
        let RollingConfig::Fixed { l_c, gamma_r, .. } = laws.rolling else {
            panic!("the bench heap has the fixed rolling law");
        };
        let compiled = granpile_hooks::ContactLaws::compile(&laws).unwrap();
        let (k_n, mu) = (compiled.summary().k_n, compiled.summary().mu.unwrap());
        let (k_r, mu_r) = (k_n * l_c * l_c, mu * l_c);
        assert_eq!((k_r, mu_r), (2.5, 0.025));
        let [k_roll, gamma_roll, mu_roll] = sds("* *");
        assert_eq!(k_roll, k_r / (REFERENCE_RADIUS * REFERENCE_RADIUS));
        assert_eq!(mu_roll, mu_r / REFERENCE_RADIUS);
        assert_eq!(gamma_roll, gamma_r);
        assert_eq!((k_roll, mu_roll), (40.0, 0.1));
        // The free–substrate pair, d = 1 on d = 0.1: spin's k_r and μ_r over that pair's R_eff.
        let r_eff: f64 = 0.5 * 0.05 / 0.55;
        let [k_sub, _, mu_sub] = sds("1 2");
        assert!(
            (k_sub / (k_r / (r_eff * r_eff)) - 1.0).abs() < 1e-12,
            "{k_sub}"
        );
        assert!((mu_sub / (mu_r / r_eff) - 1.0).abs() < 1e-12, "{mu_sub}");
    }
}
