#![allow(clippy::unwrap_used)]
//! The safety tacho limit on the virtual brick (virtual clock): a fresh drive command every
//! 250 ms keeps the wheels turning without a pause, the brick's tacho target stays a bounded
//! distance ahead of the wheel however long the robot drives, and once the host goes silent
//! the wheels stop within about a second.

use std::time::Duration;

use nxt_learn::brick::{Brick, BrickOptions};
use nxt_learn::clock::{SharedClock, VirtualClock};
use nxt_learn::link::{self, LinkSelector, OpenOptions};
use nxt_learn::sim::link_model::LinkModelKind;

use crate::common;

const RUNNING: u8 = 0x20;

fn brick(opts: BrickOptions) -> (Brick, SharedClock) {
    let clock = VirtualClock::shared();
    let mut o = OpenOptions::new(clock.clone());
    o.seed = 4;
    o.sim.link_model = LinkModelKind::Bluetooth;
    let link = link::open(&"sim:open".parse::<LinkSelector>().unwrap(), &o).unwrap();
    let ports = common::robot().ports;
    (Brick::new(link, clock.clone(), ports, opts), clock)
}

fn motor(b: &mut Brick, port: u8) -> nxt_learn::sim::firmware::output::MotorSnapshot {
    nxt_learn::link::sim::virtual_brick(b.link_mut())
        .unwrap()
        .motor_state(port)
}

/// Drive `steps` steps at `power`, checking continuous motion; returns the last tacho counts.
fn drive_steps(b: &mut Brick, clock: &SharedClock, power: i8, steps: u32) -> (i32, i32) {
    let ports = b.ports();
    let mut start = clock.now();
    let mut last = b.observe().unwrap();
    for step in 0..steps {
        b.drive(power, power).unwrap();
        start += Duration::from_millis(250);
        clock.sleep_until(start);
        let o = b.observe().unwrap();
        for port in [ports.left_wheel, ports.right_wheel] {
            let m = motor(b, port);
            assert_eq!(
                m.run_state, RUNNING,
                "step {step}: wheel {port} stopped: {m:?}"
            );
            let ahead = (m.target - m.tacho_count) * power.signum() as i32;
            // Never more than about two steps' worth of rotation ahead.
            assert!(ahead <= 400, "step {step}: target runs away: {m:?}");
        }
        if step > 4 {
            let dl = (o.left_tacho - last.left_tacho) * power.signum() as i32;
            let dr = (o.right_tacho - last.right_tacho) * power.signum() as i32;
            assert!(
                dl > 40 && dr > 40,
                "step {step}: wheels hesitated ({dl}, {dr})"
            );
        }
        last = o;
    }
    (last.left_tacho, last.right_tacho)
}

#[test]
fn driving_is_continuous_and_silence_stops_the_wheels_within_a_second() {
    let (mut b, clock) = brick(BrickOptions::default());
    b.setup().unwrap();
    drive_steps(&mut b, &clock, 75, 120);
    // Reverse too: the target must follow the direction change.
    drive_steps(&mut b, &clock, -60, 40);
    // The host goes silent now.
    let silent = clock.now();
    clock.sleep_until(silent + Duration::from_millis(1200));
    let a = b.observe().unwrap();
    clock.sleep_until(silent + Duration::from_millis(2500));
    let c = b.observe().unwrap();
    // Stopped: at most a degree or two of settling after 1.2 s.
    assert!(
        (a.left_tacho - c.left_tacho).abs() <= 2 && (a.right_tacho - c.right_tacho).abs() <= 2,
        "wheels still turning 1.2 s after the last command: {a:?} {c:?}"
    );
    let ports = b.ports();
    for port in [ports.left_wheel, ports.right_wheel] {
        let m = motor(&mut b, port);
        assert_ne!(m.run_state, RUNNING, "{m:?}");
    }
}

#[test]
fn without_a_safety_limit_a_silent_host_leaves_the_robot_running() {
    // The control experiment: shows the test above can fail.
    let (mut b, clock) = brick(BrickOptions {
        safety_tacho_limit: None,
        ..BrickOptions::default()
    });
    b.setup().unwrap();
    drive_steps(&mut b, &clock, 75, 8);
    let silent = clock.now();
    clock.sleep_until(silent + Duration::from_millis(1200));
    let a = b.observe().unwrap();
    clock.sleep_until(silent + Duration::from_millis(2500));
    let c = b.observe().unwrap();
    assert!(c.left_tacho > a.left_tacho + 100, "{a:?} {c:?}");
}

#[test]
fn the_host_model_of_the_target_matches_the_firmware() {
    let (mut b, clock) = brick(BrickOptions::default());
    b.setup().unwrap();
    let ports = b.ports();
    let mut t = clock.now();
    for (i, power) in [50i8, 50, 80, -40, -40, 0, 30, 100, 100]
        .into_iter()
        .enumerate()
    {
        let o = b.observe().unwrap();
        let before = motor(&mut b, ports.left_wheel).target;
        b.drive(power, power).unwrap();
        t += Duration::from_millis(250);
        clock.sleep_until(t);
        let _ = b.observe().unwrap();
        let m = motor(&mut b, ports.left_wheel);
        let margin = (350 * power.unsigned_abs() as i32 / 100).max(20);
        // The new target lies `margin` past the last observed count, or one degree past the
        // old target when that is already further (a limit is never 0: 0 means forever).
        let expected = match power.signum() {
            1 => (o.left_tacho + margin).max(before + 1),
            -1 => (o.left_tacho - margin).min(before - 1),
            _ => before,
        };
        assert_eq!(
            m.target, expected,
            "command {i} (power {power}): before {o:?}, after {m:?}"
        );
    }
}
