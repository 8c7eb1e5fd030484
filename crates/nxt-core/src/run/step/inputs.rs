//! The machine's inputs: what the driver saw, fed back after each action or timeout.

use std::time::Duration;

use super::transitions::sensors;
use super::{
    Action, BrickFault, LostAt, Misuse, MotorsOffError, Outcome, Phase, ReconnectError, RunEvent,
    StepMachine, PAUSE_TICK,
};
use crate::run::controls::Control;
use crate::run::types::ExitReason;
use nxt_common::observation::Observation;

impl StepMachine {
    /// What came of the last [`Action`], seen at `now` (when it finished). An outcome the
    /// current phase is not waiting for is refused with a [`Misuse`], and the machine is
    /// left as it was.
    pub fn handle(&mut self, now: Duration, outcome: Outcome) -> Result<(), Misuse> {
        match outcome {
            Outcome::Drive { started, reading } => self.handle_driven(started, now, reading),
            Outcome::ReadBattery { started, mv } => self.handle_battery(started, now, mv),
            Outcome::ObserveStep {
                started,
                brick_gap,
                obs,
            } => {
                self.handle_brick_gap(brick_gap);
                self.handle_observation(started, now, obs)
            }
            Outcome::Observe { started, obs } => self.handle_fresh_observation(started, now, obs),
            Outcome::KeepAlive(res) => self.handle_keep_alive(res),
            Outcome::Tone(res) => self.handle_tone(res),
            Outcome::StopMotors(res) => self.handle_motors_off(res),
            Outcome::CheckConfig(text) => self.handle_config(text),
            Outcome::ReadControls(control) => self.handle_control(control),
            Outcome::Idle => self.handle_idle(),
            Outcome::Disconnect => self.handle_disconnected(now),
            Outcome::Reconnect(res) => self.handle_reconnect(now, res),
            Outcome::Choose(action) => self.handle_chosen(action),
        }
    }

    /// `outcome` is not what the current phase waits for.
    fn misuse(&self, outcome: &'static str) -> Result<(), Misuse> {
        Err(Misuse {
            phase: self.phase.name(),
            outcome,
        })
    }

    /// Where the robot really is now, `[x_cm, y_cm, heading_rad]`, when the link's back-end
    /// knows it (the virtual brick's world), else `None`. A step that closes reports the pose
    /// last seen, so the driver says it before each [`StepMachine::handle`] and
    /// [`StepMachine::handle_timeout`]: the pose after the action's exchanges, which no
    /// handling changes.
    pub fn see_true_pose(&mut self, pose: Option<[f64; 3]>) {
        self.pose = pose;
    }

    /// The driver slept until [`StepMachine::poll_timeout`]; `now` is its clock after the
    /// sleep. Not compared with the deadline: a clock may keep coarser time than a
    /// `Duration` (the virtual clock counts whole microseconds), and the old loop, whose
    /// timing the recorded fixtures hold, went on after the sleep whatever the clock said.
    pub fn handle_timeout(&mut self, now: Duration) {
        if self.timer.take().is_none() {
            return;
        }
        match self.phase.clone() {
            Phase::WaitBegin(f) => self.ask(Phase::Observing(f), Action::ObserveStep),
            Phase::WaitEnd(f, obs, done, slack) => self.close_step(now, f, &obs, done, slack),
            Phase::Lost(l, LostAt::Wait) => {
                let a = Action::Reconnect {
                    attempt: l.attempt,
                    seed: self.set.seed.wrapping_add(self.step),
                };
                self.ask(Phase::Lost(l, LostAt::Open), a);
            }
            _ => {}
        }
    }

