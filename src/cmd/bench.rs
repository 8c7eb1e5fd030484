//! `nxt-learn bench`: measure speed and memory and print a table (never asserted in tests).

use std::process::ExitCode;

/// Which measurement to run.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Which {
    /// Observation wall time and round trips per link model (batched vs one sensor at a time).
    Observe,
    /// Offline sweep throughput over the 36-cell thesis grid.
    Sweep,
    /// Replay throughput of a long recording.
    Replay,
    /// The real-time loop on the virtual brick under a link model (bluetooth by default).
    Realtime,
    /// Steps per second of wander-1/2/3 on the virtual brick at --speed max, in-process and
    /// through the CLI.
    Sim,
    /// How well each agent learns: success rate, steps to learn and greedy reward over many
    /// seeds (not part of `all`: it takes minutes).
    Learning,
    /// All of the above but `learning`.
    All,
}

/// Options of `nxt-learn bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// What to measure.
    #[arg(value_enum, default_value = "all")]
    pub which: Which,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Make the run shorter (for a quick look; numbers are noisier).
    #[arg(long)]
    pub quick: bool,
    /// sim only: run every case this many times, the rounds interleaved, and print the median
    /// with the slowest and fastest round (the host's speed wanders; one round can mislead).
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=100))]
    pub repeat: u32,
    /// realtime only: serve the live dashboard during the run with one client that reads its
    /// event stream, or one that connects and never reads.
    #[arg(long, value_enum, default_value = "none", value_name = "CLIENT")]
    pub dashboard_client: crate::bench::realtime::DashboardClient,
    /// realtime only: the virtual brick's link model (none, usb, bluetooth; optionally with an
    /// extra one-way delay, e.g. bluetooth+20ms). The observation plan is the automatic one.
    #[arg(long, default_value = "bluetooth", value_name = "MODEL")]
    pub link_model: nxt_learn::sim::link_model::LinkModelKind,
    /// learning: the tasks, each optionally in a world and for a step count,
    /// TASK[:WORLD][@STEPS], comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "CASES",
        default_value = "wander1:scenario-a,wander2:scenario-b,wander2:scenario-a"
    )]
    pub tasks: Vec<nxt_learn::study::Case>,
    /// learning: the virtual brick's link models, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "MODELS",
        default_value = "bluetooth,none"
    )]
    pub links: Vec<nxt_learn::sim::link_model::LinkModelKind>,
    /// learning: the agents, comma-separated: thesis, planning (thesis with Dyna-Q's
    /// planning = 10), model-based; each may set more [learning] keys after a colon, joined by
    /// `+`: model-based:bonus=2, model-based:bonus=0+known=5 (R-max).
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "AGENTS",
        default_value = "thesis,planning,model-based"
    )]
    pub agents: Vec<String>,
    /// learning: fleet sizes, comma-separated: 1 is one brick alone; N > 1 runs each row as N
    /// virtual bricks learning at once into one shared agent (`--share experience`), each for
    /// the row's steps, and counts its steps to learn per brick (the shared agent's updates
    /// over N).
    #[arg(
        long,
        value_delimiter = ',',
        value_name = "SIZES",
        default_value = "1",
        value_parser = clap::value_parser!(u8).range(1..=16)
    )]
    pub bricks: Vec<u8>,
    /// learning: the seeds, as A-B or a comma-separated list.
    #[arg(long, value_name = "SEEDS", default_value = "1-50", value_parser = seeds)]
    pub seeds: Seeds,
    /// learning: steps per learning run where a task does not say (default: the task's).
    #[arg(long, value_name = "N", value_parser = super::ranges::steps())]
    pub steps: Option<u64>,
    /// learning: steps of each greedy evaluation of a learned policy (0: no greedy reward,
    /// only success and steps to learn).
    #[arg(long, value_name = "N", default_value_t = 1000)]
    pub eval_steps: u64,
    /// learning: greedy episodes each policy's reward is the mean of, each from its own seed
    /// (1000001, 1000002, …). A policy that now and then ends at a wall scores by luck over a
    /// few; the best of many searched policies, by the luck of its few.
    #[arg(long, value_name = "N", default_value_t = nxt_learn::study::EVAL_EPISODES as u16,
          value_parser = clap::value_parser!(u16).range(1..=1000))]
    pub eval_episodes: u16,
    /// learning: the observation plan of every run (auto, on, off), as `--pipeline` of a run.
    #[arg(long, value_enum, default_value = "auto", value_name = "MODE")]
    pub pipeline: nxt_learn::pipeline::PipelineMode,
    /// learning: keep every learning run's directory under DIR (default: none is kept).
    #[arg(long, value_name = "DIR")]
    pub keep_runs: Option<std::path::PathBuf>,
}

