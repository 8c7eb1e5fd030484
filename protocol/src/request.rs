//! Typed requests: one [`Request`] variant per direct command 0x00–0x13 and 0x21 and per
//! system command this project uses (0x88, 0x90–0x92, 0x94, 0x95, 0x9B).
//!
//! The host encodes with [`Request::encode`] (checks the values first: [`RequestError`] means
//! "invalid before sending"). The brick side decodes with [`decode_request`], which accepts
//! every byte the wire can carry in a field (a bad port decodes, so that the brick can answer
//! 0xC0) and reports a telegram it cannot represent as a typed [`RequestDecodeError`].
//! Replies live in [`crate::reply`].

use crate::enums::{SensorMode, SensorType};
use crate::name::Name;
use crate::opcode as op;
use crate::output::OutputSettings;
use crate::status::Status;
use crate::wire::{put_u16, put_u32, Reader};

/// Longest file name or FIND pattern: 19 bytes plus the terminating NUL in a 20-byte field.
pub const MAX_FILE_NAME: usize = 19;
/// Longest MESSAGEWRITE text: 58 bytes plus the NUL the encoder appends (size byte ≤ 59).
pub const MAX_MESSAGE: usize = 58;
/// Longest LSWRITE transmit or receive length (the 16-byte lowspeed buffers).
pub const MAX_LS_DATA: usize = 16;
/// Longest WRITE IO MAP data that keeps the telegram within 64 bytes (64 − 10).
pub const MAX_IOMAP_WRITE: usize = 54;
/// Largest direct-command telegram, counting the type byte.
pub const MAX_TELEGRAM: usize = 64;

