//! Rolling resistance after Jiang, Yu & Harris (2005), as simplified by the paper (MODEL §3.3).
//!
//! δ_r = Σ (ω_i − ω_j) dt over the life of the contact; τ_rr = −k_r δ_r capped at μ_r f_el, with k_r = k_n l_c²
//! and μ_r = μ l_c. The moment on j is −τ_rr (equal and opposite: a granpile choice, MODEL §3.3). l_c is either fixed or follows
//! the contact through a pluggable [`ContactLengthRule`].
//!
//! Two options of the sensitivity study (MODEL §3.3), both defaulting to the law above bit for bit:
//! - [`RollingDisplacement`]: `spin` (the above) or `rolling_velocity` (Jiang's original and LAMMPS
//!   `rolling sds`: the spring is the length R_eff δ_r, so each contact's k_r and γ_r scale by s² and its cap by
//!   s, s = R_eff/[`REFERENCE_RADIUS`], a factor the kernel forms from the contact's radii);
//! - `substrate`: whether contacts with a fixed grain carry rolling resistance; with `false` the compiled law
//!   set holds a second set for those contacts, without the rolling moment
//!   ([`crate::law::ContactLaws::fixed_pairs`]).

use serde::{Deserialize, Serialize};

use crate::error::LawError;
use crate::geometry::ContactGeometry;
use crate::real::Real;

/// Scenario section `laws.rolling`, chosen by `model`: `none` (default), `fixed` or `contact_length`
/// (`contact-length` is accepted too). Rolling resistance needs friction (μ > 0): its cap is μ l_c f_el.
/// `fixed` and `contact_length` take two options of the sensitivity study, `displacement` and `substrate`
/// (MODEL §3.3).
///
/// Serialised and described (JSON Schema) as the internally tagged enum it is; deserialised through one flat
/// record so that a parse error names the field at fault (`laws.rolling.displacement`, not
/// `laws.rolling`: an internally tagged enum buffers its fields, and the error path stops at the enum), and a
/// field the chosen model does not have is refused, `none` included.
#[derive(Clone, Debug, Default, PartialEq, Serialize, schemars::JsonSchema)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum RollingConfig {
    /// `none`: no rolling resistance (the earlier study's model): no history, no work.
    #[default]
    None,
    /// `fixed`: the same contact length l_c for every contact at every time.
    Fixed {
        /// Contact length l_c, in d; in (0, 1]. Default 0.05 (the paper's).
        #[serde(default = "default_l_c")]
        l_c: f64,
        /// Rolling damping γ_r: torque −γ_r (ω_i − ω_j), in m_max g d sqrt(d/g); finite, ≥ 0. Default 0 (off,
        /// as in the paper).
        #[serde(default)]
        gamma_r: f64,
        /// What the rolling spring is stretched by: `spin` (the paper's δ_r = Σ (ω_i − ω_j) dt) or
        /// `rolling_velocity` (Jiang's and LAMMPS `rolling sds`: the spring is a length stretched by
        /// R_eff (ω_i − ω_j), so k_r and γ_r scale with (R_eff/R_ref)² and the cap with R_eff/R_ref,
        /// R_ref = d/4). Default `spin`. MODEL §3.3.
        #[serde(default, skip_serializing_if = "RollingDisplacement::is_spin")]
        #[schemars(extend("default" = "spin"))]
        displacement: RollingDisplacement,
        /// Whether contacts with a fixed grain (substrate, walls) carry rolling resistance. Default true;
        /// false: only contacts between two free grains do (a contact with a fixed grain has no rolling
        /// moment and keeps δ_r = 0). MODEL §3.3.
        #[serde(default = "default_true", skip_serializing_if = "is_true")]
        #[schemars(extend("default" = true))]
        substrate: bool,
    },
    /// `contact_length`: l_c follows the contact geometry, read by `rule`.
    #[serde(alias = "contact-length")]
    ContactLength {
        /// How l_c is read off the contact: `overlap` or `chord`. Default `overlap` (MODEL §3.3).
        #[serde(default)]
        rule: ContactLengthRule,
        /// Rolling damping γ_r: torque −γ_r (ω_i − ω_j), in m_max g d sqrt(d/g); finite, ≥ 0. Default 0 (off,
        /// as in the paper).
        #[serde(default)]
        gamma_r: f64,
        /// What the rolling spring is stretched by: `spin` (the paper's δ_r = Σ (ω_i − ω_j) dt) or
        /// `rolling_velocity` (Jiang's and LAMMPS `rolling sds`: the spring is a length stretched by
        /// R_eff (ω_i − ω_j), so k_r and γ_r scale with (R_eff/R_ref)² and the cap with R_eff/R_ref,
        /// R_ref = d/4). Default `spin`. MODEL §3.3.
        #[serde(default, skip_serializing_if = "RollingDisplacement::is_spin")]
        #[schemars(extend("default" = "spin"))]
        displacement: RollingDisplacement,
        /// Whether contacts with a fixed grain (substrate, walls) carry rolling resistance. Default true;
        /// false: only contacts between two free grains do (a contact with a fixed grain has no rolling
        /// moment and keeps δ_r = 0). MODEL §3.3.
        #[serde(default = "default_true", skip_serializing_if = "is_true")]
        #[schemars(extend("default" = true))]
        substrate: bool,
    },
}

