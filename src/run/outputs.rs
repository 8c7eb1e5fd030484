//! The run directory and the files in it: `config.toml` (and `config.vN.toml` for each live
//! edit), `steps.csv`, `policy.csv`, `q.json`, `datalog.m` (thesis appendix A.2) and
//! `summary.json`. The trace (`trace.jsonl`) and `checkpoint.json` are written by
//! [`crate::trace`] and [`super::checkpoint`].
//!
//! Everything here takes plain data (numbers, vectors, strings) so it does not depend on the
//! agent or the task types; the run loop fills the structs. `q.json` carries no timestamps so
//! that the same seed twice gives byte-identical files; `summary.json` may. Key types:
//! [`RunDir`], [`StepsCsv`], [`QFile`].

use std::fmt::Write as _;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::checkpoint::write_atomic;

/// Why an output file could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {path}: {source}")]
pub struct OutputError {
    /// The file or directory.
    pub path: String,
    /// The OS error.
    #[source]
    pub source: std::io::Error,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError {
        path: path.display().to_string(),
        source,
    }
}

/// The files of a run directory, by name: every reader and writer takes a file's path from
/// here, so a name is spelled once. Config versions and trace segments also parse back here
/// ([`config_versions`], [`crate::trace::segment_files`]).
#[derive(Debug, Clone, Copy)]
pub struct RunFiles<'a>(pub &'a Path);

impl RunFiles<'_> {
    /// The learned table and policy, written at the end and at each checkpoint.
    pub const Q: &'static str = "q.json";
    /// One row per step.
    pub const STEPS: &'static str = "steps.csv";
    /// The greedy policy at each step it changed.
    pub const POLICY: &'static str = "policy.csv";
    /// The run's summary, at its end.
    pub const SUMMARY: &'static str = "summary.json";
    /// An exploit run's summary.
    pub const EXPLOIT_SUMMARY: &'static str = "exploit-summary.json";
    /// The thesis's Octave data log (appendix A.2).
    pub const DATALOG: &'static str = "datalog.m";

    /// `q.json`.
    pub fn q(self) -> PathBuf {
        self.0.join(Self::Q)
    }
    /// `steps.csv`.
    pub fn steps(self) -> PathBuf {
        self.0.join(Self::STEPS)
    }
    /// `policy.csv`.
    pub fn policy(self) -> PathBuf {
        self.0.join(Self::POLICY)
    }
    /// `summary.json`.
    pub fn summary(self) -> PathBuf {
        self.0.join(Self::SUMMARY)
    }
    /// `checkpoint.json`.
    pub fn checkpoint(self) -> PathBuf {
        self.0.join(super::checkpoint::FILE_NAME)
    }
    /// The trace segment a run started or resumed at step `start` records into.
    pub fn trace(self, start: u64) -> PathBuf {
        self.0.join(crate::trace::segment_name(start))
    }
    /// Config version `version`'s file.
    pub fn config(self, version: u32) -> PathBuf {
        self.0.join(config_file_name(version))
    }
}

/// A run directory (`runs/<UTC timestamp>-<task>/` by default).
#[derive(Debug, Clone)]
pub struct RunDir {
    path: PathBuf,
}

impl RunDir {
    /// Create the directory (and its parents) if needed.
    pub fn create(path: &Path) -> Result<Self, OutputError> {
        std::fs::create_dir_all(path).map_err(io_err(path))?;
        Ok(Self {
            path: path.to_path_buf(),
        })
    }

