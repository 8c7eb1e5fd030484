//! Reply status codes (reply byte 2; reference Part I §4).
//!
//! [`Status`] is a `u8` newtype so that every byte a brick can send is representable: the
//! named constants cover the direct-command codes (0x00, 0x20, 0x40, 0xBD–0xC0, 0xDD–0xE0,
//! 0xEC–0xF0, 0xFB, 0xFF), the VM codes 0xF1–0xFE and the loader/system codes 0x81–0x9B.
//! An unknown byte is still a `Status`; its `Display` says "unknown status".

use std::fmt;

/// A reply status byte. `Display` gives the hex value and the reference's meaning, e.g.
/// "0xE0 specified channel/connection not configured or busy".
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Status(pub u8);

/// (value, firmware name, meaning) for every status code the reference lists.
// One entry a line, so the table reads as a table.
#[rustfmt::skip]
const TABLE: &[(u8, &str, &str)] = &[
    (0x00, "NO_ERR", "success"),
    (0x20, "STAT_COMM_PENDING", "pending communication transaction in progress"),
    (0x40, "STAT_MSG_EMPTY_MAILBOX", "specified mailbox queue is empty"),
    (0x81, "LDR_NOMOREHANDLES", "no more handles"),
    (0x82, "LDR_NOSPACE", "no space"),
    (0x83, "LDR_NOMOREFILES", "no more files"),
    (0x84, "LDR_EOFEXPECTED", "end of file expected"),
    (0x85, "LDR_ENDOFFILE", "end of file"),
    (0x86, "LDR_NOTLINEARFILE", "not a linear file"),
    (0x87, "LDR_FILENOTFOUND", "file not found"),
    (0x88, "LDR_HANDLEALREADYCLOSED", "handle already closed"),
    (0x89, "LDR_NOLINEARSPACE", "no linear space"),
    (0x8A, "LDR_UNDEFINEDERROR", "undefined error"),
    (0x8B, "LDR_FILEISBUSY", "file is busy"),
    (0x8C, "LDR_NOWRITEBUFFERS", "no write buffers"),
    (0x8D, "LDR_APPENDNOTPOSSIBLE", "append not possible"),
    (0x8E, "LDR_FILEISFULL", "file is full"),
    (0x8F, "LDR_FILEEXISTS", "file exists"),
    (0x90, "LDR_MODULENOTFOUND", "module not found"),
    (0x91, "LDR_OUTOFBOUNDARY", "out of boundary"),
    (0x92, "LDR_ILLEGALFILENAME", "illegal file name"),
    (0x93, "LDR_ILLEGALHANDLE", "illegal handle"),
    (0x94, "LDR_BTBUSY", "bluetooth busy"),
    (0x95, "LDR_BTCONNECTFAIL", "bluetooth connect failed"),
    (0x96, "LDR_BTTIMEOUT", "bluetooth timeout"),
    (0x97, "LDR_FILETX_TIMEOUT", "file transfer timeout"),
    (0x98, "LDR_FILETX_DSTEXISTS", "file transfer destination exists"),
    (0x99, "LDR_FILETX_SRCMISSING", "file transfer source missing"),
    (0x9A, "LDR_FILETX_STREAMERROR", "file transfer stream error"),
    (0x9B, "LDR_FILETX_CLOSEERROR", "file transfer close error"),
    (0xBD, "ERR_RC_FAILED", "request failed (i.e. specified file not found)"),
    (0xBE, "ERR_RC_UNKNOWN_CMD", "unknown command opcode"),
    (0xBF, "ERR_RC_BAD_PACKET", "insane packet"),
    (0xC0, "ERR_RC_ILLEGAL_VAL", "data contains out-of-range values"),
    (0xDD, "ERR_COMM_BUS_ERR", "communication bus error"),
    (0xDE, "ERR_COMM_BUFFER_FULL", "no free memory in communication buffer"),
    (0xDF, "ERR_COMM_CHAN_INVALID", "specified channel/connection is not valid"),
    (0xE0, "ERR_COMM_CHAN_NOT_READY", "specified channel/connection not configured or busy"),
    (0xEC, "ERR_NO_PROG", "no active program"),
    (0xED, "ERR_INVALID_SIZE", "illegal size specified"),
    (0xEE, "ERR_INVALID_QUEUE", "illegal mailbox queue id specified"),
    (0xEF, "ERR_INVALID_FIELD", "attempted to access invalid field of a structure"),
    (0xF0, "ERR_INVALID_PORT", "bad input or output specified"),
    (0xF1, "ERR_MEMMGR_FAIL", "vm: memory manager failure"),
    (0xF2, "ERR_DEFAULT_OFFSETS", "vm: bad default offsets"),
    (0xF3, "ERR_NO_ACTIVE_CLUMP", "vm: no active clump"),
    (0xF4, "ERR_SPOTCHECK_FAIL", "vm: spot check failed"),
    (0xF5, "ERR_LOADER_ERR", "vm: loader error"),
    (0xF6, "ERR_BAD_POOL_SIZE", "vm: bad pool size"),
    (0xF7, "ERR_INSANE_OFFSET", "vm: insane offset"),
    (0xF8, "ERR_NO_CODE", "vm: no code"),
    (0xF9, "ERR_CLUMP_COUNT", "vm: bad clump count"),
    (0xFA, "ERR_BAD_PTR", "vm: bad pointer"),
    (0xFB, "ERR_MEM", "insufficient memory available"),
    (0xFC, "ERR_VER", "vm: firmware/compiler version mismatch"),
    (0xFD, "ERR_FILE", "vm: malformed file contents"),
    (0xFE, "ERR_INSTR", "vm: illegal bytecode instruction"),
    (0xFF, "ERR_ARG", "bad arguments"),
];

