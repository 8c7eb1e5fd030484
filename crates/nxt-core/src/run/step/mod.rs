//! The step state machine: everything the run loop decides, with no I/O and no clock.
//!
//! It owns the task, the agent, the current state and tacho baseline, the exploit flag, the
//! counters and the [`Schedule`]. A driver carries out what it asks for and feeds back what
//! happened, each with the clock time it was seen at:
//!
//! * [`StepMachine::poll_event`]: the next [`RunEvent`] for the subscribers, in order;
//! * [`StepMachine::poll_action`]: the next [`Action`] on the brick (at most one is
//!   outstanding: the machine asks for the next only after the [`Outcome`] of the last one,
//!   the variant of the same name, came back through [`StepMachine::handle`]);
//! * [`StepMachine::poll_timeout`]: when to call [`StepMachine::handle_timeout`] next.
//!
//! An outcome the machine is not waiting for is refused with a [`Misuse`] naming the phase
//! and the outcome. Drain the events before taking the next action: events are queued in
//! the order things happened relative to the actions, and the trace relies on that order.
//!
//! # One step
//! Drive at the boundary; at the schedule's begin time take the observation (one action:
//! every plan sends the sonar's LSWRITE inside it); at the boundary compute s′ and the reward,
//! learn (not in exploit mode), report the step, play the policy tones, then the boundary
//! work: keep-alive, a changed config (applied here or rejected), the keyboard (pause, exploit,
//! stop), a checkpoint every N steps. Every [`HealthSettings::battery_every`] the battery is
//! read right after a drive, in the idle time before the observation begins (so the drive
//! stays on the boundary and the observation on its schedule), and every closed step feeds
//! the stuck-wheel check ([`health`]); a health verdict stops the run at the next boundary.
//! A transient link error stops the motors, drops the link and reopens it with backoff (the
//! failed step is not counted); every way out commands the motors off and ends with
//! [`RunEvent::Exit`].
//!
//! When the drives come back with a reading of every sensor behind them (the pipelined
//! plan), the observation only chooses the next action, and a step closes on the reading
//! behind the next drive: s is where the step's action took effect, s′ where the next one
//! did, and the reward's wheel travel runs between the two, the action's own 250 ms. (From
//! one observation to the next, a step held the previous action's last ~50 ms over
//! Bluetooth: wander-1 learned Table 3.3 on 51 of seeds 1–60 that way, on 59 this way, 58
//! without any delay.) The close, its tones and the boundary work then run behind the drive;
//! a step with no drive after it (the last, or before a stop for health) closes on its
//! observation, and so does one whose reading was lost.

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::Duration;

use super::controls::Control;
use super::events::{RunEvent, StepReport};
use super::schedule::{Lead, Schedule};
use super::timing::{MovingAverage, Timing};
use super::types::{ExitReason, HealthSettings, Mode, Reconnect};
use crate::learn::Agent;
use crate::task::Task;
use nxt_common::observation::Observation;

/// How long one idle turn of a pause lasts.
pub const PAUSE_TICK: Duration = Duration::from_millis(50);

/// What the machine is set up with besides the task and the agent.
#[derive(Debug, Clone)]
pub struct StepSettings {
    /// Learn, or follow a fixed policy.
    pub mode: Mode,
    /// The run's seed (a reopened link is seeded with seed + step).
    pub seed: u64,
    /// Steps already done (a resumed run).
    pub start_step: u64,
    /// Steps to reach.
    pub total: u64,
    /// Config version in force at the start.
    pub config_version: u32,
    /// The watched config file (names edits in messages).
    pub config_path: Option<PathBuf>,
    /// A checkpoint every N steps (0: only at the end).
    pub checkpoint_every: u64,
    /// Play tones on policy changes and when the optimum is reached.
    pub sound: bool,
    /// Lost-link policy.
    pub reconnect: Reconnect,
    /// Battery and stuck-wheel checks.
    pub health: HealthSettings,
    /// The learner every config version is run by, overriding the file's (`--agent`).
    pub agent: Option<crate::learn::AgentKind>,
}

