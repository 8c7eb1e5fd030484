//! Helpers shared by the integration tests: the binary and the runs most tests start with,
//! run-directory JSON, traces and the report's SVG texts, a brick on the in-process virtual
//! brick, the virtual brick on a pty, and the skip rule of the tests that drive real tools
//! (umockdev, chromium, Wine, nxt-python).

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use nxt_learn::brick::{Brick, BrickOptions};
use nxt_learn::clock::{SharedClock, VirtualClock};
use nxt_learn::link::sim::SimLink;
use nxt_learn::link::OpenOptions;
use nxt_learn::robot::RobotConfig;
use nxt_learn::run::RunConfig;
use nxt_learn::sim::firmware::{Interface, SimOptions, VirtualBrick};
use nxt_learn::sim::link_model::LinkModelKind;

/// `nxt-learn virtual-brick --pty` serving on a symlink in a temporary directory; killed on
/// drop.
pub struct PtyBrick {
    /// The server process.
    pub child: Child,
    /// The `--link` symlink to the pty.
    pub link: PathBuf,
    /// What the server wrote to stderr so far (also passed on to the test's stderr).
    log: std::sync::Arc<std::sync::Mutex<String>>,
    _dir: tempfile::TempDir,
}

impl PtyBrick {
    /// Start the server with `extra` options; returns once it printed its pty path and the
    /// symlink points there.
    pub fn start(extra: &[&str]) -> Self {
        Self::start_for(extra, 60)
    }

