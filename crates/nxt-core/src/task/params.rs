//! Learning parameters as a task config states them: learning rate and discount, exploration
//! strategy, update rule and arithmetic. Plain data with parsing and validation; the agent in
//! [`crate::learn`] interprets them. They live here (and are re-exported by `learn`) because a
//! task file carries them and a lower layer never reaches up into the agent.
//!
//! Key type: [`LearningParams`].

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// A value that may change with the step number: α, ε or a softmax temperature.
///
/// Written as a number (`alpha = 0.02`) or a table: `{ start, factor, min }` (exponential) or
/// `{ start, half_life, min }` (harmonic); any other key is an error that lists these forms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Schedule {
    /// The same value at every step (the thesis uses constant α and ε).
    Constant(f64),
    /// `max(min, start · factor^step)`.
    Exponential {
        /// Value at step 0.
        start: f64,
        /// Multiplier per step, in (0, 1].
        factor: f64,
        /// Floor.
        min: f64,
    },
    /// `max(min, start / (1 + step / half_life))`: the 1/k profile of thesis §3.4.3, softened.
    Harmonic {
        /// Value at step 0.
        start: f64,
        /// Steps until the value has halved.
        half_life: f64,
        /// Floor.
        min: f64,
    },
}

impl Schedule {
    /// The value at `step` (0-based count of updates done so far).
    pub fn at(&self, step: u64) -> f64 {
        match *self {
            Schedule::Constant(v) => v,
            Schedule::Exponential { start, factor, min } => {
                (start * crate::fmath::powf(factor, step as f64)).max(min)
            }
            Schedule::Harmonic {
                start,
                half_life,
                min,
            } => (start / (1.0 + step as f64 / half_life.max(f64::MIN_POSITIVE))).max(min),
        }
    }

    /// The largest and smallest values the schedule can take, for validation.
    pub fn bounds(&self) -> (f64, f64) {
        match *self {
            Schedule::Constant(v) => (v, v),
            Schedule::Exponential { start, min, .. } | Schedule::Harmonic { start, min, .. } => {
                (start.min(min), start.max(min))
            }
        }
    }

    /// Check that every value lies in `[lo, hi]` and the decay parameters make sense.
    pub fn check(&self, lo: f64, hi: f64) -> Result<(), String> {
        let (a, b) = self.bounds();
        if !(a.is_finite() && b.is_finite()) || a < lo || b > hi {
            return Err(format!("must stay within [{lo}, {hi}], got {self}"));
        }
        match *self {
            Schedule::Exponential { factor, .. }
                if factor.is_nan() || factor <= 0.0 || factor > 1.0 =>
            {
                Err(format!("decay factor must be in (0, 1], got {factor}"))
            }
            Schedule::Harmonic { half_life, .. } if half_life.is_nan() || half_life <= 0.0 => {
                Err(format!("half_life must be positive, got {half_life}"))
            }
            _ => Ok(()),
        }
    }
}

/// The accepted forms, for error messages.
const SCHEDULE_FORMS: &str = "a number (e.g. 0.02), { start, factor, min } (exponential decay) \
     or { start, half_life, min } (harmonic decay)";

