//! The paper's training-benefit metrics (Section II-A and Section V).
//!
//! A run has `n` training rounds `i = 1..=n`, round `i` training on frame
//! `v_i`; `u_i` is 1 when the user interacted (clicked) on that frame. `P_i` is
//! the performance (the detector's AP) after round `i`, and `P_0` before any
//! round. For an interaction at round `i`, `k` is the round of the next
//! interaction, and `k - 1 = n` when there is none:
//!
//! - `CTB_i = P_i - P_0` for `1 <= i <= n`;
//! - `CTB_{u_i} = P_{k-1} - P_0` and `ITB_{u_i} = P_{k-1} - P_{i-1}`, defined
//!   only where `u_i = 1`: what the model gained from this interaction and the
//!   unclicked rounds that follow it;
//! - mean ITB over rounds `i..=j` (Equation 5): the sum of the ITBs of the
//!   interactions in `i..=j` over their count, each interaction's "next"
//!   looked for within the window only (the last one ends at `j`), as when
//!   training stops at round `j`;
//! - `P_max = max P_i`, `f` the round where `P_f` is first reached, and the
//!   clicks to reach it `u_1 + ... + u_f`.
//!
//! The ITBs of a window telescope: each ends where the next starts, so their
//! sum is `P_j - P_{x-1}` with `x` the window's first interaction. The mean
//! ITB over `(1, f)` is therefore the gain since the first click divided by
//! the clicks.
//!
//! Sparse evaluation grid: evaluating `P` after every round is costly, so a
//! run may evaluate only some rounds (every K). `P_0` and `P_n` must be
//! evaluated; between two evaluated rounds `P` is interpolated linearly, and
//! every metric above uses these values. An interpolated value is an estimate,
//! not a measurement, so `P_max` is the highest evaluated value and `P_f` is
//! reached only at an evaluated round (with a grid of K, up to K - 1 rounds
//! after the model may really have got there). The ITBs of interactions
//! between two evaluations share that interval's change in proportion to the
//! rounds they cover. The telescoping holds on interpolated values too; the
//! sum is a difference of two measurements when `j` and `x - 1` are evaluated
//! rounds.

/// Why a run's rounds do not form a [`TrainingCurve`].
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BenefitError {
    /// The performance vector is not one longer than the interactions.
    #[error("{performance} performance values for {rounds} rounds (expected P_0..=P_n, {} values)", rounds + 1)]
    Length {
        /// Rounds `n` (interactions given).
        rounds: usize,
        /// Performance values given.
        performance: usize,
    },
    /// `P_0` or `P_n` was not evaluated.
    #[error("round {round}: performance not evaluated (P_0 and P_n are required)")]
    MissingEnd {
        /// The round, 0 or `n`.
        round: usize,
    },
    /// An evaluated performance is NaN or infinite.
    #[error("round {round}: performance {value} is not finite")]
    NotFinite {
        /// The round.
        round: usize,
        /// The value given.
        value: f64,
    },
}

/// A run's interactions and performance round by round, with the paper's
/// metrics on it (see the [module docs](self)). Round numbers are the paper's:
/// 0 is before training, `1..=n` the rounds.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingCurve {
    /// `u_1..=u_n` at `clicks[i - 1]`.
    clicks: Vec<bool>,
    /// `P_0..=P_n`, interpolated between evaluated rounds.
    performance: Vec<f64>,
    /// Which rounds of `performance` were evaluated.
    evaluated: Vec<bool>,
}

impl TrainingCurve {
    /// A curve from the interactions `u_1..=u_n` (`clicks[i - 1]` is `u_i`) and
    /// the performance `P_0..=P_n` (`None` where a round was not evaluated;
    /// `P_0` and `P_n` are required).
    pub fn new(clicks: &[bool], performance: &[Option<f64>]) -> Result<Self, BenefitError> {
        let n = clicks.len();
        if performance.len() != n + 1 {
            return Err(BenefitError::Length {
                rounds: n,
                performance: performance.len(),
            });
        }
        for round in [0, n] {
            if performance[round].is_none() {
                return Err(BenefitError::MissingEnd { round });
            }
        }
        let known: Vec<(usize, f64)> = performance
            .iter()
            .enumerate()
            .filter_map(|(round, p)| p.map(|p| (round, p)))
            .collect();
        if let Some(&(round, value)) = known.iter().find(|(_, p)| !p.is_finite()) {
            return Err(BenefitError::NotFinite { round, value });
        }
        let mut values = vec![known[0].1; n + 1];
        for pair in known.windows(2) {
            let ((a, pa), (b, pb)) = (pair[0], pair[1]);
            for (round, value) in values.iter_mut().enumerate().take(b + 1).skip(a) {
                *value = pa + (pb - pa) * (round - a) as f64 / (b - a) as f64;
            }
        }
        Ok(Self {
            clicks: clicks.to_vec(),
            performance: values,
            evaluated: performance.iter().map(Option::is_some).collect(),
        })
    }

    /// The number of rounds `n`.
    pub fn rounds(&self) -> usize {
        self.clicks.len()
    }

