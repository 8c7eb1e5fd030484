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
//!
//! ```
//! use nxt_protocol::{decode_reply, decode_request, InputPort, Reply, Request, Status};
//!
//! // Host: encode a request into the caller's buffer.
//! let req = Request::GetInputValues { port: InputPort::S1.into() };
//! let mut buf = Vec::new();
//! let sent = req.encode(true, &mut buf)?;
//! assert_eq!((buf.as_slice(), sent.expects_reply), (&[0x00, 0x07, 0x00][..], true));
//!
//! // Brick: decode it and answer.
//! let got = decode_request(&buf)?;
//! assert_eq!(got.request, req);
//! let answer = Reply::InputValues {
//!     port: 0, valid: true, calibrated: false,
//!     sensor_type: nxt_protocol::SensorType::SWITCH,
//!     sensor_mode: nxt_protocol::SensorMode::BOOLEANMODE,
//!     raw: 183, normalized: 183, scaled: 1, calibrated_value: 183,
//! };
//! let reply = answer.to_bytes(req.opcode(), Status::SUCCESS)?;
//!
//! // Host: decode the reply against the request it answers.
//! assert_eq!(decode_reply(&req, &reply)?, answer);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

#![warn(missing_docs)]

pub mod enums;
pub mod framing;
pub mod iomap;
mod name;
pub mod opcode;
mod output;
pub mod reply;
pub mod request;
mod sizes;
pub mod status;
pub mod ultrasonic;
mod wire;

pub use enums::{
    InputPort, OutputMode, OutputPort, RegulationMode, RunState, SensorMode, SensorType,
};
pub use framing::{frame, framed, FramingError, Reassembler};
pub use name::Name;
pub use output::OutputSettings;
pub use reply::{
    decode_reply, encode_reply, error_reply, error_reply_for, ls_read_error_reply, Reply,
    ReplyEncodeError, ReplyError, Version,
};
pub use request::{
    decode_request, DecodedRequest, Encoded, Request, RequestDecodeError, RequestError,
};
pub use status::Status;

#[cfg(test)]
mod vectors;
