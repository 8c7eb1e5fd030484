//! The model-based learner's planning: value iteration on the run's own counts and mean
//! rewards, once for the learned (certainty-equivalent) values and once for the optimistic
//! values that choose what to try.
//!
//! The optimism is MBIE-EB's (Strehl & Littman 2008, "An analysis of model-based interval
//! estimation for Markov decision processes"): a pair tried n times gets a bonus β/√n on its
//! mean reward, and a pair tried fewer than `known` times is worth the most any pair can be.
//! So the agent tries what it knows least until the bonus no longer pays for it, instead of
//! waiting for ε to stumble on it. Plain arithmetic on f64 (sums, products, one square root),
//! so the same counts give the same bits on every platform.

/// What value iteration reads: the counts and reward sums per (s, a).
pub(super) struct Counts<'a> {
    /// Visits per (s, a).
    pub visits: &'a [Vec<u64>],
    /// Visits per (s, a, s′).
    pub transitions: &'a [Vec<Vec<u64>>],
    /// Sum of the rewards per (s, a).
    pub reward_sum: &'a [Vec<f64>],
    /// Discount rate.
    pub gamma: f64,
}

/// How a pair with few or no visits is valued.
#[derive(Clone, Copy)]
pub(super) enum Values {
    /// The learned values: only pairs tried at least once count; an untried pair's Q is 0 and
    /// is never the greedy action (unless nothing in its state was tried).
    Learned,
    /// The optimistic values: β/√n on top of the mean reward, and `top` for a pair tried
    /// fewer than `known` times.
    Optimistic { bonus: f64, known: u64, top: f64 },
}

/// Value iteration stops when no state's value moves by more than this.
const TOLERANCE: f64 = 1e-9;
/// ... or after this many sweeps (γ = 0.9 from zero needs about 200).
const MAX_SWEEPS: usize = 5000;

/// Solve Q(s,a) = R̂(s,a) + extra + γ Σ P̂(s′|s,a) V(s′), V(s) = max over the pairs that count,
/// in place and warm-started from `q`'s current values (Gauss–Seidel sweeps in state order).
/// Returns the sweeps made.
pub(super) fn solve(q: &mut [Vec<f64>], v: &mut [f64], c: &Counts<'_>, values: Values) -> usize {
    let n_states = q.len();
    for sweep in 1..=MAX_SWEEPS {
        let mut moved = 0.0_f64;
        for s in 0..n_states {
            let new_v = backup(q, v, c, values, s);
            moved = moved.max((new_v - v[s]).abs());
            v[s] = new_v;
        }
        if moved <= TOLERANCE {
            return sweep;
        }
    }
    MAX_SWEEPS
}

/// One state's backup: its row of Q from the current V, and its new V.
fn backup(q: &mut [Vec<f64>], v: &[f64], c: &Counts<'_>, values: Values, s: usize) -> f64 {
    let mut best: Option<f64> = None;
    for (a, qa) in q[s].iter_mut().enumerate() {
        let n = c.visits[s][a];
        let value = match values {
            Values::Learned if n == 0 => {
                *qa = 0.0;
                continue;
            }
            Values::Optimistic { known, top, .. } if n < known => top,
            _ => {
                let nf = n as f64;
                let mut future = 0.0;
                for (s_next, count) in c.transitions[s][a].iter().enumerate() {
                    if *count > 0 {
                        future += *count as f64 * v[s_next];
                    }
                }
                let bonus = match values {
                    Values::Optimistic { bonus, .. } => bonus / nf.sqrt(),
                    Values::Learned => 0.0,
                };
                c.reward_sum[s][a] / nf + bonus + c.gamma * future / nf
            }
        };
        *qa = value;
        best = Some(best.map_or(value, |b: f64| b.max(value)));
    }
    best.unwrap_or(0.0)
}

