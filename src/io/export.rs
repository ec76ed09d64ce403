//! Export of a grain state for other tools: ParaView (VTK), LAMMPS (`read_data`) and spreadsheets (CSV).
//!
//! Every format carries, per grain: id, fixed flag, position, radius, velocity, angular velocity and the number
//! of contacts. Contacts are found geometrically from the state alone ([`overlapping_pairs`]): any pair whose
//! disks overlap (δ > 0), never a fixed–fixed pair (MODEL §2), so a state file is enough, no engine is needed.
//! Numbers are written in Rust's shortest round-trip form, so a reader gets back the exact f64.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

use crate::error::{Error, Result};
use crate::io::fsio::atomic_write;
use crate::state::Grains;

/// Output format of [`export`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    /// VTK for ParaView: legacy ASCII `.vtk`, or XML `.vtu` when the path ends in `.vtu`; an unstructured
    /// grid of vertex cells with point data (radius, velocity, omega, contacts, id, fixed).
    Vtk,
    /// LAMMPS data file for `read_data` with `atom_style sphere` (2D: z = 0).
    Lammps,
    /// Comma-separated values with a header line.
    Csv,
}

/// A pair of grains (slots, `i < j`) whose disks overlap by `overlap` = R_i + R_j − D > 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Overlap {
    /// Lower slot.
    pub i: usize,
    /// Higher slot.
    pub j: usize,
    /// δ = R_i + R_j − D (MODEL §3), positive.
    pub overlap: f64,
}

/// Checks that a state can be drawn or exported: one entry per grain in every column, finite positions and
/// velocities, positive finite radii. Names the offending column, or the grain by id.
pub fn validate(grains: &Grains) -> Result<()> {
    let n = grains.len();
    for (name, column) in grains.columns() {
        let len = column.len();
        if len != n {
            return Err(Error::input(
                format!("state.{name}"),
                format!(
                    "has {len} entries but the state has {n} grains; the state file is damaged"
                ),
            ));
        }
    }
    if grains.n_free > n {
        return Err(Error::input(
            "state.n_free",
            format!(
                "is {} but the state has only {n} grains; the state file is damaged",
                grains.n_free
            ),
        ));
    }
    for s in 0..n {
        let finite = [
            grains.x[s],
            grains.y[s],
            grains.vx[s],
            grains.vy[s],
            grains.omega[s],
            grains.angle[s],
        ]
        .iter()
        .all(|v| v.is_finite());
        let r = grains.radius[s];
        if !(finite && r.is_finite() && r > 0.0) {
            return Err(Error::input(
                "state",
                format!(
                    "grain id {} has a non-finite position, velocity or angle, or a radius that is not positive \
                     (radius {r}); the run that wrote this state diverged: reduce dt",
                    grains.id[s]
                ),
            ));
        }
    }
    Ok(())
}

/// All overlapping pairs, found with a cell grid of cell size 2 R_max (so only the 3×3 neighbouring cells can
/// hold a partner), in canonical order (ascending `(i, j)`, `i < j`). Fixed–fixed pairs are left out.
/// The state must have passed [`validate`].
pub fn overlapping_pairs(grains: &Grains) -> Vec<Overlap> {
    let n = grains.len();
    let r_max = grains.radius.iter().cloned().fold(0.0_f64, f64::max);
    if n < 2 || r_max <= 0.0 {
        return Vec::new();
    }
    let h = 2.0 * r_max;
    let cell = |s: usize| -> (i64, i64) {
        // Saturating casts: a grain far away only lands in an extreme cell.
        (
            (grains.x[s] / h).floor() as i64,
            (grains.y[s] / h).floor() as i64,
        )
    };
    let mut cells: HashMap<(i64, i64), Vec<usize>> = HashMap::with_capacity(n);
    for s in 0..n {
        cells.entry(cell(s)).or_default().push(s);
    }
    let mut pairs = Vec::new();
    for i in 0..n {
        let (cx, cy) = cell(i);
        for dx in -1..=1_i64 {
            for dy in -1..=1_i64 {
                let key = (cx.saturating_add(dx), cy.saturating_add(dy));
                let Some(members) = cells.get(&key) else {
                    continue;
                };
                for &j in members {
                    if j <= i || (!grains.is_free(i) && !grains.is_free(j)) {
                        continue;
                    }
                    let (ex, ey) = (grains.x[j] - grains.x[i], grains.y[j] - grains.y[i]);
                    let overlap = grains.radius[i] + grains.radius[j] - (ex * ex + ey * ey).sqrt();
                    if overlap > 0.0 {
                        pairs.push(Overlap { i, j, overlap });
                    }
                }
            }
        }
    }
    pairs.sort_by_key(|p| (p.i, p.j));
    pairs
}

