//! The task file format (`configs/wander1.toml` …) and its validation. Every error carries
//! `file:line:column` from toml's spans, so a typo in a tuned file points at itself.
//!
//! This module only turns text into checked values; [`super::Task`] interprets them.

use std::ops::Range;

use serde::Deserialize;
use toml::Spanned;

use super::params::{
    AgentKind, Arithmetic, Exploration, Explore, LearningParams, Replan, Schedule, UpdateRule,
    DEFAULT_BONUS, DEFAULT_HISTORY, DEFAULT_KNOWN,
};
use super::{Action, AfterPrevious, ConfigError, OptimalSet, RewardSpec, StateSpec};
use crate::configs::{ConfigSource, Located};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTask {
    name: Spanned<String>,
    #[serde(default)]
    description: String,
    step_ms: Spanned<u64>,
    steps: Spanned<u64>,
    world: String,
    states: RawStates,
    actions: Spanned<Vec<RawAction>>,
    reward: RawReward,
    learning: RawLearning,
    optimal: Option<RawOptimal>,
    reference: Option<RawReference>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawReference {
    policy: Spanned<Vec<Spanned<i64>>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStates {
    sonar_cm: Option<Spanned<Vec<Spanned<i64>>>>,
    map: Spanned<Vec<Spanned<Vec<Spanned<i64>>>>>,
    names: Spanned<Vec<String>>,
    #[serde(default)]
    previous_action: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAction {
    name: String,
    left: Spanned<i64>,
    right: Spanned<i64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawReward {
    threshold_deg: Spanned<i64>,
    forward: Spanned<f64>,
    turn: Spanned<f64>,
    still: Option<Spanned<f64>>,
    one_bumper: Spanned<f64>,
    both_bumpers: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLearning {
    alpha: Spanned<Schedule>,
    gamma: Spanned<f64>,
    exploration: Spanned<toml::Value>,
    #[serde(default)]
    rule: UpdateRule,
    arithmetic: Option<Spanned<String>>,
    convergence_window: Option<Spanned<u64>>,
    planning: Option<Spanned<u32>>,
    agent: Option<Spanned<String>>,
    bonus: Option<Spanned<f64>>,
    known: Option<Spanned<u32>>,
    pessimism: Option<Spanned<f64>>,
    report_pessimism: Option<Spanned<f64>>,
    #[serde(default)]
    replan: Replan,
    #[serde(default)]
    explore: Explore,
    history: Option<Spanned<u32>>,
    greedy_every: Option<Spanned<u32>>,
    select_min_steps: Option<Spanned<u32>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawOptimal {
    policy: Spanned<Vec<Spanned<Vec<Spanned<i64>>>>>,
}

/// Everything a task file says, checked.
#[derive(Debug, Clone)]
pub(super) struct Parsed {
    pub name: String,
    pub description: String,
    pub step_ms: u64,
    pub steps: u64,
    pub world: String,
    pub states: StateSpec,
    pub actions: Vec<Action>,
    pub reward: RewardSpec,
    pub learning: LearningParams,
    pub optimal: Option<OptimalSet>,
    pub reference: Option<Vec<usize>>,
}

struct Ctx<'a> {
    src: &'a ConfigSource,
}

impl Ctx<'_> {
    fn err(&self, span: Range<usize>, message: impl Into<String>) -> ConfigError {
        ConfigError::Invalid(Located::at(
            &self.src.text,
            &self.src.origin,
            span.start,
            message,
        ))
    }
}

/// Parse and validate a task file.
pub(super) fn parse(src: &ConfigSource) -> Result<Parsed, ConfigError> {
    let cx = Ctx { src };
    let raw: RawTask = toml::from_str(&src.text).map_err(|e| {
        ConfigError::Syntax(Located::at(
            &src.text,
            &src.origin,
            e.span().map_or(0, |s| s.start),
            e.message().trim(),
        ))
    })?;
    if raw.name.get_ref().trim().is_empty() {
        return Err(cx.err(raw.name.span(), "name must not be empty"));
    }
    let (lo, hi) = super::STEP_MS;
    if !(lo..=hi).contains(raw.step_ms.get_ref()) {
        return Err(cx.err(
            raw.step_ms.span(),
            format!(
                "step_ms must be {lo} … {hi} (the thesis uses 250), got {}",
                raw.step_ms.get_ref()
            ),
        ));
    }
    if !(1..=super::MAX_STEPS).contains(raw.steps.get_ref()) {
        return Err(cx.err(
            raw.steps.span(),
            format!(
                "steps must be 1 … {} (the thesis uses 2000), got {}",
                super::MAX_STEPS,
                raw.steps.get_ref()
            ),
        ));
    }
    let mut states = states(&cx, &raw.states)?;
    let actions = actions(&cx, &raw.actions)?;
    let sensor_states = states.names.len();
    if states.previous_action {
        states.names = after_previous_names(&states.names, &actions);
    }
    let cells = states.names.len().saturating_mul(actions.len());
    if cells > super::MAX_CELLS {
        return Err(cx.err(
            raw.actions.span(),
            format!(
                "{} states × {} actions = {cells} Q-table entries, more than the {} a task may have",
                states.names.len(),
                actions.len(),
                super::MAX_CELLS
            ),
        ));
    }
    let reward = reward(&cx, &raw.reward)?;
    let learning = learning(&cx, &raw.learning)?;
    let optimal = match &raw.optimal {
        Some(o) => {
            let set = optimal(&cx, o, sensor_states, actions.len())?;
            Some(if states.previous_action {
                set.after_previous(AfterPrevious {
                    actions: actions.len(),
                    rest: super::rest_action(&actions),
                })
            } else {
                set
            })
        }
        None => None,
    };
    let reference = match &raw.reference {
        Some(r) => Some(reference(&cx, r, sensor_states, actions.len())?),
        None => None,
    };
    Ok(Parsed {
        name: raw.name.into_inner(),
        description: raw.description,
        step_ms: raw.step_ms.into_inner(),
        steps: raw.steps.into_inner(),
        world: raw.world,
        states,
        actions,
        reward,
        learning,
        optimal,
        reference,
    })
}

/// `[reference] policy`: one 1-based action per state, read as 0-based.
fn reference(
    cx: &Ctx<'_>,
    raw: &RawReference,
    n_states: usize,
    n_actions: usize,
) -> Result<Vec<usize>, ConfigError> {
    one_per_state(cx, &raw.policy, "reference.policy", "action", n_states)?
        .iter()
        .map(|a| action_number(cx, a, n_actions))
        .collect()
}

/// The entries of a policy `key` that must have one `entry` per state.
fn one_per_state<'a, T>(
    cx: &Ctx<'_>,
    policy: &'a Spanned<Vec<T>>,
    key: &str,
    entry: &str,
    n_states: usize,
) -> Result<&'a [T], ConfigError> {
    let entries = policy.get_ref();
    if entries.len() != n_states {
        return Err(cx.err(
            policy.span(),
            format!(
                "{key} needs one {entry} per state ({n_states}), got {}",
                entries.len()
            ),
        ));
    }
    Ok(entries)
}

/// A 1-based action number of a policy in the file, 0-based.
fn action_number(cx: &Ctx<'_>, a: &Spanned<i64>, n_actions: usize) -> Result<usize, ConfigError> {
    let v = *a.get_ref();
    if v < 1 || v as usize > n_actions {
        return Err(cx.err(
            a.span(),
            format!("action number must be 1..={n_actions}, got {v}"),
        ));
    }
    Ok(v as usize - 1)
}

fn states(cx: &Ctx<'_>, raw: &RawStates) -> Result<StateSpec, ConfigError> {
    let mut sonar = Vec::new();
    for t in raw.sonar_cm.iter().flat_map(|v| v.get_ref()) {
        let v = *t.get_ref();
        if !(1..=254).contains(&v) {
            return Err(cx.err(
                t.span(),
                format!("sonar threshold must be 1..=254 cm, got {v}"),
            ));
        }
        if sonar.last().is_some_and(|prev| v <= i64::from(*prev)) {
            return Err(cx.err(
                t.span(),
                format!(
                    "sonar thresholds must be ascending, got {v} after {}",
                    sonar.last().copied().unwrap_or(0)
                ),
            ));
        }
        sonar.push(v as u8);
    }
    let n_states = raw.names.get_ref().len();
    if n_states == 0 {
        return Err(cx.err(raw.names.span(), "names must list at least one state"));
    }
    if n_states > super::MAX_STATES {
        return Err(cx.err(
            raw.names.span(),
            format!(
                "{n_states} states: a task may have at most {} (4 bumper states × 255 sonar ranges)",
                super::MAX_STATES
            ),
        ));
    }
    let rows = raw.map.get_ref();
    if rows.len() != sonar.len() + 1 {
        return Err(cx.err(
            raw.map.span(),
            format!(
                "map needs one row per sonar range ({} thresholds → {} rows), got {}",
                sonar.len(),
                sonar.len() + 1,
                rows.len()
            ),
        ));
    }
    let mut map = Vec::new();
    let mut used = vec![false; n_states];
    for row in rows {
        if row.get_ref().len() != 4 {
            return Err(cx.err(
                row.span(),
                format!(
                    "each map row needs 4 state numbers (none, left, right, both bumpers), got {}",
                    row.get_ref().len()
                ),
            ));
        }
        let mut out = [0usize; 4];
        for (i, cell) in row.get_ref().iter().enumerate() {
            let v = *cell.get_ref();
            if v < 1 || v as usize > n_states {
                return Err(cx.err(
                    cell.span(),
                    format!("state number must be 1..={n_states}, got {v}"),
                ));
            }
            out[i] = v as usize - 1;
            used[out[i]] = true;
        }
        map.push(out);
    }
    if let Some(unused) = used.iter().position(|u| !u) {
        return Err(cx.err(
            raw.map.span(),
            format!(
                "state {} ({:?}) is never reached by the map",
                unused + 1,
                raw.names.get_ref()[unused]
            ),
        ));
    }
    Ok(StateSpec {
        sonar_cm: sonar,
        map,
        names: raw.names.get_ref().clone(),
        previous_action: raw.previous_action,
    })
}

/// Row names of a task with the previous action in its state: each sensor state once per
/// action, in row order (`sensor_state · actions + previous`).
fn after_previous_names(sensor_states: &[String], actions: &[Action]) -> Vec<String> {
    sensor_states
        .iter()
        .flat_map(|s| {
            actions
                .iter()
                .map(move |a| format!("{s}, after {}", a.name))
        })
        .collect()
}

fn power(cx: &Ctx<'_>, p: &Spanned<i64>) -> Result<i8, ConfigError> {
    let v = *p.get_ref();
    if !(-100..=100).contains(&v) {
        return Err(cx.err(p.span(), format!("motor power must be -100..=100, got {v}")));
    }
    Ok(v as i8)
}

fn actions(cx: &Ctx<'_>, raw: &Spanned<Vec<RawAction>>) -> Result<Vec<Action>, ConfigError> {
    if raw.get_ref().is_empty() {
        return Err(cx.err(raw.span(), "a task needs at least one [[actions]] entry"));
    }
    if raw.get_ref().len() > super::MAX_ACTIONS {
        return Err(cx.err(
            raw.span(),
            format!(
                "{} actions: a task may have at most {}",
                raw.get_ref().len(),
                super::MAX_ACTIONS
            ),
        ));
    }
    raw.get_ref()
        .iter()
        .map(|a| {
            Ok(Action {
                name: a.name.clone(),
                left: power(cx, &a.left)?,
                right: power(cx, &a.right)?,
            })
        })
        .collect()
}

fn finite(cx: &Ctx<'_>, v: &Spanned<f64>, what: &str) -> Result<f64, ConfigError> {
    let x = *v.get_ref();
    if !x.is_finite() || x.abs() > 1000.0 {
        return Err(cx.err(
            v.span(),
            format!("reward.{what} must be a finite number within ±1000, got {x}"),
        ));
    }
    Ok(x)
}

fn reward(cx: &Ctx<'_>, raw: &RawReward) -> Result<RewardSpec, ConfigError> {
    let t = *raw.threshold_deg.get_ref();
    if !(0..=10_000).contains(&t) {
        return Err(cx.err(
            raw.threshold_deg.span(),
            format!("threshold_deg must be 0..=10000, got {t}"),
        ));
    }
    Ok(RewardSpec {
        threshold_deg: t as i32,
        forward: finite(cx, &raw.forward, "forward")?,
        turn: finite(cx, &raw.turn, "turn")?,
        still: match &raw.still {
            Some(v) => finite(cx, v, "still")?,
            None => 0.0,
        },
        one_bumper: finite(cx, &raw.one_bumper, "one_bumper")?,
        both_bumpers: finite(cx, &raw.both_bumpers, "both_bumpers")?,
    })
}

fn learning(cx: &Ctx<'_>, raw: &RawLearning) -> Result<LearningParams, ConfigError> {
    let arithmetic = match &raw.arithmetic {
        Some(a) => a
            .get_ref()
            .parse::<Arithmetic>()
            .map_err(|e| cx.err(a.span(), e.to_string()))?,
        None => Arithmetic::F64,
    };
    let exploration = exploration(cx, &raw.exploration)?;
    let agent = match &raw.agent {
        Some(a) => a
            .get_ref()
            .parse::<AgentKind>()
            .map_err(|e| cx.err(a.span(), format!("learning.agent: {e}")))?,
        None => AgentKind::Thesis,
    };
    let params = LearningParams {
        alpha: *raw.alpha.get_ref(),
        gamma: *raw.gamma.get_ref(),
        exploration,
        rule: raw.rule,
        arithmetic,
        convergence_window: raw
            .convergence_window
            .as_ref()
            .map_or(100, |w| *w.get_ref()),
        planning: raw.planning.as_ref().map_or(0, |k| *k.get_ref()),
        agent,
        bonus: raw.bonus.as_ref().map_or(DEFAULT_BONUS, |b| *b.get_ref()),
        known: raw.known.as_ref().map_or(DEFAULT_KNOWN, |k| *k.get_ref()),
        pessimism: raw.pessimism.as_ref().map_or(0.0, |k| *k.get_ref()),
        report_pessimism: raw.report_pessimism.as_ref().map_or(0.0, |k| *k.get_ref()),
        replan: raw.replan,
        explore: raw.explore,
        history: raw
            .history
            .as_ref()
            .map_or(DEFAULT_HISTORY, |h| *h.get_ref()),
        greedy_every: raw.greedy_every.as_ref().map_or(0, |k| *k.get_ref()),
        select_min_steps: raw.select_min_steps.as_ref().map_or(0, |k| *k.get_ref()),
    };
    params.validate().map_err(|(field, msg)| {
        let span = match field {
            "alpha" => raw.alpha.span(),
            "gamma" => raw.gamma.span(),
            "convergence_window" => raw.convergence_window.as_ref().map_or(0..0, |w| w.span()),
            "arithmetic" => raw.arithmetic.as_ref().map_or(0..0, |a| a.span()),
            "planning" => raw.planning.as_ref().map_or(0..0, |k| k.span()),
            "agent" => raw.agent.as_ref().map_or(0..0, |a| a.span()),
            "bonus" => raw.bonus.as_ref().map_or(0..0, |b| b.span()),
            "known" => raw.known.as_ref().map_or(0..0, |k| k.span()),
            "pessimism" => raw.pessimism.as_ref().map_or(0..0, |k| k.span()),
            "report_pessimism" => raw.report_pessimism.as_ref().map_or(0..0, |k| k.span()),
            "history" => raw.history.as_ref().map_or(0..0, |h| h.span()),
            "greedy_every" => raw.greedy_every.as_ref().map_or(0..0, |k| k.span()),
            "select_min_steps" => raw.select_min_steps.as_ref().map_or(0..0, |k| k.span()),
            _ => raw.exploration.span(),
        };
        cx.err(span, format!("learning.{field} {msg}"))
    })?;
    Ok(params)
}

/// The keys each strategy takes besides `strategy` (serde's internally tagged enums accept
/// extra keys on a unit variant, so `greedy` with an `epsilon` slipped through).
fn exploration(cx: &Ctx<'_>, raw: &Spanned<toml::Value>) -> Result<Exploration, ConfigError> {
    let at = |msg: String| cx.err(raw.span(), format!("learning.exploration: {msg}"));
    let table = raw.get_ref().as_table().ok_or_else(|| {
        at("expected a table such as { strategy = \"epsilon-greedy\", epsilon = 0.3 }".into())
    })?;
    let strategy = table.get("strategy").and_then(|v| v.as_str()).ok_or_else(|| {
        at("needs strategy = \"greedy\", \"epsilon-greedy\", \"least-explored\" or \"softmax\"".into())
    })?;
    let allowed: &[&str] = match strategy {
        "greedy" => &[],
        "epsilon-greedy" => &["epsilon"],
        "least-explored" => &["epsilon", "least"],
        "softmax" => &["temperature"],
        other => {
            return Err(at(format!(
                "unknown strategy {other:?}: expected greedy, epsilon-greedy, least-explored or softmax"
            )))
        }
    };
    if let Some(extra) = table
        .keys()
        .find(|k| k.as_str() != "strategy" && !allowed.contains(&k.as_str()))
    {
        let takes = if allowed.is_empty() {
            "no other keys".to_string()
        } else {
            allowed.join(", ")
        };
        return Err(at(format!(
            "strategy {strategy:?} does not use `{extra}` (it takes {takes})"
        )));
    }
    Exploration::deserialize(raw.get_ref().clone()).map_err(|e| at(e.message().trim().to_string()))
}

fn optimal(
    cx: &Ctx<'_>,
    raw: &RawOptimal,
    n_states: usize,
    n_actions: usize,
) -> Result<OptimalSet, ConfigError> {
    let rows = one_per_state(cx, &raw.policy, "optimal.policy", "entry", n_states)?;
    let mut allowed = Vec::new();
    for row in rows {
        if row.get_ref().is_empty() {
            return Err(cx.err(row.span(), "each state needs at least one optimal action"));
        }
        let acts = row
            .get_ref()
            .iter()
            .map(|a| action_number(cx, a, n_actions))
            .collect::<Result<Vec<_>, _>>()?;
        allowed.push(acts);
    }
    Ok(OptimalSet::new(allowed))
}