impl Status {
    /// 0x00 success.
    pub const SUCCESS: Status = Status(0x00);
    /// 0x20 pending communication transaction in progress (LSGETSTATUS/LSREAD during I²C).
    pub const PENDING_COMMUNICATION: Status = Status(0x20);
    /// 0x40 specified mailbox queue is empty.
    pub const MAILBOX_EMPTY: Status = Status(0x40);
    /// 0x81 no more handles (FIND FIRST while a search is open).
    pub const NO_MORE_HANDLES: Status = Status(0x81);
    /// 0x82 no space (the flash is full).
    pub const NO_SPACE: Status = Status(0x82);
    /// 0x83 no more files (a file list or handle table is full).
    pub const NO_MORE_FILES: Status = Status(0x83);
    /// 0x84 end of file expected.
    pub const EOF_EXPECTED: Status = Status(0x84);
    /// 0x85 end of file.
    pub const END_OF_FILE: Status = Status(0x85);
    /// 0x86 not a linear file.
    pub const NOT_LINEAR_FILE: Status = Status(0x86);
    /// 0x87 file not found.
    pub const FILE_NOT_FOUND: Status = Status(0x87);
    /// 0x88 handle already closed.
    pub const HANDLE_ALREADY_CLOSED: Status = Status(0x88);
    /// 0x89 no linear space.
    pub const NO_LINEAR_SPACE: Status = Status(0x89);
    /// 0x8A undefined error.
    pub const UNDEFINED_ERROR: Status = Status(0x8A);
    /// 0x8B file is busy.
    pub const FILE_IS_BUSY: Status = Status(0x8B);
    /// 0x8C no write buffers.
    pub const NO_WRITE_BUFFERS: Status = Status(0x8C);
    /// 0x8D append not possible.
    pub const APPEND_NOT_POSSIBLE: Status = Status(0x8D);
    /// 0x8E file is full.
    pub const FILE_IS_FULL: Status = Status(0x8E);
    /// 0x8F file exists.
    pub const FILE_EXISTS: Status = Status(0x8F);
    /// 0x90 module not found (READ/WRITE IO MAP, FIND FIRST/NEXT MODULE).
    pub const MODULE_NOT_FOUND: Status = Status(0x90);
    /// 0x91 out of boundary (IO map offset + count beyond the map).
    pub const OUT_OF_BOUNDARY: Status = Status(0x91);
    /// 0x92 illegal file name.
    pub const ILLEGAL_FILE_NAME: Status = Status(0x92);
    /// 0x93 illegal handle.
    pub const ILLEGAL_HANDLE: Status = Status(0x93);
    /// 0xBD request failed.
    pub const REQUEST_FAILED: Status = Status(0xBD);
    /// 0xBE unknown command opcode.
    pub const UNKNOWN_COMMAND: Status = Status(0xBE);
    /// 0xBF insane packet.
    pub const INSANE_PACKET: Status = Status(0xBF);
    /// 0xC0 data contains out-of-range values (bad port, missing file, bad message size).
    pub const OUT_OF_RANGE: Status = Status(0xC0);
    /// 0xDD communication bus error (I²C NACK or failure).
    pub const BUS_ERROR: Status = Status(0xDD);
    /// 0xDE no free memory in communication buffer.
    pub const BUFFER_FULL: Status = Status(0xDE);
    /// 0xDF specified channel/connection is not valid.
    pub const CHANNEL_INVALID: Status = Status(0xDF);
    /// 0xE0 specified channel/connection not configured or busy.
    pub const CHANNEL_NOT_READY: Status = Status(0xE0);
    /// 0xEC no active program.
    pub const NO_PROGRAM: Status = Status(0xEC);
    /// 0xED illegal size specified.
    pub const INVALID_SIZE: Status = Status(0xED);
    /// 0xEE illegal mailbox queue id specified.
    pub const INVALID_QUEUE: Status = Status(0xEE);
    /// 0xEF attempted to access invalid field of a structure.
    pub const INVALID_FIELD: Status = Status(0xEF);
    /// 0xF0 bad input or output specified.
    pub const INVALID_PORT: Status = Status(0xF0);
    /// 0xFB insufficient memory available.
    pub const NO_MEMORY: Status = Status(0xFB);
    /// 0xFF bad arguments.
    pub const BAD_ARGUMENTS: Status = Status(0xFF);

