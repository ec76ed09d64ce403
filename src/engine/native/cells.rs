//! The native engine's cell list: a uniform grid of cells over the grains' bounding box, rebuilt at every
//! detection, and the Verlet pair search over it.
//!
//! Cells are at least as wide as the largest reach `r_i + r_j + skin` of any pair, so every candidate of a
//! grain lies in its own or one of the 8 neighbouring cells. Grains are binned by a counting sort (no hashing);
//! each cell's grains stay in ascending slot order.
//!
//! A stray grain far from the pile would blow up the bounding box and with it the number of cells; the cell
//! count is therefore capped relative to the number of grains, growing the cell size instead (the search stays
//! correct, only the candidates per cell grow).

use rayon::prelude::*;

use crate::engine::step;
use crate::engine::verlet::{Budgets, Note};
use crate::state::Grains;

/// Relative inflation of the cell size, so that rounding in the cell index never puts two grains closer than
/// their reach two cells apart.
const CELL_SLACK: f64 = 1e-6;

/// Smallest cell-count cap, so small scenes keep a fine grid.
pub(super) const MIN_CELL_CAP: usize = 4096;

/// Cells allowed per grain before the cell size grows.
pub(super) const CELLS_PER_GRAIN: usize = 8;

/// A binned snapshot of the grain positions. All buffers are retained between detections.
#[derive(Clone, Debug, Default)]
pub(super) struct CellList {
    /// `start[c]..start[c + 1]` is the range of cell `c` in `items`.
    start: Vec<u32>,
    /// Slots sorted by cell, ascending within a cell.
    items: Vec<u32>,
    /// Cell of each slot.
    cell: Vec<u32>,
    nx: usize,
    ny: usize,
    x0: f64,
    y0: f64,
    inv_cell: f64,
    /// Candidates of one grain, before sorting (serial scan).
    row: Vec<u32>,
    /// Reported (unlisted, within the search gap) pairs of a scan, with their squared centre distance.
    near: Vec<(u32, u32, f64)>,
}

impl CellList {
    /// Number of cells of the last binning.
    #[cfg(test)]
    pub(super) fn cells(&self) -> usize {
        self.nx * self.ny
    }

    /// Bins every grain into a grid of cells at least `min_cell` wide over their bounding box. With a `pool`
    /// (and enough free grains), the bounding box and each grain's cell are computed in chunks in parallel
    /// (a smallest or largest coordinate is the same in any order, up to the sign of a zero, which moves no
    /// grain to another cell); the counting sort stays serial.
    pub(super) fn bin(&mut self, g: &Grains, min_cell: f64, pool: Option<&rayon::ThreadPool>) {
        let n = g.len();
        // Boxes as [x_min, x_max, y_min, y_max].
        const EMPTY: [f64; 4] = [f64::MAX, f64::MIN, f64::MAX, f64::MIN];
        let merge = |a: [f64; 4], b: [f64; 4]| {
            [
                a[0].min(b[0]),
                a[1].max(b[1]),
                a[2].min(b[2]),
                a[3].max(b[3]),
            ]
        };
        // Non-finite positions (a blown-up grain) are left out of the box; they land in a border cell and
        // their distances compare false, so they never pair.
        let bounds = |range: std::ops::Range<usize>| {
            let finite = range
                .map(|s| (g.x[s], g.y[s]))
                .filter(|(x, y)| x.is_finite() && y.is_finite());
            finite.fold(EMPTY, |b, (x, y)| merge(b, [x, x, y, y]))
        };
        let pool = step::usable(pool, g.n_free);
        let [xmin, xmax, ymin, ymax] = match pool {
            None => bounds(0..n),
            Some(pool) => pool.install(|| {
                (0..n.div_ceil(SCAN_CHUNK))
                    .into_par_iter()
                    .map(|c| bounds(c * SCAN_CHUNK..((c + 1) * SCAN_CHUNK).min(n)))
                    .reduce(|| EMPTY, merge)
            }),
        };
        let (w, h) = (xmax - xmin, ymax - ymin);
        let mut cell = if min_cell.is_finite() && min_cell > 0.0 {
            min_cell * (1.0 + CELL_SLACK)
        } else {
            1.0
        };
        if xmin > xmax || !(w.is_finite() && h.is_finite()) {
            // No finite grain, or a box too large for f64: one cell (brute force, still correct).
            self.set_shape(0.0, 0.0, 0.0, 1, 1);
        } else {
            let cap = (CELLS_PER_GRAIN * n).max(MIN_CELL_CAP) as f64;
            let count = |c: f64| ((w / c).floor() + 1.0, (h / c).floor() + 1.0);
            let (mut fx, mut fy) = count(cell);
            while fx * fy > cap {
                cell *= 2.0;
                (fx, fy) = count(cell);
            }
            self.set_shape(xmin, ymin, 1.0 / cell, fx as usize, fy as usize);
        }

        let cells = self.nx * self.ny;
        self.start.clear();
        self.start.resize(cells + 1, 0);
        let mut of_slot = std::mem::take(&mut self.cell);
        of_slot.resize(n, 0);
        let this = &*self;
        let of = |(s, c): (usize, &mut u32)| *c = this.cell_of(g.x[s], g.y[s]) as u32;
        match pool {
            None => of_slot.iter_mut().enumerate().for_each(of),
            Some(pool) => pool.install(|| of_slot.par_iter_mut().enumerate().for_each(of)),
        }
        for &c in &of_slot {
            self.start[c as usize] += 1;
        }
        self.cell = of_slot;
        // Inclusive prefix sums give each cell's end; filling from the last slot down leaves `start[c]` at the
        // cell's beginning and each cell in ascending slot order.
        for c in 1..cells {
            self.start[c] += self.start[c - 1];
        }
        self.start[cells] = n as u32;
        self.items.resize(n, 0);
        for s in (0..n).rev() {
            let c = self.cell[s] as usize;
            self.start[c] -= 1;
            self.items[self.start[c] as usize] = s as u32;
        }
    }

