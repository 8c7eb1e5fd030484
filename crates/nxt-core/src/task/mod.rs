//! Tasks as data: what a state, an action and a reward are, read from a config file
//! (`configs/wander1.toml`, `wander2`, `wander3`, or any path).
//!
//! A [`Task`] maps the sensors read after a step ([`Sensors`]) to a state index, an action
//! index to a pair of wheel powers, and the step's wheel rotation plus bumpers to a reward
//! (thesis Table 4.3 / Fig 4.3). It also carries the learning parameters, the step time, the
//! default simulated world and, for wander-1/2, the known optimal policies (Tables 3.3, 5.2).
//! It does not talk to the brick (that is nxt-learn's `brick`) and does not learn
//! ([`crate::learn`]). State and action numbers in config files are 1-based as in the thesis;
//! the API is 0-based.
//!
//! Sonar "no echo" (255) is not special-cased, as in the thesis's NXC `observeState()`: 255 is
//! above every threshold, so it lands in the farthest range ("obstacle far" in wander-2,
//! range 3 in wander-3). That matches the sensor's behaviour beyond ~147 cm (thesis §5.1).

mod config;
pub mod params;

use std::fmt;

use serde::{Deserialize, Serialize};

pub use params::LearningParams;

use crate::configs::{self, ConfigKind, ConfigSource, FindError, Located};

/// The range of `step_ms` in a task file: at least 10 ms (a Bluetooth round trip takes 30-60)
/// and at most 10 s (a stop request waits for the step boundary).
pub const STEP_MS: (u64, u64) = (10, 10_000);
/// Most steps a run may plan (`steps` in a task file, `--steps`).
pub const MAX_STEPS: u64 = 100_000_000;
/// Most states a task may have: 4 bumper states × 255 sonar ranges (every state must be
/// reachable from the map).
pub const MAX_STATES: usize = 1020;
/// Most actions a task may have.
pub const MAX_ACTIONS: usize = 64;
/// Most Q-table entries (states × actions); checked before anything is allocated for them.
/// wander-3 has 144.
pub const MAX_CELLS: usize = 4096;

/// What the sensors said after a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Sensors {
    /// Left front bumper pressed.
    pub left_bumper: bool,
    /// Right front bumper pressed.
    pub right_bumper: bool,
    /// Ultrasonic range in cm; 255 = no echo.
    pub sonar_cm: u8,
}

/// The task's learning parameters do not suit the learner `--agent` asks for.
#[derive(Debug, Clone, thiserror::Error)]
#[error("--agent {agent}: learning.{field} {message}")]
pub struct AgentError {
    /// The learner asked for.
    pub agent: params::AgentKind,
    /// The `learning` field that does not suit it.
    pub field: &'static str,
    /// What is wrong with it.
    pub message: String,
}

/// Why a task file could not be used. Displays as `file:line:column: message`.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// No such task name or file.
    #[error(transparent)]
    Find(#[from] FindError),
    /// Not valid TOML, or a missing, unknown or mistyped key.
    #[error(transparent)]
    Syntax(Located),
    /// Well-formed but out of range or inconsistent.
    #[error(transparent)]
    Invalid(Located),
}

/// The set of optimal policies: for each state, the actions that are optimal there.
///
/// For a task whose state includes the previous action (`[states] previous_action = true`)
/// the table is the thesis's, per sensor state, and a policy counts as optimal when it
/// behaves like the table in closed loop: started from rest, and then after every action it
/// itself takes, each sensor state gets one of its optimal actions. States reachable only
/// through an action the policy never takes (say "obstacle near, after stop" once stop is
/// never chosen) do not count: the robot following the policy never is in them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct OptimalSet {
    allowed: Vec<Vec<usize>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    after_previous: Option<AfterPrevious>,
}

/// How the rows of a task with the previous action in its state are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct AfterPrevious {
    /// Actions of the task: row `sensor_state · actions + previous`.
    pub actions: usize,
    /// The action in effect before the first step (motors off).
    pub rest: usize,
}

impl OptimalSet {
    /// From per-state lists of optimal (0-based) actions.
    pub fn new(allowed: Vec<Vec<usize>>) -> Self {
        Self {
            allowed,
            after_previous: None,
        }
    }

    /// The same table for a task whose rows also carry the previous action.
    pub fn after_previous(self, layout: AfterPrevious) -> Self {
        Self {
            after_previous: Some(layout),
            ..self
        }
    }

