//! Protocol configuration: every parameter of the deposition (MODEL §5.1), the discharge (§5.2), the
//! equilibrium detector (§5.3) and the surface measurement, with the defaults of MODEL §5.
//!
//! All sections are serde structs with `deny_unknown_fields`, so a misspelt field is an error, not a silent
//! default. [`DepositionConfig::validate`] and [`DischargeConfig::validate`] name the field at fault.

use serde::{Deserialize, Serialize};

use granpile_hooks::{ContactLaws, GrainExtremes};

use crate::check::{self, non_negative, positive};
use crate::engine::{OverlapGuard, Precision};
use crate::error::{Error, Result};
use crate::state::mass_for_diameter;

/// Gravity in the protocol's units (MODEL §1: g = 1 along −y).
pub const GRAVITY: [f64; 2] = [0.0, -1.0];

/// Smallest `deposition.dt_resolution`: 4 steps per half period is ω dt = π/4, near every damped bound of
/// MODEL §4.6 (the default laws' tangential bound is ω dt < 0.70, so they need ≥ 4.5, which the stability
/// check enforces); below it no law set gives results worth having.
pub const MIN_DT_RESOLUTION: f64 = 4.0;

/// Scenario section `deposition` (MODEL §5.1): the rain of rows onto the substrate, then the relaxation to
/// mechanical equilibrium (§5.3). Lengths in d, times in sqrt(d/g).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DepositionConfig {
    /// Substrate length L, in d; > 0 and a whole number (≥ 2) of substrate diameters. Required (the study's
    /// grid is 25, 50, 100, 200).
    pub length: f64,
    /// Substrate disk diameter d_s, in d; > 0, with L / d_s a whole number: the substrate is L / d_s touching
    /// disks whose surfaces span exactly [−L/2, L/2]. Default 0.1 (MODEL §2).
    #[serde(default = "default_substrate_diameter")]
    pub substrate_diameter: f64,
    /// Height of the release line (the centre line of every new row) above the substrate, in d; > d_max.
    /// Default L (MODEL §5.1: "at height L", read as the row's centre line).
    #[serde(default)]
    pub release_height: Option<f64>,
    /// Filling ratio of a row, sum of diameters / L; in (0, 1), with room for one grain and a free length
    /// above d_max. Default 0.5 (MODEL §5.1).
    #[serde(default = "default_filling")]
    pub filling: f64,
    /// Smallest free-grain diameter, in d; > 0, ≤ d_max. Default 0.95 (MODEL §2).
    #[serde(default = "default_d_min")]
    pub d_min: f64,
    /// Largest free-grain diameter, in d; > 0. The heaviest grain has mass 1. Default 1.05 (MODEL §2).
    #[serde(default = "default_d_max")]
    pub d_max: f64,
    /// Time between rows, in sqrt(d/g); > 0. Default sqrt(2 d_max / g), the time a row takes to fall d_max
    /// from rest (MODEL §5.1).
    #[serde(default)]
    pub row_interval: Option<f64>,
    /// Free grains whose centre is below y = −removal_depth leave the system; in d, > 0. Default 1 (MODEL
    /// §5.1 choice).
    #[serde(default = "default_removal_depth")]
    pub removal_depth: f64,
    /// The rain stops once the pile count changed by less than this fraction over the last
    /// `stationary_rows` rows; dimensionless, > 0. Default 0.01 (MODEL §5.1 choice).
    #[serde(default = "default_stationary_tolerance")]
    pub stationary_tolerance: f64,
    /// Number of rows over which stationarity is judged, ≥ 1. Default 20 (MODEL §5.1 choice).
    #[serde(default = "default_stationary_rows")]
    pub stationary_rows: usize,
    /// Longest simulated time of the rain phase, in sqrt(d/g); > 0. Reaching it ends the run as
    /// `time_limit`. Default 3000.
    #[serde(default = "default_rain_max_time")]
    pub max_time: f64,
    /// Longest simulated time of the relaxation after the rain, in sqrt(d/g); > 0. Reaching it ends the run
    /// as `time_limit`. Default 5000, generous: without rolling damping (the paper's γ_r = 0) a grain
    /// balanced on one contact rocks on its rolling spring almost undamped, with a time constant of ~750,
    /// where most piles relax in under 100.
    #[serde(default = "default_relax_max_time")]
    pub relax_max_time: f64,
    /// Mechanical equilibrium criteria (MODEL §5.3). Default: the MODEL's thresholds, checked every 200 steps.
    #[serde(default)]
    pub equilibrium: EquilibriumConfig,
    /// Free-surface angle measurement. Default: 1 d columns, 2 d left out at the apex, 1 d at each foot.
    #[serde(default)]
    pub surface: SurfaceConfig,
    /// Time step, in sqrt(d/g); > 0 and within every stability bound of the laws. Default: the laws' default
    /// (MODEL §4: t_c(min)/50 or smaller).
    #[serde(default)]
    pub dt: Option<f64>,
    /// Steps per half period π/ω of the fastest contact mode, which sets the default time step (MODEL §4.6); a
    /// finite number ≥ 4, and not together with `dt`. Default 50 (the fidelity presets, MODEL §4.8: `fast` 25,
    /// `accurate` 100).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dt_resolution: Option<f64>,
    /// Verlet skin passed to the engine, in d; ≥ 0. Default 0.2.
    #[serde(default = "default_skin")]
    pub skin: f64,
    /// Kernel precision: `f64`, the only one (`f32` was removed, docs/SPEED.md). Default `f64`.
    #[serde(default)]
    pub precision: Precision,
    /// Overlap, in d, at which a contact_length rolling stiffness is evaluated for the stability bound; > 0.
    /// Default 0.05.
    #[serde(default = "default_stability_overlap")]
    pub stability_overlap: f64,
    /// Simulated time between periodic checkpoints, in sqrt(d/g); > 0. Each overwrites the deposition's
    /// checkpoint file (`deposit --out`; a sweep's `piles/<pile>.partial.ckpt`) atomically with the state so
    /// far, which `granpile deposit --resume FILE` (or the rerun sweep) continues bit for bit: a killed run
    /// loses at most this much. Default: none (the checkpoint is written at the end, and on SIGINT/SIGTERM).
    #[serde(default)]
    pub checkpoint_every: Option<f64>,
    /// The overlap guard: a contact deeper than these fractions of its smaller radius stops the run (MODEL
    /// §3.1, §5.1). Default: free 1.25, fixed 4, which leave the study's rain alone up to L = 200.
    #[serde(default)]
    pub overlap_guard: OverlapGuard,
}

