#![allow(clippy::unwrap_used)]
//! The virtual brick driven through bytes only: each command's reply layout and the firmware's
//! error codes, the touch sensor's validity, the ultrasonic I²C sequence, tacho counters and
//! limits, IO maps and the sleep timer. Time is the brick's own (virtual) pass clock.

use std::time::Duration;

use nxt_learn::sim::firmware::{Interface, SimOptions};

use crate::common::{i32_at, TelegramRig as Rig};

const MS: Duration = Duration::from_millis(1);

fn set_output(port: u8, power: i8, mode: u8, reg: u8, run: u8, limit: u32) -> Vec<u8> {
    let mut v = vec![0x80, 0x04, port, power as u8, mode, reg, 0, run];
    v.extend_from_slice(&limit.to_le_bytes());
    v
}

#[test]
fn versions_battery_device_info_and_keepalive() {
    let mut r = Rig::new();
    assert_eq!(
        r.ask(&[0x01, 0x88]).unwrap(),
        vec![0x02, 0x88, 0x00, 0x7C, 0x01, 0x1F, 0x01]
    );
    let bat = r.ask(&[0x00, 0x0B]).unwrap();
    assert_eq!(&bat[..3], &[0x02, 0x0B, 0x00]);
    let mv = u16::from_le_bytes([bat[3], bat[4]]);
    assert!((8300..=8400).contains(&mv), "battery {mv} mV");
    // Readings are whole 13.848 mV steps.
    let steps = f64::from(mv) / 13.848;
    assert!(
        (steps - steps.round()).abs() * 13.848 < 1.0,
        "{mv} is not on a step"
    );
    let info = r.ask(&[0x01, 0x9B]).unwrap();
    assert_eq!(info.len(), 33);
    assert_eq!(&info[3..7], b"NXT\0");
    assert_eq!(&info[18..21], &[0x00, 0x16, 0x53]);
    assert_eq!(info[24], 0);
    let ka = r.ask(&[0x00, 0x0D]).unwrap();
    assert_eq!(ka, vec![0x02, 0x0D, 0x00, 0xC0, 0x27, 0x09, 0x00]);
}

#[test]
fn program_commands_unknown_opcodes_and_type_bytes() {
    let mut r = Rig::new();
    assert_eq!(r.ask(&[0x00, 0x01]).unwrap(), vec![0x02, 0x01, 0xEC]);
    let mut start = vec![0x00, 0x00];
    start.extend_from_slice(b"prog.rxe\0\0\0\0\0\0\0\0\0\0\0\0");
    assert_eq!(r.ask(&start).unwrap(), vec![0x02, 0x00, 0xC0]);
    let name = r.ask(&[0x00, 0x11]).unwrap();
    assert_eq!(name.len(), 23);
    assert_eq!(name[2], 0xEC);
    let msg = r.ask(&[0x00, 0x13, 0x00, 0x00, 0x01]).unwrap();
    assert_eq!((msg.len(), msg[2]), (64, 0xEC));
    assert_eq!(
        r.ask(&[0x00, 0x09, 0x03, 0x02, 0x41, 0x00]).unwrap()[2],
        0xEC
    );
    assert_eq!(r.ask(&[0x00, 0x12]).unwrap(), vec![0x02, 0x12, 0xBE]);
    assert_eq!(r.ask(&[0x00, 0x77]).unwrap(), vec![0x02, 0x77, 0xBE]);
    // No reply for 0x80/0x81, even on error; other type bytes are ignored.
    assert_eq!(r.ask(&[0x80, 0x77]), None);
    assert_eq!(r.ask(&[0x81, 0x88]), None);
    assert_eq!(r.ask(&[0x05, 0x0B]), None);
    assert_eq!(r.ask(&[0x02, 0x0B]), None);
    assert_eq!(r.ask(&[0x00]), None);
    assert_eq!(r.ask(&[0x80, 0x03, 0xB8, 0x01, 0xE8, 0x03]), None);
}