/// Something for the driver to do; hand back the matching [`Outcome`] to
/// [`StepMachine::handle`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Drive the wheels, with a reading of every sensor behind the commands where the plan
    /// allows it (pipelined) → [`Outcome::Drive`].
    Drive {
        /// Left motor power.
        left: i8,
        /// Right motor power.
        right: i8,
    },
    /// Read the battery level → [`Outcome::ReadBattery`].
    ReadBattery,
    /// Take the step's observation → [`Outcome::ObserveStep`].
    ObserveStep,
    /// A whole observation from scratch → [`Outcome::Observe`].
    Observe,
    /// A keep-alive if one is due → [`Outcome::KeepAlive`].
    KeepAlive,
    /// Play a tone → [`Outcome::Tone`].
    Tone {
        /// Frequency.
        hz: u16,
        /// Duration, ms.
        ms: u16,
    },
    /// Command the motors off → [`Outcome::StopMotors`].
    StopMotors,
    /// Look for an edited config → [`Outcome::CheckConfig`].
    CheckConfig,
    /// Read one control (key, signal) → [`Outcome::ReadControls`].
    ReadControls,
    /// Paused: wait this long, in real time as well as on the run's clock (so a virtual clock
    /// does not spin the CPU) → [`Outcome::Idle`].
    Idle(Duration),
    /// Drop the lost link → [`Outcome::Disconnect`].
    Disconnect,
    /// Open the link again and set the brick up → [`Outcome::Reconnect`].
    Reconnect {
        /// 1-based attempt.
        attempt: u32,
        /// Seed for the new link.
        seed: u64,
    },
    /// Ask the agent outside the loop for the next step's action (a machine made
    /// [`StepMachine::with_external_policy`]) → [`Outcome::Choose`].
    Choose {
        /// The step the action is for (0-based).
        step: u64,
        /// The state it is chosen from.
        state: usize,
    },
}

/// What came of an [`Action`], one variant for each (same name), fed to
/// [`StepMachine::handle`] with the clock time the action finished at. `started` is when it
/// began (the clock before its first exchange).
#[derive(Debug)]
pub enum Outcome {
    /// The drive went out (or failed), with the reading behind it when the plan gives one.
    Drive {
        /// When the drive began.
        started: Duration,
        /// The reading behind the drive (`None`: the plan gives none).
        reading: Result<Option<Observation>, BrickFault>,
    },
    /// The battery was read (or the read failed, which fails the step).
    ReadBattery {
        /// When the read began.
        started: Duration,
        /// The level, mV.
        mv: Result<u16, BrickFault>,
    },
    /// The step's observation.
    ObserveStep {
        /// When the observation began.
        started: Duration,
        /// The brick's own measurement of the step's sense-to-act gap, where it has one
        /// (the virtual brick, on its clock): it replaces the host's estimate.
        brick_gap: Option<Duration>,
        /// The observation.
        obs: Result<Observation, BrickFault>,
    },
    /// A whole observation from scratch (after a pause or a reconnection).
    Observe {
        /// When the observation began.
        started: Duration,
        /// The observation.
        obs: Result<Observation, BrickFault>,
    },
    /// The keep-alive went out if it was due, or failed.
    KeepAlive(Result<(), BrickFault>),
    /// The tone was played, or failed (the rest of the tune is then skipped).
    Tone(Result<(), BrickFault>),
    /// The motors-off command reached the brick, or why not.
    StopMotors(Result<(), MotorsOffError>),
    /// The config file's new text, if it changed since last asked.
    CheckConfig(Option<String>),
    /// The control read (`None`: nothing pending).
    ReadControls(Option<Control>),
    /// The idle turn is over.
    Idle,
    /// The lost link was dropped.
    Disconnect,
    /// Reopening finished: the new link is in place (`Ok`) or not.
    Reconnect(Result<(), ReconnectError>),
    /// The action the agent outside chose; `None` (it stopped, or named no action of the
    /// task) ends the run the way a stop key does.
    Choose(Option<usize>),
}

impl Outcome {
    /// The name of the [`Action`] this answers.
    pub fn name(&self) -> &'static str {
        match self {
            Outcome::Drive { .. } => "Drive",
            Outcome::ReadBattery { .. } => "ReadBattery",
            Outcome::ObserveStep { .. } => "ObserveStep",
            Outcome::Observe { .. } => "Observe",
            Outcome::KeepAlive(_) => "KeepAlive",
            Outcome::Tone(_) => "Tone",
            Outcome::StopMotors(_) => "StopMotors",
            Outcome::CheckConfig(_) => "CheckConfig",
            Outcome::ReadControls(_) => "ReadControls",
            Outcome::Idle => "Idle",
            Outcome::Disconnect => "Disconnect",
            Outcome::Reconnect(_) => "Reconnect",
            Outcome::Choose(_) => "Choose",
        }
    }

    /// True when this is the outcome of `action`'s kind.
    pub fn answers(&self, action: &Action) -> bool {
        self.name() == action.name()
    }
}

