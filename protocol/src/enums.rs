//! Enumerations of the direct-command fields: ports, output mode bits, regulation modes, run
//! states, sensor types and sensor modes (reference Part I §3).
//!
//! Design choice: every field that travels as one byte is a `u8` newtype with named
//! constants (`OutputMode(u8)`, `RunState(u8)`, …), not a closed enum. The brick side must be
//! able to decode *any* byte the wire can carry (a bad value is answered with status 0xC0, not
//! dropped), and the host side must be able to send values the stock firmware does not know
//! (the enhanced firmware's `MOTOR_POS`). The constants give the named values; `name()` says
//! whether a value is one of them. Ports stay plain `u8` in the request structs for the same
//! reason; [`OutputPort`] and [`InputPort`] are typed helpers that convert into them.

use std::fmt;

/// Defines a `u8` newtype with named constants, a `name()` lookup and a `Debug` that shows
/// the name when there is one.
macro_rules! byte_newtype {
    (
        $(#[$meta:meta])*
        $ty:ident { $( $(#[$cmeta:meta])* $name:ident = $val:expr ),* $(,)? }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
        pub struct $ty(pub u8);

        impl $ty {
            $( $(#[$cmeta])* pub const $name: $ty = $ty($val); )*

            /// Every named value, in the order of the reference.
            pub const NAMED: &'static [$ty] = &[$($ty::$name),*];

            /// The constant's name if this byte is one of the named values.
            pub fn name(self) -> Option<&'static str> {
                match self.0 {
                    $( v if v == $val => Some(stringify!($name)), )*
                    _ => None,
                }
            }
        }

        impl fmt::Debug for $ty {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                match self.name() {
                    Some(n) => write!(f, "{}::{}", stringify!($ty), n),
                    None => write!(f, "{}({:#04x})", stringify!($ty), self.0),
                }
            }
        }

        impl fmt::Display for $ty {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                match self.name() {
                    Some(n) => f.write_str(n),
                    None => write!(f, "{:#04x}", self.0),
                }
            }
        }

        impl From<u8> for $ty {
            fn from(v: u8) -> Self {
                $ty(v)
            }
        }

        impl From<$ty> for u8 {
            fn from(v: $ty) -> u8 {
                v.0
            }
        }
    };
}

/// A motor output port as the stock LEGO firmware knows it.
///
/// Requests carry the port as a plain `u8` (see the module doc); convert with `u8::from` or
/// `.into()`. `All` (0xFF) is accepted only by SETOUTPUTSTATE.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum OutputPort {
    /// Port A, byte 0x00.
    A,
    /// Port B, byte 0x01.
    B,
    /// Port C, byte 0x02.
    C,
    /// All three ports, byte 0xFF (SETOUTPUTSTATE only).
    All,
}

impl OutputPort {
    /// The three single ports, in wire order.
    pub const SINGLE: [OutputPort; 3] = [OutputPort::A, OutputPort::B, OutputPort::C];

    /// The wire byte.
    pub const fn to_u8(self) -> u8 {
        match self {
            OutputPort::A => 0,
            OutputPort::B => 1,
            OutputPort::C => 2,
            OutputPort::All => 0xFF,
        }
    }

    /// The port for a wire byte, or `None` for a byte the stock firmware rejects (0xC0).
    pub const fn from_u8(v: u8) -> Option<OutputPort> {
        match v {
            0 => Some(OutputPort::A),
            1 => Some(OutputPort::B),
            2 => Some(OutputPort::C),
            0xFF => Some(OutputPort::All),
            _ => None,
        }
    }

    /// The index 0–2 of a single port (`None` for `All`), e.g. for IOMap offsets.
    pub const fn index(self) -> Option<usize> {
        match self {
            OutputPort::A => Some(0),
            OutputPort::B => Some(1),
            OutputPort::C => Some(2),
            OutputPort::All => None,
        }
    }
}

impl From<OutputPort> for u8 {
    fn from(p: OutputPort) -> u8 {
        p.to_u8()
    }
}

impl fmt::Display for OutputPort {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            OutputPort::A => "A",
            OutputPort::B => "B",
            OutputPort::C => "C",
            OutputPort::All => "all",
        })
    }
}

/// A sensor input port: S1–S4 are bytes 0–3 on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum InputPort {
    /// Sensor port 1, byte 0x00.
    S1,
    /// Sensor port 2, byte 0x01.
    S2,
    /// Sensor port 3, byte 0x02.
    S3,
    /// Sensor port 4, byte 0x03.
    S4,
}

