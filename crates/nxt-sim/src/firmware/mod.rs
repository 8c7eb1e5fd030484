//! Firmware emulation: a virtual NXT brick that answers direct-command and system-command
//! telegrams like the LEGO firmware 1.31, driving and sensing a 2D world.
//!
//! Execution model (protocol reference Part II §0): the brick runs 1 ms passes. In each pass
//! Comm runs first and takes at most one queued telegram per interface (USB, Bluetooth), which
//! is answered from the state the previous pass left; then Input, LowSpeed, Output (which steps
//! the world one millisecond) and Ui. Time is passed in ([`VirtualBrick::receive`],
//! [`VirtualBrick::run_until`]); nothing here reads a clock or sleeps, so the same brick serves
//! virtual-clock tests, `--speed max` and the real-time pty server.
//!
//! Owns the module state machines ([`output`], [`input`], [`lowspeed`], [`ui`]), the IO maps
//! ([`iomap`]) and the interpreter ([`comm`]). Leaves physics and sensing to
//! [`crate::world::World`] (seen through [`Plant`]) and transport timing to
//! [`crate::link_model`]. Key type: [`VirtualBrick`].

pub mod bt_uart;
pub mod comm;
pub mod input;
pub mod iomap;
pub mod loader;
pub mod lowspeed;
pub mod output;
pub mod ui;

use std::collections::VecDeque;
use std::time::Duration;

use nxt_protocol::opcode as opc;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::robot::RobotConfig;
use crate::world::{SonarPing, World, WorldError};

pub use output::MotorSnapshot;

/// What the firmware needs from the world, one millisecond at a time.
pub trait Plant {
    /// Advance `dt_s` seconds with these PWMs and brake bits; returns the degrees each output
    /// shaft turned.
    fn step(&mut self, dt_s: f64, pwm: [i8; 3], brake: [bool; 3], battery_mv: u16) -> [f64; 3];
    /// The A/D value (0–1023) on a sensor port (0-based).
    fn analog_raw(&self, port: u8) -> u16;
    /// One ultrasonic ping on a port, taken now and measured when [`Plant::sonar_reading`]
    /// asks; `None` when there is no sonar on the port.
    fn sonar_take(&mut self, port: u8) -> Option<SonarPing>;
    /// What a ping measured: the distance in cm (255 = no echo).
    fn sonar_reading(&self, ping: &SonarPing) -> u8;
}

impl Plant for World {
    fn step(&mut self, dt_s: f64, pwm: [i8; 3], brake: [bool; 3], battery_mv: u16) -> [f64; 3] {
        World::step(self, dt_s, pwm, brake, battery_mv)
    }
    #[inline]
    fn analog_raw(&self, port: u8) -> u16 {
        World::analog_raw(self, port)
    }
    fn sonar_take(&mut self, port: u8) -> Option<SonarPing> {
        World::sonar_take(self, port)
    }
    fn sonar_reading(&self, ping: &SonarPing) -> u8 {
        World::sonar_reading(self, ping)
    }
}

/// Which interface a telegram came in on. It decides the receive-buffer size and the READ IO
/// MAP clamp (55 bytes on USB, 119 on Bluetooth).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Interface {
    /// USB bulk endpoint: 64-byte buffer.
    Usb,
    /// Bluetooth UART: 128-byte buffer.
    Bluetooth,
}

impl Interface {
    /// The firmware's receive buffer for this interface.
    pub fn buffer_len(self) -> usize {
        match self {
            Interface::Usb => 64,
            Interface::Bluetooth => 128,
        }
    }

    /// Largest READ IO MAP payload on this interface.
    pub fn max_iomap_read(self) -> usize {
        self.buffer_len() - 9
    }

    fn index(self) -> usize {
        match self {
            Interface::Usb => 0,
            Interface::Bluetooth => 1,
        }
    }
}

/// How to build a virtual brick.
#[derive(Debug, Clone)]
pub struct SimOptions {
    /// World name (`configs/worlds/<name>.toml`) or path.
    pub world: String,
    /// The robot in the world.
    pub robot: RobotConfig,
    /// Seed for everything random (world noise, sensor faults, the Bluetooth address).
    pub seed: u64,
    /// Minutes without KEEPALIVE before the brick powers off (0 = never).
    pub sleep_timeout_min: u8,
    /// Battery voltage at power-on, in mV.
    pub battery_mv: u16,
    /// Probability that an I²C transaction is NACKed (0 = a healthy sensor).
    pub i2c_nack_probability: f64,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            world: "scenario-a".to_string(),
            robot: RobotConfig::default_thesis(),
            seed: 0,
            sleep_timeout_min: 10,
            battery_mv: 8400,
            i2c_nack_probability: 0.0,
        }
    }
}