/// One command to the brick.
///
/// Ports are plain `u8` so that any wire byte can be represented (use
/// [`crate::OutputPort`]/[`crate::InputPort`] with `.into()` to build them); the encoder does
/// not check them, because the firmware answers a bad port with 0xC0 and tests need to send
/// one. Boolean fields decode any non-zero byte as `true`, as the firmware does.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Request {
    /// 0x00 STARTPROGRAM: start the named program (resets motors and sensors).
    StartProgram {
        /// Program file name, e.g. `"wander.rxe"`, at most 19 bytes.
        name: Name,
    },
    /// 0x01 STOPPROGRAM (status 0xEC when none is running).
    StopProgram,
    /// 0x02 PLAYSOUNDFILE.
    PlaySoundFile {
        /// Repeat until STOPSOUNDPLAYBACK.
        looping: bool,
        /// Sound file name, at most 19 bytes.
        name: Name,
    },
    /// 0x03 PLAYTONE.
    PlayTone {
        /// Frequency in Hz (the firmware clamps to 220–14080).
        frequency_hz: u16,
        /// Duration in ms.
        duration_ms: u16,
    },
    /// 0x04 SETOUTPUTSTATE.
    SetOutputState {
        /// Output port byte: 0–2, or 0xFF for all three.
        port: u8,
        /// What the output is told to do.
        settings: OutputSettings,
    },
    /// 0x05 SETINPUTMODE.
    SetInputMode {
        /// Input port byte 0–3.
        port: u8,
        /// Sensor type.
        sensor_type: SensorType,
        /// Sensor mode (with slope bits).
        sensor_mode: SensorMode,
    },
    /// 0x06 GETOUTPUTSTATE.
    GetOutputState {
        /// Output port byte 0–2.
        port: u8,
    },
    /// 0x07 GETINPUTVALUES.
    GetInputValues {
        /// Input port byte 0–3.
        port: u8,
    },
    /// 0x08 RESETINPUTSCALEDVALUE.
    ResetInputScaledValue {
        /// Input port byte 0–3.
        port: u8,
    },
    /// 0x09 MESSAGEWRITE: the encoder appends the NUL, so `message` is the text alone.
    MessageWrite {
        /// Mailbox 0–19 (BDK says 0–9).
        inbox: u8,
        /// Message text without the trailing NUL, 1..=58 bytes.
        message: Vec<u8>,
    },
    /// 0x0A RESETMOTORPOSITION.
    ResetMotorPosition {
        /// Output port byte 0–2 (0xFF is not accepted by the firmware).
        port: u8,
        /// `true` resets BlockTachoCount, `false` resets RotationCount.
        relative: bool,
    },
    /// 0x0B GETBATTERYLEVEL.
    GetBatteryLevel,
    /// 0x0C STOPSOUNDPLAYBACK.
    StopSoundPlayback,
    /// 0x0D KEEPALIVE: resets the sleep timer (even sent without reply).
    KeepAlive,
    /// 0x0E LSGETSTATUS.
    LsGetStatus {
        /// Input port byte 0–3.
        port: u8,
    },
    /// 0x0F LSWRITE: `tx[0]` is the I²C device address (0x02 for the ultrasonic sensor).
    LsWrite {
        /// Input port byte 0–3.
        port: u8,
        /// Bytes to transmit, at most 16 (checked by the encoder; the decoder keeps any
        /// length so that the brick can answer 0xED).
        tx: Vec<u8>,
        /// Bytes to receive, at most 16; 0 = write only.
        rx_len: u8,
    },
    /// 0x10 LSREAD.
    LsRead {
        /// Input port byte 0–3.
        port: u8,
    },
    /// 0x11 GETCURRENTPROGRAMNAME.
    GetCurrentProgramName,
    /// 0x12 GETBUTTONSTATE: listed by LEGO but not implemented (the firmware answers 0xBE).
    GetButtonState,
    /// 0x13 MESSAGEREAD.
    MessageRead {
        /// Remote mailbox 0–19 (read from).
        remote_inbox: u8,
        /// Local mailbox 0–9 (only echoed back).
        local_inbox: u8,
        /// Remove the message from the queue.
        remove: bool,
    },
    /// 0x21 UPDATERESETCOUNT: zero TachoCount and its target (stops a run-forever motor).
    UpdateResetCount {
        /// Output port byte 0–2.
        port: u8,
    },
    /// 0x88 GETFIRMWAREVERSION (system).
    GetFirmwareVersion,
    /// 0x9B GETDEVICEINFO (system).
    GetDeviceInfo,
    /// 0x94 READ IO MAP (system).
    ReadIoMap {
        /// Module ID, e.g. [`crate::iomap::OUTPUT`].
        module: u32,
        /// Byte offset in the module's IOMap.
        offset: u16,
        /// Bytes requested (the brick clamps to 55 on USB, 119 on BT).
        count: u16,
    },
    /// 0x95 WRITE IO MAP (system).
    WriteIoMap {
        /// Module ID.
        module: u32,
        /// Byte offset in the module's IOMap.
        offset: u16,
        /// Bytes to write, at most 54 for a 64-byte telegram.
        data: Vec<u8>,
    },
    /// 0x90 FIND FIRST MODULE (system).
    FindFirstModule {
        /// Pattern such as `"*.*"`, at most 19 bytes.
        pattern: Name,
    },
    /// 0x91 FIND NEXT MODULE (system).
    FindNextModule {
        /// Handle from the FIND FIRST reply.
        handle: u8,
    },
    /// 0x92 CLOSE MODULE HANDLE (system).
    CloseModuleHandle {
        /// Handle to close (the firmware ignores it).
        handle: u8,
    },
}

/// What [`Request::encode`] appended to the caller's buffer.
#[must_use]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Encoded {
    /// Bytes appended (the telegram, without any Bluetooth length prefix).
    pub len: usize,
    /// True when the brick will answer (type byte 0x00/0x01).
    pub expects_reply: bool,
}

