//! JSON parsing that names the field at fault.
//!
//! `serde_path_to_error` tracks where the deserializer was when it failed, so a type error reads
//! `grains.list[3].d: invalid type: string "a", expected f64`. Two serde messages name a field the path does
//! not yet contain (`missing field`, `unknown field`); that field is appended so the path points at it.

use std::path::Path;

use serde::de::DeserializeOwned;

use crate::error::{Error, Result};

/// Field name used when an error has no better path (a syntax error before the first field, an empty file).
pub const ROOT_FIELD: &str = "scenario";

/// Reads an input file as text; failing that, an I/O error naming the file.
pub fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path, e))
}

/// Deserialises `text` as JSON into `T`, mapping every failure to [`Error::Input`] with the field path.
pub fn from_json<T: DeserializeOwned>(text: &str) -> Result<T> {
    let mut de = serde_json::Deserializer::from_str(text);
    let value: T = serde_path_to_error::deserialize(&mut de).map_err(path_error)?;
    // Trailing characters after the top-level object are a syntax error too.
    de.end()
        .map_err(|e| json_error(ROOT_FIELD.to_string(), &e))?;
    Ok(value)
}

fn path_error(e: serde_path_to_error::Error<serde_json::Error>) -> Error {
    // "." is the root; "?" marks a segment the deserializer had not named yet (a syntax error after a
    // field): keep only the named part.
    let path = e.path().to_string();
    let mut path = if path == "." { String::new() } else { path };
    while path == "?" || path.ends_with(".?") {
        path.truncate(path.len().saturating_sub(2));
    }
    json_error(path, e.inner())
}

/// Builds the input error from a path and a serde_json error: the message loses serde_json's
/// " at line L column C" suffix, which comes back as "(line L, column C)" after it.
fn json_error(path: String, e: &serde_json::Error) -> Error {
    let full = e.to_string();
    let suffix = format!(" at line {} column {}", e.line(), e.column());
    let message = full.strip_suffix(&suffix).unwrap_or(&full).to_string();
    let field = match named_field(&message) {
        Some(name) if path.is_empty() => name.to_string(),
        // serde_path_to_error already ends the path with an unknown field, never with a missing one.
        Some(name) if path == name || path.ends_with(&format!(".{name}")) => path,
        Some(name) => format!("{path}.{name}"),
        None if path.is_empty() => ROOT_FIELD.to_string(),
        None => path,
    };
    let message = if e.line() > 0 {
        format!("{message} (line {}, column {})", e.line(), e.column())
    } else {
        message
    };
    Error::input(field, message)
}

/// The field named by "missing field `x`" or "unknown field `x`, expected …".
fn named_field(message: &str) -> Option<&str> {
    let rest = message
        .strip_prefix("missing field `")
        .or_else(|| message.strip_prefix("unknown field `"))?;
    rest.split('`').next()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        d: f64,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Outer {
        list: Vec<Inner>,
    }

    fn field(text: &str) -> (String, String) {
        match from_json::<Outer>(text).unwrap_err() {
            Error::Input { field, message } => (field, message),
            e => panic!("unexpected {e:?}"),
        }
    }

    #[test]
    fn type_errors_name_the_element() {
        let (f, m) = field(r#"{"list": [{"d": 1}, {"d": "a"}]}"#);
        assert_eq!(f, "list[1].d");
        assert!(
            m.starts_with(r#"invalid type: string "a", expected f64"#),
            "{m}"
        );
        assert!(m.contains("line 1"), "{m}");
    }

    #[test]
    fn missing_and_unknown_fields_are_appended() {
        assert_eq!(field(r#"{"list": [{}]}"#).0, "list[0].d");
        assert_eq!(field(r#"{"list": [{"d": 1, "e": 2}]}"#).0, "list[0].e");
        assert_eq!(field(r#"{}"#).0, "list");
    }

    #[test]
    fn syntax_errors_and_trailing_text() {
        assert_eq!(field("").0, ROOT_FIELD);
        assert_eq!(field(r#"{"list": []} x"#).0, ROOT_FIELD);
        assert_eq!(field(r#"{"list" []}"#).0, ROOT_FIELD);
        assert_eq!(field(r#"{"list": [{"d": 1} {"d": 2}]}"#).0, "list");
    }
}
