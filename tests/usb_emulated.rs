#![allow(clippy::unwrap_used)]
#![cfg(unix)] // umockdev, LD_PRELOAD and process groups: Linux only (Windows has no such bus)
//! The USB link end to end through libusb: `nxt-learn virtual-brick --usb` puts virtual NXTs on
//! an emulated bus (umockdev), and the unmodified binary (`--port usb`, rusb's libusb) and
//! nxt-python's USB backend (pyusb) drive them there. Covers a real-time wander-3 run compared
//! with the same run on `--port sim`, `doctor`/`list`/`--port usb:SERIAL` with two bricks, and
//! the bus faults: unplug with and without return, busy, permission denied, a stalled endpoint.
//!
//! Two pythons: the bus's ioctl handler runs on the system `/usr/bin/python3` (it needs
//! python3-gi for umockdev's typelib); pyusb and nxt-python, the clients on the bus, run on
//! [`common::python`] (`$NXT_LEARN_PYTHON`, the venv `.ci/run` makes, else `python3`).
//! Without umockdev's typelib and python3-gi or its preload library, each test prints a
//! SKIPPED line on stderr and returns (under `CI=true` it fails instead). The tests share one
//! lock: each runs in real time, and running them side by side on a small machine would make
//! the run late. Faults are tied to the traffic (`unplug-after@N`), not to the clock.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::{Mutex, MutexGuard};

use serde_json::Value;

use crate::common;

static BUS: Mutex<()> = Mutex::new(());

const NXT: &str = common::BIN;

fn skip_note(text: &str) {
    use std::io::Write;
    let _ = std::io::stderr().write_all(format!("{text}\n").as_bytes());
}

/// True when the emulated bus can run here; prints SKIPPED otherwise.
fn bus_available() -> bool {
    let gi = Command::new("/usr/bin/python3")
        .args([
            "-c",
            "import gi; gi.require_version('UMockdev', '1.0'); from gi.repository import UMockdev",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !gi {
        common::skip("umockdev bus (python3-gi or gir1.2-umockdev-1.0 missing: apt-get install umockdev gir1.2-umockdev-1.0 python3-gi)");
        return false;
    }
    let preload = Command::new("ldconfig")
        .arg("-p")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).contains("libumockdev-preload.so.0"));
    if !preload {
        common::skip("umockdev bus (libumockdev-preload.so.0 not found: apt-get install umockdev)");
        return false;
    }
    common::tool_ran("umockdev");
    true
}

struct BusRun {
    out: Output,
    report: Value,
}

impl BusRun {
    fn stderr(&self) -> String {
        String::from_utf8_lossy(&self.out.stderr).into_owned()
    }
    fn stdout(&self) -> String {
        String::from_utf8_lossy(&self.out.stdout).into_owned()
    }
    fn code(&self) -> Option<i32> {
        self.out.status.code()
    }
    /// The command on the bus exited with `code`; its stderr otherwise.
    fn assert_exit(&self, code: i32) {
        assert_eq!(self.code(), Some(code), "{}", self.stderr());
    }
    fn brick(&self, i: usize) -> &Value {
        &self.report["bricks"][i]
    }
    /// The list `key` of brick `i`'s report.
    fn list(&self, i: usize, key: &str) -> &[Value] {
        self.brick(i)[key]
            .as_array()
            .unwrap_or_else(|| panic!("brick {i} has no list {key:?}: {}", self.brick(i)))
    }
    /// How far brick `i`'s motors turned, in degrees, whichever the direction.
    fn moved(&self, i: usize) -> i64 {
        self.list(i, "tacho")
            .iter()
            .map(|t| t.as_i64().unwrap().abs())
            .sum()
    }
    fn events(&self, i: usize) -> Vec<String> {
        self.list(i, "events")
            .iter()
            .map(|e| e.as_str().unwrap().to_string())
            .collect()
    }
}

/// Longer than any run here takes on a loaded machine; only reached when something hangs.
const BUS_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(150);

/// The emulated bus for this test alone (the tests share one umockdev) and a temporary
/// directory for the test's files, or `None` when the bus cannot run here (SKIPPED is printed).
fn the_bus() -> Option<(MutexGuard<'static, ()>, tempfile::TempDir)> {
    let guard = BUS.lock().unwrap_or_else(|e| e.into_inner());
    bus_available().then(|| (guard, tempfile::tempdir().unwrap()))
}

