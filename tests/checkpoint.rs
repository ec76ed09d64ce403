//! Checkpoint files: exact round trip of every float, clear errors on corruption, and bit-identical
//! continuation of a run from a checkpoint in both engines.

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use granpile::engine::EngineSettings;
use granpile::engine::{ContactRecord, EngineKind, Precision};
use granpile::error::Error;
use granpile::hooks::rolling::RollingConfig;
use granpile::hooks::ContactLaws;
use granpile::io::checkpoint::{Checkpoint, FORMAT_VERSION};
use granpile::protocol::{Deposition, DepositionScenario, Model, ProtocolOptions};
use granpile::state::{GrainSpec, Grains};

/// The first column and slot where two states differ bit for bit, to say why their hashes differ.
fn first_difference(a: &Grains, b: &Grains) -> String {
    if (a.n_free, &a.id) != (b.n_free, &b.id) {
        return "the ids or the free/fixed split differ".into();
    }
    for ((name, u), (other, v)) in a.columns().zip(b.columns()) {
        if name != other || u.len() != v.len() {
            return format!("the columns differ: {name} vs {other}");
        }
        if let Some(s) = (0..u.len()).find(|&s| u[s].to_bits() != v[s].to_bits()) {
            return format!("{name}[{s}] (grain id {}): {} vs {}", a.id[s], u[s], v[s]);
        }
    }
    "the columns present differ".into()
}

/// Two states are the same to the last bit (Grains::state_hash), else the first difference is named.
fn assert_same_state(a: &Grains, b: &Grains, what: &str) {
    assert_eq!(
        a.state_hash(),
        b.state_hash(),
        "{what}: {}",
        first_difference(a, b)
    );
}

fn history_bits(c: &[ContactRecord]) -> Vec<(u32, u32, Vec<u64>)> {
    c.iter()
        .map(|r| (r.i, r.j, r.history.iter().map(|h| h.to_bits()).collect()))
        .collect()
}

/// A state with awkward floats (subnormals, −0, extremes, full-precision randoms), no engine needed.
fn synthetic() -> Checkpoint {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut g = Grains::new();
    for k in 0..40 {
        g.push(&GrainSpec::at_rest(
            [k as f64 * 0.1 - 2.0, 0.0],
            0.05,
            0.0,
            true,
        ));
    }
    let awkward = [
        -0.0,
        5e-324,
        -2.2250738585072014e-308,
        1.7976931348623157e308,
        0.1 + 0.2,
        1.0 / 3.0,
    ];
    for k in 0..30 {
        // Full 53-bit mantissas over a few decades.
        let r = |rng: &mut ChaCha8Rng| {
            ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 - 0.5)
                * 10f64.powi(k as i32 % 7 - 3)
        };
        let id = g.push(&GrainSpec {
            position: [r(&mut rng), 1.0 + k as f64],
            velocity: [awkward[k % 6], r(&mut rng)],
            omega: -r(&mut rng),
            radius: 0.5,
            mass: 0.9,
            fixed: false,
        });
        let s = g.slot(id).unwrap();
        g.fx[s] = awkward[(k + 1) % 6];
        g.fy[s] = (k as f64).sqrt() * std::f64::consts::PI;
        g.torque[s] = -awkward[(k + 3) % 6] * 1e-10;
    }
    // Removals leave holes in the id space that the file must keep.
    g.remove(3);
    g.remove(45);
    let laws = Model::Fixed.laws();
    let contacts = vec![
        ContactRecord {
            i: 40,
            j: 41,
            history: vec![1e-17, -0.0],
        },
        ContactRecord {
            i: 5,
            j: 42,
            history: vec![0.1 + 0.2, 5e-324],
        },
    ];
    let mut r = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..37 {
        r.next_u32();
    }
    Checkpoint {
        settings: EngineSettings {
            engine: EngineKind::Native,
            precision: Precision::F64,
            dt: 1.0e-3 / 3.0,
            gravity: [0.0, -1.0],
            skin: 0.2,
            laws,
            detection: Default::default(),
        },
        time: 12.345678901234567,
        steps: 37037,
        grains: g,
        contacts,
        rng: Some(r),
        scenario: serde_json::json!({"any": [1, 2.5]}),
        protocol: serde_json::Value::Null,
    }
}