/// Why a virtual brick could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The world did not load.
    #[error(transparent)]
    World(#[from] WorldError),
    /// An option is out of range.
    #[error("{0}")]
    BadOption(String),
}

/// The firmware's modules without the world: state machines and the interpreter.
#[derive(Debug, Clone)]
pub struct Firmware {
    /// Passes run so far; the next pass runs at `pass` ms.
    pub pass: u64,
    /// Output module and motor driver.
    pub output: output::Output,
    /// Input module.
    pub input: input::Input,
    /// LowSpeed module and the sensors on it.
    pub lowspeed: lowspeed::LowSpeed,
    /// Battery and sleep.
    pub ui: ui::Ui,
    /// Brick name (GETDEVICEINFO / SETBRICKNAME).
    pub name: Vec<u8>,
    /// Bluetooth address.
    pub bt_address: [u8; 6],
    /// Open FIND FIRST/NEXT MODULE search: pattern and next table index.
    search: Option<(String, usize)>,
    /// The flash file system.
    loader: loader::Loader,
    rng: ChaCha8Rng,
    /// When sensors were read and motors driven, for the sense-to-act gap.
    pub sense_act: SenseAct,
}

/// The sense-to-act gap on the brick's own clock: from the first sensor latch after a drive
/// (the earliest latch of the observation the next action is chosen from) to the next
/// drive. The host can only estimate it from send times; the virtual brick knows it.
///
/// A latch is the pass that serves a read of what chooses the action, the sensors on the
/// input ports (GETINPUTVALUES, READ IO MAP of the Input module, LSREAD), or the pass in
/// which a sonar's I²C transaction ends: the sensor's distance register is read on the bus
/// then (`c_lowspeed.c` 167–181: once `dLowSpeedComRxStatus` reports the bytes received,
/// they are copied into the IO map's InBuf and the channel goes to LOWSPEED_DONE), not when
/// the LSWRITE that starts it is served some 5 ms earlier. The wheels' counts
/// (GETOUTPUTSTATE, READ IO MAP of the Output module) feed the reward, not the state.
///
/// Reads that come in the drive's own burst (served pass after pass behind its
/// SETOUTPUTSTATE, with no idle pass between: one write, one telegram per pass) are the
/// host's reading of the moment the action takes effect, which learns the step; they chose
/// nothing, so they start no gap.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SenseAct {
    /// Pass of the first sensor read since the last drive.
    first_read: Option<u64>,
    /// The gap of the latest drive that followed a read, ms.
    pub last_gap_ms: Option<u64>,
    /// The pass that served the last telegram.
    last_served: Option<u64>,
    /// Telegrams are still being served in the burst a drive began.
    in_drive_burst: bool,
}

/// The Input module's id as it stands in a READ IO MAP (little-endian, bytes 2–5).
const INPUT_MODULE_ID: [u8; 4] = nxt_protocol::iomap::INPUT.to_le_bytes();

impl SenseAct {
    /// A sensor value was latched at pass `pass`.
    fn latch(&mut self, pass: u64) {
        if !self.in_drive_burst {
            self.first_read.get_or_insert(pass);
        }
    }

    /// Note telegram `t` served at pass `pass`.
    fn note(&mut self, t: &[u8], pass: u64) {
        if self.last_served.is_none_or(|p| p + 1 < pass) {
            self.in_drive_burst = false;
        }
        self.last_served = Some(pass);
        match (t.first().map(|b| b & opc::SYSTEM), t.get(1).copied()) {
            // GETINPUTVALUES, LSREAD, READ IO MAP of the Input module.
            (Some(opc::DIRECT), Some(opc::GET_INPUT_VALUES | opc::LS_READ)) => self.latch(pass),
            (Some(opc::SYSTEM), Some(opc::READ_IO_MAP))
                if t.get(2..6) == Some(&INPUT_MODULE_ID) =>
            {
                self.latch(pass)
            }
            // SETOUTPUTSTATE: the first one after a read is the drive the read decided.
            (Some(opc::DIRECT), Some(opc::SET_OUTPUT_STATE)) => {
                if let Some(r) = self.first_read.take() {
                    self.last_gap_ms = Some(pass.saturating_sub(r));
                }
                self.in_drive_burst = true;
            }
            _ => {}
        }
    }
}

