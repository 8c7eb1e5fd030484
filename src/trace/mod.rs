//! The `trace.jsonl` recording: what a learning run saw and did, one JSON object per line, so a
//! run can be replayed byte for byte ([`crate::link::replay`]), re-learned with other parameters
//! (`nxt-learn relearn`) or turned into a transition model (`nxt-learn model from-trace`).
//!
//! This module owns the format (the [`Record`] kinds and their fields), the writer
//! ([`TraceWriter`], shared by the run loop and [`crate::link::RecordingLink`]) and the reader
//! ([`read_trace`]). It does not decide *what* a step is (the run loop fills [`StepRecord`]) and
//! it never talks to a brick itself: [`crate::link::RecordingLink`] wraps any [`crate::link::Link`] and writes
//! down each exchange as it passes through.
//!
//! Writes are buffered and flushed at least once per step record (and on config changes, events,
//! [`TraceWriter::flush`] and drop), so a crash loses at most the step in progress. The reader
//! tolerates an unterminated, unparsable last line (the writer was killed mid-line) with a
//! warning; any other bad line is an error naming the file and the line number. No file content
//! can make the reader panic.
//!
//! # Format, version 1 ([`FORMAT_VERSION`])
//!
//! UTF-8 JSON Lines. Every line is one object with a `"kind"` tag. The first line is the header;
//! the others come in the order they happened. Unknown fields are ignored on reading, so
//! readers of version 1 accept files written by later minor additions; a new *kind* or a changed
//! meaning bumps `format`. Blank lines are skipped.
//!
//! `kind: "header"` — first line, exactly once.
//!
//! | field | type | meaning |
//! |---|---|---|
//! | `format` | u32 | format version of this file (1) |
//! | `nxt_learn` | string | nxt-learn version that wrote it |
//! | `task` | string | task name (`wander1`, …) |
//! | `config` | string | the full task/learning config, TOML text |
//! | `link` | string | the `--port` selector (`sim`, `usb`, `bt:/dev/rfcomm0`, …) |
//! | `link_kind` | string | `usb`, `bluetooth`, `sim` or `replay` |
//! | `seed` | u64 | the run's seed |
//! | `link_model` | string or null | sim link model (`none`, `usb`, `bluetooth`), null on hardware |
//! | `started_utc` | string or null | RFC 3339 start time; null in deterministic recordings |
//! | `steps` | u64 or absent | the step count the run (a resumed segment: the whole run) was planned to reach |
//! | `agent` | string or absent | the learner (`thesis`, `model-based`) when `--agent` overrode the config's |
//! | `lead` | string or absent | `adaptive`: the observations' lead was set by the real-time rule (a run on a wall clock); absent: the virtual clock's fixed rule. A replay uses the recorded rule |
//!
//! `kind: "exchange"` — one telegram sent to the brick and what came back.
//!
//! | field | type | meaning |
//! |---|---|---|
//! | `t_us` | u64 | clock time (µs since the run's clock started) when the exchange completed |
//! | `dur_us` | u64 | how long the exchange took (absent = 0) |
//! | `sent` | hex string | the telegram sent, type byte first, no Bluetooth length prefix |
//! | `recv` | hex string or null | the reply telegram; null for a no-reply (`0x80`/`0x81`) telegram or a failed exchange |
//! | `pipelined` | bool | part of a pipelined batch (absent = false) |
//! | `error` | object or absent | the link error instead of a reply: `type` (`timeout`, `disconnected`, `garbled`, …), `message`, `timeout_us` (timeouts only) |
//!
//! `kind: "step"` — one control step, written after its exchanges: the action taken in
//! `state`, and what the sensors said when the step ended.
//!
//! | field | type | meaning |
//! |---|---|---|
//! | `step` | u64 | step number, from 0 |
//! | `t_us` | u64 | clock time of the step's start (µs) |
//! | `left_bumper`, `right_bumper` | bool | touch sensors pressed at the step's end |
//! | `sonar_cm` | u8 | ultrasonic distance at the step's end (255 = no echo) |
//! | `left_tacho`, `right_tacho` | i32 | wheel tacho counts at the step's end (degrees) |
//! | `left_delta`, `right_delta` | i32 | tacho change during the step |
//! | `state` | usize | state the action was chosen in (the previous step's end, or the first observation) |
//! | `action` | usize | action index taken during the step |
//! | `reward` | f64 | reward of this step's action, from the sensors and deltas above |
//! | `config_version` | u32 | version of the live config in force (1 = as started) |
//! | `period_us` | u64 | measured step length (end to end) |
//! | `observe_us` | u64 | how long reading the sensors took |
//! | `gap_us` | u64 or absent | sense-to-act gap of the step's drive: from the earliest sensor read of the observation that chose the action to the drive reaching the brick (the virtual brick's clock; on hardware estimated from send times) |
//! | `pose` | `[x_cm, y_cm, heading_rad]` or absent | true robot pose at the step's end, virtual brick only |
//!
//! The next state is not stored: it is the task's state of this step's sensors, and the
//! next step's `state` unless the run re-observed in between (after a pause or a reconnect,
//! marked by an `event` record).
//!
//! `kind: "config"` — the live config changed.
//!
//! | field | type | meaning |
//! |---|---|---|
//! | `step` | u64 | first step run under the new config |
//! | `version` | u32 | new config version |
//! | `changes` | string array | human-readable changes (`learning.alpha 0.02 → 0.05`) |
//! | `text` | string | the complete new config, TOML text |
//!
//! `kind: "event"` — anything else worth knowing; the names are [`TraceEvent`]'s. The run loop
//! writes `plan`, `pause`, `resume` (the end of a pause: the state is then re-observed),
//! `reconnect` (likewise), `exploit-on`/`exploit-off` (steps between them are not learned),
//! `config-rejected`, `battery`, `stuck`, `shared` (a fleet's shared agent) and `stop`. The
//! join of a resumed run's segments is no event: a reader of the whole run
//! ([`read_run`]) keeps the next segment's header in the records, and [`Transitions`] reads
//! it as the join.
//!
//! | field | type | meaning |
//! |---|---|---|
//! | `step` | u64 | step during which it happened |
//! | `event` | string | what happened (`resume`, `reconnect`, `exploit-on`, `stop`, …) |
//! | `detail` | string | free text |
//!
//! Example (from `tests/fixtures/wander1/trace.jsonl`, the header's config abridged):
//!
//! ```text
//! {"kind":"header","format":1,"nxt_learn":"0.1.0","task":"wander1","config":"# wander-1 …","link":"sim","link_kind":"sim","seed":1,"link_model":"none","started_utc":null}
//! {"kind":"exchange","t_us":2000,"dur_us":2000,"sent":"0188","recv":"0288007c011f01"}
//! {"kind":"exchange","t_us":134000,"sent":"800f0302010242","recv":null}
//! {"kind":"step","step":0,"t_us":144000,"left_bumper":false,"right_bumper":false,"sonar_cm":39,"left_tacho":0,"right_tacho":0,"left_delta":0,"right_delta":0,"state":0,"action":0,"reward":0.0,"config_version":1,"period_us":256000,"observe_us":6000,"pose":[35.0,30.0,1.5707963267948966]}
//! {"kind":"event","step":300,"event":"stop","detail":"Completed; motors commanded off"}
//! ```

