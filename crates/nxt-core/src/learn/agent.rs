//! The tabular agent: Q, V, greedy policy, visit and transition counts, a seeded RNG and the
//! convergence tracker, all in one serialisable value so a run can checkpoint and resume bit
//! for bit.
//!
//! The update and the policy rule follow thesis Fig 3.8 exactly: after updating Q(s,a), V(s)
//! and Policy(s) are recomputed for the visited state only, scanning actions in index order and
//! replacing the incumbent only on a strictly greater value, so the lowest index wins ties and
//! the initial policy (all zeros, "stop") persists until some action beats it.

use std::collections::VecDeque;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::model_based::{self, Counts, History, Sampled, Values};
use super::{exact, fixed};
use crate::task::params::{
    AgentKind, Arithmetic, Exploration, Explore, LearningParams, Replan, UpdateRule,
};
use crate::task::OptimalSet;

/// The Q-table in the chosen arithmetic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
enum Table {
    F64 {
        #[serde(with = "exact::mat")]
        q: Vec<Vec<f64>>,
        #[serde(with = "exact::vec")]
        v: Vec<f64>,
    },
    Fixed {
        fp: i32,
        q: Vec<Vec<i32>>,
        v: Vec<i32>,
    },
}

impl Table {
    fn zeros(n_states: usize, n_actions: usize, arithmetic: Arithmetic) -> Self {
        match arithmetic {
            Arithmetic::F64 => Table::F64 {
                q: vec![vec![0.0; n_actions]; n_states],
                v: vec![0.0; n_states],
            },
            Arithmetic::Fixed { fp } => Table::Fixed {
                fp,
                q: vec![vec![0; n_actions]; n_states],
                v: vec![0; n_states],
            },
        }
    }

    fn q_f64(&self) -> Vec<Vec<f64>> {
        match self {
            Table::F64 { q, .. } => q.clone(),
            Table::Fixed { fp, q, .. } => q
                .iter()
                .map(|row| row.iter().map(|x| fixed::from_fixed(*x, *fp)).collect())
                .collect(),
        }
    }

    fn q_row_f64(&self, s: usize) -> Vec<f64> {
        match self {
            Table::F64 { q, .. } => q[s].clone(),
            Table::Fixed { fp, q, .. } => q[s].iter().map(|x| fixed::from_fixed(*x, *fp)).collect(),
        }
    }

    fn v_f64(&self) -> Vec<f64> {
        match self {
            Table::F64 { v, .. } => v.clone(),
            Table::Fixed { fp, v, .. } => v.iter().map(|x| fixed::from_fixed(*x, *fp)).collect(),
        }
    }

    /// Re-express the same values in another arithmetic (live tuning of `arithmetic`).
    fn converted(&self, arithmetic: Arithmetic) -> Self {
        let q = self.q_f64();
        let v = self.v_f64();
        match arithmetic {
            Arithmetic::F64 => Table::F64 { q, v },
            Arithmetic::Fixed { fp } => Table::Fixed {
                fp,
                q: q.iter()
                    .map(|r| r.iter().map(|x| fixed::to_fixed(*x, fp)).collect())
                    .collect(),
                v: v.iter().map(|x| fixed::to_fixed(*x, fp)).collect(),
            },
        }
    }
}

/// An update waiting for SARSA's next action.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Pending {
    s: usize,
    a: usize,
    #[serde(with = "exact::one")]
    reward: f64,
    s_next: usize,
    step: u64,
}

/// How far learning has settled; see [`Agent::convergence`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Convergence {
    /// Updates applied so far.
    pub steps: u64,
    /// Updates since some state's greedy action last changed.
    pub steps_since_policy_change: u64,
    /// Largest |ΔQ| among the last `window` updates (0 before the first).
    pub max_abs_delta_q: f64,
    /// The window length, in updates.
    pub window: u64,
    /// The step at which the policy last became optimal and has stayed so since, when an
    /// optimal set is known ([`Agent::set_optimal`]) and the policy is optimal now.
    pub step_learned: Option<u64>,
}

/// The convergence tracker's state (part of the checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Tracker {
    last_policy_change: u64,
    #[serde(with = "exact::deque")]
    recent_abs_dq: VecDeque<f64>,
    step_learned: Option<u64>,
}

/// Declares the agent's fields once for two structs: [`Agent`] and the unchecked shape a
/// checkpoint is first read into, so a damaged checkpoint is refused instead of panicking later.
macro_rules! agent_fields {
    ($(#[$meta:meta])* $vis:vis struct $name:ident) => {
        $(#[$meta])*
        $vis struct $name {
            n_states: usize,
            n_actions: usize,
            #[serde(with = "exact::params")]
            params: LearningParams,
            table: Table,
            policy: Vec<usize>,
            visits: Vec<Vec<u64>>,
            transitions: Vec<Vec<Vec<u64>>>,
            rng: ChaCha8Rng,
            step: u64,
            overflows: u64,
            pending: Option<Pending>,
            tracker: Tracker,
            optimal: Option<OptimalSet>,
            /// Dyna-Q's model of the steps learned while planning was on; empty while it is off.
            #[serde(default, skip_serializing_if = "Model::is_empty")]
            model: Model,
            /// The model-based agent's reward sums and optimistic values; absent for the
            /// thesis agent.
            #[serde(default, skip_serializing_if = "Option::is_none")]
            mb: Option<ModelState>,
        }
    };
}

/// What the model-based agent keeps besides the counts every agent keeps: the reward sums
/// per (s, a), the optimistic values it acts on (warm starts for the next solve, so they are
/// part of the checkpoint) and the highest reward seen, which bounds what any pair is worth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct ModelState {
    #[serde(with = "exact::mat")]
    reward_sum: Vec<Vec<f64>>,
    #[serde(with = "exact::mat")]
    optimistic: Vec<Vec<f64>>,
    #[serde(with = "exact::vec")]
    optimistic_v: Vec<f64>,
    #[serde(with = "exact::one")]
    reward_top: f64,
    /// `replan = "doubling"`: the visits per (s, a) in the episode under way (empty before
    /// the first), and the policy followed in it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    episode: Vec<Vec<u64>>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    acting: Vec<usize>,
    /// `greedy_every > 0`: the episodes begun, which say whose turn the next one is.
    #[serde(default, skip_serializing_if = "is_zero")]
    episodes: u64,
    /// `history = 1`: what followed each step.
    #[serde(default, skip_serializing_if = "History::is_empty")]
    history: History,
    /// `select_min_steps > 0`: the return measured for each policy a greedy episode followed,
    /// in the order they were first followed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    measured: Vec<Measured>,
    /// `select_min_steps > 0`: the episode under way is a greedy one, measured in `measured`.
    #[serde(default, skip_serializing_if = "is_false")]
    measuring: bool,
    /// The policy the agent reports and exploits instead of the learned one (empty: the
    /// learned policy). With `select_min_steps > 0`, the measured policy whose return beats
    /// the learned policy's; else, with `history = 1`, the policy the model values most when
    /// the rounds of solving did not settle on one.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    selected: Vec<usize>,
    /// `report_pessimism > 0`: the values of the kept policy's own solve, the warm start of
    /// the next one, and the policy its rounds last ended on (empty until the first solve).
    #[serde(default, skip_serializing_if = "Vec::is_empty", with = "exact::mat")]
    kept_q: Vec<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Vec::is_empty", with = "exact::vec")]
    kept_v: Vec<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    kept_rounds: Vec<usize>,
}

/// What the robot earned while following one policy in greedy episodes: the policy's reward
/// per step in the real (non-Markov) world rather than in the learned model. An episode ends at
/// its first doubling pair, which comes soonest where the policy loops, so the measure leaves
/// out some of what makes a policy poor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Measured {
    policy: Vec<usize>,
    steps: u64,
    #[serde(with = "exact::one")]
    reward_sum: f64,
}

impl Measured {
    fn mean(&self) -> f64 {
        self.reward_sum / self.steps.max(1) as f64
    }
}

impl ModelState {
    fn zeros(n_states: usize, n_actions: usize) -> Self {
        Self {
            reward_sum: vec![vec![0.0; n_actions]; n_states],
            optimistic: vec![vec![0.0; n_actions]; n_states],
            optimistic_v: vec![0.0; n_states],
            reward_top: 0.0,
            episode: Vec::new(),
            acting: Vec::new(),
            episodes: 0,
            history: History::default(),
            measured: Vec::new(),
            measuring: false,
            selected: Vec::new(),
            kept_q: Vec::new(),
            kept_v: Vec::new(),
            kept_rounds: Vec::new(),
        }
    }

    /// Forget the kept policy's own solve (its key was set to 0).
    fn clear_kept(&mut self) {
        self.kept_q = Vec::new();
        self.kept_v = Vec::new();
        self.kept_rounds = Vec::new();
    }

    fn fits(&self, n_states: usize, n_actions: usize) -> bool {
        dims_ok(&self.reward_sum, n_states, n_actions)
            && dims_ok(&self.optimistic, n_states, n_actions)
            && self.optimistic_v.len() == n_states
            && (self.episode.is_empty() || dims_ok(&self.episode, n_states, n_actions))
            && (self.acting.is_empty()
                || (self.acting.len() == n_states && self.acting.iter().all(|a| *a < n_actions)))
            && self.history.fits(n_states, n_actions)
            && self
                .measured
                .iter()
                .all(|m| policy_fits(&m.policy, n_states, n_actions))
            && (self.selected.is_empty() || policy_fits(&self.selected, n_states, n_actions))
            && (self.kept_q.is_empty() || dims_ok(&self.kept_q, n_states, n_actions))
            && (self.kept_v.is_empty() || self.kept_v.len() == n_states)
            && (self.kept_rounds.is_empty() || policy_fits(&self.kept_rounds, n_states, n_actions))
    }