/// The greedy action of a row among the pairs that count (`visits ≥ 1` for the learned
/// values, every pair for the optimistic ones): the first maximum, so the lowest index wins
/// ties, and action 0 where nothing counts.
pub(super) fn greedy(row: &[f64], visits: &[u64], learned: bool) -> usize {
    let mut best: Option<(usize, f64)> = None;
    for (a, x) in row.iter().enumerate() {
        if learned && visits[a] == 0 {
            continue;
        }
        if best.is_none_or(|(_, b)| *x > b) {
            best = Some((a, *x));
        }
    }
    best.map_or(0, |(a, _)| a)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two states: in s0, a1 pays 1 and stays; a0 pays 0 and moves to s1, where a0 pays 2.
    struct Chain {
        visits: Vec<Vec<u64>>,
        transitions: Vec<Vec<Vec<u64>>>,
        reward_sum: Vec<Vec<f64>>,
    }

    fn chain() -> Chain {
        Chain {
            visits: vec![vec![4, 4], vec![4, 0]],
            transitions: vec![vec![vec![0, 4], vec![4, 0]], vec![vec![4, 0], vec![0, 0]]],
            reward_sum: vec![vec![0.0, 4.0], vec![8.0, 0.0]],
        }
    }

    impl Chain {
        fn counts(&self, gamma: f64) -> Counts<'_> {
            Counts {
                visits: &self.visits,
                transitions: &self.transitions,
                reward_sum: &self.reward_sum,
                gamma,
            }
        }
    }

    /// Q and V of the chain, all 0.
    fn zeros() -> (Vec<Vec<f64>>, Vec<f64>) {
        (vec![vec![0.0; 2]; 2], vec![0.0; 2])
    }

    #[test]
    fn learned_values_are_the_fixed_point_of_the_empirical_model() {
        let chain = chain();
        let (c, visits) = (chain.counts(0.5), &chain.visits);
        let (mut q, mut v) = zeros();
        solve(&mut q, &mut v, &c, Values::Learned);
        // V0 = max(0 + 0.5 V1, 1 + 0.5 V0), V1 = 2 + 0.5 V0: staying pays 2, going 1.5.
        assert!((v[0] - 2.0).abs() < 1e-8, "{v:?}");
        assert!((v[1] - 3.0).abs() < 1e-8, "{v:?}");
        assert_eq!(q[1][1], 0.0, "an untried pair is 0 in the learned values");
        assert_eq!(greedy(&q[0], &visits[0], true), 1);
        assert_eq!(greedy(&q[1], &visits[1], true), 0);
    }

    #[test]
    fn optimism_values_untried_pairs_at_the_top_and_shrinks_with_visits() {
        let chain = chain();
        let (c, visits) = (chain.counts(0.5), &chain.visits);
        let top = (2.0 + 1.0) / (1.0 - 0.5);
        let (mut q, mut v) = zeros();
        let values = Values::Optimistic {
            bonus: 1.0,
            known: 1,
            top,
        };
        solve(&mut q, &mut v, &c, values);
        assert_eq!(q[1][1], top);
        assert_eq!(greedy(&q[1], &visits[1], false), 1, "the untried pair");
        let (mut learned, mut lv) = zeros();
        solve(&mut learned, &mut lv, &c, Values::Learned);
        assert!(q[0][1] > learned[0][1] + 0.5, "β/√4 = 0.5 on the reward");
        // R-max: below `known` visits a pair is worth the top.
        let rmax = Values::Optimistic {
            bonus: 0.0,
            known: 5,
            top,
        };
        solve(&mut q, &mut v, &c, rmax);
        assert!(q.iter().flatten().all(|x| *x == top), "{q:?}");
    }

    #[test]
    fn a_warm_start_needs_few_sweeps() {
        let chain = chain();
        let c = chain.counts(0.9);
        let (mut q, mut v) = zeros();
        let cold = solve(&mut q, &mut v, &c, Values::Learned);
        let warm = solve(&mut q, &mut v, &c, Values::Learned);
        assert!(cold > 50 && warm <= 2, "{cold} then {warm}");
    }
}
