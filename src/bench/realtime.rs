//! Benchmark: the real-time loop on the virtual brick under a link model (`bluetooth` unless
//! told otherwise), on the wall clock (so the model's delays are really waited for): step period p50/p99, overruns,
//! observation time and slack. 400 steps (100 s); quick: 40 steps (10 s).
//!
//! `--dashboard-client reading|stalled` runs it with the live dashboard serving the run (and
//! recording, which the dashboard follows) and one event-stream client that reads everything,
//! or one that connects and never reads, to show the loop does not notice either.

use super::Table;
use nxt_learn::link::LinkSelector;
use nxt_learn::run::{self, Hooks, RunConfig, Speed, StatusMode, Watch};
use nxt_learn::sim::link_model::LinkModelKind;
use nxt_learn::stats::percentile;

/// The dashboard client connected during the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DashboardClient {
    /// No dashboard at all (the plain loop).
    None,
    /// The dashboard with one client reading its event stream.
    Reading,
    /// The dashboard with one client that connects and never reads.
    Stalled,
}

/// Run the realtime benchmark.
pub fn run(quick: bool, client: DashboardClient, link: LinkModelKind) -> anyhow::Result<Table> {
    let steps = if quick { 40 } else { 400 };
    let dir = tempfile::tempdir()?;
    let mut cfg = RunConfig::new("wander1", LinkSelector::Sim { world: None });
    cfg.steps = Some(steps);
    cfg.speed = Speed::Realtime;
    cfg.sim.link_model = link;
    cfg.run_dir = Some(dir.path().to_path_buf());
    cfg.status = StatusMode::Quiet;
    cfg.watch = Watch::Off;
    cfg.record = false;
    let dash = match client {
        DashboardClient::None => None,
        _ => {
            cfg.record = true;
            let tx = cfg.control_sender();
            let d = nxt_learn::dashboard::Dashboard::start(nxt_learn::dashboard::Options {
                run_dir: dir.path().to_path_buf(),
                addr: nxt_learn::dashboard::DEFAULT_ADDR.parse()?,
                controls: Some(tx),
                table: Default::default(),
            })?;
            let c = Client::connect(&d, client == DashboardClient::Reading)?;
            Some((d, c))
        }
    };
    // 400 steps are 100 s of wall time: show that something is happening.
    let bar = nxt_learn::progress::bar(steps, false, "steps");
    let hooks = Hooks {
        after_step: Some(Box::new(|_, _| {
            bar.inc(1);
            true
        })),
        ..Default::default()
    };
    let s = run::learn(cfg, hooks)?;
    bar.finish_and_clear();
    let received = dash.map(|(d, c)| {
        let n = c.finish();
        drop(d);
        n
    });
    let dev_p99 = period_deviation_p99(
        &nxt_learn::run::outputs::RunFiles(dir.path()).steps(),
        250.0,
    );
    let cp = checkpoint_cost(dir.path())?;
    let t = &s.timing;
    let mut table = Table::new(
        format!(
            "realtime loop: wander1 on the virtual brick, {link} link model ({}), wall clock, {steps} steps of 250 ms, dashboard client: {}",
            s.plan
                .as_ref()
                .map_or("plan unknown", |p| if p.pipelined {
                    "pipelined"
                } else {
                    "three round trips"
                }),
            match client {
                DashboardClient::None => "none (no dashboard)",
                DashboardClient::Reading => "one reading the event stream",
                DashboardClient::Stalled => "one that never reads",
            }
        ),
        &[
            "steps",
            "p99 |period-250| ms",
            "frames read",
            "period p50 ms",
            "period p99 ms",
            "period max ms",
            "overruns",
            "observe p50 ms",
            "observe p99 ms",
            "slack p50 ms",
            "slack min ms",
            "gap p50 ms",
            "gap p99 ms",
            "checkpoint p50 ms",
            "checkpoint p99 ms",
            "checkpoint bytes",
        ],
    );
    table.row(vec![
        t.steps.to_string(),
        dev_p99.map_or("-".into(), |d| format!("{d:.2}")),
        received.flatten().map_or("-".into(), |n| n.to_string()),
        format!("{:.2}", t.period.p50_ms),
        format!("{:.2}", t.period.p99_ms),
        format!("{:.2}", t.period.max_ms),
        t.overruns.to_string(),
        format!("{:.2}", t.observe.p50_ms),
        format!("{:.2}", t.observe.p99_ms),
        format!("{:.2}", t.slack_p50_ms),
        format!("{:.2}", t.slack_min_ms),
        format!("{:.1}", t.gap.p50_ms),
        format!("{:.1}", t.gap.p99_ms),
        format!("{:.3}", cp.p50_ms),
        format!("{:.3}", cp.p99_ms),
        cp.bytes.to_string(),
    ]);
    Ok(table)
}

