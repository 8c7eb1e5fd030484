//! Byte-exact tests against every test vector in the protocol reference: Part I §2 (direct
//! commands, from nxt-python's tests), the system-command rows, §1's Bluetooth example,
//! §5's ultrasonic sequence, Part II §1's WRITE IO MAP example and §2.5's READ IO MAP
//! recipes. Requests are checked both ways (host encode and brick decode), replies both ways
//! (brick encode and host decode), and every status code is decoded as a brick error.

use crate::enums::*;
use crate::framing::{framed, Reassembler};
use crate::iomap;
use crate::reply::*;
use crate::request::*;
use crate::status::Status;
use crate::ultrasonic;
use crate::{Name, OutputSettings};

/// Hex string (spaces ignored) to bytes.
fn h(s: &str) -> Vec<u8> {
    let digits: Vec<u8> = s.bytes().filter(|b| !b.is_ascii_whitespace()).collect();
    assert!(digits.len().is_multiple_of(2), "odd hex string {s:?}");
    digits
        .chunks(2)
        .map(|p| u8::from_str_radix(std::str::from_utf8(p).unwrap(), 16).unwrap())
        .collect()
}

/// Host encode gives `wire`, and the brick decodes `wire` back to the same request.
fn check_request(req: &Request, reply_required: bool, wire: &str) {
    let bytes = h(wire);
    let mut buf = vec![0xAA]; // encode appends: existing bytes stay
    let enc = req.encode(reply_required, &mut buf).unwrap();
    assert_eq!(&buf[1..], &bytes[..], "encode {req:?}");
    assert_eq!(
        enc,
        Encoded {
            len: bytes.len(),
            expects_reply: reply_required
        }
    );
    assert_eq!(req.to_bytes(reply_required).unwrap(), bytes);
    let dec = decode_request(&bytes).unwrap();
    assert_eq!(
        dec,
        DecodedRequest {
            request: req.clone(),
            reply_required
        },
        "decode {wire}"
    );
}

/// The host decodes `wire` as `reply` to `req`, and the brick encodes `reply` to `wire`.
fn check_reply(req: &Request, wire: &str, reply: &Reply) {
    let bytes = h(wire);
    assert_eq!(
        decode_reply(req, &bytes).as_ref(),
        Ok(reply),
        "decode {wire}"
    );
    assert_eq!(
        reply.to_bytes(req.opcode(), Status::SUCCESS).unwrap(),
        bytes,
        "encode {reply:?}"
    );
    if let Some(len) = req.reply_len() {
        assert_eq!(len, bytes.len());
    }
}

/// One settings block for SETOUTPUTSTATE and the GETOUTPUTSTATE reply, so that both vectors
/// show the same nine bytes: `9C 01 00 FB 20 01 02 03 04`.
const FULL_REVERSE: OutputSettings = OutputSettings {
    power: -100,
    mode: OutputMode::MOTORON,
    regulation: RegulationMode::IDLE,
    turn_ratio: -5,
    run_state: RunState::RUNNING,
    tacho_limit: 0x0403_0201,
};

#[test]
fn part1_play_tone_set_output_set_input() {
    check_request(
        &Request::PlayTone {
            frequency_hz: 440,
            duration_ms: 1000,
        },
        false,
        "80 03 B8 01 E8 03",
    );
    check_request(
        &Request::SetOutputState {
            port: OutputPort::B.into(),
            settings: FULL_REVERSE,
        },
        false,
        "80 04 01 9C 01 00 FB 20 01 02 03 04",
    );
    check_request(
        &Request::SetInputMode {
            port: InputPort::S3.into(),
            sensor_type: SensorType::SWITCH,
            sensor_mode: SensorMode::BOOLEANMODE,
        },
        false,
        "80 05 02 01 20",
    );
    // nxt-python's Motor.run(75) quirk (ON with SPEED regulation).
    check_request(
        &Request::SetOutputState {
            port: 0,
            settings: OutputSettings {
                power: 75,
                mode: OutputMode::MOTORON,
                regulation: RegulationMode::MOTOR_SPEED,
                turn_ratio: 0,
                run_state: RunState::RUNNING,
                tacho_limit: 0,
            },
        },
        false,
        "80 04 00 4B 01 01 00 20 00 00 00 00",
    );
}

