//! What `GET /models` serves: every shipped model's bodies, muscles, groups, default config and
//! spaces, read from the sim crate once at start-up (spaces are data declared by `sim::env`).

use std::collections::BTreeMap;
use std::sync::Arc;

use serde::Serialize;
use sim::env::{ActionMode, BoxSpace, Env, EnvConfig};
use sim::model::{BodyKind, Model, Side};

use crate::error::ApiError;

/// A shipped model, looked up by name: what `POST /envs` creates an environment of.
#[derive(Debug, Clone)]
pub struct ShippedModel {
    /// Its name (`lumbar-spine`, `point2point`).
    pub name: String,
    /// The model, parsed once and shared.
    pub model: Arc<Model>,
}

impl ShippedModel {
    /// The shipped model `name`; 404 naming `model` (and listing the shipped ones) when there is
    /// none.
    pub fn get(name: &str) -> Result<ShippedModel, ApiError> {
        match sim::model::builtin::get(name) {
            None => Err(ApiError::NotFound {
                detail: format!(
                    "no model `{name}` (shipped: {})",
                    sim::model::builtin::names().collect::<Vec<_>>().join(", ")
                ),
                field: Some("model".into()),
            }),
            Some(Err(e)) => Err(ApiError::internal(format!("model `{name}`: {e}"))),
            Some(Ok(model)) => Ok(ShippedModel {
                name: name.to_string(),
                model,
            }),
        }
    }
}

/// A model in `GET /models`.
#[derive(Debug, Clone, Serialize)]
pub struct ModelSummary {
    /// Name (`lumbar-spine`, `point2point`).
    pub name: String,
    /// Whether `POST /envs` uses it when no model is named.
    pub default: bool,
    /// Description for people.
    pub description: String,
    /// Body names.
    pub bodies: Vec<String>,
    /// Muscle (fascicle) names, in action order.
    pub muscles: Vec<String>,
    /// Muscle group names.
    pub groups: Vec<String>,
    /// Size of the action space in each action mode (`groups` only where the model has it).
    pub num_actions: BTreeMap<&'static str, usize>,
}

/// A body in `GET /models/{name}`.
#[derive(Debug, Clone, Serialize)]
pub struct BodyInfo {
    /// Name.
    pub name: String,
    /// `fixed`, `dynamic` or `kinematic`.
    pub kind: BodyKind,
    /// Mass, kg.
    pub mass: f64,
}

/// A muscle in `GET /models/{name}`.
#[derive(Debug, Clone, Serialize)]
pub struct MuscleInfo {
    /// Name.
    pub name: String,
    /// Group name.
    pub group: String,
    /// Side.
    pub side: Side,
    /// Maximum isometric force, N.
    pub max_force: f64,
}

/// A muscle group with the number of fascicles on each side.
#[derive(Debug, Clone, Serialize)]
pub struct GroupInfo {
    /// Short name.
    pub name: String,
    /// Long name.
    pub description: String,
    /// Fascicles in the group.
    pub count: usize,
    /// Fascicles per side (`left`, `right`, `center`), sides without any left out.
    pub sides: BTreeMap<&'static str, usize>,
}

/// Maximum isometric force totals of one named strength (`config.strength`), N.
#[derive(Debug, Clone, Serialize)]
pub struct StrengthTotals {
    /// All muscles together.
    pub total_n: f64,
    /// Per group, by group name.
    pub groups_n: BTreeMap<String, f64>,
}

/// The muscle strengths a model can run with.
#[derive(Debug, Clone, Serialize)]
pub struct StrengthInfo {
    /// The strength of the default configuration.
    pub default: sim::model::strength::Strength,
    /// Totals of each named strength (at `force_scale` 1; `muscles[].max_force` are the model
    /// file's, i.e. `myotorso`'s).
    pub options: BTreeMap<&'static str, StrengthTotals>,
}

fn strength_info(model: &sim::Model) -> StrengthInfo {
    use sim::model::strength::{group_totals, with_strength, Strength};
    let mut options = BTreeMap::new();
    for (name, s) in [("paper", Strength::Paper), ("myotorso", Strength::Myotorso)] {
        let totals = group_totals(&with_strength(model, s, 1.0));
        options.insert(
            name,
            StrengthTotals {
                total_n: totals.iter().map(|t| t.1).sum(),
                groups_n: totals.into_iter().collect(),
            },
        );
    }
    StrengthInfo {
        default: EnvConfig::default().strength,
        options,
    }
}

