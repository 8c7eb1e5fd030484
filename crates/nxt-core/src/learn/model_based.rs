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

use rand::Rng;
use serde::{Deserialize, Serialize};

/// What followed (s, a, s′) when b was then taken in s′: how often, the rewards of that second
/// step and where it led.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(super) struct Followed {
    /// `((s · actions + a) · states + s′) · actions + b`.
    pub key: usize,
    pub n: u64,
    #[serde(with = "super::exact::one")]
    pub reward_sum: f64,
    /// Visits per state after the second step.
    pub next: Vec<u64>,
}

/// The table of what followed, sorted by key, and the last step, whose successor it waits for.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub(super) struct History {
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub followed: Vec<Followed>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last: Option<[usize; 3]>,
}

impl History {
    pub(super) fn is_empty(&self) -> bool {
        self.followed.is_empty() && self.last.is_none()
    }

    /// Record the step (s, a, r, s′). It extends the last step when it starts where that one
    /// ended; a chain break (a reconnect, a new segment) starts afresh.
    pub(super) fn record(&mut self, step: (usize, usize, f64, usize), ns: usize, na: usize) {
        let (s, a, reward, s_next) = step;
        if let Some([ps, pa, pn]) = self.last {
            if pn == s {
                let key = ((ps * na + pa) * ns + s) * na + a;
                let i = match self.followed.binary_search_by_key(&key, |f| f.key) {
                    Ok(i) => i,
                    Err(i) => {
                        let entry = Followed {
                            key,
                            n: 0,
                            reward_sum: 0.0,
                            next: vec![0; ns],
                        };
                        self.followed.insert(i, entry);
                        i
                    }
                };
                let f = &mut self.followed[i];
                f.n += 1;
                f.reward_sum += reward;
                f.next[s_next] += 1;
            }
        }
        self.last = Some([s, a, s_next]);
    }

    /// True when every entry fits the sizes, is sorted and counts what it holds.
    pub(super) fn fits(&self, ns: usize, na: usize) -> bool {
        let keys_sorted = self.followed.windows(2).all(|w| w[0].key < w[1].key);
        let entries_ok = self.followed.iter().all(|f| {
            f.key < ns * na * ns * na
                && f.next.len() == ns
                && f.next.iter().sum::<u64>() == f.n
                && f.n > 0
        });
        let last_ok = self.last.is_none_or(|[s, a, n]| s < ns && a < na && n < ns);
        keys_sorted && entries_ok && last_ok
    }

    pub(super) fn first_non_finite(&self) -> Option<f64> {
        self.followed
            .iter()
            .map(|f| f.reward_sum)
            .find(|x| !x.is_finite())
    }

    /// For each (s, a, s′), the entry of what followed when `policy`'s action was taken in s′.
    pub(super) fn under<'a>(&'a self, policy: &[usize], ns: usize, na: usize) -> Follow<'a> {
        let mut index = vec![None; ns * na * ns];
        for f in &self.followed {
            let (triple, b) = (f.key / na, f.key % na);
            if policy.get(triple % ns) == Some(&b) {
                index[triple] = Some(f);
            }
        }
        Follow { index }
    }
}

/// What followed each (s, a, s′) under one policy, for the backups.
pub(super) struct Follow<'a> {
    index: Vec<Option<&'a Followed>>,
}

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
    /// What followed each (s, a, s′) under the policy, where the values read one step of
    /// history (`history = 1`).
    pub follow: Option<&'a Follow<'a>>,
}

impl<'a> Counts<'a> {
    /// The one-step counts, with no history read.
    pub(super) fn new(
        visits: &'a [Vec<u64>],
        transitions: &'a [Vec<Vec<u64>>],
        reward_sum: &'a [Vec<f64>],
        gamma: f64,
    ) -> Self {
        Counts {
            visits,
            transitions,
            reward_sum,
            gamma,
            follow: None,
        }
    }
}

