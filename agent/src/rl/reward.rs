//! Episode rewards, named as the thesis names them.
//!
//! Chapter 5 (eq. 5.2): `r_T = r_acc + r_lat`, `r_acc = ±1`, `r_lat = 1/(T+2)`, zero before the
//! end. Chapter 6 (IRRL, eq. 6.1-6.9): rewards computed from the discriminator's posterior
//! `q(y|tau)` of the true label, here the prediction head's softmax, against the label's prior
//! `p(y)`: 1/2 for yes/no, `1/(N+1)` for a count drawn evenly from 0..=N.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Prior of the true label for the yes/no task.
pub const P_Y: f32 = 0.5;

/// Which reward function trains the policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RewardKind {
    /// Chapter 5: `r_acc + r_lat`.
    Ch5,
    /// roep's variant of chapter 5, not the thesis's: `r_acc + 2^-(T+1)`. Stopping at once pays
    /// the same 0.5, but each move halves the latency term, so three looks earn 0.06 against
    /// one look's 0.25 (eq. 5.2: 0.2 against 0.33), a clearer push away from the "three moves
    /// on every table" optimum some table-5.5 runs fell into. Still negative when wrong.
    Ch5Exp,
    /// Eq. 6.1: 1 if `argmax q = y`, else 0.
    Accuracy,
    /// Eq. 6.4: `log q(y|tau) - log p(y)`.
    Log,
    /// `max(log q(y|tau) - log p(y), 0)`.
    ClippedLog,
    /// Eq. 6.8: `q(y|tau) - p(y)`.
    Linear,
    /// Eq. 6.9 (proposed): `max(q(y|tau) - p(y), 0)`.
    ClippedLinear,
}

impl RewardKind {
    /// Every reward, chapter 5's first.
    pub const ALL: [RewardKind; 7] = [
        RewardKind::Ch5,
        RewardKind::Ch5Exp,
        RewardKind::Accuracy,
        RewardKind::Log,
        RewardKind::ClippedLog,
        RewardKind::Linear,
        RewardKind::ClippedLinear,
    ];

    /// The name `roep train --reward` takes; also its config and display form.
    pub fn name(self) -> &'static str {
        match self {
            RewardKind::Ch5 => "ch5",
            RewardKind::Ch5Exp => "ch5-exp",
            RewardKind::Accuracy => "accuracy",
            RewardKind::Log => "log",
            RewardKind::ClippedLog => "clipped-log",
            RewardKind::Linear => "linear",
            RewardKind::ClippedLinear => "clipped-linear",
        }
    }

    /// The terminal reward of an episode that made `moves` moves and whose prediction head gave
    /// the true label probability `q.q_y`.
    pub fn reward(self, q: Posterior, moves: usize) -> f32 {
        match self {
            RewardKind::Ch5 => r_acc(q.correct) + r_lat(moves),
            RewardKind::Ch5Exp => r_acc(q.correct) + r_lat_exp(moves),
            RewardKind::Accuracy => accuracy(q.correct),
            RewardKind::Log => log(q.q_y, q.prior),
            RewardKind::ClippedLog => clipped_log(q.q_y, q.prior),
            RewardKind::Linear => linear(q.q_y, q.prior),
            RewardKind::ClippedLinear => clipped_linear(q.q_y, q.prior),
        }
    }
}

impl fmt::Display for RewardKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for RewardKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        RewardKind::ALL
            .into_iter()
            .find(|r| r.name() == s)
            .ok_or_else(|| format!("unknown reward `{s}`: expected ch5, ch5-exp, accuracy, log, clipped-log, linear or clipped-linear"))
    }
}

/// What the prediction head said of the true label when the episode stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Posterior {
    /// `q(y|tau)`: the head's probability of the true label.
    pub q_y: f32,
    /// Whether the head's most probable label is the true one. With two labels it is `q_y > 1/2`;
    /// with more, a true label at 0.4 can still be the argmax (or not), so it is given.
    pub correct: bool,
    /// `p(y)`: the true label's prior under the training distribution.
    pub prior: f32,
}

impl Posterior {
    /// The posterior of label `y` in the head's distribution `probs` (ties go to the lower
    /// label, as the policy's argmax does), against `prior`.
    pub fn of(probs: &[f32], y: usize, prior: f32) -> Self {
        Posterior { q_y: probs.get(y).copied().unwrap_or(0.0), correct: super::model::argmax(probs) == y, prior }
    }

    /// A yes/no posterior: `q_y` of the true label, prior 1/2.
    pub fn yes_no(q_y: f32) -> Self {
        Posterior { q_y, correct: q_y > P_Y, prior: P_Y }
    }
}

/// Chapter 5's accuracy reward: +1 correct, -1 wrong.
pub fn r_acc(correct: bool) -> f32 {
    if correct {
        1.0
    } else {
        -1.0
    }
}

/// Eq. 5.2: `1/(T+2)` for `T` moves; `T+2` keeps `r_acc + r_lat` negative when wrong.
pub fn r_lat(moves: usize) -> f32 {
    1.0 / (moves as f32 + 2.0)
}

/// roep's steeper latency term: `2^-(T+1)`, 0.5 at no move like eq. 5.2, halving per move.
pub fn r_lat_exp(moves: usize) -> f32 {
    0.5f32.powi(moves.min(64) as i32 + 1)
}

/// Eq. 6.1: the accuracy-based reward.
pub fn accuracy(correct: bool) -> f32 {
    if correct {
        1.0
    } else {
        0.0
    }
}

/// Smallest posterior the logarithmic rewards take, so a saturated softmax gives a finite reward.
const Q_FLOOR: f32 = 1e-6;