fn default_substrate_diameter() -> f64 {
    0.1
}
fn default_filling() -> f64 {
    0.5
}
fn default_d_min() -> f64 {
    0.95
}
fn default_d_max() -> f64 {
    1.05
}
fn default_removal_depth() -> f64 {
    1.0
}
fn default_stationary_tolerance() -> f64 {
    0.01
}
fn default_stationary_rows() -> usize {
    20
}
fn default_rain_max_time() -> f64 {
    3000.0
}
fn default_relax_max_time() -> f64 {
    5000.0
}
fn default_skin() -> f64 {
    0.2
}
fn default_stability_overlap() -> f64 {
    0.05
}

/// Criteria of mechanical equilibrium (MODEL §5.3): all must hold (and no contact sliding or at its rolling
/// cap). Each threshold is a scenario field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EquilibriumConfig {
    /// Steps between two checks, ≥ 1 (removal of fallen grains happens at the same cadence). Default 200.
    #[serde(default = "default_check_every")]
    pub check_every: u64,
    /// Largest kinetic energy per free grain, in m_max g d; > 0. Default 1e-8 (MODEL).
    #[serde(default = "default_kinetic_energy")]
    pub kinetic_energy: f64,
    /// Largest net force on a grain (contacts + weight), in its own weight m_i g; > 0. Default 1e-4 (MODEL).
    #[serde(default = "default_force")]
    pub force: f64,
    /// Largest net torque on a grain, in m_max g d; > 0. Default 1e-4 (MODEL).
    #[serde(default = "default_torque")]
    pub torque: f64,
    /// Largest |vertical substrate reaction − total weight| / total weight, dimensionless; > 0. Default 1e-3
    /// (MODEL).
    #[serde(default = "default_substrate")]
    pub substrate_vertical: f64,
    /// Largest |horizontal substrate reaction| / total weight, dimensionless; > 0. Default 1e-3 (MODEL "≈ 0").
    #[serde(default = "default_substrate")]
    pub substrate_horizontal: f64,
}

