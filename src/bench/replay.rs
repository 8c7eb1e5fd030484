//! Benchmark: replay throughput. Records a long run on the virtual brick (wander2, 5000 steps;
//! `--quick`: 500) into a temporary directory, then times three things: reading the trace
//! ([`nxt_learn::trace::read_trace`]), the replay link alone answering every recorded exchange,
//! and a whole learning run replayed through the run loop at `--speed max`.

use std::time::{Duration, Instant};

use anyhow::Context;

use super::Table;
use nxt_learn::clock::VirtualClock;
use nxt_learn::link::{Link, LinkSelector};
use nxt_learn::run::{self, Hooks, RunConfig, Speed};
use nxt_learn::trace::read_trace;

/// Run the replay benchmark.
pub fn run(quick: bool) -> anyhow::Result<Table> {
    let steps: u64 = if quick { 500 } else { 5000 };
    let dir = tempfile::tempdir().context("cannot make a temporary directory")?;
    let recorded = dir.path().join("recorded");
    let mut cfg = RunConfig::new("wander2", LinkSelector::Sim { world: None });
    cfg.steps = Some(steps);
    cfg.seed = 1;
    cfg.speed = Speed::Max;
    cfg.checkpoint_every = 0;
    cfg.run_dir = Some(recorded.clone());
    run::learn(cfg.clone(), Hooks::default()).context("recording the run to replay failed")?;
    let trace_path = recorded.join("trace.jsonl");
    let bytes = std::fs::metadata(&trace_path)
        .with_context(|| format!("no trace at {}", trace_path.display()))?
        .len();

    // One untimed read first, so every case below starts from a warm page cache.
    read_trace(&trace_path)?;
    let t0 = Instant::now();
    let trace = read_trace(&trace_path)?;
    let read_time = t0.elapsed();
    let exchanges: Vec<Vec<u8>> = trace.exchanges().map(|x| x.sent.clone()).collect();
    let n_ex = exchanges.len() as u64;
    let n_steps = trace.steps().count() as u64;

    let t0 = Instant::now();
    let mut link = nxt_learn::link::replay::ReplayLink::open(&trace_path, VirtualClock::shared())?;
    for sent in &exchanges {
        // Recorded link errors come back as errors; they are answers too.
        let _ = link.exchange(sent);
    }
    let link_time = t0.elapsed();

    let mut rcfg = cfg;
    rcfg.port = LinkSelector::Replay {
        file: trace_path.clone(),
    };
    rcfg.record = false;
    rcfg.run_dir = Some(dir.path().join("replayed"));
    let t0 = Instant::now();
    run::learn(rcfg, Hooks::default()).context("replaying the recording failed")?;
    let run_time = t0.elapsed();

    let mut table = Table::new(
        format!(
            "replay throughput: wander2 on the virtual brick, {n_steps} steps, {n_ex} exchanges, {:.1} MB trace",
            bytes as f64 / 1e6
        ),
        &["case", "seconds", "steps/s", "exchanges/s", "MB/s"],
    );
    let rate = |n: u64, d: Duration| format!("{:.0}", n as f64 / d.as_secs_f64().max(1e-9));
    let mb = |d: Duration| format!("{:.1}", bytes as f64 / 1e6 / d.as_secs_f64().max(1e-9));
    table.row(vec![
        "read_trace (parse)".into(),
        format!("{:.3}", read_time.as_secs_f64()),
        rate(n_steps, read_time),
        rate(n_ex, read_time),
        mb(read_time),
    ]);
    table.row(vec![
        "replay link (open + answer all)".into(),
        format!("{:.3}", link_time.as_secs_f64()),
        rate(n_steps, link_time),
        rate(n_ex, link_time),
        mb(link_time),
    ]);
    table.row(vec![
        "learning run replayed (--speed max)".into(),
        format!("{:.3}", run_time.as_secs_f64()),
        rate(n_steps, run_time),
        rate(n_ex, run_time),
        "-".into(),
    ]);
    Ok(table)
}
