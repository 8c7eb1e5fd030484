//! `nxt-learn doctor`: connect to a brick, report what works and say what to fix.
//!
//! Steps, each reported as a check: open the link, read the firmware/protocol version, the
//! device info (name, Bluetooth address), the battery (warning under
//! [`LOW_BATTERY_MV`]), the sleep timeout, the latency of N reply round trips
//! (GETBATTERYLEVEL) and of a few full observations after configuring the sensors, whether the
//! sensors the task needs answer and an observation fits in its step, and the pipelining
//! probe ([`nxt_learn::pipeline::probe`], stored per brick for Bluetooth links so that runs can
//! pick their observation plan). The first failing step ends the run with a hint (udev rule,
//! pairing, `rfcomm bind`, wrong path, `--port sim`, sonar cable, `--task wander1`) and exit
//! code 1; bad arguments exit 2 (clap). A failed pipelining probe is a warning: the brick
//! works, with the three-round-trip plan. The hints live here, not in the library (probe-rs'
//! setup_hints habit).

use std::process::ExitCode;
use std::time::Duration;

use crate::bench::percentile;
use nxt_learn::brick::{Brick, BrickError, BrickOptions, Observation};
use nxt_learn::clock::{SharedClock, WallClock};
use nxt_learn::link::{self, LinkError, LinkKind, LinkSelector, OpenOptions};
use nxt_learn::pipeline::{self, ProbeRecord, ProbeStore};
use nxt_learn::sim::link_model::LinkModelKind;
use nxt_learn::stats::{self, Bound};
use nxt_learn::task::Task;

/// Battery below this (mV) gets a warning: motors weaken and the drift grows (thesis §5). The
/// run's own periodic readings warn under the same value.
pub use nxt_learn::run::LOW_BATTERY_MV;

/// Options of `nxt-learn doctor`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The brick: usb, usb:SERIAL, bt:PATH (or a device path such as /dev/rfcomm0, COM5),
    /// sim, sim:WORLD.
    #[arg(long, default_value = "sim", value_name = "PORT")]
    pub port: LinkSelector,
    /// Timing the sim link imitates: none, usb or bluetooth (sim only).
    #[arg(long, default_value = "none", value_name = "MODEL")]
    pub link_model: LinkModelKind,
    /// Seed of the sim link (world noise, latency jitter).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// How many reply round trips to time.
    #[arg(long, default_value_t = 20, value_name = "N")]
    pub rounds: u32,
    /// How many full observations to time.
    #[arg(long, default_value_t = 5, value_name = "N")]
    pub observations: u32,
    /// How long to wait for each reply (e.g. 1s, 500ms).
    #[arg(long, default_value = "1s", value_parser = humantime::parse_duration, value_name = "DURATION")]
    pub timeout: Duration,
    /// The task to check the robot for (wander1, wander2, wander3 or a task TOML): doctor
    /// fails when a sensor it needs does not answer or an observation takes longer than its
    /// step. Default: every sensor of configs/robot.toml and the thesis's 250 ms step.
    #[arg(long, value_name = "NAME|PATH")]
    pub task: Option<String>,
    /// Pipelined observations the pipelining probe sends (0 = no probe). On a Bluetooth link
    /// the result is stored per brick (see `--pipeline` of `nxt-learn learn`).
    #[arg(long, default_value_t = pipeline::DEFAULT_PROBE_OBSERVATIONS, value_name = "N")]
    pub probe: u32,
    /// Print one JSON object instead of the report.
    #[arg(long)]
    pub json: bool,
}

/// The outcome of one step.
#[derive(Debug, Clone, serde::Serialize)]
struct Check {
    name: &'static str,
    /// "ok", "warn" or "fail".
    status: &'static str,
    detail: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    hint: Option<String>,
}

/// Latency summary of a sample.
#[derive(Debug, Clone, serde::Serialize)]
struct Latency {
    n: usize,
    p50_ms: f64,
    p95_ms: f64,
    max_ms: f64,
    /// Count per bucket: upper bound in ms → count.
    histogram: Vec<(f64, usize)>,
}

