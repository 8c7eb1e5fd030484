//! The machine's transitions: starting and closing steps, the boundary work, reconnection
//! and the way out.

use std::time::Duration;

use super::health::BatteryNote;
use super::{
    Action, BrickFault, Closing, InFlight, Lost, LostAt, Phase, RunEvent, StepMachine, StepReport,
};
use crate::configs::ConfigSource;
use crate::run::schedule::Schedule;
use crate::run::types::{ExitReason, Mode};
use crate::task::{Sensors, Task};
use nxt_common::observation::Observation;

impl StepMachine {
    pub(super) fn ask(&mut self, phase: Phase, action: Action) {
        self.phase = phase;
        self.action = Some(action);
    }

    pub(super) fn exit(&mut self, reason: ExitReason) {
        self.timer = None;
        self.driven = None;
        if let Some(c) = self.closing.take() {
            // No drive follows: the step closes on its observation (no tune on the way out).
            let _ = self.record(c, None);
        }
        self.ask(Phase::Exiting(reason), Action::StopMotors);
    }

    /// Read the current state from scratch and restart the schedule from `t1`.
    pub(super) fn fresh(&mut self, t0: Duration, t1: Duration, obs: &Observation) {
        self.schedule.note_observe(t1.saturating_sub(t0));
        self.tacho = (obs.left_tacho, obs.right_tacho);
        self.last_obs = Some(*obs);
        self.state = self.task.state(&sensors(obs), self.task.rest_action());
        self.decided_from = Some(t0);
        self.decided_fresh = true;
        self.schedule.restart(t1);
        self.health.restart_wheels();
        self.closing = None;
        self.driven = None;
    }

    pub(super) fn choose(&mut self) -> usize {
        match &self.set.mode {
            Mode::Exploit { policy } => policy.get(self.state).copied().unwrap_or(0),
            Mode::Learn if self.exploit => self.agent.greedy_action(self.state),
            Mode::Learn => self.agent.select_action(self.state),
        }
    }

    pub(super) fn next_step(&mut self) {
        let done = self.step + u64::from(self.closing.is_some());
        let stop = match done >= self.set.total {
            true => Some(ExitReason::Completed),
            false => self.health.stop_due().cloned(),
        };
        if let Some(why) = stop {
            let Some(c) = self.closing.take() else {
                return self.exit(why);
            };
            // No drive follows to read the step's end: it closes on its observation, and
            // its boundary work runs before the way out.
            let tune = self.record(c, None);
            return self.tune_or_boundary(tune);
        }
        if self.external {
            let (step, state) = (self.step, self.state);
            return self.ask(Phase::Choosing, Action::Choose { step, state });
        }
        let a = self.choose();
        self.drive(a);
    }

    /// Drive action `a` from the current state: the step begins.
    pub(super) fn drive(&mut self, a: usize) {
        let s = self.state;
        let (left, right) = self.task.action_powers(a);
        let f = InFlight {
            s,
            a,
            period: Duration::from_millis(self.task.step_ms()),
            end: Duration::ZERO,
            started: Duration::ZERO,
            drive_time: Duration::ZERO,
            began: Duration::ZERO,
            gap: None,
            sensed: None,
            config_version: self.config_version,
        };
        self.ask(Phase::Driving(f), Action::Drive { left, right });
    }

    pub(super) fn step_failed(&mut self, e: BrickFault) {
        if !e.transient {
            return self.exit(ExitReason::BrickFailed(e.to_string()));
        }
        tracing::warn!("link problem at step {}: {e}", self.step);
        let l = Lost {
            err: e.to_string(),
            attempt: 0,
            wait: self.set.reconnect.backoff,
            last: e.to_string(),
        };
        self.ask(Phase::Lost(l, LostAt::StopMotors), Action::StopMotors);
    }

    pub(super) fn next_attempt(&mut self, now: Duration, mut l: Lost) {
        let tries = self.set.reconnect.tries;
        if l.attempt >= tries {
            let why = format!(
                "{}; {tries} reconnect attempts failed, last: {}",
                l.err, l.last
            );
            return self.exit(ExitReason::LinkLost(why));
        }
        l.attempt += 1;
        self.timer = Some(now + l.wait);
        l.wait *= 2;
        self.phase = Phase::Lost(l, LostAt::Wait);
    }

    /// At the boundary: the step's timing, then s′, reward, learning, the step's events and
    /// tones. When steps close on the readings behind the drives, only the timing: the state
    /// the next action is chosen from is this observation's, and the rest waits for the next
    /// drive's reading ([`Outcome::Drive`](super::Outcome::Drive)).
    pub(super) fn close_step(
        &mut self,
        now: Duration,
        f: InFlight,
        obs: &Observation,
        done: Duration,
        slack: Duration,
    ) {
        let overrun = Schedule::is_overrun(done, f.end, f.period);
        let period = self.schedule.close(now, f.end, overrun);
        self.timing.push(period, obs.elapsed, slack, overrun);
        self.timing.push_gap(f.gap);
        if overrun {
            let overruns = self.timing.overruns;
            self.events.push_back(RunEvent::Overrun {
                step: self.step,
                late: done.saturating_sub(f.end),
                observe: obs.elapsed,
                period: f.period,
                overruns,
                warn: self.schedule.warn_due(self.step, overruns),
            });
        }
        let c = Closing {
            f,
            obs: *obs,
            now,
            period,
        };
        if self.sensing {
            self.state = self.task.state(&sensors(obs), f.a);
            self.closing = Some(c);
            self.phase = Phase::Ready;
            return;
        }
        let tune = self.record(c, None);
        self.tune_or_boundary(tune);
    }

