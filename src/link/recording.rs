//! [`RecordingLink`]: a [`Link`] wrapper that writes every exchange into the trace and then hands
//! the reply (or the error) on unchanged; and the mapping between a [`LinkError`] and the
//! [`RecordedError`] the trace stores. Both live in the link layer so the trace format stays a
//! leaf that knows nothing of links.

use std::time::Duration;

use super::{Link, LinkError, LinkKind};
use crate::clock::SharedClock;
use crate::trace::{ExchangeRecord, RecordedError, RecordedErrorKind, TraceWriter};

// An inherent impl away from the type: the trace defines the record, the link layer knows
// the errors.
impl RecordedError {
    /// Capture a link error.
    pub fn from_link_error(e: &LinkError) -> Self {
        use RecordedErrorKind as K;
        let (kind, message, timeout_us) = match e {
            LinkError::NotFound(m) => (K::NotFound, m.clone(), None),
            LinkError::PermissionDenied(m) => (K::PermissionDenied, m.clone(), None),
            LinkError::Busy(m) => (K::Busy, m.clone(), None),
            LinkError::Timeout { timeout, what } => {
                (K::Timeout, what.clone(), Some(timeout.as_micros() as u64))
            }
            LinkError::Disconnected(m) => (K::Disconnected, m.clone(), None),
            LinkError::Garbled(m) => (K::Garbled, m.clone(), None),
            LinkError::ReplayDiverged(m) => (K::ReplayDiverged, m.clone(), None),
            LinkError::ReplayEnded(m) => (K::ReplayEnded, m.clone(), None),
            LinkError::Usb(m) => (K::Usb, m.clone(), None),
            LinkError::Io { what, cause } => (K::Io, format!("{what}: {cause}"), None),
        };
        Self {
            kind,
            message,
            timeout_us,
        }
    }

    /// The link error to return on replay. An unknown `type` (a newer writer) becomes `Garbled`,
    /// which callers already treat as a transient failure.
    pub fn to_link_error(&self) -> LinkError {
        use RecordedErrorKind as K;
        let m = self.message.clone();
        match self.kind {
            K::NotFound => LinkError::NotFound(m),
            K::PermissionDenied => LinkError::PermissionDenied(m),
            K::Busy => LinkError::Busy(m),
            K::Timeout => LinkError::Timeout {
                timeout: std::time::Duration::from_micros(self.timeout_us.unwrap_or(0)),
                what: m,
            },
            K::Disconnected => LinkError::Disconnected(m),
            K::ReplayDiverged => LinkError::ReplayDiverged(m),
            K::ReplayEnded => LinkError::ReplayEnded(m),
            K::Usb => LinkError::Usb(m),
            K::Io => match m.split_once(": ") {
                Some((what, cause)) => LinkError::Io {
                    what: what.to_string(),
                    cause: std::io::Error::other(cause.to_string()),
                },
                None => LinkError::Io {
                    what: "recorded i/o error".to_string(),
                    cause: std::io::Error::other(m),
                },
            },
            K::Garbled | K::Other(_) => LinkError::Garbled(m),
        }
    }
}

/// Records each exchange of the link it wraps.
///
/// The time written is the clock's `now` when the exchange completed, with the exchange's
/// duration, so a replay can put the clock where the recording had it. Errors from the inner
/// link are recorded too (a replay then fails the same way at the same point) and passed on.
/// A failure to *write* the trace is returned as [`LinkError::Io`]: a run that cannot record
/// should stop rather than silently lose its recording.
pub struct RecordingLink<L: Link> {
    inner: L,
    writer: TraceWriter,
    clock: SharedClock,
}

impl<L: Link> RecordingLink<L> {
    /// Wrap `inner`; exchanges go to `writer`, timed by `clock`.
    pub fn new(inner: L, writer: TraceWriter, clock: SharedClock) -> Self {
        Self {
            inner,
            writer,
            clock,
        }
    }

    /// The wrapped link.
    pub fn inner(&self) -> &L {
        &self.inner
    }

    /// The wrapped link, mutably (exchanges made through it are not recorded).
    pub fn inner_mut(&mut self) -> &mut L {
        &mut self.inner
    }

    /// The writer this link records into.
    pub fn writer(&self) -> &TraceWriter {
        &self.writer
    }

    /// Unwrap.
    pub fn into_inner(self) -> L {
        self.inner
    }

    fn record(
        &self,
        start: Duration,
        sent: &[u8],
        result: Result<Option<&[u8]>, &LinkError>,
        pipelined: bool,
    ) -> Result<(), LinkError> {
        let end = self.clock.now();
        let (recv, error) = match result {
            Ok(r) => (r.map(<[u8]>::to_vec), None),
            Err(e) => (None, Some(RecordedError::from_link_error(e))),
        };
        let rec = ExchangeRecord {
            t_us: end.as_micros() as u64,
            dur_us: end.saturating_sub(start).as_micros() as u64,
            sent: sent.to_vec(),
            recv,
            pipelined,
            error,
        };
        self.writer
            .exchange_record(&rec)
            .map_err(|e| LinkError::Io {
                what: "recording the trace".to_string(),
                cause: e.into_io(),
            })
    }
}

/// When the exchange itself failed, its error is the one to return; a failure to record it on
/// top is logged (the next successful exchange will report the trace problem as an error).
fn keep_link_error(recorded: Result<(), LinkError>) {
    if let Err(e) = recorded {
        tracing::warn!("could not record a failed exchange: {e}");
    }
}