impl<'de> Deserialize<'de> for Schedule {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Schedule;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(SCHEDULE_FORMS)
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Schedule, E> {
                Ok(Schedule::Constant(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Schedule, E> {
                Ok(Schedule::Constant(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Schedule, E> {
                Ok(Schedule::Constant(v as f64))
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut m: A,
            ) -> Result<Schedule, A::Error> {
                use serde::de::Error;
                let (mut start, mut factor, mut half_life, mut min) = (None, None, None, None);
                while let Some(key) = m.next_key::<String>()? {
                    let slot = match key.as_str() {
                        "start" => &mut start,
                        "factor" => &mut factor,
                        "half_life" => &mut half_life,
                        "min" => &mut min,
                        other => {
                            return Err(A::Error::custom(format!(
                                "unknown key `{other}` in a schedule: expected {SCHEDULE_FORMS}"
                            )))
                        }
                    };
                    if slot.is_some() {
                        return Err(A::Error::custom(format!("`{key}` given twice")));
                    }
                    *slot = Some(m.next_value::<f64>()?);
                }
                match (start, factor, half_life, min) {
                    (Some(start), Some(factor), None, Some(min)) => {
                        Ok(Schedule::Exponential { start, factor, min })
                    }
                    (Some(start), None, Some(half_life), Some(min)) => Ok(Schedule::Harmonic {
                        start,
                        half_life,
                        min,
                    }),
                    _ => Err(A::Error::custom(format!(
                        "incomplete or mixed schedule table: expected {SCHEDULE_FORMS}"
                    ))),
                }
            }
        }
        d.deserialize_any(V)
    }
}

impl fmt::Display for Schedule {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Schedule::Constant(v) => write!(f, "{v}"),
            Schedule::Exponential { start, factor, min } => {
                write!(f, "exponential(start {start}, factor {factor}, min {min})")
            }
            Schedule::Harmonic {
                start,
                half_life,
                min,
            } => write!(
                f,
                "harmonic(start {start}, half_life {half_life}, min {min})"
            ),
        }
    }
}

/// How the agent picks an action while learning.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "strategy", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Exploration {
    /// Always the current policy (no exploration).
    Greedy,
    /// With probability ε a uniformly random action, else the policy (wander-1/2: ε = 0.3).
    EpsilonGreedy {
        /// Exploration probability.
        epsilon: Schedule,
    },
    /// Thesis Fig 5.8 (wander-3): with probability ε explore; when exploring, with probability
    /// `least` take the least visited action of the state (lowest index on ties), else uniform.
    LeastExplored {
        /// Exploration probability (0.3 in the thesis).
        epsilon: Schedule,
        /// Share of explorations that pick the least visited action (0.6 in the thesis).
        least: f64,
    },
    /// Boltzmann: P(a) ∝ exp(Q(s,a) / T).
    Softmax {
        /// Temperature T (> 0).
        temperature: Schedule,
    },
}

impl fmt::Display for Exploration {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Exploration::Greedy => write!(f, "greedy"),
            Exploration::EpsilonGreedy { epsilon } => write!(f, "epsilon-greedy(ε {epsilon})"),
            Exploration::LeastExplored { epsilon, least } => {
                write!(f, "least-explored(ε {epsilon}, least {least})")
            }
            Exploration::Softmax { temperature } => write!(f, "softmax(T {temperature})"),
        }
    }
}

/// Which update target the agent uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UpdateRule {
    /// Off-policy: target R + γ·V(s′) (thesis eq. 2.19).
    #[default]
    QLearning,
    /// On-policy: target R + γ·Q(s′, a′) with a′ the next selected action.
    Sarsa,
}

impl fmt::Display for UpdateRule {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            UpdateRule::QLearning => "q-learning",
            UpdateRule::Sarsa => "sarsa",
        })
    }
}

/// Number representation of Q and V.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Arithmetic {
    /// 64-bit floating point (the Octave simulations).
    #[default]
    F64,
    /// NXT fixed point: i32 scaled by `fp` (a power of ten in the thesis), 32-bit wrapping.
    Fixed {
        /// The scale factor FP (10000 on the robot).
        fp: i32,
    },
}

/// A bad `--arithmetic` / `arithmetic =` value.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("bad arithmetic {0:?}: expected `f64` or `fixed:FP` with FP a positive integer (e.g. fixed:10000)")]
pub struct ArithmeticParseError(pub String);

impl FromStr for Arithmetic {
    type Err = ArithmeticParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim();
        if t == "f64" {
            return Ok(Arithmetic::F64);
        }
        let fp = t
            .strip_prefix("fixed:")
            .and_then(|n| n.trim().parse::<i32>().ok())
            .filter(|fp| *fp > 0)
            .ok_or_else(|| ArithmeticParseError(s.to_string()))?;
        Ok(Arithmetic::Fixed { fp })
    }
}

impl fmt::Display for Arithmetic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Arithmetic::F64 => f.write_str("f64"),
            Arithmetic::Fixed { fp } => write!(f, "fixed:{fp}"),
        }
    }
}