    /// [`PtyBrick::start`] for a test whose run is longer than the usual minute: the server
    /// exits by itself after `secs` seconds.
    pub fn start_for(extra: &[&str], secs: u32) -> Self {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("no temporary directory: {e}"));
        let link = dir.path().join("nxt");
        let mut child = nxt_process()
            .args(["virtual-brick", "--pty", "--link"])
            .arg(&link)
            // A safety net: the server goes away even if a test hangs or is killed.
            .args(["--exit-after", &secs.to_string()])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start nxt-learn virtual-brick: {e}"));
        let log = std::sync::Arc::new(std::sync::Mutex::new(String::new()));
        let (Some(err), Some(out)) = (child.stderr.take(), child.stdout.take()) else {
            panic!("the server's stdout and stderr are piped");
        };
        let sink = log.clone();
        std::thread::spawn(move || {
            use std::io::Write as _;
            for line in BufReader::new(err).lines() {
                let Ok(line) = line else { break };
                let _ = std::io::stderr().write_all(format!("{line}\n").as_bytes());
                let mut all = sink.lock().unwrap_or_else(|e| e.into_inner());
                all.push_str(&line);
                all.push('\n');
            }
        });
        let mut line = String::new();
        BufReader::new(out)
            .read_line(&mut line)
            .unwrap_or_else(|e| panic!("cannot read the server's stdout: {e}"));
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
        assert_eq!(
            std::fs::read_link(&link).ok().as_deref(),
            Some(Path::new(line.trim()))
        );
        Self {
            child,
            link,
            log,
            _dir: dir,
        }
    }

    /// Wait until the server's stderr contains `needle`; false if it has not within `timeout`.
    pub fn wait_for_log(&self, needle: &str, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        loop {
            if self
                .log
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .contains(needle)
            {
                return true;
            }
            if Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for PtyBrick {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The robot every run uses (`configs/robot.toml`).
pub fn robot() -> RobotConfig {
    RobotConfig::load_default().unwrap_or_else(|e| panic!("cannot load the robot config: {e}"))
}

/// [`robot`] with a sonar that neither jitters nor drops out, so two observations of a robot
/// that stands still read the same.
pub fn still_robot() -> RobotConfig {
    let mut robot = robot();
    robot.sonar.noise_cm = 0.0;
    robot.sonar.dropout_probability = 0.0;
    robot
}

/// A brick on the in-process virtual brick `sim` (its robot's ports) behind a sim link, on a
/// fresh virtual clock; `link` sets the link's options (seed, link model, pipelining, faults,
/// timeout) before it opens. Not set up: a test that needs it calls [`Brick::setup`].
pub fn sim_brick(
    sim: SimOptions,
    link: impl FnOnce(&mut OpenOptions),
    opts: BrickOptions,
) -> (Brick, SharedClock) {
    let clock = VirtualClock::shared();
    let mut link_opts = OpenOptions::new(clock.clone());
    link(&mut link_opts);
    let ports = sim.robot.ports;
    let sim_link =
        SimLink::new(sim, &link_opts).unwrap_or_else(|e| panic!("cannot open the sim link: {e}"));
    (
        Brick::new(Box::new(sim_link), clock.clone(), ports, opts),
        clock,
    )
}

/// A sim link to a default virtual brick on a fresh virtual clock, with link model `model`,
/// the link's `seed` and `faults` (`"drop@3"`, `"delay@90:100000"` …).
pub fn sim_link(
    model: LinkModelKind,
    faults: &[&str],
    seed: u64,
) -> (SimLink, std::sync::Arc<VirtualClock>) {
    let clock = std::sync::Arc::new(VirtualClock::new());
    let mut o = OpenOptions::new(clock.clone());
    o.sim.link_model = model;
    o.seed = seed;
    o.sim.faults = faults
        .iter()
        .map(|f| f.parse().unwrap_or_else(|e| panic!("bad fault {f:?}: {e}")))
        .collect();
    let link = SimLink::new(SimOptions::default(), &o)
        .unwrap_or_else(|e| panic!("cannot open the sim link: {e}"));
    (link, clock)
}

/// The little-endian i32 at `i` of a reply (a tacho count, an I/O map field).
pub fn i32_at(r: &[u8], i: usize) -> i32 {
    i32::from_le_bytes([r[i], r[i + 1], r[i + 2], r[i + 3]])
}

/// A virtual brick driven through telegram bytes alone, with a host-side cursor in brick time
/// (the brick's own pass clock).
pub struct TelegramRig {
    /// The brick.
    pub b: VirtualBrick,
    /// Where the host is in brick time: the next telegram arrives then.
    pub t: Duration,
}

impl TelegramRig {
    /// A brick with the default options.
    pub fn new() -> Self {
        Self::with(SimOptions::default())
    }

    /// A brick with `opts`.
    pub fn with(opts: SimOptions) -> Self {
        Self {
            b: VirtualBrick::new(opts)
                .unwrap_or_else(|e| panic!("cannot build the virtual brick: {e}")),
            t: Duration::ZERO,
        }
    }

    /// Send telegram `t` on `iface` at the cursor (the next pass) and return its reply.
    pub fn ask_on(&mut self, iface: Interface, t: &[u8]) -> Option<Vec<u8>> {
        self.b.receive(self.t, iface, t.to_vec());
        while self.b.pending(iface) > 0 {
            self.b.run_pass();
        }
        self.t = self.b.now();
        self.b.poll_reply().map(|(_, _, r)| r)
    }

    /// [`TelegramRig::ask_on`] over USB.
    pub fn ask(&mut self, t: &[u8]) -> Option<Vec<u8>> {
        self.ask_on(Interface::Usb, t)
    }

    /// Ask on both interfaces; the answers must agree; return one.
    pub fn ask_both(&mut self, t: &[u8]) -> Vec<u8> {
        let usb = self.ask_on(Interface::Usb, t);
        let bt = self.ask_on(Interface::Bluetooth, t);
        assert_eq!(usb, bt, "usb and bluetooth answers differ for {t:02X?}");
        usb.unwrap_or_else(|| panic!("no reply to {t:02X?}"))
    }

    /// Send a telegram that must not be answered.
    pub fn send(&mut self, t: &[u8]) {
        assert_eq!(self.ask(t), None, "no-reply telegram got a reply");
    }

    /// Let `d` of brick time pass (to the last pass before it ends).
    pub fn wait(&mut self, d: Duration) {
        self.b.run_until(self.t + d - Duration::from_millis(1));
        self.t = self.b.now();
    }

    /// GETOUTPUTSTATE's reply for `port`.
    pub fn output_state(&mut self, port: u8) -> Vec<u8> {
        self.ask(&[0x00, 0x06, port])
            .unwrap_or_else(|| panic!("no reply to GETOUTPUTSTATE {port}"))
    }
}

/// The binary under test, for the places that hand its path to another program (a wrapper that
/// runs it, a python script).
pub const BIN: &str = env!("CARGO_BIN_EXE_nxt-learn");

/// `nxt-learn` (the binary under test) as a process to spawn and watch while it runs, or to
/// run to completion: the one place the tests start the CLI. `RUST_LOG` is cleared, so a
/// developer's log setting cannot change what a test reads on stderr, and `NO_COLOR` is set,
/// so messages are plain text whatever the terminal settings (a test of colour removes it).
pub fn nxt_process() -> Command {
    let mut c = Command::new(BIN);
    c.env_remove("RUST_LOG").env("NO_COLOR", "1");
    c
}

/// [`nxt_process`] with assert_cmd's assertions on its output, for a run to completion.
pub fn nxt() -> assert_cmd::Command {
    assert_cmd::Command::from_std(nxt_process())
}

/// Run `cmd` to completion: its exit code (`None` when a signal ended it) and its stderr.
pub fn code_and_stderr(cmd: &mut assert_cmd::Command) -> (Option<i32>, String) {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Run `nxt-learn args` to completion: its exit code and its stderr.
pub fn exit_and_stderr(args: &[&str]) -> (Option<i32>, String) {
    code_and_stderr(nxt().args(args))
}

/// Run `cmd` to completion and assert that it exited with `code` and that its stderr holds each
/// of `wants`; returns that stderr for the caller's further checks. A failure names the command
/// line, so a table of cases says which case failed.
pub fn assert_exit(cmd: &mut assert_cmd::Command, code: i32, wants: &[&str]) -> String {
    let (got, err) = code_and_stderr(cmd);
    assert_eq!(got, Some(code), "exit code of {cmd:?}; stderr:\n{err}");
    for want in wants {
        assert!(err.contains(want), "{cmd:?}: stderr lacks {want:?}:\n{err}");
    }
    err
}

/// [`assert_exit`] with exit code 2, the code of a refused input (a bad flag, file or state).
pub fn assert_refused(cmd: &mut assert_cmd::Command, wants: &[&str]) -> String {
    assert_exit(cmd, 2, wants)
}

/// Run `cmd` to success and read its stdout as one JSON value (a `--json` report). A failure
/// names the command line and shows what it printed.
pub fn json_stdout(cmd: &mut assert_cmd::Command) -> serde_json::Value {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?}: {}; stderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{cmd:?}: stdout is not JSON ({e}):\n{}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

/// A fresh temporary directory and the path of a run directory `run` in it (not created: the
/// run makes it). Keep the directory alive as long as the run directory is used.
pub fn run_dir() -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap_or_else(|e| panic!("no temporary directory: {e}"));
    let dir = tmp.path().join("run");
    (tmp, dir)
}

/// `nxt-learn --task TASK --steps STEPS --run-dir DIR` as fast as it goes, silent and without
/// keys (`--speed max --quiet --no-keys`), on the default port, the in-process sim; a test
/// adds its own options before running it.
pub fn fast_run(task: &str, steps: u64, dir: &Path) -> assert_cmd::Command {
    let mut c = nxt();
    c.args(["--task", task, "--speed", "max", "--quiet", "--no-keys"])
        .args(["--steps", &steps.to_string(), "--run-dir"])
        .arg(dir);
    c
}

/// `nxt-learn --resume DIR`, as fast, silent and keyless as [`fast_run`], to the step count the
/// run has on record.
pub fn fast_resume_all(dir: &Path) -> assert_cmd::Command {
    let mut c = nxt();
    c.arg("--resume")
        .arg(dir)
        .args(["--speed", "max", "--quiet", "--no-keys"]);
    c
}

/// [`fast_resume_all`] to `--steps STEPS`.
pub fn fast_resume(dir: &Path, steps: u64) -> assert_cmd::Command {
    let mut c = fast_resume_all(dir);
    c.arg("--steps").arg(steps.to_string());
    c
}

/// [`fast_run`] for the library: a `steps`-step run of `task` on the in-process sim into
/// `dir`, at full speed, quiet, its config file not watched.
pub fn fast_config(task: &str, dir: &Path, steps: u64, seed: u64) -> RunConfig {
    RunConfig::fast(task, dir, steps, seed)
}

/// `nxt-learn sweep ARGS --out OUT`.
pub fn sweep<S: AsRef<std::ffi::OsStr>>(
    args: impl IntoIterator<Item = S>,
    out: &Path,
) -> assert_cmd::Command {
    let mut c = nxt();
    c.arg("sweep").args(args).arg("--out").arg(out);
    c
}

/// `nxt-learn sweep merge SHARDS… --out OUT`.
pub fn sweep_merge<S: AsRef<std::ffi::OsStr>>(
    shards: impl IntoIterator<Item = S>,
    out: &Path,
) -> assert_cmd::Command {
    let mut c = nxt();
    c.args(["sweep", "merge"])
        .args(shards)
        .arg("--out")
        .arg(out);
    c
}

/// `nxt-learn sweep merge SHARDS… --out OUT` is refused (exit 2) with each of `wants` on
/// stderr.
pub fn assert_merge_refused<S: AsRef<std::ffi::OsStr>>(
    shards: impl IntoIterator<Item = S>,
    out: &Path,
    wants: &[&str],
) {
    assert_refused(&mut sweep_merge(shards, out), wants);
}

/// The shipped wander1 task (configs/wander1.toml), as text for a test to edit.
pub const WANDER1: &str = include_str!("../../configs/wander1.toml");

/// The shipped task or config file `name` (`"wander2.toml"`) under configs/.
pub fn shipped_config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs")
        .join(name)
}

/// A copy of the shipped wander1 task at `dir`/wander1.toml, for a test to edit while a run
/// uses it (or while it is stopped).
pub fn wander1_copy(dir: &Path) -> PathBuf {
    let path = dir.join("wander1.toml");
    std::fs::write(&path, WANDER1)
        .unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
    path
}

/// Poll `ok` every 20 ms until it holds; fail, naming `what`, after `timeout` (generous: only
/// reached when something is wrong).
pub fn wait_for(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) {
    let deadline = Instant::now() + timeout;
    while !ok() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The file `rel` under tests/fixtures (recordings, damaged traces, their q.json).
pub fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(rel)
}

/// A JSON file of a run directory (summary.json, q.json, checkpoint.json …).
pub fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{} is not JSON: {e}", path.display()))
}

/// Change the JSON file at `path` in place (a doctored checkpoint or q.json).
pub fn edit_json(path: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let mut v = json(path);
    edit(&mut v);
    let bytes = serde_json::to_vec(&v).unwrap_or_else(|e| panic!("cannot serialise: {e}"));
    std::fs::write(path, bytes).unwrap_or_else(|e| panic!("cannot write {}: {e}", path.display()));
}

/// Send `sig` to the process `child` (a hang-up, a Ctrl-C's SIGINT …).
#[cfg(unix)]
pub fn signal(child: &Child, sig: nix::sys::signal::Signal) {
    let pid = i32::try_from(child.id()).unwrap_or_else(|e| panic!("pid out of range: {e}"));
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), sig)
        .unwrap_or_else(|e| panic!("cannot send {sig} to {pid}: {e}"));
}

