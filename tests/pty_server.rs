#![allow(clippy::unwrap_used)]
#![cfg(unix)] // pseudo-terminals and Unix signals: nothing of this exists on Windows
//! The pty server under `cargo test`: spawn `nxt-learn virtual-brick --pty --link <tmp>`, open
//! the pty like a serial client, and exchange length-prefixed telegrams: common commands, a
//! prefix split from its body, garbage before a frame, a reply body in one read, a client that
//! closes and reopens, and the symlink cleaned up on SIGTERM.

use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::process::Command;
use std::time::{Duration, Instant};

use common::PtyBrick;

use crate::common;

/// Open the server's pty for reading and writing.
fn open(s: &PtyBrick) -> File {
    OpenOptions::new()
        .read(true)
        .write(true)
        .open(&s.link)
        .unwrap()
}

fn framed(t: &[u8]) -> Vec<u8> {
    let mut v = (t.len() as u16).to_le_bytes().to_vec();
    v.extend_from_slice(t);
    v
}

/// Read one reply the way nxt-python does: `read(2)`, then a single `read(len)`.
fn read_reply(f: &mut File) -> Vec<u8> {
    let mut len = [0u8; 2];
    f.read_exact(&mut len).unwrap();
    let n = usize::from(u16::from_le_bytes(len));
    let mut body = vec![0u8; n];
    let got = f.read(&mut body).unwrap();
    assert_eq!(got, n, "the reply body arrived in one read");
    body
}

fn ask(f: &mut File, t: &[u8]) -> Vec<u8> {
    f.write_all(&framed(t)).unwrap();
    read_reply(f)
}

#[test]
fn answers_common_commands_over_the_pty() {
    let s = PtyBrick::start(&[]);
    let mut f = open(&s);
    let t0 = Instant::now();
    let bat = ask(&mut f, &[0x00, 0x0B]);
    assert_eq!(&bat[..3], &[0x02, 0x0B, 0x00]);
    assert!(u16::from_le_bytes([bat[3], bat[4]]) > 8000);
    // Bluetooth timing: a round trip takes tens of milliseconds.
    assert!(t0.elapsed() >= Duration::from_millis(20));
    let info = ask(&mut f, &[0x01, 0x9B]);
    assert_eq!(info.len(), 33);
    assert_eq!(&info[3..6], b"NXT");
    assert_eq!(&info[18..21], &[0x00, 0x16, 0x53]);
    assert_eq!(
        ask(&mut f, &[0x01, 0x88]),
        vec![0x02, 0x88, 0x00, 0x7C, 0x01, 0x1F, 0x01]
    );
    // A no-reply telegram gets nothing: the next reply is the next question's.
    f.write_all(&framed(&[0x80, 0x03, 0xB8, 0x01, 0x64, 0x00]))
        .unwrap();
    assert_eq!(
        ask(&mut f, &[0x00, 0x0D]),
        vec![0x02, 0x0D, 0x00, 0xC0, 0x27, 0x09, 0x00]
    );
    // READ IO MAP over Bluetooth is clamped at 119, not 55.
    let rd = ask(
        &mut f,
        &[0x01, 0x94, 0x01, 0x00, 0x02, 0x00, 0x00, 0x00, 0x64, 0x00],
    );
    assert_eq!((rd.len(), rd[2]), (109, 0x00));
}

#[test]
fn split_prefix_and_garbage_before_a_frame() {
    let s = PtyBrick::start(&["--latency", "usb"]);
    let mut f = open(&s);
    // The prefix alone, then the body a little later.
    f.write_all(&[0x02, 0x00]).unwrap();
    f.flush().unwrap();
    std::thread::sleep(Duration::from_millis(30));
    f.write_all(&[0x00, 0x0B]).unwrap();
    assert_eq!(&read_reply(&mut f)[..3], &[0x02, 0x0B, 0x00]);
    // Garbage (implausible lengths), then a good frame: the server resynchronises.
    let mut bytes = vec![0xFF, 0xFF, 0x13];
    bytes.extend_from_slice(&framed(&[0x01, 0x88]));
    f.write_all(&bytes).unwrap();
    assert_eq!(
        read_reply(&mut f),
        vec![0x02, 0x88, 0x00, 0x7C, 0x01, 0x1F, 0x01]
    );
    // Two frames in one write: two replies, in order.
    let mut two = framed(&[0x00, 0x06, 0x01]);
    two.extend_from_slice(&framed(&[0x00, 0x07, 0x02]));
    f.write_all(&two).unwrap();
    let a = read_reply(&mut f);
    let b = read_reply(&mut f);
    assert_eq!((a[1], a.len(), b[1], b.len()), (0x06, 25, 0x07, 16));
}

