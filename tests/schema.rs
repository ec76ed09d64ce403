//! The JSON Schemas of the scenario kinds (docs/schema/): the shipped files are the ones the types generate
//! today, every shipped scenario validates against its kind's schema, bad files do not, and every field is
//! documented with its default or as required.

use std::path::{Path, PathBuf};

use granpile::scenario::kind::{looks, Looks};
use granpile::scenario::{schema, Kind};
use serde_json::{json, Value};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn validator(kind: Kind) -> jsonschema::Validator {
    jsonschema::validator_for(&schema::schema(kind)).expect("a valid JSON Schema")
}

fn errors(kind: Kind, instance: &Value) -> Vec<String> {
    validator(kind)
        .iter_errors(instance)
        .map(|e| format!("{}: {e}", e.instance_path()))
        .collect()
}

#[test]
fn the_shipped_schemas_are_current() {
    for kind in Kind::ALL {
        let path = root().join("docs/schema").join(schema::file_name(kind));
        let shipped =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(
            shipped == schema::text(kind),
            "{} is out of date: regenerate with `cargo run --release -- schema all --out docs/schema`",
            path.display()
        );
    }
}

/// Every `*.json` under `dir` (not recursive).
fn json_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    v.sort();
    v
}

#[test]
fn every_shipped_scenario_validates_against_its_schema() {
    let dirs = [
        ("scenarios", Kind::Run),
        ("scenarios/deposition", Kind::Deposition),
        ("scenarios/sweeps", Kind::Sweep),
    ];
    let mut seen = 0;
    for (dir, kind) in dirs {
        let files = json_files(&root().join(dir));
        assert!(!files.is_empty(), "no scenarios in {dir}");
        for path in files {
            let bytes = std::fs::read(&path).unwrap();
            assert_eq!(
                looks(&bytes),
                Some(Looks::Scenario(kind)),
                "{} is not recognised as a {}",
                path.display(),
                kind.name()
            );
            let value: Value = serde_json::from_slice(&bytes).unwrap();
            let e = errors(kind, &value);
            assert!(e.is_empty(), "{}: {e:?}", path.display());
            // A file of another kind is not valid against this one's schema.
            for other in Kind::ALL.into_iter().filter(|&k| k != kind) {
                assert!(
                    !errors(other, &value).is_empty(),
                    "{} validates as a {}",
                    path.display(),
                    other.name()
                );
            }
            seen += 1;
        }
    }
    assert!(seen >= 16, "only {seen} scenarios");
}

#[test]
fn bad_files_are_rejected_by_the_schema() {
    let run = json!({"name": "t", "duration": 1,
                     "grains": {"list": [{"x": 0, "y": 0, "d": 1}]}});
    assert!(errors(Kind::Run, &run).is_empty());
    let bad_runs = [
        json!({"name": "t", "duration": 1, "grains": {"list": [{"x": 0, "y": 0, "d": "1"}]}}),
        json!({"name": "t", "duration": 1, "grains": {"list": []}, "lenght": 3}),
        json!({"name": "t", "grains": {"list": []}}),
        json!({"name": "t", "duration": 1, "seed": -1, "grains": {"list": []}}),
        json!({"name": "t", "duration": 1, "grains": {"list": [], "random": {}}}),
        json!({"name": "t", "duration": 1, "engine": "box2d", "grains": {"list": []}}),
        json!({"name": "t", "duration": 1, "grains": {"list": []},
               "laws": {"rolling": {"model": "jiang"}}}),
        json!({"name": "t", "duration": 1, "grains": {"list": []},
               "laws": {"rolling": {"model": "fixed", "rule": "chord"}}}),
    ];
    for bad in bad_runs {
        assert!(!errors(Kind::Run, &bad).is_empty(), "accepted: {bad}");
    }
    let dep = json!({"description": "d", "deposition": {"length": 12, "checkpoint_every": 5}});
    assert!(errors(Kind::Deposition, &dep).is_empty());
    for bad in [
        json!({"deposition": {}}),
        json!({"deposition": {"length": 12, "overlap_guard": {"free": 1, "fixd": 4}}}),
        json!({"deposition": {"length": 12}, "seed": 1.5}),
    ] {
        assert!(
            !errors(Kind::Deposition, &bad).is_empty(),
            "accepted: {bad}"
        );
    }
    let sweep = json!({"models": ["contact_length"], "lengths": [12], "seeds": {"first": 1, "count": 2},
                       "widths": {"from": 1, "to": 3, "step": 1}});
    assert!(errors(Kind::Sweep, &sweep).is_empty());
    for bad in [
        json!({"models": ["rolling"], "lengths": [12], "seeds": [1], "widths": [2]}),
        json!({"models": ["none"], "lengths": [12], "seeds": {"first": 1}, "widths": [2]}),
        json!({"models": ["none"], "lengths": [12], "seeds": [1]}),
    ] {
        assert!(!errors(Kind::Sweep, &bad).is_empty(), "accepted: {bad}");
    }
}

