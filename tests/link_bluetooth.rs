#![allow(clippy::unwrap_used)]
#![cfg(unix)] // pseudo-terminals and Unix signals: nothing of this exists on Windows
//! The Bluetooth/serial link over a pseudo-terminal.
//!
//! First against a scripted brick on our own pty (the test writes the brick's bytes exactly as
//! it likes): replies split into pieces with pauses, garbage before a frame, a stale reply to
//! another opcode, silence → timeout. Then end to end against `nxt-learn virtual-brick --pty`:
//! typed operations, an injected dropped reply → timeout error, and a wrong path.

use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};
use std::thread;
use std::time::Duration;

use nxt_learn::brick::{Brick, BrickOptions};
use nxt_learn::clock::WallClock;
use nxt_learn::link::bluetooth::BluetoothLink;
use nxt_learn::link::{Link, LinkError, OpenOptions};
use nxt_learn::robot::RobotConfig;

use crate::common;
use common::PtyBrick;

/// A pty whose master side the test drives; the link opens the slave path.
struct ScriptedBrick {
    master: File,
    _slave: OwnedFd,
    path: PathBuf,
}

fn scripted() -> ScriptedBrick {
    let pty = nix::pty::openpty(None, None).unwrap();
    let path = nix::unistd::ttyname(&pty.slave).unwrap();
    ScriptedBrick {
        master: File::from(pty.master),
        _slave: pty.slave,
        path,
    }
}

fn opts(timeout_ms: u64) -> OpenOptions {
    let mut o = OpenOptions::new(WallClock::shared());
    o.timeout = Duration::from_millis(timeout_ms);
    o
}

/// Read one length-prefixed request from the master side.
fn read_request(master: &mut File) -> Vec<u8> {
    let mut len = [0u8; 2];
    master.read_exact(&mut len).unwrap();
    let mut body = vec![0u8; u16::from_le_bytes(len) as usize];
    master.read_exact(&mut body).unwrap();
    body
}

/// Serve one request by writing `pieces` with a pause between them.
fn serve(mut master: File, pieces: Vec<Vec<u8>>) -> thread::JoinHandle<Vec<u8>> {
    thread::spawn(move || {
        let req = read_request(&mut master);
        for p in pieces {
            master.write_all(&p).unwrap();
            master.flush().unwrap();
            thread::sleep(Duration::from_millis(15));
        }
        req
    })
}

const BATTERY_REPLY: [u8; 7] = [0x05, 0x00, 0x02, 0x0B, 0x00, 0x28, 0x23]; // 9000 mV

#[test]
fn a_reply_split_into_pieces_is_reassembled() {
    let b = scripted();
    let mut link = BluetoothLink::open(&b.path, &opts(1000)).unwrap();
    let pieces = vec![
        vec![0x05],
        vec![0x00, 0x02],
        vec![0x0B, 0x00, 0x28],
        vec![0x23],
    ];
    let brick = serve(b.master.try_clone().unwrap(), pieces);
    let reply = link.exchange(&[0x00, 0x0B]).unwrap().unwrap();
    assert_eq!(reply, BATTERY_REPLY[2..]);
    assert_eq!(brick.join().unwrap(), vec![0x00, 0x0B]);
}

#[test]
fn garbage_and_a_stale_reply_before_the_frame_are_skipped() {
    let b = scripted();
    let mut link = BluetoothLink::open(&b.path, &opts(1000)).unwrap();
    // Garbage with no plausible frame header in it (no length 1..=128 followed by a telegram
    // type byte): the reassembler must skip it. Garbage that happens to look like a header
    // costs that exchange a timeout instead (the protocol crate's resynchronisation rule).
    let mut noise = vec![0xFF, 0x13, 0x37, 0x42, 0x99, 0xAB];
    // A well-formed reply to another opcode (KEEPALIVE), as a late reply would be.
    noise.extend_from_slice(&[0x07, 0x00, 0x02, 0x0D, 0x00, 0xC0, 0x27, 0x09, 0x00]);
    let brick = serve(
        b.master.try_clone().unwrap(),
        vec![noise, BATTERY_REPLY.to_vec()],
    );
    let reply = link.exchange(&[0x00, 0x0B]).unwrap().unwrap();
    assert_eq!(reply, BATTERY_REPLY[2..]);
    brick.join().unwrap();
}

