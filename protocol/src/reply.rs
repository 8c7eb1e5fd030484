//! Typed replies: the host decodes with [`decode_reply`], the brick side encodes with
//! [`encode_reply`] / [`Reply::to_bytes`] and builds the firmware's zero-filled error replies
//! with [`error_reply`] / [`error_reply_for`].
//!
//! Reply layout: `02 opcode status payload…`. On success the length is exact per opcode
//! (READ IO MAP: 9 + n, n taken from the reply and at most the requested count); on a
//! non-zero status the payload is not checked, because the firmware sends short or
//! zero-filled error replies.

use crate::enums::{SensorMode, SensorType};
use crate::name::Name;
use crate::opcode as op;
use crate::output::OutputSettings;
use crate::request::Request;
pub use crate::sizes::error_reply;
use crate::sizes::success_len;
use crate::status::Status;
use crate::wire::{put_u16, put_u32, Reader};
use std::fmt;

/// A protocol or firmware version as `major.minor` (the wire sends minor first).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Version {
    /// Major number.
    pub major: u8,
    /// Minor number.
    pub minor: u8,
}

impl fmt::Display for Version {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}.{:02}", self.major, self.minor)
    }
}

/// The payload of a successful reply.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// A status-only reply (3 bytes): every command without a payload.
    Ok,
    /// GETOUTPUTSTATE (25 bytes).
    OutputState {
        /// Port byte echoed.
        port: u8,
        /// The output's current settings (the run state is the driver's real one).
        settings: OutputSettings,
        /// TachoCount (reset by UPDATERESETCOUNT and program start/stop).
        tacho_count: i32,
        /// BlockTachoCount (reset by RESETMOTORPOSITION relative).
        block_tacho_count: i32,
        /// RotationCount (reset by RESETMOTORPOSITION absolute).
        rotation_count: i32,
    },
    /// GETINPUTVALUES (16 bytes).
    InputValues {
        /// Port byte echoed.
        port: u8,
        /// False for about 20 ms after a sensor type change.
        valid: bool,
        /// Calibrated flag (always false on the LEGO firmware).
        calibrated: bool,
        /// Sensor type.
        sensor_type: SensorType,
        /// Sensor mode.
        sensor_mode: SensorMode,
        /// Raw A/D value 0–1023.
        raw: u16,
        /// Normalized value.
        normalized: u16,
        /// Scaled value (touch: 1 pressed, 0 released).
        scaled: i16,
        /// "Calibrated" value (the firmware copies the normalized value).
        calibrated_value: i16,
    },
    /// GETBATTERYLEVEL (5 bytes).
    Battery {
        /// Battery voltage in mV.
        mv: u16,
    },
    /// KEEPALIVE (7 bytes).
    KeepAlive {
        /// Sleep time limit in ms (0 = never sleeps).
        sleep_ms: u32,
    },
    /// LSGETSTATUS (4 bytes).
    LsStatus {
        /// Bytes waiting in the receive buffer.
        bytes_ready: u8,
    },
    /// LSREAD (20 bytes): only the `count` bytes, without the padding.
    LsRead {
        /// Received bytes, at most 16.
        data: Vec<u8>,
    },
    /// GETCURRENTPROGRAMNAME (23 bytes).
    ProgramName {
        /// The running program's file name (up to 20 bytes: the field need not hold a NUL).
        name: Name,
    },
    /// MESSAGEREAD (64 bytes): the `size` bytes as sent (a text message keeps its NUL).
    MessageRead {
        /// Local inbox echoed.
        local_inbox: u8,
        /// Message bytes, at most 59.
        data: Vec<u8>,
    },
    /// GETFIRMWAREVERSION (7 bytes).
    FirmwareVersion {
        /// Protocol version (1.124 on LEGO firmware).
        protocol: Version,
        /// Firmware version (1.29 source: 1.29, LEGO 1.31 brick: 1.31).
        firmware: Version,
    },
    /// GETDEVICEINFO (33 bytes).
    DeviceInfo {
        /// Brick name, at most 15 bytes.
        name: Name,
        /// Bluetooth address (the 7th wire byte, always 0, is dropped).
        bt_address: [u8; 6],
        /// Link quality of the four Bluetooth connections.
        link_quality: [u8; 4],
        /// Free user flash in bytes.
        free_flash: u32,
    },
    /// READ IO MAP (9 + n bytes).
    IoMapRead {
        /// Module ID echoed.
        module: u32,
        /// The bytes read (n of them).
        data: Vec<u8>,
    },
    /// WRITE IO MAP (9 bytes).
    IoMapWrite {
        /// Module ID echoed.
        module: u32,
        /// Bytes written.
        written: u16,
    },
    /// FIND FIRST MODULE / FIND NEXT MODULE (34 bytes).
    ModuleFound {
        /// Search handle (always 0 on the LEGO firmware).
        handle: u8,
        /// Module name such as `"Output.mod"`, up to 20 bytes.
        name: Name,
        /// Module ID.
        module_id: u32,
        /// Module size (always 0 on the LEGO firmware).
        module_size: u32,
        /// IOMap size in bytes.
        iomap_size: u16,
    },
    /// CLOSE MODULE HANDLE (4 bytes).
    HandleClosed {
        /// Handle echoed (the firmware sends 0).
        handle: u8,
    },
}

