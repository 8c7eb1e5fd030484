//! The Output module and motor driver (FW `c_output.c`, `d_output.c`): the three `OUTPUT`
//! IO-map records, the update flags processed once per pass in the firmware's order, the
//! tacho-limit target, idle coasting with the 1-per-ms PWM decay, ramps, speed regulation every
//! 100 passes and an approximate sync mode. It leaves the physics (how far a PWM turns a wheel)
//! to the world through [`super::Plant`]. Key type: [`Output`].

use nxt_protocol::enums::{OutputMode, RegulationMode, RunState};

/// Mode bit: the motor is driven.
pub const MOTORON: u8 = OutputMode::MOTORON.0;
/// Mode bit: brake (short the windings) in the PWM off-phase instead of floating.
pub const BRAKE: u8 = OutputMode::BRAKE.0;
/// Mode bit: apply the regulation chosen by RegMode.
pub const REGULATED: u8 = OutputMode::REGULATED.0;

/// Run state IDLE.
pub const RUN_IDLE: u8 = RunState::IDLE.0;
/// Run state RAMPUP.
pub const RUN_RAMPUP: u8 = RunState::RAMPUP.0;
/// Run state RUNNING.
pub const RUN_RUNNING: u8 = RunState::RUNNING.0;
/// Run state RAMPDOWN.
pub const RUN_RAMPDOWN: u8 = RunState::RAMPDOWN.0;

/// Regulation mode: none.
pub const REG_IDLE: u8 = RegulationMode::IDLE.0;
/// Regulation mode: motor speed.
pub const REG_SPEED: u8 = RegulationMode::MOTOR_SPEED.0;
/// Regulation mode: two motors in sync.
pub const REG_SYNC: u8 = RegulationMode::MOTOR_SYNC.0;

// The Flags byte's update bits, shared with the host side (the IO-map layout lives in one
// place: `nxt_protocol::iomap`).
pub use nxt_protocol::iomap::output::flags::{
    PENDING_UPDATES, UPDATE_MODE, UPDATE_PID_VALUES, UPDATE_RESET_BLOCK_COUNT, UPDATE_RESET_COUNT,
    UPDATE_RESET_ROTATION_COUNT, UPDATE_SPEED, UPDATE_TACHO_LIMIT,
};

/// Size of the Output IO map.
pub const IOMAP_SIZE: usize = nxt_protocol::iomap::output::SIZE as usize;
/// Passes between two regulation runs (`REGULATION_TIME`).
const REGULATION_TIME: u32 = 100;
/// Lowest power a ramp uses (`MIN_MOVEMENT_POWER`).
const MIN_MOVEMENT_POWER: i32 = 10;
/// TachoCount wraps to 0 past this while running forever (`MAX_COUNT_TO_RUN`).
const MAX_COUNT_TO_RUN: i32 = 10_000_000;

/// One output's IO-map record plus the driver state behind it.
#[derive(Debug, Clone)]
pub struct Motor {
    /// IO map: the count TachoLimit works against.
    pub tacho_count: i32,
    /// IO map: reset by RESETMOTORPOSITION relative.
    pub block_count: i32,
    /// IO map: reset by RESETMOTORPOSITION absolute.
    pub rotation_count: i32,
    /// IO map: the limit given with the last command (0 = forever).
    pub tacho_limit: u32,
    /// IO map: pending update flags.
    pub flags: u8,
    /// IO map: MOTORON/BRAKE/REGULATED.
    pub mode: u8,
    /// IO map: the commanded power.
    pub speed: i8,
    /// IO map: the PWM applied.
    pub actual_speed: i8,
    /// IO map: PID parameters (÷32 inside).
    pub reg_pid: [u8; 3],
    /// IO map: the run state (driver's, copied back).
    pub run_state: u8,
    /// IO map: the regulation mode asked for.
    pub reg_mode: u8,
    /// IO map: 1 when the regulator saturates.
    pub overloaded: u8,
    /// IO map: turn ratio for sync.
    pub sync_turn: i8,
    /// IO map: spare bytes (kept so writes read back).
    pub spare: [u8; 3],
    drv: Driver,
}

