//! The immutable, validated model: flat per-kind arrays with typed ids, shared as `Arc<Model>`.
//!
//! A [`Model`] is built once from a [`file::ModelFile`] (JSON) by [`Model::from_file`], which
//! checks every reference and value and reports the first problem with the field's path. The
//! shipped models are embedded in the binary ([`builtin`]).

pub mod builtin;
pub(crate) mod derived;
pub mod file;
pub mod strength;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::Serialize;
use std::collections::HashMap;

pub use file::{BodyKind, LoadFrame, ModelFile, Side, WrapKind};

use crate::math::quat_from_wxyz;

/// Index of a body in [`Model::bodies`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct BodyId(pub usize);

/// Index of a muscle (and of its excitation in an action) in [`Model::muscles`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct MuscleId(pub usize);

/// Index of a frame spring in [`Model::springs`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct SpringId(pub usize);

/// Index of a wrapping surface in [`Model::wraps`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub struct WrapId(pub usize);

/// A model file that cannot be used, with the path of the offending field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// The text is not JSON of the expected shape (serde's message names the field and line).
    #[error("model file does not parse: {0}")]
    Parse(String),
    /// A field has a bad value or refers to something that does not exist.
    #[error("model field `{field}`: {message}")]
    Invalid {
        /// Path of the field, e.g. `muscles[12].path[0].body`.
        field: String,
        /// What is wrong with it.
        message: String,
    },
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> ModelError {
    ModelError::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

/// Rigid bodies, one entry per body in file order.
#[derive(Debug, Clone)]
pub struct Bodies {
    /// Body names.
    pub name: Vec<String>,
    /// Fixed, dynamic or kinematic.
    pub kind: Vec<BodyKind>,
    /// World position of the body origin in the reference pose, m.
    pub ref_position: Vec<Vector3<f64>>,
    /// World orientation in the reference pose.
    pub ref_orientation: Vec<UnitQuaternion<f64>>,
    /// Mass, kg.
    pub mass: Vec<f64>,
    /// Centre of mass in body coordinates, m.
    pub com: Vec<Vector3<f64>>,
    /// Inertia about the centre of mass in body axes, kg m^2.
    pub inertia: Vec<Matrix3<f64>>,
    /// Index among the dynamic bodies (their velocity block in the system), if dynamic.
    pub dof_index: Vec<Option<usize>>,
}

/// A kinematic body's pose rule (see [`file::KinematicCoupling`]).
#[derive(Debug, Clone)]
pub struct Coupling {
    /// The kinematic body.
    pub body: BodyId,
    /// The body it rides on.
    pub parent: BodyId,
    /// Origin offset in the parent's frame, m.
    pub offset: Vector3<f64>,
    /// Extra rotation axis in the parent's frame (unit).
    pub axis: Vector3<f64>,
    /// Spring whose rotation-vector component drives the extra rotation.
    pub spring: SpringId,
    /// Which component (0, 1, 2).
    pub component: usize,
    /// Extra rotation = ratio * that component.
    pub ratio: f64,
}

/// Frame springs, flat arrays.
#[derive(Debug, Clone)]
pub struct Springs {
    /// Spring names.
    pub name: Vec<String>,
    /// Parent body.
    pub parent: Vec<BodyId>,
    /// Child body.
    pub child: Vec<BodyId>,
    /// Attachment origin in parent body coordinates.
    pub parent_offset: Vec<Vector3<f64>>,
    /// Attachment frame orientation relative to the parent body.
    pub parent_rotation: Vec<UnitQuaternion<f64>>,
    /// Attachment origin in child body coordinates.
    pub child_offset: Vec<Vector3<f64>>,
    /// Attachment frame orientation relative to the child body.
    pub child_rotation: Vec<UnitQuaternion<f64>>,
    /// Translational stiffness along the attachment axes, N/m.
    pub stiffness: Vec<Vector3<f64>>,
    /// Translational damping, N s/m.
    pub damping: Vec<Vector3<f64>>,
    /// Moment curves about x, y, z.
    pub moment: Vec<[file::CubicMoment; 3]>,
    /// Rotational damping, N m s/rad.
    pub rot_damping: Vec<Vector3<f64>>,
}

/// Constant point loads.
#[derive(Debug, Clone)]
pub struct Load {
    /// Name.
    pub name: String,
    /// Body it acts on.
    pub body: BodyId,
    /// Point in body coordinates.
    pub point: Vector3<f64>,
    /// Force, N, in `frame`.
    pub force: Vector3<f64>,
    /// World-fixed or body-fixed direction.
    pub frame: LoadFrame,
}

/// A wrapping surface.
#[derive(Debug, Clone)]
pub struct WrapSurface {
    /// Name.
    pub name: String,
    /// Body it is fixed to.
    pub body: BodyId,
    /// Cylinder or sphere.
    pub kind: WrapKind,
    /// Centre in body coordinates.
    pub position: Vector3<f64>,
    /// Orientation in body coordinates (cylinder axis = local z).
    pub rotation: UnitQuaternion<f64>,
    /// Radius, m.
    pub radius: f64,
}

/// One element of a muscle path, with ids resolved.
#[derive(Debug, Clone, Copy)]
pub enum PathElement {
    /// A fixed point on a body (body coordinates).
    Point {
        /// Body.
        body: BodyId,
        /// Position in body coordinates.
        local: Vector3<f64>,
    },
    /// Wrap over a surface between the neighbouring points.
    Wrap {
        /// Surface.
        surface: WrapId,
        /// Side point in the surface's own frame, if any.
        side: Option<Vector3<f64>>,
    },
}

/// A muscle group with its architecture.
#[derive(Debug, Clone, Serialize)]
pub struct MuscleGroup {
    /// Short name (`RA`, `MF`, ...).
    pub name: String,
    /// Long name.
    pub description: String,
    /// Resting sarcomere length, um.
    pub sarcomere_length_um: f64,
    /// Tendon slack over optimal fiber length.
    pub tendon_ratio: f64,
    /// Pennation at optimal length, degrees.
    pub pennation_deg: f64,
}

/// Muscles, flat arrays indexed by [`MuscleId`].
#[derive(Debug, Clone)]
pub struct Muscles {
    /// Names.
    pub name: Vec<String>,
    /// Group index into [`Model::groups`].
    pub group: Vec<usize>,
    /// Body side.
    pub side: Vec<Side>,
    /// Maximum isometric force, N (force scale applied).
    pub max_force: Vec<f64>,
    /// Optimal fiber length, m.
    pub optimal_fiber_length: Vec<f64>,
    /// Tendon slack length, m.
    pub tendon_slack_length: Vec<f64>,
    /// Pennation at optimal length, rad.
    pub pennation: Vec<f64>,
    /// Path length in the reference pose, m.
    pub ref_length: Vec<f64>,
    /// Fiber height Lopt sin(pennation), constant while the fiber shortens, m.
    pub fiber_height: Vec<f64>,
    /// First path element of muscle i is `path[path_start[i]]`; `path_start` has n + 1 entries.
    pub path_start: Vec<usize>,
    /// All path elements, muscle after muscle.
    pub path: Vec<PathElement>,
}

impl Muscles {
    /// Number of muscles.
    pub fn len(&self) -> usize {
        self.name.len()
    }
    /// True when the model has no muscles.
    pub fn is_empty(&self) -> bool {
        self.name.is_empty()
    }
    /// Path elements of one muscle.
    pub fn path_of(&self, m: usize) -> &[PathElement] {
        &self.path[self.path_start[m]..self.path_start[m + 1]]
    }
}

/// A validated model. Immutable; share it as `Arc<Model>`.
#[derive(Debug, Clone)]
pub struct Model {
    /// Name, e.g. `lumbar-spine`.
    pub name: String,
    /// Description for people.
    pub description: String,
    /// Attribution of the data.
    pub attribution: String,
    /// Default time step, s.
    pub timestep: f64,
    /// Gravity, m/s^2, world frame.
    pub gravity: Vector3<f64>,
    /// Bodies.
    pub bodies: Bodies,
    /// Dynamic bodies in system order (`bodies.dof_index[dynamic[k]] == Some(k)`).
    pub dynamic: Vec<BodyId>,
    /// Kinematic-body rules, in dependency order.
    pub couplings: Vec<Coupling>,
    /// Frame springs.
    pub springs: Springs,
    /// Loads.
    pub loads: Vec<Load>,
    /// Wrap surfaces.
    pub wraps: Vec<WrapSurface>,
    /// Muscle groups.
    pub groups: Vec<MuscleGroup>,
    /// Muscles.
    pub muscles: Muscles,
    /// Shared muscle parameters.
    pub muscle_defaults: file::MuscleDefaults,
    /// The file this model was built from (served by `GET /models/{name}`, hashed by policies).
    pub source: ModelFile,
}

fn vec3(v: [f64; 3], field: &str) -> Result<Vector3<f64>, ModelError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(Vector3::new(v[0], v[1], v[2]))
    } else {
        Err(invalid(field, "must be finite numbers"))
    }
}