impl Action {
    /// The variant's name (the matching [`Outcome`] has the same).
    pub fn name(&self) -> &'static str {
        match self {
            Action::Drive { .. } => "Drive",
            Action::ReadBattery => "ReadBattery",
            Action::ObserveStep => "ObserveStep",
            Action::Observe => "Observe",
            Action::KeepAlive => "KeepAlive",
            Action::Tone { .. } => "Tone",
            Action::StopMotors => "StopMotors",
            Action::CheckConfig => "CheckConfig",
            Action::ReadControls => "ReadControls",
            Action::Idle(_) => "Idle",
            Action::Disconnect => "Disconnect",
            Action::Reconnect { .. } => "Reconnect",
            Action::Choose { .. } => "Choose",
        }
    }
}

/// An [`Outcome`] the machine did not ask for: it arrived in a phase that is not waiting
/// for it (a driver bug). The machine is left as it was.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the step machine got a {outcome} outcome while {phase}, and asked for no such action")]
pub struct Misuse {
    /// The machine's phase when it arrived.
    pub phase: &'static str,
    /// The outcome ([`Outcome::name`]).
    pub outcome: &'static str,
}

/// Why the motors-off command did not reach the brick.
#[derive(Debug, thiserror::Error)]
pub enum MotorsOffError {
    /// There is no link to send it on (it was dropped and not reopened).
    #[error("no link open")]
    NoLink,
    /// The brick operation failed.
    #[error(transparent)]
    Brick(#[from] BrickFault),
}

/// Why reopening the link failed.
#[derive(Debug, thiserror::Error)]
pub enum ReconnectError {
    /// The link did not open. Said with its causes, `a: b: c`: "cannot open PORT" alone would
    /// drop the link's hint (what is wrong with the port and what to do), the useful part.
    #[error("{0}")]
    Open(String),
    /// It opened, but the brick's set-up failed.
    #[error(transparent)]
    Setup(BrickFault),
}

/// A brick operation that failed, as the machine needs to know it: what to say, and whether
/// stopping, dropping the link and reopening it could help (a timeout, a lost link, a
/// garbled reply) or the run must end.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct BrickFault {
    /// What went wrong, as the run's messages say it.
    pub message: String,
    /// Reconnecting could help.
    pub transient: bool,
}

/// A step between its drive and its close.
#[derive(Debug, Clone, Copy)]
struct InFlight {
    s: usize,
    a: usize,
    period: Duration,
    end: Duration,
    started: Duration,
    drive_time: Duration,
    began: Duration,
    /// Sense-to-act gap of this step's drive: the host's estimate, replaced by the brick's
    /// own measurement where it has one.
    gap: Option<Duration>,
    /// The state as the action took effect, from the reading behind the drive; `None`
    /// without one (then the step starts at `s`, the observation it was chosen from).
    sensed: Option<usize>,
    /// Config version in force when the step was driven.
    config_version: u32,
}

/// A step whose boundary has passed but whose end reading comes behind the next drive.
#[derive(Debug, Clone)]
struct Closing {
    f: InFlight,
    /// The observation at the boundary (the fallback end reading).
    obs: Observation,
    /// When the step's boundary was passed.
    now: Duration,
    /// Its measured period.
    period: Duration,
}

/// Where a lost link's reconnection stands.
#[derive(Debug, Clone)]
struct Lost {
    err: String,
    attempt: u32,
    wait: Duration,
    last: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum LostAt {
    StopMotors,
    Disconnect,
    Wait,
    Open,
    Observe,
}

#[derive(Debug, Clone)]
enum Phase {
    Ready,
    Driving(InFlight),
    ReadingBattery(InFlight),
    WaitBegin(InFlight),
    Observing(InFlight),
    WaitEnd(InFlight, Observation, Duration, Duration),
    Tone(Option<(u16, u16)>),
    KeepAlive,
    CheckConfig,
    ReadControls,
    Pausing,
    PauseIdle,
    PauseKeepAlive,
    PauseControls,
    PauseObserve,
    Lost(Lost, LostAt),
    Choosing,
    Exiting(ExitReason),
    Done(ExitReason),
}

impl Phase {
    /// What the machine is doing, for a [`Misuse`].
    fn name(&self) -> &'static str {
        match self {
            Phase::Ready => "ready for the next step",
            Phase::Driving(_) => "driving",
            Phase::ReadingBattery(_) => "reading the battery",
            Phase::WaitBegin(_) => "waiting to observe",
            Phase::Observing(_) => "observing",
            Phase::WaitEnd(..) => "waiting for the boundary",
            Phase::Tone(_) => "playing a tone",
            Phase::KeepAlive => "sending a keep-alive",
            Phase::CheckConfig => "checking the config",
            Phase::ReadControls => "reading the controls",
            Phase::Pausing => "stopping the motors for a pause",
            Phase::PauseIdle => "idling in a pause",
            Phase::PauseKeepAlive => "sending a keep-alive in a pause",
            Phase::PauseControls => "reading the controls in a pause",
            Phase::PauseObserve => "observing after a pause",
            Phase::Lost(_, LostAt::StopMotors) => "stopping the motors of a lost link",
            Phase::Lost(_, LostAt::Disconnect) => "dropping a lost link",
            Phase::Lost(_, LostAt::Wait) => "waiting to reconnect",
            Phase::Lost(_, LostAt::Open) => "reconnecting",
            Phase::Lost(_, LostAt::Observe) => "observing after reconnecting",
            Phase::Choosing => "waiting for the outside agent's choice",
            Phase::Exiting(_) => "stopping the motors on the way out",
            Phase::Done(_) => "done",
        }
    }
}