mod changes;
mod history;
mod reader;
pub mod relearn;
mod transitions;
mod writer;

/// The version recorded in outputs (`q.json`, trace headers, checkpoints).
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

pub use changes::RecordedChanges;
pub(crate) use history::cut_at;
pub use history::{describe_run, read_run, segment_files, segment_name};
pub use reader::{read_header, read_trace, read_trace_shared, Trace};
pub use transitions::{recorded_task, Transition, TransitionError, Transitions, Walked};
pub use writer::TraceWriter;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use nxt_common::link_kind::LinkKind;

/// The file name the run loop records into, inside a run directory.
pub const FILE_NAME: &str = "trace.jsonl";

/// A trace file given as itself or as the run directory holding it (`runs/…/` →
/// `runs/…/trace.jsonl`).
pub fn resolve_path(path: &std::path::Path) -> PathBuf {
    if path.is_dir() {
        path.join(FILE_NAME)
    } else {
        path.to_path_buf()
    }
}

/// The trace format version this build writes and the newest it reads.
pub const FORMAT_VERSION: u32 = 1;

/// First line of a trace: what was run, where, with which seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraceHeader {
    /// Format version of the file ([`FORMAT_VERSION`] when written by this build).
    pub format: u32,
    /// The nxt-learn version that wrote it.
    pub nxt_learn: String,
    /// Task name.
    pub task: String,
    /// The complete config in force at the start, TOML text.
    pub config: String,
    /// The `--port` selector string.
    pub link: String,
    /// The transport kind that was recorded.
    pub link_kind: LinkKind,
    /// The run's seed.
    pub seed: u64,
    /// Sim link model name, when recorded on the virtual brick.
    #[serde(default)]
    pub link_model: Option<String>,
    /// RFC 3339 start time; `None` keeps recordings byte-identical across runs.
    #[serde(default)]
    pub started_utc: Option<String>,
    /// The step count the run (or the resumed segment) was planned to reach; absent in
    /// recordings made before it was written.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steps: Option<u64>,
    /// The learner the run was started with when it was not the config's own (`--agent`);
    /// absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agent: Option<nxt_core::learn::AgentKind>,
    /// `"adaptive"` when the run set each observation's lead by the real-time rule (a run on a
    /// wall clock); absent for the fixed rule of a virtual clock. A replay runs on a virtual
    /// clock and must begin its observations where the recorded run did, so it takes the rule
    /// from here.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lead: Option<String>,
}