/// A request that cannot be sent as it is: found before any byte goes out.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RequestError {
    /// SETOUTPUTSTATE power outside −100..=100.
    #[error("motor power must be -100..=100, got {power}")]
    PowerOutOfRange {
        /// The rejected power.
        power: i8,
    },
    /// SETOUTPUTSTATE turn ratio outside −100..=100.
    #[error("turn ratio must be -100..=100, got {turn_ratio}")]
    TurnRatioOutOfRange {
        /// The rejected turn ratio.
        turn_ratio: i8,
    },
    /// A file name or pattern longer than 19 bytes.
    #[error("name {name:?} is {len} bytes; the brick allows at most {max} (try a shorter name)")]
    NameTooLong {
        /// The name, lossily decoded.
        name: String,
        /// Its length in bytes.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// A name with a NUL byte inside, which would cut it short on the brick.
    #[error("name {name:?} contains a NUL byte")]
    NameContainsNul {
        /// The name, lossily decoded.
        name: String,
    },
    /// LSWRITE transmit length above 16.
    #[error("lswrite can send at most {max} bytes, got {len}")]
    LsTxTooLong {
        /// Bytes given.
        len: usize,
        /// The limit (16).
        max: usize,
    },
    /// LSWRITE receive length above 16.
    #[error("lswrite can receive at most {max} bytes, got rx length {len}")]
    LsRxTooLong {
        /// Receive length given.
        len: u8,
        /// The limit (16).
        max: usize,
    },
    /// MESSAGEWRITE text empty or longer than 58 bytes.
    #[error("message must be 1..={max} bytes (the NUL is added), got {len}")]
    MessageSize {
        /// Bytes given.
        len: usize,
        /// The limit (58).
        max: usize,
    },
    /// WRITE IO MAP data that does not fit a 64-byte telegram.
    #[error("write io map data is {len} bytes; at most {max} fit one 64-byte telegram (split the write)")]
    IoMapWriteTooLong {
        /// Bytes given.
        len: usize,
        /// The limit (54).
        max: usize,
    },
}

impl Request {
    /// The opcode byte.
    pub fn opcode(&self) -> u8 {
        match self {
            Request::StartProgram { .. } => op::START_PROGRAM,
            Request::StopProgram => op::STOP_PROGRAM,
            Request::PlaySoundFile { .. } => op::PLAY_SOUND_FILE,
            Request::PlayTone { .. } => op::PLAY_TONE,
            Request::SetOutputState { .. } => op::SET_OUTPUT_STATE,
            Request::SetInputMode { .. } => op::SET_INPUT_MODE,
            Request::GetOutputState { .. } => op::GET_OUTPUT_STATE,
            Request::GetInputValues { .. } => op::GET_INPUT_VALUES,
            Request::ResetInputScaledValue { .. } => op::RESET_INPUT_SCALED_VALUE,
            Request::MessageWrite { .. } => op::MESSAGE_WRITE,
            Request::ResetMotorPosition { .. } => op::RESET_MOTOR_POSITION,
            Request::GetBatteryLevel => op::GET_BATTERY_LEVEL,
            Request::StopSoundPlayback => op::STOP_SOUND_PLAYBACK,
            Request::KeepAlive => op::KEEP_ALIVE,
            Request::LsGetStatus { .. } => op::LS_GET_STATUS,
            Request::LsWrite { .. } => op::LS_WRITE,
            Request::LsRead { .. } => op::LS_READ,
            Request::GetCurrentProgramName => op::GET_CURRENT_PROGRAM_NAME,
            Request::GetButtonState => op::GET_BUTTON_STATE,
            Request::MessageRead { .. } => op::MESSAGE_READ,
            Request::UpdateResetCount { .. } => op::UPDATE_RESET_COUNT,
            Request::GetFirmwareVersion => op::GET_FIRMWARE_VERSION,
            Request::GetDeviceInfo => op::GET_DEVICE_INFO,
            Request::ReadIoMap { .. } => op::READ_IO_MAP,
            Request::WriteIoMap { .. } => op::WRITE_IO_MAP,
            Request::FindFirstModule { .. } => op::FIND_FIRST_MODULE,
            Request::FindNextModule { .. } => op::FIND_NEXT_MODULE,
            Request::CloseModuleHandle { .. } => op::CLOSE_MODULE_HANDLE,
        }
    }