impl<L: Link> Link for RecordingLink<L> {
    fn exchange(&mut self, telegram: &[u8]) -> Result<Option<Vec<u8>>, LinkError> {
        let start = self.clock.now();
        let result = self.inner.exchange(telegram);
        match &result {
            Ok(reply) => self.record(start, telegram, Ok(reply.as_deref()), false)?,
            Err(e) => keep_link_error(self.record(start, telegram, Err(e), false)),
        }
        result
    }

    fn exchange_pipelined(
        &mut self,
        telegrams: &[Vec<u8>],
    ) -> Result<Vec<Option<Vec<u8>>>, LinkError> {
        let start = self.clock.now();
        let result = self.inner.exchange_pipelined(telegrams);
        match &result {
            Ok(replies) => {
                for (i, t) in telegrams.iter().enumerate() {
                    let reply = replies.get(i).and_then(|r| r.as_deref());
                    self.record(start, t, Ok(reply), true)?;
                }
            }
            // Which telegram failed is not known from outside; every one of the batch carries
            // the error, and the replay link fails the whole batch the same way.
            Err(e) => {
                for t in telegrams {
                    keep_link_error(self.record(start, t, Err(e), true));
                }
            }
        }
        result
    }

    fn can_pipeline(&self) -> bool {
        self.inner.can_pipeline()
    }

    fn kind(&self) -> LinkKind {
        self.inner.kind()
    }

    fn max_iomap_read(&self) -> u16 {
        self.inner.max_iomap_read()
    }

    fn request_jitter(&self) -> std::time::Duration {
        self.inner.request_jitter()
    }

    fn describe(&self) -> String {
        format!(
            "{} (recording to {})",
            self.inner.describe(),
            self.writer.path().display()
        )
    }

    fn as_any_mut(&mut self) -> Option<&mut dyn std::any::Any> {
        self.inner.as_any_mut()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::{Clock, VirtualClock};
    use crate::trace::read_trace;
    use std::sync::Arc;

    /// Answers a reply-telegram with its opcode echoed and takes 2 ms per exchange.
    struct Echo {
        clock: Arc<VirtualClock>,
        fail_on: Option<u8>,
    }

    impl Link for Echo {
        fn exchange(&mut self, t: &[u8]) -> Result<Option<Vec<u8>>, LinkError> {
            self.clock.advance(Duration::from_millis(2));
            if t.get(1).copied() == self.fail_on {
                return Err(LinkError::Timeout {
                    timeout: Duration::from_millis(100),
                    what: "echo".into(),
                });
            }
            Ok(crate::link::expects_reply(t).then(|| vec![0x02, t[1], 0x00]))
        }
        fn kind(&self) -> LinkKind {
            LinkKind::Sim
        }
        fn describe(&self) -> String {
            "echo".into()
        }
    }

    #[test]
    fn exchanges_and_errors_are_recorded_and_passed_on() {
        let dir = tempfile::tempdir().unwrap();
        let clock = Arc::new(VirtualClock::new());
        let shared: SharedClock = clock.clone();
        let (p, w) = TraceWriter::sample(dir.path(), 1);
        let inner = Echo {
            clock: clock.clone(),
            fail_on: Some(0x0b),
        };
        let mut link = RecordingLink::new(inner, w, shared);
        assert_eq!(
            link.exchange(&[0x00, 0x07]).unwrap(),
            Some(vec![0x02, 0x07, 0x00])
        );
        assert_eq!(link.exchange(&[0x80, 0x04, 0x00]).unwrap(), None);
        let e = link.exchange(&[0x00, 0x0b]).unwrap_err();
        assert!(matches!(e, LinkError::Timeout { .. }));
        let r = link
            .exchange_pipelined(&[vec![0x00, 0x07], vec![0x00, 0x09]])
            .unwrap();
        assert_eq!(r.len(), 2);
        drop(link);
        let t = read_trace(&p).unwrap();
        let ex: Vec<_> = t.exchanges().collect();
        assert_eq!(ex.len(), 5);
        assert_eq!(ex[0].t_us, 2_000);
        assert_eq!(ex[0].dur_us, 2_000);
        assert_eq!(ex[1].recv, None);
        assert_eq!(
            ex[2].error.as_ref().unwrap().kind,
            RecordedErrorKind::Timeout
        );
        assert!(ex[3].pipelined && ex[4].pipelined);
        assert_eq!(ex[4].recv, Some(vec![0x02, 0x09, 0x00]));
        assert_eq!(ex[4].t_us, clock.now().as_micros() as u64);
    }

    #[test]
    fn recorded_errors_come_back_with_the_same_message() {
        let errors = [
            LinkError::Timeout {
                timeout: std::time::Duration::from_millis(100),
                what: "reply".into(),
            },
            LinkError::Disconnected("pty closed".into()),
            LinkError::Garbled("bad length 0".into()),
            LinkError::Io {
                what: "writing /dev/rfcomm0".into(),
                cause: std::io::Error::other("broken"),
            },
        ];
        for e in errors {
            let back = RecordedError::from_link_error(&e).to_link_error();
            assert_eq!(back.to_string(), e.to_string());
            assert_eq!(back.is_transient(), e.is_transient());
        }
    }
}
