//! [`read_trace`]: load a whole `trace.jsonl` into a [`Trace`], checking every line.

use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, Weak};
use std::time::SystemTime;

use super::{ExchangeRecord, Record, StepRecord, TraceError, TraceHeader, FORMAT_VERSION};

/// A trace read back: the header and every later record in file order.
#[derive(Debug, Clone)]
pub struct Trace {
    /// The file it came from.
    pub path: PathBuf,
    /// The first line.
    pub header: TraceHeader,
    /// Everything after the header, in the order written.
    pub records: Vec<Record>,
    /// 1-based number of an unterminated last line that could not be parsed and was skipped.
    pub truncated_line: Option<usize>,
}

impl Trace {
    /// The step records, in order.
    pub fn steps(&self) -> impl Iterator<Item = &StepRecord> {
        self.records.iter().filter_map(|r| match r {
            Record::Step(s) => Some(s),
            _ => None,
        })
    }

    /// The exchange records, in order.
    pub fn exchanges(&self) -> impl Iterator<Item = &ExchangeRecord> {
        self.records.iter().filter_map(|r| match r {
            Record::Exchange(e) => Some(e),
            _ => None,
        })
    }
}

/// Read and check a whole trace.
///
/// An unterminated last line that does not parse is what a killed writer leaves behind: it is
/// skipped with a warning (and noted in [`Trace::truncated_line`]). Any other line that is not a
/// record, a missing or repeated header, or a newer format is an error naming file and line.
pub fn read_trace(path: &Path) -> Result<Trace, TraceError> {
    let mut lines = Lines::open(path)?;
    let header = read_header_line(&mut lines)?;
    // Growing the record list by doubling copied it over and over (a record is as long as
    // its line): start near its final length instead, within reason for a file that turns
    // out not to be a recording.
    let mut records = Vec::with_capacity((lines.size_hint() / AVERAGE_LINE_BYTES).min(1 << 19));
    let mut truncated_line = None;
    let mut text = Vec::new();
    while let Some(line) = lines.next_line(&mut text)? {
        if text.trim_ascii().is_empty() {
            continue;
        }
        match parse_record(path, &line, &text) {
            Ok(Record::Header(_)) => {
                return Err(lines.bad(line.number, "a second header record: traces cannot be concatenated, split the file at this line".into()));
            }
            Ok(rec) => records.push(rec),
            Err(TraceError::BadLine { message, .. }) if !line.terminated => {
                if first_warning(path) {
                    tracing::warn!(
                        "{}:{}: ignoring the unfinished last line (the recording was cut off): {message}",
                        path.display(),
                        line.number
                    );
                }
                truncated_line = Some(line.number);
            }
            Err(e) => return Err(e),
        }
    }
    Ok(Trace {
        path: path.to_path_buf(),
        header,
        records,
        truncated_line,
    })
}

/// A little under the mean line length of a recording (exchanges ~90 bytes, steps ~300).
const AVERAGE_LINE_BYTES: usize = 128;

/// [`read_trace`], with one parsed copy for every reader at a time: while any holder keeps
/// the copy read from `path`, and the file has the length and modification time it had then,
/// reading it again hands out that copy. A replay reads its recording for its plan, its link
/// and the recorded changes; this way it is parsed once.
pub fn read_trace_shared(path: &Path) -> Result<Arc<Trace>, TraceError> {
    type Entry = (PathBuf, Option<(u64, SystemTime)>, Weak<Trace>);
    static READ: Mutex<Vec<Entry>> = Mutex::new(Vec::new());
    let stamp = |p: &Path| {
        std::fs::metadata(p)
            .ok()
            .and_then(|m| Some((m.len(), m.modified().ok()?)))
    };
    let before = stamp(path);
    {
        let mut read = READ.lock().unwrap_or_else(|e| e.into_inner());
        read.retain(|(_, _, t)| t.strong_count() > 0);
        let held = read
            .iter()
            .filter(|(p, s, _)| p == path && s.is_some() && *s == before)
            .find_map(|(_, _, t)| t.upgrade());
        if let Some(t) = held {
            return Ok(t);
        }
    }
    let trace = Arc::new(read_trace(path)?);
    // Changed while it was read: not a copy to hand out again.
    if before.is_some() && stamp(path) == before {
        let mut read = READ.lock().unwrap_or_else(|e| e.into_inner());
        read.push((path.to_path_buf(), before, Arc::downgrade(&trace)));
    }
    Ok(trace)
}