#[test]
fn bad_ports_get_illegal_value_with_the_firmware_sizes() {
    let mut r = Rig::new();
    let out = r.ask(&[0x00, 0x06, 0x03]).unwrap();
    assert_eq!(out.len(), 25);
    assert_eq!(out[2], 0xC0);
    assert!(out[3..].iter().all(|&b| b == 0));
    let inp = r.ask(&[0x00, 0x07, 0x04]).unwrap();
    assert_eq!((inp.len(), inp[2]), (16, 0xC0));
    assert_eq!(r.ask(&[0x00, 0x0E, 0x04]).unwrap(), vec![0x02, 0x0E, 0xC0]);
    assert_eq!(r.ask(&[0x00, 0x10, 0x04]).unwrap(), vec![0x02, 0x10, 0xC0]);
    assert_eq!(
        r.ask(&[0x00, 0x0A, 0xFF, 0x01]).unwrap(),
        vec![0x02, 0x0A, 0xC0]
    );
    assert_eq!(
        r.ask(&[0x00, 0x05, 0x04, 0x01, 0x20]).unwrap(),
        vec![0x02, 0x05, 0xC0]
    );
    let mut all = set_output(0xFF, 0, 0, 0, 0, 0);
    all[0] = 0x00;
    assert_eq!(r.ask(&all).unwrap(), vec![0x02, 0x04, 0x00]);
    all[2] = 3;
    assert_eq!(r.ask(&all).unwrap(), vec![0x02, 0x04, 0xC0]);
}

#[test]
fn touch_valid_after_type_change_and_at_once_after_mode_change() {
    let mut r = Rig::new();
    // Thesis robot: bumpers on inputs 2 and 3 (index 1, 2); released in the open.
    r.send(&[0x80, 0x05, 0x01, 0x01, 0x20]);
    let v = r.ask(&[0x00, 0x07, 0x01]).unwrap();
    assert_eq!(v.len(), 16);
    assert_eq!(
        (v[3], v[4], v[6], v[7]),
        (1, 0, 0x01, 0x20),
        "invalid right after a type change"
    );
    r.wait(25 * MS);
    let v = r.ask(&[0x00, 0x07, 0x01]).unwrap();
    assert_eq!(v[4], 1, "valid after ~20 ms");
    let raw = u16::from_le_bytes([v[8], v[9]]);
    assert!(raw > 460, "released raw {raw}");
    assert_eq!(i16::from_le_bytes([v[12], v[13]]), 0);
    // Mode-only change: valid again within the same pass.
    r.send(&[0x80, 0x05, 0x01, 0x01, 0x00]);
    let v = r.ask(&[0x00, 0x07, 0x01]).unwrap();
    assert_eq!((v[4], v[7]), (1, 0x00));
    assert_eq!(r.ask(&[0x00, 0x08, 0x01]).unwrap(), vec![0x02, 0x08, 0x00]);
}

/// LSWRITE on `port` with reply, returning the status.
fn ls_write(r: &mut Rig, port: u8, tx: &[u8], rx: u8) -> u8 {
    let mut t = vec![0x00, 0x0F, port, tx.len() as u8, rx];
    t.extend_from_slice(tx);
    r.ask(&t).unwrap()[2]
}

