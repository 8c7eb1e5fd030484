//! `nxt_learn._core`: nxt-learn's run loop, driven one step at a time from Python.
//!
//! A [`Run`] is one run of the library's loop ([`nxt_learn::run::learn_observed`]) on a
//! thread of its own, with an agent outside the loop ([`Hooks::choose`]): at every step's
//! boundary the loop hands the state to Python and waits for the action. Everything else is
//! the loop's: the schedule, the observation plan, recording, checkpoints, health checks, and
//! the motors off on every way out. The Gymnasium environment around it is Python
//! (`nxt_learn/env.py`).
//!
//! While Python waits for a step it releases the GIL and checks for signals every few
//! milliseconds, so Ctrl-C raises `KeyboardInterrupt` in Python; the environment then closes
//! the run, which stops at its next boundary with the motors off.

// pyo3's macros expand to unsafe calls inside unsafe fns and to `PyErr` conversions of a
// `PyErr`, which the workspace's lints flag in code that is not ours.
#![allow(unsafe_op_in_unsafe_fn, clippy::useless_conversion)]

use std::path::PathBuf;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::Mutex;
use std::thread::JoinHandle;
use std::time::Duration;

use nxt_learn::brick::Observation;
use nxt_learn::link::LinkSelector;
use nxt_learn::run::{
    self, with_causes, Choice, ExitReason, Hooks, ObserverError, RunConfig, RunError, RunEvent,
    RunObserver, RunSummary, RunView, Speed, Watch,
};
use nxt_learn::task::Task;
use pyo3::exceptions::{PyConnectionError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// How often a wait for the run checks for Python's signals.
const SIGNAL_POLL: Duration = Duration::from_millis(20);

/// What the run's thread tells Python.
enum Msg {
    /// A step closed.
    Step(Box<StepInfo>),
    /// The loop waits for the next action.
    Choose(Choice),
}

/// The parts of a closed step Python sees.
struct StepInfo {
    step: u64,
    state: usize,
    action: usize,
    next_state: usize,
    reward: f64,
    obs: Observation,
    left_delta: i32,
    right_delta: i32,
    period: Duration,
    gap: Option<Duration>,
    overran: bool,
    pose: Option<[f64; 3]>,
    battery_mv: Option<u16>,
    config_version: u32,
}

/// Passes every closed step to Python.
struct StepsToPython {
    tx: Sender<Msg>,
    overruns: u64,
}

impl RunObserver for StepsToPython {
    fn on_event(&mut self, ev: &RunEvent, _run: RunView<'_>) -> Result<(), ObserverError> {
        if let RunEvent::Step(r) = ev {
            let overran = r.overruns > self.overruns;
            self.overruns = r.overruns;
            let info = StepInfo {
                step: r.step,
                state: r.state,
                action: r.action,
                next_state: r.next_state,
                reward: r.reward,
                obs: r.obs,
                left_delta: r.left_delta,
                right_delta: r.right_delta,
                period: r.period,
                gap: r.gap,
                overran,
                pose: r.pose,
                battery_mv: r.battery_mv,
                config_version: r.config_version,
            };
            // Python gone (the environment was dropped): the chooser stops the run.
            let _ = self.tx.send(Msg::Step(Box::new(info)));
        }
        Ok(())
    }
}

/// How a run's error reaches Python: the message the CLI prints (the whole chain), as the
/// exception a Python caller expects for it.
fn run_error(e: &RunError) -> PyErr {
    let msg = with_causes(e);
    let inner = match e {
        RunError::Kept { cause, .. } => cause,
        other => other,
    };
    match inner {
        RunError::Task(_)
        | RunError::Robot(_)
        | RunError::EditedConfig { .. }
        | RunError::Usage(_) => PyValueError::new_err(msg),
        RunError::Open { .. } | RunError::Brick(_) => PyConnectionError::new_err(msg),
        _ => PyRuntimeError::new_err(msg),
    }
}

/// A run that ended before its total: the exception for why, or `None` when Python stopped
/// it.
fn exit_error(s: &RunSummary) -> Option<PyErr> {
    let dir = s.run_dir.display();
    match &s.exit {
        ExitReason::Completed | ExitReason::Stopped => None,
        ExitReason::LinkLost(why) => Some(PyConnectionError::new_err(format!(
            "{why}; the motors are off and the run is saved in {dir}"
        ))),
        ExitReason::BrickFailed(why) => Some(PyConnectionError::new_err(format!(
            "{why}; the run is saved in {dir}"
        ))),
        other => Some(PyRuntimeError::new_err(format!(
            "the run stopped: {other}; it is saved in {dir}"
        ))),
    }
}

fn secs(d: Duration) -> f64 {
    d.as_secs_f64()
}

/// One run of nxt-learn's loop with the actions chosen in Python.
#[pyclass(module = "nxt_learn._core")]
struct Run {
    /// The next action; dropping it stops the run at its next boundary.
    actions: Option<Sender<Option<usize>>>,
    /// Behind a mutex only so that a wait can release the GIL while it holds it.
    events: Mutex<Receiver<Msg>>,
    thread: Option<JoinHandle<Result<RunSummary, RunError>>>,
    summary: Option<RunSummary>,
    /// The choice the run started with, until Python takes it.
    first: Option<Choice>,
    run_dir: PathBuf,
    dashboard: Option<nxt_learn::dashboard::Dashboard>,
}

/// The wait for each reply, in seconds, in the range the CLI's `--timeout` takes.
fn reply_timeout(seconds: f64) -> PyResult<std::time::Duration> {
    let (lo, hi) = nxt_learn::link::TIMEOUT_RANGE;
    std::time::Duration::try_from_secs_f64(seconds)
        .ok()
        .filter(|t| (lo..=hi).contains(t))
        .ok_or_else(|| {
            PyValueError::new_err(format!(
                "timeout {seconds} s: expected {} to {} seconds, as --timeout",
                lo.as_secs_f64(),
                hi.as_secs_f64()
            ))
        })
}

#[pymethods]
impl Run {
    /// Start a run and wait until it asks for its first action. Returns the first choice
    /// (a dict: step, state, bumpers, sonar_cm, battery_mv, pose).
    #[new]
    #[pyo3(signature = (task, port, steps, seed, run_dir=None, link_model=None, config=None, dashboard=None, pipeline=None, timeout=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        task: String,
        port: &str,
        steps: u64,
        seed: u64,
        run_dir: Option<PathBuf>,
        link_model: Option<&str>,
        config: Option<PathBuf>,
        dashboard: Option<&str>,
        pipeline: Option<&str>,
        timeout: Option<f64>,
    ) -> PyResult<Self> {
        let port = selector(port)?;
        let mut cfg = RunConfig::new(task, port.clone());
        cfg.config = config;
        if steps == 0 {
            return Err(PyValueError::new_err("steps must be at least 1"));
        }
        cfg.steps = Some(steps);
        cfg.seed = seed;
        // The CLI's defaults: a checkpoint at the link's pace, virtual time on the sim.
        cfg.checkpoint_by_link = true;
        cfg.speed = if virtual_time(&port) {
            Speed::Max
        } else {
            Speed::Realtime
        };
        cfg.watch = Watch::Poll;
        if let Some(m) = link_model {
            cfg.sim.link_model = m.parse().map_err(PyValueError::new_err)?;
        }
        if let Some(t) = timeout {
            cfg.timeout = reply_timeout(t)?;
        }
        if let Some(p) = pipeline {
            use nxt_learn::pipeline::PipelineMode;
            cfg.pipeline = match p {
                "auto" => PipelineMode::Auto,
                "on" => PipelineMode::On,
                "off" => PipelineMode::Off,
                _ => {
                    return Err(PyValueError::new_err(format!(
                        "pipeline {p:?}: expected auto, on or off"
                    )))
                }
            };
        }
        // Fixed now (not by the loop) so the dashboard can follow it and Python can name it.
        let run_dir = match run_dir {
            Some(d) => d,
            None => {
                let t = match &cfg.config {
                    Some(p) => Task::load(&p.to_string_lossy()),
                    None => Task::load(&cfg.task),
                }
                .map_err(|e| {
                    PyValueError::new_err(format!("cannot load task {}: {e}", cfg.task))
                })?;
                run::outputs::RunDir::default_path(t.name())
            }
        };
        cfg.run_dir = Some(run_dir.clone());
        let dashboard = match dashboard {
            Some(addr) => {
                let addr: std::net::SocketAddr = addr.parse().map_err(|e| {
                    PyValueError::new_err(format!("dashboard address {addr:?}: {e}"))
                })?;
                let tx = cfg.control_sender();
                let d = nxt_learn::dashboard::Dashboard::start(nxt_learn::dashboard::Options {
                    run_dir: run_dir.clone(),
                    addr,
                    controls: Some(tx),
                    table: Default::default(),
                })
                .map_err(|e| PyRuntimeError::new_err(with_causes(&e)))?;
                Some(d)
            }
            None => None,
        };
        let (act_tx, act_rx) = mpsc::channel::<Option<usize>>();
        let (ev_tx, ev_rx) = mpsc::channel::<Msg>();
        let choices = ev_tx.clone();
        let thread = std::thread::Builder::new()
            .name("nxt-learn-run".into())
            .spawn(move || {
                let hooks = Hooks {
                    choose: Some(Box::new(move |c: &Choice| {
                        choices.send(Msg::Choose(c.clone())).ok()?;
                        // A closed environment (sender dropped) stops the run.
                        act_rx.recv().ok().flatten()
                    })),
                    ..Default::default()
                };
                let steps = StepsToPython {
                    tx: ev_tx,
                    overruns: 0,
                };
                run::learn_observed(cfg, hooks, vec![Box::new(steps)])
            })
            .map_err(|e| PyRuntimeError::new_err(format!("cannot start the run: {e}")))?;
        let mut run = Run {
            actions: Some(act_tx),
            events: Mutex::new(ev_rx),
            thread: Some(thread),
            summary: None,
            first: None,
            run_dir,
            dashboard,
        };
        // Nothing before the first choice is a step: an end here is an error (or a stop).
        match run.wait(py)? {
            (_, Some(c)) => Ok(run.with_first(c)),
            (_, None) => {
                let err = run
                    .summary
                    .as_ref()
                    .and_then(exit_error)
                    .unwrap_or_else(|| {
                        PyRuntimeError::new_err("the run ended before its first step")
                    });
                Err(err)
            }
        }
    }

    /// Take `action` for the next step and wait for its end. Returns `(step, choice)`: the
    /// closed step (a dict) and the next choice (a dict), or `None` once the run is over
    /// (its total reached).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: usize,
    ) -> PyResult<(Bound<'py, PyDict>, Option<Bound<'py, PyDict>>)> {
        let Some(tx) = self.actions.as_ref() else {
            return Err(PyRuntimeError::new_err(
                "the run is over: reset() starts another",
            ));
        };
        if tx.send(Some(action)).is_err() {
            self.actions = None;
        }
        let (step, choice) = self.wait(py)?;
        let Some(step) = step else {
            return Err(self
                .summary
                .as_ref()
                .and_then(exit_error)
                .unwrap_or_else(|| PyRuntimeError::new_err("the run stopped before the step")));
        };
        if choice.is_none() {
            if let Some(e) = self.summary.as_ref().and_then(exit_error) {
                return Err(e);
            }
        }
        let step = step_dict(py, &step)?;
        let choice = choice.map(|c| choice_dict(py, &c)).transpose()?;
        Ok((step, choice))
    }

    /// Stop the run (motors off, outputs saved) and wait for it. Returns the summary as a
    /// dict (as `summary.json` holds it), or `None` when it had already been collected.
    fn close(&mut self, py: Python<'_>) -> PyResult<Option<PyObject>> {
        self.actions = None;
        if self.thread.is_some() {
            // Drain until the thread is done; its steps after the stop are not Python's.
            while self.thread.is_some() {
                let _ = self.wait(py)?;
            }
        }
        if let Some(d) = self.dashboard.take() {
            py.allow_threads(|| {
                d.finish();
            });
        }
        match self.summary.take() {
            Some(s) => {
                let json = serde_json::to_string(&s)
                    .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
                let loads = py.import_bound("json")?.getattr("loads")?;
                Ok(Some(loads.call1((json,))?.unbind()))
            }
            None => Ok(None),
        }
    }

    /// The first choice (a dict like `step`'s second), once.
    fn first<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.first.take().map(|c| choice_dict(py, &c)).transpose()
    }

    /// The run directory.
    #[getter]
    fn run_dir(&self) -> PathBuf {
        self.run_dir.clone()
    }

    /// The live dashboard's address (with its token), when one is served.
    #[getter]
    fn dashboard_url(&self) -> Option<String> {
        self.dashboard.as_ref().map(|d| d.url())
    }
}