    /// Close step `c`: s′ and the reward from `end` (the reading behind the next drive) or,
    /// without one, from the step's own observation; learn, queue the step's events. Returns
    /// the tune to play, if any.
    pub(super) fn record(&mut self, c: Closing, end: Option<&Observation>) -> Option<Tune> {
        let Closing {
            f,
            obs,
            now,
            period,
        } = c;
        let seen = end.copied().map_or(obs, |e| Observation {
            // What the end reading saw; how long the step's observation took.
            elapsed: obs.elapsed,
            exchanges: obs.exchanges,
            round_trips: obs.round_trips,
            started: obs.started,
            sonar_late: obs.sonar_late,
            ..e
        });
        self.last_obs = Some(seen);
        let sens = sensors(&seen);
        let dl = seen.left_tacho.wrapping_sub(self.tacho.0);
        let dr = seen.right_tacho.wrapping_sub(self.tacho.1);
        self.tacho = (seen.left_tacho, seen.right_tacho);
        let s = f.sensed.unwrap_or(f.s);
        let s_next = self.task.state(&sens, f.a);
        let reward = self.task.reward(&sens, dl, dr);
        let stuck = self.check_wheels(f.a, dl, dr);
        let learning = matches!(self.set.mode, Mode::Learn) && !self.exploit;
        if learning {
            self.agent.learn(s, f.a, reward, s_next);
        }
        let avg_reward = self.avg.push(reward);
        self.reward_sum += reward;
        let policy = self.agent.policy().to_vec();
        self.events.push_back(RunEvent::Step(Box::new(StepReport {
            step: self.step,
            total: self.set.total,
            started: f.started,
            ended: now,
            state: s,
            action: f.a,
            next_state: s_next,
            reward,
            avg_reward,
            obs: seen,
            left_delta: dl,
            right_delta: dr,
            period,
            learning,
            config_version: f.config_version,
            overruns: self.timing.overruns,
            policy: policy.clone(),
            pose: self.pose,
            battery_mv: self.health.last_mv(),
            battery_low: self.health.low(),
            gap: f.gap,
        })));
        if let Some(detail) = stuck {
            self.events.push_back(RunEvent::Stuck {
                step: self.step,
                detail,
            });
        }
        let mut changed = false;
        if policy != self.last_policy {
            let first = self.last_policy.is_empty();
            changed = !first;
            self.last_policy = policy.clone();
            self.events.push_back(RunEvent::Policy {
                step: self.step,
                policy: policy.clone(),
                first,
            });
        }
        self.uncommitted = Some(self.step);
        if end.is_none() {
            self.state = s_next;
        }
        self.step += 1;
        if !self.set.sound {
            return None;
        }
        // Two high notes on a policy change, a rising pair when the optimum is reached.
        let optimal = self.task.is_optimal(&policy) == Some(true);
        let tune = if optimal && !self.was_optimal {
            Some(((1320, 100), Some((1760, 200))))
        } else if changed {
            Some(((1760, 40), None))
        } else {
            None
        };
        self.was_optimal = optimal;
        tune
    }

    /// Play `tune`, then the boundary work; or the boundary work straight away.
    pub(super) fn tune_or_boundary(&mut self, tune: Option<Tune>) {
        match tune {
            Some(((hz, ms), then)) => self.ask(Phase::Tone(then), Action::Tone { hz, ms }),
            None => self.boundary(),
        }
    }

    /// The drive went out at `t1`: read the battery if it is due and fits, else wait for the
    /// observation's begin.
    pub(super) fn after_drive(&mut self, f: InFlight, t1: Duration) {
        if self.battery_fits(t1, f.period) {
            return self.ask(Phase::ReadingBattery(f), Action::ReadBattery);
        }
        self.timer = Some(self.schedule.begin_at(f.period));
        self.phase = Phase::WaitBegin(f);
    }

    /// Feed the step's wheel deltas under action `a` to the stuck check.
    fn check_wheels(&mut self, a: usize, dl: i32, dr: i32) -> Option<String> {
        let powers = self.task.action_powers(a);
        let name = self.task.action_name(a).to_string();
        self.health.step_done(self.step, &name, powers, (dl, dr))
    }