#[test]
fn part1_get_output_state() {
    let req = Request::GetOutputState { port: 1 };
    check_request(&req, true, "00 06 01");
    check_reply(
        &req,
        "02 06 00 01 9C 01 00 FB 20 01020304 11121314 21222324 31323334",
        &Reply::OutputState {
            port: 1,
            settings: FULL_REVERSE,
            tacho_count: 0x1413_1211,
            block_tacho_count: 0x2423_2221,
            rotation_count: 0x3433_3231,
        },
    );
}

#[test]
fn part1_get_input_values() {
    let req = Request::GetInputValues { port: 2 };
    check_request(&req, true, "00 07 02");
    check_reply(
        &req,
        "02 07 00 02 01 00 01 20 0102 1112 2122 3132",
        &Reply::InputValues {
            port: 2,
            valid: true,
            calibrated: false,
            sensor_type: SensorType::SWITCH,
            sensor_mode: SensorMode::BOOLEANMODE,
            raw: 0x0201,
            normalized: 0x1211,
            scaled: 0x2221,
            calibrated_value: 0x3231,
        },
    );
}

#[test]
fn part1_battery_keepalive_and_bluetooth_framing() {
    check_request(&Request::GetBatteryLevel, true, "00 0B");
    check_reply(
        &Request::GetBatteryLevel,
        "02 0B 00 28 23",
        &Reply::Battery { mv: 9000 },
    );
    check_request(&Request::KeepAlive, true, "00 0D");
    check_reply(
        &Request::KeepAlive,
        "02 0D 00 01 02 03 04",
        &Reply::KeepAlive {
            sleep_ms: 0x0403_0201,
        },
    );
    // Part II §6: the default 10-minute timeout.
    check_reply(
        &Request::KeepAlive,
        "02 0D 00 C0 27 09 00",
        &Reply::KeepAlive { sleep_ms: 600_000 },
    );
    // Part I §1: GETBATTERYLEVEL over Bluetooth.
    assert_eq!(
        framed(&Request::GetBatteryLevel.to_bytes(true).unwrap()).unwrap(),
        h("02 00 00 0B")
    );
    let mut r = Reassembler::new();
    r.handle_bytes(&h("05 00 02 0B 00 28 23"));
    let body = r.poll_telegram().unwrap().unwrap();
    assert_eq!(
        decode_reply(&Request::GetBatteryLevel, &body),
        Ok(Reply::Battery { mv: 9000 })
    );
}

#[test]
fn part1_lowspeed() {
    let write = Request::LsWrite {
        port: 2,
        tx: h("21 22 23 24 25 26 27"),
        rx_len: 9,
    };
    check_request(&write, true, "00 0F 02 07 09 21 22 23 24 25 26 27");
    check_reply(&write, "02 0F 00", &Reply::Ok);
    let status = Request::LsGetStatus { port: 2 };
    check_request(&status, true, "00 0E 02");
    check_reply(&status, "02 0E 00 07", &Reply::LsStatus { bytes_ready: 7 });
    let read = Request::LsRead { port: 2 };
    check_request(&read, true, "00 10 02");
    check_reply(
        &read,
        "02 10 00 07 21 22 23 24 25 26 27 000000000000000000",
        &Reply::LsRead {
            data: h("21 22 23 24 25 26 27"),
        },
    );
}

#[test]
fn part1_message_write_reset_motor_stop_program() {
    let msg = Request::MessageWrite {
        inbox: 3,
        message: h("21 22 23 24 25 26 27"),
    };
    check_request(&msg, true, "00 09 03 08 21 22 23 24 25 26 27 00");
    check_reply(&msg, "02 09 00", &Reply::Ok);
    let reset = Request::ResetMotorPosition {
        port: 1,
        relative: true,
    };
    check_request(&reset, true, "00 0A 01 01");
    check_reply(&reset, "02 0A 00", &Reply::Ok);
    check_request(&Request::StopProgram, true, "00 01");
    assert_eq!(
        decode_reply(&Request::StopProgram, &h("02 01 EC")),
        Err(ReplyError::Brick {
            status: Status::NO_PROGRAM
        })
    );
}