#[test]
fn keeps_serving_when_the_client_reopens_and_cleans_up_on_sigterm() {
    let mut s = PtyBrick::start(&["--latency", "usb"]);
    {
        let mut f = open(&s);
        assert_eq!(&ask(&mut f, &[0x00, 0x0B])[..3], &[0x02, 0x0B, 0x00]);
    }
    std::thread::sleep(Duration::from_millis(50));
    {
        let mut f = open(&s);
        assert_eq!(&ask(&mut f, &[0x00, 0x0B])[..3], &[0x02, 0x0B, 0x00]);
    }
    let killed = Command::new("kill")
        .args(["-TERM", &s.child.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let status = s.child.wait().unwrap();
    assert!(status.success(), "clean exit on SIGTERM: {status:?}");
    assert!(s.link.symlink_metadata().is_err(), "symlink removed");
}

#[test]
fn exit_after_stops_the_server() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("nxt");
    let t0 = Instant::now();
    let out = common::nxt_process()
        .args(["virtual-brick", "--pty", "--exit-after", "0.3", "--link"])
        .arg(&link)
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(t0.elapsed() < Duration::from_secs(20));
    assert!(String::from_utf8_lossy(&out.stdout).starts_with("/dev/"));
    assert!(link.symlink_metadata().is_err());
    let bad = common::nxt_process()
        .args([
            "virtual-brick",
            "--pty",
            "--world",
            "no-such-world",
            "--exit-after",
            "1",
        ])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("no-such-world"));
}

#[test]
fn injected_faults_apply_on_the_pty_too() {
    let s = PtyBrick::start(&[
        "--latency",
        "none",
        "--fault",
        "corrupt@2:2",
        "--fault",
        "drop-reply@3",
    ]);
    let mut f = open(&s);
    assert_eq!(&ask(&mut f, &[0x00, 0x0B])[..3], &[0x02, 0x0B, 0x00]);
    // Exchange 2: the status byte is flipped.
    assert_eq!(&ask(&mut f, &[0x00, 0x0B])[..3], &[0x02, 0x0B, 0xFF]);
    // Exchange 3 is never answered; exchange 4's reply is the next thing on the wire.
    f.write_all(&framed(&[0x00, 0x0B])).unwrap();
    assert_eq!(
        ask(&mut f, &[0x01, 0x88]),
        vec![0x02, 0x88, 0x00, 0x7C, 0x01, 0x1F, 0x01]
    );
}

/// Open the pty without blocking reads, so a missing reply fails the test instead of hanging it.
fn open_nonblocking(s: &PtyBrick) -> File {
    use std::os::unix::fs::OpenOptionsExt;
    OpenOptions::new()
        .read(true)
        .write(true)
        .custom_flags(nix::libc::O_NONBLOCK)
        .open(&s.link)
        .unwrap()
}

/// Everything the client can read until the line has been quiet for `quiet`.
fn drain(f: &mut File, quiet: Duration) -> Vec<u8> {
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    let mut last = Instant::now();
    while last.elapsed() < quiet {
        match f.read(&mut buf) {
            Ok(0) => std::thread::sleep(Duration::from_millis(5)),
            Ok(n) => {
                out.extend_from_slice(&buf[..n]);
                last = Instant::now();
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(5))
            }
            Err(e) => panic!("{e}"),
        }
    }
    out
}

/// Read a non-blocking descriptor until what came ends on a whole reply with `opcode` (the
/// condition, not a quiet spell, ends the read); fails the test after 30 s without it.
fn read_until_reply(f: &mut File, opcode: u8) -> Vec<u8> {
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        match f.read(&mut buf) {
            Ok(n) if n > 0 => {
                out.extend_from_slice(&buf[..n]);
                if frames(&out).is_ok_and(|r| r.last().is_some_and(|l| l.get(1) == Some(&opcode))) {
                    return out;
                }
                continue;
            }
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) => panic!("{e}"),
        }
        assert!(
            Instant::now() < deadline,
            "no reply with opcode {opcode:#04x} within 30 s; got {out:02X?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Write all of `bytes` to a non-blocking descriptor, waiting while the tty is full.
fn write_nonblocking(f: &mut File, bytes: &[u8]) {
    let mut done = 0;
    let deadline = Instant::now() + Duration::from_secs(10);
    while done < bytes.len() {
        match f.write(&bytes[done..]) {
            Ok(n) => done += n,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                assert!(Instant::now() < deadline, "the server stopped reading");
                std::thread::sleep(Duration::from_millis(2));
            }
            Err(e) => panic!("{e}"),
        }
    }
}

