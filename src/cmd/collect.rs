//! `nxt-learn collect`: the random-action data collector of thesis appendix C.5 on any link.
//!
//! Every step it picks an action uniformly at random, drives the wheels for one step time,
//! observes the new state and counts the transition (s, a, s′). The counts file it writes is
//! the shape of `configs/models/wander1-counts.json`, so `nxt-learn sweep --model FILE` can
//! learn offline on it. Ctrl-C stops early and still saves, like the NXT program's right
//! button. The brick layer ([`nxt_learn::brick`]) does the talking; this module only loops.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::cmd::learn::SpeedArg;
use nxt_learn::brick::{Brick, BrickOptions, Observation};
use nxt_learn::clock::{SharedClock, VirtualClock, WallClock};
use nxt_learn::link::{self, LinkSelector, OpenOptions};
use nxt_learn::model::TransitionCounts;
use nxt_learn::robot::RobotConfig;
use nxt_learn::run::Speed;
use nxt_learn::task::{Sensors, Task};

/// Options of `nxt-learn collect`.
///
/// Drives random actions and counts where each (state, action) led, for an offline
/// frequentist model (thesis appendix C.5: 7200 steps = 30 minutes at 250 ms). Example on the
/// virtual brick at full speed:
///
///   nxt-learn collect --task wander1 --port sim --speed max --steps 7200 --out counts.json
///   nxt-learn sweep --model counts.json --out sweep-mine
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Examples:\n  nxt-learn collect --port sim --speed max --steps 7200 --out counts.json\n  nxt-learn collect --port usb --out counts.json      # 30 minutes on a robot; Ctrl-C saves early\n  nxt-learn sweep --model counts.json --out sweep-mine"
)]
pub struct Args {
    /// Task whose states and actions are counted (name or path).
    #[arg(long, default_value = "wander1")]
    pub task: String,
    /// The brick: usb, usb:SERIAL, bt:PATH, sim (the task's default world), sim:WORLD.
    #[arg(long, default_value = "sim", value_name = "PORT")]
    pub port: LinkSelector,
    /// Steps to collect (the thesis collected 7200, 30 minutes; 1 … 100000000).
    #[arg(long, default_value_t = 7200, value_parser = super::ranges::steps())]
    pub steps: u64,
    /// Where to write the counts JSON (an existing file only with --force).
    #[arg(long, default_value = "counts.json")]
    pub out: PathBuf,
    /// Replace an existing --out file.
    #[arg(long)]
    pub force: bool,
    /// Seed of the random actions (and of the virtual world with --port sim).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// realtime (one step per step time) or max (simulated time; sim only).
    #[arg(long, value_enum, default_value = "realtime")]
    pub speed: SpeedArg,
    /// How long to wait for a reply from the brick (e.g. 1s; 10ms … 1m).
    #[arg(long, default_value = "1s", value_parser = super::ranges::timeout, value_name = "DURATION")]
    pub timeout: Duration,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
}

fn sensors(o: &Observation) -> Sensors {
    Sensors {
        left_bumper: o.left_bumper,
        right_bumper: o.right_bumper,
        sonar_cm: o.sonar_cm,
    }
}

