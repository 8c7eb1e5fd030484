#![allow(clippy::unwrap_used)]
#![cfg(unix)] // pseudo-terminals and Unix signals: nothing of this exists on Windows
//! Interoperability with a third-party client: an unmodified nxt-python (3.5.x, GPL, so only
//! ever run as a separate process) drives `nxt-learn virtual-brick --pty` through its devfile
//! backend, by way of `scripts/nxt-python-check`, and must not be able to tell the virtual
//! brick from a real one: every check passes and the values are what a LEGO brick with
//! firmware 1.31 and the thesis robot's sensors would give. nxt-python's own `nxt-test`
//! command is run against it too, and two broken setups must make the check fail.
//!
//! nxt-python runs on [`common::python`] (`$NXT_LEARN_PYTHON`, else `python3`). Without it the
//! tests print a SKIPPED line on stderr and return: a skip, not a pass; under `CI=true` a skip
//! fails the test. `pip install nxt-python` in a venv makes them run (docs/simulator.md).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::common;
use common::PtyBrick;

/// Longest a whole check run may take; it needs about 10 s on the bluetooth latency model.
const CHECK_TIMEOUT: Duration = Duration::from_secs(120);

fn nxt_python_available() -> bool {
    let python = common::python();
    if common::python_imports(&python, "nxt") {
        common::tool_ran("nxt-python");
        true
    } else {
        common::skip(&format!(
            "nxt-python not installed for {} (pip install nxt-python in a venv, and point \
             NXT_LEARN_PYTHON at its python)",
            python.display()
        ));
        false
    }
}

fn check_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/nxt-python-check")
}

/// Run the check script on `path`; its exit status and its JSON report.
fn run_check(path: &Path, extra: &[&str]) -> (ExitStatus, Value) {
    let mut child = Command::new(common::python())
        .arg(check_script())
        .args(extra)
        .arg(path)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        stdout.read_to_string(&mut s).unwrap();
        s
    });
    let deadline = Instant::now() + CHECK_TIMEOUT;
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("nxt-python-check took longer than {CHECK_TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let out = reader.join().unwrap();
    let line = out.lines().last().unwrap_or_default();
    let report = serde_json::from_str(line)
        .unwrap_or_else(|e| panic!("the check's last line is not JSON ({e}): {out:?}"));
    (status, report)
}

fn value<'a>(report: &'a Value, check: &str) -> &'a Value {
    let c = &report["checks"][check];
    assert_eq!(c["ok"], true, "check {check} failed: {c}");
    &c["value"]
}

