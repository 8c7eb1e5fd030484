//! [`DashState`]: the updates folded into what the page shows, and the JSON frame the page
//! draws from. A frame is the whole view (small: a Q-table, the last few hundred poses, a
//! thinned reward curve, three histograms), so a client that skipped frames loses nothing.

use std::collections::VecDeque;
use std::time::Duration;

use serde::Serialize;
use serde_json::Value;

use super::{DashUpdate, RunInfo, TableView};
use crate::run::schedule::Schedule;
use crate::sim::world::Arena;
use crate::trace::{StepRecord, TraceEvent};

/// Poses kept for the path drawn behind the robot.
const PATH_LEN: usize = 400;
/// Events listed.
const EVENTS_LEN: usize = 40;
/// Points kept of the reward curve before it is thinned to every other one.
const CURVE_LEN: usize = 2000;
/// The moving average's window, as in the run's status line.
const AVG_WINDOW: usize = 100;

/// A histogram with fixed bins in ms; values past the end count in the last bin.
#[derive(Debug, Clone)]
struct Hist {
    width_ms: f64,
    counts: Vec<u64>,
}

impl Hist {
    fn new(width_ms: f64, bins: usize) -> Self {
        Self {
            width_ms,
            counts: vec![0; bins],
        }
    }

    fn push(&mut self, us: u64) {
        let ms = us as f64 / 1000.0;
        let last = self.counts.len() - 1;
        let i = ((ms / self.width_ms) as usize).min(last);
        self.counts[i] += 1;
    }

    fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// `[bin start ms…]`, `[count…]` over the bins from the first to the last non-empty one.
    fn view(&self) -> HistView<'_> {
        let first = self.counts.iter().position(|&c| c > 0);
        let last = self.counts.iter().rposition(|&c| c > 0);
        let (Some(a), Some(b)) = (first, last) else {
            return HistView::default();
        };
        let (a, b) = (a.saturating_sub(1), (b + 1).min(self.counts.len() - 1));
        HistView {
            x: (a..=b).map(|i| i as f64 * self.width_ms).collect(),
            y: &self.counts[a..=b],
            n: self.total(),
            width_ms: Some(self.width_ms),
        }
    }
}

/// A histogram as the page draws it; an empty one has no bin width.
#[derive(Debug, Default, Serialize)]
struct HistView<'a> {
    x: Vec<f64>,
    y: &'a [u64],
    n: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    width_ms: Option<f64>,
}

/// A config version as the page lists it.
#[derive(Debug, Clone, Serialize)]
struct ConfigEntry {
    version: u32,
    step: u64,
    changes: Vec<String>,
}

/// A rejected config edit.
#[derive(Debug, Clone, Serialize)]
struct Rejected {
    step: u64,
    detail: String,
}

/// An event as the page lists it.
#[derive(Debug, Clone, Serialize)]
struct EventEntry {
    step: u64,
    event: TraceEvent,
    detail: String,
}

/// The arena the page draws.
#[derive(Debug, Serialize)]
struct WorldView<'a> {
    name: &'a str,
    boundary: &'a [[f64; 2]],
    obstacles: Vec<&'a [[f64; 2]]>,
    walls: Vec<&'a [[f64; 2]]>,
}

impl<'a> From<&'a Arena> for WorldView<'a> {
    fn from(w: &'a Arena) -> Self {
        WorldView {
            name: &w.name,
            boundary: &w.boundary,
            obstacles: w.obstacles.iter().map(|o| &o.points[..]).collect(),
            walls: w.walls.iter().map(|o| &o.points[..]).collect(),
        }
    }
}

/// The moving average of the reward, thinned.
#[derive(Debug, Serialize)]
struct CurveView {
    x: Vec<f64>,
    y: Vec<f64>,
    window: usize,
}

/// The step timing histograms.
#[derive(Debug, Serialize)]
struct Hists<'a> {
    period: HistView<'a>,
    observe: HistView<'a>,
    sense_to_act: HistView<'a>,
}

