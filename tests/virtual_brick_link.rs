#![allow(clippy::unwrap_used)]
//! The virtual brick through the sim link on a virtual clock, bytes only: a robot facing a
//! wall in scenario A sees it on the sonar, drives into it until the bumpers press, and then
//! the body stops while the wheels slip. Also the link model's timing, pipelining and faults.

use std::sync::Arc;
use std::time::Duration;

use nxt_learn::clock::{Clock, VirtualClock};
use nxt_learn::link::sim::SimLink;
use nxt_learn::link::{Link, LinkError, OpenOptions};
use nxt_learn::sim::firmware::SimOptions;
use nxt_learn::sim::link_model::LinkModelKind;
use nxt_learn::sim::world::Pose;

use crate::common::{self, i32_at};

fn link(model: LinkModelKind, faults: &[&str]) -> (SimLink, Arc<VirtualClock>) {
    common::sim_link(model, faults, 3)
}

/// Sonar distance over I²C the nxt-python way: LSWRITE, poll LSGETSTATUS, LSREAD.
fn sonar_cm(l: &mut SimLink, port: u8) -> u8 {
    let w = l
        .exchange(&[0x00, 0x0F, port, 0x02, 0x01, 0x02, 0x42])
        .unwrap()
        .unwrap();
    assert_eq!(w, vec![0x02, 0x0F, 0x00]);
    for _ in 0..30 {
        let st = l.exchange(&[0x00, 0x0E, port]).unwrap().unwrap();
        if st[2] == 0x00 && st[3] >= 1 {
            break;
        }
        assert_eq!(st[2], 0x20, "unexpected LSGETSTATUS {st:02x?}");
    }
    let rd = l.exchange(&[0x00, 0x10, port]).unwrap().unwrap();
    assert_eq!((rd[2], rd[3]), (0x00, 1), "LSREAD {rd:02x?}");
    rd[4]
}

fn touch(l: &mut SimLink, port: u8) -> bool {
    let v = l.exchange(&[0x00, 0x07, port]).unwrap().unwrap();
    assert_eq!(v[4], 1, "touch data valid");
    i16::from_le_bytes([v[12], v[13]]) == 1
}

#[test]
fn facing_a_wall_sonar_then_bumpers_then_wheels_slip() {
    let (mut l, clock) = link(LinkModelKind::Bluetooth, &[]);
    let robot = SimOptions::default().robot;
    let (p, w) = (robot.ports, l.brick_mut());
    // Scenario A is a 70 × 70 cm box: face the top wall from 30 cm below it.
    w.world_mut()
        .set_pose(Pose::new(35.0, 40.0, std::f64::consts::FRAC_PI_2));
    let truth = w.world().sonar_true_cm().unwrap();
    for port in [p.right_bumper, p.left_bumper] {
        assert_eq!(l.exchange(&[0x80, 0x05, port, 0x01, 0x20]).unwrap(), None);
    }
    assert_eq!(
        l.exchange(&[0x80, 0x05, p.sonar, 0x0B, 0x00]).unwrap(),
        None
    );
    clock.sleep_until(clock.now() + Duration::from_millis(100));
    let d = sonar_cm(&mut l, p.sonar);
    assert!(
        (f64::from(d) - truth).abs() <= 3.0,
        "sonar {d} cm, geometry {truth:.1} cm"
    );
    assert!((10..=40).contains(&d), "sonar {d} cm");
    assert!(!touch(&mut l, p.right_bumper) && !touch(&mut l, p.left_bumper));

    // Forward, both wheels, running forever.
    for port in [p.right_wheel, p.left_wheel] {
        let t = [0x80, 0x04, port, 60, 0x01, 0x00, 0x00, 0x20, 0, 0, 0, 0];
        assert_eq!(l.exchange(&t).unwrap(), None);
    }
    let start = clock.now();
    let mut pressed = false;
    while clock.now() - start < Duration::from_secs(5) {
        clock.sleep_until(clock.now() + Duration::from_millis(50));
        if touch(&mut l, p.right_bumper) || touch(&mut l, p.left_bumper) {
            pressed = true;
            break;
        }
    }
    assert!(pressed, "bumpers never pressed");
    let near = sonar_cm(&mut l, p.sonar);
    assert!(near < d, "sonar {near} cm at the wall, {d} cm before");

    // Pushing against the wall: the body stays put while the tacho keeps counting.
    let tacho = |l: &mut SimLink| {
        i32_at(
            &l.exchange(&[0x00, 0x06, p.right_wheel]).unwrap().unwrap(),
            13,
        )
    };
    clock.sleep_until(clock.now() + Duration::from_millis(300));
    let y0 = l.brick_mut().world().pose().y_cm;
    let c0 = tacho(&mut l);
    clock.sleep_until(clock.now() + Duration::from_secs(1));
    let c1 = tacho(&mut l);
    let y1 = l.brick_mut().world().pose().y_cm;
    assert!((y1 - y0).abs() < 0.5, "body moved {y0:.2} → {y1:.2} cm");
    assert!(c1 - c0 > 100, "wheels slip: tacho {c0} → {c1}");
}