impl Driver {
    /// Speed regulation (the REGULATED bit of the regulation state) is on.
    fn is_speed(&self) -> bool {
        self.regulation & REG_SPEED != 0
    }
    /// Sync regulation is on (and speed regulation is not, which takes precedence).
    fn is_sync(&self) -> bool {
        !self.is_speed() && self.regulation & REG_SYNC != 0
    }
}

/// The driver's own state (`MOTORDATA` in d_output.c).
#[derive(Debug, Clone, Default)]
struct Driver {
    run_state: u8,
    set_speed: i8,
    actual: i8,
    turn: i8,
    target: i32,
    run_forever: bool,
    regulation: u8,
    brake: bool,
    pid: [u8; 3],
    reg_timer: u32,
    count_at_reg: i32,
    pos_err: i32,
    old_pos_err: i32,
    ramp_from_count: i32,
    ramp_from_power: i32,
    /// The regulator's filtered error (`AccError`).
    acc_err: i32,
    frac: f64,
    count: i32,
    block: i32,
    rotation: i32,
}

impl Default for Motor {
    fn default() -> Self {
        Self {
            tacho_count: 0,
            block_count: 0,
            rotation_count: 0,
            tacho_limit: 0,
            flags: 0,
            mode: 0,
            speed: 0,
            actual_speed: 0,
            reg_pid: [96, 32, 32],
            run_state: RUN_IDLE,
            reg_mode: REG_IDLE,
            overloaded: 0,
            sync_turn: 0,
            spare: [0; 3],
            drv: Driver {
                run_forever: false,
                pid: [96, 32, 32],
                ..Driver::default()
            },
        }
    }
}

/// A copy of one motor's state for tests and tools.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorSnapshot {
    /// Commanded power (IO map Speed).
    pub power: i8,
    /// Mode bits.
    pub mode: u8,
    /// The driver's run state.
    pub run_state: u8,
    /// The PWM the driver applies now.
    pub actual_pwm: i8,
    /// True when the off-phase brakes (false: floats).
    pub braking: bool,
    /// TachoCount.
    pub tacho_count: i32,
    /// BlockTachoCount.
    pub block_count: i32,
    /// RotationCount.
    pub rotation_count: i32,
    /// The absolute tacho target the limit works against.
    pub target: i32,
    /// True when no limit is set.
    pub run_forever: bool,
}

/// The three outputs A, B, C and the module's trailing byte.
#[derive(Debug, Clone, Default)]
pub struct Output {
    /// Outputs A, B, C.
    pub motors: [Motor; 3],
    /// IO map byte 96 (PwnFreq, unused by the firmware).
    pub pwn_freq: u8,
    sync: SyncData,
}

/// The sync regulator's state (`SYNCMOTORDATA`), shared by the synchronised pair.
#[derive(Debug, Clone, Default)]
struct SyncData {
    turn_acc: i64,
    old_err: i64,
    acc_err: i64,
}

impl Output {
    /// The state tests and tools look at.
    pub fn snapshot(&self, port: u8) -> Option<MotorSnapshot> {
        let m = self.motors.get(port as usize)?;
        Some(MotorSnapshot {
            power: m.speed,
            mode: m.mode,
            run_state: m.drv.run_state,
            actual_pwm: m.drv.actual,
            braking: m.drv.brake && m.drv.run_state != RUN_IDLE,
            tacho_count: m.drv.count,
            block_count: m.drv.block,
            rotation_count: m.drv.rotation,
            target: m.drv.target,
            run_forever: m.drv.run_forever,
        })
    }

    /// Phase one of the pass: apply the update flags, then decide each PWM. Returns the PWM and
    /// brake bits the world sees for this millisecond.
    pub fn control(&mut self) -> ([i8; 3], [bool; 3]) {
        // One motor's flags and drive touch no other motor (only the shared sync state, which
        // nothing reads before `sync_pair`), so each motor is driven right after its flags are
        // applied: the same as applying all the flags first.
        let mut synced = 0u8;
        for (i, m) in self.motors.iter_mut().enumerate() {
            // Nothing pending (nearly every pass): applying no flag changes nothing.
            if m.flags != 0 {
                let was_sync = m.drv.is_sync();
                m.apply_flags();
                if m.drv.is_sync() && !was_sync {
                    // `dOutputEnableRegulation`: a new synchronised movement starts clean.
                    self.sync = SyncData::default();
                }
            }
            m.drive();
            if m.drv.is_sync() && m.is_driving() {
                synced |= 1 << i;
            }
        }
        // Fewer than two synchronised motors (every pass but in sync mode): no pair.
        if synced & synced.wrapping_sub(1) != 0 {
            self.sync_pair(synced);
        }
        let pwm = self.motors.each_ref().map(|m| m.drv.actual);
        let brake = self
            .motors
            .each_ref()
            .map(|m| m.drv.brake && m.drv.run_state != RUN_IDLE);
        (pwm, brake)
    }