/// A reply the host cannot accept.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReplyError {
    /// Nothing arrived.
    #[error("empty reply")]
    Empty,
    /// Fewer than the 3 header bytes (type, opcode, status).
    #[error("reply of {len} byte(s) is shorter than the 3-byte header")]
    TooShort {
        /// Bytes received.
        len: usize,
    },
    /// Byte 0 is not 0x02.
    #[error("byte 0 is 0x{type_byte:02X}, not a reply (0x02)")]
    NotAReply {
        /// The type byte received.
        type_byte: u8,
    },
    /// The echoed opcode does not match the request: the link is out of step.
    #[error("reply is for opcode 0x{got:02X}, expected 0x{expected:02X} (replies out of step?)")]
    WrongOpcode {
        /// The request's opcode.
        expected: u8,
        /// The opcode in the reply.
        got: u8,
    },
    /// A success reply of the wrong size for its opcode.
    #[error("{} (0x{opcode:02X}) reply must be {expected} bytes, got {got}", op::name(*opcode).unwrap_or("command"))]
    WrongLength {
        /// The opcode.
        opcode: u8,
        /// Length the layout requires.
        expected: usize,
        /// Length received.
        got: usize,
    },
    /// A count field larger than the layout or the request allows.
    #[error("{} (0x{opcode:02X}) reply count {count} exceeds {max}", op::name(*opcode).unwrap_or("command"))]
    CountTooLarge {
        /// The opcode.
        opcode: u8,
        /// The count in the reply.
        count: usize,
        /// The most allowed.
        max: usize,
    },
    /// The brick answered with a non-zero status.
    #[error("brick answered {status}")]
    Brick {
        /// The status byte.
        status: Status,
    },
}

/// A reply the brick side cannot encode.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReplyEncodeError {
    /// The reply variant does not belong to the opcode.
    #[error("a {reply} reply cannot answer opcode 0x{opcode:02X}")]
    Mismatch {
        /// The opcode given.
        opcode: u8,
        /// The reply variant's name.
        reply: &'static str,
    },
    /// A field is longer than its slot in the layout.
    #[error("{field} is {len} bytes; the reply has room for {max}")]
    TooLong {
        /// Which field.
        field: &'static str,
        /// Its length.
        len: usize,
        /// The room in the layout.
        max: usize,
    },
}

/// Decodes the brick's answer to `request` (type byte first, no length prefix).
///
/// Checks, in order: type byte 0x02, the echoed opcode, the status (non-zero →
/// [`ReplyError::Brick`], whatever the length), then the exact length for the opcode.
pub fn decode_reply(request: &Request, bytes: &[u8]) -> Result<Reply, ReplyError> {
    let opcode = request.opcode();
    match bytes {
        [] => return Err(ReplyError::Empty),
        [t, ..] if *t != op::REPLY => return Err(ReplyError::NotAReply { type_byte: *t }),
        [_] | [_, _] => return Err(ReplyError::TooShort { len: bytes.len() }),
        _ => {}
    }
    if bytes[1] != opcode {
        return Err(ReplyError::WrongOpcode {
            expected: opcode,
            got: bytes[1],
        });
    }
    let status = Status(bytes[2]);
    if !status.is_success() {
        return Err(ReplyError::Brick { status });
    }
    let wrong_length = |expected| ReplyError::WrongLength {
        opcode,
        expected,
        got: bytes.len(),
    };
    let expected = match request {
        Request::ReadIoMap { count, .. } => {
            let n = Reader::at(bytes, 7).u16().ok_or(wrong_length(9))?;
            if n > *count {
                return Err(ReplyError::CountTooLarge {
                    opcode,
                    count: usize::from(n),
                    max: usize::from(*count),
                });
            }
            9 + usize::from(n)
        }
        _ => success_len(opcode).unwrap_or(3),
    };
    if bytes.len() != expected {
        return Err(wrong_length(expected));
    }
    parse_payload(opcode, &mut Reader::at(bytes, 3))?.ok_or(wrong_length(expected))
}

