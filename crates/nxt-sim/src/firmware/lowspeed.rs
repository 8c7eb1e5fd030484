//! The LowSpeed (I²C) module (FW `c_lowspeed.c`, `d_lowspeed.r`, `c_cmd.c` `cCmdLS*`) and the
//! emulated LEGO ultrasonic sensor at address 0x02 behind it.
//!
//! Owns the per-port channel state machine (IDLE → INIT → LOAD_BUFFER → COMMUNICATING → DONE
//! → IDLE, sticky ERROR), the 16-byte circular receive buffers that LSREAD drains, the bus
//! timing (≈42.6 µs per bit-bang tick) and the status mapping of Part II §5. Distances come from
//! the world through [`super::Plant`]: a ping is taken on the sensor's clock and measured when
//! a read reaches it. Key types: [`LowSpeed`], [`Ultrasonic`].

use nxt_protocol::ultrasonic::{command, reg, NO_ECHO};
use nxt_protocol::Status;

use super::input::{Input, LOWSPEED, LOWSPEED_9V};
use super::Plant;
use crate::world::SonarPing;

/// Size of the LowSpeed IO map.
pub const IOMAP_SIZE: usize = nxt_protocol::iomap::lowspeed::SIZE as usize;
/// Size of one I²C buffer.
const BUF: usize = 16;
/// One bit-bang interrupt tick (48.05 MHz / 64 / 32).
const TICK_NS: u64 = 42_622;
/// Attempts before a NACK becomes a TX error (1 + `MAX_RETRY_TX_COUNT`).
const TX_ATTEMPTS: u64 = 4;

// ChannelState values, shared with the host side via `nxt_protocol::iomap`.
pub use nxt_protocol::iomap::lowspeed::channel_state::{
    COMMUNICATING, DONE, ERROR, IDLE, INIT, LOAD_BUFFER,
};

/// Error type: channel not ready.
const ERR_NOT_READY: u8 = 1;
/// Error type: TX error (NACK).
const ERR_TX: u8 = 2;

/// A circular buffer as laid out in the IO map.
#[derive(Debug, Clone, Default)]
pub struct LsBuf {
    /// Data.
    pub buf: [u8; BUF],
    /// Write index.
    pub in_ptr: u8,
    /// Read index.
    pub out_ptr: u8,
    /// Bytes to receive.
    pub bytes_to_rx: u8,
}

impl LsBuf {
    fn store(&self, r: &mut [u8]) {
        r[..BUF].copy_from_slice(&self.buf);
        r[16] = self.in_ptr;
        r[17] = self.out_ptr;
        r[18] = self.bytes_to_rx;
    }
    fn load(&mut self, r: &[u8]) {
        self.buf.copy_from_slice(&r[..BUF]);
        self.in_ptr = r[16];
        self.out_ptr = r[17];
        self.bytes_to_rx = r[18];
    }
    /// Bytes between the read and write index (what LSGETSTATUS calls "bytes ready").
    pub fn ready(&self) -> u8 {
        self.in_ptr.wrapping_sub(self.out_ptr) % BUF as u8
    }
    fn push(&mut self, b: u8) {
        let i = usize::from(self.in_ptr) % BUF;
        self.buf[i] = b;
        self.in_ptr = ((usize::from(self.in_ptr) + 1) % BUF) as u8;
    }
    fn pop(&mut self) -> u8 {
        let i = usize::from(self.out_ptr) % BUF;
        self.out_ptr = ((usize::from(self.out_ptr) + 1) % BUF) as u8;
        self.buf[i]
    }
}

/// What the ultrasonic sensor is doing (register 0x41).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SonarMode {
    /// 0x00: no measurements.
    Off,
    /// 0x01: one ping, results after 50 ms, then nothing.
    SingleShot,
    /// 0x02: a ping about every 30 ms (the power-up default).
    Continuous,
    /// 0x03: listen only; treated like continuous.
    EventCapture,
}