/// One frame: the page's whole view, as the page's scripts read it.
#[derive(Debug, Serialize)]
pub(crate) struct Frame<'a> {
    started: bool,
    controls: bool,
    task: Option<&'a str>,
    port: Option<&'a str>,
    link_kind: Option<crate::link::LinkKind>,
    segment: Option<&'a str>,
    exploit_run: bool,
    states: Option<&'a [String]>,
    actions: Option<&'a [String]>,
    world: Option<WorldView<'a>>,
    steps: u64,
    steps_seen: u64,
    last: Option<LastStep>,
    path: &'a VecDeque<[f64; 2]>,
    /// Left out of a fleet's brick views when the bricks share one table.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    table: Option<&'a TableView>,
    reward_avg: CurveView,
    hist: Hists<'a>,
    overruns: u64,
    configs: &'a [ConfigEntry],
    config_text: &'a str,
    rejected: &'a [Rejected],
    events: &'a VecDeque<EventEntry>,
    notices: Vec<&'a String>,
    ended: bool,
    paused: bool,
    exploit: bool,
    stopped: Option<&'a str>,
}

/// Everything the page shows.
#[derive(Debug)]
pub(crate) struct DashState {
    controls: bool,
    info: Option<RunInfo>,
    last: Option<StepRecord>,
    table: TableView,
    path: VecDeque<[f64; 2]>,
    window: VecDeque<f64>,
    window_sum: f64,
    curve: Vec<[f64; 2]>,
    stride: u64,
    period: Hist,
    observe: Hist,
    sense_to_act: Hist,
    configs: Vec<ConfigEntry>,
    config_text: String,
    /// The task `config_text` describes: maps the step's end sensors to the state they mean.
    task: Option<nxt_core::task::Task>,
    rejected: Vec<Rejected>,
    events: VecDeque<EventEntry>,
    notices: VecDeque<String>,
    waiting: Option<String>,
    ended: bool,
    paused: bool,
    exploit: bool,
    stopped: Option<String>,
    overruns: u64,
    steps_seen: u64,
}

impl DashState {
    /// Nothing yet; `controls` says whether the buttons reach a running loop.
    pub(crate) fn new(controls: bool) -> Self {
        Self {
            controls,
            info: None,
            last: None,
            table: TableView::default(),
            path: VecDeque::new(),
            window: VecDeque::new(),
            window_sum: 0.0,
            curve: Vec::new(),
            stride: 1,
            period: Hist::new(1.0, 600),
            observe: Hist::new(0.5, 400),
            sense_to_act: Hist::new(0.5, 400),
            configs: Vec::new(),
            config_text: String::new(),
            task: None,
            rejected: Vec::new(),
            events: VecDeque::new(),
            notices: VecDeque::new(),
            waiting: None,
            ended: false,
            paused: false,
            exploit: false,
            stopped: None,
            overruns: 0,
            steps_seen: 0,
        }
    }

    /// Fold one update in.
    pub(crate) fn apply(&mut self, u: DashUpdate) {
        match u {
            DashUpdate::Started(info) => {
                if self.configs.is_empty() {
                    self.configs.push(ConfigEntry {
                        version: 1,
                        step: 0,
                        changes: Vec::new(),
                    });
                }
                self.set_config(info.config_text.clone());
                // A resumption starts unpaused, learning, from the start pose.
                self.paused = false;
                self.exploit = info.exploit_run;
                self.stopped = None;
                self.waiting = None;
                self.path.clear();
                self.info = Some(*info);
            }
            DashUpdate::Step(s) => {
                let r = &s.record;
                self.steps_seen += 1;
                if let Some(p) = r.pose {
                    if self.path.len() == PATH_LEN {
                        self.path.pop_front();
                    }
                    self.path.push_back([p[0], p[1]]);
                }
                self.window.push_back(r.reward);
                self.window_sum += r.reward;
                if self.window.len() > AVG_WINDOW {
                    self.window_sum -= self.window.pop_front().unwrap_or(0.0);
                }
                if r.step % self.stride == 0 {
                    let avg = self.window_sum / self.window.len() as f64;
                    self.curve.push([r.step as f64, avg]);
                    if self.curve.len() > CURVE_LEN {
                        let kept = self.curve.iter().step_by(2).copied().collect();
                        self.curve = kept;
                        self.stride *= 2;
                    }
                }
                self.period.push(r.period_us);
                self.observe.push(r.observe_us);
                if let Some(us) = s.sense_to_act_us {
                    self.sense_to_act.push(us);
                }
                // The loop's overrun rule, on the recorded period: the step closed more
                // than a tenth of the task's step after its boundary.
                if let Some(t) = &self.task {
                    let step = Duration::from_millis(t.step_ms());
                    if Schedule::is_overrun(Duration::from_micros(r.period_us), step, step) {
                        self.overruns += 1;
                    }
                }
                self.table = s.table;
                self.last = Some(s.record);
            }
            DashUpdate::Config(c) => {
                self.set_config(c.text.clone());
                self.configs.push(ConfigEntry {
                    version: c.version,
                    step: c.step,
                    changes: c.changes,
                });
            }
            DashUpdate::Event(e) => {
                match e.kind {
                    TraceEvent::Pause => self.paused = true,
                    TraceEvent::Resume => self.paused = false,
                    TraceEvent::ExploitOn => self.exploit = true,
                    TraceEvent::ExploitOff => self.exploit = false,
                    TraceEvent::Stop => self.stopped = Some(e.detail.clone()),
                    TraceEvent::ConfigRejected => self.rejected.push(Rejected {
                        step: e.step,
                        detail: e.detail.clone(),
                    }),
                    _ => {}
                }
                if self.events.len() == EVENTS_LEN {
                    self.events.pop_front();
                }
                self.events.push_back(EventEntry {
                    step: e.step,
                    event: e.kind,
                    detail: e.detail,
                });
            }
            DashUpdate::Waiting(n) => self.waiting = Some(n),
            DashUpdate::Ended => self.ended = true,
            DashUpdate::Notice(n) => {
                if self.notices.len() == 10 {
                    self.notices.pop_front();
                }
                self.notices.push_back(n);
            }
        }
    }