fn finite(x: f64, field: &str) -> Result<f64, ModelError> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(invalid(field, "must be a finite number"))
    }
}

fn positive(x: f64, field: &str) -> Result<f64, ModelError> {
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(invalid(field, format!("must be > 0 (got {x})")))
    }
}

fn nonneg3(v: [f64; 3], field: &str) -> Result<Vector3<f64>, ModelError> {
    let out = vec3(v, field)?;
    if out.iter().any(|x| *x < 0.0) {
        return Err(invalid(field, "must be >= 0"));
    }
    Ok(out)
}

fn quat(q: [f64; 4], field: &str) -> Result<UnitQuaternion<f64>, ModelError> {
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    if !n.is_finite() || (n - 1.0).abs() > 1e-6 {
        return Err(invalid(
            field,
            format!("must be a unit quaternion (w, x, y, z), norm {n}"),
        ));
    }
    quat_from_wxyz(q).ok_or_else(|| invalid(field, "must be a unit quaternion (w, x, y, z)"))
}

impl Model {
    /// Parse and validate a model from JSON text.
    pub fn from_json(text: &str) -> Result<Model, ModelError> {
        let file: ModelFile =
            serde_json::from_str(text).map_err(|e| ModelError::Parse(e.to_string()))?;
        Model::from_file(file)
    }