/// The run loop's decisions (see the module doc).
#[derive(Debug)]
pub struct StepMachine {
    set: StepSettings,
    task: Task,
    agent: Agent,
    config_text: String,
    exploit: bool,
    state: usize,
    tacho: (i32, i32),
    step: u64,
    config_version: u32,
    config_rejected: u32,
    reconnects: u32,
    health: Health,
    schedule: Schedule,
    timing: Timing,
    avg: MovingAverage,
    reward_sum: f64,
    last_policy: Vec<usize>,
    was_optimal: bool,
    phase: Phase,
    action: Option<Action>,
    timer: Option<Duration>,
    events: VecDeque<RunEvent>,
    /// The step just reported, until its events were taken without an output failure.
    uncommitted: Option<u64>,
    /// When the observation the next action is chosen from began (its first read went out).
    decided_from: Option<Duration>,
    /// The current step's action was chosen from a fresh observation (start, pause,
    /// reconnection), not a step's: the brick's own gap would count from whatever it read
    /// before (the set-up's sonar check), so the host's estimate stands.
    decided_fresh: bool,
    /// The last drive came back with a reading behind it: steps close on those readings.
    sensing: bool,
    /// The step waiting for the next drive's reading to close.
    closing: Option<Closing>,
    /// The step just driven, while its boundary work (done behind the drive when steps close
    /// on drive readings) runs; `.1` is when the drive finished.
    driven: Option<(InFlight, Duration)>,
    /// The actions come from outside ([`Action::Choose`]), not from the agent.
    external: bool,
    /// The reading the current state was read from.
    last_obs: Option<Observation>,
    /// The robot's true pose as the driver last said it ([`StepMachine::see_true_pose`]).
    pose: Option<[f64; 3]>,
}

impl StepMachine {
    /// A machine for `task` and `agent`; call [`StepMachine::start`] with the first
    /// observation before polling.
    pub fn new(task: Task, agent: Agent, set: StepSettings) -> Self {
        Self {
            exploit: matches!(set.mode, Mode::Exploit { .. }),
            config_text: task.source_text().to_string(),
            step: set.start_step,
            config_version: set.config_version,
            health: Health::new(set.health),
            set,
            task,
            agent,
            state: 0,
            tacho: (0, 0),
            config_rejected: 0,
            reconnects: 0,
            schedule: Schedule::default(),
            timing: Timing::default(),
            avg: MovingAverage::new(100),
            reward_sum: 0.0,
            last_policy: Vec::new(),
            was_optimal: false,
            phase: Phase::Ready,
            action: None,
            timer: None,
            events: VecDeque::new(),
            uncommitted: None,
            decided_from: None,
            decided_fresh: false,
            sensing: false,
            closing: None,
            driven: None,
            external: false,
            last_obs: None,
            pose: None,
        }
    }

    /// A machine whose actions are chosen outside the loop (a Python agent): at each step
    /// it asks with [`Action::Choose`] instead of asking its agent. Its steps close on their
    /// own observation even when drives come back with readings, because such an agent sees
    /// a step's s′ and reward before it chooses the next action; the agent inside still
    /// learns from every step (off-policy), so the run directory has its Q-table.
    pub fn with_external_policy(mut self) -> Self {
        self.external = true;
        self
    }

    /// Set the observation's lead by `rule` ([`Lead::Adaptive`] on a wall clock; the default,
    /// [`Lead::Fixed`], is the virtual clock's).
    pub fn with_lead(mut self, rule: Lead) -> Self {
        self.schedule = Schedule::with_lead(rule);
        self
    }

    /// True when the actions are chosen outside the loop.
    pub fn external_policy(&self) -> bool {
        self.external
    }