impl TryFrom<String> for Arithmetic {
    type Error = ArithmeticParseError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<Arithmetic> for String {
    fn from(a: Arithmetic) -> String {
        a.to_string()
    }
}

fn default_window() -> u64 {
    100
}

/// Which learner a task runs: the thesis's Q-learning or the model-based agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AgentKind {
    /// Q-learning (or SARSA) with the task's α and exploration, as the thesis ran it.
    #[default]
    Thesis,
    /// Counts and mean rewards per (s, a), value iteration on them after every step, and
    /// exploration by optimism under uncertainty (MBIE-EB's bonus, Strehl & Littman 2008).
    /// α and the exploration strategy are not used.
    ModelBased,
}

impl fmt::Display for AgentKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            AgentKind::Thesis => "thesis",
            AgentKind::ModelBased => "model-based",
        })
    }
}

impl FromStr for AgentKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "thesis" => Ok(AgentKind::Thesis),
            "model-based" => Ok(AgentKind::ModelBased),
            other => Err(format!(
                "unknown agent {other:?}: expected \"thesis\" or \"model-based\""
            )),
        }
    }
}

fn is_thesis(k: &AgentKind) -> bool {
    *k == AgentKind::Thesis
}

/// When the model-based agent chooses again what to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Replan {
    /// After every step, on the optimistic values of that step.
    Step,
    /// In episodes, as UCRL2 does (Jaksch, Ortner & Auer 2010): the policy chosen at an
    /// episode's start is followed until some pair has been tried in the episode as often as
    /// before it. A policy is then tried long enough to show what it leads to, which matters
    /// where a state hides several situations (the robot's states do). The default.
    #[default]
    Doubling,
}

impl fmt::Display for Replan {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Replan::Step => "step",
            Replan::Doubling => "doubling",
        })
    }
}

/// How the model-based agent values what it has not tried enough, when it chooses what to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Explore {
    /// Optimism under uncertainty (MBIE-EB): the mean reward plus β/√n. The default.
    #[default]
    Optimism,
    /// Posterior sampling (PSRL, Osband, Russo & Van Roy 2013): act greedily on one model
    /// drawn from the posterior of the counts, drawn again whenever the agent replans.
    Posterior,
}

impl fmt::Display for Explore {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Explore::Optimism => "optimism",
            Explore::Posterior => "posterior",
        })
    }
}

fn is_optimism(e: &Explore) -> bool {
    *e == Explore::Optimism
}

fn is_doubling(r: &Replan) -> bool {
    *r == Replan::Doubling
}

/// The model-based agent's default bonus scale β (see [`LearningParams::bonus`]).
pub const DEFAULT_BONUS: f64 = 4.0;

/// The model-based agent's default visits before a pair's estimate is used (MBIE-EB: 1).
pub const DEFAULT_KNOWN: u32 = 1;

fn default_bonus() -> f64 {
    DEFAULT_BONUS
}

fn is_default_bonus(b: &f64) -> bool {
    *b == DEFAULT_BONUS
}

fn default_known() -> u32 {
    DEFAULT_KNOWN
}

fn is_default_known(k: &u32) -> bool {
    *k == DEFAULT_KNOWN
}

/// The model-based agent's default history (see [`LearningParams::history`]).
pub const DEFAULT_HISTORY: u32 = 0;

fn default_history() -> u32 {
    DEFAULT_HISTORY
}

fn is_default_history(h: &u32) -> bool {
    *h == DEFAULT_HISTORY
}