impl Latency {
    fn of(mut sample: Vec<Duration>) -> Option<Self> {
        sample.sort();
        let f = |d: Option<Duration>| d.map(|d| d.as_secs_f64() * 1e3).unwrap_or(0.0);
        let p50 = f(percentile(&sample, 50.0));
        let max = f(sample.last().copied());
        if sample.is_empty() {
            return None;
        }
        let bounds = [
            1.0,
            2.0,
            5.0,
            10.0,
            20.0,
            50.0,
            100.0,
            200.0,
            500.0,
            f64::INFINITY,
        ];
        let counts = stats::histogram(
            sample.iter().map(|d| d.as_secs_f64() * 1e3),
            &bounds,
            Bound::Inclusive,
        );
        let histogram = bounds
            .into_iter()
            .zip(counts)
            .filter(|&(_, n)| n > 0)
            .collect();
        Some(Self {
            n: sample.len(),
            p50_ms: p50,
            p95_ms: f(percentile(&sample, 95.0)),
            max_ms: max,
            histogram,
        })
    }
}

impl std::fmt::Display for Latency {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "p50 {:.2} ms, p95 {:.2} ms, max {:.2} ms over {}",
            self.p50_ms, self.p95_ms, self.max_ms, self.n
        )
    }
}

/// Everything doctor found.
#[derive(Debug, Default, serde::Serialize)]
struct Report {
    port: String,
    ok: bool,
    checks: Vec<Check>,
    #[serde(skip_serializing_if = "Option::is_none")]
    round_trip: Option<Latency>,
    #[serde(skip_serializing_if = "Option::is_none")]
    observation: Option<Latency>,
    #[serde(skip_serializing_if = "Option::is_none")]
    last_observation: Option<Observation>,
    /// The pipelining probe's result.
    #[serde(skip_serializing_if = "Option::is_none")]
    pipelining: Option<ProbeRecord>,
}

impl Report {
    fn ok(&mut self, name: &'static str, detail: impl Into<String>) {
        self.checks.push(Check {
            name,
            status: "ok",
            detail: detail.into(),
            hint: None,
        });
    }

    fn warn(&mut self, name: &'static str, detail: impl Into<String>, hint: impl Into<String>) {
        self.checks.push(Check {
            name,
            status: "warn",
            detail: detail.into(),
            hint: Some(hint.into()),
        });
    }

    fn fail(&mut self, name: &'static str, detail: impl Into<String>, hint: Option<String>) {
        self.checks.push(Check {
            name,
            status: "fail",
            detail: detail.into(),
            hint,
        });
    }

    fn failed(&self) -> bool {
        self.checks.iter().any(|c| c.status == "fail")
    }
}

/// What to try for a link error, given which kind of link failed.
fn link_hint(kind: LinkKind, err: &LinkError) -> Option<String> {
    let hint = match (kind, err) {
        (LinkKind::Usb, LinkError::PermissionDenied(_)) => {
            "install the udev rule: scripts/install-udev-rule (then re-plug the brick)"
        }
        (LinkKind::Usb, LinkError::NotFound(_)) => {
            "switch the brick on and plug it in; `nxt-learn list` shows what is visible; --port sim runs without a robot"
        }
        (LinkKind::Usb, LinkError::Usb(_)) => {
            "libusb cannot run here (no /dev/bus/usb in a container?); use bt:PATH or --port sim"
        }
        (LinkKind::Usb, LinkError::Busy(_)) => "close other programs using the brick (NXT-G, nxt-python, BricxCC)",
        (LinkKind::Bluetooth, LinkError::NotFound(_)) => {
            "pair the brick, then `sudo rfcomm bind 0 <address>` (Linux) or use its COM port (Windows); check the path with `nxt-learn list`"
        }
        (LinkKind::Bluetooth, LinkError::Busy(_)) => {
            "close other programs using the port; check that the brick is paired and Bluetooth is on (BT menu on the brick)"
        }
        (LinkKind::Bluetooth, LinkError::PermissionDenied(_)) => {
            "add yourself to the dialout group: sudo usermod -aG dialout $USER, then log in again"
        }
        (_, LinkError::Timeout { .. }) => {
            "the brick did not answer: is it on, awake and in range? for a pty, is `nxt-learn virtual-brick --pty` running?"
        }
        (_, LinkError::Disconnected(_)) => "the link went away: re-plug or re-pair and try again",
        (LinkKind::Sim, _) => "check the world name (`sim:scenario-a`, `sim:configs/worlds/open.toml`)",
        _ => return None,
    };
    Some(hint.to_string())
}

