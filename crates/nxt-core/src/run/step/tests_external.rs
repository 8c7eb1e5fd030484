//! Steps whose actions an agent outside the loop chooses ([`Action::Choose`]).

use super::tests::{is_exit, machine, settings, Bench};
use super::*;

fn external(total: u64, choices: &[usize]) -> Bench {
    let mut b = Bench::new(machine(settings(total)).with_external_policy());
    b.choices = choices.iter().copied().collect();
    b
}

#[test]
fn every_step_drives_the_action_the_outside_agent_chose() {
    let mut b = external(4, &[2, 0, 1, 2]);
    b.run(is_exit);
    let steps = b.steps();
    let actions: Vec<usize> = steps.iter().map(|s| s.action).collect();
    assert_eq!(actions, vec![2, 0, 1, 2]);
    // Asked once per step, from the state the step before closed on.
    assert_eq!(b.chosen_from.len(), 4);
    for (i, s) in steps.iter().enumerate().skip(1) {
        assert_eq!(b.chosen_from[i], steps[i - 1].next_state);
        assert_eq!(s.state, steps[i - 1].next_state);
    }
    // The agent inside learned from the steps all the same.
    assert_eq!(b.m.agent().steps(), 4);
    assert!(matches!(
        b.events.last(),
        Some(RunEvent::Exit {
            reason: ExitReason::Completed,
            ..
        })
    ));
}

#[test]
fn the_outside_agent_sees_each_step_closed_before_it_chooses_even_when_drives_read() {
    let mut b = external(3, &[1, 1, 1]);
    // Pipelined drives: each comes back with a reading 10° past the last observation, and
    // drive 2's sees the left bumper.
    b.sense = true;
    b.bump_at = Some(2);
    b.run(is_exit);
    let steps = b.steps();
    assert_eq!(steps.len(), 3);
    // Every step closes on its own observation (40° a step), not on the next drive's reading.
    let deltas: Vec<i32> = steps.iter().map(|s| s.left_delta).collect();
    assert_eq!(deltas, vec![40, 40, 40]);
    assert!(steps.iter().all(|s| !s.obs.left_bumper));
    assert_eq!(b.m.last_observation().map(|o| o.left_tacho), Some(120));
}

#[test]
fn no_action_from_the_outside_agent_stops_the_run_with_the_motors_off() {
    // Two choices for five steps, then none.
    let mut b = external(5, &[0, 0]);
    b.run(is_exit);
    assert_eq!(b.steps().len(), 2);
    assert!(matches!(
        b.events.last(),
        Some(RunEvent::Exit {
            reason: ExitReason::Stopped,
            ..
        })
    ));
    assert!(matches!(b.actions.last(), Some((_, Action::StopMotors))));
}

#[test]
fn an_action_the_task_does_not_have_stops_the_run() {
    let mut b = external(5, &[0, 99]);
    b.run(is_exit);
    assert_eq!(b.steps().len(), 1);
}
