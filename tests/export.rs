//! Export formats, read back by the tools they are for: VTK by Python `meshio`, the LAMMPS data file by the
//! `lammps` Python package (`read_data`, then one step of `fix nve/sphere disc`), CSV here.
//!
//! The reader tests run the Python of `GRANPILE_PYTHON` (a path; CI's virtual environment) or else
//! `python3`. Rust's test harness cannot skip at run time, so this file has its own (libtest-mimic,
//! `harness = false` in Cargo.toml): a reader test whose package cannot be imported reports itself
//! `ignored` with the reason, never `ok`; with GRANPILE_REQUIRE_READERS=1 (CI) it fails instead.
//! Set GRANPILE_KEEP_OUTPUTS=DIR to keep the files. Floats travel from Python as `repr` strings, so every
//! value is compared exactly.

#[path = "common/outputs_pile.rs"]
mod pile;

use std::path::Path;
use std::process::Command;
use std::sync::OnceLock;

use libtest_mimic::{Arguments, Completion, Failed, Trial};

use granpile::error::Error;
use granpile::io::export::{contact_counts, export, overlapping_pairs, ExportFormat};
use granpile::state::{mass_for_diameter, Grains};
use serde_json::Value;

fn main() {
    let args = Arguments::from_args();
    let trials = vec![
        reader_test("legacy_vtk_reads_back_in_meshio", Reader::Meshio, || {
            check_vtk("pile.vtk")
        }),
        reader_test("xml_vtu_reads_back_in_meshio", Reader::Meshio, || {
            check_vtk("pile.vtu")
        }),
        reader_test(
            "lammps_masses_and_inertia_are_granpiles_in_lammps",
            Reader::Lammps,
            lammps_masses_and_inertia_are_granpiles_in_lammps,
        ),
        test(
            "lammps_data_file_has_exact_masses_and_a_velocities_section",
            lammps_data_file_has_exact_masses_and_a_velocities_section,
        ),
        test(
            "csv_has_a_header_and_exact_values",
            csv_has_a_header_and_exact_values,
        ),
        test(
            "bad_inputs_name_the_field_and_write_nothing",
            bad_inputs_name_the_field_and_write_nothing,
        ),
    ];
    libtest_mimic::run(&args, trials).exit();
}

/// A test that always runs (a panic fails it, as under the built-in harness).
fn test(name: &str, body: fn()) -> Trial {
    Trial::test(name, move || {
        body();
        Ok(())
    })
}

/// Whether a missing reader is a failure rather than an ignored test (CI sets GRANPILE_REQUIRE_READERS=1).
fn readers_required() -> bool {
    std::env::var("GRANPILE_REQUIRE_READERS").is_ok_and(|v| v == "1")
}

/// A test that needs `reader`: ignored, with the reason, when it cannot be imported, or failed when
/// GRANPILE_REQUIRE_READERS=1.
fn reader_test(name: &str, reader: Reader, body: fn()) -> Trial {
    Trial::ignorable_test(name, move || {
        if let Err(why) = reader.usable() {
            let what = format!(
                "needs {} in {} (pip install {}; CI installs it, see .ci/run)",
                reader.name(),
                python(),
                reader.packages()
            );
            return if readers_required() {
                Err(Failed::from(format!(
                    "GRANPILE_REQUIRE_READERS=1 but this test {what}:\n{why}"
                )))
            } else {
                Ok(Completion::ignored_with(format!(
                    "{what}; set GRANPILE_REQUIRE_READERS=1 to fail instead"
                )))
            };
        }
        body();
        Ok(Completion::Completed)
    })
}

/// The external readers.
#[derive(Clone, Copy)]
enum Reader {
    Meshio,
    Lammps,
}

impl Reader {
    fn name(self) -> &'static str {
        match self {
            Reader::Meshio => "Python meshio",
            Reader::Lammps => "the Python lammps package",
        }
    }

    fn packages(self) -> &'static str {
        match self {
            Reader::Meshio => "meshio",
            Reader::Lammps => "lammps mpich",
        }
    }

    /// Whether the reader can be imported (and LAMMPS started), probed once per run.
    fn usable(self) -> &'static Result<String, String> {
        static MESHIO: OnceLock<Result<String, String>> = OnceLock::new();
        static LAMMPS: OnceLock<Result<String, String>> = OnceLock::new();
        match self {
            Reader::Meshio => MESHIO.get_or_init(|| run_python("import meshio", &[])),
            Reader::Lammps => LAMMPS.get_or_init(|| run_python("new_lammps().close()", &[])),
        }
    }
}

