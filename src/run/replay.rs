//! Replaying a recorded run: its trace file, or a run directory with all its segments
//! (`trace.jsonl`, then each `trace.resume-<step>.jsonl`), as the live run made them.
//!
//! The recording says what to run: task, seed and config come from the first header, the
//! recorded config edits and exploit toggles are made again at their steps (the replay
//! connector hands them to the run loop), and each segment is replayed the way it was made:
//! the first as a new run up to the step the next one resumed from, each later one as a
//! `--resume` of the replay's own run directory. So the replayed agent goes through the same
//! checkpoint round trips as the live one, and a run that was stopped, killed and resumed
//! reproduces its final `q.json` byte for byte. Key types: [`ReplayPlan`], [`replay`].

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::driver::Hooks;
use super::outputs::RunDir;
use super::schedule::Lead;
use super::session::{learn_task, resume};
use super::types::{ExitReason, RunConfig, RunError, RunSummary, Watch};
use crate::link::LinkSelector;
use crate::trace::{read_trace_shared, segment_files, Record, Trace, TraceError, FILE_NAME};
use nxt_common::configs::ConfigSource;
use nxt_core::task::Task;

/// One recorded segment of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// The step it started at (0, or the step a resume continued from).
    pub start: u64,
    /// Its trace file.
    pub file: PathBuf,
    /// One past the last step it recorded (`start` when it recorded none).
    pub end: u64,
    /// The observation lead's rule the segment was recorded with (its header's `lead`).
    pub lead: Lead,
}

/// What a recording asks a replay to run.
#[derive(Debug, Clone)]
pub struct ReplayPlan {
    /// Where it was read from (a trace file or a run directory).
    pub path: PathBuf,
    /// Task name, from the first header.
    pub task: String,
    /// The run's seed.
    pub seed: u64,
    /// The config the run started with, TOML text.
    pub config: String,
    /// The step count the run was planned to reach, when the header says.
    pub planned_steps: Option<u64>,
    /// The learner the run was started with, when not its config's (`--agent`).
    pub agent: Option<nxt_core::learn::AgentKind>,
    /// The segments in step order.
    pub segments: Vec<Segment>,
    /// The segments as parsed, kept so the replay's links and recorded changes use this
    /// copy rather than parsing each file again ([`read_trace_shared`]).
    _parsed: Parsed,
}

/// Parsed recordings held, not read (and not printed: they are large).
#[derive(Clone)]
struct Parsed(Vec<Arc<Trace>>);

impl std::fmt::Debug for Parsed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} parsed segments", self.0.len())
    }
}

impl ReplayPlan {
    /// Read the headers and step counts of a trace file or of every segment of a run
    /// directory.
    pub fn read(path: &Path) -> Result<Self, RunError> {
        let files = if path.is_dir() {
            segment_files(path)
        } else {
            vec![(0, path.to_path_buf())]
        };
        if files.is_empty() {
            return Err(RunError::Usage(format!(
                "{} holds no recording ({FILE_NAME}): was the run made with --no-record?",
                path.display()
            )));
        }
        let mut segments = Vec::new();
        let mut parsed = Vec::new();
        let mut first = None;
        for (start, file) in files {
            let trace = read_trace_shared(&file).map_err(replay_error)?;
            let end = trace
                .records
                .iter()
                .filter_map(|r| match r {
                    Record::Step(s) => Some(s.step + 1),
                    _ => None,
                })
                .max()
                .unwrap_or(start);
            first.get_or_insert_with(|| trace.header.clone());
            let lead = Lead::from_header(trace.header.lead.as_deref())
                .map_err(|e| RunError::Usage(format!("{}: {e}", file.display())))?;
            segments.push(Segment {
                start,
                file,
                end,
                lead,
            });
            parsed.push(trace);
        }
        let Some(h) = first else {
            return Err(RunError::Usage(format!(
                "{} holds no recording",
                path.display()
            )));
        };
        let plan = Self {
            path: path.to_path_buf(),
            task: h.task,
            seed: h.seed,
            config: h.config,
            planned_steps: h.steps,
            agent: h.agent,
            segments,
            _parsed: Parsed(parsed),
        };
        plan.check_joins()?;
        Ok(plan)
    }

    /// Steps the recording holds, all segments together.
    pub fn recorded_steps(&self) -> u64 {
        self.segments.last().map_or(0, |s| s.end)
    }

    /// Every segment must reach the step the next one resumed from: a gap (a segment run
    /// with `--no-record`, a deleted file) cannot be replayed.
    fn check_joins(&self) -> Result<(), RunError> {
        if let Some(first) = self.segments.first().filter(|s| s.start > 0) {
            return Err(RunError::Usage(format!(
                "{} cannot be replayed: its first segment, {}, resumed at step {}, and the recording of the steps before ({FILE_NAME}) is missing",
                self.path.display(),
                first.file.display(),
                first.start
            )));
        }
        for pair in self.segments.windows(2) {
            if pair[0].end < pair[1].start {
                return Err(RunError::Usage(format!(
                    "{} cannot be replayed: {} ends at step {} but the next segment, {}, resumed at step {}; steps {} to {} were not recorded (--no-record?)",
                    self.path.display(),
                    pair[0].file.display(),
                    pair[0].end,
                    pair[1].file.display(),
                    pair[1].start,
                    pair[0].end,
                    pair[1].start
                )));
            }
        }
        Ok(())
    }

