//! The run directory as a subscriber: [`Recorder`] turns the run's events into `steps.csv`,
//! `policy.csv`, the trace's step and event records, `config.vN.toml` per applied edit and
//! `checkpoint.json` when the run asks for one (at a [`CheckpointPace`], if it has one), and
//! at the end writes the checkpoint, `q.json`, `datalog.m` and the summary.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use super::checkpoint::{self, Checkpoint};
use super::events::{RunEvent, StepReport};
use super::observer::{ObserverError, RunObserver};
use super::outputs::{self, PolicyLog, QFile, RunDir, RunFiles, StepRow, StepsCsv};
use super::status::policy_string;
use super::types::{trace_err, ExitReason, Mode, RunError, RunSummary};
use super::RunView;
use crate::trace::{StepRecord, TraceEvent, TraceWriter};

/// What the recorder writes into files besides what the machine knows.
#[derive(Debug, Clone)]
pub(crate) struct RecordInfo {
    /// The task as the run was asked for (name or path), for the checkpoint.
    pub task: String,
    /// The `--port` selector.
    pub port: String,
    /// The run's seed.
    pub seed: u64,
    /// The watched config file.
    pub config_path: Option<PathBuf>,
    /// False with `--no-record` (kept by a resume).
    pub record: bool,
}

/// How the run went outside the machine, for the summary.
#[derive(Debug, Clone)]
pub(crate) struct RunTimes {
    /// Battery at the start, mV.
    pub battery_mv: Option<u16>,
    /// The observation plan chosen at set-up.
    pub plan: Option<crate::pipeline::PlanChoice>,
    /// Start, RFC 3339 UTC.
    pub started_utc: String,
    /// When the run started, for its wall time.
    pub wall: Instant,
    /// The run's clock at the end.
    pub clock: Duration,
}

/// Which of the checkpoints the run asks for are written: one once `steps` steps or `wall`
/// of wall time have passed since the last one written, whichever comes first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct CheckpointPace {
    /// Steps after which a checkpoint is written whatever the time.
    pub steps: u64,
    /// Wall time after which the next checkpoint asked for is written.
    pub wall: Duration,
}

impl CheckpointPace {
    /// The pace on a link whose lost steps can be made again (the virtual brick at `--speed
    /// max`): a checkpoint costs about 0.3 ms, several simulated steps, and a kill loses at
    /// most a second or 250 steps of computing, not of a robot's driving. Few enough steps
    /// that a disk filling up (a megabyte holds some 900 recorded steps) still finds a
    /// checkpoint past the start.
    pub(crate) const REMAKEABLE: CheckpointPace = CheckpointPace {
        steps: 250,
        wall: Duration::from_secs(1),
    };
}

/// Writes a run directory from the events (see the module doc).
#[derive(Debug)]
pub(crate) struct Recorder {
    dir: RunDir,
    csv: StepsCsv,
    policy_log: PolicyLog,
    trace: Option<TraceWriter>,
    info: RecordInfo,
    /// `None`: every checkpoint asked for is written.
    pace: Option<CheckpointPace>,
    /// The step and the time of the last checkpoint written (the run's start at first).
    last_checkpoint: (u64, Instant),
}

impl Recorder {
    /// Record into `dir`, its open step files and (if any) the trace.
    pub(crate) fn new(
        dir: RunDir,
        csv: StepsCsv,
        policy_log: PolicyLog,
        trace: Option<TraceWriter>,
        info: RecordInfo,
    ) -> Self {
        Self {
            dir,
            csv,
            policy_log,
            trace,
            info,
            pace: None,
            last_checkpoint: (0, Instant::now()),
        }
    }

    /// Write only some of the checkpoints asked for, at `pace`; `start_step` is the step of
    /// the checkpoint the run started from.
    pub(crate) fn with_pace(mut self, pace: Option<CheckpointPace>, start_step: u64) -> Self {
        self.pace = pace;
        self.last_checkpoint = (start_step, Instant::now());
        self
    }

    /// Whether the checkpoint asked for at `step` is written.
    fn checkpoint_due(&self, step: u64) -> bool {
        let Some(p) = self.pace else {
            return true;
        };
        let (at, when) = self.last_checkpoint;
        step.saturating_sub(at) >= p.steps || when.elapsed() >= p.wall
    }

    fn event(&self, step: u64, kind: TraceEvent, detail: &str) {
        if let Some(w) = &self.trace {
            if let Err(e) = w.event(step, kind.clone(), detail) {
                tracing::warn!("cannot record {kind} event: {e}");
            }
        }
    }