#[test]
fn every_float_survives_the_file_bit_for_bit() {
    let cp = synthetic();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.ckpt");
    cp.save(&path).unwrap();
    let back = Checkpoint::load(&path).unwrap();
    assert_same_state(&back.grains, &cp.grains, "after the file");
    assert_eq!(history_bits(&back.contacts), history_bits(&cp.contacts));
    assert_eq!(back.time.to_bits(), cp.time.to_bits());
    assert_eq!(back.settings.dt.to_bits(), cp.settings.dt.to_bits());
    assert_eq!(back.grains.ids_issued(), cp.grains.ids_issued());
    for id in 0..cp.grains.ids_issued() as u32 {
        assert_eq!(back.grains.slot(id), cp.grains.slot(id));
    }
    // The generator continues where it stopped.
    let (mut a, mut b) = (cp.rng.clone().unwrap(), back.rng.clone().unwrap());
    for _ in 0..100 {
        assert_eq!(a.next_u64(), b.next_u64());
    }
    assert_eq!(back, cp);
    // The header is what the docs say.
    let bytes = std::fs::read(&path).unwrap();
    let text = String::from_utf8_lossy(&bytes[..80]);
    assert!(text.starts_with(&format!(
        "granpile checkpoint\nformat {FORMAT_VERSION}\npayload json "
    )));
}

fn message(r: granpile::error::Result<Checkpoint>) -> String {
    match r {
        Err(e @ Error::Checkpoint { .. }) => {
            assert_eq!(e.exit_code(), 2);
            e.to_string()
        }
        Err(e) => panic!("expected a checkpoint error, got {e}"),
        Ok(_) => panic!("a damaged checkpoint loaded"),
    }
}

#[test]
fn damage_is_reported_clearly() {
    let good = synthetic().to_bytes();
    let p = Path::new("pile.ckpt");
    let header_len = good
        .iter()
        .enumerate()
        .filter(|(_, &b)| b == b'\n')
        .nth(2)
        .unwrap()
        .0
        + 1;

    // One flipped byte anywhere in the payload.
    for offset in [
        header_len,
        header_len + 1000,
        good.len() / 2,
        good.len() - 1,
    ] {
        let mut b = good.clone();
        b[offset] ^= 0x04;
        let m = message(Checkpoint::from_bytes(&b, p));
        assert!(
            m.contains("checksum mismatch") && m.contains("pile.ckpt"),
            "{m}"
        );
    }
    // Truncated anywhere.
    for cut in [good.len() - 1, good.len() / 2, header_len + 3] {
        let m = message(Checkpoint::from_bytes(&good[..cut], p));
        assert!(m.contains("truncated"), "{m}");
    }
    for cut in [0, 5, 25, header_len - 1] {
        let m = message(Checkpoint::from_bytes(&good[..cut], p));
        assert!(
            m.contains("truncated") || m.contains("not a granpile checkpoint"),
            "{cut}: {m}"
        );
    }
    // Extra bytes.
    let mut b = good.clone();
    b.extend_from_slice(b"xx");
    assert!(message(Checkpoint::from_bytes(&b, p)).contains("after the"));
    // Wrong file, wrong version, damaged header.
    let m = message(Checkpoint::from_bytes(b"{\"grains\": []}\n\n\n", p));
    assert!(m.contains("not a granpile checkpoint"), "{m}");
    let b = String::from_utf8_lossy(&good).replacen("format 1", "format 7", 1);
    let m = message(Checkpoint::from_bytes(b.as_bytes(), p));
    assert!(
        m.contains("format version 7") && m.contains("reads version 1"),
        "{m}"
    );
    let b = String::from_utf8_lossy(&good).replacen("crc32 ", "crc32 z", 1);
    assert!(message(Checkpoint::from_bytes(b.as_bytes(), p)).contains("corrupted header"));
}