#[test]
fn part1_table_layouts_of_the_other_direct_commands() {
    let name = "prog.rxe";
    let mut start = h("00 00");
    start.extend(name.bytes());
    start.resize(22, 0);
    let req = Request::StartProgram {
        name: Name::from(name),
    };
    assert_eq!(req.to_bytes(true).unwrap(), start);
    assert_eq!(decode_request(&start).unwrap().request, req);

    let mut sound = h("80 02 01");
    sound.extend(b"! Click.rso");
    sound.resize(23, 0);
    let req = Request::PlaySoundFile {
        looping: true,
        name: Name::from("! Click.rso"),
    };
    assert_eq!(req.to_bytes(false).unwrap(), sound);
    assert_eq!(decode_request(&sound).unwrap().request, req);

    check_request(
        &Request::ResetInputScaledValue { port: 0 },
        true,
        "00 08 00",
    );
    check_request(&Request::StopSoundPlayback, false, "80 0C");
    check_request(&Request::GetButtonState, true, "00 12");
    check_request(&Request::UpdateResetCount { port: 2 }, true, "00 21 02");
    check_request(
        &Request::MessageRead {
            remote_inbox: 10,
            local_inbox: 0,
            remove: true,
        },
        true,
        "00 13 0A 00 01",
    );

    let mut pname = h("02 11 00");
    pname.extend(b"wander.rxe");
    pname.resize(23, 0);
    check_request(&Request::GetCurrentProgramName, true, "00 11");
    check_reply(
        &Request::GetCurrentProgramName,
        &hex(&pname),
        &Reply::ProgramName {
            name: "wander.rxe".into(),
        },
    );

    let mut mread = h("02 13 00 05 03 68 69 00");
    mread.resize(64, 0);
    check_reply(
        &Request::MessageRead {
            remote_inbox: 15,
            local_inbox: 5,
            remove: false,
        },
        &hex(&mread),
        &Reply::MessageRead {
            local_inbox: 5,
            data: h("68 69 00"),
        },
    );
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02X}")).collect()
}

#[test]
fn system_firmware_version_and_device_info() {
    check_request(&Request::GetFirmwareVersion, true, "01 88");
    check_reply(
        &Request::GetFirmwareVersion,
        "02 88 00 7C 01 1D 01",
        &Reply::FirmwareVersion {
            protocol: Version {
                major: 1,
                minor: 124,
            },
            firmware: Version {
                major: 1,
                minor: 29,
            },
        },
    );
    assert_eq!(
        Version {
            major: 1,
            minor: 29
        }
        .to_string(),
        "1.29"
    );

    check_request(&Request::GetDeviceInfo, true, "01 9B");
    let mut info = h("02 9B 00");
    info.extend(b"NXT");
    info.resize(3 + 15, 0);
    info.extend(h("00 16 53 01 02 03 00")); // 6-byte address + the 7th byte 00
    info.extend(h("0A 0B 0C 0D"));
    info.extend(h("00 80 01 00"));
    assert_eq!(info.len(), 33);
    check_reply(
        &Request::GetDeviceInfo,
        &hex(&info),
        &Reply::DeviceInfo {
            name: "NXT".into(),
            bt_address: [0x00, 0x16, 0x53, 0x01, 0x02, 0x03],
            link_quality: [0x0A, 0x0B, 0x0C, 0x0D],
            free_flash: 0x0001_8000,
        },
    );
}

#[test]
fn part2_write_io_map_example() {
    let req = Request::WriteIoMap {
        module: iomap::OUTPUT,
        offset: 0x32,
        data: vec![0x08],
    };
    check_request(&req, true, "01 95 01 00 02 00 32 00 01 00 08");
    check_reply(
        &req,
        "02 95 00 01 00 02 00 01 00",
        &Reply::IoMapWrite {
            module: iomap::OUTPUT,
            written: 1,
        },
    );
    // Offset 50 is port B's Flags byte; 0x08 is UPDATE_RESET_COUNT.
    assert_eq!(iomap::output::field(1, iomap::output::FLAGS), 0x32);
    assert_eq!(iomap::output::flags::UPDATE_RESET_COUNT, 0x08);
}