/// The Python that runs the readers: `GRANPILE_PYTHON` if set, else `python3`.
fn python() -> String {
    std::env::var("GRANPILE_PYTHON")
        .ok()
        .filter(|p| !p.is_empty())
        .unwrap_or_else(|| "python3".into())
}

/// Loads `libmpi` from the Python prefix before LAMMPS needs it: the `mpich` wheel installs it under
/// `sys.prefix/lib` (the virtual environment's lib/), which the dynamic loader does not search.
const PRELUDE: &str = r#"
import sys, os, glob, ctypes, json
def preload_mpi():
    for lib in sorted(glob.glob(os.path.join(sys.prefix, "lib", "libmpi.so*"))):
        try:
            ctypes.CDLL(lib, mode=ctypes.RTLD_GLOBAL)
            return
        except OSError:
            pass
def new_lammps():
    import lammps
    args = ["-log", "none", "-screen", "none", "-nocite"]
    try:
        return lammps.lammps(cmdargs=args)
    except OSError:
        preload_mpi()
        return lammps.lammps(cmdargs=args)
def floats(a):
    return [repr(float(v)) for v in a]
"#;

fn run_python(script: &str, args: &[&str]) -> std::result::Result<String, String> {
    let python = python();
    let out = Command::new(&python)
        .arg("-c")
        .arg(format!("{PRELUDE}\n{script}"))
        .args(args)
        .output()
        .map_err(|e| format!("cannot run {python}: {e}"))?;
    if out.status.success() {
        Ok(String::from_utf8(out.stdout).unwrap())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).into_owned())
    }
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().parse().unwrap())
        .collect()
}

fn ints(v: &Value) -> Vec<i64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_i64().unwrap())
        .collect()
}

const MESHIO: &str = r#"
import meshio, numpy as np
m = meshio.read(sys.argv[1])
out = {"n": len(m.points), "points": floats(m.points.ravel()),
       "cells": [[c.type, len(c.data)] for c in m.cells]}
for k, v in m.point_data.items():
    out[k] = floats(v.ravel()) if v.dtype.kind == "f" else [int(x) for x in v.ravel()]
print(json.dumps(out))
"#;

fn check_vtk(name: &str) {
    let dir = tempfile::tempdir().unwrap();
    let g = pile::pile(true);
    let path = dir.path().join(name);
    export(&g, ExportFormat::Vtk, &path).unwrap();
    pile::keep(&path);
    let out = run_python(MESHIO, &[path.to_str().unwrap()])
        .unwrap_or_else(|e| panic!("meshio failed:\n{e}"));
    let v: Value = serde_json::from_str(&out).unwrap();
    let n = g.len();
    assert_eq!(v["n"].as_u64().unwrap() as usize, n);
    assert_eq!(v["cells"], serde_json::json!([["vertex", n]]));
    let p = f64s(&v["points"]);
    let radius = f64s(&v["radius"]);
    let vel = f64s(&v["velocity"]);
    let omega = f64s(&v["omega"]);
    let angle = f64s(&v["angle"]);
    let contacts = ints(&v["contacts"]);
    let id = ints(&v["id"]);
    let fixed = ints(&v["fixed"]);
    let counts = contact_counts(&g, &overlapping_pairs(&g));
    for k in 0..n {
        assert_eq!(
            [p[3 * k], p[3 * k + 1], p[3 * k + 2]],
            [g.x[k], g.y[k], 0.0]
        );
        assert_eq!(radius[k], g.radius[k]);
        assert_eq!(
            [vel[3 * k], vel[3 * k + 1], vel[3 * k + 2]],
            [g.vx[k], g.vy[k], 0.0]
        );
        assert_eq!(omega[k], g.omega[k]);
        assert_eq!(angle[k], g.angle[k]);
        assert_eq!(contacts[k], counts[k] as i64);
        assert_eq!(id[k], g.id[k] as i64);
        assert_eq!(fixed[k], i64::from(!g.is_free(k)));
    }
    assert!(
        counts.iter().any(|&c| c > 2),
        "the fixture has real contacts"
    );
}