#[test]
fn nxt_python_cannot_tell_the_virtual_brick_from_a_real_one() {
    if !nxt_python_available() {
        return;
    }
    let brick = PtyBrick::start(&[]);
    let (status, report) = run_check(&brick.link, &["--drive-into-wall"]);
    eprintln!("{report}");
    assert!(status.success(), "nxt-python-check failed: {report}");
    assert_eq!(report["ok"], true);
    assert_eq!(report["failed"], serde_json::json!([]));
    assert_eq!(report["warnings"], serde_json::json!([]));
    assert!(report["client"]
        .as_str()
        .unwrap()
        .starts_with("nxt-python 3."));

    let fw = value(&report, "firmware");
    assert_eq!(fw["protocol"], "1.124");
    assert_eq!(fw["firmware"], "1.31");

    let mv = value(&report, "battery_mv").as_u64().unwrap();
    assert!((6000..10000).contains(&mv), "battery {mv} mV");
    // The virtual brick's default --sleep-timeout is 10 minutes.
    assert_eq!(value(&report, "keep_alive_ms"), 600_000);

    let info = value(&report, "device_info");
    assert_eq!(info["name"], "NXT");
    assert!(info["address"].as_str().unwrap().starts_with("00:16:53:"));

    // scenario-a starts the robot clear of the walls.
    for port in ["touch_2", "touch_3"] {
        assert_eq!(value(&report, port)["pressed"], false, "{port}");
    }

    let sonar = value(&report, "ultrasonic_4");
    assert_eq!(sonar["product_id"], "LEGO");
    assert_eq!(sonar["sensor_type"], "Sonar");
    let distances = sonar["distances"].as_array().unwrap();
    assert_eq!(distances.len(), 5);
    for d in distances {
        let d = d.as_u64().unwrap();
        assert!((1..=255).contains(&d), "distance {d} cm");
    }

    // Driven into scenario-a's wall, a bumper closes like a real touch sensor (raw 183 ≤ 460).
    let bump = value(&report, "bump");
    assert!(!bump["pressed"].as_array().unwrap().is_empty(), "{bump}");

    for m in value(&report, "motors_run_idle")["moved_deg"]
        .as_array()
        .unwrap()
    {
        assert!(m.as_i64().unwrap() >= 50, "motor moved {m} degrees");
    }
    for turn in ["turn_b", "turn_c"] {
        let t = value(&report, turn)["turned_deg"].as_i64().unwrap();
        assert!((20..360).contains(&t), "{turn} moved {t} degrees");
    }
    // The wheel may still settle by a degree after the preceding turn (it coasts, as on a
    // real brick), so allow the same ±2° the check script allows.
    let reset = value(&report, "reset_position");
    let at = |i: usize, k: &str| reset[k][i].as_i64().unwrap();
    assert!(
        at(1, "after").abs() <= 2,
        "block tacho count after reset: {reset}"
    );
    assert!(
        at(2, "after").abs() <= 2,
        "rotation count after reset: {reset}"
    );
    assert!(
        (at(0, "after") - at(0, "before")).abs() <= 2,
        "RESETMOTORPOSITION leaves the tacho count: {reset}"
    );

    let errors = value(&report, "expected_errors");
    // The LEGO firmware answers a missing program with 0xC0 (c_cmd.c), not the BDK's 0xBD.
    assert_eq!(errors["start_program"]["status"], "0xC0");
    assert_eq!(errors["stop_program"]["status"], "0xEC");
    assert_eq!(errors["get_current_program_name"]["status"], "0xEC");

    // The virtual brick's flash is empty: find_files() ends at FIND FIRST's 0x87.
    let files = value(&report, "files");
    assert_eq!(files["files"], serde_json::json!([]));
    assert_eq!(files["open_missing"], "FileNotFoundError");
    let trip = value(&report, "file_roundtrip");
    let free = trip["free_flash"].as_array().unwrap();
    assert_eq!(
        free[0], free[2],
        "deleting the file gives its flash back: {trip}"
    );
}

/// nxt-python's own `nxt-test` command (run as `python3 -m nxt.command.test`) finds the brick
/// and prints its identity, as it would for a LEGO brick.
#[test]
fn nxt_test_command_reports_the_virtual_brick() {
    if !nxt_python_available() {
        return;
    }
    let brick = PtyBrick::start(&["--latency", "none"]);
    let out = Command::new(common::python())
        .args([
            "-m",
            "nxt.command.test",
            "--backend",
            "devfile",
            "--no-sound",
        ])
        .arg("--filename")
        .arg(&brick.link)
        .stderr(Stdio::inherit())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "nxt-test failed: {text}");
    for line in [
        "NXT brick name: NXT",
        "Protocol version 1.124",
        "Firmware version 1.31",
    ] {
        assert!(
            text.contains(line),
            "no {line:?} in nxt-test's output: {text}"
        );
    }
    assert!(text.contains("Battery level "), "{text}");
}

/// The check is not a rubber stamp: a sonar whose every I²C transaction is NACKed (status
/// 0xDD) fails the ultrasonic check, and only that one.
#[test]
fn nxt_python_check_fails_on_a_broken_sonar() {
    if !nxt_python_available() {
        return;
    }
    let brick = PtyBrick::start(&["--i2c-nack", "1", "--latency", "none"]);
    let (status, report) = run_check(&brick.link, &[]);
    assert_eq!(status.code(), Some(1), "{report}");
    assert_eq!(report["ok"], false);
    assert_eq!(report["failed"], serde_json::json!(["ultrasonic_4"]));
}

/// A path that is not a terminal is refused by nxt-python's devfile backend (termios), and
/// the check says so instead of hanging or passing.
#[test]
fn nxt_python_check_fails_without_a_brick() {
    if !nxt_python_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let not_a_tty = dir.path().join("plain-file");
    std::fs::write(&not_a_tty, b"").unwrap();
    let (status, report) = run_check(&not_a_tty, &["--timeout", "5"]);
    assert_eq!(status.code(), Some(1), "{report}");
    assert_eq!(report["ok"], false);
    assert_eq!(report["failed"], serde_json::json!(["connect"]));
}