impl TraceHeader {
    /// A header with this build's format and version filled in.
    pub fn new(
        task: impl Into<String>,
        config: impl Into<String>,
        link: impl Into<String>,
        link_kind: LinkKind,
        seed: u64,
    ) -> Self {
        Self {
            format: FORMAT_VERSION,
            nxt_learn: VERSION.to_string(),
            task: task.into(),
            config: config.into(),
            link: link.into(),
            link_kind,
            seed,
            link_model: None,
            started_utc: None,
            steps: None,
            agent: None,
            lead: None,
        }
    }
}

/// One control step: the state and the action taken in it, the observation at the step's end,
/// the reward of the action and the timing (see the format table in the module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Step number, from 0.
    pub step: u64,
    /// Clock time of the step's start, µs.
    pub t_us: u64,
    /// Left touch sensor pressed at the step's end.
    pub left_bumper: bool,
    /// Right touch sensor pressed at the step's end.
    pub right_bumper: bool,
    /// Ultrasonic distance in cm (255: nothing seen or no reading).
    pub sonar_cm: u8,
    /// Left wheel tacho count, degrees.
    pub left_tacho: i32,
    /// Right wheel tacho count, degrees.
    pub right_tacho: i32,
    /// Left tacho change during the step.
    pub left_delta: i32,
    /// Right tacho change during the step.
    pub right_delta: i32,
    /// State the action was chosen in.
    pub state: usize,
    /// Action index taken during the step.
    pub action: usize,
    /// Reward of this step's action, computed from the observation at the step's end.
    pub reward: f64,
    /// Live config version in force.
    pub config_version: u32,
    /// Measured step length, µs.
    pub period_us: u64,
    /// Time spent reading the sensors, µs.
    pub observe_us: u64,
    /// Sense-to-act gap of the step's drive, µs (see the format table).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gap_us: Option<u64>,
    /// True pose `[x_cm, y_cm, heading_rad]`, virtual brick only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<[f64; 3]>,
}

#[cfg(test)]
impl StepRecord {
    /// A step record for tests: step `n` of 250 ms from `n` × 250 ms, in state 0 taking
    /// action 0, nothing touched, nothing seen, the wheels still.
    pub(crate) fn sample(n: u64) -> Self {
        StepRecord {
            step: n,
            t_us: n * 250_000,
            left_bumper: false,
            right_bumper: false,
            sonar_cm: 255,
            left_tacho: 0,
            right_tacho: 0,
            left_delta: 0,
            right_delta: 0,
            state: 0,
            action: 0,
            reward: 0.0,
            config_version: 1,
            period_us: 250_000,
            observe_us: 0,
            gap_us: None,
            pose: None,
        }
    }
}

/// One telegram exchange as recorded.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ExchangeRecord {
    /// Clock time when the exchange completed, µs.
    pub t_us: u64,
    /// How long the exchange took, µs.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub dur_us: u64,
    /// The telegram sent (type byte first, no length prefix).
    #[serde(with = "hex_bytes")]
    pub sent: Vec<u8>,
    /// The reply, or `None` for a no-reply telegram or a failed exchange.
    #[serde(with = "opt_hex_bytes")]
    pub recv: Option<Vec<u8>>,
    /// Sent as part of a pipelined batch.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub pipelined: bool,
    /// The link error returned instead of a reply.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<RecordedError>,
}

