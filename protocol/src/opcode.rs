//! Telegram type bytes (byte 0) and command opcodes (byte 1) as plain constants.
//!
//! Direct opcodes (0x00–0x21) and the system opcodes used here (0x88–0x9B) do not overlap,
//! so an opcode alone says which kind of command a reply answers.

/// Direct command, reply required.
pub const DIRECT: u8 = 0x00;
/// System command, reply required.
pub const SYSTEM: u8 = 0x01;
/// Reply telegram.
pub const REPLY: u8 = 0x02;
/// Direct command, no reply.
pub const DIRECT_NO_REPLY: u8 = 0x80;
/// System command, no reply.
pub const SYSTEM_NO_REPLY: u8 = 0x81;
/// Bit 7 of the type byte: "no reply".
pub const NO_REPLY_FLAG: u8 = 0x80;

/// True when a telegram's type byte asks for a reply (a command with bit 7 clear: 0x00 or
/// 0x01); false for a reply, a no-reply command or an empty telegram.
pub fn expects_reply(telegram: &[u8]) -> bool {
    matches!(telegram.first(), Some(&DIRECT) | Some(&SYSTEM))
}

/// True for the five type bytes the firmware acts on (0x00, 0x01, 0x02, 0x80, 0x81).
pub const fn is_valid_type(b: u8) -> bool {
    matches!(
        b,
        DIRECT | SYSTEM | REPLY | DIRECT_NO_REPLY | SYSTEM_NO_REPLY
    )
}

/// 0x00 STARTPROGRAM.
pub const START_PROGRAM: u8 = 0x00;
/// 0x01 STOPPROGRAM.
pub const STOP_PROGRAM: u8 = 0x01;
/// 0x02 PLAYSOUNDFILE.
pub const PLAY_SOUND_FILE: u8 = 0x02;
/// 0x03 PLAYTONE.
pub const PLAY_TONE: u8 = 0x03;
/// 0x04 SETOUTPUTSTATE.
pub const SET_OUTPUT_STATE: u8 = 0x04;
/// 0x05 SETINPUTMODE.
pub const SET_INPUT_MODE: u8 = 0x05;
/// 0x06 GETOUTPUTSTATE.
pub const GET_OUTPUT_STATE: u8 = 0x06;
/// 0x07 GETINPUTVALUES.
pub const GET_INPUT_VALUES: u8 = 0x07;
/// 0x08 RESETINPUTSCALEDVALUE.
pub const RESET_INPUT_SCALED_VALUE: u8 = 0x08;
/// 0x09 MESSAGEWRITE.
pub const MESSAGE_WRITE: u8 = 0x09;
/// 0x0A RESETMOTORPOSITION.
pub const RESET_MOTOR_POSITION: u8 = 0x0A;
/// 0x0B GETBATTERYLEVEL.
pub const GET_BATTERY_LEVEL: u8 = 0x0B;
/// 0x0C STOPSOUNDPLAYBACK.
pub const STOP_SOUND_PLAYBACK: u8 = 0x0C;
/// 0x0D KEEPALIVE.
pub const KEEP_ALIVE: u8 = 0x0D;
/// 0x0E LSGETSTATUS.
pub const LS_GET_STATUS: u8 = 0x0E;
/// 0x0F LSWRITE.
pub const LS_WRITE: u8 = 0x0F;
/// 0x10 LSREAD.
pub const LS_READ: u8 = 0x10;
/// 0x11 GETCURRENTPROGRAMNAME.
pub const GET_CURRENT_PROGRAM_NAME: u8 = 0x11;
/// 0x12 GETBUTTONSTATE (not implemented by the LEGO firmware: it answers 0xBE).
pub const GET_BUTTON_STATE: u8 = 0x12;
/// 0x13 MESSAGEREAD.
pub const MESSAGE_READ: u8 = 0x13;
/// 0x21 UPDATERESETCOUNT.
pub const UPDATE_RESET_COUNT: u8 = 0x21;

/// 0x88 GETFIRMWAREVERSION (system).
pub const GET_FIRMWARE_VERSION: u8 = 0x88;
/// 0x90 FIND FIRST MODULE (system).
pub const FIND_FIRST_MODULE: u8 = 0x90;
/// 0x91 FIND NEXT MODULE (system).
pub const FIND_NEXT_MODULE: u8 = 0x91;
/// 0x92 CLOSE MODULE HANDLE (system).
pub const CLOSE_MODULE_HANDLE: u8 = 0x92;
/// 0x94 READ IO MAP (system).
pub const READ_IO_MAP: u8 = 0x94;
/// 0x95 WRITE IO MAP (system).
pub const WRITE_IO_MAP: u8 = 0x95;
/// 0x9B GETDEVICEINFO (system).
pub const GET_DEVICE_INFO: u8 = 0x9B;

