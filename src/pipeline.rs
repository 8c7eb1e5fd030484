//! Whether a run may pipeline its observation: the `doctor` probe that tests a brick, the
//! per-brick store of probe results in the user's config directory, and the decision a run
//! takes from `--pipeline auto|on|off` and that store.
//!
//! Why a probe: the pipelined observation (both READ IO MAPs and the LSREAD back to back, one
//! reply wait) is one round trip instead of three, but it relies on the brick keeping every
//! reply of a burst. The firmware's Bluetooth UART has two transmit slots and silently drops a
//! reply that finds both busy (`d_bt.r` `AVAILOutBuf`/`BTSendMsg`, see
//! [`crate::sim::firmware::bt_uart`]); whether a given brick's radio drains them in time is a
//! property of that brick, so it is measured on it ([`probe`]) and remembered by its Bluetooth
//! address ([`ProbeStore`]).
//!
//! The store is one JSON file, `pipeline-probes.json`, in [`config_dir`]: `$NXT_LEARN_CONFIG_DIR`
//! when set (tests point it at a temporary directory), else the platform's config directory
//! for nxt-learn (`~/.config/nxt-learn` on Linux, from the `directories` crate).
//!
//! How a run uses it (the integrator's wiring): open the link with
//! `OpenOptions::pipeline = Some(true)` so that it *can* pipeline, read the device info in
//! setup, then `let choice = choose(mode, link.kind(), &device.bt_address, &sim)` and
//! `brick.set_pipeline(choice.pipelined)`; write `choice` (a [`PlanChoice`]) into
//! `summary.json` and the trace header. Key items: [`PipelineMode`], [`PlanChoice`],
//! [`decide`], [`choose`], [`probe`], [`ProbeStore`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::brick::{Brick, BrickError, Observation};
use crate::link::{LinkError, LinkKind};

/// The environment variable that overrides the config directory.
pub const CONFIG_DIR_ENV: &str = "NXT_LEARN_CONFIG_DIR";
/// The store's file name inside the config directory.
pub const STORE_FILE: &str = "pipeline-probes.json";
/// Observations the probe sends by default.
pub const DEFAULT_PROBE_OBSERVATIONS: u32 = 200;
/// Largest sonar difference (cm) between a pipelined and a one-at-a-time read of a robot
/// standing still that still counts as agreeing: twice the ultrasonic sensor's ±3 cm jitter
/// (LEGO's figure; `configs/robot.toml` `noise_cm`) plus a centimetre of rounding. A reply put
/// in the wrong place would not be a sonar reading at all (another opcode), which the decoder
/// rejects, so the tolerance costs the probe nothing.
pub const SONAR_TOLERANCE_CM: u8 = 7;

/// `--pipeline`: how a run picks its observation plan.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    clap::ValueEnum,
    serde::Serialize,
    serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum PipelineMode {
    /// Pipeline when the brick's stored probe passed, and on the sim with Bluetooth timing.
    #[default]
    Auto,
    /// Always pipeline (on a link that can).
    On,
    /// Never pipeline: three reply round trips per observation.
    Off,
}

/// Which observation plan a run uses and why; for `summary.json` and the trace header.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct PlanChoice {
    /// True: one reply wait per observation; false: the three-round-trip plan.
    pub pipelined: bool,
    /// Why, in words a user can act on.
    pub reason: String,
}

/// One brick's stored probe result.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ProbeRecord {
    /// The brick's Bluetooth address ("00:16:53:0A:0B:0C"): the key.
    pub bt_address: String,
    /// The transport the probe ran over (`bluetooth`, `usb`, `sim`).
    pub transport: LinkKind,
    /// Every pipelined reply came, in order, and agreed with the one-at-a-time reads.
    pub ok: bool,
    /// Pipelined observations that completed and agreed.
    pub passed: u32,
    /// Pipelined observations asked for.
    pub observations: u32,
    /// Median time of a pipelined observation, ms.
    pub pipelined_ms: Option<f64>,
    /// Median time of the same observation one read at a time, ms.
    pub one_at_a_time_ms: Option<f64>,
    /// When the probe ran (RFC 3339, UTC).
    pub date: String,
    /// What went wrong, or a one-line summary when it passed.
    pub detail: String,
}

