//! Value checks shared by every input (scenarios, protocol configuration, checkpoints, command-line flags):
//! each failure is an [`Error::Input`] naming the field and what is allowed.

use granpile_hooks::{ContactLaws, GrainExtremes};

use crate::error::{Error, Result};

/// `v` must be finite.
pub fn finite(field: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Error::input(
            field,
            format!("must be a finite number, got {v}"),
        ))
    }
}

/// `v` must be finite and > 0.
pub fn positive(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::input(
            field,
            format!("must be a finite number > 0, got {v}"),
        ))
    }
}

/// `v` must be finite and ≥ 0.
pub fn non_negative(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Error::input(
            field,
            format!("must be a finite number ≥ 0, got {v}"),
        ))
    }
}

/// The time step of a scene: `dt` if it is > 0 and below every stability bound of `laws` for grains like
/// `ext` (MODEL §4), else the refusal names the binding mode and a dt that passes; `None` gives the laws'
/// default. `field` is where the dt was given (`dt`, `deposition.dt`).
pub fn time_step(
    field: &str,
    dt: Option<f64>,
    laws: &ContactLaws<f64>,
    ext: &GrainExtremes,
) -> Result<f64> {
    let Some(dt) = dt else {
        return Ok(laws.default_dt(ext));
    };
    positive(field, dt)?;
    stable_dt(
        field,
        dt,
        laws,
        ext,
        &format!("or omit {field} for the default"),
    )?;
    Ok(dt)
}

/// `dt` must be below the stability bound of every active mode (MODEL §4.6) for grains with extremes `ext`.
/// The refusal names the mode, its bound and the worst pair's ω, and suggests a dt below the bound and the
/// laws' default, introduced by `default_hint` (a scenario says `or omit dt for the default`, a checkpoint
/// `such as the default`). The one wording of every dt refusal.
pub fn stable_dt(
    field: &str,
    dt: f64,
    laws: &ContactLaws<f64>,
    ext: &GrainExtremes,
    default_hint: &str,
) -> Result<()> {
    let Err(b) = laws.check_dt(dt, ext) else {
        return Ok(());
    };
    let suffix = match b.mode {
        "normal" => "0",
        "tangential" => "t",
        _ => "r",
    };
    Err(Error::input(
        field,
        format!(
            "{dt} exceeds the {} stability bound {} (ω_{suffix} = {} for the worst pair); use {field} < {}, \
             {default_hint} {}",
            b.mode,
            sig(b.dt_max),
            sig(b.omega),
            sig(round_down(b.dt_max, 2)),
            sig(laws.default_dt(ext)),
        ),
    ))
}

/// Significant-figure rounding *down*, so that a suggested "use dt < X" is itself below the bound.
pub(crate) fn round_down(x: f64, digits: i32) -> f64 {
    if x <= 0.0 || !x.is_finite() {
        return x;
    }
    let scale = 10f64.powi(digits - 1 - x.log10().floor() as i32);
    (x * scale).floor() / scale
}

/// A number with 4 significant figures, rounded down.
pub(crate) fn sig(x: f64) -> String {
    format!("{}", round_down(x, 4))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_down_stays_below() {
        for x in [0.0063254, 1.99999, 123.456, 7e-5] {
            let r = round_down(x, 2);
            assert!(r <= x && r > 0.85 * x, "{x} {r}");
        }
    }

    #[test]
    fn a_dt_beyond_a_bound_names_the_field_the_mode_and_a_dt_that_passes() {
        let laws = ContactLaws::compile(&granpile_hooks::LawConfig::default()).unwrap();
        let ext = GrainExtremes {
            m_min: 1.0,
            i_min: 0.125,
            r_max: 0.5,
            free_pairs: true,
            r_fixed_max: 0.05,
            overlap_for_bound: 0.05,
        };
        let default = time_step("dt", None, &laws, &ext).unwrap();
        assert_eq!(default, laws.default_dt(&ext));
        assert_eq!(
            time_step("dt", Some(default), &laws, &ext).unwrap(),
            default
        );
        let e = time_step("deposition.dt", Some(1.0), &laws, &ext)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("deposition.dt: 1 exceeds the tangential stability bound"),
            "{e}"
        );
        assert!(e.contains("use deposition.dt <"), "{e}");
        let b = laws.check_dt(1.0, &ext).unwrap_err();
        let suggested: f64 = e
            .split("use deposition.dt < ")
            .nth(1)
            .and_then(|r| r.split(',').next())
            .unwrap()
            .parse()
            .unwrap();
        assert!(suggested < b.dt_max, "{e}");
        assert!(laws.check_dt(suggested, &ext).is_ok(), "{e}");
        for bad in [0.0, -1.0, f64::NAN] {
            let e = time_step("dt", Some(bad), &laws, &ext)
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("dt: must be a finite number > 0"), "{e}");
        }
    }
}
