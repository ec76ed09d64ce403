//! JSON Schemas of the scenario kinds ([`Kind`]), generated from the Rust types with `schemars`: every field's
//! doc comment (meaning, unit, default, range) is its `description`, serde's defaults its `default`, and
//! `deny_unknown_fields` becomes `additionalProperties: false`. `granpile schema KIND` prints one; the shipped
//! copies are `docs/schema/{scenario,deposition,sweep}.schema.json`, kept current by a test
//! (`tests/schema.rs`), which also validates every file in `scenarios/` against its schema.
//!
//! The schema states the types, names and defaults; the ranges are in the descriptions and checked by the
//! loaders (`granpile` names the field at fault), not by the schema.

use std::borrow::Cow;

use schemars::{json_schema, JsonSchema, Schema, SchemaGenerator};

use super::{Kind, ScenarioSpec};
use crate::engine::{EngineKind, OverlapGuard, Precision};
use crate::protocol::DepositionSpec;
use crate::study::sweep::SweepConfig;

/// The JSON Schema (draft 2020-12) of a scenario kind.
pub fn schema(kind: Kind) -> serde_json::Value {
    let mut s = match kind {
        Kind::Run => schemars::schema_for!(ScenarioSpec),
        Kind::Deposition => schemars::schema_for!(DepositionSpec),
        Kind::Sweep => schemars::schema_for!(SweepConfig),
    };
    s.insert("title".into(), format!("granpile {}", kind.name()).into());
    let mut v = s.to_value();
    unwrap_lines(&mut v);
    v
}

/// Joins the lines of every description (doc comments wrap at 110 columns; a schema viewer wraps itself),
/// keeping paragraph breaks.
fn unwrap_lines(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(o) => {
            for (k, x) in o.iter_mut() {
                match x {
                    serde_json::Value::String(text) if k == "description" => {
                        *text = text
                            .split("\n\n")
                            .map(|p| p.split('\n').map(str::trim).collect::<Vec<_>>().join(" "))
                            .collect::<Vec<_>>()
                            .join("\n\n");
                    }
                    _ => unwrap_lines(x),
                }
            }
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(unwrap_lines),
        _ => {}
    }
}

/// The schema's file name, `<stem>.schema.json`.
pub fn file_name(kind: Kind) -> String {
    format!("{}.schema.json", kind.stem())
}

/// The schema as shipped: pretty JSON and a final newline.
pub fn text(kind: Kind) -> String {
    let mut t = serde_json::to_string_pretty(&schema(kind)).expect("a schema serialises");
    t.push('\n');
    t
}

// The engine's types are described here (the engine's module stays free of schema code); the tests check
// that these descriptions list what the types accept.

impl JsonSchema for EngineKind {
    fn schema_name() -> Cow<'static, str> {
        "EngineKind".into()
    }
    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        json_schema!({
            "description": "Engine: `native` (hand-rolled cell and Verlet lists, the faster) or `rapier` \
                (rapier2d detection and bookkeeping); both step the same contact laws and give the same pile.",
            "type": "string",
            "enum": ["native", "rapier"]
        })
    }
}

impl JsonSchema for Precision {
    fn schema_name() -> Cow<'static, str> {
        "Precision".into()
    }
    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        json_schema!({
            "description": "Float type of the contact kernel and history: `f64`, the only one (`f32` was \
                removed: slower than f64, and its force noise kept piles from reaching the equilibrium \
                thresholds; docs/SPEED.md, \"f32: removed\").",
            "type": "string",
            "enum": ["f64"]
        })
    }
}

impl JsonSchema for OverlapGuard {
    fn schema_name() -> Cow<'static, str> {
        "OverlapGuard".into()
    }
    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        let d = OverlapGuard::default();
        json_schema!({
            "description": "The overlap guard (MODEL §3.1, §5.1): a contact still closing deeper than these \
                fractions of its smaller radius stops the run with an error naming the grains, the depth and \
                this field. Applied after every step; the deepest contacts of a run are reported as \
                `max_overlap`.",
            "type": "object",
            "properties": {
                "free": {
                    "description": "Largest overlap δ / min(R_i, R_j) between two free grains, dimensionless; \
                        finite, > 0. Default 1.25: above the rain's deepest at L = 200 (0.91), below the 1.58 \
                        of two grains meeting at 50 sqrt(g d).",
                    "type": "number",
                    "default": d.free
                },
                "fixed": {
                    "description": "Largest overlap δ / min(R_i, R_j) between a free grain and a fixed one, \
                        i.e. in substrate-disk radii d_s/2 on the substrate, dimensionless; finite, > 0. \
                        Default 4: the grain's rim two substrate diameters deep (the rain reaches 3 at \
                        L = 200, a landing at 50 sqrt(g d) 6.4).",
                    "type": "number",
                    "default": d.fixed
                }
            },
            "additionalProperties": false
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hand-written schemas of the engine's types accept exactly what serde does.
    #[test]
    fn engine_type_schemas_match_their_serde_forms() {
        let names = |v: serde_json::Value| -> Vec<String> {
            v["enum"]
                .as_array()
                .unwrap()
                .iter()
                .map(|s| s.as_str().unwrap().to_string())
                .collect()
        };
        let mut g = SchemaGenerator::default();
        let engines = names(EngineKind::json_schema(&mut g).to_value());
        for e in [EngineKind::Native, EngineKind::Rapier] {
            let s = serde_json::to_value(e).unwrap();
            assert!(engines.contains(&s.as_str().unwrap().to_string()));
        }
        let precisions = names(Precision::json_schema(&mut g).to_value());
        let s = serde_json::to_value(Precision::F64).unwrap();
        assert_eq!(precisions, vec![s.as_str().unwrap().to_string()]);
        let guard = OverlapGuard::json_schema(&mut g).to_value();
        let fields = serde_json::to_value(OverlapGuard::default()).unwrap();
        let fields = fields.as_object().unwrap();
        let props = guard["properties"].as_object().unwrap();
        assert_eq!(
            fields.keys().collect::<Vec<_>>(),
            props.keys().collect::<Vec<_>>()
        );
        for (k, v) in fields {
            assert_eq!(&props[k]["default"], v, "{k}");
        }
    }
}
