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

mod observe;
pub(crate) mod plan;
pub(crate) mod safety;
mod wire;

use std::time::Duration;

use crate::clock::SharedClock;
use crate::link::{Link, LinkError};

pub use nxt_protocol::Status;
pub use wire::{ReplyError, RequestError};

use plan::ObservationPlan;
use safety::{margin_for, TachoGuard};

pub use nxt_common::observation::Observation;
use nxt_core::run::step::BrickFault;
use nxt_protocol::Request;
/// Which brick ports the robot uses (0-based), from `configs/robot.toml`.
pub use nxt_sim::robot::Ports;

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

/// The run's view of a failed brick operation: its message, and whether reconnecting could
/// help.
impl From<BrickError> for BrickFault {
    fn from(e: BrickError) -> Self {
        BrickFault {
            transient: e.is_transient(),
            message: e.to_string(),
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
    /// Returns what was asked before, for a caller that puts it back.
    pub fn set_pipeline(&mut self, on: bool) -> bool {
        std::mem::replace(&mut self.opts.pipeline, on)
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
                    let r = self.ask(&wire::query(Request::GetOutputState { port: p })?, None)?;
                    TachoGuard::at(wire::decode_tacho_count(&r)?)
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
        let r = self.ask(
            &wire::query(Request::LsRead {
                port: self.ports.sonar,
            })?,
            None,
        )?;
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