    fn first_non_finite(&self) -> Option<f64> {
        self.reward_sum
            .iter()
            .chain(&self.optimistic)
            .flatten()
            .chain(&self.optimistic_v)
            .chain(self.kept_q.iter().flatten())
            .chain(&self.kept_v)
            .chain(std::iter::once(&self.reward_top))
            .chain(self.measured.iter().map(|m| &m.reward_sum))
            .copied()
            .find(|x| !x.is_finite())
            .or_else(|| self.history.first_non_finite())
    }
}

/// A frequentist model for Dyna-Q: per (s, a, s′) how often it was seen and the sum of its
/// rewards, flattened `[(s * actions + a) * states + s′]`. Its counts are not the agent's
/// `transitions`: those include the steps before a live edit switched planning on, whose
/// rewards the model never saw.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct Model {
    seen: Vec<u64>,
    #[serde(with = "exact::vec")]
    reward: Vec<f64>,
}

impl Model {
    fn is_empty(&self) -> bool {
        self.seen.is_empty()
    }

    fn fits(&self, cells: usize) -> bool {
        self.is_empty() || (self.seen.len() == cells && self.reward.len() == cells)
    }
}

agent_fields! {
    /// A tabular Q-learning (or SARSA) agent. Clone it to branch, serialise it to checkpoint;
    /// deserialising checks that every table fits the sizes (see [`AgentStateError`]).
    ///
    /// Calling order in a loop: `a = select_action(s)`, act, observe `s′` and `r`,
    /// `learn(s, a, r, s′)`, `s = s′`. With [`UpdateRule::Sarsa`] the update of `learn` is
    /// deferred until the next `select_action(s′)` supplies a′ (or until [`Agent::flush`], or
    /// the next `learn`, which complete it with the greedy a′), so the same loop works for both.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(try_from = "Unchecked")]
    pub struct Agent
}

agent_fields! {
    #[derive(Deserialize)]
    struct Unchecked
}

/// A deserialised agent whose parts do not fit together (a damaged or hand-edited checkpoint).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("inconsistent agent state: {0}; the checkpoint is damaged, start a new run")]
pub struct AgentStateError(pub String);

impl TryFrom<Unchecked> for Agent {
    type Error = AgentStateError;

    fn try_from(u: Unchecked) -> Result<Self, Self::Error> {
        let (ns, na) = (u.n_states, u.n_actions);
        let bad = |what: String| Err(AgentStateError(what));
        if ns == 0 || na == 0 {
            return bad(format!("{ns} states x {na} actions"));
        }
        let table_ok = match &u.table {
            Table::F64 { q, v } => dims_ok(q, ns, na) && v.len() == ns,
            Table::Fixed { fp, q, v } => *fp > 0 && dims_ok(q, ns, na) && v.len() == ns,
        };
        if !table_ok {
            return bad(format!("Q or V is not {ns} x {na}"));
        }
        let arithmetic_ok = match (&u.table, u.params.arithmetic) {
            (Table::F64 { .. }, Arithmetic::F64) => true,
            (Table::Fixed { fp, .. }, Arithmetic::Fixed { fp: p }) => *fp == p,
            _ => false,
        };
        if !arithmetic_ok {
            return bad(format!(
                "the table is not in {} arithmetic",
                u.params.arithmetic
            ));
        }
        if let Err((field, msg)) = u.params.validate() {
            return bad(format!("{field} {msg}"));
        }
        if u.policy.len() != ns || u.policy.iter().any(|a| *a >= na) {
            return bad(format!("policy must be {ns} actions below {na}"));
        }
        if !dims_ok(&u.visits, ns, na) {
            return bad(format!("visits is not {ns} x {na}"));
        }
        let tr_ok = u.transitions.len() == ns
            && u.transitions
                .iter()
                .all(|r| r.len() == na && r.iter().all(|c| c.len() == ns));
        if !tr_ok {
            return bad(format!("transitions is not {ns} x {na} x {ns}"));
        }
        if let Some(p) = &u.pending {
            if p.s >= ns || p.a >= na || p.s_next >= ns || p.step == 0 {
                return bad("the pending SARSA update is out of range".into());
            }
        }
        if !u.model.fits(ns * na * ns) {
            return bad(format!("the planning model is not {ns} x {na} x {ns}"));
        }
        match (&u.mb, u.params.agent) {
            (Some(m), AgentKind::ModelBased) if !m.fits(ns, na) => {
                return bad(format!(
                    "the model-based agent's tables are not {ns} x {na}"
                ));
            }
            (Some(m), AgentKind::ModelBased) if m.first_non_finite().is_some() => {
                return bad("a model-based agent's value is not a finite number".into());
            }
            (Some(_), AgentKind::ModelBased) | (None, AgentKind::Thesis) => {}
            (None, AgentKind::ModelBased) => {
                return bad("a model-based agent without its reward sums".into());
            }
            (Some(_), AgentKind::Thesis) => {
                return bad("reward sums of a model-based agent in a thesis agent".into());
            }
        }
        if let Some(what) = non_finite(&u) {
            return bad(what);
        }
        if let Some(o) = &u.optimal {
            if o.n_states() != ns || o.allowed().iter().flatten().any(|a| *a >= na) {
                return bad(format!("the optimal set does not fit {ns} x {na}"));
            }
        }
        Ok(Agent {
            n_states: ns,
            n_actions: na,
            params: u.params,
            table: u.table,
            policy: u.policy,
            visits: u.visits,
            transitions: u.transitions,
            rng: u.rng,
            step: u.step,
            overflows: u.overflows,
            pending: u.pending,
            tracker: u.tracker,
            optimal: u.optimal,
            model: u.model,
            mb: u.mb,
        })
    }
}

/// The first number of a deserialised agent that is not finite ("Q[2][1] is NaN"): the
/// exact format reads `"NaN"` and `"inf"` as numbers, and one of them in Q would spread to
/// every state it is learned from.
fn non_finite(u: &Unchecked) -> Option<String> {
    let bad = |what: String, x: f64| Some(format!("{what} is {x}, not a finite number"));
    if let Table::F64 { q, v } = &u.table {
        for (s, row) in q.iter().enumerate() {
            if let Some((a, x)) = row.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                return bad(format!("Q[{s}][{a}]"), *x);
            }
        }
        if let Some((s, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
            return bad(format!("V[{s}]"), *x);
        }
    }
    if let Some(p) = u.pending.as_ref().filter(|p| !p.reward.is_finite()) {
        return bad("the pending SARSA update's reward".into(), p.reward);
    }
    if let Some(x) = u.model.reward.iter().find(|x| !x.is_finite()) {
        return bad("a planning model's reward sum".into(), *x);
    }
    let dq = &u.tracker.recent_abs_dq;
    if let Some(x) = dq.iter().find(|x| !x.is_finite()) {
        return bad("the convergence tracker's recent |ΔQ|".into(), *x);
    }
    None
}

impl Agent {
    /// A fresh agent: Q = V = 0, policy = action 0 everywhere, counts 0, RNG from `seed`.
    /// Sizes of 0 are bumped to 1 so indexing stays total; tasks always have both.
    pub fn new(n_states: usize, n_actions: usize, params: &LearningParams, seed: u64) -> Self {
        let n_states = n_states.max(1);
        let n_actions = n_actions.max(1);
        Self {
            n_states,
            n_actions,
            params: params.clone(),
            table: Table::zeros(n_states, n_actions, params.arithmetic),
            policy: vec![0; n_states],
            visits: vec![vec![0; n_actions]; n_states],
            transitions: vec![vec![vec![0; n_states]; n_actions]; n_states],
            rng: ChaCha8Rng::seed_from_u64(seed),
            step: 0,
            overflows: 0,
            pending: None,
            tracker: Tracker {
                last_policy_change: 0,
                recent_abs_dq: VecDeque::new(),
                step_learned: None,
            },
            optimal: None,
            model: Model::default(),
            mb: (params.agent == AgentKind::ModelBased)
                .then(|| ModelState::zeros(n_states, n_actions)),
        }
    }

    /// Track "step learned" against this optimal set (from [`crate::task::Task::optimal`]).
    pub fn set_optimal(&mut self, optimal: Option<OptimalSet>) {
        self.optimal = optimal;
        self.tracker.step_learned = match &self.optimal {
            Some(set) if set.contains(self.policy()) => Some(self.step),
            _ => None,
        };
    }

    /// Number of states.
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// Number of actions.
    pub fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// The parameters in force.
    pub fn params(&self) -> &LearningParams {
        &self.params
    }

    /// Pick the action to take in `state`, exploring per the parameters. Out-of-range states
    /// are clamped (the task never produces them). With SARSA this completes a pending update.
    pub fn select_action(&mut self, state: usize) -> usize {
        let s = state.min(self.n_states - 1);
        let a = self.explore(s);
        if let Some(p) = self.pending.take() {
            let a_next = if p.s_next == s {
                a
            } else {
                self.policy[p.s_next]
            };
            self.apply(p, Some(a_next));
        }
        a
    }

