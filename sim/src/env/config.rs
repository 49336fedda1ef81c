//! Task configuration: every number of the task, with defaults, validated; unknown keys rejected.

use serde::{Deserialize, Serialize};

pub use crate::model::strength::Strength;

/// A configuration value that is not acceptable, naming the field (e.g. `config.max_steps`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct ConfigError {
    /// Path of the field.
    pub field: String,
    /// What is wrong.
    pub message: String,
}

impl ConfigError {
    /// New error for `field`.
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// Reward weights (paper eq. 5; docs/model.md, The task).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Weights {
    /// Weight of the distance term phi_u (1.0).
    pub w_u: f64,
    /// Weight of the excitation-change term phi_d (0.001).
    pub w_d: f64,
    /// Weight of the excitation-magnitude term phi_r (0.01).
    pub w_r: f64,
}

impl Default for Weights {
    fn default() -> Self {
        Self {
            w_u: 1.0,
            w_d: 0.001,
            w_r: 0.01,
        }
    }
}

/// Ranges the spine target (L1's rotation from its reference orientation, i.e. the whole lumbar
/// spine's motion between L1 and the sacrum) is drawn from, degrees, `[low, high]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TargetRange {
    /// Flexion (+ bends forward), degrees. Default [-16, 52]: the lumbar spine's extension and
    /// flexion in vivo (Pearcy et al. 1984; docs/model.md). The original code's [-30, 30] is
    /// [`TargetRange::ORIGINAL`].
    pub flexion_deg: [f64; 2],
    /// Lateral bending (+ bends to the right), degrees. Default [0, 0] (the paper's task bends
    /// in the sagittal plane).
    pub lateral_bending_deg: [f64; 2],
    /// Axial rotation (+ turns the front to the left), degrees. Default [0, 0].
    pub axial_rotation_deg: [f64; 2],
}

impl TargetRange {
    /// The lumbar spine's range of motion in flexion-extension, degrees (L1 against S1, the sum
    /// of the five levels' in vivo ranges of Pearcy et al. 1984: 16 extension, 52 flexion).
    pub const FLEXION_ROM_DEG: [f64; 2] = [-16.0, 52.0];
    /// The original ArtiSynth-RL code's range: flexion-extension uniform in +-30 degrees.
    pub const ORIGINAL: TargetRange = TargetRange {
        flexion_deg: [-30.0, 30.0],
        lateral_bending_deg: [0.0, 0.0],
        axial_rotation_deg: [0.0, 0.0],
    };
}

impl Default for TargetRange {
    fn default() -> Self {
        Self {
            flexion_deg: Self::FLEXION_ROM_DEG,
            lateral_bending_deg: [0.0, 0.0],
            axial_rotation_deg: [0.0, 0.0],
        }
    }
}

/// How reset draws a spine target from `target_range`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetSampling {
    /// Uniform in the range, then kept only if the muscles can hold it at rest with every
    /// activation at most `hold_max_activation` (rejection sampling, at most
    /// [`MAX_TARGET_TRIES`] draws; the neutral posture when none is holdable).
    Holdable,
    /// Uniform in the range, holdable or not (the original code's).
    Uniform,
}

/// Draws rejection sampling makes before it falls back to the neutral posture.
pub const MAX_TARGET_TRIES: usize = 64;

/// The scale of the distance term `phi_u = d^2 / (2 Delta_t)` of the reward and FDAT.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrackingScale {
    /// d in degrees; FDAT minimizes the reward's own terms with the pose predicted `fdat.tau`
    /// ahead: `w_u d(tau)^2 / (2 Delta_t) + w_d ||a - a_prev||^2 / 2 + w_r ||a||^2 / 2`.
    Degrees,
    /// The literal scale (task v0): d in radians, and FDAT's QP as ArtiSynth's
    /// `w_u ||v - v*||^2 + (w_d / h) ||a - a_prev||^2 + w_r ||a||^2`.
    Literal,
}

/// The form of the reward's distance term `phi_u` (FDAT's QP always uses the squared form).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrackingPenalty {
    /// The paper's `phi_u = d^2 / (2 Delta_t)`.
    Squared,
    /// `phi_u = |d|`, d in the reward's distance unit: a slope that does not vanish near the
    /// target (docs/model.md, "Reward options"). Not the paper's; a training option.
    Linear,
    /// `phi_u = ln(1 + |d|)`, d in the reward's distance unit: the linear slope at the target,
    /// falling as `1 / (1 + |d|)` away from it, so the approach weighs less against the hold
    /// (docs/model.md, "Reward options"). Not the paper's; a training option.
    Log,
}

/// What the agent observes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObservationMode {
    /// The paper's: current orientations and their targets (spine: 40 values).
    Paper,
    /// Adds angular (or linear) velocities, positions and activations.
    Full,
}

