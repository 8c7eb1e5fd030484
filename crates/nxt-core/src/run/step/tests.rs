//! The step machine driven by hand with plain `Duration`s: no clock, no brick, no files.

use std::collections::VecDeque;
use std::time::Duration;

use super::*;
use crate::configs::ConfigSource;
use crate::run::controls::Control;

pub(super) const WANDER1: &str = include_str!("../../../../../configs/wander1.toml");

pub(super) fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

pub(super) fn task(text: &str) -> Task {
    let src = ConfigSource {
        origin: "wander1.toml".into(),
        path: None,
        text: text.into(),
    };
    Task::from_source(&src).unwrap()
}

pub(super) fn settings(total: u64) -> StepSettings {
    StepSettings {
        mode: Mode::Learn,
        seed: 1,
        start_step: 0,
        total,
        config_version: 1,
        config_path: None,
        checkpoint_every: 0,
        sound: false,
        reconnect: Reconnect {
            tries: 2,
            backoff: ms(500),
        },
        health: crate::run::types::HealthSettings::default(),
        agent: None,
    }
}

pub(super) fn machine(set: StepSettings) -> StepMachine {
    let t = task(WANDER1);
    let agent = Agent::new(t.n_states(), t.n_actions(), t.learning(), set.seed);
    StepMachine::new(t, agent, set)
}

pub(super) fn obs(tacho: i32, elapsed: Duration) -> Observation {
    Observation {
        left_bumper: false,
        right_bumper: false,
        sonar_cm: 255,
        sonar_ok: true,
        left_tacho: tacho,
        right_tacho: tacho,
        exchanges: 4,
        round_trips: 2,
        started: Duration::ZERO,
        elapsed,
        sonar_late: false,
    }
}

/// The link went away, as a brick operation reports it.
pub(super) fn lost() -> BrickFault {
    BrickFault {
        message: "link lost: unplugged".into(),
        transient: true,
    }
}

/// A pretend brick around the machine: every drive takes 1 ms, every observation's finish
/// `observe` (4 ms, or the next of `slow`), the wheels turn 40° a step; controls and config edits
/// come from queues at the boundaries.
pub(super) struct Bench {
    pub(super) m: StepMachine,
    pub(super) now: Duration,
    pub(super) observe: Duration,
    pub(super) slow: VecDeque<Duration>,
    pub(super) tacho: i32,
    /// Degrees the wheels turn per step (40 unless a test jams them).
    pub(super) turn: i32,
    /// Battery readings to give, in order (then 8000 mV).
    pub(super) battery: VecDeque<u16>,
    pub(super) controls: VecDeque<Option<Control>>,
    pub(super) configs: VecDeque<Option<String>>,
    pub(super) fail: VecDeque<(usize, BrickFault)>,
    pub(super) actions: Vec<(Duration, Action)>,
    pub(super) events: Vec<RunEvent>,
    pub(super) drives: usize,
    /// Drives come back with a reading behind them (the pipelined plan): the wheels 10° per
    /// drive further on than the last observation saw, so its deltas tell it apart.
    pub(super) sense: bool,
    /// The drive (1-based count) whose reading sees the left bumper pressed.
    pub(super) bump_at: Option<usize>,
    /// The actions an agent outside gives at [`Action::Choose`], in order (then none: stop).
    pub(super) choices: VecDeque<usize>,
    /// The states it was asked to choose from.
    pub(super) chosen_from: Vec<usize>,
}

impl Bench {
    pub(super) fn new(m: StepMachine) -> Self {
        let mut b = Self {
            m,
            now: Duration::ZERO,
            observe: ms(4),
            slow: VecDeque::new(),
            tacho: 0,
            turn: 40,
            battery: VecDeque::new(),
            controls: VecDeque::new(),
            configs: VecDeque::new(),
            fail: VecDeque::new(),
            actions: Vec::new(),
            events: Vec::new(),
            drives: 0,
            sense: false,
            bump_at: None,
            choices: VecDeque::new(),
            chosen_from: Vec::new(),
        };
        // The first observation: 4 ms, at 0..4 ms.
        b.m.start(Duration::ZERO, ms(4), &obs(0, ms(4)));
        b.now = ms(4);
        b
    }