    /// The drive command went out between `t0` and `t1` (or failed), with the reading of
    /// every sensor behind it when the plan gives one. That reading closes the step before
    /// (its s′ and the end of its reward window) and starts this one; the boundary work
    /// then runs behind the drive.
    fn handle_driven(
        &mut self,
        t0: Duration,
        t1: Duration,
        res: Result<Option<Observation>, BrickFault>,
    ) -> Result<(), Misuse> {
        let Phase::Driving(mut f) = self.phase else {
            return self.misuse("Drive");
        };
        let reading = match res {
            Ok(r) => r,
            Err(e) => {
                if let Some(c) = self.closing.take() {
                    // The step before is complete: it closes on its observation.
                    let _ = self.record(c, None);
                }
                self.step_failed(e);
                return Ok(());
            }
        };
        f.started = t0;
        f.drive_time = t1.saturating_sub(t0);
        // The first read and the drive cross the same link, so their one-way delays cancel:
        // the gap between their sends is the gap between the read's latch and the drive.
        f.gap = self.decided_from.map(|b| t0.saturating_sub(b));
        f.end = self.schedule.end(f.period);
        // An agent outside chose this action from the step before's s′: that step closed on
        // its observation, and so does this one.
        let reading = reading.filter(|_| !self.external);
        self.sensing = reading.is_some();
        let closing = self.closing.take();
        let before = closing.as_ref().map(|c| c.f.a);
        let closed = closing.map(|c| self.record(c, reading.as_ref()));
        if let Some(e) = &reading {
            let prev = before.unwrap_or_else(|| self.task.rest_action());
            f.sensed = Some(self.task.state(&sensors(e), prev));
            self.tacho = (e.left_tacho, e.right_tacho);
        }
        match closed {
            Some(tune) => {
                self.driven = Some((f, t1));
                self.tune_or_boundary(tune);
            }
            None => self.after_drive(f, t1),
        }
        Ok(())
    }

    /// The action the agent outside chose for [`Action::Choose`]; `None` (it stopped, or
    /// named no action of the task) ends the run the way a stop key does.
    fn handle_chosen(&mut self, action: Option<usize>) -> Result<(), Misuse> {
        if !matches!(self.phase, Phase::Choosing) {
            return self.misuse("Choose");
        }
        match action.filter(|&a| a < self.task.n_actions()) {
            Some(a) => self.drive(a),
            None => self.exit(ExitReason::Stopped),
        }
        Ok(())
    }

    /// What a step's exchange gave, or `None` once its error has failed the step.
    fn step_value<T>(&mut self, res: Result<T, BrickFault>) -> Option<T> {
        res.map_err(|e| self.step_failed(e)).ok()
    }

    /// The battery was read between `t0` and `t1` during a step (or the read failed, which
    /// fails the step like any other exchange).
    fn handle_battery(
        &mut self,
        t0: Duration,
        t1: Duration,
        res: Result<u16, BrickFault>,
    ) -> Result<(), Misuse> {
        let Phase::ReadingBattery(f) = self.phase else {
            return self.misuse("ReadBattery");
        };
        let Some(mv) = self.step_value(res) else {
            return Ok(());
        };
        let note = self.health.battery_read(t0, t1, mv);
        self.battery_event(note);
        self.timer = Some(self.schedule.begin_at(f.period));
        self.phase = Phase::WaitBegin(f);
        Ok(())
    }

    /// The battery reading the brick's set-up took at `now` (`None`: it failed); call before
    /// [`StepMachine::start`].
    pub fn handle_setup_battery(&mut self, now: Duration, mv: Option<u16>) {
        if let Some(note) = self.health.at_setup(now, mv) {
            self.battery_event(note);
        }
    }

    /// The brick's own measurement of the current step's sense-to-act gap (the virtual brick
    /// knows it on its clock), read after the step's drive reached it; it replaces the
    /// host's estimate.
    fn handle_brick_gap(&mut self, gap: Option<Duration>) {
        if self.decided_fresh {
            return;
        }
        if let (Phase::Observing(f), Some(g)) = (&mut self.phase, gap) {
            f.gap = Some(g);
        }
    }

    /// The observation taken between `t0` and `done` (or failed).
    fn handle_observation(
        &mut self,
        t0: Duration,
        done: Duration,
        res: Result<Observation, BrickFault>,
    ) -> Result<(), Misuse> {
        let Phase::Observing(mut f) = self.phase else {
            return self.misuse("ObserveStep");
        };
        f.began = t0;
        // The next action is chosen from this observation, which began at `f.began`.
        self.decided_from = Some(f.began);
        self.decided_fresh = false;
        let Some(obs) = self.step_value(res) else {
            return Ok(());
        };
        self.schedule
            .note_step_observe(done.saturating_sub(f.began), f.period);
        // Headroom: the part of the period not spent talking to the brick.
        let slack = f.period.saturating_sub(f.drive_time + obs.elapsed);
        self.timer = Some(f.end);
        self.phase = Phase::WaitEnd(f, obs, done, slack);
        Ok(())
    }