#[test]
fn part2_read_io_map_recipes() {
    let counters = Request::ReadIoMap {
        module: iomap::OUTPUT,
        offset: 32,
        count: 44,
    };
    check_request(&counters, true, "01 94 01 00 02 00 20 00 2C 00");
    let data: Vec<u8> = (0..44).collect();
    let mut wire = h("02 94 00 01 00 02 00 2C 00");
    wire.extend(&data);
    assert_eq!(wire.len(), 53);
    check_reply(
        &counters,
        &hex(&wire),
        &Reply::IoMapRead {
            module: iomap::OUTPUT,
            data: data.clone(),
        },
    );
    // Reply byte 34 is B's RunState (offset 57), byte 41 C's TachoCnt (offset 64).
    assert_eq!(
        wire[34],
        data[usize::from(iomap::output::field(1, iomap::output::RUN_STATE) - 32)]
    );
    assert_eq!(
        wire[41],
        data[usize::from(iomap::output::field(2, iomap::output::TACHO_COUNT) - 32)]
    );

    let touch = Request::ReadIoMap {
        module: iomap::INPUT,
        offset: 30,
        count: 27,
    };
    check_request(&touch, true, "01 94 01 00 03 00 1E 00 1B 00");
    let mut wire = h("02 94 00 01 00 03 00 1B 00");
    wire.extend([0u8; 27]);
    assert_eq!(wire.len(), 36);
    assert!(
        matches!(decode_reply(&touch, &wire), Ok(Reply::IoMapRead { data, .. }) if data.len() == 27)
    );
    // Reply bytes 9 and 29 are the SensorBooleans of ports 2 and 3, 15 and 35 InvalidData.
    for (port, field, at) in [
        (1, iomap::input::SENSOR_BOOLEAN, 9),
        (2, iomap::input::SENSOR_BOOLEAN, 29),
        (2, iomap::input::INVALID_DATA, 35),
    ] {
        let byte = 9 + iomap::input::field(port, field) - 30;
        assert_eq!(byte, at, "port index {port}, field {field}");
    }

    // The other recipes of Part II §2.5.
    for (module, offset, count, wire) in [
        (iomap::OUTPUT, 32, 58, "01 94 01 00 02 00 20 00 3A 00"),
        (iomap::OUTPUT, 36, 54, "01 94 01 00 02 00 24 00 36 00"),
        (iomap::INPUT, 20, 40, "01 94 01 00 03 00 14 00 28 00"),
        (iomap::OUTPUT, 0, 100, "01 94 01 00 02 00 00 00 64 00"),
    ] {
        let req = Request::ReadIoMap {
            module,
            offset,
            count,
        };
        assert_eq!(req.to_bytes(true).unwrap(), h(wire), "{req:?}");
    }
    // One WRITE IO MAP to Output offset 44, n 49 sets B and C together (fits USB's 54).
    let both = Request::WriteIoMap {
        module: iomap::OUTPUT,
        offset: 44,
        data: vec![0; 49],
    };
    let wire = both.to_bytes(true).unwrap();
    assert_eq!(
        (&wire[..10], wire.len()),
        (&h("01 95 01 00 02 00 2C 00 31 00")[..], 59)
    );

    // The brick may clamp: a shorter n is fine, a longer one is not.
    let big = Request::ReadIoMap {
        module: iomap::OUTPUT,
        offset: 0,
        count: 100,
    };
    let mut clamped = h("02 94 00 01 00 02 00 37 00");
    clamped.extend([0u8; 55]);
    assert!(
        matches!(decode_reply(&big, &clamped), Ok(Reply::IoMapRead { data, .. }) if data.len() == 55)
    );
    let mut over = h("02 94 00 01 00 02 00 2D 00");
    over.extend([0u8; 45]);
    assert_eq!(
        decode_reply(&counters, &over),
        Err(ReplyError::CountTooLarge {
            opcode: 0x94,
            count: 45,
            max: 44
        })
    );
}