    /// Rows of the Q-table this set judges.
    pub fn n_states(&self) -> usize {
        self.allowed.len() * self.after_previous.map_or(1, |l| l.actions)
    }

    /// True when `policy` is optimal (see the type's description).
    pub fn contains(&self, policy: &[usize]) -> bool {
        if policy.len() != self.n_states() {
            return false;
        }
        let Some(l) = self.after_previous else {
            return policy
                .iter()
                .zip(&self.allowed)
                .all(|(a, ok)| ok.contains(a));
        };
        // The previous actions the policy can be in: rest, then whatever it chooses.
        let mut reached = vec![false; l.actions];
        let mut todo = vec![l.rest.min(l.actions.saturating_sub(1))];
        while let Some(prev) = todo.pop() {
            if std::mem::replace(&mut reached[prev], true) {
                continue;
            }
            for (sensor_state, ok) in self.allowed.iter().enumerate() {
                let a = policy[sensor_state * l.actions + prev];
                if !ok.contains(&a) {
                    return false;
                }
                if a < l.actions && !reached[a] {
                    todo.push(a);
                }
            }
        }
        true
    }

    /// The optimal actions per sensor state.
    pub fn allowed(&self) -> &[Vec<usize>] {
        &self.allowed
    }
}

/// How sensor readings become a state.
#[derive(Debug, Clone, PartialEq, Eq)]
struct StateSpec {
    /// Inclusive upper bounds of the sonar ranges (NXC `<=`); empty = no sonar.
    sonar_cm: Vec<u8>,
    /// `map[range][bumpers]` → sensor state (0-based); bumpers = left + 2·right.
    map: Vec<[usize; 4]>,
    /// The Q-table's row names: the sensor states', or with `previous_action` each sensor
    /// state once per action ("no contact, after forward").
    names: Vec<String>,
    /// The state also holds the action of the step before (`[states] previous_action`): a
    /// host-side loop acts some 60 ms after it senses, so for that long the previous
    /// action still drives the robot, and a state without it is not Markov any more.
    previous_action: bool,
}

/// One action: a name and the two wheel powers.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Action {
    name: String,
    left: i8,
    right: i8,
}

/// The robot's reward (thesis Table 4.3).
#[derive(Debug, Clone, Copy, PartialEq)]
struct RewardSpec {
    threshold_deg: i32,
    forward: f64,
    turn: f64,
    still: f64,
    one_bumper: f64,
    both_bumpers: f64,
}

/// A loaded, validated task.
#[derive(Debug, Clone)]
pub struct Task {
    source: ConfigSource,
    name: String,
    description: String,
    step_ms: u64,
    steps: u64,
    world: String,
    states: StateSpec,
    actions: Vec<Action>,
    reward: RewardSpec,
    learning: LearningParams,
    optimal: Option<OptimalSet>,
    reference: Option<Vec<usize>>,
}

/// One difference between two versions of a task, e.g. `reward.forward 1 → 1.5`.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigChange {
    /// Dotted key.
    pub key: String,
    /// Value before.
    pub old: String,
    /// Value after.
    pub new: String,
}

impl fmt::Display for ConfigChange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} {} → {}", self.key, self.old, self.new)
    }
}

/// A live edit changed what the Q-table's rows or columns mean; restart to use it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "the task's {what} changed ({detail}); the Q-table no longer fits: restart the run to use the new file"
)]
pub struct LayoutChanged {
    /// Which part changed (`states`, `actions`).
    pub what: String,
    /// How, in words ([`Task::layout_difference`]).
    pub detail: String,
}

/// Keys a run fixes when it starts: its name and world are what its Q-table was learned for,
/// and its total is `--steps` (on `--resume`). A live edit that changes one is refused.
pub const FIXED_PER_RUN: [&str; 3] = ["name", "steps", "world"];

/// The `changes` that touch a key in [`FIXED_PER_RUN`], each as it is shown
/// (`steps 100 → 200`): what a live edit and an edit made while stopped are refused for.
pub fn fixed_per_run(changes: &[ConfigChange]) -> Vec<String> {
    changes
        .iter()
        .filter(|c| FIXED_PER_RUN.contains(&c.key.as_str()))
        .map(|c| c.to_string())
        .collect()
}

impl Task {
    /// Load a task by name (`wander1`) or path, via [`configs::find`].
    pub fn load(name_or_path: &str) -> Result<Task, ConfigError> {
        let src = configs::find(ConfigKind::Top, name_or_path)?;
        Self::from_source(&src)
    }