    fn set_config(&mut self, text: String) {
        let src = nxt_common::configs::ConfigSource {
            origin: "the trace's config".into(),
            path: None,
            text: text.clone(),
        };
        self.task = nxt_core::task::Task::from_source(&src).ok();
        self.config_text = text;
    }

    /// The state the step's end sensors mean (the next step's state), when the config loads.
    fn state_after(&self, r: &StepRecord) -> Option<usize> {
        let sensors = nxt_core::task::Sensors {
            left_bumper: r.left_bumper,
            right_bumper: r.right_bumper,
            sonar_cm: r.sonar_cm,
        };
        let t = self.task.as_ref()?;
        Some(t.state(&sensors, r.action)).filter(|&s| s < t.n_states())
    }

    /// The page's view, as JSON text.
    pub(crate) fn frame(&self) -> String {
        // A frame is plain data (strings, numbers, arrays): serialising it cannot fail.
        serde_json::to_string(&self.view(true)).unwrap_or_default()
    }

    /// The page's view; `with_table: false` leaves out the Q-table (a fleet that shares one
    /// shows it once).
    pub(crate) fn view(&self, with_table: bool) -> Frame<'_> {
        let info = self.info.as_ref();
        let last = self.last.as_ref();
        Frame {
            started: info.is_some(),
            controls: self.controls,
            task: info.map(|i| i.task.as_str()),
            port: info.map(|i| i.port.as_str()),
            link_kind: info.map(|i| i.link_kind),
            segment: info.map(|i| i.segment.as_str()),
            exploit_run: info.is_some_and(|i| i.exploit_run),
            states: info.map(|i| &i.states[..]),
            actions: info.map(|i| &i.actions[..]),
            world: info.and_then(|i| i.world.as_ref()).map(WorldView::from),
            steps: last.map_or(0, |r| r.step + 1),
            steps_seen: self.steps_seen,
            last: last.map(|r| LastStep {
                state_after: self.state_after(r),
                ..LastStep::from(r)
            }),
            path: &self.path,
            table: with_table.then_some(&self.table),
            reward_avg: CurveView {
                x: self.curve.iter().map(|p| p[0]).collect(),
                y: self.curve.iter().map(|p| p[1]).collect(),
                window: AVG_WINDOW,
            },
            hist: Hists {
                period: self.period.view(),
                observe: self.observe.view(),
                sense_to_act: self.sense_to_act.view(),
            },
            overruns: self.overruns,
            configs: &self.configs,
            config_text: &self.config_text,
            rejected: &self.rejected,
            events: &self.events,
            notices: self.waiting.iter().chain(&self.notices).collect(),
            ended: self.ended,
            paused: self.paused,
            exploit: self.exploit,
            stopped: self.stopped.as_deref(),
        }
    }
}

/// The last step as the page shows it.
#[derive(Debug, Clone, Serialize)]
struct LastStep {
    state: usize,
    /// The state the step's end sensors mean, when the config loads.
    state_after: Option<usize>,
    action: usize,
    reward: f64,
    left_bumper: bool,
    right_bumper: bool,
    sonar_cm: u8,
    left_delta: i32,
    right_delta: i32,
    period_ms: f64,
    observe_ms: f64,
    config_version: u32,
    pose: Option<[f64; 3]>,
}

