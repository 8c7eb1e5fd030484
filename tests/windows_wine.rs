#![allow(clippy::unwrap_used)]
#![cfg(target_os = "linux")] // Wine drives the Windows build from a Linux host
//! The Windows build, run under Wine: the sim learning run (`--task wander1 --port sim --speed
//! max --steps 2000 --seed 1`) reaches the optimal policy and writes the same `q.json` (and
//! checkpoint, steps.csv, policy.csv and trace, the simulated pose included) as the
//! Linux build, and `doctor --port COM5` passes through serialport's Win32 backend, Wine's
//! serial driver and the Linux virtual brick's pty (COM5 mapped to the pty in Wine's registry,
//! `HKLM\Software\Wine\Ports`).
//!
//! Needs the Windows binary in `NXT_LEARN_WINDOWS_EXE` (`.ci/run` builds it once, as
//! `cargo build --profile windows-test --target x86_64-pc-windows-gnu --bin nxt-learn` does), Debian's
//! Wine (`/usr/lib/wine/wine64`, or `NXT_LEARN_WINE`) and mingw-w64 (`x86_64-w64-mingw32-gcc`)
//! for the ProcessPrng shim (`scripts/windows/processprng-shim.c`: Wine 8.0 lacks
//! bcryptprimitives.dll, which Rust's std imports). Without any of them each test prints
//! `SKIPPED: …` (under `CI=true` it fails instead). Every step of Wine (prefix creation, each run) has a timeout, and the
//! wineserver of the temporary prefix is stopped at the end, so nothing hangs or lingers.

use crate::common;

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Generous: a cold Wine prefix on a loaded 2-core machine takes 20–60 s.
const WINEBOOT_TIMEOUT: Duration = Duration::from_secs(300);
const RUN_TIMEOUT: Duration = Duration::from_secs(300);

/// A temporary Wine prefix with nxt-learn.exe and the shim DLL side by side.
struct Wine {
    wine: PathBuf,
    wineserver: PathBuf,
    prefix: PathBuf,
    /// Holds nxt-learn.exe and bcryptprimitives.dll; also the working directory of runs.
    dir: PathBuf,
    tmp: tempfile::TempDir,
}

/// What the program did: exit status and its output.
struct Ran {
    status: ExitStatus,
    stdout: String,
    stderr: String,
}

impl Ran {
    fn log(&self) -> String {
        format!(
            "exit {}\n--- stdout ---\n{}\n--- stderr ---\n{}",
            self.status, self.stdout, self.stderr
        )
    }
}

/// Run `cmd` with its output in files under `dir`, killing it after `limit`.
fn run_bounded(mut cmd: Command, dir: &Path, what: &str, limit: Duration) -> Ran {
    let out = dir.join(format!("{what}.stdout"));
    let err = dir.join(format!("{what}.stderr"));
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(File::create(&out).unwrap())
        .stderr(File::create(&err).unwrap())
        .spawn()
        .unwrap_or_else(|e| panic!("{what}: cannot start: {e}"));
    let start = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "{what}: no exit after {limit:?}\n--- stderr ---\n{}",
                std::fs::read_to_string(&err).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    Ran {
        status,
        stdout: std::fs::read_to_string(&out).unwrap_or_default(),
        stderr: std::fs::read_to_string(&err).unwrap_or_default(),
    }
}

impl Wine {
    /// The prefix, or why the test cannot run here.
    fn setup() -> Result<Wine, String> {
        let exe = std::env::var_os("NXT_LEARN_WINDOWS_EXE").ok_or(
            "NXT_LEARN_WINDOWS_EXE not set (.ci/run sets it after \
             `cargo build --profile windows-test --target x86_64-pc-windows-gnu --bin nxt-learn`)",
        )?;
        let exe = PathBuf::from(exe);
        // Set but missing is a broken set-up, not a missing tool.
        assert!(
            exe.is_file(),
            "NXT_LEARN_WINDOWS_EXE={}: no such file",
            exe.display()
        );
        let wine = std::env::var_os("NXT_LEARN_WINE")
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from("/usr/lib/wine/wine64"));
        if !wine.is_file() {
            return Err(format!(
                "no Wine at {} (apt-get install wine64)",
                wine.display()
            ));
        }
        let wineserver = wine.with_file_name("wineserver");
        if !wineserver.is_file() {
            return Err(format!("no wineserver next to {}", wine.display()));
        }
        let gcc = "x86_64-w64-mingw32-gcc";
        if Command::new(gcc).arg("--version").output().is_err() {
            return Err(format!(
                "no {gcc} to build the ProcessPrng shim (apt-get install gcc-mingw-w64-x86-64)"
            ));
        }

        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("bin");
        std::fs::create_dir(&dir).unwrap();
        std::fs::copy(&exe, dir.join("nxt-learn.exe")).unwrap();
        let shim = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/windows/processprng-shim.c");
        let mut cc = Command::new(gcc);
        cc.args(["-shared", "-O2", "-o"])
            .arg(dir.join("bcryptprimitives.dll"))
            .arg(&shim)
            .arg("-ladvapi32");
        let built = run_bounded(cc, tmp.path(), "shim", Duration::from_secs(120));
        assert!(built.status.success(), "building the shim\n{}", built.log());