/// What the probe found (before it is stored).
pub type ProbeOutcome = ProbeRecord;

/// Where nxt-learn keeps per-user state: `$NXT_LEARN_CONFIG_DIR`, else the platform's config
/// directory; `None` when neither exists (no home directory).
pub fn config_dir() -> Option<PathBuf> {
    if let Some(d) = std::env::var_os(CONFIG_DIR_ENV).filter(|d| !d.is_empty()) {
        return Some(PathBuf::from(d));
    }
    directories::ProjectDirs::from("", "", "nxt-learn").map(|p| p.config_dir().to_path_buf())
}

/// Why the store could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// No config directory (no `$HOME`, no override).
    #[error("no config directory: set {CONFIG_DIR_ENV} or HOME")]
    NoDir,
    /// Reading or writing the file failed.
    #[error("{what} {path}: {cause}")]
    Io {
        /// What we were doing.
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// The OS error.
        cause: std::io::Error,
    },
    /// The file is not a probe store.
    #[error("{path} is not a pipelining probe store ({cause}); delete it and run `nxt-learn doctor` again")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The JSON error.
        cause: serde_json::Error,
    },
}

#[derive(Debug, Default, serde::Serialize, serde::Deserialize)]
struct StoreFile {
    version: u32,
    /// Bluetooth address (upper case) → record.
    bricks: BTreeMap<String, ProbeRecord>,
}

/// The probe results of every brick this user has probed.
#[derive(Debug, Clone)]
pub struct ProbeStore {
    path: PathBuf,
}

impl ProbeStore {
    /// The store in [`config_dir`].
    pub fn open_default() -> Result<Self, StoreError> {
        config_dir()
            .map(|d| Self::in_dir(&d))
            .ok_or(StoreError::NoDir)
    }

    /// The store in `dir`.
    pub fn in_dir(dir: &Path) -> Self {
        Self {
            path: dir.join(STORE_FILE),
        }
    }

    /// The store's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn load(&self) -> Result<StoreFile, StoreError> {
        match std::fs::read(&self.path) {
            Ok(bytes) => serde_json::from_slice(&bytes).map_err(|cause| StoreError::Parse {
                path: self.path.clone(),
                cause,
            }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(StoreFile::default()),
            Err(cause) => Err(StoreError::Io {
                what: "reading",
                path: self.path.clone(),
                cause,
            }),
        }
    }

    /// The record of the brick with this Bluetooth address, if it was probed.
    pub fn get(&self, bt_address: &str) -> Result<Option<ProbeRecord>, StoreError> {
        Ok(self.load()?.bricks.remove(&key(bt_address)))
    }

    /// Store (replace) a brick's record, atomically (write a temporary file, rename).
    pub fn put(&self, record: &ProbeRecord) -> Result<(), StoreError> {
        let mut file = self.load()?;
        file.version = 1;
        file.bricks.insert(key(&record.bt_address), record.clone());
        let io = |what, cause| StoreError::Io {
            what,
            path: self.path.clone(),
            cause,
        };
        let dir = self.path.parent().unwrap_or(Path::new("."));
        std::fs::create_dir_all(dir).map_err(|e| io("creating the directory of", e))?;
        let json = serde_json::to_vec_pretty(&file)
            .map_err(|e| io("encoding", std::io::Error::other(e)))?;
        let tmp = self.path.with_extension("json.tmp");
        std::fs::write(&tmp, json).map_err(|e| io("writing", e))?;
        std::fs::rename(&tmp, &self.path).map_err(|e| io("replacing", e))
    }
}

fn key(bt_address: &str) -> String {
    bt_address.trim().to_ascii_uppercase()
}