    /// True when the battery is due and its read fits the idle time between the drive (done
    /// at `now`) and the observation's begin, or waited so long that it goes anyway.
    pub(super) fn battery_fits(&self, now: Duration, period: Duration) -> bool {
        if !self.health.battery_due(now) {
            return false;
        }
        // Before any read was timed: one of the observation's three round trips.
        let margin = self.health.read_margin(self.schedule.lead(period) / 3);
        let idle = self.schedule.begin_at(period).saturating_sub(now);
        idle >= margin || self.health.battery_overdue(now)
    }

    pub(super) fn battery_event(&mut self, n: BatteryNote) {
        self.events.push_back(RunEvent::Battery {
            step: self.step,
            mv: n.mv,
            low: n.low,
            warn: n.warn,
            under_floor: n.under_floor,
            stop: n.stop,
        });
    }

    /// The step is done: hand the boundary to the hooks, then keep the link alive.
    pub(super) fn boundary(&mut self) {
        self.events.push_back(RunEvent::Boundary {
            step: self.step.saturating_sub(1),
        });
        self.ask(Phase::KeepAlive, Action::KeepAlive);
    }

    pub(super) fn boundary_end(&mut self) {
        let every = self.set.checkpoint_every;
        if every > 0 && self.step.is_multiple_of(every) && self.step < self.set.total {
            self.events
                .push_back(RunEvent::CheckpointDue { step: self.step });
        }
        match self.driven.take() {
            // The boundary work ran behind the drive: the step goes on.
            Some((f, t1)) => self.after_drive(f, t1),
            None => self.phase = Phase::Ready,
        }
    }

    pub(super) fn toggle_exploit(&mut self) {
        if !matches!(self.set.mode, Mode::Learn) {
            return;
        }
        self.exploit = !self.exploit;
        self.events.push_back(RunEvent::Exploit {
            step: self.step,
            on: self.exploit,
        });
    }

    /// Apply a changed config at this boundary, or reject it and keep the last good one.
    /// `while_stopped`: the file changed between the checkpoint and this resume.
    pub(super) fn apply_config(&mut self, text: String, while_stopped: bool) {
        let origin = self
            .set
            .config_path
            .as_ref()
            .map_or_else(|| "config".to_string(), |p| p.display().to_string());
        let src = ConfigSource {
            origin,
            path: self.set.config_path.clone(),
            text: text.clone(),
        };
        let newer = match Task::from_source(&src) {
            Ok(t) => t,
            Err(e) => return self.reject(e.to_string()),
        };
        let newer = match newer.with_agent(self.set.agent) {
            Ok(t) => t,
            Err(e) => return self.reject(format!("{}: {e}", src.origin)),
        };
        let changes = match self.task.diff(&newer) {
            Ok(c) => c,
            Err(e) => {
                let at = first_difference(&self.config_text, &text);
                return self.reject(format!("{}:{at}: {e}", src.origin));
            }
        };
        if changes.is_empty() {
            return;
        }
        let fixed = crate::task::fixed_per_run(&changes);
        if !fixed.is_empty() {
            return self.reject(format!(
                "{}: {} cannot change during a run (a run keeps the name, world and steps it started with; the total changes with --resume RUN --steps N, another world or name needs a new run); the edit is not applied, not even its other changes",
                src.origin,
                fixed.join(", ")
            ));
        }
        self.config_version += 1;
        self.agent.set_params(newer.learning());
        self.task = newer;
        self.config_text = text.clone();
        self.events.push_back(RunEvent::ConfigApplied {
            step: self.step,
            version: self.config_version,
            changes: changes.iter().map(|c| c.to_string()).collect(),
            text,
            while_stopped,
        });
    }

    pub(super) fn reject(&mut self, why: String) {
        self.config_rejected += 1;
        self.events.push_back(RunEvent::ConfigRejected {
            step: self.step,
            version: self.config_version,
            why,
        });
    }
}
/// A tone and an optional second one: (hz, ms).
pub(super) type Tune = ((u16, u16), Option<(u16, u16)>);

/// `line:column` (1-based) of the first character where `new` differs from `old`: where a
/// rejected edit that parsed but changed the layout is to be looked for.
fn first_difference(old: &str, new: &str) -> String {
    let at = old
        .char_indices()
        .zip(new.chars())
        .find(|((_, a), b)| a != b)
        .map_or(old.len().min(new.len()), |((i, _), _)| i);
    let before = &new[..at.min(new.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    format!("{line}:{column}")
}

/// Sensor values the task reads.
pub(super) fn sensors(obs: &Observation) -> Sensors {
    Sensors {
        left_bumper: obs.left_bumper,
        right_bumper: obs.right_bumper,
        sonar_cm: obs.sonar_cm,
    }
}

#[cfg(test)]
mod diff_tests {
    #[test]
    fn the_first_difference_is_named_by_line_and_column() {
        assert_eq!(
            super::first_difference("a = 1\nb = 2\n", "a = 1\nb = 3\n"),
            "2:5"
        );
        assert_eq!(super::first_difference("a\n", "a\nc = 1\n"), "2:1");
        assert_eq!(super::first_difference("é = 1\n", "é = 2\n"), "1:5");
    }
}