    fn step(&mut self, r: &StepReport) -> Result<(), ObserverError> {
        if let Some(w) = &self.trace {
            w.step(&StepRecord::from(r)).map_err(ObserverError::Trace)?;
        }
        self.csv.push(&StepRow::from(r))?;
        Ok(())
    }

    fn config_applied(&self, step: u64, v: u32, changes: &[String], text: &str) {
        if let Err(e) = self.dir.write_config(v, text) {
            tracing::warn!("cannot save config v{v}: {e}");
        }
        if let Some(w) = &self.trace {
            if let Err(e) = w.config_change(step, v, changes, text) {
                tracing::warn!("cannot record config v{v}: {e}");
            }
        }
    }

    /// Flush the step files and write `checkpoint.json` (learn mode only).
    fn checkpoint(&mut self, run: RunView<'_>, finished: bool) -> Result<(), RunError> {
        self.csv.flush()?;
        self.policy_log.flush()?;
        if let Some(w) = &self.trace {
            w.flush().map_err(trace_err)?;
        }
        let set = run.settings();
        if !matches!(set.mode, Mode::Learn) {
            return Ok(());
        }
        Checkpoint {
            format: checkpoint::FORMAT,
            nxt_learn: crate::trace::VERSION.to_string(),
            task: self.info.task.clone(),
            config_path: self.info.config_path.clone(),
            config_text: run.config_text().to_string(),
            config_version: run.config_version(),
            port: self.info.port.clone(),
            seed: self.info.seed,
            total_steps: set.total,
            step: run.step(),
            finished,
            record: self.info.record,
            agent: run.agent().clone(),
        }
        .save(self.dir.path())?;
        Ok(())
    }

    /// The end: the last checkpoint, `q.json` and `datalog.m` (learn mode), the summary.
    pub(crate) fn finish(
        &mut self,
        run: RunView<'_>,
        exit: ExitReason,
        times: RunTimes,
    ) -> Result<RunSummary, RunError> {
        // Finished means the planned steps were done; `s` stops resumably, like `q`.
        let finished = matches!(exit, ExitReason::Completed);
        self.checkpoint(run, finished)?;
        let mut q = q_file(run, self.info.seed);
        let set = run.settings();
        let learn = matches!(set.mode, Mode::Learn);
        if learn {
            self.dir.write_json(RunFiles::Q, &q)?;
            let title = format!(
                "{} States Task {} (nxt-learn, seed {})",
                q.states.len(),
                q.task,
                q.seed
            );
            self.dir
                .write_text(RunFiles::DATALOG, &outputs::datalog_m(&title, &q, 10000.0))?;
        }
        if let Mode::Exploit { policy } = &set.mode {
            q.policy = policy.clone();
            q.optimal = run.task().is_optimal(policy);
            q.step_learned = None;
        }
        let summary = RunSummary {
            run_dir: self.dir.path().to_path_buf(),
            task: run.task().name().to_string(),
            port: self.info.port.clone(),
            seed: self.info.seed,
            exit,
            steps: run.step(),
            total_steps: set.total,
            started_at_step: set.start_step,
            policy_thesis: policy_string(&q.policy),
            policy: q.policy.clone(),
            optimal: q.optimal,
            step_learned: q.step_learned,
            avg_reward: run.avg_reward(),
            mean_reward: run.mean_reward(),
            timing: run.timing().summary(),
            config_version: run.config_version(),
            config_rejected: run.config_rejected(),
            reconnects: run.reconnects(),
            battery_mv: times.battery_mv,
            health: run.health().summary(),
            plan: times.plan,
            started_utc: times.started_utc,
            finished_utc: super::types::utc_now(),
            wall_s: times.wall.elapsed().as_secs_f64(),
            clock_s: times.clock.as_secs_f64(),
        };
        let name = if learn {
            RunFiles::SUMMARY
        } else {
            RunFiles::EXPLOIT_SUMMARY
        };
        self.dir.write_json(name, &summary)?;
        Ok(summary)
    }
}

impl RunObserver for Recorder {
    fn on_event(&mut self, ev: &RunEvent, run: RunView<'_>) -> Result<(), ObserverError> {
        match ev {
            RunEvent::Step(r) => self.step(r)?,
            RunEvent::Policy { step, policy, .. } => {
                self.policy_log.observe(*step, policy)?;
            }
            RunEvent::ConfigApplied {
                step,
                version,
                changes,
                text,
                ..
            } => self.config_applied(*step, *version, changes, text),
            RunEvent::CheckpointDue { step } => {
                if self.checkpoint_due(*step) {
                    if let Err(e) = self.checkpoint(run, false) {
                        tracing::warn!("checkpoint at step {step} failed: {e}");
                    }
                    self.last_checkpoint = (*step, Instant::now());
                }
            }
            other => {
                if let Some((step, kind, detail)) = trace_event(other) {
                    self.event(step, kind, &detail);
                }
            }
        }
        Ok(())
    }
}