/// What the decision knows about the link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Target<'a> {
    /// The in-process virtual brick; `drops_back_to_back` when `--fault drop-back-to-back`
    /// is set (the run then avoids the plan that the fault breaks, as on a failed probe).
    Sim {
        /// The run injects `drop-back-to-back`.
        drops_back_to_back: bool,
        /// The link imitates Bluetooth timing; with USB or no timing the sim decides as a
        /// USB brick does (three round trips: they are 1–3 ms there, and pipelining would
        /// gain nothing but a different telegram order from the hardware runs).
        bluetooth_timing: bool,
    },
    /// A recording: the plan is the one recorded, whatever the mode.
    Replay {
        /// The recording's observations were pipelined.
        recorded_pipelined: bool,
    },
    /// A brick on USB or Bluetooth, with its stored probe (if any).
    Brick {
        /// The transport.
        transport: LinkKind,
        /// Its address, for the messages.
        bt_address: &'a str,
        /// The stored probe of this brick.
        probe: Option<&'a ProbeRecord>,
    },
}

/// The plan a run uses: pure, from the mode and what is known about the brick.
pub fn decide(mode: PipelineMode, target: Target<'_>) -> PlanChoice {
    let choice = |pipelined: bool, reason: String| PlanChoice { pipelined, reason };
    match target {
        Target::Replay { recorded_pipelined } => choice(
            recorded_pipelined,
            format!(
                "replay: the recording used the {} plan",
                plan_name(recorded_pipelined)
            ),
        ),
        _ if mode == PipelineMode::Off => choice(false, "--pipeline off".into()),
        _ if mode == PipelineMode::On => choice(true, "--pipeline on".into()),
        Target::Sim {
            drops_back_to_back: true,
            ..
        } => choice(
            false,
            "sim link with --fault drop-back-to-back: pipelined replies would be lost; three round trips".into(),
        ),
        Target::Sim {
            bluetooth_timing: false,
            ..
        } => choice(
            false,
            "sim link without Bluetooth timing: round trips are short, as on USB; three round trips".into(),
        ),
        Target::Sim { .. } => choice(
            true,
            "sim link: the virtual brick keeps back-to-back replies as the firmware does".into(),
        ),
        Target::Brick { transport, .. } if transport != LinkKind::Bluetooth => choice(
            false,
            format!("{} link: observations are not pipelined there; three round trips", kind_name(transport)),
        ),
        Target::Brick {
            bt_address, probe: None, ..
        } => choice(
            false,
            format!(
                "no pipelining probe for brick {bt_address}: three round trips (run `nxt-learn doctor --port bt:PATH` to probe it)"
            ),
        ),
        Target::Brick {
            transport,
            bt_address,
            probe: Some(p),
        } if p.transport != transport => choice(
            false,
            format!(
                "brick {bt_address} was probed over {}, not {}: three round trips (run `nxt-learn doctor` on this link)",
                kind_name(p.transport),
                kind_name(transport)
            ),
        ),
        Target::Brick {
            bt_address,
            probe: Some(p),
            ..
        } if p.ok => choice(
            true,
            format!(
                "pipelining probe of brick {bt_address} passed on {} ({} of {} observations{})",
                p.date,
                p.passed,
                p.observations,
                p.pipelined_ms
                    .map(|ms| format!(", {ms:.1} ms each"))
                    .unwrap_or_default()
            ),
        ),
        Target::Brick {
            bt_address,
            probe: Some(p),
            ..
        } => choice(
            false,
            format!(
                "pipelining not reliable on brick {bt_address} (probe of {}: {}): three round trips",
                p.date, p.detail
            ),
        ),
    }
}