impl Run {
    fn with_first(mut self, c: Choice) -> Self {
        self.first = Some(c);
        self
    }

    /// Wait, with the GIL released, for the next step's end: the closed step (if one closed)
    /// and the next choice (`None` when the run ended; its summary is then kept).
    fn wait(&mut self, py: Python<'_>) -> PyResult<(Option<Box<StepInfo>>, Option<Choice>)> {
        let mut step = None;
        loop {
            let events = &self.events;
            let got = py.allow_threads(|| {
                // Only this object waits on it: a poisoned lock held no broken state.
                let rx = events.lock().unwrap_or_else(|e| e.into_inner());
                rx.recv_timeout(SIGNAL_POLL)
            });
            match got {
                Ok(Msg::Step(s)) => step = Some(s),
                Ok(Msg::Choose(c)) => return Ok((step, Some(c))),
                Err(RecvTimeoutError::Timeout) => {
                    if let Err(e) = py.check_signals() {
                        // Ctrl-C: the run stops at its next boundary, the motors off.
                        self.actions = None;
                        return Err(e);
                    }
                }
                Err(RecvTimeoutError::Disconnected) => {
                    let joined = self.thread.take().map(|t| py.allow_threads(|| t.join()));
                    return match joined {
                        None => Ok((step, None)),
                        Some(Err(_)) => Err(PyRuntimeError::new_err(
                            "the run's thread panicked (the motors were commanded off)",
                        )),
                        Some(Ok(Err(e))) => Err(run_error(&e)),
                        Some(Ok(Ok(s))) => {
                            self.summary = Some(s);
                            Ok((step, None))
                        }
                    };
                }
            }
        }
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        // Garbage-collected without close(): stop the run and wait, so the motors are off
        // and the outputs written before the object is gone.
        self.actions = None;
        if let Some(t) = self.thread.take() {
            let rx = self.events.get_mut().unwrap_or_else(|e| e.into_inner());
            while rx.recv().is_ok() {}
            let _ = t.join();
        }
    }
}