/// Build the two models in code with [`RollingConfig::fixed`] and [`RollingConfig::contact_length`], and vary
/// the two sensitivity options with [`RollingConfig::with_displacement`] and
/// [`RollingConfig::with_substrate`]. Both options are written out only when they differ from their defaults,
/// so a scenario with the default options serialises (and hashes, as a sweep's `scenario_hash` does) exactly as
/// before they existed.
impl RollingConfig {
    /// `fixed` with contact length `l_c` and rolling damping `gamma_r`, default options.
    pub fn fixed(l_c: f64, gamma_r: f64) -> Self {
        RollingConfig::Fixed {
            l_c,
            gamma_r,
            displacement: RollingDisplacement::Spin,
            substrate: true,
        }
    }

    /// `contact_length` with rule `rule` and rolling damping `gamma_r`, default options.
    pub fn contact_length(rule: ContactLengthRule, gamma_r: f64) -> Self {
        RollingConfig::ContactLength {
            rule,
            gamma_r,
            displacement: RollingDisplacement::Spin,
            substrate: true,
        }
    }

    /// The same model with `laws.rolling.displacement` set (no effect on `none`, which has no fields).
    pub fn with_displacement(mut self, value: RollingDisplacement) -> Self {
        match &mut self {
            RollingConfig::None => {}
            RollingConfig::Fixed { displacement, .. }
            | RollingConfig::ContactLength { displacement, .. } => *displacement = value,
        }
        self
    }

    /// The same model with `laws.rolling.substrate` set (no effect on `none`, which has no fields).
    pub fn with_substrate(mut self, value: bool) -> Self {
        match &mut self {
            RollingConfig::None => {}
            RollingConfig::Fixed { substrate, .. }
            | RollingConfig::ContactLength { substrate, .. } => *substrate = value,
        }
        self
    }

    /// `laws.rolling.displacement` (`spin` for `none`).
    pub fn displacement(&self) -> RollingDisplacement {
        match *self {
            RollingConfig::None => RollingDisplacement::Spin,
            RollingConfig::Fixed { displacement, .. }
            | RollingConfig::ContactLength { displacement, .. } => displacement,
        }
    }

    /// The options that differ from their defaults, in words for summaries and captions: `""`, or e.g.
    /// `", rolling_velocity displacement, none on fixed grains"`.
    pub fn options_note(&self) -> String {
        let mut out = String::new();
        if !self.displacement().is_spin() {
            out.push_str(", rolling_velocity displacement");
        }
        if !self.substrate() {
            out.push_str(", none on fixed grains");
        }
        out
    }

    /// `laws.rolling.substrate` (true for `none`, where it has nothing to switch off).
    pub fn substrate(&self) -> bool {
        match *self {
            RollingConfig::None => true,
            RollingConfig::Fixed { substrate, .. }
            | RollingConfig::ContactLength { substrate, .. } => substrate,
        }
    }
}

fn default_l_c() -> f64 {
    0.05
}

/// `laws.rolling.model`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
enum RollingModel {
    None,
    Fixed,
    #[serde(alias = "contact-length")]
    ContactLength,
}

/// Every field any rolling model has, as read from a scenario; [`RollingConfig`]'s `Deserialize` checks that
/// the model has each field given and fills in the defaults.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRolling {
    model: RollingModel,
    l_c: Option<f64>,
    gamma_r: Option<f64>,
    rule: Option<ContactLengthRule>,
    displacement: Option<RollingDisplacement>,
    substrate: Option<bool>,
}

