//! The Input module (FW `c_input.c`): the four `INPUTSTRUCT` IO-map records, InvalidData after
//! SETINPUTMODE (20 passes after a *type* change, cleared in the same pass after a mode-only
//! change), ADC samples every 2 ms, the touch threshold (pressed when raw ≤ 460) and the value
//! modes. Raw values come from the world through [`super::Plant`]. Key type: [`Input`].

use nxt_protocol::enums::{SensorMode, SensorType};

// The sensor types and modes as bytes, for matching on the IO map's fields.
/// Sensor type NO_SENSOR.
pub const NO_SENSOR: u8 = SensorType::NO_SENSOR.0;
/// Sensor type SWITCH (touch).
pub const SWITCH: u8 = SensorType::SWITCH.0;
/// Sensor type ANGLE (RCX rotation).
pub const ANGLE: u8 = SensorType::ANGLE.0;
/// Sensor type SOUND_DB.
pub const SOUND_DB: u8 = SensorType::SOUND_DB.0;
/// Sensor type SOUND_DBA.
pub const SOUND_DBA: u8 = SensorType::SOUND_DBA.0;
/// Sensor type LOWSPEED (I²C).
pub const LOWSPEED: u8 = SensorType::LOWSPEED.0;
/// Sensor type LOWSPEED_9V (I²C with 9 V: the ultrasonic sensor).
pub const LOWSPEED_9V: u8 = SensorType::LOWSPEED_9V.0;
/// Sensor type HIGHSPEED (RS-485).
pub const HIGHSPEED: u8 = SensorType::HIGHSPEED.0;
/// First color sensor type.
pub const COLORFULL: u8 = SensorType::COLORFULL.0;
/// Last color sensor type.
pub const COLOREXIT: u8 = SensorType::COLOREXIT.0;

/// Mode RAW.
pub const MODE_RAW: u8 = SensorMode::RAWMODE.0;
/// Mode BOOLEAN.
pub const MODE_BOOLEAN: u8 = SensorMode::BOOLEANMODE.0;
/// Mode TRANSITIONCNT (edges).
pub const MODE_TRANSITION: u8 = SensorMode::TRANSITIONCNTMODE.0;
/// Mode PERIODCOUNTER (press-release cycles).
pub const MODE_PERIOD: u8 = SensorMode::PERIODCOUNTERMODE.0;
/// Mode PCTFULLSCALE.
pub const MODE_PCT: u8 = SensorMode::PCTFULLSCALEMODE.0;

/// Size of the Input IO map: 4 × 20-byte input records, then 4 × 84-byte color records.
pub const IOMAP_SIZE: usize = nxt_protocol::iomap::input::SIZE as usize;
/// Passes the data stays invalid after a type change (`INVALID_RELOAD_NORMAL`).
const INVALID_RELOAD_NORMAL: u16 = 20;
/// Sound sensors settle longer.
const INVALID_RELOAD_SOUND: u16 = 300;
/// Color sensors calibrate longer.
const INVALID_RELOAD_COLOR: u16 = 400;
/// Debounce after a counted edge (`DEBOUNCERELOAD`).
const DEBOUNCE_RELOAD: u16 = 100;
/// Touch: pressed at or below this raw value (45 % of 1023).
pub const PRESSED_THRESHOLD: u16 = 460;
/// Touch: released at or above this raw value (55 %); never decisive with slope 0.
const RELEASED_THRESHOLD: u16 = 562;

/// One sensor port's IO-map record and the module's private bookkeeping.
#[derive(Debug, Clone, Default)]
pub struct Port {
    /// IO map: CustomZeroOffset.
    pub custom_zero_offset: u16,
    /// IO map: ADRaw (0–1023).
    pub ad_raw: u16,
    /// IO map: SensorRaw, the "normalized" value.
    pub sensor_raw: u16,
    /// IO map: SensorValue, the "scaled" value.
    pub sensor_value: i16,
    /// IO map: SensorType.
    pub sensor_type: u8,
    /// IO map: SensorMode.
    pub sensor_mode: u8,
    /// IO map: SensorBoolean (computed in every mode).
    pub sensor_boolean: u8,
    /// IO map: DigiPinsDir/In/Out.
    pub digi: [u8; 3],
    /// IO map: CustomPctFullScale.
    pub custom_pct_full_scale: u8,
    /// IO map: CustomActiveStatus.
    pub custom_active_status: u8,
    /// IO map: InvalidData (bit 0).
    pub invalid_data: u8,
    /// IO map: spare bytes.
    pub spare: [u8; 3],
    old_type: u8,
    invalid_count: u16,
    debounce: u16,
    last_raw: u16,
    sample: u16,
    /// The sample at which another [`Port::update`] would change nothing (`None`: not known).
    /// Set when an update leaves the port as it found it (the values are then a function of
    /// the same state and sample, so the next one would too); cleared by every write from
    /// outside. It spares a touch sensor that nobody presses recomputing the same values
    /// every pass.
    settled: Option<u16>,
}