    /// The default directory for a new run: `runs/<YYYYMMDDTHHMMSSZ>-<task>`, with `-2`, `-3`…
    /// appended when two runs start in the same second.
    pub fn default_path(task: &str) -> PathBuf {
        let stamp = humantime::format_rfc3339_seconds(std::time::SystemTime::now())
            .to_string()
            .replace(['-', ':'], "");
        let task = sanitize(task);
        let base = PathBuf::from("runs").join(format!("{stamp}-{task}"));
        if !base.exists() {
            return base;
        }
        (2..)
            .map(|n| PathBuf::from("runs").join(format!("{stamp}-{task}-{n}")))
            .find(|p| !p.exists())
            .unwrap_or(base)
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A file inside the directory.
    pub fn file(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// Its files by name.
    pub fn files(&self) -> RunFiles<'_> {
        RunFiles(&self.path)
    }

    /// Save a config version: version 1 is `config.toml`, later ones `config.vN.toml`.
    pub fn write_config(&self, version: u32, text: &str) -> Result<PathBuf, OutputError> {
        let path = self.files().config(version);
        write_atomic(&path, text.as_bytes()).map_err(io_err(&path))?;
        Ok(path)
    }

    /// Write a JSON document atomically (pretty, newline-terminated).
    pub fn write_json<T: Serialize>(&self, name: &str, value: &T) -> Result<(), OutputError> {
        let path = self.file(name);
        let mut text = serde_json::to_string_pretty(value)
            .map_err(|e| io_err(&path)(std::io::Error::other(e)))?;
        text.push('\n');
        write_atomic(&path, text.as_bytes()).map_err(io_err(&path))
    }

    /// Write a text file atomically.
    pub fn write_text(&self, name: &str, text: &str) -> Result<(), OutputError> {
        let path = self.file(name);
        write_atomic(&path, text.as_bytes()).map_err(io_err(&path))
    }
}

/// `config.toml` for version 1, `config.vN.toml` after that ([`config_versions`] reads them
/// back).
pub fn config_file_name(version: u32) -> String {
    if version <= 1 {
        "config.toml".to_string()
    } else {
        format!("config.v{version}.toml")
    }
}

/// The config version files of a run directory, newest last: (version, path).
pub fn config_versions(run_dir: &Path) -> Vec<(u32, PathBuf)> {
    let version_of = |name: &str| -> Option<u32> {
        if name == config_file_name(1) {
            return Some(1);
        }
        name.strip_prefix("config.v")?
            .strip_suffix(".toml")?
            .parse()
            .ok()
    };
    let mut v: Vec<(u32, PathBuf)> = std::fs::read_dir(run_dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| Some((version_of(e.file_name().to_str()?)?, e.path())))
        .collect();
    v.sort();
    v
}

/// Task names may be paths (`--task my/task.toml`); keep only a file-name-safe stem.
fn sanitize(task: &str) -> String {
    let stem = Path::new(task)
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("run");
    stem.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// One row of `steps.csv`, written and read by the csv crate. Times are written as `{:.3}`
/// writes them, the reward as `{}` does, and booleans as 0/1, so Octave reads the file with
/// `csvread` ([`cells`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRow {
    /// Step index (0-based).
    pub step: u64,
    /// Time of the step's end since the run started, in milliseconds.
    #[serde(serialize_with = "cells::millis")]
    pub t_ms: f64,
    /// State before the action.
    pub state: usize,
    /// Action taken (0-based).
    pub action: usize,
    /// Reward received.
    #[serde(serialize_with = "cells::display")]
    pub reward: f64,
    /// State after the action.
    pub next_state: usize,
    /// Left bumper pressed at the step's end.
    #[serde(with = "cells::bit")]
    pub left_bumper: bool,
    /// Right bumper pressed at the step's end.
    #[serde(with = "cells::bit")]
    pub right_bumper: bool,
    /// Sonar distance in cm (255 = no echo).
    pub sonar_cm: u8,
    /// Left wheel rotation during the step, degrees.
    pub left_delta: i32,
    /// Right wheel rotation during the step, degrees.
    pub right_delta: i32,
    /// Time since the previous step's end, milliseconds.
    #[serde(serialize_with = "cells::millis")]
    pub period_ms: f64,
    /// Time the observation took, milliseconds.
    #[serde(serialize_with = "cells::millis")]
    pub observe_ms: f64,
    /// Config version in force.
    pub config_version: u32,
    /// True when the step only exploited (no learning update).
    #[serde(with = "cells::bit")]
    pub exploit: bool,
    /// Sense-to-act gap of the step's drive, milliseconds (empty when unknown; absent in
    /// files written before it was recorded).
    #[serde(default, serialize_with = "cells::opt_millis")]
    pub gap_ms: Option<f64>,
}

/// The `steps.csv` header, in [`StepRow`] field order.
pub const STEPS_HEADER: &str = "step,t_ms,state,action,reward,next_state,left_bumper,right_bumper,sonar_cm,left_delta,right_delta,period_ms,observe_ms,config_version,exploit,gap_ms";

impl StepRow {
    /// The CSV line (no newline).
    pub fn to_csv(&self) -> String {
        let mut w = csv_writer(Vec::with_capacity(128));
        // Into memory, a row of numbers cannot fail to serialise.
        let _ = w.serialize(self);
        let bytes = w.into_inner().ok().unwrap_or_default();
        let mut line = String::from_utf8(bytes).unwrap_or_default();
        line.pop();
        line
    }

