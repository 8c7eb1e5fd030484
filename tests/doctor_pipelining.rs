#![allow(clippy::unwrap_used)]
// The pty tests (most of this file) are Unix-only; on Windows their helpers go unused.
#![cfg_attr(not(unix), allow(unused_imports, dead_code))]
//! `nxt-learn doctor` as a user runs it against the virtual brick over its pty (real time,
//! Bluetooth framing and timing): the pipelining probe passes and is stored per brick in the
//! config directory (`NXT_LEARN_CONFIG_DIR`, a temporary one here); against a brick told to
//! drop back-to-back replies it fails cleanly ("pipelining not reliable on this brick: …",
//! within the reply timeout, no hang); a following run pipelines on the brick that passed
//! and falls back to three round trips, saying so, on the one that did not;
//! and doctor fails (exit 1) when the sonar a task needs does not answer, saying what to
//! check, while `--task wander1` (no sonar) is ready. Also the sim link's fault semantics as
//! seen from `nxt-learn learn`: a reply fault on a no-reply telegram is reported, and
//! `disconnect@MS` fires once per run.

use std::path::Path;
use std::time::{Duration, Instant};

use crate::common;

#[cfg(unix)]
use nxt_learn::link::LinkKind;
use nxt_learn::pipeline::{self, ProbeStore};
#[cfg(unix)]
use nxt_learn::pipeline::{PipelineMode, Target};

/// A virtual brick on a pty with Bluetooth latency, its `bt:` port, and a temporary directory
/// with the probe store (`config`) that doctor and the runs on it share.
#[cfg(unix)]
struct BtBrick {
    dir: tempfile::TempDir,
    _vb: common::PtyBrick,
    port: String,
    cfg: std::path::PathBuf,
}

#[cfg(unix)]
impl BtBrick {
    /// The brick with `extra` virtual-brick options.
    fn start(extra: &[&str]) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let vb = common::PtyBrick::start_for(&[&["--latency", "bluetooth"], extra].concat(), 120);
        let port = format!("bt:{}", vb.link.display());
        let cfg = dir.path().join("config");
        Self {
            dir,
            _vb: vb,
            port,
            cfg,
        }
    }

    /// [`doctor`] on this brick.
    fn doctor(&self, extra: &[&str]) -> (Option<i32>, String, Duration) {
        doctor(&self.cfg, &self.port, extra)
    }

    /// [`short_run`] on this brick.
    fn short_run(&self) -> (String, serde_json::Value) {
        short_run(self.dir.path(), &self.cfg, &self.port)
    }
}

fn doctor(config_dir: &Path, port: &str, extra: &[&str]) -> (Option<i32>, String, Duration) {
    let t0 = Instant::now();
    let out = common::nxt_process()
        .env("NXT_LEARN_CONFIG_DIR", config_dir)
        .args([
            "doctor",
            "--port",
            port,
            "--rounds",
            "3",
            "--observations",
            "3",
        ])
        .args(extra)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!text.contains("panicked"), "{text}");
    (out.status.code(), text, t0.elapsed())
}

/// The one record in the store (the virtual brick's address depends on its seed).
#[cfg(unix)]
fn only_record(config_dir: &Path) -> pipeline::ProbeRecord {
    let raw = std::fs::read_to_string(config_dir.join(pipeline::STORE_FILE)).unwrap();
    let v: serde_json::Value = serde_json::from_str(&raw).unwrap();
    let bricks = v["bricks"].as_object().unwrap();
    assert_eq!(bricks.len(), 1, "{raw}");
    let addr = bricks.keys().next().unwrap().clone();
    ProbeStore::in_dir(config_dir).get(&addr).unwrap().unwrap()
}

/// A 4-step real-time run of wander1 on `port` with the probe store in `cfg`: its console
/// text and summary.json.
#[cfg(unix)]
fn short_run(dir: &Path, cfg: &Path, port: &str) -> (String, serde_json::Value) {
    let run = dir.join("run");
    let out = common::nxt_process()
        .args([
            "--task",
            "wander1",
            "--port",
            port,
            "--steps",
            "4",
            "--no-keys",
        ])
        .arg("--run-dir")
        .arg(&run)
        .env(pipeline::CONFIG_DIR_ENV, cfg)
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    let summary = common::json(&run.join("summary.json"));
    (text, summary)
}