#[test]
fn system_find_module_and_close() {
    let mut first = h("01 90");
    first.extend(b"*.*");
    first.resize(22, 0);
    let req = Request::FindFirstModule {
        pattern: "*.*".into(),
    };
    assert_eq!(req.to_bytes(true).unwrap(), first);
    assert_eq!(decode_request(&first).unwrap().request, req);
    let mut found = h("02 90 00 00");
    found.extend(b"Output.mod");
    found.resize(24, 0);
    found.extend(h("01 00 02 00 00 00 00 00 64 00"));
    check_reply(
        &req,
        &hex(&found),
        &Reply::ModuleFound {
            handle: 0,
            name: "Output.mod".into(),
            module_id: iomap::OUTPUT,
            module_size: 0,
            iomap_size: 100,
        },
    );
    check_request(&Request::FindNextModule { handle: 0 }, true, "01 91 00");
    let close = Request::CloseModuleHandle { handle: 0 };
    check_request(&close, true, "01 92 00");
    check_reply(&close, "02 92 00 00", &Reply::HandleClosed { handle: 0 });
    // No more modules: 34-byte zero-filled 0x90 reply.
    let none = error_reply(0x91, Status::MODULE_NOT_FOUND, 0);
    assert_eq!(none.len(), 34);
    assert_eq!(
        decode_reply(&Request::FindNextModule { handle: 0 }, &none),
        Err(ReplyError::Brick {
            status: Status::MODULE_NOT_FOUND
        })
    );
}

#[test]
fn part1_ultrasonic_sequence_of_nxt_python() {
    check_request(
        &Request::SetInputMode {
            port: 3,
            sensor_type: SensorType::LOWSPEED_9V,
            sensor_mode: SensorMode::RAWMODE,
        },
        false,
        "80 05 03 0B 00",
    );
    let write = ultrasonic::read_distance(3);
    check_request(&write, true, "00 0F 03 02 01 02 42");
    check_reply(&write, "02 0F 00", &Reply::Ok);
    let status = Request::LsGetStatus { port: 3 };
    assert_eq!(
        decode_reply(&status, &h("02 0E 20 00")),
        Err(ReplyError::Brick {
            status: Status::PENDING_COMMUNICATION
        })
    );
    // The brick encodes a pending status with its bytes-ready payload.
    assert_eq!(
        Reply::LsStatus { bytes_ready: 0 }
            .to_bytes(0x0E, Status::PENDING_COMMUNICATION)
            .unwrap(),
        h("02 0E 20 00")
    );
    check_reply(&status, "02 0E 00 01", &Reply::LsStatus { bytes_ready: 1 });
    let mut read = h("02 10 00 01 2A");
    read.extend([0u8; 15]);
    check_reply(
        &Request::LsRead { port: 3 },
        &hex(&read),
        &Reply::LsRead { data: vec![42] },
    );
    // RWTH's open sequence: continuous mode, no reply.
    check_request(
        &ultrasonic::set_continuous(3),
        false,
        "80 0F 03 03 00 02 41 02",
    );
}

#[test]
fn every_status_code_decodes_as_a_brick_error() {
    for status in Status::known()
        .filter(|s| !s.is_success())
        .chain([Status(0x12), Status(0xE5)])
    {
        let short = [0x02, 0x0B, status.0];
        assert_eq!(
            decode_reply(&Request::GetBatteryLevel, &short),
            Err(ReplyError::Brick { status })
        );
        let err = ReplyError::Brick { status }.to_string();
        assert!(
            err.starts_with(&format!("brick answered 0x{:02X} ", status.0)),
            "{err}"
        );
    }
    assert_eq!(
        ReplyError::Brick {
            status: Status::CHANNEL_NOT_READY
        }
        .to_string(),
        "brick answered 0xE0 specified channel/connection not configured or busy"
    );
}

