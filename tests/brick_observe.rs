#![allow(clippy::unwrap_used)]
//! The batched observation against the virtual brick (virtual clock, seeded): at most three
//! reply round trips under the bluetooth link model, one when pipelined, and the same values
//! as the one-sensor-at-a-time reference path — in free space and pressed against a wall.
//! The sonar's measurement noise is switched off so that two reads of a robot standing still
//! must agree; everything else is the thesis robot in scenario A.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use nxt_learn::brick::{Brick, BrickOptions, Observation};
use nxt_learn::clock::SharedClock;
use nxt_learn::link::{Link, LinkError, LinkKind};
use nxt_learn::sim::firmware::SimOptions;
use nxt_learn::sim::link_model::LinkModelKind;

use crate::common;

fn brick(model: LinkModelKind, pipeline: bool, seed: u64) -> (Brick, SharedClock) {
    brick_with(model, pipeline, seed, 0.0)
}

fn brick_with(model: LinkModelKind, pipeline: bool, seed: u64, nack: f64) -> (Brick, SharedClock) {
    let sim = SimOptions {
        robot: common::still_robot(),
        seed,
        i2c_nack_probability: nack,
        ..SimOptions::default()
    };
    let bopts = BrickOptions {
        pipeline,
        ..BrickOptions::default()
    };
    common::sim_brick(
        sim,
        |o| {
            o.seed = seed;
            o.sim.link_model = model;
            o.pipeline = Some(pipeline);
        },
        bopts,
    )
}

fn same_values(a: &Observation, b: &Observation) {
    assert_eq!(a.left_bumper, b.left_bumper, "left bumper: {a:?} vs {b:?}");
    assert_eq!(
        a.right_bumper, b.right_bumper,
        "right bumper: {a:?} vs {b:?}"
    );
    assert_eq!(a.sonar_cm, b.sonar_cm, "sonar: {a:?} vs {b:?}");
    assert_eq!(a.sonar_ok, b.sonar_ok, "sonar ok: {a:?} vs {b:?}");
    assert_eq!(a.left_tacho, b.left_tacho, "left tacho: {a:?} vs {b:?}");
    assert_eq!(a.right_tacho, b.right_tacho, "right tacho: {a:?} vs {b:?}");
}

fn wait(clock: &SharedClock, d: Duration) {
    clock.sleep_until(clock.now() + d);
}

#[test]
fn bluetooth_observation_takes_at_most_three_round_trips_and_matches_one_by_one() {
    let (mut b, clock) = brick(LinkModelKind::Bluetooth, false, 7);
    b.setup().unwrap();
    for _ in 0..5 {
        let batched = b.observe().unwrap();
        assert!(batched.round_trips <= 3, "{batched:?}");
        assert!(batched.sonar_ok, "{batched:?}");
        let reference = b.observe_one_by_one().unwrap();
        assert!(reference.round_trips >= 7, "{reference:?}");
        same_values(&batched, &reference);
        wait(&clock, Duration::from_millis(250));
    }
}

#[test]
fn values_match_when_pressed_against_a_wall() {
    let (mut b, clock) = brick(LinkModelKind::Bluetooth, false, 3);
    b.setup().unwrap();
    let mut pressed = None;
    for _ in 0..400 {
        b.drive(60, 60).unwrap();
        wait(&clock, Duration::from_millis(250));
        let o = b.observe().unwrap();
        assert!(o.round_trips <= 3, "{o:?}");
        if o.left_bumper || o.right_bumper {
            pressed = Some(o);
            break;
        }
    }
    let pressed = pressed.expect("the robot never reached a wall in scenario A");
    assert!(
        pressed.left_tacho > 0 && pressed.right_tacho > 0,
        "{pressed:?}"
    );
    b.brake().unwrap();
    wait(&clock, Duration::from_secs(1));
    let batched = b.observe().unwrap();
    let reference = b.observe_one_by_one().unwrap();
    same_values(&batched, &reference);
    assert!(batched.left_bumper || batched.right_bumper, "{batched:?}");
}

