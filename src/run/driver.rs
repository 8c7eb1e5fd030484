//! The thin driver around the [`StepMachine`]: it sleeps on the run's clock until the
//! machine's timeout, carries out each [`Action`] on the [`Brick`] (or the config watcher,
//! the controls, the connector), feeds its [`Outcome`] back through [`StepMachine::handle`],
//! and hands every [`RunEvent`] to the subscribers: the run directory ([`Recorder`]), the
//! terminal ([`Console`]) and any [`RunObserver`] the caller adds. The motors are commanded off on every way out, a panic
//! included ([`Motors`]).
//!
//! With `--speed max` on a sim or replay link the loop and the link share a
//! [`crate::clock::VirtualClock`]: the same code runs, sleeping jumps.

use super::console::Console;
use super::controls::{Control, Controls};
use super::events::RunEvent;
use super::observer::{ObserverError, RunObserver};
use super::recorder::{Recorder, RunTimes};
use super::step::{Action, BrickFault, MotorsOffError, Outcome, ReconnectError, StepMachine};
use super::types::{with_causes, RunError, RunSummary};
use super::watch::ConfigFeed;
use crate::brick::{Brick, BrickError, BrickOptions};
use crate::clock::SharedClock;
use crate::link::{Connector, Link, LinkError, LinkKind, LinkSelector, RecordingLink};
use crate::pipeline::{PipelineMode, PlanChoice, Target};
use crate::trace::{RecordedChanges, TraceEvent, TraceWriter};

/// What a test (or another caller) may do at step boundaries.
#[derive(Default)]
pub struct Hooks<'a> {
    /// Called after each step is recorded, with the step index just completed and the link
    /// (e.g. to reach the virtual brick). Return `false` to stop the run (as `q` would).
    #[allow(clippy::type_complexity)]
    pub after_step: Option<Box<dyn FnMut(u64, &mut dyn Link) -> bool + 'a>>,
    /// Called once on the way out, after the motors were commanded off and before outputs are
    /// written, with the link if it still exists.
    #[allow(clippy::type_complexity)]
    pub at_exit: Option<Box<dyn FnMut(&mut dyn Link) + 'a>>,
    /// The agent outside the loop (the Python environment): given, it chooses every step's
    /// action at the step's boundary instead of the run's agent, and the time it takes is
    /// the step's (its sense-to-act gap, an overrun when it is late). Return `None` to stop
    /// the run. See [`StepMachine::with_external_policy`].
    #[allow(clippy::type_complexity)]
    pub choose: Option<Box<dyn FnMut(&Choice) -> Option<usize> + 'a>>,
}

/// What an agent outside the loop chooses the next action from ([`Hooks::choose`]).
#[derive(Debug, Clone)]
pub struct Choice {
    /// The step the action is for (0-based).
    pub step: u64,
    /// The task's state.
    pub state: usize,
    /// The reading the state was read from.
    pub obs: Option<crate::brick::Observation>,
    /// The robot's true pose, on a sim link: x, y (cm), heading (rad).
    pub pose: Option<[f64; 3]>,
    /// The last battery reading, mV.
    pub battery_mv: Option<u16>,
}

impl std::fmt::Debug for Hooks<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Hooks").finish_non_exhaustive()
    }
}

/// Subscribers added to a run besides its files and the terminal (a live dashboard, a test):
/// each sees every event after the run directory and the terminal did.
pub type Observers<'a> = Vec<Box<dyn RunObserver + 'a>>;

/// Open (or reopen) the connector's link, wrapped in the recorder when there is a trace.
pub(super) fn open_link(
    connector: &mut dyn Connector,
    port: &LinkSelector,
    clock: &SharedClock,
    seed: u64,
    trace: Option<&TraceWriter>,
) -> Result<Box<dyn Link>, RunError> {
    let link = connector.open(seed).map_err(|source| RunError::Open {
        port: port.to_string(),
        source,
    })?;
    Ok(match trace {
        Some(w) => Box::new(RecordingLink::new(link, w.clone(), clock.clone())),
        None => link,
    })
}

