//! Muscle strength: which maximum isometric forces a model's muscles get.
//!
//! The model file carries MyoTorso's forces (MuJoCo's peak forces, 9,427 N over the 210
//! fascicles). The paper's ArtiSynth model used the forces of Christophy et al. (2012) at a
//! specific tension of 100 N/cm^2 instead of Christophy's 46.6 N/cm^2, 18,255 N in all. MyoTorso's
//! forces differ from Christophy's unevenly by group, so the paper's strength is applied per
//! group: each fascicle of group g is scaled by (the paper's total of g) / (the model file's total
//! of g). The figures and their sources are in `docs/model.md` ("Muscle strength").

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::derived::DerivedCache;
use super::Model;

/// The maximum isometric force totals per group of the paper's model, N: Christophy et al.
/// (2012) times 100 / 46.6, summed over the group's fascicles (both sides).
pub const PAPER_GROUP_FORCE_N: [(&str, f64); 10] = [
    ("RA", 1128.8),
    ("EO", 3110.9),
    ("IO", 2655.8),
    ("Ps", 2887.3),
    ("QL", 857.3),
    ("MF", 2100.0),
    ("LTpL", 982.8),
    ("LTpT", 2193.1),
    ("ILpL", 1253.2),
    ("ILpT", 1085.8),
];

/// Which forces the muscles get (`config.strength`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Strength {
    /// The paper's: per group, Christophy et al. (2012) at 100 N/cm^2 ([`PAPER_GROUP_FORCE_N`]).
    /// A model without those ten groups (point2point) keeps its own forces.
    #[default]
    Paper,
    /// The model file's own forces (MyoTorso's for the lumbar spine).
    Myotorso,
}

/// Total maximum isometric force of each of the model's groups, N, in group order.
pub fn group_totals(model: &Model) -> Vec<(String, f64)> {
    let mut totals: Vec<(String, f64)> =
        model.groups.iter().map(|g| (g.name.clone(), 0.0)).collect();
    for (g, f) in model.muscles.group.iter().zip(&model.muscles.max_force) {
        totals[*g].1 += f;
    }
    totals
}

/// The factor each group's forces are multiplied by for `strength` (group order): 1 for
/// MyoTorso's, or for a model that does not have exactly the paper's ten groups.
pub fn group_factors(model: &Model, strength: Strength) -> Vec<f64> {
    let totals = group_totals(model);
    let ones = vec![1.0; totals.len()];
    if strength == Strength::Myotorso || totals.len() != PAPER_GROUP_FORCE_N.len() {
        return ones;
    }
    let mut out = Vec::with_capacity(totals.len());
    for (name, total) in &totals {
        match PAPER_GROUP_FORCE_N.iter().find(|(n, _)| n == name) {
            Some((_, paper)) if *total > 0.0 => out.push(paper / total),
            _ => return ones,
        }
    }
    out
}

/// A copy of `model` whose muscles have `strength` times `force_scale`.
pub fn with_strength(model: &Model, strength: Strength, force_scale: f64) -> Model {
    let factors = group_factors(model, strength);
    let mut m = model.clone();
    for (f, g) in m.muscles.max_force.iter_mut().zip(&model.muscles.group) {
        *f *= factors[*g] * force_scale;
    }
    m
}

/// [`with_strength`] of `model` shared: every caller with the same base model (the same `Arc`),
/// `strength` and `force_scale` gets the same `Arc` while one is alive, so the environments of a
/// server share one scaled model (and its data stays in cache across them) instead of each
/// holding a copy. The model itself when no force changes.
pub fn shared_with_strength(
    model: &Arc<Model>,
    strength: Strength,
    force_scale: f64,
) -> Arc<Model> {
    if force_scale == 1.0 && group_factors(model, strength).iter().all(|f| *f == 1.0) {
        return model.clone();
    }
    static CACHE: DerivedCache<(Strength, u64), Model> = DerivedCache::new();
    CACHE.get_or_make(model, (strength, force_scale.to_bits()), || {
        with_strength(model, strength, force_scale)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scaled_models_are_shared_while_alive() {
        let base: Arc<Model> = crate::model::builtin::load("lumbar-spine").expect("model");
        let a = shared_with_strength(&base, Strength::Paper, 1.0);
        let b = shared_with_strength(&base, Strength::Paper, 1.0);
        assert!(Arc::ptr_eq(&a, &b));
        assert_eq!(
            a.muscles.max_force,
            with_strength(&base, Strength::Paper, 1.0).muscles.max_force
        );
        let c = shared_with_strength(&base, Strength::Paper, 2.0);
        assert!(!Arc::ptr_eq(&a, &c));
        assert!(Arc::ptr_eq(
            &shared_with_strength(&base, Strength::Myotorso, 1.0),
            &base
        ));
        // Another base (even an equal one) gets its own.
        let other = Arc::new((*base).clone());
        assert!(!Arc::ptr_eq(
            &a,
            &shared_with_strength(&other, Strength::Paper, 1.0)
        ));
        drop((a, b));
        let fresh = shared_with_strength(&base, Strength::Paper, 1.0);
        assert_eq!(Arc::strong_count(&fresh), 1);
    }

    #[test]
    fn paper_strength_gives_the_papers_group_totals() {
        let model = crate::model::builtin::load("lumbar-spine").expect("model");
        let paper = with_strength(&model, Strength::Paper, 1.0);
        let totals = group_totals(&paper);
        for (name, want) in PAPER_GROUP_FORCE_N {
            let got = totals.iter().find(|(n, _)| n == name).expect("group").1;
            assert!((got - want).abs() < 1e-9 * want, "{name}: {got} vs {want}");
        }
        let sum: f64 = totals.iter().map(|t| t.1).sum();
        assert!((sum - 18255.0).abs() < 0.1, "{sum}");
        // MyoTorso's own forces stay as in the file; force_scale multiplies either.
        let own = with_strength(&model, Strength::Myotorso, 2.0);
        let sum: f64 = group_totals(&own).iter().map(|t| t.1).sum();
        assert!((sum - 2.0 * 9427.386).abs() < 0.01, "{sum}");
        // Flexors and extensors keep the paper's balance (a single factor would not).
        let f = group_factors(&model, Strength::Paper);
        assert!(f.iter().any(|x| *x > 2.1) && f.iter().any(|x| *x < 1.85));
    }

    #[test]
    fn a_model_without_the_papers_groups_keeps_its_forces() {
        let model = crate::model::builtin::load("point2point").expect("model");
        assert!(group_factors(&model, Strength::Paper)
            .iter()
            .all(|f| *f == 1.0));
    }
}