/// How a pair with few or no visits is valued.
#[derive(Clone, Copy)]
pub(super) enum Values {
    /// The learned values: only pairs tried at least once count; an untried pair's Q is 0 and
    /// is never the greedy action (unless nothing in its state was tried). `penalty`/√n comes
    /// off a pair's mean reward (the task's `pessimism`).
    Learned { penalty: f64 },
    /// The optimistic values: β/√n on top of the mean reward, and `top` for a pair tried
    /// fewer than `known` times.
    Optimistic { bonus: f64, known: u64, top: f64 },
}

impl Values {
    /// The learned values without a penalty.
    #[cfg(test)]
    pub(crate) const LEARNED: Values = Values::Learned { penalty: 0.0 };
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
            Values::Learned { .. } if n == 0 => {
                *qa = 0.0;
                continue;
            }
            Values::Optimistic { known, top, .. } if n < known => top,
            Values::Optimistic { bonus, .. } => pair_value(c, v, s, a, bonus),
            Values::Learned { penalty } => pair_value(c, v, s, a, -penalty),
        };
        *qa = value;
        best = Some(best.map_or(value, |b: f64| b.max(value)));
    }
    best.unwrap_or(0.0)
}

/// A tried pair's value from the counts and V: its mean reward, `extra`/√n (the bonus, or
/// less the penalty), and the discounted values of where it led, each successor valued by
/// what followed it under the policy where that was seen.
fn pair_value(c: &Counts<'_>, v: &[f64], s: usize, a: usize, extra: f64) -> f64 {
    let nf = c.visits[s][a] as f64;
    let na = c.visits[s].len();
    let mut future = 0.0;
    for (s_next, count) in c.transitions[s][a].iter().enumerate() {
        if *count > 0 {
            let seen = c
                .follow
                .and_then(|f| f.index[(s * na + a) * v.len() + s_next]);
            let w = match seen {
                Some(f) => followed_value(f, v, c.gamma),
                None => v[s_next],
            };
            future += *count as f64 * w;
        }
    }
    c.reward_sum[s][a] / nf + extra / nf.sqrt() + c.gamma * future / nf
}

/// The learned values of following `policy` (no maximum): V(s) is the value of the pair
/// (s, π(s)) as [`solve`] values it, 0 where that pair was never tried. Gauss–Seidel sweeps
/// from `v`'s values, in place; returns the sweeps made.
pub(super) fn evaluate(v: &mut [f64], c: &Counts<'_>, policy: &[usize], penalty: f64) -> usize {
    for sweep in 1..=MAX_SWEEPS {
        let mut moved = 0.0_f64;
        for (s, &a) in policy.iter().enumerate().take(v.len()) {
            let tried = c.visits[s].get(a).is_some_and(|n| *n > 0);
            let new_v = if tried {
                pair_value(c, v, s, a, -penalty)
            } else {
                0.0
            };
            moved = moved.max((new_v - v[s]).abs());
            v[s] = new_v;
        }
        if moved <= TOLERANCE {
            return sweep;
        }
    }
    MAX_SWEEPS
}

/// The value of s′ reached by (s, a) and left by the policy's action, as seen: the mean second
/// reward plus the discounted one-step values after it.
fn followed_value(f: &Followed, v: &[f64], gamma: f64) -> f64 {
    let nf = f.n as f64;
    let mut after = 0.0;
    for (s2, k) in f.next.iter().enumerate() {
        if *k > 0 {
            after += *k as f64 * v[s2];
        }
    }
    f.reward_sum / nf + gamma * after / nf
}

/// One model drawn from the posterior of the counts, for posterior sampling (PSRL, Osband,
/// Russo & Van Roy 2013, "(More) efficient reinforcement learning via posterior sampling").
/// Per tried (s, a): the successors' probabilities from a Dirichlet over the successors seen,
/// with the counts as its parameters, and the mean reward from a normal around the seen mean
/// with standard deviation 1/√n (the rewards span less than 2). Pairs tried fewer than
/// `known` times are left to the caller, as in the optimistic values.
pub(super) struct Sampled {
    /// P(s′ | s, a), 0 where nothing was seen.
    pub p: Vec<Vec<Vec<f64>>>,
    /// The drawn mean reward per (s, a).
    pub r: Vec<Vec<f64>>,
}

