#![allow(clippy::unwrap_used)]
//! The live dashboard end to end (issue 16): a real-time sim run with `--dashboard`, opened in
//! headless chromium driven over the DevTools protocol. `#step` advances, the policy table
//! shows the task's state names, the pause button pauses the run (the trace gets `pause`) and
//! resumes it, and a screenshot is taken and checked non-blank. Security: controls without
//! the token or from a foreign origin get 403 and do nothing; a state name that is HTML is
//! shown as text. Tests needing chromium print SKIPPED where it is not installed (under `CI=true`
//! they fail instead).
//!
//! `NXT_LEARN_DASHBOARD_PNG=docs/dashboard.png cargo test --test integration dashboard_browser` also
//! writes the screenshot there (the README's picture).

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use crate::common;

/// Kills a child process we started when the test ends, however it ends.
struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Start a command and wait for the stderr line starting with `prefix`; stderr keeps being
/// drained afterwards so the child never blocks on it.
fn spawn_and_wait_for(mut cmd: Command, prefix: &str, timeout: Duration) -> (Killed, String) {
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let err = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let wanted = prefix.to_string();
    std::thread::spawn(move || {
        let mut sent = false;
        for line in BufReader::new(err).lines().map_while(Result::ok) {
            if !sent && line.contains(&wanted) {
                sent = true;
                let _ = tx.send(line);
            } else {
                eprintln!("[child] {line}");
            }
        }
    });
    let line = rx
        .recv_timeout(timeout)
        .unwrap_or_else(|_| panic!("no {prefix:?} line on stderr within {timeout:?}"));
    (Killed(child), line)
}

/// `dashboard: http://127.0.0.1:PORT/?token=T` → ("127.0.0.1:PORT", "T").
fn parse_dashboard_line(line: &str) -> (String, String) {
    let url = line.trim().strip_prefix("dashboard: http://").unwrap();
    let (host, rest) = url.split_once('/').unwrap();
    let token = rest.strip_prefix("?token=").unwrap();
    assert!(host.starts_with("127.0.0.1:"), "{line}");
    assert_eq!(token.len(), 32, "{line}");
    (host.to_string(), token.to_string())
}

/// A minimal HTTP/1.1 request; returns (status, body).
fn http(host: &str, method: &str, path: &str, headers: &[(&str, &str)]) -> (u16, String) {
    let mut s = TcpStream::connect(host).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut req = format!(
        "{method} {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\nContent-Length: 0\r\n"
    );
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes()).unwrap();
    // Read the head, then Content-Length bytes (chromium's DevTools server keeps the
    // connection open), or to the end without one.
    let mut r = BufReader::new(s);
    let mut head = String::new();
    loop {
        let mut line = String::new();
        if r.read_line(&mut line).unwrap() == 0 || line == "\r\n" {
            break;
        }
        head.push_str(&line);
    }
    let status = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let length = head.lines().find_map(|l| {
        let (k, v) = l.split_once(':')?;
        k.eq_ignore_ascii_case("content-length")
            .then(|| v.trim().parse::<usize>().ok())
            .flatten()
    });
    let mut body = Vec::new();
    match length {
        Some(n) => {
            body.resize(n, 0);
            r.read_exact(&mut body).unwrap();
        }
        None => {
            r.read_to_end(&mut body).unwrap();
        }
    }
    (status, String::from_utf8_lossy(&body).into_owned())
}

fn trace_events(dir: &Path, kind: &str) -> usize {
    std::fs::read_to_string(dir.join("trace.jsonl"))
        .unwrap_or_default()
        .lines()
        .filter(|l| l.contains(&format!("\"event\":\"{kind}\"")))
        .count()
}

fn trace_steps(dir: &Path) -> usize {
    common::trace_records(&dir.join("trace.jsonl"), "step")
}