#[test]
fn silence_is_a_timeout_not_a_hang() {
    let b = scripted();
    let mut link = BluetoothLink::open(&b.path, &opts(150)).unwrap();
    let brick = serve(b.master.try_clone().unwrap(), Vec::new());
    let t0 = std::time::Instant::now();
    let err = link.exchange(&[0x00, 0x0B]).unwrap_err();
    assert!(matches!(err, LinkError::Timeout { .. }), "{err:?}");
    assert!(err.is_transient());
    assert!(t0.elapsed() < Duration::from_secs(5));
    brick.join().unwrap();
}

#[test]
fn no_reply_telegrams_do_not_wait() {
    let mut b = scripted();
    let mut link = BluetoothLink::open(&b.path, &opts(1000)).unwrap();
    assert_eq!(
        link.exchange(&[0x80, 0x03, 0xB8, 0x01, 0xE8, 0x03])
            .unwrap(),
        None
    );
    assert_eq!(
        read_request(&mut b.master),
        vec![0x80, 0x03, 0xB8, 0x01, 0xE8, 0x03]
    );
}

#[test]
fn a_missing_path_says_how_to_pair() {
    let err =
        BluetoothLink::open(Path::new("/dev/nxt-learn-test-missing"), &opts(100)).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, LinkError::NotFound(_)), "{err:?}");
    for want in [
        "/dev/nxt-learn-test-missing",
        "rfcomm bind",
        "COM",
        "--port sim",
    ] {
        assert!(msg.contains(want), "{msg}");
    }
}

/// A brick on the wall clock over a Bluetooth link to the pty brick `vb` (2 s timeout), the
/// link and the brick pipelining when `pipeline`. Not set up.
fn brick_over(vb: &PtyBrick, pipeline: bool) -> Brick {
    let clock = WallClock::shared();
    let mut o = OpenOptions::new(clock.clone());
    o.timeout = Duration::from_secs(2);
    let bopts = if pipeline {
        o.pipeline = Some(true);
        BrickOptions {
            pipeline: true,
            ..BrickOptions::default()
        }
    } else {
        BrickOptions::default()
    };
    let link = BluetoothLink::open(&vb.link, &o).unwrap();
    let ports = RobotConfig::load("robot").unwrap().ports;
    Brick::new(Box::new(link), clock, ports, bopts)
}

/// `nxt-learn virtual-brick --pty` in the background; killed on drop.
#[test]
fn typed_operations_work_over_the_virtual_brick_pty() {
    let vb = PtyBrick::start(&["--latency", "bluetooth", "--seed", "3"]);
    let mut brick = brick_over(&vb, false);
    let info = brick.setup().unwrap();
    assert_eq!(info.firmware.protocol, (1, 124));
    assert!(info.battery_mv > 6000, "{info:?}");
    let obs = brick.observe().unwrap();
    assert!(obs.round_trips <= 3, "{obs:?}");
    assert!(obs.sonar_ok, "{obs:?}");
    brick.drive(40, 40).unwrap();
    brick.stop().unwrap();
}

#[test]
fn a_dropped_reply_is_a_timeout_error_and_the_link_recovers() {
    let vb = PtyBrick::start(&["--latency", "none", "--fault", "drop-reply@2"]);
    let mut link = BluetoothLink::open(&vb.link, &opts(300)).unwrap();
    assert!(link.exchange(&[0x00, 0x0B]).unwrap().is_some());
    let err = link.exchange(&[0x00, 0x0B]).unwrap_err();
    assert!(matches!(err, LinkError::Timeout { .. }), "{err:?}");
    // The next exchange is answered normally.
    let reply = link.exchange(&[0x00, 0x0B]).unwrap().unwrap();
    assert_eq!(&reply[..3], &[0x02, 0x0B, 0x00]);
}