fn default_check_every() -> u64 {
    200
}
fn default_kinetic_energy() -> f64 {
    1e-8
}
fn default_force() -> f64 {
    1e-4
}
fn default_torque() -> f64 {
    1e-4
}
fn default_substrate() -> f64 {
    1e-3
}

impl Default for EquilibriumConfig {
    fn default() -> Self {
        Self {
            check_every: default_check_every(),
            kinetic_energy: default_kinetic_energy(),
            force: default_force(),
            torque: default_torque(),
            substrate_vertical: default_substrate(),
            substrate_horizontal: default_substrate(),
        }
    }
}

impl EquilibriumConfig {
    /// Checks every threshold; `prefix` is the dotted path of this section.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        if self.check_every == 0 {
            return Err(Error::input(
                format!("{prefix}.check_every"),
                "must be ≥ 1 step",
            ));
        }
        for (name, v) in [
            ("kinetic_energy", self.kinetic_energy),
            ("force", self.force),
            ("torque", self.torque),
            ("substrate_vertical", self.substrate_vertical),
            ("substrate_horizontal", self.substrate_horizontal),
        ] {
            positive(&format!("{prefix}.{name}"), v)?;
        }
        Ok(())
    }
}

/// How the free-surface angle is measured: a line fitted to the highest grain top of each column, on each
/// side (see [`crate::protocol::measure::surface_angle`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SurfaceConfig {
    /// Width of the columns in which the highest grain top is taken, in d; > 0. Default 1.
    #[serde(default = "default_bin")]
    pub bin: f64,
    /// Columns whose centre lies within this distance of x = 0 are left out (the rounded apex); in d, ≥ 0.
    /// Default 2.
    #[serde(default = "default_central")]
    pub central_exclusion: f64,
    /// Columns whose centre lies within this distance of a substrate end are left out (the rounded foot); in
    /// d, ≥ 0. Default 1.
    #[serde(default = "default_edge")]
    pub edge_exclusion: f64,
}

fn default_bin() -> f64 {
    1.0
}
fn default_central() -> f64 {
    2.0
}
fn default_edge() -> f64 {
    1.0
}

impl Default for SurfaceConfig {
    fn default() -> Self {
        Self {
            bin: default_bin(),
            central_exclusion: default_central(),
            edge_exclusion: default_edge(),
        }
    }
}

impl SurfaceConfig {
    /// Checks the fields; `prefix` is the dotted path of this section.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        positive(&format!("{prefix}.bin"), self.bin)?;
        non_negative(
            &format!("{prefix}.central_exclusion"),
            self.central_exclusion,
        )?;
        non_negative(&format!("{prefix}.edge_exclusion"), self.edge_exclusion)
    }
}

impl DepositionConfig {
    /// The defaults of MODEL §5 for a substrate of length `length`.
    pub fn new(length: f64) -> Self {
        Self {
            length,
            substrate_diameter: default_substrate_diameter(),
            release_height: None,
            filling: default_filling(),
            d_min: default_d_min(),
            d_max: default_d_max(),
            row_interval: None,
            removal_depth: default_removal_depth(),
            stationary_tolerance: default_stationary_tolerance(),
            stationary_rows: default_stationary_rows(),
            max_time: default_rain_max_time(),
            relax_max_time: default_relax_max_time(),
            equilibrium: EquilibriumConfig::default(),
            surface: SurfaceConfig::default(),
            dt: None,
            dt_resolution: None,
            skin: default_skin(),
            precision: Precision::default(),
            stability_overlap: default_stability_overlap(),
            checkpoint_every: None,
            overlap_guard: OverlapGuard::default(),
        }
    }

    /// Height of the release line (default L).
    pub fn release_height(&self) -> f64 {
        self.release_height.unwrap_or(self.length)
    }

    /// Time between rows (default sqrt(2 d_max / g)).
    pub fn row_interval(&self) -> f64 {
        self.row_interval
            .unwrap_or_else(|| (2.0 * self.d_max / -GRAVITY[1]).sqrt())
    }

    /// Number of substrate disks, L / d_s.
    pub fn substrate_count(&self) -> usize {
        (self.length / self.substrate_diameter).round() as usize
    }

