//! The few telegrams the Brick API sends, built and decoded with `nxt_protocol`, plus the
//! outcome types the brick's policy branches on (LSREAD data / pending / failed). Keeps the
//! policy code in `mod.rs` free of byte handling.

use nxt_protocol::{
    decode_reply, ultrasonic, OutputMode, OutputSettings, RegulationMode, Reply, Request, RunState,
    SensorMode, SensorType, Status,
};

use ultrasonic::{command, reg};

pub use nxt_protocol::{ReplyError, RequestError};

use super::plan::Module;
use super::{BrickError, DeviceInfo, FirmwareVersion};

/// SWITCH (touch) sensor type.
pub(super) const SENSOR_SWITCH: SensorType = SensorType::SWITCH;
/// LOWSPEED_9V (ultrasonic) sensor type.
pub(super) const SENSOR_LOWSPEED_9V: SensorType = SensorType::LOWSPEED_9V;
/// BOOLEAN sensor mode.
pub(super) const MODE_BOOLEAN: SensorMode = SensorMode::BOOLEANMODE;
/// RAW sensor mode.
pub(super) const MODE_RAW: SensorMode = SensorMode::RAWMODE;
/// Output mode 0: coast.
pub(super) const MODE_COAST: OutputMode = OutputMode(0);
/// MOTORON | BRAKE: power with braking in the PWM off-phase (NXC's OnFwd).
pub(super) const MODE_ON_BRAKE: OutputMode = OutputMode(0x03);
/// Run state IDLE.
pub(super) const RUN_IDLE: RunState = RunState::IDLE;
/// Run state RUNNING.
pub(super) const RUN_RUNNING: RunState = RunState::RUNNING;
/// LSWRITE payload: read measurement byte 0 (`[0x02, 0x42]`).
pub(super) const SONAR_READ_DISTANCE: [u8; 2] = [ultrasonic::ADDRESS, reg::MEASUREMENT_0];
/// LSWRITE payload: continuous measurement (`[0x02, 0x41, 0x02]`).
pub(super) const SONAR_SET_CONTINUOUS: [u8; 3] =
    [ultrasonic::ADDRESS, reg::COMMAND, command::CONTINUOUS];

fn bytes(req: Request, reply: bool) -> Result<Vec<u8>, RequestError> {
    req.to_bytes(reply)
}

/// A read (GETOUTPUTSTATE, GETINPUTVALUES, LSREAD, LSGETSTATUS): `req`, asking for its reply.
pub(super) fn query(req: Request) -> Result<Vec<u8>, RequestError> {
    bytes(req, true)
}

/// SETOUTPUTSTATE, unregulated, turn ratio 0.
pub(super) fn set_output_state(
    port: u8,
    power: i8,
    mode: OutputMode,
    run_state: RunState,
    tacho_limit: u32,
    reply: bool,
) -> Result<Vec<u8>, RequestError> {
    bytes(
        Request::SetOutputState {
            port,
            settings: OutputSettings {
                power,
                mode,
                regulation: RegulationMode::IDLE,
                turn_ratio: 0,
                run_state,
                tacho_limit,
            },
        },
        reply,
    )
}

/// SETINPUTMODE.
pub(super) fn set_input_mode(
    port: u8,
    sensor_type: SensorType,
    sensor_mode: SensorMode,
    reply: bool,
) -> Result<Vec<u8>, RequestError> {
    bytes(
        Request::SetInputMode {
            port,
            sensor_type,
            sensor_mode,
        },
        reply,
    )
}

/// UPDATERESETCOUNT (0x21).
pub(super) fn update_reset_count(port: u8, reply: bool) -> Result<Vec<u8>, RequestError> {
    bytes(Request::UpdateResetCount { port }, reply)
}

/// LSWRITE.
pub(super) fn ls_write(
    port: u8,
    tx: &[u8],
    rx_len: u8,
    reply: bool,
) -> Result<Vec<u8>, RequestError> {
    bytes(
        Request::LsWrite {
            port,
            tx: tx.to_vec(),
            rx_len,
        },
        reply,
    )
}