/// The emulated LEGO ultrasonic sensor on one port.
#[derive(Debug, Clone)]
pub struct Ultrasonic {
    /// Register 0x41.
    pub mode: SonarMode,
    /// Measurement bytes 0–7 (registers 0x42–0x49); 255 = no echo. Byte 0 is stale while
    /// `pending` holds the ping that replaced it.
    measurements: [u8; 8],
    /// The latest ping, not measured yet: most are replaced by the next one before anyone
    /// reads them, and measuring (ray casting) is the costly part, so it waits for a read.
    pending: Option<SonarPing>,
    /// Register 0x40.
    pub interval: u8,
    /// Registers 0x50–0x52.
    pub actual: [u8; 3],
    /// The register pointer the next read starts from.
    pointer: u8,
    /// When the next measurement lands (ms since brick start).
    next_ping_ms: Option<u64>,
}

impl Ultrasonic {
    fn power_up(now_ms: u64) -> Self {
        Self {
            mode: SonarMode::Continuous,
            measurements: [0; 8],
            pending: None,
            interval: 1,
            actual: [0, 1, 14],
            pointer: 0,
            next_ping_ms: Some(now_ms + CONTINUOUS_MS),
        }
    }

    /// Measurement bytes 0–7, the latest ping measured (by `plant`) if it was not yet.
    pub fn measurements(&mut self, plant: &impl Plant) -> [u8; 8] {
        if let Some(ping) = self.pending.take() {
            self.measurements[0] = plant.sonar_reading(&ping);
        }
        self.measurements
    }

    /// Read `n` bytes from the register pointer. Only a field start gives data: anything else
    /// reads 0xFF (pybricks/support#8).
    fn read(&mut self, n: usize, plant: &impl Plant) -> Vec<u8> {
        self.measurements(plant);
        let field: &[u8] = match self.pointer {
            reg::VERSION => b"V1.0\0\0\0\0",
            reg::PRODUCT_ID => b"LEGO\0\0\0\0",
            reg::SENSOR_TYPE => b"Sonar\0\0\0",
            reg::FACTORY_ZERO => &[0],
            reg::FACTORY_SCALE_FACTOR => &[1],
            reg::FACTORY_SCALE_DIVISOR => &[14],
            reg::UNITS => b"10E-2m\0",
            reg::INTERVAL => std::slice::from_ref(&self.interval),
            reg::MEASUREMENT_0..=LAST_MEASUREMENT => {
                &self.measurements[usize::from(self.pointer - reg::MEASUREMENT_0)..]
            }
            reg::ACTUAL_ZERO..=reg::ACTUAL_SCALE_DIVISOR => {
                &self.actual[usize::from(self.pointer - reg::ACTUAL_ZERO)..]
            }
            _ => return vec![0xFF; n],
        };
        let mode_byte = [self.mode_byte()];
        let field = if self.pointer == reg::COMMAND {
            &mode_byte[..]
        } else {
            field
        };
        (0..n).map(|i| field.get(i).copied().unwrap_or(0)).collect()
    }

    fn mode_byte(&self) -> u8 {
        match self.mode {
            SonarMode::Off => command::OFF,
            SonarMode::SingleShot => command::SINGLE_SHOT,
            SonarMode::Continuous => command::CONTINUOUS,
            SonarMode::EventCapture => command::EVENT_CAPTURE,
        }
    }