#[test]
fn ultrasonic_i2c_sequence_with_pending_and_not_ready() {
    let mut r = Rig::new();
    let s = 3u8; // sonar on input 4
                 // Not an I²C port yet.
    assert_eq!(ls_write(&mut r, s, &[0x02, 0x42], 1), 0xE0);
    assert_eq!(
        r.ask(&[0x00, 0x0E, s]).unwrap(),
        vec![0x02, 0x0E, 0xE0, 0x00]
    );
    r.send(&[0x80, 0x05, s, 0x0B, 0x00]);
    // Still invalid for ~20 ms after the type change.
    assert_eq!(ls_write(&mut r, s, &[0x02, 0x42], 1), 0xE0);
    r.wait(100 * MS);
    assert_eq!(
        r.ask(&[0x00, 0x0E, s]).unwrap(),
        vec![0x02, 0x0E, 0x00, 0x00]
    );
    // Version string.
    assert_eq!(ls_write(&mut r, s, &[0x02, 0x00], 8), 0x00);
    // Busy: a second write is refused with 0xE0 (not 0x20).
    assert_eq!(ls_write(&mut r, s, &[0x02, 0x00], 8), 0xE0);
    let mut pending = 0;
    loop {
        let st = r.ask(&[0x00, 0x0E, s]).unwrap();
        if st[2] == 0x20 && st[3] == 0 {
            pending += 1;
            assert!(pending < 30, "transfer never finished");
            continue;
        }
        assert_eq!(st[3], 8, "bytes ready");
        break;
    }
    // LSWRITE pass + the bytes on the bus: several pending polls before the data is there.
    assert!(pending >= 3, "only {pending} pending polls");
    let rd = r.ask(&[0x00, 0x10, s]).unwrap();
    assert_eq!(rd.len(), 20);
    assert_eq!((rd[2], rd[3]), (0x00, 8));
    assert_eq!(&rd[4..12], b"V1.0\0\0\0\0");
    // Consumed: a second read has nothing.
    let rd = r.ask(&[0x00, 0x10, s]).unwrap();
    assert_eq!((rd.len(), rd[2], rd[3]), (20, 0x00, 0));
    // A distance (continuous mode is the power-up default).
    r.wait(50 * MS);
    assert_eq!(ls_write(&mut r, s, &[0x02, 0x42], 1), 0x00);
    r.wait(10 * MS);
    assert_eq!(
        r.ask(&[0x00, 0x0E, s]).unwrap(),
        vec![0x02, 0x0E, 0x00, 0x01]
    );
    let rd = r.ask(&[0x00, 0x10, s]).unwrap();
    assert_eq!((rd[2], rd[3]), (0x00, 1));
    assert!(rd[4] > 0, "distance {}", rd[4]);
    // Two answers without a read in between are appended.
    assert_eq!(ls_write(&mut r, s, &[0x02, 0x08], 4), 0x00);
    r.wait(10 * MS);
    assert_eq!(ls_write(&mut r, s, &[0x02, 0x10], 5), 0x00);
    r.wait(10 * MS);
    let rd = r.ask(&[0x00, 0x10, s]).unwrap();
    assert_eq!(rd[3], 9);
    assert_eq!(&rd[4..13], b"LEGOSonar");
    // Wrong address: NACK → 0xDD, sticky until the next write.
    assert_eq!(ls_write(&mut r, s, &[0x04, 0x42], 1), 0x00);
    r.wait(15 * MS);
    assert_eq!(
        r.ask(&[0x00, 0x0E, s]).unwrap(),
        vec![0x02, 0x0E, 0xDD, 0x00]
    );
    r.wait(15 * MS);
    assert_eq!(r.ask(&[0x00, 0x10, s]).unwrap(), {
        let mut v = vec![0x02, 0x10, 0xDD, 0x00];
        v.resize(20, 0);
        v
    });
    assert_eq!(
        ls_write(&mut r, s, &[0x02, 0x42], 1),
        0x00,
        "a write in ERROR is accepted"
    );
    // Too long.
    assert_eq!(ls_write(&mut r, s, &[0x02; 17], 1), 0xED);
    assert_eq!(ls_write(&mut r, s, &[0x02, 0x42], 17), 0xED);
}

#[test]
fn lsread_error_reply_is_short_when_bytes_are_left() {
    let mut r = Rig::new();
    let s = 3u8;
    r.send(&[0x80, 0x05, s, 0x0B, 0x00]);
    r.wait(100 * MS);
    assert_eq!(ls_write(&mut r, s, &[0x02, 0x42], 1), 0x00);
    r.wait(10 * MS);
    // Switch the port away from I²C: status 0xE0, the unread byte still counted.
    r.send(&[0x80, 0x05, s, 0x00, 0x00]);
    r.wait(30 * MS);
    let rd = r.ask(&[0x00, 0x10, s]).unwrap();
    assert_eq!((rd[2], rd[3]), (0xE0, 1));
    assert_eq!(rd.len(), 4 + 15);
}