    /// `P_i` for `0 <= i <= n` (interpolated where not evaluated).
    pub fn performance(&self, round: usize) -> Option<f64> {
        self.performance.get(round).copied()
    }

    /// True when `P_i` was evaluated rather than interpolated.
    pub fn is_evaluated(&self, round: usize) -> bool {
        self.evaluated.get(round).copied().unwrap_or(false)
    }

    /// True when `u_i = 1` (false outside `1..=n`).
    pub fn clicked(&self, round: usize) -> bool {
        round >= 1 && self.clicks.get(round - 1).copied().unwrap_or(false)
    }

    /// `CTB_i = P_i - P_0`, defined for `1 <= i <= n`.
    pub fn ctb(&self, round: usize) -> Option<f64> {
        (round >= 1)
            .then(|| self.performance(round))
            .flatten()
            .map(|p| p - self.performance[0])
    }

    /// `CTB_{u_i} = P_{k-1} - P_0`, defined where `u_i = 1`.
    pub fn ctb_click(&self, round: usize) -> Option<f64> {
        self.clicked(round)
            .then(|| self.performance[self.benefit_end(round, self.rounds())] - self.performance[0])
    }

    /// `ITB_{u_i} = P_{k-1} - P_{i-1}`, defined where `u_i = 1`.
    pub fn itb_click(&self, round: usize) -> Option<f64> {
        self.clicked(round).then(|| self.itb_within(round, self.rounds()))
    }

    /// `(x, ITB_{u_x})` for every interaction `x` in `from..=to`, each ending at
    /// `to` at the latest (the terms of Equation 5). Rounds outside `1..=n`
    /// are ignored.
    pub fn itbs(&self, from: usize, to: usize) -> Vec<(usize, f64)> {
        let to = to.min(self.rounds());
        (from.max(1)..=to)
            .filter(|&x| self.clicked(x))
            .map(|x| (x, self.itb_within(x, to)))
            .collect()
    }

    /// Mean ITB over rounds `from..=to` (Equation 5); `None` when the window
    /// holds no interaction.
    pub fn mean_itb(&self, from: usize, to: usize) -> Option<f64> {
        let itbs = self.itbs(from, to);
        (!itbs.is_empty()).then(|| itbs.iter().map(|&(_, itb)| itb).sum::<f64>() / itbs.len() as f64)
    }