/// READ IO MAP of the Output or Input module.
pub(super) fn read_io_map(
    module: Module,
    offset: u16,
    count: u16,
) -> Result<Vec<u8>, RequestError> {
    let module = match module {
        Module::Output => super::plan::OUTPUT_MODULE,
        Module::Input => super::plan::INPUT_MODULE,
    };
    bytes(
        Request::ReadIoMap {
            module,
            offset,
            count,
        },
        true,
    )
}

/// KEEPALIVE.
pub(super) fn keep_alive(reply: bool) -> Vec<u8> {
    // KEEPALIVE has no fields; encoding cannot fail.
    bytes(Request::KeepAlive, reply).unwrap_or_else(|_| vec![if reply { 0x00 } else { 0x80 }, 0x0D])
}

/// GETBATTERYLEVEL.
pub(super) fn get_battery_level() -> Vec<u8> {
    bytes(Request::GetBatteryLevel, true).unwrap_or_else(|_| vec![0x00, 0x0B])
}

/// PLAYTONE.
pub(super) fn play_tone(frequency_hz: u16, duration_ms: u16, reply: bool) -> Vec<u8> {
    let req = Request::PlayTone {
        frequency_hz,
        duration_ms,
    };
    bytes(req, reply).unwrap_or_default()
}

/// GETFIRMWAREVERSION.
pub(super) fn get_firmware_version() -> Vec<u8> {
    bytes(Request::GetFirmwareVersion, true).unwrap_or_else(|_| vec![0x01, 0x88])
}

/// GETDEVICEINFO.
pub(super) fn get_device_info() -> Vec<u8> {
    bytes(Request::GetDeviceInfo, true).unwrap_or_else(|_| vec![0x01, 0x9B])
}

/// Decode `reply` as the answer to `telegram` (which we built, so it decodes).
fn decode(op: &'static str, telegram_req: &Request, reply: &[u8]) -> Result<Reply, BrickError> {
    decode_reply(telegram_req, reply).map_err(|e| match e {
        ReplyError::Brick { status } => BrickError::Status { op, status },
        source => BrickError::Protocol { op, source },
    })
}

/// A status-only reply to `telegram` (which we built): Ok, the brick's status, or what was
/// malformed (checked with the request's exact reply layout).
pub(super) fn check_status(
    op: &'static str,
    telegram: &[u8],
    reply: &[u8],
) -> Result<(), BrickError> {
    let req = nxt_protocol::decode_request(telegram)
        .map_err(|e| BrickError::UnexpectedReply {
            op,
            got: format!("our own request did not decode: {e}"),
        })?
        .request;
    match decode(op, &req, reply)? {
        Reply::Ok => Ok(()),
        other => Err(unexpected(op, other)),
    }
}

/// The TachoCount of a GETOUTPUTSTATE reply (the one counter the run reads).
pub(super) fn decode_tacho_count(reply: &[u8]) -> Result<i32, BrickError> {
    let port = reply.get(3).copied().unwrap_or(0);
    match decode("get output state", &Request::GetOutputState { port }, reply)? {
        Reply::OutputState { tacho_count, .. } => Ok(tacho_count),
        other => Err(unexpected("get output state", other)),
    }
}

/// The scaled value of a GETINPUTVALUES reply (1 = pressed in BOOLEAN mode).
pub(super) fn decode_scaled_value(reply: &[u8]) -> Result<i16, BrickError> {
    let port = reply.get(3).copied().unwrap_or(0);
    match decode("get input values", &Request::GetInputValues { port }, reply)? {
        Reply::InputValues { scaled, .. } => Ok(scaled),
        other => Err(unexpected("get input values", other)),
    }
}

/// Decode a READ IO MAP reply into its data bytes.
pub(super) fn decode_io_map(reply: &[u8]) -> Result<Vec<u8>, BrickError> {
    // The request only matters for the count bound; ask with the maximum.
    let req = Request::ReadIoMap {
        module: u32::from_le_bytes([
            reply.get(3).copied().unwrap_or(0),
            reply.get(4).copied().unwrap_or(0),
            reply.get(5).copied().unwrap_or(0),
            reply.get(6).copied().unwrap_or(0),
        ]),
        offset: 0,
        count: u16::MAX,
    };
    match decode("read io map", &req, reply)? {
        Reply::IoMapRead { data, .. } => Ok(data),
        other => Err(unexpected("read io map", other)),
    }
}

