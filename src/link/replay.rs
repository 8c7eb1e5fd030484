//! The replay link: a recorded `trace.jsonl` standing in for the brick. Each telegram the
//! program sends is compared with the next recorded exchange and answered with the recorded
//! reply (or the recorded link error); the first mismatch fails with
//! [`LinkError::ReplayDiverged`], running past the recording with [`LinkError::ReplayEnded`].
//!
//! It owns the matching and the clock positioning only; reading the file is
//! [`crate::trace::read_trace`]'s job. Key type: [`ReplayLink`].
//!
//! Reopening continues: the run loop reconnects after a lost link by asking its
//! [`ReplayConnector`] for the link again, and the recording continues after the recorded
//! failure, so every link one connector opens starts where the previous one stopped (the
//! connector holds the position). [`ReplayLink::open`] on its own starts from the first
//! exchange.
//!
//! Why the clock is moved: after each exchange the link does `clock.sleep_until(t_us)` with
//! the recorded completion time. On the virtual clock (`--speed max`) that puts simulated time
//! exactly where the recording had it, so timing-dependent code (step periods, timeouts) takes
//! the same decisions; on a wall clock it replays at the recorded pace.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use super::{Connector, Link, LinkError, LinkKind, OpenOptions};
use crate::clock::SharedClock;
use crate::trace::{
    hex_spaced, read_trace, read_trace_shared, ExchangeRecord, Record, Trace, TraceError,
    TraceHeader,
};

/// How many bytes of a telegram a divergence message shows.
const SHOW_BYTES: usize = 16;

/// Open `file` (or the `trace.jsonl` in a run directory) as a link, from its first exchange.
pub fn open(file: &Path, opts: &OpenOptions) -> Result<Box<dyn Link>, LinkError> {
    let file = crate::trace::resolve_path(file);
    Ok(Box::new(
        ReplayLink::open(&file, opts.clock.clone())?.until_step(opts.replay_steps),
    ))
}

/// Opens replay links on one recording for a run; each continues where the last one stopped.
#[derive(Debug)]
pub struct ReplayConnector {
    file: PathBuf,
    clock: SharedClock,
    /// The next exchange to answer, shared with the links this connector opened.
    next: Arc<AtomicUsize>,
    /// The steps the run replays ([`OpenOptions::replay_steps`]).
    until_step: Option<u64>,
    /// The recording, read once for every link opened and for the recorded changes.
    parsed: std::sync::OnceLock<Arc<Script>>,
}

impl ReplayConnector {
    /// The recording, read on first use.
    fn script(&self) -> Result<Arc<Script>, TraceError> {
        if let Some(t) = self.parsed.get() {
            return Ok(t.clone());
        }
        let t = Arc::new(Script::new(read_trace_shared(&self.file)?));
        Ok(self.parsed.get_or_init(|| t).clone())
    }

    /// A connector for `file` (or the `trace.jsonl` in a run directory) on `opts`' clock.
    pub fn new(file: &Path, opts: &OpenOptions) -> Self {
        Self {
            file: crate::trace::resolve_path(file),
            clock: opts.clock.clone(),
            next: Arc::new(AtomicUsize::new(0)),
            until_step: opts.replay_steps,
            parsed: std::sync::OnceLock::new(),
        }
    }
}

impl Connector for ReplayConnector {
    fn open(&mut self, _seed: u64) -> Result<Box<dyn Link>, LinkError> {
        let script = self.script().map_err(|e| trace_error(&self.file, e))?;
        Ok(Box::new(
            ReplayLink::from_script(&self.file, script, self.clock.clone(), self.next.clone())
                .until_step(self.until_step),
        ))
    }

    fn kind(&self) -> LinkKind {
        LinkKind::Replay
    }

    fn supports_virtual_time(&self) -> bool {
        true
    }

    fn remakes_lost_steps(&self) -> bool {
        // The recording is still there to be played again.
        true
    }

    fn sense_to_act(&self, link: &mut dyn Link) -> Option<Duration> {
        link.as_any_mut()?
            .downcast_mut::<ReplayLink>()?
            .recorded_gap()
    }

    fn recorded_changes(&self) -> Option<crate::trace::RecordedChanges> {
        // Unreadable here means unreadable for `open` too, which says why.
        self.script()
            .ok()
            .map(|s| crate::trace::RecordedChanges::from_trace(&s.trace))
    }
}