/// The seeds `--seeds` names.
#[derive(Debug, Clone)]
pub struct Seeds(pub Vec<u64>);

/// `--seeds`: `1-50` or `1,4,9`.
fn seeds(s: &str) -> Result<Seeds, String> {
    let bad = || format!("bad seeds {s:?}: expected A-B (e.g. 1-50) or a list (1,4,9)");
    if let Some((a, b)) = s.split_once('-') {
        let (a, b): (u64, u64) = (
            a.trim().parse().map_err(|_| bad())?,
            b.trim().parse().map_err(|_| bad())?,
        );
        if a > b || b - a >= 100_000 {
            return Err(bad());
        }
        return Ok(Seeds((a..=b).collect()));
    }
    s.split(',')
        .map(|x| x.trim().parse().map_err(|_| bad()))
        .collect::<Result<_, _>>()
        .map(Seeds)
}

/// Run the chosen benchmarks and print their tables.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    use crate::bench;
    let all = matches!(args.which, Which::All);
    let mut tables = Vec::new();
    if all || matches!(args.which, Which::Observe) {
        tables.push(bench::observe::run(args.quick)?);
        tables.push(bench::observe::gap_table(args.quick)?);
    }
    if all || matches!(args.which, Which::Sweep) {
        tables.push(bench::sweep::run(args.quick)?);
    }
    if all || matches!(args.which, Which::Replay) {
        tables.push(bench::replay::run(args.quick)?);
    }
    if all || matches!(args.which, Which::Sim) {
        tables.push(bench::sim::run(args.quick, args.repeat)?);
    }
    if all || matches!(args.which, Which::Realtime) {
        tables.push(bench::realtime::run(
            args.quick,
            args.dashboard_client,
            args.link_model,
        )?);
    }
    if matches!(args.which, Which::Learning) {
        return learning(&args);
    }
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&tables)?)?;
    } else {
        for t in &tables {
            outln!("{t}")?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `nxt-learn bench learning`.
fn learning(args: &Args) -> anyhow::Result<ExitCode> {
    use crate::bench::learning;
    use nxt_learn::study::{self, AgentSpec, Spec};
    let agents = args
        .agents
        .iter()
        .map(|a| {
            a.replace('+', ",")
                .parse::<AgentSpec>()
                .map_err(anyhow::Error::msg)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let quick = args.quick;
    let spec = Spec {
        cases: args.tasks.clone(),
        links: args.links.clone(),
        agents,
        bricks: args.bricks.iter().map(|b| usize::from(*b)).collect(),
        seeds: if quick {
            args.seeds.0.iter().copied().take(2).collect()
        } else {
            args.seeds.0.clone()
        },
        steps: args.steps.or(quick.then_some(300)),
        eval_steps: if quick { 100 } else { args.eval_steps },
        eval_episodes: if quick {
            3
        } else {
            usize::from(args.eval_episodes)
        },
        keep: args.keep_runs.clone(),
        pipeline: args.pipeline,
    };
    let rows = study::run(&spec)?;
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&rows)?)?;
    } else {
        outln!("{}", learning::table(&rows, &spec))?;
        if let Some(t) = learning::paired_table(&rows) {
            outln!("{t}")?;
        }
    }
    Ok(ExitCode::SUCCESS)
}
