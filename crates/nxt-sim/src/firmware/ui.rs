//! The UI module's share of the emulation (FW `c_ui.c`): the sleep timer that powers the brick
//! off when nobody sends KEEPALIVE, and the battery reading (13.848 mV steps, updated every
//! 167 ms, briefly lower under load). The charge stays where it started unless [`Ui::drains`]
//! is set (the `battery-drain` fault): then it sags slowly with motor use, as a real brick's
//! does, until a run stops for a low battery. Key type: [`Ui`].

/// Size of the UI IO map.
pub const IOMAP_SIZE: usize = nxt_protocol::iomap::ui::SIZE as usize;
/// UI Flags bit that zeroes the sleep counters (`UI_RESET_SLEEP_TIMER`).
pub const UI_RESET_SLEEP_TIMER: u8 = 0x10;
/// One AVR battery step.
const MV_PER_STEP: f64 = 13.848;
/// Passes between battery updates.
const BATTERY_PERIOD: u64 = 167;
/// Slow drain per second at 100 % PWM on one motor, in mV.
const DRAIN_MV_PER_S: f64 = 0.2;
/// Drain per second with the brick on and the motors still, in mV.
const IDLE_DRAIN_MV_PER_S: f64 = 0.01;
/// Voltage drop under load per % of summed PWM, in mV.
const SAG_MV_PER_PCT: f64 = 0.7;

/// Battery and sleep state plus the UI IO-map bytes nobody emulates (kept so writes read back).
#[derive(Debug, Clone)]
pub struct Ui {
    /// The open-circuit voltage now, in mV (drains with use when [`Ui::drains`]).
    pub charge_mv: f64,
    /// The charge drains with use. Off, a virtual brick's batteries never run flat: a long
    /// simulated run is not stopped by a battery nobody can charge.
    pub drains: bool,
    /// IO map BatteryVoltage: the last reading, in mV.
    pub battery_mv: u16,
    /// IO map SleepTimeout, in minutes (0 = never).
    pub sleep_timeout_min: u8,
    /// IO map SleepTimer, whole minutes since the last reset.
    pub sleep_timer_min: u8,
    /// Milliseconds into the current minute.
    pub sleep_ms: u32,
    /// IO map Flags.
    pub flags: u8,
    /// True once the brick has powered off.
    pub off: bool,
    /// The other IO-map bytes, as written.
    raw: [u8; IOMAP_SIZE],
    /// The summed PWM of the latest pass that took a battery reading or drained the charge.
    load_pct: f64,
}

impl Ui {
    /// A fresh brick with this battery and sleep timeout.
    pub fn new(battery_mv: u16, sleep_timeout_min: u8) -> Self {
        let mut raw = [0u8; IOMAP_SIZE];
        raw[36] = 3; // Volume
        let mut ui = Self {
            charge_mv: f64::from(battery_mv),
            drains: false,
            battery_mv,
            sleep_timeout_min,
            sleep_timer_min: 0,
            sleep_ms: 0,
            flags: 0,
            off: false,
            raw,
            load_pct: 0.0,
        };
        ui.sample_battery();
        ui
    }

    /// KEEPALIVE (and a button press): both sleep counters to zero.
    pub fn reset_sleep_timer(&mut self) {
        self.sleep_timer_min = 0;
        self.sleep_ms = 0;
    }

    /// The sleep timeout as KEEPALIVE reports it, in ms.
    pub fn sleep_timeout_ms(&self) -> u32 {
        u32::from(self.sleep_timeout_min) * 60_000
    }

    /// One pass; `pwm` is what the motors drew during it.
    pub fn update(&mut self, pass: u64, pwm: [i8; 3]) {
        let sample = pass.is_multiple_of(BATTERY_PERIOD);
        // Only the drain and this pass's battery reading use the load: in the other passes
        // (all of them, with a steady charge, but one in 167) it is not summed.
        if self.drains || sample {
            let load: f64 = pwm.iter().map(|p| f64::from(p.unsigned_abs())).sum();
            self.load_pct = load;
            if self.drains {
                self.charge_mv -= (IDLE_DRAIN_MV_PER_S + DRAIN_MV_PER_S * load / 100.0) / 1000.0;
            }
            if sample {
                self.sample_battery();
            }
        }
        if self.flags & UI_RESET_SLEEP_TIMER != 0 {
            self.flags &= !UI_RESET_SLEEP_TIMER;
            self.reset_sleep_timer();
        }
        if self.sleep_timeout_min == 0 {
            self.reset_sleep_timer();
            return;
        }
        self.sleep_ms += 1;
        if self.sleep_ms >= 60_000 {
            self.sleep_ms = 0;
            self.sleep_timer_min = self.sleep_timer_min.saturating_add(1);
        }
        if self.sleep_timer_min >= self.sleep_timeout_min {
            self.off = true;
        }
    }

    /// The AVR's reading: the loaded voltage in whole 13.848 mV steps.
    #[inline(never)]
    fn sample_battery(&mut self) {
        let v = (self.charge_mv - SAG_MV_PER_PCT * self.load_pct).max(0.0);
        let steps = (v / MV_PER_STEP).floor();
        self.battery_mv = (steps * MV_PER_STEP).min(f64::from(u16::MAX)) as u16;
    }

    /// BatteryState 0–4 from the alkaline thresholds.
    fn battery_state(&self) -> u8 {
        [6100u16, 6500, 7000, 7500]
            .iter()
            .filter(|&&t| self.battery_mv > t)
            .count() as u8
    }

    /// The IO map bytes (Part II §2.4).
    pub fn to_bytes(&self) -> [u8; IOMAP_SIZE] {
        let mut b = self.raw;
        b[0..4].fill(0); // pMenu: a pointer on the brick, meaningless here
        b[4..6].copy_from_slice(&self.battery_mv.to_le_bytes());
        b[26] = self.flags;
        b[30] = self.battery_state();
        b[33] = self.sleep_timeout_min;
        b[34] = self.sleep_timer_min;
        b[35] = 0; // Rechargeable: an alkaline pack
        b[39] = u8::from(self.off);
        b
    }

    /// Take a written IO map back: Flags (the sleep-timer reset) and SleepTimeout take
    /// effect; the battery reading is the module's and is overwritten at the next update.
    pub fn apply_bytes(&mut self, b: &[u8; IOMAP_SIZE]) {
        self.raw = *b;
        self.flags = b[26];
        self.sleep_timeout_min = b[33];
        self.sleep_timer_min = b[34];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Passes of 1 ms at full power on two motors for `seconds`; the last battery reading.
    fn drive(ui: &mut Ui, seconds: u64) -> u16 {
        for pass in 0..seconds * 1000 {
            ui.update(pass, [100, 100, 0]);
        }
        ui.battery_mv
    }

    #[test]
    fn the_charge_stays_unless_the_battery_drains() {
        // 40 000 steps of 250 ms: where a draining battery had long run under 6100 mV.
        let mut ui = Ui::new(8400, 0);
        let start = drive(&mut ui, 1);
        assert_eq!(drive(&mut ui, 10_000), start);
        assert_eq!(ui.charge_mv, 8400.0);
        let mut draining = Ui::new(8400, 0);
        draining.drains = true;
        let first = drive(&mut draining, 1);
        assert!(drive(&mut draining, 10_000) < first - 3000, "{draining:?}");
    }
}
