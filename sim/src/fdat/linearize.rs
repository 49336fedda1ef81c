//! Linearization of the next-step velocities in the excitations, through the same implicit step
//! the simulation takes (activation dynamics included): `u1(e) = u_base + Hv e`.
//!
//! The velocities are linear in the new activations `a1` (the system matrix is assembled at
//! `a1 = a0`, the activation the muscle keeps when its excitation equals it), and `a1` is an exact,
//! piecewise-linear, monotone function of the excitation: `a1 = e + (a0 - e) c`, with
//! `c = exp(-h / tau_act)` when `e > a0` and `exp(-h / tau_deact)` otherwise. So the linearization
//! is taken in the activations, `u1 = u_base + Hv (a1 - a0)`, with the reachable range of `a1`
//! as its box, and [`excitation_for`] maps a chosen `a1` back to the excitation that produces it
//! exactly. Each column is one sparse right-hand side, `Hv[:, j] = A^{-1} h (-G'_j J_j^T)`, with
//! `J_j` the length Jacobian and `G'_j` the tendon force per unit activation at the base
//! prediction of the next state, `G'_j = G_j + dG_j/dv (J_j du) + h dG_j/dl ldot1_j`: the first
//! derivative of the implicit step in `a_j`, including the change of the system matrix (the
//! force-velocity damping and the stiffness scale with activation). Only the tracked rows are
//! formed, from the rows of `A^{-1}`.

use crate::data::Data;
use crate::integrator::assemble;
use crate::linalg::{lu_factor, lu_solve};
use crate::model::Model;
use crate::muscle::activation_decay;
use crate::SimParams;

/// The linearization: for the tracked generalized velocities (rows), `u1 = base + hv e`.
#[derive(Debug, Clone)]
pub struct Linearization {
    /// Tracked rows (indices into the generalized velocities).
    pub rows: Vec<usize>,
    /// Velocities of the tracked rows at zero excitation, `[rows]`.
    pub base: Vec<f64>,
    /// `d u1[rows] / d a1`, row-major `[rows x n_muscles]`.
    pub hv: Vec<f64>,
    /// Activations at the base (the current ones), `[n_muscles]`.
    pub a0: Vec<f64>,
    /// Lowest reachable next activation (excitation 0), `[n_muscles]`.
    pub a1_min: Vec<f64>,
    /// Highest reachable next activation (excitation 1), `[n_muscles]`.
    pub a1_max: Vec<f64>,
    /// Activation decay factors (activating, deactivating), `[n_muscles]`.
    pub decay: Vec<(f64, f64)>,
}

impl Linearization {
    /// The excitation of muscle `m` that gives next activation `a1` (clamped into [0, 1]).
    pub fn excitation_for(&self, m: usize, a1: f64) -> f64 {
        let a0 = self.a0[m];
        let (ca, cd) = self.decay[m];
        let c = if a1 > a0 { ca } else { cd };
        ((a1 - a0 * c) / (1.0 - c)).clamp(0.0, 1.0)
    }
}

/// Reusable buffers for [`linearize`].
#[derive(Debug, Clone, Default)]
pub struct LinearizeScratch {
    inv_rows: Vec<f64>,
    col: Vec<f64>,
}

/// Linearize the next step's velocities `rows` in the next activations at the current state of
/// `data`. Leaves the state unchanged (only scratch arrays of `data` are overwritten). Returns
/// `None` when the system is singular.
pub fn linearize(
    model: &Model,
    params: &SimParams,
    data: &mut Data,
    rows: &[usize],
    scratch: &mut LinearizeScratch,
) -> Option<Linearization> {
    let nv = model.nv();
    let nm = model.num_muscles();
    let h = params.timestep;
    let md = &model.muscle_defaults;
    let (ta, td) = (md.activation_time, md.deactivation_time);
    let decay: Vec<(f64, f64)> = (0..nm)
        .map(|m| {
            let a0 = data.activation[m];
            (
                activation_decay(a0, 1.0 + a0, h, ta, td),
                activation_decay(a0, a0 - 1.0, h, ta, td),
            )
        })
        .collect();
    let a0 = data.activation.clone();
    let a1_min: Vec<f64> = (0..nm).map(|m| a0[m] * decay[m].1).collect();
    let a1_max: Vec<f64> = (0..nm).map(|m| 1.0 + (a0[m] - 1.0) * decay[m].0).collect();
    // Assembled at a1 = a0 (the state's activations), into the unpadded `data.system` that this
    // linearization factors (the same values as the step's matrix).
    assemble(model, params, data);
    if !lu_factor(&mut data.system, nv, &mut data.pivots) {
        return None;
    }
    lu_solve(&data.system, nv, &data.pivots, &mut data.rhs);
    let base: Vec<f64> = rows
        .iter()
        .map(|&r| data.velocity[r] + data.rhs[r])
        .collect();
    // Effective active gains at the base prediction (data.rhs holds du).
    let gains: Vec<f64> = (0..nm)
        .map(|j| {
            let parts = &data.muscle_parts[j];
            let v = data.muscle_velocity[j];
            let jrow = &data.length_jacobian[j * nv..(j + 1) * nv];
            let dldot: f64 = jrow.iter().zip(&data.rhs).map(|(a, b)| a * b).sum();
            let ldot1 = v + dldot;
            parts.gain + parts.gain_dv * dldot + h * parts.gain_dl * ldot1
        })
        .collect();

    // Rows of A^{-1}: column r of A^{-T}; with A = P^T L U, solve via the transpose is not
    // available, so form the needed rows from full columns of A^{-1} (nv solves, nv <= 30).
    scratch.inv_rows.clear();
    scratch.inv_rows.resize(rows.len() * nv, 0.0);
    scratch.col.resize(nv, 0.0);
    for c in 0..nv {
        scratch.col.iter_mut().for_each(|x| *x = 0.0);
        scratch.col[c] = 1.0;
        lu_solve(&data.system, nv, &data.pivots, &mut scratch.col);
        for (k, &r) in rows.iter().enumerate() {
            scratch.inv_rows[k * nv + c] = scratch.col[r];
        }
    }

    // Hv[k, j] = sum_c Ainv[rows[k], c] * b_j[c], b_j = -h (1 - c_j) G_j J_j.
    let nd = model.num_dynamic();
    let mut hv = vec![0.0; rows.len() * nm];
    for j in 0..nm {
        let scale = -h * gains[j];
        if scale == 0.0 {
            continue;
        }
        let jrow = &data.length_jacobian[j * nv..(j + 1) * nv];
        let mask = data.touched[j];
        for k in 0..rows.len() {
            let inv = &scratch.inv_rows[k * nv..(k + 1) * nv];
            let mut s = 0.0;
            for b in 0..nd {
                if mask & (1 << b) == 0 {
                    continue;
                }
                for c in 6 * b..6 * b + 6 {
                    s += inv[c] * jrow[c];
                }
            }
            hv[k * nm + j] = scale * s;
        }
    }
    Some(Linearization {
        rows: rows.to_vec(),
        base,
        hv,
        a0,
        a1_min,
        a1_max,
        decay,
    })
}
