//! Typed brick operations over any [`Link`]: motors, touch sensors, the ultrasonic sensor,
//! tacho counts, battery, keep-alive, tone, firmware and device info.
//!
//! Owns the *policy* (which telegrams, with or without reply, retries, timeouts, the safety
//! tacho limit, keep-alive timing) and the per-observation accounting; the bytes are
//! `nxt_protocol`'s and the transport is the link's. Key types: [`Brick`], [`Observation`].
//!
//! **One observation per step with the fewest reply round trips** (reference Part II §2.5, §5,
//! §7): actuator commands go without reply (`0x80`); pipelined, [`Brick::observe`] writes
//! the sonar's no-reply LSWRITE, a few no-reply KEEPALIVEs, both READ IO MAPs and the LSREAD
//! in one go, so the brick (one telegram per 1 ms pass) serves the LSREAD [`SONAR_TRANSFER`]
//! after the LSWRITE, once the I²C transfer is done, and the whole observation is one reply
//! wait (`finish_pipelined` says why this and not a head start); read one at a time, it sends
//! that LSWRITE with the bumpers' read, and reads the wheels last; the wheels' counts come
//! from one READ IO MAP of the Output module and both bumpers from one of the Input module
//! ([`plan`]); LSREAD goes straight away (no LSGETSTATUS), polled again a bounded number of
//! times while pending (0x20), and the transaction restarted (bounded) on 0xDD/0xE0. That is
//! three reply round trips on the thesis ports, one when the link pipelines
//! ([`BrickOptions::pipeline`]). [`Brick::observe_one_by_one`] is the slow reference path the
//! tests and the benchmark compare against.
//!
//! Wheel counts are absolute TachoCounts; callers compute deltas. Counters are reset once, in
//! [`Brick::setup`] with the motors stopped, never during a run (that would stop the motors).
//! Each drive command carries a safety tacho limit ([`safety`]) so that a silent host leaves the
//! robot coasting to a stop within about a second.

pub mod plan;
pub mod safety;
mod wire;

use std::time::Duration;

use crate::clock::SharedClock;
use crate::link::{Link, LinkError};

pub use nxt_protocol::Status;
pub use wire::{ReplyError, RequestError};

use plan::ObservationPlan;
use safety::{margin_for, TachoGuard};

/// Which brick ports the robot uses (0-based), from `configs/robot.toml`.
pub use crate::robot::Ports;

/// The port assignment must name existing, distinct wheel ports.
fn validate_ports(p: &Ports) -> Result<(), BrickError> {
    let bad_in = [p.right_bumper, p.left_bumper, p.sonar]
        .into_iter()
        .find(|&x| x > 3);
    let bad_out = [p.right_wheel, p.left_wheel].into_iter().find(|&x| x > 2);
    if let Some(x) = bad_in {
        return Err(BrickError::Ports(format!(
            "input port {x} does not exist: inputs are 0–3 (S1–S4)"
        )));
    }
    if let Some(x) = bad_out {
        return Err(BrickError::Ports(format!(
            "output port {x} does not exist: outputs are 0–2 (A–C)"
        )));
    }
    if p.left_wheel == p.right_wheel {
        return Err(BrickError::Ports(format!(
            "both wheels are on output {}: give each its own port",
            p.left_wheel
        )));
    }
    Ok(())
}