/// A quiet `steps`-step wander-3 run into `dir`/run on `port`, on a bus started with
/// `bus_args`, that exits with `code`; the bus's report and the run directory.
fn wander3_on_usb(
    dir: &Path,
    bus_args: &[&str],
    port: &str,
    steps: &str,
    code: i32,
) -> (BusRun, PathBuf) {
    let run = dir.join("run");
    let bus = on_bus(
        dir,
        bus_args,
        &[
            NXT,
            "--task",
            "wander3",
            "--port",
            port,
            "--steps",
            steps,
            "--quiet",
            "--run-dir",
            path(&run),
        ],
    );
    bus.assert_exit(code);
    (bus, run)
}

/// The run at `run` completed after at least one reconnection.
fn assert_completed_after_a_reconnect(run: &Path) {
    let s = summary(run);
    assert_eq!(s["exit"]["reason"], "completed");
    assert!(s["reconnects"].as_u64().unwrap() >= 1, "{s}");
}

/// `err` tells how to go on: `nxt-learn --resume RUN`.
fn assert_resume_hint(err: &str, run: &Path) {
    assert!(
        err.contains(&format!("nxt-learn --resume {}", path(run))),
        "{err}"
    );
}

/// Run `cmd` on an emulated bus with `bus_args` (bricks, faults). A run that does not end
/// within [`BUS_TIMEOUT`] is killed with its whole process group (the bus, its ioctl handler,
/// the program) and fails the test with what they printed, instead of hanging it.
fn on_bus(dir: &Path, bus_args: &[&str], cmd: &[&str]) -> BusRun {
    use std::os::unix::process::CommandExt;
    let report = dir.join("bus-report.json");
    let (out_path, err_path) = (dir.join("bus-stdout.txt"), dir.join("bus-stderr.txt"));
    let mut child = common::nxt_process()
        .args(["virtual-brick", "--usb", "--seed", "5", "--usb-report"])
        .arg(&report)
        .args(bus_args)
        .arg("--")
        .args(cmd)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out_path).unwrap())
        .stderr(std::fs::File::create(&err_path).unwrap())
        .process_group(0)
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if start.elapsed() > BUS_TIMEOUT {
            let pgid = nix::unistd::Pid::from_raw(-(child.id() as i32));
            let _ = nix::sys::signal::kill(pgid, nix::sys::signal::Signal::SIGKILL);
            let _ = child.wait();
            panic!(
                "the run on the emulated bus did not end within {BUS_TIMEOUT:?}; it printed:\n{}",
                std::fs::read_to_string(&err_path).unwrap_or_default()
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let out = Output {
        status,
        stdout: std::fs::read(&out_path).unwrap_or_default(),
        stderr: std::fs::read(&err_path).unwrap_or_default(),
    };
    let report = std::fs::read(&report)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .unwrap_or_else(|| {
            panic!(
                "no bus report; virtual-brick said:\n{}",
                String::from_utf8_lossy(&out.stderr)
            )
        });
    BusRun { out, report }
}

/// `nxt-learn list --json` on a bus started with `bus_args`, then the shell commands `then`:
/// the bus's run and what list printed.
fn list_then(dir: &Path, bus_args: &[&str], then: &str) -> (BusRun, Value) {
    let list = dir.join("list.json");
    let script = format!("{NXT} list --json > {}; {then}", path(&list));
    let bus = on_bus(dir, bus_args, &["sh", "-c", &script]);
    (bus, common::json(&list))
}

/// `list` then `doctor --port usb` on a bus started with `bus_args`.
fn list_then_doctor(dir: &Path, bus_args: &[&str]) -> (BusRun, Value) {
    list_then(dir, bus_args, &format!("{NXT} doctor --port usb"))
}

fn summary(run: &Path) -> Value {
    common::json(&run.join("summary.json"))
}

/// Type and opcode of every exchange in the trace, repeats of the same request (a sensor read
/// retried because the answer was not ready yet, which depends on timing) counted once.
fn exchange_kinds(run: &Path) -> Vec<[u8; 2]> {
    let trace = nxt_learn::trace::read_trace(&run.join("trace.jsonl")).unwrap();
    let mut kinds: Vec<[u8; 2]> = Vec::new();
    for e in trace.exchanges() {
        let k = [e.sent[0], e.sent[1]];
        if kinds.last() != Some(&k) {
            kinds.push(k);
        }
    }
    kinds
}

fn exchanges(run: &Path) -> usize {
    let trace = nxt_learn::trace::read_trace(&run.join("trace.jsonl")).unwrap();
    trace.exchanges().count()
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn wander3_runs_in_real_time_over_usb_like_on_sim() {
    let Some((_bus, tmp)) = the_bus() else {
        return;
    };
    let usb_run = tmp.path().join("usb");
    let common = [
        "--task", "wander3", "--steps", "100", "--seed", "7", "--quiet",
    ];
    let mut cmd = vec![NXT, "--port", "usb", "--run-dir", path(&usb_run)];
    cmd.extend(common);
    let bus = on_bus(tmp.path(), &[], &cmd);
    bus.assert_exit(0);
    let s = summary(&usb_run);
    assert_eq!(s["exit"]["reason"], "completed");
    assert_eq!(s["steps"], 100);
    assert_eq!(s["port"], "usb");
    // Late steps depend on the machine's load, so they are reported, not asserted (the
    // docs/measurements.md has the measured figures; `nxt-learn bench realtime` is the speed test).
    skip_note(&format!(
        "usb wander3: {} overruns, observe {} (wall-clock, not asserted)",
        s["timing"]["overruns"], s["timing"]["observe"]
    ));
    // Every exchange went over the bus as one bulk OUT packet.
    assert_eq!(
        bus.brick(0)["telegrams"].as_u64().unwrap() as usize,
        exchanges(&usb_run)
    );
    assert_eq!(bus.events(0).first().map(String::as_str), Some("claim"));
    assert_eq!(bus.events(0).last().map(String::as_str), Some("release"));

    let sim_run = tmp.path().join("sim");
    let out = common::nxt_process()
        .args([
            "--port",
            "sim",
            "--speed",
            "max",
            "--run-dir",
            path(&sim_run),
        ])
        .args(common)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (usb, sim) = (exchange_kinds(&usb_run), exchange_kinds(&sim_run));
    assert!(usb.len() > 300, "{} exchange kinds", usb.len());
    if let Some(i) = (0..usb.len().min(sim.len())).find(|&i| usb[i] != sim[i]) {
        panic!(
            "exchange {i} differs: usb {:02x?}, sim {:02x?}",
            &usb[i..(i + 5).min(usb.len())],
            &sim[i..(i + 5).min(sim.len())]
        );
    }
    assert_eq!(usb.len(), sim.len());
}

#[test]
fn doctor_list_and_serial_selection_with_two_bricks() {
    let Some((_bus, tmp)) = the_bus() else {
        return;
    };
    let (bus, listed) = list_then_doctor(tmp.path(), &["--bricks", "2"]);
    common::assert_doctor_ready_but_for_timing(&bus.stdout(), bus.code());
    let mut serials: Vec<String> = listed["usb"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| {
            assert_eq!(b["access"]["access"], "accessible", "{b}");
            b["serial"].as_str().unwrap().to_string()
        })
        .collect();
    serials.sort();
    let mut want: Vec<String> = (0..2)
        .map(|i| bus.brick(i)["serial"].as_str().unwrap().to_string())
        .collect();
    want.sort();
    assert_eq!(serials, want);

    // The same seed gives the same serials: drive the second brick by its serial.
    let second = bus.brick(1)["serial"].as_str().unwrap().to_string();
    let port = format!("usb:{second}");
    let (bus, _) = wander3_on_usb(tmp.path(), &["--bricks", "2"], &port, "12", 0);
    assert_eq!(bus.brick(1)["serial"], second.as_str());
    assert!(
        bus.moved(1) > 100,
        "the second brick's motors: {}",
        bus.brick(1)
    );
    assert_eq!(
        bus.moved(0),
        0,
        "the first brick's motors: {}",
        bus.brick(0)
    );
    assert_eq!(bus.brick(0)["telegrams"], 0);
}

#[test]
fn unplugged_brick_that_returns_is_found_again() {
    let Some((_bus, tmp)) = the_bus() else {
        return;
    };
    let fault = ["--usb-fault", "unplug-after@100:1000"];
    let (bus, run) = wander3_on_usb(tmp.path(), &fault, "usb", "40", 0);
    assert_completed_after_a_reconnect(&run);
    let ev = bus.events(0);
    let at = |what: &str| ev.iter().position(|e| e == what);
    let (gone, back) = (at("unplugged").unwrap(), at("plugged in").unwrap());
    assert!(gone < back, "{ev:?}");
    assert!(ev[back..].iter().any(|e| e == "claim"), "{ev:?}");
}

#[test]
fn unplugged_brick_that_stays_away_ends_the_run_with_the_resume_hint() {
    let Some((_bus, tmp)) = the_bus() else {
        return;
    };
    let fault = ["--usb-fault", "unplug-after@80"];
    let (bus, run) = wander3_on_usb(tmp.path(), &fault, "usb", "200", 2);
    let err = bus.stderr();
    assert_resume_hint(&err, &run);
    assert!(run.join("q.json").is_file() && run.join("checkpoint.json").is_file());
    // Motors off was attempted on the way out (it fails: the brick is gone).
    assert!(err.contains("motors off"), "{err}");
    let s = summary(&run);
    assert!(s["steps"].as_u64().unwrap() < 200, "{s}");
}

/// A bulk IN read that nothing answers is in flight when the brick leaves: like usbfs, the
/// bus ends it with "no device" at the unplug. (When an unplug could catch a URB that was then
/// never reapable, libusb polled it for ever: the run hung in about one unplug in 25.)
#[test]
fn an_unplug_ends_a_transfer_in_flight_with_no_device() {
    let Some((_bus, tmp)) = the_bus() else {
        return;
    };
    if !pyusb() {
        return;
    }
    // The read's own timeout (30 s) is far past the unplug (10 s): ending with ENODEV rather
    // than a timeout is the unplug's doing. 10 s, not 1: while the learning tests ran beside
    // it, python took over 4 s to import pyusb and found no brick left to read from. The
    // read waits on a timer, so the 10 s cost no CPU.
    let script = "import usb.core\n\
        d = usb.core.find(idVendor=0x0694, idProduct=0x0002)\n\
        if d is None:\n    raise SystemExit('the brick left before python was ready')\n\
        d.set_configuration()\n\
        try:\n    d.read(0x82, 64, timeout=30000)\n    print('read returned')\n\
        except usb.core.USBError as e:\n    print('errno', e.errno)\n";
    let bus = on_bus(
        tmp.path(),
        &["--usb-fault", "unplug@10000"],
        &[path(&common::python()), "-c", script],
    );
    assert_eq!(bus.stdout().trim(), "errno 19", "{}", bus.stderr());
    let events = bus.events(0);
    assert!(
        events
            .iter()
            .any(|e| e == "1 URB(s) in flight ended by the unplug"),
        "{events:?}"
    );
}

fn pyusb() -> bool {
    python_imports("usb.core", "pyusb")
}

#[test]
fn busy_brick_is_listed_busy_and_the_error_names_the_holder() {
    let Some((_bus, tmp)) = the_bus() else {
        return;
    };
    // A `sleep` holding the device node open plays the other program. The run starts once
    // the holder is `sleep` (not the shell it forks from) with the node open (up to 30 s).
    let hold_and_run = format!(
        "sleep 60 3<>/dev/bus/usb/001/002 & holder=$!; \
         i=0; until [ -e /proc/$holder/fd/3 ] && [ \"$(cat /proc/$holder/comm)\" = sleep ]; do \
           i=$((i+1)); [ $i -gt 600 ] && {{ echo 'the holder never opened the node' >&2; exit 9; }}; \
           sleep 0.05; done; \
         {NXT} --task wander3 --port usb --steps 5 --quiet --run-dir {}; rc=$?; kill $holder; exit $rc",
        path(&tmp.path().join("run"))
    );
    let (bus, listed) = list_then(tmp.path(), &["--usb-fault", "busy"], &hold_and_run);
    assert_eq!(listed["usb"][0]["access"]["access"], "busy", "{listed}");
    bus.assert_exit(2);
    let err = bus.stderr();
    assert!(err.contains("in use by another program"), "{err}");
    assert!(err.contains("held by sleep (pid"), "{err}");
    assert!(bus.events(0).iter().any(|e| e == "claim refused: busy"));
}

#[test]
fn permission_denied_points_at_the_udev_rule() {
    let Some((_bus, tmp)) = the_bus() else {
        return;
    };
    let (bus, listed) = list_then_doctor(tmp.path(), &["--usb-fault", "eacces"]);
    assert_eq!(
        listed["usb"][0]["access"]["access"], "permission-denied",
        "{listed}"
    );
    assert_ne!(bus.code(), Some(0));
    assert!(
        bus.stdout().contains("scripts/install-udev-rule"),
        "{}",
        bus.stdout()
    );
    assert_eq!(bus.brick(0)["telegrams"], 0);
}

#[test]
fn stalled_endpoint_is_cleared_and_the_run_goes_on() {
    let Some((_bus, tmp)) = the_bus() else {
        return;
    };
    let (bus, run) = wander3_on_usb(tmp.path(), &["--usb-fault", "stall@40"], "usb", "20", 0);
    let ev = bus.events(0);
    let stall = ev
        .iter()
        .position(|e| e == "stall on bulk OUT packet 40")
        .unwrap();
    assert_eq!(
        ev.get(stall + 1).map(String::as_str),
        Some("clear halt 0x01"),
        "{ev:?}"
    );
    assert_completed_after_a_reconnect(&run);
}

fn nxt_python_with_pyusb() -> bool {
    python_imports("nxt, usb.core", "nxt-python's usb backend")
}

/// Whether the clients' python can import `modules`; a skip naming `what` when it cannot.
fn python_imports(modules: &str, what: &str) -> bool {
    let python = common::python();
    if common::python_imports(&python, modules) {
        common::tool_ran(what);
        true
    } else {
        common::skip(&format!(
            "{what} ({modules} not importable by {}: pip install nxt-python pyusb in a venv, \
             and point NXT_LEARN_PYTHON at its python)",
            python.display()
        ));
        false
    }
}

#[test]
fn nxt_python_usb_backend_passes_the_checks() {
    let Some((_bus, tmp)) = the_bus() else {
        return;
    };
    if !nxt_python_with_pyusb() {
        return;
    }
    let script: PathBuf = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/nxt-python-check");
    let bus = on_bus(
        tmp.path(),
        &[],
        &[
            path(&common::python()),
            path(&script),
            "--usb",
            "--timeout",
            "30",
        ],
    );
    let report: Value = serde_json::from_str(bus.stdout().trim()).unwrap_or_else(|e| {
        panic!(
            "no JSON from the check ({e}): {}{}",
            bus.stdout(),
            bus.stderr()
        )
    });
    assert_eq!(report["ok"], true, "{report}");
    assert_eq!(bus.code(), Some(0));
    assert_eq!(report["checks"]["connect"]["value"]["backend"], "usb");
    let serial = bus.brick(0)["serial"].as_str().unwrap();
    assert_eq!(report["checks"]["usb_serial"]["value"]["serial"], serial);
    assert_eq!(report["checks"]["firmware"]["value"]["firmware"], "1.31");
    // nxt-python resets the device before configuring it.
    assert_eq!(bus.events(0).first().map(String::as_str), Some("reset"));
}

/// The periods of every step but the first (which starts the schedule), in ms.
fn periods(run: &Path) -> Vec<f64> {
    let (rows, _) = nxt_learn::run::outputs::read_steps(&run.join("steps.csv")).unwrap();
    rows.iter().skip(1).map(|r| r.period_ms).collect()
}

/// SETOUTPUTSTATE telegrams in a run's trace: the motor commands its run sent.
fn motor_commands(run: &Path) -> u64 {
    let trace = nxt_learn::trace::read_trace(&run.join("trace.jsonl")).unwrap();
    trace
        .exchanges()
        .filter(|e| e.sent.len() >= 2 && e.sent[0] & 0x7f == 0x00 && e.sent[1] == 0x04)
        .count() as u64
}

#[test]
fn two_usb_bricks_and_a_pty_brick_learn_at_once_in_real_time() {
    let Some((_bus, tmp)) = the_bus() else {
        return;
    };
    // 200 steps of 250 ms, with set-up: the pty brick outlives the run.
    let pty = common::PtyBrick::start_for(&[], 150);
    let bt = format!("bt:{}", pty.link.display());
    let fleet = tmp.path().join("fleet");
    let cmd = [
        NXT,
        "--task",
        "wander2",
        "--steps",
        "200",
        "--port",
        &bt,
        "--ports",
        "all-usb",
        "--run-dir",
        path(&fleet),
    ];
    let bus = on_bus(tmp.path(), &["--bricks", "2"], &cmd);
    bus.assert_exit(0);
    let f = common::json(&fleet.join("fleet.json"));
    let bricks = f["bricks"].as_array().unwrap();
    assert_eq!(bricks.len(), 3, "{f}");
    let mut usb_seen = 0;
    for b in bricks {
        let (name, port) = (b["name"].as_str().unwrap(), b["port"].as_str().unwrap());
        let run = fleet.join(name);
        let s = summary(&run);
        assert_eq!(s["exit"]["reason"], "completed", "{name}: {s}");
        assert_eq!(s["steps"], 200, "{name}");
        // Every brick keeps its own 250 ms schedule: never faster than it (a mean period of
        // at least 225 ms). How late the steps come is a measurement of the machine's load,
        // so it is reported, not asserted: under `stress --cpu 4` with builds beside it a USB
        // brick's median was 10 ms off, and inside the whole suite (load average 20) one's
        // mean period was 275.7 ms. docs/measurements.md has the figures of an idle machine.
        let periods = periods(&run);
        let mean = periods.iter().sum::<f64>() / periods.len() as f64;
        assert!(mean >= 225.0, "{name}: mean period {mean:.1} ms");
        let mut devs: Vec<f64> = periods.iter().map(|p| (p - 250.0).abs()).collect();
        devs.sort_by(f64::total_cmp);
        let p50 = devs[devs.len() / 2];
        let p99 = devs[(devs.len() * 99 / 100).min(devs.len() - 1)];
        skip_note(&format!(
            "fleet brick {name}: mean period {mean:.1} ms, |period - 250| p50 {p50:.2} p99 {p99:.2} ms, {} overruns (wall-clock, not asserted)",
            s["timing"]["overruns"]
        ));
        let Some(serial) = port.strip_prefix("usb:") else {
            assert_eq!(port, bt);
            continue;
        };
        usb_seen += 1;
        // The bus brick with this serial got every telegram of this run and no other: its
        // motor commands are this run's.
        let i = (0..2)
            .find(|&i| bus.brick(i)["serial"] == serial)
            .unwrap_or_else(|| panic!("no bus brick {serial}: {}", bus.report));
        assert_eq!(
            bus.brick(i)["telegrams"].as_u64().unwrap() as usize,
            exchanges(&run),
            "{name}"
        );
        let commands = motor_commands(&run);
        assert!(commands >= 200, "{name}: {commands} motor commands");
        assert_eq!(
            bus.brick(i)["motor_commands"].as_u64().unwrap(),
            commands,
            "{name}"
        );
        assert!(bus.moved(i) > 100, "{name}: {}", bus.brick(i));
    }
    assert_eq!(usb_seen, 2);
}

#[test]
fn a_fleet_brick_unplugged_for_good_leaves_with_the_hint_and_resume_brings_it_back() {
    let Some((_bus, tmp)) = the_bus() else {
        return;
    };
    let fleet = tmp.path().join("fleet");
    let learn = [
        NXT,
        "--task",
        "wander2",
        "--steps",
        "40",
        "--ports",
        "all-usb",
        "--reconnect-tries",
        "1",
        "--reconnect-backoff",
        "100ms",
    ];
    let mut cmd = learn.to_vec();
    cmd.extend(["--run-dir", path(&fleet)]);
    // The second brick leaves the bus at its 60th packet (about step 15) and stays away.
    let bus = on_bus(
        tmp.path(),
        &["--bricks", "2", "--usb-fault", "b2:unplug-after@60"],
        &cmd,
    );
    bus.assert_exit(2);
    let err = bus.stderr();
    assert_resume_hint(&err, &fleet);
    let gone = bus.brick(1)["serial"].as_str().unwrap().to_string();
    let stayed = bus.brick(0)["serial"].as_str().unwrap().to_string();
    let (gone_dir, stayed_dir) = (
        fleet.join(format!("usb-{gone}")),
        fleet.join(format!("usb-{stayed}")),
    );
    let lost = summary(&gone_dir);
    assert_eq!(lost["exit"]["reason"], "link-lost", "{lost}");
    let at = lost["steps"].as_u64().unwrap();
    assert!(at < 40, "{lost}");
    assert!(gone_dir.join("checkpoint.json").is_file());
    let done = summary(&stayed_dir);
    assert_eq!(done["exit"]["reason"], "completed", "{done}");
    assert_eq!(done["steps"], 40);

    // Plugged in again (the same seed: the same serials), `--resume` takes it back in.
    let resume = [NXT, "--resume", path(&fleet)];
    let bus = on_bus(tmp.path(), &["--bricks", "2"], &resume);
    bus.assert_exit(0);
    let back = summary(&gone_dir);
    assert_eq!(back["exit"]["reason"], "completed", "{back}");
    assert_eq!(back["steps"], 40);
    assert_eq!(back["started_at_step"].as_u64().unwrap(), at);
    // Only the brick that came back was driven by the resume.
    assert_eq!(bus.brick(0)["telegrams"], 0, "{}", bus.report);
    assert!(bus.brick(1)["motor_commands"].as_u64().unwrap() > 0);
}
