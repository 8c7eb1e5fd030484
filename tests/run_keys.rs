#![allow(clippy::unwrap_used)]
#![cfg(unix)] // pseudo-terminals and Unix signals: nothing of this exists on Windows
//! The keyboard controls of a real-time run, through the real binary with its stdin on a
//! pseudo-terminal: space pauses (motors commanded off, no steps) and resumes, `e` toggles
//! exploit-only (those steps marked in steps.csv), `s` saves and stops, `q` and the Ctrl-C key
//! stop; every way out exits 0, saves q.json and checkpoint.json and gives the terminal back out
//! of raw mode. A second Ctrl-C ends a run stuck inside a slow link exchange.
//!
//! crossterm reads keys from stdin when stdin is a terminal (else it opens /dev/tty), so the pty
//! slave as stdin is enough: no controlling terminal, no setsid. stdout and stderr go to files,
//! so nobody has to drain the pty master, except in one Ctrl-C test, which reads stderr back from
//! the terminal to check that raw mode leaves output processing on. The binary runs in a temporary
//! directory, on the configs built into it. Progress is observed in trace.jsonl, which the run
//! flushes at every step record (steps.csv is only flushed at checkpoints); every wait polls for
//! an observable change with a generous timeout, and nothing asserts wall-clock speed.

use std::fs::File;
use std::io::Write;
use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nix::poll::{PollFd, PollFlags, PollTimeout};
use nix::sys::termios::{tcgetattr, LocalFlags, OutputFlags};
use serde_json::Value;

use crate::common;

/// Long enough for a loaded 2-core machine; only reached when something is wrong.
const TIMEOUT: Duration = Duration::from_secs(60);

/// The child process, killed if the test fails before it exits.
struct Run {
    child: Child,
    keys: File,
    slave: OwnedFd,
    dir: PathBuf,
    stderr: PathBuf,
    /// What the program wrote to the terminal, when its stderr is the pty.
    screen: Option<Screen>,
    _tmp: tempfile::TempDir,
}

/// Reads the pty master on a thread so the program never blocks writing to its terminal.
struct Screen {
    bytes: Arc<Mutex<Vec<u8>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Screen {
    fn start(master: OwnedFd) -> Screen {
        let bytes = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (b, st) = (bytes.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let mut buf = [0u8; 4096];
            // Poll with a timeout: the test holds the slave open, so EOF never comes. Once told
            // to stop (the program has exited), read what is left without waiting, then end.
            loop {
                let stopping = st.load(Ordering::SeqCst);
                let wait = if stopping { 0u16 } else { 50 };
                let mut fds = [PollFd::new(master.as_fd(), PollFlags::POLLIN)];
                match nix::poll::poll(&mut fds, PollTimeout::from(wait)) {
                    Ok(0) if stopping => return,
                    Ok(0) => continue,
                    Ok(_) => {}
                    Err(_) => return,
                }
                match nix::unistd::read(master.as_raw_fd(), &mut buf) {
                    Ok(0) | Err(_) => return,
                    Ok(n) => b.lock().unwrap().extend_from_slice(&buf[..n]),
                }
            }
        });
        Screen {
            bytes,
            stop,
            thread: Some(thread),
        }
    }

    /// Everything the program wrote; call after it exited (its last write is then in the pty).
    fn finish(&mut self) -> Vec<u8> {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            t.join().unwrap();
        }
        self.bytes.lock().unwrap().clone()
    }
}

impl Drop for Screen {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

impl Run {
    /// `nxt-learn` learning wander1 in real time on the sim, stdin on a fresh pty (and stderr
    /// too when `stderr_on_pty`), with `extra` arguments.
    fn start(stderr_on_pty: bool, extra: &[String]) -> Run {
        let (tmp, dir) = common::run_dir();
        let stderr = tmp.path().join("stderr.txt");
        let pty = nix::pty::openpty(None, None).unwrap();
        // The terminal starts in cooked mode, so "canonical again after the run" means restored.
        assert!(canonical(&pty.slave), "a fresh pty is in canonical mode");
        let err = if stderr_on_pty {
            Stdio::from(pty.slave.try_clone().unwrap())
        } else {
            Stdio::from(File::create(&stderr).unwrap())
        };
        let child = common::nxt_process()
            .args(["--task", "wander1", "--port", "sim", "--speed", "realtime"])
            .args(["--steps", "400", "--seed", "1", "--run-dir"])
            .arg(&dir)
            .args(extra)
            // Outside the checkout: the configs built into the binary, not ./configs/ files
            // someone may be editing.
            .current_dir(tmp.path())
            .stdin(Stdio::from(pty.slave.try_clone().unwrap()))
            .stdout(Stdio::from(
                File::create(tmp.path().join("stdout.txt")).unwrap(),
            ))
            .stderr(err)
            .spawn()
            .unwrap();
        let screen = stderr_on_pty.then(|| Screen::start(pty.master.try_clone().unwrap()));
        Run {
            child,
            keys: File::from(pty.master),
            slave: pty.slave,
            dir,
            stderr,
            screen,
            _tmp: tmp,
        }
    }

