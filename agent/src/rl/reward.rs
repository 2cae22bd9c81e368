//! Episode rewards, named as the thesis names them.
//!
//! Chapter 5 (eq. 5.2): `r_T = r_acc + r_lat`, `r_acc = ±1`, `r_lat = 1/(T+2)`, zero before the
//! end. Chapter 6 (IRRL, eq. 6.1-6.9): rewards computed from the discriminator's posterior
//! `q(y|tau)` of the true label, here the prediction head's softmax, with prior `p(y) = 1/2`.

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
    pub const ALL: [RewardKind; 6] =
        [RewardKind::Ch5, RewardKind::Accuracy, RewardKind::Log, RewardKind::ClippedLog, RewardKind::Linear, RewardKind::ClippedLinear];

    /// The name `roep train --reward` takes; also its config and display form.
    pub fn name(self) -> &'static str {
        match self {
            RewardKind::Ch5 => "ch5",
            RewardKind::Accuracy => "accuracy",
            RewardKind::Log => "log",
            RewardKind::ClippedLog => "clipped-log",
            RewardKind::Linear => "linear",
            RewardKind::ClippedLinear => "clipped-linear",
        }
    }

    /// The terminal reward of an episode that made `moves` moves and whose prediction head gave
    /// the true label probability `q_y` (so `q_y > 1/2` means the argmax answer is right).
    pub fn reward(self, q_y: f32, moves: usize) -> f32 {
        let correct = q_y > P_Y;
        match self {
            RewardKind::Ch5 => r_acc(correct) + r_lat(moves),
            RewardKind::Accuracy => accuracy(correct),
            RewardKind::Log => log(q_y),
            RewardKind::ClippedLog => clipped_log(q_y),
            RewardKind::Linear => linear(q_y),
            RewardKind::ClippedLinear => clipped_linear(q_y),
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
            .ok_or_else(|| format!("unknown reward `{s}`: expected ch5, accuracy, log, clipped-log, linear or clipped-linear"))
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
pub fn log(q_y: f32) -> f32 {
    q_y.max(Q_FLOOR).ln() - P_Y.ln()
}

/// The clipped logarithmic reward: `max(log q - log p, 0)`.
pub fn clipped_log(q_y: f32) -> f32 {
    log(q_y).max(0.0)
}

/// Eq. 6.8: `q(y|tau) - p(y)`.
pub fn linear(q_y: f32) -> f32 {
    q_y - P_Y
}

/// Eq. 6.9: `max(q(y|tau), p(y)) - p(y)`.
pub fn clipped_linear(q_y: f32) -> f32 {
    q_y.max(P_Y) - P_Y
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
        assert!(close(RewardKind::Ch5.reward(0.9, 0), 1.5));
        assert!(close(RewardKind::Ch5.reward(0.9, 2), 1.25));
        for t in 0..=6 {
            assert!(RewardKind::Ch5.reward(0.1, t) < 0.0, "a wrong answer must cost, T = {t}");
        }
        // Fewer moves pay more for the same answer.
        assert!(RewardKind::Ch5.reward(0.9, 0) > RewardKind::Ch5.reward(0.9, 1));
    }

    #[test]
    fn accuracy_reward_is_one_for_the_argmax_label() {
        assert_eq!(RewardKind::Accuracy.reward(0.51, 3), 1.0);
        assert_eq!(RewardKind::Accuracy.reward(0.49, 0), 0.0);
    }

    #[test]
    fn logarithmic_rewards_are_log_ratios_to_the_prior() {
        assert!(close(log(0.5), 0.0));
        assert!(close(log(1.0), 2f32.ln()));
        assert!(close(log(0.25), -(2f32.ln())));
        assert!(close(clipped_log(0.25), 0.0));
        assert!(close(clipped_log(1.0), 2f32.ln()));
        assert!(log(0.0).is_finite());
    }

    #[test]
    fn linear_rewards_are_differences_to_the_prior() {
        assert!(close(linear(0.8), 0.3));
        assert!(close(linear(0.2), -0.3));
        assert!(close(clipped_linear(0.2), 0.0));
        assert!(close(clipped_linear(0.8), 0.3));
        assert!(close(RewardKind::ClippedLinear.reward(0.75, 5), 0.25));
    }

    #[test]
    fn names_round_trip() {
        for r in RewardKind::ALL {
            assert_eq!(r.name().parse::<RewardKind>(), Ok(r));
        }
        assert!("nope".parse::<RewardKind>().is_err());
    }
}