/// The header record (the first line) of the trace at `path`, as JSON.
pub fn trace_header(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    let first = text.lines().next().unwrap_or_default();
    serde_json::from_str(first)
        .unwrap_or_else(|e| panic!("{}: the header is not JSON: {e}", path.display()))
}

/// How many `kind` records (`"step"`, `"config"` …) the trace at `path` holds so far: complete
/// lines only, since a running writer may be half-way through the last one; 0 while the file is
/// not there yet.
pub fn trace_records(path: &Path, kind: &str) -> usize {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let complete = &text[..text.rfind('\n').map_or(0, |i| i + 1)];
    let tag = format!("\"kind\":\"{kind}\"");
    complete.lines().filter(|l| l.contains(&tag)).count()
}

/// The python that runs the Python tools the tests drive (nxt-python, pyusb): `$NXT_LEARN_PYTHON`
/// when set (`.ci/run` points it at the venv it installs them into), else `python3` on PATH.
/// The emulated bus's ioctl handler is not one of them: it needs GObject introspection (`gi`),
/// which comes with the system python (`/usr/bin/python3`, python3-gi).
pub fn python() -> PathBuf {
    std::env::var_os("NXT_LEARN_PYTHON")
        .filter(|p| !p.is_empty())
        .map_or_else(|| PathBuf::from("python3"), PathBuf::from)
}