/// The fixture pile with a deposition's masses: free diameters in [0.95, 1) but m = (d/1.05)², I = m d²/8
/// (MODEL §2 with the configured d_max = 1.05, which no grain present reaches).
fn deposited_pile() -> Grains {
    let src = pile::pile(true);
    let mut g = Grains::new();
    for s in 0..src.len() {
        let mut spec = src.spec(s);
        if !spec.fixed {
            let d = 0.95 + 0.05 * (0.618_033_988_75 * s as f64).fract();
            spec.radius = 0.5 * d;
            spec.mass = mass_for_diameter(d, 1.05);
        }
        assert!(g.push_with_id(src.id[s], &spec));
        g.angle[s] = src.angle[s];
    }
    assert!((0..g.n_free).all(|s| 2.0 * g.radius[s] < 1.0));
    g
}

/// The areal density the header of a LAMMPS data file gives for `set … density/disc`.
fn header_areal_density(text: &str) -> f64 {
    text.lines()
        .take_while(|l| !l.starts_with("Atoms"))
        .find_map(|l| l.split("density/disc ").nth(1))
        .and_then(|rest| rest.split_whitespace().next())
        .expect("a header line giving the density/disc value")
        .parse()
        .unwrap()
}

/// Reads the data file into LAMMPS and reports the atoms twice: as read (the density column) and after the
/// header's `set group all density/disc`. Each time one step of `fix nve/sphere disc` from rest under a unit
/// force and torque on every atom (no pair style: nothing else acts) measures the mass and the inertia LAMMPS
/// integrates with: after the first half kick v = (dt/2) F/m and ω = (dt/2) τ/I, and the second adds nothing.
const LAMMPS: &str = r#"
L = new_lammps()
L.commands_string("""
units lj
dimension 2
atom_style sphere
boundary f f p
read_data %s
fix move all nve/sphere disc
timestep %s
""" % (sys.argv[1], sys.argv[3]))
half_dt = 0.5 * float(sys.argv[3])
def atoms():
    n = L.extract_global("nlocal")
    ids = [int(i) for i in L.numpy.extract_atom("id")[:n]]
    order = sorted(range(n), key=lambda k: ids[k])
    pick = lambda name: L.numpy.extract_atom(name)[:n][order]
    out = {"id": sorted(ids), "type": [int(t) for t in pick("type")],
           "x": floats(pick("x").ravel()), "v": floats(pick("v").ravel()),
           "omega": floats(pick("omega").ravel()), "radius": floats(pick("radius")),
           "rmass": floats(pick("rmass"))}
    L.command("velocity all set 0 0 0")
    L.command("set group all omega 0 0 0")
    L.command("run 0")
    L.numpy.extract_atom("f")[:n, 0] = 1.0
    L.numpy.extract_atom("torque")[:n, 2] = 1.0
    L.command("run 1 pre no post no")
    out["mass_seen"] = floats(half_dt / pick("v")[:, 0])
    out["inertia_seen"] = floats(half_dt / pick("omega")[:, 2])
    return out
out = {"natoms": L.get_natoms(), "box": floats(L.extract_box()[0] + L.extract_box()[1]), "read": atoms()}
L.command("set group all density/disc %s" % sys.argv[2])
out["disc"] = atoms()
print(json.dumps(out))
"#;

