//! The step machine's pauses, edits, controls, lost links and end, driven by the pretend
//! brick of [`super::tests`]: plain `Duration`s, no clock, brick or files.

use std::collections::VecDeque;

use super::tests::{is_exit, lost, machine, ms, settings, Bench, WANDER1};
use super::*;
use crate::run::controls::Control;
use crate::run::types::ExitReason;

#[test]
fn pause_stops_the_motors_and_re_observes_before_going_on() {
    let mut b = Bench::new(machine(settings(2)));
    // After step 0: pause; two idle turns; resume.
    b.controls = VecDeque::from([
        Some(Control::TogglePause),
        None,
        None,
        Some(Control::TogglePause),
    ]);
    b.run(|e| matches!(e, RunEvent::Resumed { .. }));
    assert!(b
        .events
        .iter()
        .any(|e| matches!(e, RunEvent::Paused { step: 1 })));
    let kinds: Vec<Action> = b
        .actions
        .iter()
        .map(|(_, a)| *a)
        .skip_while(|a| *a != Action::ReadControls)
        .collect();
    assert_eq!(
        kinds,
        vec![
            Action::ReadControls,
            Action::StopMotors,
            Action::Idle(PAUSE_TICK),
            Action::KeepAlive,
            Action::ReadControls,
            Action::Idle(PAUSE_TICK),
            Action::KeepAlive,
            Action::ReadControls,
            Action::Idle(PAUSE_TICK),
            Action::KeepAlive,
            Action::ReadControls,
        ]
    );
    assert!(b.m.paused());
    let resumed_at = b.now;
    b.run(is_exit);
    assert!(!b.m.paused());
    // The state is read afresh (4 ms), then the schedule restarts from there.
    let steps = b.steps();
    assert_eq!(steps.len(), 2);
    assert_eq!(steps[1].ended, resumed_at + ms(4) + ms(250));
}

#[test]
fn a_config_edit_applies_at_the_boundary_and_a_broken_one_is_rejected() {
    let mut b = Bench::new(machine(settings(3)));
    let edited = WANDER1.replace("alpha = 0.02", "alpha = 0.5");
    b.configs = VecDeque::from([Some("nonsense = [".to_string()), Some(edited)]);
    b.run(is_exit);
    let rejected = b.events.iter().position(|e| {
        matches!(
            e,
            RunEvent::ConfigRejected {
                step: 1,
                version: 1,
                ..
            }
        )
    });
    let applied = b.events.iter().position(|e| {
        matches!(e, RunEvent::ConfigApplied { step: 2, version: 2, changes, .. } if changes.len() == 1)
    });
    assert!(rejected.is_some() && applied.is_some(), "{:?}", b.events);
    let versions: Vec<u32> = b.steps().iter().map(|s| s.config_version).collect();
    assert_eq!(versions, vec![1, 1, 2]);
    assert_eq!(
        b.m.agent().params().alpha,
        crate::learn::Schedule::Constant(0.5)
    );
    assert_eq!(b.m.config_rejected(), 1);
}

#[test]
fn a_live_edit_of_the_world_steps_or_name_is_rejected_whole() {
    for (from, to, key) in [
        (
            "world = \"scenario-a\"",
            "world = \"open\"",
            "world scenario-a → open",
        ),
        ("steps = 2000", "steps = 10", "steps 2000 → 10"),
        (
            "name = \"wander1\"",
            "name = \"other\"",
            "name wander1 → other",
        ),
    ] {
        assert!(WANDER1.contains(from), "{from}");
        let mut b = Bench::new(machine(settings(3)));
        let edited = WANDER1
            .replace(from, to)
            .replace("alpha = 0.02", "alpha = 0.5");
        b.configs = VecDeque::from([Some(edited)]);
        b.run(is_exit);
        let why = b.events.iter().find_map(|e| match e {
            RunEvent::ConfigRejected {
                step: 1,
                version: 1,
                why,
            } => Some(why.clone()),
            _ => None,
        });
        let why = why.unwrap_or_else(|| panic!("{key}: {:?}", b.events));
        assert!(
            why.contains(&format!("{key} cannot change during a run")),
            "{why}"
        );
        assert!(
            !b.events
                .iter()
                .any(|e| matches!(e, RunEvent::ConfigApplied { .. })),
            "{:?}",
            b.events
        );
        let versions: Vec<u32> = b.steps().iter().map(|s| s.config_version).collect();
        assert_eq!(versions, vec![1, 1, 1]);
        assert_eq!(
            b.m.agent().params().alpha,
            crate::learn::Schedule::Constant(0.02)
        );
    }
}