/// Everything the agent needs besides the table sizes and the seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearningParams {
    /// Learning rate α (0.02 in the thesis).
    pub alpha: Schedule,
    /// Discount rate γ in [0, 1) (0.9 in the thesis).
    pub gamma: f64,
    /// Action selection while learning.
    pub exploration: Exploration,
    /// Q-learning or SARSA.
    #[serde(default)]
    pub rule: UpdateRule,
    /// f64 or NXT fixed point.
    #[serde(default)]
    pub arithmetic: Arithmetic,
    /// Steps over which the convergence signal's max |ΔQ| is taken.
    #[serde(default = "default_window")]
    pub convergence_window: u64,
    /// Dyna-Q planning updates per step (Sutton, 1990): after each real update, this many
    /// more from the run's own frequentist model (the counts and mean rewards of the steps
    /// learned so far). 0, the thesis's, is the default and is not written out.
    #[serde(default, skip_serializing_if = "is_zero_u32")]
    pub planning: u32,
    /// The learner. The thesis's is the default and is not written out.
    #[serde(default, skip_serializing_if = "is_thesis")]
    pub agent: AgentKind,
    /// Model-based agent: the exploration bonus β. A pair tried n times is valued as if its
    /// reward were higher by β/√n when choosing what to do (never in the learned policy).
    #[serde(default = "default_bonus", skip_serializing_if = "is_default_bonus")]
    pub bonus: f64,
    /// Model-based agent: the visits after which a pair's own estimate is used. Below it the
    /// pair is valued as the best any pair can be, (highest reward seen + β) / (1 − γ): 1 is
    /// MBIE-EB; a larger value with `bonus = 0` is R-max (Brafman & Tennenholtz 2002).
    #[serde(default = "default_known", skip_serializing_if = "is_default_known")]
    pub known: u32,
    /// Model-based agent: the pessimism κ of the learned policy. A pair tried n times is
    /// valued as if its reward were lower by κ/√n in the learned values (the policy a run
    /// keeps, never in what it tries), so a rarely tried action wins a state only by a
    /// margin its few visits can carry: a lower confidence bound. 0 keeps the mean.
    #[serde(default, skip_serializing_if = "is_zero_f64")]
    pub pessimism: f64,
    /// Model-based agent: the pessimism κ of the policy a run keeps (what `q.json`,
    /// `policy.csv`, `nxt-learn exploit` and the benchmark's greedy evaluation follow), apart
    /// from the learned policy it follows in its greedy episodes. The kept policy is the
    /// greedy one of the learned values solved again with each pair's reward lower by κ/√n,
    /// so an action tried a few times holds a state only by a margin its visits carry. What
    /// the run tries and learns is unchanged. 0, the default, keeps the learned policy and
    /// is not written out.
    #[serde(default, skip_serializing_if = "is_zero_f64")]
    pub report_pessimism: f64,
    /// Model-based agent: when it chooses again what to do (see [`Replan`]).
    #[serde(default, skip_serializing_if = "is_doubling")]
    pub replan: Replan,
    /// Model-based agent: how it explores (see [`Explore`]).
    #[serde(default, skip_serializing_if = "is_optimism")]
    pub explore: Explore,
    /// Model-based agent: the steps of history its learned values read. 0 plans on the
    /// one-step counts alone. 1 also keeps what followed each (s, a, s′) when the policy's
    /// own action was then taken in s′, and values s′ by that where it has seen it: a state
    /// that hides several situations (a wall the sonar misses) then shows which way into it
    /// leads back out.
    #[serde(
        default = "default_history",
        skip_serializing_if = "is_default_history"
    )]
    pub history: u32,
    /// Model-based agent with `replan = "doubling"`: every k-th episode follows the learned
    /// policy instead of the optimistic one, so the policy the run would keep is tried on the
    /// robot while it learns, and what it meets there (a loop at a wall the states hide) is in
    /// the counts that value it. 0, the default, never does and is not written out.
    #[serde(default, skip_serializing_if = "is_zero_u32")]
    pub greedy_every: u32,
    /// Model-based agent with `greedy_every > 0`: choose the policy it reports and exploits
    /// by the return its greedy episodes measured on the robot. Each policy such an episode
    /// followed keeps its steps and reward; one measured over at least this many steps
    /// replaces the learned policy when its lower confidence bound beats what the learned
    /// policy is measured or modelled to earn (see the agent's `selected`). 0, the default,
    /// reports the learned policy and is not written out.
    #[serde(default, skip_serializing_if = "is_zero_u32")]
    pub select_min_steps: u32,
}

fn is_zero_f64(x: &f64) -> bool {
    *x == 0.0
}

fn is_zero_u32(x: &u32) -> bool {
    *x == 0
}

/// The most planning updates a step may ask for: 1000 already cost more than a 250 ms step on
/// wander-3's 144 pairs is worth.
pub const MAX_PLANNING: u32 = 1000;