/// Why a brick operation failed.
#[derive(Debug, thiserror::Error)]
pub enum BrickError {
    /// The link could not move the telegram.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The reply did not have the shape the command promises.
    #[error("{op}: malformed reply: {source}")]
    Protocol {
        /// The operation.
        op: &'static str,
        /// What was wrong.
        #[source]
        source: ReplyError,
    },
    /// The reply decoded to a different kind of reply than the command has (a bug in
    /// nxt-protocol or here, not in the brick).
    #[error("{op}: unexpected reply {got}")]
    UnexpectedReply {
        /// The operation.
        op: &'static str,
        /// What was decoded.
        got: String,
    },
    /// The brick answered with a non-zero status.
    #[error("{op}: the brick answered {status}")]
    Status {
        /// The operation.
        op: &'static str,
        /// The status byte.
        status: Status,
    },
    /// The request could not be built (a value out of range); nothing was sent.
    #[error("invalid request: {0}")]
    Request(#[from] RequestError),
    /// A READ IO MAP returned fewer bytes than the observation needs (clamped by the link).
    #[error("observation: {0}")]
    ShortRead(#[from] plan::PlanError),
    /// The port assignment cannot work.
    #[error("bad port assignment: {0}")]
    Ports(String),
}

impl BrickError {
    /// True when retrying or reconnecting could help: link timeouts and losses, and garbled
    /// replies (line noise).
    pub fn is_transient(&self) -> bool {
        match self {
            BrickError::Link(e) => e.is_transient(),
            BrickError::Protocol { .. } => true,
            _ => false,
        }
    }
}

/// How the brick is driven.
#[derive(Debug, Clone, PartialEq)]
pub struct BrickOptions {
    /// Send a keep-alive this often (capped at half the brick's sleep timeout).
    pub keepalive_every: Duration,
    /// Safety tacho limit at full power, in degrees (scaled by |power|/100, at least
    /// `min_safety_limit`): how far past the last observed count a wheel may turn before the
    /// brick coasts it. `None` sends no limit (runs until the next command; unsafe).
    pub safety_tacho_limit: Option<u32>,
    /// Smallest safety limit, degrees.
    pub min_safety_limit: u32,
    /// Send the observation's reads back-to-back when the link can pipeline.
    pub pipeline: bool,
    /// How often the sonar transaction is restarted after 0xDD/0xE0 before giving up (255).
    pub sonar_retries: u32,
    /// How many LSREADs may answer "pending" (0x20) per transaction.
    pub sonar_polls: u32,
    /// Wait after switching the sonar port to LOWSPEED_9V before the first I²C command.
    pub sonar_warmup: Duration,
    /// Read the sonar in each observation. A task without sonar states (wander1) can turn it
    /// off: its observations then skip the LSWRITE/LSREAD (and a broken sonar's retries) and
    /// report 255 with `sonar_ok` false.
    pub read_sonar: bool,
}

impl Default for BrickOptions {
    /// 60 s keep-alive; 350° at full power (≈ 700 °/s × 0.5 s, two 250 ms steps); no
    /// pipelining; 3 sonar restarts, 10 pending polls, 100 ms warm-up.
    fn default() -> Self {
        Self {
            keepalive_every: Duration::from_secs(60),
            safety_tacho_limit: Some(350),
            min_safety_limit: 20,
            pipeline: false,
            sonar_retries: 3,
            sonar_polls: 10,
            sonar_warmup: Duration::from_millis(100),
            read_sonar: true,
        }
    }
}

/// What one observation saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Observation {
    /// Left bumper pressed.
    pub left_bumper: bool,
    /// Right bumper pressed.
    pub right_bumper: bool,
    /// Sonar distance in cm; 255 = no echo, or the read failed after retries (see `sonar_ok`).
    pub sonar_cm: u8,
    /// The sonar read succeeded (255 then means "no echo").
    pub sonar_ok: bool,
    /// Absolute TachoCount of the left wheel (deltas are computed by the caller).
    pub left_tacho: i32,
    /// Absolute TachoCount of the right wheel.
    pub right_tacho: i32,
    /// Telegrams sent for this observation (with or without reply).
    pub exchanges: u32,
    /// Reply waits for this observation (a pipelined batch counts once).
    pub round_trips: u32,
    /// Clock time of the observation's first telegram.
    pub started: Duration,
    /// Time spent in the observation's exchanges (not the idle time between begin and finish).
    pub elapsed: Duration,
    /// The first LSREAD found the sonar's transfer still running (`0x20` pending), which
    /// cost another reply wait. The pipelined plan pads its LSREAD further on this.
    pub sonar_late: bool,
}

/// Firmware and protocol versions (GETFIRMWAREVERSION).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct FirmwareVersion {
    /// Protocol (major, minor), e.g. (1, 124).
    pub protocol: (u8, u8),
    /// Firmware (major, minor), e.g. (1, 31).
    pub firmware: (u8, u8),
}

impl std::fmt::Display for FirmwareVersion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "firmware {}.{:02}, protocol {}.{}",
            self.firmware.0, self.firmware.1, self.protocol.0, self.protocol.1
        )
    }
}

/// Brick name and Bluetooth address (GETDEVICEINFO).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct DeviceInfo {
    /// The brick's name.
    pub name: String,
    /// Bluetooth address, "00:16:53:0A:0B:0C".
    pub bt_address: String,
    /// Free user flash, bytes.
    pub free_flash: u32,
}

/// What [`Brick::setup`] found.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct BrickInfo {
    /// Versions.
    pub firmware: FirmwareVersion,
    /// Name and address.
    pub device: DeviceInfo,
    /// Battery, mV.
    pub battery_mv: u16,
    /// The brick's sleep timeout (0 = never sleeps).
    pub sleep_timeout: Duration,
    /// Whether the tacho counts could be reset (firmware with UPDATERESETCOUNT).
    pub counts_reset: bool,
}

/// Totals since the brick was created.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct LinkStats {
    /// Telegrams sent.
    pub exchanges: u64,
    /// Reply waits.
    pub round_trips: u64,
}

/// The data of the plan's READ IO MAPs, and the pipelined LSREAD reply if there was one.
type IoMapData = (Vec<Vec<u8>>, Option<Vec<u8>>);

/// Per-observation counters.
#[derive(Debug, Clone, Copy, Default)]
struct Tally {
    exchanges: u32,
    round_trips: u32,
    busy: Duration,
}

/// A brick behind a link. See the module doc for the observation strategy.
pub struct Brick {
    link: Box<dyn Link>,
    clock: SharedClock,
    ports: Ports,
    opts: BrickOptions,
    plan: ObservationPlan,
    left_guard: TachoGuard,
    right_guard: TachoGuard,
    last_tacho: (i32, i32),
    /// The begun observation: when its LSWRITE went out and its tally so far.
    /// No-reply KEEPALIVEs between the pipelined LSWRITE and the reads ([`SONAR_TRANSFER`]).
    sonar_pad: SonarPad,
    last_keepalive: Duration,
    sleep_timeout: Option<Duration>,
    stats: LinkStats,
}

impl std::fmt::Debug for Brick {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Brick")
            .field("link", &self.link.describe())
            .field("ports", &self.ports)
            .field("opts", &self.opts)
            .field("stats", &self.stats)
            .finish()
    }
}

const OP_STOP: &str = "stop";