/// A recording arranged for answering: where its exchanges are, the step each belongs to and
/// that step's recorded sense-to-act gap. The links one connector opens share it.
#[derive(Debug)]
struct Script {
    trace: Arc<Trace>,
    /// Where each exchange is in `trace.records`.
    exchanges: Vec<usize>,
    /// For each exchange, the step it belongs to (the run's numbering: one past the step
    /// record before it).
    steps_before: Vec<u64>,
    /// For each exchange, the sense-to-act gap its step reported, µs.
    gaps: Vec<Option<u64>>,
    /// One past the last step recorded (the run's numbering).
    recorded_steps: u64,
    pipelined: bool,
}

impl Script {
    fn new(trace: Arc<Trace>) -> Self {
        let mut exchanges = Vec::new();
        let mut steps_before = Vec::new();
        // Step numbers are the run's: a resumed segment's first step is not 0.
        let mut steps = trace
            .records
            .iter()
            .find_map(|r| match r {
                Record::Step(s) => Some(s.step),
                _ => None,
            })
            .unwrap_or(0);
        // A step recorded twice (remade after a lost link) reports its last gap.
        let mut gap_of = std::collections::HashMap::new();
        let mut pipelined = false;
        for (at, rec) in trace.records.iter().enumerate() {
            match rec {
                Record::Exchange(x) => {
                    exchanges.push(at);
                    steps_before.push(steps);
                    pipelined |= x.pipelined;
                }
                Record::Step(s) => {
                    if let Some(g) = s.gap_us {
                        gap_of.insert(s.step, g);
                    }
                    steps = s.step.saturating_add(1);
                }
                _ => {}
            }
        }
        let gaps = steps_before
            .iter()
            .map(|s| gap_of.get(s).copied())
            .collect();
        Self {
            trace,
            exchanges,
            steps_before,
            gaps,
            recorded_steps: steps,
            pipelined,
        }
    }

    /// Exchange `i`, in recording order.
    fn exchange(&self, i: usize) -> Option<&ExchangeRecord> {
        match self.trace.records.get(*self.exchanges.get(i)?)? {
            Record::Exchange(x) => Some(x),
            _ => None,
        }
    }

    fn len(&self) -> usize {
        self.exchanges.len()
    }
}

/// A recording played back as a link.
#[derive(Debug)]
pub struct ReplayLink {
    path: PathBuf,
    script: Arc<Script>,
    next: usize,
    clock: SharedClock,
    /// Where `next` is published for the connector (a reopened link continues from it).
    cursor: Arc<AtomicUsize>,
    /// The steps this replay runs (see [`Self::until_step`]).
    until_step: Option<u64>,
    /// The divergence or end met; every later exchange fails with it again, so a clean-up
    /// telegram (motors off) after the failure does not report a second, different mismatch.
    stopped: Option<LinkError>,
}

impl ReplayLink {
    /// Read `file` and get ready to answer from its first exchange.
    pub fn open(file: &Path, clock: SharedClock) -> Result<Self, LinkError> {
        let trace = read_trace(file).map_err(|e| trace_error(file, e))?;
        Ok(Self::from_script(
            file,
            Arc::new(Script::new(Arc::new(trace))),
            clock,
            Arc::new(AtomicUsize::new(0)),
        ))
    }

    /// Answer from `script` (read from `file`), from exchange `cursor` on, publishing the
    /// position there.
    fn from_script(
        file: &Path,
        script: Arc<Script>,
        clock: SharedClock,
        cursor: Arc<AtomicUsize>,
    ) -> Self {
        let next = cursor.load(Ordering::SeqCst).min(script.len());
        if next > 0 {
            tracing::info!(
                "replay of {} reopened: continuing at exchange {} of {}",
                file.display(),
                next + 1,
                script.len()
            );
        } else {
            tracing::info!(
                "replaying {}: {} exchanges, {} steps, recorded on {}",
                file.display(),
                script.len(),
                script.recorded_steps,
                script.trace.header.link
            );
        }
        Self {
            path: file.to_path_buf(),
            script,
            next,
            clock,
            cursor,
            until_step: None,
            stopped: None,
        }
    }

    /// The recording's header (task, seed, config, the link it was recorded on).
    pub fn header(&self) -> &TraceHeader {
        &self.script.trace.header
    }

    /// Exchanges answered so far.
    pub fn position(&self) -> usize {
        self.next
    }

    /// Exchanges in the recording.
    pub fn len(&self) -> usize {
        self.script.len()
    }

    /// True when the recording holds no exchange at all.
    pub fn is_empty(&self) -> bool {
        self.script.len() == 0
    }