fn parse_payload(opcode: u8, r: &mut Reader<'_>) -> Result<Option<Reply>, ReplyError> {
    let too_large = |count: u8, max: usize| ReplyError::CountTooLarge {
        opcode,
        count: usize::from(count),
        max,
    };
    let reply = match opcode {
        op::GET_OUTPUT_STATE => (|| {
            Some(Reply::OutputState {
                port: r.u8()?,
                settings: OutputSettings::read(r)?,
                tacho_count: r.i32()?,
                block_tacho_count: r.i32()?,
                rotation_count: r.i32()?,
            })
        })(),
        op::GET_INPUT_VALUES => (|| {
            Some(Reply::InputValues {
                port: r.u8()?,
                valid: r.bool()?,
                calibrated: r.bool()?,
                sensor_type: SensorType(r.u8()?),
                sensor_mode: SensorMode(r.u8()?),
                raw: r.u16()?,
                normalized: r.u16()?,
                scaled: r.i16()?,
                calibrated_value: r.i16()?,
            })
        })(),
        op::GET_BATTERY_LEVEL => r.u16().map(|mv| Reply::Battery { mv }),
        op::KEEP_ALIVE => r.u32().map(|sleep_ms| Reply::KeepAlive { sleep_ms }),
        op::LS_GET_STATUS => r.u8().map(|bytes_ready| Reply::LsStatus { bytes_ready }),
        op::LS_READ => {
            let Some(count) = r.u8() else { return Ok(None) };
            if usize::from(count) > 16 {
                return Err(too_large(count, 16));
            }
            r.take(usize::from(count))
                .map(|d| Reply::LsRead { data: d.to_vec() })
        }
        op::GET_CURRENT_PROGRAM_NAME => r.take(20).map(|f| Reply::ProgramName {
            name: Name::from_field(f),
        }),
        op::MESSAGE_READ => {
            let (Some(local_inbox), Some(size)) = (r.u8(), r.u8()) else {
                return Ok(None);
            };
            if usize::from(size) > 59 {
                return Err(too_large(size, 59));
            }
            r.take(usize::from(size)).map(|d| Reply::MessageRead {
                local_inbox,
                data: d.to_vec(),
            })
        }
        op::GET_FIRMWARE_VERSION => (|| {
            let (pmin, pmaj, fmin, fmaj) = (r.u8()?, r.u8()?, r.u8()?, r.u8()?);
            Some(Reply::FirmwareVersion {
                protocol: Version {
                    major: pmaj,
                    minor: pmin,
                },
                firmware: Version {
                    major: fmaj,
                    minor: fmin,
                },
            })
        })(),
        op::GET_DEVICE_INFO => (|| {
            let name = Name::from_field(r.take(15)?);
            let bt_address = r.array::<6>()?;
            let _pad = r.u8()?;
            Some(Reply::DeviceInfo {
                name,
                bt_address,
                link_quality: r.array::<4>()?,
                free_flash: r.u32()?,
            })
        })(),
        op::READ_IO_MAP => (|| {
            let module = r.u32()?;
            let n = r.u16()?;
            Some(Reply::IoMapRead {
                module,
                data: r.take(usize::from(n))?.to_vec(),
            })
        })(),
        op::WRITE_IO_MAP => (|| {
            Some(Reply::IoMapWrite {
                module: r.u32()?,
                written: r.u16()?,
            })
        })(),
        op::FIND_FIRST_MODULE | op::FIND_NEXT_MODULE => (|| {
            Some(Reply::ModuleFound {
                handle: r.u8()?,
                name: Name::from_field(r.take(20)?),
                module_id: r.u32()?,
                module_size: r.u32()?,
                iomap_size: r.u16()?,
            })
        })(),
        op::CLOSE_MODULE_HANDLE => r.u8().map(|handle| Reply::HandleClosed { handle }),
        _ => Some(Reply::Ok),
    };
    Ok(reply)
}