fn wait_until(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ok() {
        assert!(
            t0.elapsed() < timeout,
            "timed out after {timeout:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// A learning run on the virtual brick in real time, with `--dashboard`.
fn start_run(dir: &Path, steps: u64, extra: &[&str]) -> (Killed, String, String) {
    let mut cmd = common::nxt_process();
    cmd.args([
        "--task",
        "wander1",
        "--port",
        "sim",
        "--quiet",
        "--no-keys",
        "--steps",
    ])
    .arg(steps.to_string())
    .arg("--run-dir")
    .arg(dir)
    .args(extra)
    .arg("--dashboard");
    let (child, line) = spawn_and_wait_for(cmd, "dashboard: ", Duration::from_secs(30));
    let (host, token) = parse_dashboard_line(&line);
    (child, host, token)
}

fn wait_exit(child: &mut Killed, timeout: Duration) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(st) = child.0.try_wait().unwrap() {
            return st;
        }
        assert!(
            t0.elapsed() < timeout,
            "the run did not end within {timeout:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn controls_need_the_token_and_the_same_origin() {
    let (_tmp, dir) = common::run_dir();
    let (mut run, host, token) = start_run(&dir, 400, &[]);
    wait_until("the first steps", Duration::from_secs(30), || {
        trace_steps(&dir) >= 2
    });

    let (code, _) = http(&host, "POST", "/api/control/toggle-pause", &[]);
    assert_eq!(code, 403, "no token");
    let (code, _) = http(&host, "POST", "/api/control/toggle-pause?token=0123", &[]);
    assert_eq!(code, 403, "wrong token");
    let with_token = format!("/api/control/toggle-pause?token={token}");
    for (header, case) in [
        (("Origin", "http://evil.example"), "foreign origin"),
        (("Sec-Fetch-Site", "cross-site"), "cross-site fetch"),
    ] {
        let (code, body) = http(&host, "POST", &with_token, &[header]);
        assert_eq!(code, 403, "{case}: {body}");
    }
    let (code, _) = http(&host, "GET", "/events", &[]);
    assert_eq!(code, 403, "event stream without the token");
    let (code, _) = http(&host, "GET", "/api/frame", &[]);
    assert_eq!(code, 403, "frame without the token");

    // None of them reached the loop: steps go on, no pause in the trace.
    let before = trace_steps(&dir);
    wait_until(
        "steps after the refused controls",
        Duration::from_secs(10),
        || trace_steps(&dir) >= before + 4,
    );
    assert_eq!(trace_events(&dir, "pause"), 0);

    // The same request from this origin with the token works: stop the run.
    let (code, body) = http(
        &host,
        "POST",
        &format!("/api/control/stop?token={token}"),
        &[
            ("Origin", &format!("http://{host}")),
            ("Sec-Fetch-Site", "same-origin"),
        ],
    );
    assert_eq!(code, 200, "{body}");
    let status = wait_exit(&mut run, Duration::from_secs(20));
    assert!(status.success(), "{status}");
    assert_eq!(trace_events(&dir, "stop"), 1);
    assert_eq!(trace_events(&dir, "pause"), 0);
    assert!(trace_steps(&dir) < 400, "stopped early");
}

// ---- chromium over the DevTools protocol -------------------------------------------------

/// The browser on PATH; `None` (a skip, a failure under `CI=true`) when there is none.
fn chromium() -> Option<PathBuf> {
    let names = ["chromium", "chromium-browser", "google-chrome"];
    let found = std::env::var_os("PATH").and_then(|path| {
        std::env::split_paths(&path)
            .flat_map(|d| names.iter().map(move |n| d.join(n)))
            .find(|p| p.is_file())
    });
    match &found {
        Some(p) => common::tool_ran(&p.display().to_string()),
        None => common::skip(
            "dashboard browser test (no chromium on PATH; .ci/run installs Debian's chromium)",
        ),
    }
    found
}

struct Browser {
    _child: Killed,
    _profile: tempfile::TempDir,
    ws: tungstenite::WebSocket<TcpStream>,
    next_id: u64,
}

impl Browser {
    /// Headless chromium showing `url`, with the network features that would phone home off.
    fn open(exe: &Path, url: &str) -> Browser {
        let profile = tempfile::tempdir().unwrap();
        let mut cmd = Command::new(exe);
        cmd.args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            "--no-default-browser-check",
            "--remote-debugging-port=0",
            "--window-size=1400,1250",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .arg(url);
        let (child, line) =
            spawn_and_wait_for(cmd, "DevTools listening on ", Duration::from_secs(60));
        let ws_url = line.split("DevTools listening on ").nth(1).unwrap().trim();
        let host = ws_url
            .strip_prefix("ws://")
            .and_then(|r| r.split('/').next())
            .unwrap()
            .to_string();
        // The page target (the browser target cannot evaluate in the page).
        let mut page_ws = None;
        wait_until("the page target", Duration::from_secs(20), || {
            let (_, body) = http(&host, "GET", "/json/list", &[]);
            let list: Value = serde_json::from_str(&body).unwrap_or(Value::Null);
            page_ws = list.as_array().and_then(|a| {
                a.iter()
                    .find(|t| t["type"] == "page")
                    .and_then(|t| t["webSocketDebuggerUrl"].as_str().map(str::to_string))
            });
            page_ws.is_some()
        });
        let page_ws = page_ws.unwrap();
        let stream = TcpStream::connect(&host).unwrap();
        stream
            .set_read_timeout(Some(Duration::from_secs(30)))
            .unwrap();
        let (ws, _) = tungstenite::client(page_ws.as_str(), stream).unwrap();
        Browser {
            _child: child,
            _profile: profile,
            ws,
            next_id: 1,
        }
    }

    /// Call a DevTools method and return its `result`.
    fn call(&mut self, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let msg = json!({ "id": id, "method": method, "params": params }).to_string();
        self.ws.send(tungstenite::Message::text(msg)).unwrap();
        loop {
            let m = self.ws.read().unwrap();
            let Ok(text) = m.to_text() else { continue };
            let v: Value = serde_json::from_str(text).unwrap_or(Value::Null);
            if v["id"] == id {
                assert!(v.get("error").is_none(), "{method}: {v}");
                return v["result"].clone();
            }
        }
    }

    /// Evaluate a JavaScript expression in the page and return its value.
    fn eval(&mut self, expr: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({ "expression": expr, "returnByValue": true }),
        );
        assert!(r.get("exceptionDetails").is_none(), "{expr}: {r}");
        r["result"]["value"].clone()
    }

    fn step(&mut self) -> u64 {
        let v = self.eval(
            "document.getElementById('step') ? document.getElementById('step').textContent : ''",
        );
        v.as_str().and_then(|s| s.parse().ok()).unwrap_or(0)
    }

    fn screenshot(&mut self) -> Vec<u8> {
        use base64::Engine;
        let r = self.call("Page.captureScreenshot", json!({ "format": "png" }));
        base64::engine::general_purpose::STANDARD
            .decode(r["data"].as_str().unwrap())
            .unwrap()
    }
}

/// Decode a PNG and count its distinct colours and the share of its most common one.
fn png_colours(bytes: &[u8]) -> (usize, f64, (u32, u32)) {
    let dec = png::Decoder::new(bytes);
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let px = info.color_type.samples();
    let mut counts = std::collections::HashMap::new();
    for p in buf[..info.buffer_size()].chunks(px) {
        *counts.entry(p.to_vec()).or_insert(0u64) += 1;
    }
    let total: u64 = counts.values().sum();
    let top = counts.values().max().copied().unwrap_or(0);
    (
        counts.len(),
        top as f64 / total.max(1) as f64,
        (info.width, info.height),
    )
}

#[test]
fn the_page_follows_the_run_and_its_buttons_pause_and_resume_it() {
    let Some(exe) = chromium() else {
        return;
    };
    let (_tmp, dir) = common::run_dir();
    let (mut run, host, token) = start_run(&dir, 200, &[]);
    let mut b = Browser::open(&exe, &format!("http://{host}/?token={token}"));

    // #step shows the run's step and advances.
    wait_until("#step > 0", Duration::from_secs(30), || b.step() > 0);
    let s1 = b.step();
    wait_until("#step to advance", Duration::from_secs(10), || {
        b.step() >= s1 + 3
    });

    // The policy table, by the task's state names.
    let names = b.eval(
        "Array.from(document.querySelectorAll('#policy th.state')).slice(1).map(e => e.textContent)",
    );
    assert_eq!(
        names,
        json!(["no contact", "left bumper", "right bumper", "both bumpers"])
    );
    let greedy = b.eval("document.querySelectorAll('#policy td.greedy').length");
    assert_eq!(greedy, json!(4), "one greedy action per state");

    // Pause from the page: the loop pauses (trace event, no more steps), the page says so.
    assert_eq!(
        b.eval("document.getElementById('btn-pause').textContent"),
        json!("pause")
    );
    b.eval("document.getElementById('btn-pause').click()");
    wait_until(
        "the pause event in the trace",
        Duration::from_secs(10),
        || trace_events(&dir, "pause") == 1,
    );
    wait_until("the page to show paused", Duration::from_secs(10), || {
        b.eval("document.getElementById('badge-run').textContent") == json!("paused")
    });
    let paused_at = trace_steps(&dir);
    std::thread::sleep(Duration::from_millis(1500));
    assert_eq!(trace_steps(&dir), paused_at, "steps went on while paused");
    assert_eq!(
        b.eval("document.getElementById('btn-pause').textContent"),
        json!("resume")
    );

    // Resume from the page: the trace says resume and steps go on.
    b.eval("document.getElementById('btn-pause').click()");
    wait_until("the resume event", Duration::from_secs(10), || {
        trace_events(&dir, "resume") == 1
    });
    wait_until("steps after the resume", Duration::from_secs(10), || {
        trace_steps(&dir) >= paused_at + 4
    });
    wait_until("the page to show running", Duration::from_secs(10), || {
        b.eval("document.getElementById('badge-run').textContent") == json!("running")
    });
    let events = b.eval("document.getElementById('events').textContent");
    assert!(events.as_str().unwrap().contains("pause"), "{events}");

    // A screenshot with the charts drawn: many colours, not one flat page.
    wait_until("the events to render", Duration::from_secs(5), || {
        b.eval("document.querySelectorAll('#chart-reward canvas').length") == json!(1)
    });
    let shot = b.screenshot();
    let (colours, top_share, (w, h)) = png_colours(&shot);
    assert!(w >= 800 && h >= 600, "{w}x{h}");
    assert!(colours >= 50, "only {colours} colours: a blank page?");
    assert!(
        top_share < 0.9,
        "{:.0}% of the page is one colour",
        top_share * 100.0
    );
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("dashboard.png");
    std::fs::write(&out, &shot).unwrap();
    if let Some(p) = std::env::var_os("NXT_LEARN_DASHBOARD_PNG") {
        std::fs::write(p, &shot).unwrap();
    }

    // Save and stop from the page ends the run like `s`.
    b.eval("document.getElementById('btn-save-stop').click()");
    let status = wait_exit(&mut run, Duration::from_secs(20));
    assert!(status.success(), "{status}");
    assert_eq!(trace_events(&dir, "stop"), 1);
    let summary = common::json(&dir.join("summary.json"));
    assert_eq!(summary["exit"]["reason"], "save-and-stop", "{summary}");
}

#[test]
fn names_from_files_are_shown_as_text() {
    let Some(exe) = chromium() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let evil = "<img src=x onerror=alert(1)>";
    let shipped =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/wander1.toml"))
            .unwrap();
    let task = shipped.replace(
        r#"names = ["no contact", "left bumper", "right bumper", "both bumpers"]"#,
        &format!(r#"names = ["{evil}", "left bumper", "right bumper", "both bumpers"]"#),
    );
    assert_ne!(task, shipped);
    let task_file = tmp.path().join("evil.toml");
    std::fs::write(&task_file, task).unwrap();
    let dir = tmp.path().join("run");
    let task_file = task_file.to_str().unwrap();
    common::fast_run(task_file, 30, &dir).assert().success();

    let mut cmd = common::nxt_process();
    cmd.arg("dashboard").arg(&dir);
    let (_server, line) = spawn_and_wait_for(cmd, "dashboard: ", Duration::from_secs(30));
    let (host, token) = parse_dashboard_line(&line);
    let mut b = Browser::open(&exe, &format!("http://{host}/?token={token}"));
    wait_until("#step = 30", Duration::from_secs(30), || b.step() == 30);
    let first = b.eval("document.querySelectorAll('#policy th.state')[1].textContent");
    assert_eq!(first, json!(evil));
    assert_eq!(
        b.eval("document.images.length"),
        json!(0),
        "the name became an element"
    );
    assert_eq!(
        b.eval("document.querySelectorAll('#policy img, #visits img').length"),
        json!(0)
    );
    // Buttons are off: this dashboard only follows files.
    assert_eq!(
        b.eval("document.getElementById('btn-pause').disabled"),
        json!(true)
    );
    let (code, _) = http(
        &host,
        "POST",
        &format!("/api/control/toggle-pause?token={token}"),
        &[],
    );
    assert_eq!(code, 409);
}
