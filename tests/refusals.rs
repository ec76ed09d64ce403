//! Bad inputs are refused by the real binary: exit code 2, `error: <field path>: …` on stderr, one line, no
//! panic, no output written. Each case is one bad input against its expected error: scenarios for `run`,
//! deposition scenarios for `deposit --scenario` (whose errors start with the file's path), and command-line
//! values.
//!
//! Every case is refused before an engine is built, so these tests need no engine.

use std::path::Path;
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_granpile");

/// A valid two-grain scene; each case edits one part of it.
const BASE: &str = r#"{
  "name": "base",
  "engine": "native",
  "gravity": [0, 0],
  "duration": 0.5,
  "grains": { "list": [ { "x": -0.6, "y": 0, "d": 1, "vx": 0.5 }, { "x": 0.6, "y": 0, "d": 1, "vx": -0.5 } ] }
}"#;

fn run_scenario(text: &str, extra: &[&str]) -> Output {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scenario.json");
    std::fs::write(&path, text).unwrap();
    let out = dir.path().join("out");
    let mut cmd = Command::new(BIN);
    cmd.arg("run")
        .arg(&path)
        .arg("--quiet")
        .arg("--out")
        .arg(&out)
        .args(extra);
    let output = cmd.output().unwrap();
    assert!(
        !Path::new(&out).join("summary.json").exists(),
        "a refused scenario wrote outputs"
    );
    output
}

/// Runs `text` and checks the refusal: exit code 2, stderr `error: <field>: …` with `needles`, no panic.
fn refuse(text: &str, extra: &[&str], field: &str, needles: &[&str]) {
    let out = run_scenario(text, extra);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(
        stderr.starts_with(&format!("error: {field}: ")),
        "expected field {field:?}, got: {stderr}"
    );
    for n in needles {
        assert!(stderr.contains(n), "expected {n:?} in: {stderr}");
    }
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!stderr.contains("RUST_BACKTRACE"), "{stderr}");
    assert_eq!(
        stderr.trim_end().lines().count(),
        1,
        "one line of error: {stderr}"
    );
}

/// BASE with `from` replaced by `to` (which must occur).
fn edit(from: &str, to: &str) -> String {
    assert!(BASE.contains(from), "{from}");
    BASE.replacen(from, to, 1)
}