/// [`decide`] with the store read for a brick: what a run calls once it knows the brick's
/// address (after setup). A store that cannot be read gives the three-round-trip plan and
/// says why. `sim` is the [`Target`] for sim and replay links (ignored for usb/bluetooth).
pub fn choose(
    mode: PipelineMode,
    transport: LinkKind,
    bt_address: &str,
    sim: Target<'_>,
) -> PlanChoice {
    // A store is opened only where it can say something: a real link's probes.
    match transport {
        LinkKind::Sim | LinkKind::Replay => decide(mode, sim),
        _ => choose_with(ProbeStore::open_default(), mode, transport, bt_address, sim),
    }
}

/// [`choose`] with the probe store given (or why it could not be opened) instead of found
/// through the environment.
pub fn choose_with(
    store: Result<ProbeStore, StoreError>,
    mode: PipelineMode,
    transport: LinkKind,
    bt_address: &str,
    sim: Target<'_>,
) -> PlanChoice {
    if matches!(transport, LinkKind::Sim | LinkKind::Replay) {
        return decide(mode, sim);
    }
    let record = match store.and_then(|s| s.get(bt_address)) {
        Ok(r) => r,
        Err(e) if mode == PipelineMode::Auto => {
            return PlanChoice {
                pipelined: false,
                reason: format!("cannot read the pipelining probe store ({e}): three round trips"),
            }
        }
        Err(_) => None,
    };
    decide(
        mode,
        Target::Brick {
            transport,
            bt_address,
            probe: record.as_ref(),
        },
    )
}

fn plan_name(pipelined: bool) -> &'static str {
    if pipelined {
        "pipelined"
    } else {
        "three-round-trip"
    }
}

fn kind_name(k: LinkKind) -> &'static str {
    match k {
        LinkKind::Usb => "usb",
        LinkKind::Bluetooth => "bluetooth",
        LinkKind::Sim => "sim",
        LinkKind::Replay => "replay",
    }
}

/// Why two observations of a standing robot disagree, if they do.
fn disagreement(p: &Observation, s: &Observation) -> Option<String> {
    if (p.left_tacho, p.right_tacho) != (s.left_tacho, s.right_tacho) {
        return Some(format!(
            "tacho counts {}/{} pipelined, {}/{} one at a time",
            p.left_tacho, p.right_tacho, s.left_tacho, s.right_tacho
        ));
    }
    if (p.left_bumper, p.right_bumper) != (s.left_bumper, s.right_bumper) {
        return Some(format!(
            "bumpers {}/{} pipelined, {}/{} one at a time",
            p.left_bumper as u8, p.right_bumper as u8, s.left_bumper as u8, s.right_bumper as u8
        ));
    }
    if p.sonar_ok != s.sonar_ok {
        return Some(format!(
            "the sonar answered {} pipelined and {} one at a time",
            if p.sonar_ok { "" } else { "not" },
            if s.sonar_ok { "" } else { "not" }
        ));
    }
    // 255 is "no echo", which the sensor reports now and then at any distance.
    let echo = p.sonar_cm != 255 && s.sonar_cm != 255;
    if p.sonar_ok && echo && p.sonar_cm.abs_diff(s.sonar_cm) > SONAR_TOLERANCE_CM {
        return Some(format!(
            "sonar {} cm pipelined, {} cm one at a time",
            p.sonar_cm, s.sonar_cm
        ));
    }
    None
}

fn median_ms(mut v: Vec<Duration>) -> Option<f64> {
    v.sort();
    v.get(v.len() / 2).map(|d| d.as_secs_f64() * 1e3)
}

/// Pipelined observation `i` of the probe: every second one is the write a run's drive
/// sends ([`Brick::drive_and_sense`]), with both wheels braked at power 0 so the robot stands
/// still; the others are observations as a run takes them.
fn pipelined_reading(brick: &mut Brick, i: u32) -> Result<Observation, BrickError> {
    if i % 2 == 1 {
        return brick.observe();
    }
    brick.drive_and_sense(0, 0)?.ok_or_else(|| {
        BrickError::Link(LinkError::Garbled(
            "the reading behind a drive (power 0) did not come back".into(),
        ))
    })
}