impl From<&StepRecord> for LastStep {
    fn from(r: &StepRecord) -> Self {
        LastStep {
            state: r.state,
            state_after: None,
            action: r.action,
            reward: r.reward,
            left_bumper: r.left_bumper,
            right_bumper: r.right_bumper,
            sonar_cm: r.sonar_cm,
            left_delta: r.left_delta,
            right_delta: r.right_delta,
            period_ms: r.period_us as f64 / 1000.0,
            observe_ms: r.observe_us as f64 / 1000.0,
            config_version: r.config_version,
            pose: r.pose,
        }
    }
}

/// True for the frame published after [`DashUpdate::Ended`].
pub(crate) fn is_final(frame: &str) -> bool {
    serde_json::from_str::<Value>(frame).is_ok_and(|f| f["ended"] == true)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::EventRecord;
    use serde_json::json;

    #[test]
    fn histograms_clamp_and_trim() {
        let mut h = Hist::new(1.0, 10);
        h.push(3_400);
        h.push(50_000);
        let v = serde_json::to_value(h.view()).unwrap();
        assert_eq!(v["n"], 2);
        assert_eq!(v["x"][0], 2.0);
        assert_eq!(v["y"].as_array().unwrap().last().unwrap(), 1);
    }

    #[test]
    fn the_last_step_names_the_state_its_end_sensors_mean() {
        let mut st = DashState::new(false);
        let text = include_str!("../../configs/wander1.toml").to_string();
        st.set_config(text);
        let record: StepRecord = serde_json::from_value(json!({
            "step": 7, "t_us": 0, "left_bumper": true, "right_bumper": true, "sonar_cm": 255,
            "left_tacho": 0, "right_tacho": 0, "left_delta": 0, "right_delta": 0,
            "state": 0, "action": 3, "reward": -0.7, "config_version": 1,
            "period_us": 250000, "observe_us": 7000
        }))
        .unwrap();
        st.last = Some(record);
        let f: Value = serde_json::from_str(&st.frame()).unwrap();
        // Chosen in "no contact", ended with both bumpers pressed: state 4 of wander1.
        assert_eq!(f["last"]["state"], 0);
        assert_eq!(f["last"]["state_after"], 3);
    }

    /// Overruns are counted by the loop's rule with the task's own step, not a 250 ms one.
    #[test]
    fn overruns_follow_the_task_s_step() {
        let step = |period_us: u64| {
            let record: StepRecord = serde_json::from_value(json!({
                "step": 1, "t_us": 0, "left_bumper": false, "right_bumper": false,
                "sonar_cm": 255, "left_tacho": 0, "right_tacho": 0, "left_delta": 0,
                "right_delta": 0, "state": 0, "action": 0, "reward": 0.0,
                "config_version": 1, "period_us": period_us, "observe_us": 7000
            }))
            .unwrap();
            DashUpdate::Step(Box::new(crate::dashboard::StepUpdate {
                record,
                sense_to_act_us: None,
                learned: false,
                table: TableView::default(),
                learned_as: None,
            }))
        };
        let overruns = |text: &str, periods: &[u64]| {
            let mut st = DashState::new(false);
            st.set_config(text.to_string());
            for &p in periods {
                st.apply(step(p));
            }
            let f: Value = serde_json::from_str(&st.frame()).unwrap();
            f["overruns"].as_u64().unwrap()
        };
        let w1 = include_str!("../../configs/wander1.toml");
        assert_eq!(overruns(w1, &[250_000, 275_000, 275_001, 120_000]), 1);
        let fast = w1.replacen("step_ms = 250", "step_ms = 100", 1);
        assert_ne!(fast, w1, "wander1.toml changed: update this test");
        assert_eq!(overruns(&fast, &[100_000, 110_001, 120_000, 275_000]), 3);
    }

    #[test]
    fn events_drive_the_flags() {
        let mut st = DashState::new(false);
        let ev = |k| DashUpdate::Event(EventRecord::new(3, k, "<b>x</b>"));
        st.apply(ev(TraceEvent::Pause));
        st.apply(ev(TraceEvent::ExploitOn));
        st.apply(ev(TraceEvent::ConfigRejected));
        let f: Value = serde_json::from_str(&st.frame()).unwrap();
        assert_eq!(f["paused"], true);
        assert_eq!(f["exploit"], true);
        assert_eq!(f["rejected"][0]["detail"], "<b>x</b>");
        st.apply(ev(TraceEvent::Resume));
        let f: Value = serde_json::from_str(&st.frame()).unwrap();
        assert_eq!(f["paused"], false);
    }
}
