//! The kinds of JSON input granpile reads, told apart by their top-level fields, so that a file given to the
//! wrong command is named for what it is (`this is a deposition scenario, not a run scenario; use
//! `granpile deposit --scenario FILE``) instead of refused field by field.

use std::path::Path;

use crate::error::{Error, Result};
use crate::io::checkpoint::MAGIC;

/// A scenario kind: what a command reads, and what its JSON Schema describes (docs/schema/).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Kind {
    /// A run scenario (`granpile run FILE`; [`crate::scenario::ScenarioSpec`]).
    #[value(name = "scenario")]
    Run,
    /// A deposition scenario (`granpile deposit --scenario FILE`; [`crate::protocol::DepositionSpec`]).
    Deposition,
    /// A sweep file (`granpile sweep FILE`; [`crate::study::sweep::SweepConfig`]).
    Sweep,
}

/// What a file looks like, from its first bytes and top-level fields.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Looks {
    /// A scenario of this kind.
    Scenario(Kind),
    /// A checkpoint (`granpile deposit` or `discharge --keep`).
    Checkpoint,
    /// The `final_state.json` of a run.
    FinalState,
}

impl Kind {
    /// All kinds, in the order of the schema files.
    pub const ALL: [Kind; 3] = [Kind::Run, Kind::Deposition, Kind::Sweep];

    /// The word for it in messages.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Run => "run scenario",
            Kind::Deposition => "deposition scenario",
            Kind::Sweep => "sweep file",
        }
    }

    /// The stem of its schema file, `docs/schema/<stem>.schema.json`.
    pub fn stem(self) -> &'static str {
        match self {
            Kind::Run => "scenario",
            Kind::Deposition => "deposition",
            Kind::Sweep => "sweep",
        }
    }

    /// The command that reads a file of this kind.
    pub fn command(self, file: &Path) -> String {
        let f = file.display();
        match self {
            Kind::Run => format!("granpile run {f}"),
            Kind::Deposition => format!("granpile deposit --scenario {f}"),
            Kind::Sweep => format!("granpile sweep {f}"),
        }
    }

    /// `e`, the error of reading `path` as this kind, or, when the file is of another kind, an error that says
    /// so and names the command that reads it (field: the path).
    pub fn of_file(self, path: &Path, e: Error) -> Error {
        let Ok(bytes) = std::fs::read(path) else {
            return e;
        };
        let said = match looks(&bytes) {
            Some(Looks::Scenario(k)) if k != self => format!(
                "this is a {}, not a {}; use `{}`",
                k.name(),
                self.name(),
                k.command(path)
            ),
            Some(Looks::Checkpoint) => format!(
                "this is a checkpoint, not a {}; discharge it (`granpile discharge {f} --width W`), draw it \
                 (`granpile render {f} --out pile.png`) or finish its deposition (`granpile deposit --resume {f}`)",
                self.name(),
                f = path.display()
            ),
            Some(Looks::FinalState) => format!(
                "this is the final_state.json of a run, not a {}; draw it (`granpile render {f} --out \
                 pile.png`) or export it (`granpile export {f} --format vtk --out pile.vtk`)",
                self.name(),
                f = path.display()
            ),
            _ => return e,
        };
        Error::input(path.display().to_string(), said)
    }

    /// Reads `path` as this kind with `load`; a file of another kind is named as such ([`Kind::of_file`]).
    pub fn load<T>(self, path: &Path, load: impl FnOnce(&Path) -> Result<T>) -> Result<T> {
        load(path).map_err(|e| self.of_file(path, e))
    }
}

/// What `bytes` look like: a checkpoint by its magic line; a JSON object by its fields (`deposition`: a
/// deposition scenario; `models`, or `lengths` with `widths`: a sweep; `grains` as an object or `duration`: a
/// run scenario; `grains` as a list with `contacts`: a run's final state).
pub fn looks(bytes: &[u8]) -> Option<Looks> {
    if bytes.starts_with(MAGIC.as_bytes()) {
        return Some(Looks::Checkpoint);
    }
    let value: serde_json::Value = serde_json::from_slice(bytes).ok()?;
    let o = value.as_object()?;
    let has = |k: &str| o.contains_key(k);
    Some(if has("deposition") {
        Looks::Scenario(Kind::Deposition)
    } else if has("models") || (has("lengths") && has("widths")) {
        Looks::Scenario(Kind::Sweep)
    } else if o.get("grains").is_some_and(|g| g.is_array()) && has("contacts") {
        Looks::FinalState
    } else if o.get("grains").is_some_and(|g| g.is_object()) || has("duration") {
        Looks::Scenario(Kind::Run)
    } else {
        return None;
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_are_told_apart_by_their_fields() {
        let k = |t: &str| looks(t.as_bytes());
        assert_eq!(
            k(r#"{"deposition": {"length": 12}}"#),
            Some(Looks::Scenario(Kind::Deposition))
        );
        assert_eq!(
            k(r#"{"models": ["none"], "lengths": [12], "seeds": [1], "widths": [2]}"#),
            Some(Looks::Scenario(Kind::Sweep))
        );
        assert_eq!(
            k(r#"{"name": "a", "grains": {"list": []}, "duration": 1}"#),
            Some(Looks::Scenario(Kind::Run))
        );
        assert_eq!(
            k(r#"{"time": 1, "grains": [], "contacts": []}"#),
            Some(Looks::FinalState)
        );
        assert_eq!(
            k("granpile checkpoint\nformat 1\n"),
            Some(Looks::Checkpoint)
        );
        assert_eq!(k(r#"{"lenght": 3}"#), None);
        assert_eq!(k("not json"), None);
    }
}