/// A payload that passes the checksum but describes an impossible state is refused too.
#[test]
fn an_inconsistent_state_is_refused() {
    let mut cp = synthetic();
    cp.contacts[0].j = 3; // removed grain
    let m = message(Checkpoint::from_bytes(&cp.to_bytes(), Path::new("x")));
    assert!(m.contains("not in the state"), "{m}");
    let mut cp = synthetic();
    cp.contacts[0].history.pop();
    let m = message(Checkpoint::from_bytes(&cp.to_bytes(), Path::new("x")));
    assert!(m.contains("history values"), "{m}");
    let mut cp = synthetic();
    cp.grains.fx.pop();
    let m = message(Checkpoint::from_bytes(&cp.to_bytes(), Path::new("x")));
    assert!(m.contains("grains.fx"), "{m}");
    let mut cp = synthetic();
    cp.settings.dt = -1.0;
    assert!(message(Checkpoint::from_bytes(&cp.to_bytes(), Path::new("x"))).contains("dt"));
}

/// The file image of `cp` with its JSON payload changed by `edit` and the header (length, CRC-32) recomputed,
/// so that the file is intact and only the edited value is wrong (the format of `granpile::io::checkpoint`).
fn edited(cp: &Checkpoint, edit: impl FnOnce(&mut serde_json::Value)) -> Vec<u8> {
    let bytes = cp.to_bytes();
    let header_end = bytes
        .iter()
        .enumerate()
        .filter(|(_, &b)| b == b'\n')
        .nth(2)
        .unwrap()
        .0
        + 1;
    let mut payload: serde_json::Value = serde_json::from_slice(&bytes[header_end..]).unwrap();
    edit(&mut payload);
    let payload = serde_json::to_vec(&payload).unwrap();
    let mut out = format!(
        "granpile checkpoint\nformat {FORMAT_VERSION}\npayload json {} crc32 {:08x}\n",
        payload.len(),
        crc32fast::hash(&payload)
    )
    .into_bytes();
    out.extend_from_slice(&payload);
    out
}

/// A checkpoint whose dt was edited beyond a stability bound is refused as a scenario's dt would be: the
/// field, the mode, the bound and the fix, exit code 2.
#[test]
fn an_unstable_dt_is_refused_naming_the_field_and_the_bound() {
    let cp = synthetic();
    let p = Path::new("edited.ckpt");
    // Re-encoding alone changes nothing: the edit is the only fault.
    assert_eq!(Checkpoint::from_bytes(&edited(&cp, |_| {}), p).unwrap(), cp);
    // The paper's l_c = 0.05 leaves the damped tangential mode the tightest (MODEL §4.6); l_c = 1 with an
    // undamped tangential spring makes it the rolling mode.
    for (l_c, gamma_t_ratio, mode, omega) in [
        (0.05, 1.0, "tangential", "ω_t"),
        (1.0, 0.0, "rolling", "ω_r"),
    ] {
        let mut cp = cp.clone();
        cp.settings.laws.rolling = RollingConfig::fixed(l_c, 0.0);
        cp.settings.laws.tangential =
            granpile::hooks::tangential::TangentialConfig::CundallStrack {
                mu: 0.5,
                k_t: None,
                gamma_t_ratio,
            };
        let laws = ContactLaws::compile(&cp.settings.laws).unwrap();
        let ext = cp.grains.stability_extremes(0.05);
        let tightest = laws
            .stability_bounds(&ext)
            .into_iter()
            .min_by(|a, b| a.dt_max.total_cmp(&b.dt_max))
            .unwrap();
        assert_eq!(tightest.mode, mode);
        let dt = 1.01 * tightest.dt_max;
        let bytes = edited(&cp, |v| v["settings"]["dt"] = dt.into());
        let m = message(Checkpoint::from_bytes(&bytes, p));
        // The bound as the scenario quotes it: 4 significant figures, rounded down.
        let scale = 10f64.powi(3 - tightest.dt_max.log10().floor() as i32);
        let bound = (tightest.dt_max * scale).floor() / scale;
        let want = format!(
            "checkpoint edited.ckpt: settings.dt: {dt} exceeds the {mode} stability bound {bound} ({omega} = "
        );
        assert!(m.starts_with(&want), "{m}\nwanted {want}…");
        assert!(m.contains("for the worst pair); use settings.dt < "), "{m}");
        // Just below the bound it loads.
        let dt = 0.99 * tightest.dt_max;
        let bytes = edited(&cp, |v| v["settings"]["dt"] = dt.into());
        assert_eq!(Checkpoint::from_bytes(&bytes, p).unwrap().settings.dt, dt);
    }
    // The value checks of a scenario (granpile::check), with their wording.
    for (field, value, want) in [
        (
            "dt",
            -1.0,
            "settings.dt: must be a finite number > 0, got -1",
        ),
        ("dt", 0.0, "settings.dt: must be a finite number > 0, got 0"),
        (
            "skin",
            -0.5,
            "settings.skin: must be a finite number ≥ 0, got -0.5",
        ),
    ] {
        let bytes = edited(&cp, |v| v["settings"][field] = value.into());
        let m = message(Checkpoint::from_bytes(&bytes, p));
        assert_eq!(m, format!("checkpoint edited.ckpt: {want}"));
    }
}