    fn press(&mut self, key: &[u8]) {
        self.keys.write_all(key).unwrap();
        self.keys.flush().unwrap();
    }

    /// The trace's complete lines so far (a line being written is skipped).
    fn trace(&self) -> Vec<Value> {
        read_trace(&self.dir.join("trace.jsonl"))
    }

    /// Step records in the trace so far.
    fn steps(&self) -> usize {
        self.count("step")
    }

    /// Trace records of `kind` so far.
    fn count(&self, kind: &str) -> usize {
        self.trace().iter().filter(|r| r["kind"] == kind).count()
    }

    /// Poll until `ok` holds; fail with `what` (and the program's stderr) after [`TIMEOUT`].
    fn wait_for(&mut self, what: &str, mut ok: impl FnMut(&Run) -> bool) {
        let start = Instant::now();
        while !ok(self) {
            if let Ok(Some(st)) = self.child.try_wait() {
                panic!("nxt-learn exited ({st}) before {what}\n{}", self.log());
            }
            if start.elapsed() > TIMEOUT {
                panic!("timed out waiting for {what}\n{}", self.log());
            }
            std::thread::sleep(Duration::from_millis(25));
        }
    }

    /// Wait until `n` more steps than now are in the trace.
    fn wait_steps(&mut self, n: usize) {
        let target = self.steps() + n;
        self.wait_for(&format!("{target} steps"), |r| r.steps() >= target);
    }

    /// Wait for the trace event `name`.
    fn wait_event(&mut self, name: &str) {
        self.wait_for(&format!("the {name} event"), |r| {
            r.trace()
                .iter()
                .any(|e| e["kind"] == "event" && e["event"] == name)
        });
    }

    /// Wait until the run is inside an exchange whose reply a `delay@N` fault holds back: the
    /// sim link says so on stderr as it happens, before it waits (stderr must be the file).
    fn wait_stuck(&mut self) {
        let held = |r: &Run| {
            std::fs::read_to_string(&r.stderr)
                .unwrap_or_default()
                .contains("is held back")
        };
        self.wait_for("the link to hang in a delayed exchange", held);
        assert!(self.count("exchange") < 94, "stuck in a delayed exchange");
    }

    fn wait_exit(&mut self) -> ExitStatus {
        let start = Instant::now();
        loop {
            if let Some(st) = self.child.try_wait().unwrap() {
                return st;
            }
            if start.elapsed() > TIMEOUT {
                panic!("nxt-learn did not exit\n{}", self.log());
            }
            std::thread::sleep(Duration::from_millis(25));
        }
    }

    /// Wait for the process to end by signal `sig`, the default way (what a second Ctrl-C or
    /// signal does to a run that cannot stop by itself).
    fn wait_ended_by(&mut self, sig: i32) {
        let status = self.wait_exit();
        assert_eq!(status.signal(), Some(sig), "{status}\n{}", self.log());
    }

    fn log(&self) -> String {
        let err = match &self.screen {
            Some(s) => String::from_utf8_lossy(&s.bytes.lock().unwrap()).into_owned(),
            None => std::fs::read_to_string(&self.stderr).unwrap_or_default(),
        };
        format!("--- stderr ---\n{err}")
    }

    fn json(&self, name: &str) -> Value {
        common::json(&self.dir.join(name))
    }