#[test]
fn firmware_error_replies_have_the_firmware_sizes_and_decode() {
    let cases: &[(Request, Status, usize)] = &[
        (
            Request::GetOutputState { port: 3 },
            Status::OUT_OF_RANGE,
            25,
        ),
        (
            Request::GetInputValues { port: 4 },
            Status::OUT_OF_RANGE,
            16,
        ),
        (Request::LsGetStatus { port: 4 }, Status::OUT_OF_RANGE, 3),
        (Request::LsRead { port: 9 }, Status::OUT_OF_RANGE, 3),
        (Request::GetCurrentProgramName, Status::NO_PROGRAM, 23),
        (
            Request::MessageRead {
                remote_inbox: 1,
                local_inbox: 2,
                remove: true,
            },
            Status::MAILBOX_EMPTY,
            64,
        ),
        (
            Request::ReadIoMap {
                module: 0x1234,
                offset: 0,
                count: 10,
            },
            Status::MODULE_NOT_FOUND,
            19,
        ),
        (
            Request::ReadIoMap {
                module: iomap::UI,
                offset: 39,
                count: 5,
            },
            Status::OUT_OF_BOUNDARY,
            14,
        ),
        (
            Request::WriteIoMap {
                module: 0x99,
                offset: 0,
                data: vec![1],
            },
            Status::MODULE_NOT_FOUND,
            9,
        ),
        (Request::StopProgram, Status::NO_PROGRAM, 3),
    ];
    for (req, status, len) in cases {
        let bytes = error_reply_for(req, *status, 55);
        assert_eq!(bytes.len(), *len, "{req:?}");
        assert_eq!(&bytes[..3], &[0x02, req.opcode(), status.0]);
        assert_eq!(
            decode_reply(req, &bytes),
            Err(ReplyError::Brick { status: *status })
        );
    }
    // Echoed fields and the clamp.
    let r = error_reply_for(
        &Request::ReadIoMap {
            module: iomap::OUTPUT,
            offset: 0,
            count: 100,
        },
        Status::OUT_OF_BOUNDARY,
        55,
    );
    assert_eq!(r.len(), 64);
    assert_eq!(&r[3..9], &h("01 00 02 00 00 00"));
    let m = error_reply_for(
        &Request::MessageRead {
            remote_inbox: 1,
            local_inbox: 7,
            remove: false,
        },
        Status::MAILBOX_EMPTY,
        55,
    );
    assert_eq!(m[3], 7);
    assert_eq!(error_reply(0x06, Status::OUT_OF_RANGE, 0)[3..], [0u8; 22]);
    assert_eq!(error_reply(0x77, Status::UNKNOWN_COMMAND, 9), h("02 77 BE"));
    // LSREAD with an error status: count shown, padding only 16 - count (short reply).
    let ls = ls_read_error_reply(Status::BUS_ERROR, 3);
    assert_eq!(ls.len(), 4 + 13);
    assert_eq!(&ls[..4], &h("02 10 DD 03"));
    assert_eq!(ls_read_error_reply(Status::CHANNEL_NOT_READY, 0).len(), 20);
    assert_eq!(ls_read_error_reply(Status::BUS_ERROR, 200).len(), 4);
    assert_eq!(
        decode_reply(&Request::LsRead { port: 0 }, &ls),
        Err(ReplyError::Brick {
            status: Status::BUS_ERROR
        })
    );
}

#[test]
fn malformed_replies_are_typed_errors_with_values() {
    let req = Request::GetBatteryLevel;
    assert_eq!(decode_reply(&req, &[]), Err(ReplyError::Empty));
    assert_eq!(
        decode_reply(&req, &[0x02, 0x0B]),
        Err(ReplyError::TooShort { len: 2 })
    );
    assert_eq!(
        decode_reply(&req, &h("00 0B 00 28 23")),
        Err(ReplyError::NotAReply { type_byte: 0 })
    );
    assert_eq!(
        decode_reply(&req, &h("02 0D 00 28 23")),
        Err(ReplyError::WrongOpcode {
            expected: 0x0B,
            got: 0x0D
        })
    );
    let e = decode_reply(&req, &h("02 0B 00 28")).unwrap_err();
    assert_eq!(
        e,
        ReplyError::WrongLength {
            opcode: 0x0B,
            expected: 5,
            got: 4
        }
    );
    assert_eq!(
        e.to_string(),
        "GETBATTERYLEVEL (0x0B) reply must be 5 bytes, got 4"
    );
    assert_eq!(
        decode_reply(&Request::StopProgram, &h("02 01 00 00")),
        Err(ReplyError::WrongLength {
            opcode: 0x01,
            expected: 3,
            got: 4
        })
    );
    let mut bad_count = h("02 10 00 11");
    bad_count.extend([0u8; 16]);
    assert_eq!(
        decode_reply(&Request::LsRead { port: 0 }, &bad_count),
        Err(ReplyError::CountTooLarge {
            opcode: 0x10,
            count: 17,
            max: 16
        })
    );
}