#[test]
fn exploit_steps_are_not_learned() {
    let mut b = Bench::new(machine(settings(4)));
    b.controls = VecDeque::from([None, Some(Control::ToggleExploit)]);
    b.run(is_exit);
    let learning: Vec<bool> = b.steps().iter().map(|s| s.learning).collect();
    assert_eq!(learning, vec![true, true, false, false]);
    assert_eq!(b.m.agent().steps(), 2);
    assert!(b
        .events
        .iter()
        .any(|e| matches!(e, RunEvent::Exploit { step: 2, on: true })));
}

#[test]
fn the_run_ends_at_its_total_with_checkpoints_on_the_way() {
    let mut set = settings(5);
    set.checkpoint_every = 2;
    let mut b = Bench::new(machine(set));
    b.run(is_exit);
    let due: Vec<u64> = b
        .events
        .iter()
        .filter_map(|e| match e {
            RunEvent::CheckpointDue { step } => Some(*step),
            _ => None,
        })
        .collect();
    // Not at the last step: the exit path saves that one.
    assert_eq!(due, vec![2, 4]);
    assert_eq!(b.m.step(), 5);
    assert_eq!(b.actions.last().map(|a| a.1), Some(Action::StopMotors));
    assert_eq!(b.m.exit_reason(), Some(&ExitReason::Completed));
    assert_eq!(b.m.poll_action(), None);
    assert_eq!(b.m.poll_timeout(), None);
}

#[test]
fn save_and_stop_ends_at_the_boundary() {
    let mut b = Bench::new(machine(settings(10)));
    b.controls = VecDeque::from([None, Some(Control::SaveAndStop)]);
    b.run(is_exit);
    assert_eq!(b.m.exit_reason(), Some(&ExitReason::SaveAndStop));
    assert_eq!(b.m.step(), 2);
}

#[test]
fn a_lost_link_is_reopened_with_backoff_and_the_failed_step_not_counted() {
    let mut b = Bench::new(machine(settings(3)));
    // The second drive fails.
    b.fail = VecDeque::from([(2, lost())]);
    b.run(is_exit);
    assert_eq!(b.m.reconnects(), 1);
    let steps: Vec<u64> = b.steps().iter().map(|s| s.step).collect();
    assert_eq!(steps, vec![0, 1, 2]);
    let seq: Vec<Action> = b
        .actions
        .iter()
        .map(|(_, a)| *a)
        .skip_while(|a| !matches!(a, Action::StopMotors))
        .take(4)
        .collect();
    assert_eq!(
        seq,
        vec![
            Action::StopMotors,
            Action::Disconnect,
            Action::Reconnect {
                attempt: 1,
                seed: 2
            },
            Action::Observe
        ]
    );
    // The reopening waited the backoff after the drop.
    let (t_drop, _) = b
        .actions
        .iter()
        .find(|(_, a)| *a == Action::Disconnect)
        .unwrap();
    let (t_open, _) = b
        .actions
        .iter()
        .find(|(_, a)| matches!(a, Action::Reconnect { .. }))
        .unwrap();
    assert_eq!(*t_open - *t_drop, ms(500));
    assert!(b
        .events
        .iter()
        .any(|e| matches!(e, RunEvent::Reconnected { step: 1, .. })));
}

