//! A run's whole recorded history: `trace.jsonl` and then each `trace.resume-<step>.jsonl`
//! that a `--resume` wrote, read as one [`Trace`] in step order ([`read_run`]).
//!
//! Why one merged trace: relearn, `model from-trace`, `report` and the dashboard all want "what
//! this run did", and a resumed run is several files. Merging here keeps every reader to one
//! call, and a single file still reads as itself.
//!
//! Joining segments. A resume restarts from the checkpoint's step `k` and records into
//! `trace.resume-k.jsonl`. Whatever the earlier segment recorded from step `k` on (the step in
//! progress when the process was killed, or steps after a lagging checkpoint) was forgotten by
//! the agent and is left out, so the history says what the Q-table learned from. Between
//! segments the next segment's header stays in the records: it marks the join (the resumed run
//! observed its state afresh, with exploit-only off, under the header's config), which a
//! `resume` event, the end of a pause, is not. [`super::Transitions`] reads it so.

use std::path::{Path, PathBuf};

use super::{read_trace, Record, Trace, TraceError, FILE_NAME};

/// The trace segment a run started or resumed at step `start` records into: `trace.jsonl`
/// at 0, `trace.resume-<start>.jsonl` after. [`segment_files`] reads the same names back.
pub fn segment_name(start: u64) -> String {
    if start == 0 {
        FILE_NAME.to_string()
    } else {
        format!("{SEGMENT_PREFIX}{start}{SEGMENT_SUFFIX}")
    }
}

const SEGMENT_PREFIX: &str = "trace.resume-";
const SEGMENT_SUFFIX: &str = ".jsonl";

/// The segment files of a run directory in step order: `(first step, path)`, `trace.jsonl`
/// first (step 0) when it exists. Files that do not follow the naming are not segments.
pub fn segment_files(dir: &Path) -> Vec<(u64, PathBuf)> {
    let mut found: Vec<(u64, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_str()?.to_string();
            let step = if name == FILE_NAME {
                0
            } else {
                name.strip_prefix(SEGMENT_PREFIX)?
                    .strip_suffix(SEGMENT_SUFFIX)?
                    .parse()
                    .ok()?
            };
            Some((step, e.path()))
        })
        .collect();
    found.sort();
    found
}

/// How messages name what [`read_run`] read: a trace file as itself, a run directory with
/// its segment count (`runs/r (3 segments)`).
pub fn describe_run(path: &Path) -> String {
    if !path.is_dir() {
        return path.display().to_string();
    }
    match segment_files(path).len() {
        1 => path.join(FILE_NAME).display().to_string(),
        n => format!("{} ({n} segments)", path.display()),
    }
}

/// Read a trace file, or every segment of a run directory merged in step order (see the
/// module doc). The merged trace carries the first segment's header and path.
pub fn read_run(path: &Path) -> Result<Trace, TraceError> {
    if !path.is_dir() {
        return read_trace(path);
    }
    let files = segment_files(path);
    let Some(((_, first), rest)) = files.split_first() else {
        // Lets read_trace say which file is missing, as it did before segments.
        return read_trace(&path.join(FILE_NAME));
    };
    let mut merged = read_trace(first)?;
    for (start, file) in rest {
        let next = read_trace(file)?;
        cut_at(&mut merged.records, *start);
        merged.records.push(Record::Header(next.header));
        merged.records.extend(next.records);
        merged.truncated_line = next.truncated_line.or(merged.truncated_line);
    }
    Ok(merged)
}

/// Drop what a segment recorded from step `start` on: its step records, and the exchanges of
/// the steps that were cut. Config changes and events up to `start` stay: the resumed run
/// started under them.
pub(crate) fn cut_at(records: &mut Vec<Record>, start: u64) {
    let first_cut = records
        .iter()
        .position(|r| matches!(r, Record::Step(s) if s.step >= start));
    let last_kept_step = records
        .iter()
        .take(first_cut.unwrap_or(records.len()))
        .rposition(|r| matches!(r, Record::Step(_)));
    let mut index = 0;
    records.retain(|r| {
        let after_last_step = last_kept_step.is_none_or(|k| index > k);
        index += 1;
        match r {
            Record::Step(s) => s.step < start,
            Record::Exchange(_) => !after_last_step || first_cut.is_none(),
            Record::Config(c) => c.step <= start,
            Record::Event(e) => e.step <= start,
            Record::Header(_) => true,
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::{ConfigRecord, ExchangeRecord, StepRecord};

    fn step(n: u64) -> Record {
        Record::Step(StepRecord::sample(n))
    }

    fn exchange() -> Record {
        Record::Exchange(ExchangeRecord {
            t_us: 0,
            dur_us: 0,
            sent: vec![0x80, 0x04],
            recv: None,
            pipelined: false,
            error: None,
        })
    }

    fn steps(records: &[Record]) -> Vec<u64> {
        records
            .iter()
            .filter_map(|r| match r {
                Record::Step(s) => Some(s.step),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_cut_drops_the_forgotten_steps_and_their_exchanges() {
        let mut r = vec![
            exchange(),
            step(0),
            exchange(),
            step(1),
            exchange(),
            step(2),
        ];
        r.push(exchange());
        cut_at(&mut r, 2);
        assert_eq!(steps(&r), vec![0, 1]);
        assert!(matches!(r.last(), Some(Record::Step(_))), "{r:?}");
    }

    #[test]
    fn a_cut_at_the_end_keeps_the_exit_path_and_the_boundary_config() {
        let mut r = vec![step(0), step(1), exchange()];
        r.push(Record::Config(ConfigRecord {
            step: 2,
            version: 2,
            changes: vec![],
            text: String::new(),
        }));
        let before = r.len();
        cut_at(&mut r, 2);
        assert_eq!(r.len(), before);
    }
}