/// A link error written into the trace, so a replay fails (or retries) the same way.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RecordedError {
    /// Which link error variant (`crate::link::LinkError`): `timeout`, `disconnected`, `garbled`, `not_found`,
    /// `permission_denied`, `busy`, `usb`, `io`, `replay_diverged`, `replay_ended`.
    #[serde(rename = "type")]
    pub kind: RecordedErrorKind,
    /// The variant's text (for `timeout` the `what`, for `io` the `what: source`).
    pub message: String,
    /// The timeout, for `timeout` only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timeout_us: Option<u64>,
}

/// Which link error an exchange failed with: the names the `type` field of a recorded error
/// takes. The mapping to and from `crate::link::LinkError` is the link layer's.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RecordedErrorKind {
    /// No reply in time.
    Timeout,
    /// The link went away.
    Disconnected,
    /// A reply that does not parse.
    Garbled,
    /// No such device.
    NotFound,
    /// The device cannot be opened.
    PermissionDenied,
    /// Another program holds the device.
    Busy,
    /// A USB error.
    Usb,
    /// An I/O error.
    Io,
    /// A replay parted from its recording.
    ReplayDiverged,
    /// A replay ran out of recording.
    ReplayEnded,
    /// A name this build does not know (written by a later version), kept as read.
    #[serde(untagged)]
    Other(String),
}

/// The live config changed at a step.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConfigRecord {
    /// First step run under the new config.
    pub step: u64,
    /// The new config version.
    pub version: u32,
    /// Human-readable list of what changed.
    pub changes: Vec<String>,
    /// The complete new config, TOML text.
    pub text: String,
}

/// Something that happened during a step (reconnect, overrun, stop, …).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EventRecord {
    /// The step during which it happened.
    pub step: u64,
    /// What happened; written as `"event"` because `"kind"` is the record tag.
    #[serde(rename = "event")]
    pub kind: TraceEvent,
    /// Free text.
    pub detail: String,
}

impl EventRecord {
    /// An event of `kind` at `step`.
    pub fn new(step: u64, kind: TraceEvent, detail: impl Into<String>) -> Self {
        Self {
            step,
            kind,
            detail: detail.into(),
        }
    }
}

/// What an `event` record says happened: the names its `"event"` field takes. Readers match
/// on this type, so the spelling on disk lives here only.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TraceEvent {
    /// The observation plan chosen at set-up (detail: the plan and why).
    Plan,
    /// Paused: motors off until resumed.
    Pause,
    /// The end of a pause: the state is observed afresh. (The join of two segments of a
    /// resumed run is not an event: it is the next segment's header.)
    Resume,
    /// The link was lost and is back: the state is observed afresh.
    Reconnect,
    /// Exploit-only switched on: the steps up to `exploit-off` are not learned.
    ExploitOn,
    /// Exploit-only switched off.
    ExploitOff,
    /// An edited config was rejected (detail: why); the last good one stays.
    ConfigRejected,
    /// A battery reading (detail: `N mV` and a note).
    Battery,
    /// The wheels did not turn under power; the run stops.
    Stuck,
    /// A brick of a shared fleet changed the shared agent (detail: `agent step N, turn T`).
    Shared,
    /// The run is over (detail: why, and what became of the motors-off command).
    Stop,
    /// A name this build does not know (written by a later version), kept as read.
    #[serde(untagged)]
    Other(String),
}

impl std::fmt::Display for TraceEvent {
    /// The name as written in the trace.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match serde_json::to_value(self) {
            Ok(serde_json::Value::String(s)) => f.write_str(&s),
            _ => Err(std::fmt::Error),
        }
    }
}

/// One line of a trace.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Record {
    /// The first line.
    Header(TraceHeader),
    /// A telegram and its reply.
    Exchange(ExchangeRecord),
    /// A control step.
    Step(StepRecord),
    /// A live config change.
    Config(ConfigRecord),
    /// Anything else.
    Event(EventRecord),
}

/// Why a trace could not be written or read. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// Opening, reading or writing the file failed.
    #[error("{action} {path}: {source}")]
    Io {
        /// `cannot create`, `cannot read`, `cannot write to`.
        action: &'static str,
        /// The trace file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A line is not a valid record.
    #[error("{path}:{line}: {message}")]
    BadLine {
        /// The trace file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong and what was expected.
        message: String,
    },
    /// The file has no header line.
    #[error("{path}: empty trace (no header line): record it again or pick another file")]
    Empty {
        /// The trace file.
        path: PathBuf,
    },
    /// The file was written by a newer nxt-learn.
    #[error("{path}: trace format {found} is newer than this nxt-learn reads ({FORMAT_VERSION}): upgrade nxt-learn")]
    NewerFormat {
        /// The trace file.
        path: PathBuf,
        /// The format version found in the header.
        found: u32,
    },
}

