#![allow(clippy::unwrap_used)]
#![cfg(unix)] // pseudo-terminals and Unix signals
//! `virtual-brick --pty --link L` owns L while it serves: a second server refuses to take it
//! over, a stale link left by a killed server is replaced, and a hang-up (a closed terminal)
//! removes the link like Ctrl-C does.

use std::process::Stdio;
use std::time::{Duration, Instant};

use crate::common::{self, PtyBrick};

#[test]
fn a_second_server_does_not_take_over_a_live_servers_link() {
    let first = PtyBrick::start(&[]);
    let target = std::fs::read_link(&first.link).unwrap();
    common::assert_refused(
        common::nxt()
            .args(["virtual-brick", "--pty", "--exit-after", "20", "--link"])
            .arg(&first.link),
        &["which is still open (another virtual-brick serving there?)"],
    );
    assert_eq!(std::fs::read_link(&first.link).unwrap(), target);
}

#[test]
fn a_stale_link_is_replaced_and_a_hang_up_removes_the_link() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("nxt");
    std::os::unix::fs::symlink("/dev/pts/no-such-pty", &link).unwrap();
    let mut child = common::nxt_process()
        .args(["virtual-brick", "--pty", "--exit-after", "60", "--link"])
        .arg(&link)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while std::fs::read_link(&link).unwrap() == std::path::Path::new("/dev/pts/no-such-pty") {
        assert!(Instant::now() < deadline, "the stale link was not replaced");
        std::thread::sleep(Duration::from_millis(20));
    }
    common::signal(&child, nix::sys::signal::Signal::SIGHUP);
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}");
    assert!(link.symlink_metadata().is_err(), "the link is removed");
}
