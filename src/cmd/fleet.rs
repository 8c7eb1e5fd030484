//! `nxt-learn learn` with several bricks: `--port` repeated, `--ports all-usb`, `--share`;
//! `--resume FLEET_DIR` and `--port replay:FLEET_DIR`. Turns the flags into
//! [`nxt_learn::fleet`] calls and tells the person how each brick ended.

use std::process::ExitCode;

use anyhow::Context;

pub use super::fleet_args::{PortSet, ShareArg};
use super::learn::{run_config, Args};
use nxt_learn::fleet::{self, FleetOptions, FleetOutcome};
use nxt_learn::link::LinkSelector;
use nxt_learn::run::outputs::RunFiles;
use nxt_learn::run::ExitReason;

/// True when the command line asks for a fleet (or names a fleet directory).
pub fn is_fleet(args: &Args) -> bool {
    let f = &args.fleet;
    args.drive.link.port.len() > 1
        || f.ports.is_some()
        || f.share != ShareArg::None
        || !f.brick_faults.is_empty()
        || args.resume.as_deref().is_some_and(fleet::is_fleet_dir)
        || matches!(args.drive.link.port.first(), Some(LinkSelector::Replay { file }) if fleet::is_fleet_dir(file))
}

/// Run a fleet.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let cfg = run_config(&args);
    let outcome = if let Some(dir) = &args.resume {
        if !fleet::is_fleet_dir(dir) {
            anyhow::bail!(
                "{} is one run, not a fleet: --resume it without --ports, --share or --brick-fault",
                dir.display()
            );
        }
        if !args.drive.link.port.is_empty() || args.fleet.ports.is_some() {
            anyhow::bail!("--resume FLEET_DIR continues every brick on the port it used; leave out --port and --ports");
        }
        fleet::resume(dir, cfg, args.drive.out.dashboard)
            .with_context(|| format!("cannot resume {}", dir.display()))?
    } else if let Some(LinkSelector::Replay { file }) = args.drive.link.port.first() {
        if args.drive.link.port.len() > 1 || !fleet::is_fleet_dir(file) {
            anyhow::bail!(
                "replay:FILE replays one recording or one fleet directory, not a brick of a fleet"
            );
        }
        fleet::replay(file, cfg).with_context(|| format!("replaying {}", file.display()))?
    } else {
        let mut ports = args.drive.link.port.clone();
        if args.fleet.ports == Some(PortSet::AllUsb) {
            // A brick also named by --port is driven once.
            for p in all_usb()? {
                if !ports.contains(&p) {
                    ports.push(p);
                }
            }
        }
        let opts = FleetOptions {
            ports,
            share: args.fleet.share.into(),
            brick_faults: args.fleet.brick_faults.clone(),
            dashboard: args.drive.out.dashboard,
        };
        fleet::learn(cfg, &opts).context("learning with a fleet")?
    };
    Ok(report(&outcome, args.drive.out.json))
}

/// The `--port` of every accessible NXT on USB.
fn all_usb() -> anyhow::Result<Vec<LinkSelector>> {
    let bricks = nxt_learn::link::usb::list().context("cannot list the USB bricks")?;
    let ports: Vec<LinkSelector> = bricks
        .iter()
        .filter(|b| matches!(b.access, nxt_learn::link::usb::Access::Accessible))
        .filter_map(|b| b.selector().parse().ok())
        .collect();
    if ports.is_empty() {
        anyhow::bail!(
            "--ports all-usb found no NXT on USB it can open ({} seen); `nxt-learn list` says why",
            bricks.len()
        );
    }
    Ok(ports)
}

/// One line per brick, then what to do about those that did not complete.
fn report(o: &FleetOutcome, json: bool) -> ExitCode {
    let dir = o.dir.display();
    let mut failed = false;
    let mut resumable = false;
    for b in &o.bricks {
        let name = &b.brick.name;
        match &b.result {
            Ok(s) => {
                let (optimal, learned) = super::learn::policy_words(s);
                let how = match &s.exit {
                    ExitReason::Completed => String::new(),
                    ExitReason::Stopped | ExitReason::SaveAndStop => {
                        resumable = true;
                        format!("; stopped at step {}", s.steps)
                    }
                    other => {
                        failed = true;
                        resumable = true;
                        format!("; ended at step {}: {}", s.steps, exit_text(other))
                    }
                };
                if !json {
                    eprintln!(
                        "{name}: {} steps on {}: policy [{}]{optimal}{learned}; avg reward {:.3}; {} overruns{how}",
                        s.steps, s.port, s.policy_thesis, s.avg_reward, s.timing.overruns
                    );
                }
            }
            Err(e) => {
                failed = true;
                eprintln!("{name}: error: {}", nxt_learn::run::error_chain(e));
            }
        }
    }
    if json {
        if let Ok(text) = std::fs::read_to_string(RunFiles(&o.dir).summary()) {
            println!("{}", text.trim_end());
        }
    } else {
        eprintln!("fleet saved in {dir}");
    }
    if resumable {
        eprintln!(
            "the bricks that did not complete are saved; bring them back with: nxt-learn --resume {dir}"
        );
    }
    if failed {
        ExitCode::from(2)
    } else {
        ExitCode::SUCCESS
    }
}

fn exit_text(e: &ExitReason) -> String {
    match e {
        ExitReason::Completed => "completed".into(),
        ExitReason::Stopped => "stopped".into(),
        ExitReason::SaveAndStop => "saved and stopped".into(),
        ExitReason::LinkLost(w) => format!("link lost: {w}"),
        ExitReason::BrickFailed(w) => format!("the brick failed: {w}"),
        ExitReason::BatteryLow(w) => format!("battery low: {w}; charge it before resuming"),
        ExitReason::Stuck(w) => format!("robot stuck: {w}; free it before resuming"),
        ExitReason::OutputFailed(w) => format!("cannot write its files: {w}"),
    }
}
