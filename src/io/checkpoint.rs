//! Checkpoints: the full state of a run, enough to continue it bit for bit as if it had never stopped.
//!
//! ## Contents
//! Grains (positions, velocities, angles, radii, masses *and* the contact forces of the last evaluation, which
//! the next step's first half kick uses), the contact records with their history, the clock (time, steps),
//! the random generator, the engine kind and precision, dt, gravity, the Verlet skin, the contact-law
//! configuration, the scenario that produced the run and the protocol's own progress (both as JSON).
//!
//! ## File format (version 1)
//! ```text
//! granpile checkpoint\n
//! format 1\n
//! payload json <N> crc32 <8 hex digits>\n
//! <N bytes of JSON>
//! ```
//! The checksum is the CRC-32 (IEEE, `crc32fast`) of the payload bytes. The payload is JSON because it is
//! self-describing and diffable; floats round-trip exactly (serde_json's shortest representation on output
//! and its `float_roundtrip` parser on input), which the bit-identical restart relies on. Files are written
//! with [`crate::io::fsio::atomic_write`]. Loading checks, in order: the magic line, the format version, the
//! payload length (truncation), the checksum (corruption), the JSON, and the values and consistency of the
//! state, dt against every stability bound included, as a scenario's are checked ([`crate::check`]); each
//! failure is an [`Error::Checkpoint`] that says which (exit code 2), naming the field.
//!
//! ## Restore
//! [`Checkpoint::restore`] builds the engine from the saved grains, laws and dt, then calls
//! `restore_grains`, `restore_contacts` and `set_clock`, so the next step starts from exactly the saved
//! forces and histories.

use std::collections::HashSet;
use std::path::Path;

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use granpile_hooks::ContactLaws;

use crate::check;
use crate::engine::{ContactRecord, Engine, EngineKind, EngineSettings, Precision};
use crate::error::{Error, Result};
use crate::io::fsio;
use crate::state::Grains;

/// First line of every checkpoint file.
pub const MAGIC: &str = "granpile checkpoint";

/// Version of the format this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// The full state of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Checkpoint {
    /// Engine, precision, dt, gravity, skin, laws.
    pub settings: EngineSettings,
    /// Simulated time.
    pub time: f64,
    /// Steps taken.
    pub steps: u64,
    /// Grain state, with the contact forces of the last evaluation.
    pub grains: Grains,
    /// Touching contacts and their history.
    pub contacts: Vec<ContactRecord>,
    /// The random generator of the protocol, if it has one.
    pub rng: Option<ChaCha8Rng>,
    /// The scenario that produced the run.
    pub scenario: serde_json::Value,
    /// The protocol's progress (phase, counters, results so far).
    pub protocol: serde_json::Value,
}