    /// Validate a parsed model file and build the model.
    pub fn from_file(file: ModelFile) -> Result<Model, ModelError> {
        if file.format != file::FORMAT_NAME {
            return Err(invalid(
                "format",
                format!("must be \"{}\"", file::FORMAT_NAME),
            ));
        }
        if file.version != file::FORMAT_VERSION {
            return Err(invalid(
                "version",
                format!(
                    "unsupported version {} (this build reads {})",
                    file.version,
                    file::FORMAT_VERSION
                ),
            ));
        }
        if file.name.trim().is_empty() {
            return Err(invalid("name", "must not be empty"));
        }
        let timestep = positive(file.timestep, "timestep")?;
        if timestep > 0.1 {
            return Err(invalid("timestep", "must be at most 0.1 s"));
        }
        let gravity = vec3(file.gravity, "gravity")?;

        // Bodies.
        if file.bodies.is_empty() {
            return Err(invalid("bodies", "must list at least one body"));
        }
        if file.bodies[0].kind != BodyKind::Fixed {
            return Err(invalid(
                "bodies[0].kind",
                "the first body must be fixed (it defines the world frame)",
            ));
        }
        let mut body_ids: HashMap<&str, BodyId> = HashMap::new();
        let nb = file.bodies.len();
        let mut bodies = Bodies {
            name: Vec::with_capacity(nb),
            kind: Vec::with_capacity(nb),
            ref_position: Vec::with_capacity(nb),
            ref_orientation: Vec::with_capacity(nb),
            mass: Vec::with_capacity(nb),
            com: Vec::with_capacity(nb),
            inertia: Vec::with_capacity(nb),
            dof_index: Vec::with_capacity(nb),
        };
        let mut dynamic = Vec::new();
        for (i, b) in file.bodies.iter().enumerate() {
            let f = |s: &str| format!("bodies[{i}].{s}");
            if b.name.trim().is_empty() {
                return Err(invalid(f("name"), "must not be empty"));
            }
            if body_ids.insert(b.name.as_str(), BodyId(i)).is_some() {
                return Err(invalid(
                    f("name"),
                    format!("duplicate body name `{}`", b.name),
                ));
            }
            let pos = vec3(b.position, &f("position"))?;
            let rot = quat(b.orientation, &f("orientation"))?;
            let com = vec3(b.com, &f("com"))?;
            let [ixx, iyy, izz, ixy, ixz, iyz] = b.inertia;
            for (k, v) in b.inertia.iter().enumerate() {
                finite(*v, &format!("bodies[{i}].inertia[{k}]"))?;
            }
            let inertia = Matrix3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz);
            let mass = finite(b.mass, &f("mass"))?;
            if mass < 0.0 {
                return Err(invalid(f("mass"), format!("must be >= 0 (got {mass})")));
            }
            let mut dof = None;
            match b.kind {
                BodyKind::Dynamic => {
                    positive(mass, &f("mass"))?;
                    let eig = inertia.symmetric_eigenvalues();
                    if eig.iter().any(|e| *e <= 0.0) {
                        return Err(invalid(
                            f("inertia"),
                            "must be positive definite for a dynamic body",
                        ));
                    }
                    // Triangle inequality of principal moments (physically realizable body).
                    let (a, bb, c) = (eig[0], eig[1], eig[2]);
                    let tol = 1e-9 * (a + bb + c);
                    if a + bb + tol < c || a + c + tol < bb || bb + c + tol < a {
                        return Err(invalid(
                            f("inertia"),
                            "principal moments violate the triangle inequality",
                        ));
                    }
                    if b.coupling.is_some() {
                        return Err(invalid(
                            f("coupling"),
                            "only kinematic bodies have a coupling",
                        ));
                    }
                    dof = Some(dynamic.len());
                    dynamic.push(BodyId(i));
                }
                BodyKind::Kinematic => {
                    if b.coupling.is_none() {
                        return Err(invalid(f("coupling"), "a kinematic body needs a coupling"));
                    }
                }
                BodyKind::Fixed => {
                    if b.coupling.is_some() {
                        return Err(invalid(
                            f("coupling"),
                            "only kinematic bodies have a coupling",
                        ));
                    }
                }
            }
            bodies.name.push(b.name.clone());
            bodies.kind.push(b.kind);
            bodies.ref_position.push(pos);
            bodies.ref_orientation.push(rot);
            bodies.mass.push(mass);
            bodies.com.push(com);
            bodies.inertia.push(inertia);
            bodies.dof_index.push(dof);
        }
        if dynamic.is_empty() {
            return Err(invalid("bodies", "must contain at least one dynamic body"));
        }
        let body = |name: &str, field: String| -> Result<BodyId, ModelError> {
            body_ids
                .get(name)
                .copied()
                .ok_or_else(|| invalid(field, format!("no body named `{name}`")))
        };