    fn set_shape(&mut self, x0: f64, y0: f64, inv_cell: f64, nx: usize, ny: usize) {
        self.x0 = x0;
        self.y0 = y0;
        self.inv_cell = inv_cell;
        self.nx = nx.max(1);
        self.ny = ny.max(1);
    }

    /// Cell index of a point; points outside the box (or NaN) clamp to the border cells.
    #[inline(always)]
    fn cell_of(&self, x: f64, y: f64) -> usize {
        // `as usize` saturates: negative and NaN give 0.
        let cx = (((x - self.x0) * self.inv_cell) as usize).min(self.nx - 1);
        let cy = (((y - self.y0) * self.inv_cell) as usize).min(self.ny - 1);
        cx + cy * self.nx
    }

    /// Writes the Verlet list of the binned grains into `pi`, `pj` (cleared first): every slot pair `i < j`
    /// with `i` free (so never fixed–fixed, since fixed slots follow the free ones) and centre distance
    /// `< r_i + r_j + skin`, in ascending `(i, j)` order; reports the other such pairs closer than
    /// `r_i + r_j + search` (`search ≥ skin`, within the binning's cell size) to `budgets`, in ascending `i`.
    ///
    /// With a `pool` (and enough free grains, as for the integration loops), the free slots are scanned in
    /// chunks in parallel, each chunk also deciding what its reports do ([`Budgets::judge`]); the pairs are
    /// joined and the decisions applied in chunk order: the same list and the same sequence of budget updates
    /// as the serial scan's [`Budgets::note`] calls, so the same bits.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn pairs(
        &mut self,
        g: &Grains,
        skin: f64,
        search: f64,
        pi: &mut Vec<u32>,
        pj: &mut Vec<u32>,
        budgets: &mut Budgets,
        pool: Option<&rayon::ThreadPool>,
    ) {
        pi.clear();
        pj.clear();
        match step::usable(pool, g.n_free) {
            None => {
                let (mut near, mut row) = (
                    std::mem::take(&mut self.near),
                    std::mem::take(&mut self.row),
                );
                near.clear();
                self.scan(g, 0..g.n_free, skin, search, pi, pj, &mut near, &mut row);
                for &(i, j, d2) in &near {
                    budgets.note(g, i as usize, j as usize, d2.sqrt());
                }
                (self.near, self.row) = (near, row);
            }
            Some(pool) => {
                let this = &*self;
                let judge = &*budgets;
                let chunks: Vec<Scan> = pool.install(|| {
                    (0..g.n_free.div_ceil(SCAN_CHUNK))
                        .into_par_iter()
                        .map(|c| {
                            let range = c * SCAN_CHUNK..((c + 1) * SCAN_CHUNK).min(g.n_free);
                            let mut out = Scan::default();
                            let (mut near, mut row) = (Vec::new(), Vec::new());
                            this.scan(
                                g, range, skin, search, &mut out.i, &mut out.j, &mut near, &mut row,
                            );
                            // Decided here, applied below in chunk order: the serial scan's sequence.
                            let judged = near.iter().map(|&(i, j, d2)| {
                                judge.judge(g, i as usize, j as usize, d2.sqrt())
                            });
                            out.notes.extend(judged);
                            out
                        })
                        .collect()
                });
                join_in_parallel(pool, &chunks, pi, pj);
                for c in &chunks {
                    c.notes.iter().for_each(|&n| budgets.apply(n));
                }
            }
        }
    }

    /// The scan of [`Self::pairs`] over the free slots `range`: appends their listed pairs to `pi`, `pj` and
    /// their reported pairs (with the squared centre distance) to `near`: pairs in ascending `(i, j)`, reports
    /// in ascending `i`.
    #[allow(clippy::too_many_arguments)]
    fn scan(
        &self,
        g: &Grains,
        range: std::ops::Range<usize>,
        skin: f64,
        search: f64,
        pi: &mut Vec<u32>,
        pj: &mut Vec<u32>,
        near: &mut Vec<(u32, u32, f64)>,
        row: &mut Vec<u32>,
    ) {
        let nx = self.nx;
        for i in range {
            let c = self.cell[i] as usize;
            let (cx, cy) = (c % nx, c / nx);
            let (xa, xb) = (cx.saturating_sub(1), (cx + 1).min(nx - 1));
            let (xi, yi, ri) = (g.x[i], g.y[i], g.radius[i]);
            row.clear();
            for yy in cy.saturating_sub(1)..=(cy + 1).min(self.ny - 1) {
                // The three cells of a grid row are contiguous in `items`.
                let a = self.start[yy * nx + xa] as usize;
                let b = self.start[yy * nx + xb + 1] as usize;
                for &j in &self.items[a..b] {
                    let js = j as usize;
                    if js <= i {
                        continue;
                    }
                    let (dx, dy) = (g.x[js] - xi, g.y[js] - yi);
                    let d2 = dx * dx + dy * dy;
                    let rr = ri + g.radius[js];
                    let (reach, far) = (rr + skin, rr + search);
                    if d2 < reach * reach {
                        row.push(j);
                    } else if d2 < far * far {
                        near.push((i as u32, j, d2));
                    }
                }
            }
            row.sort_unstable();
            pi.extend(std::iter::repeat_n(i as u32, row.len()));
            pj.extend_from_slice(row);
        }
    }
}