/// Number of geometric contacts of each grain (by slot).
pub fn contact_counts(grains: &Grains, pairs: &[Overlap]) -> Vec<u32> {
    let mut c = vec![0_u32; grains.len()];
    for p in pairs {
        c[p.i] += 1;
        c[p.j] += 1;
    }
    c
}

/// Sum over each grain's contacts of the elastic normal force k_n δ (MODEL §3.1, f_el), by slot.
pub fn elastic_force_sums(grains: &Grains, pairs: &[Overlap], k_n: f64) -> Vec<f64> {
    let mut f = vec![0.0; grains.len()];
    for p in pairs {
        f[p.i] += k_n * p.overlap;
        f[p.j] += k_n * p.overlap;
    }
    f
}

/// Writes `grains` in `format` to `path` atomically.
///
/// With [`ExportFormat::Vtk`] the extension chooses the flavour: `.vtu` gives XML, anything else legacy ASCII
/// (`.vtp`, which ParaView would open with the PolyData reader, is refused).
pub fn export(grains: &Grains, format: ExportFormat, path: &Path) -> Result<()> {
    validate(grains)?;
    let counts = contact_counts(grains, &overlapping_pairs(grains));
    let text = match format {
        ExportFormat::Vtk => match extension(path).as_deref() {
            Some("vtu") => vtu(grains, &counts),
            Some("vtp") => {
                return Err(Error::input(
                    "--out",
                    "VTK export writes legacy `.vtk` or XML unstructured grid `.vtu`, not PolyData `.vtp`; \
                     rename the output to .vtk or .vtu",
                ))
            }
            _ => vtk_legacy(grains, &counts),
        },
        ExportFormat::Lammps => lammps_data(grains, &counts),
        ExportFormat::Csv => csv(grains, &counts),
    };
    atomic_write(path, text.as_bytes())
}

/// The XML `.vtu` text of `grains` (what [`export`] writes for a `.vtu` path), for the frames of a series.
/// The state must have passed [`validate`].
pub fn vtu_text(grains: &Grains) -> String {
    vtu(grains, &contact_counts(grains, &overlapping_pairs(grains)))
}

/// Writes a ParaView collection (`.pvd`) of a time series atomically: one `DataSet` per `(time, file)`, the
/// file named relative to the collection's folder. ParaView opens it as one source whose time steps are the
/// frames (File > Open, then Play).
pub fn write_pvd(path: &Path, frames: &[(f64, String)]) -> Result<()> {
    let mut s = String::with_capacity(80 * frames.len() + 256);
    s.push_str(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n\
         <Collection>\n",
    );
    for (t, file) in frames {
        let file = file
            .replace('&', "&amp;")
            .replace('"', "&quot;")
            .replace('<', "&lt;");
        let _ = writeln!(
            s,
            "<DataSet timestep=\"{}\" group=\"\" part=\"0\" file=\"{file}\"/>",
            num(*t)
        );
    }
    s.push_str("</Collection>\n</VTKFile>\n");
    atomic_write(path, s.as_bytes())
}

/// Lower-case extension of `path`.
pub(crate) fn extension(path: &Path) -> Option<String> {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
}

/// Shortest round-trip text of `v`, in exponent form outside [1e-5, 1e16) so huge or tiny values stay short
/// (every reader here parses both forms).
fn num(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        // No "-0": the sign of a zero carries nothing here.
        "0".into()
    } else if (1e-5..1e16).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