impl InputPort {
    /// All four ports, in wire order.
    pub const ALL: [InputPort; 4] = [InputPort::S1, InputPort::S2, InputPort::S3, InputPort::S4];

    /// The wire byte 0–3.
    pub const fn to_u8(self) -> u8 {
        match self {
            InputPort::S1 => 0,
            InputPort::S2 => 1,
            InputPort::S3 => 2,
            InputPort::S4 => 3,
        }
    }

    /// The port for a wire byte, or `None` for 4 and above (the firmware answers 0xC0).
    pub const fn from_u8(v: u8) -> Option<InputPort> {
        match v {
            0 => Some(InputPort::S1),
            1 => Some(InputPort::S2),
            2 => Some(InputPort::S3),
            3 => Some(InputPort::S4),
            _ => None,
        }
    }

    /// The index 0–3, e.g. for IOMap offsets.
    pub const fn index(self) -> usize {
        self.to_u8() as usize
    }
}

impl From<InputPort> for u8 {
    fn from(p: InputPort) -> u8 {
        p.to_u8()
    }
}

impl fmt::Display for InputPort {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "S{}", self.to_u8() + 1)
    }
}

byte_newtype! {
    /// SETOUTPUTSTATE byte 4: a bit set. Combine with `|`; test with [`OutputMode::contains`].
    /// `COAST` (0x00) is idle; bits 0xF0 are reserved.
    OutputMode {
        /// 0x00: no bits, the motor coasts.
        COAST = 0x00,
        /// 0x01: drive the motor.
        MOTORON = 0x01,
        /// 0x02: short the windings between PWM pulses instead of floating.
        BRAKE = 0x02,
        /// 0x04: enable the regulation chosen by [`RegulationMode`].
        REGULATED = 0x04,
    }
}

impl OutputMode {
    /// True when every bit of `other` is set in `self`.
    pub const fn contains(self, other: OutputMode) -> bool {
        self.0 & other.0 == other.0
    }
}

impl std::ops::BitOr for OutputMode {
    type Output = OutputMode;
    fn bitor(self, rhs: OutputMode) -> OutputMode {
        OutputMode(self.0 | rhs.0)
    }
}

impl std::ops::BitOrAssign for OutputMode {
    fn bitor_assign(&mut self, rhs: OutputMode) {
        self.0 |= rhs.0;
    }
}

impl std::ops::BitAnd for OutputMode {
    type Output = OutputMode;
    fn bitand(self, rhs: OutputMode) -> OutputMode {
        OutputMode(self.0 & rhs.0)
    }
}

byte_newtype! {
    /// SETOUTPUTSTATE byte 5: the regulation mode.
    RegulationMode {
        /// 0x00: no regulation.
        IDLE = 0x00,
        /// 0x01: speed regulation (power P means P counts per 100 ms).
        MOTOR_SPEED = 0x01,
        /// 0x02: synchronise two motors, using the turn ratio.
        MOTOR_SYNC = 0x02,
        /// 0x04: position regulation, enhanced firmware only (the stock firmware ignores it).
        MOTOR_POS = 0x04,
    }
}

byte_newtype! {
    /// SETOUTPUTSTATE byte 7 and GETOUTPUTSTATE byte 8: the motor run state.
    RunState {
        /// 0x00: idle (the motor coasts).
        IDLE = 0x00,
        /// 0x10: ramp power up over the tacho limit.
        RAMPUP = 0x10,
        /// 0x20: running.
        RUNNING = 0x20,
        /// 0x40: ramp power down over the tacho limit.
        RAMPDOWN = 0x40,
    }
}

byte_newtype! {
    /// SETINPUTMODE byte 3: the sensor type.
    SensorType {
        /// 0x00: nothing attached.
        NO_SENSOR = 0x00,
        /// 0x01: touch sensor.
        SWITCH = 0x01,
        /// 0x02: RCX temperature sensor.
        TEMPERATURE = 0x02,
        /// 0x03: RCX light sensor.
        REFLECTION = 0x03,
        /// 0x04: RCX rotation sensor.
        ANGLE = 0x04,
        /// 0x05: NXT light sensor with its LED on.
        LIGHT_ACTIVE = 0x05,
        /// 0x06: NXT light sensor with its LED off.
        LIGHT_INACTIVE = 0x06,
        /// 0x07: sound sensor, dB.
        SOUND_DB = 0x07,
        /// 0x08: sound sensor, dBA.
        SOUND_DBA = 0x08,
        /// 0x09: custom analog sensor.
        CUSTOM = 0x09,
        /// 0x0A: I²C without 9 V.
        LOWSPEED = 0x0A,
        /// 0x0B: I²C with 9 V (the ultrasonic sensor).
        LOWSPEED_9V = 0x0B,
        /// 0x0C: RS-485 (port 4).
        HIGHSPEED = 0x0C,
        /// 0x0D: NXT 2.0 color sensor, full color.
        COLORFULL = 0x0D,
        /// 0x0E: color sensor, red lamp.
        COLORRED = 0x0E,
        /// 0x0F: color sensor, green lamp.
        COLORGREEN = 0x0F,
        /// 0x10: color sensor, blue lamp.
        COLORBLUE = 0x10,
        /// 0x11: color sensor, no lamp.
        COLORNONE = 0x11,
        /// 0x12: internal to the firmware.
        COLOREXIT = 0x12,
    }
}

