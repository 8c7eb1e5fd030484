#![allow(clippy::unwrap_used)]
//! Back-to-back telegrams on the virtual brick as the LEGO firmware handles them (one
//! telegram per 1 ms pass per interface; a Bluetooth reply finding both UART transmit slots
//! busy is dropped, `d_bt.r` `BTSendMsg`; USB never drops), how the host survives a dropped
//! reply (a timeout on that read, the link still usable, no later reply taken for it), the
//! `drop-back-to-back` fault, the pipelining probe, and the link model's extra delay. All on
//! the virtual clock.

use std::sync::Arc;
use std::time::Duration;

use nxt_learn::brick::{Brick, BrickError, BrickOptions};
use nxt_learn::clock::{Clock, SharedClock, VirtualClock};
use nxt_learn::link::sim::SimLink;
use nxt_learn::link::{Link, LinkError, LinkKind};
use nxt_learn::pipeline::{self, PipelineMode, ProbeStore, Target};
use nxt_learn::sim::firmware::{Interface, SimOptions, VirtualBrick};
use nxt_learn::sim::link_model::LinkModelKind;

use crate::common;

/// READ IO MAP of the Output module: offset 0, `n` bytes.
fn read_output(n: u16) -> Vec<u8> {
    let mut t = vec![0x01, 0x94, 0x01, 0x00, 0x02, 0x00, 0x00, 0x00];
    t.extend_from_slice(&n.to_le_bytes());
    t
}

fn sim_link(model: LinkModelKind, faults: &[&str]) -> (SimLink, Arc<VirtualClock>) {
    common::sim_link(model, faults, 5)
}

fn brick(model: LinkModelKind, faults: &[&str], pipeline: bool) -> (Brick, SharedClock) {
    let sim = SimOptions {
        robot: common::still_robot(),
        seed: 9,
        ..SimOptions::default()
    };
    let bopts = BrickOptions {
        pipeline,
        ..BrickOptions::default()
    };
    let (mut b, clock) = common::sim_brick(
        sim,
        |o| {
            o.seed = 9;
            o.sim.link_model = model;
            o.pipeline = Some(true);
            o.sim.faults = faults.iter().map(|f| f.parse().unwrap()).collect();
        },
        bopts,
    );
    b.setup().unwrap();
    (b, clock)
}

#[test]
fn telegrams_arriving_together_are_served_one_per_pass_in_order() {
    let mut b = VirtualBrick::new(SimOptions::default()).unwrap();
    let at = Duration::from_millis(5);
    let ids: Vec<u64> = [0x0B_u8, 0x88, 0x0B]
        .iter()
        .map(|&op| {
            let ty = if op == 0x88 { 0x01 } else { 0x00 };
            b.receive(at, Interface::Bluetooth, vec![ty, op])
        })
        .collect();
    b.run_until(Duration::from_millis(20));
    let replies: Vec<_> = std::iter::from_fn(|| b.poll_reply_full()).collect();
    assert_eq!(replies.len(), 3);
    for (i, r) in replies.iter().enumerate() {
        assert_eq!(r.id, ids[i], "replies in arrival order");
        assert_eq!(
            r.produced,
            at + Duration::from_millis(i as u64),
            "one per pass"
        );
    }
    assert_eq!(replies[1].bytes[1], 0x88);
}

#[test]
fn a_third_full_size_reply_in_a_row_is_dropped_on_bluetooth_but_never_on_usb() {
    // Three 119-byte READ IO MAP replies (≈2.8 ms each on the 460.8 kbaud UART), one per pass:
    // the first sends, the second waits in the next slot, the third finds both busy.
    let mut bt = VirtualBrick::new(SimOptions::default()).unwrap();
    let at = Duration::from_millis(3);
    for _ in 0..3 {
        bt.receive(at, Interface::Bluetooth, read_output(119));
    }
    bt.run_until(Duration::from_millis(30));
    let got: Vec<_> = std::iter::from_fn(|| bt.poll_reply_full()).collect();
    assert_eq!(got.len(), 2, "the third reply is dropped");
    assert_eq!(got[0].queued, Duration::ZERO);
    assert!(
        got[1].queued > Duration::ZERO,
        "the second waited behind the first"
    );
    assert_eq!(bt.dropped_replies(), 1);

    let mut usb = VirtualBrick::new(SimOptions::default()).unwrap();
    for _ in 0..3 {
        usb.receive(at, Interface::Usb, read_output(55));
    }
    usb.run_until(Duration::from_millis(30));
    assert_eq!(std::iter::from_fn(|| usb.poll_reply_full()).count(), 3);
    assert_eq!(usb.dropped_replies(), 0);
}