fn vtk_legacy(g: &Grains, counts: &[u32]) -> String {
    let n = g.len();
    let mut s = String::with_capacity(200 * n + 512);
    // Version 4.2 layout of CELLS (count-prefixed connectivity), read by ParaView and meshio alike.
    s.push_str("# vtk DataFile Version 4.2\n");
    let _ = writeln!(
        s,
        "granpile grains: {n} ({} free, {} fixed)",
        g.n_free,
        n - g.n_free
    );
    s.push_str("ASCII\nDATASET UNSTRUCTURED_GRID\n");
    let _ = writeln!(s, "POINTS {n} double");
    for k in 0..n {
        let _ = writeln!(s, "{} {} 0", num(g.x[k]), num(g.y[k]));
    }
    // One vertex cell per grain, so ParaView shows points (use the Point Gaussian representation scaled by
    // `radius` to see disks).
    let _ = writeln!(s, "CELLS {n} {}", 2 * n);
    for k in 0..n {
        let _ = writeln!(s, "1 {k}");
    }
    let _ = writeln!(s, "CELL_TYPES {n}");
    for _ in 0..n {
        s.push_str("1\n");
    }
    let _ = writeln!(s, "POINT_DATA {n}");
    let mut scalars = |name: &str, ty: &str, vals: &mut dyn Iterator<Item = String>| {
        let _ = writeln!(s, "SCALARS {name} {ty} 1\nLOOKUP_TABLE default");
        for v in vals {
            s.push_str(&v);
            s.push('\n');
        }
    };
    scalars("radius", "double", &mut g.radius.iter().map(|&v| num(v)));
    scalars("omega", "double", &mut g.omega.iter().map(|&v| num(v)));
    scalars("angle", "double", &mut g.angle.iter().map(|&v| num(v)));
    scalars("contacts", "int", &mut counts.iter().map(|c| c.to_string()));
    scalars(
        "id",
        "unsigned_int",
        &mut g.id.iter().map(|c| c.to_string()),
    );
    scalars(
        "fixed",
        "unsigned_char",
        &mut (0..n).map(|k| u8::from(!g.is_free(k)).to_string()),
    );
    s.push_str("VECTORS velocity double\n");
    for k in 0..n {
        let _ = writeln!(s, "{} {} 0", num(g.vx[k]), num(g.vy[k]));
    }
    s
}