        let w = Wine {
            wine,
            wineserver,
            prefix: tmp.path().join("prefix"),
            dir,
            tmp,
        };
        w.seed_prefix();
        Ok(w)
    }

    /// Give this test's prefix a copy of one booted prefix. `wineboot --init` takes ~10 s of
    /// CPU; booting once for all the tests (under a lock, as they run in parallel processes)
    /// and copying it (under a second) gives each test the same fresh prefix.
    fn seed_prefix(&self) {
        let template = Path::new(env!("CARGO_TARGET_TMPDIR")).join("wine-prefix-template");
        let lock = File::create(template.with_extension("lock")).unwrap();
        lock.lock().unwrap();
        if !template.join("system.reg").is_file() {
            let fresh = template.with_extension("new");
            let _ = std::fs::remove_dir_all(&fresh);
            let t = Instant::now();
            let mut boot = self.command(&["wineboot", "--init"]);
            boot.env("WINEPREFIX", &fresh);
            let booted = run_bounded(boot, self.tmp.path(), "wineboot", WINEBOOT_TIMEOUT);
            assert!(booted.status.success(), "wineboot\n{}", booted.log());
            // Its wineserver writes the registry files when it exits: wait for that.
            let mut wait = Command::new(&self.wineserver);
            wait.arg("-w").env("WINEPREFIX", &fresh);
            let _ = run_bounded(wait, self.tmp.path(), "wineserver-w", WINEBOOT_TIMEOUT);
            let _ = std::fs::remove_dir_all(&template);
            std::fs::rename(&fresh, &template).unwrap();
            eprintln!("wineboot --init: {:.1} s", t.elapsed().as_secs_f64());
        }
        let mut cp = Command::new("cp");
        cp.arg("-a").arg(&template).arg(&self.prefix);
        let copied = run_bounded(cp, self.tmp.path(), "copy-prefix", WINEBOOT_TIMEOUT);
        assert!(
            copied.status.success(),
            "copying the prefix\n{}",
            copied.log()
        );
    }

    /// `wine64 ARGS` in this prefix: no debug channels, no Mono/Gecko install prompts, no
    /// display; run in the directory of nxt-learn.exe.
    fn command(&self, args: &[&str]) -> Command {
        let mut c = Command::new(&self.wine);
        c.args(args)
            .current_dir(&self.dir)
            .env("WINEPREFIX", &self.prefix)
            .env("WINEDEBUG", "-all")
            .env("WINEDLLOVERRIDES", "mscoree,mshtml=")
            .env_remove("DISPLAY")
            .env_remove("WAYLAND_DISPLAY")
            .env_remove("RUST_LOG");
        c
    }

    /// nxt-learn.exe with `args`.
    fn nxt_learn(&self, what: &str, args: &[&str]) -> Ran {
        let mut all = vec!["nxt-learn.exe"];
        all.extend_from_slice(args);
        let t = Instant::now();
        let ran = run_bounded(self.command(&all), self.tmp.path(), what, RUN_TIMEOUT);
        eprintln!("{what}: {:.1} s under Wine", t.elapsed().as_secs_f64());
        ran
    }

    /// Stop this prefix's wineserver (and so every Wine process in it).
    fn stop_server(&self) {
        let mut k = Command::new(&self.wineserver);
        k.arg("-k").env("WINEPREFIX", &self.prefix);
        let _ = run_bounded(k, self.tmp.path(), "wineserver-k", Duration::from_secs(30));
    }
}

impl Drop for Wine {
    fn drop(&mut self) {
        self.stop_server();
    }
}

/// The Wine set-up, or a skip (a failure under `CI=true`) saying what is missing.
fn setup_or_skip(test: &str) -> Option<Wine> {
    match Wine::setup() {
        Ok(w) => {
            common::tool_ran("Wine");
            Some(w)
        }
        Err(why) => {
            common::skip(&format!("{test} under Wine ({why})"));
            None
        }
    }
}

const RUN_ARGS: [&str; 10] = [
    "--task", "wander1", "--port", "sim", "--speed", "max", "--steps", "2000", "--seed", "1",
];

