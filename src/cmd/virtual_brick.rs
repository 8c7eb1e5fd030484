//! `nxt-learn virtual-brick`: serve the virtual brick on a pseudo-terminal so that any NXT
//! client (nxt-python's devfile backend, `nxt-learn --port bt:PATH`) can drive it without a
//! robot. Turns the options into a [`VirtualBrick`] and a [`pty::PtyServer`] and runs
//! [`pty::serve`] until SIGTERM/SIGINT or `--exit-after`.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;

use crate::robot::RobotConfig;
use crate::sim::firmware::{SimOptions, VirtualBrick};
use crate::sim::link_model::{Fault, LinkModelKind};
use crate::sim::pty;

/// Serve the virtual NXT brick on a pseudo-terminal, in real time, with Bluetooth framing.
///
/// Prints the pty's path (e.g. /dev/pts/3) on stdout, then answers direct and system commands
/// like a LEGO NXT with firmware 1.31 until killed. Example, with nxt-python:
///
///   nxt-learn virtual-brick --pty --link /tmp/nxt &
///   python -c 'import nxt.locator; b = nxt.locator.find(backends=["devfile"], filename="/tmp/nxt"); print(b.get_battery_level())'
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Serve on a pseudo-terminal (the only way of serving so far; required).
    #[arg(long)]
    pub pty: bool,
    /// Also make a symlink at PATH pointing to the pty (removed on exit).
    #[arg(long, value_name = "PATH")]
    pub link: Option<PathBuf>,
    /// World to simulate: a name from configs/worlds (scenario-a, scenario-b, scenario-c, open)
    /// or a path to a world TOML file.
    #[arg(long, default_value = "scenario-a", value_name = "W")]
    pub world: String,
    /// Robot description: a name from configs/ or a path.
    #[arg(long, default_value = "robot", value_name = "R")]
    pub robot: String,
    /// Transport timing to imitate: none (1 ms passes only), usb (≈1–3 ms round trips) or
    /// bluetooth (≈30–60 ms round trips, the realistic choice for a serial client).
    #[arg(long, default_value = "bluetooth", value_name = "MODEL")]
    pub latency: LinkModelKind,
    /// Seed for world noise and link jitter (same seed, same run).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub seed: u64,
    /// Inject a fault; repeatable. drop-reply@N, delay@N:MS, corrupt@N:BYTE (counted in
    /// telegrams received, from 1) or disconnect@MS (ms after start).
    #[arg(long = "fault", value_name = "F", value_parser = super::ranges::fault)]
    pub faults: Vec<Fault>,
    /// Minutes without KEEPALIVE before the brick powers off (0 = never; the LEGO menu offers
    /// 2, 5, 10, 30, 60).
    #[arg(long, default_value_t = 10, value_name = "MIN")]
    pub sleep_timeout: u8,
    /// Battery voltage at power-on, in mV.
    #[arg(long, default_value_t = 8400, value_name = "MV")]
    pub battery: u16,
    /// Probability (0..1) that an I²C transaction with the ultrasonic sensor is NACKed, to
    /// rehearse a flaky sensor cable (the client then sees status 0xDD).
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    pub i2c_nack: f64,
    /// Stop after this many seconds (0 … 2592000, i.e. 30 days; default: run until
    /// SIGTERM/SIGINT).
    #[arg(long, value_name = "SECONDS", value_parser = super::ranges::exit_after)]
    pub exit_after: Option<Duration>,
}

/// Run `nxt-learn virtual-brick`.
pub fn run(args: Args, _global: &crate::cli::Global) -> anyhow::Result<ExitCode> {
    if !args.pty {
        anyhow::bail!(
            "nothing to serve on: add --pty (e.g. `nxt-learn virtual-brick --pty --link /tmp/nxt`)"
        );
    }
    let exit_after = args.exit_after;
    let robot = RobotConfig::load(&args.robot)
        .with_context(|| format!("loading the robot {:?}", args.robot))?;
    let opts = SimOptions {
        world: args.world.clone(),
        robot,
        seed: args.seed,
        sleep_timeout_min: args.sleep_timeout,
        battery_mv: args.battery,
        i2c_nack_probability: args.i2c_nack,
    };
    let brick = VirtualBrick::new(opts)
        .with_context(|| format!("building the virtual brick in world {:?}", args.world))?;
    let mut server =
        pty::PtyServer::open(args.link.as_deref()).context("opening a pseudo-terminal")?;

    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("installing the SIGTERM/SIGINT handler")?;
    }
    let mut out = std::io::stdout().lock();
    writeln!(out, "{}", server.slave_path().display()).context("writing the pty path")?;
    out.flush().context("writing the pty path")?;
    drop(out);
    tracing::info!(
        pty = %server.slave_path().display(),
        link = ?server.link_path(),
        world = %args.world,
        latency = %args.latency,
        "virtual brick serving"
    );
    let serve = pty::ServeOptions {
        link_model: args.latency,
        faults: args.faults,
        seed: args.seed,
        exit_after,
    };
    let stats = pty::serve(&mut server, brick, &serve, &stop).context("serving the pty")?;
    tracing::info!(
        telegrams = stats.telegrams,
        replies = stats.replies,
        garbage_runs = stats.garbage_runs,
        "virtual brick stopped"
    );
    Ok(ExitCode::SUCCESS)
}
