//! Bluetooth/serial link via serialport (placeholder, see issue 4).
