//! The Verlet pair list as structure of arrays in canonical order, and the carrying of contact history from
//! one list to the next.
//!
//! Pairs are sorted by `(i, j)` (slots, `i < j`), so the force loop adds the same numbers in the same order
//! however and whenever the list was built. Two sorted lists are matched by a linear merge: no hashing.

use granpile_hooks::Real;

/// Pair list: slot pairs, whether each touched at the last force evaluation, and its history
/// (`stride` values per pair, zero unless touching).
#[derive(Clone, Debug, Default)]
pub(super) struct PairList<F> {
    /// Lower slot of each pair.
    pub(super) i: Vec<u32>,
    /// Higher slot of each pair.
    pub(super) j: Vec<u32>,
    /// The pair touched at the last force evaluation (its history is live).
    pub(super) touching: Vec<bool>,
    /// History, `stride` values per pair.
    pub(super) history: Vec<F>,
    /// History values per pair.
    pub(super) stride: usize,
}

/// Sort key of a slot pair.
#[inline(always)]
fn key(i: u32, j: u32) -> u64 {
    (u64::from(i) << 32) | u64::from(j)
}

impl<F: Real> PairList<F> {
    /// An empty list with `stride` history values per pair.
    pub(super) fn new(stride: usize) -> Self {
        Self {
            stride,
            ..Default::default()
        }
    }

    /// Number of pairs.
    pub(super) fn len(&self) -> usize {
        self.i.len()
    }

    /// Drops every pair (capacity is kept).
    pub(super) fn clear(&mut self) {
        self.i.clear();
        self.j.clear();
        self.touching.clear();
        self.history.clear();
    }

    /// History of pair `k`.
    pub(super) fn history(&self, k: usize) -> &[F] {
        &self.history[k * self.stride..(k + 1) * self.stride]
    }

    /// Once `i`, `j` hold a freshly built sorted list: takes the touching flag and history of every pair that
    /// also touches in `src` (sorted likewise); all other pairs start fresh (not touching, zero history).
    pub(super) fn adopt(&mut self, src: &PairList<F>) {
        let (n, s) = (self.len(), self.stride);
        debug_assert_eq!(s, src.stride);
        self.touching.clear();
        self.touching.resize(n, false);
        self.history.clear();
        self.history.resize(n * s, F::zero());
        let mut k = 0;
        for a in 0..src.len() {
            if !src.touching[a] {
                continue;
            }
            let want = key(src.i[a], src.j[a]);
            while k < n && key(self.i[k], self.j[k]) < want {
                k += 1;
            }
            if k == n {
                break;
            }
            if key(self.i[k], self.j[k]) == want {
                self.touching[k] = true;
                self.history[k * s..(k + 1) * s].copy_from_slice(src.history(a));
            }
            // A touching pair missing from the new list has moved beyond its reach + skin in one step: it does
            // not touch now, and its history would be dropped at this evaluation anyway.
        }
    }

    /// Appends a touching pair with its history (building a source list for [`Self::adopt`]).
    #[cold]
    pub(super) fn push_contact(&mut self, i: u32, j: u32, history: &[F]) {
        debug_assert!(i < j);
        self.i.push(i);
        self.j.push(j);
        self.touching.push(true);
        let s = self.stride;
        let at = self.history.len();
        self.history.resize(at + s, F::zero());
        let m = s.min(history.len());
        self.history[at..at + m].copy_from_slice(&history[..m]);
    }

    /// Sorts by `(i, j)` and keeps the first of duplicate pairs (for lists built in arbitrary order).
    #[cold]
    pub(super) fn sort_dedup(&mut self) {
        let s = self.stride;
        let mut order: Vec<usize> = (0..self.len()).collect();
        // Stable, so the first of duplicates stays first.
        order.sort_by_key(|&k| key(self.i[k], self.j[k]));
        order.dedup_by_key(|k| key(self.i[*k], self.j[*k]));
        let mut out = PairList::new(s);
        for &k in &order {
            out.i.push(self.i[k]);
            out.j.push(self.j[k]);
            out.touching.push(self.touching[k]);
            out.history.extend_from_slice(self.history(k));
        }
        *self = out;
    }
}