/// The four sensor ports.
#[derive(Debug, Clone)]
pub struct Input {
    /// Ports 1–4 (index 0–3).
    pub ports: [Port; 4],
    /// The color records, kept as bytes so IO-map writes read back (no color sensor is
    /// emulated).
    pub color: [[u8; 84]; 4],
}

impl Default for Input {
    fn default() -> Self {
        let mut ports: [Port; 4] = Default::default();
        for p in &mut ports {
            p.sample = 1023;
        }
        Self {
            ports,
            color: [[0; 84]; 4],
        }
    }
}

/// True for the types Input computes values for (analog sensors).
fn is_analog(t: u8) -> bool {
    !matches!(t, NO_SENSOR | LOWSPEED | LOWSPEED_9V | HIGHSPEED) && t <= COLOREXIT
}

impl Input {
    /// SETINPUTMODE: store type and mode and mark the data invalid until the module has looked.
    pub fn set_mode(&mut self, port: usize, sensor_type: u8, mode: u8) {
        if let Some(p) = self.ports.get_mut(port) {
            p.sensor_type = sensor_type;
            p.sensor_mode = mode;
            p.invalid_data = 1;
            p.settled = None;
        }
    }

    /// RESETINPUTSCALEDVALUE: zero the scaled value (and with it the edge counters).
    pub fn reset_scaled(&mut self, port: usize) {
        if let Some(p) = self.ports.get_mut(port) {
            p.sensor_value = 0;
            p.settled = None;
        }
    }

    /// True when the port's 9 V supply is on (LOWSPEED_9V configured).
    pub fn has_9v(&self, port: usize) -> bool {
        self.ports
            .get(port)
            .is_some_and(|p| p.old_type == LOWSPEED_9V)
    }

    /// One pass. `sample` gives the ADC value of a port; the AVR delivers one every 2 ms, so
    /// it is only asked on even passes.
    pub fn update(&mut self, pass: u64, mut sample: impl FnMut(u8) -> u16) {
        for (i, p) in self.ports.iter_mut().enumerate() {
            if pass.is_multiple_of(2) {
                p.sample = sample(i as u8).min(1023);
            }
            p.update();
        }
    }

    /// The IO map bytes (Part II §2.2).
    pub fn to_bytes(&self) -> [u8; IOMAP_SIZE] {
        let mut b = [0u8; IOMAP_SIZE];
        for (i, p) in self.ports.iter().enumerate() {
            let r = &mut b[i * 20..i * 20 + 20];
            r[0..2].copy_from_slice(&p.custom_zero_offset.to_le_bytes());
            r[2..4].copy_from_slice(&p.ad_raw.to_le_bytes());
            r[4..6].copy_from_slice(&p.sensor_raw.to_le_bytes());
            r[6..8].copy_from_slice(&p.sensor_value.to_le_bytes());
            r[8] = p.sensor_type;
            r[9] = p.sensor_mode;
            r[10] = p.sensor_boolean;
            r[11..14].copy_from_slice(&p.digi);
            r[14] = p.custom_pct_full_scale;
            r[15] = p.custom_active_status;
            r[16] = p.invalid_data;
            r[17..20].copy_from_slice(&p.spare);
        }
        for (i, c) in self.color.iter().enumerate() {
            b[80 + 84 * i..80 + 84 * (i + 1)].copy_from_slice(c);
        }
        b
    }

