//! `nxt-learn virtual-brick`: serve the virtual brick on a pseudo-terminal so that any NXT
//! client (nxt-python's devfile backend, `nxt-learn --port bt:PATH`) can drive it without a
//! robot. Turns the options into a [`VirtualBrick`] and a [`pty::PtyServer`] and runs
//! [`pty::serve`] until SIGTERM/SIGINT or `--exit-after`. Unix only: on Windows there are no
//! pseudo-terminals, so `--pty` fails with a clear error (exit 2) before anything is opened.

#[cfg(unix)]
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
#[cfg(unix)]
use std::sync::atomic::AtomicBool;
#[cfg(unix)]
use std::sync::Arc;
use std::time::Duration;

#[cfg(unix)]
use anyhow::Context;

#[cfg(unix)]
use nxt_learn::robot::RobotConfig;
#[cfg(unix)]
use nxt_learn::sim::firmware::{SimOptions, VirtualBrick};
use nxt_learn::sim::link_model::{Fault, LinkModelKind};
#[cfg(unix)]
use nxt_learn::sim::pty;

/// Serve the virtual NXT brick on a pseudo-terminal, in real time, with Bluetooth framing.
///
/// Prints the pty's path (e.g. /dev/pts/3) on stdout, then answers direct and system commands
/// like a LEGO NXT with firmware 1.31 until killed. Example, with nxt-python:
///
///   nxt-learn virtual-brick --pty --link /tmp/nxt &
///   python -c 'import nxt.locator; b = nxt.locator.find(backends=["devfile"], filename="/tmp/nxt"); print(b.get_battery_level())'
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Serve on a pseudo-terminal (this or --usb is required).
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
    /// bluetooth (≈30–60 ms round trips, the realistic choice for a serial client); add an
    /// extra one-way delay with +MSms (bluetooth+40ms: 80 ms more per round trip).
    #[arg(long, default_value = "bluetooth", value_name = "MODEL")]
    pub latency: LinkModelKind,
    /// Seed for world noise and link jitter (same seed, same run).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub seed: u64,
    /// Inject a fault; repeatable. drop-reply@N, delay@N:MS, corrupt@N:BYTE (counted in
    /// telegrams received, from 1; reply-required ones only), disconnect@MS (ms after start,
    /// once), stall@MS (ms after start the wheels are held: powered motors, still tachos) or
    /// drop-back-to-back (replies produced while an earlier one is still going out are lost:
    /// pipelined clients fail, one-at-a-time clients do not notice).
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
    #[cfg(unix)]
    #[command(flatten)]
    pub usb: UsbArgs,
}

/// Serving on an emulated USB bus instead of a pty (see `sim::usb_bus`).
#[derive(Debug, clap::Args)]
#[cfg(unix)]
pub struct UsbArgs {
    /// Serve on an emulated USB bus (umockdev) and run CMD on it, e.g.
    /// `virtual-brick --usb --bricks 2 -- nxt-learn list`; exits with CMD's status.
    #[arg(long, conflicts_with = "pty")]
    pub usb: bool,
    /// How many virtual NXTs on the bus (seeds --seed, --seed+1, ...: distinct serials).
    #[arg(long, default_value_t = 1, value_name = "N", requires = "usb")]
    pub bricks: usize,
    /// A bus fault; repeatable: [bN:]unplug@MS[:BACK_MS], [bN:]unplug-after@N[:BACK_MS],
    /// [bN:]busy, [bN:]eacces, [bN:]stall@N (brick N, from 1; default the first).
    #[arg(long = "usb-fault", value_name = "F", requires = "usb")]
    pub usb_faults: Vec<nxt_learn::sim::usb_bus::UsbFault>,
    /// How long the ioctl handler holds an empty REAPURBNDELAY before EAGAIN (bounds
    /// libusb's busy polling; whole milliseconds, rounded up; 0 = answer at once).
    #[arg(long, default_value_t = 2.0, value_name = "MS", requires = "usb")]
    pub reap_wait_ms: f64,
    /// Write what happened on the bus (per-brick telegrams, motors, CPU) as JSON here.
    #[arg(long, value_name = "PATH", requires = "usb")]
    pub usb_report: Option<PathBuf>,
    /// The python3 with `gi` (GObject introspection) for the ioctl handler.
    #[arg(
        long,
        default_value = "/usr/bin/python3",
        value_name = "PATH",
        requires = "usb"
    )]
    pub python: PathBuf,
    /// The command to run on the bus (after `--`).
    #[arg(last = true, value_name = "CMD")]
    pub command: Vec<std::ffi::OsString>,
}

