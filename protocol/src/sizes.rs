//! Reply sizes: the exact length of each fixed-size successful reply and the firmware's
//! error-reply layout. A leaf both [`crate::request`] (a request's expected reply length) and
//! [`crate::reply`] (decoding, encoding) read, so neither needs the other for sizes.

use crate::opcode as op;
use crate::status::Status;

/// Exact length of a successful reply for a fixed-size opcode (`None` for READ IO MAP and
/// unknown opcodes).
pub(crate) fn success_len(opcode: u8) -> Option<usize> {
    Some(match opcode {
        op::GET_OUTPUT_STATE => 25,
        op::GET_INPUT_VALUES => 16,
        op::GET_BATTERY_LEVEL => 5,
        op::KEEP_ALIVE => 7,
        op::LS_GET_STATUS => 4,
        op::LS_READ => 20,
        op::GET_CURRENT_PROGRAM_NAME => 23,
        op::MESSAGE_READ => 64,
        op::GET_FIRMWARE_VERSION => 7,
        op::GET_DEVICE_INFO => 33,
        op::WRITE_IO_MAP => 9,
        op::FIND_FIRST_MODULE | op::FIND_NEXT_MODULE => 34,
        op::CLOSE_MODULE_HANDLE => 4,
        op::READ_IO_MAP => return None,
        o if op::name(o).is_some() => 3,
        _ => return None,
    })
}

/// The firmware's error reply for `opcode`: `02 opcode status` followed by the zeros the
/// firmware leaves in place.
///
/// Sizes (whole reply): GETOUTPUTSTATE 25, GETINPUTVALUES 16, GETCURRENTPROGRAMNAME 23,
/// MESSAGEREAD 64, FIND FIRST/NEXT MODULE 34, WRITE IO MAP 9, CLOSE MODULE HANDLE 4,
/// READ IO MAP 9 + `requested_len_hint` (the count requested, after the brick's clamp), and 3
/// for everything else, including LSGETSTATUS/LSREAD with port ≥ 4 and unknown opcodes.
/// `requested_len_hint` is ignored for other opcodes. Echoed fields (module ID, local inbox)
/// are zero here; [`crate::reply::error_reply_for`] fills them from the request.
pub fn error_reply(opcode: u8, status: Status, requested_len_hint: usize) -> Vec<u8> {
    let len = match opcode {
        op::GET_OUTPUT_STATE
        | op::GET_INPUT_VALUES
        | op::GET_CURRENT_PROGRAM_NAME
        | op::MESSAGE_READ
        | op::FIND_FIRST_MODULE
        | op::FIND_NEXT_MODULE
        | op::WRITE_IO_MAP
        | op::CLOSE_MODULE_HANDLE => success_len(opcode).unwrap_or(3),
        op::READ_IO_MAP => 9 + requested_len_hint.min(usize::from(u16::MAX)),
        _ => 3,
    };
    let mut v = vec![0u8; len];
    v[0] = op::REPLY;
    v[1] = opcode;
    v[2] = status.0;
    v
}
