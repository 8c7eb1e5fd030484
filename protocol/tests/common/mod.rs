#![allow(clippy::unwrap_used)]
//! Shared proptest strategies: valid requests (what a host may send) and matching replies.
#![allow(dead_code)]

use nxt_protocol::*;
use proptest::collection::vec;
use proptest::prelude::*;

/// A name a host may send in a 20-byte field: up to 19 bytes, no NUL.
pub fn name(max: usize) -> impl Strategy<Value = Name> {
    vec(1u8..=255, 0..=max).prop_map(Name)
}

/// Every request type, with values the host encoder accepts.
pub fn request() -> impl Strategy<Value = Request> {
    let port = any::<u8>();
    prop_oneof![
        name(19).prop_map(|name| Request::StartProgram { name }),
        Just(Request::StopProgram),
        (any::<bool>(), name(19))
            .prop_map(|(looping, name)| Request::PlaySoundFile { looping, name }),
        (any::<u16>(), any::<u16>()).prop_map(|(frequency_hz, duration_ms)| Request::PlayTone {
            frequency_hz,
            duration_ms
        }),
        (
            port,
            -100i8..=100,
            any::<u8>(),
            any::<u8>(),
            -100i8..=100,
            any::<u8>(),
            any::<u32>()
        )
            .prop_map(
                |(port, power, mode, regulation, turn_ratio, run_state, tacho_limit)| {
                    Request::SetOutputState {
                        port,
                        settings: OutputSettings {
                            power,
                            mode: OutputMode(mode),
                            regulation: RegulationMode(regulation),
                            turn_ratio,
                            run_state: RunState(run_state),
                            tacho_limit,
                        },
                    }
                }
            ),
        (port, any::<u8>(), any::<u8>()).prop_map(|(port, t, m)| Request::SetInputMode {
            port,
            sensor_type: SensorType(t),
            sensor_mode: SensorMode(m),
        }),
        port.prop_map(|port| Request::GetOutputState { port }),
        port.prop_map(|port| Request::GetInputValues { port }),
        port.prop_map(|port| Request::ResetInputScaledValue { port }),
        (any::<u8>(), vec(any::<u8>(), 1..=58))
            .prop_map(|(inbox, message)| Request::MessageWrite { inbox, message }),
        (port, any::<bool>())
            .prop_map(|(port, relative)| Request::ResetMotorPosition { port, relative }),
        Just(Request::GetBatteryLevel),
        Just(Request::StopSoundPlayback),
        Just(Request::KeepAlive),
        port.prop_map(|port| Request::LsGetStatus { port }),
        (port, vec(any::<u8>(), 0..=16), 0u8..=16)
            .prop_map(|(port, tx, rx_len)| Request::LsWrite { port, tx, rx_len }),
        port.prop_map(|port| Request::LsRead { port }),
        Just(Request::GetCurrentProgramName),
        Just(Request::GetButtonState),
        (any::<u8>(), any::<u8>(), any::<bool>()).prop_map(
            |(remote_inbox, local_inbox, remove)| {
                Request::MessageRead {
                    remote_inbox,
                    local_inbox,
                    remove,
                }
            }
        ),
        port.prop_map(|port| Request::UpdateResetCount { port }),
        Just(Request::GetFirmwareVersion),
        Just(Request::GetDeviceInfo),
        (any::<u32>(), any::<u16>(), any::<u16>()).prop_map(|(module, offset, count)| {
            Request::ReadIoMap {
                module,
                offset,
                count,
            }
        }),
        (any::<u32>(), any::<u16>(), vec(any::<u8>(), 0..=54)).prop_map(
            |(module, offset, data)| Request::WriteIoMap {
                module,
                offset,
                data
            }
        ),
        name(19).prop_map(|pattern| Request::FindFirstModule { pattern }),
        any::<u8>().prop_map(|handle| Request::FindNextModule { handle }),
        any::<u8>().prop_map(|handle| Request::CloseModuleHandle { handle }),
    ]
}

/// A request whose successful reply is status-only.
fn status_only_request() -> impl Strategy<Value = Request> {
    request().prop_filter("status-only", |r| r.reply_len() == Some(3))
}