    /// Extremes of the free-grain population for the stability bounds: the lightest grain has diameter d_min.
    fn extremes(&self) -> GrainExtremes {
        let m_min = mass_for_diameter(self.d_min, self.d_max);
        GrainExtremes {
            m_min,
            i_min: m_min * self.d_min * self.d_min / 8.0,
            r_max: 0.5 * self.d_max,
            free_pairs: true,
            // The protocol's only fixed grains are the substrate disks.
            r_fixed_max: 0.5 * self.substrate_diameter,
            overlap_for_bound: self.stability_overlap,
        }
    }

    /// The time step: the configured one if it passes every stability bound ([`check::time_step`]), else the
    /// laws' default.
    pub fn time_step(&self, laws: &ContactLaws<f64>) -> Result<f64> {
        let Some(steps) = self.dt_resolution else {
            return check::time_step("deposition.dt", self.dt, laws, &self.extremes());
        };
        if self.dt.is_some() {
            return Err(Error::input(
                "deposition.dt_resolution",
                "give either deposition.dt or deposition.dt_resolution, not both (a fidelity preset sets \
                 dt_resolution: drop dt to use it)",
            ));
        }
        if !(steps.is_finite() && steps >= MIN_DT_RESOLUTION) {
            return Err(Error::input(
                "deposition.dt_resolution",
                format!(
                    "must be a finite number ≥ {MIN_DT_RESOLUTION} (steps per half period of the fastest \
                     contact mode; default 50), got {steps}"
                ),
            ));
        }
        let dt = laws.dt_for_resolution(&self.extremes(), steps);
        check::stable_dt(
            "deposition.dt_resolution",
            dt,
            laws,
            &self.extremes(),
            "or omit deposition.dt_resolution for the default",
        )?;
        Ok(dt)
    }

    /// Checks every field and names the one at fault.
    pub fn validate(&self) -> Result<()> {
        positive("deposition.length", self.length)?;
        positive("deposition.substrate_diameter", self.substrate_diameter)?;
        let n = self.length / self.substrate_diameter;
        if (n - n.round()).abs() > 1e-6 * n.max(1.0) || n.round() < 2.0 {
            return Err(Error::input(
                "deposition.length",
                format!(
                    "must be a whole number (≥ 2) of substrate diameters ({}), got L/d_s = {n}; \
                     adjust length or substrate_diameter",
                    self.substrate_diameter
                ),
            ));
        }
        if let Some(h) = self.release_height {
            positive("deposition.release_height", h)?;
            if h <= self.d_max {
                return Err(Error::input(
                    "deposition.release_height",
                    format!("must be above the substrate by more than d_max, got {h}"),
                ));
            }
        }
        positive("deposition.d_min", self.d_min)?;
        positive("deposition.d_max", self.d_max)?;
        if self.d_min > self.d_max {
            return Err(Error::input(
                "deposition.d_min",
                format!("must not exceed d_max ({}), got {}", self.d_max, self.d_min),
            ));
        }
        if !(self.filling.is_finite() && self.filling > 0.0 && self.filling < 1.0) {
            return Err(Error::input(
                "deposition.filling",
                format!("must be in (0, 1), got {}", self.filling),
            ));
        }
        if self.filling * self.length < 0.5 * (self.d_min + self.d_max) {
            return Err(Error::input(
                "deposition.filling",
                format!(
                    "a row of filling × L = {} d holds no grain; raise filling or length",
                    self.filling * self.length
                ),
            ));
        }
        if (1.0 - self.filling) * self.length <= self.d_max {
            return Err(Error::input(
                "deposition.filling",
                format!(
                    "leaves (1 − filling) × L = {} d of free line, less than d_max: lower filling",
                    (1.0 - self.filling) * self.length
                ),
            ));
        }
        if let Some(t) = self.row_interval {
            positive("deposition.row_interval", t)?;
        }
        positive("deposition.removal_depth", self.removal_depth)?;
        positive("deposition.stationary_tolerance", self.stationary_tolerance)?;
        if self.stationary_rows == 0 {
            return Err(Error::input(
                "deposition.stationary_rows",
                "must be ≥ 1 row",
            ));
        }
        positive("deposition.max_time", self.max_time)?;
        positive("deposition.relax_max_time", self.relax_max_time)?;
        self.equilibrium.validate("deposition.equilibrium")?;
        self.surface.validate("deposition.surface")?;
        non_negative("deposition.skin", self.skin)?;
        positive("deposition.stability_overlap", self.stability_overlap)?;
        if let Some(t) = self.checkpoint_every {
            positive("deposition.checkpoint_every", t)?;
        }
        self.overlap_guard.validate("deposition.overlap_guard")?;
        Ok(())
    }
}

