//! The offline episode runner (thesis appendix B.4/B.5): learn for N steps on a model, then
//! report the step at which the optimal policy was learned and kept, and the Q-estimator.
//!
//! Two RNG streams come from one seed: stream 0 drives the agent's exploration, stream 1 the
//! model's transitions, so changing the arithmetic does not change the dice the model throws.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::{ModelReward, OfflineModel};
use nxt_core::learn::{Agent, LearningParams, OptimalSet};

/// What one learning process on a model produced.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeResult {
    /// The step (1-based) from which the policy was optimal until the end; `None` if the final
    /// policy is not optimal (or no optimal set was given).
    pub step_learned: Option<u64>,
    /// Thesis's Q-estimator: best / second-best Q of s1 when learned, 0.5 when not (as in
    /// appendix B.5); `None` when the second-best value is not positive (ratio meaningless).
    pub estimator: Option<f64>,
    /// Final greedy policy.
    pub policy: Vec<usize>,
    /// Final Q.
    pub q: Vec<Vec<f64>>,
    /// Fixed-point overflows.
    pub overflows: u64,
}

/// The thesis's Q-estimator for state `s`: best over second-best Q.
pub(crate) fn q_estimator(q_row: &[f64]) -> Option<f64> {
    let mut v = q_row.to_vec();
    v.sort_by(|a, b| b.total_cmp(a));
    match v.as_slice() {
        [best, second, ..] if *second > 0.0 => Some(best / second),
        _ => None,
    }
}

fn finish(agent: &Agent) -> EpisodeResult {
    let step_learned = agent.convergence().step_learned;
    let q = agent.q();
    let estimator = match step_learned {
        Some(_) => q.first().and_then(|row| q_estimator(row)),
        None => Some(0.5),
    };
    EpisodeResult {
        step_learned,
        estimator,
        policy: agent.policy().to_vec(),
        q,
        overflows: agent.overflows(),
    }
}

/// Learn for `steps` steps on `model` starting in state 0 (no contact), recording the
/// (s, a, s′) history when `history` is given.
pub fn run_episode(
    model: &OfflineModel,
    params: &LearningParams,
    optimal: Option<&OptimalSet>,
    steps: u64,
    seed: u64,
    mut history: Option<&mut Vec<(usize, usize, usize)>>,
) -> EpisodeResult {
    let mut agent = Agent::new(model.n_states(), model.n_actions(), params, seed);
    agent.set_optimal(optimal.cloned());
    let mut world = ChaCha8Rng::seed_from_u64(seed);
    world.set_stream(1);
    let mut s = 0;
    for _ in 0..steps {
        let a = agent.select_action(s);
        let sp = model.next_state(s, a, &mut world);
        agent.learn(s, a, model.reward(s, a, sp), sp);
        if let Some(h) = history.as_deref_mut() {
            h.push((s, a, sp));
        }
        s = sp;
    }
    agent.flush();
    finish(&agent)
}

/// Feed a fixed (s, a, s′) history through a fresh agent (the precision study of thesis §4.2.2:
/// the same experience through f64 and through fixed point).
pub fn replay_history(
    n_states: usize,
    n_actions: usize,
    history: &[(usize, usize, usize)],
    reward: &ModelReward,
    params: &LearningParams,
    optimal: Option<&OptimalSet>,
) -> EpisodeResult {
    let mut agent = Agent::new(n_states, n_actions, params, 0);
    agent.set_optimal(optimal.cloned());
    for &(s, a, sp) in history {
        agent.learn(s, a, reward.reward(s, a, sp), sp);
    }
    agent.flush();
    finish(&agent)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelKind;

    #[test]
    fn estimator_is_best_over_second() {
        assert_eq!(q_estimator(&[1.0, 4.0, 2.0]), Some(2.0));
        assert_eq!(q_estimator(&[1.0, 0.0, -1.0]), None);
    }

    #[test]
    fn episodes_are_reproducible() {
        let m = OfflineModel::load(&ModelKind::Frequentist).unwrap();
        let p = LearningParams::thesis();
        let opt = OptimalSet::new(vec![vec![3], vec![2], vec![1], vec![1, 2]]);
        let a = run_episode(&m, &p, Some(&opt), 2000, 11, None);
        let b = run_episode(&m, &p, Some(&opt), 2000, 11, None);
        assert_eq!(a, b);
    }
}
