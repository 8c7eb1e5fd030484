//! [`LiveObserver`]: the data source of the dashboard of a run in this process. It subscribes
//! to the run's events ([`RunObserver`]) and makes of each the [`DashUpdate`] the file follower
//! ([`super::follow`]) makes of the record the run directory writes for it, so a live page and
//! a followed one show the same frames. The table is the running agent's (or, following a
//! fixed policy, the policy's, with the visits counted here).
//!
//! It never makes the run wait: an update the aggregator has no room for is dropped and
//! counted, and the page says how many when the run ends (only a simulated run at full speed
//! can outrun the page). The last update ([`DashUpdate::Ended`]) is the one that waits: it is
//! sent once the run is over, from its summary or when the observer is dropped.

use super::follow::{run_info, Segment};
use super::{DashUpdate, Feed, StepUpdate, TableSource, TableView};
use crate::link::LinkSelector;
use crate::run::events::StepReport;
use crate::run::recorder::trace_event;
use crate::run::{ObserverError, RunEvent, RunObserver, RunView};
use crate::trace::{ConfigRecord, EventRecord, StepRecord};

/// Feeds a dashboard from the run's events.
#[derive(Debug)]
pub struct LiveObserver {
    feed: Feed,
    table: TableSource,
    port: LinkSelector,
    link_kind: crate::link::LinkKind,
    agent: Option<nxt_core::learn::AgentKind>,
    started: bool,
    ended: bool,
    /// Visits of a fixed policy, `[state][action]` (a learning agent counts its own).
    counted: Vec<Vec<u64>>,
    dropped: u64,
}

impl LiveObserver {
    /// Publish into `feed` the run on `port`, learned by `agent` when not its config's.
    pub(super) fn new(
        feed: Feed,
        table: TableSource,
        port: &LinkSelector,
        agent: Option<nxt_core::learn::AgentKind>,
    ) -> Self {
        Self {
            feed,
            table,
            port: port.clone(),
            link_kind: port.kind(),
            agent,
            started: false,
            ended: false,
            counted: Vec::new(),
            dropped: 0,
        }
    }

    fn send(&mut self, u: DashUpdate) {
        if !self.feed.try_publish(u) {
            self.dropped += 1;
        }
    }

    /// The segment's start, as its trace header would say it.
    fn start(&mut self, run: RunView<'_>) {
        let task = run.task();
        self.counted = vec![vec![0; task.n_actions()]; task.n_states()];
        let file = crate::trace::segment_name(run.settings().start_step);
        let port = self.port.with_world(task.default_world()).to_string();
        let info = run_info(
            task,
            Segment {
                config_text: run.config_text(),
                port: &port,
                link_kind: self.link_kind,
                file: &file,
                agent: self.agent,
            },
            &self.table,
        );
        self.send(DashUpdate::Started(Box::new(info)));
    }

    fn step(&mut self, r: &StepReport, run: RunView<'_>) -> DashUpdate {
        if let Some(c) = self
            .counted
            .get_mut(r.state)
            .and_then(|row| row.get_mut(r.action))
        {
            *c += 1;
        }
        let (table, learned) = match &self.table {
            TableSource::Relearn => (TableView::of_agent(run.agent()), r.learning),
            // A fixed policy learns nothing, whatever the run's mode says.
            TableSource::Fixed(q) => (TableView::fixed(q, &self.counted), false),
        };
        let record = StepRecord::from(r);
        DashUpdate::Step(Box::new(StepUpdate {
            sense_to_act_us: record.gap_us,
            learned,
            table,
            learned_as: learned.then_some((r.state, r.action, r.reward, r.next_state)),
            record,
        }))
    }

    /// The run is over: say so, waiting for room if need be (the run no longer runs).
    fn end(&mut self) {
        if std::mem::replace(&mut self.ended, true) {
            return;
        }
        if self.dropped > 0 {
            let _ = self.feed.publish(DashUpdate::Notice(format!(
                "the page fell behind the run and missed {} updates",
                self.dropped
            )));
        }
        let _ = self.feed.publish(DashUpdate::Ended);
    }
}