/// A brick on `link` with the robot's port assignment (`configs/robot.toml`).
pub(super) fn new_brick(link: Box<dyn Link>, clock: &SharedClock) -> Result<Brick, RunError> {
    let ports = nxt_sim::robot::RobotConfig::load_default().map(|r| r.ports)?;
    Ok(Brick::new(
        link,
        clock.clone(),
        ports,
        BrickOptions::default(),
    ))
}

/// The brick, with motors commanded off when it is dropped on any path (panic included).
pub(super) struct Motors {
    brick: Option<Brick>,
}

impl Motors {
    fn get(&mut self) -> Result<&mut Brick, BrickError> {
        self.brick
            .as_mut()
            .ok_or_else(|| BrickError::Link(LinkError::Disconnected("no link open".into())))
    }

    /// Command the motors off; `Err` with the reason when that could not reach the brick.
    fn off(&mut self) -> Result<(), MotorsOffError> {
        match self.brick.as_mut() {
            Some(b) => Ok(b.stop().map_err(BrickFault::from)?),
            None => Err(MotorsOffError::NoLink),
        }
    }
}

impl Drop for Motors {
    fn drop(&mut self) {
        if let Some(b) = self.brick.as_mut() {
            let _ = b.stop();
        }
    }
}

/// The I/O side of a run.
pub(super) struct Driver<'h> {
    pub(super) machine: StepMachine,
    /// Declared before the recorder: dropped first, so the closing motors-off command is
    /// recorded while the trace is still open.
    motors: Motors,
    connector: Box<dyn Connector>,
    port: LinkSelector,
    clock: SharedClock,
    trace: Option<TraceWriter>,
    /// Where config edits come from: the watched file, or a replay's recorded edits.
    config_feed: Option<Box<dyn ConfigFeed + 'h>>,
    /// A replay's recorded changes, read here for their exploit toggles (the edits are the
    /// feed's), made again at their steps.
    recorded: Option<RecordedChanges>,
    controls: Controls,
    hooks: Hooks<'h>,
    recorder: Recorder,
    console: Console,
    observers: Observers<'h>,
    /// What the observation plan is decided from, and what was decided.
    plan_request: PlanRequest,
    plan: Option<PlanChoice>,
}

/// What the run asks of the observation plan ([`crate::pipeline::decide`]'s inputs known
/// before the brick answers).
pub(super) struct PlanRequest {
    /// `--pipeline`.
    pub mode: PipelineMode,
    /// A sim link told to drop back-to-back replies.
    pub drops_back_to_back: bool,
    /// A sim link with Bluetooth timing.
    pub sim_bluetooth: bool,
}

/// What [`Driver::new`] is built from.
pub(super) struct DriverParts<'h> {
    pub machine: StepMachine,
    pub brick: Brick,
    pub connector: Box<dyn Connector>,
    pub port: LinkSelector,
    pub clock: SharedClock,
    pub trace: Option<TraceWriter>,
    pub config_feed: Option<Box<dyn ConfigFeed + 'h>>,
    pub recorded: Option<RecordedChanges>,
    pub controls: Controls,
    pub hooks: Hooks<'h>,
    pub recorder: Recorder,
    pub console: Console,
    pub observers: Observers<'h>,
    pub plan_request: PlanRequest,
}

impl<'h> Driver<'h> {
    pub(super) fn new(p: DriverParts<'h>) -> Self {
        Self {
            machine: p.machine,
            motors: Motors {
                brick: Some(p.brick),
            },
            connector: p.connector,
            port: p.port,
            clock: p.clock,
            trace: p.trace,
            config_feed: p.config_feed,
            recorded: p.recorded,
            controls: p.controls,
            hooks: p.hooks,
            recorder: p.recorder,
            console: p.console,
            observers: p.observers,
            plan_request: p.plan_request,
            plan: None,
        }
    }

