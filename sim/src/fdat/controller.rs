//! The FDAT controller: per step, target velocities from the pose error, the linearization of the
//! next-step velocities in the excitations, and the box QP (docs/model.md, FDAT):
//!
//! ```text
//! minimize  c_u ||Hv a - (v* - v_base)||^2 + c_d ||a - a0||^2 + c_r ||a||^2
//! subject to  a_min <= a <= a_max
//! ```
//!
//! with the coefficients of [`FdatSettings`]: the environment derives them from the reward's
//! weights (`crate::env::Env::fdat_settings`; docs/model.md writes both objectives out).
//!
//! in the next activations `a` (the paper's `a_t`: the reward and this cost both act on
//! activations), whose reachable range in one step is the box; the excitations that produce the
//! optimum exactly follow from the activation dynamics ([`Linearization::excitation_for`]).
//! `a0` is the current activation: the one the previous excitations produced, so the middle term
//! is the paper's penalty on the change between consecutive actions. (Measuring the change from
//! the activation one step further back instead leaves alternating excitations unpenalized, and
//! they appear: a period-2 chatter that outlives the approach.)
//!
//! with `v*` the tracked bodies' angular velocities that close the orientation error to the
//! reference in `tau` seconds and follow the reference's own rate
//! (`v* = log(q_ref q^-1) / tau + omega_ref`, world frame): the reference is the minimum-jerk
//! approach of [`super::approach`] for `approach_time` seconds, then the target itself.

use std::time::Instant;

use nalgebra::{DMatrix, DVector, UnitQuaternion};

use super::approach::{Approach, ApproachStart};
use super::linearize::{linearize, Linearization, LinearizeScratch};
use crate::data::Data;
use crate::model::{BodyId, Model};
use crate::qp::{solve_low_rank, LowRankWeight, QpError, QpOptions, VarState};
use crate::SimParams;

/// FDAT's time constant and the coefficients of its QP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FdatSettings {
    /// Time to close the error to the reference, s (the environment's default 0.03, three steps).
    pub tau: f64,
    /// Length of the minimum-jerk approach to the target, s (0: track the target from the start).
    pub approach_time: f64,
    /// Coefficient `c_u` of the tracking term `||Hv a - (v* - v_base)||^2`.
    pub tracking: f64,
    /// Coefficient `c_d` of the change term `||a - a0||^2`.
    pub change: f64,
    /// Coefficient `c_r` of the effort term `||a||^2`.
    pub effort: f64,
}

/// One FDAT solution.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackResult {
    /// Excitations, one per muscle, in [0, 1].
    pub excitation: Vec<f64>,
    /// Wall time of the whole computation (linearization and QP), microseconds.
    pub solve_time_us: f64,
    /// Wall time of the QP alone, microseconds.
    pub qp_time_us: f64,
    /// QP iterations (linear solves on the free set).
    pub iterations: usize,
    /// QP objective at the solution (without its constant term).
    pub objective: f64,
}

/// Why FDAT could not produce excitations.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FdatError {
    /// The implicit system was singular at this state (a diverged simulation).
    #[error("the step's linear system is singular at this state")]
    Singular,
    /// The QP's coefficients are not finite: the FDAT weights of the config overflow at this
    /// state (e.g. a `delta_t` so small that the tracking weight `w_u tau^2 / (2 delta_t)` is
    /// infinite).
    #[error("the QP's coefficients are not finite (its {0}): the config's FDAT weights overflow")]
    NonFinite(&'static str),
    /// The QP solver rejected the problem.
    #[error("QP: {0}")]
    Qp(String),
}

/// FDAT state kept between steps: the QP's last active set (a warm start), where the approach
/// started, and scratch.
#[derive(Debug, Clone, Default)]
pub struct Tracker {
    warm: Option<Vec<VarState>>,
    start: ApproachStart,
    scratch: LinearizeScratch,
}

impl Tracker {
    /// Forget the warm start and the approach (call on reset and when the state is set).
    pub fn reset(&mut self) {
        self.warm = None;
        self.start.clear();
    }

    /// The approach's phase for the coming step (`None`: track the target itself); the first
    /// call after [`Tracker::reset`] starts the approach at the present pose.
    pub fn approach(&mut self, data: &Data, s: &FdatSettings, h: f64) -> Option<Approach> {
        self.start.phase(data, s.approach_time, h)
    }

