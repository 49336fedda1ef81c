//! # sim: the lumbar-spine musculoskeletal simulation core
//!
//! No HTTP, no async runtime: a [`Model`] (immutable, validated, shared as `Arc<Model>`), a
//! [`Data`] per simulation (state and preallocated scratch), and stages that are functions of
//! `(&Model, &mut Data)`:
//!
//! - [`forward`]: kinematic bodies, muscle paths and wrapping, lengths, speeds, forces;
//! - [`step`]: one linearly implicit (backward Euler) step with the spring and muscle Jacobians;
//! - `env`: the reinforcement-learning task (targets, reward, observation, action modes);
//! - `fdat`: the forward-dynamics assisted tracking baseline;
//! - `statics`: whether the muscles can hold a posture at rest at all;
//! - `qp`: the exact box-constrained QP solver of FDAT and statics (dense kernels in `linalg`).
//!
//! Conventions: SI units; world frame = the fixed sacrum frame (x anterior, y superior, z to the
//! right); quaternions (w, x, y, z); a positive rotation about +z is extension.
//!
//! ```
//! use sim::{Model, Data, SimParams};
//! let model = sim::model::builtin::load("point2point").expect("shipped model");
//! let params = SimParams::with_timestep(model.timestep);
//! let mut data = Data::new(&model);
//! let excitation = vec![0.2; model.num_muscles()];
//! let info = sim::step(&model, &params, &mut data, &excitation).expect("right length");
//! assert!(info.divergence.is_none());
//! ```
#![warn(missing_docs)]
// Numeric kernels index several arrays with one loop variable; iterator chains read worse there.
#![allow(clippy::needless_range_loop)]

mod avx;
pub mod coords;
pub mod data;
pub mod env;
pub mod fdat;
pub mod forward;
pub mod integrator;
pub mod kinematics;
mod lanes;
mod layout;
pub mod linalg;
pub mod math;
pub mod model;
pub mod muscle;
mod one_segment;
pub mod params;
pub mod passive;
pub mod path;
mod point_paths;
pub mod qp;
pub mod statics;
mod warm;
pub mod wrap;

pub use data::{Data, Divergence};
pub use forward::{forward, path_update};
pub use integrator::{step, StepError, StepReport};

/// The old name of [`StepReport`] (kept as an alias; `env::StepInfo` is the environment's report).
#[deprecated(note = "renamed StepReport")]
pub type StepInfo = StepReport;
pub use model::{BodyId, Model, ModelError, MuscleId};
pub use params::SimParams;