#[test]
fn reconnection_gives_up_after_its_tries_with_doubling_waits() {
    let mut b = Bench::new(machine(settings(3)));
    b.fail = VecDeque::from([(1, lost())]);
    // Both reopenings fail to open.
    for _ in 0..100 {
        while b.m.poll_event().is_some() {}
        match b.m.poll_action() {
            Some(Action::Reconnect { .. }) => {
                b.actions.push((b.now, Action::Disconnect));
                let failed = Outcome::Reconnect(Err(ReconnectError::Open("no brick".into())));
                b.m.handle(b.now, failed).unwrap();
            }
            Some(a) => {
                b.actions.push((b.now, a));
                b.perform(a);
            }
            None => match b.m.poll_timeout() {
                Some(t) => {
                    b.now = b.now.max(t);
                    b.m.handle_timeout(b.now);
                }
                None => break,
            },
        }
    }
    let Some(ExitReason::LinkLost(why)) = b.m.exit_reason() else {
        panic!("{:?}", b.m.exit_reason())
    };
    assert!(
        why.contains("2 reconnect attempts failed, last: no brick"),
        "{why}"
    );
    let times: Vec<Duration> = b
        .actions
        .iter()
        .filter(|(_, a)| *a == Action::Disconnect)
        .map(|(t, _)| *t)
        .collect();
    // Dropped at t, tried at t + 500 ms, again 1 s later.
    assert_eq!(times.len(), 3);
    assert_eq!(times[1] - times[0], ms(500));
    assert_eq!(times[2] - times[1], ms(1000));
    assert_eq!(b.m.step(), 0);
}

#[test]
fn without_reconnect_tries_a_lost_link_ends_the_run() {
    let mut set = settings(3);
    set.reconnect.tries = 0;
    let mut b = Bench::new(machine(set));
    b.fail = VecDeque::from([(1, lost())]);
    b.run(is_exit);
    let Some(ExitReason::LinkLost(why)) = b.m.exit_reason() else {
        panic!()
    };
    assert!(why.contains("reconnecting is off"), "{why}");
    assert!(!b.actions.iter().any(|(_, a)| *a == Action::Disconnect));
}

#[test]
fn a_failed_recording_stops_the_run_and_the_step_does_not_count() {
    let mut b = Bench::new(machine(settings(5)));
    b.run(|e| matches!(e, RunEvent::Step(r) if r.step == 1));
    b.m.handle_output_error(&std::io::Error::other("cannot write steps.csv: disk full"));
    b.run(is_exit);
    assert_eq!(
        b.m.exit_reason(),
        Some(&ExitReason::OutputFailed(
            "cannot write steps.csv: disk full".into()
        ))
    );
    assert_eq!(b.m.step(), 1);
}

#[test]
fn sound_plays_the_policy_change_after_the_step_is_reported() {
    let mut set = settings(30);
    set.sound = true;
    let mut b = Bench::new(machine(set));
    b.run(is_exit);
    let changes = b
        .events
        .iter()
        .filter(|e| matches!(e, RunEvent::Policy { first: false, .. }))
        .count();
    let tones = b
        .actions
        .iter()
        .filter(|(_, a)| matches!(a, Action::Tone { .. }))
        .count();
    assert!(changes > 0);
    assert_eq!(tones, changes);
}

#[test]
fn a_fixed_policy_is_followed_and_never_learned() {
    let mut set = settings(3);
    set.mode = Mode::Exploit {
        policy: vec![3, 1, 2, 0],
    };
    let mut b = Bench::new(machine(set));
    b.run(is_exit);
    assert!(b.steps().iter().all(|s| s.action == 3 && !s.learning));
    assert_eq!(b.m.agent().steps(), 0);
    let drives = b
        .actions
        .iter()
        .filter(|(_, a)| {
            *a == Action::Drive {
                left: 80,
                right: 80,
            }
        })
        .count();
    assert_eq!(drives, 3);
}