    /// Phase two: count the degrees each output turned and copy the driver back to the IO map.
    pub fn count(&mut self, degrees: [f64; 3]) {
        for (m, d) in self.motors.iter_mut().zip(degrees) {
            m.add_degrees(d);
            m.copy_back();
        }
    }

    /// Sleep or power-off: every motor coasts, nothing is pending.
    pub fn power_off(&mut self) {
        for m in &mut self.motors {
            m.drv.run_state = RUN_IDLE;
            m.drv.set_speed = 0;
            m.drv.actual = 0;
            m.drv.brake = false;
            m.drv.regulation = REG_IDLE;
            m.run_state = RUN_IDLE;
        }
    }

    /// The IO map bytes (Part II §2.1).
    pub fn to_bytes(&self) -> [u8; IOMAP_SIZE] {
        let mut b = [0u8; IOMAP_SIZE];
        for (i, m) in self.motors.iter().enumerate() {
            let r = &mut b[i * 32..i * 32 + 32];
            r[0..4].copy_from_slice(&m.tacho_count.to_le_bytes());
            r[4..8].copy_from_slice(&m.block_count.to_le_bytes());
            r[8..12].copy_from_slice(&m.rotation_count.to_le_bytes());
            r[12..16].copy_from_slice(&m.tacho_limit.to_le_bytes());
            // 16..18: MotorRPM, never written by the firmware.
            r[18] = m.flags;
            r[19] = m.mode;
            r[20] = m.speed as u8;
            r[21] = m.actual_speed as u8;
            r[22..25].copy_from_slice(&m.reg_pid);
            r[25] = m.run_state;
            r[26] = m.reg_mode;
            r[27] = m.overloaded;
            r[28] = m.sync_turn as u8;
            r[29..32].copy_from_slice(&m.spare);
        }
        b[96] = self.pwn_freq;
        b
    }

    /// Take a written IO map back. Counters, ActualSpeed and Overloaded are the driver's and are
    /// overwritten every pass, so only the read-write fields are kept.
    pub fn apply_bytes(&mut self, b: &[u8; IOMAP_SIZE]) {
        for (i, m) in self.motors.iter_mut().enumerate() {
            let r = &b[i * 32..i * 32 + 32];
            m.tacho_limit = u32::from_le_bytes([r[12], r[13], r[14], r[15]]);
            m.flags = r[18];
            m.mode = r[19];
            m.speed = r[20] as i8;
            m.reg_pid = [r[22], r[23], r[24]];
            m.run_state = r[25];
            m.reg_mode = r[26];
            m.sync_turn = r[28] as i8;
            m.spare = [r[29], r[30], r[31]];
        }
        self.pwn_freq = b[96];
    }

