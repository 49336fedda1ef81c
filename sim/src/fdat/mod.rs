//! Forward-dynamics assisted tracking (FDAT): per step, linearize the next-step velocities in the
//! muscle excitations and solve a box-constrained quadratic program for the excitations
//! (see docs/model.md, FDAT).
//!
//! - [`linearize`]: `u1(e) = u_base + Hv e` through the implicit step, activation included;
//! - the QP itself is solved by [`crate::qp`] (exact, dense and diagonal-plus-low-rank), which
//!   statics shares;
//! - [`approach`]: the minimum-jerk reference FDAT follows on its way to a target;
//! - [`controller`]: target velocities, the QP, warm starts.

pub mod approach;
pub mod controller;
pub mod linearize;

/// The QP solver's former path, `sim::fdat::qp`: an alias of [`crate::qp`].
pub use crate::qp;

pub use controller::{FdatError, FdatSettings, TrackResult, Tracker};
