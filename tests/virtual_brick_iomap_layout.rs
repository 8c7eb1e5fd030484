#![allow(clippy::unwrap_used)]
//! The virtual brick's IO maps, read through READ IO MAP over Bluetooth (bytes only), agree
//! with the offsets and module table of `nxt_protocol::iomap` that the host side reads them by.

use std::time::Duration;

use nxt_learn::sim::firmware::{Interface, SimOptions, VirtualBrick};
use nxt_protocol::iomap::{self, input, lowspeed, output, ui};

fn ask(b: &mut VirtualBrick, t: &[u8]) -> Option<Vec<u8>> {
    b.receive(b.now(), Interface::Bluetooth, t.to_vec());
    while b.pending(Interface::Bluetooth) > 0 {
        b.run_pass();
    }
    // A real host has the reply only after the UART sent it (≈2.8 ms for 128 bytes); asking
    // again sooner would find both transmit slots busy and lose the reply, as the firmware does.
    let drained = b.now() + Duration::from_millis(3);
    b.run_until(drained);
    b.poll_reply().map(|(_, _, r)| r)
}

/// A whole IO map, in ≤ 119-byte reads.
fn read_map(b: &mut VirtualBrick, module: u32, size: u16) -> Vec<u8> {
    let mut out = Vec::new();
    let mut off = 0u16;
    while off < size {
        let n = (size - off).min(119);
        let mut t = vec![0x01, 0x94];
        t.extend_from_slice(&module.to_le_bytes());
        t.extend_from_slice(&off.to_le_bytes());
        t.extend_from_slice(&n.to_le_bytes());
        let r = ask(b, &t).unwrap();
        assert_eq!(r[2], 0x00, "read {module:#x} at {off}");
        out.extend_from_slice(&r[9..]);
        off += n;
    }
    out
}

fn u16_at(m: &[u8], off: u16) -> u16 {
    let i = usize::from(off);
    u16::from_le_bytes([m[i], m[i + 1]])
}

fn u32_at(m: &[u8], off: u16) -> u32 {
    let i = usize::from(off);
    u32::from_le_bytes([m[i], m[i + 1], m[i + 2], m[i + 3]])
}

#[test]
fn module_table_matches_the_protocol_crate() {
    let mut b = VirtualBrick::new(SimOptions::default()).unwrap();
    let mut first = vec![0x01, 0x90];
    first.extend_from_slice(b"*.*\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0\0");
    let mut rep = ask(&mut b, &first).unwrap();
    let mut seen = Vec::new();
    while rep[2] == 0x00 {
        let end = rep[4..24].iter().position(|&c| c == 0).unwrap();
        let name = String::from_utf8(rep[4..4 + end].to_vec()).unwrap();
        let id = u32::from_le_bytes([rep[24], rep[25], rep[26], rep[27]]);
        let size = u16::from_le_bytes([rep[32], rep[33]]);
        seen.push((id, name, size));
        rep = ask(&mut b, &[0x01, 0x91, 0x00]).unwrap();
    }
    let want: Vec<_> = iomap::MODULES
        .iter()
        .map(|m| (m.id, m.name.to_string(), m.iomap_size))
        .collect();
    let mut seen_sorted = seen.clone();
    seen_sorted.sort();
    let mut want_sorted = want.clone();
    want_sorted.sort();
    assert_eq!(seen_sorted, want_sorted);
}