fn vtu(g: &Grains, counts: &[u32]) -> String {
    let n = g.len();
    let mut s = String::with_capacity(200 * n + 1024);
    s.push_str(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" \
         header_type=\"UInt64\">\n<UnstructuredGrid>\n",
    );
    let _ = writeln!(s, "<Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">");
    let array = |s: &mut String,
                 ty: &str,
                 name: &str,
                 comps: usize,
                 vals: &mut dyn Iterator<Item = String>| {
        let _ = write!(s, "<DataArray type=\"{ty}\"");
        if !name.is_empty() {
            let _ = write!(s, " Name=\"{name}\"");
        }
        let _ = writeln!(s, " NumberOfComponents=\"{comps}\" format=\"ascii\">");
        for v in vals {
            s.push_str(&v);
            s.push('\n');
        }
        s.push_str("</DataArray>\n");
    };
    s.push_str("<Points>\n");
    array(
        &mut s,
        "Float64",
        "",
        3,
        &mut (0..n).map(|k| format!("{} {} 0", num(g.x[k]), num(g.y[k]))),
    );
    s.push_str("</Points>\n<Cells>\n");
    array(
        &mut s,
        "Int64",
        "connectivity",
        1,
        &mut (0..n).map(|k| k.to_string()),
    );
    array(
        &mut s,
        "Int64",
        "offsets",
        1,
        &mut (1..=n).map(|k| k.to_string()),
    );
    array(
        &mut s,
        "UInt8",
        "types",
        1,
        &mut (0..n).map(|_| "1".to_string()),
    );
    s.push_str("</Cells>\n<PointData Scalars=\"radius\" Vectors=\"velocity\">\n");
    array(
        &mut s,
        "Float64",
        "radius",
        1,
        &mut g.radius.iter().map(|&v| num(v)),
    );
    array(
        &mut s,
        "Float64",
        "velocity",
        3,
        &mut (0..n).map(|k| format!("{} {} 0", num(g.vx[k]), num(g.vy[k]))),
    );
    array(
        &mut s,
        "Float64",
        "omega",
        1,
        &mut g.omega.iter().map(|&v| num(v)),
    );
    array(
        &mut s,
        "Float64",
        "angle",
        1,
        &mut g.angle.iter().map(|&v| num(v)),
    );
    array(
        &mut s,
        "Int32",
        "contacts",
        1,
        &mut counts.iter().map(|c| c.to_string()),
    );
    array(
        &mut s,
        "UInt32",
        "id",
        1,
        &mut g.id.iter().map(|c| c.to_string()),
    );
    array(
        &mut s,
        "UInt8",
        "fixed",
        1,
        &mut (0..n).map(|k| u8::from(!g.is_free(k)).to_string()),
    );
    s.push_str("</PointData>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n");
    s
}

/// The areal density m / (π r²) of the free grains, read off the grains themselves: MODEL §2 gives every
/// grain one density, 4/(π d_max²) with the *configured* d_max, which no grain present need reach (a
/// deposition's grains are all below its d_max = 1.05), so it cannot be rebuilt from the diameters. `Err`
/// holds the extremes when the free grains do not share one (to 1e-12, as a state built by hand may not);
/// with no free grain, that of unit-diameter grains of mass 1.
fn areal_density(g: &Grains) -> std::result::Result<f64, (f64, f64)> {
    let density =
        |k: usize| 1.0 / (g.inv_mass[k] * std::f64::consts::PI * g.radius[k] * g.radius[k]);
    // The largest grain's, whose rounding is as good as any other's.
    let Some(largest) = (0..g.n_free).max_by(|&a, &b| g.radius[a].total_cmp(&g.radius[b])) else {
        return Ok(4.0 / std::f64::consts::PI);
    };
    let (lo, hi) = (0..g.n_free)
        .map(density)
        .fold((f64::INFINITY, 0.0_f64), |(lo, hi), d| {
            (lo.min(d), hi.max(d))
        });
    if hi - lo <= 1e-12 * hi {
        Ok(density(largest))
    } else {
        Err((lo, hi))
    }
}

fn lammps_data(g: &Grains, counts: &[u32]) -> String {
    let n = g.len();
    let areal = areal_density(g);
    // Fixed grains are frozen; they get the mass of a free disk of their size.
    let fixed_density = areal.unwrap_or_else(|(_, hi)| hi);
    // Box: bounding box of the disks plus a margin of one largest diameter (LAMMPS drops atoms outside it).
    let r_max = g.radius.iter().cloned().fold(0.0_f64, f64::max);
    let margin = 2.0 * r_max.max(0.5);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for k in 0..n {
        x0 = x0.min(g.x[k] - g.radius[k]);
        x1 = x1.max(g.x[k] + g.radius[k]);
        y0 = y0.min(g.y[k] - g.radius[k]);
        y1 = y1.max(g.y[k] + g.radius[k]);
    }
    if n == 0 {
        (x0, x1, y0, y1) = (0.0, 0.0, 0.0, 0.0);
    }
    let mut s = String::with_capacity(120 * n + 1024);
    let _ = writeln!(
        s,
        "granpile grains for LAMMPS read_data (dimension 2, atom_style sphere, units lj)\n"
    );
    s.push_str(
        "# Atom ids are granpile ids + 1 (LAMMPS ids start at 1). Type 1: free grains, type 2: fixed\n\
         # (substrate) grains, to be frozen (fix freeze or exclude from the integrator).\n\
         # Masses: the density column is the 3D density that gives each free disk its granpile mass m under\n\
         # LAMMPS's sphere mass 4/3 pi r^3 rho (which read_data uses in 2D too): rho = m / (4/3 pi r^3).\n\
         # Inertia: granpile's disks have I = m r^2 / 2, which fix nve/sphere integrates with its `disc`\n\
         # keyword (without it, the 2/5 m r^2 of a sphere).\n",
    );
    match areal {
        Ok(rho2) => {
            let _ = writeln!(
                s,
                "# All free grains share the areal density m / (pi r^2) = {}; it gives the same masses (and\n\
                 # grains added later theirs) with   set group all density/disc {}",
                num(rho2),
                num(rho2)
            );
        }
        Err((lo, hi)) => {
            let _ = writeln!(
                s,
                "# The free grains have areal densities m / (pi r^2) from {} to {}: no density/disc value\n\
                 # gives their masses; keep the density column.",
                num(lo),
                num(hi)
            );
        }
    }
    s.push_str(
        "# Column 'contacts' is not a LAMMPS field; geometric contact counts are in the comment of each line.\n\n",
    );
    let _ = writeln!(s, "{n} atoms\n2 atom types\n");
    let _ = writeln!(s, "{} {} xlo xhi", num(x0 - margin), num(x1 + margin));
    let _ = writeln!(s, "{} {} ylo yhi", num(y0 - margin), num(y1 + margin));
    s.push_str("-0.5 0.5 zlo zhi\n\nAtoms # sphere\n\n");
    for (k, &count) in counts.iter().enumerate() {
        let r = g.radius[k];
        let m = if g.is_free(k) {
            1.0 / g.inv_mass[k]
        } else {
            fixed_density * std::f64::consts::PI * r * r
        };
        let rho3 = m / (4.0 / 3.0 * std::f64::consts::PI * r * r * r);
        let _ = writeln!(
            s,
            "{} {} {} {} {} {} 0 # contacts {}",
            g.id[k] as u64 + 1,
            if g.is_free(k) { 1 } else { 2 },
            num(2.0 * r),
            num(rho3),
            num(g.x[k]),
            num(g.y[k]),
            count
        );
    }
    // Velocities for atom_style sphere: id vx vy vz wx wy wz (the 2D angular velocity is wz).
    s.push_str("\nVelocities\n\n");
    for k in 0..n {
        let _ = writeln!(
            s,
            "{} {} {} 0 0 0 {}",
            g.id[k] as u64 + 1,
            num(g.vx[k]),
            num(g.vy[k]),
            num(g.omega[k])
        );
    }
    s
}

fn csv(g: &Grains, counts: &[u32]) -> String {
    let n = g.len();
    let mut s = String::with_capacity(120 * n + 128);
    s.push_str("id,fixed,x,y,radius,vx,vy,omega,angle,contacts\n");
    for (k, &count) in counts.iter().enumerate() {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{}",
            g.id[k],
            u8::from(!g.is_free(k)),
            num(g.x[k]),
            num(g.y[k]),
            num(g.radius[k]),
            num(g.vx[k]),
            num(g.vy[k]),
            num(g.omega[k]),
            num(g.angle[k]),
            count
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::state::GrainSpec;

    #[test]
    fn pairs_skip_fixed_fixed_and_touching_without_overlap() {
        let mut g = Grains::new();
        g.push(&GrainSpec::at_rest([0.0, 0.0], 0.05, 0.0, true));
        g.push(&GrainSpec::at_rest([0.09, 0.0], 0.05, 0.0, true)); // overlaps the first: fixed–fixed, ignored
        g.push(&GrainSpec::at_rest([0.0, 0.5], 0.5, 1.0, false)); // overlaps both fixed by 0.05 and 0.04..
        g.push(&GrainSpec::at_rest([1.0, 0.5], 0.5, 1.0, false)); // touches grain 2 exactly: D = 1
        let pairs = overlapping_pairs(&g);
        let free = g.slot(2).unwrap();
        assert_eq!(pairs.len(), 2);
        assert!(pairs.iter().all(|p| p.i == free || p.j == free));
        let c = contact_counts(&g, &pairs);
        assert_eq!(c[free], 2);
        assert_eq!(c[g.slot(3).unwrap()], 0);
        let f = elastic_force_sums(&g, &pairs, 1000.0);
        let d1 = 0.55 - 0.5;
        let d2 = 0.55 - (0.09f64 * 0.09 + 0.25).sqrt();
        assert!((f[free] - 1000.0 * (d1 + d2)).abs() < 1e-9);
    }

    #[test]
    fn numbers_round_trip() {
        for v in [0.0, -1.5, 1e-7, 3.0e20, 0.1 + 0.2, -2.5e-300] {
            assert_eq!(num(v).parse::<f64>().unwrap(), v);
        }
    }
}
