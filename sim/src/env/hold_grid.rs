//! Which targets of a one-axis target range the muscles can hold, learned cell by cell and
//! shared by every environment that draws from that range.
//!
//! The default spine task draws its flexion uniformly from a range and keeps a draw only when
//! the muscles can hold it at rest (`statics::hold_within`, a box QP over every muscle:
//! most of a reset's time). Along one axis the holdable targets form a few long stretches. At the
//! default range they form one, from about -11 degrees of flexion on, with no other change at a
//! 0.01-degree scan (docs/model.md).
//!
//! [`HoldGrid`] cuts the range into cells of [`CELL_DEG`]. It checks each cell's ends once, on
//! first need, and keeps what it finds. A draw in a cell whose two ends agree takes their answer.
//! A draw in a cell whose ends differ, so that the stretch ends inside it, is checked exactly.
//! Each answer is a function of its point alone, so the order of the draws changes nothing. The
//! assumption is that no holdable or unholdable stretch lies wholly inside one cell.

use std::sync::OnceLock;

/// Width of a cell, degrees. The stretches of the default range are tens of degrees long.
pub const CELL_DEG: f64 = 0.25;

/// Most cells a grid has: a wider range gets wider cells.
const MAX_CELLS: usize = 4096;

/// The holdable answers of a range `[lo, hi]` at its cells' ends, found as draws need them.
pub struct HoldGrid {
    lo: f64,
    hi: f64,
    /// The answer at each cell end `k` ([`HoldGrid::end`]), `[cells + 1]`.
    ends: Vec<OnceLock<bool>>,
}

impl HoldGrid {
    /// The grid of the range `[lo, hi]` (`lo < hi`), nothing checked yet.
    pub fn new(lo: f64, hi: f64) -> Self {
        let cells = (((hi - lo) / CELL_DEG).ceil() as usize).clamp(1, MAX_CELLS);
        Self {
            lo,
            hi,
            ends: (0..=cells).map(|_| OnceLock::new()).collect(),
        }
    }

    /// How many cells the range has.
    pub fn cells(&self) -> usize {
        self.ends.len() - 1
    }

    /// Cell end `k`: `lo` at 0, `hi` at the last.
    fn end(&self, k: usize) -> f64 {
        if k == self.cells() {
            return self.hi;
        }
        self.lo + (self.hi - self.lo) * (k as f64 / self.cells() as f64)
    }

    /// Whether the target at `x` (in the range) is holdable, with `check` the exact check of a
    /// value. A cell's ends are checked once, by whichever draw needs them first. Where they
    /// differ, `x` itself is checked.
    pub fn holdable(&self, x: f64, mut check: impl FnMut(f64) -> bool) -> bool {
        let cells = self.cells();
        let at = (x - self.lo) / (self.hi - self.lo) * cells as f64;
        // NaN and values below the range go to the first cell, values above to the last.
        let cell = (at.max(0.0) as usize).min(cells - 1);
        let left = *self.ends[cell].get_or_init(|| check(self.end(cell)));
        let right = *self.ends[cell + 1].get_or_init(|| check(self.end(cell + 1)));
        if left == right {
            left
        } else {
            check(x)
        }
    }

    /// How many cell ends have been checked so far.
    pub fn checked(&self) -> usize {
        self.ends.iter().filter(|e| e.get().is_some()).count()
    }
}

impl std::fmt::Debug for HoldGrid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HoldGrid")
            .field("lo", &self.lo)
            .field("hi", &self.hi)
            .field("cells", &self.cells())
            .field("checked", &self.checked())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_cover_the_range_and_its_ends() {
        let g = HoldGrid::new(-16.0, 52.0);
        assert_eq!(g.cells(), 272);
        assert_eq!(g.end(0), -16.0);
        assert_eq!(g.end(272), 52.0);
        assert!((g.end(136) - 18.0).abs() < 1e-12);
        // A range far wider than the cells allow gets wider cells.
        assert_eq!(HoldGrid::new(0.0, 1e6).cells(), MAX_CELLS);
        // A range narrower than a cell is one cell.
        assert_eq!(HoldGrid::new(1.0, 1.1).cells(), 1);
    }

    #[test]
    fn answers_match_the_check_for_stretches_wider_than_a_cell() {
        // Holdable on [-10.9, 30.3] and on [40.0, 45.0]: every stretch spans a cell or more.
        let truth = |x: f64| (-10.9..=30.3).contains(&x) || (40.0..=45.0).contains(&x);
        let g = HoldGrid::new(-16.0, 52.0);
        let mut exact_checks = 0;
        for i in 0..=20_000 {
            let x = -16.0 + 68.0 * i as f64 / 20_000.0;
            let got = g.holdable(x, |y| {
                exact_checks += 1;
                truth(y)
            });
            assert_eq!(got, truth(x), "at {x}");
        }
        // Every cell end once, and the draws in the four cells where a stretch ends.
        assert_eq!(g.checked(), g.cells() + 1);
        assert!(
            exact_checks < g.cells() + 1 + 4 * 20_000 / 272 + 8,
            "{exact_checks}"
        );
        // Ends and out-of-range values.
        assert!(!g.holdable(-16.0, truth));
        assert!(!g.holdable(52.0, truth));
        assert!(!g.holdable(f64::NAN, truth));
        assert!(!g.holdable(99.0, truth));
    }

    #[test]
    fn the_order_of_the_draws_changes_no_answer() {
        let truth = |x: f64| x > 3.3;
        let xs: Vec<f64> = (0..500)
            .map(|i| (i as f64 * 0.618_034 % 1.0) * 20.0 - 10.0)
            .collect();
        let (a, b) = (HoldGrid::new(-10.0, 10.0), HoldGrid::new(-10.0, 10.0));
        let forward: Vec<bool> = xs.iter().map(|&x| a.holdable(x, truth)).collect();
        let backward: Vec<bool> = xs.iter().rev().map(|&x| b.holdable(x, truth)).collect();
        assert!(forward.iter().eq(backward.iter().rev()));
        assert!(forward.iter().zip(&xs).all(|(h, &x)| *h == truth(x)));
    }
}