impl SensorType {
    /// True for the I²C types LOWSPEED and LOWSPEED_9V.
    pub const fn is_lowspeed(self) -> bool {
        self.0 == SensorType::LOWSPEED.0 || self.0 == SensorType::LOWSPEED_9V.0
    }
}

byte_newtype! {
    /// SETINPUTMODE byte 4: the top 3 bits ([`SensorMode::MODE_MASK`]) select the mode, the
    /// low 5 bits ([`SensorMode::SLOPE_MASK`]) are the slope for dynamic boolean detection.
    SensorMode {
        /// 0x00: raw value.
        RAWMODE = 0x00,
        /// 0x20: boolean (touch: 1 pressed, 0 released).
        BOOLEANMODE = 0x20,
        /// 0x40: count transitions (edges).
        TRANSITIONCNTMODE = 0x40,
        /// 0x60: count periods (press-release cycles).
        PERIODCOUNTERMODE = 0x60,
        /// 0x80: percent of full scale.
        PCTFULLSCALEMODE = 0x80,
        /// 0xA0: degrees Celsius.
        CELSIUSMODE = 0xA0,
        /// 0xC0: degrees Fahrenheit.
        FAHRENHEITMODE = 0xC0,
        /// 0xE0: angle steps.
        ANGLESTEPSMODE = 0xE0,
    }
}

impl SensorMode {
    /// The bits that select the mode.
    pub const MODE_MASK: u8 = 0xE0;
    /// The bits that hold the slope (0 = plain threshold).
    pub const SLOPE_MASK: u8 = 0x1F;

    /// The mode without its slope bits.
    pub const fn mode(self) -> SensorMode {
        SensorMode(self.0 & Self::MODE_MASK)
    }

    /// The slope, 0–31.
    pub const fn slope(self) -> u8 {
        self.0 & Self::SLOPE_MASK
    }

    /// This mode with the given slope (only its low 5 bits are used).
    pub const fn with_slope(self, slope: u8) -> SensorMode {
        SensorMode((self.0 & Self::MODE_MASK) | (slope & Self::SLOPE_MASK))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ports_round_trip_and_reject_bad_bytes() {
        for p in OutputPort::SINGLE.into_iter().chain([OutputPort::All]) {
            assert_eq!(OutputPort::from_u8(p.to_u8()), Some(p));
        }
        assert_eq!(OutputPort::from_u8(3), None);
        for p in InputPort::ALL {
            assert_eq!(InputPort::from_u8(u8::from(p)), Some(p));
        }
        assert_eq!(InputPort::from_u8(4), None);
        assert_eq!(InputPort::S3.to_string(), "S3");
    }

    #[test]
    fn newtypes_name_known_values_and_keep_unknown_ones() {
        assert_eq!(RunState::RUNNING.0, 0x20);
        assert_eq!(RunState(0x20).name(), Some("RUNNING"));
        assert_eq!(RunState(0x33).name(), None);
        assert_eq!(format!("{:?}", RunState(0x33)), "RunState(0x33)");
        assert_eq!(
            format!("{:?}", SensorType::LOWSPEED_9V),
            "SensorType::LOWSPEED_9V"
        );
        let m = OutputMode::MOTORON | OutputMode::BRAKE | OutputMode::REGULATED;
        assert_eq!(m.0, 0x07);
        assert!(m.contains(OutputMode::BRAKE));
        assert!(!OutputMode::MOTORON.contains(OutputMode::BRAKE));
        let s = SensorMode::BOOLEANMODE.with_slope(5);
        assert_eq!(
            (s.0, s.mode(), s.slope()),
            (0x25, SensorMode::BOOLEANMODE, 5)
        );
    }
}