    /// Excitations that drive the tracked generalized velocities `rows` towards `vstar`.
    #[allow(clippy::too_many_arguments)]
    pub fn track(
        &mut self,
        model: &Model,
        params: &SimParams,
        data: &mut Data,
        rows: &[usize],
        vstar: &[f64],
        s: &FdatSettings,
    ) -> Result<TrackResult, FdatError> {
        let start = Instant::now();
        let lin =
            linearize(model, params, data, rows, &mut self.scratch).ok_or(FdatError::Singular)?;
        if !(crate::linalg::all_finite(&lin.hv) && crate::linalg::all_finite(&lin.base)) {
            return Err(FdatError::Singular); // a state the step cannot go on from
        }
        let n = model.num_muscles();
        let m = rows.len();
        let a = DMatrix::from_row_slice(m, n, &lin.hv);
        // Residual with the base shifted to a1 = 0: Hv a - (v* - v_base + Hv a0).
        let a0 = DVector::from_column_slice(&lin.a0);
        let resid: DVector<f64> =
            DVector::from_iterator(m, vstar.iter().zip(&lin.base).map(|(v, b)| v - b)) + &a * &a0;
        let reg = (s.change + s.effort).max(1e-12);
        let d = DVector::from_element(n, 2.0 * reg);
        let g = -(a.transpose() * &resid) * (2.0 * s.tracking) - &a0 * (2.0 * s.change);
        let lo = DVector::from_column_slice(&lin.a1_min);
        let hi = DVector::from_column_slice(&lin.a1_max);
        let qp_start = Instant::now();
        let sol = solve_low_rank(
            &d,
            &a,
            LowRankWeight::Scalar(2.0 * s.tracking),
            &g,
            &lo,
            &hi,
            &QpOptions::default(),
            self.warm.as_deref(),
        )
        .map_err(|e| match e {
            // The state is finite (checked above): the weights made the coefficients overflow.
            QpError::NonFinite { what, .. } => FdatError::NonFinite(what),
            e => FdatError::Qp(e.to_string()),
        })?;
        let qp_time_us = qp_start.elapsed().as_secs_f64() * 1e6;
        self.warm = Some(sol.active.clone());
        Ok(TrackResult {
            excitation: excitations(&lin, sol.x.as_slice()),
            solve_time_us: start.elapsed().as_secs_f64() * 1e6,
            qp_time_us,
            iterations: sol.iterations,
            objective: sol.objective,
        })
    }
}

/// Tracked rows and target velocities that turn each body (dynamic, by id) towards its world
/// target orientation: `omega* = log(q_ref q^-1) / tau + omega_ref`, with the reference on its
/// way to the target while `approach` is under way and the target itself otherwise.
pub fn orientation_targets(
    model: &Model,
    data: &Data,
    targets: &[(BodyId, UnitQuaternion<f64>)],
    tau: f64,
    approach: Option<&Approach>,
) -> (Vec<usize>, Vec<f64>) {
    let mut rows = Vec::with_capacity(3 * targets.len());
    let mut vstar = Vec::with_capacity(3 * targets.len());
    for (b, q) in targets {
        let Some(k) = model.bodies.dof_index[b.0] else {
            continue;
        };
        let (q_ref, w_ref) = match approach {
            Some(a) => a.orientation(*b, q),
            None => (*q, nalgebra::Vector3::zeros()),
        };
        let v = (q_ref * data.poses[b.0].rotation.inverse()).scaled_axis() / tau + w_ref;
        for i in 0..3 {
            rows.push(6 * k + 3 + i);
            vstar.push(v[i]);
        }
    }
    (rows, vstar)
}

/// Tracked rows and target velocities that move a body's centre of mass to `target` (world):
/// `v* = (p_ref - p) / tau + v_ref`, the reference as in [`orientation_targets`].
pub fn position_target(
    model: &Model,
    data: &Data,
    body: BodyId,
    target: &nalgebra::Vector3<f64>,
    tau: f64,
    approach: Option<&Approach>,
) -> (Vec<usize>, Vec<f64>) {
    let Some(k) = model.bodies.dof_index[body.0] else {
        return (Vec::new(), Vec::new());
    };
    let (p_ref, v_ref) = match approach {
        Some(a) => a.position(body, target),
        None => (*target, nalgebra::Vector3::zeros()),
    };
    let v = (p_ref - data.poses[body.0].position) / tau + v_ref;
    (
        (0..3).map(|i| 6 * k + i).collect(),
        v.iter().copied().collect(),
    )
}

fn excitations(lin: &Linearization, a1: &[f64]) -> Vec<f64> {
    a1.iter()
        .enumerate()
        .map(|(m, a)| lin.excitation_for(m, *a))
        .collect()
}
