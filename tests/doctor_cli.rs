#![allow(clippy::unwrap_used)]
//! `nxt-learn doctor` and `nxt-learn list` as a user runs them: a sane report against the
//! virtual brick (in-process and over its pty), a clear failure and exit code 1 for a USB brick
//! on a machine without USB and for a wrong path, exit code 2 for a bad `--port`.

use crate::common::{self, nxt};

use predicates::prelude::*;

#[test]
fn doctor_on_the_sim_reports_everything_and_succeeds() {
    nxt()
        .args([
            "doctor",
            "--port",
            "sim",
            "--rounds",
            "5",
            "--observations",
            "2",
        ])
        .assert()
        .success()
        .stdout(
            predicate::str::contains("firmware 1.31, protocol 1.124")
                .and(predicate::str::contains("battery"))
                .and(predicate::str::contains("sleep timeout"))
                .and(predicate::str::contains("p50"))
                .and(predicate::str::contains("round trips"))
                .and(predicate::str::contains("result: ready")),
        );
}

#[test]
fn doctor_json_is_one_object_with_the_checks() {
    let v = common::json_stdout(nxt().args([
        "doctor",
        "--port",
        "sim",
        "--json",
        "--rounds",
        "3",
        "--observations",
        "1",
    ]));
    assert_eq!(v["ok"], true);
    assert!(v["checks"].as_array().unwrap().len() >= 7);
    assert!(v["round_trip"]["p95_ms"].as_f64().is_some());
    assert!(v["last_observation"]["round_trips"].as_u64().unwrap() <= 4);
}

#[test]
fn doctor_on_usb_without_usb_fails_clearly_without_panicking() {
    let out = nxt().args(["doctor", "--port", "usb"]).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stdout}{stderr}");
    assert!(
        stdout.contains("no NXT on USB") || stdout.contains("libusb could not start"),
        "{stdout}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn doctor_on_a_wrong_path_says_how_to_pair() {
    nxt()
        .args(["doctor", "--port", "bt:/dev/nxt-learn-no-such-port"])
        .assert()
        .code(1)
        .stdout(
            predicate::str::contains("/dev/nxt-learn-no-such-port")
                .and(predicate::str::contains("rfcomm bind")),
        );
}

#[test]
fn a_bad_port_is_an_argument_error() {
    common::assert_refused(
        nxt().args(["doctor", "--port", "wifi"]),
        &["usb, usb:SERIAL, bt:PATH"],
    );
}

#[test]
#[cfg(unix)] // the pty server is Unix-only
fn doctor_over_the_virtual_brick_pty() {
    let dir = tempfile::tempdir().unwrap();
    let vb = common::PtyBrick::start(&["--latency", "bluetooth"]);
    let port = format!("bt:{}", vb.link.display());
    let out = nxt()
        .env("NXT_LEARN_CONFIG_DIR", dir.path())
        .args([
            "doctor",
            "--port",
            &port,
            "--rounds",
            "5",
            "--observations",
            "2",
            "--probe",
            "10",
        ])
        .output()
        .unwrap();
    drop(vb);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("firmware 1.31"),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    common::assert_doctor_ready_but_for_timing(&stdout, out.status.code());
}

#[test]
fn list_never_fails_and_offers_the_sim() {
    nxt()
        .arg("list")
        .assert()
        .success()
        .stdout(predicate::str::contains("--port sim"));
    let v = common::json_stdout(nxt().args(["list", "--json"]));
    assert!(v["usb"].is_array() && v["serial"].is_array());
}

#[test]
fn an_unknown_task_is_a_bad_argument_found_before_the_link_opens() {
    // A port that cannot open: the task is refused first, so the link is never tried.
    let out = nxt()
        .args([
            "doctor",
            "--task",
            "wander9",
            "--port",
            "bt:/nonexistent/rfcomm9",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(2), "{err}{stdout}");
    assert!(err.contains("cannot load task \"wander9\""), "{err}");
    assert!(!stdout.contains("open link"), "{stdout}");
    assert!(!err.contains("open link"), "{err}");
}

#[test]
fn the_pipelining_probe_says_it_is_running() {
    let out = nxt()
        .args(["doctor", "--port", "sim", "--probe", "5"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("probing pipelining: 5 pipelined observations"),
        "{err}"
    );
}