#[test]
fn tacho_limit_stops_and_coasts_past_the_target() {
    let mut r = Rig::new();
    let b = 1u8;
    r.send(&set_output(b, 75, 0x01, 0, 0x20, 360));
    let s = r.output_state(b);
    assert_eq!(s.len(), 25);
    assert_eq!((s[3], s[4] as i8, s[5], s[8]), (b, 75, 0x01, 0x20));
    assert_eq!(u32::from_le_bytes([s[9], s[10], s[11], s[12]]), 360);
    let mut stopped_at = None;
    for _ in 0..400 {
        r.wait(10 * MS);
        let s = r.output_state(b);
        if s[8] == 0x00 {
            stopped_at = Some(i32_at(&s, 13));
            break;
        }
    }
    let stopped_at = stopped_at.expect("RunState never went IDLE");
    assert!(stopped_at >= 360, "stopped at {stopped_at}");
    r.wait(1000 * MS);
    let s = r.output_state(b);
    let end = i32_at(&s, 13);
    assert!(end > 365, "coast overshoot expected, ended at {end}");
    assert!(end < 500, "overshoot too large: {end}");
    assert_eq!(r.b.motor_state(b).actual_pwm, 0, "PWM decayed to 0");
    // The three counters agree until a reset.
    assert_eq!(i32_at(&s, 17), end);
    assert_eq!(i32_at(&s, 21), end);
    // A second limited move is relative to the old target (360), not to where it coasted.
    r.send(&set_output(b, 75, 0x01, 0, 0x20, 360));
    assert_eq!(r.b.motor_state(b).target, 720);
}

#[test]
fn counter_resets_relative_absolute_and_update_reset_count() {
    let mut r = Rig::new();
    let c = 2u8;
    r.send(&set_output(c, 60, 0x01, 0, 0x20, 0));
    r.wait(500 * MS);
    let s = r.output_state(c);
    let n = i32_at(&s, 13);
    assert!(n > 100, "moved {n}");
    // Relative: BlockTachoCount only.
    assert_eq!(
        r.ask(&[0x00, 0x0A, c, 0x01]).unwrap(),
        vec![0x02, 0x0A, 0x00]
    );
    let s = r.output_state(c);
    assert!(i32_at(&s, 13) >= n);
    assert!(i32_at(&s, 17).abs() < 5, "block {}", i32_at(&s, 17));
    assert!(i32_at(&s, 21) >= n);
    // Absolute: RotationCount only.
    assert_eq!(
        r.ask(&[0x00, 0x0A, c, 0x00]).unwrap(),
        vec![0x02, 0x0A, 0x00]
    );
    let s = r.output_state(c);
    assert!(i32_at(&s, 13) >= n);
    assert!(i32_at(&s, 21).abs() < 5);
    // UPDATERESETCOUNT zeroes TachoCount and stops a motor running forever.
    assert_eq!(r.ask(&[0x00, 0x21, c]).unwrap(), vec![0x02, 0x21, 0x00]);
    r.wait(5 * MS);
    let s = r.output_state(c);
    assert_eq!(s[8], 0x00, "RunState IDLE after UPDATERESETCOUNT");
    assert!(i32_at(&s, 13).abs() < 20);
    assert_eq!(r.ask(&[0x00, 0x21, 3]).unwrap(), vec![0x02, 0x21, 0xC0]);
}

#[test]
fn regulated_speed_tracks_ten_degrees_per_second_per_power() {
    let mut r = Rig::new();
    let b = 1u8;
    let cmd = set_output(b, 30, 0x05, 0x01, 0x20, 0);
    r.send(&cmd);
    r.wait(1000 * MS);
    let a = i32_at(&r.output_state(b), 13);
    // The run loop re-sends the same command every 250 ms: that must not upset the regulator.
    for _ in 0..4 {
        r.send(&cmd);
        r.wait(250 * MS);
    }
    let z = i32_at(&r.output_state(b), 13);
    let rate = z - a;
    assert!(
        (270..=330).contains(&rate),
        "regulated power 30 gave {rate} °/s"
    );
}

#[test]
fn host_silent_motors_stop_by_their_tacho_limit() {
    let mut r = Rig::new();
    r.send(&set_output(1, 50, 0x01, 0, 0x20, 360));
    r.send(&set_output(2, 50, 0x01, 0, 0x20, 360));
    let t = r.t;
    r.b.run_until(t + Duration::from_secs(2));
    for p in [1u8, 2] {
        let m = r.b.motor_state(p);
        assert_eq!(m.run_state, 0x00, "port {p} still running");
        assert_eq!(m.actual_pwm, 0);
    }
    // Coasting (float) decays exponentially in the world: nearly still after 2 s, still after 3 s.
    let speeds = r.b.world().shaft_speeds_deg_s();
    assert!(
        speeds.iter().all(|s| s.abs() < 20.0),
        "wheels still turning: {speeds:?}"
    );
    r.b.run_until(t + Duration::from_secs(3));
    let speeds = r.b.world().shaft_speeds_deg_s();
    assert!(
        speeds.iter().all(|s| s.abs() < 1.0),
        "wheels still turning: {speeds:?}"
    );
}