/// Free slots per chunk of the parallel scan.
const SCAN_CHUNK: usize = if cfg!(test) { 16 } else { 4096 };

/// One chunk's part of the parallel scan: its pairs, and what its reported pairs do to the budgets.
#[derive(Default)]
struct Scan {
    i: Vec<u32>,
    j: Vec<u32>,
    notes: Vec<Note>,
}

/// The chunks' pairs, in chunk order, into the (empty) `pi`, `pj`, each chunk copied by a task of its own.
fn join_in_parallel(
    pool: &rayon::ThreadPool,
    chunks: &[Scan],
    pi: &mut Vec<u32>,
    pj: &mut Vec<u32>,
) {
    let total = chunks.iter().map(|c| c.i.len()).sum();
    pi.resize(total, 0);
    pj.resize(total, 0);
    let mut parts = Vec::with_capacity(chunks.len());
    let (mut rest_i, mut rest_j) = (&mut pi[..], &mut pj[..]);
    for c in chunks {
        let (a, tail_i) = rest_i.split_at_mut(c.i.len());
        let (b, tail_j) = rest_j.split_at_mut(c.j.len());
        (rest_i, rest_j) = (tail_i, tail_j);
        parts.push((a, b, c));
    }
    pool.install(|| {
        parts.into_par_iter().for_each(|(a, b, c)| {
            a.copy_from_slice(&c.i);
            b.copy_from_slice(&c.j);
        });
    });
}