    /// A write: the first byte sets the register pointer, the rest are register data.
    fn write(&mut self, data: &[u8], now_ms: u64) {
        let Some((&register, rest)) = data.split_first() else {
            return;
        };
        self.pointer = register;
        let Some(&v) = rest.first() else {
            return;
        };
        match register {
            reg::INTERVAL => self.interval = v,
            reg::COMMAND => match v {
                command::OFF => {
                    self.mode = SonarMode::Off;
                    self.next_ping_ms = None;
                }
                command::SINGLE_SHOT => {
                    self.mode = SonarMode::SingleShot;
                    self.next_ping_ms = Some(now_ms + SINGLE_SHOT_MS);
                }
                command::CONTINUOUS | command::EVENT_CAPTURE => {
                    self.mode = if v == command::CONTINUOUS {
                        SonarMode::Continuous
                    } else {
                        SonarMode::EventCapture
                    };
                    self.next_ping_ms = Some(now_ms + CONTINUOUS_MS);
                }
                command::WARM_RESET => *self = Self::power_up(now_ms),
                _ => {}
            },
            reg::ACTUAL_ZERO..=reg::ACTUAL_SCALE_DIVISOR => {
                for (i, b) in rest.iter().enumerate() {
                    if let Some(slot) = self
                        .actual
                        .get_mut(usize::from(register - reg::ACTUAL_ZERO) + i)
                    {
                        *slot = *b;
                    }
                }
            }
            _ => {}
        }
    }

    fn tick(&mut self, now_ms: u64, port: u8, plant: &mut impl Plant) {
        let Some(at) = self.next_ping_ms else {
            return;
        };
        if now_ms < at {
            return;
        }
        let ping = plant.sonar_take(port);
        if ping.is_none() {
            self.measurements[0] = NO_ECHO;
        }
        self.pending = ping;
        match self.mode {
            SonarMode::SingleShot => {
                // One echo in a world of walls: the other seven slots say "no echo".
                self.measurements[1..].fill(NO_ECHO);
                self.next_ping_ms = None;
            }
            _ => {
                self.next_ping_ms = Some(at + CONTINUOUS_MS);
            }
        }
    }
}

/// The last measurement register (0x49).
const LAST_MEASUREMENT: u8 = reg::measurement(reg::MEASUREMENT_COUNT - 1);
/// Continuous-mode measurement period.
const CONTINUOUS_MS: u64 = 30;
/// Single-shot: results this long after the command.
const SINGLE_SHOT_MS: u64 = 50;

/// One port's channel.
#[derive(Debug, Clone, Default)]
pub struct Channel {
    /// Receive buffer (what LSREAD drains).
    pub inbuf: LsBuf,
    /// Transmit buffer.
    pub outbuf: LsBuf,
    /// IO map Mode: 1 transmitting, 2 receiving, 3 data received.
    pub mode: u8,
    /// IO map ChannelState.
    pub state: u8,
    /// IO map ErrorType.
    pub error_type: u8,
    /// Bytes to send, kept apart from the circular out buffer.
    tx: Vec<u8>,
    /// When the running bus transfer ends (ns since brick start).
    busy_until_ns: u64,
    /// Whether the running transfer was acknowledged.
    acked: bool,
}

/// What LSWRITE is asked to do.
#[derive(Debug, Clone)]
pub struct LsWrite<'a> {
    /// Port 0–3.
    pub port: usize,
    /// Bytes to send (address first).
    pub tx: &'a [u8],
    /// Bytes to read back.
    pub rx: u8,
}

/// The four LowSpeed channels and the sensors on them.
#[derive(Debug, Clone, Default)]
pub struct LowSpeed {
    /// Ports 1–4.
    pub channels: [Channel; 4],
    /// The ultrasonic sensor per port, present while its 9 V supply is on.
    pub sonars: [Option<Ultrasonic>; 4],
    /// IO map State byte (bit p = channel active).
    pub state_bits: u8,
    /// IO map Speed and Spare1.
    pub speed_spare: [u8; 2],
    /// Probability that an otherwise good transaction is NACKed (link-model fault).
    pub nack_probability: f64,
    /// Ports with an ultrasonic sensor plugged in (bit p = port p); an I²C transaction on any
    /// other port is NACKed, as on an empty socket.
    pub sonar_ports: u8,
    /// Transactions that read bytes from an ultrasonic sensor, counted as they end: the
    /// moment the distance is latched into the receive buffer (for the sense-to-act gap).
    pub sonar_reads: u64,
    /// Ports whose sensor is powered (bit p: `sonars[p]` is `Some`).
    live: u8,
    /// Channels that may be in a transaction (bit p: set whenever channel p may have left
    /// IDLE or ERROR, cleared once it is back at rest). Every other port's channel is at rest.
    busy: u8,
    /// No sensor's clock has anything to do before this time (ms): the earliest measurement
    /// due, as the last full pass left the sensors (0: look).
    quiet_until_ms: u64,
}

