//! [`TraceWriter`]: appends records to a `trace.jsonl`, shared (cheaply cloned) by the run loop
//! and the [`crate::link::RecordingLink`] so both write into one ordered file.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};

use super::{
    ConfigRecord, EventRecord, ExchangeRecord, Record, StepRecord, TraceError, TraceEvent,
    TraceHeader,
};

/// Writes a trace, one JSON object per line. Clones share the same file.
///
/// Lines are buffered; [`TraceWriter::step`], [`TraceWriter::config_change`],
/// [`TraceWriter::event`] and [`TraceWriter::flush`] push them to the OS, and the last clone
/// flushes on drop.
#[derive(Debug, Clone)]
pub struct TraceWriter {
    inner: Arc<Mutex<Inner>>,
}

#[derive(Debug)]
struct Inner {
    out: BufWriter<File>,
    path: PathBuf,
    /// Reused line buffer, so a record costs no allocation once warmed up.
    line: Vec<u8>,
}

impl Drop for Inner {
    fn drop(&mut self) {
        if let Err(e) = self.out.flush() {
            tracing::warn!("could not flush trace {}: {e}", self.path.display());
        }
    }
}

impl TraceWriter {
    /// Create (or truncate) `path` and write the header line.
    pub fn create(path: &Path, header: &TraceHeader) -> Result<Self, TraceError> {
        let file = File::create(path).map_err(|source| TraceError::Io {
            action: "cannot create",
            path: path.to_path_buf(),
            source,
        })?;
        let writer = Self {
            inner: Arc::new(Mutex::new(Inner {
                out: BufWriter::with_capacity(64 * 1024, file),
                path: path.to_path_buf(),
                line: Vec::with_capacity(512),
            })),
        };
        writer.write(&Record::Header(header.clone()), true)?;
        Ok(writer)
    }

    /// The file being written.
    pub fn path(&self) -> PathBuf {
        self.lock().path.clone()
    }

    /// Record one exchange: `received` is the reply, `None` for a no-reply telegram.
    pub fn exchange(
        &self,
        t_us: u64,
        sent: &[u8],
        received: Option<&[u8]>,
    ) -> Result<(), TraceError> {
        self.exchange_record(&ExchangeRecord {
            t_us,
            dur_us: 0,
            sent: sent.to_vec(),
            recv: received.map(<[u8]>::to_vec),
            pipelined: false,
            error: None,
        })
    }

    /// Record one exchange with all its fields (duration, batch flag, error).
    pub fn exchange_record(&self, rec: &ExchangeRecord) -> Result<(), TraceError> {
        self.write(&Record::Exchange(rec.clone()), false)
    }

    /// Record a step and flush, so a crash loses at most the step in progress.
    pub fn step(&self, rec: &StepRecord) -> Result<(), TraceError> {
        self.write(&Record::Step(rec.clone()), true)
    }

    /// Record a live config change (flushed).
    pub fn config_change(
        &self,
        step: u64,
        version: u32,
        changes: &[String],
        text: &str,
    ) -> Result<(), TraceError> {
        let rec = ConfigRecord {
            step,
            version,
            changes: changes.to_vec(),
            text: text.to_string(),
        };
        self.write(&Record::Config(rec), true)
    }

    /// Record an event such as `reconnect` or `stop` (flushed).
    pub fn event(&self, step: u64, kind: TraceEvent, detail: &str) -> Result<(), TraceError> {
        self.write(&Record::Event(EventRecord::new(step, kind, detail)), true)
    }

    /// Push buffered lines to the OS.
    pub fn flush(&self) -> Result<(), TraceError> {
        let mut g = self.lock();
        let Inner { out, path, .. } = &mut *g;
        out.flush().map_err(|source| TraceError::Io {
            action: "cannot write to",
            path: path.clone(),
            source,
        })
    }

    fn write(&self, rec: &Record, flush: bool) -> Result<(), TraceError> {
        let mut g = self.lock();
        let Inner { out, path, line } = &mut *g;
        line.clear();
        // Serializing plain records into memory cannot fail (no maps with non-string keys, no
        // non-finite floats are rejected by serde_json: they become null); keep the error anyway.
        serde_json::to_writer(&mut *line, rec).map_err(|e| TraceError::Io {
            action: "cannot encode a record for",
            path: path.clone(),
            source: std::io::Error::other(e),
        })?;
        line.push(b'\n');
        let io = |source| TraceError::Io {
            action: "cannot write to",
            path: path.clone(),
            source,
        };
        out.write_all(line).map_err(io)?;
        if flush {
            out.flush().map_err(|source| TraceError::Io {
                action: "cannot write to",
                path: path.clone(),
                source,
            })?;
        }
        Ok(())
    }

    /// A poisoned lock only means another thread panicked mid-write; the file is still ours.
    fn lock(&self) -> MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }
}

#[cfg(test)]
impl TraceWriter {
    /// A trace for tests: `dir/trace.jsonl`, headed as a wander1 run on the sim with `seed`.
    pub(crate) fn sample(dir: &Path, seed: u64) -> (PathBuf, Self) {
        let p = dir.join("trace.jsonl");
        let h = TraceHeader::new("wander1", "", "sim", crate::link::LinkKind::Sim, seed);
        let w = Self::create(&p, &h).unwrap();
        (p, w)
    }
}