    /// Parse and validate a task from text.
    pub fn from_source(src: &ConfigSource) -> Result<Task, ConfigError> {
        let p = config::parse(src)?;
        Ok(Task {
            source: src.clone(),
            name: p.name,
            description: p.description,
            step_ms: p.step_ms,
            steps: p.steps,
            world: p.world,
            states: p.states,
            actions: p.actions,
            reward: p.reward,
            learning: p.learning,
            optimal: p.optimal,
            reference: p.reference,
        })
    }

    /// This task run by another learner (`--agent`), or unchanged for `None`. The learner's
    /// own checks apply: the model-based agent computes in f64 with the Q-learning rule.
    pub fn with_agent(mut self, agent: Option<params::AgentKind>) -> Result<Task, AgentError> {
        if let Some(kind) = agent {
            let learning = self.learning.with_agent(kind);
            learning.validate().map_err(|(field, message)| AgentError {
                agent: kind,
                field,
                message,
            })?;
            self.learning = learning;
        }
        Ok(self)
    }

    /// The task's name (`wander1`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// One-line description.
    pub fn description(&self) -> &str {
        &self.description
    }

    /// The file text as read (copied into run directories as `config.toml`).
    pub fn source_text(&self) -> &str {
        &self.source.text
    }

    /// Where the task came from.
    pub fn source(&self) -> &ConfigSource {
        &self.source
    }

    /// Number of states.
    pub fn n_states(&self) -> usize {
        self.states.names.len()
    }

    /// Number of actions.
    pub fn n_actions(&self) -> usize {
        self.actions.len()
    }

    /// Every state's name, in index order (the rows of a Q-table or counts file).
    pub fn state_names(&self) -> Vec<String> {
        (0..self.n_states())
            .map(|s| self.state_name(s).to_string())
            .collect()
    }

    /// Every action's name, in index order (the columns of a Q-table or counts file).
    pub fn action_names(&self) -> Vec<String> {
        (0..self.n_actions())
            .map(|a| self.action_name(a).to_string())
            .collect()
    }

    /// A state's name (`"left bumper"`); `"?"` when out of range.
    pub fn state_name(&self, s: usize) -> &str {
        self.states.names.get(s).map_or("?", String::as_str)
    }

    /// An action's name (`"forward"`); `"?"` when out of range.
    pub fn action_name(&self, a: usize) -> &str {
        self.actions.get(a).map_or("?", |x| x.name.as_str())
    }

    /// True when the state depends on the ultrasonic sensor (wander-2/3).
    pub fn uses_sonar(&self) -> bool {
        !self.states.sonar_cm.is_empty()
    }

    /// The sonar range index of a reading (0 = nearest); 255 falls in the farthest range.
    pub fn sonar_range(&self, sonar_cm: u8) -> usize {
        self.states
            .sonar_cm
            .iter()
            .position(|t| sonar_cm <= *t)
            .unwrap_or(self.states.sonar_cm.len())
    }

    /// The state (0-based) for these sensor readings, reached by action `previous` (the
    /// step's own action for its s′; [`Task::rest_action`] after a fresh start). `previous`
    /// only counts for a task with `previous_action`.
    pub fn state(&self, sensors: &Sensors, previous: usize) -> usize {
        let bumpers = usize::from(sensors.left_bumper) + 2 * usize::from(sensors.right_bumper);
        let range = self.sonar_range(sensors.sonar_cm);
        let sensor_state = self.states.map[range][bumpers];
        if self.states.previous_action {
            let n = self.n_actions();
            sensor_state * n + previous.min(n.saturating_sub(1))
        } else {
            sensor_state
        }
    }

    /// The action in effect before a run's first step or after a pause: the first one with
    /// both wheels at power 0 ("stop"), else the first action.
    pub fn rest_action(&self) -> usize {
        rest_action(&self.actions)
    }

    /// Whether the state includes the previous action (`[states] previous_action`).
    pub fn has_previous_action(&self) -> bool {
        self.states.previous_action
    }

    /// The sensor state part of a state (the state itself without `previous_action`).
    fn sensor_state(&self, s: usize) -> usize {
        if self.states.previous_action {
            s / self.n_actions().max(1)
        } else {
            s
        }
    }