impl LowSpeed {
    /// A fresh module: ultrasonic sensors on the `sonar_ports` (bit p = port p), I²C
    /// transactions NACKed with `nack_probability`.
    pub fn new(nack_probability: f64, sonar_ports: u8) -> Self {
        Self {
            nack_probability,
            sonar_ports,
            ..Self::default()
        }
    }

    /// `MapLStoVMStat`: the status LSGETSTATUS and LSREAD report.
    pub fn status(&self, port: usize, input: &Input) -> u8 {
        let p = &input.ports[port];
        if !matches!(p.sensor_type, LOWSPEED | LOWSPEED_9V) || p.invalid_data & 1 != 0 {
            return Status::CHANNEL_NOT_READY.0;
        }
        match self.channels[port].state {
            IDLE => Status::SUCCESS.0,
            ERROR => Status::BUS_ERROR.0,
            _ => Status::PENDING_COMMUNICATION.0,
        }
    }

    /// Bytes ready on a port.
    pub fn bytes_ready(&self, port: usize) -> u8 {
        self.channels[port].inbuf.ready()
    }

    /// LSWRITE (`cCmdLSWrite`): returns the status byte.
    pub fn write(&mut self, w: &LsWrite<'_>, input: &Input) -> u8 {
        if w.tx.len() > BUF || usize::from(w.rx) > BUF {
            return Status::INVALID_SIZE.0;
        }
        let p = &input.ports[w.port];
        let ch = &mut self.channels[w.port];
        let configured = matches!(p.sensor_type, LOWSPEED | LOWSPEED_9V) && p.invalid_data & 1 == 0;
        // The firmware's precedence quirk: a channel in ERROR accepts a write even when the
        // port is not configured (and then fails to ERROR again).
        if (configured && ch.state == IDLE) || ch.state == ERROR {
            ch.tx = w.tx.to_vec();
            ch.outbuf.bytes_to_rx = 0;
            for &b in w.tx {
                ch.outbuf.push(b);
            }
            ch.inbuf.bytes_to_rx = w.rx;
            ch.state = INIT;
            ch.error_type = 0;
            self.state_bits |= 1 << w.port;
            self.busy |= 1 << w.port;
            Status::SUCCESS.0
        } else {
            Status::CHANNEL_NOT_READY.0
        }
    }

    /// LSREAD (`cCmdLSRead`): status, count and the data bytes copied (empty on error).
    pub fn read(&mut self, port: usize, input: &Input) -> (u8, u8, Vec<u8>) {
        let mut st = self.status(port, input);
        let ch = &mut self.channels[port];
        let count = ch.inbuf.ready();
        if st == Status::PENDING_COMMUNICATION.0 && count > 0 {
            st = Status::SUCCESS.0;
        }
        if st != Status::SUCCESS.0 {
            return (st, count, Vec::new());
        }
        let data = (0..count).map(|_| ch.inbuf.pop()).collect();
        (st, count, data)
    }

    /// One pass of `cLowSpeedCtrl` at `now_ms` ms since brick start, plus the sensors' own
    /// clocks. `plant` takes and measures the sonar's pings; `chance` returns a uniform
    /// number in [0, 1) for the NACK fault.
    pub fn update(
        &mut self,
        now_ms: u64,
        input: &Input,
        plant: &mut impl Plant,
        chance: &mut dyn FnMut() -> f64,
    ) {
        if self.is_quiet(now_ms, input) {
            return;
        }
        self.update_busy(now_ms, input, plant, chance);
    }

