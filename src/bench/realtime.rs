//! Benchmark: the real-time loop on the virtual brick under the `bluetooth` link model, on the
//! wall clock (so the model's delays are really waited for): step period p50/p99, overruns,
//! observation time and slack. 400 steps (100 s); quick: 40 steps (10 s).

use super::Table;
use crate::link::LinkSelector;
use crate::run::{self, Hooks, RunConfig, Speed, StatusMode, Watch};
use crate::sim::link_model::LinkModelKind;

/// Run the realtime benchmark.
pub fn run(quick: bool) -> anyhow::Result<Table> {
    let steps = if quick { 40 } else { 400 };
    let dir = tempfile::tempdir()?;
    let mut cfg = RunConfig::new("wander1", LinkSelector::Sim { world: None });
    cfg.steps = Some(steps);
    cfg.speed = Speed::Realtime;
    cfg.sim.link_model = LinkModelKind::Bluetooth;
    cfg.run_dir = Some(dir.path().to_path_buf());
    cfg.status = StatusMode::Quiet;
    cfg.watch = Watch::Off;
    cfg.record = false;
    let s = run::learn(cfg, Hooks::default())?;
    let t = &s.timing;
    let mut table = Table::new(
        format!(
            "realtime loop: wander1 on the virtual brick, bluetooth link model, wall clock, {steps} steps of 250 ms"
        ),
        &[
            "steps",
            "period p50 ms",
            "period p99 ms",
            "period max ms",
            "overruns",
            "observe p50 ms",
            "observe p99 ms",
            "slack p50 ms",
            "slack min ms",
        ],
    );
    table.row(vec![
        t.steps.to_string(),
        format!("{:.2}", t.period.p50_ms),
        format!("{:.2}", t.period.p99_ms),
        format!("{:.2}", t.period.max_ms),
        t.overruns.to_string(),
        format!("{:.2}", t.observe.p50_ms),
        format!("{:.2}", t.observe.p99_ms),
        format!("{:.2}", t.slack_p50_ms),
        format!("{:.2}", t.slack_min_ms),
    ]);
    Ok(table)
}