/// BASE with extra top-level fields.
fn with(fields: &str) -> String {
    edit(
        r#""duration": 0.5,"#,
        &format!(r#""duration": 0.5, {fields},"#),
    )
}

#[test]
fn the_base_scenario_is_valid() {
    // Guard: every refusal below comes from its one edit, not from the base. Parse and set up in-process
    // (running it needs an engine).
    let s = granpile::scenario::Scenario::from_json_str(BASE).unwrap();
    s.setup().unwrap();
}

#[test]
fn type_error_names_the_element() {
    let text = edit(
        r#"{ "x": 0.6, "y": 0, "d": 1, "vx": -0.5 }"#,
        r#"{ "x": 0.6, "y": 0, "d": 1, "vx": -0.5 }, { "x": 3, "y": 0, "d": 1 }, { "x": 5, "y": 0, "d": "a" }"#,
    );
    refuse(
        &text,
        &[],
        "grains.list[3].d",
        &[r#"invalid type: string "a", expected f64"#],
    );
}

#[test]
fn negative_diameter() {
    refuse(
        &edit(r#""d": 1, "vx": -0.5"#, r#""d": -1, "vx": -0.5"#),
        &[],
        "grains.list[1].d",
        &["> 0", "-1"],
    );
}

#[test]
fn zero_diameter() {
    refuse(
        &edit(r#""d": 1, "vx": 0.5"#, r#""d": 0, "vx": 0.5"#),
        &[],
        "grains.list[0].d",
        &["> 0"],
    );
}

#[test]
fn negative_friction() {
    refuse(
        &with(r#""laws": {"tangential": {"model": "cundall_strack", "mu": -0.1}}"#),
        &[],
        "laws.tangential.mu",
        &["≥ 0"],
    );
}

#[test]
fn empty_grain_list() {
    let text = edit(
        r#"[ { "x": -0.6, "y": 0, "d": 1, "vx": 0.5 }, { "x": 0.6, "y": 0, "d": 1, "vx": -0.5 } ]"#,
        "[]",
    );
    refuse(&text, &[], "grains.list", &["no free grain"]);
}

#[test]
fn only_fixed_grains() {
    let text = edit(
        r#"[ { "x": -0.6, "y": 0, "d": 1, "vx": 0.5 }, { "x": 0.6, "y": 0, "d": 1, "vx": -0.5 } ]"#,
        r#"[ { "x": 0, "y": 0, "d": 1, "fixed": true } ]"#,
    );
    refuse(&text, &[], "grains.list", &["no free grain", "fixed"]);
}

#[test]
fn infinite_number() {
    refuse(
        &edit(r#""x": -0.6"#, r#""x": -1e999"#),
        &[],
        "grains.list[0].x",
        &["out of range"],
    );
}

/// f32 was removed (docs/SPEED.md, "f32: removed"): the field is named, with why and the fix. (In a
/// deposition scenario the position is where the `deposition` object ends.)
#[test]
fn f32_in_the_scenario() {
    refuse(
        &edit(
            r#""engine": "native","#,
            r#""engine": "native", "precision": "f32","#,
        ),
        &[],
        "precision",
        &[
            "f32 was removed",
            "slower than f64",
            "docs/SPEED.md",
            "use \"f64\"",
        ],
    );
}

#[test]
fn f32_from_the_command_line() {
    refuse(
        BASE,
        &["--precision", "f32"],
        "--precision",
        &["f32 was removed", "docs/SPEED.md"],
    );
}

#[test]
fn deposition_f32_names_the_path() {
    refuse_deposition(
        &DEPOSITION.replace(r#""length": 12"#, r#""length": 12, "precision": "f32""#),
        "deposition.precision",
        &["f32 was removed", "docs/SPEED.md", "(line 4, column 3)"],
    );
}

#[test]
fn zero_duration() {
    refuse(
        &edit(r#""duration": 0.5"#, r#""duration": 0"#),
        &[],
        "duration",
        &["> 0"],
    );
}

#[test]
fn negative_duration() {
    refuse(
        &edit(r#""duration": 0.5"#, r#""duration": -3"#),
        &[],
        "duration",
        &["> 0"],
    );
}

#[test]
fn missing_duration() {
    refuse(
        &edit(r#""duration": 0.5,"#, ""),
        &[],
        "duration",
        &["missing field"],
    );
}

#[test]
fn unknown_engine() {
    refuse(
        &edit(r#""engine": "native""#, r#""engine": "bullet""#),
        &[],
        "engine",
        &["unknown variant `bullet`", "rapier", "native"],
    );
}

#[test]
fn unknown_top_level_field() {
    refuse(
        &with(r#""gravty": [0, -1]"#),
        &[],
        "gravty",
        &["unknown field", "gravity"],
    );
}

#[test]
fn unknown_grain_field() {
    refuse(
        &edit(r#""vx": 0.5"#, r#""vx": 0.5, "vz": 1"#),
        &[],
        "grains.list[0].vz",
        &["unknown field"],
    );
}

#[test]
fn dt_beyond_the_stability_bound() {
    refuse(
        &with(r#""dt": 0.2, "laws": {"rolling": {"model": "fixed"}}"#),
        &[],
        "dt",
        &["exceeds the", "stability bound", "use dt <"],
    );
}

#[test]
fn dt_beyond_the_rolling_bound_names_rolling() {
    // A stiff fixed rolling spring on light grains: the rolling mode is the binding one.
    // l_c = 1 gives k_r = k_n, ω_r² = k_n (1/I_i + 1/I_j) = 16 k_n for d = 1, m = 1 — four times ω0². (With the
    // default tangential damping the tangential bound, 0.0128, would be tighter still: undamped here, 0.0365.)
    refuse(
        &with(
            r#""dt": 0.02, "laws": {"tangential": {"model": "cundall_strack", "gamma_t_ratio": 0},
            "rolling": {"model": "fixed", "l_c": 1.0}}"#,
        ),
        &[],
        "dt",
        &["rolling stability bound", "ω_r", "use dt <"],
    );
}

#[test]
fn skin_out_of_range() {
    refuse(&with(r#""skin": 1.0"#), &[], "skin", &["(0, 1)"]);
}

#[test]
fn random_placement_impossible() {
    let text = edit(
        r#"{ "list": [ { "x": -0.6, "y": 0, "d": 1, "vx": 0.5 }, { "x": 0.6, "y": 0, "d": 1, "vx": -0.5 } ] }"#,
        r#"{ "random": { "count": 40, "x": [0, 2], "y": [0, 2], "d": [1, 1] } }"#,
    );
    refuse(&text, &[], "grains.random.count", &["placed only"]);
}

#[test]
fn random_reversed_range() {
    let text = edit(
        r#"{ "list": [ { "x": -0.6, "y": 0, "d": 1, "vx": 0.5 }, { "x": 0.6, "y": 0, "d": 1, "vx": -0.5 } ] }"#,
        r#"{ "random": { "count": 4, "x": [5, -5], "y": [0, 2], "d": [1, 1] } }"#,
    );
    refuse(&text, &[], "grains.random.x", &["reversed"]);
}

#[test]
fn negative_random_count() {
    let text = edit(
        r#"{ "list": [ { "x": -0.6, "y": 0, "d": 1, "vx": 0.5 }, { "x": 0.6, "y": 0, "d": 1, "vx": -0.5 } ] }"#,
        r#"{ "random": { "count": -4, "x": [-5, 5], "y": [0, 2], "d": [1, 1] } }"#,
    );
    refuse(&text, &[], "grains.random.count", &["invalid value"]);
}

#[test]
fn lattice_spacing_below_the_diameter() {
    let text = edit(
        r#"{ "list": [ { "x": -0.6, "y": 0, "d": 1, "vx": 0.5 }, { "x": 0.6, "y": 0, "d": 1, "vx": -0.5 } ] }"#,
        r#"{ "lattice": { "columns": 3, "rows": 2, "spacing": 0.9, "origin": [0, 1], "d": [0.95, 1.05] } }"#,
    );
    refuse(&text, &[], "grains.lattice.spacing", &["overlap"]);
}

#[test]
fn unknown_grain_set() {
    let text = edit(r#"{ "list": ["#, r#"{ "hexagonal": ["#);
    refuse(&text, &[], "grains", &["unknown variant `hexagonal`"]);
}

#[test]
fn substrate_not_a_whole_number_of_disks() {
    refuse(
        &with(r#""substrate": {"length": 20.05, "diameter": 0.1}"#),
        &[],
        "substrate.length",
        &["multiple"],
    );
}

#[test]
fn restitution_out_of_range() {
    refuse(
        &with(r#""laws": {"normal": {"e_n": 1.5}}"#),
        &[],
        "laws.normal.e_n",
        &["1.5"],
    );
}

#[test]
fn restitution_and_damping_ratio_together() {
    refuse(
        &with(r#""laws": {"normal": {"e_n": 0.5, "zeta": 0.2}}"#),
        &[],
        "laws.normal",
        &["either"],
    );
}

#[test]
fn rolling_resistance_without_friction() {
    refuse(
        &with(r#""laws": {"tangential": {"model": "none"}, "rolling": {"model": "fixed"}}"#),
        &[],
        "laws.rolling",
        &["friction"],
    );
}

#[test]
fn unknown_rolling_model() {
    refuse(
        &with(r#""laws": {"rolling": {"model": "jiang"}}"#),
        &[],
        "laws.rolling.model",
        &["unknown variant `jiang`", "contact_length"],
    );
}

#[test]
fn unknown_rolling_displacement() {
    refuse(
        &with(r#""laws": {"rolling": {"model": "fixed", "displacement": "sds"}}"#),
        &[],
        "laws.rolling.displacement",
        &["unknown variant `sds`", "spin", "rolling_velocity"],
    );
}

#[test]
fn rolling_substrate_not_a_boolean() {
    refuse(
        &with(r#""laws": {"rolling": {"model": "contact_length", "substrate": "no"}}"#),
        &[],
        "laws.rolling.substrate",
        &["expected a boolean"],
    );
}

#[test]
fn rolling_options_on_the_none_model() {
    refuse(
        &with(r#""laws": {"rolling": {"model": "none", "substrate": false}}"#),
        &[],
        "laws.rolling.substrate",
        &["unknown field `substrate`", "`none` has no fields"],
    );
    refuse(
        &with(r#""laws": {"rolling": {"model": "none", "displacement": "rolling_velocity"}}"#),
        &[],
        "laws.rolling.displacement",
        &["`none` has no fields"],
    );
}

#[test]
fn a_field_of_another_rolling_model() {
    refuse(
        &with(r#""laws": {"rolling": {"model": "fixed", "rule": "chord"}}"#),
        &[],
        "laws.rolling.rule",
        &["`fixed` has only", "l_c"],
    );
}

#[test]
fn rolling_field_type_errors_name_the_field() {
    refuse(
        &with(r#""laws": {"rolling": {"model": "fixed", "l_c": "a"}}"#),
        &[],
        "laws.rolling.l_c",
        &["invalid type"],
    );
}

#[test]
fn zero_series_interval() {
    refuse(
        &with(r#""outputs": {"series_every": 0}"#),
        &[],
        "outputs.series_every",
        &["at least 1"],
    );
}

#[test]
fn unsafe_name() {
    refuse(
        &edit(r#""name": "base""#, r#""name": "../../etc""#),
        &[],
        "name",
        &["output folder"],
    );
}

#[test]
fn gravity_with_one_component() {
    refuse(
        &edit(r#""gravity": [0, 0]"#, r#""gravity": [0]"#),
        &[],
        "gravity",
        &["invalid length 1"],
    );
}

#[test]
fn malformed_json() {
    refuse(
        &edit(r#""duration": 0.5,"#, r#""duration": 0.5"#),
        &[],
        "scenario",
        &["expected", "line"],
    );
}

#[test]
fn load_on_a_fixed_grain() {
    let text = edit(
        r#"{ "x": 0.6, "y": 0, "d": 1, "vx": -0.5 }"#,
        r#"{ "x": 0.6, "y": 0, "d": 1, "vx": -0.5 }, { "x": 3, "y": 0, "d": 1, "fixed": true, "torque": 1 }"#,
    );
    refuse(&text, &[], "grains.list[2].fixed", &["load", "free"]);
}

#[test]
fn walls_are_refused_at_parse_time() {
    // Refused by the parser, before any grain is built (the in-process check), and by the binary.
    let text = with(r#""substrate": {"length": 4, "walls": {"height": 0}}"#);
    let e = granpile::scenario::Scenario::from_json_str(&text).unwrap_err();
    assert!(e.to_string().starts_with("substrate.walls.height: "), "{e}");
    refuse(&text, &[], "substrate.walls.height", &["> 0", "got 0"]);
}

#[test]
fn walls_of_negative_diameter() {
    refuse(
        &with(r#""substrate": {"length": 4, "walls": {"height": 3, "diameter": -1}}"#),
        &[],
        "substrate.walls.diameter",
        &["> 0", "-1"],
    );
}

#[test]
fn walls_beyond_the_grain_cap() {
    refuse(
        &with(r#""substrate": {"length": 4, "walls": {"height": 1e12}}"#),
        &[],
        "substrate.walls.height",
        &["more than", "wall disks"],
    );
}

#[test]
fn unknown_wall_field() {
    refuse(
        &with(r#""substrate": {"length": 4, "walls": {"height": 3, "thickness": 1}}"#),
        &[],
        "substrate.walls.thickness",
        &["unknown field", "line"],
    );
}

#[test]
fn too_many_grains_with_the_substrate() {
    // Each part is under the cap, both together are not: counted before anything is built.
    refuse(
        &with(r#""substrate": {"length": 1.5e5, "diameter": 0.01, "walls": {"height": 3e6}}"#),
        &[],
        "substrate",
        &["more than 20000000"],
    );
}

/// A deposition scenario file refused by `granpile deposit --scenario FILE`: exit 2, one line
/// `error: <FILE>: <field>: …` with `needles`, no checkpoint written.
fn refuse_deposition(text: &str, field: &str, needles: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("deposition.json");
    std::fs::write(&path, text).unwrap();
    let ckpt = dir.path().join("pile.ckpt");
    let out = Command::new(BIN)
        .arg("deposit")
        .arg("--scenario")
        .arg(&path)
        .arg("--out")
        .arg(&ckpt)
        .arg("--quiet")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    let prefix = format!("error: {}: {field}: ", path.display());
    assert!(
        stderr.starts_with(&prefix),
        "expected {prefix:?}, got: {stderr}"
    );
    for n in needles {
        assert!(stderr.contains(n), "expected {n:?} in: {stderr}");
    }
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    assert!(!ckpt.exists(), "a refused deposition wrote a checkpoint");
}

/// A valid deposition scenario, one field per line so that line numbers are easy to read off.
const DEPOSITION: &str = r#"{
  "deposition": {
    "length": 12
  },
  "engine": "native",
  "seed": 1
}"#;

#[test]
fn the_base_deposition_scenario_is_valid() {
    granpile::protocol::DepositionScenario::from_json(DEPOSITION).unwrap();
}

#[test]
fn deposition_type_error_names_the_path_and_the_line() {
    refuse_deposition(
        &DEPOSITION.replace(r#""length": 12"#, r#""length": "twelve""#),
        "deposition.length",
        &[
            r#"invalid type: string "twelve", expected f64"#,
            "(line 3, column",
        ],
    );
}

#[test]
fn deposition_nested_type_error_names_the_path() {
    refuse_deposition(
        &DEPOSITION.replace(
            r#""length": 12"#,
            r#""length": 12, "equilibrium": {"check_every": -5}"#,
        ),
        "deposition.equilibrium.check_every",
        &["invalid value", "(line 3, column"],
    );
}

#[test]
fn deposition_unknown_field_names_the_path_and_the_line() {
    refuse_deposition(
        &DEPOSITION.replace(r#""seed": 1"#, r#""seed": 1, "sede": 2"#),
        "sede",
        &["unknown field `sede`", "(line 6, column"],
    );
}

#[test]
fn deposition_unknown_rolling_model() {
    refuse_deposition(
        &DEPOSITION.replace(
            r#""seed": 1"#,
            r#""seed": 1, "laws": {"rolling": {"model": "jiang"}}"#,
        ),
        "laws.rolling.model",
        &["unknown variant `jiang`", "contact_length", "line 6"],
    );
}

#[test]
fn deposition_unknown_rolling_displacement() {
    refuse_deposition(
        &DEPOSITION.replace(
            r#""seed": 1"#,
            r#""seed": 1, "laws": {"rolling": {"model": "fixed", "displacement": "length"}}"#,
        ),
        "laws.rolling.displacement",
        &["unknown variant `length`", "rolling_velocity", "line 6"],
    );
}

#[test]
fn deposition_malformed_json() {
    refuse_deposition(
        &DEPOSITION.replace(r#""engine": "native","#, r#""engine": "native""#),
        "scenario",
        &["expected", "(line 6, column"],
    );
}

#[test]
fn deposition_negative_seed() {
    refuse_deposition(
        &DEPOSITION.replace(r#""seed": 1"#, r#""seed": -1"#),
        "seed",
        &["invalid value: integer `-1`", "(line 6, column"],
    );
}

#[test]
fn deposition_bad_value_names_the_field() {
    refuse_deposition(
        &DEPOSITION.replace(r#""length": 12"#, r#""length": 12.05"#),
        "deposition.length",
        &["whole number"],
    );
}

#[test]
fn deposition_dt_beyond_the_stability_bound_is_refused_at_parse_time() {
    // Same check and wording as a scenario's dt, naming the deposition's field.
    refuse_deposition(
        &DEPOSITION.replace(r#""length": 12"#, r#""length": 12, "dt": 0.5"#),
        "deposition.dt",
        &[
            "0.5 exceeds the tangential stability bound",
            "use deposition.dt <",
            "omit deposition.dt for the default",
        ],
    );
}

/// A command line refused by clap or by the command: exit 2, one line `error: ` with `needles`, no panic.
fn refuse_flags(args: &[&str], needles: &[&str]) {
    let out = Command::new(BIN).args(args).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(stderr.starts_with("error: "), "{args:?}: {stderr}");
    assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
    for n in needles {
        assert!(stderr.contains(n), "{args:?}: expected {n:?} in: {stderr}");
    }
    assert!(!stderr.contains("unexpected argument"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn negative_seed_names_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let ckpt = dir.path().join("pile.ckpt");
    refuse_flags(
        &[
            "deposit",
            "--model",
            "fixed",
            "--length",
            "12",
            "--seed",
            "-1",
            "--out",
            ckpt.to_str().unwrap(),
        ],
        &["error: --seed: must be a whole number ≥ 0, got -1"],
    );
    assert!(!ckpt.exists());
}

#[test]
fn bad_flag_values_are_one_line_naming_the_flag() {
    refuse_flags(
        &["sweep", "x.json", "--jobs", "-1"],
        &["error: --jobs: must be a whole number from 1 to 4096, got -1"],
    );
    refuse_flags(
        &["analyze", "r.jsonl", "--bootstrap-seed", "-2"],
        &["error: --bootstrap-seed: must be a whole number ≥ 0, got -2"],
    );
    refuse_flags(
        &["run", "--engine", "box2d"],
        &["error: --engine: \"box2d\" is not one of rapier, native"],
    );
    refuse_flags(
        &["deposit", "--progress", "sometimes", "--out", "x.ckpt"],
        &["error: --progress: \"sometimes\" is not one of auto, always, never"],
    );
}

#[test]
fn both_spellings_of_the_contact_length_model_are_accepted_and_one_is_printed() {
    let dir = tempfile::tempdir().unwrap();
    for (k, spelling) in ["contact_length", "contact-length"].into_iter().enumerate() {
        let out = dir.path().join(format!("pile{k}.ckpt"));
        let o = Command::new(BIN)
            .args([
                "deposit", "--model", spelling, "--length", "12", "--seed", "1", "--quiet",
            ])
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(
            stdout.contains("contact_length rolling resistance"),
            "{stdout}"
        );
        assert!(!stdout.contains("contact-length"), "{stdout}");
    }
    // The JSON spelling in a file, either way.
    let s = dir.path().join("s.json");
    std::fs::write(
        &s,
        r#"{"deposition": {"length": 12}, "laws": {"rolling": {"model": "contact-length"}}, "seed": 1}"#,
    )
    .unwrap();
    let o = Command::new(BIN)
        .args(["deposit", "--quiet", "--json", "--scenario"])
        .arg(&s)
        .arg("--out")
        .arg(dir.path().join("f.ckpt"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Each command given a file of another kind names the kind and the command that reads it.
#[test]
fn a_file_of_the_wrong_kind_is_named_as_such() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let dep = root.join("deposition/deposit-fixed-L25.json");
    let run = root.join("small-heap.json");
    let sweep = root.join("sweeps/quick.json");
    let (d, r, w) = (
        dep.to_str().unwrap(),
        run.to_str().unwrap(),
        sweep.to_str().unwrap(),
    );
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.ckpt");
    let o = out.to_str().unwrap();
    refuse_flags(
        &["run", d, "--quiet"],
        &[&format!(
            "error: {d}: this is a deposition scenario, not a run scenario; use `granpile deposit --scenario {d}`"
        )],
    );
    refuse_flags(
        &["deposit", "--scenario", r, "--out", o],
        &[&format!(
            "error: {r}: this is a run scenario, not a deposition scenario; use `granpile run {r}`"
        )],
    );
    refuse_flags(
        &["deposit", "--scenario", w, "--out", o],
        &[
            "this is a sweep file, not a deposition scenario",
            &format!("`granpile sweep {w}`"),
        ],
    );
    refuse_flags(
        &["sweep", d, "--out", dir.path().join("s").to_str().unwrap()],
        &["this is a deposition scenario, not a sweep file"],
    );
    refuse_flags(&["run", w], &["this is a sweep file, not a run scenario"]);
    assert!(!out.exists());
}

#[test]
fn negative_bench_counts_name_the_flag() {
    refuse_flags(
        &["bench", "--steps", "-3"],
        &["--steps", "must be a whole number ≥ 1, got -3"],
    );
    refuse_flags(
        &["bench", "--repeats", "0"],
        &["--repeats", "must be a whole number from 1 to 1000, got 0"],
    );
}

#[test]
fn a_negative_length_on_the_command_line_names_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let ckpt = dir.path().join("pile.ckpt");
    refuse_flags(
        &[
            "deposit",
            "--model",
            "none",
            "--length",
            "-12",
            "--seed",
            "1",
            "--out",
            ckpt.to_str().unwrap(),
        ],
        &["error: --length: must be a finite number > 0, got -12"],
    );
}

#[test]
fn dt_beyond_the_damped_tangential_bound_names_tangential() {
    // MODEL §4.6: with the default damping the tangential mode (ζ_t = 0.625) binds at 0.7016/ω_t = 0.0128 for
    // two unit grains, well below the undamped 2/ω_t = 0.0365 the check used to accept.
    refuse(
        &with(r#""dt": 0.02"#),
        &[],
        "dt",
        &[
            "0.02 exceeds the tangential stability bound 0.0128",
            "ω_t",
            "use dt < 0.012",
        ],
    );
}

#[test]
fn dt_beyond_a_stiff_tangential_spring_names_tangential() {
    // k_t = 5 k_n: ω_t² = 3 k_t (1/m_i + 1/m_j) = 30 000, ζ_t = ζ sqrt(3 k_n/k_t) = 0.198.
    refuse(
        &with(r#""dt": 0.01, "laws": {"tangential": {"model": "cundall_strack", "k_t": 5000}}"#),
        &[],
        "dt",
        &["tangential stability bound 0.00", "use dt < 0.00"],
    );
}

#[test]
fn dt_beyond_the_coupled_rolling_mode_of_a_single_grain_names_rolling() {
    // One free grain on a fixed one, l_c = 0.5 d, undamped tangential spring: the tangential and rolling springs
    // turn one rotation, and their coupled mode (ω = 56.4) is faster than either alone (38.7 and 44.7) and
    // than the normal mode's bound 0.0387: dt = 0.037 is unstable (tests/extremes.rs) and refused.
    let text = r#"{
      "name": "coupled", "engine": "native", "duration": 0.5, "dt": 0.037,
      "laws": {"tangential": {"model": "cundall_strack", "gamma_t_ratio": 0},
               "rolling": {"model": "fixed", "l_c": 0.5}},
      "grains": { "list": [ { "x": 0, "y": 0.999, "d": 1 }, { "x": 0, "y": 0, "d": 1, "fixed": true } ] }
    }"#;
    refuse(
        text,
        &[],
        "dt",
        &[
            "0.037 exceeds the rolling stability bound 0.0354",
            "ω_r = 56.4",
            "use dt < 0.035",
        ],
    );
}