/// What `--pipeline auto` chooses for the Bluetooth brick of probe record `rec`.
#[cfg(unix)]
fn auto_plan(rec: &pipeline::ProbeRecord) -> pipeline::PlanChoice {
    pipeline::decide(
        PipelineMode::Auto,
        Target::Brick {
            transport: LinkKind::Bluetooth,
            bt_address: &rec.bt_address,
            probe: Some(rec),
        },
    )
}

/// summary.json's observation plan: pipelined or not, for a reason that contains `why`.
#[cfg(unix)]
fn assert_plan(summary: &serde_json::Value, pipelined: bool, why: &str) {
    assert_eq!(summary["plan"]["pipelined"], pipelined, "{summary}");
    assert!(
        summary["plan"]["reason"].as_str().unwrap().contains(why),
        "{summary}"
    );
}

#[cfg(unix)]
#[test]
fn the_probe_passes_over_the_pty_and_is_stored_for_the_brick() {
    let brick = BtBrick::start(&[]);
    let (code, out, _) = brick.doctor(&["--probe", "60"]);
    assert!(
        out.contains("60 pipelined observations, every reply in order"),
        "{out}"
    );
    common::assert_doctor_ready_but_for_timing(&out, code);
    let rec = only_record(&brick.cfg);
    assert!(rec.ok && rec.passed == 60, "{rec:?}");
    assert_eq!(rec.transport, LinkKind::Bluetooth);
    let (p, s) = (rec.pipelined_ms.unwrap(), rec.one_at_a_time_ms.unwrap());
    assert!(p < s, "one reply wait ({p} ms) against three ({s} ms)");
    let c = auto_plan(&rec);
    assert!(c.pipelined, "{c:?}");
    // A run on that brick pipelines, and says why in summary.json.
    let (_, summary) = brick.short_run();
    assert_plan(&summary, true, "pipelining probe of brick");
}

#[cfg(unix)]
#[test]
fn the_probe_fails_cleanly_on_a_brick_that_drops_back_to_back_replies() {
    let brick = BtBrick::start(&["--fault", "drop-back-to-back"]);
    let (code, out, took) = brick.doctor(&["--probe", "60", "--timeout", "500ms"]);
    // The brick works one telegram at a time, so doctor is not a failure; the probe is.
    common::assert_doctor_ready_but_for_timing(&out, code);
    assert!(
        out.contains("pipelining not reliable on this brick: pipelined observation 1 of 60"),
        "{out}"
    );
    assert!(out.contains("three-round-trip"), "{out}");
    assert!(took < Duration::from_secs(30), "no hang: {took:?}");
    let rec = only_record(&brick.cfg);
    assert!(!rec.ok, "{rec:?}");
    let c = auto_plan(&rec);
    assert!(
        !c.pipelined && c.reason.contains("three round trips"),
        "{c:?}"
    );
    // A run on that brick falls back to three round trips and says so.
    let (text, summary) = brick.short_run();
    assert!(
        text.contains("observation plan: three round trips (pipelining not reliable on brick"),
        "{text}"
    );
    assert_plan(&summary, false, "pipelining not reliable");
}

#[cfg(unix)]
#[test]
fn doctor_fails_when_the_sonar_the_task_needs_is_dead_and_names_the_fixes() {
    let brick = BtBrick::start(&["--i2c-nack", "1"]);
    let (code, out, _) = brick.doctor(&["--probe", "0", "--task", "wander2"]);
    assert_eq!(code, Some(1), "{out}");
    assert!(
        out.contains("the ultrasonic sensor did not answer (needed by task wander2)"),
        "{out}"
    );
    assert!(out.contains("cable on input 4"), "{out}");
    assert!(out.contains("--task wander1"), "{out}");
    assert!(!out.contains("result: ready"), "{out}");
    // The check the other doctor tests make refuses this report: only `step time` may fail.
    let refused =
        std::panic::catch_unwind(|| common::assert_doctor_ready_but_for_timing(&out, code));
    assert!(refused.is_err(), "{out}");
    // wander1 has no sonar states: its observations skip the sonar and fit the step.
    let (code, out, _) = brick.doctor(&["--probe", "0", "--task", "wander1"]);
    assert!(
        out.contains("not read: task wander1 does not use it"),
        "{out}"
    );
    common::assert_doctor_ready_but_for_timing(&out, code);
}