/// Every reply type, paired with a request it answers.
pub fn request_and_reply() -> impl Strategy<Value = (Request, Reply)> {
    let port = any::<u8>();
    prop_oneof![
        status_only_request().prop_map(|r| (r, Reply::Ok)),
        (
            port,
            any::<i8>(),
            any::<u8>(),
            any::<u8>(),
            any::<i8>(),
            any::<u8>(),
            any::<u32>(),
            any::<[i32; 3]>()
        )
            .prop_map(
                |(port, power, mode, reg, turn_ratio, rs, tacho_limit, [t, b, r])| (
                    Request::GetOutputState { port },
                    Reply::OutputState {
                        port,
                        settings: OutputSettings {
                            power,
                            mode: OutputMode(mode),
                            regulation: RegulationMode(reg),
                            turn_ratio,
                            run_state: RunState(rs),
                            tacho_limit,
                        },
                        tacho_count: t,
                        block_tacho_count: b,
                        rotation_count: r,
                    }
                )
            ),
        (
            port,
            any::<[bool; 2]>(),
            any::<[u8; 2]>(),
            any::<[u16; 2]>(),
            any::<[i16; 2]>()
        )
            .prop_map(
                |(
                    port,
                    [valid, calibrated],
                    [t, m],
                    [raw, normalized],
                    [scaled, calibrated_value],
                )| (
                    Request::GetInputValues { port },
                    Reply::InputValues {
                        port,
                        valid,
                        calibrated,
                        sensor_type: SensorType(t),
                        sensor_mode: SensorMode(m),
                        raw,
                        normalized,
                        scaled,
                        calibrated_value,
                    }
                )
            ),
        any::<u16>().prop_map(|mv| (Request::GetBatteryLevel, Reply::Battery { mv })),
        any::<u32>().prop_map(|sleep_ms| (Request::KeepAlive, Reply::KeepAlive { sleep_ms })),
        (port, any::<u8>()).prop_map(|(port, bytes_ready)| (
            Request::LsGetStatus { port },
            Reply::LsStatus { bytes_ready }
        )),
        (port, vec(any::<u8>(), 0..=16))
            .prop_map(|(port, data)| (Request::LsRead { port }, Reply::LsRead { data })),
        name(19).prop_map(|name| (Request::GetCurrentProgramName, Reply::ProgramName { name })),
        (
            any::<u8>(),
            any::<u8>(),
            any::<bool>(),
            vec(any::<u8>(), 0..=59)
        )
            .prop_map(|(remote_inbox, local_inbox, remove, data)| (
                Request::MessageRead {
                    remote_inbox,
                    local_inbox,
                    remove
                },
                Reply::MessageRead { local_inbox, data }
            )),
        any::<[u8; 4]>().prop_map(|[a, b, c, d]| (
            Request::GetFirmwareVersion,
            Reply::FirmwareVersion {
                protocol: Version { major: a, minor: b },
                firmware: Version { major: c, minor: d },
            }
        )),
        (name(15), any::<[u8; 6]>(), any::<[u8; 4]>(), any::<u32>()).prop_map(
            |(name, bt_address, link_quality, free_flash)| (
                Request::GetDeviceInfo,
                Reply::DeviceInfo {
                    name,
                    bt_address,
                    link_quality,
                    free_flash
                }
            )
        ),
        (
            any::<u32>(),
            any::<u16>(),
            vec(any::<u8>(), 0..=119),
            0u16..=200
        )
            .prop_map(|(module, offset, data, extra)| (
                Request::ReadIoMap {
                    module,
                    offset,
                    count: data.len() as u16 + extra
                },
                Reply::IoMapRead { module, data }
            )),
        (
            any::<u32>(),
            any::<u16>(),
            vec(any::<u8>(), 0..=54),
            any::<u16>()
        )
            .prop_map(|(module, offset, data, written)| (
                Request::WriteIoMap {
                    module,
                    offset,
                    data
                },
                Reply::IoMapWrite { module, written }
            )),
        (
            any::<bool>(),
            any::<u8>(),
            name(19),
            any::<u32>(),
            any::<u32>(),
            any::<u16>()
        )
            .prop_map(
                |(first, handle, name, module_id, module_size, iomap_size)| (
                    if first {
                        Request::FindFirstModule {
                            pattern: "*.*".into(),
                        }
                    } else {
                        Request::FindNextModule { handle }
                    },
                    Reply::ModuleFound {
                        handle,
                        name,
                        module_id,
                        module_size,
                        iomap_size
                    }
                )
            ),
        any::<u8>().prop_map(|handle| (
            Request::CloseModuleHandle { handle },
            Reply::HandleClosed { handle }
        )),
    ]
}