/// The trace event a run event is recorded as, with its step and detail; `None` for the
/// events recorded otherwise (steps, policies, config changes, checkpoints) or not at all.
/// The live dashboard lists the same events from it.
pub(crate) fn trace_event(ev: &RunEvent) -> Option<(u64, TraceEvent, String)> {
    let (step, kind, detail) = match ev {
        RunEvent::ConfigRejected { step, why, .. } => {
            (*step, TraceEvent::ConfigRejected, why.clone())
        }
        RunEvent::Paused { step } => (*step, TraceEvent::Pause, String::new()),
        RunEvent::Resumed { step } => (*step, TraceEvent::Resume, String::new()),
        RunEvent::Exploit { step, on } => {
            let kind = if *on {
                TraceEvent::ExploitOn
            } else {
                TraceEvent::ExploitOff
            };
            (*step, kind, String::new())
        }
        RunEvent::Reconnected { step, detail } => (*step, TraceEvent::Reconnect, detail.clone()),
        RunEvent::Battery {
            step,
            mv,
            low,
            under_floor,
            stop,
            ..
        } => {
            let note = match (*stop, *under_floor, *low) {
                (true, _, _) => " (under the floor: stopping)",
                (false, true, _) => " (under the floor)",
                (false, false, true) => " (low)",
                _ => "",
            };
            (*step, TraceEvent::Battery, format!("{mv} mV{note}"))
        }
        RunEvent::Stuck { step, detail } => (*step, TraceEvent::Stuck, detail.clone()),
        RunEvent::Exit { step, detail, .. } => (*step, TraceEvent::Stop, detail.clone()),
        RunEvent::Step(_)
        | RunEvent::Policy { .. }
        | RunEvent::ConfigApplied { .. }
        | RunEvent::CheckpointDue { .. }
        | RunEvent::Overrun { .. }
        | RunEvent::Boundary { .. } => return None,
    };
    Some((step, kind, detail))
}

/// The agent's tables and what they mean, as `q.json` holds them.
pub(crate) fn q_file(run: RunView<'_>, seed: u64) -> QFile {
    QFile::new(run.task(), run.agent(), seed)
}

#[cfg(test)]
mod tests {
    use std::cell::Cell;
    use std::path::Path;

    use super::CheckpointPace;
    use crate::run::{self, Hooks, RunConfig};

    fn config(dir: &Path, by_link: bool) -> RunConfig {
        let mut cfg = RunConfig::fast("wander1", dir, 2500, 3);
        cfg.record = false;
        cfg.checkpoint_by_link = by_link;
        cfg
    }

    fn checkpoint_step(dir: &Path) -> u64 {
        let cp: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("checkpoint.json")).unwrap()).unwrap();
        cp["step"].as_u64().unwrap()
    }

    #[test]
    fn the_sim_at_max_speed_checkpoints_at_its_pace_and_learns_the_same() {
        let tmp = tempfile::tempdir().unwrap();
        let (paced, every) = (tmp.path().join("paced"), tmp.path().join("every"));
        let most_behind = Cell::new(0);
        let hooks = Hooks {
            after_step: Some(Box::new(|step, _| {
                let behind = step + 1 - checkpoint_step(&paced);
                most_behind.set(most_behind.get().max(behind));
                true
            })),
            ..Default::default()
        };
        let s = run::learn(config(&paced, true), hooks).unwrap();
        assert_eq!(s.steps, 2500);
        // Never more than the pace's steps behind (plus the step just done), and not after
        // every step: two steps take far less than the pace's second.
        let behind = most_behind.get();
        assert!(behind <= CheckpointPace::REMAKEABLE.steps + 1, "{behind}");
        assert!(behind > 1, "a checkpoint after every step");
        // Every way out writes the last one.
        assert_eq!(checkpoint_step(&paced), 2500);

        run::learn(config(&every, false), Hooks::default()).unwrap();
        for f in ["q.json", "steps.csv", "policy.csv"] {
            assert_eq!(
                std::fs::read(paced.join(f)).unwrap(),
                std::fs::read(every.join(f)).unwrap(),
                "{f}"
            );
        }
    }
}