    /// The synchronised pair (the first two outputs in sync regulation that are driving): a
    /// common tacho limit (`dOutputSyncTachoLimitControl`, turn 0: either reaching its target
    /// stops both) and, once per regulation period, a PID on the difference of their block
    /// counts shifted by the turn ratio, added to one and taken from the other
    /// (`dOutputSyncMotorPosition`). Approximate for non-zero turn ratios.
    /// `synced` has bit i set when motor i is synchronised and driving.
    #[inline(never)]
    fn sync_pair(&mut self, synced: u8) {
        // The first two synchronised motors that drive.
        if synced.count_ones() < 2 {
            return;
        }
        let a = synced.trailing_zeros() as usize;
        let b = (synced & (synced - 1)).trailing_zeros() as usize;
        if self.motors[a].reached_target() || self.motors[b].reached_target() {
            for i in [a, b] {
                self.motors[i].stop_at_limit();
            }
            return;
        }
        if self.motors[a].drv.reg_timer <= REGULATION_TIME {
            return;
        }
        let (ma, mb) = (&self.motors[a].drv, &self.motors[b].drv);
        let turn = i64::from(ma.turn);
        let speed_a = i64::from(ma.set_speed);
        let speed_b = i64::from(mb.set_speed);
        let temp_turn = if turn == 0 {
            0
        } else if ma.block != 0 || mb.block != 0 {
            turn * speed_a.abs() / 100
        } else {
            turn
        };
        let sy = &mut self.sync;
        sy.turn_acc = (sy.turn_acc + temp_turn * 2).clamp(-1_000_000, 1_000_000);
        let dif = (i64::from(ma.block) - i64::from(mb.block) + sy.turn_acc).clamp(-500, 500);
        let [kp, ki, kd] = ma.pid.map(|g| i64::from(g / 32));
        let p = dif * kp;
        let d = (dif - sy.old_err) * kd;
        sy.old_err = dif;
        sy.acc_err = (sy.acc_err + dif).clamp(-900, 900);
        let i = sy.acc_err * ki;
        let corr = (p + i + d) / 4;
        let bound = |v: i64, target: i64| {
            let v = v.clamp(-100, 100);
            if turn != 0 {
                v.clamp(-target.abs(), target.abs())
            } else {
                v
            }
        };
        let pa = bound(speed_a - corr, speed_a);
        let pb = bound(speed_b + corr, speed_b);
        for (i, pwm) in [(a, pa), (b, pb)] {
            let m = &mut self.motors[i].drv;
            m.actual = pwm as i8;
            m.reg_timer = 0;
        }
    }
}

impl Motor {
    fn is_driving(&self) -> bool {
        matches!(self.drv.run_state, RUN_RUNNING | RUN_RAMPUP | RUN_RAMPDOWN)
    }

    /// The update flags, each cleared as handled, in the firmware's order (Part II §3.1).
    #[inline(never)]
    fn apply_flags(&mut self) {
        if self.flags & UPDATE_RESET_ROTATION_COUNT != 0 {
            self.flags &= !UPDATE_RESET_ROTATION_COUNT;
            self.drv.rotation = 0;
        }
        if self.flags & UPDATE_RESET_COUNT != 0 {
            self.flags &= !UPDATE_RESET_COUNT;
            self.drv.count = 0;
            self.drv.target = 0;
            self.drv.run_forever = false;
        }
        if self.flags & UPDATE_RESET_BLOCK_COUNT != 0 {
            self.flags &= !UPDATE_RESET_BLOCK_COUNT;
            self.drv.block = 0;
        }
        if self.flags & UPDATE_SPEED != 0 {
            self.flags &= !UPDATE_SPEED;
            if self.mode & MOTORON != 0 {
                self.set_speed(self.run_state, self.speed, self.sync_turn);
            }
        }
        if self.flags & UPDATE_TACHO_LIMIT != 0 {
            self.flags &= !UPDATE_TACHO_LIMIT;
            self.set_tacho_limit(self.tacho_limit);
        }
        if self.flags & UPDATE_MODE != 0 {
            self.flags &= !UPDATE_MODE;
            self.drv.brake = self.mode & BRAKE != 0;
            if self.mode & MOTORON != 0 {
                self.drv.regulation = if self.mode & REGULATED != 0 {
                    self.reg_mode
                } else {
                    REG_IDLE
                };
            } else {
                self.set_speed(RUN_IDLE, 0, 0);
                self.drv.regulation = REG_IDLE;
            }
        }
        if self.flags & UPDATE_PID_VALUES != 0 {
            self.flags &= !UPDATE_PID_VALUES;
            self.drv.pid = self.reg_pid;
        }
    }

    /// `dOutputSetSpeed`: (re)start the driver. Like the firmware it does nothing when speed,
    /// run state and turn ratio are unchanged (so re-sending a command does not disturb the
    /// regulator), and it resets the regulator only from standstill.
    fn set_speed(&mut self, run_state: u8, speed: i8, turn: i8) {
        let d = &mut self.drv;
        let speed = speed.clamp(-100, 100);
        let turn = turn.clamp(-100, 100);
        let changed = d.set_speed != speed
            || d.run_state != run_state
            || run_state == RUN_IDLE
            || d.turn != turn;
        if !changed {
            return;
        }
        if d.actual == 0 {
            d.reg_timer = 0;
            d.count_at_reg = d.count;
            d.pos_err = 0;
            d.old_pos_err = 0;
            d.acc_err = 0;
        }
        d.run_state = run_state;
        d.set_speed = speed;
        d.turn = turn;
        if run_state == RUN_RUNNING && speed == 0 {
            // HOLD, turned back into RUNNING in the same pass: the PWM stops at once and the
            // regulation period restarts (the carried position error is kept).
            d.actual = 0;
            d.reg_timer = 0;
            d.count_at_reg = d.count;
        }
        d.ramp_from_count = d.count;
        d.ramp_from_power = i32::from(d.actual);
        self.overloaded = 0;
    }