    /// Take a written IO map back; the computed fields are recomputed on the next valid pass.
    pub fn apply_bytes(&mut self, b: &[u8; IOMAP_SIZE]) {
        for (i, p) in self.ports.iter_mut().enumerate() {
            let r = &b[i * 20..i * 20 + 20];
            p.custom_zero_offset = u16::from_le_bytes([r[0], r[1]]);
            p.ad_raw = u16::from_le_bytes([r[2], r[3]]);
            p.sensor_raw = u16::from_le_bytes([r[4], r[5]]);
            p.sensor_value = i16::from_le_bytes([r[6], r[7]]);
            p.sensor_type = r[8];
            p.sensor_mode = r[9];
            p.sensor_boolean = r[10];
            p.digi = [r[11], r[12], r[13]];
            p.custom_pct_full_scale = r[14];
            p.custom_active_status = r[15];
            p.invalid_data = r[16];
            p.spare = [r[17], r[18], r[19]];
            p.settled = None;
        }
        for (i, c) in self.color.iter_mut().enumerate() {
            c.copy_from_slice(&b[80 + 84 * i..80 + 84 * (i + 1)]);
        }
    }
}

impl Port {
    /// `cInputCtrl` for one port.
    #[inline]
    fn update(&mut self) {
        if self.settled == Some(self.sample) {
            return;
        }
        self.update_unsettled();
    }

    /// [`Port::update`] for a port not known to be settled (now and then: kept out of the
    /// pass's line, which mostly finds every port settled).
    #[inline(never)]
    fn update_unsettled(&mut self) {
        if self.invalid_data & 1 != 0 {
            if self.sensor_type != self.old_type {
                self.old_type = self.sensor_type;
                self.invalid_count = match self.sensor_type {
                    SOUND_DB | SOUND_DBA => INVALID_RELOAD_SOUND,
                    COLORFULL..=COLOREXIT => INVALID_RELOAD_COLOR,
                    _ => INVALID_RELOAD_NORMAL,
                };
            }
            if self.invalid_count > 0 {
                self.invalid_count -= 1;
            }
            if self.invalid_count == 0 {
                self.invalid_data &= !1;
            }
            // Values are not recomputed while invalid: they keep their stale numbers.
            return;
        }
        if !is_analog(self.sensor_type) || self.compute_changes_nothing() {
            // Nothing to compute, or the values already are what this sample gives.
            self.settled = Some(self.sample);
        }
    }

    /// [`Port::compute`]; true when it left every field it writes as it was.
    fn compute_changes_nothing(&mut self) -> bool {
        let before = self.computed();
        self.compute();
        self.computed() == before
    }

    /// The fields [`Port::compute`] writes.
    fn computed(&self) -> (u16, u16, u16, u16, u8, i16) {
        (
            self.ad_raw,
            self.sensor_raw,
            self.last_raw,
            self.debounce,
            self.sensor_boolean,
            self.sensor_value,
        )
    }

    fn compute(&mut self) {
        let raw = self.sample;
        self.ad_raw = raw;
        self.sensor_raw = raw;
        let was = self.sensor_boolean;
        self.sensor_boolean = self.boolean(raw, was);
        self.last_raw = raw;
        if self.debounce > 0 {
            self.debounce -= 1;
        }
        let edge = self.sensor_boolean != was;
        self.sensor_value = match self.sensor_mode & SensorMode::MODE_MASK {
            MODE_BOOLEAN => i16::from(self.sensor_boolean),
            MODE_TRANSITION => self.count_if(edge),
            MODE_PERIOD => self.count_if(edge && self.sensor_boolean == 0),
            MODE_PCT => ((1023 - i32::from(raw)) * 100 / 1023) as i16,
            // RAW, and the temperature/angle modes this emulation does not model, give the
            // normalized value.
            _ => raw as i16,
        };
    }

    fn count_if(&mut self, counted: bool) -> i16 {
        if counted && self.debounce == 0 {
            self.debounce = DEBOUNCE_RELOAD;
            self.sensor_value.wrapping_add(1)
        } else {
            self.sensor_value
        }
    }

    /// The touch threshold: slope 0 is one hard threshold; slope s flips on a change of more
    /// than s between consecutive samples (falling = pressed) and keeps the state otherwise.
    fn boolean(&self, raw: u16, was: u8) -> u8 {
        let slope = u16::from(self.sensor_mode & SensorMode::SLOPE_MASK);
        if slope == 0 {
            if raw <= PRESSED_THRESHOLD {
                1
            } else if raw >= RELEASED_THRESHOLD {
                0
            } else {
                was
            }
        } else if raw > 1023 - slope {
            0
        } else if raw < slope || (self.last_raw > raw && self.last_raw - raw > slope) {
            1
        } else if raw > self.last_raw && raw - self.last_raw > slope {
            0
        } else {
            was
        }
    }
}