    /// Battery check, sensor modes and sonar warm-up (brick.setup), the first observation.
    pub(super) fn set_up(&mut self) -> Result<Option<u16>, RunError> {
        let brick = self.motors.get()?;
        let info = brick.setup()?;
        let choice = plan_for(&self.plan_request, brick, &info.device.bt_address);
        brick.set_pipeline(choice.pipelined);
        if !choice.pipelined && brick.link_mut().kind() == LinkKind::Bluetooth {
            // Over Bluetooth three round trips triple the sense-to-act gap: worth a warning.
            tracing::warn!("observation plan: three round trips ({})", choice.reason);
        } else {
            tracing::info!("observation plan: {}", plan_detail(&choice));
        }
        if let Some(w) = &self.trace {
            if let Err(e) = w.event(self.machine.step(), TraceEvent::Plan, &plan_detail(&choice)) {
                tracing::warn!("cannot record the observation plan: {e}");
            }
        }
        self.plan = Some(choice);
        let brick = self.motors.get()?;
        // A low reading is warned about by the machine's health check, like any later one.
        let battery = brick
            .battery_mv()
            .map_err(|e| tracing::warn!("cannot read the battery level: {e}"))
            .ok();
        self.machine.handle_setup_battery(self.clock.now(), battery);
        let t0 = self.clock.now();
        let obs = brick.observe()?;
        self.machine.start(t0, self.clock.now(), &obs);
        if self.controls.has_keyboard() {
            self.console
                .message("keys: space pause/resume, e exploit on/off, s save and stop, q stop");
        }
        Ok(battery)
    }

    /// The steps, until the machine is done. Every way out is an exit reason, so the caller
    /// always saves.
    pub(super) fn run(&mut self) {
        let mut stuck = false;
        loop {
            self.deliver_events();
            if self.machine.is_done() {
                return;
            }
            if let Some(a) = self.machine.poll_action() {
                stuck = false;
                self.perform(a);
            } else if let Some(t) = self.machine.poll_timeout() {
                stuck = false;
                self.clock.sleep_until(t);
                self.timeout_now();
            } else if stuck {
                return;
            } else {
                // Neither work nor a deadline (a bug): stop the run the safe way.
                tracing::error!("the run loop has nothing to do and is not done; stopping");
                stuck = true;
                self.machine.request_stop();
            }
        }
    }

    /// One turn of [`Driver::run`] for a run that shares its agent: the actions up to the
    /// machine's next wait or the start of its way out. Continue with [`Driver::wake_at`] a
    /// [`SliceEnd::Wait`]'s deadline.
    pub(super) fn slice(&mut self) -> SliceEnd {
        let mut stuck = false;
        loop {
            self.deliver_events();
            if self.machine.is_done() {
                return SliceEnd::Done;
            }
            if let Some(a) = self.machine.poll_action() {
                if self.machine.is_leaving() {
                    return SliceEnd::Leaving(a);
                }
                stuck = false;
                self.perform(a);
            } else if let Some(t) = self.machine.poll_timeout() {
                return SliceEnd::Wait(t);
            } else if stuck {
                return SliceEnd::Done;
            } else {
                tracing::error!("the run loop has nothing to do and is not done; stopping");
                stuck = true;
                self.machine.request_stop();
            }
        }
    }

    /// The way out of a shared run, from the first action that [`Driver::slice`] left to
    /// its caller: outside any turn, since it needs no agent.
    pub(super) fn run_out(&mut self, first: Action) {
        let mut next = Some(first);
        loop {
            if let Some(a) = next.take() {
                self.perform(a);
            }
            match self.slice() {
                SliceEnd::Wait(t) => self.wake_at(t),
                SliceEnd::Leaving(a) => next = Some(a),
                SliceEnd::Done => return,
            }
        }
    }

    /// Sleep until `t` on the run's clock and tell the machine (after a [`Driver::slice`]).
    pub(super) fn wake_at(&mut self, t: std::time::Duration) {
        self.clock.sleep_until(t);
        self.timeout_now();
    }

    /// Tell the machine its timer ran out, and where the robot is.
    fn timeout_now(&mut self) {
        let pose = self.true_pose();
        self.machine.see_true_pose(pose);
        self.machine.handle_timeout(self.clock.now());
    }

    /// Now on the run's clock.
    pub(super) fn now(&self) -> std::time::Duration {
        self.clock.now()
    }

    /// Sleep until `t` on the run's clock, telling the machine nothing.
    pub(super) fn sleep_until(&self, t: std::time::Duration) {
        self.clock.sleep_until(t);
    }

