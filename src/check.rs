//! Value checks shared by every input section (scenarios, protocol configuration, checkpoints): each failure
//! is an [`Error::Input`] naming the field and what is allowed.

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

/// `dt` must be below the stability bound of every active mode (SPEC §4) for grains with extremes `ext`. The
/// refusal names the mode, its bound and the worst pair's ω, and suggests a dt below the bound and the laws'
/// default; `default_hint` introduces the default (a scenario says `or omit dt for the default`).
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
            "{dt} exceeds the {} stability bound {} (ω_{suffix} = {} for the worst pair); use dt < {}, \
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

/// Formats a number with 4 significant figures (rounded down).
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
}
