//! Steps that close on the reading behind the next drive (the pipelined plan).

use super::tests::{is_exit, machine, ms, settings, Bench};
use super::*;
use crate::run::controls::Control;

fn sensing(total: u64) -> Bench {
    let mut b = Bench::new(machine(settings(total)));
    b.sense = true;
    b
}

#[test]
fn a_step_learns_from_the_readings_behind_its_drive_and_the_next() {
    let mut b = sensing(3);
    // The reading behind drive 3 (step 2's) sees the left bumper; the observations never do.
    b.bump_at = Some(3);
    b.run(is_exit);
    let steps = b.steps();
    assert_eq!(steps.len(), 3, "every driven step is closed");
    // Readings behind the drives: 10, 60, 110 (the observations 0, 40, 80, 120, plus 10° a
    // drive). Steps 0 and 1 run from one reading to the next; step 2 has no drive after it
    // and closes on its observation (120).
    let deltas: Vec<i32> = steps.iter().map(|s| s.left_delta).collect();
    assert_eq!(deltas, vec![50, 50, 10]);
    // Step 1's s′ is the reading behind drive 3: the bumper, whatever the observation saw.
    assert_eq!(steps[1].next_state, 1);
    assert!(steps[1].obs.left_bumper);
    assert_eq!(steps[1].reward, -0.2);
    // Step 2 was chosen from the observation (no contact) but starts where its drive took
    // effect: the bumper.
    assert_eq!(steps[2].state, 1);
    assert_eq!(b.m.agent().steps(), 3);
    assert!(matches!(
        b.events.last(),
        Some(RunEvent::Exit { step: 3, .. })
    ));
}

#[test]
fn the_boundary_work_follows_the_drive_whose_reading_closed_the_step() {
    let mut b = sensing(3);
    b.run(is_exit);
    // At the boundary of 254 ms: drive first, then the keep-alive that opens the boundary work.
    let acts: Vec<Action> = b
        .actions_between(ms(254), ms(260))
        .into_iter()
        .map(|(_, a)| a)
        .collect();
    assert!(
        matches!(
            acts.as_slice(),
            [
                Action::Drive { .. },
                Action::KeepAlive,
                Action::CheckConfig,
                Action::ReadControls,
                ..
            ]
        ),
        "{acts:?}"
    );
    // The drive stays on the boundary.
    assert!(b
        .actions
        .iter()
        .any(|(t, a)| *t == ms(254) && matches!(a, Action::Drive { .. })));
}

#[test]
fn a_stop_read_behind_a_drive_keeps_every_closed_step_and_drops_the_new_one() {
    let mut b = sensing(10);
    // The controls are read once per boundary: the third read asks to stop.
    b.controls = [None, None, Some(Control::Stop)].into();
    b.run(is_exit);
    let steps = b.steps();
    // Boundaries at 254 (closes step 0), 504 (step 1), 754 (step 2, then the stop): the drive
    // of step 3 went out but the step is not counted.
    assert_eq!(steps.len(), 3);
    assert_eq!(b.m.agent().steps(), 3);
    assert!(matches!(
        b.events.last(),
        Some(RunEvent::Exit {
            step: 3,
            reason: ExitReason::Stopped,
            ..
        })
    ));
}

#[test]
fn a_lost_reading_closes_the_step_on_its_observation() {
    let mut b = sensing(3);
    b.run(|e| matches!(e, RunEvent::Step(r) if r.step == 0));
    // The next drive comes back without its reading (a lost reply).
    b.sense = false;
    b.run(is_exit);
    let steps = b.steps();
    assert_eq!(steps.len(), 3);
    // Step 1 ran from the reading behind its drive (60) to its observation (80).
    assert_eq!(steps[1].left_delta, 20);
    // Step 2 from that observation to its own (120).
    assert_eq!(steps[2].left_delta, 40);
}

#[test]
fn a_failed_drive_still_closes_the_step_before_it() {
    let mut b = sensing(3);
    // The second drive fails: the link is lost.
    b.fail = [(2, super::tests::lost())].into();
    b.run(|e| matches!(e, RunEvent::Reconnected { .. }));
    let steps = b.steps();
    assert_eq!(steps.len(), 1, "step 0 is complete and recorded");
    assert_eq!(
        steps[0].left_delta, 30,
        "from its drive's reading (10) to its observation (40)"
    );
}