impl RunObserver for LiveObserver {
    fn on_event(&mut self, ev: &RunEvent, run: RunView<'_>) -> Result<(), ObserverError> {
        if !std::mem::replace(&mut self.started, true) {
            self.start(run);
        }
        match ev {
            RunEvent::Step(r) => {
                let u = self.step(r, run);
                self.send(u);
            }
            RunEvent::ConfigApplied {
                step,
                version,
                changes,
                text,
                ..
            } => self.send(DashUpdate::Config(ConfigRecord {
                step: *step,
                version: *version,
                changes: changes.clone(),
                text: text.clone(),
            })),
            other => {
                if let Some((step, kind, detail)) = trace_event(other) {
                    self.send(DashUpdate::Event(EventRecord::new(step, kind, detail)));
                }
            }
        }
        Ok(())
    }

    fn on_finish(&mut self, _summary: &crate::run::RunSummary) {
        self.end();
    }
}

impl Drop for LiveObserver {
    /// A run that failed before it finished is over all the same.
    fn drop(&mut self) {
        self.end();
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use serde_json::Value;

    use super::*;
    use crate::dashboard::follow::Rebuild;
    use crate::dashboard::state::DashState;
    use crate::run::controls::Control;
    use crate::run::{Hooks, RunConfig};

    /// The frame the file follower makes of a run directory's trace, to its end.
    fn followed(dir: &Path) -> Value {
        let text = std::fs::read_to_string(dir.join(crate::trace::FILE_NAME)).unwrap();
        let mut rebuild = Rebuild::new(TableSource::Relearn);
        let mut st = DashState::new(false);
        for (i, l) in text.lines().enumerate() {
            for u in rebuild.line(l, crate::trace::FILE_NAME, i + 1) {
                st.apply(u);
            }
        }
        st.apply(DashUpdate::Ended);
        serde_json::from_str(&st.frame()).unwrap()
    }

    /// A simulated run with exploit-only switched on and off, watched live, shows the frame
    /// its files show when followed.
    #[test]
    fn a_live_dashboard_shows_what_the_followed_files_show() {
        let tmp = tempfile::tempdir().unwrap();
        let mut cfg = RunConfig::fast("wander1", tmp.path(), 300, 3);
        let controls = cfg.control_sender();
        // Room for every update: this test compares frames, not how a full feed drops.
        let (tx, mut updates) = tokio::sync::mpsc::channel(100_000);
        let observer = LiveObserver::new(Feed { tx }, TableSource::Relearn, &cfg.port, None);
        let hooks = Hooks {
            after_step: Some(Box::new(move |step, _| {
                if step == 100 || step == 200 {
                    let _ = controls.send(Control::ToggleExploit);
                }
                true
            })),
            ..Default::default()
        };
        crate::run::learn_observed(cfg, hooks, vec![Box::new(observer)]).unwrap();
        let mut live = DashState::new(false);
        while let Ok(u) = updates.try_recv() {
            live.apply(u);
        }
        let live: Value = serde_json::from_str(&live.frame()).unwrap();
        let mut files = followed(tmp.path());
        // The observation plan is written into the trace by the driver before the run's
        // first event: no subscriber sees it.
        if let Some(events) = files["events"].as_array_mut() {
            events.retain(|e| e["event"] != "plan");
        }
        let kinds: Vec<&Value> = live["events"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| &e["event"])
            .collect();
        assert!(kinds.contains(&&Value::from("exploit-off")), "{kinds:?}");
        assert_eq!(live["steps"], 300);
        assert_eq!(live["ended"], true);
        for (key, value) in live.as_object().unwrap() {
            assert_eq!(value, &files[key], "{key}");
        }
        assert_eq!(live, files);
    }
}
