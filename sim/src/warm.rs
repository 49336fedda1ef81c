//! Cache warming: requests for the lines of a muscle's length-Jacobian row a few muscles before
//! the muscles' assembly (`integrator::assemble_muscles`) reaches it.
//!
//! A step assembles from the forward stage at the end of the last step. A server steps many
//! simulations in turn (a batch of 64 environments, say), so by the time one is stepped again
//! the others have pushed its arrays out of the caches. Arrays read in order are fetched ahead by
//! the processor itself; the blocks of the rows are not (each muscle's blocks lie where its
//! path's bodies put them), and the assembly waited on memory muscle after muscle
//! (docs/benchmarks-history.md). The requests are hints only: a prefetch never faults and
//! changes no value, so results are the same bits with or without them.

/// How many muscles ahead of a loop the rows are requested.
pub(crate) const AHEAD: usize = 8;

/// The entries of a row whose lines hold the blocks `6 k .. 6 k + 6` of `reach` (k a set bit,
/// mostly one or two neighbouring bodies): the first of the lowest block, the one eight on (the
/// next line; the last if that is nearer) and the last of the highest. Every line of a span of up
/// to three lines (two neighbouring blocks are 96 bytes), the ends of a longer one. No blocks:
/// the row's first entry.
pub(crate) fn reach_lines(reach: u64) -> [u32; 3] {
    if reach == 0 {
        return [0; 3];
    }
    let first = 6 * reach.trailing_zeros();
    let last = 6 * (63 - reach.leading_zeros()) + 5;
    [first, (first + 8).min(last), last]
}

/// Request, into the first-level cache, the lines of entries `start + at[i]` of `jac` (a row's
/// [`reach_lines`]); none when they run past its end. Elsewhere than x86-64 it does nothing.
#[inline(always)]
pub(crate) fn row_lines(jac: &[f64], start: usize, at: &[u32; 3]) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        // `at[2]` is the largest of the three.
        if start.saturating_add(at[2] as usize) >= jac.len() {
            return;
        }
        let row = jac.as_ptr().wrapping_add(start);
        for &k in at {
            // SAFETY: a prefetch is a hint: it reads nothing the program sees and never faults;
            // the address lies within `jac` (start + k <= start + at[2] < its length).
            unsafe { _mm_prefetch::<_MM_HINT_T0>(row.wrapping_add(k as usize).cast()) };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (jac, start, at);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The entries span the reach blocks: the lowest's first, the next line's, the highest's
    /// last.
    #[test]
    fn reach_lines_span_the_reach_blocks() {
        assert_eq!(reach_lines(0b1), [0, 5, 5]);
        assert_eq!(reach_lines(0b10), [6, 11, 11]);
        assert_eq!(reach_lines(0b110), [6, 14, 17]);
        assert_eq!(reach_lines(0b10001), [0, 8, 29]);
        assert_eq!(reach_lines(0), [0, 0, 0]);
    }

    /// Rows at and past the end of the Jacobian, and an empty one, are requests within it or
    /// none: no index goes out of range (a debug build checks the arithmetic).
    #[test]
    fn requests_stay_within_the_jacobian() {
        let jac = vec![0.0; 30 * 3];
        for start in [0, 30, 60, 84, 90, 1000, usize::MAX - 3] {
            for reach in [0, 1, 0b11, 0b10001, 1 << 4, 0b11111] {
                let at = reach_lines(reach);
                row_lines(&jac, start, &at);
                row_lines(&[], start, &at);
            }
        }
    }
}