#[test]
fn pipelined_observation_is_one_round_trip_with_the_same_values() {
    let (mut b, clock) = brick(LinkModelKind::Bluetooth, true, 11);
    b.setup().unwrap();
    wait(&clock, Duration::from_millis(100));
    let piped = b.observe().unwrap();
    assert_eq!(piped.round_trips, 1, "{piped:?}");
    let reference = b.observe_one_by_one().unwrap();
    same_values(&piped, &reference);
}

/// What [`Noted`] saw: each telegram's command byte, and a READ IO MAP's module.
type Seen = Arc<Mutex<Vec<(u8, u32)>>>;

/// A set-up brick over the bluetooth model whose telegrams are noted from here on.
fn noted_brick(pipeline: bool) -> (Brick, Seen) {
    let (b, clock) = brick(LinkModelKind::Bluetooth, pipeline, 7);
    let seen = Arc::new(Mutex::new(Vec::new()));
    let ports = common::robot().ports;
    let noted = Noted {
        inner: b.into_link(),
        seen: seen.clone(),
    };
    let opts = BrickOptions {
        pipeline,
        ..BrickOptions::default()
    };
    let mut b = Brick::new(Box::new(noted), clock, ports, opts);
    b.setup().unwrap();
    seen.lock().unwrap().clear();
    (b, seen)
}

/// The pipelined observation's telegrams as [`noted`] sees them: the LSWRITE, three
/// KEEPALIVEs, the wheels' and the bumpers' READ IO MAPs (modules 0x00020001, 0x00030001) and
/// the LSREAD.
const PIPELINED_OBSERVATION: [(u8, u32); 7] = [
    (0x0F, 0),
    (0x0D, 0),
    (0x0D, 0),
    (0x0D, 0),
    (0x94, 0x0002_0001),
    (0x94, 0x0003_0001),
    (0x10, 0),
];

/// A telegram's command byte, and a READ IO MAP's module (it follows the command byte).
fn noted(t: &[u8]) -> (u8, u32) {
    let module = match t.get(2..6) {
        Some(m) if t[1] == 0x94 => u32::from_le_bytes([m[0], m[1], m[2], m[3]]),
        _ => 0,
    };
    (t[1], module)
}

/// Wraps a link and notes each telegram's command byte, and a READ IO MAP's module.
struct Noted {
    inner: Box<dyn Link>,
    seen: Seen,
}

impl Link for Noted {
    fn exchange(&mut self, t: &[u8]) -> Result<Option<Vec<u8>>, LinkError> {
        self.seen.lock().unwrap().push(noted(t));
        self.inner.exchange(t)
    }
    fn exchange_pipelined(
        &mut self,
        telegrams: &[Vec<u8>],
    ) -> Result<Vec<Option<Vec<u8>>>, LinkError> {
        // One entry per write: a batch shows as its telegrams between two (0xFF, n) marks.
        let n = telegrams.len() as u32;
        self.seen.lock().unwrap().push((0xFF, n));
        self.seen
            .lock()
            .unwrap()
            .extend(telegrams.iter().map(|t| noted(t)));
        self.inner.exchange_pipelined(telegrams)
    }
    fn can_pipeline(&self) -> bool {
        self.inner.can_pipeline()
    }
    fn kind(&self) -> LinkKind {
        self.inner.kind()
    }
    fn describe(&self) -> String {
        self.inner.describe()
    }
}