impl Sampled {
    pub(super) fn draw(c: &Counts<'_>, rng: &mut impl Rng) -> Self {
        let ns = c.visits.len();
        let mut p = Vec::with_capacity(ns);
        let mut r = Vec::with_capacity(ns);
        for (s, row) in c.visits.iter().enumerate() {
            let mut p_row = Vec::with_capacity(row.len());
            let mut r_row = Vec::with_capacity(row.len());
            for (a, n) in row.iter().enumerate() {
                if *n == 0 {
                    p_row.push(vec![0.0; ns]);
                    r_row.push(0.0);
                    continue;
                }
                let mut w: Vec<f64> = c.transitions[s][a]
                    .iter()
                    .map(|k| if *k > 0 { gamma_draw(*k, rng) } else { 0.0 })
                    .collect();
                let total: f64 = w.iter().sum();
                w.iter_mut().for_each(|x| *x /= total);
                p_row.push(w);
                let nf = *n as f64;
                r_row.push(c.reward_sum[s][a] / nf + normal_draw(rng) / nf.sqrt());
            }
            p.push(p_row);
            r.push(r_row);
        }
        Self { p, r }
    }
}

/// Value iteration on a drawn model, warm-started from `q`: a pair tried fewer than `known`
/// times is worth `top`, as in the optimistic values. Returns the sweeps made.
pub(super) fn solve_sampled(
    q: &mut [Vec<f64>],
    v: &mut [f64],
    m: &Sampled,
    visits: &[Vec<u64>],
    known: u64,
    top: f64,
    gamma: f64,
) -> usize {
    for sweep in 1..=MAX_SWEEPS {
        let mut moved = 0.0_f64;
        for s in 0..q.len() {
            let mut best = f64::NEG_INFINITY;
            for (a, qa) in q[s].iter_mut().enumerate() {
                *qa = if visits[s][a] < known {
                    top
                } else {
                    let future: f64 = m.p[s][a].iter().zip(v.iter()).map(|(p, x)| p * x).sum();
                    m.r[s][a] + gamma * future
                };
                best = best.max(*qa);
            }
            moved = moved.max((best - v[s]).abs());
            v[s] = best;
        }
        if moved <= TOLERANCE {
            return sweep;
        }
    }
    MAX_SWEEPS
}

/// A Gamma(k, 1) variate for a whole k ≥ 1: the sum of k unit exponentials, or for large k
/// the Wilson–Hilferty cube of a normal (its error is far below the posterior's spread
/// there). `libm`'s logarithm, so a seed gives the same bits on every platform.
fn gamma_draw(k: u64, rng: &mut impl Rng) -> f64 {
    if k <= 32 {
        (0..k)
            .map(|_| -crate::fmath::ln(1.0 - rng.gen::<f64>()))
            .sum()
    } else {
        let kf = k as f64;
        let c = 1.0 / (9.0 * kf);
        let x = 1.0 - c + normal_draw(rng) * c.sqrt();
        kf * (x * x * x).max(0.0)
    }
}