impl Firmware {
    /// A freshly powered-on brick with an ultrasonic sensor on `sonar_port` (0-based; `None`
    /// for no sonar).
    pub fn new(
        seed: u64,
        battery_mv: u16,
        sleep_timeout_min: u8,
        nack_probability: f64,
        sonar_port: Option<u8>,
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x4e58_545f_4649_524d);
        let tail: [u8; 3] = rng.gen();
        let lowspeed = lowspeed::LowSpeed::new(
            nack_probability,
            sonar_port.filter(|&p| p < 4).map_or(0, |p| 1 << p),
        );
        Self {
            pass: 0,
            output: output::Output::default(),
            input: input::Input::default(),
            lowspeed,
            ui: ui::Ui::new(battery_mv, sleep_timeout_min),
            name: b"NXT".to_vec(),
            bt_address: [0x00, 0x16, 0x53, tail[0], tail[1], tail[2]],
            search: None,
            loader: loader::Loader::new(),
            rng,
            sense_act: SenseAct::default(),
        }
    }

    /// True once the sleep timer has powered the brick off.
    pub fn is_off(&self) -> bool {
        self.ui.off
    }

    /// One 1 ms pass. `telegrams` are the ones Comm takes this pass (at most one per
    /// interface); the replies come back in the same order.
    pub fn pass(
        &mut self,
        telegrams: &[(Interface, Vec<u8>)],
        plant: &mut impl Plant,
    ) -> Vec<(Interface, Vec<u8>)> {
        let mut replies = Vec::new();
        if !self.ui.off {
            for (iface, t) in telegrams {
                self.sense_act.note(t, self.pass);
                if let Some(r) = self.interpret(*iface, t) {
                    replies.push((*iface, r));
                }
            }
        }
        self.run_modules(plant);
        replies
    }

    /// The pass after Comm: Input, LowSpeed, Output (stepping the world) and Ui, as
    /// [`Firmware::pass`] runs them after the telegrams; alone, a pass with none.
    fn run_modules(&mut self, plant: &mut impl Plant) {
        let pass = self.pass;
        self.input.update(pass, |p| plant.analog_raw(p));
        let rng = &mut self.rng;
        let sonar_reads = self.lowspeed.sonar_reads;
        self.lowspeed
            .update(pass, &self.input, &mut *plant, &mut || rng.gen::<f64>());
        if self.lowspeed.sonar_reads != sonar_reads {
            self.sense_act.latch(pass);
        }
        if self.ui.off {
            self.output.power_off();
        }
        let (pwm, brake) = self.output.control();
        let degrees = plant.step(0.001, pwm, brake, self.ui.battery_mv);
        self.output.count(degrees);
        self.ui.update(pass, pwm);
        if self.ui.off {
            self.output.power_off();
        }
        self.pass += 1;
    }
}

/// The first pass `p` whose time `Duration::from_millis(p)` is at or after `at`.
fn first_pass_at(at: Duration) -> u64 {
    u64::try_from(at.as_nanos().div_ceil(1_000_000)).unwrap_or(u64::MAX)
}

/// One reply the brick sent, with the telegram it answers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    /// The id [`VirtualBrick::receive`] gave the telegram this answers.
    pub id: u64,
    /// The pass that produced it.
    pub produced: Duration,
    /// How long it waited in the UART's next slot behind an earlier reply (Bluetooth only).
    pub queued: Duration,
    /// The interface it goes out on.
    pub iface: Interface,
    /// The reply telegram (no length prefix).
    pub bytes: Vec<u8>,
}

/// The virtual brick: the firmware, the world it drives, and the queues between them and the
/// host. Telegrams wait in a per-interface queue until their pass; replies wait until polled.
/// Bluetooth replies go through the UART's two transmit slots ([`bt_uart`]), which drop a
/// reply finding both busy, as `BTSendMsg` does.
#[derive(Debug)]
pub struct VirtualBrick {
    fw: Firmware,
    world: World,
    queues: [VecDeque<(Duration, u64, Vec<u8>)>; 2],
    replies: VecDeque<Reply>,
    bt_uart: bt_uart::BtUart,
    next_id: u64,
    /// When the world's wheels get held (the `stall@MS` fault), in brick time.
    jam_at: Option<Duration>,
    /// Passes before this one find no telegram due: every queue's first telegram arrives
    /// later (0: not known, look again). Set when a pass finds none due, cleared by
    /// [`VirtualBrick::receive`]; it spares the idle passes between telegrams comparing
    /// arrival times.
    idle_until: u64,
}

