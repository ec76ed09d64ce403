//! Errors of law composition: each names the scenario field at fault and what is allowed.

use std::fmt;

/// A law set could not be composed from its configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct LawError {
    /// Dotted path of the offending scenario field, e.g. `laws.tangential.mu`.
    pub field: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl LawError {
    /// An error about `field`.
    pub fn new(field: &str, message: String) -> Self {
        Self {
            field: field.to_string(),
            message,
        }
    }
}

impl fmt::Display for LawError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

impl std::error::Error for LawError {}