impl TraceError {
    /// This error as an `std::io::Error` (keeping the OS error kind and the whole message,
    /// file name included), for APIs such as [`LinkError::Io`] that carry one.
    pub fn into_io(self) -> std::io::Error {
        let kind = match &self {
            TraceError::Io { source, .. } => source.kind(),
            _ => std::io::ErrorKind::InvalidData,
        };
        std::io::Error::new(kind, self.to_string())
    }
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

/// Bytes as one lowercase hex string.
mod hex_bytes {
    use serde::{Deserializer, Serializer};

    pub(super) fn serialize<S: Serializer>(bytes: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&hex::encode(bytes))
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        d.deserialize_str(super::HexVisitor)
    }
}

/// Optional bytes as a hex string or null.
mod opt_hex_bytes {
    use serde::de::Visitor;
    use serde::{Deserializer, Serializer};

    pub(super) fn serialize<S: Serializer>(
        bytes: &Option<Vec<u8>>,
        s: S,
    ) -> Result<S::Ok, S::Error> {
        match bytes {
            Some(b) => s.serialize_str(&hex::encode(b)),
            None => s.serialize_none(),
        }
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(
        d: D,
    ) -> Result<Option<Vec<u8>>, D::Error> {
        d.deserialize_option(OptHex)
    }

    struct OptHex;

    impl<'de> Visitor<'de> for OptHex {
        type Value = Option<Vec<u8>>;

        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a hex string or null")
        }

        fn visit_none<E: serde::de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }

        fn visit_unit<E: serde::de::Error>(self) -> Result<Self::Value, E> {
            Ok(None)
        }

        fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
            d.deserialize_str(super::HexVisitor).map(Some)
        }
    }
}

/// Decodes a hex string straight from the text the deserializer holds: a recording has two
/// telegrams a line, and a `String` for each was an allocation and a copy per telegram.
struct HexVisitor;

impl<'de> serde::de::Visitor<'de> for HexVisitor {
    type Value = Vec<u8>;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a hex string")
    }

    fn visit_str<E: serde::de::Error>(self, text: &str) -> Result<Vec<u8>, E> {
        decode_hex(text).map_err(|e| E::custom(format!("bad hex {text:?}: {e}")))
    }
}

/// [`hex::decode`], quicker on the telegrams of a recording (a table look-up per digit
/// instead of its iterator chain, most of the time of parsing an exchange); text that is not
/// hex goes to [`hex::decode`] for its error.
fn decode_hex(text: &str) -> Result<Vec<u8>, hex::FromHexError> {
    fn digit(c: u8) -> Option<u8> {
        match c {
            b'0'..=b'9' => Some(c - b'0'),
            b'a'..=b'f' => Some(c - b'a' + 10),
            b'A'..=b'F' => Some(c - b'A' + 10),
            _ => None,
        }
    }
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len() / 2);
    for pair in bytes.chunks(2) {
        match (digit(pair[0]), pair.get(1).copied().and_then(digit)) {
            (Some(hi), Some(lo)) => out.push(hi << 4 | lo),
            _ => return hex::decode(text),
        }
    }
    Ok(out)
}

/// The turn number a [`TraceEvent::Shared`] event's detail (`agent step N, turn T`) ends
/// with.
pub(crate) fn shared_turn(detail: &str) -> Option<u64> {
    detail
        .rsplit_once("turn ")
        .and_then(|(_, n)| n.trim().parse().ok())
}