#[test]
fn a_dropped_pipelined_reply_is_a_timeout_and_the_link_goes_on() {
    let (mut l, clock) = sim_link(LinkModelKind::Bluetooth, &[]);
    let t0 = clock.now();
    let batch = vec![read_output(119), read_output(119), read_output(119)];
    match l.exchange_pipelined(&batch) {
        Err(LinkError::Timeout { .. }) => {}
        other => panic!("expected a timeout, got {other:?}"),
    }
    let waited = clock.now() - t0;
    assert!(
        waited >= Duration::from_secs(1) && waited < Duration::from_millis(1100),
        "one timeout, no hang: {waited:?}"
    );
    // The link still answers, and with the right reply.
    let r = l.exchange(&[0x00, 0x0B]).unwrap().unwrap();
    assert_eq!(&r[..3], &[0x02, 0x0B, 0x00]);
    // The observation's own batch (36 + 27 data bytes and an LSREAD) fits the two slots.
    let obs = vec![read_output(36), read_output(27), vec![0x00, 0x10, 0x03]];
    let replies = l.exchange_pipelined(&obs).unwrap();
    assert_eq!(replies.len(), 3);
    assert_eq!(replies[0].as_ref().unwrap().len(), 3 + 6 + 36);
    assert_eq!(replies[1].as_ref().unwrap().len(), 3 + 6 + 27);
    assert_eq!(replies[2].as_ref().unwrap()[1], 0x10);
}

#[test]
fn drop_back_to_back_breaks_pipelined_observations_only() {
    let (mut b, clock) = brick(LinkModelKind::Bluetooth, &["drop-back-to-back"], true);
    let t0 = clock.now();
    match b.observe() {
        Err(BrickError::Link(LinkError::Timeout { .. })) => {}
        other => panic!("a pipelined observation must time out, got {other:?}"),
    }
    assert!(
        clock.now() - t0 < Duration::from_millis(1200),
        "bounded by the timeout"
    );
    b.set_pipeline(false);
    for _ in 0..5 {
        let o = b.observe().unwrap();
        assert!(o.sonar_ok);
        assert_eq!(o.round_trips, 3);
    }
}

#[test]
fn the_probe_passes_on_the_firmware_model_and_fails_with_the_fault() {
    let (mut good, _) = brick(LinkModelKind::Bluetooth, &[], false);
    let rec = pipeline::probe(&mut good, 40, LinkKind::Bluetooth, "00:16:53:00:00:01");
    assert!(rec.ok, "{rec:?}");
    assert_eq!(rec.passed, 40);
    let (p, s) = (rec.pipelined_ms.unwrap(), rec.one_at_a_time_ms.unwrap());
    assert!(p < s, "pipelined {p} ms should beat one at a time {s} ms");
    assert!(
        !good.pipelined(),
        "the probe leaves the brick as it found it"
    );

    let (mut bad, _) = brick(LinkModelKind::Bluetooth, &["drop-back-to-back"], false);
    let rec = pipeline::probe(&mut bad, 40, LinkKind::Bluetooth, "00:16:53:00:00:02");
    assert!(!rec.ok);
    assert_eq!(rec.passed, 0);
    assert!(
        rec.detail.contains("pipelined observation 1 of 40"),
        "{}",
        rec.detail
    );
    assert!(rec.detail.contains("no reply within"), "{}", rec.detail);

    // Stored and read back, the failed probe sends a run to the three-round-trip plan.
    let dir = tempfile::tempdir().unwrap();
    let store = ProbeStore::in_dir(dir.path());
    store.put(&rec).unwrap();
    let stored = store.get("00:16:53:00:00:02").unwrap().unwrap();
    let c = pipeline::decide(
        PipelineMode::Auto,
        Target::Brick {
            transport: LinkKind::Bluetooth,
            bt_address: "00:16:53:00:00:02",
            probe: Some(&stored),
        },
    );
    assert!(!c.pipelined);
    assert!(c.reason.contains("pipelining not reliable"), "{}", c.reason);
}

#[test]
fn an_extra_link_delay_adds_two_trips_to_a_round_trip() {
    let rtt = |model: LinkModelKind| {
        let (mut l, clock) = sim_link(model, &[]);
        let t0 = clock.now();
        for _ in 0..20 {
            l.exchange(&[0x00, 0x0B]).unwrap().unwrap();
        }
        (clock.now() - t0) / 20
    };
    let plain = rtt(LinkModelKind::Bluetooth);
    let slow = rtt("bluetooth+40ms".parse().unwrap());
    let extra = slow - plain;
    // Same seed, same jitter: exactly 2 × 40 ms more per round trip.
    assert_eq!(extra, Duration::from_millis(80), "{plain:?} vs {slow:?}");
    // The brick still sees Bluetooth (119-byte IO map reads).
    let (l, _) = sim_link("bluetooth+40ms".parse().unwrap(), &[]);
    assert_eq!(l.max_iomap_read(), 119);
}
