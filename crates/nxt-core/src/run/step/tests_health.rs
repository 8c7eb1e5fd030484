//! The step machine's health checks, driven by the pretend brick of [`super::tests`]: where the
//! battery reads go in a step, and how a low battery or jammed wheels end the run.

use std::collections::VecDeque;

use super::tests::{is_exit, machine, ms, settings, Bench};
use super::*;

fn exit_of(b: &Bench) -> (u64, ExitReason) {
    match b.events.last() {
        Some(RunEvent::Exit { step, reason, .. }) => (*step, reason.clone()),
        other => panic!("no exit: {other:?}"),
    }
}

#[test]
fn the_battery_is_read_once_a_minute_right_after_a_drive_and_the_boundaries_stay_put() {
    // 500 steps are 125 s: readings after 60 s and 120 s.
    let mut b = Bench::new(machine(settings(500)));
    b.m.handle_setup_battery(ms(4), Some(8391));
    b.run(is_exit);
    let reads: Vec<usize> = (0..b.actions.len())
        .filter(|&i| b.actions[i].1 == Action::ReadBattery)
        .collect();
    assert_eq!(reads.len(), 2);
    for &i in &reads {
        assert!(matches!(b.actions[i - 1].1, Action::Drive { .. }));
        assert_eq!(b.actions[i + 1].1, Action::ObserveStep);
    }
    assert!(b.actions[reads[0]].0 >= ms(60_004));
    assert!(b.actions[reads[0]].0 < ms(60_254));
    // Every step still closes on its fixed boundary.
    assert!(b.steps().iter().all(|s| s.period == ms(250)));
    let events: Vec<(u64, u16)> = b
        .events
        .iter()
        .filter_map(|e| match e {
            RunEvent::Battery { step, mv, .. } => Some((*step, *mv)),
            _ => None,
        })
        .collect();
    assert_eq!(events.len(), 3);
    assert_eq!(events[0], (0, 8391));
    assert_eq!(events[1].0, 240);
    assert_eq!(b.m.health().summary().battery_reads, 3);
    assert_eq!(exit_of(&b), (500, ExitReason::Completed));
}

#[test]
fn two_readings_under_the_floor_stop_the_run_at_the_next_boundary() {
    let mut set = settings(2000);
    set.health.battery_floor_mv = 7000;
    let mut b = Bench::new(machine(set));
    b.m.handle_setup_battery(ms(4), Some(8391));
    b.battery = VecDeque::from([6990, 7010, 6980, 6970]);
    b.run(is_exit);
    let (step, reason) = exit_of(&b);
    // A reading is due 60 s after the last one was taken (just after its step's drive), so
    // they come at steps 240, 481, 722 and 963: the 3rd and 4th are two in a row under 7000.
    assert_eq!(step, 964);
    assert!(
        matches!(&reason, ExitReason::BatteryLow(d) if d.contains("6970 mV, under the floor of 7000 mV")),
        "{reason:?}"
    );
    assert_eq!(b.steps().len(), 964);
    // The way out commands the motors off, like every other.
    assert_eq!(b.actions.last().map(|a| a.1), Some(Action::StopMotors));
}

#[test]
fn jammed_wheels_stop_the_run_after_the_stalled_steps_and_stop_steps_do_not_count() {
    let mut set = settings(400);
    set.health.stuck_steps = 3;
    let mut b = Bench::new(machine(set));
    b.turn = 0;
    b.run(is_exit);
    let stuck: Vec<u64> = b
        .events
        .iter()
        .filter_map(|e| match e {
            RunEvent::Stuck { step, .. } => Some(*step),
            _ => None,
        })
        .collect();
    assert_eq!(stuck.len(), 1);
    let (step, reason) = exit_of(&b);
    assert_eq!(step, stuck[0] + 1);
    assert!(matches!(reason, ExitReason::Stuck(_)), "{reason:?}");
    // wander1's "stop" (action 0, the untrained greedy choice) came in between and did not
    // count: the stalled series spans more steps than the three powered ones.
    let powered = b.steps().iter().filter(|s| s.action != 0).count();
    assert_eq!(powered, 3, "only the three powered steps before the stop");
    assert!(step > 3, "stop steps in between: {step}");
}