/// Relative difference.
fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// In LAMMPS, every free grain of an exported pile has granpile's mass and inertia (to 1e-12), whether the
/// masses come from the density column or from the header's `set density/disc`; and positions, velocities,
/// ω, radii and types are read exactly.
fn lammps_masses_and_inertia_are_granpiles_in_lammps() {
    let dir = tempfile::tempdir().unwrap();
    let g = deposited_pile();
    let path = dir.path().join("pile.data");
    export(&g, ExportFormat::Lammps, &path).unwrap();
    pile::keep(&path);
    let text = std::fs::read_to_string(&path).unwrap();
    let areal = header_areal_density(&text);
    // A small step: the pile barely moves while the kicks are measured.
    let dt = 2f64.powi(-20);
    let out = run_python(
        LAMMPS,
        &[path.to_str().unwrap(), &areal.to_string(), &dt.to_string()],
    )
    .unwrap_or_else(|e| panic!("lammps failed:\n{e}"));
    let v: Value = serde_json::from_str(&out).unwrap();
    let n = g.len();
    assert_eq!(v["natoms"].as_u64().unwrap() as usize, n);

    // By id: LAMMPS ids are granpile ids + 1.
    let mut slots: Vec<usize> = (0..n).collect();
    slots.sort_by_key(|&s| g.id[s]);
    let pi = std::f64::consts::PI;
    for key in ["read", "disc"] {
        let a = &v[key];
        let ids = ints(&a["id"]);
        let types = ints(&a["type"]);
        let (x, vel, om) = (f64s(&a["x"]), f64s(&a["v"]), f64s(&a["omega"]));
        let (radius, rmass) = (f64s(&a["radius"]), f64s(&a["rmass"]));
        let (mass_seen, inertia_seen) = (f64s(&a["mass_seen"]), f64s(&a["inertia_seen"]));
        for (k, &s) in slots.iter().enumerate() {
            assert_eq!(ids[k], g.id[s] as i64 + 1);
            assert_eq!(types[k], if g.is_free(s) { 1 } else { 2 });
            assert_eq!(radius[k], g.radius[s]);
            if key == "read" {
                assert_eq!(
                    [x[3 * k], x[3 * k + 1], x[3 * k + 2]],
                    [g.x[s], g.y[s], 0.0]
                );
                assert_eq!(
                    [vel[3 * k], vel[3 * k + 1], vel[3 * k + 2]],
                    [g.vx[s], g.vy[s], 0.0]
                );
                assert_eq!(
                    [om[3 * k], om[3 * k + 1], om[3 * k + 2]],
                    [0.0, 0.0, g.omega[s]]
                );
            }
            if g.is_free(s) {
                let (m, i) = (1.0 / g.inv_mass[s], 1.0 / g.inv_inertia[s]);
                for (what, got, want) in [
                    ("rmass", rmass[k], m),
                    ("integrated mass", mass_seen[k], m),
                    ("integrated inertia", inertia_seen[k], i),
                ] {
                    assert!(
                        rel(got, want) < 1e-12,
                        "{key}: id {}: {what} {got}, granpile's {want} (relative {:e})",
                        ids[k],
                        rel(got, want)
                    );
                }
            } else {
                // A fixed grain gets the mass of a free disk of its size (it is frozen anyway).
                let want = areal * pi * g.radius[s].powi(2);
                assert!(rel(rmass[k], want) < 1e-12, "{key}: id {} mass", ids[k]);
            }
        }
    }
    // The box holds every disk.
    let b = f64s(&v["box"]);
    for s in 0..n {
        let r = g.radius[s];
        assert!(g.x[s] - r > b[0] && g.x[s] + r < b[3] && g.y[s] - r > b[1] && g.y[s] + r < b[4]);
    }
    assert_eq!((b[2], b[5]), (-0.5, 0.5));
}