    /// A whole observation taken between `t0` and `t1` (after a pause or a reconnection).
    fn handle_fresh_observation(
        &mut self,
        t0: Duration,
        t1: Duration,
        res: Result<Observation, BrickFault>,
    ) -> Result<(), Misuse> {
        match (self.phase.clone(), res) {
            (Phase::PauseObserve, res) => {
                match res {
                    Ok(obs) => self.fresh(t0, t1, &obs),
                    Err(e) => tracing::warn!("cannot read the sensors after the pause: {e}"),
                }
                self.ask(Phase::ReadControls, Action::ReadControls);
            }
            (Phase::Lost(l, LostAt::Observe), Ok(obs)) => {
                self.fresh(t0, t1, &obs);
                self.reconnects += 1;
                let detail = format!("attempt {} after: {}", l.attempt, l.err);
                self.events.push_back(RunEvent::Reconnected {
                    step: self.step,
                    detail,
                });
                self.phase = Phase::Ready;
            }
            (Phase::Lost(mut l, LostAt::Observe), Err(e)) => {
                l.last = e.to_string();
                self.ask(Phase::Lost(l, LostAt::Disconnect), Action::Disconnect);
            }
            _ => return self.misuse("Observe"),
        }
        Ok(())
    }

    /// The keep-alive (if it was due) went out, or failed.
    fn handle_keep_alive(&mut self, res: Result<(), BrickFault>) -> Result<(), Misuse> {
        match self.phase {
            Phase::KeepAlive => {
                if let Err(e) = res {
                    tracing::warn!("keep-alive failed: {e}");
                }
                self.ask(Phase::CheckConfig, Action::CheckConfig);
            }
            Phase::PauseKeepAlive => {
                if let Err(e) = res {
                    tracing::warn!("keep-alive failed while paused: {e}");
                }
                self.ask(Phase::PauseControls, Action::ReadControls);
            }
            _ => return self.misuse("KeepAlive"),
        }
        Ok(())
    }

    /// A tone was played, or failed (the rest of the tune is then skipped).
    fn handle_tone(&mut self, res: Result<(), BrickFault>) -> Result<(), Misuse> {
        let Phase::Tone(then) = self.phase else {
            return self.misuse("Tone");
        };
        match (res, then) {
            (Ok(()), Some((hz, ms))) => self.ask(Phase::Tone(None), Action::Tone { hz, ms }),
            (Ok(()), None) => self.boundary(),
            (Err(e), _) => {
                tracing::debug!("tone failed: {e}");
                self.boundary();
            }
        }
        Ok(())
    }

    /// The motors-off command reached the brick, or why not.
    fn handle_motors_off(&mut self, res: Result<(), MotorsOffError>) -> Result<(), Misuse> {
        match self.phase.clone() {
            Phase::Pausing => {
                if let Err(e) = res {
                    tracing::warn!("cannot stop the motors for the pause: {e}");
                }
                self.events.push_back(RunEvent::Paused { step: self.step });
                self.ask(Phase::PauseIdle, Action::Idle(PAUSE_TICK));
            }
            Phase::Lost(l, LostAt::StopMotors) => {
                if self.set.reconnect.tries == 0 {
                    // Keep the dead link: the exit path still tries the motors-off command on it.
                    let why = format!("{} (reconnecting is off: --reconnect-tries 0)", l.err);
                    self.exit(ExitReason::LinkLost(why));
                    return Ok(());
                }
                self.ask(Phase::Lost(l, LostAt::Disconnect), Action::Disconnect);
            }
            Phase::Exiting(reason) => {
                // The words the person sees (Display), not the type's variant names.
                let detail = match &res {
                    Ok(()) => format!("{reason}; motors commanded off"),
                    Err(e) => format!("{reason}; motors-off command failed ({e}): the brick's safety tacho limit stops them"),
                };
                if let Err(e) = &res {
                    tracing::warn!("could not command the motors off: {e}; the brick's safety tacho limit stops them within about a second");
                }
                self.events.push_back(RunEvent::Exit {
                    step: self.step,
                    reason: reason.clone(),
                    detail,
                });
                self.phase = Phase::Done(reason);
            }
            _ => return self.misuse("StopMotors"),
        }
        Ok(())
    }

