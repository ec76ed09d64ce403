//! Scenarios: a JSON description of one scene, checked field by field, turned into an engine [`Setup`].
//!
//! A [`ScenarioSpec`] is what a file says; a [`Scenario`] is a spec that passed every check that needs no grains
//! ([`ScenarioSpec::validate`]), and the only way to one is through that check ([`Scenario::new`],
//! [`Scenario::from_json_str`], [`Scenario::load`], [`Scenario::edit`]). Every section refuses unknown fields. A
//! parse or type error names the field path and the line and column (`grains.list[3].d: invalid type: …`, see
//! [`parse`]). What needs the grains, placement and the stability bounds of MODEL §4, is checked by
//! [`Scenario::prepare`]. The format with every default is documented in the README; the sections are
//! [`ScenarioSpec`], [`GrainSet`], [`Substrate`], [`Outputs`] and the hooks' [`LawConfig`].

mod grains;
pub mod kind;
pub mod parse;
pub mod schema;

use std::ops::Deref;
use std::path::Path;

use serde::{Deserialize, Serialize};

use granpile_hooks::{ContactLaws, GrainExtremes, LawConfig, ModeBound};

pub use kind::Kind;

pub use grains::{
    GrainEntry, GrainSet, LatticeGrains, RandomGrains, Substrate, Walls, MAX_GRAINS,
    PLACEMENT_ATTEMPTS,
};

use crate::check::{self, positive};
use crate::engine::{EngineKind, Precision, Setup};
use crate::error::{Error, Result};
use crate::state::Grains;

/// The scenario `granpile run` uses when given none (scenarios/small-heap.json).
pub const DEFAULT_SCENARIO: &str = include_str!("../../scenarios/small-heap.json");

/// The benchmark heap `granpile bench` starts from (scenarios/bench-heap.json).
pub const BENCH_SCENARIO: &str = include_str!("../../scenarios/bench-heap.json");

/// Largest number of steps a run may take (duration / dt); beyond it the scenario is surely a typo.
pub const MAX_STEPS: f64 = 1e12;

/// The engine of a scenario that names none, for `run` and `deposit` alike: native, the faster of the two (see
/// `granpile bench`); both engines step the same contact laws.
pub const DEFAULT_ENGINE: EngineKind = EngineKind::Native;

/// A run scenario (`granpile run FILE`): one scene as written, its grains, laws, time stepping and outputs.
/// Lengths are in d (the largest free diameter), times in sqrt(d/g), masses in m_max. Not checked;
/// [`Scenario::new`] checks it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    /// Name: letters, digits, `-`, `_` and `.` (not first); the default output folder is `out/<name>`.
    /// Required.
    pub name: String,
    /// Free text, ignored by granpile. Default: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Engine: `native` or `rapier`. Default `native` (the faster; both step the same laws).
    #[serde(default = "default_engine")]
    pub engine: EngineKind,
    /// Kernel precision: `f64`, the only one (`f32` was removed, docs/SPEED.md). Default `f64`.
    #[serde(default)]
    pub precision: Precision,
    /// Seed of every random draw of the scene (ChaCha8), a whole number ≥ 0. Default 0.
    #[serde(default)]
    pub seed: u64,
    /// Contact laws (MODEL §3). Default: the paper's normal and tangential laws, no rolling resistance.
    #[serde(default)]
    pub laws: LawConfig,
    /// Gravity vector [g_x, g_y], in g; finite. Default [0, −1].
    #[serde(default = "default_gravity")]
    pub gravity: [f64; 2],
    /// Time step, in sqrt(d/g); > 0 and within every stability bound (MODEL §4). Default: the laws' default,
    /// t_c(min)/50 or the fastest mode's equivalent.
    #[serde(default)]
    pub dt: Option<f64>,
    /// Simulated time to run, in sqrt(d/g); > 0, at most 1e12 steps. Required.
    pub duration: f64,
    /// Verlet skin, in d; in (0, 1). Default 0.1.
    #[serde(default = "default_skin")]
    pub skin: f64,
    /// Overlap, in d, at which a contact_length rolling stiffness is evaluated for the stability bound; in
    /// (0, 1) and below the largest free diameter. Default 0.05.
    #[serde(default = "default_stability_overlap")]
    pub stability_overlap: f64,
    /// The grains: exactly one of `list`, `random`, `lattice`. Required.
    pub grains: GrainSet,
    /// A substrate of fixed disks (MODEL §2.2), with optional side walls. Default: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub substrate: Option<Substrate>,
    /// Free grains whose centre falls below this height, in d, leave the system (MODEL §5.1 uses −1: grains
    /// that fall past the substrate's ends); finite. Default: none are removed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remove_below: Option<f64>,
    /// What to record. Default: a series row every 100 steps and final_state.json.
    #[serde(default)]
    pub outputs: Outputs,
    /// The overlap guard: a contact deeper than these fractions of its smaller radius stops the run
    /// (MODEL §3.1, §5.1). Default: free 1.25, fixed 4.
    #[serde(default)]
    pub overlap_guard: crate::engine::OverlapGuard,
}