    /// Every status value the reference names, ascending.
    pub fn known() -> impl Iterator<Item = Status> {
        TABLE.iter().map(|&(v, _, _)| Status(v))
    }

    /// True for 0x00.
    pub const fn is_success(self) -> bool {
        self.0 == 0
    }

    fn entry(self) -> Option<&'static (u8, &'static str, &'static str)> {
        TABLE.iter().find(|e| e.0 == self.0)
    }

    /// The firmware/NBC name (`"ERR_COMM_CHAN_NOT_READY"`), if the value is known.
    pub fn name(self) -> Option<&'static str> {
        self.entry().map(|e| e.1)
    }

    /// The reference's meaning, if the value is known.
    pub fn meaning(self) -> Option<&'static str> {
        self.entry().map(|e| e.2)
    }

    /// True when the value is one the reference lists.
    pub fn is_known(self) -> bool {
        self.entry().is_some()
    }
}

impl fmt::Display for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.meaning() {
            Some(m) => write!(f, "0x{:02X} {m}", self.0),
            None => write!(f, "0x{:02X} unknown status", self.0),
        }
    }
}

impl fmt::Debug for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.name() {
            Some(n) => write!(f, "Status(0x{:02X} {n})", self.0),
            None => write!(f, "Status(0x{:02X})", self.0),
        }
    }
}

impl From<u8> for Status {
    fn from(v: u8) -> Self {
        Status(v)
    }
}

impl From<Status> for u8 {
    fn from(s: Status) -> u8 {
        s.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn display_gives_hex_and_meaning() {
        assert_eq!(
            Status::CHANNEL_NOT_READY.to_string(),
            "0xE0 specified channel/connection not configured or busy"
        );
        assert_eq!(Status(0x12).to_string(), "0x12 unknown status");
        assert_eq!(format!("{:?}", Status(0xEC)), "Status(0xEC ERR_NO_PROG)");
    }

    #[test]
    fn every_reference_code_is_known() {
        let mut codes = vec![
            0x00, 0x20, 0x40, 0xBD, 0xBE, 0xBF, 0xC0, 0xDD, 0xDE, 0xDF, 0xE0,
        ];
        codes.extend(0xEC..=0xFF);
        codes.extend(0x81..=0x9B);
        for c in codes {
            assert!(Status(c).is_known(), "0x{c:02X} should be known");
        }
        assert_eq!(Status::known().count(), TABLE.len());
        assert!(
            TABLE.windows(2).all(|w| w[0].0 < w[1].0),
            "table sorted, no duplicates"
        );
        for v in 0..=255u8 {
            let _ = Status(v).to_string();
        }
    }
}