    /// The sense-to-act gap the recording reported for the step whose exchanges were just
    /// answered: what the live run's brick measured, so the replay reports the same.
    pub fn recorded_gap(&self) -> Option<Duration> {
        let answered = self.next.checked_sub(1)?;
        let us = (*self.script.gaps.get(answered)?)?;
        Some(Duration::from_micros(us))
    }

    /// Answer only up to step `n`: from there on the recording's exchanges belong to a longer
    /// run or to its own way out, and the program's way out is accepted (see [`Self::take`]).
    pub fn until_step(mut self, n: Option<u64>) -> Self {
        self.until_step = n;
        self
    }

    /// Check `telegram` against the next recorded exchange and move past it. `None`: the
    /// telegram was accepted without a recorded answer (a no-reply telegram after the steps
    /// this replay runs, such as the closing motors-off).
    fn take(&mut self, telegram: &[u8]) -> Result<Option<usize>, LinkError> {
        if let Some(e) = &self.stopped {
            // Past the end, the run's way out (motors off) is accepted as after the replayed
            // steps; after a divergence nothing is, so no second, different mismatch appears.
            let way_out = telegram.first().is_some_and(|t| t & 0x80 != 0)
                || status_only_reply(telegram).is_some();
            if matches!(e, LinkError::ReplayEnded(_)) && way_out {
                return Ok(None);
            }
            return Err(same_error(e));
        }
        let result = self.matching(telegram);
        if let Err(e) = &result {
            self.stopped = Some(same_error(e));
        }
        result
    }

    /// True when exchange `i` comes after the steps this replay runs.
    fn after_replayed_steps(&self, i: usize) -> bool {
        self.until_step.is_some_and(|n| {
            // Past the last exchange, the step is where the recording ends.
            let step = self.script.steps_before.get(i).copied();
            step.unwrap_or(self.script.recorded_steps) >= n
        })
    }

    fn matching(&mut self, telegram: &[u8]) -> Result<Option<usize>, LinkError> {
        let i = self.next;
        let script = &*self.script;
        let rec = script.exchange(i);
        if rec.is_some_and(|r| r.sent == telegram) {
            self.next += 1;
            self.cursor.store(self.next, Ordering::SeqCst);
            return Ok(Some(i));
        }
        let no_reply = telegram.first().is_some_and(|t| t & 0x80 != 0);
        if self.after_replayed_steps(i) {
            if no_reply || status_only_reply(telegram).is_some() {
                tracing::debug!(
                    "replay: {} after the replayed steps, accepted",
                    hex_spaced(telegram, SHOW_BYTES)
                );
                return Ok(None);
            }
            return Err(LinkError::ReplayEnded(format!(
                "the replay ran its {} steps and the program then asked the brick for a reply the recording does not hold: {}",
                self.until_step.unwrap_or(0),
                hex_spaced(telegram, SHOW_BYTES)
            )));
        }
        let Some(rec) = rec else {
            return Err(LinkError::ReplayEnded(format!(
                "all {} recorded exchanges of {} were used (the recording holds {} whole steps) and the program sent another: {}; replay at most {2} steps (--steps) or record a longer run",
                script.len(),
                self.path.display(),
                script.recorded_steps,
                hex_spaced(telegram, SHOW_BYTES)
            )));
        };
        let step = script.steps_before.get(i).copied().unwrap_or(0);
        if step >= script.recorded_steps {
            // The recording's own way out (its motors-off after its last step): the program
            // wants more steps than were recorded.
            return Err(LinkError::ReplayEnded(format!(
                "{} ends at step {} and the program went on: replay at most {1} steps (--steps)",
                self.path.display(),
                script.recorded_steps,
            )));
        }
        let at = rec
            .sent
            .iter()
            .zip(telegram)
            .position(|(a, b)| a != b)
            .unwrap_or(rec.sent.len().min(telegram.len()));
        Err(LinkError::ReplayDiverged(format!(
            "replay diverged at exchange {} (step {}): expected {}, sent {} (first difference at byte {at}); the program is not doing what the recording did: same --task, --seed and config as the recording ({}, seed {})?",
            i + 1,
            step,
            hex_spaced(&rec.sent, SHOW_BYTES),
            hex_spaced(telegram, SHOW_BYTES),
            script.trace.header.task,
            script.trace.header.seed,
        )))
    }

    /// The recorded outcome of exchange `i`, with the clock moved to its completion time;
    /// without one (a telegram accepted after the replayed steps) what a brick says to it.
    fn answer(&self, i: Option<usize>, telegram: &[u8]) -> Result<Option<Vec<u8>>, LinkError> {
        let Some(rec) = i.and_then(|i| self.script.exchange(i)) else {
            return Ok(status_only_reply(telegram));
        };
        self.clock.sleep_until(Duration::from_micros(rec.t_us));
        match &rec.error {
            Some(e) => Err(e.to_link_error()),
            None => Ok(rec.recv.clone()),
        }
    }
}

