//! The reward (the paper's eq. 5): `R = Gamma_delta - w_u phi_u - w_d phi_d - w_r phi_r` with
//! `phi_u = d^2 / (2 Delta_t)`, `phi_d = ||a_t - a_{t-1}||^2 / 2`, `phi_r = ||a_t||^2 / 2`, and
//! `Gamma_delta` the bonus paid when the distance is under the success threshold. The terms and
//! their weights are written out in `docs/model.md`.

use super::config::{TrackingPenalty, Weights};

/// The unweighted terms of one step's reward.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardTerms {
    /// Distance term `d^2 / (2 Delta_t)` (or `|d|`, [`TrackingPenalty::Linear`], or
    /// `ln(1 + |d|)`, [`TrackingPenalty::Log`]), d in the reward's distance unit.
    pub phi_u: f64,
    /// Excitation-change term `||a_t - a_{t-1}||^2 / 2`.
    pub phi_d: f64,
    /// Excitation term `||a_t||^2 / 2`.
    pub phi_r: f64,
    /// Bonus paid this step (the configured bonus on success, else 0).
    pub bonus: f64,
}

impl RewardTerms {
    /// The terms for a step that ends `distance` (reward unit) from the target, with excitations
    /// `a` after `a_prev`; `bonus` is what success pays (already 0 when not successful).
    pub fn new(distance: f64, delta_t: f64, a: &[f64], a_prev: &[f64], bonus: f64) -> Self {
        Self::with_penalty(
            TrackingPenalty::Squared,
            distance,
            delta_t,
            a,
            a_prev,
            bonus,
        )
    }

    /// [`RewardTerms::new`] with the distance term in the form `penalty`.
    pub fn with_penalty(
        penalty: TrackingPenalty,
        distance: f64,
        delta_t: f64,
        a: &[f64],
        a_prev: &[f64],
        bonus: f64,
    ) -> Self {
        // Both sums in one pass, each in index order (so the same values as two passes), their
        // two chains of adds overlapping.
        let (mut change, mut effort) = (0.0, 0.0);
        for (x, y) in a.iter().zip(a_prev) {
            change += (x - y) * (x - y);
            effort += x * x;
        }
        // `a_prev` is never longer than `a` where this is used; any entries of `a` past it
        // count in the effort alone.
        for x in a.iter().skip(a_prev.len()) {
            effort += x * x;
        }
        let (phi_d, phi_r) = (change / 2.0, effort / 2.0);
        RewardTerms {
            phi_u: match penalty {
                TrackingPenalty::Squared => distance * distance / (2.0 * delta_t),
                TrackingPenalty::Linear => distance.abs(),
                TrackingPenalty::Log => distance.abs().ln_1p(),
            },
            phi_d,
            phi_r,
            bonus,
        }
    }
}

/// The reward of `terms` under `weights`: `bonus - w_u phi_u - w_d phi_d - w_r phi_r`.
pub fn reward(terms: &RewardTerms, weights: &Weights) -> f64 {
    terms.bonus - weights.w_u * terms.phi_u - weights.w_d * terms.phi_d - weights.w_r * terms.phi_r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_terms_are_the_papers() {
        let t = RewardTerms::new(0.2, 0.5, &[0.5, 1.0], &[0.1, 1.0], 1.0);
        assert!((t.phi_u - 0.04).abs() < 1e-15);
        assert!((t.phi_d - 0.08).abs() < 1e-15);
        assert!((t.phi_r - 0.625).abs() < 1e-15);
        let w = Weights {
            w_u: 1.0,
            w_d: 0.1,
            w_r: 0.01,
        };
        let r = reward(&t, &w);
        assert!((r - (1.0 - 0.04 - 0.008 - 0.00625)).abs() < 1e-15, "{r}");
    }

    #[test]
    fn the_linear_penalty_is_the_distance() {
        let t = RewardTerms::with_penalty(TrackingPenalty::Linear, -0.2, 0.5, &[0.5], &[0.1], 0.0);
        assert!((t.phi_u - 0.2).abs() < 1e-15);
        let sq = RewardTerms::with_penalty(TrackingPenalty::Squared, 0.2, 0.5, &[0.5], &[0.1], 0.0);
        assert_eq!(sq, RewardTerms::new(0.2, 0.5, &[0.5], &[0.1], 0.0));
        assert!((t.phi_r - sq.phi_r).abs() < 1e-15 && (t.phi_d - sq.phi_d).abs() < 1e-15);
    }

    #[test]
    fn the_log_penalty_has_the_linear_slope_at_the_target_and_flattens_away() {
        let at = |d: f64| RewardTerms::with_penalty(TrackingPenalty::Log, d, 0.5, &[], &[], 0.0);
        assert!((at(-9.0).phi_u - 10f64.ln()).abs() < 1e-15);
        assert_eq!(at(0.0).phi_u, 0.0);
        let h = 1e-6;
        assert!(((at(h).phi_u - at(0.0).phi_u) / h - 1.0).abs() < 1e-5);
        let slope_at_9 = (at(9.0 + h).phi_u - at(9.0 - h).phi_u) / (2.0 * h);
        assert!((slope_at_9 - 0.1).abs() < 1e-6, "{slope_at_9}");
    }

    /// The change and effort terms are the sums of the two separate passes, bit for bit (each
    /// is summed in index order), for excitations of 210 fascicles.
    #[test]
    fn one_pass_gives_the_sums_of_two() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        for _ in 0..50 {
            let a: Vec<f64> = (0..210).map(|_| rng.random::<f64>()).collect();
            let prev: Vec<f64> = (0..210).map(|_| rng.random::<f64>()).collect();
            let t = RewardTerms::new(0.1, 0.5, &a, &prev, 0.0);
            let change = a
                .iter()
                .zip(&prev)
                .map(|(x, y)| (x - y) * (x - y))
                .sum::<f64>()
                / 2.0;
            let effort = a.iter().map(|x| x * x).sum::<f64>() / 2.0;
            assert_eq!(t.phi_d.to_bits(), change.to_bits());
            assert_eq!(t.phi_r.to_bits(), effort.to_bits());
        }
    }
}