/// Pipelined, the whole observation is one write: the sonar's LSWRITE, three KEEPALIVEs that
/// hold the LSREAD back a pass each (the brick serves one telegram per pass, and the I²C
/// transfer needs 6), the wheels' and the bumpers' READ IO MAPs, the LSREAD. Over the bluetooth
/// model it is one reply wait every time and the LSREAD never finds the transfer pending.
#[test]
fn pipelined_observation_is_one_write_whose_lsread_comes_after_the_transfer() {
    let (mut b, seen) = noted_brick(true);
    let o = b.observe().unwrap();
    let mut write = vec![(0xFF, 7)];
    write.extend(PIPELINED_OBSERVATION);
    assert_eq!(seen.lock().unwrap().clone(), write);
    assert_eq!((o.round_trips, o.sonar_late), (1, false), "{o:?}");
    for _ in 0..200 {
        let o = b.observe().unwrap();
        assert_eq!((o.round_trips, o.sonar_late), (1, false), "{o:?}");
        assert!(o.sonar_ok, "{o:?}");
    }
}

/// Pipelined, a drive carries a reading of every sensor behind its two commands, in the same
/// write; without pipelining it is the two commands alone and no reading.
#[test]
fn a_pipelined_drive_carries_a_reading_of_every_sensor_behind_its_commands() {
    let (mut b, seen) = noted_brick(true);
    let r = b.drive_and_sense(50, 50).unwrap().expect("a reading");
    assert_eq!((r.round_trips, r.sonar_ok), (1, true), "{r:?}");
    let set = 0x04;
    let mut write = vec![(0xFF, 9), (set, 0), (set, 0)];
    write.extend(PIPELINED_OBSERVATION);
    assert_eq!(seen.lock().unwrap().clone(), write);
    let (mut b, seen) = noted_brick(false);
    assert_eq!(b.drive_and_sense(50, 50).unwrap(), None);
    assert_eq!(seen.lock().unwrap().clone(), [(set, 0), (set, 0)]);
}

/// The probe sends what a run sends: every second pipelined reading is a drive's write (both
/// wheels at power 0), and the motors are turned off after it.
#[test]
fn the_probe_pipelines_the_drive_write_too_and_leaves_the_motors_off() {
    let (mut b, seen) = noted_brick(true);
    let out = nxt_learn::pipeline::probe(&mut b, 4, LinkKind::Bluetooth, "00:16:53:00:00:01");
    assert!(out.ok, "{out:?}");
    let seen = seen.lock().unwrap().clone();
    let set = (0x04, 0);
    let drive_writes = seen
        .windows(2)
        .filter(|w| w[0] == (0xFF, 9) && w[1] == set)
        .count();
    assert_eq!(drive_writes, 2, "{seen:x?}");
    assert_eq!(seen[seen.len() - 2..], [set, set], "{seen:x?}");
}

/// The reading behind a drive chose nothing: the virtual brick's sense-to-act gap still runs
/// from the observation that chose the next drive, not from the reading 200 ms before it.
#[test]
fn the_reading_behind_a_drive_starts_no_sense_to_act_gap() {
    let (mut b, clock) = brick(LinkModelKind::Bluetooth, true, 7);
    b.setup().unwrap();
    let gap = |b: &mut Brick| {
        let vb = nxt_learn::link::sim::virtual_brick(b.link_mut()).unwrap();
        vb.sense_to_act().unwrap()
    };
    for _ in 0..20 {
        b.drive_and_sense(50, 50).unwrap().expect("a reading");
        clock.sleep_until(clock.now() + Duration::from_millis(150));
        b.observe().unwrap();
        b.drive_and_sense(50, 50).unwrap().expect("a reading");
        let g = gap(&mut b);
        // One observation's round trip and the drive's trip: well under 100 ms.
        assert!(g < Duration::from_millis(100), "{g:?}");
        assert!(g > Duration::from_millis(20), "{g:?}");
    }
}

