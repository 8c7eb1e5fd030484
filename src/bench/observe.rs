//! Benchmark: how long one observation (both bumpers, sonar, both wheel counts) takes and how
//! many reply round trips it needs, for the `usb` and `bluetooth` link models of the virtual
//! brick, comparing the batched path (READ IO MAP + sonar LSWRITE + straight LSREAD) read one
//! at a time as the run loop reads it (three round trips), the same pipelined as the run loop
//! does it (one write: LSWRITE, padding, both READ IO MAPs, LSREAD; unverified on hardware)
//! and the one-sensor-at-a-time reference. Times are the observation's own exchanges.
//!
//! The sim link runs on the **wall clock** here so the link model's delays are really waited
//! for: the numbers are wall time of the simulated transport, not of a real brick. Printed,
//! never asserted.

use std::time::Duration;

use anyhow::Context;

use super::{ms, percentile, Table};
use nxt_learn::brick::{Brick, BrickOptions, Observation};
use nxt_learn::clock::WallClock;
use nxt_learn::link::{self, LinkSelector, OpenOptions};
use nxt_learn::robot::RobotConfig;
use nxt_learn::sim::link_model::LinkModelKind;

/// The ways to observe that are compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Method {
    ThreeRoundTrips,
    Pipelined,
    OneByOne,
}

impl Method {
    fn label(self) -> &'static str {
        match self {
            Method::ThreeRoundTrips => "batched, three round trips",
            Method::Pipelined => "batched + pipelined, one write",
            Method::OneByOne => "one sensor at a time",
        }
    }
}

/// Time `n` observations with `method` on a fresh sim link with `model` timing.
fn measure(model: LinkModelKind, method: Method, n: usize) -> anyhow::Result<Vec<Observation>> {
    let clock = WallClock::shared();
    let mut opts = OpenOptions::new(clock.clone());
    opts.seed = 1;
    opts.sim.link_model = model;
    let pipelined = method == Method::Pipelined;
    opts.pipeline = Some(pipelined);
    let selector: LinkSelector = "sim".parse().context("the sim selector")?;
    let link = link::open(&selector, &opts).context("opening the sim link")?;
    let ports = RobotConfig::load_default()
        .context("loading the robot")?
        .ports;
    let bopts = BrickOptions {
        pipeline: pipelined,
        ..BrickOptions::default()
    };
    let mut brick = Brick::new(link, clock, ports, bopts);
    brick.setup().context("setting up the virtual brick")?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let o = match method {
            Method::OneByOne => brick.observe_one_by_one(),
            Method::ThreeRoundTrips | Method::Pipelined => brick.observe(),
        }
        .context("observing")?;
        out.push(o);
    }
    Ok(out)
}

/// Run the observe benchmark: one row per link model and method.
pub fn run(quick: bool) -> anyhow::Result<Table> {
    let n = if quick { 8 } else { 40 };
    let mut table = Table::new(
        format!(
            "observation on the virtual brick, wall clock, {n} observations per row (sim link timing, not a real brick)"
        ),
        &[
            "link model",
            "method",
            "median ms",
            "p95 ms",
            "round trips",
            "telegrams",
        ],
    );
    for model in [LinkModelKind::Usb, LinkModelKind::Bluetooth] {
        for method in [Method::ThreeRoundTrips, Method::Pipelined, Method::OneByOne] {
            let obs = measure(model, method, n)?;
            let mut times: Vec<Duration> = obs.iter().map(|o| o.elapsed).collect();
            times.sort();
            let mean = |f: fn(&Observation) -> u32| {
                obs.iter().map(|o| f(o) as f64).sum::<f64>() / obs.len().max(1) as f64
            };
            table.row(vec![
                model.to_string(),
                method.label().to_string(),
                percentile(&times, 50.0).map(ms).unwrap_or_default(),
                percentile(&times, 95.0).map(ms).unwrap_or_default(),
                format!("{:.1}", mean(|o| o.round_trips)),
                format!("{:.1}", mean(|o| o.exchanges)),
            ]);
        }
    }
    Ok(table)
}

/// The sense-to-act gap in the run loop, per link model and observation plan: a learning run
/// of wander-1 on the virtual clock (the gap is measured on the virtual brick's own clock, so
/// virtual time gives the same figure wall time would), p50/p99 of every step's gap.
pub fn gap_table(quick: bool) -> anyhow::Result<Table> {
    use nxt_learn::pipeline::PipelineMode;
    use nxt_learn::run::{self, Hooks, RunConfig, Speed, StatusMode, Watch};
    let steps = if quick { 100 } else { 400 };
    let mut table = Table::new(
        format!(
            "sense-to-act gap in the run loop: wander1 on the virtual brick, virtual clock, {steps} steps per row (gap = earliest sensor read of the deciding observation to the drive reaching the brick, on its clock)"
        ),
        &["link model", "plan", "gap p50 ms", "gap p99 ms", "observe p50 ms"],
    );
    for model in [
        LinkModelKind::None,
        LinkModelKind::Usb,
        LinkModelKind::Bluetooth,
    ] {
        for (plan, mode) in [
            ("three round trips", PipelineMode::Off),
            ("pipelined", PipelineMode::On),
        ] {
            let dir = tempfile::tempdir()?;
            let mut cfg = RunConfig::new("wander1", LinkSelector::Sim { world: None });
            cfg.steps = Some(steps);
            cfg.speed = Speed::Max;
            cfg.sim.link_model = model;
            cfg.pipeline = mode;
            cfg.run_dir = Some(dir.path().to_path_buf());
            cfg.status = StatusMode::Quiet;
            cfg.watch = Watch::Off;
            cfg.record = false;
            cfg.controls = false;
            let s = run::learn(cfg, Hooks::default())?;
            table.row(vec![
                model.to_string(),
                plan.to_string(),
                format!("{:.1}", s.timing.gap.p50_ms),
                format!("{:.1}", s.timing.gap.p99_ms),
                format!("{:.1}", s.timing.observe.p50_ms),
            ]);
        }
    }
    Ok(table)
}
