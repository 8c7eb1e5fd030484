//! The LEGO ultrasonic sensor over I²C (reference Part I §5): device address, register map,
//! command values and the LSWRITE requests the host sends. The virtual brick answers these
//! registers; the host builds its queries with [`read_distance`] and [`set_continuous`].
//! Polling policy (LSGETSTATUS or straight LSREAD, retries) belongs to the host's brick layer.

use crate::request::Request;

/// I²C device address in 8-bit form (7-bit 0x01): the first LSWRITE tx byte.
pub const ADDRESS: u8 = 0x02;
/// Value of a measurement byte when there is no echo or the target is out of range.
pub const NO_ECHO: u8 = 255;

/// Register addresses.
pub mod reg {
    /// 8 bytes: version, "V1.0".
    pub const VERSION: u8 = 0x00;
    /// 8 bytes: product ID, "LEGO".
    pub const PRODUCT_ID: u8 = 0x08;
    /// 8 bytes: sensor type, "Sonar".
    pub const SENSOR_TYPE: u8 = 0x10;
    /// 1 byte: factory zero.
    pub const FACTORY_ZERO: u8 = 0x11;
    /// 1 byte: factory scale factor.
    pub const FACTORY_SCALE_FACTOR: u8 = 0x12;
    /// 1 byte: factory scale divisor.
    pub const FACTORY_SCALE_DIVISOR: u8 = 0x13;
    /// 7 bytes: measurement units, "10E-2m" (centimetres).
    pub const UNITS: u8 = 0x14;
    /// 1 byte: continuous measurement interval.
    pub const INTERVAL: u8 = 0x40;
    /// 1 byte: command/state; see [`super::command`].
    pub const COMMAND: u8 = 0x41;
    /// 1 byte each, 0x42–0x49: measurement bytes 0–7 in cm.
    pub const MEASUREMENT_0: u8 = 0x42;
    /// Number of measurement bytes.
    pub const MEASUREMENT_COUNT: u8 = 8;
    /// 1 byte: actual zero.
    pub const ACTUAL_ZERO: u8 = 0x50;
    /// 1 byte: actual scale factor.
    pub const ACTUAL_SCALE_FACTOR: u8 = 0x51;
    /// 1 byte: actual scale divisor.
    pub const ACTUAL_SCALE_DIVISOR: u8 = 0x52;

    /// The register of measurement byte `i` (0–7).
    pub const fn measurement(i: u8) -> u8 {
        MEASUREMENT_0 + (i & 7)
    }
}

/// Values of the command register 0x41.
pub mod command {
    /// Sensor off.
    pub const OFF: u8 = 0x00;
    /// One ping, up to 8 echoes.
    pub const SINGLE_SHOT: u8 = 0x01;
    /// Continuous measurement (the power-up default).
    pub const CONTINUOUS: u8 = 0x02;
    /// Event capture.
    pub const EVENT_CAPTURE: u8 = 0x03;
    /// Request a warm reset.
    pub const WARM_RESET: u8 = 0x04;
}

/// LSWRITE that reads `len` bytes starting at register `register`.
pub fn read_register(port: u8, register: u8, len: u8) -> Request {
    Request::LsWrite {
        port,
        tx: vec![ADDRESS, register],
        rx_len: len,
    }
}

/// LSWRITE that writes `value` into register `register` (no bytes read back).
pub fn write_register(port: u8, register: u8, value: u8) -> Request {
    Request::LsWrite {
        port,
        tx: vec![ADDRESS, register, value],
        rx_len: 0,
    }
}

/// LSWRITE for "read measurement byte 0": tx `[0x02, 0x42]`, rx 1.
pub fn read_distance(port: u8) -> Request {
    read_register(port, reg::MEASUREMENT_0, 1)
}

/// LSWRITE for "set continuous mode": tx `[0x02, 0x41, 0x02]`, rx 0.
pub fn set_continuous(port: u8) -> Request {
    write_register(port, reg::COMMAND, command::CONTINUOUS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn read_distance_matches_nxt_python_bytes() {
        assert_eq!(
            read_distance(3).to_bytes(true).unwrap(),
            [0x00, 0x0F, 0x03, 0x02, 0x01, 0x02, 0x42]
        );
        assert_eq!(
            set_continuous(3).to_bytes(false).unwrap(),
            [0x80, 0x0F, 0x03, 0x03, 0x00, 0x02, 0x41, 0x02]
        );
        assert_eq!(reg::measurement(7), 0x49);
    }
}