fn bad(path: &Path, message: impl Into<String>) -> Error {
    Error::Checkpoint {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

impl Checkpoint {
    /// Captures the state of `engine`, built with `settings`.
    pub fn capture(
        settings: &EngineSettings,
        engine: &dyn Engine,
        rng: Option<&ChaCha8Rng>,
        scenario: serde_json::Value,
        protocol: serde_json::Value,
    ) -> Self {
        Self {
            settings: EngineSettings {
                engine: engine.kind(),
                dt: engine.dt(),
                ..settings.clone()
            },
            time: engine.time(),
            steps: engine.steps(),
            grains: engine.grains().clone(),
            contacts: engine.contacts(),
            rng: rng.cloned(),
            scenario,
            protocol,
        }
    }

    /// Rebuilds the engine that was running, in the saved state.
    pub fn restore(&self) -> Result<Box<dyn Engine>> {
        self.restore_with(self.settings.engine, self.settings.precision)
    }

    /// Rebuilds the saved state in an engine of another kind or precision.
    pub fn restore_with(&self, kind: EngineKind, precision: Precision) -> Result<Box<dyn Engine>> {
        let settings = EngineSettings {
            engine: kind,
            precision,
            ..self.settings.clone()
        };
        let mut e = settings.build(self.grains.clone())?;
        e.restore_grains(self.grains.clone());
        e.restore_contacts(&self.contacts);
        e.set_clock(self.time, self.steps);
        Ok(e)
    }

    /// The file image: header and JSON payload.
    pub fn to_bytes(&self) -> Vec<u8> {
        let payload = serde_json::to_vec(self).expect("a checkpoint serialises to JSON");
        let crc = crc32fast::hash(&payload);
        let mut out = format!(
            "{MAGIC}\nformat {FORMAT_VERSION}\npayload json {} crc32 {crc:08x}\n",
            payload.len()
        )
        .into_bytes();
        out.extend_from_slice(&payload);
        out
    }

    /// Writes the checkpoint atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        fsio::atomic_write(path, &self.to_bytes())
    }

    /// Reads and verifies a checkpoint file.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::from_bytes(&bytes, path)
    }

    /// Parses and verifies a file image; `path` only names the file in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let mut rest = bytes;
        let mut line = |what: &str| -> Result<String> {
            let Some(end) = rest.iter().position(|&b| b == b'\n') else {
                return Err(bad(
                    path,
                    format!(
                        "truncated or not a checkpoint: the header ends before its {what} line"
                    ),
                ));
            };
            let l = String::from_utf8_lossy(&rest[..end]).into_owned();
            rest = &rest[end + 1..];
            Ok(l)
        };
        let magic = line("first")?;
        if magic != MAGIC {
            return Err(bad(
                path,
                format!(
                    "not a granpile checkpoint: the first line is {:?}, expected {MAGIC:?}",
                    truncate(&magic)
                ),
            ));
        }
        let format = line("format")?;
        let version: u32 = format
            .strip_prefix("format ")
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| {
                bad(
                    path,
                    format!(
                        "corrupted header: expected `format <version>`, found {:?}",
                        truncate(&format)
                    ),
                )
            })?;
        if version != FORMAT_VERSION {
            return Err(bad(
                path,
                format!(
                    "format version {version}; this build of granpile reads version {FORMAT_VERSION} only"
                ),
            ));
        }
        let payload_line = line("payload")?;
        let fields: Vec<&str> = payload_line.split(' ').collect();
        let (len, crc) = match fields.as_slice() {
            ["payload", "json", n, "crc32", c] => {
                match (n.parse::<usize>(), u32::from_str_radix(c, 16)) {
                    (Ok(n), Ok(crc)) if c.len() == 8 => (n, crc),
                    _ => (usize::MAX, 0),
                }
            }
            _ => (usize::MAX, 0),
        };
        if len == usize::MAX {
            return Err(bad(
                path,
                format!(
                    "corrupted header: expected `payload json <bytes> crc32 <hex>`, found {:?}",
                    truncate(&payload_line)
                ),
            ));
        }
        if rest.len() < len {
            return Err(bad(
                path,
                format!(
                    "truncated: the header announces {len} payload bytes, the file has {}",
                    rest.len()
                ),
            ));
        }
        if rest.len() > len {
            return Err(bad(
                path,
                format!(
                    "corrupted: {} bytes after the {len}-byte payload the header announces",
                    rest.len() - len
                ),
            ));
        }
        let actual = crc32fast::hash(rest);
        if actual != crc {
            return Err(bad(
                path,
                format!(
                    "checksum mismatch (header {crc:08x}, payload {actual:08x}): the file is corrupted"
                ),
            ));
        }
        let mut cp: Checkpoint = serde_json::from_slice(rest)
            .map_err(|e| bad(path, format!("the payload does not decode: {e}")))?;
        cp.validate().map_err(|e| match e {
            Error::Input { .. } => bad(path, e.to_string()),
            other => other,
        })?;
        Ok(cp)
    }

    /// Consistency of a decoded state (a file written by another tool or edited by hand, or an old one): the
    /// value checks and the stability check of a scenario ([`crate::check`], with their wording, fields named
    /// by their path in the payload), then the grains and the contacts. Rebuilds the id → slot map.
    fn validate(&mut self) -> Result<()> {
        let s = &self.settings;
        check::positive("settings.dt", s.dt)?;
        check::non_negative("settings.skin", s.skin)?;
        for (k, &g) in s.gravity.iter().enumerate() {
            check::finite(&format!("settings.gravity[{k}]"), g)?;
        }
        check::finite("time", self.time)?;
        let laws = ContactLaws::compile(&s.laws)
            .map_err(|e| Error::input(format!("settings.{}", e.field), e.message))?;
        let g = &mut self.grains;
        let n = g.id.len();
        for (name, column) in g.columns() {
            if column.len() != n {
                return Err(Error::input(
                    format!("grains.{name}"),
                    format!("has {} entries, grains.id has {n}", column.len()),
                ));
            }
        }
        if g.n_free > n {
            return Err(Error::input(
                "grains.n_free",
                format!("is {} but there are {n} grains", g.n_free),
            ));
        }
        let mut seen = HashSet::with_capacity(n);
        if let Some(id) = g.id.iter().find(|&&id| !seen.insert(id)) {
            return Err(Error::input(
                "grains.id",
                format!("grain id {id} appears twice"),
            ));
        }
        for (name, column) in g.columns() {
            for (s, &v) in column.iter().enumerate() {
                check::finite(&format!("grains.{name}[{s}] (grain id {})", g.id[s]), v)?;
            }
        }
        for s in 0..n {
            let free = s < g.n_free;
            let ok = g.radius[s] > 0.0
                && if free {
                    g.inv_mass[s] > 0.0 && g.inv_inertia[s] > 0.0
                } else {
                    g.inv_mass[s] == 0.0 && g.inv_inertia[s] == 0.0
                };
            if !ok {
                return Err(Error::input(
                    format!("grains[{s}]"),
                    format!(
                        "grain {} has radius {}, 1/m {} and 1/I {}: not a valid {} grain",
                        g.id[s],
                        g.radius[s],
                        g.inv_mass[s],
                        g.inv_inertia[s],
                        if free { "free" } else { "fixed" }
                    ),
                ));
            }
        }
        // The bound of the grains the file holds, as a scenario's is of the grains it builds.
        let (field, overlap) = stability_overlap(&self.scenario);
        check::positive(field, overlap)?;
        check::stable_dt(
            "settings.dt",
            s.dt,
            &laws,
            &g.stability_extremes(overlap),
            "such as the default",
        )?;
        let issued = g.ids_issued();
        g.reindex(issued);
        for c in &self.contacts {
            let (Some(a), Some(b)) = (g.slot(c.i), g.slot(c.j)) else {
                return Err(Error::input(
                    "contacts",
                    format!(
                        "contact ({}, {}) refers to a grain that is not in the state",
                        c.i, c.j
                    ),
                ));
            };
            if c.i >= c.j || (!g.is_free(a) && !g.is_free(b)) {
                return Err(Error::input(
                    "contacts",
                    format!(
                        "contact ({}, {}) is not an ordered pair with a free grain",
                        c.i, c.j
                    ),
                ));
            }
            if c.history.len() != laws.history_len() {
                return Err(Error::input(
                    "contacts",
                    format!(
                        "contact ({}, {}) has {} history values, the laws keep {}",
                        c.i,
                        c.j,
                        c.history.len(),
                        laws.history_len()
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Default overlap (in d) at which a contact-length rolling stiffness is bounded: that of scenarios and
/// depositions.
const DEFAULT_STABILITY_OVERLAP: f64 = 0.05;

/// The `stability_overlap` of the scenario that produced the run (a deposition's or a run's) and the field it
/// came from; the default when the scenario has none (settings do not record it).
fn stability_overlap(scenario: &serde_json::Value) -> (&'static str, f64) {
    [
        (
            "scenario.deposition.stability_overlap",
            "/deposition/stability_overlap",
        ),
        ("scenario.stability_overlap", "/stability_overlap"),
    ]
    .into_iter()
    .find_map(|(field, pointer)| Some((field, scenario.pointer(pointer)?.as_f64()?)))
    .unwrap_or(("stability_overlap", DEFAULT_STABILITY_OVERLAP))
}

fn truncate(s: &str) -> String {
    s.chars().take(60).collect()
}
