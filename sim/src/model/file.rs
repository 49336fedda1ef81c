//! The on-disk model format (JSON, versioned), as plain serde structs.
//!
//! This module only describes the file; [`super::Model::from_file`] validates it and builds the
//! flat, typed arrays the physics uses. The schema is documented for people in `models/README.md`;
//! keep the two in step. Unknown keys are rejected so that a misspelt field is an error, not a
//! silently ignored setting.

use serde::{Deserialize, Serialize};

/// The value of [`ModelFile::format`].
pub const FORMAT_NAME: &str = "artisynth-rl-model";
/// The schema version this crate reads.
pub const FORMAT_VERSION: u32 = 1;

/// A whole model file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// Always [`FORMAT_NAME`].
    pub format: String,
    /// Schema version, [`FORMAT_VERSION`].
    pub version: u32,
    /// Model name, e.g. `lumbar-spine`.
    pub name: String,
    /// One-paragraph description for people.
    #[serde(default)]
    pub description: String,
    /// Where the data comes from and under which licence.
    #[serde(default)]
    pub attribution: String,
    /// Gravity in the world frame, m/s^2.
    pub gravity: [f64; 3],
    /// Simulation step, s.
    pub timestep: f64,
    /// Bodies; the world frame is the frame of the first fixed body.
    pub bodies: Vec<BodySpec>,
    /// 6-D frame springs between pairs of bodies.
    #[serde(default)]
    pub springs: Vec<FrameSpringSpec>,
    /// Constant external point forces (head load, intra-abdominal pressure).
    #[serde(default)]
    pub loads: Vec<LoadSpec>,
    /// Wrapping surfaces that muscle paths may wrap over.
    #[serde(default)]
    pub wrap_surfaces: Vec<WrapSurfaceSpec>,
    /// Muscle groups with the group-level architecture used to derive fiber and tendon lengths.
    #[serde(default)]
    pub muscle_groups: Vec<MuscleGroupSpec>,
    /// Muscle fascicles, one actuator each, in action order.
    #[serde(default)]
    pub muscles: Vec<MuscleSpec>,
    /// Parameters shared by every muscle.
    #[serde(default)]
    pub muscle_defaults: MuscleDefaults,
}

/// How a body moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BodyKind {
    /// Never moves (sacrum/pelvis, ground).
    Fixed,
    /// Six degrees of freedom, integrated by the physics.
    Dynamic,
    /// Moves with another body by a kinematic rule ([`KinematicCoupling`]), no dynamics.
    Kinematic,
}

/// One rigid body, given in its reference pose.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodySpec {
    /// Unique name (`sacrum`, `L5`, ..., `L1`, `abdomen`).
    pub name: String,
    /// Fixed, dynamic or kinematic.
    pub kind: BodyKind,
    /// World position of the body-frame origin in the reference pose, m.
    pub position: [f64; 3],
    /// World orientation of the body frame in the reference pose, unit quaternion (w, x, y, z).
    pub orientation: [f64; 4],
    /// Mass, kg (must be > 0 for dynamic bodies).
    #[serde(default)]
    pub mass: f64,
    /// Centre of mass in body coordinates, m.
    #[serde(default)]
    pub com: [f64; 3],
    /// Inertia about the centre of mass in body axes, kg m^2: (Ixx, Iyy, Izz, Ixy, Ixz, Iyz).
    #[serde(default)]
    pub inertia: [f64; 6],
    /// The rule a kinematic body follows (required for, and only for, kinematic bodies).
    #[serde(default)]
    pub coupling: Option<KinematicCoupling>,
}

/// Pose rule of a kinematic body: `X = X_parent * T(offset) * R(axis, ratio * theta)`, where theta
/// is one rotation-vector component (radians, in the spring's parent frame) of a frame spring.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KinematicCoupling {
    /// The body it rides on.
    pub parent: String,
    /// Origin of this body in the parent's frame, m.
    pub offset: [f64; 3],
    /// Extra rotation axis, in the parent's frame (unit vector).
    pub axis: [f64; 3],
    /// The frame spring whose rotation drives the extra rotation.
    pub spring: String,
    /// Which rotation-vector component of that spring (0 = x, 1 = y, 2 = z).
    pub component: usize,
    /// Ratio of the extra rotation to the spring's rotation component.
    pub ratio: f64,
}

/// An asymmetric cubic moment curve M(theta) = (p1 theta^2 + p2 |theta| + p3) theta, theta in
/// degrees, M in N m; `positive` applies for theta >= 0, `negative` for theta < 0.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CubicMoment {
    /// (p1, p2, p3) for positive angles.
    pub positive: [f64; 3],
    /// (p1, p2, p3) for negative angles.
    pub negative: [f64; 3],
}