        // Springs.
        let ns = file.springs.len();
        let mut springs = Springs {
            name: Vec::with_capacity(ns),
            parent: Vec::with_capacity(ns),
            child: Vec::with_capacity(ns),
            parent_offset: Vec::with_capacity(ns),
            parent_rotation: Vec::with_capacity(ns),
            child_offset: Vec::with_capacity(ns),
            child_rotation: Vec::with_capacity(ns),
            stiffness: Vec::with_capacity(ns),
            damping: Vec::with_capacity(ns),
            moment: Vec::with_capacity(ns),
            rot_damping: Vec::with_capacity(ns),
        };
        let mut spring_ids: HashMap<&str, SpringId> = HashMap::new();
        for (i, s) in file.springs.iter().enumerate() {
            let f = |x: &str| format!("springs[{i}].{x}");
            if spring_ids.insert(s.name.as_str(), SpringId(i)).is_some() {
                return Err(invalid(
                    f("name"),
                    format!("duplicate spring name `{}`", s.name),
                ));
            }
            let p = body(&s.parent, f("parent"))?;
            let c = body(&s.child, f("child"))?;
            if p == c {
                return Err(invalid(
                    f("child"),
                    "a spring must join two different bodies",
                ));
            }
            let pos = vec3(s.position, &f("position"))?;
            let rp = bodies.ref_orientation[p.0];
            let rc = bodies.ref_orientation[c.0];
            springs.name.push(s.name.clone());
            springs.parent.push(p);
            springs.child.push(c);
            springs
                .parent_offset
                .push(rp.inverse() * (pos - bodies.ref_position[p.0]));
            springs
                .child_offset
                .push(rc.inverse() * (pos - bodies.ref_position[c.0]));
            // Attachment frames are world-aligned in the reference pose.
            springs.parent_rotation.push(rp.inverse());
            springs.child_rotation.push(rc.inverse());
            springs.stiffness.push(nonneg3(
                s.translational_stiffness,
                &f("translational_stiffness"),
            )?);
            springs.damping.push(nonneg3(
                s.translational_damping,
                &f("translational_damping"),
            )?);
            springs
                .rot_damping
                .push(nonneg3(s.rotational_damping, &f("rotational_damping"))?);
            for (k, m) in s.rotational.iter().enumerate() {
                for (j, v) in m.positive.iter().chain(m.negative.iter()).enumerate() {
                    finite(*v, &format!("springs[{i}].rotational[{k}][{j}]"))?;
                }
            }
            springs.moment.push(s.rotational);
        }

