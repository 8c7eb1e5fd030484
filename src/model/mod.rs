//! Offline models of the robot in its enclosure, for learning without a robot (thesis §3.3):
//! the hand-written conceptual model of appendix B.2, the frequentist model built from
//! recorded transition counts (appendix B.1/B.3, shipped as `configs/models/wander1-counts.json`),
//! and counts from any trace (`from-trace`, via [`TransitionCounts::from_transitions`]).
//!
//! An [`OfflineModel`] samples s′ for (s, a) from its own seeded RNG and gives the simulation
//! reward; [`episode`] runs the agent on it. No clock, no I/O beyond reading counts files.

pub(crate) mod counts;
pub(crate) mod episode;

use std::fmt;
use std::str::FromStr;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use nxt_core::task::Task;

pub use counts::{transitions_of, ModelError, TransitionCounts};
pub use episode::{replay_history, run_episode, EpisodeResult};

/// How s′ is drawn.
#[derive(Debug, Clone, PartialEq)]
pub enum Dynamics {
    /// Appendix B.2, wander-1 only.
    Conceptual,
    /// P(s′ | s, a) from counts, sampled as appendix B.3 does.
    Table(Vec<Vec<Vec<f64>>>),
}

/// The reward an offline model gives.
#[derive(Debug, Clone, PartialEq)]
pub enum ModelReward {
    /// Thesis Fig 3.4: by s′ (and a when s′ = no contact): stop 0, turn 0.1, forward 1;
    /// one bumper −0.2, both −0.7. Meant for the wander-1 layout.
    Wander1,
    /// The same reward every step (thesis Table 4.4's worst case uses R = 1).
    Constant(f64),
    /// A table `[a][s′]`, e.g. from [`ModelReward::for_task`].
    Table(Vec<Vec<f64>>),
}

impl ModelReward {
    /// The task's offline reward ([`Task::model_reward`]) as a table; for wander-1 it equals
    /// [`ModelReward::Wander1`].
    pub fn for_task(task: &Task) -> Self {
        ModelReward::Table(
            (0..task.n_actions())
                .map(|a| {
                    (0..task.n_states())
                        .map(|sp| task.model_reward(a, sp))
                        .collect()
                })
                .collect(),
        )
    }

    /// The reward of (s, a, s′), 0-based (0 outside a table).
    pub fn reward(&self, _s: usize, a: usize, sp: usize) -> f64 {
        match self {
            ModelReward::Constant(r) => *r,
            ModelReward::Table(t) => t.get(a).and_then(|row| row.get(sp)).copied().unwrap_or(0.0),
            ModelReward::Wander1 => match sp {
                0 => match a {
                    0 => 0.0,
                    1 | 2 => 0.1,
                    _ => 1.0,
                },
                1 | 2 => -0.2,
                _ => -0.7,
            },
        }
    }
}

/// A model the agent can learn on offline.
#[derive(Debug, Clone, PartialEq)]
pub struct OfflineModel {
    name: String,
    n_states: usize,
    n_actions: usize,
    dynamics: Dynamics,
    reward: ModelReward,
}

/// Which model `--model` names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ModelKind {
    /// Appendix B.2.
    Conceptual,
    /// The shipped thesis counts (`wander1-counts`).
    Frequentist,
    /// A counts file by path or name (e.g. from `nxt-learn model from-trace` or `collect`).
    Counts(String),
}

impl FromStr for ModelKind {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s {
            "conceptual" => ModelKind::Conceptual,
            "frequentist" => ModelKind::Frequentist,
            other => ModelKind::Counts(other.to_string()),
        })
    }
}

impl fmt::Display for ModelKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ModelKind::Conceptual => f.write_str("conceptual"),
            ModelKind::Frequentist => f.write_str("frequentist"),
            ModelKind::Counts(p) => f.write_str(p),
        }
    }
}

impl OfflineModel {
    /// Build the named model with the wander-1 reward of Fig 3.4.
    pub fn load(kind: &ModelKind) -> Result<Self, ModelError> {
        match kind {
            ModelKind::Conceptual => Ok(Self::conceptual()),
            ModelKind::Frequentist => {
                Self::from_counts("frequentist", &TransitionCounts::load("wander1-counts")?)
            }
            ModelKind::Counts(p) => Self::from_counts(p, &TransitionCounts::load(p)?),
        }
    }

    /// The conceptual wander-1 model (appendix B.2).
    pub fn conceptual() -> Self {
        Self {
            name: "conceptual".into(),
            n_states: 4,
            n_actions: 4,
            dynamics: Dynamics::Conceptual,
            reward: ModelReward::Wander1,
        }
    }