/// Every property of every object has a description that gives its default or says it is required, except
/// the tag of a tagged enum (a constant) and the one key of an externally tagged variant (the variant's own
/// description says what it is).
#[test]
fn every_field_is_documented_with_its_default_or_as_required() {
    fn walk(node: &Value, path: &str, kind: Kind, missing: &mut Vec<String>) {
        match node {
            Value::Object(o) => {
                if let Some(Value::Object(props)) = o.get("properties") {
                    let variant = props.len() == 1 && o.contains_key("description");
                    for (name, p) in props {
                        if p.get("const").is_some() || variant {
                            continue;
                        }
                        match p.get("description").and_then(Value::as_str) {
                            None => missing.push(format!("{}: {path}.{name}: none", kind.name())),
                            Some(d) if !(d.contains("Default") || d.contains("Required")) => {
                                missing.push(format!("{}: {path}.{name}: {d}", kind.name()))
                            }
                            Some(_) => {}
                        }
                    }
                }
                for (k, v) in o {
                    walk(v, &format!("{path}/{k}"), kind, missing);
                }
            }
            Value::Array(a) => a.iter().for_each(|v| walk(v, path, kind, missing)),
            _ => {}
        }
    }
    let mut missing = Vec::new();
    for kind in Kind::ALL {
        let s = schema::schema(kind);
        assert!(
            s["description"].as_str().is_some_and(|d| !d.is_empty()),
            "{}",
            kind.name()
        );
        walk(&s, "", kind, &mut missing);
    }
    assert!(
        missing.is_empty(),
        "undocumented fields:\n{}",
        missing.join("\n")
    );
}

#[test]
fn the_overlap_guard_is_documented_where_it_is_used() {
    let s = schema::schema(Kind::Deposition);
    let guard = &s["$defs"]["OverlapGuard"];
    for field in ["free", "fixed"] {
        let d = guard["properties"][field]["description"].as_str().unwrap();
        assert!(
            d.contains("Default") && d.contains("> 0") && d.contains("min(R_i, R_j)"),
            "{d}"
        );
    }
    let d = s["$defs"]["DepositionConfig"]["properties"]["overlap_guard"]["description"]
        .as_str()
        .unwrap();
    assert!(d.contains("free 1.25, fixed 4"), "{d}");
    let d = s["$defs"]["DepositionConfig"]["properties"]["checkpoint_every"]["description"]
        .as_str()
        .unwrap();
    assert!(d.contains("--resume"), "{d}");
}

#[test]
fn granpile_schema_prints_the_shipped_schema() {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_granpile"))
        .args(["schema", "deposition"])
        .output()
        .unwrap();
    assert!(o.status.success());
    assert_eq!(
        String::from_utf8(o.stdout).unwrap(),
        schema::text(Kind::Deposition)
    );
}