        // Kinematic couplings (resolved in file order; a parent must come earlier or be non-kinematic).
        let mut couplings = Vec::new();
        for (i, b) in file.bodies.iter().enumerate() {
            let Some(c) = &b.coupling else { continue };
            let f = |x: &str| format!("bodies[{i}].coupling.{x}");
            let parent = body(&c.parent, f("parent"))?;
            if parent.0 == i {
                return Err(invalid(f("parent"), "a body cannot ride on itself"));
            }
            if bodies.kind[parent.0] == BodyKind::Kinematic && parent.0 > i {
                return Err(invalid(
                    f("parent"),
                    "a kinematic parent must be listed before its child",
                ));
            }
            let spring = spring_ids
                .get(c.spring.as_str())
                .copied()
                .ok_or_else(|| invalid(f("spring"), format!("no spring named `{}`", c.spring)))?;
            if c.component > 2 {
                return Err(invalid(f("component"), "must be 0, 1 or 2"));
            }
            let axis = vec3(c.axis, &f("axis"))?;
            if (axis.norm() - 1.0).abs() > 1e-6 {
                return Err(invalid(f("axis"), "must be a unit vector"));
            }
            couplings.push(Coupling {
                body: BodyId(i),
                parent,
                offset: vec3(c.offset, &f("offset"))?,
                axis,
                spring,
                component: c.component,
                ratio: finite(c.ratio, &f("ratio"))?,
            });
        }

        // Loads.
        let mut loads = Vec::new();
        for (i, l) in file.loads.iter().enumerate() {
            let f = |x: &str| format!("loads[{i}].{x}");
            let lb = body(&l.body, f("body"))?;
            if bodies.kind[lb.0] != BodyKind::Dynamic {
                return Err(invalid(f("body"), "loads act on dynamic bodies"));
            }
            loads.push(Load {
                name: l.name.clone(),
                body: lb,
                point: vec3(l.point, &f("point"))?,
                force: vec3(l.force, &f("force"))?,
                frame: l.frame,
            });
        }

        // Wrap surfaces.
        let mut wrap_ids: HashMap<&str, WrapId> = HashMap::new();
        let mut wraps = Vec::new();
        for (i, w) in file.wrap_surfaces.iter().enumerate() {
            let f = |x: &str| format!("wrap_surfaces[{i}].{x}");
            if wrap_ids.insert(w.name.as_str(), WrapId(i)).is_some() {
                return Err(invalid(
                    f("name"),
                    format!("duplicate wrap surface `{}`", w.name),
                ));
            }
            wraps.push(WrapSurface {
                name: w.name.clone(),
                body: body(&w.body, f("body"))?,
                kind: w.kind,
                position: vec3(w.position, &f("position"))?,
                rotation: quat(w.orientation, &f("orientation"))?,
                radius: positive(w.radius, &f("radius"))?,
            });
        }