/// A small, quick deposition scene: L = 12 d, rows every 1.45, rolling resistance on (so every history
/// slot is exercised).
fn small_scene(engine: EngineKind) -> DepositionScenario {
    DepositionScenario::preset(Model::Fixed, 12.0, engine, 3)
        .and_then(|s| s.edit(|s| s.deposition.release_height = Some(6.0)))
        .unwrap()
}

/// Run 2T straight vs T, save to a file, load, run T: every bit of the state is the same. Mid-rain, so the
/// random generator, the release schedule and contacts with history all cross the checkpoint.
fn restart_is_bit_identical(engine: EngineKind) {
    let scene = small_scene(engine);
    let opts = ProtocolOptions::default();
    let (t1, t2) = (9.3, 18.6);
    let mut straight = Deposition::new(&scene).unwrap();
    assert!(straight.advance(Some(t2), &opts).unwrap().is_none());

    let mut first = Deposition::new(&scene).unwrap();
    assert!(first.advance(Some(t1), &opts).unwrap().is_none());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mid.ckpt");
    first.checkpoint().save(&path).unwrap();
    drop(first);
    let cp = Checkpoint::load(&path).unwrap();
    assert!(
        !cp.contacts.is_empty() && cp.grains.n_free > 20,
        "the checkpoint must hold a real pile: {} contacts, {} free",
        cp.contacts.len(),
        cp.grains.n_free
    );
    let mut resumed = Deposition::from_checkpoint(&cp).unwrap();
    assert!(resumed.advance(Some(t2), &opts).unwrap().is_none());

    let (a, b) = (straight.engine(), resumed.engine());
    assert_eq!(a.steps(), b.steps());
    assert_eq!(a.time().to_bits(), b.time().to_bits());
    assert_same_state(a.grains(), b.grains(), "resumed vs straight");
    assert_eq!(history_bits(&a.contacts()), history_bits(&b.contacts()));
    // Everything the protocol tracks, except the wall clock.
    let (mut p, mut q) = (straight.progress().clone(), resumed.progress().clone());
    p.wall_time_s = 0.0;
    q.wall_time_s = 0.0;
    assert_eq!(p, q);
}

#[test]
fn restart_is_bit_identical_native() {
    restart_is_bit_identical(EngineKind::Native);
}

#[test]
fn restart_is_bit_identical_rapier() {
    restart_is_bit_identical(EngineKind::Rapier);
}