    /// The run stopped resumably: summary.json says `stopped` after at least 3 of its 400
    /// steps, the checkpoint is at its last step and not finished, and q.json is there.
    fn assert_stopped_resumably(&self) {
        let summary = self.json("summary.json");
        assert_eq!(summary["exit"]["reason"], "stopped");
        let steps = summary["steps"].as_u64().unwrap();
        assert!((3..400).contains(&steps), "{steps} steps");
        let cp = self.json("checkpoint.json");
        assert_eq!(cp["finished"], false);
        assert_eq!(cp["step"].as_u64().unwrap(), steps);
        assert!(self.json("q.json").is_object());
    }

    /// The process was ended inside a stuck exchange: nothing saved at exit, but the last
    /// checkpoint (at step 10 or later) is there to resume from.
    fn assert_ended_with_a_checkpoint(&self) {
        let cp = self.json("checkpoint.json");
        assert_eq!(cp["finished"], false);
        assert!(cp["step"].as_u64().unwrap() >= 10, "{cp}");
        assert!(!self.dir.join("summary.json").exists());
    }
}

/// `extra` and faults that hold back every reply from the sim link's exchange 90 (step 11 or
/// so, after the step-10 checkpoint) by 100 s, with a longer timeout: the loop hangs inside one
/// exchange, reading no keys, as on a link that answers very slowly. Of any four exchanges in
/// a row one expects a reply.
fn stuck_on_the_link(extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
    args.extend(["--timeout".to_string(), "60s".to_string()]);
    for n in 90..94 {
        args.push("--fault".into());
        args.push(format!("delay@{n}:100000"));
    }
    args
}

fn canonical(fd: &OwnedFd) -> bool {
    let t = tcgetattr(fd).unwrap();
    t.local_flags
        .contains(LocalFlags::ICANON | LocalFlags::ECHO)
}

/// Raw for keys (no line editing, no echo), but "\n" still becomes "\r\n" on output.
fn assert_raw_input_cooked_output(fd: &OwnedFd) {
    let t = tcgetattr(fd).unwrap();
    assert!(
        !t.local_flags
            .intersects(LocalFlags::ICANON | LocalFlags::ECHO),
        "the terminal is in raw mode while the run reads keys"
    );
    assert!(
        t.output_flags
            .contains(OutputFlags::OPOST | OutputFlags::ONLCR),
        "raw mode keeps output processing, so log lines start at the margin"
    );
}

fn read_trace(path: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let complete = match text.rfind('\n') {
        Some(end) => &text[..end],
        None => "",
    };
    complete
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Index of the one `stop` event in the trace, whose detail starts with `how` and says the
/// motors were commanded off.
fn stop_event(trace: &[Value], how: &str) -> usize {
    let stop = event_at(trace, "stop");
    let detail = trace[stop]["detail"].as_str().unwrap();
    assert!(
        detail.starts_with(how) && detail.contains("motors commanded off"),
        "{detail}"
    );
    stop
}

/// Index of the last step record before `end`.
fn last_step_before(trace: &[Value], end: usize) -> usize {
    (0..end)
        .rev()
        .find(|&i| trace[i]["kind"] == "step")
        .unwrap()
}

/// Index of the one event `name` in the trace.
fn event_at(trace: &[Value], name: &str) -> usize {
    let found: Vec<usize> = (0..trace.len())
        .filter(|&i| trace[i]["kind"] == "event" && trace[i]["event"] == name)
        .collect();
    assert_eq!(found.len(), 1, "exactly one {name} event: {found:?}");
    found[0]
}

/// A SETOUTPUTSTATE exchange (either reply type) as (port, power, reply status).
fn set_output(rec: &Value) -> Option<(u8, i8, Option<u8>)> {
    if rec["kind"] != "exchange" {
        return None;
    }
    let sent = hex::decode(rec["sent"].as_str()?).ok()?;
    if sent.len() != 12 || sent[1] != 0x04 || (sent[0] != 0x00 && sent[0] != 0x80) {
        return None;
    }
    let status = rec["recv"]
        .as_str()
        .and_then(|r| hex::decode(r).ok())
        .and_then(|r| r.get(2).copied());
    Some((sent[2], sent[3] as i8, status))
}

/// Both wheels were commanded to power 0 (and the brick said OK) within `recs`.
fn motors_off_in(recs: &[Value]) -> bool {
    let mut ports: Vec<u8> = recs
        .iter()
        .filter_map(set_output)
        .filter(|&(_, power, status)| power == 0 && status == Some(0))
        .map(|(port, _, _)| port)
        .collect();
    ports.sort_unstable();
    ports.dedup();
    ports.len() >= 2
}

/// steps.csv rows as (step, exploit).
fn exploit_column(path: &Path) -> Vec<(u64, bool)> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let step = header.iter().position(|&h| h == "step").unwrap();
    let exploit = header.iter().position(|&h| h == "exploit").unwrap();
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[step].parse().unwrap(), f[exploit] == "1")
        })
        .collect()
}