/// The sonar's I²C transfer, from its LSWRITE being served to the distance being in the
/// buffer that LSREAD returns: ≈93 bus ticks of 42.6 µs (`c_lowspeed.c`, Part II §5) plus
/// the pass it ends in; an LSREAD served sooner finds it pending and costs a reply wait.
pub const SONAR_TRANSFER: Duration = Duration::from_millis(6);

/// The no-reply KEEPALIVEs that hold a pipelined LSREAD back until the sonar's transfer is
/// done. The brick serves one telegram of a Bluetooth chunk per 1 ms pass (`d_bt.r` 215–335,
/// see [`crate::sim::firmware::bt_uart`]), so every telegram written between the LSWRITE and
/// the LSREAD delays the LSREAD by a pass; a KEEPALIVE changes nothing but the sleep timer
/// (which the run keeps resetting anyway). The count starts at what [`SONAR_TRANSFER`] needs
/// and adapts like a margin: each LSREAD that still found the transfer running adds
/// [`PAD_STEP_UP`], each [`PAD_CALM`] on-time ones take one back (never below the start).
#[derive(Debug, Clone, Copy, Default)]
struct SonarPad {
    /// KEEPALIVEs beyond what [`SONAR_TRANSFER`] needs.
    extra: u32,
    /// On-time LSREADs since the count last changed.
    calm: u32,
}

/// What one late pipelined LSREAD adds to the padding (a late read costs a whole reply wait,
/// two passes cost 2 ms).
const PAD_STEP_UP: u32 = 2;
/// On-time pipelined LSREADs after which the padding shrinks by one.
const PAD_CALM: u32 = 200;
/// The most padding: 40 ms of passes, far beyond any transfer.
const PAD_MAX: u32 = 40;

impl SonarPad {
    /// KEEPALIVEs to write between the LSWRITE and `reads` READ IO MAPs (the LSREAD then
    /// follows them).
    fn count(&self, reads: usize) -> usize {
        let passes = SONAR_TRANSFER.as_millis() as usize;
        // The LSWRITE's pass, the pads, the reads, then the LSREAD.
        passes.saturating_sub(1 + reads) + self.extra as usize
    }

    fn note(&mut self, late: bool) {
        if late {
            self.extra = (self.extra + PAD_STEP_UP).min(PAD_MAX);
            self.calm = 0;
            return;
        }
        self.calm += 1;
        if self.calm >= PAD_CALM {
            self.extra = self.extra.saturating_sub(1);
            self.calm = 0;
        }
    }
}

impl Brick {
    /// Wrap a link. Nothing is sent until [`Brick::setup`] (or any other operation).
    pub fn new(link: Box<dyn Link>, clock: SharedClock, ports: Ports, opts: BrickOptions) -> Self {
        let plan = ObservationPlan::new(
            ports.left_wheel.min(2),
            ports.right_wheel.min(2),
            ports.left_bumper.min(3),
            ports.right_bumper.min(3),
            link.max_iomap_read(),
        );
        let now = clock.now();
        Self {
            link,
            clock,
            ports,
            opts,
            plan,
            left_guard: TachoGuard::reset(),
            right_guard: TachoGuard::reset(),
            last_tacho: (0, 0),
            sonar_pad: SonarPad::default(),
            last_keepalive: now,
            sleep_timeout: None,
            stats: LinkStats::default(),
        }
    }

    /// The ports in use.
    pub fn ports(&self) -> Ports {
        self.ports
    }

    /// Pipeline the observation's reads from now on (when the link can), or not: the plan a
    /// run picked with [`crate::pipeline::choose`], or the probe switching between the two.
    pub fn set_pipeline(&mut self, on: bool) {
        self.opts.pipeline = on;
    }

    /// True when pipelined observations are asked for (they happen when the link can too:
    /// [`Link::can_pipeline`]).
    pub fn pipelining(&self) -> bool {
        self.opts.pipeline
    }

    /// Send one telegram and return its reply (for reply-required telegrams).
    fn send(
        &mut self,
        telegram: &[u8],
        tally: Option<&mut Tally>,
    ) -> Result<Option<Vec<u8>>, BrickError> {
        let t0 = self.clock.now();
        let reply = self.link.exchange(telegram)?;
        let waited = reply.is_some();
        self.stats.exchanges += 1;
        self.stats.round_trips += waited as u64;
        if let Some(t) = tally {
            t.exchanges += 1;
            t.round_trips += waited as u32;
            t.busy += self.clock.now().saturating_sub(t0);
        }
        Ok(reply)
    }

    /// Send a reply-required telegram and return the reply bytes.
    fn ask(&mut self, telegram: &[u8], tally: Option<&mut Tally>) -> Result<Vec<u8>, BrickError> {
        self.send(telegram, tally)?.ok_or_else(|| {
            BrickError::Link(LinkError::Garbled(
                "the link returned no reply to a reply-required telegram".into(),
            ))
        })
    }