#[test]
fn doctor_fails_when_an_observation_is_longer_than_the_step() {
    // The in-process sim with bluetooth timing and a 10 ms step (a task TOML of our own):
    // three round trips (≈ 100 ms) cannot fit.
    let dir = tempfile::tempdir().unwrap();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/wander1.toml");
    let toml = std::fs::read_to_string(shipped).unwrap();
    let fast = toml
        .lines()
        .map(|l| {
            if l.trim_start().starts_with("step_ms") {
                "step_ms = 10".to_string()
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    assert_ne!(fast, toml, "the shipped task must have a step_ms line");
    let task = dir.path().join("fast.toml");
    std::fs::write(&task, fast).unwrap();
    let (code, out, _) = doctor(
        &dir.path().join("config"),
        "sim",
        &[
            "--link-model",
            "bluetooth",
            "--probe",
            "0",
            "--task",
            task.to_str().unwrap(),
        ],
    );
    assert_eq!(code, Some(1), "{out}");
    assert!(out.contains("longer than the 10 ms step"), "{out}");
}

/// A quiet wander1 run (seed 1) on the in-process sim into `dir`: whether it exited 0, and
/// its stderr.
fn learn(dir: &Path, extra: &[&str]) -> (bool, String) {
    let (code, err) = common::code_and_stderr(
        common::nxt()
            .args(["--task", "wander1", "--seed", "1", "--port", "sim"])
            .args(["--speed", "max", "--no-keys", "--quiet", "--run-dir"])
            .arg(dir)
            .args(extra),
    );
    (code == Some(0), err)
}

#[test]
fn a_reply_fault_on_a_no_reply_telegram_is_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let (ok, err) = learn(&tmp.path().join("a"), &["--steps", "10"]);
    assert!(ok, "{err}");
    let trace = std::fs::read_to_string(tmp.path().join("a/trace.jsonl")).unwrap();
    // Exchange numbers count every telegram sent, in trace order (no pipelining here).
    let sent: Vec<String> = trace
        .lines()
        .filter(|l| l.contains(r#""kind":"exchange""#))
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["sent"].as_str().unwrap().to_string()
        })
        .collect();
    let n = sent.iter().position(|s| s.starts_with("80")).unwrap() + 1;
    let fault = format!("drop-reply@{n}");
    let (ok, err) = learn(&tmp.path().join("b"), &["--steps", "10", "--fault", &fault]);
    assert!(ok, "{err}");
    assert!(
        err.contains(&format!(
            "fault {fault} does nothing: exchange {n} is a no-reply telegram"
        )),
        "{err}"
    );
    // A reply fault on a reply-required telegram says nothing of the sort.
    let m = sent.iter().position(|s| s.starts_with("00")).unwrap() + 1;
    let (_, err) = learn(
        &tmp.path().join("c"),
        &["--steps", "10", "--fault", &format!("delay@{m}:10")],
    );
    assert!(!err.contains("does nothing"), "{err}");
}

#[test]
fn disconnect_fires_once_per_run_unless_asked_to_repeat() {
    let tmp = tempfile::tempdir().unwrap();
    let reconnects = |name: &str, fault: &str| {
        let dir = tmp.path().join(name);
        let (ok, err) = learn(
            &dir,
            &["--steps", "100", "--fault", fault, "--reconnect-tries", "3"],
        );
        assert!(ok, "{err}");
        let s = common::json(&dir.join("summary.json"));
        s["reconnects"].as_u64().unwrap()
    };
    // 100 steps = 25 s of run time: once means one reconnect, /every means one per 5 s.
    assert_eq!(reconnects("once", "disconnect@5000"), 1);
    assert!(reconnects("every", "disconnect@5000/every") >= 3);
}