    fn fails_now(&mut self) -> Option<BrickFault> {
        if self.fail.front().is_some_and(|(d, _)| *d == self.drives) {
            return self.fail.pop_front().map(|(_, e)| e);
        }
        None
    }

    /// Run until `stop` holds after an event or the machine is done.
    pub(super) fn run(&mut self, stop: impl Fn(&RunEvent) -> bool) {
        for _ in 0..100_000 {
            while let Some(ev) = self.m.poll_event() {
                let hit = stop(&ev);
                self.events.push(ev);
                if hit {
                    return;
                }
            }
            if self.m.is_done() {
                return;
            }
            if let Some(a) = self.m.poll_action() {
                self.actions.push((self.now, a));
                self.perform(a);
            } else if let Some(t) = self.m.poll_timeout() {
                self.now = self.now.max(t);
                self.m.handle_timeout(self.now);
            } else {
                panic!("stuck: no action, no timeout, not done");
            }
        }
        panic!("did not stop");
    }

    /// Carry out `a` on the pretend brick and hand its outcome to the machine, which must
    /// take it.
    pub(super) fn perform(&mut self, a: Action) {
        let outcome = self.carry_out(a);
        assert!(outcome.answers(&a), "{outcome:?} for {a:?}");
        let now = self.now;
        self.m.handle(now, outcome).unwrap();
    }

    /// What the pretend brick makes of `a` (the clock moved on to when it finished).
    fn carry_out(&mut self, a: Action) -> Outcome {
        let started = self.now;
        match a {
            Action::Drive { .. } => {
                self.drives += 1;
                self.now += ms(1);
                let reading = self.sense.then(|| Observation {
                    left_bumper: self.bump_at == Some(self.drives),
                    ..obs(self.tacho + 10 * self.drives as i32, ms(1))
                });
                let reading = self.fails_now().map_or(Ok(reading), Err);
                Outcome::Drive { started, reading }
            }
            Action::ReadBattery => {
                self.now += ms(2);
                let mv = self.battery.pop_front().unwrap_or(8000);
                Outcome::ReadBattery {
                    started,
                    mv: Ok(mv),
                }
            }
            Action::ObserveStep => {
                let d = self.slow.pop_front().unwrap_or(self.observe);
                self.now += d;
                self.tacho += self.turn;
                Outcome::ObserveStep {
                    started,
                    brick_gap: None,
                    obs: Ok(obs(self.tacho, d)),
                }
            }
            Action::Observe => {
                self.now += ms(4);
                Outcome::Observe {
                    started,
                    obs: Ok(obs(self.tacho, ms(4))),
                }
            }
            Action::KeepAlive => Outcome::KeepAlive(Ok(())),
            Action::Tone { .. } => Outcome::Tone(Ok(())),
            Action::StopMotors => Outcome::StopMotors(Ok(())),
            Action::CheckConfig => Outcome::CheckConfig(self.configs.pop_front().flatten()),
            Action::ReadControls => Outcome::ReadControls(self.controls.pop_front().flatten()),
            Action::Idle(d) => {
                self.now += d;
                Outcome::Idle
            }
            Action::Disconnect => Outcome::Disconnect,
            Action::Reconnect { .. } => Outcome::Reconnect(Ok(())),
            Action::Choose { state, .. } => {
                self.chosen_from.push(state);
                Outcome::Choose(self.choices.pop_front())
            }
        }
    }

    pub(super) fn steps(&self) -> Vec<&StepReport> {
        self.events
            .iter()
            .filter_map(|e| match e {
                RunEvent::Step(r) => Some(&**r),
                _ => None,
            })
            .collect()
    }

    pub(super) fn actions_between(&self, from: Duration, to: Duration) -> Vec<(Duration, Action)> {
        self.actions
            .iter()
            .filter(|(t, _)| *t >= from && *t < to)
            .copied()
            .collect()
    }
}

pub(super) fn is_exit(e: &RunEvent) -> bool {
    matches!(e, RunEvent::Exit { .. })
}