    /// `dOutputSetTachoLimit`: the new limit is added to the previous target.
    fn set_tacho_limit(&mut self, limit: u32) {
        let d = &mut self.drv;
        if limit == 0 {
            d.run_forever = true;
            return;
        }
        d.run_forever = false;
        let l = i32::try_from(limit).unwrap_or(i32::MAX);
        d.target = if d.set_speed < 0 {
            d.target.saturating_sub(l)
        } else {
            d.target.saturating_add(l)
        };
        d.ramp_from_count = d.count;
    }

    fn reached_target(&self) -> bool {
        let d = &self.drv;
        !d.run_forever
            && ((d.set_speed > 0 && d.count >= d.target)
                || (d.set_speed < 0 && d.count <= d.target))
    }

    /// At the target the driver goes IDLE with regulation off; the PWM then decays (coast).
    fn stop_at_limit(&mut self) {
        self.drv.run_state = RUN_IDLE;
        self.drv.regulation = REG_IDLE;
        if self.drv.set_speed == 0 {
            self.drv.actual = 0;
        }
    }

    /// One millisecond of the driver state machine.
    fn drive(&mut self) {
        self.drv.reg_timer = self.drv.reg_timer.saturating_add(1);
        match self.drv.run_state {
            RUN_RUNNING | RUN_RAMPUP | RUN_RAMPDOWN => {
                if self.drv.run_forever {
                    if self.drv.set_speed != 0 {
                        self.drv.target = self.drv.count;
                    }
                } else if !self.drv.is_sync() && self.reached_target() {
                    self.stop_at_limit();
                    self.idle_decay();
                    return;
                }
                let base = self.open_loop_power();
                if self.drv.is_speed() {
                    if self.drv.reg_timer > REGULATION_TIME {
                        // The PWM is held between regulation runs; after a start from
                        // standstill the first run comes ~100 ms later, as on the brick.
                        self.regulate(base);
                    }
                } else if !self.drv.is_sync() {
                    self.drv.actual = base as i8;
                }
            }
            _ => self.idle_decay(),
        }
    }

    /// `dOutputMotorIdleControl`: IDLE floats and steps the PWM toward 0 by 1 per ms.
    fn idle_decay(&mut self) {
        let a = self.drv.actual;
        self.drv.actual = a - a.signum();
    }

    /// The power before regulation: the set power, or the ramp's interpolation.
    fn open_loop_power(&self) -> i32 {
        let d = &self.drv;
        let set = i32::from(d.set_speed);
        // Outside a limited ramp the ramp's progress below is not used.
        if !matches!(d.run_state, RUN_RAMPUP | RUN_RAMPDOWN) || d.run_forever {
            return set;
        }
        let sign = set.signum();
        // i64: targets can sit near the i32 limits after huge tacho limits.
        let span = (i64::from(d.target) - i64::from(d.ramp_from_count))
            .abs()
            .max(1);
        let done = (i64::from(d.count) - i64::from(d.ramp_from_count))
            .abs()
            .min(span);
        let frac = |range: i32| (i64::from(range) * done / span) as i32;
        match d.run_state {
            RUN_RAMPUP if !d.run_forever => {
                let p = MIN_MOVEMENT_POWER + frac((set.abs() - MIN_MOVEMENT_POWER).max(0));
                sign * p.min(set.abs())
            }
            RUN_RAMPDOWN if !d.run_forever => {
                let from = d.ramp_from_power.abs().max(set.abs());
                let p = from - frac((from - MIN_MOVEMENT_POWER).max(0));
                let s = if sign == 0 {
                    d.ramp_from_power.signum()
                } else {
                    sign
                };
                s * p.max(MIN_MOVEMENT_POWER)
            }
            _ => set,
        }
    }