    /// [`LowSpeed::update`] in a pass that is not quiet (one in some thirty: kept out of the
    /// pass's line).
    #[inline(never)]
    fn update_busy(
        &mut self,
        now_ms: u64,
        input: &Input,
        plant: &mut impl Plant,
        chance: &mut dyn FnMut() -> f64,
    ) {
        // What `Duration::as_nanos() as u64` gave, without its 128-bit arithmetic.
        let now_ns = now_ms.wrapping_mul(1_000_000);
        // Only a sonar's port and a channel in a transaction have anything to do; any other
        // port has no sensor to power or tick and its channel is at rest. The rest are taken
        // in port order, as a loop over all four takes them.
        let mut todo = (self.sonar_ports | self.live | self.busy) & 0x0F;
        while todo != 0 {
            let port = todo.trailing_zeros() as usize;
            todo &= todo - 1;
            self.power_sensor(port, input, now_ms);
            if let Some(s) = self.sonars[port].as_mut() {
                s.tick(now_ms, port as u8, plant);
            }
            self.step_channel(port, input, now_ms, now_ns, plant, chance);
        }
        self.quiet_until_ms = self
            .sonars
            .iter()
            .filter_map(|s| s.as_ref().and_then(|s| s.next_ping_ms))
            .min()
            .unwrap_or(u64::MAX);
    }

    /// True when a pass at `now_ms` would change nothing (nearly every pass): every channel
    /// at rest, no sensor to power up or down, and no measurement due.
    fn is_quiet(&self, now_ms: u64, input: &Input) -> bool {
        self.busy == 0 && now_ms < self.quiet_until_ms && self.powered_ports(input) == self.live
    }

    /// The ports whose sensor should be powered: a sonar's port with its 9 V supply on.
    fn powered_ports(&self, input: &Input) -> u8 {
        let sonars = self.sonar_ports & 0x0F;
        // One sonar, the robot's, is the usual case: its supply alone, without the loop.
        if sonars.is_power_of_two() {
            let port = sonars.trailing_zeros() as usize;
            return if input.has_9v(port) { sonars } else { 0 };
        }
        let mut powered = 0;
        let mut todo = sonars;
        while todo != 0 {
            let port = todo.trailing_zeros() as usize;
            todo &= todo - 1;
            if input.has_9v(port) {
                powered |= 1 << port;
            }
        }
        powered
    }

    /// The sensor lives while its port's 9 V supply is on; a fresh supply means a fresh
    /// sensor in continuous mode.
    fn power_sensor(&mut self, port: usize, input: &Input, now_ms: u64) {
        // The port's bit first: the supply is only looked at on the sonar's port.
        let powered = self.sonar_ports & (1 << port) != 0 && input.has_9v(port);
        match (&self.sonars[port], powered) {
            (None, true) => {
                self.sonars[port] = Some(Ultrasonic::power_up(now_ms));
                self.live |= 1 << port;
            }
            (Some(_), false) => {
                self.sonars[port] = None;
                self.live &= !(1 << port);
            }
            _ => {}
        }
    }

