//! Benchmark: the virtual brick at `--speed max`. For wander-1, -2 and -3 (each in its own
//! world, seed 1), a whole learning run through the run loop in this process with recording
//! off, and the same run through the CLI (this executable spawned with its default outputs,
//! recording on and the sim's checkpoint pace) timed from spawn to exit. 10 000 steps each;
//! `--quick`: 1000. Wall time depends on what else the machine runs; the CPU time (user +
//! system, of this process or of the child; Unix only) much less so.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::Context;

use super::Table;
use nxt_learn::run::{self, Hooks, RunConfig};
use nxt_learn::stats::median;

/// The tasks measured, each on its own default world.
const TASKS: [&str; 3] = ["wander1", "wander2", "wander3"];

/// Run the sim benchmark: each task `repeat` times, the rounds interleaved (every task in
/// process and through the CLI, then again), so a slow spell of the host falls on all of
/// them. With more than one round each cell is the median, and the range columns give the
/// slowest and the fastest round.
pub fn run(quick: bool, repeat: u32) -> anyhow::Result<Table> {
    let steps: u64 = if quick { 1000 } else { 10_000 };
    let repeat = repeat.max(1);
    let exe = std::env::current_exe().context("cannot find this executable to spawn it")?;
    let dir = tempfile::tempdir().context("cannot make a temporary directory")?;
    let mut timed: Vec<[Timings; 2]> = TASKS.iter().map(|_| Default::default()).collect();
    for round in 0..repeat {
        for (task, t) in TASKS.iter().zip(&mut timed) {
            let run_dir = |how: &str| dir.path().join(format!("{task}-{how}-{round}"));
            let cpu0 = cpu_time(Who::Myself);
            let wall = in_process(task, steps, &run_dir("lib"))?;
            t[0].push(wall, cpu_since(Who::Myself, cpu0));
            let cpu0 = cpu_time(Who::Children);
            let wall = through_cli(&exe, task, steps, &run_dir("cli"))?;
            t[1].push(wall, cpu_since(Who::Children, cpu0));
        }
    }
    let mut table = Table::new(title(steps, repeat), &headers(repeat));
    for (task, [inproc, cli]) in TASKS.iter().zip(&timed) {
        let mut row = vec![task.to_string()];
        row.extend(inproc.cells(steps));
        row.extend(cli.cells(steps));
        table.row(row);
    }
    Ok(table)
}

fn title(steps: u64, repeat: u32) -> String {
    let rounds = if repeat == 1 {
        String::new()
    } else {
        format!(", median of {repeat} interleaved rounds")
    };
    format!(
        "virtual brick at --speed max: {steps} steps per run, seed 1, link model none, one core{rounds}"
    )
}

fn headers(repeat: u32) -> Vec<&'static str> {
    let mut h = vec!["task", "in-process s", "in-process steps/s", "steps/CPU s"];
    if repeat > 1 {
        h.push("in-process range");
    }
    h.extend(["CLI s", "CLI steps/s", "steps/CPU s"]);
    if repeat > 1 {
        h.push("CLI range");
    }
    h
}

/// One way of running a task, every round's wall and CPU time.
#[derive(Default)]
struct Timings {
    wall: Vec<Duration>,
    /// `None` where the platform gives no CPU time.
    cpu: Vec<Option<Duration>>,
}

impl Timings {
    fn push(&mut self, wall: Duration, cpu: Option<Duration>) {
        self.wall.push(wall);
        self.cpu.push(cpu);
    }

    /// Seconds, steps/s and steps per CPU second (medians), then with more than one round
    /// the slowest and fastest steps/s.
    fn cells(&self, steps: u64) -> Vec<String> {
        let secs: Vec<f64> = self.wall.iter().map(Duration::as_secs_f64).collect();
        let rate = |s: f64| steps as f64 / s.max(1e-9);
        let cpu: Option<Vec<f64>> = self
            .cpu
            .iter()
            .map(|c| c.map(|c| c.as_secs_f64()))
            .collect();
        let mid = median(secs.clone());
        let mut cells = vec![
            format!("{mid:.3}"),
            format!("{:.0}", rate(mid)),
            cpu.map_or_else(|| "-".to_string(), |c| format!("{:.0}", rate(median(c)))),
        ];
        if secs.len() > 1 {
            let slowest = secs.iter().copied().fold(0.0, f64::max);
            let fastest = secs.iter().copied().fold(f64::INFINITY, f64::min);
            cells.push(format!("{:.0}–{:.0}", rate(slowest), rate(fastest)));
        }
        cells
    }
}

/// A learning run through [`run::learn`], recording off, checkpoints at the link's pace.
fn in_process(task: &str, steps: u64, dir: &Path) -> anyhow::Result<Duration> {
    let mut cfg = RunConfig::fast(task, dir, steps, 1);
    cfg.record = false;
    cfg.checkpoint_by_link = true;
    let t0 = Instant::now();
    run::learn(cfg, Hooks::default()).with_context(|| format!("the {task} run failed"))?;
    Ok(t0.elapsed())
}

/// The same run as a user starts it, recording on.
fn through_cli(exe: &Path, task: &str, steps: u64, dir: &Path) -> anyhow::Result<Duration> {
    let t0 = Instant::now();
    let out = Command::new(exe)
        .args([
            "--task", task, "--port", "sim", "--speed", "max", "--seed", "1",
        ])
        .args([
            "--steps",
            &steps.to_string(),
            "--no-keys",
            "--quiet",
            "--run-dir",
        ])
        .arg(dir)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .with_context(|| format!("cannot run {}", exe.display()))?;
    let took = t0.elapsed();
    anyhow::ensure!(
        out.status.success(),
        "{} --task {task} failed: {}",
        exe.display(),
        String::from_utf8_lossy(&out.stderr).trim()
    );
    Ok(took)
}

/// Whose CPU time: this process's, or its waited-for children's.
#[derive(Clone, Copy)]
pub(crate) enum Who {
    /// This process, all its threads.
    Myself,
    /// Its children that were waited for.
    Children,
}

pub(crate) fn cpu_since(who: Who, start: Option<Duration>) -> Option<Duration> {
    Some(cpu_time(who)?.saturating_sub(start?))
}

/// User plus system CPU time so far (`getrusage`).
#[cfg(unix)]
pub(crate) fn cpu_time(who: Who) -> Option<Duration> {
    let who = match who {
        Who::Myself => libc::RUSAGE_SELF,
        Who::Children => libc::RUSAGE_CHILDREN,
    };
    let mut u = std::mem::MaybeUninit::<libc::rusage>::zeroed();
    // SAFETY: getrusage writes a whole `rusage` into the pointer it is given, which points
    // at one; on failure it writes nothing and we read nothing.
    let ok = unsafe { libc::getrusage(who, u.as_mut_ptr()) } == 0;
    if !ok {
        return None;
    }
    // SAFETY: initialised by the successful call above (and zeroed before it).
    let u = unsafe { u.assume_init() };
    let tv = |t: libc::timeval| {
        Duration::from_secs(u64::try_from(t.tv_sec).unwrap_or(0))
            + Duration::from_micros(u64::try_from(t.tv_usec).unwrap_or(0))
    };
    Some(tv(u.ru_utime) + tv(u.ru_stime))
}

#[cfg(not(unix))]
pub(crate) fn cpu_time(_: Who) -> Option<Duration> {
    None
}