impl VirtualBrick {
    /// Power on a brick in a freshly loaded world.
    pub fn new(opts: SimOptions) -> Result<Self, SimError> {
        if !(0.0..=1.0).contains(&opts.i2c_nack_probability) {
            return Err(SimError::BadOption(format!(
                "i2c NACK probability {} is out of range: give a value from 0 to 1",
                opts.i2c_nack_probability
            )));
        }
        let world = World::load(&opts.world, opts.robot.clone(), opts.seed)?;
        Ok(Self::with_world(world, &opts))
    }

    /// Power on a brick in a world built elsewhere (tests place the robot first).
    pub fn with_world(world: World, opts: &SimOptions) -> Self {
        Self {
            fw: Firmware::new(
                opts.seed,
                opts.battery_mv,
                opts.sleep_timeout_min,
                opts.i2c_nack_probability.clamp(0.0, 1.0),
                Some(opts.robot.ports.sonar),
            ),
            world,
            queues: [VecDeque::new(), VecDeque::new()],
            replies: VecDeque::new(),
            bt_uart: bt_uart::BtUart::firmware(),
            next_id: 0,
            jam_at: None,
            idle_until: 0,
        }
    }

    /// Replace the Bluetooth UART's transmit model (the `drop-back-to-back` fault uses
    /// [`bt_uart::BtUart::held`]).
    pub fn set_bt_uart(&mut self, uart: bt_uart::BtUart) {
        self.bt_uart = uart;
    }

    /// Let the battery drain with use (the `battery-drain` fault); by default its charge
    /// stays where it started.
    pub fn set_battery_drain(&mut self, on: bool) {
        self.fw.ui.drains = on;
    }

    /// Hold the world's wheels from brick time `at` on (`None`: never), for the `stall@MS`
    /// fault; checked at every pass, so the jam starts in the pass of `at` however lazily the
    /// brick is run.
    pub fn jam_wheels_at(&mut self, at: Option<Duration>) {
        self.jam_at = at;
    }

    /// The latest sense-to-act gap on the brick's clock ([`SenseAct`]).
    pub fn sense_to_act(&self) -> Option<Duration> {
        self.fw.sense_act.last_gap_ms.map(Duration::from_millis)
    }

    /// Bluetooth replies the UART dropped so far (both transmit slots busy).
    pub fn dropped_replies(&self) -> u64 {
        self.bt_uart.dropped()
    }

    /// A telegram (no length prefix) arriving over `iface` at `at` (time since brick start);
    /// it is served in the first pass at or after `at`, after earlier queued ones. A sleeping
    /// brick drops it. Returns the telegram's id (1, 2, … in call order), which its
    /// [`Reply::id`] carries.
    pub fn receive(&mut self, at: Duration, iface: Interface, telegram: Vec<u8>) -> u64 {
        self.next_id += 1;
        let id = self.next_id;
        if self.fw.is_off() {
            return id;
        }
        let q = &mut self.queues[iface.index()];
        // Keep arrival order even if a caller's delays are out of order.
        let pos = q
            .iter()
            .rposition(|(t, _, _)| *t <= at)
            .map_or(0, |i| i + 1);
        q.insert(pos, (at, id, telegram));
        self.idle_until = 0;
        id
    }

    /// Run 1 ms passes up to and including `until`.
    pub fn run_until(&mut self, until: Duration) {
        let last = until.as_millis() as u64;
        while self.fw.pass <= last {
            self.run_pass();
        }
    }

    /// Run exactly one pass.
    pub fn run_pass(&mut self) {
        if let Some(t) = self.jam_at {
            if Duration::from_millis(self.fw.pass) >= t && !self.world.jammed() {
                self.world.set_jammed(true);
            }
        }
        if self.fw.pass < self.idle_until {
            self.idle_pass();
        } else {
            self.busy_pass();
        }
    }

    /// A pass in which Comm takes no telegram (nearly every pass): the modules run as they
    /// do after it.
    fn idle_pass(&mut self) {
        self.fw.run_modules(&mut self.world);
        self.drop_queued_if_off();
    }