/// Without LAMMPS: the density column gives each free grain its mass under the sphere formula, the header's
/// areal density is the grains' own m / (π r²), and every grain has its velocity line.
fn lammps_data_file_has_exact_masses_and_a_velocities_section() {
    let dir = tempfile::tempdir().unwrap();
    let g = deposited_pile();
    let path = dir.path().join("pile.data");
    export(&g, ExportFormat::Lammps, &path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let n = g.len();
    assert!(text.contains(&format!("\n{n} atoms\n")));
    assert!(text.contains("\n2 atom types\n") && text.contains("\n-0.5 0.5 zlo zhi\n"));
    let pi = std::f64::consts::PI;
    let areal = header_areal_density(&text);
    for s in 0..g.n_free {
        let own = 1.0 / (g.inv_mass[s] * pi * g.radius[s].powi(2));
        assert!(
            rel(areal, own) < 1e-14,
            "density/disc {areal}, grain {} has m/(π r²) = {own}",
            g.id[s]
        );
    }
    let section = |name: &str| -> Vec<Vec<String>> {
        let start = text
            .find(&format!("\n{name}"))
            .unwrap_or_else(|| panic!("no {name} section"));
        text[start..]
            .lines()
            .skip(3) // the newline before the title, the title, the blank line
            .take_while(|l| !l.trim().is_empty())
            .map(|l| {
                l.split('#')
                    .next()
                    .unwrap()
                    .split_whitespace()
                    .map(String::from)
                    .collect()
            })
            .collect()
    };
    let atoms = section("Atoms");
    let vels = section("Velocities");
    assert_eq!((atoms.len(), vels.len()), (n, n));
    for s in 0..n {
        let line = atoms
            .iter()
            .find(|a| a[0] == (g.id[s] + 1).to_string())
            .unwrap();
        let f = |k: usize| line[k].parse::<f64>().unwrap();
        assert_eq!(line[1], if g.is_free(s) { "1" } else { "2" });
        assert_eq!(
            (f(2), f(4), f(5), f(6)),
            (2.0 * g.radius[s], g.x[s], g.y[s], 0.0)
        );
        if g.is_free(s) {
            let m = 4.0 / 3.0 * pi * g.radius[s].powi(3) * f(3);
            assert!((m * g.inv_mass[s] - 1.0).abs() < 1e-14);
        }
        let v = vels
            .iter()
            .find(|a| a[0] == (g.id[s] + 1).to_string())
            .unwrap();
        let f = |k: usize| v[k].parse::<f64>().unwrap();
        assert_eq!(
            (f(1), f(2), f(3), f(4), f(5), f(6)),
            (g.vx[s], g.vy[s], 0.0, 0.0, 0.0, g.omega[s])
        );
    }
}

fn csv_has_a_header_and_exact_values() {
    let dir = tempfile::tempdir().unwrap();
    let g = pile::pile(true);
    let path = dir.path().join("pile.csv");
    export(&g, ExportFormat::Csv, &path).unwrap();
    pile::keep(&path);
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        header,
        ["id", "fixed", "x", "y", "radius", "vx", "vy", "omega", "angle", "contacts"]
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), g.len());
    let counts = contact_counts(&g, &overlapping_pairs(&g));
    for (s, row) in rows.iter().enumerate() {
        let f = |k: usize| row[k].parse::<f64>().unwrap();
        assert_eq!(row[0], g.id[s].to_string());
        assert_eq!(row[1], if g.is_free(s) { "0" } else { "1" });
        assert_eq!(
            [f(2), f(3), f(4), f(5), f(6), f(7), f(8)],
            [
                g.x[s],
                g.y[s],
                g.radius[s],
                g.vx[s],
                g.vy[s],
                g.omega[s],
                g.angle[s]
            ]
        );
        assert_eq!(row[9], counts[s].to_string());
    }
}

fn bad_inputs_name_the_field_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let g = pile::pile(true);
    let field = |e: Error| match e {
        Error::Input { field, .. } => field,
        other => panic!("expected an input error, got {other}"),
    };
    let p = dir.path().join("pile.vtp");
    assert_eq!(
        field(export(&g, ExportFormat::Vtk, &p).unwrap_err()),
        "--out"
    );
    let mut broken = g.clone();
    broken.radius[3] = 0.0;
    for fmt in [ExportFormat::Vtk, ExportFormat::Lammps, ExportFormat::Csv] {
        assert_eq!(
            field(export(&broken, fmt, &dir.path().join("x.out")).unwrap_err()),
            "state"
        );
    }
    let mut short = g.clone();
    short.vy.pop();
    assert_eq!(
        field(export(&short, ExportFormat::Csv, &dir.path().join("x.csv")).unwrap_err()),
        "state.vy"
    );
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    // An empty state is valid: a header and no rows.
    let p = dir.path().join("empty.csv");
    export(&Grains::new(), ExportFormat::Csv, &p).unwrap();
    assert_eq!(
        std::fs::read_to_string(Path::new(&p))
            .unwrap()
            .lines()
            .count(),
        1
    );
}