/// What an action is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionMode {
    /// One excitation per muscle fascicle.
    Muscles,
    /// One excitation per muscle group and side, spread to its fascicles.
    Groups,
    /// One excitation per muscle group and span (the lowest and highest bodies its fascicles'
    /// path points attach to, in the model's body order), left and right together: the fascicles
    /// of a group that cross the same joints share an excitation. Fine enough to hold sagittal
    /// postures (docs/model.md, "Action modes"), which `groups` is not.
    Spans,
}

/// FDAT controller settings (`config.fdat`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FdatConfig {
    /// Time constant of the target velocity, s: v* = error to the reference / tau + the
    /// reference's own velocity. Default 0.03 (3 steps).
    pub tau: f64,
    /// Length of FDAT's minimum-jerk approach from the pose where it starts to the target, s
    /// (docs/model.md, FDAT). Default 0.4; 0 tracks the target itself from the first step.
    pub approach_time: f64,
    /// Tracking weight (defaults to the reward's w_u).
    pub w_u: Option<f64>,
    /// Excitation-change weight (defaults to the reward's w_d).
    pub w_d: Option<f64>,
    /// Excitation-magnitude weight (defaults to the reward's w_r).
    pub w_r: Option<f64>,
}

impl Default for FdatConfig {
    fn default() -> Self {
        Self {
            tau: 0.03,
            approach_time: 0.4,
            w_u: None,
            w_d: None,
            w_r: None,
        }
    }
}

/// Configuration of an environment. Every field has a default; the effective configuration (all
/// defaults filled in) is what `POST /envs` returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    /// Episode length in steps before truncation (the paper's k = 30).
    pub max_steps: u32,
    /// End the episode (terminated) when the distance falls under the threshold.
    pub terminate_on_success: bool,
    /// Success threshold for the spine, degrees (1.0).
    pub success_threshold_deg: f64,
    /// Success threshold for point2point, metres (0.01).
    pub success_threshold_m: f64,
    /// Bonus paid on a step that ends under the threshold (1.0).
    pub bonus: f64,
    /// Reward weights.
    pub weights: Weights,
    /// The paper's Delta_t of `phi_u = d^2 / (2 Delta_t)`, s: 0.005 (half a step; with d in degrees
    /// this puts the reward's optimum and FDAT's end point within about half a thousandth of a
    /// degree of every holdable target, docs/model.md; 0.01 until 2026-12-16). Task v0
    /// (`tracking_scale` `literal`) used 1.0.
    pub delta_t: f64,
    /// Spine target ranges.
    pub target_range: TargetRange,
    /// How spine targets are drawn from the range (`holdable` by default).
    pub target_sampling: TargetSampling,
    /// The reserve of a holdable target: the largest activation a hold may use (0.9).
    pub hold_max_activation: f64,
    /// The scale of the distance term (`degrees` by default; `literal` for task v0).
    pub tracking_scale: TrackingScale,
    /// The form of the reward's distance term (`squared`, the paper's, by default).
    pub tracking_penalty: TrackingPenalty,
    /// Point2point: half edge of the cube around the rest position targets are drawn from, m (0.1).
    pub target_half_extent_m: f64,
    /// Observation mode.
    pub observation: ObservationMode,
    /// Action mode (`groups` and `spans` only for models with muscle groups).
    pub action: ActionMode,
    /// Which maximum isometric forces the muscles get: `paper` (default; the paper's, per group,
    /// docs/model.md) or `myotorso` (the model file's own).
    pub strength: Strength,
    /// Multiplier on the chosen strength's forces (1.0 = exactly `strength`).
    pub force_scale: f64,
    /// FDAT settings.
    pub fdat: FdatConfig,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            max_steps: 30,
            terminate_on_success: true,
            success_threshold_deg: 1.0,
            success_threshold_m: 0.01,
            bonus: 1.0,
            weights: Weights::default(),
            delta_t: 0.005,
            target_range: TargetRange::default(),
            target_sampling: TargetSampling::Holdable,
            hold_max_activation: 0.9,
            tracking_scale: TrackingScale::Degrees,
            tracking_penalty: TrackingPenalty::Squared,
            target_half_extent_m: 0.1,
            observation: ObservationMode::Paper,
            action: ActionMode::Muscles,
            strength: Strength::Paper,
            force_scale: 1.0,
            fdat: FdatConfig::default(),
        }
    }
}

fn check(ok: bool, field: &str, message: &str) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::new(format!("config.{field}"), message))
    }
}

fn range(r: [f64; 2], limit: f64, field: &str) -> Result<(), ConfigError> {
    check(
        r.iter().all(|x| x.is_finite() && x.abs() <= limit) && r[0] <= r[1],
        field,
        &format!("must be [low, high] with low <= high inside [-{limit}, {limit}] degrees"),
    )
}