impl Reply {
    /// The variant's name, for messages.
    pub fn kind(&self) -> &'static str {
        match self {
            Reply::Ok => "Ok",
            Reply::OutputState { .. } => "OutputState",
            Reply::InputValues { .. } => "InputValues",
            Reply::Battery { .. } => "Battery",
            Reply::KeepAlive { .. } => "KeepAlive",
            Reply::LsStatus { .. } => "LsStatus",
            Reply::LsRead { .. } => "LsRead",
            Reply::ProgramName { .. } => "ProgramName",
            Reply::MessageRead { .. } => "MessageRead",
            Reply::FirmwareVersion { .. } => "FirmwareVersion",
            Reply::DeviceInfo { .. } => "DeviceInfo",
            Reply::IoMapRead { .. } => "IoMapRead",
            Reply::IoMapWrite { .. } => "IoMapWrite",
            Reply::ModuleFound { .. } => "ModuleFound",
            Reply::HandleClosed { .. } => "HandleClosed",
        }
    }

    /// True when this variant answers `opcode`. [`Reply::Ok`] answers any opcode (a
    /// status-only reply).
    pub fn answers(&self, opcode: u8) -> bool {
        match self {
            Reply::Ok => true,
            Reply::OutputState { .. } => opcode == op::GET_OUTPUT_STATE,
            Reply::InputValues { .. } => opcode == op::GET_INPUT_VALUES,
            Reply::Battery { .. } => opcode == op::GET_BATTERY_LEVEL,
            Reply::KeepAlive { .. } => opcode == op::KEEP_ALIVE,
            Reply::LsStatus { .. } => opcode == op::LS_GET_STATUS,
            Reply::LsRead { .. } => opcode == op::LS_READ,
            Reply::ProgramName { .. } => opcode == op::GET_CURRENT_PROGRAM_NAME,
            Reply::MessageRead { .. } => opcode == op::MESSAGE_READ,
            Reply::FirmwareVersion { .. } => opcode == op::GET_FIRMWARE_VERSION,
            Reply::DeviceInfo { .. } => opcode == op::GET_DEVICE_INFO,
            Reply::IoMapRead { .. } => opcode == op::READ_IO_MAP,
            Reply::IoMapWrite { .. } => opcode == op::WRITE_IO_MAP,
            Reply::ModuleFound { .. } => {
                opcode == op::FIND_FIRST_MODULE || opcode == op::FIND_NEXT_MODULE
            }
            Reply::HandleClosed { .. } => opcode == op::CLOSE_MODULE_HANDLE,
        }
    }

    /// The reply as a new vector; see [`encode_reply`].
    pub fn to_bytes(&self, opcode: u8, status: Status) -> Result<Vec<u8>, ReplyEncodeError> {
        let mut buf = Vec::with_capacity(64);
        encode_reply(opcode, status, self, &mut buf)?;
        Ok(buf)
    }
}

fn check_len(field: &'static str, len: usize, max: usize) -> Result<(), ReplyEncodeError> {
    if len > max {
        return Err(ReplyEncodeError::TooLong { field, len, max });
    }
    Ok(())
}

/// Appends `02 opcode status payload` to `buf` and returns the number of bytes appended.
///
/// Any status may go with any payload (LSGETSTATUS answers 0x20 with its bytes-ready count);
/// for the firmware's zero-filled error replies use [`error_reply`]. Fixed-size fields are
/// padded as the firmware pads them (LSREAD to 16 data bytes, MESSAGEREAD to 59). On error
/// nothing is appended.
pub fn encode_reply(
    opcode: u8,
    status: Status,
    reply: &Reply,
    buf: &mut Vec<u8>,
) -> Result<usize, ReplyEncodeError> {
    if !reply.answers(opcode) {
        return Err(ReplyEncodeError::Mismatch {
            opcode,
            reply: reply.kind(),
        });
    }
    check_reply(reply)?;
    let start = buf.len();
    buf.extend_from_slice(&[op::REPLY, opcode, status.0]);
    put_payload(reply, buf);
    Ok(buf.len() - start)
}

fn check_reply(reply: &Reply) -> Result<(), ReplyEncodeError> {
    match reply {
        Reply::LsRead { data } => check_len("lsread data", data.len(), 16),
        Reply::ProgramName { name } => check_len("program name", name.len(), 20),
        Reply::MessageRead { data, .. } => check_len("message", data.len(), 59),
        Reply::DeviceInfo { name, .. } => check_len("brick name", name.len(), 15),
        Reply::IoMapRead { data, .. } => {
            check_len("io map data", data.len(), usize::from(u16::MAX))
        }
        Reply::ModuleFound { name, .. } => check_len("module name", name.len(), 20),
        _ => Ok(()),
    }
}