impl<'de> Deserialize<'de> for RollingConfig {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let raw = RawRolling::deserialize(deserializer)?;
        let (name, allowed): (&str, &[&str]) = match raw.model {
            RollingModel::None => ("none", &[]),
            RollingModel::Fixed => ("fixed", &["l_c", "gamma_r", "displacement", "substrate"]),
            RollingModel::ContactLength => (
                "contact_length",
                &["rule", "gamma_r", "displacement", "substrate"],
            ),
        };
        let given = [
            ("l_c", raw.l_c.is_some()),
            ("gamma_r", raw.gamma_r.is_some()),
            ("rule", raw.rule.is_some()),
            ("displacement", raw.displacement.is_some()),
            ("substrate", raw.substrate.is_some()),
        ];
        if let Some((field, _)) = given.iter().find(|(f, g)| *g && !allowed.contains(f)) {
            // "unknown field `x`" lets the scenario parser name `laws.rolling.x`.
            return Err(serde::de::Error::custom(format!(
                "unknown field `{field}`: the rolling model `{name}` has {}",
                if allowed.is_empty() {
                    "no fields".to_string()
                } else {
                    format!("only {}", allowed.join(", "))
                }
            )));
        }
        let gamma_r = raw.gamma_r.unwrap_or(0.0);
        let displacement = raw.displacement.unwrap_or_default();
        let substrate = raw.substrate.unwrap_or(true);
        Ok(match raw.model {
            RollingModel::None => RollingConfig::None,
            RollingModel::Fixed => RollingConfig::Fixed {
                l_c: raw.l_c.unwrap_or_else(default_l_c),
                gamma_r,
                displacement,
                substrate,
            },
            RollingModel::ContactLength => RollingConfig::ContactLength {
                rule: raw.rule.unwrap_or_default(),
                gamma_r,
                displacement,
                substrate,
            },
        })
    }
}

fn default_true() -> bool {
    true
}

fn is_true(b: &bool) -> bool {
    *b
}

/// The reference contact radius R_ref = d/4 of `displacement = rolling_velocity`: R_eff of a contact between
/// two grains of diameter d, the length unit (MODEL §1) and the centre of the ±5% polydisperse population
/// (MODEL §2.1). Such a contact has exactly the `spin` law's k_r and μ_r, so the two readings differ only for
/// contacts of other sizes (a grain on a 0.1 d substrate disk: R_eff = d/22, k_r × 0.033, cap × 0.18).
///
/// Why d and not d_max: d is the unit in which the paper states l_c = 0.05 d (k_r = 2.5, μ_r = 0.025 d) and
/// the grain it describes; d_max (the mass unit, MODEL §2.1) is a bound of the grain set's range that a
/// scenario can move, which would then rescale every contact's k_r with it. With R_ref = d/4, LAMMPS
/// `rolling sds` on unit disks takes k_roll = k_r/R_ref² = 40 and mu_roll = μ_r/R_ref = 0.1
/// (bench/lammps/in.bench).
pub const REFERENCE_RADIUS: f64 = 0.25;

/// Scenario field `laws.rolling.displacement`: what the rolling spring of MODEL §3.3 is stretched by.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum RollingDisplacement {
    /// `spin` (default, the paper's simplification): δ_r = Σ (ω_i − ω_j) dt, moment −k_r δ_r − γ_r (ω_i − ω_j)
    /// capped at μ_r f_el, the same k_r and μ_r for every pair.
    #[default]
    Spin,
    /// `rolling_velocity` (Jiang et al.'s original, LAMMPS `rolling sds`): the rolling displacement is the
    /// length u_r = R_eff δ_r built from the rolling velocity R_eff (ω_i − ω_j), R_eff = R_i R_j/(R_i + R_j);
    /// the rolling force −k_roll u_r − γ_roll u̇_r is capped at μ_roll f_el and the moment is R_eff times it,
    /// with k_roll = k_r/R_ref², γ_roll = γ_r/R_ref², μ_roll = μ_r/R_ref and R_ref = d/4. So the moment is
    /// −k_r s² δ_r − γ_r s² (ω_i − ω_j) capped at s μ_r f_el, s = R_eff/R_ref.
    RollingVelocity,
}

impl RollingDisplacement {
    /// Whether this is the default, `spin`.
    pub fn is_spin(&self) -> bool {
        *self == RollingDisplacement::Spin
    }