fn read_iomap(r: &mut Rig, iface: Interface, module: u32, off: u16, n: u16) -> Vec<u8> {
    let mut t = vec![0x01, 0x94];
    t.extend_from_slice(&module.to_le_bytes());
    t.extend_from_slice(&off.to_le_bytes());
    t.extend_from_slice(&n.to_le_bytes());
    r.ask_on(iface, &t).unwrap()
}

#[test]
fn iomap_reads_clamp_by_interface_and_report_errors_full_size() {
    let mut r = Rig::new();
    r.send(&set_output(1, 40, 0x01, 0, 0x20, 0));
    r.wait(300 * MS);
    let rd = read_iomap(&mut r, Interface::Usb, 0x0002_0001, 32, 44);
    assert_eq!(rd.len(), 9 + 44);
    assert_eq!(&rd[..7], &[0x02, 0x94, 0x00, 0x01, 0x00, 0x02, 0x00]);
    assert_eq!(u16::from_le_bytes([rd[7], rd[8]]), 44);
    let st = r.output_state(1);
    // Same pass apart by one: the counts are close, and the layout matches.
    assert!((i32_at(&rd, 9) - i32_at(&st, 13)).abs() < 10);
    assert_eq!(rd[9 + 20] as i8, 40, "Speed at +20");
    assert_eq!(rd[9 + 25], 0x20, "RunState at +25");
    // Clamps: 55 on USB, 119 on Bluetooth.
    let rd = read_iomap(&mut r, Interface::Usb, 0x0002_0001, 0, 100);
    assert_eq!((rd.len(), u16::from_le_bytes([rd[7], rd[8]])), (64, 55));
    let rd = read_iomap(&mut r, Interface::Bluetooth, 0x0002_0001, 0, 100);
    assert_eq!((rd.len(), u16::from_le_bytes([rd[7], rd[8]])), (109, 100));
    // Errors keep the full size, zero-filled, with n = 0.
    let rd = read_iomap(&mut r, Interface::Usb, 0x0002_0001, 90, 20);
    assert_eq!((rd.len(), rd[2], rd[7], rd[8]), (29, 0x91, 0, 0));
    assert!(rd[9..].iter().all(|&b| b == 0));
    let rd = read_iomap(&mut r, Interface::Usb, 0x00FF_0001, 0, 10);
    assert_eq!((rd.len(), rd[2]), (19, 0x90));
    // UI battery at offset 4 equals GETBATTERYLEVEL.
    let ui = read_iomap(&mut r, Interface::Usb, 0x000C_0001, 4, 2);
    let bat = r.ask(&[0x00, 0x0B]).unwrap();
    assert_eq!(&ui[9..11], &bat[3..5]);
}

#[test]
fn iomap_write_takes_effect_through_the_flags() {
    let mut r = Rig::new();
    r.send(&set_output(1, 50, 0x01, 0, 0x20, 0));
    r.wait(300 * MS);
    assert!(i32_at(&r.output_state(1), 13) > 50);
    // Reset TachoCount of B: Flags (offset 50) = UPDATE_RESET_COUNT.
    let w = [
        0x01, 0x95, 0x01, 0x00, 0x02, 0x00, 0x32, 0x00, 0x01, 0x00, 0x08,
    ];
    assert_eq!(
        r.ask(&w).unwrap(),
        vec![0x02, 0x95, 0x00, 0x01, 0x00, 0x02, 0x00, 0x01, 0x00]
    );
    let s = r.output_state(1);
    assert!(i32_at(&s, 13).abs() < 10);
    let mut bad = w.to_vec();
    bad[6] = 100;
    assert_eq!(r.ask(&bad).unwrap()[2], 0x91);
}

