//! `nxt-protocol`: the LEGO Mindstorms NXT direct-command protocol as a sans-IO library.
//!
//! Bytes in, typed values out. This crate has **no sockets, no files, no devices, no clock,
//! no threads and no async**: it never reads the time and never blocks, and every function
//! is deterministic. The links (USB, Bluetooth, the virtual brick's pty) live in the
//! `nxt-learn` package and call into this crate.
//!
//! The central types:
//! * [`Request`]: one variant per command. The host encodes it with [`Request::encode`] and
//!   decodes the answer with [`decode_reply`] into a [`Reply`]; the brick side decodes it
//!   with [`decode_request`] and answers with [`encode_reply`] or [`error_reply`].
//! * [`Status`]: the reply status byte, named for every code in the reference.
//! * [`Reassembler`] and [`frame`]: the Bluetooth/serial 2-byte length prefix.
//!
//! Errors are split by phase: [`RequestError`] (invalid before sending),
//! [`RequestDecodeError`] (a telegram the brick cannot represent), [`ReplyError`] (a
//! malformed reply, or [`ReplyError::Brick`] for a non-zero status), [`FramingError`].
//! Decoders never panic on any byte string.
//!
//! Field enumerations are in [`enums`], IOMap layouts in [`iomap`], the ultrasonic sensor's
//! I²C registers in [`ultrasonic`], opcodes and type bytes in [`opcode`].

#![warn(missing_docs)]

pub mod enums;
pub mod framing;
pub mod iomap;
mod name;
pub mod opcode;
pub mod reply;
pub mod request;
pub mod status;
pub mod ultrasonic;
mod wire;

pub use enums::{
    InputPort, OutputMode, OutputPort, RegulationMode, RunState, SensorMode, SensorType,
};
pub use framing::{frame, framed, FramingError, Reassembler};
pub use name::Name;
pub use reply::{
    decode_reply, encode_reply, error_reply, error_reply_for, Reply, ReplyEncodeError, ReplyError,
    Version,
};
pub use request::{
    decode_request, DecodedRequest, Encoded, Request, RequestDecodeError, RequestError,
};
pub use status::Status;

#[cfg(test)]
mod vectors;