fn brick_hint(kind: LinkKind, err: &BrickError) -> Option<String> {
    match err {
        BrickError::Link(e) => link_hint(kind, e),
        BrickError::Protocol { .. } => Some(
            "the replies are garbled: is this really an NXT (and the right serial port)?".into(),
        ),
        BrickError::Ports(_) => Some("fix `ports` in configs/robot.toml".into()),
        _ => None,
    }
}

/// Run `nxt-learn doctor`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    // A task that does not load is a bad argument (exit 2), found before any link is opened.
    let needs = Needs::of(args.task.as_deref()).map_err(|e| {
        anyhow::anyhow!("{e}\nname a task (wander1, wander2, wander3) or a task TOML file")
    })?;
    let report = examine(&args, needs);
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        out!("{}", render(&report))?;
    }
    Ok(if report.failed() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

/// Run every check; stops at the first failure.
fn examine(args: &Args, needs: Needs) -> Report {
    let mut report = Report {
        port: args.port.to_string(),
        ..Report::default()
    };
    let kind = args.port.kind();
    // Doctor measures real latency, so even the sim link runs on the wall clock.
    let clock: SharedClock = WallClock::shared();
    let mut opts = OpenOptions::new(clock.clone());
    opts.seed = args.seed;
    opts.sim.link_model = args.link_model;
    opts.timeout = args.timeout;
    // Let the link pipeline so the probe can test it; observations only pipeline when asked.
    opts.pipeline = Some(true);
    let link = match link::open(&args.port, &opts) {
        Ok(l) => {
            report.ok("open link", l.describe());
            l
        }
        Err(e) => {
            report.fail("open link", e.to_string(), link_hint(kind, &e));
            return report;
        }
    };
    let ports = match nxt_learn::robot::RobotConfig::load_default() {
        Ok(r) => r.ports,
        Err(e) => {
            report.fail(
                "robot config",
                e.to_string(),
                Some("fix configs/robot.toml".into()),
            );
            return report;
        }
    };
    // Observe as the task's run would: without the sonar when the task has no sonar states.
    let opts = BrickOptions {
        read_sonar: needs.sonar,
        ..BrickOptions::default()
    };
    let mut brick = Brick::new(link, clock, ports, opts);
    if let Err((step, e)) = checks(&mut brick, args, &needs, &mut report) {
        report.fail(step, e.to_string(), brick_hint(kind, &e));
    }
    let _ = brick.stop();
    report.ok = !report.failed();
    report
}

type StepResult<T> = Result<T, (&'static str, BrickError)>;

fn step<T>(name: &'static str, r: Result<T, BrickError>) -> StepResult<T> {
    r.map_err(|e| (name, e))
}

/// What the task asks of the robot.
#[derive(Debug, Clone)]
struct Needs {
    /// "wander2", or "every sensor" when no task was named.
    what: String,
    /// "task wander2", or "the thesis tasks".
    step_of: String,
    sonar: bool,
    step: Duration,
}

impl Needs {
    fn of(task: Option<&str>) -> Result<Self, String> {
        let Some(name) = task else {
            return Ok(Self {
                what: "wander2 and wander3; no --task given".into(),
                step_of: "the thesis tasks".into(),
                sonar: true,
                step: Duration::from_millis(250),
            });
        };
        let t = Task::load(name).map_err(|e| format!("cannot load task {name:?}: {e}"))?;
        Ok(Self {
            what: format!("task {name}"),
            step_of: format!("task {name}"),
            sonar: t.uses_sonar(),
            step: Duration::from_millis(t.step_ms()),
        })
    }
}

fn checks(brick: &mut Brick, args: &Args, needs: &Needs, report: &mut Report) -> StepResult<()> {
    let fw = step("firmware", brick.firmware())?;
    report.ok("firmware", fw.to_string());
    let dev = step("device info", brick.device_info())?;
    report.ok(
        "device info",
        format!(
            "name {:?}, bluetooth {}, {} bytes free flash",
            dev.name, dev.bt_address, dev.free_flash
        ),
    );
    let mv = step("battery", brick.battery_mv())?;
    if mv < LOW_BATTERY_MV {
        report.warn(
            "battery",
            format!("{mv} mV"),
            format!("below {LOW_BATTERY_MV} mV: charge or replace the batteries (weak motors drift more)"),
        );
    } else {
        report.ok("battery", format!("{mv} mV"));
    }
    let sleep = step("sleep timeout", brick.sleep_timeout())?;
    if sleep.is_zero() {
        report.ok("sleep timeout", "never sleeps");
    } else {
        report.ok(
            "sleep timeout",
            format!(
                "{} min (nxt-learn sends keep-alives well inside it)",
                sleep.as_secs() / 60
            ),
        );
    }
    let mut rtts = Vec::new();
    for _ in 0..args.rounds {
        let t0 = std::time::Instant::now();
        step("round trips", brick.battery_mv())?;
        rtts.push(t0.elapsed());
    }
    if let Some(l) = Latency::of(rtts) {
        report.ok("round trips", format!("GETBATTERYLEVEL {l}"));
        report.round_trip = Some(l);
    }
    let info = step("sensor setup", brick.setup())?;
    report.ok(
        "sensor setup",
        format!(
            "touch on inputs {} and {}, sonar on {}, wheels on {} and {}{}",
            brick.ports().left_bumper + 1,
            brick.ports().right_bumper + 1,
            brick.ports().sonar + 1,
            (b'A' + brick.ports().left_wheel) as char,
            (b'A' + brick.ports().right_wheel) as char,
            if info.counts_reset {
                ""
            } else {
                " (tacho counts could not be reset)"
            }
        ),
    );
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..args.observations {
        let t0 = std::time::Instant::now();
        let o = step("observation", brick.observe())?;
        times.push(t0.elapsed());
        last = Some(o);
    }
    if let (Some(l), Some(o)) = (Latency::of(times), last) {
        report.ok(
            "observation",
            format!(
                "{l}; {} round trips, {} telegrams; bumpers L {} R {}, sonar {} cm{}, tacho L {} R {}",
                o.round_trips,
                o.exchanges,
                o.left_bumper as u8,
                o.right_bumper as u8,
                o.sonar_cm,
                match (o.sonar_ok, needs.sonar) {
                    (true, _) => "",
                    (false, true) => " (read failed)",
                    (false, false) => " (not read)",
                },
                o.left_tacho,
                o.right_tacho
            ),
        );
        let sonar_port = brick.ports().sonar + 1;
        if !o.sonar_ok && needs.sonar {
            report.fail(
                "sonar",
                format!("the ultrasonic sensor did not answer (needed by {})", needs.what),
                Some(format!(
                    "check the sonar's cable on input {sonar_port} (seated at both ends? the port in configs/robot.toml?); \
                     a task without the sonar can run as is: `nxt-learn doctor --task wander1` checks for wander1, which needs no sonar"
                )),
            );
        } else if !needs.sonar {
            report.ok("sonar", format!("not read: {} does not use it", needs.what));
        }
        let slow = Duration::from_secs_f64(l.p50_ms / 1e3);
        if slow > needs.step {
            let why = if o.sonar_ok || !needs.sonar {
                "the link is too slow for the step: use USB, or bring the brick closer to the Bluetooth adapter".to_string()
            } else {
                format!(
                    "the sonar's failed reads are retried every observation: fix the sonar on input {sonar_port} first"
                )
            };
            report.fail(
                "step time",
                format!(
                    "an observation takes {:.0} ms (p50), longer than the {} ms step of {}",
                    l.p50_ms,
                    needs.step.as_millis(),
                    needs.step_of
                ),
                Some(why),
            );
        }
        report.observation = Some(l);
        report.last_observation = Some(o);
    }
    if report.failed() || args.probe == 0 {
        return Ok(());
    }
    probe_pipelining(brick, args.probe, &dev.bt_address, report);
    Ok(())
}

/// Run the pipelining probe and, on a Bluetooth link, store its result for the brick.
fn probe_pipelining(brick: &mut Brick, n: u32, bt_address: &str, report: &mut Report) {
    let kind = brick.link_mut().kind();
    if !brick.link_mut().can_pipeline() {
        report.ok(
            "pipelining",
            format!(
                "not probed: the {} link sends one telegram at a time; runs use three round trips",
                brick.link_mut().describe()
            ),
        );
        return;
    }
    eprintln!(
        "probing pipelining: {n} pipelined observations, each checked against one read at a time{}…",
        if kind == LinkKind::Bluetooth {
            " (about 0.2 s each over Bluetooth)"
        } else {
            ""
        }
    );
    let bar = nxt_learn::progress::bar(u64::from(n), false, "observations");
    let rec = pipeline::probe_with_progress(brick, n, kind, bt_address, &mut |i| {
        bar.set_position(u64::from(i))
    });
    bar.finish_and_clear();
    let stored = if kind == LinkKind::Bluetooth {
        let store = ProbeStore::open_default();
        let earlier = store
            .as_ref()
            .ok()
            .and_then(|s| s.get(bt_address).ok().flatten());
        match store.and_then(|s| store_probe(&s, &rec, earlier.as_ref()).map(|m| (s, m))) {
            Ok((s, Kept::Replaced)) => {
                format!(" (stored for {bt_address} in {})", s.path().display())
            }
            Ok((s, Kept::EarlierPass(date))) => {
                report.warn(
                    "probe store",
                    format!(
                        "this failure looks like interference (the probe passed {} of its observations, then a reply was missing, late or not the one asked for): the pass of {date} stays in {}",
                        rec.passed,
                        s.path().display()
                    ),
                    "close any other program using the port (a second client on a virtual-brick pty does this too) and run doctor again; a failure with nothing else on the port replaces the pass",
                );
                String::new()
            }
            Ok((s, Kept::ReplacedPass(date))) => format!(
                " (stored for {bt_address} in {}, replacing the pass of {date})",
                s.path().display()
            ),
            Err(e) => {
                report.warn(
                    "probe store",
                    format!("the probe result was not stored: {e}"),
                    format!(
                        "runs on this brick use three round trips unless --pipeline on; set {} to a writable directory",
                        pipeline::CONFIG_DIR_ENV
                    ),
                );
                String::new()
            }
        }
    } else {
        String::new()
    };
    if rec.ok {
        report.ok("pipelining", format!("{}{stored}", rec.detail));
    } else {
        report.warn(
            "pipelining",
            format!("pipelining not reliable on this brick: {}{stored}", rec.detail),
            "runs on this brick use the three-round-trip observation (--pipeline on forces pipelining)",
        );
    }
    report.pipelining = Some(rec);
}

/// What storing a probe result did.
#[derive(Debug, PartialEq)]
enum Kept {
    /// The new result is stored.
    Replaced,
    /// The new result (a failure) replaced a pass of this date.
    ReplacedPass(String),
    /// A failure that looks like interference: the earlier pass of this date is kept.
    EarlierPass(String),
}

/// Store `rec` unless it is a failure after some observations passed while the store holds
/// a pass for this brick: a brick that pipelined reliably before and now loses a reply
/// midway is more likely shared with another client than broken.
fn store_probe(
    store: &ProbeStore,
    rec: &pipeline::ProbeRecord,
    earlier: Option<&pipeline::ProbeRecord>,
) -> Result<Kept, pipeline::StoreError> {
    match earlier.filter(|e| e.ok && !rec.ok) {
        Some(e) if rec.passed > 0 => Ok(Kept::EarlierPass(e.date.clone())),
        Some(e) => {
            store.put(rec)?;
            Ok(Kept::ReplacedPass(e.date.clone()))
        }
        None => {
            store.put(rec)?;
            Ok(Kept::Replaced)
        }
    }
}

fn render(report: &Report) -> String {
    let mut out = format!("nxt-learn doctor: {}\n", report.port);
    for c in &report.checks {
        let mark = match c.status {
            "ok" => "ok  ",
            "warn" => "WARN",
            _ => "FAIL",
        };
        out.push_str(&format!("  [{mark}] {:<14} {}\n", c.name, c.detail));
        if let Some(h) = &c.hint {
            out.push_str(&format!("         {:<14} → {h}\n", ""));
        }
    }
    if let Some(l) = &report.round_trip {
        out.push_str(&histogram("round trip", l));
    }
    if let Some(l) = &report.observation {
        out.push_str(&histogram("observation", l));
    }
    out.push_str(if report.failed() {
        "result: a check failed (see the hint above)\n"
    } else {
        "result: ready\n"
    });
    out
}

fn histogram(title: &str, l: &Latency) -> String {
    let mut out = format!("  {title} latency (ms):\n");
    let widest = l.histogram.iter().map(|h| h.1).max().unwrap_or(1).max(1);
    for (bound, n) in &l.histogram {
        let label = if bound.is_infinite() {
            "> 500".to_string()
        } else {
            format!("≤ {bound}")
        };
        let bar = "#".repeat((n * 30).div_ceil(widest));
        out.push_str(&format!("    {label:>6}  {n:>4}  {bar}\n"));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_summary_and_histogram() {
        let l = Latency::of((1..=20).map(Duration::from_millis).collect()).unwrap();
        assert_eq!(l.n, 20);
        assert!((l.p50_ms - 10.0).abs() < 1e-9);
        assert!((l.max_ms - 20.0).abs() < 1e-9);
        assert_eq!(l.histogram.iter().map(|h| h.1).sum::<usize>(), 20);
        assert!(Latency::of(Vec::new()).is_none());
    }

    #[test]
    fn hints_name_the_fix() {
        let h = link_hint(LinkKind::Usb, &LinkError::PermissionDenied("x".into())).unwrap();
        assert!(h.contains("scripts/install-udev-rule"));
        let h = link_hint(LinkKind::Bluetooth, &LinkError::NotFound("x".into())).unwrap();
        assert!(h.contains("rfcomm bind"));
    }
}

#[cfg(test)]
mod store_tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn record(ok: bool, passed: u32, date: &str) -> pipeline::ProbeRecord {
        pipeline::ProbeRecord {
            bt_address: "00:16:53:0a:0b:0c".into(),
            transport: LinkKind::Bluetooth,
            ok,
            passed,
            observations: 200,
            pipelined_ms: Some(49.7),
            one_at_a_time_ms: Some(125.0),
            date: date.into(),
            detail: String::new(),
        }
    }

    #[test]
    fn a_midway_failure_after_a_pass_keeps_the_pass_and_says_so() {
        let dir = tempfile::tempdir().unwrap();
        let store = ProbeStore::in_dir(dir.path());
        let pass = record(true, 200, "2026-12-01T10:00:00Z");
        assert_eq!(store_probe(&store, &pass, None).unwrap(), Kept::Replaced);
        let get = || store.get("00:16:53:0a:0b:0c").unwrap().unwrap();
        // 17 observations fine, then a reply went missing: another client on the port?
        let midway = record(false, 17, "2026-12-02T10:00:00Z");
        assert_eq!(
            store_probe(&store, &midway, Some(&get())).unwrap(),
            Kept::EarlierPass("2026-12-01T10:00:00Z".into())
        );
        assert!(get().ok, "the pass stays");
        // Failing from the first observation: the brick, not a neighbour; replaced, and said.
        let at_once = record(false, 0, "2026-12-03T10:00:00Z");
        assert_eq!(
            store_probe(&store, &at_once, Some(&get())).unwrap(),
            Kept::ReplacedPass("2026-12-01T10:00:00Z".into())
        );
        assert!(!get().ok);
    }
}