    fn step_channel(
        &mut self,
        port: usize,
        input: &Input,
        now_ms: u64,
        now_ns: u64,
        plant: &impl Plant,
        chance: &mut dyn FnMut() -> f64,
    ) {
        let ch = &mut self.channels[port];
        // A channel at rest (nearly every port, nearly every pass) has nothing to do.
        if !matches!(ch.state, INIT | LOAD_BUFFER | COMMUNICATING | DONE) {
            self.busy &= !(1 << port);
            return;
        }
        let p = &input.ports[port];
        let typed = matches!(p.sensor_type, LOWSPEED | LOWSPEED_9V);
        let nack_p = self.nack_probability;
        match ch.state {
            INIT => {
                if typed {
                    ch.state = LOAD_BUFFER;
                } else {
                    ch.state = ERROR;
                    ch.error_type = ERR_NOT_READY;
                }
            }
            LOAD_BUFFER => {
                let addressed = ch.tx.first().is_some_and(|a| a & 0xFE == 0x02);
                let present = self.sonars[port].is_some();
                let faulted = nack_p > 0.0 && chance() < nack_p;
                ch.acked = addressed && present && !faulted;
                ch.busy_until_ns =
                    now_ns + bus_ticks(&ch.tx, ch.inbuf.bytes_to_rx, ch.acked) * TICK_NS;
                ch.state = COMMUNICATING;
                ch.mode = 1;
            }
            COMMUNICATING if now_ns >= ch.busy_until_ns => {
                // Consume the transmitted bytes from the out buffer.
                while ch.outbuf.ready() > 0 {
                    ch.outbuf.pop();
                }
                if !ch.acked {
                    ch.state = ERROR;
                    ch.error_type = ERR_TX;
                    ch.mode = 0;
                    return;
                }
                if let Some(s) = self.sonars[port].as_mut() {
                    s.write(ch.tx.get(1..).unwrap_or(&[]), now_ms);
                    let n = usize::from(ch.inbuf.bytes_to_rx);
                    if n > 0 {
                        for b in s.read(n, plant) {
                            ch.inbuf.push(b);
                        }
                        ch.mode = 3;
                        self.sonar_reads += 1;
                    }
                }
                ch.inbuf.bytes_to_rx = 0;
                ch.state = DONE;
            }
            DONE => {
                ch.state = IDLE;
                ch.mode = 0;
                self.state_bits &= !(1 << port);
            }
            _ => {}
        }
    }

    /// The IO map bytes (Part II §2.3).
    pub fn to_bytes(&self) -> [u8; IOMAP_SIZE] {
        let mut b = [0u8; IOMAP_SIZE];
        for (p, ch) in self.channels.iter().enumerate() {
            ch.inbuf.store(&mut b[19 * p..19 * p + 19]);
            ch.outbuf.store(&mut b[76 + 19 * p..76 + 19 * p + 19]);
            b[152 + p] = ch.mode;
            b[156 + p] = ch.state;
            b[160 + p] = ch.error_type;
        }
        b[164] = self.state_bits;
        b[165..167].copy_from_slice(&self.speed_spare);
        b
    }

    /// Take a written IO map back (every field is the module's state).
    pub fn apply_bytes(&mut self, b: &[u8; IOMAP_SIZE]) {
        for (p, ch) in self.channels.iter_mut().enumerate() {
            ch.inbuf.load(&b[19 * p..19 * p + 19]);
            ch.outbuf.load(&b[76 + 19 * p..76 + 19 * p + 19]);
            ch.mode = b[152 + p];
            let new_state = b[156 + p];
            if new_state == INIT && ch.state != INIT {
                // A program-style start through the IO map: send what the out buffer holds.
                let mut ob = ch.outbuf.clone();
                ch.tx = (0..ob.ready()).map(|_| ob.pop()).collect();
            }
            ch.state = if new_state > DONE { ERROR } else { new_state };
            ch.error_type = b[160 + p];
        }
        self.state_bits = b[164];
        self.speed_spare = [b[165], b[166]];
        // Any channel may have been started: each is looked at in the next pass.
        self.busy = 0x0F;
    }
}

/// Bus ticks of one transaction: ≈20 per byte, 7 for the restart, 6 before reading; a NACK
/// costs the address byte on each of the attempts.
fn bus_ticks(tx: &[u8], rx: u8, acked: bool) -> u64 {
    if !acked {
        return TX_ATTEMPTS * (20 + 23);
    }
    let mut t = 20 * tx.len() as u64;
    if rx > 0 {
        t += 7 + 20 + 6 + 20 * u64::from(rx);
    }
    t
}