    /// Speed regulation (`dOutputCalculateMotorPosition` + `dOutputPIDRegulation`), run every
    /// `REGULATION_TIME` passes: power P means P counts per period. The position error is
    /// carried over between periods; P, I and D are the IO-map gains ÷ 32 (integer, so the
    /// defaults 96/32/32 give 3/1/1); P and I are bounded at ±100 and the sum is halved.
    #[inline(never)]
    fn regulate(&mut self, base: i32) {
        let d = &mut self.drv;
        let moved = d.count.wrapping_sub(d.count_at_reg);
        d.reg_timer = 0;
        d.count_at_reg = d.count;
        let pe = d
            .pos_err
            .saturating_sub(moved)
            .saturating_add(base)
            .clamp(-32_000, 32_000);
        let [kp, ki, kd] = d.pid.map(|g| i32::from(g / 32));
        let p = (pe * kp).clamp(-100, 100);
        let dd = (pe - d.pos_err) * kd;
        d.old_pos_err = d.pos_err;
        d.pos_err = pe;
        d.acc_err = ((d.acc_err * 3 + pe) / 4).clamp(-800, 800);
        let i = (d.acc_err * ki).clamp(-100, 100);
        let total = (p + i + dd) / 2;
        if total.abs() > 100 {
            self.overloaded = 1;
        }
        d.actual = total.clamp(-100, 100) as i8;
    }

    fn add_degrees(&mut self, deg: f64) {
        let d = &mut self.drv;
        // A zero (every pass of a motor with no wheel) is finite: tested first.
        if deg != 0.0 && !deg.is_finite() {
            return;
        }
        // `frac` is under 1 in size and never -0.0 (x - trunc(x) is +0.0 for a whole x), so
        // adding a zero (a motor with no wheel, every pass) and taking out the whole part
        // would leave it as it is and count nothing: skipped. Under a whole degree (most
        // passes) the whole part is ±0, taking it out leaves the sum as it is (a sum of two
        // non-zero numbers is +0.0 when they cancel, so `frac` stays off -0.0) and nothing is
        // counted.
        if deg != 0.0 {
            let sum = d.frac + deg;
            if sum.abs() < 1.0 {
                d.frac = sum;
            } else {
                let whole = trunc(sum);
                d.frac = sum - whole;
                let n = whole.clamp(-1e6, 1e6) as i32;
                d.count = d.count.wrapping_add(n);
                d.block = d.block.wrapping_add(n);
                d.rotation = d.rotation.wrapping_add(n);
            }
        }
        if d.run_forever && d.count.abs() > MAX_COUNT_TO_RUN {
            d.count = 0;
            d.target = 0;
        }
    }

    /// `cOutputUpdateIomap`: the driver's numbers go back to the IO map every pass.
    fn copy_back(&mut self) {
        self.tacho_count = self.drv.count;
        self.block_count = self.drv.block;
        self.rotation_count = self.drv.rotation;
        self.actual_speed = self.drv.actual;
        if self.flags & PENDING_UPDATES == 0 {
            self.run_state = self.drv.run_state;
        }
    }
}

/// `f64::trunc`, which without SSE4.1 is a libm call, three times a pass. Below 2⁵² the
/// integer conversion truncates exactly (and `copysign` keeps the sign of a zero result, as
/// `trunc(-0.3)` is -0.0); from there on every `f64` is already whole, and infinities and
/// NaN come back as they are, as from `trunc`.
fn trunc(x: f64) -> f64 {
    if x.abs() < 4_503_599_627_370_496.0 {
        (x as i64 as f64).copysign(x)
    } else {
        x
    }
}

#[cfg(test)]
mod trunc_tests {
    #[test]
    fn trunc_is_f64_trunc_bit_for_bit() {
        let big = 4_503_599_627_370_496.0;
        for x in [
            0.0,
            -0.0,
            0.3,
            -0.3,
            0.999_999,
            -1.0,
            1.5,
            -2.5,
            123.75,
            -1e6,
            big - 0.5,
            big,
            -big,
            1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MIN_POSITIVE,
            -5e-324,
        ] {
            assert_eq!(super::trunc(x).to_bits(), x.trunc().to_bits(), "{x}");
        }
        assert!(super::trunc(f64::NAN).is_nan());
    }
}