#[test]
fn find_modules_in_table_order() {
    let mut r = Rig::new();
    let mut first = vec![0x01, 0x90];
    first.extend_from_slice(b"*.mod\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0");
    let mut names = Vec::new();
    let mut rep = r.ask(&first).unwrap();
    assert_eq!(r.ask(&first).unwrap()[2], 0x81, "one search at a time");
    while rep[2] == 0x00 {
        assert_eq!(rep.len(), 34);
        let end = rep[4..24].iter().position(|&c| c == 0).unwrap();
        names.push(String::from_utf8(rep[4..4 + end].to_vec()).unwrap());
        rep = r.ask(&[0x01, 0x91, 0x00]).unwrap();
    }
    assert_eq!(rep[2], 0x90);
    assert_eq!(names.len(), 11);
    assert_eq!(names[0], "Comm.mod");
    assert!(names.contains(&"Low Speed.mod".to_string()));
    assert_eq!(
        r.ask(&[0x01, 0x92, 0x07]).unwrap(),
        vec![0x02, 0x92, 0x00, 0x00]
    );
    let mut out = vec![0x01, 0x90];
    out.extend_from_slice(b"Output.mod\0\0\0\0\0\0\0\0\0\0");
    let rep = r.ask(&out).unwrap();
    assert_eq!(&rep[24..28], &[0x01, 0x00, 0x02, 0x00]);
    assert_eq!(u16::from_le_bytes([rep[32], rep[33]]), 100);
}

#[test]
fn sleeps_after_the_timeout_and_only_keepalive_resets_it() {
    let mut r = Rig::with(SimOptions {
        sleep_timeout_min: 2,
        ..SimOptions::default()
    });
    assert_eq!(
        r.ask(&[0x00, 0x0D]).unwrap()[3..7],
        120_000u32.to_le_bytes()
    );
    r.send(&set_output(1, 50, 0x01, 0, 0x20, 0));
    // Other commands do not keep it awake; a no-reply KEEPALIVE does.
    r.wait(Duration::from_secs(100));
    assert!(r.ask(&[0x00, 0x0B]).is_some());
    r.send(&[0x80, 0x0D]);
    r.wait(Duration::from_secs(100));
    assert!(
        !r.b.is_asleep(),
        "KEEPALIVE at 100 s resets the 2 min timer"
    );
    r.wait(Duration::from_secs(30));
    assert!(r.b.is_asleep());
    assert_eq!(
        r.ask(&[0x00, 0x0B]),
        None,
        "a sleeping brick answers nothing"
    );
    let m = r.b.motor_state(1);
    assert_eq!(
        (m.run_state, m.actual_pwm, m.braking),
        (0, 0, false),
        "motors coast"
    );
}

#[test]
fn i2c_on_a_port_without_a_sonar_is_nacked() {
    let mut r = Rig::new();
    // The thesis robot has its sonar on input 4; input 1 is an empty socket.
    r.send(&[0x80, 0x05, 0x00, 0x0B, 0x00]);
    r.wait(100 * MS);
    assert_eq!(ls_write(&mut r, 0, &[0x02, 0x42], 1), 0x00);
    r.wait(15 * MS);
    assert_eq!(r.ask(&[0x00, 0x0E, 0x00]).unwrap()[2], 0xDD);
}

#[test]
fn flaky_sensor_option_nacks_some_transactions() {
    let mut r = Rig::with(SimOptions {
        i2c_nack_probability: 0.5,
        seed: 11,
        ..SimOptions::default()
    });
    r.send(&[0x80, 0x05, 0x03, 0x0B, 0x00]);
    r.wait(100 * MS);
    let mut codes = Vec::new();
    for _ in 0..40 {
        assert_eq!(ls_write(&mut r, 3, &[0x02, 0x42], 1), 0x00);
        r.wait(15 * MS);
        codes.push(r.ask(&[0x00, 0x10, 0x03]).unwrap()[2]);
    }
    let bad = codes.iter().filter(|&&c| c == 0xDD).count();
    assert!((8..=32).contains(&bad), "{bad} of 40 NACKed: {codes:02x?}");
    assert!(codes.iter().all(|&c| c == 0x00 || c == 0xDD));
}