fn put_payload(reply: &Reply, buf: &mut Vec<u8>) {
    match reply {
        Reply::Ok => {}
        Reply::OutputState {
            port,
            settings,
            tacho_count,
            block_tacho_count,
            rotation_count,
        } => {
            buf.push(*port);
            settings.put(buf);
            put_u32(buf, *tacho_count as u32);
            put_u32(buf, *block_tacho_count as u32);
            put_u32(buf, *rotation_count as u32);
        }
        Reply::InputValues {
            port,
            valid,
            calibrated,
            sensor_type,
            sensor_mode,
            raw,
            normalized,
            scaled,
            calibrated_value,
        } => {
            buf.extend_from_slice(&[
                *port,
                u8::from(*valid),
                u8::from(*calibrated),
                sensor_type.0,
                sensor_mode.0,
            ]);
            put_u16(buf, *raw);
            put_u16(buf, *normalized);
            put_u16(buf, *scaled as u16);
            put_u16(buf, *calibrated_value as u16);
        }
        Reply::Battery { mv } => put_u16(buf, *mv),
        Reply::KeepAlive { sleep_ms } => put_u32(buf, *sleep_ms),
        Reply::LsStatus { bytes_ready } => buf.push(*bytes_ready),
        Reply::LsRead { data } => {
            buf.push(data.len() as u8);
            buf.extend_from_slice(data);
            buf.resize(buf.len() + (16 - data.len()), 0);
        }
        Reply::ProgramName { name } => name.put_field(20, buf),
        Reply::MessageRead { local_inbox, data } => {
            buf.extend_from_slice(&[*local_inbox, data.len() as u8]);
            buf.extend_from_slice(data);
            buf.resize(buf.len() + (59 - data.len()), 0);
        }
        Reply::FirmwareVersion { protocol, firmware } => {
            buf.extend_from_slice(&[
                protocol.minor,
                protocol.major,
                firmware.minor,
                firmware.major,
            ]);
        }
        Reply::DeviceInfo {
            name,
            bt_address,
            link_quality,
            free_flash,
        } => {
            name.put_field(15, buf);
            buf.extend_from_slice(bt_address);
            buf.push(0);
            buf.extend_from_slice(link_quality);
            put_u32(buf, *free_flash);
        }
        Reply::IoMapRead { module, data } => {
            put_u32(buf, *module);
            put_u16(buf, data.len() as u16);
            buf.extend_from_slice(data);
        }
        Reply::IoMapWrite { module, written } => {
            put_u32(buf, *module);
            put_u16(buf, *written);
        }
        Reply::ModuleFound {
            handle,
            name,
            module_id,
            module_size,
            iomap_size,
        } => {
            buf.push(*handle);
            name.put_field(20, buf);
            put_u32(buf, *module_id);
            put_u32(buf, *module_size);
            put_u16(buf, *iomap_size);
        }
        Reply::HandleClosed { handle } => buf.push(*handle),
    }
}

/// The firmware's LSREAD reply with an error status (0xDD bus error, 0xE0 not ready, or
/// 0x20 pending with nothing to read): no data is copied, but the count byte still shows
/// `bytes_ready` and only `16 − bytes_ready` zeros follow, so the reply is short when
/// bytes are waiting (reference Part II §5). A host decodes it as [`ReplyError::Brick`].
pub fn ls_read_error_reply(status: Status, bytes_ready: u8) -> Vec<u8> {
    let pad = 16usize.saturating_sub(usize::from(bytes_ready));
    let mut v = vec![op::REPLY, op::LS_READ, status.0, bytes_ready];
    v.resize(4 + pad, 0);
    v
}

/// Like [`error_reply`], sized and echoed from the request: READ IO MAP gets 9 + count
/// zero bytes after the echoed module ID (n = 0), WRITE IO MAP echoes the module ID
/// (written = 0), MESSAGEREAD echoes the local inbox. `max_iomap_read` is the brick's clamp
/// for READ IO MAP counts (55 on USB, 119 on Bluetooth).
pub fn error_reply_for(request: &Request, status: Status, max_iomap_read: u16) -> Vec<u8> {
    let opcode = request.opcode();
    match request {
        Request::ReadIoMap { module, count, .. } => {
            let mut v = error_reply(opcode, status, usize::from((*count).min(max_iomap_read)));
            v[3..7].copy_from_slice(&module.to_le_bytes());
            v
        }
        Request::WriteIoMap { module, .. } => {
            let mut v = error_reply(opcode, status, 0);
            v[3..7].copy_from_slice(&module.to_le_bytes());
            v
        }
        Request::MessageRead { local_inbox, .. } => {
            let mut v = error_reply(opcode, status, 0);
            v[3] = *local_inbox;
            v
        }
        _ => error_reply(opcode, status, 0),
    }
}