    /// True for system commands (type byte 0x01/0x81).
    pub fn is_system(&self) -> bool {
        op::is_system(self.opcode())
    }

    /// The command's name as the reference spells it, e.g. `"SETOUTPUTSTATE"`.
    pub fn name(&self) -> &'static str {
        op::name(self.opcode()).unwrap_or("UNKNOWN")
    }

    /// The type byte for this request: 0x00/0x01 with a reply, 0x80/0x81 without.
    pub fn type_byte(&self, reply_required: bool) -> u8 {
        let base = if self.is_system() {
            op::SYSTEM
        } else {
            op::DIRECT
        };
        if reply_required {
            base
        } else {
            base | op::NO_REPLY_FLAG
        }
    }

    /// The exact length of a successful reply, or `None` for READ IO MAP, whose reply is
    /// 9 + n bytes with n ≤ the requested count (see [`Request::max_reply_len`]).
    pub fn reply_len(&self) -> Option<usize> {
        match self {
            Request::ReadIoMap { .. } => None,
            _ => Some(crate::sizes::success_len(self.opcode()).unwrap_or(3)),
        }
    }

    /// The longest reply this request can get (READ IO MAP: 9 + count).
    pub fn max_reply_len(&self) -> usize {
        match self {
            Request::ReadIoMap { count, .. } => 9 + usize::from(*count),
            _ => self.reply_len().unwrap_or(3),
        }
    }

    /// Checks the values that the protocol cannot carry or the firmware would reject for
    /// reasons other than the port.
    pub fn validate(&self) -> Result<(), RequestError> {
        match self {
            Request::StartProgram { name } | Request::PlaySoundFile { name, .. } => {
                check_name(name, MAX_FILE_NAME)
            }
            Request::FindFirstModule { pattern } => check_name(pattern, MAX_FILE_NAME),
            Request::SetOutputState { settings, .. } => check_output(settings),
            Request::MessageWrite { message, .. } => {
                if message.is_empty() || message.len() > MAX_MESSAGE {
                    return Err(RequestError::MessageSize {
                        len: message.len(),
                        max: MAX_MESSAGE,
                    });
                }
                Ok(())
            }
            Request::LsWrite { tx, rx_len, .. } => {
                if tx.len() > MAX_LS_DATA {
                    return Err(RequestError::LsTxTooLong {
                        len: tx.len(),
                        max: MAX_LS_DATA,
                    });
                }
                if usize::from(*rx_len) > MAX_LS_DATA {
                    return Err(RequestError::LsRxTooLong {
                        len: *rx_len,
                        max: MAX_LS_DATA,
                    });
                }
                Ok(())
            }
            Request::WriteIoMap { data, .. } => {
                if data.len() > MAX_IOMAP_WRITE {
                    return Err(RequestError::IoMapWriteTooLong {
                        len: data.len(),
                        max: MAX_IOMAP_WRITE,
                    });
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }

    /// Appends the telegram (type byte first, no length prefix) to `buf`.
    ///
    /// On error nothing is appended. `reply_required = false` sends it as 0x80/0x81: the brick
    /// then answers nothing, not even an error.
    pub fn encode(&self, reply_required: bool, buf: &mut Vec<u8>) -> Result<Encoded, RequestError> {
        self.validate()?;
        let start = buf.len();
        buf.push(self.type_byte(reply_required));
        buf.push(self.opcode());
        self.put_params(buf);
        Ok(Encoded {
            len: buf.len() - start,
            expects_reply: reply_required,
        })
    }

    /// The telegram as a new vector; see [`Request::encode`].
    pub fn to_bytes(&self, reply_required: bool) -> Result<Vec<u8>, RequestError> {
        let mut buf = Vec::with_capacity(24);
        let _ = self.encode(reply_required, &mut buf)?;
        Ok(buf)
    }

    /// Appends bytes 2… (the caller has validated).
    fn put_params(&self, buf: &mut Vec<u8>) {
        match self {
            Request::StartProgram { name } => name.put_field(20, buf),
            Request::PlaySoundFile { looping, name } => {
                buf.push(u8::from(*looping));
                name.put_field(20, buf);
            }
            Request::PlayTone {
                frequency_hz,
                duration_ms,
            } => {
                put_u16(buf, *frequency_hz);
                put_u16(buf, *duration_ms);
            }
            Request::SetOutputState { port, settings } => {
                buf.push(*port);
                settings.put(buf);
            }
            Request::SetInputMode {
                port,
                sensor_type,
                sensor_mode,
            } => {
                buf.extend_from_slice(&[*port, sensor_type.0, sensor_mode.0]);
            }
            Request::GetOutputState { port }
            | Request::GetInputValues { port }
            | Request::ResetInputScaledValue { port }
            | Request::LsGetStatus { port }
            | Request::LsRead { port }
            | Request::UpdateResetCount { port } => buf.push(*port),
            Request::MessageWrite { inbox, message } => {
                buf.push(*inbox);
                // validate() bounds the length to 58, so the size byte cannot overflow.
                buf.push((message.len() + 1) as u8);
                buf.extend_from_slice(message);
                buf.push(0);
            }
            Request::ResetMotorPosition { port, relative } => {
                buf.extend_from_slice(&[*port, u8::from(*relative)]);
            }
            Request::LsWrite { port, tx, rx_len } => {
                buf.extend_from_slice(&[*port, tx.len() as u8, *rx_len]);
                buf.extend_from_slice(tx);
            }
            Request::MessageRead {
                remote_inbox,
                local_inbox,
                remove,
            } => {
                buf.extend_from_slice(&[*remote_inbox, *local_inbox, u8::from(*remove)]);
            }
            Request::ReadIoMap {
                module,
                offset,
                count,
            } => {
                put_u32(buf, *module);
                put_u16(buf, *offset);
                put_u16(buf, *count);
            }
            Request::WriteIoMap {
                module,
                offset,
                data,
            } => {
                put_u32(buf, *module);
                put_u16(buf, *offset);
                put_u16(buf, data.len() as u16);
                buf.extend_from_slice(data);
            }
            Request::FindFirstModule { pattern } => pattern.put_field(20, buf),
            Request::FindNextModule { handle } | Request::CloseModuleHandle { handle } => {
                buf.push(*handle);
            }
            Request::StopProgram
            | Request::GetBatteryLevel
            | Request::StopSoundPlayback
            | Request::KeepAlive
            | Request::GetCurrentProgramName
            | Request::GetButtonState
            | Request::GetFirmwareVersion
            | Request::GetDeviceInfo => {}
        }
    }
}

/// The values SETOUTPUTSTATE cannot send: power or turn ratio outside −100..=100.
fn check_output(settings: &OutputSettings) -> Result<(), RequestError> {
    if !(-100..=100).contains(&settings.power) {
        return Err(RequestError::PowerOutOfRange {
            power: settings.power,
        });
    }
    if !(-100..=100).contains(&settings.turn_ratio) {
        return Err(RequestError::TurnRatioOutOfRange {
            turn_ratio: settings.turn_ratio,
        });
    }
    Ok(())
}

fn check_name(name: &Name, max: usize) -> Result<(), RequestError> {
    if name.as_bytes().contains(&0) {
        return Err(RequestError::NameContainsNul {
            name: name.to_string_lossy(),
        });
    }
    if name.len() > max {
        return Err(RequestError::NameTooLong {
            name: name.to_string_lossy(),
            len: name.len(),
            max,
        });
    }
    Ok(())
}

/// A request as the brick received it.
#[must_use]
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodedRequest {
    /// The command.
    pub request: Request,
    /// True for type 0x00/0x01: the brick must answer. False for 0x80/0x81: it must not,
    /// even on error.
    pub reply_required: bool,
}

/// A telegram the brick side cannot turn into a [`Request`].
///
/// [`RequestDecodeError::error_reply`] gives the answer a firmware-like brick sends (or `None`
/// when it stays silent).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RequestDecodeError {
    /// No bytes at all.
    #[error("empty telegram")]
    Empty,
    /// Fewer than 2 bytes: no opcode.
    #[error("telegram of {len} byte(s) is too short for a type and an opcode")]
    TooShort {
        /// Bytes received.
        len: usize,
    },
    /// Type byte is not a command (0x02 reply or an unknown type): the firmware ignores it.
    #[error("type byte 0x{type_byte:02X} is not a command (expected 0x00, 0x01, 0x80 or 0x81)")]
    NotARequest {
        /// The type byte received.
        type_byte: u8,
    },
    /// An opcode this crate does not know for that command type (answer 0xBE).
    #[error("unknown {} opcode 0x{opcode:02X}", if *system { "system" } else { "direct" })]
    UnknownOpcode {
        /// The opcode byte.
        opcode: u8,
        /// True when it came as a system command (0x01/0x81).
        system: bool,
        /// True when the sender asked for a reply.
        reply_required: bool,
    },
    /// The telegram length does not match the opcode's layout.
    #[error("{} (0x{opcode:02X}) must be {expected} bytes, got {got}", op::name(*opcode).unwrap_or("command"))]
    WrongLength {
        /// The opcode byte.
        opcode: u8,
        /// Length the layout requires.
        expected: usize,
        /// Length received.
        got: usize,
        /// True when the sender asked for a reply.
        reply_required: bool,
    },
    /// A field the request type cannot represent (MESSAGEWRITE size 0, above 59, or without
    /// its trailing NUL); the firmware answers 0xC0.
    #[error("{} (0x{opcode:02X}): {reason}", op::name(*opcode).unwrap_or("command"))]
    IllegalValue {
        /// The opcode byte.
        opcode: u8,
        /// What is wrong.
        reason: &'static str,
        /// True when the sender asked for a reply.
        reply_required: bool,
    },
}

impl RequestDecodeError {
    /// The status a firmware-like brick answers with, or `None` when it stays silent
    /// (empty, too short, not a command). Our choice where the firmware is silent about
    /// lengths: a wrong length is answered 0xBF (insane packet).
    pub fn status(&self) -> Option<Status> {
        match self {
            RequestDecodeError::UnknownOpcode { .. } => Some(Status::UNKNOWN_COMMAND),
            RequestDecodeError::WrongLength { .. } => Some(Status::INSANE_PACKET),
            RequestDecodeError::IllegalValue { .. } => Some(Status::OUT_OF_RANGE),
            _ => None,
        }
    }

    /// The reply bytes a firmware-like brick sends for this telegram, or `None` when it must
    /// not answer (no status, or the sender used 0x80/0x81). Sizes follow
    /// [`crate::sizes::error_reply`].
    pub fn error_reply(&self) -> Option<Vec<u8>> {
        let (opcode, reply_required) = match self {
            RequestDecodeError::UnknownOpcode {
                opcode,
                reply_required,
                ..
            }
            | RequestDecodeError::WrongLength {
                opcode,
                reply_required,
                ..
            }
            | RequestDecodeError::IllegalValue {
                opcode,
                reply_required,
                ..
            } => (*opcode, *reply_required),
            _ => return None,
        };
        if !reply_required {
            return None;
        }
        let status = self.status()?;
        if matches!(self, RequestDecodeError::UnknownOpcode { .. }) {
            // The firmware's default case: status only, no payload.
            return Some(vec![op::REPLY, opcode, status.0]);
        }
        Some(crate::sizes::error_reply(opcode, status, 0))
    }
}

/// Decodes one telegram (type byte first, no length prefix) as the brick receives it.
pub fn decode_request(bytes: &[u8]) -> Result<DecodedRequest, RequestDecodeError> {
    let (&type_byte, rest) = bytes.split_first().ok_or(RequestDecodeError::Empty)?;
    let &opcode = rest
        .first()
        .ok_or(RequestDecodeError::TooShort { len: bytes.len() })?;
    let system = match type_byte {
        op::DIRECT | op::DIRECT_NO_REPLY => false,
        op::SYSTEM | op::SYSTEM_NO_REPLY => true,
        _ => return Err(RequestDecodeError::NotARequest { type_byte }),
    };
    let reply_required = type_byte & op::NO_REPLY_FLAG == 0;
    let unknown = RequestDecodeError::UnknownOpcode {
        opcode,
        system,
        reply_required,
    };
    if op::is_system(opcode) != system || op::name(opcode).is_none() {
        return Err(unknown);
    }
    let expected = request_len(opcode, bytes);
    let wrong_length = RequestDecodeError::WrongLength {
        opcode,
        expected,
        got: bytes.len(),
        reply_required,
    };
    if bytes.len() != expected {
        return Err(wrong_length);
    }
    let mut r = Reader::at(bytes, 2);
    // Unreachable after the length check, but a typed error beats a panic.
    let request = parse_params(opcode, &mut r, reply_required)?.ok_or(wrong_length)?;
    Ok(DecodedRequest {
        request,
        reply_required,
    })
}

/// The length the telegram must have for its opcode. Variable-length commands take their
/// length from their own size byte(s); a missing size byte gives the minimum length.
fn request_len(opcode: u8, bytes: &[u8]) -> usize {
    let at = |i: usize| bytes.get(i).copied().map(usize::from);
    match opcode {
        op::START_PROGRAM | op::FIND_FIRST_MODULE => 22,
        op::PLAY_SOUND_FILE => 23,
        op::PLAY_TONE => 6,
        op::SET_OUTPUT_STATE => 12,
        op::SET_INPUT_MODE => 5,
        op::GET_OUTPUT_STATE
        | op::GET_INPUT_VALUES
        | op::RESET_INPUT_SCALED_VALUE
        | op::LS_GET_STATUS
        | op::LS_READ
        | op::UPDATE_RESET_COUNT
        | op::FIND_NEXT_MODULE
        | op::CLOSE_MODULE_HANDLE => 3,
        op::MESSAGE_WRITE => 4 + at(3).unwrap_or(0),
        op::RESET_MOTOR_POSITION => 4,
        op::LS_WRITE => 5 + at(3).unwrap_or(0),
        op::MESSAGE_READ => 5,
        op::READ_IO_MAP => 10,
        op::WRITE_IO_MAP => 10 + at(8).unwrap_or(0) + (at(9).unwrap_or(0) << 8),
        _ => 2,
    }
}

fn parse_params(
    opcode: u8,
    r: &mut Reader<'_>,
    reply_required: bool,
) -> Result<Option<Request>, RequestDecodeError> {
    let name20 = |r: &mut Reader<'_>| r.take(20).map(Name::from_field);
    let req = match opcode {
        op::START_PROGRAM => name20(r).map(|name| Request::StartProgram { name }),
        op::STOP_PROGRAM => Some(Request::StopProgram),
        op::PLAY_SOUND_FILE => (|| {
            let looping = r.bool()?;
            Some(Request::PlaySoundFile {
                looping,
                name: name20(r)?,
            })
        })(),
        op::PLAY_TONE => (|| {
            Some(Request::PlayTone {
                frequency_hz: r.u16()?,
                duration_ms: r.u16()?,
            })
        })(),
        op::SET_OUTPUT_STATE => (|| {
            Some(Request::SetOutputState {
                port: r.u8()?,
                settings: OutputSettings::read(r)?,
            })
        })(),
        op::SET_INPUT_MODE => (|| {
            Some(Request::SetInputMode {
                port: r.u8()?,
                sensor_type: SensorType(r.u8()?),
                sensor_mode: SensorMode(r.u8()?),
            })
        })(),
        op::GET_OUTPUT_STATE => r.u8().map(|port| Request::GetOutputState { port }),
        op::GET_INPUT_VALUES => r.u8().map(|port| Request::GetInputValues { port }),
        op::RESET_INPUT_SCALED_VALUE => r.u8().map(|port| Request::ResetInputScaledValue { port }),
        op::MESSAGE_WRITE => return parse_message_write(r, reply_required),
        op::RESET_MOTOR_POSITION => (|| {
            Some(Request::ResetMotorPosition {
                port: r.u8()?,
                relative: r.bool()?,
            })
        })(),
        op::GET_BATTERY_LEVEL => Some(Request::GetBatteryLevel),
        op::STOP_SOUND_PLAYBACK => Some(Request::StopSoundPlayback),
        op::KEEP_ALIVE => Some(Request::KeepAlive),
        op::LS_GET_STATUS => r.u8().map(|port| Request::LsGetStatus { port }),
        op::LS_WRITE => (|| {
            let port = r.u8()?;
            let n = r.u8()?;
            let rx_len = r.u8()?;
            Some(Request::LsWrite {
                port,
                tx: r.take(usize::from(n))?.to_vec(),
                rx_len,
            })
        })(),
        op::LS_READ => r.u8().map(|port| Request::LsRead { port }),
        op::GET_CURRENT_PROGRAM_NAME => Some(Request::GetCurrentProgramName),
        op::GET_BUTTON_STATE => Some(Request::GetButtonState),
        op::MESSAGE_READ => (|| {
            Some(Request::MessageRead {
                remote_inbox: r.u8()?,
                local_inbox: r.u8()?,
                remove: r.bool()?,
            })
        })(),
        op::UPDATE_RESET_COUNT => r.u8().map(|port| Request::UpdateResetCount { port }),
        op::GET_FIRMWARE_VERSION => Some(Request::GetFirmwareVersion),
        op::GET_DEVICE_INFO => Some(Request::GetDeviceInfo),
        op::READ_IO_MAP => (|| {
            Some(Request::ReadIoMap {
                module: r.u32()?,
                offset: r.u16()?,
                count: r.u16()?,
            })
        })(),
        op::WRITE_IO_MAP => (|| {
            let module = r.u32()?;
            let offset = r.u16()?;
            let n = r.u16()?;
            Some(Request::WriteIoMap {
                module,
                offset,
                data: r.take(usize::from(n))?.to_vec(),
            })
        })(),
        op::FIND_FIRST_MODULE => name20(r).map(|pattern| Request::FindFirstModule { pattern }),
        op::FIND_NEXT_MODULE => r.u8().map(|handle| Request::FindNextModule { handle }),
        op::CLOSE_MODULE_HANDLE => r.u8().map(|handle| Request::CloseModuleHandle { handle }),
        _ => None,
    };
    Ok(req)
}

fn parse_message_write(
    r: &mut Reader<'_>,
    reply_required: bool,
) -> Result<Option<Request>, RequestDecodeError> {
    let illegal = |reason| RequestDecodeError::IllegalValue {
        opcode: op::MESSAGE_WRITE,
        reason,
        reply_required,
    };
    let (Some(inbox), Some(size)) = (r.u8(), r.u8()) else {
        return Ok(None);
    };
    if size == 0 {
        return Err(illegal("message size 0 (it must count the trailing NUL)"));
    }
    if usize::from(size) > MAX_MESSAGE + 1 {
        return Err(illegal("message size above 59"));
    }
    let Some(data) = r.take(usize::from(size)) else {
        return Ok(None);
    };
    match data.split_last() {
        Some((0, text)) => Ok(Some(Request::MessageWrite {
            inbox,
            message: text.to_vec(),
        })),
        _ => Err(illegal("message does not end with a NUL byte")),
    }
}