fn selector(port: &str) -> PyResult<LinkSelector> {
    port.parse()
        .map_err(|e: nxt_learn::link::selector::SelectorError| PyValueError::new_err(e.to_string()))
}

/// Asked of the port's connector, not of its name: whether nothing behind it runs in real
/// time (the virtual brick, a replay), so a run on it goes on a virtual clock.
fn virtual_time(port: &LinkSelector) -> bool {
    let opts = nxt_learn::link::OpenOptions::new(nxt_learn::clock::VirtualClock::shared());
    nxt_learn::link::connector(port, &opts).supports_virtual_time()
}

/// Whether a run on `port` goes on a virtual clock (the virtual brick in process, a
/// replay): then a seeded episode repeats exactly. False for a robot or a virtual brick
/// behind a serial port, which run in real time. A port that does not parse raises
/// `ValueError`.
#[pyfunction]
fn runs_on_virtual_time(port: &str) -> PyResult<bool> {
    Ok(virtual_time(&selector(port)?))
}

fn obs_into(d: &Bound<'_, PyDict>, o: &Observation) -> PyResult<()> {
    d.set_item("bumpers", (o.left_bumper, o.right_bumper))?;
    d.set_item("sonar_cm", o.sonar_cm)?;
    Ok(())
}

fn choice_dict<'py>(py: Python<'py>, c: &Choice) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new_bound(py);
    d.set_item("step", c.step)?;
    d.set_item("state", c.state)?;
    if let Some(o) = &c.obs {
        obs_into(&d, o)?;
    }
    d.set_item("battery_mv", c.battery_mv)?;
    d.set_item("pose", c.pose.map(|p| (p[0], p[1], p[2])))?;
    Ok(d)
}