    /// Parse one CSV line written by [`StepRow::to_csv`] (with or without the gap column);
    /// `None` for anything else.
    pub fn from_csv(line: &str) -> Option<Self> {
        let record = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .from_reader(line.as_bytes())
            .into_records()
            .next()?
            .ok()?;
        Self::from_record(&record, &steps_header())
    }

    /// A record of `steps.csv` read by `header`'s names: 16 fields, or 15 before the gap
    /// column was added; anything else is not a row.
    fn from_record(record: &csv::StringRecord, header: &csv::StringRecord) -> Option<Self> {
        if !(15..=16).contains(&record.len()) {
            return None;
        }
        record.deserialize(Some(header)).ok()
    }
}

/// [`STEPS_HEADER`] as a record.
fn steps_header() -> csv::StringRecord {
    csv::StringRecord::from(STEPS_HEADER.split(',').collect::<Vec<_>>())
}

/// The serde forms of `steps.csv`'s (and `sweep.csv`'s) cells that are not the csv crate's
/// own.
pub(crate) mod cells {
    use serde::{Deserialize, Deserializer, Serializer};

    /// Milliseconds, as `{:.3}` writes them ([`super::push_millis`]).
    pub(super) fn millis<S: Serializer>(ms: &f64, s: S) -> Result<S::Ok, S::Error> {
        let mut text = String::with_capacity(16);
        super::push_millis(&mut text, *ms);
        s.serialize_str(&text)
    }

    /// [`millis`], or an empty cell.
    pub(super) fn opt_millis<S: Serializer>(ms: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match ms {
            Some(ms) => millis(ms, s),
            None => s.serialize_none(),
        }
    }

    /// A number as `{}` writes it (the csv crate's own writes 1 as `1.0`).
    pub(crate) fn display<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(v)
    }

    /// A boolean as 0 or 1.
    pub(super) mod bit {
        use super::*;

        pub(crate) fn serialize<S: Serializer>(b: &bool, s: S) -> Result<S::Ok, S::Error> {
            s.serialize_u8(u8::from(*b))
        }

        pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<bool, D::Error> {
            match u8::deserialize(d)? {
                0 => Ok(false),
                1 => Ok(true),
                n => Err(serde::de::Error::custom(format!("{n} is not 0 or 1"))),
            }
        }
    }
}

/// A writer of CSV rows without a header (the header is written once, by whoever creates the
/// file: a resumed run appends to its file).
fn csv_writer<W: Write>(out: W) -> csv::Writer<W> {
    csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(out)
}

