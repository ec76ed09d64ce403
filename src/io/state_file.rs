//! Reading a grain state for pictures and exports: a checkpoint (`granpile deposit`, `discharge --keep`) or a
//! `final_state.json` (`granpile run`).
//!
//! The kind is told by the content, not the name: a file whose first line is the checkpoint magic
//! ([`crate::io::checkpoint::MAGIC`]), or any file named `*.ckpt`, is read as a checkpoint, with every check of
//! [`Checkpoint::from_bytes`] (a damaged one is an [`Error::Checkpoint`]); anything else must parse as a
//! [`FinalState`]. A file that is neither is an [`Error::Input`] naming `STATE`.
//!
//! `final_state.json` records neither masses nor orientations: masses are rebuilt from the diameters by
//! MODEL §2 (m = (d/d_max)², d_max the largest free diameter; I = m d²/8) and every angle is 0, so orientation
//! ticks drawn from such a state all point along +x.

use std::path::Path;

use crate::app::run::FinalState;
use crate::error::{Error, Result};
use crate::io::checkpoint::{Checkpoint, MAGIC};
use crate::io::export::validate;
use crate::state::{mass_for_diameter, GrainSpec, Grains};

/// A state read from a file.
#[derive(Clone, Debug)]
pub struct LoadedState {
    /// The grains.
    pub grains: Grains,
    /// Normal stiffness k_n of the laws that produced the state, when the file records them (checkpoints).
    pub k_n: Option<f64>,
    /// Simulated time of the state.
    pub time: f64,
    /// A checkpoint's scenario (the deposition scenario of a pile), as stored; `Null` for a final state.
    pub scenario: serde_json::Value,
    /// A checkpoint's protocol progress (a deposition's progress and report, or `{"discharge": result}`),
    /// as stored; `Null` for a final state.
    pub protocol: serde_json::Value,
}

/// Reads a checkpoint or a `final_state.json` (module docs): the grains, the time and, for a checkpoint, its
/// k_n, scenario and protocol progress.
pub fn load(path: &Path) -> Result<LoadedState> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let magic =
        bytes.starts_with(MAGIC.as_bytes()) && bytes.get(MAGIC.len()).is_none_or(|&b| b == b'\n');
    let ckpt_name = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("ckpt"));
    if magic || ckpt_name {
        let cp = Checkpoint::from_bytes(&bytes, path)?;
        return Ok(LoadedState {
            grains: cp.grains,
            k_n: Some(cp.settings.laws.normal.k_n),
            time: cp.time,
            scenario: cp.scenario,
            protocol: cp.protocol,
        });
    }
    let text = std::str::from_utf8(&bytes).map_err(|_| unrecognised(path, "it is binary"))?;
    let fin: FinalState = serde_json::from_str(text).map_err(|e| {
        unrecognised(
            path,
            &format!("it does not parse as a final_state.json ({e})"),
        )
    })?;
    let grains = grains_from_final_state(&fin)?;
    Ok(LoadedState {
        grains,
        k_n: None,
        time: fin.time,
        scenario: serde_json::Value::Null,
        protocol: serde_json::Value::Null,
    })
}

fn unrecognised(path: &Path, why: &str) -> Error {
    Error::input(
        "STATE",
        format!(
            "{} is neither a granpile checkpoint nor a final_state.json: {why}; give a .ckpt written by \
             `granpile deposit` / `discharge --keep` or the final_state.json of `granpile run`",
            path.display()
        ),
    )
}

/// The grains of a `final_state.json`: free grains first (ascending id), then fixed ones; ids kept; masses
/// from the diameters (MODEL §2), angles 0 (module docs).
fn grains_from_final_state(fin: &FinalState) -> Result<Grains> {
    let mut records: Vec<_> = fin.grains.iter().collect();
    // Stable sort: free grains first, each kind in file order (sorted by id as written).
    records.sort_by_key(|r| r.fixed);
    let mut seen = std::collections::HashSet::with_capacity(records.len());
    if let Some(r) = records.iter().find(|r| !seen.insert(r.id)) {
        return Err(Error::input(
            "STATE",
            format!(
                "grain id {} appears twice in the final state; the file is damaged",
                r.id
            ),
        ));
    }
    let d_max = records
        .iter()
        .filter(|r| !r.fixed)
        .map(|r| 2.0 * r.radius)
        .fold(0.0, f64::max);
    let mut g = Grains::new();
    for r in &records {
        let d = 2.0 * r.radius;
        let spec = GrainSpec {
            position: [r.x, r.y],
            velocity: [r.vx, r.vy],
            omega: r.omega,
            radius: r.radius,
            mass: mass_for_diameter(d, d_max),
            fixed: r.fixed || d_max <= 0.0,
        };
        g.push_with_id(r.id, &spec);
    }
    validate(&g)?;
    Ok(g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::run::GrainRecord;

    fn rec(id: u32, x: f64, radius: f64, fixed: bool) -> GrainRecord {
        GrainRecord {
            id,
            x,
            y: 1.0,
            vx: 0.5,
            vy: 0.0,
            omega: 0.0,
            radius,
            fixed,
        }
    }

    #[test]
    fn a_final_state_becomes_grains_with_free_ones_first() {
        let fin = FinalState {
            time: 1.0,
            steps: 10,
            grains: vec![
                rec(0, 0.0, 0.05, true),
                rec(1, 1.0, 0.525, false),
                rec(3, 2.0, 0.475, false),
            ],
            contacts: vec![],
        };
        let g = grains_from_final_state(&fin).unwrap();
        assert_eq!(g.n_free, 2);
        assert_eq!(g.id, vec![1, 3, 0]);
        assert_eq!(g.slot(3), Some(1));
        assert_eq!(g.slot(2), None);
        assert_eq!(g.mass(0), 1.0);
        assert_eq!(g.mass(1), (0.95f64 / 1.05).powi(2));
        assert_eq!(g.inv_mass[2], 0.0);
        assert_eq!(g.vx[2], 0.0);
    }

    #[test]
    fn a_duplicate_id_is_refused() {
        let fin = FinalState {
            time: 0.0,
            steps: 0,
            grains: vec![rec(1, 0.0, 0.5, false), rec(1, 2.0, 0.5, false)],
            contacts: vec![],
        };
        let e = grains_from_final_state(&fin).unwrap_err().to_string();
        assert!(e.starts_with("STATE: grain id 1"), "{e}");
    }
}
