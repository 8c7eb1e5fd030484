//! `nxt-learn sim`: tools for the virtual brick's worlds — print an arena's summary
//! (`sim show`) and draw an arena with a recorded trajectory to SVG (`sim render`).
//!
//! The work is in [`nxt_learn::sim::world`] and [`nxt_learn::sim::render`]; this module only turns
//! the options into calls and adds context to errors.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use serde::Serialize;

use nxt_learn::robot::RobotConfig;
use nxt_learn::sim::render;
use nxt_learn::sim::world::{Arena, World};

/// Options of `nxt-learn sim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to do with a world.
    #[command(subcommand)]
    pub command: SimCommand,
}

/// The `sim` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum SimCommand {
    /// Draw a world and, optionally, the path a run took in it, to SVG.
    ///
    ///   nxt-learn sim render --world scenario-c --trace runs/7/trace.jsonl --out path.svg
    ///
    /// The path comes from the `pose` of each step in the trace, which only the virtual brick
    /// records; poses where a bumper was pressed are highlighted.
    Render(RenderArgs),
    /// Print a world's size, walls, obstacles and start pose.
    Show(ShowArgs),
}

/// Options of `nxt-learn sim render`.
#[derive(Debug, clap::Args)]
pub struct RenderArgs {
    /// World name (scenario-a, scenario-b, scenario-c, open) or a TOML path. Default: the
    /// world named in the trace header (`--port sim:WORLD`), else scenario-a.
    #[arg(long, value_name = "WORLD")]
    pub world: Option<String>,
    /// A trace.jsonl recorded on the virtual brick; without it only the arena is drawn.
    #[arg(long, value_name = "FILE")]
    pub trace: Option<PathBuf>,
    /// Where to write the SVG. Default: WORLD.svg, or next to the trace as TRACE.svg.
    #[arg(long, value_name = "FILE.svg")]
    pub out: Option<PathBuf>,
    /// Draw only the last N poses (e.g. the learned policy at the end of a long run).
    #[arg(long, value_name = "N")]
    pub last: Option<usize>,
}

/// Options of `nxt-learn sim show`.
#[derive(Debug, clap::Args)]
pub struct ShowArgs {
    /// World name (scenario-a, scenario-b, scenario-c, open) or a TOML path.
    #[arg(long, value_name = "WORLD", default_value = "scenario-a")]
    pub world: String,
    /// Robot config name or path (checks that it fits at the start pose).
    #[arg(long, value_name = "ROBOT", default_value = "robot")]
    pub robot: String,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Run `nxt-learn sim`.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        SimCommand::Render(a) => render_cmd(a),
        SimCommand::Show(a) => show(a),
    }
}

fn render_cmd(args: RenderArgs) -> anyhow::Result<ExitCode> {
    let (mut track, info) = match &args.trace {
        Some(path) => render::read_track(path)
            .with_context(|| format!("cannot use {} as a trajectory", path.display()))?,
        None => (Vec::new(), render::TrackInfo::default()),
    };
    let world = args
        .world
        .clone()
        .or(info.world.clone())
        .unwrap_or_else(|| "scenario-a".to_string());
    let arena = load_arena(&world)?;
    if let Some(path) = &args.trace {
        if track.is_empty() {
            tracing::warn!(
                "{} has no poses ({} steps without one): was it recorded on a real robot? drawing the arena only",
                path.display(),
                info.steps_without_pose
            );
        }
    }
    if let Some(n) = args.last {
        let skip = track.len().saturating_sub(n);
        track.drain(..skip);
    }
    let out = args.out.clone().unwrap_or_else(|| match &args.trace {
        Some(t) => t.with_extension("svg"),
        None => PathBuf::from(format!("{}.svg", arena.name)),
    });
    render::render_track_svg(&arena, &track, &out)
        .with_context(|| format!("cannot draw world {world:?}"))?;
    outln!(
        "wrote {} ({} poses, {} with a bumper pressed)",
        out.display(),
        track.len(),
        track.iter().filter(|t| t.contact).count()
    )?;
    Ok(ExitCode::SUCCESS)
}

fn load_arena(world: &str) -> anyhow::Result<Arena> {
    // A name that is not found already lists the known worlds.
    Arena::load(world).with_context(|| format!("cannot load world {world:?}"))
}

/// The summary `sim show --json` prints.
#[derive(Serialize)]
struct Summary<'a> {
    arena: &'a Arena,
    width_cm: f64,
    height_cm: f64,
    free_area_cm2: f64,
    wall_segments: usize,
    start_sonar_cm: Option<f64>,
    robot_fits_at_start: bool,
}

fn show(args: ShowArgs) -> anyhow::Result<ExitCode> {
    let robot = RobotConfig::load(&args.robot)
        .with_context(|| format!("cannot load robot config {:?}", args.robot))?;
    // The same checks as `learn --port sim:WORLD` (World::load: the file, then the robot's
    // body at the start pose), so `show` never passes a world a run refuses.
    let world = World::load(&args.world, robot, 0)
        .with_context(|| format!("cannot load world {:?}", args.world))?;
    let arena = world.arena().clone();
    let (lo, hi) = arena.bounds();
    let summary = Summary {
        arena: &arena,
        width_cm: hi[0] - lo[0],
        height_cm: hi[1] - lo[1],
        free_area_cm2: arena.free_area_cm2(),
        wall_segments: arena.segments().len(),
        start_sonar_cm: world.sonar_true_cm(),
        robot_fits_at_start: !world.body_overlaps_wall(),
    };
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&summary)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    outln!("{}: {}", arena.name, arena.description)?;
    outln!(
        "  size        {:.0} x {:.0} cm, free floor {:.2} m²",
        summary.width_cm,
        summary.height_cm,
        summary.free_area_cm2 / 10_000.0
    )?;
    outln!(
        "  boundary    {} corners, {} wall segments in all",
        arena.boundary.len(),
        summary.wall_segments
    )?;
    for o in &arena.obstacles {
        outln!("  obstacle    {} ({} corners)", o.name, o.points.len())?;
    }
    for w in &arena.walls {
        outln!("  wall        {} ({} points)", w.name, w.points.len())?;
    }
    let s = arena.start;
    outln!(
        "  start       ({:.1}, {:.1}) cm facing {:.0}°{}",
        s.x_cm,
        s.y_cm,
        s.heading_rad.to_degrees(),
        if summary.robot_fits_at_start {
            ""
        } else {
            " — the robot does not fit here!"
        }
    )?;
    match summary.start_sonar_cm {
        Some(d) => outln!("  sonar       {d:.1} cm to the wall ahead at the start")?,
        None => outln!("  sonar       no echo at the start (255)")?,
    }
    Ok(ExitCode::SUCCESS)
}