#[test]
fn pause_exploit_and_save_and_stop_by_keys() {
    let mut run = Run::start(false, &[]);
    run.wait_steps(4);
    assert_raw_input_cooked_output(&run.slave);

    run.press(b" ");
    run.wait_event("pause");
    let paused_at = run.steps();
    // Several of the pause loop's 50 ms rounds, and more than a step period.
    std::thread::sleep(Duration::from_millis(1500));
    assert_eq!(run.steps(), paused_at, "no steps while paused");
    run.press(b" ");
    run.wait_event("resume");
    run.wait_steps(2);

    run.press(b"e");
    run.wait_event("exploit-on");
    run.wait_steps(3);
    run.press(b"e");
    run.wait_event("exploit-off");
    run.wait_steps(2);

    run.press(b"s");
    let status = run.wait_exit();
    assert!(status.success(), "exit {status}\n{}", run.log());
    assert!(canonical(&run.slave), "raw mode undone at exit");

    let trace = run.trace();
    let pause = event_at(&trace, "pause");
    let resume = event_at(&trace, "resume");
    let on = event_at(&trace, "exploit-on");
    let off = event_at(&trace, "exploit-off");
    let stop = stop_event(&trace, "saved and stopped");
    assert!(pause < resume && resume < on && on < off && off < stop);

    // The pause commands the motors off right before its event (after the last step), and
    // nothing drives them or runs a step until the resume.
    assert!(
        motors_off_in(&trace[last_step_before(&trace, pause)..pause]),
        "both wheels commanded to power 0 at the pause"
    );
    for rec in &trace[pause..resume] {
        assert_ne!(rec["kind"], "step", "a step ran while paused: {rec}");
        if let Some((port, power, _)) = set_output(rec) {
            assert_eq!(power, 0, "port {port} driven while paused: {rec}");
        }
    }
    assert!(
        motors_off_in(&trace[last_step_before(&trace, stop)..stop]),
        "motors off at exit"
    );

    // Steps from the exploit-on boundary up to the exploit-off boundary are marked.
    let from = trace[on]["step"].as_u64().unwrap();
    let to = trace[off]["step"].as_u64().unwrap();
    assert!(to >= from + 3, "exploit steps {from}..{to}");
    let rows = exploit_column(&run.dir.join("steps.csv"));
    let summary = run.json("summary.json");
    assert_eq!(rows.len() as u64, summary["steps"].as_u64().unwrap());
    for (step, exploit) in rows {
        assert_eq!(exploit, (from..to).contains(&step), "steps.csv step {step}");
    }

    assert_eq!(summary["exit"]["reason"], "save-and-stop");
    // `s` saves and stops resumably, like `q`, and says how to continue (issue 17 item 3).
    assert_eq!(run.json("checkpoint.json")["finished"], false);
    assert!(run.log().contains("nxt-learn --resume"), "{}", run.log());
    assert!(run.json("q.json").is_object());
}

#[test]
fn q_stops_and_saves() {
    let mut run = Run::start(false, &[]);
    run.wait_steps(3);
    run.press(b"q");
    let status = run.wait_exit();
    assert!(status.success(), "exit {status}\n{}", run.log());
    assert!(canonical(&run.slave), "raw mode undone at exit");

    stop_event(&run.trace(), "stopped");
    // Stopped, not finished: the checkpoint is at the last step and can be resumed.
    run.assert_stopped_resumably();
    let err = std::fs::read_to_string(&run.stderr).unwrap();
    assert!(err.contains("nxt-learn --resume"), "{err}");
}