    /// A brick that powered off in this pass answers nothing more: its queued telegrams go.
    fn drop_queued_if_off(&mut self) {
        if self.fw.is_off() {
            for q in &mut self.queues {
                q.clear();
            }
        }
    }

    /// A pass that may find a telegram due. Kept out of [`VirtualBrick::run_pass`], so the
    /// idle passes do not pay for its registers.
    #[inline(never)]
    fn busy_pass(&mut self) {
        let now = Duration::from_millis(self.fw.pass);
        let due =
            |q: &VecDeque<(Duration, u64, Vec<u8>)>| q.front().is_some_and(|(at, _, _)| *at <= now);
        if !self.queues.iter().any(due) {
            // The first pass each waiting telegram is due in: the first whole millisecond at
            // or after its arrival.
            self.idle_until = self
                .queues
                .iter()
                .filter_map(|q| q.front())
                .map(|(at, _, _)| first_pass_at(*at))
                .min()
                .unwrap_or(u64::MAX);
            self.idle_pass();
            return;
        }
        // At most one telegram per interface: fixed slots, so an idle pass allocates nothing.
        let mut taken = [(Interface::Usb, Vec::new()), (Interface::Usb, Vec::new())];
        let mut ids = [(Interface::Usb, 0); 2];
        let mut k = 0;
        for iface in [Interface::Usb, Interface::Bluetooth] {
            let q = &mut self.queues[iface.index()];
            // One message per interface per pass: BTReceivedData (d_bt.r 215–335) hands over
            // the first complete message of a chunk and keeps the rest; dUsbRead (d_usb.c
            // 283–324) reads one packet.
            if due(q) {
                if let Some((_, id, t)) = q.pop_front() {
                    taken[k] = (iface, t);
                    ids[k] = (iface, id);
                    k += 1;
                }
            }
        }
        let ids = &ids[..k];
        for (iface, reply) in self.fw.pass(&taken[..k], &mut self.world) {
            // Replies come back in the order of `taken`, at most one per interface.
            let id = ids
                .iter()
                .find(|(i, _)| *i == iface)
                .map_or(0, |(_, id)| *id);
            let queued = match iface {
                Interface::Usb => Duration::ZERO,
                Interface::Bluetooth => match self.bt_uart.offer(now, reply.len()) {
                    bt_uart::Offer::Sent { queued } => queued,
                    bt_uart::Offer::Dropped => {
                        tracing::debug!(
                            id,
                            opcode = reply.get(1).copied().unwrap_or(0),
                            "bluetooth reply dropped: both UART transmit slots busy"
                        );
                        continue;
                    }
                },
            };
            self.replies.push_back(Reply {
                id,
                produced: now,
                queued,
                iface,
                bytes: reply,
            });
        }
        self.drop_queued_if_off();
    }

    /// Replies produced so far, with the pass time that produced them, in order.
    pub fn poll_reply(&mut self) -> Option<(Duration, Interface, Vec<u8>)> {
        self.replies
            .pop_front()
            .map(|r| (r.produced, r.iface, r.bytes))
    }

    /// The next reply with the id of the telegram it answers and its UART queueing.
    pub fn poll_reply_full(&mut self) -> Option<Reply> {
        self.replies.pop_front()
    }

    /// Telegrams still waiting for their pass on an interface.
    pub fn pending(&self, iface: Interface) -> usize {
        self.queues[iface.index()].len()
    }

    /// The time of the next pass to run (everything before it has been simulated).
    pub fn now(&self) -> Duration {
        Duration::from_millis(self.fw.pass)
    }

    /// True once the sleep timer has powered the brick off (it answers nothing from then on).
    pub fn is_asleep(&self) -> bool {
        self.fw.is_off()
    }

    /// The world the brick drives.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The world, to place the robot or move obstacles.
    pub fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }

    /// One motor's state; ports past C read as a stopped motor.
    pub fn motor_state(&self, port: u8) -> MotorSnapshot {
        self.fw.output.snapshot(port).unwrap_or(MotorSnapshot {
            power: 0,
            mode: 0,
            run_state: 0,
            actual_pwm: 0,
            braking: false,
            tacho_count: 0,
            block_count: 0,
            rotation_count: 0,
            target: 0,
            run_forever: false,
        })
    }

    /// The firmware state, for tests and diagnostics.
    pub fn firmware(&self) -> &Firmware {
        &self.fw
    }
}