/// What one checkpoint (written after every step by default) costs.
struct CheckpointCost {
    p50_ms: f64,
    p99_ms: f64,
    bytes: u64,
}

/// Time writing the run's own last checkpoint again, as the loop writes it after each step
/// (serialize, write a temporary file, rename over the old one), 200 times.
fn checkpoint_cost(run_dir: &std::path::Path) -> anyhow::Result<CheckpointCost> {
    use nxt_learn::run::checkpoint::Checkpoint;
    let cp: Checkpoint<serde_json::Value> = Checkpoint::load(run_dir)?;
    let mut ms: Vec<f64> = (0..200)
        .map(|_| {
            let t0 = std::time::Instant::now();
            cp.save(run_dir).map(|()| t0.elapsed().as_secs_f64() * 1e3)
        })
        .collect::<Result<_, _>>()?;
    ms.sort_by(f64::total_cmp);
    let bytes = std::fs::metadata(Checkpoint::<serde_json::Value>::path_in(run_dir))?.len();
    Ok(CheckpointCost {
        p50_ms: percentile(&ms, 50.0).unwrap_or(f64::NAN),
        p99_ms: percentile(&ms, 99.0).unwrap_or(f64::NAN),
        bytes,
    })
}

/// The 99th percentile of |period − nominal| over a run's `steps.csv` (ms).
fn period_deviation_p99(csv: &std::path::Path, nominal_ms: f64) -> Option<f64> {
    let (rows, _) = nxt_learn::run::outputs::read_steps(csv).ok()?;
    let mut devs: Vec<f64> = rows
        .iter()
        .map(|r| (r.period_ms - nominal_ms).abs())
        .collect();
    devs.sort_by(f64::total_cmp);
    percentile(&devs, 99.0)
}

/// One event-stream client of the dashboard, on its own thread.
struct Client {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: std::thread::JoinHandle<Option<u64>>,
}

impl Client {
    /// Connect to `/events`; a reading client counts the frames it gets, a stalled one only
    /// holds the connection open.
    fn connect(d: &nxt_learn::dashboard::Dashboard, read: bool) -> anyhow::Result<Client> {
        use std::io::{Read, Write};
        let mut s = std::net::TcpStream::connect(d.addr)?;
        write!(
            s,
            "GET /events?token={} HTTP/1.1\r\nHost: {}\r\nAccept: text/event-stream\r\n\r\n",
            d.token, d.addr
        )?;
        s.set_read_timeout(Some(std::time::Duration::from_millis(200)))?;
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            let mut frames = 0u64;
            let mut buf = vec![0u8; 64 << 10];
            while !flag.load(std::sync::atomic::Ordering::SeqCst) {
                if !read {
                    std::thread::sleep(std::time::Duration::from_millis(50));
                    continue;
                }
                match s.read(&mut buf) {
                    Ok(0) => break,
                    Ok(n) => frames += buf[..n].windows(5).filter(|w| w == b"data:").count() as u64,
                    Err(e)
                        if matches!(
                            e.kind(),
                            std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                        ) => {}
                    Err(_) => break,
                }
            }
            read.then_some(frames)
        });
        Ok(Client { stop, thread })
    }

    /// Stop and return the frames read (`None` for a stalled client).
    fn finish(self) -> Option<u64> {
        self.stop.store(true, std::sync::atomic::Ordering::SeqCst);
        self.thread.join().ok().flatten()
    }
}