/// True under `CI=true` (or `CI=1`): a real-tool test must then run, not skip.
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
}

/// The running test's name (libtest names each test's thread after it).
fn test_name() -> String {
    std::thread::current()
        .name()
        .unwrap_or("an unnamed test")
        .to_string()
}

/// Append `line` to `$NXT_LEARN_TOOL_LOG` when set: `.ci/run` prints that file at the end, so
/// the run's last lines say which real-tool tests ran and which did not.
fn tool_log(line: &str) {
    use std::io::Write as _;
    let Some(path) = std::env::var_os("NXT_LEARN_TOOL_LOG") else {
        return;
    };
    if let Ok(mut f) = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
    {
        // One write per line: the tests run in parallel processes, and O_APPEND keeps each
        // line whole.
        let _ = f.write_all(format!("{line}\n").as_bytes());
    }
}

/// A real-tool test found its tool (`what`: umockdev, chromium, Wine, nxt-python …) and runs.
pub fn tool_ran(what: &str) {
    tool_log(&format!("ran      {} ({what})", test_name()));
}

/// A real-tool test cannot run here because `why` (a tool is missing; say how to get it).
/// Outside CI it is a skip: `SKIPPED: why` on stderr, and the test returns. Under `CI=true` it
/// is a failure: CI installs every tool (`.ci/run`), so a missing one means the install broke
/// and the test would otherwise pass without having tested anything.
pub fn skip(why: &str) {
    use std::io::Write as _;
    let name = test_name();
    tool_log(&format!("SKIPPED  {name} ({why})"));
    if in_ci() {
        panic!("SKIPPED under CI=true, which counts as a failure: {name}: {why}");
    }
    // Straight to the handle: libtest captures eprintln! of passing tests, and a skip must be
    // visible in a plain `cargo test`.
    let _ = std::io::stderr().write_all(format!("SKIPPED: {why}\n").as_bytes());
}