/// The pipelining probe: `n` pipelined readings on a set-up brick standing still, each
/// followed by the same reads one at a time (the three-round-trip plan). The pipelined ones
/// are what a run sends: observations ([`Brick::observe`]) and, every second one, the drive's
/// write with its reading behind (both wheels braked at power 0; the motors are turned off
/// afterwards). Passes when every
/// pipelined observation completes (every reply came, matched to its request by opcode and
/// module id) and agrees with its one-at-a-time twin
/// (tachos and bumpers exactly; the sonar answering in both, within [`SONAR_TOLERANCE_CM`]
/// unless one read has no echo). Stops at the first
/// failure: a lost reply is a timeout on that read (bounded by the link's timeout), never a
/// hang. Leaves the brick pipelining as it found it. The date is filled in; storing is the
/// caller's.
pub fn probe(brick: &mut Brick, n: u32, transport: LinkKind, bt_address: &str) -> ProbeOutcome {
    probe_with_progress(brick, n, transport, bt_address, &mut |_| {})
}

/// [`probe`], calling `progress(i)` after observation `i` of `n` (a Bluetooth probe of 200
/// takes more than half a minute: the person is told it is going on).
pub fn probe_with_progress(
    brick: &mut Brick,
    n: u32,
    transport: LinkKind,
    bt_address: &str,
    progress: &mut dyn FnMut(u32),
) -> ProbeOutcome {
    // The loop asks for pipelining first thing; the ask found here is put back at the end.
    let was = brick.set_pipeline(true);
    let mut pipelined = Vec::new();
    let mut single = Vec::new();
    let mut failure = None;
    if !brick.link_mut().can_pipeline() {
        failure = Some("this link sends one telegram at a time (no pipelining)".to_string());
    }
    for i in 1..=n {
        if failure.is_some() {
            break;
        }
        brick.set_pipeline(true);
        let p = match pipelined_reading(brick, i) {
            Ok(o) => o,
            Err(e) => {
                failure = Some(format!("pipelined observation {i} of {n}: {e}"));
                break;
            }
        };
        brick.set_pipeline(false);
        let s = match brick.observe() {
            Ok(o) => o,
            Err(e) => {
                failure = Some(format!("one-at-a-time observation {i} of {n}: {e}"));
                break;
            }
        };
        // More than one reply wait is the sonar answering "pending" and being polled again,
        // not a pipelining fault; lost or misplaced replies show as errors or disagreements.
        if let Some(why) = disagreement(&p, &s) {
            failure = Some(format!("observation {i} of {n}: {why}"));
        } else {
            pipelined.push(p.elapsed);
            single.push(s.elapsed);
        }
        progress(i);
    }
    brick.set_pipeline(was);
    if n >= 2 {
        // The drives braked the wheels at power 0; leave the motors off, as set-up did.
        if let Err(e) = brick.stop() {
            tracing::warn!("could not turn the motors off after the probe: {e}");
        }
    }
    let passed = pipelined.len() as u32;
    let (pipelined_ms, one_at_a_time_ms) = (median_ms(pipelined), median_ms(single));
    let detail = match &failure {
        Some(f) => f.clone(),
        None => format!(
            "{passed} pipelined observations, every reply in order and agreeing: {:.1} ms vs {:.1} ms one at a time",
            pipelined_ms.unwrap_or(0.0),
            one_at_a_time_ms.unwrap_or(0.0)
        ),
    };
    ProbeRecord {
        bt_address: bt_address.to_string(),
        transport,
        ok: failure.is_none() && passed == n,
        passed,
        observations: n,
        pipelined_ms,
        one_at_a_time_ms,
        date: humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
        detail,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn record(ok: bool, transport: LinkKind) -> ProbeRecord {
        ProbeRecord {
            bt_address: "00:16:53:0a:0b:0c".into(),
            transport,
            ok,
            passed: if ok { 200 } else { 3 },
            observations: 200,
            pipelined_ms: Some(49.7),
            one_at_a_time_ms: Some(125.0),
            date: "2026-12-17T10:00:00Z".into(),
            detail: if ok {
                "fine".into()
            } else {
                "observation 4 of 200: no reply".into()
            },
        }
    }

    #[test]
    fn the_store_keeps_one_record_per_address_case_blind() {
        let dir = tempfile::tempdir().unwrap();
        let store = ProbeStore::in_dir(&dir.path().join("sub"));
        assert_eq!(store.get("00:16:53:0A:0B:0C").unwrap(), None);
        store.put(&record(false, LinkKind::Bluetooth)).unwrap();
        store.put(&record(true, LinkKind::Bluetooth)).unwrap();
        let mut other = record(false, LinkKind::Bluetooth);
        other.bt_address = "00:16:53:01:02:03".into();
        store.put(&other).unwrap();
        let got = store.get("00:16:53:0A:0B:0C").unwrap().unwrap();
        assert!(got.ok, "the later record replaces the earlier");
        assert!(!store.get("00:16:53:01:02:03").unwrap().unwrap().ok);
        std::fs::write(store.path(), "not json").unwrap();
        let e = store.get("00:16:53:0A:0B:0C").unwrap_err();
        assert!(e.to_string().contains("delete it"), "{e}");
    }

    #[test]
    fn auto_follows_the_probe_and_the_flags_override() {
        let addr = "00:16:53:0A:0B:0C";
        fn bt<'a>(addr: &'a str, p: Option<&'a ProbeRecord>) -> Target<'a> {
            Target::Brick {
                transport: LinkKind::Bluetooth,
                bt_address: addr,
                probe: p,
            }
        }
        let good = record(true, LinkKind::Bluetooth);
        let bad = record(false, LinkKind::Bluetooth);
        let c = decide(PipelineMode::Auto, bt(addr, Some(&good)));
        assert!(c.pipelined && c.reason.contains("passed"), "{c:?}");
        let c = decide(PipelineMode::Auto, bt(addr, Some(&bad)));
        assert!(
            !c.pipelined && c.reason.contains("pipelining not reliable"),
            "{c:?}"
        );
        assert!(c.reason.contains("three round trips"), "{c:?}");
        let c = decide(PipelineMode::Auto, bt(addr, None));
        assert!(
            !c.pipelined && c.reason.contains("nxt-learn doctor"),
            "{c:?}"
        );
        assert!(decide(PipelineMode::On, bt(addr, Some(&bad))).pipelined);
        assert!(!decide(PipelineMode::Off, bt(addr, Some(&good))).pipelined);
        let usb_probe = record(true, LinkKind::Usb);
        assert!(!decide(PipelineMode::Auto, bt(addr, Some(&usb_probe))).pipelined);
        let usb = Target::Brick {
            transport: LinkKind::Usb,
            bt_address: addr,
            probe: Some(&good),
        };
        assert!(!decide(PipelineMode::Auto, usb).pipelined);
        assert!(
            decide(
                PipelineMode::Auto,
                Target::Sim {
                    drops_back_to_back: false,
                    bluetooth_timing: true
                }
            )
            .pipelined
        );
        assert!(
            !decide(
                PipelineMode::Auto,
                Target::Sim {
                    drops_back_to_back: false,
                    bluetooth_timing: false
                }
            )
            .pipelined
        );
        assert!(
            !decide(
                PipelineMode::Auto,
                Target::Sim {
                    drops_back_to_back: true,
                    bluetooth_timing: true
                }
            )
            .pipelined
        );
        let replay = Target::Replay {
            recorded_pipelined: true,
        };
        assert!(
            decide(PipelineMode::Off, replay).pipelined,
            "a replay follows its recording"
        );
        let json = serde_json::to_string(&decide(PipelineMode::Off, bt(addr, None))).unwrap();
        assert_eq!(json, r#"{"pipelined":false,"reason":"--pipeline off"}"#);
    }
}