    /// The config file's new text, if it changed since last asked.
    fn handle_config(&mut self, text: Option<String>) -> Result<(), Misuse> {
        if !matches!(self.phase, Phase::CheckConfig) {
            return self.misuse("CheckConfig");
        }
        if let Some(text) = text {
            self.apply_config(text, false);
        }
        self.ask(Phase::ReadControls, Action::ReadControls);
        Ok(())
    }

    /// The control read (`None`: nothing pending).
    fn handle_control(&mut self, control: Option<Control>) -> Result<(), Misuse> {
        let paused = match self.phase {
            Phase::ReadControls => false,
            Phase::PauseControls => true,
            _ => return self.misuse("ReadControls"),
        };
        match (control, paused) {
            (Some(Control::SaveAndStop), _) => self.exit(ExitReason::SaveAndStop),
            (Some(Control::Stop), _) => self.exit(ExitReason::Stopped),
            (Some(Control::ToggleExploit), false) => {
                self.toggle_exploit();
                self.ask(Phase::ReadControls, Action::ReadControls);
            }
            (Some(Control::ToggleExploit), true) => {
                self.toggle_exploit();
                self.ask(Phase::PauseIdle, Action::Idle(PAUSE_TICK));
            }
            (Some(Control::TogglePause), false) => self.ask(Phase::Pausing, Action::StopMotors),
            (Some(Control::TogglePause), true) => {
                self.events.push_back(RunEvent::Resumed { step: self.step });
                self.ask(Phase::PauseObserve, Action::Observe);
            }
            (None, false) => self.boundary_end(),
            (None, true) => self.ask(Phase::PauseIdle, Action::Idle(PAUSE_TICK)),
        }
        Ok(())
    }

    /// An idle turn of the pause is over.
    fn handle_idle(&mut self) -> Result<(), Misuse> {
        if !matches!(self.phase, Phase::PauseIdle) {
            return self.misuse("Idle");
        }
        self.ask(Phase::PauseKeepAlive, Action::KeepAlive);
        Ok(())
    }

    /// The lost link was dropped at `now`.
    fn handle_disconnected(&mut self, now: Duration) -> Result<(), Misuse> {
        let Phase::Lost(l, LostAt::Disconnect) = self.phase.clone() else {
            return self.misuse("Disconnect");
        };
        self.next_attempt(now, l);
        Ok(())
    }

    /// Reopening finished at `now`: the new link is in place (`Ok`) or not.
    fn handle_reconnect(
        &mut self,
        now: Duration,
        res: Result<(), ReconnectError>,
    ) -> Result<(), Misuse> {
        let Phase::Lost(mut l, LostAt::Open) = self.phase.clone() else {
            return self.misuse("Reconnect");
        };
        let tries = self.set.reconnect.tries;
        match res {
            Ok(()) => self.ask(Phase::Lost(l, LostAt::Observe), Action::Observe),
            Err(e @ ReconnectError::Open(_)) => {
                tracing::warn!("reconnect {}/{tries} failed: {e}", l.attempt);
                l.last = e.to_string();
                self.next_attempt(now, l);
            }
            Err(ReconnectError::Setup(e)) => {
                tracing::warn!("reconnect {}/{tries}: set-up failed: {e}", l.attempt);
                l.last = e.to_string();
                self.next_attempt(now, l);
            }
        }
        Ok(())
    }

    /// Stop at this boundary, as `q` would (an after-step hook said so).
    pub fn request_stop(&mut self) {
        if !self.is_leaving() {
            self.exit(ExitReason::Stopped);
        }
    }

    /// A subscriber could not record the step just reported: the run stops, and that step
    /// does not count.
    pub fn handle_output_error(&mut self, why: &dyn std::error::Error) {
        if let Some(k) = self.uncommitted.take() {
            self.step = k;
        }
        self.events.clear();
        if !self.is_leaving() {
            self.exit(ExitReason::OutputFailed(why.to_string()));
        }
    }

    /// The watched config file's text differs from the checkpoint's (it was edited while the
    /// run was stopped): apply it before the first step, as a live edit would be. Call before
    /// the first [`StepMachine::poll_action`].
    pub fn apply_edit_made_while_stopped(&mut self, text: String) {
        self.apply_config(text, true);
    }

    /// Make the agent's pending work final (the end of the run, before saving it).
    pub fn flush_agent(&mut self) {
        self.agent.flush();
    }
}