/// What an I²C (lowspeed) query found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Lowspeed<T> {
    /// Status 0: LSREAD's bytes that were ready (possibly none), or LSGETSTATUS's count of
    /// bytes ready.
    Done(T),
    /// 0x20: the transfer is still running.
    Pending,
    /// 0xDD (bus error) / 0xE0 (not ready) or another status: restart the transaction.
    Failed(Status),
}

/// Decode a lowspeed reply: its status sorted as [`Lowspeed`], its content by `pick` (which
/// hands back a reply of another kind).
fn decode_lowspeed<T>(
    op: &'static str,
    req: &Request,
    reply: &[u8],
    pick: fn(Reply) -> Result<T, Reply>,
) -> Result<Lowspeed<T>, BrickError> {
    match decode(op, req, reply) {
        Ok(r) => pick(r)
            .map(Lowspeed::Done)
            .map_err(|other| unexpected(op, other)),
        Err(BrickError::Status { status, .. }) if status == Status::PENDING_COMMUNICATION => {
            Ok(Lowspeed::Pending)
        }
        Err(BrickError::Status { status, .. }) => Ok(Lowspeed::Failed(status)),
        Err(e) => Err(e),
    }
}

/// Decode an LSREAD reply.
pub(super) fn decode_ls_read(reply: &[u8]) -> Result<Lowspeed<Vec<u8>>, BrickError> {
    decode_lowspeed(
        "sonar lsread",
        &Request::LsRead { port: 0 },
        reply,
        |r| match r {
            Reply::LsRead { data } => Ok(data),
            other => Err(other),
        },
    )
}

/// Decode an LSGETSTATUS reply: the bytes ready.
pub(super) fn decode_ls_status(reply: &[u8]) -> Result<Lowspeed<u8>, BrickError> {
    let req = Request::LsGetStatus { port: 0 };
    decode_lowspeed("sonar lsgetstatus", &req, reply, |r| match r {
        Reply::LsStatus { bytes_ready } => Ok(bytes_ready),
        other => Err(other),
    })
}

/// Decode a GETBATTERYLEVEL reply.
pub(super) fn decode_battery(reply: &[u8]) -> Result<u16, BrickError> {
    match decode("battery", &Request::GetBatteryLevel, reply)? {
        Reply::Battery { mv } => Ok(mv),
        other => Err(unexpected("battery", other)),
    }
}

/// Decode a KEEPALIVE reply: the sleep timeout in ms.
pub(super) fn decode_keep_alive(reply: &[u8]) -> Result<u32, BrickError> {
    match decode("keep alive", &Request::KeepAlive, reply)? {
        Reply::KeepAlive { sleep_ms } => Ok(sleep_ms),
        other => Err(unexpected("keep alive", other)),
    }
}

/// Decode a GETFIRMWAREVERSION reply.
pub(super) fn decode_firmware(reply: &[u8]) -> Result<FirmwareVersion, BrickError> {
    match decode("firmware version", &Request::GetFirmwareVersion, reply)? {
        Reply::FirmwareVersion { protocol, firmware } => Ok(FirmwareVersion {
            protocol: (protocol.major, protocol.minor),
            firmware: (firmware.major, firmware.minor),
        }),
        other => Err(unexpected("firmware version", other)),
    }
}

/// Decode a GETDEVICEINFO reply.
pub(super) fn decode_device_info(reply: &[u8]) -> Result<DeviceInfo, BrickError> {
    match decode("device info", &Request::GetDeviceInfo, reply)? {
        Reply::DeviceInfo {
            name,
            bt_address,
            free_flash,
            ..
        } => Ok(DeviceInfo {
            name: name.to_string(),
            bt_address: bt_address
                .iter()
                .map(|b| format!("{b:02X}"))
                .collect::<Vec<_>>()
                .join(":"),
            free_flash,
        }),
        other => Err(unexpected("device info", other)),
    }
}

fn unexpected(op: &'static str, reply: Reply) -> BrickError {
    // decode_reply picks the variant from the request's opcode, so this is a protocol bug.
    BrickError::UnexpectedReply {
        op,
        got: format!("{reply:?}"),
    }
}
