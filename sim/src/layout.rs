//! What the forward stage and the step derive from a model alone: where each muscle's path
//! points go, which blocks each muscle can reach, the unpacked points of the paths of points
//! only, the one-segment muscles' groups, the muscle pair lists and the muscles' force scales.
//! Built once per model ([`Layout::new`]) and shared by every simulation of it
//! ([`Layout::shared`]): one copy per server instead of one per environment, which keeps it in
//! cache while a batch steps many environments.

use std::sync::Arc;

use nalgebra::Vector3;

use crate::coords::Target;
use crate::forward::StraightPoint;
use crate::integrator::MusclePairs;
use crate::model::derived::DerivedCache;
use crate::model::{BodyId, PathElement};
use crate::muscle::MuscleScales;
use crate::one_segment::OneSegmentMuscles;
use crate::point_paths::PointPathGroups;
use crate::Model;

/// A model's layout (see the module docs).
#[derive(Debug, Clone)]
pub(crate) struct Layout {
    /// First path slot of each muscle, `[n_muscles + 1]`: muscle m's points lie in slots
    /// `path_slot[m]..path_slot[m + 1]` (its most points at any posture).
    pub path_slot: Vec<usize>,
    /// Bit k set when muscle m's path can ever touch dynamic body k ([`crate::path::reach_mask`]):
    /// its Jacobian row is zero outside these blocks at every posture, `[n_muscles]`.
    pub reach: Vec<u64>,
    /// True when muscle m's path is points only (no wrap surface), `[n_muscles]`.
    pub points_only: Vec<bool>,
    /// Per path slot of those muscles, the point's body, body coordinates and force target
    /// (the slots of other paths hold a placeholder that is never read), `[path slots]`.
    pub straight_points: Vec<StraightPoint>,
    /// The muscles whose path is one segment from a fixed body to a dynamic one, in groups of
    /// four.
    pub one_segment: OneSegmentMuscles,
    /// The other muscles whose paths are points only on dynamic or fixed bodies, in groups of
    /// up to four with the same bodies point by point.
    pub point_paths: PointPathGroups,
    /// The muscles neither grouped pass takes (their paths wrap, or their points fit no
    /// group), ascending: the path stage's general pass over path points.
    pub general_paths: Vec<usize>,
    /// The muscles of each pair of reachable blocks, for the muscles' `J^T W J`.
    pub muscle_pairs: MusclePairs,
    /// Per muscle, the entries of its Jacobian row whose lines are requested ahead of the
    /// muscles' assembly ([`crate::warm`]): the first of its lowest reach block, the one eight
    /// on (the next line; the last if that is nearer) and the last of its highest, `[n_muscles]`.
    pub row_lines: Vec<[u32; 3]>,
    /// The muscles' scales for the force functions, from the model's constants.
    pub muscle_scales: MuscleScales,
}

impl Layout {
    /// The layout of `model`.
    pub fn new(model: &Model) -> Self {
        let nm = model.num_muscles();
        let mut path_slot = Vec::with_capacity(nm + 1);
        let mut total = 0;
        for m in 0..nm {
            path_slot.push(total);
            total += crate::path::max_points(model, m);
        }
        path_slot.push(total);
        let points_only: Vec<bool> = (0..nm)
            .map(|m| {
                (model.muscles.path_of(m).iter()).all(|e| matches!(e, PathElement::Point { .. }))
            })
            .collect();
        let placeholder = StraightPoint {
            body: BodyId(0),
            local: Vector3::zeros(),
            target: Target::Nothing,
        };
        let mut straight_points = vec![placeholder; total];
        for m in (0..nm).filter(|&m| points_only[m]) {
            for (k, e) in model.muscles.path_of(m).iter().enumerate() {
                if let PathElement::Point { body, local } = *e {
                    straight_points[path_slot[m] + k] = StraightPoint {
                        body,
                        local,
                        target: Target::of(model, body),
                    };
                }
            }
        }
        let reach: Vec<u64> = (0..nm).map(|m| crate::path::reach_mask(model, m)).collect();
        let one_segment = OneSegmentMuscles::new(&path_slot, &points_only, &straight_points);
        let point_paths = PointPathGroups::new(
            model,
            &path_slot,
            &points_only,
            &straight_points,
            &one_segment.member,
        );
        let general_paths = (0..nm)
            .filter(|&m| !one_segment.member[m] && !point_paths.member[m])
            .collect();
        let muscle_pairs = MusclePairs::new(model, &reach);
        let row_lines = reach.iter().map(|&r| crate::warm::reach_lines(r)).collect();
        Self {
            path_slot,
            reach,
            points_only,
            straight_points,
            one_segment,
            point_paths,
            general_paths,
            muscle_pairs,
            row_lines,
            muscle_scales: MuscleScales::new(&crate::forward::muscle_arrays(model)),
        }
    }

    /// The layout of `model`, shared: every caller with the same model (the same `Arc`) gets
    /// the same layout while one is alive.
    pub fn shared(model: &Arc<Model>) -> Arc<Layout> {
        static CACHE: DerivedCache<(), Layout> = DerivedCache::new();
        CACHE.get_or_make(model, (), || Layout::new(model))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simulations_of_one_model_share_its_layout() {
        let model = crate::model::builtin::load("lumbar-spine").expect("model");
        let (a, b) = (
            crate::Data::new_shared(&model),
            crate::Data::new_shared(&model),
        );
        assert!(Arc::ptr_eq(&a.layout, &b.layout));
        let other = Arc::new((*model).clone());
        let c = crate::Data::new_shared(&other);
        assert!(!Arc::ptr_eq(&a.layout, &c.layout));
        // A layout of its own is the same layout.
        let own = crate::Data::new(&model);
        assert_eq!(own.layout.path_slot, a.layout.path_slot);
        assert_eq!(own.layout.reach, a.layout.reach);
    }
}