    fn explore(&mut self, s: usize) -> usize {
        if let Some(mb) = &self.mb {
            if self.params.replan == Replan::Doubling && !mb.acting.is_empty() {
                return mb.acting[s];
            }
            return optimistic_action(mb, &self.visits[s], u64::from(self.params.known), s);
        }
        let n = self.n_actions;
        match self.params.exploration {
            Exploration::Greedy => self.policy[s],
            Exploration::EpsilonGreedy { epsilon } => {
                if self.rng.gen::<f64>() < epsilon.at(self.step) {
                    self.rng.gen_range(0..n)
                } else {
                    self.policy[s]
                }
            }
            Exploration::LeastExplored { epsilon, least } => {
                if self.rng.gen::<f64>() >= epsilon.at(self.step) {
                    self.policy[s]
                } else if self.rng.gen::<f64>() < least {
                    least_visited(&self.visits[s])
                } else {
                    self.rng.gen_range(0..n)
                }
            }
            Exploration::Softmax { temperature } => {
                let t = temperature.at(self.step).max(1e-9);
                let q = self.table.q_row_f64(s);
                let top = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                let w: Vec<f64> = q.iter().map(|x| crate::fmath::exp((x - top) / t)).collect();
                let total: f64 = w.iter().sum();
                let mut u = self.rng.gen::<f64>() * total;
                for (i, wi) in w.iter().enumerate() {
                    if u < *wi {
                        return i;
                    }
                    u -= wi;
                }
                n - 1
            }
        }
    }

    /// The kept policy's action for `state` ([`Agent::policy`]; no exploration, no RNG use).
    pub fn greedy_action(&self, state: usize) -> usize {
        self.policy()[state.min(self.n_states - 1)]
    }

    /// Record the transition (s, a) → s′ with `reward` and update Q (Q-learning at once;
    /// SARSA when the next action is known, see the type's doc). Out-of-range indices are
    /// clamped.
    pub fn learn(&mut self, s: usize, a: usize, reward: f64, s_next: usize) {
        let s = s.min(self.n_states - 1);
        let a = a.min(self.n_actions - 1);
        let s_next = s_next.min(self.n_states - 1);
        if let Some(p) = self.pending.take() {
            let greedy = self.policy[p.s_next];
            self.apply(p, Some(greedy));
        }
        self.step += 1;
        self.visits[s][a] += 1;
        self.transitions[s][a][s_next] += 1;
        if let Some(mb) = &mut self.mb {
            mb.reward_sum[s][a] += reward;
            mb.reward_top = mb.reward_top.max(reward);
            if let Some(row) = mb.episode.get_mut(s) {
                row[a] += 1;
            }
            if mb.measuring {
                let acting = &mb.acting;
                if let Some(m) = mb.measured.iter_mut().find(|m| m.policy == *acting) {
                    m.steps += 1;
                    m.reward_sum += reward;
                }
            }
            if self.params.history > 0 {
                let (ns, na) = (self.n_states, self.n_actions);
                mb.history.record((s, a, reward, s_next), ns, na);
            }
            self.solve_model(s, a);
            return;
        }
        let p = Pending {
            s,
            a,
            reward,
            s_next,
            step: self.step,
        };
        match self.params.rule {
            UpdateRule::QLearning if self.params.planning > 0 => {
                self.remember(&p);
                self.apply(p, None);
                self.plan();
            }
            UpdateRule::QLearning => self.apply(p, None),
            UpdateRule::Sarsa => self.pending = Some(p),
        }
    }

    /// The model-based agent's update: the learned and the optimistic values solved again on
    /// the counts, every state's greedy action from the learned ones.
    fn solve_model(&mut self, s_done: usize, a_done: usize) {
        let Some(mb) = self.mb.as_mut() else { return };
        let Table::F64 { q, v } = &mut self.table else {
            return;
        };
        let before: Vec<f64> = q.iter().flatten().copied().collect();
        let gamma = self.params.gamma;
        let counts = Counts::new(&self.visits, &self.transitions, &mb.reward_sum, gamma);
        let history = (self.params.history > 0).then_some(&mb.history);
        let mut policy = self.policy.clone();
        let penalty = self.params.pessimism;
        // With `history = 1`, the policy to report when the rounds do not settle.
        let most_valued_instead = settle(q, v, &counts, history, penalty, &mut policy);
        let kept = (self.params.report_pessimism > 0.0).then(|| {
            let (ns, na) = (self.n_states, self.n_actions);
            if mb.kept_q.is_empty() {
                mb.kept_q = vec![vec![0.0; na]; ns];
                mb.kept_v = vec![0.0; ns];
                mb.kept_rounds = policy.clone();
            }
            let (q, v) = (&mut mb.kept_q, &mut mb.kept_v);
            let kappa = self.params.report_pessimism;
            let instead = settle(q, v, &counts, history, kappa, &mut mb.kept_rounds);
            instead.unwrap_or_else(|| mb.kept_rounds.clone())
        });
        let optimism = Values::Optimistic {
            bonus: self.params.bonus,
            known: u64::from(self.params.known),
            top: optimism_top(mb, &self.params),
        };
        let doubling = self.params.replan == Replan::Doubling;
        // An episode ends when the pair just taken has been tried in it as often as before it.
        let episode_over = mb.episode.is_empty() || {
            let in_episode = mb.episode[s_done][a_done];
            in_episode >= (self.visits[s_done][a_done] - in_episode).max(1)
        };
        if (!doubling || episode_over) && self.params.explore == Explore::Posterior {
            let drawn = Sampled::draw(&counts, &mut self.rng);
            let (known, top) = (u64::from(self.params.known), optimism_top(mb, &self.params));
            let (q, v) = (&mut mb.optimistic, &mut mb.optimistic_v);
            model_based::solve_sampled(q, v, &drawn, &self.visits, known, top, gamma);
        } else if !doubling || episode_over {
            model_based::solve(&mut mb.optimistic, &mut mb.optimistic_v, &counts, optimism);
        }
        if doubling && episode_over {
            let known = u64::from(self.params.known);
            let every = u64::from(self.params.greedy_every);
            let greedy_turn = every > 0 && {
                mb.episodes += 1;
                mb.episodes % every == 0
            };
            mb.measuring = greedy_turn && self.params.select_min_steps > 0;
            if mb.measuring && !mb.measured.iter().any(|m| m.policy == policy) {
                mb.measured.push(Measured {
                    policy: policy.clone(),
                    steps: 0,
                    reward_sum: 0.0,
                });
            }
            mb.acting = if greedy_turn {
                policy.clone()
            } else {
                (0..self.n_states)
                    .map(|s| optimistic_action(mb, &self.visits[s], known, s))
                    .collect()
            };
            mb.episode = vec![vec![0; self.n_actions]; self.n_states];
        } else if !doubling {
            mb.episode = Vec::new();
            mb.acting = Vec::new();
        }
        let dq = q
            .iter()
            .flatten()
            .zip(&before)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        let reported = if mb.selected.is_empty() {
            self.policy.clone()
        } else {
            mb.selected.clone()
        };
        if self.params.select_min_steps > 0 {
            let min_steps = u64::from(self.params.select_min_steps);
            mb.selected = selected(&mb.measured, &policy, min_steps)
                .map(<[usize]>::to_vec)
                .unwrap_or_default();
        } else if let Some(kept) = kept {
            mb.selected = if kept == policy { Vec::new() } else { kept };
        } else if self.params.history > 0 {
            mb.selected = most_valued_instead.unwrap_or_default();
        }
        self.policy = policy;
        if self.policy() != reported {
            self.tracker.last_policy_change = self.step;
        }
        self.track_optimal(self.step);
        self.record_dq(dq);
    }

    fn cell(&self, s: usize, a: usize, s_next: usize) -> usize {
        (s * self.n_actions + a) * self.n_states + s_next
    }

    /// Add a learned step to the planning model.
    fn remember(&mut self, p: &Pending) {
        let cells = self.n_states * self.n_actions * self.n_states;
        if !self.model.fits(cells) || self.model.is_empty() {
            self.model = Model {
                seen: vec![0; cells],
                reward: vec![0.0; cells],
            };
        }
        let i = self.cell(p.s, p.a, p.s_next);
        self.model.seen[i] += 1;
        self.model.reward[i] += p.reward;
    }

    /// Dyna-Q's planning (Sutton & Barto, 1998, §9.2, with a stochastic model): each update
    /// draws a pair (s, a) seen so far uniformly, s′ in proportion to how often it followed,
    /// and that transition's mean reward, then applies the same update as a real step. The
    /// draws come from the agent's RNG, so a checkpoint, replay or relearn repeats them. Only
    /// real steps enter the convergence window.
    fn plan(&mut self) {
        let (ns, na) = (self.n_states, self.n_actions);
        if self.model.is_empty() || !self.model.fits(ns * na * ns) {
            return;
        }
        let seen_pair =
            |m: &Model, pair: usize| m.seen[pair * ns..(pair + 1) * ns].iter().any(|n| *n > 0);
        let pairs: Vec<usize> = (0..ns * na)
            .filter(|p| seen_pair(&self.model, *p))
            .collect();
        if pairs.is_empty() {
            return;
        }
        for _ in 0..self.params.planning {
            let pair = pairs[self.rng.gen_range(0..pairs.len())];
            let row = &self.model.seen[pair * ns..(pair + 1) * ns];
            let mut u = self.rng.gen_range(0..row.iter().sum::<u64>());
            let s_next = row.iter().position(|n| {
                let hit = u < *n;
                u = u.saturating_sub(*n);
                hit
            });
            let Some(s_next) = s_next else { continue };
            let i = pair * ns + s_next;
            let p = Pending {
                s: pair / na,
                a: pair % na,
                reward: self.model.reward[i] / self.model.seen[i] as f64,
                s_next,
                step: self.step,
            };
            self.update(p, None);
        }
    }

    /// Complete a deferred SARSA update with the greedy next action (call at the end of a run).
    pub fn flush(&mut self) {
        if let Some(p) = self.pending.take() {
            let greedy = self.policy[p.s_next];
            self.apply(p, Some(greedy));
        }
    }