    /// `P_max`: the highest evaluated performance, `P_0` included.
    pub fn p_max(&self) -> f64 {
        self.evaluated_rounds()
            .map(|(_, p)| p)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// `f`: the first evaluated round (0 included) with `P_f <= P_i`, or `None`
    /// when the run never reaches `p_f`.
    pub fn round_reaching(&self, p_f: f64) -> Option<usize> {
        self.evaluated_rounds()
            .find(|&(_, p)| p >= p_f)
            .map(|(round, _)| round)
    }

    /// `u_1 + ... + u_i`: the clicks made up to and including round `i`
    /// (`i` past `n` counts all).
    pub fn clicks_until(&self, round: usize) -> usize {
        self.clicks.iter().take(round).filter(|&&u| u).count()
    }

    /// `ITB_{u_x}` with the rounds after `end` ignored (`x` is an interaction).
    fn itb_within(&self, x: usize, end: usize) -> f64 {
        self.performance[self.benefit_end(x, end)] - self.performance[x - 1]
    }

    /// `k - 1` for the interaction at round `x`: the round before the next
    /// interaction, or `end` when there is none up to `end`.
    fn benefit_end(&self, x: usize, end: usize) -> usize {
        (x + 1..=end).find(|&k| self.clicked(k)).map_or(end, |k| k - 1)
    }

    fn evaluated_rounds(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.performance
            .iter()
            .zip(&self.evaluated)
            .enumerate()
            .filter(|&(_, (_, &evaluated))| evaluated)
            .map(|(round, (&p, _))| (round, p))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_close(a: Option<f64>, b: f64) {
        let a = a.expect("defined");
        assert!((a - b).abs() < 1e-12, "{a} != {b}");
    }

    /// Interactions at rounds 1, 3, 4 of 6; P evaluated after every round.
    fn dense() -> TrainingCurve {
        let u = [true, false, true, true, false, false];
        let p = [0.1, 0.2, 0.3, 0.25, 0.5, 0.6, 0.55].map(Some);
        TrainingCurve::new(&u, &p).unwrap()
    }

    #[test]
    fn ctb_and_itb_of_hand_computed_rounds() {
        let c = dense();
        assert_eq!(c.rounds(), 6);
        assert_close(c.ctb(1), 0.1);
        assert_close(c.ctb(4), 0.4);
        assert_eq!((c.ctb(0), c.ctb(7)), (None, None));
        // Next interactions: 1 -> 3, 3 -> 4, 4 -> none (k - 1 = n = 6).
        assert_close(c.ctb_click(1), 0.3 - 0.1);
        assert_close(c.ctb_click(3), 0.25 - 0.1);
        assert_close(c.ctb_click(4), 0.55 - 0.1);
        assert_close(c.itb_click(1), 0.3 - 0.1);
        assert_close(c.itb_click(3), 0.25 - 0.3);
        assert_close(c.itb_click(4), 0.55 - 0.25);
        for undefined in [0, 2, 5, 6, 7] {
            assert_eq!((c.ctb_click(undefined), c.itb_click(undefined)), (None, None));
        }
    }

    #[test]
    fn mean_itb_truncates_the_last_interaction_at_the_window() {
        let c = dense();
        assert_close(c.mean_itb(1, 6), (0.2 - 0.05 + 0.3) / 3.0);
        // Ending at 5, the interaction at 4 gains P_5 - P_3 = 0.35.
        assert_close(c.mean_itb(1, 5), (0.2 - 0.05 + 0.35) / 3.0);
        // Starting at 2 leaves out the interaction at 1; 4 ends at 4.
        let itbs = c.itbs(2, 4);
        assert_eq!(itbs.iter().map(|&(x, _)| x).collect::<Vec<_>>(), vec![3, 4]);
        assert_close(c.mean_itb(2, 4), (-0.05 + 0.25) / 2.0);
        assert_eq!(c.mean_itb(5, 6), None);
        // A window past the end is cut at n.
        assert_eq!(c.itbs(0, 100), c.itbs(1, 6));
    }

    #[test]
    fn itbs_telescope_to_the_gain_since_the_first_interaction() {
        let c = dense();
        for (from, to) in [(1, 6), (1, 5), (2, 4), (2, 6), (4, 4)] {
            let sum: f64 = c.itbs(from, to).iter().map(|&(_, itb)| itb).sum();
            let first = c.itbs(from, to)[0].0;
            assert_close(
                Some(sum),
                c.performance(to).unwrap() - c.performance(first - 1).unwrap(),
            );
        }
    }

    #[test]
    fn p_max_and_reaching_p_f() {
        let c = dense();
        assert_eq!(c.p_max(), 0.6);
        assert_eq!(c.round_reaching(0.5), Some(4));
        assert_eq!(c.clicks_until(4), 3);
        assert_eq!(c.round_reaching(0.05), Some(0));
        assert_eq!(c.clicks_until(0), 0);
        assert_eq!(c.round_reaching(0.61), None);
        assert_eq!(c.clicks_until(99), 3);
    }

    /// Interactions at rounds 1, 4, 6 of 6; P evaluated every second round.
    fn sparse() -> TrainingCurve {
        let u = [true, false, false, true, false, true];
        let p = [Some(0.0), None, Some(0.4), None, Some(0.2), None, Some(0.8)];
        TrainingCurve::new(&u, &p).unwrap()
    }

    #[test]
    fn a_sparse_grid_is_interpolated_linearly() {
        let c = sparse();
        assert_close(c.performance(1), 0.2);
        assert_close(c.performance(3), 0.3);
        assert_close(c.performance(5), 0.5);
        assert!(c.is_evaluated(2) && !c.is_evaluated(3) && !c.is_evaluated(7));
        assert_close(c.itb_click(1), 0.3); // P_3 (interpolated) - P_0
        assert_close(c.itb_click(4), 0.5 - 0.3); // P_5 - P_3, both interpolated
        assert_close(c.itb_click(6), 0.8 - 0.5);
        assert_close(c.mean_itb(1, 6), 0.8 / 3.0);
        // Ending at the evaluated round 4: P_4 - P_0 over 2 interactions.
        assert_close(c.mean_itb(1, 4), (0.3 - 0.1) / 2.0);
        assert_close(c.ctb(3), 0.3);
    }

    #[test]
    fn p_f_is_reached_only_at_an_evaluated_round() {
        let c = sparse();
        assert_eq!(c.p_max(), 0.8);
        // Round 5 interpolates to 0.5 but was not measured.
        assert_eq!(c.round_reaching(0.5), Some(6));
        assert_eq!(c.clicks_until(6), 3);
        assert_eq!(c.round_reaching(0.3), Some(2));
        assert_eq!(c.clicks_until(2), 1);
    }

    #[test]
    fn refuses_curves_without_both_ends_or_with_bad_values() {
        let u = [true, false];
        let err = |p: &[Option<f64>]| TrainingCurve::new(&u, p).unwrap_err();
        assert_eq!(
            err(&[Some(0.0), Some(0.1)]),
            BenefitError::Length {
                rounds: 2,
                performance: 2
            }
        );
        assert_eq!(
            err(&[None, Some(0.1), Some(0.2)]),
            BenefitError::MissingEnd { round: 0 }
        );
        assert_eq!(
            err(&[Some(0.0), Some(0.1), None]),
            BenefitError::MissingEnd { round: 2 }
        );
        assert!(err(&[Some(0.0), Some(f64::NAN), Some(0.2)])
            .to_string()
            .starts_with("round 1: performance NaN is not finite"));
        // No rounds at all is a valid (empty) run.
        let empty = TrainingCurve::new(&[], &[Some(0.3)]).unwrap();
        assert_eq!((empty.p_max(), empty.mean_itb(1, 0)), (0.3, None));
    }
}