    /// The reward of a step from the wheels' rotation during it (degrees, forward positive)
    /// and the bumpers after it, as the robot computes it (thesis Fig 4.3): both wheels past
    /// the threshold → `forward`, one → `turn`, none → `still`; a pressed bumper overrides
    /// with `one_bumper`, both with `both_bumpers`.
    pub fn reward(&self, sensors: &Sensors, left_delta_deg: i32, right_delta_deg: i32) -> f64 {
        let r = &self.reward;
        let l = left_delta_deg > r.threshold_deg;
        let rt = right_delta_deg > r.threshold_deg;
        match (sensors.left_bumper, sensors.right_bumper) {
            (true, true) => r.both_bumpers,
            (true, false) | (false, true) => r.one_bumper,
            (false, false) => match (l, rt) {
                (true, true) => r.forward,
                (true, false) | (false, true) => r.turn,
                (false, false) => r.still,
            },
        }
    }

    /// The bumpers (left, right) a state stands for, from the state map; (false, false) when
    /// the state is out of range.
    pub fn state_bumpers(&self, s: usize) -> (bool, bool) {
        let s = self.sensor_state(s);
        self.states
            .map
            .iter()
            .find_map(|row| row.iter().position(|x| *x == s))
            .map_or((false, false), |b| (b & 1 == 1, b & 2 == 2))
    }

    /// The reward an offline model gives for reaching `s_next` with action `a`: thesis Fig 3.4
    /// generalised from the robot's rule, taking a wheel with positive power to have moved
    /// forward past the threshold. For wander-1 this is exactly Fig 3.4.
    pub fn model_reward(&self, a: usize, s_next: usize) -> f64 {
        let (l, r) = self.action_powers(a);
        let (left_bumper, right_bumper) = self.state_bumpers(s_next);
        let sensors = Sensors {
            left_bumper,
            right_bumper,
            sonar_cm: 255,
        };
        let fwd = |p: i8| {
            if p > 0 {
                self.reward.threshold_deg + 1
            } else {
                0
            }
        };
        self.reward(&sensors, fwd(l), fwd(r))
    }

    /// Wheel powers (left, right) of an action, −100..=100; (0, 0) when out of range.
    pub fn action_powers(&self, a: usize) -> (i8, i8) {
        self.actions.get(a).map_or((0, 0), |x| (x.left, x.right))
    }

    /// The learning parameters.
    pub fn learning(&self) -> &LearningParams {
        &self.learning
    }

    /// Step time in ms (250 in the thesis).
    pub fn step_ms(&self) -> u64 {
        self.step_ms
    }

    /// Steps of a run unless told otherwise.
    pub fn default_steps(&self) -> u64 {
        self.steps
    }

    /// The simulated world used with `--port sim` unless told otherwise.
    pub fn default_world(&self) -> &str {
        &self.world
    }

    /// The known optimal policies, when the task has them (wander-1/2).
    pub fn optimal(&self) -> Option<&OptimalSet> {
        self.optimal.as_ref()
    }

    /// A good policy to measure learned ones against where no optimal set is known
    /// (`[reference]`, wander-3's best known), 0-based, one action per sensor state.
    pub fn reference(&self) -> Option<&[usize]> {
        self.reference.as_deref()
    }

    /// Whether `policy` is optimal; `None` when the task has no optimal set.
    pub fn is_optimal(&self, policy: &[usize]) -> Option<bool> {
        self.optimal.as_ref().map(|o| o.contains(policy))
    }

    /// How `other`'s states or actions differ from this task's, in words (`None`: same layout,
    /// so a Q-table of one fits the other). Compares the state names and the sensor→state map,
    /// and the action names and wheel powers.
    pub fn layout_difference(&self, other: &Task) -> Option<String> {
        let list = |v: &[String]| v.join(", ");
        if self.states.names != other.states.names {
            return Some(format!(
                "states differ: {} ({}) vs {} ({})",
                self.states.names.len(),
                list(&self.states.names),
                other.states.names.len(),
                list(&other.states.names)
            ));
        }
        if self.states.map != other.states.map || self.states.sonar_cm != other.states.sonar_cm {
            return Some(format!(
                "states are reached differently: sonar_cm {:?}, map {:?} vs sonar_cm {:?}, map {:?}",
                self.states.sonar_cm,
                one_based(&self.states.map),
                other.states.sonar_cm,
                one_based(&other.states.map)
            ));
        }
        let acts = |t: &Task| {
            t.actions
                .iter()
                .map(|a| format!("{} ({}, {})", a.name, a.left, a.right))
                .collect::<Vec<_>>()
        };
        let (a, b) = (acts(self), acts(other));
        if a != b {
            return Some(format!(
                "actions differ: {} [{}] vs {} [{}]",
                a.len(),
                a.join(", "),
                b.len(),
                b.join(", ")
            ));
        }
        None
    }