    /// Apply one update of a learned step and record its |ΔQ| in the convergence window.
    fn apply(&mut self, p: Pending, a_next: Option<usize>) {
        let dq = self.update(p, a_next);
        self.record_dq(dq);
    }

    /// One update: `a_next` is SARSA's a′, `None` for Q-learning's V(s′). Refreshes V(s) and
    /// Policy(s) and returns |ΔQ|.
    fn update(&mut self, p: Pending, a_next: Option<usize>) -> f64 {
        let alpha = self.params.alpha.at(p.step - 1);
        let gamma = self.params.gamma;
        let (s, a) = (p.s, p.a);
        let dq = match &mut self.table {
            Table::F64 { q, v } => {
                let target = match a_next {
                    Some(an) => q[p.s_next][an],
                    None => v[p.s_next],
                };
                let old = q[s][a];
                q[s][a] = (1.0 - alpha) * q[s][a] + alpha * (p.reward + gamma * target);
                (q[s][a] - old).abs()
            }
            Table::Fixed { fp, q, v } => {
                let fp = *fp;
                let target = match a_next {
                    Some(an) => q[p.s_next][an],
                    None => v[p.s_next],
                };
                let old = q[s][a];
                q[s][a] = fixed::update(
                    old,
                    fixed::to_fixed(alpha, fp),
                    fixed::to_fixed(gamma, fp),
                    fixed::to_fixed(p.reward, fp),
                    target,
                    fp,
                    &mut self.overflows,
                );
                (fixed::from_fixed(q[s][a], fp) - fixed::from_fixed(old, fp)).abs()
            }
        };
        let before = self.policy[s];
        self.policy[s] = self.refresh_state(s);
        if self.policy[s] != before {
            self.tracker.last_policy_change = p.step;
        }
        self.track_optimal(p.step);
        dq
    }

    /// V(s) and Policy(s) from Q(s,·), thesis Fig 3.8: strict `>` so the lowest index wins ties.
    fn refresh_state(&mut self, s: usize) -> usize {
        match &mut self.table {
            Table::F64 { q, v } => {
                let (best, value) = argmax_first(&q[s]);
                v[s] = value;
                best
            }
            Table::Fixed { q, v, .. } => {
                let (best, value) = argmax_first(&q[s]);
                v[s] = value;
                best
            }
        }
    }

    fn record_dq(&mut self, dq: f64) {
        let window = self.params.convergence_window.max(1) as usize;
        let recent = &mut self.tracker.recent_abs_dq;
        recent.push_back(dq);
        while recent.len() > window {
            recent.pop_front();
        }
    }

    /// Whether the policy is in the optimal set now, and since which step.
    fn track_optimal(&mut self, step: u64) {
        if let Some(set) = &self.optimal {
            if set.contains(self.policy()) {
                if self.tracker.step_learned.is_none() {
                    self.tracker.step_learned = Some(step);
                }
            } else {
                self.tracker.step_learned = None;
            }
        }
    }

    /// Change the parameters mid-run (live tuning). Q, counts, RNG and step are kept; a change
    /// of arithmetic re-expresses the table in the new representation.
    pub fn set_params(&mut self, params: &LearningParams) {
        if params.arithmetic != self.params.arithmetic {
            self.table = self.table.converted(params.arithmetic);
        }
        if params.planning == 0 {
            self.model = Model::default();
        }
        match params.agent {
            AgentKind::ModelBased if self.mb.is_none() => {
                self.mb = Some(ModelState::zeros(self.n_states, self.n_actions));
            }
            AgentKind::Thesis => self.mb = None,
            AgentKind::ModelBased => {}
        }
        if let Some(mb) = &mut self.mb {
            if params.history == 0 {
                mb.history = History::default();
            }
            if params.greedy_every == 0 {
                mb.episodes = 0;
            }
            if params.select_min_steps == 0 {
                mb.measured = Vec::new();
                mb.measuring = false;
            }
            if params.report_pessimism == 0.0 {
                mb.clear_kept();
            }
            if params.select_min_steps == 0 && params.history == 0 && params.report_pessimism == 0.0
            {
                mb.selected = Vec::new();
            }
        }
        self.params = params.clone();
    }

    /// The learner this agent is.
    pub fn kind(&self) -> AgentKind {
        self.params.agent
    }

    /// The model-based agent's optimistic values, which choose its actions (`None` for the
    /// thesis agent).
    pub fn optimistic(&self) -> Option<&[Vec<f64>]> {
        self.mb.as_ref().map(|m| m.optimistic.as_slice())
    }

    /// The model-based agent's exploration bonus per (s, a): β/√n, or `None` for a pair tried
    /// fewer than `known` times (valued at the top). `None` for the thesis agent.
    pub fn bonus(&self) -> Option<Vec<Vec<Option<f64>>>> {
        self.mb.as_ref()?;
        let (beta, known) = (self.params.bonus, u64::from(self.params.known));
        Some(
            self.visits
                .iter()
                .map(|row| {
                    row.iter()
                        .map(|n| (*n >= known).then(|| beta / (*n as f64).sqrt()))
                        .collect()
                })
                .collect(),
        )
    }

    /// Q as real numbers, `[state][action]`.
    pub fn q(&self) -> Vec<Vec<f64>> {
        self.table.q_f64()
    }

    /// V(s) = max_a Q(s, a) for every state, as last computed on a visit.
    pub fn v(&self) -> Vec<f64> {
        self.table.v_f64()
    }

    /// The raw fixed-point table, when the arithmetic is fixed point (values scaled by FP).
    pub fn q_fixed(&self) -> Option<&[Vec<i32>]> {
        match &self.table {
            Table::Fixed { q, .. } => Some(q),
            Table::F64 { .. } => None,
        }
    }

    /// The policy the agent keeps, one action per state: the greedy one of what it learned,
    /// or with `select_min_steps` the one its greedy episodes measured best when that beats
    /// it, or with `history = 1` the one its model values most when the rounds of solving
    /// did not settle, or with `report_pessimism` the greedy one of values that count each
    /// pair's reward less κ/√n (see [`Agent::learned_policy`]). It is what `q.json`,
    /// `policy.csv` and exploit-only follow.
    pub fn policy(&self) -> &[usize] {
        match &self.mb {
            Some(mb) if !mb.selected.is_empty() => &mb.selected,
            _ => &self.policy,
        }
    }

    /// The greedy action per state of the learned values (the model-based agent's greedy
    /// episodes follow it); [`Agent::policy`] unless another policy was selected (a measured
    /// one, or the most valued when the `history = 1` rounds did not settle).
    pub fn learned_policy(&self) -> &[usize] {
        &self.policy
    }

    /// Model-based agent with `select_min_steps`: each policy its greedy episodes followed,
    /// with the steps it was followed and the mean reward per step it earned, in the order
    /// first followed. Empty otherwise.
    pub fn measured(&self) -> Vec<(Vec<usize>, u64, f64)> {
        self.mb.as_ref().map_or_else(Vec::new, |mb| {
            mb.measured
                .iter()
                .map(|m| (m.policy.clone(), m.steps, m.mean()))
                .collect()
        })
    }

    /// Exploration matrix: how often each (s, a) was taken.
    pub fn visits(&self) -> &[Vec<u64>] {
        &self.visits
    }

    /// How often (s, a) led to s′, `[s][a][s′]`.
    pub fn transitions(&self) -> &[Vec<Vec<u64>>] {
        &self.transitions
    }

    /// Transitions recorded so far (= `learn` calls).
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// The convergence signal.
    pub fn convergence(&self) -> Convergence {
        let applied = if self.pending.is_some() {
            self.step.saturating_sub(1)
        } else {
            self.step
        };
        Convergence {
            steps: applied,
            steps_since_policy_change: applied.saturating_sub(self.tracker.last_policy_change),
            max_abs_delta_q: self
                .tracker
                .recent_abs_dq
                .iter()
                .copied()
                .fold(0.0, f64::max),
            window: self.params.convergence_window,
            step_learned: self.tracker.step_learned,
        }
    }

    /// 32-bit overflows met by the fixed-point arithmetic (0 with f64).
    pub fn overflows(&self) -> u64 {
        self.overflows
    }
}

/// What a pair tried fewer than `known` times is worth when choosing: the most any pair can be.
fn optimism_top(mb: &ModelState, p: &LearningParams) -> f64 {
    (mb.reward_top.max(0.0) + p.bonus) / (1.0 - p.gamma)
}

/// Rounds of solving and taking the greedy policy with `history = 1`, at most.
const HISTORY_ROUNDS: usize = 4;

/// Solve the learned values with `penalty` (warm-started from `q` and `v`) and set `policy` to
/// their greedy one. With `history`, what follows s′ depends on the policy's action there,
/// and the policy on the values: solve under the policy, take the greedy one, and again until
/// it holds. Each round's greedy policy may be another: the rounds may end on one that its own
/// follow-ups value far lower than the others (a loop at a wall that the history shows). Then
/// `policy` is still the last, which the run goes on learning with, and the return is the one
/// the model values most when followed, if that is another.
fn settle(
    q: &mut [Vec<f64>],
    v: &mut [f64],
    counts: &Counts<'_>,
    history: Option<&History>,
    penalty: f64,
    policy: &mut Vec<usize>,
) -> Option<Vec<usize>> {
    let values = Values::Learned { penalty };
    let Some(history) = history else {
        model_based::solve(q, v, counts, values);
        greedy_policy(q, counts.visits, policy);
        return None;
    };
    let (ns, na) = (v.len(), counts.visits.first().map_or(0, Vec::len));
    let mut solved_under = Vec::new();
    for _ in 0..HISTORY_ROUNDS {
        let follow = history.under(policy, ns, na);
        let c = Counts {
            follow: Some(&follow),
            ..*counts
        };
        model_based::solve(q, v, &c, values);
        solved_under.push(policy.clone());
        if !greedy_policy(q, counts.visits, policy) {
            return None;
        }
    }
    let kept = most_valued(history, counts, v, policy, &solved_under, penalty);
    Some(kept).filter(|k| k != policy)
}