/// Append `ms` as `{:.3}` would. The times are whole microseconds divided by 1000, and for
/// those the three decimals are the microsecond count itself: the double nearest `k / 1000`
/// is within half an ulp of it, far from the rounding boundaries at `(k ± ½) / 1000`. So
/// when `ms` is exactly that double for an integer `k`, the digits of `k` are written; any
/// other value goes through the float formatter, whose exact decimal expansion was most of
/// the cost of a replayed step.
fn push_millis(out: &mut String, ms: f64) {
    // Under 10^12 ms an ulp is under 2^-13, so half of one stays clear of the boundaries.
    const LIMIT: f64 = 1.0e15;
    let k = (ms * 1000.0).round();
    if k.abs() < LIMIT && k / 1000.0 == ms && !(ms == 0.0 && ms.is_sign_negative()) {
        // In range by the test above, so the cast is exact.
        let k = k as i64;
        let sign = if k < 0 { "-" } else { "" };
        let a = k.unsigned_abs();
        let _ = write!(out, "{sign}{}.{:03}", a / 1000, a % 1000);
    } else {
        let _ = write!(out, "{ms:.3}");
    }
}

/// Open a CSV file for appending (a resumed run continues it), writing `header` when the
/// file is new or empty.
fn append_with_header(path: &Path, header: &str) -> Result<csv::Writer<File>, OutputError> {
    let file = OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(io_err(path))?;
    let empty = file.metadata().map(|m| m.len() == 0).unwrap_or(true);
    let mut out = csv_writer(file);
    if empty {
        out.write_record(header.split(','))
            .map_err(|e| io_err(path)(e.into()))?;
    }
    Ok(out)
}

/// Appends rows to a CSV file (buffered by the csv writer; flushed at checkpoints and exit).
#[derive(Debug)]
struct CsvAppender {
    path: PathBuf,
    out: csv::Writer<File>,
}

impl CsvAppender {
    fn open(path: &Path, header: &str) -> Result<Self, OutputError> {
        Ok(Self {
            path: path.to_path_buf(),
            out: append_with_header(path, header)?,
        })
    }

    fn push(&mut self, row: impl Serialize) -> Result<(), OutputError> {
        self.out
            .serialize(row)
            .map_err(|e| io_err(&self.path)(e.into()))
    }

    fn flush(&mut self) -> Result<(), OutputError> {
        self.out.flush().map_err(io_err(&self.path))
    }
}

/// Appends rows to `steps.csv` (buffered; flushed by [`StepsCsv::flush`] at checkpoints and
/// exit). A resumed run appends to the existing file.
#[derive(Debug)]
pub struct StepsCsv(CsvAppender);

impl StepsCsv {
    /// Open `path` for appending, writing the header when the file is new or empty.
    pub fn open(path: &Path) -> Result<Self, OutputError> {
        CsvAppender::open(path, STEPS_HEADER).map(Self)
    }

    /// Append one row.
    pub fn push(&mut self, row: &StepRow) -> Result<(), OutputError> {
        self.0.push(row)
    }

    /// Push buffered rows to the file.
    pub fn flush(&mut self) -> Result<(), OutputError> {
        self.0.flush()
    }
}

/// Read `steps.csv`; rows that do not parse (a line cut by a kill) are skipped and counted.
pub fn read_steps(path: &Path) -> Result<(Vec<StepRow>, usize), OutputError> {
    let text = std::fs::read_to_string(path).map_err(|source| OutputError {
        path: path.display().to_string(),
        source,
    })?;
    let header = steps_header();
    let mut rows = Vec::new();
    let mut bad = 0;
    let records = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(text.as_bytes())
        .into_records();
    for record in records {
        let row = match record {
            Ok(r) if r == header => continue,
            Ok(r) => StepRow::from_record(&r, &header),
            Err(_) => None,
        };
        match row {
            Some(r) => rows.push(r),
            None => bad += 1,
        }
    }
    Ok((rows, bad))
}