#[test]
fn invalid_requests_are_rejected_before_sending_and_leave_the_buffer() {
    let set = |power, turn_ratio| Request::SetOutputState {
        port: 0,
        settings: OutputSettings {
            power,
            mode: OutputMode::MOTORON,
            regulation: RegulationMode::IDLE,
            turn_ratio,
            run_state: RunState::RUNNING,
            tacho_limit: 0,
        },
    };
    let cases: Vec<(Request, RequestError)> = vec![
        (set(101, 0), RequestError::PowerOutOfRange { power: 101 }),
        (set(-128, 0), RequestError::PowerOutOfRange { power: -128 }),
        (
            set(0, -101),
            RequestError::TurnRatioOutOfRange { turn_ratio: -101 },
        ),
        (
            Request::StartProgram {
                name: "abcdefghijklmnopqrst".into(),
            },
            RequestError::NameTooLong {
                name: "abcdefghijklmnopqrst".into(),
                len: 20,
                max: 19,
            },
        ),
        (
            Request::PlaySoundFile {
                looping: false,
                name: Name(b"a\0b".to_vec()),
            },
            RequestError::NameContainsNul {
                name: "a\0b".into(),
            },
        ),
        (
            Request::LsWrite {
                port: 0,
                tx: vec![0; 17],
                rx_len: 0,
            },
            RequestError::LsTxTooLong { len: 17, max: 16 },
        ),
        (
            Request::LsWrite {
                port: 0,
                tx: vec![2, 0x42],
                rx_len: 17,
            },
            RequestError::LsRxTooLong { len: 17, max: 16 },
        ),
        (
            Request::MessageWrite {
                inbox: 0,
                message: vec![],
            },
            RequestError::MessageSize { len: 0, max: 58 },
        ),
        (
            Request::MessageWrite {
                inbox: 0,
                message: vec![b'x'; 59],
            },
            RequestError::MessageSize { len: 59, max: 58 },
        ),
        (
            Request::WriteIoMap {
                module: iomap::OUTPUT,
                offset: 0,
                data: vec![0; 55],
            },
            RequestError::IoMapWriteTooLong { len: 55, max: 54 },
        ),
    ];
    for (req, err) in cases {
        let mut buf = vec![1, 2, 3];
        assert_eq!(req.encode(true, &mut buf), Err(err), "{req:?}");
        assert_eq!(buf, [1, 2, 3]);
    }
    assert_eq!(
        RequestError::PowerOutOfRange { power: 120 }.to_string(),
        "motor power must be -100..=100, got 120"
    );
    // Limits themselves are fine, and the longest telegrams are within 64 bytes.
    assert_eq!(set(-100, 100).to_bytes(true).unwrap().len(), 12);
    let longest = Request::MessageWrite {
        inbox: 0,
        message: vec![b'x'; 58],
    }
    .to_bytes(true)
    .unwrap();
    assert_eq!((longest.len(), longest[3]), (63, 59));
    let w = Request::WriteIoMap {
        module: iomap::OUTPUT,
        offset: 44,
        data: vec![0; 54],
    };
    assert_eq!(w.to_bytes(true).unwrap().len(), 64);
}

