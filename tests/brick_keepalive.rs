#![allow(clippy::unwrap_used)]
//! Keep-alive on the virtual brick (virtual clock, sleep timeout 2 min): calling
//! `keep_alive_if_due` every step keeps the brick awake for ten minutes; without it the brick
//! powers off (no other command resets its sleep timer).

use std::time::Duration;

use nxt_learn::brick::{Brick, BrickOptions};
use nxt_learn::clock::SharedClock;
use nxt_learn::sim::firmware::SimOptions;

use crate::common;

fn brick() -> (Brick, SharedClock) {
    let sim = SimOptions {
        robot: common::robot(),
        sleep_timeout_min: 2,
        ..SimOptions::default()
    };
    common::sim_brick(
        sim,
        |o| o.timeout = Duration::from_millis(200),
        BrickOptions::default(),
    )
}

#[test]
fn keep_alive_keeps_the_brick_awake() {
    let (mut b, clock) = brick();
    let info = b.setup().unwrap();
    assert_eq!(info.sleep_timeout, Duration::from_secs(120));
    let start = clock.now();
    while clock.now() < start + Duration::from_secs(600) {
        b.keep_alive_if_due().unwrap();
        b.observe().unwrap();
        clock.sleep_until(clock.now() + Duration::from_millis(250));
    }
    assert!(!nxt_learn::link::sim::virtual_brick(b.link_mut())
        .unwrap()
        .is_asleep());
}

#[test]
fn without_keep_alive_the_brick_falls_asleep() {
    let (mut b, clock) = brick();
    b.setup().unwrap();
    let start = clock.now();
    let mut failed = false;
    while clock.now() < start + Duration::from_secs(300) {
        if b.observe().is_err() {
            failed = true;
            break;
        }
        clock.sleep_until(clock.now() + Duration::from_millis(250));
    }
    assert!(
        failed,
        "the brick never slept: the keep-alive test above proves nothing"
    );
    assert!(nxt_learn::link::sim::virtual_brick(b.link_mut())
        .unwrap()
        .is_asleep());
}