fn step_dict<'py>(py: Python<'py>, s: &StepInfo) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new_bound(py);
    d.set_item("step", s.step)?;
    d.set_item("state", s.state)?;
    d.set_item("action", s.action)?;
    d.set_item("next_state", s.next_state)?;
    d.set_item("reward", s.reward)?;
    obs_into(&d, &s.obs)?;
    d.set_item("tacho_delta", (s.left_delta, s.right_delta))?;
    d.set_item("period", secs(s.period))?;
    d.set_item("gap", s.gap.map(secs))?;
    d.set_item("overran", s.overran)?;
    d.set_item("pose", s.pose.map(|p| (p[0], p[1], p[2])))?;
    d.set_item("battery_mv", s.battery_mv)?;
    d.set_item("config_version", s.config_version)?;
    Ok(d)
}

/// The task's spaces and names: a dict (name, n_states, n_actions, states, actions,
/// step_ms, default_steps, alpha, gamma, epsilon). A task that does not load raises
/// `ValueError` with the CLI's message.
#[pyfunction]
#[pyo3(signature = (task, config=None))]
fn task_info<'py>(
    py: Python<'py>,
    task: &str,
    config: Option<PathBuf>,
) -> PyResult<Bound<'py, PyDict>> {
    let t = load(task, config.as_deref())?;
    let d = PyDict::new_bound(py);
    d.set_item("name", t.name())?;
    d.set_item("n_states", t.n_states())?;
    d.set_item("n_actions", t.n_actions())?;
    d.set_item("states", t.state_names())?;
    d.set_item("actions", t.action_names())?;
    d.set_item("step_ms", t.step_ms())?;
    d.set_item("default_steps", t.default_steps())?;
    d.set_item("uses_sonar", t.uses_sonar())?;
    Ok(d)
}