/// The largest exploration bonus β: rewards are of order 1, so 100 is exploration only.
pub const MAX_BONUS: f64 = 100.0;

/// The most visits a pair may need before it counts as known.
pub const MAX_KNOWN: u32 = 1000;

/// The longest history the model-based agent reads.
pub const MAX_HISTORY: u32 = 1;

/// The largest `greedy_every`: beyond it a greedy episode is too rare to matter.
pub const MAX_GREEDY_EVERY: u32 = 1000;

/// The largest `select_min_steps`: a greedy episode longer than this is rare in a run a
/// person waits for.
pub const MAX_SELECT_MIN_STEPS: u32 = 100_000;

impl LearningParams {
    /// The thesis's wander-1 parameters (Table 3.4): α 0.02, γ 0.9, ε-greedy 30 %, f64.
    pub fn thesis() -> Self {
        Self {
            alpha: Schedule::Constant(0.02),
            gamma: 0.9,
            exploration: Exploration::EpsilonGreedy {
                epsilon: Schedule::Constant(0.3),
            },
            rule: UpdateRule::QLearning,
            arithmetic: Arithmetic::F64,
            convergence_window: default_window(),
            planning: 0,
            agent: AgentKind::Thesis,
            bonus: DEFAULT_BONUS,
            known: DEFAULT_KNOWN,
            pessimism: 0.0,
            report_pessimism: 0.0,
            replan: Replan::Doubling,
            explore: Explore::Optimism,
            history: DEFAULT_HISTORY,
            greedy_every: 0,
            select_min_steps: 0,
        }
    }

    /// These parameters with another learner.
    pub fn with_agent(&self, agent: AgentKind) -> Self {
        Self {
            agent,
            ..self.clone()
        }
    }