        // Groups.
        let mut group_ids: HashMap<&str, usize> = HashMap::new();
        let mut groups = Vec::new();
        for (i, g) in file.muscle_groups.iter().enumerate() {
            let f = |x: &str| format!("muscle_groups[{i}].{x}");
            if group_ids.insert(g.name.as_str(), i).is_some() {
                return Err(invalid(f("name"), format!("duplicate group `{}`", g.name)));
            }
            positive(g.sarcomere_length_um, &f("sarcomere_length_um"))?;
            if !(g.tendon_ratio.is_finite() && g.tendon_ratio >= 0.0) {
                return Err(invalid(f("tendon_ratio"), "must be >= 0"));
            }
            if !(g.pennation_deg.is_finite() && (0.0..60.0).contains(&g.pennation_deg)) {
                return Err(invalid(f("pennation_deg"), "must be in [0, 60) degrees"));
            }
            groups.push(MuscleGroup {
                name: g.name.clone(),
                description: g.description.clone(),
                sarcomere_length_um: g.sarcomere_length_um,
                tendon_ratio: g.tendon_ratio,
                pennation_deg: g.pennation_deg,
            });
        }

        // Muscle defaults.
        let md = file.muscle_defaults;
        positive(md.activation_time, "muscle_defaults.activation_time")?;
        positive(md.deactivation_time, "muscle_defaults.deactivation_time")?;
        positive(
            md.max_contraction_velocity,
            "muscle_defaults.max_contraction_velocity",
        )?;
        positive(md.force_scale, "muscle_defaults.force_scale")?;

        // Muscles.
        let nm = file.muscles.len();
        let mut muscles = Muscles {
            name: Vec::with_capacity(nm),
            group: Vec::with_capacity(nm),
            side: Vec::with_capacity(nm),
            max_force: Vec::with_capacity(nm),
            optimal_fiber_length: Vec::with_capacity(nm),
            tendon_slack_length: Vec::with_capacity(nm),
            pennation: Vec::with_capacity(nm),
            ref_length: Vec::with_capacity(nm),
            fiber_height: Vec::with_capacity(nm),
            path_start: Vec::with_capacity(nm + 1),
            path: Vec::new(),
        };
        let mut muscle_names: HashMap<&str, usize> = HashMap::new();
        for (i, m) in file.muscles.iter().enumerate() {
            let f = |x: &str| format!("muscles[{i}].{x}");
            if muscle_names.insert(m.name.as_str(), i).is_some() {
                return Err(invalid(f("name"), format!("duplicate muscle `{}`", m.name)));
            }
            let g = *group_ids
                .get(m.group.as_str())
                .ok_or_else(|| invalid(f("group"), format!("no muscle group `{}`", m.group)))?;
            let fmax = positive(m.max_force, &f("max_force"))? * md.force_scale;
            if m.path.len() < 2 {
                return Err(invalid(
                    f("path"),
                    "needs at least an origin and an insertion point",
                ));
            }
            muscles.path_start.push(muscles.path.len());
            let last = m.path.len() - 1;
            let mut prev_wrap = false;
            for (k, e) in m.path.iter().enumerate() {
                let fe = |x: &str| format!("muscles[{i}].path[{k}].{x}");
                match e {
                    file::PathElementSpec::Point { body: b, position } => {
                        muscles.path.push(PathElement::Point {
                            body: body(b, fe("body"))?,
                            local: vec3(*position, &fe("position"))?,
                        });
                        prev_wrap = false;
                    }
                    file::PathElementSpec::Wrap { surface, side } => {
                        if k == 0 || k == last {
                            return Err(invalid(
                                format!("muscles[{i}].path[{k}]"),
                                "a wrap must lie between two points",
                            ));
                        }
                        if prev_wrap {
                            return Err(invalid(
                                format!("muscles[{i}].path[{k}]"),
                                "two wraps in a row are not supported",
                            ));
                        }
                        let w = *wrap_ids.get(surface.as_str()).ok_or_else(|| {
                            invalid(fe("surface"), format!("no wrap surface `{surface}`"))
                        })?;
                        // Side points are given in the surface body's coordinates; store them in
                        // the surface's own frame.
                        let side = match side {
                            Some(s) => {
                                let s = vec3(*s, &fe("side"))?;
                                let ws = &wraps[w.0];
                                Some(ws.rotation.inverse() * (s - ws.position))
                            }
                            None => None,
                        };
                        muscles.path.push(PathElement::Wrap { surface: w, side });
                        prev_wrap = true;
                    }
                }
            }
            let pen_deg = match m.pennation_deg {
                Some(p) if !(p.is_finite() && (0.0..60.0).contains(&p)) => {
                    return Err(invalid(f("pennation_deg"), "must be in [0, 60) degrees"));
                }
                Some(p) => p,
                None => groups[g].pennation_deg,
            };
            if let Some(l) = m.optimal_fiber_length {
                positive(l, &f("optimal_fiber_length"))?;
            }
            if let Some(l) = m.tendon_slack_length {
                if !(l.is_finite() && l >= 0.0) {
                    return Err(invalid(f("tendon_slack_length"), "must be >= 0"));
                }
            }
            muscles.name.push(m.name.clone());
            muscles.group.push(g);
            muscles.side.push(m.side);
            muscles.max_force.push(fmax);
            muscles.pennation.push(pen_deg.to_radians());
            muscles
                .optimal_fiber_length
                .push(m.optimal_fiber_length.unwrap_or(f64::NAN));
            muscles
                .tendon_slack_length
                .push(m.tendon_slack_length.unwrap_or(f64::NAN));
            muscles.ref_length.push(f64::NAN);
            muscles.fiber_height.push(f64::NAN);
        }
        muscles.path_start.push(muscles.path.len());