#[test]
fn brick_side_decodes_bad_values_and_answers_like_the_firmware() {
    // A bad port decodes, so that the brick can answer 0xC0 with the padded reply.
    let d = decode_request(&h("00 06 07")).unwrap();
    assert_eq!(d.request, Request::GetOutputState { port: 7 });
    assert_eq!(
        error_reply_for(&d.request, Status::OUT_OF_RANGE, 55).len(),
        25
    );
    // Out-of-range power and an oversized LSWRITE decode too (the brick answers 0xED).
    assert!(matches!(
        decode_request(&h("80 04 00 80 01 00 00 20 00 00 00 00"))
            .unwrap()
            .request,
        Request::SetOutputState {
            settings: OutputSettings { power: -128, .. },
            ..
        }
    ));
    let mut ls = h("00 0F 00 11 00");
    ls.extend([0u8; 17]);
    assert!(
        matches!(decode_request(&ls).unwrap().request, Request::LsWrite { ref tx, .. } if tx.len() == 17)
    );

    // Unknown opcodes: 0xBE, status only; silent without reply.
    let e = decode_request(&h("00 14")).unwrap_err();
    assert_eq!(
        e,
        RequestDecodeError::UnknownOpcode {
            opcode: 0x14,
            system: false,
            reply_required: true
        }
    );
    assert_eq!(e.error_reply(), Some(h("02 14 BE")));
    assert_eq!(decode_request(&h("80 14")).unwrap_err().error_reply(), None);
    // A system opcode sent as direct (and vice versa) is unknown.
    assert!(matches!(
        decode_request(&h("00 88")),
        Err(RequestDecodeError::UnknownOpcode {
            opcode: 0x88,
            system: false,
            ..
        })
    ));
    assert!(matches!(
        decode_request(&h("01 0B")),
        Err(RequestDecodeError::UnknownOpcode {
            opcode: 0x0B,
            system: true,
            ..
        })
    ));
    // Not a command: ignored.
    assert_eq!(
        decode_request(&h("02 0B 00")),
        Err(RequestDecodeError::NotARequest { type_byte: 0x02 })
    );
    assert_eq!(decode_request(&h("55 0B")).unwrap_err().error_reply(), None);
    assert_eq!(decode_request(&[]), Err(RequestDecodeError::Empty));
    assert_eq!(
        decode_request(&[0x00]),
        Err(RequestDecodeError::TooShort { len: 1 })
    );

    // Wrong lengths.
    let e = decode_request(&h("00 06")).unwrap_err();
    assert_eq!(
        e,
        RequestDecodeError::WrongLength {
            opcode: 0x06,
            expected: 3,
            got: 2,
            reply_required: true
        }
    );
    assert_eq!(
        e.to_string(),
        "GETOUTPUTSTATE (0x06) must be 3 bytes, got 2"
    );
    assert_eq!(e.error_reply().map(|r| r.len()), Some(25));
    assert!(matches!(
        decode_request(&h("00 0F 00 03 00 02 42")),
        Err(RequestDecodeError::WrongLength {
            expected: 8,
            got: 7,
            ..
        })
    ));

    // MESSAGEWRITE sizes the firmware rejects with 0xC0.
    for wire in ["00 09 00 00", "00 09 00 02 41 42"] {
        let e = decode_request(&h(wire)).unwrap_err();
        assert!(
            matches!(e, RequestDecodeError::IllegalValue { opcode: 0x09, .. }),
            "{wire}: {e:?}"
        );
        assert_eq!(e.error_reply(), Some(h("02 09 C0")));
    }
    let mut long = h("00 09 00 3C");
    long.extend([0x41; 59]);
    long.push(0);
    assert!(matches!(
        decode_request(&long),
        Err(RequestDecodeError::IllegalValue { .. })
    ));
    // Size 1 (only the NUL) is valid on the wire.
    assert_eq!(
        decode_request(&h("00 09 04 01 00")).unwrap().request,
        Request::MessageWrite {
            inbox: 4,
            message: vec![]
        }
    );
    // A 20-byte name without NUL decodes whole (the brick may answer 0xC0).
    let mut start = h("00 00");
    start.extend([b'a'; 20]);
    assert!(
        matches!(decode_request(&start).unwrap().request, Request::StartProgram { name } if name.len() == 20)
    );
}

#[test]
fn reply_encoder_rejects_mismatches_and_overflow() {
    assert_eq!(
        Reply::Battery { mv: 1 }.to_bytes(0x06, Status::SUCCESS),
        Err(ReplyEncodeError::Mismatch {
            opcode: 0x06,
            reply: "Battery"
        })
    );
    assert_eq!(
        Reply::LsRead { data: vec![0; 17] }.to_bytes(0x10, Status::SUCCESS),
        Err(ReplyEncodeError::TooLong {
            field: "lsread data",
            len: 17,
            max: 16
        })
    );
    assert_eq!(
        Reply::Ok.to_bytes(0xBE, Status::UNKNOWN_COMMAND).unwrap(),
        h("02 BE BE")
    );
    let mut buf = vec![9];
    assert_eq!(
        encode_reply(
            0x0B,
            Status::SUCCESS,
            &Reply::Battery { mv: 9000 },
            &mut buf
        ),
        Ok(5)
    );
    assert_eq!(buf, h("09 02 0B 00 28 23"));
}