#[test]
fn pipelined_exchanges_come_back_in_order() {
    let vb = PtyBrick::start(&["--latency", "bluetooth"]);
    let mut o = opts(2000);
    o.pipeline = Some(true);
    let mut link = BluetoothLink::open(&vb.link, &o).unwrap();
    assert!(link.can_pipeline());
    let batch = vec![
        vec![0x00, 0x0B],       // GETBATTERYLEVEL
        vec![0x80, 0x0D],       // KEEPALIVE, no reply
        vec![0x01, 0x88],       // GETFIRMWAREVERSION
        vec![0x00, 0x0D],       // KEEPALIVE
        vec![0x00, 0x07, 0x01], // GETINPUTVALUES S2
    ];
    let replies = link.exchange_pipelined(&batch).unwrap();
    let opcodes: Vec<Option<u8>> = replies.iter().map(|r| r.as_ref().map(|r| r[1])).collect();
    assert_eq!(
        opcodes,
        vec![Some(0x0B), None, Some(0x88), Some(0x0D), Some(0x07)]
    );
}

#[test]
fn pipelining_is_off_unless_asked_for() {
    let b = scripted();
    let link = BluetoothLink::open(&b.path, &opts(100)).unwrap();
    assert!(!link.can_pipeline());
}

#[test]
fn a_pipelined_observation_over_the_pty_is_one_round_trip() {
    let vb = PtyBrick::start(&["--latency", "bluetooth", "--seed", "5"]);
    let mut brick = brick_over(&vb, true);
    brick.setup().unwrap();
    let obs = brick.observe().unwrap();
    assert_eq!(obs.round_trips, 1, "{obs:?}");
    assert!(obs.sonar_ok, "{obs:?}");
}

/// Issue 18 item 3: a second process reading the same tty (ModemManager does this to rfcomm
/// ports) can take the reply between the link's poll and its read. The exchange must still end
/// by its deadline (with whatever error) instead of blocking in `read` forever.
#[test]
fn a_competing_reader_cannot_block_the_link_past_its_timeout() {
    if std::process::Command::new("cat")
        .arg("--version")
        .output()
        .is_err()
    {
        println!("SKIPPED: competing reader (no `cat` on PATH)");
        return;
    }
    let vb = PtyBrick::start(&["--latency", "none"]);
    let target = std::fs::read_link(&vb.link).unwrap();
    let mut thief = std::process::Command::new("cat")
        .arg(&target)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Give `cat` time to open the pty and sit in its read.
    thread::sleep(Duration::from_millis(200));
    let (tx, rx) = std::sync::mpsc::channel();
    let path = vb.link.clone();
    thread::spawn(move || {
        let mut link = match BluetoothLink::open(&path, &opts(300)) {
            Ok(l) => l,
            Err(e) => {
                let _ = tx.send(Err(format!("open: {e}")));
                return;
            }
        };
        // Many exchanges: each is a fresh race between the thief and the link for the reply.
        for _ in 0..30 {
            let t0 = std::time::Instant::now();
            let res = link.exchange(&[0x00, 0x0B]);
            let _ = tx.send(Ok((t0.elapsed(), format!("{res:?}"))));
        }
    });
    let mut answered = 0;
    let mut timed_out = 0;
    for i in 0..30 {
        // 300 ms timeout: 5 s is far past anything but a hang.
        match rx.recv_timeout(Duration::from_secs(5)) {
            Ok(Ok((took, res))) => {
                assert!(
                    took < Duration::from_secs(3),
                    "exchange {i} took {took:?}: {res}"
                );
                if res.starts_with("Ok") {
                    answered += 1;
                } else {
                    // A stolen reply is a reply that never came: a timeout, not another error.
                    assert!(res.starts_with("Err(Timeout"), "exchange {i}: {res}");
                    timed_out += 1;
                }
            }
            Ok(Err(e)) => panic!("{e}"),
            Err(_) => {
                let _ = thief.kill();
                panic!("exchange {i} is still blocked 5 s after it began (timeout 300 ms)");
            }
        }
    }
    let _ = thief.kill();
    let _ = thief.wait();
    println!("competing reader: {answered} answered, {timed_out} failed within the timeout");
    assert_eq!(answered + timed_out, 30);
    // The race was run: the thief took replies, and the link gave up on each by its deadline
    // (had it taken none, the test would not have tested anything). `cat`, sitting in its
    // read, wins nearly every race here.
    assert!(
        timed_out > 0,
        "the competing reader took no reply: all {answered} answered"
    );
}