    /// The reading the current state was read from (the start's, a step's end, a fresh
    /// observation after a pause or reconnection); `None` before the first.
    pub fn last_observation(&self) -> Option<&Observation> {
        self.last_obs.as_ref()
    }

    /// The first observation (taken from scratch between `t0` and `t1`): sets the state and
    /// starts the schedule at `t1`.
    pub fn start(&mut self, t0: Duration, t1: Duration, obs: &Observation) {
        self.fresh(t0, t1, obs);
    }

    // ---- outputs ----

    /// The next event for the subscribers.
    #[must_use]
    pub fn poll_event(&mut self) -> Option<RunEvent> {
        self.events.pop_front()
    }

    /// The next action; `None` while waiting for a timeout or a result, and when done.
    #[must_use]
    pub fn poll_action(&mut self) -> Option<Action> {
        if matches!(self.phase, Phase::Ready) {
            self.next_step();
        }
        let a = self.action.take();
        if a.is_some() {
            self.uncommitted = None;
        }
        a
    }

    /// When [`StepMachine::handle_timeout`] is due.
    #[must_use]
    pub fn poll_timeout(&self) -> Option<Duration> {
        self.timer
    }

    /// True once the run ended and its exit event was queued.
    pub fn is_done(&self) -> bool {
        matches!(self.phase, Phase::Done(_))
    }

    /// On the way out (stopping the motors) or done: nothing from here on touches the agent.
    pub fn is_leaving(&self) -> bool {
        matches!(self.phase, Phase::Exiting(_) | Phase::Done(_))
    }

    /// How the run ended, once it did.
    pub fn exit_reason(&self) -> Option<&ExitReason> {
        match &self.phase {
            Phase::Done(r) => Some(r),
            _ => None,
        }
    }

    /// The task in force (changes when a config edit is applied).
    pub fn task(&self) -> &Task {
        &self.task
    }
    /// The agent.
    pub fn agent(&self) -> &Agent {
        &self.agent
    }
    /// Exchange the machine's agent with `other`: a fleet sharing one agent hands it to the
    /// machine whose turn it is.
    pub fn swap_agent(&mut self, other: &mut Agent) {
        std::mem::swap(&mut self.agent, other);
    }
    /// The text of the config in force.
    pub fn config_text(&self) -> &str {
        &self.config_text
    }
    /// Steps done (including earlier segments of a resumed run).
    pub fn step(&self) -> u64 {
        self.step
    }
    /// The settings the machine was built with.
    pub fn settings(&self) -> &StepSettings {
        &self.set
    }
    /// Config version in force.
    pub fn config_version(&self) -> u32 {
        self.config_version
    }
    /// Rejected config edits.
    pub fn config_rejected(&self) -> u32 {
        self.config_rejected
    }
    /// Successful reconnections.
    pub fn reconnects(&self) -> u32 {
        self.reconnects
    }
    /// Battery readings and the stuck-wheel check so far.
    pub fn health(&self) -> &Health {
        &self.health
    }
    /// Step timing so far.
    pub fn timing(&self) -> &Timing {
        &self.timing
    }
    /// Mean reward over the last 100 steps.
    pub fn avg_reward(&self) -> f64 {
        self.avg.mean()
    }
    /// Mean reward over this segment.
    pub fn mean_reward(&self) -> f64 {
        let segment = self.step.saturating_sub(self.set.start_step);
        if segment > 0 {
            self.reward_sum / segment as f64
        } else {
            0.0
        }
    }
    /// Exploit-only is on (always in exploit mode).
    pub fn exploiting(&self) -> bool {
        self.exploit
    }
    /// Waiting to begin a step's observation: what the timer starts next only reads the
    /// sensors and does not touch the agent ([`StepMachine::awaits_boundary`] after it).
    pub fn awaits_observation(&self) -> bool {
        matches!(self.phase, Phase::WaitBegin(_))
    }
    /// Holding a step's observation until the boundary, where the step closes and the next
    /// action is chosen.
    pub fn awaits_boundary(&self) -> bool {
        matches!(self.phase, Phase::WaitEnd(..))
    }
    /// Paused (motors off).
    pub fn paused(&self) -> bool {
        matches!(
            self.phase,
            Phase::Pausing
                | Phase::PauseIdle
                | Phase::PauseKeepAlive
                | Phase::PauseControls
                | Phase::PauseObserve
        )
    }
}

pub mod health;
mod inputs;
mod transitions;

pub use health::Health;

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_external;
#[cfg(test)]
mod tests_flow;
#[cfg(test)]
mod tests_health;
#[cfg(test)]
mod tests_sensed;