    /// Configure the sensor ports, stop the wheels and reset their counts, wait for the sonar
    /// to warm up and switch it to continuous mode, and read versions, battery and sleep
    /// timeout. Call once before driving, and again after a reconnection (on a fresh `Brick`):
    /// the counts restart at 0 then, so re-baseline wheel deltas after calling it.
    pub fn setup(&mut self) -> Result<BrickInfo, BrickError> {
        validate_ports(&self.ports)?;
        let firmware = self.firmware()?;
        self.stop()?;
        for p in [self.ports.left_bumper, self.ports.right_bumper] {
            let t = wire::set_input_mode(p, wire::SENSOR_SWITCH, wire::MODE_BOOLEAN, true)?;
            let r = self.ask(&t, None)?;
            wire::check_status("set touch sensor mode", &t, &r)?;
        }
        let t = wire::set_input_mode(
            self.ports.sonar,
            wire::SENSOR_LOWSPEED_9V,
            wire::MODE_RAW,
            true,
        )?;
        let r = self.ask(&t, None)?;
        wire::check_status("set sonar mode", &t, &r)?;
        let warm_from = self.clock.now();
        let counts_reset = self.reset_counts()?;
        self.clock.sleep_until(warm_from + self.opts.sonar_warmup);
        self.sonar_continuous()?;
        let device = self.device_info()?;
        let battery_mv = self.battery_mv()?;
        let sleep_timeout = self.sleep_timeout()?;
        Ok(BrickInfo {
            firmware,
            device,
            battery_mv,
            sleep_timeout,
            counts_reset,
        })
    }

    /// Zero both wheels' TachoCount (and the firmware's tacho target) with UPDATERESETCOUNT.
    /// On firmware without it (0xBE) the current counts are taken as the targets instead.
    fn reset_counts(&mut self) -> Result<bool, BrickError> {
        let mut all = true;
        for (i, p) in [self.ports.left_wheel, self.ports.right_wheel]
            .into_iter()
            .enumerate()
        {
            let t = wire::update_reset_count(p, true)?;
            let r = self.ask(&t, None)?;
            let guard = match wire::check_status("reset tacho count", &t, &r) {
                Ok(()) => TachoGuard::reset(),
                Err(BrickError::Status {
                    status: Status(0xBE),
                    ..
                }) => {
                    all = false;
                    tracing::warn!(
                        "firmware has no UPDATERESETCOUNT: the safety limit assumes the wheel's target is its current count"
                    );
                    let r = self.ask(&wire::get_output_state(p)?, None)?;
                    TachoGuard::at(wire::decode_output_state(&r)?.tacho_count)
                }
                Err(e) => return Err(e),
            };
            if i == 0 {
                self.left_guard = guard;
                self.last_tacho.0 = guard.target() as i32;
            } else {
                self.right_guard = guard;
                self.last_tacho.1 = guard.target() as i32;
            }
        }
        Ok(all)
    }

    /// Put the ultrasonic sensor in continuous mode (its power-up default, made sure) and
    /// flush its receive buffer. 0xE0 (port still warming up) is retried a few times.
    fn sonar_continuous(&mut self) -> Result<(), BrickError> {
        let t = wire::ls_write(self.ports.sonar, &wire::SONAR_SET_CONTINUOUS, 0, true)?;
        for attempt in 0..=self.opts.sonar_retries {
            let r = self.ask(&t, None)?;
            match wire::check_status("sonar set continuous", &t, &r) {
                Ok(()) => break,
                Err(BrickError::Status { status, .. }) if attempt < self.opts.sonar_retries => {
                    tracing::debug!(%status, "sonar not ready yet, waiting");
                    self.wait(Duration::from_millis(20));
                }
                Err(e) => {
                    tracing::warn!("sonar did not accept continuous mode: {e}");
                    break;
                }
            }
        }
        // The write with rx 0 takes a few ms; then read once to empty the buffer.
        self.wait(Duration::from_millis(10));
        let r = self.ask(&wire::ls_read(self.ports.sonar)?, None)?;
        let _ = wire::decode_ls_read(&r);
        Ok(())
    }

    fn wait(&self, d: Duration) {
        self.clock.sleep_until(self.clock.now() + d);
    }

    fn drive_one(&mut self, port: u8, power: i8, left: bool) -> Result<(), BrickError> {
        let t = self.drive_telegram(port, power, left)?;
        self.send(&t, None)?;
        Ok(())
    }

    /// The no-reply SETOUTPUTSTATE for one wheel, with its safety tacho limit.
    fn drive_telegram(&mut self, port: u8, power: i8, left: bool) -> Result<Vec<u8>, BrickError> {
        let count = if left {
            self.last_tacho.0
        } else {
            self.last_tacho.1
        };
        let limit = match self.opts.safety_tacho_limit {
            Some(full) => {
                let margin = margin_for(power, full, self.opts.min_safety_limit);
                let guard = if left {
                    &mut self.left_guard
                } else {
                    &mut self.right_guard
                };
                guard.limit_for(power, count, margin)
            }
            None => 0,
        };
        Ok(wire::set_output_state(
            port,
            power,
            wire::MODE_ON_BRAKE,
            wire::RUN_RUNNING,
            limit,
            false,
        )?)
    }

    /// Set both wheels' power (−100…100) with no-reply SETOUTPUTSTATEs, each carrying the
    /// safety tacho limit (see [`safety`]). Power 0 brakes that wheel.
    pub fn drive(&mut self, left: i8, right: i8) -> Result<(), BrickError> {
        check_powers(left, right)?;
        self.drive_one(self.ports.left_wheel, left, true)?;
        self.drive_one(self.ports.right_wheel, right, false)?;
        Ok(())
    }

    fn both_wheels(
        &mut self,
        mode: nxt_protocol::OutputMode,
        run_state: nxt_protocol::RunState,
        op: &'static str,
    ) -> Result<(), BrickError> {
        for p in [self.ports.left_wheel, self.ports.right_wheel] {
            let t = wire::set_output_state(p, 0, mode, run_state, 0, true)?;
            let r = self.ask(&t, None)?;
            wire::check_status(op, &t, &r)?;
        }
        Ok(())
    }