    /// A frequentist model from counts, with the wander-1 reward.
    pub fn from_counts(name: &str, counts: &TransitionCounts) -> Result<Self, ModelError> {
        Ok(Self {
            name: name.to_string(),
            n_states: counts.n_states(),
            n_actions: counts.n_actions(),
            dynamics: Dynamics::Table(counts.probabilities()),
            reward: ModelReward::Wander1,
        })
    }

    /// The same dynamics with another reward.
    pub fn with_reward(mut self, reward: ModelReward) -> Self {
        self.reward = reward;
        self
    }

    /// The model's name (`frequentist`, `conceptual`, a file).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Number of states.
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// Number of actions.
    pub fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// The reward function.
    pub fn reward_fn(&self) -> &ModelReward {
        &self.reward
    }

    /// The reward of (s, a, s′).
    pub fn reward(&self, s: usize, a: usize, sp: usize) -> f64 {
        self.reward.reward(s, a, sp)
    }

    /// Draw s′ for (s, a).
    pub fn next_state(&self, s: usize, a: usize, rng: &mut ChaCha8Rng) -> usize {
        match &self.dynamics {
            Dynamics::Conceptual => conceptual_next(s, a, rng.gen::<f64>() - 0.02),
            Dynamics::Table(p) => {
                let row = &p[s.min(self.n_states - 1)][a.min(self.n_actions - 1)];
                let u = rng.gen::<f64>();
                let mut acc = 0.0;
                for (sp, pi) in row.iter().enumerate() {
                    acc += pi;
                    if u < acc {
                        return sp;
                    }
                }
                // Rounding left u above the last partial sum: take the last reachable state.
                row.iter().rposition(|p| *p > 0.0).unwrap_or(s)
            }
        }
    }
}

/// Appendix B.2, 0-based: `u` is the thesis's `uncertainty = rand - 0.02`.
fn conceptual_next(s: usize, a: usize, u: f64) -> usize {
    // Each arm lists (bound, s′) pairs tried in order, then the default s′ (1-based as printed).
    let pick = |arms: &[(f64, usize)], default: usize| {
        arms.iter()
            .find(|(b, _)| u < *b)
            .map_or(default, |(_, sp)| *sp)
            - 1
    };
    match (a, s) {
        (0, s) => s,
        (1, 0) => pick(&[(0.02, 3), (0.1, 2)], 1),
        (1, 1) => pick(&[(0.05, 3), (0.1, 2)], 4),
        (1, 2) => pick(&[(0.02, 3), (0.1, 2)], 1),
        (1, _) => pick(&[(0.05, 3), (0.1, 2)], 1),
        (2, 0) => pick(&[(0.02, 2), (0.1, 3)], 1),
        (2, 1) => pick(&[(0.02, 3), (0.1, 2)], 1),
        (2, 2) => pick(&[(0.05, 3), (0.1, 2)], 4),
        (2, _) => pick(&[(0.05, 3), (0.1, 2)], 1),
        (_, 0) => pick(&[(0.05, 4), (0.1, 3), (0.15, 2)], 1),
        (_, 1) | (_, 2) => pick(&[(0.2, 1)], 4),
        (_, _) => 3,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn fig_3_4_reward() {
        let r = ModelReward::Wander1;
        assert_eq!(r.reward(1, 3, 0), 1.0);
        assert_eq!(r.reward(0, 1, 0), 0.1);
        assert_eq!(r.reward(0, 0, 0), 0.0);
        assert_eq!(r.reward(0, 3, 2), -0.2);
        assert_eq!(r.reward(0, 3, 3), -0.7);
    }

    #[test]
    fn conceptual_model_follows_appendix_b2() {
        // Stop never changes the state; forward from both contacts stays there.
        assert_eq!(conceptual_next(2, 0, 0.5), 2);
        assert_eq!(conceptual_next(3, 3, 0.0), 3);
        // Right turn from right contact mostly reaches both contacts (Fig 3.5: 0.9).
        assert_eq!(conceptual_next(2, 2, 0.5), 3);
        assert_eq!(conceptual_next(2, 2, 0.01), 2);
        assert_eq!(conceptual_next(0, 3, 0.12), 1);
    }

    #[test]
    fn frequentist_sampling_matches_counts() {
        let m = OfflineModel::load(&ModelKind::Frequentist).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 20_000;
        // s2 (left bumper), right turn: counts [77, 37, 0, 1] → P(s1) = 77/115.
        let hits = (0..n).filter(|_| m.next_state(1, 2, &mut rng) == 0).count();
        let p = hits as f64 / n as f64;
        assert!((p - 77.0 / 115.0).abs() < 0.02, "{p}");
        let never = (0..n).filter(|_| m.next_state(1, 2, &mut rng) == 2).count();
        assert_eq!(never, 0);
    }
}