#[test]
fn one_iomap_write_starts_two_motors_in_the_same_pass() {
    let mut r = Rig::new();
    // Output offset 44..93: B's TachoLimit..C's SyncTurn, Flags = MODE|SPEED|TACHO_LIMIT.
    let rd = read_iomap(&mut r, Interface::Usb, 0x0002_0001, 44, 49);
    let mut data = rd[9..].to_vec();
    for base in [0usize, 32] {
        data[base..base + 4].copy_from_slice(&720u32.to_le_bytes()); // TachoLimit
        data[base + 6] = 0x07; // Flags
        data[base + 7] = 0x01; // Mode MOTORON
        data[base + 8] = 60; // Speed
        data[base + 13] = 0x20; // RunState RUNNING
    }
    let mut w = vec![0x01, 0x95, 0x01, 0x00, 0x02, 0x00, 44, 0x00, 49, 0x00];
    w.extend_from_slice(&data);
    assert_eq!(w.len(), 59);
    assert_eq!(r.ask(&w).unwrap()[2], 0x00);
    let (b, c) = (r.b.motor_state(1), r.b.motor_state(2));
    assert_eq!((b.run_state, c.run_state), (0x20, 0x20));
    assert_eq!((b.actual_pwm, c.actual_pwm), (60, 60));
    assert_eq!((b.target, c.target), (720, 720));
}

#[test]
fn sync_mode_keeps_two_wheels_together() {
    // B/C difference after 5 s at power 50 with the given mode and regulation.
    let drift = |mode: u8, reg: u8| {
        let mut r = Rig::new();
        for p in [1u8, 2] {
            r.send(&set_output(p, 50, mode, reg, 0x20, 0));
        }
        r.wait(5000 * MS);
        let (b, c) = (r.b.motor_state(1), r.b.motor_state(2));
        assert!(b.block_count > 1000, "moved {}", b.block_count);
        (b.block_count - c.block_count).abs()
    };
    let free = drift(0x01, 0x00);
    let synced = drift(0x05, 0x02);
    assert!(
        free > 20,
        "the world's drift bias should show unregulated: {free}"
    );
    assert!(
        synced <= 10,
        "sync drifted by {synced} (unregulated {free})"
    );
}

#[test]
fn a_synced_pair_stops_together_at_the_limit() {
    let mut r = Rig::new();
    for p in [1u8, 2] {
        r.send(&set_output(p, 60, 0x05, 0x02, 0x20, 360));
    }
    r.wait(3000 * MS);
    let (b, c) = (r.b.motor_state(1), r.b.motor_state(2));
    assert_eq!((b.run_state, c.run_state), (0x00, 0x00));
    assert!(
        b.tacho_count >= 350 && c.tacho_count >= 350,
        "{} {}",
        b.tacho_count,
        c.tacho_count
    );
    assert!(
        (b.tacho_count - c.tacho_count).abs() <= 15,
        "{} {}",
        b.tacho_count,
        c.tacho_count
    );
}

#[test]
fn battery_sags_under_load_and_drains_with_use() {
    // Drain is the battery-drain fault's; without it the charge stays (below).
    for drains in [true, false] {
        battery_under_load(drains);
    }
}

fn battery_under_load(drains: bool) {
    let mut r = Rig::new();
    r.b.set_battery_drain(drains);
    let mv = |r: &mut Rig| {
        let b = r.ask(&[0x00, 0x0B]).unwrap();
        u16::from_le_bytes([b[3], b[4]])
    };
    r.wait(500 * MS);
    let idle = mv(&mut r);
    for p in [1u8, 2] {
        r.send(&set_output(p, 100, 0x01, 0, 0x20, 0));
    }
    r.wait(Duration::from_secs(60));
    let loaded = mv(&mut r);
    assert!(
        loaded + 100 < idle,
        "no sag under load: {idle} → {loaded} mV"
    );
    for p in [1u8, 2] {
        r.send(&set_output(p, 0, 0x00, 0, 0x00, 0));
    }
    r.wait(Duration::from_secs(1));
    let rested = mv(&mut r);
    if drains {
        assert!(
            rested > loaded && rested < idle,
            "drained: {idle} → {rested} mV"
        );
    } else {
        assert_eq!(rested, idle, "no drain without the fault");
    }
}