/// Whether `policy` (0-based action per state) is one of the task's optimal policies;
/// `None` when the task names none.
#[pyfunction]
#[pyo3(signature = (task, policy, config=None))]
fn is_optimal(task: &str, policy: Vec<usize>, config: Option<PathBuf>) -> PyResult<Option<bool>> {
    Ok(load(task, config.as_deref())?.is_optimal(&policy))
}

fn load(task: &str, config: Option<&std::path::Path>) -> PyResult<Task> {
    let src = match config {
        Some(p) => nxt_learn::configs::read_path(p),
        None => nxt_learn::configs::find(nxt_learn::configs::ConfigKind::Top, task),
    }
    .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Task::from_source(&src).map_err(|e| PyValueError::new_err(e.to_string()))
}

/// Route the library's warnings to stderr, as the CLI does; `RUST_LOG` sets the filter
/// (`RUST_LOG=info` shows the observation plan and the like). Safe to call more than once.
#[pyfunction]
fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Run>()?;
    m.add_function(wrap_pyfunction!(task_info, m)?)?;
    m.add_function(wrap_pyfunction!(is_optimal, m)?)?;
    m.add_function(wrap_pyfunction!(runs_on_virtual_time, m)?)?;
    m.add_function(wrap_pyfunction!(init_logging, m)?)?;
    m.add("VERSION", nxt_learn::VERSION)?;
    Ok(())
}