#[test]
fn windows_build_learns_wander1_on_the_sim_like_the_linux_build() {
    let Some(wine) = setup_or_skip("the Windows sim run") else {
        return;
    };
    let mut args = RUN_ARGS.to_vec();
    // Both runs get the same relative --run-dir, in different working directories, so that
    // nothing differs in what they record but what the platform does.
    args.extend(["--quiet", "--no-keys", "--run-dir", "run"]);
    let win = wine.nxt_learn("windows-run", &args);
    assert!(win.status.success(), "{}", win.log());
    let win_dir = wine.dir.join("run");
    let win_q = std::fs::read(win_dir.join("q.json")).unwrap();
    let q: serde_json::Value = serde_json::from_slice(&win_q).unwrap();
    assert_eq!(q["optimal"], true, "Windows build: policy not optimal");
    let summary = common::json(&win_dir.join("summary.json"));
    assert_eq!(summary["exit"]["reason"], "completed");
    assert_eq!(summary["steps"], 2000);

    // The same run with the Linux build.
    let linux_cwd = wine.tmp.path().join("linux");
    std::fs::create_dir(&linux_cwd).unwrap();
    let linux_dir = linux_cwd.join("run");
    let mut linux = common::nxt_process();
    linux
        .args(RUN_ARGS)
        .args(["--quiet", "--no-keys", "--run-dir", "run"])
        .current_dir(&linux_cwd);
    let lin = run_bounded(linux, wine.tmp.path(), "linux-run", RUN_TIMEOUT);
    assert!(lin.status.success(), "{}", lin.log());

    // Everything is identical, the simulated pose included: the world's sin, cos and exp are
    // the libm crate's (crates/nxt-common/src/fmath.rs), the same code on both platforms. With the platforms'
    // own (glibc here, Wine's msvcrt there) the pose drifted by up to 3.3e-3 cm over 2000
    // steps, and after the observation order changed, one contact went the other way and the
    // Q tables differed.
    for file in ["q.json", "checkpoint.json", "steps.csv", "policy.csv"] {
        let (w, l) = (
            std::fs::read(win_dir.join(file)).unwrap(),
            std::fs::read(linux_dir.join(file)).unwrap(),
        );
        assert!(
            w == l,
            "{file} differs between the Windows and the Linux build"
        );
    }
    eprintln!("q.json, checkpoint.json, steps.csv, policy.csv: byte-identical (Windows vs Linux)");
    let records = |dir: &Path| -> Vec<serde_json::Value> {
        std::fs::read_to_string(dir.join("trace.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    let (wr, lr) = (records(&win_dir), records(&linux_dir));
    assert_eq!(wr.len(), lr.len(), "trace lengths");
    for (i, (w, l)) in wr.iter().zip(&lr).enumerate() {
        let (mut w, mut l) = (w.clone(), l.clone());
        if w["kind"] == "header" {
            w["started_utc"].take();
            l["started_utc"].take();
        }
        assert_eq!(w, l, "trace record {i} differs");
    }
    eprintln!(
        "trace: {} records, all equal, the simulated pose included",
        wr.len()
    );
}

#[test]
fn windows_doctor_reaches_the_virtual_brick_through_com5() {
    let Some(wine) = setup_or_skip("doctor --port COM5") else {
        return;
    };
    // The Linux virtual brick on a pty; COM5 in Wine is that pty.
    let brick = common::PtyBrick::start(&["--latency", "bluetooth"]);
    let link = brick.link.to_str().unwrap().to_string();
    let reg = run_bounded(
        wine.command(&[
            "reg",
            "add",
            r"HKLM\Software\Wine\Ports",
            "/v",
            "COM5",
            "/d",
            &link,
            "/f",
        ]),
        wine.tmp.path(),
        "reg-add",
        RUN_TIMEOUT,
    );
    assert!(reg.status.success(), "reg add\n{}", reg.log());
    // Wine's mount manager reads the Ports key when the prefix starts: restart it.
    wine.stop_server();
    let doctor = wine.nxt_learn(
        "windows-doctor",
        &[
            "doctor",
            "--port",
            "COM5",
            "--rounds",
            "5",
            "--timeout",
            "2s",
            // The COM port is what is checked here; the pipelining probe's default 200
            // observations over the bluetooth latency took most of a minute under Wine.
            "--probe",
            "20",
        ],
    );
    assert!(doctor.stdout.contains("firmware 1.31"), "{}", doctor.log());
    common::assert_doctor_ready_but_for_timing(&doctor.stdout, doctor.status.code());

    // `list` names the port serialport's Win32 enumeration reports.
    let list = wine.nxt_learn("windows-list", &["list"]);
    assert!(list.status.success(), "{}", list.log());
    assert!(list.stdout.contains("--port COM5"), "{}", list.log());

    // The pty server is Unix-only: said plainly, exit 2.
    let vb = wine.nxt_learn("windows-virtual-brick", &["virtual-brick", "--pty"]);
    assert_eq!(vb.status.code(), Some(2), "{}", vb.log());
    assert!(vb.stderr.contains("Unix-only"), "{}", vb.log());
    eprintln!("nxt-learn.exe list under Wine:\n{}", list.stdout);
}

/// Poll `ok` for up to a minute; false if it never held or `child` exited first.
fn wait_until(child: &mut std::process::Child, mut ok: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(60) {
        if ok() {
            return true;
        }
        if let Ok(Some(_)) = child.try_wait() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    false
}

/// Wait for `child` to exit, killing it after [`RUN_TIMEOUT`].
fn wait_exit(child: &mut std::process::Child) -> ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st;
        }
        if start.elapsed() > RUN_TIMEOUT {
            let _ = child.kill();
            panic!("nxt-learn.exe did not exit after {RUN_TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn windows_ctrl_c_stops_and_saves_and_a_second_one_kills() {
    use nix::sys::signal::{kill, Signal};
    use nix::unistd::Pid;
    let Some(wine) = setup_or_skip("Ctrl-C on Windows") else {
        return;
    };
    // Wine turns SIGINT to its process into the console's CTRL_C_EVENT, which is what the
    // console control handler sees on Windows when Ctrl-C is pressed.
    let spawn = |dir: &str, extra: &[&str]| {
        let mut args = vec![
            "nxt-learn.exe",
            "--task",
            "wander1",
            "--port",
            "sim",
            "--speed",
            "realtime",
            "--steps",
            "400",
            "--seed",
            "1",
            "--no-keys",
            "--run-dir",
            dir,
        ];
        args.extend_from_slice(extra);
        let mut c = wine.command(&args);
        c.stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(File::create(wine.tmp.path().join(format!("{dir}.stderr"))).unwrap());
        c.spawn().unwrap()
    };
    let pid = |c: &std::process::Child| Pid::from_raw(i32::try_from(c.id()).unwrap());

    let mut child = spawn("stopped", &[]);
    let dir = wine.dir.join("stopped");
    assert!(
        wait_until(&mut child, || common::trace_records(
            &dir.join("trace.jsonl"),
            "step"
        ) >= 3),
        "no steps under Wine"
    );
    kill(pid(&child), Signal::SIGINT).unwrap();
    let status = wait_exit(&mut child);
    assert!(status.success(), "Ctrl-C: exit {status}");
    let summary = common::json(&dir.join("summary.json"));
    assert_eq!(summary["exit"]["reason"], "stopped");
    assert!(dir.join("q.json").is_file());
    let trace = std::fs::read_to_string(dir.join("trace.jsonl")).unwrap();
    assert!(
        trace.contains(r#""event":"stop","detail":"stopped; motors commanded off"#),
        "no stop event with the motors off"
    );

    // Stuck inside a 100 s delayed exchange under a 60 s timeout (as in tests/run_keys.rs): the first Ctrl-C only
    // asks for a stop, the second ends the process (STATUS_CONTROL_C_EXIT), unsaved.
    let mut extra = vec!["--timeout".to_string(), "60s".to_string()];
    for n in 90..94 {
        extra.push("--fault".into());
        extra.push(format!("delay@{n}:100000"));
    }
    let extra: Vec<&str> = extra.iter().map(String::as_str).collect();
    let mut child = spawn("stuck", &extra);
    let dir = wine.dir.join("stuck");
    // Stuck once the sim link says the delayed reply is held back, which it does before it
    // waits for it.
    let stderr = wine.tmp.path().join("stuck.stderr");
    assert!(
        wait_until(&mut child, || {
            std::fs::read_to_string(&stderr)
                .unwrap_or_default()
                .contains("is held back")
        }),
        "the run did not get stuck"
    );
    assert!(common::trace_records(&dir.join("trace.jsonl"), "step") >= 10);
    kill(pid(&child), Signal::SIGINT).unwrap();
    std::thread::sleep(Duration::from_millis(1000));
    assert!(
        child.try_wait().unwrap().is_none(),
        "the first Ctrl-C only asks for a stop"
    );
    kill(pid(&child), Signal::SIGINT).unwrap();
    let status = wait_exit(&mut child);
    // STATUS_CONTROL_C_EXIT, 0xC000013A; Wine passes on its low byte. (Wine's own default
    // handler would exit 0, which is why nxt-learn ends the process itself.)
    assert_eq!(
        status.code(),
        Some(0x3A),
        "the second Ctrl-C ends the run: {status}"
    );
    assert!(!dir.join("summary.json").exists());
}