#[test]
fn ctrl_c_key_stops_and_output_keeps_to_the_margin() {
    let mut run = Run::start(true, &[]);
    run.wait_steps(3);
    assert_raw_input_cooked_output(&run.slave);
    // In raw mode Ctrl-C is a key (no SIGINT): byte 0x03.
    run.press(b"\x03");
    let status = run.wait_exit();
    assert!(status.success(), "exit {status}\n{}", run.log());
    assert!(canonical(&run.slave), "raw mode undone at exit");
    assert_eq!(run.json("summary.json")["exit"]["reason"], "stopped");

    let screen = run.screen.as_mut().unwrap().finish();
    let text = String::from_utf8_lossy(&screen);
    assert!(text.contains("stopped at step"), "{text}");
    // Every line end reached the terminal as "\r\n": none left the cursor mid-line.
    let bare =
        (0..screen.len()).find(|&i| screen[i] == b'\n' && (i == 0 || screen[i - 1] != b'\r'));
    assert_eq!(bare, None, "a bare line feed on the terminal:\n{text:?}");
}

#[test]
fn second_ctrl_c_ends_a_run_stuck_on_the_link() {
    let mut run = Run::start(false, &stuck_on_the_link(&[]));
    run.wait_stuck();

    // The first Ctrl-C asks for a stop the loop cannot see yet; the second ends the process.
    run.press(b"\x03");
    std::thread::sleep(Duration::from_millis(200));
    run.press(b"\x03");
    run.wait_ended_by(nix::libc::SIGINT);
    assert!(
        canonical(&run.slave),
        "terminal given back before the process ended"
    );
    run.assert_ended_with_a_checkpoint();
}

/// Send `sig` to the run's process.
fn send(run: &Run, sig: nix::sys::signal::Signal) {
    common::signal(&run.child, sig);
}

/// A signal stops a real-time run as `q` does, keyboard or not: exit 0, the `stop` event after
/// both wheels were commanded off, q.json, summary.json and a resumable checkpoint written.
fn signal_stops_and_saves(sig: nix::sys::signal::Signal, keyboard: bool) {
    let extra: Vec<String> = if keyboard {
        Vec::new()
    } else {
        vec!["--no-keys".into()]
    };
    let mut run = Run::start(false, &extra);
    run.wait_steps(3);
    if keyboard {
        assert_raw_input_cooked_output(&run.slave);
    } else {
        assert!(canonical(&run.slave), "--no-keys leaves the terminal alone");
    }
    send(&run, sig);
    let status = run.wait_exit();
    assert!(status.success(), "{sig}: exit {status}\n{}", run.log());
    assert!(canonical(&run.slave), "terminal in cooked mode at exit");

    let trace = run.trace();
    let stop = stop_event(&trace, "stopped");
    assert!(
        motors_off_in(&trace[last_step_before(&trace, stop)..stop]),
        "motors off at exit"
    );
    run.assert_stopped_resumably();
}

#[test]
fn sigterm_stops_and_saves_without_keys() {
    signal_stops_and_saves(nix::sys::signal::Signal::SIGTERM, false);
}

#[test]
fn sigint_stops_and_saves_without_keys() {
    signal_stops_and_saves(nix::sys::signal::Signal::SIGINT, false);
}

#[test]
fn sighup_stops_and_saves_without_keys() {
    signal_stops_and_saves(nix::sys::signal::Signal::SIGHUP, false);
}

#[test]
fn sighup_stops_and_saves_with_the_keyboard_on() {
    signal_stops_and_saves(nix::sys::signal::Signal::SIGHUP, true);
}

#[test]
fn second_signal_ends_a_no_keys_run_stuck_on_the_link() {
    use nix::sys::signal::Signal;
    // Stuck as in `second_ctrl_c_ends_a_run_stuck_on_the_link`, keyboard off.
    let mut run = Run::start(false, &stuck_on_the_link(&["--no-keys"]));
    run.wait_stuck();

    // The first signal asks for a stop, which the stuck loop cannot act on yet: still running
    // (the delayed reply is 100 s away).
    send(&run, Signal::SIGTERM);
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        run.child.try_wait().unwrap().is_none(),
        "the first signal only asks for a stop\n{}",
        run.log()
    );
    // The second, of another kind, ends the process the default way for that signal.
    send(&run, Signal::SIGHUP);
    run.wait_ended_by(nix::libc::SIGHUP);
    run.assert_ended_with_a_checkpoint();
}