    /// Check ranges: α in [0,1], γ in [0,1), ε and `least` in [0,1], T > 0, FP > 0,
    /// planning up to [`MAX_PLANNING`] and with Q-learning only.
    /// The error names the field and the bad value.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        self.alpha.check(0.0, 1.0).map_err(|e| ("alpha", e))?;
        if !(0.0..1.0).contains(&self.gamma) {
            return Err((
                "gamma",
                format!(
                    "must be in [0, 1), got {} (the thesis uses 0.9)",
                    self.gamma
                ),
            ));
        }
        match &self.exploration {
            Exploration::Greedy => {}
            Exploration::EpsilonGreedy { epsilon } => {
                epsilon.check(0.0, 1.0).map_err(|e| ("epsilon", e))?;
            }
            Exploration::LeastExplored { epsilon, least } => {
                epsilon.check(0.0, 1.0).map_err(|e| ("epsilon", e))?;
                if !(0.0..=1.0).contains(least) {
                    return Err(("least", format!("must be in [0, 1], got {least}")));
                }
            }
            Exploration::Softmax { temperature } => {
                temperature
                    .check(f64::MIN_POSITIVE, f64::MAX)
                    .map_err(|e| ("temperature", e))?;
            }
        }
        if let Arithmetic::Fixed { fp } = self.arithmetic {
            if fp <= 0 {
                return Err(("arithmetic", format!("FP must be positive, got {fp}")));
            }
        }
        if self.convergence_window == 0 {
            return Err(("convergence_window", "must be at least 1".to_string()));
        }
        self.check_planning().map_err(|e| ("planning", e))?;
        self.check_model_based()
    }

    /// The model-based agent's own ranges, and what it cannot be combined with: it keeps no
    /// Q-learning table to emulate in fixed point, has no next action for SARSA and already
    /// plans on its whole model every step.
    fn check_model_based(&self) -> Result<(), (&'static str, String)> {
        for (key, x) in [
            ("bonus", self.bonus),
            ("pessimism", self.pessimism),
            ("report_pessimism", self.report_pessimism),
        ] {
            if !(x.is_finite() && (0.0..=MAX_BONUS).contains(&x)) {
                return Err((key, format!("must be in [0, {MAX_BONUS}], got {x}")));
            }
        }
        if !(1..=MAX_KNOWN).contains(&self.known) {
            return Err((
                "known",
                format!("must be in [1, {MAX_KNOWN}], got {}", self.known),
            ));
        }
        if self.history > MAX_HISTORY {
            return Err((
                "history",
                format!("must be in [0, {MAX_HISTORY}], got {}", self.history),
            ));
        }
        if self.greedy_every > MAX_GREEDY_EVERY {
            return Err((
                "greedy_every",
                format!(
                    "must be in [0, {MAX_GREEDY_EVERY}], got {}",
                    self.greedy_every
                ),
            ));
        }
        if self.select_min_steps > MAX_SELECT_MIN_STEPS {
            return Err((
                "select_min_steps",
                format!(
                    "must be in [0, {MAX_SELECT_MIN_STEPS}], got {}",
                    self.select_min_steps
                ),
            ));
        }
        if self.agent != AgentKind::ModelBased {
            return Ok(());
        }
        let needs = |what: String| Err(("agent", format!("\"model-based\" {what}")));
        if self.rule != UpdateRule::QLearning {
            return needs(format!("does not take rule = \"{}\"", self.rule));
        }
        if self.arithmetic != Arithmetic::F64 {
            return needs(format!(
                "computes in f64, not arithmetic = \"{}\"",
                self.arithmetic
            ));
        }
        if self.planning > 0 {
            return needs("plans on its whole model already: remove planning".to_string());
        }
        if self.greedy_every > 0 && self.replan != Replan::Doubling {
            return Err((
                "greedy_every",
                "takes turns by episode: it needs replan = \"doubling\"".to_string(),
            ));
        }
        if self.select_min_steps > 0 && self.greedy_every == 0 {
            return Err((
                "select_min_steps",
                "measures the greedy episodes: it needs greedy_every > 0".to_string(),
            ));
        }
        if self.select_min_steps > 0 && self.report_pessimism > 0.0 {
            return Err((
                "report_pessimism",
                "and select_min_steps both choose the policy a run keeps: set one of them"
                    .to_string(),
            ));
        }
        Ok(())
    }

    /// Planning updates up to [`MAX_PLANNING`], for Q-learning only (SARSA's update waits for
    /// the next real action, which a planned step does not have).
    fn check_planning(&self) -> Result<(), String> {
        let k = self.planning;
        if k > MAX_PLANNING {
            return Err(format!(
                "must be at most {MAX_PLANNING}, got {k} (0 is the thesis's)"
            ));
        }
        if k > 0 && self.rule != UpdateRule::QLearning {
            return Err(format!("{k} needs rule = \"q-learning\" (Dyna-Q)"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arithmetic_parses_and_round_trips() {
        assert_eq!("f64".parse::<Arithmetic>().unwrap(), Arithmetic::F64);
        let a: Arithmetic = "fixed:10000".parse().unwrap();
        assert_eq!(a, Arithmetic::Fixed { fp: 10000 });
        assert_eq!(a.to_string(), "fixed:10000");
        assert!("fixed:0".parse::<Arithmetic>().is_err());
        assert!("fixed:abc".parse::<Arithmetic>().is_err());
        assert!("f32".parse::<Arithmetic>().is_err());
    }

    #[test]
    fn schedules_decay_to_their_floor() {
        let e = Schedule::Exponential {
            start: 0.5,
            factor: 0.5,
            min: 0.1,
        };
        assert_eq!(e.at(0), 0.5);
        assert_eq!(e.at(1), 0.25);
        assert_eq!(e.at(10), 0.1);
        let h = Schedule::Harmonic {
            start: 1.0,
            half_life: 10.0,
            min: 0.0,
        };
        assert_eq!(h.at(10), 0.5);
        assert_eq!(Schedule::Constant(0.3).at(99), 0.3);
    }

    #[test]
    fn validation_names_the_field() {
        let mut p = LearningParams::thesis();
        assert!(p.validate().is_ok());
        p.gamma = 1.0;
        assert_eq!(p.validate().unwrap_err().0, "gamma");
        p.gamma = 0.9;
        p.alpha = Schedule::Constant(1.5);
        assert_eq!(p.validate().unwrap_err().0, "alpha");
    }
}
