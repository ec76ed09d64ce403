//! Value checks shared by every input section (scenarios, protocol configuration): each failure is an
//! [`Error::Input`] naming the field and what is allowed.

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