#[test]
fn a_step_drives_at_the_boundary_and_observes_to_end_at_the_next() {
    let mut b = Bench::new(machine(settings(3)));
    b.run(is_exit);
    let steps = b.steps();
    assert_eq!(steps.len(), 3);
    // The schedule started at the first observation's end (4 ms): boundaries 254, 504, 754.
    assert_eq!(steps[0].started, ms(4));
    assert_eq!(steps[0].ended, ms(254));
    assert_eq!(steps[1].ended, ms(504));
    assert_eq!(steps[2].ended, ms(754));
    assert!(steps.iter().all(|s| s.period == ms(250)));
    // Step 0: the lead is the first observation's 4 ms plus a fifth of it (0.8 ms, under the
    // 1 ms cap), so the observation is taken at 254 − 4.8 = 249.2 ms.
    let acts = b.actions_between(ms(5), ms(254));
    let begin = Duration::from_micros(249_200);
    assert_eq!(acts, vec![(begin, Action::ObserveStep)]);
    // Step 1: its own observation took 4 ms too, so the lead stays 4.8 ms.
    let acts = b.actions_between(ms(256), ms(504));
    assert_eq!(acts[0], (begin + ms(250), Action::ObserveStep));
    assert_eq!(steps[0].left_delta, 40);
    assert_eq!(steps[0].reward, 1.0);
    assert_eq!(b.m.agent().steps(), 3);
    assert!(matches!(
        b.events.last(),
        Some(RunEvent::Exit {
            reason: ExitReason::Completed,
            step: 3,
            ..
        })
    ));
    assert!(b.m.is_done());
}

#[test]
fn an_overrun_restarts_the_schedule_from_now_and_warns_once() {
    let mut b = Bench::new(machine(settings(4)));
    // Step 1's observation takes 80 ms: begun 4.8 ms before its boundary, it ends 75.2 ms
    // late, more than 10 % of 250 ms.
    b.slow = VecDeque::from([ms(4), ms(80)]);
    b.run(is_exit);
    let steps = b.steps();
    let overruns: Vec<_> = b
        .events
        .iter()
        .filter_map(|e| match e {
            RunEvent::Overrun {
                step, warn, late, ..
            } => Some((*step, *warn, *late)),
            _ => None,
        })
        .collect();
    assert_eq!(overruns.len(), 1);
    let (step, warn, late) = overruns[0];
    assert_eq!((step, warn), (1, true));
    assert!(late > ms(25), "{late:?}");
    // Step 1 closed when its observation ended, not at its boundary; step 2 is a full period
    // from there, with no short steps to catch up.
    assert_eq!(steps[1].ended, ms(504) + late);
    assert_eq!(steps[1].period, ms(250) + late);
    assert_eq!(steps[2].ended, steps[1].ended + ms(250));
    assert_eq!(steps[3].period, ms(250));
    assert_eq!(b.m.timing().overruns, 1);
}

#[test]
fn a_late_observation_within_a_tenth_of_a_period_is_no_overrun() {
    let mut b = Bench::new(machine(settings(3)));
    // Ends 20.2 ms after the boundary (begun 4.8 ms early, takes 25): late but tolerated.
    b.slow = VecDeque::from([ms(4), ms(25)]);
    b.run(is_exit);
    assert!(!b
        .events
        .iter()
        .any(|e| matches!(e, RunEvent::Overrun { .. })));
    let steps = b.steps();
    // The step closes when the observation is in, but the schedule keeps its fixed
    // boundaries: the next step is the shorter one.
    assert_eq!(steps[1].ended, Duration::from_micros(524_200));
    assert_eq!(steps[2].ended, ms(754));
    assert_eq!(steps[2].period, Duration::from_micros(229_800));
}

