//! Helpers shared by the integration tests that talk to `nxt-learn virtual-brick --pty`.

#![allow(dead_code, clippy::unwrap_used)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// `nxt-learn virtual-brick --pty` serving on a symlink in a temporary directory; killed on
/// drop.
pub struct PtyBrick {
    /// The server process.
    pub child: Child,
    /// The `--link` symlink to the pty.
    pub link: PathBuf,
    _dir: tempfile::TempDir,
}

impl PtyBrick {
    /// Start the server with `extra` options; returns once it printed its pty path and the
    /// symlink points there.
    pub fn start(extra: &[&str]) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("nxt");
        let mut child = Command::new(env!("CARGO_BIN_EXE_nxt-learn"))
            .args(["virtual-brick", "--pty", "--link"])
            .arg(&link)
            // A safety net: the server goes away even if a test hangs or is killed.
            .args(["--exit-after", "60"])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        assert!(
            line.trim().starts_with("/dev/"),
            "first line is the pty path: {line:?}"
        );
        let deadline = Instant::now() + Duration::from_secs(10);
        while std::fs::read_link(&link).is_err() {
            assert!(
                Instant::now() < deadline,
                "no symlink at {}",
                link.display()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        assert_eq!(std::fs::read_link(&link).unwrap(), Path::new(line.trim()));
        Self {
            child,
            link,
            _dir: dir,
        }
    }
}

impl Drop for PtyBrick {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