/// A massless 6-D spring between `parent` and `child` at a joint centre.
///
/// The child's frame offset from the parent is measured at the spring's attachment frames (both
/// at `position`, aligned with the world axes in the reference pose). Translations and the
/// rotation vector of the relative rotation are expressed in the parent's attachment frame.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameSpringSpec {
    /// Unique name, e.g. `L5_S1`.
    pub name: String,
    /// Parent body (closer to the sacrum).
    pub parent: String,
    /// Child body.
    pub child: String,
    /// World position of the joint centre in the reference pose, m.
    pub position: [f64; 3],
    /// Translational stiffness along the parent frame's x, y, z, N/m.
    pub translational_stiffness: [f64; 3],
    /// Translational damping along x, y, z, N s/m.
    #[serde(default)]
    pub translational_damping: [f64; 3],
    /// Rotational moment curves about x, y, z of the parent frame.
    pub rotational: [CubicMoment; 3],
    /// Rotational damping about x, y, z, N m s/rad.
    #[serde(default)]
    pub rotational_damping: [f64; 3],
}

/// In which frame a load's force vector is given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LoadFrame {
    /// Fixed direction in the world (a weight).
    World,
    /// Rotates with the body (intra-abdominal pressure).
    Body,
}

/// A constant point force on a body.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadSpec {
    /// Name, e.g. `head_load`.
    pub name: String,
    /// Body it acts on.
    pub body: String,
    /// Application point in body coordinates, m.
    pub point: [f64; 3],
    /// Force, N, in `frame`.
    pub force: [f64; 3],
    /// World or body frame.
    pub frame: LoadFrame,
}

/// Shape of a wrapping surface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WrapKind {
    /// Infinite cylinder about the surface frame's z axis.
    Cylinder,
    /// Sphere about the surface frame's origin.
    Sphere,
}

/// A wrapping surface fixed to a body.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WrapSurfaceSpec {
    /// Unique name.
    pub name: String,
    /// Body it is fixed to.
    pub body: String,
    /// Cylinder or sphere.
    pub kind: WrapKind,
    /// Centre in body coordinates, m.
    pub position: [f64; 3],
    /// Orientation in body coordinates (w, x, y, z); a cylinder's axis is the local z.
    pub orientation: [f64; 4],
    /// Radius, m.
    pub radius: f64,
}

/// Group-level muscle architecture (docs/model.md, Muscles).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MuscleGroupSpec {
    /// Short name, e.g. `RA`.
    pub name: String,
    /// Long name for people.
    #[serde(default)]
    pub description: String,
    /// Resting sarcomere length in the reference pose, um (optimal is 2.8 um).
    pub sarcomere_length_um: f64,
    /// Tendon slack length over optimal fiber length.
    pub tendon_ratio: f64,
    /// Pennation angle at optimal fiber length, degrees.
    pub pennation_deg: f64,
}

/// Body side of a fascicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// Subject's left (negative z).
    Left,
    /// Subject's right (positive z).
    Right,
    /// On the midline or not sided.
    Center,
}

/// One element of a muscle path.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum PathElementSpec {
    /// A fixed via point (origin, insertion or via point) on a body.
    Point {
        /// Body the point is fixed to.
        body: String,
        /// Position in body coordinates, m.
        position: [f64; 3],
    },
    /// Wrap over a surface between the neighbouring points (never first or last).
    Wrap {
        /// Name of the wrap surface.
        surface: String,
        /// Optional side point in the surface's body coordinates: the path wraps on this side.
        #[serde(default)]
        side: Option<[f64; 3]>,
    },
}

/// One muscle fascicle (one actuator).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MuscleSpec {
    /// Unique name, e.g. `Ps_L1_VB_r`.
    pub name: String,
    /// Group name (one of `muscle_groups`).
    pub group: String,
    /// Body side.
    pub side: Side,
    /// Maximum isometric force, N (before `muscle_defaults.force_scale`).
    pub max_force: f64,
    /// Path from origin to insertion: at least two points; wraps between points.
    pub path: Vec<PathElementSpec>,
    /// Optimal fiber length, m; derived from the group when absent.
    #[serde(default)]
    pub optimal_fiber_length: Option<f64>,
    /// Tendon slack length, m; derived from the group when absent.
    #[serde(default)]
    pub tendon_slack_length: Option<f64>,
    /// Pennation at optimal length, degrees; the group's when absent.
    #[serde(default)]
    pub pennation_deg: Option<f64>,
}

/// Parameters shared by all muscles of a model.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MuscleDefaults {
    /// Activation time constant, s (10 ms).
    pub activation_time: f64,
    /// Deactivation time constant, s (40 ms).
    pub deactivation_time: f64,
    /// Maximum contraction velocity, optimal fiber lengths per second (10).
    pub max_contraction_velocity: f64,
    /// Multiplier on every `max_force` (1.0 = MyoTorso forces).
    pub force_scale: f64,
    /// The tendon the step uses: `"rigid"` (default) or `"compliant"` (Millard's tendon curve,
    /// quasi-static equilibrium; `sim::muscle::compliant_tendon_parts`).
    pub tendon: TendonModel,
}

/// Which tendon the muscles have.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TendonModel {
    /// Inextensible: the fiber takes the whole path length beyond the slack length.
    #[default]
    Rigid,
    /// Millard's tendon force-length curve (4.9 % strain at Fmax); the fiber at the static
    /// equilibrium of tendon and fiber.
    Compliant,
}

impl Default for MuscleDefaults {
    fn default() -> Self {
        Self {
            activation_time: 0.010,
            deactivation_time: 0.040,
            max_contraction_velocity: 10.0,
            force_scale: 1.0,
            tendon: TendonModel::Rigid,
        }
    }
}