/// Scenario section `outputs`: what a run records besides summary.json.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Outputs {
    /// Steps between two rows of series.csv, a whole number ≥ 1 (the first and last step are always
    /// recorded). Default 100.
    #[serde(default = "default_series_every")]
    pub series_every: u64,
    /// Write final_state.json. Default true.
    #[serde(default = "default_true")]
    pub final_state: bool,
}

impl Default for Outputs {
    fn default() -> Self {
        Self {
            series_every: default_series_every(),
            final_state: true,
        }
    }
}

fn default_engine() -> EngineKind {
    DEFAULT_ENGINE
}
fn default_gravity() -> [f64; 2] {
    [0.0, -1.0]
}
fn default_skin() -> f64 {
    0.1
}
fn default_stability_overlap() -> f64 {
    0.05
}
fn default_series_every() -> u64 {
    100
}
fn default_true() -> bool {
    true
}

impl ScenarioSpec {
    /// Checks every field that can be checked without building the grains; the error names the field.
    pub fn validate(&self) -> Result<()> {
        if self.name.is_empty()
            || self.name.starts_with('.')
            || !self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
        {
            return Err(Error::input(
                "name",
                format!(
                    "{:?} is not a usable name: it names the output folder out/<name>, so use letters, digits, \
                     '-', '_' and '.' (not first)",
                    self.name
                ),
            ));
        }
        ContactLaws::compile(&self.laws)?;
        for (k, g) in self.gravity.iter().enumerate() {
            check::finite(&format!("gravity[{k}]"), *g)?;
        }
        if let Some(dt) = self.dt {
            positive("dt", dt)?;
        }
        if let Some(y) = self.remove_below {
            check::finite("remove_below", y)?;
        }
        positive("duration", self.duration)?;
        if !(self.skin.is_finite() && self.skin > 0.0 && self.skin < 1.0) {
            return Err(Error::input(
                "skin",
                format!(
                    "must be in (0, 1) d, got {} (default 0.1: a pair list is kept for pairs closer than \
                     contact + skin)",
                    self.skin
                ),
            ));
        }
        if !(self.stability_overlap.is_finite()
            && self.stability_overlap > 0.0
            && self.stability_overlap < 1.0)
        {
            return Err(Error::input(
                "stability_overlap",
                format!("must be in (0, 1) d, got {}", self.stability_overlap),
            ));
        }
        if self.outputs.series_every == 0 {
            return Err(Error::input(
                "outputs.series_every",
                "must be at least 1 step",
            ));
        }
        self.overlap_guard.validate("overlap_guard")?;
        grains::validate(&self.grains, self.substrate.as_ref())
    }
}

/// A scenario that passed [`ScenarioSpec::validate`]; it reads as its spec (`Deref`). To change one, [`edit`]
/// it: the result is checked again.
///
/// [`edit`]: Scenario::edit
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario(ScenarioSpec);

impl Deref for Scenario {
    type Target = ScenarioSpec;
    fn deref(&self) -> &ScenarioSpec {
        &self.0
    }
}