/// System commands of the firmware's loader and Bluetooth module, which nxt-learn never sends:
/// no [`crate::Request`] variant, and [`is_system`] and [`name`] do not know them. The virtual
/// brick answers them as the firmware does (`c_cmd.c` `cCmdHandleRemoteCommands`).
pub mod loader {
    /// 0x80 OPEN READ.
    pub const OPEN_READ: u8 = 0x80;
    /// 0x81 OPEN WRITE.
    pub const OPEN_WRITE: u8 = 0x81;
    /// 0x82 READ.
    pub const READ: u8 = 0x82;
    /// 0x83 WRITE.
    pub const WRITE: u8 = 0x83;
    /// 0x84 CLOSE.
    pub const CLOSE: u8 = 0x84;
    /// 0x85 DELETE.
    pub const DELETE: u8 = 0x85;
    /// 0x86 FIND FIRST.
    pub const FIND_FIRST: u8 = 0x86;
    /// 0x87 FIND NEXT.
    pub const FIND_NEXT: u8 = 0x87;
    /// 0x89 OPEN WRITE LINEAR.
    pub const OPEN_WRITE_LINEAR: u8 = 0x89;
    /// 0x8B OPEN WRITE DATA.
    pub const OPEN_WRITE_DATA: u8 = 0x8B;
    /// 0x8C OPEN APPEND DATA.
    pub const OPEN_APPEND_DATA: u8 = 0x8C;
    /// 0x98 SET BRICK NAME.
    pub const SET_BRICK_NAME: u8 = 0x98;
    /// 0x9A BT GET ADDRESS.
    pub const BT_GET_ADDRESS: u8 = 0x9A;
    /// 0xA0 DELETE USER FLASH.
    pub const DELETE_USER_FLASH: u8 = 0xA0;
    /// 0xA1 POLL COMMAND LENGTH.
    pub const POLL_COMMAND_LENGTH: u8 = 0xA1;
    /// 0xA2 POLL COMMAND.
    pub const POLL_COMMAND: u8 = 0xA2;
}

/// True for the system opcodes this crate knows (sent with type 0x01/0x81).
pub const fn is_system(op: u8) -> bool {
    matches!(
        op,
        GET_FIRMWARE_VERSION
            | FIND_FIRST_MODULE
            | FIND_NEXT_MODULE
            | CLOSE_MODULE_HANDLE
            | READ_IO_MAP
            | WRITE_IO_MAP
            | GET_DEVICE_INFO
    )
}

/// The command's name as the reference spells it, e.g. `"GETOUTPUTSTATE"`, or `None`.
pub const fn name(op: u8) -> Option<&'static str> {
    Some(match op {
        START_PROGRAM => "STARTPROGRAM",
        STOP_PROGRAM => "STOPPROGRAM",
        PLAY_SOUND_FILE => "PLAYSOUNDFILE",
        PLAY_TONE => "PLAYTONE",
        SET_OUTPUT_STATE => "SETOUTPUTSTATE",
        SET_INPUT_MODE => "SETINPUTMODE",
        GET_OUTPUT_STATE => "GETOUTPUTSTATE",
        GET_INPUT_VALUES => "GETINPUTVALUES",
        RESET_INPUT_SCALED_VALUE => "RESETINPUTSCALEDVALUE",
        MESSAGE_WRITE => "MESSAGEWRITE",
        RESET_MOTOR_POSITION => "RESETMOTORPOSITION",
        GET_BATTERY_LEVEL => "GETBATTERYLEVEL",
        STOP_SOUND_PLAYBACK => "STOPSOUNDPLAYBACK",
        KEEP_ALIVE => "KEEPALIVE",
        LS_GET_STATUS => "LSGETSTATUS",
        LS_WRITE => "LSWRITE",
        LS_READ => "LSREAD",
        GET_CURRENT_PROGRAM_NAME => "GETCURRENTPROGRAMNAME",
        GET_BUTTON_STATE => "GETBUTTONSTATE",
        MESSAGE_READ => "MESSAGEREAD",
        UPDATE_RESET_COUNT => "UPDATERESETCOUNT",
        GET_FIRMWARE_VERSION => "GETFIRMWAREVERSION",
        FIND_FIRST_MODULE => "FINDFIRSTMODULE",
        FIND_NEXT_MODULE => "FINDNEXTMODULE",
        CLOSE_MODULE_HANDLE => "CLOSEMODULEHANDLE",
        READ_IO_MAP => "READIOMAP",
        WRITE_IO_MAP => "WRITEIOMAP",
        GET_DEVICE_INFO => "GETDEVICEINFO",
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_commands_with_bit_7_clear_expect_a_reply() {
        assert!(expects_reply(&[DIRECT, 0x0b]));
        assert!(expects_reply(&[SYSTEM, 0x88]));
        for no in [
            &[DIRECT_NO_REPLY, 0x04][..],
            &[SYSTEM_NO_REPLY],
            &[REPLY, 0x0b, 0],
            &[],
        ] {
            assert!(!expects_reply(no), "{no:02x?}");
        }
    }
}