    /// Live tuning: what changed between two versions; `Err` if the state/action layout did.
    pub fn diff(&self, newer: &Task) -> Result<Vec<ConfigChange>, LayoutChanged> {
        let changed = |what: &str| LayoutChanged {
            what: what.into(),
            detail: self
                .layout_difference(newer)
                .unwrap_or_else(|| format!("{what} differ")),
        };
        if self.states.names != newer.states.names
            || self.states.map != newer.states.map
            || self.states.previous_action != newer.states.previous_action
        {
            return Err(changed("states"));
        }
        let names = |t: &Task| t.actions.iter().map(|a| a.name.clone()).collect::<Vec<_>>();
        if names(self) != names(newer) {
            return Err(changed("actions"));
        }
        let (l, m) = (&self.learning, &newer.learning);
        if l.agent != m.agent {
            return Err(LayoutChanged {
                what: "learning.agent".into(),
                detail: format!(
                    "the agent cannot change during a run ({} → {}): start a new run to use {}",
                    l.agent, m.agent, m.agent
                ),
            });
        }
        type Show = fn(&Task) -> String;
        // A key and how either version shows it: the key is the field's path, written once.
        macro_rules! shown {
            ($key:ident) => {
                (stringify!($key), |t| t.$key.to_string())
            };
            ($section:ident . $key:ident) => {
                (concat!(stringify!($section), ".", stringify!($key)), |t| {
                    t.$section.$key.to_string()
                })
            };
        }
        // Each key as either version shows it, in the order the changes are reported.
        const BEFORE_ACTIONS: [(&str, Show); 5] = [
            shown!(name),
            shown!(step_ms),
            shown!(steps),
            shown!(world),
            ("states.sonar_cm", |t| format!("{:?}", t.states.sonar_cm)),
        ];
        const AFTER_ACTIONS: [(&str, Show); 23] = [
            shown!(reward.threshold_deg),
            shown!(reward.forward),
            shown!(reward.turn),
            shown!(reward.still),
            shown!(reward.one_bumper),
            shown!(reward.both_bumpers),
            shown!(learning.alpha),
            shown!(learning.gamma),
            shown!(learning.exploration),
            shown!(learning.rule),
            shown!(learning.arithmetic),
            shown!(learning.convergence_window),
            shown!(learning.planning),
            shown!(learning.bonus),
            shown!(learning.known),
            shown!(learning.pessimism),
            shown!(learning.report_pessimism),
            shown!(learning.greedy_every),
            shown!(learning.select_min_steps),
            shown!(learning.history),
            shown!(learning.replan),
            shown!(learning.explore),
            ("optimal.policy", |t| {
                format!("{:?}", t.optimal.as_ref().map(|o| o.allowed()))
            }),
        ];
        let mut out = Vec::new();
        let mut cmp = |key: &str, old: String, new: String| {
            if old != new {
                out.push(ConfigChange {
                    key: key.to_string(),
                    old,
                    new,
                });
            }
        };
        for (key, show) in BEFORE_ACTIONS {
            cmp(key, show(self), show(newer));
        }
        for (a, b) in self.actions.iter().zip(&newer.actions) {
            let key = |wheel: &str| format!("actions.{}.{wheel}", a.name);
            cmp(&key("left"), a.left.to_string(), b.left.to_string());
            cmp(&key("right"), a.right.to_string(), b.right.to_string());
        }
        for (key, show) in AFTER_ACTIONS {
            cmp(key, show(self), show(newer));
        }
        Ok(out)
    }
}

/// The first action with both wheels at power 0, else the first: what drives the robot
/// before its first step (see [`Task::rest_action`]).
fn rest_action(actions: &[Action]) -> usize {
    actions
        .iter()
        .position(|a| a.left == 0 && a.right == 0)
        .unwrap_or(0)
}

fn one_based(map: &[[usize; 4]]) -> Vec<[usize; 4]> {
    map.iter().map(|r| r.map(|s| s + 1)).collect()
}

#[cfg(test)]
mod tests;