/// Run `nxt-learn collect`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let task =
        Task::load(&args.task).with_context(|| format!("cannot load task {:?}", args.task))?;
    if let LinkSelector::Replay { .. } = &args.port {
        bail!("collect drives random actions, which a replay cannot follow; use --port sim, usb or bt:PATH")
    }
    let sel = args.port.with_world(task.default_world());
    let clock: SharedClock = match (Speed::from(args.speed), &sel) {
        (Speed::Max, LinkSelector::Sim { .. }) => VirtualClock::shared(),
        (Speed::Max, p) => {
            bail!("--speed max needs --port sim, not {p}: real bricks run in real time")
        }
        (Speed::Realtime, _) => WallClock::shared(),
    };
    // Before the link opens: a collection can be half an hour of robot work.
    if args.out.exists() && !args.force {
        bail!(
            "{} already exists (an earlier collection?): pass --force to replace it, or another --out",
            args.out.display()
        );
    }
    let mut opts = OpenOptions::new(clock.clone());
    opts.seed = args.seed;
    opts.timeout = args.timeout;
    let link = link::open(&sel, &opts)
        .with_context(|| format!("cannot open {sel}; try `nxt-learn list`, or --port sim"))?;
    let ports = RobotConfig::load_default()
        .context("cannot load the robot config")?
        .ports;
    let mut brick = Brick::new(link, clock.clone(), ports, BrickOptions::default());
    brick
        .setup()
        .with_context(|| format!("cannot set up the brick on {sel}"))?;

    let stop = Arc::new(AtomicBool::new(false));
    // Without a handler Ctrl-C still stops the process; we only lose the early save.
    for (sig, e) in super::stop_on_signals(&stop) {
        tracing::warn!("cannot catch signal {sig}: {e}; Ctrl-C will not save the counts");
    }
    let mut counts = TransitionCounts::zeros(task.state_names(), task.action_names());
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let bar = nxt_learn::progress::bar(args.steps, args.json, "steps");
    let result = collect(
        &mut brick,
        &clock,
        &task,
        &mut counts,
        &mut rng,
        Until {
            steps: args.steps,
            stop: &stop,
            bar: &bar,
        },
    );
    bar.finish_and_clear();
    // Stop the wheels whatever happened; a failure here must not hide the collect error.
    if let Err(e) = brick.stop() {
        tracing::warn!("cannot stop the motors: {e}");
    }
    let done = match result {
        Ok(n) => n,
        Err(e) if counts.total() > 0 => {
            tracing::error!("collect stopped early: {e:#}; saving what was counted");
            counts.total()
        }
        Err(e) => return Err(e),
    };
    counts.source = format!(
        "nxt-learn {} collect: task {}, port {}, motor powers per task, {} ms steps, {} random-action steps (seed {})",
        nxt_learn::VERSION,
        task.name(),
        sel,
        task.step_ms(),
        done,
        args.seed
    );
    counts
        .write_json(&args.out)
        .with_context(|| format!("cannot save the counts to {}", args.out.display()))?;
    if args.json {
        let v = serde_json::json!({
            "task": task.name(),
            "port": sel.to_string(),
            "steps": done,
            "out": args.out,
            "counts": counts.counts,
        });
        outln!("{v}")?;
    } else {
        outln!(
            "collected {done} transitions on {sel}; wrote {}",
            args.out.display()
        )?;
    }
    Ok(ExitCode::SUCCESS)
}

/// How long collecting goes on, and who watches it.
struct Until<'a> {
    /// Steps asked for.
    steps: u64,
    /// Set by a signal: save what was counted and stop.
    stop: &'a AtomicBool,
    /// Progress for a person watching.
    bar: &'a indicatif::ProgressBar,
}

/// The C.5 loop, one task step per action; returns the number of transitions counted.
fn collect(
    brick: &mut Brick,
    clock: &SharedClock,
    task: &Task,
    counts: &mut TransitionCounts,
    rng: &mut ChaCha8Rng,
    until: Until<'_>,
) -> anyhow::Result<u64> {
    let Until { steps, stop, bar } = until;
    let step = Duration::from_millis(task.step_ms());
    let mut s = task.state(
        &sensors(&brick.observe().context("first observation failed")?),
        task.rest_action(),
    );
    let start = clock.now();
    for k in 1..=steps {
        if stop.load(Ordering::Relaxed) {
            tracing::info!("stopped by signal after {} steps", k - 1);
            return Ok(k - 1);
        }
        let a = rng.gen_range(0..task.n_actions());
        let (l, r) = task.action_powers(a);
        brick
            .drive(l, r)
            .with_context(|| format!("step {k}: drive failed"))?;
        let step_u32 = u32::try_from(k).unwrap_or(u32::MAX);
        clock.sleep_until(start + step.saturating_mul(step_u32));
        let obs = brick
            .observe()
            .with_context(|| format!("step {k}: observation failed"))?;
        let sp = task.state(&sensors(&obs), a);
        counts.add(s, a, sp);
        s = sp;
        bar.inc(1);
        brick
            .keep_alive_if_due()
            .with_context(|| format!("step {k}: keep-alive failed"))?;
    }
    Ok(steps)
}
