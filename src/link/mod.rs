//! Links move telegrams between the host and a brick: one [`Link`] trait, a [`LinkSelector`]
//! parsed from the `--port` string, and one back-end per kind (`usb`, `bluetooth`, `sim`,
//! `replay`). A link knows bytes and timing only; typed operations live in [`crate::brick`].
//!
//! Runs open their links through a [`Connector`] ([`connector()`]): one object per back-end
//! that opens and reopens its link and answers capability questions, so the run loop never
//! names a back-end. [`open`] is the one-shot form.
//!
//! Telegrams are passed *without* the Bluetooth length prefix: back-ends that need framing
//! (Bluetooth/serial, the pty server) add and strip it themselves.

pub mod bluetooth;
pub(crate) mod connector;
pub(crate) mod recording;
pub mod replay;
pub mod selector;
pub mod sim;
pub mod usb;

pub use connector::{connector, Connector};
pub use nxt_common::link_kind::LinkKind;
pub use recording::RecordingLink;
pub use selector::LinkSelector;

use std::time::Duration;

use crate::clock::SharedClock;
use sim::SimLinkOptions;

/// Why a link could not move a telegram. Messages are for people: they say what to try.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// Nothing matching the selector was found.
    #[error("{0}")]
    NotFound(String),
    /// The device exists but the OS refused access.
    #[error("{0}")]
    PermissionDenied(String),
    /// The device is held by someone else.
    #[error("{0}")]
    Busy(String),
    /// No (complete) reply within the timeout.
    #[error("no reply within {timeout:?} ({what})")]
    Timeout {
        /// How long we waited.
        timeout: Duration,
        /// What we were waiting for.
        what: String,
    },
    /// The link went away (unplugged, pty closed, injected disconnect).
    #[error("link lost: {0}")]
    Disconnected(String),
    /// The bytes received could not be framed or did not form a telegram.
    #[error("garbled stream: {0}")]
    Garbled(String),
    /// A replay link saw the program send something other than the recording.
    #[error("{0}")]
    ReplayDiverged(String),
    /// The recording has no more exchanges.
    #[error("replay ended: {0}")]
    ReplayEnded(String),
    /// libusb failed in a way not covered above.
    #[error("usb: {0}")]
    Usb(String),
    /// Any other I/O error, with what we were doing. The OS error is part of the message
    /// (not a chained source), so the text alone says why, however it is printed.
    #[error("{what}: {cause}")]
    Io {
        /// What we were doing.
        what: String,
        /// The OS error.
        cause: std::io::Error,
    },
}

impl LinkError {
    /// True when reconnecting (with backoff) could help.
    pub fn is_transient(&self) -> bool {
        matches!(
            self,
            LinkError::Timeout { .. } | LinkError::Disconnected(_) | LinkError::Garbled(_)
        )
    }
}

/// Moves whole telegrams to a brick and back.
///
/// `exchange` sends one telegram (type byte first). If the type asks for a reply (bit 7 clear)
/// it waits for the reply telegram and returns it; for `0x80`/`0x81` telegrams it returns
/// `Ok(None)` as soon as the bytes are out.
pub trait Link: Send {
    /// Send one telegram, and read its reply if it asks for one.
    fn exchange(&mut self, telegram: &[u8]) -> Result<Option<Vec<u8>>, LinkError>;

    /// Send several telegrams before reading any reply, then read the replies in order
    /// (Part II §7 of the protocol reference): [`Link::exchange_overlapped`] while the
    /// back-end can pipeline ([`Link::can_pipeline`]), else one at a time.
    fn exchange_pipelined(
        &mut self,
        telegrams: &[Vec<u8>],
    ) -> Result<Vec<Option<Vec<u8>>>, LinkError> {
        if self.can_pipeline() {
            self.exchange_overlapped(telegrams)
        } else {
            telegrams.iter().map(|t| self.exchange(t)).collect()
        }
    }

    /// The overlapped exchange of a back-end that can pipeline; the default
    /// [`Link::exchange_pipelined`] calls it only while [`Link::can_pipeline`] holds. Back-ends
    /// that never pipeline keep this default, which exchanges one at a time.
    fn exchange_overlapped(
        &mut self,
        telegrams: &[Vec<u8>],
    ) -> Result<Vec<Option<Vec<u8>>>, LinkError> {
        telegrams.iter().map(|t| self.exchange(t)).collect()
    }