/// The success reply of a reply-required command whose reply is a status alone (the
/// closing SETOUTPUTSTATE of a run's way out, say): after the replayed steps, the replay
/// answers it as any brick would, so the way out of a shortened replay is not a failure.
fn status_only_reply(telegram: &[u8]) -> Option<Vec<u8>> {
    let decoded = nxt_protocol::decode_request(telegram).ok()?;
    let op = telegram.get(1).copied()?;
    (decoded.reply_required && decoded.request.reply_len() == Some(3)).then(|| vec![0x02, op, 0x00])
}

/// A copy of a divergence or end error (`LinkError` is not `Clone`).
fn same_error(e: &LinkError) -> LinkError {
    match e {
        LinkError::ReplayEnded(m) => LinkError::ReplayEnded(m.clone()),
        other => LinkError::ReplayDiverged(match other {
            LinkError::ReplayDiverged(m) => m.clone(),
            _ => other.to_string(),
        }),
    }
}

/// An unusable recording is reported as `NotFound` (no usable brick behind the selector):
/// it is not transient, so the run loop does not retry it, and its message is ours alone.
fn trace_error(file: &Path, e: TraceError) -> LinkError {
    match e {
        TraceError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            LinkError::NotFound(format!(
                "no recording at {}: give the path of a trace.jsonl (a run directory holds one)",
                file.display()
            ))
        }
        other => LinkError::NotFound(format!("cannot replay {other}")),
    }
}

impl Link for ReplayLink {
    fn exchange(&mut self, telegram: &[u8]) -> Result<Option<Vec<u8>>, LinkError> {
        let i = self.take(telegram)?;
        self.answer(i, telegram)
    }

    fn exchange_pipelined(
        &mut self,
        telegrams: &[Vec<u8>],
    ) -> Result<Vec<Option<Vec<u8>>>, LinkError> {
        // Match the whole batch first: a recorded batch failure is recorded on every telegram
        // of the batch, so the batch fails as one, as it did when recorded.
        let taken: Vec<Option<usize>> = telegrams
            .iter()
            .map(|t| self.take(t))
            .collect::<Result<_, _>>()?;
        taken
            .into_iter()
            .zip(telegrams)
            .map(|(i, t)| self.answer(i, t))
            .collect()
    }

    fn can_pipeline(&self) -> bool {
        self.script.pipelined
    }

    fn kind(&self) -> LinkKind {
        LinkKind::Replay
    }

    fn max_iomap_read(&self) -> u16 {
        recorded_iomap_clamp(self.header())
    }

    fn request_jitter(&self) -> Duration {
        // The recorded link's, so the replayed run times its reads as the recorded one did.
        let header = self.header();
        match (header.link_kind, &header.link_model) {
            (LinkKind::Sim, Some(m)) => m
                .parse::<crate::sim::link_model::LinkModelKind>()
                .map_or(LinkKind::Bluetooth.request_jitter(), |k| k.request_jitter()),
            (kind, _) => kind.request_jitter(),
        }
    }

    fn as_any_mut(&mut self) -> Option<&mut dyn std::any::Any> {
        Some(self)
    }

    fn describe(&self) -> String {
        format!(
            "replay {} (recorded on {})",
            self.path.display(),
            self.header().link
        )
    }
}