    /// Record an event in the trace, if there is one (a failure is only logged: the trace's
    /// own writes report it at the next step).
    pub(super) fn trace_event(&self, kind: TraceEvent, detail: &str) {
        if let Some(w) = &self.trace {
            if let Err(e) = w.event(self.machine.step(), kind.clone(), detail) {
                tracing::warn!("cannot record a {kind} event: {e}");
            }
        }
    }

    /// Where the robot really is, when the link knows (the virtual brick's world); `None`
    /// without a brick or on hardware.
    fn true_pose(&mut self) -> Option<[f64; 3]> {
        let connector = &self.connector;
        self.motors
            .brick
            .as_mut()
            .and_then(|b| connector.true_pose(b.link_mut()))
    }

    pub(super) fn deliver_events(&mut self) {
        while let Some(ev) = self.machine.poll_event() {
            if let Err(why) = self.notify(&ev) {
                self.machine.handle_output_error(&why);
                continue;
            }
            if let RunEvent::Boundary { step } = ev {
                if let (Some(h), Some(b)) =
                    (self.hooks.after_step.as_mut(), self.motors.brick.as_mut())
                {
                    if !h(step, b.link_mut()) {
                        self.machine.request_stop();
                    }
                }
            }
        }
    }

    /// Every subscriber in order; the first that fails stops the event there.
    fn notify(&mut self, ev: &RunEvent) -> Result<(), ObserverError> {
        let m = self.machine.view();
        self.recorder.on_event(ev, m)?;
        self.console.on_event(ev, m)?;
        for o in &mut self.observers {
            o.on_event(ev, m)?;
        }
        Ok(())
    }

    /// Carry out `action` and hand its outcome to the machine.
    pub(super) fn perform(&mut self, action: Action) {
        let outcome = self.carry_out(action);
        let now = self.clock.now();
        let pose = self.true_pose();
        self.machine.see_true_pose(pose);
        if let Err(e) = self.machine.handle(now, outcome) {
            // The outcome of the action the machine just asked for cannot be refused: a bug.
            // Stop the run the safe way rather than go on with the machine out of step.
            tracing::error!("{e}; stopping");
            self.machine.request_stop();
        }
    }

    /// Do what `action` says on the brick (or the config watcher, the controls, the
    /// connector, the outside agent) and say what came of it.
    fn carry_out(&mut self, action: Action) -> Outcome {
        let started = self.clock.now();
        match action {
            Action::Drive { left, right } => Outcome::Drive {
                started,
                reading: fault(
                    self.motors
                        .get()
                        .and_then(|b| b.drive_and_sense(left, right)),
                ),
            },
            Action::ReadBattery => Outcome::ReadBattery {
                started,
                mv: fault(self.motors.get().and_then(Brick::battery_mv)),
            },
            Action::ObserveStep => {
                let obs = fault(self.motors.get().and_then(Brick::observe));
                let connector = &self.connector;
                let brick_gap = self
                    .motors
                    .brick
                    .as_mut()
                    .and_then(|b| connector.sense_to_act(b.link_mut()));
                Outcome::ObserveStep {
                    started,
                    brick_gap,
                    obs,
                }
            }
            Action::Observe => Outcome::Observe {
                started,
                obs: fault(self.motors.get().and_then(Brick::observe)),
            },
            Action::KeepAlive => {
                Outcome::KeepAlive(fault(self.motors.get().and_then(Brick::keep_alive_if_due)))
            }
            Action::Tone { hz, ms } => {
                Outcome::Tone(fault(self.motors.get().and_then(|b| b.play_tone(hz, ms))))
            }
            Action::StopMotors => Outcome::StopMotors(self.motors.off()),
            Action::CheckConfig => {
                let step = self.machine.step();
                let text = self.config_feed.as_mut().and_then(|f| f.edit_before(step));
                Outcome::CheckConfig(text)
            }
            Action::ReadControls => {
                let step = self.machine.step();
                // A replay's recorded toggles come at their steps, not by arrival.
                let recorded = &mut self.recorded;
                let c = self.controls.poll().or_else(|| {
                    let r = recorded.as_mut()?;
                    r.exploit_toggle_at(step).then_some(Control::ToggleExploit)
                });
                Outcome::ReadControls(c)
            }
            Action::Idle(d) => {
                std::thread::sleep(d);
                let now = self.clock.now();
                self.clock.sleep_until(now + d);
                Outcome::Idle
            }
            Action::Disconnect => {
                self.motors.brick = None;
                Outcome::Disconnect
            }
            Action::Reconnect { seed, .. } => Outcome::Reconnect(self.reopen(seed)),
            Action::Choose { step, state } => {
                let pose = self.true_pose();
                let m = &self.machine;
                let c = Choice {
                    step,
                    state,
                    obs: m.last_observation().copied(),
                    pose,
                    battery_mv: m.health().last_mv(),
                };
                let a = match self.hooks.choose.as_mut() {
                    Some(choose) => choose(&c),
                    None => {
                        tracing::error!("the run asks an outside agent, but none was given");
                        None
                    }
                };
                Outcome::Choose(a)
            }
        }
    }