/// A standard normal variate as the sum of 12 uniforms less 6 (Irwin–Hall): plain
/// arithmetic, the same bits everywhere, and its tails beyond ±6 do not matter here.
fn normal_draw(rng: &mut impl Rng) -> f64 {
    (0..12).map(|_| rng.gen::<f64>()).sum::<f64>() - 6.0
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
            Counts::new(&self.visits, &self.transitions, &self.reward_sum, gamma)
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
        solve(&mut q, &mut v, &c, Values::LEARNED);
        // V0 = max(0 + 0.5 V1, 1 + 0.5 V0), V1 = 2 + 0.5 V0: staying pays 2, going 1.5.
        assert!((v[0] - 2.0).abs() < 1e-8, "{v:?}");
        assert!((v[1] - 3.0).abs() < 1e-8, "{v:?}");
        assert_eq!(q[1][1], 0.0, "an untried pair is 0 in the learned values");
        assert_eq!(greedy(&q[0], &visits[0], true), 1);
        assert_eq!(greedy(&q[1], &visits[1], true), 0);
    }

    #[test]
    fn evaluating_a_policy_follows_it_where_solving_takes_the_best() {
        let chain = chain();
        let c = chain.counts(0.5);
        // Going (a0 in s0) then staying in s1: V0 = 0 + 0.5 V1, V1 = 2 + 0.5 V0, so V0 = 4/3
        // and V1 = 8/3, below the best policy's 2 and 3.
        let mut v = vec![0.0; 2];
        evaluate(&mut v, &c, &[0, 0], 0.0);
        assert!((v[0] - 4.0 / 3.0).abs() < 1e-8, "{v:?}");
        assert!((v[1] - 8.0 / 3.0).abs() < 1e-8, "{v:?}");
        // An untried pair is worth 0, as in the learned values.
        let mut v = vec![0.0; 2];
        evaluate(&mut v, &c, &[1, 1], 0.0);
        assert!((v[0] - 2.0).abs() < 1e-8 && v[1] == 0.0, "{v:?}");
    }

    #[test]
    fn pessimism_keeps_the_well_tried_action_over_a_lucky_one() {
        // One state that stays put: a0 paid 0.5 on each of 100 tries, a1 0.6 on its one try.
        let visits = vec![vec![100, 1]];
        let transitions = vec![vec![vec![100], vec![1]]];
        let reward_sum = vec![vec![50.0, 0.6]];
        let c = Counts::new(&visits, &transitions, &reward_sum, 0.5);
        let greedy_with = |penalty: f64| {
            let (mut q, mut v) = (vec![vec![0.0; 2]], vec![0.0]);
            solve(&mut q, &mut v, &c, Values::Learned { penalty });
            (greedy(&q[0], &visits[0], true), q)
        };
        assert_eq!(greedy_with(0.0).0, 1, "the mean alone trusts the one try");
        let (a, q) = greedy_with(0.5);
        assert_eq!(a, 0, "{q:?}");
        // Q = r̂ − κ/√n + γ V: a0 = 0.5 − 0.05 + 0.5 V with V = a0's own value, 0.9.
        assert!((q[0][0] - 0.9).abs() < 1e-8, "{q:?}");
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
        solve(&mut learned, &mut lv, &c, Values::LEARNED);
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
    fn history_follows_a_chain_and_starts_afresh_at_a_break() {
        let mut h = History::default();
        h.record((0, 1, 0.5, 1), 2, 2);
        h.record((1, 0, 1.0, 0), 2, 2);
        h.record((0, 1, 0.5, 1), 2, 2);
        // A break: this step starts in 0, the last ended in 1.
        h.record((0, 0, 2.0, 0), 2, 2);
        assert_eq!(h.followed.len(), 2, "{h:?}");
        let key = |s: usize, a: usize, s1: usize, b: usize| ((s * 2 + a) * 2 + s1) * 2 + b;
        assert_eq!(h.followed[0].key, key(0, 1, 1, 0));
        assert_eq!(
            (h.followed[0].n, h.followed[0].next.clone()),
            (1, vec![1, 0])
        );
        assert_eq!(h.followed[1].key, key(1, 0, 0, 1));
        assert!(h.fits(2, 2));
        assert!(!h.fits(2, 1), "a key beyond the sizes");
        let follow = h.under(&[1, 0], 2, 2);
        assert!(
            follow.index[3].is_some(),
            "(0, 1, 1) then the policy's 0 in 1"
        );
        assert!(h.under(&[1, 1], 2, 2).index[3].is_none());
    }

    #[test]
    fn a_warm_start_needs_few_sweeps() {
        let chain = chain();
        let c = chain.counts(0.9);
        let (mut q, mut v) = zeros();
        let cold = solve(&mut q, &mut v, &c, Values::LEARNED);
        let warm = solve(&mut q, &mut v, &c, Values::LEARNED);
        assert!(cold > 50 && warm <= 2, "{cold} then {warm}");
    }
}