/// The READ IO MAP clamp of the link a trace was recorded on, so a replayed run plans its
/// reads exactly as the recorded one did (a sim brick serves USB unless its model is bluetooth).
fn recorded_iomap_clamp(header: &TraceHeader) -> u16 {
    match header.link_kind {
        LinkKind::Usb => LinkKind::Usb.max_iomap_read(),
        LinkKind::Sim if header.link_model.as_deref() != Some("bluetooth") => {
            LinkKind::Usb.max_iomap_read()
        }
        _ => LinkKind::Bluetooth.max_iomap_read(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::VirtualClock;
    use crate::trace::{ExchangeRecord, RecordedError, StepRecord, TraceWriter};

    fn step(n: u64) -> StepRecord {
        StepRecord {
            config_version: 0,
            ..StepRecord::sample(n)
        }
    }

    fn sample(dir: &Path) -> PathBuf {
        let (p, w) = TraceWriter::sample(dir, 5);
        w.exchange(1_000, &[0x00, 0x07, 0x00], Some(&[0x02, 0x07, 0x00, 0x01]))
            .unwrap();
        w.step(&step(0)).unwrap();
        w.exchange(251_000, &[0x80, 0x04, 0x02, 0x32], None)
            .unwrap();
        w.exchange_record(&ExchangeRecord {
            t_us: 260_000,
            dur_us: 9_000,
            sent: vec![0x00, 0x07, 0x00],
            recv: None,
            pipelined: false,
            error: Some(RecordedError::from_link_error(&LinkError::Timeout {
                timeout: Duration::from_millis(9),
                what: "GETINPUTVALUES".into(),
            })),
        })
        .unwrap();
        w.step(&step(1)).unwrap();
        p
    }

    #[test]
    fn answers_from_the_recording_and_moves_the_clock() {
        let dir = tempfile::tempdir().unwrap();
        let p = sample(dir.path());
        let clock = VirtualClock::shared();
        let mut link = ReplayLink::open(&p, clock.clone()).unwrap();
        assert_eq!(link.kind(), LinkKind::Replay);
        assert_eq!(link.header().seed, 5);
        assert_eq!(
            link.exchange(&[0x00, 0x07, 0x00]).unwrap(),
            Some(vec![0x02, 0x07, 0x00, 0x01])
        );
        assert_eq!(clock.now(), Duration::from_millis(1));
        assert_eq!(link.exchange(&[0x80, 0x04, 0x02, 0x32]).unwrap(), None);
        let e = link.exchange(&[0x00, 0x07, 0x00]).unwrap_err();
        assert!(matches!(e, LinkError::Timeout { .. }), "{e}");
        assert_eq!(clock.now(), Duration::from_millis(260));
        let e = link.exchange(&[0x00, 0x07, 0x00]).unwrap_err();
        assert!(matches!(e, LinkError::ReplayEnded(_)), "{e}");
        assert!(e.to_string().contains("all 3 recorded exchanges"), "{e}");
    }

    #[test]
    fn a_different_telegram_diverges_with_position_and_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let p = sample(dir.path());
        let mut link = ReplayLink::open(&p, VirtualClock::shared()).unwrap();
        link.exchange(&[0x00, 0x07, 0x00]).unwrap();
        let e = link.exchange(&[0x80, 0x04, 0x02, 0xce]).unwrap_err();
        let LinkError::ReplayDiverged(msg) = e else {
            panic!("expected a divergence, got {e}")
        };
        // Later telegrams (a clean-up "motors off") get the same error, not a new mismatch.
        let again = link.exchange(&[0x00, 0x04, 0x02]).unwrap_err();
        assert_eq!(again.to_string(), msg);
        assert!(
            msg.starts_with(
                "replay diverged at exchange 2 (step 1): expected 80 04 02 32, sent 80 04 02 CE"
            ),
            "{msg}"
        );
    }

    #[test]
    fn reopening_through_the_connector_continues_and_another_starts_over() {
        let dir = tempfile::tempdir().unwrap();
        let p = sample(dir.path());
        let clock = VirtualClock::shared();
        let mut conn = ReplayConnector::new(&p, &OpenOptions::new(clock.clone()));
        let mut link = conn.open(0).unwrap();
        link.exchange(&[0x00, 0x07, 0x00]).unwrap();
        drop(link);
        let mut again = conn.open(0).unwrap();
        // Exchange 2 answers only if the reopened link continued at it.
        assert_eq!(again.exchange(&[0x80, 0x04, 0x02, 0x32]).unwrap(), None);
        let fresh = ReplayLink::open(&p, clock.clone()).unwrap();
        assert_eq!(fresh.position(), 0);
        let mut other = ReplayConnector::new(&p, &OpenOptions::new(clock));
        let mut first = other.open(0).unwrap();
        assert!(first.exchange(&[0x00, 0x07, 0x00]).is_ok());
    }

    #[test]
    fn missing_and_bad_files_are_link_errors() {
        let dir = tempfile::tempdir().unwrap();
        let clock = VirtualClock::shared();
        let e = ReplayLink::open(&dir.path().join("none.jsonl"), clock.clone()).unwrap_err();
        assert!(matches!(e, LinkError::NotFound(_)), "{e}");
        let bad = dir.path().join("bad.jsonl");
        std::fs::write(&bad, "nope\n").unwrap();
        let e = ReplayLink::open(&bad, clock).unwrap_err();
        assert!(!e.is_transient());
        let e = e.to_string();
        assert!(e.starts_with("cannot replay "), "{e}");
        assert!(e.contains("bad.jsonl:1: not a JSON object"), "{e}");
    }
}