/// Split a byte stream into length-prefixed frames; Err if it does not end on a frame boundary.
fn frames(mut bytes: &[u8]) -> Result<Vec<Vec<u8>>, String> {
    let mut out = Vec::new();
    while !bytes.is_empty() {
        if bytes.len() < 2 {
            return Err(format!("{} stray bytes at the end", bytes.len()));
        }
        let n = usize::from(u16::from_le_bytes([bytes[0], bytes[1]]));
        if bytes.len() < 2 + n {
            return Err(format!("a torn frame: {} of {n} bytes", bytes.len() - 2));
        }
        out.push(bytes[2..2 + n].to_vec());
        bytes = &bytes[2 + n..];
    }
    Ok(out)
}

/// A first client does `first` on its own opening of the pty and goes away; a second one,
/// which does not flush its input on open (nxt-learn's link does, others may not), asks for
/// the battery level. What the second read up to that reply, and the same bytes as frames.
fn after_a_client_that_left(
    s: &PtyBrick,
    first: impl FnOnce(&mut File),
) -> (Vec<u8>, Vec<Vec<u8>>) {
    {
        let mut a = open_nonblocking(s);
        first(&mut a);
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(100));
    let mut b = open_nonblocking(s);
    write_nonblocking(&mut b, &framed(&[0x00, 0x0B]));
    // The replies come in request order: anything that is not the battery reply is before it.
    let got = read_until_reply(&mut b, 0x0B);
    let replies = frames(&got).unwrap();
    (got, replies)
}

#[test]
fn a_length_prefix_left_by_a_closed_client_does_not_swallow_the_next_request() {
    let s = PtyBrick::start(&["--latency", "none"]);
    // A prefix announcing 5 bytes, then the client goes away.
    let (got, replies) = after_a_client_that_left(&s, |a| a.write_all(&[0x05, 0x00]).unwrap());
    assert_eq!(replies.len(), 1, "{got:02X?}");
    assert_eq!(&replies[0][..3], &[0x02, 0x0B, 0x00]);
}

#[test]
fn a_reply_the_last_client_did_not_read_is_not_the_next_clients() {
    let s = PtyBrick::start(&["--latency", "none"]);
    // Ask for the firmware version and leave without reading the answer.
    let (got, replies) = after_a_client_that_left(&s, |a| {
        write_nonblocking(a, &framed(&[0x01, 0x88]));
    });
    let opcodes: Vec<u8> = replies.iter().map(|r| r[1]).collect();
    assert_eq!(opcodes, vec![0x0B], "{got:02X?}");
}

#[test]
fn a_client_that_never_reads_cannot_grow_the_request_queue() {
    let s = PtyBrick::start(&["--latency", "none"]);
    let mut f = open_nonblocking(&s);
    // No-reply KEEPALIVEs as fast as the tty takes them, for a second.
    let burst: Vec<u8> = framed(&[0x80, 0x0D]).repeat(1024);
    let mut accepted = 0usize;
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(1) {
        match f.write(&burst) {
            Ok(n) => accepted += n,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(1))
            }
            Err(e) => panic!("{e}"),
        }
    }
    // The brick takes one telegram per 1 ms pass (4 bytes here): about 4 KB in a second, plus
    // what the tty itself buffers (tens of KB) and the server's bounded queue. An unbounded
    // server keeps reading at memory speed.
    println!("accepted {accepted} bytes in 1 s");
    assert!(
        accepted < 512 * 1024,
        "the server took {accepted} bytes in 1 s: its queue is not bounded"
    );
}

#[test]
fn a_reply_cut_short_is_finished_or_flushed_never_left_torn() {
    let s = PtyBrick::start(&["--latency", "none"]);
    let mut f = open_nonblocking(&s);
    // 1000 READ IO MAP requests for 100 bytes each: about 111 KB of replies, more than the
    // tty buffers while nobody reads.
    let req = framed(&[0x01, 0x94, 0x01, 0x00, 0x02, 0x00, 0x00, 0x00, 0x64, 0x00]);
    write_nonblocking(&mut f, &req.repeat(1000));
    // Nobody reads until the server has given up the reply the full tty cut short.
    assert!(
        s.wait_for_log("the client stopped reading", Duration::from_secs(60)),
        "the server never gave up the reply cut short"
    );
    let mut got = drain(&mut f, Duration::from_millis(300));
    write_nonblocking(&mut f, &framed(&[0x00, 0x0B]));
    got.extend(read_until_reply(&mut f, 0x0B));
    let replies = frames(&got).unwrap_or_else(|e| panic!("{e} in {} bytes", got.len()));
    let (last, rest) = replies.split_last().expect("at least the battery reply");
    assert_eq!(
        &last[..3],
        &[0x02, 0x0B, 0x00],
        "the stream ends on the battery reply"
    );
    for r in rest {
        assert_eq!((r.len(), &r[..3]), (109, &[0x02, 0x94, 0x00][..]));
    }
    println!(
        "{} whole READ IO MAP replies before the battery reply",
        rest.len()
    );
}
