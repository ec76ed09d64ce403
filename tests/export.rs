//! Export formats, read back by the tools they are for: VTK by Python `meshio`, the LAMMPS data file by the
//! `lammps` Python package (`read_data`), CSV here. The reader tests skip loudly when python3 or the package
//! cannot be imported, unless GRANPILE_REQUIRE_READERS=1, where they fail (CI sets it).
//! Set GRANPILE_KEEP_OUTPUTS=DIR to keep the files. Floats travel from Python as `repr` strings, so every value is compared exactly.

#[path = "common/outputs_pile.rs"]
mod pile;

use std::path::Path;
use std::process::Command;

use granpile::error::Error;
use granpile::io::export::{contact_counts, export, overlapping_pairs, ExportFormat};
use granpile::state::Grains;
use serde_json::Value;

/// Loads `libmpi` from the Python prefix before LAMMPS needs it: the `mpich` wheel installs it under
/// `sys.prefix/lib`, which the dynamic loader does not search.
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
    let out = Command::new("python3")
        .arg("-c")
        .arg(format!("{PRELUDE}\n{script}"))
        .args(args)
        .output()
        .map_err(|e| format!("cannot run python3: {e}"))?;
    if out.status.success() {
        Ok(String::from_utf8(out.stdout).unwrap())
    } else {
        Err(String::from_utf8_lossy(&out.stderr).into_owned())
    }
}

/// Whether the reader can be used; when it cannot, skips loudly or, with GRANPILE_REQUIRE_READERS=1, fails.
fn reader_available(what: &str, probe: &str) -> bool {
    match run_python(probe, &[]) {
        Ok(_) => true,
        Err(e) => {
            assert!(
                !pile::readers_required(),
                "GRANPILE_REQUIRE_READERS=1 but {what} is not usable (pip install meshio lammps mpich):\n{e}"
            );
            eprintln!(
                "\n*** SKIPPED: {what} is not usable, so this file was not checked by a real reader \
                 (pip install meshio lammps mpich; set GRANPILE_REQUIRE_READERS=1 to make this fatal):\n{e}"
            );
            false
        }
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
    if !reader_available("Python meshio", "import meshio") {
        return;
    }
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

#[test]
fn legacy_vtk_reads_back_in_meshio() {
    check_vtk("pile.vtk");
}

#[test]
fn xml_vtu_reads_back_in_meshio() {
    check_vtk("pile.vtu");
}

const LAMMPS: &str = r#"
L = new_lammps()
L.commands_string("""
units lj
dimension 2
atom_style sphere
boundary f f p
read_data %s
""" % sys.argv[1])
def atoms():
    n = L.extract_global("nlocal")
    ids = [int(i) for i in L.numpy.extract_atom("id")[:n]]
    order = sorted(range(n), key=lambda k: ids[k])
    pick = lambda name: L.numpy.extract_atom(name)[:n][order]
    return {"id": sorted(ids), "type": [int(t) for t in pick("type")],
            "x": floats(pick("x").ravel()), "v": floats(pick("v").ravel()),
            "omega": floats(pick("omega").ravel()), "radius": floats(pick("radius")),
            "rmass": floats(pick("rmass"))}
out = {"natoms": L.get_natoms(), "box": floats(L.extract_box()[0] + L.extract_box()[1]), "read": atoms()}
L.command("set group all density/disc %s" % sys.argv[2])
out["disc"] = atoms()
print(json.dumps(out))
"#;

#[test]
fn lammps_data_file_reads_back_in_lammps() {
    let probe = "new_lammps().close()";
    if !reader_available("the Python lammps package", probe) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let g = pile::pile(true);
    let path = dir.path().join("pile.data");
    export(&g, ExportFormat::Lammps, &path).unwrap();
    pile::keep(&path);
    // The areal density the file's comment tells to restore with `set density/disc`.
    let text = std::fs::read_to_string(&path).unwrap();
    let rho2 = text
        .lines()
        .find_map(|l| l.split("density/disc ").nth(1))
        .and_then(|rest| rest.split_whitespace().next())
        .expect("a comment giving the density/disc value");
    let out = run_python(LAMMPS, &[path.to_str().unwrap(), rho2])
        .unwrap_or_else(|e| panic!("lammps failed:\n{e}"));
    let v: Value = serde_json::from_str(&out).unwrap();
    let n = g.len();
    assert_eq!(v["natoms"].as_u64().unwrap() as usize, n);

    // By id: LAMMPS ids are granpile ids + 1.
    let mut slots: Vec<usize> = (0..n).collect();
    slots.sort_by_key(|&s| g.id[s]);
    let pi = std::f64::consts::PI;
    // Areal density of the free grains: m / (π r²) = 4 / (π d_max²), d_max = 1 in the fixture.
    let areal: f64 = rho2.parse().unwrap();
    assert!((areal - 4.0 / pi).abs() < 1e-15);
    for key in ["read", "disc"] {
        let a = &v[key];
        let ids = ints(&a["id"]);
        let types = ints(&a["type"]);
        let (x, vel, om) = (f64s(&a["x"]), f64s(&a["v"]), f64s(&a["omega"]));
        let (radius, rmass) = (f64s(&a["radius"]), f64s(&a["rmass"]));
        for (k, &s) in slots.iter().enumerate() {
            assert_eq!(ids[k], g.id[s] as i64 + 1);
            assert_eq!(types[k], if g.is_free(s) { 1 } else { 2 });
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
            assert_eq!(radius[k], g.radius[s]);
            // Free grains get their granpile mass, as a sphere (4/3 π r³ ρ) and, after `set density/disc`,
            // as a disc (π r² ρ₂); a few ulps apart from LAMMPS's own arithmetic.
            let want = if g.is_free(s) {
                1.0 / g.inv_mass[s]
            } else {
                areal * pi * g.radius[s].powi(2) // fixed: the mass of a free disk of its size
            };
            let rel = (rmass[k] - want).abs() / want;
            assert!(
                rel < 1e-13,
                "{key}: id {} mass {} vs {want}",
                ids[k],
                rmass[k]
            );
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

#[test]
fn lammps_data_file_has_disc_masses_and_a_velocities_section() {
    let dir = tempfile::tempdir().unwrap();
    let g = pile::pile(true);
    let path = dir.path().join("pile.data");
    export(&g, ExportFormat::Lammps, &path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let n = g.len();
    assert!(text.contains(&format!("\n{n} atoms\n")));
    assert!(text.contains("\n2 atom types\n") && text.contains("\n-0.5 0.5 zlo zhi\n"));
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
            let m = 4.0 / 3.0 * std::f64::consts::PI * g.radius[s].powi(3) * f(3);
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

#[test]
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

#[test]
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