#[test]
fn a_timeout_fires_on_a_clock_coarser_than_the_deadline() {
    // Regression: the virtual clock keeps whole microseconds, the lead has nanoseconds; a
    // machine that waited for now ≥ deadline never began the observation.
    let mut m = machine(settings(1));
    m.start(
        Duration::from_nanos(777),
        Duration::from_nanos(4_000_333),
        &obs(0, ms(4)),
    );
    assert!(matches!(m.poll_action(), Some(Action::Drive { .. })));
    let drove = Outcome::Drive {
        started: ms(4),
        reading: Ok(None),
    };
    m.handle(ms(5), drove).unwrap();
    let t = m.poll_timeout().unwrap();
    assert_ne!(t.subsec_nanos() % 1000, 0, "{t:?}");
    let floored = Duration::from_micros(t.as_micros() as u64);
    m.handle_timeout(floored);
    assert_eq!(m.poll_action(), Some(Action::ObserveStep));
}

/// Observations alternating 10 and 30 ms for 40 steps, then one of 35 ms: the periods of a
/// run whose lead is set by `rule`.
fn periods_with_a_slow_observation(rule: crate::run::schedule::Lead) -> Vec<Duration> {
    let mut b = Bench::new(machine(settings(44)).with_lead(rule));
    b.slow = (0..40)
        .map(|k| ms(if k % 2 == 0 { 10 } else { 30 }))
        .collect();
    b.slow.push_back(ms(35));
    b.run(is_exit);
    b.steps().iter().map(|s| s.period).collect()
}

#[test]
fn the_adaptive_lead_holds_the_boundary_when_an_observation_outlasts_the_recent_ones() {
    use crate::run::schedule::Lead;
    // The fixed lead is the slowest recent observation (30 ms) + 1 ms: the 35 ms one ends
    // 4 ms after its boundary, which moves that step's close and the next one's period.
    let fixed = periods_with_a_slow_observation(Lead::Fixed);
    assert_eq!(fixed[40], ms(254), "{fixed:?}");
    assert_eq!(fixed[41], ms(246), "{fixed:?}");
    // The adaptive lead adds a quarter of the recent spread (20 ms / 4): begun 35 ms ahead,
    // it ends at the boundary. Every step after the warm-up is one period long.
    let adaptive = periods_with_a_slow_observation(Lead::Adaptive);
    assert!(adaptive[8..].iter().all(|&p| p == ms(250)), "{adaptive:?}");
    // The warm-up rule begins earlier while its window fills, and holds the same boundary.
    let warm = periods_with_a_slow_observation(Lead::AdaptiveWarmUp);
    assert!(warm[8..].iter().all(|&p| p == ms(250)), "{warm:?}");
}

#[test]
fn an_outcome_the_machine_did_not_ask_for_is_refused_and_changes_nothing() {
    let mut m = machine(settings(1));
    m.start(Duration::ZERO, ms(4), &obs(0, ms(4)));
    assert!(matches!(m.poll_action(), Some(Action::Drive { .. })));
    // A tone's outcome while the drive is outstanding.
    let err = m.handle(ms(5), Outcome::Tone(Ok(()))).unwrap_err();
    assert_eq!(
        err,
        Misuse {
            phase: "driving",
            outcome: "Tone"
        }
    );
    assert!(
        err.to_string().contains("Tone outcome while driving"),
        "{err}"
    );
    assert_eq!(m.poll_action(), None);
    assert_eq!(m.poll_timeout(), None);
    // The drive's own outcome is still taken, once.
    let drove = || Outcome::Drive {
        started: ms(4),
        reading: Ok(None),
    };
    m.handle(ms(5), drove()).unwrap();
    let timer = m.poll_timeout();
    assert!(timer.is_some());
    let again = m.handle(ms(6), drove()).unwrap_err();
    assert_eq!(again.outcome, "Drive");
    assert_eq!(again.phase, "waiting to observe");
    assert_eq!(m.poll_timeout(), timer);
}

#[test]
fn a_step_reports_the_true_pose_the_driver_last_said() {
    let mut b = Bench::new(machine(settings(3)));
    b.run(|e| matches!(e, RunEvent::Step(r) if r.step == 0));
    assert_eq!(b.steps()[0].pose, None, "no back-end that knows the pose");
    let at = [12.5, 30.0, 1.25];
    b.m.see_true_pose(Some(at));
    b.run(is_exit);
    let steps = b.steps();
    assert_eq!(steps.len(), 3);
    for s in &steps[1..] {
        assert_eq!(s.pose, Some(at), "step {}", s.step);
    }
}