/// True the first time this process warns about `path`: a replay reads its recording more
/// than once (its plan, then the link), and the person needs to be told once.
fn first_warning(path: &Path) -> bool {
    static WARNED: std::sync::Mutex<Vec<std::path::PathBuf>> = std::sync::Mutex::new(Vec::new());
    let mut warned = WARNED.lock().unwrap_or_else(|e| e.into_inner());
    if warned.iter().any(|p| p == path) {
        return false;
    }
    warned.push(path.to_path_buf());
    true
}

/// Read only the header line (cheap: stops after line 1).
pub fn read_header(path: &Path) -> Result<TraceHeader, TraceError> {
    let mut lines = Lines::open(path)?;
    read_header_line(&mut lines)
}

fn read_header_line(lines: &mut Lines) -> Result<TraceHeader, TraceError> {
    let path = lines.path.clone();
    let mut text = Vec::new();
    let first = loop {
        match lines.next_line(&mut text)? {
            None => return Err(TraceError::Empty { path }),
            Some(_) if text.trim_ascii().is_empty() => continue,
            Some(l) => break l,
        }
    };
    // Check the version before the fields, so a newer file says "upgrade" rather than
    // complaining about a field it does not know.
    if let Ok(v) = serde_json::from_slice::<serde_json::Value>(&text) {
        if let Some(found) = v.get("format").and_then(serde_json::Value::as_u64) {
            if found > u64::from(FORMAT_VERSION) {
                return Err(TraceError::NewerFormat {
                    path,
                    found: u32::try_from(found).unwrap_or(u32::MAX),
                });
            }
        }
    }
    match parse_record(&path, &first, &text)? {
        Record::Header(h) => Ok(h),
        _ => Err(lines.bad(
            first.number,
            "the first record must be the header (\"kind\":\"header\"): is this a trace.jsonl?"
                .into(),
        )),
    }
}

fn parse_record(path: &Path, line: &Line, text: &[u8]) -> Result<Record, TraceError> {
    if let Some(rec) = parse_common(text) {
        return Ok(rec);
    }
    let bad = |message: String| TraceError::BadLine {
        path: path.to_path_buf(),
        line: line.number,
        message,
    };
    let text = std::str::from_utf8(text).map_err(|e| bad(format!("not UTF-8 text ({e})")))?;
    serde_json::from_str::<Record>(text).map_err(|e| {
        // serde_json says "at line 1 column N" of the single line it saw; keep the column only.
        let what = e.to_string();
        let what = what
            .rsplit_once(" at line ")
            .map_or(what.as_str(), |(w, _)| w)
            .to_string();
        let kind = if e.is_syntax() || e.is_eof() {
            "not a JSON object"
        } else {
            "not a trace record"
        };
        bad(format!(
            "{kind} (column {}: {what}): {}",
            e.column(),
            excerpt(text)
        ))
    })
}