#[test]
fn bluetooth_round_trip_is_30_to_60_ms_and_usb_a_few_ms() {
    for (model, lo, hi) in [
        (LinkModelKind::Bluetooth, 26, 62),
        (LinkModelKind::Usb, 1, 4),
        (LinkModelKind::None, 0, 2),
    ] {
        let (mut l, clock) = link(model, &[]);
        for _ in 0..20 {
            let t0 = clock.now();
            let r = l.exchange(&[0x00, 0x0B]).unwrap().unwrap();
            assert_eq!(&r[..3], &[0x02, 0x0B, 0x00]);
            let rtt = (clock.now() - t0).as_millis();
            assert!((lo..=hi).contains(&rtt), "{model}: rtt {rtt} ms");
        }
    }
}

#[test]
fn pipelined_reads_cost_about_one_round_trip() {
    let (mut l, clock) = link(LinkModelKind::Bluetooth, &[]);
    let ts: Vec<Vec<u8>> = (0..3).map(|p| vec![0x00, 0x06, p]).collect();
    assert!(l.can_pipeline());
    let t0 = clock.now();
    let rs = l.exchange_pipelined(&ts).unwrap();
    let cost = (clock.now() - t0).as_millis();
    assert!(cost <= 65, "pipelined 3 reads took {cost} ms");
    for (i, r) in rs.iter().enumerate() {
        let r = r.as_ref().unwrap();
        assert_eq!((r[1], r[3]), (0x06, i as u8));
    }
}

#[test]
fn no_reply_telegrams_cost_only_the_send_and_apply_later() {
    let (mut l, clock) = link(LinkModelKind::Bluetooth, &[]);
    let t0 = clock.now();
    let set = [0x80, 0x04, 0x01, 50, 0x01, 0x00, 0x00, 0x20, 0, 0, 0, 0];
    assert_eq!(l.exchange(&set).unwrap(), None);
    let cost = clock.now() - t0;
    assert!(
        cost >= Duration::from_millis(5) && cost <= Duration::from_millis(8),
        "{cost:?}"
    );
    clock.sleep_until(clock.now() + Duration::from_millis(500));
    let r = l.exchange(&[0x00, 0x06, 0x01]).unwrap().unwrap();
    assert!(i32_at(&r, 13) > 50, "motor ran meanwhile");
}

#[test]
fn faults_drop_corrupt_delay_and_disconnect() {
    let (mut l, clock) = link(
        LinkModelKind::Usb,
        &[
            "drop-reply@2",
            "corrupt@3:2",
            "delay@4:200",
            "disconnect@5000",
        ],
    );
    assert!(l.exchange(&[0x00, 0x0B]).unwrap().is_some());
    let t0 = clock.now();
    let e = l.exchange(&[0x00, 0x0B]).unwrap_err();
    assert!(matches!(e, LinkError::Timeout { .. }), "{e}");
    assert!(
        clock.now() - t0 >= Duration::from_secs(1),
        "waited the timeout"
    );
    let r = l.exchange(&[0x00, 0x0B]).unwrap().unwrap();
    assert_eq!(r[2], 0xFF, "status byte flipped");
    let t0 = clock.now();
    assert!(l.exchange(&[0x00, 0x0B]).unwrap().is_some());
    assert!(clock.now() - t0 >= Duration::from_millis(200));
    clock.sleep_until(Duration::from_secs(6));
    for _ in 0..2 {
        let e = l.exchange(&[0x00, 0x0B]).unwrap_err();
        assert!(matches!(e, LinkError::Disconnected(_)), "{e}");
    }
}

#[test]
fn sim_open_by_selector_answers_common_commands() {
    let clock = VirtualClock::shared();
    let o = OpenOptions::new(clock);
    let mut l = nxt_learn::link::sim::open(None, &o).unwrap();
    assert_eq!(l.kind(), nxt_learn::link::LinkKind::Sim);
    assert!(l.describe().contains("scenario-a"));
    assert_eq!(
        l.exchange(&[0x01, 0x88]).unwrap().unwrap()[3..],
        [0x7C, 0x01, 0x1F, 0x01]
    );
    assert!(nxt_learn::link::sim::virtual_brick(&mut l).is_some());
    let bad = nxt_learn::link::sim::open(
        Some("no-such-world"),
        &OpenOptions::new(VirtualClock::shared()),
    );
    let msg = bad.err().unwrap().to_string();
    assert!(msg.contains("no-such-world"), "{msg}");
}