/// `GET /models/{name}`.
#[derive(Debug, Clone, Serialize)]
pub struct ModelDetail {
    /// Name.
    pub name: String,
    /// Whether it is the default model.
    pub default: bool,
    /// Description.
    pub description: String,
    /// Attribution of the data.
    pub attribution: String,
    /// Physics (and control) time step, s.
    pub timestep: f64,
    /// Bodies with their kinds.
    pub bodies: Vec<BodyInfo>,
    /// Muscle groups with their sides and counts.
    pub groups: Vec<GroupInfo>,
    /// Muscles in action order.
    pub muscles: Vec<MuscleInfo>,
    /// Maximum isometric force totals of each named strength.
    pub strength: StrengthInfo,
    /// Size of the action space in each action mode.
    pub num_actions: BTreeMap<&'static str, usize>,
    /// The default configuration (every key).
    pub default_config: EnvConfig,
    /// Observation space of the default configuration.
    pub observation_space: BoxSpace,
    /// Action space of the default configuration.
    pub action_space: BoxSpace,
    /// Names of the default configuration's actions.
    pub action_names: Vec<String>,
}

/// Every shipped model, described once.
#[derive(Debug, Clone)]
pub struct Catalog {
    models: Vec<(ModelSummary, ModelDetail)>,
}

fn side_name(s: Side) -> &'static str {
    match s {
        Side::Left => "left",
        Side::Right => "right",
        Side::Center => "center",
    }
}

impl Catalog {
    /// Describe every shipped model; an error names a shipped model that does not load (a bug).
    pub fn load() -> Result<Catalog, String> {
        let mut models = Vec::new();
        for name in sim::model::builtin::names() {
            let model = sim::model::builtin::load(name).map_err(|e| format!("{name}: {e}"))?;
            let config = EnvConfig::default();
            let env = Env::new(model.clone(), config.clone(), None)
                .map_err(|e| format!("{name}: {e}"))?;
            let mut num_actions = BTreeMap::new();
            num_actions.insert("muscles", env.action_space().len());
            let groups_cfg = EnvConfig {
                action: ActionMode::Groups,
                ..EnvConfig::default()
            };
            if let Ok(g) = Env::new(model.clone(), groups_cfg, None) {
                num_actions.insert("groups", g.action_space().len());
            }
            let spans_cfg = EnvConfig {
                action: ActionMode::Spans,
                ..EnvConfig::default()
            };
            if let Ok(g) = Env::new(model.clone(), spans_cfg, None) {
                num_actions.insert("spans", g.action_space().len());
            }
            let m = &model.muscles;
            let groups: Vec<GroupInfo> = model
                .groups
                .iter()
                .enumerate()
                .map(|(gi, g)| {
                    let mut sides = BTreeMap::new();
                    let mut count = 0;
                    for i in (0..m.len()).filter(|i| m.group[*i] == gi) {
                        *sides.entry(side_name(m.side[i])).or_insert(0) += 1;
                        count += 1;
                    }
                    GroupInfo {
                        name: g.name.clone(),
                        description: g.description.clone(),
                        count,
                        sides,
                    }
                })
                .collect();
            let b = &model.bodies;
            let default = name == sim::model::builtin::DEFAULT_MODEL;
            let summary = ModelSummary {
                name: name.to_string(),
                default,
                description: model.description.clone(),
                bodies: b.name.clone(),
                muscles: m.name.clone(),
                groups: groups.iter().map(|g| g.name.clone()).collect(),
                num_actions: num_actions.clone(),
            };
            let detail = ModelDetail {
                name: name.to_string(),
                default,
                description: model.description.clone(),
                attribution: model.attribution.clone(),
                timestep: model.timestep,
                bodies: (0..b.name.len())
                    .map(|i| BodyInfo {
                        name: b.name[i].clone(),
                        kind: b.kind[i],
                        mass: b.mass[i],
                    })
                    .collect(),
                groups,
                muscles: (0..m.len())
                    .map(|i| MuscleInfo {
                        name: m.name[i].clone(),
                        group: model.groups[m.group[i]].name.clone(),
                        side: m.side[i],
                        max_force: m.max_force[i],
                    })
                    .collect(),
                strength: strength_info(&model),
                num_actions,
                default_config: config,
                observation_space: env.observation_space().clone(),
                action_space: env.action_space().clone(),
                action_names: env.action_names().to_vec(),
            };
            models.push((summary, detail));
        }
        Ok(Catalog { models })
    }

    /// Summaries, default first.
    pub fn summaries(&self) -> Vec<&ModelSummary> {
        self.models.iter().map(|(s, _)| s).collect()
    }

    /// One model's description.
    pub fn detail(&self, name: &str) -> Option<&ModelDetail> {
        self.models
            .iter()
            .find(|(s, _)| s.name == name)
            .map(|(_, d)| d)
    }
}