impl TryFrom<ScenarioSpec> for Scenario {
    type Error = Error;
    fn try_from(spec: ScenarioSpec) -> Result<Self> {
        Self::new(spec)
    }
}

impl From<Scenario> for ScenarioSpec {
    fn from(s: Scenario) -> Self {
        s.0
    }
}

impl Scenario {
    /// Checks `spec` ([`ScenarioSpec::validate`]).
    pub fn new(spec: ScenarioSpec) -> Result<Self> {
        spec.validate()?;
        Ok(Self(spec))
    }

    /// Parses a scenario from JSON text and checks every field (errors name the field path, [`parse`]).
    pub fn from_json_str(text: &str) -> Result<Self> {
        Self::new(parse::from_json(text)?)
    }

    /// Reads, parses and checks a scenario file.
    pub fn load(path: &Path) -> Result<Self> {
        Self::from_json_str(&parse::read(path)?)
    }

    /// The embedded default scenario (scenarios/small-heap.json).
    pub fn default_scenario() -> Self {
        Self::from_json_str(DEFAULT_SCENARIO).expect("the embedded default scenario is valid")
    }

    /// This scenario with `change` applied, checked again.
    pub fn edit(self, change: impl FnOnce(&mut ScenarioSpec)) -> Result<Self> {
        let mut spec = self.0;
        change(&mut spec);
        Self::new(spec)
    }

    /// The spec, to change freely (then [`Scenario::new`] checks it again).
    pub fn into_spec(self) -> ScenarioSpec {
        self.0
    }

    /// Builds the grains: the `grains` section (ids 0, 1, …), then the substrate.
    pub fn build_grains(&self) -> Result<Grains> {
        grains::build(&self.grains, self.substrate.as_ref(), self.seed)
    }

    /// What the stability bounds need to know about these grains.
    fn extremes(&self, grains: &Grains) -> GrainExtremes {
        grains.stability_extremes(self.stability_overlap)
    }

    /// Builds the grains, compiles the laws, resolves dt and checks it against every mode's stability bound.
    pub fn setup(&self) -> Result<Setup> {
        Ok(self.prepare()?.setup)
    }

    /// [`Self::setup`] together with the stability bounds it checked and the number of steps.
    pub fn prepare(&self) -> Result<Prepared> {
        let grains = self.build_grains()?;
        let laws = ContactLaws::compile(&self.laws)?;
        let ext = self.extremes(&grains);
        if laws.has_rolling() && self.stability_overlap >= 2.0 * ext.r_max {
            return Err(Error::input(
                "stability_overlap",
                format!(
                    "{} is not below the largest free diameter {}; use a small overlap such as 0.05",
                    self.stability_overlap,
                    2.0 * ext.r_max
                ),
            ));
        }
        let bounds = laws.stability_bounds(&ext);
        let dt = check::time_step("dt", self.dt, &laws, &ext)?;
        let steps = (self.duration / dt - 1e-9).ceil().max(1.0);
        if steps > MAX_STEPS {
            return Err(Error::input(
                "duration",
                format!(
                    "duration / dt = {steps:e} steps is more than {MAX_STEPS:e}; shorten the duration or \
                     raise dt"
                ),
            ));
        }
        Ok(Prepared {
            setup: Setup {
                grains,
                laws,
                dt,
                gravity: self.gravity,
                skin: self.skin,
            },
            bounds,
            steps: steps as u64,
        })
    }
}

/// A scenario ready to run.
#[derive(Clone, Debug)]
pub struct Prepared {
    /// The engine input.
    pub setup: Setup,
    /// The stability bound of every active mode (MODEL §4).
    pub bounds: Vec<ModeBound>,
    /// Steps that cover the scenario's duration: ceil(duration / dt).
    pub steps: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_of(e: Error) -> String {
        match e {
            Error::Input { field, .. } => field,
            e => panic!("unexpected {e:?}"),
        }
    }