/// Discharge settings (MODEL §5.2): a sweep's `discharge` patch is laid over them. Times in sqrt(d/g).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DischargeConfig {
    /// Longest simulated time of a discharge, in sqrt(d/g); > 0. Reaching it ends the run as `time_limit`.
    /// Default 1000.
    #[serde(default = "default_discharge_max_time")]
    pub max_time: f64,
    /// Grains below y = −removal_depth leave the system; in d, > 0. Default: the deposition's value.
    #[serde(default)]
    pub removal_depth: Option<f64>,
    /// The pile above the orifice counts as gone once no grain has covered x = 0 for this long, in
    /// sqrt(d/g); ≥ 0 (a single instant without a grain over the orifice can happen inside a flow). Default 1.
    #[serde(default = "default_empty_hold")]
    pub empty_hold: f64,
    /// Mechanical equilibrium criteria (MODEL §5.3) of the clogged state. Default: the MODEL's thresholds.
    #[serde(default)]
    pub equilibrium: EquilibriumConfig,
    /// Run the discharge with another engine than the one that deposited the pile. Default: the pile's.
    #[serde(default)]
    pub engine: Option<EngineOverride>,
    /// The overlap guard (MODEL §3.1, §5.1). Default: free 1.25, fixed 4.
    #[serde(default)]
    pub overlap_guard: OverlapGuard,
}

/// Engine and precision of a discharge, when they differ from the checkpoint's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EngineOverride {
    /// Engine: `native` or `rapier`. Required.
    pub kind: crate::engine::EngineKind,
    /// Kernel precision: `f64`, the only one (`f32` was removed, docs/SPEED.md). Default `f64`.
    #[serde(default)]
    pub precision: Precision,
}

fn default_discharge_max_time() -> f64 {
    1000.0
}
fn default_empty_hold() -> f64 {
    1.0
}

impl Default for DischargeConfig {
    fn default() -> Self {
        Self {
            max_time: default_discharge_max_time(),
            removal_depth: None,
            empty_hold: default_empty_hold(),
            equilibrium: EquilibriumConfig::default(),
            engine: None,
            overlap_guard: OverlapGuard::default(),
        }
    }
}

impl DischargeConfig {
    /// Checks every field and names the one at fault.
    pub fn validate(&self) -> Result<()> {
        positive("discharge.max_time", self.max_time)?;
        if let Some(d) = self.removal_depth {
            positive("discharge.removal_depth", d)?;
        }
        non_negative("discharge.empty_hold", self.empty_hold)?;
        self.overlap_guard.validate("discharge.overlap_guard")?;
        self.equilibrium.validate("discharge.equilibrium")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_follow_the_model() {
        let c: DepositionConfig = serde_json::from_str(r#"{"length": 25}"#).unwrap();
        assert_eq!(c, DepositionConfig::new(25.0));
        assert_eq!(c.substrate_count(), 250);
        assert_eq!(c.release_height(), 25.0);
        assert!((c.row_interval() - (2.0f64 * 1.05).sqrt()).abs() < 1e-15);
        assert_eq!(c.equilibrium.kinetic_energy, 1e-8);
        c.validate().unwrap();
    }

    #[test]
    fn unknown_and_bad_fields_are_named() {
        assert!(
            serde_json::from_str::<DepositionConfig>(r#"{"length": 25, "lenght": 3}"#).is_err()
        );
        let mut c = DepositionConfig::new(25.05);
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("deposition.length"), "{e}");
        c.length = 25.0;
        c.filling = 1.5;
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("deposition.filling"));
        c.filling = 0.5;
        c.equilibrium.check_every = 0;
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("deposition.equilibrium.check_every"));
    }

    #[test]
    fn a_time_step_beyond_the_bound_is_refused() {
        let laws = ContactLaws::compile(&granpile_hooks::LawConfig::default()).unwrap();
        let mut c = DepositionConfig::new(20.0);
        let dt = c.time_step(&laws).unwrap();
        assert!(dt > 0.0);
        c.dt = Some(1.0);
        let e = c.time_step(&laws).unwrap_err().to_string();
        assert!(
            e.starts_with("deposition.dt: 1 exceeds the tangential stability bound"),
            "{e}"
        );
    }
}