#[test]
fn output_input_lowspeed_and_ui_fields_sit_at_the_protocol_offsets() {
    let mut b = VirtualBrick::new(SimOptions::default()).unwrap();
    // B: power -40, ON|BRAKE|REGULATED, speed regulation, turn 7, RUNNING, limit 0x01020304.
    let mut set = vec![0x80, 0x04, 0x01, (-40i8) as u8, 0x07, 0x01, 7, 0x20];
    set.extend_from_slice(&0x0102_0304u32.to_le_bytes());
    assert_eq!(ask(&mut b, &set), None);
    // Sensor 3 (index 2): SWITCH, BOOLEAN; sensor 4: LOWSPEED_9V.
    assert_eq!(ask(&mut b, &[0x80, 0x05, 0x02, 0x01, 0x20]), None);
    assert_eq!(ask(&mut b, &[0x80, 0x05, 0x03, 0x0B, 0x00]), None);
    b.run_until(b.now() + Duration::from_millis(300));

    let out = read_map(&mut b, iomap::OUTPUT, output::SIZE);
    let f = |field| output::field(1, field);
    assert_eq!(out[usize::from(f(output::SPEED))] as i8, -40);
    assert_eq!(out[usize::from(f(output::MODE))], 0x07);
    assert_eq!(out[usize::from(f(output::REG_MODE))], 0x01);
    assert_eq!(out[usize::from(f(output::SYNC_TURN))], 7);
    assert_eq!(out[usize::from(f(output::RUN_STATE))], 0x20);
    assert_eq!(u32_at(&out, f(output::TACHO_LIMIT)), 0x0102_0304);
    assert_eq!(
        [
            out[usize::from(f(output::REG_P))],
            out[usize::from(f(output::REG_I))],
            out[usize::from(f(output::REG_D))]
        ],
        output::DEFAULT_PID
    );
    let st = ask(&mut b, &[0x00, 0x06, 0x01]).unwrap();
    let tacho = i32::from_le_bytes([st[13], st[14], st[15], st[16]]);
    assert!(tacho < -5, "B runs backwards: {tacho}");
    let in_map = u32_at(&out, f(output::TACHO_COUNT)) as i32;
    assert!(
        (in_map - tacho).abs() < 5,
        "TachoCnt {in_map} vs GETOUTPUTSTATE {tacho}"
    );
    assert_eq!(
        out[usize::from(f(output::ACTUAL_SPEED))] as i8,
        b.motor_state(1).actual_pwm
    );

    let inp = read_map(&mut b, iomap::INPUT, input::SIZE);
    let g = |p, field| usize::from(input::field(p, field));
    assert_eq!(
        (inp[g(2, input::SENSOR_TYPE)], inp[g(2, input::SENSOR_MODE)]),
        (0x01, 0x20)
    );
    assert_eq!(inp[g(2, input::INVALID_DATA)] & 1, 0);
    assert_eq!(inp[g(2, input::SENSOR_BOOLEAN)], 0);
    assert_eq!(u16_at(&inp, input::field(2, input::AD_RAW)), 1023);
    assert_eq!(inp[g(3, input::SENSOR_TYPE)], 0x0B);

    // LowSpeed: an LSWRITE shows up in the channel state and, once done, in the in-buffer.
    let w = ask(&mut b, &[0x00, 0x0F, 0x03, 0x02, 0x08, 0x02, 0x08]).unwrap();
    assert_eq!(w[2], 0x00);
    let ls = read_map(&mut b, iomap::LOWSPEED, lowspeed::SIZE);
    let state = ls[usize::from(lowspeed::CHANNEL_STATE) + 3];
    assert_ne!(
        state,
        lowspeed::channel_state::IDLE,
        "busy right after LSWRITE"
    );
    b.run_until(b.now() + Duration::from_millis(20));
    let ls = read_map(&mut b, iomap::LOWSPEED, lowspeed::SIZE);
    assert_eq!(
        ls[usize::from(lowspeed::CHANNEL_STATE) + 3],
        lowspeed::channel_state::IDLE
    );
    let base = usize::from(lowspeed::in_buf(3));
    assert_eq!(&ls[base..base + 4], b"LEGO");
    assert_eq!(ls[base + usize::from(lowspeed::IN_PTR)], 8);
    assert_eq!(ls[base + usize::from(lowspeed::OUT_PTR)], 0);

    let u = read_map(&mut b, iomap::UI, ui::SIZE);
    let bat = ask(&mut b, &[0x00, 0x0B]).unwrap();
    assert_eq!(
        u16_at(&u, ui::BATTERY_VOLTAGE),
        u16::from_le_bytes([bat[3], bat[4]])
    );
    assert_eq!(u[usize::from(ui::SLEEP_TIMEOUT)], 10);
}