    /// True when `exchange_pipelined` really overlaps the telegrams.
    fn can_pipeline(&self) -> bool {
        false
    }

    /// The transport kind.
    fn kind(&self) -> LinkKind;

    /// Largest READ IO MAP payload the brick returns over this link. The brick clamps by the
    /// interface a telegram arrived on, which for sim and replay links is not their kind.
    fn max_iomap_read(&self) -> u16 {
        self.kind().max_iomap_read()
    }

    /// How much the trip of one telegram to the brick may differ from the next one's: the run
    /// begins the sonar's I²C read this much earlier than the transfer alone needs, so the
    /// LSREAD sent behind it cannot overtake it.
    fn request_jitter(&self) -> std::time::Duration {
        self.kind().request_jitter()
    }

    /// A short human description ("usb 00:16:53:0a:0b:0c", "bt /dev/rfcomm0", "sim scenario-a").
    fn describe(&self) -> String;

    /// The concrete back-end link, seen through any wrappers (a wrapper forwards to the link it
    /// wraps), for the back-end's own accessors such as [`sim::virtual_brick`]. `None` for
    /// back-ends that offer none.
    fn as_any_mut(&mut self) -> Option<&mut dyn std::any::Any> {
        None
    }
}

impl<L: Link + ?Sized> Link for Box<L> {
    fn exchange(&mut self, telegram: &[u8]) -> Result<Option<Vec<u8>>, LinkError> {
        (**self).exchange(telegram)
    }
    fn exchange_pipelined(
        &mut self,
        telegrams: &[Vec<u8>],
    ) -> Result<Vec<Option<Vec<u8>>>, LinkError> {
        (**self).exchange_pipelined(telegrams)
    }
    fn can_pipeline(&self) -> bool {
        (**self).can_pipeline()
    }
    fn kind(&self) -> LinkKind {
        (**self).kind()
    }
    fn max_iomap_read(&self) -> u16 {
        (**self).max_iomap_read()
    }
    fn request_jitter(&self) -> std::time::Duration {
        (**self).request_jitter()
    }
    fn describe(&self) -> String {
        (**self).describe()
    }
    fn as_any_mut(&mut self) -> Option<&mut dyn std::any::Any> {
        (**self).as_any_mut()
    }
}

pub use nxt_protocol::opcode::expects_reply;

/// Everything opening a link may need beyond the selector. Real links use `timeout`; the sim
/// link uses the clock, seed and its [`SimLinkOptions`]; the replay link uses the clock.
#[derive(Debug, Clone)]
pub struct OpenOptions {
    /// The clock the link (and the virtual brick behind a sim link) reads.
    pub clock: SharedClock,
    /// Seed for everything random behind the link (world noise, link jitter).
    pub seed: u64,
    /// The sim link's timing model and faults (ignored by the other back-ends).
    pub sim: SimLinkOptions,
    /// How long a real link waits for a reply.
    pub timeout: Duration,
    /// Pipeline requests where the link can (see [`Link::exchange_pipelined`]); `None` = the
    /// link's default (on for sim, off for usb/bt where it is unverified on hardware).
    pub pipeline: Option<bool>,
    /// The step count the run will reach. A replay link answers the recording up to there;
    /// what the recording did after it (the rest of a longer run, or its own way out) is not
    /// the replay's business, so the replay's own way out is accepted there, not a divergence.
    pub replay_steps: Option<u64>,
}

/// The range of [`OpenOptions::timeout`] a caller may ask for (the CLI's `--timeout`, the
/// Python environment's `timeout`): shorter misses a Bluetooth reply, longer is a hang.
pub const TIMEOUT_RANGE: (Duration, Duration) =
    (Duration::from_millis(10), Duration::from_secs(60));

impl OpenOptions {
    /// Defaults around a clock: seed 0, no link model, no faults, 1 s timeout.
    pub fn new(clock: SharedClock) -> Self {
        Self {
            clock,
            seed: 0,
            sim: SimLinkOptions::default(),
            timeout: Duration::from_secs(1),
            pipeline: None,
            replay_steps: None,
        }
    }
}

/// Open the link a selector names, once (a run that may reopen it keeps a [`Connector`]).
pub fn open(selector: &LinkSelector, opts: &OpenOptions) -> Result<Box<dyn Link>, LinkError> {
    connector(selector, opts).open(opts.seed)
}