/// Read one at a time, the wheels go last: the bumpers' READ IO MAP (module 0x00030001) with
/// the sonar's LSWRITE just before it, the LSREAD, then the Output module's (0x00020001).
#[test]
fn three_round_trips_read_the_bumpers_and_sonar_first_and_the_wheels_last() {
    let (mut b, seen) = noted_brick(false);
    let o = b.observe().unwrap();
    assert_eq!(o.round_trips, 3, "{o:?}");
    let seen = seen.lock().unwrap().clone();
    let (lswrite, lsread, read_io_map) = (0x0F, 0x10, 0x94);
    let (input, output) = (0x0003_0001, 0x0002_0001);
    assert_eq!(
        seen,
        [
            (lswrite, 0),
            (read_io_map, input),
            (lsread, 0),
            (read_io_map, output)
        ],
        "{seen:x?}"
    );
}

#[test]
fn usb_timing_reads_the_sonar_after_its_transfer_and_still_matches() {
    let (mut b, _clock) = brick(LinkModelKind::Usb, false, 5);
    b.setup().unwrap();
    let batched = b.observe().unwrap();
    assert!(batched.sonar_ok, "{batched:?}");
    let reference = b.observe_one_by_one().unwrap();
    same_values(&batched, &reference);
}

#[test]
fn counters_add_up() {
    let (mut b, _clock) = brick(LinkModelKind::None, false, 1);
    b.setup().unwrap();
    let before = b.stats();
    let o = b.observe().unwrap();
    let after = b.stats();
    assert_eq!(after.exchanges - before.exchanges, o.exchanges as u64);
    assert_eq!(after.round_trips - before.round_trips, o.round_trips as u64);
    // The LSWRITE that starts the sonar transaction has no reply.
    assert_eq!(o.exchanges, o.round_trips + 1, "{o:?}");
}

#[test]
fn a_flaky_i2c_bus_is_retried_not_fatal() {
    let (mut b, clock) = brick_with(LinkModelKind::Bluetooth, false, 9, 0.3);
    b.setup().unwrap();
    let mut ok = 0;
    let mut restarted = 0;
    for _ in 0..40 {
        let o = b.observe().unwrap();
        restarted += (o.round_trips > 3) as u32;
        if o.sonar_ok {
            ok += 1;
            assert_ne!(o.sonar_cm, 0, "{o:?}");
        } else {
            assert_eq!(o.sonar_cm, 255, "{o:?}");
        }
        wait(&clock, Duration::from_millis(250));
    }
    // With 30 % NACKs and 3 restarts, nearly every read should get through.
    assert!(ok >= 35, "only {ok} of 40 sonar reads succeeded");
    assert!(
        restarted > 0,
        "no transaction was ever restarted: is the bus really flaky?"
    );
}

#[test]
fn far_apart_ports_on_a_clamping_link_split_the_reads() {
    // Wheels on A and C: their counts span 68 bytes, more than USB's 55-byte READ IO MAP.
    let mut robot = common::still_robot();
    robot.ports.left_wheel = 0;
    robot.ports.right_wheel = 2;
    robot.ports.left_bumper = 0;
    robot.ports.right_bumper = 1;
    let sim = SimOptions {
        robot,
        ..SimOptions::default()
    };
    let (mut b, clock) = common::sim_brick(
        sim,
        |o| o.sim.link_model = LinkModelKind::Usb,
        BrickOptions::default(),
    );
    b.setup().unwrap();
    b.drive(50, 50).unwrap();
    wait(&clock, Duration::from_millis(500));
    b.brake().unwrap();
    wait(&clock, Duration::from_secs(1));
    let first = b.observe().unwrap();
    let second = b.observe().unwrap();
    assert!(
        second.left_tacho > 100 && second.right_tacho > 100,
        "{second:?}"
    );
    // Two output reads, one input read, one LSREAD (plus pending polls on USB timing): the
    // link reports the brick's 55-byte clamp up front, so even the first observation splits.
    assert!(
        first.round_trips >= 4 && second.round_trips >= 4,
        "{first:?} {second:?}"
    );
    let reference = b.observe_one_by_one().unwrap();
    same_values(&second, &reference);
}