    /// Motors off (coast), both wheels. Waits for the brick to confirm.
    pub fn stop(&mut self) -> Result<(), BrickError> {
        self.both_wheels(wire::MODE_COAST, wire::RUN_IDLE, OP_STOP)
    }

    /// Electrical brake on both wheels (power 0, MOTORON|BRAKE, RUNNING). Waits for the brick.
    pub fn brake(&mut self) -> Result<(), BrickError> {
        self.both_wheels(wire::MODE_ON_BRAKE, wire::RUN_RUNNING, "brake")
    }

    /// The sonar's no-reply LSWRITE `[02 42]`, rx 1: it starts the I²C transaction whose end
    /// latches the distance.
    fn sonar_lswrite(&self) -> Result<Vec<u8>, BrickError> {
        Ok(wire::ls_write(
            self.ports.sonar,
            &wire::SONAR_READ_DISTANCE,
            1,
            false,
        )?)
    }

    /// Send the sonar's LSWRITE on its own; returns when it was sent.
    fn begin_sonar(&mut self, tally: &mut Tally) -> Result<Duration, BrickError> {
        let t = self.sonar_lswrite()?;
        let t0 = self.clock.now();
        self.send(&t, Some(tally))?;
        Ok(t0)
    }

    /// Read the wheels, bumpers and sonar, the sonar's LSWRITE included. Pipelined, all in
    /// one write and one reply wait; otherwise in three, in the order
    /// [`Brick::finish_one_at_a_time`] gives.
    pub fn observe(&mut self) -> Result<Observation, BrickError> {
        self.observe_behind(Vec::new())
    }

