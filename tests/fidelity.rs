//! Fidelity presets (MODEL §4.8): what each sets, that a scenario's own fields win over it, that `balanced`
//! is the MODEL's defaults, and the refusals of `deposition.dt_resolution`.

use std::process::Command;

use granpile::hooks::ContactLaws;
use granpile::protocol::{DepositionScenario, EquilibriumConfig, Fidelity};

const BIN: &str = env!("CARGO_BIN_EXE_granpile");

fn scenario(extra: &str) -> granpile::error::Result<DepositionScenario> {
    DepositionScenario::from_json(&format!(
        r#"{{"deposition": {{"length": 10 {extra_dep}}} {extra_top}}}"#,
        extra_dep = extra.split('|').next().unwrap_or(""),
        extra_top = extra.split('|').nth(1).unwrap_or(""),
    ))
}

fn dt(s: &DepositionScenario) -> f64 {
    let laws = ContactLaws::compile(&s.laws).unwrap();
    s.deposition.time_step(&laws).unwrap()
}

#[test]
fn presets_set_the_resolution_and_the_thresholds() {
    let plain = scenario("").unwrap();
    let d = EquilibriumConfig::default();
    for (f, dt_factor, eq_factor) in [
        (Fidelity::Fast, 2.0, 10.0),
        (Fidelity::Balanced, 1.0, 1.0),
        (Fidelity::Accurate, 0.5, 0.1),
    ] {
        let s = scenario(&format!(r#"|, "fidelity": "{}""#, f.name())).unwrap();
        let ratio = dt(&s) / dt(&plain);
        assert!((ratio - dt_factor).abs() < 1e-12, "{f:?}: dt ratio {ratio}");
        let eq = &s.deposition.equilibrium;
        for (got, base) in [
            (eq.kinetic_energy, d.kinetic_energy),
            (eq.force, d.force),
            (eq.torque, d.torque),
            (eq.substrate_vertical, d.substrate_vertical),
            (eq.substrate_horizontal, d.substrate_horizontal),
        ] {
            assert!(
                (got / base - eq_factor).abs() < 1e-12,
                "{f:?}: {got} vs {base}"
            );
        }
        assert_eq!(eq.check_every, d.check_every);
    }
}

#[test]
fn balanced_is_bit_for_bit_the_default() {
    let plain = scenario("").unwrap();
    let balanced = scenario(r#"|, "fidelity": "balanced""#).unwrap();
    assert_eq!(dt(&plain).to_bits(), dt(&balanced).to_bits());
    assert_eq!(plain.deposition, balanced.deposition);
    let edited = plain.clone().into_spec().with_fidelity(Fidelity::Balanced);
    assert_eq!(edited.deposition, plain.deposition);
}

#[test]
fn a_scenarios_own_fields_win_over_its_preset() {
    let s =
        scenario(r#", "dt": 0.0005, "equilibrium": {"force": 3e-4}|, "fidelity": "fast""#).unwrap();
    assert_eq!(dt(&s), 0.0005);
    assert_eq!(s.deposition.equilibrium.force, 3e-4);
    assert_eq!(
        s.deposition.equilibrium.torque, 1e-3,
        "the preset's ×10 for the others"
    );
}

#[test]
fn the_command_line_preset_replaces_the_scenarios_dt() {
    let s = scenario(r#", "dt": 0.0005"#).unwrap();
    let fast = DepositionScenario::new(s.into_spec().with_fidelity(Fidelity::Fast)).unwrap();
    let plain = scenario("").unwrap();
    assert!((dt(&fast) / dt(&plain) - 2.0).abs() < 1e-12);
}

#[test]
fn dt_resolution_is_checked() {
    let err = |extra: &str| scenario(extra).unwrap_err().to_string();
    let e = err(r#", "dt": 0.0005, "dt_resolution": 100"#);
    assert!(
        e.starts_with("deposition.dt_resolution: give either"),
        "{e}"
    );
    let e = err(r#", "dt_resolution": 2"#);
    assert!(
        e.starts_with("deposition.dt_resolution: must be a finite number ≥ 4"),
        "{e}"
    );
    let ok = scenario(r#", "dt_resolution": 100"#).unwrap();
    let plain = scenario("").unwrap();
    assert!((dt(&ok) / dt(&plain) - 0.5).abs() < 1e-12);
}

#[test]
fn deposit_takes_a_fidelity_flag_and_refuses_a_bad_one() {
    let dir = tempfile::tempdir().unwrap();
    let out = |name: &str| dir.path().join(name);
    let report = |f: &str| -> serde_json::Value {
        let o = Command::new(BIN)
            .args([
                "deposit", "--model", "none", "--length", "4", "--seed", "1", "--json",
            ])
            .args(["--fidelity", f, "--out"])
            .arg(out(&format!("{f}.ckpt")))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let (fast, balanced) = (report("fast"), report("balanced"));
    let ratio = fast["dt"].as_f64().unwrap() / balanced["dt"].as_f64().unwrap();
    assert!((ratio - 2.0).abs() < 1e-12, "{ratio}");
    let o = Command::new(BIN)
        .args([
            "deposit",
            "--model",
            "none",
            "--length",
            "4",
            "--seed",
            "1",
            "--fidelity",
            "bogus",
            "--out",
        ])
        .arg(out("x.ckpt"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("--fidelity"), "{stderr}");
    assert!(!out("x.ckpt").exists());
}