    /// Open the link again through the connector and set the brick up.
    fn reopen(&mut self, seed: u64) -> Result<(), ReconnectError> {
        let mut brick = open_link(
            &mut *self.connector,
            &self.port,
            &self.clock,
            seed,
            self.trace.as_ref(),
        )
        .and_then(|l| new_brick(l, &self.clock))
        .map_err(|e| ReconnectError::Open(with_causes(&e)))?;
        brick.setup().map_err(|e| ReconnectError::Setup(e.into()))?;
        self.motors.brick = Some(brick);
        Ok(())
    }

    /// The way out after the machine is done: the exit hook, the agent's last work, the
    /// outputs, the summary to every subscriber.
    pub(super) fn finish(
        mut self,
        battery_mv: Option<u16>,
        started_utc: String,
        wall: std::time::Instant,
    ) -> Result<RunSummary, RunError> {
        if let Some(h) = self.hooks.at_exit.as_mut() {
            if let Some(b) = self.motors.brick.as_mut() {
                h(b.link_mut());
            }
        }
        self.machine.flush_agent();
        let exit = self
            .machine
            .exit_reason()
            .cloned()
            .unwrap_or(super::types::ExitReason::Stopped);
        let times = RunTimes {
            battery_mv,
            plan: self.plan.clone(),
            started_utc,
            wall,
            clock: self.clock.now(),
        };
        let summary = self.recorder.finish(self.machine.view(), exit, times)?;
        self.console.on_finish(&summary);
        for o in &mut self.observers {
            o.on_finish(&summary);
        }
        Ok(summary)
    }
}

/// Where a [`Driver::slice`] stopped.
pub(super) enum SliceEnd {
    /// At a wait until this time on the run's clock.
    Wait(std::time::Duration),
    /// At the first action of the way out (stopping the motors), not yet carried out: it
    /// and what follows need no agent, so a shared run does them after leaving its seat,
    /// and the motors-off command's link time holds no other brick's turn.
    Leaving(Action),
    /// The machine is done.
    Done,
}

/// The plan for a brick that was just set up (its address is the probe store's key).
fn plan_for(req: &PlanRequest, brick: &mut Brick, bt_address: &str) -> PlanChoice {
    let link = brick.link_mut();
    let kind = link.kind();
    let target = match kind {
        LinkKind::Replay => Target::Replay {
            recorded_pipelined: link.can_pipeline(),
        },
        _ => Target::Sim {
            drops_back_to_back: req.drops_back_to_back,
            bluetooth_timing: req.sim_bluetooth,
        },
    };
    crate::pipeline::choose(req.mode, kind, bt_address, target)
}

/// The trace's `plan` event detail: which plan, then why.
fn plan_detail(c: &PlanChoice) -> String {
    let plan = if c.pipelined {
        "pipelined"
    } else {
        "three-round-trip"
    };
    format!("{plan}: {}", c.reason)
}

/// A brick operation's result as the machine takes it.
fn fault<T>(r: Result<T, BrickError>) -> Result<T, BrickFault> {
    r.map_err(BrickFault::from)
}