    /// Drive as [`Brick::drive`] does and, when observations are pipelined, read every
    /// sensor right behind the two commands, in the same write: the reading as this action
    /// takes effect. `Ok(None)` without pipelining (a reading after the drive would cost
    /// three more round trips), and when the commands went out but the reading did not come
    /// back (a lost reply: the write itself went out).
    ///
    /// Why: the observation the action is chosen from is latched a sense-to-act gap before
    /// the drive takes effect (about 50 ms over Bluetooth), so a step measured from one
    /// observation to the next counts the previous action's last 50 ms as this one's: its
    /// wheel travel in the reward, its turn in s′. Read behind the drive, the step's window
    /// is the action's own 250 ms, as on the thesis's on-brick loop. In one write the two
    /// wheels also start one brick pass apart, not one link send (≥ 5 ms over Bluetooth).
    pub fn drive_and_sense(
        &mut self,
        left: i8,
        right: i8,
    ) -> Result<Option<Observation>, BrickError> {
        if !self.pipelined() {
            self.drive(left, right)?;
            return Ok(None);
        }
        check_powers(left, right)?;
        let tl = self.drive_telegram(self.ports.left_wheel, left, true)?;
        let tr = self.drive_telegram(self.ports.right_wheel, right, false)?;
        match self.observe_behind(vec![tl, tr]) {
            Ok(obs) => Ok(Some(obs)),
            Err(e @ BrickError::Link(LinkError::Timeout { .. })) => {
                tracing::debug!("the reading behind the drive did not come back: {e}");
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }

    /// An observation whose write starts with `prefix` (a drive's commands, which have no
    /// reply).
    fn observe_behind(&mut self, prefix: Vec<Vec<u8>>) -> Result<Observation, BrickError> {
        let started = self.clock.now();
        let mut tally = Tally::default();
        let lsread = wire::ls_read(self.ports.sonar)?;
        let (datas, sonar) = if self.pipelined() {
            self.finish_pipelined(prefix, &lsread, &mut tally)?
        } else {
            self.finish_one_at_a_time(&lsread, &mut tally)?
        };
        let (sonar_cm, sonar_ok, sonar_late) = sonar;
        let picked = self.plan.pick(&datas)?;
        if picked.bumper_invalid {
            tracing::debug!("a bumper's data is marked invalid (just configured?)");
        }
        self.last_tacho = (picked.left_tacho, picked.right_tacho);
        Ok(Observation {
            left_bumper: picked.left_bumper,
            right_bumper: picked.right_bumper,
            sonar_cm,
            sonar_ok,
            left_tacho: picked.left_tacho,
            right_tacho: picked.right_tacho,
            exchanges: tally.exchanges,
            round_trips: tally.round_trips,
            started,
            elapsed: tally.busy,
            sonar_late,
        })
    }

    /// True when observations are pipelined: asked for ([`Brick::pipelining`]) and the link
    /// can ([`Link::can_pipeline`]).
    pub fn pipelined(&self) -> bool {
        self.opts.pipeline && self.link.can_pipeline()
    }

    /// The pipelined finish: the sonar's LSWRITE, its padding, every READ IO MAP and the
    /// LSREAD in one write, one reply wait.
    ///
    /// Why one write and not the LSWRITE a head start ahead: two writes cross a Bluetooth
    /// link with independent 10–20 ms delays, so a head start had to cover the transfer plus
    /// that 10 ms jitter, and the sonar latched ≈11 ms before the reads did. That wait was
    /// sense-to-act gap (61 ms p50 over the bluetooth model, against 52 ms this way). Within
    /// one write the brick's own passes space the telegrams, which no link jitter changes.
    fn finish_pipelined(
        &mut self,
        prefix: Vec<Vec<u8>>,
        lsread: &Vec<u8>,
        tally: &mut Tally,
    ) -> Result<(Vec<Vec<u8>>, SonarRead), BrickError> {
        let batch_ls = self.opts.read_sonar.then_some(lsread);
        let (mut datas, first_ls) = self.read_io_maps_pipelined(prefix, batch_ls, tally)?;
        datas = self.fit_plan(datas, tally)?;
        let sonar = self.read_sonar_if_used(first_ls, lsread, tally)?;
        if self.opts.read_sonar {
            self.sonar_pad.note(sonar.2);
        }
        Ok((datas, sonar))
    }

    /// The finish read one at a time: the sonar's LSWRITE and the bumpers' read first, then
    /// the LSREAD that collects the distance, then the wheels' counts.
    ///
    /// Each read is a reply round trip (about 40 ms over Bluetooth), so the order decides
    /// how old each value is when the drive it decides reaches the brick; what changes
    /// fastest goes last. That is the wheels' counts: the reward is the wheels' travel from
    /// one observation to the next, so the later they are latched, the less of that 250 ms
    /// window belongs to the previous action (its last ~50 ms here, against ~125 ms with the
    /// wheels read first). The bumpers and sonar, which choose the action, go together
    /// before them. Seeds 1–20 over the bluetooth model: the wheels first and the sonar
    /// begun ahead learned the thesis policy in 9 (wander-1) and 3 (wander-2) of 20; the
    /// bumpers and sonar first and the wheels second, 16 and 8; this order, 16 and 13-14.
    fn finish_one_at_a_time(
        &mut self,
        lsread: &[u8],
        tally: &mut Tally,
    ) -> Result<(Vec<Vec<u8>>, SonarRead), BrickError> {
        let reads = self.plan.reads.clone();
        let mut datas = vec![Vec::new(); reads.len()];
        let begun = match self.opts.read_sonar {
            true => Some(self.begin_sonar(tally)?),
            false => None,
        };
        let is_input = |r: &plan::IoRead| r.module == plan::Module::Input;
        for (i, r) in reads.iter().enumerate().filter(|(_, r)| is_input(r)) {
            datas[i] = self.read_io_map(r, tally)?;
        }
        let sonar = self.collect_sonar(begun, lsread, tally)?;
        for (i, r) in reads.iter().enumerate().filter(|(_, r)| !is_input(r)) {
            datas[i] = self.read_io_map(r, tally)?;
        }
        let datas = self.fit_plan(datas, tally)?;
        Ok((datas, sonar))
    }

    /// The LSREAD of a sonar transaction begun at `begun`, once its transfer is done (over
    /// Bluetooth the bumpers' round trip outlasts it; over USB this waits).
    fn collect_sonar(
        &mut self,
        begun: Option<Duration>,
        lsread: &[u8],
        tally: &mut Tally,
    ) -> Result<SonarRead, BrickError> {
        let Some(t0) = begun else {
            return Ok(NO_SONAR);
        };
        let ready = t0 + SONAR_TRANSFER + self.link.request_jitter();
        self.clock.sleep_until(ready);
        self.read_sonar(None, lsread, tally)
    }

    fn read_sonar_if_used(
        &mut self,
        first: Option<Vec<u8>>,
        lsread: &[u8],
        tally: &mut Tally,
    ) -> Result<SonarRead, BrickError> {
        match self.opts.read_sonar {
            true => self.read_sonar(first, lsread, tally),
            false => Ok(NO_SONAR),
        }
    }

    /// One READ IO MAP with its reply.
    fn read_io_map(&mut self, r: &plan::IoRead, tally: &mut Tally) -> Result<Vec<u8>, BrickError> {
        let t = wire::read_io_map(r.module, r.offset, r.len)?;
        let reply = self.ask(&t, Some(tally))?;
        wire::decode_io_map(&reply)
    }

    /// The replies, or, where the link clamps READ IO MAP below what the plan assumed (a sim
    /// link with USB timing, say), the reads split to fit and read again, once.
    fn fit_plan(
        &mut self,
        datas: Vec<Vec<u8>>,
        tally: &mut Tally,
    ) -> Result<Vec<Vec<u8>>, BrickError> {
        let Some(n) = self.plan.clamped_to(&datas) else {
            return Ok(datas);
        };
        tracing::info!("the link returns at most {n} bytes per io map read; splitting reads");
        self.plan = self.plan_for(n);
        let reads = self.plan.reads.clone();
        reads.iter().map(|r| self.read_io_map(r, tally)).collect()
    }

    /// The observation plan for this robot on a link returning at most `max_read` bytes.
    fn plan_for(&self, max_read: u16) -> ObservationPlan {
        ObservationPlan::new(
            self.ports.left_wheel.min(2),
            self.ports.right_wheel.min(2),
            self.ports.left_bumper.min(3),
            self.ports.right_bumper.min(3),
            max_read,
        )
    }

    /// Send the plan's READ IO MAPs back to back, with the sonar's LSWRITE and padding ahead
    /// of them and `lsread` behind them when there is one, and return their data and the
    /// LSREAD's reply.
    fn read_io_maps_pipelined(
        &mut self,
        prefix: Vec<Vec<u8>>,
        lsread: Option<&Vec<u8>>,
        tally: &mut Tally,
    ) -> Result<IoMapData, BrickError> {
        let reads: Vec<Vec<u8>> = self
            .plan
            .reads
            .iter()
            .map(|r| wire::read_io_map(r.module, r.offset, r.len))
            .collect::<Result<_, _>>()?;
        let n_reads = reads.len();
        let mut batch = prefix;
        if lsread.is_some() {
            batch.push(self.sonar_lswrite()?);
            let pad = self.sonar_pad.count(n_reads);
            batch.extend(std::iter::repeat_with(|| wire::keep_alive(false)).take(pad));
        }
        let ahead = batch.len();
        batch.extend(reads);
        batch.extend(lsread.cloned());
        let t0 = self.clock.now();
        let replies = self.link.exchange_pipelined(&batch)?;
        let n = batch.len() as u32;
        self.stats.exchanges += n as u64;
        self.stats.round_trips += 1;
        tally.exchanges += n;
        tally.round_trips += 1;
        tally.busy += self.clock.now().saturating_sub(t0);
        // The LSWRITE and the KEEPALIVEs ahead of the reads have no reply.
        let mut replies = replies.into_iter().skip(ahead);
        let mut datas = Vec::with_capacity(n_reads);
        for _ in 0..n_reads {
            let r = replies.next().flatten().ok_or_else(missing_reply)?;
            datas.push(wire::decode_io_map(&r)?);
        }
        let ls = match lsread {
            Some(_) => Some(replies.next().flatten().ok_or_else(missing_reply)?),
            None => None,
        };
        Ok((datas, ls))
    }

    /// Finish the begun sonar transaction: LSREAD straight away, poll while pending, restart
    /// on errors; 255 and `false` once the retries are spent. The third value: the first
    /// LSREAD found the transfer pending.
    fn read_sonar(
        &mut self,
        mut reply: Option<Vec<u8>>,
        lsread: &[u8],
        tally: &mut Tally,
    ) -> Result<(u8, bool, bool), BrickError> {
        let mut polls = 0;
        let mut restarts = 0;
        let mut late = None;
        loop {
            let r = match reply.take() {
                Some(r) => r,
                None => self.ask(lsread, Some(tally))?,
            };
            let outcome = wire::decode_ls_read(&r)?;
            let was_late = *late.get_or_insert(matches!(outcome, wire::LsRead::Pending));
            let restart_after = match outcome {
                wire::LsRead::Data(bytes) => match bytes.last() {
                    Some(&cm) => return Ok((cm, true, was_late)),
                    None => Duration::ZERO, // idle with nothing: our LSWRITE was not taken
                },
                wire::LsRead::Pending => {
                    polls += 1;
                    if polls <= self.opts.sonar_polls {
                        self.wait(Duration::from_millis(1));
                        continue;
                    }
                    Duration::ZERO
                }
                wire::LsRead::Failed(status) => {
                    tracing::debug!(%status, "sonar transaction failed, restarting");
                    Duration::from_millis(5)
                }
            };
            restarts += 1;
            if restarts > self.opts.sonar_retries {
                tracing::warn!(
                    "sonar read failed after {} restarts",
                    self.opts.sonar_retries
                );
                return Ok((255, false, was_late));
            }
            self.wait(restart_after);
            polls = 0;
            let t0 = self.begin_sonar(tally)?;
            self.clock.sleep_until(t0 + SONAR_TRANSFER);
        }
    }

    /// The reference path, one sensor at a time as most libraries do it: GETINPUTVALUES per
    /// bumper, GETOUTPUTSTATE per wheel, then LSWRITE, LSGETSTATUS polls and LSREAD, all with
    /// replies. Same values as [`Brick::observe`], many more round trips.
    pub fn observe_one_by_one(&mut self) -> Result<Observation, BrickError> {
        let started = self.clock.now();
        let mut tally = Tally::default();
        let bumper = |brick: &mut Self, port: u8, tally: &mut Tally| -> Result<bool, BrickError> {
            let r = brick.ask(&wire::get_input_values(port)?, Some(tally))?;
            Ok(wire::decode_input_values(&r)?.scaled != 0)
        };
        let left_bumper = bumper(self, self.ports.left_bumper, &mut tally)?;
        let right_bumper = bumper(self, self.ports.right_bumper, &mut tally)?;
        let wheel = |brick: &mut Self, port: u8, tally: &mut Tally| -> Result<i32, BrickError> {
            let r = brick.ask(&wire::get_output_state(port)?, Some(tally))?;
            Ok(wire::decode_output_state(&r)?.tacho_count)
        };
        let left_tacho = wheel(self, self.ports.left_wheel, &mut tally)?;
        let right_tacho = wheel(self, self.ports.right_wheel, &mut tally)?;
        let (sonar_cm, sonar_ok) = self.sonar_with_status(&mut tally)?;
        self.last_tacho = (left_tacho, right_tacho);
        Ok(Observation {
            left_bumper,
            right_bumper,
            sonar_cm,
            sonar_ok,
            left_tacho,
            right_tacho,
            exchanges: tally.exchanges,
            round_trips: tally.round_trips,
            started,
            elapsed: tally.busy,
            sonar_late: false,
        })
    }

    /// nxt-python's sonar sequence: LSWRITE with reply, LSGETSTATUS until a byte is ready
    /// (0x20 swallowed, at most 30 polls), LSREAD; the whole transaction retried on errors.
    fn sonar_with_status(&mut self, tally: &mut Tally) -> Result<(u8, bool), BrickError> {
        let port = self.ports.sonar;
        'attempt: for _ in 0..=self.opts.sonar_retries {
            let t = wire::ls_write(port, &wire::SONAR_READ_DISTANCE, 1, true)?;
            let r = self.ask(&t, Some(tally))?;
            if wire::check_status("sonar lswrite", &t, &r).is_err() {
                self.wait(Duration::from_millis(5));
                continue;
            }
            let mut ready = false;
            for _ in 0..30 {
                let r = self.ask(&wire::ls_get_status(port)?, Some(tally))?;
                match wire::decode_ls_status(&r)? {
                    wire::LsStatus::Ready(n) if n >= 1 => {
                        ready = true;
                        break;
                    }
                    wire::LsStatus::Ready(_) | wire::LsStatus::Pending => {}
                    wire::LsStatus::Failed(_) => continue 'attempt,
                }
            }
            if !ready {
                continue;
            }
            let r = self.ask(&wire::ls_read(port)?, Some(tally))?;
            if let wire::LsRead::Data(bytes) = wire::decode_ls_read(&r)? {
                if let Some(&cm) = bytes.last() {
                    return Ok((cm, true));
                }
            }
        }
        Ok((255, false))
    }

    /// Send a no-reply KEEPALIVE when one is due; call every step.
    pub fn keep_alive_if_due(&mut self) -> Result<(), BrickError> {
        let mut every = self.opts.keepalive_every;
        if let Some(s) = self.sleep_timeout.filter(|s| !s.is_zero()) {
            every = every.min(s / 2);
        }
        let now = self.clock.now();
        if now.saturating_sub(self.last_keepalive) >= every {
            self.send(&wire::keep_alive(false), None)?;
            self.last_keepalive = now;
        }
        Ok(())
    }

    /// Battery voltage, mV.
    pub fn battery_mv(&mut self) -> Result<u16, BrickError> {
        let r = self.ask(&wire::get_battery_level(), None)?;
        wire::decode_battery(&r)
    }

    /// Play a tone (no reply). The firmware clamps the frequency to 220–14080 Hz.
    pub fn play_tone(&mut self, hz: u16, ms: u16) -> Result<(), BrickError> {
        self.send(&wire::play_tone(hz, ms, false), None)?;
        Ok(())
    }

    /// Firmware and protocol versions.
    pub fn firmware(&mut self) -> Result<FirmwareVersion, BrickError> {
        let r = self.ask(&wire::get_firmware_version(), None)?;
        wire::decode_firmware(&r)
    }

    /// Brick name, Bluetooth address and free flash.
    pub fn device_info(&mut self) -> Result<DeviceInfo, BrickError> {
        let r = self.ask(&wire::get_device_info(), None)?;
        wire::decode_device_info(&r)
    }

    /// The brick's sleep timeout, read with a reply-required KEEPALIVE (which also resets the
    /// brick's sleep timer).
    pub fn sleep_timeout(&mut self) -> Result<Duration, BrickError> {
        let now = self.clock.now();
        let r = self.ask(&wire::keep_alive(true), None)?;
        let ms = wire::decode_keep_alive(&r)?;
        self.last_keepalive = now;
        let d = Duration::from_millis(ms as u64);
        self.sleep_timeout = Some(d);
        Ok(d)
    }

    /// The link, for callers that need raw access (doctor's latency probe, fault injection).
    pub fn link_mut(&mut self) -> &mut dyn Link {
        &mut *self.link
    }

    /// Give the link back.
    pub fn into_link(self) -> Box<dyn Link> {
        self.link
    }

    /// Totals since the brick was created.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }
}

/// A sonar read: distance in cm, whether it is valid, whether the first LSREAD found the
/// transfer still running.
type SonarRead = (u8, bool, bool);

/// The sonar read of an observation that does not read the sonar.
const NO_SONAR: SonarRead = (255, false, false);

fn check_powers(left: i8, right: i8) -> Result<(), BrickError> {
    for p in [left, right] {
        if !(-100..=100).contains(&p) {
            return Err(RequestError::PowerOutOfRange { power: p }.into());
        }
    }
    Ok(())
}

fn missing_reply() -> BrickError {
    BrickError::Link(LinkError::Garbled(
        "a pipelined exchange returned fewer replies than requests".into(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_padding_starts_at_the_transfer_grows_with_late_reads_and_shrinks_when_calm() {
        let mut p = SonarPad::default();
        // 6 passes: the LSWRITE's, three KEEPALIVEs, two reads; the LSREAD is the 7th.
        assert_eq!(p.count(2), 3);
        assert_eq!(p.count(1), 4, "one read fewer, one pad more");
        p.note(true);
        assert_eq!(p.count(2), 3 + PAD_STEP_UP as usize);
        for _ in 0..PAD_CALM - 1 {
            p.note(false);
        }
        assert_eq!(
            p.count(2),
            3 + PAD_STEP_UP as usize,
            "not calm for long enough"
        );
        p.note(false);
        assert_eq!(p.count(2), 2 + PAD_STEP_UP as usize);
        for _ in 0..100 {
            p.note(true);
        }
        assert_eq!(p.count(2), 3 + PAD_MAX as usize);
        for _ in 0..PAD_CALM * 100 {
            p.note(false);
        }
        assert_eq!(p.count(2), 3, "never below what the transfer needs");
    }
}