/// The exchange and step lines the writer makes, parsed straight into their record.
///
/// A `"kind"`-tagged [`Record`] is parsed by buffering the whole object into a generic tree
/// first (the tag could come last); that was most of the time of reading a recording. The
/// writer puts the tag first, so a line that starts with an exchange's or a step's tag and
/// holds no second `"kind"` (a duplicate tag is an error for the tagged parse) and no escape
/// (which could spell one) reads the same either way: the record's own fields, the tag
/// ignored as any unknown field is. `None`: any other line, or one that does not parse,
/// which the tagged parse then reads or explains.
fn parse_common(text: &[u8]) -> Option<Record> {
    const EXCHANGE: &[u8] = br#"{"kind":"exchange","#;
    const STEP: &[u8] = br#"{"kind":"step","#;
    // A part `kind` between two quotes is the text `"kind"`, which holds no quote itself.
    let plain = |rest: &[u8]| {
        memchr::memchr(b'\\', rest).is_none() && memchr::memmem::find(rest, br#""kind""#).is_none()
    };
    if let Some(rest) = text.strip_prefix(EXCHANGE) {
        if plain(rest) {
            return serde_json::from_slice(text).ok().map(Record::Exchange);
        }
    } else if let Some(rest) = text.strip_prefix(STEP) {
        if plain(rest) {
            return serde_json::from_slice(text).ok().map(Record::Step);
        }
    }
    None
}

/// The start of a bad line, for the error message.
fn excerpt(text: &str) -> String {
    let cut: String = text.chars().take(60).collect();
    if cut.len() < text.len() {
        format!("{cut:?}…")
    } else {
        format!("{cut:?}")
    }
}

/// Where a line read into the caller's buffer was.
struct Line {
    number: usize,
    terminated: bool,
}

/// Byte lines (not `String`s: a damaged file may hold invalid UTF-8 and must not panic).
struct Lines {
    path: PathBuf,
    reader: BufReader<File>,
    number: usize,
}

impl Lines {
    fn open(path: &Path) -> Result<Self, TraceError> {
        let file = File::open(path).map_err(|source| TraceError::Io {
            action: "cannot read",
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            reader: BufReader::with_capacity(256 * 1024, file),
            number: 0,
        })
    }

    /// The file's length, or 0 when unknown.
    fn size_hint(&self) -> usize {
        self.reader
            .get_ref()
            .metadata()
            .map_or(0, |m| usize::try_from(m.len()).unwrap_or(0))
    }

    /// Read the next line into `text` (its end of line removed), reusing its allocation.
    fn next_line(&mut self, text: &mut Vec<u8>) -> Result<Option<Line>, TraceError> {
        text.clear();
        // A single line longer than this is not something the writer produces; refuse it rather
        // than reading an arbitrary file into memory.
        const MAX_LINE: u64 = 64 * 1024 * 1024;
        let n = (&mut self.reader)
            .take(MAX_LINE)
            .read_until(b'\n', text)
            .map_err(|source| TraceError::Io {
                action: "cannot read",
                path: self.path.clone(),
                source,
            })?;
        if n == 0 {
            return Ok(None);
        }
        self.number += 1;
        let terminated = text.last() == Some(&b'\n');
        if terminated {
            text.pop();
            if text.last() == Some(&b'\r') {
                text.pop();
            }
        } else if n as u64 == MAX_LINE {
            return Err(self.bad(self.number, format!("line longer than {MAX_LINE} bytes")));
        }
        Ok(Some(Line {
            number: self.number,
            terminated,
        }))
    }

    fn bad(&self, line: usize, message: String) -> TraceError {
        TraceError::BadLine {
            path: self.path.clone(),
            line,
            message,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::TraceEvent;
    use crate::trace::{TraceHeader, TraceWriter};
    use nxt_common::link_kind::LinkKind;

    fn step(n: u64) -> StepRecord {
        StepRecord {
            step: n,
            t_us: n * 250_000,
            left_bumper: n.is_multiple_of(3),
            right_bumper: false,
            sonar_cm: 42,
            left_tacho: 10 * n as i32,
            right_tacho: -3,
            left_delta: 10,
            right_delta: 0,
            state: (n % 4) as usize,
            action: 3,
            reward: 0.1 * n as f64,
            config_version: 0,
            period_us: 250_000,
            observe_us: 1_200,
            gap_us: None,
            pose: Some([35.0, 35.5, 1.25]),
        }
    }

    /// The sample trace in a directory of its own (kept while the first is held).
    fn sample_trace() -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("trace.jsonl");
        write_sample(&p);
        (dir, p)
    }

    fn write_sample(path: &Path) {
        let h = TraceHeader::new("wander1", "x = 1\n", "sim", LinkKind::Sim, 3);
        let w = TraceWriter::create(path, &h).unwrap();
        for n in 0..3 {
            w.exchange(n * 10, &[0x00, 0x07, n as u8], Some(&[0x02, 0x07, 0x00]))
                .unwrap();
            w.exchange(n * 10 + 1, &[0x80, 0x04, 0x02], None).unwrap();
            w.step(&step(n)).unwrap();
        }
        w.config_change(2, 1, &["alpha 0.1 -> 0.2".into()], "alpha = 0.2\n")
            .unwrap();
        w.event(2, TraceEvent::Stop, "ctrl-c").unwrap();
    }

    #[test]
    fn what_is_written_is_read_back() {
        let (_dir, p) = sample_trace();
        let t = read_trace(&p).unwrap();
        assert_eq!(t.header.task, "wander1");
        assert_eq!(t.header.format, FORMAT_VERSION);
        assert_eq!(t.steps().count(), 3);
        assert_eq!(t.exchanges().count(), 6);
        assert_eq!(t.steps().nth(2), Some(&step(2)));
        assert_eq!(t.exchanges().nth(1).unwrap().recv, None);
        assert!(matches!(t.records.last(), Some(Record::Event(e)) if e.kind == TraceEvent::Stop));
        assert_eq!(t.truncated_line, None);
        assert_eq!(read_header(&p).unwrap(), t.header);
    }

    #[test]
    fn step_is_on_disk_before_the_writer_is_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let (p, w) = TraceWriter::sample(dir.path(), 3);
        w.exchange(1, &[0x00, 0x0b], Some(&[0x02, 0x0b, 0x00, 0x40, 0x1f]))
            .unwrap();
        w.step(&step(0)).unwrap();
        // The writer is still alive: what a crash right now would leave behind.
        let t = read_trace(&p).unwrap();
        assert_eq!(t.steps().count(), 1);
        assert_eq!(t.exchanges().count(), 1);
        drop(w);
    }

    #[test]
    fn a_cut_off_last_line_is_tolerated() {
        let (_dir, p) = sample_trace();
        let full = std::fs::read(&p).unwrap();
        // Cut in the middle of the last line.
        let cut = full.len() - 10;
        std::fs::write(&p, &full[..cut]).unwrap();
        let t = read_trace(&p).unwrap();
        let lines = full.iter().filter(|&&b| b == b'\n').count();
        assert_eq!(t.truncated_line, Some(lines));
        assert!(!matches!(t.records.last(), Some(Record::Event(_))));
    }

    #[test]
    fn a_garbage_line_names_its_line_number() {
        let (_dir, p) = sample_trace();
        let text = std::fs::read_to_string(&p).unwrap();
        let mut lines: Vec<&str> = text.lines().collect();
        lines.insert(4, "this is not json");
        std::fs::write(&p, lines.join("\n") + "\n").unwrap();
        let e = read_trace(&p).unwrap_err().to_string();
        assert!(e.contains("trace.jsonl:5: not a JSON object"), "{e}");
    }

    #[test]
    fn a_garbage_last_line_with_newline_is_an_error() {
        let (_dir, p) = sample_trace();
        let mut bytes = std::fs::read(&p).unwrap();
        bytes.extend_from_slice(b"{\"kind\":\"step\"}\n");
        std::fs::write(&p, &bytes).unwrap();
        let e = read_trace(&p).unwrap_err().to_string();
        assert!(e.contains("not a trace record"), "{e}");
        assert!(e.contains("missing field"), "{e}");
    }

    #[test]
    fn telegram_hex_reads_the_same_on_every_path_and_bad_hex_is_named() {
        let (_dir, p) = sample_trace();
        let head = std::fs::read_to_string(&p).unwrap();
        let head = head.lines().next().unwrap().to_string();
        let read = |line: &str| {
            std::fs::write(&p, format!("{head}\n{line}\n")).unwrap();
            read_trace(&p).map(|t| t.exchanges().next().cloned())
        };
        let want = Some(ExchangeRecord {
            t_us: 5,
            dur_us: 0,
            sent: vec![0x00, 0x0b],
            recv: Some(vec![0x02, 0x0b, 0x00]),
            pipelined: false,
            error: None,
        });
        // The writer's layout (the fast path), the tag last (the tagged path), an escaped
        // digit (the tagged path, an unescaped copy of the text), and upper case.
        for line in [
            r#"{"kind":"exchange","t_us":5,"sent":"000b","recv":"020b00"}"#,
            r#"{"t_us":5,"sent":"000b","recv":"020b00","kind":"exchange"}"#,
            r#"{"kind":"exchange","t_us":5,"sent":"000\u0062","recv":"020b00"}"#,
            r#"{"kind":"exchange","t_us":5,"sent":"000B","recv":"020B00"}"#,
        ] {
            assert_eq!(read(line).unwrap(), want, "{line}");
        }
        let none = read(r#"{"kind":"exchange","t_us":5,"sent":"000b","recv":null}"#).unwrap();
        assert_eq!(none.unwrap().recv, None);
        for (line, says) in [
            (
                r#"{"kind":"exchange","t_us":5,"sent":"0x0b","recv":null}"#,
                "bad hex \"0x0b\"",
            ),
            (
                r#"{"kind":"exchange","t_us":5,"sent":"000","recv":null}"#,
                "bad hex \"000\"",
            ),
            (
                r#"{"kind":"exchange","t_us":5,"sent":11,"recv":null}"#,
                "expected a hex string",
            ),
            (
                r#"{"kind":"exchange","t_us":5,"sent":"00","recv":7}"#,
                "expected a hex string",
            ),
        ] {
            let e = read(line).unwrap_err().to_string();
            assert!(
                e.contains("trace.jsonl:2: not a trace record") && e.contains(says),
                "{e}"
            );
        }
    }

    #[test]
    fn header_problems_are_clear() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.jsonl");
        std::fs::write(&p, "").unwrap();
        assert!(matches!(read_trace(&p), Err(TraceError::Empty { .. })));
        std::fs::write(
            &p,
            "{\"kind\":\"event\",\"step\":0,\"event\":\"x\",\"detail\":\"\"}\n",
        )
        .unwrap();
        let e = read_trace(&p).unwrap_err().to_string();
        assert!(
            e.contains("t.jsonl:1: the first record must be the header"),
            "{e}"
        );
        std::fs::write(&p, "{\"kind\":\"header\",\"format\":9}\n").unwrap();
        let e = read_trace(&p).unwrap_err().to_string();
        assert!(e.contains("trace format 9 is newer"), "{e}");
        std::fs::write(&p, [0xff, 0xfe, b'\n']).unwrap();
        let e = read_trace(&p).unwrap_err().to_string();
        assert!(e.contains("t.jsonl:1: not UTF-8"), "{e}");
        let missing = dir.path().join("nope.jsonl");
        let e = read_trace(&missing).unwrap_err().to_string();
        assert!(e.starts_with("cannot read "), "{e}");
    }

    #[test]
    fn write_failures_name_the_file() {
        let h = TraceHeader::new("wander1", "", "sim", LinkKind::Sim, 3);
        let dir = tempfile::tempdir().unwrap();
        let nowhere = dir.path().join("no-such-dir").join("trace.jsonl");
        let e = TraceWriter::create(&nowhere, &h).unwrap_err().to_string();
        assert!(
            e.starts_with("cannot create ") && e.contains("no-such-dir"),
            "{e}"
        );
        if cfg!(target_os = "linux") {
            // The header is flushed at once, so a full disk shows up at creation.
            let e = TraceWriter::create(Path::new("/dev/full"), &h).unwrap_err();
            assert!(matches!(e, TraceError::Io { .. }), "{e}");
            let e = e.into_io().to_string();
            assert!(e.contains("cannot write to /dev/full"), "{e}");
        }
    }

    #[test]
    fn a_second_header_is_refused() {
        let (_dir, p) = sample_trace();
        let once = std::fs::read_to_string(&p).unwrap();
        std::fs::write(&p, once.clone() + &once).unwrap();
        let e = read_trace(&p).unwrap_err().to_string();
        assert!(e.contains("a second header"), "{e}");
    }
}
