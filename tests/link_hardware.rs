#![allow(clippy::unwrap_used)]
//! Checks against a real NXT, skipped unless asked for: set `NXT_LEARN_TEST_PORT` to a port
//! (`usb`, `bt:/dev/rfcomm0`, `COM5`) and run
//! `NXT_LEARN_TEST_PORT=usb cargo test --test integration link_hardware -- --ignored --test-threads 1`.
//! The robot must stand with its wheels off the ground: the test turns them briefly.

use std::time::Duration;

use nxt_learn::brick::{Brick, BrickOptions};
use nxt_learn::clock::WallClock;
use nxt_learn::link::{self, LinkSelector, OpenOptions};
use nxt_learn::robot::RobotConfig;

/// The brick at `NXT_LEARN_TEST_PORT`, or `None` (saying the test skips) when it is not set.
fn hardware_brick() -> Option<Brick> {
    let Ok(port) = std::env::var("NXT_LEARN_TEST_PORT") else {
        eprintln!("NXT_LEARN_TEST_PORT not set; skipping");
        return None;
    };
    let selector: LinkSelector = port.parse().unwrap();
    let clock = WallClock::shared();
    let link = link::open(&selector, &OpenOptions::new(clock.clone())).unwrap();
    let ports = RobotConfig::load("robot").unwrap().ports;
    Some(Brick::new(link, clock, ports, BrickOptions::default()))
}

#[test]
#[ignore = "needs a real NXT: set NXT_LEARN_TEST_PORT"]
fn real_brick_observation_matches_the_reference_path() {
    let Some(mut b) = hardware_brick() else {
        return;
    };
    let info = b.setup().unwrap();
    eprintln!("{info:?}");
    let batched = b.observe().unwrap();
    let reference = b.observe_one_by_one().unwrap();
    eprintln!("batched {batched:?}\nreference {reference:?}");
    assert!(batched.round_trips <= 4, "{batched:?}");
    assert_eq!(batched.left_bumper, reference.left_bumper);
    assert_eq!(batched.right_bumper, reference.right_bumper);
    assert_eq!(batched.left_tacho, reference.left_tacho);
    assert_eq!(batched.right_tacho, reference.right_tacho);
}

#[test]
#[ignore = "needs a real NXT with its wheels off the ground: set NXT_LEARN_TEST_PORT"]
fn real_brick_stops_after_the_host_goes_silent() {
    let Some(mut b) = hardware_brick() else {
        return;
    };
    b.setup().unwrap();
    for _ in 0..8 {
        b.drive(50, 50).unwrap();
        b.observe().unwrap();
        std::thread::sleep(Duration::from_millis(250));
    }
    std::thread::sleep(Duration::from_millis(1500));
    let a = b.observe().unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let c = b.observe().unwrap();
    b.stop().unwrap();
    assert!((c.left_tacho - a.left_tacho).abs() <= 3, "{a:?} {c:?}");
}