/// Eq. 6.4: `log q(y|tau) - log p(y)`.
pub fn log(q_y: f32, p_y: f32) -> f32 {
    q_y.max(Q_FLOOR).ln() - p_y.ln()
}

/// The clipped logarithmic reward: `max(log q - log p, 0)`.
pub fn clipped_log(q_y: f32, p_y: f32) -> f32 {
    log(q_y, p_y).max(0.0)
}

/// Eq. 6.8: `q(y|tau) - p(y)`.
pub fn linear(q_y: f32, p_y: f32) -> f32 {
    q_y - p_y
}

/// Eq. 6.9: `max(q(y|tau), p(y)) - p(y)`.
pub fn clipped_linear(q_y: f32, p_y: f32) -> f32 {
    q_y.max(p_y) - p_y
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() < 1e-6
    }

    #[test]
    fn ch5_reward_is_accuracy_plus_latency_and_negative_when_wrong() {
        assert!(close(r_lat(0), 0.5));
        assert!(close(r_lat(1), 1.0 / 3.0));
        assert!(close(r_lat(6), 0.125));
        let (right, wrong) = (Posterior::yes_no(0.9), Posterior::yes_no(0.1));
        assert!(close(RewardKind::Ch5.reward(right, 0), 1.5));
        assert!(close(RewardKind::Ch5.reward(right, 2), 1.25));
        for t in 0..=6 {
            assert!(RewardKind::Ch5.reward(wrong, t) < 0.0, "a wrong answer must cost, T = {t}");
        }
        // Fewer moves pay more for the same answer.
        assert!(RewardKind::Ch5.reward(right, 0) > RewardKind::Ch5.reward(right, 1));
    }

    #[test]
    fn ch5_exp_halves_the_latency_term_per_move_and_stays_negative_when_wrong() {
        assert!(close(r_lat_exp(0), r_lat(0)), "no move pays as in eq. 5.2");
        assert!(close(r_lat_exp(1), 0.25));
        assert!(close(r_lat_exp(3), 0.0625));
        let (right, wrong) = (Posterior::yes_no(0.9), Posterior::yes_no(0.1));
        // One look against three: a wider gap than chapter 5's.
        let gap = |k: RewardKind| k.reward(right, 1) - k.reward(right, 3);
        assert!(gap(RewardKind::Ch5Exp) > gap(RewardKind::Ch5) + 0.05);
        for t in 0..=6 {
            assert!(RewardKind::Ch5Exp.reward(wrong, t) < 0.0, "a wrong answer must cost, T = {t}");
            assert!(RewardKind::Ch5Exp.reward(right, t) > RewardKind::Ch5Exp.reward(right, t + 1));
        }
        assert_eq!("ch5-exp".parse::<RewardKind>().unwrap(), RewardKind::Ch5Exp);
    }

    #[test]
    fn accuracy_reward_is_one_for_the_argmax_label() {
        assert_eq!(RewardKind::Accuracy.reward(Posterior::yes_no(0.51), 3), 1.0);
        assert_eq!(RewardKind::Accuracy.reward(Posterior::yes_no(0.49), 0), 0.0);
    }

    /// With more than two labels the argmax decides correctness, not `q_y > 1/2`, and the
    /// internal rewards measure against the count's prior.
    #[test]
    fn count_posteriors_use_the_argmax_and_the_counts_prior() {
        let probs = [0.1, 0.4, 0.3, 0.2];
        let q = Posterior::of(&probs, 1, 0.25);
        assert_eq!(q, Posterior { q_y: 0.4, correct: true, prior: 0.25 });
        assert_eq!(RewardKind::Accuracy.reward(q, 2), 1.0);
        assert!(close(RewardKind::ClippedLinear.reward(q, 2), 0.15));
        assert!(close(RewardKind::Log.reward(q, 2), (0.4f32 / 0.25).ln()));
        let wrong = Posterior::of(&probs, 3, 0.25);
        assert!(!wrong.correct);
        assert_eq!(RewardKind::ClippedLinear.reward(wrong, 0), 0.0);
        assert!(RewardKind::Linear.reward(wrong, 0) < 0.0);
        // A label the head does not have has posterior 0.
        assert_eq!(Posterior::of(&probs, 9, 0.25).q_y, 0.0);
        // Ties go to the lower label.
        assert!(Posterior::of(&[0.5, 0.5], 0, 0.5).correct);
    }

    #[test]
    fn logarithmic_rewards_are_log_ratios_to_the_prior() {
        assert!(close(log(0.5, P_Y), 0.0));
        assert!(close(log(1.0, P_Y), 2f32.ln()));
        assert!(close(log(0.25, P_Y), -(2f32.ln())));
        assert!(close(clipped_log(0.25, P_Y), 0.0));
        assert!(close(clipped_log(1.0, P_Y), 2f32.ln()));
        assert!(log(0.0, P_Y).is_finite());
    }

    #[test]
    fn linear_rewards_are_differences_to_the_prior() {
        assert!(close(linear(0.8, P_Y), 0.3));
        assert!(close(linear(0.2, P_Y), -0.3));
        assert!(close(clipped_linear(0.2, P_Y), 0.0));
        assert!(close(clipped_linear(0.8, P_Y), 0.3));
        assert!(close(RewardKind::ClippedLinear.reward(Posterior::yes_no(0.75), 5), 0.25));
    }

    #[test]
    fn names_round_trip() {
        for r in RewardKind::ALL {
            assert_eq!(r.name().parse::<RewardKind>(), Ok(r));
        }
        assert!("nope".parse::<RewardKind>().is_err());
    }
}