    /// The segments a replay of `steps` steps runs, each with the step it stops at.
    fn legs(&self, steps: u64) -> Vec<(&Segment, u64)> {
        let mut legs = Vec::new();
        for (i, seg) in self.segments.iter().enumerate() {
            let stop = self
                .segments
                .get(i + 1)
                .map_or(steps, |next| next.start.min(steps));
            // A segment that ran no step before the next took over (a run killed or
            // stopped before its first step, then resumed) changed nothing to replay.
            if stop > seg.start {
                legs.push((seg, stop));
            }
        }
        legs
    }
}

/// The trace's own words ("cannot read FILE: …"); the caller says it was replaying.
fn replay_error(e: TraceError) -> RunError {
    RunError::Usage(e.to_string())
}

/// Replay `plan` for `steps` steps into `cfg.run_dir` (a new directory; default: as for any
/// run). `cfg`'s port, task, seed, config and steps are set from the plan; its speed, outputs
/// and controls are kept. Returns the last segment's summary, or the first one that did not
/// complete.
pub fn replay(plan: &ReplayPlan, mut cfg: RunConfig, steps: u64) -> Result<RunSummary, RunError> {
    let src = ConfigSource {
        origin: format!("the header of {}", plan.path.display()),
        path: None,
        text: plan.config.clone(),
    };
    let task = Task::from_source(&src)?;
    cfg.task = plan.task.clone();
    cfg.seed = plan.seed;
    cfg.agent = plan.agent;
    cfg.config = None;
    cfg.watch = Watch::Off;
    let run_dir = cfg
        .run_dir
        .clone()
        .unwrap_or_else(|| RunDir::default_path(task.name()));
    cfg.run_dir = Some(run_dir.clone());
    let mut task = Some(task);
    let mut last = None;
    for (seg, stop) in plan.legs(steps) {
        let mut leg = cfg.clone();
        leg.port = LinkSelector::Replay {
            file: seg.file.clone(),
        };
        leg.steps = Some(stop);
        leg.lead = Some(seg.lead);
        let summary = match task.take() {
            Some(t) => learn_task(leg, t, None, Hooks::default(), Vec::new())?,
            None => {
                tracing::info!(
                    "replay: segment {} resumes at step {}",
                    seg.file.display(),
                    seg.start
                );
                resume(&run_dir, leg, Hooks::default())?
            }
        };
        let completed = matches!(summary.exit, ExitReason::Completed);
        last = Some(summary);
        if !completed {
            break;
        }
    }
    last.ok_or_else(|| RunError::Usage(format!("{} holds no steps to replay", plan.path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(segments: &[(u64, u64)]) -> ReplayPlan {
        ReplayPlan {
            path: "run".into(),
            task: "wander1".into(),
            seed: 1,
            config: String::new(),
            planned_steps: None,
            agent: None,
            segments: segments
                .iter()
                .map(|&(start, end)| Segment {
                    start,
                    file: format!("t{start}").into(),
                    end,
                    lead: Lead::Fixed,
                })
                .collect(),
            _parsed: Parsed(Vec::new()),
        }
    }

    #[test]
    fn each_segment_runs_to_where_the_next_resumed() {
        // Killed at step 27 with the checkpoint at 26, stopped at 60: the killed segment's
        // extra step is not replayed, the last one runs to the end asked for.
        let p = plan(&[(0, 27), (26, 60), (60, 90)]);
        let stops: Vec<(u64, u64)> = p.legs(90).iter().map(|(s, n)| (s.start, *n)).collect();
        assert_eq!(stops, vec![(0, 26), (26, 60), (60, 90)]);
        let shorter: Vec<(u64, u64)> = p.legs(40).iter().map(|(s, n)| (s.start, *n)).collect();
        assert_eq!(shorter, vec![(0, 26), (26, 40)]);
        assert_eq!(p.recorded_steps(), 90);
        // Killed before its first step and resumed from the step-0 checkpoint.
        let p = plan(&[(0, 0), (0, 30)]);
        let stops: Vec<(u64, u64)> = p.legs(30).iter().map(|(s, n)| (s.start, *n)).collect();
        assert_eq!(stops, vec![(0, 30)]);
    }

    #[test]
    fn a_gap_between_segments_is_refused() {
        let p = plan(&[(0, 20), (30, 60)]);
        let e = p.check_joins().unwrap_err().to_string();
        assert!(e.contains("steps 20 to 30 were not recorded"), "{e}");
        assert!(plan(&[(0, 30), (30, 60)]).check_joins().is_ok());
    }
}
