//! Cache warming: requests for the lines of a muscle's length-Jacobian row a few muscles before
//! a loop over the muscles reaches it.
//!
//! A server steps many simulations in turn (a batch of 64 environments, say), so by the time one
//! is stepped again the others have pushed its arrays out of the caches. Arrays read in order
//! are fetched ahead by the processor itself; the blocks of the rows are not (each muscle's
//! blocks lie where its path's bodies put them), and the loops that walk them waited on memory
//! muscle after muscle (docs/benchmarks.md). The requests are hints only: a prefetch never
//! faults and changes no value, so results are the same bits with or without them.

/// How many muscles ahead of a loop the rows are requested.
pub(crate) const AHEAD: usize = 8;

/// Request, into the first-level cache, the lines of the blocks `6 k .. 6 k + 6` (k a set bit
/// of `mask`) of the row that starts `start` entries into `jac`: the lines from the lowest
/// block's first entry to the highest block's last (a muscle's blocks are its path's bodies,
/// mostly neighbours). Elsewhere than x86-64 it does nothing.
#[inline(always)]
pub(crate) fn row_blocks(jac: &[f64], start: usize, mask: u64) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let (base, len) = (jac.as_ptr(), jac.len());
        let first = start.saturating_add(6 * mask.trailing_zeros() as usize);
        if mask == 0 || first >= len {
            return;
        }
        let high = 6 * (63 - mask.leading_zeros()) as usize + 5;
        let last = start.saturating_add(high).min(len - 1);
        // One request per line: from the first entry's, in steps of 64 bytes (eight entries), and
        // the last entry's (which the steps may stop short of).
        let mut at = first;
        while at <= last {
            // SAFETY: a prefetch is a hint: it reads nothing the program sees and never faults;
            // the address lies within `jac` (at <= last < len).
            unsafe { _mm_prefetch::<_MM_HINT_T0>(base.wrapping_add(at).cast()) };
            at += 8;
        }
        // SAFETY: as above (last < len).
        unsafe { _mm_prefetch::<_MM_HINT_T0>(base.wrapping_add(last).cast()) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (jac, start, mask);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rows and masks at and past the end of the Jacobian, and empty ones, are requests within
    /// it or none: no index goes out of range (a debug build checks the arithmetic).
    #[test]
    fn requests_stay_within_the_jacobian() {
        let jac = vec![0.0; 30 * 3];
        for start in [0, 30, 60, 84, 90, 1000, usize::MAX - 3] {
            for mask in [0, 1, 0b11, 0b10001, 1 << 4, 1 << 63, u64::MAX] {
                row_blocks(&jac, start, mask);
                row_blocks(&[], start, mask);
            }
        }
    }
}