        let mut model = Model {
            name: file.name.clone(),
            description: file.description.clone(),
            attribution: file.attribution.clone(),
            timestep,
            gravity,
            bodies,
            dynamic,
            couplings,
            springs,
            loads,
            wraps,
            groups,
            muscles,
            muscle_defaults: md,
            source: file,
        };
        model.derive_muscle_lengths()?;
        Ok(model)
    }

    /// Fill optimal fiber and tendon slack lengths from the reference-pose path lengths
    /// (docs/model.md, Muscles): `l0 = Lopt (SL / 2.8) cos(alpha) + Ls`, `Ls = rho Lopt`, so
    /// `Lopt = l0 / ((SL / 2.8) cos(alpha) + rho)`. Values given explicitly in the file win.
    fn derive_muscle_lengths(&mut self) -> Result<(), ModelError> {
        let poses = crate::kinematics::reference_poses(self);
        let mut scratch = crate::path::PathScratch::default();
        for m in 0..self.muscles.len() {
            let l0 = crate::path::muscle_length(self, &poses, m, &mut scratch);
            if !(l0.is_finite() && l0 > 0.0) {
                return Err(invalid(
                    format!("muscles[{m}].path"),
                    "has zero length in the reference pose",
                ));
            }
            self.muscles.ref_length[m] = l0;
            let g = &self.groups[self.muscles.group[m]];
            let cos_a = self.muscles.pennation[m].cos();
            let derived_lopt = l0 / ((g.sarcomere_length_um / 2.8) * cos_a + g.tendon_ratio);
            let lopt = if self.muscles.optimal_fiber_length[m].is_nan() {
                derived_lopt
            } else {
                self.muscles.optimal_fiber_length[m]
            };
            self.muscles.optimal_fiber_length[m] = lopt;
            self.muscles.fiber_height[m] = lopt * self.muscles.pennation[m].sin();
            if self.muscles.tendon_slack_length[m].is_nan() {
                self.muscles.tendon_slack_length[m] = g.tendon_ratio * lopt;
            }
        }
        Ok(())
    }

    /// Number of dynamic bodies.
    pub fn num_dynamic(&self) -> usize {
        self.dynamic.len()
    }

    /// Number of velocity degrees of freedom (6 per dynamic body).
    pub fn nv(&self) -> usize {
        6 * self.dynamic.len()
    }

    /// Number of muscles (= number of excitations).
    pub fn num_muscles(&self) -> usize {
        self.muscles.len()
    }

    /// Id of the body with this name.
    pub fn body_id(&self, name: &str) -> Option<BodyId> {
        self.bodies.name.iter().position(|n| n == name).map(BodyId)
    }

    /// Id of the muscle with this name.
    pub fn muscle_id(&self, name: &str) -> Option<MuscleId> {
        self.muscles
            .name
            .iter()
            .position(|n| n == name)
            .map(MuscleId)
    }
}