/// Whether `python` can import `modules` (e.g. `"nxt, usb.core"`).
pub fn python_imports(python: &Path, modules: &str) -> bool {
    Command::new(python)
        .args(["-c", &format!("import {modules}")])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Assert that `nxt-learn doctor`'s text report (`stdout`, exit `code`) passed every check of the
/// link and the brick (a warning is not a failure). The one check allowed to fail is
/// `step time`: over a real-time link its verdict is a wall-clock measurement of this machine,
/// and on a loaded one an observation can outlast the 250 ms step (under `stress --cpu 4` the
/// emulated USB bus's round trips took 167 ms at p50). Its rule is tested on the in-process
/// sim's virtual clock (`doctor_pipelining::doctor_fails_when_an_observation_is_longer_than_the_step`).
/// When it fails, the report must say so and exit 1; otherwise it must end `result: ready` and
/// exit 0.
pub fn assert_doctor_ready_but_for_timing(stdout: &str, code: Option<i32>) {
    let mut timing_failed = false;
    let mut checks = 0;
    for line in stdout.lines() {
        let Some(rest) = line.trim_start().strip_prefix('[') else {
            continue;
        };
        let Some((mark, check)) = rest.split_once("] ") else {
            continue;
        };
        checks += 1;
        match mark.trim() {
            "ok" | "WARN" => {}
            _ if check.starts_with("step time") => timing_failed = true,
            _ => panic!("doctor check failed: {line}\n{stdout}"),
        }
    }
    assert!(
        checks >= 8,
        "doctor's report has {checks} checks:\n{stdout}"
    );
    if timing_failed {
        assert_eq!(code, Some(1), "{stdout}");
        assert!(stdout.contains("result: a check failed"), "{stdout}");
    } else {
        assert_eq!(code, Some(0), "{stdout}");
        assert!(stdout.contains("result: ready"), "{stdout}");
    }
}

/// Every `<text>` element of an SVG the report draws: its `x` attribute (`None` without one)
/// and its text, trimmed.
pub fn svg_texts(svg: &str) -> Vec<(Option<f64>, String)> {
    svg.split("<text")
        .skip(1)
        .map(|t| {
            let (attrs, rest) = t
                .split_once('>')
                .unwrap_or_else(|| panic!("an unclosed <text tag: {t:?}"));
            let body = rest
                .split_once("</text>")
                .unwrap_or_else(|| panic!("a <text> element without its end: {t:?}"))
                .0;
            let x = attrs
                .split_once(" x=\"")
                .and_then(|(_, v)| v.split('"').next()?.parse().ok());
            (x, body.trim().to_string())
        })
        .collect()
}