/// Of `last` (the greedy policy the rounds ended on) and the policies they solved under, the
/// one whose own learned values, followed with its own follow-ups, are highest over the
/// states weighted by how often the robot was in them; the first on ties, `last` first.
fn most_valued(
    history: &History,
    counts: &Counts<'_>,
    v: &[f64],
    last: &[usize],
    solved_under: &[Vec<usize>],
    penalty: f64,
) -> Vec<usize> {
    let (ns, na) = (v.len(), counts.visits.first().map_or(0, Vec::len));
    let weights: Vec<f64> = counts
        .visits
        .iter()
        .map(|row| row.iter().sum::<u64>() as f64)
        .collect();
    let score = |policy: &[usize]| {
        let follow = history.under(policy, ns, na);
        let c = Counts {
            follow: Some(&follow),
            ..*counts
        };
        let mut values = v.to_vec();
        model_based::evaluate(&mut values, &c, policy, penalty);
        values.iter().zip(&weights).map(|(x, w)| x * w).sum::<f64>()
    };
    let mut best = (last.to_vec(), score(last));
    for p in solved_under {
        let s = score(p);
        if s > best.1 {
            best = (p.clone(), s);
        }
    }
    best.0
}

/// Set `policy` to the learned values' greedy actions; true when one changed.
fn greedy_policy(q: &[Vec<f64>], visits: &[Vec<u64>], policy: &mut [usize]) -> bool {
    let mut changed = false;
    for (s, row) in q.iter().enumerate() {
        let best = model_based::greedy(row, &visits[s], true);
        changed |= policy[s] != best;
        policy[s] = best;
    }
    changed
}

/// The model-based agent's choice in `s` on its optimistic values: a pair not yet known first
/// (it is worth the top, which a tried pair can equal), else the highest optimistic value.
fn optimistic_action(mb: &ModelState, visits: &[u64], known: u64, s: usize) -> usize {
    match visits.iter().position(|n| *n < known) {
        Some(a) => a,
        None => model_based::greedy(&mb.optimistic[s], visits, false),
    }
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// True when `policy` is one action below `n_actions` for each of `n_states` states.
fn policy_fits(policy: &[usize], n_states: usize, n_actions: usize) -> bool {
    policy.len() == n_states && policy.iter().all(|a| *a < n_actions)
}

/// The measured policy to keep instead of the `learned` one, if any. Each policy followed
/// for at least `min_steps` steps is scored by a lower confidence bound on its reward per
/// step, mean − 1/√n after n steps (Hoeffding's bound for rewards of range about 1, as
/// MBIE-EB's β/√n; Strehl & Littman 2008), and the highest score is kept, the learned policy
/// winning ties. A greedy episode's mean is measured in the real world, where the learned
/// model of an aggregated, delayed world can overrate a policy, so a learned policy that no
/// greedy episode followed long enough does not compete: it is kept only while no policy
/// was measured long enough.
fn selected<'a>(
    measured: &'a [Measured],
    learned: &[usize],
    min_steps: u64,
) -> Option<&'a [usize]> {
    let score = |m: &Measured| m.mean() - 1.0 / (m.steps as f64).sqrt();
    let long = measured.iter().filter(|m| m.steps >= min_steps.max(1));
    // Later policies win ties among themselves (the fold keeps the last of equal scores).
    let best = long.fold(None::<&Measured>, |best, m| match best {
        Some(b) if score(b) > score(m) => Some(b),
        _ => Some(m),
    })?;
    let learned_score = measured
        .iter()
        .find(|m| m.policy == learned && m.steps >= min_steps.max(1))
        .map(score);
    match learned_score {
        Some(own) if own >= score(best) => None,
        _ if best.policy == learned => None,
        _ => Some(&best.policy),
    }
}

/// True when `m` has `rows` rows of `cols` entries.
fn dims_ok<T>(m: &[Vec<T>], rows: usize, cols: usize) -> bool {
    m.len() == rows && m.iter().all(|r| r.len() == cols)
}

/// Index and value of the first maximum (strictly greater replaces).
fn argmax_first<T: PartialOrd + Copy>(row: &[T]) -> (usize, T) {
    let mut best = 0;
    let mut value = row[0];
    for (i, x) in row.iter().enumerate().skip(1) {
        if *x > value {
            value = *x;
            best = i;
        }
    }
    (best, value)
}