/// Drop the lines of a step-indexed CSV (`steps.csv`, `policy.csv`) whose step is `step` or
/// later, and any cut-off last line, keeping the header; a missing file is left missing.
/// Used on resume, so the files continue exactly from the checkpoint.
pub fn truncate_after(path: &Path, step: u64) -> Result<(), OutputError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io_err(path)(e)),
    };
    let mut kept = String::with_capacity(text.len());
    for (i, line) in text.split_inclusive('\n').enumerate() {
        if !line.ends_with('\n') {
            break;
        }
        let before = line
            .split(',')
            .next()
            .and_then(|f| f.trim().parse::<u64>().ok())
            .is_some_and(|n| n < step);
        if i == 0 || before {
            kept.push_str(line);
        }
    }
    write_atomic(path, kept.as_bytes()).map_err(io_err(path))
}

/// Appends `step,policy` lines to `policy.csv` whenever the greedy policy changes (policy as
/// 0-based action indices separated by spaces), for the report's policy-over-time plot.
#[derive(Debug)]
pub struct PolicyLog {
    out: CsvAppender,
    last: Vec<usize>,
}

impl PolicyLog {
    /// Open `path` for appending.
    pub fn open(path: &Path) -> Result<Self, OutputError> {
        Ok(Self {
            out: CsvAppender::open(path, "step,policy")?,
            last: Vec::new(),
        })
    }

    /// Record `policy` at `step` if it differs from the last one recorded; true if it did.
    pub fn observe(&mut self, step: u64, policy: &[usize]) -> Result<bool, OutputError> {
        if policy == self.last.as_slice() {
            return Ok(false);
        }
        let first = self.last.is_empty();
        self.last = policy.to_vec();
        let p: Vec<String> = policy.iter().map(|a| a.to_string()).collect();
        self.out.push((step, p.join(" ")))?;
        Ok(!first)
    }

    /// Push buffered lines to the file.
    pub fn flush(&mut self) -> Result<(), OutputError> {
        self.out.flush()
    }
}

/// Read `policy.csv` into (step, policy) pairs; unreadable lines are skipped.
pub fn read_policy_log(path: &Path) -> Result<Vec<(u64, Vec<usize>)>, OutputError> {
    let text = std::fs::read_to_string(path).map_err(|source| OutputError {
        path: path.display().to_string(),
        source,
    })?;
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    Ok(reader
        .deserialize::<(u64, String)>()
        .filter_map(|row| {
            let (step, pol) = row.ok()?;
            let pol: Option<Vec<usize>> = pol.split(' ').map(|a| a.parse().ok()).collect();
            Some((step, pol?))
        })
        .collect())
}

/// The content of `q.json`: the learned table and what produced it. No timestamps, so equal
/// runs give equal bytes. The default is an empty table of no task, for building one by hand.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct QFile {
    /// nxt-learn version ([`crate::trace::VERSION`]).
    pub nxt_learn: String,
    /// Task name.
    pub task: String,
    /// The run's seed.
    pub seed: u64,
    /// Learning updates made.
    pub steps: u64,
    /// State names, index = state.
    pub states: Vec<String>,
    /// Action names, index = action.
    pub actions: Vec<String>,
    /// Q[s][a].
    pub q: Vec<Vec<f64>>,
    /// V[s] = max_a Q[s][a].
    pub v: Vec<f64>,
    /// Greedy policy, 0-based action per state.
    pub policy: Vec<usize>,
    /// Visits per (s, a) (the thesis's exploration matrix).
    pub visits: Vec<Vec<u64>>,
    /// Transition counts per (s, a, s').
    pub transitions: Vec<Vec<Vec<u64>>>,
    /// Step at which the policy became optimal and stayed so (tasks with a known optimum).
    pub step_learned: Option<u64>,
    /// Whether the final policy is in the task's optimal set (`None`: no known optimum).
    pub optimal: Option<bool>,
    /// The agent's convergence signal, as the learning layer serialises it.
    pub convergence: serde_json::Value,
    /// Learning parameters in force at the end, as the learning layer serialises them.
    pub params: serde_json::Value,
    /// Fixed-point overflows counted (0 in f64 arithmetic).
    pub overflows: u64,
    /// The learner (absent: the thesis's).
    #[serde(default, skip_serializing_if = "is_thesis")]
    pub agent: nxt_core::learn::AgentKind,
    /// Model-based agent: the optimistic values it chooses its actions by, Q + the bonus
    /// carried through the model.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub optimistic: Option<Vec<Vec<f64>>>,
    /// Model-based agent: how unsure it is of each (s, a), the bonus β/√visits (`null`: tried
    /// too rarely to be used, valued at the top).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bonus: Option<Vec<Vec<Option<f64>>>>,
}