/// Bytes as spaced uppercase hex for messages, cut after `max` bytes with `…`.
pub fn hex_spaced(bytes: &[u8], max: usize) -> String {
    let mut s: Vec<String> = bytes.iter().take(max).map(|b| format!("{b:02X}")).collect();
    if bytes.len() > max {
        s.push("…".to_string());
    }
    if s.is_empty() {
        "(nothing)".to_string()
    } else {
        s.join(" ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_through_json() {
        let recs = vec![
            Record::Header(TraceHeader::new(
                "wander1",
                "a = 1\n",
                "sim",
                LinkKind::Sim,
                7,
            )),
            Record::Exchange(ExchangeRecord {
                t_us: 12,
                dur_us: 3,
                sent: vec![0x00, 0x07, 0x01],
                recv: Some(vec![0x02, 0x07, 0x00]),
                pipelined: true,
                error: None,
            }),
            Record::Exchange(ExchangeRecord {
                t_us: 13,
                dur_us: 0,
                sent: vec![0x80, 0x04],
                recv: None,
                pipelined: false,
                error: Some(RecordedError {
                    kind: RecordedErrorKind::Timeout,
                    message: "reply to GETINPUTVALUES".into(),
                    timeout_us: Some(250_000),
                }),
            }),
            Record::Event(EventRecord::new(
                3,
                TraceEvent::Reconnect,
                "after 2 timeouts",
            )),
            Record::Event(EventRecord::new(4, TraceEvent::ExploitOn, "")),
            Record::Event(EventRecord::new(5, TraceEvent::Other("later".into()), "")),
        ];
        for r in recs {
            let line = serde_json::to_string(&r).unwrap();
            let back: Record = serde_json::from_str(&line).unwrap();
            assert_eq!(back, r, "{line}");
        }
    }

    #[test]
    fn event_kind_does_not_clash_with_the_tag() {
        let r = Record::Event(EventRecord::new(1, TraceEvent::Stop, ""));
        let v: serde_json::Value = serde_json::to_value(&r).unwrap();
        assert_eq!(v["kind"], "event");
        assert_eq!(v["event"], "stop");
    }

    /// `text` reads as `want` and `want` writes as `text`, byte for byte.
    fn same_bytes<T>(text: &str, want: T)
    where
        T: Serialize + serde::de::DeserializeOwned + PartialEq + std::fmt::Debug,
    {
        assert_eq!(serde_json::from_str::<T>(text).unwrap(), want, "{text}");
        assert_eq!(serde_json::to_string(&want).unwrap(), text);
    }

    /// The event names and recorded error types are the ones traces have always held, in the
    /// order the fields were always written; a name this build does not know reads back as
    /// itself.
    #[test]
    fn names_are_the_recorded_ones() {
        use RecordedErrorKind as K;
        use TraceEvent as E;
        let events = [
            (E::Plan, "plan"),
            (E::Pause, "pause"),
            (E::Resume, "resume"),
            (E::Reconnect, "reconnect"),
            (E::ExploitOn, "exploit-on"),
            (E::ExploitOff, "exploit-off"),
            (E::ConfigRejected, "config-rejected"),
            (E::Battery, "battery"),
            (E::Stuck, "stuck"),
            (E::Shared, "shared"),
            (E::Stop, "stop"),
            (E::Other("segment".into()), "segment"),
        ];
        for (kind, name) in events {
            assert_eq!(kind.to_string(), name);
            let line = format!(r#"{{"kind":"event","step":7,"event":"{name}","detail":"d"}}"#);
            same_bytes(&line, Record::Event(EventRecord::new(7, kind, "d")));
        }
        let bad = r#"{"kind":"event","step":7,"event":3,"detail":"d"}"#;
        assert!(serde_json::from_str::<Record>(bad).is_err());
        let errors = [
            (K::Timeout, "timeout"),
            (K::Disconnected, "disconnected"),
            (K::Garbled, "garbled"),
            (K::NotFound, "not_found"),
            (K::PermissionDenied, "permission_denied"),
            (K::Busy, "busy"),
            (K::Usb, "usb"),
            (K::Io, "io"),
            (K::ReplayDiverged, "replay_diverged"),
            (K::ReplayEnded, "replay_ended"),
            (K::Other("later".into()), "later"),
        ];
        for (kind, name) in errors {
            let error = RecordedError {
                kind,
                message: "m".into(),
                timeout_us: None,
            };
            same_bytes(&format!(r#"{{"type":"{name}","message":"m"}}"#), error);
        }
    }

    #[test]
    fn hex_is_decoded_as_the_hex_crate_does() {
        for text in ["", "0188", "ABcd09", "0", "01x8", "zz", "0g"] {
            assert_eq!(decode_hex(text), hex::decode(text), "{text:?}");
        }
    }

    #[test]
    fn hex_spaced_cuts_long_telegrams() {
        assert_eq!(hex_spaced(&[0x80, 0x04, 0xce], 8), "80 04 CE");
        assert_eq!(hex_spaced(&[1, 2, 3], 2), "01 02 …");
        assert_eq!(hex_spaced(&[], 2), "(nothing)");
    }
}