    /// The per-contact factor s = R_eff/R_ref of `rolling_velocity` (1 for `spin`), for radii `r_i`, `r_j`.
    pub fn scale(self, r_i: f64, r_j: f64) -> f64 {
        match self {
            RollingDisplacement::Spin => 1.0,
            RollingDisplacement::RollingVelocity => r_i * r_j / (r_i + r_j) / REFERENCE_RADIUS,
        }
    }
}

/// How a contact-length dependent rolling law measures l_c: `overlap` (default) or `chord`.
///
/// The default is the reading the medium study's evidence supports (MODEL §3.3, docs/STUDY.md): with l_c = δ
/// the fixed model's l_c = 0.05 d is a deformation of 5% of d shared by every contact, the "extreme" regime the
/// reference study says it is, and w_t(L) of every model follows w_c + a/L; with the chord, contact-length
/// piles are steeper than fixed ones and their w_t(L) does not follow that form.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum ContactLengthRule {
    /// `overlap`: the overlap depth, l_c = δ (the default: the reading the study's results support).
    #[default]
    Overlap,
    /// `chord`: the geometric chord of the two overlapping circles, l_c ≈ 2 sqrt(2 R_eff δ) (the second
    /// reading, for comparison).
    Chord,
}

impl ContactLengthRule {
    /// l_c of a contact under this rule.
    #[inline(always)]
    pub fn length<F: Real>(self, g: &ContactGeometry<F>) -> F {
        match self {
            ContactLengthRule::Chord => g.chord(),
            ContactLengthRule::Overlap => g.overlap,
        }
    }

    /// l_c at overlap δ between equal disks of radius r (used for the stability bound).
    pub fn length_at(self, r: f64, overlap: f64) -> f64 {
        let g = ContactGeometry::from_separation([2.0 * r - overlap, 0.0], r, r)
            .expect("overlap > 0 gives a contact");
        self.length(&g)
    }
}

/// How the compiled law obtains l_c.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ContactLength<F> {
    /// Fixed l_c, with k_r and μ_r precomputed.
    Fixed {
        /// k_r = k_n l_c².
        k_r: F,
        /// μ_r = μ l_c.
        mu_r: F,
    },
    /// l_c from the contact geometry at every evaluation.
    Rule(ContactLengthRule),
}

/// Validated rolling parameters of a law set with rolling resistance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Resolved {
    pub length: ContactLength<f64>,
    pub gamma_r: f64,
    pub displacement: RollingDisplacement,
    pub substrate: bool,
}

/// Validated rolling parameters, or `None` when there is no rolling resistance.
pub(crate) fn resolve(
    cfg: &RollingConfig,
    k_n: f64,
    mu: Option<f64>,
) -> Result<Option<Resolved>, LawError> {
    let gamma_r = match *cfg {
        RollingConfig::None => return Ok(None),
        RollingConfig::Fixed { gamma_r, .. } | RollingConfig::ContactLength { gamma_r, .. } => {
            gamma_r
        }
    };
    if !(gamma_r.is_finite() && gamma_r >= 0.0) {
        return Err(LawError::new(
            "laws.rolling.gamma_r",
            format!("must be a finite number ≥ 0, got {gamma_r}"),
        ));
    }
    let Some(mu) = mu else {
        return Err(LawError::new(
            "laws.rolling",
            "rolling resistance needs friction: μ_r = μ l_c is zero without a tangential law with μ > 0; \
             set laws.tangential to cundall_strack with mu > 0, or laws.rolling to none"
                .to_string(),
        ));
    };
    let length = match *cfg {
        RollingConfig::Fixed { l_c, .. } => {
            if !(l_c.is_finite() && l_c > 0.0 && l_c <= 1.0) {
                return Err(LawError::new(
                    "laws.rolling.l_c",
                    format!("must be in (0, 1] d, got {l_c}"),
                ));
            }
            ContactLength::Fixed {
                k_r: k_n * l_c * l_c,
                mu_r: mu * l_c,
            }
        }
        RollingConfig::ContactLength { rule, .. } => ContactLength::Rule(rule),
        RollingConfig::None => unreachable!("handled above"),
    };
    Ok(Some(Resolved {
        length,
        gamma_r,
        displacement: cfg.displacement(),
        substrate: cfg.substrate(),
    }))
}