fn is_thesis(k: &nxt_core::learn::AgentKind) -> bool {
    *k == nxt_core::learn::AgentKind::Thesis
}

impl QFile {
    /// The agent's tables and what they mean under `task` (the live run and relearn write
    /// the same file from the same two).
    pub fn new(task: &nxt_core::task::Task, agent: &nxt_core::learn::Agent, seed: u64) -> Self {
        let policy = agent.policy().to_vec();
        QFile {
            nxt_learn: crate::trace::VERSION.to_string(),
            task: task.name().to_string(),
            seed,
            steps: agent.steps(),
            states: task.state_names(),
            actions: task.action_names(),
            q: agent.q(),
            v: agent.v(),
            optimal: task.is_optimal(&policy),
            policy,
            visits: agent.visits().to_vec(),
            transitions: agent.transitions().to_vec(),
            step_learned: agent.convergence().step_learned,
            convergence: serde_json::to_value(agent.convergence())
                .unwrap_or(serde_json::Value::Null),
            params: serde_json::to_value(agent.params()).unwrap_or(serde_json::Value::Null),
            overflows: agent.overflows(),
            agent: agent.kind(),
            optimistic: agent.optimistic().map(<[_]>::to_vec),
            bonus: agent.bonus(),
        }
    }
}

/// `datalog.m` in the layout of the thesis's `NXTsaveData` (appendix A.2, Fig. A.2): task and
/// step count, policy (1-based as in NXC/Octave), V, Q and the exploration matrix, and the step
/// at which the optimal policy was learned. Values are written as on the brick: fixed point
/// scaled by `scale` (the thesis's 10000) and rounded, so old Octave scripts read them as is.
pub fn datalog_m(title: &str, q: &QFile, scale: f64) -> String {
    let fx = |x: f64| format!("{}", (x * scale).round() as i64);
    let mut s = String::new();
    let _ = writeln!(s, "% {title}");
    let _ = writeln!(
        s,
        "% Written by nxt-learn {} (values x{scale}, actions 1-based)",
        q.nxt_learn
    );
    let _ = writeln!(s, "NXTNumberOfSteps={};", q.steps);
    let pol: Vec<String> = q.policy.iter().map(|a| (a + 1).to_string()).collect();
    let _ = writeln!(s, "Policy = [{} ];", pol.join(" "));
    let v: Vec<String> = q.v.iter().map(|x| fx(*x)).collect();
    let _ = writeln!(s, "V = [{} ];", v.join(" "));
    let _ = writeln!(s, "Q = [");
    for row in &q.q {
        let r: Vec<String> = row.iter().map(|x| fx(*x)).collect();
        let _ = writeln!(s, "{}", r.join(" "));
    }
    let _ = writeln!(s, "];");
    let _ = writeln!(s, "exploration = [");
    for row in &q.visits {
        let r: Vec<String> = row.iter().map(|x| x.to_string()).collect();
        let _ = writeln!(s, "{}", r.join(" "));
    }
    let _ = writeln!(s, "];");
    match q.step_learned {
        Some(step) => {
            let _ = writeln!(s, "% Optimal Policy learned in step: {step}");
        }
        None => {
            let _ = writeln!(s, "% Optimal Policy learned in step: none");
        }
    }
    s
}

#[cfg(test)]
#[path = "outputs_tests.rs"]
mod tests;