/// Run `nxt-learn virtual-brick` (Windows: no pseudo-terminals, so only the explanation).
#[cfg(not(unix))]
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let _ = args;
    anyhow::bail!(
        "virtual-brick --pty is Unix-only (Linux, macOS): Windows has no pseudo-terminals. \
         On Windows use the in-process virtual brick with --port sim, or run virtual-brick on a \
         Linux/macOS machine (or WSL)"
    )
}

/// Run `nxt-learn virtual-brick`.
#[cfg(unix)]
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if args.usb.usb {
        return run_usb(args);
    }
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
    let stop = Arc::new(AtomicBool::new(false));
    // A closed terminal (SIGHUP) too: the server removes its symlink on the way out.
    if let Some((sig, e)) = super::stop_on_signals(&stop).pop() {
        anyhow::bail!("cannot catch signal {sig}: {e}");
    }
    // Opened once the handlers are in place: a signal from then on removes the link.
    let mut server =
        pty::PtyServer::open(args.link.as_deref()).context("opening a pseudo-terminal")?;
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

/// `virtual-brick --usb`: N bricks on an emulated USB bus while the command runs.
#[cfg(unix)]
fn run_usb(args: Args) -> anyhow::Result<ExitCode> {
    use nxt_learn::sim::usb_bus;
    let robot = RobotConfig::load(&args.robot)
        .with_context(|| format!("loading the robot {:?}", args.robot))?;
    if !(args.usb.reap_wait_ms.is_finite() && (0.0..=1000.0).contains(&args.usb.reap_wait_ms)) {
        anyhow::bail!("--reap-wait-ms {} is not 0..1000", args.usb.reap_wait_ms);
    }
    let mut bricks = Vec::new();
    for i in 0..args.usb.bricks as u64 {
        let opts = SimOptions {
            world: args.world.clone(),
            robot: robot.clone(),
            seed: args.seed.wrapping_add(i),
            sleep_timeout_min: args.sleep_timeout,
            battery_mv: args.battery,
            i2c_nack_probability: args.i2c_nack,
        };
        bricks
            .push(VirtualBrick::new(opts).with_context(|| {
                format!("building the virtual brick in world {:?}", args.world)
            })?);
    }
    let stop = Arc::new(AtomicBool::new(false));
    // The bus's temporary directory and its command go away on any of them.
    if let Some((sig, e)) = super::stop_on_signals(&stop).pop() {
        anyhow::bail!("cannot catch signal {sig}: {e}");
    }
    let opts = usb_bus::UsbBusOptions {
        faults: args.usb.usb_faults,
        link_model: LinkModelKind::Usb,
        seed: args.seed,
        reap_wait: Duration::from_secs_f64(args.usb.reap_wait_ms / 1000.0),
        python: args.usb.python,
        report: args.usb.usb_report,
    };
    let report = usb_bus::run(bricks, &args.usb.command, &opts, &stop)?;
    tracing::info!(
        wall_s = report.wall_s,
        handler_cpu_s = report.handler_cpu_s,
        command_cpu_s = report.command_cpu_s,
        reaps = report.reaps,
        "emulated usb bus stopped"
    );
    // A command killed by a signal reads as 128 + signal in shells; 1 is all we know here.
    Ok(ExitCode::from(
        report.exit_code.map_or(1, |c| c.clamp(0, 255) as u8),
    ))
}