/// The least visited action, lowest index on ties (thesis Fig 5.8's strict `<`).
fn least_visited(visits: &[u64]) -> usize {
    let mut best = 0;
    for (i, v) in visits.iter().enumerate().skip(1) {
        if *v < visits[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::params::{Schedule, MAX_PLANNING};

    fn params() -> LearningParams {
        LearningParams::thesis()
    }

    /// One state, two actions that both stay. By the one-step counts a0 (mean 1) beats a1
    /// (0.8), but what followed a0 when a0 was taken again paid −1, and a1 again paid 0.8:
    /// followed, a0 is worth 1 + γ(−1 + γV) = 2/3 at γ = 0.5, a1 0.8 / (1 − γ) = 1.6.
    #[test]
    fn most_valued_keeps_the_policy_its_own_follow_ups_value_most() {
        let mut history = History::default();
        for step in [
            (0, 0, 1.0, 0),
            (0, 0, -1.0, 0),
            (0, 1, 0.8, 0),
            (0, 1, 0.8, 0),
        ] {
            history.record(step, 1, 2);
        }
        let (visits, transitions) = (vec![vec![2, 2]], vec![vec![vec![2], vec![2]]]);
        let reward_sum = vec![vec![2.0, 1.6]];
        let counts = Counts::new(&visits, &transitions, &reward_sum, 0.5);
        let pick = |last: &[usize], others: &[Vec<usize>]| {
            most_valued(&history, &counts, &[0.0], last, others, 0.0)
        };
        assert_eq!(
            pick(&[0], &[vec![1]]),
            [1],
            "the loop's own follow-up ranks it last"
        );
        assert_eq!(pick(&[1], &[vec![0]]), [1]);
        assert_eq!(pick(&[0], &[]), [0], "nothing else to keep");
    }

    #[test]
    fn update_follows_the_thesis_formula() {
        let mut a = Agent::new(2, 2, &params(), 1);
        a.learn(0, 1, 1.0, 1);
        assert_eq!(a.q()[0][1], 0.02);
        assert_eq!(a.policy(), &[1, 0]);
        a.learn(1, 0, 1.0, 0);
        // (1-0.02)*0 + 0.02*(1 + 0.9*0.02)
        assert_eq!(a.q()[1][0], 0.02 * (1.0 + 0.9 * 0.02));
        assert_eq!(a.v()[1], a.q()[1][0]);
        assert_eq!(a.visits()[0][1], 1);
        assert_eq!(a.transitions()[0][1][1], 1);
        assert_eq!(a.steps(), 2);
    }

    fn planning(k: u32) -> LearningParams {
        LearningParams {
            planning: k,
            ..params()
        }
    }

    /// A seeded loop over 3 states and 3 actions: steps `from..to` from state `s`; returns the
    /// state it ends in.
    fn wander(agent: &mut Agent, mut s: usize, from: usize, to: usize) -> usize {
        for i in from..to {
            let act = agent.select_action(s);
            let next = (s + act + i) % 3;
            let reward = [0.0, 0.1, 1.0][act] - 0.2 * f64::from(u8::from(next == 2));
            agent.learn(s, act, reward, next);
            s = next;
        }
        s
    }

    #[test]
    fn planning_replays_what_the_model_has_seen() {
        // s0 --a1, r 0--> s1 --a0, r 1--> s0. One step of Q-learning leaves Q(s0, a1) at 0;
        // planning on the model carries s1's reward back to it.
        let mut one = Agent::new(2, 2, &params(), 1);
        let mut dyna = Agent::new(2, 2, &planning(50), 1);
        for a in [&mut one, &mut dyna] {
            a.learn(0, 1, 0.0, 1);
            a.learn(1, 0, 1.0, 0);
        }
        assert_eq!(one.q()[0][1], 0.0);
        assert!(dyna.q()[0][1] > 0.0, "{:?}", dyna.q());
        assert!(dyna.q()[1][0] > one.q()[1][0], "{:?}", dyna.q());
        assert_eq!(dyna.q()[0][0], 0.0, "a pair never taken is never planned");
        assert_eq!(dyna.q()[1][1], 0.0);
        assert_eq!(
            dyna.visits(),
            one.visits(),
            "planned updates are not visits"
        );
        assert_eq!(dyna.steps(), 2);
    }

    #[test]
    fn planning_zero_is_the_thesis_agent_and_planning_resumes_bit_exactly() {
        let mut thesis = Agent::new(3, 3, &params(), 9);
        wander(&mut thesis, 0, 0, 300);
        let mut zero = Agent::new(3, 3, &planning(0), 9);
        wander(&mut zero, 0, 0, 300);
        assert_eq!(zero, thesis);
        let text = serde_json::to_string(&thesis).unwrap();
        assert!(
            !text.contains("model") && !text.contains("planning"),
            "{text}"
        );

        let fixed = LearningParams {
            arithmetic: Arithmetic::Fixed { fp: 10000 },
            ..planning(10)
        };
        for p in [planning(10), fixed] {
            let mut straight = Agent::new(3, 3, &p, 9);
            wander(&mut straight, 0, 0, 300);
            assert_ne!(straight.q(), thesis.q());
            let mut resumed = Agent::new(3, 3, &p, 9);
            let s = wander(&mut resumed, 0, 0, 150);
            let text = serde_json::to_string(&resumed).unwrap();
            let mut resumed: Agent = serde_json::from_str(&text).unwrap();
            wander(&mut resumed, s, 150, 300);
            assert_eq!(
                resumed, straight,
                "the model and the RNG are in the checkpoint"
            );
        }
    }

    #[test]
    fn planning_is_refused_where_it_has_no_meaning() {
        let mut p = planning(MAX_PLANNING + 1);
        assert_eq!(p.validate().unwrap_err().0, "planning");
        p.planning = 10;
        p.rule = UpdateRule::Sarsa;
        let (field, msg) = p.validate().unwrap_err();
        assert_eq!(field, "planning");
        assert!(msg.contains("q-learning"), "{msg}");
    }

    #[test]
    fn a_live_edit_to_planning_zero_drops_the_model() {
        let mut a = Agent::new(3, 3, &planning(5), 2);
        let s = wander(&mut a, 0, 0, 50);
        assert!(serde_json::to_string(&a).unwrap().contains("\"model\""));
        a.set_params(&params());
        assert!(!serde_json::to_string(&a).unwrap().contains("\"model\""));
        let q = a.q();
        wander(&mut a, s, 50, 51);
        let changed = a
            .q()
            .iter()
            .flatten()
            .zip(q.iter().flatten())
            .filter(|(x, y)| x != y)
            .count();
        assert!(changed <= 1, "one step, one update: {changed} values moved");
    }

    fn model_based(bonus: f64) -> LearningParams {
        LearningParams {
            agent: AgentKind::ModelBased,
            bonus,
            ..params()
        }
    }

    #[test]
    fn the_model_based_agent_tries_everything_once_then_keeps_the_best() {
        // One state, three actions paying 0, 0.5 and 1: optimism tries each, and the learned
        // policy is the best one from then on, without ε.
        let mut a = Agent::new(1, 3, &model_based(0.5), 1);
        let mut tried = Vec::new();
        for _ in 0..30 {
            let act = a.select_action(0);
            tried.push(act);
            a.learn(0, act, [0.0, 0.5, 1.0][act], 0);
        }
        assert_eq!(&tried[..3], &[0, 1, 2], "each untried action first");
        assert_eq!(a.policy(), &[2]);
        assert!(tried[3..].iter().all(|t| *t == 2), "{tried:?}");
        let q = a.q();
        assert!((q[0][2] - 1.0 / (1.0 - 0.9)).abs() < 1e-6, "{q:?}");
        let bonus = a.bonus().unwrap();
        assert!((bonus[0][0].unwrap() - 0.5).abs() < 1e-12);
        assert_eq!(a.kind(), AgentKind::ModelBased);
        assert!(a.optimistic().unwrap()[0][2] > q[0][2]);
    }

    #[test]
    fn the_model_based_agent_carries_reward_back_along_a_chain() {
        // s0 --a1, r 0--> s1 --a0, r 1--> s0; s0 --a0, r 0.2--> s0: the chain pays more.
        let mut a = Agent::new(2, 2, &model_based(0.0), 1);
        for _ in 0..5 {
            a.learn(0, 1, 0.0, 1);
            a.learn(1, 0, 1.0, 0);
            a.learn(0, 0, 0.2, 0);
        }
        assert_eq!(a.policy()[0], 1, "{:?}", a.q());
        assert_eq!(a.policy()[1], 0);
    }

    /// 300 steps of [`wander`] straight, and 150, saved, loaded and 150 more, give the same
    /// agent; returns the resumed one.
    fn resumes_bit_exactly(p: &LearningParams) -> Agent {
        let mut straight = Agent::new(3, 3, p, 9);
        wander(&mut straight, 0, 0, 300);
        let mut resumed = Agent::new(3, 3, p, 9);
        let s = wander(&mut resumed, 0, 0, 150);
        let text = serde_json::to_string(&resumed).unwrap();
        let mut resumed: Agent = serde_json::from_str(&text).unwrap();
        wander(&mut resumed, s, 150, 300);
        assert_eq!(resumed, straight);
        resumed
    }

    #[test]
    fn a_model_based_checkpoint_resumes_bit_exactly_and_damage_is_refused() {
        let p = model_based(1.0);
        // Equal to the agent that ran straight through.
        let resumed = resumes_bit_exactly(&p);
        let pessimist = resumes_bit_exactly(&LearningParams {
            pessimism: 0.5,
            ..p.clone()
        });
        assert_eq!(pessimist.params().pessimism, 0.5);
        let keeper = resumes_bit_exactly(&LearningParams {
            report_pessimism: 1.0,
            history: 1,
            ..p.clone()
        });
        let v = serde_json::to_value(&keeper).unwrap();
        assert_eq!(v["mb"]["kept_q"].as_array().map(Vec::len), Some(3));

        let mut v = serde_json::to_value(&resumed).unwrap();
        v.as_object_mut().unwrap().remove("mb");
        let e = serde_json::from_value::<Agent>(v).unwrap_err().to_string();
        assert!(e.contains("without its reward sums"), "{e}");
        let mut v = serde_json::to_value(&resumed).unwrap();
        v["mb"]["optimistic"][1][2] = serde_json::json!("NaN");
        let e = serde_json::from_value::<Agent>(v).unwrap_err().to_string();
        assert!(e.contains("not a finite number"), "{e}");
        let mut v = serde_json::to_value(&resumed).unwrap();
        v["mb"]["reward_sum"] = serde_json::json!([["0"]]);
        let e = serde_json::from_value::<Agent>(v).unwrap_err().to_string();
        assert!(e.contains("tables are not 3 x 3"), "{e}");
    }

    #[test]
    fn report_pessimism_keeps_the_well_tried_action_and_learns_as_before() {
        // Action 0 pays 0.5 on each of 20 tries, action 1 paid 1.0 on its one: the learned
        // policy takes the lucky one, the kept policy the one its visits carry.
        let keeping = |kappa| LearningParams {
            report_pessimism: kappa,
            ..model_based(0.0)
        };
        let run = |p: &LearningParams| {
            let mut a = Agent::new(1, 2, p, 1);
            for _ in 0..20 {
                a.learn(0, 0, 0.5, 0);
            }
            a.learn(0, 1, 1.0, 0);
            a
        };
        let plain = run(&keeping(0.0));
        let mut kept = run(&keeping(1.0));
        assert_eq!(plain.policy(), &[1]);
        assert_eq!(kept.learned_policy(), &[1], "what it learns is unchanged");
        assert_eq!(kept.q(), plain.q());
        assert_eq!(kept.policy(), &[0]);
        // Set back to 0 live: the learned policy is kept again, and the solve forgotten.
        kept.set_params(&keeping(0.0));
        assert_eq!(kept.policy(), &[1]);
        let v = serde_json::to_value(&kept).unwrap();
        assert!(v["mb"].get("kept_q").is_none(), "{v}");
    }

    /// State 0 is open space, where action 0 (forward) pays; state 1 is a contact, left by
    /// action 0 (back) or 1 (turn), both paying 0 and both leading to state 0. After backing,
    /// forward hits the wall again; after turning, it is free: the one-step model cannot tell
    /// the two ways out apart.
    fn hidden_wall(agent: &mut Agent, rounds: usize) {
        for _ in 0..rounds {
            for _ in 0..3 {
                agent.learn(0, 0, 1.0, 0);
            }
            agent.learn(0, 0, -0.2, 1);
            agent.learn(1, 0, 0.0, 0);
            agent.learn(0, 0, -0.2, 1);
            agent.learn(1, 1, 0.0, 0);
            agent.learn(0, 0, 1.0, 0);
        }
    }

    #[test]
    fn one_step_of_history_shows_which_way_out_leads_back_in() {
        let with = |history| LearningParams {
            history,
            ..model_based(1.0)
        };
        let mut plain = Agent::new(2, 2, &with(0), 1);
        hidden_wall(&mut plain, 10);
        assert_eq!(plain.policy(), &[0, 0], "a tie: the lowest index, back");
        let mut history = Agent::new(2, 2, &with(1), 1);
        hidden_wall(&mut history, 10);
        assert_eq!(history.policy(), &[0, 1], "turn: forward after it is free");
        assert_eq!(history.visits(), plain.visits());

        // A checkpoint holds what followed; a resumed run is the uninterrupted one.
        let mut straight = Agent::new(2, 2, &with(1), 1);
        hidden_wall(&mut straight, 20);
        let text = serde_json::to_string(&history).unwrap();
        assert!(text.contains("\"followed\""), "{text}");
        let mut resumed: Agent = serde_json::from_str(&text).unwrap();
        hidden_wall(&mut resumed, 10);
        assert_eq!(resumed, straight);

        let mut v = serde_json::to_value(&straight).unwrap();
        v["mb"]["history"]["followed"][0]["next"] = serde_json::json!([1]);
        let e = serde_json::from_value::<Agent>(v).unwrap_err().to_string();
        assert!(e.contains("tables are not 2 x 2"), "{e}");
        let mut v = serde_json::to_value(&straight).unwrap();
        v["mb"]["history"]["followed"][0]["reward_sum"] = serde_json::json!("inf");
        let e = serde_json::from_value::<Agent>(v).unwrap_err().to_string();
        assert!(e.contains("not a finite number"), "{e}");

        // Switched off live, the history is dropped and the one-step values come back.
        history.set_params(&with(0));
        hidden_wall(&mut history, 1);
        assert_eq!(history.policy(), &[0, 0]);
        assert!(!serde_json::to_string(&history)
            .unwrap()
            .contains("followed"));
    }

    #[test]
    fn doubling_episodes_keep_a_policy_until_a_pair_doubles_and_resume_exactly() {
        let p = model_based(1.0);
        // One state, two actions: after both are tried, the better one is kept for as many
        // steps as it had been taken before its episode began.
        let mut a = Agent::new(1, 2, &p, 1);
        let mut tried = Vec::new();
        for _ in 0..12 {
            let act = a.select_action(0);
            tried.push(act);
            a.learn(0, act, [0.2, 1.0][act], 0);
        }
        assert_eq!(&tried[..2], &[0, 1]);
        assert!(tried[2..].iter().all(|t| *t == 1), "{tried:?}");

        let mut straight = Agent::new(3, 3, &p, 9);
        wander(&mut straight, 0, 0, 300);
        let mut resumed = Agent::new(3, 3, &p, 9);
        let s = wander(&mut resumed, 0, 0, 150);
        let text = serde_json::to_string(&resumed).unwrap();
        assert!(text.contains("\"acting\""), "{text}");
        let mut resumed: Agent = serde_json::from_str(&text).unwrap();
        wander(&mut resumed, s, 150, 300);
        assert_eq!(resumed, straight);
        let step = LearningParams {
            replan: Replan::Step,
            ..model_based(1.0)
        };
        let mut every_step = Agent::new(3, 3, &step, 9);
        wander(&mut every_step, 0, 0, 300);
        assert_ne!(
            every_step.visits(),
            straight.visits(),
            "the two replan rules act apart"
        );
    }

    #[test]
    fn every_kth_episode_follows_the_learned_policy_and_resumes_exactly() {
        // One state, three actions. A large bonus keeps optimism trying the weaker actions;
        // every second episode follows the learned policy (action 1) instead.
        let p = LearningParams {
            greedy_every: 2,
            ..model_based(10.0)
        };
        let run = |p: &LearningParams| {
            let mut a = Agent::new(1, 3, p, 1);
            let (mut greedy, mut optimistic, mut seen) = (0, 0, 0);
            for _ in 0..300 {
                let act = a.select_action(0);
                a.learn(0, act, [0.2, 1.0, 0.5][act], 0);
                let mb = a.mb.as_ref().unwrap();
                if mb.episodes != seen {
                    seen = mb.episodes;
                    if seen % 2 == 0 {
                        assert_eq!(mb.acting, a.policy(), "episode {seen}");
                        greedy += 1;
                    } else if mb.acting != a.policy() {
                        optimistic += 1;
                    }
                }
            }
            (a, greedy, optimistic)
        };
        let (turns, greedy, optimistic) = run(&p);
        assert!(greedy >= 2 && optimistic >= 2, "{greedy} {optimistic}");
        let (plain, _, _) = run(&model_based(10.0));
        assert_eq!(plain.mb.as_ref().unwrap().episodes, 0, "0 counts nothing");
        assert!(
            turns.visits()[0][1] > plain.visits()[0][1],
            "{:?} {:?}",
            turns.visits(),
            plain.visits()
        );
        let text = serde_json::to_string(&plain).unwrap();
        assert!(!text.contains("\"episodes\""), "{text}");
        let resumed = resumes_bit_exactly(&LearningParams {
            greedy_every: 3,
            ..model_based(1.0)
        });
        assert!(resumed.mb.as_ref().unwrap().episodes > 0);
    }

    fn measured(policy: &[usize], steps: u64, mean: f64) -> Measured {
        Measured {
            policy: policy.to_vec(),
            steps,
            reward_sum: mean * steps as f64,
        }
    }

    #[test]
    fn the_kept_policy_is_the_best_measured_by_its_lower_bound() {
        let learned = [0, 0];
        // Too short to count: nothing replaces the learned policy.
        let short = [measured(&[1, 1], 9, 1.0)];
        assert_eq!(selected(&short, &learned, 10), None);
        // The lower bound, mean − 1/√n, prefers 0.80 over 400 steps (0.75) to 0.90 over 16
        // (0.65); an unmeasured learned policy does not compete.
        let two = [measured(&[1, 1], 16, 0.9), measured(&[2, 2], 400, 0.8)];
        assert_eq!(selected(&two, &learned, 10), Some(&[2, 2][..]));
        // Measured long enough itself, the learned policy stays unless beaten.
        let own = [measured(&[0, 0], 400, 0.8), measured(&[2, 2], 400, 0.8)];
        assert_eq!(selected(&own, &learned, 10), None);
        let beaten = [measured(&[0, 0], 400, 0.7), measured(&[2, 2], 400, 0.8)];
        assert_eq!(selected(&beaten, &learned, 10), Some(&[2, 2][..]));
        // Measured too briefly, its own measure does not count.
        let brief = [measured(&[0, 0], 4, 0.99), measured(&[2, 2], 400, 0.8)];
        assert_eq!(selected(&brief, &learned, 10), Some(&[2, 2][..]));
        assert_eq!(selected(&[measured(&[0, 0], 400, 0.1)], &learned, 10), None);
    }

    #[test]
    fn greedy_episodes_measure_their_policy_and_the_best_measured_is_kept() {
        let p = LearningParams {
            greedy_every: 2,
            select_min_steps: 5,
            ..model_based(1.0)
        };
        let mut a = Agent::new(3, 3, &p, 9);
        let mut s = wander(&mut a, 0, 0, 300);
        let mb = a.mb.as_ref().unwrap();
        let steps: u64 = mb.measured.iter().map(|m| m.steps).sum();
        assert!(steps > 0 && mb.measured.len() > 1, "{:?}", mb.measured);
        let kept = a.policy().to_vec();
        let candidates: Vec<&[usize]> = mb.measured.iter().map(|m| &m.policy[..]).collect();
        assert!(
            kept == a.learned_policy() || candidates.contains(&&kept[..]),
            "{kept:?} is the learned or a measured policy"
        );
        // A policy measured better than any other, and not the learned one, is what the agent
        // reports and what exploit-only follows; its greedy episodes still follow the learned.
        let other: Vec<usize> = a.learned_policy().iter().map(|x| (x + 1) % 3).collect();
        a.mb.as_mut()
            .unwrap()
            .measured
            .push(measured(&other, 10_000, 5.0));
        s = wander(&mut a, s, 300, 301);
        assert_eq!(a.policy(), other);
        assert_ne!(a.learned_policy(), other);
        assert_eq!(a.greedy_action(s), other[s]);
        // A live edit to 0 reports the learned policy again and forgets the measures.
        a.set_params(&LearningParams {
            select_min_steps: 0,
            ..p.clone()
        });
        wander(&mut a, s, 301, 302);
        assert_eq!(a.policy(), a.learned_policy());
        let text = serde_json::to_string(&a).unwrap();
        assert!(!text.contains("\"measured\""), "{text}");
        // Selecting changes what is reported, never what is learned or tried.
        let mut on = Agent::new(3, 3, &p, 9);
        let mut plain = Agent::new(
            3,
            3,
            &LearningParams {
                select_min_steps: 0,
                ..p.clone()
            },
            9,
        );
        wander(&mut on, 0, 0, 300);
        wander(&mut plain, 0, 0, 300);
        assert_eq!(
            (on.visits(), on.transitions(), on.q(), on.learned_policy()),
            (
                plain.visits(),
                plain.transitions(),
                plain.q(),
                plain.learned_policy()
            )
        );
        assert!(plain.mb.as_ref().unwrap().measured.is_empty());
        // A checkpoint holds the measures; a resumed run is the uninterrupted one, and a
        // damaged measure is refused.
        let resumed = resumes_bit_exactly(&p);
        assert!(!resumed.measured().is_empty());
        let mut v = serde_json::to_value(&resumed).unwrap();
        v["mb"]["measured"][0]["policy"] = serde_json::json!([0, 7, 0]);
        let e = serde_json::from_value::<Agent>(v).unwrap_err().to_string();
        assert!(e.contains("tables are not 3 x 3"), "{e}");
        let mut v = serde_json::to_value(&resumed).unwrap();
        v["mb"]["measured"][0]["reward_sum"] = serde_json::json!("NaN");
        let e = serde_json::from_value::<Agent>(v).unwrap_err().to_string();
        assert!(e.contains("not a finite number"), "{e}");
    }

    #[test]
    fn posterior_sampling_draws_on_the_seed_and_resumes_exactly() {
        let p = LearningParams {
            explore: Explore::Posterior,
            ..model_based(1.0)
        };
        // One state, two actions paying 0.2 and 1.0: a drawn model sometimes favours the worse
        // one early, but the learned policy is the better one.
        let mut a = Agent::new(1, 2, &p, 1);
        for _ in 0..200 {
            let act = a.select_action(0);
            a.learn(0, act, [0.2, 1.0][act], 0);
        }
        assert_eq!(a.policy(), &[1]);
        assert!(a.visits()[0][1] > a.visits()[0][0], "{:?}", a.visits());

        let resumed = resumes_bit_exactly(&p);
        assert_eq!(resumed.params().explore, Explore::Posterior);
        let mut optimism = Agent::new(3, 3, &model_based(1.0), 9);
        wander(&mut optimism, 0, 0, 300);
        assert_ne!(optimism.visits(), resumed.visits(), "the draws steer it");
    }

    #[test]
    fn the_thesis_agent_writes_nothing_of_the_model_based_one() {
        let mut a = Agent::new(3, 3, &params(), 9);
        wander(&mut a, 0, 0, 50);
        let text = serde_json::to_string(&a).unwrap();
        assert!(
            !text.contains("\"mb\"") && !text.contains("bonus"),
            "{text}"
        );
        assert!(a.bonus().is_none() && a.optimistic().is_none());
    }

    #[test]
    fn the_model_based_agent_refuses_what_it_cannot_do() {
        let mut p = model_based(1.0);
        assert!(p.validate().is_ok());
        p.rule = UpdateRule::Sarsa;
        assert_eq!(p.validate().unwrap_err().0, "agent");
        p.rule = UpdateRule::QLearning;
        p.arithmetic = Arithmetic::Fixed { fp: 10000 };
        assert_eq!(p.validate().unwrap_err().0, "agent");
        p.arithmetic = Arithmetic::F64;
        p.planning = 10;
        assert_eq!(p.validate().unwrap_err().0, "agent");
        p.planning = 0;
        p.bonus = -1.0;
        assert_eq!(p.validate().unwrap_err().0, "bonus");
        p.bonus = f64::NAN;
        assert_eq!(p.validate().unwrap_err().0, "bonus");
        p.bonus = 1.0;
        p.known = 0;
        assert_eq!(p.validate().unwrap_err().0, "known");
    }

    #[test]
    fn a_live_bonus_edit_changes_what_is_tried_next() {
        // Replanning every step, so the edit shows at once (in doubling episodes it shows at
        // the next episode).
        let step = |bonus| LearningParams {
            replan: Replan::Step,
            ..model_based(bonus)
        };
        let mut a = Agent::new(1, 2, &step(0.0), 1);
        for act in [0, 1, 1, 1, 1, 1, 1, 1, 1] {
            a.learn(0, act, [0.5, 0.6][act], 0);
        }
        assert_eq!(a.select_action(0), 1, "no bonus: the better mean");
        a.set_params(&step(5.0));
        a.learn(0, 1, 0.6, 0);
        assert_eq!(a.select_action(0), 0, "a large bonus: the less tried one");
    }

    #[test]
    fn lowest_index_wins_ties_and_negative_values_keep_stop() {
        let mut a = Agent::new(1, 3, &params(), 1);
        a.learn(0, 2, -0.2, 0);
        assert_eq!(a.policy(), &[0]);
        a.learn(0, 1, 0.5, 0);
        a.learn(0, 2, 0.0, 0);
        assert_eq!(a.policy(), &[1]);
    }

    #[test]
    fn same_seed_same_run_and_checkpoint_resumes_bit_exactly() {
        let p = params();
        let run = |agent: &mut Agent, mut s: usize, from: usize, to: usize| -> usize {
            for i in from..to {
                let a = agent.select_action(s);
                let sp = (s + a + i) % 4;
                agent.learn(s, a, if a == 3 { 1.0 } else { -0.2 }, sp);
                s = sp;
            }
            s
        };
        let mut a = Agent::new(4, 4, &p, 42);
        let mut b = Agent::new(4, 4, &p, 42);
        run(&mut a, 0, 0, 500);
        let s = run(&mut b, 0, 0, 250);
        let json = serde_json::to_string(&b).unwrap();
        let mut c: Agent = serde_json::from_str(&json).unwrap();
        assert_eq!(b, c, "a checkpoint restores every field exactly");
        run(&mut c, s, 250, 500);
        assert_eq!(a, c);
        assert_eq!(a.q(), c.q());
    }

    #[test]
    fn every_parameter_kind_survives_a_checkpoint() {
        let p = LearningParams {
            alpha: Schedule::Exponential {
                start: 0.3,
                factor: 0.999,
                min: 0.02,
            },
            exploration: Exploration::Softmax {
                temperature: Schedule::Harmonic {
                    start: 1.0,
                    half_life: 50.0,
                    min: 0.05,
                },
            },
            rule: UpdateRule::Sarsa,
            arithmetic: Arithmetic::Fixed { fp: 10000 },
            ..params()
        };
        let mut a = Agent::new(3, 3, &p, 7);
        for i in 0..50 {
            let act = a.select_action(i % 3);
            a.learn(i % 3, act, 0.1 * i as f64, (i + 1) % 3);
        }
        let back: Agent = serde_json::from_str(&serde_json::to_string(&a).unwrap()).unwrap();
        assert_eq!(a, back);
    }

    #[test]
    fn damaged_checkpoints_are_refused() {
        let a = Agent::new(2, 3, &params(), 1);
        let mut v = serde_json::to_value(&a).unwrap();
        v["policy"] = serde_json::json!([0, 7]);
        let e = serde_json::from_value::<Agent>(v).unwrap_err().to_string();
        assert!(e.contains("policy must be 2 actions below 3"), "{e}");
        let mut v = serde_json::to_value(&a).unwrap();
        v["table"]["F64"]["q"] = serde_json::json!([["0", "0", "0"]]);
        assert!(serde_json::from_value::<Agent>(v).is_err());
        let mut v = serde_json::to_value(&a).unwrap();
        v["visits"] = serde_json::json!([[1, 2, 3]]);
        assert!(serde_json::from_value::<Agent>(v).is_err());
        for (bad, what) in [("NaN", "Q[1][2] is NaN"), ("inf", "Q[1][2] is inf")] {
            let mut v = serde_json::to_value(&a).unwrap();
            v["table"]["F64"]["q"][1][2] = serde_json::json!(bad);
            let e = serde_json::from_value::<Agent>(v).unwrap_err().to_string();
            assert!(e.contains(what), "{e}");
        }
        let mut v = serde_json::to_value(&a).unwrap();
        v["model"] = serde_json::json!({"seen": [1, 2], "reward": ["0", "0"]});
        let e = serde_json::from_value::<Agent>(v).unwrap_err().to_string();
        assert!(e.contains("the planning model is not 2 x 3 x 2"), "{e}");
        let mut v = serde_json::to_value(&a).unwrap();
        let mut reward = vec!["0"; 12];
        reward[11] = "NaN";
        v["model"] = serde_json::json!({"seen": vec![0; 12], "reward": reward});
        let e = serde_json::from_value::<Agent>(v).unwrap_err().to_string();
        assert!(e.contains("a planning model's reward sum is NaN"), "{e}");
        let mut v = serde_json::to_value(&a).unwrap();
        v["table"]["F64"]["v"][0] = serde_json::json!("-inf");
        let e = serde_json::from_value::<Agent>(v).unwrap_err().to_string();
        assert!(e.contains("V[0] is -inf"), "{e}");
    }

    #[test]
    fn least_explored_picks_the_rarest_action() {
        let p = LearningParams {
            exploration: Exploration::LeastExplored {
                epsilon: Schedule::Constant(1.0),
                least: 1.0,
            },
            ..params()
        };
        let mut a = Agent::new(1, 3, &p, 3);
        a.learn(0, 0, 0.0, 0);
        a.learn(0, 2, 0.0, 0);
        assert_eq!(a.select_action(0), 1);
        a.learn(0, 1, 0.0, 0);
        assert_eq!(a.select_action(0), 0);
    }

    #[test]
    fn sarsa_defers_until_the_next_action_is_known() {
        let p = LearningParams {
            rule: UpdateRule::Sarsa,
            exploration: Exploration::Greedy,
            ..params()
        };
        let mut a = Agent::new(2, 2, &p, 3);
        a.learn(0, 1, 1.0, 1);
        assert_eq!(a.q()[0][1], 0.0, "deferred");
        assert_eq!(a.select_action(1), 0);
        assert_eq!(a.q()[0][1], 0.02);
        a.learn(1, 0, 1.0, 0);
        a.flush();
        // target Q(0, policy(0) = 1) = 0.02
        assert_eq!(a.q()[1][0], 0.02 * (1.0 + 0.9 * 0.02));
    }

    #[test]
    fn softmax_prefers_high_values_at_low_temperature() {
        let p = LearningParams {
            exploration: Exploration::Softmax {
                temperature: Schedule::Constant(0.002),
            },
            ..params()
        };
        let mut a = Agent::new(1, 3, &p, 9);
        a.learn(0, 2, 1.0, 0);
        let picks = (0..200).filter(|_| a.select_action(0) == 2).count();
        assert!(picks > 190, "{picks}");
    }

    #[test]
    fn convergence_and_step_learned_track_the_policy() {
        let mut a = Agent::new(1, 2, &params(), 1);
        a.set_optimal(Some(OptimalSet::new(vec![vec![1]])));
        a.learn(0, 0, 0.0, 0);
        assert_eq!(a.convergence().step_learned, None);
        a.learn(0, 1, 1.0, 0);
        assert_eq!(a.convergence().step_learned, Some(2));
        a.learn(0, 1, 1.0, 0);
        let c = a.convergence();
        assert_eq!(c.step_learned, Some(2));
        assert_eq!(c.steps_since_policy_change, 1);
        assert!(c.max_abs_delta_q > 0.0);
    }

    #[test]
    fn fixed_point_agent_tracks_f64_closely() {
        let mut f = Agent::new(2, 2, &params(), 1);
        let fixed = LearningParams {
            arithmetic: Arithmetic::Fixed { fp: 10000 },
            ..params()
        };
        let mut x = Agent::new(2, 2, &fixed, 1);
        for i in 0..300 {
            let (s, a, sp) = (i % 2, (i / 2) % 2, (i + 1) % 2);
            f.learn(s, a, 1.0, sp);
            x.learn(s, a, 1.0, sp);
        }
        let (qf, qx) = (f.q(), x.q());
        for s in 0..2 {
            for a in 0..2 {
                assert!((qf[s][a] - qx[s][a]).abs() < 0.01);
            }
        }
        assert_eq!(x.overflows(), 0);
    }
}
