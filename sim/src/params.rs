//! Simulation parameters: one documented `Copy` struct.

/// Numerical parameters of the physics step. Model data (masses, stiffnesses, muscles) lives in
/// the [`crate::Model`]; these are the knobs of the integrator itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimParams {
    /// Time step, s. Default: the model file's `timestep` (10 ms for both shipped models).
    pub timestep: f64,
    /// Finite-difference step (rad or m) for the elastic stiffness of models whose springs or
    /// loads act on kinematic bodies; other models (both shipped ones) use the analytic
    /// stiffness and ignore it. Default 1e-6: the springs are smooth, and forward differences at
    /// this step agree with central ones to about 1e-6 relative.
    pub fd_step: f64,
    /// A body speed (m/s) or angular speed (rad/s) above this marks the simulation as diverged.
    /// Default 1e3: physiological spine motion stays below 10 rad/s.
    pub divergence_speed: f64,
    /// A body that moves further than this (m) from its reference position marks the simulation
    /// as diverged. Default 1.0: the lumbar vertebrae move millimetres to centimetres.
    pub divergence_distance: f64,
}

impl SimParams {
    /// Defaults for a model with the given time step.
    pub fn with_timestep(timestep: f64) -> Self {
        Self {
            timestep,
            fd_step: 1e-6,
            divergence_speed: 1e3,
            divergence_distance: 1.0,
        }
    }
}
