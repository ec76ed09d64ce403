//! A little pile for the output tests: 30 unit disks stacked in five hexagonal rows on a substrate row of
//! 0.1 d disks spanning [-6, 6], optionally with an orifice (the substrate grains with |x| < 1 removed).

use granpile::state::{GrainSpec, Grains};

/// Substrate diameter (MODEL §2).
pub const D_S: f64 = 0.1;
/// Centre distance of neighbouring free grains: 0.002 d of overlap.
pub const PITCH: f64 = 0.998;
/// Height of the bottom row: overlaps the substrate disk below by 0.01 d.
pub const Y0: f64 = 0.54;

/// The pile; with `gap` the substrate grains k = -9..=9 (|x| < 1) are missing.
pub fn pile(gap: bool) -> Grains {
    let mut g = Grains::new();
    for k in -60_i32..=60 {
        if gap && k.abs() < 10 {
            continue;
        }
        g.push(&GrainSpec::at_rest(
            [k as f64 * D_S, 0.0],
            D_S / 2.0,
            0.0,
            true,
        ));
    }
    for row in 0..5_usize {
        let n = 8 - row;
        for k in 0..n {
            let x = (k as f64 - (n as f64 - 1.0) / 2.0) * PITCH;
            let y = Y0 + row as f64 * PITCH * 3f64.sqrt() / 2.0;
            let mut s = GrainSpec::at_rest([x, y], 0.5, 1.0, false);
            s.velocity = [0.01 * k as f64, -0.02 * row as f64];
            s.omega = 0.1 * (k as f64 - row as f64);
            let id = g.push(&s);
            let slot = g.slot(id).unwrap();
            g.angle[slot] = 0.3 * k as f64 + 1.0;
        }
    }
    g
}

/// Copies an output file to the folder GRANPILE_KEEP_OUTPUTS when set, to look at it.
#[allow(dead_code)]
pub fn keep(path: &std::path::Path) {
    if let Ok(dir) = std::env::var("GRANPILE_KEEP_OUTPUTS") {
        let dir = std::path::Path::new(&dir);
        std::fs::create_dir_all(dir).unwrap();
        std::fs::copy(path, dir.join(path.file_name().unwrap())).unwrap();
    }
}