impl EnvConfig {
    /// Parse from JSON (absent keys take their defaults; unknown keys are an error).
    pub fn from_json(value: &serde_json::Value) -> Result<EnvConfig, ConfigError> {
        let cfg: EnvConfig = serde_path_to_error::deserialize(value.clone()).map_err(|e| {
            let path = e.path().to_string();
            let field = if path == "." || path.is_empty() {
                "config".to_string()
            } else {
                format!("config.{path}")
            };
            let inner = e.into_inner().to_string();
            // serde_path_to_error's path already ends at an unknown key; at the top level it is
            // empty, so name the key from the message.
            let field = match inner
                .strip_prefix("unknown field `")
                .and_then(|r| r.split('`').next())
            {
                Some(key) if field == "config" => format!("config.{key}"),
                _ => field,
            };
            ConfigError::new(field, inner)
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Check every value's range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(
            (1..=100_000).contains(&self.max_steps),
            "max_steps",
            "must be in 1..=100000",
        )?;
        check(
            self.success_threshold_deg.is_finite()
                && self.success_threshold_deg >= 0.0
                && self.success_threshold_deg <= 180.0,
            "success_threshold_deg",
            "must be in [0, 180] degrees",
        )?;
        check(
            self.success_threshold_m.is_finite() && (0.0..=1.0).contains(&self.success_threshold_m),
            "success_threshold_m",
            "must be in [0, 1] m",
        )?;
        check(
            self.bonus.is_finite() && self.bonus.abs() <= 1e6,
            "bonus",
            "must be a finite number up to 1e6",
        )?;
        for (name, w) in [
            ("weights.w_u", self.weights.w_u),
            ("weights.w_d", self.weights.w_d),
            ("weights.w_r", self.weights.w_r),
        ] {
            check(
                w.is_finite() && (0.0..=1e6).contains(&w),
                name,
                "must be in [0, 1e6]",
            )?;
        }
        check(
            self.delta_t.is_finite() && (1e-6..=1e3).contains(&self.delta_t),
            "delta_t",
            "must be in [1e-6, 1000] s (FDAT's tracking weight grows as 1 / delta_t)",
        )?;
        range(
            self.target_range.flexion_deg,
            60.0,
            "target_range.flexion_deg",
        )?;
        range(
            self.target_range.lateral_bending_deg,
            40.0,
            "target_range.lateral_bending_deg",
        )?;
        range(
            self.target_range.axial_rotation_deg,
            40.0,
            "target_range.axial_rotation_deg",
        )?;
        check(
            self.hold_max_activation.is_finite()
                && self.hold_max_activation > 0.0
                && self.hold_max_activation <= 1.0,
            "hold_max_activation",
            "must be in (0, 1]",
        )?;
        check(
            self.target_half_extent_m.is_finite()
                && (0.0..=0.3).contains(&self.target_half_extent_m),
            "target_half_extent_m",
            "must be in [0, 0.3] m",
        )?;
        check(
            self.force_scale.is_finite() && self.force_scale > 0.0 && self.force_scale <= 10.0,
            "force_scale",
            "must be in (0, 10]",
        )?;
        check(
            self.fdat.tau.is_finite() && self.fdat.tau > 0.0 && self.fdat.tau <= 10.0,
            "fdat.tau",
            "must be in (0, 10] s",
        )?;
        check(
            self.fdat.approach_time.is_finite() && (0.0..=10.0).contains(&self.fdat.approach_time),
            "fdat.approach_time",
            "must be in [0, 10] s",
        )?;
        for (name, w) in [
            ("fdat.w_u", self.fdat.w_u),
            ("fdat.w_d", self.fdat.w_d),
            ("fdat.w_r", self.fdat.w_r),
        ] {
            if let Some(w) = w {
                check(
                    w.is_finite() && (0.0..=1e6).contains(&w),
                    name,
                    "must be in [0, 1e6]",
                )?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn empty_config_takes_the_papers_defaults() {
        let c = EnvConfig::from_json(&json!({})).expect("defaults");
        assert_eq!(c.max_steps, 30);
        assert!(c.terminate_on_success);
        assert_eq!(
            c.weights,
            Weights {
                w_u: 1.0,
                w_d: 0.001,
                w_r: 0.01
            }
        );
        assert_eq!(c.target_range.flexion_deg, [-16.0, 52.0]);
        assert_eq!(c.target_sampling, TargetSampling::Holdable);
        assert_eq!(c.strength, Strength::Paper);
    }

    #[test]
    fn unknown_and_out_of_range_keys_name_the_field() {
        let e = EnvConfig::from_json(&json!({"max_stepz": 3})).expect_err("unknown");
        assert_eq!(e.field, "config.max_stepz");
        let e = EnvConfig::from_json(&json!({"weights": {"w_u": -1.0}})).expect_err("negative");
        assert_eq!(e.field, "config.weights.w_u");
        let e = EnvConfig::from_json(&json!({"target_range": {"flexion_deg": [10, -10]}}))
            .expect_err("order");
        assert_eq!(e.field, "config.target_range.flexion_deg");
        let e = EnvConfig::from_json(&json!({"observation": "everything"})).expect_err("enum");
        assert!(e.message.contains("unknown variant"), "{}", e.message);
    }
}