    const TWO: &str = r#"{"name": "t", "duration": 1, "gravity": [0, 0],
        "grains": {"list": [{"x": -0.5, "y": 0, "d": 1}, {"x": 0.5, "y": 0, "d": 1}]}}"#;

    #[test]
    fn defaults_are_the_documented_ones() {
        let s = Scenario::from_json_str(TWO).unwrap();
        assert_eq!(s.engine, EngineKind::Native);
        assert_eq!(s.precision, Precision::F64);
        assert_eq!(s.seed, 0);
        assert_eq!(s.skin, 0.1);
        assert_eq!(s.stability_overlap, 0.05);
        assert_eq!(s.outputs, Outputs::default());
        assert_eq!(s.laws, LawConfig::default());
        assert!(s.laws.onset_correction);
        let laws = ContactLaws::compile(&s.laws).unwrap();
        assert_eq!(laws.summary().k_n, 1000.0);
        assert_eq!(laws.summary().mu, Some(0.5));
        assert_eq!(laws.summary().rolling, "none");
        let p = s.prepare().unwrap();
        let g = s.extremes(&p.setup.grains);
        assert_eq!(p.setup.dt, laws.default_dt(&g));
        assert_eq!(p.steps, (1.0 / p.setup.dt).ceil() as u64);
    }

    #[test]
    fn a_dt_beyond_a_bound_names_the_mode_and_the_fix() {
        let text = TWO.replace(
            r#""duration": 1"#,
            r#""duration": 1, "dt": 0.05, "laws": {"rolling": {"model": "fixed"}}"#,
        );
        let s = Scenario::from_json_str(&text).unwrap();
        let e = s.setup().unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("dt: 0.05 exceeds the"), "{msg}");
        assert!(msg.contains("use dt <"), "{msg}");
        // The bound quoted is the one the hooks compute.
        let laws = ContactLaws::compile(&s.laws).unwrap();
        let grains = s.build_grains().unwrap();
        let b = laws.check_dt(0.05, &s.extremes(&grains)).unwrap_err();
        assert!(
            msg.contains(&format!("the {} stability bound", b.mode)),
            "{msg}"
        );
        assert!(msg.contains(&crate::check::sig(b.dt_max)), "{msg}");
    }

    #[test]
    fn static_checks_name_their_fields() {
        let cases = [
            (r#""duration": 1"#, r#""duration": 0"#, "duration"),
            (r#""duration": 1"#, r#""duration": 1, "skin": 1.5"#, "skin"),
            (
                r#""duration": 1"#,
                r#""duration": 1, "precision": "f32""#,
                "precision",
            ),
            (r#""name": "t""#, r#""name": "../x""#, "name"),
            (
                r#""duration": 1"#,
                r#""duration": 1, "outputs": {"series_every": 0}"#,
                "outputs.series_every",
            ),
            (r#""d": 1}, {"#, r#""d": -1}, {"#, "grains.list[0].d"),
            (
                r#""duration": 1"#,
                r#""duration": 1, "substrate": {"length": 4, "walls": {"height": 0}}"#,
                "substrate.walls.height",
            ),
            (
                r#""duration": 1"#,
                r#""duration": 1, "substrate": {"length": 1.5e5, "diameter": 0.01,
                    "walls": {"height": 3e6}}"#,
                "substrate",
            ),
        ];
        for (from, to, field) in cases {
            let text = TWO.replacen(from, to, 1);
            assert_eq!(
                field_of(Scenario::from_json_str(&text).unwrap_err()),
                field,
                "{text}"
            );
        }
    }

    #[test]
    fn every_shipped_scenario_parses_and_sets_up() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
        let mut seen = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().and_then(|e| e.to_str()) != Some("json") {
                continue;
            }
            let s = Scenario::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let p = s
                .prepare()
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(p.setup.grains.n_free >= 1);
            assert!(p.steps >= 1);
            assert_eq!(
                format!("{}.json", s.name),
                path.file_name().unwrap().to_string_lossy(),
                "a scenario's name is its file name"
            );
            seen += 1;
        }
        assert!(seen >= 5, "only {seen} scenarios found");
        assert_eq!(Scenario::default_scenario().name, "small-heap");
        assert_eq!(
            Scenario::from_json_str(BENCH_SCENARIO).unwrap().name,
            "bench-heap"
        );
    }
}
